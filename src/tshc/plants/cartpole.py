"""Inverted pendulum on a cart (paper Sect. IV-B, semantics §7): Barto, Sutton & Anderson's model with friction, as used
by Anderson 1989, with a continuous force. State ``[x, x_dot, theta, theta_dot]``, theta = 0 upright.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, fields

from tshc.plants import Channel, Feature, Plant, sincos, wrap


@dataclass(frozen=True)
class CartPoleParams:
    """Cart-pole parameters with semantics §7 defaults (SI units)."""

    ts: float = 0.02
    gravity: float = 9.8
    mass_cart: float = 1.0
    mass_pole: float = 0.1
    half_length: float = 0.5
    friction_cart: float = 0.0005
    friction_pole: float = 0.000002
    force_max: float = 10.0
    force_min: float = -10.0
    track_limit: float = 2.4

    def __post_init__(self) -> None:
        for f in fields(self):
            val = getattr(self, f.name)
            if not isinstance(val, (int, float)) or not math.isfinite(val):
                raise ValueError(f"model.params.{f.name}: {val!r} must be a finite number")
        for name in ("ts", "mass_cart", "mass_pole", "half_length", "track_limit"):
            if getattr(self, name) <= 0:
                raise ValueError(f"model.params.{name}: {getattr(self, name)} must be > 0")
        for name in ("friction_cart", "friction_pole", "gravity"):
            if getattr(self, name) < 0:
                raise ValueError(f"model.params.{name}: {getattr(self, name)} must be >= 0")
        if not self.force_min < self.force_max:
            raise ValueError(f"model.params.force_min must be < force_max (got {self.force_min} >= {self.force_max})")

    def to_dict(self) -> dict:
        return {k: float(v) for k, v in asdict(self).items()}

    @classmethod
    def from_dict(cls, d: dict) -> CartPoleParams:
        known = {f.name for f in fields(cls)}
        unknown = set(d) - known
        if unknown:
            from tshc.files.validate import did_you_mean

            hint = did_you_mean(sorted(unknown), sorted(known))
            raise ValueError(f"model.params: unknown field(s) {sorted(unknown)}{hint}; allowed: {sorted(known)}")
        return cls(**{k: float(v) for k, v in d.items()})


# ------------------------------------------------------------------------------------------------ the plant
# What the engine compiles (tshc.plants.plant): ``p`` holds CartPoleParams' fields.


def step(z, u, p, ts):
    """Explicit Euler on the old values of the cart-pole with friction (Barto et al. 1983, Anderson 1989)."""
    x, xd, th, thd = z
    force = u[0]
    m = p.mass_cart + p.mass_pole
    mpl = p.mass_pole * p.half_length
    sth, cth = sincos(th)
    sgn = 1.0 if xd > 0.0 else (-1.0 if xd < 0.0 else 0.0)
    thdd = (
        p.gravity * sth
        + cth * (-force - mpl * thd * thd * sth + p.friction_cart * sgn) / m
        - p.friction_pole * thd / mpl
    ) / (p.half_length * (4.0 / 3.0 - p.mass_pole * cth * cth / m))
    xdd = (force + mpl * (thd * thd * sth - thdd * cth) - p.friction_cart * sgn) / m
    return (x + ts * xd, xd + ts * xdd, th + ts * thd, thd + ts * thdd)


def crash(z, p):
    """The cart leaves the track."""
    return abs(z[0]) > p.track_limit


def goal(z, g, tol, p):
    """The pole within ``angle`` of upright (wrapped)."""
    return abs(wrap(z[2])) <= tol[0]


def sincos_features(z, g, a, p):
    """x, x_dot, sin theta, cos theta, theta_dot, to be divided by the feature scale."""
    s, c = sincos(z[2])
    return (z[0], z[1], s, c, z[3])


PLANT = Plant(
    name="cartpole",
    states=("x", "x_dot", "theta", "theta_dot"),
    controls=(Channel("force", "force_min", "force_max"),),
    params=CartPoleParams,
    step=step,
    crash=crash,
    goal=goal,
    tolerances=("angle",),
    angles=("theta",),
    features={"cartpole_sincos": Feature(sincos_features, 5, (2.4, 2.0, 1.0, 1.0, 4.0))},
    doc="Cart-pole with friction (paper Sect. IV-B): x, x_dot, theta, theta_dot; force on the cart.",
)
