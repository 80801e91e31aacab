"""Robustness of a controller: its tasks re-simulated on sampled perturbed plant instances.

A robustness spec (TOML, docs/usage.md "Robustness") declares a distribution of perturbations: fields of the
plant's parameter record (relative or absolute, uniform, normal or fixed), an actuator delay of 0-3 steps,
additive measurement noise on what the controller sees, and offsets of the start state. :func:`sample` draws N
instances per task from one ``numpy.random.Generator(PCG64(seed))``; each instance is a task with a
:class:`tshc.problem.tasks.Perturbation` (and its start moved), so the rollouts run through the same engine as training,
in parallel over samples (the robust variant of the generated kernel, tshc.engine.codegen.ROBUST_DOC), or through
the plain-Python reference.

:func:`evaluate_robust` reports per task and in total the success rate with a 95% Wilson interval and the worst
final errors; :func:`write_report` writes it as its own JSON document (``tshc-robustness/1``, with a
``robustness`` section) and a figure, never into the controller file. :func:`multiply_tasks` turns a task set
into nominal tasks plus K sampled instances each (robust training: Algorithm 1 then certifies exactly those
instances, and the controller file records them).
"""

from __future__ import annotations

import dataclasses
import hashlib
import math
import time
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from tshc.files.runfiles import path_m
from tshc.plants import wrap
from tshc.problem import Problem
from tshc.problem.tasks import DELAY_MAX, NOISE_DISTS, Perturbation, Task, TaskSet

REPORT_FORMAT = "tshc-robustness/1"
#: z of the two-sided 95% interval (the 0.975 quantile of the standard normal)
Z95 = 1.959963984540054
PARAM_DISTS = ("uniform", "normal", "fixed")
SPEC_KEYS = ("samples", "seed", "params", "delay", "noise", "initial")
MAX_SAMPLES = 100_000


def wilson(successes: int, n: int, z: float = Z95) -> tuple[float, float]:
    """Wilson score interval of a binomial proportion (``successes`` of ``n``; 95% with the default ``z``)."""
    if n <= 0:
        raise ValueError(f"n: {n} must be >= 1")
    if not 0 <= successes <= n:
        raise ValueError(f"successes: {successes} must lie in [0, n={n}]")
    p = successes / n
    z2 = z * z
    denom = 1.0 + z2 / n
    center = (p + z2 / (2.0 * n)) / denom
    half = z / denom * math.sqrt(p * (1.0 - p) / n + z2 / (4.0 * n * n))
    lo = 0.0 if successes == 0 else max(0.0, center - half)  # the exact ends (rounding would miss them)
    hi = 1.0 if successes == n else min(1.0, center + half)
    return lo, hi


# ------------------------------------------------------------------------------------------------ the spec
@dataclass(frozen=True)
class ParamPerturbation:
    """One draw applied to one or more fields of the parameter record: ``value * (1 + rel * x)`` (``rel``) or
    ``value + abs * x`` (``abs``), x ~ U(-1, 1), N(0, 1) or x = 1 (``fixed``); fields of a group share x."""

    name: str
    fields: tuple[str, ...]
    dist: str
    rel: float | None = None
    abs: float | None = None

    def apply(self, value: float, x: float) -> float:
        return value * (1.0 + self.rel * x) if self.rel is not None else value + self.abs * x  # type: ignore[operator]


@dataclass(frozen=True)
class RobustSpec:
    """A distribution of perturbations (module doc; the TOML schema in docs/usage.md)."""

    samples: int = 100
    seed: int = 0
    params: tuple[ParamPerturbation, ...] = ()
    delay: tuple[int, int] = (0, 0)
    noise_dist: str = "normal"
    noise: dict = field(default_factory=dict)
    initial_dist: str = "uniform"
    initial: dict = field(default_factory=dict)

    def to_dict(self) -> dict:
        return {
            "samples": self.samples,
            "seed": self.seed,
            "params": {
                p.name: {
                    **({"fields": list(p.fields)} if p.fields != (p.name,) else {}),
                    "dist": p.dist,
                    **({"rel": p.rel} if p.rel is not None else {"abs": p.abs}),
                }
                for p in self.params
            },
            "delay": {"min": self.delay[0], "max": self.delay[1]},
            "noise": {"dist": self.noise_dist, **self.noise},
            "initial": {"dist": self.initial_dist, **self.initial},
        }


