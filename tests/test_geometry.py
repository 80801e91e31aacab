"""Footprint, obstacles and the collision test (semantics §10): hand-made separating-axis cases, no tunnelling,
hand-computed clearance, and the kernel against an independent shapely check."""

from __future__ import annotations

import math

import numpy as np
import pytest

from tshc.engine import clearances, evaluate
from tshc.engine.numba_cpu import evaluate_numba
from tshc.plants.bicycle import BicycleParams
from tshc.problem import Problem
from tshc.problem import geometry as geo
from tshc.problem.features import Features
from tshc.problem.networks import MLP
from tshc.problem.tasks import Task

TOL = {"distance": 0.1, "heading": math.radians(1.0), "speed": 0.1}


def rect(cx, cy, length, width, psi):
    return np.array(geo.rotated_box(cx, cy, length, width, psi).parts[0])


def sat(a, b):
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    return geo.sat_overlap(a, len(a), b, len(b))


# ------------------------------------------------------------------------------------------- separating axes
def test_sat_axis_aligned_touching_overlapping_apart() -> None:
    a = [(0, 0), (2, 0), (2, 1), (0, 1)]
    assert sat(a, [(2, 0), (3, 0), (3, 1), (2, 1)])  # sharing an edge: touching is a collision
    assert sat(a, [(1.5, 0.5), (3, 0.5), (3, 2), (1.5, 2)])  # overlapping
    assert not sat(a, [(2.001, 0), (3, 0), (3, 1), (2.001, 1)])  # 1 mm apart
    assert sat(a, [(2, 1), (3, 1), (3, 2), (2, 2)])  # corner to corner


def test_sat_rotated_rectangles() -> None:
    # a square rotated 45 deg, its right corner at x = 1 + sqrt(2)/2 * sqrt(2) = 2 (half-diagonal 1)
    d = rect(1.0, 0.0, math.sqrt(2), math.sqrt(2), math.pi / 4)
    assert abs(d[:, 0].max() - 2.0) < 1e-12
    wall = lambda x0: [(x0, -1), (x0 + 1, -1), (x0 + 1, 1), (x0, 1)]  # noqa: E731
    assert sat(d, wall(2.0 - 1e-9))  # touching (within rounding)
    assert sat(d, wall(1.9))  # overlapping by 0.1
    assert not sat(d, wall(2.001))  # 1 mm apart
    # two rectangles 1.0 m long along the 30 deg line, centres c apart on it: the gap between their facing short
    # sides is c - 1 (1 m at c = 2, 1 mm at c = 1.001, an overlap of 1 mm at c = 0.999)
    u = (math.cos(math.pi / 6), math.sin(math.pi / 6))
    a = rect(0, 0, 1.0, 0.5, math.pi / 6)
    assert not sat(a, rect(2 * u[0], 2 * u[1], 1.0, 0.5, math.pi / 6))
    assert not sat(a, rect(1.001 * u[0], 1.001 * u[1], 1.0, 0.5, math.pi / 6))
    assert sat(a, rect(0.999 * u[0], 0.999 * u[1], 1.0, 0.5, math.pi / 6))


def test_sat_triangles() -> None:
    tri = [(0, 0), (2, 0), (0, 2)]  # hypotenuse x + y = 2
    # a square whose corner (1, 1) lies on the hypotenuse: touching
    assert sat(tri, [(1, 1), (2, 1), (2, 2), (1, 2)])
    e = 0.001 / math.sqrt(2)  # 1 mm along the hypotenuse's normal
    assert not sat(tri, [(1 + e, 1 + e), (2, 1 + e), (2, 2), (1 + e, 2)])
    assert sat(tri, [(1 - e, 1 - e), (2, 1 - e), (2, 2), (1 - e, 2)])
    # triangle against triangle, the edge normal of neither axis-aligned
    assert not sat(tri, [(2.001, 0.001), (3, 3), (0.001, 2.001)][::-1])
    assert sat(tri, [(1.0, 1.0), (3, 3), (0.5, 3)])


