"""Experiment 5 (kinematic against dynamic single-track): the problems it builds, the CLI's option checks, and a
small reproduction whose controller files ``tshc verify`` certifies."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from click.testing import CliRunner

from tshc.cli import cli
from tshc.experiments import exp5
from tshc.plants import single_track as st


def test_tasks_and_windows_match_across_models():
    """Both models get the same vehicle, windows and physical tasks (CoG = rear axle + lr ahead)."""
    pk = exp5.build_problem("dyn", "kinematic_bicycle")
    ps = exp5.build_problem("dyn", "single_track")
    assert pk.n_tasks == ps.n_tasks == 4 and pk.network == ps.network
    assert pk.model.wheelbase == pytest.approx(ps.model.a + ps.model.b, rel=1e-15)
    for k in ("ts", "v_min", "v_max", "dv_min", "dv_max", "delta_min", "delta_max", "ddelta_min", "ddelta_max"):
        assert getattr(pk.model, k) == getattr(ps.model, k)
    lr = ps.model.b
    for tk, ts_ in zip(pk.tasks, ps.tasks, strict=True):
        x, y, psi, v = tk.goal
        assert ts_.goal == pytest.approx((x + lr * math.cos(psi), y + lr * math.sin(psi), 0, v, psi, 0, 0))
        assert tk.t_max == ts_.t_max and tk.tolerance == ts_.tolerance
    # the lane changes: 3.5 m in 4 s at 60, 80, 100 km/h; tolerances 0.2 m, 1 deg, 2 km/h
    assert [round(t.goal[0], 6) for t in pk.tasks[:3]] == [round(k / 3.6 * 4, 6) for k in (60, 80, 100)]
    assert pk.tasks[0].tolerance == pytest.approx({"distance": 0.2, "heading": math.pi / 180, "speed": 2 / 3.6})
    grid = exp5.build_problem("grid", "single_track")
    assert grid.n_tasks == 19 and grid.features.name == "st_goal_delta_steer"
    dyn = exp5.build_problem("dyn", "single_track", "st_goal_delta_dyn")
    assert dyn.network.layers == (7, 8, 2)


def test_example_config_is_the_grid_run():
    """examples/exp5_grid.toml (``name = "single_track"``) builds exactly the grid_st problem and settings."""
    from pathlib import Path

    from tshc.files.config import load_config

    spec = load_config(Path(__file__).resolve().parents[1] / "examples" / "exp5_grid.toml")
    assert spec.problem == exp5.build_problem("grid", "single_track")
    assert spec.tshc == exp5.build_config("grid")


def test_features_read_the_rear_axle():
    """On a single_track state the twin feature equals the bicycle's goal_delta of the rear-axle pose."""
    p = st.PLANT.record(st.vehicle(2), None)
    z = (3.0, -1.0, 0.1, 5.0, 0.7, 0.2, 0.05)
    g = (10.0, 4.0, 0.0, 6.0, 1.9, 0.0, 0.0)
    rear = (z[0] - p.b * math.cos(z[4]), z[1] - p.b * math.sin(z[4]))
    grear = (g[0] - p.b * math.cos(g[4]), g[1] - p.b * math.sin(g[4]))
    f = st.goal_delta_steer(z, g, (0.0, -0.3), p)
    assert f == pytest.approx((grear[0] - rear[0], grear[1] - rear[1], g[4] - z[4], g[3] - z[3], -0.3), abs=1e-14)


@pytest.mark.parametrize(
    "args,needle",
    [
        (["--parts", "grid,bogus"], "--parts"),
        (["--n", "0"], "--n"),
        (["--iterations", "-1"], "--iterations"),
        (["--precision", "float16"], "--precision"),
        ([], "--out"),
    ],
)
def test_bad_options_exit_2(tmp_path, args, needle):
    base = [] if not args else ["--out", str(tmp_path / "o")]
    r = CliRunner().invoke(cli, ["reproduce", "exp5", *base, *args])
    assert r.exit_code == 2 and needle in r.output
    assert not (tmp_path / "o" / "summary.json").exists()


def test_reproduce_refuses_bad_parts(tmp_path):
    with pytest.raises(ValueError, match="parts"):
        exp5.reproduce(tmp_path, parts=("lanes",))


