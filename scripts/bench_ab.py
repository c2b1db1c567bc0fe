#!/usr/bin/env python3
"""Planner speed of this tree against a git revision, in one process, calls alternated.

On a shared machine the speed of the same code drifts by tens of percent within minutes, so two
benchmark runs at different moments do not compare. This script extracts the revision's
``gcs_bezier`` package (``git archive``) under another name into a temporary folder, imports
both, and times each case on both alternately (A B, B A, ...): both see the same machine. It
prints per case the medians and the ratio of this tree to the revision (below 1: faster now),
with the machine and the command, as a markdown table.

Cases: the paper's example 1 (planning alone, ``stats.solve_time_s``), its replan at 5.6 s
(walker1 appears; planning and certification, as the service waits for it) and its second
at 6.8 s from the plan the first gave (walker2 appears), the exact check of
its first plan, example 2 (minimum time, planning alone), swap16 and swap50, and swap50's
replan half way (as bench_replan.py's: planning from the plan flown, and certification).

    python scripts/bench_ab.py 03e1457
    python scripts/bench_ab.py HEAD~3 --repeat 60
"""

from __future__ import annotations

import argparse
import importlib
import shlex
import statistics
import subprocess
import sys
import tarfile
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

import yaml

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from gcs_bezier.bench import machine_line  # noqa: E402

OLD = "gcs_bezier_rev"  # the revision's package, renamed: its imports are relative
EXAMPLES = ("paper_ex1_two_drones", "paper_ex2_five_drones", "swap16", "swap50")
REPEATS = {
    "example 1": 60,
    "example 1 replan": 40,
    "example 1 second replan": 40,
    "example 1 check": 40,
    "example 2": 20,
}


def extract(rev: str, into: Path) -> None:
    """The revision's ``gcs_bezier`` package as ``into / OLD``."""
    archive = subprocess.run(
        ["git", "-C", str(ROOT), "archive", "--format=tar", rev, "gcs_bezier"],
        check=True,
        capture_output=True,
    ).stdout
    tar = into / "rev.tar"
    tar.write_bytes(archive)
    with tarfile.open(tar) as t:  # our own archive; the filter exists from Python 3.11.4
        kw = {"filter": "data"} if hasattr(tarfile, "data_filter") else {}
        t.extractall(into, **kw)  # type: ignore[arg-type]
    (into / "gcs_bezier").rename(into / OLD)


def cases(pkg: str) -> dict[str, Callable[[], float]]:
    """Each case of package ``pkg`` as a function returning the seconds it measured."""
    mission = importlib.import_module(f"{pkg}.mission")
    fleet = importlib.import_module(f"{pkg}.planner.fleet")
    replan = importlib.import_module(f"{pkg}.planner.replan")
    checker = importlib.import_module(f"{pkg}.checker")
    ms = {
        n: mission.parse_mission(yaml.safe_load((ROOT / "examples" / f"{n}.yaml").read_text()))
        for n in EXAMPLES
    }
    ex1 = ms["paper_ex1_two_drones"]
    first = fleet.plan_mission(replan.world_at(ex1, 0.0)).plan
    after = replan.replan(ex1, first, 5.6).plan  # flown from 5.6 s on
    swap50 = fleet.plan_mission(ms["swap50"]).plan

    def timed(fn: Callable[[], object]) -> float:
        t = time.perf_counter()
        fn()
        return time.perf_counter() - t

    return {
        "example 1": lambda: fleet.plan_mission(ex1).stats["solve_time_s"],
        "example 1 replan": lambda: timed(lambda: replan.replan(ex1, first, 5.6)),
        "example 1 second replan": lambda: timed(lambda: replan.replan(ex1, after, 6.8)),
        "example 1 check": lambda: timed(lambda: checker.check_plan(first, ex1)),
        "example 2": lambda: fleet.plan_mission(ms["paper_ex2_five_drones"]).stats["solve_time_s"],
        "swap16": lambda: fleet.plan_mission(ms["swap16"]).stats["solve_time_s"],
        "swap50": lambda: fleet.plan_mission(ms["swap50"]).stats["solve_time_s"],
        "swap50 replan": lambda: timed(
            lambda: replan.replan(ms["swap50"], swap50, 0.5 * swap50.t_end)
        ),
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("rev", help="the git revision to compare with (e.g. a commit or HEAD~3)")
    ap.add_argument("--repeat", type=int, help="runs per case and side (default: per case)")
    args = ap.parse_args(argv)
    with tempfile.TemporaryDirectory() as tmp:
        extract(args.rev, Path(tmp))
        sys.path.insert(0, tmp)
        old, new = cases(OLD), cases("gcs_bezier")
        print(machine_line())
        print(f"`{shlex.join(['python', 'scripts/bench_ab.py', *sys.argv[1:]])}`\n")
        print(f"| case | {args.rev} median [ms] | this tree median [ms] | ratio (this / then) |")
        print("|---|---|---|---|")
        for name, run_old in old.items():
            run_new = new[name]
            for f in (run_old, run_new):  # warm both: caches, first imports
                f()
                f()
            a: list[float] = []
            b: list[float] = []
            for i in range(args.repeat or REPEATS.get(name, 10)):
                pair = (run_old, a), (run_new, b)
                for f, out in pair if i % 2 else pair[::-1]:
                    out.append(f())
            ma, mb = statistics.median(a), statistics.median(b)
            print(f"| {name} | {1000 * ma:.2f} | {1000 * mb:.2f} | {mb / ma:.2f} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
