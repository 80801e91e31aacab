"""Experiment 6 pieces: the Reeds-Shepp lower bound against the stored table, direction changes by hand, and a
tiny end-to-end run (slow)."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from tshc.experiments import exp6

DATA = Path(__file__).parent / "data" / "reeds_shepp_exp3_delta35.csv"


def test_reeds_shepp_length_matches_the_stored_table() -> None:
    pytest.importorskip("rsplan")
    rows = np.loadtxt(DATA, delimiter=",", comments="#")
    r_min = 3.5 / math.tan(math.radians(35.0))
    for psi_deg, length in rows[::10]:
        assert exp6.reeds_shepp_length((0.0, 0.0, 0.0), (0.0, 0.0, math.radians(psi_deg)), r_min) == pytest.approx(
            length, abs=1e-4
        )
    # a straight drive is its own shortest path; a lateral shift costs more than the shift itself
    assert exp6.reeds_shepp_length((0, 0, 0), (7.0, 0, 0), r_min) == pytest.approx(7.0, abs=1e-9)
    assert exp6.reeds_shepp_length((0, 0, 0), (0.0, 1.0, 0), r_min) > 1.0


def test_direction_changes_by_hand() -> None:
    v = np.array([0.0, 0.5, 1.0, 0.0, -0.3, -0.2, 0.0, 0.0, 0.4, -0.1])
    assert exp6.direction_changes(v) == 3  # +, -, +, -
    assert exp6.direction_changes(np.zeros(5)) == 0


def test_build_problem_sizes() -> None:
    p = exp6.build_problem("parallel")
    assert p.n_tasks == 75 and p.has_obstacles and p.network.layers == exp6.LAYERS


@pytest.mark.slow
def test_tiny_exp6_run_writes_a_verified_certificate(tmp_path) -> None:
    pytest.importorskip("rsplan")
    s = exp6.reproduce(tmp_path, budget_s=5, n=8, scenarios=("bay",), nx=2, ny=1, t_max=200, figures=False)
    b = s["scenarios"]["bay"]
    assert b["tasks"] == 6 and b["verify_ok"]
    doc = json.loads((tmp_path / "bay" / "controller.json").read_text())
    assert all("clearance" in t["result"] and t["obstacles"] for t in doc["tasks"])
