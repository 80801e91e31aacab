"""Gymnasium plants: TSHC (tshc.gym.plant) against stable-baselines3 SAC and PPO on MountainCarContinuous-v0.

    python benchmarks/bench_gym.py [--budget 10000] [--seeds 0,1,2] [--methods tshc,sac,ppo] [--jobs 2]
                                   [--parking] [--out FILE]

Every method and seed gets the same budget of environment steps (``--budget``). Recorded per run: ``solved`` (the
deterministic final policy reaches the flag from every one of the 10 evaluation seeds, 1000-1009, within the
env's 999 steps), evaluation seeds solved, env steps to the first training episode that reached the flag, env steps
used, and training wall time (evaluation excluded).

- TSHC: MLP-[2, 4, 1], tasks = reset seeds 0 and 1 with at most ``TSHC_MAX_STEPS`` = 200 steps each, n = 4
  candidates per iteration, adaptive sigma (sigma_max 10), no early break; an iteration runs only if even its
  worst case (every episode to max_steps) stays within the budget, so TSHC never uses more env steps than the
  others (it may use fewer: reported). The final policy is theta*. "First success" counts env steps in evaluation
  order (candidates in order, each over the tasks in order). These settings were picked among four (network
  [2, 1] or [2, 4, 1], 2 or 3 tasks, n 4 or 6, max_steps 150 or 200) on pilot seeds 100-105, not the reported ones.
- SAC and PPO: the hyper-parameters tuned for this env in rl-baselines3-zoo (hyperparams/sac.yml, ppo.yml; PPO with
  VecNormalize, as the zoo's ``normalize: true``), torch on one CPU thread.

``--jobs 2`` runs two (method, seed) jobs at a time in separate processes (TSHC evaluates in its own process).
``--parking`` adds highway-env's parking-v0 (if installed): TSHC alone, ``PARKING`` settings, 2 workers.
"""

from __future__ import annotations

import argparse
import json
import platform
import time
from concurrent.futures import ProcessPoolExecutor
from multiprocessing import get_context

import numpy as np

ENV_ID = "MountainCarContinuous-v0"
EVAL_SEEDS = tuple(range(1000, 1010))
TSHC_TRAIN_SEEDS = (0, 1)
TSHC_MAX_STEPS = 200
TSHC_N = 4
TSHC_LAYERS = (2, 4, 1)

#: rl-baselines3-zoo hyperparams/sac.yml, MountainCarContinuous-v0 ("Tuned"; its n_timesteps is 5e4).
SAC_ZOO = {
    "learning_rate": 3e-4,
    "buffer_size": 50_000,
    "batch_size": 512,
    "ent_coef": 0.1,
    "train_freq": 32,
    "gradient_steps": 32,
    "gamma": 0.9999,
    "tau": 0.01,
    "learning_starts": 0,
    "use_sde": True,
    "policy_kwargs": {"log_std_init": -3.67, "net_arch": [64, 64]},
}
#: rl-baselines3-zoo hyperparams/ppo.yml, MountainCarContinuous-v0 ("Tuned"; n_timesteps 2e4, normalize: true).
PPO_ZOO = {
    "batch_size": 256,
    "n_steps": 8,
    "gamma": 0.9999,
    "learning_rate": 7.77e-05,
    "ent_coef": 0.00429,
    "clip_range": 0.1,
    "n_epochs": 10,
    "gae_lambda": 0.9,
    "max_grad_norm": 5,
    "vf_coef": 0.19,
    "use_sde": True,
    "policy_kwargs": {"log_std_init": -3.29, "ortho_init": False},
}

#: parking-v0 (highway-env): goal spots and start headings from reset seeds 0-2, at most 60 steps (12 s) each.
PARKING = {
    "env_id": "parking-v0",
    "seeds": (0, 1, 2),
    "max_steps": 60,
    "layers": (18, 8, 2),
    # flattened Dict observation: achieved_goal, desired_goal, observation, each (x, y, vx, vy, cos h, sin h) in
    # the env's units (x, y / 100 m, v / 5 m/s): positions x10
    "obs_scale": (0.1, 0.1, 1.0, 1.0, 1.0, 1.0) * 3,
    "n": 6,
    "n_iter": 8,
    "workers": 2,
}


def _eval_problem(layers: tuple[int, ...]):
    from tshc.gym import GymProblem, GymTask
    from tshc.problem.networks import MLP

    return GymProblem(env_id=ENV_ID, tasks=tuple(GymTask(s) for s in EVAL_SEEDS), network=MLP(layers))


