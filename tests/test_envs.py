"""Gymnasium environments: API checks and trajectories against the rollout engine."""

from __future__ import annotations

import math
import warnings

import numpy as np
import pytest

gym = pytest.importorskip("gymnasium")

from gymnasium.utils.env_checker import check_env  # noqa: E402
from oracles.bicycle import bicycle_goal_flag  # noqa: E402

from tshc.engine import evaluate  # noqa: E402
from tshc.engine.reference import rollout  # noqa: E402
from tshc.gym.envs import (  # noqa: E402
    EXP1_GOAL,
    CartPoleEnv,
    KinematicBicycleEnv,
    KinematicBicycleGoalEnv,
    PlantEnv,
    exp1_problem,
    swing_up_problem,
)
from tshc.plants.bicycle import BicycleParams  # noqa: E402
from tshc.plants.cartpole import (  # noqa: E402
    CartPoleParams,  # noqa: E402
    stabilise,
    swing_up,
)
from tshc.plants.cartpole import tolerance as cartpole_tolerance  # noqa: E402
from tshc.problem import Problem  # noqa: E402
from tshc.problem.constraints import VVC  # noqa: E402
from tshc.problem.features import Features  # noqa: E402
from tshc.problem.networks import MLP  # noqa: E402
from tshc.problem.tasks import Task, bicycle_tolerance  # noqa: E402

ENV_CLASSES = (KinematicBicycleEnv, CartPoleEnv, KinematicBicycleGoalEnv)
#: Gymnasium warns about the unbounded Box entries of the feature vector (they are unbounded) and, for an env
#: built without gymnasium.make, about the missing spec; SB3 recommends float32 actions (we keep float64).
BENIGN = ("infinity", "spec", "float32", "GoalEnv")


def _check_quietly(fn, env) -> list[str]:
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        fn(env)
    return [str(w.message) for w in caught if not any(b in str(w.message) for b in BENIGN)]


def bicycle_problem() -> Problem:
    """Several bicycle tasks: the Exp. 1 task, a reachable goal with wide tolerances, a tight workspace (crash)."""
    wide = bicycle_tolerance(eps_d=3.0, eps_psi_deg=90.0, eps_v_kmh=50.0)
    return Problem(
        tasks=[
            Task(start=(0, 0, 0, 0), goal=EXP1_GOAL, tolerance=bicycle_tolerance(), t_max=100),
            Task(start=(0, 0, 0, 0), goal=(1.0, 0.0, 0.0, 1.0), tolerance=wide, t_max=100, t_goal=3),
            Task(
                start=(0, 0, 0.3, 2.0), goal=(5.0, 2.0, 1.0, 0.0), tolerance=wide, t_max=150, workspace=(-2, 2, -2, 2)
            ),
        ],
        network=MLP((5, 8, 2)),
        features=Features(name="goal_delta_steer"),
        model=BicycleParams(ts=0.1),
        vvc=VVC(kind="spatial"),
    )


def cartpole_problem() -> Problem:
    """Swing-up (semantics §7 defaults and a short horizon that times out) and stabilise with short t_goal (some random
    controllers solve it)."""
    tasks = [swing_up(), swing_up(t_max=30, t_goal=10), stabilise(theta0_deg=2.0, t_goal=5)]
    return Problem(
        tasks=tasks + [stabilise(theta0_deg=-5.0, t_max=300, t_goal=40)],
        network=MLP((5, 8, 1)),
        features=Features(name="cartpole_sincos"),
        model=CartPoleParams(),
        model_name="cartpole",
    )


def run_env(env, problem: Problem, theta: np.ndarray) -> dict:
    """Drive ``env`` with the controller ``theta`` (action = network output); collect states and flags."""
    obs, info = env.reset(seed=0)
    states, controls, rewards = [info["state"]], [], []
    terminated = truncated = False
    while not (terminated or truncated):
        obs, reward, terminated, truncated, info = env.step(problem.network.forward(theta, obs))
        states.append(info["state"])
        controls.append(info["control"])
        rewards.append(reward)
    return {
        "states": np.array(states),
        "controls": np.array(controls),
        "rewards": rewards,
        "info": info,
        "terminated": terminated,
        "truncated": truncated,
    }


