"""The single_track plant against the field's reference (CommonRoad ``vehiclemodels``), the linear single-track
steady state, the integrator's order, and the generated kernel against the plain-Python reference."""

from __future__ import annotations

import dataclasses
import math
import random

import numpy as np
import pytest

from tshc.plants import get_plant
from tshc.plants import single_track as st

vm = pytest.importorskip("vehiclemodels", reason="commonroad-vehicle-models (the test extra) is not installed")
from vehiclemodels import vehicle_dynamics_st as vd_st_module  # noqa: E402
from vehiclemodels.parameters_vehicle1 import parameters_vehicle1  # noqa: E402
from vehiclemodels.parameters_vehicle2 import parameters_vehicle2  # noqa: E402
from vehiclemodels.parameters_vehicle3 import parameters_vehicle3  # noqa: E402
from vehiclemodels.vehicle_dynamics_st import vehicle_dynamics_st  # noqa: E402

PLANT = get_plant("single_track")
RTOL = 1e-12  # relative to max(1, |f|): the terms reach 1e3 near v = 0.1 m/s, rounding differs in the last bits


def _record(params):
    return PLANT.record(params, None)


def _random_state(rng: random.Random, regime: str):
    if regime == "kinematic":
        v = rng.uniform(-0.0999, 0.0999)
    elif regime == "reverse":
        v = rng.uniform(-13.9, -0.1)
    else:
        v = rng.uniform(0.1, 50.8)
    z = [rng.uniform(-100, 100), rng.uniform(-100, 100), rng.uniform(-1.066, 1.066), v, rng.uniform(-7, 7)]
    z += [rng.uniform(-2.0, 2.0), rng.uniform(-0.6, 0.6)]
    if rng.random() < 0.1:  # at the steering limit
        z[2] = rng.choice([-1.066, 1.066])
    if rng.random() < 0.05 and regime != "kinematic":  # at the speed limit of the regime
        z[3] = 50.8 if regime == "dynamic" else -13.9
    w = [rng.uniform(-0.8, 0.8), rng.uniform(-20.0, 20.0)]
    return z, w


def _close(a, b) -> float:
    return max(abs(x - y) / max(1.0, abs(y)) for x, y in zip(a, b, strict=True))


@pytest.mark.parametrize("regime", ["dynamic", "kinematic", "reverse"])
def test_rhs_equals_commonroad_vehicle2(regime):
    """rhs == vehicle_dynamics_st(parameters_vehicle2()) at 3000 seeded random states and inputs per regime
    (CommonRoad's own switch: reverse_st = 1)."""
    p = _record(st.vehicle(2, reverse_st=1.0))
    cr = parameters_vehicle2()
    rng = random.Random(17)
    worst = 0.0
    for _ in range(3000):
        z, w = _random_state(rng, regime)
        worst = max(worst, _close(st.rhs(z, w, p), vehicle_dynamics_st(z, w, cr)))
    assert worst <= RTOL


def test_default_reverse_is_commonroads_kinematic_branch(monkeypatch):
    """Default (reverse_st = 0): for v <= -0.1 the rhs is CommonRoad's kinematic branch (forced by making
    vehicle_dynamics_st see |v| = 0), and above -0.1 it is vehicle_dynamics_st itself."""
    p = _record(st.vehicle(2))
    cr = parameters_vehicle2()
    rng = random.Random(3)
    cases = [_random_state(rng, "reverse") for _ in range(500)]
    fwd = [_random_state(rng, "dynamic") for _ in range(200)] + [_random_state(rng, "kinematic") for _ in range(200)]
    assert max(_close(st.rhs(z, w, p), vehicle_dynamics_st(z, w, cr)) for z, w in fwd) <= RTOL
    monkeypatch.setattr(vd_st_module, "abs", lambda x: 0.0, raising=False)
    assert max(_close(st.rhs(z, w, p), vehicle_dynamics_st(z, w, cr)) for z, w in cases) <= RTOL


