"""C export of a controller on any plant: the plant's feature vector and window hooks translated to C99.

The plant functions are the ones the kernel is generated from (:mod:`tshc.plants.plant`): arithmetic, comparisons,
conditional expressions, ``abs/min/max``, the elementary functions, tuple unpacking and calls of helper functions
of the plant's module. Each becomes a C function whose array arguments stand for the Python function's state,
goal, tolerance and previous-output arguments; ``p.field`` becomes the parameter's value as a literal (the file's
parameters are fixed), every local variable ``name`` becomes ``l_name`` (no generated name starts so: the prefix
``l`` and prefixes starting ``l_`` are refused), a condition (a comparison, ``&``, ``|``, ``not``) is a C ``int``,
and each helper becomes a ``static inline`` C function per shape of its arguments (a tuple argument an array, a
returned tuple written to an output array). What a plant declares beyond its functions shapes the rest: the goal
hook (or the default goal test) gives ``done``, ``Channel.hold`` the values held once done, ``Plant.mirror`` the
control mirroring of an episode and of a setpoint, ``Plant.errors`` (or the default per-state errors) the fit of a
goal tuple in ``<prefix>_plan``. The step function keeps the actuator memory of
:meth:`tshc.online.controller.Controller.act`: the last applied controls and the last raw network outputs.

Everything is written in one C floating type (:class:`CReal`): ``double`` (the default; literals read back bit
for bit) or ``float`` (``--precision float32``: ``f``-suffixed literals and the ``f`` functions of ``<math.h>``,
no double anywhere).
"""

from __future__ import annotations

import ast
import inspect
import math
import os
import re
from collections import Counter
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, NamedTuple

import numpy as np

from tshc.plants import Plant, function_ast
from tshc.plants.plant import module_constant, module_helper

_BINOPS = {ast.Add: "+", ast.Sub: "-", ast.Mult: "*", ast.Div: "/"}
_CONDOPS = {ast.BitAnd: "&", ast.BitOr: "|", ast.BitXor: "^"}
_CMPOPS = {ast.Lt: "<", ast.LtE: "<=", ast.Gt: ">", ast.GtE: ">=", ast.Eq: "==", ast.NotEq: "!="}
#: one-argument functions a plant function may call, by their C names in double (``f`` appended in float)
_FUNCS = {"sqrt": "sqrt", "sin": "sin", "cos": "cos", "tanh": "tanh", "floor": "floor", "abs": "fabs"}
_MATH_FUNCS = ("sqrt", "floor", "tanh", "sin", "cos")  # math.<name>(x), as the kernel accepts them
_MATH_CONSTANTS = ("pi", "e", "tau", "inf")
#: what a call may name besides the module's helpers (the kernel's elementary functions and builtins)
_BUILTIN_CALLS = ("sqrt", "floor", "tanh", "sin", "cos", "sincos", "wrap", "abs", "min", "max")
#: the C name of a plant local starts with this; generated names never do (``check_prefix``)
LOCAL_PREFIX = "l_"


def c_double(x: float) -> str:
    """A C double literal for ``x`` that reads back bit for bit (``%.17g``; HUGE_VAL / NAN for non-finite)."""
    x = float(x)
    if math.isnan(x):
        return "NAN"
    if math.isinf(x):
        return "HUGE_VAL" if x > 0 else "(-HUGE_VAL)"
    s = f"{x:.17g}"
    if not any(c in s for c in ".en"):
        s += ".0"
    return s


def c_float(x: float) -> str:
    """A C float literal for ``float32(x)`` that reads back bit for bit (``%.9g`` and ``f``; HUGE_VALF / NAN for
    non-finite, a double beyond the float range included)."""
    with np.errstate(over="ignore"):
        v = float(np.float32(x))
    if math.isnan(v):
        return "NAN"
    if math.isinf(v):
        return "HUGE_VALF" if v > 0 else "(-HUGE_VALF)"
    s = f"{v:.9g}"
    if not any(c in s for c in ".en"):
        s += ".0"
    return s + "f"


@dataclass(frozen=True)
class CReal:
    """The C floating type a header computes in: ``double`` or ``float``."""

    name: str

    @property
    def is_float(self) -> bool:
        return self.name == "float"

    def lit(self, x: float) -> str:
        """A literal of this type for ``x``."""
        return c_float(x) if self.is_float else c_double(x)

    def fn(self, name: str) -> str:
        """The ``<math.h>`` function ``name`` (``sin``) for this type (``sinf`` in float)."""
        return name + "f" if self.is_float else name

    @property
    def huge(self) -> str:
        return "HUGE_VALF" if self.is_float else "HUGE_VAL"


DOUBLE = CReal("double")
FLOAT = CReal("float")


def check_prefix(name_prefix: Any) -> str:
    """A C name prefix: an identifier of 1-32 characters that no plant local (``l_<name>``) can collide with."""
    if not (isinstance(name_prefix, str) and re.fullmatch(r"[A-Za-z_][A-Za-z0-9_]{0,31}", name_prefix)):
        raise ValueError(
            f"name_prefix: {name_prefix!r} must be a C identifier of 1-32 characters ([A-Za-z_][A-Za-z0-9_]*)"
        )
    if name_prefix == LOCAL_PREFIX[:-1] or name_prefix.startswith(LOCAL_PREFIX):
        raise ValueError(
            f"name_prefix: {name_prefix!r} is reserved: the plant's local variables are named "
            f"{LOCAL_PREFIX}<name> in C (choose a prefix other than 'l' that does not start with 'l_')"
        )
    return name_prefix


class CTranslationError(ValueError):
    """A plant function this translator cannot write in C; names the function, its file:line and the construct."""


class Scalar(NamedTuple):
    """One translated value: its C expression; ``cond``: a C ``int`` condition (0 or 1); ``fixed``: the
    expression never changes within the function (an argument's element, a literal, a temporary), so a name may
    stand for it without a copy."""

    code: str
    cond: bool = False
    fixed: bool = False


class _Param:
    """The parameter record ``p``: its fields become literals; passed to a helper it is no C argument."""


PARAM = _Param()
#: a translated value: a scalar or a (nested) tuple of them
Value = Scalar | tuple


def _shape(v: Any) -> Any:
    if v is PARAM:
        return "p"
    if isinstance(v, Scalar):
        return "s"
    return tuple(_shape(e) for e in v)


