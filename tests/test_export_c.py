"""C export: the generated C99 header, compiled with gcc, against the Python controller and recorded outputs.

The network ``<prefix>_act`` is held against ``MLP.forward`` on 10,000 random float32 feature vectors (max abs
difference < 1e-5); ``<prefix>_step`` against ``Controller.act`` along closed-loop trajectories (to 1e-9: the
network's sums run in another order in numpy), ``<prefix>_plan`` against ``Controller.plan``, and the cart-pole
step against features + ``MLP.forward`` + the semantics §7 force scaling. Bit for bit: the closed loops of
``data/export_c`` (the Experiment 3 and 4 controllers, a cart-pole, a spatial-VVC bicycle) reproduce the recorded
outputs of C written by hand for the bicycle and the cart-pole, and a user's car plant that declares what the
bicycle declares gets C that reproduces them too.

A plant whose locals are named like C keywords, <math.h> names and the generated names, keeps conditions in locals
and calls helpers of its module gets C that compiles warning-free and steps like ``Controller.act`` (the quadrotor
example too); an untranslatable construct is refused with its file:line; non-finite setpoints, states and weights
return error codes. ``--precision float32``: no double anywhere (``-Wdouble-promotion``), the Experiment 3 and 4
controllers still solve every certified task closed-loop on the double plant, and the header builds for a
Cortex-M4F without soft-float routines (where arm-none-eabi-gcc is installed).
"""

from __future__ import annotations

import copy
import hashlib
import json
import math
import os
import re
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest
from oracles import cartpole
from oracles.bicycle import mirror_state

from tshc.export.c import c_double, export_c, export_partition_c, main_export
from tshc.files.controller_file import controller_dict, problem_from_dict, read_controller, write_controller
from tshc.online.controller import Controller
from tshc.plants.bicycle import BicycleParams
from tshc.plants.cartpole import CartPoleParams
from tshc.problem import Problem
from tshc.problem.constraints import VVC, clip, scale_output
from tshc.problem.features import Features
from tshc.problem.networks import MLP
from tshc.problem.tasks import DEG, Task, heading_grid

GCC = shutil.which("gcc")
pytestmark = pytest.mark.skipif(GCC is None, reason="gcc not installed")
CFLAGS = ["-std=c99", "-O2", "-Wall", "-Wextra", "-pedantic", "-Werror"]
N_RANDOM = 10_000

# A harness that feeds binary records through the generated header: act (float32), act_d, step, plan.
HARNESS = r"""
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include "controller.h"

static void rd(void *p, size_t size, size_t n, FILE *f)
{
    if (fread(p, size, n, f) != n) {
        fprintf(stderr, "short read\n");
        exit(3);
    }
}

int main(int argc, char **argv)
{
    FILE *fi, *fo;
    long long n, k;
    if (argc != 4) return 2;
    fi = fopen(argv[2], "rb");
    fo = fopen(argv[3], "wb");
    if (!fi || !fo) return 2;
    rd(&n, sizeof n, 1, fi);
    if (strcmp(argv[1], "act") == 0) {
        for (k = 0; k < n; ++k) {
            float s[TSHC_N_IN], u[TSHC_N_OUT];
            rd(s, sizeof(float), TSHC_N_IN, fi);
            tshc_act(s, u);
            fwrite(u, sizeof(float), TSHC_N_OUT, fo);
        }
    } else if (strcmp(argv[1], "act_d") == 0) {
        for (k = 0; k < n; ++k) {
            double s[TSHC_N_IN], u[TSHC_N_OUT];
            rd(s, sizeof(double), TSHC_N_IN, fi);
            tshc_act_d(s, u);
            fwrite(u, sizeof(double), TSHC_N_OUT, fo);
        }
    } else if (strcmp(argv[1], "step") == 0) {
        double start[4], mirror;
        tshc_memory m;
        rd(start, sizeof(double), 4, fi);
        rd(&mirror, sizeof(double), 1, fi);
        tshc_reset(&m, start, mirror != 0.0);
        for (k = 0; k < n; ++k) {
            double zg[8], a[TSHC_N_OUT];
            rd(zg, sizeof(double), 8, fi);
            tshc_step(&m, zg, zg + 4, a);
            fwrite(a, sizeof(double), TSHC_N_OUT, fo);
        }
#ifdef TSHC_N_GOAL_TUPLES
    } else if (strcmp(argv[1], "plan") == 0) {
        double wf[4];
        rd(wf, sizeof(double), 4, fi);
        for (k = 0; k < n; ++k) {
            double sp[4], out[7] = {0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0};
            tshc_plan_info info = {-2, -2, {0.0, 0.0, 0.0}};
            rd(sp, sizeof(double), 4, fi);
            out[0] = (double)tshc_plan(sp, wf[0] != 0.0 ? wf + 1 : NULL, out + 1, &info);
            out[5] = (double)info.task;
            out[6] = (double)info.certified;
            fwrite(out, sizeof(double), 7, fo);
        }
    } else if (strcmp(argv[1], "drive") == 0) {
        /* closed loop on the kinematic bicycle (explicit Euler, as tshc.plants.bicycle.step): start, goal,
         * mirror, wheelbase; per step the state after it and m.done */
        double z[4], goal[4], mw[2];
        tshc_memory m;
        rd(z, sizeof(double), 4, fi);
        rd(goal, sizeof(double), 4, fi);
        rd(mw, sizeof(double), 2, fi);
        tshc_reset(&m, z, mw[0] != 0.0);
        for (k = 0; k < n; ++k) {
            double a[TSHC_N_OUT], rec[5];
            double x = z[0], y = z[1], psi = z[2];
            tshc_step(&m, z, goal, a);
            z[0] = x + TSHC_TS * a[0] * cos(psi);
            z[1] = y + TSHC_TS * a[0] * sin(psi);
            z[2] = psi + TSHC_TS / mw[1] * a[0] * (sin(a[1]) / cos(a[1]));
            z[3] = a[0];
            memcpy(rec, z, sizeof z);
            rec[4] = (double)m.done;
            fwrite(rec, sizeof(double), 5, fo);
        }
#endif
    } else {
        return 2;
    }
    fclose(fo);
    fclose(fi);
    return 0;
}
"""


class CController:
    """The exported header compiled into the harness; each call runs it once over a batch of records."""

    def __init__(self, doc: dict, workdir: Path) -> None:
        workdir.mkdir(parents=True, exist_ok=True)
        self.dir = workdir
        (workdir / "controller.h").write_text(export_c(doc))
        (workdir / "harness.c").write_text(HARNESS)
        self.exe = workdir / "harness"
        cmd = [GCC, *CFLAGS, "-o", str(self.exe), str(workdir / "harness.c"), "-lm"]
        res = subprocess.run(cmd, capture_output=True, text=True)
        assert res.returncode == 0, f"gcc failed:\n{res.stderr}"
        problem, _ = problem_from_dict(doc)
        self.n_out = problem.network.n_out

    def _run(self, mode: str, payload: bytes, dtype: type, width: int) -> np.ndarray:
        fin, fout = self.dir / f"{mode}.in", self.dir / f"{mode}.out"
        fin.write_bytes(payload)
        res = subprocess.run([str(self.exe), mode, str(fin), str(fout)], capture_output=True, text=True)
        assert res.returncode == 0, res.stderr
        return np.fromfile(fout, dtype=dtype).reshape(-1, width)

    def act(self, s: np.ndarray) -> np.ndarray:
        s = np.ascontiguousarray(s, dtype=np.float32)
        return self._run("act", np.int64(len(s)).tobytes() + s.tobytes(), np.float32, self.n_out)

    def act_d(self, s: np.ndarray) -> np.ndarray:
        s = np.ascontiguousarray(s, dtype=np.float64)
        return self._run("act_d", np.int64(len(s)).tobytes() + s.tobytes(), np.float64, self.n_out)

    def steps(self, start, mirror: bool, states: np.ndarray, goals: np.ndarray) -> np.ndarray:
        """Reset at ``start``, then one step per row of ``states`` with the goal of that row."""
        zg = np.ascontiguousarray(np.hstack([states, goals]), dtype=np.float64)
        head = np.int64(len(zg)).tobytes() + np.array([*start, float(mirror)], dtype=np.float64).tobytes()
        return self._run("step", head + zg.tobytes(), np.float64, self.n_out)

    def plan(self, setpoints: np.ndarray, weights=None) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """``(mirror, goal, task, certified)`` of ``<prefix>_plan`` per setpoint row (``weights`` None: NULL)."""
        sp = np.ascontiguousarray(setpoints, dtype=np.float64)
        wf = [0.0, 0.0, 0.0, 0.0] if weights is None else [1.0, *weights]
        head = np.int64(len(sp)).tobytes() + np.array(wf, dtype=np.float64).tobytes()
        out = self._run("plan", head + sp.tobytes(), np.float64, 7)
        return out[:, 0].astype(int), out[:, 1:5], out[:, 5].astype(int), out[:, 6].astype(bool)

    def drive(self, start, goal, mirror: bool, wheelbase: float, n: int) -> tuple[np.ndarray, np.ndarray]:
        """``n`` closed-loop steps in C: the states after each step [n, 4] and ``done`` after each step."""
        head = np.int64(n).tobytes() + np.array([*start, *goal, float(mirror), wheelbase], dtype=np.float64).tobytes()
        out = self._run("drive", head, np.float64, 5)
        return out[:, :4], out[:, 4].astype(bool)


