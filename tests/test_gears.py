"""The bicycle's gear channel: n_gears extra network outputs, softmax / argmax gear, per-gear speed range.

Validation with the field named; the argmax gear and its speed range in every applied control of the reference
rollouts; numba == numpy bit for bit and both against the plain-Python reference; the controller file, verify and
tshc.online.Controller; the C export refusing what it cannot write.
"""

from __future__ import annotations

import copy

import numpy as np
import pytest
from oracles.numpy_engine import evaluate_numpy

from tshc.engine import evaluate, trajectories
from tshc.engine.numba_cpu import evaluate_numba
from tshc.engine.reference import rollout
from tshc.export.c import export_c
from tshc.files.controller_file import controller_dict, problem_from_dict, verify
from tshc.online.controller import Controller
from tshc.plants.bicycle import BicycleParams
from tshc.problem import Problem
from tshc.problem.constraints import KMH, VVC
from tshc.problem.features import Features
from tshc.problem.networks import MLP, RecurrentNet
from tshc.problem.tasks import Task, TaskSet, heading_grid

#: with -n 2 this file's tests run on one worker: they share its kernels (pytest-xdist --dist loadgroup)
pytestmark = pytest.mark.xdist_group("gears")

#: reverse, low, high
GEARS = ((-10 * KMH, 0.0), (0.0, 15 * KMH), (10 * KMH, 50 * KMH))
MODEL = BicycleParams(gears=GEARS)


def gear_tasks(t_max: int = 250) -> TaskSet:
    rng = np.random.default_rng(4)
    tasks = list(heading_grid(step_deg=45.0, t_max=t_max))
    for _ in range(6):
        start = (0.0, 0.0, rng.uniform(-3, 3), rng.uniform(-2.0, 13.0))
        goal = (rng.uniform(-3, 3), rng.uniform(-3, 3), rng.uniform(-3, 3), rng.uniform(0.0, 5.0))
        tol = {"distance": 0.8, "heading": 0.5, "speed": 2.0}
        tasks.append(Task(start=start, goal=goal, tolerance=tol, t_max=t_max))
    return TaskSet(tasks)


def gear_problem(network=None, vvc: VVC | None = None) -> Problem:
    return Problem(
        tasks=gear_tasks(),
        network=network or MLP((4, 8, 5)),
        features=Features("goal_delta"),
        model=MODEL,
        vvc=vvc or VVC("none"),
    )


@pytest.mark.parametrize(
    ("gears", "pattern"),
    [
        (((0.0, 1.0),), r"model\.params\.gears: 1 gear\(s\); a gear channel needs 2 to 8 gears"),
        (((0.0, 1.0),) * 9, r"model\.params\.gears: 9 gear\(s\)"),
        (
            ((1.0, 0.0), (0.0, 1.0)),
            r"model\.params\.gears\[0\]: \[1.0, 0.0\] must satisfy v_min <= v_lo < v_hi <= v_max",
        ),
        (((0.0, 1.0), (0.0, 99.0)), r"model\.params\.gears\[1\]: .*v_max"),
        (((0.0, float("nan")), (0.0, 1.0)), r"model\.params\.gears\[0\]"),
        ("rl", r"model\.params\.gears: 'rl' must be a list of \[v_lo, v_hi\] pairs"),
    ],
)
def test_bad_gears_named(gears, pattern: str) -> None:
    with pytest.raises(ValueError, match=pattern):
        BicycleParams(gears=gears)


def test_network_must_have_the_gear_outputs() -> None:
    with pytest.raises(
        ValueError, match=r"network\.layers: kinematic_bicycle needs 5 outputs \(speed, steering and one"
    ):
        Problem(tasks=gear_tasks(), network=MLP((4, 8, 2)), features=Features("goal_delta"), model=MODEL)


def test_gear_argmax_and_speed_range_in_every_applied_control() -> None:
    """Every step of the reference rollouts: the gear is the argmax of the network's gear outputs (= argmax of
    their softmax), and the applied speed lies in that gear's range, or, where the range is out of reach this step,
    is the rate-limited speed nearest to it."""
    prob = gear_problem()
    net, m = prob.network, prob.model
    rng = np.random.default_rng(0)
    seen_gears, unreachable, checked = set(), 0, 0
    for _ in range(12):
        theta = rng.normal(0.0, 1.5, net.n_params)
        for k, task in enumerate(prob.tasks):
            r = rollout(prob, theta, k, record=True)
            for t in range(r["steps"]):
                z = r["states"][t]
                u = net.forward(theta, prob.feature_vector(z, task.goal))
                softmax = np.exp(u[2:]) / np.exp(u[2:]).sum()
                g = int(np.argmax(softmax))
                assert g == m.gear_of(u) == int(np.argmax(u[2:]))
                seen_gears.add(g)
                lo, hi = GEARS[g]
                v_prev, v_t = z[3], r["controls"][t][0]
                r_lo, r_hi = v_prev + m.dv_min * m.ts, v_prev + m.dv_max * m.ts
                if r_hi < lo:  # out of reach: accelerate towards the gear range as fast as allowed
                    assert v_t == pytest.approx(r_hi, abs=1e-12)
                    unreachable += 1
                elif r_lo > hi:
                    assert v_t == pytest.approx(r_lo, abs=1e-12)
                    unreachable += 1
                else:
                    assert lo - 1e-12 <= v_t <= hi + 1e-12
                    assert r_lo - 1e-12 <= v_t <= r_hi + 1e-12
                checked += 1
    assert seen_gears == {0, 1, 2} and unreachable > 0 and checked > 1000