def _count(shape: Any) -> int:
    return 1 if shape == "s" else sum(_count(s) for s in shape)


def _leaves(v: Value) -> list[Scalar]:
    if isinstance(v, Scalar):
        return [v]
    return [s for e in v for s in _leaves(e)]


def _rebuild(shape: Any, leaves: list[Scalar]) -> Value:
    """The value of ``shape`` (``"s"`` or a tuple of shapes) from its leaves, consumed in order."""
    if shape == "s":
        return leaves.pop(0)
    return tuple(_rebuild(s, leaves) for s in shape)


def _source_of(fn: Any) -> tuple[str, int]:
    try:
        return inspect.getsourcefile(fn) or "<unknown>", inspect.getsourcelines(fn)[1]
    except (OSError, TypeError):
        return "<unknown>", 1


class Translator:
    """The plant functions of one header: prefix, floating type, parameter values and the helpers translated so
    far (each once per shape of its arguments), written before the functions that call them."""

    def __init__(self, prefix: str, params: dict, real: CReal = DOUBLE) -> None:
        self.prefix, self.params, self.real = prefix, params, real
        self.helpers: dict[tuple, tuple[str, Any, bool]] = {}  # (fn, arg shapes) -> (C name, return shape, cond)
        self.helper_count: Counter = Counter()
        self.helper_code: list[str] = []
        self.stack: list[tuple] = []

    def function(self, fn: Any, args: Sequence[Any]) -> _Fn:
        """A translation of plant function ``fn`` with its positional arguments bound to ``args`` (values,
        :data:`PARAM` or None for an argument the C side does not pass)."""
        return _Fn(self, fn, args)

    def array(self, c_name: str, n: int) -> tuple:
        """The value of a C array argument of ``n`` entries."""
        return tuple(Scalar(f"{c_name}[{i}]", fixed=True) for i in range(n))

    def helper_call(self, caller: _Fn, node: ast.Call, helper: Any, args: list[Any]) -> Value:
        key = (helper, tuple(_shape(a) for a in args))
        if key in self.stack:
            raise caller.fail(node, f"the recursive call {helper.__name__}()")
        if key not in self.helpers:
            self.stack.append(key)
            try:
                self._translate_helper(key, helper, args)
            finally:
                self.stack.pop()
        name, ret_shape, ret_cond = self.helpers[key]
        r = self.real
        c_args = []
        for a in args:
            if a is PARAM:
                continue
            if isinstance(a, Scalar):
                c_args.append(a.code)
                continue
            leaves = _leaves(a)
            base = re.fullmatch(r"([A-Za-z_]\w*)\[0\]", leaves[0].code)
            if base and all(s.code == f"{base.group(1)}[{i}]" for i, s in enumerate(leaves)):
                c_args.append(base.group(1))  # the caller's whole array argument
            else:
                t = caller.temp()
                caller.lines.append(f"    const {r.name} {t}[{len(leaves)}] = {{{', '.join(s.code for s in leaves)}}};")
                c_args.append(t)
        if ret_shape == "s":
            return Scalar(f"{name}({', '.join(c_args)})", cond=ret_cond)
        out = caller.temp()
        n = _count(ret_shape)
        caller.lines.append(f"    {r.name} {out}[{n}];")
        caller.lines.append(f"    {name}({', '.join([*c_args, out])});")
        return _rebuild(ret_shape, [Scalar(f"{out}[{i}]", fixed=True) for i in range(n)])

    def _translate_helper(self, key: tuple, helper: Any, args: list[Any]) -> None:
        r = self.real
        k = self.helper_count[helper.__name__]
        self.helper_count[helper.__name__] += 1
        name = f"{self.prefix}__h{k}_{helper.__name__}"
        params, bound = [], []
        for i, a in enumerate(args):
            if a is PARAM:
                bound.append(PARAM)
            elif isinstance(a, Scalar):
                params.append(f"{r.name} x_{i}")
                bound.append(Scalar(f"x_{i}", fixed=True))
            else:
                n = len(_leaves(a))
                params.append(f"const {r.name} x_{i}[{n}]")
                bound.append(_rebuild(_shape(a), [Scalar(f"x_{i}[{j}]", fixed=True) for j in range(n)]))
        fn = _Fn(self, helper, bound, exact=True)
        body, ret = fn.body_value()
        head = f"/* the helper {helper.__name__}() of the plant's module ({fn.origin}) */\nstatic inline "
        if isinstance(ret, Scalar):
            sig = f"{'int' if ret.cond else r.name} {name}({', '.join(params) or 'void'})"
            tail = [f"    return {ret.code};"]
            self.helpers[key] = (name, "s", ret.cond)
        else:
            leaves = _leaves(ret)
            sig = f"void {name}({', '.join([*params, f'{r.name} out_[{len(leaves)}]'])})"
            tail = [f"    out_[{i}] = {fn.num(s)};" for i, s in enumerate(leaves)]
            self.helpers[key] = (name, _shape(ret), False)
        names = [f"x_{i}" for i, a in enumerate(args) if a is not PARAM] + fn.declared
        text = [*body, *_void_unused([*body, *tail], names), *tail]
        self.helper_code.append(head + sig + "\n{\n" + "\n".join(text) + "\n}")


