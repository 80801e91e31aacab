"""The controller file ``tshc-controller/2`` (docs/format.md): write, read, rebuild and verify.

A controller file is one self-contained JSON document: model, VVC, features, network and theta, and every
task with the result a float64 re-simulation gives (docs/design.md). ``verify`` re-simulates and lists every claim
that does not hold, so a file is a certificate that anyone can check.

Non-finite numbers (a crash on a non-finite state leaves NaN in its final state) are written as null, with their
place and value in the document's ``non_finite`` object, so every file is valid JSON; ``read_controller`` puts
them back.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import logging
import math
import os
import re
import sys
from pathlib import Path
from typing import Any

import numpy as np

from tshc.engine.reference import goal_flag, plant_context
from tshc.files.runfiles import json_default, path_m, write_json
from tshc.files.validate import ValidationError, number
from tshc.files.validate import integer as _integer
from tshc.files.validate import is_int as _is_int
from tshc.files.validate import keys as _keys
from tshc.files.validate import numbers as _numbers
from tshc.plants import BUILTIN_PLANTS, Plant, PlantError, get_plant, plant_names
from tshc.plants.registry import whose_source_hash
from tshc.problem import Problem
from tshc.problem.constraints import VVC, VVC_KINDS
from tshc.problem.features import Features
from tshc.problem.geometry import obstacle_from
from tshc.problem.networks import GATES, MLP, NETWORK_KINDS, RecurrentNet, make_network
from tshc.problem.tasks import Perturbation, Task, TaskSet

log = logging.getLogger("tshc")
FORMAT = "tshc-controller/2"
#: formats this version reads: /1 (built-in plants, 4 states, no plant record) and /2
FORMATS = ("tshc-controller/1", FORMAT)
#: Relative tolerance of ``verify`` on path length and final state (about 1e-9 relative, as the golden tests);
#: the error allowed is ``RTOL * max(1, |re-simulated value|)``.
RTOL = 1e-9
#: ``verify`` on the plain-Python reference: its elementary functions are libm's, the kernel's (which made the
#: claims of a trained file) its own, within about 2 ulp, and a difference of an ulp grows along a rollout,
#: without bound on a chaotic one. So the reference checks every task's solved claim, and on a solved task its
#: steps exactly and its path length and final state to ``REFERENCE_RTOL * max(1, |value|)``; an unsolved task's
#: steps, path length and final state are compared for the report only (docs/plants.md, "Verify, plot, export").
REFERENCE_RTOL = 1e-6

TOP_KEYS = (
    "format",
    "tshc_version",
    "model",
    "vvc",
    "features",
    "network",
    "tasks",
    "goal_tuples",
    "training",
    "docs",
    "integrity",
)
ACTIVATIONS = ("tanh",)
TASK_KEYS = (
    "start",
    "goal",
    "tolerance",
    "t_max",
    "t_goal",
    "obstacles",
    "workspace",
    "result",
    "expected",
    "perturbation",
)
RESULT_KEYS = ("solved", "steps", "path_m", "final_state")
#: optional result claims: ``clearance`` (m), on tasks with obstacles (semantics §10)
RESULT_OPTIONAL = ("clearance",)
#: the path claim of files that record the engine's P (minus the driven length) instead of ``path_m``; read, not
#: written
RESULT_P_KEY = "path_length"


# --------------------------------------------------------------------------------------------- validation
def _obj(v: Any, where: str) -> dict:
    if not isinstance(v, dict):
        raise ValidationError(f"{where}: must be a JSON object, got {type(v).__name__}")
    return v


def _number(v: Any, where: str, finite: bool = True) -> float:
    return number(v, where, finite=finite)


PLANT_KEYS = ("ref", "source_sha256", "states", "controls")


def plant_record(plant: Plant) -> dict:
    """``model.plant`` of a /2 file: where the plant's code lives, its source hash, its states and controls."""
    ref = f"{plant.module}:PLANT" if plant.builtin or not plant.module.startswith("tshc_user_plant_") else None
    if ref is None:
        ref = f"{getattr(sys.modules.get(plant.module), '__file__', plant.module)}:PLANT"
    return {
        "ref": ref,
        "source_sha256": plant.source_hash(),
        "states": list(plant.states),
        "controls": [c.name for c in plant.controls],
    }


def _is_names(v: Any) -> bool:
    return isinstance(v, list) and all(isinstance(x, str) for x in v)


