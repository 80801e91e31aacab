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
from typing import Any, NoReturn

# ----------------------------------------------------------------------------------------- elementary functions
# Plain-Python (libm) versions: the reference and the online controller call the plant's functions with these. The
# numba kernel binds the same names to vectorisable versions (tshc.engine.fastmath, float64 or float32). Where libm
# raises (a negative square root, the sine of infinity, the floor of NaN) these return what the kernel computes
# (NaN, or the infinity itself), so a rollout that leaves the finite numbers ends the same way in both: as a crash.

tanh = math.tanh


def sqrt(x: float) -> float:
    """Square root; NaN below 0 (libm raises there)."""
    return math.sqrt(x) if x >= 0.0 else math.nan


def floor(x: float) -> float:
    """The largest whole number <= x, as a float; NaN and the infinities are their own floor."""
    return float(math.floor(x)) if math.isfinite(x) else x


def sin(x: float) -> float:
    """Sine; NaN for a non-finite argument (libm raises on the infinities)."""
    return math.sin(x) if math.isfinite(x) else math.nan


def cos(x: float) -> float:
    """Cosine; NaN for a non-finite argument."""
    return math.cos(x) if math.isfinite(x) else math.nan


def sincos(x: float) -> tuple[float, float]:
    """``(sin x, cos x)``; one call in the kernel (shared argument reduction)."""
    if not math.isfinite(x):
        return math.nan, math.nan
    return math.sin(x), math.cos(x)


def wrap(a: float) -> float:
    """Angle wrapped to [-pi, pi): ``a - 2 pi floor((a + pi) / 2 pi)`` (eq. (1)'s heading error); NaN for a
    non-finite angle."""
    if not math.isfinite(a):
        return math.nan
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
    lo: str = ""
    hi: str = ""
    rate_lo: str | None = None
    rate_hi: str | None = None
    prev_state: str | None = None
    window: Callable | None = None
    gears: bool = False
    hold: float | None = None

    def __post_init__(self) -> None:
        if not (isinstance(self.name, str) and self.name):
            raise ValueError(f"Channel: name {self.name!r} must be a non-empty string")
        for what in ("lo", "hi", "rate_lo", "rate_hi"):
            f = getattr(self, what)
            if what in ("lo", "hi") and not f:
                raise ValueError(
                    f"Channel({self.name!r}).{what}: a channel needs its absolute limits lo and hi, each the name of a "
                    f"field of the parameter record: Channel({self.name!r}, 'u_min', 'u_max')"
                )
            if f is not None and not (isinstance(f, str) and f.isidentifier()):
                raise ValueError(
                    f"Channel({self.name!r}).{what}: {f!r} must be the name of a field of the parameter record"
                )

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

    def check_calls(self, z: tuple, g: tuple, tol: tuple, p: Any, ts: float, feature: str) -> None:
        """Call the step, the hooks and the feature vector ``feature`` once, on state ``z``, goal ``g`` and
        tolerances ``tol`` with zero controls (a problem's first task): each must return what it declares (the step
        one number per state, a feature vector its ``n``, a window hook two, the goal, crash and path hooks one
        value). ValueError naming the plant, the function and the counts; an arithmetic error (a division by zero,
        a math domain error) depends on the state and is left to the rollout."""
        u = (0.0,) * self.n_control
        a = (0.0,) * self.n_control
        calls: list[tuple[str, Callable, tuple, int]] = [("step", self.step, (z, u, p, ts), self.n_state)]
        feat = self.features[feature]
        calls.append((f"feature vector {feature!r}", feat.fn, (z, g, a, p), feat.n))
        if self.goal is not None:
            calls.append(("goal hook", self.goal, (z, g, tol, p), 1))
        if self.crash is not None:
            calls.append(("crash hook", self.crash, (z, p), 1))
        if self.path is not None:
            calls.append(("path hook", self.path, (z, u, z, p, ts), 1))
        for c in self.controls:
            if c.window is not None:
                calls.append((f"window hook of channel {c.name!r}", c.window, (z, g, p), 2))
        for role, fn, args, n in calls:
            where = f"plant {self.name!r}, {fn.__name__}()" + ("" if role == fn.__name__ else f" ({role})")
            try:
                out = fn(*args)
            except ArithmeticError:  # 1 / u[0] at zero controls (the kernel's inf): a matter of the state
                continue
            except Exception as e:  # noqa: BLE001 - the plant author's code: say where, without a traceback
                if isinstance(e, ValueError) and "math domain error" in str(e):  # libm's, the kernel's NaN
                    continue
                raise ValueError(
                    f"{where}{_frame(e, fn)}: raises {type(e).__name__}: {e} (called on the first task's start with "
                    "zero controls)"
                ) from None
            got, count = _returned(out)
            if count == n and (n == 1) == (not isinstance(out, (tuple, list))):
                continue
            if fn is self.step:
                raise ValueError(f"{where}: returns {got} for its {self.n_state} states ({', '.join(self.states)})")
            raise ValueError(f"{where}: returns {got}; it must return {'one value' if n == 1 else f'{n} values'}")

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


