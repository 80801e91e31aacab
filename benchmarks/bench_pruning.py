"""Pruned against full evaluation on Experiment 3 candidates: the same selection, less work.

    python benchmarks/bench_pruning.py [--step 1] [--warm 30] [--iters 3] [--selection return|tasks]

A TSHC run of ``--warm`` iterations (the exp3 settings, float32 search) first brings theta to a network that
solves many tasks; then, for ``--iters`` further iterations, the same candidates are evaluated in full and with
:class:`tshc.search.pruning.PrunedEvaluator` (order alternated), and i* is checked to be the same. Ratios are measured
in one process, so they are comparable on a shared machine.
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np

from tshc.engine import evaluate
from tshc.experiments import exp3
from tshc.search.algorithm import init
from tshc.search.pruning import PrunedEvaluator


def _i_star(res, selection: str) -> int:
    """Steps 24-29 of Algorithm 1 (and the ``tasks`` variant) on an evaluation."""
    N, P, J = res.solved.sum(axis=1), res.path.sum(axis=1), res.ret.sum(axis=1)
    if N.max() == res.solved.shape[1]:
        full = np.flatnonzero(N == N.max())
        return int(full[np.argmax(P[full])])
    return int(np.lexsort((-J, -N))[0]) if selection == "tasks" else int(np.argmax(J))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--step", type=float, default=1.0, help="heading grid step [deg]")
    ap.add_argument("--warm", type=int, default=30)
    ap.add_argument("--iters", type=int, default=3)
    ap.add_argument("--selection", choices=["return", "tasks"], default="return")
    ap.add_argument("--chunk", type=int, default=100)
    ap.add_argument("--blocks", type=int, default=8)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()

    problem = exp3.build_problem(step_deg=args.step)
    config = exp3.build_config(n_restarts=1, n_iter=args.warm + args.iters, selection=args.selection)
    prec = exp3.CONFIG["ours"]["precision"]
    evaluate(problem, np.zeros((1, problem.n_params)), "numba", prec)  # compile
    ev = PrunedEvaluator(problem, selection=args.selection, precision=prec, chunk=args.chunk, n_blocks=args.blocks)
    state = init(config, problem.n_params, problem.n_tasks, args.seed)
    t0 = time.perf_counter()
    for _ in range(args.warm):
        cand = state.ask()
        state.tell(ev(cand))  # the same selection as a full evaluation, faster to warm up
    warm_s = time.perf_counter() - t0
    rows = []
    for it in range(args.iters):
        cand = state.ask()
        times = {}
        for which in ("full", "pruned") if it % 2 == 0 else ("pruned", "full"):
            t = time.perf_counter()
            res = evaluate(problem, cand, "numba", prec) if which == "full" else ev(cand)
            times[which] = (time.perf_counter() - t, int(res.steps.sum()), res)
        full, pruned = times["full"][2], times["pruned"][2]
        i_full = state.tell(full)
        rows.append(
            {
                "iteration": args.warm + it,
                "i_star_solves": i_full.n_tasks_star,
                "full_s": times["full"][0],
                "pruned_s": times["pruned"][0],
                "wall_ratio": times["full"][0] / times["pruned"][0],
                "steps_ratio": times["full"][1] / times["pruned"][1],
                "same_i_star": _i_star(full, args.selection) == _i_star(pruned, args.selection),
            }
        )
    out = {
        "tasks": problem.n_tasks,
        "selection": args.selection,
        "warm_iterations": args.warm,
        "warm_s": warm_s,
        "rows": rows,
        "median_wall_ratio": float(np.median([r["wall_ratio"] for r in rows])),
        "median_steps_ratio": float(np.median([r["steps_ratio"] for r in rows])),
    }
    print(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()
