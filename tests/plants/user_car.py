"""A user's car model for the tests: the kinematic bicycle's equations under another name, with its own parameter
record. It declares what the online path reads from a plant (pose states, a symmetry, a hold value, an errors
hook, units), so it gets setpoints, mirroring, holding and routes exactly like the built-in bicycle."""

import math
from dataclasses import dataclass, field

from tshc.plants import KMH, Channel, Feature, Mirror, Plant, sincos, sqrt, wrap

DEG = math.pi / 180.0


@dataclass(frozen=True)
class CarParams:
    ts: float = 0.01
    wheelbase: float = 3.5
    v_min: float = -10.0 * KMH
    v_max: float = 50.0 * KMH
    dv_min: float = -4.0
    dv_max: float = 2.5
    delta_min: float = -35.0 * DEG
    delta_max: float = 35.0 * DEG
    ddelta_min: float = -60.0 * DEG
    ddelta_max: float = 60.0 * DEG
    body_front: float = field(default=4.4, metadata={"kernel": False})
    body_rear: float = field(default=1.0, metadata={"kernel": False})
    body_width: float = field(default=1.9, metadata={"kernel": False})


def speed_window(z, g, p):
    ex, ey = z[0] - g[0], z[1] - g[1]
    e_d = sqrt(ex * ex + ey * ey)
    f = e_d / p.vvc_radius
    inside = e_d < p.vvc_radius
    lo_sp = g[3] + (p.v_min - g[3]) * f if inside else p.v_min
    hi_sp = g[3] + (p.v_max - g[3]) * f if inside else p.v_max
    lo_cm, hi_cm = g[3] - p.vvc_margin, g[3] + p.vvc_margin
    is_cm, is_spatial = p.vvc_kind == 1, p.vvc_kind == 2
    lo = lo_sp if is_spatial else (lo_cm if is_cm else p.v_min)
    hi = hi_sp if is_spatial else (hi_cm if is_cm else p.v_max)
    return lo, hi


def step(z, u, p, ts):
    x, y, psi, _ = z
    v, delta = u
    sp, cp = sincos(psi)
    sd, cd = sincos(delta)
    return (x + ts * v * cp, y + ts * v * sp, psi + ts / p.wheelbase * v * (sd / cd), v)


def path(z, u, zn, p, ts):
    sp, cp = sincos(z[2])
    dx = ts * u[0] * cp
    dy = ts * u[0] * sp
    return -sqrt(dx * dx + dy * dy)


def goal(z, g, tol, p):
    gx, gy = z[0] - g[0], z[1] - g[1]
    e = wrap(z[2] - g[2])
    return (sqrt(gx * gx + gy * gy) <= tol[0]) & (abs(e) <= tol[1]) & (abs(z[3] - g[3]) <= tol[2])


def errors(z, g, p):
    gx, gy = z[0] - g[0], z[1] - g[1]
    return (sqrt(gx * gx + gy * gy), abs(wrap(z[2] - g[2])), abs(z[3] - g[3]))


def goal_delta(z, g, a, p):
    return (g[0] - z[0], g[1] - z[1], g[2] - z[2], g[3] - z[3])


def goal_delta_steer(z, g, a, p):
    return (g[0] - z[0], g[1] - z[1], g[2] - z[2], g[3] - z[3], a[1])


def speed_constraint(problem):
    vvc = problem.vvc
    return float(vvc.code), vvc.margin, vvc.radius


PLANT = Plant(
    name="user_car",
    states=("x", "y", "psi", "v"),
    controls=(
        Channel("v", "v_min", "v_max", "dv_min", "dv_max", prev_state="v", window=speed_window, hold=0.0),
        Channel("delta", "delta_min", "delta_max", "ddelta_min", "ddelta_max"),
    ),
    params=CarParams,
    step=step,
    path=path,
    goal=goal,
    tolerances=("distance", "heading", "speed"),
    angles=("psi",),
    workspace_states=("x", "y"),
    pose_states=("x", "y", "psi"),
    features={
        "goal_delta": Feature(goal_delta, 4, (1.0, 1.0, math.pi, 5.0 / 3.6)),
        "goal_delta_steer": Feature(goal_delta_steer, 5, (1.0, 1.0, math.pi, 5.0 / 3.6), n_scale=4),
    },
    extra_params=("vvc_kind", "vvc_margin", "vvc_radius"),
    pack_extra=speed_constraint,
    mirror=Mirror(states=("y", "psi"), controls=("delta",), by="psi"),
    errors=errors,
    units={"psi": "deg", "v": "km/h", "heading": "deg", "speed": "km/h"},
)
