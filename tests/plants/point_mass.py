"""A user plant for the tests: a point mass on a line (states x, v; one force channel with rate limits)."""

from dataclasses import dataclass

from tshc.plants import Channel, Feature, Plant


@dataclass(frozen=True)
class Params:
    ts: float = 0.05
    mass: float = 2.0
    f_min: float = -1.0
    f_max: float = 1.0
    df_min: float = -4.0
    df_max: float = 4.0


def step(z, u, p, ts):
    x, v = z
    return (x + ts * v, v + ts * u[0] / p.mass)


def delta(z, g, a, p):
    return (g[0] - z[0], g[1] - z[1], a[0])


PLANT = Plant(
    name="point_mass",
    states=("x", "v"),
    controls=(Channel("force", "f_min", "f_max", "df_min", "df_max"),),
    params=Params,
    step=step,
    features={"delta": Feature(delta, 3, (1.0, 1.0), n_scale=2)},
)
