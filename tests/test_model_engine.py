"""Model, constraints, rewards and rollout engine (semantics §1-5, 9).

Golden results, hand-computed steps and windows, VVC formulas, goal flag and F, crash and t_max, agreement
of the numba kernels (fast and libm) with the numpy oracle and the plain-Python reference, fastmath accuracy, a property
test of the applied controls, determinism and input validation.
"""

from __future__ import annotations

import math
import re

import numba
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from oracles.bicycle import bicycle_goal_flag, crash_flag, reference_step, windows
from oracles.numpy_engine import evaluate_numpy

from tshc.engine import EvalResult, evaluate
from tshc.engine import fastmath as fm
from tshc.engine.numba_cpu import BLOCK, evaluate_numba
from tshc.engine.reference import rollout
from tshc.files.controller_file import problem_from_dict
from tshc.plants.bicycle import PLANT as BICYCLE
from tshc.plants.bicycle import BicycleParams
from tshc.problem import Problem
from tshc.problem.constraints import KMH, VVC, VVC_KINDS, clip, rate_window, scale_output, vvc_bounds
from tshc.problem.features import Features
from tshc.problem.networks import MLP
from tshc.problem.rewards import GoalCounter, wrap_angle
from tshc.problem.tasks import Task, TaskSet, bicycle_tolerance, heading_grid

DEG = math.pi / 180.0
PAR = BicycleParams()  # semantics §1 defaults
FAR = (100.0, 100.0, 0.0, 0.0)  # a goal that no test rollout reaches
RTOL = 1e-9  # semantics §9

#: every engine: the numba kernel with fastmath and with libm elementary functions, the plain-Python reference and
#: the numpy oracle (tests/oracles/numpy_engine.py); the libm kernels (two more to compile) run in the slow set
BACKENDS = ("numpy", "numba_fast", pytest.param("numba_libm", marks=pytest.mark.slow), "python")


def run(backend: str, problem: Problem, thetas) -> EvalResult:
    thetas = np.atleast_2d(np.asarray(thetas, dtype=np.float64))
    if backend == "numba_fast":
        return evaluate_numba(problem, thetas, fast=True)
    if backend == "numba_libm":
        return evaluate_numba(problem, thetas, fast=False)
    if backend == "numpy":
        return evaluate_numpy(problem, thetas)
    return evaluate(problem, thetas, backend)


def assert_close(actual, expected, rtol: float = RTOL, what: str = "") -> None:
    """``|a - e| <= rtol * max(1, |e|)`` elementwise; non-finite values must match exactly."""
    a = np.asarray(actual, dtype=np.float64)
    e = np.asarray(expected, dtype=np.float64)
    assert a.shape == e.shape, what
    fin = np.isfinite(e)
    assert np.array_equal(np.isfinite(a), fin), f"{what}: finiteness differs"
    assert np.array_equal(a[~fin], e[~fin], equal_nan=True), f"{what}: non-finite values differ"
    err = np.abs(a[fin] - e[fin])
    tol = rtol * np.maximum(1.0, np.abs(e[fin]))
    assert np.all(err <= tol), f"{what}: max error {err.max(initial=0)} (tolerance {rtol} relative)"


def bits(a) -> np.ndarray:
    a = np.ascontiguousarray(a)
    return a.view(np.uint64) if a.dtype == np.float64 else a


def assert_bitwise(r1: EvalResult, r2: EvalResult) -> None:
    for name in ("solved", "steps", "path", "ret", "final_state"):
        a, b = getattr(r1, name), getattr(r2, name)
        assert a.dtype == b.dtype and a.shape == b.shape, name
        assert np.array_equal(bits(a), bits(b)), f"{name} differs bitwise"


def assert_agree(r: EvalResult, ref: EvalResult, what: str = "") -> None:
    """semantics §9 agreement: solved and steps exactly, P, J and the final state to 1e-9 relative."""
    assert np.array_equal(r.solved, ref.solved), f"{what}: solved differs"
    assert np.array_equal(r.steps, ref.steps), f"{what}: steps differ"
    assert_close(r.path, ref.path, what=f"{what} path")
    assert_close(r.ret, ref.ret, what=f"{what} ret")
    assert_close(r.final_state, ref.final_state, what=f"{what} final_state")


def const_problem(tasks, u0: float, u1: float, vvc: VVC | None = None, model: BicycleParams = PAR):
    """A problem whose network outputs ``(u0, u1)`` whatever its input: zero weights, biases atanh(u)."""
    net = MLP((4, 2))
    theta = np.zeros(net.n_params)
    theta[-2:] = [math.atanh(u0), math.atanh(u1)]
    prob = Problem(tasks=tasks, network=net, features=Features("goal_delta"), model=model, vvc=vvc or VVC())
    return prob, theta


# ----------------------------------------------------------------------------------------- 1. golden (semantics §9)
@pytest.mark.parametrize("backend", BACKENDS)
@pytest.mark.parametrize("case", [0, 1, 2])
def test_golden_bicycle_reproduced(golden_doc: dict, case: int, backend: str) -> None:
    doc = golden_doc["cases"][case]
    assert doc["model"]["name"] == "kinematic_bicycle"
    problem, theta = problem_from_dict(doc)
    res = run(backend, problem, theta)
    assert res.solved.shape == (1, len(doc["tasks"]))
    for k, task in enumerate(doc["tasks"]):
        exp = task["expected"]
        assert bool(res.solved[0, k]) is exp["solved"], f"task {k}"
        assert int(res.steps[0, k]) == exp["steps"], f"task {k}"
        assert_close(res.path[0, k], exp["path_length"], what=f"task {k} path_length")
        assert_close(res.final_state[0, k], exp["final_state"], what=f"task {k} final_state")


def test_golden_cases_cover_vvc_kinds_and_features(golden_doc: dict) -> None:
    bikes = [c for c in golden_doc["cases"] if c["model"]["name"] == "kinematic_bicycle"]
    assert {c["vvc"]["kind"] for c in bikes} == set(VVC_KINDS)
    assert {c["features"]["name"] for c in bikes} == {"goal_delta", "goal_delta_steer"}


