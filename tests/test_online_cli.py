"""What a user meets around the online controller: ``tshc drive`` (strict by default), checked controller files
(sha256 of theta and of the claims) in ``Controller.load``, ``tshc export`` and ``tshc verify``, Ctrl-C during
kernel compilation, the final line of ``tshc train`` and ``verify --backend auto``."""

from __future__ import annotations

import copy
import json
import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from tshc.cli import cli
from tshc.engine import evaluate
from tshc.experiments import exp3
from tshc.files.config import parse_config
from tshc.files.controller_file import (
    IntegrityError,
    claims_sha256,
    controller_dict,
    integrity_issues,
    read_controller,
    theta_sha256,
    verify,
    write_controller,
)
from tshc.online import Controller
from tshc.problem.tasks import DEG
from tshc.search.runner import run_tshc

REPO = Path(__file__).resolve().parents[1]
PLANT_FILE = REPO / "tests" / "plants" / "point_mass.py"


@pytest.fixture(scope="module")
def trained(tmp_path_factory) -> tuple[dict, Path]:
    """A 3-task controller (0, 45, 90 deg) trained here (float64 search, a few seconds) and its file."""
    prob = exp3.build_problem(psi_goal_deg=[0.0, 45.0, 90.0], t_max=1500)
    res = run_tshc(prob, exp3.build_config(n=100, n_restarts=1, n_iter=20, early_break=True), seed=0)
    assert res.n_solved == 3, "the fixture's training run no longer solves its 3 tasks"
    doc = controller_dict(prob, res.theta)
    path = tmp_path_factory.mktemp("ctl") / "controller.json"
    write_controller(path, doc)
    return doc, path


def _edited(doc: dict, tmp_path: Path, what: str) -> Path:
    bad = copy.deepcopy(doc)
    if what == "theta":
        k = int(np.argmax(np.abs(bad["network"]["theta"])))  # the largest weight: tanh saturated either way
        bad["network"]["theta"][k] *= 1.0 + 1e-6
        bad["network"].pop("params")
    elif what == "goal":
        bad["tasks"][1]["goal"][2] = 50 * DEG
    else:  # a claim: a tolerance
        bad["tasks"][1]["tolerance"]["distance"] = 5.0
    path = tmp_path / f"edited_{what}.json"
    path.write_text(json.dumps(bad))
    return path


# ---------------------------------------------------------------------------------------------- hashes
def test_the_hashes_are_sha256_of_theta_bytes_and_canonical_claims(trained) -> None:
    import hashlib

    doc, path = trained
    rec = read_controller(path)["integrity"]
    theta = np.array(doc["network"]["theta"], dtype="<f8")
    assert rec["theta_sha256"] == hashlib.sha256(theta.tobytes()).hexdigest() == theta_sha256(theta)
    claims = {k: doc[k] for k in ("model", "vvc", "features", "network", "tasks", "goal_tuples")}
    claims["network"] = {k: v for k, v in doc["network"].items() if k not in ("theta", "params")}
    text = json.dumps(claims, sort_keys=True, separators=(",", ":"))
    assert rec["claims_sha256"] == hashlib.sha256(text.encode()).hexdigest() == claims_sha256(doc)
    assert integrity_issues(read_controller(path)) == []
    # training and docs are not claims: editing them changes neither hash
    notes = dict(doc, training={"note": "edited"})
    assert integrity_issues(notes) == []
    # a file written before the hashes existed is read without the check
    old = {k: v for k, v in doc.items() if k != "integrity"}
    assert integrity_issues(old) == [] and Controller.from_dict(old).goal_tuples


