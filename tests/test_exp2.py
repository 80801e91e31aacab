"""Experiment 2: cart-pole step by hand, kernel against reference, energy, learning, reproduce exp2."""

from __future__ import annotations

import dataclasses
import json
import math
import shutil
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner
from oracles.cartpole import reference_step
from oracles.numpy_engine import evaluate_numpy

from tshc.cli import cli
from tshc.engine import evaluate
from tshc.experiments import exp2
from tshc.files.controller_file import read_controller, verify
from tshc.plants.cartpole import CartPoleParams, stabilise, swing_up
from tshc.problem.features import Features
from tshc.problem.tasks import DEG, Task, TaskSet

G, MC, MP, L, MUC, MUP, TS = 9.8, 1.0, 0.1, 0.5, 0.0005, 0.000002, 0.02  # semantics §7


# ---------------------------------------------------------------------------- 1. one step by hand (semantics §7)
def _spec7_step(z: tuple[float, float, float, float], force: float) -> tuple[float, ...]:
    """semantics §7 written out again here, independent of tshc.plants.cartpole."""
    x, xd, th, thd = z
    m = MC + MP
    sgn = 1.0 if xd > 0 else (-1.0 if xd < 0 else 0.0)
    s, c = math.sin(th), math.cos(th)
    thdd = (G * s + c * (-force - MP * L * thd * thd * s + MUC * sgn) / m - MUP * thd / (MP * L)) / (
        L * (4.0 / 3.0 - MP * c * c / m)
    )
    xdd = (force + MP * L * (thd * thd * s - thdd * c) - MUC * sgn) / m
    return x + TS * xd, xd + TS * xdd, th + TS * thd, thd + TS * thdd


@pytest.mark.parametrize(
    "z, u, force, thdd, xdd, z_next",
    [
        # x_dot < 0 (sgn = -1), pole below the horizontal (cos < 0), u = -0.3 -> F = -10 + 0.7 * 20 / 2 = -3 N.
        # sin 2.5 = 0.598472, cos 2.5 = -0.801144; numerator 5.865027 - 2.153191 - 0.000048 = 3.711789,
        # denominator 0.5 * (4/3 - 0.1 * 0.641831 / 1.1) = 0.637493 -> thdd = 5.822482;
        # xdd = (-3 + 0.05 * (1.44 * 0.598472 + 5.822482 * 0.801144) + 0.0005) / 1.1 = -2.475616
        (
            (0.3, -0.5, 2.5, 1.2),
            -0.3,
            -3.0,
            5.82248239698957,
            -2.475616159704895,
            (0.29, -0.54951232, 2.524, 1.31644965),
        ),
        # x_dot > 0 (sgn = +1), leaning the other way and falling, u = 0.9 -> F = 9 N.
        # sin(-0.4) = -0.389418, cos(-0.4) = 0.921061; numerator -3.816300 - 7.470227 + 0.000080 = -11.286540 (with
        # -F - m_p l thd^2 sin = -9 + 0.077884, + mu_c), denominator 0.628105 -> thdd = -17.969190;
        # xdd = (9 + 0.05 * (4 * -0.389418 + 17.969190 * 0.921061) - 0.0005) / 1.1 = 8.862866
        (
            (-1.0, 0.8, -0.4, -2.0),
            0.9,
            9.0,
            -17.96918951859481,
            8.862865735917662,
            (-0.984, 0.97725731, -0.44, -2.35938379),
        ),
    ],
)
def test_reference_step_by_hand_two_states(z, u, force, thdd, xdd, z_next) -> None:
    zn, f = reference_step(z, (u,), CartPoleParams())
    assert f == pytest.approx(force, abs=1e-14)
    assert zn == pytest.approx(_spec7_step(z, force), abs=1e-14)
    # the by-hand numbers in the comments, to their printed precision
    assert zn == pytest.approx(z_next, abs=1e-8)
    assert zn[1] == pytest.approx(z[1] + TS * xdd, abs=1e-14) and zn[3] == pytest.approx(z[3] + TS * thdd, abs=1e-14)


