"""``scripts/bench_startup.py``: the whole ``gcs-bezier plan`` process timed with the package's
bytecode and without it, and the costliest imports."""

from __future__ import annotations

import importlib.util
import json
import os
import re
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parent.parent


def test_bench_startup_times_both_kinds_of_run_and_lists_imports(
    capsys: Any, tmp_path: Path
) -> None:
    spec = importlib.util.spec_from_file_location(
        "bench_startup", ROOT / "scripts" / "bench_startup.py"
    )
    assert spec is not None and spec.loader is not None
    bench = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(bench)
    assert bench.main(["--runs", "1", "--top", "3"]) == 0
    out = capsys.readouterr().out
    rows = re.findall(r"^\| (with its bytecode|the package compiled).* \| ([0-9.]+) \|", out, re.M)
    assert len(rows) == 2 and all(float(t) > 0 for _, t in rows)
    assert re.search(r"Target 0\.3 s, with its bytecode: (met|\*\*not met\*\*)\.", out)
    imports = re.findall(r"^\| `([\w.]+)` \| ([0-9.]+) \|$", out, re.M)
    assert len(imports) == 3
    # the runs planned for real: the plan file the command names was written and is a plan
    cmd = bench._command(ROOT / "examples" / "paper_ex1_two_drones.yaml", tmp_path / "p.json")
    bench._time(cmd, dict(os.environ))
    plan = json.loads((tmp_path / "p.json").read_text())
    assert plan["certified"] and len(plan["drones"]) == 2
