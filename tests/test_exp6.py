"""Experiment 6 pieces: the Reeds-Shepp lower bound against the stored table, direction changes by hand, and a
tiny end-to-end run (slow)."""

from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path

import numpy as np
import pytest

from tshc.experiments import exp6
from tshc.problem import parking
from tshc.problem.tasks import TaskSet
from tshc.search import curriculum

#: with -n 2 this file's tests run on one worker: they share its kernels (pytest-xdist --dist loadgroup)
pytestmark = pytest.mark.xdist_group("exp6")

DATA = Path(__file__).parent / "data" / "reeds_shepp_exp3_delta35.csv"


def test_reeds_shepp_length_matches_the_stored_table() -> None:
    pytest.importorskip("rsplan")
    rows = np.loadtxt(DATA, delimiter=",", comments="#")
    r_min = 3.5 / math.tan(math.radians(35.0))
    for psi_deg, length in rows[::10]:
        assert exp6.reeds_shepp_length((0.0, 0.0, 0.0), (0.0, 0.0, math.radians(psi_deg)), r_min) == pytest.approx(
            length, abs=1e-4
        )
    # a straight drive is its own shortest path; a lateral shift costs more than the shift itself
    assert exp6.reeds_shepp_length((0, 0, 0), (7.0, 0, 0), r_min) == pytest.approx(7.0, abs=1e-9)
    assert exp6.reeds_shepp_length((0, 0, 0), (0.0, 1.0, 0), r_min) > 1.0
    # straight in reverse along a rotated line, with the rounding of cos(pi/2): 1.2 m, not rsplan's four arcs
    up = math.pi / 2
    assert exp6.reeds_shepp_length((7.3e-17, -3.45, up), (0.0, -4.65, up), r_min) == pytest.approx(1.2, abs=1e-12)


def test_direction_changes_by_hand() -> None:
    v = np.array([0.0, 0.5, 1.0, 0.0, -0.3, -0.2, 0.0, 0.0, 0.4, -0.1])
    assert exp6.direction_changes(v) == 3  # +, -, +, -
    assert exp6.direction_changes(np.zeros(5)) == 0


def test_build_problem_sizes() -> None:
    p = exp6.build_problem("parallel")
    assert p.n_tasks == 75 and p.has_obstacles and p.network.layers == exp6.LAYERS


def test_approach_path_ends_straight_in_the_slot_and_curriculum_poses_are_clear() -> None:
    pytest.importorskip("rsplan")
    from tshc.problem import geometry as geo

    pb = exp6.build_problem("bay")
    c = exp6.centre_task(pb)
    st = np.array([t.start[:3] for t in pb.tasks])
    assert np.allclose(st[c], st.mean(axis=0), atol=1e-9)  # the grid is symmetric: its centre is a start pose
    t = pb.tasks[c]
    path = exp6.approach_path(t.start[:3], t.goal[:3], pb.model.r_min, exp6.PRE_GOAL["bay"])
    assert np.allclose(path[0], t.start[:3]) and np.allclose(path[-1], t.goal[:3], atol=1e-9)
    m = int(round(exp6.PRE_GOAL["bay"] / 0.1))
    tail = path[-m - 1 :]  # the last PRE_GOAL m: straight along the parked heading (+90 deg), x fixed
    assert np.allclose(tail[:, 0], t.goal[0], atol=1e-6) and np.allclose(tail[:, 2], t.goal[2], atol=1e-6)
    assert np.all(np.diff(tail[:, 1]) < 0)  # reversing into the bay
    ov, on, oc, npo = geo.pack_obstacles([t.obstacles])
    body = geo.body_array(pb.model)
    for f in (0.1, 0.3, 0.5, 0.7, 0.9):
        q = exp6.curriculum_task(pb, c, path, f)
        assert q.goal == t.goal and q.start[3] == 0.0
        assert not geo.pose_hits(*q.start[:3], 0, ov, on, oc, npo, body, np.zeros((4, 2)))
    near = exp6.curriculum_task(pb, c, path, 0.1)
    assert math.hypot(near.start[0] - t.goal[0], near.start[1] - t.goal[1]) < 0.15 * len(path) * 0.1