@pytest.mark.parametrize("cls", ENV_CLASSES, ids=lambda c: c.__name__)
def test_gymnasium_check_env(cls):
    assert _check_quietly(check_env, cls()) == []


@pytest.mark.parametrize("env_id", ["tshc/KinematicBicycle-v0", "tshc/CartPole-v0", "tshc/KinematicBicycleGoal-v0"])
def test_registered_ids(env_id):
    env = gym.make(env_id)
    obs, _ = env.reset(seed=1)
    assert env.observation_space.contains(obs)
    assert env.action_space.shape == ((1,) if "CartPole" in env_id else (2,))
    assert env.action_space.dtype == np.float64
    assert _check_quietly(check_env, env.unwrapped) == []


@pytest.mark.parametrize("cls", ENV_CLASSES, ids=lambda c: c.__name__)
def test_sb3_check_env(cls):
    sb3_checker = pytest.importorskip(
        "stable_baselines3.common.env_checker", reason="stable-baselines3 not installed (pip install tshc[rl])"
    )
    assert _check_quietly(lambda e: sb3_checker.check_env(e, warn=True), cls()) == []


def test_default_problems():
    p = exp1_problem()
    assert p.n_params == 4610  # Table I
    t = p.tasks[0]
    assert (t.start, t.goal, t.t_max, t.t_goal) == ((0, 0, 0, 0), (20.0, 0.0, math.pi / 4, 0.0), 100, 1)
    assert (p.model.ts, p.vvc.kind, p.vvc.radius, p.features.name) == (0.1, "spatial", 20.0, "goal_delta")
    assert t.tolerance == bicycle_tolerance(2.0, 20.0, 5.0)  # tshc.experiments.exp1.CONFIG["ours"]
    env = KinematicBicycleEnv()
    obs, _ = env.reset()
    # goal_delta at z0 with scales (20 m, 20 m, pi/8, 10 km/h): (20/20, 0, (pi/4)/(pi/8), 0)
    np.testing.assert_array_equal(obs, [1.0, 0.0, 2.0, 0.0])
    cp = CartPoleEnv()
    assert cp.task == swing_up() and cp.problem == swing_up_problem()
    obs, _ = cp.reset()
    np.testing.assert_allclose(obs, [0.0, 0.0, math.sin(math.pi), -1.0, 0.0], rtol=0, atol=0)


def _thetas(problem: Problem, n: int, seed: int) -> np.ndarray:
    return np.random.default_rng(seed).normal(0.0, 1.0, (n, problem.n_params))


@pytest.mark.parametrize(
    "make_problem, env_cls",
    [(bicycle_problem, KinematicBicycleEnv), (cartpole_problem, CartPoleEnv), (exp1_problem, KinematicBicycleEnv)],
    ids=["bicycle", "cartpole", "exp1"],
)
def test_episode_matches_engine(make_problem, env_cls):
    """The env driven by theta gives the reference rollout's states and controls bit for bit, steps, solved, P, J;
    numba agrees."""
    problem = make_problem()
    thetas = _thetas(problem, 8, seed=6)
    engine = evaluate(problem, thetas, "numba")
    outcomes = set()
    for i, theta in enumerate(thetas):
        for k in range(problem.n_tasks):
            ref = rollout(problem, theta, k, record=True)
            env = env_cls(problem, task_index=k)
            ep = run_env(env, problem, theta)
            info = ep["info"]
            assert ep["states"].shape == ref["states"].shape
            np.testing.assert_array_equal(ep["states"], ref["states"])
            np.testing.assert_array_equal(ep["controls"], ref["controls"])
            assert info["steps"] == ref["steps"] == engine.steps[i, k]
            assert info["solved"] == ref["solved"] == engine.solved[i, k]
            assert info["spec_return"] == ref["ret"] == engine.ret[i, k]
            assert info["path_length"] == ref["path_length"]
            assert info["path_length"] == pytest.approx(engine.path[i, k], rel=1e-9, abs=1e-9)
            crashed = info["crashed"]
            assert ep["terminated"] == (crashed or info["solved"])
            assert ep["truncated"] == (not ep["terminated"] and ref["steps"] == problem.tasks[k].t_max)
            expected = [-1.0] * (ref["steps"] - 1) + [env.crash_reward if crashed else -1.0]
            assert ep["rewards"] == expected
            outcomes.add("crash" if crashed else ("solved" if info["solved"] else "timeout"))
    if make_problem is not exp1_problem:
        assert outcomes == {"crash", "solved", "timeout"}, outcomes  # every ending is exercised


