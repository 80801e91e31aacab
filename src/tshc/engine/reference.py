"""Plain-Python rollout of one controller on one task: the plant's own functions called with libm, step by step
(slow, readable, for tests and the online controller). Any plant works; no numba, no numpy in the loop."""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from tshc.plants import wrap
from tshc.problem import Problem
from tshc.problem.constraints import clip, rate_window, scale_output


def plant_context(problem: Problem) -> dict[str, Any]:
    """What a step needs besides the state: the plant, its parameter record ``p``, ``ts``, the feature function
    and scale, the gear channel."""
    plant = problem.plant
    feat = plant.features[problem.features.name]
    gears = tuple(getattr(problem.model, "gears", ()) or ())
    gear_ch = next((k for k, c in enumerate(plant.controls) if c.gears), None) if gears else None
    assert problem.features.scale is not None  # resolved by Problem
    return {
        "plant": plant,
        "p": plant.record(problem.model, problem),
        "params": problem.model,
        "ts": float(problem.model.ts),
        "feat": feat,
        "scale": tuple(problem.features.scale),
        "gears": gears,
        "gear_ch": gear_ch,
        "angles": set(plant.angle_index()),
    }


def features(ctx: dict, z, goal, a_prev) -> np.ndarray:
    """The network input: the plant's feature vector, its first ``n_scale`` entries divided by the scale."""
    f = ctx["feat"].fn(tuple(z), tuple(goal), tuple(a_prev), ctx["p"])
    n_sc = ctx["feat"].n_scaled
    return np.array([f[i] / ctx["scale"][i] if i < n_sc else f[i] for i in range(len(f))], dtype=np.float64)


def gear_of(ctx: dict, u) -> int:
    """argmax of the gear outputs (after the channels' outputs), the lowest index on ties."""
    nc = ctx["plant"].n_control
    g, best = 0, u[nc]
    for q in range(1, len(ctx["gears"])):
        if u[nc + q] > best:
            g, best = q, u[nc + q]
    return g


def windows(ctx: dict, z, goal, u_prev, u_raw=None) -> list[tuple[float, float]]:
    """Each channel's window at this step (docs/semantics.md): absolute limits, window hook, gear range, rate
    limits with the empty-window rule. ``u_prev``: the previously applied controls (0 at the start)."""
    plant, p, prm, ts = ctx["plant"], ctx["p"], ctx["params"], ctx["ts"]
    out = []
    for k, c in enumerate(plant.controls):
        lo_abs, hi_abs = float(getattr(prm, c.lo)), float(getattr(prm, c.hi))
        lo_a, hi_a = lo_abs, hi_abs
        if c.window is not None:
            wl, wh = c.window(tuple(z), tuple(goal), p)
            lo_a, hi_a = max(wl, lo_abs), min(wh, hi_abs)
        if k == ctx["gear_ch"] and u_raw is not None:
            g_lo, g_hi = ctx["gears"][gear_of(ctx, u_raw)]
            lo_g, hi_g = max(lo_a, g_lo), min(hi_a, g_hi)
            lo_a, hi_a = (g_lo, g_hi) if lo_g > hi_g else (lo_g, hi_g)
        if c.rate_limited:
            prev = z[plant.states.index(c.prev_state)] if c.prev_state is not None else u_prev[k]
            lo, hi = rate_window(prev, lo_a, hi_a, float(getattr(prm, c.rate_lo)), float(getattr(prm, c.rate_hi)), ts)
        else:
            lo, hi = lo_a, hi_a
        out.append((lo, hi))
    return out


def apply(ctx: dict, z, goal, u_prev, u_raw) -> tuple[float, ...]:
    """The applied controls: each network output clipped to [-1, 1] and mapped onto its channel's window."""
    w = windows(ctx, z, goal, u_prev, u_raw)
    return tuple(scale_output(clip(float(u_raw[k]), -1.0, 1.0), lo, hi) for k, (lo, hi) in enumerate(w))


def obstacle_context(problem: Problem, task_index: int) -> tuple | None:
    """The arrays :func:`tshc.problem.geometry.sweep_hits` reads for one task (``None`` without obstacles)."""
    task = problem.tasks[task_index]
    if not task.obstacles:
        return None
    from tshc.problem import geometry

    ov, on, oc, npo = geometry.pack_obstacles([task.obstacles])
    pose = problem.plant.pose_states
    assert pose is not None  # tasks with obstacles are refused for a plant without a footprint
    ix, iy, ip = (problem.plant.states.index(s) for s in pose)
    return (ix, iy, ip), (ov, on, oc, npo, geometry.body_array(problem.model), np.zeros((4, 2)))


