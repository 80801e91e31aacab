"""The plant seam: one module per machine defines its states, controls, parameters and step.

A plant author writes plain scalar Python (no numpy, no numba)::

    from tshc.plants import Channel, Feature, Plant, sincos

    @dataclass(frozen=True)
    class Params:
        ts: float = 0.01
        ...

    def step(z, u, p, ts):          # z: state tuple, u: applied controls, p: Params, ts: time step
        x, v = z
        return (x + ts * v, v + ts * u[0] / p.mass)

    PLANT = Plant(name="cart", states=("x", "v"), controls=(Channel("force", "f_min", "f_max"),),
                  params=Params, step=step, features={"state": Feature(state_features, 2, (1.0, 1.0))})

From that one definition the engine derives the vectorised numba kernel (:mod:`tshc.engine.codegen` copies the
functions' source into a generated module, turns ``p.field`` into reads of the packed parameter vector and binds
the elementary functions below to vectorisable versions), the plain-Python reference (the same functions called
with the record and libm), the online controller and the controller file. The functions may use arithmetic,
comparisons, conditional expressions, ``abs``/``min``/``max``, tuple unpacking, local assignments, the
elementary functions of this module, helper functions of the plant's own module (of the same kind) and its numeric
constants (docs/plants.md, "What a plant function may contain").

Every control channel has absolute limits and optionally rate limits (both named as fields of the parameter
record); each step the engine forms the channel's window (docs/semantics.md, "actuator windows") and maps the
network output in [-1, 1] affinely onto it. Optional hooks, each a function of the same kind as ``step``:

- ``goal(z, g, tol, p) -> bool``: the goal test on the state after the step (default: every state within its
  tolerance of the goal, angles wrapped; tolerances named after the states);
- ``crash(z, p) -> bool``: an extra crash test (non-finite states and the task workspace always crash);
- ``path(z, u, zn, p, ts) -> float``: the (negative) path increment of a step (default: none, P stays 0);
- ``window(z, g, p) -> (lo, hi)`` on a channel: a state-dependent window intersected with the absolute limits
  before the rate limits (the paper's virtual velocity constraints);
- ``features``: named feature vectors ``f(z, g, a, p) -> tuple`` (``a``: the previous raw network outputs), the
  first ``n_scale`` entries divided by the feature scale.

What a config and ``tshc plot`` read besides (all optional, docs/plants.md): ``units`` of states, channels and
tolerance keys, ``tolerance_bounds``, the :class:`Defaults` of what a config leaves out, named task generators
(:class:`TaskKind`) and the plant's own ``figures``.
"""

from __future__ import annotations

import ast
import dataclasses
import hashlib
import inspect
import math
import sys
import textwrap
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

# ----------------------------------------------------------------------------------------- elementary functions
# Plain-Python (libm) versions: the reference and the online controller call the plant's functions with these. The
# numba kernel binds the same names to vectorisable versions (tshc.engine.fastmath, float64 or float32).

sqrt = math.sqrt
floor = math.floor
tanh = math.tanh
sin = math.sin
cos = math.cos


def sincos(x: float) -> tuple[float, float]:
    """``(sin x, cos x)``; one call in the kernel (shared argument reduction)."""
    return math.sin(x), math.cos(x)


def wrap(a: float) -> float:
    """Angle wrapped to [-pi, pi): ``a - 2 pi floor((a + pi) / 2 pi)`` (eq. (1)'s heading error)."""
    return a - 2.0 * math.pi * math.floor((a + math.pi) / (2.0 * math.pi))


ELEMENTARY = ("sqrt", "floor", "tanh", "sin", "cos", "sincos", "wrap")
#: names a plant function may call besides the elementary functions
BUILTINS = ("abs", "min", "max")


