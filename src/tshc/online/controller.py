"""Online use of a trained controller (one step: features, network, windows, scaling) and its goal tuples.

``Controller.act`` turns a measured state and a goal into the controls to apply (one per channel of the plant),
keeping the actuator memory (and a recurrent controller's state, reset by ``reset``: Alg. 1 step 11) itself, and
latches ``done`` once the goal test holds (then, for the kinematic bicycle, it holds the vehicle at standstill
until the goal changes); ``Controller.simulate`` drives a stored task closed-loop through ``act`` and the plant's
own step function, which reproduces the engine's trajectory. Any plant works; setpoints served by goal tuples
with control mirroring (``plan``, ``drive``) are the kinematic bicycle's (paper Sect. IV-C). docs/usage.md,
"Online use", describes the contract.

Tasks with obstacles (semantics §10, the parking scenarios) are simulated with the collision test: a run stops
with a crash when the footprint touches an obstacle, and reports the smallest footprint-obstacle distance along it
(``min_clearance``). ``Controller.drive_from`` drives from an arbitrary start pose (on the training grid or off it)
to the goal the tasks share, through the task whose start pose is nearest (:func:`start_distance`); a partition by
start pose (``dispatch.rule = nearest_start``) picks its member the same way.
"""

from __future__ import annotations

import math
import os
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from tshc.engine import reference as ref
from tshc.files.controller_file import problem_from_dict, read_controller
from tshc.plants import wrap
from tshc.plants.bicycle import euler_step
from tshc.problem import Problem
from tshc.problem.rewards import wrap_angle
from tshc.problem.tasks import Task

#: Weight of the wrapped heading difference of the partition dispatcher's metric: metres per radian.
HEADING_WEIGHT = 1.0
#: The kinematic bicycle's tolerance keys, the components of a setpoint error: distance [m], heading [rad],
#: speed [m/s].
BICYCLE_TOLERANCES = ("distance", "heading", "speed")
#: Plants whose controller holds still once ``done`` latches (speed 0, steering held).
HOLD_PLANTS = ("kinematic_bicycle",)


def start_distance(a: Sequence[float], b: Sequence[float], heading_weight: float = HEADING_WEIGHT) -> float:
    """Distance of two poses ``(x, y, psi, ...)``: ``sqrt(dx^2 + dy^2 + (w * wrap(dpsi))^2)`` with the heading
    difference wrapped into (-pi, pi] and ``w = heading_weight`` metres per radian (default 1 m/rad: 4 deg count as
    7 cm). The metric of start-pose dispatch (:meth:`Controller.nearest_task`, ``dispatch.rule = nearest_start``)
    and of :func:`tshc.search.partition.split_by_start`."""
    return math.sqrt(_start_d2(a, b, heading_weight))


def _start_d2(a: Sequence[float], b: Sequence[float], w: float) -> float:
    """The square of :func:`start_distance`, in the operation order of the C dispatcher (bit for bit)."""
    dx = float(b[0]) - float(a[0])
    dy = float(b[1]) - float(a[1])
    h = w * wrap_angle(float(b[2]) - float(a[2]))
    return dx * dx + dy * dy + h * h


def nearest_start(
    starts: Sequence[Sequence[float]], z: Sequence[float], heading_weight: float = HEADING_WEIGHT
) -> tuple[int, float]:
    """``(index, distance)`` of the pose in ``starts`` nearest to pose ``z`` (:func:`start_distance`); ties go to
    the first. ValueError for an empty list."""
    best, best_d2 = -1, math.inf
    for i, s in enumerate(starts):
        d2 = _start_d2(s, z, heading_weight)
        if d2 < best_d2:
            best, best_d2 = i, d2
    if best < 0:
        raise ValueError("starts: no start pose to dispatch to")
    return best, math.sqrt(best_d2)


def check_pose(z: Any, name: str = "start", n_state: int = 4) -> tuple[float, ...]:
    """A bicycle pose from the caller: ``[x m, y m, psi rad]`` (standing) or ``[x, y, psi, v m/s]``, finite;
    ValueError naming ``name`` otherwise."""
    try:
        vals = [float(c) for c in z]
    except (TypeError, ValueError):
        vals = []
    if len(vals) not in (3, n_state) or not all(math.isfinite(c) for c in vals):
        raise ValueError(
            f"{name}: {z!r} must be 3 or {n_state} finite numbers [x m, y m, psi rad, v m/s] (3: standing)"
        )
    return tuple(vals) if len(vals) == n_state else (*vals, *([0.0] * (n_state - 3)))


def obstacles_from(obstacles: Any, where: str = "obstacles") -> tuple:
    """:class:`tshc.problem.geometry.Obstacle` objects from a list of obstacles or their file form (docs/format.md)."""
    from tshc.problem.geometry import obstacle_from

    if isinstance(obstacles, dict) and "obstacles" in obstacles:
        obstacles = obstacles["obstacles"]
    if not isinstance(obstacles, (list, tuple)):
        raise ValueError(f"{where}: must be a list of obstacles ({{'polygon': ring}} or {{'parts': [ring, ...]}})")
    return tuple(obstacle_from(o, f"{where}[{i}]") for i, o in enumerate(obstacles))


