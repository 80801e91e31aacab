"""Controller file (semantics §8) and online controller: golden cases, round trip, verify, atomic write, errors."""

from __future__ import annotations

import copy
import json
import math
import os
from pathlib import Path

import numpy as np
import pytest
from oracles.bicycle import apply_controls, reference_step

from tshc.engine import evaluate
from tshc.files.controller_file import (
    FORMAT,
    controller_dict,
    problem_from_dict,
    read_controller,
    verify,
    write_controller,
)
from tshc.online.controller import Controller

_REPO = Path(__file__).resolve().parents[1]
GOLDEN = _REPO / "tests" / "data" / "golden_results.json"  # provenance: tests/data/README.md
CASES = json.loads(GOLDEN.read_text())["cases"]
BICYCLE = [0, 1, 2]
CARTPOLE = [3, 4]


BACKENDS = ["numba", "python"]


def close(a, b, rtol: float = 1e-9) -> bool:
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    return bool(np.all(np.abs(a - b) <= rtol * np.maximum(1.0, np.abs(b))))


def golden(i: int) -> dict:
    return copy.deepcopy(CASES[i])


@pytest.fixture(scope="module")
def docs() -> dict[int, dict]:
    """controller_dict of each golden bicycle case (numba re-simulation)."""
    out = {}
    for i in BICYCLE:
        problem, theta = problem_from_dict(golden(i))
        out[i] = controller_dict(
            problem,
            theta,
            training={"seed": 0, "config": {"n": 1}, "wall_time_s": 1.5, "history": "log.jsonl"},
        )
    return out


# ----------------------------------------------------------------------------------------------- golden
@pytest.mark.parametrize("backend", BACKENDS)
@pytest.mark.parametrize("i", BICYCLE)
def test_golden_reproduced(i: int, backend: str) -> None:
    problem, theta = problem_from_dict(golden(i))
    res = evaluate(problem, theta[None], backend)
    for k, t in enumerate(CASES[i]["tasks"]):
        e = t["expected"]
        assert bool(res.solved[0, k]) == e["solved"], (i, k)
        assert int(res.steps[0, k]) == e["steps"], (i, k)
        assert close(res.path[0, k], e["path_length"]), (i, k)
        assert close(res.final_state[0, k], e["final_state"]), (i, k)


@pytest.mark.parametrize("i", CARTPOLE)
def test_cartpole_file_round_trip_and_verify(i: int, tmp_path) -> None:
    problem, theta = problem_from_dict(golden(i))
    assert problem.model_name == "cartpole"
    doc = controller_dict(problem, theta)
    assert doc["model"]["name"] == "cartpole" and doc["vvc"] == {"kind": "none"}
    path = write_controller(tmp_path / "c.json", doc)
    back = read_controller(path)
    assert verify(back) == []
    for k, t in enumerate(golden(i)["tasks"]):
        assert back["tasks"][k]["result"]["steps"] == t["expected"]["steps"]
    back["tasks"][0]["result"]["steps"] += 1
    assert any(s.startswith("tasks[0]:") for s in verify(back))
    # the online controller serves any plant: its closed loop reproduces the engine's claims
    ctl = Controller.from_dict(doc)
    for k, t in enumerate(doc["tasks"]):
        sim = ctl.simulate(k)
        assert sim["steps"] == t["result"]["steps"] and sim["solved"] == t["result"]["solved"]
        assert sim["controls"].shape == (sim["steps"], 1)
        assert np.allclose(sim["final_state"], t["result"]["final_state"], rtol=1e-9, atol=1e-9)
    with pytest.raises(ValueError, match=r"mirror: cartpole declares no symmetry"):
        ctl.reset(problem.tasks[0].start, mirror=True)


def test_golden_doc_has_no_result_claims() -> None:
    issues = verify(golden(0))
    assert len(issues) == len(CASES[0]["tasks"])
    assert all("no result claim" in s for s in issues)


