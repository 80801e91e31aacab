"""Experiment 2 (paper Sect. IV-B): the inverted pendulum on a cart (semantics §7) with an MLP-[5,64,64,1].

Two tasks (``tshc.plants.cartpole``): ``swing_up`` (start hanging at rest, theta = pi) and ``stabilise`` (start
upright at rest with a 2 deg offset). Both are solved when ``|wrap(theta)| <= 12 deg`` holds for ``t_goal`` consecutive
steps (eq. 2) before ``t_max``; leaving the track ``|x| <= 2.4 m`` is a crash (eq. 3, r = -inf).

Three studies, each with the paper's TSHC settings (N_restarts, N_iter, n, T_max, beta, sigma_max) =
(3, 100, 100, 500, 2, 10), adaptive sigma, sparse rewards and the early break (step 41, "without refinement"):

- ``a``: swing-up alone (paper: 3 of 3 restarts valid, 43.5 s on an 8-thread laptop, upright from 2.9 s on);
- ``b``: both tasks in one network, trained simultaneously (paper: 2 of 3 restarts valid, 264.4 s);
- ``c``: the paper's ablation, one of the two tasks drawn at random at every iteration (paper: never both).

Study (c) runs Algorithm 1 unchanged on the two-task problem; only the evaluation differs
(:class:`AblationEvaluate`): at each iteration it draws one task ``k``, simulates the candidates on task ``k`` alone
and reports the other task as not attempted (``solved = False``, ``J = P = 0``, 0 steps). The algorithm therefore
selects i* on the drawn task only, its sigma reacts to N_{i*} in {0, 1}, and step 41 never fires (N_{i*} < 2). The
draw uses its own generator ``Generator(PCG64(SeedSequence(seed).spawn(1)[0]))``, one ``integers(0, 2)`` per
iteration (0 = swing-up, 1 = stabilise), so the TSHC generator sees exactly the draws of studies (a)/(b). A
*monitor* outside the algorithm re-simulates every iterate theta_{i*} on both tasks in float64; a restart counts
as valid when some iterate solves both, and the first such iterate is the controller written (else the iterate
that solves the most tasks, the earliest).

For every controller, :func:`profile` re-simulates each task in float64 over the whole horizon (the episode is not
stopped at F = 1) with the engine's arithmetic (``tshc.engine.trajectories``, bit-identical to the kernel that
wrote the file) and again with libm (``tshc.engine.reference``, plain Python), and reports from when the pole
stays upright to the end, whether the cart leaves the track after the training episode ended, how often the force
is saturated, and whether the libm re-simulation gives the same outcome (the bang-bang loop is chaotic).

:func:`reproduce` writes ``DIR/<study>/controller.json`` (semantics §8) and ``DIR/<study>/log.jsonl`` (one line per
iteration), the figures ``DIR/fig_<study>.png`` (angle, cart position and force against time) and
``DIR/summary.json`` with every figure of every study.
"""

from __future__ import annotations

import copy
import dataclasses
import json
import os
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from tshc.engine import EvalResult
from tshc.experiments.settings import experiment_settings
from tshc.files.controller_file import controller_dict, evaluate_float64, verify, write_controller
from tshc.files.runfiles import (
    announcer,
    finite_or_none,
    jsonl_log,
    machine_info,
    path_m,
    prepare_out,
    warm_up,
    write_json,
)
from tshc.plants.cartpole import CartPoleParams, stabilise, swing_up
from tshc.problem import Problem
from tshc.problem.features import Features
from tshc.problem.networks import MLP
from tshc.problem.rewards import wrap_angle
from tshc.problem.tasks import Task, TaskSet
from tshc.search.algorithm import SigmaRule, TSHCConfig
from tshc.search.runner import Iteration, run_tshc


