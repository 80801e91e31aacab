"""The files a run writes and how: output directory, JSONL log flushed per row, valid JSON (non-finite numbers as
null, with the reason), the machine it ran on, and the ``training`` and summary records of ``tshc train``."""

from __future__ import annotations

import json
import logging
import math
import os
import platform
import tempfile
import time
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from pathlib import Path
from typing import IO, Any

import numpy as np


def finite_or_none(x: float | None) -> float | None:
    """A float for JSON, with +-inf and NaN written as null."""
    return None if x is None or not math.isfinite(x) else float(x)


def path_m(p: float) -> float:
    """The driven path length in metres (>= 0) of the engine's P (semantics §2: minus the driven length; 0 for a
    plant without a path hook). What every file and message reports (docs/format.md, "Signs and units"); P
    itself stays inside the engine and the search. Non-finite P (a crash on a non-finite state) gives +inf or
    NaN, written as null."""
    return 0.0 - float(p)  # 0.0 - 0.0 is 0.0: no -0.0 in a file


def prepare_out(
    out_dir: str | os.PathLike, overwrite: bool, marker: str = "controller.json", resume: bool = False
) -> Path:
    """Create ``out_dir``; refuse (FileExistsError) when it already holds ``marker``, unless ``overwrite``.
    ``resume``: the directory must hold an interrupted run (``checkpoint.json``) and no finished one."""
    out = Path(out_dir)
    ctrl = out / marker
    if resume:
        if ctrl.exists() and not overwrite:
            raise FileExistsError(f"{ctrl}: this run has finished; nothing to resume (nothing was written)")
        if not (out / "checkpoint.json").exists():
            raise FileNotFoundError(f"{out / 'checkpoint.json'}: no interrupted run to resume; start without --resume")
        return out
    if ctrl.exists() and not overwrite:
        raise FileExistsError(f"{ctrl} already exists; pass --overwrite to replace it")
    out.mkdir(parents=True, exist_ok=True)
    return out


@contextmanager
def jsonl_log(path: Path, prior: Sequence[dict] = ()) -> Iterator[Callable[[dict], None]]:
    """Yield ``write(row)``: one JSON line per row, flushed at once, so ``tail -f`` follows a run and an
    interrupted run keeps every row it wrote. ``prior``: the rows of a resumed run, written first. The caller
    refuses to start over an existing run (``prepare_out``)."""
    f: IO[str]
    with open(path, "w", encoding="utf-8") as f:
        for row in prior:
            f.write(json.dumps(json_safe(row)[0], allow_nan=False) + "\n")
        f.flush()

        def write(row: dict) -> None:
            f.write(json.dumps(json_safe(row)[0], allow_nan=False) + "\n")
            f.flush()

        yield write


def warm_up(tiny_problem: Any, backend: str, precision: str = "float64") -> float:
    """Compile the rollout kernels outside the timed run on a tiny problem; returns the seconds spent."""
    from tshc.engine import evaluate

    t0 = time.perf_counter()
    evaluate(tiny_problem, np.zeros((1, tiny_problem.n_params)), backend)  # float64: the certificate
    if precision != "float64":
        evaluate(tiny_problem, np.zeros((1, tiny_problem.n_params)), backend, precision)
    return time.perf_counter() - t0


def machine_info() -> dict:
    """Where a figure was measured."""
    cpu = platform.processor() or ""
    try:
        with open("/proc/cpuinfo", encoding="utf-8") as f:
            for line in f:
                if line.startswith("model name"):
                    cpu = line.split(":", 1)[1].strip()
                    break
    except OSError:
        pass
    return {"platform": platform.platform(), "cpu": cpu, "cpu_count": os.cpu_count()}


def json_safe(doc: Any, path: str = "") -> tuple[Any, dict[str, str]]:
    """``doc`` with every non-finite float replaced by None, and where each was: {dotted path: "inf" | "-inf" |
    "nan"}. JSON has no infinities; a crash's J = -inf (semantics §2 step 7) becomes null plus this reason."""
    reasons: dict[str, str] = {}

    def walk(v: Any, where: str) -> Any:
        if isinstance(v, dict):
            return {k: walk(x, f"{where}.{k}" if where else str(k)) for k, x in v.items()}
        if isinstance(v, (list, tuple)):
            return [walk(x, f"{where}[{i}]") for i, x in enumerate(v)]
        if isinstance(v, (float, np.floating)) and not math.isfinite(v):
            reasons[where] = "nan" if math.isnan(v) else ("inf" if v > 0 else "-inf")
            return None
        return v

    return walk(doc, path), reasons


def json_default(o: Any) -> Any:
    """``json.dumps(..., default=json_default)``: numpy arrays as lists, numpy scalars as Python numbers."""
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, np.generic):
        return o.item()
    raise TypeError(f"Object of type {type(o).__name__} is not JSON serializable")


