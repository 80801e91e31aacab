"""Export a controller file (semantics §8) as one dependency-free C99 header (``tshc export --format c``).

The header holds the weights as ``static const double`` arrays (``%.17g``, so every weight round-trips bit for bit),
the tanh MLP (or LSTM / GRU) ``<prefix>_act`` with the float interface ``void tshc_act(const float s[], float u[])``
and its double twin ``<prefix>_act_d``, and the plant part translated from the plant's own functions and
declarations by :mod:`tshc.export.c_plant`, the same for a built-in and a user plant: the feature vector, the
windows of semantics §2 steps 3-4 (absolute limits, window hooks, rate limits, affine scaling), ``<prefix>_step``
with the actuator memory, ``done`` and the hold values of :meth:`tshc.online.controller.Controller.act`, and
``<prefix>_plan``, the goal-tuple lookup (with control mirroring where the plant declares a symmetry) of
:meth:`tshc.online.controller.Controller.plan`. A partitioned file gets every member and a dispatcher
(:func:`export_partition_c`). Only ``<math.h>`` is included; link with ``-lm``. Everything is computed in double,
or with ``precision="float32"`` in float (no double anywhere: for a single-precision FPU such as the Cortex-M4F's)."""

from __future__ import annotations

import math
import os
import re
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from tshc.export.c_plant import (
    DOUBLE,
    FLOAT,
    CReal,
    CTranslationError,
    c_array,
    c_matrix,
    can_plan,
    check_prefix,
    plant_code,
    status_defines,
)
from tshc.export.c_plant import c_double as c_double  # re-exported: the literal writer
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
#: Precisions of the C header: every number a double, or every number a float.
C_PRECISIONS = ("float64", "float32")
#: Network kinds the C exporter can write (every plant whose functions translate, tshc.export.c_plant).
EXPORT_NETWORK_KINDS = ("mlp", "lstm", "gru")


def _check_doc(doc: dict, name_prefix: str):
    """Validate the document for export; returns ``(problem, theta)``."""
    check_prefix(name_prefix)
    doc = check_format(doc)
    net = doc.get("network")
    kind = net.get("kind") if isinstance(net, dict) else None
    if kind not in EXPORT_NETWORK_KINDS:
        raise ValueError(
            f"network.kind: {kind!r} cannot be exported to C (supported: {', '.join(EXPORT_NETWORK_KINDS)})"
        )
    problem, theta = problem_from_dict(doc)
    if not isinstance(problem.network, (MLP, RecurrentNet)):
        raise ValueError(f"network.kind: {kind!r} did not build an MLP, LSTM or GRU controller")
    if getattr(problem.model, "gears", ()):
        raise ValueError("model.params.gears: a gear channel cannot be exported to C")
    try:  # the plant's functions translated to C
        plant_code("t", "T", problem, _plant_params(problem), list(doc.get("goal_tuples") or []))
    except CTranslationError as e:
        raise ValueError(f"model.name: plant {problem.plant.name!r} cannot be exported to C: {e}") from None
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


def _act_name(p: str, real: CReal) -> str:
    """The network function in the header's floating type: ``<prefix>_act_d`` (double), ``<prefix>_act`` (float)."""
    return f"{p}_act" if real.is_float else f"{p}_act_d"


def _network_code(p: str, P: str, net: MLP, theta: np.ndarray, real: CReal = DOUBLE) -> str:
    R, lit = real.name, real.lit
    params = net.unflatten(np.asarray(theta, dtype=np.float64))
    out = []
    for k, (W, b) in enumerate(params):
        o, i = W.shape
        out.append(f"/* layer {k}: {i} -> {o}, W[out][in] row-major, then b (semantics §5) */")
        out.append(f"static const {R} {p}__W{k}[{o}][{i}] = {c_matrix(W, real)};")
        out.append(f"static const {R} {p}__b{k}[{o}] = {c_array(b, real=real)};")
    width = max(net.layers[1:-1], default=1)
    body = [f"{P}_API void {_act_name(p, real)}(const {R} s[{P}_N_IN], {R} u[{P}_N_OUT])", "{"]
    body.append(f"    {R} h0[{width}], h1[{width}];")
    body.append(f"    {R} acc;")
    body.append("    int i, o;")
    body.append("    (void)h0;")
    body.append("    (void)h1;")
    n_layers = len(params)
    for k, (W, _) in enumerate(params):
        o, i = W.shape
        src = "s" if k == 0 else f"h{(k - 1) % 2}"
        dst = "u" if k == n_layers - 1 else f"h{k % 2}"
        body.append(f"    for (o = 0; o < {o}; ++o) {{")
        body.append(f"        acc = {lit(0.0)};")
        body.append(f"        for (i = 0; i < {i}; ++i) acc += {p}__W{k}[o][i] * {src}[i];")
        body.append(f"        {dst}[o] = {real.fn('tanh')}(acc + {p}__b{k}[o]);")
        body.append("    }")
    body.append("}")
    out.append("\n".join(body))
    if not real.is_float:
        out.append(_float_act(p, P))
    return "\n\n".join(out)


