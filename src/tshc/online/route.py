"""Receding operation with target resets: a controller driven through a sequence of setpoints (a route).

Routes are for a plant with a pose (``Plant.pose_states``: x, y, heading) whose dynamics do not depend on where it
stands and which way it faces (its other states are body-frame quantities, like the bicycle's speed), so each leg
is planned in the frame of the pose the car has when the leg begins: the next setpoint (given in the route's frame,
the start pose's) is expressed relative to that pose, :meth:`tshc.online.Controller.plan` picks the goal tuple and
mirroring for it, and the controller sees its state in that frame until the leg ends. The plant itself is simulated
in the route's frame, optionally with other parameters than the controller was trained on (``params``: a perturbed
machine).

A leg ends when the intended goal is reached (the goal test of training, eq. 1-2, where ``done`` latches), on a
crash, after its ``switch_after_s`` (the setpoint moves on, done or not: "the setpoint moved every 2 s") or after
``max_s`` (default: the serving task's horizon). The actuators carry over from leg to leg: the speed and steering
the car has at a reset are the controller's previous controls for the rate windows of the next leg (a real car does
not jump its steering to 0); the network's own previous output and recurrent state start afresh, as at every task
start of training."""

from __future__ import annotations

import dataclasses
import math
import tomllib
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from tshc.engine import reference as ref
from tshc.files.runfiles import path_m
from tshc.files.validate import ValidationError, keys, number, table
from tshc.online.controller import Controller
from tshc.online.poses import pose_index
from tshc.online.setpoints import setpoint_errors
from tshc.problem.tasks import DEG, KMH

ROUTE_KEYS = ("start", "setpoint", "params", "weights", "strict")
START_KEYS = ("x", "y", "psi_deg", "v_kmh")
SETPOINT_KEYS = ("x", "y", "psi_deg", "v_kmh", "switch_after_s", "max_s")


@dataclasses.dataclass(frozen=True)
class Leg:
    """One setpoint of a route, ``[x m, y m, psi rad, v m/s]`` in the route's frame, and when to move on."""

    setpoint: tuple[float, float, float, float]
    switch_after_s: float | None = None
    max_s: float | None = None


@dataclasses.dataclass(frozen=True)
class Route:
    """A start pose, the legs, and the simulated machine's parameters where they differ from the controller's."""

    legs: tuple[Leg, ...]
    start: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0)
    params: dict[str, float] = dataclasses.field(default_factory=dict)
    weights: tuple[float, float, float] | None = None
    strict: bool = False


def _pose(d: dict, where: str, allowed: Sequence[str]) -> tuple[float, float, float, float]:
    keys(d, where, allowed, required=("x", "y"))
    x, y = number(d["x"], f"{where}.x"), number(d["y"], f"{where}.y")
    psi = number(d.get("psi_deg", 0.0), f"{where}.psi_deg") * DEG
    v = number(d.get("v_kmh", 0.0), f"{where}.v_kmh") * KMH
    return (x, y, psi, v)


def parse_route(doc: dict, controller: Controller | None = None) -> Route:
    """Validate a route document (TOML tables, docs/usage.md "Routes"); ValidationError names the field."""
    table(doc, "route")
    keys(doc, "route", ROUTE_KEYS, required=("setpoint",))
    rows = doc["setpoint"]
    if not isinstance(rows, list) or not rows:
        raise ValidationError("setpoint: give the route as one or more [[setpoint]] tables")
    legs = []
    for k, row in enumerate(rows):
        where = f"setpoint[{k}]"
        table(row, where)
        sp = _pose(row, where, SETPOINT_KEYS)
        sw = row.get("switch_after_s")
        mx = row.get("max_s")
        legs.append(
            Leg(
                sp,
                None if sw is None else number(sw, f"{where}.switch_after_s", lo=0.0, lo_open=True),
                None if mx is None else number(mx, f"{where}.max_s", lo=0.0, lo_open=True),
            )
        )
    start = _pose(table(doc.get("start", {"x": 0.0, "y": 0.0}), "start"), "start", START_KEYS)
    params = table(doc.get("params", {}), "params")
    if controller is not None:
        allowed = [n for n in controller.plant.param_names if n != "ts"]
        keys(params, "params", allowed)
    ov = {k: number(v, f"params.{k}") for k, v in params.items()}
    w = doc.get("weights")
    weights = None
    if w is not None:
        if not isinstance(w, list) or len(w) != 3:
            raise ValidationError(f"weights: {w!r} must be 3 numbers >= 0 (per m, per rad, per m/s)")
        weights = (
            number(w[0], "weights[0]", lo=0.0),
            number(w[1], "weights[1]", lo=0.0),
            number(w[2], "weights[2]", lo=0.0),
        )
    strict = doc.get("strict", False)
    if not isinstance(strict, bool):
        raise ValidationError(f"strict: {strict!r} must be true or false")
    return Route(tuple(legs), start, ov, weights, strict)


