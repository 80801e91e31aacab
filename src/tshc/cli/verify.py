"""``tshc verify CONTROLLER``: re-simulate a controller file and check its claims; ``--robust``: a robustness
report; ``--plant-model``: the file's theta on another plant model."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import click

from tshc.cli.options import (
    INPUT_FILE,
    DeclaredCommand,
    DeclaredOption,
    allow_import_option,
    backend_option,
    need_matplotlib,
    no_figures_option,
    out_option,
    overwrite_option,
    plant_option,
    quiet_option,
    refuse_existing,
    set_quiet,
    tasks,
    writable_file,
)


@click.command("verify", cls=DeclaredCommand)
@plant_option
@click.argument("controller", type=INPUT_FILE)
@backend_option(
    ["auto", "numba", "python"],
    "Engine for the float64 re-simulation (python: the plain libm reference, about 10,000 steps/s). auto: numba "
    "when its kernel is compiled on this machine or the file has more than 80,000 task-steps, else python (no "
    "compilation); numba for a partitioned file and for --plant-model.",
    default="auto",
)
@allow_import_option("Gym controller files: allow importing this recorded success predicate (repeatable; docs/gym.md).")
@click.option(
    "--plant-model",
    "plant_model",
    cls=DeclaredOption,
    declared={"choices": "tshc.experiments.exp5:PLANT_MODELS", "help": "tshc.experiments.exp5:PLANT_MODEL_HELP"},
    default=None,
)
@click.option(
    "--vehicle",
    type=click.Choice(["1", "2", "3"]),
    default="2",
    show_default=True,
    cls=DeclaredOption,
    declared={"help": "tshc.experiments.exp5:VEHICLE_HELP"},
)
@click.option(
    "--robust",
    "robust",
    type=INPUT_FILE,
    default=None,
    help="Also re-simulate every task on perturbed plant instances drawn from this TOML spec (docs/usage.md, "
    "Robustness) and write a separate robustness report.",
)
@out_option(
    "With --robust: the robustness report (JSON; a PNG figure beside it, same name). Default: CONTROLLER's name + "
    ".robustness.json.",
    required=False,
    directory=False,
    aliases=("--report",),
)
@overwrite_option("Replace an existing robustness report (JSON and PNG).")
@no_figures_option("Robustness report without the figure (no matplotlib needed).")
@quiet_option("Print only the result lines: no backend note, no compile notes, no per-task robustness table.")
def verify_cmd(
    controller: Path,
    backend: str,
    allow_import: tuple[str, ...],
    plant_model: str | None = None,
    vehicle: str = "2",
    robust: Path | None = None,
    out: Path | None = None,
    overwrite: bool = False,
    no_figures: bool = False,
    quiet: bool = False,
) -> None:
    """Re-simulate every task of CONTROLLER in float64 and check each claim (docs/format.md).

    With --robust, then re-simulate every task on the spec's perturbed instances and write the success rates
    (95% Wilson intervals) and worst final errors to a separate report (--out); the certificate is not touched.

    Exit code 0: every claim holds; 1: some claim does not (listed); 2: not a valid controller file or spec, or
    a report that exists (without --overwrite).
    """
    import json

    set_quiet(quiet)
    if out is not None and robust is None:
        raise click.BadParameter("applies to --robust only (the robustness report)", param_hint="'--out'")
    if plant_model is not None:
        _run_on_plant_model(controller, plant_model, int(vehicle), backend)
        return
    need_matplotlib(robust is not None and not no_figures)

    from tshc.files.controller_file import read_controller, verify
    from tshc.online import is_partition
    from tshc.search.partition import verify_partition

    try:
        raw = json.loads(controller.read_text(encoding="utf-8"))
    except (ValueError, UnicodeDecodeError) as e:
        raise click.BadParameter(f"document: not valid JSON ({e})", param_hint="'CONTROLLER'") from None
    if robust is not None:  # before the re-simulation and the robustness run
        out = out or controller.with_name(controller.stem + ".robustness.json")
        writable_file(out, "'--out'")
        refuse_existing([out, *([] if no_figures else [out.with_suffix(".png")])], overwrite)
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
            f"{controller}: ok, {len(raw['members'])} members, {tasks(n)} re-simulated in float64, "
            f"{len(raw.get('tasks_solved', []))} tasks solved as claimed"
        )
        return
    try:
        doc = read_controller(controller)
    except ValueError as e:
        raise click.BadParameter(str(e), param_hint="'CONTROLLER'") from None
    spec = _robust_spec(doc, robust) if robust is not None else None  # refused before any re-simulation
    backend = _verify_backend(doc, backend, quiet)
    try:
        failures = verify(doc, backend=backend)  # a plant not loaded or changed: "invalid controller file", exit 2
    except ValueError as e:  # a plant's code numba cannot compile (PlantCodeError, with its file and line)
        raise click.BadParameter(str(e), param_hint="'--plant'") from None
    if failures and failures[0].startswith("invalid controller file"):
        raise click.BadParameter(failures[0], param_hint="'CONTROLLER'")
    from tshc.files.controller_file import integrity_issues

    failures = integrity_issues(doc) + failures  # an edit that leaves the behaviour as it was, too
    n = len(doc.get("tasks") or [])
    n_solved = sum(1 for t in doc["tasks"] if (t.get("result") or {}).get("solved"))
    _exit_on_failures(controller, failures, tasks(n))
    click.echo(f"{controller}: ok, {tasks(n)} re-simulated in float64, {n_solved} solved as claimed")
    if spec is not None:
        assert out is not None
        _robust_report(controller, doc, spec, out, backend, not no_figures, quiet)


def _robust_spec(doc: dict, spec_path: Path) -> Any:
    """``--robust SPEC``: the spec for the file's plant (None when the file itself is invalid: verify says why)."""
    from tshc.files.controller_file import problem_from_dict
    from tshc.robust import load_spec

    try:
        plant = problem_from_dict(doc)[0].plant
    except ValueError:
        return None
    try:
        return load_spec(spec_path, plant)
    except ValueError as e:
        raise click.BadParameter(str(e), param_hint="'--robust'") from None


