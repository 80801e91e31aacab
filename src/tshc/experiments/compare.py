"""The baselines a user would pick instead of TSHC, side by side on the same tasks and machine in one run
(``python -m tshc reproduce compare --out DIR``; needs ``pip install 'tshc[compare]'``).

The comparisons (docs/experiments.md, "What compare runs"):

1. **Online MPC against the TSHC controller** (``mpc``) on the 19-task heading grid (Experiment 3 at 10 deg) and the
   Experiment 4 task: nonlinear MPC (:mod:`tshc.baselines.mpc`) solved by IPOPT and Fatrop through CasADi and by
   acados SQP-RTI (its own environment, :mod:`tshc.baselines.acados_mpc`), each at the solve period it sustains,
   closes the loop on the plant of semantics §1-2 with the same windows and goal test; reported per task and
   solver: solved, steps, path; per problem and solver the time per solve (median, p99) and the solves longer than
   the control period, against the exported C controller's step (``tshc export --format c``, compiled with gcc and
   timed step by step on its own closed-loop states, in the same run).
2. **MPC on the cart-pole** (``mpc-cartpole``, :mod:`tshc.baselines.cart_pole_mpc`): the Experiment 2 tasks with
   every solver, nominal and on the perturbed cart-poles of 4., beside the Experiment 2 network and its C step.
3. **MPC on held-out perturbed bicycles** (``mpc-robust``): the instances of examples/robust_bicycle.toml's spec
   (:func:`robust_spec`, seed 7), every solver beside the nominal- and a robust-trained TSHC network.
4. **Energy swing-up + LQR against the Experiment 2 network** (``cartpole``, :mod:`tshc.baselines.lqr`) on the
   Experiment 2 tasks and goal test, on the nominal cart-pole and on ``n_perturb`` cart-pole models with both
   masses drawn uniformly within +-10% (:func:`mass_perturbations`), with 95% Wilson intervals on the success rates.
5. **CMA-ES against Algorithm 1** (``search``, :mod:`tshc.baselines.cmaes`) on the 19-task grid: the same engine
   scores, two objectives (sum of J; tasks first, then J) beside TSHC with the matching selection rule
   (``return``: the paper's step 29; ``tasks``), the same budget of candidate evaluations, the same seeds; tasks
   solved by the anytime best against wall time, and the float64 re-simulation of each final best.

:func:`reproduce` writes ``summary.json`` (every figure), ``curves.json`` (the search curves), the TSHC controller
files it times and, with matplotlib, ``tasks_vs_time.png``; :func:`summary_lines` gives the MPC tables in the form
of docs/benchmarks.md.
"""

from __future__ import annotations

import dataclasses
import math
import os
import shutil
import subprocess
import tempfile
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from tshc.files.runfiles import announcer, finite_or_none, machine_info, prepare_out, warm_up, write_json

#: the optional packages this module needs, by import name (PyPI name in the install hint)
EXTRA = {"casadi": "casadi", "cma": "cma", "control": "control"}
INSTALL_HINT = "pip install 'tshc[compare]'"

CONFIG: dict[str, Any] = {
    "grid_step_deg": 10.0,  # Experiment 3 at 10 deg: 19 tasks
    "seeds": [0],
    # TSHC: Experiment 3's settings (10 restarts x 20 iterations x n 500, t_max 4000, float32 search)
    "tshc_selections": ["return", "tasks"],
    # CMA-ES: same number of candidate evaluations as TSHC's 10 x 20 x 500
    "cma": {"sigma0": 100.0, "popsize": None},
    "cma_objectives": {"return": "sum_j", "tasks": "tasks"},  # paired with TSHC's selection rule
    # MPC (tshc.baselines.mpc.MPCConfig, every solver); plant steps between solves per solver: the period each
    # sustains (IPOPT: 10, 100 ms; Fatrop and acados SQP-RTI: every 10 ms step)
    "mpc": {},
    "mpc_solve_every": {"ipopt": 10, "fatrop": 1, "acados": 1},
    # cart-pole MPC (tshc.baselines.cart_pole_mpc.CartPoleMPCConfig): every 20 ms step, each solver
    "cart_pole_mpc": {},
    "cart_pole_mpc_solve_every": {"ipopt": 1, "fatrop": 1, "acados": 1},
    "mpc_n_perturb": 100,  # perturbed cart-poles the MPC runs on (the first of the n_perturb models)
    # held-out perturbed bicycles of mpc-robust: examples/robust_bicycle.toml's spec, drawn with seed 7 (as
    # benchmarks/bench_robust.py), mpc_heldout instances per task; the robust-trained Experiment 4 network: its
    # task times k instances drawn with seed 1000 + seed (tshc.robust.multiply_tasks), nominal task kept
    "robust_spec": {
        "samples": 100,
        "seed": 0,
        "params": {
            "wheelbase": {"dist": "uniform", "rel": 0.05},
            "steering_rate": {"fields": ["ddelta_min", "ddelta_max"], "dist": "uniform", "rel": 0.2},
        },
        "delay": {"min": 0, "max": 3},
        "noise": {"dist": "normal", "x": 0.01, "y": 0.01, "psi": 0.002, "v": 0.02},
        "initial": {"dist": "uniform", "x": 0.05, "y": 0.05, "psi": 0.005},
    },
    "robust_heldout_seed": 7,
    "mpc_heldout": {"exp4": 40, "grid": 5},  # per task (the grid: 19 tasks x 5)
    "robust_train": {"k": 3, "seed": 1000},
    # cart-pole: Experiment 2 study (b), both tasks in one network, paper settings; perturbed models
    "cartpole_seed": 0,
    "n_perturb": 100,
    "perturb_rel": 0.10,
    "perturb_seed": 12345,
    # C timing: passes over the controller's closed-loop states
    "c_repeats": 20,
}


def missing_extra() -> list[str]:
    """The packages of the ``compare`` extra that cannot be imported (empty when all are there)."""
    import importlib

    missing = []
    for mod in EXTRA:
        try:
            importlib.import_module(mod)
        except ImportError:
            missing.append(EXTRA[mod])
    return missing


def require_extra() -> None:
    """RuntimeError with the install hint when the ``compare`` extra is incomplete."""
    missing = missing_extra()
    if missing:
        raise RuntimeError(f"reproduce compare needs {', '.join(missing)} (the compare extra): {INSTALL_HINT}")


# ------------------------------------------------------------------------------------------------ statistics
def wilson(k: int, n: int, z: float = 1.959963984540054) -> tuple[float, float]:
    """95% Wilson score interval of a success rate k/n (``(0, 1)`` for n = 0)."""
    if n == 0:
        return 0.0, 1.0
    ph = k / n
    den = 1.0 + z * z / n
    mid = (ph + z * z / (2 * n)) / den
    half = z * math.sqrt(ph * (1.0 - ph) / n + z * z / (4 * n * n)) / den
    return (0.0 if k == 0 else max(0.0, mid - half)), (1.0 if k == n else min(1.0, mid + half))


def mass_perturbations(base, n: int, rel: float, seed: int) -> list:
    """``n`` copies of the cart-pole parameters ``base`` with ``mass_cart`` and ``mass_pole`` each multiplied by
    an independent ``U[1 - rel, 1 + rel]`` factor from ``Generator(PCG64(seed))`` (cart factor first)."""
    if not (isinstance(n, int) and n >= 0):
        raise ValueError(f"n_perturb: {n!r} must be an integer >= 0")
    if not (0.0 <= rel < 1.0):
        raise ValueError(f"perturb_rel: {rel!r} must lie in [0, 1)")
    rng = np.random.Generator(np.random.PCG64(int(seed)))
    f = rng.uniform(1.0 - rel, 1.0 + rel, size=(n, 2))
    return [
        dataclasses.replace(base, mass_cart=base.mass_cart * a, mass_pole=base.mass_pole * b) for a, b in f.tolist()
    ]