class _Fn:
    """Translate one plant function: ``args`` are its positional arguments' values (:data:`PARAM` for the
    parameter record, None for one the C side does not pass). ``exact``: a helper, every argument bound."""

    def __init__(self, tr: Translator, fn: Any, args: Sequence[Any], exact: bool = False) -> None:
        self.tr, self.fn, self.real = tr, fn, tr.real
        self.node = function_ast(fn)
        self.file, self.line0 = _source_of(fn)
        self.where = f"{os.path.splitext(os.path.basename(self.file))[0]}.{fn.__qualname__}"
        a = self.node.args
        if a.vararg or a.kwarg or a.kwonlyargs or a.posonlyargs or a.defaults:
            raise self.fail(self.node, "an argument list other than plain positional names")
        names = [x.arg for x in a.args]
        if exact and len(names) != len(args):
            raise self.fail(self.node, f"{len(names)} arguments where the call passes {len(args)}")
        self.env: dict[str, Any] = {}
        for n, v in zip(names, args, strict=False):
            if v is not None:
                self.env[n] = v
        self.lines: list[str] = []
        self.cvars: dict[str, str] = {}  # Python local -> its declared C variable
        self.declared: list[str] = []  # C locals, temporaries included
        self.n_tmp = 0
        self.stores = Counter(
            n.id for n in ast.walk(self.node) if isinstance(n, ast.Name) and isinstance(n.ctx, ast.Store)
        )
        self.stores.update(
            s.target.id for s in ast.walk(self.node) if isinstance(s, ast.AugAssign) and isinstance(s.target, ast.Name)
        )

    @property
    def origin(self) -> str:
        """``file.py:line`` of the function's definition (the file's name only: a header holds no local paths)."""
        return f"{os.path.basename(self.file)}:{self.line0}"

    # ------------------------------------------------------------------------------------------------- helpers
    def fail(self, node: ast.AST, what: str) -> CTranslationError:
        line = self.line0 + getattr(node, "lineno", 1) - 1
        return CTranslationError(f"plant function {self.where} ({self.file}:{line}): {what} has no C translation")

    def temp(self) -> str:
        self.n_tmp += 1
        self.declared.append(f"t_{self.n_tmp}")
        return f"t_{self.n_tmp}"

    def local(self, node: ast.AST, name: str) -> str:
        """The C name of a local variable: ``l_`` + its Python name (no generated name starts so)."""
        if not (name.isascii() and name.isidentifier()):
            raise self.fail(node, f"the local name {name!r} (C needs ASCII letters, digits and '_')")
        return f"{LOCAL_PREFIX}{name}"

    def num(self, s: Scalar) -> str:
        """``s`` as an arithmetic operand (a condition cast to the floating type)."""
        return f"(({self.real.name}){s.code})" if s.cond else s.code

    def cond(self, s: Scalar) -> str:
        """``s`` as a condition (a number compared with zero, as Python's truth value)."""
        return s.code if s.cond else f"({s.code} != {self.real.lit(0.0)})"

    def scalar(self, node: ast.AST) -> Scalar:
        v = self.expr(node)
        if v is PARAM:
            raise self.fail(node, f"the parameter record where a number is expected ({ast.unparse(node)})")
        if not isinstance(v, Scalar):
            raise self.fail(node, f"a tuple where a number is expected ({ast.unparse(node)})")
        return v

    # --------------------------------------------------------------------------------------------- expressions
    def expr(self, e: ast.AST) -> Any:
        r = self.real
        if isinstance(e, ast.Constant):
            if isinstance(e.value, bool):
                return Scalar("1" if e.value else "0", cond=True, fixed=True)
            if isinstance(e.value, (int, float)):
                return Scalar(r.lit(e.value), fixed=True)
            raise self.fail(e, f"the constant {e.value!r}")
        if isinstance(e, ast.Name):
            if e.id in self.env:
                return self.env[e.id]
            value = module_constant(self.fn, e.id)
            if value is not None:
                return Scalar(r.lit(value), fixed=True)
            raise self.fail(
                e, f"the name {e.id!r} (neither an argument, a local nor a numeric constant of the plant's module)"
            )
        if isinstance(e, ast.Attribute):
            if isinstance(e.value, ast.Name) and self.env.get(e.value.id) is PARAM:
                if e.attr not in self.tr.params:
                    known = ", ".join(self.tr.params)
                    raise self.fail(e, f"{ast.unparse(e)} (not a parameter; known: {known})")
                return Scalar(r.lit(self.tr.params[e.attr]), fixed=True)
            if isinstance(e.value, ast.Name) and e.value.id == "math" and e.attr in _MATH_CONSTANTS:
                return Scalar(r.lit(getattr(math, e.attr)), fixed=True)
            raise self.fail(e, f"the attribute {ast.unparse(e)}")
        if isinstance(e, ast.Subscript):
            return self.subscript(e)
        if isinstance(e, (ast.Tuple, ast.List)):
            if any(isinstance(x, ast.Starred) for x in e.elts):
                raise self.fail(e, f"the starred tuple {ast.unparse(e)}")
            vals = tuple(self.expr(x) for x in e.elts)
            if any(v is PARAM for v in vals):
                raise self.fail(e, f"a tuple holding the parameter record ({ast.unparse(e)})")
            return vals
        if isinstance(e, ast.BinOp):
            a, b = self.scalar(e.left), self.scalar(e.right)
            if isinstance(e.op, ast.Pow):
                return Scalar(f"{r.fn('pow')}({self.num(a)}, {self.num(b)})")
            if type(e.op) in _CONDOPS:
                return Scalar(f"({self.cond(a)} {_CONDOPS[type(e.op)]} {self.cond(b)})", cond=True)
            op = _BINOPS.get(type(e.op))
            if op is None:
                raise self.fail(e, f"the operator {type(e.op).__name__} ({ast.unparse(e)})")
            return Scalar(f"({self.num(a)} {op} {self.num(b)})")
        if isinstance(e, ast.UnaryOp):
            a = self.scalar(e.operand)
            if isinstance(e.op, ast.USub):
                return Scalar(f"(-{self.num(a)})")
            if isinstance(e.op, ast.UAdd):
                return Scalar(self.num(a), fixed=a.fixed)
            if isinstance(e.op, ast.Not):
                return Scalar(f"(!{self.cond(a)})", cond=True)
            raise self.fail(e, f"the operator {type(e.op).__name__} ({ast.unparse(e)})")
        if isinstance(e, ast.Compare):
            parts, left = [], self.scalar(e.left)
            for cmp, node in zip(e.ops, e.comparators, strict=True):
                c = _CMPOPS.get(type(cmp))
                if c is None:
                    raise self.fail(e, f"the comparison {type(cmp).__name__} ({ast.unparse(e)})")
                right = self.scalar(node)
                parts.append(f"({self.num(left)} {c} {self.num(right)})")
                left = right
            return Scalar(parts[0] if len(parts) == 1 else "(" + " && ".join(parts) + ")", cond=True)
        if isinstance(e, ast.BoolOp):
            conds = [self.scalar(v) for v in e.values]
            if not all(v.cond for v in conds):
                raise self.fail(
                    e, f"'and' / 'or' of numbers ({ast.unparse(e)}; Python returns an operand: write 'a if c else b')"
                )
            op = " && " if isinstance(e.op, ast.And) else " || "
            return Scalar("(" + op.join(v.code for v in conds) + ")", cond=True)
        if isinstance(e, ast.IfExp):
            test = self.cond(self.scalar(e.test))
            body, orelse = self.expr(e.body), self.expr(e.orelse)
            if body is PARAM or orelse is PARAM or _shape(body) != _shape(orelse):
                raise self.fail(e, f"a conditional expression with branches of different shapes ({ast.unparse(e)})")

            def pick(b: Scalar, o: Scalar) -> Scalar:
                both = b.cond and o.cond
                return Scalar(
                    f"({test} ? {b.code if both else self.num(b)} : {o.code if both else self.num(o)})", cond=both
                )

            return _rebuild(_shape(body), [pick(b, o) for b, o in zip(_leaves(body), _leaves(orelse), strict=True)])
        if isinstance(e, ast.Call):
            return self.call(e)
        raise self.fail(e, f"the expression {ast.unparse(e)}")

    def subscript(self, e: ast.Subscript) -> Any:
        v = self.expr(e.value)
        if v is PARAM or isinstance(v, Scalar):
            raise self.fail(e, f"the subscript {ast.unparse(e)} (only tuples and array arguments are indexed)")
        n = len(v)

        def index(node: ast.AST | None, default: int) -> int:
            if node is None:
                return default
            if isinstance(node, ast.Constant) and isinstance(node.value, int) and not isinstance(node.value, bool):
                i = node.value
            elif (
                isinstance(node, ast.UnaryOp)
                and isinstance(node.op, ast.USub)
                and isinstance(node.operand, ast.Constant)
                and isinstance(node.operand.value, int)
            ):
                i = -node.operand.value
            else:
                raise self.fail(e, f"the subscript {ast.unparse(e)} (indices must be integer literals)")
            return i + n if i < 0 else i

        if isinstance(e.slice, ast.Slice):
            if e.slice.step is not None:
                raise self.fail(e, f"the slice {ast.unparse(e)} with a step")
            lo, hi = index(e.slice.lower, 0), index(e.slice.upper, n)
            return tuple(v[max(0, lo) : max(0, min(hi, n))])
        i = index(e.slice, 0)
        if not 0 <= i < n:
            raise self.fail(e, f"the subscript {ast.unparse(e)} (index out of range for {n} entries)")
        return v[i]

    def call(self, e: ast.Call) -> Any:
        r, p = self.real, self.tr.prefix
        if e.keywords:
            raise self.fail(e, f"the call {ast.unparse(e)} with keyword arguments")
        f = e.func
        if isinstance(f, ast.Attribute) and isinstance(f.value, ast.Name) and f.value.id == "math":
            if f.attr not in _MATH_FUNCS:
                raise self.fail(e, f"the call math.{f.attr}()")
            name = f.attr
        elif isinstance(f, ast.Name):
            name = f.id
        else:
            raise self.fail(e, f"the call {ast.unparse(e)}")
        if any(isinstance(a, ast.Starred) for a in e.args):
            raise self.fail(e, f"the call {ast.unparse(e)} with a starred argument")
        if isinstance(f, ast.Name) and name not in _BUILTIN_CALLS:
            helper = module_helper(self.fn, name)
            if helper is None:
                raise self.fail(
                    e, f"the call {name}() (neither an elementary function, min/max/abs nor a function of the module)"
                )
            return self.tr.helper_call(self, e, helper, [self.expr(a) for a in e.args])
        args = [self.expr(a) for a in e.args]
        if name in ("min", "max"):
            vals = _leaves(args[0]) if len(args) == 1 and not isinstance(args[0], Scalar) else args
            if len(vals) < 1 or not all(isinstance(v, Scalar) for v in vals):
                raise self.fail(e, f"the call {ast.unparse(e)}")
            acc = self.num(vals[0])
            for v in vals[1:]:
                acc = f"{p}__{name}({acc}, {self.num(v)})"
            return Scalar(acc)
        if len(args) != 1 or not isinstance(args[0], Scalar):
            raise self.fail(e, f"the call {ast.unparse(e)}")
        a = args[0]
        if name in _FUNCS:
            return Scalar(f"{r.fn(_FUNCS[name])}({self.num(a)})")
        if name == "wrap":
            return Scalar(f"{p}__wrap_pi({self.num(a)})")
        if name == "sincos":
            x = a.code if a.fixed and not a.cond else self.materialize(Scalar(self.num(a)))
            return (Scalar(f"{r.fn('sin')}({x})"), Scalar(f"{r.fn('cos')}({x})"))
        raise self.fail(e, f"the call {ast.unparse(e)}")

    def materialize(self, s: Scalar) -> str:
        """``s`` in a fresh temporary (its name)."""
        t = self.temp()
        self.lines.append(f"    {'int' if s.cond else self.real.name} {t} = {s.code};")
        return t

    # --------------------------------------------------------------------------------------------- statements
    def bind(self, target: ast.AST, v: Any) -> None:
        """Bind assignment target ``target`` to the value ``v`` (already evaluated)."""
        if isinstance(target, ast.Name):
            name = target.id
            if v is PARAM:
                raise self.fail(target, "a copy of the parameter record")
            if isinstance(v, Scalar):
                if name == "_" and v.fixed:
                    self.env[name] = v
                    return
                c = self.cvars.get(name)
                if c is None:
                    c = self.local(target, name)
                    cond = v.cond and self.stores[name] == 1  # a condition assigned once stays an int
                    self.lines.append(
                        f"    {'int' if cond else self.real.name} {c} = {v.code if cond else self.num(v)};"
                    )
                    self.cvars[name] = c
                    self.declared.append(c)
                    self.env[name] = Scalar(c, cond=cond, fixed=self.stores[name] == 1)  # assigned once: fixed
                else:
                    self.lines.append(f"    {c} = {self.num(v)};")
                    self.env[name] = Scalar(c)
                return
            # a tuple: its entries in temporaries (fixed ones as they are)
            self.env[name] = _rebuild(
                _shape(v), [s if s.fixed else Scalar(self.materialize(s), cond=s.cond, fixed=True) for s in _leaves(v)]
            )
            return
        if isinstance(target, (ast.Tuple, ast.List)):
            if isinstance(v, Scalar) or v is PARAM or len(v) != len(target.elts):
                n = 1 if isinstance(v, Scalar) or v is PARAM else len(v)
                raise self.fail(target, f"unpacking {n} value(s) into {len(target.elts)} names ({ast.unparse(target)})")
            for t, x in zip(target.elts, v, strict=True):
                self.bind(t, x)
            return
        raise self.fail(target, f"the assignment target {ast.unparse(target)}")

    def assign(self, targets: list[ast.AST], value: ast.AST, node: ast.AST) -> None:
        v = self.expr(value)
        names = {n.id for t in targets for n in ast.walk(t) if isinstance(n, ast.Name)}
        reads = {n.id for n in ast.walk(value) if isinstance(n, ast.Name)}
        tupled = any(not isinstance(t, ast.Name) for t in targets) or len(targets) > 1
        if tupled and names & reads and v is not PARAM:  # a, b = b, a: every value first
            v = _rebuild(
                _shape(v), [s if s.fixed else Scalar(self.materialize(s), cond=s.cond, fixed=True) for s in _leaves(v)]
            )
        for t in targets:
            self.bind(t, v)

    def body_value(self) -> tuple[list[str], Any]:
        """The C statements of the body and the returned value (its expression(s) refer to them)."""
        stmts = list(self.node.body)
        if stmts and isinstance(stmts[0], ast.Expr) and isinstance(stmts[0].value, ast.Constant):
            stmts = stmts[1:]  # docstring
        for s in stmts:
            if isinstance(s, ast.Assign):
                self.assign(list(s.targets), s.value, s)
            elif isinstance(s, ast.AnnAssign) and s.value is not None:
                self.assign([s.target], s.value, s)
            elif isinstance(s, ast.AugAssign) and isinstance(s.target, ast.Name):
                load = ast.copy_location(ast.Name(s.target.id, ast.Load()), s.target)
                self.assign([s.target], ast.copy_location(ast.BinOp(load, s.op, s.value), s), s)
            elif isinstance(s, ast.Pass):
                continue
            elif isinstance(s, ast.Return) and s.value is not None:
                v = self.expr(s.value)
                if v is PARAM:
                    raise self.fail(s, "returning the parameter record")
                return self.lines, v
            else:
                raise self.fail(s, f"the statement {ast.unparse(s).splitlines()[0]}")
        raise self.fail(self.node, "a function without a return value")

    def body(self, out_name: str | None, n_out: int | None = None) -> list[str]:
        """C statements; a returned tuple is written to ``out_name[0..]`` (``None``: one value, returned)."""
        lines, v = self.body_value()
        ret = self.node.body[-1] if self.node.body else self.node
        if out_name is None:
            if not isinstance(v, Scalar):
                raise self.fail(ret, "a tuple returned where one value is expected")
            tail = [f"    return {v.code};"]
            return [*lines, *_void_unused([*lines, *tail], self.declared), *tail]
        vals = [v] if isinstance(v, Scalar) else list(v)
        if not all(isinstance(x, Scalar) for x in vals):
            raise self.fail(ret, "a nested tuple returned where a flat one is expected")
        if n_out is not None and len(vals) != n_out:
            raise self.fail(ret, f"{len(vals)} value(s) returned where {n_out} are expected")
        tail = [*(f"    {out_name}[{i}] = {self.num(x)};" for i, x in enumerate(vals)), f"    (void){out_name};"]
        return [*lines, *_void_unused([*lines, *tail], self.declared), *tail]


