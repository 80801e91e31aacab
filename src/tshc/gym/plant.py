"""Any Gymnasium environment as a TSHC plant: the slow path, one Python episode per (candidate, task).

A :class:`GymProblem` names a registered Gymnasium env (Box actions), a task set (reset seeds and options), a
network and a success rule; :func:`evaluate_gym` and :class:`GymEvaluator` turn candidate parameter vectors into
the :class:`tshc.engine.EvalResult` that Algorithm 1 selects on, so ``run_tshc(problem, cfg, seed,
evaluate=GymEvaluator(problem, workers))`` trains a controller for any such env. A gym controller file
(``tshc-gym-controller/1``) records the env, the network, the success rule and every task's result, and
:func:`verify_gym_file` re-simulates it. ``tshc train`` reads a ``[gym]`` config through :func:`parse_gym_config`.

Semantics (docs/gym.md): ``solved`` = the success rule held for ``t_goal`` consecutive steps; ``steps`` = env steps
taken; ``path`` P = ``-steps`` (so among full solvers, Algorithm 1 step 25 prefers the fewest steps); ``ret`` J =
the sum of the env's rewards (what step 29 ranks partial solutions by); ``final_state`` = the last observation,
flattened. gymnasium is imported only when a Gym problem is built, never when this module is imported.
"""

from __future__ import annotations

import hashlib
import importlib
import importlib.util
import json
import math
import multiprocessing
import os
import pickle
import time
import weakref
from collections.abc import Callable, Iterable
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, field
from numbers import Integral, Real
from pathlib import Path
from typing import Any

import numpy as np

from tshc.engine import EvalResult
from tshc.problem.networks import GATES, MLP, NETWORK_KINDS, RecurrentNet, make_network

GYM_FORMAT = "tshc-gym-controller/1"
GYM_EXTRA = "pip install 'tshc[gym]'"
#: Seeds Gymnasium accepts for ``reset(seed=...)``.
SEED_RANGE = (0, 2**63 - 1)
MAX_STEPS_RANGE = (1, 10_000_000)
#: Relative tolerance of :func:`verify_gym_dict` on the return and the final observation (exact on solved / steps).
RTOL = 1e-9
BACKEND = "gym"
PRECISION = "float64"

GYM_KEYS = ("env_id", "env_kwargs", "success", "seeds", "tasks", "max_steps", "workers", "obs_scale", "t_goal")
GYM_TASK_KEYS = ("seed", "options", "max_steps")
GYM_TOP_KEYS = ("gym", "network", "tshc", "run")
GYM_RUN_KEYS = ("seed", "backend", "precision")
GYM_NETWORK_KEYS = ("kind", "layers")


class GymnasiumMissingError(ImportError):
    """gymnasium is not installed; the message names the extra that installs it."""


class GymFileError(ValueError):
    """A gym controller file (or its part) that is not valid; the message starts with the field's name."""


class GymImportRefused(ValueError):
    """A success predicate that would be imported from a file without the user's consent, or whose module
    source differs from the one recorded."""


def require_gymnasium() -> Any:
    """``import gymnasium``, or :class:`GymnasiumMissingError` naming the ``gym`` extra."""
    try:
        import gymnasium
    except ImportError as e:
        raise GymnasiumMissingError(
            f"gymnasium is not installed: Gymnasium plants need the gym extra ({GYM_EXTRA}); {e}"
        ) from None
    return gymnasium


def default_workers() -> int:
    """The CPUs this process may run on (at least 1)."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except (AttributeError, OSError):
        return max(1, os.cpu_count() or 1)


def _is_int(v: Any) -> bool:
    return isinstance(v, Integral) and not isinstance(v, bool)


def _is_num(v: Any) -> bool:
    return isinstance(v, Real) and not isinstance(v, bool)


def _json_copy(v: Any, where: str) -> Any:
    """A JSON round trip of ``v`` (what a controller file records), or ValueError naming ``where``."""
    try:
        return json.loads(json.dumps(v, allow_nan=False))
    except (TypeError, ValueError) as e:
        raise ValueError(f"{where}: {v!r} must be JSON data (tables, strings, numbers, booleans, lists): {e}") from None


# ------------------------------------------------------------------------------------------------- success rules
def success_import_path(fn: Callable) -> str:
    """``module:qualname`` of a success predicate, checked to import back to ``fn`` (a controller file records it)."""
    mod, qual = getattr(fn, "__module__", None), getattr(fn, "__qualname__", None)
    if not mod or not qual or "<" in qual or mod == "__main__":
        raise ValueError(
            f"success: {fn!r} has no import path module:qualname (lambdas, local functions and functions of a "
            "script's __main__ cannot be recorded); define it at the top level of an importable module"
        )
    try:
        obj = resolve_import_path(f"{mod}:{qual}")
    except (ImportError, AttributeError) as e:
        raise ValueError(f"success: {mod}:{qual} does not import ({e})") from None
    if obj is not fn:
        raise ValueError(f"success: {mod}:{qual} imports to another object than the predicate given")
    return f"{mod}:{qual}"


def resolve_import_path(path: str) -> Any:
    """The object ``module:qualname`` names (imports the module)."""
    mod, sep, qual = path.partition(":")
    if not sep or not mod or not qual:
        raise ImportError(f"{path!r} is not of the form module:qualname")
    obj: Any = importlib.import_module(mod)
    for part in qual.split("."):
        obj = getattr(obj, part)
    return obj


def module_source_sha256(module: str) -> tuple[str, str]:
    """``(sha256 hex of the module's source file, its path)``, found without executing the module itself (a
    dotted name imports its parent packages)."""
    try:
        spec = importlib.util.find_spec(module)
    except (ImportError, ValueError) as e:
        raise ValueError(f"success: module {module!r} cannot be found ({e})") from None
    origin = getattr(spec, "origin", None) if spec is not None else None
    if not origin or not os.path.isfile(origin):
        raise ValueError(f"success: module {module!r} has no source file to hash")
    return hashlib.sha256(Path(origin).read_bytes()).hexdigest(), origin


def _check_success(success: Any) -> tuple[str, Any]:
    """``("terminated", None)``, ``("info", KEY)`` or ``("callable", fn)``; ValueError naming ``success``."""
    if isinstance(success, str):
        if success == "terminated":
            return "terminated", None
        if success.startswith("info:") and len(success) > len("info:"):
            return "info", success[len("info:") :]
    elif callable(success):
        return "callable", success
    raise ValueError(
        f"success: {success!r} must be 'terminated', 'info:KEY' (a non-empty info key) or a callable "
        "(obs, reward, terminated, truncated, info) -> bool"
    )


# ------------------------------------------------------------------------------------------------- problem
@dataclass(frozen=True)
class GymTask:
    """One deterministic episode: ``env.reset(seed=seed, options=options)``, at most ``max_steps`` steps.

    ``max_steps=None`` means the env's own ``max_episode_steps`` (resolved by :class:`GymProblem`)."""

    seed: int
    options: dict | None = None
    max_steps: int | None = None

    def __post_init__(self) -> None:
        lo, hi = SEED_RANGE
        if not (_is_int(self.seed) and lo <= self.seed <= hi):
            raise ValueError(f"seed: {self.seed!r} must be an integer in [0, 2**63 - 1]")
        object.__setattr__(self, "seed", int(self.seed))
        if self.options is not None:
            if not isinstance(self.options, dict):
                raise ValueError(f"options: {self.options!r} must be a table (dict) or None")
            object.__setattr__(self, "options", _json_copy(self.options, "options"))
        if self.max_steps is not None:
            lo, hi = MAX_STEPS_RANGE
            if not (_is_int(self.max_steps) and lo <= self.max_steps <= hi):
                raise ValueError(f"max_steps: {self.max_steps!r} must be an integer in [{lo}, {hi}]")
            object.__setattr__(self, "max_steps", int(self.max_steps))

    def to_dict(self) -> dict:
        return {"seed": self.seed, "options": self.options, "max_steps": self.max_steps}


