"""One option vocabulary on every command: the spellings --help shows and the further spellings the command line
accepts, ``--out`` / ``--overwrite`` on everything that writes, ``--quiet``, and errors that name the option that
was wrong. The table of docs/usage.md ("Options every command spells the same") is checked against the commands."""

from __future__ import annotations

import json
import re
import shutil
from pathlib import Path

import click
import pytest
from click.testing import CliRunner

from tshc.cli import cli

REPO = Path(__file__).resolve().parents[1]
#: recorded controller files (tests/data/export_c): Experiment 4's one 180 deg turn, Experiment 3's 19 headings
EXP4 = REPO / "tests" / "data" / "export_c" / "exp4.json"
EXP3 = REPO / "tests" / "data" / "export_c" / "exp3.json"


def _commands(group: click.Group = cli, prefix: str = "") -> dict[str, click.Command]:
    """Every leaf command by its full name, e.g. ``reproduce exp4``."""
    out: dict[str, click.Command] = {}
    for name, cmd in group.commands.items():
        full = f"{prefix}{name}"
        if isinstance(cmd, click.Group):
            out.update(_commands(cmd, full + " "))
        else:
            out[full] = cmd
    return out


def _run(*args: str) -> click.testing.Result:
    return CliRunner().invoke(cli, list(args))


# ---------------------------------------------------------------------------------------------- spellings
def test_the_vocabulary_table_of_usage_md_is_what_the_commands_offer() -> None:
    """Each row: an option, what it means, and exactly the commands that have it."""
    text = (REPO / "docs" / "usage.md").read_text(encoding="utf-8")
    section = text.split("\n## Options every command spells the same\n", 1)[1].split("\n#", 1)[0]
    rows = [ln for ln in section.splitlines() if ln.startswith("| `--")]
    assert len(rows) == 8
    commands = _commands()
    for row in rows:
        cells = [c.strip() for c in row.strip("|").split("|")]
        opt = cells[0].split("`")[1]
        listed = {c.strip().strip("`") for c in cells[2].split(",")}
        have = {name for name, cmd in commands.items() if any(opt in p.opts for p in cmd.params)}
        assert listed == have, (opt, sorted(listed ^ have))


def test_a_second_spelling_is_accepted_and_left_out_of_help() -> None:
    from tshc.cli.options import AliasOption

    aliases = {
        "verify": {"--report": "--out", "--no-figure": "--no-figures"},
        "reproduce exp1": {"--budget": "--budget-rollouts"},
        "reproduce exp2": {"--no-figure": "--no-figures"},
    }
    commands = _commands()
    for name, spelled in aliases.items():
        shown = _run(*name.split(), "--help").output
        for alias, primary in spelled.items():
            opt = next(p for p in commands[name].params if primary in p.opts)
            assert isinstance(opt, AliasOption) and alias in opt.opts
            assert re.search(rf"{primary}\b", shown) and not re.search(rf"{alias}(?![-\w])", shown), (name, alias)
    # the other spelling reaches the same option, and the error names it by its first spelling
    r = _run("reproduce", "exp1", "--out", "x", "--budget", "0")
    assert r.exit_code == 2 and "Invalid value for '--budget-rollouts': 0 is not in the range x>=1." in r.output


def test_verify_writes_its_report_where_out_or_report_says(tmp_path: Path) -> None:
    ctrl = tmp_path / "exp4.json"
    shutil.copyfile(EXP4, ctrl)
    spec = tmp_path / "r.toml"
    spec.write_text('samples = 2\nseed = 0\n[initial]\ndist = "uniform"\nx = 0.01\n')
    base = ["verify", str(ctrl), "--backend", "python", "--robust", str(spec)]
    r = _run(*base, "--report", str(tmp_path / "a.json"), "--no-figure", "--quiet")
    assert r.exit_code == 0, r.output
    lines = r.output.splitlines()
    assert [ln.split(":")[0] for ln in lines] == [str(ctrl), "robustness", f"wrote {tmp_path / 'a.json'}"]
    assert lines[1].startswith("robustness: ") and "perturbed rollouts solved" in lines[1]
    assert json.loads((tmp_path / "a.json").read_text())["robustness"]["total"]["rollouts"] == 2
    assert not (tmp_path / "a.png").exists()
    # an existing report is kept unless --overwrite, refused before any re-simulation
    (tmp_path / "b.json").write_text("mine\n")
    r = _run(*base, "--out", str(tmp_path / "b.json"), "--no-figures")
    assert r.exit_code == 2 and f"{tmp_path / 'b.json'} already exists; pass --overwrite to replace it" in r.output
    assert "re-simulated" not in r.output and (tmp_path / "b.json").read_text() == "mine\n"
    r = _run(*base, "--out", str(tmp_path / "b.json"), "--no-figures", "--overwrite", "--quiet")
    assert r.exit_code == 0 and json.loads((tmp_path / "b.json").read_text())["format"] == "tshc-robustness/1"
    # without --robust there is no report: --out is refused, not ignored
    r = _run("verify", str(ctrl), "--out", str(tmp_path / "c.json"))
    assert r.exit_code == 2 and "Invalid value for '--out': applies to --robust only" in r.output


