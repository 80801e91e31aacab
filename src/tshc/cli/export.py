"""``tshc export CONTROLLER --out FILE``: the controller as a C99 header (tshc.export.c), its network as an ONNX
graph (tshc.export.onnx) or its certified tasks as CommonRoad motion primitives (tshc.export.commonroad)."""

from __future__ import annotations

import re
from pathlib import Path

import click

from tshc.cli.options import INPUT_FILE, no_check_hash_option, out_option, overwrite_option, plant_option, writable_file


@click.command("export")
@plant_option
@click.argument("controller", type=INPUT_FILE)
@click.option(
    "--format",
    "fmt",
    type=click.Choice(["c", "onnx", "commonroad"]),
    default="c",
    show_default=True,
    help="Output: a C99 header of the whole controller, an ONNX graph of its network (needs the onnx extra), or "
    "its certified tasks as CommonRoad motion primitives (needs the commonroad extra).",
)
@out_option(
    "File to write, e.g. controller.h (c), controller.onnx (onnx) or primitives.xml (commonroad).", directory=False
)
@click.option(
    "--prefix",
    default="tshc",
    show_default=True,
    callback=lambda ctx, param, value: _check_prefix(value, ctx, param),
    help="Prefix of the generated C names (--format c): a C identifier of 1-32 characters.",
)
@click.option(
    "--precision",
    type=click.Choice(["float64", "float32"]),
    default="float64",
    show_default=True,
    help="Arithmetic of the export: double, or float only (c: no double anywhere, for a single-precision FPU).",
)
@overwrite_option("Replace an existing, different --out file.", "force")
@no_check_hash_option
def export_cmd(
    controller: Path, fmt: str, out: Path, prefix: str, precision: str, force: bool, no_check_hash: bool
) -> None:
    """Export CONTROLLER as a dependency-free C99 header (tshc_act, tshc_step, tshc_plan), its network as an ONNX
    graph, or its certified tasks as CommonRoad motion primitives (commonroad-search's XML) (docs/export.md).

    Exit code 2: CONTROLLER is not a valid controller file, does not match its recorded hashes or cannot be
    exported, --prefix is not a C identifier or does not apply, or --out exists with other content (without
    --overwrite); 1: a certified task does not re-simulate as claimed (commonroad)."""
    ctx = click.get_current_context()
    prefix_given = ctx.get_parameter_source("prefix") != click.core.ParameterSource.DEFAULT
    precision_given = ctx.get_parameter_source("precision") != click.core.ParameterSource.DEFAULT
    writable_file(out, "'--out'")
    if fmt != "c" and prefix_given:
        raise click.BadParameter(f"names C symbols; --format {fmt} writes none (leave it out)", param_hint="'--prefix'")
    if fmt == "onnx":
        from tshc.export import onnx as onnx_export

        missing = onnx_export.missing_extra(("onnx",))
        if missing:
            raise click.UsageError(f"--format onnx needs {', '.join(missing)}: {onnx_export.INSTALL_HINT}")
    if fmt == "commonroad":
        from tshc.export import commonroad as cr

        if cr.missing_extra():
            raise click.UsageError(f"--format commonroad needs {', '.join(cr.missing_extra())}: {cr.INSTALL_HINT}")
        if precision_given:
            raise click.BadParameter(
                "applies to --format c and onnx; CommonRoad states are written as the float64 closed loop",
                param_hint="'--precision'",
            )
    try:
        if fmt == "onnx":
            path = onnx_export.main_export_onnx(
                controller, out, force=force, check_hash=not no_check_hash, precision=precision
            )
        elif fmt == "commonroad":
            try:
                path = cr.main_export(controller, out, force=force, check_hash=not no_check_hash)
            except cr.ClaimError as e:
                raise click.ClickException(str(e)) from None
        else:
            from tshc.export.c import main_export

            path = main_export(
                controller,
                out,
                fmt=fmt,
                force=force,
                name_prefix=prefix,
                check_hash=not no_check_hash,
                precision=precision,
            )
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
