"""Rollout throughput of the numba kernel in float64 and float32 (see ``tshc.engine.bench``); prints to stdout only.

Usage: ``python benchmarks/bench_throughput.py [--json] [--n 1000] [--tasks 181] [--t-max 1000] [--repeat 3]``
(the same options as ``tshc bench``).
"""

from __future__ import annotations

import sys

from tshc.cli.bench import bench

if __name__ == "__main__":
    bench.main(args=sys.argv[1:], prog_name="bench_throughput.py")