def _config() -> dict[str, dict[str, Any]]:
    """The settings of ``exp2.toml`` (the one place the problem and search settings live), split into the paper's
    and ours, plus two knobs of this experiment's own runner."""
    raw = experiment_settings("exp2")
    tasks, tshc = raw["tasks"], raw["tshc"]
    sigma = dict(tshc["sigma"])
    return {
        "paper": {
            "n_restarts": tshc["n_restarts"],
            "n_iter": tshc["n_iter"],
            "n": tshc["n"],
            "t_max": tasks["t_max"],  # 10 s at ts = 0.02 s
            "sigma": {k: sigma[k] for k in ("mode", "beta", "sigma_max")},
            "early_break": tshc["early_break"],  # "runtime of TSHC (without refinement step)"
            "layers": list(raw["network"]["layers"]),  # "the same MLP-architecture from Sect. IV-A"
            "angle_deg": raw["tolerance"]["angle_deg"],  # sparse reward "obtained in the upright position +-12 deg"
            "ts_s": raw["model"]["params"]["ts"],
            "reward": raw["reward"],
        },
        "ours": {
            "t_goal": tasks["t_goal"],
            "stabilise_theta0_deg": tasks["theta0_deg"],
            "scale": list(raw["features"]["scale"]),
            "sigma_min": sigma["sigma_min"],
            # numba lanes per work item (at most). Most candidates crash within ~100 steps and a few run all 500,
            # so an item's last long rollouts dominate; with 32 lanes they drain cheaply and a [4609 x 32] float64
            # weight tile (1.2 MB) stays in L2. On TSHC's batches 2.7-3x faster than 128 in float64, 1.5-1.9x in
            # float32 (docs/benchmarks.md, Experiment 2); results do not
            # depend on it.
            "block": 32,
            "precision": raw["run"]["precision"],  # search precision; every figure is a float64 re-simulation
            "saturation": 0.99,  # a force counts as saturated when |u| >= 0.99, u the network output in [-1, 1]
        },
    }


CONFIG: dict[str, dict[str, Any]] = _config()

#: study -> (tasks in the network, what is done)
STUDIES: dict[str, tuple[tuple[str, ...], str]] = {
    "a": (("swing_up",), "swing-up alone"),
    "b": (("swing_up", "stabilise"), "both tasks in one network, trained simultaneously (TSHC)"),
    "c": (("swing_up", "stabilise"), "ablation: one of the two tasks drawn at random at every iteration"),
}
TASK_LABELS = {"swing_up": "swing-up", "stabilise": "stabilise"}


# --------------------------------------------------------------------------------------------- building
def build_tasks(
    names: Sequence[str], t_goal: int | None = None, theta0_deg: float | None = None, t_max: int | None = None
) -> list[Task]:
    """The named cart-pole tasks with the paper's horizon and our ``t_goal`` / stabilise offset."""
    ours, pp = CONFIG["ours"], CONFIG["paper"]
    t_goal = int(ours["t_goal"] if t_goal is None else t_goal)
    theta0 = float(ours["stabilise_theta0_deg"] if theta0_deg is None else theta0_deg)
    t_max = int(pp["t_max"] if t_max is None else t_max)
    out = []
    for name in names:
        if name == "swing_up":
            out.append(swing_up(t_max=t_max, t_goal=t_goal, angle_deg=pp["angle_deg"]))
        elif name == "stabilise":
            out.append(stabilise(theta0_deg=theta0, t_max=t_max, t_goal=t_goal, angle_deg=pp["angle_deg"]))
        else:
            raise ValueError(f"task: {name!r} is not one of swing_up, stabilise")
    return out


def build_problem(
    study: str,
    scale: Sequence[float] | None = None,
    t_goal: int | None = None,
    theta0_deg: float | None = None,
    t_max: int | None = None,
) -> Problem:
    """The problem of one study: MLP-[5,64,64,1], ``cartpole_sincos`` features, sparse reward, semantics §7 model."""
    if study not in STUDIES:
        raise ValueError(f"study: {study!r} is not one of {', '.join(STUDIES)}")
    pp = CONFIG["paper"]
    sc = tuple(float(s) for s in (CONFIG["ours"]["scale"] if scale is None else scale))
    return Problem(
        tasks=TaskSet(build_tasks(STUDIES[study][0], t_goal=t_goal, theta0_deg=theta0_deg, t_max=t_max)),
        network=MLP(tuple(pp["layers"])),
        features=Features(name="cartpole_sincos", scale=sc),
        model=CartPoleParams(ts=pp["ts_s"]),
        reward=pp["reward"],
        model_name="cartpole",
    )


