"""TSHC on a user plant: the planar quadrotor of examples/plants/quadrotor2d.py, hover-to-hover transitions.

    python benchmarks/bench_quadrotor.py [--goals 16] [--seeds 0] [--restarts R] [--iters I] [--n N]
                                         [--threads T] [--json FILE]

Tasks: from hover at (x, z) = (0, 3) m to hover at one of ``--goals`` points on the circle of 2 m around it
(``--goals 4``: every fourth of the 16, right, up, left, down), stopping within 0.1 m, 5 deg, 0.2 m/s and 0.5 rad/s.
Problem and budget are read from examples/quadrotor2d.toml (tasks, network MLP [6, 2], features, rich reward,
[tshc]: 10 restarts x 200 iterations x n = 300, sigma ~ U[0.01, 1] per iteration, elitism, early break). Per seed it
prints the tasks theta* solves (float64 numba, and re-checked with the plain-Python reference), the training wall
time, the time to the first full solution, the kernel compile (or cache load) time measured before training, and
the rollout steps per second.

Why this budget: with the sparse reward (-1 per step) TSHC also solves all 16, but its controllers have large
weights and chatter, and some of their solved tasks hinge on the last bits of the arithmetic (the plain-Python
reference, about 1 ulp away in sin/tanh, then misses a goal); the rich reward with small sigma gives small,
smooth controllers that both backends agree on.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
CONFIG = REPO / "examples" / "quadrotor2d.toml"
PLANT_REF = str(REPO / "examples" / "plants" / "quadrotor2d.py") + ":PLANT"


def build(goals: int = 16):
    """The problem and TSHC config of examples/quadrotor2d.toml, keeping ``goals`` of its 16 tasks (every
    ``16 / goals``-th). Read here with tomllib, so the benchmark runs exactly what the TOML describes."""
    import tomllib

    from tshc.plants import load_plant_ref
    from tshc.problem import Problem
    from tshc.problem.constraints import VVC
    from tshc.problem.features import Features
    from tshc.problem.networks import MLP
    from tshc.problem.tasks import Task
    from tshc.search.algorithm import TSHCConfig

    doc = tomllib.loads(CONFIG.read_text(encoding="utf-8"))
    plant = load_plant_ref(PLANT_REF)
    rows, tl = doc["tasks"]["task"], doc["tasks"]
    if goals < 1 or len(rows) % goals:
        raise SystemExit(f"--goals: {goals} must divide {len(rows)}")
    tasks = [
        Task(start=r["start"], goal=r["goal"], tolerance=doc["tolerance"], t_max=tl["t_max"], t_goal=tl["t_goal"])
        for r in rows[:: len(rows) // goals]
    ]
    problem = Problem(
        tasks=tasks,
        network=MLP(tuple(doc["network"]["layers"])),
        features=Features(doc["features"]["name"], tuple(doc["features"]["scale"])),
        model=plant.params(**doc["model"]["params"]),
        model_name=doc["model"]["name"],
        vvc=VVC("none"),
        reward=doc["reward"],
    )
    return problem, TSHCConfig.from_dict(doc["tshc"])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--goals", type=int, default=16)
    ap.add_argument("--seeds", default="0", help="comma-separated seeds")
    ap.add_argument("--restarts", type=int, default=None, help="override [tshc] n_restarts")
    ap.add_argument("--iters", type=int, default=None, help="override [tshc] n_iter")
    ap.add_argument("--n", type=int, default=None, help="override [tshc] n")
    ap.add_argument("--threads", type=int, default=None, help="numba threads (default: numba's)")
    ap.add_argument("--json", type=Path, default=None, help="also write the rows to this file")
    a = ap.parse_args()
    if a.threads is not None:
        os.environ["NUMBA_NUM_THREADS"] = str(a.threads)

    import numba
    import numpy as np

    from tshc.engine import evaluate
    from tshc.search.runner import run_tshc, tiny_problem

    problem, cfg = build(a.goals)
    over = {"n_restarts": a.restarts, "n_iter": a.iters, "n": a.n}
    cfg = dataclasses.replace(cfg, **{k: v for k, v in over.items() if v is not None})
    t0 = time.perf_counter()
    tiny = tiny_problem(problem)
    evaluate(tiny, np.zeros((1, tiny.n_params)), "numba")  # compile (or load the cached kernel) outside the timing
    compile_s = time.perf_counter() - t0
    print(
        f"quadrotor2d: {problem.n_tasks} tasks, MLP {list(problem.network.layers)}, {problem.n_params} parameters, "
        f"budget {cfg.n_restarts} restarts x {cfg.n_iter} iterations x n = {cfg.n}, sigma {cfg.sigma.mode} "
        f"U[{cfg.sigma.lo}, {cfg.sigma.hi}] per {cfg.sigma.per}, {problem.reward} reward, elitism {cfg.elitism}, "
        f"early break {cfg.early_break}, "
        f"{numba.get_num_threads()} numba threads; kernel compile/load {compile_s:.1f} s",
        flush=True,
    )
    rows = []
    for seed in (int(s) for s in a.seeds.split(",")):
        res = run_tshc(problem, cfg, seed)
        first = next((h for h in res.history if h["n_tasks_star"] == problem.n_tasks), None)
        solved = py_solved = 0
        if res.theta is not None:
            solved = int(evaluate(problem, res.theta[None], "numba").n_solved[0])
            py_solved = int(evaluate(problem, res.theta[None], "python").n_solved[0])
        row = {
            "seed": seed,
            "tasks": problem.n_tasks,
            "solved": solved,
            "solved_python_reference": py_solved,
            "wall_s": round(res.wall_time_s, 2),
            "first_full_s": None if first is None else round(first["wall_time_s"], 2),
            "first_full_at": None if first is None else [first["restart"], first["iteration"]],
            "iterations": len(res.history),
            "compile_s": round(compile_s, 2),
            "rollout_steps": res.rollout_steps,
            "steps_per_s": round(res.rollout_steps / res.wall_time_s),
        }
        rows.append(row)
        print(
            f"seed {seed}: solved {solved}/{problem.n_tasks} (python reference {py_solved}), "
            f"wall {res.wall_time_s:.1f} s, first full solution {row['first_full_s']} s "
            f"at (restart, iteration) {row['first_full_at']}, "
            f"{len(res.history)} iterations, {res.rollout_steps / 1e6:.0f} M rollout steps, "
            f"{row['steps_per_s'] / 1e6:.2f} M steps/s",
            flush=True,
        )
    if a.json is not None:
        a.json.write_text(json.dumps({"threads": numba.get_num_threads(), "rows": rows}, indent=1) + "\n")


if __name__ == "__main__":
    sys.exit(main())