# ----------------------------------------------------------------------------------------------- writing
@pytest.mark.parametrize("i", BICYCLE)
def test_document_contents(docs, i: int) -> None:
    doc = docs[i]
    assert doc["format"] == FORMAT
    assert isinstance(doc["tshc_version"], str) and doc["tshc_version"]
    assert doc["network"]["theta"] == CASES[i]["network"]["theta"]
    assert set(doc["network"]["params"]) == {f"{c}{k}" for k in range(len(doc["network"]["layers"]) - 1) for c in "Wb"}
    assert doc["training"]["history"] == "log.jsonl"
    solved = [k for k, t in enumerate(doc["tasks"]) if t["result"]["solved"]]
    assert [g["task"] for g in doc["goal_tuples"]] == solved
    for k, t in enumerate(doc["tasks"]):
        e, r = CASES[i]["tasks"][k]["expected"], t["result"]
        assert (r["solved"], r["steps"]) == (e["solved"], e["steps"])
        assert close(r["path_m"], -e["path_length"]) and close(r["final_state"], e["final_state"])
    for g in doc["goal_tuples"]:
        assert g["intended"] == CASES[i]["tasks"][g["task"]]["goal"]
        assert g["reached"] == doc["tasks"][g["task"]]["result"]["final_state"]


def test_results_argument_is_used(docs) -> None:
    problem, theta = problem_from_dict(golden(0))
    res = evaluate(problem, theta[None], "numba")
    assert controller_dict(problem, theta, results=res)["tasks"] == docs[0]["tasks"]
    with pytest.raises(ValueError, match="results"):
        controller_dict(problem, theta, results=evaluate(problem, np.stack([theta, theta]), "numba"))


@pytest.mark.parametrize("i", BICYCLE)
def test_round_trip(docs, tmp_path: Path, i: int) -> None:
    path = write_controller(tmp_path / "controller.json", docs[i])
    back = read_controller(path)
    assert back == docs[i]
    p0, th0 = problem_from_dict(docs[i])
    p1, th1 = problem_from_dict(back)
    assert p0 == p1
    assert np.array_equal(th0.view(np.uint64), th1.view(np.uint64))
    r0, r1 = evaluate(p0, th0[None], "numba"), evaluate(p1, th1[None], "numba")
    for name in ("solved", "steps", "path", "ret", "final_state"):
        assert np.array_equal(getattr(r0, name), getattr(r1, name)), name


def test_write_is_atomic(docs, tmp_path: Path) -> None:
    path = tmp_path / "controller.json"
    write_controller(path, docs[0])
    before = path.read_bytes()
    bad = copy.deepcopy(docs[1])
    bad["training"] = {"config": {"late": object()}}  # fails half-way through the dump
    with pytest.raises(TypeError):
        write_controller(path, bad)
    assert path.read_bytes() == before
    assert sorted(os.listdir(tmp_path)) == ["controller.json"]
    with pytest.raises(TypeError):
        write_controller(tmp_path / "new.json", bad)
    assert sorted(os.listdir(tmp_path)) == ["controller.json"]


def test_numpy_scalars_serialise(docs, tmp_path: Path) -> None:
    doc = copy.deepcopy(docs[0])
    doc["training"] = {"seed": np.int64(3), "wall_time_s": np.float32(0.5), "x": np.arange(2)}
    back = read_controller(write_controller(tmp_path / "c.json", doc))
    assert back["training"] == {"seed": 3, "wall_time_s": 0.5, "x": [0, 1]}


def test_read_refuses_other_formats(tmp_path: Path) -> None:
    (tmp_path / "a.json").write_text(json.dumps({"format": "something/2"}))
    with pytest.raises(ValueError, match=r"^format: 'something/2' is not a tshc controller format; a tshc controller"):
        read_controller(tmp_path / "a.json")
    (tmp_path / "n.json").write_text(json.dumps({"model": {}}))  # no format at all: said so, not "None"
    with pytest.raises(ValueError, match=r"^format: missing; a tshc controller file has one of tshc-controller/"):
        read_controller(tmp_path / "n.json")
    (tmp_path / "b.json").write_text("{not json")
    with pytest.raises(ValueError, match="not a JSON"):
        read_controller(tmp_path / "b.json")


# ----------------------------------------------------------------------------------------------- verify
@pytest.mark.parametrize("backend", BACKENDS)
@pytest.mark.parametrize("i", BICYCLE)
def test_verify_untampered(docs, i: int, backend: str) -> None:
    assert verify(docs[i], backend=backend) == []