@pytest.mark.parametrize("what", ["theta", "goal", "tolerance"])
def test_an_edited_file_is_refused_by_load_export_and_verify(trained, tmp_path: Path, what: str) -> None:
    doc, _ = trained
    path = _edited(doc, tmp_path, what)
    field = "theta_sha256" if what == "theta" else "claims_sha256"
    with pytest.raises(IntegrityError, match=f"integrity.{field}"):
        Controller.load(path)
    assert isinstance(Controller.load(path, check_hash=False), Controller)  # the explicit override
    runner = CliRunner()
    header = tmp_path / f"{what}.h"
    r = runner.invoke(cli, ["export", str(path), "--out", str(header)])
    assert r.exit_code == 2 and f"integrity.{field}" in r.output and "--no-check-hash" in r.output
    assert not header.exists()
    r = runner.invoke(cli, ["export", str(path), "--out", str(header), "--no-check-hash"])
    assert r.exit_code == 0 and header.is_file()
    r = runner.invoke(cli, ["drive", str(path), "--setpoint", "0,0,45"])
    assert r.exit_code == 2 and f"integrity.{field}" in r.output
    r = runner.invoke(cli, ["verify", str(path), "--backend", "python"])
    assert r.exit_code == 1 and f"FAIL integrity.{field}" in r.output


def test_a_saturated_weight_edit_changes_nothing_behavioural_but_the_hash(trained, tmp_path: Path) -> None:
    """docs/format.md: behavioural verify cannot see a small edit of a weight in a saturated network."""
    doc, _ = trained
    path = _edited(doc, tmp_path, "theta")
    bad = json.loads(path.read_text())
    assert verify(bad) == []  # every claim still holds on re-simulation
    assert [s.split(":")[0] for s in integrity_issues(bad)] == ["integrity.theta_sha256"]


def test_drive_names_a_goal_tuple_of_no_task(trained, tmp_path: Path) -> None:
    doc, _ = trained
    bad = copy.deepcopy(doc)
    bad["goal_tuples"][1]["intended"][2] = 0.5
    c = Controller.from_dict(bad)
    with pytest.raises(ValueError, match=r"goal_tuples\[1\]: intended \[0\.0, 0\.0, 0\.5, 0\.0\] is not the goal"):
        c.drive([0.0, 0.0, 45 * DEG, 0.0])


# ---------------------------------------------------------------------------------------------- tshc drive
def test_tshc_drive_is_strict_by_default(trained) -> None:
    doc, path = trained
    runner = CliRunner()
    r = runner.invoke(cli, ["drive", str(path), "--setpoint", "0,0,180"])  # 45 deg beyond the 90 deg task
    assert r.exit_code == 2 and "outside the certified set" in r.output and "--no-strict" in r.output
    assert "strict=False" not in r.output  # CLI flags, not Python keywords
    r = runner.invoke(cli, ["drive", str(path), "--setpoint", "0,0,180", "--no-strict", "--json"])
    assert r.exit_code == 1
    out = json.loads(r.output)
    assert out["task"] == 2 and not out["certified"] and out["goal_reached"] and not out["solved"]
    assert math.degrees(out["error"]["heading"]) == pytest.approx(90.0, abs=1.0)
    reached = doc["goal_tuples"][1]["reached"]
    sp = f"{reached[0]},{reached[1]},{math.degrees(reached[2])},{reached[3] * 3.6}"
    r = runner.invoke(cli, ["drive", str(path), "--setpoint", sp])
    assert r.exit_code == 0, r.output
    assert "served by tasks[1]" in r.output and "certified" in r.output and "within the tolerances" in r.output
    r = runner.invoke(cli, ["drive", str(path), "--setpoint", "0,x,1"])
    assert r.exit_code == 2 and "--setpoint" in r.output


# ---------------------------------------------------------------------------------------------- messages
def test_export_refusal_names_the_cli_flag(trained, tmp_path: Path) -> None:
    _, path = trained
    out = tmp_path / "c.h"
    out.write_text("/* something else */\n")
    r = CliRunner().invoke(cli, ["export", str(path), "--out", str(out)])
    assert (
        r.exit_code == 2 and "--overwrite" in r.output and "force=True" not in r.output.replace("(Python: force=", "")
    )


def test_unknown_controller_field_suggests_the_nearest(trained, tmp_path: Path) -> None:
    doc, _ = trained
    bad = copy.deepcopy(doc)
    bad["goal_tuple"] = bad.pop("goal_tuples")
    p = tmp_path / "bad.json"
    p.write_text(json.dumps(bad))
    with pytest.raises(ValueError, match=r"unknown key\(s\) \['goal_tuple'\] \(did you mean 'goal_tuples'"):
        Controller.load(p, check_hash=False)


