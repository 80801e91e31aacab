"""The checks every file tshc reads goes through (training configs, controller files, Algorithm 1 settings).

Each check names the dotted field it rejects and the allowed range, so a message reads like
``tshc.n_restarts: 0 must be an integer >= 1``; an unknown key comes with the nearest allowed one.
"""

from __future__ import annotations

import difflib
import math
from collections.abc import Iterable, Sequence
from numbers import Integral, Real
from typing import Any, TypeGuard


class ValidationError(ValueError):
    """A value that is not allowed; the message starts with the dotted field name."""


def is_num(v: Any) -> TypeGuard[float]:
    """A real number that is not a bool."""
    return isinstance(v, Real) and not isinstance(v, bool)


def is_int(v: Any) -> TypeGuard[int]:
    """An integer that is not a bool."""
    return isinstance(v, Integral) and not isinstance(v, bool)


def nearest(name: str, allowed: Iterable[str]) -> str | None:
    """The valid name closest to ``name`` (difflib ratio >= 0.6), or None."""
    hits = difflib.get_close_matches(str(name), [str(a) for a in allowed], n=1, cutoff=0.6)
    return hits[0] if hits else None


def did_you_mean(names: Sequence[str], allowed: Iterable[str]) -> str:
    """``" (did you mean 'x' for 'y'?)"`` for each of ``names`` with a near valid name; ``""`` when none has one."""
    allowed = list(allowed)
    pairs = [(n, nearest(n, allowed)) for n in names]
    hints = [f"{m!r} for {n!r}" for n, m in pairs if m is not None]
    return f" (did you mean {', '.join(hints)}?)" if hints else ""


def table(v: Any, where: str) -> dict:
    """``v`` itself when it is a table (a dict), else an error."""
    if not isinstance(v, dict):
        raise ValidationError(f"{where}: expected a table, got {type(v).__name__}")
    return v


def keys(d: dict, where: str, allowed: Sequence[str], required: Sequence[str] = ()) -> None:
    """Refuse keys outside ``allowed`` (naming the nearest allowed one) and missing ``required`` keys."""
    extra = [k for k in d if k not in allowed]
    if extra:
        raise ValidationError(
            f"{where}: unknown key(s) {extra}{did_you_mean(extra, allowed)}; allowed are {list(allowed)}"
        )
    missing = [k for k in required if k not in d]
    if missing:
        raise ValidationError(f"{where}: missing key(s) {missing}")


def number(v: Any, where: str, lo: float | None = None, lo_open: bool = False, finite: bool = True) -> float:
    """A number (finite unless ``finite=False``), at least ``lo`` (greater than ``lo`` with ``lo_open``)."""
    if not is_num(v) or (finite and not math.isfinite(v)):
        raise ValidationError(f"{where}: {v!r} must be a {'finite ' if finite else ''}number")
    if lo is not None and (v <= lo if lo_open else v < lo):
        raise ValidationError(f"{where}: {v!r} must be a finite number {'>' if lo_open else '>='} {lo}")
    return float(v)


def numbers(v: Any, where: str, n: int | None = None, finite: bool = True) -> list[float]:
    """A list of numbers, of length ``n`` when given."""
    if not isinstance(v, list) or not all(is_num(x) for x in v) or (n is not None and len(v) != n):
        size = f"{n} " if n is not None else ""
        raise ValidationError(f"{where}: {v!r} must be a list of {size}numbers")
    return [number(x, f"{where}[{i}]", finite=finite) for i, x in enumerate(v)]


def integer(v: Any, where: str, lo: int, hi: int | None = None) -> int:
    """An integer in [lo, hi] (``hi`` None: no upper bound)."""
    if not is_int(v) or v < lo or (hi is not None and v > hi):
        rng = f"in [{lo}, {hi}]" if hi is not None else f">= {lo}"
        raise ValidationError(f"{where}: {v!r} must be an integer {rng}")
    return int(v)


def choice(v: Any, where: str, choices: Sequence[str]) -> str:
    """One of ``choices``."""
    if v not in choices:
        raise ValidationError(f"{where}: {v!r} is not one of {', '.join(choices)}{did_you_mean([str(v)], choices)}")
    return str(v)


def check_finite(v: Any, path: str) -> None:
    """Refuse NaN / infinite numbers and non-data values anywhere in a parsed document."""
    if isinstance(v, dict):
        for k, x in v.items():
            check_finite(x, f"{path}.{k}" if path else str(k))
    elif isinstance(v, list):
        for k, x in enumerate(v):
            check_finite(x, f"{path}[{k}]")
    elif isinstance(v, float) and not math.isfinite(v):
        raise ValidationError(f"{path}: {v!r} is not allowed; every number must be finite")
    elif not isinstance(v, (str, int, float, bool, dict, list)):
        raise ValidationError(f"{path}: {v!r} ({type(v).__name__}) is not allowed; use numbers, strings, booleans")


def section(d: dict, key: str, allowed: Sequence[str], path: str | None = None) -> dict:
    """The table ``d[key]`` (empty when absent), its keys checked against ``allowed``."""
    path = key if path is None else path
    v = table(d.get(key, {}), path)
    keys(v, path, allowed)
    return v


def int_field(d: dict, key: str, path: str, default: int, lo: int, hi: int | None = None) -> int:
    """``d[key]`` (``default`` when absent) as an integer in [lo, hi], named ``path.key`` in errors."""
    return integer(d.get(key, default), f"{path}.{key}", lo, hi)
