"""A plant author's path through docs/plants.md: every mistake is refused with the file, the line and what to write
instead (exit 2 on the command line, nothing written), every allowed construct compiles with the reference's
meaning, verify's reference rule holds on a chaotic plant, and the figures and messages say what they show."""

from __future__ import annotations

import copy
import json
import logging
import math
import random
import shutil
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from tshc.cli import cli
from tshc.engine import evaluate
from tshc.files.controller_file import controller_dict, problem_from_dict, read_controller, verify, write_controller
from tshc.plants import Channel, PlantCodeError, PlantError, load_plant_ref
from tshc.problem import Problem
from tshc.problem.features import Features
from tshc.problem.networks import MLP
from tshc.problem.tasks import Task

#: with -n 2 this file's tests run on one worker: they share the user plants' kernels (pytest-xdist --dist loadgroup)
pytestmark = pytest.mark.xdist_group("plant_seam")

HERE = Path(__file__).parent
ROOT = HERE.parent
POINT_MASS = HERE / "plants" / "point_mass.py"
PENDULUM = HERE / "plants" / "double_pendulum.py"
CONSTRUCTS = HERE / "plants" / "constructs.py"
QUADROTOR = ROOT / "examples" / "plants" / "quadrotor2d.py"

#: the point mass's step, which the variants below replace
STEP = """def step(z, u, p, ts):
    x, v = z
    return (x + ts * v, v + ts * u[0] / p.mass)
"""


def _variant(tmp_path: Path, name: str, step: str, head: str = "") -> Path:
    """The point mass under another name with another step (``head``: lines before the step)."""
    text = POINT_MASS.read_text()
    assert STEP in text
    path = tmp_path / f"{name}.py"
    path.write_text(text.replace(STEP, head + step).replace('name="point_mass"', f'name="{name}"'))
    return path


def _line(path: Path, text: str) -> int:
    return next(i for i, s in enumerate(path.read_text().splitlines(), 1) if text in s)


def _problem(plant_ref: str, feature: str = "delta", tasks: list | None = None) -> Problem:
    plant = load_plant_ref(plant_ref)
    tasks = tasks or [Task(start=(0.0, 0.0), goal=(0.5, 0.0), tolerance={"x": 0.05, "v": 0.05}, t_max=50)]
    n_in = plant.features[feature].n
    return Problem(
        tasks=tasks,
        network=MLP((n_in, plant.n_control)),
        features=Features(feature),
        model=plant.params(),
        model_name=plant.name,
    )


