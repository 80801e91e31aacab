"""The loop around Algorithm 1: ask the optimiser, evaluate the candidates, tell it, report, until done."""

from __future__ import annotations

import json
import logging
import math
import os
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from tshc.files.runfiles import path_m
from tshc.problem.networks import init_mean_of
from tshc.search.algorithm import TSHCConfig, TSHCState, init

#: one INFO line per iteration of every run (``tshc`` CLI: stderr, silenced by ``--quiet``)
PROGRESS = logging.getLogger("tshc.progress")


@dataclass
class TSHCResult:
    """Output of one TSHC run: (theta*, N*, P*, J*) plus the per-iteration history and bookkeeping.

    ``restarts_solved`` has one entry per restart: ``{"restart": r, "solved": bool, "best_path": P | None}``,
    ``best_path`` being the best (largest) P of a full solution found during that restart.
    """

    theta: np.ndarray | None
    n_solved: int
    path: float
    ret: float
    history: list[dict] = field(default_factory=list)
    wall_time_s: float = 0.0
    restarts_solved: list[dict] = field(default_factory=list)
    rollout_steps: int = 0


def new_restart_entry(restart: int) -> dict:
    """The per-restart record of ``TSHCResult.restarts_solved``, before any iteration."""
    return {"restart": restart, "solved": False, "best_path": None}


def update_restart_entry(entry: dict, rec: Any, n_tasks: int) -> None:
    """Mark the restart solved when i* solves every task and keep the best (largest) P of such a solution."""
    if rec.n_tasks_star == n_tasks:
        entry["solved"] = True
        if rec.best_path > -math.inf and (entry["best_path"] is None or rec.best_path > entry["best_path"]):
            entry["best_path"] = rec.best_path


def iteration_row(rec: Any, state: TSHCState, wall_time_s: float, steps: int, **extra: Any) -> dict:
    """One log row (a line of ``log.jsonl``, the columns of docs/format.md "Signs and units") for an
    ``IterationRecord``: path lengths in metres (>= 0, minus the engine's P), ``wall_time_s`` since the run
    started, ``iteration_rollout_steps`` this iteration's; ``extra`` keys go before the timing."""
    return {
        "restart": rec.restart,
        "iteration": rec.iteration,
        "sigma": rec.sigma,
        "n_tasks_star": rec.n_tasks_star,
        "best_path_m": path_m(rec.best_path),
        "best_ret": rec.best_ret,
        "best_so_far": state.n_star,
        **extra,
        "wall_time_s": wall_time_s,
        "iteration_rollout_steps": steps,
    }


def format_progress(row: dict, n_tasks: int, cfg_restarts: int, cfg_iter: int, steps_per_s: float, eta_s: float) -> str:
    """One progress line: restart and iteration numbered from 0 as in log.jsonl and the plots (with their last
    index), sigma, tasks solved by i* and by the anytime best theta* with its path length in metres
    (``best_so_far_path_m``), rollout-steps/s and ETA (an upper bound when the early break may end restarts
    sooner)."""
    p = row.get("best_so_far_path_m")
    p_txt = f"{p:8.2f} m" if p is not None and math.isfinite(p) else "       - m"
    return (
        f"restart {row['restart']}/{cfg_restarts - 1} iteration {row['iteration']:>3}/{cfg_iter - 1}  "
        f"sigma {row['sigma']:8.3g}  i* solves {row['n_tasks_star']:>3}/{n_tasks}  best so far {row['best_so_far']:>3} "
        f"(path {p_txt})  {steps_per_s:8.3g} steps/s  ETA {_hms(eta_s)}"
    )


def _hms(s: float) -> str:
    if not math.isfinite(s) or s < 0:
        return "--:--"
    s = int(round(s))
    return f"{s // 3600}:{s // 60 % 60:02d}:{s % 60:02d}" if s >= 3600 else f"{s // 60:02d}:{s % 60:02d}"


def iterations_left(state: TSHCState) -> int:
    """Upper bound on the iterations still to run (the early break can end a restart sooner)."""
    if state.done:
        return 0
    cfg = state.config
    return (cfg.n_iter - state.iteration) + (cfg.n_restarts - state.restart - 1) * cfg.n_iter


