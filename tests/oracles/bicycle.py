"""The kinematic bicycle of semantics §1-2 written out by hand: windows, Euler step, goal flag, crash flag, the
rich reward and the reflection about the x axis (paper Sect. IV-C), for cross-checking the plant path."""

from __future__ import annotations

import math

from tshc.plants.bicycle import BicycleParams
from tshc.problem.constraints import VVC, clip, rate_window, scale_output, vvc_bounds
from tshc.problem.rewards import wrap_angle


def windows(
    z, delta_prev: float, goal, params: BicycleParams, vvc: VVC, gear: int | None = None
) -> tuple[float, float, float, float]:
    """Speed and steering windows ``(lo_v, hi_v, lo_d, hi_d)`` at this step (semantics §2 step 3); ``gear``: the
    selected gear's speed range is intersected in (the gear range wins where they are disjoint)."""
    x, y, _, v = z
    e_d = math.hypot(x - goal[0], y - goal[1])
    vmin_t, vmax_t = vvc_bounds(vvc, params.v_min, params.v_max, goal[3], e_d)
    vmin_t, vmax_t = max(vmin_t, params.v_min), min(vmax_t, params.v_max)
    if gear is not None and params.gears:
        g_lo, g_hi = params.gears[gear]
        lo_g, hi_g = max(vmin_t, g_lo), min(vmax_t, g_hi)
        vmin_t, vmax_t = (g_lo, g_hi) if lo_g > hi_g else (lo_g, hi_g)
    lo_v, hi_v = rate_window(v, vmin_t, vmax_t, params.dv_min, params.dv_max, params.ts)
    lo_d, hi_d = rate_window(
        delta_prev, params.delta_min, params.delta_max, params.ddelta_min, params.ddelta_max, params.ts
    )
    return lo_v, hi_v, lo_d, hi_d


def euler_step(z, v_t: float, delta_t: float, params: BicycleParams):
    """semantics §2 steps 5-6 with the applied controls: ``(z_next, dp)``; cos/sin of the heading before the
    update, ``tan`` of the steering, ``dp`` the (negative) path increment."""
    x, y, psi, _ = z
    dx = params.ts * v_t * math.cos(psi)
    dy = params.ts * v_t * math.sin(psi)
    psi_n = psi + params.ts * v_t / params.wheelbase * math.tan(delta_t)
    return (x + dx, y + dy, psi_n, v_t), -math.sqrt(dx * dx + dy * dy)


def reference_step(z, delta_prev: float, u, goal, params: BicycleParams, vvc: VVC):
    """One semantics §2 step (3-6): ``(z_next, delta_t, v_t, dp)`` for network output ``u`` in [-1, 1]^2 (then the
    gear outputs, if any)."""
    gear = params.gear_of(u) if params.gears else None
    lo_v, hi_v, lo_d, hi_d = windows(z, delta_prev, goal, params, vvc, gear)
    v_t = scale_output(clip(u[0], -1.0, 1.0), lo_v, hi_v)
    delta_t = scale_output(clip(u[1], -1.0, 1.0), lo_d, hi_d)
    z_next, dp = euler_step(z, v_t, delta_t, params)
    return z_next, delta_t, v_t, dp


def bicycle_goal_flag(z, goal, tol: dict) -> bool:
    """Eq. (1) with non-strict comparisons (semantics §2 step 8) and the heading error wrapped."""
    e_d = math.hypot(z[0] - goal[0], z[1] - goal[1])
    e_psi = abs(wrap_angle(z[2] - goal[2]))
    e_v = abs(z[3] - goal[3])
    return e_d <= tol["distance"] and e_psi <= tol["heading"] and e_v <= tol["speed"]


def crash_flag(z, workspace=None) -> bool:
    """Crash on a non-finite state or on leaving the optional rectangle ``(x_min, x_max, y_min, y_max)``."""
    if not all(math.isfinite(c) for c in z):
        return True
    if workspace is not None:
        x, y = z[0], z[1]
        return not (workspace[0] <= x <= workspace[1] and workspace[2] <= y <= workspace[3])
    return False


def rich_reward(crashed: bool, z, z_ref, weights) -> float:
    """Eq. (rt_rich): ``-inf`` on a crash, else ``-sum_l alpha_l (z(l) - z_ref(l))^2`` with the heading (index 2)
    error wrapped to (-pi, pi]; summed in index order."""
    if crashed:
        return -math.inf
    e = [z[0] - z_ref[0], z[1] - z_ref[1], wrap_angle(z[2] - z_ref[2]), z[3] - z_ref[3]]
    acc = 0.0
    for a, el in zip(weights, e, strict=True):
        acc += a * (el * el)
    return -acc


def mirror_state(z) -> list[float]:
    """Reflection about the x axis: (x, y, psi, v) -> (x, -y, -psi, v) (paper Sect. IV-C)."""
    return [float(z[0]), -float(z[1]), -float(z[2]), *(float(c) for c in z[3:])]


#: the name the online tests give the Euler step with applied controls
apply_controls = euler_step
