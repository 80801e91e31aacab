"""The built-in plants through the plant seam give the hand-written kernels' results bit for bit.

``data/bitid_hashes.json`` holds sha256 digests of solved, steps, path, return and final state for every case of
``bitid_cases.py`` (both plants; MLP, LSTM, GRU; sparse and rich rewards; VVCs; gears; float64 and float32),
recorded with the hand-written kernels the generated ones replaced. Two cases run by default, all with -m slow.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).parent))
from bitid_cases import cases, digest, thetas  # noqa: E402

from tshc.engine import evaluate  # noqa: E402

HASHES = json.loads((Path(__file__).parent / "data" / "bitid_hashes.json").read_text())
FAST = {"bicycle-mlp-steer-cm/float64", "cartpole-mlp/float64", "bicycle-mlp-steer-cm/float32"}


@pytest.mark.parametrize("key", [k if k in FAST else pytest.param(k, marks=pytest.mark.slow) for k in sorted(HASHES)])
def test_builtin_results_unchanged(key: str) -> None:
    name, precision = key.split("/")
    prob = cases()[name]
    assert digest(evaluate(prob, thetas(prob), "numba", precision)) == HASHES[key]