@dataclass(frozen=True)
class Channel:
    """One control channel: absolute limits ``[lo, hi]`` and optional rate limits ``[rate_lo, rate_hi]`` (per
    second), each the name of a field of the parameter record.

    ``prev_state``: the channel sets that state directly (the bicycle's commanded speed), so its previous value is
    read from the state; otherwise the engine keeps the previously applied value, 0 at a task start.
    ``window``: optional state-dependent window hook ``window(z, g, p) -> (lo, hi)``.
    ``gears``: this channel takes the gear ranges of ``params.gears`` (one extra network output per gear).
    ``hold``: the value the online controller applies on this channel once its episode is done (the bicycle's
    speed: 0, a standstill); a plant holds once done when any channel has a hold value, and its other channels
    then keep their last applied value. ``None`` on every channel: the network keeps acting after ``done``.
    """

    name: str
    lo: str
    hi: str
    rate_lo: str | None = None
    rate_hi: str | None = None
    prev_state: str | None = None
    window: Callable | None = None
    gears: bool = False
    hold: float | None = None

    @property
    def rate_limited(self) -> bool:
        return self.rate_lo is not None


@dataclass(frozen=True)
class Mirror:
    """A reflection the plant's dynamics are symmetric under (the bicycle's: about the x axis, paper Sect. IV-C).

    Reflecting a state or a goal negates the entries named in ``states``; a controller trained on half of the goals
    then serves the other half: the measured state and the goal are reflected before the network and the applied
    controls named in ``controls`` are negated after it (the actuator memory stays in the network's frame).
    ``by``: the angle state whose wrapped goal value below 0 puts a setpoint in the reflected half.
    """

    states: tuple[str, ...]
    controls: tuple[str, ...]
    by: str


#: one km/h in m/s
KMH = 1.0 / 3.6
#: one degree in rad
DEG = math.pi / 180.0

#: units a plant may give its states, tolerances and parameters (``Plant.units``): name -> (factor to SI, the suffix
#: of a config key in that unit); values are always SI inside tshc
UNITS = {"deg": (DEG, "deg"), "km/h": (KMH, "kmh")}


@dataclass(frozen=True)
class Feature:
    """A named feature vector ``fn(z, g, a, p) -> tuple`` of ``n`` entries; the first ``n_scale`` are divided by
    the scale (default ``scale``), the rest enter the network as they are."""

    fn: Callable
    n: int
    scale: tuple[float, ...]
    n_scale: int | None = None

    @property
    def n_scaled(self) -> int:
        return self.n if self.n_scale is None else self.n_scale


@dataclass(frozen=True)
class TaskKind:
    """A named task generator a plant offers configs (``[tasks] kind = NAME``, docs/plants.md).

    ``build(options, tolerance, t_max, t_goal) -> list of Task``: ``options`` are the ``[tasks]`` keys besides
    ``kind``, ``t_max`` and ``t_goal`` (only those named in ``keys``), ``tolerance`` the parsed tolerances (SI);
    a ValueError whose message starts with the dotted field (``tasks.names: ...``) reaches the user as it is.
    """

    build: Callable
    keys: tuple[str, ...] = ()


@dataclass(frozen=True)
class Defaults:
    """What a config leaves out of ``[features]``, ``[network]``, ``[vvc]``, ``[tasks]`` and ``[tolerance]``.

    ``feature``: the feature vector (default: the plant's first); ``hidden``: the hidden layer sizes of the default
    MLP; ``vvc``: the VVC kind (one of :data:`tshc.problem.constraints.VVC_KINDS`; not ``none`` only for a plant
    with the VVC's ``extra_params``); ``tasks``: the task kind; ``t_max`` / ``t_goal``: the horizons;
    ``tolerance``: a default per tolerance key in the unit the plant declares for it (``Plant.units``), keys
    without one must be given.
    """

    feature: str | None = None
    hidden: tuple[int, ...] = (8,)
    vvc: str = "none"
    tasks: str = "list"
    t_max: int = 3000
    t_goal: int = 1
    tolerance: dict[str, float] = field(default_factory=dict)


#: the task kinds every plant may use (``list``) and those a plant with ``pose_states`` may use
GENERIC_TASK_KINDS = ("list", "heading_grid", "parking")