def _solved_task(doc: dict) -> int:
    return next(k for k, t in enumerate(doc["tasks"]) if t["result"]["solved"])


def test_verify_theta_changed(docs) -> None:
    doc = copy.deepcopy(docs[2])
    doc["network"]["theta"][0] += 1e-3
    issues = verify(doc)
    assert len(issues) == 1 and "network.params.W0" in issues[0]  # params no longer agree
    del doc["network"]["params"]
    issues = verify(doc)
    assert all(s.startswith("tasks[") for s in issues)
    assert {s.split(":")[0] for s in issues} == {f"tasks[{k}]" for k in range(8)}  # case 2: every task moves


def test_verify_tolerance_shrunk(docs) -> None:
    doc = copy.deepcopy(docs[0])
    k = _solved_task(doc)
    doc["tasks"][k]["tolerance"]["distance"] = 1e-6
    issues = verify(doc)
    assert any(s.startswith(f"tasks[{k}]") and "not within the tolerances" in s for s in issues)
    assert any(s.startswith(f"tasks[{k}]") and "solved=" in s for s in issues)


@pytest.mark.parametrize("i", [0, 1])
def test_verify_solved_flipped(docs, i: int) -> None:
    doc = copy.deepcopy(docs[i])
    k = _solved_task(doc)
    doc["tasks"][k]["result"]["solved"] = False
    issues = verify(doc)
    assert any(s.startswith(f"tasks[{k}]: claims solved=False") for s in issues)
    doc = copy.deepcopy(docs[i])
    k = next(k for k, t in enumerate(doc["tasks"]) if not t["result"]["solved"])
    doc["tasks"][k]["result"]["solved"] = True
    issues = verify(doc)
    assert any(s.startswith(f"tasks[{k}]: claims solved=True") for s in issues)
    assert any(s.startswith(f"tasks[{k}]: claims solved but") for s in issues)


def test_verify_small_changes(docs) -> None:
    doc = copy.deepcopy(docs[2])
    doc["tasks"][3]["result"]["steps"] -= 1
    doc["tasks"][4]["result"]["path_m"] *= 1 + 1e-7
    doc["tasks"][5]["result"]["final_state"][2] += 1e-6
    issues = verify(doc)
    assert [s[:9] for s in issues] == ["tasks[3]:", "tasks[4]:", "tasks[5]:"]
    doc = copy.deepcopy(docs[2])
    doc["tasks"][4]["result"]["path_m"] *= 1 + 1e-12  # within 1e-9
    assert verify(doc) == []


def test_verify_goal_tuples(docs) -> None:
    doc = copy.deepcopy(docs[0])
    doc["goal_tuples"][0]["reached"][0] += 0.1
    assert any(s.startswith("goal_tuples[0]") for s in verify(doc))
    doc = copy.deepcopy(docs[0])
    doc["goal_tuples"].append(
        {"task": 0, "intended": doc["tasks"][0]["goal"], "reached": doc["tasks"][0]["result"]["final_state"]}
    )
    assert any("not solved" in s for s in verify(doc))


# ----------------------------------------------------------------------------------------------- deploy
@pytest.mark.parametrize("i", BICYCLE)
def test_controller_simulate_matches_engine(docs, tmp_path: Path, i: int) -> None:
    ctl = Controller.load(write_controller(tmp_path / "c.json", docs[i]))
    problem, theta = problem_from_dict(docs[i])
    res = evaluate(problem, theta[None], "numba")
    for k, t in enumerate(CASES[i]["tasks"]):
        out = ctl.simulate(k)
        assert (out["solved"], out["steps"]) == (bool(res.solved[0, k]), int(res.steps[0, k]))
        assert (out["solved"], out["steps"]) == (t["expected"]["solved"], t["expected"]["steps"])
        assert close(out["path_length"], res.path[0, k])
        assert close(out["path_length"], t["expected"]["path_length"])
        assert close(out["final_state"], res.final_state[0, k])
        assert out["states"].shape == (out["steps"] + 1, 4) and out["controls"].shape == (out["steps"], 2)


