"""Dynamic single-track vehicle model: the CommonRoad ST model with linear tyres and load transfer.

Equations: M. Althoff, M. Koschi, R. Manzinger, "CommonRoad: Vehicle Models", version 2020a, Sect. "Single-Track
Model" (ST); the reference implementation is ``vehicle_dynamics_st`` of the PyPI package
``commonroad-vehicle-models`` (``vehiclemodels``). State (reference point: centre of gravity)::

    z = [x, y, delta, v, psi, psi_dot, beta]   (m, m, rad, m/s, rad, rad/s, rad)

inputs: steering velocity ``v_delta`` and longitudinal acceleration ``a_long``, first limited as CommonRoad's
``steering_constraints`` (steering rate window, zero at the steering limits) and ``acceleration_constraints``
(``|a| <= a_max``, the positive limit reduced to ``a_max v_switch / v`` above ``v_switch``, zero at the speed
limits). With ``lf = a``, ``lr = b``, ``l = a + b`` and the axle loads ``g lr - a_long h_s`` and
``g lf + a_long h_s``::

    x'      = v cos(psi + beta)
    y'      = v sin(psi + beta)
    delta'  = v_delta
    v'      = a_long
    psi'    = psi_dot
    psi_dot' = -mu m / (v I_z l) (lf^2 C_Sf (g lr - a h) + lr^2 C_Sr (g lf + a h)) psi_dot
               + mu m / (I_z l) (lr C_Sr (g lf + a h) - lf C_Sf (g lr - a h)) beta
               + mu m / (I_z l) lf C_Sf (g lr - a h) delta
    beta'   = (mu / (v^2 l) (C_Sr (g lf + a h) lr - C_Sf (g lr - a h) lf) - 1) psi_dot
               - mu / (v l) (C_Sr (g lf + a h) + C_Sf (g lr - a h)) beta
               + mu / (v l) C_Sf (g lr - a h) delta

Below ``|v| < 0.1`` m/s the model switches, as CommonRoad does, to the kinematic single-track model with the
reference point at the centre of gravity (``beta_ks = atan(tan(delta) lr / l)``, ``psi' = v cos(beta_ks)
tan(delta) / l``) and CommonRoad's derivatives of ``beta`` and ``psi_dot`` for that regime.

Actuator semantics are the kinematic bicycle's (semantics §2): the network commands a speed and a steering angle
inside the absolute and rate windows (channels ``v`` and ``delta`` read their previous values from the states
``v`` and ``delta``); the step turns them into ``v_delta = (delta_cmd - delta) / ts`` and ``a_long = (v_cmd - v) /
ts`` for the ST right-hand side, so one controller runs on both models.

Integration (our choice): one linearly implicit Euler step. ``x, y, delta, v, psi`` are explicit Euler; the pair
``(psi_dot, beta)`` -- linear in itself with coefficients that depend on ``v``, ``a_long`` only -- is implicit
Euler with the coefficients frozen at the step's start: ``(I - ts A) dz = ts f(z)``. First order like Euler, but
stable at any speed: the lateral modes have eigenvalues of about ``-200 / v`` 1/s, so explicit Euler at ts = 0.01
s diverges below about 1 m/s, the walking speeds of the heading-change tasks. In the kinematic regime every state
is explicit Euler. The right-hand side and the lateral block ``A`` come from one helper, :func:`dynamics`, which
both :func:`rhs` and ``step`` call.

Reversing (our deviation, parameter ``reverse_st``): the ST model's linear tyre slips assume forward motion; for
``v <= -0.1`` m/s its lateral modes are unstable (eigenvalues of about ``+200 / |v|`` 1/s: a reversing rollout
reaches yaw rates of hundreds of rad/s within half a second). CommonRoad applies it anyway; by default
single_track uses the kinematic regime for every ``v < 0.1`` m/s, i.e. the ST equations for forward driving only.
``reverse_st = 1`` restores CommonRoad's switch (``|v| < 0.1``) exactly.

Parameters: CommonRoad vehicles 1 (Ford Escort), 2 (BMW 320i, the default) and 3 (VW Vanagon) from
``parameters_vehicle{1,2,3}`` and the shared tyre set (``mu = p_dy1``, ``C_Sf = C_Sr = -p_ky1 / p_dy1``); pick one
with :func:`vehicle` or ``[model] params = { vehicle = 1 }``; every field can be overridden.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, fields, replace

from tshc.plants import KMH, Channel, Feature, Plant, sincos, sqrt, wrap
from tshc.plants.bicycle import BicycleParams, vvc_values, vvc_window

# CommonRoad vehicle parameters (vehiclemodels 3.0.2, parameters/parameters_vehicle{1,2,3}.yaml and
# parameters_tire.yaml): a, b [m], m [kg], I_z [kg m^2], h_s [m], steering min/max [rad], steering v_min/v_max
# [rad/s], longitudinal v_min/v_max/v_switch [m/s], a_max [m/s^2].
_P_DY1, _P_KY1 = 1.0489, -21.92
VEHICLES = {
    1: ("ford_escort", 0.88392, 1.50876, 1225.8878467253344, 1538.8533713561394, 0.59436, 0.91, 45.8, -13.9, 4.755),
    2: ("bmw_320i", 1.1561957064, 1.4227170936, 1093.2952334674046, 1791.5995300122856, 0.61373004, 1.066, 50.8,
        -13.9, 7.319),
    3: ("vw_vanagon", 1.1507916024, 1.3211363976000001, 1478.8979637767998, 2473.1176915564442, 0.804490644, 1.023,
        41.7, -11.2, 7.824),
}  # fmt: skip
VEHICLE_NAMES = {v[0]: k for k, v in VEHICLES.items()}


@dataclass(frozen=True)
class SingleTrackParams:
    """ST parameters (SI units). The first block is CommonRoad's vehicle 2; ``v_min`` ... ``ddelta_max`` are the
    controller's channel windows (semantics §2), by default CommonRoad's speed, acceleration and steering limits."""

    ts: float = 0.01
    a: float = 1.1561957064  # m, centre of gravity to front axle (lf)
    b: float = 1.4227170936  # m, centre of gravity to rear axle (lr)
    m: float = 1093.2952334674046  # kg
    I_z: float = 1791.5995300122856  # kg m^2, yaw inertia
    h_s: float = 0.61373004  # m, centre of gravity height (load transfer)
    mu: float = _P_DY1  # friction coefficient
    C_Sf: float = -_P_KY1 / _P_DY1  # 1/rad, front cornering stiffness per unit load
    C_Sr: float = -_P_KY1 / _P_DY1  # 1/rad, rear cornering stiffness per unit load
    g: float = 9.81  # m/s^2
    steer_min: float = -1.066  # rad (steering_constraints)
    steer_max: float = 1.066
    steer_v_min: float = -0.4  # rad/s
    steer_v_max: float = 0.4
    long_v_min: float = -13.9  # m/s (acceleration_constraints)
    long_v_max: float = 50.8
    v_switch: float = 7.319  # m/s, above it the positive acceleration limit is a_max v_switch / v
    a_max: float = 11.5  # m/s^2
    # ---- the controller's windows (the kinematic bicycle's channel semantics)
    v_min: float = -13.9
    v_max: float = 50.8
    dv_min: float = -11.5
    dv_max: float = 11.5
    delta_min: float = -1.066
    delta_max: float = 1.066
    ddelta_min: float = -0.4
    ddelta_max: float = 0.4
    #: 1: CommonRoad's ST equations also for v <= -0.1 m/s (unstable there, module doc); 0: kinematic for v < 0.1
    reverse_st: float = 0.0

    def __post_init__(self) -> None:
        for f in fields(self):
            val = getattr(self, f.name)
            if isinstance(val, bool) or not isinstance(val, (int, float)) or not math.isfinite(val):
                raise ValueError(f"model.params.{f.name}: {val!r} must be a finite number")
        for name in ("ts", "a", "b", "m", "I_z", "mu", "C_Sf", "C_Sr", "g", "v_switch", "a_max"):
            if not getattr(self, name) > 0:
                raise ValueError(f"model.params.{name}: {getattr(self, name)} must be > 0")
        if self.reverse_st not in (0.0, 1.0):
            raise ValueError(f"model.params.reverse_st: {self.reverse_st} must be 0 or 1")
        if self.h_s < 0:
            raise ValueError(f"model.params.h_s: {self.h_s} must be >= 0 m")
        for lo, hi in (
            ("steer_min", "steer_max"),
            ("steer_v_min", "steer_v_max"),
            ("long_v_min", "long_v_max"),
            ("v_min", "v_max"),
            ("dv_min", "dv_max"),
            ("delta_min", "delta_max"),
            ("ddelta_min", "ddelta_max"),
        ):
            if not getattr(self, lo) < getattr(self, hi):
                raise ValueError(f"model.params.{lo} must be < {hi} (got {getattr(self, lo)} >= {getattr(self, hi)})")
        for name in ("dv_min", "ddelta_min", "steer_v_min"):
            if getattr(self, name) > 0:
                raise ValueError(f"model.params.{name}: {getattr(self, name)} must be <= 0")
        if not (-math.pi / 2 < self.delta_min <= 0 <= self.delta_max < math.pi / 2):
            raise ValueError("model.params.delta_min/delta_max must contain 0 and lie in (-90, 90) deg")

    @property
    def wheelbase(self) -> float:
        return self.a + self.b

    def to_dict(self) -> dict:
        return {k: float(v) for k, v in asdict(self).items()}

    @classmethod
    def from_config(cls, d: dict) -> SingleTrackParams:
        """``[model] params`` of a config: an optional ``vehicle`` (1, 2, 3 or ford_escort, bmw_320i,
        vw_vanagon) picks the base record, any other key overrides one field."""
        d = dict(d)
        base = vehicle(d.pop("vehicle", 2))
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(d) - known)
        if unknown:
            raise ValueError(f"model.params: unknown field(s) {unknown}; allowed: vehicle, {', '.join(sorted(known))}")
        for k, v in d.items():
            if isinstance(v, bool) or not isinstance(v, (int, float)):
                raise ValueError(f"model.params.{k}: {v!r} must be a number")
        return replace(base, **{k: float(v) for k, v in d.items()})


def vehicle(which: int | str = 2, **overrides: float) -> SingleTrackParams:
    """The parameter record of CommonRoad vehicle ``which`` (1, 2, 3 or its name), with ``overrides``."""
    key = VEHICLE_NAMES.get(which, which) if isinstance(which, str) else which
    if isinstance(key, float) and float(key).is_integer():
        key = int(key)
    if isinstance(key, bool) or key not in VEHICLES:
        names = ", ".join(f"{k} ({v[0]})" for k, v in VEHICLES.items())
        raise ValueError(f"model.params.vehicle: {which!r} is not a CommonRoad vehicle; use {names}")
    _, a, b, m, I_z, h_s, steer, v_max, v_min, v_switch = VEHICLES[key]
    base = SingleTrackParams(
        a=a, b=b, m=m, I_z=I_z, h_s=h_s, steer_min=-steer, steer_max=steer, long_v_min=v_min, long_v_max=v_max,
        v_switch=v_switch, v_min=v_min, v_max=v_max, delta_min=-steer, delta_max=steer,
    )  # fmt: skip
    return replace(base, **overrides)


def understeer_gradient(p: SingleTrackParams) -> float:
    """K [s^2/m^2] of the linear single-track model, ``r / delta = v / (l (1 + K v^2))``, without load transfer:
    axle cornering stiffnesses ``C_af = mu C_Sf m g lr / l``, ``C_ar = mu C_Sr m g lf / l`` and
    ``K = m / l^2 (lr / C_af - lf / C_ar)`` (Rajamani, Vehicle Dynamics and Control, eq. 3.24 with K_V = K l)."""
    l = p.a + p.b
    c_af = p.mu * p.C_Sf * p.m * p.g * p.b / l
    c_ar = p.mu * p.C_Sr * p.m * p.g * p.a / l
    return p.m / (l * l) * (p.b / c_af - p.a / c_ar)


def kinematic_twin(p: SingleTrackParams, **overrides) -> BicycleParams:
    """The kinematic bicycle with the same wheelbase and the same channel windows (for model-mismatch runs)."""
    kw = {k: getattr(p, k) for k in ("ts", "v_min", "v_max", "dv_min", "dv_max")}
    kw |= {k: getattr(p, k) for k in ("delta_min", "delta_max", "ddelta_min", "ddelta_max")}
    return BicycleParams(wheelbase=p.a + p.b, **(kw | overrides))


# ------------------------------------------------------------------------------------------------ the plant
# What the engine compiles (tshc.plants.plant): plain scalar arithmetic, ``p`` the packed parameters (the record's
# fields,
# then the VVC's kind code, margin and radius).


def dynamics(z, w, p):
    """The ST right-hand side for the inputs ``w = (v_delta, a_long)`` before the input constraints, and what the
    implicit step needs: ``(f, kinematic, a11, a12, a21, a22)``, ``A = [[a11, a12], [a21, a22]]`` the lateral
    modes' coefficients (``f``'s ``(psi_dot, beta)`` entries are ``A (psi_dot, beta) + b`` outside the kinematic
    regime)."""
    x, y, delta, v, psi, r, beta = z
    sv_in, a_in = w
    sv_c = p.steer_v_min if sv_in <= p.steer_v_min else (p.steer_v_max if sv_in >= p.steer_v_max else sv_in)
    s_stop = ((delta <= p.steer_min) & (sv_in <= 0.0)) | ((delta >= p.steer_max) & (sv_in >= 0.0))
    sv = 0.0 if s_stop else sv_c
    v_hi = v if v > p.v_switch else p.v_switch
    pos_lim = p.a_max * p.v_switch / v_hi if v > p.v_switch else p.a_max
    a_stop = ((v <= p.long_v_min) & (a_in <= 0.0)) | ((v >= p.long_v_max) & (a_in >= 0.0))
    acc = 0.0 if a_stop else (-p.a_max if a_in <= -p.a_max else (pos_lim if a_in >= pos_lim else a_in))
    kin = (v < 0.1) & ((v > -0.1) | (p.reverse_st == 0.0))
    lwb = p.a + p.b
    sd, cd = sincos(delta)
    td = sd / cd
    tb = td * p.b / lwb
    cbk = 1.0 / sqrt(1.0 + tb * tb)
    sbk = tb * cbk
    sp, cp = sincos(psi)
    k_x = v * (cbk * cp - sbk * sp)
    k_y = v * (sbk * cp + cbk * sp)
    k_psi = v * cbk * td / lwb
    tt = td * td * p.b / lwb
    k_beta = p.b * sv / (lwb * cd * cd * (1.0 + tt * tt))
    sb, cb = sincos(beta)
    k_r = (acc * cb * td - v * sb * k_beta * td + v * cb * sv / (cd * cd)) / lwb
    vs = 0.1 if kin else v
    ff = p.C_Sf * (p.g * p.b - acc * p.h_s)
    fr = p.C_Sr * (p.g * p.a + acc * p.h_s)
    c_r = p.mu * p.m / (p.I_z * lwb)
    a11 = -c_r / vs * (p.a * p.a * ff + p.b * p.b * fr)
    a12 = c_r * (p.b * fr - p.a * ff)
    a21 = p.mu / (vs * vs * lwb) * (fr * p.b - ff * p.a) - 1.0
    a22 = -p.mu / (vs * lwb) * (fr + ff)
    d_r = a11 * r + a12 * beta + c_r * p.a * ff * delta
    d_beta = a21 * r + a22 * beta + p.mu / (vs * lwb) * ff * delta
    spb, cpb = sincos(psi + beta)
    f = (
        k_x if kin else v * cpb,
        k_y if kin else v * spb,
        sv,
        acc,
        k_psi if kin else r,
        k_r if kin else d_r,
        k_beta if kin else d_beta,
    )
    return (f, kin, a11, a12, a21, a22)


def rhs(z, w, p):
    """CommonRoad ``vehicle_dynamics_st(z, w)``: the ST right-hand side with the input constraints, for the inputs
    ``w = (v_delta, a_long)`` before the constraints (module doc)."""
    f, kin, a11, a12, a21, a22 = dynamics(z, w, p)
    return f


def step(z, u, p, ts):
    """One linearly implicit Euler step of the ST model (module doc) with the applied speed and steering angle."""
    x, y, delta, v, psi, r, beta = z
    f, kin, a11, a12, a21, a22 = dynamics(z, ((u[1] - delta) / ts, (u[0] - v) / ts), p)
    dx, dy, ddelta, dv, dpsi, dr, dbeta = f
    # (I - ts A) (dr, dbeta) = ts (d_r, d_beta): implicit in the lateral modes; explicit in the kinematic regime
    m11, m12, m21, m22 = 1.0 - ts * a11, -ts * a12, -ts * a21, 1.0 - ts * a22
    det = m11 * m22 - m12 * m21
    ir = ts * (m22 * dr - m12 * dbeta) / det
    ib = ts * (m11 * dbeta - m21 * dr) / det
    return (
        x + ts * dx,
        y + ts * dy,
        delta + ts * ddelta,
        v + ts * dv,
        psi + ts * dpsi,
        r + (ts * dr if kin else ir),
        beta + (ts * dbeta if kin else ib),
    )


def path(z, u, zn, p, ts):
    """Negative distance the centre of gravity moved in the step."""
    dx, dy = zn[0] - z[0], zn[1] - z[1]
    return -sqrt(dx * dx + dy * dy)


def goal(z, g, tol, p):
    """Eq. (1) on the centre of gravity: distance, wrapped heading error and speed error within the tolerances."""
    ex, ey = z[0] - g[0], z[1] - g[1]
    e = wrap(z[4] - g[4])
    return (sqrt(ex * ex + ey * ey) <= tol[0]) & (abs(e) <= tol[1]) & (abs(z[3] - g[3]) <= tol[2])


def goal_delta(z, g, a, p):
    """The kinematic bicycle's ``goal_delta`` (x, y, psi, v) for the rear axle: the bicycle's reference point, so a
    controller trained on the kinematic bicycle reads the same quantity (rear axle = CoG - lr (cos psi, sin psi))."""
    sp, cp = sincos(z[4])
    sg, cg = sincos(g[4])
    return (g[0] - p.b * cg - z[0] + p.b * cp, g[1] - p.b * sg - z[1] + p.b * sp, g[4] - z[4], g[3] - z[3])


def goal_delta_steer(z, g, a, p):
    """``st_goal_delta`` and the previous raw steering output (the bicycle's ``goal_delta_steer``)."""
    sp, cp = sincos(z[4])
    sg, cg = sincos(g[4])
    dx = g[0] - p.b * cg - z[0] + p.b * cp
    dy = g[1] - p.b * sg - z[1] + p.b * sp
    return (dx, dy, g[4] - z[4], g[3] - z[3], a[1])


def goal_delta_dyn(z, g, a, p):
    """``st_goal_delta_steer`` with the yaw rate and the slip angle (scaled) before the steering output."""
    sp, cp = sincos(z[4])
    sg, cg = sincos(g[4])
    dx = g[0] - p.b * cg - z[0] + p.b * cp
    dy = g[1] - p.b * sg - z[1] + p.b * sp
    return (dx, dy, g[4] - z[4], g[3] - z[3], z[5], z[6], a[1])


SCALE = (1.0, 1.0, math.pi, 5.0 * KMH)

PLANT = Plant(
    name="single_track",
    states=("x", "y", "delta", "v", "psi", "psi_dot", "beta"),
    controls=(
        Channel("v", "v_min", "v_max", "dv_min", "dv_max", prev_state="v", window=vvc_window),
        Channel("delta", "delta_min", "delta_max", "ddelta_min", "ddelta_max", prev_state="delta"),
    ),
    params=SingleTrackParams,
    step=step,
    path=path,
    goal=goal,
    tolerances=("distance", "heading", "speed"),
    angles=("psi",),
    workspace_states=("x", "y"),
    features={
        "st_goal_delta_steer": Feature(goal_delta_steer, 5, SCALE, n_scale=4),
        "st_goal_delta": Feature(goal_delta, 4, SCALE),
        "st_goal_delta_dyn": Feature(goal_delta_dyn, 7, SCALE + (0.5, 0.05), n_scale=6),
    },
    extra_params=("vvc_kind", "vvc_margin", "vvc_radius"),
    pack_extra=vvc_values,
    doc="CommonRoad single-track model (ST, linear tyres, load transfer); commanded speed and steering angle.",
)

#: feature vector on single_track that reads what each kinematic-bicycle feature vector reads
FEATURE_TWIN = {"goal_delta": "st_goal_delta", "goal_delta_steer": "st_goal_delta_steer"}


# ------------------------------------------------------------------------------------------------ model mismatch
def task_from_bicycle(task, params: SingleTrackParams):
    """The kinematic-bicycle task (rear-axle pose) as a single_track task: the same poses and speeds with the
    centre of gravity ``lr`` ahead of the rear axle, zero steering angle, yaw rate and slip angle."""
    from dataclasses import replace as _replace

    def cog(z):
        x, y, psi, v = z
        return (x + params.b * math.cos(psi), y + params.b * math.sin(psi), 0.0, v, psi, 0.0, 0.0)

    ws = task.workspace
    return _replace(task, start=cog(task.start), goal=cog(task.goal), workspace=ws)


def on_single_track(problem, params: SingleTrackParams | None = None):
    """The kinematic-bicycle ``problem`` on single_track (model mismatch): same network, reward, VVC, tolerances
    and horizons; tasks via :func:`task_from_bicycle`; the feature vector that reads the same quantities
    (:data:`FEATURE_TWIN`, same scale). ``params`` default: vehicle 2 with the bicycle's channel windows and time
    step. A theta trained on ``problem`` then runs unchanged: ``tshc.engine.evaluate(on_single_track(pr), theta)``."""
    from tshc.problem import Problem
    from tshc.problem.tasks import TaskSet

    if problem.model_name != "kinematic_bicycle":
        raise ValueError(f"model.name: on_single_track takes a kinematic_bicycle problem, got {problem.model_name}")
    if problem.model.gears:
        raise ValueError("model.params.gears: single_track has no gear channel")
    if params is None:
        m = problem.model
        keep = ("ts", "v_min", "v_max", "dv_min", "dv_max", "delta_min", "delta_max", "ddelta_min", "ddelta_max")
        params = vehicle(2, **{k: getattr(m, k) for k in keep})
    from tshc.problem.features import Features

    return Problem(
        tasks=TaskSet([task_from_bicycle(t, params) for t in problem.tasks]),
        network=problem.network,
        features=Features(FEATURE_TWIN[problem.features.name], problem.features.scale),
        model=params,
        vvc=problem.vvc,
        reward=problem.reward,
        model_name="single_track",
        rich_weights=None if problem.reward != "rich" else (1.0,) * 7,
    )
