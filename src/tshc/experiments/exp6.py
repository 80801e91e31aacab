"""Experiment 6 (ours): up to four tiny networks per parking scenario, certified per start pose (tshc.problem.parking).

For each scenario (parallel parking, reverse bay parking; :func:`tshc.problem.parking.scenario_problem`) the start
poses of
the aisle grid are split into ``PARTITION`` groups; TSHC searches one MLP per group under a wall-time budget each
(a group that finishes early hands its unused seconds to the next), gives each start pose to a network that solves
it (``tshc.search.partition.owners_by_certificate``), then certifies each network on its poses (controller.json: float64
re-simulation, collisions and clearance re-checked by ``verify``) and measures per task:
solved, direction changes (sign changes of the speed), minimum clearance, driven path length, and the Reeds-Shepp
length from the same start (a lower bound that ignores obstacles, PyPI ``rsplan``, extra
``tshc[parking]``). Figures draw the footprint along the paths, the parked cars and walls.

Training is the start-state curriculum of :mod:`tshc.search.curriculum` (ours; the paper trains on the final task
set at once), with parking's choices of how a start pose walks out. Every start pose has its own approach path:
the Reeds-Shepp path to a pre-goal pose (``PRE_GOAL``), then into the goal (:func:`approach_path`), or through a
clear via pose where that path touches (:func:`guide_paths`). A stage starts every task at rest from the pose at
its fraction of its own path, measured from the goal (a pose in collision moves along the path to the nearest free
one; :func:`stage_tasks`); the last stage is the grid itself. With ``SHARE``, a group's walk and grid stage start
from the network of a group trained before it where that network solves more of the group's grid
(:func:`train_members`, ``tshc.search.curriculum.pick_start``).
"""

from __future__ import annotations

import dataclasses
import math
import multiprocessing
import os
import time
from collections.abc import Sequence
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from pathlib import Path
from typing import Any

import numpy as np

from tshc.engine import evaluate, trajectories
from tshc.files import validate
from tshc.files.controller_file import claimed_path_m, controller_dict, verify, write_controller
from tshc.files.runfiles import announcer, jsonl_log, machine_info, prepare_out, write_json
from tshc.problem import Problem, parking
from tshc.problem.tasks import Task
from tshc.search import curriculum
from tshc.search.curriculum import (
    CLOCK,
    CLOCKS,
    FIRST,
    GROW,
    MIN_STEP,
    PACE,
    PACES,
    PASS,
    PATIENCE_S,
    STAGE_S,
    STEP,
    STEPS_PER_S,
    TRIES,
    WARM_SIGMA,
    Clock,
)
from tshc.search.partition import (
    owners_by_certificate,
    partition_doc,
    split_by_start,
    sub_problem,
    verify_partition,
    write_partition,
)

#: scenario -> its size parameter (parallel: slot margin, bay: extra width; m)
SCENARIOS = dict(parking.DEFAULT_SIZE)
LAYERS = parking.LAYERS
VVC_RADIUS = parking.VVC_RADIUS
T_MAX = 400  # 40 s at ts = 0.1 s
#: scenario -> pre-goal pose of the approach paths (:func:`approach_path`). Bay: 2.5 m out of the bay along the
#: parked heading, below where a quarter circle from the aisle ends, so no path needs a direction change.
#: Parallel: 0.8 m behind the goal at the back of the slot, turned 3 deg towards the aisle; the Reeds-Shepp path
#: that straightens out at the back of the slot clears the car in front by 2 cm, this one by 15 cm
#: (docs/experiments.md).
PRE_GOAL: dict[str, Any] = {"parallel": (-0.8, 0.0, math.radians(3.0)), "bay": 2.5}
#: networks per scenario (groups of start poses, ``tshc.search.partition.split_by_start``) and seconds per network
PARTITION = 4
BUDGET_S = 450.0
#: members start from the networks of the members trained before them (:func:`train_members`)
SHARE = True


def _pose(z: tuple[float, ...]) -> tuple[float, float, float]:
    return (z[0], z[1], z[2])