def _num(v: Any, where: str, lo: float | None = None) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
        raise ValueError(f"{where}: {v!r} must be a finite number")
    if lo is not None and v < lo:
        raise ValueError(f"{where}: {v!r} must be >= {lo}")
    return float(v)


def _int(v: Any, where: str, lo: int, hi: int) -> int:
    if isinstance(v, bool) or not isinstance(v, int) or not lo <= v <= hi:
        raise ValueError(f"{where}: {v!r} must be an integer in [{lo}, {hi}]")
    return int(v)


def _table(v: Any, where: str) -> dict:
    if not isinstance(v, dict):
        raise ValueError(f"{where}: must be a table, got {type(v).__name__}")
    return v


def spec_from_dict(d: dict, plant: Any = None) -> RobustSpec:
    """Parse and check a robustness spec (the TOML document as a dict); with ``plant`` the names are checked too.
    Every error names the field and what is allowed."""
    d = _table(d, "robust")
    unknown = sorted(set(d) - set(SPEC_KEYS))
    if unknown:
        raise ValueError(f"robust: unknown key(s) {unknown}; allowed: {', '.join(SPEC_KEYS)}")
    samples = _int(d.get("samples", 100), "robust.samples", 1, MAX_SAMPLES)
    seed = _int(d.get("seed", 0), "robust.seed", 0, 2**63 - 1)
    params = []
    for name, t in _table(d.get("params", {}), "robust.params").items():
        w = f"robust.params.{name}"
        t = _table(t, w)
        bad = sorted(set(t) - {"fields", "dist", "rel", "abs"})
        if bad:
            raise ValueError(f"{w}: unknown key(s) {bad}; allowed: fields, dist, rel, abs")
        fields = t.get("fields", [name])
        if not (isinstance(fields, list) and fields and all(isinstance(f, str) for f in fields)):
            raise ValueError(f"{w}.fields: {fields!r} must be a non-empty list of parameter names")
        dist = t.get("dist", "uniform")
        if dist not in PARAM_DISTS:
            raise ValueError(f"{w}.dist: {dist!r} is not one of {', '.join(PARAM_DISTS)}")
        if ("rel" in t) == ("abs" in t):
            raise ValueError(f"{w}: give exactly one of rel (relative: value * (1 + rel * x)) or abs (value + abs * x)")
        rel = _num(t["rel"], f"{w}.rel", None if dist == "fixed" else 0.0) if "rel" in t else None
        ab = _num(t["abs"], f"{w}.abs", None if dist == "fixed" else 0.0) if "abs" in t else None
        params.append(ParamPerturbation(name, tuple(fields), dist, rel, ab))
    dl = _table(d.get("delay", {}), "robust.delay")
    bad = sorted(set(dl) - {"min", "max"})
    if bad:
        raise ValueError(f"robust.delay: unknown key(s) {bad}; allowed: min, max")
    d_lo = _int(dl.get("min", 0), "robust.delay.min", 0, DELAY_MAX)
    d_hi = _int(dl.get("max", d_lo), "robust.delay.max", d_lo, DELAY_MAX)
    tabs = {}
    for what in ("noise", "initial"):
        t = dict(_table(d.get(what, {}), f"robust.{what}"))
        dist = t.pop("dist", "normal" if what == "noise" else "uniform")
        if dist not in NOISE_DISTS:
            raise ValueError(f"robust.{what}.dist: {dist!r} is not one of {', '.join(NOISE_DISTS)}")
        tabs[what] = (dist, {k: _num(v, f"robust.{what}.{k}", 0.0) for k, v in t.items()})
    spec = RobustSpec(
        samples=samples,
        seed=seed,
        params=tuple(params),
        delay=(d_lo, d_hi),
        noise_dist=tabs["noise"][0],
        noise=tabs["noise"][1],
        initial_dist=tabs["initial"][0],
        initial=tabs["initial"][1],
    )
    if plant is not None:
        check_spec(spec, plant)
    return spec


