"""Command line: ``tshc train``, ``tshc plot``, ``tshc reproduce exp1|...|exp6|compare|exp6-rl``, ``tshc verify``,
``tshc export``, ``tshc bench`` (or ``python -m tshc``).

Exit codes: 0 success; 1 the run finished but failed (no restart solved, or the controller file does not
verify); 2 bad command-line input (click names the option).
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from pathlib import Path

import click

from tshc import __version__


@click.group(context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(__version__, prog_name="tshc")
def cli() -> None:
    """tshc: Task Separation with Hill Climbing (Plessen 2017)."""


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
#: the parallel parking scene's aisle width (tshc.problem.parking.AISLE, AISLE_RANGE)
aisle_option = click.option(
    "--aisle",
    type=click.FloatRange(4.0, 10.0),
    default=6.0,
    show_default=True,
    help="Parallel slot: metres from the parked cars' outer side to the opposite wall.",
)


def need_matplotlib(figures: bool = True, hint: str = ", or pass --no-figures") -> None:
    """Refuse (exit 2) before any work when figures are asked for and matplotlib is not installed."""
    if not figures:
        return
    try:
        import matplotlib  # noqa: F401
    except ImportError:
        raise click.UsageError(f"figures need matplotlib: pip install 'tshc[plot]'{hint}") from None


no_check_hash_option = click.option(
    "--no-check-hash",
    "no_check_hash",
    is_flag=True,
    help="Use a controller file whose theta or claims differ from its recorded sha256 hashes (an edited file; "
    "its certificate does not cover it). Default: refuse it (exit 2).",
)


@cli.group()
def reproduce() -> None:
    """Reproduce an experiment of the paper."""


@reproduce.command("exp4")
@click.option(
    "--out",
    "out",
    required=True,
    type=click.Path(file_okay=False, dir_okay=True, path_type=Path),
    help="Output directory (created if missing) for controller.json, log.jsonl, summary.json.",
)
@click.option("--seed", type=click.IntRange(min=0), default=0, show_default=True, help="Random seed.")
@click.option(
    "--n",
    "n",
    type=click.IntRange(min=1),
    default=None,
    help="Candidates per iteration (default: CONFIG['ours']['n'] in tshc.experiments.exp4).",
)
@click.option("--overwrite", is_flag=True, help="Replace an existing controller.json in --out.")
@click.option("--resume", is_flag=True, help="Continue the interrupted run in --out from its checkpoint.json.")
@click.option("--quiet", is_flag=True, help="Print only the final summary line.")
@click.option(
    "--precision",
    type=click.Choice(["float64", "float32"]),
    default="float64",
    show_default=True,
    help="Rollout precision of the search; the controller file is always re-simulated in float64.",
)
def reproduce_exp4(
    out: Path, seed: int, n: int | None, overwrite: bool, resume: bool, quiet: bool, precision: str
) -> None:
    """Experiment 4: one 180 deg turn encoded in an MLP-[5,8,2] (paper Sect. IV-C)."""
    from tshc.experiments import exp4

    set_quiet(quiet)
    try:
        summary = exp4.reproduce(
            out, seed=seed, n=n, quiet=quiet, overwrite=overwrite, precision=precision, resume=resume
        )
    except (FileExistsError, FileNotFoundError, ValueError) as e:
        raise click.BadParameter(str(e), param_hint="'--out'") from None
    solved = summary["restarts_solved"]
    tr = summary["task_result"]
    click.echo(
        f"exp4 seed {seed}: {solved}/{summary['n_restarts']} restarts solved in "
        f"{summary['wall_time_s']:.1f} s (n {summary['n']}, t_max {summary['t_max']}, "
        f"{summary['rollout_steps_per_s'] or 0:.3g} rollout-steps/s)"
    )
    if not quiet:
        for r in summary["restarts"]:
            p = "-" if r["best_path"] is None else f"{-r['best_path']:.2f} m"
            click.echo(f"  restart {r['restart']}: solved={r['solved']} shortest solving path {p}")
    click.echo(
        f"theta*: solved={tr['solved']} steps={tr['steps']} path {-tr['path_length']:.2f} m; "
        f"verify {'ok' if summary['verify_ok'] else 'FAILED'}; wrote {out}"
    )
    if not summary["verify_ok"]:
        for f in summary["verify_failures"]:
            click.echo(f"  verify: {f}", err=True)
    if solved == 0 or not summary["verify_ok"]:
        raise SystemExit(1)


@reproduce.command("exp5")
@click.option(
    "--out",
    "out",
    required=True,
    type=click.Path(file_okay=False, dir_okay=True, path_type=Path),
    help="Output directory (created if missing): <run>/controller.json and log.jsonl per run, summary.json, "
    "fig_grid.png, fig_dyn.png.",
)
@click.option("--seed", type=click.IntRange(min=0), default=0, show_default=True, help="Random seed.")
@click.option(
    "--parts",
    default="grid,dyn",
    show_default=True,
    help="Comma-separated task sets: grid (Experiment 3's heading grid, 19 tasks), dyn (lane changes and a turn).",
)
@click.option("--n", "n", type=click.IntRange(min=1), default=None, help="Candidates per iteration (quick checks).")
@click.option("--iterations", "n_iter", type=click.IntRange(min=1), default=None, help="Iterations per restart.")
@click.option("--restarts", "n_restarts", type=click.IntRange(min=1), default=None, help="Restarts.")
@click.option(
    "--precision",
    type=click.Choice(["float64", "float32"]),
    default=None,
    help="Rollout precision of the search (default float32); every reported figure is a float64 re-simulation.",
)
@click.option("--no-figures", is_flag=True, help="Skip the PNG figures (no matplotlib needed).")
@click.option("--overwrite", is_flag=True, help="Replace an existing summary.json in --out.")
@click.option("--quiet", is_flag=True, help="Print only the final table.")
def reproduce_exp5(
    out: Path,
    seed: int,
    parts: str,
    n: int | None,
    n_iter: int | None,
    n_restarts: int | None,
    precision: str | None,
    no_figures: bool,
    overwrite: bool,
    quiet: bool,
) -> None:
    """Experiment 5 (ours): kinematic bicycle against the dynamic single-track model (docs/experiments.md)."""
    from tshc.experiments import exp5

    need_matplotlib(not no_figures)
    set_quiet(quiet)
    chosen = _csv_choice(parts, exp5.PARTS, "--parts")
    if (out / "summary.json").exists() and not overwrite:
        raise click.BadParameter(
            f"{out / 'summary.json'} already exists; pass --overwrite to replace it", param_hint="'--out'"
        )
    summary = exp5.reproduce(
        out,
        seed=seed,
        parts=chosen,
        quiet=quiet,
        overwrite=overwrite,
        figures=not no_figures,
        precision=precision,
        n=n,
        n_restarts=n_restarts,
        n_iter=n_iter,
    )
    for r in summary["runs"]:
        mm = r.get("on_single_track")
        extra = f"  on single_track {mm['tasks_solved']}/{r['n_tasks']}" if mm else ""
        click.echo(
            f"{r['run']:18s} {r['tasks_solved']:3d}/{r['n_tasks']} solved  {r['wall_time_s']:7.1f} s  "
            f"{(r['rollout_steps_per_s'] or 0) / 1e6:6.2f} M steps/s{extra}"
        )
    click.echo(f"exp5: verify {'ok' if summary['verify_ok'] else 'FAILED'}; wrote {out}")
    if not summary["verify_ok"]:
        raise SystemExit(1)


@reproduce.command("exp6")
@click.option("--out", "out", required=True, type=click.Path(file_okay=False, path_type=Path), help="Output directory.")
@click.option("--seed", type=click.IntRange(min=0), default=0, show_default=True, help="Random seed.")
@click.option(
    "--budget-s",
    type=click.FloatRange(min=1.0),
    default=450.0,
    show_default=True,
    help="Budget of the search per network, the whole curriculum (s, on --clock); the grid stage gets at least a "
    "quarter of it.",
)
@click.option("--n", type=click.IntRange(min=2), default=50, show_default=True, help="Candidates per iteration.")
@click.option(
    "--stage-s",
    type=click.FloatRange(min=1.0),
    default=150.0,
    show_default=True,
    help="The most seconds an attempt at a curriculum stage before the last (the whole grid) may take.",
)
@click.option(
    "--partition",
    type=click.IntRange(1, 4),
    default=4,
    show_default=True,
    help="Networks per scenario (1 to 4): K > 1 trains one per group of start poses, --budget-s each (a network "
    "that finishes early hands its unused seconds to the next), and writes a partition file dispatched by the "
    "nearest start pose.",
)
@click.option(
    "--workers",
    type=click.IntRange(min=1),
    default=1,
    show_default=True,
    help="Partition members trained at once, each in its own process (at most --partition).",
)
@click.option(
    "--pace",
    type=click.Choice(["own", "together"]),
    default="own",
    show_default=True,
    help="How the start poses walk out from the goal: each at its own pace, or all at one shared fraction.",
)
@click.option(
    "--clock",
    type=click.Choice(["work", "wall"]),
    default="work",
    show_default=True,
    help="What --budget-s and --stage-s are measured in: seconds of work (5e6 rollout steps each, so a run gives "
    "the same networks however fast the machine is) or seconds on the wall clock.",
)
@click.option(
    "--share/--no-share",
    default=True,
    show_default=True,
    help="A network starts its walk and its grid stage from a network trained before it on other start poses "
    "where that one solves more of its grid.",
)
@click.option(
    "--scenario",
    "scenarios",
    type=click.Choice(["parallel", "bay"]),
    multiple=True,
    help="Scenario(s) to run (default: both).",
)
@click.option("--nx", type=click.IntRange(1, 50), default=5, show_default=True, help="Start positions along the aisle.")
@click.option("--ny", type=click.IntRange(1, 50), default=5, show_default=True, help="Start positions across it.")
@aisle_option
@click.option("--no-figures", is_flag=True, help="Skip the PNG figures (no matplotlib needed).")
@click.option("--overwrite", is_flag=True, help="Replace an existing run in --out.")
@click.option("--quiet", is_flag=True, help="Print only the final summary lines.")
def reproduce_exp6(
    out: Path,
    seed: int,
    budget_s: float,
    n: int,
    stage_s: float,
    partition: int,
    pace: str,
    share: bool,
    clock: str,
    workers: int,
    scenarios,
    nx: int,
    ny: int,
    aisle: float,
    no_figures: bool,
    overwrite: bool,
    quiet: bool,
) -> None:
    """Experiment 6 (ours): up to four networks per parking scenario (a partition by start pose), certified per
    start pose (docs/experiments.md)."""
    from tshc.experiments import exp6

    try:
        import rsplan  # noqa: F401
    except ImportError:
        raise click.UsageError(
            "exp6 needs rsplan for its curriculum and the Reeds-Shepp lengths: pip install 'tshc[parking]'"
        ) from None
    need_matplotlib(not no_figures)
    set_quiet(quiet)
    try:
        summary = exp6.reproduce(
            out,
            seed=seed,
            budget_s=budget_s,
            n=n,
            stage_s=stage_s,
            partition=partition,
            pace=pace,
            share=share,
            clock=clock,
            workers=workers,
            scenarios=tuple(scenarios) or tuple(exp6.SCENARIOS),
            nx=nx,
            ny=ny,
            figures=not no_figures,
            overwrite=overwrite,
            quiet=quiet,
            aisle=aisle,
        )
    except FileExistsError as e:
        raise click.UsageError(str(e)) from None
    for name, s in summary["scenarios"].items():
        click.echo(
            f"exp6 {name}: {s['certified']}/{s['tasks']} start poses certified in {s['wall_time_s']:.0f} s; "
            f"min clearance {s['min_clearance_m']}; verify {'ok' if s['verify_ok'] else 'FAILED'}; wrote {out / name}"
        )
    if not all(s["verify_ok"] for s in summary["scenarios"].values()):
        raise SystemExit(1)


@reproduce.command("exp2")
@click.option(
    "--out",
    "out",
    required=True,
    type=click.Path(file_okay=False, dir_okay=True, path_type=Path),
    help="Output directory (created if missing): <study>/controller.json, <study>/log.jsonl, fig_<study>.png, "
    "summary.json.",
)
@click.option("--seed", type=click.IntRange(min=0), default=0, show_default=True, help="Random seed.")
@click.option(
    "--studies",
    default="abc",
    show_default=True,
    help="Which studies to run: a (swing-up), b (both tasks at once), c (ablation: one task drawn per iteration).",
)
@click.option(
    "--iterations",
    "n_iter",
    type=click.IntRange(min=1),
    default=None,
    help="Iterations per restart, for quick checks only (default: the paper's 100).",
)
@click.option(
    "--precision",
    type=click.Choice(["float64", "float32"]),
    default=None,
    help="Rollout precision of the search (default float64); every reported figure is a float64 re-simulation.",
)
@click.option("--no-figures", is_flag=True, help="Skip the PNG figures (no matplotlib needed).")
@click.option("--overwrite", is_flag=True, help="Replace existing controller files in --out.")
@click.option("--resume", is_flag=True, help="Keep the studies an interrupted run in --out finished; run the others.")
@click.option("--quiet", is_flag=True, help="Print only one line per study.")
def reproduce_exp2(
    out: Path,
    seed: int,
    studies: str,
    n_iter: int | None,
    precision: str | None,
    no_figures: bool,
    overwrite: bool,
    resume: bool,
    quiet: bool,
) -> None:
    """Experiment 2: cart-pole swing-up and stabilisation in one MLP-[5,64,64,1] (paper Sect. IV-B)."""
    from tshc.experiments import exp2

    need_matplotlib(not no_figures)
    set_quiet(quiet)
    chosen = tuple(dict.fromkeys(studies))
    if not chosen or any(s not in exp2.STUDIES for s in chosen):
        raise click.BadParameter(
            f"{studies!r}: use letters from {''.join(exp2.STUDIES)}, e.g. abc or b", param_hint="'--studies'"
        )
    try:
        summary = exp2.reproduce(
            out,
            seed=seed,
            quiet=quiet,
            overwrite=overwrite,
            studies=chosen,
            n_iter=n_iter,
            precision=precision,
            figures=not no_figures,
            resume=resume,
        )
    except (FileExistsError, ValueError) as e:
        raise click.BadParameter(str(e), param_hint="'--out'") from None
    failed = False
    for s, st in summary["studies"].items():
        if quiet:
            click.echo(
                f"exp2 ({s}): {st['restarts_valid']}/{st['n_restarts']} restarts valid in {st['wall_time_s']:.1f} s; "
                f"controller solves {st['controller']['solved']}; verify {'ok' if st['verify_ok'] else 'FAILED'}"
            )
        for f in st["verify_failures"]:
            click.echo(f"  verify ({s}): {f}", err=True)
        # (c) is an ablation expected to fail; (a) and (b) fail when no restart is valid
        failed = failed or not st["verify_ok"] or (s != "c" and st["restarts_valid"] == 0)
    click.echo(f"wrote {out}")
    if failed:
        raise SystemExit(1)


@reproduce.command("exp3")
@click.option(
    "--out",
    "out",
    required=True,
    type=click.Path(file_okay=False, dir_okay=True, path_type=Path),
    help="Output directory (created if missing) for controller.json, log.jsonl, summary.json and figures.",
)
@click.option("--seed", type=click.IntRange(min=0), default=0, show_default=True, help="Random seed.")
@click.option(
    "--step-deg",
    "tasks_step",
    type=click.FloatRange(min=0.01, max=180.0),
    default=1.0,
    show_default=True,
    help="Heading grid step in degrees: 1 gives the paper's 181 tasks, 10 gives 19.",
)
@click.option(
    "--n",
    "n",
    type=click.IntRange(min=1),
    default=None,
    help="Candidates per iteration (default: CONFIG['ours']['n'] in tshc.experiments.exp3).",
)
@click.option(
    "--t-max",
    "t_max",
    type=click.IntRange(min=1, max=4000),
    default=None,
    help="Steps per task (default: CONFIG['ours']['t_max']; at most 4000).",
)
@click.option(
    "--precision",
    type=click.Choice(["float64", "float32"]),
    default=None,
    help="Rollout precision of the search (default float32); the controller file is always re-simulated in float64.",
)
@click.option("--no-figures", is_flag=True, help="Skip the PNG figures (no matplotlib needed).")
@click.option(
    "--selection",
    type=click.Choice(["return", "tasks"]),
    default="return",
    show_default=True,
    help="Step 29: argmax J (the paper) or tasks solved first, J second (a variant).",
)
@click.option("--elitism", is_flag=True, help="Variant: keep theta unless i* is as good. Off in the paper.")
@click.option(
    "--variant",
    type=click.Choice(
        ["paper", "pruned", "elitism", "tasks", "tasks-pruned", "tasks-elitism", "tasks-elitism-pruned", "best"]
    ),
    default=None,
    help="A named search variant (sets --selection and --elitism); 'best': the ablation's best. "
    "Default: the paper's algorithm, or what --selection/--elitism say.",
)
@click.option(
    "--partition",
    default=None,
    help="Task partitioning: train K networks on K heading ranges (an integer) or 'auto' (peel off what one network "
    "encodes); writes partition.json. Uses --variant (default best).",
)
@click.option("--restarts", type=click.IntRange(min=1), default=None, help="Restarts (default: the paper's 10).")
@click.option("--iterations", type=click.IntRange(min=1), default=None, help="Iterations per restart (default 20).")
@click.option("--workers", type=click.IntRange(min=1), default=1, show_default=True, help="Processes for --partition.")
@click.option(
    "--repair",
    type=click.IntRange(min=0, max=8),
    default=0,
    show_default=True,
    help="With --partition K: up to this many extra members for the tasks no range encoded.",
)
@click.option("--overwrite", is_flag=True, help="Replace an existing controller.json in --out.")
@click.option("--resume", is_flag=True, help="Continue the interrupted run in --out from its checkpoint.json.")
@click.option("--quiet", is_flag=True, help="Print only the final summary line.")
def reproduce_exp3(
    out: Path,
    seed: int,
    tasks_step: float,
    n: int | None,
    t_max: int | None,
    precision: str | None,
    no_figures: bool,
    selection: str,
    elitism: bool,
    variant: str | None,
    partition: str | None,
    restarts: int | None,
    iterations: int | None,
    workers: int,
    repair: int,
    overwrite: bool,
    resume: bool,
    quiet: bool,
) -> None:
    """Experiment 3: 181 heading changes encoded in one MLP-[5,8,2] (paper Sect. IV-C, Fig. 5)."""
    from tshc.experiments import exp3

    need_matplotlib(not no_figures and partition is None)
    set_quiet(quiet)
    if partition is not None:
        if resume:
            raise click.BadParameter("applies to one network; a partitioned run starts over", param_hint="'--resume'")
        if partition != "auto" and not (partition.isdigit() and int(partition) >= 1):
            raise click.BadParameter(f"{partition!r} must be an integer >= 1 or 'auto'", param_hint="'--partition'")
        if (out / "partition.json").exists() and not overwrite:
            raise click.BadParameter(
                f"{out / 'partition.json'} already exists; pass --overwrite to replace it", param_hint="'--out'"
            )
        try:
            s = exp3.reproduce_partitioned(
                out,
                partition if partition == "auto" else int(partition),
                seed=seed,
                variant=variant or "best",
                tasks_step=tasks_step,
                n=n,
                n_restarts=restarts,
                n_iter=iterations,
                t_max=t_max,
                workers=workers,
                precision=precision,
                quiet=quiet,
                overwrite=overwrite,
                repair=repair,
            )
        except ValueError as e:
            raise click.BadParameter(str(e), param_hint="'--partition'") from None
        if quiet:
            click.echo(f"exp3 partition {partition}: {s['tasks_solved']}/{s['n_tasks']} in {s['wall_time_s']:.1f} s")
        if not s["verify_ok"]:
            raise SystemExit(1)
        return

    if variant is not None and (selection != "return" or elitism):
        raise click.BadParameter("give either --variant or --selection/--elitism, not both", param_hint="'--variant'")
    try:
        s = exp3.reproduce(
            out,
            seed=seed,
            n=n,
            tasks_step=tasks_step,
            quiet=quiet,
            overwrite=overwrite,
            t_max=t_max,
            precision=precision,
            figures=not no_figures,
            selection=selection,
            elitism=elitism,
            variant=variant,
            n_restarts=restarts,
            n_iter=iterations,
            resume=resume,
        )
    except (FileExistsError, FileNotFoundError, ValueError) as e:
        raise click.BadParameter(str(e), param_hint="'--out'") from None
    if quiet:
        click.echo(
            f"exp3 seed {seed} ({s['variant']}): {s['tasks_solved']}/{s['n_tasks']} tasks in {s['wall_time_s']:.1f} s; "
            f"verify {'ok' if s['verify_ok'] else 'FAILED'}; wrote {out}"
        )
    if not s["verify_ok"]:
        for f in s["verify_failures"]:
            click.echo(f"  verify: {f}", err=True)
        raise SystemExit(1)


def _csv_choice(value: str, allowed: tuple[str, ...], name: str) -> list[str]:
    items = [v.strip() for v in value.split(",") if v.strip()]
    bad = [v for v in items if v not in allowed]
    if bad or not items:
        raise click.BadParameter(f"{bad or value!r} not understood; allowed are {', '.join(allowed)}", param_hint=name)
    return items


def _csv_ints(value: str, name: str) -> list[int]:
    try:
        items = [int(v) for v in value.split(",") if v.strip()]
    except ValueError:
        items = []
    if not items or any(v < 0 for v in items):
        raise click.BadParameter(f"{value!r} must be a comma-separated list of integers >= 0", param_hint=name)
    return items


@reproduce.command("exp1")
@click.option(
    "--out",
    "out",
    required=True,
    type=click.Path(file_okay=False, dir_okay=True, path_type=Path),
    help="Output directory (created if missing) for summary.json, tshc/controller.json and fig4_trajectories.png.",
)
@click.option("--seeds", default="0,1,2", show_default=True, help="Comma-separated seeds.")
@click.option(
    "--methods",
    default="tshc,ppo,ddpg,sac_her,openai_es",
    show_default=True,
    help="Comma-separated methods; ppo, ddpg and sac_her need the baselines extra (pip install 'tshc[baselines]').",
)
@click.option(
    "--budget",
    type=click.IntRange(min=1),
    default=1000,
    show_default=True,
    help="Full rollouts per method and seed (the paper: 1000).",
)
@click.option("--no-figures", is_flag=True, help="Skip Fig. 4 (no matplotlib needed).")
@click.option("--overwrite", is_flag=True, help="Replace an existing summary.json in --out.")
@click.option("--resume", is_flag=True, help="Keep the records of the interrupted run in --out; run the rest.")
@click.option("--quiet", is_flag=True, help="Print only the final table.")
def reproduce_exp1(
    out: Path, seeds: str, methods: str, budget: int, no_figures: bool, overwrite: bool, resume: bool, quiet: bool
) -> None:
    """Experiment 1: TSHC against PPO, DDPG, SAC+HER and OpenAI-ES on one sparse task (paper Sect. IV-A)."""
    from tshc.experiments import exp1

    need_matplotlib(not no_figures)
    set_quiet(quiet)
    method_list = _csv_choice(methods, exp1.METHODS, "'--methods'")
    seed_list = _csv_ints(seeds, "'--seeds'")
    try:
        s = exp1.reproduce(
            out,
            seeds=seed_list,
            methods=method_list,
            budget=budget,
            figures=not no_figures,
            overwrite=overwrite,
            quiet=quiet,
            resume=resume,
        )
    except RuntimeError as e:
        raise click.UsageError(str(e)) from e
    except (FileExistsError, FileNotFoundError, ValueError) as e:
        raise click.BadParameter(str(e), param_hint="'--out'") from None
    click.echo("method     seed  solved  rollouts  to-solve  wall [s]  params")
    for r in s["records"]:
        click.echo(
            f"{r['method']:10s} {r['seed']:4d}  {'yes' if r['solved'] else 'no':6s}  {r['rollouts']:8d}  "
            f"{r['rollouts_to_solve'] if r['rollouts_to_solve'] is not None else '-':>8}  "
            f"{r['wall_time_s']:8.2f}  {r['n_params']}"
        )
    if s["tshc_controller_verify_ok"] is False:
        raise SystemExit(1)


@reproduce.command("compare")
@click.option(
    "--out",
    "out",
    required=True,
    type=click.Path(file_okay=False, dir_okay=True, path_type=Path),
    help="Output directory (created if missing) for summary.json, curves.json, tasks_vs_time.png and the TSHC "
    "controller files the MPC is held against.",
)
@click.option("--seeds", default="0", show_default=True, help="Comma-separated seeds of the TSHC / CMA-ES searches.")
@click.option(
    "--parts",
    default="search,mpc,cartpole",
    show_default=True,
    help="Comma-separated comparisons: search (TSHC vs CMA-ES), mpc (CasADi MPC vs the C controller), cartpole "
    "(swing-up + LQR vs the Experiment 2 network).",
)
@click.option(
    "--restarts",
    type=click.IntRange(min=1),
    default=None,
    help="TSHC restarts on the grid (default: Experiment 3's 10); CMA-ES gets the same candidate budget.",
)
@click.option(
    "--iterations",
    type=click.IntRange(min=1),
    default=None,
    help="TSHC iterations per restart (default: Experiment 3's 20).",
)
@click.option("--no-figures", is_flag=True, help="Skip tasks_vs_time.png (no matplotlib needed).")
@click.option("--overwrite", is_flag=True, help="Replace an existing summary.json in --out.")
@click.option("--quiet", is_flag=True, help="Print only the final lines.")
def reproduce_compare(
    out: Path,
    seeds: str,
    parts: str,
    restarts: int | None,
    iterations: int | None,
    no_figures: bool,
    overwrite: bool,
    quiet: bool,
) -> None:
    """The baselines a user would pick instead: MPC, CMA-ES, swing-up + LQR, beside TSHC (needs the compare
    extra: pip install 'tshc[compare]')."""
    from tshc.experiments import compare

    missing = compare.missing_extra()
    if missing:
        raise click.UsageError(
            f"reproduce compare needs {', '.join(missing)} (the compare extra): {compare.INSTALL_HINT}"
        )
    need_matplotlib(not no_figures)
    set_quiet(quiet)
    part_list = _csv_choice(parts, ("search", "mpc", "cartpole"), "'--parts'")
    seed_list = _csv_ints(seeds, "'--seeds'")
    if (out / "summary.json").exists() and not overwrite:
        raise click.BadParameter(
            f"{out / 'summary.json'} already exists; pass --overwrite to replace it", param_hint="'--out'"
        )
    overrides = {k: v for k, v in (("n_restarts", restarts), ("n_iter", iterations)) if v is not None}
    s = compare.reproduce(
        out,
        seeds=seed_list,
        parts=part_list,
        quiet=quiet,
        overwrite=overwrite,
        figures=not no_figures,
        tshc_overrides=overrides,
    )
    for r in s.get("search", []):
        click.echo(
            f"{r['method']:7s} {r['objective']:6s} seed {r['seed']}: {r['float64']['tasks_solved']}/"
            f"{s['n_grid_tasks']} tasks (float64), {r['wall_time_s']:.1f} s, {r['evaluations']} candidates"
        )
    for name, pr in s.get("mpc", {}).get("problems", {}).items():
        m = pr["summary"]
        c = m["c"]
        click.echo(
            f"mpc {name}: {m['mpc_solved']}/{m['n_tasks']} solved (tshc {m['tshc_solved']}), per step median "
            f"{1e3 * (m['mpc_per_step_median_s'] or 0):.2f} ms, p99 {1e3 * (m['mpc_per_step_p99_s'] or 0):.2f} ms; "
            f"C controller median {1e9 * c.get('per_step_median_s', float('nan')):.0f} ns"
        )
    cp = s.get("cartpole")
    if cp:
        n = cp["n_perturb"]
        click.echo(
            f"cart-pole (both tasks, {n} perturbed models): swing-up+LQR {cp['lqr']['both']['perturbed']}/{n}, "
            f"TSHC {cp['tshc']['both']['perturbed']}/{n}"
        )
    click.echo(f"wrote {out}")


@reproduce.command("exp6-rl")
@click.option(
    "--out",
    "out",
    required=True,
    type=click.Path(file_okay=False, dir_okay=True, path_type=Path),
    help="Output directory (created if missing) for summary.json.",
)
@click.option(
    "--budget-s",
    "budget_s",
    type=click.FloatRange(min=0.0, min_open=True),
    default=1800.0,
    show_default=True,
    help="Wall-time budget of the SAC+HER training per scenario and seed, in seconds (TSHC's most per scenario: "
    "4 networks x 450 s).",
)
@click.option("--seeds", default="0,1,2", show_default=True, help="Comma-separated seeds.")
@click.option(
    "--scenario",
    "scenarios",
    type=click.Choice(["parallel", "bay"]),
    multiple=True,
    help="Scenario to run (repeatable; default: both).",
)
@click.option("--nx", type=click.IntRange(1, 50), default=5, show_default=True, help="Start positions along the aisle.")
@click.option("--ny", type=click.IntRange(1, 50), default=5, show_default=True, help="Start positions across it.")
@aisle_option
@click.option("--overwrite", is_flag=True, help="Replace an existing summary.json in --out.")
@click.option("--quiet", is_flag=True, help="Print only the final lines.")
def reproduce_exp6_rl(
    out: Path, budget_s: float, seeds: str, scenarios, nx: int, ny: int, aisle: float, overwrite: bool, quiet: bool
) -> None:
    """Experiment 6, RL side: SAC+HER on the parking goal env for --budget-s seconds per seed, then the exact
    parking test from every start pose (needs the baselines extra: pip install 'tshc[baselines]')."""
    from tshc.experiments import exp6_rl

    missing = exp6_rl.missing_extra()
    if missing:
        raise click.UsageError(
            f"reproduce exp6-rl needs {', '.join(missing)} (the baselines extra): {exp6_rl.INSTALL_HINT}"
        )
    set_quiet(quiet)
    seed_list = _csv_ints(seeds, "'--seeds'")
    try:
        s = exp6_rl.reproduce(
            out,
            seeds=seed_list,
            budget_s=budget_s,
            scenarios=tuple(scenarios) or exp6_rl.SCENARIOS,
            nx=nx,
            ny=ny,
            overwrite=overwrite,
            quiet=quiet,
            aisle=aisle,
        )
    except FileExistsError as e:
        raise click.BadParameter(str(e), param_hint="'--out'") from None
    for name, sc in s["scenarios"].items():
        for r in sc["runs"]:
            click.echo(
                f"exp6-rl {name} seed {r['seed']}: {r['succeeded']}/{r['tasks']} start poses succeeded, "
                f"{r['collisions']} collisions, {r['env_steps']} env steps, {r['wall_time_s']:.0f} s"
            )
    click.echo(f"wrote {out / 'summary.json'}")


@cli.command("train")
@plant_option
@click.argument("config", required=False, type=click.Path(exists=True, dir_okay=False, path_type=Path))
@click.option(
    "--out",
    "out",
    required=True,
    type=click.Path(file_okay=False, dir_okay=True, path_type=Path),
    help="Run directory (created if missing): controller.json, log.jsonl, summary.json, checkpoint.json.",
)
@click.option("--seed", type=click.IntRange(min=0), default=None, help="Random seed (default: [run] seed, else 0).")
@click.option(
    "--backend",
    type=click.Choice(["numba", "numpy", "ray"]),
    default=None,
    help="Rollout engine (default: [run] backend); ray: the numba kernel on Ray workers, same result.",
)
@click.option(
    "--precision",
    type=click.Choice(["float32", "float64"]),
    default=None,
    help="Search precision (default: [run] precision); controller.json is always re-simulated in float64.",
)
@click.option(
    "--address",
    default=None,
    metavar="ADDR",
    help="ray: join the cluster at ADDR (host:port printed by `ray start --head`, or auto); default: start a "
    "local one.",
)
@click.option(
    "--workers",
    type=click.IntRange(min=1),
    default=None,
    help="ray: worker processes (default: every CPU of the cluster; a local cluster gets this many CPUs).",
)
@click.option(
    "--chunk",
    type=click.IntRange(min=1),
    default=None,
    help="ray: candidates per Ray call (default: n / (2 workers), rounded up).",
)
@click.option("--resume", is_flag=True, help="Continue the interrupted run in --out from its checkpoint.json.")
@click.option("--overwrite", "force", is_flag=True, help="Replace an existing run in --out.")
@click.option(
    "--set",
    "overrides",
    multiple=True,
    metavar="KEY=VALUE",
    help="Override a config value, e.g. --set tshc.n=50 --set tasks.step_deg=45 (repeatable).",
)
@click.option(
    "--allow-import",
    "allow_import",
    multiple=True,
    metavar="MODULE:QUALNAME",
    help="[gym] configs: allow importing this success predicate (repeatable; docs/gym.md).",
)
@click.option("--quiet", is_flag=True, help="No progress display; print only the final summary line.")
def train_cmd(
    config: Path | None,
    out: Path,
    seed: int | None,
    backend: str | None,
    precision: str | None,
    address: str | None,
    workers: int | None,
    chunk: int | None,
    resume: bool,
    force: bool,
    overrides: tuple[str, ...],
    allow_import: tuple[str, ...],
    quiet: bool,
) -> None:
    """Train the controller CONFIG (TOML) describes; without CONFIG, Experiment 3 on a 10 deg grid (19 tasks)
    (with --resume: the config the run in --out was started with).

    Exit code 0: trained and controller.json verifies; 1: controller.json does not verify; 2: bad config or
    options (nothing trained); 130: interrupted (Ctrl-C; the anytime best is in controller.json, continue with
    --resume).
    """
    from tshc.files.config import ConfigError, load_config
    from tshc.search.train import TrainError, check_dir, progress_printer, spec_from_checkpoint, train

    try:
        check_dir(out, resume, force)
        if resume and config is None:  # the config the run was started with
            spec = spec_from_checkpoint(
                out, seed=seed, backend=backend, precision=precision, overrides=overrides, allow_import=allow_import
            )
        else:
            spec = load_config(
                config, seed=seed, backend=backend, precision=precision, overrides=overrides, allow_import=allow_import
            )
    except (ConfigError, TrainError) as e:
        raise click.UsageError(str(e)) from None
    ray_options: dict | None = None
    if spec.backend == "ray":
        ray_options = _connect_ray(address, workers, chunk, quiet)
        if spec.tshc.noise != "counter" and not quiet:
            click.echo("note: tshc.noise = 'pcg' ships every candidate; tshc.noise = 'counter' ships only the spec")
    else:
        for name, v in (("--address", address), ("--workers", workers), ("--chunk", chunk)):
            if v is not None:
                raise click.UsageError(f"{name}: applies to --backend ray only (the backend is {spec.backend})")
    set_quiet(quiet)
    show = progress_printer(quiet)
    if not quiet:
        cfg = spec.tshc
        click.echo(
            f"tshc train: {spec.source}, {spec.problem.model_name}, {spec.problem.n_tasks} tasks, network "
            f"{list(spec.problem.network.layers)}, {cfg.n_restarts} restarts x {cfg.n_iter} iterations x n {cfg.n}, "
            f"seed {spec.seed}, {spec.backend}/{spec.precision}{', resuming' if resume else ''}"
        )
    try:
        outcome = train(spec, out, resume=resume, force=force, progress=show, ray_options=ray_options)
    except (TrainError, ValueError) as e:
        raise click.UsageError(str(e)) from None
    if outcome.interrupted:
        if outcome.controller_written:
            click.echo("interrupted: anytime best written to controller.json; continue with --resume", err=True)
        elif (out / "checkpoint.json").exists():
            click.echo("interrupted: nothing to write yet; continue with --resume", err=True)
        else:
            click.echo(f"interrupted before the first iteration: nothing written to {out}", err=True)
        raise SystemExit(130)
    s = outcome.summary
    assert s is not None
    click.echo(_final_line(s, out, outcome.already_done))
    if not s["verify_ok"]:
        for f in s["verify_failures"]:
            click.echo(f"  verify: {f}", err=True)
        raise SystemExit(1)


def _final_line(s: dict, out: Path, already_done: bool) -> str:
    """The last line of ``tshc train``: tasks solved, the unsolved ones by index, search and compile time."""
    unsolved = s.get("unsolved_tasks") or []
    names = ", ".join(f"tasks[{k}]" for k in unsolved[:10]) + (
        f" ... ({len(unsolved)} in all)" if len(unsolved) > 10 else ""
    )
    compile_s = float(s.get("compile_s") or 0.0)
    took = f"in {s['wall_time_s']:.1f} s" + (
        f" (+ {compile_s:.1f} s compiling or loading kernels)" if compile_s >= 0.05 else ""
    )
    head = "already complete, nothing trained or written: " if already_done else ""
    return (
        f"{head}theta* solves {s['tasks_solved']}/{s['n_tasks']} tasks (float64)"
        + (f", unsolved {names}" if unsolved else "")
        + f"; {s['iterations']} iterations {took}, {s['rollout_steps_per_s'] or 0:.3g} rollout-steps/s; "
        f"verify {'ok' if s['verify_ok'] else 'FAILED'}; " + (f"run in {out}" if already_done else f"wrote {out}")
    )


def _connect_ray(address: str | None, workers: int | None, chunk: int | None, quiet: bool) -> dict:
    """Connect (or start) Ray for ``tshc train --backend ray``; the RayEvaluator options."""
    try:
        from tshc.engine.ray_backend import connect
    except ImportError as e:
        raise click.UsageError(f"--backend: ray needs the ray extra (pip install 'tshc[ray]'): {e}") from None
    try:
        info = connect(address=address, workers=workers)
    except ConnectionError as e:
        raise click.UsageError(
            f"--address: cannot connect to the Ray cluster at {address!r}: {e} (a cluster with token authentication, "
            "Ray's default, needs RAY_AUTH_MODE=token and its token in ~/.ray/auth_token or RAY_AUTH_TOKEN)"
        ) from None
    if not quiet:
        click.echo(f"ray: cluster {info['address']}, {info['cpus']} CPUs")
    return {"workers": workers, "chunk": chunk}


@cli.command("plot")
@plant_option
@click.argument("run_dir", metavar="DIR", type=click.Path(exists=True, file_okay=False, path_type=Path))
@click.option(
    "--out",
    "out",
    type=click.Path(file_okay=False, dir_okay=True, path_type=Path),
    default=None,
    help="Where to write the PNG figures (default: DIR).",
)
def plot_cmd(run_dir: Path, out: Path | None) -> None:
    """Figures of the run in DIR from its controller.json (float64 re-simulation) and log.jsonl.

    Bicycle: trajectories.png, longest_task.png; cart-pole: cartpole.png (angle, position, force against time);
    both: learning_curve.png. Exit code 2: DIR holds no valid controller.json, or matplotlib is missing.
    """
    from tshc.plots.run import plot_run

    need_matplotlib(hint="")
    try:
        files = plot_run(run_dir, out)
    except FileNotFoundError as e:
        raise click.BadParameter(str(e), param_hint="'DIR'") from None
    except ImportError as e:
        raise click.ClickException(str(e)) from None
    except ValueError as e:
        raise click.BadParameter(str(e), param_hint="'DIR'") from None
    for name, path in files.items():
        click.echo(f"wrote {path} ({name})")


@cli.command()
@click.option("--json", "as_json", is_flag=True, help="Print one JSON object instead of a report.")
@click.option(
    "--n",
    "candidates",
    type=click.IntRange(min=1),
    default=1000,
    show_default=True,
    help="Candidates (parameter vectors) evaluated by numba, as n of Algorithm 1.",
)
@click.option(
    "--tasks",
    type=click.IntRange(min=1),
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
    help="Timed calls per backend; the best counts.",
)
@click.option(
    "--numpy-n",
    "numpy_candidates",
    type=click.IntRange(min=1),
    default=20,
    show_default=True,
    help="Candidates evaluated by numpy (a subset; it is much slower).",
)
def bench(as_json: bool, candidates: int, tasks: int, t_max: int, repeat: int, numpy_candidates: int) -> None:
    """Rollout throughput (rollout-steps/s) of the numba and numpy backends."""
    from tshc.engine.bench import format_report, run_bench

    r = run_bench(candidates=candidates, tasks=tasks, t_max=t_max, repeat=repeat, numpy_candidates=numpy_candidates)
    click.echo(json.dumps(r) if as_json else format_report(r))


@cli.command("verify")
@plant_option
@click.argument("controller", type=click.Path(exists=True, dir_okay=False, path_type=Path))
@click.option(
    "--backend",
    type=click.Choice(["auto", "numba", "numpy", "python"]),
    default="auto",
    show_default=True,
    help="Engine for the float64 re-simulation (python: the plain libm reference, slow). auto: numba when its "
    "kernel is compiled on this machine or the file is large, else numpy (no compilation).",
)
@click.option(
    "--allow-import",
    "allow_import",
    multiple=True,
    metavar="MODULE:QUALNAME",
    help="Gym controller files: allow importing this recorded success predicate (repeatable; docs/gym.md).",
)
@click.option(
    "--plant-model",
    "plant_model",
    type=click.Choice(["single_track"]),
    default=None,
    help="Instead of checking the claims, run a kinematic_bicycle controller unchanged on this plant (model "
    "mismatch) and report each task; exit 0.",
)
@click.option(
    "--vehicle",
    type=click.Choice(["1", "2", "3"]),
    default="2",
    show_default=True,
    help="With --plant-model single_track: the CommonRoad vehicle (the file's time step and windows are kept).",
)
@click.option(
    "--robust",
    "robust",
    type=click.Path(exists=True, dir_okay=False, path_type=Path),
    default=None,
    help="Also re-simulate every task on perturbed plant instances drawn from this TOML spec (docs/usage.md, "
    "Robustness) and write a separate robustness report.",
)
@click.option(
    "--report",
    "report",
    type=click.Path(dir_okay=False, path_type=Path),
    default=None,
    help="Robustness report (JSON; a PNG figure beside it). Default: CONTROLLER's name + .robustness.json.",
)
@click.option("--no-figure", is_flag=True, help="Robustness report without the figure (no matplotlib needed).")
def verify_cmd(
    controller: Path,
    backend: str,
    allow_import: tuple[str, ...],
    plant_model: str | None = None,
    vehicle: str = "2",
    robust: Path | None = None,
    report: Path | None = None,
    no_figure: bool = False,
) -> None:
    """Re-simulate every task of CONTROLLER in float64 and check each claim (docs/format.md).

    With --robust, then re-simulate every task on the spec's perturbed instances and write the success rates
    (95% Wilson intervals) and worst final errors to a separate report; the certificate is not touched.

    Exit code 0: every claim holds; 1: some claim does not (listed); 2: not a valid controller file or spec.
    """
    import json

    if plant_model is not None:
        _run_on_other_model(controller, plant_model, int(vehicle), backend)
        return
    need_matplotlib(robust is not None and not no_figure, ", or pass --no-figure")

    from tshc.files.controller_file import read_controller, verify
    from tshc.online.partitions import is_partition
    from tshc.search.partition import verify_partition

    try:
        raw = json.loads(controller.read_text(encoding="utf-8"))
    except (ValueError, UnicodeDecodeError) as e:
        raise click.BadParameter(f"document: not valid JSON ({e})", param_hint="'CONTROLLER'") from None
    if (
        robust is not None
        and isinstance(raw, dict)
        and (raw.get("format") == "tshc-gym-controller/1" or is_partition(raw))
    ):
        raise click.BadParameter("robustness reports cover tshc-controller files only", param_hint="'--robust'")
    if isinstance(raw, dict) and raw.get("format") == "tshc-gym-controller/1":  # a Gymnasium plant (docs/gym.md)
        _verify_gym(controller, raw, allow_import)
        return
    if is_partition(raw):  # every member re-simulated
        try:
            failures = verify_partition(raw, backend="numba" if backend == "auto" else backend)
        except ValueError as e:
            raise click.BadParameter(str(e), param_hint="'CONTROLLER'") from None
        n = sum(len(m["tasks"]) for m in raw["members"])
        _exit_on_failures(controller, failures, f"{len(raw['members'])} members")
        click.echo(
            f"{controller}: ok, {len(raw['members'])} members, {n} tasks re-simulated in float64, "
            f"{len(raw.get('tasks_solved', []))} tasks solved as claimed"
        )
        return
    try:
        doc = read_controller(controller)
    except ValueError as e:
        raise click.BadParameter(str(e), param_hint="'CONTROLLER'") from None
    backend = _verify_backend(doc, backend)
    failures = verify(doc, backend=backend)  # a plant not loaded or changed: "invalid controller file", exit 2
    if failures and failures[0].startswith("invalid controller file"):
        raise click.BadParameter(failures[0], param_hint="'CONTROLLER'")
    from tshc.files.controller_file import integrity_issues

    failures = integrity_issues(doc) + failures  # an edit that leaves the behaviour as it was, too
    n = len(doc.get("tasks") or [])
    n_solved = sum(1 for t in doc["tasks"] if (t.get("result") or {}).get("solved"))
    _exit_on_failures(controller, failures, f"{n} tasks")
    click.echo(f"{controller}: ok, {n} tasks re-simulated in float64, {n_solved} solved as claimed")
    if robust is not None:
        _robust_report(controller, doc, robust, report, backend, not no_figure)


def _robust_report(
    controller: Path, doc: dict, spec_path: Path, report: Path | None, backend: str, figure: bool
) -> None:
    """``tshc verify --robust``: the robustness report of a verified controller file (tshc.robust)."""
    from tshc.files.controller_file import problem_from_dict
    from tshc.robust import format_summary, load_spec, robustness_of_file, write_report

    try:
        spec = load_spec(spec_path, problem_from_dict(doc)[0].plant)
    except ValueError as e:
        raise click.BadParameter(str(e), param_hint="'--robust'") from None
    if backend == "numpy":
        raise click.BadParameter("perturbed instances run on numba or python", param_hint="'--backend'")
    if report is None:
        report = controller.with_name(controller.stem + ".robustness.json")
    rep = robustness_of_file(doc, spec, backend=backend, source=str(controller))
    paths = write_report(rep, report, figure=figure)
    click.echo(format_summary(rep["robustness"]))
    click.echo("wrote " + ", ".join(paths.values()))


def _run_on_other_model(controller: Path, plant_model: str, vehicle: int, backend: str) -> None:
    """``tshc verify --plant-model single_track``: the file's theta on the dynamic model, task by task."""
    from tshc.files.controller_file import evaluate_float64, problem_from_dict, read_controller
    from tshc.plants import single_track as st

    try:
        doc = read_controller(controller)
        problem, theta = problem_from_dict(doc)
        keep = ("ts", "v_min", "v_max", "dv_min", "dv_max", "delta_min", "delta_max", "ddelta_min", "ddelta_max")
        params = (
            st.vehicle(vehicle, **{k: getattr(problem.model, k) for k in keep})
            if hasattr(problem.model, "wheelbase")
            else None
        )
        other = st.on_single_track(problem, params)
    except ValueError as e:
        raise click.BadParameter(str(e), param_hint="'CONTROLLER'") from None
    engine = "numba" if backend in ("numpy", "auto") else backend  # single_track has no numpy twin
    res = evaluate_float64(other, theta[None], engine)
    mine = evaluate_float64(problem, theta[None], engine)
    for k in range(other.n_tasks):
        click.echo(
            f"task {k}: {problem.model_name} solved={bool(mine.solved[0, k])} steps={int(mine.steps[0, k])}; "
            f"{plant_model} (vehicle {vehicle}) solved={bool(res.solved[0, k])} steps={int(res.steps[0, k])}"
        )
    click.echo(
        f"{controller}: {int(res.solved.sum())}/{other.n_tasks} tasks solved on {plant_model} (vehicle {vehicle}), "
        f"{int(mine.solved.sum())} on {problem.model_name}"
    )


