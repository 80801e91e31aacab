"""Robustness evaluation and robust training (tshc.robust, the robust kernel variant, the reference's perturbed
rollouts)."""

from __future__ import annotations

import copy
import dataclasses
import json
import math
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from tshc.cli import cli
from tshc.engine import evaluate
from tshc.engine.reference import noise_draw, rollout
from tshc.files.controller_file import controller_dict, problem_from_dict, read_controller, verify, write_controller
from tshc.plants.bicycle import BicycleParams
from tshc.problem import Problem
from tshc.problem.constraints import VVC
from tshc.problem.features import Features
from tshc.problem.networks import MLP
from tshc.problem.tasks import DEG, KMH, Perturbation, Task, bicycle_tolerance
from tshc.robust import (
    Z95,
    evaluate_robust,
    load_spec,
    multiply_tasks,
    robustness_of_file,
    sample,
    spec_from_dict,
    wilson,
    write_report,
)
from tshc.search.algorithm import SigmaRule, TSHCConfig
from tshc.search.runner import run_tshc

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"
FULL = {
    "samples": 6,
    "seed": 3,
    "params": {
        "wheelbase": {"dist": "uniform", "rel": 0.05},
        "steer_rate": {"fields": ["ddelta_min", "ddelta_max"], "dist": "normal", "rel": 0.2},
        "v_max": {"dist": "uniform", "abs": 0.5},
    },
    "delay": {"min": 0, "max": 3},
    "noise": {"dist": "normal", "x": 0.01, "psi": 0.002, "v": 0.02},
    "initial": {"dist": "uniform", "x": 0.05, "psi": 0.01},
}


def arc_problem(tasks=None) -> Problem:
    """Two forward arcs of radius 8 m through +-20 deg (solved in seconds by a small TSHC run)."""
    r, a = 8.0, 20 * DEG
    if tasks is None:
        tasks = [
            Task(
                start=(0, 0, 0, 0),
                goal=(r * math.sin(a), s * r * (1 - math.cos(a)), s * a, 0),
                tolerance=bicycle_tolerance(0.25, 2.0, 5.0),
                t_max=800,
            )
            for s in (1, -1)
        ]
    return Problem(
        tasks=tasks,
        network=MLP((5, 8, 2)),
        features=Features("goal_delta_steer", (1.0, 1.0, math.pi, 5 * KMH)),
        model=BicycleParams(),
        vvc=VVC("constant_margin", margin=5 * KMH),
    )


CONFIG = TSHCConfig(
    n_restarts=3,
    n_iter=10,
    n=100,
    sigma=SigmaRule(mode="random", lo=10.0, hi=1000.0, per="iteration"),
    early_break=True,
)


@pytest.fixture(scope="module")
def trained():
    prob = arc_problem()
    res = run_tshc(prob, CONFIG, seed=0)
    assert res.n_solved == 2
    doc = controller_dict(prob, res.theta)
    return prob, res.theta, doc


# ----------------------------------------------------------------------------------------------- Wilson
def test_wilson_hand_computed() -> None:
    z2 = Z95 * Z95
    # closed forms at the ends: 0 of n -> [0, z^2 / (n + z^2)], n of n -> [n / (n + z^2), 1]
    assert wilson(0, 10) == (0.0, pytest.approx(z2 / (10 + z2), abs=1e-15))
    assert wilson(10, 10) == (pytest.approx(10 / (10 + z2), abs=1e-15), 1.0)
    assert wilson(0, 10)[1] == pytest.approx(0.27753, abs=1e-5)
    # 5/10: centre 0.5, half-width z / (1 + z^2/10) * sqrt(0.025 + z^2/400) = 0.26339 (by hand)
    lo, hi = wilson(5, 10)
    assert (lo, hi) == (pytest.approx(0.23659, abs=1e-5), pytest.approx(0.76341, abs=1e-5))
    # 8/10: centre (0.8 + z^2/20) / (1 + z^2/10) = 0.71682, half 0.22660 (by hand)
    assert wilson(8, 10) == (pytest.approx(0.49016, abs=1e-5), pytest.approx(0.94332, abs=1e-5))
    # 95/100 (a textbook value: 0.8883-0.9785)
    assert wilson(95, 100) == (pytest.approx(0.8883, abs=1e-4), pytest.approx(0.9785, abs=1e-4))
    for bad in ((3, 0), (-1, 5), (6, 5)):
        with pytest.raises(ValueError):
            wilson(*bad)


