"""Experiment 2 rollout throughput and lane efficiency of the numba kernel against its lanes per work item.

100 MLP-[5,64,64,1] candidates on both exp2 tasks (200 rollouts of at most 500 steps), best of ``--repeat`` calls,
for three kinds of candidates: tiny weights (nobody crashes, every rollout runs 500 steps), weights ~ N(0, 10^2)
(TSHC's first iteration) and ``--controller``'s theta plus 10 zeta (a later iteration), in float64 and float32.
Usage: ``python benchmarks/bench_exp2_lanes.py [--controller DIR/b/controller.json] [--lanes 32,128]``.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from tshc.engine.numba_cpu import evaluate_numba_stats
from tshc.experiments import exp2
from tshc.files.controller_file import problem_from_dict, read_controller


def main(argv: list[str] | None = None) -> int:
    """Print one markdown row per (candidates, precision): rollout-steps/s and lane efficiency per lane count."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--controller", default=None, help="an exp2 (b) controller.json for the 'trained' candidates")
    ap.add_argument("--lanes", default="32,128", help="comma-separated lanes per work item (default 32,128)")
    ap.add_argument("--repeat", type=int, default=5, help="timed calls per case; the best counts (default 5)")
    args = ap.parse_args(argv)
    lanes = [int(v) for v in args.lanes.split(",") if v.strip()]
    p = exp2.build_problem("b")
    rng = np.random.default_rng(0)
    cases = {
        "weights N(0, 1e-6) (no crash, all 500 steps)": rng.normal(0.0, 1e-3, (100, p.n_params)),
        "weights N(0, 10^2) (iteration 1)": rng.normal(0.0, 10.0, (100, p.n_params)),
    }
    if args.controller:
        _, theta = problem_from_dict(read_controller(args.controller))
        cases["the controller's theta + 10 zeta"] = theta + 10.0 * rng.standard_normal((100, p.n_params))
    print("| candidates | precision | " + " | ".join(f"{n} lanes per item" for n in lanes) + " |")
    print("|---|---|" + "---|" * len(lanes))
    for name, th in cases.items():
        for prec in ("float64", "float32"):
            cells = []
            for n in lanes:
                evaluate_numba_stats(p, th[:4], block=n, precision=prec)  # compile / warm
                best, res, lane_steps = None, None, None
                for _ in range(args.repeat):
                    t0 = time.perf_counter()
                    res, lane_steps = evaluate_numba_stats(p, th, block=n, precision=prec)
                    dt = time.perf_counter() - t0
                    best = dt if best is None else min(best, dt)
                cells.append(f"{res.rollout_steps / best:.2g} ({res.rollout_steps / lane_steps.sum():.2f})")
            print(f"| {name} | {prec} | " + " | ".join(cells) + " |", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
