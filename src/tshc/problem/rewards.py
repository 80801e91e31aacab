"""Sparse rewards and the task-solved indicator F (paper eqs. 2-3, semantics §2 steps 6-9).

The reward is a replaceable piece: a reward kind has a code the kernels switch on. ``sparse`` is the paper's
preferred eq. (3): -1 per step, -inf on a crash. ``rich`` is eq. (rt_rich) of Sect. III-D (steps 29-31): minus a
weighted sum of squared errors between the state after the step and a reference, -inf on a crash. The reference is
the task's goal state (constant over the episode: tshc has no reference trajectory), each angle error of the plant
is wrapped as in eq. (1), and the weights ``alpha`` (one per state component, SI units: 1/m^2, 1/m^2, 1/rad^2,
s^2/m^2 for the bicycle) default to 1. The plant's own goal and crash tests, and the rich reward step by step, are
in :mod:`tshc.engine.reference`.
"""

from __future__ import annotations

import math

REWARD_KINDS = ("sparse", "rich")
REWARD_SPARSE, REWARD_RICH = 0, 1
#: default alpha of eq. (rt_rich), one weight per state component
RICH_WEIGHTS_DEFAULT = (1.0, 1.0, 1.0, 1.0)


def wrap_angle(a: float) -> float:
    """Wrap to (-pi, pi] with ``math.remainder`` (exact).

    The plant functions wrap with :func:`tshc.plants.wrap` into [-pi, pi) (what the kernels compile). This one
    is kept where the half-open end decides a result: a heading of exactly pi (180 deg) belongs to the trained
    half [0, pi] of a mirrored controller (``Controller.plan``), to the goal branch (-pi, pi] of
    ``Controller.wrap_goal`` and sorts last by heading (``tshc.search.partition``); and the start-pose and
    reached-goal distances of partition dispatch use it bit for bit like the exported C dispatcher, whose
    ``remainder`` it is."""
    w = math.remainder(a, 2.0 * math.pi)
    return w if w > -math.pi else w + 2.0 * math.pi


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
