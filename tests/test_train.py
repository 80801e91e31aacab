"""``tshc train``: config validation, example configs, the resumable loop, checkpoints, SIGKILL / Ctrl-C resume."""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import time
import tomllib
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from tshc.cli import cli
from tshc.files.config import ConfigError, apply_overrides, load_config, parse_config
from tshc.plants import load_plant_ref
from tshc.search.runner import run_tshc
from tshc.search.train import CHECKPOINT_FORMAT, format_progress, read_checkpoint, train

REPO = Path(__file__).resolve().parents[1]
EXAMPLES = REPO / "examples"

#: 3 headings x 300 steps on the numba kernel (compiled once per machine), ~0.1 s per iteration.
TINY = """\
[model]
name = "kinematic_bicycle"
[tasks]
kind = "heading_grid"
step_deg = 90.0
t_max = 300
[features]
scale = [1.0, 1.0, 3.141592653589793, 1.3888888888888888]
[tshc]
n_restarts = 2
n_iter = {n_iter}
n = 20
early_break = false
[tshc.sigma]
mode = "random"
lo = 10.0
hi = 1000.0
[run]
seed = 3
backend = "numba"
"""


def _tiny(tmp_path: Path, n_iter: int = 4) -> Path:
    p = tmp_path / "tiny.toml"
    p.write_text(TINY.replace("{n_iter}", str(n_iter)), encoding="utf-8")
    return p


def _env() -> dict:
    env = dict(os.environ)
    env["PYTHONPATH"] = str(REPO / "src") + os.pathsep + env.get("PYTHONPATH", "")
    return env


def _theta(run_dir: Path) -> np.ndarray:
    doc = json.loads((run_dir / "controller.json").read_text())
    return np.array(doc["network"]["theta"], dtype=np.float64)


def _log(run_dir: Path) -> list[dict]:
    rows = [json.loads(ln) for ln in (run_dir / "log.jsonl").read_text().splitlines() if ln.strip()]
    for r in rows:
        r.pop("wall_time_s")
    return rows


# --------------------------------------------------------------------------------------------- validation
BASE = {"model": {"name": "kinematic_bicycle"}, "tasks": {"kind": "heading_grid", "step_deg": 90.0, "t_max": 100}}


def _with(path: str, value) -> dict:
    return apply_overrides(BASE, [f"{path}={value}"])


@pytest.mark.parametrize(
    ("doc", "field", "allowed"),
    [
        ({**BASE, "colour": "red"}, "config: unknown key(s) ['colour']", "allowed are"),
        (_with("model.params.wheelbse", 3.0), "model.params: unknown key(s) ['wheelbse']", "wheelbase"),
        (_with("tshc.n_restart", 3), "tshc: unknown key(s) ['n_restart']", "did you mean 'n_restarts' for 'n_restart'"),
        (_with("tasks.stepdeg", 3), "tasks: unknown key(s) ['stepdeg']", "did you mean 'step_deg' for 'stepdeg'?"),
        (_with("model.params.wheelbse", 3.0), "model.params: unknown", "did you mean 'wheelbase' for 'wheelbse'"),
        (_with("run.backend", "numbaa"), "run.backend: 'numbaa'", "did you mean 'numba' for 'numbaa'"),
        (_with("tolerance.distance", -0.1), "tolerance.distance: -0.1", ">= 0 (SI units"),
        (_with("tolerance.heading_deg", -1), "tolerance.heading_deg: -1", ">= 0 (deg)"),
        (_with("tasks.t_max", 0), "tasks.t_max: 0", "integer in [1, 10000000]"),
        (_with("tasks.t_max", -5), "tasks.t_max: -5", "integer in [1, 10000000]"),
        (_with("tshc.sigma.lo", "nan"), "tshc.sigma.lo: nan", "must be finite"),
        (_with("vvc.margin_kmh", "inf"), "vvc.margin_kmh: inf", "must be finite"),
        (_with("features.scale", "[1.0, -inf, 1.0, 1.0]"), "features.scale[1]: -inf", "must be finite"),
        (_with("model.params.v_max", -5.0), "model.params.v_min: -2.77", "must be < model.params.v_max = -5.0"),
        (_with("network.layers", "[4, 8, 2]"), "network.layers: the first size must be 5", "goal_delta_steer"),
        (_with("network.layers", "[5, 8, 1]"), "network.layers: the last size must be 2", "kinematic_bicycle"),
        (_with("tshc.n", 0), "tshc.n: 0", "integer >= 1"),
        (_with("tasks.kind", "cartpole"), "tasks.kind: 'cartpole' does not fit", "list or heading_grid or parking"),
    ],
)
def test_validation_names_field_and_range(doc: dict, field: str, allowed: str) -> None:
    with pytest.raises(ConfigError) as e:
        parse_config(doc)
    msg = str(e.value)
    assert msg.startswith(field), msg
    assert allowed in msg, msg