class StateEvaluator:
    """Evaluates the pending candidates of a :class:`TSHCState` (``ev(state) -> EvalResult``).

    ``backend="ray"`` keeps one :class:`tshc.engine.ray_backend.RayEvaluator` (``ray_options``: workers, chunk,
    cpus_per_worker, max_retries) and, with ``noise="counter"``, ships only ``state.ask_spec()``; other backends
    evaluate ``state.ask()`` with ``tshc.engine.evaluate``. ``warm_up()`` compiles the kernels; returns seconds.
    """

    def __init__(
        self, problem: Any, backend: str = "numba", precision: str = "float64", ray_options: dict | None = None
    ) -> None:
        self.problem, self.backend, self.precision = problem, backend, precision
        self.ray: Any = None
        if ray_options and backend != "ray":
            raise ValueError(f"ray_options: {sorted(ray_options)} apply to backend 'ray' only, not {backend!r}")
        if backend == "ray":
            try:
                from tshc.engine.ray_backend import RayEvaluator
            except ImportError as e:
                raise ValueError(f"backend: 'ray' needs the ray extra (pip install 'tshc[ray]'): {e}") from None
            self.ray = RayEvaluator(problem, precision=precision, **(ray_options or {}))

    def warm_up(self) -> float:
        t0 = time.perf_counter()
        if self.ray is not None:
            self.ray.warm_up()
        elif self.backend == "numba":
            from tshc.engine import evaluate

            tiny = tiny_problem(self.problem)
            zeros = np.zeros((1, tiny.n_params))
            evaluate(tiny, zeros, "numba")  # float64: the certificate
            if self.precision != "float64":
                evaluate(tiny, zeros, "numba", self.precision)
        return time.perf_counter() - t0

    def __call__(self, state: TSHCState) -> Any:
        if self.ray is not None:
            return self.ray(state.ask_spec() if state.config.noise == "counter" else state.ask())
        from tshc import engine

        return engine.evaluate(self.problem, state.ask(), self.backend, self.precision)


def tiny_problem(problem: Any) -> Any:
    """One task of ``problem`` cut to 2 steps: compiles the kernels in well under a second of rollouts."""
    import dataclasses

    t = dataclasses.replace(problem.tasks[0], t_max=2, t_goal=1)
    return dataclasses.replace(problem, tasks=[t])


@dataclass
class Iteration:
    """What an ``on_iteration`` hook of :func:`run_tshc` sees after each ``tell``: the record (i*, N_{i*}, P_{i*},
    J_{i*}, theta_{i*}), the optimiser state after the step, the evaluation, this iteration's rollout steps and
    the seconds since the loop started (compilation excluded)."""

    record: Any
    state: TSHCState
    result: Any
    steps: int
    elapsed_s: float


CHECKPOINT_FORMAT = "tshc-run-checkpoint/1"
#: log-row numbers a checkpoint holds as null, and what the null stood for: no path (P = -inf) or J = -inf
_NULL_ROW_VALUES = {"best_path_m": math.inf, "best_so_far_path_m": math.inf, "best_ret": -math.inf}


@dataclass
class Resumed:
    """An interrupted run read back from its checkpoint: the optimiser state, the log rows so far, and the
    wall time and rollout steps they took."""

    state: TSHCState
    history: list[dict]
    wall_time_s: float
    rollout_steps: int


class RunCheckpoint:
    """Keeps a ``reproduce`` run resumable: after every iteration the optimiser state, the log rows and the
    counters go to one JSON file (temp file + rename, so it is never half written). ``fingerprint`` is what a
    resumed run must agree on (seed and settings); :meth:`load` names every field that differs."""

    def __init__(self, path: str | os.PathLike, fingerprint: dict) -> None:
        from tshc.files.runfiles import json_safe

        self.path = Path(path)
        self.fingerprint = json.loads(json.dumps(json_safe(fingerprint)[0]))

    def save(self, state: TSHCState, history: Sequence[dict], wall_time_s: float, rollout_steps: int) -> None:
        from tshc.files.runfiles import json_safe, write_text_atomic

        doc = {
            "format": CHECKPOINT_FORMAT,
            "run": self.fingerprint,
            "state": state.state_dict(),
            "history": json_safe(list(history))[0],
            "wall_time_s": float(wall_time_s),
            "rollout_steps": int(rollout_steps),
        }
        write_text_atomic(self.path, json.dumps(doc, allow_nan=False) + "\n")

    def load(self) -> Resumed:
        """The checkpointed run; ValueError (naming the fields) when it was started with other settings."""
        try:
            doc = json.loads(self.path.read_text(encoding="utf-8"))
        except (OSError, json.JSONDecodeError) as e:
            raise ValueError(
                f"--resume: {self.path} is not a readable checkpoint ({e}); start without --resume"
            ) from None
        if not isinstance(doc, dict) or doc.get("format") != CHECKPOINT_FORMAT:
            raise ValueError(f"--resume: {self.path} is not a {CHECKPOINT_FORMAT} file")
        have, want = doc.get("run", {}), self.fingerprint
        diff = [
            f"{k} ({have.get(k)!r} -> {want.get(k)!r})"
            for k in sorted(set(have) | set(want))
            if have.get(k) != want.get(k)
        ]
        if diff:
            raise ValueError(
                f"--resume: the run in {self.path.parent} was started with other settings: {', '.join(diff)}"
            )
        rows = [
            {k: (_NULL_ROW_VALUES[k] if k in _NULL_ROW_VALUES and v is None else v) for k, v in row.items()}
            for row in doc["history"]
        ]
        return Resumed(
            TSHCState.from_state_dict(doc["state"]), rows, float(doc["wall_time_s"]), int(doc["rollout_steps"])
        )


