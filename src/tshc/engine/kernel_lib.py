"""The fixed numba code of every generated kernel module, as a real module (linted and type-checked).

:mod:`tshc.engine.codegen` copies the sections below (from a ``# section:`` line to the next) into each kernel
module, where ``FT``/``IT`` and the constants are the kernel's lane types and ``tanh_``/``sincos`` its elementary
functions (vectorised float64 or float32, or libm); here they are bound to the float64 versions so the module
imports and its functions run as they are. The generated modules, not this one, are what tshc compiles and runs.
"""

import math

import numpy as np
from numba import njit

from tshc.engine import fastmath as _fm64

FT = np.float64
IT = np.int64
ONE, HALF, PI, TWO_PI = FT(1.0), FT(0.5), FT(np.pi), FT(2.0 * np.pi)
INF, NEG_INF, ZERO, MINUS_ONE = FT(np.inf), FT(-np.inf), FT(0.0), FT(-1.0)
I0, I1 = IT(0), IT(1)
tanh_ = _fm64.tanh
sincos = _fm64.sincos

# section: elementary
tanh = tanh_


@njit(inline="always", error_model="numpy", nogil=True)
def sin(x):
    return sincos(x)[0]


@njit(inline="always", error_model="numpy", nogil=True)
def cos(x):
    return sincos(x)[1]


@njit(inline="always", error_model="numpy", nogil=True)
def sqrt(x):
    return math.sqrt(x)


@njit(inline="always", error_model="numpy", nogil=True)
def floor(x):
    return np.floor(x)


@njit(inline="always", error_model="numpy", nogil=True)
def wrap(e):
    return e - TWO_PI * np.floor((e + PI) / TWO_PI)


# section: networks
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
    return HALF + HALF * tanh_(HALF * a)


@njit(inline="always", error_model="numpy", nogil=True)
def accumulate(acc, W, wrow, X, xoff, n, B):
    for i in range(n):
        w = W[wrow + i]
        xi = X[xoff + i]
        for j in range(B):
            acc[j] += w[j] * xi[j]


@njit(inline="always", error_model="numpy", nogil=True)
def dense_out(W, off, X, xoff, n_in, n_out, hout):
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
    """LSTM with peepholes, gates i, f, g, o (tshc.problem.networks.RecurrentNet), then the tanh dense layer."""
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
    """GRU, gates r, z, n (tshc.problem.networks.RecurrentNet), then the tanh dense layer."""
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
        for q in range(2 * H):
            acc = gs[q]
            bq = W[bo + q]
            for j in range(B):
                acc[j] = bq[j]
            accumulate(acc, W, off + q * n_in, X, xoff, n_in, B)
            accumulate(acc, W, uo + q * H, hs, so, H, B)
        for k in range(H):
            rh = gs[3 * H + k]
            ar = gs[k]
            h = hs[so + k]
            for j in range(B):
                rh[j] = sigmoid(ar[j]) * h[j]
        for q in range(2 * H, 3 * H):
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


@njit(inline="always", error_model="numpy", nogil=True)
def end_step(j, ok, flag, r, J, run, steps, solved, alive, tgl, tm):
    """Steps 7-9 bookkeeping of one lane (reward r, F with t_goal, counters); returns 1 if the lane goes on."""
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


# section: noise
U64 = np.uint64
NZ_GOLDEN, NZ_M1, NZ_M2 = U64(0x9E3779B97F4A7C15), U64(0xBF58476D1CE4E5B9), U64(0x94D049BB133111EB)
NZ_ULP = 1.0 / 9007199254740992.0


@njit(inline="always", error_model="numpy", nogil=True)
def nz_mix(key, c):
    """splitmix64 of counter ``c`` in the stream ``key`` (wrapping uint64 arithmetic)."""
    z = key + (c + U64(1)) * NZ_GOLDEN
    z = (z ^ (z >> U64(30))) * NZ_M1
    z = (z ^ (z >> U64(27))) * NZ_M2
    return z ^ (z >> U64(31))


@njit(inline="always", error_model="numpy", nogil=True)
def nz_unit(key, c):
    return (np.float64(nz_mix(key, c) >> U64(11)) + 0.5) * NZ_ULP


@njit(inline="always", error_model="numpy", nogil=True)
def nz_draw(key, t, i, n, dist):
    """Noise of state ``i`` at step ``t``: standard normal (Box-Muller, libm) for dist 0, U(-1, 1) otherwise."""
    c = U64(2 * (t * n + i))
    u1 = nz_unit(key, c)
    u2 = nz_unit(key, c + U64(1))
    if dist == 0:
        return math.sqrt(-2.0 * math.log(u1)) * math.cos(2.0 * math.pi * u2)
    return 2.0 * u1 - 1.0