def test_cartpole_layers_must_match_feature_vector() -> None:
    doc = {"model": {"name": "cartpole"}, "network": {"layers": [4, 16, 1]}}
    with pytest.raises(ConfigError, match=r"^network.layers: the first size must be 5, the length of the cartpole"):
        parse_config(doc)
    spec = parse_config({"model": {"name": "cartpole"}})
    assert spec.problem.network.layers == (5, 64, 64, 1)
    assert [t.start[2] for t in spec.problem.tasks] == [np.pi, 2.0 * np.pi / 180]  # swing_up, stabilise


def test_cli_refuses_bad_config_with_exit_2_before_training(tmp_path: Path) -> None:
    cfg = tmp_path / "bad.toml"
    cfg.write_text('[tasks]\nkind = "heading_grid"\nt_max = 0\n', encoding="utf-8")
    out = tmp_path / "run"
    r = CliRunner().invoke(cli, ["train", str(cfg), "--out", str(out)])
    assert r.exit_code == 2
    assert "tasks.t_max: 0 must be an integer in [1, 10000000]" in r.output
    assert not out.exists()  # nothing started
    cfg.write_text("[tolerance]\ndistance = nan\n", encoding="utf-8")
    r = CliRunner().invoke(cli, ["train", str(cfg), "--out", str(out)])
    assert r.exit_code == 2 and "tolerance.distance: nan is not allowed; every number must be finite" in r.output
    r = CliRunner().invoke(cli, ["train", "--out", str(out), "--set", "tshc.sigma.mode=greedy"])
    msg = "tshc.sigma.mode: 'greedy' is not one of constant, random, log_random, adaptive"
    assert r.exit_code == 2 and msg in r.output
    cfg.write_text("[tasks\n", encoding="utf-8")
    r = CliRunner().invoke(cli, ["train", str(cfg), "--out", str(out)])
    assert r.exit_code == 2 and "is not valid TOML" in r.output
    assert not out.exists()


def test_overrides() -> None:
    d = apply_overrides({"tshc": {"n": 5}}, ["tshc.n=7", "tshc.sigma.mode=random", "network.layers=[5, 4, 2]"])
    assert d == {"tshc": {"n": 7, "sigma": {"mode": "random"}}, "network": {"layers": [5, 4, 2]}}
    with pytest.raises(ConfigError, match=r"^--set: 'tshc' must be KEY=VALUE"):
        apply_overrides({}, ["tshc"])
    with pytest.raises(ConfigError, match=r"^--set: tshc.n is not a table"):
        apply_overrides({"tshc": {"n": 5}}, ["tshc.n.x=1"])


# --------------------------------------------------------------------------------------------- configs
def test_default_is_exp3_on_the_10_deg_grid() -> None:
    from tshc.experiments import exp3

    spec = load_config()
    assert spec.problem == exp3.build_problem(step_deg=10)
    assert spec.problem.n_tasks == 19
    assert spec.tshc.sigma == exp3.build_config().sigma  # the paper's U[10, 1000] per iteration
    assert not spec.tshc.early_break
    assert (spec.seed, spec.backend, spec.precision) == (0, "numba", "float32")


@pytest.mark.parametrize("name", ["exp2", "exp3", "exp4"])
def test_example_configs_parse_to_the_experiments(name: str) -> None:
    from tshc.experiments import exp2, exp3, exp4

    spec = load_config(EXAMPLES / f"{name}.toml")
    mod = {"exp2": exp2, "exp3": exp3, "exp4": exp4}[name]
    problem = mod.build_problem("b") if name == "exp2" else mod.build_problem()
    assert spec.problem == problem
    assert spec.tshc == mod.build_config()
    assert spec.source.endswith(f"{name}.toml")


def test_every_example_parses() -> None:
    from tshc.robust import load_spec

    files = sorted(EXAMPLES.glob("*.toml"))
    assert len(files) >= 3
    for f in files:
        if f.name.startswith("robust_"):  # perturbation specs for tshc verify --robust, not training configs
            assert load_spec(f) is not None
            continue
        ref = tomllib.loads(f.read_text()).get("model", {}).get("plant")
        if ref is not None:  # a user plant: loading its code (--plant) is the user's choice
            load_plant_ref(str(REPO / ref) if ".py:" in ref else ref)
        assert load_config(f).problem.n_tasks >= 1