def _recurrent_code(p: str, P: str, net: RecurrentNet, theta: np.ndarray, real: CReal = DOUBLE) -> str:
    """The LSTM / GRU controller of ``tshc.problem.networks.RecurrentNet`` in C: weights, the state struct
    ``<prefix>_net_state`` with ``<prefix>_net_reset_state``, ``<prefix>_net_step_d`` (one time step; float:
    ``<prefix>_net_step_f``), and the stateful ``<prefix>_act`` (and double ``<prefix>_act_d``) on a static state
    reset by ``<prefix>_net_reset``."""
    R, lit, fn = real.name, real.lit, real.fn
    tanh = fn("tanh")
    step = _net_step_name(p, real)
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
        out.append(f"static const {R} {p}__W{k}[{GH}][{i}] = {c_matrix(layer['W'], real)};")
        out.append(f"static const {R} {p}__U{k}[{GH}][{H}] = {c_matrix(layer['U'], real)};")
        out.append(f"static const {R} {p}__b{k}[{GH}] = {c_array(layer['b'], real=real)};")
        if lstm:
            out.append(f"static const {R} {p}__p{k}[{3 * H}] = {c_array(layer['p'], real=real)};")
            fields.append(f"    {R} c{k}[{H}];")
        fields.append(f"    {R} h{k}[{H}];")
    Wo, bo = layers[-1]["W"], layers[-1]["b"]
    o, i = Wo.shape
    out.append(f"/* dense output layer: {i} -> {o}, tanh (semantics §5) */")
    out.append(f"static const {R} {p}__W{K}[{o}][{i}] = {c_matrix(Wo, real)};")
    out.append(f"static const {R} {p}__b{K}[{o}] = {c_array(bo, real=real)};")
    what = "c and h of every LSTM layer" if lstm else "h of every GRU layer"
    out.append(
        f"/* recurrent state ({what}); zero at every task start (Alg. 1 step 11) */\n"
        f"typedef struct {{\n" + "\n".join(fields) + f"\n}} {p}_net_state;"
    )
    one = lit(1.0)
    out.append(f"static inline {R} {p}__sigmoid({R} a) {{ return {one} / ({one} + {fn('exp')}(-a)); }}")
    reset = [f"{P}_API void {p}_net_reset_state({p}_net_state *st)", "{", "    int k;"]
    for k, H in enumerate(net.hidden):
        if lstm:
            reset.append(f"    for (k = 0; k < {H}; ++k) st->c{k}[k] = {lit(0.0)};")
        reset.append(f"    for (k = 0; k < {H}; ++k) st->h{k}[k] = {lit(0.0)};")
    reset.append("}")
    out.append("\n".join(reset))
    width = max(net.hidden)
    body = [f"{P}_API void {step}({p}_net_state *st, const {R} s[{P}_N_IN], {R} u[{P}_N_OUT])", "{"]
    body.append(f"    {R} a[{4 * width}], x[{width}], acc;")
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
                f"        {R} c = st->c{k}[k];",
                f"        {R} ig = {p}__sigmoid(a[k] + {p}__p{k}[k] * c);",
                f"        {R} fg = {p}__sigmoid(a[{H} + k] + {p}__p{k}[{H} + k] * c);",
                f"        {R} gg = {tanh}(a[{2 * H} + k]);",
                f"        {R} og;",
                "        c = fg * c + ig * gg;",
                f"        og = {p}__sigmoid(a[{3 * H} + k] + {p}__p{k}[{2 * H} + k] * c);",
                f"        st->c{k}[k] = c;",
                f"        st->h{k}[k] = og * {tanh}(c);",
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
                f"        {R} z = {p}__sigmoid(a[{H} + k]);",
                f"        st->h{k}[k] = z * st->h{k}[k] + ({one} - z) * {tanh}(a[{2 * H} + k]);",
                "    }",
            ]
        src, n_src = f"st->h{k}", H
    body += [
        f"    for (q = 0; q < {o}; ++q) {{",
        f"        acc = {p}__b{K}[q];",
        f"        for (i = 0; i < {n_src}; ++i) acc += {p}__W{K}[q][i] * {src}[i];",
        f"        u[q] = {tanh}(acc);",
        "    }",
        "}",
    ]
    out.append("\n".join(body))
    act = _act_name(p, real)
    out.append(
        f"""/* the state of {p}_act{"" if real.is_float else f" / {act}"} (one controller per program; {p}_step keeps
   its own in the memory) */
static {p}_net_state {p}__net;

{P}_API void {p}_net_reset(void) {{ {p}_net_reset_state(&{p}__net); }}

{P}_API void {act}(const {R} s[{P}_N_IN], {R} u[{P}_N_OUT]) {{ {step}(&{p}__net, s, u); }}"""
        + ("" if real.is_float else "\n\n" + _float_act(p, P))
    )
    return "\n\n".join(out)


