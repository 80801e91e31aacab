"""The online contract (docs/usage.md, "Online use"): plan reports the serving task against the requested
setpoint and refuses an uncertified one when strict, ``done`` latches at the goal and the vehicle holds still for
10 s in Python and in compiled C, goal headings are wrapped (270 deg = -90 deg)."""

from __future__ import annotations

import copy
import math
import re
import shutil

import numpy as np
import pytest
from oracles.bicycle import apply_controls, mirror_state

from tshc.engine.reference import goal_flag
from tshc.online import Controller, SetpointError
from tshc.problem.tasks import DEG

HOLD_S = 10.0


@pytest.fixture(scope="module")
def doc(turns_doc) -> dict:
    """The session's controller of turns by 0, 30, 60 and 90 deg (conftest.turns_doc)."""
    return copy.deepcopy(turns_doc)


@pytest.fixture(scope="module")
def ctl(doc) -> Controller:
    return Controller.from_dict(doc)


# ---------------------------------------------------------------------------------------------- plan / drive
def test_a_substituted_setpoint_is_reported_and_refused_when_strict(ctl) -> None:
    # 250 deg = -110 deg: mirrored, served by the 90 deg task, 20 deg short of the request
    p = ctl.plan([0.0, 0.0, 250 * DEG, 0.0])
    assert p.mirror and p.task == 3 and p.substituted and not p.certified
    reached = ctl.goal_tuples[3]["reached"]
    want = abs(math.remainder(-reached[2] - 250 * DEG, 2 * math.pi))
    assert p.error["heading"] == pytest.approx(want, abs=1e-12) and 19 * DEG < p.error["heading"] < 21 * DEG
    d = ctl.drive([0.0, 0.0, 250 * DEG, 0.0])
    assert d["goal_reached"] and not d["solved"] and d["substituted"] and d["task"] == 3
    assert d["error"]["heading"] == pytest.approx(want, abs=1e-9)  # against the request, not the served goal
    with pytest.raises(SetpointError, match=r"outside the certified set.*tasks\[3\].*20\.\d\d deg") as e:
        ctl.plan([0.0, 0.0, 250 * DEG, 0.0], strict=True)
    assert "strict=False" in str(e.value) and "--no-strict" in str(e.value)
    with pytest.raises(SetpointError):
        ctl.drive([0.0, 0.0, 250 * DEG, 0.0], strict=True)
    # 5 m straight ahead: the 0 deg task (start = goal) does not move the car; 5 m off is reported
    d = ctl.drive([5.0, 0.0, 0.0, 0.0])
    assert d["task"] == 0 and not d["certified"] and not d["solved"]
    assert d["error"]["distance"] == pytest.approx(5.0, abs=0.26)
    assert d["plan"]["normalised"] == pytest.approx(d["plan"]["error"]["distance"] / 0.25, rel=1e-12)


def test_a_certified_setpoint_drives_to_within_its_tolerances(ctl) -> None:
    for g in ctl.goal_tuples:
        sp = list(g["reached"])  # exactly what the certificate says the car reaches
        p = ctl.plan(sp, strict=True)
        assert p.certified and p.task == g["task"] and p.normalised < 1e-3  # (0 deg: reached -7e-7 rad, mirrored)
        d = ctl.drive(sp, strict=True)
        assert d["solved"] and d["goal_reached"] and max(d["error"].values()) <= 1e-5
        d = ctl.drive(mirror_state(sp), strict=True)  # its reflection: certified too
        assert d["solved"] and max(d["error"].values()) <= 1e-5


# ---------------------------------------------------------------------------------------------- done / hold
def _python_hold(ctl: Controller, goal, mirror: bool, n_after: int):
    """Drive with act until done, then ``n_after`` more steps; states after each step and done after each act."""
    z = (0.0, 0.0, 0.0, 0.0)
    ctl.reset(z, mirror=mirror)
    states, dones = [], []
    arrival = None
    for t in range(ctl.problem.tasks[0].t_max + n_after + 1):
        v, delta = ctl.act(z, goal)
        dones.append(ctl.done)
        if ctl.done and arrival is None:
            arrival = t
        z, _ = apply_controls(z, float(v), float(delta), ctl.problem.model)
        states.append(z)
        if arrival is not None and t >= arrival + n_after:
            break
    return np.array(states), np.array(dones), arrival


