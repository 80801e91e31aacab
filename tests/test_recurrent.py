"""Recurrent controllers: LSTM with peepholes and GRU (paper Sect. III-A, semantics §5).

The cell equations against hand-written numpy of the published equations; the numba kernel bitwise against the
numpy oracle and against the plain-Python reference over random parameters and tasks; the state reset at every
task start (Alg. 1 step 11); the forget-gate bias initialisation at mean 1; the controller file round trip and
``verify``; ``tshc.online.Controller`` carrying the state; and the C export of an LSTM and a GRU controller against
Python on 10,000 random input sequences.
"""

from __future__ import annotations

import copy
import math
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest
from oracles.numpy_engine import evaluate_numpy

from tshc.engine import evaluate
from tshc.engine.numba_cpu import evaluate_numba
from tshc.export.c import export_c
from tshc.files.controller_file import controller_dict, problem_from_dict, read_controller, verify, write_controller
from tshc.online.controller import Controller
from tshc.plants.cartpole import CartPoleParams
from tshc.problem import Problem
from tshc.problem.constraints import VVC
from tshc.problem.features import Features
from tshc.problem.networks import FORGET_BIAS_MEAN, INIT_STD, MLP, RecurrentNet, make_network
from tshc.problem.tasks import DEG, Task, TaskSet, heading_grid
from tshc.search.algorithm import TSHCConfig, TSHCState
from tshc.search.algorithm import init as tshc_init

#: with -n 2 this file's tests run on one worker: they share its kernels (pytest-xdist --dist loadgroup)
pytestmark = pytest.mark.xdist_group("recurrent")

GCC = shutil.which("gcc")


def sig(x):
    return 1.0 / (1.0 + np.exp(-x))


def bits(a) -> np.ndarray:
    a = np.ascontiguousarray(a)
    return a.view(np.uint64) if a.dtype == np.float64 else a


def assert_bitwise(r1, r2) -> None:
    for name in ("solved", "steps", "path", "ret", "final_state"):
        a, b = getattr(r1, name), getattr(r2, name)
        assert a.shape == b.shape, name
        assert np.array_equal(bits(a), bits(b)), f"{name} differs bitwise"


# ------------------------------------------------------------------------------------ the published equations
def lstm_by_hand(x, c, h, Wi, Wf, Wg, Wo, Ui, Uf, Ug, Uo, bi, bf, bg, bo, pi, pf, po):
    """Gers, Schraudolph & Schmidhuber (2002), LSTM with peephole connections, one step."""
    i = sig(Wi @ x + Ui @ h + pi * c + bi)
    f = sig(Wf @ x + Uf @ h + pf * c + bf)
    c_new = f * c + i * np.tanh(Wg @ x + Ug @ h + bg)
    o = sig(Wo @ x + Uo @ h + po * c_new + bo)
    return c_new, o * np.tanh(c_new)


def gru_by_hand(x, h, Wr, Wz, Wn, Ur, Uz, Un, br, bz, bn):
    """Cho et al. (2014), gated recurrent unit, one step: h' = z h + (1 - z) tanh(W x + U (r h))."""
    r = sig(Wr @ x + Ur @ h + br)
    z = sig(Wz @ x + Uz @ h + bz)
    return z * h + (1.0 - z) * np.tanh(Wn @ x + Un @ (r * h) + bn)


def test_lstm_step_matches_published_equations() -> None:
    rng = np.random.default_rng(0)
    n_in, H, n_out = 5, 3, 2
    net = RecurrentNet("lstm", (n_in, H, n_out))
    # theta from named pieces, in the documented layout: W [4H, in], U [4H, H], b [4H], p [3H], W_out, b_out
    Wg = {g: rng.normal(0, 1, (H, n_in)) for g in "ifgo"}
    Ug = {g: rng.normal(0, 1, (H, H)) for g in "ifgo"}
    bg = {g: rng.normal(0, 1, H) for g in "ifgo"}
    pg = {g: rng.normal(0, 1, H) for g in "ifo"}
    Wout, bout = rng.normal(0, 1, (n_out, H)), rng.normal(0, 1, n_out)
    theta = np.concatenate(
        [np.concatenate([Wg[g] for g in "ifgo"]).ravel(), np.concatenate([Ug[g] for g in "ifgo"]).ravel()]
        + [bg[g] for g in "ifgo"]
        + [pg[g] for g in "ifo"]
        + [Wout.ravel(), bout]
    )
    assert theta.size == net.n_params == 4 * H * (n_in + H) + 4 * H + 3 * H + n_out * H + n_out
    state = net.initial_state()
    c, h = np.zeros(H), np.zeros(H)
    for _ in range(6):
        x = rng.normal(0, 2, n_in)
        u, state = net.step(theta, x, state)
        c, h = lstm_by_hand(x, c, h, *[Wg[g] for g in "ifgo"], *[Ug[g] for g in "ifgo"],
                            *[bg[g] for g in "ifgo"], *[pg[g] for g in "ifo"])  # fmt: skip
        np.testing.assert_allclose(state[0][0], c, rtol=0, atol=1e-14)
        np.testing.assert_allclose(state[0][1], h, rtol=0, atol=1e-14)
        np.testing.assert_allclose(u, np.tanh(Wout @ h + bout), rtol=0, atol=1e-14)
    assert np.abs(h).max() > 0.05  # the check was not on a dead cell