def reeds_shepp_length(start: tuple[float, float, float], goal: tuple[float, float, float], r_min: float) -> float:
    """Shortest Reeds-Shepp path length (m) between two poses for turning radius ``r_min`` (``rsplan``)."""
    try:
        from rsplan import planner
    except ImportError as e:  # pragma: no cover - the extra is installed where the experiment runs
        raise RuntimeError("exp6 needs rsplan for the Reeds-Shepp lengths: pip install 'tshc[parking]'") from e
    length = float(planner.path(start, goal, r_min, 0.0, 0.05, length_tolerance=0).total_length)
    # rsplan misses the straight path when the goal lies on the start's line up to rounding (e.g. psi = pi/2 with
    # a 1e-16 m offset): it returns a four-arc path instead. A straight drive is always a Reeds-Shepp path.
    dx, dy = goal[0] - start[0], goal[1] - start[1]
    lateral = -math.sin(start[2]) * dx + math.cos(start[2]) * dy
    dpsi = math.remainder(goal[2] - start[2], 2 * math.pi)
    if abs(lateral) < 1e-9 and abs(dpsi) < 1e-12:
        length = min(length, math.hypot(dx, dy))
    return length


def build_problem(
    name: str, nx: int = 5, ny: int = 5, t_max: int = T_MAX, car: str = "default", aisle: float | None = None
) -> Problem:
    """The scenario's problem (:func:`tshc.problem.parking.scenario_problem`): 5 x 5 x 3 start poses by default;
    ``aisle``: the parallel slot's aisle width (default ``tshc.problem.parking.AISLE``; the bay has none, so it is
    not passed on)."""
    aisle = aisle if name == "parallel" else None
    return parking.scenario_problem(name, nx=nx, ny=ny, t_max=t_max, car=car, size=SCENARIOS[name], aisle=aisle)


def approach_path(start, goal, r_min: float, pre, step: float = 0.1) -> np.ndarray:
    """Poses [m, 3] (x, y, psi) from ``start`` to ``goal`` through a pre-goal pose.

    ``pre``: a distance (m) along the goal's heading (negative: behind the goal), or ``(along, lateral, dpsi)`` in
    the goal's frame (m, m, rad). The path is the Reeds-Shepp path to the pre-goal pose, then into the goal: the
    straight line where the pre-goal lies on the goal's line with its heading, else the Reeds-Shepp path
    (``pre = 0``: the Reeds-Shepp path alone)."""
    from rsplan import planner

    along, lateral, dpsi = (float(pre), 0.0, 0.0) if isinstance(pre, (int, float)) else (float(q) for q in pre)
    gx, gy, gp = goal
    c, s = math.cos(gp), math.sin(gp)
    pg = (gx + along * c - lateral * s, gy + along * s + lateral * c, gp + dpsi)
    w = planner.path(tuple(start), pg, r_min, 0.0, step).waypoints()
    pts = [(q.x, q.y, q.yaw) for q in w]
    if lateral == 0.0 and dpsi == 0.0:
        m = int(math.ceil(abs(along) / step))
        pts += [(pg[0] + (gx - pg[0]) * i / m, pg[1] + (gy - pg[1]) * i / m, gp) for i in range(1, m + 1)]
    else:
        pts += [(q.x, q.y, q.yaw) for q in planner.path(pg, tuple(goal), r_min, 0.0, step).waypoints()[1:]]
    return np.array(pts, dtype=np.float64)


def path_cusps(path: np.ndarray) -> int:
    """Direction changes along a path of poses [m, 3]: sign changes of the step's projection on the heading."""
    d = np.diff(path[:, :2], axis=0)
    return direction_changes(d[:, 0] * np.cos(path[:-1, 2]) + d[:, 1] * np.sin(path[:-1, 2]), eps=1e-9)


