"""Rollout throughput of the numba and numpy backends (see ``tshc.engine.bench``); prints to stdout only.

Usage: ``python benchmarks/bench_throughput.py [--json] [--candidates 1000] [--tasks 181] [--t-max 1000]
[--repeat 3] [--numpy-candidates 20]`` (the same options as ``tshc bench``).
"""

from __future__ import annotations

import sys

from tshc.cli.bench import bench

if __name__ == "__main__":
    bench.main(args=sys.argv[1:], prog_name="bench_throughput.py")