def hits_obstacle(obst: tuple | None, z, zn) -> bool:
    """semantics §10: the footprint touches an obstacle on the step from ``z`` to ``zn``."""
    if obst is None:
        return False
    from tshc.problem.geometry import sweep_hits

    (ix, iy, ip), (ov, on, oc, npo, body, corners) = obst
    return bool(sweep_hits(z[ix], z[iy], z[ip], zn[ix], zn[iy], zn[ip], 0, ov, on, oc, npo, body, corners))


def crashed(ctx: dict, zn, workspace, obst: tuple | None = None, z=None) -> bool:
    """Non-finite state, leaving the task's workspace, touching an obstacle (semantics §10), or the plant's crash
    hook."""
    plant = ctx["plant"]
    if not all(math.isfinite(v) for v in zn):
        return True
    if workspace is not None and plant.workspace_states is not None:
        ix, iy = (plant.states.index(s) for s in plant.workspace_states)
        x0, x1, y0, y1 = workspace
        if not (x0 <= zn[ix] <= x1 and y0 <= zn[iy] <= y1):
            return True
    if obst is not None and hits_obstacle(obst, z, zn):
        return True
    return bool(plant.crash(tuple(zn), ctx["p"])) if plant.crash is not None else False


def goal_flag(ctx: dict, zn, goal, tolerance: dict) -> bool:
    """The plant's goal test (eq. 1), or every state within its tolerance (angles wrapped)."""
    plant = ctx["plant"]
    tol = tuple(float(tolerance[k]) for k in plant.tolerance_keys)
    if plant.goal is not None:
        return bool(plant.goal(tuple(zn), tuple(goal), tol, ctx["p"]))
    for i in range(plant.n_state):
        e = zn[i] - goal[i]
        if i in ctx["angles"]:
            e = wrap(e)
        if not abs(e) <= tol[i]:
            return False
    return True


def rich_reward(ctx: dict, zn, goal, weights) -> float:
    """Eq. (rt_rich) to the goal state, angles wrapped."""
    acc = 0.0
    for i in range(len(zn)):
        e = zn[i] - goal[i]
        if i in ctx["angles"]:
            e = wrap(e)
        acc += weights[i] * (e * e)
    return -acc


# ------------------------------------------------------------------------------------- perturbed instances
_M64 = (1 << 64) - 1


def _mix64(key: int, c: int) -> int:
    """splitmix64 of counter ``c`` in stream ``key`` (the robust kernel's ``nz_mix``)."""
    z = (key + (c + 1) * 0x9E3779B97F4A7C15) & _M64
    z = ((z ^ (z >> 30)) * 0xBF58476D1CE4E5B9) & _M64
    z = ((z ^ (z >> 27)) * 0x94D049BB133111EB) & _M64
    return z ^ (z >> 31)


def _unit(key: int, c: int) -> float:
    return (float(_mix64(key, c) >> 11) + 0.5) * (1.0 / 9007199254740992.0)


def noise_draw(key: int, t: int, i: int, n: int, dist: str) -> float:
    """Measurement noise of state ``i`` (of ``n``) at step ``t`` in stream ``key``: a standard normal draw
    (Box-Muller, libm) or U(-1, 1); a pure function of its arguments, the same as the robust kernel's."""
    c = 2 * (t * n + i)
    u1, u2 = _unit(key, c), _unit(key, c + 1)
    if dist == "normal":
        return math.sqrt(-2.0 * math.log(u1)) * math.cos(2.0 * math.pi * u2)
    return 2.0 * u1 - 1.0


def measured(pert, plant, z, t: int) -> tuple[float, ...]:
    """What the controller sees at step ``t``: the state plus the perturbation's measurement noise."""
    if pert is None or not pert.noise:
        return tuple(z)
    ns = plant.n_state
    out = []
    for i, name in enumerate(plant.states):
        sig = pert.noise.get(name, 0.0)
        out.append(z[i] + sig * noise_draw(pert.noise_seed, t, i, ns, pert.noise_dist) if sig != 0.0 else z[i])
    return tuple(out)