@dataclass(frozen=True, kw_only=True)
class GymProblem:
    """A Gymnasium env as a TSHC plant: env, tasks, network, observation scaling and success rule.

    ``network`` (an :class:`tshc.problem.networks.MLP` or :class:`tshc.problem.networks.RecurrentNet`) maps the
    flattened
    observation divided by ``obs_scale`` to outputs in [-1, 1], scaled affinely onto the Box action bounds
    (``low + (u + 1) / 2 * (high - low)``). ``obs_scale`` defaults, per observation, to ``max(|low|, |high|)`` of the
    observation space where both bounds are finite and not both zero, else 1. ``success``: ``"terminated"``
    (``terminated=True`` is success), ``"info:KEY"`` (``bool(info[KEY])``) or a callable ``(obs, reward, terminated,
    truncated, info) -> bool``; the task is solved when it holds on ``t_goal`` consecutive steps.
    Building one makes the env once to read its spaces (the only work before an evaluation).
    """

    env_id: str
    env_kwargs: dict = field(default_factory=dict)
    tasks: tuple[GymTask, ...]
    network: MLP | RecurrentNet
    obs_scale: tuple[float, ...] | None = None
    success: str | Callable = "terminated"
    t_goal: int = 1
    n_obs: int = field(init=False, compare=False)
    n_act: int = field(init=False, compare=False)
    action_low: tuple[float, ...] = field(init=False, compare=False)
    action_high: tuple[float, ...] = field(init=False, compare=False)
    action_dtype: str = field(init=False, compare=False)
    max_episode_steps: int | None = field(init=False, compare=False)

    def __post_init__(self) -> None:
        gym = require_gymnasium()
        if not isinstance(self.env_id, str) or not self.env_id:
            raise ValueError(f"env_id: {self.env_id!r} must be a non-empty string (a registered Gymnasium id)")
        if not isinstance(self.env_kwargs, dict) or not all(isinstance(k, str) for k in self.env_kwargs):
            raise ValueError(f"env_kwargs: {self.env_kwargs!r} must be a table with string keys")
        object.__setattr__(self, "env_kwargs", _json_copy(self.env_kwargs, "env_kwargs"))
        rule, _ = _check_success(self.success)
        if not (_is_int(self.t_goal) and MAX_STEPS_RANGE[0] <= self.t_goal <= MAX_STEPS_RANGE[1]):
            raise ValueError(f"t_goal: {self.t_goal!r} must be an integer in [1, {MAX_STEPS_RANGE[1]}]")
        object.__setattr__(self, "t_goal", int(self.t_goal))
        if rule == "terminated" and self.t_goal != 1:
            raise ValueError(
                f"t_goal: {self.t_goal} must be 1 with success 'terminated' (a terminated episode has no next step)"
            )
        if not isinstance(self.network, (MLP, RecurrentNet)):
            raise ValueError(f"network: expected an MLP or a RecurrentNet, got {type(self.network).__name__}")
        try:
            env = gym.make(self.env_id, **self.env_kwargs)
        except Exception as e:  # noqa: BLE001 - any failure to make the env is the config's env_id / env_kwargs
            raise ValueError(
                f"env_id: cannot make {self.env_id!r} with env_kwargs {self.env_kwargs}: {type(e).__name__}: {e}"
            ) from None
        try:
            self._read_spaces(gym, env)
        finally:
            env.close()
        tasks = self.tasks if isinstance(self.tasks, (list, tuple)) else None
        if not tasks:
            raise ValueError(f"tasks: {self.tasks!r} must be a non-empty list of GymTask")
        out = []
        for k, t in enumerate(tasks):
            if isinstance(t, dict):
                try:
                    t = GymTask(**t)
                except (TypeError, ValueError) as e:
                    raise ValueError(f"tasks[{k}].{e}") from None
            if not isinstance(t, GymTask):
                raise ValueError(f"tasks[{k}]: expected a GymTask, got {type(t).__name__}")
            if t.max_steps is None:
                if self.max_episode_steps is None:
                    raise ValueError(
                        f"tasks[{k}].max_steps: None, and {self.env_id} has no max_episode_steps; give an integer "
                        f"in [{MAX_STEPS_RANGE[0]}, {MAX_STEPS_RANGE[1]}]"
                    )
                t = GymTask(t.seed, t.options, self.max_episode_steps)
            out.append(t)
        object.__setattr__(self, "tasks", tuple(out))

    def _read_spaces(self, gym: Any, env: Any) -> None:
        spaces = gym.spaces
        act = env.action_space
        if not isinstance(act, spaces.Box):
            raise ValueError(f"env_id: {self.env_id} has action space {act}; only Box action spaces are supported")
        low, high = np.asarray(act.low, dtype=np.float64).ravel(), np.asarray(act.high, dtype=np.float64).ravel()
        if not (np.all(np.isfinite(low)) and np.all(np.isfinite(high))):
            raise ValueError(
                f"env_id: {self.env_id} has action bounds [{low.tolist()}, {high.tolist()}]; they must be finite "
                "(network outputs in [-1, 1] are scaled onto them)"
            )
        try:
            flat = spaces.flatten_space(env.observation_space)
        except (NotImplementedError, TypeError, ValueError) as e:
            raise ValueError(f"env_id: {self.env_id} has an observation space that cannot be flattened ({e})") from None
        n_obs = int(spaces.flatdim(env.observation_space))
        object.__setattr__(self, "n_obs", n_obs)
        object.__setattr__(self, "n_act", int(low.size))
        object.__setattr__(self, "action_low", tuple(float(v) for v in low))
        object.__setattr__(self, "action_high", tuple(float(v) for v in high))
        object.__setattr__(self, "action_dtype", np.dtype(act.dtype).name)
        spec = getattr(env, "spec", None)
        object.__setattr__(self, "max_episode_steps", getattr(spec, "max_episode_steps", None))
        net = self.network
        if net.n_in != n_obs:
            raise ValueError(
                f"network.layers: the first size must be {n_obs}, the flattened observation size of {self.env_id} "
                f"(got {net.n_in})"
            )
        if net.n_out != low.size:
            raise ValueError(
                f"network.layers: the last size must be {low.size}, the action size of {self.env_id} (got {net.n_out})"
            )
        if self.obs_scale is None:
            lo = np.asarray(getattr(flat, "low", np.full(n_obs, -np.inf)), dtype=np.float64).ravel()
            hi = np.asarray(getattr(flat, "high", np.full(n_obs, np.inf)), dtype=np.float64).ravel()
            m = np.maximum(np.abs(lo), np.abs(hi))
            scale = np.where(np.isfinite(lo) & np.isfinite(hi) & (m > 0), m, 1.0)
            object.__setattr__(self, "obs_scale", tuple(float(v) for v in scale))
        else:
            s = self.obs_scale
            ok = isinstance(s, (list, tuple, np.ndarray)) and len(s) == n_obs
            ok = ok and all(_is_num(v) and math.isfinite(v) and v > 0 for v in s)
            if not ok:
                raise ValueError(f"obs_scale: {s!r} must list {n_obs} finite numbers > 0 (one divisor per observation)")
            object.__setattr__(self, "obs_scale", tuple(float(v) for v in s))

    @property
    def n_params(self) -> int:
        return self.network.n_params

    @property
    def n_tasks(self) -> int:
        return len(self.tasks)

    @property
    def model_name(self) -> str:
        """``gym:<env_id>``: what run summaries print as the model."""
        return f"gym:{self.env_id}"

    @property
    def success_rule(self) -> tuple[str, Any]:
        """``("terminated", None)``, ``("info", KEY)`` or ``("callable", fn)``."""
        return _check_success(self.success)

    def make_env(self) -> Any:
        """A fresh env, ``gymnasium.make(env_id, **env_kwargs)``."""
        return require_gymnasium().make(self.env_id, **self.env_kwargs)


