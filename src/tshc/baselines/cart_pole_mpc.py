"""Nonlinear MPC on the cart-pole (semantics §7): swing-up and stabilise with one controller, beside the energy
swing-up + LQR of :mod:`tshc.baselines.lqr` and the Experiment 2 network (needs ``pip install 'tshc[compare]'``;
acados in its own environment, :mod:`tshc.baselines.acados_mpc`).

Prediction model: the plant's explicit Euler step (the plant module's ``step``) without the Coulomb cart
friction ``mu_c sgn(x_dot)`` (0.0005 N, not differentiable at rest; the LQR design leaves it out too), the force
held over ``N`` move-blocked intervals of ``m`` plant steps (``substeps`` plant steps merged into one Euler step).
Bounds: the force limits on every interval, ``|x| <= x_max`` (inside the track) at every node after the first.

Cost, with ``2 (1 - cos theta)`` for the pole angle (0 upright, smooth and 2 pi periodic):
``sum_{k=1..N} q_k [w_x x_k^2 + w_xd x_dot_k^2 + w_theta 2 (1 - cos theta_k) + w_thetad theta_dot_k^2]
+ w_force sum_k (F_k / F_s)^2``, ``q_k = 1`` on the stages and ``q_N = terminal``, ``F_s`` the force limit;
acados solves the same cost as nonlinear least squares (``(cos theta - 1)^2 + sin^2 theta = 2 (1 - cos theta)``).

Closed loop (:func:`run_task`): every ``solve_every`` plant steps the OCP is solved from the measured state and the
plan's first force is applied (clipped to the limits) until the next solve; the plant runs with its own step
(Coulomb friction included), crash test (the track) and goal test (``|wrap(theta)| <= angle`` for ``t_goal``
consecutive steps), as :func:`tshc.baselines.lqr.run_task`. Warm start as :mod:`tshc.baselines.mpc`; the first solve
of an episode is cold from each of :data:`INITIAL_GUESSES` and keeps the cheapest local optimum (hanging at rest
with no force is a stationary point of the cost).
"""

from __future__ import annotations

import math
import time
from dataclasses import asdict, dataclass
from typing import Any

import casadi as ca
import numpy as np

from tshc.baselines import cart_pole_advance
from tshc.baselines.mpc import SOLVERS, MPCSession
from tshc.plants import cartpole as cp
from tshc.problem.tasks import Task

#: first-solve initial guesses: a constant force, as a fraction of the limit, over the first interval; none after
INITIAL_GUESSES = (1.0, -1.0, 0.5, -0.5)


