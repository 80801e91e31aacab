"""Training configuration files for ``tshc train`` (TOML, read with :mod:`tomllib`).

A config describes the problem (model and parameters, tasks, tolerances, VVC, features, network, reward), the
TSHC hyper-parameters and the run settings. Everything is validated before any training starts; every error is a
:class:`ConfigError` whose message starts with the dotted field name and says what is allowed.

Everything plant-specific comes from what the plant declares (:class:`tshc.plants.Plant`, docs/plants.md): its
parameter record, feature vectors, tolerance keys and their units, task kinds and the defaults of what a config
leaves out. Units: ``model.params`` are SI (the fields of the plant's parameter record); a tolerance key is named
with the unit the plant declares for it (the bicycle's ``heading_deg``, ``speed_kmh``) and is SI otherwise; the VVC
margin is ``margin_kmh`` km/h, its ``radius`` m; explicit task lists give ``start`` / ``goal`` as SI state vectors
in the plant's state order. See ``docs/usage.md`` for every key.

A config with a ``[gym]`` table trains a controller for a Gymnasium environment (docs/gym.md): the gym package
(:mod:`tshc.gym.config`) reads its ``[gym]`` and ``[network]`` tables, :func:`parse_config` the rest, as for every
plant.
"""

from __future__ import annotations

import dataclasses
import json
import math
import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

from tshc.files.validate import ValidationError, choice, is_int, number, numbers
from tshc.files.validate import check_finite as _check_finite
from tshc.files.validate import int_field as _int
from tshc.files.validate import is_num as _is_num
from tshc.files.validate import keys as _keys
from tshc.files.validate import section as _section
from tshc.plants import BUILTIN_PLANTS, DEFAULT_PLANT, UNITS, Plant, PlantError, get_plant
from tshc.plants.plant import GENERIC_TASK_KINDS
from tshc.problem import Problem
from tshc.problem.constraints import KMH, VVC, VVC_KINDS
from tshc.problem.features import Features
from tshc.problem.networks import MLP, RECURRENT_KINDS, RecurrentNet
from tshc.problem.rewards import REWARD_KINDS
from tshc.problem.tasks import Task, TaskSet, heading_grid
from tshc.search.algorithm import TSHCConfig

if TYPE_CHECKING:
    from tshc.gym.train import GymTrainSpec

BACKENDS = ("numba", "ray")  # ray: the numba kernel on Ray workers, same bits (docs/distributed.md)
PRECISIONS = ("float32", "float64")
T_MAX_RANGE = (1, 10_000_000)

#: the tables every config may have, whatever its plant
RUN_TABLES = ("tshc", "run")
TOP_KEYS = ("reward", "rich_weights", "model", "vvc", "features", "network", "tasks", "tolerance", *RUN_TABLES)
SECTION_KEYS = {
    "model": ("name", "params", "plant"),
    "vvc": ("kind", "margin_kmh", "radius"),
    "features": ("name", "scale"),
    "network": ("kind", "layers"),
    "run": ("seed", "backend", "precision"),
}
#: the keys of each generic task kind besides kind, t_max and t_goal (a plant's own kinds name theirs)
TASK_KEYS = {
    "heading_grid": ("step_deg", "lo_deg", "hi_deg", "psi_goal_deg"),
    "list": ("task",),
    "parking": ("scenario", "size", "aisle", "nx", "ny", "headings_deg"),
}
LIST_TASK_KEYS = ("start", "goal", "t_max", "t_goal", "workspace", "obstacles")

#: The embedded default of ``tshc train`` without a config: Experiment 3 on its 10 deg grid (19 tasks), the paper's
#: sigma rule and refinement, with a budget (3 restarts x 20 iterations, n = 400) that finishes in about a minute on
#: two cores (kernel compile included). ``tshc.experiments.exp3.build_problem(step_deg=10)`` builds the same
#: problem (tested).
DEFAULT_CONFIG_TOML = f"""\
# tshc train default: Experiment 3 (paper Sect. IV-C) on a 10 deg heading grid, 19 tasks, small budget.
reward = "sparse"

[model]
name = "{DEFAULT_PLANT}"
params = {{ ts = 0.01 }}

[vvc]
kind = "constant_margin"
margin_kmh = 5.0

[features]
name = "goal_delta_steer"
scale = [0.05, 0.05, 3.141592653589793, 1.3888888888888888]  # sx, sy [m], spsi [rad], sv [m/s]

[network]
layers = [5, 8, 2]

[tasks]
kind = "heading_grid"
step_deg = 10.0
lo_deg = 0.0
hi_deg = 180.0
t_max = 4000

[tolerance]
distance = 0.25
heading_deg = 1.0
speed_kmh = 5.0

[tshc]
n_restarts = 3
n_iter = 20
n = 400
early_break = false

[tshc.sigma]
mode = "random"
lo = 10.0
hi = 1000.0
per = "iteration"

[run]
seed = 0
backend = "numba"
precision = "float32"
"""


