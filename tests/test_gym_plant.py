"""Gymnasium environments as plants: episodes, success rules, workers, certificates, ``tshc train`` with a [gym]."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
from click.testing import CliRunner
from gymnasium import spaces

from tshc.cli import cli
from tshc.engine import EvalResult
from tshc.files.config import ConfigError, load_config, parse_config
from tshc.gym import (
    GYM_FORMAT,
    GymEvaluator,
    GymFileError,
    GymImportRefused,
    GymnasiumMissingError,
    GymProblem,
    GymTask,
    evaluate_gym,
    gym_controller_dict,
    read_gym_controller,
    verify_gym_dict,
    verify_gym_file,
    write_gym_controller,
)
from tshc.gym.success import check_env_id_import
from tshc.problem.networks import MLP, RecurrentNet
from tshc.search.algorithm import SigmaRule, TSHCConfig
from tshc.search.runner import run_tshc
from tshc.search.train import train

REPO = Path(__file__).resolve().parents[1]
TOY_ID = "tshc-test/PointMass-v0"
MC_ID = "MountainCarContinuous-v0"


class PointMass(gym.Env):
    """1-D point mass under velocity control: ``x <- x + dt * a``, a in Box[-1, 3]; reward -1 per step.

    ``reset(options={"x0": .., "goal": ..})`` (x0 otherwise uniform in [-0.5, 0.5] from the seed);
    ``info["at_goal"] = |x - goal| < tol``; terminated when |x| > 5 or, with ``terminate_on_goal``, at the goal.
    With a zero-weight network the action is the midpoint 1.0 of the bounds: from x0 = 0 to goal 1 in 10 steps.
    """

    metadata = {"render_modes": []}

    def __init__(self, tol: float = 0.05, dt: float = 0.1, terminate_on_goal: bool = False, goal: float = 1.0):
        self.tol, self.dt, self.terminate_on_goal, self.goal0 = tol, dt, terminate_on_goal, goal
        self.observation_space = spaces.Box(np.array([-5.0, -10.0]), np.array([5.0, 10.0]), dtype=np.float64)
        self.action_space = spaces.Box(-1.0, 3.0, shape=(1,), dtype=np.float32)
        self.x, self.goal = 0.0, goal

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        options = options or {}
        self.goal = float(options.get("goal", self.goal0))
        self.x = float(options["x0"]) if "x0" in options else float(self.np_random.uniform(-0.5, 0.5))
        return self._obs(), {}

    def step(self, action):
        self.x += self.dt * float(action[0])
        at = abs(self.x - self.goal) < self.tol
        terminated = abs(self.x) > 5.0 or (self.terminate_on_goal and at)
        return self._obs(), -1.0, terminated, False, {"at_goal": at}

    def _obs(self) -> np.ndarray:
        return np.array([self.x, self.goal - self.x])


if TOY_ID not in gym.registry:
    gym.register(TOY_ID, entry_point=PointMass, max_episode_steps=50)


def past_half(obs, reward, terminated, truncated, info) -> bool:
    """Success predicate for the tests: x >= 0.45."""
    return bool(obs[0] >= 0.45)


def _toy(success="info:at_goal", tasks=None, network=None, **kw) -> GymProblem:
    tasks = tasks or (GymTask(0, {"x0": 0.0, "goal": 1.0}, 40),)
    return GymProblem(env_id=TOY_ID, tasks=tasks, network=network or MLP((2, 1)), success=success, **kw)


# ------------------------------------------------------------------------------------------------ episodes
def test_zero_network_hand_computed() -> None:
    """u = 0 -> a = midpoint 1.0 of [-1, 3]; x_k = 0.1 k reaches goal 1 (tol 0.05) at step 10; J = -10, P = -10."""
    p = _toy()
    assert p.obs_scale == (5.0, 10.0) and p.action_low == (-1.0,) and p.action_high == (3.0,)
    assert p.n_params == 3 and p.n_tasks == 1 and p.max_episode_steps == 50
    r = evaluate_gym(p, np.zeros((1, 3)), workers=1)
    assert isinstance(r, EvalResult)
    assert r.solved.tolist() == [[True]] and r.steps.tolist() == [[10]]
    assert r.path.tolist() == [[-10.0]] and r.ret.tolist() == [[-10.0]]
    assert np.allclose(r.final_state[0, 0], [1.0, 0.0], atol=1e-12)


def test_saturated_output_hits_the_lower_bound() -> None:
    """bias -20: tanh = -1 -> a = low = -1; from 0 to goal -1 in 10 steps."""
    p = _toy(tasks=(GymTask(0, {"x0": 0.0, "goal": -1.0}, 40),))
    r = evaluate_gym(p, np.array([[0.0, 0.0, -20.0]]), workers=1)
    assert r.solved[0, 0] and r.steps[0, 0] == 10


def test_success_rules() -> None:
    zero = np.zeros((1, 3))
    t_goal1 = GymTask(0, {"x0": 0.0, "goal": 1.0}, 40)
    # terminated = success: the env terminates at the goal
    r = evaluate_gym(_toy("terminated", env_kwargs={"terminate_on_goal": True}), zero, workers=1)
    assert r.solved[0, 0] and r.steps[0, 0] == 10
    # terminated never comes: the task's max_steps ends it, unsolved
    r = evaluate_gym(_toy("terminated", tasks=(GymTask(0, {"x0": 0.0}, 20),)), zero, workers=1)
    assert not r.solved[0, 0] and r.steps[0, 0] == 20 and r.ret[0, 0] == -20.0
    # a callable: x >= 0.45 first at step 5
    r = evaluate_gym(_toy(past_half), zero, workers=1)
    assert r.solved[0, 0] and r.steps[0, 0] == 5
    # t_goal consecutive steps: tol 0.15 holds at steps 9, 10, 11
    kw = {"env_kwargs": {"tol": 0.15}, "tasks": (t_goal1,)}
    assert evaluate_gym(_toy(**kw), zero, workers=1).steps[0, 0] == 9
    r = evaluate_gym(_toy(t_goal=3, **kw), zero, workers=1)
    assert r.solved[0, 0] and r.steps[0, 0] == 11
    # the env's TimeLimit (50) ends a task whose max_steps is larger; max_steps None means the env's limit
    r = evaluate_gym(_toy(tasks=(GymTask(0, {"x0": 0.0, "goal": -3.0}, 500),)), zero, workers=1)
    assert not r.solved[0, 0] and r.steps[0, 0] == 50
    assert _toy(tasks=(GymTask(3),)).tasks[0].max_steps == 50


def test_validation_names_fields() -> None:
    with pytest.raises(ValueError, match=r"^success: .*'terminated', 'info:KEY'"):
        _toy("done")
    with pytest.raises(ValueError, match=r"^t_goal: 2 must be 1 with success 'terminated'"):
        _toy("terminated", t_goal=2)
    with pytest.raises(ValueError, match=r"^network.layers: the first size must be 2"):
        _toy(network=MLP((3, 1)))
    with pytest.raises(ValueError, match=r"^network.layers: the last size must be 1"):
        _toy(network=MLP((2, 2)))
    with pytest.raises(ValueError, match=r"^obs_scale: .* 2 finite numbers > 0"):
        _toy(obs_scale=(1.0, 0.0))
    with pytest.raises(ValueError, match=r"^seed: -1 must be an integer in \[0, 2\*\*63 - 1\]"):
        GymTask(-1)
    with pytest.raises(ValueError, match=r"^max_steps: 0 must be an integer in \[1, 10000000\]"):
        GymTask(0, None, 0)
    with pytest.raises(ValueError, match=r"^env_id: .*only Box action spaces"):
        GymProblem(env_id="CartPole-v1", tasks=(GymTask(0),), network=MLP((4, 1)))
    with pytest.raises(ValueError, match=r"^env_id: cannot make 'NoSuchEnv-v0'"):
        GymProblem(env_id="NoSuchEnv-v0", tasks=(GymTask(0),), network=MLP((4, 1)))
    with pytest.raises(ValueError, match=r"^success: info has no key 'nope'"):
        evaluate_gym(_toy("info:nope"), np.zeros((1, 3)), workers=1)


def test_shapes_and_determinism_across_workers() -> None:
    """Random MLP and GRU candidates on seeded toy tasks and on MountainCarContinuous: workers 1 and 2 (and
    chunk 1) give identical results."""
    rng = np.random.default_rng(7)
    toy_tasks = (GymTask(0, None, 30), GymTask(1, {"goal": -1.0}, 30), GymTask(2, {"goal": 2.0}, 30))
    toy_mlp = _toy(tasks=toy_tasks, network=MLP((2, 4, 1)))
    toy_gru = _toy(tasks=toy_tasks, network=RecurrentNet("gru", (2, 3, 1)))
    mc = GymProblem(env_id=MC_ID, tasks=(GymTask(0, None, 300), GymTask(1, None, 300)), network=MLP((2, 4, 1)))
    for p in (toy_mlp, toy_gru, mc):
        thetas = rng.normal(0.0, 3.0, (6, p.n_params))
        ref = evaluate_gym(p, thetas, workers=1)
        assert ref.solved.shape == (6, p.n_tasks) and ref.solved.dtype == bool
        assert ref.steps.dtype == np.int64 and ref.final_state.shape == (6, p.n_tasks, 2)
        assert np.array_equal(ref.path, -ref.steps.astype(np.float64))
        with GymEvaluator(p, workers=2, chunk=1) as ev:
            first, second = ev(thetas), ev(thetas[::-1])
        for name in ("solved", "steps", "path", "ret", "final_state"):
            assert np.array_equal(getattr(first, name), getattr(ref, name)), name
            assert np.array_equal(getattr(second, name), getattr(ref, name)[::-1]), name
    assert evaluate_gym(toy_gru, np.zeros((1, toy_gru.n_params)), workers=1).steps[0, 0] > 0


def test_run_tshc_mountaincar_workers_independent() -> None:
    """run_tshc with a GymEvaluator: the same theta* and history with 1 and 2 workers (tiny budget, 2 tasks)."""
    p = GymProblem(env_id=MC_ID, tasks=(GymTask(0), GymTask(1)), network=MLP((2, 4, 1)))
    cfg = TSHCConfig(n_restarts=1, n_iter=2, n=4, sigma=SigmaRule(mode="constant", value=5.0), early_break=False)
    runs = []
    for workers in (1, 2):
        with GymEvaluator(p, workers) as ev:
            runs.append(run_tshc(p, cfg, 3, evaluate=ev))
    a, b = runs
    assert np.array_equal(a.theta, b.theta) and (a.n_solved, a.path, a.ret) == (b.n_solved, b.path, b.ret)
    strip = [[{k: v for k, v in r.items() if k != "wall_time_s"} for r in run.history] for run in runs]
    assert strip[0] == strip[1] and a.rollout_steps == b.rollout_steps > 0


# ------------------------------------------------------------------------------------------------ certificate
def test_certificate_round_trip_and_edited_claims(tmp_path: Path) -> None:
    p = _toy(tasks=(GymTask(0, {"x0": 0.0, "goal": 1.0}, 40), GymTask(5, None, 40)))
    theta = np.array([0.1, -0.2, 0.05])
    res = evaluate_gym(p, theta[None], workers=1)
    doc = gym_controller_dict(p, theta, res)
    assert doc["format"] == GYM_FORMAT and doc["success"] == {"rule": "info", "key": "at_goal"}
    assert doc["env"] == {"id": TOY_ID, "kwargs": {}, "max_episode_steps": 50}
    assert doc["gymnasium_version"] == gym.__version__ and doc["obs_scale"] == [5.0, 10.0]
    path = write_gym_controller(tmp_path / "c.json", doc)
    assert read_gym_controller(path)["network"]["theta"] == theta.tolist()
    assert verify_gym_file(path) == []
    bad = json.loads(path.read_text())
    bad["tasks"][0]["result"]["steps"] += 1
    bad["tasks"][1]["result"]["ret"] += 0.5
    issues = verify_gym_dict(bad)
    assert any(i.startswith("tasks[0]: claims steps=") for i in issues)
    assert any(i.startswith("tasks[1]: claims ret=") for i in issues)
    bad = json.loads(path.read_text())
    bad["tasks"][0]["result"]["solved"] = not bad["tasks"][0]["result"]["solved"]
    assert any("claims solved=" in i for i in verify_gym_dict(bad))
    bad = json.loads(path.read_text())
    bad["network"]["theta"] = [0.0]
    with pytest.raises(GymFileError, match=r"^network.theta: must list 3 numbers"):
        verify_gym_dict(bad)
    bad = json.loads(path.read_text())
    bad["tasks"][0]["max_steps"] = 0
    with pytest.raises(GymFileError, match=r"^tasks\[0\].max_steps: 0 must be an integer in \[1, 10000000\]"):
        verify_gym_dict(bad)
    # tshc verify dispatches on the format: exit 0, and 1 for an edited claim
    runner = CliRunner()
    ok = runner.invoke(cli, ["verify", str(path)])
    assert ok.exit_code == 0 and "ok, 2 tasks re-simulated" in ok.output
    edited = json.loads(path.read_text())
    edited["tasks"][0]["result"]["steps"] += 1
    (tmp_path / "bad.json").write_text(json.dumps(edited))
    assert runner.invoke(cli, ["verify", str(tmp_path / "bad.json")]).exit_code == 1


def test_predicate_import_needs_consent(tmp_path: Path) -> None:
    p = _toy(past_half)
    doc = gym_controller_dict(p, np.zeros(3))
    assert doc["success"]["rule"] == "callable" and doc["success"]["import_path"] == f"{__name__}:past_half"
    path = write_gym_controller(tmp_path / "c.json", doc)
    with pytest.raises(GymImportRefused, match=r"^success.import_path: .* would be imported and run"):
        verify_gym_file(path)
    with pytest.raises(GymImportRefused):
        verify_gym_file(path, allow_import="other_module:past_half")
    assert verify_gym_file(path, allow_import=True) == []
    assert verify_gym_file(path, allow_import=[f"{__name__}:past_half"]) == []
    runner = CliRunner()
    assert runner.invoke(cli, ["verify", str(path)]).exit_code == 2
    assert runner.invoke(cli, ["verify", str(path), "--allow-import", f"{__name__}:past_half"]).exit_code == 0
    with pytest.raises(ValueError, match=r"^success: .* has no import path"):
        gym_controller_dict(_toy(lambda *a: True), np.zeros(3))


def test_predicate_source_hash_mismatch_refused(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    mod = tmp_path / "tshc_gym_test_predicate.py"
    mod.write_text("def reached(obs, reward, terminated, truncated, info):\n    return bool(info['at_goal'])\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    import importlib

    m = importlib.import_module("tshc_gym_test_predicate")
    try:
        doc = gym_controller_dict(_toy(m.reached), np.zeros(3))
        assert doc["tasks"][0]["result"]["steps"] == 10
        assert verify_gym_dict(doc, allow_import=True) == []
        mod.write_text(mod.read_text() + "# edited\n")
        with pytest.raises(GymImportRefused, match=r"^success.module_sha256: the source of module"):
            verify_gym_dict(doc, allow_import=True)
    finally:
        sys.modules.pop("tshc_gym_test_predicate", None)


def test_missing_gymnasium_message(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setitem(sys.modules, "gymnasium", None)
    with pytest.raises(GymnasiumMissingError, match=r"pip install 'tshc\[gym\]'"):
        _toy()
    with pytest.raises(ConfigError, match=r"^gym: gymnasium is not installed.*pip install 'tshc\[gym\]'"):
        parse_config({"gym": {"env_id": TOY_ID, "seeds": [0]}, "network": {"layers": [2, 1]}})


def test_core_imports_without_gymnasium() -> None:
    code = (
        "import sys; sys.modules['gymnasium'] = None\n"
        "import tshc.gym.plant, tshc.files.config, tshc.search.train, tshc.cli, tshc.search.runner\n"
        "print('ok')\n"
    )
    env = dict(os.environ, PYTHONPATH=str(REPO / "src") + os.pathsep + os.environ.get("PYTHONPATH", ""))
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, timeout=60)
    assert out.returncode == 0 and out.stdout.strip() == "ok", out.stderr


# ------------------------------------------------------------------------------------------------ tshc train
TOY_TOML = f"""\
[gym]
env_id = "{TOY_ID}"
success = "info:at_goal"
tasks = [
    {{seed = 0, options = {{x0 = 0.0, goal = 1.0}}}},
    {{seed = 1, options = {{x0 = 0.0, goal = -1.0}}}},
    {{seed = 2}},
]
max_steps = 40
workers = 1

