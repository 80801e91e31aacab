"""Experiment 6 (ours): one tiny network per parking scenario, certified per start pose (tshc.parking).

For each scenario (parallel parking with a 1.0 m margin, reverse bay parking with 0.9 m extra width, the default
car) TSHC searches one MLP for every start pose of the aisle grid, under a wall-time budget per scenario, with the
variant ``selection = "tasks"`` (partial solutions ranked by tasks solved first). The best theta is certified
(controller.json, float64 re-simulation, collisions and clearance re-checked by ``verify``) and measured per task:
solved, direction changes (sign changes of the commanded speed), minimum clearance, driven path length, and the
Reeds-Shepp length from the same start (a lower bound that ignores obstacles, from PyPI ``rsplan``, extra
``tshc[parking]``). Figures draw the footprint along each solved path (all paths when none is solved), the parked
cars and walls.
"""

from __future__ import annotations

import math
import os
import time
from pathlib import Path
from typing import Any

import numpy as np

from tshc import parking
from tshc.algorithm import SigmaRule, TSHCConfig
from tshc.constraints import VVC
from tshc.controller_file import controller_dict, verify, write_controller
from tshc.engine import trajectories
from tshc.features import Features
from tshc.networks import MLP
from tshc.problem import Problem
from tshc.runfiles import announcer, jsonl_log, machine_info, prepare_out, write_json
from tshc.runner import run_tshc

#: scenario -> its size parameter (parallel: slot margin, bay: extra width; m)
SCENARIOS = {"parallel": 1.0, "bay": 0.9}
LAYERS = (5, 16, 2)
VVC_RADIUS = 3.0  # spatial VVC: the speed window shrinks to the goal speed within 3 m of the goal


def _pose(z: tuple[float, ...]) -> tuple[float, float, float]:
    return (z[0], z[1], z[2])


def reeds_shepp_length(start: tuple[float, float, float], goal: tuple[float, float, float], r_min: float) -> float:
    """Shortest Reeds-Shepp path length (m) between two poses for turning radius ``r_min`` (``rsplan``)."""
    try:
        from rsplan import planner
    except ImportError as e:  # pragma: no cover - the extra is installed where the experiment runs
        raise RuntimeError("exp6 needs rsplan for the Reeds-Shepp lengths: pip install 'tshc[parking]'") from e
    return float(planner.path(start, goal, r_min, 0.0, 0.05, length_tolerance=0).total_length)


def build_problem(name: str, nx: int = 5, ny: int = 5, t_max: int = 1200, car: str = "default") -> Problem:
    """The scenario's problem: 5 x 5 x 3 start poses, MLP-[5, 16, 2], ``goal_delta_steer``, spatial VVC."""
    p = parking.park_params(car)
    sc = parking.scene(name, p, SCENARIOS[name])
    return Problem(
        tasks=parking.scenario_tasks(sc, nx=nx, ny=ny, t_max=t_max),
        network=MLP(LAYERS),
        features=Features("goal_delta_steer", (2.0, 2.0, math.pi / 4, 1.0)),
        model=p,
        vvc=VVC(kind="spatial", radius=VVC_RADIUS),
    )


def direction_changes(v: np.ndarray, eps: float = 1e-6) -> int:
    """Sign changes of the speed along a trajectory (speeds within ``eps`` of 0 carry no sign)."""
    s = np.sign(v[np.abs(v) > eps])
    return int(np.count_nonzero(s[1:] != s[:-1]))


def measure(problem: Problem, theta: np.ndarray, doc: dict) -> list[dict]:
    """Per task: solved, steps, direction changes, clearance, driven path length and the Reeds-Shepp length."""
    p = problem.model
    r_min = p.r_min
    rows = []
    for k, tr in enumerate(trajectories(problem, theta)):
        t = problem.tasks[k]
        res = doc["tasks"][k]["result"]
        rows.append(
            {
                "task": k,
                "start": list(t.start),
                "solved": bool(res["solved"]),
                "steps": int(res["steps"]),
                "direction_changes": direction_changes(tr["states"][1:, 3]),
                "clearance_m": res.get("clearance"),
                "path_length_m": -float(res["path_length"]),
                "reeds_shepp_m": reeds_shepp_length(_pose(t.start), _pose(t.goal), r_min),
            }
        )
    return rows


