"""Task partitioning (the paper's future work, Sect. IV-C): k networks, each trained on a subset of the
tasks, served through one dispatcher.

* :func:`split_by_heading` (by hand: contiguous heading ranges of equal task count) and :func:`train_partition`
  (one Algorithm 1 run per subset, in parallel processes where ``workers > 1``).
* :func:`split_by_start`: at most k contiguous clusters of the tasks' start poses (deterministic k-means on
  ``(x, y, heading)`` with the heading weighted and wrapped), for task sets that share one goal and differ in
  where they start (the parking scenarios); ``partition_doc(..., rule="nearest_start")`` writes the file whose
  dispatcher serves a start pose by the member owning the nearest training start pose.
* :func:`auto_partition`: "grow subsets while one network still encodes them": train one network on all
  remaining tasks, keep the subset it certifiably solves as a member, and repeat on the rest.
* The file (``format: tshc-partition/1``, docs/format.md): ``members`` (each a complete controller
  document with its own tasks, results and goal tuples) and the ``dispatch`` rule ``nearest_reached_goal``: a
  setpoint is mirrored as for one network, then served by the member that holds the reached goal nearest to it
  (the cost of :meth:`tshc.Controller.for_setpoint`, over all members' goal tuples; ties to the first).
* :func:`verify_partition` re-simulates every member. :class:`tshc.online.partitions.PartitionedController` (with
  the file's reader) has the online interface of :class:`tshc.online.Controller`;
  :func:`tshc.export.c.export_partition_c` writes one C99 header with every member under its own prefix and a
  dispatcher.
"""

from __future__ import annotations

import dataclasses
import os
from collections.abc import Sequence
from concurrent.futures import ProcessPoolExecutor
from typing import Any

import numpy as np

from tshc.files.controller_file import controller_dict, tshc_version, verify
from tshc.files.runfiles import write_text_atomic
from tshc.online.partitions import DISPATCH_RULES, PARTITION_FORMAT, check_partition  # the file's reader
from tshc.online.poses import HEADING_WEIGHT, nearest_start
from tshc.problem import Problem
from tshc.problem.rewards import wrap_angle
from tshc.problem.tasks import TaskSet


def sub_problem(problem: Problem, task_indices: Sequence[int]) -> Problem:
    """``problem`` restricted to the tasks ``task_indices`` (in that order)."""
    idx = [int(k) for k in task_indices]
    if not idx:
        raise ValueError("task_indices: a member needs at least one task")
    bad = [k for k in idx if not 0 <= k < problem.n_tasks]
    if bad:
        raise ValueError(f"task_indices: {bad} out of range [0, {problem.n_tasks - 1}]")
    return dataclasses.replace(problem, tasks=TaskSet(problem.tasks[k] for k in idx))


def split_by_heading(problem: Problem, k: int) -> list[list[int]]:
    """k contiguous ranges of goal heading (wrapped to (-pi, pi]) with task counts as equal as possible."""
    if not (isinstance(k, int) and 1 <= k <= problem.n_tasks):
        raise ValueError(f"k: {k!r} must be an integer in [1, {problem.n_tasks}] (the number of tasks)")
    order = sorted(range(problem.n_tasks), key=lambda j: (wrap_angle(problem.tasks[j].goal[2]), j))
    return [list(map(int, part)) for part in np.array_split(np.array(order), k)]


def start_poses(problem: Problem) -> list[tuple[float, float, float]]:
    """Every task's start pose ``(x, y, psi)`` from the plant's pose states; ValueError for a plant without them."""
    pose = problem.plant.pose_states
    if pose is None:
        raise ValueError(f"problem: {problem.plant.name} has no pose states (x, y, heading) to split start poses on")
    ix, iy, ip = (problem.plant.states.index(s) for s in pose)
    return [(float(t.start[ix]), float(t.start[iy]), float(t.start[ip])) for t in problem.tasks]