@pytest.mark.parametrize("backend", BACKENDS)
@pytest.mark.parametrize("case", [3, 4])
def test_golden_cartpole_reproduced(golden_doc: dict, case: int, backend: str) -> None:
    """semantics §7 cart-pole cases: solved/steps exactly, final state to 1e-9 (the cart-pole has no path: P = 0)."""
    doc = golden_doc["cases"][case]
    assert doc["model"]["name"] == "cartpole"
    problem, theta = problem_from_dict(doc)
    res = run(backend, problem, theta)
    for k, task in enumerate(doc["tasks"]):
        exp = task["expected"]
        assert bool(res.solved[0, k]) is exp["solved"], f"task {k}"
        assert int(res.steps[0, k]) == exp["steps"], f"task {k}"
        assert_close(res.final_state[0, k], exp["final_state"], what=f"task {k} final_state")
        assert res.path[0, k] == 0.0
        assert res.ret[0, k] == (-np.inf if abs(exp["final_state"][0]) > 2.4 else -exp["steps"])


def test_cartpole_reference_step_by_hand() -> None:
    """semantics §7 at theta = 0.1 rad, at rest, F = +5 N (u = 0.5), computed here term by term."""
    from oracles.cartpole import reference_step

    from tshc.plants.cartpole import CartPoleParams

    p = CartPoleParams()
    th, F = 0.1, 5.0
    m, l, mp = 1.1, 0.5, 0.1
    s, c = math.sin(th), math.cos(th)
    thdd = (9.8 * s + c * (-F) / m) / (l * (4.0 / 3.0 - mp * c * c / m))
    xdd = (F + mp * l * (-thdd * c)) / m
    z, force = reference_step((0.0, 0.0, th, 0.0), (0.5,), p)
    assert force == 5.0
    assert z == pytest.approx((0.0, 0.02 * xdd, th, 0.02 * thdd), abs=1e-15)
    # by hand: (0.978367 - 4.522746) / 0.621665 = -5.70143;  (5 + 0.05 * 5.67295) / 1.1 = 4.80332
    assert thdd == pytest.approx(-5.70143, abs=1e-4) and xdd == pytest.approx(4.80332, abs=1e-4)


# ---------------------------------------------------------------------------- 2. one step and windows by hand
def test_reference_step_by_hand() -> None:
    z, delta_prev, u = (1.0, -2.0, 0.3, 2.0), 0.1, (0.5, -0.2)
    lo_v, hi_v, lo_d, hi_d = windows(z, delta_prev, FAR, PAR, VVC())
    # speed: rate window [2 - 4*0.01, 2 + 2.5*0.01] lies inside [-10, 50] km/h
    assert lo_v == pytest.approx(1.96, abs=1e-15) and hi_v == pytest.approx(2.025, abs=1e-15)
    # steering: 60 deg/s * 0.01 s = 0.010471975511965976 rad either side of 0.1, inside +-35 deg
    assert lo_d == pytest.approx(0.08952802448803403, abs=1e-16)
    assert hi_d == pytest.approx(0.11047197551196598, abs=1e-16)
    (x, y, psi, v), delta_t, v_t, dp = reference_step(z, delta_prev, u, FAR, PAR, VVC())
    assert v_t == pytest.approx(1.96 + 0.75 * 0.065, abs=1e-15)  # 2.00875
    assert v_t == pytest.approx(2.00875, abs=1e-15)
    assert delta_t == pytest.approx(0.1 - 0.2 * 0.010471975511965976, abs=1e-16)  # 0.09790560489760682
    assert delta_t == pytest.approx(0.09790560489760682, abs=1e-16)
    assert v == v_t
    assert x == pytest.approx(1.0 + 0.01 * 2.00875 * 0.955336489125606, abs=1e-15)  # cos(0.3)
    assert y == pytest.approx(-2.0 + 0.01 * 2.00875 * 0.29552020666133955, abs=1e-15)  # sin(0.3)
    assert psi == pytest.approx(0.3 + 0.01 * 2.00875 / 3.5 * 0.09821963397285374, abs=1e-15)  # tan(delta_t)
    assert x == pytest.approx(1.0191903217253107, abs=1e-15)
    assert y == pytest.approx(-1.9940637378486903, abs=1e-15)
    assert psi == pytest.approx(0.3005637105421228, abs=1e-15)
    assert dp == pytest.approx(-0.0200875, abs=1e-16)  # -ts * |v_t|


@pytest.mark.parametrize("backend", BACKENDS)
def test_engine_first_step_by_hand(backend: str) -> None:
    # the same numbers through each engine: one step from delta_prev = 0
    task = Task(start=(1.0, -2.0, 0.3, 2.0), goal=FAR, tolerance=bicycle_tolerance(), t_max=1)
    prob, theta = const_problem([task], 0.5, -0.2)
    res = run(backend, prob, theta)
    delta_t = 0.0 - 0.2 * 0.010471975511965976
    x = 1.0 + 0.01 * 2.00875 * 0.955336489125606
    y = -2.0 + 0.01 * 2.00875 * 0.29552020666133955
    psi = 0.3 + 0.01 * 2.00875 / 3.5 * math.tan(delta_t)
    assert not res.solved[0, 0] and res.steps[0, 0] == 1 and res.ret[0, 0] == -1.0
    np.testing.assert_allclose(res.final_state[0, 0], [x, y, psi, 2.00875], rtol=0, atol=1e-14)
    assert res.path[0, 0] == pytest.approx(-0.0200875, abs=1e-15)


def test_rate_window_and_scaling_plain_numbers() -> None:
    assert rate_window(0.5, 0.0, 1.0, -1.0, 1.0, 0.1) == pytest.approx((0.4, 0.6), abs=1e-16)
    assert rate_window(0.95, 0.0, 1.0, -1.0, 1.0, 0.1) == pytest.approx((0.85, 1.0), abs=1e-16)
    assert rate_window(0.05, 0.0, 1.0, -2.0, 1.0, 0.1) == pytest.approx((0.0, 0.15), abs=1e-16)
    # out of reach: collapse onto the reachable point nearest to the absolute window
    assert rate_window(3.0, 0.0, 1.0, -1.0, 1.0, 0.1) == (3.0 + -1.0 * 0.1, 3.0 + -1.0 * 0.1)
    assert rate_window(-3.0, 0.0, 1.0, -1.0, 1.0, 0.1) == (-3.0 + 1.0 * 0.1, -3.0 + 1.0 * 0.1)
    assert scale_output(-1.0, 2.0, 6.0) == 2.0
    assert scale_output(1.0, 2.0, 6.0) == 6.0
    assert scale_output(0.0, 2.0, 6.0) == 4.0
    assert scale_output(0.5, 2.0, 6.0) == 5.0
    assert scale_output(0.3, 7.0, 7.0) == 7.0
    assert clip(5.0, 0.0, 1.0) == 1.0 and clip(-5.0, 0.0, 1.0) == 0.0 and clip(0.25, 0.0, 1.0) == 0.25


