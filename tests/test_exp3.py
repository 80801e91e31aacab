"""Experiment 3 pieces: path-length lower bound, path ratios, goal tuples, control mirroring, interpolation, the
trajectory recorder and ``reproduce exp3`` end to end."""

from __future__ import annotations

import copy
import json
import math

import numpy as np
import pytest
from click.testing import CliRunner
from oracles.bicycle import mirror_state

from tshc.cli import cli
from tshc.engine import evaluate, trajectories
from tshc.experiments import exp3
from tshc.files.controller_file import controller_dict, read_controller, verify
from tshc.online.controller import Controller
from tshc.plants.bicycle import BicycleParams
from tshc.problem.tasks import DEG

# ---------------------------------------------------------------------------------------------- lower bound


def test_lower_bound_is_r_min_times_heading_and_matches_reeds_shepp(reeds_shepp_exp3):
    params = BicycleParams()
    r_min = 3.5 / math.tan(35 * DEG)  # wheelbase / tan(delta_max), by hand
    assert r_min == pytest.approx(4.99852, abs=1e-5)
    assert exp3.heading_lower_bound(math.pi, params) == pytest.approx(r_min * math.pi, rel=1e-15)
    assert exp3.heading_lower_bound(math.pi, params) == pytest.approx(15.70, abs=0.01)  # the 180 deg bound, 15.7 m
    assert len(reeds_shepp_exp3) == 181
    for deg, length in reeds_shepp_exp3:
        assert exp3.heading_lower_bound(deg * DEG, params) == pytest.approx(length, abs=6e-5)  # csv has 4 decimals
        assert exp3.heading_lower_bound(-deg * DEG, params) == exp3.heading_lower_bound(deg * DEG, params)


def test_path_ratios_by_hand():
    prob = exp3.build_problem(psi_goal_deg=[0.0, 90.0, 180.0], t_max=10)
    r_min = prob.model.r_min
    length = np.array([0.5, 2.0 * r_min * math.pi / 2, 30.0])
    solved = np.array([True, True, False])
    out = exp3.path_ratios(prob, length, solved)
    rows = out["per_task"]
    assert [r["psi_goal_deg"] for r in rows] == [0.0, 90.0, 180.0]
    assert rows[0]["ratio"] is None  # lower bound 0
    assert rows[1]["ratio"] == pytest.approx(2.0, rel=1e-12)
    assert rows[2]["ratio"] is None and rows[2]["path_m"] == 30.0  # unsolved: no ratio
    assert out["total_path_m"] == pytest.approx(0.5 + r_min * math.pi, rel=1e-12)  # solved tasks only
    assert out["total_lower_bound_m"] == pytest.approx(r_min * math.pi / 2, rel=1e-12)
    assert out["total_ratio"] == pytest.approx((0.5 + r_min * math.pi) / (r_min * math.pi / 2), rel=1e-12)


# ---------------------------------------------------------------------------------------------- recorder


def test_trajectories_match_the_engine_bitwise():
    prob = exp3.build_problem(step_deg=45.0, t_max=400)
    thetas = np.random.default_rng(3).normal(0.0, 30.0, (1, prob.n_params))
    res = evaluate(prob, thetas, "numba")
    for k, tr in enumerate(trajectories(prob, thetas[0])):
        assert tr["steps"] == res.steps[0, k] and tr["solved"] == res.solved[0, k]
        assert tr["states"].shape == (tr["steps"] + 1, 4) and tr["controls"].shape == (tr["steps"], 2)
        assert np.array_equal(tr["states"][0], prob.tasks[k].start)
        assert np.array_equal(tr["states"][-1], res.final_state[0, k])
        assert tr["path_length"] == res.path[0, k]
        seg = np.hypot(np.diff(tr["states"][:, 0]), np.diff(tr["states"][:, 1]))
        assert -seg.sum() == pytest.approx(tr["path_length"], rel=1e-12, abs=1e-12)
        assert np.all(np.abs(tr["controls"][:, 0]) <= 5 / 3.6 + 1e-12)  # constant-margin VVC around v_goal = 0


# ---------------------------------------------------------------------------------------------- goal tuples


def _controller_with_tuples(tuples: list[dict]) -> Controller:
    prob = exp3.build_problem(psi_goal_deg=[t["intended"][2] / DEG for t in tuples], t_max=10)
    return Controller(prob, np.zeros(prob.n_params), tuples)