def test_parallel_approach_path_runs_through_the_pre_goal_pose_at_the_back_of_the_slot() -> None:
    """The parallel pre-goal pose lies 0.8 m behind the goal, turned 3 deg: the path passes through it, ends at the
    goal, every pose of it is clear of the obstacles from the grid's centre, and the last leg is a forward move."""
    pytest.importorskip("rsplan")
    from tshc.problem import geometry as geo

    pb = exp6.build_problem("parallel")
    t = pb.tasks[exp6.centre_task(pb)]
    along, lateral, dpsi = exp6.PRE_GOAL["parallel"]
    path = exp6.approach_path(t.start[:3], t.goal[:3], pb.model.r_min, exp6.PRE_GOAL["parallel"])
    pg = np.array([t.goal[0] + along, t.goal[1] + lateral, dpsi])
    assert np.allclose(path[0], t.start[:3]) and np.allclose(path[-1], t.goal[:3], atol=1e-6)
    i = int(np.argmin(np.abs(path - pg).sum(axis=1)))
    assert np.allclose(path[i], pg, atol=1e-6)
    assert np.all(np.diff(path[i:, 0]) > 0)  # forward from the back of the slot into the goal
    assert all(geo.touching(pb.model, t.obstacles, *q) is None for q in path)


def test_guides_through_a_via_pose_clear_the_opposite_wall() -> None:
    """On a 2 x 2 parallel grid in a 5.5 m aisle the paths from (5.5 m, 5.3 m, +-4 deg) swing the nose into the
    opposite wall; their guides go through the clear grid pose (5.5 m, 4.3 m, 0 deg) instead. Checked with shapely:
    every guide starts at its start pose and ends at the goal, a routed guide keeps the clearance of the end (the
    pre-goal pose at the back of the slot, 0.15 m), which its own path does not, and a kept path is the task's
    own."""
    pytest.importorskip("rsplan")
    shapely = pytest.importorskip("shapely")
    from tshc.problem.geometry import footprint_polygon

    pb = parking.scenario_problem("parallel", nx=2, ny=2, t_max=exp6.T_MAX, aisle=5.5)
    obstacles = [shapely.Polygon(part) for ob in pb.tasks[0].obstacles for part in ob.parts]

    def clearance(path) -> float:
        return min(shapely.Polygon(footprint_polygon(*q, pb.model)).distance(o) for q in path for o in obstacles)

    pre = exp6.PRE_GOAL["parallel"]
    paths, via = exp6.guide_paths(pb, pre)
    centre = next(j for j, t in enumerate(pb.tasks) if t.start[:3] == (5.5, 4.3, 0.0))
    for k, t in enumerate(pb.tasks):
        own = exp6.approach_path(t.start[:3], t.goal[:3], pb.model.r_min, pre)
        assert np.allclose(paths[k][0], t.start[:3]) and np.allclose(paths[k][-1], t.goal[:3], atol=1e-6)
        if t.start[:2] == (5.5, 5.3) and t.start[2] != 0.0:
            assert via[k] == centre
            assert clearance(own) < 0.01 and clearance(paths[k]) >= 0.15
        if via[k] is None:
            np.testing.assert_array_equal(paths[k], own)
        else:
            assert clearance(paths[k]) >= 0.15 > clearance(own)
    assert via[centre] is None and sum(v is not None for v in via) >= 3


def test_default_aisle_leaves_room_for_every_own_path() -> None:
    """In the default 6.0 m aisle no approach path from the parallel grid comes near the opposite wall: the body
    stays >= 0.4 m below it (shapely; from the far row, 2.2 m beside the parked cars, the path swings the body up to
    5.56 m beyond their side), and no guide of the far row needs a via pose."""
    pytest.importorskip("rsplan")
    shapely = pytest.importorskip("shapely")
    from tshc.problem.geometry import footprint_polygon

    pb = exp6.build_problem("parallel")
    wall = next(ob for ob in pb.tasks[0].obstacles if ob.name == "opposite wall")
    wall_poly = shapely.Polygon(wall.parts[0])
    far = max(t.start[1] for t in pb.tasks)
    gaps = []
    for t in pb.tasks:
        own = exp6.approach_path(t.start[:3], t.goal[:3], pb.model.r_min, exp6.PRE_GOAL["parallel"])
        gaps.append(min(shapely.Polygon(footprint_polygon(*q, pb.model)).distance(wall_poly) for q in own[::2]))
    # the wall's lower edge 2.15 + 6.0 = 8.15 m from the kerb, the body's highest point 7.71 m (the far row)
    assert min(gaps) == pytest.approx(8.15 - 7.71, abs=0.01)
    _, via = exp6.guide_paths(pb, exp6.PRE_GOAL["parallel"])
    assert all(v is None for k, v in enumerate(via) if pb.tasks[k].start[1] == far)


def test_bay_approach_paths_reverse_all_the_way() -> None:
    """From every bay start pose the approach path is one reverse move: the motion along the path, the step
    projected on the heading, never turns forward."""
    pytest.importorskip("rsplan")
    pb = exp6.build_problem("bay")
    for t in pb.tasks:
        path = exp6.approach_path(t.start[:3], t.goal[:3], pb.model.r_min, exp6.PRE_GOAL["bay"])
        d = np.diff(path[:, :2], axis=0)
        along = d[:, 0] * np.cos(path[:-1, 2]) + d[:, 1] * np.sin(path[:-1, 2])
        assert np.all(along[np.abs(along) > 1e-9] < 0), t.start


