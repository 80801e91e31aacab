"""Export a controller file (semantics §8) as one dependency-free C99 header (``tshc export --format c``).

The header holds the weights as ``static const double`` arrays (``%.17g``, so every weight round-trips bit for bit),
the tanh MLP ``<prefix>_act`` with the float interface ``void tshc_act(const float s[], float u[])`` and its double
twin ``<prefix>_act_d``, the feature vector of the file (semantics §4), and the scaling of semantics §2 steps 3-4
(speed/steering windows with VVC and rate limits, affine scaling) for the bicycle or the force scaling of semantics
§7 for the cart-pole. ``<prefix>_step`` keeps the actuator memory like :meth:`tshc.online.controller.Controller.act`,
and for
the bicycle ``<prefix>_plan`` does the goal-tuple lookup and mirroring of
:meth:`tshc.online.controller.Controller.plan`. Only
``<math.h>`` is included; link with ``-lm``. Everything is computed in double."""

from __future__ import annotations

import math
import os
import re
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from tshc.export.c_plant import c_double
from tshc.files.controller_file import (
    check_format,
    problem_from_dict,
    read_controller,
    require_integrity,
    tshc_version,
)
from tshc.files.runfiles import write_text_atomic
from tshc.problem.networks import GATES, MLP, RecurrentNet

#: Formats ``main_export`` writes.
EXPORT_FORMATS = ("c",)
#: Network kinds and models the C exporter can write.
EXPORT_NETWORK_KINDS = ("mlp", "lstm", "gru")
EXPORT_MODELS = ("kinematic_bicycle", "cartpole")
#: Feature vectors per model that the exporter can write.
EXPORT_FEATURES = {"kinematic_bicycle": ("goal_delta", "goal_delta_steer"), "cartpole": ("cartpole_sincos",)}
_IDENT = re.compile(r"[A-Za-z_][A-Za-z0-9_]{0,31}")


def _array_1d(values: Sequence[float] | np.ndarray, indent: str = "    ", per_line: int = 4) -> str:
    items = [c_double(v) for v in values]
    rows = [", ".join(items[k : k + per_line]) for k in range(0, len(items), per_line)]
    return "{\n" + ",\n".join(indent + r for r in rows) + "\n}"


def _array_2d(rows: np.ndarray) -> str:
    inner = [_array_1d(r, indent="        ").replace("\n}", "\n    }") for r in rows]
    return "{\n" + ",\n".join("    " + r for r in inner) + "\n}"


def _check_doc(doc: dict, name_prefix: str):
    """Validate the document for export; returns ``(problem, theta)``."""
    if not (isinstance(name_prefix, str) and _IDENT.fullmatch(name_prefix)):
        raise ValueError(
            f"name_prefix: {name_prefix!r} must be a C identifier of 1-32 characters ([A-Za-z_][A-Za-z0-9_]*)"
        )
    doc = check_format(doc)
    net = doc.get("network")
    kind = net.get("kind") if isinstance(net, dict) else None
    if kind not in EXPORT_NETWORK_KINDS:
        raise ValueError(
            f"network.kind: {kind!r} cannot be exported to C by this version of tshc "
            f"(supported: {', '.join(EXPORT_NETWORK_KINDS)})"
        )
    model = doc.get("model")
    model_name = model.get("name") if isinstance(model, dict) else None
    problem, theta = problem_from_dict(doc)
    if model_name not in EXPORT_MODELS:  # a user plant: its feature and window functions translated to C
        from tshc.export.c_plant import CTranslationError, plant_code

        if getattr(problem.model, "gears", ()):
            raise ValueError("model.params.gears: the gear channel cannot be exported to C by this version of tshc")
        try:
            plant_code("t", "T", problem, _plant_params(problem))
        except CTranslationError as e:
            raise ValueError(f"model.name: plant {model_name!r} cannot be exported to C: {e}") from None
        return problem, theta
    if getattr(problem.model, "gears", ()):
        raise ValueError("model.params.gears: the gear channel cannot be exported to C by this version of tshc")
    if not isinstance(problem.network, (MLP, RecurrentNet)):
        raise ValueError(f"network.kind: {kind!r} did not build an MLP, LSTM or GRU controller")
    if problem.features.name not in EXPORT_FEATURES[model_name]:
        raise ValueError(
            f"features.name: {problem.features.name!r} cannot be exported for {model_name} "
            f"(supported: {', '.join(EXPORT_FEATURES[model_name])})"
        )
    return problem, theta


def _float_act(p: str, P: str) -> str:
    """The float interface ``<prefix>_act`` over the double ``<prefix>_act_d`` (MLP and recurrent alike)."""
    return f"""{P}_API void {p}_act(const float s[{P}_N_IN], float u[{P}_N_OUT])
{{
    double sd[{P}_N_IN], ud[{P}_N_OUT];
    int k;
    for (k = 0; k < {P}_N_IN; ++k) sd[k] = (double)s[k];
    {p}_act_d(sd, ud);
    for (k = 0; k < {P}_N_OUT; ++k) u[k] = (float)ud[k];
}}"""


def _network_code(p: str, P: str, net: MLP, theta: np.ndarray) -> str:
    params = net.unflatten(np.asarray(theta, dtype=np.float64))
    out = []
    for k, (W, b) in enumerate(params):
        o, i = W.shape
        out.append(f"/* layer {k}: {i} -> {o}, W[out][in] row-major, then b (semantics §5) */")
        out.append(f"static const double {p}__W{k}[{o}][{i}] = {_array_2d(W)};")
        out.append(f"static const double {p}__b{k}[{o}] = {_array_1d(b)};")
    width = max(net.layers[1:-1], default=1)
    body = [f"{P}_API void {p}_act_d(const double s[{P}_N_IN], double u[{P}_N_OUT])", "{"]
    body.append(f"    double h0[{width}], h1[{width}];")
    body.append("    double acc;")
    body.append("    int i, o;")
    body.append("    (void)h0;")
    body.append("    (void)h1;")
    n_layers = len(params)
    for k, (W, _) in enumerate(params):
        o, i = W.shape
        src = "s" if k == 0 else f"h{(k - 1) % 2}"
        dst = "u" if k == n_layers - 1 else f"h{k % 2}"
        body.append(f"    for (o = 0; o < {o}; ++o) {{")
        body.append("        acc = 0.0;")
        body.append(f"        for (i = 0; i < {i}; ++i) acc += {p}__W{k}[o][i] * {src}[i];")
        body.append(f"        {dst}[o] = tanh(acc + {p}__b{k}[o]);")
        body.append("    }")
    body.append("}")
    out.append("\n".join(body))
    out.append(_float_act(p, P))
    return "\n\n".join(out)


