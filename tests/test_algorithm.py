"""Algorithm 1 (tshc.search.algorithm) and its loop (tshc.search.runner), mostly on hand-made evaluation matrices."""

from __future__ import annotations

import json
import math
from types import SimpleNamespace

import numpy as np
import pytest

from tshc.engine import EvalResult
from tshc.search.algorithm import IterationRecord, SigmaRule, TSHCConfig, TSHCState, init
from tshc.search.runner import TSHCResult, run_tshc

NAN, INF = math.nan, math.inf


def totals(n_solved, P, J, n_tasks: int) -> EvalResult:
    """An EvalResult whose per-candidate sums are N_i = n_solved, P_i = P, J_i = J (in task 0's column)."""
    n = len(n_solved)
    solved = np.zeros((n, n_tasks), dtype=bool)
    for i, k in enumerate(n_solved):
        solved[i, :k] = True
    path = np.zeros((n, n_tasks))
    ret = np.zeros((n, n_tasks))
    path[:, 0] = P
    ret[:, 0] = J
    return EvalResult(
        solved=solved,
        steps=np.ones((n, n_tasks), dtype=np.int64),
        path=path,
        ret=ret,
        final_state=np.zeros((n, n_tasks, 4)),
    )


def cfg(n=4, n_iter=10, n_restarts=1, sigma=None, early_break=False, init_std=0.001) -> TSHCConfig:
    return TSHCConfig(
        n_restarts=n_restarts,
        n_iter=n_iter,
        n=n,
        sigma=sigma or SigmaRule("constant", value=1.0),
        early_break=early_break,
        init_std=init_std,
    )


def step(st: TSHCState, n_solved, P, J) -> tuple[np.ndarray, IterationRecord]:
    th = st.ask()
    return th, st.tell(totals(n_solved, P, J, st.n_tasks))


# ---- selection (steps 24-32) ------------------------------------------------------------------------------


def test_full_branch_picks_best_path_among_full_solvers():
    st = init(cfg(), n_params=3, n_tasks=2, seed=0)
    # candidate 1 is partial with the best P and J; among full solvers 2 and 3 tie on P -> lowest index 2
    th, rec = step(st, [2, 1, 2, 2], [-5.0, -1.0, -3.0, -3.0], [-10.0, -1.0, -20.0, -5.0])
    assert rec.i_star == 2 and rec.n_tasks_star == 2 and rec.improved_best
    assert (rec.best_path, rec.best_ret) == (-3.0, -20.0)
    np.testing.assert_array_equal(st.theta_star, th[2])
    np.testing.assert_array_equal(st.theta, th[2])
    assert (st.n_star, st.p_star, st.j_star) == (2, -3.0, -20.0)


def test_partial_branch_picks_best_return_ties_lowest_index():
    st = init(cfg(n=3), n_params=3, n_tasks=2, seed=0)
    th, rec = step(st, [1, 0, 1], [-1.0, -9.0, -9.0], [-7.0, -3.0, -3.0])
    assert rec.i_star == 1 and rec.n_tasks_star == 0 and rec.improved_best
    np.testing.assert_array_equal(st.theta_star, th[1])
    assert (st.n_star, st.p_star, st.j_star) == (0, -9.0, -3.0)


