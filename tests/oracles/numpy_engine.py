"""A vectorised numpy twin of the rollout engine for the kinematic bicycle and the cart-pole: every rollout of
the batch advanced together, one time step per loop turn, written by hand (semantics §2 step numbers in the
comments) for the tests to cross-check the generated numba kernel against.
Finished rollouts are masked out (their state is frozen), so the result equals running each rollout alone.
It uses the same elementary functions (``tshc.engine.fastmath``) and the same order of floating-point operations
as the numba kernel, so both give identical bits: closed loops with large weights are chaotic (a 1-ulp
difference grows ~10x every 5 steps), and only identical arithmetic keeps the two backends' selections, and so
theta*, equal. The plain-Python backend (libm) is the independent check of both.
"""

from __future__ import annotations

from typing import Any, cast

import numpy as np

from tshc.engine import fastmath, fastmath32
from tshc.engine.result import EvalResult
from tshc.problem import NET_LSTM, NET_MLP, Problem
from tshc.problem.constraints import VVC_CONSTANT_MARGIN, VVC_NONE
from tshc.problem.rewards import REWARD_RICH

# The packed parameter vectors this backend reads (``Plant.pack``: the record's kernel fields, then the extra
# parameters, then the gear ranges): the kinematic bicycle's, then the cart-pole's.
P_TS, P_L, P_VMIN, P_VMAX, P_DVMIN, P_DVMAX, P_DMIN, P_DMAX, P_DDMIN, P_DDMAX, P_VVC, P_MARGIN, P_RADIUS = range(13)
P_NGEARS, P_GEAR0 = 13, 14
C_TS, C_G, C_MC, C_MP, C_L, C_MUC, C_MUP, C_FMAX, C_FMIN, C_TRACK = range(10)

TWO_PI = 2.0 * np.pi


def _recurrent_forward(kind: int, layers_p: list[dict], x: np.ndarray, state: list, np_tanh, FT) -> np.ndarray:
    """The kernel's recurrent stack and dense output, in its operation order (sigma(a) = 1/2 + tanh(a/2)/2).

    ``state``: per layer ``[c, h]`` (LSTM) or ``[h]`` (GRU), arrays [R, H], updated in place of the list."""
    half, one = FT(0.5), FT(1.0)

    def sig(a):
        return half + half * np_tanh(half * a)

    for li, p in enumerate(layers_p[:-1]):
        W, U, b = p["W"], p["U"], p["b"]
        H = U.shape[2]
        h = state[li][-1]
        if kind == NET_LSTM:
            c = state[li][0]
            acc = b.copy()
            for i in range(W.shape[2]):  # bias, then inputs, then the previous h, each in order
                acc = acc + W[:, :, i] * x[:, i, None]
            for k in range(H):
                acc = acc + U[:, :, k] * h[:, k, None]
            pp = p["p"]
            ig = sig(acc[:, 0:H] + pp[:, 0:H] * c)
            fg = sig(acc[:, H : 2 * H] + pp[:, H : 2 * H] * c)
            gg = np_tanh(acc[:, 2 * H : 3 * H])
            c = fg * c + ig * gg
            og = sig(acc[:, 3 * H : 4 * H] + pp[:, 2 * H : 3 * H] * c)
            h = og * np_tanh(c)
            state[li] = [c, h]
        else:
            acc = b[:, : 2 * H].copy()
            for i in range(W.shape[2]):
                acc = acc + W[:, : 2 * H, i] * x[:, i, None]
            for k in range(H):
                acc = acc + U[:, : 2 * H, k] * h[:, k, None]
            rh = sig(acc[:, 0:H]) * h
            an = b[:, 2 * H :].copy()
            for i in range(W.shape[2]):
                an = an + W[:, 2 * H :, i] * x[:, i, None]
            for k in range(H):
                an = an + U[:, 2 * H :, k] * rh[:, k, None]
            z = sig(acc[:, H : 2 * H])
            h = z * h + (one - z) * np_tanh(an)
            state[li] = [h]
        x = h
    out = layers_p[-1]
    acc = out["b"].copy()
    for i in range(out["W"].shape[2]):
        acc = acc + out["W"][:, :, i] * x[:, i, None]
    return np_tanh(acc)


