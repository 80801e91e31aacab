"""Task partitioning: k networks and a dispatcher; the file round-trips and re-verifies."""

from __future__ import annotations

import copy
import json
import math
import shutil
import subprocess

import numpy as np
import pytest

from tshc.export.c import export_partition_c
from tshc.online import PartitionedController, check_partition, load_any, read_partition
from tshc.problem import Problem
from tshc.problem.constraints import VVC
from tshc.problem.features import Features
from tshc.problem.networks import MLP
from tshc.problem.tasks import bicycle_tolerance, heading_grid
from tshc.search.algorithm import SigmaRule, TSHCConfig
from tshc.search.partition import (
    auto_partition,
    partition_doc,
    split_by_heading,
    train_partition,
    verify_partition,
    write_partition,
)


def _problem() -> Problem:
    # wide tolerances and short horizons: every member trains in a second
    tol = bicycle_tolerance(eps_d=2.0, eps_psi_deg=45.0, eps_v_kmh=10.0)
    return Problem(
        tasks=heading_grid(step_deg=30.0, t_max=150, tolerance=tol),
        network=MLP((5, 6, 2)),
        features=Features(name="goal_delta_steer", scale=(0.05, 0.05, math.pi, 5 / 3.6)),
        vvc=VVC("constant_margin"),
    )


CONFIG = TSHCConfig(n_restarts=2, n_iter=4, n=40, sigma=SigmaRule("random", lo=1.0, hi=50.0, per="iteration"))


@pytest.fixture(scope="module")
def trained():
    p = _problem()
    groups = split_by_heading(p, 2)
    members = train_partition(p, groups, CONFIG, seed=0)
    return p, groups, members, partition_doc(members, p, training={"k": 2})


def test_split_by_heading():
    p = _problem()  # 7 tasks: 0, 30, ..., 180 deg
    assert split_by_heading(p, 1) == [list(range(7))]
    assert split_by_heading(p, 2) == [[0, 1, 2, 3], [4, 5, 6]]
    assert split_by_heading(p, 7) == [[k] for k in range(7)]
    with pytest.raises(ValueError, match=r"k: 8 must be an integer in \[1, 7\]"):
        split_by_heading(p, 8)


def test_members_are_trained_on_their_tasks(trained):
    p, groups, members, doc = trained
    assert len(doc["members"]) == 2
    for g, m in zip(groups, doc["members"], strict=True):
        assert [tuple(t["goal"]) for t in m["tasks"]] == [p.tasks[k].goal for k in g]
        assert m["training"]["tasks"] == g
    solved = {
        g[j]
        for g, m in zip(groups, doc["members"], strict=True)
        for j, t in enumerate(m["tasks"])
        if t["result"]["solved"]
    }
    assert doc["tasks_solved"] == sorted(solved) and len(solved) >= 3  # the case exercises dispatch


def test_file_round_trips_and_reverifies(trained, tmp_path):
    _p, _g, _m, doc = trained
    path = tmp_path / "part.json"
    write_partition(path, doc)
    back = read_partition(path)
    assert back == json.loads(json.dumps(doc))
    assert verify_partition(back) == []
    assert isinstance(load_any(path), PartitionedController)
    bad = copy.deepcopy(back)
    bad["members"][1]["network"]["theta"] = [1.0]
    with pytest.raises(ValueError, match=r"members\[1\]\.network"):
        check_partition(bad)
    bad = copy.deepcopy(back)
    bad["members"][0].pop("goal_tuples")
    with pytest.raises(ValueError, match=r"members\[0\]\.goal_tuples"):
        check_partition(bad)
    tampered = copy.deepcopy(back)
    k = next(k for k, t in enumerate(tampered["members"][0]["tasks"]) if t["result"]["solved"])
    tampered["members"][0]["tasks"][k]["result"]["steps"] += 1  # a claim the weights do not make
    fails = verify_partition(tampered)
    assert fails and all(f.startswith("members[0]") for f in fails)
    with pytest.raises(ValueError, match="dispatch.rule"):
        check_partition({**back, "dispatch": {"rule": "round_robin"}})


