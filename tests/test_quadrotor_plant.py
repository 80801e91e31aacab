"""The planar quadrotor user plant (examples/plants/quadrotor2d.py): its step against the equations by hand,
equilibrium, free fall and angular momentum, its hooks, the numba kernel against the plain-Python reference, a
tiny training run, and examples/quadrotor2d.toml."""

from __future__ import annotations

import dataclasses
import math
import tomllib
from pathlib import Path

import numpy as np
import pytest

from tshc.engine import evaluate
from tshc.plants import load_plant_ref
from tshc.problem import Problem
from tshc.problem.constraints import VVC
from tshc.problem.features import Features
from tshc.problem.networks import MLP
from tshc.problem.tasks import Task
from tshc.search.algorithm import SigmaRule, TSHCConfig
from tshc.search.runner import run_tshc

REPO = Path(__file__).resolve().parents[1]
PLANT_FILE = REPO / "examples" / "plants" / "quadrotor2d.py"
TOML = REPO / "examples" / "quadrotor2d.toml"
M, R, INERTIA, G, TS = 0.486, 0.25, 0.00383, 9.81, 0.01  # the Params defaults, written out
TOL = {"distance": 0.1, "angle": 5.0 * math.pi / 180.0, "speed": 0.2, "rate": 0.5}
HOVER = (0.0, 3.0, 0.0, 0.0, 0.0, 0.0)


@pytest.fixture(scope="module")
def plant():
    return load_plant_ref(f"{PLANT_FILE}:PLANT")


@pytest.fixture(scope="module")
def p(plant):
    return plant.record(plant.params())


def _problem(plant, goals, t_max=400, layers=(6, 2)) -> Problem:
    tasks = [Task(start=HOVER, goal=g, tolerance=TOL, t_max=t_max) for g in goals]
    return Problem(
        tasks=tasks,
        network=MLP(layers),
        features=Features("quad_goal_delta"),
        model=plant.params(),
        model_name="quadrotor2d",
        vvc=VVC("none"),
        reward="rich",
    )


def _goal(deg: float) -> tuple[float, ...]:
    a = math.radians(deg)
    return (2.0 * math.cos(a), 3.0 + 2.0 * math.sin(a), 0.0, 0.0, 0.0, 0.0)


# ------------------------------------------------------------------------------------------------ the step
def test_params_are_the_documented_defaults(plant) -> None:
    d = dataclasses.asdict(plant.params())
    assert (d["mass"], d["arm"], d["inertia"], d["gravity"], d["ts"]) == (M, R, INERTIA, G, TS)
    assert plant.states == ("x", "z", "theta", "x_dot", "z_dot", "theta_dot")
    assert [c.name for c in plant.controls] == ["T1", "T2"] and all(c.rate_limited for c in plant.controls)
    assert plant.tolerance_keys == ("distance", "angle", "speed", "rate")


@pytest.mark.parametrize(
    ("z", "u"),
    [
        ((0.5, 2.0, 0.3, 1.0, -0.5, 2.0), (3.0, 2.0)),  # tilted left, moving, more thrust on rotor 1
        ((-1.0, 3.0, -0.6, 0.0, 0.0, -1.0), (0.0, 4.77)),  # tilted right, at rest, rotor 2 alone
    ],
)
def test_step_against_the_equations(plant, p, z, u) -> None:
    """m x'' = -(T1 + T2) sin th, m z'' = (T1 + T2) cos th - m g, I th'' = r (T1 - T2); explicit Euler."""
    x, h, th, xd, hd, thd = z
    f = u[0] + u[1]
    want = (
        x + TS * xd,
        h + TS * hd,
        th + TS * thd,
        xd + TS * (-f * math.sin(th) / M),
        hd + TS * (f * math.cos(th) / M - G),
        thd + TS * (R * (u[0] - u[1]) / INERTIA),
    )
    got = plant.step(z, u, p, TS)
    assert got == pytest.approx(want, rel=1e-14, abs=1e-15)


def test_step_literal_values(plant, p) -> None:
    """The first state above with its numbers worked out: 5 N at 0.3 rad, 1 N differential."""
    got = plant.step((0.5, 2.0, 0.3, 1.0, -0.5, 2.0), (3.0, 2.0), p, TS)
    # x_dot: 1 - 0.01 * 5 * 0.29552020666 / 0.486; z_dot: -0.5 + 0.01 * (5 * 0.95533648913 / 0.486 - 9.81);
    # theta_dot: 2 + 0.01 * 0.25 / 0.00383
    assert got == pytest.approx((0.51, 1.995, 0.32, 0.969596687, -0.499814353, 2.652741514), abs=1e-9)


