"""A kinematic-bicycle controller file as CommonRoad motion primitives (``tshc export --format commonroad``).

Every certified task of the file (``result.solved``; perturbed instances of robust training are left out) is
re-simulated in float64 with the plain-Python reference of the engine (:func:`tshc.engine.reference.rollout`,
the plant's own functions) and becomes one motion primitive: its closed-loop trajectory as a list of CommonRoad
``KSState`` s (commonroad-io), one state per control period ``ts``, which is the primitive's time step.

State mapping (semantics §1-2 against CommonRoad's kinematic single-track model KS): tshc's state is the rear
axle ``(x, y)``, heading ``psi`` and speed ``v``; KS integrates the rear axle too, but a CommonRoad ``KSState``
carries the position of the centre of gravity, ``b`` (CoG to rear axle) ahead of the rear axle along the
heading, which is what ``commonroad_dc``'s feasibility checker converts back. So state k of a primitive is
``position = (x_k, y_k) + b (cos psi_k, sin psi_k)``, ``orientation = psi_k``, ``velocity = v_k`` and
``steering_angle`` = the steering angle applied in step k - 1 (the actuator memory ``delta_prev``, 0 at the
start), ``time_step = k``; the whole trajectory is moved into the frame of its first state, so every primitive
starts at position (0, 0) with orientation 0 and time step 0, as commonroad-search attaches primitives. KS's
inputs are the steering velocity and the longitudinal acceleration: tshc's steering and speed rate limits.

The vehicle is the CommonRoad vehicle (1 FORD_ESCORT, 2 BMW_320i, 3 VW_VANAGON, ``vehiclemodels``) whose
wheelbase ``a + b`` the controller's ``model.params.wheelbase`` equals (within :data:`WHEELBASE_TOL`); a file
whose steering angle, steering rate, acceleration or speed limits exceed that vehicle's KS limits is refused
(:func:`check_limits`), so every command the controller can give is a KS input. The friction circle of KS
(``a_long^2 + (v psi_dot)^2 <= a_max^2``) is not a tshc limit; the trajectories of ``examples/commonroad_bmw320i.toml``
stay inside it (tests/test_export_commonroad.py checks every primitive with ``commonroad_dc.feasibility``).

The file follows the element layout commonroad-search's motion-primitive reader reads: ``MotionPrimitiveFile``
with ``VehicleType`` and ``Trajectories``; one ``Trajectory`` per primitive with ``Duration`` (deci-seconds),
``Initial`` and ``Final`` (``x``, ``y``, ``steering_angle``, ``velocity``, ``orientation``, ``time_step``) and
``Path``, the states in between as ``State`` elements. tshc adds what that reader skips: the file's time step
(``TimeStep``), the tolerances of the successor relation (``SuccessorTolerance``), where it comes from
(``Source``), and per ``Trajectory`` its ``id`` and ``task`` (attributes) and ``Successors`` (the ids, space
separated).

Successor relation: primitive j may follow primitive i when i's final state lies in j's start set, the states
whose velocity and steering angle differ from j's initial ones by at most ``speed_tol`` (m/s) and ``steer_tol``
(rad) (:data:`SPEED_TOL`, :data:`STEER_TOL` by default; position and orientation do not matter, a primitive is
attached to any pose). commonroad-search's own connectivity test is stricter (less than 0.01 m/s and 0.01 rad).
"""

from __future__ import annotations

import importlib
import importlib.util
import json
import math
import os
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from tshc.files.controller_file import RTOL, check_format, problem_from_dict, read_controller, theta_sha256
from tshc.files.runfiles import write_text_atomic

#: the packages of the ``commonroad`` extra, by import name (PyPI name in the install hint)
EXTRA = {"commonroad": "commonroad-io", "vehiclemodels": "commonroad-vehicle-models"}
INSTALL_HINT = "pip install 'tshc[commonroad]'"
#: CommonRoad's vehicles: id -> the VehicleType name commonroad-search reads
VEHICLE_TYPES = {1: "FORD_ESCORT", 2: "BMW_320i", 3: "VW_VANAGON"}
#: |wheelbase - (a + b)| up to which a controller's wheelbase is a CommonRoad vehicle's (m)
WHEELBASE_TOL = 1e-6
#: default tolerances of the successor relation: velocity (m/s) and steering angle (rad)
SPEED_TOL = 0.15
STEER_TOL = 0.1