def _targets(ctl):
    """Every trained goal and the mirror image of the 60 deg one."""
    out = [(list(t.goal), False) for t in ctl.problem.tasks]
    return [*out, (mirror_state(ctl.problem.tasks[2].goal), True)]


def test_done_latches_and_the_car_holds_still_for_10_s_in_python(ctl) -> None:
    n_after = int(round(HOLD_S / ctl.ts))
    for goal, mirror in _targets(ctl):
        states, dones, arrival = _python_hold(ctl, goal, mirror, n_after)
        assert arrival is not None, goal
        assert dones[arrival:].all() and not dones[:arrival].any()  # latched, never before
        # the goal test held on the state that latched it and on every state of the 10 s after it
        tol = ctl.problem.tasks[0].tolerance
        held = states[arrival - 1 :]
        assert len(held) == n_after + 2
        assert all(goal_flag(ctl.ctx, z, goal, tol) for z in held), goal
        assert np.all(held[1:, 3] == 0.0)  # standstill: speed 0
        assert np.all(held[1:] == held[1])  # not a millimetre of creep
    # a new goal clears done and the car moves again
    z = tuple(states[-1])
    v, _ = ctl.act(z, [0.0, 0.0, 30 * DEG, 0.0])
    assert not ctl.done and v != 0.0


def test_done_is_not_set_by_the_start_state(ctl) -> None:
    """The goal test applies to states a step produced (eq. 2), so the 0 deg task (start = goal) acts once."""
    ctl.reset((0.0, 0.0, 0.0, 0.0))
    ctl.act((0.0, 0.0, 0.0, 0.0), (0.0, 0.0, 0.0, 0.0))
    assert not ctl.done
    assert ctl.simulate(0)["steps"] == 1


@pytest.mark.skipif(shutil.which("gcc") is None, reason="gcc not installed")
@pytest.mark.parametrize(
    ("call", "name"),
    [
        (lambda c: c.act([0.0, 0.0, 0.0], [0.0, 0.0, 0.0, 0.0]), "state"),  # the pose only
        (lambda c: c.act([0.0, 0.0, 0.0, 0.0, 0.0], [0.0, 0.0, 0.0, 0.0]), "state"),  # one too many
        (lambda c: c.act([0.0, float("nan"), 0.0, 0.0], [0.0, 0.0, 0.0, 0.0]), "state"),
        (lambda c: c.act([0.0, 0.0, 0.0, 0.0], [0.0, 0.0, float("inf"), 0.0]), "goal"),
        (lambda c: c.act("1234", [0.0, 0.0, 0.0, 0.0]), "state"),  # a string is not four numbers
        (lambda c: c.reset([0.0, 0.0, float("nan"), 0.0]), "start_state"),
        (lambda c: c.reset([0.0, 0.0, 0.0]), "start_state"),
        (lambda c: c.plan("1234"), "setpoint"),
        (lambda c: c.plan([1.0, 2.0, None, 0.0]), "setpoint"),
    ],
)
def test_bad_states_are_refused_by_name(ctl, call, name: str) -> None:
    """The online API checks what it is given: every state, finite numbers; a ValueError names the argument."""
    ctl.reset([0.0, 0.0, 0.0, 0.0])
    with pytest.raises(ValueError, match=rf"^{name}: .* must be 4 finite numbers \(x, y, psi, v\)"):
        call(ctl)
    ctl.reset([0.0, 0.0, 0.0, 0.0])  # still usable
    assert np.all(np.isfinite(ctl.act([0.0, 0.0, 0.0, 0.0], [1.0, 0.0, 0.0, 0.0])))