@pytest.mark.parametrize("name", ["bay", "parallel"])
def test_stage_tasks_walk_every_start_pose_out_from_the_goal(name) -> None:
    """Each stage holds one task per start pose, at rest on that pose's own approach path, clear of the obstacles,
    with the task's goal; the poses move out from the goal as the fraction grows; fraction 1.0 is the grid."""
    pytest.importorskip("rsplan")
    from tshc.problem import geometry as geo

    pb = exp6.build_problem(name)
    paths = [exp6.approach_path(t.start[:3], t.goal[:3], pb.model.r_min, exp6.PRE_GOAL[name]) for t in pb.tasks]
    assert exp6.stage_tasks(pb, paths, 1.0) == list(pb.tasks)
    mean_dist = []
    for f in (0.1, 0.3, 0.6):
        st = exp6.stage_tasks(pb, paths, f)
        assert len(st) == pb.n_tasks
        for q, t in zip(st, pb.tasks, strict=True):
            assert q.goal == t.goal and q.start[3] == 0.0 and q.obstacles == t.obstacles
            assert geo.touching(pb.model, q.obstacles, *q.start[:3]) is None
        g = np.array(pb.tasks[0].goal[:2])
        mean_dist.append(np.mean([np.hypot(*(np.array(q.start[:2]) - g)) for q in st]))
    assert mean_dist[0] < mean_dist[1] < mean_dist[2]


#: one iteration's rollouts on the 2 x 1 bay grid (8 candidates x 6 tasks x 200 steps) and the scoring of a
#: theta, in seconds of work: how far past a cap a stage may run on the work clock
SLACK_S = (8 + 2) * 6 * 200 / exp6.STEPS_PER_S


def test_curriculum_schedule_keeps_a_quarter_of_the_budget_for_the_grid() -> None:
    """The walk stops after 1 - FINAL_SHARE of the budget: on a 2 x 1 bay grid with a budget of 1 s of work and
    attempts of 0.15 s, every stage before the grid starts within the walk's 0.75 s, the stages run in the
    documented order (each steps out from the last passed fraction; never further out after a failed attempt)
    and the grid comes last."""
    pytest.importorskip("rsplan")
    pb = exp6.build_problem("bay", nx=2, ny=1, t_max=200)
    budget, stage_s = 1.0, 0.15
    exp6.train_curriculum(pb, exp6.PRE_GOAL["bay"], seed=0, budget_s=0.1, n=8, first=1.0, report=False)  # compile
    theta, rows, final = exp6.train_curriculum(
        pb, exp6.PRE_GOAL["bay"], seed=0, budget_s=budget, n=8, stage_s=stage_s, report=False, pace="together"
    )
    assert rows[-1]["fraction"] == 1.0 and final.tasks == pb.tasks and theta.shape == (pb.n_params,)
    walk = rows[:-1]
    started = np.cumsum([0.0] + [r["clock_s"] for r in walk])[:-1]
    assert np.all(started <= (1.0 - curriculum.FINAL_SHARE) * budget + SLACK_S)
    assert len(walk) >= 3 and all(r["clock_s"] <= stage_s + SLACK_S for r in walk)
    assert sum(r["clock_s"] for r in rows) <= budget + 3 * SLACK_S
    assert walk[0]["fraction"] == exp6.FIRST
    done = 0.0
    for a, b in zip(walk, walk[1:] + rows[-1:], strict=True):
        done = a["fraction"] if a["kept"] else done
        if b is rows[-1]:
            break
        # the next stage steps out from the last passed fraction, by at most STEP and at least MIN_STEP
        assert exp6.MIN_STEP - 1e-9 <= b["fraction"] - done <= exp6.STEP + 1e-9
        assert b["fraction"] <= a["fraction"] or a["kept"]  # never further out after a failed attempt


