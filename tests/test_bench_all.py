"""``scripts/bench_all.py`` (``make bench``): its random fleets, its cap, its table and the
section it writes into docs/benchmarks.md, on cases small enough for the suite."""

from __future__ import annotations

import importlib.util
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from gcs_bezier.checker import check_plan

SCRIPTS = Path(__file__).resolve().parent.parent / "scripts"


@pytest.fixture(scope="module")
def bench():
    sys.path.insert(0, str(SCRIPTS))  # bench_all imports bench_baselines beside it
    try:
        spec = importlib.util.spec_from_file_location("bench_all", SCRIPTS / "bench_all.py")
        assert spec is not None and spec.loader is not None
        module = importlib.util.module_from_spec(spec)
        sys.modules["bench_all"] = module  # its dataclasses look their module up
        spec.loader.exec_module(module)
        yield module
    finally:
        sys.modules.pop("bench_all", None)
        sys.path.remove(str(SCRIPTS))


def test_random_fleets_are_seeded_spaced_and_plannable(bench) -> None:
    a, b = bench.random_fleet(16), bench.random_fleet(16)
    assert [d.start.position for d in a.drones] == [d.start.position for d in b.drones]
    assert len(a.drones) == 16
    for which in ("start", "goal"):
        p = np.array([getattr(d, which).position for d in a.drones])
        gap = np.linalg.norm(p[:, None] - p[None], axis=-1)[np.triu_indices(16, 1)]
        assert gap.min() >= bench.SPACING - 1.0 - 1e-9  # cells 5 m apart, jittered 0.5 m
    result = bench.plan_mission(a)
    assert result.plan is not None and check_plan(result.plan, a).ok


def test_a_run_over_its_cap_is_stopped_and_marked(bench) -> None:
    runs = bench.Runs()
    started = time.monotonic()
    bench.run(bench.with_method(bench.random_fleet(10), "nlp"), None, runs, 0.05)
    assert runs.capped and not runs.plan_s
    assert time.monotonic() - started < 5.0  # stopped, not run to its end (tens of seconds)
    row = bench.row(bench.Case("random 10", bench.random_fleet(10), 10), "nlp", runs, 0.05)
    assert row["capped"]
    assert "> 0.05 s" in bench.table([row])[2]


def test_rows_give_ratios_to_ours_and_the_checkers_verdict(bench) -> None:
    case = bench.Case("random 2", bench.random_fleet(2), 2)
    rows = []
    for label, method, strategy in (("qp adaptive", "qp", "adaptive"), ("grid:1", "grid:1", None)):
        runs = bench.Runs()
        bench.run(bench.with_method(case.mission, method), strategy, runs, 30.0)
        rows.append(bench.row(case, label, runs, 30.0))
    ours, grid = rows
    assert ours["certified"] and ours["min_separation"] >= 1.5
    assert ours["bound_violation"] <= 1e-9
    text = bench.table(rows)
    assert text[2].split("|")[6].strip() == ""  # ours: no ratio to itself
    assert text[3].split("|")[6].strip().endswith("x")


def test_the_section_replaces_its_markers_and_keeps_the_rest(bench, tmp_path: Path) -> None:
    md = tmp_path / "benchmarks.md"
    md.write_text("# Benchmarks\n\nhand-written\n", encoding="utf-8")
    bench.write_section(md, f"{bench.BEGIN}\nfirst\n{bench.END}")
    bench.write_section(md, f"{bench.BEGIN}\nsecond\n{bench.END}")
    text = md.read_text(encoding="utf-8")
    assert "hand-written" in text and "second" in text and "first" not in text
    assert text.count(bench.BEGIN) == 1


def test_a_fleet_the_memory_estimate_refuses_is_a_row_not_a_crash(bench, monkeypatch) -> None:
    def refuse(n: int, seed: int = 0):
        raise bench.MissionError(["drones: too large to plan: made up for the test"], "<m>")

    monkeypatch.setattr(bench, "random_fleet", refuse)
    (case,) = bench.cases((500,))[2:]
    assert case.mission is None and "too large to plan" in case.refused
    rows, _ = bench.sweep([case], 1.0, lambda s: None)
    assert "**refused**" in bench.table(rows)[2]


def test_example_2_is_also_compared_like_for_like_at_the_fixed_duration(bench) -> None:
    """Ours is timed twice on a minimum-time case: with its search, and at the duration the
    search found (the baselines' duration); the targets give both ratios."""
    fixed = {label: at_fixed for label, _, _, at_fixed in bench.methods(False, True)}
    assert fixed[bench.FIXED_LABEL] and not fixed["qp adaptive"] and fixed["nlp"]
    assert bench.FIXED_LABEL not in [label for label, *_ in bench.methods(False, False)]

    def r(method: str, ms: float) -> dict:
        return dict(case="paper_ex2_five_drones", method=method, median_ms=ms, cost=1.0,
                    certified=True)  # fmt: skip

    rows = [r("qp adaptive", 20.0), r(bench.FIXED_LABEL, 10.0), r("nlp", 1000.0)]
    text = "\n".join(bench.targets(rows))
    assert "| 50x" in text and "| 100x" in text
    assert text.index("| 50x") < text.index("like for like") < text.index("| 100x")
