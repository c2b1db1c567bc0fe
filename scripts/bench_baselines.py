#!/usr/bin/env python3
"""Ours against the baselines of ``planner.method``: nlp, grid:1 and ipopt (gridded, 1 s).

Usage: python scripts/bench_baselines.py [MISSION ...] [--repeat N]

Every method plans the same mission at the same fixed duration: the mission's, or for
``duration: min`` the one ours finds (the baselines plan at a fixed duration only; ours with
``duration: min`` is listed too). Runs are interleaved (ours, nlp, grid:1, ipopt, ours, ...) so
that a noisy shared machine slows all alike; times are planning only (``solve_time_s``: from
the mission to the control points, the problem's construction included, the exact check that
follows every plan not included). Ratios are of medians of this one run. Prints a markdown
table (for docs/benchmarks.md) with the machine and the targets of issue 11.
"""

from __future__ import annotations

import argparse
import importlib.util
import statistics
import sys
from pathlib import Path
from typing import Any

from gcs_bezier.bench import examples_dir, machine_line
from gcs_bezier.mission import Mission, load_mission
from gcs_bezier.planner.fleet import PlanResult, plan_mission

METHODS = ("qp", "nlp", "grid:1", "ipopt:1")
DEFAULT_MISSIONS = ("paper_ex2_five_drones", "paper_ex1_two_drones")
NLP_SPEEDUP, NLP_COST, IPOPT_SPEEDUP = 50.0, 0.03, 20.0  # issue 11's targets on example 2


def with_method(mission: Mission, method: str, duration: float | str) -> Mission:
    planner = mission.planner.model_copy(update={"method": method, "duration": duration})
    return mission.model_copy(update={"planner": planner})


def bench(path: Path, repeat: int) -> tuple[list[dict[str, Any]], float]:
    """Rows of one mission; the fixed duration all methods planned at."""
    mission = load_mission(path)
    cases: list[tuple[str, Mission]] = []
    if mission.planner.duration == "min":
        first = plan_mission(mission)
        if first.plan is None:
            raise SystemExit(f"{path}: ours found no plan: {first.reason}")
        duration = float(first.stats["duration"])
        cases.append(("qp (duration: min)", mission))
    else:
        duration = float(mission.planner.duration)
    have_casadi = importlib.util.find_spec("casadi") is not None
    for method in METHODS:
        if method.startswith("ipopt") and not have_casadi:
            continue
        cases.append((method, with_method(mission, method, duration)))
    times: dict[str, list[float]] = {name: [] for name, _ in cases}
    last: dict[str, PlanResult] = {}
    for _ in range(repeat):
        for name, m in cases:
            result = plan_mission(m)
            times[name].append(float(result.stats.get("solve_time_s", float("nan"))))
            last[name] = result
    rows = []
    for name, _ in cases:
        r, st = last[name], last[name].stats
        rows.append(
            {
                "mission": mission.name,
                "method": name,
                "duration": st.get("duration"),
                "median_ms": 1000 * statistics.median(times[name]),
                "iterations": st.get("iterations"),
                "cost": st.get("cost"),
                "min_separation": st.get("min_separation"),
                "certified": r.certified,
                "reason": r.report.verdict() if r.report is not None else r.reason,
                "status": st.get("solver_status"),
            }
        )
    if not have_casadi:
        rows.append(
            {
                "mission": mission.name,
                "method": "ipopt:1",
                "reason": "skipped: casadi is not installed (pip install 'gcs-bezier[bench]')",
            }
        )
    return rows, duration


def fmt(x: Any, spec: str) -> str:
    """``x`` formatted by ``spec``; blank for None (a cell of a markdown table)."""
    return "" if x is None else format(x, spec)