def _verify_backend(doc: dict, backend: str) -> str:
    """Resolve ``--backend auto`` and say on stderr what the re-simulation costs (numba may compile first)."""
    from tshc.files.controller_file import auto_backend, problem_from_dict

    try:
        problem, _ = problem_from_dict(doc)
    except ValueError:
        return "numba" if backend == "auto" else backend  # verify names what is wrong
    why = ""
    if backend == "auto":
        backend, why = auto_backend(problem)
        why = f" (auto: {why})"
    elif backend == "numba":
        from tshc.engine.numba_cpu import kernel_is_compiled

        if not kernel_is_compiled(problem):
            why = " (compiling its kernel first, once per machine: tens of seconds)"
    steps = sum(t.t_max for t in problem.tasks)
    click.echo(f"verify: {problem.n_tasks} tasks, up to {steps} steps, float64 on {backend}{why}", err=True)
    return backend


def _exit_on_failures(controller: Path, failures: list[str], what: str) -> None:
    """List the claims that do not hold on stderr and exit 1; nothing when every claim holds."""
    if failures:
        for f in failures:
            click.echo(f"FAIL {f}", err=True)
        click.echo(f"{controller}: {len(failures)} claim(s) do not hold ({what})")
        raise SystemExit(1)


def _verify_gym(controller: Path, doc: dict, allow_import: tuple[str, ...]) -> None:
    """``tshc verify`` of a gym controller file: re-simulate every task through the env."""
    from tshc.gym import GymnasiumMissingError, verify_gym_dict

    try:
        failures = verify_gym_dict(doc, allow_import=allow_import)
    except GymnasiumMissingError as e:
        raise click.ClickException(str(e)) from None
    except ValueError as e:
        raise click.BadParameter(str(e), param_hint="'CONTROLLER'") from None
    n = len(doc["tasks"])
    n_solved = sum(1 for t in doc["tasks"] if (t.get("result") or {}).get("solved") is True)
    _exit_on_failures(controller, failures, f"{n} tasks")
    click.echo(f"{controller}: ok, {n} tasks re-simulated through {doc['env']['id']}, {n_solved} solved as claimed")