def test_gru_step_matches_published_equations() -> None:
    rng = np.random.default_rng(1)
    n_in, H, n_out = 5, 4, 2
    net = RecurrentNet("gru", (n_in, H, n_out))
    W = {g: rng.normal(0, 1, (H, n_in)) for g in "rzn"}
    U = {g: rng.normal(0, 1, (H, H)) for g in "rzn"}
    b = {g: rng.normal(0, 1, H) for g in "rzn"}
    Wout, bout = rng.normal(0, 1, (n_out, H)), rng.normal(0, 1, n_out)
    theta = np.concatenate(
        [np.concatenate([W[g] for g in "rzn"]).ravel(), np.concatenate([U[g] for g in "rzn"]).ravel()]
        + [b[g] for g in "rzn"]
        + [Wout.ravel(), bout]
    )
    assert theta.size == net.n_params
    state, h = net.initial_state(), np.zeros(H)
    for _ in range(6):
        x = rng.normal(0, 2, n_in)
        u, state = net.step(theta, x, state)
        h = gru_by_hand(x, h, *[W[g] for g in "rzn"], *[U[g] for g in "rzn"], *[b[g] for g in "rzn"])
        np.testing.assert_allclose(state[0][0], h, rtol=0, atol=1e-14)
        np.testing.assert_allclose(u, np.tanh(Wout @ h + bout), rtol=0, atol=1e-14)
    assert np.abs(h).max() > 0.05


def test_theta_layout_round_trip_and_names() -> None:
    for kind in ("lstm", "gru"):
        net = RecurrentNet(kind, (5, 4, 3, 2))
        theta = np.arange(net.n_params, dtype=np.float64)
        assert np.array_equal(net.flatten(net.unflatten(theta)), theta)
        assert list(net.named_params(theta)) == net.param_names()
        # contiguous, in order: every parameter appears exactly once
        flat = np.concatenate([np.ravel(v) for v in net.named_params(theta).values()])
        assert np.array_equal(flat, theta)


@pytest.mark.parametrize(
    ("kind", "layers", "pattern"),
    [
        ("lstm", (5, 2), r"network\.layers: .*>= 3 sizes"),
        ("gru", (5, 0, 2), r"network\.layers: .*>= 1"),
        ("rnn", (5, 4, 2), r"network\.kind: 'rnn' is not one of mlp, lstm, gru"),
    ],
)
def test_bad_network_named(kind: str, layers, pattern: str) -> None:
    with pytest.raises(ValueError, match=pattern):
        make_network(kind, layers)


