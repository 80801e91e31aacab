"""The exported C header of a bicycle controller file from this checkout against another one (e.g. the previous
main): both compiled with ``gcc -std=c99 -O2 -Wall -Wextra -pedantic -Werror``, driven by
``tests/data/export_c/driver.c`` on every certified task's closed loop (plain and mirrored) and on setpoints for
``tshc_plan``; prints whether the outputs (hex floats) are byte for byte the same.

    python benchmarks/compare_c_export.py CONTROLLER.json --other /path/to/other/checkout [--work DIR]
"""

from __future__ import annotations

import argparse
import hashlib
import json
import math
import os
import subprocess
import sys
import tempfile
from pathlib import Path

HERE = Path(__file__).resolve().parents[1]
FLAGS = ["-std=c99", "-O2", "-Wall", "-Wextra", "-pedantic", "-Werror"]


def cases(doc: dict) -> tuple[str, int]:
    """Driver input: each certified task plain and mirrored (y and heading negated), then setpoints every 5 deg."""
    wb = doc["model"]["params"].get("wheelbase", 3.5)
    lines = []
    certified = [t for t in doc["tasks"] if t["result"]["solved"]]
    for t in certified:
        s, g, n = t["start"], t["goal"], t["t_max"]
        for flag, f in ((0, 1.0), (1, -1.0)):
            ms, mg = (s[0], f * s[1], f * s[2], s[3]), (g[0], f * g[1], f * g[2], g[3])
            lines.append("drive " + " ".join(float(v).hex() for v in (*ms, *mg)) + f" {flag} {n} {float(wb).hex()}")
    for deg in range(-180, 181, 5):
        for x, y in ((0.0, 0.0), (1.0, -0.5)):
            lines.append("plan " + " ".join(float(v).hex() for v in (x, y, math.radians(deg), 0.0)))
    return "\n".join(lines) + "\n", len(certified)


def drive(checkout: Path, controller: Path, work: Path, text: str) -> str:
    """Export with ``checkout``'s tshc, compile the driver against the header, run it on ``text``."""
    work.mkdir(parents=True, exist_ok=True)
    header = work / "controller.h"
    env = dict(os.environ, PYTHONPATH=str(checkout / "src"))
    cmd = [sys.executable, "-m", "tshc", "export", str(controller), "--out", str(header), "--overwrite"]
    subprocess.run(cmd, env=env, check=True, capture_output=True)
    exe = work / "driver"
    driver = HERE / "tests" / "data" / "export_c" / "driver.c"
    subprocess.run(["gcc", *FLAGS, "-I", str(work), str(driver), "-o", str(exe), "-lm"], check=True)
    return subprocess.run([str(exe)], input=text, capture_output=True, text=True, check=True).stdout


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("controller", type=Path)
    ap.add_argument("--other", type=Path, required=True, help="the checkout to compare with (its src/ is used)")
    ap.add_argument("--work", type=Path, default=None, help="folder for the headers and drivers (default: a temp one)")
    args = ap.parse_args()
    doc = json.loads(args.controller.read_text(encoding="utf-8"))
    text, n_cert = cases(doc)
    work = args.work or Path(tempfile.mkdtemp(prefix="tshc-c-"))
    this = drive(HERE, args.controller.resolve(), work / "this", text)
    other = drive(args.other.resolve(), args.controller.resolve(), work / "other", text)
    out = {
        "certified_tasks": n_cert,
        "closed_loops": 2 * n_cert,
        "output_lines": this.count("\n"),
        "identical": this == other,
        "sha256": hashlib.sha256(this.encode()).hexdigest(),
    }
    print(json.dumps(out))
    sys.exit(0 if this == other else 1)


if __name__ == "__main__":
    main()
