"""The gym controller file ``tshc-gym-controller/1``: the env, the network, the success rule and every task's
claimed result (:func:`gym_controller_dict`, :func:`write_gym_controller`), read back into its problem
(:func:`gym_problem_from_dict`) and re-simulated (:func:`verify_gym_file`); docs/gym.md."""

from __future__ import annotations

import json
import math
import os
from collections.abc import Callable, Iterable
from pathlib import Path
from typing import Any

import numpy as np

from tshc.engine import EvalResult
from tshc.files.validate import is_int, is_num
from tshc.gym.evaluator import evaluate_gym
from tshc.gym.plant import MAX_STEPS_RANGE, GymnasiumMissingError, GymProblem, GymTask, require_gymnasium
from tshc.gym.success import (
    GymImportRefused,
    check_env_id_import,
    import_allowed,
    module_source_sha256,
    resolve_import_path,
    success_import_path,
)
from tshc.problem.networks import GATES, MLP, NETWORK_KINDS, RecurrentNet, make_network

GYM_FORMAT = "tshc-gym-controller/1"
#: Relative tolerance of :func:`verify_gym_dict` on the return and the final observation (exact on solved / steps).
RTOL = 1e-9


class GymFileError(ValueError):
    """A gym controller file (or its part) that is not valid; the message starts with the field's name."""


def gymnasium_version() -> str:
    """The installed gymnasium's version (what a gym controller file records)."""
    return str(getattr(require_gymnasium(), "__version__", "unknown"))


def _success_doc(problem: GymProblem) -> dict:
    rule, arg = problem.success_rule
    if rule == "terminated":
        return {"rule": "terminated"}
    if rule == "info":
        return {"rule": "info", "key": arg}
    path = success_import_path(arg)
    digest, _ = module_source_sha256(path.partition(":")[0])
    return {"rule": "callable", "import_path": path, "module_sha256": digest}


def _network_doc(net: MLP | RecurrentNet, theta: np.ndarray) -> dict:
    d: dict = {"kind": net.kind, "layers": list(net.layers), "activation": "tanh"}
    if net.kind in GATES:
        d["gates"] = list(GATES[net.kind])
    d["theta"] = [float(v) for v in theta]
    return d


def gym_controller_dict(
    problem: GymProblem, theta: np.ndarray, result: EvalResult | None = None, training: dict | None = None
) -> dict:
    """The ``tshc-gym-controller/1`` document of ``theta`` on ``problem``; ``result`` is its EvalResult of shape
    [1, n_tasks] (None: simulated here, in this process)."""
    from tshc.files.controller_file import tshc_version

    theta = np.asarray(theta, dtype=np.float64).reshape(-1)
    if theta.size != problem.n_params:
        raise ValueError(
            f"theta: network {list(problem.network.layers)} needs {problem.n_params} parameters, got {theta.size}"
        )
    if result is None:
        result = evaluate_gym(problem, theta[None], workers=1)
    if np.shape(result.solved) != (1, problem.n_tasks):
        raise ValueError(
            f"result: expected an EvalResult of shape [1, {problem.n_tasks}] for this theta, "
            f"got {list(np.shape(result.solved))}"
        )
    tasks = []
    for k, t in enumerate(problem.tasks):
        tasks.append(
            {
                "seed": t.seed,
                "options": t.options,
                "max_steps": t.max_steps,
                "result": {
                    "solved": bool(result.solved[0, k]),
                    "steps": int(result.steps[0, k]),
                    "ret": float(result.ret[0, k]),
                    "final_observation": [float(v) for v in result.final_state[0, k]],
                },
            }
        )
    assert problem.obs_scale is not None  # resolved by GymProblem
    doc = {
        "format": GYM_FORMAT,
        "tshc_version": tshc_version(),
        "gymnasium_version": gymnasium_version(),
        "env": {"id": problem.env_id, "kwargs": problem.env_kwargs, "max_episode_steps": problem.max_episode_steps},
        "network": _network_doc(problem.network, theta),
        "obs_scale": list(problem.obs_scale),
        "action": {"low": list(problem.action_low), "high": list(problem.action_high), "dtype": problem.action_dtype},
        "success": _success_doc(problem),
        "t_goal": problem.t_goal,
        "tasks": tasks,
        "semantics": "solved: success rule held t_goal consecutive steps; steps: env steps; ret: sum of env "
        "rewards (J); P = -steps; docs/gym.md",
    }
    if training is not None:
        doc["training"] = dict(training)
    return doc


def write_gym_controller(path: str | os.PathLike, doc: dict) -> Path:
    """Write ``doc`` atomically (floats with ``repr``: they read back bit for bit)."""
    from tshc.files.runfiles import write_text_atomic

    return write_text_atomic(path, json.dumps(doc, indent=1) + "\n")


