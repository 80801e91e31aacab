"""Gymnasium environments on the plant's own functions (semantics §2), one path for every plant.

* ``tshc/Plant-v0`` -- :class:`PlantEnv`, one task of a problem on any plant (sizes from the plant).
* ``tshc/KinematicBicycle-v0`` -- :class:`KinematicBicycleEnv`: :class:`PlantEnv` on the Experiment 1 task.
* ``tshc/CartPole-v0`` -- :class:`CartPoleEnv`: :class:`PlantEnv` on the swing-up task
  (`swing_up` of the cart-pole plant).
* ``tshc/PlantGoal-v0`` -- :class:`PlantGoalEnv`, the goal-conditioned variant for HER, on any plant.
* ``tshc/KinematicBicycleGoal-v0`` -- :class:`KinematicBicycleGoalEnv`: :class:`PlantGoalEnv` on the Experiment 1
  task.
* ``tshc/ParkingGoal-v0`` -- :class:`ParkingGoalEnv`, goal-conditioned parking among obstacles (start poses of a
  parking task set, semantics §10 collisions), for HER.

Each env simulates one task of a :class:`tshc.problem.Problem` with the plain-Python reference helpers
(:mod:`tshc.engine.reference`: the plant's features, windows, step, path, crash and goal tests), so an episode
driven by the network is the trajectory of ``tshc.engine.reference.rollout``, bit for bit.

Spaces are float64: the observation is the problem's feature vector (semantics §4), the action is the network output
``u`` in ``[-1, 1]^n`` (one per control channel, then the gear outputs), clipped, then scaled into each channel's
window (semantics §2 steps 3-4).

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

from tshc.engine import reference as ref
from tshc.plants import cartpole as pole  # the swing-up env's plant
from tshc.problem import Problem
from tshc.problem.features import Features
from tshc.problem.networks import MLP
from tshc.problem.rewards import GoalCounter, sparse_reward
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
    "PlantGoalEnv",
    "exp1_problem",
    "parking_problem",
    "swing_up_problem",
]


def swing_up_problem(layers: tuple[int, ...] = (5, 64, 64, 1)) -> Problem:
    """The cart-pole's swing-up task (semantics §7 defaults: t_max 500, t_goal 250, 12 deg) with the plant's
    feature vector (sin and cos of the pole angle)."""
    plant = pole.PLANT
    return Problem(
        tasks=TaskSet([pole.swing_up()]),
        network=MLP(layers),
        features=Features(name=next(iter(plant.features))),
        model=plant.params(),
        model_name=plant.name,
    )


def parking_problem(scenario: str = "parallel", nx: int = 5, ny: int = 5, t_max: int = 400) -> Problem:
    """The problem of a parking scenario, :func:`tshc.problem.parking.scenario_problem` (the one Experiment 6
    trains)."""
    from tshc.problem import parking

    return parking.scenario_problem(scenario, nx=nx, ny=ny, t_max=t_max)


def _box(n: int, low: float = -math.inf, high: float = math.inf) -> spaces.Box:
    return spaces.Box(low=low, high=high, shape=(n,), dtype=np.float64)


def _finite(a) -> np.ndarray:
    """A non-finite state only occurs on a crash (the terminal observation); keep the observation in the space."""
    return np.nan_to_num(np.asarray(a, dtype=np.float64), nan=0.0, posinf=1e300, neginf=-1e300)


class PlantEnv(gym.Env):
    """One task of a problem on any plant (``tshc/Plant-v0``): the plant's own functions through the plain-Python
    reference (``tshc.engine.reference``), so an episode driven by the network is ``reference.rollout``'s.

    Observation: the problem's feature vector (``n`` entries of the plant's feature); action: one output in
    [-1, 1] per network output (control channels, then gears). ``info["state"]`` has the plant's ``n_state``
    entries, ``info["control"]`` its ``n_control`` applied controls. A task's obstacles (semantics §10) end the
    episode with a crash when the footprint touches one on a step. ``problem=None``: :meth:`default_problem`
    (the registered envs' task; :class:`PlantEnv` has none).
    """

    metadata: dict[str, Any] = {"render_modes": []}

    def __init__(self, problem: Problem | None = None, task_index: int = 0, crash_reward: float | None = None) -> None:
        if problem is None:
            problem = self.default_problem()
        if not isinstance(problem, Problem):
            raise TypeError(f"problem: expected a tshc.problem.Problem, got {type(problem).__name__}")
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
        self._ctx = ref.plant_context(problem)
        self.plant = self._ctx["plant"]
        self.observation_space = _box(self._ctx["feat"].n)
        self._obstacles: dict[int, tuple | None] = {}
        self._obst = self._obstacle_context(self.task_index)
        self._z: tuple[float, ...] = tuple(self.task.start)
        self._z_prev: tuple[float, ...] = self._z
        self._done = True

    @classmethod
    def default_problem(cls) -> Problem:
        """The problem an env built without one simulates."""
        raise TypeError(f"problem: {cls.__name__} needs a tshc.problem.Problem")

    def _obstacle_context(self, k: int) -> tuple | None:
        if k not in self._obstacles:
            self._obstacles[k] = ref.obstacle_context(self.problem, k)
        return self._obstacles[k]

    def _select_task(self, options: dict | None) -> None:
        """Pick the episode's task at reset; the single-task envs take no reset options."""
        if options:
            raise ValueError(f"options: {sorted(options)} not understood; this env takes no reset options")

    # -- Gymnasium API --------------------------------------------------------------------------------------
    def reset(self, *, seed: int | None = None, options: dict | None = None):
        """Start the task (deterministic: ``seed`` only seeds ``np_random``)."""
        super().reset(seed=seed)
        self._select_task(options)
        self._z = self._z_prev = tuple(self.task.start)
        nc = self.plant.n_control
        self._u_prev: tuple[float, ...] = (0.0,) * nc
        self._a_prev: tuple[float, ...] = (0.0,) * nc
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

    def _advance(self, u: np.ndarray) -> tuple[tuple[float, ...], float, tuple[float, ...]]:
        """semantics §2 steps 3-6 for the clipped output ``u``: ``(z_next, path increment, applied controls)``."""
        ctx, plant, z = self._ctx, self.plant, self._z
        applied = ref.apply(ctx, z, self.task.goal, self._u_prev, u)
        zn = tuple(float(v) for v in plant.step(z, applied, ctx["p"], ctx["ts"]))
        dp = float(plant.path(z, applied, zn, ctx["p"], ctx["ts"])) if plant.path is not None else 0.0
        self._u_prev, self._a_prev = applied, tuple(float(a) for a in u[: plant.n_control])
        return zn, dp, applied

    def _crashed(self, z) -> bool:
        return ref.crashed(self._ctx, z, self.task.workspace, self._obst, self._z_prev)

    def _goal(self, z) -> bool:
        return ref.goal_flag(self._ctx, z, self.task.goal, self.task.tolerance)

    def _obs(self):
        return _finite(ref.features(self._ctx, self._z, self.task.goal, self._a_prev))

    def _transition(self, action) -> tuple[bool, bool, bool, dict]:
        """semantics §2 steps 2-9 for one action: returns ``(crashed, goal_flag, solved, info)``."""
        if self._done:
            raise RuntimeError("step() called on a finished episode; call reset() first")
        u = self._clip_action(action)
        self._z_prev = self._z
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


class KinematicBicycleEnv(PlantEnv):
    """``tshc/KinematicBicycle-v0``: :class:`PlantEnv`, by default on the Experiment 1 task (:func:`exp1_problem`)."""

    @classmethod
    def default_problem(cls) -> Problem:
        return exp1_problem()


class CartPoleEnv(PlantEnv):
    """``tshc/CartPole-v0``: :class:`PlantEnv`, by default on swing-up (:func:`swing_up_problem`)."""

    @classmethod
    def default_problem(cls) -> Problem:
        return swing_up_problem()


def _crash_mask(info) -> bool | np.ndarray:
    """``info['crashed']`` of one info dict, or per entry of an array of them (HER passes a batch)."""
    if isinstance(info, dict):
        return bool(info.get("crashed", False))
    if info is None:
        return False
    infos = np.asarray(info, dtype=object)
    return np.array([bool(i.get("crashed", False)) for i in infos.ravel()]).reshape(infos.shape)


class PlantGoalEnv(PlantEnv):
    """Goal-conditioned :class:`PlantEnv` for hindsight experience replay (``gymnasium.GoalEnv`` convention,
    ``tshc/PlantGoal-v0``).

    Dict observation: ``observation`` = the goal-free state and the last applied value of every channel that does
    not set a state (the bicycle: ``[x, y, psi, v, delta_prev]``; a goal-relative feature vector would be wrong
    after HER relabels the goal), ``achieved_goal`` = the state, ``desired_goal`` = the task goal. Reward =
    :meth:`compute_reward`: 0 on a step whose state passes the plant's goal test for the desired goal (the task's
    tolerances), -1 otherwise, ``crash_reward`` on a crash. Episodes end as in the plain env (F = 1 for the
    task's own goal, crash, t_max). Caveat: where a window hook reads the goal (the bicycle's VVC), a relabelled
    transition is exact only where the window is the same for both goals.
    """

    def __init__(self, problem: Problem | None = None, task_index: int = 0, crash_reward: float | None = None) -> None:
        super().__init__(problem, task_index, crash_reward)
        n = self.plant.n_state
        self._memory = tuple(k for k, c in enumerate(self.plant.controls) if c.prev_state is None)
        self.observation_space = spaces.Dict(
            {"observation": _box(n + len(self._memory)), "achieved_goal": _box(n), "desired_goal": _box(n)}
        )

    def _obs(self) -> dict:  # the goal env's observation is a Dict, by design
        z = _finite(self._z)
        return {
            "observation": np.append(z, [self._u_prev[k] for k in self._memory]),
            "achieved_goal": z,
            "desired_goal": np.array(self.task.goal, dtype=np.float64),
        }

    def goal_flags(self, achieved_goal, desired_goal) -> np.ndarray:
        """The plant's goal test (``tshc.engine.reference.goal_flag``, the task's tolerances) per sample over
        arrays ``[..., n_state]``."""
        ag = np.asarray(achieved_goal, dtype=np.float64)
        dg = np.asarray(desired_goal, dtype=np.float64)
        n = self.plant.n_state
        if ag.shape[-1:] != (n,) or dg.shape[-1:] != (n,):
            raise ValueError(f"achieved_goal/desired_goal: need a last axis of {n}, got {ag.shape} and {dg.shape}")
        a2, d2 = np.broadcast_arrays(ag, dg)
        shape = a2.shape[:-1]
        a2, d2 = a2.reshape(-1, n), d2.reshape(-1, n)
        tol = self.task.tolerance
        flags = [ref.goal_flag(self._ctx, tuple(a), tuple(d), tol) for a, d in zip(a2, d2, strict=True)]
        return np.array(flags, dtype=bool).reshape(shape)

    def compute_reward(self, achieved_goal, desired_goal, info) -> np.ndarray | float:
        """0 where the goal flag holds, else -1; ``crash_reward`` where ``info['crashed']`` (dict or array of dicts)."""
        r = np.where(self.goal_flags(achieved_goal, desired_goal), 0.0, -1.0)
        r = np.where(_crash_mask(info), self.crash_reward, r)
        return float(r) if np.ndim(r) == 0 else r

    def step(self, action):
        crashed, _flag, solved, info = self._transition(action)
        obs = self._obs()
        reward = float(self.compute_reward(obs["achieved_goal"], obs["desired_goal"], info))
        return obs, reward, crashed or solved, info["truncated"], info


class KinematicBicycleGoalEnv(PlantGoalEnv):
    """``tshc/KinematicBicycleGoal-v0``: :class:`PlantGoalEnv`, by default on the Experiment 1 task."""

    @classmethod
    def default_problem(cls) -> Problem:
        return exp1_problem()


class ParkingGoalEnv(PlantGoalEnv):
    """Goal-conditioned parking among static obstacles (``tshc/ParkingGoal-v0``), for hindsight experience replay.

    Built from a parking problem (default: :func:`parking_problem` of ``scenario``, :mod:`tshc.problem.parking`) on
    a plant with a footprint (``Plant.pose_states``): every episode drives from one start pose of the task set.
    ``task_index=None`` (default) draws the start pose uniformly from the task set at every reset (``np_random``,
    so ``reset(seed=...)`` fixes the sequence); an integer fixes the task; ``reset(options={"task_index": k})``
    picks task ``k`` for one episode.

    One step is the step of ``tshc.engine.reference.rollout`` (:class:`PlantEnv`); the crash test is
    ``reference.crashed`` with the task's obstacles (semantics §10: the footprint touching an obstacle anywhere on
    the step, leaving the workspace or a non-finite state). A crash ends the episode with reward ``crash_reward``
    (default ``-(t_max + 1)`` of the longest task). Observation and reward as :class:`PlantGoalEnv` (the bicycle:
    ``[x, y, psi, v, delta_prev]``, the parked pose and speed as the desired goal); success
    (``info["is_success"]``, the episode ends) is the certificate's test: the goal flag on ``t_goal`` consecutive
    steps. Every task needs the same tolerance (one goal test for :meth:`compute_reward`).

    ``collision``: ``"reference"`` (default) tests the footprint with the plain-Python functions of
    :mod:`tshc.problem.geometry` (``reference.crashed``); ``"numba"`` runs the same functions compiled by numba (the
    engine kernel's copy, :func:`tshc.problem.geometry.jitted`), about three times faster per step.
    """

    COLLISION_MODES = ("reference", "numba")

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
        if problem.plant.pose_states is None:
            raise ValueError(
                f"problem.model_name: ParkingGoalEnv needs a plant with a footprint (Plant.pose_states), "
                f"{problem.plant.name} has none"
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
        self.collision = collision
        self._sweep = None
        if collision == "numba":
            from tshc.problem.geometry import jitted

            self._sweep = jitted()["sweep_hits"]
        if self._sweep is not None and self._obst is not None:
            (ix, iy, ip), (ov, on, oc, npo, body, corners) = self._obst
            z0 = self.task.start  # compile now (numba compiles on the first call), not inside a timed episode
            self._sweep(z0[ix], z0[iy], z0[ip], z0[ix], z0[iy], z0[ip], 0, ov, on, oc, npo, body, corners)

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

    def _crashed(self, z) -> bool:
        if self._sweep is None or self._obst is None:
            return super()._crashed(z)
        if ref.crashed(self._ctx, z, self.task.workspace, None, self._z_prev):
            return True  # non-finite, outside the workspace or the plant's crash hook: no footprint test needed
        (ix, iy, ip), (ov, on, oc, npo, body, corners) = self._obst
        zp = self._z_prev
        return bool(self._sweep(zp[ix], zp[iy], zp[ip], z[ix], z[iy], z[ip], 0, ov, on, oc, npo, body, corners))

    def step(self, action):
        obs, reward, terminated, truncated, info = super().step(action)
        info["is_success"] = bool(info["solved"])
        info["task_index"] = self.task_index
        return obs, reward, terminated, truncated, info


def _register() -> None:
    for env_id, cls in (
        ("tshc/Plant-v0", "PlantEnv"),
        ("tshc/KinematicBicycle-v0", "KinematicBicycleEnv"),
        ("tshc/CartPole-v0", "CartPoleEnv"),
        ("tshc/PlantGoal-v0", "PlantGoalEnv"),
        ("tshc/KinematicBicycleGoal-v0", "KinematicBicycleGoalEnv"),
        ("tshc/ParkingGoal-v0", "ParkingGoalEnv"),
    ):
        if env_id not in gym.registry:
            gym.register(id=env_id, entry_point=f"tshc.gym.envs:{cls}")


_register()