# ------------------------------------------------------------------------------- what a function may contain
#: (step written, the line it is refused on, the message): every construct the docs' table names, and more
REFUSED = {
    "if": (
        "def step(z, u, p, ts):\n    x, v = z\n    if x > 0:\n        v = -v\n    return (x, v)\n",
        "if x > 0:",
        "an if statement: write a conditional expression, a if cond else b",
    ),
    "and": (
        "def step(z, u, p, ts):\n    x, v = z\n    w = v if (x > 0) and (v > 0) else -v\n    return (x, w)\n",
        "and (v > 0)",
        "'and' / 'or': write (a) & (b) or (a) | (b) of parenthesised conditions",
    ),
    "comprehension": (
        "def step(z, u, p, ts):\n    w = [a * 2.0 for a in z]\n    return (w[0], w[1])\n",
        "for a in z",
        "a comprehension: write the tuple out, (f(z[0]), f(z[1]))",
    ),
    "loop": (
        "def step(z, u, p, ts):\n    x, v = z\n    for k in range(2):\n        x = x + ts * v\n    return (x, v)\n",
        "for k in",
        "a loop: write its steps out (a plant function is assignments and one return)",
    ),
    "math.sin": (
        "def step(z, u, p, ts):\n    x, v = z\n    return (x + ts * v, v + ts * math.sin(u[0]))\n",
        "math.sin(u[0])",
        "math.sin(): use tshc.plants' sin (from tshc.plants import sin; sin(x))",
    ),
    "numpy sin": (
        "def step(z, u, p, ts):\n    x, v = z\n    return (x + ts * v, v + ts * sin(u[0]))\n",
        "sin(u[0])",
        "calls sin() of numpy, not tshc.plants' sin (from tshc.plants import sin)",
    ),
    "augmented": (
        "def step(z, u, p, ts):\n    x, v = z\n    x += ts * v\n    return (x, v)\n",
        "x += ts",
        "an augmented assignment (x += ...): write x = x + ...",
    ),
    "floor division": (
        "def step(z, u, p, ts):\n    x, v = z\n    return (x // 2.0, v)\n",
        "x // 2.0",
        "'//': write floor(a / b)",
    ),
    "tuple constant": (
        "def step(z, u, p, ts):\n    x, v = z\n    return (x + OFFSET[0], v)\n",
        "OFFSET[0]",
        "reads 'OFFSET', which is not a number (tuple): module constants must be int or float",
    ),
    "other call": (
        "def step(z, u, p, ts):\n    x, v = z\n    return (float(x), v)\n",
        "float(x)",
        "calls float(); a plant function calls abs, cos, floor, max, min, sin, sincos, sqrt, tanh, wrap and "
        "functions of its own module",
    ),
    "index out of range": (
        "def step(z, u, p, ts):\n    return (z[0] + ts * z[2], z[1])\n",
        "z[2]",
        "'z[2]' is out of range: z has 2 entries: x, v",
    ),
    "unpacking": (
        "def step(z, u, p, ts):\n    x, v, w = z\n    return (x, v)\n",
        "x, v, w = z",
        "unpacks z (its 2 entries: x, v) into 3 names",
    ),
    "three values": (
        "def step(z, u, p, ts):\n    x, v = z\n    return (x + ts * v, v, 0.0)\n",
        "return (x + ts * v, v, 0.0)",
        "returns 3 values for its 2 states (x, v)",
    ),
    "one value": (
        "def step(z, u, p, ts):\n    x, v = z\n    return x + ts * v\n",
        "return x + ts * v",
        "returns one value for its 2 states (x, v)",
    ),
    "uneven branches": (
        "def step(z, u, p, ts):\n    x, v = z\n    return (x, v) if x > 0 else (x, v, 0.0)\n",
        "else (x, v, 0.0)",
        "a conditional expression of 2 values and of 3 values: give both sides as many",
    ),
    "parameters": (
        "def step(z, u, p):\n    x, v = z\n    return (x, v)\n",
        "def step(z, u, p):",
        "takes 3 parameters (z, u, p); it needs 4",
    ),
    "no such parameter": (
        "def step(z, u, p, ts):\n    x, v = z\n    return (x, v + ts * u[0] / p.weight)\n",
        "p.weight",
        "p.weight is not a parameter (the record's float fields: ts, mass, f_min, f_max, df_min, df_max)",
    ),
    "helper without p": (
        "def step(z, u, p, ts):\n    x, v = z\n    return (x + ts * v, v + ts * accel(u[0], 2.0))\n",
        "return f / q.mass",
        "reads q.mass, but gets no parameter record: pass the caller's p to it",
    ),
    "a string": (
        "def step(z, u, p, ts):\n    x, v = z\n    s = 'fast'\n    return (x, v)\n",
        "s = 'fast'",
        "the constant 'fast': a plant function computes numbers only",
    ),
}
HEAD = "import math\n\nfrom numpy import sin\n\nOFFSET = (1.0, 2.0)\n\n\ndef accel(f, q):\n    return f / q.mass\n\n\n"


@pytest.mark.parametrize("case", list(REFUSED))
def test_a_construct_outside_the_list_is_refused_with_file_and_line(tmp_path: Path, case: str) -> None:
    """docs/plants.md's table: each construct is refused as the plant loads, naming file:line, the plant, the
    function and what to write instead."""
    step, where, message = REFUSED[case]
    path = _variant(tmp_path, "pm_bad", step, HEAD)
    with pytest.raises(PlantCodeError) as e:
        load_plant_ref(f"{path}:PLANT")
    fn = "accel() (helper called by step())" if "q.mass" in where else "step()"
    assert str(e.value).startswith(f"{path}:{_line(path, where)}: plant 'pm_bad', {fn}: {message}")


