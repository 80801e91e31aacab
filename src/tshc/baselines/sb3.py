"""PPO, DDPG and SAC+HER from stable-baselines3 on a tshc Gymnasium env, under a budget of full rollouts.

Needs the ``baselines`` extra (``pip install tshc[baselines]``: gymnasium, stable-baselines3, torch). This is the
only module of tshc that imports torch; nothing in the core imports it.

Every method trains on the env wrapped in :class:`EpisodeRecorder`, which records each training episode's (x, y)
path and whether it reached the goal (F = 1, semantics §2 step 9); :class:`BudgetCallback` stops ``learn`` after
``budget`` complete episodes or at the end of the first solved one. A "rollout" is one episode of at most
``t_max`` steps, as in the paper's Experiment 1 (1000 rollouts for every method).

Hyper-parameters (:data:`HYPERPARAMS`): PPO as in the PPO paper's Table 3 (MuJoCo); DDPG with the paper's OU
exploration noise (theta 0.15, sigma 0.2, unit time step: the Euler form the paper writes) and SB3's other
defaults; SAC with SB3's defaults and hindsight experience replay ("future" strategy, 4 sampled goals). All
networks are MLPs with two hidden layers of 64 units (tanh for PPO and both DDPG networks, as in Experiment 1;
SB3's ReLU for SAC).
"""

from __future__ import annotations

import time
from typing import Any

import gymnasium as gym
import numpy as np
import torch
from stable_baselines3 import DDPG, PPO, SAC, HerReplayBuffer
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.noise import OrnsteinUhlenbeckActionNoise

from tshc.files import validate
from tshc.problem import Problem

METHODS = ("ppo", "ddpg", "sac_her")


def tshc_env(env: gym.Env) -> Any:
    """The tshc environment inside ``env`` (``tshc.gym.envs``: one task of a problem, with ``problem``, ``task``,
    ``task_index``); ValueError naming ``env`` for any other environment."""
    base = env.unwrapped
    if not isinstance(getattr(base, "problem", None), Problem):
        raise ValueError(f"env: {type(base).__name__} is not a tshc.gym.envs environment (it holds no tshc Problem)")
    return base


HYPERPARAMS: dict[str, dict[str, Any]] = {
    # Schulman et al. 2017, Table 3 (MuJoCo, 1M steps): horizon 2048, Adam 3e-4, 10 epochs, minibatch 64,
    # gamma 0.99, GAE lambda 0.95; clipping epsilon 0.2 (Sect. 6.1); Gaussian policy, state-independent log-std.
    "ppo": {
        "n_steps": 2048,
        "learning_rate": 3e-4,
        "n_epochs": 10,
        "batch_size": 64,
        "gamma": 0.99,
        "gae_lambda": 0.95,
        "clip_range": 0.2,
        "net_arch": {"pi": [64, 64], "vf": [64, 64]},
        "activation": "tanh",
    },
    # Lillicrap et al. 2016 exploration: Ornstein-Uhlenbeck noise theta 0.15, sigma 0.2 (dt = 1, the paper's
    # a_t = mu (1 - theta) + sigma eps form). SB3 defaults otherwise (lr 1e-3, batch 256, tau 0.005, gamma 0.99).
    "ddpg": {
        "ou_theta": 0.15,
        "ou_sigma": 0.2,
        "ou_dt": 1.0,
        "net_arch": [64, 64],
        "activation": "tanh",
    },
    # Haarnoja et al. 2018 via SB3 defaults (lr 3e-4, batch 256, tau 0.005, gamma 0.99, automatic entropy);
    # Andrychowicz et al. 2017 HER: 'future' goals, 4 relabelled goals per transition.
    "sac_her": {
        "n_sampled_goal": 4,
        "goal_selection_strategy": "future",
        "net_arch": [64, 64],
    },
}


