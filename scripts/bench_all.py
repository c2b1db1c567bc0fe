#!/usr/bin/env python3
"""``make bench``: every planning method and constraint strategy, side by side, in one process.

Cases: the paper's example 1 (fixed duration) and example 2 (minimum time; the baselines plan
at the duration ours finds, as they plan at a fixed duration only, and ours is timed at that
duration too, like for like), and seeded random fleets of
2 to 500 drones (:func:`random_fleet`). Methods: ours (``qp``) with every constraint strategy,
and the baselines of ``planner.method`` (``nlp``, ``grid:1``, ``ipopt:1``; ipopt needs the
``bench`` extra). Each run is capped (``--cap`` s, "> cap" otherwise, and a method capped on a
fleet is not run on larger ones; one whose first run took over ``SLOW`` s is not run again on
that case). Per case and method: median and p90 planning time, the exact
check's time, iterations, cost (eq. 26), duration, the exact minimum separation, the worst bound
violation, certified or not, and the peak memory the run added to the process.

Writes the tables into ``docs/benchmarks.md`` (between its ``bench_all`` markers, with the
machine, versions and command) and the pictures into ``docs/img/``:

* ``bench_time_vs_size.png``: planning time against fleet size, log axes, one line per method;
* ``bench_paper_ex1.png``, ``bench_paper_ex2.png``: our plans of the paper's examples;
* ``bench_grid_dips.png``: a gridded plan's closest distance against time, dipping below R
  between its sample instants, beside ours.

    python scripts/bench_all.py                     # everything (see docs/benchmarks.md)
    python scripts/bench_all.py --sizes 2,5 --cap 5 --out out/bench --no-doc   # a quick look
"""

from __future__ import annotations

import argparse
import contextlib
import datetime
import gc
import importlib.metadata
import importlib.util
import math
import shlex
import signal
import statistics
import sys
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from bench_baselines import fmt  # noqa: E402  (beside this script)
from bench_baselines import targets as baseline_targets  # noqa: E402

from gcs_bezier.bench import examples_dir, machine_line  # noqa: E402
from gcs_bezier.checker import CheckReport, check_plan  # noqa: E402
from gcs_bezier.mission import Mission, MissionError, load_mission, parse_mission  # noqa: E402
from gcs_bezier.planner.fleet import PlanResult, plan_mission  # noqa: E402

SIZES = (2, 5, 10, 16, 25, 50, 100, 200, 500)
STRATEGIES = ("adaptive", "subdivide:8", "subdivide:4", "elevate:4", "hull")
BASELINES = ("nlp", "grid:1", "ipopt:1")
#: ours at the duration its minimum-time search found, the duration the baselines plan at
FIXED_LABEL = "qp adaptive, fixed T"
CAP = 30.0  # s per run
SLOW = 3.0  # s: a method whose first run took longer is not run again on that case
SPACING = 5.0  # m between the cells random starts and goals are drawn from
BEGIN, END = "<!-- bench_all: begin -->", "<!-- bench_all: end -->"
VERSIONS = ("numpy", "scipy", "osqp", "daqp", "piqp", "casadi")


# ------------------------------------------------------------------------------------- cases


@dataclass
class Case:
    """A mission to plan (None: refused before planning, ``refused`` says why)."""

    name: str
    mission: Mission | None
    drones: int
    refused: str = ""