# ----------------------------------------------------------------------------------------------- the spec
def test_spec_parse_and_errors() -> None:
    plant = arc_problem().plant
    spec = spec_from_dict(FULL, plant)
    assert spec.samples == 6 and spec.delay == (0, 3) and spec.params[1].fields == ("ddelta_min", "ddelta_max")
    assert spec_from_dict(spec.to_dict(), plant) == spec
    for ex in ("robust_bicycle.toml",):
        load_spec(EXAMPLES / ex, plant)
    cases = [
        ({"sample": 3}, "robust: unknown key"),
        ({"samples": 0}, "robust.samples"),
        ({"params": {"wheelbase": {"dist": "beta", "rel": 0.1}}}, "robust.params.wheelbase.dist"),
        ({"params": {"wheelbase": {"rel": 0.1, "abs": 0.1}}}, "exactly one of rel"),
        ({"params": {"wheelbase": {"rel": -0.1}}}, "robust.params.wheelbase.rel"),
        ({"params": {"mass": {"rel": 0.1}}}, "'mass' is not a parameter of kinematic_bicycle"),
        ({"params": {"ts": {"rel": 0.1}}}, "ts is the controller's period"),
        ({"delay": {"max": 4}}, "robust.delay.max"),
        ({"delay": {"min": 2, "max": 1}}, "robust.delay.max"),
        ({"noise": {"theta": 0.1}}, "robust.noise.theta: not a state"),
        ({"initial": {"dist": "cauchy"}}, "robust.initial.dist"),
    ]
    for d, msg in cases:
        with pytest.raises(ValueError, match=msg.replace("(", r"\(").replace(".", r"\.")):
            spec_from_dict(d, plant)


def test_sampling_is_deterministic_and_follows_the_spec() -> None:
    prob = arc_problem()
    spec = spec_from_dict(FULL, prob.plant)
    a, b = sample(prob, spec), sample(prob, spec)
    assert a == b
    assert sample(prob, spec, seed=4) != a
    assert len(a) == 2 and len(a[0]) == 6
    m = prob.model
    for row in a:
        for t in row:
            p = t.perturbation
            assert abs(p.params["wheelbase"] / m.wheelbase - 1) <= 0.05
            # one draw for both steering rate limits
            assert p.params["ddelta_min"] / m.ddelta_min == pytest.approx(p.params["ddelta_max"] / m.ddelta_max)
            assert abs(p.params["v_max"] - m.v_max) <= 0.5
            assert 0 <= p.delay <= 3 and abs(t.start[0]) <= 0.05 and abs(t.start[2]) <= 0.01 and t.start[1] == 0
            assert p.noise == {"x": 0.01, "psi": 0.002, "v": 0.02}
    assert len({t.perturbation.noise_seed for row in a for t in row}) == 12


def test_noise_stream() -> None:
    """The counter-based stream: a pure function of its arguments, standard normal or U(-1, 1)."""
    assert noise_draw(7, 3, 1, 4, "normal") == noise_draw(7, 3, 1, 4, "normal")
    assert noise_draw(7, 3, 1, 4, "normal") != noise_draw(8, 3, 1, 4, "normal")
    x = np.array([noise_draw(12345, t, i, 4, "normal") for t in range(5000) for i in range(4)])
    assert abs(x.mean()) < 0.03 and abs(x.std() - 1) < 0.03
    u = np.array([noise_draw(99, t, 0, 1, "uniform") for t in range(20000)])
    assert u.min() >= -1 and u.max() <= 1 and abs(u.mean()) < 0.02 and abs(u.var() - 1 / 3) < 0.01


