"""Fixed problems x random thetas whose engine results are hashed to hold the built-in plants bit for bit.

The digests in ``data/bitid_hashes.json`` were recorded from the hand-written kernels that preceded the generated
plant kernels; any change of a single bit in solved, steps, path, return or final state of any case changes them.
``python tests/bitid_cases.py`` prints the digests of the current engine.
"""

from __future__ import annotations

import hashlib
import math

import numpy as np

from tshc.plants.bicycle import BicycleParams
from tshc.plants.cartpole import CartPoleParams, stabilise, swing_up
from tshc.problem import Problem
from tshc.problem.constraints import KMH, VVC
from tshc.problem.features import Features
from tshc.problem.networks import MLP, RecurrentNet
from tshc.problem.tasks import Task, TaskSet, heading_grid

GEARS = ((-10 * KMH, 0.0), (0.0, 15 * KMH), (10 * KMH, 50 * KMH))


def bicycle_tasks() -> TaskSet:
    rng = np.random.default_rng(11)
    tasks = list(heading_grid(step_deg=45.0, t_max=400))
    for k in range(8):
        start = (rng.uniform(-2, 2), rng.uniform(-2, 2), rng.uniform(-3, 3), rng.uniform(-2.0, 13.0))
        goal = (rng.uniform(-4, 4), rng.uniform(-4, 4), rng.uniform(-3, 3), rng.uniform(0.0, 5.0))
        tol = {"distance": 1.5, "heading": 0.6, "speed": 2.5}
        ws = (-6.0, 6.0, -6.0, 6.0) if k % 2 else None
        tasks.append(Task(start=start, goal=goal, tolerance=tol, t_max=300, t_goal=1 + k % 3, workspace=ws))
    return TaskSet(tasks)


def cartpole_tasks() -> TaskSet:
    rng = np.random.default_rng(12)
    tasks = [swing_up(t_max=300, t_goal=20), stabilise(t_max=300, t_goal=50)]
    for _ in range(4):
        start = (rng.uniform(-1, 1), rng.uniform(-1, 1), rng.uniform(-math.pi, math.pi), rng.uniform(-2, 2))
        tasks.append(Task(start=start, goal=(0.0, 0.0, 0.0, 0.0), tolerance={"angle": 0.3}, t_max=300, t_goal=5))
    return TaskSet(tasks)


def cases() -> dict[str, Problem]:
    bt, ct = bicycle_tasks(), cartpole_tasks()
    cm = VVC("constant_margin")
    out = {
        "bicycle-mlp-steer-cm": Problem(tasks=bt, network=MLP((5, 8, 2)), vvc=cm),
        "bicycle-mlp-delta-spatial": Problem(
            tasks=bt, network=MLP((4, 6, 6, 2)), features=Features("goal_delta"), vvc=VVC("spatial", radius=3.0)
        ),
        "bicycle-mlp-none-rich": Problem(
            tasks=bt, network=MLP((5, 8, 2)), vvc=VVC("none"), reward="rich", rich_weights=(1.0, 0.5, 2.0, 0.1)
        ),
        "bicycle-mlp-gears": Problem(
            tasks=bt, network=MLP((4, 8, 5)), features=Features("goal_delta"), model=BicycleParams(gears=GEARS)
        ),
        "bicycle-lstm": Problem(tasks=bt, network=RecurrentNet("lstm", (5, 4, 2)), vvc=cm),
        "bicycle-gru-rich": Problem(tasks=bt, network=RecurrentNet("gru", (5, 5, 2)), vvc=cm, reward="rich"),
        "cartpole-mlp": Problem(
            tasks=ct,
            network=MLP((5, 8, 1)),
            features=Features("cartpole_sincos"),
            model_name="cartpole",
            model=CartPoleParams(),
        ),
        "cartpole-mlp-rich": Problem(
            tasks=ct,
            network=MLP((5, 8, 1)),
            features=Features("cartpole_sincos"),
            model_name="cartpole",
            model=CartPoleParams(),
            reward="rich",
        ),
        "cartpole-lstm": Problem(
            tasks=ct,
            network=RecurrentNet("lstm", (5, 4, 1)),
            features=Features("cartpole_sincos"),
            model_name="cartpole",
            model=CartPoleParams(),
        ),
        "cartpole-gru": Problem(
            tasks=ct,
            network=RecurrentNet("gru", (5, 4, 1)),
            features=Features("cartpole_sincos"),
            model_name="cartpole",
            model=CartPoleParams(),
        ),
    }
    return out


def thetas(problem: Problem, n: int = 24) -> np.ndarray:
    """n candidates at three weight scales (gentle, saturating, bang-bang), seeded by the parameter count."""
    rng = np.random.default_rng(1000 + problem.n_params)
    scale = np.repeat([0.3, 3.0, 30.0], -(-n // 3))[:n, None]
    th = rng.standard_normal((n, problem.n_params)) * scale
    init = getattr(problem.network, "init_mean", lambda: None)()
    if init is not None:
        th = th + init
    return th


def digest(res) -> str:
    h = hashlib.sha256()
    for a in (res.solved, res.steps, res.path, res.ret, res.final_state):
        a = np.ascontiguousarray(a)
        h.update(str(a.dtype).encode() + str(a.shape).encode())
        h.update(a.tobytes())
    return h.hexdigest()


def all_digests(evaluate) -> dict[str, str]:
    out = {}
    for name, prob in cases().items():
        th = thetas(prob)
        for prec in ("float64", "float32"):
            out[f"{name}/{prec}"] = digest(evaluate(prob, th, prec))
    return out


if __name__ == "__main__":
    import json

    from tshc.engine import evaluate

    d = all_digests(lambda p, th, prec: evaluate(p, th, "numba", prec))
    print(json.dumps(d, indent=1))
    solved = {}
    for name, prob in cases().items():
        r = evaluate(prob, thetas(prob), "numba")
        solved[name] = (int(r.solved.sum()), int(r.steps.sum()), bool(np.isfinite(r.final_state).all()))
    print(solved)