def test_polygon_distance_hand_computed() -> None:
    a = np.array([(0, 0), (2, 0), (2, 1), (0, 1)], dtype=float)
    b = np.array([(5, 3), (6, 3), (6, 4), (5, 4)], dtype=float)
    assert geo.polygon_distance(a, 4, b, 4) == pytest.approx(math.hypot(3, 2), abs=1e-12)  # corner to corner
    c = np.array([(0.5, 1.75), (1.5, 1.75), (1.0, 3.0)], dtype=float)
    assert geo.polygon_distance(a, 4, c, 3) == pytest.approx(0.75, abs=1e-12)  # edge to edge
    assert geo.polygon_distance(a, 4, a + 0.5, 4) == 0.0


# ------------------------------------------------------------------------------------------- bad polygons
@pytest.mark.parametrize(
    "ring, msg",
    [
        ([[0, 0], [1, 0], [1, 1], [0, 1]], "not closed"),
        ([[0, 0], [1, 0], [0, 0]], "at least 3"),
        ([[0, 0], [2, 0], [1, 0.2], [1, 1], [0, 1], [0, 0]], "not convex"),
        ([[0, 0], [1, 0], [2, 0], [0, 0]], "zero area"),
    ],
)
def test_bad_polygons_are_refused(ring, msg) -> None:
    with pytest.raises(ValueError, match=rf"task\.obstacles\[0\] \(kerb\)\.polygon: .*{msg}"):
        Task(
            start=(0, 0, 0, 0),
            goal=(1, 0, 0, 0),
            tolerance=TOL,
            t_max=10,
            obstacles=[{"name": "kerb", "polygon": ring}],
        )


def test_nonconvex_obstacle_as_union_of_parts_and_clockwise_input() -> None:
    ell = {"name": "L", "parts": [[[0, 0], [0, 1], [3, 1], [3, 0], [0, 0]], [[0, 1], [1, 1], [1, 3], [0, 3], [0, 1]]]}
    t = Task(start=(10, 10, 0, 0), goal=(11, 10, 0, 0), tolerance=TOL, t_max=10, obstacles=[ell])
    ob = t.obstacles[0]
    assert len(ob.parts) == 2
    # clockwise input is stored counter-clockwise (positive area)
    v = np.array(ob.parts[0])
    assert 0.5 * np.sum(v[:, 0] * np.roll(v[:, 1], -1) - np.roll(v[:, 0], -1) * v[:, 1]) == pytest.approx(3.0)
    assert Task.from_dict(t.to_dict()) == t


def test_start_pose_in_collision_is_refused() -> None:
    wall = {"name": "wall", "polygon": [[3, -2], [3.1, -2], [3.1, 2], [3, 2], [3, -2]]}
    ok = Task(start=(-2.0, 0, 0, 0), goal=(-5, 0, 0, 0), tolerance=TOL, t_max=10, obstacles=[wall])
    bad = Task(start=(-1.4, 0, 0, 0), goal=(-5, 0, 0, 0), tolerance=TOL, t_max=10, obstacles=[wall])  # front 3.0
    Problem(tasks=[ok])
    with pytest.raises(ValueError, match=r"tasks\[1\]\.start: .*touches tasks\[1\]\.obstacles\[0\] \(wall\)"):
        Problem(tasks=[ok, bad])


# ------------------------------------------------------------------------------------------- tunnelling
def _one(obstacles):
    return geo.pack_obstacles([obstacles])