def test_perturbation_checks() -> None:
    prob = arc_problem()
    with pytest.raises(ValueError, match="perturbation.delay"):
        Perturbation(delay=4)
    with pytest.raises(ValueError, match="perturbation.params.ts"):
        Perturbation(params={"ts": 0.02})
    bad = dataclasses.replace(prob.tasks[0], perturbation=Perturbation(params={"wheelbase": -1.0}))
    with pytest.raises(ValueError, match=r"tasks\[0\]\.perturbation\.params: model\.params\.wheelbase"):
        arc_problem([bad])
    bad = dataclasses.replace(prob.tasks[0], perturbation=Perturbation(noise={"z": 0.1}))
    with pytest.raises(ValueError, match=r"tasks\[0\]\.perturbation\.noise\.z"):
        arc_problem([bad])
    ok = arc_problem([dataclasses.replace(prob.tasks[0], perturbation=Perturbation(delay=1))])
    with pytest.raises(ValueError, match="float64 only"):
        evaluate(ok, np.zeros((1, ok.n_params)), "numba", "float32")


# ----------------------------------------------------------------------------------------------- semantics
@pytest.mark.parametrize("k", [1, 2, 3])
def test_delay_matches_hand_shifted_controls(trained, k: int) -> None:
    """With a delay of k steps the plant gets the command of k steps ago (the actuator's value before), and the
    states are the plant's open-loop response to that hand-shifted sequence."""
    prob, theta, _ = trained
    task = dataclasses.replace(prob.tasks[0], perturbation=Perturbation(delay=k))
    p = arc_problem([task])
    r = rollout(p, theta, 0, record=True)
    cmd, app, states = r["commands"], r["controls"], r["states"]
    n = r["steps"]
    shifted = np.vstack([np.array([[task.start[3], 0.0]] * k), cmd[: n - k]])  # speed starts at v0, steering 0
    assert np.array_equal(app, shifted)
    plant, rec = p.plant, p.plant.record(p.model, p)
    z = tuple(task.start)
    for t in range(n):
        z = plant.step(z, tuple(shifted[t]), rec, p.model.ts)
        assert tuple(states[t + 1]) == z
    nominal = rollout(prob, theta, 0, record=True)
    assert not np.array_equal(nominal["states"][: n + 1][-1], states[-1])  # the delay changed the closed loop


def test_measurement_noise_reaches_the_controller_only(trained) -> None:
    """A controller that ignores its inputs (theta = 0; the constant-margin VVC reads only the goal) drives the
    same trajectory with and without noise on x, y, psi; with its trained theta the noise changes the run."""
    prob, theta, _ = trained
    pert = Perturbation(noise={"x": 0.05, "y": 0.05, "psi": 0.05}, noise_seed=11)
    p = arc_problem([dataclasses.replace(prob.tasks[0], perturbation=pert)])
    zero = np.zeros(prob.n_params)
    assert np.array_equal(rollout(p, zero, 0, record=True)["states"], rollout(prob, zero, 0, record=True)["states"])
    assert rollout(p, theta, 0)["final_state"] != rollout(prob, theta, 0)["final_state"]


def test_kernel_matches_reference_on_perturbed_instances(trained) -> None:
    prob, theta, _ = trained
    spec = spec_from_dict(FULL, prob.plant)
    flat = [t for row in sample(prob, spec) for t in row]
    big = arc_problem(flat)
    rk = evaluate(big, theta[None], "numba")
    rr = evaluate(big, theta[None], "python")
    assert np.array_equal(rk.solved, rr.solved) and np.array_equal(rk.steps, rr.steps)
    assert np.allclose(rk.final_state, rr.final_state, rtol=0, atol=1e-9)
    assert np.allclose(rk.path, rr.path, rtol=0, atol=1e-9)
    assert len(set(rk.steps[0].tolist())) > 1  # the instances differ


