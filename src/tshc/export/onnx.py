"""Export a controller's network as an ONNX graph (``tshc export --format onnx``) and run it in onnxruntime.

The graph is the network alone (semantics §5), in double (``precision="float64"``, the default) or float
(``"float32"``), with a batch axis ``N``:

- MLP: input ``features`` [N, n_in] (the feature vector after scaling, semantics §4), output ``outputs``
  [N, n_out] (each in [-1, 1]): ``tanh(W h + b)`` per layer.
- LSTM (with peepholes) and GRU (``tshc.problem.networks.RecurrentNet``): inputs ``features`` and ``state_in``
  [N, n_state], outputs ``outputs`` and ``state_out``; one time step per run. The state holds, layer by layer, c
  then h of an LSTM layer (h of a GRU layer), the order of :meth:`RecurrentNet.initial_state` flattened; it is
  zero at every episode start (Alg. 1 step 11).

Only elementary operators are used (MatMul, Add, Sub, Mul, Tanh, Sigmoid, Slice, Concat; opset 17, IR version
8), written in the published equations' order. The model's metadata (``metadata_props``) names the plant, the
feature vector and its scale, the network, the sampling time, the state layout and theta's sha256.

The windows, scaling and mirroring around the network (semantics §2 steps 1 and 3-4) stay in Python:
:class:`OnnxController` is :class:`tshc.online.Controller` with the network step run by an onnxruntime session
(:func:`load_onnx_controller`), so ``plan``, ``reset``, ``act``, ``done`` and ``simulate`` behave as the
controller's. :func:`closed_loop_differences` runs every certified task's closed loop (plain and mirrored) through
both networks and reports the largest difference of their outputs.

``onnx`` (and ``onnxruntime`` for running a graph) come with the ``onnx`` extra (``pip install 'tshc[onnx]'``);
this module imports them only when called.
"""

from __future__ import annotations

import hashlib
import importlib.util
import json
import os
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from tshc.files.controller_file import check_format, problem_from_dict, read_controller, tshc_version
from tshc.online.controller import Controller
from tshc.problem.networks import MLP, RecurrentNet

#: the opset and IR version of the graphs (ONNX 1.12 and later read them; onnxruntime 1.12 and later run them)
OPSET = 17
IR_VERSION = 8
#: the precisions a graph is written in
ONNX_PRECISIONS = ("float64", "float32")
#: the packages of the ``onnx`` extra: module -> pip name
EXTRA = {"onnx": "onnx", "onnxruntime": "onnxruntime"}
INSTALL_HINT = "pip install 'tshc[onnx]' (or: pip install onnx onnxruntime)"
#: the largest difference :func:`check_session` accepts between the graph and the network (outputs in [-1, 1])
TOLERANCE = {"float64": 1e-9, "float32": 1e-4}


def missing_extra(modules: Sequence[str] = tuple(EXTRA)) -> list[str]:
    """The packages of the ``onnx`` extra among ``modules`` that are not installed (empty when all are)."""
    return [EXTRA[m] for m in modules if importlib.util.find_spec(m) is None]


def require_extra(modules: Sequence[str] = tuple(EXTRA)) -> None:
    """ImportError with the pip command when a package of the ``onnx`` extra among ``modules`` is missing."""
    missing = missing_extra(modules)
    if missing:
        raise ImportError(f"--format onnx needs {', '.join(missing)} (the onnx extra): {INSTALL_HINT}")


def _check_network(doc: dict) -> tuple[Any, np.ndarray]:
    """``(problem, theta)`` of a controller document whose network the graph can hold; ValueError naming the
    field otherwise."""
    doc = check_format(doc)
    problem, theta = problem_from_dict(doc)
    if not isinstance(problem.network, (MLP, RecurrentNet)):
        raise ValueError(
            f"network.kind: {problem.network.kind!r} cannot be exported to ONNX (supported: mlp, lstm, gru)"
        )
    return problem, np.asarray(theta, dtype=np.float64)


