"""C export of a controller on any plant: the plant's feature vector and window hooks translated to C99.

The plant functions are the ones the kernel is generated from (:mod:`tshc.plants.plant`): arithmetic, comparisons,
conditional expressions, ``abs/min/max``, the elementary functions and tuple unpacking. Each becomes a C function
with ``z``, ``goal`` and ``a_prev`` arrays for its state, goal and previous-output arguments; ``p.field`` becomes
the parameter's value as a literal (the file's parameters are fixed). The step function keeps the actuator
memory of :meth:`tshc.online.controller.Controller.act`: the last applied controls and the last raw network outputs.
"""

from __future__ import annotations

import ast
import math
from typing import Any

from tshc.plants import Plant, function_ast
from tshc.plants.plant import module_constant, module_helper

_FUNCS = {"sqrt": "sqrt", "sin": "sin", "cos": "cos", "tanh": "tanh", "floor": "floor", "abs": "fabs"}
_BINOPS = {ast.Add: "+", ast.Sub: "-", ast.Mult: "*", ast.Div: "/", ast.BitAnd: "&", ast.BitOr: "|"}
_CMPOPS = {ast.Lt: "<", ast.LtE: "<=", ast.Gt: ">", ast.GtE: ">=", ast.Eq: "==", ast.NotEq: "!="}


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


class CTranslationError(ValueError):
    """A plant function this translator cannot write in C; names the function and the construct."""