# --------------------------------------------------------------------------------------------- the loop
def test_train_loop_equals_run_tshc_and_writes_outputs(tmp_path: Path) -> None:
    spec = load_config(_tiny(tmp_path))
    outcome = train(spec, tmp_path / "run")
    s = outcome.summary
    ref = run_tshc(spec.problem, spec.tshc, spec.seed, backend="numba")
    assert np.array_equal(_theta(tmp_path / "run"), ref.theta)
    assert np.array_equal(np.array(s["theta_star"]), ref.theta)
    assert s["iterations"] == len(ref.history) == 8
    assert s["tasks_solved_search"] == ref.n_solved
    assert s["rollout_steps"] == ref.rollout_steps
    assert s["verify_ok"] and s["verify_failures"] == []
    rows = _log(tmp_path / "run")
    for a, b in zip(rows, ref.history, strict=True):
        for k in ("restart", "iteration", "sigma", "n_tasks_star", "best_so_far", "iteration_rollout_steps"):
            assert a[k] == b[k]
    ck = read_checkpoint(tmp_path / "run" / "checkpoint.json")
    assert ck["format"] == CHECKPOINT_FORMAT and ck["state"]["done"] and ck["book"]["n_log"] == 8
    doc = json.loads((tmp_path / "run" / "controller.json").read_text())
    assert doc["training"]["seed"] == 3 and doc["training"]["history"] == "log.jsonl"
    assert "interrupted" not in doc["training"]


def test_refuses_to_overwrite_without_resume_or_force(tmp_path: Path) -> None:
    cfg, out = _tiny(tmp_path, n_iter=2), tmp_path / "run"
    runner = CliRunner()
    r = runner.invoke(cli, ["train", str(cfg), "--out", str(out), "--quiet"])
    assert r.exit_code == 0 and r.output.startswith("theta* solves ") and r.output.count("\n") == 1  # the summary
    before = {f: (out / f).read_bytes() for f in ("controller.json", "log.jsonl", "summary.json")}
    r = runner.invoke(cli, ["train", str(cfg), "--out", str(out), "--seed", "4"])
    assert r.exit_code == 2
    assert "tshc train:" not in r.output  # refused before anything starts
    assert "already holds a run" in r.output and "--resume" in r.output and "--overwrite" in r.output
    assert {f: (out / f).read_bytes() for f in before} == before
    # a directory holding only a log still counts as a run
    out2 = tmp_path / "run2"
    out2.mkdir()
    (out2 / "log.jsonl").write_text("{}\n")
    assert runner.invoke(cli, ["train", str(cfg), "--out", str(out2)]).exit_code == 2
    # --resume of a finished run changes nothing
    r = runner.invoke(cli, ["train", str(cfg), "--out", str(out), "--resume"])
    assert r.exit_code == 0 and "already complete, nothing trained or written" in r.output
    assert "wrote" not in r.output
    assert {f: (out / f).read_bytes() for f in before} == before
    # resuming with another seed is refused, before the header that announces the resume
    r = runner.invoke(cli, ["train", str(cfg), "--out", str(out), "--resume", "--seed", "4"])
    assert r.exit_code == 2 and "--seed: 4 differs from the checkpoint's 3" in r.output
    assert "resume with --seed 3 or without --seed" in r.output
    assert "tshc train:" not in r.output and "resuming" not in r.output
    # another precision in the config is a difference of the config, named by its field
    r = runner.invoke(cli, ["train", str(cfg), "--out", str(out), "--resume", "--set", "run.precision=float32"])
    assert r.exit_code == 2 and "run.precision: checkpoint (absent), now 'float32'" in r.output, r.output
    assert "--precision:" not in r.output and "tshc train:" not in r.output
    # a checkpoint that lost its run table is refused by name, not with a traceback
    lost = tmp_path / "lost"
    shutil.copytree(out, lost)
    ck = json.loads((lost / "checkpoint.json").read_text())
    del ck["run"]
    (lost / "checkpoint.json").write_text(json.dumps(ck))
    r = runner.invoke(cli, ["train", "--out", str(lost), "--resume"])
    assert r.exit_code == 2 and "checkpoint.run: missing" in r.output and "Traceback" not in r.output, r.output
    # a log shorter than the checkpoint counts is refused before the header too, and left as it is
    short = tmp_path / "short"
    shutil.copytree(out, short)
    (short / "log.jsonl").write_text((out / "log.jsonl").read_text().splitlines()[0] + "\n")
    r = runner.invoke(cli, ["train", str(cfg), "--out", str(short), "--resume"])
    assert r.exit_code == 2 and "has 1 complete rows, the checkpoint counts 4" in r.output, r.output
    assert "tshc train:" not in r.output and len((short / "log.jsonl").read_text().splitlines()) == 1
    r = runner.invoke(cli, ["train", "--out", str(out), "--resume", "--set", "tshc.n=21"])
    assert r.exit_code == 2 and "CONFIG: differs from the config the checkpoint was started with" in r.output
    assert "in 1 field(s): tshc.n: checkpoint " in r.output and ", now 21;" in r.output
    r = runner.invoke(cli, ["train", "--out", str(out), "--resume"])
    assert r.exit_code == 0 and "already complete" in r.output
    r = runner.invoke(cli, ["train", str(cfg), "--out", str(out), "--resume", "--overwrite"])
    assert r.exit_code == 2
    r = runner.invoke(cli, ["train", str(cfg), "--out", str(tmp_path / "none"), "--resume"])
    assert r.exit_code == 2 and "nothing to resume" in r.output
    # --overwrite replaces the run
    r = runner.invoke(cli, ["train", str(cfg), "--out", str(out), "--seed", "4", "--overwrite", "--quiet"])
    assert r.exit_code == 0
    assert json.loads((out / "summary.json").read_text())["seed"] == 4


