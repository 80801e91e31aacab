"""``tshc train``: a resumable Algorithm 1 loop with checkpoints, a progress display and the run's outputs.

The loop is :func:`tshc.search.runner.run_tshc`'s (``init`` / ``ask`` / evaluate / ``tell``), with, after every
iteration:
one line appended to ``DIR/log.jsonl`` and ``DIR/checkpoint.json`` replaced atomically (temp file + ``os.replace``)
with ``TSHCState.state_dict()`` plus the runner's bookkeeping. A run killed at any point (SIGKILL included) resumes
from its last checkpoint; the log is cut back to the lines the checkpoint counts, and since the optimiser's state
(generator included) continues bit-identically and the evaluation is deterministic, the resumed run ends with the
theta* and log of an uninterrupted run with the same seed. Ctrl-C writes the anytime best as ``controller.json``
(``training.interrupted = true``) and leaves the checkpoint for ``--resume``.

With ``backend = "ray"`` the candidates are evaluated on Ray workers (:mod:`tshc.engine.ray_backend`), bitwise as
with ``numba``; a numba run may be resumed on ray and back. The controller file is re-simulated locally (numba).

Outputs, as ``tshc reproduce exp3`` writes them: ``controller.json`` (semantics §8, float64 re-simulation),
``log.jsonl`` (one line per iteration) and ``summary.json``.
"""

from __future__ import annotations

import dataclasses
import json
import os
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, TypeGuard

import numpy as np

from tshc.files.config import TrainSpec
from tshc.files.controller_file import controller_dict, verify, write_controller
from tshc.files.runfiles import (
    finite_or_none,
    machine_info,
    path_m,
    run_summary,
    training_doc,
    write_json,
    write_text_atomic,
)
from tshc.files.validate import ValidationError, integer, keys, number, table
from tshc.problem import Problem
from tshc.search.algorithm import TSHCState, init
from tshc.search.runner import (
    Iteration,
    StateEvaluator,
    format_progress,
    iteration_row,
    iterations_left,
    new_restart_entry,
    run_tshc,
    update_restart_entry,
)

if TYPE_CHECKING:
    from tshc.gym.train import GymTrainSpec

CHECKPOINT_FORMAT = "tshc-train-checkpoint/1"
#: the checkpoint's ``book``: log rows written, rollout steps, wall time, per-restart results, number of resumes
BOOK_KEYS = ("n_log", "rollout_steps", "wall_time_s", "per_restart", "resumes")
#: Files a run writes into DIR; any of them present means DIR holds (part of) a run.
RUN_FILES = ("controller.json", "log.jsonl", "summary.json", "checkpoint.json")
#: Backends that give the same bits (ray runs the numba kernel), so a run may be resumed on the other one.
BITWISE_BACKENDS = ("numba", "ray")


class TrainError(ValueError):
    """A refused request (existing results, a checkpoint that does not match); names the option or field."""


@dataclasses.dataclass
class TrainOutcome:
    """What :func:`train` did: the summary (None when interrupted), whether it was interrupted or already done."""

    summary: dict | None
    interrupted: bool = False
    already_done: bool = False
    controller_written: bool = False


# ------------------------------------------------------------------------------------------------ directory
def check_dir(out: Path, resume: bool, force: bool) -> list[str]:
    """Refuse (TrainError) an existing run in ``out`` unless ``resume`` or ``force``; returns the run files there.
    Touches nothing."""
    if resume and force:
        raise TrainError("--resume and --overwrite: pass one of them (resume continues a run, overwrite starts afresh)")
    if out.exists() and not out.is_dir():
        raise TrainError(f"--out: {out} exists and is not a directory")
    present = [f for f in RUN_FILES if (out / f).exists()]
    if resume:
        if not (out / "checkpoint.json").is_file():
            raise TrainError(f"--resume: {out / 'checkpoint.json'} does not exist; nothing to resume")
    elif present and not force:
        raise TrainError(
            f"--out: {out} already holds a run ({', '.join(present)}); pass --resume to continue it "
            "or --overwrite to replace it"
        )
    return present


