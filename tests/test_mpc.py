"""The MPC baselines with every solver: IPOPT and Fatrop through CasADi (the compare extra), acados SQP-RTI through
its own Python (the tests that run it are slow and skip unless ``TSHC_ACADOS_PYTHON`` names an acados
installation), the cart-pole MPC, how a solver that cannot run is reported, and the tables ``reproduce compare``
prints."""

from __future__ import annotations

import math
import sys
from pathlib import Path

import numpy as np
import pytest

from tshc.plants.bicycle import BicycleParams
from tshc.plants.cartpole import CartPoleParams
from tshc.plants.cartpole import step as pole_step
from tshc.problem.constraints import VVC
from tshc.problem.tasks import DEG, KMH

ca = pytest.importorskip("casadi")


def _acados_python() -> str:
    from tshc.baselines.acados_mpc import acados_python, acados_status

    python = acados_python()
    ok, why = acados_status(python)
    if not ok:
        pytest.skip(why)
    assert python is not None
    return python


def _first_plan(solver: str, acados: str | None = None) -> tuple[float, float, float, np.ndarray]:
    from tshc.baselines.mpc import BicycleMPC, MPCConfig

    cfg = MPCConfig(n_intervals=10, solver=solver)
    with BicycleMPC(BicycleParams(), VVC("constant_margin", margin=5 * KMH), 0.0, cfg, acados) as mpc:
        a, w, info = mpc.solve((0.0, 0.0, 0.0, 0.5, 0.05), (3.0, 0.6, 20 * DEG, 0.0))
        assert info["success"], info
        nodes, rates = mpc.plan()
        assert rates.shape == (10, 2) and tuple(rates[0]) == (a, w)
    return a, w, info["cost"], nodes


# ------------------------------------------------------------------------------------------------ Fatrop


@pytest.mark.skipif(not ca.has_nlpsol("fatrop"), reason="casadi has no fatrop plugin")
def test_fatrop_reaches_ipopts_optimum_of_one_nlp():
    # the first solve of an episode (the cheapest of the four cold starts) on the same NLP
    a_i, w_i, f_i, s_i = _first_plan("ipopt")
    a_f, w_f, f_f, s_f = _first_plan("fatrop")
    assert f_i == pytest.approx(40.6162, abs=1e-3)  # the optimum, not a local one of another guess
    assert f_f == pytest.approx(f_i, rel=2e-6)
    assert abs(a_f - a_i) < 1e-5 and abs(w_f - w_i) < 1e-5
    np.testing.assert_allclose(s_f, s_i, atol=1e-2)
    assert s_f.shape == (11, 5)


def test_mpc_on_a_perturbed_instance_runs_as_the_engine_runs_it():
    from tshc.baselines.mpc import BicycleMPC, MPCConfig, run_task
    from tshc.plants.bicycle import step as bicycle_step
    from tshc.problem.tasks import Perturbation, Task, bicycle_tolerance

    p = BicycleParams()
    a = 20 * DEG
    pert = Perturbation(params={"wheelbase": 3.7, "ddelta_min": -0.8, "ddelta_max": 0.8}, delay=2)
    task = Task(
        (0, 0, 0, 0), (8 * math.sin(a), 8 * (1 - math.cos(a)), a, 0), bicycle_tolerance(), 1500, perturbation=pert
    )
    mpc = BicycleMPC(p, VVC("constant_margin", margin=5 * KMH), 0.0, MPCConfig(n_intervals=10))
    r = run_task(mpc, task, record=True)
    assert r["solved"]  # the nominal MPC still reaches the goal on this instance
    u, c, z = r["controls"], r["commands"], r["states"]
    assert u[:2].tolist() == [[0.0, 0.0], [0.0, 0.0]]  # the delay line starts at the start speed, no steering
    np.testing.assert_array_equal(u[2:], c[:-2])  # each command applied two steps later
    pq = pert.model(p)
    for t in range(len(u)):  # the plant steps with the perturbed wheelbase
        assert bicycle_step(tuple(z[t]), tuple(u[t]), pq, p.ts) == tuple(z[t + 1])
    dd = np.diff(np.concatenate([[0.0], c[:, 1]])) / p.ts
    assert dd.max() <= 0.8 + 1e-9 and dd.min() >= -0.8 - 1e-9 and np.abs(dd).max() > 0.79  # the perturbed limits


