"""Planner benchmark (``gcs-bezier bench`` and ``scripts/bench_planner.py``).

Runs each mission with each constraint strategy several times, interleaved (strategy A, B, C,
A, B, C, ...) so that a noisy shared machine slows all of them alike, and reports the median
planning time with iterations, cost, duration and the certified minimum separation. Times are
for planning only; the exact check that follows every plan is timed separately.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import sys
import time
from typing import Any

from .example_missions import examples_dir
from .mission import MissionError, load_mission
from .planner.fleet import plan_mission
from .planner.scp import SOLVERS

DEFAULT_STRATEGIES = ("hull", "elevate:4", "subdivide:4", "subdivide:8", "adaptive")
EXAMPLES = ("paper_ex1_two_drones", "paper_ex2_five_drones", "swap16", "swap50")


def machine() -> dict[str, Any]:
    """What the numbers were measured on."""
    cpu = platform.processor() or platform.machine()
    try:
        with open("/proc/cpuinfo", encoding="utf-8") as fh:
            for line in fh:
                if line.startswith("model name"):
                    cpu = line.split(":", 1)[1].strip()
                    break
    except OSError:
        pass
    return {
        "cpu": cpu,
        "cores": os.cpu_count(),
        "python": platform.python_version(),
        "system": f"{platform.system()} {platform.release()}",
    }


def machine_line() -> str:
    """``machine()`` as one line: CPU model, cores and Python version."""
    info = machine()
    return f"{info['cpu']}, {info['cores']} cores, Python {info['python']}"


def bench_mission(
    path: str | os.PathLike,
    strategies: tuple[str, ...],
    repeat: int,
    solver: str = "auto",
    progress=None,
) -> list[dict[str, Any]]:
    """Median planning time and plan quality for each strategy on one mission."""
    mission = load_mission(path)
    times: dict[str, list[float]] = {s: [] for s in strategies}
    last: dict[str, Any] = {}
    for rep in range(repeat):
        for strategy in strategies:
            t0 = time.perf_counter()
            result = plan_mission(mission, strategy, solver=solver)
            times[strategy].append(result.stats.get("solve_time_s", time.perf_counter() - t0))
            last[strategy] = result
            if progress:
                progress(mission.name, strategy, rep + 1, repeat)
    rows = []
    for strategy in strategies:
        r = last[strategy]
        st = r.stats
        rows.append(
            {
                "mission": mission.name,
                "drones": len(mission.drones),
                "constraints": strategy,
                "solver": solver,
                "median_ms": round(statistics.median(times[strategy]) * 1e3, 2),
                "min_ms": round(min(times[strategy]) * 1e3, 2),
                "repeat": repeat,
                "certified": bool(r.certified),
                "iterations": st.get("iterations"),
                "cost": st.get("cost"),
                "duration": st.get("duration"),
                "min_separation": st.get("min_separation"),
                "qp_rows": st.get("qp_rows"),
                "reason": "" if r.certified else r.reason,
            }
        )
    return rows


def format_table(rows: list[dict[str, Any]]) -> str:
    """Markdown table, with cost relative to subdivide:8 of the same mission."""
    ref = {
        r["mission"]: r["cost"]
        for r in rows
        if r["constraints"] == "subdivide:8" and r["certified"] and r["cost"]
    }
    head = (
        "| mission | drones | constraints | median ms | min ms | iterations | duration s | cost"
        " | cost vs subdivide:8 | min separation m | certified |"
    )
    out = [head, "|" + "---|" * 11]
    for r in rows:
        if r["certified"]:
            rel = (
                f"{100 * (r['cost'] / ref[r['mission']] - 1):+.2f}%" if r["mission"] in ref else ""
            )
            out.append(
                f"| {r['mission']} | {r['drones']} | {r['constraints']} | {r['median_ms']:.1f}"
                f" | {r['min_ms']:.1f} | {r['iterations']} | {r['duration']:.3f}"
                f" | {r['cost']:.6g} | {rel}"
                f" | {r['min_separation']:.4f} | yes |"
            )
        else:
            why = r["reason"].split(" (")[0].split(":")[0][:70]
            out.append(
                f"| {r['mission']} | {r['drones']} | {r['constraints']} | {r['median_ms']:.1f}"
                f" | {r['min_ms']:.1f} | {r['iterations']} | | | | | no ({why}) |"
            )
    return "\n".join(out)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(
        prog="gcs-bezier bench",
        description="Median planning time per constraint strategy, side by side in one run.",
    )
    ap.add_argument(
        "missions",
        nargs="*",
        help="mission files (default: the four examples)",
    )
    ap.add_argument("--repeat", type=int, default=11, help="runs per strategy (default 11)")
    ap.add_argument(
        "--constraints",
        default=",".join(DEFAULT_STRATEGIES),
        help="comma-separated strategies (default: %(default)s)",
    )
    ap.add_argument("--solver", default="auto", choices=SOLVERS)
    ap.add_argument("--json", action="store_true", help="print JSON instead of a table")
    args = ap.parse_args(argv)
    if args.repeat < 1:
        ap.error("--repeat must be >= 1")
    missions = args.missions or [str(examples_dir() / f"{e}.yaml") for e in EXAMPLES]
    strategies = tuple(s.strip() for s in args.constraints.split(",") if s.strip())
    rows: list[dict[str, Any]] = []

    def progress(name: str, strategy: str, rep: int, total: int) -> None:
        if sys.stderr.isatty():
            print(f"\r{name}: {strategy} run {rep}/{total}\033[K", end="", file=sys.stderr)

    try:
        for m in missions:
            rows.extend(bench_mission(m, strategies, args.repeat, args.solver, progress))
    except MissionError as exc:
        print(f"bench: {exc}", file=sys.stderr)
        return 2
    if sys.stderr.isatty():
        print("\r\033[K", end="", file=sys.stderr)
    if args.json:
        print(json.dumps({"machine": machine(), "rows": rows}, indent=1))
    else:
        print(f"machine: {machine_line()}")
        print(format_table(rows))
    return 0
