"""Parking scenarios (tshc.problem.parking): geometry by hand, every start pose clear, the TOML configs, and bad
obstacle
input refused before any work (exit 2, naming the task and obstacle)."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from tshc.cli import cli
from tshc.files.config import load_config
from tshc.problem import Problem, parking
from tshc.problem import geometry as geo
from tshc.problem.constraints import VVC
from tshc.problem.features import Features
from tshc.problem.networks import MLP

ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.parametrize("car", ["default", "tpcap"])
@pytest.mark.parametrize("name, size", [("parallel", 0.5), ("parallel", 2.0), ("bay", 0.45), ("bay", 1.4)])
def test_scenarios_hand_geometry_and_clear_start_poses(car, name, size) -> None:
    p = parking.park_params(car)
    sc = parking.scene(name, p, size)
    ts = parking.scenario_tasks(sc)
    assert len(ts) == 75  # 5 x 5 positions x 3 headings
    Problem(tasks=ts, model=p, network=MLP((5, 2)), features=Features("goal_delta_steer"), vvc=VVC("none"))
    by = {o.name: np.array(o.parts[0]) for o in sc.obstacles}
    if name == "parallel":
        slot = by["car in front"][:, 0].min() - by["car behind"][:, 0].max()
        assert slot == pytest.approx(p.body_length + size, abs=1e-12)
    else:
        gap = by["car right"][:, 0].min() - by["car left"][:, 0].max()
        assert gap == pytest.approx(2 * (p.body_width + size) - p.body_width, abs=1e-12)
    # parked at the goal the car is clear: 0.25 m from the kerb / back wall, the nearest thing in both scenes
    ov, on, oc, npo = geo.pack_obstacles([sc.obstacles])
    x, y, psi = sc.goal
    cl = geo.pose_clearance(x, y, psi, 0, ov, on, npo, geo.body_array(p), np.zeros((4, 2)))
    assert cl == pytest.approx(0.25, abs=1e-9)
    t = ts[0]
    assert t.tolerance == parking.PARK_TOLERANCE and t.t_goal == 5
    assert parking.PARK_TOLERANCE["heading"] == pytest.approx(math.radians(1.0))


def test_tpcap_car_dimensions() -> None:
    p = parking.park_params("tpcap")
    assert (p.wheelbase, p.body_front - p.wheelbase, p.body_rear, p.body_width) == pytest.approx(
        (2.8, 0.96, 0.929, 1.942)
    )
    assert p.body_length == pytest.approx(2.8 + 0.96 + 0.929)


@pytest.mark.parametrize("name, size", [("parallel", 0.4), ("parallel", 2.1), ("bay", 0.4), ("bay", 1.5)])
def test_scenario_sizes_out_of_range(name, size) -> None:
    with pytest.raises(ValueError, match=r"must lie in"):
        parking.scene(name, parking.park_params(), size)


@pytest.mark.parametrize("aisle", [4.0, 5.5, 6.0, 10.0])
def test_parallel_aisle_width_by_hand(aisle) -> None:
    """The opposite wall stands ``aisle`` beyond the parked cars' outer side, and the workspace ends at it."""
    p = parking.park_params()
    sc = parking.parallel_scene(p, 2.0, aisle)
    by = {o.name: np.array(o.parts[0]) for o in sc.obstacles}
    wall = by["opposite wall"][:, 1].min()
    assert wall - by["car in front"][:, 1].max() == pytest.approx(aisle, abs=1e-12)
    assert wall - by["car behind"][:, 1].max() == pytest.approx(aisle, abs=1e-12)
    assert sc.workspace[3] == pytest.approx(wall, abs=1e-12)
    # the far row of the start grid, 2.2 m beside the parked cars: its left side 0.25 + 1.9 + 2.2 + 1.9 m from the kerb
    far = max(t.start[1] for t in parking.scenario_tasks(sc))
    assert wall - (far + p.body_width / 2) == pytest.approx(aisle - 4.1, abs=1e-9)


def test_default_aisle_is_six_metres() -> None:
    sc = parking.scene("parallel", parking.park_params())
    assert parking.AISLE == 6.0 and sc == parking.parallel_scene(parking.park_params(), 2.0, 6.0)


@pytest.mark.parametrize(
    "name, aisle, msg",
    [
        ("parallel", 3.9, r"aisle: 3.9 must be a number in \[4.0, 10.0\] m"),
        ("parallel", 10.5, r"aisle: 10.5 must be a number in"),
        ("bay", 6.0, r"aisle: only the parallel scenario"),
    ],
)
def test_aisle_out_of_range_or_for_the_bay(name, aisle, msg) -> None:
    with pytest.raises(ValueError, match=msg):
        parking.scene(name, parking.park_params(), None, aisle)


