"""Baselines of ``tshc reproduce compare``: CasADi MPC, CMA-ES and the swing-up + LQR controller (the compare
extra; each test skips only when its package is absent), the C timing harness, the Wilson interval and the
perturbation sampler, and the CLI's missing-extra check."""

from __future__ import annotations

import math
import shutil
import subprocess
import sys

import numpy as np
import pytest
from oracles.cartpole import accelerations

from tshc.engine import EvalResult
from tshc.experiments.compare import mass_perturbations, wilson
from tshc.plants.bicycle import BicycleParams
from tshc.plants.bicycle import step as bicycle_step
from tshc.plants.cartpole import CartPoleParams
from tshc.problem.constraints import VVC
from tshc.problem.tasks import DEG, KMH, Task, bicycle_tolerance

# ------------------------------------------------------------------------------------------------ statistics


def test_wilson_interval_hand_computed():
    # k = 8, n = 10, z = 1.96: centre (0.8 + z^2/20) / (1 + z^2/10), half-width z sqrt(0.016 + z^2/400) / (1 + z^2/10)
    lo, hi = wilson(8, 10)
    assert lo == pytest.approx(0.49016, abs=1e-5) and hi == pytest.approx(0.94332, abs=1e-5)
    lo, hi = wilson(0, 20)  # 0 successes: [0, z^2 / (n + z^2)]
    assert lo == 0.0 and hi == pytest.approx(1.959963984540054**2 / (20 + 1.959963984540054**2), rel=1e-12)
    assert wilson(20, 20)[1] == 1.0 and wilson(0, 0) == (0.0, 1.0)


def test_mass_perturbations_bounds_and_determinism():
    base = CartPoleParams()
    a = mass_perturbations(base, 200, 0.1, seed=3)
    b = mass_perturbations(base, 200, 0.1, seed=3)
    assert a == b and len(a) == 200
    mc = np.array([m.mass_cart for m in a]) / base.mass_cart
    mp = np.array([m.mass_pole for m in a]) / base.mass_pole
    assert mc.min() >= 0.9 and mc.max() <= 1.1 and mp.min() >= 0.9 and mp.max() <= 1.1
    assert mc.std() > 0.04 and abs(np.corrcoef(mc, mp)[0, 1]) < 0.2  # spread over the box, independent
    assert all(m.half_length == base.half_length and m.ts == base.ts for m in a)
    with pytest.raises(ValueError, match="perturb_rel"):
        mass_perturbations(base, 3, 1.5, seed=0)


# ------------------------------------------------------------------------------------------------ MPC


def test_mpc_prediction_is_the_plant():
    pytest.importorskip("casadi")
    from tshc.baselines.mpc import interval_map

    p = BicycleParams()
    F = interval_map(p, 7)
    s0 = np.array([0.3, -0.2, 0.4, 0.5, 0.1])
    u = np.array([1.5, -0.8])
    z, v, d = tuple(s0[:4]), s0[3], s0[4]
    for _ in range(7):  # the plant's own step with the ramped commands
        v, d = v + p.ts * u[0], d + p.ts * u[1]
        z = bicycle_step(z, (v, d), p, p.ts)
    got = np.array(F(s0, u)).ravel()
    np.testing.assert_allclose(got, [*z[:3], v, d], rtol=0, atol=1e-13)


@pytest.mark.parametrize("solver", ["ipopt", "fatrop"])
def test_mpc_solves_an_easy_task_inside_the_windows(solver):
    ca = pytest.importorskip("casadi")
    if not ca.has_nlpsol(solver):
        pytest.skip(f"casadi has no {solver} plugin")
    from tshc.baselines.mpc import BicycleMPC, MPCConfig, run_task

    p, vvc = BicycleParams(), VVC("constant_margin", margin=5 * KMH)
    r_arc, a = 8.0, 20 * DEG  # a forward arc wider than R_min = 5 m, ending at rest
    task = Task(
        start=(0, 0, 0, 0),
        goal=(r_arc * math.sin(a), r_arc * (1 - math.cos(a)), a, 0),
        tolerance=bicycle_tolerance(),
        t_max=1500,
    )
    cfg = MPCConfig(n_intervals=10, steps_per_interval=50, substeps=10, solve_every=10, solver=solver)
    mpc = BicycleMPC(p, vvc, 0.0, cfg)
    r = run_task(mpc, task, record=True)
    assert r["solved"], (r["steps"], r["final_state"])
    z = r["final_state"]
    assert math.hypot(z[0] - task.goal[0], z[1] - task.goal[1]) <= 0.25 and abs(z[2] - a) <= DEG
    assert r_arc * a * 0.9 <= r["path_m"] <= 1.5 * r_arc * a  # no detour, a positive length in metres
    assert r["path_m"] == pytest.approx(p.ts * np.abs(r["controls"][:, 0]).sum(), rel=1e-12)
    assert len(r["solve_times_s"]) == math.ceil(r["steps"] / 10)
    v, d = r["controls"][:, 0], r["controls"][:, 1]
    assert np.all(np.abs(v) <= 5 * KMH + 1e-12) and np.all(np.abs(d) <= p.delta_max + 1e-12)
    dv = np.diff(np.concatenate([[0.0], v])) / p.ts
    dd = np.diff(np.concatenate([[0.0], d])) / p.ts
    assert dv.min() >= p.dv_min - 1e-9 and dv.max() <= p.dv_max + 1e-9
    assert dd.min() >= p.ddelta_min - 1e-9 and dd.max() <= p.ddelta_max + 1e-9
    with pytest.raises(ValueError, match="spatial"):
        BicycleMPC(p, VVC("spatial"), 0.0, cfg)


