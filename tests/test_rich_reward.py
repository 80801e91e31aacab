"""Rich rewards (eq. rt_rich): J by hand on a tiny case, crash, validation, and step 29 ranking by it."""

from __future__ import annotations

import math

import numpy as np
import pytest
from oracles.bicycle import rich_reward
from oracles.numpy_engine import evaluate_numpy

from tshc.engine import evaluate
from tshc.engine.numba_cpu import evaluate_numba
from tshc.problem import Problem
from tshc.problem.constraints import VVC
from tshc.problem.features import Features
from tshc.problem.networks import MLP, RecurrentNet
from tshc.problem.tasks import Task, heading_grid
from tshc.search.algorithm import TSHCConfig, TSHCState

TOL = {"distance": 1e-6, "heading": 1e-6, "speed": 1e-6}  # never reached here
ALPHA = (1.0, 2.0, 3.0, 4.0)


def tiny_problem(network, reward: str = "rich", weights=ALPHA) -> Problem:
    tasks = [
        Task(start=(0.0, 0.0, 0.0, 0.0), goal=(1.0, 0.5, 0.3, 0.0), tolerance=TOL, t_max=2),
        # heading error -3 - 3 = -6 rad wraps to 2 pi - 6 = 0.2832 rad
        Task(start=(0.0, 0.0, -3.0, 0.0), goal=(1.0, 0.5, 3.0, 0.0), tolerance=TOL, t_max=2),
    ]
    return Problem(
        tasks=tasks,
        network=network,
        features=Features("goal_delta"),
        vvc=VVC("none"),
        reward=reward,
        rich_weights=weights if reward == "rich" else None,
    )


def j_by_hand() -> list[float]:
    """theta = 0: every network output is tanh(0) = 0, so v_t and delta_t are the middles of their windows.

    Step 1: v window [0 - 4 * 0.01, 0 + 2.5 * 0.01] = [-0.04, 0.025] -> v = -0.0075; delta window [-0.6 deg,
    0.6 deg] -> delta = 0; distance 0.01 * v = -7.5e-5 along psi. Step 2: [-0.0475, 0.0175] -> v = -0.015,
    distance -2.25e-4 in all; psi stays at its start."""
    out = []
    for psi0, psig in ((0.0, 0.3), (-3.0, 3.0)):
        e_psi = (psi0 - psig) + (2 * math.pi if psi0 - psig < -math.pi else 0.0)
        J = 0.0
        for s, v in ((-7.5e-5, -0.0075), (-2.25e-4, -0.015)):
            x, y = s * math.cos(psi0), s * math.sin(psi0)
            J -= 1.0 * (x - 1.0) ** 2 + 2.0 * (y - 0.5) ** 2 + 3.0 * e_psi**2 + 4.0 * v**2
        out.append(J)
    return out


@pytest.mark.parametrize("backend", ["numpy", "python", "numba_lstm"])
def test_rich_reward_return_by_hand(backend: str) -> None:
    expected = j_by_hand()
    assert expected[0] == pytest.approx(-2 * (1.0 + 0.5 + 0.27), abs=2e-3)  # sanity of the hand figures
    if backend == "numba_lstm":  # a zero LSTM also outputs tanh(0) = 0; runs the recurrent kernel's rich branch
        prob = tiny_problem(RecurrentNet("lstm", (4, 3, 2)))
        res = evaluate_numba(prob, np.zeros((1, prob.n_params)))
    else:
        prob = tiny_problem(MLP((4, 2)))
        th = np.zeros((1, prob.n_params))
        res = evaluate_numpy(prob, th) if backend == "numpy" else evaluate(prob, th, backend)
    assert res.steps.tolist() == [[2, 2]] and not res.solved.any()
    np.testing.assert_allclose(res.final_state[0, :, 0], [-2.25e-4, -2.25e-4 * math.cos(-3.0)], rtol=1e-12)
    np.testing.assert_allclose(res.ret[0], expected, rtol=1e-13)
    # the sparse reward on the same rollouts: -1 per step
    sparse = tiny_problem(prob.network, reward="sparse")
    th = np.zeros((1, prob.n_params))
    res = evaluate_numpy(sparse, th) if backend == "numpy" else evaluate(sparse, th, backend.removesuffix("_lstm"))
    assert res.ret.tolist() == [[-2.0, -2.0]]


