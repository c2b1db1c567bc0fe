#!/usr/bin/env python3
"""Benchmark the cyclic garbage collector's stall of the event loop, with and without the
heap frozen as a flight freezes it (:mod:`gcs_bezier.service.heap`).

A full (generation 2) collection walks every tracked object of the process, and nothing else
runs meanwhile. Measured here: the tracked objects after importing what ``gcs-bezier fly``
imports, and the median and worst time of ``gc.collect()`` (a full collection) over
``--repeat`` runs, as the process stands, with ``--extra`` more small containers alive (a long
test session or a long-running daemon), and with the heap frozen; printed as a markdown table
with the machine and the command.

    python scripts/bench_gc.py
    python scripts/bench_gc.py --extra 500000 --repeat 9
"""

from __future__ import annotations

import argparse
import gc
import shlex
import statistics
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import gcs_bezier.cli  # noqa: E402,F401  (what fly imports)
import gcs_bezier.service  # noqa: E402,F401
from gcs_bezier.bench import machine_line  # noqa: E402
from gcs_bezier.service.heap import frozen_heap  # noqa: E402


def _collect_times(repeat: int) -> tuple[float, float]:
    times = []
    for _ in range(repeat):
        t = time.perf_counter()
        gc.collect()
        times.append(time.perf_counter() - t)
    return statistics.median(times), max(times)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--repeat", type=int, default=7, help="collections per row (default 7)")
    p.add_argument("--extra", type=int, default=200_000,
                   help="small containers added for the grown heap (default 200000)")  # fmt: skip
    args = p.parse_args(argv)
    rows = []
    gc.collect()
    rows.append(("after fly's imports", len(gc.get_objects()), *_collect_times(args.repeat)))
    keep = [[i] for i in range(args.extra)]
    rows.append(("and a grown heap", len(gc.get_objects()), *_collect_times(args.repeat)))
    with frozen_heap():
        walked = len(gc.get_objects())
        rows.append(("heap frozen (a flight)", walked, *_collect_times(args.repeat)))
    del keep
    print(machine_line())
    print(f"`{shlex.join(['python', 'scripts/bench_gc.py', *sys.argv[1:]])}`\n")
    print("| heap | objects walked | full collection median [ms] | max [ms] |")
    print("|---|---|---|---|")
    for what, n, med, worst in rows:
        print(f"| {what} | {n:,} | {med * 1000:.1f} | {worst * 1000:.1f} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