def test_next_fractions_by_hand(monkeypatch) -> None:
    """Per pose: a passed pose keeps its fraction and grows its step by GROW (capped at STEP); a failed one keeps
    its step until its TRIES-th failure, which halves it (floored at MIN_STEP); the next fraction never passes
    1.0."""
    assert (curriculum.STEP, curriculum.GROW, curriculum.TRIES, curriculum.MIN_STEP) == (0.05, 1.5, 1, 0.0125)
    f = np.array([0.3, 0.3, 0.95, 0.2, 0.5])
    done = np.array([0.2, 0.25, 0.9, 0.19, 0.4])
    step = np.array([0.02, 0.05, 0.05, 0.0125, 0.04])
    fails = np.zeros(5, dtype=np.int64)
    ok = np.array([True, False, True, False, True])
    f2, done2, step2, fails2 = curriculum.next_fractions(f, done, step, fails, ok)
    np.testing.assert_allclose(done2, [0.3, 0.25, 0.95, 0.19, 0.5])
    np.testing.assert_allclose(step2, [0.03, 0.025, 0.05, 0.0125, 0.05])  # a first failure halves at once
    assert fails2.tolist() == [0, 0, 0, 0, 0]
    np.testing.assert_allclose(f2, [0.33, 0.275, 1.0, 0.2025, 0.55])
    # with two tries, the first failure keeps the step and counts; the second halves it
    monkeypatch.setattr(curriculum, "TRIES", 2)
    f3, done3, step3, fails3 = curriculum.next_fractions(f2, done2, step2, fails2, [False, False, True, False, True])
    np.testing.assert_allclose(step3, [0.03, 0.025, 0.05, 0.0125, 0.05])
    assert fails3.tolist() == [1, 1, 0, 1, 0]
    np.testing.assert_allclose(f3, [0.33, 0.275, 1.0, 0.2025, 0.6])
    _, _, step4, fails4 = curriculum.next_fractions(f3, done3, step3, fails3, [False, True, True, False, False])
    np.testing.assert_allclose(step4, [0.015, 0.0375, 0.05, 0.0125, 0.05])
    assert fails4.tolist() == [0, 0, 0, 0, 1]


def test_stage_tasks_take_one_fraction_per_pose() -> None:
    """A fraction per task gives each task the pose of its own fraction: the same as the shared-fraction call."""
    pytest.importorskip("rsplan")
    pb = exp6.build_problem("bay", nx=2, ny=1)
    paths = [exp6.approach_path(t.start[:3], t.goal[:3], pb.model.r_min, exp6.PRE_GOAL["bay"]) for t in pb.tasks]
    fs = np.array([0.1, 0.5, 1.0, 0.3, 0.7, 0.2])
    mixed = exp6.stage_tasks(pb, paths, fs)
    for k, f in enumerate(fs):
        assert mixed[k] == exp6.stage_tasks(pb, paths, float(f))[k]
    with pytest.raises(ValueError, match="pace"):
        exp6.train_curriculum(pb, exp6.PRE_GOAL["bay"], seed=0, budget_s=1.0, n=8, pace="alone", report=False)


def test_own_pace_walk_moves_each_pose_from_its_last_pass() -> None:
    """With each pose at its own pace on a 2 x 1 bay grid (1 s of work, 0.15 s attempts), the stages follow
    :func:`curriculum.next_fractions`: every pose stays at least MIN_STEP out, the walk starts at FIRST and the grid
    comes last."""
    pytest.importorskip("rsplan")
    pb = exp6.build_problem("bay", nx=2, ny=1, t_max=200)
    exp6.train_curriculum(pb, exp6.PRE_GOAL["bay"], seed=0, budget_s=0.1, n=8, first=1.0, report=False)  # compile
    theta, rows, final = exp6.train_curriculum(
        pb, exp6.PRE_GOAL["bay"], seed=0, budget_s=1.0, n=8, stage_s=0.15, report=False, pace="own"
    )
    assert (
        len(rows) >= 3 and rows[0]["fraction"] == exp6.FIRST and rows[-1]["fraction"] == 1.0 and final.tasks == pb.tasks
    )
    assert rows[0]["kept"]  # stage 0 searches from scratch: its theta is the first one
    assert all(exp6.MIN_STEP - 1e-9 <= r["fraction_min"] <= r["fraction"] <= 1.0 for r in rows)