def test_robust_spec_is_the_examples_one():
    import tomllib

    from tshc.experiments.compare import CONFIG, robust_spec
    from tshc.plants.bicycle import PLANT
    from tshc.robust import load_spec

    path = Path(__file__).resolve().parents[1] / "examples" / "robust_bicycle.toml"
    assert CONFIG["robust_spec"] == tomllib.loads(path.read_text())
    assert robust_spec(PLANT) == load_spec(path, PLANT)


def test_solver_name_is_checked():
    from tshc.baselines.mpc import MPCConfig

    with pytest.raises(ValueError, match="mpc.solver: 'osqp' must be one of ipopt, fatrop, acados"):
        MPCConfig(solver="osqp")


# ------------------------------------------------------------------------------------------------ cart-pole


def test_cart_pole_prediction_is_the_plant_without_coulomb_friction():
    from tshc.baselines.cart_pole_mpc import interval_map

    p = CartPoleParams(friction_cart=0.0)  # the one term the prediction leaves out
    F = interval_map(p, 5)
    z0 = np.array([0.3, -0.4, 2.5, 1.2])
    z = tuple(z0)
    for _ in range(5):
        z = pole_step(z, (3.5,), p, p.ts)
    np.testing.assert_allclose(np.array(F(z0, 3.5)).ravel(), z, rtol=0, atol=1e-12)
    z = pole_step(tuple(z0), (3.5,), p, 2 * p.ts)  # substeps = 2: two plant steps merged into one Euler step
    np.testing.assert_allclose(np.array(interval_map(p, 2, substeps=2)(z0, 3.5)).ravel(), z, rtol=0, atol=1e-12)


@pytest.mark.parametrize("solver", ["ipopt", "fatrop"])
def test_cart_pole_mpc_stabilises_at_once(solver):
    if not ca.has_nlpsol(solver):
        pytest.skip(f"casadi has no {solver} plugin")
    from tshc.baselines.cart_pole_mpc import CartPoleMPC, CartPoleMPCConfig, run_task
    from tshc.experiments import exp2

    (stab,) = exp2.build_tasks(("stabilise",))
    p = CartPoleParams()
    mpc = CartPoleMPC(p, CartPoleMPCConfig(solver=solver, solve_every=5))
    r = run_task(mpc, stab, record=True)
    assert r["solved"] and not r["crashed"] and r["steps"] == stab.t_goal == 250  # upright from the first step
    assert np.abs(r["states"][:, 0]).max() < mpc.config.x_max
    assert len(r["solve_times_s"]) == 50 and sum(r["solver_status"].values()) == 50
    heavier = CartPoleParams(mass_pole=0.11, mass_cart=0.9)  # a perturbed machine, the design model unchanged
    assert run_task(mpc, stab, heavier)["solved"]


def test_cart_pole_config_is_checked():
    from tshc.baselines.cart_pole_mpc import CartPoleMPCConfig

    with pytest.raises(ValueError, match="cart_pole_mpc.steps_per_interval: 5 must be a multiple"):
        CartPoleMPCConfig(substeps=2)
    with pytest.raises(ValueError, match="cart_pole_mpc.x_max"):
        CartPoleMPCConfig(x_max=-1.0)


# ------------------------------------------------------------------------------------------------ acados reported


def test_acados_without_its_python_is_reported(tmp_path, monkeypatch):
    from tshc.baselines.acados_mpc import ENV, acados_status
    from tshc.experiments.compare import solver_availability

    monkeypatch.delenv(ENV, raising=False)
    ok, why = acados_status(None)
    assert not ok and "comma-deps-acados" in why and ENV in why
    ok, why = acados_status(tmp_path / "nopython")
    assert not ok and why.startswith(f"acados: {tmp_path / 'nopython'} is not an executable Python")
    ok, why = acados_status(sys.executable)  # a Python without acados
    assert not ok and "cannot import acados" in why and "ModuleNotFoundError" in why
    avail = solver_availability(["ipopt", "acados"])
    assert avail["ipopt"]["available"] is True and avail["acados"] == {
        "available": False,
        "detail": acados_status(None)[1],
    }