# ---------------------------------------------------------------------------------------- initialisation
def test_forget_gate_bias_initialisation_has_mean_one() -> None:
    """Paper Sect. III-A: N(0, 0.001^2) everywhere, forget-gate biases N(1, 0.001^2); in RecurrentNet.init and in
    Algorithm 1's step 4 (TSHCState with the network's init_mean)."""
    net = RecurrentNet("lstm", (5, 50, 40, 2))
    offs = net.offsets()
    f_idx = np.concatenate([np.arange(d["b"] + d["H"], d["b"] + 2 * d["H"]) for d in offs[:-1]])
    rest = np.setdiff1d(np.arange(net.n_params), f_idx)
    assert f_idx.size == 90
    rng = np.random.default_rng(12345)
    draws = np.stack([net.init(rng) for _ in range(200)])  # 18,000 forget-gate biases
    se_f = INIT_STD / math.sqrt(draws[:, f_idx].size)
    assert abs(draws[:, f_idx].mean() - FORGET_BIAS_MEAN) < 5 * se_f
    assert abs(draws[:, f_idx].std() - INIT_STD) < 0.05 * INIT_STD
    assert abs(draws[:, rest].mean()) < 5 * INIT_STD / math.sqrt(draws[:, rest].size)
    assert abs(draws[:, rest].std() - INIT_STD) < 0.05 * INIT_STD
    # Algorithm 1 step 4 with the network's mean; a GRU and an MLP have none (every mean 0)
    thetas = []
    for seed in range(100):
        st = tshc_init(TSHCConfig(n=2), net.n_params, 3, seed, net.init_mean())
        thetas.append(st.theta)
    thetas = np.array(thetas)
    assert abs(thetas[:, f_idx].mean() - 1.0) < 5 * INIT_STD / math.sqrt(thetas[:, f_idx].size)
    assert abs(thetas[:, rest].mean()) < 5 * INIT_STD / math.sqrt(thetas[:, rest].size)
    assert RecurrentNet("gru", (5, 4, 2)).init_mean() is None and MLP((5, 8, 2)).init_mean() is None
    # the mean survives a checkpoint: a later restart of the restored state draws around it too
    st = TSHCState(TSHCConfig(n=2, n_restarts=2, n_iter=1), net.n_params, 3, 7, net.init_mean())
    back = TSHCState.from_state_dict(st.state_dict())
    assert np.array_equal(back.init_mean, net.init_mean())
    with pytest.raises(ValueError, match="init_mean: needs"):
        TSHCState(TSHCConfig(n=2), net.n_params, 3, 0, np.zeros(3))


# ----------------------------------------------------------------------------------- engine agreement
def random_tasks(rng: np.random.Generator, n: int, t_max: int) -> list[Task]:
    """Goals near the start, loose tolerances, a workspace on every other task: rollouts end at a goal, in a crash
    and at t_max."""
    out = []
    for i in range(n):
        start = (rng.uniform(-1, 1), rng.uniform(-1, 1), rng.uniform(-math.pi, math.pi), rng.uniform(-2.0, 8.0))
        goal = (start[0] + rng.uniform(-1, 1), start[1] + rng.uniform(-1, 1), start[2] + rng.uniform(-1, 1), 0.0)
        tol = {"distance": 0.6, "heading": 40 * DEG, "speed": 3.0}
        ws = (-2.5, 2.5, -2.5, 2.5) if i % 2 else None
        out.append(Task(start=start, goal=goal, tolerance=tol, t_max=t_max, t_goal=1 + (i % 3 == 0), workspace=ws))
    return out


@pytest.fixture(scope="module")
def tasks() -> TaskSet:
    return TaskSet(list(heading_grid(step_deg=30.0, t_max=150)) + random_tasks(np.random.default_rng(3), 14, 150))


def random_thetas(net, seed: int, n: int = 24) -> np.ndarray:
    rng = np.random.default_rng(seed)
    sig_ = np.resize([0.3, 1.0, 3.0], n)
    th = rng.normal(0.0, 1.0, (n, net.n_params)) * sig_[:, None]
    mean = net.init_mean()
    return th if mean is None else th + mean


#: one LSTM and one GRU kernel in the default run (the reward is a run-time choice of recurrent kernels); the
#: LSTM on goal_delta_steer is a third kernel, in the slow set
CASES = [
    pytest.param("lstm", (5, 6, 2), "sparse", "goal_delta_steer", "constant_margin", marks=pytest.mark.slow),
    ("lstm", (4, 6, 2), "sparse", "goal_delta", "constant_margin"),
    ("lstm", (4, 5, 3, 2), "rich", "goal_delta", "spatial"),
    ("gru", (5, 6, 2), "rich", "goal_delta_steer", "none"),
    ("gru", (5, 4, 3, 2), "sparse", "goal_delta_steer", "spatial"),
]


