"""C export of a controller on any plant: the plant's feature vector and window hooks translated to C99.

The plant functions are the ones the kernel is generated from (:mod:`tshc.plants.plant`): arithmetic, comparisons,
conditional expressions, ``abs/min/max``, the elementary functions and tuple unpacking. Each becomes a C function
whose array arguments stand for the Python function's state, goal, tolerance and previous-output arguments;
``p.field`` becomes the parameter's value as a literal (the file's parameters are fixed) and every local variable
``name`` becomes ``l_name``, so no plant's names clash with the generated C. What a plant declares beyond its
functions shapes the rest: the goal hook (or the default goal test) gives ``done``, ``Channel.hold`` the values
held once done, ``Plant.mirror`` the control mirroring of an episode and of a setpoint, ``Plant.errors`` (or the
default per-state errors) the fit of a goal tuple in ``<prefix>_plan``. The step function keeps the actuator memory
of :meth:`tshc.online.controller.Controller.act`: the last applied controls and the last raw network outputs.
"""

from __future__ import annotations

import ast
import math
from collections.abc import Sequence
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

    def local(self, name: str) -> str:
        """The C name of a local variable: ``l_`` + its Python name (no generated name starts so)."""
        if not (name.isascii() and name.isidentifier()):
            raise self.fail(f"the local name {name!r} (C needs ASCII letters, digits and '_')")
        return f"l_{name}"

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
                return self.local(e.id)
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
            out.append(f"    {decl}{self.local(target.id)} = {code};")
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
                out.append(f"    {decl}{self.local(n)} = {t};")
            return
        raise self.fail(f"the assignment target {ast.unparse(target)}")

    def body(self, out_name: str | None) -> list[str]:
        """C statements; the returned tuple is written to ``out_name[0..]`` (``None``: one value, returned)."""
        out: list[str] = []
        stmts = list(self.node.body)
        if stmts and isinstance(stmts[0], ast.Expr) and isinstance(stmts[0].value, ast.Constant):
            stmts = stmts[1:]  # docstring
        for s in stmts:
            if isinstance(s, ast.Assign) and len(s.targets) == 1:
                self.assign(s.targets[0], s.value, out)
            elif isinstance(s, ast.Return) and s.value is not None and out_name is None:
                if isinstance(s.value, ast.Tuple):
                    raise self.fail("a tuple returned where one value is expected")
                out.append(f"    return {self.expr(s.value)};")
            elif isinstance(s, ast.Return) and s.value is not None:
                vals = s.value.elts if isinstance(s.value, ast.Tuple) else [s.value]
                for i, v in enumerate(vals):
                    out.append(f"    {out_name}[{i}] = {self.expr(v)};")
                out.append(f"    (void){out_name};")
            else:
                raise self.fail(f"the statement {ast.unparse(s).splitlines()[0]}")
        return out


def c_array(values, per_line: int = 4, indent: str = "    ") -> str:
    """A C initializer ``{...}`` of doubles (:func:`c_double`), ``per_line`` to a line."""
    items = [c_double(v) for v in values]
    rows = [", ".join(items[k : k + per_line]) for k in range(0, len(items), per_line)]
    return "{\n" + ",\n".join(indent + r for r in rows) + "\n}"


def c_matrix(rows) -> str:
    """A C initializer ``{{...}, ...}`` of rows of doubles."""
    return "{\n" + ",\n".join("    " + c_array(r, indent="        ").replace("\n}", "\n    }") for r in rows) + "\n}"


def can_plan(plant: Plant) -> bool:
    """Whether a setpoint's fit can be written: an errors hook, or the default errors (one per state)."""
    return plant.errors is not None or plant.tolerances is None


def _goal_code(p: str, plant: Plant, params: dict) -> str:
    """``<p>__goal(z, g, tol)``: the plant's goal hook, or every state within its tolerance (angles wrapped)."""
    ns, nt = plant.n_state, len(plant.tolerance_keys)
    head = f"static inline int {p}__goal(const double z[{ns}], const double g[{ns}], const double tol[{nt}])"
    if plant.goal is not None:
        body = _Fn("goal", plant.goal, {0: "z", 1: "g", 2: "tol"}, 3, params, p).body(None)
        unused = ["    (void)z;", "    (void)g;", "    (void)tol;"]
        return f"/* the plant's goal test (its goal hook) */\n{head}\n{{\n" + "\n".join(unused + body) + "\n}"
    angles = set(plant.angle_index())
    terms = [
        f"(fabs({p}__wrap_pi(z[{i}] - g[{i}])) <= tol[{i}])" if i in angles else f"(fabs(z[{i}] - g[{i}]) <= tol[{i}])"
        for i in range(ns)
    ]
    return (
        f"/* the default goal test: every state within its tolerance, angles wrapped */\n{head}\n{{\n"
        f"    return {' && '.join(terms)};\n}}"
    )