def _load() -> list[float]:
    """The 1-, 5- and 15-minute load averages (what ``uptime`` shows), beside each timed part."""
    return [round(v, 2) for v in os.getloadavg()]


def _pct(x: Sequence[float], q: float) -> float | None:
    return float(np.percentile(np.asarray(x, dtype=np.float64), q)) if len(x) else None


# ------------------------------------------------------------------------------------------------ C timing
C_TIMER = r"""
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

/* argv: input (n_tasks; per task: n, start[4], goal[4], n states[4]), output, repeats.
 * output: the controls of the first pass, then repeats x (per-step ns of every step), then repeats x
 * (empty-timer ns of every step), then repeats x (ns per step of an untimed pass). */
int main(int argc, char **argv)
{
    FILE *f, *o;
    long long nt, k, j, total = 0, *n;
    double **buf, a[TSHC_N_OUT], t0, t1;
    volatile double sink = 0.0;
    int r, repeats;
    tshc_memory m;
    if (argc != 4) return 2;
    repeats = atoi(argv[3]);
    f = fopen(argv[1], "rb");
    o = fopen(argv[2], "wb");
    if (!f || !o || fread(&nt, sizeof nt, 1, f) != 1) return 2;
    n = malloc(sizeof(long long) * (size_t)nt);
    buf = malloc(sizeof(double *) * (size_t)nt);
    for (k = 0; k < nt; ++k) {
        if (fread(&n[k], sizeof(long long), 1, f) != 1) return 2;
        buf[k] = malloc(sizeof(double) * (size_t)(8 + 4 * n[k]));
        if (fread(buf[k], sizeof(double), (size_t)(8 + 4 * n[k]), f) != (size_t)(8 + 4 * n[k])) return 2;
        total += n[k];
    }
    fclose(f);
    for (k = 0; k < nt; ++k) {
        tshc_reset(&m, buf[k], 0);
        for (j = 0; j < n[k]; ++j) {
            tshc_step(&m, buf[k] + 8 + 4 * j, buf[k] + 4, a);
            fwrite(a, sizeof(double), TSHC_N_OUT, o);
        }
    }
    for (r = 0; r < repeats; ++r)
        for (k = 0; k < nt; ++k) {
            tshc_reset(&m, buf[k], 0);
            for (j = 0; j < n[k]; ++j) {
                double dt;
                t0 = now_ns();
                tshc_step(&m, buf[k] + 8 + 4 * j, buf[k] + 4, a);
                t1 = now_ns();
                sink += a[0];
                dt = t1 - t0;
                fwrite(&dt, sizeof(double), 1, o);
            }
        }
    for (r = 0; r < repeats; ++r)
        for (k = 0; k < nt; ++k)
            for (j = 0; j < n[k]; ++j) {
                double dt;
                t0 = now_ns();
                t1 = now_ns();
                dt = t1 - t0;
                fwrite(&dt, sizeof(double), 1, o);
            }
    for (r = 0; r < repeats; ++r) {
        double per;
        t0 = now_ns();
        for (k = 0; k < nt; ++k) {
            tshc_reset(&m, buf[k], 0);
            for (j = 0; j < n[k]; ++j) {
                tshc_step(&m, buf[k] + 8 + 4 * j, buf[k] + 4, a);
                sink += a[0];
            }
        }
        t1 = now_ns();
        per = (t1 - t0) / (double)total;
        fwrite(&per, sizeof(double), 1, o);
    }
    fclose(o);
    return sink == sink ? 0 : 1;
}
"""


def time_c_controller(doc: dict, trajs: list[dict], tasks, repeats: int, gcc: str | None = None) -> dict:
    """Compile ``doc``'s C export (``-std=c99 -O2``) into :data:`C_TIMER` and time ``tshc_step`` on the
    states of ``trajs`` (one closed-loop trajectory per task, the task's start and goal): every step timed alone
    with ``clock_gettime`` (median, p99; the timer's own cost measured the same way and reported beside it) and
    whole untimed passes (mean per step). The first pass's controls are held against the trajectories' applied
    controls (``max_abs_diff_controls``)."""
    from tshc.export.c import export_c

    gcc = gcc or shutil.which("gcc")
    if gcc is None:
        return {"error": "gcc not found: the C controller was not timed"}
    with tempfile.TemporaryDirectory(prefix="tshc_compare_c_") as tmp:
        d = Path(tmp)
        (d / "controller.h").write_text(export_c(doc))
        (d / "timer.c").write_text(C_TIMER)
        subprocess.run([gcc, "-std=c99", "-O2", "-o", str(d / "timer"), str(d / "timer.c"), "-lm"], check=True)
        parts = [np.int64(len(trajs)).tobytes()]
        total = 0
        for tr, task in zip(trajs, tasks, strict=True):
            st = np.asarray(tr["states"][:-1], dtype=np.float64)  # the state each step acts on
            parts += [np.int64(len(st)).tobytes(), np.asarray(task.start, np.float64).tobytes()]
            parts += [np.asarray(task.goal, np.float64).tobytes(), st.tobytes()]
            total += len(st)
        (d / "in.bin").write_bytes(b"".join(parts))
        subprocess.run([str(d / "timer"), str(d / "in.bin"), str(d / "out.bin"), str(int(repeats))], check=True)
        raw = np.fromfile(d / "out.bin", dtype=np.float64)
    n_out = int(doc["network"]["layers"][-1]) if "network" in doc else 2
    ctrl = raw[: total * n_out].reshape(total, n_out)
    rest = raw[total * n_out :]
    per_step = rest[: repeats * total]
    empty = rest[repeats * total : 2 * repeats * total]
    passes = rest[2 * repeats * total :]
    ref = np.vstack([np.asarray(tr["controls"], dtype=np.float64) for tr in trajs])
    diff = float(np.max(np.abs(ctrl[:, : ref.shape[1]] - ref))) if len(ref) else 0.0
    return {
        "steps_per_pass": int(total),
        "repeats": int(repeats),
        "per_step_median_s": float(np.median(per_step)) * 1e-9,
        "per_step_p99_s": float(np.percentile(per_step, 99)) * 1e-9,
        "timer_overhead_median_s": float(np.median(empty)) * 1e-9,
        "timer_overhead_p99_s": float(np.percentile(empty, 99)) * 1e-9,
        "untimed_pass_mean_per_step_s": float(np.median(passes)) * 1e-9,
        "max_abs_diff_controls": diff,
        "compiler": subprocess.run([gcc, "--version"], capture_output=True, text=True).stdout.splitlines()[0],
        "cflags": "-std=c99 -O2",
    }


# ------------------------------------------------------------------------------------------------ TSHC / CMA-ES
def _tshc_run(problem, seed: int, selection: str, say, overrides: dict) -> dict:
    from tshc.experiments import exp3
    from tshc.search.runner import run_tshc

    config = exp3.build_config(selection=selection, **overrides)
    curve: list[dict] = []

    def cb(row: dict) -> None:
        curve.append(
            {
                "evaluations": (len(curve) + 1) * config.n,
                "best_so_far": row["best_so_far"],
                "n_solved_gen": row["n_tasks_star"],
                "wall_time_s": row["wall_time_s"],
            }
        )

    res = run_tshc(problem, config, seed, precision=exp3.CONFIG["ours"]["precision"], callback=cb)
    say(f"  tshc {selection} seed {seed}: {res.n_solved}/{problem.n_tasks} in search, {res.wall_time_s:.1f} s")
    return {"theta": res.theta, "wall_time_s": res.wall_time_s, "curve": curve, "config": config.to_dict()}