# ---------------------------------------------------------------------------------------------- --out, --overwrite
def test_plot_refuses_existing_figures_without_overwrite(tmp_path: Path) -> None:
    pytest.importorskip("matplotlib")
    run, figs = tmp_path / "run", tmp_path / "figs"
    run.mkdir()
    figs.mkdir()
    shutil.copyfile(EXP4, run / "controller.json")
    (figs / "trajectories.png").write_bytes(b"mine")
    r = _run("plot", str(run), "--out", str(figs))
    assert r.exit_code == 2
    assert f"Invalid value for '--out': {figs / 'trajectories.png'} already exists; pass --overwrite" in r.output
    assert (figs / "trajectories.png").read_bytes() == b"mine"
    assert sorted(p.name for p in figs.iterdir()) == ["trajectories.png"]
    r = _run("plot", str(run), "--out", str(figs), "--overwrite", "--quiet")
    assert r.exit_code == 0, r.output
    assert r.output == f"wrote 3 figures into {figs}\n"
    assert (figs / "trajectories.png").read_bytes()[:4] == b"\x89PNG"
    assert sorted(p.name for p in figs.iterdir()) == ["longest_task.png", "time_series.png", "trajectories.png"]


def test_drive_out_is_for_routes_and_refuses_an_existing_route(tmp_path: Path) -> None:
    pytest.importorskip("matplotlib")
    out = tmp_path / "d"
    r = _run("drive", str(EXP3), "--setpoint", "0,0,0", "--out", str(out))
    assert r.exit_code == 2 and "Invalid value for '--out': applies to --route only" in r.output
    assert not out.exists()
    route = tmp_path / "r.toml"
    route.write_text("[[setpoint]]\nx = 0.0\ny = 0.0\npsi_deg = 0.0\n")
    out.mkdir()
    (out / "route.json").write_text("mine\n")
    r = _run("drive", str(EXP3), "--route", str(route), "--out", str(out))
    assert r.exit_code == 2 and f"{out / 'route.json'} already exists; pass --overwrite to replace it" in r.output
    assert (out / "route.json").read_text() == "mine\n" and not (out / "route.png").exists()
    r = _run("drive", str(EXP3), "--route", str(route), "--out", str(out), "--overwrite", "--quiet")
    assert r.exit_code == 0, r.output
    assert r.output.startswith("route: 1/1 legs solved in ") and r.output.count("\n") == 1
    assert json.loads((out / "route.json").read_text())["legs_solved"] == 1
    # options a route does not use are refused, not ignored
    r = _run("drive", str(EXP3), "--route", str(route), "--weights", "1,1,1")
    assert r.exit_code == 2 and "leave out --setpoint, --start, --obstacles, --weights and --no-strict" in r.output