def mirror_obstacles(obstacles: Sequence) -> tuple:
    """Obstacles reflected about the x axis (y -> -y), for an episode served by mirroring."""
    from tshc.problem.geometry import Obstacle

    return tuple(
        Obstacle(parts=tuple(tuple((x, -y) for x, y in reversed(part)) for part in o.parts), name=o.name)
        for o in obstacles
    )


class SetpointError(ValueError):
    """A setpoint that no reached goal of the controller certifies (``plan(..., strict=True)``)."""


def mirror_state(z: Sequence[float] | np.ndarray) -> list[float]:
    """Reflect a vehicle state or goal about the x axis: (x, y, psi, v) -> (x, -y, -psi, v) (paper Sect. IV-C).

    The bicycle model is symmetric under this reflection with the steering negated, so a controller trained on
    psi_goal in [0, 180] deg serves (180, 360) deg by mirroring."""
    return [float(z[0]), -float(z[1]), -float(z[2]), *(float(c) for c in z[3:])]


def setpoint_errors(z: Sequence[float] | np.ndarray, sp: Sequence[float] | np.ndarray) -> list[float]:
    """``[distance m, |wrapped heading error| rad, |speed error| m/s]`` of bicycle state ``z`` from ``sp``."""
    dx, dy = float(z[0]) - float(sp[0]), float(z[1]) - float(sp[1])
    return [math.sqrt(dx * dx + dy * dy), abs(wrap(float(z[2]) - float(sp[2]))), abs(float(z[3]) - float(sp[3]))]


def normalised_cost(errors: Sequence[float], weights: Sequence[float]) -> float:
    """``sqrt(sum (w_i e_i)^2)``; a zero error counts 0 whatever its weight (a zero tolerance: weight inf)."""
    acc = 0.0
    for e, w in zip(errors, weights, strict=True):
        t = 0.0 if e == 0.0 else w * e
        acc += t * t
    return math.sqrt(acc)


def _inv(tol: float) -> float:
    return 1.0 / tol if tol > 0.0 else math.inf


