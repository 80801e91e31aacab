"""``tshc train [CONFIG] --out DIR``: the resumable training run of a TOML config (tshc.search.train)."""

from __future__ import annotations

from pathlib import Path

import click

from tshc.cli.options import (
    INPUT_FILE,
    allow_import_option,
    backend_option,
    out_option,
    overwrite_option,
    plant_option,
    precision_option,
    quiet_option,
    resume_option,
    seed_option,
    set_quiet,
)


@click.command("train")
@plant_option
@click.argument("config", required=False, type=INPUT_FILE)
@out_option(
    "Run directory (created if missing): controller.json, log.jsonl, summary.json, checkpoint.json.",
)
@seed_option("Random seed (default: [run] seed, else 0).", default=None)
@backend_option(
    ["numba", "ray"],
    "Rollout engine (default: [run] backend); ray: the numba kernel on Ray workers, same result.",
)
@precision_option(
    "Search precision (default: [run] precision); controller.json is always re-simulated in float64.",
    choices=("float32", "float64"),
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
@resume_option()
@overwrite_option("Replace an existing run in --out.", "force")
@click.option(
    "--set",
    "overrides",
    multiple=True,
    metavar="KEY=VALUE",
    help="Override a config value, e.g. --set tshc.n=50 --set tasks.step_deg=45 (repeatable).",
)
@allow_import_option("[gym] configs: allow importing this success predicate (repeatable; docs/gym.md).")
@quiet_option("No progress display; print only the final summary line.")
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
    from tshc.search.train import TrainError, check_dir, check_resume, progress_printer, spec_from_checkpoint, train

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
        if resume:  # every refusal of the resume before the header
            check_resume(out, spec)
    except (ConfigError, TrainError) as e:
        raise click.UsageError(str(e)) from None
    ray_options: dict | None = None
    if spec.backend == "ray":
        ray_options = connect_ray(address, workers, chunk, quiet)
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
    click.echo(final_line(s, out, outcome.already_done))
    if not s["verify_ok"]:
        for f in s["verify_failures"]:
            click.echo(f"  verify: {f}", err=True)
        raise SystemExit(1)


def final_line(s: dict, out: Path, already_done: bool) -> str:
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
        + f"; {s['iterations']} iteration{'' if s['iterations'] == 1 else 's'} {took}, "
        f"{s['rollout_steps_per_s'] or 0:.3g} rollout-steps/s; "
        f"verify {'ok' if s['verify_ok'] else 'FAILED'}; " + (f"run in {out}" if already_done else f"wrote {out}")
    )


def connect_ray(address: str | None, workers: int | None, chunk: int | None, quiet: bool) -> dict:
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
