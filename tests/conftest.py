"""Shared test fixtures."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

REPO_ROOT = Path(__file__).resolve().parents[1]
#: SPEC 9 reference data: ``../shared/reference/`` next to the repository root (or ``shared/`` inside it, as
#: on a machine that receives a copy of the working tree).
GOLDEN_CANDIDATES = (
    REPO_ROOT.parent / "shared" / "reference" / "golden_results.json",
    REPO_ROOT / "shared" / "reference" / "golden_results.json",
)


def _reference_file(name: str) -> Path:
    for root in (REPO_ROOT.parent / "shared" / "reference", REPO_ROOT / "shared" / "reference"):
        if (root / name).is_file():
            return root / name
    pytest.skip(f"reference data missing: {name} is in neither ../shared/reference nor shared/reference")


@pytest.fixture(scope="session")
def reeds_shepp_exp3() -> list[tuple[float, float]]:
    """SPEC 9: (psi_goal_deg, shortest Reeds-Shepp length [m]) for each Experiment 3 task."""
    rows = []
    for line in _reference_file("reeds_shepp_exp3_delta35.csv").read_text().splitlines():
        if line.strip() and not line.startswith("#"):
            a, b = line.split(",")
            rows.append((float(a), float(b)))
    return rows


@pytest.fixture(scope="session")
def golden_path() -> Path:
    """Path of ``golden_results.json`` (SPEC 9); skips the test when the reference data is not available."""
    for p in GOLDEN_CANDIDATES:
        if p.is_file():
            return p
    pytest.skip("reference data missing: none of " + ", ".join(str(p) for p in GOLDEN_CANDIDATES) + " exists")


@pytest.fixture(scope="session")
def golden_doc(golden_path: Path) -> dict:
    """The parsed ``golden_results.json`` (``{"about": ..., "cases": [...]}``)."""
    with open(golden_path, encoding="utf-8") as f:
        return json.load(f)