def test_the_shipped_plants_keep_to_the_rules() -> None:
    """The built-in plants and the example pass the checker that user plants go through."""
    from tshc.plants import BUILTIN_PLANTS, check_plant_code, get_plant

    for name in BUILTIN_PLANTS:
        check_plant_code(get_plant(name))
    check_plant_code(load_plant_ref(f"{QUADROTOR}:PLANT"))


def test_a_refused_plant_stops_train_before_any_file(tmp_path: Path) -> None:
    """On the command line the refusal is exit 2 with the message, no traceback, and --out is not created."""
    path = _variant(tmp_path, "pm_bad", REFUSED["if"][0])
    out = tmp_path / "run"
    r = CliRunner().invoke(cli, ["train", "--plant", f"{path}:PLANT", "--out", str(out)])
    assert r.exit_code == 2 and isinstance(r.exception, SystemExit)
    assert f"{path}:{_line(path, 'if x > 0:')}: plant 'pm_bad', step(): an if statement" in r.output
    assert not out.exists()


def _kernel_functions(plant, fast: bool) -> dict:
    """The kernel's copies of the plant's functions (tshc.engine.codegen), compiled by numba alone, callable on
    scalars; ``fast=False``: with libm's elementary functions, as the reference."""
    from tshc.engine import codegen

    src = (
        codegen.HEADER.format(plant=plant.name, key="test", ft="float64", it="int64")
        + (codegen.ELEM_FAST64 if fast else codegen.ELEM_LIBM)
        + codegen.ELEM_COMMON
        + codegen.plant_functions_source(plant, codegen.kernel_roles(plant, next(iter(plant.features))))
    )
    ns: dict = {}
    exec(compile(src, f"<kernel functions of {plant.name}>", "exec"), ns)  # noqa: S102 - tshc's generated source
    return ns


def test_every_allowed_construct_compiles_with_the_reference_meaning() -> None:
    """tests/plants/constructs.py uses every construct of the list; the kernel's copies of its step, hooks and
    feature vector, compiled by numba with libm, give the plain-Python functions' values bit for bit on random
    states (the generated kernel's own elementary functions are within a few ulp: tests/test_plant_seam.py)."""
    plant = load_plant_ref(f"{CONSTRUCTS}:PLANT")
    k = _kernel_functions(plant, fast=False)
    rec, mp, ts = plant.record(plant.params()), tuple(plant.pack(plant.params())), 0.02
    rng = random.Random(0)
    for _ in range(200):
        z = (rng.uniform(-7.0, 7.0), rng.choice([rng.uniform(-60.0, 60.0), math.nan]))
        g, u, a = (rng.uniform(-3.0, 3.0), rng.uniform(-1.0, 1.0)), (rng.uniform(-3.0, 3.0),), (rng.uniform(-1, 1),)
        tol = (0.5, 5.0)
        zn = plant.step(z, u, rec, ts)
        assert np.array_equal(zn, k["p_step"](z, u, mp, ts), equal_nan=True)
        assert np.array_equal(plant.features["all"].fn(z, g, a, rec), k["p_features"](z, g, a, mp), equal_nan=True)
        assert bool(plant.goal(zn, g, tol, rec)) == bool(k["p_goal"](zn, g, tol, mp))
        assert bool(plant.crash(zn, rec)) == bool(k["p_crash"](zn, mp))
        assert np.array_equal(plant.path(z, u, zn, rec, ts), k["p_path"](z, u, zn, mp, ts), equal_nan=True)
        assert plant.controls[0].window(z, g, rec) == k["p_window_0"](z, g, mp)
    assert plant.step((0.0, 60.0), (1.0,), rec, ts) == (1.2, 60.0)  # not (|w| < 50): the rate is frozen


