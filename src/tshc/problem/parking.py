"""Parking scenarios as task sets: parallel parking and reverse bay parking (semantics §10 obstacles).

Every scenario is a street scene of convex polygons (kerb or back wall, the opposite wall, the neighbour cars,
drawn with the ego car's footprint) and a grid of start poses in the aisle; each task drives the footprint from one
start pose into the slot and holds it there at a standstill. Tolerances (``PARK_TOLERANCE``): 0.1 m, 1 deg,
|v| <= 0.1 m/s, held for ``t_goal`` consecutive steps (eq. 2). The reference point is the rear axle (semantics §1).

Parallel parking: slot length = car length + ``margin`` (0.5 to 2.0 m), the kerb along y = 0, one parked car
behind and one in front of the slot, the car parked heading 0 in the slot's middle, the opposite wall ``aisle``
(default 6.0 m) beyond the parked cars' outer side. Reverse bay parking: bay width
= car width + ``extra`` (0.45 to 1.4 m), the back wall behind the bay, a parked car in each neighbouring bay, the
car parked nose out (heading +90 deg).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

from tshc.files.validate import is_num
from tshc.plants.bicycle import BicycleParams
from tshc.problem import Problem
from tshc.problem.constraints import KMH, VVC
from tshc.problem.features import Features
from tshc.problem.geometry import Obstacle, box
from tshc.problem.networks import MLP
from tshc.problem.tasks import DEG, Task, TaskSet

PARK_TOLERANCE = {"distance": 0.1, "heading": 1.0 * DEG, "speed": 0.1}
SCENARIOS = ("parallel", "bay")
#: scenario -> its default size (parallel: slot margin, bay: extra bay width; m)
DEFAULT_SIZE = {"parallel": 2.0, "bay": 1.4}
#: ranges the builders accept (m)
MARGIN_RANGE = (0.5, 2.0)
#: parallel parking: the aisle's width from the parked cars' outer side to the opposite wall (m), default and range.
#: 6.0 m leaves room for the textbook manoeuvre from every row of the start grid: from the row 2.2 m beside the
#: parked cars, the Reeds-Shepp approach swings the body up to 5.56 m beyond the cars' side (docs/experiments.md)
AISLE = 6.0
AISLE_RANGE = (4.0, 10.0)
EXTRA_RANGE = (0.45, 1.4)
#: parking-speed limits and time step of the scenarios' vehicle (m/s, s)
PARK_V = 5.0 * KMH
PARK_TS = 0.1


def park_params(car: str = "default", **kw) -> BicycleParams:
    """The scenarios' vehicle: a named car (:data:`tshc.plants.bicycle.CARS`) at parking speeds (|v| <= 5 km/h),
    ts = 0.1 s."""
    base = {"ts": PARK_TS, "v_min": -PARK_V, "v_max": PARK_V}
    return BicycleParams.car(car, **{**base, **kw})


@dataclass(frozen=True)
class Scene:
    """A scenario's geometry: the obstacles, the goal pose (x, y, psi) of the rear axle and the aisle the start
    poses fill: x range, y range and the start headings (rad)."""

    name: str
    obstacles: tuple[Obstacle, ...]
    goal: tuple[float, float, float]
    x_range: tuple[float, float]
    y_range: tuple[float, float]
    headings: tuple[float, ...]
    workspace: tuple[float, float, float, float]


def check_aisle(aisle: Any) -> float:
    """The parallel scene's aisle width (m) as a float; a ValueError naming ``aisle`` and its range otherwise."""
    if not is_num(aisle) or not AISLE_RANGE[0] <= aisle <= AISLE_RANGE[1]:
        raise ValueError(f"aisle: {aisle!r} must be a number in [{AISLE_RANGE[0]}, {AISLE_RANGE[1]}] m")
    return float(aisle)


def parallel_scene(params: BicycleParams, margin: float = 2.0, aisle: float = AISLE) -> Scene:
    """Parallel parking (module doc): slot of car length + ``margin`` between two parked cars at the kerb, the
    opposite wall ``aisle`` metres beyond the parked cars' outer side."""
    if not MARGIN_RANGE[0] <= margin <= MARGIN_RANGE[1]:
        raise ValueError(f"margin: {margin} must lie in [{MARGIN_RANGE[0]}, {MARGIN_RANGE[1]}] m")
    aisle = check_aisle(aisle)
    L, w = params.body_length, params.body_width
    slot = L + margin
    gap = 0.25  # parked cars stand 0.25 m from the kerb
    obstacles = (
        box(-slot / 2 - 2 * L, slot / 2 + 2 * L, -1.0, 0.0, "kerb"),
        box(-slot / 2 - L, -slot / 2, gap, gap + w, "car behind"),
        box(slot / 2, slot / 2 + L, gap, gap + w, "car in front"),
        box(-slot / 2 - 2 * L, slot / 2 + 2 * L, gap + w + aisle, gap + w + aisle + 1.0, "opposite wall"),
    )
    goal = ((params.body_rear - params.body_front) / 2, gap + w / 2, 0.0)
    y0 = gap + w + 1.2 + w / 2  # 1.2 m beside the parked cars
    return Scene(
        "parallel",
        obstacles,
        goal,
        x_range=(5.5, 7.5),
        y_range=(y0, y0 + 1.0),
        headings=(-4 * DEG, 0.0, 4 * DEG),
        workspace=(-slot / 2 - 2 * L, slot / 2 + 2 * L, 0.0, gap + w + aisle),
    )