def test_zero_perturbation_reproduces_the_certificate(trained) -> None:
    """No perturbation: every sample is the certificate's rollout, bit for bit (the robust kernel's arithmetic is
    the nominal kernel's)."""
    _, _, doc = trained
    spec = spec_from_dict({"samples": 3})
    rep = robustness_of_file(doc, spec)
    raw = rep["robustness"]["_raw"]
    for k, t in enumerate(doc["tasks"]):
        r = t["result"]
        for s in range(3):
            assert bool(raw["solved"][k, s]) == r["solved"] and int(raw["steps"][k, s]) == r["steps"]
            assert 0.0 - float(raw["path"][k, s]) == r["path_m"]
            assert [float(c) for c in raw["final"][k, s]] == r["final_state"]
    assert rep["robustness"]["total"]["rate"] == 1.0


def test_a_breaking_perturbation_is_reported_failing(trained) -> None:
    """wheelbase x 20: the yaw rate is at most v tan(delta_max) / L = 1.39 m/s * 0.70 / 70 m = 0.014 rad/s (the
    VVC caps |v| at 5 km/h), i.e. at most 6.4 deg in the 8 s of a task, far from the 18 deg a task needs."""
    _, _, doc = trained
    spec = spec_from_dict({"samples": 4, "params": {"wheelbase": {"dist": "fixed", "rel": 19.0}}})
    sec = robustness_of_file(doc, spec)["robustness"]
    assert sec["total"]["successes"] == 0
    for t in sec["tasks"]:
        assert t["nominal_solved"] and t["rate"] == 0.0 and t["wilson95"] == [0.0, pytest.approx(wilson(0, 4)[1])]
        assert t["worst_final_error"]["psi_rad"] > 10 * DEG


def test_evaluation_is_deterministic_and_reports(trained, tmp_path: Path) -> None:
    prob, theta, doc = trained
    spec = spec_from_dict(FULL, prob.plant)
    a = evaluate_robust(prob, theta, spec)
    b = evaluate_robust(prob, theta, spec)
    assert a["total"] == b["total"] and a["tasks"] == b["tasks"]
    for t in a["tasks"]:
        lo, hi = wilson(t["successes"], t["n"])
        assert t["wilson95"] == [lo, hi] and t["rate"] == t["successes"] / 6
        assert set(t["worst_final_error"]) == {"x_m", "y_m", "psi_rad", "v_mps", "distance_m"}
    out = write_report({"format": "tshc-robustness/1", "robustness": a}, tmp_path / "r.json", figure=False)
    back = json.loads(Path(out["json"]).read_text())
    assert back["robustness"]["total"] == a["total"] and "_raw" not in back["robustness"]


# ----------------------------------------------------------------------------------------------- robust training
def test_robust_trained_file_records_instances_and_verifies(trained, tmp_path: Path) -> None:
    prob, _, _ = trained
    spec = spec_from_dict(FULL, prob.plant)
    rp = multiply_tasks(prob, spec, k=1, seed=5)
    assert rp.n_tasks == 4 and rp.tasks[0] == prob.tasks[0] and rp.tasks[1].perturbation is not None
    res = run_tshc(rp, CONFIG, seed=0)
    doc = controller_dict(rp, res.theta, training={"robust": spec.to_dict()})
    path = write_controller(tmp_path / "c.json", doc)
    back = read_controller(path)
    assert [t.get("perturbation") for t in back["tasks"]] == [
        None if t.perturbation is None else t.perturbation.to_dict() for t in rp.tasks
    ]
    assert problem_from_dict(back)[0].tasks == rp.tasks
    assert verify(back) == []
    # the instances are what is certified: make a solved instance's wheelbase 20x and the claim breaks
    k = next(i for i, t in enumerate(back["tasks"]) if t.get("perturbation") and t["result"]["solved"])
    bad = copy.deepcopy(back)
    bad["tasks"][k]["perturbation"]["params"]["wheelbase"] = 70.0
    assert any(s.startswith(f"tasks[{k}]: claims solved=True") for s in verify(bad))
    # the robustness report of such a file perturbs its nominal tasks only
    rep = robustness_of_file(back, spec_from_dict({"samples": 2}))
    assert [t["task"] for t in rep["robustness"]["tasks"]] == [0, 2] and rep["controller"]["instances_in_file"] == 2


