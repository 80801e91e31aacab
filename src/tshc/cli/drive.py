"""``tshc drive CONTROLLER``: drive a controller file in simulation to a setpoint, from a start pose, or along a
route (tshc.online)."""

from __future__ import annotations

import json
from pathlib import Path

import click

from tshc.cli.options import (
    INPUT_FILE,
    count,
    floats,
    json_option,
    need_matplotlib,
    no_check_hash_option,
    out_option,
    overwrite_option,
    plant_option,
    quiet_option,
    refuse_existing,
)

#: the fields of a pose on the command line
POSE_FIELDS = "X_M,Y_M,PSI_DEG[,V_KMH]"


@click.command("drive")
@plant_option
@click.argument("controller", type=INPUT_FILE)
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
    type=INPUT_FILE,
    default=None,
    help="Obstacles of this JSON file (a list of {'polygon': ring} / {'parts': [ring, ...]}, docs/format.md) "
    "instead of the tasks' own; an empty list drives without any.",
)
@click.option(
    "--route",
    "route_path",
    type=INPUT_FILE,
    default=None,
    help="Instead of one setpoint: drive the [[setpoint]] sequence of this TOML route, re-planning at each one "
    "(docs/usage.md, Routes).",
)
@out_option("With --route only: write route.json and route.png (needs matplotlib) into this directory.", required=False)
@overwrite_option("Replace route.json and route.png in --out.")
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
@json_option("Print the plan and the result as one JSON object.")
@quiet_option("Print only the final line (the result; with --route the totals).")
def drive_cmd(
    controller: Path,
    setpoint: str | None,
    start: str | None,
    obstacles_path: Path | None,
    route_path: Path | None,
    out: Path | None,
    overwrite: bool,
    no_strict: bool,
    weights: str | None,
    no_check_hash: bool,
    as_json: bool,
    quiet: bool,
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

    if route_path is not None and (
        setpoint is not None or start is not None or obstacles_path is not None or weights is not None or no_strict
    ):
        raise click.UsageError(
            "give either --setpoint or --route (--route drives its own setpoints with the weights and strictness of "
            "ROUTE.toml: leave out --setpoint, --start, --obstacles, --weights and --no-strict)"
        )
    if setpoint is None and route_path is None and start is None:
        raise click.UsageError("give either --setpoint or --route (or --start alone: drive from a start pose)")
    if out is not None and route_path is None:
        raise click.BadParameter(
            "applies to --route only (--setpoint and --start write no files; --json prints the result)",
            param_hint="'--out'",
        )
    if setpoint is None and (weights is not None or no_strict):
        raise click.UsageError("--weights and --no-strict apply to --setpoint (the goal tuple it is served by)")
    w = floats(weights, "'--weights'", (3,), "W_D,W_PSI,W_V", nonnegative=True) if weights is not None else None
    if route_path is not None:
        _drive_route(controller, route_path, out, overwrite, no_check_hash, as_json, quiet)
        return
    z0 = None
    if start is not None:
        z = floats(start, "'--start'", (3, 4), POSE_FIELDS)
        z0 = [z[0], z[1], math.radians(z[2]), (z[3] if len(z) == 4 else 0.0) / 3.6]
    obstacles = _read_obstacles(obstacles_path) if obstacles_path is not None else None
    try:
        ctl = Controller.load(controller, check_hash=not no_check_hash)
    except IntegrityError as e:
        raise click.BadParameter(str(e), param_hint="'CONTROLLER'") from None
    except ValueError as e:
        raise click.BadParameter(str(e), param_hint="'CONTROLLER'") from None
    if setpoint is None:
        assert z0 is not None
        _drive_from(ctl, z0, obstacles, as_json, quiet)
        return
    sp = floats(setpoint, "'--setpoint'", (3, 4), POSE_FIELDS)
    sp = [sp[0], sp[1], math.radians(sp[2]), (sp[3] if len(sp) == 4 else 0.0) / 3.6]
    z_start = z0 if z0 is not None else [0.0, 0.0, 0.0, 0.0]
    if not isinstance(ctl, Controller):
        if ctl.rule == "nearest_start" and z0 is None:
            raise click.BadParameter(
                "a partition by start pose picks its member by --start; give --start with --setpoint",
                param_hint="'CONTROLLER'",
            )
        if ctl.rule == "nearest_start" and w is not None:
            raise click.BadParameter(
                "a partition by start pose picks its member by --start, not by weights; leave out --weights",
                param_hint="'--weights'",
            )
        try:  # a partition by heading range: the member whose reached goal is nearest the setpoint serves it
            if ctl.rule == "nearest_start":
                d = ctl.drive(sp, start=z_start, obstacles=obstacles)
            else:
                d = ctl.drive(sp, start=z_start, obstacles=obstacles, weights=w, strict=not no_strict)
        except SetpointError as e:
            raise click.BadParameter(
                str(e).replace("pass strict=False, CLI --no-strict,", "pass --no-strict"), param_hint="'--setpoint'"
            ) from None
        except ValueError as e:
            raise click.BadParameter(str(e), param_hint=_hint(e)) from None
        _report_setpoint_drive(ctl.members[d["member"]], d, sp, as_json, quiet)
        return
    try:
        d = ctl.drive(sp, start=z_start, weights=w, strict=not no_strict, obstacles=obstacles)
    except SetpointError as e:
        raise click.BadParameter(
            str(e).replace("pass strict=False, CLI --no-strict,", "pass --no-strict"), param_hint="'--setpoint'"
        ) from None
    except ValueError as e:
        raise click.BadParameter(str(e), param_hint=_hint(e)) from None
    _report_setpoint_drive(ctl, d, sp, as_json, quiet)


#: the option a drive's ValueError is about, by the field its message starts with (else the file)
_FIELD_OPTIONS = {
    "weights": "'--weights'",
    "obstacles": "'--obstacles'",
    "start": "'--start'",
    "setpoint": "'--setpoint'",
}


def _hint(e: Exception) -> str:
    """The option to name for a drive's ValueError: the one whose field its message starts with, else CONTROLLER."""
    field = str(e).split(":", 1)[0].split("[", 1)[0].strip()
    return _FIELD_OPTIONS.get(field, "'CONTROLLER'")


#: what ``tshc drive --json`` reports of a run besides the plan (``path_m``: the driven path length, m)
DRIVE_KEYS = ("steps", "path_m", "final_state", "crashed", "collision", "min_clearance")


def _with_path_m(d: dict) -> dict:
    """A drive record with its path as ``path_m`` (m, >= 0) instead of the engine's P (``path_length``)."""
    from tshc.files.runfiles import path_m

    return {**d, "path_m": path_m(d["path_length"])}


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


def _drive_from(ctl, z0: list[float], obstacles, as_json: bool, quiet: bool = False) -> None:
    """``tshc drive CONTROLLER --start X,Y,PSI_DEG[,V_KMH]``: from a start pose to the shared goal."""
    import math

    try:
        d = ctl.drive_from(z0, obstacles=obstacles)
    except ValueError as e:
        raise click.BadParameter(str(e), param_hint="'--start'") from None
    d = _with_path_m(d)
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
        if not quiet:
            click.echo(
                f"start [{z0[0]:g} m, {z0[1]:g} m, {math.degrees(z0[2]):g} deg, {z0[3] * 3.6:g} km/h]: nearest "
                f"training start pose {owner} ({where}); goal [{g[0]:.3f} m, {g[1]:.3f} m, "
                f"{math.degrees(g[2]):.2f} deg]"
            )
        click.echo(
            f"drove {count(d['steps'], 'step')} ({d['steps'] * ts:.2f} s, path {-d['path_length']:.2f} m): "
            f"{'parked' if d['parked'] else 'NOT parked'}{_fmt_crash(d)}"
        )
    if not d["parked"]:
        raise SystemExit(1)


def _report_setpoint_drive(ctl, d: dict, sp: list[float], as_json: bool, quiet: bool = False) -> None:
    """The report of ``tshc drive --setpoint`` (one controller, or the member that drove)."""
    import math

    d = _with_path_m(d)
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
        who = f"members[{d['member']}]." if "member" in d else ""
        if not quiet:
            click.echo(
                f"setpoint [{sp[0]:g} m, {sp[1]:g} m, {math.degrees(sp[2]):g} deg, {sp[3] * 3.6:g} km/h]: served by "
                f"{who}tasks[{p['task']}] (goal heading {math.degrees(goal[2]):.2f} deg"
                f"{', mirrored' if p['mirror'] else ''}), whose reached goal is {fmt(p['error'])} from the setpoint "
                f"({'certified' if p['certified'] else 'NOT certified'}: tolerances {fmt(t)})"
            )
        click.echo(
            f"drove {count(d['steps'], 'step')} ({d['steps'] * ctl.ts:.2f} s, path {-d['path_length']:.2f} m), "
            f"{'done at the served goal' if d['goal_reached'] else 'the served goal not reached'}; final error "
            f"{fmt(d['error'])}: {'within' if d['solved'] else 'NOT within'} the tolerances of the setpoint"
            f"{_fmt_crash(d)}"
        )
    if not d["solved"]:
        raise SystemExit(1)


def _drive_route(
    controller: Path,
    route_path: Path,
    out: Path | None,
    overwrite: bool,
    no_check_hash: bool,
    as_json: bool,
    quiet: bool = False,
) -> None:
    """``tshc drive CONTROLLER --route ROUTE.toml``: one line per leg and the totals (tshc.online.route)."""
    import math

    from tshc.files.controller_file import IntegrityError
    from tshc.files.runfiles import write_json
    from tshc.online import Controller, SetpointError
    from tshc.online.route import load_route, route_figure, run_route, summary

    if out is not None:
        need_matplotlib(hint="")
        refuse_existing([out / "route.json", out / "route.png"], overwrite)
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
        for leg in [] if quiet else res["legs"]:
            err = leg["error"]
            click.echo(
                f"leg {leg['leg']}: tasks[{leg['task']}]{' mirrored' if leg['mirror'] else ''}"
                f"{'' if leg['certified'] else ' (NOT certified)'}, {leg['ended_by']} after {leg['time_s']:.2f} s, "
                f"path {leg['path_m']:.2f} m; error {err['distance']:.3f} m, "
                f"{math.degrees(err['heading']):.2f} deg, {err['speed'] * 3.6:.2f} km/h: "
                f"{'solved' if leg['solved'] else 'NOT solved'}"
            )
        click.echo(
            f"route: {res['legs_solved']}/{res['n_legs']} legs solved in {res['time_s']:.2f} s, path "
            f"{res['path_m']:.2f} m{'' if out is None else f'; wrote {out}'}"
        )
    if res["legs_solved"] < res["n_legs"]:
        raise SystemExit(1)