def test_no_tunnelling_through_a_thin_wall_between_two_steps() -> None:
    """A 0.1 m wall at max speed: one step of ts = 0.5 s at v_max = 50 km/h moves the car 6.94 m, more than its
    5.4 m body and the wall together, so both end poses are clear; the sub-stepped sweep still hits the wall."""
    p = BicycleParams(ts=0.5)
    body = geo.body_array(p)
    ov, on, oc, npo = _one([geo.box(10.0, 10.1, -5.0, 5.0)])
    c = np.zeros((4, 2))
    x0 = 10.0 - p.body_front - 0.5  # front bumper 0.5 m before the wall
    x1 = x0 + p.ts * p.v_max  # Euler step straight ahead at v_max
    assert x1 - p.body_rear > 10.1  # the rear bumper is past the wall: the end pose alone misses it
    assert not geo.pose_hits(x0, 0.0, 0.0, 0, ov, on, oc, npo, body, c)
    assert not geo.pose_hits(x1, 0.0, 0.0, 0, ov, on, oc, npo, body, c)
    assert geo.sweep_hits(x0, 0.0, 0.0, x1, 0.0, 0.0, 0, ov, on, oc, npo, body, c)
    # a point needs at least 0.1 m of travel to cross the wall; the sweep tests poses at most SUBSTEP apart, so
    # whatever the phase of the sub-steps against the wall, one of them lands inside
    for shift in np.linspace(0.0, 0.2, 41):
        assert geo.sweep_hits(x0 - shift, 0.0, 0.0, x1 - shift, 0.0, 0.0, 0, ov, on, oc, npo, body, c)


@pytest.fixture(scope="module")
def wall_problem():
    """Cars at v_max driving at a 0.1 m wall with ts = 0.5 s (a step longer than body and wall) from several
    offsets; the network saturates the speed output (bias +20) and steers straight (zero weights)."""
    p = BicycleParams(ts=0.5)
    wall = geo.box(10.0, 10.1, -5.0, 5.0, name="wall")
    tasks = [
        Task(
            start=(10.0 - p.body_front - 0.5 - s, 0.0, 0.0, p.v_max),
            goal=(-20, 0, 0, 0),
            tolerance=TOL,
            t_max=4,
            obstacles=[wall],
        )
        for s in (0.0, 0.05, 0.13, 1.0, 3.0)
    ]
    prob = Problem(tasks=tasks, network=MLP((5, 2)), features=Features("goal_delta_steer"), model=p)
    theta = np.zeros(prob.n_params)
    theta[10] = 20.0  # bias of the speed output: u0 = tanh(20) = 1 -> v_max
    return prob, theta


def test_kernel_and_reference_crash_on_the_thin_wall(wall_problem) -> None:
    prob, theta = wall_problem
    for backend in ("numba", "python"):
        r = evaluate(prob, theta[None], backend)
        assert np.all(r.ret[0] == -np.inf), backend  # every car crashes into the wall
        assert np.all(r.steps[0] <= 2), backend  # within the first two steps (the wall is < 2 steps away)


# ------------------------------------------------------------------------------------------- clearance
def test_clearance_of_a_straight_pass_equals_the_gap() -> None:
    """Zero weights keep the steering at exactly 0 (the window's midpoint) and slow the car by 0.75 m/s^2: it
    drives straight along y = 0 past a parked box 2 m to its left, so the smallest distance is 2 - width/2."""
    p = BicycleParams()
    box = geo.box(8.0, 12.0, 2.0, 3.5, name="parked")
    t = Task(start=(0.0, 0.0, 0.0, 5.0), goal=(40, 0, 0, 0), tolerance=TOL, t_max=900, obstacles=[box])
    prob = Problem(tasks=[t], network=MLP((5, 2)), features=Features("goal_delta_steer"), model=p)
    theta = np.zeros(prob.n_params)
    (cl,) = clearances(prob, theta)
    assert cl == pytest.approx(2.0 - 0.5 * p.body_width, abs=1e-9)
    # the same from the plain-Python reference trajectory
    from tshc.engine.reference import rollout

    tr = rollout(prob, theta, 0, record=True)
    pk = prob.pack()
    assert geo.trajectory_clearance(tr["states"], 0, pk.obst, pk.body) == pytest.approx(cl, abs=1e-12)
    assert tr["final_state"][0] > 12.0 + p.body_rear  # the car did pass the box


# ------------------------------------------------------------------------------------------- against shapely
def _scene():
    return [
        geo.box(-6.0, 6.0, -6.0, -5.5, "kerb"),
        geo.rotated_box(2.0, 1.0, 4.5, 1.8, 0.3, "car"),
        geo.Obstacle(parts=(((-4.0, 2.0), (-2.0, 1.5), (-3.0, 4.0)),), name="tri"),
        geo.Obstacle(
            parts=(
                ((3.0, -3.0), (5.0, -3.0), (5.0, -2.0), (3.0, -2.0)),
                ((4.0, -2.0), (5.0, -2.0), (5.0, 0.0), (4.0, 0.0)),
            ),
            name="L",
        ),
    ]


