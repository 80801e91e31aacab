"""A training problem: model, VVC, features, network, reward and task set, validated together.

``Problem.pack()`` turns it into the plain arrays the rollout kernels read (no Python objects in the hot path).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np

from tshc.constraints import VVC
from tshc.features import Features
from tshc.models import bicycle
from tshc.models.bicycle import BicycleParams
from tshc.networks import MLP
from tshc.rewards import REWARD_KINDS
from tshc.tasks import TaskSet

MODELS = ("kinematic_bicycle",)


class Packed(NamedTuple):
    """Kernel view of a problem: model vector, feature code and scale, layer sizes, task arrays."""

    mp: np.ndarray  # float64 [13], layout tshc.models.bicycle.P_*
    fcode: int
    fscale: np.ndarray  # float64 [n_scale]
    layers: np.ndarray  # int64 [n_layers]
    start: np.ndarray  # float64 [T, 4]
    goal: np.ndarray  # float64 [T, 4]
    tol: np.ndarray  # float64 [T, 3]: distance, heading, speed
    t_max: np.ndarray  # int64 [T]
    t_goal: np.ndarray  # int64 [T]
    workspace: np.ndarray  # float64 [T, 4]: x_min, x_max, y_min, y_max (+-inf when absent)
    reward: int


@dataclass(frozen=True)
class Problem:
    """Everything Algorithm 1 takes as input except its own hyper-parameters (Alg. 1 step 1)."""

    tasks: TaskSet
    network: MLP = field(default_factory=lambda: MLP((5, 8, 2)))
    features: Features = field(default_factory=Features)
    model: BicycleParams = field(default_factory=BicycleParams)
    vvc: VVC = field(default_factory=VVC)
    reward: str = "sparse"
    model_name: str = "kinematic_bicycle"

    def __post_init__(self) -> None:
        if not isinstance(self.tasks, TaskSet):
            object.__setattr__(self, "tasks", TaskSet(self.tasks))
        if self.model_name not in MODELS:
            raise ValueError(f"model.name: {self.model_name!r} is not one of {', '.join(MODELS)}")
        if self.reward not in REWARD_KINDS:
            raise ValueError(f"reward: {self.reward!r} is not one of {', '.join(REWARD_KINDS)}")
        if self.features.name not in ("goal_delta", "goal_delta_steer"):
            raise ValueError(
                f"features.name: {self.features.name!r} does not fit {self.model_name}; "
                "use goal_delta or goal_delta_steer"
            )
        if self.network.n_in != self.features.n_inputs:
            raise ValueError(
                f"network.layers: the first layer must have {self.features.n_inputs} inputs for "
                f"features {self.features.name}, got {self.network.n_in}"
            )
        if self.network.n_out != 2:
            raise ValueError(
                f"network.layers: {self.model_name} needs 2 outputs (speed, steering), got {self.network.n_out}"
            )
        m = self.model
        for k, t in enumerate(self.tasks):
            t.check_for(self.model_name)
            for what, z in (("start", t.start), ("goal", t.goal)):
                if not m.v_min <= z[3] <= m.v_max:
                    raise ValueError(
                        f"tasks[{k}].{what}[3]: speed {z[3]} m/s must lie in [v_min, v_max] = [{m.v_min}, {m.v_max}]"
                    )

    @property
    def n_params(self) -> int:
        return self.network.n_params

    @property
    def n_tasks(self) -> int:
        return len(self.tasks)

    def pack(self) -> Packed:
        ts = self.tasks
        inf = math.inf
        ws = np.array(
            [t.workspace if t.workspace is not None else (-inf, inf, -inf, inf) for t in ts], dtype=np.float64
        )
        tol = np.array([[t.tolerance["distance"], t.tolerance["heading"], t.tolerance["speed"]] for t in ts])
        return Packed(
            mp=bicycle.pack(self.model, self.vvc),
            fcode=self.features.code,
            fscale=np.array(self.features.scale, dtype=np.float64),
            layers=np.array(self.network.layers, dtype=np.int64),
            start=np.array([t.start for t in ts], dtype=np.float64),
            goal=np.array([t.goal for t in ts], dtype=np.float64),
            tol=tol.astype(np.float64),
            t_max=np.array([t.t_max for t in ts], dtype=np.int64),
            t_goal=np.array([t.t_goal for t in ts], dtype=np.int64),
            workspace=ws,
            reward=REWARD_KINDS.index(self.reward),
        )
