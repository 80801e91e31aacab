"""Partitioned controllers (``tshc-partition/1``, docs/format.md): several trained controllers and a dispatcher.

``dispatch.rule = nearest_reached_goal`` (heading ranges): the member whose reached goal is nearest to the setpoint
serves it, after control mirroring where the plant has a symmetry. ``nearest_start`` (the start poses of a parking
grid): the member that was trained on the start pose nearest to the start pose drives it
(:func:`tshc.online.poses.start_distance`). The members' plant needs a pose (``Plant.pose_states``). This module
reads and checks the file and holds :class:`PartitionedController`; :mod:`tshc.search.partition` trains, writes and
verifies partitions.
"""

from __future__ import annotations

import json
import math
import os
from collections.abc import Sequence
from typing import Any

import numpy as np

from tshc.files.controller_file import problem_from_dict, require_integrity
from tshc.online.controller import DOCUMENT_READERS, Controller
from tshc.online.mirror import in_reflected_half, mirror_state, symmetry
from tshc.online.poses import HEADING_WEIGHT, check_pose, nearest_start, pose_index
from tshc.problem.rewards import wrap_angle

PARTITION_FORMAT = "tshc-partition/1"
#: ``nearest_reached_goal``: by setpoint (heading ranges); ``nearest_start``: by start pose (parking grids)
DISPATCH_RULES = ("nearest_reached_goal", "nearest_start")


def is_partition(doc: Any) -> bool:
    """Whether a parsed JSON document is a partitioned controller file."""
    return isinstance(doc, dict) and doc.get("format") == PARTITION_FORMAT


def check_partition(doc: Any) -> dict:
    """Validate a partitioned controller document (each member as a controller file); ValueError naming the field."""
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
    plants = []
    for m, d in enumerate(members):
        try:
            problem, _theta = problem_from_dict(d)
            if not isinstance(d.get("goal_tuples"), list):
                raise ValueError("goal_tuples: a member needs its goal tuples for dispatch")
        except ValueError as e:
            raise ValueError(f"members[{m}].{e}") from None
        plants.append(problem.plant)
    names = sorted({p.name for p in plants})
    if len(names) != 1:
        raise ValueError(f"members[*].model.name: the members of a partition share one plant, got {names}")
    plant = plants[0]
    if plant.pose_states is None:
        raise ValueError(
            f"members[*].model.name: partitioned dispatch needs a plant with a pose (Plant.pose_states), "
            f"{plant.name} has none"
        )
    if disp["rule"] == "nearest_reached_goal" and disp.get("mirror", True):
        symmetry(plant, "dispatch.mirror")
    if disp["rule"] == "nearest_start":
        _check_starts(disp.get("starts"), members, pose_index(plant))
    return doc


def _check_starts(starts: Any, members: list, pose: tuple[int, int, int]) -> None:
    """``dispatch.starts`` of a start-pose partition: per member the ``[x, y, psi]`` of each of its tasks' start
    poses, in task order (the poses it owns)."""
    if not isinstance(starts, list) or len(starts) != len(members):
        raise ValueError(
            f"dispatch.starts: must be a list with one list of start poses per member ({len(members)} members)"
        )
    for m, (own, d) in enumerate(zip(starts, members, strict=True)):
        where = f"dispatch.starts[{m}]"
        want = [[float(t["start"][i]) for i in pose] for t in d["tasks"]]
        if not isinstance(own, list) or len(own) != len(want):
            raise ValueError(f"{where}: must list the {len(want)} start poses of members[{m}].tasks")
        for i, p in enumerate(own):
            ok = isinstance(p, list) and len(p) == 3
            ok = ok and all(isinstance(c, (int, float)) and not isinstance(c, bool) for c in p)
            if not ok or not all(math.isfinite(c) for c in p):
                raise ValueError(f"{where}[{i}]: {p!r} must be 3 finite numbers [x m, y m, psi rad]")
            if [float(c) for c in p] != want[i]:
                raise ValueError(
                    f"{where}[{i}]: {p!r} is not the start pose {want[i]} of members[{m}].tasks[{i}] (an edited file?)"
                )


def read_partition(path: str | os.PathLike) -> dict:
    """Load and validate a partitioned controller file."""
    with open(path, encoding="utf-8") as f:
        doc = json.load(f)
    return check_partition(doc)