def _shapely_hits(poses, p):
    shapely = pytest.importorskip("shapely")
    from shapely.geometry import Polygon

    union = shapely.union_all([Polygon(part) for ob in _scene() for part in ob.parts])
    return np.array([Polygon(geo.footprint_polygon(x, y, psi, p)).intersects(union) for x, y, psi in poses])


def test_compiled_pose_test_equals_shapely_on_random_poses() -> None:
    p = BicycleParams()
    ov, on, oc, npo = _one(_scene())
    body = geo.body_array(p)
    rng = np.random.default_rng(7)
    n = 5000
    poses = np.column_stack([rng.uniform(-10, 10, n), rng.uniform(-10, 10, n), rng.uniform(-np.pi, np.pi, n)])
    hits = geo.jitted()["pose_hits"]
    c = np.zeros((4, 2))
    ours = np.array([hits(x, y, s, 0, ov, on, oc, npo, body, c) for x, y, s in poses])
    ref = _shapely_hits(poses, p)
    assert 0.2 < ref.mean() < 0.8  # both outcomes are well represented
    assert np.array_equal(ours, ref)


def test_kernel_collision_equals_shapely_on_random_one_step_tasks() -> None:
    """One step of ts = 0.3 s from random clear poses at random speeds: the kernel crashes exactly when shapely
    finds the footprint touching the obstacles at one of the step's tested poses (semantics §10)."""
    p = BicycleParams(ts=0.3)
    rng = np.random.default_rng(11)
    n = 1500
    poses = np.column_stack([rng.uniform(-9, 9, n), rng.uniform(-9, 9, n), rng.uniform(-np.pi, np.pi, n)])
    clear = ~_shapely_hits(poses, p)
    poses = poses[clear][:600]
    v0 = rng.uniform(p.v_min + 1.3, p.v_max, len(poses))
    tasks = [
        Task(start=(x, y, s, v), goal=(30.0, 30.0, 0.0, 0.0), tolerance=TOL, t_max=1, obstacles=_scene())
        for (x, y, s), v in zip(poses, v0, strict=True)
    ]
    prob = Problem(tasks=tasks, network=MLP((5, 2)), features=Features("goal_delta_steer"), model=p)
    theta = np.zeros(prob.n_params)
    theta[11] = 0.3  # a constant steering output, so the heading turns during the step
    r = evaluate_numba(prob, theta[None])
    crashed = r.ret[0] == -np.inf
    # the tested poses: m = ceil(max corner displacement / SUBSTEP) points of the straight (x, y, psi) interpolation
    expect = []
    for k, t in enumerate(tasks):
        z1 = r.final_state[0, k]
        z0 = np.array(t.start)
        c0 = geo.footprint_polygon(*z0[:3], p)
        c1 = geo.footprint_polygon(*z1[:3], p)
        m = max(1, math.ceil(np.sqrt(((c1 - c0) ** 2).sum(axis=1)).max() / geo.SUBSTEP))
        sub = [z0[:3] + (i / m) * (z1[:3] - z0[:3]) for i in range(1, m + 1)]
        expect.append(_shapely_hits(sub, p).any())
    expect = np.array(expect)
    assert 0.05 < expect.mean() < 0.95
    assert np.array_equal(crashed, expect)


