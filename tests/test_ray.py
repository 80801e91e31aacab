"""Distributed evaluation: the counter noise stream, and the ray backend against numba, bit for bit.

The noise-stream and config tests need no Ray; the others share one local Ray (2 CPUs, 2 workers) started once for
the module by the ``cluster`` fixture (skipped when the ``ray`` extra is missing). The fault-injection tests run
last: they kill a worker process through the ``TSHC_RAY_FAULT_FILE`` hook of ``tshc.engine.ray_backend``.
"""

from __future__ import annotations

import json
import threading
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from tshc.cli import cli
from tshc.engine import evaluate
from tshc.files.config import ConfigError, parse_config
from tshc.search.algorithm import CandidateSpec, SigmaRule, TSHCConfig, TSHCState, candidate_rows, init, noise_key
from tshc.search.runner import run_tshc
from tshc.search.train import train

#: 3 headings x 300 steps (as tests/test_train.py's TINY), counter noise.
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
n_iter = 3
n = 14
early_break = false
noise = "counter"
[tshc.sigma]
mode = "random"
lo = 10.0
hi = 1000.0
[run]
seed = 5
backend = "numba"
"""
FIELDS = ("solved", "steps", "path", "ret", "final_state")


def _doc() -> dict:
    import tomllib

    return tomllib.loads(TINY)


def _problem():
    return parse_config(_doc()).problem


def _config(**kw) -> TSHCConfig:
    base = dict(n_restarts=2, n_iter=3, n=14, early_break=False, noise="counter", sigma=SigmaRule("random"))
    return TSHCConfig(**{**base, **kw})


def _same(a, b) -> None:
    for f in FIELDS:
        np.testing.assert_array_equal(getattr(a, f), getattr(b, f), err_msg=f, strict=True)


def _history(res) -> list[dict]:
    return [{k: v for k, v in row.items() if k != "wall_time_s"} for row in res.history]


# ------------------------------------------------------------------------------------------- noise streams
def test_pcg_stream_is_unchanged() -> None:
    """noise="pcg" (default) draws theta, then zeta, from the one PCG64 generator, as without Ray."""
    cfg = TSHCConfig(n=5, sigma=SigmaRule("constant", value=3.0))
    assert cfg.noise == "pcg"
    st = init(cfg, 4, 2, seed=11)
    rng = np.random.Generator(np.random.PCG64(11))
    theta = rng.normal(0.0, cfg.init_std, 4)
    want = theta[None, :] + 3.0 * rng.standard_normal((5, 4))
    np.testing.assert_array_equal(st.ask(), want, strict=True)
    with pytest.raises(ValueError, match="tshc.noise: 'pcg' has no candidate spec"):
        st.ask_spec()


def test_counter_rows_any_split() -> None:
    """Rows materialised in any chunks equal ask(); row j is the documented Philox row."""
    st = init(_config(n=9), 6, 3, seed=4)
    spec = st.ask_spec()
    full = st.ask()
    np.testing.assert_array_equal(spec.rows(), full, strict=True)
    for cuts in ([0, 9], [0, 1, 9], [0, 4, 5, 9], list(range(10))):
        parts = [candidate_rows(spec, a, b) for a, b in zip(cuts[:-1], cuts[1:], strict=True)]
        np.testing.assert_array_equal(np.vstack(parts), full, strict=True)
    key = np.array(noise_key(4, 0, 0), dtype=np.uint64)
    z3 = np.random.Generator(np.random.Philox(key=key, counter=np.array([0, 3, 0, 0], dtype=np.uint64)))
    np.testing.assert_array_equal(full[3], st.theta + spec.sigma * z3.standard_normal(6), strict=True)
    assert not np.array_equal(full, init(_config(n=9, noise="pcg"), 6, 3, seed=4).ask())
    with pytest.raises(ValueError, match=r"rows: \[3, 10\)"):
        candidate_rows(spec, 3, 10)


def test_counter_keys_differ_per_iteration_and_resume() -> None:
    """Each (seed, restart, iteration) has its own key; a checkpoint between ask and tell replays the same spec."""
    assert len({noise_key(s, r, i) for s in (0, 1) for r in (0, 1) for i in (0, 1, 2)}) == 12
    problem = _problem()
    cfg = _config(n=6)
    st = init(cfg, problem.n_params, problem.n_tasks, seed=2)
    st.tell(evaluate(problem, st.ask(), "numba"))
    spec = st.ask_spec()
    again = TSHCState.from_state_dict(json.loads(json.dumps(st.state_dict())))
    assert again.ask_spec().key == spec.key and again.ask_spec().sigma == spec.sigma
    np.testing.assert_array_equal(again.ask(), spec.rows(), strict=True)
    # tell() after ask_spec() alone (no matrix) selects the same theta as after ask()
    a, b = init(cfg, problem.n_params, problem.n_tasks, 2), init(cfg, problem.n_params, problem.n_tasks, 2)
    res = evaluate(problem, a.ask(), "numba")
    b.ask_spec()
    a.tell(res), b.tell(res)
    np.testing.assert_array_equal(a.theta, b.theta, strict=True)


def test_noise_and_backend_validation() -> None:
    with pytest.raises(ValueError, match="tshc.noise: 'philox' is not one of pcg, counter"):
        TSHCConfig(noise="philox")
    doc = _doc()
    doc["tshc"]["noise"] = "sobol"
    with pytest.raises(ConfigError, match="tshc.noise: 'sobol' is not one of pcg, counter"):
        parse_config(doc)
    doc = _doc()
    doc["run"]["backend"] = "dask"
    with pytest.raises(ConfigError, match="run.backend: 'dask' is not one of numba, ray"):
        parse_config(doc)
    doc["run"]["backend"] = "ray"
    assert parse_config(doc).backend == "ray"
    assert TSHCConfig.from_dict(_config().to_dict()).noise == "counter"


def test_workers_option_needs_ray_backend(tmp_path: Path) -> None:
    cfg = tmp_path / "tiny.toml"
    cfg.write_text(TINY, encoding="utf-8")
    r = CliRunner().invoke(cli, ["train", str(cfg), "--out", str(tmp_path / "run"), "--workers", "2", "--quiet"])
    assert r.exit_code == 2 and "--workers: applies to --backend ray only" in r.output
    assert not (tmp_path / "run" / "controller.json").exists()


# ------------------------------------------------------------------------------------------- ray backend
@pytest.fixture(scope="module")
def cluster(tmp_path_factory: pytest.TempPathFactory):
    """A local Ray with 2 CPUs and a warm pool of 2 workers; the fault hook points at a file the tests create."""
    ray = pytest.importorskip("ray")
    from tshc.engine import ray_backend

    flag = tmp_path_factory.mktemp("ray") / "kill-a-worker"
    if ray.is_initialized():
        ray.shutdown()
    ray.init(
        num_cpus=2,
        include_dashboard=False,
        log_to_driver=False,
        runtime_env={"env_vars": {ray_backend.FAULT_ENV: str(flag)}},
    )
    problem = _problem()
    ev = ray_backend.RayEvaluator(problem, workers=2)
    warm = threading.Thread(target=ev.warm_up)
    warm.start()
    evaluate(problem, np.zeros((1, problem.n_params)), "numba")  # the driver's kernel compiles meanwhile
    warm.join()
    yield {"problem": problem, "flag": flag, "ray_backend": ray_backend}
    ray.shutdown()


def _batch(problem, n: int = 23, seed: int = 0) -> np.ndarray:
    return np.random.default_rng(seed).normal(0.0, 30.0, (n, problem.n_params))


def test_evaluate_ray_equals_numba(cluster: dict) -> None:
    problem, rb = cluster["problem"], cluster["ray_backend"]
    thetas = _batch(problem)
    ref = evaluate(problem, thetas, "numba")
    assert ref.solved.any() or np.isinf(ref.ret).any() or ref.steps.min() < ref.steps.max()  # a mixed batch
    _same(evaluate(problem, thetas, "ray"), ref)
    for workers, chunk in ((1, None), (1, 4), (2, 1), (2, 7), (2, 100)):
        ev = rb.RayEvaluator(problem, workers=workers, chunk=chunk)
        _same(ev.evaluate(thetas), ref)
    spec = init(_config(n=17), problem.n_params, problem.n_tasks, seed=9).ask_spec()
    ref = evaluate(problem, spec.rows(), "numba")
    for workers, chunk in ((1, 5), (2, 3), (2, None)):
        _same(rb.RayEvaluator(problem, workers=workers, chunk=chunk).evaluate_spec(spec), ref)


def test_ray_evaluator_validation(cluster: dict) -> None:
    problem, rb = cluster["problem"], cluster["ray_backend"]
    with pytest.raises(ValueError, match=r"workers: 3 x 1 CPU exceeds the cluster's 2 CPUs; allowed are 1..2"):
        rb.RayEvaluator(problem, workers=3)
    with pytest.raises(ValueError, match="chunk: 0 must be an integer >= 1"):
        rb.RayEvaluator(problem, chunk=0)
    with pytest.raises(ValueError, match="precision: 'float16' is not one of"):
        rb.RayEvaluator(problem, precision="float16")
    with pytest.raises(ValueError, match="thetas: each candidate needs"):
        rb.RayEvaluator(problem).evaluate(np.zeros((2, problem.n_params + 1)))
    empty = rb.RayEvaluator(problem).evaluate(np.zeros((0, problem.n_params)))
    assert empty.solved.shape == (0, problem.n_tasks) and empty.final_state.shape == (0, problem.n_tasks, 4)
    bad = CandidateSpec(theta=np.zeros(problem.n_params - 1), sigma=1.0, key=(1, 2), n=3)
    with pytest.raises(ValueError, match="spec.theta: needs"):
        rb.RayEvaluator(problem).evaluate_spec(bad)


def test_training_bitwise_numba_ray(cluster: dict) -> None:
    """theta* and the whole history: numba == ray with 1 and 2 workers and several chunk sizes."""
    problem = cluster["problem"]
    cfg = _config()
    ref = run_tshc(problem, cfg, seed=5, backend="numba")
    assert ref.theta is not None
    for opts in ({"workers": 1}, {"workers": 1, "chunk": 5}, {"workers": 2, "chunk": 3}, {"workers": 2}):
        got = run_tshc(problem, cfg, seed=5, backend="ray", ray_options=opts)
        np.testing.assert_array_equal(got.theta, ref.theta, strict=True)
        assert _history(got) == _history(ref), opts
    # noise="pcg" on ray ships the matrices and is bit-identical as well
    pcg = _config(noise="pcg")
    ref = run_tshc(problem, pcg, seed=5, backend="numba")
    got = run_tshc(problem, pcg, seed=5, backend="ray", ray_options={"workers": 2, "chunk": 4})
    np.testing.assert_array_equal(got.theta, ref.theta, strict=True)


def test_cli_train_ray_equals_numba(cluster: dict, tmp_path: Path) -> None:
    cfg = tmp_path / "tiny.toml"
    cfg.write_text(TINY, encoding="utf-8")
    runs = {}
    for name, extra in (("numba", []), ("ray", ["--backend", "ray", "--workers", "2", "--chunk", "4"])):
        out = tmp_path / name
        r = CliRunner().invoke(cli, ["train", str(cfg), "--out", str(out), *extra])
        assert r.exit_code == 0, r.output
        runs[name] = (
            json.loads((out / "summary.json").read_text()),
            [{k: v for k, v in json.loads(ln).items() if k != "wall_time_s"} for ln in open(out / "log.jsonl")],
        )
    assert "ray: cluster" in r.output
    (s_n, log_n), (s_r, log_r) = runs["numba"], runs["ray"]
    assert s_r["backend"] == "ray" and s_r["verify_ok"]
    assert s_r["theta_star"] == s_n["theta_star"] and log_r == log_n
    doc = json.loads((tmp_path / "ray" / "controller.json").read_text())
    assert doc["training"]["config"]["backend"] == "ray"


def test_resume_numba_run_on_ray(cluster: dict, tmp_path: Path) -> None:
    """A numba run interrupted after 2 iterations continues on ray and ends as the uninterrupted run."""
    doc = _doc()
    spec = parse_config(doc)
    full = train(spec, tmp_path / "full").summary
    assert full is not None
    seen = []

    def stop(line: str) -> None:
        seen.append(line)
        if len(seen) == 2:
            raise KeyboardInterrupt

    assert train(spec, tmp_path / "cut", progress=stop).interrupted
    ray_spec = parse_config(doc, backend="ray")  # as --backend ray
    done = train(ray_spec, tmp_path / "cut", resume=True, ray_options={"workers": 2, "chunk": 5}).summary
    assert done is not None and done["resumes"] == 1 and done["backend"] == "ray"
    assert done["theta_star"] == full["theta_star"]
    # numba and ray give the same bits, so either may continue the other; another precision may not
    with pytest.raises(ValueError, match="--precision: 'float32' differs from the checkpoint's 'float64'"):
        train(parse_config(doc, precision="float32"), tmp_path / "cut", resume=True)


# ------------------------------------------------------------------------------------------- faults (last)
def test_killed_worker_chunk_is_rerun(cluster: dict) -> None:
    """The only worker dies mid-iteration: its chunks wait for the restarted worker; the result is unchanged."""
    problem, rb, flag = cluster["problem"], cluster["ray_backend"], cluster["flag"]
    spec = init(_config(n=20), problem.n_params, problem.n_tasks, seed=3).ask_spec()
    ref = evaluate(problem, spec.rows(), "numba")
    ev = rb.RayEvaluator(problem, workers=1, chunk=3)
    (before,) = ev.pids()
    flag.write_text("kill one worker\n")
    got = ev.evaluate_spec(spec)
    assert not flag.exists()  # the worker took the flag and exited
    assert ev.resubmitted >= 1
    _same(got, ref)
    (after,) = ev.pids()  # Ray restarted the dead actor in a new process
    assert after != before


def test_killed_worker_during_training(cluster: dict) -> None:
    """One of 2 workers dies during a training: its chunk runs on the other one; theta* and history unchanged."""
    problem, flag = cluster["problem"], cluster["flag"]
    cfg = _config(n_restarts=1)
    ref = run_tshc(problem, cfg, seed=8, backend="numba")
    flag.write_text("kill one worker\n")
    got = run_tshc(problem, cfg, seed=8, backend="ray", ray_options={"workers": 2, "chunk": 2})
    assert not flag.exists()
    np.testing.assert_array_equal(got.theta, ref.theta, strict=True)
    assert _history(got) == _history(ref)


def test_no_retries_left_is_an_error(cluster: dict) -> None:
    problem, rb, flag = cluster["problem"], cluster["ray_backend"], cluster["flag"]
    ev = rb.RayEvaluator(problem, workers=2, chunk=4, max_retries=0)
    flag.write_text("kill one worker\n")
    with pytest.raises(RuntimeError, match=r"ray: rows \[\d+, \d+\) failed 1 times"):
        ev.evaluate(_batch(problem, n=12))