def tshc_job(seed: int, budget: int) -> dict:
    """TSHC until ``budget`` env steps are spent; theta* evaluated on the evaluation seeds."""
    from tshc.gym import GymEvaluator, GymProblem, GymTask, evaluate_gym
    from tshc.problem.networks import MLP
    from tshc.search.algorithm import SigmaRule, TSHCConfig, init

    problem = GymProblem(
        env_id=ENV_ID,
        tasks=tuple(GymTask(s, None, TSHC_MAX_STEPS) for s in TSHC_TRAIN_SEEDS),
        network=MLP(TSHC_LAYERS),
    )
    cfg = TSHCConfig(n_restarts=1, n_iter=1_000_000, n=TSHC_N, sigma=SigmaRule(mode="adaptive"), early_break=False)
    state = init(cfg, problem.n_params, problem.n_tasks, seed, problem.network.init_mean())
    steps, first, full_at, iters = 0, None, None, 0
    worst = TSHC_N * problem.n_tasks * TSHC_MAX_STEPS
    t0 = time.perf_counter()
    with GymEvaluator(problem, workers=1) as ev:
        while steps + worst <= budget:  # never past the budget: stop before an iteration that could exceed it
            res = ev(state.ask())
            if first is None and res.solved.any():
                flat = res.steps.ravel()
                first = steps + int(flat[: int(np.argmax(res.solved.ravel())) + 1].sum())
            steps += int(res.steps.sum())
            state.tell(res)
            iters += 1
            if full_at is None and state.full_found:
                full_at = steps
    wall = time.perf_counter() - t0
    theta = state.best[0]
    ev_res = evaluate_gym(_eval_problem(TSHC_LAYERS), theta[None], workers=1)
    return {
        "method": "tshc",
        "seed": seed,
        "env_steps": steps,
        "iterations": iters,
        "first_success_steps": first,
        "all_train_tasks_solved_steps": full_at,
        "train_tasks_solved": int(state.n_star),
        "eval_solved": int(ev_res.solved.sum()),
        "eval_mean_return": float(ev_res.ret.mean()),
        "eval_mean_steps": float(ev_res.steps.mean()),
        "solved": bool(ev_res.solved.all()),
        "wall_time_s": wall,
        "n_params": problem.n_params,
    }


def sb3_job(method: str, seed: int, budget: int) -> dict:
    """SAC or PPO (zoo hyper-parameters) for ``budget`` env steps; the deterministic policy on the eval seeds."""
    import gymnasium as gym
    import torch
    from stable_baselines3 import PPO, SAC
    from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize

    torch.set_num_threads(1)

    class Counter(gym.Wrapper):
        """Counts env steps and the step at which an episode first reached the flag (terminated)."""

        def __init__(self, env):
            super().__init__(env)
            self.steps, self.first = 0, None

        def step(self, action):
            out = self.env.step(action)
            self.steps += 1
            if out[2] and self.first is None:
                self.first = self.steps
            return out

    env = Counter(gym.make(ENV_ID))
    norm = None
    if method == "sac":
        model = SAC("MlpPolicy", env, seed=seed, device="cpu", verbose=0, **SAC_ZOO)
    elif method == "ppo":
        norm = VecNormalize(DummyVecEnv([lambda: env]), gamma=PPO_ZOO["gamma"])
        model = PPO("MlpPolicy", norm, seed=seed, device="cpu", verbose=0, **PPO_ZOO)
    else:
        raise ValueError(f"method: {method!r} is not one of tshc, sac, ppo")
    t0 = time.perf_counter()
    model.learn(total_timesteps=budget)
    wall = time.perf_counter() - t0
    if norm is not None:
        norm.training = False
    eval_env = gym.make(ENV_ID)
    solved, rets, lens = [], [], []
    for s in EVAL_SEEDS:
        obs, _ = eval_env.reset(seed=s)
        ret, n, done, ok = 0.0, 0, False, False
        while not done:
            x = norm.normalize_obs(obs) if norm is not None else obs
            a, _ = model.predict(x, deterministic=True)
            obs, r, term, trunc, _ = eval_env.step(a)
            ret, n, done, ok = ret + float(r), n + 1, term or trunc, bool(term)
        solved.append(ok)
        rets.append(ret)
        lens.append(n)
    n_params = sum(p.numel() for p in model.policy.parameters())
    return {
        "method": method,
        "seed": seed,
        "env_steps": env.steps,
        "iterations": None,
        "first_success_steps": env.first,
        "all_train_tasks_solved_steps": None,
        "train_tasks_solved": None,
        "eval_solved": int(sum(solved)),
        "eval_mean_return": float(np.mean(rets)),
        "eval_mean_steps": float(np.mean(lens)),
        "solved": all(solved),
        "wall_time_s": wall,
        "n_params": int(n_params),
    }


def run_job(job: tuple[str, int, int]) -> dict:
    method, seed, budget = job
    return tshc_job(seed, budget) if method == "tshc" else sb3_job(method, seed, budget)


