"""Lane refill in the numba kernel: the block kernel without refill vs with refill, in one process.

Workloads (MLP-[5,8,2], goal_delta_steer with scales (1 m, 1 m, pi, 5 km/h), ts = 0.01 s, constant-margin VVC of
5 km/h):
- ``exp3_warm``: the 181 heading-change tasks of Experiment 3 (t_max 2000); candidates theta + sigma * N(0, 1),
  sigma ~ U[10, 1000] per candidate, around the theta of a short TSHC run (1 restart, 3 iterations, n = 200)
  that solves some tasks;
- ``exp3_near``: the same theta with sigma log-uniform in [0.01, 10] (the range of TSHC's adaptive sigma rule,
  and of late iterations when theta has grown large), where rollout lengths differ most;
- ``exp3_cold``: the same tasks, random initial thetas ~ N(0, 10^2);
- ``exp4``: the single 180 deg turn of Experiment 4 (t_max 3000), 500 candidates ~ N(0, 10^2).

Old and new are timed interleaved (old, new, old, new, ...) for ``--repeat`` pairs per workload and precision
(4x as many for the short ``exp4`` calls); the table gives the median of the per-pair ratios old time / new time
and the lane efficiency (rollout steps / lane-steps executed, padding lanes included). Results are checked bitwise
equal between the two.
``--sweep WORKLOAD`` times refill settings (threshold, items per thread, queue layout) on one workload instead.

Usage: python benchmarks/bench_refill.py [--candidates 200] [--repeat 5] [--json] [--sweep WORKLOAD]
"""

from __future__ import annotations

import argparse
import json
import math
import statistics
import time

import numba
import numpy as np

from tshc.engine.numba_cpu import evaluate_numba_stats
from tshc.experiments import exp4
from tshc.plants.bicycle import BicycleParams
from tshc.problem import Problem
from tshc.problem.constraints import VVC
from tshc.problem.features import Features
from tshc.problem.networks import MLP
from tshc.problem.tasks import KMH, heading_grid
from tshc.search.algorithm import SigmaRule, TSHCConfig
from tshc.search.runner import run_tshc

FIELDS = ("solved", "steps", "path", "ret", "final_state")


def exp3_problem(t_max: int = 2000) -> Problem:
    return Problem(
        tasks=heading_grid(step_deg=1.0, t_max=t_max),  # tolerance 0.25 m / 1 deg / 5 km/h
        network=MLP((5, 8, 2)),
        features=Features(name="goal_delta_steer", scale=(1.0, 1.0, math.pi, 5.0 * KMH)),
        model=BicycleParams(ts=0.01),
        vvc=VVC("constant_margin", margin=5.0 * KMH),
    )


def workloads(n: int, seed: int = 0) -> dict[str, tuple[Problem, np.ndarray, str]]:
    rng = np.random.default_rng(seed)
    p3 = exp3_problem()
    cfg = TSHCConfig(n_restarts=1, n_iter=3, n=200, sigma=SigmaRule(mode="random", lo=10, hi=1000, per="iteration"))
    res = run_tshc(p3, cfg, seed=seed)
    sig = rng.uniform(10.0, 1000.0, (n, 1))
    warm = res.theta[None, :] + sig * rng.normal(0.0, 1.0, (n, p3.n_params))
    sig_near = 10.0 ** rng.uniform(-2.0, 1.0, (n, 1))
    near = res.theta[None, :] + sig_near * rng.normal(0.0, 1.0, (n, p3.n_params))
    cold = rng.normal(0.0, 10.0, (n, p3.n_params))
    p4 = exp4.build_problem()
    th4 = rng.normal(0.0, 10.0, (500, p4.n_params))
    return {
        "exp3_warm": (p3, warm, f"{n} x 181 tasks, around a theta solving {res.n_solved}/181"),
        "exp3_near": (p3, near, f"{n} x 181 tasks, the same theta, sigma log-uniform in [0.01, 10]"),
        "exp3_cold": (p3, cold, f"{n} x 181 tasks, thetas ~ N(0, 10^2)"),
        "exp4": (p4, th4, "500 x 1 task, thetas ~ N(0, 10^2)"),
    }


def timed(prob: Problem, th: np.ndarray, precision: str, **kw):
    t0 = time.perf_counter()
    res, lane_steps = evaluate_numba_stats(prob, th, precision=precision, **kw)
    return time.perf_counter() - t0, res, lane_steps


