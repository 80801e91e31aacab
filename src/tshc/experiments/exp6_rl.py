"""Experiment 6, RL side: SAC + hindsight experience replay on the parking goal env, under TSHC's wall-time budget.

For a parking scenario (:data:`tshc.experiments.exp6.SCENARIOS`) SB3's SAC with a ``HerReplayBuffer`` (the
Experiment 1 settings, :data:`tshc.baselines.sb3.HYPERPARAMS` ``sac_her``) trains on
:class:`tshc.gym.envs.ParkingGoalEnv`, which draws one start pose of the scenario's task set per episode, for
``budget_s`` seconds of wall time per seed (the budget TSHC gets per scenario). Then the deterministic policy
drives the car from every start pose of the task set (default 5 x 5 x 3 = 75) and each episode is judged by the
certificate's test: within 0.1 m, 1 deg and 0.1 m/s of the parked pose for ``t_goal`` consecutive steps, no
contact with an obstacle (semantics §10). The evaluation runs outside the budget.

Needs the ``baselines`` extra (torch, stable-baselines3); this module imports them only inside the functions.
"""

from __future__ import annotations

import os
import time
from typing import Any

import numpy as np

from tshc.experiments import exp6
from tshc.files import validate
from tshc.files.runfiles import announcer, machine_info, prepare_out, write_json
from tshc.problem import Problem, parking

INSTALL_HINT = "pip install 'tshc[baselines]'"
#: the baselines extra: import name -> distribution name
EXTRA = {"gymnasium": "gymnasium", "stable_baselines3": "stable-baselines3", "torch": "torch"}
SCENARIOS = tuple(exp6.SCENARIOS)
#: the collision test of the training and evaluation envs (the numba copy of the reference functions)
COLLISION = "numba"


def missing_extra() -> list[str]:
    """The packages of the ``baselines`` extra that cannot be imported (empty when all are there)."""
    import importlib.util

    return [dist for mod, dist in EXTRA.items() if importlib.util.find_spec(mod) is None]


def _check_scenario(scenario: str) -> None:
    if scenario not in SCENARIOS:
        raise ValueError(f"scenario: {scenario!r} is not one of {', '.join(SCENARIOS)}")


def evaluate_all(model: Any, problem: Problem, collision: str = COLLISION) -> list[dict]:
    """The deterministic policy of ``model`` from every start pose of ``problem``: per task solved (the exact
    test), crashed, steps. The episodes run side by side, one batched policy call per time step."""
    from tshc.gym.envs import ParkingGoalEnv

    envs = [ParkingGoalEnv(problem, task_index=k, collision=collision) for k in range(problem.n_tasks)]
    obs = [env.reset(seed=k)[0] for k, env in enumerate(envs)]
    rows: list[dict | None] = [None] * len(envs)
    active = list(range(len(envs)))
    while active:
        batch = {key: np.stack([obs[k][key] for k in active]) for key in obs[active[0]]}
        actions, _ = model.predict(batch, deterministic=True)
        still = []
        for a, k in zip(actions, active, strict=True):
            o, _r, term, trunc, info = envs[k].step(a)
            obs[k] = o
            if term or trunc:
                rows[k] = {
                    "task": k,
                    "start": list(problem.tasks[k].start),
                    "solved": bool(info["is_success"]),
                    "crashed": bool(info["crashed"]),
                    "steps": int(info["steps"]),
                    "final_state": [float(v) for v in info["state"]],
                }
            else:
                still.append(k)
        active = still
    return [r for r in rows if r is not None]