def export_onnx(doc: dict, precision: str = "float64") -> Any:
    """The ``onnx.ModelProto`` of the network of controller document ``doc`` (module doc), checked with
    ``onnx.checker.check_model``. Raises ValueError naming the field for a document that is invalid or cannot be
    exported, ImportError with the pip command without the ``onnx`` package."""
    if precision not in ONNX_PRECISIONS:
        raise ValueError(f"precision: {precision!r} is not one of {', '.join(ONNX_PRECISIONS)}")
    require_extra(("onnx",))
    import onnx
    from onnx import TensorProto, helper, numpy_helper

    problem, theta = _check_network(doc)
    net = problem.network
    dtype = np.float64 if precision == "float64" else np.float32
    elem = TensorProto.DOUBLE if precision == "float64" else TensorProto.FLOAT
    inits: list[Any] = []
    nodes: list[Any] = []

    def const(name: str, value: Any, np_type: Any = None) -> str:
        inits.append(numpy_helper.from_array(np.asarray(value, dtype=np_type or dtype), name))
        return name

    def node(op: str, inputs: list[str], out: str) -> str:
        nodes.append(helper.make_node(op, inputs, [out], name=out))
        return out

    def dense(x: str, W: np.ndarray, b: np.ndarray | None, name: str) -> str:
        """``x W^T (+ b)``: W [out, in] stored transposed, so the graph multiplies [N, in] x [in, out]."""
        y = node("MatMul", [x, const(f"{name}.WT", np.ascontiguousarray(np.asarray(W).T))], f"{name}.xW")
        return y if b is None else node("Add", [y, const(f"{name}.b", b)], f"{name}.a")

    inputs = [helper.make_tensor_value_info("features", elem, ["N", net.n_in])]
    outputs = [helper.make_tensor_value_info("outputs", elem, ["N", net.n_out])]
    if isinstance(net, MLP):
        h = "features"
        params = net.unflatten(theta)
        for k, (W, b) in enumerate(params):
            out = "outputs" if k == len(params) - 1 else f"h{k}"
            h = node("Tanh", [dense(h, W, b, f"layer{k}")], out)
        doc_string = "tanh MLP: features [N, n_in] -> outputs [N, n_out] in [-1, 1]"
    else:
        inputs.append(helper.make_tensor_value_info("state_in", elem, ["N", net.n_state]))
        outputs.append(helper.make_tensor_value_info("state_out", elem, ["N", net.n_state]))
        layers = net.unflatten(theta)
        axes = const("axes1", [1], np.int64)
        offset = 0

        def state_slice(name: str, n: int) -> str:
            nonlocal offset
            lo, hi = const(f"{name}.lo", [offset], np.int64), const(f"{name}.hi", [offset + n], np.int64)
            offset += n
            return node("Slice", ["state_in", lo, hi, axes], name)

        x, new_state = "features", []
        for k, (layer, H) in enumerate(zip(layers[:-1], net.hidden, strict=True)):
            W, U, b = layer["W"], layer["U"], layer["b"]
            L = f"layer{k}"

            def gate(q: int, src: str, hsrc: str, L: str = L, W: Any = W, U: Any = U, b: Any = b, H: int = H) -> str:
                """Row block q of the gates: ``x W_q^T + h U_q^T + b_q``."""
                rows = slice(q * H, (q + 1) * H)
                xw = dense(src, W[rows], None, f"{L}.x{q}")
                hu = dense(hsrc, U[rows], None, f"{L}.h{q}")
                return node("Add", [node("Add", [xw, hu], f"{L}.s{q}"), const(f"{L}.b{q}", b[rows])], f"{L}.a{q}")

            if net.kind == "lstm":
                c, h = state_slice(f"{L}.c", H), state_slice(f"{L}.h", H)
                p = layer["p"]
                pi, pf, po = (const(f"{L}.p{g}", p[j * H : (j + 1) * H]) for j, g in enumerate("ifo"))
                i_g = node(
                    "Sigmoid", [node("Add", [gate(0, x, h), node("Mul", [pi, c], f"{L}.pic")], f"{L}.ai")], f"{L}.i"
                )
                f_g = node(
                    "Sigmoid", [node("Add", [gate(1, x, h), node("Mul", [pf, c], f"{L}.pfc")], f"{L}.af")], f"{L}.f"
                )
                g_g = node("Tanh", [gate(2, x, h)], f"{L}.g")
                c2 = node("Add", [node("Mul", [f_g, c], f"{L}.fc"), node("Mul", [i_g, g_g], f"{L}.ig")], f"{L}.c_out")
                o_g = node(
                    "Sigmoid", [node("Add", [gate(3, x, h), node("Mul", [po, c2], f"{L}.poc")], f"{L}.ao")], f"{L}.o"
                )
                h2 = node("Mul", [o_g, node("Tanh", [c2], f"{L}.tc")], f"{L}.h_out")
                new_state += [c2, h2]
            else:
                h = state_slice(f"{L}.h", H)
                r = node("Sigmoid", [gate(0, x, h)], f"{L}.r")
                z = node("Sigmoid", [gate(1, x, h)], f"{L}.z")
                n = node("Tanh", [gate(2, x, node("Mul", [r, h], f"{L}.rh"))], f"{L}.n")
                one_z = node("Sub", [const(f"{L}.one", [1.0]), z], f"{L}.1mz")
                h2 = node("Add", [node("Mul", [z, h], f"{L}.zh"), node("Mul", [one_z, n], f"{L}.zn")], f"{L}.h_out")
                new_state.append(h2)
            x = h2
        out = layers[-1]
        node("Tanh", [dense(x, out["W"], out["b"], f"layer{len(net.hidden)}")], "outputs")
        nodes.append(helper.make_node("Concat", new_state, ["state_out"], axis=1, name="state_out"))
        what = "c, h" if net.kind == "lstm" else "h"
        doc_string = (
            f"{net.kind} {list(net.layers)}, one time step: features [N, n_in], state_in [N, {net.n_state}] -> "
            f"outputs [N, n_out] in [-1, 1], state_out; the state is {what} of each layer in turn, zero at an "
            "episode start"
        )
    graph = helper.make_graph(nodes, "tshc_controller", inputs, outputs, inits, doc_string=doc_string)
    model = helper.make_model(
        graph,
        producer_name="tshc",
        producer_version=tshc_version(),
        opset_imports=[helper.make_opsetid("", OPSET)],
        doc_string=f"tshc controller network ({doc_string})",
    )
    model.ir_version = IR_VERSION
    helper.set_model_props(model, _metadata(problem, theta, precision))
    onnx.checker.check_model(model, full_check=True)
    return model


