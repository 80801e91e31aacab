"""Where one Experiment 3 iteration spends its time: ask (candidate generation), evaluate (rollouts), tell
(selection), the log line; and float32 against float64 rollouts on the same candidates.

    python benchmarks/bench_exp3_loop.py [--n 500] [--t-max 3000] [--warm 3] [--iters 3]

The candidates are realistic: a short TSHC run (``--warm`` iterations) first moves theta to a network that
solves some tasks, then ``--iters`` further iterations are timed phase by phase. Everything is measured in the
same process, so the shares and ratios are comparable on a shared machine.
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np

from tshc.engine import evaluate
from tshc.experiments import exp3
from tshc.search.algorithm import init


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=500)
    ap.add_argument("--t-max", type=int, default=3000)
    ap.add_argument("--step", type=float, default=1.0, help="heading grid step [deg]")
    ap.add_argument("--warm", type=int, default=3)
    ap.add_argument("--iters", type=int, default=3)
    ap.add_argument("--seed", type=int, default=0)
    a = ap.parse_args()

    prob = exp3.build_problem(step_deg=a.step, t_max=a.t_max)
    cfg = exp3.build_config(n=a.n, n_restarts=1, n_iter=a.warm + a.iters + 1)
    tiny = exp3.build_problem(step_deg=90.0, t_max=2)
    for prec in ("float64", "float32"):
        evaluate(tiny, np.zeros((1, tiny.n_params)), "numba", prec)  # compile outside the timing
    state = init(cfg, prob.n_params, prob.n_tasks, a.seed)
    for _ in range(a.warm):
        state.tell(evaluate(prob, state.ask(), "numba", "float32"))
    phases = {"ask": 0.0, "evaluate_float32": 0.0, "tell": 0.0, "log_line": 0.0}
    f64 = 0.0
    steps32 = steps64 = 0
    same_selection = 0
    for _ in range(a.iters):
        t0 = time.perf_counter()
        thetas = state.ask()
        t1 = time.perf_counter()
        r32 = evaluate(prob, thetas, "numba", "float32")
        t2 = time.perf_counter()
        r64 = evaluate(prob, thetas, "numba", "float64")
        t3 = time.perf_counter()
        i32 = int(np.argmax(r32.ret.sum(axis=1)))
        i64 = int(np.argmax(r64.ret.sum(axis=1)))
        same_selection += i32 == i64
        t4 = time.perf_counter()
        rec = state.tell(r32)
        t5 = time.perf_counter()
        json.dumps(rec.to_dict())
        t6 = time.perf_counter()
        phases["ask"] += t1 - t0
        phases["evaluate_float32"] += t2 - t1
        f64 += t3 - t2
        phases["tell"] += t5 - t4
        phases["log_line"] += t6 - t5
        steps32 += r32.rollout_steps
        steps64 += r64.rollout_steps
    total = sum(phases.values())
    print(f"exp3 loop: {prob.n_tasks} tasks, n {a.n}, t_max {a.t_max}, {a.iters} timed iterations after {a.warm}")
    print(f"{'phase':<18}{'share of iteration':>20}")
    for k, v in phases.items():
        print(f"{k:<18}{v / total:>19.4%}")
    print(f"float64 / float32 evaluate time: {f64 / phases['evaluate_float32']:.2f}x on the same candidates")
    print(f"rollout steps float32 {steps32}, float64 {steps64} (differ only where rounding changes a rollout)")
    print(f"argmax J identical in float32 and float64 in {same_selection}/{a.iters} iterations")
    print(
        "json:",
        json.dumps(
            {
                "shares": {k: v / total for k, v in phases.items()},
                "f64_over_f32": f64 / phases["evaluate_float32"],
                "n_tasks": prob.n_tasks,
                "n": a.n,
                "t_max": a.t_max,
            }
        ),
    )


if __name__ == "__main__":
    main()
