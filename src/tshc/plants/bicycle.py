"""Kinematic bicycle model (paper Sect. II-B, semantics §1-2).

State ``z = [x, y, psi, v]`` plus the actuator memory ``delta_prev``; control ``a = [v, delta]`` commanded
directly, its rate limits make speed acceleration-limited and steering rate-limited.

Gear channel (optional): ``BicycleParams(gears=((lo_0, hi_0), ..., (lo_{n-1}, hi_{n-1})))`` adds n extra
network outputs after speed and steering. Their softmax picks the gear with the largest probability, i.e. the
argmax of the outputs (softmax is monotone; ties go to the lowest gear), and that gear's speed range [lo_g, hi_g]
is intersected with the absolute/VVC speed bounds before the rate window (semantics §2 step 3); where the two are
disjoint the gear range wins. The rate limits still hold: when the gear range is out of reach this step, the
speed moves towards it as fast as the rate limit allows (semantics §2's empty-window rule).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field, fields
from typing import Any

from tshc.plants import KMH, Channel, Defaults, Feature, Mirror, Plant, sincos, sqrt, wrap

DEG = math.pi / 180.0


@dataclass(frozen=True)
class BicycleParams:
    """Parameters of the kinematic bicycle with semantics §1 defaults (SI units: m, s, rad, m/s)."""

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
    #: speed range [v_lo, v_hi] (m/s) per gear, e.g. reverse, low, high; empty: no gear channel (module doc)
    gears: tuple[tuple[float, float], ...] = ()
    #: footprint (semantics §10): rear axle to front bumper, rear axle to rear bumper, body width (m); only the
    #: collision test reads them (not packed into the step's parameter vector)
    body_front: float = field(default=4.4, metadata={"kernel": False})
    body_rear: float = field(default=1.0, metadata={"kernel": False})
    body_width: float = field(default=1.9, metadata={"kernel": False})

    def __post_init__(self) -> None:
        for f in fields(self):
            if f.name == "gears":
                continue
            val = getattr(self, f.name)
            if not isinstance(val, (int, float)) or not math.isfinite(val):
                raise ValueError(f"model.params.{f.name}: {val!r} must be a finite number")
        if self.ts <= 0:
            raise ValueError(f"model.params.ts: {self.ts} must be > 0 s")
        if self.wheelbase <= 0:
            raise ValueError(f"model.params.wheelbase: {self.wheelbase} must be > 0 m")
        if not (self.body_front + self.body_rear > 0 and self.body_width > 0):
            raise ValueError(
                f"model.params.body_front/body_rear/body_width: the footprint needs body_front + body_rear > 0 and "
                f"body_width > 0 m (got {self.body_front}, {self.body_rear}, {self.body_width})"
            )
        for lo, hi in (
            ("v_min", "v_max"),
            ("dv_min", "dv_max"),
            ("delta_min", "delta_max"),
            ("ddelta_min", "ddelta_max"),
        ):
            if not getattr(self, lo) < getattr(self, hi):
                raise ValueError(f"model.params.{lo} must be < {hi} (got {getattr(self, lo)} >= {getattr(self, hi)})")
        for name in ("dv_min", "ddelta_min"):
            if getattr(self, name) > 0:
                raise ValueError(f"model.params.{name}: {getattr(self, name)} must be <= 0")
        for name in ("dv_max", "ddelta_max"):
            if getattr(self, name) < 0:
                raise ValueError(f"model.params.{name}: {getattr(self, name)} must be >= 0")
        if not (-math.pi / 2 < self.delta_min and self.delta_max < math.pi / 2):
            raise ValueError("model.params.delta_min/delta_max must lie in (-90, 90) deg")
        if self.delta_min > 0 or self.delta_max < 0:
            raise ValueError("model.params: the steering range [delta_min, delta_max] must contain 0")
        object.__setattr__(self, "gears", _check_gears(self.gears, self.v_min, self.v_max))

    @classmethod
    def car(cls, name: str = "default", **kw) -> BicycleParams:
        """A named vehicle (:data:`CARS`): its wheelbase and footprint, the other fields from ``kw``."""
        if name not in CARS:
            raise ValueError(f"model.car: {name!r} is not one of {', '.join(CARS)}")
        return cls(**{**CARS[name], **kw})

    @property
    def body_length(self) -> float:
        return self.body_front + self.body_rear

    @property
    def n_gears(self) -> int:
        """Extra network outputs of the gear channel (0: none)."""
        return len(self.gears)

    def gear_of(self, u) -> int:
        """The gear the outputs ``u`` select: argmax of ``u[2:2 + n_gears]`` (= argmax of their softmax), the
        lowest index on ties; 0 when there is no gear channel."""
        g, best = 0, u[2] if self.gears else 0.0
        for q in range(1, len(self.gears)):
            if u[2 + q] > best:
                g, best = q, u[2 + q]
        return g

    @property
    def r_min(self) -> float:
        """Minimum turning radius ``wheelbase / tan(delta_max)`` (for the symmetric default range)."""
        return self.wheelbase / math.tan(min(self.delta_max, -self.delta_min))

    def to_dict(self) -> dict:
        """Every parameter as a float; ``gears`` (a list of [v_lo, v_hi]) only when there is a gear channel."""
        d: dict[str, Any] = {k: float(v) for k, v in asdict(self).items() if k != "gears"}
        if self.gears:
            d["gears"] = [[lo, hi] for lo, hi in self.gears]
        return d

    @classmethod
    def from_dict(cls, d: dict) -> BicycleParams:
        known = {f.name for f in fields(cls)}
        unknown = set(d) - known
        if unknown:
            from tshc.files.validate import did_you_mean

            hint = did_you_mean(sorted(unknown), sorted(known))
            raise ValueError(f"model.params: unknown field(s) {sorted(unknown)}{hint}; allowed: {sorted(known)}")
        kw: dict[str, Any] = {k: float(v) for k, v in d.items() if k != "gears"}
        if "gears" in d:
            kw["gears"] = d["gears"]
        return cls(**kw)


#: named vehicles: the default passenger car on the paper's 3.5 m wheelbase (0.9 m front, 1.0 m rear overhang,
#: 1.9 m wide), and the TPCAP benchmark car (wheelbase 2.8 m, overhangs 0.96 m front / 0.929 m rear, 1.942 m wide)
CARS = {
    "default": {"wheelbase": 3.5, "body_front": 4.4, "body_rear": 1.0, "body_width": 1.9},
    "tpcap": {"wheelbase": 2.8, "body_front": 2.8 + 0.96, "body_rear": 0.929, "body_width": 1.942},
}

#: most gears a gear channel may have
MAX_GEARS = 8


def _check_gears(gears, v_min: float, v_max: float) -> tuple[tuple[float, float], ...]:
    """Validate ``gears``: 0 or 2 .. MAX_GEARS pairs with v_min <= v_lo < v_hi <= v_max, finite."""
    try:
        out = tuple((float(lo), float(hi)) for lo, hi in gears)
    except (TypeError, ValueError):
        raise ValueError(f"model.params.gears: {gears!r} must be a list of [v_lo, v_hi] pairs (m/s)") from None
    if len(out) == 1 or len(out) > MAX_GEARS:
        raise ValueError(
            f"model.params.gears: {len(out)} gear(s); a gear channel needs 2 to {MAX_GEARS} gears (or none)"
        )
    for g, (lo, hi) in enumerate(out):
        if not (math.isfinite(lo) and math.isfinite(hi) and v_min <= lo < hi <= v_max):
            raise ValueError(
                f"model.params.gears[{g}]: [{lo}, {hi}] must satisfy v_min <= v_lo < v_hi <= v_max "
                f"(v_min, v_max = {v_min}, {v_max} m/s)"
            )
    return out


# ------------------------------------------------------------------------------------------------ the plant
# The functions below are what the engine compiles (tshc.plants.plant): plain scalar arithmetic, ``p`` the packed
# parameters (BicycleParams' fields, then the VVC's kind code, margin and radius).


def vvc_window(z, g, p):
    """Virtual velocity constraint on the speed channel (paper eq. 9): none, constant margin or spatial."""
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
    """Explicit Euler on the kinematic bicycle (paper Sect. II-B) with the applied speed and steering."""
    x, y, psi, _ = z
    v, delta = u
    sp, cp = sincos(psi)
    sd, cd = sincos(delta)
    return (x + ts * v * cp, y + ts * v * sp, psi + ts / p.wheelbase * v * (sd / cd), v)


def path(z, u, zn, p, ts):
    """Negative path increment of the step, from the Euler increments themselves."""
    sp, cp = sincos(z[2])
    dx = ts * u[0] * cp
    dy = ts * u[0] * sp
    return -sqrt(dx * dx + dy * dy)


def goal(z, g, tol, p):
    """Eq. (1): distance, wrapped heading error and speed error within the task's tolerances."""
    gx, gy = z[0] - g[0], z[1] - g[1]
    e = wrap(z[2] - g[2])
    return (sqrt(gx * gx + gy * gy) <= tol[0]) & (abs(e) <= tol[1]) & (abs(z[3] - g[3]) <= tol[2])