def build_config(n_restarts: int | None = None, n_iter: int | None = None, n: int | None = None) -> TSHCConfig:
    """The paper's TSHC settings (Alg. 1 step 1); the overrides are for quick tests only."""
    pp, s = CONFIG["paper"], CONFIG["paper"]["sigma"]
    return TSHCConfig(
        n_restarts=int(pp["n_restarts"] if n_restarts is None else n_restarts),
        n_iter=int(pp["n_iter"] if n_iter is None else n_iter),
        n=int(pp["n"] if n is None else n),
        sigma=SigmaRule(
            mode=s["mode"], beta=s["beta"], sigma_max=s["sigma_max"], sigma_min=CONFIG["ours"]["sigma_min"]
        ),
        early_break=bool(pp["early_break"]),
    )


def make_evaluate(
    problem: Problem, backend: str = "numba", precision: str = "float64", block: int | None = None
) -> Callable[[np.ndarray], EvalResult]:
    """Alg. 1 steps 7-22 for a batch: ``tshc.engine.evaluate``, with our numba block size (results are the same
    for every block size; only the speed differs)."""
    if backend == "numba":
        from tshc.engine.numba_cpu import evaluate_numba

        b = int(CONFIG["ours"]["block"] if block is None else block)
        return lambda th: evaluate_numba(problem, th, block=b, precision=precision)
    from tshc.engine import evaluate

    return lambda th: evaluate(problem, th, backend, precision)


def subproblem(problem: Problem, k: int) -> Problem:
    """``problem`` restricted to its task ``k``."""
    return dataclasses.replace(problem, tasks=TaskSet([problem.tasks[k]]))


class AblationEvaluate:
    """Study (c): evaluate every candidate on ONE task drawn at random per call, i.e. per iteration.

    The result has the full problem's shape [n, n_tasks]; the tasks not drawn read ``solved = False``,
    ``steps = 0``, ``P = J = 0`` and the start state, so Algorithm 1 ranks the candidates on the drawn task alone.
    The draw comes from ``Generator(PCG64(SeedSequence(seed).spawn(1)[0]))``, one ``integers(0, n_tasks)`` per
    call; ``draws`` lists them.
    """

    def __init__(
        self,
        problem: Problem,
        seed: int,
        backend: str = "numba",
        precision: str = "float64",
        block: int | None = None,
    ) -> None:
        self.problem = problem
        self.rng = np.random.Generator(np.random.PCG64(np.random.SeedSequence(int(seed)).spawn(1)[0]))
        self.evals = [make_evaluate(subproblem(problem, k), backend, precision, block) for k in range(problem.n_tasks)]
        self.draws: list[int] = []

    def __call__(self, thetas: np.ndarray) -> EvalResult:
        T = self.problem.n_tasks
        k = int(self.rng.integers(0, T))
        self.draws.append(k)
        r = self.evals[k](thetas)
        n = r.solved.shape[0]
        solved = np.zeros((n, T), dtype=bool)
        steps = np.zeros((n, T), dtype=np.int64)
        path, ret = np.zeros((n, T)), np.zeros((n, T))
        final = np.repeat(np.array([t.start for t in self.problem.tasks])[None], n, axis=0)
        solved[:, k], steps[:, k], path[:, k], ret[:, k] = r.solved[:, 0], r.steps[:, 0], r.path[:, 0], r.ret[:, 0]
        final[:, k] = r.final_state[:, 0]
        return EvalResult(solved=solved, steps=steps, path=path, ret=ret, final_state=final)