def _plant(m: dict) -> Plant:
    """The plant a file names: a built-in, or a user plant this process loaded (``--plant``) whose source hash
    equals the recorded one. Never imports code on the file's word."""
    name = m["name"]
    if not isinstance(name, str):
        raise ValueError(f"model.name: {name!r} must be a plant name")
    rec = m.get("plant")
    if rec is not None:
        rec = _obj(rec, "model.plant")
        _keys(rec, "model.plant", PLANT_KEYS, ("source_sha256",))
        for key, v in rec.items():
            text = key in ("ref", "source_sha256")
            ok = (isinstance(v, str) or (key == "ref" and v is None)) if text else _is_names(v)
            if not ok:
                raise ValueError(f"model.plant.{key}: {v!r} must be {'a string' if text else 'a list of names'}")
    try:
        plant = get_plant(name)
    except PlantError:
        ref = rec.get("ref") if rec else None
        loaded = [n for n in plant_names() if n not in BUILTIN_PLANTS]
        have = f" (loaded now: {', '.join(loaded)})" if loaded else ""
        if ref:  # the file's word only: say whose code that is before anyone runs it
            sha = str(rec.get("source_sha256", "")) if rec else ""
            whose = whose_source_hash(sha, ref)
            advice = (
                f"the file names {ref!r} as its plant's code, and --plant {ref} would import and run that code: "
                f"pass it only if that code is yours; the file's source hash {sha[:16]}... {whose}"
            )
        else:
            advice = "pass --plant module:PLANT"
        raise PlantError(
            f"model.name: {name!r} is neither a built-in plant ({', '.join(BUILTIN_PLANTS)}) nor a loaded "
            f"one{have}; tshc runs plant code only when you name it: {advice} (Python: tshc.plants.load_plant_ref)"
        ) from None
    if rec is not None and not plant.builtin and rec["source_sha256"] != plant.source_hash():
        raise PlantError(
            f"model.plant.source_sha256: the plant {name!r} loaded from {plant.source} has source hash "
            f"{plant.source_hash()[:16]}..., the file was made with {str(rec['source_sha256'])[:16]}...; the plant's "
            "code changed since the controller was certified, so its claims cannot be trusted"
        )
    if rec is not None and "states" in rec and list(rec["states"]) != list(plant.states):
        raise PlantError(f"model.plant.states: {rec['states']} differ from the plant's {list(plant.states)}")
    return plant


def params_to_dict(params: Any) -> dict:
    """A parameter record as a JSON object (the built-ins' own ``to_dict``; else every field as a float)."""
    if hasattr(params, "to_dict"):
        return params.to_dict()
    return {f.name: float(getattr(params, f.name)) for f in dataclasses.fields(params)}


def _model(doc: dict):
    m = _obj(doc["model"], "model")
    _keys(m, "model", ("name", "params", "plant"), ("name", "params"))
    plant = _plant(m)
    p = _obj(m["params"], "model.params")
    params_cls = plant.params
    known = list(plant.param_names)
    # fields the kernel does not pack (a footprint, semantics §10) and the gear ranges are optional
    other = [f.name for f in dataclasses.fields(params_cls) if f.name not in known]
    _keys(p, "model.params", known + other, known)
    vals: dict[str, Any] = {k: _number(v, f"model.params.{k}") for k, v in p.items() if k != "gears"}
    if "gears" in p:
        g = p["gears"]
        if not isinstance(g, list):
            raise ValueError(f"model.params.gears: must be a list of [v_lo, v_hi] pairs, got {type(g).__name__}")
        vals["gears"] = [_numbers(pair, f"model.params.gears[{i}]", 2) for i, pair in enumerate(g)]
    return params_cls.from_dict(vals) if hasattr(params_cls, "from_dict") else params_cls(**vals)


def _vvc(doc: dict) -> VVC:
    v = _obj(doc["vvc"], "vvc")
    _keys(v, "vvc", ("kind", "margin", "radius"), ("kind",))
    kind = v["kind"]
    if kind not in VVC_KINDS:
        raise ValueError(f"vvc.kind: {kind!r} is not one of {', '.join(VVC_KINDS)}")
    need = {"constant_margin": "margin", "spatial": "radius"}.get(kind)
    if need is not None and need not in v:
        raise ValueError(f"vvc.{need}: required for vvc.kind {kind!r}")
    kw = {k: _number(v[k], f"vvc.{k}") for k in ("margin", "radius") if k in v}
    return VVC(kind=kind, **kw)