def _rate_window(prev, lo_abs, hi_abs, rate_lo, rate_hi, ts):
    r_lo, r_hi = prev + rate_lo * ts, prev + rate_hi * ts
    lo, hi = np.maximum(lo_abs, r_lo), np.minimum(hi_abs, r_hi)
    empty = lo > hi
    p = np.minimum(np.maximum(np.minimum(np.maximum(prev, lo_abs), hi_abs), r_lo), r_hi)
    return np.where(empty, p, lo), np.where(empty, p, hi)


def _bicycle_step(x, y, psi, v, d_prev, h, mp, goal_t, tol, ws, ts_over_L, np_sincos):
    """semantics §2 steps 3-8 for all rollouts: next state, applied steering, dp, crash and goal flags."""
    xg, yg, psig, vg = goal_t
    R = x.shape[0]
    ts = mp[P_TS]
    vmin_abs, vmax_abs = mp[P_VMIN], mp[P_VMAX]
    vvc = int(mp[P_VVC])
    # 3. windows (VVC on speed, measured before the step)
    if vvc == VVC_NONE:
        vlo, vhi = np.full(R, vmin_abs), np.full(R, vmax_abs)
    elif vvc == VVC_CONSTANT_MARGIN:
        vlo, vhi = vg - mp[P_MARGIN], vg + mp[P_MARGIN]
    else:
        ex, ey = x - xg, y - yg
        e_d = np.sqrt(ex * ex + ey * ey)
        f = e_d / mp[P_RADIUS]
        inside = e_d < mp[P_RADIUS]
        vlo = np.where(inside, vg + (vmin_abs - vg) * f, vmin_abs)
        vhi = np.where(inside, vg + (vmax_abs - vg) * f, vmax_abs)
    vlo, vhi = np.maximum(vlo, vmin_abs), np.minimum(vhi, vmax_abs)
    if mp.shape[0] > P_NGEARS:  # gear channel: argmax of the gear outputs (strict >, lowest index on ties)
        n_g = int(mp[P_NGEARS])
        g = np.zeros(R, dtype=np.int64)
        best = h[:, 2]
        for q in range(1, n_g):
            up = h[:, 2 + q] > best
            best = np.where(up, h[:, 2 + q], best)
            g = np.where(up, q, g)
        g_lo, g_hi = mp[P_GEAR0 + 2 * g], mp[P_GEAR0 + 2 * g + 1]
        lo_g, hi_g = np.maximum(vlo, g_lo), np.minimum(vhi, g_hi)
        disjoint = lo_g > hi_g
        vlo, vhi = np.where(disjoint, g_lo, lo_g), np.where(disjoint, g_hi, hi_g)
    lo_v, hi_v = _rate_window(v, vlo, vhi, mp[P_DVMIN], mp[P_DVMAX], ts)
    lo_d, hi_d = _rate_window(d_prev, mp[P_DMIN], mp[P_DMAX], mp[P_DDMIN], mp[P_DDMAX], ts)
    # 4. affine scaling
    v_t = lo_v + (h[:, 0] + 1.0) * 0.5 * (hi_v - lo_v)
    d_t = lo_d + (h[:, 1] + 1.0) * 0.5 * (hi_d - lo_d)
    # 5. Euler step
    sp, cp = np_sincos(psi)
    sd, cd = np_sincos(d_t)
    dx = ts * v_t * cp
    dy = ts * v_t * sp
    xn, yn = x + dx, y + dy
    psin = psi + ts_over_L * v_t * (sd / cd)
    # 6. path increment
    dp = -np.sqrt(dx * dx + dy * dy)
    # 7. crash
    finite = np.isfinite(xn) & np.isfinite(yn) & np.isfinite(psin) & np.isfinite(v_t)
    inside_ws = (xn >= ws[:, 0]) & (xn <= ws[:, 1]) & (yn >= ws[:, 2]) & (yn <= ws[:, 3])
    crash = ~(finite & inside_ws)
    # 8. goal flag, eq. (1), heading error wrapped
    dpsi = psin - psig
    dpsi = dpsi - TWO_PI * np.floor((dpsi + np.pi) / TWO_PI)
    gx, gy = xn - xg, yn - yg
    flag = (np.sqrt(gx * gx + gy * gy) <= tol[:, 0]) & (np.abs(dpsi) <= tol[:, 1]) & (np.abs(v_t - vg) <= tol[:, 2])
    return xn, yn, psin, v_t, d_t, dp, crash, flag