def split_by_start(
    problem: Problem, k: int, heading_weight: float = HEADING_WEIGHT, n_iter: int = 100
) -> list[list[int]]:
    """At most ``k`` groups of tasks by start pose: k-means on the poses ``(x, y, psi)`` under the dispatcher's
    metric (:func:`tshc.online.poses.start_distance`: heading difference wrapped, ``heading_weight`` m/rad).

    Deterministic: the first centre is the task start nearest to the mean position (ties: the first task), each
    further one the start farthest from the centres so far (ties: the first task); then Lloyd iterations (each
    start to its nearest centre, ties to the first; each centre to its group's mean position and circular mean
    heading) until nothing moves or ``n_iter`` rounds. The groups are Voronoi cells of the centres, so contiguous
    on the grid; fewer than ``k`` come back when the poses have fewer distinct values or a group empties. Each group
    lists its task indices ascending; groups are ordered by their first task."""
    n = problem.n_tasks
    if not (isinstance(k, int) and not isinstance(k, bool) and 1 <= k <= n):
        raise ValueError(f"k: {k!r} must be an integer in [1, {n}] (the number of tasks)")
    if not (isinstance(heading_weight, (int, float)) and np.isfinite(heading_weight) and heading_weight >= 0):
        raise ValueError(f"heading_weight: {heading_weight!r} must be a finite number >= 0 (metres per radian)")
    if not (isinstance(n_iter, int) and n_iter >= 1):
        raise ValueError(f"n_iter: {n_iter!r} must be an integer >= 1")
    pts = start_poses(problem)
    w = float(heading_weight)
    mean = (sum(p[0] for p in pts) / n, sum(p[1] for p in pts) / n, 0.0)
    first, _ = nearest_start(pts, mean, 0.0)
    centres = [pts[first]]
    while len(centres) < k:
        far, far_d = -1, 0.0
        for j, p in enumerate(pts):
            d = nearest_start(centres, p, w)[1]
            if d > far_d:
                far, far_d = j, d
        if far < 0:  # every start pose is a centre already
            break
        centres.append(pts[far])
    assign: list[int] = []
    for _ in range(n_iter):
        new = [nearest_start(centres, p, w)[0] for p in pts]
        if new == assign:
            break
        assign = new
        for c in range(len(centres)):
            own = [pts[j] for j in range(n) if assign[j] == c]
            if own:  # an emptied group keeps its centre (and stays empty)
                cx = sum(p[0] for p in own) / len(own)
                cy = sum(p[1] for p in own) / len(own)
                ch = float(np.arctan2(sum(np.sin(p[2]) for p in own), sum(np.cos(p[2]) for p in own)))
                centres[c] = (cx, cy, ch)
    groups = [[j for j in range(n) if assign[j] == c] for c in range(len(centres))]
    return sorted((g for g in groups if g), key=lambda g: g[0])


def owners_by_certificate(
    problem: Problem, groups: Sequence[Sequence[int]], solved: np.ndarray, heading_weight: float = HEADING_WEIGHT
) -> list[list[int]]:
    """Start-pose groups after training, by what each member solves: ``solved[m, k]`` says whether member ``m``'s
    network solves task ``k`` (a float64 re-simulation). A task stays with the member it was trained in
    (``groups``) when that member solves it, or when no member does; otherwise it goes to a member that solves it,
    the one that was trained on the start pose nearest to it (:func:`tshc.online.poses.start_distance`; ties: the
    lower
    member index). Members trained on neighbouring poses often solve some of each other's failures; with
    dispatch by the nearest start pose, the owner is who drives a start pose, so ownership follows the
    certificate. Returns one ascending task list per member (a member may end up with none)."""
    n_members, n = len(groups), problem.n_tasks
    solved = np.asarray(solved, dtype=bool)
    if solved.shape != (n_members, n):
        raise ValueError(f"solved: shape {solved.shape} must be (members, tasks) = ({n_members}, {n})")
    home = np.full(n, -1)
    for m, g in enumerate(groups):
        for k in g:
            if home[k] >= 0:
                raise ValueError(f"groups: task {k} is in groups {home[k]} and {m}")
            home[k] = m
    if np.any(home < 0):
        raise ValueError(f"groups: tasks {np.flatnonzero(home < 0).tolist()} are in no group")
    pts = start_poses(problem)
    owner = home.copy()
    for k in range(n):
        if solved[home[k], k] or not solved[:, k].any():
            continue
        near = [
            (nearest_start([pts[j] for j in groups[m]], pts[k], heading_weight)[1], m)
            for m in range(n_members)
            if solved[m, k] and groups[m]
        ]
        if near:
            owner[k] = min(near)[1]
    return [[k for k in range(n) if owner[k] == m] for m in range(n_members)]


def _train_member(args: tuple) -> dict:
    """One member: Algorithm 1 on the subset; returns its controller document and training figures."""
    problem, indices, config, seed, backend, precision, prune = args
    from tshc.search.runner import run_tshc

    sub = sub_problem(problem, indices)
    evaluator = None
    if prune:
        from tshc.search.pruning import PrunedEvaluator

        evaluator = PrunedEvaluator(sub, selection=config.selection, backend=backend, precision=precision)
    res = run_tshc(sub, config, seed, evaluate=evaluator, backend=backend, precision=precision)
    theta = res.theta if res.theta is not None else np.zeros(sub.n_params)
    training = {"seed": int(seed), "tasks": [int(k) for k in indices], "wall_time_s": res.wall_time_s}
    training["config"] = {"tshc": config.to_dict(), "backend": backend, "precision": precision, "prune": prune}
    doc = controller_dict(sub, theta, training=training, backend=backend if backend != "ray" else "numba")
    return {"doc": doc, "wall_time_s": res.wall_time_s, "rollout_steps": res.rollout_steps}