def test_for_setpoint_picks_the_nearest_reached_goal():
    tuples = [
        {"task": 0, "intended": [0.0, 0.0, 0.0, 0.0], "reached": [0.1, 0.0, 0.005, 0.0]},
        {"task": 1, "intended": [0.0, 0.0, 90 * DEG, 0.0], "reached": [0.0, 0.2, 89.5 * DEG, 0.0]},
        {"task": 2, "intended": [0.0, 0.0, 180 * DEG, 0.0], "reached": [-0.1, 0.1, 179.2 * DEG, 0.0]},
    ]
    c = _controller_with_tuples(tuples)
    # cost = sqrt((e_d / 0.25 m)^2 + (e_psi / 1 deg)^2 + (e_v / 5 km/h)^2), by hand for each setpoint
    assert c.for_setpoint([0, 0, 40 * DEG, 0]).tolist() == tuples[0]["intended"]  # 39.7 vs 49.5
    assert c.for_setpoint([0, 0, 50 * DEG, 0]).tolist() == tuples[1]["intended"]  # 49.7 vs 39.5
    assert c.for_setpoint([0, 0, -179 * DEG, 0]).tolist() == tuples[2]["intended"]  # wraps: 1.8 deg away
    assert c.for_setpoint([3.0, 0.0, 0.0, 0.0]).tolist() == tuples[0]["intended"]  # 11.6 vs 90.3
    bare = Controller(exp3.build_problem(psi_goal_deg=[0.0], t_max=10), np.zeros(66))
    with pytest.raises(ValueError, match="goal_tuples"):
        bare.for_setpoint([0, 0, 0, 0])


def test_plan_weighs_errors_by_the_tolerances():
    """1 m off in position is 4 tolerances, 10 deg off in heading 10: the metres + radians sum picked the wrong one."""
    tuples = [
        {"task": 0, "intended": [0.0, 0.0, 0.0, 0.0], "reached": [0.0, 0.0, 0.0, 0.0]},
        {"task": 1, "intended": [0.0, 0.0, 10 * DEG, 0.0], "reached": [1.0, 0.0, 10 * DEG, 0.0]},
    ]
    c = _controller_with_tuples(tuples)
    sp = [1.0, 0.0, 0.0, 0.0]
    p = c.plan(sp)
    assert p.task == 0 and not p.certified and p.error == {"distance": 1.0, "heading": 0.0, "speed": 0.0}
    assert p.normalised == pytest.approx(4.0, rel=1e-12)
    assert c.plan(sp, heading_weight=1.0).task == 1  # 1 m + 0 vs 0 m + 0.17 rad: the dispatcher's metric
    assert c.plan(sp, weights=(1.0, 1.0, 0.0)).task == 1  # the caller's weights: per m, per rad, per m/s
    with pytest.raises(ValueError, match="weights"):
        c.plan(sp, weights=(1.0, -1.0, 0.0))
    # a certifying tuple wins over a nearer (normalised L2) one that is outside the tolerances
    tuples = [
        {"task": 0, "intended": [0.0, 0.0, 0.0, 0.0], "reached": [0.24, 0.0, 0.0, 0.0]},
        {"task": 1, "intended": [0.0, 0.0, 2 * DEG, 0.0], "reached": [0.0, 0.0, 2 * DEG, 0.0]},
    ]
    c = _controller_with_tuples(tuples)
    p = c.plan([0.0, 0.0, 0.9 * DEG, 0.0])  # L2: task 0 sqrt(0.96^2 + 0.9^2) = 1.32, task 1: 1.1
    assert p.task == 0 and p.certified and p.normalised == pytest.approx(0.96, rel=1e-12)


def test_plan_mirrors_setpoints_beyond_180_degrees():
    tuples = [
        {"task": 0, "intended": [0.0, 0.0, 0.0, 0.0], "reached": [0.0, 0.0, 0.0, 0.0]},
        {"task": 1, "intended": [0.0, 0.0, 150 * DEG, 0.0], "reached": [0.05, -0.1, 150.4 * DEG, 0.0]},
    ]
    c = _controller_with_tuples(tuples)
    p = c.plan([0, 0, 150 * DEG, 0])
    assert not p.mirror and p.goal.tolist() == tuples[1]["intended"] and p.task == 1
    p = c.plan([0, 0, 210 * DEG, 0])  # = -150 deg: the reflection of 150 deg
    assert p.mirror and p.goal.tolist() == [0.0, -0.0, -150 * DEG, 0.0]
    assert p.reached.tolist() == [0.05, 0.1, -150.4 * DEG, 0.0]  # the reached goal, real frame
    assert p.error["heading"] == pytest.approx(0.4 * DEG, rel=1e-9) and p.certified  # 0.4 deg, 0.11 m off
    assert not c.plan([0, 0, 180 * DEG, 0]).mirror  # 180 deg itself is served unmirrored
    assert mirror_state([1.0, 2.0, 0.5, -1.0]) == [1.0, -2.0, -0.5, -1.0]


