"""A training problem: model, VVC, features, network, reward and task set, validated together.

``Problem.pack()`` turns it into the plain arrays the rollout kernels read (no Python objects in the hot path).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, NamedTuple

import numpy as np

from tshc.plants import DEFAULT_PLANT, Plant, get_plant
from tshc.problem.constraints import VVC
from tshc.problem.features import Features
from tshc.problem.networks import MLP, RecurrentNet
from tshc.problem.rewards import REWARD_KINDS, RICH_WEIGHTS_DEFAULT
from tshc.problem.tasks import TaskSet

#: network codes the kernels switch on (compile-time: one kernel per code)
NET_MLP, NET_LSTM, NET_GRU = 0, 1, 2
NET_CODES = {"mlp": NET_MLP, "lstm": NET_LSTM, "gru": NET_GRU}


class Packed(NamedTuple):
    """Kernel view of a problem: parameter vector, feature scale, layer sizes, task arrays (sizes from the plant)."""

    plant: str  # the plant's name
    mp: np.ndarray  # float64: the plant's kernel_param_names, then the gear ranges when present
    feature: str
    fscale: np.ndarray  # float64 [n_scale]
    layers: np.ndarray  # int64 [n_layers]
    start: np.ndarray  # float64 [T, n_state]
    goal: np.ndarray  # float64 [T, n_state]
    tol: np.ndarray  # float64 [T, n_tol]: the plant's tolerance keys in order
    t_max: np.ndarray  # int64 [T]
    t_goal: np.ndarray  # int64 [T]
    workspace: np.ndarray  # float64 [T, 4]: x_min, x_max, y_min, y_max (+-inf when absent); [T, 0] without
    reward: int
    net: int = NET_MLP  # NET_MLP, NET_LSTM or NET_GRU
    n_state: int = 0  # recurrent state numbers per rollout (c and h, or h, of every layer)
    n_scratch: int = 0  # gate buffer rows per rollout (4 x the widest recurrent layer)
    rich: np.ndarray = np.zeros(4)  # float64 [n_state]: alpha of eq. (rt_rich) (zeros for sparse)
    gears: bool = False
    robust: Any = None  # RobustArrays when any task carries a perturbation (the robust kernel), else None
    #: obstacles (semantics §10), only when a task has any: (ov, on, oc, npo) of tshc.problem.geometry.pack_obstacles
    obst: tuple | None = None
    body: np.ndarray | None = None  # float64 [4]: front, rear, half width, sub-step (tshc.problem.geometry.body_array)


class RobustArrays(NamedTuple):
    """Per-task perturbed plant instances for the robust kernel (tshc.problem.tasks.Perturbation; nominal rows for tasks
    without one)."""

    mp: np.ndarray  # float64 [T, n_kernel_params]: the plant side's parameter vector (no gear ranges)
    delay: np.ndarray  # int64 [T]: actuator delay in steps
    noise: np.ndarray  # float64 [T, n_state]: measurement-noise scale per state
    noise_dist: np.ndarray  # int64 [T]: 0 normal, 1 uniform
    noise_key: np.ndarray  # uint64 [T]: the noise stream


@dataclass(frozen=True)
class Problem:
    """Everything Algorithm 1 takes as input except its own hyper-parameters (Alg. 1 step 1).

    Left out, ``network``, ``features`` and ``model`` come from the plant ``model_name``: the MLP with its default
    hidden layers (``Plant.defaults``), its default feature vector and the default parameter record.
    """

    tasks: TaskSet
    network: MLP | RecurrentNet = None  # type: ignore[assignment]
    features: Features = None  # type: ignore[assignment]
    model: Any = None  # the plant's parameter record
    vvc: VVC = field(default_factory=VVC)
    reward: str = "sparse"
    model_name: str = DEFAULT_PLANT
    #: alpha of eq. (rt_rich), one weight >= 0 per state component; only with ``reward="rich"`` (default all 1)
    rich_weights: tuple[float, ...] | None = None

    def __post_init__(self) -> None:
        if not isinstance(self.tasks, TaskSet):
            object.__setattr__(self, "tasks", TaskSet(self.tasks))
        plant = self.plant
        params_cls, feature_names = plant.params, tuple(plant.features)
        if self.model is None:
            object.__setattr__(self, "model", params_cls())
        if not isinstance(self.model, params_cls):
            raise ValueError(
                f"model.name: {self.model_name!r} needs {params_cls.__name__} parameters, "
                f"got {type(self.model).__name__}"
            )
        n_out = plant.n_control + getattr(self.model, "n_gears", 0)  # gear outputs follow the channels
        if self.features is None:
            object.__setattr__(self, "features", Features(plant.default_feature))
        if self.features.name not in feature_names:
            raise ValueError(
                f"features.name: {self.features.name!r} does not fit {self.model_name}; "
                f"use {' or '.join(feature_names)}"
            )
        if self.network is None:
            n_in = plant.features[self.features.name].n
            object.__setattr__(self, "network", MLP((n_in, *plant.defaults.hidden, n_out)))
        if self.reward not in REWARD_KINDS:
            raise ValueError(f"reward: {self.reward!r} is not one of {', '.join(REWARD_KINDS)}")
        if self.reward != "rich" and self.rich_weights is not None:
            raise ValueError(f"rich_weights: only used with reward 'rich', got reward {self.reward!r}")
        if self.reward == "rich":
            w = RICH_WEIGHTS_DEFAULT if self.rich_weights is None else self.rich_weights
            if self.rich_weights is None:
                w = (1.0,) * plant.n_state
            ns = plant.n_state
            try:
                w = tuple(float(a) for a in w)
            except (TypeError, ValueError):
                raise ValueError(f"rich_weights: {self.rich_weights!r} must be {ns} numbers >= 0") from None
            if len(w) != ns or not all(math.isfinite(a) and a >= 0 for a in w):
                raise ValueError(
                    f"rich_weights: {list(w)} must be {ns} finite numbers >= 0 "
                    f"(one per state: {', '.join(plant.states)})"
                )
            object.__setattr__(self, "rich_weights", w)
        if not isinstance(self.network, (MLP, RecurrentNet)):
            raise ValueError(f"network: expected an MLP or a RecurrentNet, got {type(self.network).__name__}")
        feat = plant.features[self.features.name]
        if self.features.scale is None:
            object.__setattr__(self, "features", Features(self.features.name, feat.scale))
        assert self.features.scale is not None
        if len(self.features.scale) != feat.n_scaled:
            raise ValueError(
                f"features.scale: {self.features.name} needs {feat.n_scaled} entries, got {len(self.features.scale)}"
            )
        if self.network.n_in != feat.n:
            raise ValueError(
                f"network.layers: the first layer must have {feat.n} inputs for "
                f"features {self.features.name}, got {self.network.n_in}"
            )
        if self.network.n_out != n_out:
            raise ValueError(
                f"network.layers: {self.model_name} needs {n_out} output{'s' if n_out > 1 else ''}"
                f"{' (speed, steering and one per gear)' if getattr(self.model, 'n_gears', 0) else ''}, "
                f"got {self.network.n_out}"
            )
        if "vvc_kind" not in plant.extra_params and self.vvc.kind != "none":
            raise ValueError(f"vvc.kind: {self.vvc.kind!r} does not apply to {self.model_name}; use none")
        if getattr(self.model, "n_gears", 0) and not any(c.gears for c in plant.controls):
            raise ValueError(f"model.params.gears: plant {self.model_name} has no channel that takes gears")
        m = self.model
        self._check_limits()
        for k, t in enumerate(self.tasks):
            t.check_for(plant, k)
            if t.perturbation is not None:
                try:
                    t.perturbation.model(m)
                except ValueError as e:
                    raise ValueError(f"tasks[{k}].{e}") from None
            for c in plant.controls:  # a channel that sets a state: start and goal inside its absolute limits
                if c.prev_state is None:
                    continue
                i = plant.states.index(c.prev_state)
                lo, hi = getattr(m, c.lo), getattr(m, c.hi)
                for what, z in (("start", t.start), ("goal", t.goal)):
                    if not lo <= z[i] <= hi:
                        raise ValueError(
                            f"tasks[{k}].{what}[{i}]: {c.prev_state} {z[i]} must lie in [{c.lo}, {c.hi}] = [{lo}, {hi}]"
                        )
        if self.tasks:  # each plant function returns what it declares (a wrong count would be simulated silently)
            t0 = self.tasks[0]
            tol = tuple(t0.tolerance[k] for k in plant.tolerance_keys)
            plant.check_calls(t0.start, t0.goal, tol, plant.record(m, self), float(m.ts), self.features.name)
        if self.has_obstacles:
            self._check_start_poses()

    def _check_limits(self) -> None:
        """Every channel's limits are finite numbers with lo <= hi (absolute and rate), read from the parameter
        record."""
        plant, m = self.plant, self.model
        for c in plant.controls:
            for a, b in ((c.lo, c.hi), (c.rate_lo, c.rate_hi)):
                if a is None or b is None:
                    continue
                lo, hi = getattr(m, a, None), getattr(m, b, None)
                if not (
                    isinstance(lo, (int, float))
                    and isinstance(hi, (int, float))
                    and math.isfinite(lo)
                    and math.isfinite(hi)
                    and lo <= hi
                ):
                    raise ValueError(
                        f"model.params.{a}, model.params.{b}: channel {c.name!r} needs finite limits with "
                        f"{a} <= {b}, got {lo!r} and {hi!r}"
                    )

    @property
    def has_obstacles(self) -> bool:
        """Whether any task has obstacles (then the kernels test the footprint, semantics §10)."""
        return any(t.obstacles for t in self.tasks)

    def _check_start_poses(self) -> None:
        """Refuse a start pose whose footprint already touches an obstacle (naming the task and obstacle)."""
        from tshc.problem import geometry

        plant = self.plant
        ix, iy, ip = (plant.states.index(s) for s in plant.pose_states)  # type: ignore[union-attr]
        for k, t in enumerate(self.tasks):
            x, y, psi = t.start[ix], t.start[iy], t.start[ip]
            i = geometry.touching(self.model, t.obstacles, x, y, psi)
            if i is not None:
                ob = t.obstacles[i]
                name = f" ({ob.name})" if ob.name else ""
                raise ValueError(
                    f"tasks[{k}].start: the footprint at the start pose ({x}, {y}, {psi}) touches "
                    f"tasks[{k}].obstacles[{i}]{name}"
                )

    @property
    def plant(self) -> Plant:
        """The plant this problem trains a controller for (``model_name``: a built-in or a registered plant)."""
        return get_plant(self.model_name)

    def feature_vector(self, z, goal, a_prev=None) -> np.ndarray:
        """The network input at state ``z`` for ``goal`` in plain Python: the plant's feature function, its first
        ``n_scale`` entries divided by this problem's scale; ``a_prev``: the previous raw network outputs
        (default: zeros)."""
        plant = self.plant
        feat = plant.features[self.features.name]
        a = tuple(a_prev) if a_prev is not None else (0.0,) * self.network.n_out
        raw = feat.fn(tuple(z), goal, a, plant.record(self.model, self))
        sc = self.features.scale
        assert sc is not None
        return np.array([v / sc[i] if i < feat.n_scaled else v for i, v in enumerate(raw)], dtype=np.float64)

    @property
    def n_params(self) -> int:
        return self.network.n_params

    @property
    def n_tasks(self) -> int:
        return len(self.tasks)

    def pack(self) -> Packed:
        ts = self.tasks
        plant = self.plant
        inf = math.inf
        if plant.workspace_states is not None:
            ws = np.array(
                [t.workspace if t.workspace is not None else (-inf, inf, -inf, inf) for t in ts], dtype=np.float64
            )
        else:
            ws = np.zeros((len(ts), 0))
        robust = None
        if any(t.perturbation is not None for t in ts):
            robust = self._robust_arrays(plant)
        keys = plant.tolerance_keys
        tol = np.array([[t.tolerance[k] for k in keys] for t in ts], dtype=np.float64).reshape(len(ts), len(keys))
        return Packed(
            plant=plant.name,
            mp=np.array(plant.pack(self.model, self), dtype=np.float64),
            feature=self.features.name,
            fscale=np.array(self.features.scale, dtype=np.float64),
            layers=np.array(self.network.layers, dtype=np.int64),
            start=np.array([t.start for t in ts], dtype=np.float64),
            goal=np.array([t.goal for t in ts], dtype=np.float64),
            tol=tol,
            t_max=np.array([t.t_max for t in ts], dtype=np.int64),
            t_goal=np.array([t.t_goal for t in ts], dtype=np.int64),
            workspace=ws,
            reward=REWARD_KINDS.index(self.reward),
            net=NET_CODES[self.network.kind],
            n_state=getattr(self.network, "n_state", 0),
            n_scratch=4 * max(self.network.hidden) if isinstance(self.network, RecurrentNet) else 0,
            rich=np.array(self.rich_weights if self.reward == "rich" else (0.0,) * plant.n_state, dtype=np.float64),
            gears=bool(getattr(self.model, "n_gears", 0)),
            robust=robust,
            **self._pack_obstacles(),
        )

    def _robust_arrays(self, plant: Plant) -> RobustArrays:
        from tshc.problem.tasks import NOISE_DISTS

        n_kp = len(plant.kernel_param_names)
        nominal = plant.pack(self.model, self)[:n_kp]
        rows, delay, noise, dist, key = [], [], [], [], []
        cache: dict = {}
        for t in self.tasks:
            pt = t.perturbation
            if pt is None or not pt.params:
                rows.append(nominal)
            else:
                k = tuple(sorted(pt.params.items()))
                if k not in cache:
                    cache[k] = plant.pack(pt.model(self.model), self)[:n_kp]
                rows.append(cache[k])
            delay.append(0 if pt is None else pt.delay)
            noise.append([0.0 if pt is None else pt.noise.get(s, 0.0) for s in plant.states])
            dist.append(0 if pt is None else NOISE_DISTS.index(pt.noise_dist))
            key.append(0 if pt is None else pt.noise_seed)
        return RobustArrays(
            mp=np.array(rows, dtype=np.float64).reshape(len(self.tasks), n_kp),
            delay=np.array(delay, dtype=np.int64),
            noise=np.array(noise, dtype=np.float64).reshape(len(self.tasks), plant.n_state),
            noise_dist=np.array(dist, dtype=np.int64),
            noise_key=np.array(key, dtype=np.uint64),
        )

    def _pack_obstacles(self) -> dict:
        if not self.has_obstacles:
            return {}
        from tshc.problem import geometry

        return {
            "obst": geometry.pack_obstacles([t.obstacles for t in self.tasks]),
            "body": geometry.body_array(self.model),
        }