def test_hover_is_an_equilibrium(plant, p) -> None:
    """T1 = T2 = m g / 2 at theta = 0: no acceleration; 1000 steps stay put (to rounding)."""
    z = HOVER
    for _ in range(1000):
        z = plant.step(z, (M * G / 2.0, M * G / 2.0), p, TS)
    assert z[0] == 0.0 and z[2] == 0.0 and z[3] == 0.0 and z[5] == 0.0
    assert abs(z[1] - 3.0) < 1e-9 and abs(z[4]) < 1e-12


def test_free_fall(plant, p) -> None:
    """Zero thrust: z_n = z_0 - g ts^2 n (n - 1) / 2 (explicit Euler), within g ts t / 2 of z_0 - g t^2 / 2."""
    z = (0.7, 50.0, 0.2, 0.0, 0.0, 0.0)
    for n in range(1, 301):
        z = plant.step(z, (0.0, 0.0), p, TS)
        t = n * TS
        assert z[1] == pytest.approx(50.0 - G * TS * TS * n * (n - 1) / 2.0, abs=1e-9)
        assert z[4] == pytest.approx(-G * t, abs=1e-12)
        assert abs(z[1] - (50.0 - G * t * t / 2.0)) <= G * TS * t / 2.0 + 1e-9
    assert (z[0], z[2], z[3], z[5]) == (0.7, 0.2, 0.0, 0.0)  # no thrust: nothing else moves


def test_equal_thrusts_give_no_angular_acceleration(plant, p) -> None:
    z = (0.0, 3.0, 0.4, 0.3, -0.2, 0.7)
    for _ in range(50):
        z = plant.step(z, (1.7, 1.7), p, TS)
        assert z[5] == 0.7


def test_differential_thrust_angular_momentum(plant, p) -> None:
    """T1 = T0 + d, T2 = T0 - d: I theta_dot grows by r (T1 - T2) ts per step; the collective is that of T0."""
    t0, d = M * G / 2.0, 0.05
    z = (0.0, 3.0, 0.0, 0.0, 0.0, 0.0)
    for n in range(1, 41):
        z = plant.step(z, (t0 + d, t0 - d), p, TS)
        assert INERTIA * z[5] == pytest.approx(n * R * 2.0 * d * TS, rel=1e-12)
        # theta_n = ts * (theta_dot_0 + ... + theta_dot_{n-1}) (explicit Euler)
        assert z[2] == pytest.approx(TS * TS * R * 2.0 * d / INERTIA * n * (n - 1) / 2.0, rel=1e-12, abs=1e-15)
    assert z[2] > 0.0 and z[3] < 0.0  # tilted counter-clockwise, pushed towards -x


def test_hooks(plant, p) -> None:
    g = (1.0, 2.0, 0.0, 0.0, 0.0, 0.0)
    tol = tuple(TOL[k] for k in plant.tolerance_keys)
    assert plant.goal((1.06, 2.07, 0.08, 0.1, -0.1, 0.4), g, tol, p)  # 0.092 m, 4.6 deg, 0.14 m/s, 0.4 rad/s
    assert not plant.goal((1.07, 2.08, 0.0, 0.0, 0.0, 0.0), g, tol, p)  # 0.106 m away
    assert not plant.goal((1.0, 2.0, 0.09, 0.0, 0.0, 0.0), g, tol, p)  # 5.2 deg
    assert not plant.goal((1.0, 2.0, 0.0, 0.15, 0.15, 0.0), g, tol, p)  # 0.21 m/s
    assert not plant.goal((1.0, 2.0, 0.0, 0.0, 0.0, -0.6), g, tol, p)
    assert plant.goal((1.0, 2.0, 2.0 * math.pi, 0.0, 0.0, 0.0), g, tol, p)  # angles wrapped
    assert plant.crash((0.0, -0.01, 0.0, 0.0, 0.0, 0.0), p) and plant.crash((0.0, 3.0, -1.01, 0.0, 0.0, 0.0), p)
    assert not plant.crash((0.0, 0.0, 0.99, 0.0, 0.0, 0.0), p)
    assert plant.path((0.0, 0.0), (0.0, 0.0), (0.3, -0.4, 1.0), p, TS) == pytest.approx(-0.5)
    assert plant.features["quad_goal_delta"].fn((0.0, 3.0, 6.0, 1.0, 0.0, 0.0), g, (0.0, 0.0), p) == pytest.approx(
        (1.0, -1.0, 2.0 * math.pi - 6.0, -1.0, 0.0, 0.0)
    )