def test_gear_engine_agreement() -> None:
    prob = gear_problem(vvc=VVC("constant_margin"))
    thetas = np.random.default_rng(1).normal(0.0, 1.0, (16, prob.n_params))
    ref = evaluate_numpy(prob, thetas)
    got = evaluate_numba(prob, thetas)
    for name in ("steps", "solved", "path", "ret", "final_state"):
        a, b = np.ascontiguousarray(getattr(ref, name)), np.ascontiguousarray(getattr(got, name))
        if a.dtype == np.float64:
            a, b = a.view(np.uint64), b.view(np.uint64)
        assert np.array_equal(a, b), name
    py = evaluate(prob, thetas[:6], "python")
    assert np.array_equal(py.steps, ref.steps[:6]) and np.array_equal(py.solved, ref.solved[:6])
    np.testing.assert_allclose(py.final_state, ref.final_state[:6], rtol=1e-9, atol=1e-9)


@pytest.mark.slow
def test_gear_trajectories_apply_the_references_speeds() -> None:
    """The gear kernel's trace (one more kernel to compile): the applied speeds are the reference's, step by step."""
    prob = gear_problem(vvc=VVC("constant_margin"))
    thetas = np.random.default_rng(1).normal(0.0, 1.0, (16, prob.n_params))
    tr = trajectories(prob, thetas[2])
    for k in range(prob.n_tasks):
        np.testing.assert_allclose(tr[k]["controls"], rollout(prob, thetas[2], k, record=True)["controls"], atol=1e-9)


@pytest.mark.slow
def test_gear_recurrent_kernel_equals_numpy() -> None:
    prob = gear_problem(RecurrentNet("lstm", (4, 3, 5)))
    thetas = np.random.default_rng(2).normal(0.0, 1.0, (10, prob.n_params))
    ref, got = evaluate_numpy(prob, thetas), evaluate_numba(prob, thetas)
    assert np.array_equal(ref.final_state.view(np.uint64), got.final_state.view(np.uint64))
    assert np.array_equal(ref.steps, got.steps)


def test_gear_controller_file_verify_deploy_and_export() -> None:
    prob = gear_problem()
    theta = np.random.default_rng(3).normal(0.0, 1.0, prob.n_params)
    doc = controller_dict(prob, theta)
    assert doc["model"]["params"]["gears"] == [list(g) for g in GEARS]
    p2, th2 = problem_from_dict(doc)
    assert p2.model == MODEL and np.array_equal(th2, theta)
    assert verify(doc) == []
    bad = copy.deepcopy(doc)
    bad["model"]["params"]["gears"][2] = [10 * KMH, 99.0]
    with pytest.raises(ValueError, match=r"model\.params\.gears\[2\]"):
        problem_from_dict(bad)
    bad = copy.deepcopy(doc)
    bad["model"]["params"]["gears"] = [[0.0, 1.0, 2.0], [0.0, 1.0]]
    with pytest.raises(ValueError, match=r"model\.params\.gears\[0\]: .* must be a list of 2 numbers"):
        problem_from_dict(bad)
    # a file without gears (every existing file) still loads: no gear channel
    plain = controller_dict(Problem(tasks=heading_grid(step_deg=90.0, t_max=20)), np.zeros(66))
    assert "gears" not in plain["model"]["params"] and problem_from_dict(plain)[0].model.gears == ()
    # deploy: the online controller applies the same gears
    ctl = Controller.from_dict(doc)
    res = evaluate(prob, theta[None], "numba")
    for k in range(prob.n_tasks):
        sim = ctl.simulate(k)
        assert sim["steps"] == res.steps[0, k]
        np.testing.assert_allclose(sim["final_state"], res.final_state[0, k], rtol=1e-9, atol=1e-9)
    assert ctl.gear in (0, 1, 2)
    with pytest.raises(ValueError, match=r"model\.params\.gears: a gear channel cannot be exported"):
        export_c(doc)
