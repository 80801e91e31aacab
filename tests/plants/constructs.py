"""A user plant for the tests: a damped pendulum whose functions use every construct docs/plants.md allows.

States theta (from upright, rad) and omega (rad/s), one torque channel; explicit Euler. The functions are written to
exercise the list of "What a plant function may contain": a docstring, assignments and tuple unpacking (nested
from a helper), numbers of each kind, arithmetic with ``**``, chained comparisons, ``==`` and ``!=``, conditional
expressions, ``not``, ``&`` and ``|``, indexing of argument tuples and of locals, ``abs``/``min``/``max``, every
elementary function of tshc.plants, ``math.pi``/``math.e``/``math.tau``,
module constants (an int and a float), ``p.field`` and helpers that get ``p`` and call further helpers.
"""

import math
from dataclasses import dataclass

from tshc.plants import Channel, Feature, Plant, cos, floor, sin, sincos, sqrt, tanh, wrap

GAIN = 2
DAMPING = 0.05


@dataclass(frozen=True)
class Params:
    ts: float = 0.02
    mass: float = 1.0
    length: float = 0.5
    gravity: float = 9.81
    u_min: float = -3.0
    u_max: float = 3.0


def torque(f, p):
    """A helper of a helper: the angular acceleration of the torque."""
    return f / (p.mass * p.length**GAIN)


def accel(th, w, f, p):
    """A helper returning a nested tuple."""
    s, c = sincos(th)
    return ((p.gravity / p.length * s, c), -DAMPING * w + torque(f, p))


def step(z, u, p, ts):
    """Explicit Euler; a runaway rate is frozen."""
    th, w = z
    (a_g, _), a_u = accel(th, w, u[0], p)
    fast = not (abs(w) < 50.0)
    wn = w if fast else w + ts * (a_g + a_u)
    return (th + ts * w, wn)


def goal(z, g, tol, p):
    e = wrap(z[0] - g[0])
    near = -tol[0] <= e <= tol[0]
    slow = abs(z[1] - g[1]) <= tol[1]
    return near & slow & (z[1] == z[1])


def crash(z, p):
    return (z[1] != z[1]) | (abs(z[1]) > 100.0) | False


def path(z, u, zn, p, ts):
    d = zn[0] - z[0]
    return -sqrt(d * d + 0.0 * min(u[0], 0.0) ** 2)


def window(z, g, p):
    lo = p.u_min * (1.0 if abs(z[1]) < 20.0 else 0.5)
    return lo, p.u_max


def features(z, g, a, p):
    e = wrap(g[0] - z[0])
    pair = (e, tanh(z[1] / 10.0))
    turns = floor(z[0] / math.tau + 0.5)
    side = 1.0 if (e > 0.0) != (z[1] > 0.0) else -1
    return (
        pair[0],
        g[1] - z[1],
        max(-1.0, min(1.0, pair[1])),
        cos(e) * math.e / math.e,
        turns + a[0],
        side + 0 * sin(math.pi),
    )


PLANT = Plant(
    name="constructs",
    states=("theta", "omega"),
    controls=(Channel("torque", "u_min", "u_max", window=window),),
    params=Params,
    step=step,
    goal=goal,
    tolerances=("angle", "rate"),
    crash=crash,
    path=path,
    angles=("theta",),
    features={"all": Feature(features, 6, (1.0, 5.0, 1.0, 1.0, 1.0, 1.0))},
    doc="A damped pendulum written with every construct a plant function may contain.",
)
