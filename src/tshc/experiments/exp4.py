"""Experiment 4 (paper Sect. IV-C): encode ONE task, a 180 deg turn on the spot, in an MLP-[5,8,2].

Task ``(0, 0, 0, 0) -> (0, 0, 180 deg, 0)`` with eps_d = 0.25 m, eps_psi = 1 deg, eps_v = 5 km/h, ts = 0.01 s,
constant-margin VVC of 5 km/h, features ``goal_delta_steer``; TSHC with 10 restarts of at most 20 iterations,
sigma ~ U[10, 1000] drawn per iteration and the early break (each restart stops at its first solution; all
10 restarts always run). The paper reports 10.6 s of total learning time on a GPU.

:func:`reproduce` writes ``controller.json`` (semantics §8), ``log.jsonl`` (one line per iteration) and
``summary.json`` into an output directory.
"""

from __future__ import annotations

import copy
import math
import os
from typing import Any

import numpy as np

from tshc.algorithm import SigmaRule, TSHCConfig
from tshc.constraints import VVC
from tshc.controller_file import controller_dict, verify, write_controller
from tshc.experiments._common import finite_or_none, jsonl_log, machine_info, prepare_out, warm_up, write_json
from tshc.features import Features
from tshc.models.bicycle import BicycleParams
from tshc.networks import MLP
from tshc.problem import Problem
from tshc.runner import run_tshc
from tshc.tasks import DEG, KMH, Task, TaskSet, bicycle_tolerance

CONFIG: dict[str, dict[str, Any]] = {
    # ---- fixed by the paper (Sect. IV-C, Experiments 3 and 4) ------------------------------------------
    "paper": {
        "start": [0.0, 0.0, 0.0, 0.0],
        "goal_deg_kmh": [0.0, 0.0, 180.0, 0.0],  # x [m], y [m], psi [deg], v [km/h]
        "eps_d_m": 0.25,
        "eps_psi_deg": 1.0,
        "eps_v_kmh": 5.0,
        "ts_s": 0.01,
        "vvc": {"kind": "constant_margin", "margin_kmh": 5.0},
        "layers": [5, 8, 2],
        "features": "goal_delta_steer",
        "n_restarts": 10,
        "n_iter": 20,
        "sigma": {"mode": "random", "lo": 10.0, "hi": 1000.0, "per": "iteration"},
        "early_break": True,
    },
    # ---- our choices (the paper does not give them) -------------------------------------------------------
    # n and t_max set the cost: at most n_restarts * n_iter * n * t_max rollout steps. The turn needs at least
    # R_min * pi = 15.7 m of path (Reeds-Shepp) at |v| <= 5 km/h, i.e. >= 1131 steps; learnt three-point turns
    # are longer. t_max and n were picked by the short tuning runs recorded below so that every one of seeds
    # 0-4 is solved by at least one restart with a median wall time <= 30 s on a 2-core CPU (numba backend).
    # Scales: sx = sy normalise the position error, spsi = pi maps the heading error to [-1, 1], sv = the VVC
    # margin maps the speed error to [-1, 1].
    # Tuning (seed: restarts solved out of 10): n 500, t_max 3000, sx = sy = 1: s0 4, s1 5, s2 4, s3 2, s4 3;
    # t_max 2500: s0 2, s1 5; n 300, t_max 4000: s0 3, s1 4; sx = sy = 5: s0 0, s1 1; sx = sy = 0.5: s0 5,
    # s1 1, s2 2. Unsolved candidates all tie at J = -t_max, so the search is close to random search: cost per
    # solution ~ t_max / p, and the worst case (nothing solved) is 10 * 20 * n * t_max = 3e8 steps.
    "ours": {
        "n": 500,
        "t_max": 3000,
        "scale": [1.0, 1.0, math.pi, 5.0 * KMH],  # sx [m], sy [m], spsi [rad], sv [m/s]
    },
}


def build_problem(t_max: int | None = None, scale: tuple[float, ...] | list[float] | None = None) -> Problem:
    """The Experiment 4 problem, with the paper's settings and our (overridable) ``t_max`` and scales."""
    pp, ours = CONFIG["paper"], CONFIG["ours"]
    t_max = int(ours["t_max"] if t_max is None else t_max)
    scale = tuple(float(s) for s in (ours["scale"] if scale is None else scale))
    gx, gy, gpsi, gv = pp["goal_deg_kmh"]
    task = Task(
        start=tuple(pp["start"]),
        goal=(gx, gy, gpsi * DEG, gv * KMH),
        tolerance=bicycle_tolerance(pp["eps_d_m"], pp["eps_psi_deg"], pp["eps_v_kmh"]),
        t_max=t_max,
    )
    return Problem(
        tasks=TaskSet([task]),
        network=MLP(tuple(pp["layers"])),
        features=Features(name=pp["features"], scale=scale),
        model=BicycleParams(ts=pp["ts_s"]),
        vvc=VVC(pp["vvc"]["kind"], margin=pp["vvc"]["margin_kmh"] * KMH),
    )


