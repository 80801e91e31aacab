"""Nonlinear MPC on the kinematic bicycle: the online controller a user would pick instead of a TSHC network (needs
``pip install 'tshc[compare]'``), solved by IPOPT or Fatrop through CasADi, or by acados SQP-RTI
(:mod:`tshc.baselines.acados_mpc`, its own environment); one NLP, the same for every solver.

Prediction model: the plant of semantics §1-2 with the speed and steering *rates* ``(a_k, w_k)`` as decision
variables, held over ``N`` move-blocked intervals of ``m`` plant steps each. Inside an interval the state
advances by the plant's explicit Euler step: ``v <- v + h a``, ``delta <- delta + h w``, then ``x, y, psi`` with the
new ``v, delta`` exactly as :func:`tshc.plants.bicycle.step`, with ``h = substeps ts`` (``substeps = 1``: the
plant itself, step for step; the default 10 predicts with 0.1 s Euler steps, ten times cheaper, and the closed
loop corrects the small discretisation error). Rates inside ``[dv_min, dv_max] x [ddelta_min, ddelta_max]`` and
node bounds ``v in [lo_v, hi_v]`` (the absolute limits intersected with a constant-margin VVC box),
``delta in [delta_min, delta_max]`` keep every planned control inside the plant's actuator windows (the ramps are
linear, so bounds at the nodes bound every step).

Closed loop (:func:`run_task`): every ``solve_every`` plant steps the NLP is solved from the measured state and the
applied steering, and the plan's first rates are applied, one plant step at a time, until the next solve (each
applied control is clipped to the plant's window, a no-op up to rounding). The plant runs with
:mod:`tshc.plants.bicycle`'s step and the task's goal test (eq. 1, ``t_goal`` consecutive flags), as a TSHC
controller is scored.

Cost (goal ``g``, heading error through ``1 - cos`` so that it is smooth and 2 pi periodic):
``sum_{k=1..N} q_k [w_pos |p_k - p_g|^2 + w_heading 2 (1 - cos(psi_k - psi_g)) + w_speed (v_k - v_g)^2]
+ w_rate sum_k (a_k^2 / a_s^2 + w_k^2 / w_s^2)``, ``q_k = 1`` on the stages and ``q_N = terminal`` at the end,
``a_s, w_s`` the rate limits. Warm start: the previous solve's primal and dual solution (IPOPT's warm-start
options; Fatrop takes the primal one; acados SQP-RTI does one Gauss-Newton SQP iteration from its previous
iterate per solve); the first solve of an episode is cold from each of :data:`INITIAL_GUESSES` (a constant
steering rate to one side, forward or reverse; acados: full SQP) and keeps the cheapest local optimum, because
the all-zero plan is a stationary point (at v = 0 steering does not move the heading). For the same reason a
solve that finds the car standing outside the goal with a plan that keeps it standing (every planned node speed
below 1e-3 m/s) is cold again from the same guesses (``reseeds`` counts them); the closed loop stops at the goal,
so this only happens short of it.
"""

from __future__ import annotations

import math
import time
from dataclasses import asdict, dataclass
from typing import Any, Self

import casadi as ca
import numpy as np

from tshc.engine.reference import measured
from tshc.plants.bicycle import PLANT, BicycleParams
from tshc.plants.bicycle import goal as plant_goal
from tshc.plants.bicycle import path as plant_path
from tshc.plants.bicycle import step as plant_step
from tshc.problem.constraints import VVC, clip, rate_window, vvc_bounds
from tshc.problem.tasks import Task

#: the solvers of :class:`BicycleMPC` (``MPCConfig.solver``): IPOPT and Fatrop through CasADi, acados SQP-RTI
SOLVERS = ("ipopt", "fatrop", "acados")

#: first-solve initial guesses: (speed rate as a fraction of the limit, steering rate as a fraction of the limit)
INITIAL_GUESSES = ((1.0, 1.0), (1.0, -1.0), (-1.0, 1.0), (-1.0, -1.0))


