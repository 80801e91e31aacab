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
from tshc.models import bicycle, cartpole
from tshc.models.bicycle import BicycleParams
from tshc.models.cartpole import CartPoleParams
from tshc.networks import MLP, RecurrentNet
from tshc.rewards import REWARD_KINDS, RICH_WEIGHTS_DEFAULT
from tshc.tasks import TaskSet

#: model name -> (parameter record, network outputs, feature vectors that fit it)
MODELS = {
    "kinematic_bicycle": (BicycleParams, 2, ("goal_delta", "goal_delta_steer")),
    "cartpole": (CartPoleParams, 1, ("cartpole_sincos",)),
}
MODEL_BICYCLE, MODEL_CARTPOLE = 0, 1
#: network codes the kernels switch on (compile-time: one kernel per code)
NET_MLP, NET_LSTM, NET_GRU = 0, 1, 2
NET_CODES = {"mlp": NET_MLP, "lstm": NET_LSTM, "gru": NET_GRU}


class Packed(NamedTuple):
    """Kernel view of a problem: model vector, feature code and scale, layer sizes, task arrays."""

    model: int  # MODEL_BICYCLE or MODEL_CARTPOLE
    mp: np.ndarray  # float64: tshc.models.bicycle.P_* or tshc.models.cartpole.C_* layout
    fcode: int
    fscale: np.ndarray  # float64 [n_scale]
    layers: np.ndarray  # int64 [n_layers]
    start: np.ndarray  # float64 [T, 4]
    goal: np.ndarray  # float64 [T, 4]
    tol: np.ndarray  # float64 [T, 3]: distance, heading, speed (bicycle) or angle, 0, 0 (cart-pole)
    t_max: np.ndarray  # int64 [T]
    t_goal: np.ndarray  # int64 [T]
    workspace: np.ndarray  # float64 [T, 4]: x_min, x_max, y_min, y_max (+-inf when absent)
    reward: int
    net: int = NET_MLP  # NET_MLP, NET_LSTM or NET_GRU
    n_state: int = 0  # recurrent state numbers per rollout (c and h, or h, of every layer)
    n_scratch: int = 0  # gate buffer rows per rollout (4 x the widest recurrent layer)
    rich: np.ndarray = np.zeros(4)  # float64 [4]: alpha of eq. (rt_rich) (zeros for sparse)


@dataclass(frozen=True)
class Problem:
    """Everything Algorithm 1 takes as input except its own hyper-parameters (Alg. 1 step 1)."""

    tasks: TaskSet
    network: MLP | RecurrentNet = field(default_factory=lambda: MLP((5, 8, 2)))
    features: Features = field(default_factory=Features)
    model: BicycleParams | CartPoleParams = field(default_factory=BicycleParams)
    vvc: VVC = field(default_factory=VVC)
    reward: str = "sparse"
    model_name: str = "kinematic_bicycle"
    #: alpha of eq. (rt_rich), one weight >= 0 per state component; only with ``reward="rich"`` (default 1, 1, 1, 1)
    rich_weights: tuple[float, ...] | None = None

    def __post_init__(self) -> None:
        if not isinstance(self.tasks, TaskSet):
            object.__setattr__(self, "tasks", TaskSet(self.tasks))
        if self.model_name not in MODELS:
            raise ValueError(f"model.name: {self.model_name!r} is not one of {', '.join(MODELS)}")
        params_cls, n_out, feature_names = MODELS[self.model_name]
        n_out += getattr(self.model, "n_gears", 0)  # the gear channel's outputs follow speed and steering
        if not isinstance(self.model, params_cls):
            raise ValueError(
                f"model.name: {self.model_name!r} needs {params_cls.__name__} parameters, "
                f"got {type(self.model).__name__}"
            )
        if self.reward not in REWARD_KINDS:
            raise ValueError(f"reward: {self.reward!r} is not one of {', '.join(REWARD_KINDS)}")
        if self.reward != "rich" and self.rich_weights is not None:
            raise ValueError(f"rich_weights: only used with reward 'rich', got reward {self.reward!r}")
        if self.reward == "rich":
            w = RICH_WEIGHTS_DEFAULT if self.rich_weights is None else self.rich_weights
            try:
                w = tuple(float(a) for a in w)
            except (TypeError, ValueError):
                raise ValueError(f"rich_weights: {self.rich_weights!r} must be 4 numbers >= 0") from None
            if len(w) != 4 or not all(math.isfinite(a) and a >= 0 for a in w):
                raise ValueError(f"rich_weights: {list(w)} must be 4 finite numbers >= 0 (one per state component)")
            object.__setattr__(self, "rich_weights", w)
        if not isinstance(self.network, (MLP, RecurrentNet)):
            raise ValueError(f"network: expected an MLP or a RecurrentNet, got {type(self.network).__name__}")
        if self.features.name not in feature_names:
            raise ValueError(
                f"features.name: {self.features.name!r} does not fit {self.model_name}; "
                f"use {' or '.join(feature_names)}"
            )
        if self.network.n_in != self.features.n_inputs:
            raise ValueError(
                f"network.layers: the first layer must have {self.features.n_inputs} inputs for "
                f"features {self.features.name}, got {self.network.n_in}"
            )
        if self.network.n_out != n_out:
            raise ValueError(
                f"network.layers: {self.model_name} needs {n_out} output{'s' if n_out > 1 else ''}"
                f"{' (speed, steering and one per gear)' if getattr(self.model, 'n_gears', 0) else ''}, "
                f"got {self.network.n_out}"
            )
        if self.model_name == "cartpole" and self.vvc.kind != "none":
            raise ValueError(f"vvc.kind: {self.vvc.kind!r} does not apply to cartpole; use none")
        m = self.model
        for k, t in enumerate(self.tasks):
            t.check_for(self.model_name)
            if self.model_name != "kinematic_bicycle":
                continue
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
        if self.model_name == "cartpole":
            tol = np.array([[t.tolerance["angle"], 0.0, 0.0] for t in ts])
            model_code, mp = MODEL_CARTPOLE, cartpole.pack(self.model)
        else:
            tol = np.array([[t.tolerance["distance"], t.tolerance["heading"], t.tolerance["speed"]] for t in ts])
            model_code, mp = MODEL_BICYCLE, bicycle.pack(self.model, self.vvc)
        return Packed(
            model=model_code,
            mp=mp,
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
            net=NET_CODES[self.network.kind],
            n_state=getattr(self.network, "n_state", 0),
            n_scratch=4 * max(self.network.hidden) if isinstance(self.network, RecurrentNet) else 0,
            rich=np.array(self.rich_weights if self.reward == "rich" else (0.0,) * 4, dtype=np.float64),
        )
