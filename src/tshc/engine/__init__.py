"""Rollout engine: evaluate a batch of parameter vectors on every task of a problem (Alg. 1 steps 7-22).

Whatever the backend, the answer is the per-candidate x per-task result matrices (evojax-style), not sums:
Algorithm 1 needs N_i, P_i and J_i, and the controller file needs each task's result.
"""

from __future__ import annotations

import numpy as np

from tshc.engine.result import EvalResult
from tshc.problem import Problem

BACKENDS = ("numba", "python", "ray")


def evaluate(problem: Problem, thetas: np.ndarray, backend: str = "numba", precision: str = "float64") -> EvalResult:
    """Simulate every candidate ``thetas[i]`` on every task.

    The numba kernel (generated from the plant's own functions) runs at either precision: ``float64`` (default)
    is what certificates use; ``float32`` is a faster search mode whose winners must be re-simulated in float64
    (the controller file always is). The ``python`` backend (libm, float64 only) is the independent reference. The
    ``ray`` backend (extra ``tshc[ray]``) splits the batch over Ray workers running the numba kernel, bitwise equal
    to ``numba`` (``tshc.engine.ray_backend``; a local Ray is started when none is initialised).
    """
    thetas = np.ascontiguousarray(np.atleast_2d(np.asarray(thetas, dtype=np.float64)))
    if thetas.shape[1] != problem.n_params:
        raise ValueError(
            f"thetas: each candidate needs {problem.n_params} parameters for network "
            f"{list(problem.network.layers)}, got {thetas.shape[1]}"
        )
    if problem.has_obstacles and backend == "ray":
        raise ValueError(f"backend: {backend!r} has no obstacle test; tasks with obstacles use numba or python")
    if backend == "numba":
        from tshc.engine.numba_cpu import evaluate_numba

        return evaluate_numba(problem, thetas, precision=precision)
    if backend == "ray":
        try:
            from tshc.engine.ray_backend import evaluate_ray
        except ImportError as e:
            raise ValueError(f"backend: 'ray' needs the ray extra (pip install 'tshc[ray]'): {e}") from None
        return evaluate_ray(problem, thetas, precision=precision)
    if backend == "python":
        if precision != "float64":
            raise ValueError("precision: the python backend is float64 only")
        from tshc.engine.reference import reference_rollout

        rows = [[reference_rollout(problem, th, k) for k in range(problem.n_tasks)] for th in thetas]
        return EvalResult(
            solved=np.array([[r["solved"] for r in row] for row in rows], dtype=bool),
            steps=np.array([[r["steps"] for r in row] for row in rows], dtype=np.int64),
            path=np.array([[r["path_length"] for r in row] for row in rows]),
            ret=np.array([[r["ret"] for r in row] for row in rows]),
            final_state=np.array([[r["final_state"] for r in row] for row in rows]),
        )
    raise ValueError(f"backend: {backend!r} is not one of {', '.join(BACKENDS)}")


def trajectories(problem: Problem, theta: np.ndarray, precision: str = "float64") -> list[dict]:
    """The closed-loop trajectory of ``theta`` on every task, with the engine's own arithmetic (bit for bit the
    rollouts :func:`evaluate` scores), for figures and analysis; every plant goes through the generated kernel's
    trace variant.

    One dict per task: ``states`` [steps+1, n_state] (start first), ``controls`` [steps, n_control] (the applied
    controls, in the plant's channel order), ``solved``, ``steps``, ``path_length``.
    """
    if any(t.perturbation is not None for t in problem.tasks):  # perturbed instances: the plain-Python reference
        from tshc.engine.reference import rollout

        if precision != "float64":
            raise ValueError(f"precision: tasks with a perturbation are simulated in float64 only, not {precision!r}")
        th = np.asarray(theta, dtype=np.float64).reshape(-1)
        rows = [rollout(problem, th, k, record=True) for k in range(problem.n_tasks)]
        return [
            {
                "states": r["states"],
                "controls": r["controls"],
                "solved": r["solved"],
                "steps": r["steps"],
                "path_length": r["path_length"],
            }
            for r in rows
        ]
    from tshc.engine.numba_cpu import trace_numba

    states, controls, steps, solved, path = trace_numba(problem, theta, precision)
    out = []
    for k in range(problem.n_tasks):
        n_k = int(steps[k])
        out.append(
            {
                "states": states[: n_k + 1, :, k].astype(np.float64),
                "controls": controls[:n_k, :, k].astype(np.float64),
                "solved": bool(solved[k]),
                "steps": n_k,
                "path_length": float(path[k]),
            }
        )
    return out


def clearances(problem: Problem, theta: np.ndarray) -> list[float | None]:
    """Per task: the smallest footprint-obstacle distance along ``theta``'s closed-loop trajectory (semantics §10;
    ``None`` for a task without obstacles), from the kernel's own trace."""
    from tshc.problem.geometry import trajectory_clearance

    if not problem.has_obstacles:
        return [None] * problem.n_tasks
    pk = problem.pack()
    pose = problem.plant.pose_states
    assert pose is not None and pk.obst is not None and pk.body is not None  # obstacles need a footprint
    ix, iy, ip = (problem.plant.states.index(s) for s in pose)
    out: list[float | None] = []
    for k, tr in enumerate(trajectories(problem, theta)):
        if not problem.tasks[k].obstacles:
            out.append(None)
            continue
        out.append(trajectory_clearance(tr["states"][:, [ix, iy, ip]], k, pk.obst, pk.body))
    return out