# ------------------------------------------------------------------------------------------------- rollouts
class _Runner:
    """One env and the per-step arithmetic of a problem: runs episodes for candidates, task by task."""

    def __init__(self, problem: GymProblem) -> None:
        gym = require_gymnasium()
        self.problem = problem
        self.env = problem.make_env()
        self.space = self.env.observation_space
        self.flatten = gym.spaces.flatten
        self.scale = np.asarray(problem.obs_scale, dtype=np.float64)
        self.lo = np.asarray(problem.action_low, dtype=np.float64)
        self.hi = np.asarray(problem.action_high, dtype=np.float64)
        self.dtype = np.dtype(problem.action_dtype)
        self.rule, self.arg = problem.success_rule

    def obs(self, o: Any) -> np.ndarray:
        return np.asarray(self.flatten(self.space, o), dtype=np.float64).ravel()

    def episode(self, theta: np.ndarray, k: int) -> tuple[bool, int, float, np.ndarray]:
        """(solved, steps, return, final flattened observation) of ``theta`` on task ``k``."""
        p, net = self.problem, self.problem.network
        task = p.tasks[k]
        state = net.initial_state()  # recurrent state reset per task
        o, _ = self.env.reset(seed=task.seed, options=task.options)
        x = self.obs(o)
        ret, steps, run, solved = 0.0, 0, 0, False
        half = 0.5 * (self.hi - self.lo)
        assert task.max_steps is not None  # GymProblem resolves None to the env's max_episode_steps
        while steps < task.max_steps:
            u, state = net.step(theta, x / self.scale, state)
            a = np.clip(self.lo + (np.asarray(u, dtype=np.float64).reshape(-1) + 1.0) * half, self.lo, self.hi)
            o, r, terminated, truncated, info = self.env.step(a.astype(self.dtype))
            steps += 1
            ret += float(r)
            x = self.obs(o)
            if self.rule == "terminated":
                ok = bool(terminated)
            elif self.rule == "info":
                if self.arg not in info:
                    raise ValueError(
                        f"success: info has no key {self.arg!r} after step {steps} of tasks[{k}] (keys: {sorted(info)})"
                    )
                ok = bool(info[self.arg])
            else:
                ok = bool(self.arg(o, r, terminated, truncated, info))
            run = run + 1 if ok else 0
            if run >= p.t_goal:
                solved = True
                break
            if terminated or truncated:
                break
        return solved, steps, ret, x

    def rows(self, thetas: np.ndarray) -> tuple[np.ndarray, ...]:
        """Result arrays (solved, steps, path, ret, final) for candidates ``thetas`` [m, n_params]."""
        m, T, d = thetas.shape[0], self.problem.n_tasks, self.problem.n_obs
        solved = np.zeros((m, T), dtype=bool)
        steps = np.zeros((m, T), dtype=np.int64)
        ret = np.zeros((m, T), dtype=np.float64)
        final = np.zeros((m, T, d), dtype=np.float64)
        for i in range(m):
            for k in range(T):
                solved[i, k], steps[i, k], ret[i, k], final[i, k] = self.episode(thetas[i], k)
        return solved, steps, -steps.astype(np.float64), ret, final

    def close(self) -> None:
        self.env.close()


