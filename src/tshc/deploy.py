"""Online use of a trained controller (SPEC 2 steps 1-4) and its goal tuples (SPEC 8).

``Controller.act`` turns a measured state and a goal into the controls ``[v_t, delta_t]`` to apply, keeping
the actuator memory (and a recurrent controller's state, reset by ``reset``: Alg. 1 step 11) itself;
``Controller.simulate`` drives a stored task closed-loop through ``act`` and the
kinematic bicycle (SPEC 2 step 5), which reproduces the engine's trajectory.
"""

from __future__ import annotations

import math
import os
from collections.abc import Sequence

import numpy as np

from tshc.constraints import clip, scale_output
from tshc.controller_file import problem_from_dict
from tshc.models import bicycle
from tshc.models.bicycle import euler_step
from tshc.problem import Problem
from tshc.rewards import GoalCounter, bicycle_goal_flag, crash_flag, wrap_angle

#: Default weight of the wrapped heading difference in ``for_setpoint``: metres per radian.
HEADING_WEIGHT = 1.0


def mirror_state(z: Sequence[float]) -> list[float]:
    """Reflect a vehicle state or goal about the x axis: (x, y, psi, v) -> (x, -y, -psi, v) (paper Sect. IV-C).

    The bicycle model is symmetric under this reflection with the steering negated, so a controller trained on
    psi_goal in [0, 180] deg serves (180, 360) deg by mirroring."""
    return [float(z[0]), -float(z[1]), -float(z[2]), *(float(c) for c in z[3:])]


#: The model's Euler step with given applied controls (SPEC 2 steps 5-6), re-exported for online use.
apply_controls = euler_step