def test_acados_server_reports_its_failure():
    # the server run by a Python without acados: the build request fails with the import error, the server stays up
    from tshc.baselines.acados_mpc import AcadosClient

    with AcadosClient(sys.executable) as client:
        with pytest.raises(RuntimeError, match="acados build: ModuleNotFoundError: No module named 'acados'"):
            client.request(cmd="build", plant="bicycle", params={}, config={}, dir=str(client.dir))
        with pytest.raises(RuntimeError, match="acados solve: KeyError"):
            client.request(cmd="solve", solver="rti", x0=[0.0] * 5, yref=[0.0] * 5)
    assert not client.dir.exists()


def test_cli_refuses_a_named_solver_that_cannot_run(tmp_path, monkeypatch):
    from click.testing import CliRunner

    from tshc.baselines.acados_mpc import ENV
    from tshc.cli import cli

    monkeypatch.delenv(ENV, raising=False)
    out = tmp_path / "c"
    base = ["reproduce", "compare", "--out", str(out), "--parts", "mpc"]
    r = CliRunner().invoke(cli, [*base, "--mpc-solvers", "ipopt,acados"])
    assert (
        r.exit_code == 2 and "'--mpc-solvers'" in r.output and "acados: no Python of an acados installation" in r.output
    )
    r = CliRunner().invoke(cli, [*base, "--acados-python", str(tmp_path / "nopython")])
    assert r.exit_code == 2 and "'--acados-python'" in r.output and "is not an executable Python" in r.output
    r = CliRunner().invoke(cli, [*base, "--mpc-solvers", "ipopt,osqp"])
    assert r.exit_code == 2 and "osqp" in r.output and "ipopt, fatrop, acados" in r.output
    assert "Traceback" not in r.output and not out.exists()  # refused before any work


def test_reproduce_refuses_a_named_solver_before_work(tmp_path, monkeypatch):
    from tshc.baselines.acados_mpc import ENV
    from tshc.experiments import compare

    monkeypatch.delenv(ENV, raising=False)
    with pytest.raises(RuntimeError, match="acados: no Python"):
        compare.reproduce(tmp_path / "c", parts=["mpc"], mpc_solvers=["acados"], quiet=True)
    with pytest.raises(ValueError, match="mpc_solvers"):
        compare.reproduce(tmp_path / "c", parts=["mpc"], mpc_solvers=["osqp"], quiet=True)
    assert not (tmp_path / "c").exists()


# ------------------------------------------------------------------------------------------------ tables


def _summary() -> dict:
    m = {
        "n_tasks": 19,
        "mpc_solved": 19,
        "tshc_solved": 18,
        "mpc_path_both_m": 240.5,
        "tshc_path_both_m": 250.25,
        "lower_bound_both_m": 140.0,
        "solve_every": 1,
        "control_period_s": 0.01,
        "mpc_per_step_median_s": 0.00123,
        "mpc_per_step_p99_s": 0.0125,
        "meets_control_period_median": True,
        "meets_control_period_p99": False,
        "mpc_solves_over_control_period": 300,
        "mpc_solves": 26000,
        "ratio_median_mpc_over_c": 1.23e4,
        "ratio_p99_mpc_over_c": 5.0e4,
    }
    c = {"per_step_median_s": 1.0e-7, "per_step_p99_s": 2.5e-7}
    solvers = {"fatrop": {"available": True, "detail": "casadi"}, "acados": {"available": False, "detail": "why"}}
    rate = {"nominal": True, "perturbed": 97, "wilson95": [0.9155, 0.9897]}
    cp = {
        "solvers": {"fatrop": {"available": True, "detail": "casadi"}},
        "tasks": ["swing_up", "stabilise"],
        "n_perturb": 100,
        "c": {"per_step_median_s": 3.5e-6, "per_step_p99_s": 4e-6},
        "tshc": {"swing_up": rate, "stabilise": rate, "both": rate},
        "mpc": {
            "fatrop": {
                "solve_every": 1,
                "control_period_s": 0.02,
                "nominal_tasks": [{"solved": True, "steps": 369}, {"solved": True, "steps": 250}],
                "mpc_per_step_median_s": 0.0065,
                "mpc_per_step_p99_s": 0.0163,
                "meets_control_period_median": True,
                "meets_control_period_p99": True,
                "mpc_solves_over_control_period": 0,
                "mpc_solves": 619,
                "swing_up": rate,
                "stabilise": rate,
                "both": rate,
            }
        },
        "load_before": [1.0, 2.0, 3.0],
        "load_after": [1.5, 2.0, 3.0],
    }
    return {
        "mpc": {
            "solvers": solvers,
            "problems": {"grid": {"c": c, "solvers": {"fatrop": m}, "tasks": [{}] * 19}},
            "load_before": [3.1, 3.7, 3.5],
            "load_after": [4.0, 3.9, 3.6],
        },
        "mpc_cartpole": cp,
    }


