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
