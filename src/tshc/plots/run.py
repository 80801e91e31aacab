"""``tshc plot DIR``: the figures of a run from its ``controller.json`` and ``log.jsonl``.

Every figure comes from a float64 re-simulation of the controller file's theta with the engine's own arithmetic
(``tshc.engine.trajectories``). A plant that declares its own figures (``Plant.figures``): each as ``NAME.png``.
Otherwise a plant with ``pose_states``: all tasks' paths (``trajectories.png``, paper Fig. 5 left), the solved task
with the longest path, forward and reverse segments coloured (``longest_task.png``, Figs. 5-6), and every state
and applied control against time (``time_series.png``: every task when there are at most 10, else that longest
one); a plant with ``workspace_states``: every task's path in the plane of those two states
(``trajectories.png``) and ``time_series.png``; any other plant: every state and applied control against time
(``time_series.png``). In ``time_series.png`` an angle state (``Plant.angles``) is drawn within half a turn of
its task's goal, ``goal + wrap(angle - goal)``, so a swing-up that ends upright ends on its goal line. All:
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
from tshc.plants import UNITS
from tshc.plots.figures import new_axes_column
from tshc.problem import Problem
from tshc.problem.tasks import DEG

#: the figures of :func:`plot_run` per plant, as ``tshc plot --help`` lists them
FIGURES_HELP = (
    "A plant's own figures under their names (Plant.figures); else, for a plant with pose states, "
    "trajectories.png, longest_task.png and time_series.png, for a plant with workspace states trajectories.png "
    "(the path in those two states) and time_series.png, and for any other plant time_series.png (angles within "
    "half a turn of the goal); learning_curve.png when the run has a log.jsonl."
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


def _with_breaks(t: np.ndarray, values: np.ndarray, goal: float) -> tuple[np.ndarray, np.ndarray]:
    """An angle's samples drawn within half a turn of ``goal``: ``goal + wrap(value - goal)``, in [goal - pi,
    goal + pi), and the time axis, each with a NaN inserted where the drawn angle jumps by a turn (so no line
    crosses the panel)."""
    d = np.asarray(values, dtype=np.float64) - goal
    w = goal + d - 2.0 * math.pi * np.floor((d + math.pi) / (2.0 * math.pi))
    jumps = np.flatnonzero(np.abs(np.diff(w)) > math.pi) + 1
    return np.insert(np.asarray(t, dtype=np.float64), jumps, np.nan), np.insert(w, jumps, np.nan)


def time_series_figure(
    trajs: list[dict], problem: Problem, axes: Any = None, task_indices: list[int] | None = None
) -> Any:
    """Any plant: every state and every applied control against time [s], one panel each (named after the
    plant's states and channels; the bicycle's heading and steering in degrees, speed in km/h), one line per task,
    the goal of each task dotted. An angle state (``Plant.angles``) is drawn within half a turn of its task's goal
    (``goal + wrap(angle - goal)``). Draws into ``n_state + n_control`` given axes or a new figure. ``trajs`` are the
    tasks ``task_indices`` of ``problem`` (default: all, in order)."""
    task_indices = list(range(len(trajs))) if task_indices is None else list(task_indices)
    plant = problem.plant
    ns, nc = plant.n_state, plant.n_control
    ts = problem.model.ts
    fig, axes = new_axes_column(ns + nc, axes, (8, 1.6 * (ns + nc) + 1))
    unit = _display_units(problem)
    angles = set(plant.angle_index())
    for k, tr in zip(task_indices, trajs, strict=True):
        st = tr["states"]
        t = np.arange(len(st)) * ts
        label = f"task {k}: {'solved' if tr['solved'] else 'not solved'}"
        for i in range(ns):
            f, _ = unit[plant.states[i]]
            goal = problem.tasks[k].goal[i]
            ti, yi = _with_breaks(t, st[:, i], goal) if i in angles else (t, st[:, i])
            line = axes[i].plot(ti, yi * f, lw=0.9, label=label if i == 0 else None)[0]
            axes[i].axhline(goal * f, color=line.get_color(), ls=":", lw=0.6)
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
    """Factor and label suffix per state and control (``control:<name>``): in the unit the plant declares for the
    name (``Plant.units``: the bicycle's angles in degrees, speeds in km/h), the pose's x and y in m, everything
    else as the plant states it (SI)."""
    plant = problem.plant
    metres = plant.pose_states[:2] if plant.pose_states is not None else ()

    def unit(name: str) -> tuple[float, str]:
        u = plant.units.get(name)
        if u is not None:
            return 1.0 / UNITS[u][0], f" [{u}]"
        return (1.0, " [m]") if name in metres else (1.0, "")

    out = {name: unit(name) for name in plant.states}
    out.update({f"control:{ch.name}": unit(ch.name) for ch in plant.controls})
    return out


def figure_names(problem: Problem, with_log: bool) -> list[str]:
    """The names of the figures :func:`plot_run` draws for ``problem`` (``with_log``: a log with rows), each
    written as ``NAME.png``."""
    plant = problem.plant
    if plant.figures:
        names = list(plant.figures)
    elif plant.pose_states is None:
        names = (["trajectories"] if plant.workspace_states is not None else []) + ["time_series"]
    else:
        names = ["trajectories", "longest_task", "time_series"]
    return names + (["learning_curve"] if with_log else [])


def plot_run(
    run_dir: str | os.PathLike, out_dir: str | os.PathLike | None = None, overwrite: bool = True
) -> dict[str, Path]:
    """Write the figures of the run in ``run_dir`` into ``out_dir`` (default ``run_dir``); returns name -> path.

    Raises FileNotFoundError without ``controller.json``, ValueError for an invalid controller file or log,
    ImportError without matplotlib, and (``overwrite=False``) FileExistsError naming the figure files that exist
    already, before any simulation.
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
    there = [out / f"{name}.png" for name in figure_names(problem, bool(rows)) if (out / f"{name}.png").exists()]
    if there and not overwrite:
        raise FileExistsError(f"{', '.join(map(str, there))} already exist{'s' if len(there) == 1 else ''}")
    plots.new_axes()  # fail early (ImportError) before any simulation
    out.mkdir(parents=True, exist_ok=True)
    trajs = trajectories(problem, theta)
    files: dict[str, Path] = {}
    n_ok = sum(t["solved"] for t in trajs)
    plant = problem.plant
    if plant.figures:
        for name, figure in plant.figures.items():
            figure(trajs, problem).savefig(out / f"{name}.png", dpi=120)
            files[name] = out / f"{name}.png"
    elif plant.pose_states is None:
        if plant.workspace_states is not None:  # the path in the plane of the two workspace states
            cols = (plant.states.index(plant.workspace_states[0]), plant.states.index(plant.workspace_states[1]))
            unit = _display_units(problem)
            labels = (
                f"{plant.workspace_states[0]}{unit[plant.workspace_states[0]][1]}",
                f"{plant.workspace_states[1]}{unit[plant.workspace_states[1]][1]}",
            )
            fig = plots.state_path_figure(
                trajs, cols, labels, [t.goal for t in problem.tasks], f"{plant.name}: {n_ok}/{len(trajs)} tasks solved"
            )
            fig.savefig(out / "trajectories.png", dpi=120)
            files["trajectories"] = out / "trajectories.png"
        files["time_series"] = plot_time_series(trajs, problem, out / "time_series.png")
    else:
        pose = [plant.states.index(s) for s in plant.pose_states]
        ip = pose[2]
        heads = [t.goal[ip] / DEG for t in problem.tasks]
        goals = [tuple(t.goal[i] for i in pose) for t in problem.tasks]
        on_pose = [{**t, "states": t["states"][:, pose]} for t in trajs]  # the figures read (x, y, heading) first
        files["trajectories"] = plots.plot_trajectories(
            on_pose, heads, out / "trajectories.png", f"{n_ok}/{len(trajs)} tasks solved", goals
        )
        solved = [k for k, t in enumerate(trajs) if t["solved"]] or list(range(len(trajs)))
        k = max(solved, key=lambda i: (-trajs[i]["path_length"], trajs[i]["steps"]))
        tr = trajs[k]
        length = -tr["path_length"] if math.isfinite(tr["path_length"]) else math.nan
        files["longest_task"] = plots.plot_task(
            on_pose[k],
            out / "longest_task.png",
            f"task {k} (goal heading {heads[k]:g} deg): {length:.1f} m, {tr['steps']} steps"
            f"{'' if tr['solved'] else ', not solved'}",
            direction=True,
            goal=goals[k],
        )
        # speed and steering (and the states) against time: every task when there are few, else the longest one
        few = len(trajs) <= plots.DISCRETE_TASKS
        fig = time_series_figure(trajs if few else [tr], problem, task_indices=None if few else [k])
        fig.savefig(out / "time_series.png", dpi=120)
        files["time_series"] = out / "time_series.png"
    if rows:
        files["learning_curve"] = plots.plot_learning_curve(rows, problem.n_tasks, out / "learning_curve.png")
    return files
