"""numba backend: the whole time loop of every rollout inside one parallel kernel.

Layout for SIMD (numba has no SVML here, so the vectoriser needs plain arithmetic): rollouts are processed in
blocks of ``BLOCK`` lanes, every per-rollout quantity is an array over the lanes, and each loop over lanes is
innermost, so LLVM turns it into AVX vector code. Each lane carries its own copy of its candidate's parameters
(a [n_params, BLOCK] tile), so one block may mix candidates and tasks freely. ``prange`` spreads blocks over
the cores. A block stops as soon as all of its lanes have ended (goal, crash or t_max); ended lanes are frozen by
selects, so every rollout's result equals running it alone (SPEC 2).

Two variants are compiled from the same source: ``fast=True`` (default) uses the vectorisable elementary
functions of :mod:`tshc.engine.fastmath` (about 1 ulp from libm); ``fast=False`` calls libm (scalar code).
Both are float64; tests hold them and the numpy reference together to 1e-9.
"""

from __future__ import annotations

import math

import llvmlite.binding as llvm
import numpy as np
from numba import njit, prange

from tshc.engine import EvalResult
from tshc.engine import fastmath as fm
from tshc.engine import fastmath32 as fm32
from tshc.engine._numba_setup import WIDE_VECTORS  # noqa: F401  (must run before any @njit)
from tshc.problem import MODEL_BICYCLE, MODEL_CARTPOLE, Problem

BLOCK = 128

# The step loop touches ~30 lane arrays; LLVM's default limits on runtime alias checks (8, or 128 with a pragma)
# make it give up vectorising that loop ("too many memory checks needed"). Raising them only allows more loop
# versioning; it changes no result.
llvm.set_option("", "-vectorize-memory-check-threshold=4096")
llvm.set_option("", "-runtime-memory-check-threshold=4096")


@njit(inline="always", error_model="numpy")
def _libm_sincos(x: float) -> tuple[float, float]:
    return math.sin(x), math.cos(x)


@njit(inline="always", error_model="numpy")
def _libm_tanh(x: float) -> float:
    return math.tanh(x)