TINY = """\
[model]
name = "kinematic_bicycle"
[tasks]
kind = "heading_grid"
psi_goal_deg = [0.0, 90.0, 180.0]
t_max = 200
[tshc]
n_restarts = 1
n_iter = 2
n = 10
[run]
seed = 0
backend = "numba"
"""


def test_final_line_names_the_unsolved_tasks_and_the_compile_time(tmp_path: Path) -> None:
    cfg = tmp_path / "tiny.toml"
    cfg.write_text(TINY)
    r = CliRunner().invoke(cli, ["train", str(cfg), "--out", str(tmp_path / "run"), "--quiet"])
    assert r.exit_code in (0, 1), r.output
    s = json.loads((tmp_path / "run" / "summary.json").read_text())
    line = r.output.strip().splitlines()[-1]
    assert s["unsolved_tasks"], "t_max 200 cannot turn 90 deg"
    assert "unsolved " + ", ".join(f"tasks[{k}]" for k in s["unsolved_tasks"]) in line
    assert f"in {s['wall_time_s']:.1f} s" in line and f"wrote {tmp_path / 'run'}" in line


# ---------------------------------------------------------------------------------------------- verify auto
def test_verify_auto_says_which_backend_and_why(trained) -> None:
    _, path = trained
    r = CliRunner().invoke(cli, ["verify", str(path)])
    assert r.exit_code == 0, r.output
    assert "verify: 3 tasks, up to 4500 steps, float64 on" in r.output and "(auto: " in r.output


def test_the_backends_offered_are_numba_python_and_ray(trained, tmp_path: Path) -> None:
    _, path = trained
    r = CliRunner().invoke(cli, ["verify", str(path), "--backend", "numpy"])
    assert r.exit_code == 2 and "'--backend': 'numpy' is not one of 'auto', 'numba', 'python'" in r.output
    r = CliRunner().invoke(cli, ["train", "--out", str(tmp_path / "run"), "--backend", "numpy"])
    assert r.exit_code == 2 and "'--backend': 'numpy' is not one of 'numba', 'ray'" in r.output
    with pytest.raises(ValueError, match=r"run\.backend: 'numpy' is not one of numba, ray"):
        parse_config({"model": {"name": "kinematic_bicycle"}, "run": {"backend": "numpy"}})
    with pytest.raises(ValueError, match=r"backend: 'numpy' is not one of numba, python, ray"):
        evaluate(exp3.build_problem(psi_goal_deg=[0.0], t_max=5), np.zeros((1, 66)), "numpy")


# ---------------------------------------------------------------------------------------------- Ctrl-C
TRAIN_USER = """\
[model]
name = "point_mass"
plant = "{plant}:PLANT"
[tasks]
kind = "list"
t_max = 40
[[tasks.task]]
start = [0.0, 0.0]
goal = [1.0, 0.0]
[tolerance]
x = 0.1
v = 0.1
[tshc]
n_restarts = 1
n_iter = 3
n = 10
[run]
backend = "numba"
precision = "float64"
"""