def _recurrent_code(p: str, P: str, net: RecurrentNet, theta: np.ndarray) -> str:
    """The LSTM / GRU controller of ``tshc.problem.networks.RecurrentNet`` in C: weights, the state struct
    ``<prefix>_net_state`` with ``<prefix>_net_reset_state``, ``<prefix>_net_step_d`` (one time step), and the
    stateful ``<prefix>_act`` / ``<prefix>_act_d`` on a static state reset by ``<prefix>_net_reset``."""
    layers = net.unflatten(np.asarray(theta, dtype=np.float64))
    lstm = net.kind == "lstm"
    K = len(net.hidden)
    out = []
    fields = []
    for k, (layer, H) in enumerate(zip(layers[:-1], net.hidden, strict=True)):
        GH, i = layer["W"].shape
        gates = ", ".join(GATES[net.kind])
        out.append(
            f"/* {net.kind} layer {k}: {i} -> {H}, gates {gates} (rows q*H + k), W[GH][in], U[GH][H], b[GH]"
            + (", peepholes p_i, p_f, p_o" if lstm else "")
            + " */"
        )
        out.append(f"static const double {p}__W{k}[{GH}][{i}] = {_array_2d(layer['W'])};")
        out.append(f"static const double {p}__U{k}[{GH}][{H}] = {_array_2d(layer['U'])};")
        out.append(f"static const double {p}__b{k}[{GH}] = {_array_1d(layer['b'])};")
        if lstm:
            out.append(f"static const double {p}__p{k}[{3 * H}] = {_array_1d(layer['p'])};")
            fields.append(f"    double c{k}[{H}];")
        fields.append(f"    double h{k}[{H}];")
    Wo, bo = layers[-1]["W"], layers[-1]["b"]
    o, i = Wo.shape
    out.append(f"/* dense output layer: {i} -> {o}, tanh (semantics §5) */")
    out.append(f"static const double {p}__W{K}[{o}][{i}] = {_array_2d(Wo)};")
    out.append(f"static const double {p}__b{K}[{o}] = {_array_1d(bo)};")
    what = "c and h of every LSTM layer" if lstm else "h of every GRU layer"
    out.append(
        f"/* recurrent state ({what}); zero at every task start (Alg. 1 step 11) */\n"
        f"typedef struct {{\n" + "\n".join(fields) + f"\n}} {p}_net_state;"
    )
    out.append(f"static inline double {p}__sigmoid(double a) {{ return 1.0 / (1.0 + exp(-a)); }}")
    reset = [f"{P}_API void {p}_net_reset_state({p}_net_state *st)", "{", "    int k;"]
    for k, H in enumerate(net.hidden):
        if lstm:
            reset.append(f"    for (k = 0; k < {H}; ++k) st->c{k}[k] = 0.0;")
        reset.append(f"    for (k = 0; k < {H}; ++k) st->h{k}[k] = 0.0;")
    reset.append("}")
    out.append("\n".join(reset))
    width = max(net.hidden)
    body = [f"{P}_API void {p}_net_step_d({p}_net_state *st, const double s[{P}_N_IN], double u[{P}_N_OUT])", "{"]
    body.append(f"    double a[{4 * width}], x[{width}], acc;")
    body.append("    int i, q, k;")
    src, n_src = "s", net.n_in
    for k, H in enumerate(net.hidden):
        G = net.n_gates * H
        body.append(f"    /* layer {k} */")
        body.append(f"    for (k = 0; k < {n_src}; ++k) x[k] = {src}[k];" if src != "s" else "    (void)x;")
        xin = "x" if src != "s" else "s"
        if lstm:
            body += [
                f"    for (q = 0; q < {G}; ++q) {{",
                f"        acc = {p}__b{k}[q];",
                f"        for (i = 0; i < {n_src}; ++i) acc += {p}__W{k}[q][i] * {xin}[i];",
                f"        for (i = 0; i < {H}; ++i) acc += {p}__U{k}[q][i] * st->h{k}[i];",
                "        a[q] = acc;",
                "    }",
                f"    for (k = 0; k < {H}; ++k) {{",
                f"        double c = st->c{k}[k];",
                f"        double ig = {p}__sigmoid(a[k] + {p}__p{k}[k] * c);",
                f"        double fg = {p}__sigmoid(a[{H} + k] + {p}__p{k}[{H} + k] * c);",
                f"        double gg = tanh(a[{2 * H} + k]);",
                "        double og;",
                "        c = fg * c + ig * gg;",
                f"        og = {p}__sigmoid(a[{3 * H} + k] + {p}__p{k}[{2 * H} + k] * c);",
                f"        st->c{k}[k] = c;",
                f"        st->h{k}[k] = og * tanh(c);",
                "    }",
            ]
        else:
            body += [
                f"    for (q = 0; q < {2 * H}; ++q) {{",
                f"        acc = {p}__b{k}[q];",
                f"        for (i = 0; i < {n_src}; ++i) acc += {p}__W{k}[q][i] * {xin}[i];",
                f"        for (i = 0; i < {H}; ++i) acc += {p}__U{k}[q][i] * st->h{k}[i];",
                "        a[q] = acc;",
                "    }",
                f"    for (k = 0; k < {H}; ++k) a[{3 * H} + k] = {p}__sigmoid(a[k]) * st->h{k}[k]; /* r * h */",
                f"    for (q = {2 * H}; q < {3 * H}; ++q) {{",
                f"        acc = {p}__b{k}[q];",
                f"        for (i = 0; i < {n_src}; ++i) acc += {p}__W{k}[q][i] * {xin}[i];",
                f"        for (i = 0; i < {H}; ++i) acc += {p}__U{k}[q][i] * a[{3 * H} + i];",
                "        a[q] = acc;",
                "    }",
                f"    for (k = 0; k < {H}; ++k) {{",
                f"        double z = {p}__sigmoid(a[{H} + k]);",
                f"        st->h{k}[k] = z * st->h{k}[k] + (1.0 - z) * tanh(a[{2 * H} + k]);",
                "    }",
            ]
        src, n_src = f"st->h{k}", H
    body += [
        f"    for (q = 0; q < {o}; ++q) {{",
        f"        acc = {p}__b{K}[q];",
        f"        for (i = 0; i < {n_src}; ++i) acc += {p}__W{K}[q][i] * {src}[i];",
        "        u[q] = tanh(acc);",
        "    }",
        "}",
    ]
    out.append("\n".join(body))
    out.append(
        f"""/* the state of {p}_act / {p}_act_d (one controller per program; {p}_step keeps its own in the memory) */
static {p}_net_state {p}__net;

{P}_API void {p}_net_reset(void) {{ {p}_net_reset_state(&{p}__net); }}

{P}_API void {p}_act_d(const double s[{P}_N_IN], double u[{P}_N_OUT]) {{ {p}_net_step_d(&{p}__net, s, u); }}

"""
        + _float_act(p, P)
    )
    return "\n\n".join(out)


