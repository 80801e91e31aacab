"""Real-time MPC against the exported TSHC controller: the tables of docs/benchmarks.md, "Real-time MPC", in one
command.

    python benchmarks/bench_mpc.py --out DIR [--acados-python VENV/bin/python] [--restarts 2]
        [--parts mpc,mpc-cartpole,mpc-robust] [--mpc-perturbed 100] [--mpc-heldout 20]
    python benchmarks/bench_mpc.py --summary DIR/summary.json

Runs ``python -m tshc reproduce compare --parts mpc,mpc-cartpole,mpc-robust`` (every MPC solver: IPOPT and
Fatrop through CasADi, acados SQP-RTI where ``--acados-python`` or ``TSHC_ACADOS_PYTHON`` names its Python; one that
cannot run is a row saying why) and prints what the docs give beside each table: the machine (``lscpu`` model name,
cores), the command, the date, the versions and the load average before and after each part, then the tables in
the form the docs use (the bicycle, the cart-pole and the held-out perturbed bicycles). ``--summary`` prints the
same from a finished run. Timings on a shared machine are inflated: rerun on a quiet one and compare the ratios of
one run.
"""

from __future__ import annotations

import argparse
import datetime
import json
import shlex
import subprocess
import sys
from pathlib import Path


def lscpu_model() -> str:
    try:
        out = subprocess.run(["lscpu"], capture_output=True, text=True, check=True).stdout
    except (OSError, subprocess.CalledProcessError):
        return "(lscpu not available)"
    for line in out.splitlines():
        if line.startswith("Model name:"):
            return line.split(":", 1)[1].strip()
    return "(no model name)"


def report(summary: dict, command: str) -> list[str]:
    from tshc.experiments.compare import mpc_cartpole_table, mpc_robust_table, mpc_table

    tables = {"mpc": mpc_table, "mpc_cartpole": mpc_cartpole_table, "mpc_robust": mpc_robust_table}

    m = summary.get("machine", {})
    cpu = summary.get("lscpu_model") or m.get("cpu")
    lines = [
        f"machine: {cpu} ({m.get('cpu_count')} logical CPUs), {m.get('platform')}",
        f"command: {command}",
        f"date: {summary.get('date', datetime.date.today().isoformat())}",
    ]
    for part in tables:
        p = summary.get(part)
        if not p:
            continue
        lines.append("")
        lines.append(f"{part}: load average (1, 5, 15 min) before {p['load_before']}, after {p['load_after']}")
        for name, v in p["solvers"].items():
            lines.append(f"  {name}: {'available' if v['available'] else 'not run'}: {v['detail']}")
        lines.append("")
        lines += tables[part](summary)
    return lines


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", type=Path, help="output directory of the run (refused if it holds a summary)")
    ap.add_argument("--summary", type=Path, help="print the report of a finished run's summary.json instead")
    ap.add_argument("--acados-python", default=None, help="the Python of the acados environment")
    ap.add_argument("--restarts", type=int, default=2, help="TSHC restarts of the grid network (default 2)")
    ap.add_argument("--parts", default="mpc,mpc-cartpole,mpc-robust", help="the MPC parts of reproduce compare")
    ap.add_argument("--mpc-perturbed", type=int, default=None, help="perturbed cart-poles (default 100)")
    ap.add_argument("--mpc-heldout", type=int, default=None, help="held-out bicycles per task (default 40 / 5)")
    ap.add_argument("--seeds", default="0")
    a = ap.parse_args()
    if a.summary is not None:
        s = json.loads(a.summary.read_text())
        print("\n".join(report(s, s.get("command", "(not recorded)"))))
        return 0
    if a.out is None:
        ap.error("--out or --summary is required")
    cmd = [sys.executable, "-m", "tshc", "reproduce", "compare", "--out", str(a.out), "--parts", a.parts]
    cmd += ["--seeds", a.seeds, "--restarts", str(a.restarts), "--no-figures"]
    if a.acados_python:
        cmd += ["--acados-python", a.acados_python]
    if a.mpc_perturbed is not None:
        cmd += ["--mpc-perturbed", str(a.mpc_perturbed)]
    if a.mpc_heldout is not None:
        cmd += ["--mpc-heldout", str(a.mpc_heldout)]
    shown = "python -m tshc " + " ".join(shlex.quote(c) for c in cmd[3:])
    r = subprocess.run(cmd)
    if r.returncode != 0:
        return r.returncode
    path = a.out / "summary.json"
    s = json.loads(path.read_text())
    s["command"], s["date"], s["lscpu_model"] = shown, datetime.date.today().isoformat(), lscpu_model()
    from tshc.files.runfiles import write_json

    write_json(path, s)
    print("\n".join(report(s, shown)))
    return 0


if __name__ == "__main__":
    sys.exit(main())
