"""Rollout throughput of the dynamic single-track model against the kinematic bicycle, in one process.

The same random networks (theta ~ N(0, 0.5^2)) on both models for Experiment 5's task sets (tshc.experiments.exp5):
``grid`` (19 heading changes, up to 4000 steps) and ``dyn`` (lane changes at 60-100 km/h and a 90 deg turn), the
generated numba kernels, kernels compiled before timing; best of ``--repeat`` per model, in float32 and float64.

    python benchmarks/bench_exp5_models.py [--candidates 64] [--repeat 3] [--json]
"""

from __future__ import annotations

import argparse
import json

from tshc.experiments.exp5 import throughput


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--candidates", type=int, default=64)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--json", action="store_true", help="print the raw measurements as JSON")
    a = ap.parse_args()
    rows = [
        throughput(which, n=a.candidates, repeat=a.repeat, precision=prec)
        for which in ("grid", "dyn")
        for prec in ("float32", "float64")
    ]
    if a.json:
        print(json.dumps(rows, indent=1))
        return
    print("| tasks | precision | kinematic M steps/s | single_track M steps/s | kinematic / single_track |")
    print("|---|---|---|---|---|")
    for r in rows:
        k, s = r["kinematic_bicycle"]["steps_per_s"], r["single_track"]["steps_per_s"]
        ratio = r["ratio_kinematic_over_dynamic"]
        print(f"| {r['tasks']} | {r['precision']} | {k / 1e6:.2f} | {s / 1e6:.2f} | {ratio:.2f} |")


if __name__ == "__main__":
    main()
