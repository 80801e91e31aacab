"""Task sets shared by an experiment and the Gymnasium envs, defined once.

Experiment 1 (paper Sect. IV-A): one sparse task, z0 = (0, 0, 0, 0) -> (20 m, 0, pi/4, 0), ts = 0.1 s, a spatial VVC
and at most 100 steps. The paper gives no tolerances, VVC radius or feature scales; ours are waypoint tolerances
(2 m, 20 deg, 5 km/h), R_v = 20 m and scales (20 m, 20 m, pi/8, 10 km/h), chosen as docs/experiments.md explains.
"""

from __future__ import annotations

import math

from tshc.plants.bicycle import BicycleParams
from tshc.problem import Problem
from tshc.problem.constraints import KMH, VVC
from tshc.problem.features import Features
from tshc.problem.networks import MLP
from tshc.problem.tasks import Task, TaskSet, bicycle_tolerance

EXP1_START = (0.0, 0.0, 0.0, 0.0)
EXP1_GOAL = (20.0, 0.0, math.pi / 4, 0.0)  # x [m], y [m], psi [rad], v [m/s]
EXP1_T_MAX = 100
EXP1_TS = 0.1
EXP1_LAYERS = (4, 64, 64, 2)
EXP1_TOLERANCE = {"eps_d": 2.0, "eps_psi_deg": 20.0, "eps_v_kmh": 5.0}  # m, deg, km/h
EXP1_VVC_RADIUS = 20.0
EXP1_SCALE = (20.0, 20.0, math.pi / 8, 10.0 * KMH)  # sx [m], sy [m], spsi [rad], sv [m/s]


def exp1_problem(
    tolerance: dict | None = None, layers: tuple[int, ...] = EXP1_LAYERS, t_max: int | None = None
) -> Problem:
    """The Experiment 1 problem: ``goal_delta`` features, MLP-[4, 64, 64, 2] (4610 parameters, Table I).

    ``tolerance`` (a task tolerance dict, ``tshc.problem.tasks.bicycle_tolerance``) and ``layers`` / ``t_max`` override
    ours.
    """
    tol = bicycle_tolerance(**EXP1_TOLERANCE) if tolerance is None else tolerance
    task = Task(
        start=EXP1_START, goal=EXP1_GOAL, tolerance=tol, t_max=EXP1_T_MAX if t_max is None else int(t_max), t_goal=1
    )
    return Problem(
        tasks=TaskSet([task]),
        network=MLP(tuple(layers)),
        features=Features(name="goal_delta", scale=EXP1_SCALE),
        model=BicycleParams(ts=EXP1_TS),
        vvc=VVC(kind="spatial", radius=EXP1_VVC_RADIUS),
    )