def build_config(n: int | None = None, n_restarts: int | None = None, n_iter: int | None = None) -> TSHCConfig:
    """The TSHC settings of Experiment 4 (``n`` ours; ``n_restarts`` / ``n_iter`` overridable for tests)."""
    pp = CONFIG["paper"]
    s = pp["sigma"]
    return TSHCConfig(
        n_restarts=int(pp["n_restarts"] if n_restarts is None else n_restarts),
        n_iter=int(pp["n_iter"] if n_iter is None else n_iter),
        n=int(CONFIG["ours"]["n"] if n is None else n),
        sigma=SigmaRule(mode=s["mode"], lo=s["lo"], hi=s["hi"], per=s["per"]),
        early_break=bool(pp["early_break"]),
    )


def _warm_up(problem: Problem, backend: str, precision: str = "float64") -> float:
    """Compile the rollout kernel outside the timed run (one candidate, 2 steps); returns seconds spent."""
    return warm_up(build_problem(t_max=2, scale=problem.features.scale), backend, precision)


def reproduce(
    out_dir: str | os.PathLike,
    seed: int = 0,
    n: int | None = None,
    quiet: bool = False,
    overwrite: bool = False,
    *,
    n_restarts: int | None = None,
    n_iter: int | None = None,
    t_max: int | None = None,
    scale: tuple[float, ...] | list[float] | None = None,
    backend: str = "numba",
    precision: str = "float64",
) -> dict:
    """Run Experiment 4 with ``seed`` and write controller.json, log.jsonl and summary.json to ``out_dir``.

    Refuses (FileExistsError) when ``out_dir`` already holds a controller.json, unless ``overwrite``.
    ``n``, ``t_max`` and ``scale`` default to ``CONFIG["ours"]``; ``n_restarts`` / ``n_iter`` to the paper's
    values (override only for quick tests). Returns the summary dict.
    """
    out = prepare_out(out_dir, overwrite)
    ctrl_path, log_path, sum_path = out / "controller.json", out / "log.jsonl", out / "summary.json"

    problem = build_problem(t_max=t_max, scale=scale)
    assert problem.features.scale is not None  # resolved by Problem
    config = build_config(n=n, n_restarts=n_restarts, n_iter=n_iter)
    compile_s = _warm_up(problem, backend, precision)

    def say(msg: str) -> None:
        if not quiet:
            print(msg, flush=True)

    say(
        f"exp4: seed {seed}, n {config.n}, t_max {problem.tasks.t_max}, "
        f"scale {list(problem.features.scale)}, {config.n_restarts} restarts x <= {config.n_iter} iterations "
        f"(kernel compiled in {compile_s:.1f} s)"
    )
    # an existing log.jsonl is only replaced by a complete new one
    with jsonl_log(log_path) as log:

        def callback(row: dict) -> None:
            log(row)
            if not quiet and row["n_tasks_star"] == problem.n_tasks:
                say(
                    f"  restart {row['restart']}: solved at iteration {row['iteration']} "
                    f"(P = {row['best_path']:.2f} m, {row['wall_time_s']:.1f} s)"
                )

        result = run_tshc(problem, config, seed, backend=backend, precision=precision, callback=callback)

    theta = result.theta if result.theta is not None else np.zeros(problem.n_params)
    config_doc = {
        "paper": copy.deepcopy(CONFIG["paper"]),
        "ours": {"n": config.n, "t_max": problem.tasks.t_max, "scale": list(problem.features.scale)},
        "tshc": config.to_dict(),
        "backend": backend,
        "precision": precision,
    }
    training = {
        "seed": int(seed),
        "config": config_doc,
        "wall_time_s": result.wall_time_s,
        "history": "log.jsonl",
    }
    doc = controller_dict(problem, theta, training=training, backend=backend)
    write_controller(ctrl_path, doc)
    failures = verify(doc, backend=backend)
    task_result = dict(doc["tasks"][0]["result"])

    n_solved_restarts = sum(1 for r in result.restarts_solved if r["solved"])
    summary = {
        "experiment": "exp4",
        "seed": int(seed),
        "n": config.n,
        "t_max": problem.tasks.t_max,
        "scale": list(problem.features.scale),
        "n_restarts": config.n_restarts,
        "n_iter": config.n_iter,
        "iterations": len(result.history),
        "wall_time_s": result.wall_time_s,
        "compile_s": compile_s,
        "restarts_solved": n_solved_restarts,
        "restarts": [
            {
                "restart": r["restart"],
                "solved": bool(r["solved"]),
                "best_path": finite_or_none(r["best_path"]),
            }
            for r in result.restarts_solved
        ],
        "rollout_steps": int(result.rollout_steps),
        "rollout_steps_per_s": result.rollout_steps / result.wall_time_s if result.wall_time_s > 0 else None,
        "n_solved": int(result.n_solved),
        "path": finite_or_none(result.path),
        "task_result": task_result,
        "verify_ok": not failures,
        "verify_failures": failures,
        "backend": backend,
        "precision": precision,
        "machine": machine_info(),
    }
    write_json(sum_path, summary)
    say(
        f"exp4: {n_solved_restarts}/{config.n_restarts} restarts solved in {result.wall_time_s:.1f} s "
        f"({summary['rollout_steps_per_s'] or 0:.3g} rollout-steps/s); "
        f"theta*: solved={task_result['solved']} steps={task_result['steps']} "
        f"path={task_result['path_length']:.2f} m; verify {'ok' if not failures else 'FAILED'}; wrote {out}"
    )
    return summary
