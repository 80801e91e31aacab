"""Experiment 3 (paper Sect. IV-C, Fig. 5): 181 heading-change primitives in ONE MLP-[5,8,2].

Tasks ``(0, 0, 0, 0) -> (0, 0, psi_goal, 0)`` for psi_goal = 0, 1, ..., 180 deg with eps_d = 0.25 m,
eps_psi = 1 deg, eps_v = 5 km/h, ts = 0.01 s, constant-margin VVC of 5 km/h, features ``goal_delta_steer``;
TSHC with 10 restarts x 20 iterations, sigma ~ U[10, 1000] per iteration. The paper reports 31.1 min on a GPU.

Step 41 is dismissed (refinement): once every task is solved, the restart keeps iterating and the full branch of
Algorithm 1 keeps the candidate with the shortest total path (largest P).

:func:`reproduce` writes ``controller.json`` (semantics §8, with goal tuples), ``log.jsonl`` (one line per iteration),
``summary.json`` (wall time, tasks solved, path-length ratios to the lower bound R_min * |psi|, interpolation
fraction, verify result) and the figures ``fig5_trajectories.png``, ``fig5_hardest.png``,
``fig6_forward_reverse.png`` and ``tasks_vs_iteration.png``.
"""

from __future__ import annotations

import copy
import math
import os
import time
from pathlib import Path
from typing import Any

import numpy as np

from tshc.experiments.settings import bicycle_paper_settings, experiment_settings
from tshc.files.controller_file import claimed_path_m, controller_dict, verify, write_controller
from tshc.files.runfiles import announcer, finite_or_none, jsonl_log, machine_info, prepare_out, warm_up, write_json
from tshc.plants.bicycle import BicycleParams
from tshc.problem import Problem
from tshc.problem.constraints import VVC
from tshc.problem.features import Features
from tshc.problem.networks import MLP
from tshc.problem.tasks import DEG, KMH, bicycle_tolerance, heading_grid
from tshc.search.algorithm import SigmaRule, TSHCConfig
from tshc.search.pruning import PrunedEvaluator
from tshc.search.runner import RunCheckpoint, run_tshc


def _config() -> dict[str, dict[str, Any]]:
    """The settings of ``exp3.toml`` (the one place they live), split into the paper's and ours."""
    raw = experiment_settings("exp3")
    tasks, tshc = raw["tasks"], raw["tshc"]
    return {
        "paper": {
            "start": [0.0, 0.0, 0.0, 0.0],  # every heading_grid task starts at the origin, at rest
            "psi_goal_deg": {"lo": tasks["lo_deg"], "hi": tasks["hi_deg"], "step": tasks["step_deg"]},
            **bicycle_paper_settings(raw),
        },
        "ours": {
            "n": tshc["n"],
            "t_max": tasks["t_max"],
            "scale": list(raw["features"]["scale"]),
            "precision": raw["run"]["precision"],
        },
    }


CONFIG: dict[str, dict[str, Any]] = _config()


def build_problem(
    step_deg: float | None = None,
    t_max: int | None = None,
    scale: tuple[float, ...] | list[float] | None = None,
    psi_goal_deg: list[float] | None = None,
) -> Problem:
    """The Experiment 3 problem on a ``step_deg`` heading grid (default 1 deg: 181 tasks), or on explicit
    ``psi_goal_deg`` headings (used for the interpolation check)."""
    pp, ours = CONFIG["paper"], CONFIG["ours"]
    grid = pp["psi_goal_deg"]
    t_max = int(ours["t_max"] if t_max is None else t_max)
    scale = tuple(float(s) for s in (ours["scale"] if scale is None else scale))
    step = float(grid["step"] if step_deg is None else step_deg)
    tasks = heading_grid(
        psi_goal_deg=psi_goal_deg,
        step_deg=step,
        lo_deg=grid["lo"],
        hi_deg=grid["hi"],
        tolerance=bicycle_tolerance(pp["eps_d_m"], pp["eps_psi_deg"], pp["eps_v_kmh"]),
        t_max=t_max,
    )
    return Problem(
        tasks=tasks,
        network=MLP(tuple(pp["layers"])),
        features=Features(name=pp["features"], scale=scale),
        model=BicycleParams(ts=pp["ts_s"]),
        vvc=VVC(pp["vvc"]["kind"], margin=pp["vvc"]["margin_kmh"] * KMH),
    )