def test_speed_window_clipped_by_absolute_limits() -> None:
    v = PAR.v_max - 0.01  # rate window [v - 0.04, v + 0.025] crosses v_max = 50 km/h
    lo, hi, _, _ = windows((0.0, 0.0, 0.0, v), 0.0, FAR, PAR, VVC())
    assert hi == PAR.v_max == 50.0 / 3.6
    assert lo == v + -4.0 * 0.01
    v = PAR.v_min + 0.02  # [v - 0.04, v + 0.025] crosses v_min = -10 km/h
    lo, hi, _, _ = windows((0.0, 0.0, 0.0, v), 0.0, FAR, PAR, VVC())
    assert lo == PAR.v_min == -10.0 / 3.6
    assert hi == v + 2.5 * 0.01


def test_speed_window_clipped_by_vvc() -> None:
    vvc = VVC("constant_margin", margin=5 * KMH)  # [-1.3888..., 1.3888...] around vg = 0
    lo, hi, _, _ = windows((0.0, 0.0, 0.0, 1.38), 0.0, FAR, PAR, vvc)
    assert lo == pytest.approx(1.34, abs=1e-15)
    assert hi == 5 / 3.6 == pytest.approx(1.3888888888888888, abs=1e-16)


def test_speed_window_empty_rate_limit_wins() -> None:
    vvc = VVC("constant_margin", margin=5 * KMH)
    # VVC window [-1.39, 1.39] around vg = 0 lies below reach of v_prev = 13: brake as hard as allowed
    lo, hi, _, _ = windows((0.0, 0.0, 0.0, 13.0), 0.0, FAR, PAR, vvc)
    assert lo == hi == 13.0 + -4.0 * 0.01
    assert lo == pytest.approx(12.96, abs=1e-14)
    # VVC window [8.61, 11.39] around vg = 10 lies above reach of v_prev = 0: accelerate as hard as allowed
    lo, hi, _, _ = windows((0.0, 0.0, 0.0, 0.0), 0.0, (100.0, 100.0, 0.0, 10.0), PAR, vvc)
    assert lo == hi == 0.0 + 2.5 * 0.01 == 0.025
    # and the rate window around v_prev = -2 below the VVC window around vg = 0: lo = hi = -2 + 0.025
    lo, hi, _, _ = windows((0.0, 0.0, 0.0, -2.0), 0.0, FAR, PAR, vvc)
    assert lo == hi == -2.0 + 2.5 * 0.01


@pytest.mark.parametrize("backend", BACKENDS)
@pytest.mark.parametrize(
    ("v0", "vg", "u0", "expected"),
    [(13.0, 0.0, 0.7, 13.0 + -4.0 * 0.01), (0.0, 10.0, -0.9, 0.0 + 2.5 * 0.01)],
)
def test_engine_empty_speed_window(backend: str, v0: float, vg: float, u0: float, expected: float) -> None:
    # whatever the network says, the window is a single point and the engine must land on it exactly
    task = Task(start=(0.0, 0.0, 0.0, v0), goal=(100.0, 100.0, 0.0, vg), tolerance=bicycle_tolerance(), t_max=1)
    prob, theta = const_problem([task], u0, 0.0, vvc=VVC("constant_margin", margin=5 * KMH))
    res = run(backend, prob, theta)
    assert res.final_state[0, 0, 3] == expected
    assert res.final_state[0, 0, 0] == pytest.approx(0.01 * expected, abs=1e-16)


def test_steering_window_at_the_limit() -> None:
    dd = 60.0 * DEG * 0.01  # 0.010471975511965976 rad per step
    _, _, lo, hi = windows((0.0, 0.0, 0.0, 0.0), PAR.delta_max, FAR, PAR, VVC())
    assert hi == PAR.delta_max == pytest.approx(0.6108652381980153, abs=1e-16)
    assert lo == PAR.delta_max - dd
    _, _, lo, hi = windows((0.0, 0.0, 0.0, 0.0), PAR.delta_max - 0.004, FAR, PAR, VVC())
    assert hi == PAR.delta_max and lo == PAR.delta_max - 0.004 - dd
    _, _, lo, hi = windows((0.0, 0.0, 0.0, 0.0), PAR.delta_min, FAR, PAR, VVC())
    assert lo == PAR.delta_min == -35.0 * DEG and hi == PAR.delta_min + dd


# ------------------------------------------------------------------------------------------- 3. VVC (semantics §3)
def test_vvc_none() -> None:
    for e_d in (0.0, 1.0, 100.0):
        assert vvc_bounds(VVC("none"), -3.0, 14.0, 2.0, e_d) == (-3.0, 14.0)


def test_vvc_constant_margin() -> None:
    assert VVC("constant_margin").margin == 5.0 / 3.6
    for e_d in (0.0, 1.0, 100.0):
        assert vvc_bounds(VVC("constant_margin", margin=1.5), -3.0, 14.0, 2.0, e_d) == (0.5, 3.5)


@pytest.mark.parametrize(
    ("e_d", "expected"),
    [
        (0.0, (2.0, 2.0)),  # at the goal: the window is vg
        (1.0, (2.0 - 5.0 * 0.25, 2.0 + 12.0 * 0.25)),  # (0.75, 5.0)
        (2.0, (-0.5, 8.0)),  # radius / 2: half way from vg to the limits
        (4.0, (-3.0, 14.0)),  # radius: the absolute limits
        (8.0, (-3.0, 14.0)),  # 2 * radius
    ],
)
def test_vvc_spatial_eq9(e_d: float, expected: tuple[float, float]) -> None:
    # v_min = -3, v_max = 14, vg = 2, radius 4: v^m_t = vg + (v^m - vg) * e_d / radius inside the radius
    assert vvc_bounds(VVC("spatial", radius=4.0), -3.0, 14.0, 2.0, e_d) == pytest.approx(expected, abs=1e-15)