def prepare_dir(out: Path, resume: bool, force: bool) -> None:
    """Create ``out``; refuse (TrainError) an existing run unless ``resume`` or ``force`` (which removes it).
    Temp files left by a killed run are removed."""
    present = check_dir(out, resume, force)
    out.mkdir(parents=True, exist_ok=True)
    for tmp in out.glob(".checkpoint.json.*.tmp"):
        tmp.unlink()
    if not resume:
        for f in present:
            (out / f).unlink()


def spec_from_checkpoint(
    out: Path,
    seed: int | None = None,
    backend: str | None = None,
    precision: str | None = None,
    overrides: list[str] | tuple[str, ...] = (),
    allow_import: tuple[str, ...] | list[str] = (),
) -> TrainSpec | GymTrainSpec:
    """The run stored in ``out/checkpoint.json`` (for ``--resume`` without CONFIG); options override it as they
    would a config file, so a different value is then refused by :func:`train`. ``allow_import``: a gym
    config's success predicate (:mod:`tshc.gym.config`)."""
    from tshc.files.config import ConfigError, apply_overrides, parse_config

    ck = read_checkpoint(out / "checkpoint.json")
    run = ck["run"]
    doc = apply_overrides(run["config"], overrides) if overrides else run["config"]
    try:
        return parse_config(
            doc,
            source=ck.get("source", str(out / "checkpoint.json")),
            seed=run["seed"] if seed is None else seed,
            backend=run["backend"] if backend is None else backend,
            precision=run["precision"] if precision is None else precision,
            allow_import=allow_import,
        )
    except ConfigError as e:
        raise TrainError(f"checkpoint.run: {e}") from None


def read_checkpoint(path: Path) -> dict:
    """Load a checkpoint and check its format."""
    try:
        with open(path, encoding="utf-8") as f:
            doc = json.load(f)
    except (OSError, ValueError) as e:  # ValueError: not JSON, or not UTF-8
        raise TrainError(f"--resume: {path} is not a readable checkpoint ({e})") from None
    if not isinstance(doc, dict) or doc.get("format") != CHECKPOINT_FORMAT:
        fmt = doc.get("format") if isinstance(doc, dict) else None
        raise TrainError(f"checkpoint.format: {fmt!r} is not {CHECKPOINT_FORMAT!r}")
    run = doc.get("run")
    if not isinstance(run, dict):
        raise TrainError(f"checkpoint.run: missing or not a table in {path}; the checkpoint cannot be resumed")
    missing = [k for k in ("config", "seed", "backend", "precision") if k not in run]
    if missing:
        raise TrainError(f"checkpoint.run: lacks {', '.join(missing)} in {path}; the checkpoint cannot be resumed")
    try:
        book = table(doc.get("book"), "checkpoint.book")
        keys(book, "checkpoint.book", list(book), BOOK_KEYS[:4])  # the four it counts by must be there
        for k in ("n_log", "rollout_steps", "resumes"):
            integer(book.get(k, 0), f"checkpoint.book.{k}", 0)
        number(book["wall_time_s"], "checkpoint.book.wall_time_s", lo=0.0)
        for r, entry in table(book["per_restart"], "checkpoint.book.per_restart").items():
            table(entry, f"checkpoint.book.per_restart.{r}")
    except ValidationError as e:
        raise TrainError(f"{e} in {path}; the checkpoint cannot be resumed") from None
    return doc


def _is_gym(spec: TrainSpec | GymTrainSpec) -> TypeGuard[GymTrainSpec]:
    """Whether ``spec`` is a Gymnasium plant's run (:class:`tshc.gym.train.GymTrainSpec`)."""
    return getattr(spec, "is_gym", False)


