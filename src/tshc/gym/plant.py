"""Any Gymnasium environment as a TSHC plant: a :class:`GymProblem` names a registered env (Box actions), its tasks
(:class:`GymTask`: reset seeds and options), a network, the observation scaling and a success rule.

This is the slow path, one Python episode per (candidate, task): :mod:`tshc.gym.evaluator` runs the episodes (in a
process pool), :mod:`tshc.gym.certificate` writes and verifies the gym controller file, :mod:`tshc.gym.config`
reads a ``[gym]`` config and :mod:`tshc.gym.train` is its ``tshc train`` run; :mod:`tshc.gym` exports them all.

Semantics (docs/gym.md): ``solved`` = the success rule held for ``t_goal`` consecutive steps; ``steps`` = env steps
taken; ``path`` P = ``-steps`` (so among full solvers, Algorithm 1 step 25 prefers the fewest steps); ``ret`` J =
the sum of the env's rewards (what step 29 ranks partial solutions by); ``final_state`` = the last observation,
flattened. gymnasium is imported only when a Gym problem is built, never when this package is imported.
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from tshc.files.validate import is_int, is_num
from tshc.gym.success import check_success
from tshc.problem.networks import MLP, RecurrentNet

GYM_EXTRA = "pip install 'tshc[gym]'"
#: Seeds Gymnasium accepts for ``reset(seed=...)``.
SEED_RANGE = (0, 2**63 - 1)
MAX_STEPS_RANGE = (1, 10_000_000)


class GymnasiumMissingError(ImportError):
    """gymnasium is not installed; the message names the extra that installs it."""


def require_gymnasium() -> Any:
    """``import gymnasium``, or :class:`GymnasiumMissingError` naming the ``gym`` extra."""
    try:
        import gymnasium
    except ImportError as e:
        raise GymnasiumMissingError(
            f"gymnasium is not installed: Gymnasium plants need the gym extra ({GYM_EXTRA}); {e}"
        ) from None
    return gymnasium


def _json_copy(v: Any, where: str) -> Any:
    """A JSON round trip of ``v`` (what a controller file records), or ValueError naming ``where``."""
    try:
        return json.loads(json.dumps(v, allow_nan=False))
    except (TypeError, ValueError) as e:
        raise ValueError(f"{where}: {v!r} must be JSON data (tables, strings, numbers, booleans, lists): {e}") from None


@dataclass(frozen=True)
class GymTask:
    """One deterministic episode: ``env.reset(seed=seed, options=options)``, at most ``max_steps`` steps.

    ``max_steps=None`` means the env's own ``max_episode_steps`` (resolved by :class:`GymProblem`)."""

    seed: int
    options: dict | None = None
    max_steps: int | None = None

    def __post_init__(self) -> None:
        lo, hi = SEED_RANGE
        if not (is_int(self.seed) and lo <= self.seed <= hi):
            raise ValueError(f"seed: {self.seed!r} must be an integer in [0, 2**63 - 1]")
        object.__setattr__(self, "seed", int(self.seed))
        if self.options is not None:
            if not isinstance(self.options, dict):
                raise ValueError(f"options: {self.options!r} must be a table (dict) or None")
            object.__setattr__(self, "options", _json_copy(self.options, "options"))
        if self.max_steps is not None:
            lo, hi = MAX_STEPS_RANGE
            if not (is_int(self.max_steps) and lo <= self.max_steps <= hi):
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
        rule, _ = check_success(self.success)
        if not (is_int(self.t_goal) and MAX_STEPS_RANGE[0] <= self.t_goal <= MAX_STEPS_RANGE[1]):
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
            ok = ok and all(is_num(v) and math.isfinite(v) and v > 0 for v in s)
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
        return check_success(self.success)

    def make_env(self) -> Any:
        """A fresh env, ``gymnasium.make(env_id, **env_kwargs)``."""
        return require_gymnasium().make(self.env_id, **self.env_kwargs)
