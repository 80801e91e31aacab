"""ONNX export of a controller's network (tshc.export.onnx, ``tshc export --format onnx``).

The graph is checked with ``onnx.checker.check_model``; onnxruntime's outputs are held against the network's at every
step of every certified task's closed loop, plain and mirrored (the Experiment 4 controller and a spatial-VVC
bicycle of tests/data/export_c, a cart-pole, an LSTM and a GRU found by random search in the test, a gear
controller), and the Python wrapper around the session (windows, scaling, mirroring, plan) drives like
``tshc.online.Controller``.
"""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from tshc.cli import cli
from tshc.files.controller_file import controller_dict, read_controller, write_controller
from tshc.online.controller import Controller
from tshc.problem import Problem
from tshc.problem.constraints import VVC
from tshc.problem.features import Features
from tshc.problem.networks import MLP, RecurrentNet
from tshc.problem.tasks import DEG, Task, heading_grid

onnx = pytest.importorskip("onnx")
ort = pytest.importorskip("onnxruntime")

from tshc.export import onnx as ox  # noqa: E402  (after the skip: the module's functions need the extra)

DATA = Path(__file__).parent / "data" / "export_c"
TOL = {"distance": 0.6, "heading": 30 * DEG, "speed": 3.0}
#: short moves with loose tolerances: random networks solve some of them (the last one's heading is negative)
LOOSE = [
    Task(start=(0.0, 0.0, 0.0, 0.0), goal=(gx, gy, h * DEG, 0.0), tolerance=TOL, t_max=300)
    for gx, gy, h in ((1.0, 0.3, 20.0), (1.5, 1.0, 60.0), (0.5, -0.5, -30.0), (-1.0, 0.5, 150.0))
]


def random_search(net, features: str, n: int = 512, seed: int = 1) -> dict:
    """The controller document of the best of ``n`` random networks on LOOSE (numba kernel, the default suite's)."""
    from tshc.engine import evaluate

    prob = Problem(tasks=LOOSE, network=net, features=Features(features), vvc=VVC("constant_margin"))
    rng = np.random.default_rng(seed)
    th = rng.normal(0.0, 1.0, (n, net.n_params)) * np.resize([0.3, 1.0, 3.0], n)[:, None]
    mean = net.init_mean()
    th = th if mean is None else th + mean
    best = int(np.argmax(evaluate(prob, th, "numba").solved.sum(axis=1)))
    return controller_dict(prob, th[best], backend="python")


def gear_doc() -> dict:
    from tshc.plants.bicycle import BicycleParams

    model = BicycleParams(gears=((-2.0, 0.0), (0.0, 3.0), (2.0, 10.0)))
    prob = Problem(tasks=heading_grid(psi_goal_deg=[30.0], t_max=150), network=MLP((5, 6, 5)), model=model)
    theta = np.random.default_rng(6).normal(0.0, 1.0, prob.n_params)
    return controller_dict(prob, theta, backend="python")


@pytest.fixture(scope="module")
def docs() -> dict[str, dict]:
    return {
        "exp4": read_controller(DATA / "exp4.json"),
        "spatial": read_controller(DATA / "spatial.json"),
        "cartpole": read_controller(DATA / "cartpole.json"),
        "lstm": random_search(RecurrentNet("lstm", (4, 6, 2)), "goal_delta"),
        "gru": random_search(RecurrentNet("gru", (5, 6, 2)), "goal_delta_steer"),
        "gears": gear_doc(),
    }


def certified(doc: dict) -> list[int]:
    return [k for k, t in enumerate(doc["tasks"]) if t["result"]["solved"]]


def test_the_graph_is_checked_and_describes_itself(docs) -> None:
    for name, doc in docs.items():
        model = ox.export_onnx(doc)
        onnx.checker.check_model(model, full_check=True)
        assert model.opset_import[0].version == ox.OPSET and model.ir_version == ox.IR_VERSION
        g = model.graph
        net = doc["network"]
        n_in, n_out = net["layers"][0], net["layers"][-1]
        ins = {i.name: [d.dim_param or d.dim_value for d in i.type.tensor_type.shape.dim] for i in g.input}
        outs = {o.name: [d.dim_param or d.dim_value for d in o.type.tensor_type.shape.dim] for o in g.output}
        if net["kind"] == "mlp":
            assert ins == {"features": ["N", n_in]} and outs == {"outputs": ["N", n_out]}, name
        else:
            n_state = (2 if net["kind"] == "lstm" else 1) * sum(net["layers"][1:-1])
            assert ins == {"features": ["N", n_in], "state_in": ["N", n_state]}, name
            assert outs == {"outputs": ["N", n_out], "state_out": ["N", n_state]}, name
        assert {i.elem_type for i in (t.type.tensor_type for t in [*g.input, *g.output])} == {onnx.TensorProto.DOUBLE}
        ops = {n.op_type for n in g.node}
        assert ops <= {"MatMul", "Add", "Sub", "Mul", "Tanh", "Sigmoid", "Slice", "Concat"}, ops
        meta = {p.key: p.value for p in model.metadata_props}
        assert meta["tshc.plant"] == doc["model"]["name"] and meta["tshc.features"] == doc["features"]["name"]
        assert json.loads(meta["tshc.features.scale"]) == doc["features"]["scale"]
        assert json.loads(meta["tshc.network"]) == {"kind": net["kind"], "layers": net["layers"]}
    lstm = {p.key: p.value for p in ox.export_onnx(docs["lstm"]).metadata_props}
    assert json.loads(lstm["tshc.state"]) == ["c0[6]", "h0[6]"]