def test_best_kept_no_elitism_and_full_beats_partial_whatever_its_path():
    st = init(cfg(n=2), n_params=3, n_tasks=2, seed=1)
    assert st.theta_star is None and st.j_star == -INF and st.p_star == -INF  # step 2, J* = -inf (semantics §6)
    th1, r1 = step(st, [1, 0], [-2.0, -1.0], [-3.0, -4.0])  # partial: i* = 0, stored
    assert r1.i_star == 0 and r1.improved_best
    th2, r2 = step(st, [0, 1], [-1.0, -1.0], [-9.0, -5.0])  # partial, worse J: i* = 1, not stored
    assert r2.i_star == 1 and not r2.improved_best
    np.testing.assert_array_equal(st.theta_star, th1[0])
    np.testing.assert_array_equal(st.theta, th2[1])  # theta <- theta_{i*} although worse (step 38)
    assert (st.n_star, st.p_star, st.j_star) == (1, -2.0, -3.0)
    # first full solution: stored although its P (-10) is worse than the partial best's P* (-2)
    th3, r3 = step(st, [2, 1], [-10.0, -1.0], [-50.0, -1.0])
    assert r3.i_star == 0 and r3.improved_best
    assert (st.n_star, st.p_star, st.j_star) == (2, -10.0, -50.0) and st.full_found
    np.testing.assert_array_equal(st.theta_star, th3[0])
    th4, r4 = step(st, [2, 2], [-12.0, -13.0], [-1.0, -1.0])  # full but longer: not stored
    assert r4.i_star == 0 and not r4.improved_best and st.p_star == -10.0
    np.testing.assert_array_equal(st.theta, th4[0])
    th5, r5 = step(st, [1, 1], [-0.5, -0.5], [-0.5, -0.1])  # partial with a better J: a full one exists
    assert r5.i_star == 1 and not r5.improved_best and r5.n_tasks_star == 1
    th6, r6 = step(st, [0, 2], [-1.0, -8.0], [-1.0, -60.0])  # shorter full solution: stored
    assert r6.i_star == 1 and r6.improved_best
    assert (st.n_star, st.p_star, st.j_star) == (2, -8.0, -60.0)
    np.testing.assert_array_equal(st.theta_star, th6[1])
    assert st.best[1:] == (2, -8.0, -60.0)


def test_nan_counts_as_minus_infinity():
    st = init(cfg(n=3), n_params=2, n_tasks=1, seed=0)
    _, r = step(st, [0, 0, 0], [0.0, 0.0, 0.0], [NAN, NAN, NAN])  # all J NaN -> i* = 0, nothing stored
    assert r.i_star == 0 and not r.improved_best and st.theta_star is None and r.best_ret == -INF
    _, r = step(st, [0, 0, 0], [0.0, 0.0, 0.0], [NAN, -4.0, -INF])
    assert r.i_star == 1 and r.improved_best and st.j_star == -4.0
    _, r = step(st, [1, 1, 0], [NAN, -5.0, -1.0], [-1.0, -2.0, -1.0])
    assert r.i_star == 1 and r.improved_best and st.p_star == -5.0
    _, r = step(st, [1, 1, 0], [NAN, NAN, 0.0], [-1.0, -1.0, 0.0])  # full solvers with NaN P: never stored
    assert r.i_star == 0 and not r.improved_best and r.best_path == -INF and st.p_star == -5.0


# ---- sigma rules ------------------------------------------------------------------------------------------


def test_adaptive_sigma_steps_clipping_and_reset_at_restart():
    rule = SigmaRule("adaptive", beta=2.0, sigma_min=1.5, sigma_max=8.0)
    st = init(cfg(n=2, n_iter=10, n_restarts=2, sigma=rule), n_params=2, n_tasks=3, seed=0)
    seq = [1, 2, 2, 1, 0, 0, 1, 2, 3]  # N_{i*} per iteration
    used = []
    for k in seq:
        _, r = step(st, [k, 0], [-1.0, -1.0], [-1.0, -2.0])
        used.append(r.sigma)
    # 8 -(>)-> 4 -(>)-> 2 -(=)-> 2 -(<)-> 4 -(<)-> 8 -(=)-> 8 -(>)-> 4 -(>)-> 2 -(>)-> max(1, 1.5)
    assert used == [8.0, 4.0, 2.0, 2.0, 4.0, 8.0, 8.0, 4.0, 2.0]
    assert st.sigma == 1.5 and st.n_old == 3
    _, r = step(st, [3, 0], [-1.0, -1.0], [-1.0, -2.0])
    assert r.sigma == 1.5 and st.restart == 1 and st.iteration == 0 and st.n_old == 0
    _, r = step(st, [0, 0], [-1.0, -1.0], [-1.0, -2.0])
    assert r.restart == 1 and r.iteration == 0 and r.sigma == 8.0  # step 4: sigma <- sigma_max
    _, r = step(st, [0, 0], [-1.0, -1.0], [-1.0, -2.0])
    assert r.sigma == 8.0  # 0 vs N_old = 0: unchanged; a regress from 8 would be capped at 8