_ASSIGNED = re.compile(r"^\s*(?:const\s+)?(?:(?:int|double|float)\s+)?[A-Za-z_]\w*(?:\[\d+\])?\s*=(?!=)\s*")


def _void_unused(lines: list[str], names: list[str]) -> list[str]:
    """``(void)name;`` for every declared C local that no statement reads (gcc -Wall warns of them)."""
    reads: Counter = Counter()
    for ln in lines:
        m = _ASSIGNED.match(ln)
        reads.update(re.findall(r"[A-Za-z_]\w*", ln[m.end() :] if m else ln))
    return [f"    (void){n};" for n in names if reads[n] == 0]


def c_array(values, per_line: int = 4, indent: str = "    ", real: CReal = DOUBLE) -> str:
    """A C initializer ``{...}`` of literals of ``real`` (:func:`c_double`, :func:`c_float`), ``per_line`` to a
    line."""
    items = [real.lit(v) for v in values]
    rows = [", ".join(items[k : k + per_line]) for k in range(0, len(items), per_line)]
    return "{\n" + ",\n".join(indent + r for r in rows) + "\n}"


def c_matrix(rows, real: CReal = DOUBLE) -> str:
    """A C initializer ``{{...}, ...}`` of rows of literals of ``real``."""
    return (
        "{\n"
        + ",\n".join("    " + c_array(r, indent="        ", real=real).replace("\n}", "\n    }") for r in rows)
        + "\n}"
    )