def test_mirrored_episode_is_the_reflection_of_the_original():
    prob = exp3.build_problem(psi_goal_deg=[30.0, 120.0, 170.0], t_max=600)
    theta = np.random.default_rng(5).normal(0.0, 3.0, prob.n_params)
    c = Controller(prob, theta)
    for k in range(prob.n_tasks):
        a, b = c.simulate(k), c.simulate(k, mirror=True)
        assert a["steps"] == b["steps"] and a["solved"] == b["solved"]
        ref = np.array([mirror_state(z) for z in a["states"]])
        assert np.max(np.abs(ref - b["states"])) <= 1e-12
        assert np.max(np.abs(a["controls"][:, 0] - b["controls"][:, 0])) <= 1e-12
        assert np.max(np.abs(a["controls"][:, 1] + b["controls"][:, 1])) <= 1e-12  # steering negated
        assert a["path_length"] == pytest.approx(b["path_length"], abs=1e-12)


# ---------------------------------------------------------------------------------------------- trained fixture


@pytest.fixture(scope="module")
def trained(turns_doc) -> Controller:
    """The session's controller of turns by 0, 30, 60 and 90 deg (conftest.turns_doc), verified."""
    doc = copy.deepcopy(turns_doc)
    assert verify(doc) == []
    return Controller.from_dict(doc)


@pytest.mark.parametrize("step", [5, pytest.param(1, marks=pytest.mark.slow)])
def test_drive_headings_all_round(trained, step: int):
    """Setpoints every ``step`` deg (every 5 deg by default: the trained headings, their mirror images and the
    headings between them; every degree in the slow set)."""
    c = trained
    reached = {g["task"]: g["reached"] for g in c.goal_tuples}
    assert sorted(reached) == [0, 1, 2, 3]
    drives = {}
    for h in range(0, 360, step):
        z = [0.0, 0.0, h * DEG, 0.0]
        d = c.drive(z)
        drives[h] = d
        assert d["mirror"] == (180 < h < 360)
        assert d["goal_reached"], f"setpoint {h} deg: the intended goal was not reached"
        # the goal tuple chosen: certified first, then the smallest tolerance-normalised distance (brute force
        # over the tuples, in the served frame; tolerances 0.25 m, 1 deg, 5 km/h)
        served = mirror_state(z) if d["mirror"] else z
        costs = {}
        for k, r in reached.items():
            e = (
                math.hypot(r[0] - served[0], r[1] - served[1]) / 0.25,
                abs(math.remainder(float(r[2]) - served[2], 2 * math.pi)) / DEG,
                abs(r[3] - served[3]) / (5 / 3.6),
            )
            costs[k] = (max(e) > 1, math.sqrt(sum(x * x for x in e)))
        assert d["task"] == min(costs, key=lambda k: (costs[k], k))
        # results against the requested setpoint: solved iff the reached goal certifies it
        assert d["solved"] == d["certified"] == (not costs[d["task"]][0])
        off = min(abs(math.remainder((h - t) * DEG, 2 * math.pi)) for t in (0, 30, 60, 90, -30, -60, -90)) / DEG
        if off == 0:
            assert d["solved"], h  # a trained heading (or its mirror image)
        elif off >= 2:
            assert not d["solved"] and d["error"]["heading"] > 1 * DEG, h  # reported against the request
        assert d["substituted"] == (h not in (0, 30, 60, 90, 270, 300, 330))  # 330 deg is served as -30 deg
        want_e = abs(math.remainder(d["final_state"][2] - h * DEG, 2 * math.pi))
        assert d["error"]["heading"] == pytest.approx(want_e, abs=1e-12)
        # the car ends where the chosen task's certificate says, reflected when mirrored
        want = mirror_state(reached[d["task"]]) if d["mirror"] else reached[d["task"]]
        assert np.allclose(d["final_state"], want, atol=1e-9)
        # it ends within tolerance of the intended goal it was given
        assert math.hypot(d["final_state"][0], d["final_state"][1]) <= 0.25
        assert abs(math.remainder(d["final_state"][2] - d["goal"][2], 2 * math.pi)) <= 1 * DEG
    for h in range(step, 180, step):
        a, b = drives[h], drives[360 - h]
        if b["mirror"]:
            ref = np.array([mirror_state(s) for s in a["states"]])
            assert ref.shape == b["states"].shape and np.max(np.abs(ref - b["states"])) <= 1e-12


