"""The plant seam: a user plant outside the package through kernel, reference, controller file and cache.

The point mass of ``tests/plants/point_mass.py`` (x'' = F / m, Euler) has hand-computable answers; the kernel is
generated from its scalar step and must equal the plain-Python reference; a controller file records the plant's
source hash and is refused when the plant's code changed; kernels are cached on disk per plant source.
"""

from __future__ import annotations

import dataclasses
import math
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from tshc.cli import cli
from tshc.engine import evaluate, trajectories
from tshc.engine.codegen import PlantCodeError, plant_function_source
from tshc.files.controller_file import controller_dict, problem_from_dict, verify
from tshc.plants import PlantError, get_plant, load_plant_ref
from tshc.problem import Problem
from tshc.problem.features import Features
from tshc.problem.networks import MLP
from tshc.problem.tasks import Task

#: with -n 2 this file's tests run on one worker: they share its kernels (pytest-xdist --dist loadgroup)
pytestmark = pytest.mark.xdist_group("plant_seam")

HERE = Path(__file__).parent
ROOT = HERE.parent
PLANT_FILE = HERE / "plants" / "point_mass.py"


@pytest.fixture()
def plant_copy(tmp_path: Path) -> Path:
    """A private copy of the point-mass module (tests edit it)."""
    p = tmp_path / "point_mass.py"
    shutil.copy(PLANT_FILE, p)
    return p


def problem(plant_ref: str, tasks=None) -> Problem:
    plant = load_plant_ref(plant_ref)
    tasks = tasks or [
        Task(start=(0.0, 0.0), goal=(g, 0.0), tolerance={"x": 0.05, "v": 0.05}, t_max=200) for g in (0.5, -1.0, 2.0)
    ]
    return Problem(
        tasks=tasks,
        network=MLP((3, 6, 1)),
        features=Features("delta"),
        model=plant.params(),
        model_name=plant.name,
        vvc=__import__("tshc.problem.constraints", fromlist=["VVC"]).VVC("none"),
    )


def test_zero_network_matches_hand_computation() -> None:
    """theta = 0: output 0, force = middle of the window. From rest with window [-1, 1] and rate 4 N/s * 0.05 s
    the first window is [-0.2, 0.2], so F = 0 every step: the mass stays at x = 0; the task at x = 0.5 fails."""
    p = problem(f"{PLANT_FILE}:PLANT")
    r = evaluate(p, np.zeros((1, p.n_params)), "numba")
    assert not r.solved.any()
    assert (r.steps == 200).all()
    assert np.array_equal(r.final_state[0], np.zeros((3, 2)))
    assert (r.path == 0).all()  # no path hook: P = 0


def test_constant_force_follows_the_euler_recursion() -> None:
    """A network whose output is tanh(b) = const: the force ramps at the rate limit to the scaled value; the
    trajectory equals the hand-written Euler recursion of the windows."""
    p = problem(
        f"{PLANT_FILE}:PLANT", [Task(start=(0.0, 0.0), goal=(5.0, 0.0), tolerance={"x": 0.01, "v": 0.01}, t_max=40)]
    )
    theta = np.zeros(p.n_params)
    theta[-1] = 0.5  # output bias
    a = np.tanh(0.5)
    tr = trajectories(p, theta)[0]
    x = v = f_prev = 0.0
    ts, m = 0.05, 2.0
    for t in range(40):
        lo, hi = max(-1.0, f_prev - 4.0 * ts), min(1.0, f_prev + 4.0 * ts)
        f = lo + (a + 1.0) * 0.5 * (hi - lo)
        x, v = x + ts * v, v + ts * f / m
        f_prev = f
        assert tr["controls"][t, 0] == pytest.approx(f, rel=1e-12, abs=1e-15)
        assert tr["states"][t + 1] == pytest.approx([x, v], rel=1e-12, abs=1e-15)


def test_kernel_equals_reference_for_random_thetas() -> None:
    p = problem(f"{PLANT_FILE}:PLANT")
    th = np.random.default_rng(3).standard_normal((16, p.n_params)) * 3.0
    a, b = evaluate(p, th, "numba"), evaluate(p, th, "python")
    assert (a.solved == b.solved).all() and (a.steps == b.steps).all()
    np.testing.assert_allclose(a.final_state, b.final_state, rtol=1e-9, atol=1e-12)


