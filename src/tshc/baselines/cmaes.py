"""CMA-ES (Hansen's ``cma`` package) as a gradient-free alternative to Algorithm 1 on the same per-task scores
(needs ``pip install 'tshc[compare]'``).

The candidates are scored by the same rollout engine as TSHC (``tshc.engine.evaluate``: per-candidate x per-task
solved, J), so only the search differs. Two objectives (CMA-ES minimises ``f``):

- ``sum_j``: ``f = -sum_k J_k``, the quantity Algorithm 1's step 29 maximises for partial solutions (sparse reward:
  ``J_k = -steps``, ``-t_max`` when unsolved). A crash (``J = -inf``) scores ``J_k = -2 t_max``, below every
  finite return;
- ``tasks``: tasks first, then J: ``f = -(N + sum_k J_k / (sum_k t_max_k + 1))``, where the clipped
  ``sum_k J_k`` lies in ``[-sum t_max, 0]``, so one more task solved always wins (the lexicographic rank of
  ``TSHCConfig(selection="tasks")``).

The search restarts (a fresh CMA-ES from a new ``N(0, init_std^2)`` mean) whenever ``cma`` reports a stop
condition, until the budget of candidate evaluations is spent; the best candidate by ``f`` over all restarts is
kept (the anytime best, like theta* of Algorithm 1).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass
from typing import Any

import cma
import numpy as np

OBJECTIVES = ("sum_j", "tasks")


@dataclass(frozen=True)
class CMAConfig:
    """CMA-ES settings (defaults: docs/experiments.md, "What compare runs")."""

    objective: str = "sum_j"
    sigma0: float = 100.0  # initial step size: the geometric middle of TSHC's sigma ~ U[10, 1000] (Exp. 3)
    popsize: int | None = None  # None: cma's default 4 + floor(3 ln n_params)
    budget: int = 100_000  # candidate evaluations in all (TSHC Exp. 3: 10 restarts x 20 iterations x 500)
    init_std: float = 1e-3  # restart means ~ N(0, init_std^2), as TSHC's initial theta (semantics §5)

    def __post_init__(self) -> None:
        if self.objective not in OBJECTIVES:
            raise ValueError(f"cma.objective: {self.objective!r} is not one of {', '.join(OBJECTIVES)}")
        if not (math.isfinite(self.sigma0) and self.sigma0 > 0):
            raise ValueError(f"cma.sigma0: {self.sigma0!r} must be a finite number > 0")
        if self.popsize is not None and not (isinstance(self.popsize, int) and self.popsize >= 2):
            raise ValueError(f"cma.popsize: {self.popsize!r} must be an integer >= 2 (or None)")
        if not (isinstance(self.budget, int) and self.budget >= 1):
            raise ValueError(f"cma.budget: {self.budget!r} must be an integer >= 1")
        if not (math.isfinite(self.init_std) and self.init_std > 0):
            raise ValueError(f"cma.init_std: {self.init_std!r} must be a finite number > 0")

    def to_dict(self) -> dict:
        return asdict(self)


def scores(res, t_max: np.ndarray, objective: str) -> np.ndarray:
    """``f`` (to minimise) per candidate from an :class:`tshc.engine.EvalResult` (module doc)."""
    t_max = np.asarray(t_max, dtype=np.float64)
    J = np.where(np.isfinite(res.ret), res.ret, -2.0 * t_max[None, :])
    if objective == "sum_j":
        return -J.sum(axis=1)
    if objective == "tasks":
        Jc = np.clip(J, -t_max[None, :], 0.0).sum(axis=1)
        return -(res.solved.sum(axis=1) + Jc / (t_max.sum() + 1.0))
    raise ValueError(f"objective: {objective!r} is not one of {', '.join(OBJECTIVES)}")


def run_cma(
    evaluate: Callable[[np.ndarray], Any],
    n_params: int,
    t_max: np.ndarray,
    config: CMAConfig,
    seed: int,
    callback: Callable[[dict], None] | None = None,
) -> dict:
    """CMA-ES with restarts on ``evaluate(thetas) -> EvalResult`` until ``config.budget`` candidates are scored.

    Returns the best theta (by ``f``), its ``f``, tasks solved and sum J in the search's evaluation, the
    per-generation history (restart, generation, evaluations so far, best-so-far tasks solved and f, sigma,
    wall time since the start) and the wall time. Deterministic: the restart means come from
    ``Generator(PCG64(seed))`` and each restart's ``cma`` seed from the same generator.
    """
    rng = np.random.Generator(np.random.PCG64(int(seed)))
    t0 = time.perf_counter()
    used = 0
    best_f, best_theta, best_n, best_j = math.inf, None, 0, -math.inf
    history: list[dict] = []
    restart = 0
    while used < config.budget:
        x0 = rng.normal(0.0, config.init_std, n_params)
        opts = {"seed": int(rng.integers(1, 2**31 - 1)), "verbose": -9, "maxfevals": config.budget - used}
        if config.popsize is not None:
            opts["popsize"] = config.popsize
        es = cma.CMAEvolutionStrategy(x0, config.sigma0, opts)
        gen = 0
        while not es.stop() and used < config.budget:
            xs = es.ask()
            k = min(len(xs), config.budget - used)
            th = np.ascontiguousarray(np.array(xs[:k], dtype=np.float64))
            res = evaluate(th)
            f = scores(res, t_max, config.objective)
            used += k
            if k < len(xs):  # the last, partial generation is scored but not told (cma needs a full one)
                pass
            else:
                es.tell(xs, [float(v) for v in f])
            i = int(np.argmin(f))
            if f[i] < best_f:
                best_f, best_theta = float(f[i]), th[i].copy()
                best_n = int(res.solved[i].sum())
                best_j = float(res.ret[i].sum())
            row = {
                "restart": restart,
                "generation": gen,
                "evaluations": used,
                "n_solved_gen": int(res.solved.sum(axis=1).max()),
                "best_so_far": best_n,
                "best_f": best_f,
                "sigma": float(es.sigma),
                "wall_time_s": time.perf_counter() - t0,
            }
            history.append(row)
            if callback is not None:
                callback(dict(row))
            gen += 1
        restart += 1
    return {
        "theta": best_theta,
        "f": best_f,
        "n_solved": best_n,
        "sum_j": best_j,
        "restarts": restart,
        "evaluations": used,
        "history": history,
        "wall_time_s": time.perf_counter() - t0,
    }