def test_done_latches_and_the_car_holds_still_for_10_s_in_c(ctl, doc, tmp_path) -> None:
    from test_export_c import CController

    cc = CController(doc, tmp_path)
    n_after = int(round(HOLD_S / ctl.ts))
    wheelbase = ctl.problem.model.wheelbase
    for goal, mirror in _targets(ctl):
        py_states, py_dones, arrival = _python_hold(ctl, goal, mirror, n_after)
        states, dones = cc.drive((0.0, 0.0, 0.0, 0.0), goal, mirror, wheelbase, len(py_states))
        assert np.array_equal(dones, py_dones), goal  # latched at the same step
        assert np.max(np.abs(states - py_states)) <= 1e-9
        tol = ctl.problem.tasks[0].tolerance
        assert all(goal_flag(ctl.ctx, z, goal, tol) for z in states[arrival - 1 :]), goal
        assert np.all(states[arrival:, 3] == 0.0)


# ---------------------------------------------------------------------------------------------- angle wrap
def test_a_goal_heading_of_270_deg_is_minus_90_deg(ctl, doc, tmp_path) -> None:
    """Python and C: the goal heading is wrapped before the features, so the controls are the same."""
    rng = np.random.default_rng(1)
    states = np.column_stack([rng.uniform(-1, 1, (200, 2)), rng.uniform(-4, 4, 200), rng.uniform(-1, 1, 200)])
    a, b = [0.0, 0.0, -90 * DEG, 0.0], [0.0, 0.0, 270 * DEG, 0.0]
    assert ctl.wrap_goal(b)[2] == pytest.approx(-90 * DEG, abs=1e-15) and ctl.wrap_goal(a) == a
    assert ctl.wrap_goal([0.0, 0.0, math.pi, 0.0])[2] == math.pi  # a trained goal is left as it is
    for mirror in (False, True):
        out = []
        for g in (a, b):
            ctl.reset(states[0], mirror=mirror)
            out.append(np.array([ctl.act(z, g) for z in states]))
        np.testing.assert_allclose(out[1], out[0], rtol=1e-12, atol=1e-12)
    # unwrapped, the heading feature of 270 deg would be 1.5 turns of pi more than that of -90 deg
    from tshc.engine.reference import features

    assert features(ctl.ctx, states[0], b, [0.0, 0.0])[2] - features(ctl.ctx, states[0], a, [0.0, 0.0])[2] == 2.0
    if shutil.which("gcc") is None:
        return
    from test_export_c import CController

    cc = CController(doc, tmp_path)
    ca = cc.steps(states[0], False, states, np.tile(a, (len(states), 1)))
    cb = cc.steps(states[0], False, states, np.tile(b, (len(states), 1)))
    np.testing.assert_allclose(cb, ca, rtol=1e-12, atol=1e-12)
    ctl.reset(states[0])
    np.testing.assert_allclose(ca, np.array([ctl.act(z, b) for z in states]), rtol=1e-9, atol=1e-12)


def test_drive_error_for_a_goal_tuple_of_no_task(doc) -> None:
    bad = dict(doc, goal_tuples=[dict(g) for g in doc["goal_tuples"]])
    bad["goal_tuples"][1]["intended"] = [0.0, 0.0, 0.7, 0.0]  # edited: the goal of no task
    c = Controller.from_dict(bad)
    with pytest.raises(ValueError, match=re.escape("goal_tuples[1]: intended [0.0, 0.0, 0.7, 0.0] is not the goal")):
        c.drive([0.0, 0.0, 30 * DEG, 0.0])


# ---------------------------------------------------------------------------------------------- the docs example
def test_the_usage_example_runs(tmp_path, monkeypatch) -> None:
    """The Python block of docs/usage.md, "Online use", runs as written and ends done, within the tolerances."""
    from pathlib import Path

    text = (Path(__file__).resolve().parents[1] / "docs" / "usage.md").read_text(encoding="utf-8")
    section = text[text.index("## Online use: plan, reset, act, done") :]
    block = section[section.index("```python\n") + len("```python\n") :]
    block = block[: block.index("```\n")]
    monkeypatch.chdir(tmp_path)
    ns: dict = {}
    exec(compile(block, "docs/usage.md", "exec"), ns)  # noqa: S102 - the documentation's own example
    c, plan, z = ns["ctl"], ns["plan"], ns["z"]
    assert plan.mirror and plan.task == 1 and plan.certified and not plan.substituted  # -45 deg = 315 deg
    assert c.done and goal_flag(c.ctx, z, plan.goal, c.problem.tasks[1].tolerance)
    assert (tmp_path / "controller.json").is_file()