def can_plan(plant: Plant) -> bool:
    """Whether a setpoint's fit can be written: an errors hook, or the default errors (one per state)."""
    return plant.errors is not None or plant.tolerances is None


def status_defines(P: str) -> list[str]:
    """The status codes of ``<prefix>_plan``, ``<prefix>_reset`` and ``<prefix>_step``."""
    return [
        f"#define {P}_OK 0 /* reset, step: done as asked (plan returns its mirror flag, 0 or 1) */",
        f"#define {P}_ERR_NO_GOAL_TUPLES (-1) /* plan: the controller has no goal tuple (no task was solved) */",
        f"#define {P}_ERR_NOT_FINITE (-2) /* a setpoint, start, state or goal with a NaN or an infinity */",
        f"#define {P}_ERR_WEIGHTS (-3) /* plan: a weight that is not a finite number >= 0 */",
    ]


def _finite_test(p: str, arrays: Sequence[tuple[str, int]]) -> str:
    """A C condition: every entry of each ``(array, length)`` is finite."""
    return " && ".join(f"{p}__all_finite({a}, {n})" for a, n in arrays)


def _goal_code(p: str, plant: Plant, tr: Translator) -> str:
    """``<p>__goal(z, g, tol)``: the plant's goal hook, or every state within its tolerance (angles wrapped)."""
    ns, nt, R = plant.n_state, len(plant.tolerance_keys), tr.real.name
    fabs = tr.real.fn("fabs")
    head = f"static inline int {p}__goal(const {R} z[{ns}], const {R} g[{ns}], const {R} tol[{nt}])"
    if plant.goal is not None:
        fn = tr.function(plant.goal, [tr.array("z", ns), tr.array("g", ns), tr.array("tol", nt), PARAM])
        body = fn.body(None)
        unused = ["    (void)z;", "    (void)g;", "    (void)tol;"]
        return (
            f"/* the plant's goal test (its goal hook, {fn.origin}) */\n{head}\n{{\n" + "\n".join(unused + body) + "\n}"
        )
    angles = set(plant.angle_index())
    terms = [
        f"({fabs}({p}__wrap_pi(z[{i}] - g[{i}])) <= tol[{i}])"
        if i in angles
        else f"({fabs}(z[{i}] - g[{i}]) <= tol[{i}])"
        for i in range(ns)
    ]
    return (
        f"/* the default goal test: every state within its tolerance, angles wrapped */\n{head}\n{{\n"
        f"    return {' && '.join(terms)};\n}}"
    )


