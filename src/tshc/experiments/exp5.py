"""Experiment 5 (ours): when is the kinematic bicycle enough? Kinematic against dynamic single-track training.

The paper's first item of future work is "system models of various complexity (e.g., kinematic vs. dynamic
vehicle models)". Both models here share one vehicle (CommonRoad vehicle 2, wheelbase 2.58 m) and one set of
actuator windows (semantics §2), so one network runs on both:

- (a) the Experiment 3 heading grid, 19 tasks (0, 10, ..., 180 deg), at walking speed (constant-margin VVC of
  5 km/h around the goal speed 0): the sanity row, where the models should agree;
- (b) manoeuvres where dynamics matter: a 3.5 m lane change at 60, 80 and 100 km/h, completed 4 s after the start
  and ending aligned with the lane at the entry speed (0.2 m, 1 deg, 2 km/h), and a 90 deg turn entered at
  30 km/h (goal 15 m ahead and 15 m to the left, heading 90 deg, 30 km/h); one network for all four.

For each task set: train on the kinematic bicycle, then run theta* unchanged on single_track (model mismatch:
which tasks still pass, the miss distance); and train on single_track directly. Reported per run: tasks solved,
wall time, path, peak lateral acceleration, rollout throughput; figures of both trajectories per task.

:func:`reproduce` writes one directory per run (``<set>_<model>[_<features>]/controller.json``, certified by
``tshc verify``), ``summary.json`` and the figures ``fig_grid.png``, ``fig_dyn.png`` (one panel per task).
"""

from __future__ import annotations

import copy
import math
import os
import time
from pathlib import Path
from typing import Any

import numpy as np

from tshc.files.controller_file import controller_dict, evaluate_float64, verify, write_controller
from tshc.files.runfiles import (
    announcer,
    finite_or_none,
    jsonl_log,
    machine_info,
    path_m,
    prepare_out,
    warm_up,
    write_json,
)
from tshc.plants import single_track as st
from tshc.problem import Problem
from tshc.problem.constraints import VVC
from tshc.problem.features import Features
from tshc.problem.networks import MLP
from tshc.problem.tasks import DEG, KMH, Task, TaskSet, bicycle_tolerance, heading_grid
from tshc.search.algorithm import SigmaRule, TSHCConfig
from tshc.search.runner import run_tshc

CONFIG: dict[str, Any] = {
    # one vehicle for both models: CommonRoad vehicle 2 with these controller windows (semantics §2)
    "vehicle": 2,
    "windows": {
        "ts": 0.01,
        "v_min": -10.0 * KMH,
        "v_max": 110.0 * KMH,
        "dv_min": -4.0,  # m/s^2, the bicycle's defaults (semantics §1)
        "dv_max": 2.5,
        "delta_min": -35.0 * DEG,
        "delta_max": 35.0 * DEG,
        "ddelta_min": -0.4,  # rad/s: CommonRoad's steering-rate limit (the bicycle's 60 deg/s exceeds it)
        "ddelta_max": 0.4,
    },
    "grid": {  # (a): Experiment 3's problem on a 10 deg grid
        "step_deg": 10.0,
        "eps": [0.25, 1.0, 5.0],  # m, deg, km/h
        "vvc_margin_kmh": 5.0,
        "t_max": 4000,
        "features": "goal_delta_steer",
        "scale": [0.05, 0.05, math.pi, 5.0 * KMH],
        "layers": [5, 8, 2],
        "reward": "sparse",
        "sigma": {"mode": "random", "lo": 10.0, "hi": 1000.0, "per": "iteration"},
        "n_restarts": 3,
        "n_iter": 20,
        "n": 200,
        "early_break": True,
    },
    "dyn": {  # (b): lane changes and a turn, one network
        "lane_kmh": [60.0, 80.0, 100.0],
        "lane_width_m": 3.5,
        "lane_time_s": 4.0,  # the goal lies v0 x 4 s ahead
        "turn_kmh": 30.0,
        "turn_radius_m": 15.0,
        "eps": [0.2, 1.0, 2.0],  # m, deg, km/h
        "vvc_margin_kmh": 5.0,
        "t_max_factor": 1.5,  # horizon of each task: 1.5 x its nominal duration (4 s; the arc at entry speed)
        "features": "goal_delta_steer",
        "scale": [100.0, 1.0, 0.25, 5.0 * KMH],
        "layers": [5, 8, 2],
        "reward": "rich",
        "rich_weights": {"x": 0.0, "y": 1.0, "psi": 10.0, "v": 1.0},
        "sigma": {"mode": "random", "lo": 0.01, "hi": 1.0, "per": "iteration"},
        "n_restarts": 3,
        "n_iter": 60,
        "n": 200,
        "early_break": True,
    },
    "precision": "float32",  # search only; every reported figure is a float64 re-simulation
}