#: Named search variants: the TSHCConfig options each sets. "paper" is Algorithm 1 as published;
#: "best" is the variant the ablation in docs/benchmarks.md found best.
#: ``prune`` evaluates with :class:`tshc.search.pruning.PrunedEvaluator`: the same run, bit for bit, with less work.
VARIANTS: dict[str, dict[str, Any]] = {
    "paper": {"selection": "return", "elitism": False, "prune": False},
    "pruned": {"selection": "return", "elitism": False, "prune": True},
    "elitism": {"selection": "return", "elitism": True, "prune": False},
    "tasks": {"selection": "tasks", "elitism": False, "prune": False},
    "tasks-pruned": {"selection": "tasks", "elitism": False, "prune": True},
    "tasks-elitism": {"selection": "tasks", "elitism": True, "prune": False},
    "tasks-elitism-pruned": {"selection": "tasks", "elitism": True, "prune": True},
}
VARIANTS["best"] = dict(VARIANTS["tasks-pruned"])


def variant_options(variant: str) -> dict[str, Any]:
    """The TSHCConfig options of a named variant (ValueError naming the allowed names otherwise)."""
    if variant not in VARIANTS:
        raise ValueError(f"variant: {variant!r} is not one of {', '.join(VARIANTS)}")
    return dict(VARIANTS[variant])


def variant_name(selection: str, elitism: bool, prune: bool = False) -> str:
    """The name of the variant with these options (``best`` is reported by its own name only when asked for)."""
    for name, opts in VARIANTS.items():
        if name != "best" and opts == {"selection": selection, "elitism": bool(elitism), "prune": bool(prune)}:
            return name
    return "custom"


def build_config(
    n: int | None = None,
    n_restarts: int | None = None,
    n_iter: int | None = None,
    early_break: bool | None = None,
    selection: str = "return",
    elitism: bool = False,
) -> TSHCConfig:
    """The TSHC settings of Experiment 3 (``n`` ours; the rest overridable only for quick tests). ``selection``
    and ``elitism`` switch on the search variants (the paper: ``"return"``, ``False``)."""
    pp, s = CONFIG["paper"], CONFIG["paper"]["sigma"]
    return TSHCConfig(
        n_restarts=int(pp["n_restarts"] if n_restarts is None else n_restarts),
        n_iter=int(pp["n_iter"] if n_iter is None else n_iter),
        n=int(CONFIG["ours"]["n"] if n is None else n),
        sigma=SigmaRule(mode=s["mode"], lo=s["lo"], hi=s["hi"], per=s["per"]),
        early_break=bool(pp["early_break"] if early_break is None else early_break),
        selection=selection,
        elitism=elitism,
    )


def heading_lower_bound(psi_goal: float, params: BicycleParams) -> float:
    """Shortest path [m] for a turn on the spot by ``psi_goal`` rad, (0,0,0) -> (0,0,psi_goal): R_min * |psi|
    with R_min = wheelbase / tan(delta_max) (Reeds-Shepp attains it with no obstacles; tests/data)."""
    return params.r_min * abs(psi_goal)


def path_ratios(problem: Problem, path: np.ndarray, solved: np.ndarray) -> dict:
    """Per-task driven path length (``path``: metres, >= 0) against :func:`heading_lower_bound`, and the totals over
    solved tasks."""
    rows, tot_len, tot_lb = [], 0.0, 0.0
    for k, task in enumerate(problem.tasks):
        length = float(path[k])
        lb = heading_lower_bound(task.goal[2], problem.model)
        ok = bool(solved[k])
        rows.append(
            {
                "psi_goal_deg": round(task.goal[2] / DEG, 9),
                "solved": ok,
                "path_m": length,
                "lower_bound_m": lb,
                "ratio": length / lb if (ok and lb > 0) else None,
            }
        )
        if ok:
            tot_len, tot_lb = tot_len + length, tot_lb + lb
    ratios = [r["ratio"] for r in rows if r["ratio"] is not None]
    return {
        "per_task": rows,
        "total_path_m": tot_len,
        "total_lower_bound_m": tot_lb,
        "total_ratio": tot_len / tot_lb if tot_lb > 0 else None,
        "median_ratio": float(np.median(ratios)) if ratios else None,
        "max_ratio": max(ratios) if ratios else None,
    }