def test_interpolation_evaluates_untrained_offsets(trained):
    prob = trained.problem
    out = exp3.interpolation(prob, trained.theta, offset_deg=0.5)
    assert out["grid_step_deg"] == 30.0 and out["n_setpoints"] == 4
    heads = [0.5, 30.5, 60.5, 90.5]
    probe = exp3.build_problem(psi_goal_deg=heads, t_max=prob.tasks.t_max, scale=prob.features.scale)
    res = evaluate(probe, trained.theta[None], "python")  # the independent libm reference
    assert out["n_reached"] == int(res.solved.sum())
    assert out["fraction"] == out["n_reached"] / 4
    assert out["unreached_deg"] == [h for h, s in zip(heads, res.solved[0], strict=True) if not s]


# ---------------------------------------------------------------------------------------------- end to end


def test_reproduce_exp3_small_writes_everything(tmp_path):
    out = tmp_path / "run"
    s = exp3.reproduce(out, seed=1, n=40, tasks_step=45.0, n_restarts=2, n_iter=2, t_max=1500, quiet=True)
    for f in ("controller.json", "log.jsonl", "summary.json", *s["figures"].values()):
        assert (out / f).is_file(), f
    assert set(s["figures"]) == {"trajectories", "hardest", "forward_reverse", "learning_curve"}
    doc = read_controller(out / "controller.json")
    assert verify(doc) == [] and s["verify_ok"]
    assert len(doc["tasks"]) == 5 and [t["goal"][2] for t in doc["tasks"]] == [k * 45 * DEG for k in range(5)]
    assert s["tasks_solved"] == sum(t["result"]["solved"] for t in doc["tasks"])
    assert len(doc["goal_tuples"]) == s["tasks_solved"]
    rows = [json.loads(line) for line in (out / "log.jsonl").read_text().splitlines()]
    assert len(rows) == s["iterations"] == 4
    assert [(r["restart"], r["iteration"]) for r in rows] == [(0, 0), (0, 1), (1, 0), (1, 1)]
    assert all(10.0 <= r["sigma"] <= 1000.0 for r in rows)  # U[10, 1000] per iteration
    assert s["max_tasks_any_iteration"] == max(r["n_tasks_star"] for r in rows) >= s["tasks_solved_search"]
    for key in ("n_tasks_star", "best_path_m", "best_ret", "wall_time_s"):
        assert key in rows[0]
    summary = json.loads((out / "summary.json").read_text())
    assert summary["n_tasks"] == 5 and summary["early_break"] is False  # refinement is the default
    assert summary["selection"] == "return" and summary["elitism"] is False  # the paper's TSHC by default
    assert summary["interpolation"]["n_setpoints"] == 4  # 0.5, 45.5, 90.5, 135.5 (180.5 is outside)
    assert len(summary["path_per_task"]) == 5
    libm = summary["libm_agreement"]
    assert 0 <= libm["tasks_identical"] <= 5 and libm["tasks_solved_libm"] <= 5
    with pytest.raises(FileExistsError):
        exp3.reproduce(out, n=2, tasks_step=90.0, n_restarts=1, n_iter=1, quiet=True)
    res = CliRunner().invoke(cli, ["reproduce", "exp3", "--out", str(out), "--step-deg", "90"])
    assert res.exit_code == 2 and "already exists" in res.output
    res = CliRunner().invoke(cli, ["reproduce", "exp3", "--out", str(tmp_path / "x"), "--t-max", "5000"])
    assert res.exit_code == 2 and "t-max" in res.output


