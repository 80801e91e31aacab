"""The parking goal env (tshc/ParkingGoal-v0): reference steps, footprint crashes, the HER reward, the success
test, and SAC+HER under a wall-time budget (exp6-rl)."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

gym = pytest.importorskip("gymnasium")

from tshc.engine import reference  # noqa: E402
from tshc.experiments import exp6  # noqa: E402
from tshc.gym.envs import ParkingGoalEnv, parking_problem  # noqa: E402
from tshc.problem import Problem, parking  # noqa: E402
from tshc.problem.constraints import VVC  # noqa: E402
from tshc.problem.features import Features  # noqa: E402
from tshc.problem.networks import MLP  # noqa: E402
from tshc.problem.tasks import DEG, Task  # noqa: E402

COLLISIONS = ("reference", "numba")


def small_problem(name: str = "parallel", t_max: int = 300) -> Problem:
    """The scenario's problem on a 1 x 1 x 3 grid of start poses (three headings)."""
    return exp6.build_problem(name, nx=1, ny=1, t_max=t_max)


def scene_problem(start, t_max: int = 300, t_goal: int = 5, vvc: VVC | None = None) -> Problem:
    """One task in the parallel-parking scene from ``start`` (the scene's obstacles, goal and tolerances)."""
    p = parking.park_params()
    sc = parking.scene("parallel", p)
    task = Task(
        start=start,
        goal=(*sc.goal, 0.0),
        tolerance=dict(parking.PARK_TOLERANCE),
        t_max=t_max,
        t_goal=t_goal,
        workspace=sc.workspace,
        obstacles=sc.obstacles,
    )
    return Problem(
        tasks=[task],
        network=MLP(exp6.LAYERS),
        features=Features("goal_delta_steer", (2.0, 2.0, math.pi / 4, 1.0)),
        model=p,
        vvc=VVC(kind="spatial", radius=exp6.VVC_RADIUS) if vvc is None else vvc,
    )


def reference_steps(problem: Problem, k: int, actions) -> list[dict]:
    """The reference rollout's steps 3-9 for a fixed sequence of network outputs (until crash or success)."""
    task = problem.tasks[k]
    ctx = reference.plant_context(problem)
    plant = ctx["plant"]
    obst = reference.obstacle_context(problem, k)
    z, u_prev, run, out = tuple(task.start), (0.0, 0.0), 0, []
    for u_raw in actions:
        u = reference.apply(ctx, z, task.goal, u_prev, u_raw)
        zn = tuple(float(v) for v in plant.step(z, u, ctx["p"], ctx["ts"]))
        crash = reference.crashed(ctx, zn, task.workspace, obst, z)
        flag = (not crash) and reference.goal_flag(ctx, zn, task.goal, task.tolerance)
        run = run + 1 if flag else 0
        out.append({"state": zn, "control": u, "crashed": crash, "flag": flag, "solved": run >= task.t_goal})
        z, u_prev = zn, u
        if crash or run >= task.t_goal:
            break
    return out


# ------------------------------------------------------------------------------------------ spaces, input
@pytest.mark.parametrize("name", exp6.SCENARIOS)
def test_default_problem_is_the_experiment_problem(name):
    a, b = parking_problem(name, nx=2, ny=3, t_max=400), exp6.build_problem(name, nx=2, ny=3, t_max=400)
    assert [t.to_dict() for t in a.tasks] == [t.to_dict() for t in b.tasks] and a.n_tasks == 18
    assert a.model == b.model and a.vvc == b.vvc
    assert a.network.layers == b.network.layers and a.features == b.features


def test_registered_env_observation_and_defaults():
    env = gym.make("tshc/ParkingGoal-v0", scenario="bay")
    obs, _ = env.reset(seed=3)
    assert env.observation_space.contains(obs)
    base = env.unwrapped
    assert isinstance(base, ParkingGoalEnv)
    assert base.problem.n_tasks == 75
    goal = base.problem.tasks[0].goal
    assert obs["desired_goal"].tolist() == list(goal)
    assert obs["achieved_goal"].tolist() == list(base.task.start)
    assert obs["observation"].tolist() == [*base.task.start, 0.0]
    assert base.crash_reward == -(base.problem.tasks[0].t_max + 1.0) == -401.0
    # a random start pose per reset, fixed by the seed
    seq = [base.reset(seed=7)[0]["achieved_goal"].tolist()] + [
        base.reset()[0]["achieved_goal"].tolist() for _ in range(5)
    ]
    seq2 = [base.reset(seed=7)[0]["achieved_goal"].tolist()] + [
        base.reset()[0]["achieved_goal"].tolist() for _ in range(5)
    ]
    assert seq == seq2
    assert len({tuple(s) for s in seq}) > 1
    base.reset(options={"task_index": 40})
    assert base.task_index == 40
    assert base._obs()["achieved_goal"].tolist() == list(base.problem.tasks[40].start)


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"scenario": "garage"}, "scenario"),
        ({"collision": "fast"}, "collision"),
        ({"task_index": 75}, r"task_index.*\[0, 74\]"),
        ({"crash_reward": 1.0}, "crash_reward"),
    ],
)
def test_bad_arguments_name_the_field(kwargs, match):
    with pytest.raises(ValueError, match=match):
        ParkingGoalEnv(**kwargs)