# ---------------------------------------------------------------------------- 2. kernels against the reference
STARTS = [(0.0, 0.0, math.pi, 0.0), (0.0, 0.0, 2 * DEG, 0.0), (0.5, -0.3, 1.0, 2.0), (-1.0, 0.4, -2.5, -1.0)]


def _random_problem(scale, t_max: int, t_goal: int):
    tasks = [
        Task(start=s, goal=(0, 0, 0, 0), tolerance={"angle": 12 * DEG}, t_max=t_max, t_goal=t_goal) for s in STARTS
    ]
    return dataclasses.replace(
        exp2.build_problem("b"), tasks=TaskSet(tasks), features=Features("cartpole_sincos", scale)
    )


def _agree(problem, thetas, rtol: float) -> None:
    ref = evaluate(problem, thetas, "python")
    for backend, res in (("numba", evaluate(problem, thetas, "numba")), ("numpy", evaluate_numpy(problem, thetas))):
        np.testing.assert_array_equal(res.solved, ref.solved, err_msg=backend)
        np.testing.assert_array_equal(res.steps, ref.steps, err_msg=backend)
        np.testing.assert_array_equal(res.ret, ref.ret, err_msg=backend)
        err = np.abs(res.final_state - ref.final_state) / np.maximum(1.0, np.abs(ref.final_state))
        assert err.max() <= rtol, f"{backend}: final state differs by {err.max():.3g} relative"
    # the numba kernel and the numpy oracle agree bit for bit
    a, b = evaluate(problem, thetas, "numba"), evaluate_numpy(problem, thetas)
    assert np.array_equal(a.final_state.view(np.uint64), b.final_state.view(np.uint64))


@pytest.mark.parametrize("sd", [0.3, 3.0, 30.0])
def test_kernel_equals_reference_random_rollouts(sd: float) -> None:
    """MLP-[5,64,64,1] with random weights from four starts, semantics §4 default scales, 40 steps (some crash, some
    solve with t_goal = 10): solved / steps / J exactly, final state to 1e-9 relative."""
    problem = _random_problem((2.4, 2.0, 1.0, 1.0, 4.0), t_max=40, t_goal=10)
    thetas = np.random.default_rng(11).normal(0.0, sd, (6, problem.n_params))
    _agree(problem, thetas, 1e-9)


def test_kernel_equals_reference_saturated_full_horizon() -> None:
    """The regime TSHC searches in (sigma = 10 perturbations: saturated tanh, bang-bang force) with the exp2 scales
    over the full 500 steps: solved / steps exactly, final state to 1e-8. (Unsaturated high-gain networks are
    chaotic: 1-ulp differences between libm and the vectorised sin/tanh grow to O(1) within ~100 steps, so no
    implementation can promise agreement there.)"""
    problem = _random_problem(exp2.CONFIG["ours"]["scale"], t_max=500, t_goal=25)
    thetas = np.random.default_rng(11).normal(0.0, 30.0, (6, problem.n_params))
    _agree(problem, thetas, 1e-8)
    # exp2's numba block size changes the schedule only, not a bit of the results
    a, b = exp2.make_evaluate(problem)(thetas), evaluate(problem, thetas, "numba")
    for f in ("solved", "steps", "ret", "final_state"):
        assert np.array_equal(getattr(a, f), getattr(b, f)), f


# ---------------------------------------------------------------------------- 3. energy: free cart, no friction
def _bottom_speed(ts: float) -> tuple[float, float]:
    """Release the pole at theta = 90 deg at rest, F = 0, no friction; (theta_dot, x_dot) where theta crosses pi,
    linearly interpolated between the two Euler steps around the crossing."""
    p = CartPoleParams(ts=ts, friction_cart=0.0, friction_pole=0.0)
    z = (0.0, 0.0, math.pi / 2, 0.0)
    for _ in range(100_000):
        zn, f = reference_step(z, (0.0,), p)
        assert f == 0.0
        if zn[2] >= math.pi:
            a = (math.pi - z[2]) / (zn[2] - z[2])
            return z[3] + a * (zn[3] - z[3]), z[1] + a * (zn[1] - z[1])
        z = zn
    raise AssertionError("the pole never reached the bottom")