@pytest.mark.parametrize(
    "scenario, aisle, msg",
    [
        ("parallel", "3.0", r"tasks: aisle: 3.0 must be a number in \[4.0, 10.0\] m"),
        ("parallel", '"wide"', r"tasks\.aisle: 'wide' must be a number \(m\)"),
        ("bay", "6.0", r"tasks: aisle: only the parallel scenario"),
    ],
)
def test_config_aisle_refused_naming_the_field(tmp_path, scenario, aisle, msg) -> None:
    from tshc.files.config import ConfigError

    text = (ROOT / "examples" / "parking_parallel.toml").read_text()
    assert text.count("aisle = 6.0 ") == 1
    text = text.replace('scenario = "parallel"', f'scenario = "{scenario}"')
    text = text.replace("aisle = 6.0 ", f"aisle = {aisle} ")
    if scenario == "bay":
        text = text.replace("size = 2.0 ", "size = 1.4 ")
    f = tmp_path / "c.toml"
    f.write_text(text)
    with pytest.raises(ConfigError, match=msg):
        load_config(f)


def test_config_aisle_sets_the_wall(tmp_path) -> None:
    """``aisle = 5.5`` in the parallel config moves the opposite wall to 5.5 m beyond the parked cars."""
    text = (ROOT / "examples" / "parking_parallel.toml").read_text()
    f = tmp_path / "c.toml"
    f.write_text(text.replace("aisle = 6.0 ", "aisle = 5.5 "))
    spec = load_config(f)
    ref = parking.scenario_problem("parallel", aisle=5.5)
    assert spec.problem.tasks[0].obstacles == ref.tasks[0].obstacles
    assert spec.problem.tasks[0].obstacles != parking.scenario_problem("parallel").tasks[0].obstacles


@pytest.mark.parametrize("toml", ["parking_parallel.toml", "parking_bay.toml"])
def test_example_configs_load(toml) -> None:
    """The example configs are Experiment 6's scenes: the same start poses, goals and obstacles."""
    spec = load_config(ROOT / "examples" / toml)
    assert spec.problem.n_tasks == 75 and spec.problem.has_obstacles
    name = "parallel" if "parallel" in toml else "bay"
    ref = parking.scenario_problem(name)
    assert spec.problem.model == ref.model and spec.problem.vvc == ref.vvc
    for a, b in zip(spec.problem.tasks, ref.tasks, strict=True):
        assert np.allclose(a.start, b.start) and np.allclose(a.goal, b.goal)
        assert a.obstacles == b.obstacles


BAD = """
[model]
name = "kinematic_bicycle"
[vvc]
kind = "none"
[tasks]
kind = "list"
t_max = 100
[[tasks.task]]
start = [0.0, 0.0, 0.0, 0.0]
goal = [5.0, 0.0, 0.0, 0.0]
[[tasks.task]]
start = [START, 0.0, 0.0, 0.0]
goal = [5.0, 0.0, 0.0, 0.0]
[[tasks.task.obstacles]]
name = "wall"
polygon = POLY
"""


@pytest.mark.parametrize(
    "start, poly, msg",
    [
        (
            "0.0",
            "[[10, -1], [11, -1], [11, 1], [10, 1]]",
            r"tasks\.task\[1\]\.obstacles\[0\] \(wall\)\.polygon: .*not closed",
        ),
        ("0.0", "[[10, -1], [11, -1], [10, -1]]", r"tasks\.task\[1\]\.obstacles\[0\] \(wall\)\.polygon: .*at least 3"),
        (
            "0.0",
            "[[10, -1], [12, -1], [11, 0], [12, 1], [10, 1], [10, -1]]",
            r"tasks\.task\[1\]\.obstacles\[0\] \(wall\)\.polygon: .*not convex",
        ),
        (
            "6.0",
            "[[10, -1], [11, -1], [11, 1], [10, 1], [10, -1]]",
            r"tasks\[1\]\.start: .*tasks\[1\]\.obstacles\[0\] \(wall\)",
        ),
    ],
)
def test_bad_obstacles_exit_2_naming_task_and_obstacle(tmp_path, start, poly, msg) -> None:
    cfg = tmp_path / "bad.toml"
    cfg.write_text(BAD.replace("START", start).replace("POLY", poly))
    r = CliRunner().invoke(cli, ["train", str(cfg), "--out", str(tmp_path / "run")])
    assert r.exit_code == 2, r.output
    import re

    assert re.search(msg, r.output), r.output
    assert not (tmp_path / "run" / "controller.json").exists()