def same_bits(a, b) -> bool:
    def raw(r, f):
        return np.ascontiguousarray(getattr(r, f)).view(np.uint8)

    return all(np.array_equal(raw(a, f), raw(b, f)) for f in FIELDS)


def compare(prob, th, precision: str, repeat: int, variants: dict[str, dict]) -> dict:
    """Time every variant interleaved ``repeat`` times; ratios are against the first variant, pair by pair."""
    names = list(variants)
    times: dict[str, list[float]] = {k: [] for k in names}
    info: dict[str, dict] = {}
    ref = None
    for _ in range(repeat):
        for k in names:
            dt, res, lane_steps = timed(prob, th, precision, **variants[k])
            times[k].append(dt)
            parts = np.array_split(lane_steps, min(numba.get_num_threads(), lane_steps.size))
            if ref is None:
                ref = res
            elif not same_bits(res, ref):
                raise AssertionError(f"{k}: results differ bitwise from {names[0]}")
            info[k] = {
                "efficiency": res.rollout_steps / lane_steps.sum(),
                # lane-steps of the busiest thread / the mean, prange's static schedule taken as an even split
                "thread_imbalance": float(max(c.sum() for c in parts) / (lane_steps.sum() / len(parts))),
                "rollout_steps": res.rollout_steps,
            }
    base = times[names[0]]
    for k in names:
        ratios = [b / t for b, t in zip(base, times[k], strict=True)]
        info[k].update(
            median_s=statistics.median(times[k]),
            speedup=statistics.median(ratios),
            speedup_range=(min(ratios), max(ratios)),
            steps_per_s=info[k]["rollout_steps"] / statistics.median(times[k]),
        )
    return info


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--candidates", type=int, default=200)
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--json", action="store_true")
    ap.add_argument("--sweep", metavar="WORKLOAD", help="time refill settings on one workload instead of old vs new")
    a = ap.parse_args()
    wl = workloads(a.candidates)
    for prob, th, _ in wl.values():  # compile outside the timings
        for precision in ("float64", "float32"):
            for refill in (False, True):
                evaluate_numba_stats(prob, th[:2], precision=precision, refill=refill)
    out: dict = {}
    if a.sweep:
        variants = {"old": {"refill": False}}
        for ipt in (1, 2):
            for below in (0.0, 0.75, 0.9, 0.95, 0.98, 1.0):
                variants[f"strided ipt={ipt} below={below}"] = {"items_per_thread": ipt, "refill_below": below}
        variants["contiguous ipt=1 below=0.95"] = {"strided": False, "refill_below": 0.95}
        variants["contiguous ipt=4 below=0.95"] = {"strided": False, "items_per_thread": 4, "refill_below": 0.95}
        prob, th, _ = wl[a.sweep]
        for precision in ("float64", "float32"):
            info = compare(prob, th, precision, a.repeat, variants)
            out[precision] = info
            print(f"{a.sweep} {precision}")
            for k, v in info.items():
                print(
                    f"  {k:32s} speedup {v['speedup']:.3f} ({v['speedup_range'][0]:.2f}-{v['speedup_range'][1]:.2f})"
                    f"  efficiency {v['efficiency']:.3f}  {v['steps_per_s']:.3g} steps/s"
                )
    else:
        print("| workload | precision | rollout steps | lane efficiency old | new | speedup new/old (median, range) |")
        print("|---|---|---|---|---|---|")
        for name, (prob, th, what) in wl.items():
            for precision in ("float64", "float32"):
                reps = a.repeat * (4 if name == "exp4" else 1)  # 30-70 ms a call: more pairs against the noise
                info = compare(prob, th, precision, reps, {"old": {"refill": False}, "new": {"refill": True}})
                out[f"{name}/{precision}"] = {"workload": what, **info}
                o, n = info["old"], info["new"]
                print(
                    f"| {name}: {what} | {precision} | {o['rollout_steps']:.3g} | {o['efficiency']:.2f} | "
                    f"{n['efficiency']:.2f} | {n['speedup']:.2f}x ({n['speedup_range'][0]:.2f}-"
                    f"{n['speedup_range'][1]:.2f}) |",
                    flush=True,
                )
    if a.json:
        print(json.dumps(out))


if __name__ == "__main__":
    main()