#: configs raise the shared validation error (its message starts with the dotted field)
ConfigError = ValidationError


@dataclass(frozen=True)
class TrainSpec:
    """A validated training run: the problem, Algorithm 1's settings and how to run it."""

    problem: Problem
    tshc: TSHCConfig
    seed: int
    backend: str
    precision: str
    raw: dict
    source: str

    def fingerprint(self) -> dict:
        """What a resumed run must agree on (JSON): the parsed config and the resolved run settings."""
        return {"config": self.raw, "seed": self.seed, "backend": self.backend, "precision": self.precision}


# ----------------------------------------------------------------------------------------------------- helpers
def _num(d: dict, key: str, path: str, default: float, lo: float | None = None, lo_open: bool = False) -> float:
    return number(d.get(key, default), f"{path}.{key}", lo=lo, lo_open=lo_open)


def _choice(d: dict, key: str, path: str, default: str, choices: tuple[str, ...]) -> str:
    return choice(d.get(key, default), f"{path}.{key}", choices)


def _numbers(v: Any, where: str, n: int | None = None) -> list[float]:
    return numbers(v, where, n)


# ----------------------------------------------------------------------------------------------------- parts
def _plant(sec: dict, name: str) -> Plant:
    """The plant ``name`` a config names (``[model] name``; ``plant`` = a user plant's import path, for the reader).
    A user plant is honoured only when the user loaded it (``--plant`` on the command line, or an installed
    ``tshc.plants`` entry point)."""
    ref = sec.get("plant")
    if name in BUILTIN_PLANTS and ref is not None:
        raise ConfigError(f"model.plant: {name} is a built-in plant; leave plant out")
    if ref is not None and not isinstance(ref, str):
        raise ConfigError(f"model.plant: {ref!r} must be a string 'module:PLANT' or 'file.py:PLANT'")
    try:
        return get_plant(name)
    except PlantError:
        hint = f" --plant {ref}" if ref else " --plant module:PLANT (or file.py:PLANT)"
        raise ConfigError(
            f"model.name: {name!r} is not a built-in plant (built-in: {', '.join(BUILTIN_PLANTS)}); tshc runs plant "
            f"code only when you name it on the command line: add{hint}"
        ) from None


def _model(doc: dict) -> tuple[Plant, Any]:
    """``[model]``: the plant and its parameter record (SI; a record with presets reads them with its own
    ``from_config``; every channel's limits and rate limits in order, ``lo < hi``)."""
    sec = _section(doc, "model", SECTION_KEYS["model"])
    name = sec.get("name", DEFAULT_PLANT)
    if not isinstance(name, str):
        raise ConfigError(f"model.name: {name!r} must be a plant name (built-in: {', '.join(BUILTIN_PLANTS)})")
    plant = _plant(sec, name)
    cls = plant.params
    params = sec.get("params", {})
    if not isinstance(params, dict):
        raise ConfigError(f"model.params: expected a table, got {type(params).__name__}")
    if hasattr(cls, "from_config"):  # a record with presets (a vehicle number)
        try:
            return plant, cls.from_config(params)
        except (TypeError, ValueError) as e:
            raise ConfigError(str(e)) from None
    # every field of the record: the packed parameters and those the kernel does not pack (a footprint)
    _keys(params, "model.params", tuple(f.name for f in dataclasses.fields(cls)))
    params = dict(params)
    gears = params.pop("gears", None)
    for k, v in params.items():
        if not _is_num(v):
            raise ConfigError(f"model.params.{k}: {v!r} must be a number")
    merged: dict[str, Any] = {f.name: f.default for f in dataclasses.fields(cls)} | {
        k: float(v) for k, v in params.items()
    }
    for c in plant.controls:
        for lo, hi in ((c.lo, c.hi), (c.rate_lo, c.rate_hi)):
            if lo is not None and hi is not None and not merged[lo] < merged[hi]:
                raise ConfigError(
                    f"model.params.{lo}: {merged[lo]!r} must be < model.params.{hi} = {merged[hi]!r} "
                    f"(allowed: {lo} < {hi})"
                )
    kw: dict[str, Any] = {k: float(v) for k, v in params.items()}
    if gears is not None:  # the gear channel: one speed range [v_lo, v_hi] (m/s) per gear
        if not isinstance(gears, list) or not gears:
            raise ConfigError(f"model.params.gears: {gears!r} must be a non-empty list of [v_lo, v_hi] pairs (m/s)")
        kw["gears"] = tuple(tuple(numbers(g, f"model.params.gears[{i}]", 2)) for i, g in enumerate(gears))
    try:
        return plant, cls(**kw)
    except (TypeError, ValueError) as e:
        msg = str(e)
        raise ConfigError(msg if msg.startswith("model.params") else f"model.params: {msg}") from None


