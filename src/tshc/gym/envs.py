"""Gymnasium environments with exactly the semantics §2 / semantics §7 semantics.

* ``tshc/KinematicBicycle-v0`` -- :class:`KinematicBicycleEnv`, default: the Experiment 1 task.
* ``tshc/CartPole-v0`` -- :class:`CartPoleEnv`, default: the swing-up task (:func:`tshc.plants.cartpole.swing_up`).
* ``tshc/KinematicBicycleGoal-v0`` -- :class:`KinematicBicycleGoalEnv`, the goal-conditioned variant for HER.
* ``tshc/Plant-v0`` -- :class:`PlantEnv`, one task of a problem on any plant (sizes from the plant).
* ``tshc/ParkingGoal-v0`` -- :class:`ParkingGoalEnv`, goal-conditioned parking among obstacles (start poses of a
  parking task set, semantics §10 collisions), for HER.

Each env simulates one task of a :class:`tshc.problem.Problem` with the plain-Python reference step
(``tshc.plants.bicycle.reference_step`` / ``tshc.plants.cartpole.reference_step``), so an episode driven by
``problem.network.forward(theta, obs)`` is the trajectory of ``tshc.engine.reference.rollout``.

Spaces are float64: the observation is the problem's feature vector (semantics §4), the action is the network output
``u`` in ``[-1, 1]^n`` (n = 2 for the bicycle, 1 for the cart-pole), clipped, then scaled into the
actuator / VVC window (semantics §2 steps 3-4, semantics §7).

Reward: -1 per step (eq. 3). The reference crash reward is ``-inf``; RL libraries need finite rewards, so the env gives
``crash_reward`` instead, by default ``-(t_max + 1)``: a crashed episode's return is then below that of every
episode without a crash, the ordering ``-inf`` expresses. ``info`` always carries the reference semantics values
(``spec_reward``, ``spec_return``).
"""

from __future__ import annotations

import math
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from tshc.plants import bicycle, cartpole
from tshc.plants.cartpole import CartPoleParams, swing_up
from tshc.problem import Problem
from tshc.problem.features import Features
from tshc.problem.networks import MLP
from tshc.problem.rewards import (
    GoalCounter,
    bicycle_goal_flag,
    cartpole_crash_flag,
    cartpole_goal_flag,
    crash_flag,
    sparse_reward,
    wrap_angle,
)
from tshc.problem.scenarios import EXP1_GOAL, EXP1_START, EXP1_T_MAX, exp1_problem
from tshc.problem.tasks import TaskSet

__all__ = [
    "EXP1_GOAL",
    "EXP1_START",
    "EXP1_T_MAX",
    "CartPoleEnv",
    "KinematicBicycleEnv",
    "KinematicBicycleGoalEnv",
    "ParkingGoalEnv",
    "PlantEnv",
    "cartpole_swing_up_problem",
    "exp1_problem",
    "parking_problem",
]


def cartpole_swing_up_problem(layers: tuple[int, ...] = (5, 64, 64, 1)) -> Problem:
    """The swing-up task (semantics §7 defaults: t_max 500, t_goal 250, 12 deg) with ``cartpole_sincos`` features."""
    return Problem(
        tasks=TaskSet([swing_up()]),
        network=MLP(layers),
        features=Features(name="cartpole_sincos"),
        model=CartPoleParams(),
        model_name="cartpole",
    )


def _box(n: int, low: float = -math.inf, high: float = math.inf) -> spaces.Box:
    return spaces.Box(low=low, high=high, shape=(n,), dtype=np.float64)