# --------------------------------------------------------------------------------------------- search
def search(
    problem: Problem,
    config: TSHCConfig,
    seed: int,
    evaluate: Callable[[np.ndarray], EvalResult],
    monitor: Callable[[np.ndarray], np.ndarray] | None = None,
    on_row: Callable[[dict], None] | None = None,
) -> dict:
    """Algorithm 1 (``tshc.search.runner.run_tshc``), keeping every restart's solution.

    Without ``monitor`` a restart is solved when N_{i*} = N_tasks (step 24), and its solution is that theta_{i*}.
    With ``monitor(theta) -> solved per task`` (study c) a restart is solved when the monitor says every task is
    solved by an iterate theta_{i*}; the monitor's time is not part of ``wall_time_s``.
    """
    t0 = time.perf_counter()
    monitor_s = 0.0
    history: list[dict] = []
    restarts: dict[int, dict] = {}
    fallback: dict[int, tuple[int, np.ndarray, int]] = {}  # restart -> (tasks solved, theta, iteration) for c

    def on_iteration(it: Iteration) -> None:
        nonlocal monitor_s
        rec, state = it.record, it.state
        theta_i = rec.theta_i_star
        entry = restarts.setdefault(
            rec.restart, {"restart": rec.restart, "solved": False, "iteration": None, "time_s": None, "theta": None}
        )
        row: dict[str, Any] = {
            "restart": rec.restart,
            "iteration": rec.iteration,
            "sigma": rec.sigma,
            "n_tasks_star": rec.n_tasks_star,
            "best_path_m": path_m(rec.best_path),
            "best_ret": rec.best_ret,
            "best_so_far": state.n_star,
            "iteration_rollout_steps": it.steps,
        }
        if monitor is None:
            hit = rec.n_tasks_star == problem.n_tasks
        else:
            tm = time.perf_counter()
            flags = np.asarray(monitor(theta_i), dtype=bool)
            monitor_s += time.perf_counter() - tm
            row["monitor_solved"] = [bool(f) for f in flags]
            hit = bool(flags.all())
            best = fallback.get(rec.restart)
            if best is None or int(flags.sum()) > best[0]:
                fallback[rec.restart] = (int(flags.sum()), theta_i.copy(), rec.iteration)
        now = time.perf_counter() - t0 - monitor_s
        row["wall_time_s"] = now
        if hit and not entry["solved"]:
            entry.update(solved=True, iteration=rec.iteration, time_s=now, theta=theta_i.copy())
        history.append(row)
        if on_row is not None:
            on_row(dict(row))

    result = run_tshc(problem, config, seed, evaluate=evaluate, on_iteration=on_iteration)
    return {
        "theta_star": result.theta,
        "n_star": result.n_solved,
        "p_star": result.path,
        "j_star": result.ret,
        "history": history,
        "restarts": [restarts[r] for r in sorted(restarts)],
        "fallback": fallback,
        "wall_time_s": time.perf_counter() - t0 - monitor_s,
        "monitor_s": monitor_s,
        "rollout_steps": result.rollout_steps,
    }