@pytest.mark.parametrize(("kind", "layers", "reward", "feat", "vvc"), CASES)
def test_kernel_equals_numpy_and_reference(tasks, kind: str, layers, reward: str, feat: str, vvc: str) -> None:
    """numba == numpy bit for bit; both agree with the plain-Python reference of the published equations (libm
    sigmoid) to semantics §9's 1e-9 with solved and steps exact."""
    net = RecurrentNet(kind, layers)
    prob = Problem(tasks=tasks, network=net, features=Features(feat), vvc=VVC(vvc, radius=2.0), reward=reward)
    thetas = random_thetas(net, 10 + len(layers))
    ref = evaluate_numpy(prob, thetas)
    assert ref.solved.any() and np.isinf(ref.ret).any() and (ref.steps == tasks.t_max).any()
    assert_bitwise(evaluate_numba(prob, thetas), ref)
    # the reference uses libm (sigmoid as 1/(1+exp(-x))): single roundings, which chaotic closed loops amplify at
    # sd 3 (measured 1e-7 over 150 steps); semantics §9's 1e-9 is held for the candidates with sd 0.3 and 1
    sel = np.array([0, 1, 3, 4, 6, 7])
    py = evaluate(prob, thetas[sel], "python")
    assert np.array_equal(py.solved, ref.solved[sel]) and np.array_equal(py.steps, ref.steps[sel])
    for name in ("path", "ret", "final_state"):
        a, e = getattr(ref, name)[sel], getattr(py, name)
        fin = np.isfinite(e)
        assert np.array_equal(np.isfinite(a), fin), name
        assert np.all(np.abs(a[fin] - e[fin]) <= 1e-9 * np.maximum(1.0, np.abs(e[fin]))), name


def test_state_is_reset_at_every_task_start(tasks) -> None:
    """Alg. 1 step 11: a rollout's result does not depend on what its lane ran before (lane refill reloads lanes
    mid-run), so each candidate on each task alone equals the batch; and the Python reference agrees."""
    net, feat = RecurrentNet("lstm", (4, 4, 2)), Features("goal_delta")  # the LSTM kernel of the default run
    prob = Problem(tasks=tasks, network=net, features=feat)
    thetas = random_thetas(net, 5, n=12)
    batch = evaluate_numba(prob, thetas, block=8)  # 8 lanes per work item: lanes are reused many times
    for c in (0, 4, 11):
        for k in (0, 3, len(tasks) - 1):
            one = Problem(tasks=[tasks[k]], network=net, features=feat)
            alone = evaluate_numba(one, thetas[c : c + 1])
            assert alone.steps[0, 0] == batch.steps[c, k]
            assert bits(alone.final_state[0, 0]).tolist() == bits(batch.final_state[c, k]).tolist()


def test_cartpole_recurrent_numpy_matches_reference() -> None:
    tasks = [
        Task(start=(0.0, 0.0, th, 0.0), goal=(0.0,) * 4, tolerance={"angle": 12 * DEG}, t_max=120, t_goal=5)
        for th in (math.pi, 0.1, -0.05)
    ]
    for kind, reward in (("lstm", "rich"), ("gru", "sparse")):
        net = RecurrentNet(kind, (5, 4, 1))
        prob = Problem(
            tasks=tasks,
            network=net,
            features=Features("cartpole_sincos"),
            model=CartPoleParams(),
            model_name="cartpole",
            reward=reward,
        )
        thetas = random_thetas(net, 2, n=6) * 3.0
        ref, py = evaluate_numpy(prob, thetas), evaluate(prob, thetas, "python")
        assert np.array_equal(ref.steps, py.steps) and np.array_equal(ref.solved, py.solved)
        np.testing.assert_allclose(ref.final_state, py.final_state, rtol=1e-9, atol=1e-9)
        np.testing.assert_allclose(ref.ret, py.ret, rtol=1e-9, atol=1e-9)


@pytest.mark.slow
def test_cartpole_recurrent_kernel_equals_numpy() -> None:
    tasks = [
        Task(start=(0.0, 0.0, th, 0.0), goal=(0.0,) * 4, tolerance={"angle": 12 * DEG}, t_max=200, t_goal=5)
        for th in (math.pi, 0.1, -0.05)
    ]
    net = RecurrentNet("lstm", (5, 4, 1))
    for reward in ("sparse", "rich"):
        prob = Problem(
            tasks=tasks,
            network=net,
            features=Features("cartpole_sincos"),
            model=CartPoleParams(),
            model_name="cartpole",
            reward=reward,
        )
        thetas = random_thetas(net, 4, n=10) * 3.0
        assert_bitwise(evaluate_numba(prob, thetas), evaluate_numpy(prob, thetas))