def _robust_report(
    controller: Path, doc: dict, spec: Any, report: Path, backend: str, figure: bool, quiet: bool
) -> None:
    """``tshc verify --robust``: the robustness report of a verified controller file (tshc.robust)."""
    from tshc.robust import format_summary, robustness_of_file, write_report

    rep = robustness_of_file(doc, spec, backend=backend, source=str(controller))
    paths = write_report(rep, report, figure=figure)
    table = format_summary(rep["robustness"])
    click.echo(table.splitlines()[0] if quiet else table)  # quiet: the totals line
    click.echo("wrote " + ", ".join(paths.values()))


def _run_on_plant_model(controller: Path, plant_model: str, vehicle: int, backend: str) -> None:
    """``tshc verify --plant-model MODEL``: the file's theta on another plant model, task by task
    (tshc.experiments.exp5, the experiment of the model mismatch)."""
    from tshc.experiments import exp5
    from tshc.files.controller_file import read_controller

    try:
        problem, other, mine, res = exp5.on_plant_model(read_controller(controller), plant_model, vehicle, backend)
    except ValueError as e:
        raise click.BadParameter(str(e), param_hint="'CONTROLLER'") from None
    for k in range(other.n_tasks):
        click.echo(
            f"task {k}: {problem.model_name} solved={bool(mine.solved[0, k])} steps={int(mine.steps[0, k])}; "
            f"{plant_model} (vehicle {vehicle}) solved={bool(res.solved[0, k])} steps={int(res.steps[0, k])}"
        )
    click.echo(
        f"{controller}: {int(res.solved.sum())}/{other.n_tasks} tasks solved on {plant_model} (vehicle {vehicle}), "
        f"{int(mine.solved.sum())} on {problem.model_name}"
    )


def _verify_backend(doc: dict, backend: str, quiet: bool = False) -> str:
    """Resolve ``--backend auto`` and say on stderr (unless ``quiet``) what the re-simulation costs (numba may
    compile first)."""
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
    if not quiet:
        click.echo(f"verify: {tasks(problem.n_tasks)}, up to {steps} steps, float64 on {backend}{why}", err=True)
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
    _exit_on_failures(controller, failures, tasks(n))
    click.echo(f"{controller}: ok, {tasks(n)} re-simulated through {doc['env']['id']}, {n_solved} solved as claimed")
