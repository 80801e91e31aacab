"""The float32 C controller (``tshc export --format c --precision float32``) against the double one, closed-loop on
the kinematic bicycle in double: every certified task of each controller file, plain and mirrored, driven by
``tests/data/export_c/closed_loop.c`` (the controller in the header's floating type, the plant and the goal test of
eq. (1) in double). Prints, per file, how many loops each header solves, the largest final errors (distance,
heading, speed) of the solved loops, and the largest differences in steps and in the final state between the float
and the double header, as a markdown table, with the machine, the compiler and the date.

    python benchmarks/bench_float32_c.py CONTROLLER.json [CONTROLLER.json ...] [--work DIR]
"""

from __future__ import annotations

import argparse
import datetime
import json
import math
import platform
import subprocess
import sys
import tempfile
from pathlib import Path

HERE = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(HERE / "src"))
FLAGS = ["-std=c99", "-O2", "-Wall", "-Wextra", "-pedantic", "-Werror"]
DRIVER = HERE / "tests" / "data" / "export_c" / "closed_loop.c"


def cases(doc: dict) -> list[tuple[int, int, str]]:
    """``(task, mirror, driver line)`` for each certified task, plain and mirrored (y and heading negated)."""
    p = doc["model"]["params"]
    wb, ts = float(p.get("wheelbase", 3.5)), float(p.get("ts", 0.01))
    out = []
    for k, t in enumerate(doc["tasks"]):
        if not t["result"]["solved"]:
            continue
        s, g, tol = t["start"], t["goal"], t["tolerance"]
        for flag, f in ((0, 1.0), (1, -1.0)):
            ms, mg = (s[0], f * s[1], f * s[2], s[3]), (g[0], f * g[1], f * g[2], g[3])
            nums = (*ms, *mg, tol["distance"], tol["heading"], tol["speed"])
            line = "loop " + " ".join(float(v).hex() for v in nums)
            out.append((k, flag, f"{line} {t['t_goal']} {t['t_max']} {flag} {wb.hex()} {ts.hex()}"))
    return out


def run(doc: dict, precision: str, work: Path, lines: list[str]) -> list[tuple[bool, int, list[float]]]:
    from tshc.export.c import export_c

    d = work / precision
    d.mkdir(parents=True, exist_ok=True)
    (d / "controller.h").write_text(export_c(doc, precision=precision))
    exe = d / "loop"
    flags = [*FLAGS, "-Wdouble-promotion"] if precision == "float32" else FLAGS
    subprocess.run(["gcc", *flags, "-I", str(d), str(DRIVER), "-o", str(exe), "-lm"], check=True)
    text = subprocess.run([str(exe)], input="\n".join(lines) + "\n", capture_output=True, text=True, check=True)
    out = []
    for row in text.stdout.splitlines():
        v = row.split()
        out.append((v[0] == "1", int(v[1]), [float.fromhex(x) for x in v[2:6]]))
    return out


def errors(z: list[float], g: list[float]) -> tuple[float, float, float]:
    """Distance [m], wrapped heading error [deg], speed error [km/h] of final state ``z`` from goal ``g``."""
    e = z[2] - g[2]
    e = e - 2.0 * math.pi * math.floor((e + math.pi) / (2.0 * math.pi))
    return math.hypot(z[0] - g[0], z[1] - g[1]), abs(math.degrees(e)), abs(z[3] - g[3]) * 3.6


def measure(path: Path, work: Path) -> dict:
    doc = json.loads(path.read_text(encoding="utf-8"))
    cs = cases(doc)
    lines = [c[2] for c in cs]
    res = {p: run(doc, p, work / path.stem, lines) for p in ("float64", "float32")}
    row: dict = {"file": str(path), "tasks": len(doc["tasks"]), "certified": len(cs) // 2, "loops": len(cs)}
    for prec, rs in res.items():
        errs = []
        for (k, flag, _), (solved, _steps, z) in zip(cs, rs, strict=True):
            g = list(doc["tasks"][k]["goal"])
            if flag:
                g = [g[0], -g[1], -g[2], g[3]]
            if solved:
                errs.append(errors(z, g))
        row[prec] = {
            "solved": sum(r[0] for r in rs),
            "worst": [max((e[i] for e in errs), default=math.nan) for i in range(3)],
        }
    pairs = list(zip(res["float64"], res["float32"], strict=True))
    row["max_step_diff"] = max((abs(a[1] - b[1]) for a, b in pairs), default=0)
    row["max_state_diff"] = max(
        (max(abs(u - v) for u, v in zip(a[2], b[2], strict=True)) for a, b in pairs), default=0.0
    )
    row["unsolved_float32"] = [
        (cs[i][0], cs[i][1]) for i, r in enumerate(res["float32"]) if not r[0] and res["float64"][i][0]
    ]
    return row


def machine() -> str:
    try:
        out = subprocess.run(["lscpu"], capture_output=True, text=True, check=True).stdout
        model = next(ln.split(":", 1)[1].strip() for ln in out.splitlines() if ln.startswith("Model name"))
    except (OSError, subprocess.CalledProcessError, StopIteration):
        model = platform.processor() or platform.machine()
    gcc = subprocess.run(["gcc", "--version"], capture_output=True, text=True).stdout.splitlines()[0]
    return f"{model}; {gcc}; {datetime.date.today().isoformat()}"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("controllers", type=Path, nargs="+")
    ap.add_argument("--work", type=Path, default=None, help="folder for the headers and drivers (default: a temp one)")
    ap.add_argument("--json", action="store_true", help="print the rows as JSON too")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        work = args.work or Path(tmp)
        rows = [measure(p, work) for p in args.controllers]
    print(machine())
    print()
    print(
        "| controller | certified tasks | loops (plain + mirrored) | solved, double C | solved, float C "
        "| worst final error, double C (m / deg / km/h) | worst final error, float C | steps: largest difference "
        "| final state: largest difference |"
    )
    print("|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        fmt = " / ".join
        w64 = fmt(f"{v:.3g}" for v in r["float64"]["worst"])
        w32 = fmt(f"{v:.3g}" for v in r["float32"]["worst"])
        print(
            f"| {r['file']} | {r['certified']} of {r['tasks']} | {r['loops']} | {r['float64']['solved']} | "
            f"{r['float32']['solved']} | {w64} | {w32} | {r['max_step_diff']} | {r['max_state_diff']:.2g} |"
        )
    for r in rows:
        if r["unsolved_float32"]:
            print(f"{r['file']}: not solved in float (task, mirrored): {r['unsolved_float32']}")
    if args.json:
        print(json.dumps(rows, indent=1))


if __name__ == "__main__":
    main()