class Controller:
    """A trained controller: ``reset(start)``, then ``act(state, goal)`` once per sampling time ``ts``."""

    def __init__(self, problem: Problem, theta: np.ndarray, goal_tuples: Sequence[dict] = ()) -> None:
        self.problem = problem
        self.theta = np.asarray(theta, dtype=np.float64).copy()
        if self.theta.shape != (problem.n_params,):
            raise ValueError(f"theta: needs {problem.n_params} entries, got shape {list(self.theta.shape)}")
        self.goal_tuples = [
            {
                "task": g.get("task"),
                "intended": np.array(g["intended"], dtype=np.float64),
                "reached": np.array(g["reached"], dtype=np.float64),
            }
            for g in goal_tuples
        ]
        self.delta_prev = 0.0
        self.v_prev = 0.0
        self.u_prev_steer = 0.0
        self.mirror = False
        self.net_state = problem.network.initial_state()
        self.gear: int | None = None  # the gear the last act selected (None: no gear channel)
        self._setpoint: tuple[float, ...] | None = None
        self._goal: np.ndarray | None = None
        self._ready = False

    @classmethod
    def from_dict(cls, doc: dict) -> Controller:
        """From a ``tshc-controller/1`` document (SPEC 8)."""
        problem, theta = problem_from_dict(doc)
        if problem.model_name != "kinematic_bicycle":
            raise ValueError(
                f"model.name: the online Controller supports kinematic_bicycle so far, not {problem.model_name!r}"
            )
        return cls(problem, theta, doc.get("goal_tuples") or ())

    @classmethod
    def load(cls, path: str | os.PathLike) -> Controller:
        """From a controller file (SPEC 8). A partitioned file (``tshc-partition/1``, issue 9) gives a
        :class:`tshc.partition.PartitionedController`, which has this online interface with a dispatcher."""
        from tshc.partition import load_any

        return load_any(path)  # type: ignore[return-value]

    @property
    def ts(self) -> float:
        """Sampling time: call ``act`` once every ``ts`` seconds."""
        return self.problem.model.ts

    def reset(self, start_state: Sequence[float], mirror: bool = False) -> None:
        """Start an episode (SPEC 1): ``delta_prev = 0``, previous steering output 0, ``v_prev = start v``, and
        a recurrent network's state (c, h) zero (Alg. 1 step 11).

        ``mirror`` serves the episode by control mirroring (paper Sect. IV-C): ``act`` reflects state and goal
        (y -> -y, psi -> -psi) before the network and negates the steering it returns.
        """
        self.delta_prev = 0.0
        self.u_prev_steer = 0.0
        self.net_state = self.problem.network.initial_state()
        self.v_prev = float(start_state[3])
        self.mirror = bool(mirror)
        self._setpoint: tuple[float, ...] | None = None
        self._goal: np.ndarray | None = None
        self._ready = True

    def act(self, state: Sequence[float], goal: Sequence[float]) -> np.ndarray:
        """Controls ``[v_t, delta_t]`` for ``state = [x, y, psi, v]`` and ``goal`` (SPEC 2 steps 1-4).

        Features use the measured state; the speed rate window uses the actuator memory ``v_prev`` (the last
        commanded speed), which equals the state's speed in simulation. The memory (and a recurrent network's
        state) then advances. In a mirrored episode the memory lives in the network's (reflected) frame; a
        recurrent state is carried unchanged across a mirror switch in :meth:`act_setpoint` (it has no reflection).
        """
        if not self._ready:
            raise RuntimeError("Controller.act: call reset(start_state) first")
        if self.mirror:
            state, goal = mirror_state(state), mirror_state(goal)
        p = self.problem
        s = p.features(state, goal, self.u_prev_steer)  # step 1
        u, self.net_state = p.network.step(self.theta, s, self.net_state)  # step 2 (recurrent state carried)
        z_mem = (state[0], state[1], state[2], self.v_prev)
        self.gear = p.model.gear_of(u) if p.model.gears else None  # the gear channel's argmax (issue 7)
        lo_v, hi_v, lo_d, hi_d = bicycle.windows(z_mem, self.delta_prev, goal, p.model, p.vvc, self.gear)  # step 3
        v_t = scale_output(clip(float(u[0]), -1.0, 1.0), lo_v, hi_v)  # step 4
        delta_t = scale_output(clip(float(u[1]), -1.0, 1.0), lo_d, hi_d)
        self.v_prev, self.delta_prev, self.u_prev_steer = v_t, delta_t, float(u[1])
        return np.array([v_t, -delta_t if self.mirror else delta_t])

    def plan(self, setpoint: Sequence[float], heading_weight: float = HEADING_WEIGHT) -> tuple[np.ndarray, bool]:
        """``(goal, mirror)`` for an arbitrary setpoint ``[x, y, psi, v]`` given relative to the start pose.

        Setpoints with psi in (180, 360) deg (i.e. wrap(psi) < 0) are mirrored into the trained half (paper
        Sect. IV-C); the nearest reached goal of a goal tuple (:meth:`for_setpoint`) picks the intended goal,
        returned in the real frame. Pass ``goal`` to :meth:`act` after ``reset(start, mirror=mirror)``.
        """
        mirror = wrap_angle(float(setpoint[2])) < 0.0
        z = mirror_state(setpoint) if mirror else list(setpoint)
        goal = self.for_setpoint(z, heading_weight)
        return (np.array(mirror_state(goal)) if mirror else goal), mirror

    def act_setpoint(
        self, state: Sequence[float], setpoint: Sequence[float], heading_weight: float = HEADING_WEIGHT
    ) -> np.ndarray:
        """Controls ``[v_t, delta_t]`` that drive towards an arbitrary ``setpoint`` (goal tuples and mirroring).

        The goal fed to the network comes from :meth:`plan`, recomputed only when the setpoint changes; if that
        switches the mirror, the actuator memory is carried into the new frame (steering memory negated), so a
        setpoint change mid-episode stays continuous in the applied controls. Call ``reset(start)`` first.
        """
        key = tuple(float(c) for c in setpoint)
        if key != self._setpoint:
            goal, mirror = self.plan(setpoint, heading_weight)
            if mirror != self.mirror:
                self.delta_prev, self.u_prev_steer = -self.delta_prev, -self.u_prev_steer
                self.mirror = mirror
            self._setpoint, self._goal = key, goal
        return self.act(state, self._goal)

    def drive(
        self,
        setpoint: Sequence[float],
        start: Sequence[float] = (0.0, 0.0, 0.0, 0.0),
        t_max: int | None = None,
        heading_weight: float = HEADING_WEIGHT,
    ) -> dict:
        """Drive from ``start`` towards ``setpoint`` through :meth:`plan`, :meth:`act` and the bicycle model.

        Stops when the intended goal is reached within the tolerances of the task whose goal tuple was chosen,
        on a crash, or after ``t_max`` steps (default: that task's). Returns :meth:`simulate`'s dict plus
        ``goal`` (the intended goal fed to the network, real frame), ``mirror`` and ``task``.
        """
        goal, mirror = self.plan(setpoint, heading_weight)
        g_net = mirror_state(goal) if mirror else list(goal)
        k = next(i for i, t in enumerate(self.problem.tasks) if np.array_equal(np.array(t.goal), np.array(g_net)))
        task = self.problem.tasks[k]
        out = self._closed_loop(start, goal, task, mirror, task.t_max if t_max is None else int(t_max))
        out.update({"goal": list(map(float, goal)), "mirror": mirror, "task": k})
        return out

    def simulate(self, task_index: int, mirror: bool = False) -> dict:
        """Run stored task ``task_index`` closed-loop through ``act`` and the bicycle model (SPEC 2).

        With ``mirror`` the task's start and goal are reflected and the episode is served by mirroring; its
        trajectory is the reflection of the unmirrored one. Returns ``solved``, ``steps``, ``path_length``,
        ``final_state``, ``states`` [steps+1, 4] and ``controls`` [steps, 2].
        """
        task = self.problem.tasks[task_index]
        start, goal = task.start, task.goal
        if mirror:
            start, goal = mirror_state(start), mirror_state(goal)
        return self._closed_loop(start, goal, task, mirror, task.t_max)

    def _closed_loop(self, start: Sequence[float], goal: Sequence[float], task, mirror: bool, t_max: int) -> dict:
        z = tuple(float(c) for c in start)
        goal = tuple(float(c) for c in goal)
        self.reset(z, mirror=mirror)
        counter = GoalCounter(task.t_goal)
        P, solved, steps = 0.0, False, 0
        states, controls = [z], []
        ws = task.workspace
        if mirror and ws is not None:
            ws = (ws[0], ws[1], -ws[3], -ws[2])
        for _t in range(t_max):
            v_t, delta_t = self.act(z, goal)
            z, dp = apply_controls(z, float(v_t), float(delta_t), self.problem.model)
            steps += 1
            P += dp
            states.append(z)
            controls.append((v_t, delta_t))
            if crash_flag(z, ws):
                break
            if counter.update(bicycle_goal_flag(z, goal, task.tolerance)):
                solved = True
                break
        return {
            "solved": solved,
            "steps": steps,
            "path_length": P,
            "final_state": list(z),
            "states": np.array(states),
            "controls": np.array(controls),
        }

    def for_setpoint(self, z: Sequence[float], heading_weight: float = HEADING_WEIGHT) -> np.ndarray:
        """The intended goal to feed ``act`` to end near setpoint ``z = [x, y, psi, ...]`` (goal tuples).

        Picks the goal tuple whose reached state minimises ``hypot(dx, dy) + heading_weight * |wrap(dpsi)|``
        (metres, and ``heading_weight`` metres per radian; speed is ignored); ties go to the first tuple.
        """
        if not self.goal_tuples:
            raise ValueError("goal_tuples: this controller has none (no task was solved)")
        costs = [
            math.hypot(g["reached"][0] - z[0], g["reached"][1] - z[1])
            + heading_weight * abs(wrap_angle(float(g["reached"][2]) - float(z[2])))
            for g in self.goal_tuples
        ]
        return self.goal_tuples[int(np.argmin(costs))]["intended"].copy()