@pytest.mark.parametrize("name", ["exp4", "spatial", "cartpole", "lstm", "gru", "gears"])
def test_onnxruntime_equals_the_network_on_every_certified_closed_loop(docs, name: str) -> None:
    """At every step of every certified task's closed loop through Controller.act (plain and mirrored where the plant
    has a symmetry), the graph in onnxruntime, carrying its own recurrent state, gives the network's outputs."""
    doc = docs[name]
    res = ox.closed_loop_differences(doc, ox.export_onnx(doc))
    want = certified(doc) or list(range(len(doc["tasks"])))
    assert res["tasks"] == want and (name in ("spatial", "cartpole", "gears") or certified(doc))
    assert res["loops"] == len(want) * (1 if name == "cartpole" else 2)
    assert res["steps"] >= 10 * res["loops"]
    print(f"{name}: {res}")
    assert res["max_abs_diff"] <= 1e-6


@pytest.mark.parametrize("name", ["exp4", "lstm", "gru"])
def test_the_wrapper_drives_like_the_controller(docs, name: str) -> None:
    """load_onnx_controller: Controller's windows, scaling, mirroring, done and plan around the session."""
    doc = docs[name]
    c = ox.load_onnx_controller(doc, ox.export_onnx(doc))
    ref = Controller.from_dict(doc)
    for k in certified(doc):
        for mirror in (False, True):
            a, b = c.simulate(k, mirror=mirror), ref.simulate(k, mirror=mirror)
            assert (a["solved"], a["steps"]) == (b["solved"], b["steps"]) and a["solved"]
            np.testing.assert_allclose(a["controls"], b["controls"], rtol=1e-9, atol=1e-12)
    solved = []
    for t in doc["goal_tuples"]:  # setpoints in the reflected half, served mirrored
        g = t["reached"]
        trained_half = math.remainder(g[2], 2 * math.pi) >= 0  # then its reflection is certified by the tuple
        setpoint = [g[0], -g[1], -g[2], g[3]] if trained_half else g
        pa, pb = c.plan(setpoint), ref.plan(setpoint)
        assert pa.mirror and pb.mirror and pa.task == pb.task == t["task"] and pa.certified == pb.certified
        assert pa.certified or not trained_half
        da, db = c.drive(setpoint), ref.drive(setpoint)
        assert (da["solved"], da["steps"]) == (db["solved"], db["steps"])
        np.testing.assert_allclose(da["final_state"], db["final_state"], rtol=1e-9, atol=1e-9)
        solved.append(da["solved"])
    assert len(solved) == len(certified(doc)) and (name == "exp4" or any(solved))


def test_a_graph_of_another_network_is_refused(docs) -> None:
    with pytest.raises(ValueError, match=r"model: the graph's features must have 4 columns .* lstm \[4, 6, 2\]"):
        ox.load_onnx_controller(docs["lstm"], ox.export_onnx(docs["exp4"]))


def test_the_cli_writes_a_graph_and_refuses_what_it_cannot_export(docs, tmp_path: Path) -> None:
    src = write_controller(tmp_path / "gru.json", docs["gru"])
    out = tmp_path / "gru.onnx"
    r = CliRunner().invoke(cli, ["export", str(src), "--format", "onnx", "--out", str(out)])
    assert r.exit_code == 0 and r.output == f"wrote {out}\n", r.output
    model = onnx.load(str(out))
    onnx.checker.check_model(model)
    assert model.SerializeToString() == ox.export_onnx(docs["gru"]).SerializeToString()
    sess = ox.session(out)
    u, st = ox.run(sess, np.zeros((3, 5)), np.zeros((3, 6)))
    assert u.shape == (3, 2) and st is not None and st.shape == (3, 6)
    mtime = out.stat().st_mtime_ns
    r = CliRunner().invoke(cli, ["export", str(src), "--format", "onnx", "--out", str(out)])
    assert r.exit_code == 0 and out.stat().st_mtime_ns == mtime  # identical: left alone
    other = write_controller(tmp_path / "exp4.json", docs["exp4"])
    r = CliRunner().invoke(cli, ["export", str(other), "--format", "onnx", "--out", str(out)])
    assert r.exit_code == 2 and "already exists with different content" in r.output and out.stat().st_mtime_ns == mtime
    r = CliRunner().invoke(cli, ["export", str(src), "--format", "onnx", "--out", str(out), "--prefix", "x"])
    assert r.exit_code == 2 and "'--prefix'" in r.output and "--format onnx writes none" in r.output
    bad = tmp_path / "bad.json"
    bad.write_text("{not json")
    r = CliRunner().invoke(cli, ["export", str(bad), "--format", "onnx", "--out", str(tmp_path / "b.onnx")])
    assert r.exit_code == 2 and "document: not valid JSON" in r.output and "Traceback" not in r.output
    from tshc.online.partitions import PARTITION_FORMAT

    part = tmp_path / "part.json"
    members = [docs["exp4"], read_controller(DATA / "exp3.json")]
    part.write_text(
        json.dumps({"format": PARTITION_FORMAT, "dispatch": {"rule": "nearest_reached_goal"}, "members": members})
    )
    r = CliRunner().invoke(cli, ["export", str(part), "--format", "onnx", "--out", str(tmp_path / "p.onnx")])
    assert r.exit_code == 2 and "is a partitioned controller (2 networks and a dispatcher)" in r.output
    assert sorted(p.name for p in tmp_path.iterdir()) == ["bad.json", "exp4.json", "gru.json", "gru.onnx", "part.json"]