@pytest.mark.slow
def test_rich_reward_mlp_kernel_equals_numpy() -> None:
    """The MLP kernel compiled with the rich reward (a separate compilation), bitwise against numpy."""
    prob = tiny_problem(MLP((4, 2)))
    np.testing.assert_array_equal(evaluate_numba(prob, np.zeros((1, prob.n_params))).ret[0], j_by_hand())
    big = Problem(tasks=heading_grid(step_deg=20.0, t_max=300), reward="rich", rich_weights=(0.5, 0.5, 2.0, 0.1))
    th = np.random.default_rng(0).normal(0, 3.0, (20, big.n_params))
    a, b = evaluate_numba(big, th), evaluate_numpy(big, th)
    assert np.array_equal(a.ret.view(np.uint64), b.ret.view(np.uint64))
    assert np.array_equal(a.final_state.view(np.uint64), b.final_state.view(np.uint64))


def test_rich_reward_function_and_crash() -> None:
    assert rich_reward(True, (0, 0, 0, 0), (1, 1, 1, 1), ALPHA) == -math.inf
    assert rich_reward(False, (1.0, 2.0, 0.5, 3.0), (0.0, 0.0, 0.0, 1.0), ALPHA) == -(1.0 + 8.0 + 0.75 + 16.0)
    # crash leaving a workspace: J = -inf, as for the sparse reward
    ws = (-1.0, 0.2, -1.0, 1.0)
    task = Task(start=(0.0, 0.0, 0.0, 5.0), goal=(9.0, 0.0, 0.0, 5.0), tolerance=TOL, t_max=50, workspace=ws)
    prob = Problem(tasks=[task], network=MLP((4, 2)), features=Features("goal_delta"), reward="rich")
    th = np.zeros((1, prob.n_params))
    for res in (evaluate_numpy(prob, th), evaluate(prob, th, "python")):
        assert res.ret[0, 0] == -math.inf and not res.solved[0, 0]


@pytest.mark.parametrize(
    ("kw", "pattern"),
    [
        ({"reward": "rich", "rich_weights": (1.0, 1.0)}, r"rich_weights: \[1.0, 1.0\] must be 4 finite numbers >= 0"),
        ({"reward": "rich", "rich_weights": (1.0, -1.0, 0.0, 0.0)}, r"rich_weights: .* >= 0"),
        ({"reward": "rich", "rich_weights": (1.0, math.nan, 0.0, 0.0)}, r"rich_weights: .* finite"),
        ({"reward": "rich", "rich_weights": "abcd"}, r"rich_weights: 'abcd' must be 4 numbers"),
        ({"reward": "sparse", "rich_weights": ALPHA}, r"rich_weights: only used with reward 'rich'"),
        ({"reward": "dense"}, r"reward: 'dense' is not one of sparse, rich"),
    ],
)
def test_bad_rich_reward_settings_named(kw: dict, pattern: str) -> None:
    with pytest.raises(ValueError, match=pattern):
        Problem(tasks=heading_grid(step_deg=90.0), **kw)


def test_step_29_ranks_by_the_rich_return() -> None:
    """No candidate solves every task: i* = argmax_i J_i (step 29), J the accumulated rich reward (an LSTM: its
    kernel, with the reward chosen at run time, is the one the recurrent tests compile)."""
    net = RecurrentNet("lstm", (4, 6, 2))
    prob = Problem(
        tasks=heading_grid(step_deg=45.0, t_max=60), network=net, features=Features("goal_delta"), reward="rich"
    )
    st = TSHCState(TSHCConfig(n=30, n_restarts=1, n_iter=2), prob.n_params, prob.n_tasks, 3)
    thetas = st.ask()
    res = evaluate(prob, thetas, "numba")
    rec = st.tell(res)
    assert res.n_solved.max() < prob.n_tasks
    J = res.total_ret
    assert rec.i_star == int(np.argmax(J)) and rec.best_ret == J.max()
    # J is not a step count: the candidates' rich returns differ although all run to t_max
    assert len(set(np.round(J, 6))) > 10