def _errors_code(p: str, plant: Plant, tr: Translator) -> str:
    """``<p>__errors(z, g, e)``: the plant's errors hook, or |z - g| per state (angles wrapped)."""
    ns, nt, R = plant.n_state, len(plant.tolerance_keys), tr.real.name
    fabs = tr.real.fn("fabs")
    head = f"static inline void {p}__errors(const {R} z[{ns}], const {R} g[{ns}], {R} e[{nt}])"
    if plant.errors is not None:
        fn = tr.function(plant.errors, [tr.array("z", ns), tr.array("g", ns), PARAM])
        body = ["    (void)z;", "    (void)g;", *fn.body("e", nt)]
        what = f"the plant's errors hook, {fn.origin}"
    else:
        angles = set(plant.angle_index())
        body = [
            f"    e[{i}] = {fabs}({p}__wrap_pi(z[{i}] - g[{i}]));"
            if i in angles
            else f"    e[{i}] = {fabs}(z[{i}] - g[{i}]);"
            for i in range(ns)
        ]
        what = "|z - g| per state, angles wrapped"
    comment = f"/* the errors of state z from goal g, one per tolerance ({what}) */"
    return f"{comment}\n{head}\n{{\n" + "\n".join(body) + "\n}"


def _mirror_lines(plant: Plant, arrays: tuple[str, ...], indent: str = "    ") -> list[str]:
    """Negate the mirrored states of each array (Plant.mirror)."""
    assert plant.mirror is not None
    idx = [plant.states.index(s) for s in plant.mirror.states]
    return [f"{indent}{a}[{i}] = -{a}[{i}];" for a in arrays for i in idx]


