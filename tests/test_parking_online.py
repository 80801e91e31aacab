"""Online use of parking controllers (docs/usage.md, "Online use of parking controllers"): the closed loop with
obstacles crashes where the reference rollout does and reports the certificate's clearance, a start pose off the
training grid is driven through the nearest training start pose, and partitions by start pose dispatch to the
member owning the nearest start pose, in Python and in compiled C."""

from __future__ import annotations

import copy
import dataclasses
import json
import math
import shutil
import subprocess

import numpy as np
import pytest

from tshc.engine import clearances
from tshc.engine import reference as ref
from tshc.experiments import exp6
from tshc.export.c import export_partition_c
from tshc.files.controller_file import controller_dict, write_controller
from tshc.online import Controller, PartitionedController, check_partition, nearest_start, start_distance
from tshc.problem import Problem, parking
from tshc.problem.constraints import KMH, VVC
from tshc.problem.features import Features
from tshc.problem.geometry import box, pack_obstacles, trajectory_clearance
from tshc.problem.networks import MLP
from tshc.problem.tasks import DEG, Task, TaskSet, bicycle_tolerance
from tshc.search.partition import partition_doc, split_by_start, sub_problem, write_partition

GCC = shutil.which("gcc")


@pytest.fixture(scope="module")
def bay():
    """Reverse bay parking, 2 x 1 x 3 start poses, 300 steps, in a scene fixed here (bay + 0.9 m, |v| <= 10 km/h,
    start poses beside the bay at x = 0.5 and 2.5 m, y = 3.25 m), so that the random thetas below keep the
    behaviour their docstrings state whatever the experiment's defaults."""
    p = parking.park_params(v_min=-10.0 * KMH, v_max=10.0 * KMH)
    sc = dataclasses.replace(parking.scene("bay", p, 0.9), x_range=(0.5, 2.5))
    base = exp6.build_problem("bay", nx=2, ny=1, t_max=300)
    return dataclasses.replace(base, tasks=parking.scenario_tasks(sc, nx=2, ny=1, t_max=300), model=p)


@pytest.fixture(scope="module")
def theta_crash(bay) -> np.ndarray:
    """Drives every start pose of ``bay`` into an obstacle (22 to 40 steps)."""
    return np.random.default_rng(1).normal(0.0, 1.0, bay.n_params)


@pytest.fixture(scope="module")
def theta_wander(bay) -> np.ndarray:
    """Drives 82 to 91 steps without touching anything, then leaves the workspace."""
    return np.random.default_rng(0).normal(0.0, 0.05, bay.n_params)


# ------------------------------------------------------------------------------------------ closed loop
def test_a_drive_into_an_obstacle_crashes_at_the_rollout_step(bay, theta_crash) -> None:
    ctl = Controller(bay, theta_crash)
    for k, task in enumerate(bay.tasks):
        r = ref.rollout(bay, theta_crash, k, record=True)
        obst = ref.obstacle_context(bay, k)
        assert not r["solved"] and r["ret"] == -math.inf and 20 <= r["steps"] <= 45
        assert ref.hits_obstacle(obst, r["states"][-2], r["states"][-1])  # the rollout's crash is a collision
        for d in (ctl.simulate(k), ctl.drive_from(task.start)):
            assert d["crashed"] and d["collision"] and not d["solved"]
            assert d["steps"] == r["steps"]
            np.testing.assert_array_equal(d["states"], r["states"])
            assert d["min_clearance"] == 0.0
        f = ctl.drive_from(task.start)
        assert f["task"] == k and f["start_distance"] == 0.0 and not f["parked"]
        # the same run without obstacles goes on past that step
        free = ctl.drive_from(task.start, obstacles=[])
        assert not free["collision"] and free["min_clearance"] is None and free["steps"] > r["steps"]
        np.testing.assert_array_equal(free["states"][: r["steps"] + 1], r["states"])