def _features(doc: dict, plant: Plant) -> Features:
    f = _obj(doc["features"], "features")
    _keys(f, "features", ("name", "scale"), ("name", "scale"))
    if not isinstance(f["name"], str) or f["name"] not in plant.features:
        raise ValueError(f"features.name: {f['name']!r} is not one of {', '.join(plant.features)}")
    n = plant.features[f["name"]].n_scaled
    if not isinstance(f["scale"], list) or len(f["scale"]) != n:
        got = len(f["scale"]) if isinstance(f["scale"], list) else type(f["scale"]).__name__
        raise ValueError(f"features.scale: {f['name']} needs {n} entries, got {got}")
    return Features(name=f["name"], scale=tuple(_numbers(f["scale"], "features.scale", n)))


def _network(doc: dict, features: Features, n_outputs: int, n_inputs: int) -> tuple[MLP | RecurrentNet, np.ndarray]:
    n = _obj(doc["network"], "network")
    _keys(
        n,
        "network",
        ("kind", "layers", "activation", "gates", "params", "theta"),
        ("kind", "layers", "activation", "theta"),
    )
    if n["kind"] not in NETWORK_KINDS:
        raise ValueError(
            f"network.kind: {n['kind']!r} is not supported by this version of tshc "
            f"(supported: {', '.join(NETWORK_KINDS)})"
        )
    if n["activation"] not in ACTIVATIONS:
        raise ValueError(f"network.activation: {n['activation']!r} is not one of {', '.join(ACTIVATIONS)}")
    kind = n["kind"]
    layers = n["layers"]
    n_min = 2 if kind == "mlp" else 3
    if not (isinstance(layers, list) and len(layers) >= n_min and all(_is_int(k) and k >= 1 for k in layers)):
        what = "" if kind == "mlp" else " (inputs, >= 1 recurrent layer, outputs)"
        raise ValueError(f"network.layers: {layers!r} must be a list of >= {n_min} integers{what}, each >= 1")
    if kind == "mlp":
        if "gates" in n:
            raise ValueError("network.gates: only for network.kind lstm or gru")
    elif "gates" in n and n["gates"] != list(GATES[kind]):
        raise ValueError(
            f"network.gates: {n['gates']!r} must be {list(GATES[kind])} (the {kind} gate order of docs/format.md)"
        )
    net = make_network(kind, layers)
    if net.n_in != n_inputs:
        raise ValueError(
            f"network.layers: the first layer must have {n_inputs} inputs for features {features.name}, got {net.n_in}"
        )
    if net.n_out != n_outputs:
        raise ValueError(
            f"network.layers: {doc['model']['name']} needs {n_outputs} output{'s' if n_outputs > 1 else ''}, "
            f"got {net.n_out} "
            "(one per control channel, then one per gear of model.params.gears)"
        )
    theta = np.array(_numbers(n["theta"], "network.theta"), dtype=np.float64)
    if theta.size != net.n_params:
        raise ValueError(f"network.theta: network {kind} {layers} needs {net.n_params} parameters, got {theta.size}")
    if "params" in n:
        p = _obj(n["params"], "network.params")
        if isinstance(net, MLP):  # kind == "mlp"
            names = [f"{c}{k}" for k in range(len(layers) - 1) for c in "Wb"]
            views = [(f"{c}{k}", a) for k, (W, b) in enumerate(net.unflatten(theta)) for c, a in (("W", W), ("b", b))]
        else:
            names = net.param_names()
            views = [
                (f"{c}{k}", layer[c]) for k, layer in enumerate(net.unflatten(theta)) for c in "WUbp" if c in layer
            ]
        _keys(p, "network.params", names, names)
        for name, ref in views:
            try:
                arr = np.array(p[name], dtype=np.float64)
            except (TypeError, ValueError) as e:
                raise ValueError(f"network.params.{name}: not a numeric array ({e})") from None
            if arr.shape != ref.shape:
                raise ValueError(
                    f"network.params.{name}: shape {list(arr.shape)} should be {list(ref.shape)} for layers {layers}"
                )
            if not np.array_equal(arr.view(np.uint64), ref.view(np.uint64)):
                raise ValueError(
                    f"network.params.{name}: disagrees with network.theta (theta is "
                    "authoritative; remove params or rewrite them from theta)"
                )
    return net, theta


def path_key(r: dict) -> str:
    """The key of a result's path claim: ``path_m`` (written), or ``path_length`` (P) in files that have it."""
    return RESULT_P_KEY if RESULT_P_KEY in r and "path_m" not in r else "path_m"


def claimed_path_m(r: dict) -> float:
    """The driven path length (m, >= 0) a task's ``result`` claims: its ``path_m``, or minus the ``path_length``
    (P) of a file that records P."""
    return 0.0 - float(r[RESULT_P_KEY]) if path_key(r) == RESULT_P_KEY else float(r["path_m"])