def plant_code(
    p: str, P: str, problem, params: dict, goal_tuples: Sequence[dict] = (), real: CReal = DOUBLE
) -> tuple[list[str], str, str]:
    """``(#defines, typedefs, C functions)`` of a controller on ``problem``'s plant: features, windows, the goal
    test of ``done``, reset, step and (where the plant's errors can be written) the setpoint lookup ``plan``, all
    in the floating type ``real``."""
    plant: Plant = problem.plant
    ns, nc, nt = plant.n_state, plant.n_control, len(plant.tolerance_keys)
    R, lit, fn = real.name, real.lit, real.fn
    tr = Translator(p, params, real)
    feat = plant.features[problem.features.name]
    sc = problem.features.scale
    mirror = plant.mirror
    holds = any(c.hold is not None for c in plant.controls)
    plan = can_plan(plant)
    ffn = tr.function(feat.fn, [tr.array("z", ns), tr.array("goal", ns), tr.array("a_prev", nc), PARAM])
    lines = ffn.body("f", feat.n)
    n_sc = feat.n_scaled
    scaled = "\n".join(
        f"    s[{i}] = f[{i}] / {lit(sc[i])};" if i < n_sc else f"    s[{i}] = f[{i}];" for i in range(feat.n)
    )
    tasks = problem.tasks
    done_tol = [min(t.tolerance[k] for t in tasks) for k in plant.tolerance_keys]
    defines = [
        f"#define {P}_N_CONTROL {nc}",
        f"#define {P}_N_TOL {nt}",
        f"#define {P}_DONE_T_GOAL {max(t.t_goal for t in tasks)}",
        *status_defines(P),
    ]
    two_pi, pi = lit(2 * math.pi), lit(math.pi)
    code = [
        f"""/* wrap to [-pi, pi): a - 2 pi floor((a + pi) / 2 pi), the plant functions' wrap() */
static inline {R} {p}__wrap_pi({R} a) {{ return a - {two_pi} * {fn("floor")}((a + {pi})
    / {two_pi}); }}""",
        f"""/* wrap to (-pi, pi] (tshc.problem.rewards.wrap_angle) */
static inline {R} {p}__wrap_rem({R} a)
{{
    {R} w = {fn("remainder")}(a, {two_pi});
    return w > {lit(-math.pi)} ? w : w + {two_pi};
}}""",
        f"""/* every entry of x[0..n-1] is finite (no NaN, no infinity) */
static inline int {p}__all_finite(const {R} *x, int n)
{{
    int k;
    for (k = 0; k < n; ++k)
        if (!isfinite(x[k])) return 0;
    return 1;
}}""",
    ]
    body_code = [
        f"""/* the plant's feature vector {problem.features.name} ({ffn.origin}), the first {n_sc} entries divided
   by the scale */
{P}_API void {p}_features(const {R} z[{ns}], const {R} goal[{ns}], const {R} a_prev[{nc}],
{" " * (len(P) + len(p) + 20)}{R} s[{P}_N_IN])
{{
    {R} f[{feat.n}];
    (void)z;
    (void)goal;
    (void)a_prev;
{chr(10).join(lines)}
{scaled}
}}""",
        _goal_code(p, plant, tr),
        f"/* the goal test of done: the tightest tolerance of the tasks per key "
        f"({', '.join(plant.tolerance_keys)}), the largest t_goal */\n"
        f"static const {R} {p}__done_tol[{nt}] = {{{', '.join(lit(v) for v in done_tol)}}};",
    ]
    win_calls = []
    for k, c in enumerate(plant.controls):
        lo, hi = lit(params[c.lo]), lit(params[c.hi])
        w = [f"    /* channel {k}: {c.name} */", f"    lo_a = {lo};", f"    hi_a = {hi};"]
        if c.window is not None:
            wfn = tr.function(c.window, [tr.array("zm", ns), tr.array("goal", ns), PARAM])
            body = wfn.body("ww", 2)
            body_code.append(
                f"""/* window hook of channel {c.name} ({wfn.origin}) */
static inline void {p}__window_{k}(const {R} zm[{ns}], const {R} goal[{ns}], {R} ww[2])
{{
    (void)zm;
    (void)goal;
{chr(10).join(body)}
}}"""
            )
            w += [
                f"    {p}__window_{k}(zm, gs, ww);",
                f"    lo_a = {p}__max(ww[0], lo_a);",
                f"    hi_a = {p}__min(ww[1], hi_a);",
            ]
        if c.rate_limited:
            prev = f"zm[{plant.states.index(c.prev_state)}]" if c.prev_state is not None else f"m->u_prev[{k}]"
            rlo, rhi = lit(params[c.rate_lo]), lit(params[c.rate_hi])
            w += [
                f"    r_lo = {prev} + {rlo} * {P}_TS;",
                f"    r_hi = {prev} + {rhi} * {P}_TS;",
                f"    lo = {p}__max(lo_a, r_lo);",
                f"    hi = {p}__min(hi_a, r_hi);",
                f"    if (lo > hi) lo = hi = {p}__clip({p}__clip({prev}, lo_a, hi_a), r_lo, r_hi);",
            ]
        else:
            w += ["    lo = lo_a;", "    hi = hi_a;"]
        w.append(f"    a[{k}] = {p}__scale({p}__clip(u[{k}], {lit(-1.0)}, {lit(1.0)}), lo, hi);")
        win_calls += w
    reset = [
        f"    m->u_prev[{k}] = isfinite(start[{i}]) ? start[{i}] : {lit(0.0)};"
        if c.prev_state is not None and (i := plant.states.index(c.prev_state)) >= 0
        else f"    m->u_prev[{k}] = {lit(0.0)};"
        for k, c in enumerate(plant.controls)
    ]
    from tshc.online.controller import angle_branches

    goal_wrap = []  # each angle of the goal moved by whole turns into the tasks' range (Controller.wrap_goal)
    for i, (branch_lo, branch_hi) in angle_branches(problem).items():
        lo_c = lit(branch_lo)
        goal_wrap.append(
            f"    if (!({lo_c} < gs[{i}] && gs[{i}] <= {lit(branch_hi)})) gs[{i}] = ({lo_c} + {pi}) + "
            f"{p}__wrap_rem((gs[{i}] - {lo_c}) - {pi});"
        )
    zm_fix = [
        f"    zm[{plant.states.index(c.prev_state)}] = m->u_prev[{k}];"
        for k, c in enumerate(plant.controls)
        if c.prev_state is not None
    ]
    mirrored_controls = [k for k, c in enumerate(plant.controls) if mirror and c.name in mirror.controls]
    unmirror = (
        ["    if (m->mirror) {", *(f"        a[{k}] = -a[{k}];" for k in mirrored_controls), "    }"]
        if mirrored_controls
        else []
    )
    mirror_in = ["    if (m->mirror) {", *_mirror_lines(plant, ("zs", "gs"), "        "), "    }"] if mirror else []
    hold = []
    if holds:
        what = ", ".join(f"{c.name} {c.hold:g}" if c.hold is not None else f"{c.name} held" for c in plant.controls)
        hold = [
            f"    if (m->done) {{ /* done: {what} (Channel.hold); the network does not run */",
            *(f"        m->u_prev[{k}] = {lit(c.hold)};" for k, c in enumerate(plant.controls) if c.hold is not None),
            f"        for (k = 0; k < {nc}; ++k) a[k] = m->u_prev[k];",
            *("    " + ln for ln in unmirror),
            f"        return {P}_OK;",
            "    }",
        ]
    zero = lit(0.0)
    act = f"{p}_act" if real.is_float else f"{p}_act_d"  # the network in the header's floating type
    body_code.append(
        f"""{P}_API int {p}_reset({p}_memory *m, const {R} start[{ns}], int mirror)
{{
    int k;
{"    m->mirror = mirror != 0;" if mirror else "    (void)mirror;"}
{chr(10).join(reset)}
    for (k = 0; k < {nc}; ++k) m->a_prev[k] = {zero};
    m->done = 0;
    m->run = 0;
    m->acted = 0;
    m->has_goal = 0;
    for (k = 0; k < {ns}; ++k) m->goal[k] = {zero};
    return {_finite_test(p, [("start", ns)])} ? {P}_OK : {P}_ERR_NOT_FINITE;
}}

{P}_API int {p}_step({p}_memory *m, const {R} z[{ns}], const {R} goal[{ns}], {R} a[{nc}])
{{
    static const {R} zero_goal[{ns}] = {{{", ".join([zero] * ns)}}};
    {R} s[{P}_N_IN], u[{P}_N_OUT], zs[{ns}], gs[{ns}], zm[{ns}], ww[2], lo_a, hi_a, lo, hi, r_lo, r_hi;
    int k, same;
    if (!goal) goal = zero_goal; /* NULL: the goal at the origin of every state */
    if (!({_finite_test(p, [("z", ns), ("goal", ns)])})) {{
        /* a NaN or an infinity in the state or the goal: a holds the last applied controls, the memory does not
           advance */
        for (k = 0; k < {nc}; ++k) a[k] = m->u_prev[k];
{chr(10).join("    " + ln for ln in unmirror)}
        return {P}_ERR_NOT_FINITE;
    }}
    same = m->has_goal;
    (void)zm;
    (void)ww;
    (void)r_lo;
    (void)r_hi;
    for (k = 0; k < {ns}; ++k) same = same && goal[k] == m->goal[k];
    if (!same) {{ /* a different goal: done is cleared */
        m->done = 0;
        m->run = 0;
        m->has_goal = 1;
        for (k = 0; k < {ns}; ++k) m->goal[k] = goal[k];
    }}
    for (k = 0; k < {ns}; ++k) {{
        zs[k] = z[k];
        gs[k] = goal[k];
    }}
{chr(10).join(mirror_in + goal_wrap)}
    if (m->acted && !m->done) {{ /* the goal test applies to states a step produced (eq. 2) */
        m->run = {p}__goal(zs, gs, {p}__done_tol) ? m->run + 1 : 0;
        m->done = m->run >= {P}_DONE_T_GOAL;
    }}
    m->acted = 1;
{chr(10).join(hold)}
    {p}_features(zs, gs, m->a_prev, s);
    {act}(s, u);
    for (k = 0; k < {ns}; ++k) zm[k] = zs[k];
{chr(10).join(zm_fix)}
{chr(10).join(win_calls)}
    for (k = 0; k < {nc}; ++k) {{
        m->u_prev[k] = a[k];
        m->a_prev[k] = u[k];
    }}
{chr(10).join(unmirror)}
    return {P}_OK;
}}"""
    )
    memory = (
        "/* actuator memory of tshc.Controller: the last applied controls and the last raw network outputs (in the\n"
        " * network's frame), the goal test's run of hits and done (latched until reset or a different goal) */\n"
        f"typedef struct {{\n    {R} u_prev[{nc}];\n    {R} a_prev[{nc}];\n"
        + ("    int mirror;\n" if mirror else "")
        + f"    int done, run, acted, has_goal;\n    {R} goal[{ns}];\n}} {p}_memory;"
    )
    if plan:
        defines.append(f"#define {P}_N_GOAL_TUPLES {len(goal_tuples)}")
        memory += (
            f"\n\n/* what {p}_plan chose: the serving task, whether its reached goal lies within the task's\n"
            f" * tolerances of the setpoint, and that reached goal's errors ({', '.join(plant.tolerance_keys)}) */\n"
            f"typedef struct {{\n    int task;\n    int certified;\n    {R} error[{nt}];\n}} {p}_plan_info;"
        )
        body_code.append(_plan_code(p, P, problem, tr, list(goal_tuples)))
    return defines, memory, "\n\n".join(code + tr.helper_code + body_code)


