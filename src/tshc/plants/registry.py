"""Which plants tshc knows: the built-in ones, those a user registered in this process and installed ones.

A user plant's code runs only when the user names it: ``--plant REF`` on the command line, :func:`load_plant_ref`,
:func:`register`, or an installed distribution's entry point in the group ``tshc.plants``.
"""

from __future__ import annotations

import hashlib
import importlib
import importlib.util
import sys
from pathlib import Path

from tshc.plants.plant import Plant, check_plant_code

#: built-in plants: name -> module defining ``PLANT``
BUILTIN_PLANTS = {
    "kinematic_bicycle": "tshc.plants.bicycle",
    "cartpole": "tshc.plants.cartpole",
    "single_track": "tshc.plants.single_track",
}
#: the plant a config or a Problem that names none trains for
DEFAULT_PLANT = "kinematic_bicycle"
_USER_PLANTS: dict[str, Plant] = {}


class PlantError(ValueError):
    """A plant that cannot be used: unknown, not allowed by the user, or changed since a file recorded it."""


def register(plant: Plant) -> Plant:
    """Make a user plant known by its name for this process (``Problem(model_name=plant.name)``). Its functions
    are checked first (:func:`tshc.plants.plant.check_plant_code`: PlantCodeError with file:line)."""
    if plant.name in BUILTIN_PLANTS:
        raise PlantError(f"plant.name: {plant.name!r} is a built-in plant's name; choose another")
    check_plant_code(plant)
    _USER_PLANTS[plant.name] = plant
    return plant


def _where(e: BaseException, path: Path | None = None) -> str:
    """``:LINE`` of the innermost frame of ``e``'s traceback in ``path`` (any file when ``path`` is None), or ''."""
    import traceback

    if isinstance(e, SyntaxError) and e.lineno:
        return f":{e.lineno}"
    frames = [f for f in traceback.extract_tb(e.__traceback__) if path is None or Path(f.filename) == path]
    if not frames:
        return ""
    f = frames[-1]
    return f":{f.lineno}" if path is not None else f" ({f.filename}:{f.lineno})"


def load_plant_ref(ref: str) -> Plant:
    """Import a plant named ``module:ATTR`` or ``path/to/file.py:ATTR`` (``ATTR`` defaults to ``PLANT``) and
    register it. Only call this for a reference the user chose (command line or their own config)."""
    mod_part, _, attr = ref.partition(":")
    attr = attr or "PLANT"
    if mod_part.endswith(".py"):
        path = Path(mod_part).expanduser().resolve()
        if not path.is_file():
            raise PlantError(f"plant: no file {path}")
        name = "tshc_user_plant_" + hashlib.sha256(str(path).encode()).hexdigest()[:12]
        spec = importlib.util.spec_from_file_location(name, path)
        assert spec is not None and spec.loader is not None
        module = importlib.util.module_from_spec(spec)
        sys.modules[name] = module
        try:
            spec.loader.exec_module(module)
        except Exception as e:  # the plant author's code: say where, without a traceback
            sys.modules.pop(name, None)
            raise PlantError(f"plant: {path}{_where(e, path)} failed to load: {type(e).__name__}: {e}") from None
    else:
        try:
            module = importlib.import_module(mod_part)
        except ImportError as e:
            raise PlantError(f"plant: cannot import {mod_part!r}: {e}") from None
        except Exception as e:
            raise PlantError(f"plant: module {mod_part!r}{_where(e)} failed to load: {type(e).__name__}: {e}") from None
    plant = getattr(module, attr, None)
    if not isinstance(plant, Plant):
        raise PlantError(f"plant: {ref!r} does not name a tshc.plants.plant.Plant (attribute {attr!r})")
    if plant.name not in BUILTIN_PLANTS:
        register(plant)
    return plant


#: entry-point group through which an installed package offers plants (name = the plant's name)
ENTRY_POINT_GROUP = "tshc.plants"


def _installed(name: str) -> Plant | None:
    """The plant an installed distribution offers as entry point ``name`` in :data:`ENTRY_POINT_GROUP` (the user
    chose that code by installing it), loaded and registered; None when there is none."""
    from importlib.metadata import entry_points

    for ep in entry_points(group=ENTRY_POINT_GROUP):
        if ep.name == name:
            plant = ep.load()
            if not isinstance(plant, Plant) or plant.name != name:
                raise PlantError(f"plant: entry point {ep.value!r} ({ENTRY_POINT_GROUP}) is not a Plant named {name!r}")
            check_plant_code(plant)
            _USER_PLANTS[name] = plant
            return plant
    return None


def get_plant(name: str) -> Plant:
    """The plant called ``name``: a built-in, a user plant registered in this process, or an installed one
    (entry point group ``tshc.plants``)."""
    if name in BUILTIN_PLANTS:
        return importlib.import_module(BUILTIN_PLANTS[name]).PLANT
    if name in _USER_PLANTS:
        return _USER_PLANTS[name]
    plant = _installed(name) if isinstance(name, str) else None
    if plant is not None:
        return plant
    known = list(BUILTIN_PLANTS) + list(_USER_PLANTS)
    raise PlantError(
        f"model.name: {name!r} is not a known plant ({', '.join(known)}); a user plant must be named on the "
        "command line (--plant module:PLANT or file.py:PLANT) or registered with tshc.plants.plant.register"
    )


def plant_names() -> tuple[str, ...]:
    return tuple(BUILTIN_PLANTS) + tuple(_USER_PLANTS)


def plants_with_source_hash(sha: str) -> list[Plant]:
    """The built-in plants and the plants loaded in this process whose module's source has the sha256 ``sha``
    (:meth:`Plant.source_hash`); nothing is imported for it."""
    builtin = [importlib.import_module(m).PLANT for m in BUILTIN_PLANTS.values() if m in sys.modules]
    return [p for p in (*builtin, *_USER_PLANTS.values()) if p.source_hash() == sha]


def file_source_hash(path: str | Path) -> str | None:
    """sha256 of a Python file's source as :meth:`Plant.source_hash` computes it for its module, read without
    running it; None when there is no readable file."""
    import tokenize

    try:
        with tokenize.open(Path(path).expanduser()) as f:
            text = f.read()
    except (OSError, SyntaxError, UnicodeDecodeError):
        return None
    return hashlib.sha256(text.encode("utf-8")).hexdigest()


def whose_source_hash(sha: str, ref: str | None = None) -> str:
    """Which code has the recorded source hash ``sha``, for a file that names a plant tshc has not loaded: the
    plants loaded now (or built in) with that hash, and whether the file ``ref`` points at has it (read, never
    run). A clause for messages: ``"is that of no plant loaded now, and that of /x/quad.py (read, not run)"``."""
    owners = [f"the plant {p.name!r} loaded from {p.source}" for p in plants_with_source_hash(sha)]
    out = "is that of " + " and of ".join(owners) if owners else "is that of no plant loaded now"
    mod_part = (ref or "").partition(":")[0]
    if mod_part.endswith(".py"):
        path = Path(mod_part).expanduser()
        got = file_source_hash(path)
        if got is None:
            out += f", and there is no readable file {path}"
        elif got == sha:
            out += f", and that of {path} (read, not run)"
        else:
            out += f", and not that of {path} (read, not run): not the code the controller was certified on"
    return out