def test_mpc_tables_in_the_documented_form():
    from tshc.experiments.compare import mpc_cartpole_table, mpc_table, summary_lines

    t = mpc_table(_summary())
    assert (
        t[0].startswith("| problem | solver | solves every | MPC solved | TSHC solved |") and t[1] == "|---" * 11 + "|"
    )
    assert t[2] == (
        "| 19-task grid | fatrop | 1 x 10 ms | 19/19 | 18/19 | 240.50 / 250.25 / 140.00 m | 1.23 ms, 12.50 ms | "
        "yes, no | 300/26000 | 100 ns, 250 ns | 1.2e+04, 5.0e+04 |"
    )
    assert t[3] == "| 19-task grid | acados | not run: why | - | - | - | - | - | - | 100 ns, 250 ns | - |"
    u = mpc_cartpole_table(_summary())
    assert u[0] == (
        "| controller | solves every | nominal swing_up / stabilise (steps) | per solve median, p99 | "
        "within the control period (median, p99) | solves over it | perturbed (100): swing_up | stabilise | both |"
    )
    assert u[2] == (
        "| MPC fatrop | 1 x 20 ms | yes (369) / yes (250) | 6.50 ms, 16.30 ms | yes, yes | 0/619 | "
        "97 [0.915, 0.990] | 97 [0.915, 0.990] | 97 [0.915, 0.990] |"
    )
    assert u[3] == (
        "| TSHC network (C `tshc_step`) | every step | yes / yes | 3500 ns, 4000 ns | - | - | 97 [0.915, 0.990] | "
        "97 [0.915, 0.990] | 97 [0.915, 0.990] |"
    )
    lines = summary_lines(_summary())
    assert lines == [*t, "(load average before [3.1, 3.7, 3.5], after [4.0, 3.9, 3.6])", *u, lines[-1]]
    assert lines[-1] == "(load average before [1.0, 2.0, 3.0], after [1.5, 2.0, 3.0])"


# ------------------------------------------------------------------------------------------------ acados (slow)


@pytest.mark.slow
def test_acados_reaches_ipopts_optimum_of_one_nlp():
    python = _acados_python()
    a_i, w_i, f_i, s_i = _first_plan("ipopt")
    a_q, w_q, f_q, s_q = _first_plan("acados", python)
    assert f_q == pytest.approx(f_i, rel=2e-6)  # the same cost: the stage weights carry no time step
    assert abs(a_q - a_i) < 1e-5 and abs(w_q - w_i) < 1e-5
    np.testing.assert_allclose(s_q, s_i, atol=1e-2)


@pytest.mark.slow
def test_acados_rti_closes_the_loop_on_both_plants():
    python = _acados_python()
    from tshc.baselines import cart_pole_mpc
    from tshc.baselines.mpc import BicycleMPC, MPCConfig, run_task
    from tshc.experiments import exp2
    from tshc.problem.tasks import Task, bicycle_tolerance

    a = 20 * DEG
    task = Task((0, 0, 0, 0), (8 * math.sin(a), 8 * (1 - math.cos(a)), a, 0), bicycle_tolerance(), t_max=1500)
    cfg = MPCConfig(n_intervals=10, solve_every=1, solver="acados")
    with BicycleMPC(BicycleParams(), VVC("constant_margin", margin=5 * KMH), 0.0, cfg, python) as mpc:
        r = run_task(mpc, task)
    assert r["solved"] and 8 * a * 0.9 <= r["path_m"] <= 1.5 * 8 * a
    assert len(r["solve_times_s"]) == r["steps"] and np.median(r["solve_times_s"]) < 0.01
    (stab,) = exp2.build_tasks(("stabilise",))
    with cart_pole_mpc.CartPoleMPC(CartPoleParams(), cart_pole_mpc.CartPoleMPCConfig(solver="acados"), python) as m:
        q = cart_pole_mpc.run_task(m, stab)
        server = m._acados.proc
    assert q["solved"] and not q["crashed"] and server.poll() == 0  # the server stopped with the controller
