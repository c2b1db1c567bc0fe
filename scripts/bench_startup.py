#!/usr/bin/env python3
"""Benchmark the whole ``gcs-bezier plan`` process on a small mission, as a user runs it: the
median, least and most wall time of ``--runs`` runs (the interpreter's start, the imports, the
plan, its certification and the plan file), and the imports that cost most
(``python -X importtime``, which inflates a little), as a markdown table with the machine and
the command.

An installed package carries its bytecode (pip compiles it), and a source tree's first run
writes it. A shell with ``PYTHONDONTWRITEBYTECODE`` set never does, and every run then compiles
the project's modules again: the script compiles them first (``compileall``, into the package's
own ``__pycache__``), then times the runs with that bytecode and, interleaved with them, runs of
a copy of the package without its bytecode (its dependencies keep theirs), for comparison.

    python scripts/bench_startup.py
    python scripts/bench_startup.py --runs 25 examples/paper_ex2_five_drones.yaml
"""

from __future__ import annotations

import argparse
import compileall
import os
import shlex
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from gcs_bezier.bench import machine_line  # noqa: E402

TARGET = 0.3  # s, issue 11


def _command(mission: Path, out: Path) -> list[str]:
    return [sys.executable, "-m", "gcs_bezier", "plan", str(mission), "-o", str(out), "-q"]


def _time(cmd: list[str], env: dict[str, str], cwd: Path = ROOT) -> float:
    t0 = time.perf_counter()
    subprocess.run(cmd, env=env, check=True, stdout=subprocess.DEVNULL, cwd=cwd)
    return time.perf_counter() - t0


def _importtime(cmd: list[str], env: dict[str, str], top: int) -> list[tuple[int, str]]:
    """The ``top`` imports by their own time (microseconds, module)."""
    err = subprocess.run(
        [cmd[0], "-X", "importtime", *cmd[1:]],
        env=env,
        check=True,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
        cwd=ROOT,
    ).stderr
    rows = []
    for line in err.splitlines():
        parts = line.removeprefix("import time:").split("|")
        if len(parts) == 3 and parts[0].strip().isdigit():
            rows.append((int(parts[0]), parts[2].strip()))
    return sorted(rows, reverse=True)[:top]


def _row(name: str, times: list[float]) -> str:
    return f"| {name} | {statistics.median(times):.3f} | {min(times):.3f} | {max(times):.3f} |"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("mission", nargs="?", default="examples/paper_ex1_two_drones.yaml")
    ap.add_argument("--runs", type=int, default=15, help="runs of each kind (default 15)")
    ap.add_argument("--top", type=int, default=8, help="imports listed (default 8)")
    args = ap.parse_args(argv)
    mission = (ROOT / args.mission).resolve()
    package = ROOT / "gcs_bezier"
    compileall.compile_dir(str(package), quiet=1)
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPYCACHEPREFIX"}
    with tempfile.TemporaryDirectory() as tmp:
        cmd = _command(mission, Path(tmp) / "plan.json")
        copy = Path(tmp) / "src"  # first on the path, and the cwd (``-m`` puts it first)
        shutil.copytree(package, copy / "gcs_bezier", ignore=shutil.ignore_patterns("__pycache__"))
        cold = {**env, "PYTHONDONTWRITEBYTECODE": "1", "PYTHONPATH": str(copy)}
        _time(cmd, env)  # the disk's cache warmed for both kinds
        cached: list[float] = []
        source: list[float] = []
        for _ in range(args.runs):
            cached.append(_time(cmd, env))
            source.append(_time(cmd, cold, copy))
        imports = _importtime(cmd, env, args.top)
    shown = " ".join(shlex.quote(a) for a in ["python", *sys.argv])
    print(f"`{shown}`, {machine_line()}\n")
    print("| `gcs-bezier plan` process | median s | least s | most s |")
    print("|---|---|---|---|")
    print(_row("with its bytecode (as installed)", cached))
    print(_row("the package compiled from source every run", source))
    met = "met" if statistics.median(cached) <= TARGET else "**not met**"
    print(f"\nTarget {TARGET:g} s, with its bytecode: {met}.\n")
    print("| import (own time) | ms |")
    print("|---|---|")
    for us, module in imports:
        print(f"| `{module}` | {us / 1000:.1f} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
