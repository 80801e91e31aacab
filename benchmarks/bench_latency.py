"""Per-step latency of the online controller: Python (``Controller.act``, numpy) against the compiled C export.

    python benchmarks/bench_latency.py [--steps 500] [--repeats 7] [--json]

Both sides step through the same closed-loop states (one episode of ``--steps`` states) in the same run, so the
ratio is comparable on a shared machine. Rows: the MLP-[5,8,2] bicycle controller of Experiments 3/4
(constant-margin VVC, goal_delta_steer) and a 64-64 cart-pole MLP-[5,64,64,1], each with weights ~ N(0, sd^2)
for sd = 300 (the scale of trained weights: tanh mostly saturated) and sd = 1 (tanh mostly unsaturated).

Python: ``Controller.act(state, goal)`` for the bicycle; for the cart-pole, which has no ``Controller`` class,
the same per-step path in Python: ``Features`` + ``MLP.forward`` + clip and affine force scaling (semantics §7).
C: ``tshc_step`` of ``tshc export --format c`` (``tshc.export.c``), compiled with ``gcc -std=c99 -O2`` into a
timing loop (clock_gettime, many passes per repeat). Reported: median over repeats of the time per step.
"""

from __future__ import annotations

import argparse
import json
import math
import platform
import shutil
import statistics
import subprocess
import tempfile
import time
from pathlib import Path

import numpy as np

from tshc.experiments import exp3
from tshc.export.c import export_c
from tshc.files.controller_file import controller_dict
from tshc.online.controller import Controller
from tshc.plants import cartpole
from tshc.plants.cartpole import CartPoleParams
from tshc.problem import Problem
from tshc.problem.constraints import clip, scale_output
from tshc.problem.features import Features
from tshc.problem.networks import MLP
from tshc.problem.tasks import DEG, Task

TIMER = r"""
#define _POSIX_C_SOURCE 199309L
#include <stdio.h>
#include <stdlib.h>
#include <time.h>
#include "controller.h"

static double now_ns(void)
{
    struct timespec t;
    clock_gettime(CLOCK_MONOTONIC, &t);
    return 1e9 * (double)t.tv_sec + (double)t.tv_nsec;
}

/* argv: states file (n, start[4], then n records z[4] goal[4] as doubles), repeats, passes per repeat */
int main(int argc, char **argv)
{
    FILE *f;
    long long n, k;
    double start[4], *zg, a[TSHC_N_OUT], t0, t1, check = 0.0;
    volatile double sink = 0.0;
    int r, p, repeats, passes;
    tshc_memory m;
    if (argc != 4) return 2;
    repeats = atoi(argv[2]);
    passes = atoi(argv[3]);
    f = fopen(argv[1], "rb");
    if (!f || fread(&n, sizeof n, 1, f) != 1 || fread(start, sizeof(double), 4, f) != 4) return 2;
    zg = malloc(sizeof(double) * 8 * (size_t)n);
    if (!zg || fread(zg, sizeof(double), 8 * (size_t)n, f) != 8 * (size_t)n) return 2;
    fclose(f);
    tshc_reset(&m, start, 0);
    for (k = 0; k < n; ++k) { /* controls of one pass, for the check against Python */
        tshc_step(&m, zg + 8 * k, zg + 8 * k + 4, a);
        printf("%.17g%s", a[0], k + 1 < n ? " " : "\n");
        check += a[0];
    }
    for (r = 0; r < repeats; ++r) {
        t0 = now_ns();
        for (p = 0; p < passes; ++p) {
            tshc_reset(&m, start, 0);
            for (k = 0; k < n; ++k) {
                tshc_step(&m, zg + 8 * k, zg + 8 * k + 4, a);
                sink += a[0];
            }
        }
        t1 = now_ns();
        printf("%.6g\n", (t1 - t0) / ((double)passes * (double)n));
    }
    free(zg);
    return check == check ? 0 : 1;
}
"""


def bicycle_case(sd: float, steps: int, seed: int = 0) -> tuple[dict, np.ndarray, np.ndarray, object]:
    """Exp. 3 MLP-[5,8,2] controller with N(0, sd^2) weights; states of one closed-loop episode."""
    prob = exp3.build_problem(psi_goal_deg=[90.0], t_max=steps)
    theta = np.random.default_rng(seed).normal(0.0, sd, prob.n_params)
    doc = controller_dict(prob, theta)
    ctl = Controller.from_dict(doc)
    sim = ctl.simulate(0)
    states = sim["states"][:-1]
    if len(states) < steps:  # solved early: keep stepping the last state so both sides see `steps` records
        states = np.vstack([states, np.tile(states[-1], (steps - len(states), 1))])
    goal = np.array(prob.tasks[0].goal)

    def python_pass() -> list[float]:
        ctl.reset(states[0])
        return [float(ctl.act(z, goal)[0]) for z in states]

    return doc, states, np.tile(goal, (len(states), 1)), python_pass