def test_bad_reset_options_name_the_field():
    env = ParkingGoalEnv(small_problem())
    with pytest.raises(ValueError, match=r"options\['task_index'\].*\[0, 2\]"):
        env.reset(options={"task_index": 3})
    with pytest.raises(ValueError, match="only reset option is 'task_index'"):
        env.reset(options={"start": 0})


# --------------------------------------------------------------------------------------- reference steps
@pytest.mark.parametrize("collision", COLLISIONS)
def test_fixed_actions_follow_the_reference_step(collision):
    """A fixed action sequence (out-of-range entries included: clipped) gives the reference step's states,
    applied controls, goal flags and crash, bit for bit."""
    problem = small_problem()
    rng = np.random.default_rng(5)
    actions = np.clip(rng.normal(0.0, 0.8, size=(300, 2)), -1.5, 1.5)
    actions[:40, 0] = -1.0  # reverse first: leave the aisle towards the slot
    for k in range(problem.n_tasks):
        ref = reference_steps(problem, k, actions)
        env = ParkingGoalEnv(problem, task_index=k, collision=collision)
        obs, _ = env.reset()
        for t, step in enumerate(ref):
            obs, r, term, trunc, info = env.step(actions[t])
            assert info["state"].tolist() == list(step["state"])
            assert info["control"].tolist() == list(step["control"])
            assert obs["observation"].tolist() == [*step["state"], step["control"][1]]
            assert info["crashed"] == step["crashed"] and info["goal_flag"] == step["flag"]
            assert info["is_success"] == step["solved"]
            assert term == (step["crashed"] or step["solved"])
        assert term or trunc
        assert info["steps"] == len(ref)


def test_network_episode_is_the_reference_rollout():
    """Driven by ``network.step`` on the reference features, every episode is ``reference.rollout``'s trajectory."""
    problem = small_problem(t_max=250)
    ctx = reference.plant_context(problem)
    net = problem.network
    rng = np.random.default_rng(11)
    for k in range(problem.n_tasks):
        theta = rng.normal(0.0, 0.6, problem.n_params)
        ro = reference.rollout(problem, theta, k, record=True)
        env = ParkingGoalEnv(problem, task_index=k)
        env.reset()
        task = problem.tasks[k]
        z, a_prev, states = tuple(task.start), (0.0, 0.0), [tuple(task.start)]
        while True:
            u_raw, _ = net.step(theta, reference.features(ctx, z, task.goal, a_prev))
            _, _, term, trunc, info = env.step(u_raw)
            z, a_prev = tuple(info["state"]), tuple(float(v) for v in u_raw[:2])
            states.append(z)
            if term or trunc:
                break
        assert np.array_equal(np.array(states), ro["states"])
        assert info["steps"] == ro["steps"]
        assert info["is_success"] == ro["solved"]


# ------------------------------------------------------------------------------------------------ crashes
@pytest.mark.parametrize("collision", COLLISIONS)
def test_reversing_into_the_parked_car_crashes_when_the_reference_says_so(collision):
    """From inside the slot, full reverse hits the car behind: the episode ends on the first step where
    ``reference.crashed`` holds for the footprint, with the crash reward, and never before."""
    problem = scene_problem((-1.9, 0.25 + 1.9 / 2, 0.0, 0.0))
    task = problem.tasks[0]
    ctx = reference.plant_context(problem)
    obst = reference.obstacle_context(problem, 0)
    env = ParkingGoalEnv(problem, task_index=0, collision=collision)
    env.reset()
    z = tuple(task.start)
    for _ in range(task.t_max):
        _, r, term, trunc, info = env.step(np.array([-1.0, 0.0]))
        zn = tuple(info["state"])
        want = reference.crashed(ctx, zn, task.workspace, obst, z)
        assert info["crashed"] == want and term == want
        if want:
            break
        assert r == -1.0
        z = zn
    assert info["crashed"] and r == env.crash_reward == -(task.t_max + 1.0)
    assert not info["is_success"]
    # the rear of the footprint reached the parked car (its front edge at x = -slot / 2): a contact, not the kerb
    p = problem.model
    slot = p.body_length + parking.DEFAULT_SIZE["parallel"]
    assert z[0] - p.body_rear > -slot / 2 >= zn[0] - p.body_rear
    assert 5 < info["steps"] < 200
    # the workspace alone does not end it: without the obstacles the same step is no crash
    assert not reference.crashed(ctx, zn, task.workspace, None, z)


