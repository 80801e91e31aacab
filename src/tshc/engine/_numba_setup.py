"""Numba target settings for the rollout kernels; imported before any ``@njit`` of tshc is created.

numba creates its CPU target machine when the first jitted function is declared, so this must run first.
"""

from __future__ import annotations

import os

import llvmlite.binding as llvm
import numba


def _prefer_512_bit_vectors() -> bool:
    """On AVX-512 hosts LLVM still prefers 256-bit vectors (the ``prefer-256-bit`` tuning); lifting it makes
    the lane loops 16 (float32) or 8 (float64) wide: measured +26% / +12% throughput here, same bits (no fast-math
    flags, so vector width changes no result). Applies to the process's numba target, only if the user has not set
    ``NUMBA_CPU_FEATURES`` and only before numba's first compilation; ``TSHC_NUMBA_KEEP_256=1`` opts out."""
    # numba.config sets its attributes at import time from the environment: mypy cannot see them.
    if numba.config.CPU_FEATURES is not None or os.environ.get("TSHC_NUMBA_KEEP_256") == "1":  # type: ignore[attr-defined]
        return False
    features = llvm.get_host_cpu_features()
    if not features.get("avx512f", False):
        return False
    numba.config.CPU_FEATURES = features.flatten() + ",-prefer-256-bit"  # type: ignore[attr-defined]
    return True


WIDE_VECTORS = _prefer_512_bit_vectors()


# The step loop touches ~30 lane arrays; LLVM's default limits on runtime alias checks (8, or 128 with a pragma)
# make it give up vectorising that loop ("too many memory checks needed"). Raising them only allows more loop
# versioning; it changes no result.
llvm.set_option("", "-vectorize-memory-check-threshold=4096")
llvm.set_option("", "-runtime-memory-check-threshold=4096")