def test_dispatch_picks_the_member_with_the_nearest_reached_goal(trained):
    _p, _g, _m, doc = trained
    pc = PartitionedController(doc)
    tuples = [(m, g) for m, member in enumerate(doc["members"]) for g in member["goal_tuples"]]
    reached = np.array([g["reached"] for _m, g in tuples])
    for _m, g in tuples:
        # independent reference: the first tuple (member order, then tuple order) of least cost
        dpsi = np.remainder(reached[:, 2] - g["reached"][2] + math.pi, 2 * math.pi) - math.pi
        cost = np.hypot(reached[:, 0] - g["reached"][0], reached[:, 1] - g["reached"][1]) + 1.0 * np.abs(dpsi)
        m_ref, g_ref = tuples[int(np.argmin(cost))]
        member_idx, goal = pc.select(g["reached"])
        assert member_idx == m_ref and goal.tolist() == g_ref["intended"]
        out = pc.drive(g["reached"][:3] + [0.0])
        assert out["member"] == m_ref and out["goal"] == g_ref["intended"]
    # mirroring: a setpoint at -psi is served by the same member, reflected
    g = doc["members"][0]["goal_tuples"][-1]
    sp = [g["reached"][0], -g["reached"][1], -g["reached"][2], 0.0]
    goal, mirror, member = pc.plan(sp)
    assert mirror is True and member == 0
    np.testing.assert_array_equal(goal, [g["intended"][0], -g["intended"][1], -g["intended"][2], g["intended"][3]])
    pc.reset([0, 0, 0, 0], mirror=False, member=member)
    a = pc.act([0, 0, 0, 0], g["intended"])
    assert a.shape == (2,)
    with pytest.raises(ValueError, match="member"):
        pc.reset([0, 0, 0, 0], member=5)


def test_auto_partition_peels_solved_subsets():
    p = _problem()
    members = auto_partition(p, CONFIG, seed=1, max_members=4)
    doc = partition_doc(members, p)
    seen: set[int] = set()
    for m in doc["members"]:
        tasks = m["training"]["tasks"]
        assert all(t["result"]["solved"] for t in m["tasks"])  # a member holds exactly what it encodes
        assert not seen & set(tasks)
        seen |= set(tasks)
    assert doc["tasks_solved"] == sorted(seen) and len(seen) >= 3
    assert verify_partition(doc) == []


@pytest.mark.skipif(shutil.which("gcc") is None, reason="gcc not installed")
def test_c_export_dispatches_like_python(trained, tmp_path):
    _p, _g, _m, doc = trained
    header = tmp_path / "part.h"
    header.write_text(export_partition_c(doc, name_prefix="pc"))
    main = tmp_path / "main.c"
    main.write_text(
        """#include <stdio.h>
#include <math.h>
#include "part.h"
int main(void) {
    double sp[4], goal[4], z[4], a[2];
    int mirror, member, k;
    pc_memory mem;
    while (scanf("%lf %lf %lf %lf", &sp[0], &sp[1], &sp[2], &sp[3]) == 4) {
        member = pc_plan(sp, PC_HEADING_WEIGHT, goal, &mirror);
        z[0] = 0; z[1] = 0; z[2] = 0; z[3] = 0;
        pc_reset(&mem, member, z, mirror);
        printf("%d %d %.17g %.17g %.17g %.17g", member, mirror, goal[0], goal[1], goal[2], goal[3]);
        for (k = 0; k < 3; ++k) { pc_step(&mem, z, goal, a); printf(" %.17g %.17g", a[0], a[1]); }
        printf("\\n");
    }
    return 0;
}
"""
    )
    exe = tmp_path / "main"
    res = subprocess.run(["gcc", "-std=c99", "-O2", "-o", str(exe), str(main), "-lm"], capture_output=True, text=True)
    assert res.returncode == 0, res.stderr
    rng = np.random.default_rng(0)
    sps = np.column_stack(
        [rng.uniform(-3, 3, 200), rng.uniform(-3, 3, 200), rng.uniform(-math.pi, math.pi, 200), np.zeros(200)]
    )
    text = "\n".join(" ".join(repr(float(v)) for v in sp) for sp in sps)
    out = subprocess.run([str(exe)], input=text, capture_output=True, text=True, check=True).stdout.splitlines()
    pc = PartitionedController(doc)
    for sp, line in zip(sps, out, strict=True):
        vals = line.split()
        goal, mirror, member = pc.plan(sp)
        assert int(vals[0]) == member and int(vals[1]) == int(mirror)
        np.testing.assert_array_equal([float(v) for v in vals[2:6]], goal)
        pc.reset([0, 0, 0, 0], mirror=mirror, member=member)
        for k in range(3):
            a = pc.act([0, 0, 0, 0], goal)
            np.testing.assert_allclose([float(vals[6 + 2 * k]), float(vals[7 + 2 * k])], a, rtol=0, atol=1e-12)


