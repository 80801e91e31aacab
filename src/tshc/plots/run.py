"""``tshc plot DIR``: the figures of a run from its ``controller.json`` and ``log.jsonl``.

Every figure comes from a float64 re-simulation of the controller file's theta with the engine's own arithmetic
(``tshc.engine.trajectories``). Kinematic bicycle: all tasks' paths (``trajectories.png``, paper Fig. 5 left) and
the solved task with the longest path, forward and reverse segments coloured (``longest_task.png``, Figs. 5-6).
and every state and applied control (speed, steering) against time (``time_series.png``: every task when there are
at most 10, else that longest one). Cart-pole: pole angle, cart position and force against time for every task
(``cartpole.png``). Any other plant: every state and applied control against time (``time_series.png``). All:
``learning_curve.png`` (tasks solved by i* per iteration) when ``log.jsonl`` is there.
"""

from __future__ import annotations

import json
import math
import os
from pathlib import Path
from typing import Any

import numpy as np

from tshc.files.controller_file import problem_from_dict, read_controller
from tshc.plots.figures import new_axes_column
from tshc.problem import Problem
from tshc.problem.rewards import wrap_angle
from tshc.problem.tasks import DEG

#: the figures of :func:`plot_run` per plant, as ``tshc plot --help`` lists them
FIGURES_HELP = (
    "Bicycle: trajectories.png, longest_task.png; cart-pole: cartpole.png (angle, position, force against time); "
    "both: learning_curve.png."
)


def read_log(path: Path) -> list[dict]:
    """The rows of a ``log.jsonl`` (blank lines skipped); ValueError naming the line when one is not JSON."""
    rows = []
    for k, line in enumerate(path.read_text(encoding="utf-8").splitlines(), start=1):
        if not line.strip():
            continue
        try:
            row = json.loads(line)
        except json.JSONDecodeError as e:
            raise ValueError(f"{path}:{k}: not a JSON line ({e.msg})") from None
        if not isinstance(row, dict) or not {"restart", "iteration", "n_tasks_star"} <= set(row):
            raise ValueError(f"{path}:{k}: a log row needs restart, iteration and n_tasks_star")
        rows.append(row)
    return rows


def plot_time_series(trajs: list[dict], problem: Problem, path: str | os.PathLike) -> Path:
    """:func:`time_series_figure` as a PNG."""
    fig = time_series_figure(trajs, problem)
    fig.savefig(path, dpi=120)
    return Path(path)


def time_series_figure(
    trajs: list[dict], problem: Problem, axes: Any = None, task_indices: list[int] | None = None
) -> Any:
    """Any plant: every state and every applied control against time [s], one panel each (named after the
    plant's states and channels; the bicycle's heading and steering in degrees, speed in km/h), one line per task,
    the goal of each task dotted. Draws into ``n_state + n_control`` given axes or a new figure. ``trajs`` are the
    tasks ``task_indices`` of ``problem`` (default: all, in order)."""
    task_indices = list(range(len(trajs))) if task_indices is None else list(task_indices)
    plant = problem.plant
    ns, nc = plant.n_state, plant.n_control
    ts = problem.model.ts
    fig, axes = new_axes_column(ns + nc, axes, (8, 1.6 * (ns + nc) + 1))
    unit = _display_units(problem)
    for k, tr in zip(task_indices, trajs, strict=True):
        st = tr["states"]
        t = np.arange(len(st)) * ts
        label = f"task {k}: {'solved' if tr['solved'] else 'not solved'}"
        for i in range(ns):
            f, _ = unit[plant.states[i]]
            line = axes[i].plot(t, st[:, i] * f, lw=0.9, label=label if i == 0 else None)[0]
            axes[i].axhline(problem.tasks[k].goal[i] * f, color=line.get_color(), ls=":", lw=0.6)
        for c in range(nc):
            f, _ = unit[f"control:{plant.controls[c].name}"]
            axes[ns + c].step(t[1:], tr["controls"][:, c] * f, where="pre", lw=0.8)
    for i, name in enumerate(plant.states):
        axes[i].set_ylabel(f"{name}{unit[name][1]}")
    for c, ch in enumerate(plant.controls):
        axes[ns + c].set_ylabel(f"{ch.name} (applied){unit[f'control:{ch.name}'][1]}")
    axes[-1].set_xlabel("time [s]")
    if len(trajs) <= 20:
        axes[0].legend(fontsize=6, loc="best", ncol=2)
    for ax in axes:
        ax.grid(True, alpha=0.3)
    fig.suptitle(f"{plant.name}: {sum(t['solved'] for t in trajs)}/{len(trajs)} tasks solved", fontsize=10)
    fig.tight_layout()
    return fig


def _display_units(problem: Problem) -> dict[str, tuple[float, str]]:
    """Factor and label suffix per state and control (``control:<name>``): the bicycle's angles in degrees and
    speeds in km/h, everything else as the plant states it (SI)."""
    out: dict[str, tuple[float, str]] = {}
    plant = problem.plant
    for name in plant.states:
        out[name] = (1.0, "")
    for ch in plant.controls:
        out[f"control:{ch.name}"] = (1.0, "")
    if problem.model_name == "kinematic_bicycle":
        out.update({"x": (1.0, " [m]"), "y": (1.0, " [m]"), "psi": (1 / DEG, " [deg]"), "v": (3.6, " [km/h]")})
        out.update({"control:v": (3.6, " [km/h]"), "control:delta": (1 / DEG, " [deg]")})
    return out


