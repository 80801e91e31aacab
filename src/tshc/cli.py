"""Command line: ``tshc train``, ``tshc plot``, ``tshc reproduce exp2|exp3|exp4``, ``tshc verify``, ``tshc export``,
``tshc bench`` (or ``python -m tshc``).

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
    from tshc.plant import PlantError, load_plant_ref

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


def need_matplotlib(figures: bool = True, hint: str = ", or pass --no-figures") -> None:
    """Refuse (exit 2) before any work when figures are asked for and matplotlib is not installed."""
    if not figures:
        return
    try:
        import matplotlib  # noqa: F401
    except ImportError:
        raise click.UsageError(f"figures need matplotlib: pip install 'tshc[plot]'{hint}") from None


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
            p = "-" if r["best_path"] is None else f"{r['best_path']:.2f} m"
            click.echo(f"  restart {r['restart']}: solved={r['solved']} P*={p}")
    click.echo(
        f"theta*: solved={tr['solved']} steps={tr['steps']} path={tr['path_length']:.2f} m; "
        f"verify {'ok' if summary['verify_ok'] else 'FAILED'}; wrote {out}"
    )
    if not summary["verify_ok"]:
        for f in summary["verify_failures"]:
            click.echo(f"  verify: {f}", err=True)
    if solved == 0 or not summary["verify_ok"]:
        raise SystemExit(1)


@reproduce.command("exp6")
@click.option("--out", "out", required=True, type=click.Path(file_okay=False, path_type=Path), help="Output directory.")
@click.option("--seed", type=click.IntRange(min=0), default=0, show_default=True, help="Random seed.")
@click.option(
    "--budget-s",
    type=click.FloatRange(min=1.0),
    default=300.0,
    show_default=True,
    help="Wall-time budget of the search per scenario (s).",
)
@click.option("--n", type=click.IntRange(min=2), default=40, show_default=True, help="Candidates per iteration.")
@click.option(
    "--scenario",
    "scenarios",
    type=click.Choice(["parallel", "bay"]),
    multiple=True,
    help="Scenario(s) to run (default: both).",
)
@click.option("--nx", type=click.IntRange(1, 50), default=5, show_default=True, help="Start positions along the aisle.")
@click.option("--ny", type=click.IntRange(1, 50), default=5, show_default=True, help="Start positions across it.")
@click.option("--no-figures", is_flag=True, help="Skip the PNG figures (no matplotlib needed).")
@click.option("--overwrite", is_flag=True, help="Replace an existing run in --out.")
@click.option("--quiet", is_flag=True, help="Print only the final summary lines.")
def reproduce_exp6(
    out: Path,
    seed: int,
    budget_s: float,
    n: int,
    scenarios,
    nx: int,
    ny: int,
    no_figures: bool,
    overwrite: bool,
    quiet: bool,
) -> None:
    """Experiment 6 (ours): one network per parking scenario, certified per start pose (docs/experiments.md)."""
    from tshc.experiments import exp6

    try:
        import rsplan  # noqa: F401
    except ImportError:
        raise click.UsageError("exp6 needs rsplan for the Reeds-Shepp lengths: pip install 'tshc[parking]'") from None
    try:
        summary = exp6.reproduce(
            out,
            seed=seed,
            budget_s=budget_s,
            n=n,
            scenarios=tuple(scenarios) or tuple(exp6.SCENARIOS),
            nx=nx,
            ny=ny,
            figures=not no_figures,
            overwrite=overwrite,
            quiet=quiet,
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
    "--n-iter",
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
@click.option("--quiet", is_flag=True, help="Print only the final table.")
def reproduce_exp1(
    out: Path, seeds: str, methods: str, budget: int, no_figures: bool, overwrite: bool, quiet: bool
) -> None:
    """Experiment 1: TSHC against PPO, DDPG, SAC+HER and OpenAI-ES on one sparse task (paper Sect. IV-A)."""
    from tshc.experiments import exp1

    need_matplotlib(not no_figures)
    set_quiet(quiet)
    method_list = _csv_choice(methods, exp1.METHODS, "'--methods'")
    seed_list = _csv_ints(seeds, "'--seeds'")
    if (out / "summary.json").exists() and not overwrite:
        raise click.BadParameter(
            f"{out / 'summary.json'} already exists; pass --overwrite to replace it", param_hint="'--out'"
        )
    try:
        s = exp1.reproduce(
            out,
            seeds=seed_list,
            methods=method_list,
            budget=budget,
            figures=not no_figures,
            overwrite=overwrite,
            quiet=quiet,
        )
    except RuntimeError as e:
        raise click.UsageError(str(e)) from e
    click.echo("method     seed  solved  rollouts  to-solve  wall [s]  params")
    for r in s["records"]:
        click.echo(
            f"{r['method']:10s} {r['seed']:4d}  {'yes' if r['solved'] else 'no':6s}  {r['rollouts']:8d}  "
            f"{r['rollouts_to_solve'] if r['rollouts_to_solve'] is not None else '-':>8}  "
            f"{r['wall_time_s']:8.2f}  {r['n_params']}"
        )
    if s["tshc_controller_verify_ok"] is False:
        raise SystemExit(1)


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
@click.option("--force", is_flag=True, help="Replace an existing run in --out.")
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
    from tshc.config import ConfigError, load_config
    from tshc.train import TrainError, check_dir, progress_printer, spec_from_checkpoint, train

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
        what = "anytime best written to controller.json" if outcome.controller_written else "nothing to write yet"
        click.echo(f"interrupted: {what}; continue with --resume", err=True)
        raise SystemExit(130)
    s = outcome.summary
    assert s is not None
    click.echo(
        f"{'already complete: ' if outcome.already_done else ''}theta* solves {s['tasks_solved']}/{s['n_tasks']} "
        f"tasks (float64) after {s['iterations']} iterations in {s['wall_time_s']:.1f} s "
        f"({s['rollout_steps_per_s'] or 0:.3g} rollout-steps/s); verify {'ok' if s['verify_ok'] else 'FAILED'}; "
        f"wrote {out}"
    )
    if not s["verify_ok"]:
        for f in s["verify_failures"]:
            click.echo(f"  verify: {f}", err=True)
        raise SystemExit(1)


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
    from tshc.plot_run import plot_run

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
    "--candidates",
    type=click.IntRange(min=1),
    default=1000,
    show_default=True,
    help="Candidates (parameter vectors) evaluated by numba.",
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
    "--numpy-candidates",
    type=click.IntRange(min=1),
    default=20,
    show_default=True,
    help="Candidates evaluated by numpy (a subset; it is much slower).",
)
def bench(as_json: bool, candidates: int, tasks: int, t_max: int, repeat: int, numpy_candidates: int) -> None:
    """Rollout throughput (rollout-steps/s) of the numba and numpy backends."""
    from tshc.bench import format_report, run_bench

    r = run_bench(candidates=candidates, tasks=tasks, t_max=t_max, repeat=repeat, numpy_candidates=numpy_candidates)
    click.echo(json.dumps(r) if as_json else format_report(r))


@cli.command("verify")
@plant_option
@click.argument("controller", type=click.Path(exists=True, dir_okay=False, path_type=Path))
@click.option(
    "--backend",
    type=click.Choice(["numba", "numpy", "python"]),
    default="numba",
    show_default=True,
    help="Engine for the float64 re-simulation (python: the plain libm reference, slow).",
)
@click.option(
    "--allow-import",
    "allow_import",
    multiple=True,
    metavar="MODULE:QUALNAME",
    help="Gym controller files: allow importing this recorded success predicate (repeatable; docs/gym.md).",
)
def verify_cmd(controller: Path, backend: str, allow_import: tuple[str, ...]) -> None:
    """Re-simulate every task of CONTROLLER in float64 and check each claim (docs/format.md).

    Exit code 0: every claim holds; 1: some claim does not (listed); 2: not a valid controller file.
    """
    import json

    from tshc.controller_file import read_controller, verify
    from tshc.partition import is_partition, verify_partition

    try:
        raw = json.loads(controller.read_text(encoding="utf-8"))
    except (ValueError, UnicodeDecodeError) as e:
        raise click.BadParameter(f"document: not valid JSON ({e})", param_hint="'CONTROLLER'") from None
    if isinstance(raw, dict) and raw.get("format") == "tshc-gym-controller/1":  # a Gymnasium plant (docs/gym.md)
        _verify_gym(controller, raw, allow_import)
        return
    if is_partition(raw):  # every member re-simulated
        try:
            failures = verify_partition(raw, backend=backend)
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
    failures = verify(doc, backend=backend)  # a plant not loaded or changed: "invalid controller file", exit 2
    if failures and failures[0].startswith("invalid controller file"):
        raise click.BadParameter(failures[0], param_hint="'CONTROLLER'")
    n = len(doc.get("tasks") or [])
    n_solved = sum(1 for t in doc["tasks"] if (t.get("result") or {}).get("solved"))
    _exit_on_failures(controller, failures, f"{n} tasks")
    click.echo(f"{controller}: ok, {n} tasks re-simulated in float64, {n_solved} solved as claimed")


def _exit_on_failures(controller: Path, failures: list[str], what: str) -> None:
    """List the claims that do not hold on stderr and exit 1; nothing when every claim holds."""
    if failures:
        for f in failures:
            click.echo(f"FAIL {f}", err=True)
        click.echo(f"{controller}: {len(failures)} claim(s) do not hold ({what})")
        raise SystemExit(1)


def _verify_gym(controller: Path, doc: dict, allow_import: tuple[str, ...]) -> None:
    """``tshc verify`` of a gym controller file: re-simulate every task through the env."""
    from tshc.gym_plant import GymnasiumMissingError, verify_gym_dict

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
@click.option("--force", is_flag=True, help="Replace an existing, different --out file.")
def export_cmd(controller: Path, fmt: str, out: Path, prefix: str, force: bool) -> None:
    """Export CONTROLLER as a dependency-free C99 header (tshc_act, tshc_step, tshc_plan)."""
    from tshc.export_c import main_export

    try:
        path = main_export(controller, out, fmt=fmt, force=force, name_prefix=prefix)
    except FileExistsError as e:
        raise click.BadParameter(str(e), param_hint="'--out'") from None
    except ValueError as e:
        raise click.BadParameter(str(e), param_hint="'CONTROLLER'") from None
    click.echo(f"wrote {path}")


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
