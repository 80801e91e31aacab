"""numba backend: the whole time loop of every rollout inside one parallel kernel.

Layout for SIMD (numba has no SVML here, so the vectoriser needs plain arithmetic): rollouts are processed in
blocks of ``BLOCK`` lanes, every per-rollout quantity is an array over the lanes, and each loop over lanes is
innermost, so LLVM turns it into AVX vector code. Each lane carries its own copy of its candidate's parameters
(a [n_params, BLOCK] tile), so one block may mix candidates and tasks freely. Ended lanes (goal, crash or t_max)
are frozen by selects and time is each lane's own step counter, so every rollout's result equals running it alone
(SPEC 2), whatever its lane and whenever it was loaded.

Lane refill (default): ``prange`` runs one work item per numba thread; item g owns the queue of rollouts
g, g + G, g + 2G, ... (G items; strided, so each item gets a fair share of every candidate and task and the static
schedule stays balanced). It steps its lanes until fewer than a fraction ``REFILL_BELOW`` of them are alive,
stores the ended lanes' results, loads the next rollouts of its queue into them, and goes on until the queue is
empty and every lane has ended. Refilling in batches keeps the number of returns from the step loop small.
``refill=False`` is the plain block kernel (each block of ``BLOCK`` consecutive rollouts runs until its slowest
lane ends), kept for A/B benchmarks; both are the same compiled kernel with different schedule arguments.

Two variants are compiled from the same source: ``fast=True`` (default) uses the vectorisable elementary
functions of :mod:`tshc.engine.fastmath` (about 1 ulp from libm); ``fast=False`` calls libm (scalar code).
Both are float64; tests hold them and the numpy reference together to 1e-9.

Recurrent controllers (issue 7: LSTM with peepholes, GRU; ``tshc.networks.RecurrentNet``), the rich reward and the
gear channel are compile-time variants of the same kernel (``get_kernel``'s key): the MLP / sparse / gear-free
kernel is unchanged code. A recurrent lane keeps its state in ``hs`` (rows c and h, or h, per layer), zeroed when
the lane is loaded with a rollout (Alg. 1 step 11); ``gs`` holds the gate pre-activations.
"""

from __future__ import annotations

import math

import llvmlite.binding as llvm
import numba
import numpy as np
from numba import njit, prange

from tshc.engine import EvalResult
from tshc.engine import fastmath as fm
from tshc.engine import fastmath32 as fm32
from tshc.engine._numba_setup import WIDE_VECTORS  # noqa: F401  (must run before any @njit)
from tshc.problem import MODEL_BICYCLE, MODEL_CARTPOLE, NET_GRU, NET_LSTM, NET_MLP, Problem
from tshc.rewards import REWARD_RICH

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