def plot_cartpole(trajs: list[dict], problem: Problem, path: str | os.PathLike) -> Path:
    """:func:`cartpole_figure` as a PNG."""
    fig = cartpole_figure(trajs, problem)
    fig.savefig(path, dpi=120)
    return Path(path)


def cartpole_figure(trajs: list[dict], problem: Problem, axes: Any = None) -> Any:
    """Pole angle [deg] (wrapped, with the goal band), cart position [m] (with the track limits) and applied
    force [N] against time [s], one line per task; into three given axes or a new figure."""
    ts = problem.model.ts
    fig, axes = new_axes_column(3, axes, (8, 7.5))
    for k, tr in enumerate(trajs):
        st = tr["states"]
        t = np.arange(len(st)) * ts
        ang = np.array([wrap_angle(a) for a in st[:, 2]]) / DEG
        label = f"task {k}: start {st[0, 2] / DEG:g} deg, {'solved' if tr['solved'] else 'not solved'}"
        axes[0].plot(t, ang, lw=1, label=label)
        axes[1].plot(t, st[:, 0], lw=1)
        axes[2].plot(t[1:], tr["controls"][:, 0], lw=0.8)
    band = problem.tasks[0].tolerance["angle"] / DEG
    for s in (-band, band):
        axes[0].axhline(s, color="k", ls=":", lw=0.8)
    for s in (-problem.model.track_limit, problem.model.track_limit):
        axes[1].axhline(s, color="r", ls=":", lw=0.8)
    axes[0].set_ylabel("pole angle [deg]")
    axes[1].set_ylabel("cart position [m]")
    axes[2].set_ylabel("force [N]")
    axes[2].set_xlabel("time [s]")
    axes[0].legend(fontsize=7, loc="best")
    for ax in axes:
        ax.grid(True, alpha=0.3)
    fig.tight_layout()
    return fig


def plot_run(run_dir: str | os.PathLike, out_dir: str | os.PathLike | None = None) -> dict[str, Path]:
    """Write the figures of the run in ``run_dir`` into ``out_dir`` (default ``run_dir``); returns name -> path.

    Raises FileNotFoundError without ``controller.json``, ValueError for an invalid controller file or log, and
    ImportError without matplotlib.
    """
    from tshc.engine import trajectories
    from tshc.plots import figures as plots

    run_dir = Path(run_dir)
    out = Path(out_dir) if out_dir is not None else run_dir
    ctrl = run_dir / "controller.json"
    if not ctrl.is_file():
        raise FileNotFoundError(f"{ctrl} does not exist; DIR must be the --out of tshc train or reproduce")
    problem, theta = problem_from_dict(read_controller(ctrl))
    rows = read_log(run_dir / "log.jsonl") if (run_dir / "log.jsonl").is_file() else []
    plots.new_axes()  # fail early (ImportError) before any simulation
    out.mkdir(parents=True, exist_ok=True)
    trajs = trajectories(problem, theta)
    files: dict[str, Path] = {}
    n_ok = sum(t["solved"] for t in trajs)
    if problem.model_name == "cartpole":
        files["cartpole"] = plot_cartpole(trajs, problem, out / "cartpole.png")
    elif problem.model_name != "kinematic_bicycle":
        files["time_series"] = plot_time_series(trajs, problem, out / "time_series.png")
    else:
        heads = [t.goal[2] / DEG for t in problem.tasks]
        files["trajectories"] = plots.plot_trajectories(
            trajs, heads, out / "trajectories.png", f"{n_ok}/{len(trajs)} tasks solved", [t.goal for t in problem.tasks]
        )
        solved = [k for k, t in enumerate(trajs) if t["solved"]] or list(range(len(trajs)))
        k = max(solved, key=lambda i: (-trajs[i]["path_length"], trajs[i]["steps"]))
        tr = trajs[k]
        length = -tr["path_length"] if math.isfinite(tr["path_length"]) else math.nan
        files["longest_task"] = plots.plot_task(
            tr,
            out / "longest_task.png",
            f"task {k} (goal heading {heads[k]:g} deg): {length:.1f} m, {tr['steps']} steps"
            f"{'' if tr['solved'] else ', not solved'}",
            direction=True,
            goal=problem.tasks[k].goal,
        )
        # speed and steering (and the states) against time: every task when there are few, else the longest one
        few = len(trajs) <= plots.DISCRETE_TASKS
        fig = time_series_figure(trajs if few else [tr], problem, task_indices=None if few else [k])
        fig.savefig(out / "time_series.png", dpi=120)
        files["time_series"] = out / "time_series.png"
    if rows:
        files["learning_curve"] = plots.plot_learning_curve(rows, problem.n_tasks, out / "learning_curve.png")
    return files