@pytest.mark.parametrize("vid,ref", [(1, parameters_vehicle1), (3, parameters_vehicle3)])
def test_vehicles_1_and_3(vid, ref):
    """The records of vehicles 1 and 3 are CommonRoad's: same rhs at random states (both regimes)."""
    p = _record(st.vehicle(vid, reverse_st=1.0))
    cr = ref()
    rng = random.Random(vid)
    for regime in ("dynamic", "kinematic"):
        for _ in range(300):
            z, w = _random_state(rng, regime)
            z[2] = max(-cr.steering.max, min(cr.steering.max, z[2]))
            z[3] = min(z[3], cr.longitudinal.v_max)
            assert _close(st.rhs(z, w, p), vehicle_dynamics_st(z, w, cr)) <= RTOL
    prm = st.vehicle(vid)
    assert (prm.a, prm.b, prm.m, prm.I_z, prm.h_s) == (cr.a, cr.b, cr.m, cr.I_z, cr.h_s)
    assert (prm.steer_max, prm.long_v_max, prm.v_switch, prm.a_max) == (
        cr.steering.max,
        cr.longitudinal.v_max,
        cr.longitudinal.v_switch,
        cr.longitudinal.a_max,
    )
    assert prm.mu == cr.tire.p_dy1 and prm.C_Sf == -cr.tire.p_ky1 / cr.tire.p_dy1


def test_step_is_euler_on_the_rhs_outside_the_lateral_modes():
    """``step`` and ``rhs`` share one right-hand side (the helper ``dynamics``): x, y, delta, v, psi advance by
    ``ts * rhs(z, w)`` exactly, ``w`` the inputs the applied commands imply, in both regimes."""
    params = st.vehicle(2)
    p, ts = _record(params), params.ts
    rnd = random.Random(3)
    for v in (-0.05, 0.05, 2.0, 15.0):
        for _ in range(50):
            z = (rnd.uniform(-5, 5), rnd.uniform(-5, 5), rnd.uniform(-0.5, 0.5), v) + tuple(
                rnd.uniform(-1, 1) for _ in range(3)
            )
            u = (v + rnd.uniform(-0.05, 0.05), z[2] + rnd.uniform(-0.005, 0.005))
            f = st.rhs(z, ((u[1] - z[2]) / ts, (u[0] - z[3]) / ts), p)
            assert st.step(z, u, p, ts)[:5] == tuple(z[i] + ts * f[i] for i in range(5))


def _steady_yaw_gain(params, v: float, delta: float = 0.02, seconds: float = 30.0) -> float:
    p, ts = _record(params), params.ts
    z = (0.0, 0.0, delta, v, 0.0, 0.0, 0.0)
    for _ in range(int(seconds / ts)):
        z = st.step(z, (v, delta), p, ts)
    return z[5] / delta


@pytest.mark.parametrize("stiff", ["vehicle2", "understeer", "oversteer"])
def test_steady_state_cornering_matches_linear_gain(stiff):
    """Constant speed and steering: psi_dot / delta -> v / (l (1 + K v^2)) at 10, 20 and 30 m/s. The implicit
    step's fixed point is the ODE's equilibrium (its increment is zero exactly when f = 0), so only the
    convergence of 30 s of simulation and rounding remain: rtol 1e-9. CommonRoad's vehicle 2 has equal
    normalised stiffnesses (K = 0, neutral steer); the variants change C_Sr to test K != 0."""
    base = st.vehicle(2)
    params = {
        "vehicle2": base,
        "understeer": dataclasses.replace(base, C_Sr=1.5 * base.C_Sf),
        "oversteer": dataclasses.replace(base, C_Sr=0.9 * base.C_Sf),
    }[stiff]
    K = st.understeer_gradient(params)
    if stiff == "vehicle2":
        assert abs(K) < 1e-15
    else:
        assert (K > 1e-4) if stiff == "understeer" else (K < -1e-5)
    l = params.a + params.b
    for v in (10.0, 20.0, 30.0):
        want = v / (l * (1.0 + K * v * v))
        assert _steady_yaw_gain(params, v) == pytest.approx(want, rel=1e-9)


