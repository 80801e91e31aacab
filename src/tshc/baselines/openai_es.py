"""OpenAI-ES (Salimans et al. 2017), the weighted-averaging update the paper contrasts with hill climbing
(Sect. III-E): ``theta <- theta + alpha / (n sigma) * sum_i F_i zeta_i``.

Written as a small ask/tell optimiser over an explicit state, like :mod:`tshc.search.algorithm`; rollouts are done by
the
caller (Experiment 1 uses the same numba engine as TSHC). Salimans et al.'s choices are kept: mirrored sampling
(``zeta`` and ``-zeta``), the centred-rank fitness shaping ``F_i = rank_i / (n - 1) - 0.5``, Adam on the gradient
estimate and an L2 weight decay. With the sparse reward every unsolved rollout has the same return, so the ranks of
ties are broken by candidate order (a stable sort): exactly the "no useful direction" the paper points out.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class ESConfig:
    """Hyper-parameters (defaults: Salimans et al. 2017, MuJoCo: sigma 0.02, alpha 0.01, weight decay 0.005)."""

    population: int = 50
    sigma: float = 0.02
    learning_rate: float = 0.01
    weight_decay: float = 0.005
    beta1: float = 0.9
    beta2: float = 0.999
    eps: float = 1e-8
    init_std: float = 1e-3

    def __post_init__(self) -> None:
        if not (isinstance(self.population, int) and self.population >= 2 and self.population % 2 == 0):
            raise ValueError(f"es.population: {self.population!r} must be an even integer >= 2 (mirrored pairs)")
        for name in ("sigma", "learning_rate", "init_std", "eps"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise ValueError(f"es.{name}: {v!r} must be a finite number > 0")
        if not (math.isfinite(self.weight_decay) and self.weight_decay >= 0):
            raise ValueError(f"es.weight_decay: {self.weight_decay!r} must be a finite number >= 0")
        for name in ("beta1", "beta2"):
            v = getattr(self, name)
            if not (0 <= v < 1):
                raise ValueError(f"es.{name}: {v!r} must lie in [0, 1)")


def centered_ranks(x: np.ndarray) -> np.ndarray:
    """Fitness shaping: ranks of ``x`` mapped onto [-0.5, 0.5] (ties broken by position, stable sort)."""
    x = np.asarray(x, dtype=np.float64).reshape(-1)
    ranks = np.empty(x.size, dtype=np.float64)
    ranks[np.argsort(x, kind="stable")] = np.arange(x.size, dtype=np.float64)
    return ranks / max(x.size - 1, 1) - 0.5


class ESState:
    """theta, the Adam moments and the generator; ``ask`` gives a population, ``tell`` takes its returns."""

    def __init__(self, config: ESConfig, n_params: int, seed: int) -> None:
        self.config = config
        self.rng = np.random.default_rng(seed)
        self.theta = self.rng.normal(0.0, config.init_std, n_params)
        self.m = np.zeros(n_params)
        self.v = np.zeros(n_params)
        self.t = 0
        self._zeta: np.ndarray | None = None

    def ask(self) -> np.ndarray:
        """``population`` candidates ``theta +- sigma * zeta`` (mirrored: row 2k uses +zeta_k, row 2k+1 -zeta_k)."""
        half = self.config.population // 2
        zeta = self.rng.standard_normal((half, self.theta.size))
        self._zeta = zeta
        cand = np.empty((2 * half, self.theta.size))
        cand[0::2] = self.theta + self.config.sigma * zeta
        cand[1::2] = self.theta - self.config.sigma * zeta
        return cand

    def gradient(self, returns: np.ndarray) -> np.ndarray:
        """The ES estimate of grad E[R] (ascent direction) from the shaped returns, plus the weight-decay pull."""
        c = self.config
        if self._zeta is None:
            raise RuntimeError("es: tell() needs the candidates of a previous ask()")
        f = centered_ranks(returns)
        w = f[0::2] - f[1::2]  # mirrored pairs: F(+zeta) - F(-zeta)
        g = w @ self._zeta / (c.population * c.sigma)
        return g - c.weight_decay * self.theta

    def tell(self, returns: np.ndarray) -> np.ndarray:
        """Adam ascent step on the estimate; returns the step taken."""
        c = self.config
        returns = np.asarray(returns, dtype=np.float64).reshape(-1)
        if returns.size != c.population:
            raise ValueError(f"returns: expected {c.population} values, got {returns.size}")
        g = self.gradient(returns)
        self.t += 1
        self.m = c.beta1 * self.m + (1 - c.beta1) * g
        self.v = c.beta2 * self.v + (1 - c.beta2) * g * g
        mhat = self.m / (1 - c.beta1**self.t)
        vhat = self.v / (1 - c.beta2**self.t)
        step = c.learning_rate * mhat / (np.sqrt(vhat) + c.eps)
        self.theta = self.theta + step
        self._zeta = None
        return step