def random_fleet(n: int, seed: int = 0) -> Mission:
    """``n`` drones from random cells of a cubic grid (``SPACING`` m, jittered by 0.5 m) to
    other random cells, rest to rest, R = 1.5 m, in a duration that leaves the fastest straight
    line at half the speed limit (minimum jerk peaks at 1.875 times the mean speed)."""
    rng = np.random.default_rng(1000 * seed + n)
    side = max(2, math.ceil((2 * n) ** (1 / 3)))
    cells = np.stack(np.meshgrid(*[np.arange(side)] * 3, indexing="ij"), -1).reshape(-1, 3)

    def draw() -> np.ndarray:
        pick = cells[rng.choice(len(cells), n, replace=False)] * SPACING
        return pick + rng.uniform(-0.5, 0.5, pick.shape) - [0.0, 0.0, 5.0 + SPACING * side]

    start, goal = draw(), draw()
    v_max = 4.0
    far = float(np.max(np.linalg.norm(goal - start, axis=1)))
    duration = max(10.0, math.ceil(2.0 * 1.875 * far / v_max))
    drones = [
        {"id": f"d{i + 1}", "start": {"position": s.tolist()}, "goal": {"position": g.tolist()}}
        for i, (s, g) in enumerate(zip(start, goal, strict=True))
    ]
    return parse_mission(
        {
            "name": f"random{n}",
            "planner": {"degree": 8, "segments": 1, "duration": float(duration)},
            "limits": {"v_max": v_max, "a_max": 4.0, "safety_distance": 1.5},
            "drones": drones,
        }
    )


def cases(sizes: tuple[int, ...]) -> list[Case]:
    """The paper's two examples, then the random fleets."""
    out = []
    for name in ("paper_ex1_two_drones", "paper_ex2_five_drones"):
        m = load_mission(examples_dir() / f"{name}.yaml")
        out.append(Case(name, m, len(m.drones)))
    for n in sizes:
        try:
            out.append(Case(f"random {n}", random_fleet(n), n))
        except MissionError as exc:  # the planner's memory estimate refuses it
            out.append(Case(f"random {n}", None, n, str(exc).split(": ", 2)[-1]))
    return out


def with_method(mission: Mission, method: str, duration: float | str | None = None) -> Mission:
    """``mission`` planned by ``method`` (ours: ``qp``), at ``duration`` when given."""
    update: dict[str, Any] = {"method": method}
    if duration is not None:
        update["duration"] = duration
    return mission.model_copy(update={"planner": mission.planner.model_copy(update=update)})


# -------------------------------------------------------------------------------------- runs


class Capped(Exception):
    """A run took longer than its cap."""


@contextlib.contextmanager
def capped(seconds: float) -> Iterator[None]:
    """Raise :class:`Capped` in this (main) thread after ``seconds`` of wall time."""

    def alarm(signum: int, frame: Any) -> None:
        raise Capped

    old = signal.signal(signal.SIGALRM, alarm)
    signal.setitimer(signal.ITIMER_REAL, seconds)
    try:
        yield
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0.0)
        signal.signal(signal.SIGALRM, old)


def _status_kb(key: str) -> int | None:
    with contextlib.suppress(OSError):
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith(key + ":"):
                return int(line.split()[1])
    return None


def _reset_peak() -> bool:
    """Reset the process's peak resident memory (Linux: ``clear_refs`` 5)."""
    try:
        Path("/proc/self/clear_refs").write_text("5")
    except OSError:
        return False
    return True


@dataclass
class Runs:
    """A method's runs on a case: planning and check times, the peak memory of the first."""

    plan_s: list[float] = field(default_factory=list)
    check_s: list[float] = field(default_factory=list)
    peak_mb: float | None = None
    result: PlanResult | None = None
    report: CheckReport | None = None
    capped: bool = False


def run(mission: Mission, constraints: str | None, runs: Runs, cap: float) -> None:
    """One plan and its exact check, timed, into ``runs`` (``capped`` when it took too long)."""
    import time

    gc.collect()  # the garbage of the run before (a baseline's) is not this run's to collect
    before = _status_kb("VmRSS") if _reset_peak() else None
    try:
        with capped(cap):
            result = plan_mission(mission, constraints)
            t = time.perf_counter()
            report = check_plan(result.plan, mission) if result.plan is not None else None
            check = time.perf_counter() - t
    except Capped:
        runs.capped = True
        return
    peak = _status_kb("VmHWM")
    if runs.peak_mb is None and before is not None and peak is not None:
        runs.peak_mb = max(0.0, (peak - before) / 1024)
    runs.plan_s.append(float(result.stats.get("solve_time_s", math.nan)))
    if report is not None:
        runs.check_s.append(check)
    runs.result, runs.report = result, report