def load_spec(path: str | Path, plant: Any = None) -> RobustSpec:
    """Read a robustness spec from a TOML file (:func:`spec_from_dict`)."""
    try:
        with open(path, "rb") as f:
            d = tomllib.load(f)
    except tomllib.TOMLDecodeError as e:
        raise ValueError(f"{path}: not a TOML document ({e})") from None
    return spec_from_dict(d, plant)


def check_spec(spec: RobustSpec, plant: Any) -> None:
    """Refuse parameter and state names the plant does not have."""
    names = tuple(n for n in plant.param_names if n != "ts")
    for p in spec.params:
        for f in p.fields:
            if f == "ts":
                raise ValueError(f"robust.params.{p.name}: ts is the controller's period and is not perturbed")
            if f not in names:
                raise ValueError(
                    f"robust.params.{p.name}: {f!r} is not a parameter of {plant.name} (allowed: {', '.join(names)})"
                )
    for what, tab in (("noise", spec.noise), ("initial", spec.initial)):
        for k in tab:
            if k not in plant.states:
                raise ValueError(f"robust.{what}.{k}: not a state of {plant.name} ({', '.join(plant.states)})")


# ------------------------------------------------------------------------------------------------ sampling
def _draw(rng: np.random.Generator, dist: str, size: tuple[int, ...]) -> np.ndarray:
    if dist == "uniform":
        return rng.uniform(-1.0, 1.0, size)
    if dist == "normal":
        return rng.standard_normal(size)
    return np.ones(size)


def sample(problem: Problem, spec: RobustSpec, samples: int | None = None, seed: int | None = None) -> list[list[Task]]:
    """``samples`` perturbed instances of every task of ``problem``: ``out[k][s]`` is task k on instance s.

    Draws, in this order, from ``Generator(PCG64(seed))`` as arrays [n_tasks, samples]: one x per parameter
    group (spec order), the delay, the start offset of each state named in ``initial`` (plant state order), and
    the noise stream of every instance. Deterministic under the seed.
    """
    plant = problem.plant
    check_spec(spec, plant)
    n = int(spec.samples if samples is None else samples)
    if not 1 <= n <= MAX_SAMPLES:
        raise ValueError(f"samples: {n} must be an integer in [1, {MAX_SAMPLES}]")
    rng = np.random.Generator(np.random.PCG64(int(spec.seed if seed is None else seed)))
    T = problem.n_tasks
    xs = [_draw(rng, p.dist, (T, n)) for p in spec.params]
    delays = rng.integers(spec.delay[0], spec.delay[1], size=(T, n), endpoint=True)
    offs = {s: _draw(rng, spec.initial_dist, (T, n)) * spec.initial[s] for s in plant.states if s in spec.initial}
    keys = rng.integers(0, np.iinfo(np.uint64).max, size=(T, n), dtype=np.uint64, endpoint=True)
    nominal = {f: float(getattr(problem.model, f)) for p in spec.params for f in p.fields}
    noise = {k: v for k, v in spec.noise.items() if v != 0.0}
    out = []
    for k, task in enumerate(problem.tasks):
        row = []
        for s in range(n):
            params = {f: p.apply(nominal[f], float(xs[g][k, s])) for g, p in enumerate(spec.params) for f in p.fields}
            start = list(task.start)
            for name, o in offs.items():
                start[plant.states.index(name)] += float(o[k, s])
            pert = Perturbation(
                params=params,
                delay=int(delays[k, s]),
                noise=noise,
                noise_dist=spec.noise_dist,
                noise_seed=int(keys[k, s]) if noise else 0,
            )
            row.append(dataclasses.replace(task, start=tuple(start), perturbation=pert))
        out.append(row)
    return out