def _small_reproduction(out, precision: list[str]) -> dict:
    """``reproduce exp5 --parts dyn`` with a tiny search: three runs, each controller file certified by ``tshc
    verify``; the kinematic one runs on single_track through ``verify --plant-model``; summary and figure written;
    an existing summary is refused with exit 2. Returns the summary."""
    args = ["reproduce", "exp5", "--out", str(out), "--parts", "dyn", "--n", "4", "--iterations", "2", "--restarts"]
    r = CliRunner().invoke(cli, [*args, "1", *precision, "--quiet"])
    assert r.exit_code == 0, r.output
    s = json.loads((out / "summary.json").read_text())
    assert [x["run"] for x in s["runs"]] == ["dyn_kin", "dyn_st", "dyn_st_dynfeat"]
    assert s["verify_ok"] and (out / s["figures"]["dyn"]).is_file()
    for run in s["runs"]:
        v = CliRunner().invoke(cli, ["verify", str(out / run["controller"])])
        assert v.exit_code == 0 and "ok, 4 tasks" in v.output, v.output
        assert len(run["per_task"]) == 4 and all(np.isfinite(t["peak_lat_acc"]) for t in run["per_task"])
    kin = s["runs"][0]
    mm = CliRunner().invoke(cli, ["verify", str(out / kin["controller"]), "--plant-model", "single_track"])
    assert mm.exit_code == 0 and f"{kin['on_single_track']['tasks_solved']}/4 tasks solved on single_track" in mm.output
    bad = CliRunner().invoke(cli, ["verify", str(out / s["runs"][1]["controller"]), "--plant-model", "single_track"])
    assert bad.exit_code == 2 and "on_single_track takes a kinematic_bicycle" in bad.output
    assert s["throughput"]["dyn"]["ratio_kinematic_over_dynamic"] > 0
    again = CliRunner().invoke(cli, [*args, "1"])
    assert again.exit_code == 2 and f"{out / 'summary.json'}, " in again.output and "already exist;" in again.output
    return s


def test_a_single_track_run_is_certified(tmp_path):
    """One run of the lane changes and the turn on the dynamic model with a tiny float64 search (the kernel and the
    trajectory recorder of test_single_track's kernel check): its controller file is certified, by ``tshc verify``
    too, and every task has its measures; ``verify --plant-model single_track`` refuses a file trained on it."""
    row = exp5.train_run(tmp_path, "dyn", "single_track", None, 0, "float64", True, n=4, n_restarts=1, n_iter=2)
    assert row["run"] == "dyn_st" and row["trained_on"] == "single_track" and row["verify_ok"]
    assert row["n_tasks"] == 4 and len(row["per_task"]) == 4
    assert all(np.isfinite(t["peak_lat_acc"]) for t in row["per_task"])
    doc = json.loads((tmp_path / row["controller"]).read_text())
    assert doc["training"]["precision"] == "float64" and doc["training"]["experiment"] == "exp5"
    assert row["tasks_solved"] == sum(t["result"]["solved"] for t in doc["tasks"])
    v = CliRunner().invoke(cli, ["verify", str(tmp_path / row["controller"])])
    assert v.exit_code == 0 and "ok, 4 tasks" in v.output, v.output
    bad = CliRunner().invoke(cli, ["verify", str(tmp_path / row["controller"]), "--plant-model", "single_track"])
    assert bad.exit_code == 2 and "on_single_track takes a kinematic_bicycle" in bad.output


@pytest.mark.slow
def test_small_reproduction_is_certified(tmp_path):
    """The small reproduction with a float64 search: the search, the certificates and the figures share their
    kernels (three kernels and their trajectory recorders, about 20 s each to compile)."""
    s = _small_reproduction(tmp_path / "exp5", ["--precision", "float64"])
    assert s["throughput"]["dyn"]["precision"] == "float64"
    for run in s["runs"]:
        doc = json.loads((tmp_path / "exp5" / run["controller"]).read_text())
        assert doc["training"]["precision"] == "float64"


@pytest.mark.slow
def test_small_reproduction_in_the_default_float32_search_is_certified(tmp_path):
    """The same with the experiment's float32 search (three more kernels to compile): every controller file is
    still certified in float64."""
    s = _small_reproduction(tmp_path / "exp5", [])
    assert s["throughput"]["dyn"]["precision"] == "float32"
    for run in s["runs"]:
        doc = json.loads((tmp_path / "exp5" / run["controller"]).read_text())
        assert doc["training"]["precision"] == "float32"


def test_task_measures_by_hand():
    """A straight path 0.2 m right of a lane-change goal: finish-line error -0.2 m, 10 m past at the end."""
    from tshc.problem.tasks import Task

    t = Task((0, 0, 0, 10), (40, 3.5, 0, 10), {"distance": 0.2, "heading": 0.01, "speed": 0.5}, 100)
    xs = np.linspace(0.0, 50.0, 51)
    states = np.stack([xs, np.full(51, 3.3), np.zeros(51), np.full(51, 10.0)], axis=1)
    m = exp5.task_measures(
        {"states": states, "solved": False, "steps": 50, "path_length": -50.0}, t, "kinematic_bicycle", 1.0
    )
    assert m["finish_lateral_err_m"] == pytest.approx(-0.2, abs=1e-12) and m["finish_heading_err_deg"] == 0.0
    assert m["end_distance_m"] == pytest.approx(math.hypot(10.0, 0.2)) and m["peak_lat_acc"] == 0.0
    # a quarter circle of radius 5 m at 5 m/s: |a_lat| = v^2 / R = 5 m/s^2 (differences of the heading)
    th = np.linspace(0.0, math.pi / 2, 2001)
    ts = (math.pi / 2 * 5.0 / 5.0) / 2000
    circ = np.stack([5 * np.sin(th), 5 * (1 - np.cos(th)), th, np.full_like(th, 5.0)], axis=1)
    m = exp5.task_measures(
        {"states": circ, "solved": True, "steps": 2000, "path_length": -7.85}, t, "kinematic_bicycle", ts
    )
    assert m["peak_lat_acc"] == pytest.approx(5.0, rel=1e-9)
