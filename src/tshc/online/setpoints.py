"""Setpoints served through goal tuples (paper Sect. III-C) with control mirroring (Sect. IV-C).

A trained controller's file keeps one goal tuple per solved task: the goal fed to the network (``intended``) and
the state it reached (``reached``). An arbitrary setpoint is served by the tuple whose reached goal lies nearest to
it, reflected into the trained half first when the plant declares a symmetry (:mod:`tshc.online.mirror`).
Setpoints need a plant with a pose (``Plant.pose_states``: x, y, heading); their errors are the plant's
``Plant.errors`` (the bicycle's: distance, wrapped heading error, speed error), by default the absolute difference
per state with angles wrapped. :class:`SetpointServing` gives :class:`tshc.online.Controller` its ``plan``,
``act_setpoint``, ``drive`` and ``for_setpoint``.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from tshc.engine import reference as ref
from tshc.online.mirror import in_reflected_half, mirror_state, reflected_controls
from tshc.online.poses import check_pose, check_state, pose_index
from tshc.plants import UNITS, Plant, wrap
from tshc.problem.rewards import wrap_angle


class SetpointError(ValueError):
    """A setpoint that no reached goal of the controller certifies (``plan(..., strict=True)``)."""


def setpoint_errors(ctx: dict, z: Sequence[float] | np.ndarray, sp: Sequence[float] | np.ndarray) -> list[float]:
    """One error per tolerance key of state ``z`` from setpoint ``sp``: the plant's ``errors`` hook, else
    ``|z_i - sp_i|`` per state with angles wrapped (``ctx``: :func:`tshc.engine.reference.plant_context`)."""
    plant: Plant = ctx["plant"]
    zz, gg = tuple(float(c) for c in z), tuple(float(c) for c in sp)
    if plant.errors is not None:
        return [float(e) for e in plant.errors(zz, gg, ctx["p"])]
    if plant.tolerance_keys != plant.states:
        raise ValueError(
            f"plant.errors: {plant.name} has the tolerances {list(plant.tolerance_keys)}; setpoint errors need an "
            "errors hook with one error per tolerance"
        )
    return [abs(wrap(a - b)) if i in ctx["angles"] else abs(a - b) for i, (a, b) in enumerate(zip(zz, gg, strict=True))]


def normalised_cost(errors: Sequence[float], weights: Sequence[float]) -> float:
    """``sqrt(sum (w_i e_i)^2)``; a zero error counts 0 whatever its weight (a zero tolerance: weight inf)."""
    acc = 0.0
    for e, w in zip(errors, weights, strict=True):
        t = 0.0 if e == 0.0 else w * e
        acc += t * t
    return math.sqrt(acc)


def inverse_tolerance(tol: float) -> float:
    """The default weight of an error: ``1 / tolerance`` (inf for a zero tolerance)."""
    return 1.0 / tol if tol > 0.0 else math.inf


def describe_value(plant: Plant, name: str, value: float) -> str:
    """``value`` of state or tolerance ``name`` in the plant's display unit (``Plant.units``)."""
    unit = plant.units.get(name)
    if unit is None:
        return f"{name} {value:.3f}"
    return f"{name} {value / UNITS[unit][0]:.2f} {unit}"


@dataclass(frozen=True)
class Plan:
    """How :meth:`SetpointServing.plan` serves a setpoint: the intended goal to feed ``act`` (real frame) with the
    mirror flag for ``reset``, the serving task and its reached goal (real frame), the reached goal's error from
    the setpoint (one per tolerance key, SI units), that task's tolerances, and whether they certify the setpoint
    (every error within its tolerance). ``ctx``: the plant context the errors are computed in."""

    setpoint: tuple[float, ...]
    goal: np.ndarray
    mirror: bool
    task: int
    reached: np.ndarray
    error: dict = field(default_factory=dict)
    tolerance: dict = field(default_factory=dict)
    certified: bool = False
    ctx: dict = field(default_factory=dict, repr=False, compare=False)

    @property
    def substituted(self) -> bool:
        """The goal fed to the network is another state than the setpoint (angles compared wrapped: 315 deg
        served as -45 deg is not a substitution)."""
        return max(setpoint_errors(self.ctx, self.goal, self.setpoint)) > 1e-12

    @property
    def normalised(self) -> float:
        """Largest error over its tolerance (<= 1: certified)."""
        return max(
            (0.0 if e == 0.0 else e * inverse_tolerance(self.tolerance[k]))
            for k, e in self.error.items()
            if k in self.tolerance
        )

    def describe(self, z: Sequence[float]) -> str:
        """A state in the plant's display units, e.g. ``[x 1.000, y 2.000, psi 45.00 deg, v 3.60 km/h]``."""
        plant = self.ctx["plant"]
        return "[" + ", ".join(describe_value(plant, n, float(v)) for n, v in zip(plant.states, z, strict=True)) + "]"

    def describe_setpoint(self) -> str:
        return self.describe(self.setpoint)

    def _describe_keys(self, values: dict) -> str:
        plant = self.ctx["plant"]
        return " / ".join(describe_value(plant, k, float(values[k])) for k in plant.tolerance_keys)

    def describe_error(self) -> str:
        return self._describe_keys(self.error)

    def describe_tolerance(self) -> str:
        return self._describe_keys(self.tolerance)

    def as_dict(self) -> dict:
        """JSON-ready: every field but ``ctx``, ``substituted`` and ``normalised``."""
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