def repeats(n: int) -> int:
    """Runs per method: more on the small cases, where times are short and noisy."""
    return 5 if n <= 16 else 3 if n <= 100 else 1


# ------------------------------------------------------------------------------------- table


def row(case: Case, method: str, runs: Runs, cap: float) -> dict[str, Any]:
    """What one method did on one case, as the table shows it."""
    out: dict[str, Any] = {"case": case.name, "drones": case.drones, "method": method}
    if runs.capped or runs.result is None:
        return {**out, "capped": True, "cap": cap}
    r, st, rep = runs.result, runs.result.stats, runs.report
    times = sorted(runs.plan_s)
    out.update(
        median_ms=1000 * statistics.median(times),
        p90_ms=1000 * times[min(len(times) - 1, math.ceil(0.9 * len(times)) - 1)],
        check_ms=1000 * statistics.median(runs.check_s) if runs.check_s else None,
        iterations=st.get("iterations"),
        cost=st.get("cost"),
        duration=st.get("duration"),
        certified=r.certified,
        peak_mb=runs.peak_mb,
        reason=rep.verdict() if rep is not None else r.reason,
    )
    if rep is not None:
        out["min_separation"] = rep.min_separation
        out["bound_violation"] = max((b.max_abs - b.limit for b in rep.bounds), default=0.0)
    return out