def interpolation(problem: Problem, theta: np.ndarray, backend: str = "numba", offset_deg: float = 0.5) -> dict:
    """Feed goal headings that were not trained on (the grid shifted by ``offset_deg``) straight to the network
    and count how many are reached within the same tolerances (float64), the paper's "natural interpolation"."""
    from tshc.files.controller_file import evaluate_float64

    grid = sorted({round(t.goal[2] / DEG, 9) for t in problem.tasks})
    step = grid[1] - grid[0] if len(grid) > 1 else 1.0
    lo, hi = CONFIG["paper"]["psi_goal_deg"]["lo"], CONFIG["paper"]["psi_goal_deg"]["hi"]
    heads = [g + offset_deg for g in grid if lo <= g + offset_deg <= hi]
    probe = build_problem(t_max=problem.tasks.t_max, scale=problem.features.scale, psi_goal_deg=heads)
    res = evaluate_float64(probe, np.asarray(theta)[None], backend)
    solved = res.solved[0]
    return {
        "offset_deg": offset_deg,
        "grid_step_deg": step,
        "n_setpoints": len(heads),
        "n_reached": int(solved.sum()),
        "fraction": float(solved.mean()) if heads else None,
        "unreached_deg": [h for h, s in zip(heads, solved, strict=True) if not s],
    }


def libm_agreement(problem: Problem, theta: np.ndarray, doc: dict) -> dict:
    """Re-simulate with libm tanh/sin/cos instead of the kernel's own (the plain-Python reference, float64) and
    count the tasks whose certified result it reproduces: bang-bang closed loops are chaotic, so this measures
    how robust each certified task is to rounding-level differences, as on a deployment target's libm."""
    from tshc.engine import evaluate

    res = evaluate(problem, np.asarray(theta, dtype=np.float64)[None], "python")
    claims = [t["result"] for t in doc["tasks"]]
    same = [bool(res.solved[0, k]) == c["solved"] and int(res.steps[0, k]) == c["steps"] for k, c in enumerate(claims)]
    lost = [k for k, c in enumerate(claims) if c["solved"] and not res.solved[0, k]]
    return {
        "tasks_solved_libm": int(res.solved.sum()),
        "tasks_identical": int(sum(same)),
        "certified_but_not_solved_libm": [round(problem.tasks[k].goal[2] / DEG, 9) for k in lost],
    }


def _restart_table(history: list[dict], n_tasks: int) -> list[dict]:
    out: dict[int, dict] = {}
    for row in history:
        e = out.setdefault(
            row["restart"],
            {"restart": row["restart"], "max_tasks": 0, "first_full_iteration": None, "best_path_m": None},
        )
        e["max_tasks"] = max(e["max_tasks"], row["n_tasks_star"])
        if row["n_tasks_star"] == n_tasks:
            if e["first_full_iteration"] is None:
                e["first_full_iteration"] = row["iteration"]
            m = row["best_path_m"]
            if m is not None and math.isfinite(m) and (e["best_path_m"] is None or m < e["best_path_m"]):
                e["best_path_m"] = m
    return [out[k] for k in sorted(out)]


def write_figures(out: Path, problem: Problem, theta: np.ndarray, history: list[dict]) -> dict[str, str]:
    """The four figures of Experiment 3 from a float64 re-simulation of ``theta`` (engine arithmetic)."""
    from tshc.engine import trajectories
    from tshc.plots import figures as plots

    trajs = trajectories(problem, theta)
    heads = [t.goal[2] / DEG for t in problem.tasks]
    files = {"trajectories": "fig5_trajectories.png", "hardest": "fig5_hardest.png"}
    files.update({"forward_reverse": "fig6_forward_reverse.png", "learning_curve": "tasks_vs_iteration.png"})
    n_ok = sum(t["solved"] for t in trajs)
    plots.plot_trajectories(trajs, heads, out / files["trajectories"], f"{n_ok}/{len(trajs)} tasks solved")
    solved = [k for k, t in enumerate(trajs) if t["solved"]] or list(range(len(trajs)))
    hard = max(solved, key=lambda k: (-trajs[k]["path_length"], trajs[k]["steps"]))
    t_h = trajs[hard]
    plots.plot_task(
        t_h,
        out / files["hardest"],
        f"longest path: psi_goal = {heads[hard]:g} deg, {-t_h['path_length']:.1f} m, {t_h['steps']} steps",
    )

    # Fig. 6: the solved task with the most direction changes
    def n_switch(tr: dict) -> int:
        sgn = np.sign(tr["controls"][:, 0])
        sgn = sgn[sgn != 0]
        return int(np.count_nonzero(np.diff(sgn)))

    fr = max(solved, key=lambda k: (n_switch(trajs[k]), -k))
    plots.plot_task(
        trajs[fr],
        out / files["forward_reverse"],
        f"psi_goal = {heads[fr]:g} deg: {n_switch(trajs[fr])} direction changes",
        direction=True,
    )
    plots.plot_learning_curve(history, problem.n_tasks, out / files["learning_curve"])
    return files