def _vvc(doc: dict, plant: Plant) -> VVC:
    sec = _section(doc, "vvc", SECTION_KEYS["vvc"])
    kind = _choice(sec, "kind", "vvc", plant.defaults.vvc, VVC_KINDS)
    margin = _num(sec, "margin_kmh", "vvc", 5.0, lo=0.0, lo_open=True)
    radius = _num(sec, "radius", "vvc", 5.0, lo=0.0, lo_open=True)
    return VVC(kind, margin=margin * KMH, radius=radius)


def _features(doc: dict, plant: Plant) -> Features:
    sec = _section(doc, "features", SECTION_KEYS["features"])
    name = _choice(sec, "name", "features", plant.default_feature, tuple(plant.features))
    scale = sec.get("scale")
    if scale is not None:
        scale = _numbers(scale, "features.scale", plant.features[name].n_scaled)
        if not all(v > 0 for v in scale):
            raise ConfigError(f"features.scale: {scale} entries must be > 0")
    return Features(name=name, scale=None if scale is None else tuple(scale))


def _network(doc: dict, features: Features, plant: Plant, params: Any) -> MLP | RecurrentNet:
    sec = _section(doc, "network", SECTION_KEYS["network"])
    kind = _choice(sec, "kind", "network", "mlp", ("mlp", *RECURRENT_KINDS))
    n_in = plant.features[features.name].n
    n_out = plant.n_control + len(getattr(params, "gears", ()) or ())  # gear outputs follow the channels
    layers = sec.get("layers", [n_in, *plant.defaults.hidden, n_out])
    if (
        not isinstance(layers, list)
        or len(layers) < (2 if kind == "mlp" else 3)
        or not all(isinstance(n, int) and not isinstance(n, bool) and n >= 1 for n in layers)
    ):
        need = 2 if kind == "mlp" else 3
        raise ConfigError(f"network.layers: {layers!r} must list >= {need} integer layer sizes, each >= 1 ({kind})")
    if layers[0] != n_in:
        raise ConfigError(
            f"network.layers: the first size must be {n_in}, the length of the {features.name} feature vector "
            f"(got {layers[0]})"
        )
    if layers[-1] != n_out:
        raise ConfigError(
            f"network.layers: the last size must be {n_out}, the {plant.name} controls (got {layers[-1]})"
        )
    return MLP(tuple(layers)) if kind == "mlp" else RecurrentNet(kind, tuple(layers))


def tolerance_keys(plant: Plant) -> tuple[str, ...]:
    """The ``[tolerance]`` keys of a plant: its tolerance keys in the units it declares (``heading_deg``)."""
    return tuple(plant.config_key(k) for k in plant.tolerance_keys)


def _tolerance(doc: dict, plant: Plant) -> dict:
    """``[tolerance]``: one value per tolerance key of the plant, in its declared unit (SI where it declares
    none), the plant's default where it has one; returned in SI."""
    sec = _section(doc, "tolerance", tolerance_keys(plant))
    out = {}
    for k in plant.tolerance_keys:
        key, unit = plant.config_key(k), plant.units.get(k)
        v = sec.get(key, plant.defaults.tolerance.get(k))
        if not _is_num(v) or v < 0:
            raise ConfigError(
                f"tolerance.{key}: {v!r} must be a finite number >= 0 ({unit or 'SI units of the plant'})"
            )
        if k in plant.tolerance_bounds:
            lo, hi = plant.tolerance_bounds[k]
            if not lo < v < hi:
                raise ConfigError(f"tolerance.{key}: {v!r} must lie in ({lo:g}, {hi:g}) {unit or ''}".rstrip())
        out[k] = float(v) * UNITS[unit][0] if unit is not None else float(v)
    return out