@pytest.mark.slow
def test_reproduce_exp3_ten_degree_grid(tmp_path):
    """``reproduce exp3 --step-deg 10`` with the paper's budget (10 restarts x 20 iterations), 19 tasks."""
    res = CliRunner().invoke(cli, ["reproduce", "exp3", "--out", str(tmp_path), "--step-deg", "10", "--quiet"])
    assert res.exit_code == 0, res.output
    s = json.loads((tmp_path / "summary.json").read_text())
    assert s["n_tasks"] == 19 and s["verify_ok"]
    doc = read_controller(tmp_path / "controller.json")
    assert verify(doc) == []
    c = Controller.from_dict(doc)
    for k, t in enumerate(doc["tasks"]):  # the online controller re-drives the certified tasks
        if t["result"]["solved"]:
            sim = c.simulate(k)
            assert sim["solved"] and sim["steps"] == t["result"]["steps"]
    assert s["tasks_solved"] >= 15


def test_cli_verify_and_export(trained, tmp_path):
    doc = controller_dict(trained.problem, trained.theta)
    good = tmp_path / "c.json"
    good.write_text(json.dumps(doc))
    res = CliRunner().invoke(cli, ["verify", str(good)])
    assert res.exit_code == 0 and "ok, 4 tasks" in res.output
    bad = json.loads(json.dumps(doc))
    bad["network"]["theta"][0] *= -1.0  # tampered weights: the first hidden unit reacts the other way round
    bad["network"]["theta"][1] *= -1.0
    bad["network"].pop("params", None)
    (tmp_path / "bad.json").write_text(json.dumps(bad))
    res = CliRunner().invoke(cli, ["verify", str(tmp_path / "bad.json")])
    assert res.exit_code == 1 and "FAIL tasks[" in res.output
    tol = json.loads(json.dumps(doc))
    tol["tasks"][2]["tolerance"]["heading"] = 1e-9  # a tampered tolerance: the claimed solve no longer holds
    (tmp_path / "tol.json").write_text(json.dumps(tol))
    res = CliRunner().invoke(cli, ["verify", str(tmp_path / "tol.json")])
    assert res.exit_code == 1 and "tasks[2]" in res.output
    (tmp_path / "junk.json").write_text('{"format": "tshc-controller/9"}')
    res = CliRunner().invoke(cli, ["verify", str(tmp_path / "junk.json")])
    assert res.exit_code == 2
    h = tmp_path / "controller.h"
    res = CliRunner().invoke(cli, ["export", str(good), "--format", "c", "--out", str(h)])
    assert res.exit_code == 0 and "tshc_act" in h.read_text()
    theta2 = trained.theta.copy()
    theta2[0] += 0.5
    (tmp_path / "other.json").write_text(json.dumps(controller_dict(trained.problem, theta2)))  # another controller
    res = CliRunner().invoke(cli, ["export", str(tmp_path / "other.json"), "--out", str(h)])
    assert res.exit_code == 2  # a different existing header is not overwritten without --overwrite
    res = CliRunner().invoke(cli, ["export", str(tmp_path / "other.json"), "--out", str(h), "--overwrite"])
    assert res.exit_code == 0


def test_trajectories_record_the_cartpole_force():
    from tshc.engine.reference import rollout
    from tshc.plants.cartpole import CartPoleParams, swing_up
    from tshc.problem import Problem
    from tshc.problem.features import Features
    from tshc.problem.networks import MLP

    prob = Problem(
        tasks=[swing_up(t_max=60, t_goal=10)],
        network=MLP((5, 8, 1)),
        features=Features(name="cartpole_sincos"),
        model=CartPoleParams(),
        model_name="cartpole",
    )
    theta = np.random.default_rng(2).normal(0.0, 0.3, prob.n_params)  # smooth: libm and kernel agree closely
    tr = trajectories(prob, theta)[0]
    ref = rollout(prob, theta, 0, record=True)
    assert tr["steps"] == ref["steps"]
    assert np.allclose(tr["controls"][:, 0], ref["controls"][:, 0], rtol=0, atol=1e-9)
    assert tr["controls"].shape == (tr["steps"], 1)  # one applied control per channel: the force
    assert np.all(np.abs(tr["controls"][:, 0]) <= 10.0)


