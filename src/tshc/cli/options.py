"""What the commands share: option decorators (``--out``, ``--overwrite``, ``--quiet``, ``--seed``, ``--precision``,
``--plant``, ...), the parsing of comma-separated option values, the checks of output paths, the logger set-up, and
help text that another module declares.

One option vocabulary for every command (docs/usage.md, "Options every command spells the same"): ``--out`` is
where a command's output goes (a folder, or one file where the command says so), ``--overwrite`` lets it replace
files that exist there (refused otherwise, exit 2), ``--resume`` continues an interrupted run, ``--quiet`` prints
only the final summary, ``--no-figures`` skips the PNG figures, ``--budget-rollouts`` / ``--budget-s`` are budgets
in rollouts / seconds. A second spelling an option accepts (``aliases``) is left out of ``--help``."""

from __future__ import annotations

import importlib
import inspect
import logging
import math
import os
import stat
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import click

#: the search precisions, in the order ``--precision`` offers them
PRECISIONS = ("float64", "float32")


def _load_plants(ctx: click.Context, param: click.Parameter, refs: tuple[str, ...]) -> tuple[str, ...]:
    """``--plant REF``: import the user's plant module (the only way a user plant's code runs; docs/plants.md)."""
    from tshc.plants import PlantError, load_plant_ref

    for ref in refs:
        try:
            load_plant_ref(ref)
        except (PlantError, ValueError, SyntaxError) as e:
            raise click.BadParameter(str(e), ctx=ctx, param=param) from None
    return refs


plant_option = click.option(
    "--plant",
    "plants",
    multiple=True,
    metavar="MODULE:PLANT|FILE.py:PLANT",
    callback=_load_plants,
    expose_value=False,
    is_eager=True,
    help="Load a user plant (its module's PLANT, or the attribute named after ':'); repeatable. Files and configs "
    "that name a user plant are honoured only for plants loaded this way (docs/plants.md).",
)


class FiniteFloatRange(click.FloatRange):
    """``click.FloatRange`` that also refuses NaN and infinite values (click lets NaN through every bound)."""

    def convert(self, value: Any, param: click.Parameter | None, ctx: click.Context | None) -> Any:
        rv = super().convert(value, param, ctx)
        if not math.isfinite(rv):
            self.fail(f"{value!r} is not a finite number.", param, ctx)
        return rv


#: the parallel parking scene's aisle width (tshc.problem.parking.AISLE, AISLE_RANGE)
aisle_option = click.option(
    "--aisle",
    type=FiniteFloatRange(4.0, 10.0),
    default=6.0,
    show_default=True,
    help="Parallel slot: metres from the parked cars' outer side to the opposite wall.",
)
no_check_hash_option = click.option(
    "--no-check-hash",
    "no_check_hash",
    is_flag=True,
    help="Use a controller file whose theta or claims differ from its recorded sha256 hashes (an edited file; "
    "its certificate does not cover it). Default: refuse it (exit 2).",
)
#: the start-pose grid of the parking scenes
nx_option = click.option(
    "--nx", type=click.IntRange(1, 50), default=5, show_default=True, help="Start positions along the aisle."
)
ny_option = click.option(
    "--ny", type=click.IntRange(1, 50), default=5, show_default=True, help="Start positions across it."
)


class AliasOption(click.Option):
    """An option with further spellings (``aliases``) that the command line accepts and ``--help`` does not show;
    an error message names the option by its first spelling."""

    def __init__(self, param_decls: Sequence[str], aliases: Sequence[str] = (), **kwargs: Any) -> None:
        super().__init__([*param_decls, *aliases], **kwargs)
        self.aliases = tuple(aliases)

    def _shown(self) -> list[str]:
        return [o for o in self.opts if o not in self.aliases]

    def get_help_record(self, ctx: click.Context) -> tuple[str, str] | None:
        opts = self.opts
        self.opts = self._shown()
        try:
            return super().get_help_record(ctx)
        finally:
            self.opts = opts

    def get_error_hint(self, ctx: click.Context | None) -> str:
        return " / ".join(f"'{o}'" for o in self._shown())


