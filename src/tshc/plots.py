"""Figures of a run (matplotlib, PNG): trajectories (paper Fig. 5), forward/reverse segments (Fig. 6) and the
learning curve. matplotlib is the optional ``plot`` extra; it is imported only here, with the Agg backend."""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path

import numpy as np


def _plt():
    try:
        import matplotlib
    except ImportError as e:  # pragma: no cover - depends on the environment
        raise ImportError("figures need matplotlib: pip install 'tshc[plot]'") from e
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _car_axes(ax, title: str) -> None:
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_title(title)
    ax.grid(True, alpha=0.3)


def plot_trajectories(
    trajs: Sequence[dict], labels_deg: Sequence[float], path: str | Path, title: str = "all tasks"
) -> Path:
    """Every task's (x, y) path in one panel, coloured by its goal heading (Fig. 5 left); unsolved tasks dashed."""
    plt = _plt()
    fig, ax = plt.subplots(figsize=(7, 6))
    cmap = plt.get_cmap("viridis")
    hi = max(max(labels_deg), 1e-9)
    for tr, lab in zip(trajs, labels_deg, strict=True):
        st = tr["states"]
        ax.plot(st[:, 0], st[:, 1], color=cmap(lab / hi), lw=0.8, ls="-" if tr["solved"] else "--")
    sm = plt.cm.ScalarMappable(cmap=cmap, norm=plt.Normalize(0, hi))
    fig.colorbar(sm, ax=ax, label="goal heading [deg]")
    ax.plot([0], [0], "ko", ms=4)
    _car_axes(ax, title)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return Path(path)


def _heading_arrow(ax, z, color: str, length: float = 0.8) -> None:
    ax.annotate(
        "",
        xy=(z[0] + length * math.cos(z[2]), z[1] + length * math.sin(z[2])),
        xytext=(z[0], z[1]),
        arrowprops={"arrowstyle": "->", "color": color, "lw": 1.5},
    )


def plot_task(tr: dict, path: str | Path, title: str, direction: bool = False) -> Path:
    """One task's path with start (black) and end (red) marked with heading arrows (Fig. 5 right). With
    ``direction`` the forward (v > 0) and reverse (v < 0) segments get their own colours (Fig. 6)."""
    plt = _plt()
    fig, ax = plt.subplots(figsize=(6, 5))
    st, ctl = tr["states"], tr["controls"]
    if direction and len(ctl):
        v = ctl[:, 0]
        for mask, color, label in ((v > 0, "tab:blue", "forward"), (v < 0, "tab:orange", "reverse")):
            seg = np.where(mask, 1.0, np.nan)
            xs = np.concatenate([[np.nan], st[1:, 0] * seg])
            ys = np.concatenate([[np.nan], st[1:, 1] * seg])
            ax.plot(xs, ys, color=color, lw=1.5, label=f"{label} ({int(mask.sum())} steps)")
        ax.legend(loc="best")
    else:
        ax.plot(st[:, 0], st[:, 1], color="tab:blue", lw=1.2)
    ax.plot(st[0, 0], st[0, 1], "ko", label="start")
    ax.plot(st[-1, 0], st[-1, 1], "ro", label="end")
    _heading_arrow(ax, st[0], "k")
    _heading_arrow(ax, st[-1], "r")
    _car_axes(ax, title)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return Path(path)


def plot_learning_curve(rows: Sequence[dict], n_tasks: int, path: str | Path) -> Path:
    """Tasks solved by the selected candidate i* against iteration, one line per restart."""
    plt = _plt()
    fig, ax = plt.subplots(figsize=(7, 4.5))
    restarts = sorted({r["restart"] for r in rows})
    for rs in restarts:
        it = [r["iteration"] + 1 for r in rows if r["restart"] == rs]
        nt = [r["n_tasks_star"] for r in rows if r["restart"] == rs]
        ax.plot(it, nt, marker=".", lw=1, label=f"restart {rs}")
    ax.axhline(n_tasks, color="k", ls=":", lw=1)
    ax.set_xlabel("iteration")
    ax.set_ylabel("tasks solved by i*")
    ax.set_ylim(0, n_tasks * 1.05)
    ax.grid(True, alpha=0.3)
    if len(restarts) <= 12:
        ax.legend(fontsize=7, ncol=2)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return Path(path)