class EpisodeRecorder(gym.Wrapper):
    """Counts and records training episodes: (x, y) per step, solved or not, time to the first solved one."""

    def __init__(self, env: gym.Env) -> None:
        super().__init__(env)
        self.paths: list[np.ndarray] = []
        self.solved: list[bool] = []
        self.first_solved: int | None = None  # 1-based episode number
        self.first_solved_time: float | None = None
        self.t0 = time.perf_counter()
        self._cur: list[tuple[float, float]] = []

    @property
    def n_episodes(self) -> int:
        return len(self.solved)

    def reset(self, **kwargs):
        obs, info = self.env.reset(**kwargs)
        z = info["state"]
        self._cur = [(float(z[0]), float(z[1]))]
        return obs, info

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(action)
        z = info["state"]
        self._cur.append((float(z[0]), float(z[1])))
        if terminated or truncated:
            self.paths.append(np.asarray(self._cur, dtype=np.float32))
            self.solved.append(bool(info["solved"]))
            if info["solved"] and self.first_solved is None:
                self.first_solved = self.n_episodes
                self.first_solved_time = time.perf_counter() - self.t0
        return obs, reward, terminated, truncated, info


class BudgetCallback(BaseCallback):
    """Stops ``learn`` once ``budget`` episodes are complete or one has been solved."""

    def __init__(self, recorder: EpisodeRecorder, budget: int) -> None:
        super().__init__()
        self.recorder = recorder
        self.budget = budget

    def _on_step(self) -> bool:
        r = self.recorder
        return r.n_episodes < self.budget and r.first_solved is None


class WallTimeCallback(BaseCallback):
    """Stops ``learn`` once ``budget_s`` seconds of wall time have passed since training started (checked after
    every environment step, so the overshoot is one step and its gradient update)."""

    def __init__(self, budget_s: float) -> None:
        super().__init__()
        self.budget_s = float(budget_s)
        self.t0 = time.perf_counter()

    def _on_training_start(self) -> None:
        self.t0 = time.perf_counter()

    def _on_step(self) -> bool:
        return time.perf_counter() - self.t0 < self.budget_s


def train_wall_budget(method: str, env: gym.Env, seed: int, budget_s: float, torch_threads: int = 1) -> dict:
    """Train ``method`` on ``env`` (wrapped in :class:`EpisodeRecorder`) until ``budget_s`` seconds of wall time
    are spent; no early stop on a solved episode. SAC+HER starts its gradient steps after ``t_max`` steps (SB3's
    default of 100 unless the episodes are longer), so that the replay buffer holds a finished episode.

    Returns the model, env_steps (environment steps trained), episodes (complete training episodes),
    episodes_solved, wall_time_s (``learn`` only) and the parameter counts.
    """
    validate.number(budget_s, "budget_s", lo=0, lo_open=True)  # seconds
    torch.set_num_threads(torch_threads)
    base = tshc_env(env)
    t_max = max(int(t.t_max) for t in base.problem.tasks)
    rec = EpisodeRecorder(env)
    model = make_model(method, rec, seed, t_max)
    if method == "sac_her":
        # HER samples from finished episodes only: the first gradient step waits for t_max steps of random actions
        model.learning_starts = max(int(model.learning_starts), t_max)
    params = count_params(model)
    t0 = time.perf_counter()
    model.learn(total_timesteps=10**12, callback=WallTimeCallback(budget_s))
    wall = time.perf_counter() - t0
    return {
        "model": model,
        "env_steps": int(model.num_timesteps),
        "episodes": rec.n_episodes,
        "episodes_solved": int(sum(rec.solved)),
        "wall_time_s": wall,
        "n_params": params["kept"],
        "n_params_trained": params["trained"],
    }


def count_params(model: Any) -> dict[str, int]:
    """Scalar parameters of every network the method keeps (``kept``: targets included, as the paper's Table I)
    and of those trained by gradient (``trained``: targets excluded); SAC's entropy coefficient counts as one."""
    kept = trained = 0
    for name, p in model.policy.named_parameters():
        kept += p.numel()
        if "_target" not in name:
            trained += p.numel()
    log_ent = getattr(model, "log_ent_coef", None)
    if isinstance(log_ent, torch.Tensor):
        kept += log_ent.numel()
        trained += log_ent.numel()
    return {"kept": int(kept), "trained": int(trained)}