# ------------------------------------------------------------------------------------------------ the engine
def test_numba_kernel_equals_python_reference(plant) -> None:
    """Random networks (many crash, some fly the whole horizon): same solved and steps, P and final state to 1e-9."""
    goals = [HOVER, _goal(0.0), _goal(90.0), _goal(225.0)]
    prob = _problem(plant, goals, t_max=150)
    rng = np.random.default_rng(7)
    thetas = np.concatenate([rng.normal(0.0, s, (6, prob.n_params)) for s in (0.1, 1.0, 3.0)])
    thetas[0] = 0.0
    a, b = evaluate(prob, thetas, "numba"), evaluate(prob, thetas, "python")
    assert (a.solved == b.solved).all() and (a.steps == b.steps).all()
    assert np.allclose(a.path, b.path, rtol=0, atol=1e-9)
    assert np.allclose(a.final_state, b.final_state, rtol=0, atol=1e-9)
    fin = np.isfinite(b.ret)
    assert (np.isfinite(a.ret) == fin).all() and np.allclose(a.ret[fin], b.ret[fin], rtol=1e-12)
    assert a.solved[:, 0].any() and (a.steps == 150).any() and (a.steps < 150).any()  # all three kinds occur


def test_tiny_training_solves_two_transitions_deterministically(plant) -> None:
    """2 m right and 2 m up, 100 candidates, at most 30 iterations: measured, seed 0 solves both at iteration 6
    (0-based); the same seed gives the same theta* bit for bit, and the reference agrees it solves both."""
    prob = _problem(plant, [_goal(0.0), _goal(90.0)])
    cfg = TSHCConfig(
        n_restarts=1,
        n_iter=30,
        n=100,
        sigma=SigmaRule("random", lo=0.01, hi=1.0, per="iteration"),
        early_break=True,
        elitism=True,
    )
    r1, r2 = run_tshc(prob, cfg, 0), run_tshc(prob, cfg, 0)
    assert r1.n_solved == 2
    assert len(r1.history) <= 10  # the early break: all solved within the first 10 iterations (measured: 7)
    assert r1.path == pytest.approx(-4.1507, abs=1e-3)  # measured: 4.15 m flown for the two 2 m transitions
    assert np.array_equal(r1.theta, r2.theta) and r1.path == r2.path and r1.ret == r2.ret

    def untimed(h):
        return [{k: v for k, v in row.items() if k != "wall_time_s"} for row in h]

    assert untimed(r1.history) == untimed(r2.history)
    ref = evaluate(prob, r1.theta[None], "python")
    assert ref.solved.all()


# ------------------------------------------------------------------------------------------------ the TOML
def test_toml_describes_the_16_transitions(plant) -> None:
    doc = tomllib.loads(TOML.read_text(encoding="utf-8"))
    assert doc["model"]["name"] == plant.name == "quadrotor2d"
    assert doc["model"]["plant"] == "examples/plants/quadrotor2d.py:PLANT"
    assert set(doc["tolerance"]) == set(plant.tolerance_keys)
    assert doc["tolerance"]["distance"] == 0.1 and doc["tolerance"]["angle"] == pytest.approx(math.radians(5.0))
    rows = doc["tasks"]["task"]
    assert doc["tasks"]["kind"] == "list" and len(rows) == 16
    for k, row in enumerate(rows):
        assert row["start"] == list(HOVER)
        assert row["goal"] == pytest.approx(_goal(22.5 * k), abs=1e-12)
    assert doc["network"]["layers"] == [plant.features[doc["features"]["name"]].n, plant.n_control]
    assert len(doc["features"]["scale"]) == plant.features[doc["features"]["name"]].n_scaled
    plant.params(**doc["model"]["params"])
    TSHCConfig.from_dict(doc["tshc"])


def test_tutorial_listing_is_the_plant_module() -> None:
    """docs/plants.md shows the whole plant: its first python block is the module after the docstring."""
    doc = (REPO / "docs" / "plants.md").read_text(encoding="utf-8")
    listing = doc.split("```python\n", 1)[1].split("\n```", 1)[0]
    code = PLANT_FILE.read_text(encoding="utf-8")
    assert listing == code[code.index("from dataclasses import dataclass") :].rstrip("\n")
    assert len([ln for ln in listing.splitlines() if ln.strip()]) <= 60