def _net_step_name(p: str, real: CReal) -> str:
    return f"{p}_net_step_f" if real.is_float else f"{p}_net_step_d"


def _helpers(p: str, real: CReal = DOUBLE) -> str:
    R, lit = real.name, real.lit
    return f"""/* Python's max/min/clip, NaN behaviour included (tshc.problem.constraints) */
static inline {R} {p}__max({R} a, {R} b) {{ return b > a ? b : a; }}
static inline {R} {p}__min({R} a, {R} b) {{ return b < a ? b : a; }}
static inline {R} {p}__clip({R} a, {R} lo, {R} hi) {{ return {p}__min({p}__max(a, lo), hi); }}
/* affine map of a network output in [-1, 1] onto [lo, hi] (semantics §2 step 4) */
static inline {R} {p}__scale({R} u, {R} lo, {R} hi) {{ return lo + (u + {lit(1.0)}) * {lit(0.5)} * (hi - lo); }}"""


def _plant_params(problem) -> dict:
    return dict(problem.plant.record(problem.model, problem).__dict__)


def _header_comment(p: str, P: str, problem, n_tuples: int, real: CReal = DOUBLE) -> str:
    net, f, plant = problem.network, problem.features, problem.plant
    R = real.name
    ns, nc, nt = plant.n_state, plant.n_control, len(plant.tolerance_keys)
    scale = ", ".join(f"{s:.17g}" for s in f.scale)
    mirror = plant.mirror
    held = [c for c in plant.controls if c.hold is not None]
    lines = [
        f"{P} controller: generated by tshc {tshc_version()} (tshc export --format c"
        + (" --precision float32" if real.is_float else "")
        + ") from a tshc controller",
        "file. Self-contained C99; only <math.h> is used (link with -lm). Do not edit: re-export instead.",
        "",
        f"plant {plant.name} (source sha256 {plant.source_hash()[:16]}...), states {', '.join(plant.states)};",
        f"controls {', '.join(c.name for c in plant.controls)}; sampling time {P}_TS = {problem.model.ts:.17g} s "
        f"(call {p}_step once per {P}_TS)",
        f"features {f.name}, scale [{scale}] (semantics §4)",
        (
            f"network tanh MLP {list(net.layers)}, {net.n_params} parameters, every output in [-1, 1] (semantics §5)"
            if net.kind == "mlp"
            else f"network {net.kind} {list(net.layers)} (gates {', '.join(GATES[net.kind])}; docs/format.md) with a "
            f"tanh dense output, {net.n_params} parameters, every output in [-1, 1] (semantics §5)"
        ),
    ]
    if plant.extra_params:
        rec = plant.record(problem.model, problem)
        lines.append(", ".join(f"{k} {getattr(rec, k):.17g}" for k in plant.extra_params))
    lines += [
        "",
        f"All functions are declared {P}_API (default: static inline; #define {P}_API before including this",
        "header for other linkage, e.g. to build a shared library).",
        *(
            [
                f"Everything is computed in float ({p}_real): no double anywhere, float literals and the float",
                "functions of <math.h> (sinf, tanhf, ...). docs/benchmarks.md (float32 C controller) measures the",
                "closed loops of the Experiment 3 and 4 controllers exported so, against the plant in double.",
            ]
            if real.is_float
            else [f"Everything is computed in double ({p}_real)."]
        ),
        "",
        f"  void {p}_act(const float s[{P}_N_IN], float u[{P}_N_OUT]);"
        + ("" if real.is_float else f"  (and the double {p}_act_d)"),
        "      The network alone: feature vector s -> outputs u in [-1, 1]."
        + ("" if net.kind == "mlp" else f" Recurrent: one time step on a static state; {p}_net_reset() zeroes it."),
        f"  void {p}_features(const {R} z[{ns}], const {R} goal[{ns}], const {R} a_prev[{nc}], {R} s[{P}_N_IN]);",
        "      The plant's feature vector, translated from its Python definition (a_prev: the last raw outputs).",
        f"  int {p}_reset({p}_memory *m, const {R} start[{ns}], int mirror);",
        "      Start an episode at state start"
        + (
            f"; mirror != 0 serves it by control mirroring ({', '.join(mirror.states)} negated before the"
            if mirror
            else " (mirror is unused: the plant declares no symmetry)."
        ),
        *([f"      network, {', '.join(mirror.controls)} after it)."] if mirror else []),
        f"  int {p}_step({p}_memory *m, const {R} z[{ns}], const {R} goal[{ns}], {R} a[{nc}]);",
        "      One sampling step (tshc.Controller.act): measured state and goal (NULL: all zero) -> the controls",
        "      to apply, each inside its channel's window (absolute limits, window hook, rate limits); the memory",
        f"      advances. Returns {P}_OK.",
        f"      m.done latches after {P}_DONE_T_GOAL consecutive goal hits (until reset or a different goal)"
        + (";" if held else "."),
        *(
            [
                "      then the step holds "
                + ", ".join(f"{c.name} at {c.hold:g}" for c in held)
                + " and keeps the other controls, without running the network."
            ]
            if held
            else []
        ),
    ]
    if can_plan(plant):
        lines += [
            f"  int {p}_plan(const {R} setpoint[{ns}], const {R} weights[{nt}], {R} goal[{ns}], {p}_plan_info *info);",
            f"      The goal to feed {p}_step for an arbitrary setpoint ({n_tuples} goal tuple(s);",
            "      tshc.Controller.plan):",
            "      a tuple whose reached goal lies within its task's tolerances of the setpoint first, then the",
            f"      smallest sqrt(sum (w_i e_i)^2) over the errors ({', '.join(plant.tolerance_keys)}); weights NULL:"
            " 1 / tolerance.",
            "      Returns the mirror flag for "
            + f"{p}_reset"
            + (f" (1 when wrap({mirror.by}) < 0)" if mirror else " (always 0)")
            + f", or {P}_ERR_NO_GOAL_TUPLES (-1)",
            f"      without goal tuples, {P}_ERR_NOT_FINITE (-2) for a setpoint with a NaN or an infinity,",
            f"      {P}_ERR_WEIGHTS (-3) for a weight that is not a finite number >= 0; on an error goal is not",
            "      written and info->task is -1.",
        ]
    lines += [
        "",
        f"Status codes: {p}_reset and {p}_step return {P}_OK (0), or {P}_ERR_NOT_FINITE (-2) when start, the",
        "state or the goal holds a NaN or an infinity (tshc.Controller refuses such a state with a ValueError).",
        f"Then {p}_step writes the last applied controls to a and the memory does not advance; {p}_reset still",
        "resets the memory, with 0 as the last applied value of a channel whose state in start is not finite.",
        "A caller may ignore the status: every path writes defined outputs.",
    ]
    return "/*\n" + "\n".join((" * " + s).rstrip() for s in lines) + "\n */"