def test_adaptive_sigma_increase_is_capped():
    rule = SigmaRule("adaptive", beta=3.0, sigma_min=1.0, sigma_max=10.0)
    st = init(cfg(n=1, sigma=rule), n_params=2, n_tasks=2, seed=0)
    used = [step(st, [k], [-1.0], [-1.0])[1].sigma for k in (1, 0, 0)]
    assert used == [10.0, 10.0 / 3.0, 10.0] and st.sigma == 10.0


def test_constant_sigma_stays():
    st = init(cfg(n=2, n_iter=3, n_restarts=2, sigma=SigmaRule("constant", value=7.5)), 2, 2, seed=3)
    used = [step(st, [k, 0], [-1.0, -1.0], [-1.0, -1.0])[1].sigma for k in (1, 2, 0, 1, 0, 2)]
    assert used == [7.5] * 6 and st.done


def test_random_sigma_per_restart_and_per_iteration():
    per_r = SigmaRule("random", lo=10.0, hi=1000.0, per="restart")
    st = init(cfg(n=2, n_iter=4, n_restarts=3, sigma=per_r), 2, 1, seed=5)
    recs = [step(st, [0, 0], [-1.0, -1.0], [-1.0, -1.0])[1] for _ in range(12)]
    by_restart = [[r.sigma for r in recs if r.restart == k] for k in range(3)]
    for s in by_restart:
        assert len(s) == 4 and len(set(s)) == 1 and 10.0 <= s[0] <= 1000.0
    assert len({s[0] for s in by_restart}) == 3

    per_i = SigmaRule("random", lo=10.0, hi=1000.0, per="iteration")
    st = init(cfg(n=2, n_iter=4, n_restarts=2, sigma=per_i), 2, 1, seed=5)
    used = [step(st, [0, 0], [-1.0, -1.0], [-1.0, -1.0])[1].sigma for _ in range(8)]
    assert len(set(used)) == 8 and all(10.0 <= s <= 1000.0 for s in used)


def test_log_random_sigma_is_the_exponential_of_one_uniform_draw():
    """``log_random`` per iteration: sigma = exp(u), u ~ U[log lo, log hi], one uniform from the same generator
    the documented order uses; over many draws every decade of [0.1, 100] gets about a third."""
    rule = SigmaRule("log_random", lo=0.1, hi=100.0, per="iteration")
    st = init(cfg(n=1, n_iter=2000, n_restarts=1, sigma=rule, init_std=0.5), n_params=2, n_tasks=1, seed=4)
    rng = np.random.Generator(np.random.PCG64(4))
    rng.normal(0.0, 0.5, 2)  # the restart's theta
    used, expect = [], []
    for _ in range(2000):
        expect.append(math.exp(rng.uniform(math.log(0.1), math.log(100.0))))
        rng.standard_normal((1, 2))  # zeta
        used.append(step(st, [0], [-1.0], [-1.0])[1].sigma)
    assert used == expect
    decades = np.histogram(np.log10(used), bins=[-1, 0, 1, 2])[0] / len(used)
    assert np.all(np.abs(decades - 1 / 3) < 0.05) and min(used) >= 0.1 and max(used) <= 100.0


def test_documented_draw_order_and_perturbation():
    """One PCG64 stream: restart init N(0, init_std^2), then sigma (per restart), then per iteration zeta."""
    c = cfg(n=3, n_iter=2, n_restarts=2, sigma=SigmaRule("random", lo=2.0, hi=5.0, per="restart"), init_std=0.5)
    st = init(c, n_params=4, n_tasks=1, seed=11)
    rng = np.random.Generator(np.random.PCG64(11))
    theta0 = rng.normal(0.0, 0.5, 4)
    sigma0 = rng.uniform(2.0, 5.0)
    th = st.ask()
    np.testing.assert_array_equal(st.ask(), th)  # a second ask before tell draws nothing
    np.testing.assert_array_equal(th, theta0 + sigma0 * rng.standard_normal((3, 4)))
    st.tell(totals([0, 0, 0], [0.0] * 3, [-3.0, -1.0, -2.0], 1))
    np.testing.assert_array_equal(st.theta, th[1])
    th = st.ask()
    np.testing.assert_array_equal(th, st.theta + sigma0 * rng.standard_normal((3, 4)))
    st.tell(totals([0, 0, 0], [0.0] * 3, [-1.0, -1.0, -1.0], 1))  # n_iter exhausted -> restart 1
    theta1 = rng.normal(0.0, 0.5, 4)
    sigma1 = rng.uniform(2.0, 5.0)
    np.testing.assert_array_equal(st.theta, theta1)
    assert st.sigma == sigma1

    per_i = cfg(n=2, sigma=SigmaRule("random", lo=2.0, hi=5.0, per="iteration"))
    st = init(per_i, n_params=3, n_tasks=1, seed=2)
    rng = np.random.Generator(np.random.PCG64(2))
    theta0 = rng.normal(0.0, 0.001, 3)
    s = rng.uniform(2.0, 5.0)
    np.testing.assert_array_equal(st.ask(), theta0 + s * rng.standard_normal((2, 3)))
    assert st.sigma == s