class _Fn:
    """Translate one plant function: ``arrays`` maps its array arguments to C names, ``params`` the values."""

    def __init__(self, name: str, fn: Any, arrays: dict[int, str], p_pos: int | None, params: dict, prefix: str):
        self.node, self.fn = function_ast(fn), fn
        self.name, self.params, self.prefix = name, params, prefix
        args = [a.arg for a in self.node.args.args]
        self.arrays = {args[i]: c for i, c in arrays.items() if i < len(args)}
        self.p_arg = args[p_pos] if p_pos is not None and p_pos < len(args) else None
        self.locals: set[str] = set()
        self.where = f"{fn.__module__}.{fn.__qualname__}"

    def fail(self, what: str) -> CTranslationError:
        return CTranslationError(f"plant function {self.where}: {what} cannot be exported to C")

    def expr(self, e: ast.AST) -> str:
        p = self.prefix
        if isinstance(e, ast.Constant):
            if isinstance(e.value, bool):
                return "1" if e.value else "0"
            if isinstance(e.value, (int, float)):
                return c_double(e.value)
            raise self.fail(f"the constant {e.value!r}")
        if isinstance(e, ast.Name):
            if e.id in self.locals:
                return e.id
            value = module_constant(self.fn, e.id)
            if value is not None:
                return c_double(value)
            raise self.fail(f"the name {e.id!r}")
        if isinstance(e, ast.Attribute):
            if isinstance(e.value, ast.Name) and e.value.id == self.p_arg and e.attr in self.params:
                return c_double(self.params[e.attr])
            if isinstance(e.value, ast.Name) and e.value.id == "math" and e.attr in ("pi", "e", "tau"):
                return c_double(getattr(math, e.attr))
            raise self.fail(f"the attribute {ast.unparse(e)}")
        if isinstance(e, ast.Subscript):
            if (
                isinstance(e.value, ast.Name)
                and e.value.id in self.arrays
                and isinstance(e.slice, ast.Constant)
                and isinstance(e.slice.value, int)
            ):
                return f"{self.arrays[e.value.id]}[{int(e.slice.value)}]"
            raise self.fail(f"the subscript {ast.unparse(e)}")
        if isinstance(e, ast.BinOp):
            if isinstance(e.op, ast.Pow):
                return f"pow({self.expr(e.left)}, {self.expr(e.right)})"
            op = _BINOPS.get(type(e.op))
            if op is None:
                raise self.fail(f"the operator {type(e.op).__name__}")
            return f"({self.expr(e.left)} {op} {self.expr(e.right)})"
        if isinstance(e, ast.UnaryOp):
            if isinstance(e.op, ast.USub):
                return f"(-{self.expr(e.operand)})"
            if isinstance(e.op, ast.UAdd):
                return self.expr(e.operand)
            if isinstance(e.op, ast.Not):
                return f"(!{self.expr(e.operand)})"
            raise self.fail(f"the operator {type(e.op).__name__}")
        if isinstance(e, ast.Compare):
            parts, left = [], e.left
            for cmp, right in zip(e.ops, e.comparators, strict=True):
                c = _CMPOPS.get(type(cmp))
                if c is None:
                    raise self.fail(f"the comparison {type(cmp).__name__}")
                parts.append(f"({self.expr(left)} {c} {self.expr(right)})")
                left = right
            return parts[0] if len(parts) == 1 else "(" + " && ".join(parts) + ")"
        if isinstance(e, ast.BoolOp):
            op = " && " if isinstance(e.op, ast.And) else " || "
            return "(" + op.join(self.expr(v) for v in e.values) + ")"
        if isinstance(e, ast.IfExp):
            return f"({self.expr(e.test)} ? {self.expr(e.body)} : {self.expr(e.orelse)})"
        if isinstance(e, ast.Call) and isinstance(e.func, ast.Name):
            f, args = e.func.id, [self.expr(a) for a in e.args]
            if f in _FUNCS and len(args) == 1:
                return f"{_FUNCS[f]}({args[0]})"
            if f in ("min", "max") and len(args) == 2:
                return f"{p}__{f}({args[0]}, {args[1]})"
            if f == "wrap" and len(args) == 1:
                return f"{p}__wrap_pi({args[0]})"
            raise self._call_error(f)
        raise self.fail(f"the expression {ast.unparse(e)}")

    def _call_error(self, f: str) -> CTranslationError:
        """Why a call is refused: helpers of the plant's module are not translated to C."""
        if module_helper(self.fn, f) is not None:
            return CTranslationError(
                f"plant function {self.where}: calls the helper {f}() of its module; the C export translates only "
                "the elementary functions, min and max: write the helper's statements into the function to export it"
            )
        return self.fail(f"the call {f}()")

    def assign(self, target: ast.AST, value: ast.AST, out: list[str]) -> None:
        if isinstance(target, ast.Name):
            decl = "" if target.id in self.locals else "double "
            code = self.expr(value)
            self.locals.add(target.id)
            out.append(f"    {decl}{target.id} = {code};")
            return
        if isinstance(target, ast.Tuple) and all(isinstance(t, ast.Name) for t in target.elts):
            names = [t.id for t in target.elts]  # type: ignore[attr-defined]
            if isinstance(value, ast.Call) and isinstance(value.func, ast.Name) and value.func.id == "sincos":
                if len(names) != 2:
                    raise self.fail("sincos() unpacked into other than two names")
                arg = self.expr(value.args[0])
                vals = [f"sin({arg})", f"cos({arg})"]
            elif isinstance(value, ast.Name) and value.id in self.arrays:
                vals = [f"{self.arrays[value.id]}[{i}]" for i in range(len(names))]
            elif isinstance(value, ast.Tuple) and len(value.elts) == len(names):
                vals = [self.expr(v) for v in value.elts]
            elif isinstance(value, ast.Call) and isinstance(value.func, ast.Name):
                raise self._call_error(value.func.id)
            else:
                raise self.fail(f"the assignment {ast.unparse(target)} = {ast.unparse(value)}")
            tmp = [f"{self.prefix}__t{len(out)}_{i}" for i in range(len(names))]
            for t, v in zip(tmp, vals, strict=True):
                out.append(f"    double {t} = {v};")
            for n, t in zip(names, tmp, strict=True):
                if n == "_":
                    continue
                decl = "" if n in self.locals else "double "
                self.locals.add(n)
                out.append(f"    {decl}{n} = {t};")
            return
        raise self.fail(f"the assignment target {ast.unparse(target)}")

    def body(self, out_name: str) -> list[str]:
        """C statements; the returned tuple is written to ``out_name[0..]``."""
        out: list[str] = []
        stmts = list(self.node.body)
        if stmts and isinstance(stmts[0], ast.Expr) and isinstance(stmts[0].value, ast.Constant):
            stmts = stmts[1:]  # docstring
        for s in stmts:
            if isinstance(s, ast.Assign) and len(s.targets) == 1:
                self.assign(s.targets[0], s.value, out)
            elif isinstance(s, ast.Return) and s.value is not None:
                vals = s.value.elts if isinstance(s.value, ast.Tuple) else [s.value]
                for i, v in enumerate(vals):
                    out.append(f"    {out_name}[{i}] = {self.expr(v)};")
                out.append(f"    (void){out_name};")
            else:
                raise self.fail(f"the statement {ast.unparse(s).splitlines()[0]}")
        return out


