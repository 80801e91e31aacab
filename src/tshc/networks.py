"""Controller networks (paper Sect. III-A, SPEC 5): tanh MLPs over a flat parameter vector theta.

theta concatenates, layer by layer, the weight matrix ``W`` (shape [out, in], row-major) and then the bias ``b``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

INIT_STD = 0.001


@dataclass(frozen=True)
class MLP:
    """A tanh MLP with the given layer sizes, e.g. ``MLP((5, 8, 2))`` (66 parameters)."""

    layers: tuple[int, ...]

    def __post_init__(self) -> None:
        layers = tuple(int(n) for n in self.layers)
        object.__setattr__(self, "layers", layers)
        if len(layers) < 2 or any(n < 1 for n in layers):
            raise ValueError(f"network.layers: {list(layers)} must list >= 2 sizes, each >= 1")

    @property
    def n_params(self) -> int:
        return sum(o * i + o for i, o in zip(self.layers[:-1], self.layers[1:], strict=True))

    @property
    def n_in(self) -> int:
        return self.layers[0]

    @property
    def n_out(self) -> int:
        return self.layers[-1]

    def offsets(self) -> list[tuple[int, int, int, int]]:
        """Per layer ``(n_in, n_out, offset of W, offset of b)`` into theta."""
        out, k = [], 0
        for i, o in zip(self.layers[:-1], self.layers[1:], strict=True):
            out.append((i, o, k, k + i * o))
            k += i * o + o
        return out

    def unflatten(self, theta: np.ndarray) -> list[tuple[np.ndarray, np.ndarray]]:
        """``[(W, b), ...]`` views of a theta of shape [..., n_params]; W has shape [..., out, in]."""
        theta = np.asarray(theta)
        if theta.shape[-1] != self.n_params:
            raise ValueError(f"theta has {theta.shape[-1]} entries, network {list(self.layers)} needs {self.n_params}")
        lead = theta.shape[:-1]
        return [(theta[..., w:b].reshape(*lead, o, i), theta[..., b : b + o]) for i, o, w, b in self.offsets()]

    def flatten(self, params: list[tuple[np.ndarray, np.ndarray]]) -> np.ndarray:
        return np.concatenate([np.concatenate([np.ravel(W), np.ravel(b)]) for W, b in params])

    def init(self, rng: np.random.Generator, std: float = INIT_STD) -> np.ndarray:
        """Restart initialisation: every weight and bias from N(0, std^2) (SPEC 5)."""
        return rng.normal(0.0, std, self.n_params)

    def forward(self, theta: np.ndarray, s: np.ndarray) -> np.ndarray:
        """Outputs for inputs ``s`` [..., n_in]; theta [n_params] or batched [..., n_params] matching s."""
        h = np.asarray(s, dtype=np.float64)
        for W, b in self.unflatten(theta):
            h = np.tanh(np.einsum("...oi,...i->...o", W, h) + b)
        return h

    def named_params(self, theta: np.ndarray) -> dict:
        """``{"W0": [[...]], "b0": [...], ...}`` as nested lists, for the controller file."""
        out = {}
        for k, (W, b) in enumerate(self.unflatten(np.asarray(theta, dtype=np.float64))):
            out[f"W{k}"] = W.tolist()
            out[f"b{k}"] = b.tolist()
        return out