def _returned(out: Any) -> tuple[str, int | None]:
    """What a plant function returned, for messages (``"3 values"``, ``"one value"``, ``"a str"``), and how many
    numbers that is (None: not numbers)."""
    if isinstance(out, (tuple, list)):
        if all(isinstance(v, (int, float)) or hasattr(v, "__float__") for v in out):
            return f"{len(out)} value{'' if len(out) == 1 else 's'}", len(out)
        return f"a {type(out).__name__} of {', '.join(type(v).__name__ for v in out)}", None
    if isinstance(out, (int, float)) or (hasattr(out, "__float__") and not isinstance(out, str)):
        return "one value", 1
    return f"a {type(out).__name__}", None


def _frame(e: BaseException, fn: Callable) -> str:
    """`` (file:line)`` of the innermost traceback frame of ``e`` in ``fn``'s file, else ''."""
    import traceback

    path = getattr(getattr(fn, "__code__", None), "co_filename", None)
    frames = [f for f in traceback.extract_tb(e.__traceback__) if f.filename == path]
    return f" ({path}:{frames[-1].lineno})" if frames else ""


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


# ------------------------------------------------------------------------------------------------- the checker
class PlantCodeError(ValueError):
    """A plant function outside what the kernel compiles (docs/plants.md, "What a plant function may contain"):
    names the file and line, the plant, the function and what to write instead."""


#: the constants of ``math`` a plant function may read
MATH_CONSTANTS = ("pi", "e", "tau")
#: how many arguments each function a plant function may call takes
CALL_ARITY = {**{f: 1 for f in ELEMENTARY}, "abs": 1, "min": 2, "max": 2}

#: what to write instead of a construct the kernel does not take (statement or expression type -> advice)
_INSTEAD = {
    ast.If: "an if statement: write a conditional expression, a if cond else b",
    ast.For: "a loop: write its steps out (a plant function is assignments and one return)",
    ast.While: "a loop: write its steps out (a plant function is assignments and one return)",
    ast.AugAssign: "an augmented assignment (x += ...): write x = x + ...",
    ast.AnnAssign: "an annotated assignment: drop the annotation (x = ...)",
    ast.BoolOp: "'and' / 'or': write (a) & (b) or (a) | (b) of parenthesised conditions",
    ast.ListComp: "a comprehension: write the tuple out, (f(z[0]), f(z[1]))",
    ast.SetComp: "a comprehension: write the tuple out, (f(z[0]), f(z[1]))",
    ast.DictComp: "a comprehension: write the tuple out, (f(z[0]), f(z[1]))",
    ast.GeneratorExp: "a comprehension: write the tuple out, (f(z[0]), f(z[1]))",
    ast.List: "a list: write a tuple, (a, b)",
    ast.Set: "a set: write a tuple, (a, b)",
    ast.Dict: "a dict: read parameters as p.field, numbers from module constants",
    ast.Lambda: "a lambda: write a helper function in the plant's module",
    ast.NamedExpr: "an assignment expression (:=): assign on a line of its own",
    ast.JoinedStr: "a string: a plant function computes numbers only",
    ast.Starred: "a starred expression: write the entries out",
    ast.Slice: "a slice: write the entries out, (z[0], z[1])",
}
_BINOPS = (ast.Add, ast.Sub, ast.Mult, ast.Div, ast.Pow, ast.BitAnd, ast.BitOr)
_BINOP_INSTEAD = {
    ast.FloorDiv: "'//': write floor(a / b)",
    ast.Mod: "'%': write a - b * floor(a / b)",
    ast.BitXor: "'^': write (a) != (b) for conditions",
}
_CMPOPS = (ast.Lt, ast.LtE, ast.Gt, ast.GtE, ast.Eq, ast.NotEq)


def _elementary_objects() -> dict[str, Any]:
    mod = sys.modules[__name__]
    return {n: getattr(mod, n) for n in ELEMENTARY}