def option(*param_decls: str, aliases: Sequence[str] = (), **kwargs: Any) -> Callable:
    """``click.option`` with hidden ``aliases`` (:class:`AliasOption`)."""
    return click.option(*param_decls, cls=AliasOption, aliases=aliases, **kwargs)


def unusable(path: Path) -> str | None:
    """Why no file or folder can be made at ``path`` (a name longer than the file system allows, a file where a
    folder of the path must be); None when it can, or exists."""
    parts = path.parts
    for i in range(len(parts), -1, -1):
        here = Path(*parts[:i]) if i else Path(".")
        try:
            st = os.stat(here)
        except FileNotFoundError:
            continue
        except OSError as e:
            return f"{here}: {e.strerror}"
        if i < len(parts) and not stat.S_ISDIR(st.st_mode):
            return f"{here} is a file, not a folder"
        try:
            limit = os.pathconf(here, "PC_NAME_MAX")
        except (OSError, ValueError):
            limit = 255
        long = [p for p in parts[i:] if len(os.fsencode(p)) > limit]
        return f"the name {long[0][:24]}... is longer than {limit} bytes" if long else None
    return None


def _usable(ctx: click.Context, param: click.Parameter, value: Path | None) -> Path | None:
    reason = None if value is None else unusable(value)
    if reason is not None:
        raise click.BadParameter(f"{value}: cannot be created ({reason})", ctx=ctx, param=param)
    return value


def out_option(help: str, required: bool = True, directory: bool = True, aliases: Sequence[str] = ()) -> Callable:
    """``--out``: where a command's output goes, the folder it writes into (``directory=False``: one file)."""
    if directory:
        kind = click.Path(file_okay=False, dir_okay=True, path_type=Path)
    else:
        kind = click.Path(dir_okay=False, path_type=Path)
    return option("--out", "out", aliases=aliases, required=required, type=kind, callback=_usable, help=help)


def seed_option(help: str = "Random seed.", default: int | None = 0) -> Callable:
    """``--seed``: one random seed (``default=None``: the config's)."""
    return click.option(
        "--seed", type=click.IntRange(min=0), default=default, show_default=default is not None, help=help
    )


def seeds_option(default: str = "0,1,2", help: str = "Comma-separated seeds.") -> Callable:
    """``--seeds``: comma-separated seeds (:func:`csv_ints`)."""
    return click.option("--seeds", default=default, show_default=True, help=help)


def precision_option(help: str, default: str | None = None, choices: Sequence[str] = PRECISIONS) -> Callable:
    """``--precision``: the rollout precision of the search (a controller file is re-simulated in float64)."""
    return click.option(
        "--precision", type=click.Choice(list(choices)), default=default, show_default=default is not None, help=help
    )


def backend_option(choices: Sequence[str], help: str, default: str | None = None) -> Callable:
    """``--backend``: the rollout engine."""
    return click.option(
        "--backend", type=click.Choice(list(choices)), default=default, show_default=default is not None, help=help
    )


def flag(name: str, help: str, dest: str | None = None, aliases: Sequence[str] = ()) -> Callable:
    """An on/off option such as ``--quiet``, ``--overwrite``, ``--resume``, ``--no-figures``, ``--json``."""
    return option(name, *([dest] if dest else []), aliases=aliases, is_flag=True, help=help)


def quiet_option(help: str = "Print only the final summary line.") -> Callable:
    """``--quiet``: no progress lines and no notes (kernel compilation); the final summary only."""
    return flag("--quiet", help)


def overwrite_option(help: str, dest: str | None = None) -> Callable:
    """``--overwrite``: replace the files in ``--out`` that the command writes (refused without it, exit 2)."""
    return flag("--overwrite", help, dest)


def resume_option(help: str = "Continue the interrupted run in --out from its checkpoint.json.") -> Callable:
    return flag("--resume", help)


