"""Experiment 2 over several seeds: per seed and study, restarts valid, wall time, the load average, and the
pole's behaviour. Prints one markdown table per study (the tables of docs/benchmarks.md).

Runs ``tshc.experiments.exp2.reproduce`` for each seed into ``--out/seed<S>`` (kept, with the figures), or into a
temporary directory that is removed afterwards when ``--out`` is not given.
Usage: ``python benchmarks/bench_exp2.py [--seeds 0,1,...] [--studies abc] [--out DIR] [--json]``.
"""

from __future__ import annotations

import argparse
import json
import statistics
import tempfile
from pathlib import Path

from tshc.experiments import exp2


def _fmt_t(v: float | None) -> str:
    return "-" if v is None else f"{v:.2f} s"


def _row(seed: int, st: dict) -> dict:
    prof = st["profiles"]
    return {
        "seed": seed,
        "restarts_valid": st["restarts_valid"],
        "wall_time_s": st["wall_time_s"],
        "load_1min": None if st["load_avg_before"] is None else st["load_avg_before"][0],
        "solved": st["controller"]["solved"],
        "goal_stretch_s": {n: p["goal_stretch_s"] for n, p in prof.items()},
        "upright_from_s": {n: p["upright_from_s"] for n, p in prof.items()},
        "saturated": {n: p["saturated_fraction_episode"] for n, p in prof.items()},
        "agrees": all(p["agrees_with_file"] for p in prof.values()),
        "libm_same_goal": all(p["libm"]["goal_step"] == p["goal_step"] for p in prof.values()),
        "libm_same_outcome": all(p["libm"]["same_outcome"] for p in prof.values()),
        "verify_ok": st["verify_ok"],
        **{k: st[k] for k in ("algorithm_output_solves", "literal_step41_stop", "iterates_solving") if k in st},
    }


def table(study: str, rows: list[dict]) -> str:
    """One markdown table for a study."""
    names = exp2.STUDIES[study][0]
    head = ["seed", "restarts valid", "wall time", "load (1 min)", "theta written solves"]
    head += [f"{exp2.TASK_LABELS[n]}: held (s), upright to 10 s from" for n in names]
    head += ["force saturated", "verify", "libm: same F = 1 step, same 10 s outcome"]
    if study == "c":
        head += ["Alg. 1 output solves", "literal step 41 stop solves both"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for r in rows:
        cells = [
            str(r["seed"]),
            f"{r['restarts_valid']}/3",
            f"{r['wall_time_s']:.1f} s",
            "-" if r["load_1min"] is None else f"{r['load_1min']:.1f}",
            ", ".join("yes" if s else "no" for s in r["solved"]),
        ]
        for n in names:
            g = r["goal_stretch_s"][n]
            held = "-" if g is None else f"{g[0]:.2f}-{g[1]:.2f}"
            cells.append(f"{held}, {_fmt_t(r['upright_from_s'][n])}")
        sat = [v for v in r["saturated"].values() if v is not None]
        cells.append(", ".join(f"{100 * v:.0f}%" for v in sat))
        cells.append("ok" if r["verify_ok"] and r["agrees"] else "FAILED")
        cells.append(f"{'yes' if r['libm_same_goal'] else 'no'}, {'yes' if r['libm_same_outcome'] else 'no'}")
        if study == "c":
            a = r.get("algorithm_output_solves")
            cells.append("-" if a is None else ", ".join("yes" if s else "no" for s in a))
            lit = r.get("literal_step41_stop") or []
            cells.append(" ".join("-" if x is None else ("yes" if x["solves_both"] else "no") for x in lit))
        lines.append("| " + " | ".join(cells) + " |")
    valid = [r["restarts_valid"] for r in rows]
    times = [r["wall_time_s"] for r in rows]
    lines.append("")
    lines.append(
        f"Seeds with 3/3 valid: {sum(v == 3 for v in valid)} of {len(rows)}; with >= 2/3: "
        f"{sum(v >= 2 for v in valid)}; restarts valid in all: {sum(valid)}/{3 * len(rows)}; median wall time "
        f"{statistics.median(times):.1f} s (max {max(times):.1f} s)."
    )
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    """Run the seeds and print the tables; exit status 1 if a controller file fails to verify."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", default="0,1,2,3,4,5,6,7,8,9", help="comma-separated seeds (default 0-9)")
    ap.add_argument("--studies", default="abc", help="studies to run (default abc)")
    ap.add_argument("--out", default=None, help="keep every run under this directory (default: a temp dir)")
    ap.add_argument("--json", action="store_true", help="also print one JSON object with all results")
    args = ap.parse_args(argv)
    seeds = [int(s) for s in args.seeds.split(",") if s.strip()]
    studies = tuple(dict.fromkeys(args.studies))
    rows: dict[str, list[dict]] = {s: [] for s in studies}
    with tempfile.TemporaryDirectory(prefix="tshc-exp2-") as tmp:
        base = Path(args.out) if args.out else Path(tmp)
        for seed in seeds:
            s = exp2.reproduce(base / f"seed{seed}", seed=seed, quiet=False, overwrite=True, studies=studies)
            for name, st in s["studies"].items():
                rows[name].append(_row(seed, st))
    for name in studies:
        print(f"\n### ({name}) {exp2.STUDIES[name][1]}\n")
        print(table(name, rows[name]))
    if args.json:
        print(json.dumps(rows))
    return 0 if all(r["verify_ok"] and r["agrees"] for rs in rows.values() for r in rs) else 1


if __name__ == "__main__":
    raise SystemExit(main())