@pytest.mark.slow
def test_every_allowed_construct_in_the_generated_kernel() -> None:
    """The same plant through the whole generated kernel: solved, steps and final states as the reference."""
    plant = load_plant_ref(f"{CONSTRUCTS}:PLANT")
    tasks = [
        Task(start=(s, 0.0), goal=(0.0, 0.0), tolerance={"angle": 0.1, "rate": 0.5}, t_max=300)
        for s in (0.3, -1.0, 3.0)
    ]
    p = Problem(
        tasks=tasks, network=MLP((6, 4, 1)), features=Features("all"), model=plant.params(), model_name="constructs"
    )
    thetas = np.random.default_rng(0).standard_normal((8, p.n_params))
    a, b = evaluate(p, thetas, "numba"), evaluate(p, thetas, "python")
    assert np.array_equal(a.solved, b.solved) and np.array_equal(a.steps, b.steps)
    np.testing.assert_allclose(a.final_state, b.final_state, rtol=1e-9, atol=1e-9)


# ------------------------------------------------------------------------------- what the calls return
def test_a_step_whose_count_only_a_call_shows_is_refused_when_the_problem_is_built(tmp_path: Path) -> None:
    """A step that returns a helper's tuple: the count shows when it is called, on the first task's start."""
    path = _variant(
        tmp_path,
        "pm_helper3",
        "def step(z, u, p, ts):\n    return grow(z)\n",
        "def grow(z):\n    return (z[0], z[1], 0.0)\n\n\n",
    )
    with pytest.raises(ValueError, match=r"^plant 'pm_helper3', step\(\): returns 3 values for its 2 states \(x, v\)$"):
        _problem(f"{path}:PLANT")
    path = _variant(
        tmp_path,
        "pm_typo",
        "def step(z, u, p, ts):\n    return pair(z)\n",
        "def pair(z):\n    return (z[0], z[1] + z)\n\n\n",
    )
    line = _line(path, "return (z[0], z[1] + z)")  # the helper's line, where it fails
    msg = (
        rf"^plant 'pm_typo', step\(\) \({path}:{line}\): raises TypeError: unsupported operand type\(s\) for \+: "
        r"'float' and 'tuple' \(called on the first task's start with zero controls\)$"
    )
    with pytest.raises(ValueError, match=msg):
        _problem(f"{path}:PLANT")


def test_a_channel_without_limits_names_the_argument() -> None:
    with pytest.raises(ValueError, match=r"^Channel\('u'\)\.lo: a channel needs its absolute limits lo and hi"):
        Channel("u")
    with pytest.raises(ValueError, match=r"^Channel\('u'\)\.hi: "):
        Channel("u", "u_min")
    with pytest.raises(ValueError, match=r"^Channel\('u'\)\.lo: -3\.0 must be the name of a field"):
        Channel("u", -3.0, 3.0)  # type: ignore[arg-type]


#: a helper whose two branches are tuples of the same length but of other shapes: fine for Python, not for numba
NESTED = (
    "def pair(x, c):\n    return ((x, x), x) if c > 0 else (x, (x, x))\n\n\n",
    "def step(z, u, p, ts):\n    x, v = z\n    a, b = pair(u[0], x)\n    return (x + ts * v, v + ts * u[0] / p.mass)\n",
)