def test_car_gap_hand_computed() -> None:
    """The default footprint (rear axle at the origin, heading 0: x from -1.0 to 4.4, y +-0.95) against unit boxes:
    0.3 m beyond the front bumper gives 0.3, touching 0, overlapping by 0.2 gives -0.2; turned 90 deg, a box 0.3 m
    beside the right side (now the line x = 0.95) gives 0.3; a square turned 45 deg with its corner 0.5 m ahead
    of the bumper gives 0.5 (the footprint's axis; the square's own normals give less)."""
    p = BicycleParams()
    front, rear, hw = p.body_front, p.body_rear, 0.5 * p.body_width

    def gap(poly, psi):
        poly = np.asarray(poly, dtype=float)
        return geo.car_gap(0.0, 0.0, math.cos(psi), math.sin(psi), front, rear, hw, poly, len(poly), math.inf)

    def box(x0, x1, y0, y1):
        return geo.box(x0, x1, y0, y1).parts[0]

    assert gap(box(4.7, 5.7, -0.5, 0.5), 0.0) == pytest.approx(0.3)
    assert gap(box(4.4, 5.4, -0.5, 0.5), 0.0) == pytest.approx(0.0, abs=1e-12)
    assert gap(box(4.2, 5.2, -0.5, 0.5), 0.0) == pytest.approx(-0.2)
    assert gap(box(1.25, 2.25, 1.0, 2.0), math.pi / 2) == pytest.approx(0.3)
    assert gap(rect(4.9 + math.sqrt(0.5), 0.0, 1.0, 1.0, math.pi / 4), 0.0) == pytest.approx(0.5)
    # the search stops at the first axis with a gap above ``enough``: then the answer is above it
    poly = np.asarray(box(4.7, 5.7, -0.5, 0.5), dtype=float)
    assert geo.car_gap(0.0, 0.0, 1.0, 0.0, front, rear, hw, poly, 4, 0.1) > 0.1


def test_sweep_skip_of_parts_out_of_reach_equals_testing_every_pose() -> None:
    """``sweep_hits`` skips a part when the footprint is out of its reach for the whole step. On 2000 random steps
    placed near the obstacles (so that the skip is close to its bound), its answer equals the plain test of every
    interpolated pose with ``pose_hits``."""
    p = BicycleParams(ts=0.1)
    obstacles = _scene()
    ov, on, oc, npo = _one(obstacles)
    body = geo.body_array(p)
    c = np.zeros((4, 2))
    rng = np.random.default_rng(3)
    agree = hits = skipped_near = 0
    n = 0
    while n < 2000:
        x0, y0, p0 = rng.uniform(-9, 9), rng.uniform(-9, 9), rng.uniform(-np.pi, np.pi)
        if geo.pose_hits(x0, y0, p0, 0, ov, on, oc, npo, body, c):
            continue
        gap0 = min(
            geo.polygon_distance(geo.footprint_polygon(x0, y0, p0, p), 4, ov[0, q], on[0, q])
            for q in range(int(npo[0]))
        )
        if gap0 > 1.0:
            continue  # keep the steps that start near an obstacle
        step = rng.uniform(0.0, 0.8)
        dpsi = rng.uniform(-0.15, 0.15)
        direction = rng.uniform(-np.pi, np.pi)
        x1, y1, p1 = x0 + step * math.cos(direction), y0 + step * math.sin(direction), p0 + dpsi
        fast = geo.sweep_hits(x0, y0, p0, x1, y1, p1, 0, ov, on, oc, npo, body, c)
        c0 = geo.footprint_polygon(x0, y0, p0, p)
        c1 = geo.footprint_polygon(x1, y1, p1, p)
        m = max(1, math.ceil(np.sqrt(((c1 - c0) ** 2).sum(axis=1)).max() / geo.SUBSTEP))
        slow = any(
            geo.pose_hits(
                x0 + i / m * (x1 - x0), y0 + i / m * (y1 - y0), p0 + i / m * dpsi, 0, ov, on, oc, npo, body, c
            )
            for i in range(1, m + 1)
        )
        agree += fast == slow
        hits += slow
        skipped_near += (not slow) and gap0 < step
        n += 1
    assert agree == n
    assert 0.1 * n < hits < 0.9 * n and skipped_near > 100  # both outcomes, and clear steps close to the bound


