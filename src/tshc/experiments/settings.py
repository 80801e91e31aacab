"""The experiments' settings, read from ``tshc/experiments/<name>.toml``: the one place they live
(``examples/<name>.toml`` is the same file, and ``tshc train`` runs it as it is)."""

from __future__ import annotations

import tomllib
from pathlib import Path
from typing import Any


def experiment_settings(name: str) -> dict:
    """The raw TOML of an experiment's settings."""
    with open(Path(__file__).with_name(f"{name}.toml"), "rb") as f:
        return tomllib.load(f)


def bicycle_paper_settings(raw: dict) -> dict[str, Any]:
    """What the paper fixes for Experiments 3 and 4 (tolerances in its units, ts, VVC, network, features and
    Algorithm 1's settings), as written in a bicycle experiment's TOML."""
    tol, tshc = raw["tolerance"], raw["tshc"]
    return {
        "eps_d_m": tol["distance"],
        "eps_psi_deg": tol["heading_deg"],
        "eps_v_kmh": tol["speed_kmh"],
        "ts_s": raw["model"]["params"]["ts"],
        "vvc": dict(raw["vvc"]),
        "layers": list(raw["network"]["layers"]),
        "features": raw["features"]["name"],
        "n_restarts": tshc["n_restarts"],
        "n_iter": tshc["n_iter"],
        "sigma": dict(tshc["sigma"]),
        "early_break": tshc["early_break"],
    }