def test_crash_reward_default_orders_like_minus_inf():
    env = KinematicBicycleEnv(bicycle_problem(), task_index=2)
    assert env.crash_reward == -151.0  # -(t_max + 1): any crash return < -t_max <= any return without crash
    assert KinematicBicycleEnv(crash_reward=-5.0).crash_reward == -5.0


def test_goal_env_reward_is_goal_flag():
    problem = bicycle_problem()
    env = KinematicBicycleGoalEnv(problem, task_index=1)
    tol = problem.tasks[1].tolerance
    rng = np.random.default_rng(3)
    n = 4000
    dg = np.array(problem.tasks[1].goal) + rng.normal(0, 1, (n, 4)) * [2, 2, 0.1, 1]
    ag = np.array(problem.tasks[1].goal) + rng.normal(0, 1, (n, 4)) * [2, 2, 3.0, 4]
    ag[:, 2] += rng.integers(-3, 4, n) * 2 * math.pi  # the heading error is wrapped
    ag[:10] = dg[:10]
    ag[10:20] = dg[10:20]
    ag[10:20, 2] += np.array([2, -2, 4, -4, 6, 2, -2, 4, -4, 6]) * math.pi  # same heading modulo 2 pi
    flags = np.array([bicycle_goal_flag(a, d, tol) for a, d in zip(ag, dg, strict=True)])
    assert 0.05 < flags.mean() < 0.95 and flags[:20].all()
    r = env.compute_reward(ag, dg, None)
    np.testing.assert_array_equal(r, np.where(flags, 0.0, -1.0))
    infos = np.array([{"crashed": bool(c)} for c in rng.integers(0, 2, n)], dtype=object)
    r = env.compute_reward(ag, dg, infos)
    crashed = np.array([i["crashed"] for i in infos])
    np.testing.assert_array_equal(r, np.where(crashed, env.crash_reward, np.where(flags, 0.0, -1.0)))
    r_batch = env.compute_reward(ag.reshape(8, -1, 4), dg.reshape(8, -1, 4), None)
    np.testing.assert_array_equal(r_batch, np.where(flags, 0.0, -1.0).reshape(8, -1))
    assert env.compute_reward(ag[0], dg[0], {"crashed": False}) == 0.0


def test_goal_env_episode_matches_engine():
    """The goal env's dict observation and reward along a controller's episode (actions from the plain env)."""
    problem = bicycle_problem()
    theta = _thetas(problem, 1, seed=11)[0]
    for k in range(problem.n_tasks):
        plain, goal_env = KinematicBicycleEnv(problem, k), KinematicBicycleGoalEnv(problem, k)
        obs, _ = plain.reset()
        gobs, _ = goal_env.reset()
        done = False
        while not done:
            u = problem.network.forward(theta, obs)
            obs, _, term, trunc, info = plain.step(u)
            gobs, greward, gterm, gtrunc, ginfo = goal_env.step(u)
            np.testing.assert_array_equal(gobs["achieved_goal"], info["state"])
            np.testing.assert_array_equal(gobs["desired_goal"], problem.tasks[k].goal)
            assert gobs["observation"][4] == info["control"][1]  # delta_prev
            assert (gterm, gtrunc) == (term, trunc)
            assert greward == (goal_env.crash_reward if info["crashed"] else (0.0 if info["goal_flag"] else -1.0))
            assert greward == goal_env.compute_reward(gobs["achieved_goal"], gobs["desired_goal"], ginfo)
            done = term or trunc
        ref = rollout(problem, theta, k)
        assert (ginfo["steps"], ginfo["solved"]) == (ref["steps"], ref["solved"])