@pytest.mark.slow
def test_float32_kernel_of_a_user_plant_follows_the_float64_one() -> None:
    """The float32 search kernel of a user plant: the same shapes, final states within 1e-4 of the float64
    kernel's where both end at the same step (the built-ins' float32 kernels run in the default set)."""
    p = problem(f"{PLANT_FILE}:PLANT")
    th = np.random.default_rng(3).standard_normal((16, p.n_params)) * 0.5  # unsaturated: no chaotic growth
    a, f32 = evaluate(p, th, "numba"), evaluate(p, th, "numba", "float32")
    assert f32.final_state.shape == a.final_state.shape == (16, 3, 2)
    same = f32.steps == a.steps
    assert same.mean() > 0.5
    np.testing.assert_allclose(f32.final_state[same], a.final_state[same], rtol=1e-4, atol=1e-4)


def test_controller_file_records_the_plant_and_refuses_a_changed_one(plant_copy: Path) -> None:
    ref = f"{plant_copy}:PLANT"
    p = problem(ref)
    theta = np.random.default_rng(1).standard_normal(p.n_params)
    doc = controller_dict(p, theta, results=evaluate(p, theta[None], "python"))
    assert doc["format"] == "tshc-controller/2"
    rec = doc["model"]["plant"]
    assert rec["states"] == ["x", "v"] and rec["controls"] == ["force"] and len(rec["source_sha256"]) == 64
    p2, th2 = problem_from_dict(doc)
    assert p2.model_name == "point_mass" and np.array_equal(th2, theta)
    assert verify(doc, backend="python") == []
    # the plant's code changes: the same name now refers to other code
    plant_copy.write_text(plant_copy.read_text().replace("u[0] / p.mass", "u[0] / p.mass * 1.01"))
    load_plant_ref(ref)
    with pytest.raises(PlantError, match=r"model\.plant\.source_sha256: .*code changed") as e:
        problem_from_dict(doc)
    assert f"loaded from {plant_copy.resolve()} has" in str(e.value)  # the file, not an internal module name
    issues = verify(doc)
    assert len(issues) == 1 and issues[0].startswith("invalid controller file: model.plant.source_sha256")


def test_a_file_never_imports_its_plant(tmp_path: Path) -> None:
    """A file naming an unknown plant is refused with the --plant hint; nothing is imported."""
    p = problem(f"{PLANT_FILE}:PLANT")
    theta = np.zeros(p.n_params)
    doc = controller_dict(p, theta, results=evaluate(p, theta[None], "python"))
    doc["model"]["name"] = "not_loaded_plant"
    with pytest.raises(PlantError, match=r"nor a loaded one \(loaded now: .*point_mass.*\).*--plant") as e:
        problem_from_dict(doc)
    # the path is the file's word: the message says that passing it runs that code, and whose code has its hash
    sha, ref = doc["model"]["plant"]["source_sha256"], doc["model"]["plant"]["ref"]
    assert f"the file names {ref!r} as its plant's code, and --plant {ref} would import and run that code" in str(
        e.value
    )
    assert f"source hash {sha[:16]}... is that of the plant 'point_mass' loaded from {PLANT_FILE}" in str(e.value)


def test_cli_verify_needs_plant_option(tmp_path: Path, plant_copy: Path) -> None:
    from tshc.files.controller_file import write_controller

    ref = f"{plant_copy}:PLANT"
    p = problem(ref)
    theta = np.zeros(p.n_params)
    path = write_controller(tmp_path / "c.json", controller_dict(p, theta, results=evaluate(p, theta[None], "python")))
    env = dict(os.environ)
    base = [sys.executable, "-m", "tshc", "verify", str(path), "--backend", "python"]
    r = subprocess.run(base, capture_output=True, text=True, env=env)
    assert r.returncode == 2 and "--plant" in r.stderr
    r = subprocess.run(base + ["--plant", ref], capture_output=True, text=True, env=env)
    assert r.returncode == 0, r.stderr
    plant_copy.write_text(plant_copy.read_text() + "\n# an edit\n")
    r = subprocess.run(base + ["--plant", ref], capture_output=True, text=True, env=env)
    assert r.returncode == 2 and "source_sha256" in r.stderr


