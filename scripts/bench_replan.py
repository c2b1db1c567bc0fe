#!/usr/bin/env python3
"""Benchmark replanning from a switch instant (:func:`gcs_bezier.planner.replan.replan`):
median and worst wall time of one replan, planning and certification together, next to the
first plan of the same mission, as a markdown table with the machine and the command.

Missions: the paper's example 1 planned at t = 0 with the obstacles known then and replanned
at 5.6 s (walker1 appears; the paper: 146 ms), then from that plan at 6.8 s (walker2 appears;
its "first plan" column is still the plan at t = 0), and the first 10 drones of swap16 and all of
swap50 replanned half way with nothing new (the cost of a replan itself). Warm: a replan as the
service makes it (started from the plan flown; the straight lines only if that finds none);
cold: the same piece planned from the straight lines alone. Both include the exact check.

    python scripts/bench_replan.py
    python scripts/bench_replan.py --repeat 3
"""

from __future__ import annotations

import argparse
import shlex
import statistics
import sys
import time
from pathlib import Path
from typing import Any

import yaml

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from gcs_bezier.bench import machine_line  # noqa: E402
from gcs_bezier.mission import Mission, parse_mission  # noqa: E402
from gcs_bezier.planner.fleet import plan_mission  # noqa: E402
from gcs_bezier.planner.replan import from_switch, replan, world_at  # noqa: E402


def _mission(name: str, drones: int | None = None) -> Mission:
    data: dict[str, Any] = yaml.safe_load((ROOT / "examples" / f"{name}.yaml").read_text())
    if drones is not None:
        data["drones"] = data["drones"][:drones]
    return parse_mission(data)


def _timed(fn: Any, repeat: int) -> tuple[float, float, Any]:
    times, out = [], None
    for _ in range(repeat):
        t = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t)
    return statistics.median(times), max(times), out


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--repeat", type=int, default=7, help="runs per row (default 7)")
    args = p.parse_args(argv)
    cases = [
        ("paper_ex1_two_drones", _mission("paper_ex1_two_drones"), 5.6, None),
        ("paper_ex1_two_drones, second", _mission("paper_ex1_two_drones"), 6.8, 5.6),
        ("swap16, first 10 drones", _mission("swap16", 10), None, None),
        ("swap50", _mission("swap50"), None, None),
    ]
    print(machine_line())
    print(f"`{shlex.join(['python', 'scripts/bench_replan.py', *sys.argv[1:]])}`\n")
    print(
        "| mission | drones | t_switch [s] | first plan median [ms] | warm replan median [ms] "
        "| warm max [ms] | warm certified | cold replan median [ms] | cold certified |"
    )
    print("|---|---|---|---|---|---|---|---|---|")
    for name, m, t_s, after in cases:
        m0 = world_at(m, 0.0)
        first_med, _, r0 = _timed(lambda m0=m0: plan_mission(m0), args.repeat)
        assert r0.plan is not None, r0.reason
        flown = r0.plan if after is None else replan(m, r0.plan, after).plan
        assert flown is not None
        t_s = t_s if t_s is not None else 0.5 * r0.plan.t_end
        med, worst, r = _timed(lambda m=m, f=flown, t_s=t_s: replan(m, f, t_s), args.repeat)
        cold_med, _, c = _timed(
            lambda m=m, f=flown, t_s=t_s: plan_mission(from_switch(m, f, t_s)), args.repeat
        )
        print(f"| {name} | {len(m.drones)} | {t_s:.2f} | {first_med * 1000:.1f} | "
              f"{med * 1000:.1f} | {worst * 1000:.1f} | {'yes' if r.plan else 'no'} | "
              f"{cold_med * 1000:.1f} | {'yes' if c.certified else 'no'} |")  # fmt: skip
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