def table(rows: list[dict[str, Any]]) -> list[str]:
    """The markdown table of every row, ratios to ours (``qp adaptive``) per case."""
    out = [
        "| case | drones | method | median ms | p90 ms | time / ours | check ms | iterations "
        "| cost | duration s | min separation m | worst bound violation | certified | peak MB |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    ours = {r["case"]: r for r in rows if r["method"] == "qp adaptive" and "median_ms" in r}
    for r in rows:
        head = f"| {r['case']} | {r['drones']} | {r['method']} "
        if r.get("capped"):
            out.append(head + f"| > {r['cap']:g} s |" + " |" * 12)
            continue
        if r.get("refused"):
            out.append(head + "|" + " |" * 11 + f" **refused**: {r['refused']} | |")
            continue
        base = ours.get(r["case"])
        ratio = ""
        if base and r is not base:
            x = r["median_ms"] / base["median_ms"]
            ratio = f"{x:.0f}x" if x >= 10 else f"{x:.2f}x"
        cert = (
            "yes" if r["certified"] else f"**no** ({r['reason'].removeprefix('NOT CERTIFIED: ')})"
        )
        viol = r.get("bound_violation")
        out.append(
            head + f"| {r['median_ms']:.1f} | {r['p90_ms']:.1f} | {ratio} "
            f"| {fmt(r.get('check_ms'), '.1f')} | {fmt(r.get('iterations'), 'd')} "
            f"| {fmt(r.get('cost'), '.6g')} | {fmt(r.get('duration'), '.3f')} "
            f"| {fmt(r.get('min_separation'), '.4f')} "
            f"| {'' if viol is None else ('none' if viol <= 0 else f'{viol:.3g}')} "
            f"| {cert} | {fmt(r.get('peak_mb'), '.0f')} |"
        )
    return out


def targets(rows: list[dict[str, Any]]) -> list[str]:
    """Issue 11's comparison targets on example 2 (``bench_baselines.targets``), ours being
    ``qp adaptive`` at its minimum time and the baselines at that duration; then again with
    ours at that duration too."""
    return baseline_targets(_ex2_rows(rows, "qp adaptive")) + [
        "",
        "The same targets, ours planned at that same fixed duration (like for like: the",
        "baselines do no minimum-time search):",
        "",
        *baseline_targets(_ex2_rows(rows, FIXED_LABEL)),
    ]


def _ex2_rows(rows: list[dict[str, Any]], ours: str) -> list[dict[str, Any]]:
    """Example 2's rows in ``bench_baselines.targets``' terms, ``ours`` as its ``qp``."""
    named = {ours: "qp", "nlp": "nlp", "ipopt:1": "ipopt:1"}
    return [
        {**r, "mission": r["case"], "method": named[r["method"]]}
        for r in rows
        if r["case"] == "paper_ex2_five_drones" and r["method"] in named and "median_ms" in r
    ]


# ------------------------------------------------------------------------------------ sweep


def methods(have_ipopt: bool, min_time: bool) -> list[tuple[str, str, str | None, bool]]:
    """(label, planner.method, constraint strategy, at the fixed duration) of every method
    benchmarked: ours at the mission's duration, the baselines at the fixed one; with
    ``min_time`` (a ``duration: min`` case), ours at the fixed duration too."""
    ours = [(f"qp {s}", "qp", s, False) for s in STRATEGIES]
    if min_time:
        ours.append((FIXED_LABEL, "qp", "adaptive", True))
    baselines = [b for b in BASELINES if have_ipopt or not b.startswith("ipopt")]
    return ours + [(b, b, None, True) for b in baselines]


def sweep(all_cases: list[Case], cap: float, say: Any) -> tuple[list[dict[str, Any]], dict]:
    """Every method on every case, interleaved per case; a method capped on a fleet is not run
    on the larger ones. Returns the rows and the results kept for the pictures."""
    have_ipopt = importlib.util.find_spec("casadi") is not None
    rows, kept, capped_at = [], {}, {}
    for case in all_cases:
        if case.mission is None:
            rows.append(
                {"case": case.name, "drones": case.drones, "method": "all", "refused": case.refused}
            )
            say(f"{case.name}: refused ({case.refused})")
            continue
        duration = _fixed_duration(case)
        plans = []
        for label, method, strategy, at_fixed in methods(have_ipopt, duration is not None):
            fixed = duration if at_fixed else None
            plans.append((label, with_method(case.mission, method, fixed), strategy))
        runs = {label: Runs() for label, _, _ in plans}
        for _ in range(repeats(case.drones)):
            for label, mission, strategy in plans:
                done = runs[label]
                if label in capped_at or done.capped or (done.plan_s and done.plan_s[0] > SLOW):
                    continue
                run(mission, strategy, runs[label], cap)
        for label, _, _ in plans:
            if label in capped_at:
                rows.append(
                    {
                        "case": case.name,
                        "drones": case.drones,
                        "method": label,
                        "capped": True,
                        "cap": cap,
                        "skipped": capped_at[label],
                    }
                )
                continue
            if runs[label].capped and case.name.startswith("random"):
                capped_at[label] = case.drones
            rows.append(row(case, label, runs[label], cap))
            kept[(case.name, label)] = runs[label]
        say(f"{case.name}: " + ", ".join(_said(r) for r in rows if r["case"] == case.name))
    if not have_ipopt:
        say("ipopt:1 skipped: casadi is not installed (pip install 'gcs-bezier[bench]')")
    return rows, kept


def _fixed_duration(case: Case) -> float | None:
    """The duration the baselines plan at: the mission's, or ours for ``duration: min``."""
    assert case.mission is not None
    if case.mission.planner.duration != "min":
        return None
    first = plan_mission(case.mission)
    return float(first.stats["duration"]) if first.plan is not None else None


def _said(r: dict[str, Any]) -> str:
    if r.get("capped"):
        return f"{r['method']} > cap"
    return f"{r['method']} {r['median_ms']:.0f} ms{'' if r['certified'] else ' (not certified)'}"


# ---------------------------------------------------------------------------------- pictures


def _figure(width: float = 8.0, height: float = 5.0) -> Any:
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(width, height), dpi=110)
    FigureCanvasAgg(fig)
    return fig


