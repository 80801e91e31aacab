"""Experiment 1 (paper Sect. IV-A, Table I, Fig. 4): TSHC against PPO, DDPG, SAC+HER and OpenAI-ES on one
sparse goal task, every method with the same budget of 1000 full rollouts.

Task ``z0 = (0, 0, 0, 0) -> (20 m, 0, pi/4, 0)``, ts = 0.1 s, spatial VVC, at most 100 steps, MLP with two
hidden layers of 64 (tanh). TSHC: N_restarts = 1, n = 1000, sigma = 10 constant, stopped at the first solution
(one iteration of Algorithm 1, its candidates simulated in order in chunks; no refinement, no restart).

The paper gives neither tolerances nor the VVC radius; ours are in :data:`CONFIG` with the calibration that
chose them (docs/experiments.md). :func:`reproduce` writes ``summary.json`` (one record per method and seed),
``tshc/controller.json`` (TSHC's theta* of the first seed that solved, semantics §8) and ``fig4_trajectories.png``.
PPO, DDPG and SAC+HER need the ``baselines`` extra; TSHC and OpenAI-ES need only the core.
"""

from __future__ import annotations

import copy
import json
import math
import os
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from tshc.baselines.openai_es import ESConfig, ESState
from tshc.engine import EvalResult, evaluate
from tshc.files.controller_file import controller_dict, read_controller, verify, write_controller
from tshc.files.runfiles import announcer, machine_info, prepare_out, warm_up, write_json
from tshc.problem import Problem
from tshc.problem.scenarios import (
    EXP1_GOAL,
    EXP1_LAYERS,
    EXP1_SCALE,
    EXP1_START,
    EXP1_T_MAX,
    EXP1_TOLERANCE,
    EXP1_TS,
    EXP1_VVC_RADIUS,
    exp1_problem,
)
from tshc.search.algorithm import SigmaRule, TSHCConfig
from tshc.search.runner import run_tshc

METHODS = ("tshc", "ppo", "ddpg", "sac_her", "openai_es")
SB3_METHODS = ("ppo", "ddpg", "sac_her")

CONFIG: dict[str, dict[str, Any]] = {
    # ---- fixed by the paper (Sect. IV-A) and this comparison ----------------------------------------------
    "paper": {
        "start": list(EXP1_START),
        "goal": list(EXP1_GOAL),  # x [m], y [m], psi [rad], v [m/s]
        "t_max": EXP1_T_MAX,
        "ts_s": EXP1_TS,
        "vvc": "spatial",
        "layers": list(EXP1_LAYERS),
        "features": "goal_delta",
        "budget_rollouts": 1000,
        "tshc": {"n_restarts": 1, "n": 1000, "sigma": 10.0, "stop_at_first_solution": True},
        "seeds": [0, 1, 2],
    },
    # ---- our choices (the paper gives none of them) ------------------------------------------------------
    # Tolerances of a waypoint ("freeform navigation"), not of a parking manoeuvre: 2 m, 20 deg, 5 km/h. The VVC
    # radius R_v = 20 m (the start's distance to the goal: "range-view length") lets the speed bound fall
    # affinely over the whole approach, so a car driven at the upper bound stops at the goal; with R_v = 5 m the
    # -4 m/s^2 deceleration limit cannot stop it from the speeds it reaches. Feature scales: positions over the
    # task's 20 m, the heading over pi/8, the speed over 10 km/h. Chosen on a calibration of 8000 random
    # candidates (sigma 10 around N(0, 0.001^2), generator seeds 100-107, not the run seeds), as the tightest
    # setting where one candidate in 1000 solves with probability > 0.99: the fraction that solves was
    # 4.9e-3 here, 0.6e-3 for (1 m, 10 deg), 1.0e-3 at (2 m, 20 deg, 10 km/h) with R_v = 5 m and the reference semantics
    # scales, 0 for the Exp. 3/4 tolerances (0.25 m, 1 deg). The table is in docs/experiments.md.
    "ours": {
        "eps_d_m": EXP1_TOLERANCE["eps_d"],
        "eps_psi_deg": EXP1_TOLERANCE["eps_psi_deg"],
        "eps_v_kmh": EXP1_TOLERANCE["eps_v_kmh"],
        "vvc_radius_m": EXP1_VVC_RADIUS,
        "scale": list(EXP1_SCALE),  # sx [m], sy [m], spsi [rad], sv [m/s]
        "tshc_chunk": 25,  # candidates simulated per engine call before checking for a solution
        "es": {"population": 50, "sigma": 0.02, "learning_rate": 0.01, "weight_decay": 0.005},
    },
}