def test_plant_functions_are_checked() -> None:
    plant = get_plant("kinematic_bicycle")

    def bad(z, u, p, ts):
        return (helper(z),)  # noqa: F821

    with pytest.raises(PlantCodeError, match=r"calls helper\(\)"):
        plant_function_source(plant, bad, "x", 2)

    def bad_param(z, u, p, ts):
        return (z[0] * p.no_such_field,)

    with pytest.raises(PlantCodeError, match=r"p\.no_such_field is not a parameter"):
        plant_function_source(plant, bad_param, "x", 2)


def test_float32_literals_are_cast_and_folded() -> None:
    plant = get_plant("cartpole")
    src = plant_function_source(plant, plant.step, "p_step", 2)
    assert "FT(1.3333333333333333)" in src  # 4.0 / 3.0 folded in float64, then cast
    assert "p[3]" in src and "p.mass_pole" not in src  # mass_pole is the fourth field


def test_unknown_plant_named() -> None:
    with pytest.raises(PlantError, match=r"model\.name: 'nope' is not a known plant"):
        get_plant("nope")


#: the point mass with its force law in a helper that reads a module constant, and a function the kernel never uses
HELPER_PLANT = """
from dataclasses import dataclass

from tshc.plants import Channel, Feature, Plant

GAIN = 1.0


@dataclass(frozen=True)
class Params:
    ts: float = 0.05
    mass: float = 2.0
    f_min: float = -1.0
    f_max: float = 1.0
    df_min: float = -4.0
    df_max: float = 4.0


def accel(f, p):
    return GAIN * f / p.mass


def step(z, u, p, ts):
    x, v = z
    return (x + ts * v, v + ts * accel(u[0], p))


def delta(z, g, a, p):
    return (g[0] - z[0], g[1] - z[1], a[0])


def describe():
    return "a point mass"


PLANT = Plant(name="point_mass_h", states=("x", "v"),
              controls=(Channel("force", "f_min", "f_max", "df_min", "df_max"),), params=Params, step=step,
              features={"delta": Feature(delta, 3, (1.0, 1.0), n_scale=2)})
"""

CACHE_CHILD = """
import sys
import numpy as np
from tshc.plants import load_plant_ref
from tshc.engine import evaluate
from tshc.engine import kernel_cache
from tshc.engine.numba_cpu import kernel_is_compiled
from tshc.problem.features import Features
from tshc.problem.networks import MLP
from tshc.problem import Problem
from tshc.problem.tasks import Task
pl = load_plant_ref(sys.argv[1])
p = Problem(tasks=[Task(start=(0.0, 0.5), goal=(1.0, 0.0), tolerance={"x": 0.1, "v": 0.1}, t_max=20)],
            network=MLP((3, 2, 1)), features=Features("delta"), model=pl.params(), model_name=pl.name)
if sys.argv[2] == "compiled?":
    print(kernel_is_compiled(p))
else:
    th = np.full((1, p.n_params), 0.3)
    a, b = evaluate(p, th, "numba"), evaluate(p, th, "python")
    print(repr(float(np.abs(a.final_state - b.final_state).max())), a.final_state[0, 0, 0] != 0.5)
    print(kernel_cache.COMPILE_S[0])
"""


LOGGING = "import logging; logging.basicConfig(level=logging.INFO)\n"