def guide_paths(problem: Problem, pre, step: float = 0.1) -> tuple[list[np.ndarray], list[int | None]]:
    """One approach path per task (the curriculum's guides), clear of the obstacles where a clear one is found.

    A task's own path (:func:`approach_path`) is kept unless it comes closer to an obstacle than its end does,
    the stretch from the pre-goal pose into the goal, which every path shares (``- 1 mm``). Such a task is routed
    through a via pose: one of the grid's start poses with the grid's middle heading whose own path is kept; the
    path is the Reeds-Shepp path to the via pose, then the via pose's path. The via pose chosen is the one whose
    path comes closest to the end's clearance (capped at it), then with the fewest direction changes, then the
    shortest; a task without a clearer via keeps its own. Returns the paths and, per task, the via task's index
    (``None``: its own path)."""
    from rsplan import planner

    from tshc.problem.geometry import body_array, pack_obstacles, trajectory_clearance

    p = problem.model
    body = body_array(p)
    packed = [pack_obstacles([t.obstacles]) for t in problem.tasks]
    own = [approach_path(t.start[:3], t.goal[:3], p.r_min, pre, step) for t in problem.tasks]
    clear = [trajectory_clearance(path, 0, packed[k], body) for k, path in enumerate(own)]
    n_end = int(math.ceil(math.hypot(*(float(q) for q in np.atleast_1d(pre)[:2])) / step)) + 2
    end = [trajectory_clearance(path[-n_end:], 0, packed[k], body) for k, path in enumerate(own)]
    headings = sorted({t.start[2] for t in problem.tasks})
    middle = headings[len(headings) // 2]
    vias = [j for j, t in enumerate(problem.tasks) if t.start[2] == middle and clear[j] >= end[j] - 1e-3]
    paths = list(own)
    via_of: list[int | None] = [None] * problem.n_tasks
    for k, t in enumerate(problem.tasks):
        if clear[k] >= end[k] - 1e-3:
            continue
        best: tuple | None = None
        for j in vias:
            if j == k or problem.tasks[j].goal != t.goal or problem.tasks[j].obstacles != t.obstacles:
                continue
            w = planner.path(_pose(t.start), _pose(problem.tasks[j].start), p.r_min, 0.0, step).waypoints()
            path = np.vstack([np.array([(q.x, q.y, q.yaw) for q in w[:-1]]), own[j]])
            c = min(trajectory_clearance(path, 0, packed[k], body), end[k])
            key = (c, -path_cusps(path), -len(path))
            if c > clear[k] and (best is None or key > best[0]):
                best = (key, j, path)
        if best is not None:
            paths[k], via_of[k] = best[2], best[1]
    return paths, via_of


def curriculum_task(problem: Problem, k: int, path: np.ndarray, fraction: float) -> Task:
    """Task ``k`` started at rest from the pose at ``fraction`` of ``path`` measured from the goal (the nearest
    collision-free pose along the path when that one touches an obstacle)."""
    from tshc.problem import geometry

    t = problem.tasks[k]
    i = int(round((1.0 - fraction) * (len(path) - 1)))
    for j in sorted(range(len(path)), key=lambda j: (abs(j - i), j)):
        x, y, psi = path[j]
        if geometry.touching(problem.model, t.obstacles, x, y, psi) is None:
            return dataclasses.replace(t, start=(float(x), float(y), float(psi), 0.0))
    raise ValueError(f"tasks[{k}]: no collision-free pose on the approach path")


def centre_task(problem: Problem) -> int:
    """The start pose nearest the mean start pose (the grid's centre)."""
    st = np.array([t.start[:3] for t in problem.tasks])
    return int(np.argmin(((st - st.mean(axis=0)) ** 2).sum(axis=1)))


def direction_changes(v: np.ndarray, eps: float = 1e-6) -> int:
    """Sign changes of the speed along a trajectory (speeds within ``eps`` of 0 carry no sign)."""
    s = np.sign(v[np.abs(v) > eps])
    return int(np.count_nonzero(s[1:] != s[:-1]))


def measure(problem: Problem, trajs: list[dict], doc: dict) -> list[dict]:
    """Per task: solved, steps, direction changes, clearance, driven path length and the Reeds-Shepp length
    (``trajs``: the ``tshc.engine.trajectories`` of the certified theta, ``doc``: its certificate)."""
    p = problem.model
    r_min = p.r_min
    rows = []
    for k, tr in enumerate(trajs):
        t = problem.tasks[k]
        res = doc["tasks"][k]["result"]
        rows.append(
            {
                "task": k,
                "start": list(t.start),
                "solved": bool(res["solved"]),
                "steps": int(res["steps"]),
                "direction_changes": direction_changes(tr["states"][1:, 3]),
                "clearance_m": res.get("clearance"),
                "path_m": claimed_path_m(res),
                "reeds_shepp_m": reeds_shepp_length(_pose(t.start), _pose(t.goal), r_min),
            }
        )
    return rows


def figure(problem: Problem, trajs: list[dict], rows: list[dict], path: Path, title: str) -> None:
    """Obstacles, the goal footprint and the footprint along the solved (or all) paths (``trajs``: per task, the
    ``tshc.engine.trajectories`` dicts)."""
    from matplotlib.figure import Figure

    from tshc.problem.geometry import footprint_polygon

    p = problem.model
    show = [r["task"] for r in rows if r["solved"]] or [r["task"] for r in rows]
    fig = Figure(figsize=(9, 5))
    ax = fig.add_subplot()
    for ob in problem.tasks[0].obstacles:
        for part in ob.parts:
            ax.fill(*np.array(part).T, color="0.6", zorder=1)
    gx, gy, gp = problem.tasks[0].goal[:3]
    ax.fill(*footprint_polygon(gx, gy, gp, p).T, fill=False, ec="g", lw=1.5, zorder=3, label="goal pose")
    for k in show[:: max(1, len(show) // 25)]:
        st = trajs[k]["states"]
        ax.plot(st[:, 0], st[:, 1], lw=0.8, zorder=2)
        for z in st[:: max(1, len(st) // 8)]:
            ax.fill(*footprint_polygon(z[0], z[1], z[2], p).T, fill=False, lw=0.4, alpha=0.6, zorder=2)
    ax.set_aspect("equal")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_title(title)
    ax.legend(loc="upper right")
    fig.tight_layout()
    fig.savefig(path, dpi=120)


def stage_tasks(problem: Problem, paths: list[np.ndarray], fraction) -> list[Task]:
    """Every task of ``problem`` started at rest from the pose at ``fraction`` of its own approach path (``paths``,
    one per task) measured from the goal; ``fraction`` 1.0 is the task itself. ``fraction``: one number for every
    task, or one per task."""
    fs = np.broadcast_to(np.asarray(fraction, dtype=np.float64), (problem.n_tasks,))
    return [
        problem.tasks[k] if f >= 1.0 else curriculum_task(problem, k, path, float(f))
        for k, (path, f) in enumerate(zip(paths, fs, strict=True))
    ]


def train_curriculum(
    problem: Problem,
    pre: float,
    seed: int,
    budget_s: float,
    n: int,
    first: float = FIRST,
    stage_s: float = STAGE_S,
    log=None,
    report: bool = True,
    pace: str = PACE,
    paths: list[np.ndarray] | None = None,
    donors: Sequence[tuple[int, np.ndarray]] = (),
    clock: Clock | None = None,
) -> tuple[np.ndarray, list[dict], Problem]:
    """:func:`tshc.search.curriculum.train_curriculum` on ``problem``'s start poses, each walked out along its own
    approach path (:func:`stage_tasks`). ``paths``: one approach path per task (default: :func:`approach_path`
    with ``pre``); the other arguments are the curriculum's."""
    r_min = problem.model.r_min
    guides = paths if paths is not None else [approach_path(t.start[:3], t.goal[:3], r_min, pre) for t in problem.tasks]
    return curriculum.train_curriculum(
        problem,
        lambda f: stage_tasks(problem, guides, f),
        seed,
        budget_s,
        n,
        first=first,
        stage_s=stage_s,
        log=log,
        report=report,
        pace=pace,
        donors=donors,
        clock=clock,
    )


def _member_job(job, log=None) -> tuple[np.ndarray, list[dict], float, list[dict]]:
    """One partition member's curriculum: ``(theta, stage rows, seconds used on its clock, logged rows)``; the
    logged rows are collected only without ``log`` (a worker process). ``job``: the member's problem, pre-goal,
    seed, budget, n, stage seconds, pace, report, guides, donors and clock kind (:func:`train_curriculum`)."""
    member, pre, seed, budget_s, n, stage_s, pace, report, paths, donors, kind = job
    logged: list[dict] = []
    clock = Clock(kind)
    theta, st, _ = train_curriculum(
        member,
        pre,
        seed,
        budget_s,
        n,
        stage_s=stage_s,
        log=log or logged.append,
        report=report,
        pace=pace,
        paths=paths,
        donors=donors,
        clock=clock,
    )
    return theta, st, clock.now(), logged


def worker_threads(workers: int) -> int:
    """Numba threads per worker process: this process's thread count shared out, at least one, so ``workers``
    processes do not run more threads than there are cores (oversubscribed threads slow every process down)."""
    import numba

    return max(1, int(numba.config.NUMBA_NUM_THREADS) // workers)  # type: ignore[attr-defined]


def _worker_threads(threads: int) -> None:
    import numba

    numba.set_num_threads(threads)


def member_order(jobs: list[tuple]) -> list[int]:
    """The order members start in: fewest start poses first (ties: the lower index), so the groups likeliest to
    stop early hand their unused seconds to the larger ones (:func:`train_members`)."""
    return sorted(range(len(jobs)), key=lambda m: (jobs[m][0].n_tasks, m))


def train_members(
    jobs: list[tuple], workers: int, log, share: bool = SHARE, clock: str = CLOCK
) -> tuple[list[tuple], list[float]]:
    """Train every member's curriculum (:func:`_member_job`), ``workers`` at a time, in :func:`member_order`. The
    budgets are pooled: a member that finishes in less than its budget (every pose solved on the grid) passes the
    seconds it left to the next member to start, so the scenario never takes more than the sum of the budgets.
    ``share``: a member starts with the networks of the members finished by then as donors
    (:func:`train_curriculum`). ``clock``: the kind of :class:`Clock` each member's budget is measured on (its
    own, from zero). Returns the results in member order and each member's budget (its own plus what it was
    handed)."""
    validate.choice(clock, "clock", CLOCKS)
    order = member_order(jobs)
    trained: list[Any] = [None] * len(jobs)
    budgets = [0.0] * len(jobs)
    spare = 0.0

    def start(m: int) -> tuple:
        nonlocal spare
        budgets[m] = jobs[m][3] + spare
        spare = 0.0
        donors = [(j, t[0]) for j, t in enumerate(trained) if share and t is not None and t[0] is not None]
        return (*jobs[m][:3], budgets[m], *jobs[m][4:9], donors, clock)

    if workers == 1 or len(jobs) == 1:
        for m in order:
            trained[m] = _member_job(start(m), lambda r, m=m: log({**r, "member": m}))
            spare += max(0.0, budgets[m] - trained[m][2])
        return trained, budgets
    # spawn: a forked child of a process whose numba thread pool already ran can abort
    ctx = multiprocessing.get_context("spawn")
    queue = list(order)
    pool_size = min(workers, len(jobs))
    with ProcessPoolExecutor(
        max_workers=pool_size, mp_context=ctx, initializer=_worker_threads, initargs=(worker_threads(pool_size),)
    ) as pool:
        running: dict[Any, int] = {}
        while queue or running:
            while queue and len(running) < workers:
                m = queue.pop(0)
                running[pool.submit(_member_job, start(m))] = m
            done, _ = wait(running, return_when=FIRST_COMPLETED)
            for fut in done:
                m = running.pop(fut)
                trained[m] = fut.result()
                spare += max(0.0, budgets[m] - trained[m][2])
    for m, t in enumerate(trained):
        for r in t[3]:
            log({**r, "member": m})
    return trained, budgets


def reproduce(
    out_dir: str | os.PathLike,
    seed: int = 0,
    budget_s: float = BUDGET_S,
    n: int = 50,
    scenarios: tuple[str, ...] = tuple(SCENARIOS),
    nx: int = 5,
    ny: int = 5,
    t_max: int = T_MAX,
    stage_s: float = STAGE_S,
    partition: int = PARTITION,
    pace: str = PACE,
    share: bool = SHARE,
    workers: int = 1,
    clock: str = CLOCK,
    figures: bool = True,
    overwrite: bool = False,
    quiet: bool = False,
    aisle: float = parking.AISLE,
) -> dict:
    """Run Experiment 6: per scenario one curriculum search (module doc) of at most ``budget_s`` seconds, then
    certify and measure. ``partition`` K > 1: K networks on groups of start poses
    (``tshc.search.partition.split_by_start``,
    ``budget_s`` each, unused seconds passed on: :func:`train_members`), one partition file dispatched by the
    nearest start pose, each pose owned by a member that solves it where one does
    (:func:`tshc.search.partition.owners_by_certificate`); ``workers`` of the members train at once, in their own
    processes. ``pace``: :func:`train_curriculum`. ``share``: :func:`train_members`. ``clock``: what the budgets
    are measured on (:class:`Clock`; with ``"work"`` and one worker a run does not depend on the machine's speed).
    ``aisle``: the parallel slot's aisle width (m). Writes ``<scenario>/controller.json``, ``log.jsonl``,
    ``tasks.json``, ``path.png`` and ``summary.json``."""
    if pace not in PACES:
        raise ValueError(f"pace: {pace!r} is not one of {', '.join(PACES)}")
    if not isinstance(share, bool):
        raise ValueError(f"share: {share!r} must be True or False")
    validate.choice(clock, "clock", CLOCKS)
    if not (isinstance(workers, int) and not isinstance(workers, bool) and workers >= 1):
        raise ValueError(f"workers: {workers!r} must be an integer >= 1")
    validate.number(budget_s, "budget_s", lo=0, lo_open=True)  # seconds
    aisle = parking.check_aisle(aisle)
    for name in scenarios:
        if name not in SCENARIOS:
            raise ValueError(f"scenarios: {name!r} is not one of {', '.join(SCENARIOS)}")
    out = prepare_out(out_dir, overwrite, marker="summary.json")
    say = announcer(quiet)
    summary: dict[str, Any] = {
        "experiment": "exp6",
        "seed": seed,
        "budget_s": budget_s,
        "n": n,
        "aisle_m": aisle,  # the parallel slot's
        "share": share,
        "clock": clock,
        "steps_per_s": STEPS_PER_S,
        "scenarios": {},
    }
    for name in scenarios:
        d = out / name
        d.mkdir(parents=True, exist_ok=True)
        problem = build_problem(name, nx=nx, ny=ny, t_max=t_max, aisle=aisle)
        groups = [list(range(problem.n_tasks))] if partition <= 1 else split_by_start(problem, partition)
        say(
            f"exp6 {name}: {problem.n_tasks} start poses, {len(groups)} network(s), n {n}, budget {budget_s:.0f} s"
            + (" per network" if len(groups) > 1 else "")
            + (f" of work ({STEPS_PER_S:.3g} rollout steps a second)" if clock == "work" else " on the wall clock")
        )
        t0 = time.perf_counter()
        docs: list[dict] = []
        stages: list[list[dict]] = []
        rows: list[dict] = [{} for _ in range(problem.n_tasks)]
        trajs: list[dict] = [{} for _ in range(problem.n_tasks)]
        members = [sub_problem(problem, g) for g in groups]
        guides, via_of = guide_paths(problem, PRE_GOAL[name])
        jobs = [
            (
                mp,
                PRE_GOAL[name],
                seed + 1000 * m,
                budget_s,
                n,
                stage_s,
                pace,
                not quiet and workers == 1,
                [guides[k] for k in g],
            )
            for m, (g, mp) in enumerate(zip(groups, members, strict=True))
        ]
        with jsonl_log(d / "log.jsonl", ()) as log:
            trained, budgets = train_members(jobs, workers, log, share=share, clock=clock)
            owned = [list(g) for g in groups]
            if len(groups) > 1:  # ownership by certificate: a pose goes to a member that solves it
                thetas = np.array([t[0] for t in trained])
                owned = owners_by_certificate(problem, groups, evaluate(problem, thetas, precision="float64").solved)
            for m, (g, own, (theta, st, used_m, _)) in enumerate(zip(groups, owned, trained, strict=True)):
                stages.append(st)
                if not own:  # every pose it was trained on is solved by another member, and it solves no other
                    continue
                final = sub_problem(problem, own)
                training = {
                    "tasks": own,  # the task indices of the poses this member owns (in dispatch)
                    "trained_tasks": list(g),  # ... and of the poses it was trained on
                    "seed": seed + 1000 * m,
                    "budget_s": budgets[m],
                    "clock": clock,  # what budget_s and clock_s are measured on
                    "steps_per_s": STEPS_PER_S,
                    "clock_s": used_m,
                    "wall_time_s": sum(r["wall_time_s"] for r in st),
                    "curriculum": {
                        "pace": pace,
                        "first": FIRST,
                        "step": STEP,
                        "grow": GROW,
                        "min_step": MIN_STEP,
                        "pre_goal": PRE_GOAL[name],
                        "stage_s": stage_s,
                        "pass": PASS,
                        "patience_s": list(PATIENCE_S),
                        "tries": TRIES,
                        "warm_sigma": WARM_SIGMA,
                        "n": n,
                        "share": share,
                    },
                    "stages": st,
                    "history": "log.jsonl",
                }
                doc = controller_dict(final, theta, training=training)
                tr = trajectories(final, theta)
                measured = measure(final, tr, doc)
                for i, k in enumerate(own):
                    rows[k] = {
                        **measured[i],
                        "task": k,
                        "member": len(docs),
                        "trained_member": m,
                        "guide_via": via_of[k],
                    }
                    trajs[k] = tr[i]
                docs.append(doc)
        wall = time.perf_counter() - t0
        home = {k: m for m, g in enumerate(groups) for k in g}
        if len(groups) == 1:
            write_controller(d / "controller.json", docs[0])
            failures = verify(docs[0])
        else:
            pdoc = partition_doc(docs, problem, training={"seed": seed, "wall_time_s": wall}, rule="nearest_start")
            write_partition(d / "controller.json", pdoc)
            failures = verify_partition(pdoc)
        write_json(d / "tasks.json", {"tasks": rows})
        solved = [r for r in rows if r["solved"]]
        s = {
            "tasks": problem.n_tasks,
            "networks": len(docs),
            "guides_via": sum(v is not None for v in via_of),
            # poses certified by the member trained on them, and poses handed to another member that solves them
            "certified_in_own_group": sum(r["solved"] and r["trained_member"] == home[k] for k, r in enumerate(rows)),
            "owner_changed": sum(r["trained_member"] != home[k] for k, r in enumerate(rows)),
            "certified": len(solved),
            "certified_fraction": len(solved) / problem.n_tasks,
            "wall_time_s": wall,
            "clock_s": sum(t[2] for t in trained),  # the members' seconds on their clocks, summed
            "stages": stages,
            "verify_ok": not failures,
            "verify_failures": failures[:5],
            # over the certified poses: a crashed pose's clearance is 0 and says nothing of the controller's margin
            "min_clearance_m": min((r["clearance_m"] for r in solved), default=None),
            "mean_direction_changes_solved": float(np.mean([r["direction_changes"] for r in solved]))
            if solved
            else None,
            "mean_path_over_reeds_shepp_solved": (
                float(np.mean([r["path_m"] / r["reeds_shepp_m"] for r in solved])) if solved else None
            ),
        }
        summary["scenarios"][name] = s
        if figures:
            figure(problem, trajs, rows, d / "path.png", f"exp6 {name}: {len(solved)}/{problem.n_tasks} certified")
        say(
            f"exp6 {name}: {len(solved)}/{problem.n_tasks} start poses certified in {wall:.0f} s "
            f"({len(docs)} network(s)); min clearance {s['min_clearance_m']}; "
            f"verify {'ok' if not failures else 'FAILED'}"
        )
    summary["machine"] = machine_info()
    write_json(out / "summary.json", summary)
    return summary