@dataclass(frozen=True)
class Plant:
    """A machine tshc can train controllers for (module doc). ``params`` is a frozen dataclass with a float field
    ``ts`` (the time step) and float fields for every limit the channels name.

    ``angles``: states that are angles (wrapped in the default goal test and the rich reward); ``tolerances``: the
    task tolerance keys, in the order the goal hook receives them (default: the state names);
    ``workspace_states``: the two states a task's workspace rectangle bounds (``None``: no workspace);
    ``extra_params``: more names the hooks may read from ``p`` after the record's fields, filled by
    ``pack_extra(problem)`` (the bicycle's VVC). ``tshc export --format c`` covers every plant.
    """

    name: str
    states: tuple[str, ...]
    controls: tuple[Channel, ...]
    params: type[Any]
    step: Callable
    features: dict[str, Feature]
    goal: Callable | None = None
    tolerances: tuple[str, ...] | None = None
    crash: Callable | None = None
    path: Callable | None = None
    angles: tuple[str, ...] = ()
    workspace_states: tuple[str, str] | None = None
    #: the (x, y, heading) states of the reference point a footprint is attached to (obstacles need them;
    #: the parameter record then has body_front, body_rear, body_width; semantics §10)
    pose_states: tuple[str, str, str] | None = None
    extra_params: tuple[str, ...] = ()
    pack_extra: Callable[[Any], tuple[float, ...]] | None = None
    #: optional symmetry: control mirroring of setpoints (:class:`Mirror`)
    mirror: Mirror | None = None
    #: optional ``errors(z, g, p) -> tuple``: one error per tolerance key, each >= 0, of state ``z`` from goal
    #: ``g`` (what an online setpoint's error and a goal tuple's fit are reported in); default: the absolute
    #: difference per state, angles wrapped
    errors: Callable | None = None
    #: units of states, control channels, tolerances and parameters where they are not SI in the paper or a config
    #: (:data:`UNITS`): ``{"psi": "deg", "heading": "deg", "speed": "km/h"}`` reads ``tolerance.heading_deg``
    units: dict[str, str] = field(default_factory=dict)
    #: open bounds ``(lo, hi)`` of a tolerance key, in its declared unit (default: any value >= 0)
    tolerance_bounds: dict[str, tuple[float, float]] = field(default_factory=dict)
    #: what a config leaves out (:class:`Defaults`)
    defaults: Defaults = field(default_factory=Defaults)
    #: named task generators a config may choose (:class:`TaskKind`) besides :data:`GENERIC_TASK_KINDS`
    task_kinds: dict[str, TaskKind] = field(default_factory=dict)
    #: the plant's own figures for ``tshc plot``: name -> ``figure(trajs, problem, axes=None) -> matplotlib figure``,
    #: written as ``NAME.png`` (default: the x-y trajectory figures for a plant with ``pose_states``, every state
    #: and control against time for any other)
    figures: dict[str, Callable] = field(default_factory=dict)
    doc: str = ""
    _hash: list = field(default_factory=list, compare=False, repr=False)

    def __post_init__(self) -> None:
        if not self.name.replace("_", "").replace(".", "").replace(":", "").isalnum():
            raise ValueError(f"plant.name: {self.name!r} must be letters, digits, '_', '.' or ':'")
        if not self.states or len(set(self.states)) != len(self.states):
            raise ValueError(f"plant.states: {self.states!r} must be distinct names, at least one")
        if not self.controls:
            raise ValueError("plant.controls: a plant needs at least one control channel")
        frozen = dataclasses.is_dataclass(self.params) and self.params.__dataclass_params__.frozen  # type: ignore[attr-defined]
        if not frozen:
            raise ValueError(f"plant.params: {self.params!r} must be a frozen dataclass")
        names = self.param_names
        if "ts" not in names:
            raise ValueError(f"plant.params: {self.params.__name__} needs a field 'ts' (the time step, s)")
        for c in self.controls:
            for what in ("lo", "hi", "rate_lo", "rate_hi"):
                f = getattr(c, what)
                if f is not None and f not in names:
                    raise ValueError(f"plant.controls[{c.name}].{what}: {f!r} is not a field of {self.params.__name__}")
            if (c.rate_lo is None) != (c.rate_hi is None):
                raise ValueError(f"plant.controls[{c.name}]: give both rate_lo and rate_hi, or neither")
            if c.prev_state is not None and c.prev_state not in self.states:
                raise ValueError(f"plant.controls[{c.name}].prev_state: {c.prev_state!r} is not a state")
        if sum(c.gears for c in self.controls) > 1:
            raise ValueError("plant.controls: at most one channel may take gears")
        for a in self.angles:
            if a not in self.states:
                raise ValueError(f"plant.angles: {a!r} is not a state")
        if self.workspace_states is not None and any(s not in self.states for s in self.workspace_states):
            raise ValueError(f"plant.workspace_states: {self.workspace_states!r} must name two states")
        if self.pose_states is not None and any(s not in self.states for s in self.pose_states):
            raise ValueError(f"plant.pose_states: {self.pose_states!r} must name three states (x, y, heading)")
        if not self.features:
            raise ValueError("plant.features: a plant needs at least one named feature vector")
        if self.goal is not None and self.tolerances is None:
            raise ValueError("plant.tolerances: a goal hook needs the names of the tolerances it reads")
        if self.mirror is not None:
            m = self.mirror
            for s in (*m.states, m.by):
                if s not in self.states:
                    raise ValueError(f"plant.mirror: {s!r} is not a state")
            if m.by not in self.angles:
                raise ValueError(f"plant.mirror.by: {m.by!r} must be one of the plant's angles")
            for name in m.controls:
                if name not in [ch.name for ch in self.controls]:
                    raise ValueError(f"plant.mirror.controls: {name!r} is not a control channel")
        for name, unit in self.units.items():
            if unit not in UNITS:
                raise ValueError(f"plant.units[{name}]: {unit!r} is not one of {', '.join(UNITS)}")
        d = self.defaults
        if d.feature is not None and d.feature not in self.features:
            raise ValueError(f"plant.defaults.feature: {d.feature!r} is not one of {', '.join(self.features)}")
        if not d.hidden or not all(isinstance(n, int) and n >= 1 for n in d.hidden):
            raise ValueError(f"plant.defaults.hidden: {d.hidden!r} must be one or more layer sizes >= 1")
        if not (isinstance(d.t_max, int) and isinstance(d.t_goal, int) and 1 <= d.t_goal <= d.t_max):
            raise ValueError(f"plant.defaults: t_max {d.t_max!r} and t_goal {d.t_goal!r} need 1 <= t_goal <= t_max")
        for what, keys in (("defaults.tolerance", d.tolerance), ("tolerance_bounds", self.tolerance_bounds)):
            for k in keys:
                if k not in self.tolerance_keys:
                    raise ValueError(f"plant.{what}: {k!r} is not a tolerance key ({', '.join(self.tolerance_keys)})")
        for k, (lo, hi) in self.tolerance_bounds.items():
            if not 0 <= lo < hi:
                raise ValueError(f"plant.tolerance_bounds[{k}]: ({lo}, {hi}) must satisfy 0 <= lo < hi")
        for k in self.task_kinds:
            if k in GENERIC_TASK_KINDS:
                raise ValueError(f"plant.task_kinds: {k!r} is a task kind of every plant; choose another name")
        if d.tasks not in self.task_kind_names:
            raise ValueError(f"plant.defaults.tasks: {d.tasks!r} is not one of {', '.join(self.task_kind_names)}")
        if self.extra_params and self.pack_extra is None:
            raise ValueError("plant.pack_extra: extra_params need a function that fills them")

    # ------------------------------------------------------------------------------------------ sizes, names
    @property
    def n_state(self) -> int:
        return len(self.states)

    @property
    def n_control(self) -> int:
        return len(self.controls)

    @property
    def param_names(self) -> tuple[str, ...]:
        """The record's float fields, in order (``gears`` and other non-float fields excluded)."""
        return tuple(
            f.name
            for f in dataclasses.fields(self.params)
            if f.name != "gears" and f.metadata.get("kernel", True)  # e.g. the footprint: read by the collision test
        )

    @property
    def kernel_param_names(self) -> tuple[str, ...]:
        """Layout of the packed parameter vector: the record's float fields, then ``extra_params``."""
        return self.param_names + tuple(self.extra_params)

    @property
    def tolerance_keys(self) -> tuple[str, ...]:
        return self.tolerances if self.tolerances is not None else self.states

    @property
    def default_feature(self) -> str:
        """The feature vector a config or a Problem without one uses."""
        return self.defaults.feature if self.defaults.feature is not None else next(iter(self.features))

    @property
    def task_kind_names(self) -> tuple[str, ...]:
        """The task kinds a config may choose: ``list``, the pose kinds when there are ``pose_states``, then
        the plant's own."""
        pose = GENERIC_TASK_KINDS[1:] if self.pose_states is not None else ()
        return ("list", *pose, *self.task_kinds)

    def config_key(self, name: str) -> str:
        """A tolerance key or parameter as a config names it: ``heading`` in deg is ``heading_deg`` (:data:`UNITS`)."""
        unit = self.units.get(name)
        return name if unit is None else f"{name}_{UNITS[unit][1]}"

    def angle_index(self) -> tuple[int, ...]:
        return tuple(self.states.index(a) for a in self.angles)

    # ------------------------------------------------------------------------------------------ packing
    def pack(self, params: Any, problem: Any = None) -> list[float]:
        """The packed parameter vector (``kernel_param_names`` order; the gear ranges follow when present)."""
        vals = [float(getattr(params, n)) for n in self.param_names]
        if self.extra_params:
            extra = tuple(float(v) for v in self.pack_extra(problem))  # type: ignore[misc]
            if len(extra) != len(self.extra_params):
                raise ValueError(f"plant.pack_extra: returned {len(extra)} values for {list(self.extra_params)}")
            vals += list(extra)
        gears = tuple(getattr(params, "gears", ()) or ())
        if gears:
            vals += [float(len(gears))] + [float(x) for g in gears for x in g]
        return vals

    def record(self, params: Any, problem: Any = None) -> Any:
        """A namespace with every kernel parameter as an attribute (the ``p`` the hooks see in Python)."""
        ns = {n: float(getattr(params, n)) for n in self.param_names}
        if self.extra_params:
            ns.update(zip(self.extra_params, (float(v) for v in self.pack_extra(problem)), strict=True))  # type: ignore[misc]
        return _Record(ns)

    # ------------------------------------------------------------------------------------------ identity
    def functions(self) -> dict[str, Callable]:
        """Every user function of the plant by its role (what the engine compiles)."""
        out: dict[str, Callable] = {"step": self.step}
        for role in ("goal", "crash", "path"):
            fn = getattr(self, role)
            if fn is not None:
                out[role] = fn
        for c in self.controls:
            if c.window is not None:
                out[f"window_{c.name}"] = c.window
        for name, feat in self.features.items():
            out[f"feature_{name}"] = feat.fn
        return out

    def source_hash(self) -> str:
        """sha256 of the source of the module that defines the plant's step (what the controller file records;
        any edit of the plant's module changes it). The kernel cache keys on the generated kernel instead, which
        holds only the functions, helpers and constants the kernel uses."""
        if not self._hash:
            mod = sys.modules.get(self.step.__module__)
            src = inspect.getsource(mod) if mod is not None else inspect.getsource(self.step)
            self._hash.append(hashlib.sha256(src.encode("utf-8")).hexdigest())
        return self._hash[0]

    @property
    def module(self) -> str:
        return self.step.__module__

    @property
    def source(self) -> str:
        """Where the plant's code lives, for messages: its module's file, else the module's name."""
        f = getattr(sys.modules.get(self.module), "__file__", None)
        return str(f) if f else self.module

    @property
    def builtin(self) -> bool:
        """Shipped with tshc (defined in the ``tshc.plants`` package)."""
        return self.module.startswith("tshc.plants.")