def _cma_run(problem, seed: int, objective: str, budget: int, say, cma_opts: dict) -> dict:
    from tshc.baselines.cmaes import CMAConfig, run_cma
    from tshc.engine import evaluate
    from tshc.experiments import exp3

    prec = exp3.CONFIG["ours"]["precision"]
    cfg = CMAConfig(objective=objective, budget=int(budget), **cma_opts)
    t_max = np.array([t.t_max for t in problem.tasks], dtype=np.float64)
    res = run_cma(lambda th: evaluate(problem, th, "numba", prec), problem.n_params, t_max, cfg, seed)
    curve = [
        {k: r[k] for k in ("evaluations", "best_so_far", "n_solved_gen", "wall_time_s", "restart")}
        for r in res["history"]
    ]
    say(
        f"  cma-es {objective} seed {seed}: {res['n_solved']}/{problem.n_tasks} in search, "
        f"{res['restarts']} CMA-ES restarts, {res['wall_time_s']:.1f} s"
    )
    return {"theta": res["theta"], "wall_time_s": res["wall_time_s"], "curve": curve, "config": cfg.to_dict()}


def _resim(problem, theta) -> dict:
    """Float64 re-simulation of ``theta`` (the certificate's semantics): tasks solved, total path of the solved."""
    from tshc.files.controller_file import evaluate_float64

    if theta is None:
        return {"tasks_solved": 0, "total_path_m": None, "solved": [False] * problem.n_tasks}
    r = evaluate_float64(problem, np.asarray(theta, dtype=np.float64)[None])
    s = r.solved[0]
    return {
        "tasks_solved": int(s.sum()),
        "total_path_m": float(-r.path[0][s].sum()) if s.any() else None,
        "solved": [bool(v) for v in s],
        "path_m": [float(-v) for v in r.path[0]],
        "steps": [int(v) for v in r.steps[0]],
    }


def _time_to(curve: list[dict], n: int) -> float | None:
    for row in curve:
        if row["best_so_far"] >= n:
            return row["wall_time_s"]
    return None