class _Checker:
    """Check one plant function (or helper) against the rules of docs/plants.md; every refusal a PlantCodeError
    with file:line. ``lengths``: argument position -> its tuple's entries (names), where known; ``p_pos``: where
    the parameter record is; ``returns``: the number of values the function must return (1: one value, not a
    tuple; None: unknown, a helper)."""

    def __init__(
        self,
        plant: Plant,
        fn: Callable,
        role: str,
        n_args: int | None,
        lengths: dict[int, tuple[str, ...]],
        p_pos: int | None,
        returns: int | None,
    ) -> None:
        self.plant, self.fn, self.role, self.returns = plant, fn, role, returns
        self.file = getattr(getattr(fn, "__code__", None), "co_filename", None) or plant.source
        self.line0 = getattr(getattr(fn, "__code__", None), "co_firstlineno", 1) - 1
        self.node = function_ast(fn)
        args = self.node.args
        self.args = [a.arg for a in args.args]
        if args.posonlyargs or args.vararg or args.kwonlyargs or args.kwarg or args.defaults:
            self.fail(self.node, "keyword-only, default or starred parameters: take plain positional parameters")
        if n_args is not None and len(self.args) != n_args:
            self.fail(self.node, f"takes {len(self.args)} parameters ({', '.join(self.args)}); it needs {n_args}")
        self.lengths = {self.args[i]: n for i, n in lengths.items() if i < len(self.args)}
        self.p_arg = self.args[p_pos] if p_pos is not None and p_pos < len(self.args) else None
        self.params = plant.kernel_param_names
        self.bound: set[str] = set(self.args)
        self.tuples: dict[str, int] = {}  # locals bound to a tuple literal: their length
        self.helpers: dict[str, tuple[Callable, int | None]] = {}

    def fail(self, node: ast.AST, what: str) -> NoReturn:
        line = self.line0 + getattr(node, "lineno", 1)
        name = self.fn.__name__
        where = f"{name}()" if self.role == name else f"{name}() ({self.role})"
        raise PlantCodeError(f"{self.file}:{line}: plant {self.plant.name!r}, {where}: {what}")

    # ------------------------------------------------------------------------------------------ statements
    def run(self) -> dict[str, tuple[Callable, int | None]]:
        body = list(self.node.body)
        if body and isinstance(body[0], ast.Expr) and isinstance(body[0].value, ast.Constant):
            if isinstance(body[0].value.value, str):
                body = body[1:]  # the docstring
        if not body or not isinstance(body[-1], ast.Return) or body[-1].value is None:
            self.fail(body[-1] if body else self.node, "must end with 'return' of its value")
        for s in body[:-1]:
            if isinstance(s, ast.Assign):
                self.assign(s)
            elif isinstance(s, ast.Return):
                self.fail(s, "returns before its last line: one 'return', at the end")
            else:
                self.fail(s, _INSTEAD.get(type(s), f"the statement '{ast.unparse(s).splitlines()[0]}'") + _WHAT)
        ret = body[-1]
        assert isinstance(ret, ast.Return) and ret.value is not None
        self.expr(ret.value)
        self.check_return(ret.value)
        return self.helpers

    def assign(self, s: ast.Assign) -> None:
        if len(s.targets) != 1:
            self.fail(s, "assigns to several targets at once: one target per assignment")
        self.expr(s.value)
        target = s.targets[0]
        n = self.count(s.value)
        if isinstance(target, ast.Tuple):
            if n is not None and n != len(target.elts):
                self.fail(s, f"unpacks {self.what(s.value)} into {len(target.elts)} names")
        self.bind(target, s)
        if isinstance(target, ast.Name):
            if n is not None and isinstance(s.value, ast.Tuple):
                self.tuples[target.id] = n
            else:
                self.tuples.pop(target.id, None)

    def bind(self, target: ast.AST, s: ast.AST) -> None:
        if isinstance(target, ast.Name):
            if target.id in CALL_ARITY or target.id == self.p_arg:
                what = "the parameter record" if target.id == self.p_arg else "a function"
                self.fail(s, f"assigns to {target.id!r}, which names {what}")
            self.bound.add(target.id)
            self.tuples.pop(target.id, None)
        elif isinstance(target, ast.Tuple):
            for e in target.elts:
                self.bind(e, s)
        else:
            self.fail(s, f"assigns to {ast.unparse(target)}: assign to names (x = ..., or x, v = ...)")

    def count(self, e: ast.AST) -> int | None:
        """How many values ``e`` is, where the source says: a tuple literal, an argument tuple, sincos."""
        if isinstance(e, ast.Tuple):
            return len(e.elts)
        if isinstance(e, ast.Name):
            if e.id in self.lengths:
                return len(self.lengths[e.id])
            return self.tuples.get(e.id)
        if isinstance(e, ast.Call) and isinstance(e.func, ast.Name) and e.func.id == "sincos":
            return 2
        if isinstance(e, ast.IfExp):
            a, b = self.count(e.body), self.count(e.orelse)
            if a != b:
                if a is not None and b is not None:
                    self.fail(e, f"a conditional expression of {a} values and of {b} values: give both sides as many")
                return None
            return a
        return None

    def what(self, e: ast.AST) -> str:
        n = self.count(e)
        if isinstance(e, ast.Name) and e.id in self.lengths:
            return f"{e.id} (its {n} entries: {', '.join(self.lengths[e.id])})"
        return f"{n} values"

    def scalar(self, e: ast.AST) -> bool:
        """Whether ``e`` is one number by its form (arithmetic, a comparison, an entry, a parameter, a constant)."""
        if isinstance(e, ast.Call):
            return isinstance(e.func, ast.Name) and e.func.id in CALL_ARITY and e.func.id != "sincos"
        if isinstance(e, ast.IfExp):
            return self.scalar(e.body) or self.scalar(e.orelse)
        if isinstance(e, ast.Subscript):  # an entry of an argument tuple (a helper's result may nest tuples)
            return isinstance(e.value, ast.Name) and e.value.id in self.lengths
        return isinstance(e, (ast.BinOp, ast.UnaryOp, ast.Compare, ast.Constant, ast.Attribute))

    def check_return(self, value: ast.AST) -> None:
        n = self.count(value)
        if self.returns is not None and self.returns > 1 and n is None and self.scalar(value):
            n = 1
        if self.returns == 1:
            if n is not None:
                self.fail(value, f"returns {n} values; it must return one value")
        elif self.returns is not None and n is not None and n != self.returns:
            got = "one value" if n == 1 else f"{n} values"
            if self.role == "step":
                ns, states = self.plant.n_state, ", ".join(self.plant.states)
                self.fail(value, f"returns {got} for its {ns} states ({states})")
            self.fail(value, f"returns {got}; it must return {self.returns}")

    # ------------------------------------------------------------------------------------------ expressions
    def expr(self, e: ast.AST) -> None:
        if isinstance(e, ast.Constant):
            if isinstance(e.value, (bool, int, float)):
                return
            self.fail(e, f"the constant {e.value!r}: a plant function computes numbers only")
        elif isinstance(e, ast.Name):
            self.name(e)
        elif isinstance(e, ast.Attribute):
            self.attribute(e)
        elif isinstance(e, ast.Subscript):
            self.subscript(e)
        elif isinstance(e, ast.Call):
            self.call(e)
        elif isinstance(e, ast.BinOp):
            if not isinstance(e.op, _BINOPS):
                self.fail(e, _BINOP_INSTEAD.get(type(e.op), f"the operator in '{ast.unparse(e)}'") + _WHAT)
            self.expr(e.left)
            self.expr(e.right)
        elif isinstance(e, ast.UnaryOp):
            if isinstance(e.op, ast.Invert):
                self.fail(e, "'~': write 'not c' for a condition")
            self.expr(e.operand)
        elif isinstance(e, ast.Compare):
            for op in e.ops:
                if not isinstance(op, _CMPOPS):
                    self.fail(e, f"the comparison '{ast.unparse(e)}': compare numbers with < <= > >= == !=")
            for x in (e.left, *e.comparators):
                self.expr(x)
        elif isinstance(e, ast.IfExp):
            for x in (e.test, e.body, e.orelse):
                self.expr(x)
            self.count(e)
        elif isinstance(e, ast.Tuple):
            for x in e.elts:
                self.expr(x)
        else:
            self.fail(e, _INSTEAD.get(type(e), f"the expression '{ast.unparse(e)}'") + _WHAT)

    def name(self, e: ast.Name) -> None:
        n = e.id
        if n in self.bound:
            if n == self.p_arg:
                self.fail(e, f"uses the parameter record {n!r} itself: read {n}.field, or pass {n} to a helper")
            return
        if n in CALL_ARITY or module_helper(self.fn, n) is not None:
            self.fail(e, f"uses the function {n} as a value: call it")
        if module_constant(self.fn, n) is not None:
            return
        if n in self.fn.__globals__:
            self.fail(
                e,
                f"reads {n!r}, which is not a number ({type(self.fn.__globals__[n]).__name__}): module "
                "constants must be int or float (a tuple of numbers belongs in the parameter record)",
            )
        self.fail(
            e,
            f"reads {n!r}, which is neither a parameter, a local assigned above nor a numeric constant of "
            "the plant's module",
        )

    def attribute(self, e: ast.Attribute) -> None:
        if isinstance(e.value, ast.Name) and e.value.id == self.p_arg and self.p_arg is not None:
            if e.attr not in self.params:
                known = ", ".join(self.params)
                self.fail(e, f"{self.p_arg}.{e.attr} is not a parameter (the record's float fields: {known})")
            return
        if isinstance(e.value, ast.Name) and e.value.id == "math" and self.fn.__globals__.get("math") is math:
            if e.attr in MATH_CONSTANTS:
                return
            if e.attr in ELEMENTARY:
                self.fail(e, f"math.{e.attr}: {_USE.format(f=e.attr)}")
            self.fail(
                e,
                f"math.{e.attr} is not available: of math, only the constants "
                f"{', '.join('math.' + c for c in MATH_CONSTANTS)}",
            )
        if self.p_arg is None and isinstance(e.value, ast.Name) and e.value.id in self.args:
            self.fail(e, f"reads {ast.unparse(e)}, but gets no parameter record: pass the caller's p to it")
        self.fail(e, f"the attribute {ast.unparse(e)}: read parameters as {self.p_arg or 'p'}.field")

    def subscript(self, e: ast.Subscript) -> None:
        if isinstance(e.slice, ast.Slice):
            self.fail(e, _INSTEAD[ast.Slice])
        if not isinstance(e.value, ast.Name):
            self.fail(e, f"the index '{ast.unparse(e)}': index a name (z[0], or a helper's result assigned first)")
        self.expr(e.value)
        k = e.slice
        if isinstance(k, ast.UnaryOp) and isinstance(k.op, ast.USub):
            self.fail(e, f"'{ast.unparse(e)}': index from 0")
        if not (isinstance(k, ast.Constant) and isinstance(k.value, int) and not isinstance(k.value, bool)):
            self.fail(e, f"'{ast.unparse(e)}': the index must be a whole number written out (z[0], z[1])")
        name = e.value.id
        n = len(self.lengths[name]) if name in self.lengths else self.tuples.get(name)
        if n is not None and k.value >= n:
            entries = f": {', '.join(self.lengths[name])}" if name in self.lengths else ""
            self.fail(e, f"'{ast.unparse(e)}' is out of range: {name} has {n} entr{'y' if n == 1 else 'ies'}{entries}")

    def call(self, e: ast.Call) -> None:
        f = e.func
        if e.keywords or any(isinstance(a, ast.Starred) for a in e.args):
            self.fail(e, f"'{ast.unparse(e)}': keyword or starred arguments; pass each argument by position")
        if isinstance(f, ast.Attribute):
            if isinstance(f.value, ast.Name) and f.value.id == "math" and f.attr in ELEMENTARY:
                self.fail(e, f"math.{f.attr}(): {_USE.format(f=f.attr)}")
            self.fail(e, f"calls {ast.unparse(f)}(): a plant function calls {_CALLS} and functions of its own module")
        if not isinstance(f, ast.Name):
            self.fail(e, f"'{ast.unparse(e)}': only plain function calls")
        assert isinstance(f, ast.Name)
        helper = module_helper(self.fn, f.id) if f.id not in CALL_ARITY else None
        for a in e.args:  # a helper may get the caller's parameter record
            if not (helper is not None and isinstance(a, ast.Name) and a.id == self.p_arg):
                self.expr(a)
        if f.id in self.bound:
            self.fail(e, f"calls {f.id}(), a parameter or local")
        if f.id in CALL_ARITY:
            obj = self.fn.__globals__.get(f.id, None)
            allowed = _elementary_objects().get(f.id) if f.id in ELEMENTARY else None
            if f.id in ELEMENTARY and obj is not allowed:
                where = getattr(obj, "__module__", None) or type(obj).__name__
                self.fail(e, f"calls {f.id}() of {where}, not tshc.plants' {f.id} (from tshc.plants import {f.id})")
            if f.id not in ELEMENTARY and f.id in self.fn.__globals__:
                self.fail(e, f"calls {f.id}(), which the plant's module redefines; the builtin {f.id} is meant")
            if len(e.args) != CALL_ARITY[f.id]:
                n = CALL_ARITY[f.id]
                self.fail(e, f"{f.id}() takes {n} argument{'s' if n > 1 else ''}, got {len(e.args)}")
            return
        if helper is None:
            self.fail(e, f"calls {f.id}(); a plant function calls {_CALLS} and functions of its own module")
        assert helper is not None
        n = len(inspect.signature(helper).parameters)
        if n != len(e.args):
            self.fail(e, f"calls the helper {f.id}() with {len(e.args)} arguments; it takes {n}")
        at = [i for i, a in enumerate(e.args) if isinstance(a, ast.Name) and a.id == self.p_arg]
        p_pos = at[0] if at else None
        known = self.helpers.get(f.id)
        if len(at) > 1 or (known is not None and known[1] != p_pos):
            self.fail(e, f"{f.id}() must get the parameter record at one argument position")
        self.helpers[f.id] = (helper, p_pos)