class _TshcEnv(gym.Env):
    """Shared episode logic: one task of a problem, reference rewards, goal counter, finite crash penalty."""

    metadata: dict[str, Any] = {"render_modes": []}
    _model_name = ""

    def __init__(self, problem: Problem, task_index: int = 0, crash_reward: float | None = None) -> None:
        if not isinstance(problem, Problem):
            raise TypeError(f"problem: expected a tshc.problem.Problem, got {type(problem).__name__}")
        if self._model_name and problem.model_name != self._model_name:
            raise ValueError(
                f"problem.model_name: {type(self).__name__} needs {self._model_name!r}, got {problem.model_name!r}"
            )
        if not (isinstance(task_index, (int, np.integer)) and 0 <= task_index < problem.n_tasks):
            raise ValueError(f"task_index: {task_index!r} must be an integer in [0, {problem.n_tasks - 1}]")
        self.problem = problem
        self.task_index = int(task_index)
        self.task = problem.tasks[self.task_index]
        if crash_reward is None:
            crash_reward = -(self.task.t_max + 1.0)
        if not (isinstance(crash_reward, (int, float)) and math.isfinite(crash_reward) and crash_reward <= 0):
            raise ValueError(f"crash_reward: {crash_reward!r} must be a finite number <= 0")
        self.crash_reward = float(crash_reward)
        self.n_actions = problem.network.n_out
        self.action_space = _box(self.n_actions, -1.0, 1.0)
        self._z: tuple[float, ...] = self.task.start
        self._done = True

    # -- model-specific hooks -------------------------------------------------------------------------------
    def _select_task(self, options: dict | None) -> None:
        """Pick the episode's task at reset; the single-task envs take no reset options."""
        if options:
            raise ValueError(f"options: {sorted(options)} not understood; this env takes no reset options")

    def _reset_memory(self) -> None:
        """Reset the actuator memory of the model."""

    def _advance(self, u: np.ndarray) -> tuple[tuple[float, ...], float, tuple[float, ...]]:
        """Apply the clipped output ``u``; return ``(z_next, path increment, applied controls)``."""
        raise NotImplementedError

    def _crashed(self, z) -> bool:
        raise NotImplementedError

    def _goal(self, z) -> bool:
        raise NotImplementedError

    def _obs(self):
        raise NotImplementedError

    # -- Gymnasium API --------------------------------------------------------------------------------------
    def reset(self, *, seed: int | None = None, options: dict | None = None):
        """Start the task (deterministic: ``seed`` only seeds ``np_random``; no options are understood)."""
        super().reset(seed=seed)
        self._select_task(options)
        self._z = self.task.start
        self._reset_memory()
        self._counter = GoalCounter(self.task.t_goal)
        self._steps = 0
        self._path = 0.0
        self._ret = 0.0
        self._done = False
        return self._obs(), {"state": np.array(self._z), "steps": 0}

    def _clip_action(self, action) -> np.ndarray:
        a = np.asarray(action, dtype=np.float64).reshape(-1)
        if a.shape != (self.n_actions,):
            raise ValueError(f"action: needs shape ({self.n_actions},), got {np.shape(action)}")
        if not np.all(np.isfinite(a)):
            raise ValueError(f"action: {a.tolist()} entries must be finite (then clipped to [-1, 1])")
        return np.clip(a, -1.0, 1.0)

    def _transition(self, action) -> tuple[bool, bool, bool, dict]:
        """semantics §2 steps 2-9 for one action: returns ``(crashed, goal_flag, solved, info)``."""
        if self._done:
            raise RuntimeError("step() called on a finished episode; call reset() first")
        u = self._clip_action(action)
        z, dp, control = self._advance(u)
        self._z = z
        crashed = self._crashed(z)
        flag = False if crashed else self._goal(z)
        solved = False if crashed else self._counter.update(flag)
        self._steps += 1
        self._path += dp
        r_spec = sparse_reward(crashed)
        self._ret += r_spec
        truncated = not (crashed or solved) and self._steps >= self.task.t_max
        self._done = crashed or solved or truncated
        info = {
            "state": np.array(z),
            "control": np.array(control),
            "action_clipped": u,
            "path_increment": dp,
            "path_length": self._path,
            "goal_flag": bool(flag),
            "crashed": bool(crashed),
            "solved": bool(solved),
            "steps": self._steps,
            "spec_reward": r_spec,
            "spec_return": self._ret,
            "truncated": bool(truncated),
        }
        return crashed, flag, solved, info

    def step(self, action):
        """One reference time step with network output ``action``; reward -1, or ``crash_reward`` on a crash."""
        crashed, _flag, solved, info = self._transition(action)
        reward = self.crash_reward if crashed else -1.0
        return self._obs(), reward, crashed or solved, info["truncated"], info