def test_raced_evaluation_takes_the_same_search_path_as_the_full_one() -> None:
    """Racing the candidates over slices of the tasks drops only candidates elitism could not select: 40
    iterations from a warm theta (one that parks from poses near the goal) end with the same theta, theta* and N*
    as scoring every candidate on every task, and the same theta after every iteration, with fewer rollout
    steps."""
    pytest.importorskip("rsplan")
    from tshc.engine import evaluate
    from tshc.problem.tasks import TaskSet
    from tshc.search.algorithm import SigmaRule, TSHCConfig, init
    from tshc.search.runner import run_tshc

    pb = exp6.build_problem("bay", nx=3, ny=2, t_max=300)
    paths = [exp6.approach_path(t.start[:3], t.goal[:3], pb.model.r_min, exp6.PRE_GOAL["bay"]) for t in pb.tasks]
    near = dataclasses.replace(pb, tasks=TaskSet(exp6.stage_tasks(pb, paths, 0.1)))
    warm, _, _ = exp6.train_curriculum(
        near, exp6.PRE_GOAL["bay"], seed=0, budget_s=120.0, n=50, first=1.0, report=False
    )
    # the warm theta parks from the near poses: candidates that fail more of them than it does are raced out
    stage = dataclasses.replace(pb, tasks=TaskSet(list(near.tasks) + exp6.stage_tasks(pb, paths, 0.3)))
    config = TSHCConfig(
        n_restarts=1,
        n_iter=40,
        n=16,
        sigma=SigmaRule(**curriculum.WARM_SIGMA),
        early_break=False,
        init_std=0.0,
        selection="tasks",
        elitism=True,
    )
    runs = {}
    for raced in (False, True):
        state = init(config, stage.n_params, stage.n_tasks, 3, warm)
        r0 = evaluate(stage, warm[None], precision="float32")
        state.adopt(warm, int(r0.solved.sum()), float(r0.path.sum()), float(r0.ret.sum()))
        thetas, steps = [], []

        def keep(it, thetas=thetas, steps=steps) -> bool:
            thetas.append(it.state.theta.copy())
            steps.append(it.steps)
            return False

        ev = (
            curriculum.raced_evaluator(stage, state) if raced else (lambda th: evaluate(stage, th, precision="float32"))
        )
        res = run_tshc(stage, config, 3, evaluate=ev, state=state, on_iteration=keep, report=False)
        runs[raced] = (res, thetas, sum(steps))
    (full, th_full, s_full), (race, th_race, s_race) = runs[False], runs[True]
    assert race.n_solved == full.n_solved and np.array_equal(race.theta, full.theta)
    assert all(np.array_equal(a, b) for a, b in zip(th_full, th_race, strict=True))
    assert evaluate(stage, warm[None], precision="float32").solved.sum() >= near.n_tasks
    assert s_race < s_full


def test_members_start_smallest_first_and_pass_on_unused_seconds(monkeypatch) -> None:
    """Budget pooling by hand: groups of 5, 2 and 3 poses with 100 s each start in the order 1, 2, 0; member 1
    uses 30 s and hands 70 s to member 2 (budget 170 s), which uses all of it; member 0 gets its own 100 s."""
    from types import SimpleNamespace

    used = {2: 30.0, 3: 170.0, 5: 40.0}  # seconds used, by group size
    calls = []

    def fake(job, log=None):
        member, budget = job[0], job[3]
        calls.append((member.n_tasks, budget))
        log({"stage": 0})
        return (None, [], used[member.n_tasks], [])

    monkeypatch.setattr(exp6, "_member_job", fake)
    jobs = [(SimpleNamespace(n_tasks=k), 0.0, 0, 100.0, 8, 1.0, "own", False, None) for k in (5, 2, 3)]
    assert exp6.member_order(jobs) == [1, 2, 0]
    logged = []
    trained, budgets = exp6.train_members(jobs, 1, logged.append)
    assert calls == [(2, 100.0), (3, 170.0), (5, 100.0)]
    assert budgets == [100.0, 100.0, 170.0]
    assert [t[2] for t in trained] == [40.0, 30.0, 170.0]
    assert [r["member"] for r in logged] == [1, 2, 0]


def test_pick_start_by_hand(monkeypatch) -> None:
    """The start theta by hand, with solved counts looked up per (problem, theta): the donor with most grid tasks
    solved wins, ties go to most at the first fraction, then to the lower member index; the walk's own theta wins
    ties on the grid; a donor that solves nothing of either is not taken."""
    from types import SimpleNamespace

    solved = {  # theta id -> tasks solved (of 5) on the grid and at the first fraction
        "grid": {0: 3, 1: 3, 2: 3, 3: 0, 4: 0, 9: 3},
        "first": {0: 1, 1: 4, 2: 4, 3: 0, 4: 2, 9: 5},
    }

    def fake(problem, thetas, precision):
        assert precision == "float32"
        counts = [solved[problem.name][int(th[0])] for th in thetas]
        return SimpleNamespace(solved=np.array([[i < c for i in range(5)] for c in counts]))

    monkeypatch.setattr(curriculum, "evaluate", fake)
    grid, first = SimpleNamespace(name="grid"), SimpleNamespace(name="first")

    def th(i: int) -> np.ndarray:
        return np.array([float(i)])

    own = th(9)
    assert curriculum.pick_start(grid, first, own, []) == (None, own)
    m, t = curriculum.pick_start(grid, first, None, [(5, th(0)), (2, th(1))])
    assert m == 2 and t[0] == 1.0  # equal on the grid, more at the first fraction
    m, t = curriculum.pick_start(grid, first, None, [(6, th(2)), (2, th(1))])
    assert m == 2 and t[0] == 1.0  # equal on both: the lower member
    assert curriculum.pick_start(grid, first, own, [(2, th(1))]) == (None, own)  # own solves as many on the grid
    assert curriculum.pick_start(grid, first, None, [(1, th(3))]) == (None, None)  # solves nothing: from scratch
    m, t = curriculum.pick_start(grid, first, None, [(1, th(3)), (3, th(4))])
    assert m == 3 and t[0] == 4.0  # none of the grid, but two at the first fraction
    m, t = curriculum.pick_start(grid, first, th(3), [(0, th(0))])
    assert m == 0 and t[0] == 0.0  # three on the grid beat the walk's none


