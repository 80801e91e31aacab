"""Pruned evaluation: never changes the selected candidate, only the work done."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from tshc.engine import evaluate
from tshc.problem import Problem
from tshc.problem.constraints import VVC
from tshc.problem.features import Features
from tshc.problem.networks import MLP
from tshc.problem.tasks import bicycle_tolerance, heading_grid
from tshc.search.algorithm import SigmaRule, TSHCConfig
from tshc.search.algorithm import init as tshc_init
from tshc.search.pruning import PrunedEvaluator
from tshc.search.runner import run_tshc


def _problem(step_deg: float = 45.0, t_max: int = 120, reward: str = "sparse", tolerance=None) -> Problem:
    p = Problem(
        tasks=heading_grid(step_deg=step_deg, t_max=t_max, tolerance=tolerance),
        network=MLP((5, 6, 2)),
        features=Features(name="goal_delta_steer", scale=(0.05, 0.05, math.pi, 5 / 3.6)),
        vvc=VVC("constant_margin"),
    )
    return dataclasses.replace(p, reward=reward) if reward != "sparse" else p


def _select(result, selection: str, n_tasks: int):
    """i* and its (N, P, J) the way TSHCState.tell selects it (steps 22-32)."""
    cfg = TSHCConfig(n_restarts=1, n_iter=1, n=result.solved.shape[0], selection=selection)
    st_ = tshc_init(cfg, 1, n_tasks, 0)
    st_.ask()
    rec = st_.tell(result)
    return rec.i_star, rec.n_tasks_star, rec.best_path, rec.best_ret


@settings(max_examples=12, deadline=None)
@given(
    seed=st.integers(0, 10_000),
    sigma=st.sampled_from([0.5, 3.0, 30.0]),
    selection=st.sampled_from(["return", "tasks"]),
    chunk=st.integers(1, 12),
    n_blocks=st.integers(1, 6),
)
def test_pruning_never_changes_the_selected_candidate(seed, sigma, selection, chunk, n_blocks):
    p = _problem()
    rng = np.random.default_rng(seed)
    base = rng.normal(0, 1.0, p.n_params)
    thetas = base + sigma * rng.standard_normal((24, p.n_params))
    full = evaluate(p, thetas)
    ev = PrunedEvaluator(p, selection=selection, chunk=chunk, n_blocks=n_blocks)
    ev.order = rng.permutation(p.n_tasks)  # any task order gives the same selection
    pr = ev(thetas)
    assert _select(full, selection, p.n_tasks) == _select(pr, selection, p.n_tasks)
    # candidates that were not pruned carry their exact results
    kept = np.isfinite(pr.ret.sum(axis=1)) | ~np.isfinite(full.ret.sum(axis=1))
    np.testing.assert_array_equal(pr.ret[kept], full.ret[kept])
    np.testing.assert_array_equal(pr.solved[kept], full.solved[kept])
    assert pr.steps.sum() <= full.steps.sum()


def test_pruning_on_a_hand_made_case(monkeypatch):
    """Four candidates x three tasks with known results (t_max 10, sparse: J = -steps, -10 when unsolved)."""
    from tshc.engine import EvalResult
    from tshc.search import pruning

    p = _problem(step_deg=90.0, t_max=10)  # 3 tasks
    table_solved = np.array([[1, 1, 0], [0, 0, 1], [1, 1, 1], [0, 1, 1]], dtype=bool)
    table_steps = np.array([[2, 3, 10], [10, 10, 4], [1, 1, 1], [10, 2, 2]])
    column = {t.goal: k for k, t in enumerate(p.tasks)}
    calls = []

    def fake_evaluate(sub, thetas, backend="numba", precision="float64"):
        rows = thetas[:, 0].astype(int)  # candidate id in theta[0]
        cols = [column[t.goal] for t in sub.tasks]
        calls.append((rows.tolist(), cols))
        st_, sp = table_solved[np.ix_(rows, cols)], table_steps[np.ix_(rows, cols)]
        return EvalResult(st_, sp, -0.1 * sp, -1.0 * sp, np.zeros((len(rows), len(cols), 4)))

    monkeypatch.setattr(pruning, "evaluate", fake_evaluate)
    thetas = np.zeros((4, p.n_params))
    thetas[:, 0] = np.arange(4)
    for selection in ("return", "tasks"):
        calls.clear()
        pr = PrunedEvaluator(p, selection=selection, chunk=1, n_blocks=3)(thetas)
        # c0 runs completely (no bound yet): N 2, J -15. c1 fails task 0: J_up = -10 - 2 = -12 >= -15 (and
        # N_up = 2 = N_best) so it goes on; after task 1 J_up = -21 (N_up 1): pruned before task 2. c2 solves all
        # three (J -3): from now on step 25 decides and c3, which fails task 0, is pruned at once.
        assert calls == [([0], [0]), ([0], [1]), ([0], [2]), ([1], [0]), ([1], [1]), ([2], [0]), ([2], [1])] + [
            ([2], [2]),
            ([3], [0]),
        ]
        np.testing.assert_array_equal(pr.steps, [[2, 3, 10], [10, 10, 0], [1, 1, 1], [10, 0, 0]])
        assert pr.ret.sum(axis=1).tolist() == [-15.0, -math.inf, -3.0, -math.inf]
        full = EvalResult(table_solved, table_steps, -0.1 * table_steps, -1.0 * table_steps, np.zeros((4, 3, 4)))
        assert _select(pr, selection, 3) == _select(full, selection, 3) == (2, 3, -0.30000000000000004, -3.0)


def test_training_with_pruning_is_bit_identical():
    # wide tolerances so that some candidates solve some tasks and the bound prunes
    p = _problem(step_deg=30.0, t_max=150, tolerance=bicycle_tolerance(eps_d=2.0, eps_psi_deg=45.0, eps_v_kmh=10.0))
    for selection, elitism in (("return", False), ("tasks", True)):
        cfg = TSHCConfig(
            n_restarts=2,
            n_iter=4,
            n=40,
            sigma=SigmaRule("random", lo=1.0, hi=50.0, per="iteration"),
            selection=selection,
            elitism=elitism,
        )
        a = run_tshc(p, cfg, 3)
        ev = PrunedEvaluator(p, selection=selection, chunk=8, n_blocks=7)
        b = run_tshc(p, cfg, 3, evaluate=ev)
        np.testing.assert_array_equal(a.theta, b.theta)
        assert (a.n_solved, a.path, a.ret) == (b.n_solved, b.path, b.ret)
        strip = ("wall_time_s", "iteration_rollout_steps")  # pruning skips rollout steps
        assert [{k: v for k, v in h.items() if k not in strip} for h in a.history] == [
            {k: v for k, v in h.items() if k not in strip} for h in b.history
        ]
        assert b.rollout_steps < a.rollout_steps and ev.stats["pruned_candidates"] > 0


def test_rich_reward_bound_uses_zero_per_task():
    assert PrunedEvaluator(_problem(reward="rich")).per_task_cap == 0.0
    assert PrunedEvaluator(_problem()).per_task_cap == -1.0


def test_bad_options_name_the_field():
    p = _problem()
    with pytest.raises(ValueError, match="selection"):
        PrunedEvaluator(p, selection="path")
    with pytest.raises(ValueError, match="chunk"):
        PrunedEvaluator(p, chunk=0)
    with pytest.raises(ValueError, match="n_blocks"):
        PrunedEvaluator(p, n_blocks=0)