def _make_kernel(fast: bool, single: bool, cartpole: bool):
    """Compile the kernel for one (elementary functions, precision) pair.

    Every constant below has the lane type, so no operation is widened (float32 lanes stay float32).
    """
    if single and not fast:
        raise ValueError("precision: float32 is only available with the vectorised elementary functions")
    FT = np.float32 if single else np.float64
    IT = np.int32 if single else np.int64
    if single:
        tanh_, sincos_ = fm32.tanh, fm32.sincos
    else:
        tanh_ = fm.tanh if fast else _libm_tanh
        sincos_ = fm.sincos if fast else _libm_sincos
    ONE, HALF, PI, TWO_PI = FT(1.0), FT(0.5), FT(np.pi), FT(2.0 * np.pi)
    INF, NEG_INF = FT(np.inf), FT(-np.inf)
    ZERO, FOUR_THIRDS = FT(0.0), FT(4.0 / 3.0)
    I0, I1 = IT(0), IT(1)

    @njit(inline="always", error_model="numpy", nogil=True)
    def mlp_forward(W, layers, h0, h1):
        """Alg. 1 step 14 for a block: tanh MLP of the inputs in ``h0``; returns the buffer holding the outputs."""
        B = h0.shape[1]
        n_layers = layers.shape[0] - 1
        off = 0
        for li in range(n_layers):
            n_in, n_out = layers[li], layers[li + 1]
            hin = h0 if li % 2 == 0 else h1
            hout = h1 if li % 2 == 0 else h0
            boff = off + n_in * n_out
            for o in range(n_out):
                acc = hout[o]
                bo = W[boff + o]
                for j in range(B):
                    acc[j] = bo[j]
                # inputs four at a time (fewer passes over acc), summed in the same order as one at a time
                wo = off + o * n_in
                i = 0
                while i + 4 <= n_in:
                    wa, wb, wc, wd = W[wo + i], W[wo + i + 1], W[wo + i + 2], W[wo + i + 3]
                    ha, hb, hc, hd = hin[i], hin[i + 1], hin[i + 2], hin[i + 3]
                    for j in range(B):
                        acc[j] = (((acc[j] + wa[j] * ha[j]) + wb[j] * hb[j]) + wc[j] * hc[j]) + wd[j] * hd[j]
                    i += 4
                while i < n_in:
                    w = W[wo + i]
                    hi = hin[i]
                    for j in range(B):
                        acc[j] += w[j] * hi[j]
                    i += 1
                for j in range(B):
                    acc[j] = tanh_(acc[j])
            off = boff + n_out
        return h1 if n_layers % 2 == 1 else h0

    @njit(inline="always", error_model="numpy", nogil=True)
    def end_step(j, ok, flag, t1, J, run, steps, solved, alive, tgl, tm):
        """Steps 7-9 bookkeeping of one lane (reward, F with t_goal, counters); returns 1 if the lane goes on."""
        rn = run[j] + I1 if (flag & ok) else I0
        reached = ok & (rn >= tgl[j])
        a = alive[j] != I0
        J[j] = (J[j] - ONE if ok else NEG_INF) if a else J[j]
        run[j] = rn if a else run[j]
        steps[j] += I1 if a else I0
        solved[j] = I1 if (a & reached) else solved[j]
        still = a & ok & (not reached) & (t1 < tm[j])
        alive[j] = I1 if still else I0
        return 1 if still else 0

    @njit(error_model="numpy", nogil=True)
    def run_block(
        W,
        layers,
        mp,
        steer_feature,
        fscale,
        xg,
        yg,
        pg,
        vg,
        td,
        tp,
        tv,
        tm,
        tgl,
        wx0,
        wx1,
        wy0,
        wy1,
        x,
        y,
        psi,
        v,
        dprev,
        uprev,
        P,
        J,
        run,
        steps,
        alive,
        solved,
        h0,
        h1,
        t_end,
    ):
        """Advance one block of lanes until every lane has ended (SPEC 2 steps 1-9 per time step)."""
        B = x.shape[0]
        ts, L = mp[0], mp[1]
        vmin_abs, vmax_abs, dvmin, dvmax = mp[2], mp[3], mp[4], mp[5]
        dmin, dmax, ddmin, ddmax = mp[6], mp[7], mp[8], mp[9]
        vvc, margin, radius = int(mp[10]), mp[11], mp[12]
        is_cm, is_spatial = vvc == 1, vvc == 2
        isx, isy, ispsi, isv = ONE / fscale[0], ONE / fscale[1], ONE / fscale[2], ONE / fscale[3]
        ts_over_L = ts / L
        for t in range(t_end):
            t1 = IT(t + 1)
            # SPEC 2 step 1: features
            for j in range(B):
                h0[0, j] = (xg[j] - x[j]) * isx
                h0[1, j] = (yg[j] - y[j]) * isy
                h0[2, j] = (pg[j] - psi[j]) * ispsi
                h0[3, j] = (vg[j] - v[j]) * isv
            if steer_feature:
                for j in range(B):
                    h0[4, j] = uprev[j]
            # step 2: tanh MLP, every layer
            hout = mlp_forward(W, layers, h0, h1)
            u0 = hout[0]
            u1 = hout[1]
            n_alive = 0
            for j in range(B):
                xj, yj, pj, vj = x[j], y[j], psi[j], v[j]
                # step 3: speed window (VVC, absolute, rate), steering window
                # branch-free VVC choice (a branch here would stop the vectoriser)
                ex, ey = xj - xg[j], yj - yg[j]
                e_d = math.sqrt(ex * ex + ey * ey)
                f = e_d / radius
                inside = e_d < radius
                lo_sp = vg[j] + (vmin_abs - vg[j]) * f if inside else vmin_abs
                hi_sp = vg[j] + (vmax_abs - vg[j]) * f if inside else vmax_abs
                lo_cm, hi_cm = vg[j] - margin, vg[j] + margin
                lo_a = lo_sp if is_spatial else (lo_cm if is_cm else vmin_abs)
                hi_a = hi_sp if is_spatial else (hi_cm if is_cm else vmax_abs)
                lo_a = max(lo_a, vmin_abs)
                hi_a = min(hi_a, vmax_abs)
                r_lo, r_hi = vj + dvmin * ts, vj + dvmax * ts
                lo = max(lo_a, r_lo)
                hi = min(hi_a, r_hi)
                pn = min(max(min(max(vj, lo_a), hi_a), r_lo), r_hi)
                empty = lo > hi
                lo = pn if empty else lo
                hi = pn if empty else hi
                dp_ = dprev[j]
                d_lo = max(dmin, dp_ + ddmin * ts)
                d_hi = min(dmax, dp_ + ddmax * ts)
                # step 4: affine scaling
                v_t = lo + (u0[j] + ONE) * HALF * (hi - lo)
                d_t = d_lo + (u1[j] + ONE) * HALF * (d_hi - d_lo)
                # step 5: Euler
                sp, cp = sincos_(pj)
                sd, cd = sincos_(d_t)
                dx = ts * v_t * cp
                dy = ts * v_t * sp
                xn = xj + dx
                yn = yj + dy
                pn_ = pj + ts_over_L * v_t * (sd / cd)
                # step 6: path increment
                dpath = -math.sqrt(dx * dx + dy * dy)
                # step 7: crash on non-finite state or leaving the workspace
                ok = (abs(xn) < INF) & (abs(yn) < INF) & (abs(pn_) < INF) & (abs(v_t) < INF)
                ok = ok & (xn >= wx0[j]) & (xn <= wx1[j]) & (yn >= wy0[j]) & (yn <= wy1[j])
                # step 8: goal flag, eq. (1), wrapped heading error
                gx, gy = xn - xg[j], yn - yg[j]
                e = pn_ - pg[j]
                e = e - TWO_PI * np.floor((e + PI) / TWO_PI)
                flag = (math.sqrt(gx * gx + gy * gy) <= td[j]) & (abs(e) <= tp[j]) & (abs(v_t - vg[j]) <= tv[j])
                # step 9: F with t_goal
                a = alive[j] != I0
                x[j] = xn if a else xj
                y[j] = yn if a else yj
                psi[j] = pn_ if a else pj
                v[j] = v_t if a else vj
                dprev[j] = d_t if a else dp_
                uprev[j] = u1[j] if a else uprev[j]
                P[j] = P[j] + dpath if a else P[j]
                n_alive += end_step(j, ok, flag, t1, J, run, steps, solved, alive, tgl, tm)
            if n_alive == 0:
                break

    @njit(error_model="numpy", nogil=True)
    def run_block_cartpole(
        W,
        layers,
        mp,
        steer_feature,
        fscale,
        xg,
        yg,
        pg,
        vg,
        td,
        tp,
        tv,
        tm,
        tgl,
        wx0,
        wx1,
        wy0,
        wy1,
        x,
        y,
        psi,
        v,
        dprev,
        uprev,
        P,
        J,
        run,
        steps,
        alive,
        solved,
        h0,
        h1,
        t_end,
    ):
        """Cart-pole block (SPEC 7): lanes ``x, y, psi, v`` hold ``x, x_dot, theta, theta_dot``; P stays 0."""
        B = x.shape[0]
        ts, g, mc, mpole, hl = mp[0], mp[1], mp[2], mp[3], mp[4]
        muc, mup, fmax, fmin, track = mp[5], mp[6], mp[7], mp[8], mp[9]
        m = mc + mpole
        mpl = mpole * hl
        df = fmax - fmin
        is0, is1, is2 = ONE / fscale[0], ONE / fscale[1], ONE / fscale[2]
        is3, is4 = ONE / fscale[3], ONE / fscale[4]
        for t in range(t_end):
            t1 = IT(t + 1)
            for j in range(B):  # features cartpole_sincos
                sth, cth = sincos_(psi[j])
                h0[0, j] = x[j] * is0
                h0[1, j] = y[j] * is1
                h0[2, j] = sth * is2
                h0[3, j] = cth * is3
                h0[4, j] = v[j] * is4
            u0 = mlp_forward(W, layers, h0, h1)[0]
            n_alive = 0
            for j in range(B):
                xj, xdj, thj, thdj = x[j], y[j], psi[j], v[j]
                force = fmin + (u0[j] + ONE) * HALF * df
                sth, cth = sincos_(thj)
                sgn = ONE if xdj > ZERO else (-ONE if xdj < ZERO else ZERO)
                thdd = (g * sth + cth * (-force - mpl * thdj * thdj * sth + muc * sgn) / m - mup * thdj / mpl) / (
                    hl * (FOUR_THIRDS - mpole * cth * cth / m)
                )
                xdd = (force + mpl * (thdj * thdj * sth - thdd * cth) - muc * sgn) / m
                xn = xj + ts * xdj
                xdn = xdj + ts * xdd
                thn = thj + ts * thdj
                thdn = thdj + ts * thdd
                ok = (abs(xn) < INF) & (abs(xdn) < INF) & (abs(thn) < INF) & (abs(thdn) < INF) & (abs(xn) <= track)
                e = thn - TWO_PI * np.floor((thn + PI) / TWO_PI)
                flag = abs(e) <= td[j]
                a = alive[j] != I0
                x[j] = xn if a else xj
                y[j] = xdn if a else xdj
                psi[j] = thn if a else thj
                v[j] = thdn if a else thdj
                n_alive += end_step(j, ok, flag, t1, J, run, steps, solved, alive, tgl, tm)
            if n_alive == 0:
                break

    step_block = run_block_cartpole if cartpole else run_block

    @njit(parallel=True, error_model="numpy", nogil=True)
    def kernel(
        thetas,
        layers,
        mp,
        steer_feature,
        fscale,
        start,
        goal,
        tol,
        tmax,
        tgoal,
        ws,
        block,
        o_solved,
        o_steps,
        o_path,
        o_ret,
        o_final,
    ):
        n_cand, n_par = thetas.shape
        n_tasks = start.shape[0]
        R = n_cand * n_tasks
        n_blk = (R + block - 1) // block
        width = 0
        for li in range(layers.shape[0]):
            width = max(width, layers[li])
        for blk in prange(n_blk):
            B = block
            r0 = blk * B
            W = np.empty((n_par, B), dtype=FT)
            xg = np.empty(B, dtype=FT)
            yg = np.empty(B, dtype=FT)
            pg = np.empty(B, dtype=FT)
            vg = np.empty(B, dtype=FT)
            td = np.empty(B, dtype=FT)
            tp = np.empty(B, dtype=FT)
            tv = np.empty(B, dtype=FT)
            tm = np.empty(B, dtype=IT)
            tgl = np.empty(B, dtype=IT)
            wx0 = np.empty(B, dtype=FT)
            wx1 = np.empty(B, dtype=FT)
            wy0 = np.empty(B, dtype=FT)
            wy1 = np.empty(B, dtype=FT)
            x = np.empty(B, dtype=FT)
            y = np.empty(B, dtype=FT)
            psi = np.empty(B, dtype=FT)
            v = np.empty(B, dtype=FT)
            dprev = np.zeros(B, dtype=FT)
            uprev = np.zeros(B, dtype=FT)
            P = np.zeros(B, dtype=FT)
            J = np.zeros(B, dtype=FT)
            run = np.zeros(B, dtype=IT)
            steps = np.zeros(B, dtype=IT)
            alive = np.zeros(B, dtype=IT)
            solved = np.zeros(B, dtype=IT)
            h0 = np.empty((width, B), dtype=FT)
            h1 = np.empty((width, B), dtype=FT)
            t_end = 0
            for j in range(B):
                r = r0 + j
                live = r < R
                if not live:
                    r = R - 1  # padding lane: a copy of the last rollout, never alive
                c = r // n_tasks
                k = r - c * n_tasks
                for p in range(n_par):
                    W[p, j] = thetas[c, p]
                x[j], y[j], psi[j], v[j] = start[k, 0], start[k, 1], start[k, 2], start[k, 3]
                xg[j], yg[j], pg[j], vg[j] = goal[k, 0], goal[k, 1], goal[k, 2], goal[k, 3]
                td[j], tp[j], tv[j] = tol[k, 0], tol[k, 1], tol[k, 2]
                tm[j], tgl[j] = tmax[k], tgoal[k]
                wx0[j], wx1[j], wy0[j], wy1[j] = ws[k, 0], ws[k, 1], ws[k, 2], ws[k, 3]
                alive[j] = I1 if live else I0
                if live:
                    t_end = max(t_end, tmax[k])
            step_block(
                W,
                layers,
                mp,
                steer_feature,
                fscale,
                xg,
                yg,
                pg,
                vg,
                td,
                tp,
                tv,
                tm,
                tgl,
                wx0,
                wx1,
                wy0,
                wy1,
                x,
                y,
                psi,
                v,
                dprev,
                uprev,
                P,
                J,
                run,
                steps,
                alive,
                solved,
                h0,
                h1,
                t_end,
            )
            for j in range(B):
                r = r0 + j
                if r < R:
                    o_solved[r] = solved[j] != 0
                    o_steps[r] = steps[j]
                    o_path[r] = P[j]
                    o_ret[r] = J[j]
                    o_final[r, 0] = x[j]
                    o_final[r, 1] = y[j]
                    o_final[r, 2] = psi[j]
                    o_final[r, 3] = v[j]

    return kernel, step_block