@dataclass(frozen=True)
class Plan:
    """How :meth:`Controller.plan` serves a setpoint: the intended goal to feed ``act`` (real frame) with the
    mirror flag for ``reset``, the serving task and its reached goal (real frame), the reached goal's error from
    the setpoint (``distance`` m, ``heading`` rad, ``speed`` m/s), that task's tolerances, and whether they
    certify the setpoint (every error within its tolerance)."""

    setpoint: tuple[float, ...]
    goal: np.ndarray
    mirror: bool
    task: int
    reached: np.ndarray
    error: dict = field(default_factory=dict)
    tolerance: dict = field(default_factory=dict)
    certified: bool = False

    @property
    def substituted(self) -> bool:
        """The goal fed to the network is another pose than the setpoint (headings compared wrapped: 315 deg
        served as -45 deg is not a substitution)."""
        return max(setpoint_errors(self.goal, self.setpoint)) > 1e-12

    @property
    def normalised(self) -> float:
        """Largest error over its tolerance (<= 1: certified)."""
        return max(
            (0.0 if e == 0.0 else e * _inv(self.tolerance[k])) for k, e in self.error.items() if k in self.tolerance
        )

    @staticmethod
    def describe(z: Sequence[float]) -> str:
        return f"[{z[0]:.3f} m, {z[1]:.3f} m, {math.degrees(z[2]):.2f} deg, {z[3] * 3.6:.2f} km/h]"

    def describe_setpoint(self) -> str:
        return self.describe(self.setpoint)

    def describe_error(self) -> str:
        e = self.error
        return f"{e['distance']:.3f} m / {math.degrees(e['heading']):.2f} deg / {e['speed'] * 3.6:.2f} km/h"

    def describe_tolerance(self) -> str:
        t = self.tolerance
        return f"{t['distance']:.3f} m / {math.degrees(t['heading']):.2f} deg / {t['speed'] * 3.6:.2f} km/h"

    def as_dict(self) -> dict:
        """JSON-ready: every field, ``substituted`` and ``normalised``."""
        return {
            "setpoint": list(self.setpoint),
            "goal": [float(c) for c in self.goal],
            "mirror": self.mirror,
            "task": self.task,
            "reached": [float(c) for c in self.reached],
            "error": dict(self.error),
            "tolerance": dict(self.tolerance),
            "certified": self.certified,
            "substituted": self.substituted,
            "normalised": self.normalised,
        }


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
        self.last_plan: Plan | None = None
        tasks = problem.tasks
        #: the goal test of ``done``: every tolerance the tightest of the tasks', t_goal the largest
        self.done_tolerance = {k: min(t.tolerance[k] for t in tasks) for k in self.plant.tolerance_keys}
        self.done_t_goal = max(t.t_goal for t in tasks)
        self.done = False
        self._run = 0
        self._acted = False
        self._done_goal: tuple[float, ...] | None = None
        self._branch = _angle_branches(problem)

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
    def load(cls, path: str | os.PathLike, check_hash: bool = True) -> Controller:
        """From a controller file (semantics §8). A partitioned file (``tshc-partition/1``) gives a
        :class:`PartitionedController`, which has this online interface with a dispatcher.

        A file whose theta or claims differ from its recorded sha256 hashes (an edited file) raises
        :class:`tshc.files.controller_file.IntegrityError` unless ``check_hash`` is false (docs/format.md)."""
        return load_any(path, check_hash=check_hash)  # type: ignore[return-value]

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
        self.last_plan = None
        self.done, self._run, self._acted, self._done_goal = False, 0, False, None

    def act(self, state: Sequence[float] | np.ndarray, goal: Sequence[float] | np.ndarray) -> np.ndarray:
        """The controls to apply (one per channel, e.g. ``[v_t, delta_t]``) for a measured ``state`` and ``goal``.

        Features use the measured state and the goal with each angle of the plant (the bicycle's heading) wrapped
        into the range of the tasks' goals ((-pi, pi] when they lie in it), so 270 deg and -90 deg are the same
        goal; the window of a channel that sets a state (the bicycle's speed) uses the actuator memory (the last
        commanded value), which equals the state in simulation. The memory (and a recurrent network's state) then
        advances. In a mirrored episode the memory lives in the network's (reflected) frame; a recurrent state is
        carried unchanged across a mirror switch in :meth:`act_setpoint`.

        ``done``: from the second call after ``reset`` on (the goal test applies to states a step produced, eq. 2),
        each call checks the measured state against the goal with :attr:`done_tolerance`; after
        :attr:`done_t_goal` consecutive hits ``done`` latches until ``reset`` or a different goal. While it is set,
        a kinematic bicycle holds still: speed 0 (:meth:`_hold`), steering held, the network not run. Other plants
        keep acting; their caller reads ``done``.
        """
        if not self._ready:
            raise RuntimeError("Controller.act: call reset(start_state) first")
        key = tuple(float(c) for c in goal)
        if key != self._done_goal:
            self.done, self._run, self._done_goal = False, 0, key
        if self.mirror:
            state, goal = mirror_state(state), mirror_state(goal)
        goal = self.wrap_goal(goal)
        ctx, plant = self.ctx, self.plant
        if self._acted and not self.done:
            self._run = self._run + 1 if ref.goal_flag(ctx, state, goal, self.done_tolerance) else 0
            self.done = self._run >= self.done_t_goal
        self._acted = True
        if self.done and plant.name in HOLD_PLANTS:
            out = np.array(self._hold(), dtype=np.float64)
        else:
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

    def _hold(self) -> tuple[float, float]:
        """Standstill of the bicycle (network frame): speed 0, steering held.

        The step to 0 is outside the speed channel's rate window (the kinematic model's speed is the commanded
        one); the goal test bounds the speed it stops from by the speed tolerance (a real vehicle braking at
        ``dv_min`` rolls ``v^2 / (2 |dv_min|)`` further: 0.24 m from 5 km/h at 4 m/s^2)."""
        self.u_prev = [0.0, self.u_prev[1]]
        return 0.0, self.u_prev[1]

    def wrap_goal(self, goal: Sequence[float] | np.ndarray) -> list[float]:
        """``goal`` with every angle of the plant moved by whole turns into its branch (:func:`_angle_branches`);
        a goal already inside is returned unchanged, bit for bit."""
        g = [float(c) for c in goal]
        for i, (lo, hi) in self._branch.items():
            if not (lo < g[i] <= hi):
                g[i] = lo + math.pi + wrap_angle(g[i] - lo - math.pi)
        return g

    # ------------------------------------------------------------------------------------- setpoints
    def _tuple_task(self, i: int) -> int:
        """The task index of goal tuple ``i``: its ``task`` field, else the task whose goal it names."""
        cache = self.__dict__.setdefault("_tuple_tasks", {})
        if i not in cache:
            cache[i] = self._find_tuple_task(i)
        return cache[i]

    def _find_tuple_task(self, i: int) -> int:
        g = self.goal_tuples[i]
        k = g["task"]
        tasks = self.problem.tasks
        if k is None:
            k = next((j for j, t in enumerate(tasks) if np.array_equal(np.array(t.goal), g["intended"])), None)
        if k is None or not (0 <= int(k) < len(tasks)) or not np.array_equal(np.array(tasks[k].goal), g["intended"]):
            raise ValueError(
                f"goal_tuples[{i}]: intended {g['intended'].tolist()} is not the goal of "
                f"{'any task' if k is None else f'tasks[{k}]'} of this controller (an edited file? "
                "tshc verify lists what does not hold)"
            )
        return int(k)

    def _select(self, z: Sequence[float], weights: Sequence[float] | None, heading_weight: float | None) -> int:
        """Index of the goal tuple that serves setpoint ``z`` (already in the trained half), see :meth:`plan`."""
        if not self.goal_tuples:
            raise ValueError("goal_tuples: this controller has none (no task was solved)")
        if heading_weight is not None:  # the metric of the partition dispatcher (docs/format.md)
            costs = [
                math.hypot(g["reached"][0] - z[0], g["reached"][1] - z[1])
                + heading_weight * abs(wrap_angle(float(g["reached"][2]) - float(z[2])))
                for g in self.goal_tuples
            ]
            return int(np.argmin(costs))
        if weights is not None:
            w_user = [float(c) for c in weights]
            if len(w_user) != 3 or not all(math.isfinite(c) and c >= 0 for c in w_user):
                raise ValueError(f"weights: {list(weights)!r} must be 3 finite numbers >= 0 (per m, rad, m/s)")
        best, best_key = 0, None
        for i, g in enumerate(self.goal_tuples):
            tol = self.problem.tasks[self._tuple_task(i)].tolerance
            zz = [float(c) for c in z[:4]] if len(z) >= 4 else [*map(float, z[:3]), float(g["reached"][3])]
            e = setpoint_errors(g["reached"], zz)  # a setpoint [x, y, psi] leaves the speed free
            w = w_user if weights is not None else [_inv(tol[k]) for k in BICYCLE_TOLERANCES]
            cost = normalised_cost(e, w)
            key = (0 if self._certifies(g["reached"], zz, tol) else 1, cost)
            if best_key is None or key < best_key:
                best, best_key = i, key
        return best

    def _certifies(self, reached: Sequence[float], z: Sequence[float], tol: dict) -> bool:
        """``reached`` lies within the tolerances ``tol`` of setpoint ``z`` (the plant's goal test, eq. 1)."""
        return all(math.isfinite(float(c)) for c in reached) and ref.goal_flag(self.ctx, reached, z, tol)

    def plan(
        self,
        setpoint: Sequence[float],
        weights: Sequence[float] | None = None,
        strict: bool = False,
        heading_weight: float | None = None,
    ) -> Plan:
        """How the controller serves an arbitrary setpoint ``[x, y, psi, v]`` (kinematic bicycle; start at the
        origin, heading 0, standing).

        Setpoints with wrap(psi) < 0 are mirrored into the trained half (paper Sect. IV-C). Of the goal tuples,
        one whose reached goal lies within its task's tolerances of the setpoint is preferred ("certified"); among
        those (or among all when none is) the smallest normalised distance
        ``sqrt((w_d e_d)^2 + (w_psi e_psi)^2 + (w_v e_v)^2)`` wins, ties to the first tuple, with the errors of
        the reached goal in distance [m], wrapped heading [rad] and speed [m/s] and by default the weights
        ``1 / tolerance`` of that tuple's task (``weights``: three numbers per m, rad, m/s for every tuple).
        ``heading_weight`` (m/rad) selects the partition dispatcher's metric ``hypot(dx, dy) + w |dpsi|``
        instead. The :class:`Plan` says which task serves the setpoint and how far its reached goal is from it;
        with ``strict`` a setpoint that no reached goal certifies raises :class:`SetpointError`.
        """
        if self.plant.name != "kinematic_bicycle":
            raise ValueError(f"plan: setpoints are defined for kinematic_bicycle, not {self.plant.name}")
        sp = tuple(float(c) for c in setpoint)
        if len(sp) != 4 or not all(math.isfinite(c) for c in sp):
            raise ValueError(f"setpoint: {list(setpoint)!r} must be 4 finite numbers [x m, y m, psi rad, v m/s]")
        mirror = wrap_angle(sp[2]) < 0.0
        z = mirror_state(sp) if mirror else list(sp)
        i = self._select(z, weights, heading_weight)
        k = self._tuple_task(i)
        g = self.goal_tuples[i]
        tol = dict(self.problem.tasks[k].tolerance)
        certified = self._certifies(g["reached"], z, tol)
        goal, reached = g["intended"].copy(), g["reached"].copy()
        if mirror:
            goal, reached = np.array(mirror_state(goal)), np.array(mirror_state(reached))
        err = setpoint_errors(g["reached"], z)
        out = Plan(
            setpoint=sp,
            goal=goal,
            mirror=mirror,
            task=k,
            reached=reached,
            error=dict(zip(BICYCLE_TOLERANCES, err, strict=True)),
            tolerance=tol,
            certified=certified,
        )
        if strict and not certified:
            raise SetpointError(
                f"setpoint {out.describe_setpoint()}: outside the certified set of this controller; the nearest "
                f"reached goal (tasks[{k}], goal {out.describe(goal)}) is {out.describe_error()} away, its "
                f"tolerances are {out.describe_tolerance()} (pass strict=False, CLI --no-strict, to drive it anyway)"
            )
        return out

    def act_setpoint(
        self, state: Sequence[float], setpoint: Sequence[float], weights: Sequence[float] | None = None
    ) -> np.ndarray:
        """Controls ``[v_t, delta_t]`` that drive towards an arbitrary ``setpoint`` (goal tuples and mirroring).

        The goal fed to the network comes from :meth:`plan`, recomputed only when the setpoint changes; if that
        switches the mirror, the actuator memory is carried into the new frame (steering memory negated), so a
        setpoint change mid-episode stays continuous in the applied controls. Call ``reset(start)`` first.
        ``last_plan`` holds the plan in use.
        """
        key = tuple(float(c) for c in setpoint)
        if key != self._setpoint:
            p = self.plan(setpoint, weights)
            if p.mirror != self.mirror:
                self.u_prev[1], self.a_prev[1] = -self.u_prev[1], -self.a_prev[1]
                self.mirror = p.mirror
            self._setpoint, self._goal, self.last_plan = key, p.goal, p
        assert self._goal is not None  # set together with self._setpoint
        return self.act(state, self._goal)

    def drive(
        self,
        setpoint: Sequence[float],
        start: Sequence[float] = (0.0, 0.0, 0.0, 0.0),
        t_max: int | None = None,
        weights: Sequence[float] | None = None,
        strict: bool = False,
        heading_weight: float | None = None,
        obstacles: Sequence | None = None,
    ) -> dict:
        """Drive from ``start`` towards ``setpoint`` through :meth:`plan`, :meth:`act` and the bicycle model.

        Stops when the intended goal's test held ``t_goal`` steps (the serving task's tolerances), on a crash
        (leaving the workspace, or the footprint touching one of the serving task's obstacles, reflected in a
        mirrored episode, or of ``obstacles`` when given), or after ``t_max`` steps (default: the serving task's).
        Results are against the *requested* setpoint: ``solved`` (the final state within the serving task's
        tolerances of the setpoint), ``error`` (final state minus setpoint: distance m, wrapped heading rad, speed
        m/s, absolute values). Also ``goal_reached`` and ``parked`` (the served goal's test held ``t_goal``
        steps), ``goal`` (the intended goal fed to the network, real frame), ``mirror``, ``task``,
        ``certified``, ``substituted`` and ``plan`` (:meth:`Plan.as_dict`), with :meth:`_closed_loop`'s
        ``steps``, ``path_length``, ``final_state``, ``crashed``, ``collision``, ``min_clearance``, ``states``
        and ``controls``.
        """
        p = self.plan(setpoint, weights, strict, heading_weight)
        task = self.problem.tasks[p.task]
        z0 = check_pose(start, "start", self.plant.n_state)
        out = self._closed_loop(z0, p.goal, task, p.mirror, task.t_max if t_max is None else int(t_max), obstacles)
        final = out["final_state"]
        out["goal_reached"] = out["parked"] = out.pop("solved")
        out["solved"] = self._certifies(final, p.setpoint, p.tolerance)
        out["error"] = dict(zip(BICYCLE_TOLERANCES, setpoint_errors(final, p.setpoint), strict=True))
        out.update(
            {
                "goal": list(map(float, p.goal)),
                "mirror": p.mirror,
                "task": p.task,
                "certified": p.certified,
                "substituted": p.substituted,
                "plan": p.as_dict(),
            }
        )
        return out

    def simulate(self, task_index: int, mirror: bool = False) -> dict:
        """Run stored task ``task_index`` closed-loop through ``act`` and the bicycle model (semantics §2).

        With ``mirror`` the task's start and goal are reflected and the episode is served by mirroring; its
        trajectory is the reflection of the unmirrored one (obstacles reflected too). Returns ``solved``,
        ``steps``, ``path_length``, ``final_state``, ``crashed``, ``collision``, ``min_clearance`` (the
        certificate's ``clearance``), ``states`` [steps+1, 4] and ``controls`` [steps, 2].
        """
        task = self.problem.tasks[task_index]
        start: Sequence[float] = task.start
        goal: Sequence[float] = task.goal
        if mirror:
            start, goal = mirror_state(start), mirror_state(goal)
        return self._closed_loop(start, goal, task, mirror, task.t_max)

    def _closed_loop(
        self,
        start: Sequence[float],
        goal: Sequence[float] | np.ndarray,
        task: Task,
        mirror: bool,
        t_max: int,
        obstacles: Sequence | None = None,
    ) -> dict:
        """Run ``act`` and the plant from ``start`` towards ``goal`` with ``task``'s tolerances, ``t_goal`` and
        workspace (reflected when ``mirror``), the steps of semantics §2 in the engine's order.

        Obstacles (semantics §10): ``task``'s own (reflected when ``mirror``), or ``obstacles`` when given (in
        the real frame; an empty list: none). The run stops with a crash when the footprint touches one on a step
        (the kernel's swept test) or leaves the workspace, and with ``solved`` when the goal test held for
        ``t_goal`` consecutive steps. Besides ``solved``, ``steps``, ``path_length``, ``final_state``, ``states``
        and ``controls`` it reports ``crashed``, ``collision`` (the crash was the footprint touching an obstacle)
        and ``min_clearance``: the smallest footprint-obstacle distance over every state of the run, the start
        included (the certificate's ``clearance``; ``None`` without obstacles)."""
        z = tuple(float(c) for c in start)
        goal = tuple(float(c) for c in goal)
        self.reset(z, mirror=mirror)
        ctx, plant = self.ctx, self.plant
        run, P, solved, steps = 0, 0.0, False, 0
        crashed = collision = False
        states, controls = [z], []
        ws = task.workspace
        if mirror and ws is not None:
            ws = (ws[0], ws[1], -ws[3], -ws[2])
        if obstacles is None:
            obs = tuple(task.obstacles)
            if mirror:
                obs = mirror_obstacles(obs)
        else:
            obs = obstacles_from(obstacles)
        obst = self._obstacle_context(obs)
        for _t in range(t_max):
            u = tuple(float(c) for c in self.act(z, goal))
            zn = tuple(float(c) for c in plant.step(z, u, ctx["p"], ctx["ts"]))
            if plant.path is not None:
                P += float(plant.path(z, u, zn, ctx["p"], ctx["ts"]))
            crashed = ref.crashed(ctx, zn, ws)  # non-finite, out of the workspace, the plant's crash hook
            if not crashed and obst is not None:
                collision = crashed = ref.hits_obstacle(obst, z, zn)
            z = zn
            steps += 1
            states.append(z)
            controls.append(u)
            if crashed:
                break
            run = run + 1 if ref.goal_flag(ctx, z, goal, task.tolerance) else 0
            if run >= task.t_goal:
                solved = True
                break
        arr = np.array(states)
        clearance = None
        if obst is not None:
            from tshc.problem.geometry import pack_obstacles, trajectory_clearance

            ix, iy, ip = obst[0]
            packed = pack_obstacles([obs])
            clearance = trajectory_clearance(arr[:, [ix, iy, ip]], 0, packed, obst[1][4])
        return {
            "solved": solved,
            "steps": steps,
            "path_length": P,
            "final_state": list(z),
            "crashed": crashed,
            "collision": collision,
            "min_clearance": clearance,
            "states": arr,
            "controls": np.array(controls),
        }

    def _obstacle_context(self, obstacles: Sequence) -> tuple | None:
        """What :func:`tshc.engine.reference.hits_obstacle` reads for these obstacles (``None``: no obstacles)."""
        if not obstacles:
            return None
        pose = self.plant.pose_states
        if pose is None:
            raise ValueError(f"obstacles: {self.plant.name} has no footprint (pose_states); leave them out")
        from tshc.problem import geometry

        ov, on, oc, npo = geometry.pack_obstacles([obstacles])
        ix, iy, ip = (self.plant.states.index(s) for s in pose)
        return (ix, iy, ip), (ov, on, oc, npo, geometry.body_array(self.problem.model), np.zeros((4, 2)))

    # ------------------------------------------------------------------------------------ start poses
    def _pose_index(self) -> tuple[int, int, int]:
        pose = self.plant.pose_states
        if pose is None:
            raise ValueError(f"start: {self.plant.name} has no pose states (x, y, heading) to dispatch on")
        ix, iy, ip = (self.plant.states.index(s) for s in pose)
        return ix, iy, ip

    def task_starts(self) -> list[tuple[float, float, float]]:
        """The start pose ``(x, y, psi)`` of every task (the training grid of a parking controller)."""
        ix, iy, ip = self._pose_index()
        return [(float(t.start[ix]), float(t.start[iy]), float(t.start[ip])) for t in self.problem.tasks]

    def nearest_task(self, start: Sequence[float], heading_weight: float = HEADING_WEIGHT) -> tuple[int, float]:
        """``(task, distance)``: the task whose start pose is nearest to ``start`` (:func:`start_distance`, ties
        to the first task)."""
        ix, iy, ip = self._pose_index()
        return nearest_start(self.task_starts(), (start[ix], start[iy], start[ip]), heading_weight)

    @property
    def shared_goal(self) -> tuple[float, ...] | None:
        """The goal every task shares (a parking controller's parked pose), ``None`` when the goals differ."""
        goals = {tuple(float(c) for c in t.goal) for t in self.problem.tasks}
        return next(iter(goals)) if len(goals) == 1 else None

    def drive_from(
        self,
        start: Sequence[float],
        goal: Sequence[float] | None = None,
        t_max: int | None = None,
        obstacles: Sequence | None = None,
        heading_weight: float = HEADING_WEIGHT,
    ) -> dict:
        """Drive from an arbitrary ``start`` pose (``[x, y, psi]`` standing, or ``[x, y, psi, v]``) to ``goal``
        (default: the goal every task shares, :attr:`shared_goal`) in simulation, with the collision test.

        The task whose start pose is nearest to ``start`` (:meth:`nearest_task`) gives the tolerances,
        ``t_goal``, ``t_max`` (unless given), the workspace and the obstacles (unless ``obstacles`` is given, in
        the real frame). Returns :meth:`_closed_loop`'s ``steps``, ``path_length``, ``final_state``, ``crashed``,
        ``collision``, ``min_clearance``, ``states``, ``controls``, and ``parked`` (the exact goal test: every
        tolerance held for ``t_goal`` consecutive steps, the certificate's ``solved``), ``task`` (the nearest
        training task), ``start_distance`` (its distance from ``start``; 0 on the grid), ``start`` and ``goal``.
        """
        z = check_pose(start, "start", self.plant.n_state)
        if goal is None:
            g = self.shared_goal
            if g is None:
                raise ValueError("goal: the tasks of this controller have different goals; give the goal to drive to")
        else:
            g = check_pose(goal, "goal", self.plant.n_state)
        k, dist = self.nearest_task(z, heading_weight)
        task = self.problem.tasks[k]
        if t_max is not None and not (isinstance(t_max, (int, np.integer)) and t_max >= 1):
            raise ValueError(f"t_max: {t_max!r} must be an integer >= 1 (steps)")
        out = self._closed_loop(z, g, task, False, task.t_max if t_max is None else int(t_max), obstacles)
        out["parked"] = out["solved"]
        out.update({"task": k, "start_distance": dist, "start": list(z), "goal": list(g)})
        return out

    def for_setpoint(
        self, z: Sequence[float], weights: Sequence[float] | None = None, heading_weight: float | None = None
    ) -> np.ndarray:
        """The intended goal to feed ``act`` to end near setpoint ``z = [x, y, psi, v]`` (already in the trained
        half; the goal tuple :meth:`plan` picks; ``[x, y, psi]`` leaves the speed free)."""
        return self.goal_tuples[self._select(z, weights, heading_weight)]["intended"].copy()


