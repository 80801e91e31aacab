"""Feature vectors ``s_t`` (paper Sect. II-C and IV-C, semantics §4): state relative to the goal, normalised."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

FEATURES = {
    # name: (number of network inputs, number of scale entries, default scale)
    "goal_delta": (4, 4, (1.0, 1.0, math.pi, 5.0 / 3.6)),
    "goal_delta_steer": (5, 4, (1.0, 1.0, math.pi, 5.0 / 3.6)),
    "cartpole_sincos": (5, 5, (2.4, 2.0, 1.0, 1.0, 4.0)),
}
FEATURE_CODES = {name: k for k, name in enumerate(FEATURES)}


@dataclass(frozen=True)
class Features:
    """A named feature vector with its normalisation constants (the denominators of semantics §4)."""

    name: str = "goal_delta_steer"
    scale: tuple[float, ...] | None = None

    def __post_init__(self) -> None:
        if self.name not in FEATURES:  # a user plant's feature vector: checked against its plant by Problem
            if self.scale is not None:
                scale = tuple(float(s) for s in self.scale)
                if not all(math.isfinite(s) and s > 0 for s in scale):
                    raise ValueError(f"features.scale: {list(scale)} entries must be finite and > 0")
                object.__setattr__(self, "scale", scale)
            return
        _, n_scale, default = FEATURES[self.name]
        scale = default if self.scale is None else tuple(float(s) for s in self.scale)
        if len(scale) != n_scale:
            raise ValueError(f"features.scale: {self.name} needs {n_scale} entries, got {len(scale)}")
        if not all(math.isfinite(s) and s > 0 for s in scale):
            raise ValueError(f"features.scale: {list(scale)} entries must be finite and > 0")
        object.__setattr__(self, "scale", scale)

    @property
    def n_inputs(self) -> int:
        return FEATURES[self.name][0]

    @property
    def code(self) -> int:
        return FEATURE_CODES.get(self.name, -1)

    def to_dict(self) -> dict:
        return {"name": self.name, "scale": list(self.scale or ())}

    @classmethod
    def from_dict(cls, d: dict) -> Features:
        return cls(name=d.get("name", "goal_delta_steer"), scale=d.get("scale"))

    def __call__(self, z, goal, u_prev_steer: float = 0.0) -> np.ndarray:
        """Reference feature vector for one state (plain Python)."""
        sc = self.scale
        assert sc is not None, "features.scale: resolved by the Problem"
        if self.name == "cartpole_sincos":
            x, xd, th, thd = z
            return np.array([x / sc[0], xd / sc[1], math.sin(th) / sc[2], math.cos(th) / sc[3], thd / sc[4]])
        s = [
            (goal[0] - z[0]) / sc[0],
            (goal[1] - z[1]) / sc[1],
            (goal[2] - z[2]) / sc[2],
            (goal[3] - z[3]) / sc[3],
        ]
        if self.name == "goal_delta_steer":
            s.append(u_prev_steer)
        return np.array(s)
