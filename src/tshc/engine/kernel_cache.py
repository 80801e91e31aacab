"""Compile a plant's kernel once per machine: generated modules on disk, numba's machine-code cache beside them.

The cache lives in ``$TSHC_CACHE_DIR`` (default: ``$XDG_CACHE_HOME/tshc`` or ``~/.cache/tshc``), under
``kernels/``. A kernel module's file name is a hash of its generated source (which contains the plant functions
the kernel uses, their helpers and the module constants they read), the numba version and the engine's own
sources, so any change of what the kernel runs, of the generator or of numba gives a new module and the old one is
never used again; an edit elsewhere in the plant's module (a comment, a function the kernel does not call) keeps
the compiled kernel. numba keys its cached machine code on
the CPU and its features too. The first compilation of a combination is announced on the ``tshc`` logger.

Processes that need the same kernel at the same time compile it once: the first takes a lock file beside the
module (``fcntl.flock``, where the platform has it) for its first call, the others wait for it and then load the
machine code it wrote.
"""

from __future__ import annotations

import hashlib
import importlib.util
import logging
import os
import signal
import sys
import tempfile
import threading
import time
from contextlib import contextmanager, nullcontext
from pathlib import Path
from types import ModuleType
from typing import Any

import numba

import tshc.engine.codegen as codegen
from tshc.plants import Plant

log = logging.getLogger("tshc")
_MODULES: dict[tuple, ModuleType] = {}
#: seconds spent compiling or loading kernels in this process (first call of every kernel)
COMPILE_S: list[float] = [0.0]


def cache_dir() -> Path:
    """Where generated kernels and numba's cache live (``TSHC_CACHE_DIR`` overrides)."""
    env = os.environ.get("TSHC_CACHE_DIR")
    if env:
        return Path(env).expanduser()
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "tshc"


def _engine_hash() -> str:
    h = hashlib.sha256()
    here = Path(__file__).parent
    for name in ("codegen.py", "kernel_lib.py", "fastmath.py", "fastmath32.py", "_numba_setup.py"):
        h.update((here / name).read_bytes())
    h.update(numba.__version__.encode())
    return h.hexdigest()


_ENGINE = _engine_hash()


def kernel_module(
    plant: Plant,
    feature: str,
    net: int,
    rich: bool | None,
    gears: bool,
    precision: str,
    fast: bool,
    trace: bool,
    robust: bool = False,
    obstacles: bool = False,
) -> ModuleType:
    """The generated kernel module of this combination, written and imported on first use (then kept).
    ``robust``: the perturbed variant (``tshc.engine.codegen.ROBUST_DOC``); ``obstacles``: with the footprint
    collision test (semantics §10)."""
    key = (
        (plant.name, plant.source_hash(), feature, net, rich, gears, precision, fast, trace)
        + (("robust",) if robust else ())
        + (("obstacles",) if obstacles else ())
    )
    mod = _MODULES.get(key)
    if mod is not None:
        return mod
    label = (
        f"{plant.name}/{feature}/{('mlp', 'lstm', 'gru')[net]}/{precision}"
        f"{'/rich' if rich else ''}{'/gears' if gears else ''}{'' if fast else '/libm'}{'/trace' if trace else ''}"
        f"{'/robust' if robust else ''}{'/obstacles' if obstacles else ''}"
    )
    src = codegen.generate(
        plant, feature, net, rich, gears, precision, fast, trace=trace, key=label, robust=robust, obstacles=obstacles
    )
    digest = hashlib.sha256((src + _ENGINE).encode()).hexdigest()[:24]
    d = cache_dir() / "kernels"
    d.mkdir(parents=True, exist_ok=True)
    path = d / f"k_{digest}.py"
    if not path.exists() or path.read_text(encoding="utf-8") != src:
        fd, tmp = tempfile.mkstemp(dir=d, suffix=".tmp")
        with os.fdopen(fd, "w", encoding="utf-8") as f:
            f.write(src)
        os.replace(tmp, path)
    name = f"tshc_kernel_{digest}"
    spec = importlib.util.spec_from_file_location(name, path)
    assert spec is not None and spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    sys.modules[name] = mod
    spec.loader.exec_module(mod)
    mod.__dict__["_tshc_label"] = label
    mod.__dict__["_tshc_plant"] = plant, feature
    mod.__dict__["_tshc_marker"] = d / f"k_{digest}.compiled"
    _MODULES[key] = mod
    return mod


def _uninterrupted(fn: Any, args: tuple[Any, ...]) -> Any:
    """Call ``fn`` with Ctrl-C deferred: LLVM's compile callbacks swallow a KeyboardInterrupt raised inside them
    (the run would go on as if nothing happened), so SIGINT only sets a flag here and is raised once ``fn``
    returns."""
    if threading.current_thread() is not threading.main_thread():
        return fn(*args)
    hit: list[bool] = []
    old = signal.signal(signal.SIGINT, lambda *_: hit.append(True))
    try:
        out = fn(*args)
    finally:
        signal.signal(signal.SIGINT, old)
    if hit:
        raise KeyboardInterrupt
    return out


@contextmanager
def _compile_lock(marker: Path):
    """Hold an exclusive lock on ``marker``'s lock file while a kernel compiles, so that another process needing
    the same kernel waits and then loads it instead of compiling it again. No lock where ``fcntl`` is missing or
    the cache folder is read-only (then each process compiles, as without the lock)."""
    try:
        import fcntl

        f = open(marker.with_suffix(".lock"), "a")  # noqa: SIM115 - closed below
    except (ImportError, OSError):
        yield
        return
    try:
        fcntl.flock(f, fcntl.LOCK_EX)
        yield
    finally:
        f.close()  # releases the lock


def call_first(mod: ModuleType, fn_name: str, args: tuple[Any, ...]) -> Any:
    """Call a kernel function; the first call in a process is timed (compile, wait for another process's compile,
    or cache load) and, when the machine has never compiled it, announced."""
    fn = getattr(mod, fn_name)
    seen = mod.__dict__.setdefault("_tshc_called", set())
    if fn_name in seen:
        return fn(*args)
    marker: Path = mod.__dict__["_tshc_marker"].with_suffix(f".{fn_name}.compiled")
    t0 = time.perf_counter()
    with _compile_lock(marker) if not marker.exists() else nullcontext():
        fresh = not marker.exists()  # after the wait: another process may have compiled it meanwhile
        if fresh:
            log.info("compiling kernel %s (%s), once per machine ...", mod.__dict__["_tshc_label"], fn_name)
        try:
            out = _uninterrupted(fn, args)
        except numba.core.errors.NumbaError as e:  # a user plant's code numba cannot compile: name it, no traceback
            plant, feature = mod.__dict__["_tshc_plant"]
            if plant.builtin:
                raise
            raise codegen.PlantCodeError(codegen.compile_error(plant, feature, e)) from None
        dt = time.perf_counter() - t0
        if fresh:
            try:
                marker.touch()
            except OSError:
                pass
    COMPILE_S[0] += dt
    seen.add(fn_name)
    if fresh:
        log.info("compiled %s (%s) in %.1f s", mod.__dict__["_tshc_label"], fn_name, dt)
    return out