def goal_delta(z, g, a, p):
    """Goal minus state (x, y, psi, v), to be divided by the feature scale (paper Sect. II-C)."""
    return (g[0] - z[0], g[1] - z[1], g[2] - z[2], g[3] - z[3])


def goal_delta_steer(z, g, a, p):
    """``goal_delta`` and the previous raw steering output (paper Sect. IV-C)."""
    return (g[0] - z[0], g[1] - z[1], g[2] - z[2], g[3] - z[3], a[1])


def errors(z, g, p):
    """Distance to the goal position, wrapped heading error and speed error (the tolerances' order)."""
    gx, gy = z[0] - g[0], z[1] - g[1]
    return (sqrt(gx * gx + gy * gy), abs(wrap(z[2] - g[2])), abs(z[3] - g[3]))


def vvc_values(problem) -> tuple[float, float, float]:
    if problem is None:
        from tshc.problem.constraints import VVC

        return _vvc_values_of(VVC())
    return _vvc_values_of(problem.vvc)


def _vvc_values_of(vvc) -> tuple[float, float, float]:
    return float(vvc.code), vvc.margin, vvc.radius


PLANT = Plant(
    name="kinematic_bicycle",
    states=("x", "y", "psi", "v"),
    controls=(
        Channel("v", "v_min", "v_max", "dv_min", "dv_max", prev_state="v", window=vvc_window, gears=True, hold=0.0),
        Channel("delta", "delta_min", "delta_max", "ddelta_min", "ddelta_max"),
    ),
    params=BicycleParams,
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
    pack_extra=vvc_values,
    mirror=Mirror(states=("y", "psi"), controls=("delta",), by="psi"),
    errors=errors,
    units={"psi": "deg", "v": "km/h", "delta": "deg", "heading": "deg", "speed": "km/h"},
    defaults=Defaults(
        feature="goal_delta_steer",
        vvc="constant_margin",
        tasks="heading_grid",
        tolerance={"distance": 0.25, "heading": 1.0, "speed": 5.0},
    ),
    doc="Kinematic bicycle (paper Sect. II-B): x, y, heading, speed; commanded speed and steering angle.",
)