def test_act_matches_reference_step() -> None:
    """The controls act returns, applied by the model, give reference_step's next state bit for bit."""
    ctl = Controller.from_dict(golden(0))
    p, th = ctl.problem, ctl.theta
    task = p.tasks[2]
    z, d_prev, u_prev = task.start, 0.0, 0.0
    ctl.reset(z)
    for _ in range(200):
        u = p.network.forward(th, p.feature_vector(z, task.goal, (0.0, u_prev)))
        z_ref, d_prev, v_t, dp_ref = reference_step(z, d_prev, u, task.goal, p.model, p.vvc)
        a = ctl.act(z, task.goal)
        assert (a[0], a[1]) == (v_t, d_prev)
        z_new, dp = apply_controls(z, a[0], a[1], p.model)
        assert z_new == z_ref and dp == dp_ref
        z, u_prev = z_ref, float(u[1])


def test_act_needs_reset() -> None:
    ctl = Controller.from_dict(golden(1))
    with pytest.raises(RuntimeError, match="reset"):
        ctl.act([0, 0, 0, 0], [1, 1, 0, 0])


def test_for_setpoint(docs) -> None:
    ctl = Controller.from_dict(docs[0])
    assert len(ctl.goal_tuples) == 2
    for g in docs[0]["goal_tuples"]:
        assert list(ctl.for_setpoint(g["reached"])) == g["intended"]
    g0 = docs[0]["goal_tuples"][0]
    near = [g0["reached"][0] + 1e-3, g0["reached"][1], g0["reached"][2] + 2 * math.pi]  # heading wraps
    assert list(ctl.for_setpoint(near)) == g0["intended"]
    with pytest.raises(ValueError, match="goal_tuples"):
        Controller.from_dict(golden(2)).for_setpoint([0, 0, 0])


# ----------------------------------------------------------------------------------------------- bad input
def _set(path: str, value):
    def edit(doc: dict) -> None:
        keys = path.split("/")
        d = doc
        for k in keys[:-1]:
            d = d[int(k)] if isinstance(d, list) else d[k]
        last = keys[-1]
        if value is KeyError:
            del d[last]
        elif isinstance(d, list):
            d[int(last)] = value
        else:
            d[last] = value

    return edit


BAD = [
    ("format", "tshc-controller/3", r"^format: .*tshc-controller/2"),
    ("model/name", "unicycle", r"^model\.name: .*kinematic_bicycle"),
    ("model/params/ts", KeyError, r"^model\.params: missing .*ts"),
    ("model/params/ts", -0.01, r"^model\.params\.ts"),
    ("model/params/wheelbase", "3.5", r"^model\.params\.wheelbase: .*number"),
    ("model/params/mass", 1.0, r"^model\.params: unknown .*mass"),
    ("vvc/kind", "soft", r"^vvc\.kind: .*constant_margin"),
    ("vvc/margin", KeyError, r"^vvc\.margin: required"),
    ("features/name", "raw", r"^features\.name: .*goal_delta"),
    ("features/scale", [1.0, 1.0], r"^features\.scale: .*4 entries"),
    ("network/kind", "rnn", r"^network\.kind: .*mlp, lstm, gru"),
    ("network/kind", "lstm", r"^network\.theta: network lstm \[5, 8, 2\] needs 490 parameters, got 66"),
    ("network/gates", ["i", "f", "g", "o"], r"^network\.gates: only for"),
    ("network/activation", "relu", r"^network\.activation: .*tanh"),
    ("network/layers", [5, 0, 2], r"^network\.layers: .*>= 1"),
    ("network/layers", [4, 8, 2], r"^network\.layers: .*5 inputs"),
    ("network/layers", [5, 8, 3], r"^network\.layers: .*2 outputs"),
    ("network/layers", [5, 8.0, 2], r"^network\.layers: .*integers"),
    ("network/theta", [0.1, 0.2], r"^network\.theta: .*66 parameters"),
    ("network/theta/3", float("nan"), r"^network\.theta\[3\]: .*finite"),
    ("network/params", {"W0": [[0.0]]}, r"^network\.params: "),
    ("tasks", [], r"^tasks: .*non-empty"),
    ("tasks/3/t_max", 0, r"^tasks\[3\]\.t_max: .*integer"),
    ("tasks/3/t_max", 600.0, r"^tasks\[3\]\.t_max: .*integer"),
    ("tasks/2/t_goal", 601, r"^tasks\[2\]\.t_goal: .*\[1, 600\]"),
    ("tasks/1/start", [0, 0, 0], r"^tasks\[1\]\.start: \[0, 0, 0\] must be a list of 4 numbers"),
    ("tasks/1/start/3", 100.0, r"^tasks\[1\]\.start\[3\]: .*v_max"),
    ("tasks/0/tolerance/speed", KeyError, r"^tasks\[0\]\.tolerance: missing .*speed"),
    ("tasks/0/tolerance/angle", 0.1, r"^tasks\[0\]\.tolerance: unknown .*angle"),
    ("tasks/0/tolerance/distance", -1.0, r"^tasks\[0\]\.tolerance\.distance: .*>= 0"),
    ("tasks/0/obstacles", [[0, 0, 1]], r"^tasks\[0\]\.obstacles"),
    ("tasks/0/colour", "red", r"^tasks\[0\]: unknown .*colour"),
    (
        "tasks/5/result",
        {"solved": 1, "steps": 3, "path_m": 0.0, "final_state": [0, 0, 0, 0]},
        r"^tasks\[5\]\.result\.solved",
    ),
    (
        "goal_tuples",
        [{"task": 99, "intended": [0, 0, 0, 0], "reached": [0, 0, 0, 0]}],
        r"^goal_tuples\[0\]\.task",
    ),
    ("extra", 1, r"^document: unknown .*extra"),
]