def read_gym_controller(path: str | os.PathLike) -> dict:
    """Load a gym controller file and check its ``format``."""
    try:
        with open(path, encoding="utf-8") as f:
            doc = json.load(f)
    except (OSError, json.JSONDecodeError, UnicodeDecodeError) as e:
        raise GymFileError(f"document: {path} is not a readable JSON file ({e})") from None
    if not isinstance(doc, dict) or doc.get("format") != GYM_FORMAT:
        fmt = doc.get("format") if isinstance(doc, dict) else None
        raise GymFileError(f"format: {fmt!r} is not {GYM_FORMAT!r}")
    return doc


def _success_from_doc(s: Any, allow_import: bool | str | Iterable[str]) -> str | Callable:
    """The success rule a file records; a callable only when allowed and its module source hashes as recorded."""
    if not isinstance(s, dict):
        raise GymFileError(f"success: expected a table with 'rule', got {s!r}")
    rule = s.get("rule")
    if rule == "terminated":
        return "terminated"
    if rule == "info":
        key = s.get("key")
        if not isinstance(key, str) or not key:
            raise GymFileError(f"success.key: {key!r} must be a non-empty string (the info key)")
        return f"info:{key}"
    if rule != "callable":
        raise GymFileError(f"success.rule: {rule!r} is not one of terminated, info, callable")
    path, digest = s.get("import_path"), s.get("module_sha256")
    if not isinstance(path, str) or path.count(":") != 1 or not all(path.split(":")):
        raise GymFileError(f"success.import_path: {path!r} must be a string module:qualname")
    if not isinstance(digest, str) or len(digest) != 64:
        raise GymFileError(f"success.module_sha256: {digest!r} must be a sha256 hex digest (64 characters)")
    if not import_allowed(path, allow_import):
        raise GymImportRefused(
            f"success.import_path: {path!r} would be imported and run; allow it with allow_import=True or by naming "
            f"it (tshc verify --allow-import {path})"
        )
    module = path.partition(":")[0]
    try:
        now, origin = module_source_sha256(module)
    except ValueError as e:
        raise GymImportRefused(f"success.import_path: {e}") from None
    if now != digest:
        raise GymImportRefused(
            f"success.module_sha256: the source of module {module!r} ({origin}) has sha256 {now}, the file records "
            f"{digest}; refusing to import a predicate whose source changed"
        )
    try:
        fn = resolve_import_path(path)
    except (ImportError, AttributeError) as e:
        raise GymImportRefused(f"success.import_path: {path!r} does not import ({e})") from None
    if not callable(fn):
        raise GymFileError(f"success.import_path: {path!r} is not callable")
    return fn


def gym_problem_from_dict(doc: dict, allow_import: bool | str | Iterable[str] = False) -> tuple[GymProblem, np.ndarray]:
    """Rebuild ``(problem, theta)`` from a gym controller document; GymFileError names an invalid field,
    GymImportRefused a success predicate that may not be imported."""
    if not isinstance(doc, dict) or doc.get("format") != GYM_FORMAT:
        fmt = doc.get("format") if isinstance(doc, dict) else None
        raise GymFileError(f"format: {fmt!r} is not {GYM_FORMAT!r}")
    env = doc.get("env")
    if not isinstance(env, dict) or not isinstance(env.get("id"), str):
        raise GymFileError("env.id: missing; expected a table env with a string id")
    check_env_id_import(env["id"], allow_import, "env.id")
    kwargs = env.get("kwargs", {})
    if not isinstance(kwargs, dict):
        raise GymFileError(f"env.kwargs: {kwargs!r} must be a table")
    net_doc = doc.get("network")
    if not isinstance(net_doc, dict):
        raise GymFileError("network: missing; expected a table with kind, layers, theta")
    kind, layers = net_doc.get("kind", "mlp"), net_doc.get("layers")
    if kind not in NETWORK_KINDS:
        raise GymFileError(f"network.kind: {kind!r} is not one of {', '.join(NETWORK_KINDS)}")
    if not isinstance(layers, list) or not all(is_int(n) and n >= 1 for n in layers):
        raise GymFileError(f"network.layers: {layers!r} must list integer layer sizes, each >= 1")
    try:
        net = make_network(kind, layers)
    except ValueError as e:
        raise GymFileError(str(e)) from None
    theta = net_doc.get("theta")
    if not isinstance(theta, list) or len(theta) != net.n_params or not all(is_num(v) for v in theta):
        raise GymFileError(f"network.theta: must list {net.n_params} numbers for {kind} {layers}")
    theta_arr = np.array(theta, dtype=np.float64)
    if not np.all(np.isfinite(theta_arr)):
        raise GymFileError("network.theta: every entry must be finite")
    tasks_doc = doc.get("tasks")
    if not isinstance(tasks_doc, list) or not tasks_doc:
        raise GymFileError("tasks: must be a non-empty list of tables with seed, options, max_steps, result")
    tasks = []
    for k, t in enumerate(tasks_doc):
        if not isinstance(t, dict):
            raise GymFileError(f"tasks[{k}]: expected a table, got {type(t).__name__}")
        try:
            # unchecked values from the file: GymTask validates them (a missing seed is refused there)
            tasks.append(GymTask(t.get("seed"), t.get("options"), t.get("max_steps")))  # type: ignore[arg-type]
        except ValueError as e:
            raise GymFileError(f"tasks[{k}].{e}") from None
        if tasks[-1].max_steps is None:
            raise GymFileError(f"tasks[{k}].max_steps: missing; an integer in [1, {MAX_STEPS_RANGE[1]}]")
    t_goal = doc.get("t_goal", 1)
    success = _success_from_doc(doc.get("success"), allow_import)
    scale = doc.get("obs_scale")
    if not isinstance(scale, list):
        raise GymFileError(f"obs_scale: {scale!r} must be a list of numbers > 0")
    try:
        problem = GymProblem(
            env_id=env["id"],
            env_kwargs=kwargs,
            tasks=tuple(tasks),
            network=net,
            obs_scale=tuple(scale),
            success=success,
            t_goal=t_goal,
        )
    except GymnasiumMissingError:
        raise
    except ValueError as e:
        raise GymFileError(str(e)) from None
    return problem, theta_arr