class ClaimError(Exception):
    """A task's certificate does not hold on re-simulation (the file does not verify)."""


def missing_extra() -> list[str]:
    """The packages of the ``commonroad`` extra that are not installed (empty when all are there); imports none."""
    return [dist for mod, dist in EXTRA.items() if importlib.util.find_spec(mod) is None]


def require_extra() -> None:
    """RuntimeError with the install hint when the ``commonroad`` extra is incomplete."""
    missing = missing_extra()
    if missing:
        raise RuntimeError(f"--format commonroad needs {', '.join(missing)} (the commonroad extra): {INSTALL_HINT}")


def vehicle_parameters(vehicle: int) -> Any:
    """``vehiclemodels``' parameter record of CommonRoad vehicle ``vehicle`` (1, 2 or 3)."""
    if vehicle not in VEHICLE_TYPES:
        raise ValueError(f"vehicle: {vehicle!r} is not a CommonRoad vehicle (1, 2 or 3)")
    mod = importlib.import_module(f"vehiclemodels.parameters_vehicle{vehicle}")
    return getattr(mod, f"parameters_vehicle{vehicle}")()


def vehicle_of(model: Any) -> int:
    """The CommonRoad vehicle whose wheelbase ``a + b`` is ``model.wheelbase`` (ValueError naming the field)."""
    known = {v: vehicle_parameters(v) for v in VEHICLE_TYPES}
    for v, p in known.items():
        if abs(model.wheelbase - (p.a + p.b)) <= WHEELBASE_TOL:
            return v
    have = ", ".join(f"{v} {VEHICLE_TYPES[v]} {p.a + p.b!r} m" for v, p in known.items())
    raise ValueError(
        f"model.params.wheelbase: {model.wheelbase!r} m is the wheelbase a + b of no CommonRoad vehicle ({have})"
    )


def check_limits(model: Any, vehicle: int) -> None:
    """Refuse (ValueError naming the field) channel limits beyond the KS limits of CommonRoad ``vehicle``: steering
    angle, steering velocity, speed, and acceleration (braking down to ``-a_max``; accelerating up to the positive
    limit at the highest speed, ``a_max v_switch / max(v_max, v_switch)``)."""
    p = vehicle_parameters(vehicle)
    s, lo = p.steering, p.longitudinal
    name = f"CommonRoad vehicle {vehicle} ({VEHICLE_TYPES[vehicle]})"
    a_pos = lo.a_max * lo.v_switch / max(model.v_max, lo.v_switch)
    bounds = (
        ("delta_min", ">=", s.min, "rad", "steering angle"),
        ("delta_max", "<=", s.max, "rad", "steering angle"),
        ("ddelta_min", ">=", s.v_min, "rad/s", "steering velocity"),
        ("ddelta_max", "<=", s.v_max, "rad/s", "steering velocity"),
        ("v_min", ">=", lo.v_min, "m/s", "velocity"),
        ("v_max", "<=", lo.v_max, "m/s", "velocity"),
        ("dv_min", ">=", -lo.a_max, "m/s^2", "acceleration"),
        ("dv_max", "<=", a_pos, "m/s^2", f"acceleration at v_max = {model.v_max!r} m/s"),
    )
    for f, op, limit, unit, what in bounds:
        val = float(getattr(model, f))
        if (op == ">=" and val < limit) or (op == "<=" and val > limit):
            raise ValueError(
                f"model.params.{f}: {val!r} {unit} must be {op} {limit!r}, the {what} limit of KS for {name}"
            )


@dataclass
class Primitive:
    """One motion primitive: the closed loop of task ``task`` as CommonRoad ``KSState`` s (``trajectory``, a
    ``commonroad.scenario.trajectory.Trajectory``) at time step ``dt``; ``successors``: the primitives that may
    follow it (indices into the exported list)."""

    task: int
    trajectory: Any
    dt: float
    successors: list[int] = field(default_factory=list)

    @property
    def initial(self) -> Any:
        return self.trajectory.state_list[0]

    @property
    def final(self) -> Any:
        return self.trajectory.state_list[-1]