_CALLS = ", ".join(sorted(CALL_ARITY))
_USE = "use tshc.plants' {f} (from tshc.plants import {f}; {f}(x))"
_WHAT = " (docs/plants.md, 'What a plant function may contain')"


def _roles(plant: Plant) -> list[tuple[str, Callable, int, dict[int, tuple[str, ...]], int, int | None]]:
    """Every function of ``plant``: (role, function, parameters, argument tuples, position of p, values it
    returns)."""
    S, C = plant.states, tuple(c.name for c in plant.controls)
    T = plant.tolerance_keys
    out: list[tuple[str, Callable, int, dict[int, tuple[str, ...]], int, int | None]] = [
        ("step", plant.step, 4, {0: S, 1: C}, 2, plant.n_state)
    ]
    if plant.goal is not None:
        out.append(("goal hook", plant.goal, 4, {0: S, 1: S, 2: T}, 3, 1))
    if plant.crash is not None:
        out.append(("crash hook", plant.crash, 2, {0: S}, 1, 1))
    if plant.path is not None:
        out.append(("path hook", plant.path, 5, {0: S, 1: C, 2: S}, 3, 1))
    if plant.errors is not None:
        out.append(("errors hook", plant.errors, 3, {0: S, 1: S}, 2, len(T)))
    for c in plant.controls:
        if c.window is not None:
            out.append((f"window hook of channel {c.name!r}", c.window, 3, {0: S, 1: S}, 2, 2))
    for name, feat in plant.features.items():
        out.append((f"feature vector {name!r}", feat.fn, 4, {0: S, 1: S, 2: C}, 3, feat.n))
    return out


