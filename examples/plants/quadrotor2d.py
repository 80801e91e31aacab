"""Planar quadrotor: a tshc plant defined outside the package ("bring your own plant", docs/plants.md).

The standard planar quadrotor (Tedrake, Underactuated Robotics, chapter "Acrobots, Cart-Poles, and Quadrotors",
its planar quadrotor model), x to the right, z up, theta counter-clockwise, rotor 1 at +r on the body axis:

    m x''     = -(T1 + T2) sin(theta)
    m z''     =  (T1 + T2) cos(theta) - m g
    I theta'' =  r (T1 - T2)

integrated with explicit Euler (positions from the old velocities, velocities from the accelerations at the old
state and the applied thrusts). Mass, arm and inertia are the defaults of Tedrake's planar quadrotor (drake /
underactuated, "based on Bouadi, Bouchoucha, Tadjine 2007"); T_max (thrust-to-weight 2), the thrust slew rates,
the tilt limit and the time step are chosen here. As for every rate-limited channel, a task starts with the
previous thrust 0: the rotors spin up within the first steps (3 steps to hover thrust at 100 N/s).

Tolerance keys: ``distance`` (m, planar distance to the goal position), ``angle`` (rad, |wrapped theta error|),
``speed`` (m/s, planar speed error) and ``rate`` (rad/s, |theta_dot error|).
"""

from dataclasses import dataclass

from tshc.plants import Channel, Feature, Plant, sincos, sqrt, wrap


@dataclass(frozen=True)
class Params:
    """Planar quadrotor parameters (SI units)."""

    mass: float = 0.486  # kg
    arm: float = 0.25  # m, rotor to centre of mass
    inertia: float = 0.00383  # kg m^2
    gravity: float = 9.81  # m/s^2
    T_min: float = 0.0  # N, per rotor
    T_max: float = 4.77  # N, per rotor: thrust-to-weight 2
    dT_min: float = -100.0  # N/s, rotor thrust slew rate: 0 to T_max in 48 ms
    dT_max: float = 100.0  # N/s
    theta_max: float = 1.0  # rad: a larger tilt is a crash
    z_ground: float = 0.0  # m: below it is a crash
    ts: float = 0.01  # s


def step(z, u, p, ts):
    """Explicit Euler on the planar quadrotor with the applied thrusts u = (T1, T2)."""
    x, h, th, xd, hd, thd = z
    s, c = sincos(th)
    thrust = u[0] + u[1]
    xdd = -thrust * s / p.mass
    hdd = thrust * c / p.mass - p.gravity
    thdd = p.arm * (u[0] - u[1]) / p.inertia
    return (x + ts * xd, h + ts * hd, th + ts * thd, xd + ts * xdd, hd + ts * hdd, thd + ts * thdd)


def crash(z, p):
    """Below the ground or tilted past theta_max."""
    return (z[1] < p.z_ground) | (abs(z[2]) > p.theta_max)


def goal(z, g, tol, p):
    """Position, angle, planar speed and angular rate within the tolerances (distance, angle, speed, rate)."""
    ex, ez, evx, evz = z[0] - g[0], z[1] - g[1], z[3] - g[3], z[4] - g[4]
    near = sqrt(ex * ex + ez * ez) <= tol[0]
    level = abs(wrap(z[2] - g[2])) <= tol[1]
    slow = (sqrt(evx * evx + evz * evz) <= tol[2]) & (abs(z[5] - g[5]) <= tol[3])
    return near & level & slow


def path(z, u, zn, p, ts):
    """Negative planar distance flown in the step."""
    dx, dz = zn[0] - z[0], zn[1] - z[1]
    return -sqrt(dx * dx + dz * dz)


def goal_delta(z, g, a, p):
    """Goal minus state: position, wrapped angle and the rates."""
    return (g[0] - z[0], g[1] - z[1], wrap(g[2] - z[2]), g[3] - z[3], g[4] - z[4], g[5] - z[5])


PLANT = Plant(
    name="quadrotor2d",
    states=("x", "z", "theta", "x_dot", "z_dot", "theta_dot"),
    controls=(Channel("T1", "T_min", "T_max", "dT_min", "dT_max"), Channel("T2", "T_min", "T_max", "dT_min", "dT_max")),
    params=Params,
    step=step,
    crash=crash,
    goal=goal,
    tolerances=("distance", "angle", "speed", "rate"),
    path=path,
    angles=("theta",),
    workspace_states=("x", "z"),
    features={"quad_goal_delta": Feature(goal_delta, 6, (1.0, 1.0, 0.5, 1.0, 1.0, 2.0))},
    doc="Planar quadrotor: x, z, theta and their rates; rotor thrusts T1, T2 with slew-rate limits.",
)
