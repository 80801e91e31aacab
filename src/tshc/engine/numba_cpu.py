"""numba backend: the whole time loop of every rollout inside one parallel kernel, generated per plant.

The kernels themselves are generated from the plant's functions (:mod:`tshc.engine.codegen`) and cached on disk
(:mod:`tshc.engine.kernel_cache`); this module chooses the kernel, splits the work and calls it.

Layout for SIMD (numba has no SVML here, so the vectoriser needs plain arithmetic): rollouts are processed in
blocks of ``BLOCK`` lanes, every per-rollout quantity is an array over the lanes, and each loop over lanes is
innermost, so LLVM turns it into AVX vector code. Each lane carries its own copy of its candidate's parameters
(a [n_params, BLOCK] tile), so one block may mix candidates and tasks freely. Ended lanes (goal, crash or t_max)
are frozen by selects and time is each lane's own step counter, so every rollout's result equals running it alone
(docs/design.md), whatever its lane and whenever it was loaded.

Lane refill (default): ``prange`` runs one work item per numba thread; item g owns the queue of rollouts
g, g + G, g + 2G, ... (G items; strided, so each item gets a fair share of every candidate and task and the static
schedule stays balanced). It steps its lanes until fewer than a fraction ``REFILL_BELOW`` of them are alive,
stores the ended lanes' results, loads the next rollouts of its queue into them, and goes on until the queue is
empty and every lane has ended. Refilling in batches keeps the number of returns from the step loop small.
``refill=False`` is the plain block kernel (each block of ``BLOCK`` consecutive rollouts runs until its slowest
lane ends), kept for A/B benchmarks; both are the same compiled kernel with different schedule arguments.

Two variants are compiled from the same source: ``fast=True`` (default) uses the vectorisable elementary
functions of :mod:`tshc.engine.fastmath` (about 1 ulp from libm); ``fast=False`` calls libm (scalar code).
Both are float64; tests hold them and the plain-Python reference together to 1e-9.

Recurrent controllers (LSTM with peepholes, GRU; ``tshc.problem.networks.RecurrentNet``), the rich reward and the
gear channel are compile-time variants of the generated kernel (:func:`get_kernel_module`'s key). A recurrent
lane keeps its state in ``hs`` (rows c and h, or h, per layer), zeroed when the lane is loaded with a rollout
(Alg. 1 step 11); ``gs`` holds the gate pre-activations.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from tshc.engine._numba_setup import WIDE_VECTORS  # noqa: F401  (must run before any @njit)
from tshc.engine.kernel_cache import call_first, kernel_module
from tshc.engine.result import EvalResult
from tshc.plants import Plant, get_plant
from tshc.problem import NET_MLP, Problem
from tshc.problem.rewards import REWARD_RICH

BLOCK = 128


PRECISIONS = ("float64", "float32")


def get_kernel_module(
    plant: Plant | str,
    feature: str,
    net: int = NET_MLP,
    rich: bool = False,
    gears: bool = False,
    precision: str = "float64",
    fast: bool = True,
    trace: bool = False,
    robust: bool = False,
    obstacles: bool = False,
):
    """The generated kernel module for this combination (:mod:`tshc.engine.codegen`; compiled once per machine and
    cached on disk, :mod:`tshc.engine.kernel_cache`). MLPs get one kernel per reward; recurrent networks one kernel
    for both (the reward chosen at run time)."""
    if precision not in PRECISIONS:
        raise ValueError(f"precision: {precision!r} is not one of {', '.join(PRECISIONS)}")
    if isinstance(plant, str):
        plant = get_plant(plant)
    rich_key = bool(rich) if net == NET_MLP else None
    return kernel_module(
        plant, feature, int(net), rich_key, bool(gears), precision, fast, trace, robust=robust, obstacles=obstacles
    )


def kernel_is_compiled(problem: Problem, precision: str = "float64", fast: bool = True) -> bool:
    """Whether this machine has compiled the rollout kernel :func:`evaluate_numba` uses for ``problem`` (then it
    loads in about a second; else the first call compiles it, tens of seconds). Compiles nothing."""
    pk = problem.pack()
    mod = get_kernel_module(
        problem.plant,
        pk.feature,
        pk.net,
        pk.reward == REWARD_RICH,
        pk.gears,
        precision,
        fast,
        robust=pk.robust is not None,
        obstacles=pk.obst is not None,
    )
    return mod.__dict__["_tshc_marker"].with_suffix(".kernel.compiled").exists()


#: refill when fewer than this fraction of a work item's lanes are alive. benchmarks/bench_refill.py --sweep: 0.9-0.98
#: are equally good; 1.0 (refill as soon as one lane ends) returns from the step loop too often, <= 0.75 wastes lanes
REFILL_BELOW = 0.95
#: prange work items per numba thread with refill: each item drains its last lanes alone, so more items cost lane
#: efficiency; prange's static schedule gives every thread the same number of items either way
ITEMS_PER_THREAD = 1


def schedule(
    n_rollouts: int,
    block: int = BLOCK,
    refill: bool = True,
    n_threads: int | None = None,
    items_per_thread: int = ITEMS_PER_THREAD,
    refill_below: float = REFILL_BELOW,
    strided: bool = True,
) -> tuple[int, int, int, int, int, int]:
    """How the kernel splits ``n_rollouts`` rollouts: ``(n_items, lanes, chunk, stride, qmax, low)``, item g
    owning rollouts ``g * chunk + i * stride``, ``0 <= i < qmax``.

    ``refill=False`` is the block kernel without refill: one item per ``block`` consecutive rollouts, run until all
    of its lanes have ended. ``refill=True``: ``items_per_thread`` items per numba thread, each with
    ``min(block, queue length)`` lanes, refilled whenever fewer than ``refill_below * lanes`` of them are alive.
    ``strided`` queues take every ``n_items``-th rollout (each item sees every candidate and task, so the items'
    total work is balanced under prange's static schedule); otherwise each item takes one contiguous range.
    """
    R = int(n_rollouts)
    if not refill:
        return -(-R // block), block, block, 1, block, 1
    if n_threads is None:
        n_threads = numba.get_num_threads()
    n_items = min(R, max(1, int(n_threads) * int(items_per_thread)))
    per = -(-R // n_items) if n_items else 1
    lanes = min(block, per)
    low = min(lanes, max(1, math.ceil(refill_below * lanes)))
    if strided:
        return n_items, lanes, 1, n_items, per, low
    return -(-R // per) if R else 0, lanes, per, 1, per, low


def evaluate_numba(
    problem: Problem,
    thetas: np.ndarray,
    fast: bool = True,
    block: int = BLOCK,
    precision: str = "float64",
    refill: bool = True,
) -> EvalResult:
    """All candidates x tasks in one kernel call. ``precision="float32"`` runs float32 lanes (about twice the
    throughput) for search; its results differ from float64 at the rounding level, so certificates are always
    re-simulated in float64. ``block``: lanes per work item (at most). ``refill=False`` runs the plain block kernel
    (each block until its slowest lane ends), for comparison; results are bitwise the same either way."""
    return evaluate_numba_stats(problem, thetas, fast=fast, block=block, precision=precision, refill=refill)[0]


def evaluate_numba_stats(
    problem: Problem,
    thetas: np.ndarray,
    fast: bool = True,
    block: int = BLOCK,
    precision: str = "float64",
    refill: bool = True,
    **schedule_kw,
) -> tuple[EvalResult, np.ndarray]:
    """:func:`evaluate_numba` plus the lane-steps (lanes x steps) each work item executed: lane efficiency is
    ``rollout_steps / lane_steps.sum()``, and ``lane_steps.max() / lane_steps.mean()`` the items' imbalance.
    ``schedule_kw`` go to :func:`schedule` (for benchmarks)."""
    if precision not in PRECISIONS:
        raise ValueError(f"precision: {precision!r} is not one of {', '.join(PRECISIONS)}")
    if not (isinstance(block, (int, np.integer)) and 1 <= block <= 65536):
        raise ValueError(f"block: {block!r} must be an integer in [1, 65536]")
    FT = np.float32 if precision == "float32" else np.float64
    pk = problem.pack()
    plant = problem.plant
    n, T = thetas.shape[0], problem.n_tasks
    R = n * T
    n_items, lanes, chunk, stride, qmax, low = schedule(R, int(block), refill, **schedule_kw)
    o_solved = np.zeros(R, dtype=np.bool_)
    o_steps = np.zeros(R, dtype=np.int64)
    o_path = np.zeros(R)
    o_ret = np.zeros(R)
    o_final = np.zeros((R, plant.n_state))
    o_lane_steps = np.zeros(n_items, dtype=np.int64)
    rich = pk.reward == REWARD_RICH
    robust = pk.robust is not None  # perturbed tasks: the robust variant (tshc.engine.codegen.ROBUST_DOC)
    if robust and precision != "float64":
        raise ValueError(f"precision: tasks with a perturbation are simulated in float64 only, not {precision!r}")
    mod = get_kernel_module(
        plant, pk.feature, pk.net, rich, pk.gears, precision, fast, robust=robust, obstacles=pk.obst is not None
    )
    call_first(
        mod,
        "kernel",
        (
            np.ascontiguousarray(thetas, dtype=FT),
            *_task_args(pk, FT, rich),
            *(_robust_args(pk) if robust else ()),
            lanes,
            chunk,
            stride,
            qmax,
            low,
            o_solved,
            o_steps,
            o_path,
            o_ret,
            o_final,
            o_lane_steps,
        ),
    )
    res = EvalResult(
        solved=o_solved.reshape(n, T),
        steps=o_steps.reshape(n, T),
        path=o_path.reshape(n, T),
        ret=o_ret.reshape(n, T),
        final_state=o_final.reshape(n, T, plant.n_state),
    )
    return res, o_lane_steps


def _task_args(pk, FT, rich: bool) -> tuple:
    """The kernel arguments after the thetas and before the schedule, in the lane type."""
    IT = np.int32 if FT is np.float32 else np.int64
    obst = () if pk.obst is None else (*pk.obst, pk.body)  # float64 geometry whatever the lane type
    return (
        pk.layers,
        pk.mp.astype(FT),
        pk.fscale.astype(FT),
        pk.start.astype(FT),
        pk.goal.astype(FT),
        np.ascontiguousarray(pk.tol.astype(FT)),
        pk.t_max.astype(IT),
        pk.t_goal.astype(IT),
        np.ascontiguousarray(pk.workspace.astype(FT)),
        *obst,
        pk.n_state,
        pk.n_scratch,
        np.append(pk.rich, 1.0 if rich else 0.0).astype(FT),
    )


def _robust_args(pk) -> tuple:
    """The robust kernel's per-task perturbation arrays (``Packed.robust``), after the task arguments."""
    r = pk.robust
    return (
        np.ascontiguousarray(r.mp, dtype=np.float64),
        np.ascontiguousarray(r.delay, dtype=np.int64),
        np.ascontiguousarray(r.noise, dtype=np.float64),
        np.ascontiguousarray(r.noise_dist, dtype=np.int64),
        np.ascontiguousarray(r.noise_key, dtype=np.uint64),
    )


def trace_numba(problem: Problem, theta: np.ndarray, precision: str = "float64") -> tuple[np.ndarray, ...]:
    """One candidate on every task with the kernel's own arithmetic, recording every step: ``(states [t+1,
    n_state, T], controls [t, n_control, T], steps [T], solved [T], path [T])``, ``t`` the longest task's steps."""
    FT = np.float32 if precision == "float32" else np.float64
    pk = problem.pack()
    if pk.robust is not None:
        raise ValueError("trace: tasks with a perturbation have no trace kernel; use tshc.engine.reference.rollout")
    plant = problem.plant
    T, t_max = problem.n_tasks, int(pk.t_max.max())
    rich = pk.reward == REWARD_RICH
    mod = get_kernel_module(
        plant, pk.feature, pk.net, rich, pk.gears, precision, True, trace=True, obstacles=pk.obst is not None
    )
    o_states = np.zeros((t_max + 1, plant.n_state, T), dtype=FT)
    o_controls = np.zeros((t_max, plant.n_control, T), dtype=FT)
    o_steps = np.zeros(T, dtype=np.int64)
    o_solved = np.zeros(T, dtype=np.bool_)
    o_path = np.zeros(T, dtype=FT)
    th = np.ascontiguousarray(np.asarray(theta, dtype=FT).reshape(-1))
    call_first(mod, "trace", (th, *_task_args(pk, FT, rich), o_states, o_controls, o_steps, o_solved, o_path))
    n = int(o_steps.max()) if T else 0
    return o_states[: n + 1], o_controls[:n], o_steps, o_solved, o_path