def _check_resume(ck: dict, spec: TrainSpec | GymTrainSpec) -> None:
    """Refuse to resume with settings other than the checkpoint's (the result would not be the same run)."""
    have, want = ck["run"], spec.fingerprint()
    if have["config"] == want["config"]:  # the same file: a difference comes from an option
        for key in ("seed", "backend", "precision"):
            if key == "backend" and {have[key], want[key]} <= set(BITWISE_BACKENDS):
                continue  # the same bits: a numba run may continue on ray and back
            if have[key] != want[key]:
                raise TrainError(
                    f"--{key}: {want[key]!r} differs from the checkpoint's {have[key]!r}; resume with "
                    f"--{key} {have[key]} or without --{key}"
                )
    else:
        diffs = config_differences(have["config"], want["config"])
        shown = "; ".join(f"{k}: checkpoint {a}, now {b}" for k, a, b in diffs[:8])
        more = f" (and {len(diffs) - 8} more)" if len(diffs) > 8 else ""
        raise TrainError(
            f"CONFIG: differs from the config the checkpoint was started with in {len(diffs)} field(s): {shown}{more}; "
            "resume with the same file and --set overrides (or without CONFIG: the checkpoint's own)"
        )


_MISSING = "(absent)"


def config_differences(a, b, prefix: str = "") -> list[tuple[str, str, str]]:
    """``(dotted.key, value in a, value in b)`` for every leaf where the two config trees differ."""
    if isinstance(a, dict) and isinstance(b, dict):
        out = []
        for k in sorted(set(a) | set(b), key=str):
            key = f"{prefix}.{k}" if prefix else str(k)
            if k not in a or k not in b:
                out.append((key, repr(a.get(k, _MISSING)) if k in a else _MISSING, repr(b[k]) if k in b else _MISSING))
            else:
                out += config_differences(a[k], b[k], key)
        return out
    if isinstance(a, list) and isinstance(b, list) and len(a) == len(b) and a != b:
        diffs = []
        for i, (x, y) in enumerate(zip(a, b, strict=True)):
            diffs += config_differences(x, y, f"{prefix}[{i}]")
        return diffs
    return [] if a == b else [(prefix or "config", repr(a), repr(b))]


def check_resume(out: str | os.PathLike, spec: TrainSpec | GymTrainSpec) -> tuple[dict, TSHCState]:
    """Refuse (TrainError) to resume the run in ``out`` with ``spec``: a checkpoint that cannot be read, was
    started with other settings or holds no valid state, or a ``log.jsonl`` with fewer rows than it counts.
    Touches nothing; returns the checkpoint and its state."""
    out = Path(out)
    ck = read_checkpoint(out / "checkpoint.json")
    _check_resume(ck, spec)
    try:
        state = TSHCState.from_state_dict(ck["state"])
    except (KeyError, ValueError, TypeError) as e:
        raise TrainError(f"checkpoint.state: not a valid TSHC state ({e})") from None
    try:
        n_log = int(ck["book"]["n_log"])
    except (KeyError, ValueError, TypeError) as e:
        raise TrainError(
            f"checkpoint.book: lacks a row count n_log ({e!r}); the checkpoint cannot be resumed"
        ) from None
    _log_lines(out / "log.jsonl", n_log)
    return ck, state


# ------------------------------------------------------------------------------------------------ progress
# ------------------------------------------------------------------------------------------------ the loop
def _log_lines(path: Path, n: int) -> list[bytes]:
    """The first ``n`` rows of ``log.jsonl`` as lines; TrainError when it has fewer. Reads only."""
    if not path.exists():
        if n:
            raise TrainError(f"--resume: {path} is missing but the checkpoint counts {n} rows")
        return []
    with open(path, "rb") as f:
        lines = f.read().split(b"\n")
    good = [ln for ln in lines if ln.strip()][:n]
    if len(good) < n:
        raise TrainError(f"--resume: {path} has {len(good)} complete rows, the checkpoint counts {n}")
    for ln in good:
        try:
            json.loads(ln)
        except ValueError as e:
            raise TrainError(f"--resume: {path} has a row that is not JSON ({e}); the run cannot be resumed") from None
    return good