def _helpers(p: str) -> str:
    return f"""/* Python's max/min/clip, NaN behaviour included (tshc.problem.constraints) */
static inline double {p}__max(double a, double b) {{ return b > a ? b : a; }}
static inline double {p}__min(double a, double b) {{ return b < a ? b : a; }}
static inline double {p}__clip(double a, double lo, double hi) {{ return {p}__min({p}__max(a, lo), hi); }}
/* affine map of a network output in [-1, 1] onto [lo, hi] (semantics §2 step 4) */
static inline double {p}__scale(double u, double lo, double hi) {{ return lo + (u + 1.0) * 0.5 * (hi - lo); }}"""


def _bicycle_code(p: str, P: str, problem, goal_tuples: list[dict]) -> str:
    m, vvc, f = problem.model, problem.vvc, problem.features
    sc = f.scale
    steer = f.name == "goal_delta_steer"
    feat = f"""{P}_API void {p}_features(const double z[4], const double goal[4], double u_prev_steer,
{" " * (len(P) + len(p) + 20)}double s[{P}_N_IN])
{{
    s[0] = (goal[0] - z[0]) / {c_double(sc[0])};
    s[1] = (goal[1] - z[1]) / {c_double(sc[1])};
    s[2] = (goal[2] - z[2]) / {c_double(sc[2])};
    s[3] = (goal[3] - z[3]) / {c_double(sc[3])};
    {"s[4] = u_prev_steer;" if steer else "(void)u_prev_steer;"}
}}"""
    if vvc.kind == "none":
        bounds = f"    vmin_t = {P}_V_MIN;\n    vmax_t = {P}_V_MAX;\n    (void)goal;"
    elif vvc.kind == "constant_margin":
        bounds = f"    vmin_t = goal[3] - {c_double(vvc.margin)};\n    vmax_t = goal[3] + {c_double(vvc.margin)};"
    else:
        r = c_double(vvc.radius)
        bounds = f"""    double e_d = hypot(z[0] - goal[0], z[1] - goal[1]);
    if (e_d >= {r}) {{
        vmin_t = {P}_V_MIN;
        vmax_t = {P}_V_MAX;
    }} else {{
        double fr = e_d / {r};
        vmin_t = goal[3] + ({P}_V_MIN - goal[3]) * fr;
        vmax_t = goal[3] + ({P}_V_MAX - goal[3]) * fr;
    }}"""
    windows = f"""/* rate window of semantics §2 step 3; when the absolute window is out of reach the rate limit wins */
static inline void {p}__rate_window(double prev, double lo_abs, double hi_abs, double rate_lo, double rate_hi,
{" " * (len(p) + 33)}double w[2])
{{
    double r_lo = prev + rate_lo * {P}_TS;
    double r_hi = prev + rate_hi * {P}_TS;
    double lo = {p}__max(lo_abs, r_lo);
    double hi = {p}__min(hi_abs, r_hi);
    if (lo > hi) {{
        double q = {p}__clip({p}__clip(prev, lo_abs, hi_abs), r_lo, r_hi);
        lo = q;
        hi = q;
    }}
    w[0] = lo;
    w[1] = hi;
}}

{P}_API void {p}_windows(const double z[4], double delta_prev, const double goal[4], double w[4])
{{
    double vmin_t, vmax_t;
{bounds}
    vmin_t = {p}__max(vmin_t, {P}_V_MIN);
    vmax_t = {p}__min(vmax_t, {P}_V_MAX);
    {p}__rate_window(z[3], vmin_t, vmax_t, {c_double(m.dv_min)}, {c_double(m.dv_max)}, w);
    {p}__rate_window(delta_prev, {c_double(m.delta_min)}, {c_double(m.delta_max)}, {c_double(m.ddelta_min)},
{" " * (len(p) + 18)}{c_double(m.ddelta_max)}, w + 2);
}}"""
    from tshc.online.controller import Controller

    ctl = Controller(problem, np.zeros(problem.n_params))
    dtol = ctl.done_tolerance
    lo_b, hi_b = ctl._branch[2]
    wrap = f"""/* wrap to (-pi, pi] (tshc.problem.rewards.wrap_angle) */
static inline double {p}__wrap(double a)
{{
    double w = remainder(a, {c_double(2.0 * math.pi)});
    return w > {c_double(-math.pi)} ? w : w + {c_double(2.0 * math.pi)};
}}

/* wrap to [-pi, pi): a - 2 pi floor((a + pi) / 2 pi) (the plant's wrap, eq. 1) */
static inline double {p}__wrap_pi(double a)
{{
    return a - {c_double(2.0 * math.pi)} * floor((a + {c_double(math.pi)}) / {c_double(2.0 * math.pi)});
}}

/* a goal heading moved by whole turns into ({c_double(lo_b)}, {c_double(hi_b)}], the range of the tasks' goals
 * (tshc.online.controller.Controller.wrap_goal): 270 deg and -90 deg are the same goal */
static inline double {p}__goal_heading(double g)
{{
    if ({c_double(lo_b)} < g && g <= {c_double(hi_b)}) return g;
    return ({c_double(lo_b)} + {c_double(math.pi)}) + {p}__wrap((g - {c_double(lo_b)}) - {c_double(math.pi)});
}}

/* the bicycle's goal test (eq. 1) of state z against goal g with tolerances tol = [distance, heading, speed] */
static inline int {p}__goal_test(const double z[4], const double g[4], const double tol[3])
{{
    double gx = z[0] - g[0], gy = z[1] - g[1];
    return sqrt(gx * gx + gy * gy) <= tol[0] && fabs({p}__wrap_pi(z[2] - g[2])) <= tol[1]
           && fabs(z[3] - g[3]) <= tol[2];
}}

/* the goal test of done: the tightest tolerances of the tasks, the largest t_goal */
static const double {p}__done_tol[3] = {{{c_double(dtol["distance"])}, {c_double(dtol["heading"])}, \
{c_double(dtol["speed"])}}};"""
    step = f"""{P}_API void {p}_reset({p}_memory *m, const double start[4], int mirror)
{{
    int k;
    m->v_prev = start[3];
    m->delta_prev = 0.0;
    m->u_prev_steer = 0.0;
    m->mirror = mirror != 0;
    m->done = 0;
    m->run = 0;
    m->acted = 0;
    m->has_goal = 0;
    for (k = 0; k < 4; ++k) m->goal[k] = 0.0;
}}

{P}_API void {p}_step({p}_memory *m, const double z[4], const double goal[4], double a[2])
{{
    double zs[4], gs[4], zm[4], s[{P}_N_IN], u[{P}_N_OUT], w[4], v_t, delta_t;
    int k, same = m->has_goal;
    for (k = 0; k < 4; ++k) same = same && goal[k] == m->goal[k];
    if (!same) {{ /* a new goal: done is cleared */
        m->done = 0;
        m->run = 0;
        m->has_goal = 1;
        for (k = 0; k < 4; ++k) m->goal[k] = goal[k];
    }}
    for (k = 0; k < 4; ++k) {{
        zs[k] = z[k];
        gs[k] = goal[k];
    }}
    if (m->mirror) {{
        zs[1] = -zs[1];
        zs[2] = -zs[2];
        gs[1] = -gs[1];
        gs[2] = -gs[2];
    }}
    gs[2] = {p}__goal_heading(gs[2]);
    if (m->acted && !m->done) {{ /* the goal test applies to states a step produced (eq. 2) */
        m->run = {p}__goal_test(zs, gs, {p}__done_tol) ? m->run + 1 : 0;
        m->done = m->run >= {P}_DONE_T_GOAL;
    }}
    m->acted = 1;
    if (m->done) {{ /* standstill: speed 0 (a step outside its rate window), steering held, no network */
        m->v_prev = 0.0;
        a[0] = 0.0;
        a[1] = m->mirror ? -m->delta_prev : m->delta_prev;
        return;
    }}
    {p}_features(zs, gs, m->u_prev_steer, s);
    {p}_act_d(s, u);
    zm[0] = zs[0];
    zm[1] = zs[1];
    zm[2] = zs[2];
    zm[3] = m->v_prev;
    {p}_windows(zm, m->delta_prev, gs, w);
    v_t = {p}__scale({p}__clip(u[0], -1.0, 1.0), w[0], w[1]);
    delta_t = {p}__scale({p}__clip(u[1], -1.0, 1.0), w[2], w[3]);
    m->v_prev = v_t;
    m->delta_prev = delta_t;
    m->u_prev_steer = u[1];
    a[0] = v_t;
    a[1] = m->mirror ? -delta_t : delta_t;
}}"""
    n = len(goal_tuples)
    if not n:
        plan = f"""/* no goal tuples: no task of the file was solved */

{P}_API int {p}_plan(const double setpoint[4], const double weights[3], double goal[4], {p}_plan_info *info)
{{
    (void)setpoint;
    (void)weights;
    (void)goal;
    if (info) info->task = -1;
    return -1;
}}"""
        return "\n\n".join([feat, windows, wrap, step, plan])
    tasks = [g.get("task") for g in goal_tuples]
    for i, (k, g) in enumerate(zip(tasks, goal_tuples, strict=True)):
        if k is None:  # older writers: the task whose goal the tuple names
            tasks[i] = next(j for j, t in enumerate(problem.tasks) if list(t.goal) == list(g["intended"]))
    task_of = [int(k) for k in tasks if k is not None]  # every tuple's task, resolved above
    tols = [problem.tasks[k].tolerance for k in task_of]
    keys = ("distance", "heading", "speed")
    tol_rows = np.array([[t[k] for k in keys] for t in tols], dtype=np.float64)
    inv_rows = np.array([[1.0 / t[k] if t[k] > 0 else math.inf for k in keys] for t in tols], dtype=np.float64)
    intended = np.array([g["intended"] for g in goal_tuples], dtype=np.float64)
    reached = np.array([g["reached"] for g in goal_tuples], dtype=np.float64)
    tables = (
        f"static const double {p}__gt_intended[{n}][4] = {_array_2d(intended)};\n"
        f"static const double {p}__gt_reached[{n}][4] = {_array_2d(reached)};\n"
        f"static const int {p}__gt_task[{n}] = {{{', '.join(str(k) for k in task_of)}}};\n"
        f"/* the tolerances of each tuple's task (distance m, heading rad, speed m/s) and their inverses */\n"
        f"static const double {p}__gt_tol[{n}][3] = {_array_2d(tol_rows)};\n"
        f"static const double {p}__gt_inv_tol[{n}][3] = {_array_2d(inv_rows)};"
    )
    plan = f"""{tables}

/* the reached goal's errors from setpoint zz: distance, |wrapped heading error|, |speed error| */
static inline void {p}__errors(const double r[4], const double zz[4], double e[3])
{{
    double dx = r[0] - zz[0], dy = r[1] - zz[1];
    e[0] = sqrt(dx * dx + dy * dy);
    e[1] = fabs({p}__wrap_pi(r[2] - zz[2]));
    e[2] = fabs(r[3] - zz[3]);
}}

{P}_API int {p}_plan(const double setpoint[4], const double weights[3], double goal[4], {p}_plan_info *info)
{{
    int mirror = {p}__wrap(setpoint[2]) < 0.0;
    double zz[4], e[3], cbest = 0.0;
    int k, q, best = -1, cert_best = 0;
    for (k = 0; k < 4; ++k) zz[k] = setpoint[k];
    if (mirror) {{
        zz[1] = -zz[1];
        zz[2] = -zz[2];
    }}
    for (k = 0; k < {P}_N_GOAL_TUPLES; ++k) {{
        const double *w = weights ? weights : {p}__gt_inv_tol[k];
        double acc = 0.0, c;
        int cert = {p}__goal_test({p}__gt_reached[k], zz, {p}__gt_tol[k]);
        {p}__errors({p}__gt_reached[k], zz, e);
        for (q = 0; q < 3; ++q) {{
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
    for (k = 0; k < 4; ++k) goal[k] = {p}__gt_intended[best][k];
    if (mirror) {{
        goal[1] = -goal[1];
        goal[2] = -goal[2];
    }}
    if (info) {{
        info->task = {p}__gt_task[best];
        info->certified = cert_best;
        {p}__errors({p}__gt_reached[best], zz, info->error);
    }}
    return mirror;
}}"""
    return "\n\n".join([feat, windows, wrap, step, plan])