def picture_sizes(rows: list[dict[str, Any]], path: Path) -> None:
    """Median planning time against fleet size on log axes, one line per method; an open
    marker where the plan was not certified."""
    fig = _figure()
    ax = fig.add_subplot()
    random_rows = [r for r in rows if r["case"].startswith("random") and "median_ms" in r]
    for label in dict.fromkeys(r["method"] for r in random_rows):
        mine = [r for r in random_rows if r["method"] == label]
        n = [r["drones"] for r in mine]
        ms = [r["median_ms"] for r in mine]
        (line,) = ax.plot(n, ms, "-", label=label, lw=2 if label == "qp adaptive" else 1)
        ok = [r["certified"] for r in mine]
        ax.plot(
            [x for x, c in zip(n, ok, strict=True) if c],
            [y for y, c in zip(ms, ok, strict=True) if c],
            "o",
            color=line.get_color(),
        )
        ax.plot(
            [x for x, c in zip(n, ok, strict=True) if not c],
            [y for y, c in zip(ms, ok, strict=True) if not c],
            "o",
            mfc="none",
            color=line.get_color(),
        )
    ax.set_xscale("log")
    ax.set_yscale("log")
    sizes = sorted({r["drones"] for r in random_rows})
    ax.set_xticks(sizes, [str(n) for n in sizes])
    ax.minorticks_off()
    ax.set_xlabel("drones (seeded random fleets)")
    ax.set_ylabel("median planning time (ms)")
    ax.set_title("Planning time against fleet size (open marker: not certified)")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8)
    fig.savefig(path)


def picture_examples(kept: dict, all_cases: list[Case], img: Path) -> list[Path]:
    """Our plans of the paper's examples (``gcs_bezier.plot.plot_plan``, with the checker's
    verdict and closest approaches)."""
    from gcs_bezier.plot import plot_plan

    out = []
    for case in all_cases[:2]:
        runs = kept.get((case.name, "qp adaptive"))
        if runs is None or runs.result is None or runs.result.plan is None:
            continue
        path = (
            img / f"bench_{case.name.removesuffix('_two_drones').removesuffix('_five_drones')}.png"
        )
        plot_plan(runs.result.plan, case.mission, path, runs.report)
        out.append(path)
    return out


def _closest(plan: Any, t: np.ndarray) -> np.ndarray:
    """The closest distance between any two drones at each instant of ``t``."""
    pos = np.stack([tr.position(t) for tr in plan.trajectories])  # (D, T, d)
    i, j = np.triu_indices(len(pos), 1)
    return np.linalg.norm(pos[i] - pos[j], axis=-1).min(axis=0)


def picture_grid_dips(kept: dict, case: Case, path: Path) -> bool:
    """The gridded plans' closest distance against time on ``case`` beside ours, with R and
    the instants the gridded problem constrains: where they dip below R between samples."""
    ours = kept.get((case.name, "qp adaptive"))
    grids = [(m, kept.get((case.name, m))) for m in ("grid:1", "ipopt:1")]
    grids = [(m, r) for m, r in grids if r is not None and r.result and r.result.plan]
    if ours is None or ours.result is None or ours.result.plan is None or not grids:
        return False
    assert case.mission is not None
    r_safe = float(case.mission.limits.safety_distance)
    fig = _figure(9.0, 4.5)
    ax = fig.add_subplot()
    t_end = grids[0][1].result.plan.t_end
    t = np.linspace(0.0, t_end, 2000)
    ax.plot(
        t,
        _closest(ours.result.plan, t),
        lw=2,
        label="ours (certified)" if ours.result.certified else "ours",
    )
    for (method, runs), style in zip(grids, ("-", "--"), strict=False):
        d = _closest(runs.result.plan, t)
        (line,) = ax.plot(t, d, style, lw=1.2, label=f"{method} (closest {d.min():.2f} m)")
        ax.fill_between(t, d, r_safe, where=d < r_safe, color=line.get_color(), alpha=0.3)
    dt = 1.0
    for k in np.arange(0.0, t_end + 1e-9, dt):
        ax.axvline(k, color="0.8", lw=0.6, zorder=0)
    ax.axhline(r_safe, color="k", ls="--", lw=1, label=f"R = {r_safe:g} m")
    ax.set_xlabel("time (s); grey lines: the instants the gridded problems constrain")
    ax.set_ylabel("closest distance between drones (m)")
    ax.set_title(f"{case.name}: gridded plans keep R at their samples, not between them")
    ax.set_ylim(bottom=0.0)
    ax.legend(fontsize=8)
    fig.savefig(path)
    return True


