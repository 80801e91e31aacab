"""ray backend: the candidates x tasks batch split into row chunks, each evaluated by the numba kernel in a Ray actor.

Needs the optional extra (``pip install 'tshc[ray]'``); nothing else in tshc imports Ray.

- **Workers**: a pool of actors (``num_cpus=cpus_per_worker`` each, numba limited to as many threads) is created
  once per Ray session and grown on demand; a :class:`RayEvaluator` uses ``workers`` of them. The problem goes to
  the object store once per evaluator and is cached in each actor.
- **What is shipped**: for a :class:`tshc.search.algorithm.CandidateSpec` (``TSHCConfig(noise="counter")``) each chunk
  call gets the spec (theta, sigma, stream key, n: a few hundred bytes) and its rows [j0, j1), and the actor
  materialises those rows itself (:func:`tshc.search.algorithm.candidate_rows`); for a plain matrix (``evaluate``, or
  ``noise="pcg"``) each chunk gets its rows.
- **Determinism**: every rollout's result is the kernel's for that rollout alone (semantics §2; ``numba_cpu`` module
  doc) and the rows are regenerated bit for bit, so the assembled :class:`EvalResult` equals
  ``evaluate(problem, thetas, "numba")`` bitwise whatever the number of workers and the chunking.
- **Faults**: a chunk whose actor dies (process killed, node lost) or whose result is lost is resubmitted to the
  least busy other actor of the pool (with one actor: to it, once Ray has restarted it), up to ``max_retries``
  times per chunk; Ray restarts the dead actor (``max_restarts=-1``), and a call that finds an actor still
  restarting (``ActorUnavailableError``) counts as a failure of that attempt.
  Errors raised by the evaluation itself (bad input) are not retried. Test hook: with ``TSHC_RAY_FAULT_FILE=PATH``
  in the workers' environment, the first chunk call that finds PATH removes it and kills its own process
  (``os._exit``).
"""

from __future__ import annotations

import math
import os
import time
import uuid
from collections import deque
from typing import Any

import numpy as np
import ray

from tshc.engine.result import EvalResult
from tshc.problem import Problem
from tshc.problem.tasks import TaskSet
from tshc.search.algorithm import CandidateSpec, candidate_rows

FAULT_ENV = "TSHC_RAY_FAULT_FILE"
PRECISIONS = ("float64", "float32")
#: chunks in flight per actor: the next one waits in the actor's queue while the current one runs
INFLIGHT = 2
#: how long to wait for a restarting actor when it is the only one
UNAVAILABLE_TIMEOUT_S = 120.0

_POOL: dict[str, Any] = {"session": None, "cpus": None, "actors": []}


def _check_int(name: str, v: Any, lo: int) -> int:
    if not (isinstance(v, (int, np.integer)) and not isinstance(v, bool) and v >= lo):
        raise ValueError(f"{name}: {v!r} must be an integer >= {lo}")
    return int(v)


def connect(address: str | None = None, workers: int | None = None) -> dict:
    """Join the Ray cluster at ``address`` (``ray start --head`` prints it; ``"auto"``: the one on this machine) or,
    with ``address=None``, start a local one with ``num_cpus=workers`` (default: all cores) and no dashboard.
    Does nothing when Ray is already initialised. Returns ``{"address", "cpus"}`` of the cluster."""
    if workers is not None:
        _check_int("workers", workers, 1)
    if not ray.is_initialized():
        if address:
            ray.init(address=address, include_dashboard=False, log_to_driver=False)
        else:
            ray.init(num_cpus=workers or os.cpu_count() or 1, include_dashboard=False, log_to_driver=False)
    ctx = ray.get_runtime_context()
    return {"address": ctx.gcs_address, "cpus": int(ray.cluster_resources().get("CPU", 0))}


