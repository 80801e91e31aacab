"""Vectorisable float64 elementary functions for the SIMD rollout kernel.

numba from PyPI has no SVML, so a loop that calls ``math.tanh``/``sin``/``cos``/``tan`` is never vectorised.
These replacements use only arithmetic, ``floor``, integer bit tests and selects, which LLVM vectorises; they are
accurate to about one unit in the last place (tests hold them to 4e-16 relative against libm), so a rollout through
them matches the libm-based plain-Python reference to ~1e-12 over thousands of steps.

- ``tanh(x) = expm1(2|x|) / (expm1(2|x|) + 2)`` with ``|x|`` clamped at 20 (tanh(20) rounds to 1 exactly);
  ``expm1`` by Cody-Waite reduction ``y = k ln2 + r`` and a degree-13 Taylor polynomial, ``2^k`` built from
  the bits of ``k`` (exact powers of two).
- ``sin``/``cos``: reduction by pi/2 in three parts (exact for |x| < 2^20 quadrants) and fdlibm's minimax kernels
  on [-pi/4, pi/4].
"""

from __future__ import annotations

import numpy as np
from numba import njit

from tshc.engine._numba_setup import WIDE_VECTORS  # noqa: F401  (must run before any @njit)

INV_LN2 = 1.4426950408889634
LN2_HI = 6.93147180369123816490e-01  # upper bits of ln 2 (fdlibm), k * LN2_HI exact for |k| < 2^11
LN2_LO = 1.90821492927058770002e-10
TWO_OVER_PI = 0.6366197723675814
PIO2_1 = 1.57079632673412561417e00  # pi/2 in three parts (fdlibm)
PIO2_2 = 6.07710050630396597660e-11
PIO2_3 = 2.02226624879595063154e-21

S1, S2, S3 = -1.66666666666666324348e-01, 8.33333333332248946124e-03, -1.98412698298579493134e-04
S4, S5, S6 = 2.75573137070700676789e-06, -2.50507602534068634195e-08, 1.58969099521155010221e-10
C1, C2, C3 = 4.16666666666666019037e-02, -1.38888888888741095749e-03, 2.48015872894767294178e-05
C4, C5, C6 = -2.75573143513906633035e-07, 2.08757232129817482790e-09, -1.13596475577881948265e-11

# 1/k! for the expm1 polynomial
E2, E3, E4, E5, E6, E7 = 1 / 2, 1 / 6, 1 / 24, 1 / 120, 1 / 720, 1 / 5040
E8, E9, E10, E11, E12, E13 = 1 / 40320, 1 / 362880, 1 / 3628800, 1 / 39916800, 1 / 479001600, 1 / 6227020800


@njit(inline="always", error_model="numpy")
def expm1_pos(y: float) -> float:
    """``exp(y) - 1`` for ``0 <= y <= 40``."""
    k = np.int64(y * INV_LN2 + 0.5)
    kf = np.float64(k)
    r = (y - kf * LN2_HI) - kf * LN2_LO
    p = E13
    p = p * r + E12
    p = p * r + E11
    p = p * r + E10
    p = p * r + E9
    p = p * r + E8
    p = p * r + E7
    p = p * r + E6
    p = p * r + E5
    p = p * r + E4
    p = p * r + E3
    p = p * r + E2
    er = r + r * r * p
    two_k = 2.0 if (k & 1) else 1.0
    two_k *= 4.0 if (k & 2) else 1.0
    two_k *= 16.0 if (k & 4) else 1.0
    two_k *= 256.0 if (k & 8) else 1.0
    two_k *= 65536.0 if (k & 16) else 1.0
    two_k *= 4294967296.0 if (k & 32) else 1.0
    return two_k * er + (two_k - 1.0)


@njit(inline="always", error_model="numpy")
def tanh(x: float) -> float:
    a = abs(x)
    a = 20.0 if a >= 20.0 else a  # keeps NaN a NaN
    em = expm1_pos(2.0 * a)
    t = em / (em + 2.0)
    return t if x >= 0.0 else -t


@njit(inline="always", error_model="numpy")
def _kernel_sin(x: float) -> float:
    z = x * x
    v = z * x
    r = S2 + z * (S3 + z * (S4 + z * (S5 + z * S6)))
    return x + v * (S1 + z * r)


@njit(inline="always", error_model="numpy")
def _kernel_cos(x: float) -> float:
    z = x * x
    r = z * (C1 + z * (C2 + z * (C3 + z * (C4 + z * (C5 + z * C6)))))
    hz = 0.5 * z
    w = 1.0 - hz
    return w + (((1.0 - w) - hz) + z * r)


@njit(inline="always", error_model="numpy")
def sincos(x: float) -> tuple[float, float]:
    """``(sin x, cos x)`` for |x| up to ~1e6."""
    kf = np.floor(x * TWO_OVER_PI + 0.5)
    k = np.int64(kf)
    r = ((x - kf * PIO2_1) - kf * PIO2_2) - kf * PIO2_3
    s = _kernel_sin(r)
    c = _kernel_cos(r)
    swap = (k & 1) != 0
    ss = c if swap else s
    cc = s if swap else c
    sin_x = -ss if (k & 2) != 0 else ss
    cos_x = -cc if ((k + 1) & 2) != 0 else cc
    return sin_x, cos_x


# numpy twins: the same IEEE operations in the same order, so a vectorised numpy rollout written with them gives
# the numba kernel's results bit for bit (elementwise +, -, *, /, floor and integer ops are exactly rounded in both).
def np_expm1_pos(y: np.ndarray) -> np.ndarray:
    with np.errstate(invalid="ignore"):
        k = (y * INV_LN2 + 0.5).astype(np.int64)
    kf = k.astype(np.float64)
    r = (y - kf * LN2_HI) - kf * LN2_LO
    p = np.full_like(r, E13)
    for c in (E12, E11, E10, E9, E8, E7, E6, E5, E4, E3, E2):
        p = p * r + c
    er = r + r * r * p
    two_k = np.where((k & 1) != 0, 2.0, 1.0)
    for bit, f in ((2, 4.0), (4, 16.0), (8, 256.0), (16, 65536.0), (32, 4294967296.0)):
        two_k = two_k * np.where((k & bit) != 0, f, 1.0)
    return two_k * er + (two_k - 1.0)


def np_tanh(x: np.ndarray) -> np.ndarray:
    a = np.abs(x)
    a = np.where(a >= 20.0, 20.0, a)
    em = np_expm1_pos(2.0 * a)
    t = em / (em + 2.0)
    return np.where(x >= 0.0, t, -t)


def np_sincos(x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    kf = np.floor(x * TWO_OVER_PI + 0.5)
    with np.errstate(invalid="ignore"):
        k = kf.astype(np.int64)
    r = ((x - kf * PIO2_1) - kf * PIO2_2) - kf * PIO2_3
    z = r * r
    v = z * r
    s = r + v * (S1 + z * (S2 + z * (S3 + z * (S4 + z * (S5 + z * S6)))))
    rc = z * (C1 + z * (C2 + z * (C3 + z * (C4 + z * (C5 + z * C6)))))
    hz = 0.5 * z
    w = 1.0 - hz
    c = w + (((1.0 - w) - hz) + z * rc)
    swap = (k & 1) != 0
    ss = np.where(swap, c, s)
    cc = np.where(swap, s, c)
    return np.where((k & 2) != 0, -ss, ss), np.where(((k + 1) & 2) != 0, -cc, cc)