def parking_job(seed: int = 0) -> dict:
    """TSHC on highway-env's parking-v0 with the fixed budget :data:`PARKING` (rollouts = episodes)."""
    import highway_env  # noqa: F401 - registers parking-v0

    from tshc.gym import (
        GymEvaluator,
        GymProblem,
        GymTask,
        gym_controller_dict,
        verify_gym_dict,
    )
    from tshc.problem.networks import MLP
    from tshc.search.algorithm import SigmaRule, TSHCConfig, init

    c = PARKING
    problem = GymProblem(
        env_id=c["env_id"],
        tasks=tuple(GymTask(s, None, c["max_steps"]) for s in c["seeds"]),
        network=MLP(c["layers"]),
        obs_scale=c["obs_scale"],
        success="info:is_success",
    )
    cfg = TSHCConfig(n_restarts=1, n_iter=c["n_iter"], n=c["n"], sigma=SigmaRule(mode="adaptive"), early_break=True)
    state = init(cfg, problem.n_params, problem.n_tasks, seed, problem.network.init_mean())
    rollouts, steps, first, full_at, best_n = 0, 0, None, None, []
    t0 = time.perf_counter()
    with GymEvaluator(problem, workers=c["workers"]) as ev:
        while not state.done:
            res = ev(state.ask())
            if first is None and res.solved.any():
                first = rollouts + int(np.argmax(res.solved.ravel())) + 1
            rollouts += res.solved.size
            steps += int(res.steps.sum())
            rec = state.tell(res)
            best_n.append(rec.n_tasks_star)
            if full_at is None and state.full_found:
                full_at = rollouts
    wall = time.perf_counter() - t0
    theta = state.best[0]
    t1 = time.perf_counter()
    doc = gym_controller_dict(problem, theta)
    issues = verify_gym_dict(doc)
    return {
        "method": "tshc",
        "env_id": c["env_id"],
        "seed": seed,
        "settings": {k: list(v) if isinstance(v, tuple) else v for k, v in c.items()},
        "iterations": len(best_n),
        "rollouts": rollouts,
        "env_steps": steps,
        "env_steps_per_s": steps / wall,
        "first_success_rollouts": first,
        "all_tasks_solved_rollouts": full_at,
        "n_tasks_star_per_iteration": best_n,
        "tasks_solved": int(sum(t["result"]["solved"] for t in doc["tasks"])),
        "wall_time_s": wall,
        "certificate_s": time.perf_counter() - t1,
        "certificate_verify_ok": not issues,
    }


def machine() -> dict:
    cpu = platform.processor()
    try:
        with open("/proc/cpuinfo", encoding="utf-8") as f:
            cpu = next(ln.split(":", 1)[1].strip() for ln in f if ln.startswith("model name"))
    except (OSError, StopIteration):
        pass
    import os

    return {"cpu": cpu, "cpu_count": os.cpu_count(), "python": platform.python_version()}


def table(rows: list[dict]) -> str:
    out = [
        "| method | seed | solved (10 eval seeds) | env steps to first success | env steps used | wall time |",
        "|---|---|---|---|---|---|",
    ]
    for r in rows:
        first = r["first_success_steps"]
        out.append(
            f"| {r['method']} | {r['seed']} | {'yes' if r['solved'] else 'no'} ({r['eval_solved']}/10) | "
            f"{first if first is not None else 'never'} | {r['env_steps']} | {r['wall_time_s']:.1f} s |"
        )
    return "\n".join(out)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--budget", type=int, default=10_000, help="env steps per method and seed")
    ap.add_argument("--seeds", default="0,1,2")
    ap.add_argument("--methods", default="tshc,sac,ppo")
    ap.add_argument("--jobs", type=int, default=2, help="(method, seed) jobs run at a time")
    ap.add_argument("--parking", action="store_true", help="add the highway-env parking-v0 row (TSHC)")
    ap.add_argument("--out", default=None, help="write the results as JSON here")
    args = ap.parse_args()
    seeds = [int(s) for s in args.seeds.split(",")]
    methods = args.methods.split(",")
    # longest first, so that two job slots finish together
    order = {"sac": 0, "ppo": 1, "tshc": 2}
    jobs = sorted(((m, s, args.budget) for m in methods for s in seeds), key=lambda j: (order.get(j[0], 9), j[1]))
    t0 = time.perf_counter()
    if args.jobs > 1:
        with ProcessPoolExecutor(max_workers=args.jobs, mp_context=get_context("spawn")) as pool:
            rows = list(pool.map(run_job, jobs))
    else:
        rows = [run_job(j) for j in jobs]
    rows.sort(key=lambda r: (methods.index(r["method"]), r["seed"]))
    doc = {"env_id": ENV_ID, "budget": args.budget, "rows": rows, "machine": machine(), "jobs": args.jobs}
    doc["mountaincar_wall_s"] = time.perf_counter() - t0
    print(table(rows), flush=True)
    print(f"MountainCarContinuous part: {doc['mountaincar_wall_s']:.0f} s", flush=True)
    if args.parking:
        try:
            import highway_env  # noqa: F401
        except ImportError as e:
            doc["parking"] = {"error": f"highway-env is not installed ({e})"}
        else:
            doc["parking"] = parking_job()
        print(json.dumps(doc["parking"]), flush=True)
    doc["total_wall_s"] = time.perf_counter() - t0
    if args.out:
        with open(args.out, "w", encoding="utf-8") as f:
            json.dump(doc, f, indent=1)
    print(f"total: {doc['total_wall_s']:.0f} s")


if __name__ == "__main__":
    main()
