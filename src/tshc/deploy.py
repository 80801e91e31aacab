"""Online use of a trained controller (one step: features, network, windows, scaling) and its goal tuples.

``Controller.act`` turns a measured state and a goal into the controls to apply (one per channel of the plant),
keeping the actuator memory (and a recurrent controller's state, reset by ``reset``: Alg. 1 step 11) itself;
``Controller.simulate`` drives a stored task closed-loop through ``act`` and the plant's own step function,
which reproduces the engine's trajectory. Any plant works; goal tuples with control mirroring (``plan``,
``drive``) are the kinematic bicycle's (paper Sect. IV-C).
"""

from __future__ import annotations

import math
import os
from collections.abc import Sequence
from typing import Any

import numpy as np

from tshc.controller_file import problem_from_dict
from tshc.engine import reference as ref
from tshc.models.bicycle import euler_step
from tshc.problem import Problem
from tshc.rewards import wrap_angle
from tshc.tasks import Task

#: Default weight of the wrapped heading difference in ``for_setpoint``: metres per radian.
HEADING_WEIGHT = 1.0


def mirror_state(z: Sequence[float] | np.ndarray) -> list[float]:
    """Reflect a vehicle state or goal about the x axis: (x, y, psi, v) -> (x, -y, -psi, v) (paper Sect. IV-C).

    The bicycle model is symmetric under this reflection with the steering negated, so a controller trained on
    psi_goal in [0, 180] deg serves (180, 360) deg by mirroring."""
    return [float(z[0]), -float(z[1]), -float(z[2]), *(float(c) for c in z[3:])]


#: The model's Euler step with given applied controls (semantics §2 steps 5-6), re-exported for online use.
apply_controls = euler_step