def _errors_code(p: str, plant: Plant, params: dict) -> str:
    """``<p>__errors(z, g, e)``: the plant's errors hook, or |z - g| per state (angles wrapped)."""
    ns, nt = plant.n_state, len(plant.tolerance_keys)
    head = f"static inline void {p}__errors(const double z[{ns}], const double g[{ns}], double e[{nt}])"
    if plant.errors is not None:
        body = ["    (void)z;", "    (void)g;", *_Fn("errors", plant.errors, {0: "z", 1: "g"}, 2, params, p).body("e")]
        what = "the plant's errors hook"
    else:
        angles = set(plant.angle_index())
        body = [
            f"    e[{i}] = fabs({p}__wrap_pi(z[{i}] - g[{i}]));"
            if i in angles
            else f"    e[{i}] = fabs(z[{i}] - g[{i}]);"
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


def plant_code(p: str, P: str, problem, params: dict, goal_tuples: Sequence[dict] = ()) -> tuple[list[str], str, str]:
    """``(#defines, typedefs, C functions)`` of a controller on ``problem``'s plant: features, windows, the goal
    test of ``done``, reset, step and (where the plant's errors can be written) the setpoint lookup ``plan``."""
    plant: Plant = problem.plant
    ns, nc, nt = plant.n_state, plant.n_control, len(plant.tolerance_keys)
    feat = plant.features[problem.features.name]
    sc = problem.features.scale
    mirror = plant.mirror
    holds = any(c.hold is not None for c in plant.controls)
    plan = can_plan(plant)
    lines = _Fn("features", feat.fn, {0: "z", 1: "goal", 2: "a_prev"}, 3, params, p).body("f")
    n_sc = feat.n_scaled
    scaled = "\n".join(
        f"    s[{i}] = f[{i}] / {c_double(sc[i])};" if i < n_sc else f"    s[{i}] = f[{i}];" for i in range(feat.n)
    )
    tasks = problem.tasks
    done_tol = [min(t.tolerance[k] for t in tasks) for k in plant.tolerance_keys]
    defines = [
        f"#define {P}_N_CONTROL {nc}",
        f"#define {P}_N_TOL {nt}",
        f"#define {P}_DONE_T_GOAL {max(t.t_goal for t in tasks)}",
    ]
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
        _goal_code(p, plant, params),
        f"/* the goal test of done: the tightest tolerance of the tasks per key "
        f"({', '.join(plant.tolerance_keys)}), the largest t_goal */\n"
        f"static const double {p}__done_tol[{nt}] = {{{', '.join(c_double(v) for v in done_tol)}}};",
    ]
    win_calls = []
    for k, c in enumerate(plant.controls):
        lo, hi = c_double(params[c.lo]), c_double(params[c.hi])
        w = [f"    /* channel {k}: {c.name} */", f"    lo_a = {lo};", f"    hi_a = {hi};"]
        if c.window is not None:
            body = _Fn(f"window_{k}", c.window, {0: "zm", 1: "goal"}, 2, params, p).body("ww")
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
                f"    {p}__window_{k}(zm, gs, ww);",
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
    from tshc.online.controller import angle_branches

    goal_wrap = []  # each angle of the goal moved by whole turns into the tasks' range (Controller.wrap_goal)
    for i, (branch_lo, branch_hi) in angle_branches(problem).items():
        lo_c, pi_c = c_double(branch_lo), c_double(math.pi)
        goal_wrap.append(
            f"    if (!({lo_c} < gs[{i}] && gs[{i}] <= {c_double(branch_hi)})) gs[{i}] = ({lo_c} + {pi_c}) + "
            f"{p}__wrap_rem((gs[{i}] - {lo_c}) - {pi_c});"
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
            *(
                f"        m->u_prev[{k}] = {c_double(c.hold)};"
                for k, c in enumerate(plant.controls)
                if c.hold is not None
            ),
            f"        for (k = 0; k < {nc}; ++k) a[k] = m->u_prev[k];",
            *("    " + ln for ln in unmirror),
            "        return;",
            "    }",
        ]
    code.append(
        f"""{P}_API void {p}_reset({p}_memory *m, const double start[{ns}], int mirror)
{{
    int k;
    (void)start;
{"    m->mirror = mirror != 0;" if mirror else "    (void)mirror;"}
{chr(10).join(reset)}
    for (k = 0; k < {nc}; ++k) m->a_prev[k] = 0.0;
    m->done = 0;
    m->run = 0;
    m->acted = 0;
    m->has_goal = 0;
    for (k = 0; k < {ns}; ++k) m->goal[k] = 0.0;
}}

{P}_API void {p}_step({p}_memory *m, const double z[{ns}], const double goal[{ns}], double a[{nc}])
{{
    static const double zero_goal[{ns}] = {{{", ".join(["0.0"] * ns)}}};
    double s[{P}_N_IN], u[{P}_N_OUT], zs[{ns}], gs[{ns}], zm[{ns}], ww[2], lo_a, hi_a, lo, hi, r_lo, r_hi;
    int k, same;
    if (!goal) goal = zero_goal; /* NULL: the goal at the origin of every state */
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
    {p}_act_d(s, u);
    for (k = 0; k < {ns}; ++k) zm[k] = zs[k];
{chr(10).join(zm_fix)}
{chr(10).join(win_calls)}
    for (k = 0; k < {nc}; ++k) {{
        m->u_prev[k] = a[k];
        m->a_prev[k] = u[k];
    }}
{chr(10).join(unmirror)}
}}"""
    )
    memory = (
        "/* actuator memory of tshc.Controller: the last applied controls and the last raw network outputs (in the\n"
        " * network's frame), the goal test's run of hits and done (latched until reset or a different goal) */\n"
        f"typedef struct {{\n    double u_prev[{nc}];\n    double a_prev[{nc}];\n"
        + ("    int mirror;\n" if mirror else "")
        + f"    int done, run, acted, has_goal;\n    double goal[{ns}];\n}} {p}_memory;"
    )
    if plan:
        defines.append(f"#define {P}_N_GOAL_TUPLES {len(goal_tuples)}")
        memory += (
            f"\n\n/* what {p}_plan chose: the serving task, whether its reached goal lies within the task's\n"
            f" * tolerances of the setpoint, and that reached goal's errors ({', '.join(plant.tolerance_keys)}) */\n"
            f"typedef struct {{\n    int task;\n    int certified;\n    double error[{nt}];\n}} {p}_plan_info;"
        )
        code.append(_plan_code(p, P, problem, params, list(goal_tuples)))
    return defines, memory, "\n\n".join(code)