def test_understeer_gradient_by_hand():
    """K = m / l^2 (lr / C_af - lf / C_ar) with the axle stiffnesses mu C_S m g l_other / l (hand-computed)."""
    p = dataclasses.replace(st.vehicle(2), C_Sf=10.0, C_Sr=20.0)
    l = p.a + p.b
    c_af, c_ar = p.mu * 10.0 * p.m * 9.81 * p.b / l, p.mu * 20.0 * p.m * 9.81 * p.a / l
    assert st.understeer_gradient(p) == pytest.approx(p.m / l**2 * (p.b / c_af - p.a / c_ar), rel=1e-14)
    # normalised stiffnesses: K = (1/C_Sf - 1/C_Sr) / (l mu g) = 1 / (20 l mu g) here
    assert st.understeer_gradient(p) == pytest.approx(1.0 / (20.0 * l * p.mu * 9.81), rel=1e-12)


def _open_loop(ts: float, v0: float, seconds: float = 5.0) -> np.ndarray:
    """A 5-s open-loop run: steering 0.1 sin(1.2 t) rad, speed v0 + 0.5 t (inside every rate limit)."""
    params = st.vehicle(2, ts=ts)
    p = _record(params)
    z = (0.0, 0.0, 0.0, v0, 0.0, 0.0, 0.0)
    for k in range(int(round(seconds / ts))):
        t = (k + 1) * ts
        z = st.step(z, (v0 + 0.5 * t, 0.1 * math.sin(1.2 * t)), p, ts)
    return np.array(z)


@pytest.mark.parametrize("v0", [15.0, 3.0])
def test_halving_ts_is_first_order(v0):
    """Linearly implicit Euler is first order: the 5-s end state changes by O(ts) when ts halves, i.e. the
    differences of successive halvings shrink by a factor of about 2 (here 1.8 to 2.2)."""
    z1, z2, z3 = (_open_loop(ts, v0) for ts in (0.01, 0.005, 0.0025))
    e1, e2 = np.abs(z1 - z2).max(), np.abs(z2 - z3).max()
    assert 1.8 < e1 / e2 < 2.2
    assert e1 < 0.5  # m (positions dominate): a small first-order error at ts = 0.01 s


def test_low_speed_is_stable():
    """From rest through the 0.1 m/s switch to walking speed at ts = 0.01 s: bounded, and close to the
    kinematic model (explicit Euler on the ST equations diverges here: eigenvalues ~ -200/v 1/s)."""
    params = st.vehicle(2)
    p = _record(params)
    z = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    for k in range(1000):
        z = st.step(z, (min(1.0, 0.025 * (k + 1)), min(0.3, 0.004 * (k + 1))), p, 0.01)
        assert all(math.isfinite(c) for c in z) and abs(z[5]) < 1.0
    beta_ks = math.atan(math.tan(z[2]) * params.b / (params.a + params.b))
    r_ks = z[3] * math.cos(beta_ks) * math.tan(z[2]) / (params.a + params.b)
    assert z[6] == pytest.approx(beta_ks, abs=0.01) and z[5] == pytest.approx(r_ks, rel=0.02)


def test_vehicle_presets_and_overrides():
    assert st.vehicle("vw_vanagon") == st.vehicle(3)
    assert st.vehicle(1, mu=0.8).mu == 0.8
    assert st.SingleTrackParams() == st.vehicle(2)
    p = st.SingleTrackParams.from_config({"vehicle": "ford_escort", "ts": 0.02})
    assert (p.a, p.ts) == (st.vehicle(1).a, 0.02)
    with pytest.raises(ValueError, match="model.params.vehicle"):
        st.vehicle(4)
    with pytest.raises(ValueError, match=r"unknown field\(s\) \['wheelbase'\]"):
        st.SingleTrackParams.from_config({"wheelbase": 3.0})
    with pytest.raises(ValueError, match="model.params.mu"):
        st.vehicle(2, mu=0.0)
    with pytest.raises(ValueError, match="reverse_st"):
        st.vehicle(2, reverse_st=0.5)


