"""Sparse rewards, goal flags and the task-solved indicator F (paper eqs. 1-3, semantics §2 steps 6-9).

The reward is a replaceable piece: a reward kind has a code the kernels switch on. ``sparse`` is the paper's
preferred eq. (3): -1 per step, -inf on a crash. ``rich`` is eq. (rt_rich) of Sect. III-D (steps 29-31): minus a
weighted sum of squared errors between the state after the step and a reference, -inf on a crash. The reference is
the task's goal state (constant over the episode: tshc has no reference trajectory), the heading (cart-pole: pole
angle) error is wrapped to (-pi, pi] as in eq. (1), and the weights ``alpha`` (one per state component, SI units:
1/m^2, 1/m^2, 1/rad^2, s^2/m^2 for the bicycle) default to 1.
"""

from __future__ import annotations

import math

REWARD_KINDS = ("sparse", "rich")
REWARD_SPARSE, REWARD_RICH = 0, 1
#: default alpha of eq. (rt_rich), one weight per state component
RICH_WEIGHTS_DEFAULT = (1.0, 1.0, 1.0, 1.0)


def wrap_angle(a: float) -> float:
    """Wrap to (-pi, pi]."""
    w = math.remainder(a, 2.0 * math.pi)
    return w if w > -math.pi else w + 2.0 * math.pi


def bicycle_goal_flag(z, goal, tol: dict) -> bool:
    """Eq. (1) with non-strict comparisons (semantics §2 step 8) and the heading error wrapped."""
    e_d = math.hypot(z[0] - goal[0], z[1] - goal[1])
    e_psi = abs(wrap_angle(z[2] - goal[2]))
    e_v = abs(z[3] - goal[3])
    return e_d <= tol["distance"] and e_psi <= tol["heading"] and e_v <= tol["speed"]


def cartpole_goal_flag(z, tol: dict) -> bool:
    """Pole upright: ``|wrap(theta)| <= angle`` (semantics §7), non-strict like eq. (1) in semantics §2."""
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


def rich_reward(crashed: bool, z, z_ref, weights) -> float:
    """Eq. (rt_rich): ``-inf`` on a crash, else ``-sum_l alpha_l (z(l) - z_ref(l))^2`` with the angle (index 2)
    error wrapped to (-pi, pi]; summed in index order (the kernels' order)."""
    if crashed:
        return -math.inf
    e = [z[0] - z_ref[0], z[1] - z_ref[1], wrap_angle(z[2] - z_ref[2]), z[3] - z_ref[3]]
    acc = 0.0
    for a, el in zip(weights, e, strict=True):
        acc += a * (el * el)
    return -acc


class GoalCounter:
    """Eq. (2): F = 1 once the last ``t_goal`` goal flags are all 1."""

    def __init__(self, t_goal: int) -> None:
        self.t_goal = t_goal
        self.run = 0

    def update(self, flag: bool) -> bool:
        self.run = self.run + 1 if flag else 0
        return self.run >= self.t_goal
