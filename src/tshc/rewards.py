"""Sparse rewards, goal flags and the task-solved indicator F (paper eqs. 1-3, SPEC 2 steps 6-9).

The reward is a replaceable piece: a reward kind has a code the kernels switch on. ``sparse`` is the paper's
preferred eq. (3): -1 per step, -inf on a crash.
"""

from __future__ import annotations

import math

REWARD_KINDS = ("sparse",)
REWARD_SPARSE = 0


def wrap_angle(a: float) -> float:
    """Wrap to (-pi, pi]."""
    w = math.remainder(a, 2.0 * math.pi)
    return w if w > -math.pi else w + 2.0 * math.pi


def bicycle_goal_flag(z, goal, tol: dict) -> bool:
    """Eq. (1) with non-strict comparisons (SPEC 2 step 8) and the heading error wrapped."""
    e_d = math.hypot(z[0] - goal[0], z[1] - goal[1])
    e_psi = abs(wrap_angle(z[2] - goal[2]))
    e_v = abs(z[3] - goal[3])
    return e_d <= tol["distance"] and e_psi <= tol["heading"] and e_v <= tol["speed"]


def cartpole_goal_flag(z, tol: dict) -> bool:
    """Pole upright: ``|wrap(theta)| <= angle`` (SPEC 7), non-strict like eq. (1) in SPEC 2."""
    return abs(wrap_angle(z[2])) <= tol["angle"]


def cartpole_crash_flag(z, track_limit: float) -> bool:
    """Crash on a non-finite state or on the cart leaving the track ``|x| <= track_limit``."""
    return not all(math.isfinite(c) for c in z) or abs(z[0]) > track_limit


def goal_flag(model_name: str, z, goal, tol: dict) -> bool:
    """The model's goal flag: eq. (1) for the bicycle, the upright pole for the cart-pole."""
    return cartpole_goal_flag(z, tol) if model_name == "cartpole" else bicycle_goal_flag(z, goal, tol)


def crash_flag(z, workspace=None) -> bool:
    """Crash on a non-finite state or on leaving the optional rectangle ``(x_min, x_max, y_min, y_max)``."""
    if not all(math.isfinite(c) for c in z):
        return True
    if workspace is not None:
        x, y = z[0], z[1]
        return not (workspace[0] <= x <= workspace[1] and workspace[2] <= y <= workspace[3])
    return False


def sparse_reward(crashed: bool) -> float:
    """Eq. (3): ``-inf`` on a crash, else ``-1``."""
    return -math.inf if crashed else -1.0


class GoalCounter:
    """Eq. (2): F = 1 once the last ``t_goal`` goal flags are all 1."""

    def __init__(self, t_goal: int) -> None:
        self.t_goal = t_goal
        self.run = 0

    def update(self, flag: bool) -> bool:
        self.run = self.run + 1 if flag else 0
        return self.run >= self.t_goal