def _make_kernel(
    fast: bool, single: bool, cartpole: bool, net: int = NET_MLP, rich: bool | None = False, gears: bool = False
):
    """Compile the kernel for one (elementary functions, precision, model, network kind, reward) combination.

    Every constant below has the lane type, so no operation is widened (float32 lanes stay float32). The network
    kind and the reward are compile-time choices: the MLP / sparse kernel is the same code as before recurrent
    networks and rich rewards existed (``net_forward`` inlines ``mlp_forward``, the unused state buffers have no
    rows, and the rich-reward branch is a constant ``False``). ``rich=None`` decides the reward at run time
    (``rw[4] != 0``), by a select: recurrent kernels use it, which halves their compilations.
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
    MINUS_ONE = FT(-1.0)
    I0, I1 = IT(0), IT(1)
    RICH_AT_RUN = rich is None
    GEARS = bool(gears)  # the bicycle's gear channel (mp[13] gears, ranges from mp[14])
    RICH = bool(rich)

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
    def sigmoid(a):
        """The logistic function as ``1/2 + tanh(a/2)/2`` (an identity; vectorisable through ``tanh_``)."""
        return HALF + HALF * tanh_(HALF * a)

    @njit(inline="always", error_model="numpy", nogil=True)
    def accumulate(acc, W, wrow, X, xoff, n, B):
        """``acc += W[wrow + i] * X[xoff + i]`` for i = 0 .. n-1, in order (the numpy twin's order)."""
        for i in range(n):
            w = W[wrow + i]
            xi = X[xoff + i]
            for j in range(B):
                acc[j] += w[j] * xi[j]

    @njit(inline="always", error_model="numpy", nogil=True)
    def dense_out(W, off, X, xoff, n_in, n_out, hout):
        """The tanh dense output layer of a recurrent controller: ``hout[o] = tanh(b + W x)``."""
        B = hout.shape[1]
        boff = off + n_in * n_out
        for o in range(n_out):
            acc = hout[o]
            bo = W[boff + o]
            for j in range(B):
                acc[j] = bo[j]
            accumulate(acc, W, off + o * n_in, X, xoff, n_in, B)
            for j in range(B):
                acc[j] = tanh_(acc[j])

    @njit(inline="always", error_model="numpy", nogil=True)
    def lstm_forward(W, layers, h0, h1, hs, gs):
        """LSTM with peepholes (Gers et al. 2002), gates i, f, g, o (``tshc.networks.RecurrentNet``), then the tanh
        dense layer into ``h1``. ``hs``: per layer the rows c (H) then h (H); ``gs``: gate pre-activations."""
        B = h0.shape[1]
        n_rec = layers.shape[0] - 2
        off = 0
        so = 0
        X = h0
        xoff = 0
        for li in range(n_rec):
            n_in, H = layers[li], layers[li + 1]
            G = 4 * H
            uo = off + G * n_in
            bo = uo + G * H
            po = bo + G
            for q in range(G):
                acc = gs[q]
                bq = W[bo + q]
                for j in range(B):
                    acc[j] = bq[j]
                accumulate(acc, W, off + q * n_in, X, xoff, n_in, B)
                accumulate(acc, W, uo + q * H, hs, so + H, H, B)
            for k in range(H):
                c = hs[so + k]
                h = hs[so + H + k]
                ai, af, ag, ao = gs[k], gs[H + k], gs[2 * H + k], gs[3 * H + k]
                pi, pf, pO = W[po + k], W[po + H + k], W[po + 2 * H + k]
                for j in range(B):
                    cp = c[j]
                    ig = sigmoid(ai[j] + pi[j] * cp)
                    fg = sigmoid(af[j] + pf[j] * cp)
                    gg = tanh_(ag[j])
                    cn = fg * cp + ig * gg
                    og = sigmoid(ao[j] + pO[j] * cn)
                    c[j] = cn
                    h[j] = og * tanh_(cn)
            off = po + 3 * H
            X = hs
            xoff = so + H
            so += 2 * H
        dense_out(W, off, X, xoff, layers[n_rec], layers[n_rec + 1], h1)
        return h1

    @njit(inline="always", error_model="numpy", nogil=True)
    def gru_forward(W, layers, h0, h1, hs, gs):
        """GRU (Cho et al. 2014), gates r, z, n (``tshc.networks.RecurrentNet``), then the tanh dense layer into
        ``h1``. ``hs``: per layer the rows h (H); ``gs``: pre-activations (3H) and r * h (H)."""
        B = h0.shape[1]
        n_rec = layers.shape[0] - 2
        off = 0
        so = 0
        X = h0
        xoff = 0
        for li in range(n_rec):
            n_in, H = layers[li], layers[li + 1]
            G = 3 * H
            uo = off + G * n_in
            bo = uo + G * H
            for q in range(2 * H):  # r and z
                acc = gs[q]
                bq = W[bo + q]
                for j in range(B):
                    acc[j] = bq[j]
                accumulate(acc, W, off + q * n_in, X, xoff, n_in, B)
                accumulate(acc, W, uo + q * H, hs, so, H, B)
            for k in range(H):  # r * h
                rh = gs[3 * H + k]
                ar = gs[k]
                h = hs[so + k]
                for j in range(B):
                    rh[j] = sigmoid(ar[j]) * h[j]
            for q in range(2 * H, 3 * H):  # n's pre-activation with U (r * h)
                acc = gs[q]
                bq = W[bo + q]
                for j in range(B):
                    acc[j] = bq[j]
                accumulate(acc, W, off + q * n_in, X, xoff, n_in, B)
                accumulate(acc, W, uo + q * H, gs, 3 * H, H, B)
            for k in range(H):
                h = hs[so + k]
                az, an = gs[H + k], gs[2 * H + k]
                for j in range(B):
                    z = sigmoid(az[j])
                    h[j] = z * h[j] + (ONE - z) * tanh_(an[j])
            off = bo + G
            X = hs
            xoff = so
            so += H
        dense_out(W, off, X, xoff, layers[n_rec], layers[n_rec + 1], h1)
        return h1

    if net == NET_LSTM:
        net_forward = lstm_forward
    elif net == NET_GRU:
        net_forward = gru_forward
    else:

        @njit(inline="always", error_model="numpy", nogil=True)
        def net_forward(W, layers, h0, h1, hs, gs):
            return mlp_forward(W, layers, h0, h1)

    @njit(inline="always", error_model="numpy", nogil=True)
    def end_step(j, ok, flag, r, J, run, steps, solved, alive, tgl, tm):
        """Steps 7-9 bookkeeping of one lane (reward r, F with t_goal, counters); returns 1 if the lane goes on.

        Time is the lane's own step counter (``steps``), not the block's, so a lane may start at any step."""
        rn = run[j] + I1 if (flag & ok) else I0
        reached = ok & (rn >= tgl[j])
        a = alive[j] != I0
        J[j] = (J[j] + r if ok else NEG_INF) if a else J[j]
        run[j] = rn if a else run[j]
        t1 = steps[j] + (I1 if a else I0)
        steps[j] = t1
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
        hs,
        gs,
        rw,
        low,
    ):
        """Advance the lanes (SPEC 2 steps 1-9 per time step) until fewer than ``low`` are alive (``low=1``: until
        every lane has ended); returns the number of steps taken (at least one)."""
        B = x.shape[0]
        ts, L = mp[0], mp[1]
        vmin_abs, vmax_abs, dvmin, dvmax = mp[2], mp[3], mp[4], mp[5]
        dmin, dmax, ddmin, ddmax = mp[6], mp[7], mp[8], mp[9]
        vvc, margin, radius = int(mp[10]), mp[11], mp[12]
        n_gears = int(mp[13]) if GEARS else 0
        is_cm, is_spatial = vvc == 1, vvc == 2
        isx, isy, ispsi, isv = ONE / fscale[0], ONE / fscale[1], ONE / fscale[2], ONE / fscale[3]
        ts_over_L = ts / L
        rw0, rw1, rw2, rw3 = rw[0], rw[1], rw[2], rw[3]
        use_rich = rw[4] != ZERO
        n_steps = 0
        while True:
            # SPEC 2 step 1: features
            for j in range(B):
                h0[0, j] = (xg[j] - x[j]) * isx
                h0[1, j] = (yg[j] - y[j]) * isy
                h0[2, j] = (pg[j] - psi[j]) * ispsi
                h0[3, j] = (vg[j] - v[j]) * isv
            if steer_feature:
                for j in range(B):
                    h0[4, j] = uprev[j]
            # step 2: tanh MLP, every layer (or the recurrent controller)
            hout = net_forward(W, layers, h0, h1, hs, gs)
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
                if GEARS:  # argmax of the gear outputs (= of their softmax), lowest index on ties
                    g = 0
                    best = hout[2, j]
                    for q in range(1, n_gears):
                        uq = hout[2 + q, j]
                        if uq > best:
                            best = uq
                            g = q
                    g_lo, g_hi = mp[14 + 2 * g], mp[15 + 2 * g]
                    lo_g, hi_g = max(lo_a, g_lo), min(hi_a, g_hi)
                    disjoint = lo_g > hi_g  # the gear range wins over a disjoint VVC window
                    lo_a = g_lo if disjoint else lo_g
                    hi_a = g_hi if disjoint else hi_g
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
                if RICH or RICH_AT_RUN:  # eq. (rt_rich): weighted squared error to the goal state, heading wrapped
                    ev = v_t - vg[j]
                    r = -(((rw0 * (gx * gx) + rw1 * (gy * gy)) + rw2 * (e * e)) + rw3 * (ev * ev))
                    if RICH_AT_RUN:
                        r = r if use_rich else MINUS_ONE
                else:
                    r = MINUS_ONE
                n_alive += end_step(j, ok, flag, r, J, run, steps, solved, alive, tgl, tm)
            n_steps += 1
            if n_alive < low:
                return n_steps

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
        hs,
        gs,
        rw,
        low,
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
        rw0, rw1, rw2, rw3 = rw[0], rw[1], rw[2], rw[3]
        use_rich = rw[4] != ZERO
        n_steps = 0
        while True:
            for j in range(B):  # features cartpole_sincos
                sth, cth = sincos_(psi[j])
                h0[0, j] = x[j] * is0
                h0[1, j] = y[j] * is1
                h0[2, j] = sth * is2
                h0[3, j] = cth * is3
                h0[4, j] = v[j] * is4
            u0 = net_forward(W, layers, h0, h1, hs, gs)[0]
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
                if RICH or RICH_AT_RUN:  # eq. (rt_rich) to the goal state, pole angle error wrapped
                    ep = thn - pg[j]
                    ep = ep - TWO_PI * np.floor((ep + PI) / TWO_PI)
                    ex, ey, ev = xn - xg[j], xdn - yg[j], thdn - vg[j]
                    r = -(((rw0 * (ex * ex) + rw1 * (ey * ey)) + rw2 * (ep * ep)) + rw3 * (ev * ev))
                    if RICH_AT_RUN:
                        r = r if use_rich else MINUS_ONE
                else:
                    r = MINUS_ONE
                n_alive += end_step(j, ok, flag, r, J, run, steps, solved, alive, tgl, tm)
            n_steps += 1
            if n_alive < low:
                return n_steps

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
        n_state,
        n_scratch,
        rw,
        lanes,
        chunk,
        stride,
        qmax,
        low,
        o_solved,
        o_steps,
        o_path,
        o_ret,
        o_final,
        o_lane_steps,
    ):
        """Work item g (of ``o_lane_steps.shape[0]``) owns the queue of rollouts ``g * chunk + i * stride`` < R,
        i = 0, 1, ..., qmax - 1, r = c * n_tasks + k being candidate c on task k. It runs them on ``lanes`` lanes:
        whenever fewer than ``low`` lanes are alive it stores the ended lanes' results and loads the next rollouts
        of its queue into those lanes, until the queue is empty and every lane has ended (refill). ``lanes = chunk =
        qmax = block``, ``stride = 1``, ``low = 1`` is the plain block kernel: one fill, run until all lanes ended.
        ``o_lane_steps[g]``: lane-steps executed (lanes x steps), for lane efficiency."""
        n_cand, n_par = thetas.shape
        n_tasks = start.shape[0]
        R = n_cand * n_tasks
        n_items = o_lane_steps.shape[0]
        width = 0
        for li in range(layers.shape[0]):
            width = max(width, layers[li])
        for g in prange(n_items):
            B = lanes
            r0 = g * chunk
            n_q = 0
            if r0 < R:
                n_q = min((R - 1 - r0) // stride + 1, qmax)
            # zeros: lanes that never get a rollout compute on harmless values
            W = np.zeros((n_par, B), dtype=FT)
            xg = np.zeros(B, dtype=FT)
            yg = np.zeros(B, dtype=FT)
            pg = np.zeros(B, dtype=FT)
            vg = np.zeros(B, dtype=FT)
            td = np.zeros(B, dtype=FT)
            tp = np.zeros(B, dtype=FT)
            tv = np.zeros(B, dtype=FT)
            tm = np.zeros(B, dtype=IT)
            tgl = np.zeros(B, dtype=IT)
            wx0 = np.zeros(B, dtype=FT)
            wx1 = np.zeros(B, dtype=FT)
            wy0 = np.zeros(B, dtype=FT)
            wy1 = np.zeros(B, dtype=FT)
            x = np.zeros(B, dtype=FT)
            y = np.zeros(B, dtype=FT)
            psi = np.zeros(B, dtype=FT)
            v = np.zeros(B, dtype=FT)
            dprev = np.zeros(B, dtype=FT)
            uprev = np.zeros(B, dtype=FT)
            P = np.zeros(B, dtype=FT)
            J = np.zeros(B, dtype=FT)
            run = np.zeros(B, dtype=IT)
            steps = np.zeros(B, dtype=IT)
            alive = np.zeros(B, dtype=IT)
            solved = np.zeros(B, dtype=IT)
            h0 = np.zeros((width, B), dtype=FT)
            h1 = np.zeros((width, B), dtype=FT)
            hs = np.zeros((n_state, B), dtype=FT)  # recurrent state (no rows for an MLP)
            gs = np.zeros((n_scratch, B), dtype=FT)
            slot = np.full(B, -1, dtype=np.int64)  # the rollout a lane holds, -1: none
            nxt = 0  # next queue position
            busy = 0  # lanes holding a rollout whose result is not stored yet
            work = 0
            while True:
                for j in range(B):
                    if alive[j] != I0:
                        continue
                    r = slot[j]
                    if r >= 0:  # the lane's rollout has ended: store its result
                        o_solved[r] = solved[j] != 0
                        o_steps[r] = steps[j]
                        o_path[r] = P[j]
                        o_ret[r] = J[j]
                        o_final[r, 0] = x[j]
                        o_final[r, 1] = y[j]
                        o_final[r, 2] = psi[j]
                        o_final[r, 3] = v[j]
                        slot[j] = -1
                        busy -= 1
                    if nxt < n_q:  # load the next rollout of the queue, from its initial state
                        r = r0 + nxt * stride
                        nxt += 1
                        c = r // n_tasks
                        k = r - c * n_tasks
                        for p in range(n_par):
                            W[p, j] = thetas[c, p]
                        x[j], y[j], psi[j], v[j] = start[k, 0], start[k, 1], start[k, 2], start[k, 3]
                        xg[j], yg[j], pg[j], vg[j] = goal[k, 0], goal[k, 1], goal[k, 2], goal[k, 3]
                        td[j], tp[j], tv[j] = tol[k, 0], tol[k, 1], tol[k, 2]
                        tm[j], tgl[j] = tmax[k], tgoal[k]
                        wx0[j], wx1[j], wy0[j], wy1[j] = ws[k, 0], ws[k, 1], ws[k, 2], ws[k, 3]
                        for q in range(n_state):  # Alg. 1 step 11: recurrent state zero at the task start
                            hs[q, j] = ZERO
                        dprev[j] = ZERO
                        uprev[j] = ZERO
                        P[j] = ZERO
                        J[j] = ZERO
                        run[j] = I0
                        steps[j] = I0
                        solved[j] = I0
                        alive[j] = I1
                        slot[j] = r
                        busy += 1
                if busy == 0:
                    break
                low_now = low if nxt < n_q else 1  # queue empty: drain
                n_steps = step_block(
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
                    hs,
                    gs,
                    rw,
                    low_now,
                )
                work += B * n_steps
            o_lane_steps[g] = work

    return kernel, step_block


_KERNELS: dict[tuple[bool, bool, bool, int, bool | None, bool], object] = {}
PRECISIONS = ("float64", "float32")


def get_kernel(
    fast: bool = True,
    precision: str = "float64",
    model: int = MODEL_BICYCLE,
    net: int = NET_MLP,
    rich: bool = False,
    gears: bool = False,
):
    """The compiled kernel for this combination (compiled on first use, then cached for the process). MLPs get
    one kernel per reward; recurrent networks one kernel for both (the reward chosen at run time). ``gears``: the
    bicycle's gear channel (a separate kernel)."""
    cart = model == MODEL_CARTPOLE
    rich_key = bool(rich) if net == NET_MLP else None
    key = (fast, precision == "float32", cart, int(net), rich_key, bool(gears) and not cart)
    if key not in _KERNELS:
        _KERNELS[key] = _make_kernel(*key)
    return _KERNELS[key][0]


#: refill when fewer than this fraction of a work item's lanes are alive. benchmarks/bench_refill.py --sweep: 0.9-0.98
#: are equally good; 1.0 (refill as soon as one lane ends) returns from the step loop too often, <= 0.75 wastes lanes
REFILL_BELOW = 0.95
#: prange work items per numba thread with refill: each item drains its last lanes alone, so more items cost lane
#: efficiency; prange's static schedule gives every thread the same number of items either way
ITEMS_PER_THREAD = 1


def schedule(
    n_rollouts: int,
    block: int = BLOCK,
    refill: bool = True,
    n_threads: int | None = None,
    items_per_thread: int = ITEMS_PER_THREAD,
    refill_below: float = REFILL_BELOW,
    strided: bool = True,
) -> tuple[int, int, int, int, int, int]:
    """How the kernel splits ``n_rollouts`` rollouts: ``(n_items, lanes, chunk, stride, qmax, low)``, item g
    owning rollouts ``g * chunk + i * stride``, ``0 <= i < qmax``.

    ``refill=False`` is the block kernel without refill: one item per ``block`` consecutive rollouts, run until all
    of its lanes have ended. ``refill=True``: ``items_per_thread`` items per numba thread, each with
    ``min(block, queue length)`` lanes, refilled whenever fewer than ``refill_below * lanes`` of them are alive.
    ``strided`` queues take every ``n_items``-th rollout (each item sees every candidate and task, so the items'
    total work is balanced under prange's static schedule); otherwise each item takes one contiguous range.
    """
    R = int(n_rollouts)
    if not refill:
        return -(-R // block), block, block, 1, block, 1
    if n_threads is None:
        n_threads = numba.get_num_threads()
    n_items = min(R, max(1, int(n_threads) * int(items_per_thread)))
    per = -(-R // n_items) if n_items else 1
    lanes = min(block, per)
    low = min(lanes, max(1, math.ceil(refill_below * lanes)))
    if strided:
        return n_items, lanes, 1, n_items, per, low
    return -(-R // per) if R else 0, lanes, per, 1, per, low


def evaluate_numba(
    problem: Problem,
    thetas: np.ndarray,
    fast: bool = True,
    block: int = BLOCK,
    precision: str = "float64",
    refill: bool = True,
) -> EvalResult:
    """All candidates x tasks in one kernel call. ``precision="float32"`` runs float32 lanes (about twice the
    throughput) for search; its results differ from float64 at the rounding level, so certificates are always
    re-simulated in float64. ``block``: lanes per work item (at most). ``refill=False`` runs the plain block kernel
    (each block until its slowest lane ends), for comparison; results are bitwise the same either way."""
    return evaluate_numba_stats(problem, thetas, fast=fast, block=block, precision=precision, refill=refill)[0]


def evaluate_numba_stats(
    problem: Problem,
    thetas: np.ndarray,
    fast: bool = True,
    block: int = BLOCK,
    precision: str = "float64",
    refill: bool = True,
    **schedule_kw,
) -> tuple[EvalResult, np.ndarray]:
    """:func:`evaluate_numba` plus the lane-steps (lanes x steps) each work item executed: lane efficiency is
    ``rollout_steps / lane_steps.sum()``, and ``lane_steps.max() / lane_steps.mean()`` the items' imbalance.
    ``schedule_kw`` go to :func:`schedule` (for benchmarks)."""
    if precision not in PRECISIONS:
        raise ValueError(f"precision: {precision!r} is not one of {', '.join(PRECISIONS)}")
    if not (isinstance(block, (int, np.integer)) and 1 <= block <= 65536):
        raise ValueError(f"block: {block!r} must be an integer in [1, 65536]")
    FT = np.float32 if precision == "float32" else np.float64
    pk = problem.pack()
    n, T = thetas.shape[0], problem.n_tasks
    R = n * T
    n_items, lanes, chunk, stride, qmax, low = schedule(R, int(block), refill, **schedule_kw)
    o_solved = np.zeros(R, dtype=np.bool_)
    o_steps = np.zeros(R, dtype=np.int64)
    o_path = np.zeros(R)
    o_ret = np.zeros(R)
    o_final = np.zeros((R, 4))
    o_lane_steps = np.zeros(n_items, dtype=np.int64)
    IT = np.int32 if precision == "float32" else np.int64
    gears = pk.model == MODEL_BICYCLE and pk.mp.shape[0] > 13
    get_kernel(fast, precision, pk.model, pk.net, pk.reward == REWARD_RICH, gears)(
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
        pk.n_state,
        pk.n_scratch,
        np.append(pk.rich, 1.0 if pk.reward == REWARD_RICH else 0.0).astype(FT),
        lanes,
        chunk,
        stride,
        qmax,
        low,
        o_solved,
        o_steps,
        o_path,
        o_ret,
        o_final,
        o_lane_steps,
    )
    res = EvalResult(
        solved=o_solved.reshape(n, T),
        steps=o_steps.reshape(n, T),
        path=o_path.reshape(n, T),
        ret=o_ret.reshape(n, T),
        final_state=o_final.reshape(n, T, 4),
    )
    return res, o_lane_steps
