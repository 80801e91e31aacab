"""A user plant for the tests: a double pendulum with a torque at its base joint, chaotic in free swing.

Two equal point masses m on massless rods of length l, angles th1, th2 from the downward vertical (counter-clockwise)
and their rates; the torque tau acts on the first rod. The standard equations of motion (e.g. Goldstein, "Classical
Mechanics", the double pendulum), with d = th1 - th2 and D = 3 - cos(2 d):

    w1' = (-3 g sin(th1) - g sin(th1 - 2 th2) - 2 sin(d) (w2^2 l + w1^2 l cos(d))) / (l D) + tau / (m l^2)
    w2' = 2 sin(d) (2 w1^2 l + 2 g cos(th1) + w2^2 l cos(d)) / (l D)

integrated with explicit Euler. Started with both rods high, a small difference in the last bits of sin and cos grows
by orders of magnitude over a few seconds: the plain-Python reference (libm) and the kernel (its own sin and cos)
part ways on such a rollout while both simulate the same equations.
"""

from dataclasses import dataclass

from tshc.plants import Channel, Feature, Plant, sincos, wrap


@dataclass(frozen=True)
class Params:
    ts: float = 0.01  # s
    mass: float = 1.0  # kg, each bob
    length: float = 0.1  # m, each rod
    gravity: float = 9.81  # m/s^2
    tau_min: float = -2.0  # N m
    tau_max: float = 2.0  # N m


def step(z, u, p, ts):
    th1, th2, w1, w2 = z
    s1, c1 = sincos(th1)
    sd, cd = sincos(th1 - th2)
    s12, _ = sincos(th1 - 2.0 * th2)
    den = p.length * (3.0 - (cd * cd - sd * sd))
    a1 = (-3.0 * p.gravity * s1 - p.gravity * s12 - 2.0 * sd * p.length * (w2 * w2 + w1 * w1 * cd)) / den
    a1 = a1 + u[0] / (p.mass * p.length * p.length)
    a2 = 2.0 * sd * (2.0 * w1 * w1 * p.length + 2.0 * p.gravity * c1 + w2 * w2 * p.length * cd) / den
    return (th1 + ts * w1, th2 + ts * w2, w1 + ts * a1, w2 + ts * a2)


def delta(z, g, a, p):
    """Goal minus state, the angles wrapped."""
    return (wrap(g[0] - z[0]), wrap(g[1] - z[1]), g[2] - z[2], g[3] - z[3])


PLANT = Plant(
    name="double_pendulum",
    states=("th1", "th2", "w1", "w2"),
    controls=(Channel("tau", "tau_min", "tau_max"),),
    params=Params,
    step=step,
    angles=("th1", "th2"),
    features={"delta": Feature(delta, 4, (1.0, 1.0, 5.0, 5.0))},
    doc="Double pendulum, torque at the base joint: chaotic in free swing.",
)