def test_members_get_the_networks_of_the_members_finished_before_them(monkeypatch) -> None:
    """With sharing, members (order 1, 2, 0) start with the networks of the members finished by then as donors;
    a member that found no network gives none; without sharing, none has donors."""
    from types import SimpleNamespace

    seen: dict[int, list[int]] = {}

    def fake(job, log=None):
        member = job[0]
        seen[member.n_tasks] = [m for m, _ in job[9]]
        theta = None if member.n_tasks == 3 else np.full(2, float(member.n_tasks))
        return (theta, [], 1.0, [])

    monkeypatch.setattr(exp6, "_member_job", fake)
    jobs = [(SimpleNamespace(n_tasks=k), 0.0, 0, 100.0, 8, 1.0, "own", False, None) for k in (5, 2, 4, 3)]
    assert exp6.member_order(jobs) == [1, 3, 2, 0]
    exp6.train_members(jobs, 1, lambda r: None)
    assert seen == {2: [], 3: [1], 4: [1], 5: [1, 2]}  # member 3 (3 poses) found no network
    exp6.train_members(jobs, 1, lambda r: None, share=False)
    assert seen == {2: [], 3: [], 4: [], 5: []}


def test_a_walk_with_a_donor_ends_with_at_least_the_donors_grid() -> None:
    """On a 2 x 1 bay grid, a walk given a donor (a network trained on the same poses) starts from it where it
    solves any task (``warm_from`` names it) and ends solving at least as many of the grid's tasks as the donor,
    since its grid stage starts from the better of the two and keeps only a gain."""
    pytest.importorskip("rsplan")
    from tshc.engine import evaluate

    pb = exp6.build_problem("bay", nx=2, ny=1, t_max=200)
    paths = [exp6.approach_path(t.start[:3], t.goal[:3], pb.model.r_min, exp6.PRE_GOAL["bay"]) for t in pb.tasks]
    near = dataclasses.replace(pb, tasks=TaskSet(exp6.stage_tasks(pb, paths, exp6.FIRST)))
    donor, _, _ = exp6.train_curriculum(
        pb, exp6.PRE_GOAL["bay"], seed=0, budget_s=0.8, n=8, stage_s=0.2, report=False, paths=paths
    )
    on_grid = int(evaluate(pb, donor[None], precision="float32").solved.sum())
    on_first = int(evaluate(near, donor[None], precision="float32").solved.sum())
    theta, rows, _ = exp6.train_curriculum(
        pb,
        exp6.PRE_GOAL["bay"],
        seed=1,
        budget_s=0.4,
        n=8,
        stage_s=0.1,
        report=False,
        paths=paths,
        donors=[(7, donor)],
    )
    assert rows[0]["warm_from"] == (7 if on_grid + on_first > 0 else None)
    assert all(r["warm_from"] in (None, 7) for r in rows)
    assert int(evaluate(pb, theta[None], precision="float32").solved.sum()) >= on_grid


def test_bad_budgets_and_scenarios_are_refused_before_any_write(tmp_path) -> None:
    for bad in (0, -1.0, math.inf, True, "450"):
        with pytest.raises(ValueError, match="budget_s"):
            exp6.reproduce(tmp_path / "run", budget_s=bad, scenarios=("bay",))
    with pytest.raises(ValueError, match="scenarios: 'garage'"):
        exp6.reproduce(tmp_path / "run", scenarios=("garage",))
    for bad, shown in ((3.5, "3.5"), ("6", "'6'"), (math.nan, "nan"), (True, "True")):
        with pytest.raises(ValueError, match=rf"aisle: {shown} must be a number in \[4.0, 10.0\] m"):
            exp6.reproduce(tmp_path / "run", aisle=bad, scenarios=("bay",))
    with pytest.raises(ValueError, match="share: 'yes' must be True or False"):
        exp6.reproduce(tmp_path / "run", share="yes", scenarios=("bay",))
    with pytest.raises(ValueError, match="clock: 'sun' is not one of work, wall"):
        exp6.reproduce(tmp_path / "run", clock="sun", scenarios=("bay",))
    assert not (tmp_path / "run").exists()