def test_compile_cache_hit_and_invalidation(tmp_path: Path) -> None:
    """Two processes started together need a kernel that calls a helper reading a module constant: one compiles it
    (announced), the other waits and loads it; both equal the reference. A later process loads it from the disk
    cache. Editing a function the kernel does not use keeps the compiled kernel; editing the constant or the helper
    gives a new kernel module."""
    env = dict(os.environ, TSHC_CACHE_DIR=str(tmp_path / "cache"))
    plant_file = tmp_path / "point_mass_h.py"
    plant_file.write_text(HELPER_PLANT)
    ref = f"{plant_file}:PLANT"

    def start(mode: str) -> subprocess.Popen:
        code = "import logging; logging.basicConfig(level=logging.INFO)\n" + CACHE_CHILD
        return subprocess.Popen(
            [sys.executable, "-c", code, ref, mode], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env
        )

    def finish(proc: subprocess.Popen) -> tuple[list[str], str]:
        out, err = proc.communicate(timeout=600)
        assert proc.returncode == 0, err
        return out.strip().splitlines(), err

    def child(mode: str) -> tuple[list[str], str]:
        return finish(start(mode))

    def kernels() -> int:
        return len(list((tmp_path / "cache" / "kernels").glob("k_*.py")))

    pair = [finish(p) for p in [start("run"), start("run")]]
    assert sum("once per machine" in err for _, err in pair) == 1  # one compiled, the other waited for it
    (out1, err1) = next(r for r in pair if "once per machine" in r[1])
    assert out1[0] == "0.0 True"  # kernel == reference exactly (a constant network, no elementary functions)
    assert all(out[0] == out1[0] for out, _ in pair)
    assert kernels() == 1
    out2, err2 = child("run")
    assert "once per machine" not in err2 and out2[0] == out1[0]
    assert float(out2[-1]) < float(out1[-1]) / 3
    text = HELPER_PLANT.replace('"a point mass"', '"a point mass on a line"') + "\n# an edit\n"
    plant_file.write_text(text)
    assert child("compiled?")[0] == ["True"]
    assert kernels() == 1
    for old, new in (("GAIN = 1.0", "GAIN = 1.5"), ("return GAIN * f / p.mass", "return GAIN * f / p.mass / 2.0")):
        plant_file.write_text(text.replace(old, new))
        assert child("compiled?")[0] == ["False"]
    assert kernels() == 3


def test_helpers_and_constants_are_copied(tmp_path: Path) -> None:
    """A helper becomes a kernel function of its own (``ph_`` prefix, ``p`` rewritten where the caller passes
    it); a module constant becomes a literal of the lane type, folded with its neighbours."""
    from tshc.engine.codegen import kernel_roles, plant_functions_source

    (tmp_path / "point_mass_h2.py").write_text(HELPER_PLANT.replace("GAIN * f", "2.0 * GAIN * f"))
    plant = load_plant_ref(f"{tmp_path / 'point_mass_h2.py'}:PLANT")
    src = plant_functions_source(plant, kernel_roles(plant, "delta"))
    assert "ph_accel(u[0], p)" in src
    assert "def ph_accel(f, p):\n    return FT(2.0) * f / p[1]" in src
    assert "describe" not in src

    def reads_a_tuple(z, u, p, ts):
        return (z[0] + SCALE,)  # noqa: F821

    with pytest.raises(PlantCodeError, match=r"reads 'SCALE', which is neither"):
        plant_function_source(plant, reads_a_tuple, "x", 2)


def test_plant_env_is_the_reference_rollout() -> None:
    """tshc/Plant-v0 on the point mass: driving it with the network gives reference.rollout's trajectory."""
    pytest.importorskip("gymnasium")
    from gymnasium.utils.env_checker import check_env

    from tshc.engine.reference import rollout
    from tshc.gym.envs import PlantEnv

    p = problem(f"{PLANT_FILE}:PLANT")
    theta = np.random.default_rng(5).standard_normal(p.n_params)
    for k in range(p.n_tasks):
        env = PlantEnv(p, k)
        check_env(env, skip_render_check=True)
        obs, _ = env.reset(seed=0)
        done = trunc = False
        info = {}
        while not (done or trunc):
            u, _ = p.network.step(theta, obs, None)
            obs, _r, done, trunc, info = env.step(u)
        want = rollout(p, theta, k)
        assert info["steps"] == want["steps"] and info["solved"] == want["solved"]
        np.testing.assert_allclose(info["state"], want["final_state"], rtol=1e-12, atol=1e-14)
        assert info["state"].shape == (2,) and info["control"].shape == (1,)


def build_c(tmp_path: Path, header: str, main: str) -> Path:
    """Compile ``main`` against the exported ``header`` (ctl.h) with warnings as errors."""
    (tmp_path / "ctl.h").write_text(header)
    (tmp_path / "main.c").write_text(main)
    exe = tmp_path / "main"
    cmd = ["gcc", "-std=c99", "-O2", "-Wall", "-Werror", "-o", str(exe), str(tmp_path / "main.c"), "-lm"]
    subprocess.run(cmd, check=True, capture_output=True, text=True, cwd=tmp_path)
    return exe


