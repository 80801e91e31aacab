"""Shared test fixtures."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

REPO_ROOT = Path(__file__).resolve().parents[1]
#: reference data carried by the repository (provenance: tests/data/README.md)
DATA = REPO_ROOT / "tests" / "data"
GOLDEN_CANDIDATES = (DATA / "golden_results.json",)


def _reference_file(name: str) -> Path:
    return DATA / name


@pytest.fixture(scope="session")
def reeds_shepp_exp3() -> list[tuple[float, float]]:
    """(psi_goal_deg, shortest Reeds-Shepp length [m]) for each Experiment 3 task (tests/data/README.md)."""
    rows = []
    for line in _reference_file("reeds_shepp_exp3_delta35.csv").read_text().splitlines():
        if line.strip() and not line.startswith("#"):
            a, b = line.split(",")
            rows.append((float(a), float(b)))
    return rows


@pytest.fixture(scope="session")
def golden_path() -> Path:
    """Path of ``golden_results.json`` (tests/data/README.md)."""
    return GOLDEN_CANDIDATES[0]


@pytest.fixture(scope="session")
def golden_doc(golden_path: Path) -> dict:
    """The parsed ``golden_results.json`` (``{"about": ..., "cases": [...]}``)."""
    with open(golden_path, encoding="utf-8") as f:
        return json.load(f)


@pytest.fixture(scope="session")
def turns_doc() -> dict:
    """A controller file trained once per test session on turns on the spot by 0, 30, 60 and 90 deg
    (Experiment 3's problem, TSHC with a float64 search, about 10 s); tests take deep copies."""
    from tshc.experiments import exp3
    from tshc.files.controller_file import controller_dict
    from tshc.search.runner import run_tshc

    prob = exp3.build_problem(psi_goal_deg=[0.0, 30.0, 60.0, 90.0], t_max=2000)
    res = run_tshc(prob, exp3.build_config(n=100, n_restarts=1, n_iter=20, early_break=True), seed=0)
    assert res.n_solved == 4, "the fixture's training run no longer solves its 4 tasks"
    return controller_dict(prob, res.theta)
