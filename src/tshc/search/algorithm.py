"""Algorithm 1 (TSHC, Plessen 2017) as a small ask/tell optimiser with explicit state and no I/O.

The rollouts (steps 7-22) are not done here: :meth:`TSHCState.ask` hands out the ``n`` perturbed
candidates (step 8), the caller evaluates them on every task (``tshc.engine.evaluate``), and
:meth:`TSHCState.tell` does the selection (steps 23-32), the sigma update (steps 33-37),
``theta <- theta_{i*}`` (step 38) and the optional early break (steps 39-41), then starts the next restart
(steps 3-4) or sets ``done``.

Step numbers are the line numbers of Algorithm 1 as typeset (comment lines count; they agree with the paper's
own references: step 6 for a per-iteration sigma, 8 the perturbation, 21 the task break, 25/29 the two
hill-climbing selections, 34-37 the adaptive sigma, 41 the optional break).

Randomness: ONE ``numpy.random.Generator(PCG64(seed))``, consumed in this fixed order:

1. at each restart (step 4): ``theta = rng.normal(0, init_std, n_params)`` (the same draw as
   ``tshc.problem.networks.MLP.init``), then, for ``SigmaRule(mode="random", per="restart")`` only,
   ``sigma = rng.uniform(lo, hi)``;
2. at each iteration, in :meth:`TSHCState.ask`: for ``per="iteration"`` only ``sigma = rng.uniform(lo, hi)``
   (step 6), then ``zeta = rng.standard_normal((n, n_params))`` (step 8).

Nothing else draws from it, so the same seed and config give bit-identical candidates, theta* and history,
whatever evaluates the candidates. Restart and iteration indices are 0-based here (the paper counts from 1).

That is ``TSHCConfig(noise="pcg")``, the default. ``noise="counter"`` (opt-in, for distributed evaluation) draws
the perturbations zeta from a counter-based stream instead, so that any process can regenerate any rows alone:
row j of iteration (restart r, iteration i) is ``Generator(Philox(key=K, counter=[0, j, 0, 0]))
.standard_normal(n_params)`` with the Philox4x64 key ``K = SeedSequence(seed, spawn_key=(r, i))
.generate_state(2, uint64)`` (counter word 1 = j: each row owns 2^64 blocks, so rows never overlap). The PCG64
generator above then draws only the restart theta and the sigmas (items 1 and 2 without zeta), in the same order.
:meth:`TSHCState.ask_spec` hands out the compact :class:`CandidateSpec` (theta, sigma, key, n) instead of the
n x n_params matrix, and :func:`candidate_rows` (``spec.rows(j0, j1)``) materialises rows j0..j1-1; the rows are
bit-identical whatever the split (``theta + sigma * zeta`` is the same elementwise arithmetic), so theta* does
not depend on how many workers evaluate the candidates or how the batch is chunked. ``ask`` returns the same
candidates, materialised whole.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import asdict, dataclass, field, fields
from typing import Any

import numpy as np

from tshc.files.validate import integer, keys, number, table

SIGMA_MODES = ("constant", "random", "log_random", "adaptive")
SIGMA_PER = ("restart", "iteration")
#: the fields of a :class:`SigmaRule` each mode uses (what ``to_dict`` records)
SIGMA_FIELDS = {
    "constant": ("value",),
    "random": ("lo", "hi", "per"),
    "log_random": ("lo", "hi", "per"),
    "adaptive": ("beta", "sigma_min", "sigma_max"),
}
SELECTIONS = ("return", "tasks")
NOISES = ("pcg", "counter")
STATE_FORMAT = "tshc-state/1"


def _check_positive_float(name: str, v: Any, allow_zero: bool = False) -> None:
    number(v, name, lo=0.0, lo_open=not allow_zero)


def _check_int(name: str, v: Any, lo: int) -> None:
    integer(v, name, lo)


def _check_keys(name: str, d: dict, cls: type) -> None:
    keys(table(d, name), name, [f.name for f in fields(cls)])


@dataclass(frozen=True)
class SigmaRule:
    """How sigma_pert is chosen (paper Sect. III-D, the paragraph before Algorithm 1).

    - ``constant``: sigma = ``value`` throughout.
    - ``random``: sigma ~ U[``lo``, ``hi``], drawn at step 4 once per restart (``per="restart"``) or at step 6
      once per iteration (``per="iteration"``; Exp. 3 uses U[10, 1000] per iteration).
    - ``log_random`` (ours): as ``random`` with log sigma ~ U[log ``lo``, log ``hi``], the same share of draws in
      every decade, from the same one uniform draw.
    - ``adaptive``: sigma = ``sigma_max`` at each restart (step 4); divided by ``beta`` (floored at
      ``sigma_min``) when N^{tasks,*} grows, multiplied by ``beta`` (capped at ``sigma_max``) when it shrinks
      (steps 34-37).

    Every field is validated whatever the mode. ``sigma_min`` is not given in the paper (chosen here).
    """

    mode: str = "adaptive"
    value: float = 10.0
    lo: float = 10.0
    hi: float = 1000.0
    per: str = "iteration"
    beta: float = 2.0
    sigma_min: float = 0.01
    sigma_max: float = 10.0

    def __post_init__(self) -> None:
        p = "tshc.sigma"
        if self.mode not in SIGMA_MODES:
            raise ValueError(f"{p}.mode: {self.mode!r} is not one of {', '.join(SIGMA_MODES)}")
        if self.per not in SIGMA_PER:
            raise ValueError(f"{p}.per: {self.per!r} is not one of {', '.join(SIGMA_PER)}")
        _check_positive_float(f"{p}.value", self.value)
        _check_positive_float(f"{p}.lo", self.lo)
        _check_positive_float(f"{p}.hi", self.hi)
        if self.hi < self.lo:
            raise ValueError(f"{p}.hi: {self.hi!r} must be >= lo = {self.lo!r}")
        if not (
            isinstance(self.beta, (int, float, np.integer, np.floating))
            and not isinstance(self.beta, bool)
            and math.isfinite(self.beta)
            and self.beta > 1
        ):
            raise ValueError(f"{p}.beta: {self.beta!r} must be > 1 (a finite number)")
        _check_positive_float(f"{p}.sigma_min", self.sigma_min)
        _check_positive_float(f"{p}.sigma_max", self.sigma_max)
        if self.sigma_max < self.sigma_min:
            raise ValueError(f"{p}.sigma_max: {self.sigma_max!r} must be >= sigma_min = {self.sigma_min!r}")
        for k in ("value", "lo", "hi", "beta", "sigma_min", "sigma_max"):
            object.__setattr__(self, k, float(getattr(self, k)))

    def to_dict(self) -> dict:
        """``mode`` and the fields that mode uses (:data:`SIGMA_FIELDS`); ``from_dict`` gives the rule back, the
        unused fields at their defaults."""
        return {"mode": self.mode, **{k: getattr(self, k) for k in SIGMA_FIELDS[self.mode]}}

    @classmethod
    def from_dict(cls, d: dict) -> SigmaRule:
        _check_keys("tshc.sigma", d, cls)
        return cls(**d)


@dataclass(frozen=True)
class TSHCConfig:
    """Hyper-parameters of Algorithm 1 (step 1). Defaults: the paper's Exp. 2 (3 restarts, 100 iterations,
    n = 100, adaptive sigma with beta = 2, sigma_max = 10).

    ``early_break`` is the optional step 41 (stop a restart once all tasks are solved); ``False`` keeps
    iterating up to ``n_iter`` (the paper's refinement). ``init_std``: restart init N(0, init_std^2) (semantics §5).

    Variants beyond the paper, off by default:

    - ``selection="tasks"``: steps 29-31 rank partial solutions by tasks solved N first and J second (the paper's
      alternative criterion for step 29, with J breaking ties), so the anytime best never trades a solved task
      for speed. ``"return"`` (default) is step 29 as written: argmax J.
    - ``elitism=True``: step 38 keeps the current theta unless i* scores at least as well as it did (its score
      from the iteration that selected it; rollouts are deterministic). Scores: full solvers by P, others by the
      selection criterion; a full solver beats any partial one.

    ``noise``: the stream of the perturbations zeta (module doc): ``"pcg"`` (default, the one PCG64 generator) or
    ``"counter"`` (Philox keyed by (seed, restart, iteration), any rows regenerable alone; for the ray backend).
    """

    n_restarts: int = 3
    n_iter: int = 100
    n: int = 100
    sigma: SigmaRule = field(default_factory=SigmaRule)
    early_break: bool = True
    init_std: float = 0.001
    selection: str = "return"
    elitism: bool = False
    noise: str = "pcg"

    def __post_init__(self) -> None:
        _check_int("tshc.n_restarts", self.n_restarts, 1)
        _check_int("tshc.n_iter", self.n_iter, 1)
        _check_int("tshc.n", self.n, 1)
        if not isinstance(self.sigma, SigmaRule):
            raise ValueError(f"tshc.sigma: expected a SigmaRule, got {type(self.sigma).__name__}")
        if not isinstance(self.early_break, (bool, np.bool_)):
            raise ValueError(f"tshc.early_break: {self.early_break!r} must be true or false")
        _check_positive_float("tshc.init_std", self.init_std, allow_zero=True)
        if self.selection not in SELECTIONS:
            raise ValueError(f"tshc.selection: {self.selection!r} is not one of {', '.join(SELECTIONS)}")
        if not isinstance(self.elitism, (bool, np.bool_)):
            raise ValueError(f"tshc.elitism: {self.elitism!r} must be true or false")
        object.__setattr__(self, "elitism", bool(self.elitism))
        if self.noise not in NOISES:
            raise ValueError(f"tshc.noise: {self.noise!r} is not one of {', '.join(NOISES)}")
        for k in ("n_restarts", "n_iter", "n"):
            object.__setattr__(self, k, int(getattr(self, k)))
        object.__setattr__(self, "early_break", bool(self.early_break))
        object.__setattr__(self, "init_std", float(self.init_std))

    def to_dict(self) -> dict:
        return {
            "n_restarts": self.n_restarts,
            "n_iter": self.n_iter,
            "n": self.n,
            "sigma": self.sigma.to_dict(),
            "early_break": self.early_break,
            "init_std": self.init_std,
            "selection": self.selection,
            "elitism": self.elitism,
            "noise": self.noise,
        }

    @classmethod
    def from_dict(cls, d: dict) -> TSHCConfig:
        _check_keys("tshc", d, cls)
        d = dict(d)
        if "sigma" in d:
            s = d["sigma"]
            d["sigma"] = s if isinstance(s, SigmaRule) else SigmaRule.from_dict(s)
        return cls(**d)


@dataclass(frozen=True)
class IterationRecord:
    """What one ``tell`` decided: i* and its N_{i*} (= N^{tasks,*}, step 32), P_{i*}, J_{i*}; the sigma that
    generated the candidates; whether (theta*, N*, P*, J*) changed; whether the restart ended here."""

    restart: int
    iteration: int
    sigma: float
    n_tasks_star: int
    best_path: float
    best_ret: float
    i_star: int
    improved_best: bool
    early_break: bool
    restart_ended: bool
    #: theta_{i*} itself (not part of the record's dict: logs keep numbers, not weight vectors)
    theta_i_star: np.ndarray | None = field(default=None, repr=False, compare=False)

    def to_dict(self) -> dict:
        d = asdict(self)
        d.pop("theta_i_star")
        return d


def noise_key(seed: int, restart: int, iteration: int) -> tuple[int, int]:
    """The Philox4x64 key of the counter stream of iteration (``restart``, ``iteration``) (module doc)."""
    k = np.random.SeedSequence(int(seed), spawn_key=(int(restart), int(iteration))).generate_state(2, np.uint64)
    return int(k[0]), int(k[1])


@dataclass(frozen=True)
class CandidateSpec:
    """The n candidates of one iteration without the n x n_params matrix (``noise="counter"``): candidate j is
    ``theta + sigma * zeta_j``, zeta_j the Philox row j of ``key`` (module doc). A few hundred bytes to ship."""

    theta: np.ndarray
    sigma: float
    key: tuple[int, int]
    n: int

    def rows(self, j0: int = 0, j1: int | None = None) -> np.ndarray:
        """Candidates j0..j1-1 (default: all), float64 [j1 - j0, n_params]; see :func:`candidate_rows`."""
        return candidate_rows(self, j0, self.n if j1 is None else j1)


def candidate_rows(spec: CandidateSpec, j0: int, j1: int) -> np.ndarray:
    """Materialise candidates ``j0 <= j < j1`` of ``spec``: bit-identical to the same rows of ``spec.rows()``."""
    if not (isinstance(j0, (int, np.integer)) and isinstance(j1, (int, np.integer)) and 0 <= j0 <= j1 <= spec.n):
        raise ValueError(f"rows: [{j0!r}, {j1!r}) must be integers with 0 <= j0 <= j1 <= n = {spec.n}")
    theta = np.asarray(spec.theta, dtype=np.float64)
    key = np.array(spec.key, dtype=np.uint64)
    zeta = np.empty((int(j1) - int(j0), theta.size))
    for r, j in enumerate(range(int(j0), int(j1))):
        bg = np.random.Philox(key=key, counter=np.array([0, j, 0, 0], dtype=np.uint64))
        zeta[r] = np.random.Generator(bg).standard_normal(theta.size)
    return theta[None, :] + spec.sigma * zeta  # step 8


def _enc(x: float) -> float | str:
    """Float for JSON without the non-standard Infinity/NaN tokens."""
    x = float(x)
    return x if math.isfinite(x) else repr(x)


def _dec(x: float | str) -> float:
    return float(x)


def _enc_arr(a: np.ndarray | None) -> list | None:
    if a is None:
        return None
    a = np.asarray(a, dtype=np.float64)
    return a.tolist() if np.all(np.isfinite(a)) else [_enc(v) for v in a.ravel()]


def _dec_arr(v: list | None) -> np.ndarray | None:
    return None if v is None else np.array([float(x) for x in v], dtype=np.float64)


def _safe(a: np.ndarray) -> np.ndarray:
    """NaN -> -inf, so a NaN P or J never wins a comparison."""
    a = np.asarray(a, dtype=np.float64)
    return np.where(np.isnan(a), -np.inf, a)


class TSHCState:
    """The explicit state of Algorithm 1 between two evaluations; create it with :func:`init`.

    Anytime output (step 42): ``theta_star``, ``n_star``, ``p_star``, ``j_star``.

    Selection (steps 24-31), as implemented:

    - some candidate solves all tasks: i* = argmax P_i among those with N_i = N_tasks; (theta*, N*, P*, J*) is
      replaced when P_{i*} > P*_full, the P of the best FULL solution so far (-inf until one exists);
    - otherwise: i* = argmax_i J_i; replaced when J_{i*} > J* and no full solution has been found yet.

    Ties go to the lowest index; NaN P or J count as -inf. J* starts at -inf, not 0 (semantics §6 correction).

    Interpretation: read literally, step 31 stores P* <- P_{i*} of a PARTIAL solution and step 30 then
    tests ``P* == -inf``; that would freeze the anytime best after its first update, and step 26 would make
    every later full solution compete against a partial solution's path length. We implement the intent: the
    partial branch may update while no full solution exists, and the full branch compares against the best
    full solution's P.
    ``p_star`` still reports P_{i*} of whatever is stored (as step 31 says).

    No elitism: theta <- theta_{i*} every iteration even when worse (step 38).
    """

    def __init__(
        self, config: TSHCConfig, n_params: int, n_tasks: int, seed: int, init_mean: np.ndarray | None = None
    ) -> None:
        if not isinstance(config, TSHCConfig):
            raise ValueError(f"tshc: expected a TSHCConfig, got {type(config).__name__}")
        _check_int("n_params", n_params, 1)
        _check_int("n_tasks", n_tasks, 1)
        _check_int("seed", seed, 0)
        self.config = config
        self.n_params = int(n_params)
        self.n_tasks = int(n_tasks)
        self.seed = int(seed)
        self.init_mean = _init_mean(init_mean, self.n_params)  # LSTM: forget-gate biases at mean 1
        self.rng = np.random.Generator(np.random.PCG64(self.seed))
        # step 2 (with J* = -inf, semantics §6)
        self.theta_star: np.ndarray | None = None
        self.n_star = 0
        self.p_star = -math.inf
        self.j_star = -math.inf
        self.restart = 0
        self.iteration = 0
        self.done = False
        self.theta = np.zeros(self.n_params)
        self.sigma = math.nan
        self.n_old = 0
        self._pending: np.ndarray | None = None
        self._spec: CandidateSpec | None = None
        self._pre_ask: tuple[Mapping[str, Any], float] | None = None  # (generator state, sigma) before ask
        self._begin_restart()

    # ---- anytime output -------------------------------------------------------------------------------
    @property
    def full_found(self) -> bool:
        """Whether theta* solves every task (only the full branch can store N* = N_tasks)."""
        return self.theta_star is not None and self.n_star == self.n_tasks

    @property
    def best_full_path(self) -> float:
        """P of the best full solution so far, -inf until one exists (what step 26 compares against)."""
        return self.p_star if self.full_found else -math.inf

    @property
    def best(self) -> tuple[np.ndarray | None, int, float, float]:
        """(theta*, N*, P*, J*), the output of Algorithm 1."""
        th = None if self.theta_star is None else self.theta_star.copy()
        return th, self.n_star, self.p_star, self.j_star

    # ---- steps 3-4 ------------------------------------------------------------------------------------
    def _begin_restart(self) -> None:
        cfg, rule = self.config, self.config.sigma
        self.theta = self.rng.normal(0.0, cfg.init_std, self.n_params)  # step 4: theta at random (MLP.init)
        if self.init_mean is not None:  # RecurrentNet.init: LSTM forget-gate biases at mean 1
            self.theta = self.theta + self.init_mean
        if rule.mode == "constant":
            self.sigma = rule.value
        elif rule.mode in ("random", "log_random"):
            # step 4 (per restart); per iteration it is redrawn at step 6 in ask()
            self.sigma = self._random_sigma() if rule.per == "restart" else math.nan
        else:
            self.sigma = rule.sigma_max  # step 4: sigma <- sigma_max
        self.n_old = 0  # step 4: N_old <- 0
        self.theta_score: tuple = (-math.inf,)  # elitism: the fresh theta has no score yet
        self.iteration = 0

    def _random_sigma(self) -> float:
        """One draw of sigma for the ``random`` / ``log_random`` rules (one uniform from the generator)."""
        rule = self.config.sigma
        if rule.mode == "log_random":
            return float(math.exp(self.rng.uniform(math.log(rule.lo), math.log(rule.hi))))
        return float(self.rng.uniform(rule.lo, rule.hi))

    # ---- steps 5-8 ------------------------------------------------------------------------------------
    def _draw(self) -> None:
        """Steps 6 and 8 once per iteration: sigma, then zeta (pcg) or the candidate spec (counter)."""
        if self.done:
            raise RuntimeError("tshc: the run is done (all restarts used); nothing to ask")
        if self._pending is not None or self._spec is not None:
            return
        self._pre_ask = (self.rng.bit_generator.state, self.sigma)
        rule = self.config.sigma
        if rule.mode in ("random", "log_random") and rule.per == "iteration":
            self.sigma = self._random_sigma()  # step 6
        if self.config.noise == "counter":
            key = noise_key(self.seed, self.restart, self.iteration)
            self._spec = CandidateSpec(theta=self.theta.copy(), sigma=float(self.sigma), key=key, n=self.config.n)
        else:
            zeta = self.rng.standard_normal((self.config.n, self.n_params))
            self._pending = self.theta[None, :] + self.sigma * zeta  # step 8

    def ask(self) -> np.ndarray:
        """The n candidates theta + sigma * zeta, float64 [n, n_params] (step 8). Calling it again before
        ``tell`` returns the same candidates without drawing."""
        self._draw()
        if self._pending is None:
            assert self._spec is not None
            self._pending = self._spec.rows()
        return self._pending.copy()

    def ask_spec(self) -> CandidateSpec:
        """The candidates of this iteration as a :class:`CandidateSpec` (``noise="counter"`` only): the same
        candidates ``ask`` returns, for an evaluator that materialises its own rows (``spec.rows(j0, j1)``)."""
        if self.config.noise != "counter":
            raise ValueError(
                f"tshc.noise: {self.config.noise!r} has no candidate spec (zeta comes from one sequential stream); "
                "use noise = 'counter'"
            )
        self._draw()
        assert self._spec is not None
        return self._spec

    # ---- steps 23-41 ----------------------------------------------------------------------------------
    def tell(self, result: Any) -> IterationRecord:
        """Select i* from the evaluation of the last ``ask`` (an ``EvalResult``, or anything with
        ``solved``, ``path`` and ``ret`` arrays [n, n_tasks]), update (theta*, N*, P*, J*), sigma and theta,
        and move on."""
        if self._pending is None and self._spec is None:
            raise RuntimeError("tshc: tell() needs the candidates of a previous ask()")
        pending, spec = self._pending, self._spec

        def candidate(i: int) -> np.ndarray:
            if pending is not None:
                return pending[i]
            assert spec is not None
            return spec.rows(i, i + 1)[0]

        want = (self.config.n, self.n_tasks)
        solved = np.asarray(result.solved, dtype=bool)
        path, ret = np.asarray(result.path, dtype=np.float64), np.asarray(result.ret, dtype=np.float64)
        for name, a in (("solved", solved), ("path", path), ("ret", ret)):
            if a.shape != want:
                raise ValueError(f"result.{name}: shape {a.shape} must be [n, n_tasks] = {list(want)}")
        N = solved.sum(axis=1)  # step 22
        P = _safe(path.sum(axis=1))  # step 17, NaN -> -inf
        J = _safe(ret.sum(axis=1))  # step 18, NaN -> -inf
        improved = False
        if N.max() == self.n_tasks:  # step 24
            full = np.flatnonzero(N == self.n_tasks)
            i_star = int(full[np.argmax(P[full])])  # step 25 (argmax: first maximum = lowest index)
            if P[i_star] > self.best_full_path:  # step 26 (against the best FULL solution, see class doc)
                self._store(candidate(i_star), self.n_tasks, P[i_star], J[i_star])  # step 27
                improved = True
        elif self.config.selection == "tasks":  # variant: N first, J breaks ties
            i_star = int(np.lexsort((-J, -N))[0])  # first index among the maxima of (N, J)
            if (int(N[i_star]), J[i_star]) > (self.n_star, self.j_star) and not self.full_found:
                self._store(candidate(i_star), int(N[i_star]), P[i_star], J[i_star])
                improved = True
        else:  # step 28
            i_star = int(np.argmax(J))  # step 29
            if J[i_star] > self.j_star and not self.full_found:  # step 30 (intent: no full solution yet)
                self._store(candidate(i_star), int(N[i_star]), P[i_star], J[i_star])  # step 31
                improved = True
        n_tasks_star = int(N[i_star])  # step 32
        theta_i = candidate(i_star).copy()
        sigma_used = float(self.sigma)
        rule = self.config.sigma
        if rule.mode == "adaptive":  # steps 33-37
            if n_tasks_star > self.n_old:
                self.sigma = max(self.sigma / rule.beta, rule.sigma_min)  # step 35
            elif n_tasks_star < self.n_old:
                self.sigma = min(rule.beta * self.sigma, rule.sigma_max)  # step 37
        score = self._score(int(N[i_star]), float(P[i_star]), float(J[i_star]))
        if not self.config.elitism or score >= self.theta_score:
            self.theta = theta_i.copy()  # step 38 (the paper: always, no elitism)
            self.theta_score = score
        self.n_old = n_tasks_star  # step 38
        brk = self.config.early_break and n_tasks_star == self.n_tasks  # steps 39-41
        rec_restart, rec_iter = self.restart, self.iteration
        self._pending, self._spec, self._pre_ask = None, None, None
        self.iteration += 1
        ended = brk or self.iteration >= self.config.n_iter
        if ended:
            self.restart += 1
            if self.restart >= self.config.n_restarts:
                self.done = True
            else:
                self._begin_restart()  # steps 3-4
        return IterationRecord(
            restart=rec_restart,
            iteration=rec_iter,
            sigma=sigma_used,
            n_tasks_star=n_tasks_star,
            best_path=float(P[i_star]),
            best_ret=float(J[i_star]),
            i_star=i_star,
            improved_best=improved,
            early_break=bool(brk),
            restart_ended=ended,
            theta_i_star=theta_i,
        )

    def adopt(self, theta: np.ndarray, n: int, p: float, j: float) -> None:
        """Warm start: ``theta``, scored on this state's tasks (N tasks solved, P, J), becomes the current theta
        with that score (what elitism compares against) and the best so far, so a continued search never ends
        below the controller it started from."""
        theta = np.asarray(theta, dtype=np.float64).reshape(-1)
        if theta.shape != (self.n_params,):
            raise ValueError(f"theta: {theta.size} parameters, the state has {self.n_params}")
        self.theta = theta.copy()
        self.theta_score = self._score(int(n), float(p), float(j))
        if int(n) == self.n_tasks and float(p) > self.best_full_path:
            self._store(theta, int(n), float(p), float(j))
        elif not self.full_found and (int(n), float(j)) > (self.n_star, self.j_star):
            self._store(theta, int(n), float(p), float(j))

    def _score(self, n: int, p: float, j: float) -> tuple:
        """Comparable score of a selected candidate for elitism: full solvers by P above every partial one;
        partial ones by J (``selection="return"``) or by (N, J) (``"tasks"``)."""
        if n == self.n_tasks:
            return (1, p, 0.0)
        return (0, float(n), j) if self.config.selection == "tasks" else (0, j, 0.0)

    def _store(self, theta: np.ndarray, n: int, p: float, j: float) -> None:
        self.theta_star = np.array(theta, dtype=np.float64, copy=True)
        self.n_star, self.p_star, self.j_star = int(n), float(p), float(j)

    # ---- checkpoints ----------------------------------------------------------------------------------
    def state_dict(self) -> dict:
        """A JSON-serialisable snapshot (no Infinity/NaN tokens: non-finite floats are strings). Taken between
        ``ask`` and ``tell``, it records the state before that ``ask``, which ``from_state_dict`` replays."""
        if self._pre_ask is None:
            rng_state, sigma = self.rng.bit_generator.state, self.sigma
        else:
            rng_state, sigma = self._pre_ask
        return {
            "format": STATE_FORMAT,
            "config": self.config.to_dict(),
            "n_params": self.n_params,
            "n_tasks": self.n_tasks,
            "seed": self.seed,
            "rng": rng_state,
            "restart": self.restart,
            "iteration": self.iteration,
            "done": self.done,
            "theta": _enc_arr(self.theta),
            "sigma": _enc(sigma),
            "n_old": self.n_old,
            "theta_score": [_enc(x) for x in self.theta_score],
            "theta_star": _enc_arr(self.theta_star),
            "n_star": self.n_star,
            "p_star": _enc(self.p_star),
            "j_star": _enc(self.j_star),
            "pending": self._pending is not None or self._spec is not None,
            **({} if self.init_mean is None else {"init_mean": _enc_arr(self.init_mean)}),
        }

    @classmethod
    def from_state_dict(cls, d: dict) -> TSHCState:
        """Rebuild a state from :meth:`state_dict`; it continues bit-identically."""
        if d.get("format") != STATE_FORMAT:
            raise ValueError(f"state.format: {d.get('format')!r} is not {STATE_FORMAT!r}")
        self = cls.__new__(cls)
        self.config = TSHCConfig.from_dict(d["config"])
        self.n_params, self.n_tasks, self.seed = int(d["n_params"]), int(d["n_tasks"]), int(d["seed"])
        self.init_mean = _init_mean(_dec_arr(d["init_mean"]) if "init_mean" in d else None, self.n_params)
        self.rng = np.random.Generator(np.random.PCG64())
        self.rng.bit_generator.state = d["rng"]
        self.restart, self.iteration, self.done = int(d["restart"]), int(d["iteration"]), bool(d["done"])
        theta = _dec_arr(d["theta"])
        if theta is None:
            raise ValueError("state.theta: missing")
        self.theta = theta
        self.sigma = _dec(d["sigma"])
        self.n_old = int(d["n_old"])
        self.theta_score = tuple(_dec(x) for x in d.get("theta_score", [_enc(-math.inf)]))
        self.theta_star = _dec_arr(d["theta_star"])
        self.n_star, self.p_star, self.j_star = int(d["n_star"]), _dec(d["p_star"]), _dec(d["j_star"])
        self._pending, self._spec, self._pre_ask = None, None, None
        if d.get("pending"):
            self.ask()
        return self


def _init_mean(mean: np.ndarray | None, n_params: int) -> np.ndarray | None:
    """The mean of step 4's initialisation (``network.init_mean()``), checked; None: zero mean."""
    if mean is None:
        return None
    mean = np.array(mean, dtype=np.float64).reshape(-1)
    if mean.shape != (n_params,) or not np.all(np.isfinite(mean)):
        raise ValueError(f"init_mean: needs {n_params} finite numbers, got shape {list(mean.shape)}")
    return mean


def init(config: TSHCConfig, n_params: int, n_tasks: int, seed: int, init_mean: np.ndarray | None = None) -> TSHCState:
    """Steps 1-4: a fresh state for ``n_params`` parameters and ``n_tasks`` tasks, first restart begun.
    ``init_mean``: the mean of step 4's initialisation (``problem.network.init_mean()``; None: zero)."""
    return TSHCState(config, n_params, n_tasks, seed, init_mean)