class _Worker:
    """One pool actor: evaluates row chunks with ``evaluate_numba`` on ``threads`` numba threads."""

    def __init__(self, threads: int) -> None:
        import numba

        numba.set_num_threads(max(1, min(int(threads), numba.config.NUMBA_NUM_THREADS)))  # type: ignore[attr-defined]
        self._problems: dict[str, Problem] = {}

    def pid(self) -> int:
        return os.getpid()

    def _problem(self, token: str, box: list) -> Problem:
        if token not in self._problems:
            if len(self._problems) >= 4:
                self._problems.pop(next(iter(self._problems)))
            self._problems[token] = ray.get(box[0])
        return self._problems[token]

    def warm(self, token: str, box: list, precision: str) -> float:
        """Compile the kernel for the problem's model at ``precision`` (one 2-step rollout); returns seconds."""
        import dataclasses

        from tshc.engine.numba_cpu import evaluate_numba

        t0 = time.perf_counter()
        problem = self._problem(token, box)
        tiny = dataclasses.replace(problem, tasks=TaskSet([dataclasses.replace(problem.tasks[0], t_max=2, t_goal=1)]))
        evaluate_numba(tiny, np.zeros((1, tiny.n_params)), precision=precision)
        return time.perf_counter() - t0

    def run(self, token: str, box: list, payload: Any, j0: int, j1: int, precision: str) -> tuple:
        """Rows [j0, j1) of the batch: (solved, steps, path, ret, final_state)."""
        from tshc.engine.numba_cpu import evaluate_numba

        fault = os.environ.get(FAULT_ENV)
        if fault:
            try:
                os.remove(fault)  # atomic: exactly one call wins
            except FileNotFoundError:
                pass
            else:
                os._exit(1)
        if isinstance(payload, CandidateSpec):
            thetas = candidate_rows(payload, j0, j1)
        else:  # arrays from the object store are read-only, which numba would compile a second kernel for
            thetas = np.array(payload, dtype=np.float64, order="C", copy=True)
        r = evaluate_numba(self._problem(token, box), thetas, precision=precision)
        return r.solved, r.steps, r.path, r.ret, r.final_state


def _session() -> tuple[str, str]:
    ctx = ray.get_runtime_context()
    return ctx.get_job_id(), ctx.get_node_id()


def pool(workers: int, cpus_per_worker: int = 1) -> list:
    """``workers`` actors of the session's pool (created or grown as needed); refuses more than the cluster has."""
    _check_int("workers", workers, 1)
    _check_int("cpus_per_worker", cpus_per_worker, 1)
    if not ray.is_initialized():
        connect()
    session = _session()
    if _POOL["session"] != session or _POOL["cpus"] != cpus_per_worker:
        for a in _POOL["actors"] if _POOL["session"] == session else []:
            ray.kill(a)
        _POOL.update(session=session, cpus=cpus_per_worker, actors=[])
    total = int(ray.cluster_resources().get("CPU", 0))
    if workers * cpus_per_worker > total:
        raise ValueError(
            f"workers: {workers} x {cpus_per_worker} CPU exceeds the cluster's {total} CPUs; "
            f"allowed are 1..{max(1, total // cpus_per_worker)}"
        )
    cls = ray.remote(num_cpus=cpus_per_worker, max_restarts=-1, max_task_retries=0)(_Worker)
    while len(_POOL["actors"]) < workers:
        _POOL["actors"].append(cls.remote(cpus_per_worker))
    return _POOL["actors"][:workers]


def chunk_bounds(n: int, chunk: int) -> list[tuple[int, int]]:
    """Row ranges [j0, j1) of at most ``chunk`` rows covering 0..n-1."""
    return [(j, min(n, j + chunk)) for j in range(0, n, chunk)]