class Controller:
    """A trained controller: ``reset(start)``, then ``act(state, goal)`` once per sampling time ``ts``."""

    def __init__(self, problem: Problem, theta: np.ndarray, goal_tuples: Sequence[dict] = ()) -> None:
        self.problem = problem
        self.theta = np.asarray(theta, dtype=np.float64).copy()
        if self.theta.shape != (problem.n_params,):
            raise ValueError(f"theta: needs {problem.n_params} entries, got shape {list(self.theta.shape)}")
        self.goal_tuples: list[dict[str, Any]] = [
            {
                "task": g.get("task"),
                "intended": np.array(g["intended"], dtype=np.float64),
                "reached": np.array(g["reached"], dtype=np.float64),
            }
            for g in goal_tuples
        ]
        self.ctx = ref.plant_context(problem)
        self.plant = self.ctx["plant"]
        nc = self.plant.n_control
        self.u_prev = [0.0] * nc  # the last applied controls (network frame)
        self.a_prev = [0.0] * nc  # the last raw network outputs
        self.mirror = False
        self.net_state = problem.network.initial_state()
        self.gear: int | None = None  # the gear the last act selected (None: no gear channel)
        self._setpoint: tuple[float, ...] | None = None
        self._goal: np.ndarray | None = None
        self._ready = False

    @classmethod
    def from_dict(cls, doc: dict) -> Controller:
        """From a controller document (docs/format.md)."""
        problem, theta = problem_from_dict(doc)
        return cls(problem, theta, doc.get("goal_tuples") or ())

    # the bicycle's actuator memory under its historical names
    @property
    def v_prev(self) -> float:
        return self.u_prev[0]

    @property
    def delta_prev(self) -> float:
        return self.u_prev[1]

    @property
    def u_prev_steer(self) -> float:
        return self.a_prev[1]

    @classmethod
    def load(cls, path: str | os.PathLike) -> Controller:
        """From a controller file (semantics §8). A partitioned file (``tshc-partition/1``) gives a
        :class:`tshc.partition.PartitionedController`, which has this online interface with a dispatcher."""
        from tshc.partition import load_any

        return load_any(path)  # type: ignore[return-value]

    @property
    def ts(self) -> float:
        """Sampling time: call ``act`` once every ``ts`` seconds."""
        return self.problem.model.ts

    def reset(self, start_state: Sequence[float], mirror: bool = False) -> None:
        """Start an episode: previous controls 0 (a channel that sets a state: that state's start value), previous
        network outputs 0, a recurrent network's state zero (Alg. 1 step 11).

        ``mirror`` (kinematic bicycle) serves the episode by control mirroring (paper Sect. IV-C): ``act`` reflects
        state and goal (y -> -y, psi -> -psi) before the network and negates the steering it returns.
        """
        if mirror and self.plant.name != "kinematic_bicycle":
            raise ValueError(f"mirror: control mirroring is defined for kinematic_bicycle, not {self.plant.name}")
        if len(start_state) != self.plant.n_state:
            raise ValueError(
                f"start_state: {self.plant.name} has {self.plant.n_state} states ({', '.join(self.plant.states)}), "
                f"got {len(start_state)} numbers"
            )
        nc = self.plant.n_control
        self.u_prev = [
            float(start_state[self.plant.states.index(c.prev_state)]) if c.prev_state is not None else 0.0
            for c in self.plant.controls
        ]
        self.a_prev = [0.0] * nc
        self.net_state = self.problem.network.initial_state()
        self.mirror = bool(mirror)
        self._setpoint = None
        self._goal = None
        self._ready = True

    def act(self, state: Sequence[float] | np.ndarray, goal: Sequence[float] | np.ndarray) -> np.ndarray:
        """The controls to apply (one per channel, e.g. ``[v_t, delta_t]``) for a measured ``state`` and ``goal``.

        Features use the measured state; the window of a channel that sets a state (the bicycle's speed) uses the
        actuator memory (the last commanded value), which equals the state in simulation. The memory (and a
        recurrent network's state) then advances. In a mirrored episode the memory lives in the network's
        (reflected) frame; a recurrent state is carried unchanged across a mirror switch in :meth:`act_setpoint`.
        """
        if not self._ready:
            raise RuntimeError("Controller.act: call reset(start_state) first")
        if self.mirror:
            state, goal = mirror_state(state), mirror_state(goal)
        ctx, plant = self.ctx, self.plant
        s = ref.features(ctx, state, goal, self.a_prev)  # step 1
        u_raw, self.net_state = self.problem.network.step(self.theta, s, self.net_state)  # step 2
        z_mem = [float(c) for c in state]
        for k, c in enumerate(plant.controls):
            if c.prev_state is not None:
                z_mem[plant.states.index(c.prev_state)] = self.u_prev[k]
        self.gear = ref.gear_of(ctx, u_raw) if ctx["gear_ch"] is not None else None
        u = ref.apply(ctx, z_mem, goal, self.u_prev, u_raw)  # steps 3-4
        self.u_prev = list(u)
        self.a_prev = [float(a) for a in u_raw[: plant.n_control]]
        out = np.array(u, dtype=np.float64)
        if self.mirror:
            out[1] = -out[1]
        return out

    def plan(self, setpoint: Sequence[float], heading_weight: float = HEADING_WEIGHT) -> tuple[np.ndarray, bool]:
        """``(goal, mirror)`` for an arbitrary setpoint ``[x, y, psi, v]`` given relative to the start pose
        (kinematic bicycle).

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
                self.u_prev[1], self.a_prev[1] = -self.u_prev[1], -self.a_prev[1]
                self.mirror = mirror
            self._setpoint, self._goal = key, goal
        assert self._goal is not None  # set together with self._setpoint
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
        """Run stored task ``task_index`` closed-loop through ``act`` and the bicycle model (semantics §2).

        With ``mirror`` the task's start and goal are reflected and the episode is served by mirroring; its
        trajectory is the reflection of the unmirrored one. Returns ``solved``, ``steps``, ``path_length``,
        ``final_state``, ``states`` [steps+1, 4] and ``controls`` [steps, 2].
        """
        task = self.problem.tasks[task_index]
        start: Sequence[float] = task.start
        goal: Sequence[float] = task.goal
        if mirror:
            start, goal = mirror_state(start), mirror_state(goal)
        return self._closed_loop(start, goal, task, mirror, task.t_max)

    def _closed_loop(
        self, start: Sequence[float], goal: Sequence[float] | np.ndarray, task: Task, mirror: bool, t_max: int
    ) -> dict:
        z = tuple(float(c) for c in start)
        goal = tuple(float(c) for c in goal)
        self.reset(z, mirror=mirror)
        ctx, plant = self.ctx, self.plant
        run, P, solved, steps = 0, 0.0, False, 0
        states, controls = [z], []
        ws = task.workspace
        if mirror and ws is not None:
            ws = (ws[0], ws[1], -ws[3], -ws[2])
        for _t in range(t_max):
            u = tuple(float(c) for c in self.act(z, goal))
            zn = tuple(float(c) for c in plant.step(z, u, ctx["p"], ctx["ts"]))
            if plant.path is not None:
                P += float(plant.path(z, u, zn, ctx["p"], ctx["ts"]))
            z = zn
            steps += 1
            states.append(z)
            controls.append(u)
            if ref.crashed(ctx, z, ws):
                break
            run = run + 1 if ref.goal_flag(ctx, z, goal, task.tolerance) else 0
            if run >= task.t_goal:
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