_WORKER: _Runner | None = None


def _worker_init(payload: bytes) -> None:
    """Pool initializer: register the parent's env spec if this process lacks it, then make the env once."""
    global _WORKER
    problem, env_spec = pickle.loads(payload)
    if env_spec is not None:
        gym = require_gymnasium()
        entry = env_spec.entry_point
        if env_spec.id not in gym.registry and isinstance(entry, str):
            try:  # the env's package usually registers it on import
                importlib.import_module(entry.partition(":")[0])
            except ImportError:
                pass
        if env_spec.id not in gym.registry:
            gym.registry[env_spec.id] = env_spec
    _WORKER = _Runner(problem)


def _worker_rows(thetas: np.ndarray) -> tuple[np.ndarray, ...]:
    assert _WORKER is not None
    return _WORKER.rows(thetas)


def _worker_ready(_: int = 0) -> int:
    return os.getpid()


def _registry_spec(env_id: str) -> Any:
    """The registered EnvSpec of ``env_id`` for the workers (None for ``module:id`` ids, which import themselves)."""
    if ":" in env_id:
        return None
    gym = require_gymnasium()
    return gym.registry.get(env_id)


def _check_thetas(problem: GymProblem, thetas: np.ndarray) -> np.ndarray:
    thetas = np.ascontiguousarray(np.atleast_2d(np.asarray(thetas, dtype=np.float64)))
    if thetas.ndim != 2 or thetas.shape[1] != problem.n_params:
        raise ValueError(
            f"thetas: each candidate needs {problem.n_params} parameters for network "
            f"{list(problem.network.layers)}, got shape {list(thetas.shape)}"
        )
    return thetas


def _shutdown(pool: ProcessPoolExecutor) -> None:
    pool.shutdown(wait=True, cancel_futures=True)


class GymEvaluator:
    """``ev(thetas) -> EvalResult`` for a :class:`GymProblem`, with a persistent process pool.

    ``workers=1`` runs every episode in this process; ``workers > 1`` starts (on first use) a
    ``ProcessPoolExecutor`` whose initializer makes the env once per worker, and sends contiguous chunks of
    ``chunk`` candidates (default: n / (4 workers), rounded up). Every episode starts from its own
    ``reset(seed=...)``, so the result does not depend on ``workers`` or ``chunk``. ``mp_context``: the
    multiprocessing start method (``spawn`` by default: safe with threads in the parent); with several workers the
    problem (a callable success rule included) must pickle. Close with :meth:`close` or use as a context manager.
    """

    def __init__(
        self, problem: GymProblem, workers: int | None = None, chunk: int | None = None, mp_context: str = "spawn"
    ) -> None:
        if not isinstance(problem, GymProblem):
            raise ValueError(f"problem: expected a GymProblem, got {type(problem).__name__}")
        workers = default_workers() if workers is None else workers
        if not (_is_int(workers) and workers >= 1):
            raise ValueError(f"workers: {workers!r} must be an integer >= 1")
        if chunk is not None and not (_is_int(chunk) and chunk >= 1):
            raise ValueError(f"chunk: {chunk!r} must be an integer >= 1")
        self.problem, self.workers, self.chunk, self.mp_context = problem, int(workers), chunk, mp_context
        self._runner: _Runner | None = None
        self._pool: ProcessPoolExecutor | None = None
        self._finalizer: Any = None
        self._payload: bytes | None = None
        if self.workers > 1:
            try:
                self._payload = pickle.dumps((problem, _registry_spec(problem.env_id)))
            except (pickle.PicklingError, TypeError, AttributeError) as e:
                raise ValueError(
                    f"success: the problem must pickle to run on workers > 1 ({e}); define the success predicate "
                    "at the top level of a module, or use workers = 1"
                ) from None

    def _ensure(self) -> None:
        if self.workers == 1:
            if self._runner is None:
                self._runner = _Runner(self.problem)
            return
        if self._pool is None:
            assert self._payload is not None  # pickled in __init__ when workers > 1
            ctx = multiprocessing.get_context(self.mp_context)
            self._pool = ProcessPoolExecutor(
                max_workers=self.workers, mp_context=ctx, initializer=_worker_init, initargs=(self._payload,)
            )
            self._finalizer = weakref.finalize(self, _shutdown, self._pool)

    def warm_up(self) -> float:
        """Start the pool (or make the in-process env); returns the seconds it took."""
        t0 = time.perf_counter()
        self._ensure()
        if self._pool is not None:
            list(self._pool.map(_worker_ready, range(self.workers)))
        return time.perf_counter() - t0

    def __call__(self, thetas: np.ndarray) -> EvalResult:
        thetas = _check_thetas(self.problem, thetas)
        self._ensure()
        n = thetas.shape[0]
        if self._pool is None:
            assert self._runner is not None
            parts = [self._runner.rows(thetas)]
        else:
            size = self.chunk or max(1, math.ceil(n / (4 * self.workers)))
            futures = [self._pool.submit(_worker_rows, thetas[j : j + size]) for j in range(0, n, size)]
            parts = [f.result() for f in futures]
        solved, steps, path, ret, final = (np.concatenate([p[i] for p in parts], axis=0) for i in range(5))
        return EvalResult(solved=solved, steps=steps, path=path, ret=ret, final_state=final)

    def close(self) -> None:
        """Stop the worker processes (or close the in-process env); the evaluator can start again on next use."""
        if self._finalizer is not None:
            self._finalizer()
            self._finalizer, self._pool = None, None
        if self._runner is not None:
            self._runner.close()
            self._runner = None

    def __enter__(self) -> GymEvaluator:
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()