@cli.command("export")
@plant_option
@click.argument("controller", type=click.Path(exists=True, dir_okay=False, path_type=Path))
@click.option("--format", "fmt", type=click.Choice(["c"]), default="c", show_default=True, help="Output language.")
@click.option(
    "--out",
    "out",
    required=True,
    type=click.Path(dir_okay=False, path_type=Path),
    help="Header file to write, e.g. controller.h.",
)
@click.option("--prefix", default="tshc", show_default=True, help="Prefix of the generated C names.")
@click.option("--overwrite", "force", is_flag=True, help="Replace an existing, different --out file.")
@no_check_hash_option
def export_cmd(controller: Path, fmt: str, out: Path, prefix: str, force: bool, no_check_hash: bool) -> None:
    """Export CONTROLLER as a dependency-free C99 header (tshc_act, tshc_step, tshc_plan).

    Exit code 2: CONTROLLER is not a valid controller file or does not match its recorded hashes."""
    from tshc.export.c import main_export

    try:
        path = main_export(controller, out, fmt=fmt, force=force, name_prefix=prefix, check_hash=not no_check_hash)
    except FileExistsError as e:
        raise click.BadParameter(str(e), param_hint="'--out'") from None
    except ValueError as e:
        raise click.BadParameter(str(e), param_hint="'CONTROLLER'") from None
    click.echo(f"wrote {path}")


