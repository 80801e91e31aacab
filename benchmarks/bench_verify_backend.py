"""Where ``tshc verify --backend auto`` switches from python to numba: the plain-Python reference's float64
re-simulation time against the numba kernel's first call on a machine that has not compiled it (compilation
included).

    python benchmarks/bench_verify_backend.py [--tasks 2,8] [--t-max 500,5000,10000]

Problems: Experiment 3 heading grids (``tasks`` headings over [0, 180] deg, MLP-[5,8,2]) with theta = 0, which
solves nothing, so every task runs its full ``t_max`` (the longest a file of that size can take). The numba
figure is one cold process (empty ``TSHC_CACHE_DIR``: generate, compile, run) and one warm process (kernel on
disk), each timed around ``evaluate`` only.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time

CHILD = """
import sys, time
import numpy as np
from tshc.engine import evaluate
from tshc.experiments import exp3
T, t_max = int(sys.argv[1]), int(sys.argv[2])
heads = [180.0 * k / max(T - 1, 1) for k in range(T)]
p = exp3.build_problem(psi_goal_deg=heads, t_max=t_max)
t0 = time.perf_counter()
evaluate(p, np.zeros((1, p.n_params)), sys.argv[3])
print(time.perf_counter() - t0)
"""


def _child(tasks: int, t_max: int, backend: str, cache: str) -> float:
    env = dict(os.environ, TSHC_CACHE_DIR=cache)
    out = subprocess.run(
        [sys.executable, "-c", CHILD, str(tasks), str(t_max), backend], env=env, capture_output=True, text=True
    )
    if out.returncode != 0:
        raise RuntimeError(out.stderr)
    return float(out.stdout.strip().splitlines()[-1])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--tasks", default="2,8")
    ap.add_argument("--t-max", default="500,5000,10000")
    a = ap.parse_args()
    tasks = [int(v) for v in a.tasks.split(",")]
    t_maxes = [int(v) for v in a.t_max.split(",")]
    with tempfile.TemporaryDirectory() as cold:
        t0 = time.perf_counter()
        cold_s = _child(tasks[0], t_maxes[0], "numba", cold)
        print(
            f"numba, cold cache ({tasks[0]} tasks x {t_maxes[0]} steps): {cold_s:.1f} s "
            f"(process {time.perf_counter() - t0:.1f} s)"
        )
        warm_s = _child(tasks[0], t_maxes[0], "numba", cold)
        print(f"numba, warm cache: {warm_s:.2f} s")
    print("| tasks | t_max | tasks x t_max | python [s] | numba cold [s] |")
    print("|---|---|---|---|---|")
    with tempfile.TemporaryDirectory() as cache:
        for T in tasks:
            for t_max in t_maxes:
                py_s = _child(T, t_max, "python", cache)
                print(f"| {T} | {t_max} | {T * t_max} | {py_s:.2f} | {cold_s:.1f} |", flush=True)


if __name__ == "__main__":
    main()