def test_obstacles_passed_explicitly_replace_the_tasks(bay, theta_wander) -> None:
    ctl = Controller(bay, theta_wander)
    x, y = bay.tasks[0].start[:2]
    # a wall 1 m behind the rear bumper: the car reverses into it, long before it leaves the workspace
    rear = bay.model.body_rear
    wall = box(x - rear - 1.2, x - rear - 1.0, y - 5.0, y + 5.0, "wall")
    d = ctl.drive_from(bay.tasks[0].start, obstacles=[wall])
    r = ref.rollout(bay, theta_wander, 0, record=True)
    assert d["crashed"] and d["collision"] and d["min_clearance"] == 0.0 and 10 < d["steps"] < r["steps"]
    np.testing.assert_array_equal(d["states"], r["states"][: d["steps"] + 1])  # the same run up to the crash
    before = trajectory_clearance(d["states"][:-1, :3], 0, pack_obstacles([[wall]]), _body(bay))
    assert 0.0 < before < 0.2  # the last pose before the crash was near the wall
    # an obstacle under the car (file form): the start is refused, as training refuses it (semantics §10)
    ring = [[x - 0.5, y - 0.5], [x + 0.5, y - 0.5], [x + 0.5, y + 0.5], [x - 0.5, y + 0.5], [x - 0.5, y - 0.5]]
    with pytest.raises(ValueError, match=r"^start: the footprint at the start pose .* touches obstacles\[0\] \(box\)"):
        ctl.drive_from(bay.tasks[0].start, obstacles=[{"name": "box", "polygon": ring}])
    with pytest.raises(ValueError, match=r"obstacles\[0\]"):
        ctl.drive_from(bay.tasks[0].start, obstacles=[{"polygon": [[0, 0], [1, 0]]}])


def _body(problem: Problem) -> np.ndarray:
    from tshc.problem.geometry import body_array

    return body_array(problem.model)


def test_the_clearance_reported_is_the_certificates(bay, theta_wander) -> None:
    doc = controller_dict(bay, theta_wander)
    engine = clearances(bay, theta_wander)
    ctl = Controller.from_dict(doc)
    packed = pack_obstacles([bay.tasks[0].obstacles])
    for k, task in enumerate(bay.tasks):
        res = doc["tasks"][k]["result"]
        d = ctl.simulate(k)
        assert not d["collision"] and d["steps"] == res["steps"] and d["solved"] == res["solved"]
        assert 0.5 < d["min_clearance"] < 3.0
        # the kernel's trajectory and the plain-Python one agree to the last bit or two
        assert d["min_clearance"] == pytest.approx(res["clearance"], rel=1e-12, abs=1e-12)
        assert d["min_clearance"] == pytest.approx(engine[k], rel=1e-12, abs=1e-12)
        r = ref.rollout(bay, theta_wander, k, record=True)
        assert d["min_clearance"] == trajectory_clearance(r["states"][:, :3], 0, packed, _body(bay))
        assert ctl.drive_from(task.start)["min_clearance"] == d["min_clearance"]
        # mirrored: the reflected run among the reflected obstacles
        m = ctl.simulate(k, mirror=True)
        assert m["steps"] == d["steps"] and m["min_clearance"] == pytest.approx(d["min_clearance"], abs=1e-12)