def evaluate_gym(problem: GymProblem, thetas: np.ndarray, workers: int | None = None) -> EvalResult:
    """Simulate every candidate ``thetas[i]`` on every task of ``problem`` (one deterministic episode each).

    ``workers=None``: every usable CPU; ``workers=1``: in this process. For repeated calls keep a
    :class:`GymEvaluator` (this one starts and stops its pool on every call)."""
    thetas = _check_thetas(problem, thetas)
    n_jobs = thetas.shape[0]
    workers = min(default_workers() if workers is None else workers, max(1, n_jobs))
    with GymEvaluator(problem, workers) as ev:
        return ev(thetas)


class GymStateEvaluator(GymEvaluator):
    """:class:`GymEvaluator` in the form ``tshc train`` calls: ``ev(state)`` evaluates ``state.ask()``."""

    def __call__(self, state: Any) -> EvalResult:
        return super().__call__(state.ask())


# ------------------------------------------------------------------------------------------------- certificate
def _gymnasium_version() -> str:
    return str(getattr(require_gymnasium(), "__version__", "unknown"))


def _success_doc(problem: GymProblem) -> dict:
    rule, arg = problem.success_rule
    if rule == "terminated":
        return {"rule": "terminated"}
    if rule == "info":
        return {"rule": "info", "key": arg}
    path = success_import_path(arg)
    digest, _ = module_source_sha256(path.partition(":")[0])
    return {"rule": "callable", "import_path": path, "module_sha256": digest}


def _network_doc(net: MLP | RecurrentNet, theta: np.ndarray) -> dict:
    d: dict = {"kind": net.kind, "layers": list(net.layers), "activation": "tanh"}
    if net.kind in GATES:
        d["gates"] = list(GATES[net.kind])
    d["theta"] = [float(v) for v in theta]
    return d


def gym_controller_dict(
    problem: GymProblem, theta: np.ndarray, result: EvalResult | None = None, training: dict | None = None
) -> dict:
    """The ``tshc-gym-controller/1`` document of ``theta`` on ``problem``; ``result`` is its EvalResult of shape
    [1, n_tasks] (None: simulated here, in this process)."""
    from tshc.files.controller_file import tshc_version

    theta = np.asarray(theta, dtype=np.float64).reshape(-1)
    if theta.size != problem.n_params:
        raise ValueError(
            f"theta: network {list(problem.network.layers)} needs {problem.n_params} parameters, got {theta.size}"
        )
    if result is None:
        result = evaluate_gym(problem, theta[None], workers=1)
    if np.shape(result.solved) != (1, problem.n_tasks):
        raise ValueError(
            f"result: expected an EvalResult of shape [1, {problem.n_tasks}] for this theta, "
            f"got {list(np.shape(result.solved))}"
        )
    tasks = []
    for k, t in enumerate(problem.tasks):
        tasks.append(
            {
                "seed": t.seed,
                "options": t.options,
                "max_steps": t.max_steps,
                "result": {
                    "solved": bool(result.solved[0, k]),
                    "steps": int(result.steps[0, k]),
                    "ret": float(result.ret[0, k]),
                    "final_observation": [float(v) for v in result.final_state[0, k]],
                },
            }
        )
    assert problem.obs_scale is not None  # resolved by GymProblem
    doc = {
        "format": GYM_FORMAT,
        "tshc_version": tshc_version(),
        "gymnasium_version": _gymnasium_version(),
        "env": {"id": problem.env_id, "kwargs": problem.env_kwargs, "max_episode_steps": problem.max_episode_steps},
        "network": _network_doc(problem.network, theta),
        "obs_scale": list(problem.obs_scale),
        "action": {"low": list(problem.action_low), "high": list(problem.action_high), "dtype": problem.action_dtype},
        "success": _success_doc(problem),
        "t_goal": problem.t_goal,
        "tasks": tasks,
        "semantics": "solved: success rule held t_goal consecutive steps; steps: env steps; ret: sum of env "
        "rewards (J); P = -steps; docs/gym.md",
    }
    if training is not None:
        doc["training"] = dict(training)
    return doc


def write_gym_controller(path: str | os.PathLike, doc: dict) -> Path:
    """Write ``doc`` atomically (floats with ``repr``: they read back bit for bit)."""
    from tshc.files.runfiles import write_text_atomic

    return write_text_atomic(path, json.dumps(doc, indent=1) + "\n")


def read_gym_controller(path: str | os.PathLike) -> dict:
    """Load a gym controller file and check its ``format``."""
    try:
        with open(path, encoding="utf-8") as f:
            doc = json.load(f)
    except (OSError, json.JSONDecodeError, UnicodeDecodeError) as e:
        raise GymFileError(f"document: {path} is not a readable JSON file ({e})") from None
    if not isinstance(doc, dict) or doc.get("format") != GYM_FORMAT:
        fmt = doc.get("format") if isinstance(doc, dict) else None
        raise GymFileError(f"format: {fmt!r} is not {GYM_FORMAT!r}")
    return doc


def _allowed(path: str, allow_import: bool | str | Iterable[str]) -> bool:
    if allow_import is True:
        return True
    if not allow_import:
        return False
    if isinstance(allow_import, str):
        return allow_import == path
    return path in set(allow_import)


