#!/usr/bin/env python3
"""The receding horizon offline (:func:`gcs_bezier.planner.horizon.plan_receding`) on the
examples with a horizon added, next to the whole-way plan of each: arrival (the end of the
joined plan), pieces planned (certified), the longest replan and the total wall time, and the
exact minimum separation of the joined plan, as the markdown table of ``docs/planner.md``
with the machine and the command. Every plan is checked by the exact checker against the
whole mission. The arrivals are deterministic; the times are one run each.

    python scripts/bench_horizon.py
    python scripts/bench_horizon.py --only swap16
"""

from __future__ import annotations

import argparse
import shlex
import sys
import time
from pathlib import Path
from typing import Any

import yaml

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from gcs_bezier.bench import machine_line  # noqa: E402
from gcs_bezier.checker import check_plan  # noqa: E402
from gcs_bezier.mission import Mission, parse_mission  # noqa: E402
from gcs_bezier.planner.fleet import plan_mission  # noqa: E402
from gcs_bezier.planner.horizon import plan_receding  # noqa: E402

#: example -> the horizons (length, period) tried on it
CASES: dict[str, list[tuple[float, float]]] = {
    "paper_ex1_two_drones": [(5.0, 1.5)],
    "paper_ex2_five_drones": [(4.0, 1.0), (6.0, 2.0)],
    "swap16": [(6.0, 2.0), (8.0, 2.0)],
    "swap50": [(8.0, 2.0)],
}


def _mission(name: str, horizon: tuple[float, float] | None = None) -> Mission:
    data: dict[str, Any] = yaml.safe_load((ROOT / "examples" / f"{name}.yaml").read_text())
    if horizon is not None:
        data["planner"]["horizon"] = {"length": horizon[0], "period": horizon[1]}
    return parse_mission(data)


def _ms(seconds: float) -> str:
    return f"{seconds * 1000:.0f} ms" if seconds < 1.0 else f"{seconds:.2f} s"


def _whole_way(name: str) -> str:
    m = _mission(name)
    plan_mission(m)  # the caches of this size warmed, as a flight's first plan has them
    t = time.perf_counter()
    r = plan_mission(m)
    took = time.perf_counter() - t
    if r.plan is None:
        return f"| `{name}` | whole way | not planned | 1 (0) | {_ms(took)} | {_ms(took)} | - |"
    sep = check_plan(r.plan, m).min_separation
    label = "whole way (min time)" if m.planner.duration == "min" else "whole way"
    return (
        f"| `{name}` | {label} | {r.plan.t_end:.2f} s | 1 ({int(r.certified)}) | {_ms(took)} "
        f"| {_ms(took)} | {sep:.3f} m |"
    )


def _receding(name: str, horizon: tuple[float, float]) -> str:
    m = _mission(name, horizon)
    t = time.perf_counter()
    r = plan_receding(m)
    took = time.perf_counter() - t
    h = f"{horizon[0]:g} / {horizon[1]:g} s"
    pieces = f"{len(r.steps)} ({sum(s.certified for s in r.steps)})"
    longest = _ms(max(s.solve_time_s for s in r.steps))
    if r.plan is None or r.report is None:
        return (
            f"| `{name}` | {h} | not reached: {r.reason} | {pieces} | {longest} | {_ms(took)} | - |"
        )
    sep = r.report.min_separation
    return (
        f"| `{name}` | {h} | {r.plan.t_end:.2f} s | {pieces} | {longest} | {_ms(took)} "
        f"| {sep:.3f} m |"
    )


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--only", choices=sorted(CASES), help="one example")
    args = ap.parse_args(argv)
    shown = shlex.join(["python", "scripts/bench_horizon.py", *(argv or sys.argv[1:])])
    print(f"`{shown}`, {machine_line()}\n")
    print(
        "| Example | horizon H / P | arrival | pieces planned (certified) | longest replan "
        "| total | min separation |"
    )
    print("|---|---|---|---|---|---|---|")
    for name, horizons in CASES.items():
        if args.only and name != args.only:
            continue
        print(_whole_way(name), flush=True)
        for horizon in horizons:
            print(_receding(name, horizon), flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