def _cartpole_code(p: str, P: str, problem) -> str:
    sc = problem.features.scale
    m = problem.model
    return f"""{P}_API void {p}_features(const double z[4], const double goal[4], double u_prev_steer,
{" " * (len(P) + len(p) + 20)}double s[{P}_N_IN])
{{
    (void)goal;
    (void)u_prev_steer;
    s[0] = z[0] / {c_double(sc[0])};
    s[1] = z[1] / {c_double(sc[1])};
    s[2] = sin(z[2]) / {c_double(sc[2])};
    s[3] = cos(z[2]) / {c_double(sc[3])};
    s[4] = z[3] / {c_double(sc[4])};
}}

{P}_API void {p}_reset({p}_memory *m, const double start[4], int mirror)
{{
    (void)start;
    (void)mirror;
    m->force_prev = 0.0;
}}

{P}_API void {p}_step({p}_memory *m, const double z[4], const double goal[4], double a[1])
{{
    double s[{P}_N_IN], u[{P}_N_OUT];
    {p}_features(z, goal, 0.0, s);
    {p}_act_d(s, u);
    a[0] = {p}__scale({p}__clip(u[0], -1.0, 1.0), {c_double(m.force_min)}, {c_double(m.force_max)});
    m->force_prev = a[0];
}}"""


