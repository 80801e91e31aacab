"""Cost of the collision test: the same rollouts without obstacles, with the scene's walls and kerb as single
boxes (the scenes' form), and with them in 2 m pieces (``tshc.problem.geometry.wall``), measured in the same process.

    python benchmarks/bench_obstacles.py [--n 40] [--repeats 3] [--t-max 200] [--std 1.0]

The parallel-parking scene of Experiment 6 (tshc.problem.parking) with 75 start poses fixed here (5 x 5 x 3 over x 0.5
to
7.5 m in the aisle, so that the workload does not follow the experiment's grid), random MLP-[5, 16, 2] candidates
(weights ~ N(0, std^2)); "no obstacles" is the same task set with the obstacles removed (the workspace stays);
"walls in 2 m pieces" replaces every obstacle by ``tshc.problem.geometry.wall`` pieces of the same region. Prints
rollout-steps/s of each (best of ``--repeats`` calls after a warm-up) and the ratios. Run it with
``PYTHONPATH=<other checkout>/src`` to measure another version's kernels on the same workload.
"""

from __future__ import annotations

import argparse
import dataclasses
import time

import numpy as np

from tshc.engine.numba_cpu import evaluate_numba_stats
from tshc.experiments.exp6 import build_problem
from tshc.problem.geometry import wall
from tshc.problem.tasks import DEG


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
    ap.add_argument("--std", type=float, default=1.0)
    a = ap.parse_args()
    grid = build_problem("parallel", t_max=a.t_max)
    y0 = grid.tasks[0].start[1]
    starts = [
        (x, y, psi, 0.0)
        for psi in (-4 * DEG, 0.0, 4 * DEG)
        for y in np.linspace(y0, y0 + 1.0, 5)
        for x in np.linspace(0.5, 7.5, 5)
    ]
    with_obs = dataclasses.replace(
        grid, tasks=[dataclasses.replace(t, start=s) for t, s in zip(grid.tasks, starts, strict=True)]
    )
    without = dataclasses.replace(with_obs, tasks=[dataclasses.replace(t, obstacles=()) for t in with_obs.tasks])
    walls = tuple(_pieces(o) for o in with_obs.tasks[0].obstacles)
    pieces = dataclasses.replace(with_obs, tasks=[dataclasses.replace(t, obstacles=walls) for t in with_obs.tasks])
    thetas = np.random.default_rng(0).normal(0.0, a.std, (a.n, with_obs.n_params))
    r0, s0 = rate(without, thetas, a.repeats)
    r1, s1 = rate(with_obs, thetas, a.repeats)
    r2, s2 = rate(pieces, thetas, a.repeats)
    print(f"no obstacles:          {r0:.3g} rollout-steps/s ({s0} steps per call)")
    print(f"one box per wall:      {r1:.3g} rollout-steps/s ({s1} steps per call)")
    print(f"walls in 2 m pieces:   {r2:.3g} rollout-steps/s ({s2} steps per call)")
    print(f"ratios: one box / none {r1 / r0:.3f}, pieces / none {r2 / r0:.3f}, pieces / one box {r2 / r1:.2f}")


def _pieces(ob):
    """The (box) obstacle as a ``wall`` of 2 m pieces: the same region."""
    pts = np.array([q for part in ob.parts for q in part])
    return wall(pts[:, 0].min(), pts[:, 0].max(), pts[:, 1].min(), pts[:, 1].max(), ob.name)


if __name__ == "__main__":
    main()