def reproduce(
    out_dir: str | os.PathLike,
    seed: int = 0,
    n: int | None = None,
    tasks_step: float | None = None,
    quiet: bool = False,
    overwrite: bool = False,
    *,
    n_restarts: int | None = None,
    n_iter: int | None = None,
    t_max: int | None = None,
    scale: tuple[float, ...] | list[float] | None = None,
    early_break: bool | None = None,
    backend: str = "numba",
    precision: str | None = None,
    figures: bool = True,
    selection: str = "return",
    elitism: bool = False,
    variant: str | None = None,
    prune: bool = False,
    resume: bool = False,
) -> dict:
    """Run Experiment 3 with ``seed`` and write controller.json, log.jsonl, summary.json and the figures.

    ``variant`` (a name of :data:`VARIANTS`) sets ``selection``, ``elitism`` and ``prune`` together; without it
    they are taken as given (the paper's algorithm by default). The summary records the variant that ran.

    ``tasks_step``: the heading grid in degrees (default 1: the paper's 181 tasks; 10 gives 19). Refuses
    (FileExistsError) when ``out_dir`` already holds a controller.json, unless ``overwrite``. The run is
    checkpointed after every iteration; ``resume`` continues an interrupted one bit for bit. Returns the summary.
    """
    if variant is not None:
        opts = variant_options(variant)
        selection, elitism, prune = opts["selection"], opts["elitism"], opts["prune"]
    else:
        variant = variant_name(selection, elitism, prune)
    out = prepare_out(out_dir, overwrite, resume=resume)
    precision = CONFIG["ours"]["precision"] if precision is None else precision
    problem = build_problem(step_deg=tasks_step, t_max=t_max, scale=scale)
    config = build_config(
        n=n, n_restarts=n_restarts, n_iter=n_iter, early_break=early_break, selection=selection, elitism=elitism
    )
    assert problem.features.scale is not None  # resolved by Problem
    fingerprint = {
        "experiment": "exp3",
        "seed": int(seed),
        "tshc": config.to_dict(),
        "tasks_step_deg": tasks_step,
        "t_max": problem.tasks.t_max,
        "scale": list(problem.features.scale),
        "prune": prune,
        "backend": backend,
        "precision": precision,
    }
    checkpoint = RunCheckpoint(out / "checkpoint.json", fingerprint)
    resumed = checkpoint.load() if resume else None
    compile_s = warm_up(build_problem(step_deg=90.0, t_max=2, scale=problem.features.scale), backend, precision)
    T = problem.n_tasks

    say = announcer(quiet)

    say(
        f"exp3: {T} tasks, seed {seed}, n {config.n}, t_max {problem.tasks.t_max}, scale "
        f"{[round(s, 4) for s in problem.features.scale]}, {config.n_restarts} restarts x {config.n_iter} "
        f"iterations, {precision} search (kernel compiled in {compile_s:.1f} s)"
    )
    t_start = time.perf_counter()
    with jsonl_log(out / "log.jsonl", resumed.history if resumed else ()) as log:
        evaluator = None
        if prune:
            evaluator = PrunedEvaluator(problem, selection=config.selection, backend=backend, precision=precision)
        result = run_tshc(  # one progress line per iteration on the tshc.progress logger
            problem,
            config,
            seed,
            evaluate=evaluator,
            backend=backend,
            precision=precision,
            callback=log,
            checkpoint=checkpoint,
            resumed=resumed,
        )

    theta = result.theta if result.theta is not None else np.zeros(problem.n_params)
    t_cert = time.perf_counter()
    config_doc = {
        "paper": copy.deepcopy(CONFIG["paper"]),
        "ours": {"n": config.n, "t_max": problem.tasks.t_max, "scale": list(problem.features.scale)},
        "tasks_step_deg": tasks_step if tasks_step is not None else CONFIG["paper"]["psi_goal_deg"]["step"],
        "tshc": config.to_dict(),
        "backend": backend,
        "precision": precision,
    }
    training = {"seed": int(seed), "config": config_doc, "wall_time_s": result.wall_time_s, "history": "log.jsonl"}
    doc = controller_dict(problem, theta, training=training, backend=backend)  # float64 re-simulation
    write_controller(out / "controller.json", doc)
    failures = verify(doc, backend=backend)
    solved = np.array([t["result"]["solved"] for t in doc["tasks"]])
    path = np.array([claimed_path_m(t["result"]) for t in doc["tasks"]])  # driven length (m), semantics §8
    ratios = path_ratios(problem, path, solved)
    interp = interpolation(problem, theta, backend)
    libm = libm_agreement(problem, theta, doc)
    fig_files = write_figures(out, problem, theta, result.history) if figures else {}
    post_s = time.perf_counter() - t_cert
    restarts = _restart_table(result.history, T)
    summary = {
        "experiment": "exp3",
        "seed": int(seed),
        "n_tasks": T,
        "tasks_step_deg": config_doc["tasks_step_deg"],
        "n": config.n,
        "t_max": problem.tasks.t_max,
        "scale": list(problem.features.scale),
        "n_restarts": config.n_restarts,
        "n_iter": config.n_iter,
        "early_break": config.early_break,
        "variant": variant,
        "selection": config.selection,
        "elitism": config.elitism,
        "prune": bool(prune),
        "pruning": None if evaluator is None else dict(evaluator.stats),
        "iterations": len(result.history),
        "wall_time_s": result.wall_time_s,
        "compile_s": compile_s,
        "post_processing_s": post_s,
        "total_s": time.perf_counter() - t_start + compile_s,
        "tasks_solved": int(solved.sum()),
        "tasks_solved_search": int(result.n_solved),
        "all_solved": bool(solved.all()),
        "unsolved_deg": [r["psi_goal_deg"] for r in ratios["per_task"] if not r["solved"]],
        "max_tasks_any_iteration": max((r["n_tasks_star"] for r in result.history), default=0),
        "restarts_all_solved": sum(1 for r in restarts if r["first_full_iteration"] is not None),
        "restarts": restarts,
        "path": {k: v for k, v in ratios.items() if k != "per_task"},
        "path_per_task": ratios["per_task"],
        "interpolation": interp,
        "libm_agreement": libm,
        "rollout_steps": int(result.rollout_steps),
        "rollout_steps_per_s": result.rollout_steps / result.wall_time_s if result.wall_time_s > 0 else None,
        "verify_ok": not failures,
        "verify_failures": failures,
        "figures": fig_files,
        "backend": backend,
        "precision": precision,
        "machine": machine_info(),
    }
    summary["path"] = {k: finite_or_none(v) if isinstance(v, float) else v for k, v in summary["path"].items()}
    write_json(out / "summary.json", summary)
    tr = ratios["total_ratio"]
    say(
        f"exp3: theta* solves {summary['tasks_solved']}/{T} tasks (float64) after {result.wall_time_s:.1f} s "
        f"({summary['rollout_steps_per_s'] or 0:.3g} rollout-steps/s); path/lower bound "
        f"{'-' if tr is None else f'{tr:.2f}'} in total; interpolation {interp['n_reached']}/"
        f"{interp['n_setpoints']}; verify {'ok' if not failures else 'FAILED'}; wrote {out}"
    )
    return summary