# ------------------------------------------------------------------------- controller file, verify, deploy
@pytest.fixture(scope="module")
def recurrent_docs() -> dict:
    out = {}
    for kind, layers, feat in (("lstm", (4, 6, 2), "goal_delta"), ("gru", (5, 5, 4, 2), "goal_delta_steer")):
        net = RecurrentNet(kind, layers)
        tasks = heading_grid(psi_goal_deg=[20.0, 90.0, 175.0], t_max=200)
        prob = Problem(tasks=tasks, network=net, features=Features(feat))
        theta = random_thetas(net, 21, n=1)[0] * 3.0
        out[kind] = (prob, theta, controller_dict(prob, theta, results=evaluate(prob, theta[None], "python")))
    return out


@pytest.mark.parametrize("kind", ["lstm", "gru"])
def test_controller_file_round_trip_and_verify(recurrent_docs, tmp_path: Path, kind: str) -> None:
    prob, theta, doc = recurrent_docs[kind]
    path = write_controller(tmp_path / "controller.json", doc)
    back = read_controller(path)
    assert back["network"]["kind"] == kind and back["network"]["gates"] == (
        ["i", "f", "g", "o"] if kind == "lstm" else ["r", "z", "n"]
    )
    p2, th2 = problem_from_dict(back)
    assert p2.network == prob.network and bits(th2).tolist() == bits(theta).tolist()
    assert verify(back) == [] and verify(back, backend="python") == []
    # one changed weight (through theta and params alike) breaks the certificate
    bad = copy.deepcopy(back)
    bad["network"]["theta"][3] += 0.5
    del bad["network"]["params"]
    assert any("re-simulation" in s for s in verify(bad))
    # params must agree with theta; the gate order must be the documented one
    bad = copy.deepcopy(back)
    bad["network"]["params"]["U0"][0][0] += 1.0
    with pytest.raises(ValueError, match=r"network\.params\.U0: disagrees with network\.theta"):
        problem_from_dict(bad)
    bad = copy.deepcopy(back)
    bad["network"]["gates"] = list(reversed(bad["network"]["gates"]))
    with pytest.raises(ValueError, match=r"network\.gates: .* must be"):
        problem_from_dict(bad)


@pytest.mark.parametrize("kind", ["lstm", "gru"])
def test_deploy_controller_carries_and_resets_the_state(recurrent_docs, kind: str) -> None:
    prob, theta, doc = recurrent_docs[kind]
    ctl = Controller.from_dict(doc)
    res = evaluate(prob, theta[None], "numba")
    for k in range(prob.n_tasks):
        sim = ctl.simulate(k)  # reset() then act() per step: the state is carried between calls
        assert sim["steps"] == res.steps[0, k] and sim["solved"] == res.solved[0, k]
        np.testing.assert_allclose(sim["final_state"], res.final_state[0, k], rtol=1e-9, atol=1e-9)
    # reset() zeroes the state: the same start and inputs give the same controls again
    z, goal = prob.tasks[0].start, prob.tasks[0].goal
    ctl.reset(z)
    a1 = [ctl.act(z, goal) for _ in range(5)]
    ctl.reset(z)
    a2 = [ctl.act(z, goal) for _ in range(5)]
    assert np.array_equal(np.array(a1), np.array(a2))
    assert not np.array_equal(a1[0], a1[4])  # the state changed the output although the input did not


# -------------------------------------------------------------------------------------------- C export
SEQ_HARNESS = r"""
#include <stdio.h>
#include <stdlib.h>
#include "controller.h"

int main(int argc, char **argv)
{
    FILE *fi = fopen(argv[1], "rb"), *fo = fopen(argv[2], "wb");
    long long n, L, k, t;
    (void)argc;
    if (!fi || !fo || fread(&n, sizeof n, 1, fi) != 1 || fread(&L, sizeof L, 1, fi) != 1) return 2;
    for (k = 0; k < n; ++k) {
        tshc_net_reset(); /* every sequence starts from the zero state (Alg. 1 step 11) */
        for (t = 0; t < L; ++t) {
            float s[TSHC_N_IN], u[TSHC_N_OUT];
            if (fread(s, sizeof(float), TSHC_N_IN, fi) != TSHC_N_IN) return 3;
            tshc_act(s, u);
            fwrite(u, sizeof(float), TSHC_N_OUT, fo);
        }
    }
    fclose(fo);
    fclose(fi);
    return 0;
}
"""