def check_plant_code(plant: Plant) -> None:
    """Refuse (PlantCodeError, with file:line and what to write instead) any function of ``plant`` or helper they
    call that uses a construct outside docs/plants.md's "What a plant function may contain": what this accepts,
    the kernel compiles with the semantics of the plain-Python reference. Also checks each function's parameter
    count, its argument tuples' indices and unpackings, and the number of values it returns where the source
    shows it (a tuple literal)."""
    todo: list[tuple[Callable, str, int | None, dict, int | None, int | None]] = [
        (fn, role, n, lengths, p, ret) for role, fn, n, lengths, p, ret in _roles(plant)
    ]
    done: dict[Any, int | None] = {}
    while todo:
        fn, role, n, lengths, p, ret = todo.pop(0)
        try:
            helpers = _Checker(plant, fn, role, n, lengths, p, ret).run()
        except (OSError, TypeError, SyntaxError, ValueError) as e:
            if isinstance(e, PlantCodeError):
                raise
            code = getattr(fn, "__code__", None)
            at = f"{code.co_filename}:{code.co_firstlineno}: " if code is not None else ""
            raise PlantCodeError(  # no source to read (a builtin, a lambda, a function typed into a REPL)
                f"{at}plant {plant.name!r}, {role} {getattr(fn, '__qualname__', fn)}: must be a plain 'def' function "
                f"of a module whose source tshc can read ({type(e).__name__}: {e})"
            ) from None
        for name, (h, hp) in helpers.items():
            if h in done:
                if done[h] != hp:
                    raise PlantCodeError(
                        f"plant {plant.name!r}: helper {name}() must get the parameter record at one argument position"
                    )
                continue
            done[h] = hp
            todo.append((h, f"helper called by {fn.__name__}()", None, {}, hp, None))