def test_vvc_spatial_in_windows_uses_distance_before_step() -> None:
    fast = BicycleParams(dv_min=-1e4, dv_max=1e4)  # rate window +-100 m/s: only the VVC binds
    vvc = VVC("spatial", radius=5.0)
    goal = (3.0, 4.0, 0.0, 1.0)  # distance 5 from the origin
    for z, f in (((0.0, 0.0, 0.0, 1.0), 1.0), ((1.5, 2.0, 0.0, 1.0), 0.5), ((3.0, 4.0, 0.0, 1.0), 0.0)):
        lo, hi, _, _ = windows(z, 0.0, goal, fast, vvc)
        assert lo == pytest.approx(1.0 + (-10 / 3.6 - 1.0) * f, abs=1e-14)
        assert hi == pytest.approx(1.0 + (50 / 3.6 - 1.0) * f, abs=1e-14)


# ---------------------------------------------------------------------------------------- 4. goal flag, wrap
TOL = {"distance": 0.25, "heading": 0.01, "speed": 1.0}


@pytest.mark.parametrize(
    ("z", "goal", "flag"),
    [
        ((0.0, 0.0, 0.0, 0.0), (0.0, 0.0, 0.0, 0.0), True),
        ((0.25, 0.0, 0.0, 0.0), (0.0, 0.0, 0.0, 0.0), True),  # distance at equality (non-strict)
        ((0.0, -0.25, 0.0, 0.0), (0.0, 0.0, 0.0, 0.0), True),
        ((0.15, 0.2, 0.0, 0.0), (0.0, 0.0, 0.0, 0.0), True),  # hypot 0.25 (up to rounding)
        ((0.2500001, 0.0, 0.0, 0.0), (0.0, 0.0, 0.0, 0.0), False),
        ((0.0, 0.0, 0.01, 0.0), (0.0, 0.0, 0.0, 0.0), True),  # heading at equality
        ((0.0, 0.0, -0.01, 0.0), (0.0, 0.0, 0.0, 0.0), True),
        ((0.0, 0.0, 0.0101, 0.0), (0.0, 0.0, 0.0, 0.0), False),
        ((0.0, 0.0, 0.0, 1.0), (0.0, 0.0, 0.0, 0.0), True),  # speed at equality
        ((0.0, 0.0, 0.0, -1.0), (0.0, 0.0, 0.0, 0.0), True),
        ((0.0, 0.0, 0.0, 1.0000001), (0.0, 0.0, 0.0, 0.0), False),
        ((0.0, 0.0, 2 * math.pi + 0.005, 0.0), (0.0, 0.0, 0.0, 0.0), True),  # heading wraps
        ((0.0, 0.0, math.pi - 0.001, 0.0), (0.0, 0.0, -math.pi + 0.001, 0.0), True),
        ((0.0, 0.0, -math.pi + 0.001, 0.0), (0.0, 0.0, math.pi - 0.001, 0.0), True),
        ((0.0, 0.0, 2 * math.pi + 0.02, 0.0), (0.0, 0.0, 0.0, 0.0), False),
        ((10.2, 5.0, 1.0, 3.0), (10.0, 5.1, 1.005, 2.5), True),
        ((10.2, 5.0, 1.0, 3.0), (10.0, 5.1, 1.005, 1.9), False),
    ],
)
def test_goal_flag(z, goal, flag: bool) -> None:
    assert bicycle_goal_flag(z, goal, TOL) is flag


def test_wrap_angle_range() -> None:
    assert wrap_angle(math.pi) == math.pi
    assert wrap_angle(-math.pi) == math.pi  # (-pi, pi]: -pi maps to pi
    assert wrap_angle(3 * math.pi) == math.pi
    assert wrap_angle(0.0) == 0.0
    assert wrap_angle(2 * math.pi + 0.005) == pytest.approx(0.005, abs=1e-15)
    assert wrap_angle(-2 * math.pi - 0.005) == pytest.approx(-0.005, abs=1e-15)
    assert wrap_angle(2 * math.pi - 0.002) == pytest.approx(-0.002, abs=1e-15)
    assert wrap_angle(7.0) == pytest.approx(7.0 - 2 * math.pi, abs=1e-15)
    rng = np.random.default_rng(1)
    for a in rng.uniform(-50, 50, 2000):
        w = wrap_angle(float(a))
        assert -math.pi < w <= math.pi
        k = (a - w) / (2 * math.pi)
        assert abs(k - round(k)) < 1e-12


def test_wrap_angle_range_at_odd_multiples_of_pi() -> None:
    for a in np.arange(-21, 22, 2) * math.pi:
        w = wrap_angle(float(a))
        assert -math.pi < w <= math.pi, (a, w)
        assert abs(abs(w) - math.pi) < 1e-13


@pytest.mark.parametrize("backend", BACKENDS)
def test_engine_goal_heading_wraps(backend: str) -> None:
    # start already within the (wrapped) heading tolerance: one step moves psi by < 1e-6 rad
    tol = {"distance": 0.25, "heading": 0.01, "speed": 1.0}
    pairs = [(2 * math.pi + 0.005, 0.0), (math.pi - 0.001, -math.pi + 0.001), (2 * math.pi + 0.02, 0.0)]
    tasks = [
        Task(start=(0.0, 0.0, psi, 0.0), goal=(0.0, 0.0, psig, 0.0), tolerance=tol, t_max=10) for psi, psig in pairs
    ]
    prob, theta = const_problem(tasks, 0.2, 0.3)
    res = run(backend, prob, theta)
    assert res.solved[0].tolist() == [True, True, False]
    assert res.steps[0].tolist() == [1, 1, 10]


# ----------------------------------------------------------------------------------------- 5. F with t_goal
def test_goal_counter_sequence() -> None:
    c = GoalCounter(3)
    assert [c.update(f) for f in (True, True, False, True, True, True)] == [False] * 5 + [True]
    c = GoalCounter(1)
    assert [c.update(f) for f in (False, True)] == [False, True]


