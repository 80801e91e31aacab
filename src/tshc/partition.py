"""Task partitioning (the paper's future work, Sect. IV-C): k networks, each trained on a subset of the
tasks, served through one dispatcher.

* :func:`split_by_heading` (by hand: contiguous heading ranges of equal task count) and :func:`train_partition`
  (one Algorithm 1 run per subset, in parallel processes where ``workers > 1``).
* :func:`auto_partition`: "grow subsets while one network still encodes them": train one network on all
  remaining tasks, keep the subset it certifiably solves as a member, and repeat on the rest.
* The file (``format: tshc-partition/1``, docs/format.md): ``members`` (each a complete controller
  document with its own tasks, results and goal tuples) and the ``dispatch`` rule ``nearest_reached_goal``: a
  setpoint is mirrored as for one network, then served by the member that holds the reached goal nearest to it
  (the cost of :meth:`tshc.deploy.Controller.for_setpoint`, over all members' goal tuples; ties to the first).
* :func:`verify_partition` re-simulates every member; :class:`PartitionedController` has the online interface of
  :class:`tshc.deploy.Controller`; :func:`export_partition_c` writes one C99 header with every member under its
  own prefix and a dispatcher.
"""

from __future__ import annotations

import dataclasses
import math
import os
from collections.abc import Sequence
from concurrent.futures import ProcessPoolExecutor
from typing import Any

import numpy as np

from tshc.controller_file import controller_dict, read_controller, tshc_version, verify, write_text_atomic
from tshc.deploy import HEADING_WEIGHT, Controller, mirror_state
from tshc.problem import Problem
from tshc.rewards import wrap_angle
from tshc.tasks import TaskSet

PARTITION_FORMAT = "tshc-partition/1"
DISPATCH_RULES = ("nearest_reached_goal",)


def is_partition(doc: Any) -> bool:
    """Whether a parsed JSON document is a partitioned controller file."""
    return isinstance(doc, dict) and doc.get("format") == PARTITION_FORMAT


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


def _train_member(args: tuple) -> dict:
    """One member: Algorithm 1 on the subset; returns its controller document and training figures."""
    problem, indices, config, seed, backend, precision, prune = args
    from tshc.runner import run_tshc

    sub = sub_problem(problem, indices)
    evaluator = None
    if prune:
        from tshc.pruning import PrunedEvaluator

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


def partition_doc(members: Sequence[dict], problem: Problem, training: dict | None = None) -> dict:
    """The partitioned controller file from member documents (:func:`train_partition` / :func:`auto_partition`)."""
    docs = [m["doc"] if "doc" in m else m for m in members]
    if not docs:
        raise ValueError("members: a partitioned controller needs at least one member")
    covered: set[int] = set()
    for d in docs:
        tasks = d.get("training", {}).get("tasks")
        solved = [t for t, rec in zip(tasks or [], d["tasks"], strict=False) if rec["result"]["solved"]]
        covered.update(int(k) for k in solved)
    doc = {
        "format": PARTITION_FORMAT,
        "tshc_version": tshc_version(),
        "dispatch": {"rule": "nearest_reached_goal", "heading_weight": HEADING_WEIGHT, "mirror": True},
        "n_tasks": problem.n_tasks,
        "tasks_solved": sorted(covered),
        "members": list(docs),
    }
    if training is not None:
        doc["training"] = dict(training)
    return doc


def check_partition(doc: Any) -> dict:
    """Validate a partitioned controller document (each member as a controller file); ValueError naming the field."""
    from tshc.controller_file import problem_from_dict

    if not is_partition(doc):
        raise ValueError(
            f"format: expected {PARTITION_FORMAT!r}, got {doc.get('format') if isinstance(doc, dict) else doc!r}"
        )
    disp = doc.get("dispatch")
    if not isinstance(disp, dict) or disp.get("rule") not in DISPATCH_RULES:
        raise ValueError(f"dispatch.rule: must be one of {', '.join(DISPATCH_RULES)}")
    hw = disp.get("heading_weight", HEADING_WEIGHT)
    if not (isinstance(hw, (int, float)) and math.isfinite(hw) and hw >= 0):
        raise ValueError(f"dispatch.heading_weight: {hw!r} must be a finite number >= 0 (metres per radian)")
    members = doc.get("members")
    if not isinstance(members, list) or not members:
        raise ValueError("members: must be a non-empty list of controller documents")
    for m, d in enumerate(members):
        try:
            problem_from_dict(d)
            if not isinstance(d.get("goal_tuples"), list):
                raise ValueError("goal_tuples: a member needs its goal tuples for dispatch")
        except ValueError as e:
            raise ValueError(f"members[{m}].{e}") from None
    models = {d["model"]["name"] for d in members}
    if models != {"kinematic_bicycle"}:
        raise ValueError(f"members[*].model.name: partitioned dispatch is for kinematic_bicycle, got {sorted(models)}")
    return doc