def run_seed(problem: Problem, seed: int, budget_s: float, torch_threads: int = 1) -> dict:
    """Train SAC+HER on ``problem`` for ``budget_s`` s of wall time with ``seed``, then evaluate every start pose."""
    from tshc.baselines import sb3
    from tshc.gym.envs import ParkingGoalEnv

    env = ParkingGoalEnv(problem, collision=COLLISION)
    env.reset(seed=seed)
    tr = sb3.train_wall_budget("sac_her", env, seed, budget_s, torch_threads=torch_threads)
    t0 = time.perf_counter()
    rows = evaluate_all(tr["model"], problem)
    eval_s = time.perf_counter() - t0
    n = problem.n_tasks
    solved = sum(r["solved"] for r in rows)
    crashed = sum(r["crashed"] for r in rows)
    return {
        "seed": seed,
        "tasks": n,
        "succeeded": solved,
        "success_fraction": solved / n,
        "collisions": crashed,
        "timeouts": n - solved - crashed,
        "env_steps": tr["env_steps"],
        "train_episodes": tr["episodes"],
        "train_episodes_solved": tr["episodes_solved"],
        "wall_time_s": tr["wall_time_s"],
        "eval_time_s": eval_s,
        "n_params": tr["n_params"],
        "n_params_trained": tr["n_params_trained"],
        "per_task": rows,
    }


def reproduce(
    out_dir: str | os.PathLike,
    seeds: tuple[int, ...] | list[int] = (0, 1, 2),
    budget_s: float = 1800.0,
    scenarios: tuple[str, ...] = SCENARIOS,
    nx: int = 5,
    ny: int = 5,
    t_max: int = exp6.T_MAX,
    overwrite: bool = False,
    quiet: bool = False,
    torch_threads: int = 1,
    aisle: float = parking.AISLE,
) -> dict:
    """Per scenario and seed: SAC+HER for ``budget_s`` s, then the exact test from every start pose (``aisle``: the
    parallel slot's aisle width, m). Writes ``summary.json`` (per scenario and seed: start poses succeeded,
    collisions, env steps, wall time, per task)."""
    seeds = list(seeds)
    if not seeds or any(not isinstance(s, int) or isinstance(s, bool) or s < 0 for s in seeds):
        raise ValueError(f"seeds: {seeds!r} must be a non-empty list of integers >= 0")
    validate.number(budget_s, "budget_s", lo=0, lo_open=True)  # seconds
    aisle = parking.check_aisle(aisle)
    if not scenarios:
        raise ValueError(f"scenarios: needs at least one of {', '.join(SCENARIOS)}")
    for name in scenarios:
        _check_scenario(name)
    missing = missing_extra()
    if missing:
        raise RuntimeError(f"exp6-rl needs {', '.join(missing)} (the baselines extra): {INSTALL_HINT}")
    out = prepare_out(out_dir, overwrite, marker="summary.json")
    say = announcer(quiet)
    from tshc.baselines import sb3

    summary: dict[str, Any] = {
        "experiment": "exp6-rl",
        "method": "sac_her",
        "hyperparams": sb3.HYPERPARAMS["sac_her"],
        "budget_s": float(budget_s),
        "seeds": seeds,
        "collision_test": COLLISION,
        "aisle_m": float(aisle),  # the parallel slot's
        "scenarios": {},
    }
    for name in scenarios:
        problem = exp6.build_problem(name, nx=nx, ny=ny, t_max=t_max, aisle=aisle)
        runs = []
        for seed in seeds:
            say(f"exp6-rl {name} seed {seed}: SAC+HER for {budget_s:.0f} s on {problem.n_tasks} start poses")
            r = run_seed(problem, seed, budget_s, torch_threads=torch_threads)
            runs.append(r)
            summary["scenarios"][name] = {"tasks": problem.n_tasks, "t_max": t_max, "runs": runs}
            write_json(out / "summary.json", {**summary, "finished": False})  # a record of the seeds done so far
            say(
                f"exp6-rl {name} seed {seed}: {r['succeeded']}/{r['tasks']} start poses succeeded, "
                f"{r['collisions']} collisions, {r['env_steps']} env steps in {r['wall_time_s']:.0f} s"
            )
        summary["scenarios"][name] = {
            "tasks": problem.n_tasks,
            "t_max": t_max,
            "runs": runs,
            "succeeded_mean": float(np.mean([r["succeeded"] for r in runs])),
        }
    summary["machine"] = machine_info()
    summary["finished"] = True
    write_json(out / "summary.json", summary)
    return summary