# ---------------------------------------------------------------------------------------------- controllers
def bicycle_problem(
    features: str = "goal_delta_steer",
    layers: tuple[int, ...] = (5, 8, 2),
    vvc: VVC | None = None,
    headings: tuple[float, ...] = (30.0, 120.0, 170.0),
    t_max: int = 300,
) -> Problem:
    """Exp. 3-like tasks (0,0,0,0) -> (0,0,psi,0); constant-margin VVC unless given."""
    return Problem(
        tasks=heading_grid(psi_goal_deg=list(headings), t_max=t_max),
        network=MLP(layers),
        features=Features(features),
        model=BicycleParams(),
        vvc=VVC("constant_margin") if vvc is None else vvc,
    )


def cartpole_problem(layers: tuple[int, ...] = (5, 64, 64, 1), t_max: int = 300) -> Problem:
    tasks = [
        Task(start=(0.0, 0.0, th, 0.0), goal=(0.0,) * 4, tolerance={"angle": 12 * DEG}, t_max=t_max, t_goal=25)
        for th in (math.pi, 0.3, -0.2)
    ]
    return Problem(
        tasks=tasks,
        network=MLP(layers),
        features=Features("cartpole_sincos"),
        model=CartPoleParams(),
        model_name="cartpole",
    )


def make_doc(problem: Problem, sd: float, seed: int, backend: str = "numba") -> dict:
    theta = np.random.default_rng(seed).normal(0.0, sd, problem.n_params)
    return controller_dict(problem, theta, backend=backend)


CONTROLLERS = {
    # name: (problem builder, weight standard deviation); sd 300 is the scale of trained weights (sigma up to 1000)
    "bicycle-5-8-2-sd300": (lambda: bicycle_problem(), 300.0),
    "bicycle-5-8-2-sd1": (lambda: bicycle_problem(), 1.0),
    "bicycle-5-8-2-init": (lambda: bicycle_problem(), 0.001),
    "bicycle-4-16-16-2-spatial-sd3": (
        lambda: bicycle_problem("goal_delta", (4, 16, 16, 2), VVC("spatial", radius=5.0)),
        3.0,
    ),
    "bicycle-5-8-2-novvc-sd30": (lambda: bicycle_problem(vvc=VVC("none")), 30.0),
    "cartpole-5-64-64-1-sd300": (lambda: cartpole_problem(), 300.0),
    "cartpole-5-64-64-1-sd0.3": (lambda: cartpole_problem(), 0.3),
    "cartpole-5-16-1-sd2": (lambda: cartpole_problem((5, 16, 1)), 2.0),
}


@pytest.fixture(scope="module")
def built(tmp_path_factory) -> dict[str, tuple[dict, CController]]:
    out = {}
    for k, (name, (build, sd)) in enumerate(CONTROLLERS.items()):
        doc = make_doc(build(), sd, seed=100 + k)
        out[name] = (doc, CController(doc, tmp_path_factory.mktemp(name)))
    return out


def random_features(rng: np.random.Generator, n: int, n_in: int) -> np.ndarray:
    """Feature vectors in float32: mostly O(1) (normalised features), some far out, some exact zeros and +-1."""
    s = rng.normal(0.0, 1.5, (n, n_in))
    far = rng.random(n) < 0.1
    s[far] = rng.uniform(-50.0, 50.0, (int(far.sum()), n_in))
    s[:10] = 0.0
    s[10:20] = rng.choice([-1.0, 1.0], (10, n_in))
    return s.astype(np.float32)


# ---------------------------------------------------------------------------------------------- network
@pytest.mark.parametrize("name", list(CONTROLLERS))
def test_act_matches_python_forward(built, name: str) -> None:
    doc, cc = built[name]
    problem, theta = problem_from_dict(doc)
    rng = np.random.default_rng(7)
    s = random_features(rng, N_RANDOM, problem.network.n_in)
    ref = problem.network.forward(theta, s.astype(np.float64))
    u = cc.act(s)
    assert u.shape == (N_RANDOM, problem.network.n_out)
    err = float(np.max(np.abs(u.astype(np.float64) - ref)))
    print(f"{name}: max |C tshc_act (float) - MLP.forward| = {err:.3g}")
    assert err < 1e-5
    # the double interface agrees up to the summation order of the pre-activations (|W h| up to ~1e5 here);
    # the float one is within float32 rounding of |u| <= 1
    err_d = float(np.max(np.abs(cc.act_d(s.astype(np.float64)) - ref)))
    print(f"{name}: max |C tshc_act_d - MLP.forward| = {err_d:.3g}")
    assert err_d < 1e-9
    assert err <= 2.0**-24
    if name.endswith("sd1"):  # not a saturated network: the comparison exercises tanh away from +-1
        assert np.mean(np.abs(ref) < 0.9) > 0.2


def test_literals_round_trip() -> None:
    xs = [0.1, -0.0, 1e300, -2.5e-308, 5e-324, math.pi, 1.0, 300.123456789012345, -7.0]
    for x in xs:
        lit = c_double(x)
        assert float(lit) == x and math.copysign(1.0, float(lit)) == math.copysign(1.0, x), lit
        assert any(c in lit for c in ".e"), lit  # a double literal, never an int
    assert c_double(math.inf) == "HUGE_VAL" and c_double(-math.inf) == "(-HUGE_VAL)" and c_double(math.nan) == "NAN"


# ---------------------------------------------------------------------------------------------- closed loop
BICYCLES = [n for n in CONTROLLERS if n.startswith("bicycle")]


def assert_controls_close(c: np.ndarray, py: np.ndarray, what: str) -> float:
    assert c.shape == py.shape, what
    err = float(np.max(np.abs(c - py) / np.maximum(1.0, np.abs(py))))
    assert err <= 1e-9, f"{what}: max relative difference {err:.3g}"
    return err


@pytest.mark.parametrize("name", BICYCLES)
@pytest.mark.parametrize("mirror", [False, True])
def test_step_matches_controller_simulate(built, name: str, mirror: bool) -> None:
    """C step over the states of ``Controller.simulate`` gives the same controls."""
    doc, cc = built[name]
    ctl = Controller.from_dict(doc)
    total = 0
    for k, task in enumerate(ctl.problem.tasks):
        sim = ctl.simulate(k, mirror=mirror)
        start, goal = task.start, task.goal
        if mirror:
            start, goal = mirror_state(start), mirror_state(goal)
        states = sim["states"][:-1]
        a = cc.steps(start, mirror, states, np.tile(goal, (len(states), 1)))
        err = assert_controls_close(a, sim["controls"], f"{name} task {k} mirror={mirror}")
        print(f"{name} task {k} mirror={mirror}: {len(states)} steps, max rel |C step - act| = {err:.3g}")
        total += len(states)
    assert total >= 300


