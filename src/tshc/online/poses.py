"""Poses of a plant with a footprint (``Plant.pose_states``: x, y, heading): checking a pose from the caller, the
start-pose distance of start-pose dispatch, and obstacles from their file form.

``start_distance`` is the metric of :meth:`tshc.online.Controller.nearest_task`, of a partition by start pose
(``dispatch.rule = nearest_start``) and of :func:`tshc.search.partition.split_by_start`.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

from tshc.plants import Plant
from tshc.problem.rewards import wrap_angle

#: Weight of the wrapped heading difference of the partition dispatcher's metric: metres per radian.
HEADING_WEIGHT = 1.0


def start_distance(a: Sequence[float], b: Sequence[float], heading_weight: float = HEADING_WEIGHT) -> float:
    """Distance of two poses ``(x, y, psi, ...)``: ``sqrt(dx^2 + dy^2 + (w * wrap(dpsi))^2)`` with the heading
    difference wrapped into (-pi, pi] and ``w = heading_weight`` metres per radian (default 1 m/rad: 4 deg count as
    7 cm)."""
    return math.sqrt(start_distance2(a, b, heading_weight))


def start_distance2(a: Sequence[float], b: Sequence[float], w: float) -> float:
    """The square of :func:`start_distance`, in the operation order of the C dispatcher (bit for bit)."""
    dx = float(b[0]) - float(a[0])
    dy = float(b[1]) - float(a[1])
    h = w * wrap_angle(float(b[2]) - float(a[2]))
    return dx * dx + dy * dy + h * h


def nearest_start(
    starts: Sequence[Sequence[float]], z: Sequence[float], heading_weight: float = HEADING_WEIGHT
) -> tuple[int, float]:
    """``(index, distance)`` of the pose in ``starts`` nearest to pose ``z`` (:func:`start_distance`); ties go to
    the first. ValueError for an empty list."""
    best, best_d2 = -1, math.inf
    for i, s in enumerate(starts):
        d2 = start_distance2(s, z, heading_weight)
        if d2 < best_d2:
            best, best_d2 = i, d2
    if best < 0:
        raise ValueError("starts: no start pose to dispatch to")
    return best, math.sqrt(best_d2)


def pose_index(plant: Plant, what: str = "start") -> tuple[int, int, int]:
    """The indices of the plant's pose states (x, y, heading); ValueError naming ``what`` when it has none."""
    if plant.pose_states is None:
        raise ValueError(f"{what}: {plant.name} has no pose states (Plant.pose_states: x, y, heading)")
    ix, iy, ip = (plant.states.index(s) for s in plant.pose_states)
    return ix, iy, ip


def pose_of(plant: Plant, z: Sequence[float]) -> tuple[float, float, float]:
    """The pose ``(x, y, heading)`` of state ``z``."""
    ix, iy, ip = pose_index(plant)
    return float(z[ix]), float(z[iy]), float(z[ip])


def _finite_numbers(z: Any) -> list[float] | None:
    """``z`` as a list of finite floats, or None (a string, a non-number, NaN or an infinity)."""
    if isinstance(z, (str, bytes)):
        return None
    try:
        vals = [float(c) for c in z]
    except (TypeError, ValueError):
        return None
    return vals if all(math.isfinite(c) for c in vals) else None


def check_state(z: Any, plant: Plant, name: str) -> list[float]:
    """Every state of ``plant`` from the caller, as finite floats; ValueError naming ``name`` for another length, a
    string, a non-number or a NaN / infinity (a measured state with them would give meaningless controls)."""
    vals = _finite_numbers(z)
    n = plant.n_state
    if vals is None or len(vals) != n:
        raise ValueError(f"{name}: {z!r} must be {n} finite numbers ({', '.join(plant.states)})")
    return vals


def check_pose(z: Any, plant: Plant, name: str = "start") -> tuple[float, ...]:
    """A state from the caller: the 3 pose numbers (the other states 0: the bicycle standing) or every state,
    finite; ValueError naming ``name`` otherwise."""
    pose = pose_index(plant, name)
    vals = _finite_numbers(z)
    n = plant.n_state
    if vals is None or len(vals) not in (3, n):
        raise ValueError(
            f"{name}: {z!r} must be 3 finite numbers (the pose {', '.join(plant.pose_states or ())}) or {n} "
            f"({', '.join(plant.states)})"
        )
    if len(vals) == n:
        return tuple(vals)
    out = [0.0] * n
    for i, v in zip(pose, vals, strict=True):
        out[i] = v
    return tuple(out)


def obstacles_from(obstacles: Any, where: str = "obstacles") -> tuple:
    """:class:`tshc.problem.geometry.Obstacle` objects from a list of obstacles or their file form (docs/format.md)."""
    from tshc.problem.geometry import obstacle_from

    if isinstance(obstacles, dict) and "obstacles" in obstacles:
        obstacles = obstacles["obstacles"]
    if not isinstance(obstacles, (list, tuple)):
        raise ValueError(f"{where}: must be a list of obstacles ({{'polygon': ring}} or {{'parts': [ring, ...]}})")
    return tuple(obstacle_from(o, f"{where}[{i}]") for i, o in enumerate(obstacles))
