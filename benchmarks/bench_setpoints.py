"""Final errors of ``Controller.drive`` on random heading setpoints: the goal-tuple choice by metres + radians
(``heading_weight=1``, the partition dispatcher's metric) against the tolerance-normalised choice (the default).

    python benchmarks/bench_setpoints.py CONTROLLER.json [--n 1000] [--seed 0] [--plan-only] [--json OUT.json]

Setpoints ``(0, 0, psi, 0)`` with psi uniform in [0, 360) deg (headings over 180 deg served by mirroring). Each
is driven closed loop (plan, act, the bicycle model) under both rules; the errors are the final state's from the
*requested* setpoint: distance [m] and wrapped heading [deg]. Prints median, p95 and max of each, and how many
setpoints end within the tolerances. ``--plan-only`` takes the error of the served task's certified reached goal
instead of driving (the drive reproduces the certificate, so the two agree; tests/test_exp3.py).
"""

from __future__ import annotations

import argparse
import json
import math
import time

import numpy as np

from tshc.online.controller import Controller

RULES = {"metres + radians (heading_weight 1 m/rad)": {"heading_weight": 1.0}, "tolerance-normalised": {}}


def run(path: str, n: int, seed: int, plan_only: bool = False) -> dict:
    ctl = Controller.load(path)
    rng = np.random.default_rng(seed)
    headings = rng.uniform(0.0, 360.0, n)
    out = {"controller": path, "n": n, "seed": seed, "n_goal_tuples": len(ctl.goal_tuples), "rules": {}}
    out["mode"] = "plan" if plan_only else "drive"
    for name, kw in RULES.items():
        t0 = time.perf_counter()
        pos, head, ok = [], [], 0
        for h in headings:
            sp = [0.0, 0.0, math.radians(h), 0.0]
            d = ctl.plan(sp, **kw).as_dict() if plan_only else ctl.drive(sp, **kw)
            pos.append(d["error"]["distance"])
            head.append(math.degrees(d["error"]["heading"]))
            ok += bool(d["certified"] if plan_only else d["solved"])
        pos_a, head_a = np.array(pos), np.array(head)
        out["rules"][name] = {
            "distance_m": {q: float(f(pos_a)) for q, f in _STATS.items()},
            "heading_deg": {q: float(f(head_a)) for q, f in _STATS.items()},
            "within_tolerance": ok,
            "wall_s": time.perf_counter() - t0,
        }
    return out


_STATS = {"median": np.median, "p95": lambda a: np.percentile(a, 95), "max": np.max}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("controller")
    ap.add_argument("--n", type=int, default=1000)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--plan-only", action="store_true")
    ap.add_argument("--json", default=None)
    a = ap.parse_args()
    r = run(a.controller, a.n, a.seed, a.plan_only)
    walls = ", ".join(f"{s['wall_s']:.1f} s" for s in r["rules"].values())
    print(
        f"{r['controller']}: {r['n_goal_tuples']} goal tuples, {r['n']} setpoints (seed {r['seed']}), "
        f"{r['mode']}; wall {walls}"
    )
    print("| rule | distance median / p95 / max [m] | heading median / p95 / max [deg] | within tolerance |")
    print("|---|---|---|---|")
    for name, s in r["rules"].items():
        d, h = s["distance_m"], s["heading_deg"]
        print(
            f"| {name} | {d['median']:.3f} / {d['p95']:.3f} / {d['max']:.3f} | "
            f"{h['median']:.3f} / {h['p95']:.3f} / {h['max']:.3f} | {s['within_tolerance']}/{r['n']} |"
        )
    if a.json:
        with open(a.json, "w", encoding="utf-8") as f:
            json.dump(r, f, indent=1)


if __name__ == "__main__":
    main()