def build_problem(t_max: int | None = None) -> Problem:
    """The Experiment 1 problem with our tolerances, VVC radius and feature scales (``tshc.problem.scenarios``)."""
    return exp1_problem(t_max=t_max)


def _engine_paths(problem: Problem, thetas: np.ndarray) -> tuple[list[np.ndarray], list[bool]]:
    """(x, y) of every candidate's rollout with the engine's arithmetic (the kernel's trace), start first; and
    solved."""
    from tshc.engine import trajectories

    out, solved = [], []
    for theta in thetas:
        (tr,) = trajectories(problem, theta)
        out.append(tr["states"][:, :2].astype(np.float32))
        solved.append(bool(tr["solved"]))
    return out, solved


def run_tshc_exp1(problem: Problem, seed: int, budget: int, chunk: int | None = None) -> dict:
    """Algorithm 1 with N_restarts = 1, n = budget, constant sigma 10, stopped at the first solution.

    The n candidates of the single iteration (step 8) are simulated in order, ``chunk`` at a time; the run stops
    after the chunk that holds the first solving candidate, which becomes theta*. Timed from the draw of the
    candidates (kernel compiled beforehand).
    """
    pp = CONFIG["paper"]["tshc"]
    chunk = int(CONFIG["ours"]["tshc_chunk"] if chunk is None else chunk)
    config = TSHCConfig(
        n_restarts=pp["n_restarts"], n_iter=1, n=budget, sigma=SigmaRule(mode="constant", value=pp["sigma"])
    )
    t0 = time.perf_counter()
    seen: dict[str, Any] = {"first": None, "done": 0, "cand": None, "ask_s": 0.0}

    def evaluate_until_solved(cand: np.ndarray) -> EvalResult:
        """Simulate the candidates ``chunk`` at a time up to the first solver; the rest count as unsolved, so
        step 25 selects exactly that first solver."""
        seen["cand"], seen["ask_s"] = cand, time.perf_counter() - t0
        n, T = cand.shape[0], problem.n_tasks
        solved = np.zeros((n, T), dtype=bool)
        steps = np.zeros((n, T), dtype=np.int64)
        path = np.full((n, T), -np.inf)
        ret = np.full((n, T), -np.inf)
        final = np.zeros((n, T, len(problem.plant.states)))
        for j0 in range(0, budget, chunk):
            res = evaluate(problem, cand[j0 : j0 + chunk])
            j1 = min(j0 + chunk, budget)
            seen["done"] = j1
            hits = np.flatnonzero(res.solved[:, 0])
            keep = (int(hits[0]) + 1) if hits.size else j1 - j0
            sl = slice(j0, j0 + keep)
            solved[sl], steps[sl], path[sl], ret[sl] = (
                res.solved[:keep],
                res.steps[:keep],
                res.path[:keep],
                res.ret[:keep],
            )
            final[sl] = res.final_state[:keep]
            if hits.size:
                seen["first"] = j0 + int(hits[0])
                break
        return EvalResult(solved=solved, steps=steps, path=path, ret=ret, final_state=final)

    run_tshc(problem, config, seed, evaluate=evaluate_until_solved)
    first, done, cand, ask_s = seen["first"], seen["done"], seen["cand"], seen["ask_s"]
    wall = time.perf_counter() - t0
    return {
        "solved": first is not None,
        "rollouts": done,
        "rollouts_to_solve": None if first is None else first + 1,
        "wall_time_s": wall,
        "wall_time_to_solve_s": wall if first is not None else None,
        "n_params": problem.n_params,
        "n_params_trained": problem.n_params,
        "draw_s": ask_s,
        "theta": None if first is None else cand[first],
        "candidates": cand[:done],
        "config": config.to_dict() | {"chunk": chunk, "stop_at_first_solution": True},
    }