# --------------------------------------------------------------------------------- document


def versions() -> str:
    """The installed versions of the libraries the numbers depend on."""
    out = []
    for name in VERSIONS:
        try:
            out.append(f"{name} {importlib.metadata.version(name)}")
        except importlib.metadata.PackageNotFoundError:
            out.append(f"{name} not installed")
    return ", ".join(out)


def section(rows: list[dict[str, Any]], command: str, cap: float, pictures: list[Path]) -> str:
    """The generated part of docs/benchmarks.md."""
    today = datetime.date.today().isoformat()
    lines = [
        BEGIN,
        "",
        f"## Every method side by side (`make bench`, {today})",
        "",
        "Generated by `scripts/bench_all.py`; do not edit by hand: rerun it.",
        "",
        f"Machine: {machine_line()}. Versions: {versions()}.",
        "",
        f'Command: `{command}`. Cap {cap:g} s per run ("> cap": not finished; a method capped '
        f"on a random fleet is not run on the larger ones; one slower than {SLOW:g} s runs once "
        "per case, its median that run). Times are planning only; the exact "
        "check is timed apart (check ms). Ratios are of medians of this one run, against ours "
        "(`qp adaptive`). Peak MB: resident memory the first run added to the process.",
        "",
        *table(rows),
        "",
    ]
    lines += ["### Targets of the comparison", "", *targets(rows), ""] if targets(rows) else []
    lines += [f"![{p.stem}](img/{p.name})" for p in pictures]
    return "\n".join([*lines, "", END])


def write_section(md: Path, text: str) -> None:
    """Replace the text between the markers of ``md`` (appended when it has none)."""
    old = md.read_text(encoding="utf-8") if md.exists() else ""
    if BEGIN in old and END in old:
        head, rest = old.split(BEGIN, 1)
        new = head + text + rest.split(END, 1)[1]
    else:
        new = old.rstrip("\n") + "\n\n" + text + "\n"
    md.write_text(new, encoding="utf-8")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", default=",".join(map(str, SIZES)), help="random fleet sizes")
    ap.add_argument("--cap", type=float, default=CAP, help="seconds per run at most")
    ap.add_argument("--out", default=str(ROOT / "docs"), help="folder of benchmarks.md and img/")
    ap.add_argument("--no-doc", action="store_true", help="print the tables, leave the doc")
    args = ap.parse_args(argv)
    sizes = tuple(int(x) for x in args.sizes.split(",") if x)
    out = Path(args.out)
    img = out / "img"
    img.mkdir(parents=True, exist_ok=True)
    all_cases = cases(sizes)
    rows, kept = sweep(all_cases, args.cap, lambda s: print(s, file=sys.stderr, flush=True))
    pictures = [img / "bench_time_vs_size.png"]
    picture_sizes(rows, pictures[0])
    pictures += picture_examples(kept, all_cases, img)
    dips = img / "bench_grid_dips.png"
    if picture_grid_dips(kept, all_cases[1], dips):
        pictures.append(dips)
    command = shlex.join(["python", "scripts/bench_all.py", *(argv or sys.argv[1:])])
    text = section(rows, command, args.cap, pictures)
    if args.no_doc:
        print(text)
    else:
        write_section(out / "benchmarks.md", text)
    print("wrote " + ", ".join(str(p) for p in pictures), file=sys.stderr)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
