"""Throughput of the generated plant kernels against another checkout (e.g. the previous main), in one run.

Each round evaluates the same workload in a fresh process of each checkout, alternating, so drifting load hits
both alike; the median ratio of rollout-steps/s is the figure. Workloads: the bicycle of ``tshc bench``
(MLP-[5,8,2], 181 headings, theta ~ N(0, 10^2)) in float64 and float32, and the cart-pole (MLP-[5,8,1],
swing-up tasks). Also reports each process's kernel compile (or cache load) seconds.

    python benchmarks/bench_plant_seam.py --other /path/to/other/checkout [--rounds 3] [--candidates 1000]
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
from pathlib import Path

CHILD = r"""
import json, sys, time
import numpy as np
from tshc.engine import evaluate
try:  # one folder per layer
    from tshc.engine.bench import bench_problem
    from tshc.problem.features import Features
    from tshc.plants.cartpole import CartPoleParams
    from tshc.problem.networks import MLP
    from tshc.problem import Problem
    from tshc.problem.tasks import Task
except ImportError:  # a checkout with flat modules
    from tshc.bench import bench_problem
    from tshc.features import Features
    from tshc.models.cartpole import CartPoleParams
    from tshc.networks import MLP
    from tshc.problem import Problem
    from tshc.tasks import Task

workload, precision, n = sys.argv[1], sys.argv[2], int(sys.argv[3])
if workload == "bicycle":
    problem = bench_problem(181, 1000)
else:
    tasks = [Task(start=(0.0, 0.0, 3.14159 - 0.01 * k, 0.0), goal=(0.0, 0.0, 0.0, 0.0), tolerance={"angle": 0.2},
                  t_max=500, t_goal=250) for k in range(64)]
    problem = Problem(tasks=tasks, network=MLP((5, 8, 1)), features=Features("cartpole_sincos"),
                      model=CartPoleParams(), model_name="cartpole")
th = 10.0 * np.random.default_rng(0).standard_normal((n, problem.n_params))
t0 = time.perf_counter()
evaluate(problem, th[:1], "numba", precision)
compile_s = time.perf_counter() - t0
best = 0.0
for _ in range(3):
    t0 = time.perf_counter()
    r = evaluate(problem, th, "numba", precision)
    best = max(best, r.rollout_steps / (time.perf_counter() - t0))
print(json.dumps({"rate": best, "compile_s": compile_s, "steps": int(r.rollout_steps)}))
"""


def run(checkout: Path, workload: str, precision: str, n: int) -> dict:
    env = dict(os.environ, PYTHONPATH=str(checkout / "src"))
    out = subprocess.run(
        [sys.executable, "-c", CHILD, workload, precision, str(n)],
        env=env,
        capture_output=True,
        text=True,
        check=True,
        cwd=checkout,
    )
    return json.loads(out.stdout.strip().splitlines()[-1])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--other", type=Path, required=True, help="the checkout to compare with (its src/ is used)")
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--candidates", type=int, default=1000)
    ap.add_argument("--workloads", default="bicycle:float64,bicycle:float32,cartpole:float64")
    args = ap.parse_args()
    here = Path(__file__).resolve().parents[1]
    rows = []
    for wl in args.workloads.split(","):
        workload, precision = wl.split(":")
        n = args.candidates if workload == "bicycle" else max(1, args.candidates // 2)
        this, other = [], []
        for _ in range(args.rounds):
            other.append(run(args.other, workload, precision, n))
            this.append(run(here, workload, precision, n))
        ratios = [a["rate"] / b["rate"] for a, b in zip(this, other, strict=True)]
        row = {
            "workload": workload,
            "precision": precision,
            "candidates": n,
            "this_rate": [round(r["rate"]) for r in this],
            "other_rate": [round(r["rate"]) for r in other],
            "ratio_median": statistics.median(ratios),
            "this_compile_s": [round(r["compile_s"], 2) for r in this],
            "other_compile_s": [round(r["compile_s"], 2) for r in other],
            "same_steps": all(a["steps"] == b["steps"] for a, b in zip(this, other, strict=True)),
        }
        rows.append(row)
        print(json.dumps(row), flush=True)


if __name__ == "__main__":
    main()
