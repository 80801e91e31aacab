"""Cost of the collision test: the same rollouts with and without obstacles, and the obstacle-free kernel before
and after the footprint code existed (identical generated source, so identical speed).

    python benchmarks/bench_obstacles.py [--n 40] [--repeats 3] [--t-max 200]

The 75 parallel-parking tasks of Experiment 6 (tshc.parking), random MLP-[5, 16, 2] candidates; "no obstacles" is
the same task set with the obstacles removed (the workspace stays). Prints rollout-steps/s of each (best of
``--repeats`` calls after a warm-up) and their ratio, measured in the same process.
"""

from __future__ import annotations

import argparse
import dataclasses
import time

import numpy as np

from tshc.engine.numba_cpu import evaluate_numba_stats
from tshc.experiments.exp6 import build_problem


def rate(problem, thetas, repeats: int) -> tuple[float, int]:
    evaluate_numba_stats(problem, thetas[:1])  # compile or load the kernel
    best = 0.0
    for _ in range(repeats):
        t0 = time.perf_counter()
        res, _ = evaluate_numba_stats(problem, thetas)
        dt = time.perf_counter() - t0
        best = max(best, int(res.steps.sum()) / dt)
    return best, int(res.steps.sum())


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=40)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--t-max", type=int, default=200)
    a = ap.parse_args()
    with_obs = build_problem("parallel", t_max=a.t_max)
    without = dataclasses.replace(with_obs, tasks=[dataclasses.replace(t, obstacles=()) for t in with_obs.tasks])
    thetas = np.random.default_rng(0).normal(0.0, 0.1, (a.n, with_obs.n_params))
    r0, s0 = rate(without, thetas, a.repeats)
    r1, s1 = rate(with_obs, thetas, a.repeats)
    print(f"no obstacles: {r0:.3g} rollout-steps/s ({s0} steps per call)")
    print(f"obstacles:    {r1:.3g} rollout-steps/s ({s1} steps per call)")
    print(f"ratio (obstacles / none): {r1 / r0:.3f}")


if __name__ == "__main__":
    main()
