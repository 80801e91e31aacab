"""Figures a user can read without the source: legends for solved/unsolved, start, end and goal markers, discrete
colours for few tasks, and the learning curve with the best so far beside i* of each iteration."""

from __future__ import annotations

import math

import numpy as np
import pytest

pytest.importorskip("matplotlib")

from tshc.plots import figures as plots  # noqa: E402


def _trajs(n: int) -> tuple[list[dict], list[float], list[list[float]]]:
    out, heads, goals = [], [], []
    for k in range(n):
        psi = k * math.pi / max(n - 1, 1)
        t = np.linspace(0.0, 1.0, 20)
        st = np.column_stack([np.sin(psi) * t, (1 - np.cos(psi)) * t, psi * t, np.full(20, 0.5)])
        out.append({"states": st, "controls": np.zeros((19, 2)), "solved": k % 2 == 0})
        heads.append(math.degrees(psi))
        goals.append([0.0, 0.0, psi, 0.0])
    return out, heads, goals


def _labels(fig) -> list[str]:
    return [t.get_text() for t in fig.axes[0].get_legend().get_texts()]


def test_few_tasks_get_discrete_colours_and_a_legend_entry_each() -> None:
    trajs, heads, goals = _trajs(4)
    fig = plots.trajectory_figure(trajs, heads, "t", goals)
    labels = _labels(fig)
    assert labels[:4] == [
        "task 0: goal 0 deg, solved",
        "task 1: goal 60 deg, unsolved",
        "task 2: goal 120 deg, solved",
        "task 3: goal 180 deg, unsolved",
    ]
    assert {"solved (solid)", "unsolved (dashed)", "start (0, 0)", "end of each path", "goal pose (heading)"} <= set(
        labels
    )
    lines = [ln for ln in fig.axes[0].get_lines() if len(ln.get_xdata()) == 20]
    assert len({ln.get_color() for ln in lines}) == 4  # one discrete colour per task
    assert [ln.get_linestyle() for ln in lines] == ["-", "--", "-", "--"]
    assert len(fig.axes) == 1  # no colour bar
    assert len(fig.axes[0].texts) == 4  # one goal arrow per task


def test_many_tasks_share_a_colour_map() -> None:
    trajs, heads, goals = _trajs(plots.DISCRETE_TASKS + 1)
    fig = plots.trajectory_figure(trajs, heads, "t", goals)
    assert len(fig.axes) == 2 and fig.axes[1].get_ylabel() == "goal heading [deg]"
    assert not any(s.startswith("task ") for s in _labels(fig))


def test_learning_curve_shows_best_so_far_beside_i_star() -> None:
    rows = [
        {"restart": r, "iteration": i, "n_tasks_star": n, "best_so_far": b}
        for r, seq in enumerate([[(1, 1), (0, 1), (3, 3)], [(2, 2), (1, 2), (2, 2)]])
        for i, (n, b) in enumerate(seq)
    ]
    fig = plots.learning_curve_figure(rows, 4)
    labels = _labels(fig)
    assert labels[:2] == ["i* of this iteration (tasks it solves)", "best so far (N*, the anytime best theta*)"]
    assert labels[2:] == ["restart 0", "restart 1"]
    ax = fig.axes[0]
    assert ax.get_xlabel() == "iteration (from 0, as in log.jsonl)"
    data = [(list(ln.get_xdata()), list(ln.get_ydata())) for ln in ax.get_lines() if len(ln.get_xdata()) == 3]
    assert ([0, 1, 2], [1, 0, 3]) in data and ([0, 1, 2], [1, 1, 3]) in data  # i* and N* of restart 0