# --------------------------------------------------------------------------------------------- measuring
def profile(
    problem: Problem, theta: np.ndarray, k: int, saturation: float | None = None, arithmetic: str = "engine"
) -> dict:
    """Float64 re-simulation of task ``k`` over its whole horizon, states recorded.

    ``arithmetic="engine"``: ``tshc.engine.trajectories``, bit-identical to the kernel that wrote and verifies the
    controller file; ``"libm"``: the plain-Python reference ``tshc.engine.reference`` (libm sin/tanh), an
    independent check. The episode is NOT stopped at F = 1 (t_goal is set to t_max), so it shows what the pole
    does after the training episode would have ended. Returns time ``t`` [s], ``theta`` wrapped to (-pi, pi], cart
    ``x``, ``state_end`` (the state at the step where F = 1, else the last) and the ``force`` of each step, and the
    figures: ``upright_from_s`` (earliest time from which |theta| <= tolerance at every step to the end of the
    horizon; None when the pole is down at the end or the cart left the track), ``goal_step`` (the step at which
    eq. 2 gives F = 1 with the task's own t_goal, None if never), ``goal_stretch_s`` (first and last time of the
    upright stretch that gave F = 1, followed past F = 1 to where the pole leaves the band, the cart crashes or the
    horizon ends), ``crash_step``, and the saturated fraction of the force (``|u| >= saturation``) during the
    training episode and over the whole horizon.
    """
    sat = float(CONFIG["ours"]["saturation"] if saturation is None else saturation)
    task = problem.tasks[k]
    p = problem.model
    theta = np.asarray(theta, dtype=np.float64)
    ext = dataclasses.replace(problem, tasks=TaskSet([dataclasses.replace(task, t_goal=task.t_max)]))
    if arithmetic == "engine":
        from tshc.engine import trajectories

        states = trajectories(ext, theta)[0]["states"]
        # the force of each step from the network on the recorded states (the trace's control slots carry no
        # force for the cart-pole); |u| >= 0.99 is insensitive to rounding-level differences
        feats = np.array([problem.feature_vector(z, task.goal) for z in states[:-1]]).reshape(-1, problem.network.n_in)
        net = problem.network
        assert isinstance(net, MLP)  # Experiment 2's network (build_problem)
        u_net = net.forward(theta[None, :], feats)[:, 0] if len(feats) else np.zeros(0)
        force = p.force_min + (np.clip(u_net, -1.0, 1.0) + 1.0) * 0.5 * (p.force_max - p.force_min)
    elif arithmetic == "libm":
        from tshc.engine.reference import rollout

        r = rollout(ext, theta, 0, record=True)
        states, force = r["states"], r["controls"][:, 0]
    else:
        raise ValueError(f"arithmetic: {arithmetic!r} is not one of engine, libm")
    th = np.array([wrap_angle(a) for a in states[:, 2]])
    up = np.abs(th) <= task.tolerance["angle"]
    last = states[-1]
    crashed = not np.all(np.isfinite(last)) or abs(last[0]) > p.track_limit  # semantics §7 on the last new state
    n_steps = len(states) - 1
    # eq. 2 with the task's t_goal on the flags of steps 1..n
    goal_step, run = None, 0
    for t in range(1, n_steps + 1):
        run = run + 1 if up[t] and not (crashed and t == n_steps) else 0
        if run >= task.t_goal:
            goal_step = t
            break
    held = None  # [first, last] time of the upright stretch that gave F = 1, followed to its end
    if goal_step is not None:
        end = goal_step
        while end + 1 <= n_steps and up[end + 1] and not (crashed and end + 1 == n_steps):
            end += 1
        held = [round((goal_step - task.t_goal + 1) * p.ts, 9), round(end * p.ts, 9)]
    upright_from = None
    if not crashed and n_steps == task.t_max and up[-1]:
        down = np.flatnonzero(~up)
        upright_from = 0.0 if down.size == 0 else round(float((down[-1] + 1) * p.ts), 9)
    u = (2.0 * force - (p.force_max + p.force_min)) / (p.force_max - p.force_min)
    saturated = np.abs(u) >= sat
    episode = goal_step if goal_step is not None else n_steps
    return {
        "t": np.arange(n_steps + 1) * p.ts,
        "theta": th,
        "x": states[:, 0],
        "force": force,
        "state_end": [float(c) for c in states[episode]],
        "goal_step": goal_step,
        "goal_time_s": None if goal_step is None else round(goal_step * p.ts, 9),
        "upright_from_s": upright_from,
        "upright_to_end": upright_from is not None,
        "goal_stretch_s": held,
        "crash_step": n_steps if crashed else None,
        "steps_simulated": n_steps,
        "max_abs_x_m": float(np.max(np.abs(states[:, 0]))),
        "saturated_fraction_episode": float(saturated[:episode].mean()) if episode else None,
        "saturated_fraction_horizon": float(saturated.mean()) if n_steps else None,
        "force_sign_changes_episode": int(np.count_nonzero(np.diff(np.sign(force[:episode])) != 0)),
    }


def _divergence(a: dict, b: dict, upto: int) -> float:
    """Largest difference in cart position [m] or (wrapped) angle [rad] between two profiles up to step ``upto``."""
    n = min(len(a["x"]), len(b["x"]), upto + 1)
    dx = np.abs(a["x"][:n] - b["x"][:n])
    dth = np.abs(np.array([wrap_angle(v) for v in a["theta"][:n] - b["theta"][:n]]))
    return float(max(dx.max(initial=0.0), dth.max(initial=0.0)))


def _profile_summary(pr: dict) -> dict:
    return {k: v for k, v in pr.items() if k not in ("t", "theta", "x", "force", "state_end")}


