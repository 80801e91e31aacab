"""Ablation: Experiment 3 under the paper's TSHC and each search variant, several seeds; and
partitioned training with k members. Every row is one ``python -m tshc reproduce exp3`` command (printed).

    python benchmarks/bench_ablation.py --out DIR [--tasks 10] [--seeds 0,1,2] [--variants paper,elitism,...]
        [--partitions 2,4,8 --restarts 2 --iterations 20]

Writes DIR/ablation.json (one record per command: tasks encoded, wall time, path ratio to R_min * psi) and
prints a markdown table. Runs are sequential, so on a shared machine each row's wall time carries the load of
the moment (the load average is recorded per row).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path


def run(cmd: list[str], summary: Path) -> dict:
    load = os.getloadavg()[0]
    t0 = time.perf_counter()
    res = subprocess.run(cmd, capture_output=True, text=True)
    wall = time.perf_counter() - t0
    if res.returncode not in (0, 1):
        raise RuntimeError(f"{' '.join(cmd)} failed:\n{res.stderr[-2000:]}")
    s = json.loads(summary.read_text())
    return {"command": " ".join(cmd[2:]), "load_1min": load, "process_s": wall, "summary": s}


def first_full(command: str) -> str:
    """Restart, iteration and search time of the first i* that solved every task (from the run's log.jsonl)."""
    parts = command.split()
    log = Path(parts[parts.index("--out") + 1]) / "log.jsonl"
    if not log.exists():
        return "-"
    rows = [json.loads(line) for line in log.read_text().splitlines() if line.strip()]
    n = max((r["best_so_far"] for r in rows), default=0)
    for r in rows:
        if r["n_tasks_star"] == n:
            return f"{n} tasks at r{r['restart']} i{r['iteration']}, {r['wall_time_s']:.0f} s"
    return "-"


def print_table(rows: list[dict]) -> None:
    print("| command | tasks encoded | wall time [s] | first best i* | path / lower bound | load |")
    print("|---|---|---|---|---|---|")
    for r in rows:
        s = r["summary"]
        ratio = (s.get("path") or {}).get("total_ratio")
        print(
            f"| `{r['command']}` | {s['tasks_solved']}/{s['n_tasks']} | {s['wall_time_s']:.1f} | "
            f"{first_full(r['command']) if 'partition' not in r['command'] else '-'} | "
            f"{ratio if ratio is None else f'{ratio:.2f}x'} | {r['load_1min']:.1f} |"
        )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", required=True, type=Path)
    ap.add_argument("--tasks", default="10", help="heading grid step [deg]: 1 = 181 tasks, 10 = 19")
    ap.add_argument("--seeds", default="0,1,2")
    ap.add_argument("--variants", default="paper,elitism,tasks,tasks-elitism,best")
    ap.add_argument("--partitions", default="", help="comma-separated k (or auto) for partitioned runs")
    ap.add_argument("--restarts", default=None)
    ap.add_argument("--iterations", default=None)
    ap.add_argument("--table-only", action="store_true", help="print the table of an existing DIR/ablation.json")
    args = ap.parse_args()
    if args.table_only:
        print_table(json.loads((args.out / "ablation.json").read_text()))
        return
    args.out.mkdir(parents=True, exist_ok=True)
    rows = []
    base = [sys.executable, "-m", "tshc", "reproduce", "exp3", "--tasks", args.tasks, "--no-figures", "--overwrite"]
    extra = []
    if args.restarts:
        extra += ["--restarts", args.restarts]
    if args.iterations:
        extra += ["--iterations", args.iterations]
    for seed in args.seeds.split(","):
        for v in [v for v in args.variants.split(",") if v]:
            d = args.out / f"t{args.tasks}_{v}_s{seed}"
            rows.append(run([*base, "--out", str(d), "--seed", seed, "--variant", v, "--quiet"], d / "summary.json"))
            s = rows[-1]["summary"]
            print(f"{v} seed {seed}: {s['tasks_solved']}/{s['n_tasks']} in {s['wall_time_s']:.1f} s", flush=True)
            (args.out / "ablation.json").write_text(json.dumps(rows, indent=1))
        for k in [k for k in args.partitions.split(",") if k]:
            d = args.out / f"t{args.tasks}_part{k}_s{seed}"
            cmd = [*base, "--out", str(d), "--seed", seed, "--partition", k, *extra, "--quiet"]
            rows.append(run(cmd, d / "summary.json"))
            s = rows[-1]["summary"]
            print(f"partition {k} seed {seed}: {s['tasks_solved']}/{s['n_tasks']} in {s['wall_time_s']:.1f} s")
            (args.out / "ablation.json").write_text(json.dumps(rows, indent=1))
    print_table(rows)


if __name__ == "__main__":
    main()