@pytest.mark.parametrize(("path", "value", "pattern"), BAD, ids=[f"{p}={v!r}"[:40] for p, v, _ in BAD])
def test_bad_input(docs, path: str, value, pattern: str) -> None:
    doc = copy.deepcopy(docs[0])
    _set(path, value)(doc)
    with pytest.raises(ValueError, match=pattern):
        problem_from_dict(doc)
    assert verify(doc)[0].startswith("invalid controller file")


def test_params_must_agree_with_theta(docs) -> None:
    doc = copy.deepcopy(docs[1])
    doc["network"]["params"]["b1"][0] += 1e-12
    with pytest.raises(ValueError, match=r"network\.params\.b1: disagrees with network\.theta"):
        problem_from_dict(doc)
    del doc["network"]["params"]
    problem_from_dict(doc)  # params are optional


def test_not_an_object() -> None:
    with pytest.raises(ValueError, match="document"):
        problem_from_dict([1, 2])  # type: ignore[arg-type]


def test_non_finite_numbers_are_null_with_the_reason_and_read_back(tmp_path, docs) -> None:
    """A crash on a non-finite state leaves NaN in final_state: the file stays valid JSON (null plus the reason)
    and reads back to the same numbers; a bad reason is refused naming the field."""
    doc = copy.deepcopy(docs[0])
    doc["tasks"][1]["result"]["final_state"][0] = float("nan")
    doc["tasks"][1]["result"]["final_state"][2] = float("-inf")
    path = write_controller(tmp_path / "c.json", doc)
    text = path.read_text()
    raw = json.loads(text, parse_constant=lambda c: pytest.fail(f"invalid JSON constant {c}"))
    assert raw["tasks"][1]["result"]["final_state"][0] is None
    want = {"tasks[1].result.final_state[0]": "nan", "tasks[1].result.final_state[2]": "-inf"}
    assert want.items() <= raw["non_finite"].items()
    back = read_controller(path)
    fs = back["tasks"][1]["result"]["final_state"]
    assert math.isnan(fs[0]) and fs[2] == -math.inf and "non_finite" not in back
    raw["non_finite"] = {"tasks[1].result.final_state[1]": "nan"}  # that field holds a number, not null
    (tmp_path / "bad.json").write_text(json.dumps(raw))
    with pytest.raises(ValueError, match=r"non_finite\.tasks\[1\]\.result\.final_state\[1\]: the field holds"):
        read_controller(tmp_path / "bad.json")