def profile_figure(profiles: dict[str, dict], title: str, angle_deg: float, axes: Sequence[Any] | None = None):
    """Angle, cart position and force against time, one colour per task (paper Sect. IV-B); the F = 1 time is
    dashed and the goal band +-angle_deg shaded. Draws into three given ``axes`` or a new
    :class:`matplotlib.figure.Figure` (no pyplot, no backend switch) and returns the figure."""
    from matplotlib.figure import Figure

    if axes is None:
        fig = Figure(figsize=(8, 8))
        axes = fig.subplots(3, 1, sharex=True)
    else:
        fig = axes[0].figure
    colours = ("tab:blue", "tab:orange", "tab:green")
    for (name, pr), c in zip(profiles.items(), colours, strict=False):
        lab = TASK_LABELS.get(name, name)
        if pr["upright_from_s"] is not None:
            lab += f" (upright from {pr['upright_from_s']:.2f} s)"
        deg = np.degrees(pr["theta"])
        deg[1:][np.abs(np.diff(deg)) > 180.0] = np.nan  # no vertical line where the angle wraps at +-180 deg
        axes[0].plot(pr["t"], deg, color=c, lw=1.2, label=lab)
        axes[1].plot(pr["t"], pr["x"], color=c, lw=1.2)
        axes[2].step(pr["t"][1:], pr["force"], where="pre", color=c, lw=0.6, alpha=0.8)
        if pr["goal_time_s"] is not None:
            for ax in axes:
                ax.axvline(pr["goal_time_s"], color=c, ls="--", lw=0.8)
    axes[0].axhspan(-angle_deg, angle_deg, color="0.85", zorder=0)
    axes[0].set_ylabel("theta [deg] (0 = upright)")
    axes[0].set_ylim(-185, 185)
    axes[0].legend(loc="lower right", fontsize=8)
    axes[0].set_title(title)
    axes[1].axhspan(-2.4, 2.4, color="0.93", zorder=0)
    axes[1].set_ylabel("cart x [m]")
    axes[2].set_ylabel("force [N]")
    axes[2].set_xlabel("time [s] (dashed: F = 1, the training episode ends)")
    for ax in axes:
        ax.grid(True, alpha=0.3)
    fig.tight_layout()
    return fig


def write_figure(path: str | os.PathLike, profiles: dict[str, dict], title: str, angle_deg: float) -> Path:
    """:func:`profile_figure` as a PNG."""
    profile_figure(profiles, title, angle_deg).savefig(path, dpi=110)
    return Path(path)


def _load() -> list[float] | None:
    try:
        return [round(v, 2) for v in os.getloadavg()]
    except OSError:  # pragma: no cover - not on every platform
        return None