# ------------------------------------------------------------------------------------------------ CMA-ES


def _result(solved, ret):
    solved, ret = np.array(solved, dtype=bool), np.array(ret, dtype=float)
    z = np.zeros(solved.shape)
    return EvalResult(solved=solved, steps=z.astype(np.int64), path=z, ret=ret, final_state=np.zeros((*z.shape, 4)))


def test_cma_scores_hand_computed():
    pytest.importorskip("cma")
    from tshc.baselines.cmaes import scores

    t_max = np.array([100.0, 100.0])
    res = _result([[True, False], [False, False], [True, True]], [[-10, -100], [-100, -np.inf], [-90, -95]])
    np.testing.assert_array_equal(scores(res, t_max, "sum_j"), [110.0, 300.0, 185.0])
    # tasks first: one more task solved beats any J; J breaks ties (clipped to [-t_max, 0], over 201)
    np.testing.assert_allclose(scores(res, t_max, "tasks"), [-(1 - 110 / 201), -(0 - 200 / 201), -(2 - 185 / 201)])


def test_cma_es_solves_a_tiny_problem():
    pytest.importorskip("cma")
    from tshc.baselines.cmaes import CMAConfig, run_cma
    from tshc.engine import evaluate
    from tshc.experiments import exp3
    from tshc.problem import Problem

    # Experiment 3's network, features and VVC (its compiled kernel), two short forward tasks
    tol = bicycle_tolerance(0.5, 10.0, 5.0)
    tasks = [Task((0, 0, 0, 0), (3.0, 0, 0, 0), tol, t_max=400), Task((0, 0, 0, 0), (2.5, 0.5, 0.3, 0), tol, 400)]
    prob = Problem(**{**exp3.build_problem(psi_goal_deg=[90.0]).__dict__, "tasks": tasks})
    t_max = np.array([400.0, 400.0])

    def ev(th):
        return evaluate(prob, th, "numba")

    assert ev(np.zeros((1, prob.n_params))).solved.sum() == 0  # the start solves nothing
    cfg = CMAConfig(objective="tasks", sigma0=3.0, popsize=10, budget=400)
    r = run_cma(ev, prob.n_params, t_max, cfg, seed=1)
    assert r["evaluations"] == 400 and r["history"][-1]["evaluations"] == 400
    assert r["n_solved"] == 2, r["n_solved"]
    assert ev(r["theta"][None]).solved.all()
    assert run_cma(ev, prob.n_params, t_max, cfg, seed=1)["f"] == r["f"]  # deterministic under a seed


# ------------------------------------------------------------------------------------------------ LQR


def test_linearisation_matches_finite_differences():
    pytest.importorskip("control")
    from tshc.baselines.lqr import linearise

    p = CartPoleParams(friction_cart=0.0, friction_pole=0.01)  # Coulomb friction is left out of the model
    A, B = linearise(p)
    h = 1e-6

    def f(z, u):
        xdd, thdd = accelerations(z, u, p)
        return np.array([z[1], xdd, z[3], thdd])

    z0 = np.zeros(4)
    for j in range(4):
        e = np.zeros(4)
        e[j] = h
        np.testing.assert_allclose((f(z0 + e, 0.0) - f(z0 - e, 0.0)) / (2 * h), A[:, j], atol=1e-7)
    np.testing.assert_allclose((f(z0, h) - f(z0, -h)) / (2 * h), B[:, 0], atol=1e-7)


def test_lqr_gain_is_the_care_solution():
    pytest.importorskip("control")
    from scipy.linalg import solve_continuous_are

    from tshc.baselines.lqr import SwingUpConfig, linearise, lqr_gain

    p, c = CartPoleParams(), SwingUpConfig()
    A, B = linearise(p)
    Q, R = np.diag(c.q), np.array([[c.r]])
    P = solve_continuous_are(A, B, Q, R)
    K = lqr_gain(p, c)
    np.testing.assert_allclose(K, np.linalg.solve(R, B.T @ P), rtol=1e-8)
    assert np.all(np.linalg.eigvals(A - B @ K).real < 0)