def _floats(value: str, name: str, n: tuple[int, ...], fields: str = "") -> list[float]:
    """Comma-separated finite numbers, as many as one of ``n``; ``fields`` names them in the message."""
    import math

    try:
        items = [float(v) for v in value.split(",")]
    except ValueError:
        items = []
    if len(items) not in n or not all(math.isfinite(v) for v in items):
        want = " or ".join(str(k) for k in n)
        raise click.BadParameter(
            f"{value!r} must be {want} comma-separated finite numbers{f' {fields}' if fields else ''}",
            param_hint=name,
        )
    return items


#: the fields of a pose on the command line
POSE_FIELDS = "X_M,Y_M,PSI_DEG[,V_KMH]"


@cli.command("drive")
@plant_option
@click.argument("controller", type=click.Path(exists=True, dir_okay=False, path_type=Path))
@click.option(
    "--setpoint",
    default=None,
    metavar="X,Y,PSI_DEG[,V_KMH]",
    help="The setpoint in the tasks' frame (the default start pose is the origin, heading 0, standing): metres, "
    "degrees, km/h (default 0).",
)
@click.option(
    "--start",
    default=None,
    metavar="X,Y,PSI_DEG[,V_KMH]",
    help="Drive from this start pose (on the training grid or off it): metres, degrees, km/h (default 0). Without "
    "--setpoint the goal is the one the tasks share (a parking controller); a start-pose partition dispatches on it.",
)
@click.option(
    "--obstacles",
    "obstacles_path",
    type=click.Path(exists=True, dir_okay=False, path_type=Path),
    default=None,
    help="Obstacles of this JSON file (a list of {'polygon': ring} / {'parts': [ring, ...]}, docs/format.md) "
    "instead of the tasks' own; an empty list drives without any.",
)
@click.option(
    "--route",
    "route_path",
    type=click.Path(exists=True, dir_okay=False, path_type=Path),
    default=None,
    help="Instead of one setpoint: drive the [[setpoint]] sequence of this TOML route, re-planning at each one "
    "(docs/usage.md, Routes).",
)
@click.option(
    "--out",
    "out",
    type=click.Path(file_okay=False, path_type=Path),
    default=None,
    help="With --route: write route.json and route.png (needs matplotlib) into this directory.",
)
@click.option(
    "--no-strict",
    "no_strict",
    is_flag=True,
    help="Drive a setpoint that no reached goal certifies (farther than the tolerances from every one) instead of "
    "refusing it (exit 2); the result is still reported against the setpoint.",
)
@click.option(
    "--weights",
    default=None,
    metavar="W_D,W_PSI,W_V",
    help="Weights of the goal-tuple choice per m, per rad and per m/s (default: 1 / each task's tolerance).",
)
@no_check_hash_option
@click.option("--json", "as_json", is_flag=True, help="Print the plan and the result as one JSON object.")
def drive_cmd(
    controller: Path,
    setpoint: str | None,
    start: str | None,
    obstacles_path: Path | None,
    route_path: Path | None,
    out: Path | None,
    no_strict: bool,
    weights: str | None,
    no_check_hash: bool,
    as_json: bool,
):
    """Drive CONTROLLER (kinematic bicycle) to a setpoint, or from a start pose, in simulation and report.

    The setpoint is served by the goal tuple of one trained task (mirrored for headings over 180 deg); the report
    names that task, how far its certified reached goal is from the setpoint, and the final error. With --start
    alone the car drives from that pose to the goal the tasks share (a parking controller, or a partition by start
    pose): the report names the nearest training start pose, whether the car parked (the tolerances held t_goal
    steps), crashed into an obstacle, and the minimum clearance. Tasks with obstacles are driven with the
    collision test. Exit code 0: the car ends within the tolerances of the setpoint (parked, with --start alone);
    1: it does not; 2: bad input, an edited file, or (without --no-strict) a setpoint outside the certified set.
    """
    import math

    from tshc.files.controller_file import IntegrityError
    from tshc.online import Controller, SetpointError

    if route_path is not None and (setpoint is not None or start is not None or obstacles_path is not None):
        raise click.UsageError(
            "give either --setpoint or --route (--route drives its own setpoints: leave out --setpoint, --start and "
            "--obstacles)"
        )
    if setpoint is None and route_path is None and start is None:
        raise click.UsageError("give either --setpoint or --route (or --start alone: drive from a start pose)")
    if route_path is not None:
        _drive_route(controller, route_path, out, no_check_hash, as_json)
        return
    z0 = None
    if start is not None:
        z = _floats(start, "'--start'", (3, 4), POSE_FIELDS)
        z0 = [z[0], z[1], math.radians(z[2]), (z[3] if len(z) == 4 else 0.0) / 3.6]
    obstacles = _read_obstacles(obstacles_path) if obstacles_path is not None else None
    w = _floats(weights, "'--weights'", (3,)) if weights is not None else None
    try:
        ctl = Controller.load(controller, check_hash=not no_check_hash)
    except IntegrityError as e:
        raise click.BadParameter(str(e), param_hint="'CONTROLLER'") from None
    except ValueError as e:
        raise click.BadParameter(str(e), param_hint="'CONTROLLER'") from None
    if setpoint is None:
        assert z0 is not None
        _drive_from(ctl, z0, obstacles, as_json)
        return
    sp = _floats(setpoint, "'--setpoint'", (3, 4), POSE_FIELDS)
    sp = [sp[0], sp[1], math.radians(sp[2]), (sp[3] if len(sp) == 4 else 0.0) / 3.6]
    z_start = z0 if z0 is not None else [0.0, 0.0, 0.0, 0.0]
    if not isinstance(ctl, Controller):
        if ctl.rule != "nearest_start" or z0 is None:
            raise click.BadParameter(
                "a partitioned file: tshc drive takes a partition by start pose with --start; drive the others "
                "from Python (PartitionedController.drive)",
                param_hint="'CONTROLLER'",
            )
        try:
            d = ctl.drive(sp, start=z_start, obstacles=obstacles)
        except ValueError as e:
            raise click.BadParameter(str(e), param_hint="'CONTROLLER'") from None
        _report_setpoint_drive(ctl.members[d["member"]], d, sp, as_json)
        return
    try:
        d = ctl.drive(sp, start=z_start, weights=w, strict=not no_strict, obstacles=obstacles)
    except SetpointError as e:
        raise click.BadParameter(
            str(e).replace("pass strict=False, CLI --no-strict,", "pass --no-strict"), param_hint="'--setpoint'"
        ) from None
    except ValueError as e:
        raise click.BadParameter(str(e), param_hint="'CONTROLLER'") from None
    _report_setpoint_drive(ctl, d, sp, as_json)