def search_comparison(problem, seeds: Sequence[int], say, tshc_overrides: dict, cma_opts: dict) -> dict:
    """TSHC (both selection rules) and CMA-ES (both objectives) per seed on ``problem``; CMA-ES gets the
    candidate evaluations TSHC's config allows (n_restarts x n_iter x n)."""
    from tshc.experiments import exp3

    runs = []
    thetas: dict[tuple[str, str, int], Any] = {}
    for seed in seeds:
        for sel in CONFIG["tshc_selections"]:
            t = _tshc_run(problem, seed, sel, say, tshc_overrides)
            cfg = exp3.build_config(selection=sel, **tshc_overrides)
            budget = cfg.n_restarts * cfg.n_iter * cfg.n
            c = _cma_run(problem, seed, CONFIG["cma_objectives"][sel], budget, say, cma_opts)
            for method, r in (("tshc", t), ("cma-es", c)):
                f64 = _resim(problem, r["theta"])
                runs.append(
                    {
                        "method": method,
                        "objective": sel if method == "tshc" else CONFIG["cma_objectives"][sel],
                        "seed": int(seed),
                        "wall_time_s": r["wall_time_s"],
                        "evaluations": r["curve"][-1]["evaluations"] if r["curve"] else 0,
                        "best_in_search": r["curve"][-1]["best_so_far"] if r["curve"] else 0,
                        "time_to_all_s": _time_to(r["curve"], problem.n_tasks),
                        "time_to_half_s": _time_to(r["curve"], (problem.n_tasks + 1) // 2),
                        "float64": {k: v for k, v in f64.items() if k in ("tasks_solved", "total_path_m")},
                        "curve": r["curve"],
                        "config": r["config"],
                    }
                )
                thetas[(method, sel, int(seed))] = r["theta"]
    return {"runs": runs, "thetas": thetas}


# ------------------------------------------------------------------------------------------------ MPC
def solver_availability(solvers: Sequence[str], acados_python: str | None = None) -> dict[str, dict]:
    """For each MPC solver: ``available`` and ``detail`` (the version, or why it cannot run, one line with the
    install hint): IPOPT and Fatrop through CasADi's plugins, acados through :func:`tshc.baselines.acados_mpc.
    acados_status` of ``acados_python`` (default: the environment variable ``TSHC_ACADOS_PYTHON``)."""
    import casadi as ca

    version = ca.CasadiMeta.version()
    out: dict[str, dict] = {}
    for s in solvers:
        if s in ("ipopt", "fatrop"):
            ok = bool(ca.has_nlpsol(s))
            detail = f"casadi {version} nlpsol plugin {s!r}"
            if not ok:
                detail = f"{s}: casadi {version} has no nlpsol plugin {s!r} (Fatrop ships with casadi >= 3.6.7)"
            out[s] = {"available": ok, "detail": detail}
        elif s == "acados":
            from tshc.baselines.acados_mpc import acados_python as which
            from tshc.baselines.acados_mpc import acados_status

            ok, detail = acados_status(which(acados_python))
            out[s] = {"available": ok, "detail": detail}
        else:
            raise ValueError(f"mpc solvers: {s!r} is not one of {', '.join(MPC_SOLVERS)}")
    return out


def _solve_stats(times: list[float], period_s: float, solve_period_s: float) -> dict:
    med, p99 = _pct(times, 50), _pct(times, 99)
    return {
        "mpc_solves": len(times),
        "mpc_per_step_median_s": med,
        "mpc_per_step_p99_s": p99,
        "mpc_per_step_max_s": max(times) if times else None,
        "control_period_s": period_s,
        "solve_period_s": solve_period_s,
        "meets_control_period_median": None if med is None else bool(med <= period_s),
        "meets_control_period_p99": None if p99 is None else bool(p99 <= period_s),
        "mpc_solves_over_control_period": int(sum(t > period_s for t in times)),
        "mpc_solves_over_solve_period": int(sum(t > solve_period_s for t in times)),
    }


def mpc_comparison(
    tasks_by_name: dict[str, Any],
    tshc_docs: dict[str, dict],
    say,
    mpc_opts: dict,
    repeats: int,
    solvers: Sequence[str] = ("ipopt",),
    acados_python: str | None = None,
    solve_every: dict[str, int] | None = None,
):
    """Closed-loop MPC with each available solver of ``solvers`` on every task of each problem in
    ``tasks_by_name`` beside the TSHC controller of ``tshc_docs`` (the same name): per task, solved / steps /
    path; per problem and solver, the per-solve times; the C controller's step time once per problem, in this
    process. A solver that cannot run is listed under ``solvers`` with the reason and has no rows."""
    from tshc.baselines.mpc import BicycleMPC, MPCConfig, run_task
    from tshc.engine import trajectories
    from tshc.experiments.exp3 import heading_lower_bound
    from tshc.files.controller_file import claimed_path_m, problem_from_dict

    every = {**CONFIG["mpc_solve_every"], **(solve_every or {})}
    avail = solver_availability(solvers, acados_python)
    run = [s for s in solvers if avail[s]["available"]]
    for s in solvers:
        if not avail[s]["available"]:
            say(f"  mpc {s}: not run: {avail[s]['detail']}")
    cfgs = {s: MPCConfig(**{"solve_every": every[s], **mpc_opts, "solver": s}) for s in run}
    out: dict[str, Any] = {"solvers": avail, "config": {s: c.to_dict() for s, c in cfgs.items()}, "problems": {}}
    for name, problem in tasks_by_name.items():
        doc = tshc_docs[name]
        tp, theta = problem_from_dict(doc)
        trajs = trajectories(tp, theta)
        c = time_c_controller(doc, trajs, tp.tasks, repeats)
        rows: list[dict] = []
        for k, task in enumerate(problem.tasks):
            cert = doc["tasks"][k]["result"]
            rows.append(
                {
                    "psi_goal_deg": round(math.degrees(task.goal[2]), 9),
                    "t_max": task.t_max,
                    "lower_bound_m": heading_lower_bound(task.goal[2], problem.model),
                    "tshc": {"solved": cert["solved"], "steps": cert["steps"], "path_m": claimed_path_m(cert)},
                    "mpc": {},
                }
            )
        by_solver: dict[str, Any] = {}
        for s in run:
            cfg = cfgs[s]
            t0 = time.perf_counter()
            with BicycleMPC(problem.model, problem.vvc, problem.tasks[0].goal[3], cfg, acados_python) as mpc:
                build_s = time.perf_counter() - t0
                times: list[float] = []
                first: list[float] = []
                calls: list[float] = []
                for k, task in enumerate(problem.tasks):
                    r = run_task(mpc, task)
                    times += r["solve_times_s"]
                    first += r["solve_times_s"][:1]
                    calls += r["call_times_s"]
                    rows[k]["mpc"][s] = {
                        "solved": r["solved"],
                        "steps": r["steps"],
                        "path_m": r["path_m"],
                        "fixed_point_stop": r["fixed_point_stop"],
                        "per_step_median_s": _pct(r["solve_times_s"], 50),
                        "per_step_p99_s": _pct(r["solve_times_s"], 99),
                        "solver_status": r["solver_status"],
                        "iter_median": r["iter_median"],
                        "iter_max": r["iter_max"],
                        "cold_reseeds": r["reseeds"],
                        "final_state": r["final_state"],
                    }
                    m = rows[k]["mpc"][s]
                    say(
                        f"  mpc {name} {s} psi {rows[k]['psi_goal_deg']:g} deg: solved={r['solved']} "
                        f"steps={r['steps']} path {r['path_m']:.2f} m, median "
                        f"{1e3 * (m['per_step_median_s'] or 0):.2f} ms (tshc: solved={rows[k]['tshc']['solved']} "
                        f"path {rows[k]['tshc']['path_m']:.2f} m)"
                    )
            both = [r for r in rows if r["mpc"][s]["solved"] and r["tshc"]["solved"]]
            summ = {
                "n_tasks": len(rows),
                "mpc_solved": sum(r["mpc"][s]["solved"] for r in rows),
                "tshc_solved": sum(r["tshc"]["solved"] for r in rows),
                "both_solved": len(both),
                "mpc_path_both_m": sum(r["mpc"][s]["path_m"] for r in both),
                "tshc_path_both_m": sum(r["tshc"]["path_m"] for r in both),
                "lower_bound_both_m": sum(r["lower_bound_m"] for r in both),
                "plant_steps": sum(r["mpc"][s]["steps"] for r in rows),
                "mpc_build_s": build_s,
                "solve_every": cfg.solve_every,
                **_solve_stats(times, problem.model.ts, problem.model.ts * cfg.solve_every),
                "mpc_first_solve_median_s": _pct(first, 50),
                "mpc_first_solve_max_s": max(first) if first else None,
                "mpc_call_median_s": _pct(calls, 50),
                "mpc_call_p99_s": _pct(calls, 99),
            }
            if "per_step_median_s" in c and summ["mpc_per_step_median_s"] is not None:
                summ["ratio_median_mpc_over_c"] = summ["mpc_per_step_median_s"] / c["per_step_median_s"]
                summ["ratio_p99_mpc_over_c"] = summ["mpc_per_step_p99_s"] / c["per_step_p99_s"]
            by_solver[s] = summ
        out["problems"][name] = {"c": c, "solvers": by_solver, "tasks": rows}
    return out


def cart_pole_mpc_comparison(
    problem,
    theta,
    say,
    repeats: int,
    n_perturb: int,
    rel: float,
    perturb_seed: int,
    solvers: Sequence[str] = ("ipopt",),
    acados_python: str | None = None,
    mpc_opts: dict | None = None,
    solve_every: dict[str, int] | None = None,
) -> dict:
    """Cart-pole MPC (:mod:`tshc.baselines.cart_pole_mpc`) with each available solver on the Experiment 2 tasks of
    ``problem``, nominal and on the first ``n_perturb`` models of :func:`mass_perturbations`, beside the network
    ``theta`` (TSHC, Experiment 2 study (b)) on the same models and its C step time measured in this process."""
    from tshc.baselines.cart_pole_mpc import CartPoleMPC, CartPoleMPCConfig, run_task
    from tshc.engine import evaluate, trajectories
    from tshc.files.controller_file import controller_dict, problem_from_dict

    every = {**CONFIG["cart_pole_mpc_solve_every"], **(solve_every or {})}
    avail = solver_availability(solvers, acados_python)
    run = [s for s in solvers if avail[s]["available"]]
    for s in solvers:
        if not avail[s]["available"]:
            say(f"  cart-pole mpc {s}: not run: {avail[s]['detail']}")
    cfgs = {s: CartPoleMPCConfig(**{"solve_every": every[s], **(mpc_opts or {}), "solver": s}) for s in run}
    nominal = problem.model
    models = [nominal, *mass_perturbations(nominal, n_perturb, rel, perturb_seed)]
    from tshc.experiments import exp2

    names = [exp2.STUDIES["b"][0][k] for k in range(problem.n_tasks)]
    doc = controller_dict(problem, theta, training={"by": "reproduce compare"})
    tp, th = problem_from_dict(doc)
    c = time_c_controller(doc, trajectories(tp, th), tp.tasks, repeats)
    tshc_ok = np.array(
        [evaluate(dataclasses.replace(problem, model=m), np.asarray(theta)[None], "numba").solved[0] for m in models]
    )

    out: dict[str, Any] = {
        "solvers": avail,
        "config": {s: cf.to_dict() for s, cf in cfgs.items()},
        "tasks": names,
        "n_perturb": n_perturb,
        "perturb_rel": rel,
        "perturb_seed": perturb_seed,
        "c": c,
        "tshc": cart_pole_rates(tshc_ok, names, n_perturb),
        "mpc": {},
    }
    for s in run:
        t0 = time.perf_counter()
        with CartPoleMPC(nominal, cfgs[s], acados_python) as mpc:
            build_s = time.perf_counter() - t0
            ok = np.zeros((len(models), problem.n_tasks), dtype=bool)
            nominal_rows = []
            times: list[float] = []
            pert_times: list[float] = []
            for i, m in enumerate(models):
                for k, task in enumerate(problem.tasks):
                    r = run_task(mpc, task, m)
                    ok[i, k] = r["solved"]
                    (times if i == 0 else pert_times).extend(r["solve_times_s"])
                    if i == 0:
                        nominal_rows.append(
                            {
                                "task": names[k],
                                "solved": r["solved"],
                                "crashed": r["crashed"],
                                "steps": r["steps"],
                                "per_step_median_s": _pct(r["solve_times_s"], 50),
                                "per_step_p99_s": _pct(r["solve_times_s"], 99),
                                "first_solve_s": r["solve_times_s"][0] if r["solve_times_s"] else None,
                                "solver_status": r["solver_status"],
                                "final_state": r["final_state"],
                            }
                        )
                        say(
                            f"  cart-pole mpc {s} {names[k]}: solved={r['solved']} steps={r['steps']}, median "
                            f"{1e3 * (nominal_rows[-1]['per_step_median_s'] or 0):.2f} ms"
                        )
            rt = cart_pole_rates(ok, names, n_perturb)
            say(f"  cart-pole mpc {s}: both tasks on {rt['both']['perturbed']}/{n_perturb} perturbed models")
        ts = nominal.ts
        out["mpc"][s] = {
            **rt,
            "nominal_tasks": nominal_rows,
            "mpc_build_s": build_s,
            "solve_every": cfgs[s].solve_every,
            **_solve_stats(times, ts, ts * cfgs[s].solve_every),
            "perturbed_per_step_median_s": _pct(pert_times, 50),
            "perturbed_per_step_p99_s": _pct(pert_times, 99),
        }
        med = out["mpc"][s]["mpc_per_step_median_s"]
        if "per_step_median_s" in c and med is not None:
            out["mpc"][s]["ratio_median_mpc_over_c"] = med / c["per_step_median_s"]
            out["mpc"][s]["ratio_p99_mpc_over_c"] = out["mpc"][s]["mpc_per_step_p99_s"] / c["per_step_p99_s"]
    return out


def robust_spec(plant: Any = None):
    """The perturbation spec of mpc-robust (:data:`CONFIG` ``robust_spec``, the one of
    examples/robust_bicycle.toml) as a :class:`tshc.robust.RobustSpec`, its names checked against ``plant``."""
    from tshc.robust import spec_from_dict

    return spec_from_dict(CONFIG["robust_spec"], plant)


def mpc_robust_comparison(
    problems: dict[str, Any],
    thetas: dict[str, np.ndarray],
    say,
    seed: int,
    exp4_config,
    heldout: dict[str, int],
    solvers: Sequence[str] = ("ipopt",),
    acados_python: str | None = None,
    mpc_opts: dict | None = None,
    solve_every: dict[str, int] | None = None,
) -> dict:
    """Every controller on the same ``heldout[name]`` perturbed instances of each task of each problem
    (:func:`tshc.robust.sample` of :func:`robust_spec`, seed ``robust_heldout_seed``): the MPC of each available
    solver (built on the nominal model, :func:`tshc.baselines.mpc.run_task`), the nominal-trained TSHC networks
    ``thetas`` and, for Experiment 4, a robust-trained network (its task times ``robust_train.k`` instances,
    trained here with ``exp4_config``; :func:`tshc.robust.evaluate_robust` for both networks). Success rates with
    95% Wilson intervals over all instances of a problem."""
    from tshc.baselines.mpc import BicycleMPC, MPCConfig, run_task
    from tshc.robust import evaluate_robust, multiply_tasks, sample
    from tshc.search.runner import run_tshc

    spec = robust_spec(problems["exp4"].plant)
    hseed = int(CONFIG["robust_heldout_seed"])
    every = {**CONFIG["mpc_solve_every"], **(solve_every or {})}
    avail = solver_availability(solvers, acados_python)
    run = [s for s in solvers if avail[s]["available"]]
    for s in solvers:
        if not avail[s]["available"]:
            say(f"  mpc-robust {s}: not run: {avail[s]['detail']}")
    cfgs = {s: MPCConfig(**{"solve_every": every[s], **(mpc_opts or {}), "solver": s}) for s in run}
    rt = CONFIG["robust_train"]
    p4 = problems["exp4"]
    rprob = multiply_tasks(p4, spec, int(rt["k"]), seed=int(rt["seed"]) + seed)
    r = run_tshc(rprob, exp4_config, seed)
    say(f"  tshc exp4 robust-trained (k {rt['k']}) seed {seed}: {r.n_solved}/{rprob.n_tasks} in search")
    robust_trained: dict[str, dict[str, Any]] = {
        "exp4": {
            "k": int(rt["k"]),
            "train_seed": int(rt["seed"]) + seed,
            "search_solved": int(r.n_solved),
            "search_tasks": rprob.n_tasks,
            "search_wall_time_s": r.wall_time_s,
            "theta": r.theta,
            "problem": rprob,
        }
    }

    def rate(k: int, n: int) -> dict:
        return {"successes": k, "n": n, "rate": k / n if n else None, "wilson95": list(wilson(k, n))}

    out: dict[str, Any] = {
        "solvers": avail,
        "config": {s: c.to_dict() for s, c in cfgs.items()},
        "spec": spec.to_dict(),
        "heldout_per_task": heldout,
        "heldout_seed": hseed,
        "robust_trained": robust_trained,
        "problems": {},
    }
    for name, problem in problems.items():
        h = int(heldout[name])
        inst = sample(problem, spec, samples=h, seed=hseed)
        n = problem.n_tasks * h
        res: dict[str, Any] = {"n_tasks": problem.n_tasks, "instances": n, "tshc": {}, "mpc": {}}
        nets: dict[str, Any] = {"nominal-trained": thetas[name]}
        if name in robust_trained and robust_trained[name]["theta"] is not None:
            nets["robust-trained"] = robust_trained[name]["theta"]
        for label, th in nets.items():
            sec = evaluate_robust(problem, th, spec, samples=h, seed=hseed)
            res["tshc"][label] = rate(int(sec["total"]["successes"]), n)
        for s in run:
            ok = 0
            times: list[float] = []
            with BicycleMPC(problem.model, problem.vvc, problem.tasks[0].goal[3], cfgs[s], acados_python) as mpc:
                for row in inst:
                    for task in row:
                        q = run_task(mpc, task)
                        ok += int(q["solved"])
                        times += q["solve_times_s"]
            ts = problem.model.ts
            res["mpc"][s] = {
                **rate(ok, n),
                "solve_every": cfgs[s].solve_every,
                **_solve_stats(times, ts, ts * cfgs[s].solve_every),
            }
            say(f"  mpc-robust {name} {s}: {ok}/{n} held-out instances solved")
        for label, v in res["tshc"].items():
            say(f"  mpc-robust {name} tshc {label}: {v['successes']}/{n} held-out instances solved")
        out["problems"][name] = res
    return out


# ------------------------------------------------------------------------------------------------ cart-pole
def train_exp2_network(say, seed: int, tshc_overrides: dict) -> tuple[Any, np.ndarray, Any]:
    """The Experiment 2 study (b) network (TSHC, paper settings unless overridden): ``(problem, theta, result)``,
    theta zeros when the search found none."""
    from tshc.experiments import exp2
    from tshc.search.runner import run_tshc, tiny_problem

    problem = exp2.build_problem("b")
    config = exp2.build_config(**tshc_overrides)
    warm_up(tiny_problem(problem), "numba")
    res = run_tshc(problem, config, seed, evaluate=exp2.make_evaluate(problem))
    theta = res.theta if res.theta is not None else np.zeros(problem.n_params)
    say(f"  tshc exp2 (b) seed {seed}: {res.n_solved}/2 in search, {res.wall_time_s:.1f} s")
    return problem, theta, res


def cartpole_comparison(
    say, seed: int, n_perturb: int, rel: float, perturb_seed: int, tshc_overrides: dict, trained=None
):
    """Experiment 2 study (b) network (TSHC, paper settings; ``trained``: the output of
    :func:`train_exp2_network`, else trained here) and the swing-up + LQR controller on the two Experiment 2
    tasks, nominal and on :func:`mass_perturbations`."""
    from tshc.baselines.lqr import SwingUpLQR, lqr_gain, run_task
    from tshc.engine import evaluate
    from tshc.experiments import exp2

    problem, theta, res = trained or train_exp2_network(say, seed, tshc_overrides)
    nominal = problem.model
    models = [nominal, *mass_perturbations(nominal, n_perturb, rel, perturb_seed)]
    ctrl = SwingUpLQR(nominal)
    names = [exp2.STUDIES["b"][0][k] for k in range(problem.n_tasks)]
    lqr_ok = np.zeros((len(models), problem.n_tasks), dtype=bool)
    tshc_ok = np.zeros_like(lqr_ok)
    lqr_goal_step = np.full(lqr_ok.shape, -1)
    t_lqr = t_tshc = 0.0
    for i, m in enumerate(models):
        t0 = time.perf_counter()
        for k, task in enumerate(problem.tasks):
            r = run_task(ctrl, task, m)
            lqr_ok[i, k] = r["solved"]
            lqr_goal_step[i, k] = r["steps"] if r["solved"] else -1
        t1 = time.perf_counter()
        tshc_ok[i] = evaluate(dataclasses.replace(problem, model=m), theta[None], "numba").solved[0]
        t_tshc += time.perf_counter() - t1
        t_lqr += t1 - t0

    lq = cart_pole_rates(lqr_ok, names, n_perturb)
    ts = cart_pole_rates(tshc_ok, names, n_perturb)
    say(f"  cart-pole: LQR both {lq['both']['perturbed']}/{n_perturb}, TSHC both {ts['both']['perturbed']}/{n_perturb}")
    return {
        "n_perturb": n_perturb,
        "perturb_rel": rel,
        "perturb_seed": perturb_seed,
        "tasks": names,
        "lqr": {
            **lq,
            "gain_K": [float(v) for v in lqr_gain(nominal, ctrl.config)[0]],
            "config": ctrl.config.to_dict(),
            "nominal_goal_step": [int(v) for v in lqr_goal_step[0]],
            "sim_s": t_lqr,
        },
        "tshc": {
            **ts,
            "seed": seed,
            "search_wall_time_s": res.wall_time_s,
            "search_solved": int(res.n_solved),
            "sim_s": t_tshc,
        },
    }


# ------------------------------------------------------------------------------------------------ figure
def write_figure(path: Path, runs: list[dict], n_tasks: int) -> None:
    """Tasks solved by the anytime best against wall time, one line per method, objective and seed."""
    from tshc.plots.figures import new_axes

    fig, ax = new_axes(None, (8, 5))
    styles = {"tshc": "-", "cma-es": "--"}
    for r in runs:
        xs = [0.0] + [c["wall_time_s"] for c in r["curve"]]
        ys = [0] + [c["best_so_far"] for c in r["curve"]]
        ax.step(xs, ys, where="post", ls=styles[r["method"]], label=f"{r['method']} {r['objective']} seed {r['seed']}")
    ax.set_xlabel("wall time [s]")
    ax.set_ylabel(f"tasks solved by the best so far (of {n_tasks}, search precision)")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)