def vehicle_params(cfg: dict | None = None) -> st.SingleTrackParams:
    """single_track parameters of the experiment (CommonRoad vehicle ``CONFIG['vehicle']``, its windows)."""
    cfg = CONFIG if cfg is None else cfg
    return st.vehicle(cfg["vehicle"], **cfg["windows"])


def grid_tasks(sec: dict, t_max: int | None = None) -> TaskSet:
    """(a) as kinematic-bicycle tasks: (0, 0, 0, 0) -> (0, 0, psi_goal, 0) every ``step_deg``."""
    tol = bicycle_tolerance(*sec["eps"])
    return heading_grid(step_deg=sec["step_deg"], lo_deg=0.0, hi_deg=180.0, tolerance=tol, t_max=t_max or sec["t_max"])


def dyn_tasks(sec: dict, t_max: int | None = None) -> tuple[list[Task], list[str]]:
    """(b) as kinematic-bicycle tasks (rear-axle poses) and their names."""
    tol = bicycle_tolerance(*sec["eps"])
    ts = CONFIG["windows"]["ts"]

    def horizon(seconds: float) -> int:  # t_max_factor x the nominal duration (the rich reward sums every step)
        return int(t_max) if t_max else int(round(sec["t_max_factor"] * seconds / ts))

    tasks, names = [], []
    for kmh in sec["lane_kmh"]:
        v, T = kmh * KMH, sec["lane_time_s"]
        tasks.append(Task((0.0, 0.0, 0.0, v), (v * T, sec["lane_width_m"], 0.0, v), tol, horizon(T)))
        names.append(f"lane_{kmh:g}")
    v, r = sec["turn_kmh"] * KMH, sec["turn_radius_m"]
    tasks.append(Task((0.0, 0.0, 0.0, v), (r, r, math.pi / 2, v), tol, horizon(math.pi / 2 * r / v)))
    names.append(f"turn_{sec['turn_kmh']:g}")
    return tasks, names


def _rich(sec: dict, model: str) -> tuple[float, ...] | None:
    if sec["reward"] != "rich":
        return None
    w = sec["rich_weights"]
    if model == "kinematic_bicycle":
        return (w["x"], w["y"], w["psi"], w["v"])
    return (w["x"], w["y"], 0.0, w["v"], w["psi"], 0.0, 0.0)


def build_problem(which: str, model: str, features: str | None = None, cfg: dict | None = None, **over) -> Problem:
    """The problem of task set ``which`` (``grid`` or ``dyn``) on ``model`` (``kinematic_bicycle`` or
    ``single_track``). ``features``: a single_track feature vector (default: the twin of the set's bicycle one;
    ``st_goal_delta_dyn`` adds yaw rate and slip angle). ``over``: ``t_max``, ``layers`` for quick variants."""
    cfg = CONFIG if cfg is None else cfg
    sec = cfg[which]
    tasks = grid_tasks(sec, over.get("t_max")) if which == "grid" else dyn_tasks(sec, over.get("t_max"))[0]
    layers = tuple(over.get("layers", sec["layers"]))
    sp = vehicle_params(cfg)
    vvc = VVC("constant_margin", margin=sec["vvc_margin_kmh"] * KMH)
    kin = Problem(
        tasks=TaskSet(tasks),
        network=MLP(layers),
        features=Features(sec["features"], tuple(sec["scale"])),
        model=st.kinematic_twin(sp),
        vvc=vvc,
        reward=sec["reward"],
        rich_weights=_rich(sec, "kinematic_bicycle"),
    )
    if model == "kinematic_bicycle":
        if features is not None:
            raise ValueError(f"features: {features!r} is for single_track; the bicycle uses {sec['features']}")
        return kin
    if model != "single_track":
        raise ValueError(f"model: {model!r} is not one of kinematic_bicycle, single_track")
    dyn = st.on_single_track(kin, sp)
    if features is None or features == dyn.features.name:
        return Problem(**{**_fields(dyn), "rich_weights": _rich(sec, "single_track")})
    if features != "st_goal_delta_dyn":
        raise ValueError(f"features: {features!r} is not one of {dyn.features.name}, st_goal_delta_dyn")
    scale = tuple(sec["scale"]) + tuple(st.PLANT.features["st_goal_delta_dyn"].scale[4:])
    net = MLP((7,) + layers[1:])
    return Problem(
        **{**_fields(dyn), "features": Features(features, scale), "network": net, "rich_weights": _rich(sec, model)}
    )


