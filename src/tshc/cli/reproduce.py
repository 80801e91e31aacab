"""``tshc reproduce exp1|...|exp6|compare|exp6-rl``: the paper's experiments and ours (tshc.experiments)."""

from __future__ import annotations

from pathlib import Path

import click

from tshc.cli.options import (
    DeclaredCommand,
    DeclaredOption,
    FiniteFloatRange,
    aisle_option,
    budget_rollouts_option,
    budget_s_option,
    csv_choice,
    csv_ints,
    need_matplotlib,
    no_figures_option,
    nx_option,
    ny_option,
    out_option,
    overwrite_option,
    precision_option,
    quiet_option,
    refuse_existing,
    refuse_unfinished,
    resume_option,
    seed_option,
    seeds_option,
    set_quiet,
)


@click.group()
def reproduce() -> None:
    """Reproduce an experiment of the paper, or one of ours.

    exp1, exp2, exp3 and exp4 continue an interrupted run with --resume; exp5, exp6, exp6-rl, compare and
    exp3 --partition do not: they refuse an --out that holds any of their files, and with --overwrite start afresh.
    """


@reproduce.command("exp4")
@out_option(
    "Output directory (created if missing) for controller.json, log.jsonl, summary.json.",
)
@seed_option()
@click.option(
    "--n",
    "n",
    type=click.IntRange(min=1),
    default=None,
    help="Candidates per iteration (default: CONFIG['ours']['n'] in tshc.experiments.exp4).",
)
@overwrite_option("Replace an existing controller.json in --out.")
@resume_option()
@quiet_option("Print only the final summary line.")
@precision_option(
    "Rollout precision of the search; the controller file is always re-simulated in float64.",
    default="float64",
)
def reproduce_exp4(
    out: Path, seed: int, n: int | None, overwrite: bool, resume: bool, quiet: bool, precision: str
) -> None:
    """Experiment 4: one 180 deg turn encoded in an MLP-[5,8,2] (paper Sect. IV-C)."""
    from tshc.experiments import exp4

    set_quiet(quiet)
    if not (out / "controller.json").exists():  # a finished run: refused by name below unless --overwrite
        refuse_unfinished([out / "checkpoint.json"], resume, overwrite)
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
            p = "-" if r["best_path_m"] is None else f"{r['best_path_m']:.2f} m"
            click.echo(f"  restart {r['restart']}: solved={r['solved']} shortest solving path {p}")
    click.echo(
        f"theta*: solved={tr['solved']} steps={tr['steps']} path {tr['path_m']:.2f} m; "
        f"verify {'ok' if summary['verify_ok'] else 'FAILED'}; wrote {out}"
    )
    if not summary["verify_ok"]:
        for f in summary["verify_failures"]:
            click.echo(f"  verify: {f}", err=True)
    if solved == 0 or not summary["verify_ok"]:
        raise SystemExit(1)


@reproduce.command("exp5")
@out_option(
    "Output directory (created if missing): <run>/controller.json and log.jsonl per run, summary.json, "
    "fig_grid.png, fig_dyn.png.",
)
@seed_option()
@click.option(
    "--parts",
    default="grid,dyn",
    show_default=True,
    help="Comma-separated task sets: grid (Experiment 3's heading grid, 19 tasks), dyn (lane changes and a turn).",
)
@click.option("--n", "n", type=click.IntRange(min=1), default=None, help="Candidates per iteration (quick checks).")
@click.option("--iterations", "n_iter", type=click.IntRange(min=1), default=None, help="Iterations per restart.")
@click.option("--restarts", "n_restarts", type=click.IntRange(min=1), default=None, help="Restarts.")
@precision_option(
    "Rollout precision of the search (default float32); every reported figure is a float64 re-simulation.",
)
@no_figures_option()
@overwrite_option("Replace an existing summary.json in --out.")
@quiet_option("Print only the final table.")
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
    """Experiment 5 (ours): kinematic bicycle against the dynamic single-track model (docs/experiments.md).

    Does not resume: an --out that holds summary.json, a figure or a run folder of the chosen parts is refused
    (exit 2); --overwrite starts afresh and writes over them."""
    from tshc.experiments import exp5

    need_matplotlib(not no_figures)
    set_quiet(quiet)
    chosen = csv_choice(parts, exp5.PARTS, "'--parts'")
    runs = [exp5.run_name(w, model, feat) for w, model, feat in exp5.RUNS if w in chosen]
    refuse_existing([out / n for n in ("summary.json", *(f"fig_{c}.png" for c in chosen), *runs)], overwrite)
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
        click.echo(exp5.run_line(r))
    click.echo(f"exp5: verify {'ok' if summary['verify_ok'] else 'FAILED'}; wrote {out}")
    if not summary["verify_ok"]:
        raise SystemExit(1)