def test_progress_line() -> None:
    """Restart and iteration numbered from 0 as in log.jsonl (with the last index), the path positive in metres."""
    row = {
        "restart": 1,
        "iteration": 4,
        "sigma": 123.4,
        "n_tasks_star": 17,
        "best_so_far": 18,
        "best_so_far_path_m": 52.25,
    }
    line = format_progress(row, 19, 3, 20, 4.1e7, 75.0)
    assert line == (
        "restart 1/2 iteration   4/19  sigma      123  i* solves  17/19  best so far  18 (path    52.25 m)   "
        "4.1e+07 steps/s  ETA 01:15"
    )
    line = format_progress({**row, "best_so_far_path_m": None}, 19, 3, 20, 0.0, float("nan"))
    assert "(path        - m)" in line and line.endswith("ETA --:--")
    assert format_progress(row, 19, 3, 20, 1.0, 3725.0).endswith("ETA 1:02:05")


def test_quiet_when_not_a_terminal(tmp_path: Path) -> None:
    r = CliRunner().invoke(cli, ["train", str(_tiny(tmp_path, n_iter=2)), "--out", str(tmp_path / "run")])
    assert r.exit_code == 0
    assert "steps/s  ETA" not in r.output  # CliRunner's stdout is not a terminal: no progress lines
    assert r.output.count("\n") == 2  # header + final line