def test_an_off_grid_start_pose_drives_through_the_nearest_training_start(bay, theta_wander) -> None:
    ctl = Controller(bay, theta_wander)
    start = (2.6, 3.1, 2.0 * DEG, 0.0)  # between the grid's x = -1 and 3 m, heading between 0 and 4 deg
    d = ctl.drive_from(start)
    starts = [t.start for t in bay.tasks]
    dist = [math.sqrt((2.6 - s[0]) ** 2 + (3.1 - s[1]) ** 2 + (2.0 * DEG - s[2]) ** 2) for s in starts]
    assert d["task"] == int(np.argmin(dist)) == 3  # (3 m, 3 m, 0 deg), the first of the two tied headings
    assert d["start_distance"] == pytest.approx(min(dist), abs=1e-12)
    assert d["goal"] == list(bay.tasks[0].goal) and d["start"] == list(start)
    assert d["states"][0].tolist() == list(start) and d["min_clearance"] is not None
    assert d["steps"] <= bay.tasks[3].t_max and not d["parked"]
    # three numbers: standing
    assert ctl.drive_from(start[:3])["steps"] == d["steps"]
    with pytest.raises(ValueError, match=r"start: .* must be 3 finite numbers \(the pose x, y, psi\) or 4"):
        ctl.drive_from((1.0, 2.0))
    with pytest.raises(ValueError, match="start"):
        ctl.drive_from((1.0, 2.0, math.nan))


def test_drive_from_needs_a_goal_when_the_tasks_differ(turns_doc) -> None:
    ctl = Controller.from_dict(copy.deepcopy(turns_doc))
    assert ctl.shared_goal is None
    with pytest.raises(ValueError, match="goal: the tasks of this controller have different goals"):
        ctl.drive_from((0.0, 0.0, 0.0))
    d = ctl.drive_from((0.0, 0.0, 0.0), goal=turns_doc["tasks"][2]["goal"])
    assert d["min_clearance"] is None and not d["crashed"]


# ------------------------------------------------------------------------------ start-pose partitions
#: hand-made members: start poses (x, y, psi) per member
HAND = [
    [(0.0, 0.0, 0.0), (2.0, 0.0, 0.0), (0.0, 3.0, 0.0)],
    [(1.0, 0.0, 0.0), (0.0, 3.0, math.pi - 0.1)],
    [(1.0, 0.0, 0.0)],
]


@pytest.fixture(scope="module")
def hand_doc() -> dict:
    """A start-pose partition of 3 members with the poses of :data:`HAND` (zero weights, no obstacles)."""
    tol = bicycle_tolerance(eps_d=0.5, eps_psi_deg=10.0, eps_v_kmh=5.0)
    tasks = [Task(start=(*s, 0.0), goal=(5.0, 0.0, 0.0, 0.0), tolerance=tol, t_max=10) for own in HAND for s in own]
    prob = Problem(
        tasks=TaskSet(tasks),
        network=MLP((5, 4, 2)),
        features=Features(name="goal_delta_steer", scale=(1.0, 1.0, math.pi, 1.0)),
        vvc=VVC("constant_margin"),
    )
    groups, i = [], 0
    for own in HAND:
        groups.append(list(range(i, i + len(own))))
        i += len(own)
    members = [controller_dict(sub_problem(prob, g), np.zeros(prob.n_params)) for g in groups]
    return partition_doc(members, prob, rule="nearest_start")


def test_start_distance_by_hand() -> None:
    assert start_distance((0, 0, 0), (3, 4, 0)) == 5.0
    assert start_distance((0, 0, math.pi - 0.1), (0, 0, -math.pi + 0.1), 2.0) == pytest.approx(0.4, abs=1e-12)
    assert start_distance((0, 0, 0), (0, 0, 3 * math.pi), 1.0) == pytest.approx(math.pi, abs=1e-12)
    assert nearest_start([(0, 0, 0), (1, 0, 0)], (0.5, 0, 0)) == (0, 0.5)  # a tie: the first
    with pytest.raises(ValueError, match="starts"):
        nearest_start([], (0, 0, 0))


