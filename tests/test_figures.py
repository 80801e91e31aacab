"""Library figures are matplotlib Figures drawn without pyplot: no global backend switch, ``axes=`` honoured."""

from __future__ import annotations

import subprocess
import sys
import textwrap

import numpy as np
import pytest

pytest.importorskip("matplotlib")

SCRIPT = textwrap.dedent(
    """
    import sys, numpy as np, matplotlib
    def no_switch(*a, **k):
        raise AssertionError("a library figure switched the backend")
    matplotlib.use = no_switch
    from tshc.experiments import exp1, exp2
    from tshc.plots import figures as plots
    t = np.linspace(0.0, 1.0, 51)
    pr = {"t": t, "theta": np.pi * (1 - t), "x": 0.1 * t, "force": np.sign(np.sin(9 * t[1:])) * 10.0,
          "upright_from_s": 0.8, "goal_time_s": 0.9}
    exp2.write_figure(sys.argv[1] + "/cp.png", {"swing_up": pr}, "swing-up", 12.0)
    paths = [np.stack([t * 20, t * t * 5], axis=1)]
    exp1.write_figure(sys.argv[1] + "/fig4.png", {"tshc": {"paths": paths, "solved_mask": [True], "seed": 0}},
                      (20.0, 0.0, 0.78, 0.0))
    tr = {"states": np.stack([t, t * t, t, t], axis=1), "controls": np.ones((50, 2)), "solved": True,
          "path_length": -1.0, "steps": 50}
    plots.plot_trajectories([tr], [45.0], sys.argv[1] + "/traj.png", goals=[(1.0, 1.0, 0.78, 0.0)])
    plots.plot_task(tr, sys.argv[1] + "/task.png", "one task", direction=True, goal=(1.0, 1.0, 0.78, 0.0))
    plots.plot_learning_curve([{"restart": 0, "iteration": i, "n_tasks_star": i, "best_so_far": i} for i in range(3)],
                              3, sys.argv[1] + "/lc.png")
    assert "matplotlib.pyplot" not in sys.modules, "a library figure imported pyplot"
    print("ok")
    """
)


def test_library_figures_leave_pyplot_and_the_backend_alone(tmp_path) -> None:
    r = subprocess.run([sys.executable, "-c", SCRIPT, str(tmp_path)], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0 and r.stdout.strip() == "ok", r.stderr
    for name in ("cp.png", "fig4.png", "traj.png", "task.png", "lc.png"):
        assert (tmp_path / name).stat().st_size > 10_000


def test_figures_draw_into_given_axes() -> None:
    from matplotlib.figure import Figure

    from tshc.experiments import exp2

    mine = Figure()
    axes = mine.subplots(3, 1)
    t = np.linspace(0.0, 1.0, 11)
    pr = {"t": t, "theta": t, "x": t, "force": t[1:], "upright_from_s": None, "goal_time_s": None}
    assert exp2.profile_figure({"stabilise": pr}, "s", 12.0, axes=axes) is mine
    assert len(axes[0].lines) == 1 and len(axes[2].lines) == 1


def test_time_series_of_states_and_controls_draw_into_given_axes() -> None:
    """The bicycle's states and applied controls against time, in display units (deg, km/h)."""
    from matplotlib.figure import Figure

    from tshc.experiments import exp3
    from tshc.plots.run import time_series_figure

    problem = exp3.build_problem(step_deg=90.0, t_max=10)
    mine = Figure()
    axes = list(mine.subplots(6, 1)[:])
    st = np.zeros((4, 4))
    st[:, 3] = [0.0, 1.0, 2.0, 2.5]  # m/s
    tr = {"states": st, "controls": np.array([[1.0, 0.1], [2.0, 0.1], [2.5, 0.0]]), "solved": False}
    assert time_series_figure([tr], problem, axes=axes, task_indices=[1]) is mine
    speed = axes[3].lines[0].get_ydata()
    np.testing.assert_allclose(speed, [0.0, 3.6, 7.2, 9.0])  # km/h
    assert axes[4].get_ylabel() == "v (applied) [km/h]" and axes[5].get_ylabel() == "delta (applied) [deg]"
    goal_line = axes[2].lines[1].get_ydata()  # task 1 of the 90 deg grid: goal heading 90 deg, dotted
    np.testing.assert_allclose(goal_line, [90.0, 90.0])