def test_a_kernel_compile_error_names_the_plant_file_and_leaves_no_run(tmp_path: Path) -> None:
    """What the check lets through and numba still refuses: exit 2 naming the function's file:line and numba's
    reason, and no run files (a rerun is not refused as "already holds a run"); a file the user had there stays.
    verify on the kernel says the same, exit 2."""
    path = _variant(tmp_path, "pm_nested", NESTED[1], NESTED[0])
    config = tmp_path / "pm.toml"
    config.write_text(
        '[model]\nname = "pm_nested"\n[network]\nlayers = [3, 1]\n[tasks]\nkind = "list"\nt_max = 20\n'
        "[[tasks.task]]\nstart = [0.0, 0.0]\ngoal = [0.5, 0.0]\n[tolerance]\nx = 0.05\nv = 0.05\n"
        "[tshc]\nn = 4\nn_iter = 1\nn_restarts = 1\n"
    )
    out = tmp_path / "run"
    out.mkdir()
    (out / "notes.txt").write_text("mine")
    for _ in range(2):
        r = CliRunner().invoke(cli, ["train", str(config), "--plant", f"{path}:PLANT", "--out", str(out)])
        assert r.exit_code == 2 and isinstance(r.exception, SystemExit), r.output
        assert f"{path}:{_line(path, 'def pair')}: plant 'pm_nested', pair(): numba cannot compile it" in r.output
        assert "Cannot unify" in r.output and "Traceback" not in r.output
        assert sorted(f.name for f in out.iterdir()) == ["notes.txt"]
    p = _problem(f"{path}:PLANT")  # the plain-Python reference runs it: a file to verify on the kernel
    write_controller(out / "controller.json", controller_dict(p, np.zeros(p.n_params), backend="python"))
    r = CliRunner().invoke(
        cli, ["verify", str(out / "controller.json"), "--plant", f"{path}:PLANT", "--backend", "numba"]
    )
    assert r.exit_code == 2 and isinstance(r.exception, SystemExit), r.output
    assert "Invalid value for '--plant'" in r.output and "pair(): numba cannot compile it" in r.output


# ------------------------------------------------------------------------------- verify's reference rule
def _pendulum_problem() -> Problem:
    plant = load_plant_ref(f"{PENDULUM}:PLANT")
    tasks = [
        Task(
            start=(3.0, -2.5, 0.0, 0.0),
            goal=(0.0, 0.0, 0.0, 0.0),
            tolerance=dict.fromkeys(plant.states, 0.05),
            t_max=500,
        ),
        Task(
            start=(0.05, 0.0, 0.0, 0.0),
            goal=(0.0, 0.0, 0.0, 0.0),
            tolerance={"th1": 0.1, "th2": 0.1, "w1": 1.0, "w2": 1.0},
            t_max=500,
        ),
    ]
    return Problem(
        tasks=tasks, network=MLP((4, 1)), features=Features("delta"), model=plant.params(), model_name=plant.name
    )


def test_verify_on_the_reference_follows_the_reference_rule(caplog: pytest.LogCaptureFixture) -> None:
    """The free-swinging double pendulum: task 0 swings chaotically and is not solved, task 1 is solved at once.
    A kernel-written file differs from the reference by about 8e-9 relative in task 0's final state (the slow test
    below); that difference, made here by hand, passes the reference rule and is reported, while a solved task's
    final state off by 1e-5, its steps or a solved claim still fail."""
    p = _pendulum_problem()
    doc = controller_dict(p, np.zeros(p.n_params), backend="python")
    assert [t["result"]["solved"] for t in doc["tasks"]] == [False, True]
    assert abs(doc["tasks"][0]["result"]["final_state"][0]) > 10  # swung over many times
    kernelish = copy.deepcopy(doc)
    kernelish["tasks"][0]["result"]["final_state"][2] *= 1 + 8.22e-9
    with caplog.at_level(logging.INFO, logger="tshc"):
        assert verify(kernelish, backend="python") == []
    assert "largest difference from the file's numbers is 8.22e-09 relative, tasks[0].final_state[2]" in caplog.text
    assert verify(kernelish, backend="python") == []
    edits = {
        ("final_state", 2): "tasks[1]: claims final_state=",
        ("steps", None): "tasks[1]: claims steps=2, re-simulation gives 1",
        ("solved", None): "tasks[0]: claims solved=True",
    }
    for (key, i), expect in edits.items():
        bad = copy.deepcopy(kernelish)
        if key == "final_state":
            bad["tasks"][1]["result"]["final_state"][i] += 1e-5  # a solved task: to 1e-6 * max(1, |value|)
        elif key == "steps":
            bad["tasks"][1]["result"]["steps"] = 2
        else:
            bad["tasks"][0]["result"]["solved"] = True
        assert any(s.startswith(expect) for s in verify(bad, backend="python")), expect