def _plan_code(p: str, P: str, problem, params: dict, goal_tuples: list[dict]) -> str:
    """``<p>_plan``: the goal tuple that serves a setpoint (tshc.online.controller.Controller.plan)."""
    plant: Plant = problem.plant
    ns, nt = plant.n_state, len(plant.tolerance_keys)
    head = (
        f"{P}_API int {p}_plan(const double setpoint[{ns}], const double weights[{nt}], double goal[{ns}], "
        f"{p}_plan_info *info)"
    )
    n = len(goal_tuples)
    if not n:
        return f"""/* no goal tuples: no task of the file was solved */
{head}
{{
    (void)setpoint;
    (void)weights;
    (void)goal;
    if (info) info->task = -1;
    return -1;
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
    return f"""/* goal tuples (intended goal, reached goal, task); the tolerances of their tasks and the inverses */
static const double {p}__gt_intended[{n}][{ns}] = {c_matrix([g["intended"] for g in goal_tuples])};
static const double {p}__gt_reached[{n}][{ns}] = {c_matrix([g["reached"] for g in goal_tuples])};
static const int {p}__gt_task[{n}] = {{{", ".join(str(k) for k in tasks)}}};
static const double {p}__gt_tol[{n}][{nt}] = {c_matrix(tol_rows)};
static const double {p}__gt_inv_tol[{n}][{nt}] = {c_matrix(inv_rows)};

{_errors_code(p, plant, params)}

/* the goal to feed {p}_step for a setpoint{when}:
 * a tuple whose reached goal the task's tolerances certify first, then the smallest normalised error */
{head}
{{
    int mirror = {f"{p}__wrap_rem(setpoint[{by}]) < 0.0" if mirror else "0"};
    double zz[{ns}], e[{nt}], cbest = 0.0;
    int k, q, best = -1, cert_best = 0;
    for (k = 0; k < {ns}; ++k) zz[k] = setpoint[k];
{chr(10).join(m_set)}
    for (k = 0; k < {P}_N_GOAL_TUPLES; ++k) {{
        const double *w = weights ? weights : {p}__gt_inv_tol[k];
        double acc = 0.0, c;
        int cert = {p}__goal({p}__gt_reached[k], zz, {p}__gt_tol[k]);
        {p}__errors({p}__gt_reached[k], zz, e);
        for (q = 0; q < {nt}; ++q) {{
            double t = e[q] == 0.0 ? 0.0 : w[q] * e[q];
            acc += t * t;
        }}
        c = sqrt(acc);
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