def _result(r: Any, where: str, n_state: int) -> None:
    r = _obj(r, where)
    path = path_key(r)
    required = tuple(path if k == "path_m" else k for k in RESULT_KEYS)
    _keys(r, where, required + RESULT_OPTIONAL, required)
    if "clearance" in r:
        c = _number(r["clearance"], f"{where}.clearance", finite=False)
        if not c >= 0:
            raise ValueError(f"{where}.clearance: {c} must be a distance >= 0 m")
    if not isinstance(r["solved"], bool):
        raise ValueError(f"{where}.solved: {r['solved']!r} must be true or false")
    _integer(r["steps"], f"{where}.steps", 0)
    length = _number(r[path], f"{where}.{path}", finite=False)
    if path == "path_m" and length < 0:
        raise ValueError(f"{where}.path_m: {length} must be a driven path length >= 0 m")
    _numbers(r["final_state"], f"{where}.final_state", n_state, finite=False)


def _task(t: Any, k: int, plant: Plant) -> Task:
    w = f"tasks[{k}]"
    t = _obj(t, w)
    _keys(t, w, TASK_KEYS, ("start", "goal", "tolerance", "t_max"))
    start = _numbers(t["start"], f"{w}.start", plant.n_state)
    goal = _numbers(t["goal"], f"{w}.goal", plant.n_state)
    tol = _obj(t["tolerance"], f"{w}.tolerance")
    allowed = plant.tolerance_keys
    _keys(tol, f"{w}.tolerance", allowed, allowed)
    tol = {key: _number(val, f"{w}.tolerance.{key}") for key, val in tol.items()}
    for key, val in tol.items():
        if val < 0:
            raise ValueError(f"{w}.tolerance.{key}: {val} must be >= 0")
    t_max = _integer(t["t_max"], f"{w}.t_max", 1, 10_000_000)
    t_goal = _integer(t.get("t_goal", 1), f"{w}.t_goal", 1, t_max)
    obstacles = t.get("obstacles", [])
    if not isinstance(obstacles, list):
        raise ValueError(f"{w}.obstacles: must be a list of obstacles")
    obstacles = [obstacle_from(o, f"{w}.obstacles[{i}]") for i, o in enumerate(obstacles)]
    ws = t.get("workspace")
    if ws is not None:
        ws = _numbers(ws, f"{w}.workspace", 4, finite=False)
    if "result" in t:
        _result(t["result"], f"{w}.result", plant.n_state)
    try:
        pert = None
        if t.get("perturbation") is not None:  # a perturbed plant instance (robust training, tshc.robust)
            pert = Perturbation.from_dict(t["perturbation"])
            pert.check_for(plant, "perturbation")
        return Task(
            start=tuple(start),
            goal=tuple(goal),
            tolerance=tol,
            t_max=t_max,
            t_goal=t_goal,
            workspace=ws,
            perturbation=pert,
            obstacles=tuple(obstacles),
        )
    except ValueError as e:
        raise ValueError(f"{w}: {e}") from None


def _goal_tuples(v: Any, n_tasks: int, n_state: int) -> None:
    if not isinstance(v, list):
        raise ValueError(f"goal_tuples: must be a list, got {type(v).__name__}")
    for i, g in enumerate(v):
        w = f"goal_tuples[{i}]"
        g = _obj(g, w)
        _keys(g, w, ("task", "intended", "reached"), ("intended", "reached"))
        if "task" in g:
            _integer(g["task"], f"{w}.task", 0, n_tasks - 1)
        _numbers(g["intended"], f"{w}.intended", n_state)
        _numbers(g["reached"], f"{w}.reached", n_state, finite=False)


#: tshc's other controller files: format -> what the file is and what takes it (the refusal of a reader of
#: tshc-controller files says so)
OTHER_FORMATS = {
    "tshc-gym-controller/1": (
        "a Gymnasium-trained controller file (tshc train of a [gym] config, docs/gym.md); tshc verify re-simulates "
        "it through its environment, while plot, export, drive and the online controller take tshc-controller files"
    ),
    "tshc-partition/1": (
        "a partitioned controller file (several networks and a dispatcher); tshc verify, tshc export, tshc drive "
        "--start (a partition by start pose) and tshc.online.PartitionedController take it; each of its members "
        "is a tshc-controller file"
    ),
}


def check_format(doc: Any) -> dict:
    """The document as a dict if its ``format`` is one this version reads (:data:`FORMATS`), else ValueError
    (saying what the file is when it is another of tshc's files, :data:`OTHER_FORMATS`)."""
    doc = _obj(doc, "document")
    fmt = doc.get("format")
    if fmt in OTHER_FORMATS:
        raise ValueError(f"format: {fmt!r} is {OTHER_FORMATS[fmt]} ({', '.join(FORMATS)})")
    if fmt not in FORMATS:
        what = "missing" if fmt is None else f"{fmt!r} is not a tshc controller format"
        raise ValueError(f"format: {what}; a tshc controller file has one of {', '.join(FORMATS)}")
    return doc