def c_real(precision: str) -> CReal:
    """The C floating type of a precision: ``float64`` -> double, ``float32`` -> float."""
    if precision not in C_PRECISIONS:
        raise ValueError(f"precision: {precision!r} is not one of {', '.join(C_PRECISIONS)}")
    return FLOAT if precision == "float32" else DOUBLE


def export_c(doc: dict, name_prefix: str = "tshc", precision: str = "float64") -> str:
    """One self-contained C99 header implementing the controller of ``doc`` (a controller document).

    ``name_prefix`` prefixes every C name (functions ``<prefix>_*``, macros ``<PREFIX>_*``), so several
    controllers can live in one program. The plant part is translated from the plant's own functions and
    declarations (:mod:`tshc.export.c_plant`). ``precision="float32"``: every number a float (weights and
    parameters rounded to the nearest float, the float functions of ``<math.h>``), no double anywhere; the
    functions take and return ``float`` arrays (``<prefix>_real``) and ``<prefix>_act_d`` is left out. Raises
    ValueError naming the field for a document that is invalid or cannot be exported (a network kind other than
    mlp/lstm/gru, a gear channel, a plant function outside the translatable subset).
    """
    real = c_real(precision)
    problem, theta = _check_doc(doc, name_prefix)
    p, P = name_prefix, name_prefix.upper()
    net = problem.network
    goal_tuples = list(doc.get("goal_tuples") or [])
    guard = f"{P}_CONTROLLER_H"
    defines = [
        f"#define {P}_N_IN {net.n_in}",
        f"#define {P}_N_OUT {net.n_out}",
        f"#define {P}_N_STATE {problem.plant.n_state}",
        f"#define {P}_TS ({real.lit(problem.model.ts)})",
    ]
    plant_defines, memory, model_code = plant_code(p, P, problem, _plant_params(problem), goal_tuples, real)
    defines += plant_defines
    recurrent = isinstance(net, RecurrentNet)
    if recurrent:  # the memory carries the network state; reset zeroes it and step advances it
        net_code = _recurrent_code(p, P, net, theta, real)
        memory = memory.replace(f"}} {p}_memory;", f"    {p}_net_state net;\n}} {p}_memory;")
        call = f"    {_act_name(p, real)}(s, u);\n"
        assert model_code.count(call) == 1
        model_code = model_code.replace(call, f"    {_net_step_name(p, real)}(&m->net, s, u);\n")
        anchor = "    m->has_goal = 0;\n"
        assert model_code.count(anchor) == 1
        model_code = model_code.replace(anchor, anchor + f"    {p}_net_reset_state(&m->net);\n")
    else:
        net_code = _network_code(p, P, net, theta, real)
    parts = [
        _header_comment(p, P, problem, len(goal_tuples), real),
        f"#ifndef {guard}\n#define {guard}\n\n#include <math.h>",
        f"#ifndef {P}_API\n#define {P}_API static inline\n#endif",
        "\n".join(defines),
        f"/* the floating type of every number of this controller */\ntypedef {real.name} {p}_real;",
        *([net_code, memory] if recurrent else [memory]),
        _helpers(p, real),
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
    compile_check: bool = True,
    precision: str = "float64",
) -> Path:
    """Read a controller file, export it in ``fmt`` and write ``out_path`` atomically (temp file + os.replace).

    With ``compile_check`` the header is compiled first (:func:`compile_error`, where a C compiler runs here): a
    header that does not compile raises ValueError naming the compiler's error and the plant function, and
    nothing is written. ``precision``: as for :func:`export_c` (``float32`` is also compiled with
    ``-Wdouble-promotion -Werror=double-promotion``: no arithmetic in double).

    An existing ``out_path`` with different content is never replaced unless ``force``; one with identical
    content is left as it is. Raises ValueError for an unknown format or an invalid/unexportable controller
    file (the message names the field), :class:`tshc.files.controller_file.IntegrityError` (a ValueError) for a file
    that does not match its recorded hashes unless ``check_hash`` is false, FileExistsError for a refused
    overwrite.
    """
    if fmt not in EXPORT_FORMATS:
        raise ValueError(f"format: {fmt!r} is not supported (allowed: {', '.join(EXPORT_FORMATS)})")
    c_real(precision)
    import json

    from tshc.online.partitions import is_partition

    with open(controller_path, encoding="utf-8") as f:
        try:
            raw = json.load(f)
        except json.JSONDecodeError as e:
            raise ValueError(f"document: not valid JSON ({e})") from None
    if is_partition(raw):  # a partitioned controller: every member and the dispatcher
        if check_hash:
            for m, d in enumerate(raw.get("members") or []):
                require_integrity(d, f"{controller_path}: members[{m}]")
        text = export_partition_c(raw, name_prefix=name_prefix, precision=precision)
    else:
        doc = read_controller(controller_path, check_hash=check_hash)
        text = export_c(doc, name_prefix=name_prefix, precision=precision)
    if compile_check:
        flags = (
            ("-std=c99", "-Wdouble-promotion", "-Werror=double-promotion") if precision == "float32" else ("-std=c99",)
        )
        error = compile_error(text, flags)
        if error is not None:
            raise ValueError(f"model: {error}; nothing was written")
    return write_export(text, out_path, force)