def test_action_clipped_and_validated():
    env = KinematicBicycleEnv(bicycle_problem(), task_index=0)
    env.reset()
    _, _, _, _, info = env.step(np.array([5.0, -7.0]))
    np.testing.assert_array_equal(info["action_clipped"], [1.0, -1.0])
    with pytest.raises(ValueError, match=r"action: needs shape \(2,\)"):
        env.step(np.zeros(3))
    with pytest.raises(ValueError, match="action: .* must be finite"):
        env.step(np.array([np.nan, 0.0]))


def test_constructor_errors():
    with pytest.raises(ValueError, match=r"task_index: 3 must be an integer in \[0, 2\]"):
        KinematicBicycleEnv(bicycle_problem(), task_index=3)
    with pytest.raises(TypeError, match="problem: PlantEnv needs a tshc.problem.Problem"):
        PlantEnv()
    with pytest.raises(ValueError, match="crash_reward: inf must be a finite number <= 0"):
        CartPoleEnv(crash_reward=math.inf)
    env = CartPoleEnv(cartpole_problem(), task_index=1)
    with pytest.raises(RuntimeError, match="call reset"):
        env.step(np.zeros(1))
    with pytest.raises(ValueError, match="options"):
        env.reset(options={"task_index": 0})
    assert cartpole_tolerance()["angle"] == env.task.tolerance["angle"]


def test_goal_env_trains_with_sb3_her():
    """SAC with SB3's HerReplayBuffer runs on the goal env; relabelled rewards come from compute_reward (0 / -1)."""
    pytest.importorskip("stable_baselines3", reason="stable-baselines3 not installed (pip install tshc[rl])")
    import torch
    from stable_baselines3 import SAC, HerReplayBuffer

    torch.set_num_threads(1)
    env = KinematicBicycleGoalEnv()
    model = SAC(
        "MultiInputPolicy",
        env,
        replay_buffer_class=HerReplayBuffer,
        replay_buffer_kwargs={"n_sampled_goal": 4, "goal_selection_strategy": "future"},
        learning_starts=150,
        batch_size=32,
        policy_kwargs={"net_arch": [8, 8]},
        seed=0,
    )
    model.learn(total_timesteps=300)
    assert model.replay_buffer.size() == 300
    rewards = model.replay_buffer.sample(512).rewards.numpy().ravel()
    assert set(np.unique(rewards)) <= {0.0, -1.0}
    assert (rewards == 0.0).any() and (rewards == -1.0).any()  # relabelled goals reached, original goal not