def _metadata(problem, theta: np.ndarray, precision: str) -> dict[str, str]:
    net, f = problem.network, problem.features
    state = []
    if isinstance(net, RecurrentNet):
        for k, H in enumerate(net.hidden):
            state += ([f"c{k}[{H}]"] if net.kind == "lstm" else []) + [f"h{k}[{H}]"]
    return {
        "tshc.version": tshc_version(),
        "tshc.plant": problem.plant.name,
        "tshc.plant.source_sha256": problem.plant.source_hash(),
        "tshc.states": json.dumps(list(problem.plant.states)),
        "tshc.controls": json.dumps([c.name for c in problem.plant.controls]),
        "tshc.ts": repr(float(problem.model.ts)),
        "tshc.features": f.name,
        "tshc.features.scale": json.dumps([float(s) for s in f.scale]),
        "tshc.network": json.dumps({"kind": net.kind, "layers": list(net.layers)}),
        "tshc.state": json.dumps(state),
        "tshc.precision": precision,
        "tshc.theta_sha256": hashlib.sha256(np.ascontiguousarray(theta, dtype="<f8").tobytes()).hexdigest(),
    }


# ------------------------------------------------------------------------------------------------ running it
def session(model: Any) -> Any:
    """An onnxruntime ``InferenceSession`` (CPU) of a model: an ``onnx.ModelProto``, its bytes or a file path."""
    require_extra(("onnxruntime",))
    import onnxruntime as ort

    if hasattr(model, "SerializeToString"):
        model = model.SerializeToString()
    elif isinstance(model, (str, os.PathLike)):
        model = str(model)
    opts = ort.SessionOptions()
    opts.log_severity_level = 3
    return ort.InferenceSession(model, sess_options=opts, providers=["CPUExecutionProvider"])


def _dtype_of(sess: Any) -> Any:
    return np.float64 if sess.get_inputs()[0].type == "tensor(double)" else np.float32


def run(sess: Any, features: np.ndarray, state: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray | None]:
    """``(outputs [N, n_out], state_out [N, n_state] or None)`` of one run on a batch of feature vectors (and
    states, for a recurrent graph), in float64."""
    dt = _dtype_of(sess)
    feeds = {"features": np.atleast_2d(np.asarray(features, dtype=dt))}
    names = [i.name for i in sess.get_inputs()]
    if "state_in" in names:
        if state is None:
            raise ValueError("state: a recurrent graph needs its state_in")
        feeds["state_in"] = np.atleast_2d(np.asarray(state, dtype=dt))
    res = sess.run(None, feeds)
    return np.asarray(res[0], dtype=np.float64), (np.asarray(res[1], dtype=np.float64) if len(res) > 1 else None)