def _parking_tasks(sec: dict, tol: dict, params: Any, t_max: int, t_goal: int) -> list[Task]:
    """``kind = "parking"``: a scenario of :mod:`tshc.problem.parking` on the configured car (its footprint)."""
    from tshc.problem import parking

    name = sec.get("scenario")
    if name not in parking.SCENARIOS:
        raise ConfigError(f"tasks.scenario: {name!r} must be one of {', '.join(parking.SCENARIOS)}")
    size = sec.get("size")
    if size is not None and not _is_num(size):
        raise ConfigError(f"tasks.size: {size!r} must be a number (m)")
    aisle = sec.get("aisle")
    if aisle is not None and not _is_num(aisle):
        raise ConfigError(f"tasks.aisle: {aisle!r} must be a number (m)")
    nx = _int(sec, "nx", "tasks", 5, 1, 50)
    ny = _int(sec, "ny", "tasks", 5, 1, 50)
    hd_deg = sec.get("headings_deg")
    hd = None if hd_deg is None else tuple(h * math.pi / 180.0 for h in _numbers(hd_deg, "tasks.headings_deg"))
    try:
        sc = parking.scene(name, params, None if size is None else float(size), None if aisle is None else float(aisle))
        ts = parking.scenario_tasks(sc, nx=nx, ny=ny, t_max=t_max, t_goal=t_goal, headings=hd)
    except ValueError as e:
        raise ConfigError(f"tasks: {e}") from None
    return [dataclasses.replace(t, tolerance=dict(tol)) for t in ts]


def _tasks(doc: dict, plant: Plant, tol: dict, params: Any = None) -> list[Task]:
    sec = doc.get("tasks", {})
    if not isinstance(sec, dict):
        raise ConfigError(f"tasks: expected a table, got {type(sec).__name__}")
    kinds = plant.task_kind_names
    kind = sec.get("kind", plant.defaults.tasks)
    if kind in GENERIC_TASK_KINDS and kind not in kinds:
        raise ConfigError(
            f"tasks.kind: {kind!r} needs a plant with pose_states (x, y, heading); {plant.name} has none, "
            f"use {' or '.join(kinds)}"
        )
    if isinstance(kind, str) and kind not in kinds:
        raise ConfigError(f"tasks.kind: {kind!r} does not fit model {plant.name}; use {' or '.join(kinds)}")
    kind = choice(kind, "tasks.kind", kinds)
    own = plant.task_kinds.get(kind)
    _keys(sec, "tasks", ("kind", "t_max", "t_goal", *(own.keys if own is not None else TASK_KEYS[kind])))
    n_state = plant.n_state
    t_max = _int(sec, "t_max", "tasks", plant.defaults.t_max, *T_MAX_RANGE)
    t_goal = _int(sec, "t_goal", "tasks", min(plant.defaults.t_goal, t_max), 1, t_max)
    if own is not None:
        options = {k: v for k, v in sec.items() if k in own.keys}
        try:
            return list(own.build(options, tol, t_max, t_goal))
        except ValueError as e:
            raise ConfigError(str(e) if str(e).startswith("tasks") else f"tasks: {e}") from None
    if kind == "heading_grid":
        step = _num(sec, "step_deg", "tasks", 1.0, lo=0.0, lo_open=True)
        lo = _num(sec, "lo_deg", "tasks", 0.0)
        hi = _num(sec, "hi_deg", "tasks", 180.0)
        if hi < lo:
            raise ConfigError(f"tasks.hi_deg: {hi!r} must be >= tasks.lo_deg = {lo!r}")
        psi = sec.get("psi_goal_deg")
        if psi is not None:
            psi = _numbers(psi, "tasks.psi_goal_deg")
            if not psi:
                raise ConfigError("tasks.psi_goal_deg: must list at least one heading (deg)")
        heading = plant.states.index(plant.pose_states[2])  # type: ignore[index]
        ts = heading_grid(psi, step, lo, hi, tolerance=tol, t_max=t_max, n_state=n_state, heading=heading)
        return [t if t_goal == 1 else dataclasses.replace(t, t_goal=t_goal) for t in ts]
    if kind == "parking":
        return _parking_tasks(sec, tol, params, t_max, t_goal)
    rows = sec.get("task")
    if not isinstance(rows, list) or not rows:
        raise ConfigError("tasks.task: kind 'list' needs at least one [[tasks.task]] table")
    out = []
    for k, row in enumerate(rows):
        where = f"tasks.task[{k}]"
        if not isinstance(row, dict):
            raise ConfigError(f"{where}: expected a table, got {type(row).__name__}")
        _keys(row, where, LIST_TASK_KEYS)
        for req in ("start", "goal"):
            if req not in row:
                raise ConfigError(f"{where}.{req}: missing; give {n_state} numbers (SI state)")
        start = _numbers(row["start"], f"{where}.start", n_state)
        goal = _numbers(row["goal"], f"{where}.goal", n_state)
        tm = _int(row, "t_max", where, t_max, *T_MAX_RANGE)
        tg = _int(row, "t_goal", where, min(t_goal, tm), 1, tm)
        ws = row.get("workspace")
        if ws is not None:
            ws = _numbers(ws, f"{where}.workspace", 4)
            if not (ws[0] < ws[1] and ws[2] < ws[3]):
                raise ConfigError(f"{where}.workspace: {ws} must be [x_min, x_max, y_min, y_max] with min < max")
        obs = row.get("obstacles", [])
        if not isinstance(obs, list):
            raise ConfigError(f"{where}.obstacles: must be a list of obstacle tables (name, polygon or parts)")
        try:
            from tshc.problem.geometry import obstacle_from

            rect = None if ws is None else (ws[0], ws[1], ws[2], ws[3])
            obs = [obstacle_from(o, f"{where}.obstacles[{i}]") for i, o in enumerate(obs)]
            out.append(
                Task(
                    start=tuple(start),
                    goal=tuple(goal),
                    tolerance=dict(tol),
                    t_max=tm,
                    t_goal=tg,
                    workspace=rect,
                    obstacles=tuple(obs),
                )
            )
        except ValueError as e:
            raise ConfigError(str(e) if "obstacles[" in str(e) else f"{where}: {e}") from None
    return out