#: what ``tshc drive --json`` reports of a run besides the plan
DRIVE_KEYS = ("steps", "path_length", "final_state", "crashed", "collision", "min_clearance")


def _read_obstacles(path: Path) -> tuple:
    """``--obstacles FILE``: a JSON list of obstacles (or ``{"obstacles": [...]}``)."""
    from tshc.online import obstacles_from

    try:
        raw = json.loads(path.read_text(encoding="utf-8"))
        return obstacles_from(raw, "obstacles")
    except (OSError, json.JSONDecodeError, ValueError) as e:
        raise click.BadParameter(f"{path}: {e}", param_hint="'--obstacles'") from None


def _fmt_crash(d: dict) -> str:
    """How a run ended, obstacles-wise: the crash and the minimum clearance."""
    out = ""
    if d["crashed"]:
        what = "touched an obstacle" if d["collision"] else "left the workspace or a non-finite state"
        out = f"; CRASHED at step {d['steps']} ({what})"
    if d["min_clearance"] is not None:
        out += f"; min clearance {d['min_clearance']:.3f} m"
    return out


def _drive_from(ctl, z0: list[float], obstacles, as_json: bool) -> None:
    """``tshc drive CONTROLLER --start X,Y,PSI_DEG[,V_KMH]``: from a start pose to the shared goal."""
    import math

    try:
        d = ctl.drive_from(z0, obstacles=obstacles)
    except ValueError as e:
        raise click.BadParameter(str(e), param_hint="'--start'") from None
    member = d.get("member")
    keep = ("parked", "task", "start_distance", "start", "goal", *DRIVE_KEYS)
    if as_json:
        click.echo(json.dumps({**({"member": member} if member is not None else {}), **{k: d[k] for k in keep}}))
    else:
        ts = ctl.ts
        owner = f"members[{member}].tasks[{d['task']}]" if member is not None else f"tasks[{d['task']}]"
        sd = d["start_distance"]
        where = "on it" if sd == 0.0 else f"{sd:.3f} m from it"
        g = d["goal"]
        click.echo(
            f"start [{z0[0]:g} m, {z0[1]:g} m, {math.degrees(z0[2]):g} deg, {z0[3] * 3.6:g} km/h]: nearest "
            f"training start pose {owner} ({where}); goal [{g[0]:.3f} m, {g[1]:.3f} m, {math.degrees(g[2]):.2f} deg]"
        )
        click.echo(
            f"drove {d['steps']} steps ({d['steps'] * ts:.2f} s, path {-d['path_length']:.2f} m): "
            f"{'parked' if d['parked'] else 'NOT parked'}{_fmt_crash(d)}"
        )
    if not d["parked"]:
        raise SystemExit(1)


