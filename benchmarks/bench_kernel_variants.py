"""Throughput of the numba kernel variants in one run: float32 and float64 lanes, own elementary functions vs libm
(scalar), and block sizes.

MLP-[5,8,2] on the 181-task heading grid, constant-margin VVC, thetas ~ N(0, 10^2).
Usage: python benchmarks/bench_kernel_variants.py [--candidates 300] [--t-max 1000]
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np

from tshc.engine.numba_cpu import WIDE_VECTORS, evaluate_numba
from tshc.problem import Problem
from tshc.problem.constraints import VVC
from tshc.problem.tasks import heading_grid


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--candidates", type=int, default=300)
    ap.add_argument("--t-max", type=int, default=1000)
    ap.add_argument("--repeat", type=int, default=2)
    a = ap.parse_args()
    prob = Problem(tasks=heading_grid(step_deg=1.0, t_max=a.t_max), vvc=VVC("constant_margin"))
    thetas = np.random.default_rng(0).normal(0.0, 10.0, (a.candidates, prob.n_params))
    out = {}
    for name, kw in [
        ("float32_block128", {"fast": True, "block": 128, "precision": "float32"}),
        ("fast_block128", {"fast": True, "block": 128}),
        ("fast_block32", {"fast": True, "block": 32}),
        ("libm_block128", {"fast": False, "block": 128}),
    ]:
        evaluate_numba(prob, thetas[:2], **kw)  # compile
        best = np.inf
        for _ in range(a.repeat):
            t0 = time.perf_counter()
            res = evaluate_numba(prob, thetas, **kw)
            best = min(best, time.perf_counter() - t0)
        out[name] = res.rollout_steps / best
    out["fast_over_libm"] = out["fast_block128"] / out["libm_block128"]
    out["float32_over_float64"] = out["float32_block128"] / out["fast_block128"]
    out["wide_vectors"] = WIDE_VECTORS
    print(json.dumps(out))


if __name__ == "__main__":
    main()