def _angle_branches(problem: Problem) -> dict[int, tuple[float, float]]:
    """For each angle state of the plant: the half-open range ``(lo, lo + 2 pi]`` goals are wrapped into, (-pi, pi]
    when every task's goal angle lies in it, else the range centred on the tasks' goal angles."""
    out = {}
    for i in problem.plant.angle_index():
        vals = [float(t.goal[i]) for t in problem.tasks]
        if all(-math.pi < v <= math.pi for v in vals):
            out[i] = (-math.pi, math.pi)
        else:
            c = 0.5 * (min(vals) + max(vals))
            out[i] = (c - math.pi, c + math.pi)
    return out


# ------------------------------------------------------------------- partitioned controllers (tshc-partition/1)
PARTITION_FORMAT = "tshc-partition/1"
#: ``nearest_reached_goal``: by setpoint (heading ranges); ``nearest_start``: by start pose (parking grids)
DISPATCH_RULES = ("nearest_reached_goal", "nearest_start")


def is_partition(doc: Any) -> bool:
    """Whether a parsed JSON document is a partitioned controller file."""
    return isinstance(doc, dict) and doc.get("format") == PARTITION_FORMAT


def check_partition(doc: Any) -> dict:
    """Validate a partitioned controller document (each member as a controller file); ValueError naming the field."""
    from tshc.files.controller_file import problem_from_dict

    if not is_partition(doc):
        raise ValueError(
            f"format: expected {PARTITION_FORMAT!r}, got {doc.get('format') if isinstance(doc, dict) else doc!r}"
        )
    disp = doc.get("dispatch")
    if not isinstance(disp, dict) or disp.get("rule") not in DISPATCH_RULES:
        raise ValueError(f"dispatch.rule: must be one of {', '.join(DISPATCH_RULES)}")
    hw = disp.get("heading_weight", HEADING_WEIGHT)
    if not (isinstance(hw, (int, float)) and math.isfinite(hw) and hw >= 0):
        raise ValueError(f"dispatch.heading_weight: {hw!r} must be a finite number >= 0 (metres per radian)")
    members = doc.get("members")
    if not isinstance(members, list) or not members:
        raise ValueError("members: must be a non-empty list of controller documents")
    for m, d in enumerate(members):
        try:
            problem_from_dict(d)
            if not isinstance(d.get("goal_tuples"), list):
                raise ValueError("goal_tuples: a member needs its goal tuples for dispatch")
        except ValueError as e:
            raise ValueError(f"members[{m}].{e}") from None
    models = {d["model"]["name"] for d in members}
    if models != {"kinematic_bicycle"}:
        raise ValueError(f"members[*].model.name: partitioned dispatch is for kinematic_bicycle, got {sorted(models)}")
    if disp["rule"] == "nearest_start":
        _check_starts(disp.get("starts"), members)
    return doc


