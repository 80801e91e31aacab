"""Command line: ``tshc train``, ``tshc plot``, ``tshc reproduce exp1|...|exp6|compare|exp6-rl``, ``tshc verify``,
``tshc export``, ``tshc drive``, ``tshc bench`` (or ``python -m tshc``); one module per command, the options they
share in :mod:`tshc.cli.options`.

Exit codes: 0 success; 1 the run finished but failed (no restart solved, or the controller file does not
verify); 2 bad command-line input (click names the option).
"""

from __future__ import annotations

from collections.abc import Sequence

import click

from tshc import __version__
from tshc.cli import bench, drive, export, plot, reproduce, train, verify
from tshc.cli.options import setup_logging


@click.group(context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(__version__, prog_name="tshc")
def cli() -> None:
    """tshc: Task Separation with Hill Climbing (Plessen 2017)."""


for command in (
    reproduce.reproduce,
    train.train_cmd,
    plot.plot_cmd,
    bench.bench,
    verify.verify_cmd,
    export.export_cmd,
    drive.drive_cmd,
):
    cli.add_command(command)


def main(argv: Sequence[str] | None = None) -> None:
    """Console entry point (``tshc``)."""
    setup_logging()
    cli.main(args=list(argv) if argv is not None else None, prog_name="tshc")


if __name__ == "__main__":  # pragma: no cover
    main()