@pytest.mark.skipif(GCC is None, reason="gcc not installed")
@pytest.mark.parametrize(("kind", "layers", "sd"), [("lstm", (5, 8, 2), 1.0), ("lstm", (5, 6, 4, 2), 3.0),
                                                    ("gru", (5, 8, 2), 1.0)])  # fmt: skip
def test_c_export_matches_python_on_random_sequences(tmp_path: Path, kind: str, layers, sd: float) -> None:
    """10,000 random input sequences of 12 steps, state reset before each: max |C - Python| < 1e-5."""
    net = RecurrentNet(kind, layers)
    prob = Problem(tasks=heading_grid(psi_goal_deg=[45.0], t_max=50), network=net)
    theta = random_thetas(net, 31, n=1)[0] * sd
    doc = controller_dict(prob, theta, results=evaluate(prob, theta[None], "python"))
    (tmp_path / "controller.h").write_text(export_c(doc))
    (tmp_path / "harness.c").write_text(SEQ_HARNESS)
    exe = tmp_path / "harness"
    flags = ["-std=c99", "-O2", "-Wall", "-Wextra", "-pedantic", "-Werror"]
    res = subprocess.run([GCC, *flags, "-o", str(exe), str(tmp_path / "harness.c"), "-lm"], capture_output=True)
    assert res.returncode == 0, res.stderr.decode()
    n, L = 10_000, 12
    S = np.random.default_rng(7).normal(0.0, 1.5, (n, L, net.n_in)).astype(np.float32)
    (tmp_path / "in.bin").write_bytes(np.int64(n).tobytes() + np.int64(L).tobytes() + S.tobytes())
    res = subprocess.run([str(exe), str(tmp_path / "in.bin"), str(tmp_path / "out.bin")], capture_output=True)
    assert res.returncode == 0, res.stderr.decode()
    U_c = np.fromfile(tmp_path / "out.bin", dtype=np.float32).reshape(n, L, net.n_out)
    state, U_py = net.initial_state_batch(n), []
    for t in range(L):
        u, state = net.step(theta, S[:, t].astype(np.float64), state)
        U_py.append(u)
    U_py = np.stack(U_py, axis=1)
    assert np.abs(U_c - U_py).max() < 1e-5
    assert np.abs(U_py[:, -1] - U_py[:, 0]).max() > 0.1  # the sequences exercise the state


@pytest.mark.skipif(GCC is None, reason="gcc not installed")
def test_c_export_step_matches_controller(recurrent_docs, tmp_path: Path) -> None:
    """``tshc_step`` (features, recurrent network, windows, scaling; state in tshc_memory, zeroed by tshc_reset)
    along the closed-loop trajectory of ``Controller.simulate``, to 1e-9."""
    prob, theta, doc = recurrent_docs["lstm"]
    (tmp_path / "controller.h").write_text(export_c(doc))
    src = r"""
#include <stdio.h>
#include "controller.h"
int main(int argc, char **argv)
{
    FILE *fi = fopen(argv[1], "rb"), *fo = fopen(argv[2], "wb");
    long long n, k;
    double start[4];
    tshc_memory m;
    (void)argc;
    if (!fi || !fo || fread(&n, sizeof n, 1, fi) != 1 || fread(start, sizeof(double), 4, fi) != 4) return 2;
    tshc_reset(&m, start, 0);
    for (k = 0; k < n; ++k) {
        double zg[8], a[2];
        if (fread(zg, sizeof(double), 8, fi) != 8) return 3;
        tshc_step(&m, zg, zg + 4, a);
        fwrite(a, sizeof(double), 2, fo);
    }
    fclose(fo);
    fclose(fi);
    return 0;
}
"""
    (tmp_path / "h.c").write_text(src)
    exe = tmp_path / "h"
    res = subprocess.run([GCC, "-std=c99", "-O2", "-Wall", "-Werror", "-o", str(exe), str(tmp_path / "h.c"), "-lm"])
    assert res.returncode == 0
    ctl = Controller.from_dict(doc)
    for k in range(prob.n_tasks):
        sim = ctl.simulate(k)
        states = sim["states"][:-1]
        goals = np.tile(prob.tasks[k].goal, (len(states), 1))
        payload = np.int64(len(states)).tobytes() + np.array(prob.tasks[k].start).tobytes()
        payload += np.ascontiguousarray(np.hstack([states, goals])).tobytes()
        (tmp_path / "in.bin").write_bytes(payload)
        assert subprocess.run([str(exe), str(tmp_path / "in.bin"), str(tmp_path / "out.bin")]).returncode == 0
        a = np.fromfile(tmp_path / "out.bin", dtype=np.float64).reshape(-1, 2)
        np.testing.assert_allclose(a, sim["controls"], rtol=1e-9, atol=1e-12)