@dataclass(frozen=True)
class MPCConfig:
    """Horizon, cost and solver options (defaults: docs/experiments.md, "What compare runs")."""

    n_intervals: int = 24  # N: move-blocked intervals
    steps_per_interval: int = 50  # m: plant steps per interval (0.5 s at ts = 0.01 s; horizon N m ts = 12 s)
    w_pos: float = 1.0  # 1/m^2
    w_heading: float = 200.0  # on 2 (1 - cos e), ~ e^2 [1/rad^2]; ~ (eps_d / eps_psi)^2 w_pos
    w_speed: float = 1.0  # s^2/m^2
    terminal: float = 500.0  # weight of the last node relative to a stage
    w_rate: float = 1e-3  # on the rates scaled by their limits
    substeps: int = 10  # plant steps per Euler step of the prediction (1: the plant's own ts, exact)
    solve_every: int = 10  # plant steps between solves; in between the plan's first rates are held
    max_iter: int = 100  # iterations per warm solve (IPOPT, Fatrop; acados SQP-RTI: always 1)
    tol: float = 1e-6  # convergence tolerance
    first_max_iter: int = 500  # iterations of each first (cold) solve (acados: full SQP iterations)
    solver: str = "ipopt"  # one of SOLVERS
    qp_iter_max: int = 100  # acados: HPIPM iterations per QP

    def __post_init__(self) -> None:
        if self.solver not in SOLVERS:
            raise ValueError(f"mpc.solver: {self.solver!r} must be one of {', '.join(SOLVERS)}")
        names = ("n_intervals", "steps_per_interval", "substeps", "solve_every", "max_iter", "first_max_iter")
        for name in (*names, "qp_iter_max"):
            v = getattr(self, name)
            if not (isinstance(v, int) and v >= 1):
                raise ValueError(f"mpc.{name}: {v!r} must be an integer >= 1")
        if self.solve_every > self.steps_per_interval:
            raise ValueError(
                f"mpc.solve_every: {self.solve_every} must be <= mpc.steps_per_interval = {self.steps_per_interval}"
            )
        for name in ("w_pos", "w_heading", "w_speed", "terminal", "w_rate", "tol"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise ValueError(f"mpc.{name}: {v!r} must be a finite number > 0")

    def to_dict(self) -> dict:
        return asdict(self)


def speed_box(params: BicycleParams, vvc: VVC, v_goal: float) -> tuple[float, float]:
    """The speed bounds the controller must respect: absolute limits intersected with the VVC's (constant margin
    or none; the spatial VVC's bounds depend on the distance to the goal and are refused)."""
    if vvc.kind == "spatial":
        raise ValueError("vvc.kind: the MPC baseline supports 'none' and 'constant_margin', not 'spatial'")
    lo, hi = vvc_bounds(vvc, params.v_min, params.v_max, v_goal, 0.0)
    return max(lo, params.v_min), min(hi, params.v_max)


def interval_map(params: BicycleParams, m: int, substeps: int = 1) -> ca.Function:
    """``(s, u) -> s'``: ``m`` plant steps (semantics §2 steps 5-6) with the rates ``u = (a, w)`` held;
    ``s = (x, y, psi, v, delta)``. ``substeps`` > 1 merges that many plant steps into one Euler step of
    ``substeps ts`` (a coarser prediction; ``m`` must be a multiple)."""
    if m % substeps:
        raise ValueError(f"mpc.steps_per_interval: {m} must be a multiple of mpc.substeps = {substeps}")
    s = ca.SX.sym("s", 5)
    u = ca.SX.sym("u", 2)
    x, y, psi, v, d = s[0], s[1], s[2], s[3], s[4]
    ts, L = params.ts * substeps, params.wheelbase
    for _ in range(m // substeps):
        v = v + ts * u[0]
        d = d + ts * u[1]
        x, y, psi = x + ts * v * ca.cos(psi), y + ts * v * ca.sin(psi), psi + ts / L * v * ca.tan(d)
    return ca.Function("F", [s, u], [ca.vertcat(x, y, psi, v, d)])


class MPCSession:
    """What every MPC baseline shares around its solver: the warm start of the episode (``_warm``, a dict of
    arrays, None before the first solve), the cold-start count ``reseeds`` and an acados server (``_acados``,
    None for the CasADi solvers) stopped by :meth:`close` or at the end of a ``with`` block."""

    _warm: dict | None
    _acados: Any
    reseeds: int

    def close(self) -> None:
        """Stop the acados server (nothing to do for the CasADi solvers)."""
        if self._acados is not None:
            self._acados.close()
            self._acados = None

    def __enter__(self) -> Self:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def reset(self) -> None:
        """Forget the warm start (a new episode)."""
        self._warm = None
        self.reseeds = 0

    def warm_key(self) -> tuple[bytes, ...] | None:
        """The warm start's bytes (None before the first solve of an episode): equal keys at equal measured
        states mean the next solve repeats the last one."""
        if self._warm is None:
            return None
        return tuple(np.asarray(v).tobytes() for v in self._warm.values())


class BicycleMPC(MPCSession):
    """One NLP (multiple shooting over the move-blocked intervals) built once per (params, VVC, goal speed,
    config); :meth:`solve` gives the rates to apply from a measured state. ``config.solver`` picks the solver:
    IPOPT or Fatrop through CasADi (the same NLP; Fatrop needs its variables stage by stage,
    ``(s_0, u_0, s_1, ..., s_N)``, and the gap-closing constraints as ``s_{k+1} - F(s_k, u_k)``, IPOPT keeps the
    states, then the rates), or acados SQP-RTI (:mod:`tshc.baselines.acados_mpc`, the same OCP as nonlinear least
    squares; ``acados_python`` names the Python of the acados installation, default the environment variable
    ``TSHC_ACADOS_PYTHON``). Call :meth:`close` (or use ``with``) to stop an acados server."""

    def __init__(
        self,
        params: BicycleParams,
        vvc: VVC,
        v_goal: float,
        config: MPCConfig | None = None,
        acados_python: str | None = None,
    ) -> None:
        self.params, self.vvc, self.config = params, vvc, config or MPCConfig()
        c = self.config
        N, m = c.n_intervals, c.steps_per_interval
        self.v_lo, self.v_hi = speed_box(params, vvc, v_goal)
        Fk = interval_map(params, m, c.substeps)
        self.N, self.m = N, m
        self.Fk = Fk
        self._warm: dict[str, Any] | None = None
        self.reseeds = 0
        self._acados: Any = None
        a_s = max(-params.dv_min, params.dv_max)
        w_s = max(-params.ddelta_min, params.ddelta_max)
        inf = math.inf
        s_lo = [-inf, -inf, -inf, self.v_lo, params.delta_min]
        s_hi = [inf, inf, inf, self.v_hi, params.delta_max]
        u_lo, u_hi = [params.dv_min, params.ddelta_min], [params.dv_max, params.ddelta_max]
        stagewise = c.solver != "ipopt"
        # where node k's state and interval k's rates lie in the decision vector
        if stagewise:
            self._ix = np.array([[7 * k + i for i in range(5)] for k in range(N + 1)])
            self._iu = np.array([[7 * k + 5 + i for i in range(2)] for k in range(N)])
        else:
            self._ix = np.array([[5 * k + i for i in range(5)] for k in range(N + 1)])
            self._iu = np.array([[5 * (N + 1) + 2 * k + i for i in range(2)] for k in range(N)])
        n_w = 7 * N + 5
        self.lbx, self.ubx = np.empty(n_w), np.empty(n_w)
        self.lbx[self._ix], self.ubx[self._ix] = s_lo, s_hi
        self.lbx[self._iu], self.ubx[self._iu] = u_lo, u_hi
        self.n_g = 5 * (N + 1)
        if c.solver == "acados":
            self._build_acados(acados_python, a_s, w_s)
            return
        S = ca.SX.sym("S", 5, N + 1)
        U = ca.SX.sym("U", 2, N)
        P = ca.SX.sym("P", 5 + 4)  # measured state (x, y, psi, v, delta_prev), goal (x, y, psi, v)
        g_list = [] if stagewise else [S[:, 0] - P[0:5]]
        J: Any = 0
        for k in range(N):
            if stagewise:
                g_list.append(S[:, k + 1] - Fk(S[:, k], U[:, k]))
                if k == 0:
                    g_list.append(S[:, 0] - P[0:5])
            else:
                g_list.append(Fk(S[:, k], U[:, k]) - S[:, k + 1])
            q = c.terminal if k == N - 1 else 1.0
            sk = S[:, k + 1]
            e_p = (sk[0] - P[5]) ** 2 + (sk[1] - P[6]) ** 2
            e_psi = 2.0 * (1.0 - ca.cos(sk[2] - P[7]))
            e_v = (sk[3] - P[8]) ** 2
            J += q * (c.w_pos * e_p + c.w_heading * e_psi + c.w_speed * e_v)
            J += c.w_rate * ((U[0, k] / a_s) ** 2 + (U[1, k] / w_s) ** 2)
        if stagewise:
            w = ca.vertcat(*[ca.vertcat(S[:, k], U[:, k]) for k in range(N)], S[:, N])
        else:
            w = ca.veccat(S, U)
        nlp = {"x": w, "p": P, "f": J, "g": ca.vertcat(*g_list)}
        warm, cold = solver_options(c, self.n_g)
        self.solver = ca.nlpsol("mpc", c.solver, nlp, warm)
        self.cold_solver = ca.nlpsol("mpc_cold", c.solver, nlp, cold)

    # ------------------------------------------------------------------------------------------ acados
    def _build_acados(self, python: str | None, a_s: float, w_s: float) -> None:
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
            "w_state": [c.w_pos, c.w_pos, c.w_heading, c.w_heading, c.w_speed],
            "w_rate": [c.w_rate, c.w_rate],
            "terminal": c.terminal,
            "lbu": [p.dv_min, p.ddelta_min],
            "ubu": [p.dv_max, p.ddelta_max],
            "idxbx": [3, 4],
            "lbx": [self.v_lo, p.delta_min],
            "ubx": [self.v_hi, p.delta_max],
            "max_iter": c.first_max_iter,
            "qp_iter_max": c.qp_iter_max,
            "levenberg_marquardt": 0.0,
            "tol": c.tol,
        }
        self._acados = AcadosClient(python)
        try:
            self.acados_build = self._acados.request(
                cmd="build", plant="bicycle", params=p.to_dict(), config=spec, dir=str(self._acados.dir / "ocp")
            )
        except BaseException:
            self.close()
            raise
        self.acados_version = why

    def _acados_solve(self, kind: str, s0: np.ndarray, goal: np.ndarray, w0: np.ndarray | None) -> dict:
        req: dict[str, Any] = {"solver": kind, "x0": s0.tolist(), "trajectory": True}
        req["yref"] = [goal[0], goal[1], math.cos(goal[2]), math.sin(goal[2]), goal[3]]
        if w0 is not None:
            req["init"] = {"x": w0[self._ix].tolist(), "u": w0[self._iu].tolist()}
        r = self._acados.request(cmd="solve", **req)
        w = np.empty(7 * self.N + 5)
        w[self._ix], w[self._iu] = np.asarray(r["x"]), np.asarray(r["u"])
        r["w"] = w
        return r

    # ------------------------------------------------------------------------------------------ the loop

    def plan(self) -> tuple[np.ndarray, np.ndarray]:
        """The last solve's plan: node states [N+1, 5] (``x, y, psi, v, delta``, the measured state first) and
        interval rates [N, 2]."""
        if self._warm is None:
            raise ValueError("plan: no solve since the last reset")
        x = np.asarray(self._warm["x"]).ravel()
        return x[self._ix], x[self._iu]

    def _at_rest(self, s0: np.ndarray) -> bool:
        """The car stands (|v| < 1e-3 m/s) and the previous plan keeps it standing at every node."""
        if abs(s0[3]) >= 1e-3:
            return False
        assert self._warm is not None
        x = np.asarray(self._warm["x"]).ravel()
        return bool(np.all(np.abs(x[self._ix[:, 3]]) < 1e-3))

    def _guess(self, s0: np.ndarray, frac_a: float, frac_w: float) -> np.ndarray:
        p = self.params
        a = frac_a * (p.dv_max if frac_a > 0 else -p.dv_min)
        w = frac_w * (p.ddelta_max if frac_w > 0 else -p.ddelta_min)
        S = [np.array(s0, dtype=float)]
        U = []
        for _ in range(self.N):
            s = S[-1]
            u = np.array([a, w], dtype=float)
            # keep the guess inside the node bounds: no rate where it would leave them after the interval
            dt = self.m * p.ts
            if not self.v_lo <= s[3] + dt * u[0] <= self.v_hi:
                u[0] = 0.0
            if not p.delta_min <= s[4] + dt * u[1] <= p.delta_max:
                u[1] = 0.0
            U.append(u)
            S.append(np.array(self.Fk(s, u)).ravel())
        out = np.empty(7 * self.N + 5)
        out[self._ix], out[self._iu] = np.array(S), np.array(U)
        return out

    def solve(self, s0, goal) -> tuple[float, float, dict]:
        """Rates ``(a_0, w_0)`` of the optimal plan from ``s0 = (x, y, psi, v, delta_prev)`` to ``goal``, and
        solver facts (status, iterations, cost; acados also ``solve_s``, the seconds its solves took in the
        server, the pipe excluded)."""
        s0 = np.asarray(s0, dtype=float)
        goal = np.asarray(goal, dtype=float)
        if self._acados is not None:
            return self._solve_acados(s0, goal)
        par = np.concatenate([s0, goal])
        if self._warm is not None and self._at_rest(s0):
            self._warm = None  # the all-rest plan is a stationary point: start cold again (module doc)
            self.reseeds += 1
        if self._warm is None:
            best: Any = None
            for fa, fw in INITIAL_GUESSES:
                r = self.cold_solver(x0=self._guess(s0, fa, fw), p=par, lbx=self.lbx, ubx=self.ubx, lbg=0.0, ubg=0.0)
                ok = self.cold_solver.stats()["success"]
                f = float(r["f"])
                if best is None or (ok, -f) > (best[1], -best[2]):
                    best = (r, ok, f, self.cold_solver.stats())
            r, _, _, stats = best
        else:
            w0 = self._warm
            r = self.solver(
                x0=w0["x"], lam_x0=w0["lam_x"], lam_g0=w0["lam_g"], p=par, lbx=self.lbx, ubx=self.ubx, lbg=0.0, ubg=0.0
            )
            stats = self.solver.stats()
        self._warm = {"x": r["x"], "lam_x": r["lam_x"], "lam_g": r["lam_g"]}
        x = np.array(r["x"]).ravel()
        u0 = x[self._iu[0]]
        info = {"status": str(stats["return_status"]), "success": bool(stats["success"])}
        info["iter"] = int(stats["iter_count"])
        info["cost"] = float(r["f"])
        return float(u0[0]), float(u0[1]), info

    def _solve_acados(self, s0: np.ndarray, goal: np.ndarray) -> tuple[float, float, dict]:
        if self._warm is not None and self._at_rest(s0):
            self._warm = None
            self.reseeds += 1
        solve_s = 0.0
        r: dict | None = None
        if self._warm is not None:
            r = self._acados_solve("rti", s0, goal, None)
            solve_s += r["solve_s"]
            if not r["finite"]:  # a failed QP left no usable plan: start cold again
                self._warm, r = None, None
                self.reseeds += 1
        if r is None:
            best: Any = None
            for fa, fw in INITIAL_GUESSES:
                q = self._acados_solve("sqp", s0, goal, self._guess(s0, fa, fw))
                solve_s += q["solve_s"]
                ok = q["status"] == 0 and q["finite"]
                if best is None or (ok, -q["cost"]) > (best[1], -best[0]["cost"]):
                    best = (q, ok)
            r = best[0]
            w = r["w"]
            self._acados.request(cmd="set", solver="rti", x=w[self._ix].tolist(), u=w[self._iu].tolist())
        assert r is not None
        self._warm = {"x": r["w"], "key": np.frombuffer(bytes.fromhex(r["key"]), dtype=np.uint8)}
        u0 = r["w"][self._iu[0]]
        info = {"status": str(r["status"]), "success": r["status"] == 0, "iter": int(r["iter"]), "cost": r["cost"]}
        info["solve_s"] = solve_s
        return float(u0[0]), float(u0[1]), info


def solver_options(c: MPCConfig, n_g: int) -> tuple[dict, dict]:
    """CasADi ``nlpsol`` options of the warm and the cold solver for ``c.solver`` (IPOPT or Fatrop; ``n_g``
    equality constraints, Fatrop's structure detection needs to know them)."""
    if c.solver == "ipopt":
        opts: dict[str, Any] = {
            "ipopt.print_level": 0,
            "ipopt.sb": "yes",
            "print_time": 0,
            "ipopt.tol": c.tol,
            "ipopt.max_iter": c.max_iter,
            "ipopt.warm_start_init_point": "yes",
            "ipopt.warm_start_bound_push": 1e-9,
            "ipopt.warm_start_mult_bound_push": 1e-9,
            "ipopt.mu_init": 1e-4,
        }
        cold = dict(opts)
        cold.update({"ipopt.warm_start_init_point": "no", "ipopt.max_iter": c.first_max_iter})
        cold.pop("ipopt.mu_init")
        return opts, cold
    # Fatrop: a primal warm start (its CasADi interface takes no dual one) with a small barrier parameter and a
    # small push off the bounds, so that the previous plan is not pushed into the interior
    base = {"structure_detection": "auto", "equality": [True] * n_g, "print_time": 0, "fatrop.print_level": 0}
    base["fatrop.tol"] = c.tol
    opts = dict(base, **{"fatrop.max_iter": c.max_iter, "fatrop.mu_init": 1e-4, "fatrop.bound_push": 1e-8})
    cold = dict(base, **{"fatrop.max_iter": c.first_max_iter})
    return opts, cold


def run_task(mpc: BicycleMPC, task: Task, record: bool = False) -> dict:
    """Closed loop of ``mpc`` on one task with the plant's step, windows and goal test (eq. 1 with
    ``task.t_goal``, at most ``task.t_max`` steps). Returns solved, steps, ``path_m`` (the driven length, positive
    metres), final state, the solve times [s] (one per solve: every ``solve_every`` plant steps; acados: the
    server's own, ``call_times_s`` the calls with the pipe) and the solver statuses; stops early
    (unsolved) when the loop reaches a fixed point (state, steering and warm start bitwise unchanged at a solve:
    every later step would repeat it). With ``record``: ``states`` and the applied ``controls`` (v, delta), and for
    a task with a perturbation the ``commands`` (what the MPC sent).

    A task with a perturbation (a held-out instance of :func:`tshc.robust.sample`) runs as the engine runs it
    (docs/usage.md, "Robustness"): the MPC, still built on the nominal model, sees the measured state (the
    perturbation's measurement noise, :func:`tshc.engine.reference.measured`) and its own previous steering
    command; the command windows use the perturbed limits; the actuator applies each command ``delay`` steps
    later (the delay line starts at the start speed and zero steering); the plant steps and its path use the
    perturbed parameters; the goal test reads the true state with the nominal tolerances."""
    params, vvc = mpc.params, mpc.vvc
    if speed_box(params, vvc, task.goal[3]) != (mpc.v_lo, mpc.v_hi):
        raise ValueError("task.goal: its speed gives other VVC bounds than the MPC was built for")
    mpc.reset()
    tols = (task.tolerance["distance"], task.tolerance["heading"], task.tolerance["speed"])
    pert = task.perturbation
    pq = params if pert is None else pert.model(params)  # the plant side
    delay = 0 if pert is None else pert.delay
    z = tuple(task.start)
    line_v, line_d = [float(z[3])] * 3, [0.0] * 3  # the actuator's delay line, newest first
    d_prev = 0.0
    path = 0.0
    run = 0
    solved = False
    times: list[float] = []
    round_trips: list[float] = []
    statuses: dict[str, int] = {}
    iters: list[int] = []
    states = [z]
    fixed_point = False
    steps = 0
    prev_key = None
    every = mpc.config.solve_every
    a = w = 0.0
    controls = []
    commands = []
    for t in range(task.t_max):
        zm = z if pert is None else measured(pert, PLANT, z, t)
        if t % every == 0:
            wk = mpc.warm_key()
            key = None if wk is None else (zm, d_prev, *wk)
            if key is not None and delay:
                key = (*key, tuple(line_v), tuple(line_d))
            if key is not None and key == prev_key:
                fixed_point = True
                break
            prev_key = key
            t0 = time.perf_counter()
            a, w, info = mpc.solve((*zm, d_prev), task.goal)
            t1 = time.perf_counter()
            times.append(info.get("solve_s", t1 - t0))
            round_trips.append(t1 - t0)
            statuses[info["status"]] = statuses.get(info["status"], 0) + 1
            iters.append(info["iter"])
        # the plant's windows (semantics §2 step 3); the rate plan lies inside them up to rounding
        e_d = math.hypot(zm[0] - task.goal[0], zm[1] - task.goal[1])
        lo_v, hi_v = vvc_bounds(vvc, params.v_min, params.v_max, task.goal[3], e_d)
        lo_v, hi_v = rate_window(zm[3], max(lo_v, pq.v_min), min(hi_v, pq.v_max), pq.dv_min, pq.dv_max, params.ts)
        lo_d, hi_d = rate_window(d_prev, pq.delta_min, pq.delta_max, pq.ddelta_min, pq.ddelta_max, params.ts)
        v_t = clip(zm[3] + params.ts * a, lo_v, hi_v)
        d_t = clip(d_prev + params.ts * w, lo_d, hi_d)
        u = (v_t, d_t) if delay == 0 else (line_v[delay - 1], line_d[delay - 1])
        zn = plant_step(z, u, pq, params.ts)
        path -= plant_path(z, u, zn, pq, params.ts)  # the plant's path hook (negative increments)
        steps += 1
        line_v, line_d = [v_t, *line_v[:-1]], [d_t, *line_d[:-1]]
        z, d_prev = tuple(float(c) for c in zn), d_t
        if record:
            states.append(z)
            controls.append(u)
            commands.append((v_t, d_t))
        run = run + 1 if plant_goal(z, task.goal, tols, params) else 0  # the plant's goal test, eq. (1)
        if run >= task.t_goal:
            solved = True
            break
    out = {
        "solved": solved,
        "steps": steps,
        "path_m": path,
        "final_state": list(z),
        "fixed_point_stop": fixed_point,
        "solve_times_s": times,
        "call_times_s": round_trips,
        "solver_status": statuses,
        "iter_median": float(np.median(iters)) if iters else None,
        "iter_max": int(max(iters)) if iters else None,
        "reseeds": mpc.reseeds,
    }
    if record:
        out["states"] = np.array(states)
        out["controls"] = np.array(controls).reshape(-1, 2)
        if pert is not None:
            out["commands"] = np.array(commands).reshape(-1, 2)
    return out
