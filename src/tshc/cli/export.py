"""``tshc export CONTROLLER --out FILE``: the controller as a C99 header (tshc.export.c)."""

from __future__ import annotations

from pathlib import Path

import click

from tshc.cli.options import INPUT_FILE, no_check_hash_option, out_option, overwrite_option, plant_option, writable_file


@click.command("export")
@plant_option
@click.argument("controller", type=INPUT_FILE)
@click.option("--format", "fmt", type=click.Choice(["c"]), default="c", show_default=True, help="Output language.")
@out_option("Header file to write, e.g. controller.h.", directory=False)
@click.option("--prefix", default="tshc", show_default=True, help="Prefix of the generated C names.")
@overwrite_option("Replace an existing, different --out file.", "force")
@no_check_hash_option
def export_cmd(controller: Path, fmt: str, out: Path, prefix: str, force: bool, no_check_hash: bool) -> None:
    """Export CONTROLLER as a dependency-free C99 header (tshc_act, tshc_step, tshc_plan).

    Exit code 2: CONTROLLER is not a valid controller file or does not match its recorded hashes."""
    from tshc.export.c import main_export

    writable_file(out, "'--out'")
    try:
        path = main_export(controller, out, fmt=fmt, force=force, name_prefix=prefix, check_hash=not no_check_hash)
    except FileExistsError as e:
        raise click.BadParameter(str(e), param_hint="'--out'") from None
    except ValueError as e:
        raise click.BadParameter(str(e), param_hint="'CONTROLLER'") from None
    click.echo(f"wrote {path}")