def plant_code(p: str, P: str, problem, params: dict) -> tuple[str, str]:
    """``(memory typedef, C functions)`` of a controller on ``problem``'s plant: features, windows, reset, step."""
    plant: Plant = problem.plant
    ns, nc = plant.n_state, plant.n_control
    feat = plant.features[problem.features.name]
    sc = problem.features.scale
    f = _Fn("features", feat.fn, {0: "z", 1: "goal", 2: "a_prev"}, 3, params, p)
    lines = f.body("f")
    n_sc = feat.n_scaled
    scaled = "\n".join(
        f"    s[{i}] = f[{i}] / {c_double(sc[i])};" if i < n_sc else f"    s[{i}] = f[{i}];" for i in range(feat.n)
    )
    code = [
        f"""/* wrap to [-pi, pi): a - 2 pi floor((a + pi) / 2 pi), the plant functions' wrap() */
static inline double {p}__wrap_pi(double a) {{ return a - {c_double(2 * math.pi)} * floor((a + {c_double(math.pi)})
    / {c_double(2 * math.pi)}); }}""",
        f"""/* wrap to (-pi, pi] (tshc.problem.rewards.wrap_angle) */
static inline double {p}__wrap_rem(double a)
{{
    double w = remainder(a, {c_double(2 * math.pi)});
    return w > {c_double(-math.pi)} ? w : w + {c_double(2 * math.pi)};
}}""",
        f"""/* the plant's feature vector {problem.features.name}, the first {n_sc} entries divided by the scale */
{P}_API void {p}_features(const double z[{ns}], const double goal[{ns}], const double a_prev[{nc}],
{" " * (len(P) + len(p) + 20)}double s[{P}_N_IN])
{{
    double f[{feat.n}];
    (void)z;
    (void)goal;
    (void)a_prev;
{chr(10).join(lines)}
{scaled}
}}""",
    ]
    win_calls = []
    for k, c in enumerate(plant.controls):
        lo, hi = c_double(params[c.lo]), c_double(params[c.hi])
        w = [f"    /* channel {k}: {c.name} */", f"    lo_a = {lo};", f"    hi_a = {hi};"]
        if c.window is not None:
            fw = _Fn(f"window_{k}", c.window, {0: "zm", 1: "goal"}, 2, params, p)
            body = fw.body("ww")
            code.append(
                f"""/* window hook of channel {c.name} */
static inline void {p}__window_{k}(const double zm[{ns}], const double goal[{ns}], double ww[2])
{{
    (void)zm;
    (void)goal;
{chr(10).join(body)}
}}"""
            )
            w += [
                f"    {p}__window_{k}(zm, gw, ww);",
                f"    lo_a = {p}__max(ww[0], lo_a);",
                f"    hi_a = {p}__min(ww[1], hi_a);",
            ]
        if c.rate_limited:
            prev = f"zm[{plant.states.index(c.prev_state)}]" if c.prev_state is not None else f"m->u_prev[{k}]"
            rlo, rhi = c_double(params[c.rate_lo]), c_double(params[c.rate_hi])
            w += [
                f"    r_lo = {prev} + {rlo} * {P}_TS;",
                f"    r_hi = {prev} + {rhi} * {P}_TS;",
                f"    lo = {p}__max(lo_a, r_lo);",
                f"    hi = {p}__min(hi_a, r_hi);",
                f"    if (lo > hi) lo = hi = {p}__clip({p}__clip({prev}, lo_a, hi_a), r_lo, r_hi);",
            ]
        else:
            w += ["    lo = lo_a;", "    hi = hi_a;"]
        w.append(f"    a[{k}] = {p}__scale({p}__clip(u[{k}], -1.0, 1.0), lo, hi);")
        win_calls += w
    reset = [
        f"    m->u_prev[{k}] = start[{plant.states.index(c.prev_state)}];"
        if c.prev_state is not None
        else f"    m->u_prev[{k}] = 0.0;"
        for k, c in enumerate(plant.controls)
    ]
    from tshc.online.controller import _angle_branches

    goal_wrap = []  # each angle of the goal moved by whole turns into the tasks' range (Controller.wrap_goal)
    for i, (branch_lo, branch_hi) in _angle_branches(problem).items():
        lo_c, pi_c = c_double(branch_lo), c_double(math.pi)
        goal_wrap.append(
            f"    if (!({lo_c} < gw[{i}] && gw[{i}] <= {c_double(branch_hi)})) gw[{i}] = ({lo_c} + {pi_c}) + "
            f"{p}__wrap_rem((gw[{i}] - {lo_c}) - {pi_c});"
        )
    zm_fix = [
        f"    zm[{plant.states.index(c.prev_state)}] = m->u_prev[{k}];"
        for k, c in enumerate(plant.controls)
        if c.prev_state is not None
    ]
    code.append(
        f"""{P}_API void {p}_reset({p}_memory *m, const double start[{ns}], int mirror)
{{
    int k;
    (void)start;
    (void)mirror;
{chr(10).join(reset)}
    for (k = 0; k < {nc}; ++k) m->a_prev[k] = 0.0;
}}

{P}_API void {p}_step({p}_memory *m, const double z[{ns}], const double goal[{ns}], double a[{nc}])
{{
    double s[{P}_N_IN], u[{P}_N_OUT], zm[{ns}], gw[{ns}], ww[2], lo_a, hi_a, lo, hi, r_lo, r_hi;
    int k;
    (void)ww;
    (void)zm;
    (void)r_lo;
    (void)r_hi;
    for (k = 0; k < {ns}; ++k) gw[k] = goal[k];
{chr(10).join(goal_wrap)}
    {p}_features(z, gw, m->a_prev, s);
    {p}_act_d(s, u);
    for (k = 0; k < {ns}; ++k) zm[k] = z[k];
{chr(10).join(zm_fix)}
{chr(10).join(win_calls)}
    for (k = 0; k < {nc}; ++k) {{
        m->u_prev[k] = a[k];
        m->a_prev[k] = u[k];
    }}
}}"""
    )
    memory = (
        "/* actuator memory of tshc.Controller: the last applied controls, the last raw network outputs */\n"
        f"typedef struct {{\n    double u_prev[{nc}];\n    double a_prev[{nc}];\n}} {p}_memory;"
    )
    return memory, "\n\n".join(code)
