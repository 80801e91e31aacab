"""Inverted pendulum on a cart (paper Sect. IV-B, semantics §7): Barto, Sutton & Anderson's model with friction, as used
by Anderson 1989, with a continuous force. State ``[x, x_dot, theta, theta_dot]``, theta = 0 upright.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, fields
from typing import Any

import numpy as np

from tshc.plants import DEG, Channel, Defaults, Feature, Plant, TaskKind, sincos, wrap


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


# ------------------------------------------------------------------------------------------------ the tasks
def tolerance(angle_deg: float = 12.0) -> dict:
    """The goal tolerance (semantics §7, key ``angle``, radians) from degrees; the paper uses +-12 deg."""
    if not (math.isfinite(angle_deg) and 0.0 < angle_deg < 180.0):
        raise ValueError(f"angle_deg: {angle_deg!r} must be a number in (0, 180) degrees")
    return {"angle": angle_deg * DEG}


def stabilise(theta0_deg: float = 2.0, t_max: int = 500, t_goal: int = 250, angle_deg: float = 12.0):
    """Paper Sect. IV-B, first basic problem: keep the pole upright, starting at rest near the top.

    Start ``[0, 0, theta0, 0]`` with a small offset ``theta0`` (default 2 deg, so that doing nothing is not a
    solution); solved when ``|wrap(theta)| <= angle`` for ``t_goal`` consecutive steps (eq. 2, semantics §7).
    """
    from tshc.problem.tasks import Task

    if not (math.isfinite(theta0_deg) and abs(theta0_deg) < angle_deg):
        raise ValueError(
            f"theta0_deg: {theta0_deg!r} must lie strictly inside the goal band (-{angle_deg}, {angle_deg}) degrees"
        )
    return Task(
        start=(0.0, 0.0, theta0_deg * DEG, 0.0),
        goal=(0.0, 0.0, 0.0, 0.0),
        tolerance=tolerance(angle_deg),
        t_max=t_max,
        t_goal=t_goal,
    )


def swing_up(t_max: int = 500, t_goal: int = 250, angle_deg: float = 12.0):
    """Paper Sect. IV-B, second basic problem: swing the pole up from hanging at rest (theta = pi, semantics §7) and
    hold it within ``angle`` of upright for ``t_goal`` consecutive steps (eq. 2)."""
    from tshc.problem.tasks import Task

    return Task(
        start=(0.0, 0.0, math.pi, 0.0),
        goal=(0.0, 0.0, 0.0, 0.0),
        tolerance=tolerance(angle_deg),
        t_max=t_max,
        t_goal=t_goal,
    )


#: the named tasks of the config task kind ``cartpole``
TASKS = ("swing_up", "stabilise")


def config_tasks(options: dict, tol: dict, t_max: int, t_goal: int) -> list:
    """``[tasks] kind = "cartpole"``: ``names`` (default both of :data:`TASKS`) and the stabilise start offset
    ``theta0_deg`` (default 2), inside the goal band; every task keeps exactly the tolerance given."""
    from dataclasses import replace

    from tshc.files.validate import number

    names = options.get("names", list(TASKS))
    if not isinstance(names, list) or not names or any(n not in TASKS for n in names):
        raise ValueError(f"tasks.names: {names!r} must be a non-empty list of {', '.join(TASKS)}")
    angle = tol["angle"] * 180.0 / math.pi
    theta0 = number(options.get("theta0_deg", 2.0), "tasks.theta0_deg")
    if not abs(theta0) < angle:
        raise ValueError(f"tasks.theta0_deg: {theta0!r} must lie in (-{angle:g}, {angle:g}) deg (the goal band)")
    out = [
        swing_up(t_max=t_max, t_goal=t_goal, angle_deg=angle)
        if name == "swing_up"
        else stabilise(theta0_deg=theta0, t_max=t_max, t_goal=t_goal, angle_deg=angle)
        for name in names
    ]
    # the task builders recompute the tolerance from degrees; keep exactly the one given
    return [replace(t, tolerance=dict(tol)) for t in out]


# ------------------------------------------------------------------------------------------------ the figure
def figure(trajs: list[dict], problem: Any, axes: Any = None) -> Any:
    """Pole angle [deg] (wrapped, with the goal band), cart position [m] (with the track limits) and applied
    force [N] against time [s], one line per task; into three given axes or a new figure (``tshc plot``)."""
    from tshc.plots.figures import new_axes_column
    from tshc.problem.rewards import wrap_angle

    ts = problem.model.ts
    fig, axes = new_axes_column(3, axes, (8, 7.5))
    for k, tr in enumerate(trajs):
        st = tr["states"]
        t = np.arange(len(st)) * ts
        ang = np.array([wrap_angle(a) for a in st[:, 2]]) / DEG
        label = f"task {k}: start {st[0, 2] / DEG:g} deg, {'solved' if tr['solved'] else 'not solved'}"
        axes[0].plot(t, ang, lw=1, label=label)
        axes[1].plot(t, st[:, 0], lw=1)
        axes[2].plot(t[1:], tr["controls"][:, 0], lw=0.8)
    band = problem.tasks[0].tolerance["angle"] / DEG
    for s in (-band, band):
        axes[0].axhline(s, color="k", ls=":", lw=0.8)
    for s in (-problem.model.track_limit, problem.model.track_limit):
        axes[1].axhline(s, color="r", ls=":", lw=0.8)
    axes[0].set_ylabel("pole angle [deg]")
    axes[1].set_ylabel("cart position [m]")
    axes[2].set_ylabel("force [N]")
    axes[2].set_xlabel("time [s]")
    axes[0].legend(fontsize=7, loc="best")
    for ax in axes:
        ax.grid(True, alpha=0.3)
    fig.tight_layout()
    return fig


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
    units={"angle": "deg"},
    tolerance_bounds={"angle": (0.0, 180.0)},
    defaults=Defaults(hidden=(64, 64), tasks="cartpole", t_max=500, t_goal=250, tolerance={"angle": 12.0}),
    task_kinds={"cartpole": TaskKind(config_tasks, keys=("names", "theta0_deg"))},
    figures={"cartpole": figure},
    doc="Cart-pole with friction (paper Sect. IV-B): x, x_dot, theta, theta_dot; force on the cart.",
)