class KinematicBicycleEnv(_TshcEnv):
    """One task of a kinematic-bicycle problem (semantics §1-4); default: the Experiment 1 task (:func:`exp1_problem`).

    Observation: ``problem.feature_vector(z, goal, (0, u_prev_steer))`` (float64, 4 or 5 entries); action
    ``[u_v, u_delta]``.
    """

    _model_name = "kinematic_bicycle"

    def __init__(self, problem: Problem | None = None, task_index: int = 0, crash_reward: float | None = None) -> None:
        super().__init__(exp1_problem() if problem is None else problem, task_index, crash_reward)
        n = self.problem.network.n_in
        low = np.full(n, -np.inf)
        high = np.full(n, np.inf)
        if self.problem.features.name == "goal_delta_steer":
            low[4], high[4] = -1.0, 1.0
        self.observation_space = spaces.Box(low=low, high=high, dtype=np.float64)

    def _reset_memory(self) -> None:
        self._delta_prev = 0.0
        self._u_prev_steer = 0.0

    def _advance(self, u):
        p = self.problem
        z, self._delta_prev, v_t, dp = bicycle.reference_step(
            self._z, self._delta_prev, u, self.task.goal, p.model, p.vvc
        )
        self._u_prev_steer = float(u[1])
        return z, dp, (v_t, self._delta_prev)

    def _crashed(self, z) -> bool:
        return crash_flag(z, self.task.workspace)

    def _goal(self, z) -> bool:
        return bicycle_goal_flag(z, self.task.goal, self.task.tolerance)

    def _obs(self) -> np.ndarray:
        # a non-finite state only occurs on a crash (the terminal observation); keep the observation in the space
        s = self.problem.feature_vector(self._z, self.task.goal, (0.0, self._u_prev_steer))
        return np.nan_to_num(s, nan=0.0, posinf=1e300, neginf=-1e300)


class CartPoleEnv(_TshcEnv):
    """One task of a cart-pole problem (semantics §7); default: swing-up (:func:`cartpole_swing_up_problem`).

    Observation: the ``cartpole_sincos`` features (float64, 5 entries); action ``[u_force]``. No path length:
    ``path_increment`` is 0 (as in the engine).
    """

    _model_name = "cartpole"

    def __init__(self, problem: Problem | None = None, task_index: int = 0, crash_reward: float | None = None) -> None:
        super().__init__(cartpole_swing_up_problem() if problem is None else problem, task_index, crash_reward)
        sc = self.problem.features.scale
        assert sc is not None  # resolved by Problem
        high = np.array([np.inf, np.inf, 1.0 / sc[2], 1.0 / sc[3], np.inf])
        self.observation_space = spaces.Box(low=-high, high=high, dtype=np.float64)

    def _advance(self, u):
        z, force = cartpole.reference_step(self._z, u, self.problem.model)
        return z, 0.0, (force,)

    def _crashed(self, z) -> bool:
        return cartpole_crash_flag(z, self.problem.model.track_limit)

    def _goal(self, z) -> bool:
        return cartpole_goal_flag(z, self.task.tolerance)

    def _obs(self) -> np.ndarray:
        s = self.problem.feature_vector(self._z, self.task.goal)
        return np.nan_to_num(s, nan=0.0, posinf=1e300, neginf=-1e300)


