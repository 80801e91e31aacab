"""``tshc export CONTROLLER --out FILE``: the controller as a C99 header (tshc.export.c) or as CommonRoad motion
primitives (tshc.export.commonroad)."""

from __future__ import annotations

import re
from pathlib import Path

import click

from tshc.cli.options import INPUT_FILE, no_check_hash_option, out_option, overwrite_option, plant_option, writable_file


@click.command("export")
@plant_option
@click.argument("controller", type=INPUT_FILE)
@click.option(
    "--format", "fmt", type=click.Choice(["c", "commonroad"]), default="c", show_default=True, help="Output format."
)
@out_option("File to write: the C header (controller.h) or the primitives (primitives.xml).", directory=False)
@click.option(
    "--prefix",
    default="tshc",
    show_default=True,
    callback=lambda ctx, param, value: _check_prefix(value, ctx, param),
    help="Prefix of the generated C names: a C identifier of 1-32 characters.",
)
@overwrite_option("Replace an existing, different --out file.", "force")
@no_check_hash_option
def export_cmd(controller: Path, fmt: str, out: Path, prefix: str, force: bool, no_check_hash: bool) -> None:
    """Export CONTROLLER as a dependency-free C99 header (tshc_act, tshc_step, tshc_plan), or with --format
    commonroad its certified tasks as CommonRoad motion primitives (commonroad-search's XML; pip install
    'tshc[commonroad]').

    Exit code 2: CONTROLLER is not a valid controller file or does not match its recorded hashes, --prefix is not a
    C identifier, or --out exists with other content (without --overwrite); 1: a certified task does not
    re-simulate as claimed (commonroad)."""
    from tshc.export import commonroad as cr
    from tshc.export.c import main_export

    if fmt == "commonroad":
        if cr.missing_extra():
            raise click.UsageError(f"--format commonroad needs {', '.join(cr.missing_extra())}: {cr.INSTALL_HINT}")
        if click.get_current_context().get_parameter_source("prefix") != click.core.ParameterSource.DEFAULT:
            raise click.BadParameter(
                "names the C identifiers; --format commonroad writes none", param_hint="'--prefix'"
            )
    writable_file(out, "'--out'")
    try:
        if fmt == "commonroad":
            path = cr.main_export(controller, out, force=force, check_hash=not no_check_hash)
        else:
            path = main_export(controller, out, fmt=fmt, force=force, name_prefix=prefix, check_hash=not no_check_hash)
    except cr.ClaimError as e:
        raise click.ClickException(str(e)) from None
    except FileExistsError as e:
        raise click.BadParameter(str(e), param_hint="'--out'") from None
    except ValueError as e:
        raise click.BadParameter(str(e), param_hint="'CONTROLLER'") from None
    click.echo(f"wrote {path}")


#: a C identifier of 1-32 characters (the prefix of every generated name)
C_PREFIX = re.compile(r"[A-Za-z_][A-Za-z0-9_]{0,31}")


def _check_prefix(value: str, ctx: click.Context, param: click.Parameter) -> str:
    """``--prefix``: refused (exit 2, naming it) before the file is read unless it is a C identifier."""
    if not C_PREFIX.fullmatch(value):
        raise click.BadParameter(
            f"{value!r} must be a C identifier of 1-32 characters ([A-Za-z_][A-Za-z0-9_]*)", ctx=ctx, param=param
        )
    return value