@pytest.mark.parametrize(
    ("start", "w", "want"),
    [
        ((1.0, 0.0, 0.0), None, (1, 0, 0.0)),  # on member 1's pose, member 2 holds the same one: the first
        ((0.5, 0.0, 0.0), None, (0, 0, 0.5)),  # halfway between members 0 and 1: the first
        ((1.5, 0.0, 0.0), None, (0, 1, 0.5)),  # halfway between member 0's second pose and member 1's first
        ((0.0, 3.0, -math.pi + 0.1), None, (1, 1, 0.2)),  # -179.4 deg is 0.2 rad from 174.3 + 5.7 = 179.4 deg
        ((0.0, 3.0, -math.pi + 0.1), 0.0, (0, 2, 0.0)),  # heading ignored: a tie at 0 m, the first member
        ((0.0, 3.0, 3 * math.pi - 0.1), None, (1, 1, 0.0)),  # whole turns wrapped away
        ((0.3, 0.0, 3.0 * DEG), 2.0, (0, 0, math.sqrt(0.09 + (2.0 * 3.0 * DEG) ** 2))),
        ((0.0, 2.0, 0.5, 1.0), None, (0, 2, math.sqrt(1.0 + 0.25))),  # the speed plays no part
    ],
)
def test_the_dispatcher_picks_the_member_of_the_nearest_start_pose(hand_doc, start, w, want) -> None:
    pc = PartitionedController(hand_doc)
    assert pc.rule == "nearest_start" and pc.heading_weight == 1.0
    member, pose, dist = pc.dispatch_start(start, w)
    assert (member, pose) == want[:2] and dist == pytest.approx(want[2], abs=1e-12)
    if w is None:
        d = pc.drive_from(start)
        assert d["member"] == member and d["task"] == pose and d["start_distance"] == pytest.approx(want[2], abs=1e-12)


def test_the_partition_file_records_the_start_poses_its_members_own(hand_doc, tmp_path) -> None:
    d = hand_doc["dispatch"]
    assert d["rule"] == "nearest_start" and d["mirror"] is False and d["heading_weight"] == 1.0
    assert d["starts"] == [[list(s) for s in own] for own in HAND]
    path = tmp_path / "part.json"
    write_partition(path, hand_doc)
    assert isinstance(Controller.load(path), PartitionedController)
    bad = copy.deepcopy(hand_doc)
    bad["dispatch"]["starts"][1][0] = [1.0, 0.5, 0.0]
    with pytest.raises(ValueError, match=r"dispatch\.starts\[1\]\[0\]: .* is not the start pose"):
        check_partition(bad)
    bad["dispatch"]["starts"][1][0] = [1.0, 0.5]
    with pytest.raises(ValueError, match=r"dispatch\.starts\[1\]\[0\]: .* must be 3 finite numbers"):
        check_partition(bad)
    bad["dispatch"].pop("starts")
    with pytest.raises(ValueError, match=r"dispatch\.starts: must be a list with one list .* \(3 members\)"):
        check_partition(bad)
    heading = copy.deepcopy(hand_doc)
    heading["dispatch"] = {"rule": "nearest_reached_goal", "heading_weight": 1.0, "mirror": True}
    with pytest.raises(ValueError, match="dispatch.rule: nearest_reached_goal dispatches by setpoint"):
        PartitionedController(heading).dispatch_start((0, 0, 0))


def test_split_by_start_gives_contiguous_groups_of_the_aisle() -> None:
    p = exp6.build_problem("bay")  # x in 5.5..7.5 m (5), y in 3.25..4.25 m (5), headings -4, 0, 4 deg
    assert split_by_start(p, 1) == [list(range(75))]
    groups = split_by_start(p, 4)
    assert [len(g) for g in groups] == [18, 21, 24, 12]
    assert sorted(k for g in groups for k in g) == list(range(75)) and groups == split_by_start(p, 4)
    cells = [sorted({(p.tasks[k].start[0], p.tasks[k].start[1]) for k in g}) for g in groups]
    # every group holds all three headings of its cells, and no cell is split between groups
    for g, c in zip(groups, cells, strict=True):
        assert len(g) == 3 * len(c)
    assert sum(len(c) for c in cells) == len({xy for c in cells for xy in c}) == 25
    assert [sorted({x for x, _ in c}) for c in cells] == [[5.5, 6.0], [6.5, 7.0], [7.0, 7.5], [5.5, 6.0]]
    assert len(split_by_start(p, 75)) == 75
    with pytest.raises(ValueError, match=r"k: 0 must be an integer in \[1, 75\]"):
        split_by_start(p, 0)
    with pytest.raises(ValueError, match="heading_weight"):
        split_by_start(p, 2, heading_weight=-1.0)