def flat_state(state: list[np.ndarray]) -> np.ndarray:
    """A :class:`RecurrentNet` state (per layer [rows, H]) as the graph's ``state_in`` row (c then h per layer)."""
    return np.concatenate([np.ravel(np.asarray(st, dtype=np.float64)) for st in state])


def nested_state(net: RecurrentNet, flat: np.ndarray) -> list[np.ndarray]:
    """The graph's ``state_out`` row as a :class:`RecurrentNet` state (per layer [rows, H])."""
    rows = 2 if net.kind == "lstm" else 1
    out, k = [], 0
    for H in net.hidden:
        out.append(np.asarray(flat[k : k + rows * H], dtype=np.float64).reshape(rows, H))
        k += rows * H
    return out


class OnnxController(Controller):
    """:class:`tshc.online.Controller` whose network step runs in an onnxruntime session of the exported graph.

    Everything around the network is the controller's: the feature vector and its scaling (semantics §4), the
    windows, rate limits and affine scaling of each channel (semantics §2 steps 3-4), control mirroring, the goal
    tuples of ``plan``, ``done`` and the hold values; a recurrent network's state is carried between ``act`` calls
    as ``state_in`` / ``state_out`` and zeroed by ``reset``. Build one with :func:`load_onnx_controller`."""

    def __init__(self, problem: Any, theta: np.ndarray, goal_tuples: Sequence[dict], model: Any) -> None:
        super().__init__(problem, theta, goal_tuples)
        self.session = session(model)
        self._check_io()

    def _check_io(self) -> None:
        net = self.problem.network
        ins = {i.name: i.shape for i in self.session.get_inputs()}
        outs = {o.name: o.shape for o in self.session.get_outputs()}
        want_in = {"features": net.n_in, **({"state_in": net.n_state} if isinstance(net, RecurrentNet) else {})}
        want_out = {"outputs": net.n_out, **({"state_out": net.n_state} if isinstance(net, RecurrentNet) else {})}
        for name, n in [*want_in.items(), *want_out.items()]:
            shape = ins.get(name, outs.get(name))
            if shape is None or shape[-1] != n:
                raise ValueError(
                    f"model: the graph's {name} must have {n} columns for this controller's network "
                    f"{net.kind} {list(net.layers)}, got {shape} (a graph exported from another controller file?)"
                )

    def network_step(self, s: Any, state: Any) -> tuple[np.ndarray, Any]:
        """The network on one feature vector in onnxruntime: ``(u, new_state)`` as :meth:`Controller.network_step`."""
        u, st = run(
            self.session,
            np.asarray(s, dtype=np.float64)[None, :],
            None if state is None else flat_state(state)[None, :],
        )
        if st is None:
            return u[0], None
        return u[0], nested_state(self.problem.network, st[0])


def load_onnx_controller(controller: str | os.PathLike | dict, model: Any, check_hash: bool = True) -> OnnxController:
    """The online controller of a controller file (path or document) with its network run by onnxruntime from
    ``model`` (the exported graph: a path, bytes or ``onnx.ModelProto``); see :class:`OnnxController`.

    ``c = load_onnx_controller("controller.json", "controller.onnx")``; ``p = c.plan(setpoint)``;
    ``c.reset(start, p.mirror)``; then ``c.act(state, p.goal)`` every ``c.ts`` seconds until ``c.done``."""
    doc = controller if isinstance(controller, dict) else read_controller(controller, check_hash=check_hash)
    problem, theta = _check_network(doc)
    return OnnxController(problem, theta, doc.get("goal_tuples") or (), model)


class _Recording(Controller):
    """A controller that runs the network in Python and in onnxruntime on every step and keeps the largest
    difference of their outputs (and states)."""

    def __init__(self, problem: Any, theta: np.ndarray, goal_tuples: Sequence[dict], sess: Any) -> None:
        super().__init__(problem, theta, goal_tuples)
        self.session = sess
        self.max_diff = 0.0
        self.steps = 0
        self._onnx_state: np.ndarray | None = None

    def reset(self, start_state: Sequence[float], mirror: bool = False) -> None:
        super().reset(start_state, mirror)
        self._onnx_state = None if self.net_state is None else flat_state(self.net_state)

    def network_step(self, s: Any, state: Any) -> tuple[np.ndarray, Any]:
        u, new_state = super().network_step(s, state)
        v, st = run(
            self.session, np.asarray(s)[None, :], None if self._onnx_state is None else self._onnx_state[None, :]
        )
        diff = float(np.max(np.abs(v[0] - u)))
        if st is not None:  # the graph carries its own state: differences would grow if it drifted
            self._onnx_state = st[0]
            diff = max(diff, float(np.max(np.abs(st[0] - flat_state(new_state)))))
        self.max_diff = max(self.max_diff, diff)
        self.steps += 1
        return u, new_state