class SetpointServing:
    """Setpoints for :class:`tshc.online.Controller` (a plant with ``pose_states``): the goal tuple that serves a
    setpoint (:meth:`plan`), acting and driving towards it. Reads the controller's ``problem``, ``plant``,
    ``ctx``, ``goal_tuples`` and its ``reset``, ``act`` and ``closed_loop``."""

    problem: Any
    plant: Plant
    ctx: dict
    goal_tuples: list[dict[str, Any]]
    mirror: bool
    u_prev: list[float]
    a_prev: list[float]
    last_plan: Plan | None
    _setpoint: tuple[float, ...] | None
    _goal: np.ndarray | None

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
        ix, iy, ip = pose_index(self.plant, "setpoint")
        if heading_weight is not None:  # the metric of the partition dispatcher (docs/format.md)
            costs = [
                math.hypot(g["reached"][ix] - z[ix], g["reached"][iy] - z[iy])
                + heading_weight * abs(wrap_angle(float(g["reached"][ip]) - float(z[ip])))
                for g in self.goal_tuples
            ]
            return int(np.argmin(costs))
        keys = self.plant.tolerance_keys
        if weights is not None:
            w_user = [float(c) for c in weights]
            if len(w_user) != len(keys) or not all(math.isfinite(c) and c >= 0 for c in w_user):
                raise ValueError(
                    f"weights: {list(weights)!r} must be {len(keys)} finite numbers >= 0 (per {', '.join(keys)})"
                )
        best, best_key = 0, None
        for i, g in enumerate(self.goal_tuples):
            tol = self.problem.tasks[self._tuple_task(i)].tolerance
            zz = [float(c) for c in z] + [float(c) for c in g["reached"][len(z) :]]  # a pose leaves the rest free
            e = setpoint_errors(self.ctx, g["reached"], zz)
            w = w_user if weights is not None else [inverse_tolerance(tol[k]) for k in keys]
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
        """How the controller serves an arbitrary ``setpoint`` (every state, e.g. ``[x, y, psi, v]`` for the
        bicycle; start at the origin, heading 0, standing).

        With a symmetry (``Plant.mirror``) setpoints in the reflected half are mirrored into the trained half
        (paper Sect. IV-C). Of the goal tuples, one whose reached goal lies within its task's tolerances of the
        setpoint is preferred ("certified"); among those (or among all when none is) the smallest normalised
        distance ``sqrt(sum (w_k e_k)^2)`` wins, ties to the first tuple, with the errors ``e_k`` of the reached
        goal (:func:`setpoint_errors`: the bicycle's distance [m], wrapped heading [rad] and speed [m/s]) and by
        default the weights ``1 / tolerance`` of that tuple's task (``weights``: one number per tolerance key for
        every tuple). ``heading_weight`` (m/rad) selects the partition dispatcher's metric
        ``hypot(dx, dy) + w |dpsi|`` instead. The :class:`Plan` says which task serves the setpoint and how far
        its reached goal is from it; with ``strict`` a setpoint that no reached goal certifies raises
        :class:`SetpointError`.
        """
        pose_index(self.plant, "plan")  # ValueError for a plant without a pose
        sp = tuple(check_state(setpoint, self.plant, "setpoint"))
        mirror = self.plant.mirror is not None and in_reflected_half(self.plant, sp)
        z = mirror_state(self.plant, sp) if mirror else list(sp)
        i = self._select(z, weights, heading_weight)
        k = self._tuple_task(i)
        g = self.goal_tuples[i]
        tol = dict(self.problem.tasks[k].tolerance)
        certified = self._certifies(g["reached"], z, tol)
        goal, reached = g["intended"].copy(), g["reached"].copy()
        if mirror:
            goal, reached = np.array(mirror_state(self.plant, goal)), np.array(mirror_state(self.plant, reached))
        err = setpoint_errors(self.ctx, g["reached"], z)
        out = Plan(
            setpoint=sp,
            goal=goal,
            mirror=mirror,
            task=k,
            reached=reached,
            error=dict(zip(self.plant.tolerance_keys, err, strict=True)),
            tolerance=tol,
            certified=certified,
            ctx=self.ctx,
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
        """Controls (e.g. ``[v_t, delta_t]``) that drive towards an arbitrary ``setpoint`` (goal tuples and
        mirroring).

        The goal fed to the network comes from :meth:`plan`, recomputed only when the setpoint changes; if that
        switches the mirror, the actuator memory is carried into the new frame (the reflected channels' memory
        negated), so a setpoint change mid-episode stays continuous in the applied controls. Call
        ``reset(start)`` first. ``last_plan`` holds the plan in use.
        """
        key = tuple(float(c) for c in setpoint)
        if key != self._setpoint:
            p = self.plan(setpoint, weights)
            if p.mirror != self.mirror:
                for k in reflected_controls(self.plant):
                    self.u_prev[k], self.a_prev[k] = -self.u_prev[k], -self.a_prev[k]
                self.mirror = p.mirror
            self._setpoint, self._goal, self.last_plan = key, p.goal, p
        assert self._goal is not None  # set together with self._setpoint
        return self.act(state, self._goal)  # type: ignore[attr-defined]

    def drive(
        self,
        setpoint: Sequence[float],
        start: Sequence[float] | None = None,
        t_max: int | None = None,
        weights: Sequence[float] | None = None,
        strict: bool = False,
        heading_weight: float | None = None,
        obstacles: Sequence | None = None,
    ) -> dict:
        """Drive from ``start`` (default: every state 0, the bicycle at the origin standing) towards
        ``setpoint`` through :meth:`plan`, ``act`` and the plant.

        Stops when the intended goal's test held ``t_goal`` steps (the serving task's tolerances), on a crash
        (leaving the workspace, or the footprint touching one of the serving task's obstacles, reflected in a
        mirrored episode, or of ``obstacles`` when given), or after ``t_max`` steps (default: the serving task's).
        Results are against the *requested* setpoint: ``solved`` (the final state within the serving task's
        tolerances of the setpoint), ``error`` (final state against the setpoint, one per tolerance key:
        :func:`setpoint_errors`). Also ``goal_reached`` and ``parked`` (the served goal's test held ``t_goal``
        steps), ``goal`` (the intended goal fed to the network, real frame), ``mirror``, ``task``,
        ``certified``, ``substituted`` and ``plan`` (:meth:`Plan.as_dict`), with ``closed_loop``'s ``steps``,
        ``path_length``, ``final_state``, ``crashed``, ``collision``, ``min_clearance``, ``states`` and
        ``controls``.
        """
        p = self.plan(setpoint, weights, strict, heading_weight)
        task = self.problem.tasks[p.task]
        z0 = check_pose((0.0,) * self.plant.n_state if start is None else start, self.plant, "start")
        t = task.t_max if t_max is None else int(t_max)
        out = self.closed_loop(z0, p.goal, task, p.mirror, t, obstacles)  # type: ignore[attr-defined]
        final = out["final_state"]
        out["goal_reached"] = out["parked"] = out.pop("solved")
        out["solved"] = self._certifies(final, p.setpoint, p.tolerance)
        out["error"] = dict(zip(self.plant.tolerance_keys, setpoint_errors(self.ctx, final, p.setpoint), strict=True))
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

    def for_setpoint(
        self, z: Sequence[float], weights: Sequence[float] | None = None, heading_weight: float | None = None
    ) -> np.ndarray:
        """The intended goal to feed ``act`` to end near setpoint ``z`` (already in the trained half; the goal
        tuple :meth:`plan` picks; the pose alone, e.g. ``[x, y, psi]``, leaves the other states free)."""
        return self.goal_tuples[self._select(z, weights, heading_weight)]["intended"].copy()