def _cartpole_step(x, xd, th, thd, u0, mp, tol, np_sincos):
    """semantics §7 for all rollouts, in the numba kernel's operation order; the cart-pole has no path (dp = 0)."""
    ts, g, mc, mpole, hl = mp[C_TS], mp[C_G], mp[C_MC], mp[C_MP], mp[C_L]
    muc, mup, fmax, fmin, track = mp[C_MUC], mp[C_MUP], mp[C_FMAX], mp[C_FMIN], mp[C_TRACK]
    m = mc + mpole
    mpl = mpole * hl
    force = fmin + (u0 + 1.0) * 0.5 * (fmax - fmin)
    sth, cth = np_sincos(th)
    sgn = np.where(xd > 0, 1.0, np.where(xd < 0, -1.0, 0.0)).astype(x.dtype)
    thdd = (g * sth + cth * (-force - mpl * thd * thd * sth + muc * sgn) / m - mup * thd / mpl) / (
        hl * (4.0 / 3.0 - mpole * cth * cth / m)
    )
    xdd = (force + mpl * (thd * thd * sth - thdd * cth) - muc * sgn) / m
    xn, xdn, thn, thdn = x + ts * xd, xd + ts * xdd, th + ts * thd, thd + ts * thdd
    finite = np.isfinite(xn) & np.isfinite(xdn) & np.isfinite(thn) & np.isfinite(thdn)
    crash = ~(finite & (np.abs(xn) <= track))
    e = thn - TWO_PI * np.floor((thn + np.pi) / TWO_PI)
    flag = np.abs(e) <= tol[:, 0]
    # the applied force goes where the bicycle returns the steering (d_prev is unused for the cart-pole)
    return xn, xdn, thn, thdn, force, np.zeros_like(x), crash, flag