def _read_log(path: Path, n: int) -> list[dict]:
    """The first ``n`` rows of ``log.jsonl``; the file is cut back to exactly those rows."""
    if not path.exists() and not n:
        return []
    good = _log_lines(path, n)
    rows = [json.loads(ln) for ln in good]
    with open(path, "wb") as f:
        f.write(b"".join(ln + b"\n" for ln in good))
    return rows


def _row_json(row: dict) -> str:
    return json.dumps({k: finite_or_none(v) if isinstance(v, float) else v for k, v in row.items()})


def train(
    spec: TrainSpec | GymTrainSpec,
    out: str | os.PathLike,
    resume: bool = False,
    force: bool = False,
    progress: Callable[[str], None] | None = None,
    ray_options: dict | None = None,
) -> TrainOutcome:
    """Run (or with ``resume`` continue) the training ``spec`` into ``out``; see the module doc.

    ``progress(line)`` gets one line per iteration. With ``spec.backend == "ray"``, ``ray_options`` (workers, chunk,
    cpus_per_worker, max_retries) go to :class:`tshc.engine.ray_backend.RayEvaluator` (connect Ray first, e.g. with
    ``tshc.engine.ray_backend.connect``; else a local one is started); they do not change the result, so they are
    not part of the checkpoint. Raises TrainError (nothing trained) for a refused directory or
    a checkpoint that does not match ``spec``. Ctrl-C returns ``TrainOutcome(interrupted=True)`` after writing the
    anytime best as controller.json.
    """
    out = Path(out)
    created = not out.exists()
    prepare_dir(out, resume, force)
    problem, T = spec.problem, spec.problem.n_tasks
    ck_path, log_path = out / "checkpoint.json", out / "log.jsonl"
    if resume:
        ck, state = check_resume(out, spec)
        book = ck["book"]
        history = _read_log(log_path, int(book["n_log"]))
        book["resumes"] = int(book.get("resumes", 0)) + 1
        if state.done and (out / "controller.json").exists() and (out / "summary.json").exists():
            with open(out / "summary.json", encoding="utf-8") as f:
                return TrainOutcome(summary=json.load(f), already_done=True)
    else:
        state = init(spec.tshc, problem.n_params, T, spec.seed, problem.network.init_mean())
        book = {"n_log": 0, "rollout_steps": 0, "wall_time_s": 0.0, "per_restart": {}, "resumes": 0}
        history = []
        log_path.write_text("", encoding="utf-8")

    def checkpoint() -> None:
        doc = {
            "format": CHECKPOINT_FORMAT,
            "source": spec.source,
            "run": spec.fingerprint(),
            "state": state.state_dict(),
            "book": book,
        }
        write_text_atomic(ck_path, json.dumps(doc) + "\n")

    checkpoint()
    gym_spec = spec if _is_gym(spec) else None  # a Gymnasium plant (tshc.gym.train.GymTrainSpec): its own evaluator
    gym_eval = gym_spec.make_evaluator() if gym_spec is not None else None
    evaluate_state = (
        gym_eval if gym_eval is not None else StateEvaluator(problem, spec.backend, spec.precision, ray_options)
    )

    wall0 = float(book["wall_time_s"])
    steps0, n_log0 = int(book["rollout_steps"]), int(book["n_log"])

    def discard() -> bool:
        """Before a fresh run's first iteration: remove what it wrote (and the folder it created); whether it did."""
        if resume or int(book["n_log"]) != 0:
            return False
        for written_path in (ck_path, log_path):
            written_path.unlink(missing_ok=True)
        if created and not any(out.iterdir()):
            out.rmdir()
        return True

    try:
        try:
            compile_s = evaluate_state.warm_up()  # Ctrl-C while compiling still writes a resumed run's anytime best
        except ValueError:  # a plant's code the kernel cannot compile (PlantCodeError): leave no run behind
            discard()
            raise
        t0 = time.perf_counter()
        with open(log_path, "a", encoding="utf-8") as log:

            def on_iteration(it: Iteration) -> None:
                rec = it.record
                entry = book["per_restart"].setdefault(str(rec.restart), new_restart_entry(rec.restart))
                update_restart_entry(entry, rec, T)
                wall = wall0 + time.perf_counter() - t0
                row = iteration_row(
                    rec, state, wall, it.steps, best_so_far_path_m=path_m(state.p_star), improved_best=rec.improved_best
                )
                log.write(_row_json(row) + "\n")
                log.flush()
                history.append(row)
                book["n_log"] += 1
                book["rollout_steps"] += it.steps
                book["wall_time_s"] = wall
                checkpoint()
                if progress is not None:
                    run_s = time.perf_counter() - t0
                    rate = (book["rollout_steps"] - steps0) / run_s if run_s > 0 else 0.0
                    per_iter = run_s / max(1, book["n_log"] - n_log0)
                    progress(
                        format_progress(
                            row,
                            T,
                            state.config.n_restarts,
                            state.config.n_iter,
                            rate,
                            per_iter * iterations_left(state),
                        )
                    )

            run_tshc(
                problem,
                spec.tshc,
                spec.seed,
                state=state,
                evaluate_state=evaluate_state,
                on_iteration=on_iteration,
                report=False,  # this loop prints its own progress lines (resumed counts included)
            )
    except KeyboardInterrupt:
        written = False
        if discard():  # before the first iteration (kernel compilation): leave nothing
            return TrainOutcome(summary=None, interrupted=True, controller_written=False)
        theta = state.best[0]
        if theta is not None:
            training = training_doc(spec, book, interrupted=True)
            if gym_spec is not None:
                gym_spec.write_controller(out / "controller.json", theta, training)
            else:
                assert isinstance(problem, Problem)  # not a Gymnasium plant: a TrainSpec's problem
                write_controller(
                    out / "controller.json", controller_dict(problem, theta, training=training, backend=_post(spec))
                )
            written = True
        return TrainOutcome(summary=None, interrupted=True, controller_written=written)
    finally:
        if gym_eval is not None:
            gym_eval.close()
    summary = _finish(spec, out, state, book, history, compile_s)
    return TrainOutcome(summary=summary, controller_written=True)