def no_figures_option(help: str = "Skip the PNG figures (no matplotlib needed).") -> Callable:
    """``--no-figures`` (also spelled ``--no-figure``)."""
    return flag("--no-figures", help, "no_figures", aliases=("--no-figure",))


def budget_rollouts_option(help: str, default: int) -> Callable:
    """``--budget-rollouts``: a budget counted in full rollouts (also spelled ``--budget``)."""
    return option(
        "--budget-rollouts",
        "budget_rollouts",
        aliases=("--budget",),
        type=click.IntRange(min=1),
        default=default,
        show_default=True,
        help=help,
    )


def budget_s_option(help: str, default: float, min_open: bool = False) -> Callable:
    """``--budget-s``: a budget in seconds (``min_open``: any positive number, else at least 1 s)."""
    kind = FiniteFloatRange(min=0.0, min_open=True) if min_open else FiniteFloatRange(min=1.0)
    return click.option("--budget-s", "budget_s", type=kind, default=default, show_default=True, help=help)


def json_option(help: str) -> Callable:
    return flag("--json", help, "as_json")


def allow_import_option(help: str) -> Callable:
    """``--allow-import``: a Gymnasium config's or file's success predicate (docs/gym.md)."""
    return click.option("--allow-import", "allow_import", multiple=True, metavar="MODULE:QUALNAME", help=help)


def csv_choice(value: str, allowed: Sequence[str], name: str) -> list[str]:
    """Comma-separated names, each one of ``allowed``."""
    items = [v.strip() for v in value.split(",") if v.strip()]
    bad = [v for v in items if v not in allowed]
    if bad or not items:
        raise click.BadParameter(f"{bad or value!r} not understood; allowed are {', '.join(allowed)}", param_hint=name)
    return items


def csv_ints(value: str, name: str) -> list[int]:
    """Comma-separated integers >= 0."""
    try:
        items = [int(v) for v in value.split(",") if v.strip()]
    except ValueError:
        items = []
    if not items or any(v < 0 for v in items):
        raise click.BadParameter(f"{value!r} must be a comma-separated list of integers >= 0", param_hint=name)
    return items


def floats(value: str, name: str, n: tuple[int, ...], fields: str = "", nonnegative: bool = False) -> list[float]:
    """Comma-separated finite numbers (``nonnegative``: each >= 0), as many as one of ``n``; ``fields`` names them
    in the message."""
    try:
        items = [float(v) for v in value.split(",")]
    except ValueError:
        items = []
    if (
        len(items) not in n
        or not all(math.isfinite(v) for v in items)
        or (nonnegative and not all(v >= 0 for v in items))
    ):
        want = " or ".join(str(k) for k in n)
        raise click.BadParameter(
            f"{value!r} must be {want} comma-separated finite numbers{' >= 0' if nonnegative else ''}"
            f"{f' {fields}' if fields else ''}",
            param_hint=name,
        )
    return items


#: an existing input file (not a folder), as a Path
INPUT_FILE = click.Path(exists=True, dir_okay=False, path_type=Path)


def refuse_existing(paths: Path | Sequence[Path], overwrite: bool, hint: str = "'--out'") -> None:
    """Refuse (exit 2) before any work to replace existing output files or folders unless ``--overwrite`` was
    given; the message names every one that exists."""
    if overwrite:
        return
    there = [p for p in ([paths] if isinstance(paths, Path) else paths) if p.exists()]
    if there:
        names = ", ".join(str(p) for p in there)
        raise click.BadParameter(
            f"{names} already exist{'s' if len(there) == 1 else ''}; pass --overwrite to replace "
            f"{'it' if len(there) == 1 else 'them'}",
            param_hint=hint,
        )


def refuse_unfinished(paths: Sequence[Path], resume: bool, overwrite: bool) -> None:
    """Refuse (exit 2) before any work to start over an interrupted run (the files it left, ``paths``) unless
    ``--resume`` continues it or ``--overwrite`` replaces it."""
    there = [p for p in paths if p.exists()]
    if there and not (resume or overwrite):
        raise click.BadParameter(
            f"{', '.join(map(str, there))} already exist{'s' if len(there) == 1 else ''} (an interrupted run); pass "
            "--resume to continue it or --overwrite to start afresh",
            param_hint="'--out'",
        )