# ---- early break (step 41) versus refinement --------------------------------------------------------------


def always_full(n_tasks):
    def ev(th):
        n = th.shape[0]
        return totals([n_tasks] * n, -np.abs(th).sum(axis=1), np.full(n, -1.0), n_tasks)

    return ev


@pytest.mark.parametrize("early_break, expected", [(True, 2), (False, 10)])
def test_early_break_versus_refinement(early_break, expected):
    c = cfg(n=3, n_iter=5, n_restarts=2, early_break=early_break)
    prob = SimpleNamespace(n_params=3, n_tasks=2)
    res = run_tshc(prob, c, seed=0, evaluate=always_full(2))
    assert len(res.history) == expected
    assert [h["restart"] for h in res.history] == sorted(h["restart"] for h in res.history)
    assert res.n_solved == 2 and all(r["solved"] for r in res.restarts_solved)
    assert len(res.restarts_solved) == 2


def test_early_break_only_when_i_star_solves_all():
    st = init(cfg(n=2, n_iter=5, early_break=True), 2, 2, seed=0)
    _, r = step(st, [1, 1], [-1.0, -1.0], [-1.0, -1.0])
    assert not r.early_break and not st.done
    _, r = step(st, [1, 2], [-1.0, -1.0], [-1.0, -1.0])
    assert r.early_break and r.restart_ended and st.done
    with pytest.raises(RuntimeError):
        st.ask()


# ---- determinism and checkpoints --------------------------------------------------------------------------


def graded(th: np.ndarray) -> EvalResult:
    """A deterministic fake problem: task k is solved when theta[k] > 1; J rewards progress towards it."""
    x = th[:, :3]
    solved = x > 1.0
    ret = np.where(solved, -1.0, -100.0 + x)
    return EvalResult(
        solved=solved,
        steps=np.full(x.shape, 3, dtype=np.int64),
        path=-np.abs(th[:, 3:6]),
        ret=ret,
        final_state=np.zeros((*x.shape, 4)),
    )


def graded_config(**kw) -> TSHCConfig:
    base = dict(
        n_restarts=2,
        n_iter=15,
        n=6,
        sigma=SigmaRule("adaptive", beta=2.0, sigma_min=0.05, sigma_max=0.5),
        early_break=False,
    )
    base.update(kw)
    return TSHCConfig(**base)


def strip_time(h: list[dict]) -> list[dict]:
    return [{k: v for k, v in d.items() if k != "wall_time_s"} for d in h]


def test_same_seed_bit_identical_other_seed_differs():
    prob = SimpleNamespace(n_params=8, n_tasks=3)
    a = run_tshc(prob, graded_config(), seed=42, evaluate=graded)
    b = run_tshc(prob, graded_config(), seed=42, evaluate=graded)
    c = run_tshc(prob, graded_config(), seed=43, evaluate=graded)
    assert a.theta is not None and a.theta.tobytes() == b.theta.tobytes()
    assert strip_time(a.history) == strip_time(b.history)
    assert (a.n_solved, a.path, a.ret) == (b.n_solved, b.path, b.ret)
    assert a.theta.tobytes() != c.theta.tobytes()
    assert strip_time(a.history) != strip_time(c.history)