def _plan_code(p: str, P: str, problem, tr: Translator, goal_tuples: list[dict]) -> str:
    """``<p>_plan``: the goal tuple that serves a setpoint (tshc.online.controller.Controller.plan)."""
    plant: Plant = problem.plant
    ns, nt = plant.n_state, len(plant.tolerance_keys)
    real = tr.real
    R, lit = real.name, real.lit
    head = (
        f"{P}_API int {p}_plan(const {R} setpoint[{ns}], const {R} weights[{nt}], {R} goal[{ns}], {p}_plan_info *info)"
    )
    checks = f"""    int k;
    if (info) info->task = -1;
    if (!{_finite_test(p, [("setpoint", ns)])}) return {P}_ERR_NOT_FINITE;"""
    n = len(goal_tuples)
    if not n:
        return f"""/* no goal tuples: no task of the file was solved */
{head}
{{
{checks}
    (void)k;
    (void)weights;
    (void)goal;
    return {P}_ERR_NO_GOAL_TUPLES;
}}"""
    tasks = []
    for g in goal_tuples:
        k = g.get("task")
        if k is None:  # the task whose goal the tuple names
            k = next(j for j, t in enumerate(problem.tasks) if list(t.goal) == list(g["intended"]))
        tasks.append(int(k))
    keys = plant.tolerance_keys
    tols = [problem.tasks[k].tolerance for k in tasks]
    tol_rows = [[float(t[q]) for q in keys] for t in tols]
    inv_rows = [[1.0 / t[q] if t[q] > 0 else math.inf for q in keys] for t in tols]
    mirror = plant.mirror
    by = plant.states.index(mirror.by) if mirror else None
    m_set = ["    if (mirror) {", *_mirror_lines(plant, ("zz",), "        "), "    }"] if mirror else []
    m_goal = ["    if (mirror) {", *_mirror_lines(plant, ("goal",), "        "), "    }"] if mirror else []
    when = f" (mirrored when its {mirror.by} wraps below 0; returns 1 then)" if mirror else ""
    zero = lit(0.0)
    return f"""/* goal tuples (intended goal, reached goal, task); the tolerances of their tasks and the inverses */
static const {R} {p}__gt_intended[{n}][{ns}] = {c_matrix([g["intended"] for g in goal_tuples], real)};
static const {R} {p}__gt_reached[{n}][{ns}] = {c_matrix([g["reached"] for g in goal_tuples], real)};
static const int {p}__gt_task[{n}] = {{{", ".join(str(k) for k in tasks)}}};
static const {R} {p}__gt_tol[{n}][{nt}] = {c_matrix(tol_rows, real)};
static const {R} {p}__gt_inv_tol[{n}][{nt}] = {c_matrix(inv_rows, real)};

{_errors_code(p, plant, tr)}

/* the goal to feed {p}_step for a setpoint{when}:
 * a tuple whose reached goal the task's tolerances certify first, then the smallest normalised error */
{head}
{{
{checks}
    int mirror, q, best = -1, cert_best = 0;
    {R} zz[{ns}], e[{nt}], cbest = {zero};
    if (weights) {{
        for (q = 0; q < {nt}; ++q)
            if (!(isfinite(weights[q]) && weights[q] >= {zero})) return {P}_ERR_WEIGHTS;
    }}
    mirror = {f"{p}__wrap_rem(setpoint[{by}]) < {zero}" if mirror else "0"};
    for (k = 0; k < {ns}; ++k) zz[k] = setpoint[k];
{chr(10).join(m_set)}
    for (k = 0; k < {P}_N_GOAL_TUPLES; ++k) {{
        const {R} *w = weights ? weights : {p}__gt_inv_tol[k];
        {R} acc = {zero}, c;
        int cert = {p}__goal({p}__gt_reached[k], zz, {p}__gt_tol[k]);
        {p}__errors({p}__gt_reached[k], zz, e);
        for (q = 0; q < {nt}; ++q) {{
            {R} t = e[q] == {zero} ? {zero} : w[q] * e[q];
            acc += t * t;
        }}
        c = {real.fn("sqrt")}(acc);
        if (best < 0 || (cert && !cert_best) || (cert == cert_best && c < cbest)) {{
            best = k;
            cbest = c;
            cert_best = cert;
        }}
    }}
    for (k = 0; k < {ns}; ++k) goal[k] = {p}__gt_intended[best][k];
{chr(10).join(m_goal)}
    if (info) {{
        info->task = {p}__gt_task[best];
        info->certified = cert_best;
        {p}__errors({p}__gt_reached[best], zz, info->error);
    }}
    return mirror;
}}"""