def run_c(exe: Path, states: np.ndarray, goals: np.ndarray) -> list[float]:
    """Feed (state, goal) rows to the test program; its controls, flattened."""
    rows = "\n".join(" ".join(f"{v:.17g}" for v in (*z, *g)) for z, g in zip(states, goals, strict=True))
    out = subprocess.run([str(exe)], input=f"{len(states)}\n{rows}", capture_output=True, text=True, check=True)
    return [float(v) for v in out.stdout.split()]


C_MAIN = r"""
#include <stdio.h>
#include "ctl.h"
int main(void) {
    tshc_memory m;
    double z[2], g[2], a[1];
    int n, k;
    if (scanf("%d", &n) != 1) return 1;
    for (k = 0; k < n; ++k) {
        if (scanf("%lf %lf %lf %lf", &z[0], &z[1], &g[0], &g[1]) != 4) return 1;
        if (k == 0) tshc_reset(&m, z, 0);
        tshc_step(&m, z, g, a);
        printf("%.17g\n", a[0]);
    }
    return 0;
}
"""


@pytest.mark.skipif(shutil.which("gcc") is None, reason="gcc not installed")
@pytest.mark.parametrize("kind", ["mlp", "gru"])
def test_c_export_of_a_user_plant_matches_the_controller(tmp_path: Path, kind: str) -> None:
    """The plant's feature function translated to C: tshc_step equals tshc.online.Controller.act step by step."""
    from tshc.export.c import export_c
    from tshc.online.controller import Controller
    from tshc.problem.networks import RecurrentNet

    p = problem(f"{PLANT_FILE}:PLANT")
    if kind == "gru":
        import dataclasses

        p = dataclasses.replace(p, network=RecurrentNet("gru", (3, 4, 1)))
    theta = np.random.default_rng(9).standard_normal(p.n_params) * 2.0
    doc = controller_dict(p, theta, results=evaluate(p, theta[None], "python"))
    exe = build_c(tmp_path, export_c(doc), C_MAIN)
    rng = np.random.default_rng(2)
    states = rng.uniform(-2, 2, (60, 2))
    goals = np.tile([1.0, 0.0], (60, 1))
    ctl = Controller(p, theta)
    ctl.reset(states[0])
    want = [ctl.act(z, g)[0] for z, g in zip(states, goals, strict=True)]
    got = run_c(exe, states, goals)
    np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-14)


C_MAIN4 = r"""
#include <stdio.h>
#include "ctl.h"
int main(void) {
    tshc_memory m;
    double z[4], g[4], a[2];
    int n, k;
    if (scanf("%d", &n) != 1) return 1;
    for (k = 0; k < n; ++k) {
        if (scanf("%lf %lf %lf %lf %lf %lf %lf %lf", &z[0], &z[1], &z[2], &z[3], &g[0], &g[1], &g[2], &g[3]) != 8)
            return 1;
        if (k == 0) tshc_reset(&m, z, 0);
        tshc_step(&m, z, g, a);
        printf("%.17g %.17g\n", a[0], a[1]);
    }
    return 0;
}
"""