def _header_comment(p: str, P: str, problem, n_tuples: int) -> str:
    net, f, m = problem.network, problem.features, problem.model
    bicycle = problem.model_name == "kinematic_bicycle"
    scale = ", ".join(f"{s:.17g}" for s in f.scale)
    vvc = problem.vvc.to_dict()
    lines = [
        f"{P} controller: generated by tshc {tshc_version()} (tshc export --format c) from a tshc controller file",
        "file. Self-contained C99; only <math.h> is used (link with -lm). Do not edit: re-export instead.",
        "",
        f"model {problem.model_name}, sampling time {P}_TS = {m.ts:.17g} s (call {p}_step once per {P}_TS)",
        f"features {f.name}, scale [{scale}] (semantics §4)",
        (
            f"network tanh MLP {list(net.layers)}, {net.n_params} parameters, every output in [-1, 1] (semantics §5)"
            if net.kind == "mlp"
            else f"network {net.kind} {list(net.layers)} (gates {', '.join(GATES[net.kind])}; docs/format.md) with a "
            f"tanh dense output, {net.n_params} parameters, every output in [-1, 1] (semantics §5)"
        ),
    ]
    if bicycle:
        lines.append(f"vvc {vvc} (semantics §3); {n_tuples} goal tuple(s)")
    lines += [
        "",
        f"All functions are declared {P}_API (default: static inline; #define {P}_API before including this",
        "header for other linkage, e.g. to build a shared library). Everything is computed in double.",
        "",
        f"  void {p}_act(const float s[{P}_N_IN], float u[{P}_N_OUT]);",
        "      The network alone: feature vector s -> outputs u in [-1, 1] (float interface)."
        + ("" if net.kind == "mlp" else f" Recurrent: one time step on a static state; {p}_net_reset() zeroes it."),
        f"  void {p}_act_d(const double s[{P}_N_IN], double u[{P}_N_OUT]);",
        "      The same in double.",
    ]
    if net.kind != "mlp":
        lines += [
            f"  void {p}_net_reset(void);",
            f"      Zero the recurrent state of {p}_act / {p}_act_d (call at every task start, Alg. 1 step 11).",
            f"  void {p}_net_reset_state({p}_net_state *st);  void {p}_net_step_d({p}_net_state *st, const double s[],"
            " double u[]);",
            f"      The same on an explicit state; {p}_memory holds one ({p}_reset zeroes it, {p}_step advances it).",
        ]
    lines += [
        f"  void {p}_features(const double z[4], const double goal[4], double u_prev_steer, double s[{P}_N_IN]);",
    ]
    if bicycle:
        lines += [
            "      semantics §4 feature vector of state z = [x, y, psi, v] and goal [x, y, psi, v]"
            + ("; s[4] = u_prev_steer." if f.name == "goal_delta_steer" else "; u_prev_steer is unused."),
            f"  void {p}_windows(const double z[4], double delta_prev, const double goal[4], double w[4]);",
            "      semantics §2 step 3: w = [lo_v, hi_v, lo_delta, hi_delta] from the VVC, the absolute limits and the",
            "      rate limits; z[3] must be the previous commanded speed v_prev.",
            f"  void {p}_reset({p}_memory *m, const double start[4], int mirror);",
            "      Start an episode: v_prev = start[3], delta_prev = 0, previous steering output 0; a non-zero",
            "      mirror serves it by control mirroring (y -> -y, psi -> -psi, steering negated); done cleared.",
            f"  void {p}_step({p}_memory *m, const double z[4], const double goal[4], double a[2]);",
            "      One sampling step (semantics §2 steps 1-4, tshc.Controller.act): measured state z and goal",
            "      (real frame) -> controls a = [v_t (m/s), delta_t (rad)] to apply; the memory advances.",
            "      The goal heading is first moved by whole turns into the range of the tasks' goals (270 deg = -90).",
            "      done: from the second step after reset on, the state is checked against the goal (eq. 1 with the",
            f"      tightest task tolerances, {P}_DONE_T_GOAL consecutive hits); then m->done latches and the step",
            "      holds still (speed 0, a step outside its rate window; steering held) until the goal changes.",
            f"  int {p}_plan(const double setpoint[4], const double weights[3], double goal[4], {p}_plan_info *info);",
            "      Goal-tuple choice with mirroring (tshc.Controller.plan): a reached goal within its task's",
            "      tolerances of the setpoint first, then the smallest sqrt(sum (w_i e_i)^2) over the errors",
            "      e = [distance m, heading rad, speed m/s], w = weights or (NULL) 1 / the tuple's task tolerances.",
            "      Writes the intended goal (real frame) to feed to step, fills info (may be NULL) with the serving",
            "      task, certified (0/1) and its error, and returns the mirror flag for reset (0 or 1), or -1 when the",
            f"      file has no goal tuples ({P}_N_GOAL_TUPLES == 0).",
        ]
    else:
        lines += [
            "      cartpole_sincos features (semantics §4) of z = [x, x_dot, theta, theta_dot]; goal, u_prev unused.",
            f"  void {p}_reset({p}_memory *m, const double start[4], int mirror);",
            "      Start an episode (the cart-pole has no actuator memory; start and mirror are unused).",
            f"  void {p}_step({p}_memory *m, const double z[4], const double goal[4], double a[1]);",
            "      One sampling step (semantics §7): state z -> force a[0] in [force_min, force_max] N (goal unused,",
            "      may be NULL).",
        ]
    return "/*\n" + "\n".join((" * " + s).rstrip() for s in lines) + "\n */"