[network]
layers = [2, 4, 1]

[tshc]
n_restarts = 2
n_iter = 3
n = 6
early_break = false

[run]
seed = 5
"""


def _log(run_dir: Path) -> list[dict]:
    rows = [json.loads(ln) for ln in (run_dir / "log.jsonl").read_text().splitlines() if ln.strip()]
    for r in rows:
        r.pop("wall_time_s")
    return rows


def test_gym_config_validation(tmp_path: Path) -> None:
    cfg = tmp_path / "toy.toml"
    cfg.write_text(TOY_TOML)
    spec = load_config(cfg)
    assert spec.backend == "gym" and spec.problem.n_tasks == 3 and spec.problem.tasks[2].max_steps == 40
    assert "workers" not in spec.fingerprint()["config"]["gym"]
    for key, value, msg in (
        ("gym.max_steps", "0", r"^gym.max_steps: 0 must be an integer in \[1, 10000000\]"),
        ("gym.workers", "0", r"^gym.workers: 0 must be an integer in \[1, 1024\]"),
        ("gym.colour", "1", r"^gym: unknown key\(s\) \['colour'\]"),
        ("gym.seeds", "[1, 2]", r"^gym.seeds: give exactly one of"),
        ("network.layers", "[3, 1]", r"^network.layers: the first size must be 2"),
        ("gym.success", '"info:"', r"^gym.success: 'info:'"),
        ("gym.t_goal", "2", r"^gym.t_goal"),
        ("run.backend", '"numba"', r"^backend: 'numba' does not apply to a \[gym\] config"),
    ):
        with pytest.raises(ConfigError, match=msg):
            load_config(
                cfg, overrides=[f"{key}={value}"] + (["gym.success='terminated'"] if key == "gym.t_goal" else [])
            )
    callable_cfg = [f'gym.success={{callable = "{__name__}:past_half"}}']
    with pytest.raises(ConfigError, match=r"^gym.success.callable: .* would be imported and run; .*--allow-import"):
        load_config(cfg, overrides=callable_cfg)
    assert (
        load_config(cfg, overrides=callable_cfg, allow_import=(f"{__name__}:past_half",)).problem.success is past_half
    )
    with pytest.raises(ConfigError, match=r"^--allow-import: applies to configs with a \[gym\] section only"):
        parse_config({}, allow_import=("a:b",))
    example = load_config(REPO / "examples" / "mountaincar.toml")
    assert example.problem.env_id == MC_ID and example.problem.n_tasks >= 16


def test_train_cli_end_to_end_and_resume(tmp_path: Path) -> None:
    """``tshc train`` on the toy env; a run interrupted after 2 iterations and resumed (``--resume`` from the
    checkpoint, on 2 workers) ends with the same theta*, log and controller file."""
    cfg = tmp_path / "toy.toml"
    cfg.write_text(TOY_TOML)
    runner = CliRunner()
    a = tmp_path / "a"
    res = runner.invoke(cli, ["train", str(cfg), "--out", str(a), "--quiet"])
    assert res.exit_code == 0, res.output
    assert "verify ok" in res.output
    summary = json.loads((a / "summary.json").read_text())
    assert summary["verify_ok"] and summary["iterations"] == 6 and summary["backend"] == "gym"
    ctrl = json.loads((a / "controller.json").read_text())
    assert ctrl["format"] == GYM_FORMAT and ctrl["training"]["iterations"] == 6

    b = tmp_path / "b"
    calls = []

    def stop_after_two(line: str) -> None:
        calls.append(line)
        if len(calls) == 2:
            raise KeyboardInterrupt

    out = train(load_config(cfg), b, progress=stop_after_two)
    assert out.interrupted and out.controller_written
    assert read_gym_controller(b / "controller.json")["training"]["interrupted"] is True
    res = runner.invoke(cli, ["train", "--resume", "--out", str(b), "--quiet", "--set", "gym.workers=2"])
    assert res.exit_code == 0, res.output
    ctrl_b = json.loads((b / "controller.json").read_text())
    assert ctrl_b["network"]["theta"] == ctrl["network"]["theta"]
    assert [t["result"] for t in ctrl_b["tasks"]] == [t["result"] for t in ctrl["tasks"]]
    assert _log(b) == _log(a)
    assert json.loads((b / "summary.json").read_text())["resumes"] == 1
    assert runner.invoke(cli, ["verify", str(b / "controller.json")]).exit_code == 0
    again = runner.invoke(cli, ["train", "--resume", "--out", str(b), "--quiet"])
    assert again.exit_code == 0 and "already complete" in again.output


def test_an_env_id_that_imports_a_module_needs_consent(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """``module:id`` makes gymnasium import the module: a file naming one is refused unless the user names the id."""
    marker = tmp_path / "imported"
    (tmp_path / "tshc_probe_envs.py").write_text(f"open({str(marker)!r}, 'w').write('ran')\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    doc = gym_controller_dict(_toy(), np.zeros(3))
    doc["env"]["id"] = "tshc_probe_envs:Toy-v0"
    path = tmp_path / "c.json"
    path.write_text(json.dumps(doc))
    result = CliRunner().invoke(cli, ["verify", str(path)])
    assert result.exit_code == 2, result.output
    assert "env.id: 'tshc_probe_envs:Toy-v0' would import and run the module 'tshc_probe_envs'" in result.output
    assert "--allow-import tshc_probe_envs:Toy-v0" in result.output
    cfg = tmp_path / "toy.toml"
    cfg.write_text(TOY_TOML)
    with pytest.raises(ConfigError, match=r"^gym.env_id: 'tshc_probe_envs:Toy-v0' would import and run"):
        load_config(cfg, overrides=['gym.env_id="tshc_probe_envs:Toy-v0"'])
    assert not marker.exists()
    with pytest.raises(GymImportRefused, match=r"^env.id: "):
        verify_gym_file(path, allow_import="tshc_probe_envs:Other-v0")
    assert not marker.exists()
    check_env_id_import("tshc.gym.envs:tshc/KinematicBicycle-v0", False, "env.id")  # tshc's own: no consent needed
    check_env_id_import("tshc_probe_envs:Toy-v0", ["tshc_probe_envs:Toy-v0"], "env.id")
    with pytest.raises(GymImportRefused, match=r"^gym.env_id: "):
        check_env_id_import("tshc_probe_envs:Toy-v0", False, "gym.env_id")