def test_energy_pole_released_at_90_deg_free_cart() -> None:
    """Energy and horizontal momentum are conserved when F = 0 and mu_c = mu_p = 0. With p = m x_dot + m_p l cos(th)
    th_dot = 0 and E = 0 at release (PE = m_p g l cos th, I_cm = m_p l^2 / 3), at the bottom (cos th = -1)
    x_dot = m_p l th_dot / m and KE = 1/2 th_dot^2 m_p l^2 (4/3 - m_p / m) = m_p g l, so
    th_dot^2 = 2 g / (l (4/3 - m_p / m)) = 19.6 / 0.621212 = 31.5512, th_dot = 5.617047 rad/s
    (a cart held fixed would give sqrt(3 g / (2 l)) = 5.422177, 3.5 % less).

    Explicit Euler gains energy at first order in ts: the error must shrink tenfold with ts."""
    m = MC + MP
    expected = math.sqrt(2 * G / (L * (4.0 / 3.0 - MP / m)))
    assert expected == pytest.approx(5.617047, abs=1e-6)
    errs = {}
    for ts in (0.02, 0.002, 0.0002):
        w, xd = _bottom_speed(ts)
        errs[ts] = (w - expected) / expected
        assert 0.0 < errs[ts] < 2.5 * ts  # Euler overshoots energy by ~2.43 ts (relative)
        # momentum: the cart moves the other way, x_dot = m_p l th_dot / m
        assert xd == pytest.approx(MP * L * w / m, rel=0.1 * ts / 0.02)
    assert errs[0.02] / errs[0.002] == pytest.approx(10.0, rel=0.02)
    assert errs[0.002] / errs[0.0002] == pytest.approx(10.0, rel=0.02)
    w_fine, _ = _bottom_speed(0.0001)
    assert w_fine == pytest.approx(expected, rel=3e-4)
    assert abs(w_fine - math.sqrt(3 * G / (2 * L))) > 0.19  # the free cart matters


# ---------------------------------------------------------------------------- 4. tasks, ablation, profile
def test_task_builders() -> None:
    st, sw = stabilise(), swing_up()
    assert st.start == (0.0, 0.0, 2 * DEG, 0.0) and sw.start == (0.0, 0.0, math.pi, 0.0)
    for t in (st, sw):
        assert (t.t_max, t.t_goal, t.tolerance) == (500, 250, {"angle": 12 * DEG})
    with pytest.raises(ValueError, match="theta0_deg"):
        stabilise(theta0_deg=15.0)
    with pytest.raises(ValueError, match="angle_deg"):
        swing_up(angle_deg=0.0)
    with pytest.raises(ValueError, match="study"):
        exp2.build_problem("d")
    p = exp2.build_problem("b")
    assert p.network.layers == (5, 64, 64, 1) and p.n_params == 5 * 64 + 64 + 64 * 64 + 64 + 64 + 1 == 4609
    assert exp2.build_config().to_dict()["sigma"]["beta"] == 2.0


def test_ablation_draws_one_task_per_iteration() -> None:
    problem = exp2.build_problem("c")
    thetas = np.random.default_rng(3).normal(0.0, 10.0, (8, problem.n_params))
    ev = exp2.AblationEvaluate(problem, seed=5)
    results = [ev(thetas) for _ in range(12)]
    want = np.random.Generator(np.random.PCG64(np.random.SeedSequence(5).spawn(1)[0])).integers(0, 2, 12)
    assert ev.draws == want.tolist() and 0 < sum(ev.draws) < 12
    full = evaluate(problem, thetas, "numba")
    for k, r in zip(ev.draws, results, strict=True):
        o = 1 - k
        np.testing.assert_array_equal(r.solved[:, k], full.solved[:, k])
        np.testing.assert_array_equal(r.steps[:, k], full.steps[:, k])
        np.testing.assert_array_equal(r.ret[:, k], full.ret[:, k])
        assert not r.solved[:, o].any() and (r.steps[:, o] == 0).all() and (r.ret[:, o] == 0).all()
    # the TSHC generator is untouched: study (c) perturbs exactly as study (b) with the same seed
    cfg = exp2.build_config(n_restarts=1, n_iter=2, n=8)
    from tshc.search.algorithm import init

    sb, sc = init(cfg, problem.n_params, 2, 7), init(cfg, problem.n_params, 2, 7)
    assert np.array_equal(sb.ask(), sc.ask())


