"""``tshc export --format commonroad``: certified tasks as CommonRoad motion primitives (tshc.export.commonroad).

The controller is ``tests/data/commonroad_bmw320i.json``, trained from ``examples/commonroad_bmw320i.toml`` with a
small budget (tests/data/README.md). commonroad-search, whose reader the file is written for, is not on PyPI: the
file is read here with the element layout of its ``MotionPrimitiveParser`` (xml.etree) into commonroad-io states,
and every primitive goes through ``commonroad_dc.feasibility`` with the KS model of vehicle 2 at the primitive's
time step."""

from __future__ import annotations

import copy
import importlib.util
import json
import math
import sys
import warnings
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from tshc.cli import cli
from tshc.export import commonroad as cr

DATA = Path(__file__).parent / "data"
CONTROLLER = DATA / "commonroad_bmw320i.json"
MISSING = cr.missing_extra()
if importlib.util.find_spec("commonroad_dc") is None:
    MISSING.append("commonroad-drivability-checker")
needs_extra = pytest.mark.skipif(
    bool(MISSING), reason=f"the commonroad extra is missing ({', '.join(MISSING)}): {cr.INSTALL_HINT}"
)
#: vehicle 2 (BMW 320i): centre of gravity to rear axle (m), vehiclemodels.parameters_vehicle2
B2 = 1.4227170936
#: what the example's small-budget controller certifies and how the file connects them
N_CERTIFIED = 10
N_SUCCESSORS = 28


def _doc() -> dict:
    return json.loads(CONTROLLER.read_text(encoding="utf-8"))


def _state(node: ET.Element):
    from commonroad.scenario.state import KSState

    def val(tag: str) -> float:
        return float(node.find(tag).text)  # type: ignore[union-attr]

    return KSState(
        position=np.array([val("x"), val("y")]),
        steering_angle=val("steering_angle"),
        velocity=val("velocity"),
        orientation=val("orientation"),
        time_step=int(node.find("time_step").text),  # type: ignore[union-attr]
    )


def _read(text: str) -> tuple[str, list[dict]]:
    """The file as commonroad-search's reader sees it: ``VehicleType``, then per ``Trajectories/Trajectory`` the
    states Initial + Path/State* + Final and the time step Duration / (len(Path) + 1) (deci-seconds); with tshc's
    ``id`` and ``Successors`` beside them."""
    from commonroad.scenario.trajectory import Trajectory

    root = ET.fromstring(text)
    out = []
    for node in root.find("Trajectories").findall("Trajectory"):  # type: ignore[union-attr]
        path = node.find("Path")
        states = [_state(node.find("Initial"))]
        states += [_state(s) for s in path.findall("State")]  # type: ignore[union-attr]
        states.append(_state(node.find("Final")))
        dt = float(node.find("Duration").text) / (len(path) + 1) / 10.0  # type: ignore[arg-type, union-attr]
        succ = [int(j) for j in (node.find("Successors").text or "").split()]  # type: ignore[union-attr]
        out.append(
            {
                "id": int(node.get("id")),  # type: ignore[arg-type]
                "task": int(node.get("task")),  # type: ignore[arg-type]
                "trajectory": Trajectory(initial_time_step=0, state_list=states),
                "dt": dt,
                "successors": succ,
            }
        )
    return root.find("VehicleType").text, out  # type: ignore[union-attr, return-value]


@pytest.fixture(scope="module")
def exported() -> tuple[str, list[dict], str]:
    if MISSING:
        pytest.skip(f"the commonroad extra is missing ({', '.join(MISSING)}): {cr.INSTALL_HINT}")
    text = cr.export_commonroad(_doc())
    vehicle, prims = _read(text)
    return vehicle, prims, text


def _ks2():
    from commonroad.common.solution import VehicleType
    from commonroad_dc.feasibility.vehicle_dynamics import VehicleDynamics

    return VehicleDynamics.KS(VehicleType.BMW_320i)


@needs_extra
def test_every_primitive_is_a_feasible_ks_trajectory_of_vehicle_2(exported) -> None:
    import commonroad_dc.feasibility.feasibility_checker as fc

    vehicle, prims, _ = exported
    doc = _doc()
    certified = [k for k, t in enumerate(doc["tasks"]) if t["result"]["solved"]]
    assert vehicle == "BMW_320i"
    assert [p["task"] for p in prims] == certified and len(prims) == N_CERTIFIED
    ks = _ks2()
    feasible = []
    for p in prims:
        steps = doc["tasks"][p["task"]]["result"]["steps"]
        assert len(p["trajectory"].state_list) == steps + 1
        assert p["dt"] == pytest.approx(0.1, rel=1e-12)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            ok, inputs = fc.trajectory_feasibility(p["trajectory"], ks, p["dt"])
        feasible.append(ok)
        assert len(inputs.state_list) == steps
    assert feasible == [True] * N_CERTIFIED