def problem_from_dict(doc: dict) -> tuple[Problem, np.ndarray]:
    """Rebuild ``(Problem, theta)`` from a controller document alone (docs/format.md).

    Every malformed field raises ValueError naming its path (``network.layers``, ``tasks[3].t_max``, ...) and
    what is allowed. ``network.params``, when present, must equal theta bit for bit.
    """
    doc = check_format(doc)
    _keys(doc, "document", TOP_KEYS, ("format", "model", "vvc", "features", "network", "tasks"))
    if "tshc_version" in doc and not isinstance(doc["tshc_version"], str):
        raise ValueError(f"tshc_version: {doc['tshc_version']!r} must be a string")
    model = _model(doc)
    model_name = doc["model"]["name"]
    plant = get_plant(model_name)
    vvc = _vvc(doc)
    features = _features(doc, plant)
    net, theta = _network(
        doc, features, plant.n_control + getattr(model, "n_gears", 0), plant.features[features.name].n
    )
    tasks = doc["tasks"]
    if not isinstance(tasks, list) or not tasks:
        raise ValueError("tasks: must be a non-empty list of task objects")
    task_list = [_task(t, k, plant) for k, t in enumerate(tasks)]
    if "goal_tuples" in doc:
        _goal_tuples(doc["goal_tuples"], len(task_list), plant.n_state)
    if "training" in doc and doc["training"] is not None:
        _obj(doc["training"], "training")
    if "integrity" in doc:
        rec = _obj(doc["integrity"], "integrity")
        _keys(rec, "integrity", INTEGRITY_KEYS, INTEGRITY_KEYS)
        for k in INTEGRITY_KEYS:
            if not (isinstance(rec[k], str) and len(rec[k]) == 64):
                raise ValueError(f"integrity.{k}: {rec[k]!r} must be a sha256 digest (64 hex digits)")
    problem = Problem(
        tasks=TaskSet(task_list), network=net, features=features, model=model, vvc=vvc, model_name=model_name
    )
    return problem, theta


# --------------------------------------------------------------------------------------------- writing
def tshc_version() -> str:
    """``tshc.__version__`` if the package defines it, else the installed distribution's version."""
    import tshc

    v = getattr(tshc, "__version__", None)
    if v:
        return str(v)
    try:
        from importlib.metadata import version

        return version("tshc")
    except Exception:  # noqa: BLE001 - not installed (source checkout): still write a file
        return "unknown"


def evaluate_float64(problem: Problem, thetas: np.ndarray, backend: str = "numba"):
    """``tshc.engine.evaluate`` in float64, the precision every certificate is checked at."""
    from tshc.engine import evaluate

    return evaluate(problem, thetas, backend)


#: ``verify --backend auto``: up to this many task-steps (the sum of the tasks' t_max) the plain-Python reference
#: re-simulates a file faster than the numba kernel compiles: about 10,000 steps/s against a cold compile of
#: 23 s (idle) to 170-285 s (loaded 2-core machine); docs/benchmarks.md, benchmarks/bench_verify_backend.py.
AUTO_PYTHON_TASK_STEPS = 80_000


def auto_backend(problem: Problem) -> tuple[str, str]:
    """``(backend, why)`` for re-simulating ``problem`` once: numba when its kernel is compiled on this machine or
    the file is large, the plain-Python reference when compiling would take longer than re-simulating."""
    from tshc.engine.numba_cpu import kernel_is_compiled

    if kernel_is_compiled(problem):
        return "numba", "its kernel is compiled on this machine"
    work = sum(t.t_max for t in problem.tasks)
    if work <= AUTO_PYTHON_TASK_STEPS:
        return "python", f"{work} task-steps: faster than compiling the numba kernel"
    return "numba", f"{work} task-steps: compiling the numba kernel (once per machine) pays off"