def restarts_from_rows(rows: Sequence[dict], n_tasks: int) -> list[dict]:
    """``TSHCResult.restarts_solved`` rebuilt from log rows (a resumed run's first part)."""
    per: dict[int, dict] = {}
    for row in rows:
        entry = per.setdefault(int(row["restart"]), new_restart_entry(int(row["restart"])))
        if row["n_tasks_star"] == n_tasks:
            entry["solved"] = True
            m = row["best_path_m"]
            p = -math.inf if m is None else 0.0 - m  # the row's metres back to P
            if p > -math.inf and (entry["best_path"] is None or p > entry["best_path"]):
                entry["best_path"] = p
    return [per[r] for r in sorted(per)]


def run_tshc(
    problem: Any,
    config: TSHCConfig,
    seed: int,
    evaluate: Callable[[np.ndarray], Any] | None = None,
    backend: str = "numba",
    precision: str = "float64",
    callback: Callable[[dict], None] | None = None,
    ray_options: dict | None = None,
    *,
    state: TSHCState | None = None,
    evaluate_state: Callable[[TSHCState], Any] | None = None,
    on_iteration: Callable[[Iteration], bool | None] | None = None,
    report: bool = True,
    checkpoint: RunCheckpoint | None = None,
    resumed: Resumed | None = None,
) -> TSHCResult:
    """Run Algorithm 1 on ``problem`` (needs ``n_params`` and ``n_tasks``) with one seed: the one ask/tell loop
    that ``tshc train``, every experiment and the partitioned runs share.

    Restarts are initialised by :func:`tshc.search.algorithm.init` with the network's ``init_mean`` (LSTM forget gates
    at
    mean 1, semantics §5). ``state`` continues a run from its saved :class:`TSHCState` instead (``tshc train
    --resume``). How candidates are scored, in order of precedence: ``evaluate_state(state) -> EvalResult`` (it
    asks the state itself; an evaluator with its own processes), ``evaluate(thetas) -> EvalResult``, or
    ``tshc.engine.evaluate(problem, thetas, backend, precision)`` (:class:`StateEvaluator`; ``backend="ray"``
    with ``ray_options``, bitwise equal to ``numba``). With ``precision="float32"`` the search runs on float32
    lanes and theta* must be re-simulated in float64.

    Hooks, after every iteration: ``callback(row)`` with the log row (:func:`iteration_row`: restart, iteration
    (0-based), sigma, n_tasks_star (N_{i*}), best_path_m (-P_{i*}, m), best_ret (J_{i*}), best_so_far (N*),
    wall_time_s (since start), iteration_rollout_steps (this iteration's)); ``on_iteration(Iteration)`` for
    logging, checkpoints and monitors, which stops the run early by returning True. ``checkpoint`` saves the run
    after every iteration; ``resumed`` (from :meth:`RunCheckpoint.load`) continues it, and the result then covers
    the whole run. With ``report``, one progress line per iteration (restart, iteration, tasks solved, the best
    path in metres, rollout-steps/s, ETA) goes to the ``tshc.progress`` logger at INFO level.
    """
    if evaluate_state is None:
        if evaluate is None:
            evaluate_state = StateEvaluator(problem, backend, precision, ray_options)
        else:
            custom = evaluate

            def evaluate_state(st: TSHCState) -> Any:
                return custom(st.ask())

    wall0, history, total_steps = 0.0, [], 0
    if resumed is not None:
        state, history = resumed.state, list(resumed.history)
        wall0, total_steps = resumed.wall_time_s, resumed.rollout_steps
    if state is None:
        state = init(config, problem.n_params, problem.n_tasks, seed, init_mean_of(problem))
    t0 = time.perf_counter()
    per_restart = {e["restart"]: e for e in restarts_from_rows(history, state.n_tasks)}
    n_prior, steps_prior = len(history), total_steps
    while not state.done:
        result = evaluate_state(state)
        rec = state.tell(result)
        steps = int(np.asarray(result.steps).sum())
        total_steps += steps
        entry = per_restart.setdefault(rec.restart, new_restart_entry(rec.restart))
        update_restart_entry(entry, rec, state.n_tasks)
        elapsed = time.perf_counter() - t0
        row = iteration_row(rec, state, wall0 + elapsed, steps)
        history.append(row)
        if callback is not None:
            callback(dict(row))
        if checkpoint is not None:  # after the log row: a resumed run rewrites the log from the checkpoint
            checkpoint.save(state, history, wall0 + elapsed, total_steps)
        if report and PROGRESS.isEnabledFor(logging.INFO):
            rate = (total_steps - steps_prior) / elapsed if elapsed > 0 else 0.0
            eta = elapsed / (len(history) - n_prior) * iterations_left(state)
            cfg = state.config
            shown = dict(row, best_so_far_path_m=path_m(state.p_star))
            line = format_progress(shown, state.n_tasks, cfg.n_restarts, cfg.n_iter, rate, eta)
            PROGRESS.info(line)
        if on_iteration is not None and on_iteration(Iteration(rec, state, result, steps, elapsed)):
            break
    theta, n_star, p_star, j_star = state.best
    return TSHCResult(
        theta=theta,
        n_solved=n_star,
        path=p_star,
        ret=j_star,
        history=history,
        wall_time_s=wall0 + time.perf_counter() - t0,
        restarts_solved=[per_restart[r] for r in sorted(per_restart)],
        rollout_steps=total_steps,
    )