def writable_file(path: Path, hint: str) -> None:
    """Refuse (exit 2, naming the option) before any work an output file whose folder does not exist or that is a
    folder itself."""
    reason = unusable(path)
    if reason is not None:
        raise click.BadParameter(f"{path}: cannot be created ({reason})", param_hint=hint)
    if path.is_dir():
        raise click.BadParameter(f"{path} is a folder; name the file to write", param_hint=hint)
    if not path.parent.is_dir():
        raise click.BadParameter(f"the folder {path.parent} does not exist; create it first", param_hint=hint)


def need_matplotlib(figures: bool = True, hint: str = ", or pass --no-figures") -> None:
    """Refuse (exit 2) before any work when figures are asked for and matplotlib is not installed."""
    if not figures:
        return
    try:
        import matplotlib  # noqa: F401
    except ImportError:
        raise click.UsageError(f"figures need matplotlib: pip install 'tshc[plot]'{hint}") from None


def setup_logging() -> None:
    """Messages of the ``tshc`` logger (kernel compilation) to stderr, once."""
    log = logging.getLogger("tshc")
    if not any(getattr(h, "_tshc_cli", False) for h in log.handlers):
        h = logging.StreamHandler()
        h.setFormatter(logging.Formatter("tshc: %(message)s"))
        h._tshc_cli = True  # type: ignore[attr-defined]
        log.addHandler(h)
        log.setLevel(logging.INFO)


def set_quiet(quiet: bool) -> None:
    """``--quiet``: only warnings from the ``tshc`` logger (no compile notes, no progress lines)."""
    logging.getLogger("tshc").setLevel(logging.WARNING if quiet else logging.INFO)


def declared(ref: str) -> Any:
    """The value ``"module:NAME"`` names (imported now)."""
    module, _, name = ref.partition(":")
    return getattr(importlib.import_module(module), name)


class DeclaredOption(click.Option):
    """An option whose help text, default or choices the module that owns them declares, so the command line
    names no plant and no experiment's part: ``declared={"help": "module:NAME", "default": ..., "choices": ...}``.
    They are read when the command runs or shows its help (:class:`DeclaredCommand`), so ``tshc --help`` imports
    none of those modules."""

    def __init__(self, *args: Any, declared: dict[str, str], **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self.declared = dict(declared)

    def resolve(self) -> None:
        for attr, ref in self.declared.items():
            value = declared(ref)
            if attr == "choices":
                self.type = click.Choice(list(value))
            elif attr == "help":
                self.help = inspect.cleandoc(value)
            else:
                setattr(self, attr, value)
        self.declared = {}


class DeclaredCommand(click.Command):
    """A command whose :class:`DeclaredOption` values, and the ``{name}`` places of its help that
    ``declared_help={"name": "module:NAME"}`` fills, are read before its arguments are parsed; its one-line
    summary in ``tshc --help`` (the help's first paragraph) needs none of them."""

    def __init__(self, *args: Any, declared_help: dict[str, str] | None = None, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self.declared_help = dict(declared_help or {})

    def parse_args(self, ctx: click.Context, args: list[str]) -> list[str]:
        for name, ref in self.declared_help.items():
            self.help = (self.help or "").replace("{" + name + "}", " ".join(declared(ref).split()))
        self.declared_help = {}
        for p in self.params:
            if isinstance(p, DeclaredOption):
                p.resolve()
        return super().parse_args(ctx, args)


def count(n: int, word: str) -> str:
    """``"1 task"``, ``"3 tasks"``: a count in a message."""
    return f"{n} {word}{'' if n == 1 else 's'}"


def tasks(n: int) -> str:
    """``"1 task"``, ``"3 tasks"``."""
    return count(n, "task")