def controller_dict(
    problem: Problem,
    theta: np.ndarray,
    training: dict | None = None,
    results: Any = None,
    backend: str = "numba",
) -> dict:
    """The controller document (docs/format.md) for ``theta`` on ``problem``.

    Every task's ``result`` comes from a float64 re-simulation (``tshc.engine.evaluate``); ``results`` lets a
    caller pass an EvalResult it already has for exactly this theta (shape [1, n_tasks]).
    """
    theta = np.asarray(theta, dtype=np.float64).reshape(-1)
    if theta.size != problem.n_params:
        raise ValueError(
            f"theta: network {list(problem.network.layers)} needs {problem.n_params} parameters, got {theta.size}"
        )
    if results is None:
        results = evaluate_float64(problem, theta[None], backend)
    if np.shape(results.solved) != (1, problem.n_tasks):
        raise ValueError(
            f"results: expected an EvalResult of shape [1, {problem.n_tasks}] for this theta, "
            f"got {list(np.shape(results.solved))}"
        )
    tasks, tuples = [], []
    clear = _clearances(problem, theta)
    for k, task in enumerate(problem.tasks):
        final = [float(c) for c in results.final_state[0, k]]
        solved = bool(results.solved[0, k])
        d = task.to_dict()
        d["result"] = {
            "solved": solved,
            "steps": int(results.steps[0, k]),
            "path_m": path_m(results.path[0, k]),
            "final_state": final,
        }
        if clear[k] is not None:
            d["result"]["clearance"] = clear[k]
        tasks.append(d)
        if solved:
            tuples.append({"task": k, "intended": list(task.goal), "reached": final})
    doc = {
        "format": FORMAT,
        "tshc_version": tshc_version(),
        "model": {
            "name": problem.model_name,
            "params": params_to_dict(problem.model),
            "plant": plant_record(problem.plant),
        },
        "vvc": problem.vvc.to_dict(),
        "features": problem.features.to_dict(),
        "network": _network_dict(problem.network, theta),
        "tasks": tasks,
        "goal_tuples": tuples,
    }
    if training is not None:
        doc["training"] = dict(training)
    doc["integrity"] = {"theta_sha256": theta_sha256(theta), "claims_sha256": claims_sha256(doc)}
    return doc


# --------------------------------------------------------------------------------------------- integrity
INTEGRITY_KEYS = ("theta_sha256", "claims_sha256")
#: The fields the claims hash covers (``network`` without ``theta`` and ``params``, which theta's hash covers).
CLAIM_KEYS = ("model", "vvc", "features", "network", "tasks", "goal_tuples")


class IntegrityError(ValueError):
    """A controller file whose theta or claims differ from the hashes it was written with."""


def theta_sha256(theta: Any) -> str:
    """sha256 of theta as little-endian float64 bytes (docs/format.md, ``integrity``)."""
    return hashlib.sha256(np.ascontiguousarray(np.asarray(theta, dtype=np.float64), dtype="<f8").tobytes()).hexdigest()


def claims_sha256(doc: dict) -> str:
    """sha256 of the claims (:data:`CLAIM_KEYS`) as canonical JSON: keys sorted, no spaces, floats as ``repr``."""
    claims = {k: doc[k] for k in CLAIM_KEYS if k in doc}
    if isinstance(claims.get("network"), dict):
        claims["network"] = {k: v for k, v in claims["network"].items() if k not in ("theta", "params")}
    text = json.dumps(claims, sort_keys=True, separators=(",", ":"), default=json_default)
    return hashlib.sha256(text.encode("utf-8")).hexdigest()


def integrity_issues(doc: dict) -> list[str]:
    """What does not match the recorded ``integrity`` hashes; empty when both match or the file records none
    (files written before the hashes existed are read without the check)."""
    rec = doc.get("integrity")
    if rec is None:
        return []
    if not isinstance(rec, dict) or any(not isinstance(rec.get(k), str) for k in INTEGRITY_KEYS):
        return [f"integrity: {rec!r} must be an object with {', '.join(INTEGRITY_KEYS)}"]
    out = []
    net: dict = doc["network"] if isinstance(doc.get("network"), dict) else {}
    try:
        got = theta_sha256(np.array(net.get("theta"), dtype=np.float64))
    except (TypeError, ValueError):
        got = "(theta is not a list of numbers)"
    if got != rec["theta_sha256"]:
        out.append(
            f"integrity.theta_sha256: network.theta was changed after the file was written (sha256 {got[:16]}..., "
            f"recorded {rec['theta_sha256'][:16]}...)"
        )
    got = claims_sha256(doc)
    if got != rec["claims_sha256"]:
        out.append(
            f"integrity.claims_sha256: the claims ({', '.join(CLAIM_KEYS)}) were changed after the file was "
            f"written (sha256 {got[:16]}..., recorded {rec['claims_sha256'][:16]}...)"
        )
    return out


def require_integrity(doc: dict, where: str) -> None:
    """Raise :class:`IntegrityError` when ``doc`` does not match its recorded hashes (:func:`integrity_issues`)."""
    _obj(doc, where)
    issues = integrity_issues(doc)
    if issues:
        raise IntegrityError(
            f"{where}: {'; '.join(issues)}; the file's certificate does not cover it. Use the file as written, or "
            "pass --no-check-hash (Python: check_hash=False) to use it anyway"
        )


