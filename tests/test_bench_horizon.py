"""``scripts/bench_horizon.py``: the receding horizon offline next to the whole-way plan, as
the table of ``docs/planner.md``."""

from __future__ import annotations

import importlib.util
import re
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parent.parent


def test_bench_horizon_prints_the_whole_way_and_the_horizon_rows(capsys: Any) -> None:
    spec = importlib.util.spec_from_file_location(
        "bench_horizon", ROOT / "scripts" / "bench_horizon.py"
    )
    assert spec is not None and spec.loader is not None
    bench = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(bench)
    assert bench.main(["--only", "paper_ex1_two_drones"]) == 0
    out = capsys.readouterr().out
    row = r"^\| `paper_ex1_two_drones` \| (.+?) \| ([0-9.]+) s \| (\d+) \((\d+)\)"
    rows = re.findall(row, out, re.M)
    assert [r[0] for r in rows] == ["whole way", "5 / 1.5 s"], out
    whole, receding = rows
    assert float(whole[1]) == 15.0  # the example's own duration
    # the horizon arrives, in certified pieces; its separation is the exact checker's, >= R
    assert int(receding[2]) >= 2 and 0 < int(receding[3]) <= int(receding[2])
    seps = [float(x) for x in re.findall(r"\| ([0-9.]+) m \|$", out, re.M)]
    assert len(seps) == 2 and min(seps) >= 2.0