def table(rows: list[dict[str, Any]]) -> list[str]:
    out = [
        "| mission | method | duration s | median ms | time / ours | iterations | cost "
        "| cost vs ours | min separation m | certified |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    ours = {r["mission"]: r for r in rows if r["method"] == "qp"}
    for r in rows:
        base = ours.get(r["mission"])
        ratio = cost = ""
        if base and r.get("median_ms") is not None and r["method"] != "qp":
            x = r["median_ms"] / base["median_ms"]
            ratio = f"{x:.0f}x" if x >= 10 else f"{x:.1f}x"
        if base and r.get("cost") is not None and base.get("cost"):
            cost = f"{100 * (r['cost'] / base['cost'] - 1):+.2f}%"
        if r.get("certified") is None:
            cert = r.get("reason", "")
        elif r["certified"]:
            cert = "yes"
        else:
            cert = f"**no** ({r['reason'].removeprefix('NOT CERTIFIED: ')})"
        out.append(
            f"| {r['mission']} | {r['method']} | {fmt(r.get('duration'), '.3f')} "
            f"| {fmt(r.get('median_ms'), '.1f')} | {ratio} | {fmt(r.get('iterations'), 'd')} "
            f"| {fmt(r.get('cost'), '.6g')} | {cost} | {fmt(r.get('min_separation'), '.4f')} "
            f"| {cert} |"
        )
    return out


def targets(rows: list[dict[str, Any]]) -> list[str]:
    """Issue 11's comparison targets on example 2, met or not (marked), with the numbers."""
    by = {r["method"]: r for r in rows if r["mission"] == "paper_ex2_five_drones"}
    ours = by.get("qp")
    if ours is None:
        return []
    out = ["| target | measured | met |", "|---|---|---|"]
    nlp = by.get("nlp")
    if nlp is not None:
        speed = nlp["median_ms"] / ours["median_ms"]
        gap = abs(nlp["cost"] / ours["cost"] - 1) if nlp.get("cost") else float("inf")
        both = ours["certified"] and nlp["certified"]
        met = speed >= NLP_SPEEDUP and gap <= NLP_COST and both
        out.append(
            f"| ours vs nlp on example 2: >= {NLP_SPEEDUP:.0f}x faster, cost within "
            f"{100 * NLP_COST:.0f}%, both certified | {speed:.0f}x, cost {100 * gap:.2f}% apart, "
            f"certified: ours {'yes' if ours['certified'] else 'no'}, nlp "
            f"{'yes' if nlp['certified'] else 'no'} | {'yes' if met else '**no**'} |"
        )
    ipopt = by.get("ipopt:1")
    if ipopt is not None and ipopt.get("median_ms") is not None:
        speed = ipopt["median_ms"] / ours["median_ms"]
        met = speed >= IPOPT_SPEEDUP and ours["certified"] and not ipopt["certified"]
        out.append(
            f"| ours vs ipopt gridded (1 s) on example 2: >= {IPOPT_SPEEDUP:.0f}x faster, ours "
            f"certified where theirs is not | {speed:.0f}x, certified: ours "
            f"{'yes' if ours['certified'] else 'no'}, ipopt "
            f"{'yes' if ipopt['certified'] else 'no'} (min separation "
            f"{fmt(ipopt.get('min_separation'), '.3f')} m) | {'yes' if met else '**no**'} |"
        )
    elif ipopt is not None:
        out.append(f"| ours vs ipopt gridded on example 2 | {ipopt['reason']} | **no** |")
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("missions", nargs="*", help="mission files (default: the paper's examples)")
    ap.add_argument("--repeat", type=int, default=5, help="runs per method (median)")
    args = ap.parse_args(argv)
    paths = [Path(p) for p in args.missions] or [
        examples_dir() / f"{name}.yaml" for name in DEFAULT_MISSIONS
    ]
    rows: list[dict[str, Any]] = []
    for path in paths:
        got, duration = bench(path, args.repeat)
        rows += got
        print(f"{path.name}: all methods at duration {duration:.6g} s", file=sys.stderr)
    print(f"Machine: {machine_line()}\n")
    print("\n".join(table(rows)))
    lines = targets(rows)
    if lines:
        print("\n" + "\n".join(lines))
    return 0


if __name__ == "__main__":
    sys.exit(main())