def test_reproduce_without_resume_refuses_the_files_of_a_run(tmp_path: Path) -> None:
    (tmp_path / "grid_kin").mkdir()
    r = _run("reproduce", "exp5", "--out", str(tmp_path), "--parts", "grid", "--no-figures", "--n", "2")
    assert r.exit_code == 2
    assert f"{tmp_path / 'grid_kin'} already exists; pass --overwrite to replace it" in r.output
    assert sorted(p.name for p in tmp_path.iterdir()) == ["grid_kin"]
    (tmp_path / "summary.json").write_text("{}\n")
    r = _run("reproduce", "exp5", "--out", str(tmp_path), "--parts", "grid", "--no-figures", "--n", "2")
    assert r.exit_code == 2 and "Invalid value for '--out': " in r.output
    both = f"{tmp_path / 'summary.json'}, {tmp_path / 'grid_kin'}"
    assert f"{both} already exist; pass --overwrite to replace them" in r.output
    # an interrupted exp4 (its checkpoint, no controller.json) is continued or replaced, never started over
    ck = tmp_path / "e4" / "checkpoint.json"
    ck.parent.mkdir()
    ck.write_text("{}\n")
    r = _run("reproduce", "exp4", "--out", str(ck.parent), "--n", "2")
    assert r.exit_code == 2
    assert f"{ck} already exists (an interrupted run); pass --resume to continue it or --overwrite" in r.output
    assert ck.read_text() == "{}\n" and sorted(p.name for p in ck.parent.iterdir()) == ["checkpoint.json"]
    # so is an exp2 study that was running (its log, no controller.json yet)
    log = tmp_path / "e2" / "b" / "log.jsonl"
    log.parent.mkdir(parents=True)
    log.write_text("{}\n")
    r = _run("reproduce", "exp2", "--out", str(tmp_path / "e2"), "--studies", "b", "--no-figures", "--iterations", "1")
    assert r.exit_code == 2 and f"{log} already exists (an interrupted run); pass --resume" in r.output
    assert log.read_text() == "{}\n" and sorted(p.name for p in log.parent.iterdir()) == ["log.jsonl"]


def test_every_reproduce_help_says_whether_it_resumes() -> None:
    commands = _commands()
    for name, cmd in commands.items():
        if not name.startswith("reproduce "):
            continue
        resumes = any("--resume" in p.opts for p in cmd.params)
        said = " ".join((cmd.help or "").split())
        assert resumes or "Does not resume: " in said, name
    assert {n for n, c in commands.items() if any("--resume" in p.opts for p in c.params)} == {
        "train",
        "reproduce exp1",
        "reproduce exp2",
        "reproduce exp3",
        "reproduce exp4",
    }


# ---------------------------------------------------------------------------------------------- messages, --quiet
def test_a_bad_prefix_or_weights_names_its_option(tmp_path: Path) -> None:
    header = tmp_path / "c.h"
    r = _run("export", str(EXP4), "--out", str(header), "--prefix", "a-b")
    assert r.exit_code == 2 and "Invalid value for '--prefix': 'a-b' must be a C identifier" in r.output
    assert "CONTROLLER" not in r.output.split("Error:")[1] and not header.exists()
    r = _run("drive", str(EXP3), "--setpoint", "0,0,0", "--weights=-1,1,1")
    assert r.exit_code == 2 and "Invalid value for '--weights': '-1,1,1' must be 3 comma-separated" in r.output
    assert ">= 0" in r.output
    r = _run("drive", str(EXP3), "--start", "0,0,0", "--weights", "1,1,1")
    assert r.exit_code == 2 and "--weights and --no-strict apply to --setpoint" in r.output


def test_quiet_prints_only_the_final_line() -> None:
    loud = _run("drive", str(EXP3), "--setpoint", "0,0,0")
    quiet = _run("drive", str(EXP3), "--setpoint", "0,0,0", "--quiet")
    assert loud.exit_code == quiet.exit_code == 0
    assert loud.output.splitlines()[0].startswith("setpoint [0 m, 0 m, 0 deg, 0 km/h]: served by tasks[0]")
    assert quiet.output.splitlines() == loud.output.splitlines()[1:]
    assert quiet.output.startswith("drove 1 step (0.01 s, path 0.00 m), done at the served goal")
    r = _run("verify", str(EXP4), "--backend", "python", "--quiet")
    assert r.exit_code == 0
    assert re.fullmatch(rf"{re.escape(str(EXP4))}: ok, 1 task re-simulated in float64, 1 solved as claimed\n", r.output)
    r = _run("verify", str(EXP4), "--backend", "python")
    assert re.match(r"verify: 1 task, up to 3000 steps, float64 on python\n", r.output)
    assert r.output.count("\n") == 2