@pytest.mark.parametrize("backend", BACKENDS)
def test_engine_t_goal(backend: str) -> None:
    huge = {"distance": 1e3, "heading": 4.0, "speed": 1e3}  # the start already satisfies the goal
    tasks = [
        Task(start=(0.0, 0.0, 0.0, 1.0), goal=(1.0, 1.0, 1.0, 1.0), tolerance=huge, t_max=50, t_goal=tg)
        for tg in (5, 1, 50)
    ]
    prob, theta = const_problem(tasks, 0.3, -0.4)
    res = run(backend, prob, theta)
    assert res.solved[0].tolist() == [True, True, True]
    assert res.steps[0].tolist() == [5, 1, 50]
    assert res.ret[0].tolist() == [-5.0, -1.0, -50.0]


# -------------------------------------------------------------------------------------- 6. crash and t_max
@pytest.mark.parametrize("backend", BACKENDS)
def test_engine_crash_leaving_workspace(backend: str) -> None:
    # full throttle from 10 m/s: x_k = 0.01 * sum_{i=1..k} (10 + 0.025 i); x_4 = 0.4025, x_5 = 0.50375 > 0.5
    tasks = [
        Task(
            start=(0.0, 0.0, 0.0, 10.0),
            goal=FAR,
            tolerance=bicycle_tolerance(),
            t_max=100,
            workspace=(-0.5, 0.5, -0.5, 0.5),
        ),
        Task(start=(0.0, 0.0, 0.0, 10.0), goal=FAR, tolerance=bicycle_tolerance(), t_max=100),
    ]
    prob, theta = const_problem(tasks, 0.9999999, 0.0)
    res = run(backend, prob, theta)
    assert not res.solved[0, 0] and res.ret[0, 0] == -math.inf and res.steps[0, 0] == 5
    assert res.final_state[0, 0, 0] == pytest.approx(0.50375, abs=1e-8)
    assert res.path[0, 0] == pytest.approx(-0.50375, abs=1e-8)
    # without the workspace the same rollout runs to t_max: J = -t_max
    assert not res.solved[0, 1] and res.steps[0, 1] == 100 and res.ret[0, 1] == -100.0


def test_crash_flag() -> None:
    ws = (-1.0, 1.0, -2.0, 2.0)
    assert not crash_flag((0.0, 0.0, 0.0, 0.0))
    assert not crash_flag((1.0, -2.0, 0.0, 0.0), ws)  # on the boundary: inside
    assert crash_flag((1.0000001, 0.0, 0.0, 0.0), ws)
    assert crash_flag((0.0, 2.5, 0.0, 0.0), ws)
    assert crash_flag((0.0, 0.0, math.nan, 0.0))
    assert crash_flag((math.inf, 0.0, 0.0, 0.0))


# ------------------------------------------------------------------------------- 7. numba versus numpy
# The backends differ by rounding only (np.tanh is not libm's tanh and fastmath's is ~2 ulp off, numba takes
# tan(delta) as sin/cos, the MLP sums in another order). A random network with weights of order >= 1 makes the
# closed loop chaotic: a 1-ulp difference grows about 10x every 5 steps (measured: 5e-2 after 400 steps at
# sigma 10, 1e-3 at sigma 1000, both numba variants alike, solved and steps still equal). semantics §9's 1e-9 is
# therefore held on long horizons for small weights (sigma 0.1, 0.3) and on a 15-step horizon for sigma 10 and
# 1000 (measured worst case there over 28 seeds and configurations: 4e-13; at 25 steps already 3e-9).
def random_tasks(rng: np.random.Generator, n: int, t_max: int = 400, near: bool = False) -> list[Task]:
    """Random starts and goals with loose tolerances, t_goal 1 or 3, half of them inside a workspace.

    ``near``: goals close to the start and a tight workspace, so that short rollouts reach goals and crash.
    """
    out = []
    for i in range(n):
        start = (
            rng.uniform(-1, 1),
            rng.uniform(-1, 1),
            rng.uniform(-math.pi, math.pi),
            rng.uniform(PAR.v_min, PAR.v_max),
        )
        if near:
            vg = clip(start[3] + rng.uniform(-1, 1), PAR.v_min, PAR.v_max)
            goal = (
                start[0] + rng.uniform(-0.6, 0.6),
                start[1] + rng.uniform(-0.6, 0.6),
                start[2] + rng.uniform(-0.3, 0.3),
                vg,
            )
            tol = {"distance": 0.25, "heading": 15 * DEG, "speed": 1.0}
            ws = (-1.5, 1.5, -1.5, 1.5)
        else:
            goal = (
                start[0] + rng.uniform(-3, 3),
                start[1] + rng.uniform(-3, 3),
                rng.uniform(-4, 4),
                rng.uniform(PAR.v_min, PAR.v_max),
            )
            tol = {
                "distance": rng.uniform(0.5, 3.0),
                "heading": rng.uniform(5, 90) * DEG,
                "speed": rng.uniform(1.0, 6.0),
            }
            ws = (-6.0, 6.0, -6.0, 6.0)
        out.append(
            Task(
                start=start,
                goal=goal,
                tolerance=tol,
                t_max=t_max,
                t_goal=1 + 2 * (i % 3 == 0),
                workspace=ws if i % 2 else None,
            )
        )
    return out


@pytest.fixture(scope="module")
def agreement_tasks() -> TaskSet:
    """Experiment 3's grid at 5 deg (37 tasks, t_max 400) and 13 random tasks."""
    return TaskSet(list(heading_grid(step_deg=5.0, t_max=400)) + random_tasks(np.random.default_rng(7), 13))


@pytest.fixture(scope="module")
def short_tasks() -> TaskSet:
    return TaskSet(random_tasks(np.random.default_rng(8), 50, t_max=15, near=True))