def cartpole_case(sd: float, steps: int, seed: int = 0) -> tuple[dict, np.ndarray, np.ndarray, object]:
    """64-64 cart-pole MLP-[5,64,64,1] with N(0, sd^2) weights; states of one swing-up episode (semantics §7)."""
    task = Task(
        start=(0.0, 0.0, math.pi, 0.0),
        goal=(0.0,) * 4,
        tolerance={"angle": 12 * DEG},
        t_max=steps,
        t_goal=min(250, steps),
    )
    prob = Problem(
        tasks=[task],
        network=MLP((5, 64, 64, 1)),
        features=Features("cartpole_sincos"),
        model=CartPoleParams(),
        model_name="cartpole",
    )
    theta = np.random.default_rng(seed).normal(0.0, sd, prob.n_params)
    doc = controller_dict(prob, theta)
    p, net, feat = prob.model, prob.network, prob.features

    def python_step(z) -> float:
        u = net.forward(theta, feat(z, None))
        return scale_output(clip(float(u[0]), -1.0, 1.0), p.force_min, p.force_max)

    z, states = task.start, []
    for _ in range(steps):  # the episode is not cut at a crash: latency needs states, not a score
        states.append(z)
        z = cartpole.PLANT.step(z, (python_step(z),), cartpole.PLANT.record(p), p.ts)
    states = np.array(states)

    def python_pass() -> list[float]:
        return [python_step(z) for z in states]

    return doc, states, np.zeros_like(states), python_pass


def time_python(python_pass, repeats: int) -> tuple[list[float], float]:
    """Median seconds per step over ``repeats`` passes, and the first pass's controls."""
    first = python_pass()
    per_step = []
    for _ in range(repeats):
        t0 = time.perf_counter_ns()
        python_pass()
        per_step.append((time.perf_counter_ns() - t0) / len(first) * 1e-9)
    return first, statistics.median(per_step)


def time_c(doc: dict, states: np.ndarray, goals: np.ndarray, repeats: int, gcc: str) -> tuple[list[float], float]:
    """Compile the export into the timing loop; median seconds per step, and one pass's controls."""
    with tempfile.TemporaryDirectory(prefix="tshc_latency_") as d:
        d = Path(d)
        (d / "controller.h").write_text(export_c(doc))
        (d / "timer.c").write_text(TIMER)
        subprocess.run([gcc, "-std=c99", "-O2", "-o", str(d / "timer"), str(d / "timer.c"), "-lm"], check=True)
        zg = np.hstack([states, goals]).astype(np.float64)
        head = np.int64(len(zg)).tobytes() + np.asarray(states[0], dtype=np.float64).tobytes()
        (d / "states.bin").write_bytes(head + zg.tobytes())
        passes = max(1, 200_000 // len(zg))
        out = subprocess.run(
            [str(d / "timer"), str(d / "states.bin"), str(repeats), str(passes)],
            capture_output=True,
            text=True,
            check=True,
        ).stdout.split("\n")
    controls = [float(v) for v in out[0].split()]
    per_step = [float(v) * 1e-9 for v in out[1:] if v.strip()]
    return controls, statistics.median(per_step)


def machine() -> str:
    try:
        lscpu = subprocess.run(["lscpu"], capture_output=True, text=True).stdout
        model = next(ln.split(":", 1)[1].strip() for ln in lscpu.splitlines() if ln.startswith("Model name"))
    except (OSError, StopIteration):
        model = platform.processor() or "unknown CPU"
    import os

    return f"{model}, {os.cpu_count()} cores, Python {platform.python_version()}, numpy {np.__version__}"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=500, help="states per episode (both sides step through them)")
    ap.add_argument("--repeats", type=int, default=7)
    ap.add_argument("--json", action="store_true", help="print the rows as JSON after the table")
    a = ap.parse_args()
    if a.steps < 1 or a.repeats < 1:
        ap.error("--steps and --repeats must be >= 1")
    gcc = shutil.which("gcc")
    if gcc is None:
        raise SystemExit("bench_latency: gcc not found (needed to compile the C export)")
    gcc_version = subprocess.run([gcc, "--version"], capture_output=True, text=True).stdout.splitlines()[0]
    rows = []
    cases = [
        ("bicycle MLP-[5,8,2] (Exp. 3/4)", "tshc.Controller.act", bicycle_case),
        ("cart-pole MLP-[5,64,64,1]", "features + MLP.forward + scaling", cartpole_case),
    ]
    for label, py_what, build in cases:
        for sd in (300.0, 1.0):
            doc, states, goals, python_pass = build(sd, a.steps)
            py_u, py_t = time_python(python_pass, a.repeats)
            c_u, c_t = time_c(doc, states, goals, a.repeats, gcc)
            diff = float(np.max(np.abs(np.array(c_u) - np.array(py_u)) / np.maximum(1.0, np.abs(py_u))))
            rows.append(
                {
                    "controller": label,
                    "weights_sd": sd,
                    "python": py_what,
                    "steps": len(states),
                    "python_us_per_step": py_t * 1e6,
                    "c_ns_per_step": c_t * 1e9,
                    "ratio": py_t / c_t,
                    "max_rel_diff_first_control": diff,
                }
            )
    print(f"machine: {machine()}; {gcc_version}, -std=c99 -O2")
    print(f"{a.steps} steps per episode, median of {a.repeats} repeats\n")
    print("| controller | weights | Python per step | C `tshc_step` per step | Python / C | max rel. diff of a[0] |")
    print("|---|---|---|---|---|---|")
    for r in rows:
        print(
            f"| {r['controller']} | N(0, {r['weights_sd']:g}^2) | {r['python_us_per_step']:.1f} us ({r['python']}) "
            f"| {r['c_ns_per_step']:.0f} ns | {r['ratio']:.0f}x | {r['max_rel_diff_first_control']:.1g} |"
        )
    if a.json:
        print(json.dumps(rows, indent=1))


if __name__ == "__main__":
    main()
