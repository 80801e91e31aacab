"""Training tasks (Algorithm 1 step 10): start state, goal, tolerances, horizon; and task-set builders."""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from typing import Any, Self

import numpy as np

from tshc.plants import KMH

DEG = math.pi / 180.0

#: the longest actuator delay a perturbation may carry (steps)
DELAY_MAX = 3
NOISE_DISTS = ("normal", "uniform")


@dataclass(frozen=True)
class Perturbation:
    """One perturbed plant instance a task runs on (docs/usage.md, "Robustness"; tshc.robust samples them).

    ``params``: absolute values of fields of the plant's parameter record that differ from the problem's (the
    plant side: step, path, crash, the channels' limits); ``delay``: steps between a command and the actuator
    applying it (0 to :data:`DELAY_MAX`); ``noise``: per state, the scale of additive measurement noise on what
    the controller sees (standard deviation for ``"normal"``, half-width for ``"uniform"``), drawn from the
    counter-based stream ``noise_seed`` (reproducible, tshc.engine.reference.noise_draw).
    """

    params: dict = field(default_factory=dict)
    delay: int = 0
    noise: dict = field(default_factory=dict)
    noise_dist: str = "normal"
    noise_seed: int = 0

    def __post_init__(self) -> None:
        object.__setattr__(self, "params", {str(k): float(v) for k, v in self.params.items()})
        object.__setattr__(self, "noise", {str(k): float(v) for k, v in self.noise.items()})
        for k, v in self.params.items():
            if not math.isfinite(v):
                raise ValueError(f"perturbation.params.{k}: {v} must be a finite number")
        if "ts" in self.params:
            raise ValueError("perturbation.params.ts: the time step is the controller's period; it is not perturbed")
        if not (isinstance(self.delay, (int, np.integer)) and 0 <= self.delay <= DELAY_MAX):
            raise ValueError(f"perturbation.delay: {self.delay!r} must be an integer in [0, {DELAY_MAX}] steps")
        object.__setattr__(self, "delay", int(self.delay))
        for k, v in self.noise.items():
            if not (math.isfinite(v) and v >= 0):
                raise ValueError(f"perturbation.noise.{k}: {v} must be a finite number >= 0")
        if self.noise_dist not in NOISE_DISTS:
            raise ValueError(f"perturbation.noise_dist: {self.noise_dist!r} is not one of {', '.join(NOISE_DISTS)}")
        if not (isinstance(self.noise_seed, (int, np.integer)) and 0 <= self.noise_seed < 2**64):
            raise ValueError(f"perturbation.noise_seed: {self.noise_seed!r} must be an integer in [0, 2^64)")
        object.__setattr__(self, "noise_seed", int(self.noise_seed))

    @property
    def is_zero(self) -> bool:
        """No parameter change, no delay, no noise."""
        return not self.params and self.delay == 0 and not any(self.noise.values())

    def check_for(self, plant, where: str = "perturbation") -> None:
        """Refuse names the plant does not have."""
        names = tuple(n for n in plant.param_names if n != "ts")
        for k in self.params:
            if k not in names:
                raise ValueError(f"{where}.params.{k}: not a parameter of {plant.name} (allowed: {', '.join(names)})")
        for k in self.noise:
            if k not in plant.states:
                raise ValueError(f"{where}.noise.{k}: not a state of {plant.name} ({', '.join(plant.states)})")

    def model(self, params: Any) -> Any:
        """The perturbed parameter record (the record's own checks name a value out of range)."""
        if not self.params:
            return params
        try:
            return dataclasses.replace(params, **self.params)
        except ValueError as e:
            raise ValueError(f"perturbation.params: {e}") from None

    def to_dict(self) -> dict:
        return {
            "params": dict(self.params),
            "delay": self.delay,
            "noise": dict(self.noise),
            "noise_dist": self.noise_dist,
            "noise_seed": self.noise_seed,
        }

    @classmethod
    def from_dict(cls, d: dict) -> Perturbation:
        if not isinstance(d, dict):
            raise ValueError(f"perturbation: must be an object, got {type(d).__name__}")
        unknown = set(d) - {"params", "delay", "noise", "noise_dist", "noise_seed"}
        if unknown:
            raise ValueError(f"perturbation: unknown key(s) {sorted(unknown)}")
        return cls(
            params=dict(d.get("params", {})),
            delay=d.get("delay", 0),
            noise=dict(d.get("noise", {})),
            noise_dist=d.get("noise_dist", "normal"),
            noise_seed=d.get("noise_seed", 0),
        )


