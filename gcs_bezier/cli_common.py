"""What the command line's modules share (:mod:`gcs_bezier.cli` and the demo harness,
:mod:`gcs_bezier.demo`): planning and certifying, writing a plan file atomically and checked
afresh, and the plan summary. No exit statuses here: the CLI maps outcomes to them."""

from __future__ import annotations

import math
import os
import sys
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Any, TextIO

from .errors import GcsBezierError, UsageError
from .plan import Plan

if TYPE_CHECKING:
    from .checker import CheckReport
    from .mission import Geofence, Mission

__all__ = [
    "Rejected",
    "certify",
    "check_plot_format",
    "err",
    "make_dir",
    "print_summary",
    "save_outputs",
    "say_no_plan",
    "shown",
    "summary_lines",
    "writable_target",
    "write_atomically",
]


def err(message: str) -> None:
    """Print ``message`` on stderr."""
    print(message, file=sys.stderr)


def shown(path: Path) -> str:
    """``path`` relative to the current directory when it is below it, else as given."""
    try:
        return str(path.resolve().relative_to(Path.cwd().resolve()))
    except ValueError:
        return str(path)


# ---------------------------------------------------------------------------------------------
# Files
# ---------------------------------------------------------------------------------------------


def make_dir(path: Path) -> None:
    """Create the output directory ``path`` (and its parents) if needed."""
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise UsageError(f"{path}: cannot create directory ({exc.strerror or exc})") from None


def writable_target(path: Path, what: str) -> None:
    """Fail early (before planning) if ``path`` cannot be written."""
    parent = path.parent if str(path.parent) else Path(".")
    if path.is_dir():
        raise UsageError(f"{path}: is a directory; give a file name for the {what}")
    if not parent.is_dir():
        raise UsageError(f"{path}: directory {parent} does not exist (for the {what})")
    if not os.access(parent, os.W_OK):
        raise UsageError(f"{path}: cannot write into {parent} (for the {what})")


def check_plot_format(path: Path) -> None:
    """Fail early if the plot's extension is not a format matplotlib can write."""
    from .plot import supported_formats

    ext = path.suffix.lower().lstrip(".")
    formats = supported_formats()
    if ext not in formats:
        known = ", ".join(sorted(formats))
        raise UsageError(f"{path}: cannot draw a plot in format {ext or '(none)'!r}; use {known}")


def write_atomically(path: Path, write: Callable[[Path], Any]) -> None:
    """``write(tmp_path)`` then rename over ``path``: a reader never sees half a file, and a
    failure leaves an existing ``path`` untouched. The temporary file keeps the extension (the
    plot format follows it) and is created by ``write`` with the usual permissions."""
    tmp = path.with_name(f".{path.stem}.tmp-{os.getpid()}-{os.urandom(4).hex()}{path.suffix}")
    try:
        write(tmp)
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


# ---------------------------------------------------------------------------------------------
# Planning
# ---------------------------------------------------------------------------------------------


def certify(
    mission: Mission, constraints: str | None, solver: str
) -> tuple[Plan | None, CheckReport | None, str, list[str]]:
    """Plan and certify; ``(plan, report, reason, hints)`` with ``plan`` None unless certified.
    With ``planner.horizon`` the receding-horizon planner (``planner/horizon.py``) plans it."""
    from .planner.fleet import plan_mission

    if mission.planner.horizon is not None:
        return _certify_receding(mission, constraints, solver)
    result = plan_mission(mission, constraints=constraints, solver=solver)
    if result.certified and result.plan is not None and result.report is not None:
        result.plan.stats.setdefault("solver", solver)
        return result.plan, result.report, "", []
    reason = result.reason or "the planner returned no certified plan"
    return None, result.report, reason, list(result.hints)


def _certify_receding(
    mission: Mission, constraints: str | None, solver: str
) -> tuple[Plan | None, CheckReport | None, str, list[str]]:
    """:func:`certify` for a mission with ``planner.horizon``: the joined receding plan."""
    from .planner.horizon import plan_receding

    result = plan_receding(mission, constraints=constraints, solver=solver)
    if result.plan is not None and result.report is not None:
        result.plan.stats.setdefault("solver", solver)
        return result.plan, result.report, "", []
    hint = (
        "every piece stops the drones at rest where they cannot go on: clear their way "
        "(obstacles, geofence), give a longer planner.horizon.length, or plan the whole way "
        "(horizon: null)"
    )
    return None, result.report, f"receding horizon: {result.reason}", [hint]


def say_no_plan(reason: str, hints: list[str]) -> None:
    """Say on stderr why there is no plan, with the planner's hints."""
    err(f"no plan: {reason}")
    for hint in hints:
        err(f"  hint: {hint}")


class Rejected(GcsBezierError):
    """The plan read back from its file is not certified (it is then not written)."""

    def __init__(self, report: CheckReport) -> None:
        super().__init__(report.verdict())
        self.report = report


def save_outputs(
    plan: Plan,
    mission: Mission,
    report: CheckReport,
    plan_path: Path,
    plot_path: Path | None,
) -> CheckReport:
    """Write the plan (and the plot); returns the checker's report on the file as written.

    The plan goes to a temporary file that is read back and checked afresh before it replaces
    ``plan_path``, so what lands on disk is certified, not just what was in memory.
    """
    from .checker import check_plan

    reread: list[CheckReport] = []

    def save_checked(tmp: Path) -> None:
        plan.save(tmp)
        reread.append(check_plan(Plan.load(tmp), mission))
        if not reread[-1].ok:
            raise Rejected(reread[-1])

    try:
        write_atomically(plan_path, save_checked)
        if plot_path is not None:
            from .plot import plot_plan

            write_atomically(plot_path, lambda p: plot_plan(plan, mission, p, report))
    except OSError as exc:
        raise UsageError(f"cannot write output: {exc.strerror or exc} ({exc.filename})") from None
    return reread[-1]


