"""``tshc bench``: rollout throughput of the numba kernel, float64 and float32 (tshc.engine.bench)."""

from __future__ import annotations

import json

import click

from tshc.cli.options import json_option


@click.command()
@json_option("Print one JSON object instead of a report.")
@click.option(
    "--n",
    "candidates",
    type=click.IntRange(1, 1_000_000),
    default=1000,
    show_default=True,
    help="Candidates (parameter vectors) evaluated by numba, as n of Algorithm 1.",
)
@click.option(
    "--tasks",
    type=click.IntRange(1, 10_000),
    default=181,
    show_default=True,
    help="Headings evenly spaced over [0, 180] deg.",
)
@click.option(
    "--t-max",
    "t_max",
    type=click.IntRange(min=1, max=10_000_000),
    default=1000,
    show_default=True,
    help="Horizon per task (steps).",
)
@click.option(
    "--repeat",
    type=click.IntRange(min=1),
    default=3,
    show_default=True,
    help="Timed calls per precision; the best counts.",
)
def bench(as_json: bool, candidates: int, tasks: int, t_max: int, repeat: int) -> None:
    """Rollout throughput (rollout-steps/s) of the numba kernel, float64 and float32."""
    from tshc.engine.bench import format_report, run_bench

    r = run_bench(candidates=candidates, tasks=tasks, t_max=t_max, repeat=repeat)
    click.echo(json.dumps(r) if as_json else format_report(r))