@pytest.mark.parametrize("name", BICYCLES)
def test_step_matches_controller_act_with_measurement_noise(built, name: str) -> None:
    """Online use: measured states off the model (noisy speed and pose), goals changing mid-episode."""
    doc, cc = built[name]
    ctl = Controller.from_dict(doc)
    rng = np.random.default_rng(3)
    for mirror in (False, True):
        sim = ctl.simulate(0, mirror=mirror)
        states = sim["states"][:-1] + rng.normal(0.0, [0.05, 0.05, 0.02, 0.3], (len(sim["states"]) - 1, 4))
        goals = np.tile(ctl.problem.tasks[0].goal, (len(states), 1))
        goals[len(goals) // 2 :] = [1.0, -2.0, 2.5, 0.5]  # a new goal half way
        start = states[0]
        ctl.reset(start, mirror=mirror)
        py = np.array([ctl.act(z, g) for z, g in zip(states, goals, strict=True)])
        a = cc.steps(start, mirror, states, goals)
        err = assert_controls_close(a, py, f"{name} mirror={mirror}")
        print(f"{name} noisy mirror={mirror}: {len(states)} steps, max rel |C step - act| = {err:.3g}")


CARTPOLES = [n for n in CONTROLLERS if n.startswith("cartpole")]


def python_cartpole_force(problem: Problem, theta: np.ndarray, z) -> float:
    """semantics §7 force from the Python pieces: features, MLP.forward, clip and affine scaling."""
    u = problem.network.forward(theta, problem.feature_vector(z, None))
    return scale_output(clip(float(u[0]), -1.0, 1.0), problem.model.force_min, problem.model.force_max)


@pytest.mark.parametrize("name", CARTPOLES)
def test_cartpole_step_matches_python(built, name: str) -> None:
    doc, cc = built[name]
    problem, theta = problem_from_dict(doc)
    p = problem.model
    states = []
    for task in problem.tasks:  # closed loop through the semantics §7 reference step
        z = task.start
        for _ in range(200):
            states.append(z)
            z, _force = cartpole.reference_step(z, problem.network.forward(theta, problem.feature_vector(z, None)), p)
            if not all(math.isfinite(c) for c in z):
                break
    rng = np.random.default_rng(11)
    rand = rng.uniform([-3.0, -5.0, -4 * math.pi, -10.0], [3.0, 5.0, 4 * math.pi, 10.0], (2000, 4))
    states = np.vstack([np.array(states), rand])
    py = np.array([[python_cartpole_force(problem, theta, z)] for z in states])
    a = cc.steps(states[0], False, states, np.zeros_like(states))
    err = assert_controls_close(a, py, name)
    print(f"{name}: {len(states)} states, max rel |C step - Python force| = {err:.3g}")
    assert np.all((a >= p.force_min) & (a <= p.force_max))


# ---------------------------------------------------------------------------------------------- goal tuples
@pytest.fixture(scope="module")
def planned(tmp_path_factory) -> tuple[Controller, CController]:
    """Seven goals off the origin; tuples for five tasks plus one whose reached state ties with task 3's."""
    rng = np.random.default_rng(2)
    goals = [
        (float(rng.uniform(-2, 2)), float(rng.uniform(-2, 2)), h * DEG, float(rng.uniform(-0.5, 1.0)))
        for h in (0.0, 30.0, 60.0, 90.0, 120.0, 150.0, 180.0)
    ]
    tol = {"distance": 0.25, "heading": 1 * DEG, "speed": 5 / 3.6}
    problem = Problem(
        tasks=[Task(start=(0.0,) * 4, goal=g, tolerance=tol, t_max=5) for g in goals],
        network=MLP((5, 8, 2)),
        vvc=VVC("constant_margin"),
    )
    doc = make_doc(problem, 1.0, seed=1)
    tuples = []
    for k in (0, 2, 3, 5, 6):
        goal = np.array(problem.tasks[k].goal)
        reached = goal + rng.normal(0.0, [0.15, 0.15, 1.5 * DEG, 0.2])
        tuples.append({"task": k, "intended": goal.tolist(), "reached": reached.tolist()})
    tie = dict(tuples[2])  # task 3's reached state, task 4's intended goal: the first tuple must win
    tuples.append({"task": 4, "intended": list(problem.tasks[4].goal), "reached": tie["reached"]})
    doc["goal_tuples"] = tuples
    return Controller.from_dict(doc), CController(doc, tmp_path_factory.mktemp("plan"))


@pytest.mark.parametrize("weights", [None, (1.0, 1.0, 0.0), (4.0, 10.0, 3.0)])
def test_plan_matches_controller_plan(planned, weights) -> None:
    ctl, cc = planned
    rng = np.random.default_rng(3 if weights is None else int(weights[1]))
    sp = np.column_stack(
        [
            rng.uniform(-3, 3, 3000),
            rng.uniform(-3, 3, 3000),
            rng.uniform(-3 * math.pi, 3 * math.pi, 3000),
            rng.uniform(-2, 2, 3000),
        ]
    )
    special = [0.0, math.pi, -math.pi, 2 * math.pi, 15 * DEG, 195 * DEG, -1e-12, 1e-12]
    sp[: len(special), 2] = special
    sp[: len(special), :2] = 0.0
    # setpoints on reached goals (and their mirror images): the certified branch
    reached = np.array([g["reached"] for g in ctl.goal_tuples])
    sp[100 : 100 + len(reached)] = reached
    sp[200 : 200 + len(reached)] = [mirror_state(r) for r in reached]
    mirror, goal, task, certified = cc.plan(sp, weights)
    for k, z in enumerate(sp):
        p = ctl.plan(z, weights)
        assert mirror[k] == int(p.mirror), (k, z)
        assert np.array_equal(goal[k], p.goal), (k, z, goal[k], p.goal)
        assert task[k] == p.task and certified[k] == p.certified, (k, z)
    assert 0 < mirror.sum() < len(sp)  # both halves exercised
    assert len({tuple(g) for g in goal}) == 10  # all five distinct intended goals picked, in both frames
    assert certified[100 : 100 + len(reached)].all() and certified[200 : 200 + len(reached)].all()
    assert not certified[1000:].all()


def test_plan_without_goal_tuples_returns_minus_one(built) -> None:
    doc, cc = built["bicycle-5-8-2-sd1"]
    assert doc["goal_tuples"] == []  # random weights solve nothing
    mirror, _, task, _ = cc.plan(np.zeros((3, 4)))
    assert mirror.tolist() == [-1, -1, -1] and task.tolist() == [-1, -1, -1]


# ---------------------------------------------------------------------------------------------- API, errors
def test_two_prefixes_in_one_program(built, tmp_path) -> None:
    doc_a, _ = built["bicycle-5-8-2-sd1"]
    doc_b, _ = built["cartpole-5-16-1-sd2"]
    (tmp_path / "a.h").write_text(export_c(doc_a, "ctl_a"))
    (tmp_path / "b.h").write_text(export_c(doc_b, "ctl_b"))
    (tmp_path / "main.c").write_text(
        '#include <stdio.h>\n#include "a.h"\n#include "b.h"\n'
        "int main(void) {\n"
        "    float s[CTL_A_N_IN] = {0.5f, -0.25f, 1.0f, 0.0f, 0.125f}, u[CTL_A_N_OUT], t[CTL_B_N_OUT];\n"
        "    ctl_a_act(s, u);\n    ctl_b_act(s, t);\n"
        '    printf("%.9g %.9g %.9g\\n", u[0], u[1], t[0]);\n    return 0;\n}\n'
    )
    exe = tmp_path / "main"
    cmd = [GCC, *CFLAGS, "-o", str(exe), str(tmp_path / "main.c"), "-lm"]
    res = subprocess.run(cmd, capture_output=True, text=True)
    assert res.returncode == 0, res.stderr
    got = [float(v) for v in subprocess.run([str(exe)], capture_output=True, text=True, check=True).stdout.split()]
    s = np.array([0.5, -0.25, 1.0, 0.0, 0.125])
    pa, ta = problem_from_dict(doc_a)
    pb, tb = problem_from_dict(doc_b)
    ref = [*pa.network.forward(ta, s), *pb.network.forward(tb, s)]
    assert np.max(np.abs(np.array(got) - ref)) < 1e-7


def test_refuses_what_it_cannot_export(built) -> None:
    doc, _ = built["bicycle-5-8-2-sd1"]
    bad = copy.deepcopy(doc)
    bad["network"]["kind"] = "rnn"
    with pytest.raises(ValueError, match=r"network\.kind: 'rnn' cannot be exported.*supported: mlp, lstm, gru"):
        export_c(bad)
    bad = copy.deepcopy(doc)
    bad["model"]["name"] = "quadrotor"  # a plant this process has not loaded: refused, nothing imported
    with pytest.raises(ValueError, match=r"model\.name: 'quadrotor' is neither a built-in plant .* --plant"):
        export_c(bad)
    bad = copy.deepcopy(doc)
    bad["network"]["theta"] = bad["network"]["theta"][:-1]
    del bad["network"]["params"]
    with pytest.raises(ValueError, match=r"network\.theta"):
        export_c(bad)
    with pytest.raises(ValueError, match="format"):
        export_c({"format": "tshc-controller/0"})
    for prefix in ("1abc", "a-b", "", "x" * 33):
        with pytest.raises(ValueError, match="name_prefix"):
            export_c(doc, prefix)


def test_main_export_writes_atomically_and_never_clobbers(built, tmp_path) -> None:
    doc, _ = built["bicycle-5-8-2-sd1"]
    src = write_controller(tmp_path / "controller.json", doc)
    out = tmp_path / "controller.h"
    assert main_export(src, out) == out
    text = out.read_text()
    assert text == export_c(doc) and text.startswith("/*") and "void tshc_act(const float s[" in text
    assert "#include" in text and [ln for ln in text.splitlines() if ln.startswith("#include")] == ["#include <math.h>"]
    mtime = os.stat(out).st_mtime_ns
    assert main_export(src, out) == out and os.stat(out).st_mtime_ns == mtime  # identical: left alone
    problem, theta = problem_from_dict(doc)
    theta[0] += 1.0
    changed = controller_dict(problem, theta)  # another controller, with its own hashes
    write_controller(src, changed)
    with pytest.raises(FileExistsError, match="force"):
        main_export(src, out)
    assert out.read_text() == text
    main_export(src, out, force=True)
    assert out.read_text() == export_c(changed) != text
    with pytest.raises(ValueError, match=r"format: 'rust' is not supported \(allowed: c\)"):
        main_export(src, tmp_path / "x.rs", fmt="rust")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["controller.h", "controller.json"]  # no temp files
    # on the command line, an --out in a missing folder (or a folder) is refused with exit 2, naming --out
    from click.testing import CliRunner

    from tshc.cli import cli

    for bad, said in ((tmp_path / "missing" / "o.h", "does not exist"), (tmp_path, "is a directory")):
        r = CliRunner().invoke(cli, ["export", str(src), "--out", str(bad)])
        assert r.exit_code == 2 and "--out" in r.output and said in r.output, r.output
    assert sorted(p.name for p in tmp_path.iterdir()) == ["controller.h", "controller.json"]


# ------------------------------------------------------------------------------- recorded closed loops (bit for bit)
REFERENCE = Path(__file__).parent / "data" / "export_c"
RECORDED = json.loads((REFERENCE / "reference.json").read_text())


def drive_recorded(header: str, cases: str, cartpole_plant: bool, workdir: Path) -> str:
    """Compile ``data/export_c/driver.c`` against ``header``; its output (hex floats) on ``cases``."""
    (workdir / "controller.h").write_text(header)
    exe = workdir / "driver"
    flags = [*CFLAGS, *(["-DCARTPOLE"] if cartpole_plant else [])]
    res = subprocess.run(
        [GCC, *flags, "-I", str(workdir), str(REFERENCE / "driver.c"), "-o", str(exe), "-lm"],
        capture_output=True,
        text=True,
    )
    assert res.returncode == 0, f"gcc failed:\n{res.stderr}"
    return subprocess.run([str(exe)], input=cases, capture_output=True, text=True, check=True).stdout


@pytest.mark.parametrize("name", sorted(RECORDED))
def test_closed_loops_reproduce_the_recorded_outputs(name: str, tmp_path: Path) -> None:
    """Every tshc_step output of every closed loop (each certified task, plain and mirrored, and the goals tshc_plan
    picks for setpoints) and every tshc_plan result equals, as a hex float, what the recording gave."""
    doc = read_controller(REFERENCE / f"{name}.json")
    cases = (REFERENCE / f"{name}.cases").read_text()
    out = drive_recorded(export_c(doc), cases, doc["model"]["name"] == "cartpole", tmp_path)
    assert out.count("\n") == RECORDED[name]["output_lines"]
    assert hashlib.sha256(out.encode()).hexdigest() == RECORDED[name]["outputs_sha256"]
    if name == "exp4":  # the recording covers a certified task, mirrored loops and plan lookups
        assert cases.count("drive") >= 3 and cases.count("plan") >= 50
        assert " 1 3000 " in cases  # a mirrored 3000-step loop


# A user's car: the bicycle's declarations (mirror, hold, pose_states, errors, a speed window) under another name,
# its functions written with locals named like the generated C's own names and C keywords.
USER_CAR = """
import math
from dataclasses import dataclass

from tshc.plants import KMH, Channel, Feature, Mirror, Plant, sincos, sqrt, wrap


@dataclass(frozen=True)
class Params:
    ts: float = 0.01
    wheelbase: float = 3.5
    v_min: float = -10.0 * KMH
    v_max: float = 50.0 * KMH
    dv_min: float = -4.0
    dv_max: float = 2.5
    delta_min: float = -35.0 * math.pi / 180.0
    delta_max: float = 35.0 * math.pi / 180.0
    ddelta_min: float = -60.0 * math.pi / 180.0
    ddelta_max: float = 60.0 * math.pi / 180.0
    margin: float = MARGIN


def step(z, u, p, ts):
    x, y, psi, _ = z
    v, delta = u
    sp, cp = sincos(psi)
    sd, cd = sincos(delta)
    return (x + ts * v * cp, y + ts * v * sp, psi + ts / p.wheelbase * v * (sd / cd), v)


def window(z, g, p):
    lo, hi = g[3] - p.margin, g[3] + p.margin
    return lo, hi


def goal(z, g, tol, p):
    s, f = z[0] - g[0], z[1] - g[1]
    double = wrap(z[2] - g[2])
    return (sqrt(s * s + f * f) <= tol[0]) & (abs(double) <= tol[1]) & (abs(z[3] - g[3]) <= tol[2])


def errors(z, g, p):
    u, a = z[0] - g[0], z[1] - g[1]
    return (sqrt(u * u + a * a), abs(wrap(z[2] - g[2])), abs(z[3] - g[3]))


def features(z, g, a, p):
    m = g[0] - z[0]
    k = g[1] - z[1]
    int = g[2] - z[2]
    zs = g[3] - z[3]
    return (m, k, int, zs, a[1])


PLANT = Plant(
    name="my_car",
    states=("x", "y", "psi", "v"),
    controls=(
        Channel("v", "v_min", "v_max", "dv_min", "dv_max", prev_state="v", window=window, hold=0.0),
        Channel("delta", "delta_min", "delta_max", "ddelta_min", "ddelta_max"),
    ),
    params=Params,
    step=step,
    goal=goal,
    tolerances=("distance", "heading", "speed"),
    angles=("psi",),
    pose_states=("x", "y", "psi"),
    features={"steer": Feature(features, 5, (1.0, 1.0, math.pi, 5.0 / 3.6), n_scale=4)},
    mirror=Mirror(states=("y", "psi"), controls=("delta",), by="psi"),
    errors=errors,
)
"""


def user_car_doc(doc: dict, tmp_path: Path) -> dict:
    """The controller ``doc`` (a constant-margin bicycle) on the user car: same tasks, theta and goal tuples."""
    from tshc.plants.registry import load_plant_ref

    bike, theta = problem_from_dict(doc)
    assert bike.vvc.kind == "constant_margin"
    path = tmp_path / "my_car.py"
    path.write_text(USER_CAR.replace("MARGIN", repr(bike.vvc.margin)))
    car = load_plant_ref(f"{path}:PLANT")
    problem = Problem(
        tasks=bike.tasks,
        network=bike.network,
        features=Features("steer", scale=bike.features.scale),
        model=car.params(),
        model_name=car.name,
    )
    out = controller_dict(problem, theta, backend="python")
    out["goal_tuples"] = copy.deepcopy(doc["goal_tuples"])
    return out


@pytest.mark.parametrize("name", ["exp4", "exp3"])
def test_a_user_car_plant_gets_the_same_c(name: str, tmp_path: Path) -> None:
    """The Experiment 3 and 4 controllers on a user's car plant: its header reproduces the recorded bicycle outputs
    bit for bit (done and standstill, mirroring, plan), and no plant local clashes with the generated names."""
    doc = read_controller(REFERENCE / f"{name}.json")
    header = export_c(user_car_doc(doc, tmp_path))
    for local in ("s", "f", "double", "u", "a", "m", "k", "int", "zs"):
        assert f"double l_{local} = " in header
    assert "kinematic_bicycle" not in header and "my_car" in header
    out = drive_recorded(header, (REFERENCE / f"{name}.cases").read_text(), False, tmp_path)
    assert hashlib.sha256(out.encode()).hexdigest() == RECORDED[name]["outputs_sha256"]


# ------------------------------------------------------------------------------- names, conditions and helpers
# A plant whose functions use locals named like C keywords (int, double, float, auto, signed), <math.h> names (fabs,
# hypot, exp, NAN), the generated C's own names (s, f, m, k, u, a, tshc_act) and the docs' idioms: `s, c =
# sincos(...)`, conditions kept in locals and combined with & (the quadrotor's goal test), helpers of the module
# that take the state tuple, return a nested tuple or a condition, and call each other.
CLASH_CAR = """
import math
from dataclasses import dataclass

from tshc.plants import KMH, Channel, Feature, Mirror, Plant, sincos, sqrt, wrap

GAIN = 1.0


@dataclass(frozen=True)
class Params:
    ts: float = 0.01
    wheelbase: float = 3.5
    v_min: float = -10.0 * KMH
    v_max: float = 50.0 * KMH
    dv_min: float = -4.0
    dv_max: float = 2.5
    delta_min: float = -35.0 * math.pi / 180.0
    delta_max: float = 35.0 * math.pi / 180.0
    ddelta_min: float = -60.0 * math.pi / 180.0
    ddelta_max: float = 60.0 * math.pi / 180.0
    margin: float = 1.0


def step(z, u, p, ts):
    x, y, psi, _ = z
    v, delta = u
    sp, cp = sincos(psi)
    sd, cd = sincos(delta)
    return (x + ts * v * cp, y + ts * v * sp, psi + ts / p.wheelbase * v * (sd / cd), v)


def dist(dx, dy):
    return sqrt(dx * dx + dy * dy)


def rotate(z, g, p):
    s, c = sincos(z[2])
    ex, ey = g[0] - z[0], g[1] - z[1]
    return (c * ex + s * ey, -s * ex + c * ey), dist(ex, ey) * GAIN + 0.0 * p.margin


def near(e, tol):
    return e <= tol


def window(z, g, p):
    lo, hi = g[3] - p.margin, g[3] + p.margin
    return lo, hi


def goal(z, g, tol, p):
    s, f = z[0] - g[0], z[1] - g[1]
    double = wrap(z[2] - g[2])
    ok = near(dist(s, f), tol[0])
    heading = abs(double) <= tol[1]
    slow = abs(z[3] - g[3]) <= tol[2]
    return ok & heading & slow


def errors(z, g, p):
    u, a = z[0] - g[0], z[1] - g[1]
    return (dist(u, a), abs(wrap(z[2] - g[2])), abs(z[3] - g[3]))


def features(z, g, a, p):
    (int, float), auto = rotate(z, g, p)
    signed = wrap(g[2] - z[2])
    fabs, hypot = sincos(signed)
    tshc_act = g[3] - z[3]
    f = a[1]
    s = f
    m = max(max(int, float), auto)
    k = 1.0 if (m > 0) & (not (auto < 0)) else 0.5
    s = s + 0.0 * k
    exp = sqrt(abs(int)) * 0.0
    NAN = exp
    return (int + NAN, float, signed + 0.0 * (fabs + hypot), tshc_act, s)


PLANT = Plant(
    name="NAME",
    states=("x", "y", "psi", "v"),
    controls=(
        Channel("v", "v_min", "v_max", "dv_min", "dv_max", prev_state="v", window=window, hold=0.0),
        Channel("delta", "delta_min", "delta_max", "ddelta_min", "ddelta_max"),
    ),
    params=Params,
    step=step,
    goal=goal,
    tolerances=("distance", "heading", "speed"),
    angles=("psi",),
    pose_states=("x", "y", "psi"),
    features={"steer": Feature(features, 5, (1.0, 1.0, math.pi, 5.0 / 3.6), n_scale=4)},
    mirror=Mirror(states=("y", "psi"), controls=("delta",), by="psi"),
    errors=errors,
)
"""


def compile_main(d: Path) -> Path:
    """``d/main.c`` compiled with CFLAGS (warnings are errors) into ``d/main``."""
    exe = d / "main"
    res = subprocess.run([GCC, *CFLAGS, "-o", str(exe), str(d / "main.c"), "-lm"], capture_output=True, text=True)
    assert res.returncode == 0, res.stderr
    return exe


def user_plant_doc(source: str, name: str, tmp_path: Path, features: str, sd: float = 1.0, **kw) -> tuple[dict, str]:
    """A controller document on the plant ``source`` (written to ``tmp_path/name.py``) with random weights; the
    plant reference for --plant."""
    from tshc.plants.registry import load_plant_ref

    path = tmp_path / f"{name}.py"
    path.write_text(source.replace('"NAME"', repr(name)))
    ref = f"{path}:PLANT"
    plant = load_plant_ref(ref)
    problem = Problem(
        network=MLP(kw.pop("layers", (5, 6, 2))),
        features=Features(features),
        model=plant.params(),
        model_name=plant.name,
        **kw,
    )
    theta = np.random.default_rng(5).normal(0.0, sd, problem.n_params)
    return controller_dict(problem, theta, backend="python"), ref


def test_plant_locals_named_like_c_and_helpers_translate_and_match_the_controller(tmp_path: Path) -> None:
    """Locals named s, f, int, double, fabs, NAN, tshc_act ..., conditions combined with & and the module's helpers
    (a nested tuple returned, the state tuple passed, a condition returned) give C that compiles with -Wall
    -Wextra -pedantic -Werror and steps, plans and mirrors like Controller.act and Controller.plan."""
    doc, _ = user_plant_doc(
        CLASH_CAR, "clash_car", tmp_path, "steer", tasks=heading_grid(psi_goal_deg=[30.0, 120.0], t_max=120)
    )
    doc["goal_tuples"] = [
        {"task": k, "intended": list(t["goal"]), "reached": [g + 0.01 for g in t["goal"]]}
        for k, t in enumerate(doc["tasks"])
    ]
    header = export_c(doc)
    for local in ("s", "f", "int", "double", "float", "auto", "signed", "fabs", "hypot", "exp", "NAN", "tshc_act"):
        assert re.search(rf"\b(double|int) l_{local} = ", header), local
    assert "static inline void tshc__h0_rotate(const double x_0[4], const double x_1[4], double out_[3])" in header
    assert "static inline int tshc__h0_near(double x_0, double x_1)" in header
    assert "int l_heading = " in header  # a condition in a local is an int; & of ints compiles
    cc = CController(doc, tmp_path / "c")
    ctl = Controller.from_dict(doc)
    steps = 0
    for k, task in enumerate(ctl.problem.tasks):
        for mirror in (False, True):
            sim = ctl.simulate(k, mirror=mirror)
            start, goal = (mirror_state(task.start), mirror_state(task.goal)) if mirror else (task.start, task.goal)
            states = sim["states"][:-1]
            a = cc.steps(start, mirror, states, np.tile(goal, (len(states), 1)))
            assert_controls_close(a, sim["controls"], f"task {k} mirror={mirror}")
            steps += len(states)
    assert steps == 4 * 120
    rng = np.random.default_rng(4)
    sp = np.column_stack([rng.uniform(-3, 3, 300), rng.uniform(-3, 3, 300), rng.uniform(-4, 4, 300), np.zeros(300)])
    mirror, goal, task, certified = cc.plan(sp)
    for k, z in enumerate(sp):
        p = ctl.plan(z)
        assert (mirror[k], task[k], certified[k]) == (int(p.mirror), p.task, p.certified)
        assert np.array_equal(goal[k], p.goal)
    assert 0 < mirror.sum() < len(sp) and set(task) == {0, 1}


QUADROTOR = Path(__file__).parents[1] / "examples" / "plants" / "quadrotor2d.py"


def test_the_quadrotor_example_exports_c_that_compiles(tmp_path: Path) -> None:
    """docs/plants.md's quadrotor (its goal test keeps conditions in locals and returns near & level & slow):
    tshc export --plant writes a header that compiles with -Wall -Werror and whose tshc_step equals
    Controller.act."""
    from click.testing import CliRunner

    from tshc.cli import cli
    from tshc.plants.registry import load_plant_ref

    ref = f"{QUADROTOR}:PLANT"
    plant = load_plant_ref(ref)
    tol = {"distance": 0.1, "angle": 0.087, "speed": 0.2, "rate": 0.5}
    start = (0.0, 3.0, 0.0, 0.0, 0.0, 0.0)
    problem = Problem(
        tasks=[Task(start=start, goal=(2.0, 3.0, 0.0, 0.0, 0.0, 0.0), tolerance=tol, t_max=40)],
        network=MLP((6, 2)),
        features=Features("quad_goal_delta"),
        model=plant.params(),
        model_name=plant.name,
    )
    theta = np.random.default_rng(3).normal(0.0, 0.5, problem.n_params)
    src = write_controller(tmp_path / "quad.json", controller_dict(problem, theta, backend="python"))
    out = tmp_path / "quad.h"
    r = CliRunner().invoke(cli, ["export", "--plant", ref, str(src), "--out", str(out)])
    assert r.exit_code == 0 and r.output == f"wrote {out}\n", r.output
    assert "int l_near = " in out.read_text() and "return ((l_near & l_level) & l_slow);" in out.read_text()
    (tmp_path / "main.c").write_text(
        '#include <stdio.h>\n#include "quad.h"\nint main(void) {\n    tshc_memory m;\n'
        "    double z[6], g[6] = {2.0, 3.0, 0.0, 0.0, 0.0, 0.0}, a[2];\n    int k;\n"
        '    for (k = 0; k < 6; ++k) if (scanf("%lf", &z[k]) != 1) return 1;\n'
        "    tshc_reset(&m, z, 0);\n"
        '    while (scanf("%lf %lf %lf %lf %lf %lf", z, z + 1, z + 2, z + 3, z + 4, z + 5) == 6) {\n'
        '        tshc_step(&m, z, g, a);\n        printf("%.17g %.17g\\n", a[0], a[1]);\n    }\n    return 0;\n}\n'
    )
    exe = compile_main(tmp_path)
    ctl = Controller(problem, theta)
    sim = ctl.simulate(0)
    rows = "\n".join(" ".join(repr(float(v)) for v in z) for z in [start, *sim["states"][:-1]])
    got = subprocess.run([str(exe)], input=rows, capture_output=True, text=True, check=True).stdout.split()
    assert_controls_close(np.array(got, dtype=float).reshape(-1, 2), sim["controls"], "quadrotor")


REFUSED = {  # a construct the C translator does not write, in the features function; what the refusal names
    "    return (g[0] - z[0], (g[1] - z[1]) % 2.0, g[2] - z[2], g[3] - z[3], a[1])": "'%': write a - b * floor(a / b)",
    "    if g[0] > z[0]:\n        return (1.0, 0.0, 0.0, 0.0, a[1])\n    return (0.0, 0.0, 0.0, 0.0, a[1])": (
        "an if statement: write a conditional expression"
    ),
    "    return (g[0] - z[0], g[1] and z[1], g[2] - z[2], g[3] - z[3], a[1])": "'and' / 'or': write (a) & (b)",
    "    return (g[0] - z[0], math.exp(z[1]), g[2] - z[2], g[3] - z[3], a[1])": "calls math.exp()",
    "    q = (p, a[1])\n    return (g[0] - z[0], g[1] - z[1], g[2] - z[2], g[3] - z[3], q[1])": (
        "uses the parameter record 'p' itself"
    ),
}


@pytest.mark.parametrize("body", list(REFUSED))
def test_an_untranslatable_construct_is_refused_naming_the_file_line(body: str, tmp_path: Path) -> None:
    """A construct neither the kernel generator nor the C translator writes is refused when the plant is loaded
    (before any export), with the file and line; the command line says so with exit 2 and writes nothing."""
    from click.testing import CliRunner

    from tshc.cli import cli
    from tshc.plants.plant import PlantCodeError

    start = CLASH_CAR.index("def features(z, g, a, p):\n") + len("def features(z, g, a, p):\n")
    end = CLASH_CAR.index("\n\n\nPLANT")
    source = CLASH_CAR[:start] + body + CLASH_CAR[end:]
    name = f"refused_{list(REFUSED).index(body)}"
    line = source[: source.index(body)].count("\n") + 1
    with pytest.raises(PlantCodeError) as e:
        user_plant_doc(source, name, tmp_path, "steer", tasks=heading_grid(psi_goal_deg=[30.0], t_max=5))
    said = " ".join(str(e.value).split())
    assert said.startswith(f"{tmp_path / name}.py:{line}: "), said
    assert REFUSED[body] in said, said
    doc, _ = user_plant_doc(CLASH_CAR, "clash_ok", tmp_path, "steer", tasks=heading_grid(psi_goal_deg=[30.0], t_max=5))
    src = write_controller(tmp_path / "c.json", doc)
    out = tmp_path / "c.h"
    r = CliRunner().invoke(cli, ["export", "--plant", f"{tmp_path / name}.py:PLANT", str(src), "--out", str(out)])
    assert r.exit_code == 2 and "Traceback" not in r.output and f"{name}.py:" in r.output, r.output
    assert not out.exists()


def test_a_prefix_that_plant_locals_could_collide_with_is_refused(built) -> None:
    doc, _ = built["bicycle-5-8-2-sd1"]
    for prefix in ("l", "l_ctl"):
        with pytest.raises(ValueError, match=r"name_prefix: .* is reserved: the plant's local variables are named l_"):
            export_c(doc, prefix)
    assert "lc_act" in export_c(doc, "lc")


def test_a_header_that_does_not_compile_is_not_written(built, tmp_path: Path, monkeypatch) -> None:
    """The compile check of main_export: a header the compiler rejects is refused (naming the compiler's error and
    the plant function the line came from), and nothing is written."""
    import tshc.export.c as export_module

    doc, _ = built["bicycle-5-8-2-sd1"]
    src = write_controller(tmp_path / "controller.json", doc)
    good = export_c(doc)
    hook = good.index("static inline int tshc__goal(")  # the bicycle's goal hook, translated
    broken = good[:hook] + good[hook:].replace("return (", "return ((", 1)  # a parenthesis left open
    assert broken != good and export_module.compile_error(good) is None
    monkeypatch.setattr(export_module, "export_c", lambda d, name_prefix="tshc", precision="float64": broken)
    out = tmp_path / "controller.h"
    with pytest.raises(ValueError, match=r"model: the generated header does not compile with .*bicycle\.py:\d+.*"):
        main_export(src, out)
    assert not out.exists()
    main_export(src, out, compile_check=False)  # asked not to check: written as it is
    assert out.read_text() == broken


# --------------------------------------------------------------------------------- status codes
STATUS_MAIN = r"""
#include <stdio.h>
#include "controller.h"
int main(void)
{
    double nan = NAN, inf = HUGE_VAL;
    double sp[4] = {0.0, 0.0, 1.0, 0.0}, goal[4] = {7.0, 7.0, 7.0, 7.0}, w[3] = {1.0, 1.0, 1.0};
    double z[4] = {0.0, 0.0, 0.0, 0.0}, a[2], b[2];
    tshc_plan_info info;
    tshc_memory m, m2;
    int k, r;
    /* plan: each entry NaN, then +-inf; goal untouched, info.task -1 */
    for (k = 0; k < 4; ++k) {
        double bad[4] = {0.0, 0.0, 1.0, 0.0};
        bad[k] = nan;
        info.task = 5;
        r = tshc_plan(bad, NULL, goal, &info);
        printf("%d %d ", r, info.task);
        bad[k] = k % 2 ? inf : -inf;
        printf("%d ", tshc_plan(bad, NULL, goal, &info));
    }
    printf("%g\n", goal[0]);
    w[1] = nan;
    printf("%d ", tshc_plan(sp, w, goal, &info));
    w[1] = -1.0;
    printf("%d ", tshc_plan(sp, w, goal, &info));
    w[1] = inf;
    printf("%d %g\n", tshc_plan(sp, w, goal, &info), goal[0]);
    r = tshc_plan(sp, NULL, goal, &info);
    printf("%d %d\n", r, info.task);
    /* step: a NaN state or goal between two steps changes nothing but its own output */
    tshc_reset(&m, z, r);
    tshc_reset(&m2, z, r);
    for (k = 0; k < 40; ++k) {
        double zk[4] = {0.01 * k, 0.002 * k, 0.01 * k, 0.05 * k}, zbad[4] = {0.01 * k, nan, 0.0, 0.0};
        double gbad[4] = {goal[0], goal[1], inf, goal[3]};
        if (tshc_step(&m, zk, goal, a) != TSHC_OK) return 3;
        if (k % 3 == 0) {
            double held[2];
            printf("%d ", tshc_step(&m2, zbad, goal, held));
            if (held[0] != (k ? b[0] : 0.0) || held[1] != (k ? b[1] : 0.0)) return 4; /* the last applied */
            printf("%d ", tshc_step(&m2, zk, gbad, held));
        }
        if (tshc_step(&m2, zk, goal, b) != TSHC_OK) return 5;
        if (a[0] != b[0] || a[1] != b[1]) return 6;
    }
    z[3] = nan; /* reset still resets (the speed channel's last value 0) and says so */
    r = tshc_reset(&m, z, 0);
    printf("\n%d %g ", r, m.u_prev[0]);
    r = tshc_step(&m, z, goal, a);
    printf("%d %g\n", r, a[0]);
    return 0;
}
"""


def test_non_finite_setpoints_states_and_weights_return_error_codes(tmp_path: Path) -> None:
    """tshc_plan with a NaN or infinite setpoint returns TSHC_ERR_NOT_FINITE (-2) instead of serving it by task 0,
    bad weights TSHC_ERR_WEIGHTS (-3); tshc_step with a NaN state or goal returns -2, writes the last applied
    controls and leaves the memory as it was (Controller.plan and act refuse the same with a ValueError)."""
    doc = read_controller(REFERENCE / "exp4.json")
    ctl = Controller.from_dict(doc)
    with pytest.raises(ValueError, match="setpoint"):
        ctl.plan([0.0, math.nan, 1.0, 0.0])
    header = export_c(doc)
    assert "#define TSHC_ERR_NOT_FINITE (-2)" in header and "#define TSHC_ERR_WEIGHTS (-3)" in header
    (tmp_path / "controller.h").write_text(header)
    (tmp_path / "main.c").write_text(STATUS_MAIN)
    exe = compile_main(tmp_path)
    run = subprocess.run([str(exe)], capture_output=True, text=True)
    assert run.returncode == 0, run.stdout
    lines = run.stdout.splitlines()
    assert lines[0] == "-2 -1 -2 " * 4 + "7"
    assert lines[1] == "-3 -3 -3 7"
    p = ctl.plan([0.0, 0.0, 1.0, 0.0])
    assert lines[2] == f"{int(p.mirror)} {p.task}"
    assert lines[3].split() == ["-2"] * 28
    assert lines[4] == "-2 0 -2 0"


def test_the_partition_dispatcher_returns_error_codes(tmp_path: Path) -> None:
    from tshc.online.partitions import PARTITION_FORMAT

    members = [read_controller(REFERENCE / f"{n}.json") for n in ("exp4", "exp3")]
    doc = {"format": PARTITION_FORMAT, "dispatch": {"rule": "nearest_reached_goal"}, "members": members}
    (tmp_path / "part.h").write_text(export_partition_c(doc, name_prefix="pc"))
    (tmp_path / "main.c").write_text(
        '#include <stdio.h>\n#include "part.h"\nint main(void) {\n'
        "    double sp[4] = {0.0, 0.0, 1.0, 0.0}, bad[4] = {0.0, 0.0, NAN, 0.0}, goal[4], a[2];\n"
        "    int mirror, member, r[7], k;\n    pc_memory mem;\n"
        "    member = pc_plan(sp, PC_HEADING_WEIGHT, goal, &mirror);\n"
        "    r[0] = pc_plan(bad, PC_HEADING_WEIGHT, goal, &mirror);\n"
        "    r[1] = pc_plan(sp, -1.0, goal, &mirror);\n"
        "    r[2] = pc_plan(sp, NAN, goal, &mirror);\n"
        "    r[3] = pc_reset(&mem, member, sp, mirror);\n"
        "    r[4] = pc_step(&mem, bad, goal, a);\n"
        "    r[5] = pc_reset(&mem, 9, sp, 0);\n"
        "    r[6] = pc_step(&mem, sp, goal, a);\n"
        '    printf("%d", member);\n'
        '    for (k = 0; k < 7; ++k) printf(" %d", r[k]);\n'
        "    return 0;\n}\n"
    )
    exe = compile_main(tmp_path)
    out = subprocess.run([str(exe)], capture_output=True, text=True, check=True).stdout.split()
    assert out[1:] == ["-2", "-3", "-3", "0", "-2", "-4", "-4"] and out[0] in ("0", "1")


# --------------------------------------------------------------------------------- float32: no double anywhere
FLOAT_FLAGS = [*CFLAGS, "-Wdouble-promotion"]
ARM_GCC = shutil.which("arm-none-eabi-gcc")
ARM_FLAGS = ["-std=c99", "-mcpu=cortex-m4", "-mthumb", "-mfpu=fpv4-sp-d16", "-mfloat-abi=hard", "-O2"]
# every function of a controller header, called from functions with external linkage (so the code is emitted)
UNIT = r"""
#include "controller.h"
int ctl_reset(tshc_memory *m, const tshc_real start[4], int mirror) { return tshc_reset(m, start, mirror); }
int ctl_step(tshc_memory *m, const tshc_real z[4], const tshc_real goal[4], tshc_real a[TSHC_N_OUT])
{
    return tshc_step(m, z, goal, a);
}
void ctl_act(const float s[TSHC_N_IN], float u[TSHC_N_OUT]) { tshc_act(s, u); }
#ifdef TSHC_N_GOAL_TUPLES
int ctl_plan(const tshc_real sp[4], tshc_real goal[4], tshc_plan_info *info) { return tshc_plan(sp, 0, goal, info); }
#endif
"""


def code_of(header: str) -> str:
    """The header without its comments."""
    return re.sub(r"/\*.*?\*/", "", header, flags=re.S)


@pytest.fixture(scope="module")
def float_docs(built, tmp_path_factory) -> dict[str, dict]:
    from tshc.problem.networks import RecurrentNet

    out = {n: read_controller(REFERENCE / f"{n}.json") for n in ("exp4", "exp3", "cartpole", "spatial")}
    for kind, layers in (("lstm", (5, 4, 3, 2)), ("gru", (5, 6, 2))):
        prob = Problem(tasks=heading_grid(psi_goal_deg=[30.0], t_max=20), network=RecurrentNet(kind, layers))
        out[kind] = make_doc(prob, 1.0, seed=3, backend="python")  # one 20-step task: no kernel to compile
    out["clash_car"], _ = user_plant_doc(
        CLASH_CAR, "clash_car_f", tmp_path_factory.mktemp("f32"), "steer", tasks=heading_grid(psi_goal_deg=[30.0])
    )
    return out


@pytest.mark.parametrize("name", ["exp4", "exp3", "cartpole", "spatial", "lstm", "gru", "clash_car", "partition"])
def test_a_float32_header_has_no_double(float_docs, name: str, tmp_path: Path) -> None:
    """--precision float32: gcc -std=c99 -Wall -Wextra -pedantic -Wdouble-promotion -Werror is clean, no double in
    the code, every floating literal float (f suffix), only the float functions of <math.h>; the same API."""
    from tshc.online.partitions import PARTITION_FORMAT

    if name == "partition":
        members = [float_docs["exp4"], float_docs["exp3"]]
        doc = {"format": PARTITION_FORMAT, "dispatch": {"rule": "nearest_reached_goal"}, "members": members}
        header = export_partition_c(doc, precision="float32")
    else:
        header = export_c(float_docs[name], precision="float32")
    code = code_of(header)
    assert not re.search(r"\bdouble\b", code)
    assert re.findall(r"(?<![\w.])(?:\d+\.\d*|\d+[eE][-+]?\d+)(?:[eE][-+]?\d+)?(?![\w.])", code) == []
    assert not re.search(r"\b(sin|cos|tanh|exp|sqrt|floor|fabs|remainder|hypot|pow)\(", code)
    assert len(re.findall(r"\d\.\d*(?:e[-+]?\d+)?f\b", code)) > 10
    assert "typedef float tshc_real;" in header or "typedef float tshc_m0_real;" in header
    (tmp_path / "controller.h").write_text(header)
    (tmp_path / "unit.c").write_text(UNIT if name != "partition" else '#include "controller.h"\n')
    res = subprocess.run(
        [GCC, *FLOAT_FLAGS, "-c", str(tmp_path / "unit.c"), "-o", str(tmp_path / "unit.o")],
        capture_output=True,
        text=True,
    )
    assert res.returncode == 0, res.stderr
    if name != "partition":
        assert "void tshc_act(const float s[TSHC_N_IN], float u[TSHC_N_OUT])" in header and "tshc_act_d" not in code
        assert re.search(r"TSHC_API int tshc_step\(tshc_memory \*m, const float z\[\d\], const float goal", code)


def float_loops(doc: dict, precision: str, tmp_path: Path) -> list[tuple[bool, int]]:
    """``(solved, steps)`` of every certified task of a bicycle controller, plain then mirrored, with the header of
    ``precision`` against the plant in double (data/export_c/closed_loop.c)."""
    d = tmp_path / precision
    d.mkdir()
    (d / "controller.h").write_text(export_c(doc, precision=precision))
    exe = d / "loop"
    flags = FLOAT_FLAGS if precision == "float32" else CFLAGS
    res = subprocess.run(
        [GCC, *flags, "-I", str(d), str(REFERENCE / "closed_loop.c"), "-o", str(exe), "-lm"],
        capture_output=True,
        text=True,
    )
    assert res.returncode == 0, res.stderr
    lines = []
    for t in doc["tasks"]:
        if t["result"]["solved"]:
            s, g, tol = t["start"], t["goal"], t["tolerance"]
            for flag, f in ((0, 1.0), (1, -1.0)):
                nums = (s[0], f * s[1], f * s[2], s[3], g[0], f * g[1], f * g[2], g[3])
                nums += (tol["distance"], tol["heading"], tol["speed"])
                ts, wb = doc["model"]["params"]["ts"], doc["model"]["params"]["wheelbase"]
                tail = f"{t['t_goal']} {t['t_max']} {flag} {float(wb).hex()} {float(ts).hex()}"
                lines.append("loop " + " ".join(float(v).hex() for v in nums) + " " + tail)
    out = subprocess.run([str(exe)], input="\n".join(lines) + "\n", capture_output=True, text=True, check=True)
    return [(r.split()[0] == "1", int(r.split()[1])) for r in out.stdout.splitlines()]


@pytest.mark.parametrize("name", ["exp4", "exp3"])
def test_the_float32_controller_solves_every_certified_task_on_the_double_plant(name: str, tmp_path: Path) -> None:
    """The Experiment 4 and the 19-task Experiment 3 controllers in float, closed-loop on the bicycle in double:
    every certified task, plain and mirrored, is still solved, within a few steps of the double header."""
    doc = read_controller(REFERENCE / f"{name}.json")
    f32, f64 = float_loops(doc, "float32", tmp_path), float_loops(doc, "float64", tmp_path)
    n = {"exp4": 2, "exp3": 38}[name]
    assert len(f32) == n and all(s for s, _ in f32) and all(s for s, _ in f64)
    certified_steps = [t["result"]["steps"] for t in doc["tasks"] if t["result"]["solved"] for _ in (0, 1)]
    print(f"{name}: steps float - double {[a[1] - b[1] for a, b in zip(f32, f64, strict=True)]}")
    assert max(abs(a[1] - b[1]) for a, b in zip(f32, f64, strict=True)) <= 10
    assert max(abs(a[1] - c) for a, c in zip(f64, certified_steps, strict=True)) <= 10


@pytest.mark.skipif(ARM_GCC is None, reason="arm-none-eabi-gcc not installed")
@pytest.mark.parametrize("name", ["exp3", "lstm", "cartpole"])
def test_the_float32_header_builds_for_a_cortex_m4f_without_soft_float(float_docs, name: str, tmp_path: Path) -> None:
    """arm-none-eabi-gcc -mcpu=cortex-m4 -mfpu=fpv4-sp-d16 -mfloat-abi=hard -O2: the float header compiles
    warning-free and calls no soft-float routine (__aeabi_d*, __aeabi_f*); the double header calls several."""
    nm, size = shutil.which("arm-none-eabi-nm"), shutil.which("arm-none-eabi-size")
    assert nm and size
    soft = {}
    for precision in ("float32", "float64"):
        d = tmp_path / precision
        d.mkdir()
        (d / "controller.h").write_text(export_c(float_docs[name], precision=precision))
        (d / "unit.c").write_text(UNIT)
        obj = d / "unit.o"
        flags = [*ARM_FLAGS, "-Wall", "-Wextra", "-Werror", *(["-Wdouble-promotion"] if precision == "float32" else [])]
        res = subprocess.run([ARM_GCC, *flags, "-c", str(d / "unit.c"), "-o", str(obj)], capture_output=True, text=True)
        assert res.returncode == 0, res.stderr
        syms = subprocess.run([nm, "-u", str(obj)], capture_output=True, text=True, check=True).stdout.split()
        soft[precision] = sorted(s for s in syms if s.startswith(("__aeabi_d", "__aeabi_f")))
        text = subprocess.run([size, str(obj)], capture_output=True, text=True, check=True).stdout.splitlines()[1]
        print(f"{name} {precision}: size text {text.split()[0]} bytes, soft-float calls {soft[precision]}")
    assert soft["float32"] == []
    assert "__aeabi_dmul" in soft["float64"] and "__aeabi_dadd" in soft["float64"]


def test_the_cli_writes_a_float32_header(tmp_path: Path) -> None:
    from click.testing import CliRunner

    from tshc.cli import cli

    src = REFERENCE / "exp4.json"
    out = tmp_path / "f.h"
    r = CliRunner().invoke(cli, ["export", str(src), "--precision", "float32", "--out", str(out)])
    assert r.exit_code == 0 and r.output == f"wrote {out}\n", r.output
    assert out.read_text() == export_c(read_controller(src), precision="float32")
    assert (
        "typedef float tshc_real;" in out.read_text()
        and "(tshc export --format c --precision float32)" in out.read_text()
    )
    with pytest.raises(ValueError, match=r"precision: 'float16' is not one of float64, float32"):
        export_c(read_controller(src), precision="float16")