@reproduce.command("exp6")
@out_option(
    "Output directory (created if missing): <scenario>/controller.json, log.jsonl, tasks.json, path.png, summary.json."
)
@seed_option()
@budget_s_option(
    "Budget of the search per network, the whole curriculum (s, on --clock); the grid stage gets at least a "
    "quarter of it.",
    450.0,
)
@click.option("--n", type=click.IntRange(2, 1_000_000), default=50, show_default=True, help="Candidates per iteration.")
@click.option(
    "--stage-s",
    type=FiniteFloatRange(min=1.0),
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
@nx_option
@ny_option
@aisle_option
@no_figures_option()
@overwrite_option("Replace an existing run in --out.")
@quiet_option("Print only the final summary lines.")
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
    start pose (docs/experiments.md).

    Does not resume: an --out that holds summary.json or a folder of a chosen scenario is refused (exit 2);
    --overwrite starts afresh and writes over them."""
    from tshc.experiments import exp6

    try:
        import rsplan  # noqa: F401
    except ImportError:
        raise click.UsageError(
            "exp6 needs rsplan for its curriculum and the Reeds-Shepp lengths: pip install 'tshc[parking]'"
        ) from None
    need_matplotlib(not no_figures)
    set_quiet(quiet)
    chosen = tuple(scenarios) or tuple(exp6.SCENARIOS)
    refuse_existing([out / n for n in ("summary.json", *chosen)], overwrite)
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
            scenarios=chosen,
            nx=nx,
            ny=ny,
            figures=not no_figures,
            overwrite=overwrite,
            quiet=quiet,
            aisle=aisle,
        )
    except (FileExistsError, ValueError) as e:
        raise click.UsageError(str(e)) from None
    for name, s in summary["scenarios"].items():
        click.echo(
            f"exp6 {name}: {s['certified']}/{s['tasks']} start poses certified in {s['wall_time_s']:.0f} s; "
            f"min clearance {s['min_clearance_m']}; verify {'ok' if s['verify_ok'] else 'FAILED'}; wrote {out / name}"
        )
    if not all(s["verify_ok"] for s in summary["scenarios"].values()):
        raise SystemExit(1)


@reproduce.command("exp2")
@out_option(
    "Output directory (created if missing): <study>/controller.json, <study>/log.jsonl, fig_<study>.png, summary.json.",
)
@seed_option()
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
@precision_option(
    "Rollout precision of the search (default float64); every reported figure is a float64 re-simulation.",
)
@no_figures_option()
@overwrite_option("Replace existing controller files in --out.")
@resume_option("Keep the studies an interrupted run in --out finished; run the others.")
@quiet_option("Print only one line per study.")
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
    # a study that was running when the run stopped: its log, and no controller.json yet
    left = [out / st / "log.jsonl" for st in chosen if not (out / st / "controller.json").exists()]
    refuse_unfinished(left, resume, overwrite)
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
@out_option(
    "Output directory (created if missing) for controller.json, log.jsonl, summary.json and figures.",
)
@seed_option()
@click.option(
    "--step-deg",
    "tasks_step",
    type=FiniteFloatRange(min=0.01, max=180.0),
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
@precision_option(
    "Rollout precision of the search (default float32); the controller file is always re-simulated in float64.",
)
@no_figures_option()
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
@overwrite_option("Replace an existing controller.json in --out.")
@resume_option()
@quiet_option("Print only the final summary line.")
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
        refuse_existing([out / "partition.json", out / "summary.json"], overwrite)  # it does not resume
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
    if not (out / "controller.json").exists():  # a finished run: refused by name below unless --overwrite
        refuse_unfinished([out / "checkpoint.json"], resume, overwrite)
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


@reproduce.command("exp1")
@out_option(
    "Output directory (created if missing) for summary.json, tshc/controller.json and fig4_trajectories.png.",
)
@seeds_option()
@click.option(
    "--methods",
    default="tshc,ppo,ddpg,sac_her,openai_es",
    show_default=True,
    help="Comma-separated methods; ppo, ddpg and sac_her need the baselines extra (pip install 'tshc[baselines]').",
)
@budget_rollouts_option("Full rollouts per method and seed (the paper: 1000).", 1000)
@no_figures_option("Skip Fig. 4 (no matplotlib needed).")
@overwrite_option("Replace an existing summary.json in --out.")
@resume_option("Keep the records of the interrupted run in --out; run the rest.")
@quiet_option("Print only the final table.")
def reproduce_exp1(
    out: Path,
    seeds: str,
    methods: str,
    budget_rollouts: int,
    no_figures: bool,
    overwrite: bool,
    resume: bool,
    quiet: bool,
) -> None:
    """Experiment 1: TSHC against PPO, DDPG, SAC+HER and OpenAI-ES on one sparse task (paper Sect. IV-A)."""
    from tshc.experiments import exp1

    need_matplotlib(not no_figures)
    set_quiet(quiet)
    method_list = csv_choice(methods, exp1.METHODS, "'--methods'")
    seed_list = csv_ints(seeds, "'--seeds'")
    try:
        s = exp1.reproduce(
            out,
            seeds=seed_list,
            methods=method_list,
            budget=budget_rollouts,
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


#: what ``reproduce compare`` writes into --out
COMPARE_FILES = (
    "summary.json",
    "curves.json",
    "tasks_vs_time.png",
    "tshc_grid_controller.json",
    "tshc_exp4_controller.json",
    "tshc_exp4_robust_controller.json",
)


@reproduce.command("compare", cls=DeclaredCommand)
@out_option(
    "Output directory (created if missing) for summary.json, curves.json, tasks_vs_time.png and the TSHC "
    "controller files the MPC is held against.",
)
@seeds_option("0", "Comma-separated seeds of the TSHC / CMA-ES searches.")
@click.option(
    "--parts",
    cls=DeclaredOption,
    declared={"default": "tshc.experiments.compare:DEFAULT_PARTS", "help": "tshc.experiments.compare:PARTS_HELP"},
    show_default=True,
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
@click.option(
    "--mpc-solvers",
    cls=DeclaredOption,
    declared={"help": "tshc.experiments.compare:MPC_SOLVERS_HELP"},
    default=None,
)
@click.option(
    "--acados-python",
    type=click.Path(dir_okay=False, path_type=Path),
    default=None,
    help="The Python of an acados installation (its own Python 3.12 environment with comma-deps-acados; "
    "default: the environment variable TSHC_ACADOS_PYTHON).",
)
@click.option(
    "--mpc-perturbed",
    cls=DeclaredOption,
    declared={"help": "tshc.experiments.compare:MPC_PERTURBED_HELP"},
    type=click.IntRange(min=0),
    default=None,
)
@click.option(
    "--mpc-heldout",
    cls=DeclaredOption,
    declared={"help": "tshc.experiments.compare:MPC_HELDOUT_HELP"},
    type=click.IntRange(min=1),
    default=None,
)
@no_figures_option("Skip tasks_vs_time.png (no matplotlib needed).")
@overwrite_option("Replace an existing summary.json in --out.")
@quiet_option("Print only the final lines.")
def reproduce_compare(
    out: Path,
    seeds: str,
    parts: str,
    restarts: int | None,
    iterations: int | None,
    mpc_solvers: str | None,
    acados_python: Path | None,
    mpc_perturbed: int | None,
    mpc_heldout: int | None,
    no_figures: bool,
    overwrite: bool,
    quiet: bool,
) -> None:
    """The baselines a user would pick instead: MPC, CMA-ES, swing-up + LQR, beside TSHC (needs the compare
    extra: pip install 'tshc[compare]').

    Does not resume: an --out that holds any of its files is refused (exit 2); --overwrite starts afresh and
    writes over them."""
    from tshc.experiments import compare

    missing = compare.missing_extra()
    if missing:
        raise click.UsageError(
            f"reproduce compare needs {', '.join(missing)} (the compare extra): {compare.INSTALL_HINT}"
        )
    need_matplotlib(not no_figures)
    set_quiet(quiet)
    part_list = csv_choice(parts, compare.PARTS, "'--parts'")
    seed_list = csv_ints(seeds, "'--seeds'")
    solver_list = None if mpc_solvers is None else csv_choice(mpc_solvers, compare.MPC_SOLVERS, "'--mpc-solvers'")
    acados = None if acados_python is None else str(acados_python)
    # named solvers must run; so must acados when its Python is named
    named = solver_list if solver_list is not None else (["acados"] if acados is not None else [])
    if named and any(p.startswith("mpc") for p in part_list):
        try:
            compare.require_solvers(named, acados)
        except RuntimeError as e:
            hint = "'--mpc-solvers'" if solver_list is not None else "'--acados-python'"
            raise click.BadParameter(str(e), param_hint=hint) from None
    refuse_existing([out / n for n in COMPARE_FILES], overwrite)
    overrides = {k: v for k, v in (("n_restarts", restarts), ("n_iter", iterations)) if v is not None}
    s = compare.reproduce(
        out,
        seeds=seed_list,
        parts=part_list,
        quiet=quiet,
        overwrite=overwrite,
        figures=not no_figures,
        tshc_overrides=overrides,
        mpc_solvers=solver_list,
        acados_python=acados,
        mpc_n_perturb=mpc_perturbed,
        mpc_heldout=mpc_heldout,
    )
    for line in compare.summary_lines(s):
        click.echo(line)
    click.echo(f"wrote {out}")


@reproduce.command("exp6-rl")
@out_option(
    "Output directory (created if missing) for summary.json.",
)
@budget_s_option(
    "Wall-time budget of the SAC+HER training per scenario and seed, in seconds (TSHC's most per scenario: "
    "4 networks x 450 s).",
    1800.0,
    min_open=True,
)
@seeds_option()
@click.option(
    "--scenario",
    "scenarios",
    type=click.Choice(["parallel", "bay"]),
    multiple=True,
    help="Scenario to run (repeatable; default: both).",
)
@nx_option
@ny_option
@aisle_option
@overwrite_option("Replace an existing summary.json in --out.")
@quiet_option("Print only the final lines.")
def reproduce_exp6_rl(
    out: Path, budget_s: float, seeds: str, scenarios, nx: int, ny: int, aisle: float, overwrite: bool, quiet: bool
) -> None:
    """Experiment 6, RL side: SAC+HER on the parking goal env for --budget-s seconds per seed, then the exact
    parking test from every start pose (needs the baselines extra: pip install 'tshc[baselines]').

    Does not resume: an --out that holds summary.json (written after every seed) is refused (exit 2);
    --overwrite starts afresh."""
    from tshc.experiments import exp6_rl

    missing = exp6_rl.missing_extra()
    if missing:
        raise click.UsageError(
            f"reproduce exp6-rl needs {', '.join(missing)} (the baselines extra): {exp6_rl.INSTALL_HINT}"
        )
    set_quiet(quiet)
    seed_list = csv_ints(seeds, "'--seeds'")
    refuse_existing(out / "summary.json", overwrite)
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
    except ValueError as e:
        raise click.UsageError(str(e)) from None
    for name, sc in s["scenarios"].items():
        for r in sc["runs"]:
            click.echo(
                f"exp6-rl {name} seed {r['seed']}: {r['succeeded']}/{r['tasks']} start poses succeeded, "
                f"{r['collisions']} collisions, {r['env_steps']} env steps, {r['wall_time_s']:.0f} s"
            )
    click.echo(f"wrote {out / 'summary.json'}")