def multiply_tasks(
    problem: Problem, spec: RobustSpec, k: int, seed: int | None = None, nominal: bool = True
) -> Problem:
    """The problem on its tasks plus ``k`` sampled instances of each (robust training): every instance is one more
    task for Algorithm 1, so a certificate covers exactly those instances. Order: task 0's nominal, its k
    instances, task 1's nominal, ..."""
    if not (isinstance(k, int) and k >= 1):
        raise ValueError(f"k: {k!r} must be an integer >= 1")
    inst = sample(problem, spec, samples=k, seed=seed)
    tasks: list[Task] = []
    for t, row in zip(problem.tasks, inst, strict=True):
        tasks += ([t] if nominal else []) + row
    return dataclasses.replace(problem, tasks=TaskSet(tasks))


# ------------------------------------------------------------------------------------------------ evaluating
#: the key suffix of an SI unit in a report (docs/format.md, "Signs and units")
SI_SUFFIX = {"m": "m", "rad": "rad", "m/s": "mps"}
#: the SI unit of a quantity a plant declares in another unit (``Plant.units``)
SI_OF_DECLARED = {"deg": "rad", "km/h": "m/s"}


def error_unit(plant: Any, name: str) -> str | None:
    """The SI unit of the final error of state ``name`` (or ``distance``) as far as the plant says it: ``m`` for
    the workspace and pose positions and their distance, ``rad`` for an angle, else the SI unit of the unit the
    plant declares for the state (deg: rad, km/h: m/s); None when the plant declares none."""
    positions = set(plant.workspace_states or ()) | set((plant.pose_states or ())[:2])
    if name == "distance" or name in positions:
        return "m"
    if name in plant.angles:
        return "rad"
    return SI_OF_DECLARED.get(plant.units.get(name, ""))


def error_key(plant: Any, name: str) -> str:
    """The report key of a final error: the state (or ``distance``) and its SI unit (:func:`error_unit`), e.g.
    ``x_m``, ``psi_rad``, ``v_mps``; the bare name for a state whose plant declares no unit."""
    unit = error_unit(plant, name)
    return name if unit is None else f"{name}_{SI_SUFFIX[unit]}"


def final_errors(problem: Problem, task: Task, final: np.ndarray) -> dict[str, float]:
    """|final - goal| per state (angles wrapped) and, for a plant with workspace states, their distance, in SI
    units, keyed by :func:`error_key` (``x_m``, ``y_m``, ``psi_rad``, ``v_mps``, ``distance_m``)."""
    plant = problem.plant
    ang = set(plant.angle_index())
    out = {}
    for i, name in enumerate(plant.states):
        e = float(final[i]) - task.goal[i]
        out[error_key(plant, name)] = abs(wrap(e) if i in ang else e)
    if plant.workspace_states is not None:
        ix, iy = (plant.states.index(s) for s in plant.workspace_states)
        d = math.hypot(float(final[ix]) - task.goal[ix], float(final[iy]) - task.goal[iy])
        out[error_key(plant, "distance")] = d
    return out


def _nan_max(vals: list[float]) -> float:
    """Largest value; a non-finite one (a crash on a non-finite state) makes it infinite."""
    return float("inf") if any(not math.isfinite(v) for v in vals) else float(max(vals))