# --------------------------------------------------------------------------------------------- one study
def run_study(
    study: str,
    out: Path,
    seed: int,
    config: TSHCConfig,
    backend: str,
    precision: str,
    figures: bool,
    say: Callable[[str], None],
    scale: Sequence[float] | None = None,
) -> dict:
    """Run one study, write its controller file, log and figure; return its summary."""
    problem = build_problem(study, scale=scale)
    assert problem.features.scale is not None  # resolved by Problem
    names = STUDIES[study][0]
    sdir = out / study
    monitor = None
    ablation: AblationEvaluate | None = None
    if study == "c":
        ablation = AblationEvaluate(problem, seed, backend, precision)
        evaluate: Callable[[np.ndarray], EvalResult] = ablation
        check = make_evaluate(problem, backend, "float64")

        def monitor(theta: np.ndarray) -> np.ndarray:
            return check(theta[None]).solved[0]
    else:
        evaluate = make_evaluate(problem, backend, precision)
    load_before = _load()
    with jsonl_log(sdir / "log.jsonl") as log:

        def on_row(row: dict) -> None:
            if ablation is not None:  # study c
                row["task_drawn"] = names[ablation.draws[-1]]
            log(row)

        res = search(problem, config, seed, evaluate, monitor=monitor, on_row=on_row)
    load_after = _load()

    # every restart's solution, re-simulated in float64 (the certificate semantics)
    restarts = []
    for r in res["restarts"]:
        valid = False
        if r["theta"] is not None:
            valid = bool(evaluate_float64(problem, r["theta"][None], backend).solved[0].all())
        restarts.append(
            {
                "restart": r["restart"],
                "solved_in_search": bool(r["solved"]),
                "valid_float64": valid,
                "iteration": r["iteration"],
                "time_s": r["time_s"],
            }
        )
    if study == "c":
        sols = [r for r in res["restarts"] if r["theta"] is not None]
        if sols:
            theta, how = sols[0]["theta"], f"first iterate solving both tasks (restart {sols[0]['restart']})"
        else:
            rs, (n_best, theta, it) = max(res["fallback"].items(), key=lambda kv: (kv[1][0], -kv[0]))
            how = f"no iterate solved both tasks; the earliest solving {n_best} (restart {rs}, iteration {it})"
    else:
        theta = res["theta_star"] if res["theta_star"] is not None else np.zeros(problem.n_params)
        how = "theta* of Algorithm 1" if res["theta_star"] is not None else "no solution: zero weights"

    training = {
        "seed": int(seed),
        "config": {
            "study": study,
            "paper": copy.deepcopy(CONFIG["paper"]),
            "ours": {**copy.deepcopy(CONFIG["ours"]), "scale": list(problem.features.scale)},
            "tshc": config.to_dict(),
            "backend": backend,
            "precision": precision,
            "theta_written": how,
        },
        "wall_time_s": res["wall_time_s"],
        "history": "log.jsonl",
    }
    doc = controller_dict(problem, theta, training=training, backend=backend)
    write_controller(sdir / "controller.json", doc)
    failures = verify(doc, backend=backend)

    profiles = {name: profile(problem, theta, k) for k, name in enumerate(names)}
    for k, name in enumerate(names):
        tr, pr = doc["tasks"][k]["result"], profiles[name]
        # the engine's re-simulation ends where the file says, in the same state, bit for bit
        pr["agrees_with_file"] = (pr["goal_step"] is not None) == tr["solved"] and (
            not tr["solved"]
            or (pr["goal_step"] == tr["steps"] and pr["state_end"] == [float(c) for c in tr["final_state"]])
        )
        # independent check with libm (plain Python): chaotic bang-bang loops may part at the rounding level
        lm = profile(problem, theta, k, arithmetic="libm")
        pr["libm"] = {
            "goal_step": lm["goal_step"],
            "upright_from_s": lm["upright_from_s"],
            "crash_step": lm["crash_step"],
            "same_outcome": (lm["goal_step"], lm["upright_from_s"], lm["crash_step"])
            == (pr["goal_step"], pr["upright_from_s"], pr["crash_step"]),
            "max_state_diff_to_goal": _divergence(pr, lm, pr["goal_step"] or pr["steps_simulated"]),
        }
    fig = None
    if figures and any(doc["tasks"][k]["result"]["solved"] for k in range(len(names))):
        solved_profiles = {n: profiles[n] for k, n in enumerate(names) if doc["tasks"][k]["result"]["solved"]}
        fig = write_figure(
            out / f"fig_{study}.png",
            solved_profiles,
            f"Exp. 2 ({study}): {STUDIES[study][1]}, seed {seed}",
            CONFIG["paper"]["angle_deg"],
        ).name
    n_valid = sum(r["valid_float64"] for r in restarts)
    summary = {
        "study": study,
        "what": STUDIES[study][1],
        "tasks": list(names),
        "wall_time_s": res["wall_time_s"],
        "load_avg_before": load_before,
        "load_avg_after": load_after,
        "restarts_valid": n_valid,
        "n_restarts": config.n_restarts,
        "restarts": restarts,
        "iterations": len(res["history"]),
        "rollout_steps": res["rollout_steps"],
        "rollout_steps_per_s": res["rollout_steps"] / res["wall_time_s"] if res["wall_time_s"] > 0 else None,
        "theta_written": how,
        "controller": {
            "solved": [bool(t["result"]["solved"]) for t in doc["tasks"]],
            "steps": [int(t["result"]["steps"]) for t in doc["tasks"]],
        },
        "verify_ok": not failures,
        "verify_failures": failures,
        "profiles": {n: _profile_summary(pr) for n, pr in profiles.items()},
        "figure": fig,
    }
    if ablation is not None:  # study c
        draws = ablation.draws
        summary["draws"] = {n: int(sum(1 for d in draws if d == k)) for k, n in enumerate(names)}
        summary["monitor_s"] = res["monitor_s"]
        summary["iterates_solving"] = {
            "both": sum(1 for h in res["history"] if all(h["monitor_solved"])),
            **{n: sum(1 for h in res["history"] if h["monitor_solved"][k]) for k, n in enumerate(names)},
        }
        # What Algorithm 1 itself returns, without the monitor: theta* (best J on whichever task was drawn)
        if res["theta_star"] is not None:
            r_star = evaluate_float64(problem, res["theta_star"][None], backend)
            summary["algorithm_output_solves"] = [bool(v) for v in r_star.solved[0]]
        else:
            summary["algorithm_output_solves"] = None
        # The literal one-task reading of step 41 would end a restart at the first iteration whose drawn task is
        # solved by i*: which iteration, which task, and would that theta_{i*} have solved both?
        literal = []
        for rs in range(config.n_restarts):
            i = next((i for i, h in enumerate(res["history"]) if h["restart"] == rs and h["n_tasks_star"] >= 1), None)
            literal.append(
                None
                if i is None
                else {
                    "iteration": res["history"][i]["iteration"],
                    "task_drawn": names[draws[i]],
                    "solves_both": all(res["history"][i]["monitor_solved"]),
                }
            )
        summary["literal_step41_stop"] = literal
    if study == "a":  # does the swing-up controller also hold the pole from the stabilise start? (not trained)
        other = build_problem("b", scale=problem.features.scale)
        r2 = evaluate_float64(other, theta[None], backend)
        summary["cross_check_stabilise_solved"] = bool(r2.solved[0, 1])
    say(
        f"exp2 ({study}) {STUDIES[study][1]}: {n_valid}/{config.n_restarts} restarts valid in "
        f"{res['wall_time_s']:.1f} s (load {load_before}); controller solves {summary['controller']['solved']}, "
        "upright from "
        + ", ".join(f"{n} {finite_or_none(profiles[n]['upright_from_s'])} s" for n in names)
        + f"; verify {'ok' if not failures else 'FAILED'}"
    )
    return summary


