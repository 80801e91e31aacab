"""Study: MLP versus LSTM versus GRU of similar parameter counts, and sparse versus rich reward, on the
19-task heading grid of Experiment 3 (10 deg steps, its t_max, feature scales, VVC and sigma rule).

    python benchmarks/bench_networks_rewards.py [--n 200] [--restarts 3] [--iters 20] [--seeds 0,1,2] [--json out.json]

Every variant runs Algorithm 1 with the same budget and seed (float32 search like Exp. 3, kernels compiled before
the clock starts); tasks solved are counted on the float64 re-simulation of theta* (what a controller file
certifies). Prints one line per variant and, with ``--json``, writes them all.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import platform
import time

import numpy as np

from tshc.engine import evaluate
from tshc.experiments import exp3
from tshc.problem.networks import MLP, RecurrentNet
from tshc.search.runner import run_tshc

#: name -> (network, reward); parameter counts 66 (MLP [5, 8, 2]), 76 (LSTM [5, 2, 2]), 54 (GRU [5, 2, 2])
VARIANTS = {
    "mlp-sparse": (MLP((5, 8, 2)), "sparse"),
    "lstm-sparse": (RecurrentNet("lstm", (5, 2, 2)), "sparse"),
    "gru-sparse": (RecurrentNet("gru", (5, 2, 2)), "sparse"),
    "mlp-rich": (MLP((5, 8, 2)), "rich"),
    "lstm-rich": (RecurrentNet("lstm", (5, 2, 2)), "rich"),
}


def run_variant(name: str, n: int, restarts: int, iters: int, seed: int, precision: str) -> dict:
    net, reward = VARIANTS[name]
    base = exp3.build_problem(step_deg=10.0)
    problem = dataclasses.replace(base, network=net, reward=reward)
    config = exp3.build_config(n=n, n_restarts=restarts, n_iter=iters)
    t0 = time.perf_counter()  # compile the kernels (float64 certificate and the search precision) off the clock
    tiny = dataclasses.replace(exp3.build_problem(step_deg=90.0, t_max=2), network=net, reward=reward)
    evaluate(tiny, np.zeros((1, net.n_params)), "numba")
    evaluate(tiny, np.zeros((1, net.n_params)), "numba", precision)
    compile_s = time.perf_counter() - t0
    res = run_tshc(problem, config, seed, backend="numba", precision=precision)
    theta = res.theta if res.theta is not None else np.zeros(net.n_params)
    cert = evaluate(problem, theta[None], "numba")  # float64 re-simulation
    solved = cert.solved[0]
    return {
        "variant": name,
        "network": net.kind,
        "layers": list(net.layers),
        "n_params": net.n_params,
        "reward": reward,
        "tasks": problem.n_tasks,
        "solved_float64": int(solved.sum()),
        "search_n_star": int(res.n_solved),
        "total_path_solved_m": float(-cert.path[0][solved].sum()),
        "wall_time_s": round(res.wall_time_s, 2),
        "compile_s": round(compile_s, 1),
        "rollout_steps": int(res.rollout_steps),
        "steps_per_s": float(res.rollout_steps / res.wall_time_s) if res.wall_time_s > 0 else None,
        "budget": {"n": n, "restarts": restarts, "iters": iters, "seed": seed, "precision": precision},
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=200)
    ap.add_argument("--restarts", type=int, default=3)
    ap.add_argument("--iters", type=int, default=20)
    ap.add_argument("--seeds", default="0,1,2", help="comma-separated seeds, one run per variant and seed")
    ap.add_argument("--precision", default="float32", choices=("float32", "float64"))
    ap.add_argument("--variants", default=",".join(VARIANTS), help="comma-separated subset of " + ", ".join(VARIANTS))
    ap.add_argument("--json", default=None, help="write all rows to this file")
    args = ap.parse_args()
    rows = []
    print(f"# {platform.processor() or platform.machine()}, {os.cpu_count()} cores, load {os.getloadavg()[0]:.1f}")
    for name in args.variants.split(","):
        for seed in (int(x) for x in args.seeds.split(",")):
            row = run_variant(name, args.n, args.restarts, args.iters, seed, args.precision)
            rows.append(row)
            print(
                f"{name:12s} seed {seed}  params {row['n_params']:3d}  solved {row['solved_float64']:2d}/{row['tasks']}"
                f"  wall {row['wall_time_s']:6.1f} s  compile {row['compile_s']:5.1f} s"
                f"  steps/s {row['steps_per_s']:.3g}  path {row['total_path_solved_m']:.1f} m",
                flush=True,
            )
    if args.json:
        with open(args.json, "w", encoding="utf-8") as f:
            json.dump({"load_before": os.getloadavg(), "rows": rows}, f, indent=1)


if __name__ == "__main__":
    main()
