"""Receding operation (tshc.online.route): a route of setpoints, re-planned in the car's frame at every reset."""

from __future__ import annotations

import copy
import json
import math

import numpy as np
import pytest
from click.testing import CliRunner

from tshc.cli import cli
from tshc.files.controller_file import write_controller
from tshc.files.validate import ValidationError
from tshc.online import Controller
from tshc.online.route import Leg, Route, load_route, parse_route, run_route, to_frame
from tshc.problem.tasks import DEG


@pytest.fixture(scope="module")
def doc(turns_doc) -> dict:
    """The session's controller of turns by 0, 30, 60 and 90 deg (conftest.turns_doc)."""
    return copy.deepcopy(turns_doc)


@pytest.fixture(scope="module")
def ctl(doc) -> Controller:
    return Controller.from_dict(doc)


def test_to_frame_by_hand() -> None:
    # the point (1, 2) seen from (1, 1) facing +y is 1 m straight ahead; heading 90 deg there is 0 relative
    x, y, psi, v = to_frame((1.0, 2.0, math.pi / 2, 3.0), (1.0, 1.0, math.pi / 2))
    assert (x, y, psi, v) == pytest.approx((1.0, 0.0, 0.0, 3.0), abs=1e-15)
    assert to_frame((0.0, -1.0, 0.0, 0.0), (0.0, 0.0, math.pi / 2))[:2] == pytest.approx((-1.0, 0.0), abs=1e-15)


def _compose(pose, rel):
    """The pose ``rel`` (given relative to ``pose``) in the outer frame: the inverse of to_frame."""
    c, s = math.cos(pose[2]), math.sin(pose[2])
    return (pose[0] + c * rel[0] - s * rel[1], pose[1] + s * rel[0] + c * rel[1], pose[2] + rel[2], rel[3])


def test_two_setpoints_by_hand(ctl) -> None:
    """Turn by 90 deg on the spot, then on to the pose the certificate's 90 deg task reaches, seen from where the
    first leg ended: the first leg is exactly Controller.drive from rest, and the second is planned in the frame of
    the first one's end, so it is served by that task and certified."""
    reached = list(ctl.goal_tuples[3]["reached"])  # the 90 deg task's certified end pose, from the origin
    first = ctl.drive([0.0, 0.0, 90 * DEG, 0.0])
    end0 = first["final_state"]
    sp2 = _compose(end0, reached)
    res = run_route(ctl, Route(legs=(Leg((0.0, 0.0, 90 * DEG, 0.0)), Leg(sp2))))
    leg0, leg1 = res["legs"]
    n0 = leg0["steps"]
    assert n0 == first["steps"] and leg0["task"] == first["task"] == 3
    np.testing.assert_array_equal(res["states"][: n0 + 1], first["states"])
    assert leg0["done"] and leg0["ended_by"] == "done" and leg0["solved"] == first["solved"]
    assert leg0["path_m"] == -first["path_length"] > 0  # the same sum, in metres
    local = to_frame(sp2, end0)
    assert local == pytest.approx(tuple(reached), abs=1e-12)  # the hand composition, seen from the leg's start
    plan = ctl.plan(local)
    assert leg1["task"] == plan.task == 3 and leg1["certified"] and plan.certified
    e = leg1["error"]
    tol = ctl.problem.tasks[3].tolerance
    within = e["distance"] <= tol["distance"] and e["heading"] <= tol["heading"] and e["speed"] <= tol["speed"]
    assert leg1["solved"] == within
    final = res["states"][-1]
    assert e["heading"] == pytest.approx(abs(math.remainder(final[2] - sp2[2], 2 * math.pi)), abs=1e-12)
    assert res["time_s"] == pytest.approx((leg0["steps"] + leg1["steps"]) * 0.01)
    assert res["path_m"] == pytest.approx(leg0["path_m"] + leg1["path_m"])


def test_switch_after_moves_on_and_params_change_only_the_machine(ctl) -> None:
    nominal = run_route(ctl, Route(legs=(Leg((0.0, 0.0, 60 * DEG, 0.0)),)))
    same = run_route(ctl, Route(legs=(Leg((0.0, 0.0, 60 * DEG, 0.0)),), params={"wheelbase": 3.5}))
    np.testing.assert_array_equal(nominal["states"], same["states"])  # the nominal value: the same bits
    other = run_route(ctl, Route(legs=(Leg((0.0, 0.0, 60 * DEG, 0.0)),), params={"wheelbase": 3.5 * 1.05}))
    assert not np.array_equal(nominal["states"], other["states"])
    cut = run_route(ctl, Route(legs=(Leg((0.0, 0.0, 60 * DEG, 0.0), switch_after_s=2.0), Leg((0, 0, 90 * DEG, 0)))))
    assert cut["legs"][0]["steps"] == 200 and cut["legs"][0]["ended_by"] == "switch"


def test_route_file_and_cli(ctl, doc, tmp_path) -> None:
    path = write_controller(tmp_path / "c.json", doc)
    (tmp_path / "r.toml").write_text(
        "[[setpoint]]\nx = 0.0\ny = 0.0\npsi_deg = 90.0\n\n[[setpoint]]\nx = 0.0\ny = 0.0\npsi_deg = 180.0\n"
    )
    route = load_route(tmp_path / "r.toml", ctl)
    assert route.legs[1].setpoint == pytest.approx((0.0, 0.0, math.pi, 0.0))
    want = run_route(ctl, route)
    out = tmp_path / "out"
    r = CliRunner().invoke(cli, ["drive", str(path), "--route", str(tmp_path / "r.toml"), "--out", str(out)])
    assert r.exit_code == (0 if want["legs_solved"] == 2 else 1), r.output
    assert f"route: {want['legs_solved']}/2 legs solved" in r.output and (out / "route.png").stat().st_size > 10_000
    assert json.loads((out / "route.json").read_text())["legs_solved"] == want["legs_solved"]
    (tmp_path / "one.toml").write_text("[[setpoint]]\nx = 0.0\ny = 0.0\npsi_deg = 90.0\n")
    one = CliRunner().invoke(cli, ["drive", str(path), "--route", str(tmp_path / "one.toml")])
    assert one.exit_code == 0 and "route: 1/1 legs solved" in one.output
    with pytest.raises(ValidationError, match=r"params: unknown key\(s\) \['wheelbse'\] \(did you mean 'wheelbase'"):
        parse_route({"setpoint": [{"x": 0, "y": 0}], "params": {"wheelbse": 3.0}}, ctl)
    with pytest.raises(ValidationError, match=r"setpoint\[0\]\.switch_after_s: -1 must be a finite number > 0"):
        parse_route({"setpoint": [{"x": 0, "y": 0, "switch_after_s": -1}]}, ctl)
    bad = CliRunner().invoke(cli, ["drive", str(path), "--route", str(tmp_path / "r.toml"), "--setpoint", "0,0,90"])
    assert bad.exit_code == 2 and "either --setpoint or --route" in bad.output