def _close(claim: float, sim: float) -> bool:
    if not (math.isfinite(claim) and math.isfinite(sim)):
        return claim == sim or (math.isnan(claim) and math.isnan(sim))
    return abs(claim - sim) <= RTOL * max(1.0, abs(sim))


def verify_gym_dict(doc: dict, allow_import: bool | str | Iterable[str] = False) -> list[str]:
    """Re-simulate every task of a gym controller document (its seeds, options and max_steps, in this process)
    and list the claims that do not hold; empty: the certificate holds.

    Checked: solved and steps exactly, ret and final_observation to ``RTOL`` (scaled by ``max(1, |value|)``), and
    that the env's action bounds are the recorded ones. Raises GymFileError (invalid file) or GymImportRefused.
    """
    problem, theta = gym_problem_from_dict(doc, allow_import)
    issues: list[str] = []
    act = doc.get("action") or {}
    if not isinstance(act, dict):
        raise GymFileError(f"action: {act!r} must be a table of the env's action bounds low and high")
    for key, have in (("low", problem.action_low), ("high", problem.action_high)):
        rec = act.get(key)
        if rec is not None and not (isinstance(rec, list) and all(is_num(v) for v in rec)):
            raise GymFileError(f"action.{key}: {rec!r} must be a list of numbers")
        if rec is not None and [float(v) for v in rec] != list(have):
            issues.append(f"action.{key}: the file records {rec}, the env has {list(have)}")
    res = evaluate_gym(problem, theta[None], workers=1)
    for k, td in enumerate(doc["tasks"]):
        w = f"tasks[{k}]"
        r = td.get("result")
        if not isinstance(r, dict) or not all(x in r for x in ("solved", "steps", "ret")):
            issues.append(f"{w}.result: no claim (solved, steps, ret) to verify")
            continue
        s_solved, s_steps, s_ret = bool(res.solved[0, k]), int(res.steps[0, k]), float(res.ret[0, k])
        if r["solved"] is not s_solved:
            issues.append(f"{w}: claims solved={r['solved']}, re-simulation gives {s_solved} after {s_steps} steps")
        if r["steps"] != s_steps:
            issues.append(f"{w}: claims steps={r['steps']}, re-simulation gives {s_steps}")
        if not (is_num(r["ret"]) and _close(float(r["ret"]), s_ret)):
            issues.append(f"{w}: claims ret={r['ret']!r}, re-simulation gives {s_ret!r}")
        fo = r.get("final_observation")
        sim = [float(v) for v in res.final_state[0, k]]
        same = isinstance(fo, list) and len(fo) == len(sim) and all(is_num(a) for a in fo)
        if fo is not None and not (same and all(_close(float(a), b) for a, b in zip(fo, sim, strict=True))):
            issues.append(f"{w}: claims final_observation={fo}, re-simulation gives {sim}")
    have_v, now_v = doc.get("gymnasium_version"), gymnasium_version()
    if issues and have_v != now_v:
        issues.append(f"gymnasium_version: the file was written with gymnasium {have_v}, this is {now_v}")
    return issues


def verify_gym_file(path: str | os.PathLike, allow_import: bool | str | Iterable[str] = False) -> list[str]:
    """:func:`verify_gym_dict` of the file at ``path``."""
    return verify_gym_dict(read_gym_controller(path), allow_import)


def is_gym_controller(doc: Any) -> bool:
    """Whether a parsed JSON document is a gym controller file."""
    return isinstance(doc, dict) and doc.get("format") == GYM_FORMAT