def c_compiler() -> list[str] | None:
    """The C compiler command: ``$CC`` (split like a shell), else ``cc``, ``gcc`` or ``clang`` on the PATH."""
    import shlex
    import shutil

    cc = os.environ.get("CC")
    if cc:
        return shlex.split(cc)
    for name in ("cc", "gcc", "clang"):
        found = shutil.which(name)
        if found:
            return [found]
    return None


def compile_error(text: str, flags: Sequence[str] = ("-std=c99",)) -> str | None:
    """Compile a header (``-fsyntax-only`` and ``flags``) with :func:`c_compiler`: ``None`` when it compiles or
    when no compiler runs here, else the compiler's first error with the plant function the header line was
    translated from."""
    import subprocess
    import tempfile

    cc = c_compiler()
    if cc is None:
        return None
    with tempfile.TemporaryDirectory(prefix="tshc-cc-") as d:
        Path(d, "controller.h").write_text(text, encoding="utf-8")
        Path(d, "check.c").write_text('#include "controller.h"\nint main(void) { return 0; }\n', encoding="utf-8")
        try:
            res = subprocess.run(
                [*cc, *flags, "-fsyntax-only", "check.c"], cwd=d, capture_output=True, text=True, timeout=120
            )
        except (OSError, subprocess.SubprocessError):
            return None
    if res.returncode == 0:
        return None
    errors = [ln for ln in res.stderr.splitlines() if "error" in ln] or res.stderr.splitlines() or ["(no message)"]
    first = errors[0]
    m = re.search(r"controller\.h:(\d+)", first)
    origin = ""
    if m:  # the nearest comment above the line that names a plant file:line
        above = text.splitlines()[: int(m.group(1))]
        for ln in reversed(above):
            o = re.search(r"\(([^()\s]+\.py:\d+)\)", ln)
            if o:
                origin = f" in the C translated from {o.group(1)}"
                break
    return (
        f"the generated header does not compile with {' '.join(cc)}{origin} ({first.strip()}); the plant uses a "
        "construct the C translator writes wrongly: simplify that function"
    )