def cart_pole_rates(ok: np.ndarray, names: list[str], n_perturb: int) -> dict:
    """Per task name and for both tasks together: solved on the nominal model (row 0 of ``ok``) and on how many of
    the ``n_perturb`` perturbed models (the other rows), with its 95% Wilson interval."""
    d = {}
    for k, nm in enumerate(names):
        kk = int(ok[1:, k].sum())
        d[nm] = {"nominal": bool(ok[0, k]), "perturbed": kk, "wilson95": list(wilson(kk, n_perturb))}
    kb = int(ok[1:].all(axis=1).sum())
    d["both"] = {"nominal": bool(ok[0].all()), "perturbed": kb, "wilson95": list(wilson(kb, n_perturb))}
    return d


# ------------------------------------------------------------------------------------------------ reproduce
#: the comparisons :func:`reproduce` runs (``tshc reproduce compare --parts``)
PARTS = ("search", "mpc", "mpc-cartpole", "mpc-robust", "cartpole")
#: the default parts: every part but mpc-robust, which trains a robust network and takes about 45 min on 2 cores
DEFAULT_PARTS = ",".join(p for p in PARTS if p != "mpc-robust")
PARTS_HELP = (
    "Comma-separated comparisons: search (TSHC vs CMA-ES), mpc (MPC vs the C controller on the bicycle), "
    "mpc-cartpole (MPC vs the Experiment 2 network, nominal and perturbed), mpc-robust (MPC vs the nominal- and "
    "robust-trained networks on held-out perturbed bicycles; not in the default, about 45 min on 2 cores), "
    "cartpole (swing-up + LQR vs the Experiment 2 network)."
)
#: the MPC solvers of the mpc parts (``--mpc-solvers``)
MPC_SOLVERS = ("ipopt", "fatrop", "acados")
MPC_SOLVERS_HELP = (
    "Comma-separated MPC solvers of the mpc parts: ipopt, fatrop (both through CasADi), acados (SQP-RTI, its own "
    "Python: --acados-python). Default: all three, a solver that cannot run reported as such; a solver named "
    "here that cannot run stops the command before any work."
)