def verify_partition(doc: dict, backend: str = "numba") -> list[str]:
    """Re-simulate every member's tasks (tshc.controller_file.verify); failures prefixed ``members[m]``."""
    check_partition(doc)
    out: list[str] = []
    for m, d in enumerate(doc["members"]):
        out.extend(f"members[{m}]: {f}" for f in verify(d, backend=backend))
    return out


def read_partition(path: str | os.PathLike) -> dict:
    """Load and validate a partitioned controller file."""
    import json

    with open(path, encoding="utf-8") as f:
        doc = json.load(f)
    return check_partition(doc)


def write_partition(path: str | os.PathLike, doc: dict) -> None:
    """Write atomically (a failed write leaves an existing file untouched)."""
    import json

    check_partition(doc)
    write_text_atomic(path, json.dumps(doc, indent=1) + "\n")


class PartitionedController:
    """The online interface of :class:`tshc.deploy.Controller` over several members and a dispatcher."""

    def __init__(self, doc: dict) -> None:
        check_partition(doc)
        self.doc = doc
        self.members = [Controller.from_dict(d) for d in doc["members"]]
        self.heading_weight = float(doc["dispatch"].get("heading_weight", HEADING_WEIGHT))
        self.active = 0

    @classmethod
    def load(cls, path: str | os.PathLike) -> PartitionedController:
        return cls(read_partition(path))

    @property
    def ts(self) -> float:
        return self.members[0].ts

    def select(self, z: Sequence[float], heading_weight: float | None = None) -> tuple[int, np.ndarray]:
        """``(member, intended goal)`` whose reached goal is nearest to ``z`` (already in the trained half)."""
        w = self.heading_weight if heading_weight is None else heading_weight
        best: tuple[float, int, np.ndarray | None] = (math.inf, 0, None)
        for m, c in enumerate(self.members):
            for g in c.goal_tuples:
                cost = math.hypot(g["reached"][0] - z[0], g["reached"][1] - z[1]) + w * abs(
                    wrap_angle(float(g["reached"][2]) - float(z[2]))
                )
                if cost < best[0]:
                    best = (cost, m, g["intended"])
        if best[2] is None:
            raise ValueError("goal_tuples: no member solves any task")
        return best[1], np.array(best[2], dtype=np.float64)

    def plan(self, setpoint: Sequence[float], heading_weight: float | None = None) -> tuple[np.ndarray, bool, int]:
        """``(goal, mirror, member)``: mirroring as for one network, then the dispatch rule."""
        mirror = wrap_angle(float(setpoint[2])) < 0.0
        z = mirror_state(setpoint) if mirror else list(setpoint)
        member, goal = self.select(z, heading_weight)
        return (np.array(mirror_state(goal)) if mirror else goal), mirror, member

    def reset(self, start_state: Sequence[float], mirror: bool = False, member: int = 0) -> None:
        if not (isinstance(member, (int, np.integer)) and 0 <= member < len(self.members)):
            raise ValueError(f"member: {member!r} must be an integer in [0, {len(self.members) - 1}]")
        self.active = int(member)
        self.members[self.active].reset(start_state, mirror)

    def act(self, state: Sequence[float] | np.ndarray, goal: Sequence[float] | np.ndarray) -> np.ndarray:
        """Controls of the active member (set by :meth:`reset`)."""
        return self.members[self.active].act(state, goal)

    def drive(
        self, setpoint: Sequence[float], start: Sequence[float] = (0.0, 0.0, 0.0, 0.0), t_max: int | None = None
    ) -> dict:
        """Plan, select the member and drive it in simulation (:meth:`tshc.deploy.Controller.drive`); the
        member's own plan picks the same goal tuple, the global nearest one being nearest within it too."""
        _goal, _mirror, member = self.plan(setpoint)
        out = self.members[member].drive(setpoint, start=start, t_max=t_max, heading_weight=self.heading_weight)
        out["member"] = member
        return out