class RayEvaluator:
    """Evaluate batches of ``problem`` on ``workers`` Ray actors (module doc); bitwise equal to the numba backend.

    ``workers``: default all CPUs of the cluster / ``cpus_per_worker``. ``chunk``: rows per Ray call (default
    ceil(n / (2 workers)), so each actor gets two and balances the slow ones). ``max_retries``: resubmissions of a
    chunk whose actor died. ``resubmitted`` counts them.
    """

    def __init__(
        self,
        problem: Problem,
        precision: str = "float64",
        workers: int | None = None,
        chunk: int | None = None,
        cpus_per_worker: int = 1,
        max_retries: int = 3,
    ) -> None:
        if precision not in PRECISIONS:
            raise ValueError(f"precision: {precision!r} is not one of {', '.join(PRECISIONS)}")
        if chunk is not None:
            _check_int("chunk", chunk, 1)
        _check_int("cpus_per_worker", cpus_per_worker, 1)
        self.max_retries = _check_int("max_retries", max_retries, 0)
        if not ray.is_initialized():
            connect()
        if workers is None:
            workers = max(1, int(ray.cluster_resources().get("CPU", 1)) // cpus_per_worker)
        self.workers = _check_int("workers", workers, 1)
        self.actors = pool(self.workers, cpus_per_worker)
        self.problem, self.precision, self.chunk = problem, precision, chunk
        self._token = uuid.uuid4().hex
        self._box = [ray.put(problem)]
        self.resubmitted = 0

    def warm_up(self) -> float:
        """Compile the kernel in every actor (in parallel); returns the wall seconds."""
        t0 = time.perf_counter()
        ray.get([a.warm.remote(self._token, self._box, self.precision) for a in self.actors])
        return time.perf_counter() - t0

    def pids(self) -> list[int]:
        """The worker process ids of the actors (for tests), waiting for restarting ones."""
        return [self._wait_available(a) for a in range(len(self.actors))]

    def _wait_available(self, a: int, timeout_s: float = UNAVAILABLE_TIMEOUT_S) -> int:
        """Block until actor ``a`` answers (Ray restarts a dead one); returns its pid."""
        deadline = time.monotonic() + timeout_s
        while True:
            try:
                return ray.get(self.actors[a].pid.remote())
            except (ray.exceptions.ActorUnavailableError, ray.exceptions.ActorDiedError):
                if time.monotonic() > deadline:
                    raise
                time.sleep(0.2)

    def __call__(self, batch: np.ndarray | CandidateSpec) -> EvalResult:
        return self.evaluate_spec(batch) if isinstance(batch, CandidateSpec) else self.evaluate(batch)

    def evaluate(self, thetas: np.ndarray) -> EvalResult:
        """Every row of ``thetas`` on every task; each chunk ships its rows."""
        thetas = np.ascontiguousarray(np.atleast_2d(np.asarray(thetas, dtype=np.float64)))
        if thetas.shape[1] != self.problem.n_params:
            raise ValueError(
                f"thetas: each candidate needs {self.problem.n_params} parameters for network "
                f"{list(self.problem.network.layers)}, got {thetas.shape[1]}"
            )
        return self._run(thetas.shape[0], lambda j0, j1: thetas[j0:j1].copy())

    def evaluate_spec(self, spec: CandidateSpec) -> EvalResult:
        """The ``spec.n`` candidates of a :class:`CandidateSpec`; each chunk ships only the spec."""
        if np.asarray(spec.theta).size != self.problem.n_params:
            raise ValueError(
                f"spec.theta: needs {self.problem.n_params} parameters for network "
                f"{list(self.problem.network.layers)}, got {np.asarray(spec.theta).size}"
            )
        return self._run(spec.n, lambda j0, j1: spec)

    def _run(self, n: int, payload: Any) -> EvalResult:
        if n == 0:
            T = self.problem.n_tasks
            z = np.zeros((0, T))
            return EvalResult(z.astype(bool), z.astype(np.int64), z, z.copy(), np.zeros((0, T, 4)))
        chunk = self.chunk or math.ceil(n / (2 * self.workers))
        bounds = chunk_bounds(n, chunk)
        retryable = (ray.exceptions.RayActorError, ray.exceptions.WorkerCrashedError, ray.exceptions.ObjectLostError)
        results: list[tuple | None] = [None] * len(bounds)
        pending: dict[Any, tuple[int, int, int]] = {}  # ref -> (chunk, actor, attempt)
        load = [0] * len(self.actors)
        queue = deque(range(len(bounds)))

        def submit(c: int, a: int, attempt: int) -> None:
            j0, j1 = bounds[c]
            ref = self.actors[a].run.remote(self._token, self._box, payload(j0, j1), j0, j1, self.precision)
            pending[ref] = (c, a, attempt)
            load[a] += 1

        while queue and min(load) < INFLIGHT:
            submit(queue.popleft(), int(np.argmin(load)), 0)
        while pending:
            (ref,), _ = ray.wait(list(pending), num_returns=1)
            c, a, attempt = pending.pop(ref)
            load[a] -= 1
            try:
                results[c] = ray.get(ref)
            except retryable as e:
                if attempt >= self.max_retries:
                    j0, j1 = bounds[c]
                    raise RuntimeError(f"ray: rows [{j0}, {j1}) failed {attempt + 1} times; last error: {e}") from e
                self.resubmitted += 1
                others = [b for b in range(len(self.actors)) if b != a]
                if others:
                    target = min(others, key=lambda b: load[b])
                else:  # the only worker: wait until Ray has restarted it
                    target = a
                    self._wait_available(a)
                submit(c, target, attempt + 1)
                continue
            if queue:
                submit(queue.popleft(), a, 0)
        parts = list(zip(*results, strict=True))
        return EvalResult(*(np.concatenate(p, axis=0) for p in parts))


def evaluate_ray(problem: Problem, thetas: np.ndarray, precision: str = "float64", **options: Any) -> EvalResult:
    """``tshc.engine.evaluate(..., backend="ray")``: one batch on the session's pool (a local Ray is started when
    none is initialised); ``options`` go to :class:`RayEvaluator`."""
    return RayEvaluator(problem, precision=precision, **options).evaluate(thetas)