def _fields(p: Problem) -> dict:
    return {k: getattr(p, k) for k in ("tasks", "network", "features", "model", "vvc", "reward", "model_name")}


def build_config(which: str, cfg: dict | None = None, **over) -> TSHCConfig:
    """TSHC settings of task set ``which``; ``over``: n, n_restarts, n_iter (quick runs)."""
    sec = (CONFIG if cfg is None else cfg)[which]
    s = sec["sigma"]
    return TSHCConfig(
        n_restarts=int(over.get("n_restarts") or sec["n_restarts"]),
        n_iter=int(over.get("n_iter") or sec["n_iter"]),
        n=int(over.get("n") or sec["n"]),
        sigma=SigmaRule(mode=s["mode"], lo=s["lo"], hi=s["hi"], per=s["per"]),
        early_break=bool(sec["early_break"]),
    )


# ------------------------------------------------------------------------------------------------ measures
def course_and_lateral(states: np.ndarray, model: str, ts: float) -> tuple[np.ndarray, np.ndarray]:
    """Rear-axle-equivalent path (x, y) [steps+1, 2] and the lateral acceleration [steps] = speed x rate of the
    course angle (heading plus slip angle on single_track), by differences of the simulated states."""
    if model == "kinematic_bicycle":
        xy, course, v = states[:, 0:2], states[:, 2], states[:, 3]
    else:
        xy, course, v = states[:, 0:2], states[:, 4] + states[:, 6], states[:, 3]
    a_lat = v[1:] * np.diff(course) / ts
    return xy, a_lat


def task_measures(traj: dict, task: Task, model: str, ts: float) -> dict:
    """Solved, steps, path, peak |a_lat|, the end state's distance and heading error to the goal, and the finish
    line: where the path first crosses the line through the goal perpendicular to the goal heading, the lateral
    offset along it and the heading error there (None when it never crosses; the lane change's lateral error)."""
    states = traj["states"]
    xy, a_lat = course_and_lateral(states, model, ts)
    ih = 2 if model == "kinematic_bicycle" else 4
    gx, gy, gpsi = task.goal[0], task.goal[1], task.goal[ih]
    c, s = math.cos(gpsi), math.sin(gpsi)
    along = (xy[:, 0] - gx) * c + (xy[:, 1] - gy) * s
    lateral = -(xy[:, 0] - gx) * s + (xy[:, 1] - gy) * c
    cross = np.nonzero((along[:-1] < 0.0) & (along[1:] >= 0.0))[0]
    lat_err = head_err = None
    if len(cross):
        k = int(cross[0])
        f = -along[k] / (along[k + 1] - along[k])
        lat_err = float(lateral[k] + f * (lateral[k + 1] - lateral[k]))
        head_err = math.degrees(math.remainder(float(states[k + 1, ih]) - gpsi, 2 * math.pi))
    end = states[-1]
    return {
        "solved": bool(traj["solved"]),
        "steps": int(traj["steps"]),
        "path_m": path_m(traj["path_length"]),
        "peak_lat_acc": float(np.max(np.abs(a_lat))) if len(a_lat) else 0.0,
        "end_distance_m": float(math.hypot(end[0] - gx, end[1] - gy)),
        "end_heading_err_deg": math.degrees(math.remainder(float(end[ih]) - gpsi, 2 * math.pi)),
        "finish_lateral_err_m": lat_err,
        "finish_heading_err_deg": head_err,
    }


def rear_axle_path(states: np.ndarray, model: str, params: st.SingleTrackParams) -> np.ndarray:
    """The rear axle's (x, y) [steps+1, 2]: the bicycle's reference point, on single_track CoG - lr (cos, sin)
    psi, so both models' paths are drawn and compared at the same point of the car."""
    if model == "kinematic_bicycle":
        return states[:, 0:2]
    psi = states[:, 4]
    return np.stack([states[:, 0] - params.b * np.cos(psi), states[:, 1] - params.b * np.sin(psi)], axis=1)


def path_gap(a: np.ndarray, b: np.ndarray) -> float:
    """Largest distance [m] from a point of path ``a`` to the nearest point of path ``b`` (both [n, 2])."""
    d = np.hypot(a[:, None, 0] - b[None, :, 0], a[:, None, 1] - b[None, :, 1])
    return float(d.min(axis=1).max())