@pytest.mark.parametrize("mode", ["adaptive", "random_iter", "random_restart"])
@pytest.mark.parametrize("pending", [False, True])
def test_state_dict_round_trip_continues_bit_identically(mode, pending):
    rules = {
        "adaptive": SigmaRule("adaptive", beta=2.0, sigma_min=0.05, sigma_max=0.5),
        "random_iter": SigmaRule("random", lo=0.1, hi=0.6, per="iteration"),
        "random_restart": SigmaRule("random", lo=0.1, hi=0.6, per="restart"),
    }
    c = graded_config(sigma=rules[mode], n_iter=7, n_restarts=3)
    ref = init(c, 8, 3, seed=9)
    ref_recs = []
    while not ref.done:
        ref_recs.append(ref.tell(graded(ref.ask())))

    st = init(c, 8, 3, seed=9)
    recs = [st.tell(graded(st.ask())) for _ in range(9)]  # into the second restart
    if pending:
        st.ask()
    blob = json.dumps(st.state_dict(), allow_nan=False)
    st2 = TSHCState.from_state_dict(json.loads(blob))
    while not st2.done:
        recs.append(st2.tell(graded(st2.ask())))
    assert recs == ref_recs
    assert st2.theta_star.tobytes() == ref.theta_star.tobytes()
    assert (st2.n_star, st2.p_star, st2.j_star) == (ref.n_star, ref.p_star, ref.j_star)


def test_state_dict_of_fresh_state_has_no_nonstandard_json():
    st = init(cfg(sigma=SigmaRule("random", per="iteration")), 3, 2, seed=0)
    d = st.state_dict()
    json.dumps(d, allow_nan=False)
    st2 = TSHCState.from_state_dict(d)
    assert st2.p_star == -INF and st2.theta_star is None and math.isnan(st2.sigma)
    np.testing.assert_array_equal(st2.ask(), st.ask())


# ---- runner -----------------------------------------------------------------------------------------------


def test_runner_callback_history_and_bookkeeping():
    prob = SimpleNamespace(n_params=8, n_tasks=3)
    rows = []
    res = run_tshc(prob, graded_config(n_iter=5), seed=1, evaluate=graded, callback=rows.append)
    assert isinstance(res, TSHCResult) and len(rows) == 10 and rows == res.history
    keys = {
        "restart",
        "iteration",
        "sigma",
        "n_tasks_star",
        "best_path_m",
        "best_ret",
        "best_so_far",
        "wall_time_s",
        "iteration_rollout_steps",
    }
    assert all(set(r) == keys for r in rows)
    assert [r["iteration"] for r in rows] == [0, 1, 2, 3, 4] * 2
    assert all(r["iteration_rollout_steps"] == 6 * 3 * 3 for r in rows) and res.rollout_steps == 10 * 54
    assert [r["wall_time_s"] for r in rows] == sorted(r["wall_time_s"] for r in rows)
    assert [r["restart"] for r in res.restarts_solved] == [0, 1]
    for r in res.restarts_solved:
        full = [h["best_path_m"] for h in rows if h["restart"] == r["restart"] and h["n_tasks_star"] == 3]
        assert r["solved"] == bool(full) and all(m >= 0 for m in full)
        assert r["best_path"] == (-min(full) if full else None)  # the search's record keeps P
    assert res.n_solved == max(r["best_so_far"] for r in rows)


def test_tell_checks_shapes_and_order():
    st = init(cfg(n=2), 3, 2, seed=0)
    with pytest.raises(RuntimeError):
        st.tell(totals([0, 0], [0.0, 0.0], [0.0, 0.0], 2))
    st.ask()
    with pytest.raises(ValueError, match="result.solved"):
        st.tell(totals([0, 0, 0], [0.0] * 3, [0.0] * 3, 2))


# ---- config validation ------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "kwargs, field",
    [
        (dict(mode="fancy"), "tshc.sigma.mode"),
        (dict(per="epoch"), "tshc.sigma.per"),
        (dict(value=0.0), "tshc.sigma.value"),
        (dict(value=math.inf), "tshc.sigma.value"),
        (dict(lo=-1.0), "tshc.sigma.lo"),
        (dict(lo=5.0, hi=2.0), "tshc.sigma.hi"),
        (dict(beta=0.5), "tshc.sigma.beta"),
        (dict(beta=1.0), "tshc.sigma.beta"),
        (dict(sigma_min=0.0), "tshc.sigma.sigma_min"),
        (dict(sigma_min=2.0, sigma_max=1.0), "tshc.sigma.sigma_max"),
    ],
)
def test_sigma_rule_validation_names_field(kwargs, field):
    with pytest.raises(ValueError, match=field.replace(".", r"\.")):
        SigmaRule(**kwargs)


