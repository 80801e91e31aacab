"""Figures of a run (matplotlib, PNG): trajectories (paper Fig. 5), forward/reverse segments (Fig. 6), states and
controls against time, and the learning curve. matplotlib is the optional ``plot`` extra.

Each ``*_figure`` function draws into the ``ax`` (or ``axes``) it is given, or into a new
:class:`matplotlib.figure.Figure`, and returns the figure; the ``plot_*`` functions save it as a PNG. Nothing here
uses pyplot or switches the global backend, so the figures can go into a notebook or a report of the caller's."""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np


def _require() -> None:
    try:
        import matplotlib  # noqa: F401
    except ImportError as e:  # pragma: no cover - depends on the environment
        raise ImportError("figures need matplotlib: pip install 'tshc[plot]'") from e


def new_axes(ax: Any = None, figsize: tuple[float, float] = (7.5, 6)) -> tuple[Any, Any]:
    """``(figure, ax)``: the given axis and its figure, or one axis on a new Figure (no pyplot)."""
    _require()
    if ax is not None:
        return ax.figure, ax
    from matplotlib.figure import Figure

    fig = Figure(figsize=figsize)
    return fig, fig.subplots()


def new_axes_column(
    n: int, axes: Sequence[Any] | None = None, figsize: tuple[float, float] = (8, 7)
) -> tuple[Any, Any]:
    """``(figure, axes)``: ``n`` given axes, or a column of ``n`` axes sharing x on a new Figure."""
    _require()
    if axes is not None:
        if len(axes) != n:
            raise ValueError(f"axes: needs {n} axes, got {len(axes)}")
        return axes[0].figure, list(axes)
    from matplotlib.figure import Figure

    fig = Figure(figsize=figsize)
    return fig, list(fig.subplots(n, 1, sharex=True, squeeze=False)[:, 0])


def _save(fig: Any, path: str | Path) -> Path:
    fig.savefig(path, dpi=120)
    return Path(path)


def car_axes(ax, title: str) -> None:
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_title(title)
    ax.grid(True, alpha=0.3)


#: up to this many tasks get discrete colours and one legend entry each; more share a colour map
DISCRETE_TASKS = 10


def trajectory_figure(
    trajs: Sequence[dict],
    labels_deg: Sequence[float],
    title: str = "all tasks",
    goals: Sequence[Sequence[float]] | None = None,
    ax: Any = None,
) -> Any:
    """The figure of :func:`plot_trajectories`, drawn into ``ax`` or a new figure."""
    fig, ax = new_axes(ax, (7.5, 6))
    from matplotlib import colormaps
    from matplotlib.cm import ScalarMappable
    from matplotlib.colors import Normalize
    from matplotlib.lines import Line2D

    few = len(trajs) <= DISCRETE_TASKS
    if few:
        colours = [colormaps["tab10"](k % 10) for k in range(len(trajs))]
    else:
        cmap = colormaps["viridis"]
        hi = max(max(labels_deg), 1e-9)
        colours = [cmap(lab / hi) for lab in labels_deg]
    handles = []
    scale = 0.6
    for k, (tr, lab, c) in enumerate(zip(trajs, labels_deg, colours, strict=True)):
        st = tr["states"]
        ax.plot(st[:, 0], st[:, 1], color=c, lw=0.9, ls="-" if tr["solved"] else "--")
        ax.plot(st[-1, 0], st[-1, 1], marker="x", color=c, ms=5, ls="")
        if goals is not None:
            g = goals[k]
            heading_arrow(ax, g, c, length=scale, lw=1.0)
        if few:
            handles.append(
                Line2D(
                    [],
                    [],
                    color=c,
                    ls="-" if tr["solved"] else "--",
                    label=f"task {k}: goal {lab:g} deg, {'solved' if tr['solved'] else 'unsolved'}",
                )
            )
    if not few:
        sm = ScalarMappable(cmap=cmap, norm=Normalize(0, hi))
        fig.colorbar(sm, ax=ax, label="goal heading [deg]")
    ax.plot([0], [0], "ko", ms=4)
    handles += [
        Line2D([], [], color="0.3", ls="-", label="solved (solid)"),
        Line2D([], [], color="0.3", ls="--", label="unsolved (dashed)"),
        Line2D([], [], color="k", marker="o", ls="", ms=4, label="start (0, 0)"),
        Line2D([], [], color="0.3", marker="x", ls="", label="end of each path"),
    ]
    if goals is not None:
        handles.append(Line2D([], [], color="0.3", marker=r"$\rightarrow$", ls="", ms=10, label="goal pose (heading)"))
    ax.legend(handles=handles, fontsize=7, loc="best")
    car_axes(ax, title)
    fig.tight_layout()
    return fig