def export_partition_c(doc: dict, name_prefix: str = "tshc") -> str:
    """One C99 header: every member under ``<prefix>_m<i>`` and the dispatcher ``<prefix>_plan`` /
    ``<prefix>_reset`` / ``<prefix>_step`` (bit-compatible with :class:`PartitionedController`)."""
    from tshc.controller_file import problem_from_dict
    from tshc.export_c import c_double, export_c

    check_partition(doc)
    p, P = name_prefix, name_prefix.upper()
    parts = [export_c(d, name_prefix=f"{p}_m{m}") for m, d in enumerate(doc["members"])]
    rows = []
    for m, d in enumerate(doc["members"]):
        problem_from_dict(d)
        for g in d["goal_tuples"]:
            rows.append((m, g["intended"], g["reached"]))
    n = len(rows)
    hw = float(doc["dispatch"].get("heading_weight", HEADING_WEIGHT))
    member_tab = ", ".join(str(r[0]) for r in rows) or "0"
    intended = (
        ",\n    ".join("{" + ", ".join(c_double(float(v)) for v in r[1][:4]) + "}" for r in rows) or "{0, 0, 0, 0}"
    )
    reached = (
        ",\n    ".join("{" + ", ".join(c_double(float(v)) for v in r[2][:4]) + "}" for r in rows) or "{0, 0, 0, 0}"
    )
    k = len(doc["members"])
    mem_fields = "\n".join(f"    {p}_m{m}_memory m{m};" for m in range(k))
    reset_cases = "\n".join(f"    case {m}: {p}_m{m}_reset(&mem->m{m}, start, mirror); break;" for m in range(k))
    step_cases = "\n".join(f"    case {m}: {p}_m{m}_step(&mem->m{m}, z, goal, a); break;" for m in range(k))
    dispatch = f"""
/* ---- partitioned controller: {k} members, dispatch by the nearest reached goal (tshc-partition/1) ---- */
#define {P}_N_MEMBERS {k}
#define {P}_N_GOALS {n}
#define {P}_HEADING_WEIGHT {c_double(hw)}
static const int {p}__goal_member[{max(n, 1)}] = {{{member_tab}}};
static const double {p}__goal_intended[{max(n, 1)}][4] = {{
    {intended}
}};
static const double {p}__goal_reached[{max(n, 1)}][4] = {{
    {reached}
}};
static inline double {p}__pwrap(double a)
{{
    double w = remainder(a, {c_double(2.0 * math.pi)});
    return w > {c_double(-math.pi)} ? w : w + {c_double(2.0 * math.pi)};
}}
typedef struct {{
    int member;
{mem_fields}
}} {p}_memory;
/* goal: the intended goal to feed {p}_step (real frame); *mirror as in a single controller's plan.
   Returns the member index, or -1 when no member has a goal tuple. */
static inline int {p}_plan(const double setpoint[4], double heading_weight, double goal[4], int *mirror)
{{
    double zz[4];
    int k, best = -1;
    double best_cost = INFINITY;
    *mirror = {p}__pwrap(setpoint[2]) < 0.0;
    zz[0] = setpoint[0];
    zz[1] = *mirror ? -setpoint[1] : setpoint[1];
    zz[2] = *mirror ? -setpoint[2] : setpoint[2];
    zz[3] = setpoint[3];
    for (k = 0; k < {P}_N_GOALS; ++k) {{
        double c = hypot({p}__goal_reached[k][0] - zz[0], {p}__goal_reached[k][1] - zz[1])
                   + heading_weight * fabs({p}__pwrap({p}__goal_reached[k][2] - zz[2]));
        if (c < best_cost) {{
            best_cost = c;
            best = k;
        }}
    }}
    if (best < 0) return -1;
    goal[0] = {p}__goal_intended[best][0];
    goal[1] = *mirror ? -{p}__goal_intended[best][1] : {p}__goal_intended[best][1];
    goal[2] = *mirror ? -{p}__goal_intended[best][2] : {p}__goal_intended[best][2];
    goal[3] = {p}__goal_intended[best][3];
    return {p}__goal_member[best];
}}
static inline void {p}_reset({p}_memory *mem, int member, const double start[4], int mirror)
{{
    mem->member = member;
    switch (member) {{
{reset_cases}
    default: break;
    }}
}}
static inline void {p}_step({p}_memory *mem, const double z[4], const double goal[4], double a[2])
{{
    switch (mem->member) {{
{step_cases}
    default: a[0] = 0.0; a[1] = 0.0; break;
    }}
}}
"""
    return "\n".join(parts) + dispatch


def load_any(path: str | os.PathLike, check_hash: bool = True) -> Controller | PartitionedController:
    """A :class:`Controller` for a controller file, a :class:`PartitionedController` for a partition file.
    ``check_hash``: refuse a file (or member) that does not match its recorded hashes (docs/format.md)."""
    import json

    from tshc.controller_file import require_integrity

    with open(path, encoding="utf-8") as f:
        doc = json.load(f)
    if is_partition(doc):
        if check_hash:
            for m, d in enumerate(doc.get("members") or []):
                require_integrity(d, f"{path}: members[{m}]")
        return PartitionedController(doc)
    return Controller.from_dict(
        read_controller(path, check_hash=check_hash)
    )  # the controller file's checks and messages
