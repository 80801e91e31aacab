"""Running a :class:`tshc.gym.plant.GymProblem`: one deterministic episode per (candidate, task), in this process or
on a persistent process pool, into the :class:`tshc.engine.EvalResult` that Algorithm 1 selects on.

``run_tshc(problem, cfg, seed, evaluate=GymEvaluator(problem, workers))`` trains a controller for any such env;
every episode starts from its own seeded ``reset``, so the result does not depend on the number of workers."""

from __future__ import annotations

import importlib
import math
import multiprocessing
import os
import pickle
import time
import weakref
from concurrent.futures import ProcessPoolExecutor
from typing import Any

import numpy as np

from tshc.engine import EvalResult
from tshc.files.validate import is_int
from tshc.gym.plant import GymProblem, require_gymnasium


def default_workers() -> int:
    """The CPUs this process may run on (at least 1)."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except (AttributeError, OSError):
        return max(1, os.cpu_count() or 1)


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
        if not (is_int(workers) and workers >= 1):
            raise ValueError(f"workers: {workers!r} must be an integer >= 1")
        if chunk is not None and not (is_int(chunk) and chunk >= 1):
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
