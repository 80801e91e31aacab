"""Rollout throughput of the numba kernel (``tshc bench``): float64 (the default) and float32 (search mode).

Workload: an MLP-[5,8,2] with ``goal_delta_steer`` features and the constant-margin VVC (5 km/h) on the
Experiment 3 heading grid ((0,0,0,0) -> (0,0,psi,0), ``tasks`` headings evenly spaced over [0, 180] deg),
candidates theta ~ N(0, 10^2) from a fixed seed. Throughput is rollout steps actually simulated
(``EvalResult.rollout_steps``) per wall-clock second, best of ``repeat``, each precision timed after a warm-up
call that compiles its kernel.
"""

from __future__ import annotations

import os
import platform
import time
from typing import Any

import numpy as np

from tshc.engine import evaluate
from tshc.problem import Problem
from tshc.problem.constraints import VVC
from tshc.problem.features import Features
from tshc.problem.networks import MLP
from tshc.problem.tasks import KMH, bicycle_tolerance, heading_grid

THETA_STD = 10.0
SEED = 0


def bench_problem(tasks: int = 181, t_max: int = 1000) -> Problem:
    """The benchmark problem: ``tasks`` headings evenly spaced over [0, 180] deg (181: the 1 deg grid)."""
    psi = np.linspace(0.0, 180.0, tasks).tolist() if tasks > 1 else [180.0]
    return Problem(
        tasks=heading_grid(psi_goal_deg=psi, tolerance=bicycle_tolerance(0.25, 1.0, 5.0), t_max=t_max),
        network=MLP((5, 8, 2)),
        features=Features(name="goal_delta_steer"),
        vvc=VVC("constant_margin", margin=5.0 * KMH),
    )


def _best_rate(
    problem: Problem, thetas: np.ndarray, backend: str, repeat: int, precision: str = "float64"
) -> tuple[float, int, float]:
    """(best rollout-steps/s, rollout steps per call, best wall seconds) over ``repeat`` calls."""
    best_s, steps = float("inf"), 0
    for _ in range(repeat):
        t0 = time.perf_counter()
        res = evaluate(problem, thetas, backend, precision)
        dt = time.perf_counter() - t0
        steps = res.rollout_steps
        best_s = min(best_s, dt)
    return steps / best_s, steps, best_s


def run_bench(
    candidates: int = 1000,
    tasks: int = 181,
    t_max: int = 1000,
    repeat: int = 3,
    seed: int = SEED,
) -> dict[str, Any]:
    """Measure the numba kernel's float64 and float32 throughput on the same workload; returns a JSON-ready
    dict."""
    for name, val, lo in (
        ("candidates", candidates, 1),
        ("tasks", tasks, 1),
        ("t_max", t_max, 1),
        ("repeat", repeat, 1),
    ):
        if not isinstance(val, (int, np.integer)) or isinstance(val, bool) or val < lo:
            raise ValueError(f"{name}: {val!r} must be an integer >= {lo}")
    problem = bench_problem(tasks, t_max)
    rng = np.random.default_rng(seed)
    thetas = THETA_STD * rng.standard_normal((candidates, problem.n_params))

    t0 = time.perf_counter()
    evaluate(problem, thetas[:1], "numba")  # warm-up: compiles the kernel
    compile_s = time.perf_counter() - t0
    nb_rate, nb_steps, nb_s = _best_rate(problem, thetas, "numba", repeat)
    evaluate(problem, thetas[:1], "numba", "float32")  # compiles the float32 kernel
    f32_rate, _, f32_s = _best_rate(problem, thetas, "numba", repeat, "float32")
    try:
        import numba

        threads: int | None = int(numba.get_num_threads())
        numba_version: str | None = numba.__version__
    except ImportError:  # pragma: no cover - numba is a dependency
        threads, numba_version = None, None
    return {
        "numba_rollout_steps_per_s": nb_rate,
        "numba_float32_rollout_steps_per_s": f32_rate,
        "float32_over_float64": f32_rate / nb_rate,
        "numba_float32_best_s": f32_s,
        "candidates": int(candidates),
        "tasks": int(tasks),
        "t_max": int(t_max),
        "repeat": int(repeat),
        "numba_rollout_steps": int(nb_steps),
        "numba_best_s": nb_s,
        "numba_compile_s": compile_s,
        "theta_std": THETA_STD,
        "seed": int(seed),
        "machine": {
            "platform": platform.platform(),
            "processor": platform.processor() or platform.machine(),
            "cpu_count": os.cpu_count(),
            "python": platform.python_version(),
            "numpy": np.__version__,
            "numba": numba_version,
            "numba_threads": threads,
        },
    }


def format_report(r: dict[str, Any]) -> str:
    """A short human-readable report of :func:`run_bench`'s result."""
    m = r["machine"]
    return "\n".join(
        [
            f"workload: MLP-[5,8,2], goal_delta_steer, constant-margin VVC; {r['tasks']} tasks, "
            f"t_max {r['t_max']}, theta ~ N(0, {r['theta_std']:g}^2), best of {r['repeat']}",
            f"numba: {r['numba_rollout_steps_per_s']:.3g} rollout-steps/s ({r['candidates']} candidates, "
            f"{r['numba_rollout_steps']} steps in {r['numba_best_s']:.3f} s; "
            f"compile {r['numba_compile_s']:.1f} s)",
            f"numba float32 search mode: {r['numba_float32_rollout_steps_per_s']:.3g} rollout-steps/s "
            f"({r['float32_over_float64']:.2f}x float64)",
            f"machine: {m['platform']}, {m['cpu_count']} CPUs, numba threads {m['numba_threads']}",
        ]
    )
