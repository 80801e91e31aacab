"""Helpers for error messages that name the thing: the nearest valid name for a misspelt one."""

from __future__ import annotations

import difflib
from collections.abc import Iterable, Sequence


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