class _Record:
    """Attribute access to a dict of parameters (the hooks' ``p`` in plain Python)."""

    def __init__(self, ns: dict[str, float]) -> None:
        self.__dict__.update(ns)


# --------------------------------------------------------------------------------------------------- sources
def function_ast(fn: Callable) -> ast.FunctionDef:
    """The parsed definition of a plant function (decorators dropped)."""
    src = textwrap.dedent(inspect.getsource(fn))
    tree = ast.parse(src)
    node = tree.body[0]
    if not isinstance(node, ast.FunctionDef):
        raise ValueError(f"plant: {fn.__qualname__} must be a plain 'def' function")
    node.decorator_list = []
    return node


def module_helper(fn: Callable, name: str) -> Callable | None:
    """The function ``name`` of the module that defines ``fn`` (a helper a plant function may call), else None."""
    obj = getattr(fn, "__globals__", {}).get(name)
    if inspect.isfunction(obj) and obj.__module__ == fn.__module__:
        return obj
    return None


def module_constant(fn: Callable, name: str) -> float | None:
    """The value of the module-level number ``name`` (int or float, not bool) that ``fn`` reads, else None."""
    obj = getattr(fn, "__globals__", {}).get(name)
    if isinstance(obj, (int, float)) and not isinstance(obj, bool):
        return float(obj)
    return None