class PartitionedController:
    """The online interface of :class:`tshc.online.Controller` over several members and a dispatcher.

    ``dispatch.rule = nearest_reached_goal`` (heading ranges): :meth:`plan` picks the member by setpoint.
    ``nearest_start`` (start poses of a parking grid): :meth:`dispatch_start` picks the member that owns the
    training start pose nearest to the start pose (:func:`tshc.online.poses.start_distance`, ties to the first
    member, then its first pose), and :meth:`drive_from` / :meth:`drive` drive it."""

    def __init__(self, doc: dict) -> None:
        check_partition(doc)
        self.doc = doc
        self.members = [Controller.from_dict(d) for d in doc["members"]]
        self.plant = self.members[0].plant
        self.rule = str(doc["dispatch"]["rule"])
        self.heading_weight = float(doc["dispatch"].get("heading_weight", HEADING_WEIGHT))
        #: per member the start poses ``(x, y, psi)`` it owns (start-pose partitions; empty lists otherwise)
        self.starts: list[list[tuple[float, ...]]] = [
            [tuple(float(c) for c in pose) for pose in own] for own in doc["dispatch"].get("starts") or []
        ] or [[] for _ in self.members]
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
        ix, iy, ip = pose_index(self.plant)
        best: tuple[float, int, np.ndarray | None] = (math.inf, 0, None)
        for m, c in enumerate(self.members):
            for g in c.goal_tuples:
                r = g["reached"]
                cost = math.hypot(r[ix] - z[ix], r[iy] - z[iy]) + w * abs(wrap_angle(float(r[ip]) - float(z[ip])))
                if cost < best[0]:
                    best = (cost, m, g["intended"])
        if best[2] is None:
            raise ValueError("goal_tuples: no member solves any task")
        return best[1], np.array(best[2], dtype=np.float64)

    def dispatch_start(self, start: Sequence[float], heading_weight: float | None = None) -> tuple[int, int, float]:
        """``(member, pose, distance)``: the member owning the training start pose nearest to ``start``, the
        index of that pose in the member's list (= its task index) and the distance
        (:func:`tshc.online.poses.start_distance` with ``dispatch.heading_weight``). Ties: the first member, then
        its first pose. Start-pose partitions only."""
        if self.rule != "nearest_start":
            raise ValueError(
                f"dispatch.rule: {self.rule} dispatches by setpoint (plan); start-pose dispatch needs nearest_start"
            )
        z = check_pose(start, self.plant, "start")
        ix, iy, ip = pose_index(self.plant)
        w = self.heading_weight if heading_weight is None else float(heading_weight)
        flat = [(m, i) for m, own in enumerate(self.starts) for i in range(len(own))]
        j, dist = nearest_start([self.starts[m][i] for m, i in flat], (z[ix], z[iy], z[ip]), w)
        return flat[j][0], flat[j][1], dist

    def plan(self, setpoint: Sequence[float], heading_weight: float | None = None) -> tuple[np.ndarray, bool, int]:
        """``(goal, mirror, member)``: mirroring as for one network, then the dispatch rule."""
        mirror = self.plant.mirror is not None and in_reflected_half(self.plant, setpoint)
        z = mirror_state(self.plant, setpoint) if mirror else list(setpoint)
        member, goal = self.select(z, heading_weight)
        return (np.array(mirror_state(self.plant, goal)) if mirror else goal), mirror, member

    def reset(self, start_state: Sequence[float], mirror: bool = False, member: int = 0) -> None:
        if not (isinstance(member, (int, np.integer)) and 0 <= member < len(self.members)):
            raise ValueError(f"member: {member!r} must be an integer in [0, {len(self.members) - 1}]")
        self.active = int(member)
        self.members[self.active].reset(start_state, mirror)

    def act(self, state: Sequence[float] | np.ndarray, goal: Sequence[float] | np.ndarray) -> np.ndarray:
        """Controls of the active member (set by :meth:`reset`)."""
        return self.members[self.active].act(state, goal)

    def drive(
        self,
        setpoint: Sequence[float],
        start: Sequence[float] | None = None,
        t_max: int | None = None,
        obstacles: Sequence | None = None,
        weights: Sequence[float] | None = None,
        strict: bool = False,
    ) -> dict:
        """Select the member and drive it in simulation (:meth:`tshc.online.Controller.drive`): by setpoint
        (``nearest_reached_goal``; the member's own plan picks the same goal tuple, the global nearest one being
        nearest within it too; ``weights`` and ``strict`` are that plan's) or by ``start`` (``nearest_start``;
        default: every state 0)."""
        z0 = (0.0,) * self.plant.n_state if start is None else start
        if self.rule == "nearest_start":
            member = self.dispatch_start(z0)[0]
            out = self.members[member].drive(
                setpoint, start=z0, t_max=t_max, obstacles=obstacles, weights=weights, strict=strict
            )
        else:
            _goal, _mirror, member = self.plan(setpoint)
            out = self.members[member].drive(
                setpoint,
                start=z0,
                t_max=t_max,
                heading_weight=self.heading_weight,
                obstacles=obstacles,
                weights=weights,
                strict=strict,
            )
        out["member"] = member
        return out

    def drive_from(
        self,
        start: Sequence[float],
        goal: Sequence[float] | None = None,
        t_max: int | None = None,
        obstacles: Sequence | None = None,
    ) -> dict:
        """Start-pose dispatch (:meth:`dispatch_start`), then the member's
        :meth:`tshc.online.Controller.drive_from`, whose nearest task is the owner of the dispatched pose; adds
        ``member``."""
        member, _i, _d = self.dispatch_start(start)
        out = self.members[member].drive_from(start, goal, t_max, obstacles, self.heading_weight)
        out["member"] = member
        return out


def _read_partition_document(doc: dict, path: str, check_hash: bool) -> PartitionedController:
    """:meth:`tshc.online.Controller.load` of a partitioned file: every member's hashes checked first."""
    if check_hash:
        for m, d in enumerate(doc.get("members") or []):
            require_integrity(d, f"{path}: members[{m}]")
    return PartitionedController(doc)


DOCUMENT_READERS[PARTITION_FORMAT] = _read_partition_document


def load_any(path: str | os.PathLike, check_hash: bool = True) -> Controller | PartitionedController:
    """A :class:`tshc.online.Controller` for a controller file, a :class:`PartitionedController` for a partition
    file (:meth:`tshc.online.Controller.load`)."""
    return Controller.load(path, check_hash=check_hash)