def evaluate_numpy(
    problem: Problem, thetas: np.ndarray, precision: str = "float64", trace: list | None = None
) -> EvalResult:
    """``precision="float32"`` repeats the float32 numba kernel's arithmetic (``tshc.engine.fastmath32``).

    ``trace``: a list that receives, per time step, the arrays ``(x, y, psi, v, u0, u1)`` of every rollout after
    the step (u0, u1: the applied controls ``v_t, delta_t``, or the force and 0 for the cart-pole); rollouts that
    have ended repeat their last state."""
    if precision not in ("float64", "float32"):
        raise ValueError(f"precision: {precision!r} is not one of float64, float32")
    FT: type[np.floating[Any]] = np.float32 if precision == "float32" else np.float64
    fm = fastmath32 if precision == "float32" else fastmath
    np_tanh, np_sincos = fm.np_tanh, fm.np_sincos
    pk = problem.pack()
    if pk.plant not in ("kinematic_bicycle", "cartpole"):
        raise ValueError(
            f"problem: the numpy twin covers the kinematic bicycle and the cart-pole only, not {pk.plant!r}"
        )
    if problem.has_obstacles or pk.robust is not None:
        raise ValueError("problem: the numpy twin has no obstacle test and no perturbed plant instances")
    mp = pk.mp.astype(FT)
    thetas = np.atleast_2d(np.asarray(thetas, dtype=np.float64)).astype(FT)
    n, T = thetas.shape[0], problem.n_tasks
    task = np.tile(np.arange(T), n)
    weights = problem.network.unflatten(np.repeat(thetas, T, axis=0))  # per-rollout (W, b)
    start, goal, tol = pk.start[task].astype(FT), pk.goal[task].astype(FT), pk.tol[task].astype(FT)
    t_max, t_goal, ws = pk.t_max[task], pk.t_goal[task], pk.workspace[task].astype(FT)
    xg, yg, psig, vg = goal.T
    isc = FT(1.0) / pk.fscale.astype(FT)
    x, y, psi, v = (start[:, i].copy() for i in range(4))
    R = n * T
    d_prev = np.zeros(R, dtype=FT)
    u_prev = np.zeros(R, dtype=FT)
    active = np.ones(R, dtype=bool)
    solved = np.zeros(R, dtype=bool)
    steps = np.zeros(R, dtype=np.int64)
    run = np.zeros(R, dtype=np.int64)
    P = np.zeros(R, dtype=FT)
    J = np.zeros(R, dtype=FT)
    neg_inf = FT(-np.inf)
    cart = pk.plant == "cartpole"
    ts_over_L = None if cart else mp[P_TS] / mp[P_L]
    # Alg. 1 step 11: recurrent state zero at every task start
    rows = 2 if pk.net == NET_LSTM else 1
    net_state = [[np.zeros((R, H), dtype=FT)] * rows for H in getattr(problem.network, "hidden", ())]
    rich = pk.reward == REWARD_RICH
    rw = pk.rich.astype(FT)
    for t in range(int(t_max.max())):
        active &= t < t_max
        if not active.any():
            break
        # 1. features
        if cart:  # cartpole_sincos; the state slots x, y, psi, v hold x, x_dot, theta, theta_dot
            sth, cth = np_sincos(psi)
            cols = [x * isc[0], y * isc[1], sth * isc[2], cth * isc[3], v * isc[4]]
        else:
            cols = [(xg - x) * isc[0], (yg - y) * isc[1], (psig - psi) * isc[2], (vg - v) * isc[3]]
            if problem.features.name == "goal_delta_steer":
                cols.append(u_prev)
        h = np.stack(cols, axis=1)
        # 2. network
        if pk.net == NET_MLP:
            for W, b in weights:
                acc = b.copy()
                for i in range(W.shape[2]):  # bias first, then inputs in order: the kernel's summation order
                    acc = acc + W[:, :, i] * h[:, i, None]
                h = np_tanh(acc)
        else:
            # pk.net is NET_LSTM or NET_GRU: the network is a RecurrentNet, its unflatten gives per-layer dicts
            h = _recurrent_forward(pk.net, cast(list[dict], weights), h, net_state, np_tanh, FT)
        if cart:
            xn, yn, psin, v_t, d_t, dp, crash, flag = _cartpole_step(x, y, psi, v, h[:, 0], mp, tol, np_sincos)
            u_steer = u_prev
        else:
            u_steer = h[:, 1]
            xn, yn, psin, v_t, d_t, dp, crash, flag = _bicycle_step(
                x, y, psi, v, d_prev, h, mp, goal.T, tol, ws, ts_over_L, np_sincos
            )
        # 9. F with t_goal
        run_n = np.where(flag & ~crash, run + 1, 0)
        done_goal = (run_n >= t_goal) & ~crash
        # commit the step for active rollouts only
        a = active
        x, y, psi, v = np.where(a, xn, x), np.where(a, yn, y), np.where(a, psin, psi), np.where(a, v_t, v)
        d_prev = np.where(a, d_t, d_prev)
        u_prev = np.where(a, u_steer, u_prev)
        P = np.where(a, P + dp, P)
        if rich:  # eq. (rt_rich) on the state after the step (the cart-pole's theta_dot comes back as v_t)
            ep = psin - psig
            ep = ep - TWO_PI * np.floor((ep + np.pi) / TWO_PI)
            ex, ey, ev = xn - xg, yn - yg, v_t - vg
            r = -(((rw[0] * (ex * ex) + rw[1] * (ey * ey)) + rw[2] * (ep * ep)) + rw[3] * (ev * ev))
            J = np.where(a, np.where(crash, neg_inf, J + r), J)
        else:
            J = np.where(a, np.where(crash, neg_inf, J - 1.0), J)
        run = np.where(a, run_n, run)
        steps += a
        if trace is not None:
            u0, u1 = (d_t, 0.0) if cart else (v_t, d_t)  # applied controls: force, or speed and steering
            trace.append((x, y, psi, v, np.where(a, u0, 0.0), np.where(a, u1, 0.0)))
        solved |= a & done_goal
        active = a & ~crash & ~done_goal
    shape = (n, T)
    return EvalResult(
        solved=solved.reshape(shape),
        steps=steps.reshape(shape),
        path=P.astype(np.float64).reshape(shape),
        ret=J.astype(np.float64).reshape(shape),
        final_state=np.stack([x, y, psi, v], axis=1).astype(np.float64).reshape(n, T, 4),
    )