def train_partition(
    problem: Problem,
    groups: Sequence[Sequence[int]],
    config: Any,
    seed: int,
    backend: str = "numba",
    precision: str = "float64",
    prune: bool = False,
    workers: int = 1,
) -> list[dict]:
    """Train one network per group (member m with seed ``seed + m``); ``workers`` processes in parallel.

    Returns per member ``{"doc", "wall_time_s", "rollout_steps"}``; each doc is certified in float64.
    """
    if not (isinstance(workers, int) and workers >= 1):
        raise ValueError(f"workers: {workers!r} must be an integer >= 1")
    jobs = [(problem, list(g), config, seed + m, backend, precision, prune) for m, g in enumerate(groups)]
    if workers == 1 or len(jobs) == 1:
        return [_train_member(j) for j in jobs]
    with ProcessPoolExecutor(max_workers=min(workers, len(jobs))) as pool:
        return list(pool.map(_train_member, jobs))


def auto_partition(
    problem: Problem,
    config: Any,
    seed: int,
    max_members: int = 8,
    backend: str = "numba",
    precision: str = "float64",
    prune: bool = False,
    task_indices: Sequence[int] | None = None,
    first_seed_offset: int = 0,
) -> list[dict]:
    """Peel: train on all remaining tasks, keep what the network certifiably solves as a member, repeat.

    Stops when every task is encoded or after ``max_members`` members (the remaining tasks are then left out;
    the file lists which tasks no member solves). ``task_indices`` limits it to those tasks (for repairing the
    leftovers of a hand partition); member m trains with seed ``seed + first_seed_offset + m``.
    """
    if not (isinstance(max_members, int) and max_members >= 1):
        raise ValueError(f"max_members: {max_members!r} must be an integer >= 1")
    remaining = list(range(problem.n_tasks)) if task_indices is None else [int(k) for k in task_indices]
    members: list[dict] = []
    while remaining and len(members) < max_members:
        m = len(members) + first_seed_offset
        out = _train_member((problem, remaining, config, seed + m, backend, precision, prune))
        solved = [remaining[j] for j, t in enumerate(out["doc"]["tasks"]) if t["result"]["solved"]]
        if not solved:
            break
        if len(solved) < len(remaining):
            # certify the member on exactly the tasks it solves (lanes are independent: same results)
            theta = np.asarray(out["doc"]["network"]["theta"], dtype=np.float64)
            sub = sub_problem(problem, solved)
            out["doc"] = controller_dict(sub, theta, training=dict(out["doc"]["training"], tasks=solved))
        members.append(out)
        remaining = [k for k in remaining if k not in set(solved)]
    return members


def partition_doc(
    members: Sequence[dict],
    problem: Problem,
    training: dict | None = None,
    rule: str = "nearest_reached_goal",
    heading_weight: float = HEADING_WEIGHT,
) -> dict:
    """The partitioned controller file from member documents (:func:`train_partition` / :func:`auto_partition`).

    ``rule``: ``nearest_reached_goal`` (dispatch by setpoint, mirrored; heading-range partitions) or
    ``nearest_start`` (dispatch by start pose, not mirrored: ``dispatch.starts`` records per member the start
    poses ``[x, y, psi]`` of its tasks, the poses it owns; for :func:`split_by_start` groups)."""
    docs = [m["doc"] if "doc" in m else m for m in members]
    if not docs:
        raise ValueError("members: a partitioned controller needs at least one member")
    if rule not in DISPATCH_RULES:
        raise ValueError(f"rule: {rule!r} must be one of {', '.join(DISPATCH_RULES)}")
    covered: set[int] = set()
    for d in docs:
        tasks = d.get("training", {}).get("tasks")
        solved = [t for t, rec in zip(tasks or [], d["tasks"], strict=False) if rec["result"]["solved"]]
        covered.update(int(k) for k in solved)
    doc: dict[str, Any] = {
        "format": PARTITION_FORMAT,
        "tshc_version": tshc_version(),
        "dispatch": {"rule": rule, "heading_weight": float(heading_weight), "mirror": rule != "nearest_start"},
        "n_tasks": problem.n_tasks,
        "tasks_solved": sorted(covered),
        "members": list(docs),
    }
    if rule == "nearest_start":
        doc["dispatch"]["starts"] = [[[float(c) for c in t["start"][:3]] for t in d["tasks"]] for d in docs]
    if training is not None:
        doc["training"] = dict(training)
    return check_partition(doc) if rule == "nearest_start" else doc


def verify_partition(doc: dict, backend: str = "numba") -> list[str]:
    """Re-simulate every member's tasks (tshc.files.controller_file.verify); failures prefixed ``members[m]``."""
    check_partition(doc)
    out: list[str] = []
    for m, d in enumerate(doc["members"]):
        out.extend(f"members[{m}]: {f}" for f in verify(d, backend=backend))
    return out


def write_partition(path: str | os.PathLike, doc: dict) -> None:
    """Write atomically (a failed write leaves an existing file untouched)."""
    import json

    check_partition(doc)
    write_text_atomic(path, json.dumps(doc, indent=1) + "\n")