def test_swing_up_and_catch_solve_both_experiment2_tasks():
    pytest.importorskip("control")
    from tshc.baselines.lqr import SwingUpLQR, run_task
    from tshc.experiments import exp2

    p = CartPoleParams(ts=0.02)
    ctrl = SwingUpLQR(p)
    up, stab = exp2.build_tasks(("swing_up", "stabilise"))
    r = run_task(ctrl, up, p, record=True)
    assert r["solved"] and not r["crashed"] and r["steps"] < up.t_max
    assert np.abs(r["states"][:, 0]).max() < p.track_limit
    th = np.abs(np.remainder(r["states"][:, 2] + math.pi, 2 * math.pi) - math.pi)
    assert np.all(th[-up.t_goal :] <= 12 * DEG)
    r = run_task(ctrl, stab, p)
    assert r["solved"] and r["steps"] == stab.t_goal  # caught at once: upright from the first step


# ------------------------------------------------------------------------------------------------ C timing


@pytest.mark.skipif(shutil.which("gcc") is None, reason="gcc not installed")
def test_c_timer_replays_the_closed_loop():
    from tshc.engine import trajectories
    from tshc.experiments import exp3
    from tshc.experiments.compare import time_c_controller
    from tshc.files.controller_file import controller_dict

    prob = exp3.build_problem(psi_goal_deg=[30.0, 90.0], t_max=200)
    theta = np.random.default_rng(0).normal(0.0, 3.0, prob.n_params)
    doc = controller_dict(prob, theta)
    trajs = trajectories(prob, theta)
    c = time_c_controller(doc, trajs, prob.tasks, repeats=2)
    assert c["steps_per_pass"] == sum(t["steps"] for t in trajs)
    assert c["max_abs_diff_controls"] < 1e-9
    assert 0 < c["untimed_pass_mean_per_step_s"] < 1e-4 and c["per_step_median_s"] <= c["per_step_p99_s"]


# ------------------------------------------------------------------------------------------------ CLI


def test_cli_reports_missing_extra_before_work(tmp_path):
    code = (
        "import sys; sys.modules['casadi'] = None\n"
        "from tshc.cli import cli\n"
        f"cli(['reproduce', 'compare', '--out', {str(tmp_path / 'c')!r}])\n"
    )
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert r.returncode == 2, r.stderr
    assert "casadi" in r.stderr and "pip install 'tshc[compare]'" in r.stderr
    assert not (tmp_path / "c").exists()  # nothing was started


def test_cli_refuses_unknown_part(tmp_path):
    pytest.importorskip("casadi")
    pytest.importorskip("cma")
    pytest.importorskip("control")
    from click.testing import CliRunner

    from tshc.cli import cli

    r = CliRunner().invoke(cli, ["reproduce", "compare", "--out", str(tmp_path / "c"), "--parts", "mpc,ppo"])
    assert r.exit_code == 2 and "ppo" in r.output and "search, mpc, mpc-cartpole, mpc-robust, cartpole" in r.output


@pytest.mark.slow
def test_reproduce_compare_tiny_writes_every_part(tmp_path):
    pytest.importorskip("casadi")
    pytest.importorskip("cma")
    pytest.importorskip("control")
    import json

    from tshc.experiments import compare

    s = compare.reproduce(
        tmp_path / "c",
        parts=("search", "mpc", "cartpole"),
        mpc_solvers=["ipopt"],
        grid_step_deg=90.0,
        t_max=300,
        tshc_overrides={"n_restarts": 1, "n_iter": 2, "n": 20},
        exp4_overrides={"n_restarts": 1, "n_iter": 1, "n": 10},
        exp2_overrides={"n_restarts": 1, "n_iter": 1, "n": 10},
        n_perturb=3,
        c_repeats=2,
        quiet=True,
        figures=False,
    )
    on_disk = json.loads((tmp_path / "c" / "summary.json").read_text())
    assert on_disk["n_grid_tasks"] == 3 and [r["evaluations"] for r in s["search"]] == [40, 40, 40, 40]
    grid = s["mpc"]["problems"]["grid"]
    assert grid["tasks"][0]["mpc"]["ipopt"]["solved"] and grid["tasks"][0]["mpc"]["ipopt"]["steps"] == 1  # at the goal
    assert grid["c"]["max_abs_diff_controls"] < 1e-9
    assert s["cartpole"]["lqr"]["swing_up"]["nominal"] and s["cartpole"]["lqr"]["nominal_goal_step"] == [390, 250]
    assert (tmp_path / "c" / "tshc_grid_controller.json").exists()