@needs_extra
def test_states_are_the_rear_axle_closed_loop_at_the_centre_of_gravity(exported) -> None:
    """State k: the rear axle plus b along the heading, in the frame of the first state; steering = the steering
    applied in step k - 1; the final state is the certificate's final state."""
    from tshc.engine.reference import rollout
    from tshc.files.controller_file import problem_from_dict

    _, prims, _ = exported
    doc = _doc()
    problem, theta = problem_from_dict(doc)
    for p in prims:
        task = doc["tasks"][p["task"]]
        r = rollout(problem, theta, p["task"], record=True)
        S, U = r["states"], r["controls"]
        states = p["trajectory"].state_list
        assert [s.time_step for s in states] == list(range(len(S)))
        first = states[0]
        assert (first.position[0], first.position[1], first.orientation, first.steering_angle) == (0.0, 0.0, 0.0, 0.0)
        assert first.velocity == task["start"][3]
        x, y, psi, v = (float(c) for c in S[-1])  # the task starts at the origin, heading 0
        last = states[-1]
        assert last.position[0] == pytest.approx(x + B2 * math.cos(psi) - B2, abs=1e-12)
        assert last.position[1] == pytest.approx(y + B2 * math.sin(psi), abs=1e-12)
        assert (last.orientation, last.velocity) == (psi, v)
        assert [x, y, psi, v] == pytest.approx(task["result"]["final_state"], rel=1e-9, abs=1e-9)
        assert [s.steering_angle for s in states[1:]] == [float(d) for d in U[:, 1]]
        assert [s.velocity for s in states] == [float(c) for c in S[:, 3]]


@needs_extra
def test_successors_are_the_start_sets_that_hold_the_final_state_and_join_feasibly(exported) -> None:
    import commonroad_dc.feasibility.feasibility_checker as fc
    from commonroad.scenario.state import KSState

    _, prims, text = exported
    tol = ET.fromstring(text).find("SuccessorTolerance")
    assert (float(tol.get("velocity")), float(tol.get("steering_angle"))) == (cr.SPEED_TOL, cr.STEER_TOL)  # type: ignore[union-attr, arg-type]
    n = 0
    ks = _ks2()
    for p in prims:
        fin = p["trajectory"].state_list[-1]
        want = [
            q["id"]
            for q in prims
            if abs(fin.velocity - q["trajectory"].state_list[0].velocity) <= cr.SPEED_TOL
            and abs(fin.steering_angle - q["trajectory"].state_list[0].steering_angle) <= cr.STEER_TOL
        ]
        assert p["successors"] == want
        n += len(want)
        for j in want:  # the junction: from p's final state to the successor's second state attached at it
            s1 = prims[j]["trajectory"].state_list[1]
            c, s = math.cos(fin.orientation), math.sin(fin.orientation)
            pos = fin.position + np.array(
                [c * s1.position[0] - s * s1.position[1], s * s1.position[0] + c * s1.position[1]]
            )
            nxt = KSState(
                position=pos,
                steering_angle=s1.steering_angle,
                velocity=s1.velocity,
                orientation=fin.orientation + s1.orientation,
                time_step=fin.time_step + 1,
            )
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                ok, _ = fc.state_transition_feasibility(fin, nxt, ks, p["dt"])
            assert ok, (p["id"], j)
    assert n == N_SUCCESSORS


@needs_extra
def test_successor_tolerances_change_the_relation() -> None:
    prims, _ = cr.primitives(_doc())
    assert sum(map(len, cr.successors(prims, 0.0, 0.0))) == 0
    assert sum(map(len, cr.successors(prims, 100.0, 10.0))) == N_CERTIFIED**2
    with pytest.raises(ValueError, match=r"speed_tol: -0.1 must be a finite number >= 0"):
        cr.successors(prims, -0.1, 0.1)


@needs_extra
@pytest.mark.parametrize(
    ("field", "value", "message"),
    [
        ("ddelta_max", 1.0, r"model.params.ddelta_max: 1.0 rad/s must be <= 0.4, the steering velocity limit of KS"),
        ("delta_min", -1.2, r"model.params.delta_min: -1.2 rad must be >= -1.066, the steering angle limit"),
        ("v_max", 60.0, r"model.params.v_max: 60.0 m/s must be <= 50.8, the velocity limit"),
        ("dv_min", -12.0, r"model.params.dv_min: -12.0 m/s\^2 must be >= -11.5, the acceleration limit"),
        ("wheelbase", 3.5, r"model.params.wheelbase: 3.5 m is the wheelbase a \+ b of no CommonRoad vehicle"),
    ],
)
def test_limits_beyond_the_vehicle_are_refused(field: str, value: float, message: str) -> None:
    doc = copy.deepcopy(_doc())
    doc["model"]["params"][field] = value
    with pytest.raises(ValueError, match=message):
        cr.export_commonroad(doc)