def run_es_exp1(problem: Problem, seed: int, budget: int) -> dict:
    """OpenAI-ES on the engine: generations of ``population`` rollouts until ``budget`` or the first solution."""
    kw = dict(CONFIG["ours"]["es"])
    kw["population"] = max(2, min(kw["population"], budget - budget % 2))  # tiny test budgets: one generation
    es_cfg = ESConfig(**kw)
    t0 = time.perf_counter()
    es = ESState(es_cfg, problem.n_params, seed)
    rollouts, first, wall_solve, all_cand = 0, None, None, []
    while rollouts + es_cfg.population <= budget:
        cand = es.ask()
        res = evaluate(problem, cand)
        all_cand.append(cand)
        hits = np.flatnonzero(res.solved[:, 0])
        if hits.size:
            first = rollouts + int(hits[0]) + 1
            rollouts += es_cfg.population
            wall_solve = time.perf_counter() - t0
            break
        rollouts += es_cfg.population
        ret = np.where(np.isfinite(res.ret[:, 0]), res.ret[:, 0], -1e9)
        es.tell(ret)
    wall = time.perf_counter() - t0
    return {
        "solved": first is not None,
        "rollouts": rollouts,
        "rollouts_to_solve": first,
        "wall_time_s": wall,
        "wall_time_to_solve_s": wall_solve,
        "n_params": problem.n_params,
        "n_params_trained": problem.n_params,
        "candidates": np.concatenate(all_cand) if all_cand else np.zeros((0, problem.n_params)),
        "config": kw,
    }


def run_sb3_exp1(method: str, problem: Problem, seed: int, budget: int) -> dict:
    """PPO / DDPG on ``KinematicBicycleEnv``, SAC+HER on ``KinematicBicycleGoalEnv`` (the ``baselines`` extra)."""
    from tshc.baselines import sb3
    from tshc.gym.envs import KinematicBicycleEnv, KinematicBicycleGoalEnv

    env = KinematicBicycleGoalEnv(problem) if method == "sac_her" else KinematicBicycleEnv(problem)
    out = sb3.run(method, env, seed, budget)
    out["config"] = copy.deepcopy(sb3.HYPERPARAMS[method])
    return out


def rollouts_figure(panels: dict[str, dict], goal: tuple[float, ...], axes: Sequence[Any] | None = None):
    """Fig. 4: every training rollout of each method (one panel per method, the seed shown), solved ones in red.
    Draws into one given axis per method or a new :class:`matplotlib.figure.Figure`, and returns the figure."""
    from matplotlib.figure import Figure

    names = list(panels)
    if axes is None:
        fig = Figure(figsize=(4.2 * len(names), 4.2))
        axes = list(fig.subplots(1, len(names), squeeze=False)[0])
    else:
        fig = axes[0].figure
    for ax, name in zip(axes, names, strict=True):
        rec = panels[name]
        for p, ok in zip(rec["paths"], rec["solved_mask"], strict=True):
            if not ok:
                ax.plot(p[:, 0], p[:, 1], color="0.3", lw=0.4, alpha=0.25)
        for p, ok in zip(rec["paths"], rec["solved_mask"], strict=True):
            if ok:
                ax.plot(p[:, 0], p[:, 1], color="tab:red", lw=1.6)
        gx, gy, gpsi = goal[0], goal[1], goal[2]
        ax.plot([0], [0], "ks", ms=5)
        ax.plot([gx], [gy], "r*", ms=12)
        ax.arrow(gx, gy, 3 * math.cos(gpsi), 3 * math.sin(gpsi), color="r", width=0.15)
        n_ok = int(sum(rec["solved_mask"]))
        ax.set_title(f"{name} (seed {rec['seed']}): {len(rec['paths'])} rollouts, {n_ok} solved", fontsize=9)
        ax.set_xlabel("x [m]")
        ax.set_aspect("equal", adjustable="datalim")
        ax.grid(alpha=0.3)
    axes[0].set_ylabel("y [m]")
    fig.tight_layout()
    return fig