# ----------------------------------------------------------------------------------------------- CLI
def test_cli_verify_robust(trained, tmp_path: Path) -> None:
    _, _, doc = trained
    ctrl = write_controller(tmp_path / "ctrl.json", doc)
    before = ctrl.read_bytes()
    spec = tmp_path / "r.toml"
    spec.write_text('samples = 3\nseed = 1\n[params.wheelbase]\ndist = "uniform"\nrel = 0.05\n[delay]\nmax = 1\n')
    runner = CliRunner()
    r = runner.invoke(cli, ["verify", str(ctrl), "--robust", str(spec), "--no-figures"])
    assert r.exit_code == 0, r.output
    assert "perturbed rollouts solved" in r.output
    rep = json.loads((tmp_path / "ctrl.robustness.json").read_text())
    assert rep["format"] == "tshc-robustness/1" and rep["robustness"]["total"]["rollouts"] == 6
    assert ctrl.read_bytes() == before  # the certificate is never touched
    pytest.importorskip("matplotlib")
    r = runner.invoke(cli, ["verify", str(ctrl), "--robust", str(spec), "--out", str(tmp_path / "o.json")])
    assert r.exit_code == 0, r.output
    assert (tmp_path / "o.png").stat().st_size > 1000
    # a report in a missing folder, or a folder, is refused before the robustness run (exit 2, no traceback)
    for bad, said in ((tmp_path / "missing" / "r.json", "does not exist"), (tmp_path, "is a directory")):
        r = runner.invoke(cli, ["verify", str(ctrl), "--robust", str(spec), "--out", str(bad)])
        assert r.exit_code == 2 and "'--out'" in r.output and said in r.output, r.output
        assert "perturbed rollouts" not in r.output
    spec.write_text("[params.mass]\nrel = 0.1\n")
    r = runner.invoke(cli, ["verify", str(ctrl), "--robust", str(spec), "--overwrite"])  # the report of the first run
    assert r.exit_code == 2 and "robust.params.mass" in r.output


# ----------------------------------------------------------------------------------------------- cart-pole
@pytest.mark.slow
def test_cartpole_kernel_matches_reference() -> None:
    """A second plant through the robust kernel (masses, delay, noise on theta), against the reference."""
    from tshc.files.controller_file import problem_from_dict as pfd

    golden = json.loads((Path(__file__).parent / "data" / "golden_results.json").read_text())["cases"]
    case = next(c for c in golden if c["model"]["name"] == "cartpole")
    prob, theta = pfd(case)
    spec = load_spec(EXAMPLES / "robust_cartpole.toml", prob.plant)
    flat = [t for row in sample(prob, spec, samples=5) for t in row]
    big = dataclasses.replace(prob, tasks=flat)
    rk, rr = evaluate(big, theta[None], "numba"), evaluate(big, theta[None], "python")
    assert np.array_equal(rk.solved, rr.solved) and np.array_equal(rk.steps, rr.steps)
    assert np.allclose(rk.final_state, rr.final_state, rtol=0, atol=1e-9)
    zero = evaluate(
        dataclasses.replace(prob, tasks=[dataclasses.replace(t, perturbation=Perturbation()) for t in prob.tasks]),
        theta[None],
        "numba",
    )
    base = evaluate(prob, theta[None], "numba")
    assert np.array_equal(zero.final_state, base.final_state) and np.array_equal(zero.steps, base.steps)


def test_robust_module_needs_no_plot_extra() -> None:
    """tshc.robust and tshc verify --robust --no-figures import no matplotlib (the ``plot`` extra)."""
    import subprocess
    import sys

    code = "import sys, tshc.robust, tshc.cli\nprint('matplotlib' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "False"


def test_cartpole_example_spec() -> None:
    from tshc.plants import get_plant

    spec = load_spec(EXAMPLES / "robust_cartpole.toml", get_plant("cartpole"))
    assert [p.fields for p in spec.params] == [("mass_cart",), ("mass_pole",)] and spec.delay == (0, 1)
    with pytest.raises(ValueError, match="robust.params.wheelbase"):
        load_spec(EXAMPLES / "robust_bicycle.toml", get_plant("cartpole"))