def ks_states(states: np.ndarray, controls: np.ndarray, b: float) -> list:
    """The KS states of a bicycle closed loop (``states`` [steps+1, 4] rear axle x, y, psi, v; ``controls``
    [steps, 2] applied v, delta) in the frame of its first state, as commonroad-io ``KSState`` s (module doc)."""
    from commonroad.scenario.state import KSState

    S = np.asarray(states, dtype=np.float64)
    delta = np.concatenate([[0.0], np.asarray(controls, dtype=np.float64)[:, 1]])
    psi = S[:, 2]
    cog = S[:, 0:2] + b * np.stack([np.cos(psi), np.sin(psi)], axis=1)
    c0, s0 = math.cos(psi[0]), math.sin(psi[0])
    rel = cog - cog[0]
    local = np.stack([c0 * rel[:, 0] + s0 * rel[:, 1], -s0 * rel[:, 0] + c0 * rel[:, 1]], axis=1)
    return [
        KSState(
            position=np.array([float(local[k, 0]), float(local[k, 1])]),
            steering_angle=float(delta[k]),
            velocity=float(S[k, 3]),
            orientation=float(psi[k] - psi[0]),
            time_step=k,
        )
        for k in range(S.shape[0])
    ]


def primitives(doc: dict) -> tuple[list[Primitive], int]:
    """``(primitives, vehicle)``: one :class:`Primitive` per certified task of the controller document ``doc``
    (successors not yet set), and the CommonRoad vehicle. ValueError for a file that cannot be exported (the
    message names the field), :class:`ClaimError` when a certified task's re-simulation differs from its claim."""
    require_extra()
    from commonroad.scenario.trajectory import Trajectory

    from tshc.engine.reference import rollout
    from tshc.plants import bicycle

    problem, theta = problem_from_dict(check_format(doc))
    if problem.plant.name != bicycle.PLANT.name:  # the one plant whose trajectories are KS trajectories
        raise ValueError(
            f"model.name: {problem.plant.name!r}; CommonRoad motion primitives are exported from "
            f"{bicycle.PLANT.name} controllers only"
        )
    vehicle = vehicle_of(problem.model)
    check_limits(problem.model, vehicle)
    b = float(vehicle_parameters(vehicle).b)
    out = []
    for k, (task, td) in enumerate(zip(problem.tasks, doc["tasks"], strict=True)):
        claim = td.get("result") or {}
        if not claim.get("solved") or task.perturbation is not None:
            continue
        r = rollout(problem, theta, k, record=True)
        final = [float(c) for c in r["states"][-1]]
        ok = bool(r["solved"]) and int(r["steps"]) == int(claim["steps"])
        ok = ok and all(
            abs(float(c) - f) <= RTOL * max(1.0, abs(f)) for c, f in zip(claim["final_state"], final, strict=True)
        )
        if not ok:
            raise ClaimError(
                f"tasks[{k}].result: claims solved in {claim.get('steps')} steps ending at {claim.get('final_state')}; "
                f"the float64 re-simulation gives solved={bool(r['solved'])} after {r['steps']} steps ending at "
                f"{final} (tshc verify lists every claim that fails)"
            )
        states = ks_states(r["states"], r["controls"], b)
        out.append(
            Primitive(task=k, trajectory=Trajectory(initial_time_step=0, state_list=states), dt=problem.model.ts)
        )
    return out, vehicle


def successors(prims: list[Primitive], speed_tol: float = SPEED_TOL, steer_tol: float = STEER_TOL) -> list[list[int]]:
    """Per primitive i, the primitives j whose start set holds i's final state: ``|v_i - v_j| <= speed_tol`` and
    ``|delta_i - delta_j| <= steer_tol`` between i's final and j's initial velocity and steering angle."""
    for name, tol in (("speed_tol", speed_tol), ("steer_tol", steer_tol)):
        if not (isinstance(tol, (int, float)) and math.isfinite(tol) and tol >= 0):
            raise ValueError(f"{name}: {tol!r} must be a finite number >= 0")
    return [
        [
            j
            for j, q in enumerate(prims)
            if abs(p.final.velocity - q.initial.velocity) <= speed_tol
            and abs(p.final.steering_angle - q.initial.steering_angle) <= steer_tol
        ]
        for p in prims
    ]