@pytest.mark.parametrize(
    "kwargs, field",
    [
        (dict(n_restarts=0), "tshc.n_restarts"),
        (dict(n_iter=0), "tshc.n_iter"),
        (dict(n=0), "tshc.n"),
        (dict(n=2.5), "tshc.n"),
        (dict(n=True), "tshc.n"),
        (dict(sigma={"mode": "constant"}), "tshc.sigma"),
        (dict(early_break="yes"), "tshc.early_break"),
        (dict(init_std=-1.0), "tshc.init_std"),
        (dict(selection="best"), "tshc.selection"),
        (dict(elitism=1), "tshc.elitism"),
    ],
)
def test_config_validation_names_field(kwargs, field):
    with pytest.raises(ValueError, match=field.replace(".", r"\.") + ":"):
        TSHCConfig(**kwargs)


def test_config_dict_round_trip_and_unknown_keys():
    c = TSHCConfig(
        n_restarts=10,
        n_iter=20,
        n=50,
        sigma=SigmaRule("random", lo=10, hi=1000, per="iteration"),
        early_break=False,
    )
    d = json.loads(json.dumps(c.to_dict()))
    assert TSHCConfig.from_dict(d) == c
    with pytest.raises(ValueError, match=r"tshc\.sigma: unknown key\(s\) \['bta'\]"):
        TSHCConfig.from_dict({**d, "sigma": {"mode": "adaptive", "bta": 2}})
    with pytest.raises(ValueError, match=r"tshc: unknown key\(s\) \['restarts'\]"):
        TSHCConfig.from_dict({"restarts": 3})
    with pytest.raises(ValueError, match=r"tshc\.sigma\.beta: 0\.5 must be > 1"):
        TSHCConfig.from_dict({"sigma": {"mode": "adaptive", "beta": 0.5}})


# ---- one real learning run --------------------------------------------------------------------------------


def test_real_engine_learns_a_short_forward_drive():
    import tshc.problem.constraints
    import tshc.problem.networks
    import tshc.problem.tasks
    from tshc.problem import Problem

    task = tshc.problem.tasks.Task(
        start=(0, 0, 0, 0),
        goal=(2.0, 0, 0, 0),
        tolerance={"distance": 0.5, "heading": 0.5, "speed": 1.4},
        t_max=300,
    )
    prob = Problem(
        tasks=[task], network=tshc.problem.networks.MLP((5, 8, 2)), vvc=tshc.problem.constraints.VVC("constant_margin")
    )
    c = TSHCConfig(n_restarts=1, n_iter=10, n=50, sigma=SigmaRule("constant", value=10.0), early_break=True)
    from tshc.engine import evaluate

    # theta near 0 (the restart init, N(0, 0.001^2)) commands v ~ 0 and cannot solve it; sigma = 10 can
    assert not evaluate(prob, np.zeros((1, prob.n_params)), "python").solved.any()
    res = run_tshc(prob, c, seed=0, backend="numba")  # ~0.01 s of rollouts, plus a one-off numba compile
    assert res.n_solved == 1 and res.restarts_solved[0]["solved"]
    assert res.theta is not None and res.theta.shape == (prob.n_params,)
    assert -3.0 < res.path <= -1.5  # a 2 m drive ending within 0.5 m of the goal: |P| >= 1.5 m
    # the returned theta* solves the task when re-simulated on its own
    again = evaluate(prob, res.theta[None, :], "python")
    assert bool(again.solved[0, 0]) and again.total_path[0] == pytest.approx(res.path, rel=1e-9)


# ---- variants beyond the paper, off by default ---------------------------------------------------


def test_selection_tasks_ranks_by_tasks_then_return():
    ret = init(cfg(n=3), 3, 3, seed=0)  # the paper: argmax J
    tsk = init(
        TSHCConfig(**{**cfg(n=3).to_dict(), "sigma": SigmaRule("constant", value=1.0), "selection": "tasks"}),
        3,
        3,
        seed=0,
    )
    for st, want in ((ret, 1), (tsk, 2)):
        th, rec = step(st, [2, 1, 2], [0.0, 0.0, 0.0], [-500.0, -100.0, -400.0])
        assert rec.i_star == want and st.theta_star.tobytes() == th[want].tobytes()
    # "tasks" keeps its 2-task best against a faster 1-task candidate; "return" stores the faster one
    step(ret, [1, 0, 0], [0.0] * 3, [-50.0, -900.0, -900.0])
    step(tsk, [1, 0, 0], [0.0] * 3, [-50.0, -900.0, -900.0])
    assert (ret.n_star, ret.j_star) == (1, -50.0)
    assert (tsk.n_star, tsk.j_star) == (2, -400.0)