def load_route(path: str | Path, controller: Controller | None = None) -> Route:
    """Read and validate a route TOML file."""
    with open(path, "rb") as f:
        try:
            doc = tomllib.load(f)
        except tomllib.TOMLDecodeError as e:
            raise ValidationError(f"route: {path} is not valid TOML ({e})") from None
    return parse_route(doc, controller)


def to_frame(z: Sequence[float], origin: Sequence[float], pose: tuple[int, int, int] = (0, 1, 2)) -> tuple[float, ...]:
    """State ``z`` seen from the pose of state ``origin``: its pose (the states at the indices ``pose``: x, y,
    heading; the bicycle's (0, 1, 2)) translated by the origin's, then rotated by minus its heading; the other
    states as they are."""
    ix, iy, ip = pose
    dx, dy = z[ix] - origin[ix], z[iy] - origin[iy]
    c, s = math.cos(origin[ip]), math.sin(origin[ip])
    out = [float(v) for v in z]
    out[ix], out[iy], out[ip] = c * dx + s * dy, -s * dx + c * dy, z[ip] - origin[ip]
    return tuple(out)


def run_route(ctl: Controller, route: Route) -> dict:
    """Drive ``route`` with ``ctl`` (a plant with a pose, module doc) in simulation; one record per leg and the
    totals.

    Each leg: ``setpoint`` (route frame), the serving ``task``, ``certified``, ``mirror``, ``done`` (the intended
    goal reached), ``solved`` (the final state within the serving task's tolerances of the *requested* setpoint),
    ``error`` (final state against the setpoint, one per tolerance key: the bicycle's distance m, wrapped heading
    rad, speed m/s), ``steps``, ``time_s``, ``path_m`` (the driven path length, m), ``crashed`` and ``ended_by``
    (done | switch | max_s | crash). Totals: ``legs_solved``, ``n_legs``, ``time_s``, ``path_m``, ``params``.
    """
    pose = pose_index(ctl.plant, "route")
    if ctl.plant.n_state != 4:
        raise ValueError(
            f"route: a route's setpoints are [x, y, psi, v]; {ctl.plant.name} has {ctl.plant.n_state} states "
            f"({', '.join(ctl.plant.states)})"
        )
    problem = ctl.problem
    sim_problem = dataclasses.replace(problem, model=dataclasses.replace(problem.model, **route.params))
    sim = ref.plant_context(sim_problem)  # the simulated machine (perturbed where params say so)
    plant, ts = ctl.plant, float(problem.model.ts)
    z = tuple(float(c) for c in route.start)
    states, controls, leg_of = [z], [], []
    legs: list[dict] = []
    u_prev: list[float] | None = None
    for k, leg in enumerate(route.legs):
        origin = z
        local_sp = to_frame(leg.setpoint, origin, pose)
        p = ctl.plan(local_sp, route.weights, route.strict)
        task = problem.tasks[p.task]
        ctl.reset(to_frame(z, origin, pose), mirror=p.mirror)
        if u_prev is not None:  # the actuators carry over (module doc)
            ctl.u_prev = list(u_prev)
        if leg.switch_after_s is not None:
            limit, why = int(round(leg.switch_after_s / ts)), "switch"
        elif leg.max_s is not None:
            limit, why = int(round(leg.max_s / ts)), "max_s"
        else:
            limit, why = task.t_max, "max_s"
        ended, crashed, steps, P, run = why, False, 0, 0.0, 0
        goal_local = tuple(float(c) for c in p.goal)
        for _t in range(limit):
            u = tuple(float(c) for c in ctl.act(to_frame(z, origin, pose), goal_local))
            zn = tuple(float(c) for c in plant.step(z, u, sim["p"], sim["ts"]))
            if plant.path is not None:
                P += float(plant.path(z, u, zn, sim["p"], sim["ts"]))
            z = zn
            steps += 1
            states.append(z)
            controls.append(u)
            leg_of.append(k)
            if ref.crashed(sim, z, None):
                ended, crashed = "crash", True
                break
            # the goal test of training (eq. 1-2) on the intended goal, as Controller.drive ends an episode
            run = run + 1 if ref.goal_flag(ctl.ctx, to_frame(z, origin, pose), goal_local, task.tolerance) else 0
            if run >= task.t_goal and leg.switch_after_s is None:
                ended = "done"
                break
        u_prev = list(ctl.u_prev)
        err = setpoint_errors(ctl.ctx, z, leg.setpoint)
        tol = dict(task.tolerance)
        keys = ctl.plant.tolerance_keys
        legs.append(
            {
                "leg": k,
                "setpoint": list(leg.setpoint),
                "task": p.task,
                "certified": p.certified,
                "mirror": p.mirror,
                "done": ended == "done" or run >= task.t_goal,
                "solved": (not crashed) and all(e <= tol[c] for e, c in zip(err, keys, strict=True)),
                "error": dict(zip(keys, err, strict=True)),
                "steps": steps,
                "time_s": steps * ts,
                "path_m": path_m(P),
                "crashed": crashed,
                "ended_by": ended,
            }
        )
        if crashed:
            break
    return {
        "legs": legs,
        "legs_solved": sum(leg["solved"] for leg in legs),
        "n_legs": len(route.legs),
        "time_s": sum(leg["time_s"] for leg in legs),
        "path_m": sum(leg["path_m"] for leg in legs),
        "params": dict(route.params),
        "states": np.array(states),
        "controls": np.array(controls),
        "leg_of_step": np.array(leg_of, dtype=np.int64),
    }