def _state_element(parent: ET.Element, tag: str, s: Any) -> None:
    node = ET.SubElement(parent, tag)
    for name, val in (
        ("x", s.position[0]),
        ("y", s.position[1]),
        ("steering_angle", s.steering_angle),
        ("velocity", s.velocity),
        ("orientation", s.orientation),
    ):
        ET.SubElement(node, name).text = repr(float(val))
    ET.SubElement(node, "time_step").text = str(int(s.time_step))


def primitives_xml(
    prims: list[Primitive], vehicle: int, speed_tol: float, steer_tol: float, source: dict | None = None
) -> str:
    """The motion-primitive file (module doc) of ``prims`` for CommonRoad vehicle ``vehicle``."""
    root = ET.Element("MotionPrimitiveFile")
    ET.SubElement(root, "VehicleType").text = VEHICLE_TYPES[vehicle]
    dts = sorted({p.dt for p in prims})
    if dts:
        ET.SubElement(root, "TimeStep", unit="second").text = repr(float(dts[0]))
    ET.SubElement(root, "SuccessorTolerance", velocity=repr(float(speed_tol)), steering_angle=repr(float(steer_tol)))
    if source:
        ET.SubElement(root, "Source", {k: str(v) for k, v in source.items()})
    node_all = ET.SubElement(root, "Trajectories")
    for i, p in enumerate(prims):
        states = p.trajectory.state_list
        node = ET.SubElement(node_all, "Trajectory", id=str(i), task=str(p.task))
        steps = len(states) - 1
        ET.SubElement(node, "Duration", unit="deci-second").text = repr(round(steps * p.dt * 10.0, 9))
        _state_element(node, "Initial", states[0])
        _state_element(node, "Final", states[-1])
        path = ET.SubElement(node, "Path")
        for s in states[1:-1]:
            _state_element(path, "State", s)
        ET.SubElement(node, "Successors").text = " ".join(str(j) for j in p.successors)
    ET.indent(root)
    return ET.tostring(root, encoding="unicode", xml_declaration=True) + "\n"


def export_commonroad(doc: dict, speed_tol: float = SPEED_TOL, steer_tol: float = STEER_TOL) -> str:
    """The controller document ``doc`` as a CommonRoad motion-primitive file (text; module doc)."""
    prims, vehicle = primitives(doc)
    for p, succ in zip(prims, successors(prims, speed_tol, steer_tol), strict=True):
        p.successors = succ
    from tshc.files.controller_file import tshc_version

    source = {"tshc_version": tshc_version(), "theta_sha256": theta_sha256(doc["network"]["theta"])}
    return primitives_xml(prims, vehicle, speed_tol, steer_tol, source)


def main_export(
    controller_path: str | os.PathLike,
    out_path: str | os.PathLike,
    force: bool = False,
    check_hash: bool = True,
    speed_tol: float = SPEED_TOL,
    steer_tol: float = STEER_TOL,
) -> Path:
    """Read a controller file, export its primitives and write ``out_path`` atomically; an existing different file
    is kept unless ``force`` (FileExistsError). ValueError for a file that cannot be exported,
    :class:`ClaimError` for one that does not verify, RuntimeError when the ``commonroad`` extra is missing."""
    require_extra()
    with open(controller_path, encoding="utf-8") as f:
        try:
            raw = json.load(f)
        except json.JSONDecodeError as e:
            raise ValueError(f"document: not valid JSON ({e})") from None
    from tshc.online.partitions import is_partition

    if is_partition(raw):
        raise ValueError("document: a partitioned controller file; export the members' controller files one by one")
    text = export_commonroad(read_controller(controller_path, check_hash=check_hash), speed_tol, steer_tol)
    out = Path(out_path)
    if out.is_dir():
        raise IsADirectoryError(f"out: {out} is a directory; give a file name such as primitives.xml")
    if out.exists():
        if out.read_text(encoding="utf-8") == text:
            return out
        if not force:
            raise FileExistsError(f"out: {out} already exists with different content; pass --overwrite to replace it")
    write_text_atomic(out, text, mode=0o644)
    return out