# ---------------------------------------------------------------------------------------------
# The plan summary
# ---------------------------------------------------------------------------------------------


def _num(x: Any, fmt: str, unit: str = "") -> str:
    """``x`` formatted with ``fmt`` and ``unit``; ``n/a`` for None or not finite."""
    if x is None or (isinstance(x, float) and not math.isfinite(x)):
        return "n/a"
    return f"{x:{fmt}}{unit}"


def _solve_text(stats: dict[str, Any]) -> str:
    """The ``solve time`` row: milliseconds, then iterations, constraints and solver."""
    seconds = stats.get("solve_time_s")
    solve = _num(seconds * 1000 if isinstance(seconds, int | float) else None, ".1f", " ms")
    details = []
    if stats.get("iterations") is not None:
        details.append(f"{stats['iterations']} iterations")
    if stats.get("constraints"):
        details.append(f"constraints {stats['constraints']}")
    if stats.get("solver"):
        details.append(f"solver {stats['solver']}")
    if details:
        solve += f" ({', '.join(details)})"
    return solve


def _clearance_text(mission: Mission, report: CheckReport, e: float) -> str:
    """The ``min obstacle clearance`` row."""
    if not mission.obstacles:
        return "n/a (no obstacles)"
    clear = f"{_num(report.min_obstacle_clearance, '.3f', ' m')} ({len(mission.obstacles)} "
    clear += "obstacle" + ("s" if len(mission.obstacles) != 1 else "")
    clear += ", beyond radius + e)" if e > 0 else ")"
    return clear


def _fence_text(geofence: Geofence, report: CheckReport, e: float) -> str:
    """The ``geofence margin`` row."""
    box = "min [" + ", ".join(f"{x:g}" for x in geofence.min) + "], max ["
    box += ", ".join(f"{x:g}" for x in geofence.max) + "]"
    worst = report.worst_geofence
    if worst is None:
        return f"n/a (box {box})"
    fence = f"{_num(worst.margin, '.3f', ' m')} to the walls at worst (drone "
    fence += f"{worst.drone}, axis {'xyz'[worst.axis]}; box {box}"
    fence += f" shrunk by e = {e:g} m)" if e > 0 else ")"
    return fence


def summary_lines(
    mission: Mission, plan: Plan, report: CheckReport, source: str | None = None
) -> list[str]:
    """The plain-text summary of a certified (or rejected) plan, one ``label  value`` a line.

    ``mission`` is the mission as given (R is its safety distance); with a tracking budget
    e > 0 (from the report, else the plan) a ``certified`` line says R + 2e and the margins.
    """
    stats = plan.stats
    r = float(mission.limits.safety_distance)
    cert = report.certified if report.certified is not None else plan.certified
    e = cert.tracking_tolerance if cert is not None else 0.0
    duration = _num(plan.t_end, ".3f", " s")
    if mission.planner.horizon is not None:
        duration += " (receding horizon)"
    elif mission.planner.min_time:
        duration += " (minimum time)"
    n = len(plan.trajectories)
    if n >= 2:
        sep = f"{_num(report.min_separation, '.3f', ' m')} (R = {r:g} m)"
    else:
        sep = "n/a (one drone)"
    rows = [
        ("mission", mission.name + (f" ({source})" if source else "")),
        ("drones", str(n)),
        ("duration", duration),
        ("solve time", _solve_text(stats)),
        *_horizon_rows(stats),
        ("min separation", sep),
    ]
    if cert is not None and e > 0:
        certified = f"separation >= {cert.separation:g} m = R {cert.safety_distance:g} m + 2e "
        certified += f"(e = {e:g} m)" + (", obstacle radii + e" if mission.obstacles else "")
        certified += ", geofence shrunk by e" if mission.geofence is not None else ""
        rows.append(("certified", certified))
    rows.append(("min obstacle clearance", _clearance_text(mission, report, e)))
    if mission.geofence is not None:
        rows.append(("geofence margin", _fence_text(mission.geofence, report, e)))
    rows += [
        ("cost", _num(stats.get("cost"), ".6g")),
        ("verdict", "CERTIFIED" if report.ok else report.verdict()),
    ]
    width = max(len(k) for k, _ in rows)
    return [f"{k:<{width}}  {v}" for k, v in rows]


def _horizon_rows(stats: dict[str, Any]) -> list[tuple[str, str]]:
    """The ``horizon`` row of a receding-horizon plan (none otherwise)."""
    h = stats.get("horizon")
    if not isinstance(h, dict):
        return []
    longest = h.get("max_replan_time_s")
    text = f"{h.get('length')} s ahead every {h.get('period')} s: {h.get('replans')} plans "
    text += f"({h.get('certified_replans')} certified), the longest "
    text += _num(longest * 1000 if isinstance(longest, int | float) else None, ".1f", " ms")
    return [("horizon", text)]


def print_summary(lines: list[str], out: TextIO | None = None) -> None:
    """Print the summary ``lines`` (default: on stdout)."""
    out = out or sys.stdout
    print("\n".join(lines), file=out)
