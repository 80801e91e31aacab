"""Experiment 4 reproduction (library and CLI) and the ``tshc bench`` command."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import pytest
from click.testing import CliRunner
from oracles.bicycle import bicycle_goal_flag

from tshc.cli import cli
from tshc.experiments import exp4
from tshc.files.controller_file import read_controller, verify
from tshc.online.controller import Controller

SUMMARY_KEYS = {
    "wall_time_s",
    "restarts_solved",
    "restarts",
    "rollout_steps",
    "rollout_steps_per_s",
    "n",
    "t_max",
    "scale",
    "seed",
    "task_result",
    "verify_ok",
}
BENCH_KEYS = {
    "numba_rollout_steps_per_s",
    "numba_float32_rollout_steps_per_s",
    "float32_over_float64",
    "candidates",
    "tasks",
    "t_max",
    "machine",
}


def _run(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "tshc", *args], capture_output=True, text=True, timeout=300)


def test_bench_json() -> None:
    p = _run("bench", "--json", "--n", "20", "--tasks", "19", "--t-max", "200", "--repeat", "1")
    assert p.returncode == 0, p.stderr
    lines = [ln for ln in p.stdout.splitlines() if ln.strip()]
    assert len(lines) == 1
    r = json.loads(lines[0])
    assert BENCH_KEYS <= set(r) and not any(k.startswith("numpy") for k in r)
    for k in ("numba_rollout_steps_per_s", "numba_float32_rollout_steps_per_s", "float32_over_float64"):
        assert math.isfinite(r[k]) and r[k] > 0
    assert (r["candidates"], r["tasks"], r["t_max"]) == (20, 19, 200)
    assert r["machine"]["cpu_count"] >= 1 and r["machine"]["platform"]


@pytest.mark.parametrize(
    "args, option",
    [
        (["bench", "--n", "0"], "--n"),
        (["bench", "--t-max", "abc"], "--t-max"),
        (["bench", "--repeat", "-1"], "--repeat"),
        (["reproduce", "exp4", "--out", "x", "--seed", "-3"], "--seed"),
        (["reproduce", "exp4", "--out", "x", "--n", "0"], "--n"),
        (["reproduce", "exp4"], "--out"),
    ],
)
def test_bad_option_exit_2(args: list[str], option: str, tmp_path: Path, monkeypatch) -> None:
    monkeypatch.chdir(tmp_path)
    res = CliRunner().invoke(cli, args)
    assert res.exit_code == 2
    assert option in res.output
    assert not (tmp_path / "x").exists()


def test_bad_option_subprocess() -> None:
    p = _run("bench", "--tasks", "zero")
    assert p.returncode == 2
    assert "--tasks" in p.stderr


def test_reproduce_refuses_overwrite(tmp_path: Path) -> None:
    ctrl = tmp_path / "controller.json"
    ctrl.write_bytes(b'{"mine": true}\n')
    before = ctrl.read_bytes()
    res = CliRunner().invoke(cli, ["reproduce", "exp4", "--out", str(tmp_path), "--quiet"])
    assert res.exit_code != 0
    assert "--overwrite" in res.output
    assert ctrl.read_bytes() == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["controller.json"]
    with pytest.raises(FileExistsError):
        exp4.reproduce(tmp_path, seed=0, n=2, n_restarts=1, n_iter=1, t_max=10, quiet=True)
    assert ctrl.read_bytes() == before


def test_config_separates_paper_and_ours() -> None:
    assert set(exp4.CONFIG) == {"paper", "ours"}
    assert set(exp4.CONFIG["ours"]) == {"n", "t_max", "scale"}
    assert exp4.CONFIG["ours"]["t_max"] <= 4000
    c = exp4.build_config()
    assert (c.n_restarts, c.n_iter, c.early_break) == (10, 20, True)
    assert (c.sigma.mode, c.sigma.lo, c.sigma.hi, c.sigma.per) == ("random", 10.0, 1000.0, "iteration")
    p = exp4.build_problem()
    t = p.tasks[0]
    assert t.start == (0, 0, 0, 0) and t.goal == pytest.approx((0, 0, math.pi, 0))
    assert t.tolerance == pytest.approx({"distance": 0.25, "heading": math.pi / 180, "speed": 5 / 3.6})
    assert p.model.ts == 0.01 and p.network.layers == (5, 8, 2) and p.features.name == "goal_delta_steer"
    assert p.vvc.kind == "constant_margin" and p.vvc.margin == pytest.approx(5 / 3.6)


def test_tiny_reproduce(tmp_path: Path) -> None:
    out = tmp_path / "new" / "dir"
    s = exp4.reproduce(out, seed=0, n=50, n_restarts=1, n_iter=2, t_max=300, quiet=True)
    assert SUMMARY_KEYS <= set(s)
    assert {p.name for p in out.iterdir()} == {"checkpoint.json", "controller.json", "log.jsonl", "summary.json"}
    lines = (out / "log.jsonl").read_text().splitlines()
    assert len(lines) == s["iterations"] and 1 <= len(lines) <= 2
    rows = [json.loads(ln) for ln in lines]
    assert [r["iteration"] for r in rows] == list(range(len(rows)))
    assert all(r["iteration_rollout_steps"] > 0 for r in rows)
    assert sum(r["iteration_rollout_steps"] for r in rows) == s["rollout_steps"]
    assert json.loads((out / "summary.json").read_text()) == json.loads(json.dumps(s))
    assert (s["n"], s["t_max"], s["seed"], len(s["restarts"])) == (50, 300, 0, 1)
    assert s["task_result"]["path_m"] > 0 and set(s["restarts"][0]) == {"restart", "solved", "best_path_m"}
    assert s["path_m"] is None or s["path_m"] > 0  # theta*'s path in the search, metres
    doc = read_controller(out / "controller.json")
    assert verify(doc) == [] and s["verify_ok"]
    assert doc["training"]["seed"] == 0 and doc["training"]["history"] == "log.jsonl"
    assert doc["training"]["config"]["ours"]["n"] == 50
    ctrl = Controller.load(out / "controller.json")
    sim = ctrl.simulate(0)
    assert sim["steps"] == doc["tasks"][0]["result"]["steps"] == s["task_result"]["steps"]
    assert sim["solved"] == s["task_result"]["solved"]
    # a second run into the same dir is refused, then allowed with overwrite=True
    with pytest.raises(FileExistsError):
        exp4.reproduce(out, seed=1, n=2, n_restarts=1, n_iter=1, t_max=10, quiet=True)
    s2 = exp4.reproduce(out, seed=1, n=2, n_restarts=1, n_iter=1, t_max=10, quiet=True, overwrite=True)
    assert s2["seed"] == 1 and read_controller(out / "controller.json")["training"]["seed"] == 1
    assert len((out / "log.jsonl").read_text().splitlines()) == 1


@pytest.mark.slow
def test_exp4_seed0(tmp_path: Path) -> None:
    s = exp4.reproduce(tmp_path, seed=0, quiet=True)
    assert s["restarts_solved"] >= 1
    assert s["verify_ok"] and s["task_result"]["solved"]
    ctrl = Controller.load(tmp_path / "controller.json")
    sim = ctrl.simulate(0)
    task = ctrl.problem.tasks[0]
    assert sim["solved"]
    assert bicycle_goal_flag(sim["final_state"], task.goal, task.tolerance)
    x, y, psi, v = sim["final_state"]
    assert math.hypot(x, y) <= 0.25
    assert abs(math.remainder(psi - math.pi, 2 * math.pi)) <= math.pi / 180
    assert abs(v) <= 5 / 3.6 + 1e-12


def test_float32_search_is_deterministic_and_certified_in_float64(tmp_path: Path) -> None:
    """The float32 search mode: same seed -> same theta*; the file it writes is re-simulated in float64."""
    a = exp4.reproduce(tmp_path / "a", seed=3, n=60, n_restarts=2, n_iter=2, t_max=300, quiet=True, precision="float32")
    b = exp4.reproduce(tmp_path / "b", seed=3, n=60, n_restarts=2, n_iter=2, t_max=300, quiet=True, precision="float32")
    da = json.loads((tmp_path / "a" / "controller.json").read_text())
    db = json.loads((tmp_path / "b" / "controller.json").read_text())
    assert da["network"]["theta"] == db["network"]["theta"]
    assert da["training"]["config"]["precision"] == "float32"
    assert a["verify_ok"] and b["verify_ok"]
    assert verify(da) == []


@pytest.mark.parametrize(
    "args",
    [
        ["reproduce", "exp2"],
        ["reproduce", "exp2", "--studies", "b"],
        ["reproduce", "exp3", "--step-deg", "10"],
        ["reproduce", "exp1", "--methods", "tshc"],
    ],
)
def test_figures_without_matplotlib_refused_before_training(args, tmp_path, monkeypatch) -> None:
    """No matplotlib: exit 2 with the install hint before anything is trained or written."""
    monkeypatch.setitem(sys.modules, "matplotlib", None)  # `import matplotlib` now raises ImportError
    out = tmp_path / "run"
    r = CliRunner().invoke(cli, [*args, "--out", str(out)])
    assert r.exit_code == 2, r.output
    assert "figures need matplotlib: pip install 'tshc[plot]', or pass --no-figures" in r.output
    assert not out.exists()


def test_plot_without_matplotlib_exit_2(tmp_path, monkeypatch) -> None:
    monkeypatch.setitem(sys.modules, "matplotlib", None)
    r = CliRunner().invoke(cli, ["plot", str(tmp_path)])
    assert r.exit_code == 2 and "figures need matplotlib: pip install 'tshc[plot]'" in r.output


def test_interrupted_reproduce_keeps_its_log_and_resumes_bit_for_bit(tmp_path, monkeypatch) -> None:
    """Ctrl-C after iteration 3: log.jsonl holds the 3 rows; --resume ends where an uninterrupted run ends."""
    from tshc.search.runner import RunCheckpoint

    kw = dict(seed=3, n=8, n_restarts=2, n_iter=3, t_max=200, quiet=True)
    full = exp4.reproduce(tmp_path / "full", **kw)
    saves = {"n": 0}
    real_save = RunCheckpoint.save

    def save_then_stop(self, *a, **k):
        real_save(self, *a, **k)
        saves["n"] += 1
        if saves["n"] == 3:
            raise KeyboardInterrupt

    out = tmp_path / "cut"
    monkeypatch.setattr(RunCheckpoint, "save", save_then_stop)
    with pytest.raises(KeyboardInterrupt):
        exp4.reproduce(out, **kw)
    monkeypatch.setattr(RunCheckpoint, "save", real_save)
    rows = [json.loads(line) for line in (out / "log.jsonl").read_text().splitlines()]
    assert [(r["restart"], r["iteration"]) for r in rows] == [(0, 0), (0, 1), (0, 2)]
    assert not (out / "controller.json").exists()
    with pytest.raises(ValueError, match=r"started with other settings: seed \(3 -> 4\)"):
        exp4.reproduce(out, **{**kw, "seed": 4}, resume=True)
    again = exp4.reproduce(out, **kw, resume=True)
    a, b = read_controller(tmp_path / "full" / "controller.json"), read_controller(out / "controller.json")
    assert a["network"]["theta"] == b["network"]["theta"]
    strip = [{k: v for k, v in r.items() if k != "wall_time_s"} for r in map(json.loads, (out / "log.jsonl").open())]
    want = [
        {k: v for k, v in r.items() if k != "wall_time_s"}
        for r in map(json.loads, (tmp_path / "full" / "log.jsonl").open())
    ]
    assert strip == want and again["iterations"] == full["iterations"] == len(want)
    assert again["restarts"] == full["restarts"]
    with pytest.raises(FileExistsError, match="nothing to resume"):
        exp4.reproduce(out, **kw, resume=True)