class PlantEnv(_TshcEnv):
    """One task of a problem on any plant (``tshc/Plant-v0``): the plant's own functions through the plain-Python
    reference (``tshc.engine.reference``), so an episode driven by the network is ``reference.rollout``'s.

    Observation: the problem's feature vector (``n`` entries of the plant's feature); action: one output in
    [-1, 1] per network output (control channels, then gears). ``info["state"]`` has the plant's ``n_state``
    entries, ``info["control"]`` its ``n_control`` applied controls.
    """

    _model_name = ""

    def __init__(self, problem: Problem, task_index: int = 0, crash_reward: float | None = None) -> None:
        from tshc.engine import reference

        super().__init__(problem, task_index, crash_reward)
        self._ref = reference
        self._ctx = reference.plant_context(problem)
        n = self._ctx["feat"].n
        self.observation_space = _box(n)

    def _reset_memory(self) -> None:
        nc = self._ctx["plant"].n_control
        self._u_prev = (0.0,) * nc
        self._a_prev = (0.0,) * nc

    def _advance(self, u):
        ctx, plant = self._ctx, self._ctx["plant"]
        applied = self._ref.apply(ctx, self._z, self.task.goal, self._u_prev, u)
        zn = tuple(float(v) for v in plant.step(tuple(self._z), applied, ctx["p"], ctx["ts"]))
        dp = float(plant.path(tuple(self._z), applied, zn, ctx["p"], ctx["ts"])) if plant.path is not None else 0.0
        self._u_prev, self._a_prev = applied, tuple(float(a) for a in u[: plant.n_control])
        return zn, dp, applied

    def _crashed(self, z) -> bool:
        return self._ref.crashed(self._ctx, z, self.task.workspace)

    def _goal(self, z) -> bool:
        return self._ref.goal_flag(self._ctx, z, self.task.goal, self.task.tolerance)

    def _obs(self) -> np.ndarray:
        s = self._ref.features(self._ctx, self._z, self.task.goal, self._a_prev)
        return np.nan_to_num(s, nan=0.0, posinf=1e300, neginf=-1e300)


_wrap = np.frompyfunc(wrap_angle, 1, 1)


class KinematicBicycleGoalEnv(KinematicBicycleEnv):
    """Goal-conditioned bicycle for hindsight experience replay (``gymnasium.GoalEnv`` convention).

    Dict observation: ``observation`` = the goal-free state ``[x, y, psi, v, delta_prev]`` (a goal-relative
    feature vector would be wrong after HER relabels the goal), ``achieved_goal`` = ``[x, y, psi, v]``,
    ``desired_goal`` = the task goal. Reward = ``compute_reward``: 0 on a step whose goal flag is 1 (eq. 1,
    heading wrapped), -1 otherwise, ``crash_reward`` on a crash. Episodes end as in the plain env (F = 1 for the
    task's own goal, crash, t_max). Caveat: with a VVC the speed window depends on the goal, so a relabelled
    transition is exact only with ``vvc.kind == "none"``.
    """

    def __init__(self, problem: Problem | None = None, task_index: int = 0, crash_reward: float | None = None) -> None:
        super().__init__(problem, task_index, crash_reward)
        self.observation_space = spaces.Dict(
            {"observation": _box(5), "achieved_goal": _box(4), "desired_goal": _box(4)}
        )
        tol = self.task.tolerance
        self._tol = (tol["distance"], tol["heading"], tol["speed"])

    def _obs(self) -> dict:  # type: ignore[override]  # the goal env's observation is a Dict, by design
        z = np.nan_to_num(np.array(self._z, dtype=np.float64), nan=0.0, posinf=1e300, neginf=-1e300)
        return {
            "observation": np.append(z, self._delta_prev),
            "achieved_goal": z,
            "desired_goal": np.array(self.task.goal, dtype=np.float64),
        }

    def goal_flags(self, achieved_goal, desired_goal) -> np.ndarray:
        """Eq. (1) per sample over arrays ``[..., 4]`` (the exact ``bicycle_goal_flag`` arithmetic)."""
        ag = np.asarray(achieved_goal, dtype=np.float64)
        dg = np.asarray(desired_goal, dtype=np.float64)
        if ag.shape[-1:] != (4,) or dg.shape[-1:] != (4,):
            raise ValueError(f"achieved_goal/desired_goal: need a last axis of 4, got {ag.shape} and {dg.shape}")
        e_d = np.hypot(ag[..., 0] - dg[..., 0], ag[..., 1] - dg[..., 1])
        e_psi = np.abs(np.asarray(_wrap(ag[..., 2] - dg[..., 2]), dtype=np.float64))
        e_v = np.abs(ag[..., 3] - dg[..., 3])
        d, h, s = self._tol
        return (e_d <= d) & (e_psi <= h) & (e_v <= s)

    def compute_reward(self, achieved_goal, desired_goal, info) -> np.ndarray | float:
        """0 where the goal flag holds, else -1; ``crash_reward`` where ``info['crashed']`` (dict or array of dicts)."""
        return _goal_reward(self.goal_flags(achieved_goal, desired_goal), info, self.crash_reward)

    def step(self, action):
        crashed, _flag, solved, info = self._transition(action)
        obs = self._obs()
        reward = float(self.compute_reward(obs["achieved_goal"], obs["desired_goal"], info))
        return obs, reward, crashed or solved, info["truncated"], info