# ---------------------------------------------------------------------------------------------- HER reward
def test_compute_reward_is_the_goal_test_on_hand_made_pairs():
    env = ParkingGoalEnv(small_problem())
    ctx = env._ctx
    g = np.array([-1.7, 1.2, 0.0, 0.0])
    d = DEG
    cases = [
        ((-1.7, 1.2, 0.0, 0.0), True),
        ((-1.7 + 0.0999, 1.2, 0.0, 0.0), True),
        ((-1.7 + 0.1001, 1.2, 0.0, 0.0), False),
        ((-1.7 + 0.07, 1.2 - 0.07, 0.0, 0.0), True),  # 0.099 m off diagonally
        ((-1.7 + 0.071, 1.2 + 0.071, 0.0, 0.0), False),  # 0.1004 m
        ((-1.7, 1.2, 0.999 * d, 0.0), True),
        ((-1.7, 1.2, -1.001 * d, 0.0), False),
        ((-1.7, 1.2, 0.0, 0.0999), True),
        ((-1.7, 1.2, 0.0, -0.1001), False),
        ((-1.7, 1.2, 2 * math.pi + 0.5 * d, 0.0), True),  # a full turn more
        ((-1.7, 1.2, -4 * math.pi - 1.5 * d, 0.0), False),
        ((-1.7 + 0.05, 1.2, 0.5 * d, 0.05), True),
    ]
    ag = np.array([c[0] for c in cases])
    dg = np.tile(g, (len(cases), 1))
    # the heading error wraps at +-pi: goal at pi - 0.3 deg, achieved at -pi + 0.3 deg is 0.6 deg off
    wrap_cases = [
        ((0.0, 0.0, math.pi - 0.3 * d, 0.0), (0.0, 0.0, -math.pi + 0.3 * d, 0.0), True),
        ((0.0, 0.0, math.pi - 0.3 * d, 0.0), (0.0, 0.0, -math.pi + 0.8 * d, 0.0), False),
        ((0.0, 0.0, -math.pi + 0.2 * d, 0.0), (0.0, 0.0, math.pi - 0.7 * d, 0.0), True),
        ((0.0, 0.0, -math.pi, 0.0), (0.0, 0.0, math.pi, 0.0), True),
    ]
    ag = np.vstack([ag, [c[1] for c in wrap_cases]])
    dg = np.vstack([dg, [c[0] for c in wrap_cases]])
    want = np.array([c[1] for c in cases] + [c[2] for c in wrap_cases])
    tol = env.task.tolerance
    ref = np.array([reference.goal_flag(ctx, tuple(a), tuple(b), tol) for a, b in zip(ag, dg, strict=True)])
    assert ref.tolist() == want.tolist()
    r = env.compute_reward(ag, dg, None)
    assert r.tolist() == np.where(want, 0.0, -1.0).tolist()
    # batched as HER calls it (an array of info dicts), per sample, and in a [2, n/2, 4] batch
    infos = np.array([{"crashed": False} for _ in want])
    assert env.compute_reward(ag, dg, infos).tolist() == r.tolist()
    assert [env.compute_reward(a, b, {}) for a, b in zip(ag, dg, strict=True)] == r.tolist()
    assert env.compute_reward(ag.reshape(2, -1, 4), dg.reshape(2, -1, 4), None).tolist() == r.reshape(2, -1).tolist()
    # a crash gives the crash reward whatever the goal test says
    infos[0] = {"crashed": True}
    rc = env.compute_reward(ag, dg, infos)
    assert rc[0] == env.crash_reward and rc[1:].tolist() == r[1:].tolist()
    with pytest.raises(ValueError, match="last axis of 4"):
        env.compute_reward(ag[:, :3], dg, None)


# ------------------------------------------------------------------------------------------------ success
def test_success_needs_t_goal_consecutive_goal_steps():
    """Parked at the goal pose (no VVC): t_goal - 2 = 3 steps on the goal, one speed spike above 0.1 m/s, then back
    to rest: is_success comes on the 5th consecutive goal step (step 9), not on the 5th goal step (step 6)."""
    p = parking.park_params()
    sc = parking.scene("parallel", p)
    problem = scene_problem((*sc.goal, 0.0), vvc=VVC())
    env = ParkingGoalEnv(problem, task_index=0)
    env.reset()
    tg = env.task.t_goal
    assert tg == 5
    hold = 2.0 * (-p.dv_min * p.ts) / ((p.dv_max - p.dv_min) * p.ts) - 1.0  # keeps the speed where it is
    back = 2.0 * (-p.dv_max * p.ts - p.dv_min * p.ts) / ((p.dv_max - p.dv_min) * p.ts) - 1.0  # undoes a full +dv
    plan = [hold] * (tg - 2) + [1.0, back] + [hold] * 30
    flags, success = [], []
    for u_v in plan:
        _, r, term, trunc, info = env.step(np.array([u_v, 0.0]))
        flags.append(reference.goal_flag(env._ctx, tuple(info["state"]), env.task.goal, env.task.tolerance))
        assert info["goal_flag"] == flags[-1]
        assert r == (0.0 if flags[-1] else -1.0)
        success.append(info["is_success"])
        if term:
            break
    assert flags[: tg - 2] == [True] * (tg - 2) and flags[tg - 2] is False and all(flags[tg - 1 :])
    assert sum(flags) == 2 * tg - 2 > tg
    assert success == [False] * (2 * tg - 2) + [True]  # step 2 t_goal - 1 = 9 ends the episode
    assert term and not trunc and info["solved"]