def test_profile_of_zero_network() -> None:
    """Zero weights: u = 0, F = 0 N. Hanging at rest stays hanging: sin(pi) = 1.2e-16 in floating point moves the
    cart by ~1e-17 m/s, after which the Coulomb cart friction mu_c sgn(x_dot) = 0.0005 N chatters; the pole stays
    within microradians of pi. Never upright, no crash, force never saturated. From 2 deg the pole falls."""
    problem = exp2.build_problem("b")
    theta = np.zeros(problem.n_params)
    sw = exp2.profile(problem, theta, 0)
    assert sw["steps_simulated"] == 500 and sw["crash_step"] is None and sw["goal_step"] is None
    assert sw["upright_from_s"] is None and sw["saturated_fraction_horizon"] == 0.0
    assert np.all(sw["force"] == 0.0) and sw["theta"][0] == math.pi
    assert np.max(math.pi - np.abs(sw["theta"])) < 1e-5 and np.max(np.abs(sw["x"])) < 1e-5  # wrapped: +-pi
    st = exp2.profile(problem, theta, 1)
    assert st["goal_step"] is None and st["upright_from_s"] is None
    lm = exp2.profile(problem, theta, 1, arithmetic="libm")  # a smooth fall: both arithmetics agree closely
    assert np.max(np.abs(lm["theta"][:40] - st["theta"][:40])) < 1e-12
    with pytest.raises(ValueError, match="arithmetic"):
        exp2.profile(problem, theta, 1, arithmetic="exact")
    # theta(t) = 2 deg grows monotonically; the first step above 12 deg ends the upright stretch
    first_out = int(np.flatnonzero(np.abs(st["theta"]) > 12 * DEG)[0])
    assert 10 < first_out < 60 and np.all(np.abs(st["theta"][:first_out]) <= 12 * DEG)


# ---------------------------------------------------------------------------- 5. learning with a real threshold
def test_stabilise_learnt_within_a_small_budget() -> None:
    """With the exp2 feature scales, TSHC (one restart, n = 10, at most 5 iterations, adaptive sigma from 10)
    holds the pole for 250 steps from 2 deg in every one of seeds 0-9; with the semantics §4 default scales the same
    budget almost never does (the reason for our scales, docs/experiments.md)."""
    cfg = exp2.build_config(n_restarts=1, n_iter=5, n=10)

    def solved(scale) -> list[bool]:
        q = exp2.subproblem(exp2.build_problem("b", scale=scale), 1)
        out = []
        for seed in range(10):
            r = exp2.search(q, cfg, seed, exp2.make_evaluate(q))["restarts"][0]
            if r["solved"]:  # the solution holds in a plain-Python float64 re-simulation too
                assert exp2.profile(q, r["theta"], 0, arithmetic="libm")["goal_step"] == 250
            out.append(r["solved"])
        return out

    assert all(solved(None))
    assert sum(solved((2.4, 2.0, 1.0, 1.0, 4.0))) <= 2