def plot_trajectories(
    trajs: Sequence[dict],
    labels_deg: Sequence[float],
    path: str | Path,
    title: str = "all tasks",
    goals: Sequence[Sequence[float]] | None = None,
) -> Path:
    """Every task's (x, y) path in one panel (Fig. 5 left): unsolved tasks dashed, the end of each path an x,
    each goal pose an arrow (``goals``: [x, y, psi, ...] per task); up to :data:`DISCRETE_TASKS` tasks in discrete
    colours with one legend entry each, more coloured by goal heading with a colour bar."""
    return _save(trajectory_figure(trajs, labels_deg, title, goals), path)


def state_path_figure(
    trajs: Sequence[dict],
    columns: tuple[int, int],
    labels: tuple[str, str],
    goals: Sequence[Sequence[float]] | None = None,
    title: str = "all tasks",
    ax: Any = None,
) -> Any:
    """Every task's path in the plane of two states (``columns`` of each ``states`` array, axis ``labels``):
    solid when solved, dashed when not, the start a dot, the end an x and the goal (``goals``: one state vector
    per task) a plus in the task's colour; up to :data:`DISCRETE_TASKS` tasks in the legend by number. Drawn into
    ``ax`` or a new figure."""
    fig, ax = new_axes(ax, (7.5, 6))
    from matplotlib import colormaps
    from matplotlib.lines import Line2D

    i, j = columns
    few = len(trajs) <= DISCRETE_TASKS
    cmap = colormaps["tab10" if few else "viridis"]
    for k, tr in enumerate(trajs):
        c = cmap(k % 10) if few else cmap(k / max(1, len(trajs) - 1))
        st = tr["states"]
        label = f"task {k}: {'solved' if tr['solved'] else 'not solved'}" if few else None
        ax.plot(st[:, i], st[:, j], color=c, lw=0.9, ls="-" if tr["solved"] else "--", label=label)
        ax.plot(st[0, i], st[0, j], marker="o", color=c, ms=4, ls="")
        ax.plot(st[-1, i], st[-1, j], marker="x", color=c, ms=5, ls="")
        if goals is not None:
            ax.plot(goals[k][i], goals[k][j], marker="+", color=c, ms=9, ls="")
    handles, _ = ax.get_legend_handles_labels()
    handles += [
        Line2D([], [], color="0.3", ls="-", label="solved (solid)"),
        Line2D([], [], color="0.3", ls="--", label="not solved (dashed)"),
        Line2D([], [], color="0.3", marker="o", ls="", ms=4, label="start"),
        Line2D([], [], color="0.3", marker="x", ls="", label="end of each path"),
    ]
    if goals is not None:
        handles.append(Line2D([], [], color="0.3", marker="+", ls="", ms=9, label="goal"))
    ax.legend(handles=handles, fontsize=7, loc="best")
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel(labels[0])
    ax.set_ylabel(labels[1])
    ax.set_title(title)
    ax.grid(True, alpha=0.3)
    fig.tight_layout()
    return fig


def heading_arrow(ax, z, color, length: float = 0.8, lw: float = 1.5) -> None:
    ax.annotate(
        "",
        xy=(z[0] + length * math.cos(z[2]), z[1] + length * math.sin(z[2])),
        xytext=(z[0], z[1]),
        arrowprops={"arrowstyle": "->", "color": color, "lw": lw},
    )


