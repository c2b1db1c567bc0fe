#!/usr/bin/env python3
"""How planning time grows with the fleet: layered antipodal swaps of 25 drones per layer.

Each layer is a circle of radius 25 m (neighbours 6.3 m apart) 4 m above the next; every drone
flies rest to rest to the antipodal point of its own layer in 30 s, so all drones of a layer
meet at its centre at once. Missions are built in memory (like examples/swap50.yaml). Reports
the median planning time and, apart, the median time of the exact check (certification).

Usage: python scripts/bench_scaling.py [--layers 1,2,4,8] [--repeat 3] [--size-limit-gib G]

``--size-limit-gib`` raises the mission size limit (``limits.MAX_PROBLEM_BYTES``) for the run:
its memory estimate counts rows for every drone pair and refuses 500 drones at the default.
"""

from __future__ import annotations

import argparse
import statistics
import time

import numpy as np

from gcs_bezier import limits
from gcs_bezier.bench import machine_line
from gcs_bezier.checker import check_plan
from gcs_bezier.mission import parse_mission
from gcs_bezier.planner.fleet import plan_mission


def layered_swap(layers: int, per_layer: int = 25, radius: float = 25.0):
    drones = []
    for layer in range(layers):
        z = -5.0 - 4.0 * layer
        for k in range(per_layer):
            a = 2 * np.pi * k / per_layer
            start = [radius * np.cos(a), radius * np.sin(a), z]
            goal = [-start[0], -start[1], z]
            drones.append(
                {
                    "id": f"d{len(drones) + 1}",
                    "start": {"position": start},
                    "goal": {"position": goal},
                }
            )
    return parse_mission(
        {
            "name": f"swap{len(drones)}",
            "planner": {"duration": 30.0},
            "limits": {"v_max": 5.0, "a_max": 4.0, "safety_distance": 1.5},
            "drones": drones,
        }
    )


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--layers", default="1,2,4,8")
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--size-limit-gib", type=float, default=None)
    args = ap.parse_args()
    if args.size_limit_gib is not None:
        limits.MAX_PROBLEM_BYTES = int(args.size_limit_gib * 2**30)
    print(f"machine: {machine_line()}")
    print(
        "| drones | median planning ms | median certification ms | iterations | certified"
        " | min separation m |"
    )
    print("|---|---|---|---|---|---|")
    for layers in (int(x) for x in args.layers.split(",")):
        mission = layered_swap(layers)
        times, checks, result = [], [], None
        for _ in range(args.repeat):
            result = plan_mission(mission)
            times.append(result.stats["solve_time_s"])
            if result.plan is not None:
                t0 = time.perf_counter()
                check_plan(result.plan, mission)
                checks.append(time.perf_counter() - t0)
        assert result is not None
        sep = result.stats.get("min_separation")
        check_ms = f"{1e3 * statistics.median(checks):.0f}" if checks else ""
        print(
            f"| {len(mission.drones)} | {1e3 * statistics.median(times):.0f} | {check_ms}"
            f" | {result.stats.get('iterations')} | {'yes' if result.certified else 'no'}"
            f" | {sep if sep is not None else ''} |"
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