# The registered ids on the reference helpers: one episode per id from reset(seed=0), driven by 100+ uniform draws in
# [-1.3, 1.3] (clipped) or by a network (theta ~ N(0, 0.3^2), seed 5). Per episode: steps, the sha256 prefix of the
# rewards and (terminated, truncated, goal_flag, crashed, solved) flags, the final state. The rewards, flags and
# step counts are those of the envs' hand-written steps they replace; the bicycle's final state differs from theirs
# by at most 4.5e-16 (tan against sin/cos of the steering), the cart-pole's not at all.
REGISTERED_EPISODES = {
    ("tshc/KinematicBicycle-v0", 1): (
        100,
        "e2df26f87bb3fe0d",
        [-17.768701285921892, 10.563806672123041, -0.8593151661717595, -2.7721067991805013],
    ),
    ("tshc/KinematicBicycle-v0", 2): (
        100,
        "e2df26f87bb3fe0d",
        [-7.168054162015822, 0.38082782736031334, -0.2579596858951676, 2.13393545179457],
    ),
    ("tshc/CartPole-v0", 1): (
        204,
        "4889af93a76eb07f",
        [2.400841876455763, 0.7716492410277737, 2.4194572176270053, 0.03846928284739959],
    ),
    ("tshc/CartPole-v0", 2): (
        44,
        "2ad8bc91eb05aa0d",
        [-2.445905835399787, -6.353959507458874, 1.713475236134894, 0.5533340304514482],
    ),
    ("tshc/KinematicBicycleGoal-v0", 1): (
        100,
        "e2df26f87bb3fe0d",
        [-17.768701285921892, 10.563806672123041, -0.8593151661717595, -2.7721067991805013],
    ),
}
#: sha256 prefixes of every observation, reward, state, applied control, path increment and flag of the episodes
#: above (random actions, then the network where there is one): the reference helpers' bits
REGISTERED_DIGESTS = {
    "tshc/KinematicBicycle-v0": ("0c38301233e0fd2b", "7c713597b5b0d219"),
    "tshc/CartPole-v0": ("251fcbf5ff0c5092", "0a2ad8c8d648e3d3"),
    "tshc/KinematicBicycleGoal-v0": ("df0805fa7fd70652",),
}


def _registered_episode(env, seed: int, policy=None) -> tuple[int, str, str, list[float]]:
    import hashlib

    full, short = hashlib.sha256(), hashlib.sha256()

    def put(o) -> None:
        if isinstance(o, dict):
            for k in sorted(o):
                put(o[k])
        else:
            full.update(np.asarray(o, dtype=np.float64).tobytes())

    obs, info = env.reset(seed=0)
    put(obs)
    put(info["state"])
    rng = np.random.default_rng(seed)
    rewards, flags = [], []
    while True:
        a = rng.uniform(-1.3, 1.3, env.action_space.shape[0]) if policy is None else policy(obs)
        obs, r, term, trunc, info = env.step(a)
        for v in (obs, r, info["state"], info["control"], info["path_increment"]):
            put(v)
        f = (term, trunc, info["goal_flag"], info["crashed"], info["solved"])
        full.update(bytes(f))
        rewards.append(r)
        flags.append(f)
        if term or trunc:
            break
    short.update(np.array(rewards).tobytes() + repr(flags).encode())
    return len(rewards), short.hexdigest()[:16], full.hexdigest()[:16], info["state"].tolist()


@pytest.mark.parametrize("env_id", sorted(REGISTERED_DIGESTS))
def test_registered_ids_give_the_recorded_episodes(env_id):
    """Each registered id gives the recorded steps, rewards and flags exactly, the recorded final state to 4.5e-16
    and the recorded digest of every value bit for bit."""
    env = gym.make(env_id).unwrapped
    p = env.problem
    theta = np.random.default_rng(5).normal(0, 0.3, p.n_params)
    for i, want in enumerate(REGISTERED_DIGESTS[env_id]):
        seed = i + 1
        policy = None if seed == 1 else (lambda o: p.network.forward(theta, o))
        steps, short, full, final = _registered_episode(env, seed, policy)
        if seed == 1 or "Goal" not in env_id:
            n, rewards, state = REGISTERED_EPISODES[(env_id, seed)]
            assert (steps, short) == (n, rewards)
            np.testing.assert_allclose(final, state, rtol=0, atol=4.5e-16)
        assert full == want


def test_ids_made_without_importing_tshc_first():
    """Gymnasium 1.x has no plugin entry points; its ``module:id`` form imports the registering module itself."""
    import subprocess
    import sys

    code = (
        "import sys, gymnasium as gym\n"
        "assert 'tshc' not in sys.modules\n"
        "env = gym.make('tshc.gym.envs:tshc/KinematicBicycle-v0')\n"
        "obs, _ = env.reset(seed=0)\n"
        "print(type(env.unwrapped).__name__, obs.shape[0])\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.split() == ["KinematicBicycleEnv", "4"]