def figure(problem: Problem, theta: np.ndarray, rows: list[dict], path: Path, title: str) -> None:
    """Obstacles, the goal footprint and the footprint every 20 steps along the solved (or all) paths."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from tshc.geometry import footprint_polygon

    p = problem.model
    trs = trajectories(problem, theta)
    show = [r["task"] for r in rows if r["solved"]] or [r["task"] for r in rows]
    fig, ax = plt.subplots(figsize=(9, 5))
    for ob in problem.tasks[0].obstacles:
        for part in ob.parts:
            ax.fill(*np.array(part).T, color="0.6", zorder=1)
    gx, gy, gp = problem.tasks[0].goal[:3]
    ax.fill(*footprint_polygon(gx, gy, gp, p).T, fill=False, ec="g", lw=1.5, zorder=3, label="goal pose")
    for k in show[:25]:
        st = trs[k]["states"]
        ax.plot(st[:, 0], st[:, 1], lw=0.8, zorder=2)
        for z in st[:: max(1, len(st) // 8)]:
            ax.fill(*footprint_polygon(z[0], z[1], z[2], p).T, fill=False, lw=0.4, alpha=0.6, zorder=2)
    ax.set_aspect("equal")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_title(title)
    ax.legend(loc="upper right")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def reproduce(
    out_dir: str | os.PathLike,
    seed: int = 0,
    budget_s: float = 300.0,
    n: int = 40,
    scenarios: tuple[str, ...] = tuple(SCENARIOS),
    nx: int = 5,
    ny: int = 5,
    t_max: int = 1200,
    figures: bool = True,
    overwrite: bool = False,
    quiet: bool = False,
) -> dict:
    """Run Experiment 6: per scenario one TSHC search of at most ``budget_s`` seconds, then certify and measure.
    Writes ``<scenario>/controller.json``, ``log.jsonl``, ``tasks.json``, ``path.png`` and ``summary.json``."""
    out = prepare_out(out_dir, overwrite)
    say = announcer(quiet)
    summary: dict[str, Any] = {"experiment": "exp6", "seed": seed, "budget_s": budget_s, "n": n, "scenarios": {}}
    for name in scenarios:
        d = out / name
        d.mkdir(parents=True, exist_ok=True)
        problem = build_problem(name, nx=nx, ny=ny, t_max=t_max)
        config = TSHCConfig(
            n_restarts=1000,
            n_iter=100_000,
            n=n,
            sigma=SigmaRule(mode="random", lo=0.01, hi=1.0, per="iteration"),
            early_break=False,
            init_std=0.1,
            selection="tasks",
        )
        say(f"exp6 {name}: {problem.n_tasks} start poses, n {n}, budget {budget_s:.0f} s")
        t0 = time.perf_counter()
        with jsonl_log(d / "log.jsonl", ()) as log:

            def stop(it, t0=t0) -> bool:
                return time.perf_counter() - t0 > budget_s

            res = run_tshc(problem, config, seed, callback=log, on_iteration=stop, report=not quiet)
        wall = time.perf_counter() - t0
        theta = res.theta if res.theta is not None else np.zeros(problem.n_params)
        doc = controller_dict(problem, theta, training={"seed": seed, "wall_time_s": wall, "config": config.to_dict()})
        write_controller(d / "controller.json", doc)
        failures = verify(doc)
        rows = measure(problem, theta, doc)
        write_json(d / "tasks.json", {"tasks": rows})
        solved = [r for r in rows if r["solved"]]
        s = {
            "tasks": problem.n_tasks,
            "certified": len(solved),
            "certified_fraction": len(solved) / problem.n_tasks,
            "wall_time_s": wall,
            "iterations": len(res.history),
            "verify_ok": not failures,
            "verify_failures": failures[:5],
            "min_clearance_m": min((r["clearance_m"] for r in rows), default=None),
            "mean_direction_changes_solved": float(np.mean([r["direction_changes"] for r in solved]))
            if solved
            else None,
            "mean_path_over_reeds_shepp_solved": (
                float(np.mean([r["path_length_m"] / r["reeds_shepp_m"] for r in solved])) if solved else None
            ),
        }
        summary["scenarios"][name] = s
        if figures:
            figure(problem, theta, rows, d / "path.png", f"exp6 {name}: {len(solved)}/{problem.n_tasks} certified")
        say(
            f"exp6 {name}: {len(solved)}/{problem.n_tasks} start poses certified in {wall:.0f} s "
            f"({len(res.history)} iterations); min clearance {s['min_clearance_m']}; "
            f"verify {'ok' if not failures else 'FAILED'}"
        )
    summary["machine"] = machine_info()
    write_json(out / "summary.json", summary)
    return summary