def test_cli_partitioned_exp3_verify_export_and_load(tmp_path):
    from click.testing import CliRunner

    from tshc.cli import cli
    from tshc.online import Controller

    out = tmp_path / "p"
    args = ["reproduce", "exp3", "--out", str(out), "--step-deg", "30", "--n", "40", "--t-max", "150"]
    args += ["--restarts", "1", "--iterations", "2", "--partition", "2", "--quiet"]
    res = CliRunner().invoke(cli, args)
    assert res.exit_code == 0, res.output
    s = json.loads((out / "summary.json").read_text())
    assert s["k"] == 2 and s["members"] == 2 and s["variant"] == "best" and s["verify_ok"]
    assert [r["tasks"] for r in s["per_member"]] == [4, 3]
    doc = read_partition(out / "partition.json")
    assert s["tasks_solved"] == len(doc["tasks_solved"])
    res = CliRunner().invoke(cli, ["verify", str(out / "partition.json")])
    assert res.exit_code == 0 and "2 members" in res.output, res.output
    res = CliRunner().invoke(cli, ["export", str(out / "partition.json"), "--out", str(tmp_path / "p.h")])
    assert res.exit_code == 0 and "#define TSHC_N_MEMBERS 2" in (tmp_path / "p.h").read_text()
    assert isinstance(Controller.load(out / "partition.json"), PartitionedController)
    # tshc drive dispatches a heading partition by setpoint: a solved task's reached goal is served by its member
    m, k = next(
        (m, k) for m, mem in enumerate(doc["members"]) for k, t in enumerate(mem["tasks"]) if t["result"]["solved"]
    )
    z = doc["members"][m]["tasks"][k]["result"]["final_state"]
    sp = f"{z[0]},{z[1]},{math.degrees(z[2])},{z[3] * 3.6}"
    res = CliRunner().invoke(cli, ["drive", str(out / "partition.json"), "--setpoint", sp, "--json"])
    assert res.exit_code == 0, res.output
    d = json.loads(res.output)
    assert d["member"] == m and d["task"] == k and d["solved"] and d["certified"]
    res = CliRunner().invoke(cli, ["drive", str(out / "partition.json"), "--setpoint", sp])
    assert res.exit_code == 0 and f"served by members[{m}].tasks[{k}]" in res.output, res.output
    res = CliRunner().invoke(cli, ["drive", str(out / "partition.json"), "--setpoint", "50,50,10"])
    assert res.exit_code == 2 and "--setpoint" in res.output and "--no-strict" in res.output, res.output
    # a refused rerun keeps the file; a bad --partition names the option
    before = (out / "partition.json").read_bytes()
    res = CliRunner().invoke(cli, args[:-1])
    assert res.exit_code == 2 and (out / "partition.json").read_bytes() == before
    res = CliRunner().invoke(cli, [*args[:-3], "--partition", "two", "--overwrite"])
    assert res.exit_code == 2 and "--partition" in res.output
    # tampered claim: verify exits 1 and names the member
    doc["members"][1]["tasks"][0]["result"]["steps"] += 1
    (tmp_path / "bad.json").write_text(json.dumps(doc))
    res = CliRunner().invoke(cli, ["verify", str(tmp_path / "bad.json")])
    assert res.exit_code == 1 and "members[1]" in res.output