def parking_problem(scenario: str = "parallel", nx: int = 5, ny: int = 5, t_max: int = 400) -> Problem:
    """The problem of a parking scenario, :func:`tshc.problem.parking.scenario_problem` (the one Experiment 6
    trains)."""
    from tshc.problem import parking

    return parking.scenario_problem(scenario, nx=nx, ny=ny, t_max=t_max)


def _crash_mask(info) -> bool | np.ndarray:
    """``info['crashed']`` of one info dict, or per entry of an array of them (HER passes a batch)."""
    if isinstance(info, dict):
        return bool(info.get("crashed", False))
    if info is None:
        return False
    infos = np.asarray(info, dtype=object)
    return np.array([bool(i.get("crashed", False)) for i in infos.ravel()]).reshape(infos.shape)


def _goal_reward(flags: np.ndarray, info, crash_reward: float) -> np.ndarray | float:
    """0 where the goal flag holds, else -1; ``crash_reward`` where the info says crashed."""
    r = np.where(flags, 0.0, -1.0)
    r = np.where(_crash_mask(info), crash_reward, r)
    return float(r) if np.ndim(r) == 0 else r


class ParkingGoalEnv(PlantEnv):
    """Goal-conditioned parking among static obstacles (``tshc/ParkingGoal-v0``), for hindsight experience replay.

    Built from a parking problem (default: :func:`parking_problem` of ``scenario``, :mod:`tshc.problem.parking`): every
    episode drives the kinematic bicycle from one start pose of the task set. ``task_index=None`` (default) draws
    the start pose uniformly from the task set at every reset (``np_random``, so ``reset(seed=...)`` fixes the
    sequence); an integer fixes the task; ``reset(options={"task_index": k})`` picks task ``k`` for one episode.

    One step is the step of ``tshc.engine.reference.rollout``: the network output ``u`` in [-1, 1]^2 is clipped and
    mapped onto the speed / steering windows (absolute limits, the problem's VVC, rate limits), the plant's Euler
    step moves the car, and the crash test is ``reference.crashed`` with the task's obstacles (semantics §10: the
    footprint touching an obstacle anywhere on the step, leaving the workspace or a non-finite state). A crash ends
    the episode with reward ``crash_reward`` (default ``-(t_max + 1)``).

    Dict observation: ``observation`` = ``[x, y, psi, v, delta_prev]`` (the state and the steering angle applied
    on the last step; goal-free, so that a relabelled goal stays consistent), ``achieved_goal`` = ``[x, y, psi,
    v]``, ``desired_goal`` = the task's goal pose and speed. Reward (:meth:`compute_reward`): 0 on a step whose
    state is within the tolerances of the desired goal (distance, wrapped heading, speed; the plant's goal test),
    -1 otherwise. Success (``info["is_success"]``, the episode ends) is the certificate's test: the goal flag on
    ``t_goal`` consecutive steps. With a VVC the speed window depends on the desired goal, so a relabelled
    transition is exact only where the window is the same for both goals (outside the VVC radius of each).

    ``collision``: ``"reference"`` (default) tests the footprint with the plain-Python functions of
    :mod:`tshc.problem.geometry` (``reference.crashed``); ``"numba"`` runs the same functions compiled by numba (the
    engine kernel's copy, :func:`tshc.problem.geometry.jitted`), about three times faster per step.
    """

    COLLISION_MODES = ("reference", "numba")

    metadata: dict[str, Any] = {"render_modes": []}

    def __init__(
        self,
        problem: Problem | None = None,
        task_index: int | None = None,
        crash_reward: float | None = None,
        scenario: str = "parallel",
        collision: str = "reference",
    ) -> None:
        if collision not in self.COLLISION_MODES:
            raise ValueError(f"collision: {collision!r} is not one of {', '.join(self.COLLISION_MODES)}")
        if problem is None:
            problem = parking_problem(scenario)
        if not isinstance(problem, Problem):
            raise TypeError(f"problem: expected a tshc.problem.Problem, got {type(problem).__name__}")
        if problem.plant.name != "kinematic_bicycle":
            raise ValueError(
                f"problem.model_name: ParkingGoalEnv needs 'kinematic_bicycle', got {problem.plant.name!r}"
            )
        if any(t.perturbation is not None for t in problem.tasks):
            raise ValueError(
                "problem.tasks: ParkingGoalEnv simulates the nominal plant; a task with a perturbation is not supported"
            )
        tols = {tuple(sorted(t.tolerance.items())) for t in problem.tasks}
        if len(tols) != 1:
            raise ValueError("problem.tasks: every task needs the same tolerance (compute_reward has one goal test)")
        if crash_reward is None:
            crash_reward = -(max(t.t_max for t in problem.tasks) + 1.0)
        self._random_task = task_index is None
        super().__init__(problem, 0 if task_index is None else task_index, crash_reward)
        self.observation_space = spaces.Dict(
            {"observation": _box(5), "achieved_goal": _box(4), "desired_goal": _box(4)}
        )
        tol = self.task.tolerance
        self._tol = tuple(float(tol[k]) for k in self.problem.plant.tolerance_keys)
        self._obstacles: dict[int, tuple | None] = {}
        self.collision = collision
        self._sweep = None
        if collision == "numba":
            from tshc.problem.geometry import jitted

            self._sweep = jitted()["sweep_hits"]
        self._obst = self._obstacle_context(self.task_index)
        if self._sweep is not None and self._obst is not None:
            (ix, iy, ip), (ov, on, oc, npo, body, corners) = self._obst
            z0 = self.task.start  # compile now (numba compiles on the first call), not inside a timed episode
            self._sweep(z0[ix], z0[iy], z0[ip], z0[ix], z0[iy], z0[ip], 0, ov, on, oc, npo, body, corners)
        self._z_prev: tuple[float, ...] = self.task.start

    def _obstacle_context(self, k: int) -> tuple | None:
        if k not in self._obstacles:
            self._obstacles[k] = self._ref.obstacle_context(self.problem, k)
        return self._obstacles[k]

    def _select_task(self, options: dict | None) -> None:
        opts = dict(options or {})
        k = opts.pop("task_index", None)
        if opts:
            raise ValueError(f"options: {sorted(opts)} not understood; the only reset option is 'task_index'")
        n = self.problem.n_tasks
        if k is None:
            k = int(self.np_random.integers(n)) if self._random_task else self.task_index
        elif not (isinstance(k, (int, np.integer)) and not isinstance(k, bool) and 0 <= k < n):
            raise ValueError(f"options['task_index']: {k!r} must be an integer in [0, {n - 1}]")
        self.task_index = int(k)
        self.task = self.problem.tasks[self.task_index]
        self._obst = self._obstacle_context(self.task_index)

    def _advance(self, u):
        self._z_prev = self._z
        return super()._advance(u)

    def _crashed(self, z) -> bool:
        if self._sweep is None or self._obst is None:
            return self._ref.crashed(self._ctx, z, self.task.workspace, self._obst, self._z_prev)
        if self._ref.crashed(self._ctx, z, self.task.workspace, None, self._z_prev):
            return True  # non-finite, outside the workspace or the plant's crash hook: no footprint test needed
        (ix, iy, ip), (ov, on, oc, npo, body, corners) = self._obst
        zp = self._z_prev
        return bool(self._sweep(zp[ix], zp[iy], zp[ip], z[ix], z[iy], z[ip], 0, ov, on, oc, npo, body, corners))

    def _obs(self) -> dict:  # type: ignore[override]  # the goal env's observation is a Dict, by design
        z = np.nan_to_num(np.array(self._z, dtype=np.float64), nan=0.0, posinf=1e300, neginf=-1e300)
        return {
            "observation": np.append(z, float(self._u_prev[1])),
            "achieved_goal": z,
            "desired_goal": np.array(self.task.goal, dtype=np.float64),
        }

    def goal_flags(self, achieved_goal, desired_goal) -> np.ndarray:
        """The plant's goal test per sample over arrays ``[..., 4]``: distance ``sqrt(dx^2 + dy^2)``, heading
        error wrapped to [-pi, pi), speed error, each within its tolerance (non-strict; the same arithmetic)."""
        ag = np.asarray(achieved_goal, dtype=np.float64)
        dg = np.asarray(desired_goal, dtype=np.float64)
        if ag.shape[-1:] != (4,) or dg.shape[-1:] != (4,):
            raise ValueError(f"achieved_goal/desired_goal: need a last axis of 4, got {ag.shape} and {dg.shape}")
        gx, gy = ag[..., 0] - dg[..., 0], ag[..., 1] - dg[..., 1]
        e = ag[..., 2] - dg[..., 2]
        e = e - 2.0 * math.pi * np.floor((e + math.pi) / (2.0 * math.pi))
        d, h, s = self._tol
        return (np.sqrt(gx * gx + gy * gy) <= d) & (np.abs(e) <= h) & (np.abs(ag[..., 3] - dg[..., 3]) <= s)

    def compute_reward(self, achieved_goal, desired_goal, info) -> np.ndarray | float:
        """0 where the goal flag holds, else -1; ``crash_reward`` where ``info['crashed']`` (dict or array of dicts)."""
        return _goal_reward(self.goal_flags(achieved_goal, desired_goal), info, self.crash_reward)

    def step(self, action):
        crashed, _flag, solved, info = self._transition(action)
        info["is_success"] = bool(solved)
        info["task_index"] = self.task_index
        obs = self._obs()
        reward = float(self.compute_reward(obs["achieved_goal"], obs["desired_goal"], info))
        return obs, reward, crashed or solved, info["truncated"], info


def _register() -> None:
    for env_id, cls in (
        ("tshc/KinematicBicycle-v0", "KinematicBicycleEnv"),
        ("tshc/CartPole-v0", "CartPoleEnv"),
        ("tshc/KinematicBicycleGoal-v0", "KinematicBicycleGoalEnv"),
        ("tshc/Plant-v0", "PlantEnv"),
        ("tshc/ParkingGoal-v0", "ParkingGoalEnv"),
    ):
        if env_id not in gym.registry:
            gym.register(id=env_id, entry_point=f"tshc.gym.envs:{cls}")


_register()
