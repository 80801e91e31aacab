"""Nominal-trained against robust-trained controllers under the same held-out perturbations.

    python benchmarks/bench_robust.py --out DIR [--study exp4,grid19] [--k 3] [--seeds 0,1] [--heldout 200]
    python benchmarks/bench_robust.py --out DIR --heldout 200 --by-delay DIR/exp4-*.json

Robust training multiplies the task set by K instances drawn from ``examples/robust_bicycle.toml`` (training
seed 1000 + seed; tshc.robust.multiply_tasks, nominal tasks kept), so Algorithm 1 certifies the nominal tasks and
those instances; the held-out evaluation draws ``--heldout`` other instances per task from the same spec (seed
7) and re-simulates both controllers on exactly the same instances (tshc.robust.evaluate_robust, float64).

Studies: ``exp4``: Experiment 4's task and TSHC settings (float64 search); ``grid19``: Experiment 3's problem on
the 10 deg grid (19 tasks), ``selection="tasks"``, with ``--grid-n`` candidates, ``--grid-restarts`` restarts
of 20 iterations (float64 search). Each controller file is verified (its instances included). Writes DIR/robust.json and
DIR/<study>-<kind>-s<seed>.json (controller files), prints a markdown table.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import sys
import time
from pathlib import Path

import numpy as np

from tshc.experiments import exp3, exp4
from tshc.files.controller_file import controller_dict, verify, write_controller
from tshc.robust import evaluate_robust, load_spec, multiply_tasks
from tshc.search.runner import run_tshc, tiny_problem

SPEC = Path(__file__).resolve().parents[1] / "examples" / "robust_bicycle.toml"


def setups(args) -> dict:
    out = {}
    if "exp4" in args.study:
        out["exp4"] = (exp4.build_problem(), exp4.build_config())
    if "grid19" in args.study:
        out["grid19"] = (
            exp3.build_problem(step_deg=10.0),
            exp3.build_config(n=args.grid_n, n_restarts=args.grid_restarts, selection="tasks"),
        )
    return out


def by_delay(files: list[Path], heldout: int) -> None:
    """Held-out success of each controller file split by the instances' actuator delay (the same instances)."""
    from tshc.files.controller_file import problem_from_dict, read_controller
    from tshc.robust import sample, wilson

    for f in files:
        doc = read_controller(f)
        problem, theta = problem_from_dict(doc)
        base = dataclasses.replace(problem, tasks=[t for t in problem.tasks if t.perturbation is None])
        spec = load_spec(SPEC, base.plant)
        sec = evaluate_robust(base, theta, spec, samples=heldout, seed=7)
        inst = sample(base, spec, samples=heldout, seed=7)
        delays = np.array([[t.perturbation.delay for t in row] for row in inst])
        solved = sec["_raw"]["solved"]
        cells = []
        for d in range(4):
            m = delays == d
            s, n = int(solved[m].sum()), int(m.sum())
            lo, hi = wilson(s, n) if n else (float("nan"), float("nan"))
            cells.append(f"delay {d}: {s}/{n} ({lo:.3f}-{hi:.3f})")
        print(f"{f.name}: " + "; ".join(cells))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--out", required=True, type=Path)
    ap.add_argument("--study", default="exp4,grid19")
    ap.add_argument("--k", type=int, default=3, help="perturbed instances per task in robust training")
    ap.add_argument("--seeds", default="0,1")
    ap.add_argument("--heldout", type=int, default=200, help="held-out instances per task")
    ap.add_argument("--grid-n", type=int, default=200)
    ap.add_argument("--grid-restarts", type=int, default=3)
    ap.add_argument("--by-delay", nargs="+", type=Path, help="only: split the held-out success of these files by delay")
    args = ap.parse_args()
    if args.by_delay:
        by_delay(args.by_delay, args.heldout)
        return
    args.study = args.study.split(",")
    args.out.mkdir(parents=True, exist_ok=True)
    seeds = [int(s) for s in args.seeds.split(",")]
    rows = []
    for name, (problem, config) in setups(args).items():
        spec = load_spec(SPEC, problem.plant)
        for seed in seeds:
            robust_p = multiply_tasks(problem, spec, k=args.k, seed=1000 + seed)
            for kind, prob in (("nominal", problem), ("robust", robust_p)):
                run_tshc(tiny_problem(prob), config, seed=0)  # compile outside the timed run
                load = os.getloadavg()[0]
                res = run_tshc(prob, config, seed=seed)
                doc = controller_dict(prob, res.theta, training={"seed": seed, "k": args.k if kind == "robust" else 0})
                path = write_controller(args.out / f"{name}-{kind}-s{seed}.json", doc)
                t0 = time.perf_counter()
                issues = verify(doc)
                verify_s = time.perf_counter() - t0
                pairs = list(zip(prob.tasks, doc["tasks"], strict=True))
                nom = [t for t, _ in pairs if t.perturbation is None]
                nom_res = [td["result"] for t, td in pairs if t.perturbation is None]
                held = evaluate_robust(problem, res.theta, spec, samples=args.heldout, seed=7)
                raw = held.pop("_raw")
                solved_paths = -raw["path"][raw["solved"]]
                row = {
                    "study": name,
                    "kind": kind,
                    "seed": seed,
                    "k": args.k if kind == "robust" else 0,
                    "train_tasks": prob.n_tasks,
                    "train_solved": int(res.n_solved),
                    "train_wall_s": res.wall_time_s,
                    "rollout_steps": res.rollout_steps,
                    "load_avg_1min": load,
                    "verify_ok": issues == [],
                    "verify_s": verify_s,
                    "nominal_tasks_solved": int(sum(r["solved"] for r in nom_res)),
                    "nominal_tasks": len(nom),
                    "nominal_path_mean_m": float(np.mean([-r["path_length"] for r in nom_res if r["solved"]]))
                    if any(r["solved"] for r in nom_res)
                    else None,
                    "heldout": held["total"],
                    "heldout_path_mean_m": float(solved_paths.mean()) if solved_paths.size else None,
                    "heldout_wall_s": held["wall_time_s"],
                    "file": str(path),
                }
                rows.append(row)
                print(json.dumps(row), flush=True)
                (args.out / "robust.json").write_text(json.dumps({"argv": sys.argv, "rows": rows}, indent=1))
    print()
    print(
        "| study | trained on | seed | tasks solved in training | training wall [s] | nominal tasks solved | "
        "mean path, nominal [m] | held-out success (95% Wilson) | mean path, held-out solved [m] |"
    )
    print("|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        h = r["heldout"]
        on = "nominal" if r["kind"] == "nominal" else f"nominal + {r['k']} instances/task"
        npath = "-" if r["nominal_path_mean_m"] is None else f"{r['nominal_path_mean_m']:.1f}"
        hpath = "-" if r["heldout_path_mean_m"] is None else f"{r['heldout_path_mean_m']:.1f}"
        print(
            f"| {r['study']} | {on} | {r['seed']} | {r['train_solved']}/{r['train_tasks']} | {r['train_wall_s']:.1f} | "
            f"{r['nominal_tasks_solved']}/{r['nominal_tasks']} | {npath} | {h['successes']}/{h['rollouts']} = "
            f"{h['rate']:.3f} ({h['wilson95'][0]:.3f}-{h['wilson95'][1]:.3f}) | {hpath} |"
        )


if __name__ == "__main__":
    main()