def route_figure(result: dict, ax: Any = None) -> Any:
    """The driven path, one colour per leg, each setpoint an arrow and each leg's end an x."""
    from tshc.plots.figures import car_axes, heading_arrow, new_axes

    fig, ax = new_axes(ax, (7.5, 6))
    st, leg_of = result["states"], result["leg_of_step"]
    for leg in result["legs"]:
        k = leg["leg"]
        idx = np.flatnonzero(leg_of == k) + 1
        pts = st[np.concatenate([[idx[0] - 1], idx])] if idx.size else st[:1]
        c = f"C{k % 10}"
        status = "solved" if leg["solved"] else "not solved"
        ax.plot(pts[:, 0], pts[:, 1], color=c, lw=1.2, label=f"leg {k}: task {leg['task']}, {status}")
        ax.plot(pts[-1, 0], pts[-1, 1], "x", color=c)
        heading_arrow(ax, leg["setpoint"], c, length=1.0, lw=1.0)
    ax.plot(st[0, 0], st[0, 1], "ko", ms=4, label="start")
    ax.legend(fontsize=7, loc="best")
    car_axes(ax, f"route: {result['legs_solved']}/{result['n_legs']} legs solved (arrows: setpoints, x: leg ends)")
    fig.tight_layout()
    return fig


def summary(result: dict) -> dict:
    """The JSON-ready part of a :func:`run_route` result (no state arrays)."""
    return {k: v for k, v in result.items() if k not in ("states", "controls", "leg_of_step")}