def random_thetas(n_params: int, seed: int, sigmas=(0.1, 0.3), n: int = 40) -> np.ndarray:
    rng = np.random.default_rng(seed)
    sig = np.resize(np.repeat(sigmas, -(-n // len(sigmas))), n)
    return rng.normal(0.0, 1.0, (n, n_params)) * sig[:, None]


AGREEMENT_CONFIGS = [(kind, feat, None) for kind in VVC_KINDS for feat in ("goal_delta", "goal_delta_steer")]
AGREEMENT_CONFIGS.append(("spatial", "goal_delta_steer", (5, 16, 8, 2)))  # two hidden layers
AGREEMENT_PARAMS = [(i, *c) for i, c in enumerate(AGREEMENT_CONFIGS)]


def _agreement(tasks: TaskSet, seed: int, kind: str, feat: str, layers, sigmas, libm: bool = False) -> None:
    features = Features(feat)
    net = MLP(layers or (BICYCLE.features[features.name].n, 8, 2))
    prob = Problem(tasks=tasks, network=net, features=features, vvc=VVC(kind, radius=3.0))
    thetas = random_thetas(net.n_params, seed, sigmas)
    ref = evaluate_numpy(prob, thetas)
    assert ref.solved.shape == (40, len(tasks))
    # the comparison covers rollouts ending at a goal, in a crash and at t_max
    assert ref.solved.any() and np.isinf(ref.ret).any() and (ref.steps == tasks.t_max).any()
    # the fast kernel and numpy share their elementary functions and operation order: identical bits
    assert_bitwise(evaluate_numba(prob, thetas, fast=True), ref)
    # the libm kernel differs by single roundings, which chaotic closed loops amplify: 1e-9 holds for short
    # horizons or small weights only
    if libm:
        assert_agree(evaluate_numba(prob, thetas, fast=False), ref, f"{kind}/{feat} sigmas {sigmas} fast=False")


@pytest.mark.parametrize(("seed", "kind", "feat", "layers"), AGREEMENT_PARAMS)
def test_numba_agrees_with_numpy_small_weights(agreement_tasks, seed: int, kind: str, feat: str, layers) -> None:
    _agreement(agreement_tasks, 100 + seed, kind, feat, layers, (0.1, 0.3))


@pytest.mark.parametrize(("seed", "kind", "feat", "layers"), AGREEMENT_PARAMS)
def test_numba_agrees_with_numpy_large_weights(short_tasks, seed: int, kind: str, feat: str, layers) -> None:
    _agreement(short_tasks, 200 + seed, kind, feat, layers, (10.0, 1000.0))


@pytest.mark.slow
@pytest.mark.parametrize(("seed", "kind", "feat", "layers"), AGREEMENT_PARAMS)
@pytest.mark.parametrize(("sigmas", "which"), [((0.1, 0.3), "agreement_tasks"), ((10.0, 1000.0), "short_tasks")])
def test_libm_kernel_agrees_with_numpy(request, seed: int, kind: str, feat: str, layers, sigmas, which) -> None:
    """The libm kernel (``fast=False``) against the numpy oracle: 1e-9 for small weights or short horizons."""
    _agreement(request.getfixturevalue(which), 100 + seed, kind, feat, layers, sigmas, libm=True)


#: float32 on every configuration; those on goal_delta (a float32 kernel no search test compiles) in the slow set
LONG_HORIZON_PARAMS = [
    pytest.param(*c, pr, marks=[pytest.mark.slow] if pr == "float32" and c[2] == "goal_delta" else [])
    for c in AGREEMENT_PARAMS
    for pr in ("float64", "float32")
]


@pytest.mark.parametrize(("seed", "kind", "feat", "layers", "precision"), LONG_HORIZON_PARAMS)
def test_numba_equals_numpy_large_weights_long_horizon(
    agreement_tasks, seed: int, kind: str, feat: str, layers, precision: str
) -> None:
    """Bang-bang controllers (sigma 10 and 1000) over 400 steps: the regime TSHC searches in. Both precisions."""
    features = Features(feat)
    net = MLP(layers or (BICYCLE.features[features.name].n, 8, 2))
    prob = Problem(tasks=agreement_tasks, network=net, features=features, vvc=VVC(kind, radius=3.0))
    thetas = random_thetas(net.n_params, 300 + seed, (10.0, 1000.0))
    ref = evaluate_numpy(prob, thetas, precision)
    assert (ref.steps == agreement_tasks.t_max).any() and np.isinf(ref.ret).any()
    assert_bitwise(evaluate(prob, thetas, "numba", precision), ref)


@pytest.mark.parametrize("case", [0, pytest.param(1, marks=pytest.mark.slow), 2])  # 1: a goal_delta float32 kernel
def test_golden_float32_search_mode_close_to_float64(golden_doc: dict, case: int) -> None:
    """float32 lanes: same solved/steps on the golden controllers, paths within 1e-5 (measured ~3.6e-6)."""
    problem, theta = problem_from_dict(golden_doc["cases"][case])
    r32 = evaluate(problem, theta[None], "numba", "float32")
    r64 = evaluate(problem, theta[None], "numba")
    assert np.array_equal(r32.solved, r64.solved) and np.array_equal(r32.steps, r64.steps)
    assert np.all(np.abs(r32.path - r64.path) <= 1e-5 * np.maximum(1.0, np.abs(r64.path)))
    assert r32.path.dtype == np.float64


def test_precision_refused_where_unsupported() -> None:
    prob = Problem(tasks=heading_grid(step_deg=90.0, t_max=5))
    th = np.zeros((1, prob.n_params))
    for call, field in [
        (lambda: evaluate(prob, th, "numba", "float16"), "precision"),
        (lambda: evaluate(prob, th, "numba", "half"), "precision"),
        (lambda: evaluate(prob, th, "python", "float32"), "precision"),
        (lambda: evaluate_numba(prob, th, fast=False, precision="float32"), "precision"),
        (lambda: evaluate_numba(prob, th, block=0), "block"),
    ]:
        with pytest.raises(ValueError, match=field):
            call()


def test_fastmath32_accuracy_and_numpy_twins() -> None:
    from tshc.engine import fastmath32 as f3

    @numba.njit
    def both(xs):
        t = np.empty_like(xs)
        s = np.empty_like(xs)
        c = np.empty_like(xs)
        for i in range(xs.size):
            t[i] = f3.tanh(xs[i])
            s[i], c[i] = f3.sincos(xs[i])
        return t, s, c

    x = np.concatenate([np.random.default_rng(9).normal(0, s, 20000) for s in (1e-3, 0.5, 3.0, 30.0)])
    x32 = x.astype(np.float32)
    t, s, c = both(x32)
    assert t.dtype == np.float32
    xd = x32.astype(np.float64)
    assert np.max(np.abs(t - np.tanh(xd))) < 1.5e-7
    assert np.max(np.abs(s - np.sin(xd))) < 2e-7 and np.max(np.abs(c - np.cos(xd))) < 2e-7
    assert np.array_equal(f3.np_tanh(x32), t)
    s_np, c_np = f3.np_sincos(x32)
    assert np.array_equal(s_np, s) and np.array_equal(c_np, c)
    assert np.isnan(both(np.array([np.nan], dtype=np.float32))[0][0])


def test_numpy_twins_of_fastmath_are_bitwise() -> None:
    from tshc.engine.fastmath import np_sincos, np_tanh

    x = np.concatenate([np.random.default_rng(5).normal(0, s, 20000) for s in (1e-6, 0.5, 3.0, 30.0, 1e3)])
    assert np.array_equal(np_tanh(x), _fm_tanh(x))
    s_np, c_np = np_sincos(x)
    s_nb, c_nb = _fm_sincos(x)
    assert np.array_equal(s_np, s_nb) and np.array_equal(c_np, c_nb)


def test_numba_block_size_and_batching_bitwise(agreement_tasks) -> None:
    features = Features("goal_delta_steer")
    net = MLP((5, 8, 2))
    prob = Problem(tasks=agreement_tasks, network=net, features=features, vvc=VVC("constant_margin"))
    thetas = random_thetas(net.n_params, seed=3, sigmas=(0.1, 10.0, 1000.0))
    r64 = evaluate_numba(prob, thetas, block=64)
    assert_bitwise(evaluate_numba(prob, thetas, block=8), r64)
    assert_bitwise(evaluate_numba(prob, thetas, block=5), r64)  # blocks padded with dead lanes
    assert_bitwise(evaluate_numba(prob, thetas, block=2000), r64)  # one block: every rollout of the batch
    one_by_one = [evaluate_numba(prob, thetas[i : i + 1]) for i in range(thetas.shape[0])]
    for i, r in enumerate(one_by_one):
        fields = ("solved", "steps", "path", "ret", "final_state")
        sub = EvalResult(*(getattr(r64, f)[i : i + 1] for f in fields))
        assert_bitwise(r, sub)
    # and numba's default entry point is the fast kernel with the default block
    assert_bitwise(evaluate(prob, thetas, "numba"), r64)
    assert_bitwise(evaluate_numba(prob, thetas, block=BLOCK), r64)


# --------------------------------------------------------------------------------------- 8. fastmath accuracy
@numba.njit
def _fm_tanh(xs):
    out = np.empty_like(xs)
    for i in range(xs.size):
        out[i] = fm.tanh(xs[i])
    return out


@numba.njit
def _fm_sincos(xs):
    s = np.empty_like(xs)
    c = np.empty_like(xs)
    for i in range(xs.size):
        s[i], c[i] = fm.sincos(xs[i])
    return s, c


def test_fastmath_tanh() -> None:
    rng = np.random.default_rng(11)
    special = [
        0.0,
        5e-324,
        1e-300,
        1e-20,
        1e-8,
        1e-4,
        0.1,
        0.5,
        0.5493,
        1.0,
        2.0,
        19.0,
        19.999,
        20.0,
        25.0,
        1e3,
        1e300,
    ]
    xs = np.concatenate([special, np.logspace(-20, 3, 4001), rng.uniform(-25.0, 25.0, 50000)])
    xs = np.concatenate([xs, -xs])
    got = _fm_tanh(xs)
    ref = np.array([math.tanh(x) for x in xs])
    err = np.abs(got - ref)
    # 4e-16 relative or 1 ulp of the result would be ideal, but math.tanh (glibc) is itself up to ~1 ulp off;
    # measured: at most 3 ulp / 4.44e-16 relative from math.tanh (e.g. x = 0.5521410032038127), so 4.5e-16.
    assert np.all(err <= np.maximum(4.5e-16 * np.abs(ref), np.spacing(np.abs(ref))))
    assert np.all(np.abs(got) <= 1.0)
    assert _fm_tanh(np.array([0.0]))[0] == 0.0
    assert _fm_tanh(np.array([25.0, -25.0, 1e3, -1e3, np.inf, -np.inf])).tolist() == [1, -1, 1, -1, 1, -1]


def test_fastmath_tanh_propagates_nan() -> None:
    assert math.isnan(_fm_tanh(np.array([np.nan]))[0])


def test_fastmath_sincos() -> None:
    rng = np.random.default_rng(12)
    xs = np.concatenate(
        [
            [0.0, math.pi / 4, math.pi / 2, math.pi, 1e4 - 1e-9, -1e4 + 1e-9],
            np.arange(-6366, 6367) * (math.pi / 2),  # the quadrant boundaries below 1e4
            rng.uniform(-1e4, 1e4, 100000),
            rng.uniform(-4.0, 4.0, 50000),
        ]
    )
    s, c = _fm_sincos(xs)
    assert np.max(np.abs(s - np.sin(xs))) <= 2.3e-16
    assert np.max(np.abs(c - np.cos(xs))) <= 2.3e-16


# ------------------------------------------------------------------------------- 9. applied controls property
@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    seed=st.integers(0, 2**32 - 1),
    log_scale=st.floats(-3.0, 3.0),
    v0=st.floats(PAR.v_min, PAR.v_max),
    vg=st.floats(PAR.v_min, PAR.v_max),
    kind=st.sampled_from(VVC_KINDS),
    feat=st.sampled_from(["goal_delta", "goal_delta_steer"]),
)
def test_applied_controls_respect_limits(seed, log_scale, v0, vg, kind, feat) -> None:
    rng = np.random.default_rng(seed)
    goal = (rng.uniform(-4, 4), rng.uniform(-4, 4), rng.uniform(-math.pi, math.pi), vg)
    start = (0.0, 0.0, rng.uniform(-math.pi, math.pi), v0)
    task = Task(start=start, goal=goal, tolerance=bicycle_tolerance(), t_max=250)
    features = Features(feat)
    vvc = VVC(kind, radius=3.0)
    prob = Problem(tasks=[task], network=MLP((BICYCLE.features[features.name].n, 6, 2)), features=features, vvc=vvc)
    theta = rng.normal(0.0, 10.0**log_scale, prob.n_params)
    rec = rollout(prob, theta, 0, record=True)
    v, d = rec["controls"][:, 0], rec["controls"][:, 1]
    assert rec["controls"].shape == (rec["steps"], 2) and rec["states"].shape == (rec["steps"] + 1, 4)
    np.testing.assert_array_equal(rec["states"][1:, 3], v)  # the speed state is the applied speed
    # absolute limits: always, without slack (the VVC window is intersected with them, semantics §2 step 3)
    assert np.all((v >= PAR.v_min) & (v <= PAR.v_max))
    assert np.all((d >= PAR.delta_min) & (d <= PAR.delta_max))
    # rate limits: always (the physical rate limit wins over an out-of-reach VVC window), 1e-12 slack
    dv = np.diff(np.concatenate([[v0], v]))
    dd = np.diff(np.concatenate([[0.0], d]))
    assert np.all((dv >= PAR.dv_min * PAR.ts - 1e-12) & (dv <= PAR.dv_max * PAR.ts + 1e-12))
    assert np.all((dd >= PAR.ddelta_min * PAR.ts - 1e-12) & (dd <= PAR.ddelta_max * PAR.ts + 1e-12))
    if kind == "constant_margin":  # once inside [vg - margin, vg + margin] the speed never leaves it
        inside = np.abs(v - vg) <= vvc.margin + 1e-12
        if inside.any():
            assert inside[np.argmax(inside) :].all()


# ------------------------------------------------------------------------------------------ 10. determinism
@pytest.mark.parametrize("backend", BACKENDS)
def test_evaluate_deterministic(agreement_tasks, backend: str) -> None:
    tasks = agreement_tasks if backend != "python" else TaskSet(agreement_tasks[30:40])
    prob = Problem(tasks=tasks, vvc=VVC("spatial", radius=3.0))
    thetas = random_thetas(prob.n_params, seed=5, sigmas=(0.1, 10.0, 1000.0))[::8]
    assert_bitwise(run(backend, prob, thetas), run(backend, prob, thetas))


# -------------------------------------------------------------------------------------------- 11. validation
def _task(**kw) -> Task:
    d = {"start": (0, 0, 0, 0), "goal": (1, 0, 0, 0), "tolerance": bicycle_tolerance(), "t_max": 10}
    d.update(kw)
    return Task(**d)


def _problem(**kw) -> Problem:
    d = {"tasks": [_task()]}
    d.update(kw)
    return Problem(**d)


@pytest.mark.parametrize(
    ("field", "make"),
    [
        ("model.params.ts", lambda: BicycleParams(ts=0.0)),
        ("model.params.wheelbase", lambda: BicycleParams(wheelbase=math.nan)),
        ("model.params.v_min", lambda: BicycleParams(v_min=20.0)),
        ("model.params.dv_min", lambda: BicycleParams(dv_min=0.5)),
        ("model.params.delta_min", lambda: BicycleParams(delta_min=-2.0)),
        ("vvc.kind", lambda: VVC("sometimes")),
        ("vvc.margin", lambda: VVC("constant_margin", margin=-1.0)),
        ("vvc.radius", lambda: VVC("spatial", radius=0.0)),
        ("features.name", lambda: _problem(features=Features("pixels"))),
        ("features.scale", lambda: _problem(features=Features("goal_delta", scale=(1.0, 1.0)))),
        ("features.scale", lambda: Features("goal_delta", scale=(1.0, 1.0, 0.0, 1.0))),
        ("task.start", lambda: _task(start=(0, 0, 0))),
        ("task.t_max", lambda: _task(t_max=0)),
        ("task.t_goal", lambda: _task(t_goal=11)),
        ("task.tolerance.distance", lambda: _task(tolerance={**bicycle_tolerance(), "distance": -0.1})),
        ("task.workspace", lambda: _task(workspace=(1.0, -1.0, 0.0, 1.0))),
        ("task.tolerance", lambda: _problem(tasks=[_task(tolerance={"distance": 0.1})])),
        ("tasks[0].goal[3]", lambda: _problem(tasks=[_task(goal=(1, 0, 0, 20.0))])),
        ("model.name", lambda: _problem(model_name="cartpole", model=BicycleParams())),
        ("network.layers", lambda: _problem(network=MLP((4, 8, 2)))),  # default features need 5 inputs
        ("network.layers", lambda: _problem(network=MLP((5, 8, 3)))),
        ("features.name", lambda: _problem(features=Features("cartpole_sincos"), network=MLP((5, 2)))),
        ("reward", lambda: _problem(reward="dense")),
        ("thetas", lambda: evaluate(_problem(), np.zeros((2, 7)), "numba")),
        ("backend", lambda: evaluate(_problem(), np.zeros((1, 66)), "cuda")),
        ("backend: 'numpy' is not one of numba, python, ray", lambda: evaluate(_problem(), np.zeros((1, 66)), "numpy")),
    ],
)
def test_validation_names_field(field: str, make) -> None:
    with pytest.raises(ValueError, match=re.escape(field)):
        make()


@pytest.mark.parametrize("precision", ["float64", "float32"])
def test_kernel_schedule_does_not_change_any_bit(precision):
    """Refill or not, 1 or 3 threads, contiguous or strided queues, odd lane counts: the same bits per rollout."""
    from tshc.engine.numba_cpu import evaluate_numba, evaluate_numba_stats
    from tshc.experiments.exp3 import build_problem

    prob = build_problem(step_deg=20.0, t_max=300)
    rng = np.random.default_rng(11)
    thetas = np.concatenate([rng.normal(0, 300, (6, prob.n_params)), rng.normal(0, 0.5, (6, prob.n_params))])
    ref = evaluate_numba(prob, thetas, precision=precision, refill=False)
    variants = [
        {},
        {"n_threads": 1},
        {"n_threads": 3, "items_per_thread": 2},
        {"strided": False},
        {"refill_below": 0.5},
        {"refill_below": 1.0},
    ]
    for kw in variants:
        for block in (128, 7):
            got, lane_steps = evaluate_numba_stats(prob, thetas, block=block, precision=precision, **kw)
            for name in ("solved", "steps", "path", "ret", "final_state"):
                assert np.array_equal(getattr(got, name), getattr(ref, name)), (kw, block, name)
            assert lane_steps.sum() >= got.rollout_steps  # lane-steps executed cover the steps simulated
