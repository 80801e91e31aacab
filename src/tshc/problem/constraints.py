"""Actuator windows and virtual velocity constraints (paper Sect. III-B, eq. 9; docs/design.md).

The plain-Python functions here are the readable reference; the numba kernels carry their own copies
(``tshc.plants.bicycle``) and the tests hold both against each other and against hand-computed values.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from tshc.plants import KMH

VVC_KINDS = ("none", "constant_margin", "spatial")
VVC_NONE, VVC_CONSTANT_MARGIN, VVC_SPATIAL = 0, 1, 2


@dataclass(frozen=True)
class VVC:
    """A virtual velocity constraint (paper Sect. III-B).

    ``constant_margin``: speed kept in ``[vg - margin, vg + margin]`` (variant 2, Exp. 3/4).
    ``spatial``: the absolute limits shrink affinely towards ``vg`` inside ``radius`` of the goal (eq. 9).
    """

    kind: str = "none"
    margin: float = 5.0 * KMH
    radius: float = 5.0

    def __post_init__(self) -> None:
        if self.kind not in VVC_KINDS:
            raise ValueError(f"vvc.kind: {self.kind!r} is not one of {', '.join(VVC_KINDS)}")
        if not (math.isfinite(self.margin) and self.margin > 0):
            raise ValueError(f"vvc.margin: {self.margin} must be a finite number > 0 (m/s)")
        if not (math.isfinite(self.radius) and self.radius > 0):
            raise ValueError(f"vvc.radius: {self.radius} must be a finite number > 0 (m)")

    @property
    def code(self) -> int:
        return VVC_KINDS.index(self.kind)

    def to_dict(self) -> dict:
        if self.kind == "none":
            return {"kind": "none"}
        if self.kind == "constant_margin":
            return {"kind": "constant_margin", "margin": self.margin}
        return {"kind": "spatial", "radius": self.radius}

    @classmethod
    def from_dict(cls, d: dict) -> VVC:
        kind = d.get("kind", "none")
        kw = {"kind": kind}
        if "margin" in d:
            kw["margin"] = float(d["margin"])
        if "radius" in d:
            kw["radius"] = float(d["radius"])
        return cls(**kw)


def vvc_bounds(vvc: VVC, v_min: float, v_max: float, v_goal: float, e_d: float) -> tuple[float, float]:
    """Virtual speed bounds ``(vmin_t, vmax_t)`` before intersection with the absolute limits (paper eq. 9).

    ``e_d`` is the distance to the goal measured before the step.
    """
    if vvc.kind == "none":
        return v_min, v_max
    if vvc.kind == "constant_margin":
        return v_goal - vvc.margin, v_goal + vvc.margin
    if e_d >= vvc.radius:
        return v_min, v_max
    f = e_d / vvc.radius
    return v_goal + (v_min - v_goal) * f, v_goal + (v_max - v_goal) * f


def clip(a: float, lo: float, hi: float) -> float:
    """``min(max(a, lo), hi)``."""
    return min(max(a, lo), hi)


def rate_window(
    prev: float, lo_abs: float, hi_abs: float, rate_lo: float, rate_hi: float, ts: float
) -> tuple[float, float]:
    """Window ``[lo, hi]`` for an actuator with absolute bounds and a rate limit (docs/plants.md).

    When the (virtual) absolute window lies out of reach of the rate window this step, the physical rate
    limit wins: both ends collapse onto the reachable point nearest to the absolute window.
    """
    r_lo = prev + rate_lo * ts
    r_hi = prev + rate_hi * ts
    lo = max(lo_abs, r_lo)
    hi = min(hi_abs, r_hi)
    if lo > hi:
        p = clip(clip(prev, lo_abs, hi_abs), r_lo, r_hi)
        return p, p
    return lo, hi


def scale_output(u: float, lo: float, hi: float) -> float:
    """Affine map of a network output in [-1, 1] onto ``[lo, hi]`` (Alg. 1 step 14's output scaling)."""
    return lo + (u + 1.0) * 0.5 * (hi - lo)