@needs_extra
def test_positive_acceleration_above_v_switch_is_refused() -> None:
    """KS caps the acceleration at a_max v_switch / v above v_switch = 7.319 m/s (vehicle 2)."""
    doc = copy.deepcopy(_doc())
    doc["model"]["params"].update(v_max=20.0, dv_max=5.0)
    with pytest.raises(ValueError, match=r"model.params.dv_max: 5.0 m/s\^2 must be <= 4.2084"):
        cr.export_commonroad(doc)


@needs_extra
def test_cli_writes_the_file_and_keeps_a_different_one(tmp_path: Path) -> None:
    out = tmp_path / "primitives.xml"
    runner = CliRunner()
    r = runner.invoke(cli, ["export", str(CONTROLLER), "--format", "commonroad", "--out", str(out)])
    assert r.exit_code == 0, r.output
    assert r.output.strip() == f"wrote {out}"
    assert len(_read(out.read_text(encoding="utf-8"))[1]) == N_CERTIFIED
    out.write_text("mine\n", encoding="utf-8")
    r = runner.invoke(cli, ["export", str(CONTROLLER), "--format", "commonroad", "--out", str(out)])
    assert r.exit_code == 2 and "already exists with different content; pass --overwrite" in r.output
    assert out.read_text(encoding="utf-8") == "mine\n"
    r = runner.invoke(cli, ["export", str(CONTROLLER), "--format", "commonroad", "--out", str(out), "--prefix", "x"])
    assert r.exit_code == 2 and "'--prefix': names C symbols; --format commonroad writes none" in r.output


@needs_extra
@pytest.mark.parametrize(
    ("name", "message"),
    [
        ("export_c/exp4.json", "model.params.wheelbase: 3.5 m is the wheelbase a + b of no CommonRoad vehicle"),
        ("export_c/cartpole.json", "model.name: 'cartpole'; CommonRoad motion primitives are exported from"),
    ],
)
def test_cli_refuses_other_vehicles_and_plants(tmp_path: Path, name: str, message: str) -> None:
    out = tmp_path / "p.xml"
    r = CliRunner().invoke(cli, ["export", str(DATA / name), "--format", "commonroad", "--out", str(out)])
    assert r.exit_code == 2 and message in r.output, r.output
    assert "Traceback" not in r.output and not out.exists()


@needs_extra
def test_cli_a_claim_that_does_not_hold_exits_1(tmp_path: Path) -> None:
    doc = _doc()
    k = next(k for k, t in enumerate(doc["tasks"]) if t["result"]["solved"])
    doc["tasks"][k]["result"]["steps"] += 1
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps(doc), encoding="utf-8")
    out = tmp_path / "p.xml"
    args = ["export", str(bad), "--format", "commonroad", "--out", str(out)]
    r = CliRunner().invoke(cli, args)
    assert r.exit_code == 2 and "integrity.claims_sha256: the claims" in r.output
    r = CliRunner().invoke(cli, [*args, "--no-check-hash"])
    assert r.exit_code == 1 and f"tasks[{k}].result: claims solved in" in r.output, r.output
    assert not out.exists()


def test_cli_a_missing_extra_exits_2_with_the_pip_command(tmp_path: Path, monkeypatch) -> None:
    monkeypatch.setitem(sys.modules, "commonroad", None)  # `import commonroad` now raises ImportError
    out = tmp_path / "p.xml"
    r = CliRunner().invoke(cli, ["export", str(CONTROLLER), "--format", "commonroad", "--out", str(out)])
    assert r.exit_code == 2
    assert "--format commonroad needs commonroad-io: pip install 'tshc[commonroad]'" in r.output
    assert not out.exists()


@needs_extra
def test_a_start_away_from_the_origin_is_moved_into_the_frame_of_the_first_state() -> None:
    """Rear axle from (1, 2) at heading 0.5 rad, 0.1 m per step straight on: the KS states run along +x from (0, 0)
    with orientation 0, and the steering angle of state k is the one applied in step k - 1."""
    psi0 = 0.5
    S = np.array([[1.0 + 0.1 * k * math.cos(psi0), 2.0 + 0.1 * k * math.sin(psi0), psi0, 1.0] for k in range(4)])
    U = np.array([[1.0, 0.01], [1.0, 0.02], [1.0, 0.03]])
    states = cr.ks_states(S, U, B2)
    assert [s.position[0] for s in states] == pytest.approx([0.0, 0.1, 0.2, 0.3], abs=1e-15)
    assert [s.position[1] for s in states] == pytest.approx([0.0] * 4, abs=1e-15)
    assert [s.orientation for s in states] == [0.0] * 4
    assert [s.steering_angle for s in states] == [0.0, 0.01, 0.02, 0.03]
    assert [s.time_step for s in states] == [0, 1, 2, 3]