@pytest.mark.slow  # a kernel compiles to the end before the interrupt is raised: 30-160 s on a 2-core machine
def test_ctrl_c_during_kernel_compilation_exits_130_and_writes_nothing(tmp_path: Path) -> None:
    """SIGINT while `tshc train` compiles its kernel (empty cache): exit 130, no run directory, no files."""
    cfg = tmp_path / "user.toml"
    cfg.write_text(TRAIN_USER.format(plant=PLANT_FILE))
    cache, out = tmp_path / "cache", tmp_path / "run"
    env = dict(os.environ, TSHC_CACHE_DIR=str(cache), PYTHONPATH=str(REPO / "src"))
    cmd = [sys.executable, "-m", "tshc", "train", str(cfg), "--out", str(out), "--plant", f"{PLANT_FILE}:PLANT"]
    proc = subprocess.Popen(cmd, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    deadline = time.time() + 120
    kernels = cache / "kernels"
    while time.time() < deadline and not (kernels.exists() and any(kernels.glob("k_*.py"))):
        time.sleep(0.1)
    time.sleep(1.0)  # inside the compilation
    assert not any(kernels.glob("*.compiled")), "the kernel compiled before the signal: the test lost its race"
    proc.send_signal(signal.SIGINT)
    stdout, stderr = proc.communicate(timeout=300)
    assert proc.returncode == 130, (stdout, stderr)
    assert "nothing written" in stderr and "Traceback" not in stderr
    assert not out.exists()


def test_auto_backend_decision(monkeypatch) -> None:
    import tshc.engine.numba_cpu as nc
    from tshc.files.controller_file import AUTO_PYTHON_TASK_STEPS, auto_backend

    assert AUTO_PYTHON_TASK_STEPS == 80_000
    at = exp3.build_problem(psi_goal_deg=[0.0, 90.0], t_max=40_000)  # 2 x 40,000 task-steps: the threshold
    over = exp3.build_problem(psi_goal_deg=[0.0, 90.0], t_max=40_001)
    monkeypatch.setattr(nc, "kernel_is_compiled", lambda p: False)
    assert auto_backend(at) == ("python", "80000 task-steps: faster than compiling the numba kernel")
    assert auto_backend(over) == ("numba", "80002 task-steps: compiling the numba kernel (once per machine) pays off")
    # any plant, obstacles included: the plain-Python reference has them all
    from tshc.problem import parking

    parked = parking.scenario_problem("bay", nx=1, ny=1, t_max=100)
    assert auto_backend(parked)[0] == "python"
    monkeypatch.setattr(nc, "kernel_is_compiled", lambda p: True)
    assert auto_backend(at) == ("numba", "its kernel is compiled on this machine")


def test_final_line_says_how_long_compilation_took() -> None:
    from tshc.cli.train import final_line

    s = {
        "tasks_solved": 17,
        "n_tasks": 19,
        "unsolved_tasks": [4, 18],
        "iterations": 20,
        "wall_time_s": 7.04,
        "compile_s": 67.2,
        "rollout_steps_per_s": 4.1e7,
        "verify_ok": True,
    }
    line = final_line(s, Path("runs/x"), already_done=False)
    assert line == (
        "theta* solves 17/19 tasks (float64), unsolved tasks[4], tasks[18]; 20 iterations in 7.0 s "
        "(+ 67.2 s compiling or loading kernels), 4.1e+07 rollout-steps/s; verify ok; wrote runs/x"
    )
    again = final_line(s, Path("runs/x"), already_done=True)
    assert again.startswith("already complete, nothing trained or written: ") and "wrote" not in again
    many = final_line(dict(s, unsolved_tasks=list(range(12))), Path("r"), False)
    assert "tasks[9] ... (12 in all)" in many and "tasks[10]" not in many
    assert "; 1 iteration in 7.0 s" in final_line(dict(s, iterations=1), Path("r"), False)


def test_help_an_experiment_or_a_plot_declares_is_read_when_a_command_shows_it(tmp_path: Path) -> None:
    """``verify --plant-model``, ``reproduce compare --parts`` and ``plot`` show the choices, default and help
    text the modules that own them declare; a plant model none declares is refused (exit 2); importing the
    command line imports no experiment."""
    from tshc.cli import cli
    from tshc.experiments import compare, exp5
    from tshc.plots.run import FIGURES_HELP

    def words(s: str) -> str:
        return "".join(s.split())  # click wraps at spaces and after hyphens

    shown = words(CliRunner().invoke(cli, ["verify", "--help"]).output)
    assert f"--plant-model[{'|'.join(exp5.PLANT_MODELS)}]" in shown
    assert words(exp5.PLANT_MODEL_HELP) in shown and words(exp5.VEHICLE_HELP) in shown
    shown = words(CliRunner().invoke(cli, ["reproduce", "compare", "--help"]).output)
    assert words(compare.PARTS_HELP) in shown and f"[default:{compare.DEFAULT_PARTS}]" in shown
    assert words(FIGURES_HELP) in words(CliRunner().invoke(cli, ["plot", "--help"]).output)
    f = tmp_path / "c.json"
    f.write_text("{}")
    r = CliRunner().invoke(cli, ["verify", str(f), "--plant-model", "no_such_plant"])
    assert r.exit_code == 2 and "no_such_plant" in r.output
    code = "import sys, tshc.cli; print(sorted(m for m in sys.modules if m.startswith('tshc.experiments.')))"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "[]"
