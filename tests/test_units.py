"""One sign and unit convention for every file and message (docs/format.md, "Signs and units"): path lengths in
positive metres wherever a user reads them, the log's columns as documented, units in the robustness report's
keys, and the sigma record of the rule in use only."""

from __future__ import annotations

import copy
import dataclasses
import json
import math
import re
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from tshc.cli import cli
from tshc.files.config import load_config
from tshc.files.controller_file import (
    claimed_path_m,
    integrity_issues,
    problem_from_dict,
    read_controller,
    verify,
    write_controller,
)
from tshc.robust import final_errors
from tshc.search.algorithm import SIGMA_MODES, SigmaRule
from tshc.search.runner import run_tshc
from tshc.search.train import train

ROOT = Path(__file__).resolve().parents[1]
DATA = ROOT / "tests" / "data" / "export_c"
#: a default `tshc train` cut to seconds: 5 tasks (45 deg grid), 10 candidates per iteration
TINY = ("tasks.step_deg=45", "tshc.n=10")


# ----------------------------------------------------------------------------------------------- path lengths
def test_one_route_has_one_positive_path_in_every_file(turns_doc, tmp_path: Path) -> None:
    """The 90 deg turn of the session controller, driven from rest: its certified result, `tshc drive --json`,
    a one-leg route's route.json and an unperturbed robustness report give the same positive length in metres,
    and so do the lines printed for it."""
    ctrl = write_controller(tmp_path / "c.json", copy.deepcopy(turns_doc))
    certified = read_controller(ctrl)["tasks"][3]["result"]
    assert "path_length" not in certified
    want = certified["path_m"]
    assert want > 1.0  # a turn on the spot by 90 deg drives metres, not nothing

    runner = CliRunner()
    r = runner.invoke(cli, ["drive", str(ctrl), "--setpoint", "0,0,90", "--json"])
    assert r.exit_code == 0, r.output
    drive = json.loads(r.output)
    assert drive["task"] == 3 and "path_length" not in drive
    r = runner.invoke(cli, ["drive", str(ctrl), "--setpoint", "0,0,90"])
    assert r.exit_code == 0 and f"path {want:.2f} m" in r.output, r.output

    (tmp_path / "r.toml").write_text("[[setpoint]]\nx = 0.0\ny = 0.0\npsi_deg = 90.0\n")
    r = runner.invoke(cli, ["drive", str(ctrl), "--route", str(tmp_path / "r.toml"), "--out", str(tmp_path / "out")])
    assert r.exit_code == 0, r.output
    assert f"path {want:.2f} m; error" in r.output and f"path {want:.2f} m; wrote" in r.output
    route = json.loads((tmp_path / "out" / "route.json").read_text())
    assert route["legs"][0]["task"] == 3 and "path_length" not in route["legs"][0]

    (tmp_path / "s.toml").write_text("samples = 1\n")
    rep_path = tmp_path / "rob.json"
    args = ["verify", str(ctrl), "--robust", str(tmp_path / "s.toml"), "--no-figure", "--backend", "python"]
    r = runner.invoke(cli, [*args, "--report", str(rep_path)])
    assert r.exit_code == 0, r.output
    rob = json.loads(rep_path.read_text())["robustness"]["tasks"][3]
    assert rob["task"] == 3 and "mean_path_length" not in rob

    for got in (drive["path_m"], route["legs"][0]["path_m"], route["path_m"], rob["mean_path_m"]):
        assert got == pytest.approx(want, rel=1e-12, abs=0.0)
    # the worst final errors name their units
    assert list(rob["worst_final_error"]) == ["x_m", "y_m", "psi_rad", "v_mps", "distance_m"]
    assert rob["worst_final_error"]["psi_rad"] == pytest.approx(
        abs(math.remainder(certified["final_state"][2] - math.pi / 2, 2 * math.pi)), rel=1e-9
    )


@pytest.fixture(scope="module")
def tiny_run(tmp_path_factory) -> dict:
    """One `tshc train` of the default config cut to TINY, its progress lines and files."""
    out = tmp_path_factory.mktemp("units") / "run"
    spec = load_config(None, overrides=list(TINY))
    lines: list[str] = []
    outcome = train(spec, out, progress=lines.append)
    rows = [json.loads(ln) for ln in (out / "log.jsonl").read_text().splitlines() if ln.strip()]
    return {
        "spec": spec,
        "out": out,
        "lines": lines,
        "summary": json.loads((out / "summary.json").read_text()),
        "returned": outcome.summary,
        "doc": read_controller(out / "controller.json"),
        "rows": rows,
    }


def test_summary_best_path_is_the_terminal_one(tiny_run) -> None:
    """summary.json's best path is the positive length the last progress line shows; no summary key holds P."""
    s, last = tiny_run["summary"], tiny_run["lines"][-1]
    shown = re.search(r"\(path +([0-9.]+) m\)", last)
    assert shown is not None, last
    assert s["best_path_search_m"] > 0 and f"{s['best_path_search_m']:.2f}" == shown.group(1)
    assert "best_path_search" not in s
    assert s["best_path_search_m"] == tiny_run["rows"][-1]["best_so_far_path_m"]
    for r in s["restarts"]:
        assert set(r) == {"restart", "solved", "best_path_m"}
        assert (r["best_path_m"] is None) == (not r["solved"]) and (r["best_path_m"] is None or r["best_path_m"] > 0)
    # the certificate's per-task claims are positive too (float64 re-simulation)
    assert all(t["result"]["path_m"] >= 0 for t in tiny_run["doc"]["tasks"])