def write_export(text: str | bytes, out_path: str | os.PathLike, force: bool = False) -> Path:
    """Write an export (source ``text``, or ``bytes`` such as an ONNX model) atomically; an existing different
    file is kept unless ``force``."""
    out = Path(out_path)
    if out.is_dir():
        raise IsADirectoryError(f"out: {out} is a directory; give a file name such as controller.h")
    if out.exists():
        if out.read_bytes() == (text if isinstance(text, bytes) else text.encode("utf-8")):
            return out
        if not force:
            raise FileExistsError(
                f"out: {out} already exists with different content; pass --overwrite (Python: force=True) to replace it"
            )
    write_text_atomic(out, text, mode=0o644)
    return out


def export_partition_c(doc: dict, name_prefix: str = "tshc", precision: str = "float64") -> str:
    """One C99 header: every member under ``<prefix>_m<i>`` and the dispatcher ``<prefix>_plan`` /
    ``<prefix>_reset`` / ``<prefix>_step`` (bit-compatible with :class:`PartitionedController`); a start-pose
    partition (``dispatch.rule = nearest_start``) also gets ``<prefix>_dispatch_start``, the member that owns the
    training start pose nearest to a start pose (:meth:`PartitionedController.dispatch_start`). ``precision``:
    as for :func:`export_c`, members and dispatcher alike."""
    from tshc.files.controller_file import problem_from_dict
    from tshc.online import HEADING_WEIGHT, check_partition

    real = c_real(precision)
    R, L, F = real.name, real.lit, real.fn
    check_partition(doc)
    p, P = name_prefix, name_prefix.upper()
    parts = [export_c(d, name_prefix=f"{p}_m{m}", precision=precision) for m, d in enumerate(doc["members"])]
    plant = problem_from_dict(doc["members"][0])[0].plant
    if plant.pose_states is None:
        raise ValueError(
            f"members: plant {plant.name!r} declares no pose_states (x, y, heading); the partition dispatcher "
            "measures reached goals by pose"
        )
    ns, nc = plant.n_state, plant.n_control
    ix, iy, ih = (plant.states.index(s) for s in plant.pose_states)
    rows = []
    for m, d in enumerate(doc["members"]):
        problem_from_dict(d)
        for g in d["goal_tuples"]:
            rows.append((m, g["intended"], g["reached"]))
    n = len(rows)
    hw = float(doc["dispatch"].get("heading_weight", HEADING_WEIGHT))
    member_tab = ", ".join(str(r[0]) for r in rows) or "0"
    zeros = [[0.0] * ns]
    intended = c_matrix([r[1] for r in rows] or zeros, real)
    reached = c_matrix([r[2] for r in rows] or zeros, real)
    k = len(doc["members"])
    mem_fields = "\n".join(f"    {p}_m{m}_memory m{m};" for m in range(k))
    reset_cases = "\n".join(f"    case {m}: return {p}_m{m}_reset(&mem->m{m}, start, mirror);" for m in range(k))
    step_cases = "\n".join(f"    case {m}: return {p}_m{m}_step(&mem->m{m}, z, goal, a);" for m in range(k))
    mirror = plant.mirror
    if mirror is not None:  # setpoints with a wrapped mirror.by below 0 are served mirrored (Plant.mirror)
        neg = {plant.states.index(s) for s in mirror.states}
        flag = f"*mirror = {p}__pwrap(setpoint[{plant.states.index(mirror.by)}]) < {L(0.0)};"
    else:
        neg, flag = set(), "*mirror = 0;"
    zz = "\n".join(
        f"    zz[{i}] = *mirror ? -setpoint[{i}] : setpoint[{i}];" if i in neg else f"    zz[{i}] = setpoint[{i}];"
        for i in range(ns)
    )
    goal = "\n".join(
        f"    goal[{i}] = *mirror ? -{p}__goal_intended[best][{i}] : {p}__goal_intended[best][{i}];"
        if i in neg
        else f"    goal[{i}] = {p}__goal_intended[best][{i}];"
        for i in range(ns)
    )
    dispatch = f"""
/* ---- partitioned controller: {k} members, dispatch by the nearest reached goal (tshc-partition/1) ---- */
#define {P}_N_MEMBERS {k}
#define {P}_N_GOALS {n}
#define {P}_HEADING_WEIGHT {L(hw)}
{chr(10).join(status_defines(P))}
#define {P}_ERR_MEMBER (-4) /* reset, step: no member of that index */
static const int {p}__goal_member[{max(n, 1)}] = {{{member_tab}}};
static const {R} {p}__goal_intended[{max(n, 1)}][{ns}] = {intended};
static const {R} {p}__goal_reached[{max(n, 1)}][{ns}] = {reached};
static inline {R} {p}__pwrap({R} a)
{{
    {R} w = {F("remainder")}(a, {L(2.0 * math.pi)});
    return w > {L(-math.pi)} ? w : w + {L(2.0 * math.pi)};
}}
typedef struct {{
    int member;
{mem_fields}
}} {p}_memory;
/* goal: the intended goal to feed {p}_step (real frame); *mirror as in a single controller's plan. The distance
   of a reached goal from the setpoint: hypot over ({", ".join(plant.pose_states[:2])}) + heading_weight * |wrapped
   {plant.pose_states[2]} difference| (the plant's pose_states). Returns the member index, or {P}_ERR_NO_GOAL_TUPLES
   (-1) when no member has a goal tuple, {P}_ERR_NOT_FINITE (-2) for a setpoint with a NaN or an infinity,
   {P}_ERR_WEIGHTS (-3) for a heading_weight that is not a finite number >= 0; on an error goal and *mirror are not
   written. */
static inline int {p}_plan(const {R} setpoint[{ns}], {R} heading_weight, {R} goal[{ns}], int *mirror)
{{
    {R} zz[{ns}];
    int k, best = -1;
    {R} best_cost = {real.huge};
    for (k = 0; k < {ns}; ++k)
        if (!isfinite(setpoint[k])) return {P}_ERR_NOT_FINITE;
    if (!(isfinite(heading_weight) && heading_weight >= {L(0.0)})) return {P}_ERR_WEIGHTS;
    {flag}
{zz}
    for (k = 0; k < {P}_N_GOALS; ++k) {{
        {R} c = {F("hypot")}({p}__goal_reached[k][{ix}] - zz[{ix}], {p}__goal_reached[k][{iy}] - zz[{iy}])
                   + heading_weight * {F("fabs")}({p}__pwrap({p}__goal_reached[k][{ih}] - zz[{ih}]));
        if (c < best_cost) {{
            best_cost = c;
            best = k;
        }}
    }}
    if (best < 0) return {P}_ERR_NO_GOAL_TUPLES;
{goal}
    return {p}__goal_member[best];
}}
/* reset and step return the member's status ({P}_OK, {P}_ERR_NOT_FINITE), {P}_ERR_MEMBER for no such member
   (step then writes zeros) */
static inline int {p}_reset({p}_memory *mem, int member, const {R} start[{ns}], int mirror)
{{
    mem->member = member;
    switch (member) {{
{reset_cases}
    default: return {P}_ERR_MEMBER;
    }}
}}
static inline int {p}_step({p}_memory *mem, const {R} z[{ns}], const {R} goal[{ns}], {R} a[{nc}])
{{
    int k;
    switch (mem->member) {{
{step_cases}
    default:
        for (k = 0; k < {nc}; ++k) a[k] = {L(0.0)};
        return {P}_ERR_MEMBER;
    }}
}}
"""
    if doc["dispatch"]["rule"] == "nearest_start":
        dispatch += _start_dispatch_code(p, P, doc, plant, real)
    return "\n".join(parts) + dispatch