def _post(spec: TrainSpec | GymTrainSpec) -> str:
    """The backend of the float64 re-simulation: ray's own kernel (numba) runs one candidate locally."""
    return "numba" if spec.backend == "ray" else spec.backend


def _finish(
    spec: TrainSpec | GymTrainSpec, out: Path, state: TSHCState, book: dict, history: list[dict], compile_s: float
) -> dict:
    """Write controller.json (float64 re-simulation of theta*), verify it, and write summary.json."""
    if _is_gym(spec):  # tshc.gym.train.GymTrainSpec writes the gym controller file
        return spec.finish(out, state, book, history, compile_s)
    problem = spec.problem
    assert isinstance(problem, Problem)  # not a Gymnasium plant: a TrainSpec's problem
    theta, n_star, p_star, _ = state.best
    if theta is None:
        theta = np.zeros(problem.n_params)
    from tshc.engine import kernel_cache

    t_post = time.perf_counter()
    compiled = kernel_cache.COMPILE_S[0]
    doc = controller_dict(problem, theta, training=training_doc(spec, book), backend=_post(spec))
    write_controller(out / "controller.json", doc)
    failures = verify(doc, backend=_post(spec))
    compile_s += kernel_cache.COMPILE_S[0] - compiled  # the certificate's own kernels (the file records no reward)
    summary = run_summary(spec, doc, book, history, compile_s, t_post, theta, n_star, p_star, failures)
    summary["machine"] = machine_info()
    write_json(out / "summary.json", summary)
    return summary


def progress_printer(quiet: bool) -> Callable[[str], None] | None:
    """Print progress lines when stdout is a terminal and not ``quiet``; otherwise no display."""
    if quiet or not sys.stdout.isatty():
        return None

    def show(line: str) -> None:
        print(line, flush=True)

    return show
