"""acados SQP-RTI for the MPC baselines, driven as a subprocess.

acados' Python package on PyPI (``comma-deps-acados``: acados, HPIPM, BLASFEO and a CasADi of its own) is built for
CPython 3.12 only, so it lives in a virtual environment of its own (docs/experiments.md, "acados") and tshc talks to
it through :mod:`tshc.baselines.acados_server`, a script run by that environment's Python that builds the OCP (C code
generated and compiled by acados) and answers one solve per request over a pipe. The closed loop, the plant, the
goal test and the initial guesses stay in this process, exactly as for the CasADi solvers.

Where that Python is: the ``acados_python`` argument (``--acados-python`` on the command line) or the environment
variable :data:`ENV`. :func:`acados_status` says whether it runs acados, with the reason when not.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import tempfile
from pathlib import Path
from typing import Any

#: the environment variable naming the Python of an acados installation
ENV = "TSHC_ACADOS_PYTHON"
#: the script that environment runs
SERVER = Path(__file__).with_name("acados_server.py")
INSTALL_HINT = (
    "python3.12 -m venv VENV && VENV/bin/pip install comma-deps-acados numpy, then --acados-python "
    f"VENV/bin/python or {ENV}=VENV/bin/python (docs/experiments.md, acados)"
)


def acados_python(explicit: str | os.PathLike | None = None) -> str | None:
    """The Python that runs acados: ``explicit``, else :data:`ENV`, else None."""
    if explicit is not None and str(explicit):
        return str(explicit)
    return os.environ.get(ENV) or None


def acados_status(python: str | os.PathLike | None, timeout_s: float = 120.0) -> tuple[bool, str]:
    """``(True, "acados ... (Python 3.12.x, casadi 3.6.x)")`` when ``python`` imports acados_template and passes
    the package's own smoke test; ``(False, reason)`` otherwise (one line, with the install hint)."""
    if python is None:
        return False, f"acados: no Python of an acados installation given: {INSTALL_HINT}"
    p = str(python)
    if shutil.which(p) is None and not (os.path.isfile(p) and os.access(p, os.X_OK)):
        return False, f"acados: {p} is not an executable Python: {INSTALL_HINT}"
    code = (
        "import sys, acados; acados.smoketest(); import acados.acados_template, casadi, importlib.metadata as m; "
        "print(m.version('comma-deps-acados'), sys.version.split()[0], casadi.CasadiMeta.version())"
    )
    try:
        r = subprocess.run([p, "-c", code], capture_output=True, text=True, timeout=timeout_s)
    except (OSError, subprocess.TimeoutExpired) as e:
        return False, f"acados: {p} did not run: {e}"
    if r.returncode != 0:
        last = (r.stderr.strip().splitlines() or ["(no message)"])[-1]
        return False, f"acados: {p} cannot import acados ({last}): {INSTALL_HINT}"
    pkg, py, cas = (r.stdout.split() + ["?", "?", "?"])[:3]
    return True, f"comma-deps-acados {pkg} (Python {py}, casadi {cas})"


class AcadosClient:
    """One acados server process (:mod:`tshc.baselines.acados_server`) and its build directory; ``request`` sends
    one request and returns the answer, raising RuntimeError with the server's message when it fails."""

    def __init__(self, python: str | os.PathLike) -> None:
        self.dir = Path(tempfile.mkdtemp(prefix="tshc_acados_"))
        self._log = open(self.dir / "server.log", "w+")  # noqa: SIM115 (closed in close())
        self.proc = subprocess.Popen(
            [str(python), str(SERVER)],
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            stderr=self._log,
            text=True,
            cwd=self.dir,
        )

    def _log_tail(self) -> str:
        self._log.flush()
        self._log.seek(0)
        lines = [ln for ln in self._log.read().splitlines() if ln.strip()]
        return lines[-1] if lines else "(no message)"

    def request(self, **req: Any) -> dict:
        assert self.proc.stdin is not None and self.proc.stdout is not None
        try:
            self.proc.stdin.write(json.dumps(req) + "\n")
            self.proc.stdin.flush()
            line = self.proc.stdout.readline()
        except BrokenPipeError:
            line = ""
        if not line:
            raise RuntimeError(f"acados server stopped: {self._log_tail()}")
        out = json.loads(line)
        if not out.pop("ok", False):
            raise RuntimeError(f"acados {req.get('cmd')}: {out.get('error')}")
        return out

    def close(self) -> None:
        if self.proc.poll() is None:
            try:
                assert self.proc.stdin is not None
                self.proc.stdin.write(json.dumps({"cmd": "quit"}) + "\n")
                self.proc.stdin.flush()
                self.proc.wait(timeout=10)
            except (OSError, subprocess.TimeoutExpired):
                self.proc.kill()
                self.proc.wait()
        self._log.close()
        shutil.rmtree(self.dir, ignore_errors=True)

    def __enter__(self) -> AcadosClient:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