def test_a_missing_onnx_extra_is_reported_before_any_work(tmp_path: Path, monkeypatch) -> None:
    src = write_controller(tmp_path / "c.json", read_controller(DATA / "exp4.json"))
    monkeypatch.setattr(ox, "missing_extra", lambda modules=tuple(ox.EXTRA): ["onnx"])
    monkeypatch.setattr(ox, "main_export_onnx", lambda *a, **k: pytest.fail("work started"))
    r = CliRunner().invoke(cli, ["export", str(src), "--format", "onnx", "--out", str(tmp_path / "c.onnx")])
    assert r.exit_code == 2 and "--format onnx needs onnx: pip install 'tshc[onnx]'" in r.output, r.output
    with pytest.raises(ImportError, match=r"needs onnx \(the onnx extra\): pip install 'tshc\[onnx\]'"):
        ox.export_onnx(read_controller(DATA / "exp4.json"))
    assert not (tmp_path / "c.onnx").exists()


def test_the_core_never_imports_onnx() -> None:
    code = (
        "import sys, tshc, tshc.cli, tshc.online, tshc.export.c, tshc.export.onnx\n"
        "from click.testing import CliRunner\n"
        "from tshc.cli import cli\n"
        "assert CliRunner().invoke(cli, ['export', '--help']).exit_code == 0\n"
        "print(sorted(m for m in ('onnx', 'onnxruntime') if m in sys.modules))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "[]"


def test_random_feature_vectors_and_a_bad_graph(docs) -> None:
    """check_session (run by the CLI before writing) passes the exported graphs and refuses one whose weights
    differ from the file's."""
    for name in ("exp4", "lstm", "gru"):
        assert ox.check_session(docs[name], ox.export_onnx(docs[name])) <= 1e-12
    model = ox.export_onnx(docs["gru"])
    w = next(t for t in model.graph.initializer if t.name == "layer0.x1.WT")  # the update gate's input weights
    arr = onnx.numpy_helper.to_array(w).copy()
    arr[0, 0] += 1e-6
    w.CopyFrom(onnx.numpy_helper.from_array(arr, w.name))
    with pytest.raises(ValueError, match=r"model: the exported graph differs from the network by .* nothing was"):
        ox.check_session(docs["gru"], model)
    assert math.isfinite(ox.check_session(docs["gears"], ox.export_onnx(docs["gears"])))


def test_a_float32_graph(docs, tmp_path: Path) -> None:
    """--precision float32: every tensor float; within float rounding of the network (closed loops: 1e-4)."""
    src = write_controller(tmp_path / "gru.json", docs["gru"])
    out = tmp_path / "gru32.onnx"
    r = CliRunner().invoke(cli, ["export", str(src), "--format", "onnx", "--precision", "float32", "--out", str(out)])
    assert r.exit_code == 0, r.output
    model = onnx.load(str(out))
    types = {t.type.tensor_type.elem_type for t in [*model.graph.input, *model.graph.output]}
    assert types == {onnx.TensorProto.FLOAT}
    assert {t.data_type for t in model.graph.initializer if t.data_type != onnx.TensorProto.INT64} == {
        onnx.TensorProto.FLOAT
    }
    assert {p.key: p.value for p in model.metadata_props}["tshc.precision"] == "float32"
    for name in ("exp4", "spatial", "gru"):
        res = ox.closed_loop_differences(docs[name], ox.export_onnx(docs[name], "float32"))
        print(f"{name} float32: {res}")
        assert 0 < res["steps"] and res["max_abs_diff"] <= 1e-4
    c = ox.load_onnx_controller(docs["gru"], out)
    for k in certified(docs["gru"]):
        assert c.simulate(k)["solved"]