def _plant_params(problem) -> dict:
    return dict(problem.plant.record(problem.model, problem).__dict__)


def _plant_header_comment(p: str, P: str, problem) -> str:
    net, f, plant = problem.network, problem.features, problem.plant
    ns, nc = plant.n_state, plant.n_control
    lines = [
        f"{P} controller: generated by tshc {tshc_version()} (tshc export --format c) from a tshc controller",
        "file. Self-contained C99; only <math.h> is used (link with -lm). Do not edit: re-export instead.",
        "",
        f"plant {plant.name} (source sha256 {plant.source_hash()[:16]}...), states {', '.join(plant.states)};",
        f"controls {', '.join(c.name for c in plant.controls)}; sampling time {P}_TS = {problem.model.ts:.17g} s",
        f"features {f.name}; network {net.kind} {list(net.layers)}, {net.n_params} parameters",
        "",
        f"  void {p}_act_d(const double s[{P}_N_IN], double u[{P}_N_OUT]);  (and the float {p}_act)",
        "      The network alone: feature vector s -> outputs u in [-1, 1].",
        f"  void {p}_features(const double z[{ns}], const double goal[{ns}], const double a_prev[{nc}],"
        f" double s[{P}_N_IN]);",
        "      The plant's feature vector, translated from its Python definition.",
        f"  void {p}_reset({p}_memory *m, const double start[{ns}], int mirror);",
        "      Start an episode (mirror is unused).",
        f"  void {p}_step({p}_memory *m, const double z[{ns}], const double goal[{ns}], double a[{nc}]);",
        "      One sampling step (tshc.Controller.act): measured state and goal -> the controls to apply,",
        "      each inside its channel's window (absolute limits, window hook, rate limits); the memory advances.",
    ]
    return "/*\n" + "\n".join((" * " + s).rstrip() for s in lines) + "\n */"