@pytest.fixture(scope="module")
def bay_partition() -> dict:
    """The bay grid (75 start poses, 20 steps, zero weights) split into 4 members by start pose."""
    p = exp6.build_problem("bay", t_max=20)
    groups = split_by_start(p, 4)
    members = [controller_dict(sub_problem(p, g), np.zeros(p.n_params)) for g in groups]
    return partition_doc(members, p, rule="nearest_start", training={"groups": groups})


def test_a_grid_start_pose_is_dispatched_to_its_owner(bay_partition) -> None:
    pc = PartitionedController(bay_partition)
    p = exp6.build_problem("bay", t_max=20)
    for m, g in enumerate(bay_partition["training"]["groups"]):
        for i, k in enumerate(g):
            assert pc.dispatch_start(p.tasks[k].start) == (m, i, 0.0)


def _harness(tmp_path, doc: dict):
    header = tmp_path / "part.h"
    header.write_text(export_partition_c(doc, name_prefix="pk"))
    main = tmp_path / "main.c"
    main.write_text(
        """#include <stdio.h>
#include "part.h"
int main(void) {
    double z[4], goal[4], w;
    while (scanf("%lf %lf %lf %lf %lf", &z[0], &z[1], &z[2], &z[3], &w) == 5) {
        int m = pk_dispatch_start(z, w, goal);
        printf("%d %.17g %.17g %.17g %.17g %d\\n", m, goal[0], goal[1], goal[2], goal[3],
               pk_dispatch_start(z, PK_HEADING_WEIGHT, NULL));
    }
    return PK_N_STARTS > 0 ? 0 : 1;
}
"""
    )
    exe = tmp_path / "main"
    cmd = ["gcc", "-std=c99", "-O2", "-Wall", "-Wextra", "-pedantic", "-Werror", "-o", str(exe), str(main), "-lm"]
    res = subprocess.run(cmd, capture_output=True, text=True)
    assert res.returncode == 0, res.stderr
    return exe


def _run_c(exe, rows: np.ndarray) -> list[list[str]]:
    text = "\n".join(" ".join(repr(float(v)) for v in r) for r in rows)
    out = subprocess.run([str(exe)], input=text, capture_output=True, text=True, check=True).stdout
    return [line.split() for line in out.splitlines()]


@pytest.mark.skipif(GCC is None, reason="gcc not installed")
def test_c_dispatch_start_agrees_with_python_on_random_start_poses(bay_partition, hand_doc, tmp_path) -> None:
    rng = np.random.default_rng(7)
    n = 3000
    for name, doc, lo, hi in (("bay", bay_partition, (-2.5, 2.0), (4.5, 5.5)), ("hand", hand_doc, (-1, -1), (3, 4))):
        (tmp_path / name).mkdir()
        exe = _harness(tmp_path / name, doc)
        rows = np.column_stack(
            [
                rng.uniform(lo[0], hi[0], n),
                rng.uniform(lo[1], hi[1], n),
                rng.uniform(-4 * math.pi, 4 * math.pi, n),
                rng.uniform(-1, 1, n),
                rng.choice([0.0, 0.3, 1.0, 5.0], n),
            ]
        )
        # the training poses themselves (exact hits and, in the hand-made set, ties) and the wrap cases
        own = np.array([[*s, 0.0, 1.0] for m in doc["dispatch"]["starts"] for s in m])
        extra = np.array([[0.5, 0, 0, 0, 1.0], [1.5, 0, 0, 0, 1.0], [0, 3, -math.pi + 0.1, 0, 1.0]])
        rows = np.vstack([rows, own, extra])
        pc = PartitionedController(doc)
        members = [m for m, own_m in enumerate(doc["dispatch"]["starts"]) for _ in own_m]
        assert len(set(members)) == len(doc["members"])
        for r, line in zip(rows, _run_c(exe, rows), strict=True):
            m, i, _d = pc.dispatch_start(r[:4], r[4])
            assert int(line[0]) == m
            assert [float(v) for v in line[1:5]] == list(pc.members[m].problem.tasks[i].goal)
            assert int(line[5]) == pc.dispatch_start(r[:4])[0]


