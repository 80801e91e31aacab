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
import os
from typing import Any

import numpy as np

from tshc.experiments.settings import bicycle_paper_settings, experiment_settings
from tshc.files.controller_file import controller_dict, verify, write_controller
from tshc.files.runfiles import (
    announcer,
    finite_or_none,
    jsonl_log,
    machine_info,
    path_m,
    prepare_out,
    restart_record,
    warm_up,
    write_json,
)
from tshc.plants.bicycle import BicycleParams
from tshc.problem import Problem
from tshc.problem.constraints import VVC
from tshc.problem.features import Features
from tshc.problem.networks import MLP
from tshc.problem.tasks import DEG, KMH, Task, TaskSet, bicycle_tolerance
from tshc.search.algorithm import SigmaRule, TSHCConfig
from tshc.search.runner import RunCheckpoint, run_tshc


def _config() -> dict[str, dict[str, Any]]:
    """The settings of ``exp4.toml`` (the one place they live), split into the paper's and ours."""
    raw = experiment_settings("exp4")
    task, tshc = raw["tasks"]["task"][0], raw["tshc"]
    gx, gy, gpsi, gv = task["goal"]
    return {
        "paper": {
            "start": list(task["start"]),
            "goal_deg_kmh": [gx, gy, gpsi / DEG, gv / KMH],  # x [m], y [m], psi [deg], v [km/h]
            **bicycle_paper_settings(raw),
        },
        "ours": {"n": tshc["n"], "t_max": raw["tasks"]["t_max"], "scale": list(raw["features"]["scale"])},
    }


CONFIG: dict[str, dict[str, Any]] = _config()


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
    resume: bool = False,
) -> dict:
    """Run Experiment 4 with ``seed`` and write controller.json, log.jsonl and summary.json to ``out_dir``.

    Refuses (FileExistsError) when ``out_dir`` already holds a controller.json, unless ``overwrite``. The run is
    checkpointed after every iteration (checkpoint.json); ``resume`` continues an interrupted one bit for bit.
    ``n``, ``t_max`` and ``scale`` default to ``CONFIG["ours"]``; ``n_restarts`` / ``n_iter`` to the paper's
    values (override only for quick tests). Returns the summary dict.
    """
    out = prepare_out(out_dir, overwrite, resume=resume)
    ctrl_path, log_path, sum_path = out / "controller.json", out / "log.jsonl", out / "summary.json"

    problem = build_problem(t_max=t_max, scale=scale)
    assert problem.features.scale is not None  # resolved by Problem
    config = build_config(n=n, n_restarts=n_restarts, n_iter=n_iter)
    fingerprint = {
        "experiment": "exp4",
        "seed": int(seed),
        "tshc": config.to_dict(),
        "t_max": problem.tasks.t_max,
        "scale": list(problem.features.scale),
        "backend": backend,
        "precision": precision,
    }
    checkpoint = RunCheckpoint(out / "checkpoint.json", fingerprint)
    resumed = checkpoint.load() if resume else None
    compile_s = _warm_up(problem, backend, precision)

    say = announcer(quiet)

    say(
        f"exp4: seed {seed}, n {config.n}, t_max {problem.tasks.t_max}, "
        f"scale {list(problem.features.scale)}, {config.n_restarts} restarts x <= {config.n_iter} iterations "
        f"(kernel compiled in {compile_s:.1f} s)"
    )
    with jsonl_log(log_path, resumed.history if resumed else ()) as log:

        def callback(row: dict) -> None:
            log(row)
            if not quiet and row["n_tasks_star"] == problem.n_tasks:
                say(
                    f"  restart {row['restart']}: solved at iteration {row['iteration']} "
                    f"(path {row['best_path_m']:.2f} m, {row['wall_time_s']:.1f} s)"
                )

        result = run_tshc(
            problem,
            config,
            seed,
            backend=backend,
            precision=precision,
            callback=callback,
            checkpoint=checkpoint,
            resumed=resumed,
        )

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
        "restarts": [restart_record(r) for r in result.restarts_solved],
        "rollout_steps": int(result.rollout_steps),
        "rollout_steps_per_s": result.rollout_steps / result.wall_time_s if result.wall_time_s > 0 else None,
        "n_solved": int(result.n_solved),
        "path_m": finite_or_none(path_m(result.path)),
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
        f"path {task_result['path_m']:.2f} m; verify {'ok' if not failures else 'FAILED'}; wrote {out}"
    )
    return summary