def _success_from_doc(s: Any, allow_import: bool | str | Iterable[str]) -> str | Callable:
    """The success rule a file records; a callable only when allowed and its module source hashes as recorded."""
    if not isinstance(s, dict):
        raise GymFileError(f"success: expected a table with 'rule', got {s!r}")
    rule = s.get("rule")
    if rule == "terminated":
        return "terminated"
    if rule == "info":
        key = s.get("key")
        if not isinstance(key, str) or not key:
            raise GymFileError(f"success.key: {key!r} must be a non-empty string (the info key)")
        return f"info:{key}"
    if rule != "callable":
        raise GymFileError(f"success.rule: {rule!r} is not one of terminated, info, callable")
    path, digest = s.get("import_path"), s.get("module_sha256")
    if not isinstance(path, str) or path.count(":") != 1 or not all(path.split(":")):
        raise GymFileError(f"success.import_path: {path!r} must be a string module:qualname")
    if not isinstance(digest, str) or len(digest) != 64:
        raise GymFileError(f"success.module_sha256: {digest!r} must be a sha256 hex digest (64 characters)")
    if not _allowed(path, allow_import):
        raise GymImportRefused(
            f"success.import_path: {path!r} would be imported and run; allow it with allow_import=True or by naming "
            f"it (tshc verify --allow-import {path})"
        )
    module = path.partition(":")[0]
    try:
        now, origin = module_source_sha256(module)
    except ValueError as e:
        raise GymImportRefused(f"success.import_path: {e}") from None
    if now != digest:
        raise GymImportRefused(
            f"success.module_sha256: the source of module {module!r} ({origin}) has sha256 {now}, the file records "
            f"{digest}; refusing to import a predicate whose source changed"
        )
    try:
        fn = resolve_import_path(path)
    except (ImportError, AttributeError) as e:
        raise GymImportRefused(f"success.import_path: {path!r} does not import ({e})") from None
    if not callable(fn):
        raise GymFileError(f"success.import_path: {path!r} is not callable")
    return fn


def gym_problem_from_dict(doc: dict, allow_import: bool | str | Iterable[str] = False) -> tuple[GymProblem, np.ndarray]:
    """Rebuild ``(problem, theta)`` from a gym controller document; GymFileError names an invalid field,
    GymImportRefused a success predicate that may not be imported."""
    if not isinstance(doc, dict) or doc.get("format") != GYM_FORMAT:
        fmt = doc.get("format") if isinstance(doc, dict) else None
        raise GymFileError(f"format: {fmt!r} is not {GYM_FORMAT!r}")
    env = doc.get("env")
    if not isinstance(env, dict) or not isinstance(env.get("id"), str):
        raise GymFileError("env.id: missing; expected a table env with a string id")
    kwargs = env.get("kwargs", {})
    if not isinstance(kwargs, dict):
        raise GymFileError(f"env.kwargs: {kwargs!r} must be a table")
    net_doc = doc.get("network")
    if not isinstance(net_doc, dict):
        raise GymFileError("network: missing; expected a table with kind, layers, theta")
    kind, layers = net_doc.get("kind", "mlp"), net_doc.get("layers")
    if kind not in NETWORK_KINDS:
        raise GymFileError(f"network.kind: {kind!r} is not one of {', '.join(NETWORK_KINDS)}")
    if not isinstance(layers, list) or not all(_is_int(n) and n >= 1 for n in layers):
        raise GymFileError(f"network.layers: {layers!r} must list integer layer sizes, each >= 1")
    try:
        net = make_network(kind, layers)
    except ValueError as e:
        raise GymFileError(str(e)) from None
    theta = net_doc.get("theta")
    if not isinstance(theta, list) or len(theta) != net.n_params or not all(_is_num(v) for v in theta):
        raise GymFileError(f"network.theta: must list {net.n_params} numbers for {kind} {layers}")
    theta_arr = np.array(theta, dtype=np.float64)
    if not np.all(np.isfinite(theta_arr)):
        raise GymFileError("network.theta: every entry must be finite")
    tasks_doc = doc.get("tasks")
    if not isinstance(tasks_doc, list) or not tasks_doc:
        raise GymFileError("tasks: must be a non-empty list of tables with seed, options, max_steps, result")
    tasks = []
    for k, t in enumerate(tasks_doc):
        if not isinstance(t, dict):
            raise GymFileError(f"tasks[{k}]: expected a table, got {type(t).__name__}")
        try:
            # unchecked values from the file: GymTask validates them (a missing seed is refused there)
            tasks.append(GymTask(t.get("seed"), t.get("options"), t.get("max_steps")))  # type: ignore[arg-type]
        except ValueError as e:
            raise GymFileError(f"tasks[{k}].{e}") from None
        if tasks[-1].max_steps is None:
            raise GymFileError(f"tasks[{k}].max_steps: missing; an integer in [1, {MAX_STEPS_RANGE[1]}]")
    t_goal = doc.get("t_goal", 1)
    success = _success_from_doc(doc.get("success"), allow_import)
    scale = doc.get("obs_scale")
    if not isinstance(scale, list):
        raise GymFileError(f"obs_scale: {scale!r} must be a list of numbers > 0")
    try:
        problem = GymProblem(
            env_id=env["id"],
            env_kwargs=kwargs,
            tasks=tuple(tasks),
            network=net,
            obs_scale=tuple(scale),
            success=success,
            t_goal=t_goal,
        )
    except GymnasiumMissingError:
        raise
    except ValueError as e:
        raise GymFileError(str(e)) from None
    return problem, theta_arr


def _close(claim: float, sim: float) -> bool:
    if not (math.isfinite(claim) and math.isfinite(sim)):
        return claim == sim or (math.isnan(claim) and math.isnan(sim))
    return abs(claim - sim) <= RTOL * max(1.0, abs(sim))