def bay_scene(params: BicycleParams, extra: float = 1.4) -> Scene:
    """Reverse bay parking (module doc): bay of car width + ``extra``, parked cars in both neighbouring bays."""
    if not EXTRA_RANGE[0] <= extra <= EXTRA_RANGE[1]:
        raise ValueError(f"extra: {extra} must lie in [{EXTRA_RANGE[0]}, {EXTRA_RANGE[1]}] m")
    L, w = params.body_length, params.body_width
    bay = w + extra
    depth = L + 0.5
    obstacles = (
        box(-3 * bay, 3 * bay, -depth - 1.0, -depth, "back wall"),
        box(-bay - w / 2, -bay + w / 2, -depth + 0.25, -depth + 0.25 + L, "car left"),
        box(bay - w / 2, bay + w / 2, -depth + 0.25, -depth + 0.25 + L, "car right"),
        box(-3 * bay - 6.0, 3 * bay + 6.0, 7.5, 8.5, "opposite wall"),
    )
    goal = (0.0, -depth + 0.25 + params.body_rear, math.pi / 2)
    return Scene(
        "bay",
        obstacles,
        goal,
        x_range=(5.5, 7.5),
        y_range=(3.25, 4.25),
        headings=(-4 * DEG, 0.0, 4 * DEG),
        workspace=(-3 * bay - 6.0, 3 * bay + 6.0, -depth, 7.5),
    )


def _grid(lo: float, hi: float, n: int) -> list[float]:
    return [lo] if n == 1 else [lo + (hi - lo) * i / (n - 1) for i in range(n)]


def scenario_tasks(
    scene: Scene, nx: int = 5, ny: int = 5, t_max: int = 400, t_goal: int = 5, headings: tuple | None = None
) -> TaskSet:
    """One task per start pose of the ``nx`` x ``ny`` x headings grid in the aisle, at rest, to the parked pose."""
    for name, n in (("nx", nx), ("ny", ny)):
        if not (isinstance(n, int) and 1 <= n <= 50):
            raise ValueError(f"{name}: {n!r} must be an integer in [1, 50]")
    hs = scene.headings if headings is None else tuple(headings)
    tasks = []
    for psi in hs:
        for y in _grid(*scene.y_range, ny):
            for x in _grid(*scene.x_range, nx):
                tasks.append(
                    Task(
                        start=(x, y, psi, 0.0),
                        goal=(*scene.goal, 0.0),
                        tolerance=dict(PARK_TOLERANCE),
                        t_max=t_max,
                        t_goal=t_goal,
                        workspace=scene.workspace,
                        obstacles=scene.obstacles,
                    )
                )
    return TaskSet(tasks)


def scene(name: str, params: BicycleParams, size: float | None = None, aisle: float | None = None) -> Scene:
    """The named scenario (``parallel``: ``size`` = margin; ``bay``: extra width; defaults :data:`DEFAULT_SIZE`).
    ``aisle``: the parallel scene's aisle width (default :data:`AISLE`); the bay scene has none to set."""
    if name == "parallel":
        return parallel_scene(params, DEFAULT_SIZE[name] if size is None else size, AISLE if aisle is None else aisle)
    if name == "bay":
        if aisle is not None:
            raise ValueError("aisle: only the parallel scenario takes an aisle width")
        return bay_scene(params, DEFAULT_SIZE[name] if size is None else size)
    raise ValueError(f"scenario: {name!r} is not one of {', '.join(SCENARIOS)}")


#: the scenarios' controller: MLP-[5, 16, 2] on ``goal_delta_steer`` with these scales (m, m, rad, m/s), and a
#: spatial VVC of this radius (m): the speed window shrinks to the goal speed, 0, at the parked pose
LAYERS = (5, 16, 2)
FEATURE_SCALE = (2.0, 2.0, math.pi / 4, 1.0)
VVC_RADIUS = 3.0


def scenario_problem(
    name: str,
    nx: int = 5,
    ny: int = 5,
    t_max: int = 400,
    car: str = "default",
    size: float | None = None,
    aisle: float | None = None,
) -> Problem:
    """The problem of a named scenario (:func:`scene`): its ``nx`` x ``ny`` x 3 start poses, the scenarios' vehicle
    (:func:`park_params`) and controller (:data:`LAYERS`, :data:`FEATURE_SCALE`, :data:`VVC_RADIUS`)."""
    p = park_params(car)
    return Problem(
        tasks=scenario_tasks(scene(name, p, size, aisle), nx=nx, ny=ny, t_max=t_max),
        network=MLP(LAYERS),
        features=Features("goal_delta_steer", FEATURE_SCALE),
        model=p,
        vvc=VVC(kind="spatial", radius=VVC_RADIUS),
    )
