"""Controller networks (paper Sect. III-A, semantics §5): tanh MLPs and LSTM / GRU controllers over a flat theta.

theta concatenates, layer by layer, the weight matrix ``W`` (shape [out, in], row-major) and then the bias ``b``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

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
        """Restart initialisation: every weight and bias from N(0, std^2) (semantics §5)."""
        return rng.normal(0.0, std, self.n_params)

    def forward(self, theta: np.ndarray, s: np.ndarray) -> np.ndarray:
        """Outputs for inputs ``s`` [..., n_in]; theta [n_params] or batched [..., n_params] matching s."""
        h = np.asarray(s, dtype=np.float64)
        for W, b in self.unflatten(theta):
            h = np.tanh(np.einsum("...oi,...i->...o", W, h) + b)
        return h

    @property
    def kind(self) -> str:
        return "mlp"

    def init_mean(self) -> None:
        """Mean of the restart initialisation: None (every parameter has mean 0, semantics §5)."""
        return None

    def initial_state(self) -> None:
        """An MLP has no state; ``step`` takes and returns None (Alg. 1 step 11 is a no-op)."""
        return None

    def step(self, theta: np.ndarray, s: np.ndarray, state: Any = None) -> tuple[np.ndarray, None]:
        """``(forward(theta, s), None)``: the stateless twin of :meth:`RecurrentNet.step`."""
        return self.forward(theta, s), None

    def named_params(self, theta: np.ndarray) -> dict:
        """``{"W0": [[...]], "b0": [...], ...}`` as nested lists, for the controller file."""
        out = {}
        for k, (W, b) in enumerate(self.unflatten(np.asarray(theta, dtype=np.float64))):
            out[f"W{k}"] = W.tolist()
            out[f"b{k}"] = b.tolist()
        return out


#: Recurrent network kinds (paper Sect. III-A, semantics §5) and their gates per hidden unit, in theta's order.
RECURRENT_KINDS = ("lstm", "gru")
GATES = {"lstm": ("i", "f", "g", "o"), "gru": ("r", "z", "n")}
#: LSTM forget-gate biases start at mean 1 (paper Sect. III-A, after Jozefowicz et al. 2015).
FORGET_BIAS_MEAN = 1.0
NETWORK_KINDS = ("mlp", *RECURRENT_KINDS)


def sigmoid(x: np.ndarray) -> np.ndarray:
    """The logistic function ``1 / (1 + exp(-x))`` of the published gate equations."""
    x = np.asarray(x, dtype=np.float64)
    with np.errstate(over="ignore"):
        return 1.0 / (1.0 + np.exp(-x))


@dataclass(frozen=True)
class RecurrentNet:
    """A recurrent stack followed by a tanh dense output layer (paper Sect. III-A, semantics §5).

    ``layers = (n_in, H_1, ..., H_k, n_out)``: k >= 1 recurrent layers of H_l units, then ``u = tanh(W h_k + b)``.
    ``kind="lstm"``: LSTM with peephole connections (Gers, Schraudolph & Schmidhuber 2002), gates in the order
    i, f, g, o::

        i = sigma(W_i x + U_i h + p_i * c + b_i)        f = sigma(W_f x + U_f h + p_f * c + b_f)
        g = tanh(W_g x + U_g h + b_g)                   c' = f * c + i * g
        o = sigma(W_o x + U_o h + p_o * c' + b_o)       h' = o * tanh(c')

    ``kind="gru"``: GRU (Cho et al. 2014), gates r, z, n::

        r = sigma(W_r x + U_r h + b_r)    z = sigma(W_z x + U_z h + b_z)
        n = tanh(W_n x + U_n (r * h) + b_n)             h' = z * h + (1 - z) * n

    theta, per recurrent layer: ``W`` [G*H, n_in] row-major (gate-major rows: gate q, unit k is row q*H + k), ``U``
    [G*H, H], ``b`` [G*H], and for the LSTM the peepholes ``p`` [3*H] (p_i, p_f, p_o); then the dense layer's
    ``W`` [n_out, H_k] and ``b`` [n_out]. The state (c and h, or h) is zero at every task start (Alg. 1 step 11).
    """

    kind: str
    layers: tuple[int, ...]

    def __post_init__(self) -> None:
        if self.kind not in RECURRENT_KINDS:
            raise ValueError(f"network.kind: {self.kind!r} is not one of {', '.join(RECURRENT_KINDS)}")
        layers = tuple(int(n) for n in self.layers)
        object.__setattr__(self, "layers", layers)
        if len(layers) < 3 or any(n < 1 for n in layers):
            raise ValueError(
                f"network.layers: {list(layers)} must list >= 3 sizes (inputs, >= 1 recurrent layer, outputs), "
                "each >= 1"
            )

    @property
    def n_gates(self) -> int:
        return len(GATES[self.kind])

    @property
    def n_in(self) -> int:
        return self.layers[0]

    @property
    def n_out(self) -> int:
        return self.layers[-1]

    @property
    def hidden(self) -> tuple[int, ...]:
        return self.layers[1:-1]

    @property
    def n_state(self) -> int:
        """Numbers of state per rollout: c and h of every LSTM layer, h of every GRU layer."""
        return (2 if self.kind == "lstm" else 1) * sum(self.hidden)

    def offsets(self) -> list[dict]:
        """Per layer the offsets into theta: recurrent layers ``{n_in, H, W, U, b[, p]}``, then the dense layer
        ``{n_in, n_out, W, b}``."""
        out, k, G = [], 0, self.n_gates
        for i, H in zip(self.layers[:-2], self.layers[1:-1], strict=True):
            d = {"n_in": i, "H": H, "W": k, "U": k + G * H * i, "b": k + G * H * (i + H)}
            k = d["b"] + G * H
            if self.kind == "lstm":
                d["p"] = k
                k += 3 * H
            out.append(d)
        i, o = self.layers[-2], self.layers[-1]
        out.append({"n_in": i, "n_out": o, "W": k, "b": k + o * i})
        return out

    @property
    def n_params(self) -> int:
        last = self.offsets()[-1]
        return last["b"] + last["n_out"]

    def unflatten(self, theta: np.ndarray) -> list[dict]:
        """Views of a theta of shape [..., n_params]: ``[{"W", "U", "b"[, "p"]}, ..., {"W", "b"}]``."""
        theta = np.asarray(theta)
        if theta.shape[-1] != self.n_params:
            raise ValueError(
                f"theta has {theta.shape[-1]} entries, network {self.kind} {list(self.layers)} needs {self.n_params}"
            )
        lead, G = theta.shape[:-1], self.n_gates
        out = []
        for d in self.offsets()[:-1]:
            i, H = d["n_in"], d["H"]
            layer = {
                "W": theta[..., d["W"] : d["U"]].reshape(*lead, G * H, i),
                "U": theta[..., d["U"] : d["b"]].reshape(*lead, G * H, H),
                "b": theta[..., d["b"] : d["b"] + G * H],
            }
            if self.kind == "lstm":
                layer["p"] = theta[..., d["p"] : d["p"] + 3 * H]
            out.append(layer)
        d = self.offsets()[-1]
        out.append(
            {
                "W": theta[..., d["W"] : d["b"]].reshape(*lead, d["n_out"], d["n_in"]),
                "b": theta[..., d["b"] : d["b"] + d["n_out"]],
            }
        )
        return out

    def flatten(self, params: list[dict]) -> np.ndarray:
        names = ("W", "U", "b", "p")
        return np.concatenate([np.ravel(layer[n]) for layer in params for n in names if n in layer])

    def init_mean(self) -> np.ndarray | None:
        """Mean of the restart initialisation: 1 for every LSTM forget-gate bias, 0 elsewhere (paper Sect. III-A);
        None for the GRU (all zero)."""
        if self.kind != "lstm":
            return None
        mean = np.zeros(self.n_params)
        for d in self.offsets()[:-1]:
            mean[d["b"] + d["H"] : d["b"] + 2 * d["H"]] = FORGET_BIAS_MEAN  # gate f is the second block
        return mean

    def init(self, rng: np.random.Generator, std: float = INIT_STD) -> np.ndarray:
        """Restart initialisation: N(0, std^2) for every parameter, plus 1 on the LSTM forget-gate biases."""
        theta = rng.normal(0.0, std, self.n_params)
        mean = self.init_mean()
        return theta if mean is None else theta + mean

    def initial_state(self) -> list[np.ndarray]:
        """Zero state (Alg. 1 step 11): per layer ``[c, h]`` stacked (LSTM, shape [2, H]) or ``[h]`` (GRU)."""
        rows = 2 if self.kind == "lstm" else 1
        return [np.zeros((rows, H)) for H in self.hidden]

    def step(self, theta: np.ndarray, s: np.ndarray, state: Any) -> tuple[np.ndarray, list[np.ndarray]]:
        """One time step of the published equations (class docstring): ``(u, new_state)``; inputs unchanged.

        ``theta`` [n_params]; ``s`` [..., n_in] and the state (per layer [..., rows, H]) may carry batch axes."""
        params = self.unflatten(np.asarray(theta, dtype=np.float64))
        x = np.asarray(s, dtype=np.float64)
        new_state = []
        for layer, st in zip(params[:-1], state, strict=True):
            H = st.shape[-1]
            W, U, b = layer["W"], layer["U"], layer["b"]
            if self.kind == "lstm":
                c, h = st[..., 0, :], st[..., 1, :]
                a = x @ W.T + h @ U.T + b
                p = layer["p"]
                i = sigmoid(a[..., 0:H] + p[0:H] * c)
                f = sigmoid(a[..., H : 2 * H] + p[H : 2 * H] * c)
                g = np.tanh(a[..., 2 * H : 3 * H])
                c = f * c + i * g
                o = sigmoid(a[..., 3 * H : 4 * H] + p[2 * H : 3 * H] * c)
                h = o * np.tanh(c)
                new_state.append(np.stack([c, h], axis=-2))
            else:
                h = st[..., 0, :]
                a = x @ W[: 2 * H].T + h @ U[: 2 * H].T + b[: 2 * H]
                r, z = sigmoid(a[..., 0:H]), sigmoid(a[..., H : 2 * H])
                n = np.tanh(x @ W[2 * H :].T + (r * h) @ U[2 * H :].T + b[2 * H :])
                h = z * h + (1.0 - z) * n
                new_state.append(h[..., None, :])
            x = h
        out = params[-1]
        return np.tanh(x @ out["W"].T + out["b"]), new_state

    def initial_state_batch(self, n: int) -> list[np.ndarray]:
        """Zero state for ``n`` independent sequences (per layer [n, rows, H])."""
        return [np.zeros((n, *st.shape)) for st in self.initial_state()]

    def forward_sequence(self, theta: np.ndarray, inputs: np.ndarray) -> np.ndarray:
        """Outputs [T, n_out] for an input sequence [T, n_in], starting from the zero state."""
        state = self.initial_state()
        out = []
        for s in np.asarray(inputs, dtype=np.float64):
            u, state = self.step(theta, s, state)
            out.append(u)
        return np.array(out).reshape(-1, self.n_out)

    def named_params(self, theta: np.ndarray) -> dict:
        """``{"W0", "U0", "b0"[, "p0"], ..., "W<k>", "b<k>"}`` as nested lists (k recurrent layers, then dense)."""
        out = {}
        for k, layer in enumerate(self.unflatten(np.asarray(theta, dtype=np.float64))):
            for name in ("W", "U", "b", "p"):
                if name in layer:
                    out[f"{name}{k}"] = layer[name].tolist()
        return out

    def param_names(self) -> list[str]:
        """The keys of :meth:`named_params`, in theta's order."""
        names = []
        for k in range(len(self.hidden)):
            names += [f"W{k}", f"U{k}", f"b{k}"] + ([f"p{k}"] if self.kind == "lstm" else [])
        K = len(self.hidden)
        return names + [f"W{K}", f"b{K}"]


Network = MLP | RecurrentNet


def make_network(kind: str, layers) -> MLP | RecurrentNet:
    """``MLP(layers)`` for ``kind="mlp"``, else ``RecurrentNet(kind, layers)``; ValueError names ``network.kind``."""
    if kind == "mlp":
        return MLP(tuple(layers))
    if kind in RECURRENT_KINDS:
        return RecurrentNet(kind, tuple(layers))
    raise ValueError(f"network.kind: {kind!r} is not one of {', '.join(NETWORK_KINDS)}")


def init_mean_of(problem) -> np.ndarray | None:
    """The mean of a problem's restart initialisation (``problem.network.init_mean()``; None without a network)."""
    net = getattr(problem, "network", None)
    return None if net is None else net.init_mean()