def _start_dispatch_code(p: str, P: str, doc: dict, plant, real: CReal = DOUBLE) -> str:
    """``<prefix>_dispatch_start`` of a start-pose partition and its tables (every owned start pose, its member
    and its task's goal); a pose is the plant's ``pose_states``."""
    R, L = real.name, real.lit
    ns = plant.n_state
    ix, iy, ih = (plant.states.index(s) for s in plant.pose_states)
    x, y, h = plant.pose_states
    rows = []
    for m, (own, d) in enumerate(zip(doc["dispatch"]["starts"], doc["members"], strict=True)):
        for pose, t in zip(own, d["tasks"], strict=True):
            rows.append((m, pose, t["goal"]))
    n = len(rows)

    def tab(vals: list) -> str:
        return ",\n    ".join("{" + ", ".join(L(float(v)) for v in r) + "}" for r in vals)

    members = ", ".join(str(r[0]) for r in rows)
    return f"""
/* ---- start-pose dispatch (dispatch.rule nearest_start): {n} training start poses ---- */
#define {P}_N_STARTS {n}
static const int {p}__start_member[{n}] = {{{members}}};
static const {R} {p}__start_pose[{n}][3] = {{
    {tab([r[1] for r in rows])}
}};
static const {R} {p}__start_goal[{n}][{ns}] = {{
    {tab([r[2] for r in rows])}
}};
/* The member to drive from start state start: the one that owns the training start pose ({x}, {y}, {h})
   nearest to it by the distance sqrt(dx^2 + dy^2 + (heading_weight * wrap(dpsi))^2), with the heading
   difference wrapped into (-pi, pi] and heading_weight in metres per radian ({P}_HEADING_WEIGHT: the file's);
   ties to the first member, then its first pose (tshc.online.PartitionedController.dispatch_start, bit for
   bit).
   goal (if not NULL) receives the goal of that pose's task, to feed {p}_step; no mirroring: call
   {p}_reset(&mem, member, start, 0). Returns {P}_ERR_NOT_FINITE (-2) for a start with a NaN or an infinity,
   {P}_ERR_WEIGHTS (-3) for a heading_weight that is not a finite number >= 0 (goal not written). */
static inline int {p}_dispatch_start(const {R} start[{ns}], {R} heading_weight, {R} goal[{ns}])
{{
    int k, best = -1;
    {R} best_d2 = {real.huge};
    for (k = 0; k < {ns}; ++k)
        if (!isfinite(start[k])) return {P}_ERR_NOT_FINITE;
    if (!(isfinite(heading_weight) && heading_weight >= {L(0.0)})) return {P}_ERR_WEIGHTS;
    for (k = 0; k < {P}_N_STARTS; ++k) {{
        {R} dx = start[{ix}] - {p}__start_pose[k][0];
        {R} dy = start[{iy}] - {p}__start_pose[k][1];
        {R} h = heading_weight * {p}__pwrap(start[{ih}] - {p}__start_pose[k][2]);
        {R} d2 = dx * dx + dy * dy + h * h;
        if (d2 < best_d2) {{
            best_d2 = d2;
            best = k;
        }}
    }}
    if (best < 0) return -1;
    if (goal) {{
        for (k = 0; k < {ns}; ++k) goal[k] = {p}__start_goal[best][k];
    }}
    return {p}__start_member[best];
}}
"""