def _clearances(problem: Problem, theta: np.ndarray) -> list[float | None]:
    """Per task with obstacles: the smallest footprint-obstacle distance along the trajectory (semantics §10)."""
    if not problem.has_obstacles:
        return [None] * problem.n_tasks
    from tshc.engine import clearances

    return clearances(problem, theta)


def _network_dict(net: MLP | RecurrentNet, theta: np.ndarray) -> dict:
    """``network`` (docs/format.md): kind, layers, output activation, (recurrent: the gate order), params, theta."""
    d: dict = {"kind": net.kind, "layers": list(net.layers), "activation": "tanh"}
    if net.kind in GATES:
        d["gates"] = list(GATES[net.kind])
    d["params"] = net.named_params(theta)
    d["theta"] = theta.tolist()
    return d


def write_controller(path: str | os.PathLike, doc: dict) -> Path:
    """Write ``doc`` to ``path`` atomically (:func:`write_text_atomic`): a failed write leaves an existing file
    untouched. Floats are written with ``repr`` and read back bit for bit. The file is valid JSON: a non-finite
    number (a crash on a non-finite state leaves NaN in ``final_state``) is written as null, and the top-level
    ``non_finite`` object records its place and value ({"tasks[3].result.final_state[0]": "nan"}), which
    :func:`read_controller` puts back."""
    return write_json(path, doc)


_NON_FINITE = {"nan": math.nan, "inf": math.inf, "-inf": -math.inf}


def restore_non_finite(doc: Any) -> Any:
    """Put back the numbers a file's ``non_finite`` object records (and drop it); ValueError naming a bad entry."""
    if not isinstance(doc, dict) or "non_finite" not in doc:
        return doc
    rec = doc.pop("non_finite")
    if not isinstance(rec, dict):
        raise ValueError(f"non_finite: must be an object of path -> 'nan' | 'inf' | '-inf', got {rec!r}")
    for where, what in rec.items():
        if not isinstance(what, str) or what not in _NON_FINITE:
            raise ValueError(f"non_finite.{where}: {what!r} must be 'nan', 'inf' or '-inf'")
        parts = [p for p in re.split(r"\.|\[(\d+)\]", where) if p]
        node: Any = doc
        try:
            for key in parts[:-1]:
                node = node[int(key)] if key.isdigit() and isinstance(node, list) else node[key]
            last = parts[-1]
            idx: Any = int(last) if last.isdigit() and isinstance(node, list) else last
            if node[idx] is not None:
                raise ValueError(f"non_finite.{where}: the field holds {node[idx]!r}, not null")
            node[idx] = _NON_FINITE[what]
        except (KeyError, IndexError, TypeError):
            raise ValueError(f"non_finite.{where}: no such field in the document") from None
    return doc


def read_controller(path: str | os.PathLike, check_hash: bool = False) -> dict:
    """Load a controller file and check its ``format`` (docs/format.md); the fields are checked by
    ``problem_from_dict``. ``check_hash``: also refuse a file that does not match its recorded hashes
    (:func:`require_integrity`)."""
    try:
        with open(path, encoding="utf-8") as f:
            doc = json.load(f)
    except json.JSONDecodeError as e:
        raise ValueError(f"{path}: not a JSON document ({e})") from None
    doc = check_format(restore_non_finite(doc))
    if check_hash:
        require_integrity(doc, str(path))
    return doc


# --------------------------------------------------------------------------------------------- verifying
def _close(claim: float, sim: float, rtol: float = RTOL) -> bool:
    if not (math.isfinite(claim) and math.isfinite(sim)):
        return claim == sim or (math.isnan(claim) and math.isnan(sim))
    return abs(claim - sim) <= rtol * max(1.0, abs(sim))


