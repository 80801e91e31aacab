"""Experiment 1: the TSHC run, OpenAI-ES, the SB3 baselines with tiny budgets, the command."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from click.testing import CliRunner

from tshc.baselines.openai_es import ESConfig, ESState, centered_ranks
from tshc.cli import cli
from tshc.engine import evaluate
from tshc.experiments import exp1
from tshc.files.controller_file import read_controller, verify
from tshc.problem import Problem
from tshc.problem.tasks import Task, bicycle_tolerance
from tshc.search.algorithm import SigmaRule, TSHCConfig
from tshc.search.algorithm import init as tshc_init


def test_problem_matches_the_paper():
    p = exp1.build_problem()
    assert p.n_params == 4610  # Table I, TSHC
    assert p.network.layers == (4, 64, 64, 2)
    t = p.tasks[0]
    assert (t.start, t.goal, t.t_max, t.t_goal) == ((0, 0, 0, 0), (20.0, 0.0, math.pi / 4, 0.0), 100, 1)
    assert (p.model.ts, p.vvc.kind, p.vvc.radius) == (0.1, "spatial", 20.0)
    assert t.tolerance == bicycle_tolerance(2.0, 20.0, 5.0)


def test_tshc_stops_at_the_first_solving_candidate_in_order():
    p = exp1.build_problem()
    r = exp1.run_tshc_exp1(p, seed=1, budget=1000, chunk=25)
    assert r["solved"] and r["n_params"] == 4610
    first = r["rollouts_to_solve"] - 1
    assert r["rollouts"] == 25 * (first // 25 + 1)  # stopped after the chunk that holds it
    # the candidates are those of Algorithm 1's single iteration (N_restarts 1, n 1000, sigma 10 constant)
    cfg = TSHCConfig(n_restarts=1, n_iter=1, n=1000, sigma=SigmaRule(mode="constant", value=10.0))
    cand = tshc_init(cfg, p.n_params, 1, 1).ask()
    np.testing.assert_array_equal(r["theta"], cand[first])
    np.testing.assert_array_equal(r["candidates"], cand[: r["rollouts"]])
    # no earlier candidate solves, the chosen one does: checked with the independent libm reference
    assert not evaluate(p, cand[:first]).solved.any()
    assert evaluate(p, cand[first : first + 1], backend="python").solved[0, 0]
    # chunking changes nothing but the count of simulated rollouts
    r1 = exp1.run_tshc_exp1(p, seed=1, budget=1000, chunk=1)
    assert r1["rollouts_to_solve"] == r["rollouts_to_solve"] and r1["rollouts"] == r["rollouts_to_solve"]


def test_centered_ranks_by_hand():
    np.testing.assert_array_equal(centered_ranks([3.0, -1.0, 7.0]), [0.0, -0.5, 0.5])
    # ties (every unsolved rollout) are ranked by position: the shaped fitness carries no information
    np.testing.assert_allclose(centered_ranks([-100.0] * 4), [-0.5, -1 / 6, 1 / 6, 0.5], rtol=0, atol=1e-15)


def test_es_gradient_by_hand():
    cfg = ESConfig(population=2, sigma=0.5, learning_rate=0.1, weight_decay=0.01)
    es = ESState(cfg, n_params=3, seed=0)
    theta0 = es.theta.copy()
    cand = es.ask()
    zeta = (cand[0] - theta0) / 0.5
    np.testing.assert_allclose(cand[1], theta0 - 0.5 * zeta, rtol=0, atol=1e-15)
    # returns [1, 0]: ranks [0.5, -0.5], pair weight 1 -> g = zeta / (2 * 0.5) - 0.01 * theta0
    g = es.gradient(np.array([1.0, 0.0]))
    np.testing.assert_allclose(g, zeta / 1.0 - 0.01 * theta0, rtol=1e-14, atol=1e-15)
    step = es.tell(np.array([1.0, 0.0]))
    # Adam's first step is lr * sign(g) (up to eps)
    np.testing.assert_allclose(step, 0.1 * np.sign(g), rtol=1e-6)
    with pytest.raises(ValueError, match="returns: expected 2"):
        es.ask()
        es.tell(np.zeros(3))


def test_es_climbs_a_smooth_objective():
    target = np.linspace(-1.0, 1.0, 20)
    es = ESState(ESConfig(population=40, sigma=0.1, learning_rate=0.05, weight_decay=0.0), 20, seed=3)
    d0 = np.linalg.norm(es.theta - target)
    for _ in range(150):
        c = es.ask()
        es.tell(-np.sum((c - target) ** 2, axis=1))
    assert np.linalg.norm(es.theta - target) < 0.1 * d0


def test_es_config_errors_name_the_field():
    with pytest.raises(ValueError, match="es.population"):
        ESConfig(population=3)
    with pytest.raises(ValueError, match="es.sigma"):
        ESConfig(sigma=0.0)


def test_reproduce_core_methods(tmp_path):
    out = tmp_path / "e1"
    s = exp1.reproduce(out, seeds=[1, 0], methods=["tshc", "openai_es"], budget=60, quiet=True)
    assert s["complete"] and s["budget_rollouts"] == 60
    recs = {(r["method"], r["seed"]): r for r in s["records"]}
    assert set(recs) == {("tshc", 1), ("tshc", 0), ("openai_es", 1), ("openai_es", 0)}
    assert recs[("tshc", 1)]["solved"] and recs[("tshc", 1)]["rollouts_to_solve"] == 6
    assert recs[("tshc", 0)]["solved"] and recs[("tshc", 0)]["rollouts_to_solve"] == 28
    for r in s["records"]:
        assert r["n_params"] == 4610 and r["rollouts"] <= 60
    assert recs[("openai_es", 0)]["rollouts"] == 50  # whole generations of 50 only: 50 + 50 > 60
    doc = read_controller(out / "tshc" / "controller.json")
    assert s["tshc_controller_seed"] == 1 and s["tshc_controller_verify_ok"] and verify(doc) == []
    assert doc["tasks"][0]["result"]["solved"]
    assert (out / "fig4_trajectories.png").stat().st_size > 10_000
    on_disk = json.loads((out / "summary.json").read_text())
    assert on_disk["records"] == json.loads(json.dumps(s["records"]))
    with pytest.raises(FileExistsError):
        exp1.reproduce(out, seeds=[0], methods=["tshc"], budget=5, quiet=True)
    # an interrupted run (its last record lost): --resume keeps the others and runs that one again
    part = json.loads((out / "summary.json").read_text())
    part["complete"], part["records"] = False, part["records"][:-1]
    (out / "summary.json").write_text(json.dumps(part))
    kw = dict(seeds=[1, 0], methods=["tshc", "openai_es"], quiet=True, resume=True)
    with pytest.raises(ValueError, match="used --budget-rollouts 60, not 61"):
        exp1.reproduce(out, budget=61, **kw)
    again = exp1.reproduce(out, budget=60, **kw)

    def untimed(recs: list[dict]) -> list[dict]:
        return [{k: v for k, v in r.items() if not k.endswith("_s")} for r in recs]

    assert again["complete"] and untimed(again["records"]) == untimed(json.loads(json.dumps(s["records"])))
    assert again["tshc_controller_seed"] == 1 and (out / "fig4_trajectories.png").stat().st_size > 10_000
    with pytest.raises(FileExistsError, match="nothing to resume"):
        exp1.reproduce(out, budget=60, **kw)


def test_cli_rejects_bad_input(tmp_path):
    r = CliRunner().invoke(cli, ["reproduce", "exp1", "--out", str(tmp_path / "x"), "--methods", "tshc,a2c"])
    assert r.exit_code == 2 and "a2c" in r.output and "allowed are" in r.output
    r = CliRunner().invoke(cli, ["reproduce", "exp1", "--out", str(tmp_path / "x"), "--seeds", "0,-1"])
    assert r.exit_code == 2 and "--seeds" in r.output
    r = CliRunner().invoke(cli, ["reproduce", "exp1", "--out", str(tmp_path / "x"), "--budget", "0"])
    assert r.exit_code == 2


# ---- the stable-baselines3 baselines (the ``baselines`` extra; CI installs it) ------------------------------


def _sb3():
    return pytest.importorskip("tshc.baselines.sb3", reason="needs the baselines extra (pip install tshc[baselines])")


def _mlp_params(sizes):
    return sum(a * b + b for a, b in zip(sizes[:-1], sizes[1:], strict=True))


@pytest.mark.parametrize("method", ["ppo", "ddpg", "sac_her"])
def test_sb3_baseline_tiny_budget(method):
    sb3 = _sb3()
    p = exp1.build_problem()
    r = exp1.run_sb3_exp1(method, p, seed=0, budget=3)
    assert r["rollouts"] == 3 and len(r["paths"]) == 3 and len(r["solved_mask"]) == 3
    for path in r["paths"]:
        assert path.shape[1] == 2 and 2 <= path.shape[0] <= 101
        np.testing.assert_array_equal(path[0], [0.0, 0.0])
    # Table I counts every network a method keeps (targets included)
    if method == "ppo":  # actor 4-64-64-2, critic 4-64-64-1, state-independent log-std (2)
        kept = trained = _mlp_params([4, 64, 64, 2]) + _mlp_params([4, 64, 64, 1]) + 2
    elif method == "ddpg":  # actor 4-64-64-2 and critic (4+2)-64-64-1, each with a target copy
        trained = _mlp_params([4, 64, 64, 2]) + _mlp_params([6, 64, 64, 1])
        kept = 2 * trained
    else:  # SAC on the dict observation (5 + 4 + 4 = 13 inputs): actor body + mean + log-std heads, 2 Q-nets + targets
        actor = _mlp_params([13, 64, 64]) + 2 * _mlp_params([64, 2])
        q = _mlp_params([15, 64, 64, 1])
        trained, kept = actor + 2 * q + 1, actor + 4 * q + 1
    assert (r["n_params"], r["n_params_trained"]) == (kept, trained)
    assert r["n_params"] > 4610
    assert sb3.HYPERPARAMS[method] == r["config"]


@pytest.mark.parametrize("method", ["ppo", "ddpg", "sac_her"])
def test_sb3_budget_callback_stops_at_the_first_solution(method):
    _sb3()
    # a goal that every policy reaches at its first step (wide tolerances around the start)
    wide = bicycle_tolerance(eps_d=50.0, eps_psi_deg=180.0, eps_v_kmh=100.0)
    base = exp1.build_problem()
    p = Problem(
        tasks=[Task(start=(0, 0, 0, 0), goal=(1.0, 0.0, 0.0, 0.0), tolerance=wide, t_max=100)],
        network=base.network,
        features=base.features,
        model=base.model,
        vvc=base.vvc,
    )
    r = exp1.run_sb3_exp1(method, p, seed=0, budget=50)
    assert r["solved"] and r["rollouts_to_solve"] == 1 and r["rollouts"] == 1
    assert r["wall_time_to_solve_s"] is not None and r["solved_mask"] == [True]
    assert r["paths"][0].shape == (2, 2)


def test_reproduce_all_methods_tiny(tmp_path):
    _sb3()
    r = CliRunner().invoke(
        cli,
        ["reproduce", "exp1", "--out", str(tmp_path / "all"), "--budget", "2", "--seeds", "0", "--no-figures"],
    )
    assert r.exit_code == 0, r.output
    s = json.loads((tmp_path / "all" / "summary.json").read_text())
    assert [rec["method"] for rec in s["records"]] == list(exp1.METHODS)
    assert all(rec["rollouts"] == 2 for rec in s["records"])
    assert "sac_her" in r.output and "params" in r.output


def test_core_never_imports_torch_ray_onnx_or_the_compare_or_commonroad_extras():
    import subprocess
    import sys

    code = (
        "import sys, tshc, tshc.cli, tshc.engine, tshc.search.train, tshc.gym.envs, tshc.online.controller, "
        "tshc.export.c, tshc.export.commonroad, tshc.export.onnx, tshc.experiments.exp1, tshc.experiments.exp3, "
        "tshc.experiments.compare, tshc.baselines.openai_es\n"
        "from tshc.engine import evaluate\n"
        "from tshc.experiments.exp1 import build_problem\n"
        "import numpy as np\n"
        "p = build_problem(t_max=2)\n"
        "evaluate(p, np.zeros((1, p.n_params)))\n"
        "from tshc.experiments.compare import missing_extra, wilson\n"
        "wilson(3, 10)\n"
        "tshc.export.commonroad.missing_extra()\n"
        "extras = ('torch', 'stable_baselines3', 'ray', 'casadi', 'cma', 'control', 'commonroad', 'commonroad_dc', "
        "'vehiclemodels', 'onnx', 'onnxruntime')\n"
        "print(sorted(m for m in extras if m in sys.modules))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "[]"