def write_figure(path: os.PathLike, panels: dict[str, dict], goal: tuple[float, ...]) -> None:
    """:func:`rollouts_figure` as a PNG."""
    rollouts_figure(panels, goal).savefig(path, dpi=110)


def _check_methods(methods: list[str] | tuple[str, ...]) -> list[str]:
    bad = [m for m in methods if m not in METHODS]
    if bad or not methods:
        raise ValueError(f"methods: {bad or methods!r} not understood; allowed are {', '.join(METHODS)}")
    return list(dict.fromkeys(methods))


def reproduce(
    out_dir: str | os.PathLike,
    seeds: list[int] | tuple[int, ...] | None = None,
    methods: list[str] | tuple[str, ...] = METHODS,
    budget: int | None = None,
    figures: bool = True,
    overwrite: bool = False,
    quiet: bool = False,
    resume: bool = False,
) -> dict:
    """Run Experiment 1 for every method and seed; write summary.json, tshc/controller.json and Fig. 4.

    Refuses (FileExistsError) when ``out_dir`` already holds a summary.json, unless ``overwrite``. ``budget``
    (rollouts per method and seed) defaults to the paper's 1000; smaller budgets are for tests. summary.json is
    rewritten after every (method, seed) record; ``resume`` keeps the records of an interrupted run with the same
    budget and runs the rest (the figure's panels are kept beside it, ``panels/<method>.npz``).
    """
    methods = _check_methods(methods)
    seeds = list(CONFIG["paper"]["seeds"] if seeds is None else seeds)
    if not seeds or any(not isinstance(s, int) or s < 0 for s in seeds):
        raise ValueError(f"seeds: {seeds!r} must be a non-empty list of integers >= 0")
    budget = int(CONFIG["paper"]["budget_rollouts"] if budget is None else budget)
    if budget < 1:
        raise ValueError(f"budget: {budget} must be >= 1 rollout")
    if any(m in SB3_METHODS for m in methods):
        try:
            import stable_baselines3  # noqa: F401
        except ImportError as e:
            raise RuntimeError(
                f"methods {[m for m in methods if m in SB3_METHODS]} need the baselines extra: "
                "pip install 'tshc[baselines]' (or leave them out with --methods tshc,openai_es)"
            ) from e
    prior: list[dict] = []
    if resume:
        out = Path(out_dir)
        try:
            old = json.loads((out / "summary.json").read_text(encoding="utf-8"))
        except (OSError, json.JSONDecodeError) as e:
            raise FileNotFoundError(f"{out / 'summary.json'}: no interrupted run to resume ({e})") from None
        if old.get("complete"):
            raise FileExistsError(
                f"{out / 'summary.json'}: this run has finished; nothing to resume (nothing was written)"
            )
        if old.get("budget_rollouts") != budget:
            raise ValueError(
                f"--resume: the run in {out} used --budget-rollouts {old.get('budget_rollouts')}, not {budget}"
            )
        prior = [r for r in old.get("records", []) if r["method"] in methods and r["seed"] in seeds]
    else:
        out = prepare_out(out_dir, overwrite, marker="summary.json")
    problem = build_problem()
    compile_s = warm_up(build_problem(t_max=2), "numba")

    say = announcer(quiet)

    say(f"exp1: methods {methods}, seeds {seeds}, budget {budget} rollouts (kernel compiled in {compile_s:.1f} s)")
    records: list[dict] = []
    panels: dict[str, dict] = {}
    controller_written: dict | None = None

    def summary_doc(complete: bool, figure: str | None) -> dict:
        cw = controller_written
        return {
            "experiment": "exp1",
            "complete": complete,
            "budget_rollouts": budget,
            "seeds": seeds,
            "methods": methods,
            "config": {"paper": copy.deepcopy(CONFIG["paper"]), "ours": copy.deepcopy(CONFIG["ours"])},
            "tolerance": dict(problem.tasks[0].tolerance),
            "records": records,
            "tshc_controller": None if cw is None else "tshc/controller.json",
            "tshc_controller_seed": None if cw is None else cw["seed"],
            "tshc_controller_verify_ok": None if cw is None else not cw["verify_failures"],
            "figure": figure,
            "compile_s": compile_s,
            "machine": machine_info(),
        }

    done = {(r["method"], r["seed"]): r for r in prior}
    if resume and (out / "tshc" / "controller.json").exists():  # written by the interrupted run's first solve
        doc = read_controller(out / "tshc" / "controller.json")
        controller_written = {"seed": doc["training"]["seed"], "verify_failures": verify(doc)}
    for method in methods:
        for seed in seeds:
            if (method, seed) in done:
                records.append(done[(method, seed)])
                npz = out / "panels" / f"{method}.npz"
                if seed == seeds[0] and npz.exists():
                    with np.load(npz) as z:
                        panels[method] = {
                            "paths": [z[f"p{i}"] for i in range(sum(k.startswith("p") for k in z.files))],
                            "solved_mask": list(z["mask"]) if "mask" in z.files else [],
                            "seed": seed,
                        }
                say(f"  {method:9s} seed {seed}: kept from the interrupted run")
                continue
            if method == "tshc":
                r = run_tshc_exp1(problem, seed, budget)
            elif method == "openai_es":
                r = run_es_exp1(problem, seed, budget)
            else:
                r = run_sb3_exp1(method, problem, seed, budget)
            if method in ("tshc", "openai_es"):
                cand = r.pop("candidates")
                if figures and seed == seeds[0] and len(cand):
                    r["paths"], r["solved_mask"] = _engine_paths(problem, cand)
            theta = r.pop("theta", None)
            paths, mask = r.pop("paths", []), r.pop("solved_mask", [])
            if seed == seeds[0]:
                panels[method] = {"paths": paths, "solved_mask": mask, "seed": seed}
                (out / "panels").mkdir(exist_ok=True)
                arrays = {f"p{i}": np.asarray(p) for i, p in enumerate(paths)}
                arrays["mask"] = np.asarray(mask, dtype=bool)
                np.savez(out / "panels" / f"{method}.npz", **arrays)  # type: ignore[arg-type]
            if method == "tshc" and theta is not None and controller_written is None:
                training = {"seed": seed, "config": {"paper": CONFIG["paper"], "ours": CONFIG["ours"]}}
                training["wall_time_s"] = r["wall_time_s"]
                doc = controller_dict(problem, theta, training=training)
                (out / "tshc").mkdir(exist_ok=True)
                write_controller(out / "tshc" / "controller.json", doc)
                controller_written = {"seed": seed, "verify_failures": verify(doc)}
            rec = {"method": method, "seed": seed, "budget": budget} | r
            records.append(rec)
            write_json(out / "summary.json", summary_doc(False, None))  # progress survives an interrupted run
            say(
                f"  {method:9s} seed {seed}: solved={rec['solved']} rollouts={rec['rollouts']} "
                f"to-solve={rec['rollouts_to_solve']} wall={rec['wall_time_s']:.2f} s params={rec['n_params']}"
            )
    figure = None
    if figures:
        figure = "fig4_trajectories.png"
        write_figure(out / figure, panels, problem.tasks[0].goal)
    summary = summary_doc(True, figure)
    write_json(out / "summary.json", summary)
    say(f"exp1: wrote {out}")
    return summary
