"""``tshc export CONTROLLER --out FILE``: the controller as a C99 header (tshc.export.c) or its network as an ONNX
graph (tshc.export.onnx)."""

from __future__ import annotations

from pathlib import Path

import click

from tshc.cli.options import INPUT_FILE, no_check_hash_option, out_option, overwrite_option, plant_option, writable_file


@click.command("export")
@plant_option
@click.argument("controller", type=INPUT_FILE)
@click.option(
    "--format",
    "fmt",
    type=click.Choice(["c", "onnx"]),
    default="c",
    show_default=True,
    help="Output: a C99 header of the whole controller, or an ONNX graph of its network (needs the onnx extra).",
)
@out_option("File to write, e.g. controller.h (c) or controller.onnx (onnx).", directory=False)
@click.option("--prefix", default="tshc", show_default=True, help="Prefix of the generated C names (--format c).")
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
    """Export CONTROLLER as a dependency-free C99 header (tshc_act, tshc_step, tshc_plan) or its network as an ONNX
    graph (docs/export.md).

    Exit code 2: CONTROLLER is not a valid controller file, does not match its recorded hashes or cannot be
    exported."""
    writable_file(out, "'--out'")
    if fmt == "onnx":
        from tshc.export import onnx as onnx_export

        if click.get_current_context().get_parameter_source("prefix") != click.core.ParameterSource.DEFAULT:
            raise click.BadParameter("names C symbols; an ONNX graph has none (leave it out)", param_hint="'--prefix'")
        missing = onnx_export.missing_extra(("onnx",))
        if missing:
            raise click.UsageError(f"--format onnx needs {', '.join(missing)}: {onnx_export.INSTALL_HINT}")
    try:
        if fmt == "onnx":
            path = onnx_export.main_export_onnx(
                controller, out, force=force, check_hash=not no_check_hash, precision=precision
            )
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