# ---------------------------------------------------------------------------- 6. reproduce exp2, small
def test_reproduce_exp2_small_writes_files_that_verify(tmp_path: Path) -> None:
    out = tmp_path / "exp2"
    s = exp2.reproduce(out, seed=0, quiet=True, n_iter=2, n=20)
    assert set(s["studies"]) == {"a", "b", "c"}
    disk = json.loads((out / "summary.json").read_text())
    assert disk["studies"].keys() == s["studies"].keys() and disk["seed"] == 0
    for name, st in s["studies"].items():
        doc = read_controller(out / name / "controller.json")
        assert verify(doc) == [] and st["verify_ok"]
        assert len(doc["tasks"]) == (1 if name == "a" else 2)
        assert doc["network"]["layers"] == [5, 64, 64, 1] and doc["model"]["name"] == "cartpole"
        assert doc["features"]["scale"] == exp2.CONFIG["ours"]["scale"]
        rows = [json.loads(ln) for ln in (out / name / "log.jsonl").read_text().splitlines()]
        assert len(rows) == st["iterations"] and 3 <= len(rows) <= 6
        assert 0 <= st["restarts_valid"] <= 3 and st["wall_time_s"] > 0
        assert st["controller"]["solved"] == [t["result"]["solved"] for t in doc["tasks"]]
        for pr in st["profiles"].values():
            assert pr["agrees_with_file"] and isinstance(pr["libm"]["same_outcome"], bool)
        if any(st["controller"]["solved"]):
            assert (out / f"fig_{name}.png").stat().st_size > 10_000
    assert sum(s["studies"]["c"]["draws"].values()) == s["studies"]["c"]["iterations"] == 6
    with pytest.raises(FileExistsError):
        exp2.reproduce(out, seed=0, quiet=True, n_iter=1, n=4, studies=("b",))
    # an interrupted run (study c lost) resumes: a and b kept as written, c run again to the same controller
    theta_c = read_controller(out / "c" / "controller.json")["network"]["theta"]
    shutil.rmtree(out / "c")
    (out / "summary.json").unlink()
    mtime_a = (out / "a" / "study.json").stat().st_mtime_ns
    with pytest.raises(ValueError, match="study a .* was run with other settings"):
        exp2.reproduce(out, seed=1, quiet=True, n_iter=2, n=20, resume=True)
    r = exp2.reproduce(out, seed=0, quiet=True, n_iter=2, n=20, resume=True)
    assert (out / "a" / "study.json").stat().st_mtime_ns == mtime_a
    assert read_controller(out / "c" / "controller.json")["network"]["theta"] == theta_c
    assert r["studies"]["a"]["controller"] == s["studies"]["a"]["controller"]
    assert json.loads((out / "summary.json").read_text())["studies"].keys() == {"a", "b", "c"}


def test_cli_reproduce_exp2(tmp_path: Path) -> None:
    out = tmp_path / "run"
    res = CliRunner().invoke(
        cli, ["reproduce", "exp2", "--out", str(out), "--studies", "b", "--iterations", "2", "--no-figures", "--quiet"]
    )
    assert res.exit_code in (0, 1), res.output
    assert (out / "b" / "controller.json").is_file() and not (out / "a").exists()
    assert verify(read_controller(out / "b" / "controller.json")) == []
    assert "exp2 (b)" in res.output
    again = CliRunner().invoke(cli, ["reproduce", "exp2", "--out", str(out), "--studies", "b"])
    assert again.exit_code == 2 and "--overwrite" in again.output
    bad = CliRunner().invoke(cli, ["reproduce", "exp2", "--out", str(out), "--studies", "bx"])
    assert bad.exit_code == 2 and "--studies" in bad.output


@pytest.mark.slow
def test_reproduce_exp2_paper_settings_seed_1(tmp_path: Path) -> None:
    """The acceptance run (docs/benchmarks.md): paper settings, seed 1. (a) 3/3 restarts valid, (b) >= 2/3, every
    file verifies; (c)'s Algorithm 1 output does not solve both tasks. Wall times are machine-dependent and
    reported, not asserted."""
    s = exp2.reproduce(tmp_path / "exp2", seed=1, quiet=True, figures=False)["studies"]
    assert s["a"]["restarts_valid"] == 3 and s["b"]["restarts_valid"] >= 2
    assert all(st["verify_ok"] for st in s.values())
    assert s["c"]["algorithm_output_solves"] != [True, True]
