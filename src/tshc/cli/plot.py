"""``tshc plot DIR``: the figures of a run (tshc.plots.run)."""

from __future__ import annotations

from pathlib import Path

import click

from tshc.cli.options import (
    DeclaredCommand,
    need_matplotlib,
    out_option,
    overwrite_option,
    plant_option,
    quiet_option,
    set_quiet,
)


@click.command("plot", cls=DeclaredCommand, declared_help={"figures": "tshc.plots.run:FIGURES_HELP"})
@plant_option
@click.argument("run_dir", metavar="DIR", type=click.Path(exists=True, file_okay=False, path_type=Path))
@out_option("Where to write the PNG figures (default: DIR).", required=False)
@overwrite_option("Replace figure files that exist there.")
@quiet_option("Print only one line: how many figures, written where.")
def plot_cmd(run_dir: Path, out: Path | None, overwrite: bool, quiet: bool) -> None:
    """Figures of the run in DIR from its controller.json (float64 re-simulation) and log.jsonl.

    {figures} Exit code 2: DIR holds no valid controller.json, a figure file exists already (without
    --overwrite), or matplotlib is missing.
    """
    from tshc.plots.run import plot_run

    need_matplotlib(hint="")
    set_quiet(quiet)
    try:
        files = plot_run(run_dir, out, overwrite=overwrite)
    except FileNotFoundError as e:
        raise click.BadParameter(str(e), param_hint="'DIR'") from None
    except FileExistsError as e:
        raise click.BadParameter(
            f"{e}; pass --overwrite to replace the figures", param_hint="'--out'" if out is not None else "'DIR'"
        ) from None
    except ImportError as e:
        raise click.ClickException(str(e)) from None
    except ValueError as e:
        raise click.BadParameter(str(e), param_hint="'DIR'") from None
    if quiet:
        click.echo(f"wrote {len(files)} figures into {out if out is not None else run_dir}")
        return
    for name, path in files.items():
        click.echo(f"wrote {path} ({name})")