def closed_loop_differences(doc: dict, model: Any, mirror: bool = True) -> dict:
    """Every certified task of controller document ``doc`` run closed-loop through :meth:`Controller.act` (and,
    with ``mirror`` and a plant with a symmetry, mirrored too), the network evaluated in Python and by the graph
    ``model`` on the same feature vectors at every step, each keeping its own recurrent state: ``{"tasks": [task
    indices], "loops": closed loops run, "steps": network steps compared, "max_abs_diff": the largest difference
    of an output (or state) over all of them}``. Without certified tasks every task is run."""
    problem, theta = _check_network(doc)
    rec = _Recording(problem, theta, doc.get("goal_tuples") or (), session(model))
    tasks = [k for k, t in enumerate(doc.get("tasks") or []) if (t.get("result") or {}).get("solved")]
    tasks = tasks or list(range(len(problem.tasks)))
    frames = [False, True] if mirror and problem.plant.mirror is not None else [False]
    loops = 0
    for k in tasks:
        for m in frames:
            rec.simulate(k, mirror=m)
            loops += 1
    return {"tasks": tasks, "loops": loops, "steps": rec.steps, "max_abs_diff": rec.max_diff}


def check_session(doc: dict, model: Any, precision: str = "float64", n: int = 2000, seed: int = 0) -> float:
    """The largest difference between the graph in onnxruntime and the network in Python on ``n`` random feature
    vectors (a recurrent network: a sequence of them from the zero state); ValueError when it exceeds
    :data:`TOLERANCE` of ``precision``."""
    problem, theta = _check_network(doc)
    net = problem.network
    rng = np.random.default_rng(seed)
    s = rng.normal(0.0, 1.5, (n, net.n_in))
    sess = session(model)
    if isinstance(net, MLP):
        diff = float(np.max(np.abs(run(sess, s)[0] - net.forward(theta, s))))
    else:
        state, flat, diff = net.initial_state(), flat_state(net.initial_state()), 0.0
        for x in s[:200]:
            u, state = net.step(theta, x, state)
            v, st = run(sess, x[None, :], flat[None, :])
            assert st is not None
            flat = st[0]
            diff = max(diff, float(np.max(np.abs(v[0] - u))), float(np.max(np.abs(flat - flat_state(state)))))
    if not diff <= TOLERANCE[precision]:
        raise ValueError(
            f"model: the exported graph differs from the network by {diff:.3g} on random feature vectors "
            f"(allowed {TOLERANCE[precision]:g} in {precision}); nothing was written"
        )
    return diff


def main_export_onnx(
    controller_path: str | os.PathLike,
    out_path: str | os.PathLike,
    force: bool = False,
    check_hash: bool = True,
    precision: str = "float64",
) -> Path:
    """Read a controller file, export its network (:func:`export_onnx`), check the graph in onnxruntime where it
    is installed (:func:`check_session`) and write ``out_path`` atomically; an existing different file is kept
    unless ``force``. Raises ValueError naming the field for a file that is invalid or cannot be exported (a
    partitioned file: export its members' files one by one), FileExistsError for a refused overwrite."""
    from tshc.export.c import write_export
    from tshc.online.partitions import is_partition

    with open(controller_path, encoding="utf-8") as f:
        try:
            raw = json.load(f)
        except json.JSONDecodeError as e:
            raise ValueError(f"document: not valid JSON ({e})") from None
    if is_partition(raw):
        n = len(raw.get("members") or [])
        raise ValueError(
            f"format: {raw.get('format')} is a partitioned controller ({n} networks and a dispatcher); the ONNX "
            "export writes one network: export each member's controller file (--format c writes the dispatcher)"
        )
    doc = read_controller(controller_path, check_hash=check_hash)
    model = export_onnx(doc, precision)
    if not missing_extra(("onnxruntime",)):
        check_session(doc, model, precision)
    return write_export(model.SerializeToString(), out_path, force)