# --------------------------------------------------------------------------------------------- reproduce
def reproduce(
    out_dir: str | os.PathLike,
    seed: int = 0,
    quiet: bool = False,
    overwrite: bool = False,
    *,
    studies: Sequence[str] = ("a", "b", "c"),
    n_restarts: int | None = None,
    n_iter: int | None = None,
    n: int | None = None,
    scale: Sequence[float] | None = None,
    backend: str = "numba",
    precision: str | None = None,
    figures: bool = True,
    resume: bool = False,
) -> dict:
    """Run the Experiment 2 studies with ``seed``; write DIR/<study>/controller.json, DIR/<study>/log.jsonl,
    DIR/<study>/study.json, DIR/fig_<study>.png and DIR/summary.json. Returns the summary dict.

    Refuses (FileExistsError) before running anything when any requested study's controller.json exists, unless
    ``overwrite``. ``n_restarts``, ``n_iter`` and ``n`` override the paper's values (quick tests only). Each
    study's result is written as soon as it finishes (study.json); ``resume`` keeps the finished studies of an
    interrupted run with the same settings and runs the others from their start.
    """
    studies = tuple(dict.fromkeys(studies))
    bad = [s for s in studies if s not in STUDIES]
    if bad or not studies:
        raise ValueError(f"studies: {list(studies)} must be a non-empty selection of {', '.join(STUDIES)}")
    precision = str(CONFIG["ours"]["precision"] if precision is None else precision)
    out = Path(out_dir)
    config = build_config(n_restarts=n_restarts, n_iter=n_iter, n=n)
    settings = {"seed": int(seed), "tshc": config.to_dict(), "scale": None if scale is None else list(scale)}
    settings |= {"backend": backend, "precision": precision}
    finished: dict[str, dict] = {}
    for s in studies:  # refuse before any work is done
        if resume and (out / s / "study.json").exists():
            done = json.loads((out / s / "study.json").read_text(encoding="utf-8"))
            if done.get("settings") != json.loads(json.dumps(settings)):
                raise ValueError(f"--resume: study {s} in {out} was run with other settings; start without --resume")
            finished[s] = done["result"]
        else:
            prepare_out(out / s, overwrite or resume)
    tiny = build_problem("b", scale=scale, t_max=2, t_goal=1)
    compile_s = warm_up(tiny, backend, precision)

    say = announcer(quiet)

    say(
        f"exp2: seed {seed}, studies {','.join(studies)}, {config.n_restarts} restarts x <= {config.n_iter} "
        f"iterations x n {config.n}, precision {precision} (kernel compiled in {compile_s:.1f} s)"
    )
    results = {}
    for s in studies:
        if s in finished:
            say(f"exp2 ({s}): finished before, kept ({out / s / 'study.json'})")
            results[s] = finished[s]
            continue
        results[s] = run_study(s, out, seed, config, backend, precision, figures, say, scale=scale)
        write_json(out / s / "study.json", {"settings": settings, "result": results[s]})
    summary = {
        "experiment": "exp2",
        "seed": int(seed),
        "studies": results,
        "config": {
            "paper": copy.deepcopy(CONFIG["paper"]),
            "ours": {
                **copy.deepcopy(CONFIG["ours"]),
                "scale": list(build_problem("a", scale=scale).features.scale or ()),
            },
            "tshc": config.to_dict(),
        },
        "compile_s": compile_s,
        "backend": backend,
        "precision": precision,
        "machine": machine_info(),
    }
    write_json(out / "summary.json", summary)
    return summary