def test_worker_processes_share_the_numba_threads_out() -> None:
    """Workers get this process's numba thread count divided among them (at least one each), and a spawned worker
    started with :func:`exp6._worker_threads` runs with that count."""
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor

    import numba

    total = int(numba.config.NUMBA_NUM_THREADS)
    assert exp6.worker_threads(1) == total
    assert exp6.worker_threads(2) == max(1, total // 2)
    assert exp6.worker_threads(total + 1) == 1
    ctx = multiprocessing.get_context("spawn")
    with ProcessPoolExecutor(1, mp_context=ctx, initializer=exp6._worker_threads, initargs=(1,)) as pool:
        assert pool.submit(numba.get_num_threads).result() == 1


@pytest.mark.slow
def test_tiny_exp6_run_writes_a_verified_certificate(tmp_path) -> None:
    pytest.importorskip("rsplan")
    s = exp6.reproduce(tmp_path, budget_s=5, n=8, scenarios=("bay",), nx=2, ny=1, t_max=200, partition=1, figures=False)
    b = s["scenarios"]["bay"]
    assert b["tasks"] == 6 and b["verify_ok"]
    doc = json.loads((tmp_path / "bay" / "controller.json").read_text())
    assert all("clearance" in t["result"] and t["obstacles"] for t in doc["tasks"])
    # the summary's minimum clearance is over the certified poses only (a crash has clearance 0)
    rows = json.loads((tmp_path / "bay" / "tasks.json").read_text())["tasks"]
    certified = [r["clearance_m"] for r in rows if r["solved"]]
    assert b["min_clearance_m"] == (min(certified) if certified else None)


@pytest.mark.slow
def test_partition_members_train_in_worker_processes(tmp_path) -> None:
    """Two members in two worker processes give a verified partition file, each member's log rows and stages."""
    pytest.importorskip("rsplan")
    s = exp6.reproduce(
        tmp_path, budget_s=5, n=8, scenarios=("bay",), nx=2, ny=1, t_max=200, partition=2, workers=2, figures=False
    )
    b = s["scenarios"]["bay"]
    assert b["tasks"] == 6 and b["networks"] == 2 and b["verify_ok"] and len(b["stages"]) == 2
    rows = [json.loads(line) for line in (tmp_path / "bay" / "log.jsonl").read_text().splitlines()]
    assert {r["member"] for r in rows} == {0, 1}
    with pytest.raises(ValueError, match="workers"):
        exp6.reproduce(tmp_path / "w", scenarios=("bay",), workers=0)


def test_curriculum_search_parks_from_near_goal_poses() -> None:
    """A small learning test: the first two curriculum poses of the bay (10 % and 20 % of the centre start pose's
    approach path from the goal) are both parked, certified in float64, by one search from scratch. The search stops
    at its first full solution (about 10 s on an idle 2-core machine); the 600 s budget only bounds a failure, so
    the outcome does not depend on the machine's load."""
    pytest.importorskip("rsplan")
    from tshc.engine import evaluate
    from tshc.problem.tasks import TaskSet

    pb = exp6.build_problem("bay")
    c = exp6.centre_task(pb)
    t = pb.tasks[c]
    path = exp6.approach_path(t.start[:3], t.goal[:3], pb.model.r_min, exp6.PRE_GOAL["bay"])
    near = dataclasses.replace(pb, tasks=TaskSet([exp6.curriculum_task(pb, c, path, f) for f in (0.1, 0.2)]))
    theta, stages, final = exp6.train_curriculum(near, exp6.PRE_GOAL["bay"], seed=0, budget_s=600.0, n=50, first=1.0)
    assert len(stages) == 1 and stages[0]["tasks"] == 2 and final.tasks == near.tasks
    res = evaluate(near, theta[None], precision="float64")
    assert bool(res.solved.all()), res.final_state


def test_cli_aisle_out_of_range_exits_2_before_any_write(tmp_path) -> None:
    from click.testing import CliRunner

    from tshc.cli import cli

    r = CliRunner().invoke(cli, ["reproduce", "exp6", "--out", str(tmp_path / "run"), "--aisle", "3.5"])
    assert r.exit_code == 2
    assert "--aisle" in r.output and "4.0<=x<=10.0" in r.output
    assert not (tmp_path / "run").exists()


def test_cli_aisle_range_is_the_scenes() -> None:
    """The CLI's --aisle (kept free of the scene module's imports) offers the scene's default and range."""
    from tshc.cli.options import aisle_option
    from tshc.problem import parking

    @aisle_option
    def f(aisle: float) -> None: ...

    opt = f.__click_params__[0]
    assert opt.default == parking.AISLE
    assert (opt.type.min, opt.type.max) == parking.AISLE_RANGE


def test_cli_share_flag_reaches_the_experiment(tmp_path, monkeypatch) -> None:
    """--no-share trains every member on its own, --clock wall measures the budgets on the wall clock; sharing
    and the work clock are the defaults."""
    pytest.importorskip("rsplan")
    from click.testing import CliRunner

    from tshc.cli import cli

    got = []

    def fake(out, **kw):
        got.append((kw["share"], kw["clock"]))
        return {"scenarios": {}}

    monkeypatch.setattr(exp6, "reproduce", fake)
    cases = (([], (True, "work")), (["--no-share"], (False, "work")), (["--share", "--clock", "wall"], (True, "wall")))
    for extra, want in cases:
        r = CliRunner().invoke(cli, ["reproduce", "exp6", "--out", str(tmp_path / "run"), "--no-figures", *extra])
        assert r.exit_code == 0, r.output
        assert got[-1] == want
    assert exp6.SHARE is True and exp6.CLOCK == "work"
    r = CliRunner().invoke(cli, ["reproduce", "exp6", "--out", str(tmp_path / "run"), "--clock", "sun"])
    assert r.exit_code == 2 and "--clock" in r.output


def test_a_stalled_grid_stage_lets_the_walk_resume(monkeypatch) -> None:
    """With each pose at its own pace, a grid stage that finds no new best for GRID_PATIENCE_S while RESUME_S of
    the budget is left hands the poses it did not solve back to the walk: on a 2 x 1 bay grid whose 5 s horizon
    is too short to park from the grid, a grid stage is followed by walk stages, the run ends on the grid, and the
    theta returned solves as many grid tasks as the best grid stage did."""
    pytest.importorskip("rsplan")
    from tshc.engine import evaluate

    monkeypatch.setattr(curriculum, "GRID_PATIENCE_S", 0.0125)  # seconds of work
    monkeypatch.setattr(curriculum, "RESUME_S", 0.05)  # the grid stage starts with 0.125 s left
    pb = exp6.build_problem("bay", nx=2, ny=1, t_max=50)
    exp6.train_curriculum(pb, exp6.PRE_GOAL["bay"], seed=0, budget_s=0.1, n=8, first=1.0, report=False)  # compile
    theta, rows, final = exp6.train_curriculum(
        pb, exp6.PRE_GOAL["bay"], seed=0, budget_s=0.5, n=8, stage_s=0.05, report=False, pace="own"
    )
    grids = [i for i, r in enumerate(rows) if r["fraction_min"] >= 1.0]
    assert grids[-1] == len(rows) - 1 and final.tasks == pb.tasks
    assert len(grids) >= 2 and rows[grids[0] + 1]["fraction_min"] < 1.0  # the walk resumed after the first
    assert int(evaluate(pb, theta[None], precision="float32").solved.sum()) < pb.n_tasks


def test_work_clock_counts_rollout_steps() -> None:
    """The work clock is the rollout steps counted over STEPS_PER_S (by hand); a bad kind is refused."""
    from types import SimpleNamespace

    c = exp6.Clock("work")
    assert c.now() == 0.0
    c.add(np.int64(2_500_000))
    c.add(7_500_000)
    assert c.now() == 10_000_000 / exp6.STEPS_PER_S == 2.0
    assert exp6.Clock("wall").now() >= 0.0
    with pytest.raises(ValueError, match="clock: 'cpu' is not one of work, wall"):
        exp6.Clock("cpu")
    with pytest.raises(ValueError, match="clock"):
        exp6.train_members([(SimpleNamespace(n_tasks=1), *[None] * 8)], 1, lambda r: None, clock="cpu")


def test_a_curriculum_on_the_work_clock_is_the_same_run_twice() -> None:
    """Same seed, same bits: on the work clock every cap of the schedule is a count of rollout steps, so two
    walks on a 2 x 1 bay grid (0.8 s of work) give the same theta and the same stage rows (wall seconds aside),
    whatever else the machine is doing; the clock ends within one iteration of the budget."""
    pytest.importorskip("rsplan")
    pb = exp6.build_problem("bay", nx=2, ny=1, t_max=200)
    exp6.train_curriculum(pb, exp6.PRE_GOAL["bay"], seed=0, budget_s=0.1, n=8, first=1.0, report=False)  # compile
    runs = []
    for _ in range(2):
        clock = exp6.Clock("work")
        theta, rows, _ = exp6.train_curriculum(
            pb, exp6.PRE_GOAL["bay"], seed=4, budget_s=0.8, n=8, stage_s=0.2, report=False, clock=clock
        )
        runs.append((theta, [{k: v for k, v in r.items() if k != "wall_time_s"} for r in rows], clock.now()))
    (t1, r1, c1), (t2, r2, c2) = runs
    assert np.array_equal(t1, t2) and r1 == r2 and c1 == c2
    assert len(r1) > 2 and 0.8 - SLACK_S <= c1 <= 0.8 + 3 * SLACK_S