def _activation(name: str):
    return {"tanh": torch.nn.Tanh, "relu": torch.nn.ReLU}[name]


def make_model(method: str, env: gym.Env, seed: int, t_max: int) -> Any:
    """The SB3 model of ``method`` on ``env`` with :data:`HYPERPARAMS`."""
    if method not in METHODS:
        raise ValueError(f"method: {method!r} is not one of {', '.join(METHODS)}")
    hp = HYPERPARAMS[method]
    if method == "ppo":
        return PPO(
            "MlpPolicy",
            env,
            n_steps=hp["n_steps"],
            learning_rate=hp["learning_rate"],
            n_epochs=hp["n_epochs"],
            batch_size=hp["batch_size"],
            gamma=hp["gamma"],
            gae_lambda=hp["gae_lambda"],
            clip_range=hp["clip_range"],
            policy_kwargs={"net_arch": hp["net_arch"], "activation_fn": _activation(hp["activation"])},
            seed=seed,
            device="cpu",
            verbose=0,
        )
    act_shape = env.action_space.shape
    assert act_shape is not None  # a Box action space
    n_act = act_shape[0]
    if method == "ddpg":
        noise = OrnsteinUhlenbeckActionNoise(
            mean=np.zeros(n_act), sigma=hp["ou_sigma"] * np.ones(n_act), theta=hp["ou_theta"], dt=hp["ou_dt"]
        )
        return DDPG(
            "MlpPolicy",
            env,
            action_noise=noise,
            policy_kwargs={"net_arch": hp["net_arch"], "activation_fn": _activation(hp["activation"])},
            seed=seed,
            device="cpu",
            verbose=0,
        )
    return SAC(
        "MultiInputPolicy",
        env,
        replay_buffer_class=HerReplayBuffer,
        replay_buffer_kwargs={
            "n_sampled_goal": hp["n_sampled_goal"],
            "goal_selection_strategy": hp["goal_selection_strategy"],
        },
        policy_kwargs={"net_arch": hp["net_arch"]},
        seed=seed,
        device="cpu",
        verbose=0,
    )


def run(method: str, env: gym.Env, seed: int, budget: int, torch_threads: int = 1) -> dict:
    """Train ``method`` on ``env`` for at most ``budget`` episodes; stop at the first solved one.

    Returns solved, rollouts (episodes run), rollouts_to_solve, wall_time_s (learn only), wall_time_to_solve_s,
    the parameter counts, the recorded paths, and whether the final deterministic policy solves the task.
    """
    if not (isinstance(budget, int) and budget >= 1):
        raise ValueError(f"budget: {budget!r} must be an integer >= 1 (rollouts)")
    torch.set_num_threads(torch_threads)
    base = tshc_env(env)
    t_max = int(base.task.t_max)
    rec = EpisodeRecorder(env)
    model = make_model(method, rec, seed, t_max)
    params = count_params(model)
    rec.t0 = time.perf_counter()
    model.learn(total_timesteps=budget * t_max + 1, callback=BudgetCallback(rec, budget))
    wall = time.perf_counter() - rec.t0
    # the final deterministic policy, one extra rollout outside the budget (not counted, not recorded)
    eval_env = base.__class__(base.problem, base.task_index)
    obs, _ = eval_env.reset()
    final_solved = False
    for _ in range(t_max):
        action, _ = model.predict(obs, deterministic=True)
        obs, _r, term, trunc, info = eval_env.step(action)
        if term or trunc:
            final_solved = bool(info["solved"])
            break
    return {
        "solved": rec.first_solved is not None,
        "rollouts": rec.n_episodes,
        "rollouts_to_solve": rec.first_solved,
        "wall_time_s": wall,
        "wall_time_to_solve_s": rec.first_solved_time,
        "n_params": params["kept"],
        "n_params_trained": params["trained"],
        "final_policy_solves": final_solved,
        "paths": rec.paths,
        "solved_mask": rec.solved,
    }