# --------------------------------------------------------------------------------------------- kill and resume
def _sigint_default() -> None:
    """A shell's background job (``cmd &``) starts with SIGINT ignored, and Python then installs no handler for
    it; give the child the default disposition so it sees Ctrl-C as KeyboardInterrupt wherever pytest runs."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def _start(cfg: Path, out: Path, *extra: str) -> subprocess.Popen:
    return subprocess.Popen(
        [sys.executable, "-m", "tshc", "train", str(cfg), "--out", str(out), *extra],
        env=_env(),
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        preexec_fn=_sigint_default,
    )


def _wait_for_iterations(proc: subprocess.Popen, ck: Path, k: int, timeout: float = 120.0) -> int:
    t0 = time.monotonic()
    while time.monotonic() - t0 < timeout:
        assert proc.poll() is None, f"the run ended before {k} iterations: {proc.communicate()}"
        try:
            n = json.loads(ck.read_text())["book"]["n_log"]
        except (FileNotFoundError, json.JSONDecodeError, KeyError):
            n = 0  # not there yet; os.replace means never half a file, but be tolerant of the first write
        if n >= k:
            return n
        time.sleep(0.005)
    raise AssertionError(f"no {k} iterations within {timeout} s")


def test_resume_after_sigkill_is_bit_identical(tmp_path: Path) -> None:
    cfg = _tiny(tmp_path, n_iter=20)  # 40 iterations
    ref_dir, out = tmp_path / "ref", tmp_path / "killed"
    ref = train(load_config(cfg), ref_dir).summary
    proc = _start(cfg, out, "--quiet")
    _wait_for_iterations(proc, out / "checkpoint.json", 3)
    proc.send_signal(signal.SIGKILL)
    proc.wait(timeout=30)
    assert proc.returncode == -signal.SIGKILL
    ck = read_checkpoint(out / "checkpoint.json")  # still readable
    assert 3 <= ck["book"]["n_log"] < 40 and not ck["state"]["done"]
    assert not (out / "controller.json").exists()
    r = subprocess.run(
        [sys.executable, "-m", "tshc", "train", str(cfg), "--out", str(out), "--resume", "--quiet"],
        env=_env(),
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert r.returncode == 0, r.stderr
    assert np.array_equal(_theta(out), _theta(ref_dir))
    assert _theta(out).tobytes() == np.array(ref["theta_star"]).tobytes()
    assert _log(out) == _log(ref_dir)  # every iteration exactly once, same values
    s = json.loads((out / "summary.json").read_text())
    assert s["resumes"] == 1 and s["iterations"] == 40 and s["rollout_steps"] == ref["rollout_steps"]


def test_ctrl_c_writes_anytime_best_then_resume(tmp_path: Path) -> None:
    cfg = _tiny(tmp_path, n_iter=20)
    ref_dir, out = tmp_path / "ref", tmp_path / "run"
    train(load_config(cfg), ref_dir)
    proc = _start(cfg, out, "--quiet")
    _wait_for_iterations(proc, out / "checkpoint.json", 2)
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 130, err
    assert "interrupted: anytime best written to controller.json" in err
    doc = json.loads((out / "controller.json").read_text())
    assert doc["training"]["interrupted"] is True
    assert len(doc["network"]["theta"]) == load_config(cfg).problem.n_params
    assert CliRunner().invoke(cli, ["verify", str(out / "controller.json"), "--backend", "numba"]).exit_code == 0
    (out / ".checkpoint.json.999.tmp").write_text("{")  # as a kill during a checkpoint write leaves it
    r = subprocess.run(  # without CONFIG: --resume takes the checkpoint's
        [sys.executable, "-m", "tshc", "train", "--out", str(out), "--resume", "--quiet"],
        env=_env(),
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert r.returncode == 0, r.stderr
    assert _theta(out).tobytes() == _theta(ref_dir).tobytes()
    assert _log(out) == _log(ref_dir)
    assert not (out / ".checkpoint.json.999.tmp").exists()
    assert json.loads((out / "controller.json").read_text())["training"]["config"]["source"] == str(cfg)


def test_interrupt_and_resume_in_process_numba(tmp_path: Path) -> None:
    """The numba kernel resumes bit-identically too; the interruption comes from the progress callback (called
    after the checkpoint), which is where Ctrl-C lands between two iterations."""
    spec = load_config(_tiny(tmp_path, n_iter=4), backend="numba")
    ref = train(spec, tmp_path / "ref").summary
    seen: list[str] = []

    def stop_after_3(line: str) -> None:
        seen.append(line)
        if len(seen) == 3:
            raise KeyboardInterrupt

    out = tmp_path / "run"
    first = train(spec, out, progress=stop_after_3)
    assert first.interrupted and first.controller_written and first.summary is None
    assert read_checkpoint(out / "checkpoint.json")["book"]["n_log"] == 3
    assert seen[0].startswith("restart 0/1 iteration   0/3  sigma")  # as log.jsonl's first row
    second = train(spec, out, resume=True)
    assert not second.interrupted and second.summary["resumes"] == 1
    assert np.array(second.summary["theta_star"]).tobytes() == np.array(ref["theta_star"]).tobytes()
    assert _log(out) == _log(tmp_path / "ref")


def test_no_config_default_runs_in_a_subprocess(tmp_path: Path) -> None:
    out = tmp_path / "default"
    budget = ["--set", "tshc.n_restarts=1", "--set", "tshc.n_iter=2", "--set", "tshc.n=8", "--set", "tasks.t_max=200"]
    r = subprocess.run(
        [sys.executable, "-m", "tshc", "train", "--out", str(out), *budget],
        env=_env(),
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert r.returncode == 0, r.stderr
    assert "tshc train: <default>, kinematic_bicycle, 19 tasks, network [5, 8, 2]" in r.stdout
    assert "verify ok" in r.stdout
    s = json.loads((out / "summary.json").read_text())
    assert s["n_tasks"] == 19 and s["iterations"] == 2 and s["precision"] == "float32" and s["backend"] == "numba"
    doc = json.loads((out / "controller.json").read_text())
    assert len(doc["tasks"]) == 19 and doc["training"]["config"]["source"] == "<default>"
    assert len(_log(out)) == 2


# --------------------------------------------------------------------------------------------- plot
def test_plot_bicycle_run(tmp_path: Path) -> None:
    out = tmp_path / "run"
    train(load_config(_tiny(tmp_path, n_iter=2)), out)
    r = CliRunner().invoke(cli, ["plot", str(out), "--out", str(tmp_path / "figs")])
    assert r.exit_code == 0, r.output
    for name in ("trajectories.png", "longest_task.png", "time_series.png", "learning_curve.png"):
        data = (tmp_path / "figs" / name).read_bytes()
        assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 5000
    assert r.output.count("wrote ") == 4


def test_plot_cartpole_run(tmp_path: Path) -> None:
    doc = {
        "model": {"name": "cartpole"},
        "network": {"layers": [5, 4, 1]},
        "tasks": {"kind": "cartpole", "t_max": 60, "t_goal": 20},
        "tshc": {"n_restarts": 1, "n_iter": 2, "n": 4},
        "run": {"backend": "numba"},
    }
    out = tmp_path / "run"
    train(parse_config(doc), out)
    r = CliRunner().invoke(cli, ["plot", str(out)])
    assert r.exit_code == 0, r.output
    assert (out / "cartpole.png").read_bytes()[:4] == b"\x89PNG"
    assert (out / "learning_curve.png").is_file()
    assert not (out / "trajectories.png").exists()


def test_plot_refuses_a_directory_without_controller(tmp_path: Path) -> None:
    r = CliRunner().invoke(cli, ["plot", str(tmp_path)])
    assert r.exit_code == 2 and "controller.json does not exist" in r.output
    (tmp_path / "controller.json").write_text('{"format": "tshc-controller/9"}')
    r = CliRunner().invoke(cli, ["plot", str(tmp_path)])
    assert r.exit_code == 2 and "format" in r.output


def test_config_chooses_recurrent_network_rich_reward_and_gears() -> None:
    """network.kind, reward = "rich" with rich_weights, and a gear channel, all from the config file."""
    from tshc.problem.networks import RecurrentNet

    doc = apply_overrides(BASE, ["network.kind=gru", "network.layers=[5, 3, 2]", "reward=rich"])
    doc["rich_weights"] = [1.0, 2.0, 0.5, 0.0]
    spec = parse_config(doc)
    net = spec.problem.network
    assert isinstance(net, RecurrentNet) and net.kind == "gru" and net.layers == (5, 3, 2)
    # GRU, H = 3: W [3H, 5] + U [3H, H] + b [3H] = 45 + 27 + 9, then the tanh output layer 2 x 3 + 2
    assert spec.problem.n_params == net.n_params == 45 + 27 + 9 + 8
    assert spec.problem.reward == "rich" and spec.problem.rich_weights == (1.0, 2.0, 0.5, 0.0)
    gears = apply_overrides(BASE, ["model.params.gears=[[-2.0, 0.0], [0.0, 10.0]]", "network.layers=[5, 8, 4]"])
    g = parse_config(gears).problem
    assert g.model.gears == ((-2.0, 0.0), (0.0, 10.0)) and g.network.layers == (5, 8, 4)
    assert parse_config(
        apply_overrides(BASE, ["model.params.gears=[[-2.0, 0.0], [0.0, 10.0]]"])
    ).problem.network.layers == (
        5,
        8,
        4,
    )  # the default network grows one output per gear
    with pytest.raises(ConfigError, match=r"network\.layers: the last size must be 4"):
        parse_config(
            apply_overrides(BASE, ["model.params.gears=[[-2.0, 0.0], [0.0, 10.0]]", "network.layers=[5, 8, 2]"])
        )
    with pytest.raises(ConfigError, match=r"network\.kind: 'rnn' is not one of mlp, lstm, gru"):
        parse_config(apply_overrides(BASE, ["network.kind=rnn"]))
    with pytest.raises(ConfigError, match=r"^rich_weights"):
        parse_config({**apply_overrides(BASE, ["reward=rich"]), "rich_weights": [1.0, -1.0, 0.0, 0.0]})
    with pytest.raises(ConfigError, match=r"model\.params\.gears\[1\]: \[0.0\] must be a list of 2 numbers"):
        parse_config(apply_overrides(BASE, ["model.params.gears=[[-2.0, 0.0], [0.0]]"]))
