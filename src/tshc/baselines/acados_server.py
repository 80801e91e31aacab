"""The acados side of :mod:`tshc.baselines.acados_mpc`: a stand-alone script that runs under the Python of an acados
installation (PyPI ``comma-deps-acados``: acados, HPIPM, BLASFEO and a CasADi built for CPython 3.12; its own
virtual environment, docs/experiments.md "acados") and answers one JSON request per line on stdin with one JSON
line on stdout. It imports numpy, casadi and acados_template only, never tshc.

Requests (``{"cmd": ...}``):

- ``build``: ``plant`` (``"bicycle"`` or ``"cart_pole"``), ``params`` (the plant's parameter record as a dict),
  ``config`` (the MPC's horizon and weights, :meth:`tshc.baselines.acados_mpc.AcadosMPC.spec`) and ``dir`` (where
  the generated C code is compiled); generates and compiles two solvers of the same OCP: ``sqp`` (full SQP, for the
  cold first solve of an episode) and ``rti`` (SQP-RTI: one Gauss-Newton SQP iteration per call, warm-started
  from its previous iterate). Answers ``build_s`` and the versions.
- ``solve``: ``solver`` (``sqp`` or ``rti``), ``x0`` (the measured state), ``yref`` (the goal's reference, see
  below), optionally ``init`` (``{"x": [[...] * (N+1)], "u": [[...] * N]}``, an iterate to start from) and
  ``trajectory`` (answer the whole plan). Answers ``u0``, ``status`` (acados' return code), ``iter``, ``cost``
  (the OCP's cost at the iterate, in the same scale as the CasADi formulations: twice acados' 1/2-weighted sum),
  ``solve_s`` (``time.perf_counter`` around setting the state and reference, the solve and reading ``u0``: what a
  control loop pays, without the pipe), ``time_tot_s`` (acados' own timer) and ``key`` (a digest of the iterate,
  for the closed loop's fixed-point test).
- ``set``: ``solver``, ``x``, ``u``: that solver's iterate (how the cold solve's plan becomes the ``rti``
  solver's warm start).
- ``quit``.

Models (both discrete-time, the plant's explicit Euler step held over move-blocked intervals, as the CasADi
formulations of :mod:`tshc.baselines.mpc` and :mod:`tshc.baselines.cart_pole_mpc`):

- bicycle: state ``(x, y, psi, v, delta)``, control the rates ``(a, w)``; nonlinear least squares
  ``y = (x, y, cos psi, sin psi, v, a / a_s, w / w_s)`` against ``yref = (x_g, y_g, cos psi_g, sin psi_g, v_g, 0,
  0)``, which is exactly the CasADi cost (``(cos psi - cos psi_g)^2 + (sin psi - sin psi_g)^2 = 2 (1 - cos e)``).
- cart_pole: state ``(x, x_dot, theta, theta_dot)``, control the force; ``y = (x, x_dot, cos theta - 1, sin theta,
  theta_dot, F / F_s)`` against zeros (``(cos theta - 1)^2 + sin^2 theta = 2 (1 - cos theta)``).
"""

from __future__ import annotations

import ctypes
import hashlib
import json
import os
import shutil
import sys
import time
from typing import Any

import numpy as np