# ------------------------------------------------------------------------------------------- generated code
@pytest.mark.parametrize("trace", [False, True])
def test_collision_code_only_in_obstacle_kernels(trace) -> None:
    """Without obstacles the generated kernel holds no collision code (its throughput and bits are the
    obstacle-free kernel's); with them the geometry functions and their arrays are threaded through."""
    from tshc.engine import codegen
    from tshc.plants import get_plant

    plant = get_plant("kinematic_bicycle")
    args = (plant, "goal_delta_steer", codegen.NET_MLP, False, False, "float64", True)
    plain = codegen.generate(*args, trace=trace)
    obst = codegen.generate(*args, trace=trace, obstacles=True)
    for name in ("sweep_hits", "sat_overlap", "corners", "npo"):
        assert name not in plain
        assert name in obst
    assert obst.count("ov, on, oc, npo, body") >= (4 if trace else 2)
    with pytest.raises(ValueError, match="pose_states"):
        codegen.generate(
            get_plant("cartpole"), "cartpole_sincos", codegen.NET_MLP, False, False, "float64", True, obstacles=True
        )


def test_certificate_records_clearance_and_verify_rechecks_it(tmp_path) -> None:
    from tshc.files.controller_file import controller_dict, read_controller, verify, write_controller

    p = BicycleParams()
    box = geo.box(8.0, 12.0, 2.0, 3.5, name="parked")
    tasks = [
        Task(start=(0.0, y, 0.0, 5.0), goal=(40, 0, 0, 0), tolerance=TOL, t_max=300, obstacles=[box])
        for y in (0.0, -0.5)
    ] + [Task(start=(0.0, 0.0, 0.0, 5.0), goal=(40, 0, 0, 0), tolerance=TOL, t_max=300)]
    prob = Problem(tasks=tasks, network=MLP((5, 2)), features=Features("goal_delta_steer"), model=p)
    theta = np.zeros(prob.n_params)
    doc = controller_dict(prob, theta)
    cl = [t["result"].get("clearance") for t in doc["tasks"]]
    assert cl[0] == pytest.approx(2.0 - 0.95, abs=1e-9) and cl[1] == pytest.approx(2.5 - 0.95, abs=1e-9)
    assert cl[2] is None  # no obstacles, no clearance claim
    write_controller(tmp_path / "c.json", doc)
    back = read_controller(tmp_path / "c.json")
    assert back["tasks"][0]["obstacles"][0]["name"] == "parked"
    assert verify(back) == []
    back["tasks"][1]["result"]["clearance"] = 2.0
    assert any("clearance" in f for f in verify(back))


def test_a_wall_in_pieces_covers_the_same_region_and_hits_the_same_poses() -> None:
    """``wall`` splits a long box into pieces at most ``piece`` m long: the union is the box (shapely), and the
    compiled pose test gives the same answer for the pieces as for the one box on random poses."""
    shapely = pytest.importorskip("shapely")
    from shapely.geometry import Polygon
    from shapely.ops import unary_union

    w = geo.wall(-14.0, 14.0, -1.0, 0.0, "kerb", piece=2.0)
    assert len(w.parts) == 14 and all(max(x for x, _ in p) - min(x for x, _ in p) <= 2.0 + 1e-12 for p in w.parts)
    union = unary_union([Polygon(p) for p in w.parts])
    assert union.equals(shapely.box(-14.0, -1.0, 14.0, 0.0))
    tall = geo.wall(0.0, 1.0, 0.0, 5.0, piece=2.0)  # split along its longer side, y
    assert len(tall.parts) == 3
    p = BicycleParams()
    body = geo.body_array(p)
    hits = geo.jitted()["pose_hits"]
    c = np.zeros((4, 2))
    rng = np.random.default_rng(3)
    poses = np.column_stack([rng.uniform(-16, 16, 3000), rng.uniform(-6, 5, 3000), rng.uniform(-np.pi, np.pi, 3000)])
    packed = [_one([o]) for o in (w, geo.box(-14.0, 14.0, -1.0, 0.0))]
    res = [np.array([hits(x, y, s, 0, *pk, body, c) for x, y, s in poses]) for pk in packed]
    assert 0.1 < res[1].mean() < 0.9
    assert np.array_equal(res[0], res[1])
    with pytest.raises(ValueError, match="piece"):
        geo.wall(0, 1, 0, 1, piece=0.0)