def test_config_selects_vehicle(tmp_path):
    """``plant = single_track`` in a TOML config: vehicle by name, fields overridden; bad ones named."""
    from tshc.files.config import ConfigError, load_config

    text = """
[model]
name = "single_track"
params = { vehicle = "vw_vanagon", ts = 0.02, ddelta_max = 0.3 }
[features]
name = "st_goal_delta_steer"
[network]
layers = [5, 8, 2]
[tolerance]
distance = 0.2
heading = 0.0174
speed = 0.5
[tasks]
kind = "list"
t_max = 100
[[tasks.task]]
start = [0, 0, 0, 10, 0, 0, 0]
goal = [40, 3.5, 0, 10, 0, 0, 0]
"""
    f = tmp_path / "st.toml"
    f.write_text(text)
    cfg = load_config(f)
    m = cfg.problem.model
    assert (m.a, m.ts, m.ddelta_max) == (st.vehicle(3).a, 0.02, 0.3)
    f.write_text(text.replace('"vw_vanagon"', "7"))
    with pytest.raises(ConfigError, match="model.params.vehicle"):
        load_config(f)


# ------------------------------------------------------------------------------------------ kernel vs reference
@pytest.fixture(
    scope="module", params=["st_goal_delta_steer", pytest.param("st_goal_delta_dyn", marks=pytest.mark.slow)]
)
def mismatch_problem(request):
    """Experiment 5's heading tasks (every 60 deg, short horizon) on single_track with the rich reward of its lane
    changes, for both feature vectors (the kernels of test_exp5's runs; the tasks are data; the second feature
    vector's kernel in the slow set)."""
    from tshc.experiments import exp5

    cfg = dict(exp5.CONFIG)
    dyn = cfg["dyn"]
    cfg["grid"] = dict(cfg["grid"], step_deg=60.0, reward=dyn["reward"], rich_weights=dyn["rich_weights"])
    return exp5.build_problem("grid", "single_track", request.param, cfg=cfg, t_max=600)


def test_kernel_trajectory_equals_reference(mismatch_problem):
    """The generated numba kernel's trajectory equals the plain-Python reference rollout (libm) to 1e-9, state by
    state, for random networks that drive forwards and in reverse."""
    from tshc.engine import trajectories
    from tshc.engine.reference import rollout

    pr = mismatch_problem
    assert pr.reward == "rich"
    rng = np.random.default_rng(5)
    for theta in rng.normal(0.0, 0.5, (2, pr.n_params)):
        trs = trajectories(pr, theta)
        for k, tr in enumerate(trs):
            ref = rollout(pr, theta, k, record=True)
            assert ref["steps"] == tr["steps"] and ref["solved"] == tr["solved"]
            np.testing.assert_allclose(tr["states"], ref["states"], rtol=1e-9, atol=1e-9)
            np.testing.assert_allclose(tr["controls"], ref["controls"], rtol=1e-9, atol=1e-9)
        assert any((tr["states"][:, 3] < -0.1).any() for tr in trs) or any(
            (tr["states"][:, 3] > 0.1).any() for tr in trs
        )


def test_plant_and_exp5_import_without_vehiclemodels():
    """vehiclemodels is a test oracle only: the plant, Experiment 5 and the CLI never import it."""
    import os
    import subprocess
    import sys
    from pathlib import Path

    src = Path(__file__).resolve().parents[1] / "src"
    code = (
        "import sys; sys.modules['vehiclemodels'] = None\n"
        "import tshc.plants.single_track, tshc.experiments.exp5, tshc.cli\n"
        "from tshc.plants import get_plant; get_plant('single_track'); print('ok')\n"
    )
    env = dict(os.environ, PYTHONPATH=str(src) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, timeout=120)
    assert out.returncode == 0 and out.stdout.strip() == "ok", out.stderr
