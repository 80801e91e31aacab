"""The cart-pole of semantics §7 written out by hand (Barto, Sutton & Anderson's model with friction, libm sin/cos),
for cross-checking the plant path."""

from __future__ import annotations

import math

from tshc.plants.cartpole import CartPoleParams
from tshc.problem.constraints import clip, scale_output


def _sgn(a: float) -> float:
    return 1.0 if a > 0 else (-1.0 if a < 0 else 0.0)


def accelerations(z, force: float, p: CartPoleParams) -> tuple[float, float]:
    """``(x_ddot, theta_ddot)`` of semantics §7 (sgn(0) = 0)."""
    _, xd, th, thd = z
    m = p.mass_cart + p.mass_pole
    s, c = math.sin(th), math.cos(th)
    thdd = (
        p.gravity * s
        + c * (-force - p.mass_pole * p.half_length * thd * thd * s + p.friction_cart * _sgn(xd)) / m
        - p.friction_pole * thd / (p.mass_pole * p.half_length)
    ) / (p.half_length * (4.0 / 3.0 - p.mass_pole * c * c / m))
    xdd = (force + p.mass_pole * p.half_length * (thd * thd * s - thdd * c) - p.friction_cart * _sgn(xd)) / m
    return xdd, thdd


def reference_step(z, u, p: CartPoleParams):
    """One semantics §7 step: ``(z_next, force)``; explicit Euler on the old values."""
    force = scale_output(clip(float(u[0]), -1.0, 1.0), p.force_min, p.force_max)
    x, xd, th, thd = (float(c) for c in z)
    xdd, thdd = accelerations(z, force, p)
    return (x + p.ts * xd, xd + p.ts * xdd, th + p.ts * thd, thd + p.ts * thdd), force