def export_c(doc: dict, name_prefix: str = "tshc") -> str:
    """One self-contained C99 header implementing the controller of ``doc`` (a controller document).

    ``name_prefix`` prefixes every C name (functions ``<prefix>_*``, macros ``<PREFIX>_*``), so several
    controllers can live in one program. Raises ValueError naming the field for a document that is invalid or
    cannot be exported (network kinds other than ``mlp``, models other than the bicycle and the cart-pole).
    """
    problem, theta = _check_doc(doc, name_prefix)
    p, P = name_prefix, name_prefix.upper()
    net = problem.network
    bicycle = problem.model_name == "kinematic_bicycle"
    goal_tuples = list(doc.get("goal_tuples") or []) if bicycle else []
    guard = f"{P}_CONTROLLER_H"
    m = problem.model
    user = problem.model_name not in EXPORT_MODELS
    defines = [
        f"#define {P}_N_IN {net.n_in}",
        f"#define {P}_N_OUT {net.n_out}",
        f"#define {P}_N_STATE {problem.plant.n_state}",
        f"#define {P}_TS ({c_double(m.ts)})",
    ]
    if user:
        from tshc.export.c_plant import plant_code

        memory, model_code = plant_code(p, P, problem, _plant_params(problem))
    elif bicycle:
        defines += [
            f"#define {P}_V_MIN ({c_double(m.v_min)})",
            f"#define {P}_V_MAX ({c_double(m.v_max)})",
            f"#define {P}_N_GOAL_TUPLES {len(goal_tuples)}",
            f"#define {P}_DONE_T_GOAL {max(t.t_goal for t in problem.tasks)}",
        ]
        memory = (
            "/* actuator memory of tshc.Controller: last commanded speed and steering, previous steering\n"
            " * output of the network (in the network's, possibly mirrored, frame), mirror flag */\n"
            f"typedef struct {{\n    double v_prev;\n    double delta_prev;\n    double u_prev_steer;\n"
            f"    int mirror;\n"
            "    int done; /* latched at the goal (tshc.Controller.done): standstill until the goal changes */\n"
            f"    int run, acted, has_goal;\n    double goal[4];\n}} {p}_memory;\n\n"
            f"/* what {p}_plan chose: the serving task, whether its reached goal lies within the task's tolerances\n"
            " * of the setpoint, and that reached goal's error from it (distance m, heading rad, speed m/s) */\n"
            f"typedef struct {{\n    int task;\n    int certified;\n    double error[3];\n}} {p}_plan_info;"
        )
        model_code = _bicycle_code(p, P, problem, goal_tuples)
    else:
        memory = (
            "/* the cart-pole has no actuator memory; force_prev records the last force */\n"
            f"typedef struct {{\n    double force_prev;\n}} {p}_memory;"
        )
        model_code = _cartpole_code(p, P, problem)
    recurrent = isinstance(net, RecurrentNet)
    if recurrent:  # the memory carries the network state; reset zeroes it and step advances it
        net_code = _recurrent_code(p, P, net, theta)
        memory = memory.replace(f"}} {p}_memory;", f"    {p}_net_state net;\n}} {p}_memory;")
        call = f"    {p}_act_d(s, u);\n"
        assert model_code.count(call) == 1
        model_code = model_code.replace(call, f"    {p}_net_step_d(&m->net, s, u);\n")
        anchor = (
            f"for (k = 0; k < {problem.plant.n_control}; ++k) m->a_prev[k] = 0.0;"
            if user
            else ("m->mirror = mirror != 0;" if bicycle else "m->force_prev = 0.0;")
        )
        model_code = model_code.replace(anchor, anchor + f"\n    {p}_net_reset_state(&m->net);")
    else:
        net_code = _network_code(p, P, net, theta)
    parts = [
        _plant_header_comment(p, P, problem) if user else _header_comment(p, P, problem, len(goal_tuples)),
        f"#ifndef {guard}\n#define {guard}\n\n#include <math.h>",
        f"#ifndef {P}_API\n#define {P}_API static inline\n#endif",
        "\n".join(defines),
        *([net_code, memory] if recurrent else [memory]),
        _helpers(p),
        *([] if recurrent else [net_code]),
        model_code,
        f"#endif /* {guard} */\n",
    ]
    return "\n\n".join(parts)


def main_export(
    controller_path: str | os.PathLike,
    out_path: str | os.PathLike,
    fmt: str = "c",
    force: bool = False,
    name_prefix: str = "tshc",
    check_hash: bool = True,
) -> Path:
    """Read a controller file, export it in ``fmt`` and write ``out_path`` atomically (temp file + os.replace).

    An existing ``out_path`` with different content is never replaced unless ``force``; one with identical
    content is left as it is. Raises ValueError for an unknown format or an invalid/unexportable controller
    file (the message names the field), :class:`tshc.files.controller_file.IntegrityError` (a ValueError) for a file
    that does not match its recorded hashes unless ``check_hash`` is false, FileExistsError for a refused
    overwrite.
    """
    if fmt not in EXPORT_FORMATS:
        raise ValueError(f"format: {fmt!r} is not supported (allowed: {', '.join(EXPORT_FORMATS)})")
    import json

    from tshc.online.controller import is_partition

    with open(controller_path, encoding="utf-8") as f:
        try:
            raw = json.load(f)
        except json.JSONDecodeError as e:
            raise ValueError(f"document: not valid JSON ({e})") from None
    if is_partition(raw):  # a partitioned controller: every member and the dispatcher
        if check_hash:
            for m, d in enumerate(raw.get("members") or []):
                require_integrity(d, f"{controller_path}: members[{m}]")
        text = export_partition_c(raw, name_prefix=name_prefix)
    else:
        text = export_c(read_controller(controller_path, check_hash=check_hash), name_prefix=name_prefix)
    return write_export(text, out_path, force)


def write_export(text: str, out_path: str | os.PathLike, force: bool = False) -> Path:
    """Write exported source ``text`` atomically; an existing different file is kept unless ``force``."""
    out = Path(out_path)
    if out.is_dir():
        raise IsADirectoryError(f"out: {out} is a directory; give a file name such as controller.h")
    if out.exists():
        if out.read_text(encoding="utf-8") == text:
            return out
        if not force:
            raise FileExistsError(
                f"out: {out} already exists with different content; pass --overwrite (Python: force=True) to replace it"
            )
    write_text_atomic(out, text, mode=0o644)
    return out