_KERNELS: dict[tuple[bool, bool, bool], object] = {}
PRECISIONS = ("float64", "float32")


def get_kernel(fast: bool = True, precision: str = "float64", model: int = MODEL_BICYCLE):
    key = (fast, precision == "float32", model == MODEL_CARTPOLE)
    if key not in _KERNELS:
        _KERNELS[key] = _make_kernel(*key)
    return _KERNELS[key][0]


def evaluate_numba(
    problem: Problem, thetas: np.ndarray, fast: bool = True, block: int = BLOCK, precision: str = "float64"
) -> EvalResult:
    """All candidates x tasks in one kernel call. ``precision="float32"`` runs float32 lanes (about twice the
    throughput) for search; its results differ from float64 at the rounding level, so certificates are always
    re-simulated in float64."""
    if precision not in PRECISIONS:
        raise ValueError(f"precision: {precision!r} is not one of {', '.join(PRECISIONS)}")
    if not (isinstance(block, (int, np.integer)) and 1 <= block <= 65536):
        raise ValueError(f"block: {block!r} must be an integer in [1, 65536]")
    FT = np.float32 if precision == "float32" else np.float64
    pk = problem.pack()
    n, T = thetas.shape[0], problem.n_tasks
    R = n * T
    o_solved = np.zeros(R, dtype=np.bool_)
    o_steps = np.zeros(R, dtype=np.int64)
    o_path = np.zeros(R)
    o_ret = np.zeros(R)
    o_final = np.zeros((R, 4))
    IT = np.int32 if precision == "float32" else np.int64
    get_kernel(fast, precision, pk.model)(
        np.ascontiguousarray(thetas, dtype=FT),
        pk.layers,
        pk.mp.astype(FT),
        problem.features.name == "goal_delta_steer",
        pk.fscale.astype(FT),
        pk.start.astype(FT),
        pk.goal.astype(FT),
        pk.tol.astype(FT),
        pk.t_max.astype(IT),
        pk.t_goal.astype(IT),
        pk.workspace.astype(FT),
        block,
        o_solved,
        o_steps,
        o_path,
        o_ret,
        o_final,
    )
    return EvalResult(
        solved=o_solved.reshape(n, T),
        steps=o_steps.reshape(n, T),
        path=o_path.reshape(n, T),
        ret=o_ret.reshape(n, T),
        final_state=o_final.reshape(n, T, 4),
    )