def verify_gym_dict(doc: dict, allow_import: bool | str | Iterable[str] = False) -> list[str]:
    """Re-simulate every task of a gym controller document (its seeds, options and max_steps, in this process)
    and list the claims that do not hold; empty: the certificate holds.

    Checked: solved and steps exactly, ret and final_observation to ``RTOL`` (scaled by ``max(1, |value|)``), and
    that the env's action bounds are the recorded ones. Raises GymFileError (invalid file) or GymImportRefused.
    """
    problem, theta = gym_problem_from_dict(doc, allow_import)
    issues: list[str] = []
    act = doc.get("action") or {}
    for key, have in (("low", problem.action_low), ("high", problem.action_high)):
        rec = act.get(key)
        if rec is not None and [float(v) for v in rec] != list(have):
            issues.append(f"action.{key}: the file records {rec}, the env has {list(have)}")
    res = evaluate_gym(problem, theta[None], workers=1)
    for k, td in enumerate(doc["tasks"]):
        w = f"tasks[{k}]"
        r = td.get("result")
        if not isinstance(r, dict) or not all(x in r for x in ("solved", "steps", "ret")):
            issues.append(f"{w}.result: no claim (solved, steps, ret) to verify")
            continue
        s_solved, s_steps, s_ret = bool(res.solved[0, k]), int(res.steps[0, k]), float(res.ret[0, k])
        if r["solved"] is not s_solved:
            issues.append(f"{w}: claims solved={r['solved']}, re-simulation gives {s_solved} after {s_steps} steps")
        if r["steps"] != s_steps:
            issues.append(f"{w}: claims steps={r['steps']}, re-simulation gives {s_steps}")
        if not (_is_num(r["ret"]) and _close(float(r["ret"]), s_ret)):
            issues.append(f"{w}: claims ret={r['ret']!r}, re-simulation gives {s_ret!r}")
        fo = r.get("final_observation")
        sim = [float(v) for v in res.final_state[0, k]]
        same = isinstance(fo, list) and len(fo) == len(sim) and all(_is_num(a) for a in fo)
        if fo is not None and not (same and all(_close(float(a), b) for a, b in zip(fo, sim, strict=True))):
            issues.append(f"{w}: claims final_observation={fo}, re-simulation gives {sim}")
    have_v, now_v = doc.get("gymnasium_version"), _gymnasium_version()
    if issues and have_v != now_v:
        issues.append(f"gymnasium_version: the file was written with gymnasium {have_v}, this is {now_v}")
    return issues


def verify_gym_file(path: str | os.PathLike, allow_import: bool | str | Iterable[str] = False) -> list[str]:
    """:func:`verify_gym_dict` of the file at ``path``."""
    return verify_gym_dict(read_gym_controller(path), allow_import)


def is_gym_controller(doc: Any) -> bool:
    """Whether a parsed JSON document is a gym controller file."""
    return isinstance(doc, dict) and doc.get("format") == GYM_FORMAT


# ------------------------------------------------------------------------------------------------- tshc train
@dataclass(frozen=True)
class GymTrainSpec:
    """A validated ``[gym]`` training run, in the shape :func:`tshc.search.train.train` uses (a TrainSpec's fields)."""

    problem: GymProblem
    tshc: Any
    seed: int
    raw: dict
    source: str
    workers: int = 1
    allow_import: tuple[str, ...] = ()
    backend: str = BACKEND
    precision: str = PRECISION
    is_gym = True

    def fingerprint(self) -> dict:
        """What a resumed run must agree on: the config without ``gym.workers`` (which does not change results)."""
        cfg = json.loads(json.dumps(self.raw))
        cfg.get("gym", {}).pop("workers", None)
        return {"config": cfg, "seed": self.seed, "backend": self.backend, "precision": self.precision}

    def make_evaluator(self) -> GymStateEvaluator:
        return GymStateEvaluator(self.problem, self.workers)

    def write_controller(self, path: Path, theta: np.ndarray, training: dict | None) -> dict:
        """Simulate ``theta`` (in this process) and write its gym controller file."""
        doc = gym_controller_dict(self.problem, theta, training=training)
        write_gym_controller(path, doc)
        return doc

    def finish(self, out: Path, state: Any, book: dict, history: list[dict], compile_s: float) -> dict:
        """Write controller.json (re-simulated theta*), verify it from the file and write summary.json."""
        from tshc.files.runfiles import machine_info, run_summary, training_doc, write_json

        problem = self.problem
        theta, n_star, p_star, _ = state.best
        if theta is None:
            theta = np.zeros(problem.n_params)
        t_post = time.perf_counter()
        doc = self.write_controller(out / "controller.json", theta, training_doc(self, book))
        allowed = (doc["success"]["import_path"],) if doc["success"]["rule"] == "callable" else ()
        failures = verify_gym_file(out / "controller.json", allow_import=allowed)
        summary = run_summary(self, doc, book, history, compile_s, t_post, theta, n_star, p_star, failures)
        summary.update(
            env_id=problem.env_id,
            workers=self.workers,
            gymnasium_version=doc["gymnasium_version"],
            machine=machine_info(),
        )

        write_json(out / "summary.json", summary)
        return summary