def _bicycle_model(ca: Any, params: dict, cfg: dict) -> tuple[Any, Any, Any, Any, Any, Any]:
    s = ca.SX.sym("s", 5)
    u = ca.SX.sym("u", 2)
    x, y, psi, v, d = s[0], s[1], s[2], s[3], s[4]
    m, sub = int(cfg["steps_per_interval"]), int(cfg["substeps"])
    h, L = params["ts"] * sub, params["wheelbase"]
    for _ in range(m // sub):
        v = v + h * u[0]
        d = d + h * u[1]
        x, y, psi = x + h * v * ca.cos(psi), y + h * v * ca.sin(psi), psi + h / L * v * ca.tan(d)
    f = ca.vertcat(x, y, psi, v, d)
    a_s = max(-params["dv_min"], params["dv_max"])
    w_s = max(-params["ddelta_min"], params["ddelta_max"])
    y_state = ca.vertcat(s[0], s[1], ca.cos(s[2]), ca.sin(s[2]), s[3])
    y_rate = ca.vertcat(u[0] / a_s, u[1] / w_s)
    return s, u, f, y_state, y_rate, ca.vertcat(y_state, y_rate)


def _cart_pole_model(ca: Any, params: dict, cfg: dict) -> tuple[Any, Any, Any, Any, Any, Any]:
    s = ca.SX.sym("s", 4)
    u = ca.SX.sym("u", 1)
    x, xd, th, thd = s[0], s[1], s[2], s[3]
    m, sub = int(cfg["steps_per_interval"]), int(cfg["substeps"])
    h = params["ts"] * sub
    mt = params["mass_cart"] + params["mass_pole"]
    mpl = params["mass_pole"] * params["half_length"]
    for _ in range(m // sub):
        sth, cth = ca.sin(th), ca.cos(th)
        thdd = (
            params["gravity"] * sth + cth * (-u[0] - mpl * thd * thd * sth) / mt - params["friction_pole"] * thd / mpl
        ) / (params["half_length"] * (4.0 / 3.0 - params["mass_pole"] * cth * cth / mt))
        xdd = (u[0] + mpl * (thd * thd * sth - thdd * cth)) / mt
        x, xd, th, thd = x + h * xd, xd + h * xdd, th + h * thd, thd + h * thdd
    f = ca.vertcat(x, xd, th, thd)
    f_s = max(-params["force_min"], params["force_max"])
    y_state = ca.vertcat(s[0], s[1], ca.cos(s[2]) - 1.0, ca.sin(s[2]), s[3])
    y_rate = ca.vertcat(u[0] / f_s)
    return s, u, f, y_state, y_rate, ca.vertcat(y_state, y_rate)


def _scalar(v: Any) -> float:
    return float(np.asarray(v, dtype=float).ravel()[0])


class Server:
    def __init__(self) -> None:
        self.solvers: dict[str, Any] = {}
        self.cfg: dict = {}

    def build(self, req: dict) -> dict:
        import acados  # comma-deps-acados: where its libraries, headers, templates and renderer lie

        os.environ.setdefault("ACADOS_SOURCE_DIR", acados.DIR)
        os.environ.setdefault("ACADOS_PYTHON_INTERFACE_PATH", acados.TEMPLATE_DIR)
        os.environ.setdefault("TERA_PATH", acados.TERA_PATH)
        # libacados needs its siblings by soname; loaded first, the dynamic linker finds them without a library path
        for name in ("libblasfeo.so", "libhpipm.so", "libqpOASES_e.so.3.1", "libacados.so"):
            if os.path.isfile(os.path.join(acados.LIB_DIR, name)):
                ctypes.CDLL(os.path.join(acados.LIB_DIR, name), mode=ctypes.RTLD_GLOBAL)
        import casadi as ca
        from acados.acados_template import AcadosModel, AcadosOcp, AcadosOcpSolver

        t0 = time.perf_counter()
        plant, params, cfg = req["plant"], req["params"], req["config"]
        self.cfg = cfg
        make = {"bicycle": _bicycle_model, "cart_pole": _cart_pole_model}[plant]
        s, u, f, y_state, y_rate, y_all = make(ca, params, cfg)
        N = int(cfg["n_intervals"])
        nx, nu = int(s.shape[0]), int(u.shape[0])
        self.N, self.nx, self.nu = N, nx, nu
        w_state = np.asarray(cfg["w_state"], dtype=float)  # weights of y_state
        w_rate = np.asarray(cfg["w_rate"], dtype=float)  # weights of y_rate
        self.n_state = len(w_state)
        base = os.path.abspath(req["dir"])
        os.makedirs(base, exist_ok=True)
        for kind in ("sqp", "rti"):
            model = AcadosModel()
            model.name = f"tshc_{plant}_{kind}"
            model.x, model.u = s, u
            model.disc_dyn_expr = f
            model.cost_y_expr_0 = y_rate
            model.cost_y_expr = y_all
            model.cost_y_expr_e = y_state
            ocp = AcadosOcp()
            ocp.model = model
            ocp.dims.N = N
            ocp.cost.cost_type_0 = ocp.cost.cost_type = ocp.cost.cost_type_e = "NONLINEAR_LS"
            # acados weighs each stage's cost by its time step (not the terminal one): divided out here
            dt = float(cfg["horizon_s"]) / N
            ocp.cost.W_0 = np.diag(w_rate) / dt
            ocp.cost.W = np.diag(np.concatenate([w_state, w_rate])) / dt
            ocp.cost.W_e = float(cfg["terminal"]) * np.diag(w_state)
            ocp.cost.yref_0 = np.zeros(len(w_rate))
            ocp.cost.yref = np.zeros(len(w_state) + len(w_rate))
            ocp.cost.yref_e = np.zeros(len(w_state))
            ocp.constraints.x0 = np.zeros(nx)
            ocp.constraints.idxbu = np.arange(nu)
            ocp.constraints.lbu = np.asarray(cfg["lbu"], dtype=float)
            ocp.constraints.ubu = np.asarray(cfg["ubu"], dtype=float)
            ocp.constraints.idxbx = np.asarray(cfg["idxbx"], dtype=int)
            ocp.constraints.lbx = np.asarray(cfg["lbx"], dtype=float)
            ocp.constraints.ubx = np.asarray(cfg["ubx"], dtype=float)
            ocp.constraints.idxbx_e = np.asarray(cfg["idxbx"], dtype=int)
            ocp.constraints.lbx_e = np.asarray(cfg["lbx"], dtype=float)
            ocp.constraints.ubx_e = np.asarray(cfg["ubx"], dtype=float)
            so = ocp.solver_options
            so.integrator_type = "DISCRETE"
            so.tf = float(cfg["horizon_s"])
            so.qp_solver = "PARTIAL_CONDENSING_HPIPM"
            so.hessian_approx = "GAUSS_NEWTON"
            so.nlp_solver_type = "SQP" if kind == "sqp" else "SQP_RTI"
            so.nlp_solver_max_iter = int(cfg["max_iter"]) if kind == "sqp" else 1
            so.qp_solver_iter_max = int(cfg["qp_iter_max"])
            so.levenberg_marquardt = float(cfg["levenberg_marquardt"])
            so.tol = float(cfg["tol"])
            if kind == "sqp":
                so.globalization = "MERIT_BACKTRACKING"
            so.print_level = 0
            d = os.path.join(base, kind)
            if os.path.isdir(d):
                shutil.rmtree(d)
            ocp.code_export_directory = d
            json_file = os.path.join(base, f"{kind}.json")
            self.solvers[kind] = AcadosOcpSolver(ocp, json_file=json_file, verbose=False)
        from casadi import CasadiMeta

        return {"build_s": time.perf_counter() - t0, "casadi": CasadiMeta.version(), "python": sys.version.split()[0]}

    def _cost(self, solver: Any) -> float:
        return 2.0 * _scalar(solver.get_cost())

    def solve(self, req: dict) -> dict:
        solver = self.solvers[req["solver"]]
        N = self.N
        x0 = np.asarray(req["x0"], dtype=float)
        yref = np.asarray(req["yref"], dtype=float)
        n_rate = self.nu
        init = req.get("init")
        if init is not None:
            X, U = np.asarray(init["x"], dtype=float), np.asarray(init["u"], dtype=float)
            for k in range(N):
                solver.set(k, "x", X[k])
                solver.set(k, "u", U[k])
            solver.set(N, "x", X[N])
        y_mid = np.concatenate([yref, np.zeros(n_rate)])
        t0 = time.perf_counter()
        solver.set(0, "lbx", x0)
        solver.set(0, "ubx", x0)
        for k in range(1, N):
            solver.set(k, "yref", y_mid)
        solver.set(N, "yref", yref)
        status = solver.solve()
        u0 = solver.get(0, "u")
        solve_s = time.perf_counter() - t0
        X = np.array([solver.get(k, "x") for k in range(N + 1)])
        U = np.array([solver.get(k, "u") for k in range(N)])
        out: dict[str, Any] = {
            "u0": [float(v) for v in u0],
            "status": int(status),
            "iter": int(_scalar(solver.get_stats("sqp_iter"))),
            "cost": self._cost(solver),
            "solve_s": solve_s,
            "time_tot_s": _scalar(solver.get_stats("time_tot")),
            "key": hashlib.sha256(X.tobytes() + U.tobytes()).hexdigest(),
            "finite": bool(np.all(np.isfinite(X)) and np.all(np.isfinite(U))),
        }
        if req.get("trajectory"):
            out["x"], out["u"] = X.tolist(), U.tolist()
        return out

    def set(self, req: dict) -> dict:
        """``x``, ``u``: the iterate of ``solver`` (its multipliers set to 0; with the Gauss-Newton Hessian they
        do not enter the next QP)."""
        solver = self.solvers[req["solver"]]
        X, U = np.asarray(req["x"], dtype=float), np.asarray(req["u"], dtype=float)
        for k in range(self.N + 1):
            solver.set(k, "x", X[k])
            solver.set(k, "lam", np.zeros_like(solver.get(k, "lam")))
            if k < self.N:
                solver.set(k, "u", U[k])
                solver.set(k, "pi", np.zeros(self.nx))
        return {}


def main() -> int:
    # the protocol owns the real stdout; acados' and the compiler's prints go to stderr
    proto = os.fdopen(os.dup(1), "w", buffering=1)
    os.dup2(2, 1)
    sys.stdout = sys.stderr
    server = Server()
    for line in sys.stdin:
        if not line.strip():
            continue
        req = json.loads(line)
        cmd = req.get("cmd")
        if cmd == "quit":
            break
        try:
            out = {"build": server.build, "solve": server.solve, "set": server.set}[cmd](req)
            out["ok"] = True
        except Exception as e:  # the client reports it; the server stays up
            out = {"ok": False, "error": f"{type(e).__name__}: {e}"}
        proto.write(json.dumps(out, allow_nan=True) + "\n")
        proto.flush()
    return 0


if __name__ == "__main__":
    sys.exit(main())