def test_parked_at_rest_succeeds_after_exactly_t_goal_steps():
    """With the spatial VVC the speed window at the goal is [0, 0]: every step is a goal step."""
    sc = parking.scene("parallel", parking.park_params())
    problem = scene_problem((*sc.goal, 0.0), t_goal=7)
    env = ParkingGoalEnv(problem, task_index=0)
    env.reset()
    for t in range(1, 8):
        _, r, term, _, info = env.step(np.array([1.0, 1.0]))
        assert r == 0.0 and info["is_success"] == (t == 7) and term == (t == 7)


# ---------------------------------------------------------------------------------------- SAC+HER, exp6-rl
def test_tiny_sac_her_run_returns_the_fields():
    pytest.importorskip("stable_baselines3")
    from tshc.experiments import exp6_rl

    problem = small_problem(t_max=60)
    r = exp6_rl.run_seed(problem, seed=0, budget_s=2.0)
    assert r["tasks"] == 3 and len(r["per_task"]) == 3
    assert r["succeeded"] + r["collisions"] + r["timeouts"] == 3
    assert r["success_fraction"] == r["succeeded"] / 3
    assert r["succeeded"] == sum(t["solved"] for t in r["per_task"])
    assert r["collisions"] == sum(t["crashed"] for t in r["per_task"])
    assert 2.0 <= r["wall_time_s"] < 30.0
    assert r["env_steps"] > 60 and r["train_episodes"] >= 1
    for t in r["per_task"]:
        assert 1 <= t["steps"] <= 60
        assert t["steps"] == 60 or t["solved"] or t["crashed"]


def test_cli_exp6_rl_writes_summary(tmp_path):
    pytest.importorskip("stable_baselines3")
    from tshc.cli import main

    out = tmp_path / "rl"
    with pytest.raises(SystemExit) as e:
        main(
            ["reproduce", "exp6-rl", "--out", str(out), "--budget-s", "1", "--seeds", "0", "--scenario", "bay"]
            + ["--nx", "1", "--ny", "1", "--quiet"]
        )
    assert e.value.code in (0, None)
    s = json.loads((out / "summary.json").read_text())
    assert s["finished"] and s["budget_s"] == 1.0 and list(s["scenarios"]) == ["bay"] and s["aisle_m"] == 6.0
    run = s["scenarios"]["bay"]["runs"][0]
    assert run["tasks"] == 3 and run["wall_time_s"] >= 1.0
    for key in ("succeeded", "collisions", "env_steps", "wall_time_s", "per_task"):
        assert key in run


def test_cli_exp6_rl_needs_the_baselines_extra(tmp_path, monkeypatch, capsys):
    from tshc.cli import main
    from tshc.experiments import exp6_rl

    monkeypatch.setattr(exp6_rl, "missing_extra", lambda: ["torch"])
    with pytest.raises(SystemExit) as e:
        main(["reproduce", "exp6-rl", "--out", str(tmp_path / "x"), "--budget-s", "1"])
    assert e.value.code == 2
    assert "pip install 'tshc[baselines]'" in capsys.readouterr().err
    assert not (tmp_path / "x").exists()


def test_cli_exp6_rl_bad_input(tmp_path):
    from tshc.cli import main

    for args in (["--budget-s", "0"], ["--seeds", "a,b"], ["--scenario", "garage"], ["--aisle", "3.5"]):
        with pytest.raises(SystemExit) as e:
            main(["reproduce", "exp6-rl", "--out", str(tmp_path / "y"), *args])
        assert e.value.code == 2


def test_exp6_rl_bad_aisle_refused_before_any_write(tmp_path):
    from tshc.experiments import exp6_rl

    with pytest.raises(ValueError, match=r"aisle: 3.5 must be a number in \[4.0, 10.0\] m"):
        exp6_rl.reproduce(tmp_path / "z", aisle=3.5)
    assert not (tmp_path / "z").exists()