def reference_rollout(problem: Problem, theta: np.ndarray, task_index: int, record: bool = False) -> dict:
    """:func:`rollout`, with an arithmetic error of the plant's Python functions (a division by zero, an overflow:
    where the kernel computes an infinity or NaN, Python raises) as a ValueError naming the task and the plant's
    file and line."""
    try:
        return rollout(problem, theta, task_index, record)
    except ArithmeticError as e:
        import traceback

        plant = problem.plant
        frames = [f for f in traceback.extract_tb(e.__traceback__) if f.filename == plant.source]
        at = f" ({frames[-1].filename}:{frames[-1].lineno})" if frames else ""
        raise ValueError(
            f"plant {plant.name!r}{at}: raises {type(e).__name__} ({e}) on tasks[{task_index}] in the plain-Python "
            "reference, where the kernel computes an infinity or NaN; re-simulate on the numba kernel (--backend "
            "numba)"
        ) from None


def rollout(problem: Problem, theta: np.ndarray, task_index: int, record: bool = False) -> dict:
    """Simulate task ``task_index`` with parameters ``theta``; returns solved, steps, P, J, final state.

    With ``record`` the dict also holds ``states`` [steps+1, n_state] and ``controls`` [steps, n_control] (the
    applied controls) and, for a task with a perturbation, ``commands`` [steps, n_control] (what the controller
    sent; the plant applies each ``delay`` steps later). A plant without a path hook has P = 0.

    A task's :class:`tshc.problem.tasks.Perturbation` (tshc.engine.codegen.ROBUST_DOC): the plant side (step, path,
    crash, the channels' limits) uses the perturbed record, the controller side (features, window hooks, goal
    test) the nominal one and the measured state.
    """
    task = problem.tasks[task_index]
    ctx = plant_context(problem)
    plant = ctx["plant"]
    net = problem.network
    nc = plant.n_control
    pert = task.perturbation
    ctx_q = ctx_w = ctx  # plant side; windows (limits of the plant side, hooks of the controller side)
    delay = 0
    if pert is not None:
        model_q = pert.model(problem.model)
        ctx_q = dict(ctx, params=model_q, p=plant.record(model_q, problem))
        ctx_w = dict(ctx, params=model_q)
        delay = pert.delay
    z = tuple(task.start)
    u_prev = (0.0,) * nc
    a_prev = (0.0,) * nc
    # the actuator's delay line: the commands of the last steps, newest first; initially the actuator's value
    line = [
        [float(z[plant.states.index(c.prev_state)]) if c.prev_state is not None else 0.0] * 3 for c in plant.controls
    ]
    run = 0
    P = J = 0.0
    solved, steps = False, 0
    states, controls, commands = [z], [], []
    net_state = net.initial_state()  # Alg. 1 step 11: recurrent state reset at the task start
    rich = problem.reward == "rich"
    obst = obstacle_context(problem, task_index)
    for t in range(task.t_max):
        zm = measured(pert, plant, z, t)
        s = features(ctx, zm, task.goal, a_prev)  # step 1
        u_raw, net_state = net.step(theta, s, net_state)  # step 2
        cmd = apply(ctx_w, zm, task.goal, u_prev, u_raw)  # steps 3-4
        u = cmd if delay == 0 else tuple(line[k][delay - 1] for k in range(nc))
        zn = tuple(float(v) for v in plant.step(z, u, ctx_q["p"], ctx["ts"]))  # step 5
        dp = float(plant.path(z, u, zn, ctx_q["p"], ctx["ts"])) if plant.path is not None else 0.0  # step 6
        crash = crashed(ctx_q, zn, task.workspace, obst, z)  # step 7
        flag = (not crash) and goal_flag(ctx, zn, task.goal, task.tolerance)  # step 8
        steps += 1
        P += dp
        J += -math.inf if crash else (rich_reward(ctx, zn, task.goal, problem.rich_weights) if rich else -1.0)
        line = [[cmd[k]] + line[k][:-1] for k in range(nc)]
        z, u_prev, a_prev = zn, cmd, tuple(float(v) for v in u_raw[:nc])
        if record:
            states.append(z)
            controls.append(u)
            commands.append(cmd)
        if crash:
            break
        run = run + 1 if flag else 0  # step 9: F with t_goal consecutive steps
        if run >= task.t_goal:
            solved = True
            break
    out = {
        "solved": solved,
        "steps": steps,
        "path_length": P,
        "ret": J if not math.isnan(J) else -math.inf,
        "final_state": list(z),
    }
    if record:
        out["states"] = np.array(states)
        out["controls"] = np.array(controls)
        if pert is not None:
            out["commands"] = np.array(commands)
    return out