def throughput(which: str, n: int = 64, repeat: int = 3, precision: str = "float32", seed: int = 0) -> dict:
    """Rollout steps per second of the same random networks on both models for task set ``which`` (kernels
    compiled beforehand; best of ``repeat``), and the ratio kinematic / dynamic."""
    from tshc.engine import evaluate

    out: dict[str, Any] = {"tasks": which, "candidates": n, "precision": precision, "repeat": repeat}
    pk = build_problem(which, "kinematic_bicycle")
    thetas = np.random.default_rng(seed).normal(0.0, 0.5, (n, pk.n_params))
    for model in ("kinematic_bicycle", "single_track"):
        pr = build_problem(which, model)
        evaluate(pr, thetas[:1], "numba", precision)  # compile
        best = math.inf
        for _ in range(repeat):
            t0 = time.perf_counter()
            res = evaluate(pr, thetas, "numba", precision)
            best = min(best, time.perf_counter() - t0)
        steps = int(res.steps.sum())
        out[model] = {"rollout_steps": steps, "seconds": best, "steps_per_s": steps / best}
    out["ratio_kinematic_over_dynamic"] = out["kinematic_bicycle"]["steps_per_s"] / out["single_track"]["steps_per_s"]
    return out


#: the runs of :func:`reproduce`: (task set, training model, single_track feature vector or None)
RUNS = (
    ("grid", "kinematic_bicycle", None),
    ("grid", "single_track", None),
    ("dyn", "kinematic_bicycle", None),
    ("dyn", "single_track", None),
    ("dyn", "single_track", "st_goal_delta_dyn"),
)
PARTS = ("grid", "dyn")


def run_name(which: str, model: str, features: str | None) -> str:
    tag = {"kinematic_bicycle": "kin", "single_track": "st"}[model]
    return f"{which}_{tag}" + ("_dynfeat" if features else "")


def task_names(which: str, cfg: dict | None = None) -> list[str]:
    cfg = CONFIG if cfg is None else cfg
    if which == "grid":
        return [f"psi_{t.goal[2] / DEG:g}" for t in grid_tasks(cfg["grid"])]
    return dyn_tasks(cfg["dyn"])[1]


def train_run(
    out: Path, which: str, model: str, features: str | None, seed: int, precision: str, quiet: bool, **over
) -> dict:
    """Train one run, write its certified controller file and log; returns its summary row (with theta)."""
    from tshc.engine import trajectories

    name = run_name(which, model, features)
    run_dir = out / name
    run_dir.mkdir(parents=True, exist_ok=True)
    problem = build_problem(which, model, features)
    config = build_config(which, **over)
    compile_s = warm_up(build_problem(which, model, features, t_max=2), "numba", precision)
    with jsonl_log(run_dir / "log.jsonl") as log:  # progress lines: the tshc.progress logger of run_tshc
        result = run_tshc(problem, config, seed, precision=precision, callback=log)
    theta = result.theta if result.theta is not None else np.zeros(problem.n_params)
    training = {
        "experiment": "exp5",
        "run": name,
        "seed": int(seed),
        "config": {which: copy.deepcopy(CONFIG[which]), "vehicle": CONFIG["vehicle"], "tshc": config.to_dict()},
        "precision": precision,
        "wall_time_s": result.wall_time_s,
        "history": "log.jsonl",
    }
    doc = controller_dict(problem, theta, training=training)  # float64 re-simulation
    write_controller(run_dir / "controller.json", doc)
    failures = verify(doc)
    trajs = trajectories(problem, theta)
    params = problem.model if model == "single_track" else vehicle_params()
    ts = float(problem.model.ts)
    per_task = [task_measures(tr, t, model, ts) for tr, t in zip(trajs, problem.tasks, strict=True)]
    row: dict[str, Any] = {
        "run": name,
        "tasks": which,
        "trained_on": model,
        "features": problem.features.name,
        "layers": list(problem.network.layers),
        "controller": f"{name}/controller.json",
        "tasks_solved": int(sum(1 for t in doc["tasks"] if t["result"]["solved"])),
        "n_tasks": problem.n_tasks,
        "wall_time_s": result.wall_time_s,
        "compile_s": compile_s,
        "rollout_steps": int(result.rollout_steps),
        "rollout_steps_per_s": result.rollout_steps / result.wall_time_s if result.wall_time_s > 0 else None,
        "verify_ok": not failures,
        "verify_failures": failures,
        "per_task": per_task,
        "_theta": theta,
        "_paths": [rear_axle_path(tr["states"], model, params) for tr in trajs],
    }
    if model == "kinematic_bicycle":  # model mismatch: theta* unchanged on single_track
        pst = build_problem(which, "single_track")
        tst = trajectories(pst, theta)
        mm = [task_measures(tr, t, "single_track", ts) for tr, t in zip(tst, pst.tasks, strict=True)]
        paths_st = [rear_axle_path(tr["states"], "single_track", pst.model) for tr in tst]
        for m, a, b in zip(mm, row["_paths"], paths_st, strict=True):
            m["path_gap_to_kinematic_m"] = path_gap(b, a)
        res = evaluate_float64(pst, theta[None])
        assert [bool(s) for s in res.solved[0]] == [m["solved"] for m in mm]
        row["on_single_track"] = {"tasks_solved": int(sum(m["solved"] for m in mm)), "per_task": mm}
        row["_paths_st"] = paths_st
    return row


