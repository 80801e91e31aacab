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
    t = np.linspace(0.0, 1.0, 51)
    pr = {"t": t, "theta": np.pi * (1 - t), "x": 0.1 * t, "force": np.sign(np.sin(9 * t[1:])) * 10.0,
          "upright_from_s": 0.8, "goal_time_s": 0.9}
    exp2.write_figure(sys.argv[1] + "/cp.png", {"swing_up": pr}, "swing-up", 12.0)
    paths = [np.stack([t * 20, t * t * 5], axis=1)]
    exp1.write_figure(sys.argv[1] + "/fig4.png", {"tshc": {"paths": paths, "solved_mask": [True], "seed": 0}},
                      (20.0, 0.0, 0.78, 0.0))
    assert "matplotlib.pyplot" not in sys.modules, "a library figure imported pyplot"
    print("ok")
    """
)


def test_library_figures_leave_pyplot_and_the_backend_alone(tmp_path) -> None:
    r = subprocess.run([sys.executable, "-c", SCRIPT, str(tmp_path)], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0 and r.stdout.strip() == "ok", r.stderr
    for name in ("cp.png", "fig4.png"):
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