MPC_PERTURBED_HELP = (
    "Perturbed cart-poles (the first of the cartpole part's mass perturbations) the MPC of mpc-cartpole runs on "
    "(default 100; 0: the nominal model only)."
)

MPC_HELDOUT_HELP = (
    "Held-out perturbed instances per task (examples/robust_bicycle.toml's spec, seed 7) that mpc-robust runs "
    "every controller on (default 40 for the Experiment 4 task, 5 for each of the 19 grid tasks)."
)


def require_solvers(solvers: Sequence[str], acados_python: str | None = None) -> None:
    """RuntimeError with the reason (and install hint) when a solver of ``solvers`` cannot run."""
    bad = [v["detail"] for v in solver_availability(solvers, acados_python).values() if not v["available"]]
    if bad:
        raise RuntimeError("; ".join(bad))


def reproduce(
    out_dir: str | os.PathLike,
    seeds: Sequence[int] | None = None,
    parts: Sequence[str] = PARTS,
    quiet: bool = False,
    overwrite: bool = False,
    figures: bool = True,
    *,
    grid_step_deg: float | None = None,
    t_max: int | None = None,
    tshc_overrides: dict | None = None,
    exp4_overrides: dict | None = None,
    exp2_overrides: dict | None = None,
    mpc_opts: dict | None = None,
    cma_opts: dict | None = None,
    n_perturb: int | None = None,
    c_repeats: int | None = None,
    mpc_solvers: Sequence[str] | None = None,
    acados_python: str | None = None,
    mpc_solve_every: dict[str, int] | None = None,
    cart_pole_mpc_opts: dict | None = None,
    cart_pole_mpc_solve_every: dict[str, int] | None = None,
    mpc_n_perturb: int | None = None,
    mpc_heldout: int | None = None,
) -> dict:
    """Run the comparisons of ``parts`` (``search``: TSHC vs CMA-ES; ``mpc``: MPC vs the C controller on the
    bicycle; ``mpc-cartpole``: MPC vs the Experiment 2 network; ``cartpole``: swing-up + LQR vs the Experiment 2
    network) and write summary.json, curves.json and the figure.

    ``mpc_solvers``: the MPC solvers (default all of :data:`MPC_SOLVERS`, those that cannot run reported in the
    summary and skipped; named ones that cannot run raise RuntimeError before any work); ``acados_python``: the
    Python of the acados installation (default the environment variable ``TSHC_ACADOS_PYTHON``). The keyword
    overrides shrink the run for tests (a coarser grid, fewer restarts, fewer perturbed models); the defaults are
    :data:`CONFIG`. Checks the ``compare`` extra before any work (RuntimeError with the hint).
    """
    require_extra()
    bad = [p for p in parts if p not in PARTS]
    if bad or not parts:
        raise ValueError(f"parts: {list(parts)!r} must be a non-empty subset of {', '.join(PARTS)}")
    if mpc_solvers is not None:
        wrong = [v for v in mpc_solvers if v not in MPC_SOLVERS]
        if wrong or not mpc_solvers:
            raise ValueError(
                f"mpc_solvers: {list(mpc_solvers)!r} must be a non-empty subset of {', '.join(MPC_SOLVERS)}"
            )
        if any(p.startswith("mpc") for p in parts):
            require_solvers(mpc_solvers, acados_python)
    solvers = list(MPC_SOLVERS if mpc_solvers is None else mpc_solvers)
    seeds = list(CONFIG["seeds"] if seeds is None else seeds)
    if not seeds or any(not isinstance(s, int) or s < 0 for s in seeds):
        raise ValueError(f"seeds: {seeds!r} must be a non-empty list of integers >= 0")
    out = prepare_out(out_dir, overwrite, marker="summary.json")
    from tshc.experiments import exp3, exp4
    from tshc.files.controller_file import controller_dict, write_controller
    from tshc.search.runner import run_tshc

    say = announcer(quiet)

    t_start = time.perf_counter()
    tshc_overrides = dict(tshc_overrides or {})
    step = float(CONFIG["grid_step_deg"] if grid_step_deg is None else grid_step_deg)
    grid = exp3.build_problem(step_deg=step, t_max=t_max)
    compile_s = warm_up(exp3.build_problem(step_deg=90.0, t_max=2), "numba", exp3.CONFIG["ours"]["precision"])
    load = [round(v, 2) for v in os.getloadavg()]
    say(f"compare: {grid.n_tasks}-task grid, seeds {seeds}, parts {list(parts)}, load {load}")
    summary: dict[str, Any] = {
        "experiment": "compare",
        "seeds": seeds,
        "parts": list(parts),
        "grid_step_deg": step,
        "n_grid_tasks": grid.n_tasks,
        "compile_s": compile_s,
        "load_at_start": load,
        "tshc_overrides": tshc_overrides,
        "machine": machine_info(),
    }
    curves: dict[str, Any] = {}
    thetas: dict = {}
    if "search" in parts:
        sr = search_comparison(grid, seeds, say, tshc_overrides, cma_opts or {})
        thetas = sr["thetas"]
        if "search" in parts:
            summary["search"] = [{k: v for k, v in r.items() if k != "curve"} for r in sr["runs"]]
            curves["search"] = sr["runs"]
            if figures:
                try:
                    write_figure(out / "tasks_vs_time.png", sr["runs"], grid.n_tasks)
                    summary["figure"] = "tasks_vs_time.png"
                except ImportError:
                    summary["figure"] = None
    if "mpc" in parts or "mpc-robust" in parts:
        # the TSHC controllers the MPC is held against: the tasks-first grid network of the first seed, and
        # Experiment 4's network (its reproduce settings, float64 search)
        if ("tshc", "tasks", seeds[0]) not in thetas:  # without the search part: the one network the MPC needs
            t = _tshc_run(grid, seeds[0], "tasks", say, tshc_overrides)
            thetas[("tshc", "tasks", seeds[0])] = t["theta"]
            summary["tshc_grid_search_wall_time_s"] = t["wall_time_s"]
        theta_grid = thetas.get(("tshc", "tasks", seeds[0]))
        if theta_grid is None:
            theta_grid = np.zeros(grid.n_params)
        doc_grid = controller_dict(grid, theta_grid, training={"seed": seeds[0], "by": "reproduce compare"})
        write_controller(out / "tshc_grid_controller.json", doc_grid)
        p4 = exp4.build_problem(t_max=t_max or None)
        c4 = exp4.build_config(**(exp4_overrides or {}))
        r4 = run_tshc(p4, c4, seeds[0])
        say(f"  tshc exp4 seed {seeds[0]}: solved={r4.n_solved == 1}, {r4.wall_time_s:.1f} s")
        theta4 = r4.theta if r4.theta is not None else np.zeros(p4.n_params)
        doc4 = controller_dict(p4, theta4, training={"seed": seeds[0], "by": "reproduce compare"})
        write_controller(out / "tshc_exp4_controller.json", doc4)
    if "mpc" in parts:
        repeats = int(CONFIG["c_repeats"] if c_repeats is None else c_repeats)
        load_before = _load()
        mp = mpc_comparison(
            {"grid": grid, "exp4": p4},
            {"grid": doc_grid, "exp4": doc4},
            say,
            mpc_opts or CONFIG["mpc"],
            repeats,
            solvers,
            acados_python,
            mpc_solve_every,
        )
        mp["problems"]["exp4"]["tshc_search_wall_time_s"] = r4.wall_time_s
        mp["load_before"], mp["load_after"] = load_before, _load()
        summary["mpc"] = mp
    if "mpc-robust" in parts:
        load_before = _load()
        rb = mpc_robust_comparison(
            {"exp4": p4, "grid": grid},
            {"exp4": theta4, "grid": np.asarray(theta_grid, dtype=np.float64)},
            say,
            seeds[0],
            c4,
            dict(CONFIG["mpc_heldout"]) if mpc_heldout is None else {"exp4": mpc_heldout, "grid": mpc_heldout},
            solvers,
            acados_python,
            mpc_opts or CONFIG["mpc"],
            mpc_solve_every,
        )
        if rb["robust_trained"]["exp4"]["theta"] is not None:
            rdoc = controller_dict(
                rb["robust_trained"]["exp4"]["problem"],
                rb["robust_trained"]["exp4"]["theta"],
                training={"seed": seeds[0], "by": "reproduce compare", "robust_k": CONFIG["robust_train"]["k"]},
            )
            write_controller(out / "tshc_exp4_robust_controller.json", rdoc)
        for v in rb["robust_trained"].values():
            v.pop("problem", None)
            v.pop("theta", None)
        rb["load_before"], rb["load_after"] = load_before, _load()
        summary["mpc_robust"] = rb
    n_pert = int(CONFIG["n_perturb"] if n_perturb is None else n_perturb)
    trained = None
    if "mpc-cartpole" in parts or "cartpole" in parts:
        trained = train_exp2_network(say, int(CONFIG["cartpole_seed"]), dict(exp2_overrides or {}))
    if "mpc-cartpole" in parts:
        assert trained is not None
        load_before = _load()
        summary["mpc_cartpole"] = cart_pole_mpc_comparison(
            trained[0],
            trained[1],
            say,
            int(CONFIG["c_repeats"] if c_repeats is None else c_repeats),
            int(CONFIG["mpc_n_perturb"] if mpc_n_perturb is None else mpc_n_perturb),
            float(CONFIG["perturb_rel"]),
            int(CONFIG["perturb_seed"]),
            solvers,
            acados_python,
            cart_pole_mpc_opts or CONFIG["cart_pole_mpc"],
            cart_pole_mpc_solve_every,
        )
        summary["mpc_cartpole"]["load_before"] = load_before
        summary["mpc_cartpole"]["load_after"] = _load()
    if "cartpole" in parts:
        summary["cartpole"] = cartpole_comparison(
            say,
            int(CONFIG["cartpole_seed"]),
            n_pert,
            float(CONFIG["perturb_rel"]),
            int(CONFIG["perturb_seed"]),
            dict(exp2_overrides or {}),
            trained,
        )
    summary["total_s"] = time.perf_counter() - t_start
    summary["load_at_end"] = [round(v, 2) for v in os.getloadavg()]
    write_json(out / "curves.json", _jsonable(curves))
    write_json(out / "summary.json", _jsonable(summary))
    say(f"compare: done in {summary['total_s']:.0f} s; wrote {out}")
    return summary