# --------------------------------------------------------------------------------------------- CLI
def test_tshc_drive_from_a_start_pose(bay, theta_crash, bay_partition, turns_doc, tmp_path) -> None:
    from click.testing import CliRunner

    from tshc.cli import cli

    path = tmp_path / "crash.json"
    write_controller(path, controller_dict(bay, theta_crash))
    s = bay.tasks[3].start
    arg = f"{s[0]},{s[1]},{math.degrees(s[2])}"
    res = CliRunner().invoke(cli, ["drive", str(path), "--start", arg, "--json"])
    assert res.exit_code == 1, res.output
    out = json.loads(res.output)
    r = ref.rollout(bay, theta_crash, 3)
    assert out["crashed"] and out["collision"] and not out["parked"] and out["steps"] == r["steps"]
    assert out["task"] == 3 and out["start_distance"] == pytest.approx(0.0, abs=1e-12) and out["min_clearance"] == 0.0
    res = CliRunner().invoke(cli, ["drive", str(path), "--start", arg])
    assert res.exit_code == 1 and f"CRASHED at step {r['steps']} (touched an obstacle)" in res.output
    assert "nearest training start pose tasks[3]" in res.output and "NOT parked" in res.output
    # no obstacles: an empty list
    (tmp_path / "none.json").write_text("[]")
    res = CliRunner().invoke(cli, ["drive", str(path), "--start", arg, "--obstacles", str(tmp_path / "none.json")])
    assert "min clearance" not in res.output and "touched an obstacle" not in res.output, res.output
    (tmp_path / "bad.json").write_text('[{"polygon": [[0, 0], [1, 0]]}]')
    res = CliRunner().invoke(cli, ["drive", str(path), "--start", arg, "--obstacles", str(tmp_path / "bad.json")])
    assert res.exit_code == 2 and "obstacles[0]" in res.output
    res = CliRunner().invoke(cli, ["drive", str(path)])
    assert res.exit_code == 2 and "give either --setpoint or --route (or --start alone" in res.output
    # bad --start: the option and the allowed count
    res = CliRunner().invoke(cli, ["drive", str(path), "--start", "1,2"])
    assert res.exit_code == 2 and "--start" in res.output
    assert "3 or 4 comma-separated finite numbers X_M,Y_M,PSI_DEG[,V_KMH]" in res.output
    # a partition by start pose: the member owning the nearest start pose
    part = tmp_path / "part.json"
    write_partition(part, bay_partition)
    res = CliRunner().invoke(cli, ["drive", str(part), "--start", "2.6,3.1,2", "--json"])
    assert res.exit_code == 1, res.output
    out = json.loads(res.output)
    want = PartitionedController(bay_partition).dispatch_start((2.6, 3.1, math.radians(2.0)))
    assert (out["member"], out["task"]) == want[:2] and out["start_distance"] == pytest.approx(want[2], abs=1e-12)
    # a controller whose tasks go to different goals needs a setpoint
    turns = tmp_path / "turns.json"
    write_controller(turns, copy.deepcopy(turns_doc))
    res = CliRunner().invoke(cli, ["drive", str(turns), "--start", "0,0,0"])
    assert res.exit_code == 2 and "different goals" in res.output
    res = CliRunner().invoke(cli, ["drive", str(turns), "--start", "0,0,0", "--setpoint", "0,0,30", "--json"])
    assert res.exit_code == 0 and json.loads(res.output)["min_clearance"] is None
