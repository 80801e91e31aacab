"""Vectorisable float32 elementary functions for the float32 search kernel (numba) and their numpy twins.

Same construction as :mod:`tshc.engine.fastmath`, sized for single precision: ``tanh`` through ``expm1`` with a
degree-7 Taylor polynomial after Cody-Waite reduction (|x| clamped at 9, where tanh rounds to 1 in float32),
``sin``/``cos`` with Cephes' single-precision kernels after a three-part reduction by pi/2. Every constant is a
float32, so no operation is silently widened to float64, and the numpy twins repeat the same float32 operations
in the same order: a numpy rollout written with them gives the float32 kernel's bits.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from tshc.engine._numba_setup import WIDE_VECTORS  # noqa: F401  (must run before any @njit)

F = np.float32
I = np.int32

ZERO, HALF, ONE, TWO = F(0.0), F(0.5), F(1.0), F(2.0)
CLAMP = F(9.0)
INV_LN2 = F(1.4426950408889634)
LN2_HI = F(0.693145751953125)  # 0x3f317200: k * LN2_HI exact for |k| < 2^8
LN2_LO = F(1.428606765330187e-06)
E2, E3, E4, E5, E6, E7 = F(1 / 2), F(1 / 6), F(1 / 24), F(1 / 120), F(1 / 720), F(1 / 5040)
P2, P4, P16, P256, P65536 = F(2.0), F(4.0), F(16.0), F(256.0), F(65536.0)
B1, B2, B4, B8, B16 = I(1), I(2), I(4), I(8), I(16)
IZERO = I(0)

TWO_OVER_PI = F(0.6366197723675814)
PIO2_1 = F(1.5703125)  # pi/2 in three float32 parts (Cephes)
PIO2_2 = F(4.837512969970703125e-4)
PIO2_3 = F(7.54978995489188216e-8)
S1, S2, S3 = F(-1.6666654611e-1), F(8.3321608736e-3), F(-1.9515295891e-4)
C1, C2, C3 = F(4.166664568298827e-2), F(-1.388731625493765e-3), F(2.443315711809948e-5)


@njit(inline="always", error_model="numpy")
def expm1_pos(y):
    """``exp(y) - 1`` for ``0 <= y <= 18`` in float32."""
    k = I(y * INV_LN2 + HALF)
    kf = F(k)
    r = (y - kf * LN2_HI) - kf * LN2_LO
    p = E7
    p = p * r + E6
    p = p * r + E5
    p = p * r + E4
    p = p * r + E3
    p = p * r + E2
    er = r + r * r * p
    two_k = P2 if (k & B1) != IZERO else ONE
    two_k *= P4 if (k & B2) != IZERO else ONE
    two_k *= P16 if (k & B4) != IZERO else ONE
    two_k *= P256 if (k & B8) != IZERO else ONE
    two_k *= P65536 if (k & B16) != IZERO else ONE
    return two_k * er + (two_k - ONE)


@njit(inline="always", error_model="numpy")
def tanh(x):
    a = abs(x)
    a = CLAMP if a >= CLAMP else a  # keeps NaN a NaN
    em = expm1_pos(TWO * a)
    t = em / (em + TWO)
    return t if x >= ZERO else -t


@njit(inline="always", error_model="numpy")
def sincos(x):
    """``(sin x, cos x)`` in float32 for |x| up to ~1e4."""
    kf = np.floor(x * TWO_OVER_PI + HALF)
    k = I(kf)
    r = ((x - kf * PIO2_1) - kf * PIO2_2) - kf * PIO2_3
    z = r * r
    s = ((S3 * z + S2) * z + S1) * z * r + r
    c = ((C3 * z + C2) * z + C1) * z * z - HALF * z + ONE
    swap = (k & B1) != IZERO
    ss = c if swap else s
    cc = s if swap else c
    sin_x = -ss if (k & B2) != IZERO else ss
    cos_x = -cc if ((k + B1) & B2) != IZERO else cc
    return sin_x, cos_x


def np_expm1_pos(y: np.ndarray) -> np.ndarray:
    with np.errstate(invalid="ignore"):
        k = (y * INV_LN2 + HALF).astype(I)
    kf = k.astype(F)
    r = (y - kf * LN2_HI) - kf * LN2_LO
    p = np.full_like(r, E7)
    for c in (E6, E5, E4, E3, E2):
        p = p * r + c
    er = r + r * r * p
    two_k = np.where((k & B1) != 0, P2, ONE)
    for bit, f in ((B2, P4), (B4, P16), (B8, P256), (B16, P65536)):
        two_k = two_k * np.where((k & bit) != 0, f, ONE)
    return two_k * er + (two_k - ONE)


def np_tanh(x: np.ndarray) -> np.ndarray:
    a = np.abs(x)
    a = np.where(a >= CLAMP, CLAMP, a)
    em = np_expm1_pos(TWO * a)
    t = em / (em + TWO)
    return np.where(x >= ZERO, t, -t)


def np_sincos(x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    kf = np.floor(x * TWO_OVER_PI + HALF)
    with np.errstate(invalid="ignore"):
        k = kf.astype(I)
    r = ((x - kf * PIO2_1) - kf * PIO2_2) - kf * PIO2_3
    z = r * r
    s = ((S3 * z + S2) * z + S1) * z * r + r
    c = ((C3 * z + C2) * z + C1) * z * z - HALF * z + ONE
    swap = (k & B1) != 0
    ss = np.where(swap, c, s)
    cc = np.where(swap, s, c)
    return np.where((k & B2) != 0, -ss, ss), np.where(((k + B1) & B2) != 0, -cc, cc)