def reproduce_partitioned(
    out_dir: str | os.PathLike,
    k: int | str,
    seed: int = 0,
    variant: str = "best",
    tasks_step: float | None = None,
    n: int | None = None,
    n_restarts: int | None = None,
    n_iter: int | None = None,
    t_max: int | None = None,
    early_break: bool | None = None,
    workers: int = 1,
    precision: str | None = None,
    quiet: bool = False,
    overwrite: bool = False,
    repair: int = 0,
) -> dict:
    """Task partitioning on Experiment 3: ``k`` heading ranges (or ``"auto"``: peel off what one
    network encodes, at most 8 members), one network each, trained with ``variant``; writes partition.json
    (``tshc-partition/1``) and summary.json. Member m uses seed ``seed + m``. ``repair``: after the k ranges,
    up to that many extra members peel the tasks no range encoded (:func:`tshc.search.partition.auto_partition`)."""
    from tshc.search.partition import (
        auto_partition,
        partition_doc,
        split_by_heading,
        train_partition,
        verify_partition,
        write_partition,
    )

    opts = variant_options(variant)
    out = prepare_out(out_dir, overwrite, marker="partition.json")
    precision = CONFIG["ours"]["precision"] if precision is None else precision
    problem = build_problem(step_deg=tasks_step, t_max=t_max)
    config = build_config(
        n=n,
        n_restarts=n_restarts,
        n_iter=n_iter,
        early_break=early_break,
        selection=opts["selection"],
        elitism=opts["elitism"],
    )
    compile_s = warm_up(build_problem(step_deg=90.0, t_max=2, scale=problem.features.scale), "numba", precision)
    t0 = time.perf_counter()
    if k == "auto":
        members = auto_partition(problem, config, seed, max_members=8, precision=precision, prune=opts["prune"])
    else:
        groups = split_by_heading(problem, int(k))
        members = train_partition(
            problem, groups, config, seed, precision=precision, prune=opts["prune"], workers=workers
        )
        if repair:
            solved_any = {
                g[j]
                for g, mem in zip(groups, members, strict=True)
                for j, t in enumerate(mem["doc"]["tasks"])
                if t["result"]["solved"]
            }
            left = [j for j in range(problem.n_tasks) if j not in solved_any]
            if left:
                members += auto_partition(
                    problem,
                    config,
                    seed,
                    max_members=int(repair),
                    precision=precision,
                    prune=opts["prune"],
                    task_indices=left,
                    first_seed_offset=len(members),
                )
    wall = time.perf_counter() - t0
    training: dict[str, Any] = {
        "k": k,
        "repair": int(repair),
        "seed": int(seed),
        "variant": variant,
        "config": config.to_dict(),
    }
    training["wall_time_s"] = wall
    doc = partition_doc(members, problem, training=training)
    write_partition(out / "partition.json", doc)
    failures = verify_partition(doc)
    # path ratios over all tasks, each from the member that encodes it
    path = np.zeros(problem.n_tasks)
    solved = np.zeros(problem.n_tasks, dtype=bool)
    rows = []
    for m, mem in enumerate(doc["members"]):
        idx = mem["training"]["tasks"]
        n_ok = 0
        for j, t in zip(idx, mem["tasks"], strict=True):
            if t["result"]["solved"] and not solved[j]:
                solved[j], path[j] = True, claimed_path_m(t["result"])
                n_ok += 1
        rows.append(
            {
                "member": m,
                "tasks": len(idx),
                "solved": n_ok,
                "psi_deg": [round(problem.tasks[j].goal[2] / DEG, 6) for j in (idx[0], idx[-1])],
                "wall_time_s": members[m]["wall_time_s"],
                "rollout_steps": members[m]["rollout_steps"],
            }
        )
    ratios = path_ratios(problem, path, solved)
    summary: dict[str, Any] = {
        "experiment": "exp3-partitioned",
        "k": k,
        "repair": int(repair),
        "members": len(doc["members"]),
        "seed": int(seed),
        "variant": variant,
        "n_tasks": problem.n_tasks,
        "tasks_solved": int(solved.sum()),
        "all_solved": bool(solved.all()),
        "wall_time_s": wall,
        "compile_s": compile_s,
        "workers": workers,
        "precision": precision,
        "n": config.n,
        "n_restarts": config.n_restarts,
        "n_iter": config.n_iter,
        "early_break": config.early_break,
        "t_max": problem.tasks.t_max,
        "per_member": rows,
        "path": {k_: v for k_, v in ratios.items() if k_ != "per_task"},
        "verify_ok": not failures,
        "verify_failures": failures,
        "machine": machine_info(),
    }
    write_json(out / "summary.json", summary)
    if not quiet:
        tr = summary["path"]["total_ratio"]
        print(
            f"exp3 partitioned (k={k}, {len(doc['members'])} members, {variant}): {summary['tasks_solved']}/"
            f"{problem.n_tasks} tasks in {wall:.1f} s; path {tr if tr is None else round(tr, 3)}x the lower "
            f"bound; verify {'ok' if not failures else 'FAILED'}; wrote {out}",
            flush=True,
        )
    return summary