def evaluate_robust(
    problem: Problem,
    theta: np.ndarray,
    spec: RobustSpec,
    backend: str = "numba",
    samples: int | None = None,
    seed: int | None = None,
    nominal: Any = None,
) -> dict:
    """Simulate ``theta`` on ``samples`` perturbed instances of every task (:func:`sample`) in float64.

    Returns the ``robustness`` section: per task and in total the successes, rate and 95% Wilson interval, the
    worst (largest) final error per state over the samples (SI, the unit in the key: :func:`final_errors`),
    median steps and the mean driven path length ``mean_path_m`` (m); ``nominal``
    (an EvalResult [1, T] or per-task solved flags) adds each task's nominal outcome.
    """
    from tshc.engine import evaluate

    theta = np.asarray(theta, dtype=np.float64).reshape(-1)
    inst = sample(problem, spec, samples=samples, seed=seed)
    n = len(inst[0])
    flat = [t for row in inst for t in row]
    big = dataclasses.replace(problem, tasks=TaskSet(flat))
    t0 = time.perf_counter()
    res = evaluate(big, theta[None], backend)
    wall = time.perf_counter() - t0
    T = problem.n_tasks
    solved = np.asarray(res.solved[0]).reshape(T, n)
    steps = np.asarray(res.steps[0]).reshape(T, n)
    path = np.asarray(res.path[0]).reshape(T, n)
    final = np.asarray(res.final_state[0]).reshape(T, n, -1)
    nom_solved = None
    if nominal is not None:
        nom_solved = np.asarray(getattr(nominal, "solved", nominal)).reshape(-1)
    tasks: list[dict[str, Any]] = []
    for k, task in enumerate(problem.tasks):
        errs = [final_errors(problem, inst[k][s], final[k, s]) for s in range(n)]
        succ = int(solved[k].sum())
        lo, hi = wilson(succ, n)
        row = {
            "task": k,
            "goal": list(task.goal),
            "n": n,
            "successes": succ,
            "rate": succ / n,
            "wilson95": [lo, hi],
            "worst_final_error": {key: _nan_max([e[key] for e in errs]) for key in errs[0]},
            "median_steps": float(np.median(steps[k])),
            "mean_path_m": path_m(float(np.mean(path[k]))),
        }
        if nom_solved is not None:
            row["nominal_solved"] = bool(nom_solved[k])
        tasks.append(row)
    tot = int(solved.sum())
    lo, hi = wilson(tot, T * n)
    worst = {key: max(t["worst_final_error"][key] for t in tasks) for key in tasks[0]["worst_final_error"]}
    total = {
        "rollouts": T * n,
        "successes": tot,
        "rate": tot / (T * n),
        "wilson95": [lo, hi],
        "worst_final_error": worst,
        "tasks_always_solved": int(sum(t["successes"] == n for t in tasks)),
    }
    return {
        "spec": spec.to_dict() | {"samples": n, "seed": int(spec.seed if seed is None else seed)},
        "backend": backend,
        "wall_time_s": wall,
        "total": total,
        "tasks": tasks,
        "_raw": {"solved": solved, "steps": steps, "path": path, "final": final},
    }


def robustness_of_file(doc: dict, spec: RobustSpec, backend: str = "numba", source: str | None = None) -> dict:
    """The robustness report (``tshc-robustness/1``) of a controller document: every task of the file on the
    spec's instances; the file's own claims are the nominal outcomes. ``source``: the file's path (recorded with
    its sha256 by :func:`write_report` callers)."""
    from tshc.files.controller_file import problem_from_dict

    problem, theta = problem_from_dict(doc)
    # a robust-trained file also lists perturbed instances; the spec's instances are drawn for its plain tasks
    keep = [k for k, t in enumerate(problem.tasks) if t.perturbation is None]
    if not keep:
        raise ValueError("tasks: every task of the file carries a perturbation; there is no nominal task to perturb")
    base = dataclasses.replace(problem, tasks=TaskSet(problem.tasks[k] for k in keep))
    nominal = [bool((doc["tasks"][k].get("result") or {}).get("solved")) for k in keep]
    sec = evaluate_robust(base, theta, spec, backend=backend, nominal=nominal)
    for row, k in zip(sec["tasks"], keep, strict=True):
        row["task"] = k  # the file's task index
    return {
        "format": REPORT_FORMAT,
        "controller": {
            "path": source,
            "sha256": file_sha256(source) if source else None,
            "model": problem.model_name,
            "n_tasks": problem.n_tasks,
            "instances_in_file": problem.n_tasks - len(keep),
        },
        "robustness": sec,
    }