def _jsonable(x: Any) -> Any:
    if isinstance(x, dict):
        return {str(k): _jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_jsonable(v) for v in x]
    if isinstance(x, (np.floating, float)):
        return finite_or_none(float(x))
    if isinstance(x, np.integer):
        return int(x)
    if isinstance(x, np.bool_):
        return bool(x)
    if isinstance(x, np.ndarray):
        return _jsonable(x.tolist())
    return x


__all__ = [
    "CONFIG",
    "mass_perturbations",
    "missing_extra",
    "reproduce",
    "require_extra",
    "time_c_controller",
    "wilson",
]


def _ms(v: float | None) -> str:
    return "-" if v is None else f"{1e3 * v:.2f} ms"


def _ns(v: float | None) -> str:
    return "-" if v is None else f"{1e9 * v:.0f} ns"


def _ratio(v: float | None) -> str:
    return "-" if v is None else f"{v:.1e}"


def _yes(v: bool | None) -> str:
    return "-" if v is None else ("yes" if v else "no")


def _cell(d: dict) -> str:
    lo, hi = d["wilson95"]
    return f"{d['perturbed']} [{lo:.3f}, {hi:.3f}]"


def _problem_label(name: str, n_tasks: int) -> str:
    """A problem of the bicycle MPC table as docs/benchmarks.md names it."""
    return {"grid": f"{n_tasks}-task grid", "exp4": "Experiment 4 (180 deg)"}.get(name, name)