def write_text_atomic(path: str | os.PathLike, text: str | bytes, mode: int | None = None) -> Path:
    """Write ``text`` (UTF-8, or ``bytes`` as they are) to ``path`` atomically (temp file in the same directory,
    fsync, ``os.replace``).

    On any failure the temp file is removed and an existing file at ``path`` is left untouched. ``mode``: the
    file's permissions; by default those of the file it replaces, else 0o644.
    """
    path = Path(path)
    directory = path.parent if str(path.parent) else Path(".")
    fd, tmp = tempfile.mkstemp(dir=directory, prefix=f".{path.name}.", suffix=".tmp")
    try:
        if mode is None:
            try:
                mode = os.stat(path).st_mode & 0o777
            except FileNotFoundError:
                mode = 0o644
        os.fchmod(fd, mode)
        f: Any
        with (
            os.fdopen(fd, "wb") if isinstance(text, bytes) else os.fdopen(fd, "w", encoding="utf-8", newline="\n")
        ) as f:
            fd = -1
            f.write(text)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        if fd >= 0:
            os.close(fd)
        try:
            os.unlink(tmp)
        except FileNotFoundError:
            pass
        raise
    try:  # make the rename itself durable
        dfd = os.open(directory, os.O_RDONLY)
        try:
            os.fsync(dfd)
        finally:
            os.close(dfd)
    except OSError:
        pass
    return path


def write_json(path: str | os.PathLike, doc: dict) -> Path:
    """Write a JSON document atomically (:func:`write_text_atomic`), indented, numpy arrays as lists. The file is
    valid JSON: a non-finite number is written as null, and the document's ``non_finite`` entry says which fields
    they were and what they held (``{"tasks[3].result.final_state[0]": "nan"}``, :func:`json_safe`). Floats are
    written with ``repr`` and read back bit for bit."""
    plain = json.loads(json.dumps(doc, default=json_default))  # arrays as lists, NaN / inf kept
    safe, reasons = json_safe(plain)
    if reasons:
        safe["non_finite"] = reasons
    return write_text_atomic(path, json.dumps(safe, indent=1, allow_nan=False) + "\n")


def training_doc(spec: Any, book: dict, interrupted: bool = False) -> dict:
    """The controller file's ``training`` object (semantics §8)."""
    doc = {
        "seed": spec.seed,
        "config": {
            "source": spec.source,
            "file": spec.raw,
            "tshc": spec.tshc.to_dict(),
            "backend": spec.backend,
            "precision": spec.precision,
        },
        "wall_time_s": float(book["wall_time_s"]),
        "iterations": int(book["n_log"]),
        "history": "log.jsonl",
    }
    if interrupted:
        doc["interrupted"] = True
    return doc


def restart_record(entry: dict) -> dict:
    """A restart of a summary: ``restart``, ``solved`` (i* solved every task in some iteration) and
    ``best_path_m``, the shortest path (m) of such a full solution in that restart (null: none), from the
    search's per-restart entry (``tshc.search.runner.TSHCResult.restarts_solved``, which keeps P)."""
    p = entry["best_path"]
    return {
        "restart": int(entry["restart"]),
        "solved": bool(entry["solved"]),
        "best_path_m": None if p is None else finite_or_none(path_m(p)),
    }


def run_summary(
    spec: Any,
    doc: dict,
    book: dict,
    history: list[dict],
    compile_s: float,
    t_post: float,
    theta: np.ndarray,
    n_star: int,
    p_star: float,
    failures: list[str],
) -> dict:
    """The fields of ``summary.json`` every ``tshc train`` run writes (engine plants and Gymnasium plants alike);
    ``doc`` is the written controller document, ``failures`` its verification."""
    problem = spec.problem
    solved = [bool(t["result"]["solved"]) for t in doc["tasks"]]
    wall = float(book["wall_time_s"])
    restarts = [restart_record(book["per_restart"][k]) for k in sorted(book["per_restart"], key=int)]
    return {
        "experiment": "train",
        "config_source": spec.source,
        "seed": spec.seed,
        "model": problem.model_name,
        "n_tasks": problem.n_tasks,
        "n_params": problem.n_params,
        "layers": list(problem.network.layers),
        "tshc": spec.tshc.to_dict(),
        "iterations": int(book["n_log"]),
        "resumes": int(book.get("resumes", 0)),
        "wall_time_s": wall,
        "compile_s": compile_s,
        "post_processing_s": time.perf_counter() - t_post,
        "tasks_solved": int(sum(solved)),
        "tasks_solved_search": int(n_star),
        "all_solved": all(solved),
        "unsolved_tasks": [k for k, s in enumerate(solved) if not s],
        "best_path_search_m": finite_or_none(path_m(p_star)),
        "max_tasks_any_iteration": max((r["n_tasks_star"] for r in history), default=0),
        "restarts_solved": sum(1 for r in restarts if r["solved"]),
        "restarts": restarts,
        "rollout_steps": int(book["rollout_steps"]),
        "rollout_steps_per_s": book["rollout_steps"] / wall if wall > 0 else None,
        "theta_star": [float(v) for v in theta],
        "verify_ok": not failures,
        "verify_failures": failures,
        "backend": spec.backend,
        "precision": spec.precision,
    }


def announcer(quiet: bool) -> Callable[[str], None]:
    """``say(msg)`` for a run's own notes: INFO lines on the ``tshc`` logger (the CLI shows them on stderr;
    ``--quiet`` hides them), nothing at all when ``quiet``."""
    log = logging.getLogger("tshc")

    def say(msg: str) -> None:
        if not quiet:
            log.info(msg)

    return say