def _check_starts(starts: Any, members: list) -> None:
    """``dispatch.starts`` of a start-pose partition: per member the ``[x, y, psi]`` of each of its tasks' start
    poses, in task order (the poses it owns)."""
    if not isinstance(starts, list) or len(starts) != len(members):
        raise ValueError(
            f"dispatch.starts: must be a list with one list of start poses per member ({len(members)} members)"
        )
    for m, (own, d) in enumerate(zip(starts, members, strict=True)):
        where = f"dispatch.starts[{m}]"
        want = [[float(c) for c in t["start"][:3]] for t in d["tasks"]]
        if not isinstance(own, list) or len(own) != len(want):
            raise ValueError(f"{where}: must list the {len(want)} start poses of members[{m}].tasks")
        for i, pose in enumerate(own):
            ok = isinstance(pose, list) and len(pose) == 3
            ok = ok and all(isinstance(c, (int, float)) and not isinstance(c, bool) for c in pose)
            if not ok or not all(math.isfinite(c) for c in pose):
                raise ValueError(f"{where}[{i}]: {pose!r} must be 3 finite numbers [x m, y m, psi rad]")
            if [float(c) for c in pose] != want[i]:
                raise ValueError(
                    f"{where}[{i}]: {pose!r} is not the start pose {want[i]} of members[{m}].tasks[{i}] "
                    "(an edited file?)"
                )


