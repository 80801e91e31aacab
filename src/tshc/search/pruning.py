"""Pruned evaluation: stop simulating a candidate once it can no longer be selected at step 25/29.

Algorithm 1 selects i* from (N_i, P_i, J_i) only (steps 22-32). J only decreases as tasks are added (every task
contributes at most -1 with the sparse reward, at most 0 with the rich one), and a candidate that has failed a
task can never enter the all-solved set of step 25. So a candidate ``c`` that has failed a task and whose upper
bound ``J_partial(c) - (remaining tasks)`` is already below the best J of a candidate simulated on every task
(for ``selection="tasks"``: whose (N, J) upper bound is below the best complete (N, J)) cannot be i*, whatever
its other tasks give. :class:`PrunedEvaluator` simulates candidates in chunks, each chunk task block by task
block, and drops such candidates from the next blocks.

The result is an ``EvalResult`` in which a pruned candidate has ``ret = -inf`` on one unsimulated task (so
``J = -inf``), its simulated tasks as they were, the others unsolved with 0 steps and NaN final states. Its
N and J are therefore below i*'s, so ``TSHCState.tell`` selects exactly the candidate it selects on the full
evaluation (tested on random cases), with the same (N, P, J) for i*, and the run is bit-identical; only
``steps`` (the work done) shrinks.

Task order: the tasks that the last selected candidate needed most steps for (the ones it failed) go first, so
that failures, which decide pruning, show early. Any order gives the same selection.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import numpy as np

from tshc.engine import EvalResult, evaluate
from tshc.problem import Problem
from tshc.problem.tasks import TaskSet


class PrunedEvaluator:
    """``evaluate(thetas)`` for :func:`tshc.search.runner.run_tshc` that skips candidates that cannot become i*.

    ``chunk``: candidates simulated together (the bound improves between chunks); ``n_blocks``: task blocks per
    chunk. ``stats`` accumulates the lane-steps simulated and the candidate-task pairs pruned.
    """

    def __init__(
        self,
        problem: Problem,
        selection: str = "return",
        backend: str = "numba",
        precision: str = "float64",
        chunk: int = 100,
        n_blocks: int = 8,
    ) -> None:
        if selection not in ("return", "tasks"):
            raise ValueError(f"selection: {selection!r} is not one of return, tasks")
        if not (isinstance(chunk, int) and chunk >= 1):
            raise ValueError(f"chunk: {chunk!r} must be an integer >= 1")
        if not (isinstance(n_blocks, int) and n_blocks >= 1):
            raise ValueError(f"n_blocks: {n_blocks!r} must be an integer >= 1")
        self.problem = problem
        self.selection = selection
        self.backend = backend
        self.precision = precision
        self.chunk = chunk
        self.n_blocks = min(n_blocks, problem.n_tasks)
        self.per_task_cap = -1.0 if problem.reward == "sparse" else 0.0  # the most one task adds to J
        self.order = np.arange(problem.n_tasks)
        self._subproblems: dict[bytes, Problem] = {}
        self.stats = {"calls": 0, "candidates": 0, "pruned_candidates": 0, "pairs_skipped": 0, "pairs": 0}

    def _sub(self, idx: np.ndarray) -> Problem:
        key = idx.tobytes()
        if key not in self._subproblems:
            tasks = TaskSet(self.problem.tasks[int(k)] for k in idx)
            self._subproblems[key] = dataclasses.replace(self.problem, tasks=tasks)
        return self._subproblems[key]

    def _blocks(self) -> list[np.ndarray]:
        return [b for b in np.array_split(self.order, self.n_blocks) if b.size]

    def _better(self, n_up: np.ndarray, j_up: np.ndarray, best: tuple[float, float]) -> np.ndarray:
        """Where the upper bounds can still reach or beat the best complete candidate."""
        best_n, best_j = best
        if self.selection == "tasks":
            return (n_up > best_n) | ((n_up == best_n) & (j_up >= best_j))
        return j_up >= best_j

    def __call__(self, thetas: np.ndarray) -> EvalResult:
        p = self.problem
        thetas = np.atleast_2d(np.asarray(thetas, dtype=np.float64))
        n, T = thetas.shape[0], p.n_tasks
        solved = np.zeros((n, T), dtype=bool)
        steps = np.zeros((n, T), dtype=np.int64)
        path = np.zeros((n, T))
        ret = np.zeros((n, T))
        final = np.full((n, T, 4), np.nan)
        done = np.zeros((n, T), dtype=bool)
        pruned = np.zeros(n, dtype=bool)
        best = (-math.inf, -math.inf)  # (N, J) of the best complete candidate so far
        any_full = False
        blocks = self._blocks()
        for c0 in range(0, n, self.chunk):
            alive = np.arange(c0, min(c0 + self.chunk, n))
            for b, idx in enumerate(blocks):
                if not alive.size:
                    break
                r = evaluate(self._sub(idx), thetas[alive], self.backend, self.precision)
                ix = np.ix_(alive, idx)
                solved[ix], steps[ix], path[ix], ret[ix] = r.solved, r.steps, r.path, r.ret
                final[ix] = r.final_state
                done[ix] = True
                if b == len(blocks) - 1 or (best[0] == -math.inf and not any_full):
                    continue
                remaining = T - done[alive].sum(axis=1)
                failed = (done[alive] & ~solved[alive]).any(axis=1)
                n_up = solved[alive].sum(axis=1) + remaining
                j_up = ret[alive].sum(axis=1) + self.per_task_cap * remaining
                keep = ~failed if any_full else ~failed | self._better(n_up, j_up, best)
                pruned[alive[~keep]] = True
                alive = alive[keep]
            # candidates of this chunk that ran every task update the bound
            full_rows = np.flatnonzero(done[c0 : c0 + self.chunk].all(axis=1)) + c0
            if full_rows.size:
                N = solved[full_rows].sum(axis=1)
                J = ret[full_rows].sum(axis=1)
                J = np.where(np.isnan(J), -math.inf, J)
                any_full = any_full or bool((N == T).any())
                k = self._best_row(N, J)
                cand = (float(N[k]), float(J[k]))
                if (cand > best) if self.selection == "tasks" else (cand[1] > best[1]):
                    best = cand
        # pruned candidates: J = -inf on an unsimulated task (they cannot be i*), unsolved elsewhere
        for i in np.flatnonzero(pruned):
            k = int(np.flatnonzero(~done[i])[0])
            ret[i, k] = -math.inf
        self._reorder(solved, steps, ret, pruned)
        self.stats["calls"] += 1
        self.stats["candidates"] += n
        self.stats["pruned_candidates"] += int(pruned.sum())
        self.stats["pairs"] += n * T
        self.stats["pairs_skipped"] += int((~done).sum())
        return EvalResult(solved=solved, steps=steps, path=path, ret=ret, final_state=final)

    def _reorder(self, solved: np.ndarray, steps: np.ndarray, ret: np.ndarray, pruned: np.ndarray) -> None:
        """Next call: the tasks the best complete candidate of this call needed most steps for go first."""
        full = np.flatnonzero(~pruned & (steps > 0).all(axis=1))
        if not full.size:
            return
        k = full[self._best_row(solved[full].sum(axis=1), ret[full].sum(axis=1))]
        self.order = np.argsort(-steps[k], kind="stable")

    def _best_row(self, N: np.ndarray, J: np.ndarray) -> int:
        """Step 29 (or the ``tasks`` variant's (N, J) order) among complete candidates; first index on ties."""
        return int(np.lexsort((-J, -N))[0]) if self.selection == "tasks" else int(np.argmax(J))


def pruned_evaluator(problem: Problem, config: Any, backend: str = "numba", precision: str = "float64", **kw):
    """A :class:`PrunedEvaluator` that matches ``config.selection``."""
    return PrunedEvaluator(problem, selection=config.selection, backend=backend, precision=precision, **kw)