def _tshc(doc: dict) -> TSHCConfig:
    sec = doc.get("tshc", {})
    if not isinstance(sec, dict):
        raise ConfigError(f"tshc: expected a table, got {type(sec).__name__}")
    try:
        return TSHCConfig.from_dict(sec)
    except (ValueError, TypeError) as e:
        raise ConfigError(str(e)) from None


def _plant_problem(doc: dict) -> Problem:
    """The tables a plant of :mod:`tshc.plants` reads: ``[model]``, ``reward``, ``[vvc]``, ``[features]``,
    ``[network]``, ``[tolerance]``, ``[tasks]``, ``rich_weights``."""
    plant, params = _model(doc)
    reward = doc.get("reward", "sparse")
    if reward not in REWARD_KINDS:
        raise ConfigError(f"reward: {reward!r} is not one of {', '.join(REWARD_KINDS)}")
    vvc = _vvc(doc, plant)
    features = _features(doc, plant)
    network = _network(doc, features, plant, params)
    tol = _tolerance(doc, plant)
    tasks = _tasks(doc, plant, tol, params)
    try:
        rich = doc.get("rich_weights")
        if rich is not None:
            rich = tuple(numbers(rich, "rich_weights"))
        return Problem(
            tasks=TaskSet(tasks),
            network=network,
            features=features,
            model=params,
            vvc=vvc,
            reward=reward,
            model_name=plant.name,
            rich_weights=rich,
        )
    except ValueError as e:
        raise ConfigError(str(e)) from None


