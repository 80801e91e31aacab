"""Experiment 4 over seeds 0..4 (or ``--seeds``): per-seed wall time and restarts solved, and the median.

Runs ``tshc.experiments.exp4.reproduce`` into a temporary directory that is removed afterwards, so it writes
nothing outside stdout. Usage: ``python benchmarks/bench_exp4.py [--seeds 0,1,2,3,4] [--n N] [--json]``.
"""

from __future__ import annotations

import argparse
import json
import statistics
import tempfile
from pathlib import Path

from tshc.experiments import exp4


def main(argv: list[str] | None = None) -> int:
    """Run the seeds; exit status 1 if some seed had no solved restart."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", default="0,1,2,3,4", help="comma-separated seeds (default 0,1,2,3,4)")
    ap.add_argument("--n", type=int, default=None, help="candidates per iteration (default: exp4 CONFIG)")
    ap.add_argument("--json", action="store_true", help="also print one JSON object with all results")
    args = ap.parse_args(argv)
    seeds = [int(s) for s in args.seeds.split(",") if s.strip()]
    rows = []
    with tempfile.TemporaryDirectory(prefix="tshc-exp4-") as tmp:
        for seed in seeds:
            s = exp4.reproduce(Path(tmp) / f"seed{seed}", seed=seed, n=args.n, quiet=True)
            rows.append(
                {
                    "seed": seed,
                    "wall_time_s": s["wall_time_s"],
                    "restarts_solved": s["restarts_solved"],
                    "best_paths_m": [r["best_path_m"] for r in s["restarts"] if r["solved"]],
                    "theta_star_solved": s["task_result"]["solved"],
                    "verify_ok": s["verify_ok"],
                    "rollout_steps_per_s": s["rollout_steps_per_s"],
                    "compile_s": s["compile_s"],
                }
            )
            r = rows[-1]
            print(
                f"seed {seed}: {r['wall_time_s']:6.1f} s  restarts solved {r['restarts_solved']:2d}/"
                f"{s['n_restarts']}  theta* solved {r['theta_star_solved']}  verify "
                f"{'ok' if r['verify_ok'] else 'FAILED'}  {r['rollout_steps_per_s']:.3g} rollout-steps/s",
                flush=True,
            )
    med = statistics.median(r["wall_time_s"] for r in rows)
    all_solved = all(r["restarts_solved"] > 0 for r in rows)
    print(
        f"median wall time {med:.1f} s over {len(rows)} seeds (n {s['n']}, t_max {s['t_max']}); "
        f"every seed solved by >= 1 restart: {all_solved}"
    )
    if args.json:
        print(
            json.dumps(
                {
                    "seeds": rows,
                    "median_wall_time_s": med,
                    "all_seeds_solved": all_solved,
                    "n": s["n"],
                    "t_max": s["t_max"],
                    "scale": s["scale"],
                }
            )
        )
    return 0 if all_solved else 1


if __name__ == "__main__":
    raise SystemExit(main())