def parse_gym_config(
    doc: dict,
    source: str = "<dict>",
    seed: int | None = None,
    backend: str | None = None,
    precision: str | None = None,
    allow_import: bool | str | Iterable[str] = (),
) -> GymTrainSpec:
    """Validate a ``tshc train`` config with a ``[gym]`` section (docs/gym.md) and build the run.

    Errors are :class:`tshc.files.validate.ValidationError` naming the dotted field. A ``success = {callable =
    "mod:qual"}``
    predicate is imported only when ``allow_import`` names it (``--allow-import mod:qual``) or is True."""
    from tshc.files.validate import ValidationError as ConfigError
    from tshc.files.validate import check_finite as _check_finite
    from tshc.files.validate import int_field as _int
    from tshc.files.validate import keys as _keys
    from tshc.files.validate import section as _section
    from tshc.search.algorithm import TSHCConfig

    if not isinstance(doc, dict):
        raise ConfigError(f"config: expected a table, got {type(doc).__name__}")
    try:
        require_gymnasium()
    except GymnasiumMissingError as e:
        raise ConfigError(f"gym: {e}") from None
    _check_finite(doc, "")
    _keys(doc, "config", GYM_TOP_KEYS)
    g = _section(doc, "gym", GYM_KEYS)
    env_id = g.get("env_id")
    if not isinstance(env_id, str) or not env_id:
        raise ConfigError(f"gym.env_id: {env_id!r} must be a non-empty string, a registered Gymnasium id")
    kwargs = g.get("env_kwargs", {})
    if not isinstance(kwargs, dict):
        raise ConfigError(f"gym.env_kwargs: expected a table, got {type(kwargs).__name__}")
    success: Any = g.get("success", "terminated")
    if isinstance(success, dict):
        _keys(success, "gym.success", ("callable",))
        path = success.get("callable")
        if not isinstance(path, str) or path.count(":") != 1 or not all(path.split(":")):
            raise ConfigError(f"gym.success.callable: {path!r} must be a string module:qualname")
        if not _allowed(path, allow_import):
            raise ConfigError(
                f"gym.success.callable: {path!r} would be imported and run; name it on the command line to allow "
                f"it (--allow-import {path})"
            )
        try:
            success = resolve_import_path(path)
        except (ImportError, AttributeError) as e:
            raise ConfigError(f"gym.success.callable: {path!r} does not import ({e})") from None
    elif not isinstance(success, str):
        raise ConfigError(
            f"gym.success: {success!r} must be 'terminated', 'info:KEY' or a table {{callable = \"module:qualname\"}}"
        )
    elif allow_import and allow_import is not True:
        raise ConfigError("--allow-import: the config's gym.success is not a callable; nothing to import")
    max_steps = g.get("max_steps")
    if max_steps is not None:
        max_steps = _int(g, "max_steps", "gym", 0, *MAX_STEPS_RANGE)
    if ("seeds" in g) == ("tasks" in g):
        raise ConfigError("gym.seeds: give exactly one of gym.seeds = [..] and gym.tasks = [{seed = .., ..}]")
    tasks = []
    if "seeds" in g:
        seeds = g["seeds"]
        if not isinstance(seeds, list) or not seeds:
            raise ConfigError(f"gym.seeds: {seeds!r} must be a non-empty list of integers in [0, 2**63 - 1]")
        for k, s in enumerate(seeds):
            try:
                tasks.append(GymTask(s, None, max_steps))
            except ValueError as e:
                raise ConfigError(f"gym.seeds[{k}]: {e}") from None
    else:
        rows = g["tasks"]
        if not isinstance(rows, list) or not rows:
            raise ConfigError("gym.tasks: must be a non-empty list of tables {seed = .., options = {..}, max_steps}")
        for k, row in enumerate(rows):
            where = f"gym.tasks[{k}]"
            if not isinstance(row, dict):
                raise ConfigError(f"{where}: expected a table, got {type(row).__name__}")
            _keys(row, where, GYM_TASK_KEYS)
            if "seed" not in row:
                raise ConfigError(f"{where}.seed: missing; an integer in [0, 2**63 - 1]")
            try:
                tasks.append(GymTask(row["seed"], row.get("options"), row.get("max_steps", max_steps)))
            except ValueError as e:
                raise ConfigError(f"{where}.{e}") from None
    workers = _int(g, "workers", "gym", 1, 1, 1024)
    t_goal = _int(g, "t_goal", "gym", 1, *MAX_STEPS_RANGE)
    obs_scale = g.get("obs_scale")
    if obs_scale is not None and not isinstance(obs_scale, list):
        raise ConfigError(f"gym.obs_scale: {obs_scale!r} must be a list of numbers > 0")
    net_sec = _section(doc, "network", GYM_NETWORK_KEYS)
    kind = net_sec.get("kind", "mlp")
    if kind not in NETWORK_KINDS:
        raise ConfigError(f"network.kind: {kind!r} is not one of {', '.join(NETWORK_KINDS)}")
    layers = net_sec.get("layers")
    if layers is None:
        raise ConfigError("network.layers: missing; list the sizes [n_observations, hidden..., n_actions]")
    if not isinstance(layers, list) or not all(_is_int(n) and n >= 1 for n in layers):
        raise ConfigError(f"network.layers: {layers!r} must list integer layer sizes, each >= 1")
    try:
        network = make_network(kind, layers)
    except ValueError as e:
        raise ConfigError(str(e)) from None
    try:
        problem = GymProblem(
            env_id=env_id,
            env_kwargs=kwargs,
            tasks=tuple(tasks),
            network=network,
            obs_scale=None if obs_scale is None else tuple(obs_scale),
            success=success,
            t_goal=t_goal,
        )
    except ValueError as e:
        msg = str(e)
        raise ConfigError(msg if msg.startswith("network.") else f"gym.{msg}") from None
    sec = doc.get("tshc", {})
    if not isinstance(sec, dict):
        raise ConfigError(f"tshc: expected a table, got {type(sec).__name__}")
    try:
        tshc = TSHCConfig.from_dict(sec)
    except (ValueError, TypeError) as e:
        raise ConfigError(str(e)) from None
    run = _section(doc, "run", GYM_RUN_KEYS)
    run_seed = _int(run, "seed", "run", 0, 0) if seed is None else seed
    if not (_is_int(run_seed) and run_seed >= 0):
        raise ConfigError(f"seed: {run_seed!r} must be an integer >= 0")
    for name, given, fixed in (
        ("backend", backend if backend is not None else run.get("backend"), BACKEND),
        ("precision", precision if precision is not None else run.get("precision"), PRECISION),
    ):
        if given is not None and given != fixed:
            raise ConfigError(
                f"{name}: {given!r} does not apply to a [gym] config, which always runs {BACKEND}/{PRECISION}; "
                f"leave --{name} out"
            )
    if isinstance(allow_import, bool) or not allow_import:
        allowed: tuple[str, ...] = ()
    else:
        allowed = (allow_import,) if isinstance(allow_import, str) else tuple(allow_import)
    raw = json.loads(json.dumps(doc))
    return GymTrainSpec(
        problem=problem,
        tshc=tshc,
        seed=int(run_seed),
        raw=raw,
        source=source,
        workers=workers,
        allow_import=allowed,
    )