@dataclass(frozen=True)
class Task:
    """One deterministic task: drive from ``start`` to ``goal`` within the tolerances (paper eqs. 1-2).

    ``workspace`` is an optional rectangle ``(x_min, x_max, y_min, y_max)``: leaving it is a crash.
    ``perturbation``: the perturbed plant instance the task runs on (robust training, :class:`Perturbation`);
    ``None``: the nominal plant.
    ``obstacles``: static obstacles (:class:`tshc.problem.geometry.Obstacle` or their file form); the vehicle's
    footprint
    touching one is a crash (semantics §10).
    """

    start: tuple[float, ...]
    goal: tuple[float, ...]
    tolerance: dict = field(default_factory=dict)
    t_max: int = 1000
    t_goal: int = 1
    workspace: tuple[float, float, float, float] | None = None
    perturbation: Perturbation | None = None
    obstacles: tuple = ()

    def __post_init__(self) -> None:
        from tshc.problem.geometry import obstacle_from

        if not isinstance(self.obstacles, (list, tuple)):
            raise ValueError("task.obstacles: must be a list of obstacles")
        object.__setattr__(
            self, "obstacles", tuple(obstacle_from(o, f"task.obstacles[{i}]") for i, o in enumerate(self.obstacles))
        )
        object.__setattr__(self, "start", tuple(float(v) for v in self.start))
        object.__setattr__(self, "goal", tuple(float(v) for v in self.goal))
        object.__setattr__(self, "tolerance", {k: float(v) for k, v in self.tolerance.items()})
        if not self.start or len(self.start) != len(self.goal):
            raise ValueError(
                f"task.start/goal: need one entry per state, as many in each, "
                f"got {len(self.start)} and {len(self.goal)}"
            )
        if not all(math.isfinite(v) for v in self.start + self.goal):
            raise ValueError("task.start/goal: entries must be finite numbers")
        for k, v in self.tolerance.items():
            if not (math.isfinite(v) and v >= 0):
                raise ValueError(f"task.tolerance.{k}: {v} must be a finite number >= 0")
        if not (isinstance(self.t_max, (int, np.integer)) and 1 <= self.t_max <= 10_000_000):
            raise ValueError(f"task.t_max: {self.t_max!r} must be an integer in [1, 10000000]")
        if not (isinstance(self.t_goal, (int, np.integer)) and 1 <= self.t_goal <= self.t_max):
            raise ValueError(f"task.t_goal: {self.t_goal!r} must be an integer in [1, t_max={self.t_max}]")
        object.__setattr__(self, "t_max", int(self.t_max))
        object.__setattr__(self, "t_goal", int(self.t_goal))
        if self.workspace is not None:
            ws = tuple(float(v) for v in self.workspace)
            if len(ws) != 4 or not (ws[0] < ws[1] and ws[2] < ws[3]):
                raise ValueError(
                    f"task.workspace: {self.workspace!r} must be (x_min, x_max, y_min, y_max) "
                    "with x_min < x_max and y_min < y_max"
                )
            object.__setattr__(self, "workspace", ws)
        if self.perturbation is not None and not isinstance(self.perturbation, Perturbation):
            raise ValueError(f"task.perturbation: expected a Perturbation, got {type(self.perturbation).__name__}")

    def check_for(self, plant, index: int | None = None) -> None:
        """Refuse a task that does not fit the plant: state sizes, tolerance keys, a workspace it cannot bound.
        ``plant``: a :class:`tshc.plants.Plant` or a plant name."""
        if isinstance(plant, str):
            from tshc.plants import get_plant

            plant = get_plant(plant)
        where = "task" if index is None else f"tasks[{index}]"
        if len(self.start) != plant.n_state:
            raise ValueError(
                f"{where}.start/goal: {plant.name} has {plant.n_state} states ({', '.join(plant.states)}), "
                f"got {len(self.start)} entries"
            )
        keys = plant.tolerance_keys
        missing = [k for k in keys if k not in self.tolerance]
        extra = [k for k in self.tolerance if k not in keys]
        if missing or extra:
            raise ValueError(
                f"task.tolerance: {plant.name} needs exactly the keys {list(keys)} (missing {missing}, unknown {extra})"
            )
        if self.workspace is not None and plant.workspace_states is None:
            raise ValueError(f"{where}.workspace: {plant.name} has no workspace states; leave it out")
        if self.perturbation is not None:
            self.perturbation.check_for(plant, f"{where}.perturbation")
        if self.obstacles and plant.pose_states is None:
            raise ValueError(f"{where}.obstacles: {plant.name} has no footprint (pose_states); leave them out")

    def to_dict(self) -> dict:
        d = {
            "start": list(self.start),
            "goal": list(self.goal),
            "tolerance": dict(self.tolerance),
            "t_max": self.t_max,
            "t_goal": self.t_goal,
        }
        if self.obstacles:
            d["obstacles"] = [o.to_dict() for o in self.obstacles]
        if self.workspace is not None:
            d["workspace"] = list(self.workspace)
        if self.perturbation is not None:
            d["perturbation"] = self.perturbation.to_dict()
        return d

    @classmethod
    def from_dict(cls, d: dict) -> Task:
        return cls(
            start=d["start"],
            goal=d["goal"],
            tolerance=d["tolerance"],
            t_max=int(d["t_max"]),
            t_goal=int(d.get("t_goal", 1)),
            workspace=d.get("workspace"),
            perturbation=Perturbation.from_dict(d["perturbation"]) if d.get("perturbation") is not None else None,
            obstacles=tuple(d.get("obstacles", ())),
        )