def plot_task(tr: dict, path: str | Path, title: str, direction: bool = False, goal: Sequence[float] | None = None):
    """:func:`task_figure` as a PNG."""
    return _save(task_figure(tr, title, direction, goal), path)


def task_figure(
    tr: dict, title: str, direction: bool = False, goal: Sequence[float] | None = None, ax: Any = None
) -> Any:
    """One task's path with start (black) and end (red) marked with heading arrows and the goal pose (green) (Fig.
    5 right), every marker in the legend. With ``direction`` the forward (v > 0) and reverse (v < 0) segments get
    their own colours (Fig. 6)."""
    fig, ax = new_axes(ax, (6, 5))
    st, ctl = tr["states"], tr["controls"]
    if direction and len(ctl):
        v = ctl[:, 0]
        for mask, color, label in ((v > 0, "tab:blue", "forward"), (v < 0, "tab:orange", "reverse")):
            seg = np.where(mask, 1.0, np.nan)
            xs = np.concatenate([[np.nan], st[1:, 0] * seg])
            ys = np.concatenate([[np.nan], st[1:, 1] * seg])
            ax.plot(xs, ys, color=color, lw=1.5, label=f"{label} ({int(mask.sum())} steps)")
    else:
        ax.plot(st[:, 0], st[:, 1], color="tab:blue", lw=1.2, label="path")
    ax.plot(st[0, 0], st[0, 1], "ko", label="start pose (arrow: heading)")
    ax.plot(st[-1, 0], st[-1, 1], "ro", label="end pose (arrow: heading)")
    heading_arrow(ax, st[0], "k")
    heading_arrow(ax, st[-1], "r")
    if goal is not None:
        ax.plot(goal[0], goal[1], "g+", ms=10, label="goal pose (arrow: heading)")
        heading_arrow(ax, goal, "g", length=1.0, lw=1.0)
    ax.legend(loc="best", fontsize=7)
    car_axes(ax, title)
    fig.tight_layout()
    return fig


def learning_curve_figure(rows: Sequence[dict], n_tasks: int, ax: Any = None) -> Any:
    """The figure of :func:`plot_learning_curve`, drawn into ``ax`` or a new figure."""
    fig, ax = new_axes(ax, (7.5, 4.5))
    restarts = sorted({r["restart"] for r in rows})
    few = len(restarts) <= 12
    for rs in restarts:
        mine = [r for r in rows if r["restart"] == rs]
        it = [r["iteration"] for r in mine]
        line = ax.plot(it, [r["n_tasks_star"] for r in mine], marker=".", lw=0.8, alpha=0.7)[0]
        if all("best_so_far" in r for r in mine):
            ax.step(it, [r["best_so_far"] for r in mine], where="post", color=line.get_color(), lw=1.8)
        line.set_label(f"restart {rs}" if few else None)
    from matplotlib.lines import Line2D

    handles = [
        Line2D([], [], color="0.3", marker=".", lw=0.8, label="i* of this iteration (tasks it solves)"),
        Line2D([], [], color="0.3", lw=1.8, label="best so far (N*, the anytime best theta*)"),
    ]
    h, _ = ax.get_legend_handles_labels()
    ax.axhline(n_tasks, color="k", ls=":", lw=1)
    ax.set_xlabel("iteration (from 0, as in log.jsonl)")
    ax.set_ylabel(f"tasks solved (of {n_tasks}, dotted)")
    ax.set_ylim(0, n_tasks * 1.05)
    ax.grid(True, alpha=0.3)
    ax.legend(handles=handles + (h if few else []), fontsize=7, ncol=2, loc="lower right")
    fig.tight_layout()
    return fig


def plot_learning_curve(rows: Sequence[dict], n_tasks: int, path: str | Path) -> Path:
    """Tasks solved by the selected candidate i* of each iteration (thin, dots) and the best so far N* (thick
    steps) against iteration, one colour per restart, numbered from 0 as in log.jsonl and the progress line."""
    return _save(learning_curve_figure(rows, n_tasks), path)