def test_elitism_keeps_the_incumbent_unless_i_star_is_as_good():
    c = cfg(n=2)
    plain = init(c, 3, 2, seed=0)
    elite = init(TSHCConfig(**{**c.to_dict(), "sigma": c.sigma, "elitism": True}), 3, 2, seed=0)
    for st in (plain, elite):
        th1, _ = step(st, [1, 0], [0.0, 0.0], [-100.0, -300.0])
        assert st.theta.tobytes() == th1[0].tobytes()
    th2p, _ = step(plain, [0, 0], [0.0, 0.0], [-250.0, -200.0])  # worse than the incumbent's J = -100
    th2e, _ = step(elite, [0, 0], [0.0, 0.0], [-250.0, -200.0])
    assert plain.theta.tobytes() == th2p[1].tobytes()  # the paper: theta <- theta_{i*} even when worse
    assert elite.theta.tobytes() == th1[0].tobytes()  # elitism: unchanged
    th3e, _ = step(elite, [1, 0], [0.0, 0.0], [-100.0, -300.0])  # as good: replaced (ties move on)
    assert elite.theta.tobytes() == th3e[0].tobytes()
    th4e, _ = step(elite, [2, 0], [-90.0, 0.0], [-900.0, -300.0])  # a full solver beats any partial score
    assert elite.theta.tobytes() == th4e[0].tobytes()
    th5e, _ = step(elite, [2, 2], [-95.0, -99.0], [-1.0, -1.0])  # full but longer paths: kept
    assert elite.theta.tobytes() == th4e[0].tobytes()


def test_adopted_theta_is_the_incumbent_and_the_best_so_far():
    """A warm start (``TSHCState.adopt``): candidates that solve fewer tasks than the adopted theta replace
    neither the current theta (elitism) nor theta*; a better one replaces both."""
    c = TSHCConfig(**{**cfg(n=2).to_dict(), "sigma": cfg().sigma, "elitism": True, "selection": "tasks"})
    st = init(c, 3, 3, seed=0)
    warm = np.array([1.0, -2.0, 3.0])
    st.adopt(warm, 2, -5.0, -50.0)
    assert st.best[1] == 2 and st.best[0].tobytes() == warm.tobytes()
    step(st, [1, 0], [0.0, 0.0], [-1.0, -1.0])  # fewer tasks, better J: nothing changes
    assert st.theta.tobytes() == warm.tobytes() and st.best[0].tobytes() == warm.tobytes() and st.best[1] == 2
    th, _ = step(st, [0, 3], [0.0, -9.0], [-1.0, -90.0])  # a full solver: adopted as both
    assert st.theta.tobytes() == th[1].tobytes() and st.best[1] == 3 and st.best[0].tobytes() == th[1].tobytes()
    with pytest.raises(ValueError, match="theta"):
        st.adopt(np.zeros(4), 0, 0.0, 0.0)


def test_variants_round_trip_through_state_dict():
    c = TSHCConfig(
        **{
            **graded_config(n_iter=6, n_restarts=2).to_dict(),
            "selection": "tasks",
            "elitism": True,
            "sigma": graded_config().sigma,
        }
    )
    ref = init(c, 8, 3, seed=4)
    ref_recs = []
    while not ref.done:
        ref_recs.append(ref.tell(graded(ref.ask())))
    st = init(c, 8, 3, seed=4)
    recs = [st.tell(graded(st.ask())) for _ in range(4)]
    st2 = TSHCState.from_state_dict(json.loads(json.dumps(st.state_dict(), allow_nan=False)))
    while not st2.done:
        recs.append(st2.tell(graded(st2.ask())))
    assert recs == ref_recs and st2.theta_star.tobytes() == ref.theta_star.tobytes()
    assert TSHCConfig.from_dict(c.to_dict()) == c