@pytest.mark.slow
@pytest.mark.parametrize("kind", ["lstm", "gru"])
def test_float32_and_libm_recurrent_kernels(tasks, kind: str) -> None:
    """The float32 search kernel equals the float32 numpy twin bit for bit; the libm kernel (fast=False) agrees
    with the Python reference to 1e-9 for small weights."""
    net = RecurrentNet(kind, (5, 4, 2))
    prob = Problem(tasks=tasks, network=net, reward="rich")
    thetas = random_thetas(net, 40, n=9)
    assert_bitwise(evaluate_numba(prob, thetas, precision="float32"), evaluate_numpy(prob, thetas, "float32"))
    sel = np.array([0, 1, 3, 4, 6, 7])
    libm, py = evaluate_numba(prob, thetas[sel], fast=False), evaluate(prob, thetas[sel], "python")
    assert np.array_equal(libm.steps, py.steps)
    np.testing.assert_allclose(libm.final_state, py.final_state, rtol=1e-9, atol=1e-9)


@pytest.mark.skipif(GCC is None, reason="gcc not installed")
def test_c_export_cartpole_gru_compiles_and_steps(tmp_path: Path) -> None:
    """The cart-pole step of a GRU controller: the header compiles warning-free and tshc_step's force equals the
    Python controller's (features, GRU step, semantics §7 force scaling) over a random state sequence."""
    net = RecurrentNet("gru", (5, 3, 1))
    tasks = [Task(start=(0.0, 0.0, math.pi, 0.0), goal=(0.0,) * 4, tolerance={"angle": 12 * DEG}, t_max=50)]
    prob = Problem(
        tasks=tasks, network=net, features=Features("cartpole_sincos"), model=CartPoleParams(), model_name="cartpole"
    )
    theta = random_thetas(net, 8, n=1)[0] * 2.0
    doc = controller_dict(prob, theta, results=evaluate(prob, theta[None], "python"))
    (tmp_path / "controller.h").write_text(export_c(doc))
    src = r"""
#include <stdio.h>
#include "controller.h"
int main(int argc, char **argv)
{
    FILE *fi = fopen(argv[1], "rb"), *fo = fopen(argv[2], "wb");
    long long n, k;
    double z[4], a[1];
    tshc_memory m;
    (void)argc;
    if (!fi || !fo || fread(&n, sizeof n, 1, fi) != 1) return 2;
    tshc_reset(&m, z, 0);
    for (k = 0; k < n; ++k) {
        if (fread(z, sizeof(double), 4, fi) != 4) return 3;
        tshc_step(&m, z, NULL, a);
        fwrite(a, sizeof(double), 1, fo);
    }
    fclose(fo);
    fclose(fi);
    return 0;
}
"""
    (tmp_path / "h.c").write_text(src)
    exe = tmp_path / "h"
    flags = ["-std=c99", "-O2", "-Wall", "-Wextra", "-pedantic", "-Werror"]
    res = subprocess.run([GCC, *flags, "-o", str(exe), str(tmp_path / "h.c"), "-lm"], capture_output=True)
    assert res.returncode == 0, res.stderr.decode()
    Z = np.random.default_rng(9).normal(0.0, 1.0, (200, 4))
    (tmp_path / "in.bin").write_bytes(np.int64(len(Z)).tobytes() + Z.tobytes())
    assert subprocess.run([str(exe), str(tmp_path / "in.bin"), str(tmp_path / "out.bin")]).returncode == 0
    got = np.fromfile(tmp_path / "out.bin", dtype=np.float64)
    state, want = net.initial_state(), []
    m = prob.model
    for z in Z:
        u, state = net.step(theta, prob.feature_vector(z, (0.0,) * 4), state)
        want.append(m.force_min + (min(max(u[0], -1.0), 1.0) + 1.0) * 0.5 * (m.force_max - m.force_min))
    np.testing.assert_allclose(got, want, rtol=1e-9, atol=1e-9)