def export_partition_c(doc: dict, name_prefix: str = "tshc") -> str:
    """One C99 header: every member under ``<prefix>_m<i>`` and the dispatcher ``<prefix>_plan`` /
    ``<prefix>_reset`` / ``<prefix>_step`` (bit-compatible with :class:`PartitionedController`); a start-pose
    partition (``dispatch.rule = nearest_start``) also gets ``<prefix>_dispatch_start``, the member that owns the
    training start pose nearest to a start pose (:meth:`PartitionedController.dispatch_start`)."""
    from tshc.files.controller_file import problem_from_dict
    from tshc.online.controller import HEADING_WEIGHT, check_partition

    check_partition(doc)
    p, P = name_prefix, name_prefix.upper()
    parts = [export_c(d, name_prefix=f"{p}_m{m}") for m, d in enumerate(doc["members"])]
    rows = []
    for m, d in enumerate(doc["members"]):
        problem_from_dict(d)
        for g in d["goal_tuples"]:
            rows.append((m, g["intended"], g["reached"]))
    n = len(rows)
    hw = float(doc["dispatch"].get("heading_weight", HEADING_WEIGHT))
    member_tab = ", ".join(str(r[0]) for r in rows) or "0"
    intended = (
        ",\n    ".join("{" + ", ".join(c_double(float(v)) for v in r[1][:4]) + "}" for r in rows) or "{0, 0, 0, 0}"
    )
    reached = (
        ",\n    ".join("{" + ", ".join(c_double(float(v)) for v in r[2][:4]) + "}" for r in rows) or "{0, 0, 0, 0}"
    )
    k = len(doc["members"])
    mem_fields = "\n".join(f"    {p}_m{m}_memory m{m};" for m in range(k))
    reset_cases = "\n".join(f"    case {m}: {p}_m{m}_reset(&mem->m{m}, start, mirror); break;" for m in range(k))
    step_cases = "\n".join(f"    case {m}: {p}_m{m}_step(&mem->m{m}, z, goal, a); break;" for m in range(k))
    dispatch = f"""
/* ---- partitioned controller: {k} members, dispatch by the nearest reached goal (tshc-partition/1) ---- */
#define {P}_N_MEMBERS {k}
#define {P}_N_GOALS {n}
#define {P}_HEADING_WEIGHT {c_double(hw)}
static const int {p}__goal_member[{max(n, 1)}] = {{{member_tab}}};
static const double {p}__goal_intended[{max(n, 1)}][4] = {{
    {intended}
}};
static const double {p}__goal_reached[{max(n, 1)}][4] = {{
    {reached}
}};
static inline double {p}__pwrap(double a)
{{
    double w = remainder(a, {c_double(2.0 * math.pi)});
    return w > {c_double(-math.pi)} ? w : w + {c_double(2.0 * math.pi)};
}}
typedef struct {{
    int member;
{mem_fields}
}} {p}_memory;
/* goal: the intended goal to feed {p}_step (real frame); *mirror as in a single controller's plan.
   Returns the member index, or -1 when no member has a goal tuple. */
static inline int {p}_plan(const double setpoint[4], double heading_weight, double goal[4], int *mirror)
{{
    double zz[4];
    int k, best = -1;
    double best_cost = INFINITY;
    *mirror = {p}__pwrap(setpoint[2]) < 0.0;
    zz[0] = setpoint[0];
    zz[1] = *mirror ? -setpoint[1] : setpoint[1];
    zz[2] = *mirror ? -setpoint[2] : setpoint[2];
    zz[3] = setpoint[3];
    for (k = 0; k < {P}_N_GOALS; ++k) {{
        double c = hypot({p}__goal_reached[k][0] - zz[0], {p}__goal_reached[k][1] - zz[1])
                   + heading_weight * fabs({p}__pwrap({p}__goal_reached[k][2] - zz[2]));
        if (c < best_cost) {{
            best_cost = c;
            best = k;
        }}
    }}
    if (best < 0) return -1;
    goal[0] = {p}__goal_intended[best][0];
    goal[1] = *mirror ? -{p}__goal_intended[best][1] : {p}__goal_intended[best][1];
    goal[2] = *mirror ? -{p}__goal_intended[best][2] : {p}__goal_intended[best][2];
    goal[3] = {p}__goal_intended[best][3];
    return {p}__goal_member[best];
}}
static inline void {p}_reset({p}_memory *mem, int member, const double start[4], int mirror)
{{
    mem->member = member;
    switch (member) {{
{reset_cases}
    default: break;
    }}
}}
static inline void {p}_step({p}_memory *mem, const double z[4], const double goal[4], double a[2])
{{
    switch (mem->member) {{
{step_cases}
    default: a[0] = 0.0; a[1] = 0.0; break;
    }}
}}
"""
    if doc["dispatch"]["rule"] == "nearest_start":
        dispatch += _start_dispatch_code(p, P, doc)
    return "\n".join(parts) + dispatch


def _start_dispatch_code(p: str, P: str, doc: dict) -> str:
    """``<prefix>_dispatch_start`` of a start-pose partition and its tables (every owned start pose, its member
    and its task's goal)."""
    rows = []
    for m, (own, d) in enumerate(zip(doc["dispatch"]["starts"], doc["members"], strict=True)):
        for pose, t in zip(own, d["tasks"], strict=True):
            rows.append((m, pose, t["goal"]))
    n = len(rows)

    def tab(vals: list) -> str:
        return ",\n    ".join("{" + ", ".join(c_double(float(v)) for v in r) + "}" for r in vals)

    members = ", ".join(str(r[0]) for r in rows)
    return f"""
/* ---- start-pose dispatch (dispatch.rule nearest_start): {n} training start poses ---- */
#define {P}_N_STARTS {n}
static const int {p}__start_member[{n}] = {{{members}}};
static const double {p}__start_pose[{n}][3] = {{
    {tab([r[1] for r in rows])}
}};
static const double {p}__start_goal[{n}][4] = {{
    {tab([[*r[2][:4]] for r in rows])}
}};
/* The member to drive from start pose start = (x m, y m, psi rad, v m/s): the one that owns the training start
   pose nearest to it by the distance sqrt(dx^2 + dy^2 + (heading_weight * wrap(dpsi))^2), with the heading
   difference wrapped into (-pi, pi] and heading_weight in metres per radian ({P}_HEADING_WEIGHT: the file's);
   ties to the first member, then its first pose (tshc.online.controller.PartitionedController.dispatch_start, bit for
   bit).
   goal (if not NULL) receives the goal of that pose's task, to feed {p}_step; no mirroring: call
   {p}_reset(&mem, member, start, 0). */
static inline int {p}_dispatch_start(const double start[4], double heading_weight, double goal[4])
{{
    int k, best = -1;
    double best_d2 = INFINITY;
    for (k = 0; k < {P}_N_STARTS; ++k) {{
        double dx = start[0] - {p}__start_pose[k][0];
        double dy = start[1] - {p}__start_pose[k][1];
        double h = heading_weight * {p}__pwrap(start[2] - {p}__start_pose[k][2]);
        double d2 = dx * dx + dy * dy + h * h;
        if (d2 < best_d2) {{
            best_d2 = d2;
            best = k;
        }}
    }}
    if (best < 0) return -1;
    if (goal) {{
        for (k = 0; k < 4; ++k) goal[k] = {p}__start_goal[best][k];
    }}
    return {p}__start_member[best];
}}
"""
