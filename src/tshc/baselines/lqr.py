"""The classical answer to Experiment 2: energy-based swing-up (Astrom & Furuta 2000) with an LQR catch
(python-control ``control.lqr``) on the cart-pole of semantics §7 (needs ``pip install 'tshc[compare]'``).

- Linearisation at the upright rest state ``(x, x_dot, theta, theta_dot) = 0`` of the semantics §7 accelerations,
  the Coulomb cart friction ``mu_c sgn(x_dot)`` left out (it has no derivative at rest and is 0.0005 N), the
  viscous pole friction kept: with ``M = m_c + m_p``, ``D = l (4/3 - m_p / M)``,
  ``theta_dd = (g theta - mu_p theta_d / (m_p l) - F / M) / D`` and ``x_dd = (F - m_p l theta_dd) / M``.
- Catch: ``F = -K z`` with ``K = control.lqr(A, B, Q, R)`` (continuous-time; the plant steps at ts = 0.02 s),
  clipped to the force limits, once ``|wrap(theta)| <= catch_deg``.
- Swing-up: pole energy about the pivot ``E = 1/2 (4/3 m_p l^2) theta_d^2 + m_p g l (cos theta - 1)`` (0 upright
  at rest; a uniform pole of half-length l), cart acceleration ``x_dd* = sat_acc_max(k_e (E - 0) sgn(theta_d cos theta))
  - k_x x - k_v x_dot`` (energy pumping, since ``dE/dt = -m_p l theta_d cos(theta) x_dd`` without friction, plus a
  spring that keeps the cart on the track), applied as ``F = M x_dd*`` clipped to the force limits.

The closed loop runs the plant's own step (the cart-pole module's ``step``), crash test and goal test
(``|wrap(theta)| <= angle`` for ``t_goal`` consecutive steps before ``t_max``), exactly as a TSHC controller is
scored.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import control
import numpy as np

from tshc.baselines import cart_pole_advance
from tshc.plants import cartpole as cp
from tshc.plants import wrap
from tshc.problem.tasks import DEG, Task


@dataclass(frozen=True)
class SwingUpConfig:
    """LQR weights and swing-up gains (defaults: docs/experiments.md, "What compare runs")."""

    q: tuple[float, float, float, float] = (1.0, 1.0, 10.0, 1.0)  # Q = diag(q) on (x, x_dot, theta, theta_dot)
    r: float = 0.1  # R on the force [1/N^2]
    catch_deg: float = 25.0  # LQR takes over inside this angle
    k_energy: float = 100.0  # [m/s^2 per J]
    k_x: float = 2.0  # [1/s^2]
    k_v: float = 2.0  # [1/s]
    acc_max: float = 6.0  # cap on the pumping term |k_e E sgn(.)| [m/s^2]

    def __post_init__(self) -> None:
        if len(self.q) != 4 or not all(math.isfinite(v) and v >= 0 for v in self.q):
            raise ValueError(f"lqr.q: {self.q!r} must be 4 finite numbers >= 0")
        for name in ("r", "catch_deg", "k_energy", "acc_max"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise ValueError(f"lqr.{name}: {v!r} must be a finite number > 0")
        for name in ("k_x", "k_v"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0):
                raise ValueError(f"lqr.{name}: {v!r} must be a finite number >= 0")

    def to_dict(self) -> dict:
        return asdict(self)


def linearise(p: cp.CartPoleParams) -> tuple[np.ndarray, np.ndarray]:
    """``(A, B)`` of the continuous-time linearisation at the upright rest state (module doc)."""
    M = p.mass_cart + p.mass_pole
    ml = p.mass_pole * p.half_length
    D = p.half_length * (4.0 / 3.0 - p.mass_pole / M)
    # theta_dd = a_th * theta + b_th * theta_d + c_th * F; x_dd = (F - ml theta_dd) / M
    a_th, b_th, c_th = p.gravity / D, -p.friction_pole / (ml * D), -1.0 / (M * D)
    A = np.array(
        [
            [0.0, 1.0, 0.0, 0.0],
            [0.0, 0.0, -ml * a_th / M, -ml * b_th / M],
            [0.0, 0.0, 0.0, 1.0],
            [0.0, 0.0, a_th, b_th],
        ]
    )
    B = np.array([[0.0], [(1.0 - ml * c_th) / M], [0.0], [c_th]])
    return A, B


def lqr_gain(p: cp.CartPoleParams, config: SwingUpConfig | None = None) -> np.ndarray:
    """``K`` [1, 4] of ``control.lqr`` on :func:`linearise` with ``Q = diag(q)``, ``R = r``."""
    c = config or SwingUpConfig()
    A, B = linearise(p)
    K, _, _ = control.lqr(A, B, np.diag(c.q), np.array([[c.r]]))
    return np.asarray(K, dtype=np.float64).reshape(1, 4)


def pole_energy(z, p: cp.CartPoleParams) -> float:
    """``E`` of the module doc: 0 upright at rest, ``-2 m_p g l`` hanging at rest."""
    inertia = 4.0 / 3.0 * p.mass_pole * p.half_length**2
    return 0.5 * inertia * z[3] ** 2 + p.mass_pole * p.gravity * p.half_length * (math.cos(z[2]) - 1.0)


class SwingUpLQR:
    """The controller: gains designed once on ``design`` parameters (the nominal model), then ``force(z)``."""

    def __init__(self, design: cp.CartPoleParams, config: SwingUpConfig | None = None) -> None:
        self.p, self.config = design, config or SwingUpConfig()
        self.K = lqr_gain(design, self.config)

    def force(self, z) -> float:
        p, c = self.p, self.config
        th = wrap(z[2])
        if abs(th) <= c.catch_deg * DEG:
            f = -float(self.K[0] @ np.array([z[0], z[1], th, z[3]]))
        else:
            e = pole_energy(z, p)
            s = z[3] * math.cos(z[2])
            sgn = 1.0 if s > 0 else (-1.0 if s < 0 else 1.0)  # at rest (hanging): start pumping in +x
            pump = min(max(c.k_energy * e * sgn, -c.acc_max), c.acc_max)
            acc = pump - c.k_x * z[0] - c.k_v * z[1]
            f = (p.mass_cart + p.mass_pole) * acc
        return min(max(f, p.force_min), p.force_max)


def run_task(ctrl: SwingUpLQR, task: Task, plant: cp.CartPoleParams, record: bool = False) -> dict:
    """Closed loop on ``plant`` (possibly not the design model) with semantics §7's step, crash and goal tests."""
    z = tuple(task.start)
    tol = task.tolerance["angle"]
    run, solved, crashed, steps = 0, False, False, 0
    states = [z]
    for _t in range(task.t_max):
        f = ctrl.force(z)
        z, run, crashed = cart_pole_advance(z, f, plant, tol, run)
        steps += 1
        if record:
            states.append(z)
        if crashed:
            break
        if run >= task.t_goal:
            solved = True
            break
    out = {"solved": solved, "crashed": crashed, "steps": steps, "final_state": list(z)}
    if record:
        out["states"] = np.array(states)
    return out
