"""Control mirroring (paper Sect. IV-C) for any plant that declares a symmetry (:class:`tshc.plants.Mirror`).

A plant whose dynamics are symmetric under a reflection (the bicycle's: about the x axis, y -> -y, psi -> -psi
with the steering negated) lets a controller trained on half of the goals serve the other half: the state and the
goal are reflected before the network and the applied controls the symmetry names are negated after it. The
half is decided by the wrapped goal value of ``Mirror.by`` (below 0: the reflected half; (-pi, pi], so a heading of
180 deg is in the trained half). Workspaces and obstacles live in the plane of the plant's pose states and are
reflected with them.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

from tshc.plants import Mirror, Plant
from tshc.problem.rewards import wrap_angle


def symmetry(plant: Plant, what: str = "mirror") -> Mirror:
    """The plant's :class:`tshc.plants.Mirror`; ValueError naming ``what`` when it declares none."""
    if plant.mirror is None:
        raise ValueError(f"{what}: {plant.name} declares no symmetry (Plant.mirror); control mirroring needs one")
    return plant.mirror


def reflected_states(plant: Plant) -> tuple[int, ...]:
    """Indices of the states the reflection negates."""
    return tuple(plant.states.index(s) for s in symmetry(plant).states)


def reflected_controls(plant: Plant) -> tuple[int, ...]:
    """Indices of the control channels the reflection negates."""
    names = [c.name for c in plant.controls]
    return tuple(names.index(c) for c in symmetry(plant).controls)


def mirror_state(plant: Plant, z: Sequence[float] | Any) -> list[float]:
    """State or goal ``z`` reflected: the entries of ``Mirror.states`` negated (the bicycle: (x, -y, -psi, v))."""
    out = [float(c) for c in z]
    for i in reflected_states(plant):
        out[i] = -out[i]
    return out


def mirror_controls(plant: Plant, u: Sequence[float] | Any) -> list[float]:
    """Applied controls ``u`` reflected: the channels of ``Mirror.controls`` negated (the bicycle's steering)."""
    out = [float(c) for c in u]
    for k in reflected_controls(plant):
        out[k] = -out[k]
    return out


def in_reflected_half(plant: Plant, z: Sequence[float]) -> bool:
    """Whether goal or setpoint ``z`` is served by mirroring: the wrapped value of ``Mirror.by`` is below 0."""
    return wrap_angle(float(z[plant.states.index(symmetry(plant).by)])) < 0.0


def mirror_workspace(
    plant: Plant, ws: tuple[float, float, float, float] | None
) -> tuple[float, float, float, float] | None:
    """A workspace ``(lo_0, hi_0, lo_1, hi_1)`` over the plant's workspace states, reflected where they are."""
    if ws is None or plant.workspace_states is None:
        return ws
    flip = symmetry(plant).states
    a, b = plant.workspace_states
    lo0, hi0 = (-ws[1], -ws[0]) if a in flip else (ws[0], ws[1])
    lo1, hi1 = (-ws[3], -ws[2]) if b in flip else (ws[2], ws[3])
    return (lo0, hi0, lo1, hi1)


def mirror_obstacles(plant: Plant, obstacles: Sequence) -> tuple:
    """Obstacles (:class:`tshc.problem.geometry.Obstacle`, in the plane of the pose states x, y) reflected with the
    pose states the symmetry negates; a ring keeps its orientation (reversed when one axis flips)."""
    from tshc.problem.geometry import Obstacle

    if plant.pose_states is None:
        raise ValueError(f"obstacles: {plant.name} has no footprint (pose_states); leave them out")
    flip = symmetry(plant).states
    sx = -1.0 if plant.pose_states[0] in flip else 1.0
    sy = -1.0 if plant.pose_states[1] in flip else 1.0

    def ring(part):
        pts = [(sx * x, sy * y) for x, y in part]
        return tuple(reversed(pts)) if sx * sy < 0 else tuple(pts)

    return tuple(Obstacle(parts=tuple(ring(part) for part in o.parts), name=o.name) for o in obstacles)
