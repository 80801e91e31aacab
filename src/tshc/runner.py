"""The loop around Algorithm 1: ask the optimiser, evaluate the candidates, tell it, report, until done."""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from tshc.algorithm import TSHCConfig, TSHCState, init


@dataclass
class TSHCResult:
    """Output of one TSHC run: (theta*, N*, P*, J*) plus the per-iteration history and bookkeeping.

    ``restarts_solved`` has one entry per restart: ``{"restart": r, "solved": bool, "best_path": P | None}``,
    ``best_path`` being the best (largest) P of a full solution found during that restart.
    """

    theta: np.ndarray | None
    n_solved: int
    path: float
    ret: float
    history: list[dict] = field(default_factory=list)
    wall_time_s: float = 0.0
    restarts_solved: list[dict] = field(default_factory=list)
    rollout_steps: int = 0


def new_restart_entry(restart: int) -> dict:
    """The per-restart record of ``TSHCResult.restarts_solved``, before any iteration."""
    return {"restart": restart, "solved": False, "best_path": None}


def update_restart_entry(entry: dict, rec: Any, n_tasks: int) -> None:
    """Mark the restart solved when i* solves every task and keep the best (largest) P of such a solution."""
    if rec.n_tasks_star == n_tasks:
        entry["solved"] = True
        if rec.best_path > -math.inf and (entry["best_path"] is None or rec.best_path > entry["best_path"]):
            entry["best_path"] = rec.best_path


def iteration_row(rec: Any, state: TSHCState, wall_time_s: float, steps: int, **extra: Any) -> dict:
    """One log row for an ``IterationRecord`` (see :func:`run_tshc`); ``extra`` keys go before the timing."""
    return {
        "restart": rec.restart,
        "iteration": rec.iteration,
        "sigma": rec.sigma,
        "n_tasks_star": rec.n_tasks_star,
        "best_path": rec.best_path,
        "best_ret": rec.best_ret,
        "best_so_far": state.n_star,
        **extra,
        "wall_time_s": wall_time_s,
        "rollout_steps": steps,
    }


def run_tshc(
    problem: Any,
    config: TSHCConfig,
    seed: int,
    evaluate: Callable[[np.ndarray], Any] | None = None,
    backend: str = "numba",
    precision: str = "float64",
    callback: Callable[[dict], None] | None = None,
) -> TSHCResult:
    """Run Algorithm 1 on ``problem`` (needs ``n_params`` and ``n_tasks``) with one seed.

    ``evaluate(thetas) -> EvalResult`` defaults to ``tshc.engine.evaluate(problem, thetas, backend, precision)``;
    with ``precision="float32"`` the search runs on float32 lanes and theta* must be re-simulated in float64.
    ``callback(record)`` is called after every iteration with a dict: restart, iteration (0-based), sigma,
    n_tasks_star (N_{i*}), best_path (P_{i*}), best_ret (J_{i*}), best_so_far (N*), wall_time_s (since start),
    rollout_steps (this iteration's).
    """
    if evaluate is None:
        from tshc import engine

        def evaluate(th: np.ndarray) -> Any:
            return engine.evaluate(problem, th, backend, precision)

    t0 = time.perf_counter()
    state: TSHCState = init(config, problem.n_params, problem.n_tasks, seed)
    history: list[dict] = []
    per_restart: dict[int, dict] = {}
    total_steps = 0
    while not state.done:
        thetas = state.ask()
        result = evaluate(thetas)
        rec = state.tell(result)
        steps = int(np.asarray(result.steps).sum())
        total_steps += steps
        entry = per_restart.setdefault(rec.restart, new_restart_entry(rec.restart))
        update_restart_entry(entry, rec, state.n_tasks)
        row = iteration_row(rec, state, time.perf_counter() - t0, steps)
        history.append(row)
        if callback is not None:
            callback(dict(row))
    theta, n_star, p_star, j_star = state.best
    return TSHCResult(
        theta=theta,
        n_solved=n_star,
        path=p_star,
        ret=j_star,
        history=history,
        wall_time_s=time.perf_counter() - t0,
        restarts_solved=[per_restart[r] for r in sorted(per_restart)],
        rollout_steps=total_steps,
    )