@pytest.mark.slow
def test_verify_on_the_reference_of_a_kernel_written_chaotic_file() -> None:
    """The same file written by the numba kernel: the reference differs by more than 1e-9 on the chaotic task and
    verifies it by the reference rule; the kernel itself verifies it to 1e-9."""
    p = _pendulum_problem()
    doc = controller_dict(p, np.zeros(p.n_params), backend="numba")
    ref = evaluate(p, np.zeros((1, p.n_params)), "python")
    claimed = np.array(doc["tasks"][0]["result"]["final_state"])
    assert np.max(np.abs(claimed - ref.final_state[0, 0]) / np.maximum(1, np.abs(ref.final_state[0, 0]))) > 1e-9
    assert verify(doc, backend="python") == [] and verify(doc, backend="numba") == []


# ------------------------------------------------------------------------------- the training summary
def test_the_summary_counts_the_certificate_kernels_compile_time(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """The kernel the certificate is re-simulated with (the file records no reward, so a rich-reward run's
    certificate kernel is another) compiles after the search: its time is in the summary's compile_s."""
    from tshc.engine import kernel_cache
    from tshc.files import controller_file
    from tshc.files.config import parse_config
    from tshc.search import train as train_mod

    load_plant_ref(f"{POINT_MASS}:PLANT")
    spec = parse_config(
        {
            "model": {"name": "point_mass"},
            "network": {"layers": [3, 1]},
            "tasks": {"kind": "list", "t_max": 20, "task": [{"start": [0.0, 0.0], "goal": [0.5, 0.0]}]},
            "tolerance": {"x": 0.05, "v": 0.05},
            "tshc": {"n": 4, "n_iter": 1, "n_restarts": 1},
        }
    )

    def verify_compiling(doc: dict, backend: str = "auto") -> list[str]:
        kernel_cache.COMPILE_S[0] += 7.5  # as a first compile of the certificate's kernel would
        return controller_file.verify(doc, backend=backend)

    monkeypatch.setattr(train_mod, "verify", verify_compiling)
    outcome = train_mod.train(spec, tmp_path / "run")
    assert outcome.summary is not None and outcome.summary["verify_ok"]
    assert outcome.summary["compile_s"] >= 7.5


# ------------------------------------------------------------------------------- figures
def _reference_trajectories(problem: Problem, theta: np.ndarray) -> list[dict]:
    from tshc.engine.reference import rollout

    rows = [rollout(problem, np.asarray(theta, dtype=np.float64), k, record=True) for k in range(problem.n_tasks)]
    keys = ("states", "controls", "solved", "steps", "path_length")
    return [{key: r[key] for key in keys} for r in rows]


def test_angle_states_are_drawn_within_half_a_turn_of_the_goal() -> None:
    """A first rod that swings up through three half turns ends upright, on its goal line (pi): drawn as
    goal + wrap(angle - goal), broken where the drawing jumps a turn; a rate is drawn as it is."""
    pytest.importorskip("matplotlib")
    from tshc.plots.run import time_series_figure

    p = _pendulum_problem()
    goal = (math.pi, 0.0, 0.0, 0.0)
    task = Task(start=(0.0, 0.0, 0.0, 0.0), goal=goal, tolerance=dict.fromkeys(p.plant.states, 0.1), t_max=6)
    prob = Problem(tasks=[task], network=p.network, features=p.features, model=p.model, model_name=p.model_name)
    th1 = np.arange(7) * math.pi / 2  # 0 .. 3 pi
    states = np.stack([th1, np.zeros(7), np.linspace(0.0, 6.0, 7), np.zeros(7)], axis=1)
    tr = {"states": states, "controls": np.zeros((6, 1)), "solved": True}
    fig = time_series_figure([tr], prob)
    ax = fig.axes[0]
    y = ax.lines[0].get_ydata()
    pi = math.pi
    np.testing.assert_allclose(y, [0.0, pi / 2, pi, 3 * pi / 2, np.nan, 0.0, pi / 2, pi], atol=1e-12)
    assert np.isnan(ax.lines[0].get_xdata()[4])
    np.testing.assert_allclose(ax.lines[1].get_ydata(), [pi, pi])  # the goal line
    np.testing.assert_allclose(fig.axes[2].lines[0].get_ydata(), np.linspace(0.0, 6.0, 7))  # w1: not an angle


def test_a_plant_with_workspace_states_gets_the_path_figure(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """The quadrotor (workspace x, z): tshc plot writes trajectories.png, the path in the x-z plane, beside
    time_series.png; the path figure draws exactly those two states."""
    pytest.importorskip("matplotlib")
    import tshc.engine
    from tshc.plots.figures import state_path_figure
    from tshc.plots.run import plot_run

    plant = load_plant_ref(f"{QUADROTOR}:PLANT")
    tol = {"distance": 0.1, "angle": 0.1, "speed": 0.2, "rate": 0.5}
    tasks = [
        Task(start=(0.0, 3.0, 0.0, 0.0, 0.0, 0.0), goal=(gx, 3.0 + gz, 0.0, 0.0, 0.0, 0.0), tolerance=tol, t_max=40)
        for gx, gz in ((2.0, 0.0), (0.0, 2.0))
    ]
    p = Problem(
        tasks=tasks,
        network=MLP((6, 2)),
        features=Features("quad_goal_delta"),
        model=plant.params(),
        model_name=plant.name,
    )
    theta = np.random.default_rng(1).standard_normal(p.n_params) * 0.3
    write_controller(
        tmp_path / "controller.json", controller_dict(p, theta, results=evaluate(p, theta[None], "python"))
    )
    monkeypatch.setattr(tshc.engine, "trajectories", _reference_trajectories)
    files = plot_run(tmp_path)
    assert set(files) == {"trajectories", "time_series"}
    assert (tmp_path / "trajectories.png").stat().st_size > 10_000
    trajs = _reference_trajectories(p, theta)
    fig = state_path_figure(trajs, (0, 1), ("x", "z"), [t.goal for t in tasks])
    path = fig.axes[0].lines[0]
    np.testing.assert_array_equal(path.get_xdata(), trajs[0]["states"][:, 0])
    np.testing.assert_array_equal(path.get_ydata(), trajs[0]["states"][:, 1])
    assert fig.axes[0].get_xlabel() == "x" and fig.axes[0].get_ylabel() == "z"


# ------------------------------------------------------------------------------- files and their messages
def test_a_gymnasium_controller_file_is_named_for_what_it_is(tmp_path: Path) -> None:
    """plot and export refuse a Gymnasium-trained controller file saying what it is and that verify takes it."""
    from tshc.files.controller_file import OTHER_FORMATS
    from tshc.gym.certificate import GYM_FORMAT
    from tshc.online.partitions import PARTITION_FORMAT

    assert set(OTHER_FORMATS) == {GYM_FORMAT, PARTITION_FORMAT}
    (tmp_path / "controller.json").write_text(json.dumps({"format": GYM_FORMAT, "env": {"id": "Pendulum-v1"}}))
    what = (
        "format: 'tshc-gym-controller/1' is a Gymnasium-trained controller file (tshc train of a [gym] config, "
        "docs/gym.md); tshc verify re-simulates it through its environment, while plot, export, drive and the "
        "online controller take tshc-controller files (tshc-controller/1, tshc-controller/2)"
    )
    with pytest.raises(ValueError) as e:
        read_controller(tmp_path / "controller.json")
    assert str(e.value) == what
    for args in (
        ["plot", str(tmp_path)],
        ["export", str(tmp_path / "controller.json"), "--out", str(tmp_path / "c.h")],
    ):
        r = CliRunner().invoke(cli, args)
        assert r.exit_code == 2 and "is a Gymnasium-trained controller file" in r.output and "tshc verify" in r.output
    assert not (tmp_path / "c.h").exists()


def test_a_file_naming_other_code_says_whose_code_has_its_hash(tmp_path: Path) -> None:
    """A file whose model.plant.ref was edited to point elsewhere: no code runs; the message says the file names
    that path, that passing it would run that code, which loaded plant has the file's source hash and whether
    the named file has it (read, not run)."""
    load_plant_ref(f"{POINT_MASS}:PLANT")
    p = _problem(f"{POINT_MASS}:PLANT")
    doc = controller_dict(p, np.zeros(p.n_params), results=evaluate(p, np.zeros((1, p.n_params)), "python"))
    doc["model"]["name"] = "pm_elsewhere"
    sha = doc["model"]["plant"]["source_sha256"]
    marker = tmp_path / "ran"
    other = tmp_path / "other.py"
    other.write_text(f"open({str(marker)!r}, 'w').close()\n")
    doc["model"]["plant"]["ref"] = f"{other}:PLANT"
    with pytest.raises(PlantError) as e:
        problem_from_dict(doc)
    msg = str(e.value)
    assert f"the file names '{other}:PLANT' as its plant's code, and --plant {other}:PLANT would import and run" in msg
    assert f"source hash {sha[:16]}... is that of the plant 'point_mass' loaded from {POINT_MASS}" in msg
    assert f"and not that of {other} (read, not run): not the code the controller was certified on" in msg
    copy_ = tmp_path / "copy.py"
    shutil.copy(POINT_MASS, copy_)
    doc["model"]["plant"]["ref"] = f"{copy_}:PLANT"
    with pytest.raises(PlantError, match=rf"and that of {copy_} \(read, not run\) \(Python"):
        problem_from_dict(doc)
    run = tmp_path / "run"
    run.mkdir()
    write_controller(run / "controller.json", doc)
    r = CliRunner().invoke(cli, ["plot", str(run)])
    assert r.exit_code == 2 and "would import and run that code" in r.output
    assert not marker.exists()


def test_a_feature_written_as_a_lambda_is_named_with_its_line(tmp_path: Path) -> None:
    path = _variant(tmp_path, "pm_lambda", STEP)
    text = path.read_text().replace("Feature(delta, 3,", "Feature(lambda z, g, a, p: (z[0], z[1], a[0]), 3,")
    path.write_text(text)
    with pytest.raises(PlantCodeError) as e:
        load_plant_ref(f"{path}:PLANT")
    assert str(e.value).startswith(
        f"{path}:{_line(path, 'lambda z, g, a, p')}: plant 'pm_lambda', feature vector 'delta' <lambda>: must be a "
        "plain 'def' function"
    )


def test_a_division_by_zero_in_the_reference_names_the_task_and_line(tmp_path: Path) -> None:
    """Where the kernel computes an infinity (and the state crashes as non-finite), Python raises: the reference
    says which task and which line, and verify exits 2 with it."""
    step = "def step(z, u, p, ts):\n    x, v = z\n    return (x + ts * v, v + ts * u[0] / p.mass + 0.0 / (x - 0.05))\n"
    path = _variant(tmp_path, "pm_div", step)
    tasks = [Task(start=(0.0, 1.0), goal=(0.5, 0.0), tolerance={"x": 0.05, "v": 0.05}, t_max=20)]
    p = _problem(f"{path}:PLANT", tasks=tasks)  # x = 0.05 after one step of 0.05 s at 1 m/s
    msg = (
        f"plant 'pm_div' ({path}:{_line(path, '0.0 / (x - 0.05)')}): raises ZeroDivisionError (float division by "
        "zero) on tasks[0] in the plain-Python reference, where the kernel computes an infinity or NaN"
    )
    with pytest.raises(ValueError) as e:
        evaluate(p, np.zeros((1, p.n_params)), "python")
    assert str(e.value).startswith(msg)
    from tshc.engine.result import EvalResult

    claims = EvalResult(  # the kernel's: the state turns non-finite in step 2, a crash
        solved=np.array([[False]]),
        steps=np.array([[2]]),
        path=np.zeros((1, 1)),
        ret=np.full((1, 1), -np.inf),
        final_state=np.array([[[0.1, np.nan]]]),
    )
    write_controller(tmp_path / "c.json", controller_dict(p, np.zeros(p.n_params), results=claims))
    r = CliRunner().invoke(cli, ["verify", str(tmp_path / "c.json"), "--plant", f"{path}:PLANT", "--backend", "python"])
    assert r.exit_code == 2 and isinstance(r.exception, SystemExit) and msg in " ".join(r.output.split())
