"""The engine's answer: per-candidate x per-task result matrices, shared by every backend."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class EvalResult:
    """Per-candidate x per-task results of one evaluation (shapes [n_candidates, n_tasks])."""

    solved: np.ndarray  # bool: F = 1 reached (eq. 2)
    steps: np.ndarray  # int64: time steps simulated
    path: np.ndarray  # float64: P, sum of the (negative) path increments dp_t
    ret: np.ndarray  # float64: J, sum of rewards (-inf after a crash)
    final_state: np.ndarray  # float64 [n, T, n_state]: state after the last step

    @property
    def n_solved(self) -> np.ndarray:
        """N_i^{tasks,*} per candidate (Alg. 1 step 22)."""
        return self.solved.sum(axis=1)

    @property
    def total_path(self) -> np.ndarray:
        """P_i per candidate: sum over tasks (Alg. 1 step 17)."""
        return self.path.sum(axis=1)

    @property
    def total_ret(self) -> np.ndarray:
        """J_i per candidate: sum over tasks (Alg. 1 step 18)."""
        return self.ret.sum(axis=1)

    @property
    def rollout_steps(self) -> int:
        return int(self.steps.sum())