# ----------------------------------------------------------------------------------------------------- entry
def parse_config(
    doc: dict,
    source: str = "<dict>",
    seed: int | None = None,
    backend: str | None = None,
    precision: str | None = None,
    allow_import: tuple[str, ...] | list[str] = (),
) -> TrainSpec | GymTrainSpec:
    """Validate a parsed config and build the run; ``seed`` / ``backend`` / ``precision`` override ``[run]``.

    A config with a ``[gym]`` table is a Gymnasium plant (docs/gym.md): :mod:`tshc.gym.config` reads its
    ``[gym]`` and ``[network]`` tables (``allow_import``: the success predicates it may import) and fixes its
    backend and precision; every other config names a plant of :mod:`tshc.plants`. ``[tshc]`` and ``[run]`` are
    read here for both."""
    if not isinstance(doc, dict):
        raise ConfigError(f"config: expected a table, got {type(doc).__name__}")
    gym = "gym" in doc
    if allow_import and not gym:
        raise ConfigError("--allow-import: applies to configs with a [gym] section only")
    _check_finite(doc, "")
    if gym:  # gymnasium is an optional extra: the gym package is imported for [gym] configs only
        from tshc.gym.config import TABLES, gym_run_settings, read_gym_tables
        from tshc.gym.train import GymTrainSpec

        _keys(doc, "config", (*TABLES, *RUN_TABLES))
        tables = read_gym_tables(doc, allow_import)
    else:
        _keys(doc, "config", TOP_KEYS)
        problem = _plant_problem(doc)
    tshc = _tshc(doc)
    run = _section(doc, "run", SECTION_KEYS["run"])
    run_seed = _int(run, "seed", "run", 0, 0) if seed is None else seed
    if not (is_int(run_seed) and run_seed >= 0):
        raise ConfigError(f"seed: {run_seed!r} must be an integer >= 0")
    raw = json.loads(json.dumps(doc))
    if gym:
        be, pr = gym_run_settings(
            backend if backend is not None else run.get("backend"),
            precision if precision is not None else run.get("precision"),
        )
        return GymTrainSpec(
            problem=tables.problem,
            tshc=tshc,
            seed=int(run_seed),
            raw=raw,
            source=source,
            workers=tables.workers,
            allow_import=tables.allow_import,
            backend=be,
            precision=pr,
        )
    be = _choice(run, "backend", "run", "numba", BACKENDS) if backend is None else backend
    pr = _choice(run, "precision", "run", "float64", PRECISIONS) if precision is None else precision
    if be not in BACKENDS:
        raise ConfigError(f"backend: {be!r} is not one of {', '.join(BACKENDS)}")
    if pr not in PRECISIONS:
        raise ConfigError(f"precision: {pr!r} is not one of {', '.join(PRECISIONS)}")
    return TrainSpec(problem=problem, tshc=tshc, seed=int(run_seed), backend=be, precision=pr, raw=raw, source=source)


def apply_overrides(doc: dict, overrides: list[str] | tuple[str, ...]) -> dict:
    """``doc`` with ``KEY=VALUE`` overrides applied (``tshc.n=50``, ``tasks.step_deg=45``); VALUE is read as a
    TOML value (``10``, ``1e-3``, ``false``, ``[5, 8, 2]``, ``"ray"``), a bare word as a string. The result is
    validated like any config, so an unknown KEY is refused there."""
    doc = json.loads(json.dumps(doc))
    for item in overrides:
        key, sep, text = item.partition("=")
        key = key.strip()
        parts = key.split(".")
        if not sep or not key or any(not p for p in parts):
            raise ConfigError(f"--set: {item!r} must be KEY=VALUE with a dotted KEY, e.g. tshc.n=50")
        try:
            value = tomllib.loads(f"v = {text.strip()}")["v"]
        except tomllib.TOMLDecodeError:
            value = text.strip()
        node = doc
        for k, p in enumerate(parts[:-1]):
            node = node.setdefault(p, {})
            if not isinstance(node, dict):
                raise ConfigError(f"--set: {'.'.join(parts[: k + 1])} is not a table; cannot set {key}")
        node[parts[-1]] = value
    return doc


def load_config(
    path: str | Path | None = None,
    seed: int | None = None,
    backend: str | None = None,
    precision: str | None = None,
    overrides: list[str] | tuple[str, ...] = (),
    allow_import: tuple[str, ...] | list[str] = (),
) -> TrainSpec | GymTrainSpec:
    """Read and validate a TOML config (``None``: the embedded :data:`DEFAULT_CONFIG_TOML`), with ``--set``
    style ``overrides`` (:func:`apply_overrides`); ``allow_import`` goes to :func:`parse_config`."""
    if path is None:
        text, source = DEFAULT_CONFIG_TOML, "<default>"
    else:
        try:
            text, source = Path(path).read_text(encoding="utf-8"), str(path)
        except OSError as e:
            raise ConfigError(f"config: cannot read {path}: {e.strerror}") from None
        except UnicodeDecodeError as e:
            raise ConfigError(f"config: {path} is not valid TOML: not UTF-8 ({e.reason} at byte {e.start})") from None
    try:
        doc = tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise ConfigError(f"config: {source} is not valid TOML: {e}") from None
    if overrides:
        doc = apply_overrides(doc, overrides)
    return parse_config(doc, source=source, seed=seed, backend=backend, precision=precision, allow_import=allow_import)