@pytest.mark.skipif(shutil.which("gcc") is None, reason="gcc not installed")
@pytest.mark.parametrize("vvc", ["spatial", "constant_margin"])
def test_c_export_translates_window_hooks(tmp_path: Path, vvc: str) -> None:
    """The bicycle's functions under another name go through the generic C path (VVC window hook, a channel that
    sets a state, the steering feature): tshc_step equals Controller.act."""
    import dataclasses

    from tshc.export.c import export_c
    from tshc.online.controller import Controller
    from tshc.plants import register
    from tshc.plants.bicycle import BicycleParams
    from tshc.problem.constraints import VVC
    from tshc.problem.tasks import heading_grid

    clone = register(dataclasses.replace(get_plant("kinematic_bicycle"), name="bicycle_clone", _hash=[]))
    p = Problem(
        tasks=heading_grid(step_deg=90.0, t_max=50),
        network=MLP((5, 6, 2)),
        model=BicycleParams(),
        model_name=clone.name,
        vvc=VVC(vvc, radius=3.0),
    )
    theta = np.random.default_rng(4).standard_normal(p.n_params) * 3.0
    doc = controller_dict(p, theta, results=evaluate(p, theta[None], "python"))
    exe = build_c(tmp_path, export_c(doc), C_MAIN4)
    rng = np.random.default_rng(8)
    states = np.column_stack([rng.uniform(-4, 4, (80, 2)), rng.uniform(-3, 3, 80), rng.uniform(-2, 10, 80)])
    goals = np.tile([1.0, 2.0, 0.5, 1.0], (80, 1))
    ctl = Controller(p, theta)
    ctl.reset(states[0])
    want = np.array([ctl.act(z, g) for z, g in zip(states, goals, strict=True)])
    np.testing.assert_allclose(np.array(run_c(exe, states, goals)).reshape(-1, 2), want, rtol=1e-12, atol=1e-14)
    # a goal heading given one turn up (0.5 rad + 2 pi) is the same goal, in Python and in C: the angle state
    # of the plant is wrapped into the tasks' range (-pi, pi] before the features and the window hook
    turned = goals + [0.0, 0.0, 2 * math.pi, 0.0]
    ctl.reset(states[0])
    again = np.array([ctl.act(z, g) for z, g in zip(states, turned, strict=True)])
    np.testing.assert_allclose(again, want, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(np.array(run_c(exe, states, turned)).reshape(-1, 2), want, rtol=1e-9, atol=1e-12)


def test_ctrl_c_during_compilation_is_honoured(tmp_path: Path) -> None:
    """SIGINT while a kernel compiles ends the process with KeyboardInterrupt once the compile returns (LLVM's
    callbacks would otherwise swallow it and the run would go on)."""
    import signal
    import time

    env = dict(os.environ, TSHC_CACHE_DIR=str(tmp_path / "cache"))
    code = CACHE_CHILD.replace("print(kernel_cache.COMPILE_S[0])", "print('went on')")
    proc = subprocess.Popen(
        [sys.executable, "-c", code, f"{PLANT_FILE}:PLANT", "run"],
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    deadline = time.time() + 120
    kernels = tmp_path / "cache" / "kernels"
    while time.time() < deadline and proc.poll() is None and not (kernels.exists() and any(kernels.glob("k_*.py"))):
        time.sleep(0.2)
    time.sleep(1.0)  # inside the compilation
    proc.send_signal(signal.SIGINT)
    out, err = proc.communicate(timeout=300)
    assert proc.returncode != 0
    assert "KeyboardInterrupt" in err and "went on" not in out


def test_installed_plant_found_by_entry_point(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """A plant offered by an installed distribution (entry point group tshc.plants) is found by its name."""
    import importlib.metadata as md

    src = PLANT_FILE.read_text().replace('name="point_mass"', 'name="ep_mass"')
    (tmp_path / "ep_mass_mod.py").write_text(src)
    monkeypatch.syspath_prepend(str(tmp_path))
    ep = md.EntryPoint(name="ep_mass", value="ep_mass_mod:PLANT", group="tshc.plants")
    real = md.entry_points
    monkeypatch.setattr(md, "entry_points", lambda **kw: [ep] if kw.get("group") == "tshc.plants" else real(**kw))
    plant = get_plant("ep_mass")
    assert plant.name == "ep_mass" and plant.states == ("x", "v")


def test_time_series_figure_of_a_user_plant(tmp_path: Path) -> None:
    pytest.importorskip("matplotlib")
    import matplotlib

    matplotlib.use("Agg")
    from tshc.plots.run import plot_time_series

    p = problem(f"{PLANT_FILE}:PLANT")
    trajs = trajectories(p, np.random.default_rng(0).standard_normal(p.n_params))
    out = plot_time_series(trajs, p, tmp_path / "ts.png")
    assert out.stat().st_size > 10_000


@pytest.mark.slow
def test_trace_kernel_equals_the_numpy_twin_on_the_bicycle() -> None:
    """The generated trace kernel (what trajectories uses for user plants) gives the built-in bicycle's numpy-twin
    trajectories bit for bit."""
    from tshc.engine.numba_cpu import trace_numba
    from tshc.problem.tasks import heading_grid

    p = Problem(tasks=heading_grid(step_deg=45.0, t_max=300), network=MLP((5, 8, 2)))
    theta = np.random.default_rng(6).standard_normal(p.n_params) * 3.0
    states, controls, steps, solved, path = trace_numba(p, theta)
    for k, tr in enumerate(trajectories(p, theta)):
        n = tr["steps"]
        assert n == steps[k] and tr["solved"] == solved[k] and tr["path_length"] == path[k]
        assert np.array_equal(tr["states"], states[: n + 1, :, k]) and np.array_equal(
            tr["controls"], controls[:n, :, k]
        )


def _declared_quadrotor():
    """The example quadrotor with the declarations a built-in makes: units, bounds, defaults, a task kind, a
    figure (registered under a name of its own)."""
    from tshc.plants import Defaults, TaskKind, load_plant_ref, register
    from tshc.problem.tasks import Task

    quad = load_plant_ref(str(ROOT / "examples/plants/quadrotor2d.py"))

    def hover(options, tol, t_max, t_goal):
        h = float(options.get("height", 3.0))
        return [Task(start=(0, h, 0, 0, 0, 0), goal=(1.0, h, 0, 0, 0, 0), tolerance=tol, t_max=t_max, t_goal=t_goal)]

    def figure(trajs, problem, axes=None):
        from tshc.plots.figures import new_axes_column

        fig, axes = new_axes_column(1, axes, (4, 3))
        for tr in trajs:
            axes[0].plot(tr["states"][:, 0])
        return fig

    return register(
        dataclasses.replace(
            quad,
            name="quad_declared",
            units={"angle": "deg"},
            tolerance_bounds={"angle": (0.0, 90.0)},
            defaults=Defaults(hidden=(4, 3), tasks="hover", t_max=80, t_goal=5, tolerance={"angle": 5.0}),
            task_kinds={"hover": TaskKind(hover, keys=("height",))},
            figures={"x": figure},
        )
    )


def test_a_user_plant_gets_what_it_declares_in_a_config() -> None:
    from tshc.files.config import ConfigError, parse_config

    _declared_quadrotor()
    tol = {"distance": 0.1, "speed": 0.2, "rate": 0.5}
    spec = parse_config({"model": {"name": "quad_declared"}, "tolerance": tol, "tasks": {"height": 2.0}})
    pr = spec.problem
    assert pr.network.layers == (6, 4, 3, 2)  # the feature length, the declared hidden layers, two channels
    (t,) = pr.tasks
    assert t.start == (0, 2.0, 0, 0, 0, 0) and (t.t_max, t.t_goal) == (80, 5)
    assert t.tolerance == {**tol, "angle": 5.0 * math.pi / 180.0}  # angle_deg, its declared default, in rad
    spec = parse_config({"model": {"name": "quad_declared"}, "tolerance": {**tol, "angle_deg": 30.0}})
    assert spec.problem.tasks[0].tolerance["angle"] == 30.0 * math.pi / 180.0
    with pytest.raises(ConfigError, match=r"tolerance\.angle_deg: 90\.0 must lie in \(0, 90\) deg"):
        parse_config({"model": {"name": "quad_declared"}, "tolerance": {**tol, "angle_deg": 90.0}})
    with pytest.raises(ConfigError, match=r"tasks: unknown key\(s\) \['theta0_deg'\]"):
        parse_config({"model": {"name": "quad_declared"}, "tolerance": tol, "tasks": {"theta0_deg": 1.0}})
    with pytest.raises(ConfigError, match="tasks.kind: 'heading_grid' needs a plant with pose_states"):
        parse_config({"model": {"name": "quad_declared"}, "tolerance": tol, "tasks": {"kind": "heading_grid"}})


def test_plant_declarations_are_checked() -> None:
    from tshc.plants import Defaults, TaskKind

    quad = load_plant_ref(str(ROOT / "examples/plants/quadrotor2d.py"))
    bad = {
        "plant.defaults.feature: 'nope'": {"defaults": Defaults(feature="nope")},
        "plant.defaults.hidden": {"defaults": Defaults(hidden=())},
        "plant.defaults: t_max 5 and t_goal 6": {"defaults": Defaults(t_max=5, t_goal=6)},
        "plant.defaults.tolerance: 'heading'": {"defaults": Defaults(tolerance={"heading": 1.0})},
        r"plant.tolerance_bounds\[angle\]": {"tolerance_bounds": {"angle": (1.0, 1.0)}},
        "plant.task_kinds: 'list'": {"task_kinds": {"list": TaskKind(lambda *a: [])}},
        "plant.defaults.tasks: 'heading_grid'": {"defaults": Defaults(tasks="heading_grid")},
    }
    for msg, kw in bad.items():
        with pytest.raises(ValueError, match=msg):
            dataclasses.replace(quad, **kw)


def test_plot_writes_the_figures_a_plant_declares(tmp_path: Path) -> None:
    pytest.importorskip("matplotlib")
    import matplotlib

    matplotlib.use("Agg")
    from tshc.files.config import parse_config
    from tshc.files.controller_file import write_controller
    from tshc.plots.run import plot_run

    _declared_quadrotor()
    tol = {"distance": 0.1, "speed": 0.2, "rate": 0.5}
    pr = parse_config({"model": {"name": "quad_declared"}, "tolerance": tol}).problem
    theta = np.zeros(pr.n_params)
    write_controller(
        tmp_path / "controller.json", controller_dict(pr, theta, results=evaluate(pr, theta[None], "python"))
    )
    assert plot_run(tmp_path) == {"x": tmp_path / "x.png"}
    assert (tmp_path / "x.png").stat().st_size > 1000


# ------------------------------------------------------------------------------------ a plant author's mistakes
def _variant(tmp_path: Path, name: str, old: str, new: str) -> str:
    text = PLANT_FILE.read_text().replace('name="point_mass"', f'name="{name}"')
    assert old in text
    path = tmp_path / f"{name}.py"
    path.write_text(text.replace(old, new))
    return f"{path}:PLANT"


def test_a_plant_file_that_fails_to_load_is_named_with_its_line(tmp_path: Path) -> None:
    """A channel without its limits (a TypeError while the module runs) is reported with the file and line, as a
    PlantError; on the command line: exit 2, no traceback."""
    ref = _variant(
        tmp_path, "pm_nolimits", 'Channel("force", "f_min", "f_max", "df_min", "df_max")', 'Channel("force")'
    )
    line = next(i for i, s in enumerate(Path(ref[:-6]).read_text().splitlines(), 1) if 'Channel("force")' in s)
    msg = rf"pm_nolimits\.py:{line} failed to load: ValueError: Channel\('force'\)\.lo: a channel needs its absolute"
    with pytest.raises(PlantError, match=msg):
        load_plant_ref(ref)
    r = CliRunner().invoke(cli, ["export", "--plant", ref, str(tmp_path / "none.json"), "--out", "o.h"])
    assert r.exit_code == 2 and "failed to load: ValueError: Channel('force').lo" in r.output
    assert r.exception is not None
    assert isinstance(r.exception, SystemExit)
    bad = tmp_path / "pm_syntax.py"
    bad.write_text("x = (\n")
    with pytest.raises(PlantError, match=r"pm_syntax\.py:1 failed to load: SyntaxError"):
        load_plant_ref(f"{bad}:PLANT")


def test_inverted_limits_and_a_step_of_the_wrong_length_are_refused(tmp_path: Path) -> None:
    """Limits read from the parameter record must be finite with lo <= hi (refused when the problem is built,
    before any rollout); a step must return one value per state (refused as the plant loads)."""
    ref = _variant(
        tmp_path,
        "pm_inverted",
        "f_min: float = -1.0\n    f_max: float = 1.0",
        "f_min: float = 3.0\n    f_max: float = -3.0",
    )
    with pytest.raises(ValueError, match=r"model\.params\.f_min, model\.params\.f_max: channel 'force' needs finite"):
        problem(ref)
    ref = _variant(tmp_path, "pm_nanrate", "df_max: float = 4.0", 'df_max: float = float("nan")')
    with pytest.raises(ValueError, match=r"model\.params\.df_min, model\.params\.df_max"):
        problem(ref)
    ref = _variant(tmp_path, "pm_three", "return (x + ts * v, v + ts * u[0] / p.mass)", "return (x + ts * v, v, 0.0)")
    msg = r"pm_three\.py:20: plant 'pm_three', step\(\): returns 3 values for its 2 states \(x, v\)"
    with pytest.raises(ValueError, match=msg):  # refused as the plant loads, before any problem
        load_plant_ref(ref)
