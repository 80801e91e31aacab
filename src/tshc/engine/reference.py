"""Plain-Python rollout of one controller on one task, straight from SPEC 2 (slow, readable, for tests)."""

from __future__ import annotations

import math

import numpy as np

from tshc.models import cartpole
from tshc.models.bicycle import reference_step
from tshc.problem import Problem
from tshc.rewards import (
    GoalCounter,
    bicycle_goal_flag,
    cartpole_crash_flag,
    cartpole_goal_flag,
    crash_flag,
    rich_reward,
    sparse_reward,
)


def rollout(problem: Problem, theta: np.ndarray, task_index: int, record: bool = False) -> dict:
    """Simulate task ``task_index`` with parameters ``theta``; returns solved, steps, P, J, final state.

    With ``record`` the dict also holds ``states`` [steps+1, 4] and ``controls`` [steps, 2] (applied v, delta;
    for the cart-pole [steps, 1], the force). The cart-pole has no path length: P stays 0.
    """
    task = problem.tasks[task_index]
    net, feats = problem.network, problem.features
    z = task.start
    delta_prev, u_prev_steer = 0.0, 0.0
    counter = GoalCounter(task.t_goal)
    P = J = 0.0
    solved, steps = False, 0
    states, controls = [z], []
    net_state = net.initial_state()  # Alg. 1 step 11: recurrent state reset at the task start
    rich = problem.reward == "rich"
    for _t in range(task.t_max):
        s = feats(z, task.goal, u_prev_steer)  # step 1
        u, net_state = net.step(theta, s, net_state)  # step 2
        if problem.model_name == "cartpole":
            z, force = cartpole.reference_step(z, u, problem.model)
            dp, control = 0.0, (force,)
            crashed = cartpole_crash_flag(z, problem.model.track_limit)
            goal_flag = None if crashed else cartpole_goal_flag(z, task.tolerance)
        else:
            z, delta_prev, v_t, dp = reference_step(z, delta_prev, u, task.goal, problem.model, problem.vvc)
            u_prev_steer = float(u[1])
            control = (v_t, delta_prev)
            crashed = crash_flag(z, task.workspace)  # step 7
            goal_flag = None if crashed else bicycle_goal_flag(z, task.goal, task.tolerance)
        steps += 1
        P += dp  # step 6
        J += rich_reward(crashed, z, task.goal, problem.rich_weights) if rich else sparse_reward(crashed)
        if record:
            states.append(z)
            controls.append(control)
        if crashed:
            break
        if counter.update(goal_flag):  # steps 8-9
            solved = True
            break
    out = {
        "solved": solved,
        "steps": steps,
        "path_length": P,
        "ret": J if not math.isnan(J) else -math.inf,
        "final_state": list(z),
    }
    if record:
        out["states"] = np.array(states)
        out["controls"] = np.array(controls)
    return out
