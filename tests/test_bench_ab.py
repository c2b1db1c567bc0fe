"""``scripts/bench_ab.py``: a revision's planner against the tree's in one process. Against
HEAD itself (the same code, when the tree is clean) it runs every case on both packages, which
are distinct modules, and prints a ratio per case."""

from __future__ import annotations

import importlib.util
import math
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest

ROOT = Path(__file__).resolve().parent.parent


def _has_history() -> bool:
    probe = ["git", "-C", str(ROOT), "rev-parse", "--verify", "HEAD"]
    return subprocess.run(probe, capture_output=True).returncode == 0


@pytest.mark.skipif(not _has_history(), reason="not a git checkout: no revision to compare")
def test_bench_ab_times_both_packages_and_prints_a_ratio_per_case(capsys: Any) -> None:
    spec = importlib.util.spec_from_file_location("bench_ab", ROOT / "scripts" / "bench_ab.py")
    assert spec is not None and spec.loader is not None
    bench = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(bench)
    try:
        assert bench.main(["HEAD", "--repeat", "2"]) == 0
        old = sys.modules[f"{bench.OLD}.planner.fleet"]
        assert old.__file__ != sys.modules["gcs_bezier.planner.fleet"].__file__
    finally:
        for name in [m for m in sys.modules if m.split(".")[0] == bench.OLD]:
            del sys.modules[name]
    lines = capsys.readouterr().out.splitlines()
    rows = [line for line in lines if line.startswith(("| example", "| swap"))]
    assert [r.split("|")[1].strip() for r in rows] == [
        *bench.REPEATS,
        "swap16",
        "swap50",
        "swap50 replan",
    ]
    for r in rows:
        ratio = float(r.split("|")[4])
        assert math.isfinite(ratio) and ratio > 0