def write_figures(out: Path, which: str, rows: list[dict]) -> str:
    """One panel per task: the rear-axle paths of every run of task set ``which`` (the kinematic controller on
    both models, the single_track-trained ones), the goal marked; unsolved paths dashed."""
    from matplotlib.figure import Figure

    names = task_names(which)
    goals = grid_tasks(CONFIG["grid"]) if which == "grid" else dyn_tasks(CONFIG["dyn"])[0]
    ncol = 5 if which == "grid" else 2
    nrow = math.ceil(len(names) / ncol)
    fig = Figure(figsize=(3.4 * ncol, 3.0 * nrow))
    axes = fig.subplots(nrow, ncol, squeeze=False)
    styles = []
    for r in rows:
        if r["trained_on"] == "kinematic_bicycle":
            styles.append((r["_paths"], [t["solved"] for t in r["per_task"]], "C0", "kinematic ctrl on kinematic"))
            styles.append(
                (r["_paths_st"], [t["solved"] for t in r["on_single_track"]["per_task"]], "C3", "kinematic ctrl on ST")
            )
        else:
            lab = "ST ctrl on ST" + (" (+r, beta)" if r["features"] == "st_goal_delta_dyn" else "")
            col = "C2" if r["features"] != "st_goal_delta_dyn" else "C1"
            styles.append((r["_paths"], [t["solved"] for t in r["per_task"]], col, lab))
    for k, name in enumerate(names):
        ax = axes[k // ncol][k % ncol]
        for paths, solved, col, lab in styles:
            p = paths[k]
            ax.plot(p[:, 0], p[:, 1], color=col, lw=0.9, ls="-" if solved[k] else "--", label=lab)
        g = goals[k].goal
        ax.plot([g[0]], [g[1]], "k+", ms=8)
        ax.set_title(name, fontsize=9)
        ax.set_aspect("equal", adjustable="datalim")
        ax.grid(True, alpha=0.3)
        ax.tick_params(labelsize=7)
    for k in range(len(names), nrow * ncol):
        axes[k // ncol][k % ncol].axis("off")
    handles, labels = axes[0][0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="lower center", ncol=4, fontsize=8)
    fig.suptitle(f"Experiment 5 ({which}): rear-axle paths, solved solid, unsolved dashed, goal +", fontsize=10)
    fig.tight_layout(rect=(0, 0.05, 1, 0.97))
    fname = f"fig_{which}.png"
    fig.savefig(out / fname, dpi=110)
    return fname


def reproduce(
    out_dir: str | os.PathLike,
    seed: int = 0,
    parts: tuple[str, ...] | list[str] = PARTS,
    quiet: bool = False,
    overwrite: bool = False,
    figures: bool = True,
    precision: str | None = None,
    *,
    n: int | None = None,
    n_restarts: int | None = None,
    n_iter: int | None = None,
    bench_candidates: int = 64,
) -> dict:
    """Run Experiment 5 (module doc) and write ``<run>/controller.json`` + ``log.jsonl`` per run, summary.json and
    ``fig_grid.png`` / ``fig_dyn.png``. ``n``, ``n_restarts``, ``n_iter`` shrink the search (quick checks)."""
    bad = [p for p in parts if p not in PARTS]
    if bad or not parts:
        raise ValueError(f"parts: {list(parts)} must be a non-empty subset of {', '.join(PARTS)}")
    out = prepare_out(out_dir, overwrite, marker="summary.json")
    precision = CONFIG["precision"] if precision is None else precision
    t0 = time.perf_counter()
    summary: dict[str, Any] = {"experiment": "exp5", "seed": int(seed), "vehicle": CONFIG["vehicle"], "runs": []}
    summary["config"] = {k: copy.deepcopy(CONFIG[k]) for k in ("vehicle", "windows", *parts)}
    say = announcer(quiet)
    summary["figures"] = {}
    summary["throughput"] = {}
    for which in parts:
        rows = []
        for w, model, feat in RUNS:
            if w != which:
                continue
            say(f"exp5: {run_name(w, model, feat)} ...")
            row = train_run(out, w, model, feat, seed, precision, quiet, n=n, n_restarts=n_restarts, n_iter=n_iter)
            rows.append(row)
            mm = row.get("on_single_track")
            extra = f", on single_track {mm['tasks_solved']}/{row['n_tasks']}" if mm else ""
            say(
                f"exp5: {row['run']}: {row['tasks_solved']}/{row['n_tasks']} solved in {row['wall_time_s']:.1f} s"
                f"{extra}; verify {'ok' if row['verify_ok'] else 'FAILED'}"
            )
        names = task_names(which)
        if figures:
            summary["figures"][which] = write_figures(out, which, rows)
        for row in rows:
            for key in ("per_task",):
                for nm, t in zip(names, row[key], strict=True):
                    t["task"] = nm
            if "on_single_track" in row:
                for nm, t in zip(names, row["on_single_track"]["per_task"], strict=True):
                    t["task"] = nm
            summary["runs"].append({k: v for k, v in row.items() if not k.startswith("_")})
        summary["throughput"][which] = throughput(which, n=bench_candidates, precision=precision, seed=seed)
    summary["total_s"] = time.perf_counter() - t0
    summary["verify_ok"] = all(r["verify_ok"] for r in summary["runs"])
    summary["machine"] = machine_info()
    for r in summary["runs"]:
        for t in r["per_task"] + (r.get("on_single_track") or {}).get("per_task", []):
            for k, v in t.items():
                if isinstance(v, float):
                    t[k] = finite_or_none(v)
    write_json(out / "summary.json", summary)
    return summary


def run_line(r: dict) -> str:
    """The line ``tshc reproduce exp5`` prints for one run of the summary: tasks solved, seconds, throughput and,
    for a kinematic run, the tasks its controller solves on the dynamic model."""
    mm = r.get("on_single_track")
    extra = f"  on single_track {mm['tasks_solved']}/{r['n_tasks']}" if mm else ""
    return (
        f"{r['run']:18s} {r['tasks_solved']:3d}/{r['n_tasks']} solved  {r['wall_time_s']:7.1f} s  "
        f"{(r['rollout_steps_per_s'] or 0) / 1e6:6.2f} M steps/s{extra}"
    )


#: ``tshc verify FILE --plant-model MODEL``: the plants a controller file's theta runs on unchanged (model mismatch)
PLANT_MODELS = ("single_track",)
PLANT_MODEL_HELP = (
    "Instead of checking the claims, run a kinematic_bicycle controller unchanged on this plant (model "
    "mismatch) and report each task; exit 0."
)
VEHICLE_HELP = "With --plant-model single_track: the CommonRoad vehicle (the file's time step and windows are kept)."


def on_plant_model(doc: dict, plant_model: str, vehicle: int, backend: str) -> tuple[Problem, Problem, Any, Any]:
    """A controller file's theta on ``plant_model`` (one of ``PLANT_MODELS``; the CommonRoad ``vehicle`` with the
    file's time step and channel windows), task by task, in float64: ``(problem, other, on_problem, on_other)``,
    the file's problem, the same tasks on the other model and both results. ValueError when the file's plant
    cannot run there."""
    from tshc.files.controller_file import problem_from_dict

    if plant_model not in PLANT_MODELS:
        raise ValueError(f"plant_model: {plant_model!r} is not one of {', '.join(PLANT_MODELS)}")
    problem, theta = problem_from_dict(doc)
    keep = ("ts", "v_min", "v_max", "dv_min", "dv_max", "delta_min", "delta_max", "ddelta_min", "ddelta_max")
    params = (
        st.vehicle(vehicle, **{k: getattr(problem.model, k) for k in keep})
        if hasattr(problem.model, "wheelbase")
        else None
    )
    other = st.on_single_track(problem, params)
    engine = "numba" if backend == "auto" else backend
    return problem, other, evaluate_float64(problem, theta[None], engine), evaluate_float64(other, theta[None], engine)