def _report_setpoint_drive(ctl, d: dict, sp: list[float], as_json: bool) -> None:
    """The report of ``tshc drive --setpoint`` (one controller, or the member that drove)."""
    import math

    p = d["plan"]
    if as_json:
        keep = ("solved", "goal_reached", "parked", "error", "task", "mirror", "certified", *DRIVE_KEYS)
        extra = {"member": d["member"]} if "member" in d else {}
        click.echo(json.dumps({"plan": p, **extra, **{k: d[k] for k in keep}}))
    else:
        t = p["tolerance"]

        def fmt(e: dict) -> str:
            return f"{e['distance']:.3f} m, {math.degrees(e['heading']):.2f} deg, {e['speed'] * 3.6:.2f} km/h"

        goal = p["goal"]
        click.echo(
            f"setpoint [{sp[0]:g} m, {sp[1]:g} m, {math.degrees(sp[2]):g} deg, {sp[3] * 3.6:g} km/h]: served by "
            f"tasks[{p['task']}] (goal heading {math.degrees(goal[2]):.2f} deg{', mirrored' if p['mirror'] else ''}), "
            f"whose reached goal is {fmt(p['error'])} from the setpoint "
            f"({'certified' if p['certified'] else 'NOT certified'}: tolerances {fmt(t)})"
        )
        click.echo(
            f"drove {d['steps']} steps ({d['steps'] * ctl.ts:.2f} s, path {-d['path_length']:.2f} m), "
            f"{'done at the served goal' if d['goal_reached'] else 'the served goal not reached'}; final error "
            f"{fmt(d['error'])}: {'within' if d['solved'] else 'NOT within'} the tolerances of the setpoint"
            f"{_fmt_crash(d)}"
        )
    if not d["solved"]:
        raise SystemExit(1)


