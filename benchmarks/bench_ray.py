"""Distributed evaluation: strong scaling of the ray backend and its per-iteration overhead.

Usage: ``python benchmarks/bench_ray.py [--json] [--n 400] [--step-deg 1] [--t-max 1000] [--repeat 5]
[--workers 2] [--sweep 10,40,160,640]``. Starts a local Ray with ``--workers`` CPUs (no dashboard) and compares,
in one run, on the same candidates (an Experiment 3 iteration with ``noise="counter"``: sigma ~ U[10, 1000]):

- large batch: plain numba in this process (all cores) against ray with 1, 2, ... workers (one numba thread each,
  each shipping only the candidate spec); best of ``--repeat`` rounds that run every engine once in turn, compile
  excluded; results checked bitwise;
- overhead: one candidate, one task, one step (nothing to simulate) through ray, against the same through numba;
- sweep: n candidates x 19 tasks (10 deg grid) at ``--t-max``, ray with all workers against numba, to see where
  Ray stops paying (best of max(5, 3 x ``--repeat``)).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import platform
import time

import numpy as np
import ray

from tshc.engine import evaluate
from tshc.engine.ray_backend import RayEvaluator
from tshc.experiments import exp3
from tshc.search.algorithm import SigmaRule, TSHCConfig, init

FIELDS = ("solved", "steps", "path", "ret", "final_state")


def _problem(step_deg: float, t_max: int):
    p = exp3.build_problem(step_deg=step_deg)
    return dataclasses.replace(p, tasks=[dataclasses.replace(t, t_max=t_max) for t in p.tasks])


def _spec(problem, n: int, seed: int = 0):
    cfg = TSHCConfig(n=n, noise="counter", sigma=SigmaRule("random", lo=10.0, hi=1000.0, per="iteration"))
    return init(cfg, problem.n_params, problem.n_tasks, seed).ask_spec()


def _best(fn, repeat: int) -> tuple[float, object]:
    best, out = float("inf"), None
    for _ in range(repeat):
        t0 = time.perf_counter()
        out = fn()
        best = min(best, time.perf_counter() - t0)
    return best, out


def _same(a, b) -> bool:
    return all(np.array_equal(getattr(a, f), getattr(b, f), equal_nan=True) for f in FIELDS)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=400, help="candidates of the large batch")
    ap.add_argument("--step-deg", type=float, default=1.0, help="heading grid of the large batch (1: 181 tasks)")
    ap.add_argument("--t-max", type=int, default=1000)
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--workers", type=int, default=os.cpu_count() or 1)
    ap.add_argument("--sweep", default="10,40,160,640", help="candidate counts for the 19-task sweep")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()

    ray.init(num_cpus=args.workers, include_dashboard=False, log_to_driver=False)
    big = _problem(args.step_deg, args.t_max)
    spec = _spec(big, args.n)
    thetas = spec.rows()
    evaluate(big, thetas[:1], "numba")  # compile
    out: dict = {
        "machine": {
            "cpus": os.cpu_count(),
            "processor": platform.processor() or platform.machine(),
            "load_at_start": os.getloadavg()[0],
        },
        "large": {"n": args.n, "tasks": big.n_tasks, "t_max": args.t_max, "repeat": args.repeat},
    }
    ref = evaluate(big, thetas, "numba")
    steps = ref.rollout_steps
    engines = {"numba (in process, all cores)": lambda: evaluate(big, thetas, "numba")}
    warm = {}
    for w in range(1, args.workers + 1):
        ev = RayEvaluator(big, workers=w)
        warm[w] = ev.warm_up()
        assert _same(ev.evaluate_spec(spec), ref), f"ray with {w} workers differs from numba"
        engines[f"ray, {w} worker(s)"] = lambda ev=ev: ev.evaluate_spec(spec)
    best = dict.fromkeys(engines, float("inf"))
    for _ in range(args.repeat):  # interleaved, so a change of the machine's load hits every engine alike
        for name, fn in engines.items():
            best[name] = min(best[name], _best(fn, 1)[0])
    rows = [{"engine": k, "s": t, "steps_per_s": steps / t} for k, t in best.items()]
    for w, r in zip(warm, rows[1:], strict=True):
        r["warm_up_s"] = warm[w]
    t_numba = rows[0]["s"]
    out["large"]["rollout_steps"] = steps
    out["large"]["rows"] = rows
    t1 = next(r["s"] for r in rows if r["engine"].startswith("ray, 1 "))
    tw = rows[-1]["s"]
    out["large"]["speedup_all_workers_vs_1"] = t1 / tw
    out["large"]["ray_all_vs_numba"] = tw / t_numba

    # overhead: nothing to simulate
    tiny = dataclasses.replace(big, tasks=[dataclasses.replace(big.tasks[0], t_max=1, t_goal=1)])
    one = _spec(tiny, 1)
    reps = max(20, 10 * args.repeat)
    t_nb, _ = _best(lambda: evaluate(tiny, one.rows(), "numba"), reps)
    ev = RayEvaluator(tiny, workers=args.workers)
    ev.warm_up()
    t_ray, _ = _best(lambda: ev.evaluate_spec(one), reps)
    t_ray_med = float(np.median([_best(lambda: ev.evaluate_spec(one), 1)[0] for _ in range(reps)]))
    out["overhead"] = {"numba_s": t_nb, "ray_best_s": t_ray, "ray_median_s": t_ray_med}

    # sweep: 19 tasks
    mid = _problem(10.0, args.t_max)
    ev = RayEvaluator(mid, workers=args.workers)
    ev.warm_up()
    sweep, sweep_repeat = [], max(5, 3 * args.repeat)  # small batches: more repeats against the noise
    for n in [int(x) for x in args.sweep.split(",") if x.strip()]:
        sp = _spec(mid, n, seed=1)
        th = sp.rows()
        t_nb, r_nb = _best(lambda th=th: evaluate(mid, th, "numba"), sweep_repeat)
        t_r, r_r = _best(lambda sp=sp: ev.evaluate_spec(sp), sweep_repeat)
        assert _same(r_nb, r_r)
        sweep.append({"n": n, "tasks": mid.n_tasks, "steps": r_nb.rollout_steps, "numba_s": t_nb, "ray_s": t_r})
    out["sweep"] = sweep
    out["machine"]["load_at_end"] = os.getloadavg()[0]
    ray.shutdown()

    if args.json:
        print(json.dumps(out, indent=1))
        return
    lg, m = out["large"], out["machine"]
    print(f"{m['cpus']} CPUs, load average {m['load_at_start']:.1f} at start, {m['load_at_end']:.1f} at end")
    print(f"large batch: {lg['n']} candidates x {lg['tasks']} tasks, t_max {lg['t_max']}, {steps:.3g} rollout steps")
    for r in rows:
        extra = f"  (warm-up {r['warm_up_s']:.1f} s)" if "warm_up_s" in r else ""
        print(f"  {r['engine']:32s} {r['s']:8.3f} s  {r['steps_per_s']:9.3g} steps/s{extra}")
    print(
        f"  ray {args.workers} workers vs 1: {lg['speedup_all_workers_vs_1']:.2f}x faster; "
        f"time vs numba: {lg['ray_all_vs_numba']:.2f}x"
    )
    o = out["overhead"]
    print(
        f"overhead (1 candidate x 1 task x 1 step): numba {o['numba_s'] * 1e3:.3f} ms, ray best "
        f"{o['ray_best_s'] * 1e3:.2f} ms, median {o['ray_median_s'] * 1e3:.2f} ms"
    )
    print(f"sweep ({mid.n_tasks} tasks, t_max {args.t_max}), ray {args.workers} workers / numba:")
    for s in sweep:
        print(
            f"  n {s['n']:5d}: numba {s['numba_s'] * 1e3:9.2f} ms  ray {s['ray_s'] * 1e3:9.2f} ms  "
            f"ratio {s['ray_s'] / s['numba_s']:6.2f}"
        )


if __name__ == "__main__":
    main()