def test_repair_members_take_only_the_leftovers(tmp_path):
    from tshc.experiments import exp3

    kw = {"tasks_step": 30.0, "n": 40, "n_restarts": 1, "n_iter": 2, "t_max": 150, "quiet": True}
    plain = exp3.reproduce_partitioned(tmp_path / "a", 2, **kw)
    fixed = exp3.reproduce_partitioned(tmp_path / "b", 2, repair=3, **kw)
    assert plain["repair"] == 0 and fixed["repair"] == 3 and fixed["verify_ok"]
    doc = read_partition(tmp_path / "b" / "partition.json")
    first = [m["training"]["tasks"] for m in doc["members"][:2]]
    assert first == split_by_heading(exp3.build_problem(step_deg=30.0, t_max=150), 2)  # the ranges come first
    solved_first = {
        k
        for tasks, m in zip(first, doc["members"][:2], strict=True)
        for k, t in zip(tasks, m["tasks"], strict=True)
        if t["result"]["solved"]
    }
    assert plain["tasks_solved"] == len(solved_first)  # same seeds: the same two range members
    for m in doc["members"][2:]:  # repair members: only tasks no range encoded, all of them solved
        assert not set(m["training"]["tasks"]) & solved_first
        assert all(t["result"]["solved"] for t in m["tasks"])
    assert fixed["tasks_solved"] == len(doc["tasks_solved"]) >= plain["tasks_solved"]
    assert len(doc["members"]) <= 2 + 3


def test_auto_partition_on_a_subset_with_seed_offset():
    p = _problem()
    members = auto_partition(p, CONFIG, seed=1, max_members=3, task_indices=[0, 1, 2, 3], first_seed_offset=2)
    assert members, "the wide-tolerance case encodes something"
    seen: set[int] = set()
    for m, mem in enumerate(members):
        doc = mem["doc"]
        assert doc["training"]["seed"] == 1 + 2 + m
        tasks = set(doc["training"]["tasks"])
        assert tasks <= {0, 1, 2, 3} and not tasks & seen
        assert all(t["result"]["solved"] for t in doc["tasks"])
        seen |= tasks
    assert verify_partition(partition_doc(members, p)) == []


def test_owners_by_certificate_by_hand():
    """Six bay start poses (x 5.5 / 7.5 m, headings -4 / 0 / 4 deg: tasks 0-1, 2-3, 4-5). A pose stays with the
    member trained on it when that member solves it or nobody does, else goes to the solver trained nearest."""
    from tshc.problem.parking import scenario_problem
    from tshc.search.partition import owners_by_certificate

    p = scenario_problem("bay", nx=2, ny=1)
    assert [t.start[0] for t in p.tasks] == [5.5, 7.5] * 3
    T, F = True, False
    solved = np.array([[T, F, F, F, F, T], [F, T, T, F, F, F]])
    assert owners_by_certificate(p, [[0, 2, 4], [1, 3, 5]], solved) == [[0, 4, 5], [1, 2, 3]]
    # task 2 (5.5 m, 0 deg) fails in member 1 and is solved by members 0 and 2. Member 0 was trained on (7.5 m,
    # -4 deg), 2.0 m away; member 2 on (5.5 m, -4 deg), 4 deg = 0.07 m away: member 2 gets it
    solved = np.array([[F, T, T, F, F, F], [F, F, F, F, F, F], [T, F, T, F, F, F]])
    assert owners_by_certificate(p, [[1], [2], [0, 3, 4, 5]], solved) == [[1], [], [0, 2, 3, 4, 5]]
    # equally near solvers (4 deg either side): the lower member index
    solved = np.array([[T, F, T, F, F, F], [F, F, F, F, F, F], [F, F, T, F, F, F]])
    assert owners_by_certificate(p, [[0, 1], [2], [3, 4, 5]], solved) == [[0, 1, 2], [], [3, 4, 5]]
    with pytest.raises(ValueError, match=r"solved: shape \(2, 6\)"):
        owners_by_certificate(p, [[0, 1, 2], [3, 4, 5], []], np.zeros((2, 6), bool))
    with pytest.raises(ValueError, match="task 2 is in groups 0 and 1"):
        owners_by_certificate(p, [[0, 1, 2], [2, 3, 4, 5]], np.zeros((2, 6), bool))
    with pytest.raises(ValueError, match=r"tasks \[5\] are in no group"):
        owners_by_certificate(p, [[0, 1, 2], [3, 4]], np.zeros((2, 6), bool))