def _drive_route(controller: Path, route_path: Path, out: Path | None, no_check_hash: bool, as_json: bool) -> None:
    """``tshc drive CONTROLLER --route ROUTE.toml``: one line per leg and the totals (tshc.online.route)."""
    import math

    from tshc.files.controller_file import IntegrityError
    from tshc.files.runfiles import write_json
    from tshc.online import Controller, SetpointError
    from tshc.online.route import load_route, route_figure, run_route, summary

    if out is not None:
        need_matplotlib(hint="")
    try:
        ctl = Controller.load(controller, check_hash=not no_check_hash)
    except (IntegrityError, ValueError) as e:
        raise click.BadParameter(str(e), param_hint="'CONTROLLER'") from None
    if not isinstance(ctl, Controller):
        raise click.BadParameter("a partitioned file: routes take one controller file", param_hint="'CONTROLLER'")
    try:
        route = load_route(route_path, ctl)
        res = run_route(ctl, route)
    except SetpointError as e:
        raise click.BadParameter(str(e), param_hint="'--route'") from None
    except ValueError as e:
        raise click.BadParameter(str(e), param_hint="'--route'") from None
    doc = summary(res)
    if out is not None:
        out.mkdir(parents=True, exist_ok=True)
        write_json(out / "route.json", doc)
        route_figure(res).savefig(out / "route.png", dpi=120)
    if as_json:
        click.echo(json.dumps(doc, default=float))
    else:
        for leg in res["legs"]:
            err = leg["error"]
            click.echo(
                f"leg {leg['leg']}: tasks[{leg['task']}]{' mirrored' if leg['mirror'] else ''}"
                f"{'' if leg['certified'] else ' (NOT certified)'}, {leg['ended_by']} after {leg['time_s']:.2f} s, "
                f"path {leg['path_length']:.2f} m; error {err['distance']:.3f} m, "
                f"{math.degrees(err['heading']):.2f} deg, {err['speed'] * 3.6:.2f} km/h: "
                f"{'solved' if leg['solved'] else 'NOT solved'}"
            )
        click.echo(
            f"route: {res['legs_solved']}/{res['n_legs']} legs solved in {res['time_s']:.2f} s, path "
            f"{res['path_length']:.2f} m{'' if out is None else f'; wrote {out}'}"
        )
    if res["legs_solved"] < res["n_legs"]:
        raise SystemExit(1)


def setup_logging() -> None:
    """Messages of the ``tshc`` logger (kernel compilation) to stderr, once."""
    import logging

    log = logging.getLogger("tshc")
    if not any(getattr(h, "_tshc_cli", False) for h in log.handlers):
        h = logging.StreamHandler()
        h.setFormatter(logging.Formatter("tshc: %(message)s"))
        h._tshc_cli = True  # type: ignore[attr-defined]
        log.addHandler(h)
        log.setLevel(logging.INFO)


def set_quiet(quiet: bool) -> None:
    """``--quiet``: only warnings from the ``tshc`` logger (no compile notes, no progress lines)."""
    import logging

    logging.getLogger("tshc").setLevel(logging.WARNING if quiet else logging.INFO)


def main(argv: Sequence[str] | None = None) -> None:
    """Console entry point (``tshc``)."""
    setup_logging()
    cli.main(args=list(argv) if argv is not None else None, prog_name="tshc")


if __name__ == "__main__":  # pragma: no cover
    main()
