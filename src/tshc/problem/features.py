"""Feature vectors ``s_t`` (paper Sect. II-C and IV-C, semantics §4): which of the plant's named feature vectors a
problem uses and its normalisation constants. The vectors themselves are the plant's (:class:`tshc.plants.Feature`);
a :class:`tshc.problem.Problem` checks the name and fills a missing scale from the plant."""

from __future__ import annotations

import math
from dataclasses import dataclass


@dataclass(frozen=True)
class Features:
    """A named feature vector of the problem's plant with its normalisation constants (the denominators of
    semantics §4; ``None``: the plant's default scale, filled in by the Problem)."""

    name: str
    scale: tuple[float, ...] | None = None

    def __post_init__(self) -> None:
        if not isinstance(self.name, str) or not self.name:
            raise ValueError(f"features.name: {self.name!r} must be the name of one of the plant's feature vectors")
        if self.scale is not None:
            scale = tuple(float(s) for s in self.scale)
            if not all(math.isfinite(s) and s > 0 for s in scale):
                raise ValueError(f"features.scale: {list(scale)} entries must be finite and > 0")
            object.__setattr__(self, "scale", scale)

    def to_dict(self) -> dict:
        return {"name": self.name, "scale": list(self.scale or ())}

    @classmethod
    def from_dict(cls, d: dict) -> Features:
        return cls(name=d["name"], scale=d.get("scale"))
