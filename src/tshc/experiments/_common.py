"""Plumbing shared by the ``reproduce`` entry points: output directory, JSONL log, warm-up, JSON-safe floats."""

from __future__ import annotations

import json
import math
import os
import platform
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import IO, Any

import numpy as np


def finite_or_none(x: float | None) -> float | None:
    """A float for JSON, with +-inf and NaN written as null."""
    return None if x is None or not math.isfinite(x) else float(x)


def prepare_out(out_dir: str | os.PathLike, overwrite: bool, marker: str = "controller.json") -> Path:
    """Create ``out_dir``; refuse (FileExistsError) when it already holds ``marker``, unless ``overwrite``."""
    out = Path(out_dir)
    ctrl = out / marker
    if ctrl.exists() and not overwrite:
        raise FileExistsError(f"{ctrl} already exists; pass overwrite=True (--overwrite) to replace it")
    out.mkdir(parents=True, exist_ok=True)
    return out


@contextmanager
def jsonl_log(path: Path) -> Iterator[Callable[[dict], None]]:
    """Yield ``write(row)``; rows go to a temp file that replaces ``path`` only when the block completes, so an
    existing log is never lost to a failed run."""
    tmp = path.with_name(f".{path.name}.tmp")
    f: IO[str]
    with open(tmp, "w", encoding="utf-8") as f:

        def write(row: dict) -> None:
            f.write(json.dumps({k: finite_or_none(v) if isinstance(v, float) else v for k, v in row.items()}) + "\n")
            f.flush()

        yield write
    os.replace(tmp, path)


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


def write_json(path: Path, doc: dict) -> None:
    """Write a JSON document via a temp file and rename."""
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_text(json.dumps(doc, indent=1) + "\n", encoding="utf-8")
    os.replace(tmp, path)