def test_act_with_a_setpoint_equals_drive(trained):
    """``act_setpoint`` (goal tuples + mirroring inside the step) reproduces ``drive`` for a mirrored setpoint, and
    a setpoint change mid-episode keeps the applied steering continuous across the mirror switch."""
    from oracles.bicycle import apply_controls

    c = trained
    sp = [0.0, 0.0, 320 * DEG, 0.0]  # -40 deg: mirrored, nearest tuple 30 deg
    d = c.drive(sp)
    z = (0.0, 0.0, 0.0, 0.0)
    c.reset(z)
    states = [z]
    for _ in range(d["steps"]):
        v, delta = c.act_setpoint(z, sp)
        z, _ = apply_controls(z, float(v), float(delta), c.problem.model)
        states.append(z)
    assert c.mirror and np.max(np.abs(np.array(states) - d["states"])) <= 1e-12
    # switch to an unmirrored setpoint: the memory moves frames, the steering rate limit still holds
    before = c.u_prev[1]  # the steering memory (network frame)
    v, delta = c.act_setpoint(z, [0.0, 0.0, 40 * DEG, 0.0])
    assert not c.mirror
    assert abs(delta - (-before)) <= c.problem.model.ddelta_max * c.ts + 1e-12  # real-frame steering was -before


def test_controller_is_exported_at_the_top_level(tmp_path, trained):
    import tshc

    path = tmp_path / "c.json"
    path.write_text(json.dumps(controller_dict(trained.problem, trained.theta)))
    c = tshc.Controller.load(path)
    assert isinstance(c, Controller) and c.drive([0.0, 0.0, 30 * DEG, 0.0])["solved"]


def test_cli_refuses_a_theta_of_the_wrong_length(trained, tmp_path):
    doc = controller_dict(trained.problem, trained.theta)
    doc["network"]["theta"] = doc["network"]["theta"][:-1]
    doc["network"].pop("params", None)
    p = tmp_path / "short.json"
    p.write_text(json.dumps(doc))
    for args in (["verify", str(p)], ["export", str(p), "--out", str(tmp_path / "c.h")]):
        res = CliRunner().invoke(cli, args)
        assert res.exit_code == 2 and "theta" in res.output, (args, res.output)
    assert not (tmp_path / "c.h").exists()


def test_cli_exp3_variant_flags_reach_the_run(tmp_path):
    out = tmp_path / "v"
    args = ["reproduce", "exp3", "--out", str(out), "--step-deg", "90", "--n", "4", "--t-max", "50"]
    res = CliRunner().invoke(cli, [*args, "--selection", "tasks", "--elitism", "--no-figures", "--quiet"])
    assert res.exit_code == 0, res.output
    s = json.loads((out / "summary.json").read_text())
    assert s["selection"] == "tasks" and s["elitism"] is True
    doc = read_controller(out / "controller.json")
    assert doc["training"]["config"]["tshc"]["selection"] == "tasks" and doc["training"]["config"]["tshc"]["elitism"]
    assert s["variant"] == "tasks-elitism"  # the flags name a known variant


def test_cli_exp3_named_variant(tmp_path):
    from tshc.experiments import exp3

    out = tmp_path / "best"
    args = ["reproduce", "exp3", "--out", str(out), "--step-deg", "90", "--n", "4", "--t-max", "50", "--no-figures"]
    res = CliRunner().invoke(cli, [*args, "--variant", "best", "--quiet"])
    assert res.exit_code == 0, res.output
    s = json.loads((out / "summary.json").read_text())
    assert s["variant"] == "best" and (s["selection"], s["elitism"], s["prune"]) == ("tasks", False, True)
    assert exp3.VARIANTS["best"] == {"selection": s["selection"], "elitism": s["elitism"], "prune": s["prune"]}
    assert s["pruning"]["candidates"] == 4 * s["iterations"]
    res = CliRunner().invoke(cli, [*args, "--overwrite", "--variant", "paper", "--quiet"])
    s = json.loads((out / "summary.json").read_text())
    assert res.exit_code == 0 and s["variant"] == "paper" and (s["selection"], s["elitism"]) == ("return", False)
    assert s["prune"] is False and s["pruning"] is None
    res = CliRunner().invoke(cli, [*args, "--overwrite", "--variant", "paper", "--elitism"])
    assert res.exit_code == 2 and "not both" in res.output
    res = CliRunner().invoke(cli, [*args, "--overwrite", "--variant", "greedy"])
    assert res.exit_code == 2 and "greedy" in res.output
    with pytest.raises(ValueError, match="variant: 'greedy' is not one of paper"):
        exp3.variant_options("greedy")