def verify(doc: dict, backend: str = "auto") -> list[str]:
    """Re-simulate every task in float64 and list the claims that do not hold (docs/format.md); empty = certificate
    holds. ``backend``: ``numba``, ``python`` or ``auto`` (:func:`auto_backend`: numba when its kernel is
    compiled, else the plain-Python reference for small files).

    Checked: every task has a ``result``; ``solved`` and ``steps`` exactly; ``path_m`` (or the ``path_length``
    of a file that records P) and ``final_state`` to ``RTOL`` (scaled by ``max(1, |value|)``); a solved claim's
    final state lies within the task's tolerances; each goal tuple belongs to a solved task and names its goal
    and the re-simulated final state. On the ``python`` backend (the reference, libm) the rule of
    :data:`REFERENCE_RTOL` instead, and the largest difference from the file's numbers is logged (``tshc`` logger).
    """
    try:
        problem, theta = problem_from_dict(doc)
    except ValueError as e:  # PlantError included: a plant that is not loaded or whose code changed
        return [f"invalid controller file: {e}"]
    if backend == "auto":
        backend = auto_backend(problem)[0]
    res = evaluate_float64(problem, theta[None], backend)
    ctx = plant_context(problem)
    issues: list[str] = []
    clear = _clearances(problem, theta)
    reference = backend == "python"
    rtol = REFERENCE_RTOL if reference else RTOL
    largest: list[tuple[float, str]] = [(0.0, "")]

    def close(claim: float, sim: float, where: str, compared: bool = True) -> bool:
        d = abs(claim - sim) / max(1.0, abs(sim)) if math.isfinite(claim) and math.isfinite(sim) else 0.0
        if d > largest[0][0]:
            largest[0] = (d, where)
        return _close(claim, sim, rtol) or not compared

    for k, (task, td) in enumerate(zip(problem.tasks, doc["tasks"], strict=True)):
        w = f"tasks[{k}]"
        r = td.get("result")
        if r is None:
            issues.append(f"{w}: no result claim to verify")
            continue
        s_solved, s_steps = bool(res.solved[0, k]), int(res.steps[0, k])
        s_path, s_final = float(res.path[0, k]), [float(c) for c in res.final_state[0, k]]
        strict = not (reference and not r["solved"])  # the reference compares an unsolved task's numbers for the log
        if r["solved"] != s_solved:
            issues.append(
                f"{w}: claims solved={r['solved']}, re-simulation gives solved={s_solved} after {s_steps} steps"
            )
        if r["steps"] != s_steps and strict:
            issues.append(f"{w}: claims steps={r['steps']}, re-simulation gives {s_steps}")
        key = path_key(r)
        s_claim = s_path if key == RESULT_P_KEY else path_m(s_path)  # compared in the file's own sign
        if not close(float(r[key]), s_claim, f"{w}.{key}", strict):
            issues.append(f"{w}: claims {key}={r[key]!r}, re-simulation gives {s_claim!r}")
        bad = [
            i
            for i in range(len(s_final))
            if not close(float(r["final_state"][i]), s_final[i], f"{w}.final_state[{i}]", strict)
        ]
        if bad:
            issues.append(
                f"{w}: claims final_state={r['final_state']}, re-simulation gives {s_final} (components {bad} differ)"
            )
        ck = clear[k]
        if ck is not None and not _close(float(r.get("clearance", math.nan)), ck):  # the kernel's, on any backend
            issues.append(f"{w}: claims clearance={r.get('clearance')!r}, re-simulation gives {clear[k]!r} m")
        if r["solved"]:
            fs = [float(c) for c in r["final_state"]]
            if not (all(math.isfinite(c) for c in fs) and goal_flag(ctx, fs, task.goal, task.tolerance)):
                issues.append(
                    f"{w}: claims solved but its final_state {fs} is not within the tolerances "
                    f"{task.tolerance} of the goal {list(task.goal)}"
                )
    for i, g in enumerate(doc.get("goal_tuples") or []):
        w = f"goal_tuples[{i}]"
        k = g.get("task")
        if k is None:  # older writers: find the task by its goal
            ks = [j for j, t in enumerate(problem.tasks) if list(t.goal) == [float(c) for c in g["intended"]]]
            if not ks:
                issues.append(f"{w}: intended {g['intended']} is the goal of no task")
                continue
            k = ks[0]
        if [float(c) for c in g["intended"]] != list(problem.tasks[k].goal):
            issues.append(f"{w}: intended {g['intended']} is not the goal of tasks[{k}]")
        if not res.solved[0, k]:
            issues.append(f"{w}: tasks[{k}] is not solved on re-simulation, so it has no reached goal")
        sim = [float(c) for c in res.final_state[0, k]]
        if not all(_close(float(a), b, rtol) for a, b in zip(g["reached"], sim, strict=True)):
            issues.append(f"{w}: reached {g['reached']} differs from the re-simulated final state {sim} of tasks[{k}]")
    if reference:
        d, where = largest[0]
        log.info(
            "verify on the plain-Python reference: the largest difference from the file's numbers is %.3g relative%s "
            "(the reference rule: solved claims exactly, a solved task's steps exactly and its path length and final "
            "state to %g)",
            d,
            f", {where}" if where else "",
            REFERENCE_RTOL,
        )
    return issues