def read_partition(path: str | os.PathLike) -> dict:
    """Load and validate a partitioned controller file."""
    import json

    with open(path, encoding="utf-8") as f:
        doc = json.load(f)
    return check_partition(doc)


class PartitionedController:
    """The online interface of :class:`tshc.online.controller.Controller` over several members and a dispatcher.

    ``dispatch.rule = nearest_reached_goal`` (heading ranges): :meth:`plan` picks the member by setpoint.
    ``nearest_start`` (start poses of a parking grid): :meth:`dispatch_start` picks the member that owns the
    training start pose nearest to the start pose (:func:`start_distance`, ties to the first member, then its first
    pose), and :meth:`drive_from` / :meth:`drive` drive it."""

    def __init__(self, doc: dict) -> None:
        check_partition(doc)
        self.doc = doc
        self.members = [Controller.from_dict(d) for d in doc["members"]]
        self.rule = str(doc["dispatch"]["rule"])
        self.heading_weight = float(doc["dispatch"].get("heading_weight", HEADING_WEIGHT))
        #: per member the start poses ``(x, y, psi)`` it owns (start-pose partitions; empty lists otherwise)
        self.starts: list[list[tuple[float, ...]]] = [
            [tuple(float(c) for c in pose) for pose in own] for own in doc["dispatch"].get("starts") or []
        ] or [[] for _ in self.members]
        self.active = 0

    @classmethod
    def load(cls, path: str | os.PathLike) -> PartitionedController:
        return cls(read_partition(path))

    @property
    def ts(self) -> float:
        return self.members[0].ts

    def select(self, z: Sequence[float], heading_weight: float | None = None) -> tuple[int, np.ndarray]:
        """``(member, intended goal)`` whose reached goal is nearest to ``z`` (already in the trained half)."""
        w = self.heading_weight if heading_weight is None else heading_weight
        best: tuple[float, int, np.ndarray | None] = (math.inf, 0, None)
        for m, c in enumerate(self.members):
            for g in c.goal_tuples:
                cost = math.hypot(g["reached"][0] - z[0], g["reached"][1] - z[1]) + w * abs(
                    wrap_angle(float(g["reached"][2]) - float(z[2]))
                )
                if cost < best[0]:
                    best = (cost, m, g["intended"])
        if best[2] is None:
            raise ValueError("goal_tuples: no member solves any task")
        return best[1], np.array(best[2], dtype=np.float64)

    def dispatch_start(self, start: Sequence[float], heading_weight: float | None = None) -> tuple[int, int, float]:
        """``(member, pose, distance)``: the member owning the training start pose nearest to ``start``, the
        index of that pose in the member's list (= its task index) and the distance (:func:`start_distance` with
        ``dispatch.heading_weight``). Ties: the first member, then its first pose. Start-pose partitions only."""
        if self.rule != "nearest_start":
            raise ValueError(
                f"dispatch.rule: {self.rule} dispatches by setpoint (plan); start-pose dispatch needs nearest_start"
            )
        z = check_pose(start, "start")
        w = self.heading_weight if heading_weight is None else float(heading_weight)
        flat = [(m, i) for m, own in enumerate(self.starts) for i in range(len(own))]
        j, dist = nearest_start([self.starts[m][i] for m, i in flat], z, w)
        return flat[j][0], flat[j][1], dist

    def plan(self, setpoint: Sequence[float], heading_weight: float | None = None) -> tuple[np.ndarray, bool, int]:
        """``(goal, mirror, member)``: mirroring as for one network, then the dispatch rule."""
        mirror = wrap_angle(float(setpoint[2])) < 0.0
        z = mirror_state(setpoint) if mirror else list(setpoint)
        member, goal = self.select(z, heading_weight)
        return (np.array(mirror_state(goal)) if mirror else goal), mirror, member

    def reset(self, start_state: Sequence[float], mirror: bool = False, member: int = 0) -> None:
        if not (isinstance(member, (int, np.integer)) and 0 <= member < len(self.members)):
            raise ValueError(f"member: {member!r} must be an integer in [0, {len(self.members) - 1}]")
        self.active = int(member)
        self.members[self.active].reset(start_state, mirror)

    def act(self, state: Sequence[float] | np.ndarray, goal: Sequence[float] | np.ndarray) -> np.ndarray:
        """Controls of the active member (set by :meth:`reset`)."""
        return self.members[self.active].act(state, goal)

    def drive(
        self,
        setpoint: Sequence[float],
        start: Sequence[float] = (0.0, 0.0, 0.0, 0.0),
        t_max: int | None = None,
        obstacles: Sequence | None = None,
    ) -> dict:
        """Select the member and drive it in simulation (:meth:`tshc.online.controller.Controller.drive`): by setpoint
        (``nearest_reached_goal``; the member's own plan picks the same goal tuple, the global nearest one being
        nearest within it too) or by ``start`` (``nearest_start``)."""
        if self.rule == "nearest_start":
            member = self.dispatch_start(start)[0]
            out = self.members[member].drive(setpoint, start=start, t_max=t_max, obstacles=obstacles)
        else:
            _goal, _mirror, member = self.plan(setpoint)
            out = self.members[member].drive(
                setpoint, start=start, t_max=t_max, heading_weight=self.heading_weight, obstacles=obstacles
            )
        out["member"] = member
        return out

    def drive_from(
        self,
        start: Sequence[float],
        goal: Sequence[float] | None = None,
        t_max: int | None = None,
        obstacles: Sequence | None = None,
    ) -> dict:
        """Start-pose dispatch (:meth:`dispatch_start`), then the member's :meth:`Controller.drive_from`, whose
        nearest task is the owner of the dispatched pose; adds ``member``."""
        member, _i, _d = self.dispatch_start(start)
        out = self.members[member].drive_from(start, goal, t_max, obstacles, self.heading_weight)
        out["member"] = member
        return out


def load_any(path: str | os.PathLike, check_hash: bool = True) -> Controller | PartitionedController:
    """A :class:`Controller` for a controller file, a :class:`PartitionedController` for a partition file.
    ``check_hash``: refuse a file (or member) that does not match its recorded hashes (docs/format.md)."""
    import json

    from tshc.files.controller_file import require_integrity

    with open(path, encoding="utf-8") as f:
        doc = json.load(f)
    if is_partition(doc):
        if check_hash:
            for m, d in enumerate(doc.get("members") or []):
                require_integrity(d, f"{path}: members[{m}]")
        return PartitionedController(doc)
    return Controller.from_dict(
        read_controller(path, check_hash=check_hash)
    )  # the controller file's checks and messages