@dataclass(frozen=True)
class CartPoleMPCConfig:
    """Horizon, cost and solver options (defaults: docs/experiments.md, "What compare runs")."""

    n_intervals: int = 20  # N
    steps_per_interval: int = 5  # m: plant steps per interval (0.1 s at ts = 0.02 s; horizon N m ts = 2 s)
    substeps: int = 1  # plant steps per Euler step of the prediction (1: the plant's own ts)
    w_x: float = 1.0  # 1/m^2
    w_xd: float = 0.1  # s^2/m^2
    w_theta: float = 10.0  # on 2 (1 - cos theta)
    w_thetad: float = 0.1  # s^2/rad^2
    w_force: float = 0.01  # on (F / F_s)^2
    terminal: float = 10.0  # weight of the last node relative to a stage
    x_max: float = 2.0  # m: node bound on |x| (the track ends at 2.4 m)
    solve_every: int = 1  # plant steps between solves
    max_iter: int = 100
    tol: float = 1e-6
    first_max_iter: int = 500
    solver: str = "ipopt"
    qp_iter_max: int = 100

    def __post_init__(self) -> None:
        if self.solver not in SOLVERS:
            raise ValueError(f"cart_pole_mpc.solver: {self.solver!r} must be one of {', '.join(SOLVERS)}")
        for name in (
            "n_intervals",
            "steps_per_interval",
            "substeps",
            "solve_every",
            "max_iter",
            "first_max_iter",
            "qp_iter_max",
        ):
            v = getattr(self, name)
            if not (isinstance(v, int) and v >= 1):
                raise ValueError(f"cart_pole_mpc.{name}: {v!r} must be an integer >= 1")
        if self.steps_per_interval % self.substeps:
            raise ValueError(
                f"cart_pole_mpc.steps_per_interval: {self.steps_per_interval} must be a multiple of "
                f"cart_pole_mpc.substeps = {self.substeps}"
            )
        for name in ("w_x", "w_xd", "w_theta", "w_thetad", "w_force", "terminal", "x_max", "tol"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise ValueError(f"cart_pole_mpc.{name}: {v!r} must be a finite number > 0")

    def to_dict(self) -> dict:
        return asdict(self)


def interval_map(p: cp.CartPoleParams, m: int, substeps: int = 1) -> ca.Function:
    """``(z, F) -> z'``: ``m`` plant steps with the force held, the Coulomb cart friction left out (module doc)."""
    z = ca.SX.sym("z", 4)
    u = ca.SX.sym("u", 1)
    x, xd, th, thd = z[0], z[1], z[2], z[3]
    h = p.ts * substeps
    mt = p.mass_cart + p.mass_pole
    mpl = p.mass_pole * p.half_length
    for _ in range(m // substeps):
        sth, cth = ca.sin(th), ca.cos(th)
        thdd = (p.gravity * sth + cth * (-u[0] - mpl * thd * thd * sth) / mt - p.friction_pole * thd / mpl) / (
            p.half_length * (4.0 / 3.0 - p.mass_pole * cth * cth / mt)
        )
        xdd = (u[0] + mpl * (thd * thd * sth - thdd * cth)) / mt
        x, xd, th, thd = x + h * xd, xd + h * xdd, th + h * thd, thd + h * thdd
    return ca.Function("F", [z, u], [ca.vertcat(x, xd, th, thd)])


class CartPoleMPC(MPCSession):
    """The OCP built once per (design parameters, config); :meth:`solve` gives the force from a measured state.
    Solvers and layouts as :class:`tshc.baselines.mpc.BicycleMPC`."""

    def __init__(
        self, params: cp.CartPoleParams, config: CartPoleMPCConfig | None = None, acados_python: str | None = None
    ) -> None:
        self.params, self.config = params, config or CartPoleMPCConfig()
        c = self.config
        N, m = c.n_intervals, c.steps_per_interval
        self.N, self.m = N, m
        self.Fk = interval_map(params, m, c.substeps)
        self.f_s = max(-params.force_min, params.force_max)
        self._warm: dict[str, Any] | None = None
        self.reseeds = 0
        self._acados: Any = None
        self._ix = np.array([[5 * k + i for i in range(4)] for k in range(N + 1)])
        self._iu = np.array([[5 * k + 4] for k in range(N)])
        n_w = 5 * N + 4
        inf = math.inf
        self.lbx, self.ubx = np.empty(n_w), np.empty(n_w)
        self.lbx[self._ix], self.ubx[self._ix] = [-c.x_max, -inf, -inf, -inf], [c.x_max, inf, inf, inf]
        self.lbx[self._ix[0]], self.ubx[self._ix[0]] = -inf, inf  # the measured state is fixed by a constraint
        self.lbx[self._iu], self.ubx[self._iu] = params.force_min, params.force_max
        self.n_g = 4 * (N + 1)
        if c.solver == "acados":
            self._build_acados(acados_python)
            return
        Z = ca.SX.sym("Z", 4, N + 1)
        U = ca.SX.sym("U", 1, N)
        P = ca.SX.sym("P", 4)
        g_list = []
        J: Any = 0
        for k in range(N):
            g_list.append(Z[:, k + 1] - self.Fk(Z[:, k], U[:, k]))
            if k == 0:
                g_list.append(Z[:, 0] - P)
            q = c.terminal if k == N - 1 else 1.0
            zk = Z[:, k + 1]
            J += q * (
                c.w_x * zk[0] ** 2
                + c.w_xd * zk[1] ** 2
                + c.w_theta * 2.0 * (1.0 - ca.cos(zk[2]))
                + c.w_thetad * zk[3] ** 2
            )
            J += c.w_force * (U[0, k] / self.f_s) ** 2
        w = ca.vertcat(*[ca.vertcat(Z[:, k], U[:, k]) for k in range(N)], Z[:, N])
        nlp = {"x": w, "p": P, "f": J, "g": ca.vertcat(*g_list)}
        from tshc.baselines.mpc import solver_options

        warm, cold = solver_options(c, self.n_g)  # type: ignore[arg-type]
        self.solver = ca.nlpsol("cp_mpc", c.solver, nlp, warm)
        self.cold_solver = ca.nlpsol("cp_mpc_cold", c.solver, nlp, cold)

    def _build_acados(self, python: str | None) -> None:
        from tshc.baselines.acados_mpc import AcadosClient, acados_python, acados_status

        python = acados_python(python)
        ok, why = acados_status(python)
        if not ok:
            raise RuntimeError(why)
        assert python is not None
        p, c = self.params, self.config
        spec = {
            "n_intervals": c.n_intervals,
            "steps_per_interval": c.steps_per_interval,
            "substeps": c.substeps,
            "horizon_s": c.n_intervals * c.steps_per_interval * p.ts,
            "w_state": [c.w_x, c.w_xd, c.w_theta, c.w_theta, c.w_thetad],
            "w_rate": [c.w_force],
            "terminal": c.terminal,
            "lbu": [p.force_min],
            "ubu": [p.force_max],
            "idxbx": [0],
            "lbx": [-c.x_max],
            "ubx": [c.x_max],
            "max_iter": c.first_max_iter,
            "qp_iter_max": c.qp_iter_max,
            "levenberg_marquardt": 0.0,
            "tol": c.tol,
        }
        self._acados = AcadosClient(python)
        try:
            self.acados_build = self._acados.request(
                cmd="build", plant="cart_pole", params=p.to_dict(), config=spec, dir=str(self._acados.dir / "ocp")
            )
        except BaseException:
            self.close()
            raise
        self.acados_version = why

    def _guess(self, z0: np.ndarray, frac: float) -> np.ndarray:
        Z = [np.array(z0, dtype=float)]
        U = []
        for k in range(self.N):
            u = np.array([frac * self.f_s if k == 0 else 0.0])
            U.append(u)
            Z.append(np.array(self.Fk(Z[-1], u)).ravel())
        out = np.empty(5 * self.N + 4)
        out[self._ix], out[self._iu] = np.array(Z), np.array(U)
        return out

    def solve(self, z0) -> tuple[float, dict]:
        """The force of the optimal plan from ``z0 = (x, x_dot, theta, theta_dot)`` and solver facts (as
        :meth:`tshc.baselines.mpc.BicycleMPC.solve`)."""
        z0 = np.asarray(z0, dtype=float)
        if self._acados is not None:
            return self._solve_acados(z0)
        if self._warm is None:
            best: Any = None
            for frac in INITIAL_GUESSES:
                r = self.cold_solver(x0=self._guess(z0, frac), p=z0, lbx=self.lbx, ubx=self.ubx, lbg=0.0, ubg=0.0)
                ok = self.cold_solver.stats()["success"]
                f = float(r["f"])
                if best is None or (ok, -f) > (best[1], -best[2]):
                    best = (r, ok, f, self.cold_solver.stats())
            r, _, _, stats = best
        else:
            w0 = self._warm
            r = self.solver(
                x0=w0["x"], lam_x0=w0["lam_x"], lam_g0=w0["lam_g"], p=z0, lbx=self.lbx, ubx=self.ubx, lbg=0.0, ubg=0.0
            )
            stats = self.solver.stats()
        self._warm = {"x": r["x"], "lam_x": r["lam_x"], "lam_g": r["lam_g"]}
        x = np.array(r["x"]).ravel()
        info = {"status": str(stats["return_status"]), "success": bool(stats["success"])}
        info["iter"] = int(stats["iter_count"])
        info["cost"] = float(r["f"])
        return float(x[self._iu[0, 0]]), info

    def _acados_solve(self, kind: str, z0: np.ndarray, w0: np.ndarray | None) -> dict:
        req: dict[str, Any] = {"solver": kind, "x0": z0.tolist(), "yref": [0.0] * 5, "trajectory": True}
        if w0 is not None:
            req["init"] = {"x": w0[self._ix].tolist(), "u": w0[self._iu].tolist()}
        r = self._acados.request(cmd="solve", **req)
        w = np.empty(5 * self.N + 4)
        w[self._ix], w[self._iu] = np.asarray(r["x"]), np.asarray(r["u"])
        r["w"] = w
        return r

    def _solve_acados(self, z0: np.ndarray) -> tuple[float, dict]:
        solve_s = 0.0
        r: dict | None = None
        if self._warm is not None:
            r = self._acados_solve("rti", z0, None)
            solve_s += r["solve_s"]
            if not r["finite"]:
                self._warm, r = None, None
                self.reseeds += 1
        if r is None:
            best: Any = None
            for frac in INITIAL_GUESSES:
                q = self._acados_solve("sqp", z0, self._guess(z0, frac))
                solve_s += q["solve_s"]
                ok = q["status"] == 0 and q["finite"]
                if best is None or (ok, -q["cost"]) > (best[1], -best[0]["cost"]):
                    best = (q, ok)
            r = best[0]
            w = r["w"]
            self._acados.request(cmd="set", solver="rti", x=w[self._ix].tolist(), u=w[self._iu].tolist())
        assert r is not None
        self._warm = {"x": r["w"], "key": np.frombuffer(bytes.fromhex(r["key"]), dtype=np.uint8)}
        info = {"status": str(r["status"]), "success": r["status"] == 0, "iter": int(r["iter"]), "cost": r["cost"]}
        info["solve_s"] = solve_s
        return float(r["w"][self._iu[0, 0]]), info


def run_task(mpc: CartPoleMPC, task: Task, plant: cp.CartPoleParams | None = None, record: bool = False) -> dict:
    """Closed loop of ``mpc`` on ``plant`` (default: the design parameters; a perturbed cart-pole is another
    record) with the plant's step, crash and goal tests (module doc). Returns solved, crashed, steps, final state,
    the solve times [s] (acados: the server's) and the solver statuses."""
    plant = plant or mpc.params
    mpc.reset()
    z = tuple(float(v) for v in task.start)
    tol = task.tolerance["angle"]
    run, solved, crashed, steps = 0, False, False, 0
    times: list[float] = []
    calls: list[float] = []
    statuses: dict[str, int] = {}
    iters: list[int] = []
    states = [z]
    f = 0.0
    every = mpc.config.solve_every
    for t in range(task.t_max):
        if t % every == 0:
            t0 = time.perf_counter()
            f, info = mpc.solve(z)
            t1 = time.perf_counter()
            times.append(info.get("solve_s", t1 - t0))
            calls.append(t1 - t0)
            statuses[info["status"]] = statuses.get(info["status"], 0) + 1
            iters.append(info["iter"])
        force = min(max(f, plant.force_min), plant.force_max)
        z, run, crashed = cart_pole_advance(z, force, plant, tol, run)
        steps += 1
        if record:
            states.append(z)
        if crashed:
            break
        if run >= task.t_goal:
            solved = True
            break
    out = {
        "solved": solved,
        "crashed": crashed,
        "steps": steps,
        "final_state": list(z),
        "solve_times_s": times,
        "call_times_s": calls,
        "solver_status": statuses,
        "iter_median": float(np.median(iters)) if iters else None,
        "iter_max": int(max(iters)) if iters else None,
        "reseeds": mpc.reseeds,
    }
    if record:
        out["states"] = np.array(states)
    return out