class TaskSet(tuple[Task, ...]):
    """An ordered, immutable list of tasks; its order is the column order of every result matrix."""

    def __new__(cls, tasks: Iterable[Task]) -> Self:
        items = tuple(tasks)
        if not items:
            raise ValueError("tasks: a task set needs at least one task")
        if not all(isinstance(t, Task) for t in items):
            raise TypeError("tasks: every entry must be a Task")
        return super().__new__(cls, items)

    @property
    def t_max(self) -> int:
        return max(t.t_max for t in self)


def bicycle_tolerance(eps_d: float = 0.25, eps_psi_deg: float = 1.0, eps_v_kmh: float = 5.0) -> dict:
    """Tolerances in SI units from the user-facing units of the paper (m, deg, km/h)."""
    return {"distance": float(eps_d), "heading": eps_psi_deg * DEG, "speed": eps_v_kmh * KMH}


def heading_grid(
    psi_goal_deg: Sequence[float] | None = None,
    step_deg: float = 1.0,
    lo_deg: float = 0.0,
    hi_deg: float = 180.0,
    tolerance: dict | None = None,
    t_max: int = 3000,
    n_state: int = 4,
    heading: int = 2,
) -> TaskSet:
    """Experiment 3's tasks: (0,0,0,0) -> (0,0,psi_goal,0) for psi_goal on a degree grid (inclusive); for a plant
    of ``n_state`` states the start is all zeros and the goal all zeros but the state ``heading``."""
    if psi_goal_deg is None:
        if not step_deg > 0:
            raise ValueError(f"step_deg: {step_deg} must be > 0")
        n = int(math.floor((hi_deg - lo_deg) / step_deg + 1e-9)) + 1
        psi_goal_deg = [lo_deg + k * step_deg for k in range(n)]
    tol = bicycle_tolerance() if tolerance is None else tolerance
    return TaskSet(
        Task(start=(0,) * n_state, goal=_with(n_state, heading, p * DEG), tolerance=tol, t_max=t_max, t_goal=1)
        for p in psi_goal_deg
    )


def _with(n: int, i: int, value: float) -> tuple:
    """``n`` zeros with ``value`` at index ``i``."""
    return (0,) * i + (value,) + (0,) * (n - i - 1)