def mpc_table(s: dict) -> list[str]:
    """The bicycle MPC table of a summary (``--parts mpc``), in the form docs/benchmarks.md gives it: one row per
    problem and solver, a solver that did not run with its reason."""
    mp = s.get("mpc")
    if not mp:
        return []
    head = (
        "| problem | solver | solves every | MPC solved | TSHC solved | path MPC / TSHC / lower bound (both solved) "
        "| MPC per solve median, p99 | within the control period (median, p99) | solves over it | "
        "C step median, p99 | ratio MPC / C (median, p99) |"
    )
    lines = [head, "|" + "---|" * 11]
    for name, pr in mp["problems"].items():
        c = pr["c"]
        label = _problem_label(name, len(pr["tasks"]))
        c_cell = f"{_ns(c.get('per_step_median_s'))}, {_ns(c.get('per_step_p99_s'))}"
        for solver, av in mp["solvers"].items():
            m = pr["solvers"].get(solver)
            if m is None:
                lines.append(f"| {label} | {solver} | not run: {av['detail']} | - | - | - | - | - | - | {c_cell} | - |")
                continue
            ts = m["control_period_s"]
            path = f"{m['mpc_path_both_m']:.2f} / {m['tshc_path_both_m']:.2f} / {m['lower_bound_both_m']:.2f} m"
            lines.append(
                f"| {label} | {solver} | {m['solve_every']} x {1e3 * ts:g} ms | {m['mpc_solved']}/{m['n_tasks']} | "
                f"{m['tshc_solved']}/{m['n_tasks']} | {path} | "
                f"{_ms(m['mpc_per_step_median_s'])}, {_ms(m['mpc_per_step_p99_s'])} | "
                f"{_yes(m['meets_control_period_median'])}, {_yes(m['meets_control_period_p99'])} | "
                f"{m['mpc_solves_over_control_period']}/{m['mpc_solves']} | {c_cell} | "
                f"{_ratio(m.get('ratio_median_mpc_over_c'))}, {_ratio(m.get('ratio_p99_mpc_over_c'))} |"
            )
    return lines


def mpc_cartpole_table(s: dict) -> list[str]:
    """The cart-pole MPC table of a summary (``--parts mpc-cartpole``), in the form docs/benchmarks.md gives it:
    one row per solver and one for the TSHC network, nominal and on the perturbed models (95% Wilson)."""
    cp = s.get("mpc_cartpole")
    if not cp:
        return []
    n = cp["n_perturb"]
    t0, t1 = cp["tasks"]
    head = (
        f"| controller | solves every | nominal {t0} / {t1} (steps) | per solve median, p99 | "
        f"within the control period (median, p99) | solves over it | perturbed ({n}): {t0} | {t1} | both |"
    )
    lines = [head, "|" + "---|" * 9]
    for solver, av in cp["solvers"].items():
        m = cp["mpc"].get(solver)
        if m is None:
            lines.append(f"| MPC {solver} | not run: {av['detail']} | - | - | - | - | - | - | - |")
            continue
        nom = " / ".join(f"{'yes' if r['solved'] else 'no'} ({r['steps']})" for r in m["nominal_tasks"])
        lines.append(
            f"| MPC {solver} | {m['solve_every']} x {1e3 * m['control_period_s']:g} ms | {nom} | "
            f"{_ms(m['mpc_per_step_median_s'])}, {_ms(m['mpc_per_step_p99_s'])} | "
            f"{_yes(m['meets_control_period_median'])}, {_yes(m['meets_control_period_p99'])} | "
            f"{m['mpc_solves_over_control_period']}/{m['mpc_solves']} | {_cell(m[t0])} | {_cell(m[t1])} | "
            f"{_cell(m['both'])} |"
        )
    t, c = cp["tshc"], cp["c"]
    nom = " / ".join("yes" if t[k]["nominal"] else "no" for k in (t0, t1))
    lines.append(
        f"| TSHC network (C `tshc_step`) | every step | {nom} | {_ns(c.get('per_step_median_s'))}, "
        f"{_ns(c.get('per_step_p99_s'))} | - | - | {_cell(t[t0])} | {_cell(t[t1])} | {_cell(t['both'])} |"
    )
    return lines


def mpc_robust_table(s: dict) -> list[str]:
    """The held-out perturbed bicycle table of a summary (``--parts mpc-robust``), in the form docs/benchmarks.md
    gives it: per problem the TSHC networks and the MPC of each solver on the same instances (95% Wilson)."""
    rb = s.get("mpc_robust")
    if not rb:
        return []
    lines = [
        "| problem | instances | controller | solves every | held-out solved | rate [95% Wilson] | "
        "per solve median, p99 |",
        "|" + "---|" * 7,
    ]
    for name, pr in rb["problems"].items():
        label = _problem_label(name, pr["n_tasks"])
        n = pr["instances"]

        def cell(d: dict) -> str:
            lo, hi = d["wilson95"]
            return f"{d['successes']}/{d['n']} | {d['rate']:.3f} [{lo:.3f}, {hi:.3f}]"

        for net, d in pr["tshc"].items():
            lines.append(f"| {label} | {n} | TSHC {net} | every step | {cell(d)} | - |")
        for solver, av in rb["solvers"].items():
            m = pr["mpc"].get(solver)
            if m is None:
                lines.append(f"| {label} | {n} | MPC {solver} | not run: {av['detail']} | - | - | - |")
                continue
            lines.append(
                f"| {label} | {n} | MPC {solver} | {m['solve_every']} x {1e3 * m['control_period_s']:g} ms | "
                f"{cell(m)} | {_ms(m['mpc_per_step_median_s'])}, {_ms(m['mpc_per_step_p99_s'])} |"
            )
    return lines


def summary_lines(s: dict) -> list[str]:
    """What ``tshc reproduce compare`` prints of a summary: one line per search run, the MPC tables and the
    swing-up + LQR comparison."""
    lines = [
        f"{r['method']:7s} {r['objective']:6s} seed {r['seed']}: {r['float64']['tasks_solved']}/"
        f"{s['n_grid_tasks']} tasks (float64), {r['wall_time_s']:.1f} s, {r['evaluations']} candidates"
        for r in s.get("search", [])
    ]
    tables = (("mpc", mpc_table(s)), ("mpc_cartpole", mpc_cartpole_table(s)), ("mpc_robust", mpc_robust_table(s)))
    for part, table in tables:
        if table:
            lo, hi = s[part]["load_before"], s[part]["load_after"]
            lines += table
            lines.append(f"(load average before {lo}, after {hi})")
    cp = s.get("cartpole")
    if cp:
        n = cp["n_perturb"]
        lines.append(
            f"cart-pole (both tasks, {n} perturbed models): swing-up+LQR {cp['lqr']['both']['perturbed']}/{n}, "
            f"TSHC {cp['tshc']['both']['perturbed']}/{n}"
        )
    return lines
