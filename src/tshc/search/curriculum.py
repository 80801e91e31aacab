"""A start-state curriculum around Algorithm 1 (ours; the paper trains on the final task set at once).

The sparse reward gives no signal until a task is solved. The curriculum starts every task close to its goal and
walks its start out: each stage trains on the tasks started at a fraction of their own way out (the caller's
``stage_tasks(fractions)``; fraction 1.0 is the task itself), ``FIRST``, then the last passed fraction plus a step
that grows when a task passes and halves when it stalls (:func:`next_fractions`), by default every task at its own
pace (``PACE``). Stage 0 searches from scratch (restarts, sigma ~ U[10, 1000]); every later stage continues from
the previous stage's theta (``WARM_SIGMA``, elitism, selection by tasks solved), each attempt from a fresh seed;
the last stage is the task set itself, for at least ``FINAL_SHARE`` of the budget (:func:`train_curriculum`).
Candidates are raced over slices of the tasks (:func:`raced_evaluator`). The budgets are seconds of work by
default (:class:`Clock`: rollout steps at ``STEPS_PER_S``), so a run does not depend on the machine's speed or
load. A walk and its last stage may start from networks trained before on other tasks of the same scene
(``donors``, :func:`pick_start`). Experiment 6 (``tshc.experiments.exp6``) walks parking start poses out along
their approach paths.
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from tshc.engine import evaluate
from tshc.files import validate
from tshc.problem import Problem
from tshc.problem.tasks import Task, TaskSet
from tshc.search.algorithm import SigmaRule, TSHCConfig
from tshc.search.partition import sub_problem
from tshc.search.runner import run_tshc

#: the first fraction of the way out, from the goal, and the longest step; 1.0 is the task itself
FIRST = 0.1
STEP = 0.05
GROW = 1.5  # a passed stage lengthens the step by this factor (up to STEP)
TRIES = 1  # attempts (fresh seeds from the same theta) at a fraction before it is halved back
MIN_STEP = 0.0125  # the shortest step a stalled stage is halved to
STAGE_S = 150.0  # the most seconds a stage attempt before the last may take
PASS = 0.85  # the share of a stage's tasks that must be solved to go on
#: a stage attempt before the last ends after this many seconds without a new best: (passed, not passed)
PATIENCE_S = (10.0, 20.0)
#: sigma of the stages that continue from a theta (docs/experiments.md)
WARM_SIGMA: dict[str, Any] = {"mode": "random", "lo": 1.0, "hi": 300.0, "per": "iteration"}
RACE_CHUNKS = 3  # slices of the tasks the candidates are raced over (:func:`raced_evaluator`)
FINAL_SHARE = 0.25  # the least share of the budget the last stage (the task set itself) gets
#: with each task at its own pace, a last stage ends after GRID_PATIENCE_S without a new best while at least
#: RESUME_S of the budget would be left; the walk then resumes for the tasks it did not solve
#: (:func:`train_curriculum`)
GRID_PATIENCE_S = 30.0
RESUME_S = 45.0
#: how the tasks walk out (:func:`train_curriculum`): one shared fraction, or each task at its own pace
PACES = ("together", "own")
PACE = "own"
#: what the budgets and every other time of the schedule are measured in (:class:`Clock`): ``"work"``, seconds of
#: rollout steps at ``STEPS_PER_S``, so a run takes the same path however fast the machine is (same seed, same bits); or
#: ``"wall"``, seconds on the wall clock, so a run depends on the machine's speed and load
CLOCKS = ("work", "wall")
CLOCK = "work"
#: rollout steps in one second of work: about what a 2-core AMD EPYC runs per second on the parking scenes (4.3e6
#: to 6.1e6 per network, docs/benchmarks.md)
STEPS_PER_S = 5e6


class Clock:
    """Seconds since the clock was made: on the wall clock, or of work, the rollout steps counted by :meth:`add`
    over ``STEPS_PER_S``. The work clock makes the curriculum's budgets, stage caps and patience independent of
    the machine: a run is a function of its seed and settings."""

    def __init__(self, kind: str = CLOCK) -> None:
        self.kind = validate.choice(kind, "clock", CLOCKS)
        self.steps = 0
        self._t0 = time.perf_counter()

    def add(self, steps) -> None:
        """Count ``steps`` rollout steps of work."""
        self.steps += int(steps)

    def now(self) -> float:
        if self.kind == "work":
            return self.steps / STEPS_PER_S
        return time.perf_counter() - self._t0

    def evaluate(self, problem: Problem, thetas: np.ndarray):
        """``evaluate`` in float32 (as the search scores), its rollout steps counted."""
        r = evaluate(problem, thetas, precision="float32")
        self.add(np.asarray(r.steps).sum())
        return r


def raced_evaluator(stage: Problem, state, chunks: int = RACE_CHUNKS):
    """``evaluate(thetas)`` for :func:`tshc.search.runner.run_tshc` that races the candidates over ``chunks``
    interleaved slices of the tasks: after each slice a candidate is dropped once it has failed more tasks than one
    that can still replace the current theta may fail (elitism with selection by tasks: it needs N >= the current
    theta's N; a full solver as theta needs every task). A dropped candidate reports its untested tasks unsolved with
    J = -inf. The search takes the same path as with every candidate on every task: each candidate that elitism
    could select is fully evaluated, and a dropped one has fewer tasks solved than the current theta, so it is
    neither selected nor stored as the best. Only the logged N and J of an iteration whose best candidate falls
    short of the current theta differ."""
    if not (state.config.elitism and state.config.selection == "tasks"):
        raise ValueError("raced_evaluator: racing is exact only with elitism and selection by tasks")
    n_tasks = stage.n_tasks
    order = [np.arange(c, n_tasks, chunks) for c in range(min(chunks, n_tasks))]
    subs = [sub_problem(stage, idx.tolist()) for idx in order]

    def ev(thetas: np.ndarray):
        from tshc.engine.result import EvalResult

        n = len(thetas)
        score = state.theta_score
        need = 0 if score[0] == -math.inf else (n_tasks if score[0] == 1 else int(score[1]))
        solved = np.zeros((n, n_tasks), dtype=bool)
        steps = np.zeros((n, n_tasks), dtype=np.int64)
        path = np.zeros((n, n_tasks))
        ret = np.full((n, n_tasks), -np.inf)
        final = np.zeros((n, n_tasks, len(stage.tasks[0].start)))
        failed = np.zeros(n, dtype=np.int64)
        alive = np.arange(n)
        for idx, sub in zip(order, subs, strict=True):
            if len(alive) == 0:
                break
            r = evaluate(sub, thetas[alive], precision="float32")
            cells = np.ix_(alive, idx)
            solved[cells], steps[cells], path[cells], ret[cells] = r.solved, r.steps, r.path, r.ret
            final[cells] = r.final_state
            failed[alive] += (~r.solved).sum(axis=1)
            alive = alive[failed[alive] <= n_tasks - need]
        return EvalResult(solved=solved, steps=steps, path=path, ret=ret, final_state=final)

    return ev


def next_fractions(f, f_done, step, fails, ok):
    """One step of the walk, per task: a task that passed at fraction ``f`` (``ok``) keeps it as done and
    grows its step by ``GROW`` (up to ``STEP``); one that did not counts a failed attempt, and its ``TRIES``-th
    halves its step (down to ``MIN_STEP``). The next fraction is the done one plus the step, at most 1.0 (the
    task itself). Returns ``(f, f_done, step, fails)``, new arrays."""
    ok = np.asarray(ok, dtype=bool)
    f_done = np.where(ok, f, f_done)
    step = np.where(ok, np.minimum(STEP, GROW * step), step)
    fails = np.where(ok, 0, fails + 1)
    halve = fails >= TRIES
    step = np.where(halve, np.maximum(MIN_STEP, 0.5 * step), step)
    fails = np.where(halve, 0, fails)
    return np.minimum(1.0, np.round(f_done + step, 6)), f_done, step, fails


def pick_start(
    grid: Problem,
    first: Problem,
    own: np.ndarray | None,
    donors: Sequence[tuple[int, np.ndarray]],
    clock: Clock | None = None,
) -> tuple[int | None, np.ndarray | None]:
    """The theta a walk or its last stage starts from (:func:`train_curriculum`): ``(member, theta)`` of the
    donor that solves most of ``grid``'s tasks, ties broken by most of ``first``'s, then the lower member index;
    ``(None, own)`` where ``own`` solves as many of ``grid``'s, or where that donor solves no task of either (float32,
    as the search scores; the rollouts count on ``clock`` where one is given)."""
    if not donors:
        return None, own

    def ev(problem: Problem, th: np.ndarray):
        return evaluate(problem, th, precision="float32") if clock is None else clock.evaluate(problem, th)

    thetas = np.array([th for _, th in donors])
    on_grid = ev(grid, thetas).solved.sum(axis=1)
    on_first = on_grid if first is grid else ev(first, thetas).solved.sum(axis=1)
    best = max(range(len(donors)), key=lambda i: (on_grid[i], on_first[i], -donors[i][0]))
    if on_grid[best] + on_first[best] == 0:
        return None, own
    if own is not None and ev(grid, own[None]).solved.sum() >= on_grid[best]:
        return None, own
    return donors[best][0], np.array(thetas[best])


def train_curriculum(
    problem: Problem,
    stage_tasks: Callable[[np.ndarray], list[Task]],
    seed: int,
    budget_s: float,
    n: int,
    first: float = FIRST,
    stage_s: float = STAGE_S,
    log=None,
    report: bool = True,
    pace: str = PACE,
    donors: Sequence[tuple[int, np.ndarray]] = (),
    clock: Clock | None = None,
) -> tuple[np.ndarray, list[dict], Problem]:
    """The curriculum of the module doc on ``problem``'s tasks. Returns the last stage's best theta, one row per
    stage run (fraction, tasks, solved, iterations, seconds) and the last stage's problem (``problem`` itself).
    ``budget_s`` bounds the whole run; the walk stops after ``1 - FINAL_SHARE`` of it, so the last stage has at
    least ``FINAL_SHARE`` of the budget.

    ``stage_tasks(fractions)``: the tasks of a stage, one per task of ``problem``, each started at its fraction of
    the way out from its goal (an array, one fraction per task; 1.0: the task itself). Each stage trains on them:
    first ``first`` (``>= 1``: the task set at once), then the last passed fraction plus a step, ``STEP`` at first.
    An attempt ends when all its tasks are solved, after ``stage_s`` seconds or after ``PATIENCE_S`` without a new
    best. A passed step grows by ``GROW`` (up to ``STEP``); one not passed in ``TRIES`` attempts (fresh seeds from
    the same theta) halves (down to ``MIN_STEP``), so a too-long step does not stall the walk.

    ``pace``: ``"together"``: all tasks share one fraction, and a stage is passed when at least ``PASS`` of its
    tasks are solved (a stage not passed keeps the theta it started from). ``"own"``: every task has its own
    fraction and step; a task the kept theta solves passes. The attempt's theta is kept when it solves more of the
    stage's tasks than the theta the stage started from (elitism never solves fewer, but at equal counts the theta
    drifts on ties, and it may lose what it solved at the fractions behind).

    ``pace="own"`` after a walk (``first < 1``): the last stage may end early. After ``GRID_PATIENCE_S`` without a
    new best, with at least ``RESUME_S`` of the budget left, it counts as a failed attempt of the tasks it did not
    solve (:func:`next_fractions`: they step back to their last passed fraction plus their halved step) and the
    walk resumes for them, with the solved ones kept at 1.0, for half the time left; then the last stage runs
    again. A last stage that stalls rarely gains later (the search is stuck where the walk left it), while the
    walk moves the unsolved tasks closer. The theta returned is the one that solved most of ``problem``'s tasks
    in any last stage (the first of equals).

    ``clock``: what ``budget_s``, ``stage_s`` and the patience are measured on (default: a new :class:`Clock` of
    kind ``CLOCK``, the work clock). Every rollout of the run counts on it, the search's and the scoring of
    start thetas. Each stage row has its seconds on both clocks (``clock_s``, ``wall_time_s``).

    ``donors``: ``(member, theta)`` of networks trained before on other tasks of the scene. The walk starts
    from the donor that solves most of ``problem``'s tasks (ties: most at ``first``) when it solves any of those
    or of the tasks at ``first``, instead of from scratch; the last stage starts from the theta, the walk's own or
    a donor's, that solves most of ``problem``'s tasks (ties: the walk's own). :func:`pick_start`; each stage row
    names it (``warm_from``: the member, ``None``: this walk's own theta or from scratch).
    """
    from tshc.search.algorithm import init

    if pace not in PACES:
        raise ValueError(f"pace: {pace!r} is not one of {', '.join(PACES)}")
    clock = Clock() if clock is None else clock
    t_start = clock.now()
    nt = problem.n_tasks
    rows: list[dict] = []
    f = np.full(nt, min(1.0, float(first)))
    grid = problem
    warm_from, theta = None, None
    if donors:  # the walk: from the donor that solves most of the tasks, where it solves anything
        at_first = dataclasses.replace(grid, tasks=TaskSet(stage_tasks(f)))
        warm_from, theta = pick_start(grid, at_first, None, donors, clock)
    f_done, step, fails = np.zeros(nt), np.full(nt, STEP), np.zeros(nt, dtype=np.int64)
    si = 0
    walk_s = (1.0 - FINAL_SHARE) * budget_s
    best_theta, best_n = None, -1  # the theta that solved most tasks in a last stage
    resume_by = t_start + budget_s - RESUME_S  # a last stage that stalls before this lets the walk resume
    while True:
        if np.any(f < 1.0) and clock.now() - t_start > walk_s:
            f[:] = 1.0  # the walk's time is up: straight to the tasks themselves
        last = bool(np.all(f >= 1.0))
        stage = dataclasses.replace(problem, tasks=TaskSet(stage_tasks(f)))
        if last and si > 0 and donors:  # the last stage: from the theta that solves most of the tasks
            warm_from, theta = pick_start(grid, grid, theta, donors, clock)
        sigma = SigmaRule(mode="random", lo=10.0, hi=1000.0) if theta is None else SigmaRule(**WARM_SIGMA)
        config = TSHCConfig(
            n_restarts=1000 if theta is None else 1,
            n_iter=20 if theta is None else 1_000_000,
            n=n,
            sigma=sigma,
            early_break=False,
            init_std=0.1 if theta is None else 0.0,
            selection="tasks",
            elitism=True,
        )
        state = init(config, stage.n_params, stage.n_tasks, seed + si, theta)
        start_solved = -1
        if theta is not None:  # the stage starts from the previous controller, scored on this stage's tasks
            r0 = clock.evaluate(stage, theta[None])
            start_solved = int(r0.solved.sum())
            state.adopt(theta, start_solved, float(r0.path.sum()), float(r0.ret.sum()))
        t0, w0 = clock.now(), time.perf_counter()
        left = budget_s - (t0 - t_start)
        cap = left if last else min(stage_s, walk_s - (t0 - t_start))
        need = PASS * stage.n_tasks
        seen = {"best": -1, "since": t0}
        may_resume = last and pace == "own" and first < 1.0

        def stop(
            it,
            t0=t0,
            cap=cap,
            nt=stage.n_tasks,
            need=need,
            seen=seen,
            last=last,
            may_resume=may_resume,
        ) -> bool:
            clock.add(it.steps)
            now = clock.now()
            if it.state.n_star > seen["best"]:
                seen["best"], seen["since"] = it.state.n_star, now
            stalled = now - seen["since"]
            if not last and stalled > (PATIENCE_S[0] if it.state.n_star >= need else PATIENCE_S[1]):
                return True
            if may_resume and stalled > GRID_PATIENCE_S and now < resume_by and it.state.n_star < nt:
                seen["resume"] = True
                return True
            return it.state.n_star >= nt or now - t0 > cap

        fm = round(float(f.mean()), 6)

        def row(r, si=si, fm=fm) -> None:
            if log is not None:
                log({**r, "stage": si, "fraction": fm})

        res = run_tshc(
            stage,
            config,
            seed + si,
            evaluate=raced_evaluator(stage, state),
            state=state,
            callback=row,
            on_iteration=stop,
            report=report,
        )
        if pace == "own":
            # elitism keeps N >= the start theta's, but at equal N the theta drifts on ties: only a gain is kept
            kept = res.theta is not None and (theta is None or res.n_solved > start_solved)
            if kept:
                theta = res.theta
            ok = clock.evaluate(stage, theta[None]).solved[0] if theta is not None else np.zeros(nt, dtype=bool)
        else:
            kept = bool(last or res.n_solved >= need)
            if kept or theta is None:
                theta = res.theta if res.theta is not None else theta
            ok = np.full(nt, kept)
        rows.append(
            {
                "stage": si,
                "fraction": fm,
                "fraction_min": float(f.min()),
                "warm_from": warm_from,
                "tasks": stage.n_tasks,
                "solved_search": int(res.n_solved),
                "kept": kept,
                "iterations": len(res.history),
                "clock_s": clock.now() - t0,
                "wall_time_s": time.perf_counter() - w0,
            }
        )
        si += 1
        warm_from = None
        if last:
            n_grid = int(np.sum(ok)) if pace == "own" else int(res.n_solved)
            if n_grid > best_n:
                best_theta, best_n = theta, n_grid
            if not (seen.get("resume") and n_grid < nt):
                break
            # the last stage stalled: it counts as a failed attempt of the tasks it did not solve, which step back
            # to their last passed fraction plus their (halved) step; the solved ones stay at 1.0
            spent = clock.now() - t_start
            walk_s = spent + 0.5 * (budget_s - spent)
        f, f_done, step, fails = next_fractions(f, f_done, step, fails, ok)
    assert best_theta is not None
    return best_theta, rows, stage