def file_sha256(path: str | Path) -> str:
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def write_report(report: dict, path: str | Path, figure: bool = True) -> dict[str, str]:
    """Write the report as JSON at ``path`` (``tshc.files.runfiles.write_json``: a worst final error that is not
    finite is written as null, the report's ``non_finite`` entry naming it) and, with ``figure`` (matplotlib,
    extra ``plot``), a PNG beside it (same name, ``.png``): per-task success rate with its Wilson interval, and
    the worst final errors."""
    from tshc.files.runfiles import write_json

    path = Path(path)
    sec = report["robustness"]
    write_json(path, dict(report, robustness={k: v for k, v in sec.items() if k != "_raw"}))
    out = {"json": str(path)}
    if figure:
        out["figure"] = str(plot_report(sec, path.with_suffix(".png")))
    return out


def plot_report(sec: dict, path: Path) -> Path:
    """Success rate per task with 95% Wilson intervals (nominal failures marked), and the worst final errors."""
    from tshc.plots.figures import new_axes_column

    tasks = sec["tasks"]
    k = np.arange(len(tasks))
    rate = np.array([t["rate"] for t in tasks])
    lo = np.array([t["wilson95"][0] for t in tasks])
    hi = np.array([t["wilson95"][1] for t in tasks])
    fig, (a1, a2) = new_axes_column(2, None, (8, 6))
    a1.errorbar(k, rate, yerr=[rate - lo, hi - rate], fmt="o", ms=3, capsize=2, label="success rate, 95% Wilson")
    nom = [t.get("nominal_solved") for t in tasks]
    if any(v is False for v in nom):
        bad = [i for i, v in enumerate(nom) if v is False]
        a1.plot(bad, rate[bad], "rx", label="not solved nominally")
    tot = sec["total"]
    a1.axhline(tot["rate"], color="gray", lw=0.8, ls="--", label=f"total {tot['rate']:.3f}")
    a1.set_ylim(-0.05, 1.05)
    a1.set_ylabel("success rate")
    a1.set_title(f"{tot['successes']} / {tot['rollouts']} perturbed rollouts solved")
    a1.legend(fontsize=7, loc="lower left")
    keys = list(tasks[0]["worst_final_error"])
    for key in keys:
        v = np.array([t["worst_final_error"][key] for t in tasks], dtype=float)
        a2.semilogy(k, np.where(np.isfinite(v) & (v > 0), v, np.nan), ".-", lw=0.8, label=key)
    from matplotlib.ticker import MaxNLocator

    a2.xaxis.set_major_locator(MaxNLocator(integer=True))
    a2.set_xlabel("task")
    a2.set_ylabel("worst final error (SI, unit in the legend)")
    a2.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    return path


def format_summary(sec: dict, max_rows: int = 20) -> str:
    """A short text table of the robustness section (the CLI's output)."""
    tot = sec["total"]
    lines = [
        f"robustness: {tot['successes']}/{tot['rollouts']} perturbed rollouts solved, rate {tot['rate']:.4f} "
        f"(95% Wilson {tot['wilson95'][0]:.4f}-{tot['wilson95'][1]:.4f}); {tot['tasks_always_solved']} of "
        f"{len(sec['tasks'])} tasks solved on every sample",
        "  task  nominal  successes/n  rate    95% Wilson       worst final error",
    ]
    for t in sec["tasks"][:max_rows]:
        nom = {True: "yes", False: "no", None: "-"}[t.get("nominal_solved")]
        we = ", ".join(f"{k} {v:.3g}" for k, v in t["worst_final_error"].items())
        lines.append(
            f"  {t['task']:4d}  {nom:7s}  {t['successes']:5d}/{t['n']:<5d} {t['rate']:.3f}  "
            f"[{t['wilson95'][0]:.3f}, {t['wilson95'][1]:.3f}]  {we}"
        )
    if len(sec["tasks"]) > max_rows:
        lines.append(f"  ... {len(sec['tasks']) - max_rows} more tasks in the report")
    return "\n".join(lines)