# ----------------------------------------------------------------------------------------------- log.jsonl
def documented_log_columns() -> list[tuple[str, str, str]]:
    """(column, unit, written by) of the log.jsonl table in docs/format.md, in order; a row naming two columns
    gives both."""
    text = (ROOT / "docs" / "format.md").read_text(encoding="utf-8")
    section = text.split("### `log.jsonl`", 1)[1].split("\n### ", 1)[0]
    out = []
    for line in section.splitlines():
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        if len(cells) != 5 or cells[0] in ("column", "---"):
            continue
        for name in re.findall(r"`([a-z_]+)`", cells[0]):
            out.append((name, cells[1], cells[4]))
    return out


def test_log_columns_are_the_documented_ones(tiny_run) -> None:
    """Every column of a `tshc train` log row, and of any run's row, is in the table of docs/format.md in the
    table's order, with a unit; the documented signs and kinds hold on the real rows."""
    doc = documented_log_columns()
    assert all(unit for _, unit, _ in doc)
    rows = tiny_run["rows"]
    assert [list(r) for r in rows] == [[c for c, _, w in doc if w in ("all", "train")]] * len(rows)
    spec = tiny_run["spec"]
    one = dataclasses.replace(spec.tshc, n_restarts=1, n_iter=1)
    res = run_tshc(spec.problem, one, seed=0, precision=spec.precision, report=False)
    assert list(res.history[0]) == [c for c, _, w in doc if w == "all"]
    # cumulative wall time, per-iteration rollout steps summing to the run's total, metres >= 0
    walls = [r["wall_time_s"] for r in rows]
    assert walls == sorted(walls) and walls[0] > 0
    assert sum(r["iteration_rollout_steps"] for r in rows) == tiny_run["summary"]["rollout_steps"]
    assert all(r["best_path_m"] is None or r["best_path_m"] >= 0 for r in rows)
    assert all(r["best_so_far_path_m"] is None or r["best_so_far_path_m"] >= 0 for r in rows)


# ----------------------------------------------------------------------------------------------- sigma record
SIGMA_KEYS = {
    "constant": ["mode", "value"],
    "random": ["mode", "lo", "hi", "per"],
    "log_random": ["mode", "lo", "hi", "per"],
    "adaptive": ["mode", "beta", "sigma_min", "sigma_max"],
}


@pytest.mark.parametrize("mode", SIGMA_MODES)
def test_sigma_record_holds_what_its_rule_uses(mode: str) -> None:
    rule = SigmaRule(mode=mode)
    d = rule.to_dict()
    assert list(d) == SIGMA_KEYS[mode]
    assert SigmaRule.from_dict(json.loads(json.dumps(d))) == rule


def test_files_record_the_sigma_rule_in_use(tiny_run) -> None:
    """The default config's U[10, 1000] per iteration: summary.json and the controller's training record say
    that, and nothing of the adaptive rule (beta, sigma_min, sigma_max)."""
    want = {"mode": "random", "lo": 10.0, "hi": 1000.0, "per": "iteration"}
    assert tiny_run["summary"]["tshc"]["sigma"] == want
    assert tiny_run["doc"]["training"]["config"]["tshc"]["sigma"] == want


# ----------------------------------------------------------------------------------------------- reading P files
def test_a_file_that_records_p_still_reads_and_verifies() -> None:
    """tests/data/export_c/exp4.json records `path_length` (P): it reads with its hashes intact, claims the
    positive length, verifies, and an edit of that claim is reported under its own key."""
    doc = read_controller(DATA / "exp4.json", check_hash=True)
    r = doc["tasks"][0]["result"]
    assert r["path_length"] < 0 and claimed_path_m(r) == -r["path_length"]
    assert integrity_issues(doc) == [] and verify(doc, backend="python") == []
    bad = copy.deepcopy(doc)
    bad["tasks"][0]["result"]["path_length"] *= 1 + 1e-5  # beyond the reference rule's 1e-6
    assert [s.split("=")[0] for s in verify(bad, backend="python")] == ["tasks[0]: claims path_length"]


def test_path_claims_are_checked() -> None:
    doc = read_controller(DATA / "exp4.json")
    both = copy.deepcopy(doc)
    both["tasks"][0]["result"]["path_m"] = 16.0
    with pytest.raises(ValueError, match=r"^tasks\[0\]\.result: unknown key\(s\) \['path_length'\]"):
        problem_from_dict(both)
    neg = copy.deepcopy(doc)
    neg["tasks"][0]["result"]["path_m"] = neg["tasks"][0]["result"].pop("path_length")  # P under the metres key
    with pytest.raises(
        ValueError, match=r"^tasks\[0\]\.result\.path_m: -16\.27\d* must be a driven path length >= 0 m"
    ):
        problem_from_dict(neg)


def test_error_keys_carry_the_units_the_plant_declares() -> None:
    """The cart-pole declares no unit for x, x_dot, theta_dot (documented in docs/format.md); theta is an angle."""
    problem, _ = problem_from_dict(read_controller(DATA / "cartpole.json"))
    task = problem.tasks[0]
    errs = final_errors(problem, task, np.array(task.goal) + [0.5, -0.25, 2 * math.pi + 0.125, 1.0])
    assert errs == pytest.approx({"x": 0.5, "x_dot": 0.25, "theta_rad": 0.125, "theta_dot": 1.0}, rel=1e-12)
