"""The success rule of a Gymnasium plant: the three kinds, a predicate's import path, the hash of its module's
source, and the user's consent to import one (docs/gym.md, "Success predicates given by import path")."""

from __future__ import annotations

import hashlib
import importlib
import importlib.util
import os
from collections.abc import Callable, Iterable
from pathlib import Path
from typing import Any


class GymImportRefused(ValueError):
    """A success predicate that would be imported from a file without the user's consent, or whose module
    source differs from the one recorded."""


def success_import_path(fn: Callable) -> str:
    """``module:qualname`` of a success predicate, checked to import back to ``fn`` (a controller file records it)."""
    mod, qual = getattr(fn, "__module__", None), getattr(fn, "__qualname__", None)
    if not mod or not qual or "<" in qual or mod == "__main__":
        raise ValueError(
            f"success: {fn!r} has no import path module:qualname (lambdas, local functions and functions of a "
            "script's __main__ cannot be recorded); define it at the top level of an importable module"
        )
    try:
        obj = resolve_import_path(f"{mod}:{qual}")
    except (ImportError, AttributeError) as e:
        raise ValueError(f"success: {mod}:{qual} does not import ({e})") from None
    if obj is not fn:
        raise ValueError(f"success: {mod}:{qual} imports to another object than the predicate given")
    return f"{mod}:{qual}"


def resolve_import_path(path: str) -> Any:
    """The object ``module:qualname`` names (imports the module)."""
    mod, sep, qual = path.partition(":")
    if not sep or not mod or not qual:
        raise ImportError(f"{path!r} is not of the form module:qualname")
    obj: Any = importlib.import_module(mod)
    for part in qual.split("."):
        obj = getattr(obj, part)
    return obj


def module_source_sha256(module: str) -> tuple[str, str]:
    """``(sha256 hex of the module's source file, its path)``, found without executing the module itself (a
    dotted name imports its parent packages)."""
    try:
        spec = importlib.util.find_spec(module)
    except (ImportError, ValueError) as e:
        raise ValueError(f"success: module {module!r} cannot be found ({e})") from None
    origin = getattr(spec, "origin", None) if spec is not None else None
    if not origin or not os.path.isfile(origin):
        raise ValueError(f"success: module {module!r} has no source file to hash")
    return hashlib.sha256(Path(origin).read_bytes()).hexdigest(), origin


def env_id_module(env_id: str) -> str | None:
    """The module ``gymnasium.make`` imports before it makes ``env_id`` (its ``module:id`` form), or None."""
    mod, sep, _ = env_id.partition(":")
    return mod if sep else None


def check_env_id_import(env_id: str, allow_import: bool | str | Iterable[str], field: str) -> None:
    """Refuse an id of the form ``module:id`` whose module is not tshc's own unless ``allow_import`` names the id:
    making that env imports and runs the module (GymImportRefused naming ``field``)."""
    mod = env_id_module(env_id)
    if mod is None or mod == "tshc" or mod.startswith("tshc."):
        return
    if not import_allowed(env_id, allow_import):
        raise GymImportRefused(
            f"{field}: {env_id!r} would import and run the module {mod!r} before making the env; name it on the "
            f"command line to allow it (--allow-import {env_id})"
        )


def check_success(success: Any) -> tuple[str, Any]:
    """``("terminated", None)``, ``("info", KEY)`` or ``("callable", fn)``; ValueError naming ``success``."""
    if isinstance(success, str):
        if success == "terminated":
            return "terminated", None
        if success.startswith("info:") and len(success) > len("info:"):
            return "info", success[len("info:") :]
    elif callable(success):
        return "callable", success
    raise ValueError(
        f"success: {success!r} must be 'terminated', 'info:KEY' (a non-empty info key) or a callable "
        "(obs, reward, terminated, truncated, info) -> bool"
    )


def import_allowed(path: str, allow_import: bool | str | Iterable[str]) -> bool:
    """Whether ``allow_import`` (True: any path; a path; a list of paths) lets ``path`` be imported."""
    if allow_import is True:
        return True
    if not allow_import:
        return False
    if isinstance(allow_import, str):
        return allow_import == path
    return path in set(allow_import)
