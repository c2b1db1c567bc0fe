"""A flight log (``DIR/flight.jsonl`` of ``gcs-bezier fly --log DIR``) as a picture and numbers.

What is measured comes from the log alone (every setpoint sent and every message received):

* **Mission time.** The live service's own mission clock: ``clock`` lines (``wall``: log time
  from which ``t_plan = t_plan + rate * (t - wall)``; what ``SetpointStream(on_clock=...)``
  tells, evaluated by :func:`~gcs_bezier.streaming.mission_times`), so that a stall of the
  ground (the clock stands still) is where the service had it. A log without them: the
  setpoint lines' plan time ``t_plan`` next to their log time ``t``, interpolated.
* **Measurement time.** Every telemetry sample is put on the plan's time axis at the instant the
  vehicle measured it, not the instant the ground read it: its ``time_boot_ms`` on the log
  clock by the live code itself (:class:`~gcs_bezier.link.telemetry.TelemetryState` and its
  :class:`~gcs_bezier.link.clock.BootClock`, rate fitted, TIMESYNC round trips) replayed over
  the logged messages.
* **Fleet frame.** Telemetry positions (LOCAL_POSITION_NED) are in each drone's own local NED.
  The setpoint sent closest in time holds the same point in both frames (``fleet`` and
  ``local``); their difference moves the measured position into the fleet frame. The frames
  differ by that offset and a rotation of about 1e-4 rad per km between the origins, applied to
  the distance between the drone and its setpoint: micrometres.
* **Separation.** Every drone's measured positions interpolated onto one time grid (where all
  drones have telemetry); per instant the smallest distance over all pairs.
* **Tracking error.** Measured position minus the plan at the same mission time, while
  following (``0 <= t <= plan end``).
* **Arrival error.** The last measured position before the drone's ``settling at goal``
  stage ended (then the service says arrived or not, and holds or lands) minus the goal (the
  plan's end point).

The safety distance R is not part of the plan: it is read from ``DIR/mission.yaml`` (written by
``gcs-bezier demo``), from a mission file given with ``--mission``, or from the log's summary.
"""

from __future__ import annotations

import json
import os
import re
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.axes import Axes
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.lines import Line2D

from .errors import GcsBezierError
from .link.telemetry import TelemetryState
from .plan import Plan, PlanFormatError, min_pair_distance
from .plot import (
    _BAD,
    _GREY,
    _OK,
    _colours,
    _lines,
    draw_geofence,
    sample_plan,
    style_top_view,
)
from .report_replans import (
    LostRegion,
    Switch,
    draw_lost_regions,
    draw_obstacles,
    draw_switches,
    final_plan,
    lost_regions,
    switches,
)
from .streaming import mission_times

__all__ = [
    "LOG_NAME",
    "MISSION_NAME",
    "PNG_NAME",
    "SUMMARY_NAME",
    "FlightReport",
    "ReportError",
    "analyse",
    "load_flight",
    "make_report",
]

LOG_NAME = "flight.jsonl"
MISSION_NAME = "mission.yaml"
PNG_NAME = "report.png"
SUMMARY_NAME = "summary.txt"
#: grid step of the separation curve, sim seconds
SEPARATION_STEP = 0.02
FAR_AWAY = 1.0e9  # m: where a drone without telemetry at an instant is put, apart from all
_R_IN_SUMMARY = re.compile(r"\(R = ([0-9.eE+-]+) m\)")
#: the first summary line of a log written before outcomes: ``result: FAILED (exit 4)``
_LEGACY_RESULT = re.compile(r"^result: (?:OK|FAILED) \(exit (\d+)\)$")
#: the outcome (:class:`gcs_bezier.service.Outcome`, by name) each exit status on such a line
#: meant: how old logs are read, not an exit-status table (the command line has the one)
_LEGACY_OUTCOMES = {
    0: "OK",
    1: "NO_PLAN",
    2: "UNUSABLE_MISSION",
    3: "NOT_READY",
    4: "ABORTED",
    5: "NOT_ARRIVED",
    6: "SAFETY",
    130: "INTERRUPTED",
}


class ReportError(GcsBezierError):
    """The log cannot be turned into a report; the message is one clear line."""


@dataclass
class DroneTrack:
    """One drone's measured track, in the fleet frame, on the mission time axis."""

    id: str
    t: np.ndarray  # (T,) mission time of each sample (sim s; negative before the clock start)
    pos: np.ndarray  # (T, 3) fleet frame
    tracking_t: np.ndarray  # (K,) samples while following
    tracking: np.ndarray  # (K,) |measured - plan| at the same mission time
    arrival_error: float | None
    goal: np.ndarray

    @property
    def max_tracking_error(self) -> float | None:
        return float(self.tracking.max()) if len(self.tracking) else None

    @property
    def max_tracking_time(self) -> float | None:
        return float(self.tracking_t[int(self.tracking.argmax())]) if len(self.tracking) else None


@dataclass
class FlightReport:
    """Everything measured from one flight log."""

    mission: str
    plan: Plan
    mission_start: float
    speed_factor: float
    safety_distance: float | None
    r_source: str
    tracks: list[DroneTrack]
    sep_t: np.ndarray
    sep: np.ndarray
    sep_pair: tuple[np.ndarray, np.ndarray]
    result_lines: list[str] = field(default_factory=list)
    tracking_tolerance: float | None = None  # the budget e the plans were certified with
    clock_started: bool = True  # False: the flight ended before its mission clock started
    first_plan: Plan | None = None  # the plan before the first switch in flight, if any
    switches: list[Switch] = field(default_factory=list)  # the replans flown (report_replans)
    world: Any = None  # the mission file read (its obstacles), if one was
    lost: list[LostRegion] = field(default_factory=list)  # drones lost in flight, their regions
    legs: list[Any] = field(default_factory=list)  # a resumed flight's legs (report_legs.Leg)

    @property
    def max_tracking_error(self) -> float | None:
        values = [tr.max_tracking_error for tr in self.tracks if tr.max_tracking_error is not None]
        return max(values) if values else None

    @property
    def min_separation(self) -> float | None:
        return float(self.sep.min()) if len(self.sep) else None

    def closest(self) -> tuple[str, str, float] | None:
        """The pair and mission time of the smallest measured separation."""
        if not len(self.sep):
            return None
        k = int(self.sep.argmin())
        a, b = self.sep_pair
        return self.tracks[int(a[k])].id, self.tracks[int(b[k])].id, float(self.sep_t[k])

    def summary_lines(self) -> list[str]:
        """The summary's lines (a resumed flight's: :func:`.report_legs.legs_summary`)."""
        if self.legs:
            from .report_legs import legs_summary

            return legs_summary(self)
        rows: list[tuple[str, str]] = [
            ("mission", f"{self.mission} ({len(self.tracks)} drones)"),
        ]
        if self.result_lines:
            rows.append(("flight result", self.result_lines[0].removeprefix("result: ")))
        rows.append(
            (
                "plan",
                f"{self.plan.t_end:.2f} s (mission part from t = {self.mission_start:.2f} s), "
                f"speed factor {self.speed_factor:.3g}",
            )
        )
        if not self.clock_started:
            rows.append(("mission clock", "never started: the flight ended before it (times "
                                          "are sim seconds from the last setpoint)"))  # fmt: skip
        rows += self.budget_rows()
        rows.append(self.separation_row(lambda t: f"t = {t:.2f} s"))
        rows += [
            (f"{g.drone} lost", f"released to its failsafe; region a {g.shape} of {g.radius:.2f} m "
             f"about ({', '.join(f'{c:.1f}' for c in g.center)}), the others kept "
             f"{g.keep_out:.2f} m from its centre")
            for g in self.lost
        ]  # fmt: skip
        out = table(rows)
        out.append("per drone (measured from telemetry, fleet frame):")
        for tr in self.tracks:
            mte, mtt = tr.max_tracking_error, tr.max_tracking_time
            track = "n/a" if mte is None else f"{mte:.3f} m at t = {mtt:.2f} s"
            out.append(f"  {tr.id}: max tracking error {track}, arrival error {arrival_text(tr)}")
        out.append("times: mission time in sim seconds, 0 = mission clock start")
        return out

    def budget_rows(self) -> list[tuple[str, str]]:
        """The tracking budget e and the worst tracking measured against it (none without e)."""
        e, r = self.tracking_tolerance, self.safety_distance
        if e is None:
            return []
        worst = self.max_tracking_error
        certified = f"plans certified {r + 2 * e:g} m apart (R + 2e)" if r is not None else ""
        measured = "no tracking measured"
        if worst is not None:
            measured = f"max tracking {worst:.3f} m measured, " + (
                "within e" if worst <= e else "ABOVE e"
            )
        return [("tracking budget", f"e = {e:g} m: {certified}; {measured}")]

    def separation_row(self, when: Callable[[float], str]) -> tuple[str, str]:
        """The smallest measured separation, the pair, ``when(t)`` it was, and R."""
        r = self.safety_distance
        r_text = f"R = {r:g} m" if r is not None else "R unknown"
        close = self.closest()
        if close is None or self.min_separation is None:
            return ("min separation", f"n/a (fewer than two drones; {r_text})")
        a, b, t = close
        verdict = ""
        if r is not None:
            verdict = ", above R" if self.min_separation >= r else ", BELOW R"
        return (
            "min separation",
            f"{self.min_separation:.3f} m measured ({a}-{b} at {when(t)}; {r_text}{verdict})",
        )


def table(rows: list[tuple[str, str]]) -> list[str]:
    """``key  value`` lines, the values aligned."""
    width = max(len(k) for k, _ in rows)
    return [f"{k:<{width}}  {v}" for k, v in rows]


def arrival_text(tr: DroneTrack) -> str:
    """A drone's arrival error as the summary says it."""
    return "n/a (did not arrive)" if tr.arrival_error is None else f"{tr.arrival_error:.3f} m"


# --------------------------------------------------------------------------------- reading


def load_flight(directory: str | os.PathLike[str]) -> list[dict[str, Any]]:
    """The lines of ``DIR/flight.jsonl``; :class:`ReportError` for a bad dir or a corrupt log."""
    d = Path(directory)
    if not d.is_dir():
        raise ReportError(f"{d}: not a directory (give the flight's log directory)")
    path = d / LOG_NAME
    if not path.is_file():
        raise ReportError(f"{path}: no flight log (write one with gcs-bezier fly --log {d})")
    rows = []
    try:
        with open(path, encoding="utf-8") as fh:
            for n, line in enumerate(fh, 1):
                if not line.strip():
                    continue
                try:
                    row = json.loads(line)
                except json.JSONDecodeError as exc:
                    raise ReportError(f"{path}:{n}: corrupt log line ({exc.msg})") from None
                if not isinstance(row, dict) or "t" not in row or "kind" not in row:
                    raise ReportError(f"{path}:{n}: corrupt log line (no t / kind)")
                rows.append(row)
    except (OSError, UnicodeDecodeError) as exc:
        raise ReportError(f"{path}: cannot read the log ({exc})") from None
    if not rows:
        raise ReportError(f"{path}: the log is empty")
    return rows


def _mission_file(directory: Path, mission_path: str | None) -> tuple[Any, str]:
    """The mission given, or the log folder's; (None, "") without one."""
    from .mission import MissionError, load_mission

    candidates = [Path(mission_path)] if mission_path else []
    if not mission_path and (directory / MISSION_NAME).is_file():
        candidates.append(directory / MISSION_NAME)
    for p in candidates:
        try:
            return load_mission(str(p)), str(p)
        except MissionError as exc:
            raise ReportError(f"{exc}") from None
    return None, ""


def _safety_distance(
    rows: list[dict[str, Any]], mission: Any, source: str
) -> tuple[float | None, str]:
    if mission is not None:
        return float(mission.limits.safety_distance), source
    for row in rows:
        if row["kind"] == "summary":
            for line in row.get("lines", []):
                m = _R_IN_SUMMARY.search(str(line))
                if m:
                    return float(m.group(1)), "the log's summary"
    return None, "unknown"


def _clock_rate(timed: np.ndarray) -> float:
    """Plan seconds per wall second: the median slope between setpoints about a tenth of the
    flight apart (robust to the stretches where the clock stood still after a stall)."""
    order = np.argsort(timed[:, 0], kind="stable")
    wall, plan = timed[order, 0], timed[order, 1]
    m = max(1, len(wall) // 10)
    dw, dp = wall[m:] - wall[:-m], plan[m:] - plan[:-m]
    ok = dw > 0
    return float(np.median(dp[ok] / dw[ok])) if ok.any() else 0.0


class _Logged:
    """A logged message as :meth:`TelemetryState.update` reads one: its type and fields."""

    def __init__(self, msg: str, fields: dict[str, Any]) -> None:
        self.__dict__.update(fields)
        self._msg = msg

    def get_type(self) -> str:
        return self._msg


def _measured_times(rows: list[dict[str, Any]], drone: str, rate: float) -> np.ndarray:
    """When the vehicle measured each of the drone's LOCAL_POSITION_NED, on the log's clock:
    the live service's ``position_measured``, by replaying the logged messages through a
    :class:`TelemetryState` of nominal clock ``rate`` (the mission clock's speed factor): the
    same boot-clock fit, minimum filter and TIMESYNC correction (their ``ts1``, our monotonic
    time, moved onto the log's clock by its ``monotonic_origin``; a log without it: no
    TIMESYNC). The receipt time for a message without ``time_boot_ms``."""
    origin = next((r.get("monotonic_origin") for r in rows if r["kind"] == "log"), None)
    state = TelemetryState(rate)
    out: list[float | None] = []  # None (nan): no plausible position yet
    for r in rows:
        if r["kind"] != "telemetry" or r.get("drone") != drone:
            continue
        msg, fields, now = r.get("msg"), dict(r["fields"]), float(r["t"])
        if msg == "TIMESYNC":
            if origin is None:
                continue
            fields["ts1"] = fields["ts1"] - float(origin) * 1e9
        elif "time_boot_ms" not in fields:
            if msg == "LOCAL_POSITION_NED":
                out.append(now)
            continue
        try:
            state.update(_Logged(str(msg), fields), now)
        except AttributeError as exc:
            raise ValueError(f"{msg} without {exc.name}") from None
        if msg == "LOCAL_POSITION_NED":
            out.append(state.position_measured)
    return np.array(out, dtype=float)


def _clock_segments(rows: list[dict[str, Any]], since: int) -> list[tuple[float, float, float]]:
    """The mission clock's (wall, mission, rate) segments logged after row ``since``."""
    return [
        (float(r["wall"]), float(r["t_plan"]), float(r["rate"]))
        for r in rows[since:]
        if r["kind"] == "clock"
    ]


def analyse(directory: str | os.PathLike[str], mission_path: str | None = None) -> FlightReport:
    """Read ``DIR/flight.jsonl`` and measure the flight (see the module docstring)."""
    d = Path(directory)
    rows = load_flight(d)
    try:
        return _analyse(d, rows, mission_path)
    except ReportError:
        raise
    except (KeyError, TypeError, ValueError, IndexError, PlanFormatError) as exc:
        raise ReportError(f"{d / LOG_NAME}: corrupt log ({type(exc).__name__}: {exc})") from None


def _analyse(d: Path, rows: list[dict[str, Any]], mission_path: str | None) -> FlightReport:
    log = d / LOG_NAME
    at = [i for i, r in enumerate(rows) if r["kind"] == "plan"]
    if not at:
        raise ReportError(f"{log}: no plan in the log (the flight never got that far)")
    from .report_legs import analyse_legs, leg_bounds

    bounds = leg_bounds(rows, at)
    if len(bounds) > 1:  # resumed after a link loss: every leg, each on its own clock
        return analyse_legs(d, rows, mission_path, bounds)
    first = Plan.from_dict(rows[at[-1]]["plan"], str(log))
    mission_start = float(rows[at[-1]].get("mission_start", 0.0))
    if first.dims != 3:
        raise ReportError(f"{log}: the plan is {first.dims}-D; a flight is 3-D")
    # planned again after the takeoff: measure the flight of the last plan, against what it
    # flew in the end (its replans in flight joined on)
    since = float(rows[at[-1]]["t"])
    plan = final_plan(rows, since, first, str(log))
    sp = [r for r in rows if r["kind"] == "setpoint" and r["t"] >= since]
    budget = [r for r in rows if r["kind"] == "budget"]
    speed = float(budget[-1].get("speed_factor", 1.0)) if budget else 1.0
    e = budget[-1].get("tracking_tolerance") if budget else None
    segments = _clock_segments(rows, at[-1])
    started = bool(segments) or any(0 < (r.get("t_plan") or 0) < plan.t_end for r in sp)
    if started:
        mission_time, k = _mission_clock(log, plan, sp, segments)
    elif sp:  # aborted before the clock started: the flight up to then, ending at t = 0
        t_last = float(sp[-1]["t"])
        mission_time, k = (lambda t: speed * (np.asarray(t, dtype=float) - t_last)), speed
    else:
        raise ReportError(f"{log}: no flight in the log (no setpoint was sent)")
    tracks = [
        _track(log, rows, plan, i, sp, mission_time, k, started)
        for i in range(len(plan.trajectories))
    ]
    grid, sep, pa, pb = _separation(tracks)
    world, r, r_source, result_lines = flight_facts(d, rows, mission_path)
    return FlightReport(
        mission=plan.mission or "(unnamed)",
        plan=plan,
        mission_start=mission_start,
        speed_factor=float(k),
        safety_distance=r,
        r_source=r_source,
        tracks=tracks,
        sep_t=grid,
        sep=sep,
        sep_pair=(pa, pb),
        result_lines=result_lines,
        tracking_tolerance=None if e is None else float(e),
        clock_started=started,
        first_plan=first if plan is not first else None,
        switches=switches(rows, since),
        world=world,
        lost=lost_regions(rows, since),
    )


def flight_facts(
    d: Path, rows: list[dict[str, Any]], mission_path: str | None
) -> tuple[Any, float | None, str, list[str]]:
    """What a report takes from beside the flight: the mission (``mission_path``, else the
    log folder's), R and where R came from, and the service's own result lines."""
    world, source = _mission_file(d, mission_path)
    r, r_source = _safety_distance(rows, world, source)
    summary = [x for x in rows if x["kind"] == "summary"]
    lines = [str(x) for x in summary[-1].get("lines", [])] if summary else []
    return world, r, r_source, [result_line(lines[0]), *lines[1:]] if lines else []


def result_line(line: str) -> str:
    """A summary's first line in today's words: one written before outcomes (``result:
    FAILED (exit 4)``) as the outcome its status meant (``result: FAILED: aborted``); any
    other line as it is."""
    m = _LEGACY_RESULT.match(line)
    name = _LEGACY_OUTCOMES.get(int(m.group(1))) if m else None
    if name is None:
        return line
    from .service.config import Outcome  # only for old logs: the service is slow to import

    return Outcome[name].result_line


MissionClock = Callable[[np.ndarray], np.ndarray]


def _mission_clock(
    log: Path, plan: Plan, sp: list[dict[str, Any]], segments: list[tuple[float, float, float]]
) -> tuple[MissionClock, float]:
    """Log time -> mission time, and the clock's running rate k (the speed factor): from the
    live stream's clock segments when logged, else from the setpoints sent while it ran."""
    if segments:
        k = max(rate for _w, _m, rate in segments)
        if not k > 0:
            raise ReportError(f"{log}: corrupt log (the mission clock does not advance)")
        return (lambda t: mission_times(segments, t)), k
    timed = np.array(
        [(r["t"], r["t_plan"]) for r in sp if r.get("t_plan") is not None], dtype=float
    ).reshape(-1, 2)
    running = timed[(timed[:, 1] > 0) & (timed[:, 1] < plan.t_end)]
    if len(running) < 2 or np.ptp(running[:, 0]) <= 0:
        raise ReportError(f"{log}: no flight in the log (no setpoints on the mission clock)")
    k = _clock_rate(running)
    if not k > 0:
        raise ReportError(f"{log}: corrupt log (the mission clock does not advance)")
    # piecewise through the setpoints themselves: the clock stands still while the service
    # was stalled (SetpointStream slip_on_stall), which no single line follows
    order = np.argsort(timed[:, 0], kind="stable")
    sp_wall, sp_plan = timed[order, 0], timed[order, 1]

    def mission_time(t: np.ndarray) -> np.ndarray:
        t = np.asarray(t, dtype=float)
        inside = np.interp(t, sp_wall, sp_plan)
        return np.where(
            t < sp_wall[0],
            sp_plan[0] + k * (t - sp_wall[0]),
            np.where(t > sp_wall[-1], sp_plan[-1] + k * (t - sp_wall[-1]), inside),
        )

    return mission_time, k


def _track(
    log: Path,
    rows: list[dict[str, Any]],
    plan: Plan,
    i: int,
    sp: list[dict[str, Any]],
    mission_time: MissionClock,
    k: float,
    followed: bool = True,
) -> DroneTrack:
    """Drone ``i``'s measured track in the fleet frame, on the mission time axis (its
    tracking only where the mission clock ran: ``followed``)."""
    tr = plan.trajectories[i]
    drone = tr.id
    t_wall, pos = measured_positions(log, rows, drone, sp, k)
    t = mission_time(t_wall)
    follow = (t >= 0.0) & (t <= plan.t_end) & followed
    err = (
        np.linalg.norm(pos[follow] - tr.position(t[follow]), axis=-1)
        if follow.any()
        else np.zeros(0)
    )
    goal = np.asarray(tr.position(plan.t_end), dtype=float)
    arrival = _arrival(rows, drone, t_wall, pos, goal)
    return DroneTrack(drone, t, pos, t[follow], err, arrival, goal)


def measured_positions(
    log: Path, rows: list[dict[str, Any]], drone: str, sp: list[dict[str, Any]], k: float
) -> tuple[np.ndarray, np.ndarray]:
    """The drone's measured positions in the fleet frame (each through the frame offset of
    the setpoint in ``sp`` sent closest in time) and when it measured them, in log time."""
    sps = [r for r in sp if r.get("drone") == drone]
    if not sps:
        raise ReportError(f"{log}: no setpoint for {drone}")
    sp_t = np.array([r["t"] for r in sps], dtype=float)
    offset = np.array([r["fleet"] for r in sps], float) - np.array([r["local"] for r in sps], float)
    tel = [
        r
        for r in rows
        if r["kind"] == "telemetry"
        and r.get("drone") == drone
        and r.get("msg") == "LOCAL_POSITION_NED"
    ]
    if not tel:
        raise ReportError(f"{log}: no LOCAL_POSITION_NED from {drone}")
    t_wall = _measured_times(rows, drone, float(k))
    local = np.array([[r["fields"][a] for a in "xyz"] for r in tel], dtype=float)
    j = np.clip(np.searchsorted(sp_t, t_wall), 0, len(sp_t) - 1)
    j_prev = np.clip(j - 1, 0, len(sp_t) - 1)
    nearest = np.where(np.abs(sp_t[j_prev] - t_wall) < np.abs(sp_t[j] - t_wall), j_prev, j)
    return t_wall, local + offset[nearest]


def _separation(tracks: list[DroneTrack], step: float = SEPARATION_STEP) -> tuple[np.ndarray, ...]:
    """Separation on one grid (of ``step``) over the whole flight, between the drones that
    have telemetry at each instant (a lost drone's track ends; the others are still
    measured): (grid, min distance, pair), only where at least two drones are measured."""
    if len(tracks) < 2:
        return (np.zeros(0),) * 2 + (np.zeros(0, dtype=int),) * 2
    lo = min(float(tr.t.min()) for tr in tracks)
    hi = max(float(tr.t.max()) for tr in tracks)
    grid = np.append(np.arange(lo, hi, step), hi)
    stack, covered = [], []
    for k, tr in enumerate(tracks):
        o = np.argsort(tr.t, kind="stable")  # a message held back comes late
        t = tr.t[o]
        here = (grid >= t[0]) & (grid <= t[-1])
        p = np.stack([np.interp(grid, t, tr.pos[o, a]) for a in range(3)], axis=-1)
        p[~here] = (FAR_AWAY * (k + 1), 0.0, 0.0)  # unmeasured: never the closest pair
        stack.append(p)
        covered.append(here)
    two = np.sum(covered, axis=0) >= 2
    sep, pa, pb = min_pair_distance(np.stack(stack)[:, two])
    return grid[two], sep, pa, pb


def _arrival(
    rows: list[dict[str, Any]], drone: str, t_wall: np.ndarray, pos: np.ndarray, goal: np.ndarray
) -> float | None:
    """Measured position when the drone's settling at its goal ended minus the goal (logs
    before the settling stage: when it left ``arrived``)."""
    states = [
        (r["t"], r.get("stage")) for r in rows if r["kind"] == "state" and r.get("drone") == drone
    ]
    settling = "settling at goal"
    stage = settling if any(s == settling for _t, s in states) else "arrived"
    arrived = [t for t, s in states if s == stage]
    if not arrived:
        return None
    after = [t for t, s in states if t > arrived[0] and s != stage]
    t_end = after[0] if after else float(t_wall[-1]) + 1.0
    k = int(np.searchsorted(t_wall, t_end)) - 1
    if k < 0 or t_wall[k] < arrived[0]:
        return None
    return float(np.linalg.norm(pos[k] - goal))


# --------------------------------------------------------------------------------- drawing


def draw_report(rep: FlightReport, path: str | os.PathLike[str]) -> None:
    """Planned vs flown (top view, altitude), separation with R, tracking error per drone (a
    resumed flight's: :func:`.report_legs.draw_legs`)."""
    if rep.legs:
        from .report_legs import draw_legs

        draw_legs(rep, path)
        return
    s = sample_plan(rep.plan)
    n = len(rep.tracks)
    colours = _colours(n)
    fig, gs = report_figure()

    # Top view: planned dashed, flown solid.
    ax = fig.add_subplot(gs[:, 0])
    top_view = ax
    if rep.world is not None:
        draw_obstacles(ax, rep.world, rep.mission_start, rep.switches)
        draw_geofence(ax, rep.world.geofence)
    draw_lost_regions(ax, rep.lost)
    if rep.first_plan is not None:  # what was planned before the replans, faint
        f = sample_plan(rep.first_plan)
        _lines(ax, f.pos[:, :, 1], f.pos[:, :, 0], colours, linewidths=0.8, linestyles=":",
               alpha=0.45)  # fmt: skip
    _lines(ax, s.pos[:, :, 1], s.pos[:, :, 0], colours, linewidths=1.0, linestyles="--", alpha=0.8)
    for c, tr in zip(colours, rep.tracks, strict=True):
        ax.plot(tr.pos[:, 1], tr.pos[:, 0], color=c, lw=1.8, alpha=0.9, zorder=3)
    handles = draw_top_common(ax, rep, colours)

    axes = timelines(fig, gs, rep)
    for axr in axes:
        for x, label in ((0.0, "clock start"), (rep.mission_start, "mission part"),
                         (rep.plan.t_end, "plan end")):  # fmt: skip
            axr.axvline(x, color=_GREY, lw=0.8, ls=":")
            if axr is axes[0]:
                axr.annotate(label, (x, 1.0), xycoords=("data", "axes fraction"), xytext=(2, -9),
                             textcoords="offset points", fontsize=7, color=_GREY)  # fmt: skip
    axes[-1].set_xlabel("mission time [s] (sim seconds; 0 = mission clock start)")

    ax = axes[0]
    _lines(ax, s.t, -s.pos[:, :, 2], colours, linewidths=1.0, linestyles="--", alpha=0.8)
    for c, tr in zip(colours, rep.tracks, strict=True):
        ax.plot(tr.t, -tr.pos[:, 2], color=c, lw=1.4)
    ax.set_ylabel("altitude [m]\n(flown -, planned --)", fontsize=8)
    draw_separation(axes[1], rep)
    for c, tr in zip(colours, rep.tracks, strict=True):
        axes[2].plot(tr.tracking_t, tr.tracking, color=c, lw=1.2, label=tr.id)
    tracking_axis(axes[2], rep)

    if rep.switches:
        draw_switches(top_view, axes, rep.plan, rep.switches)
        top_view.legend(handles=[*handles[:10], Line2D([], [], ls="", marker="X", color="#6a3d9a",
                   label="replanned from here (k)"), Line2D([], [], color="0.3", lw=0.8, ls=":",
                   label="planned before the replans")], fontsize=7, loc="upper right",
                   framealpha=0.85, ncols=2)  # fmt: skip
    title(fig, rep, f"plan {rep.plan.t_end:.1f} s")
    fig.savefig(os.fspath(path))


def report_figure() -> tuple[Figure, Any]:
    """The report's figure and its grid: the top view left, three time axes right."""
    fig = Figure(figsize=(13, 8.5), dpi=110)
    FigureCanvasAgg(fig)
    gs = fig.add_gridspec(
        3,
        2,
        width_ratios=[1.05, 1.0],
        left=0.06,
        right=0.985,
        bottom=0.07,
        top=0.9,
        wspace=0.18,
        hspace=0.14,
    )
    return fig, gs


def draw_top_common(
    ax: Axes, rep: FlightReport, colours: list[Any], t_name: str = "t"
) -> list[Line2D]:
    """First positions, goals, the closest approach (at ``t_name`` =), the view's style and
    legend (handles returned, to extend)."""
    n = len(rep.tracks)
    for c, tr in zip(colours, rep.tracks, strict=True):
        ax.plot(tr.pos[0, 1], tr.pos[0, 0], "o", color=c, mec="k", mew=0.6, ms=6, zorder=5)
        ax.plot(tr.goal[1], tr.goal[0], "*", color=c, mec="k", mew=0.5, ms=12, zorder=5)
        ax.annotate(
            tr.id, (tr.pos[0, 1], tr.pos[0, 0]), xytext=(4, 4), textcoords="offset points",
            fontsize=8, color=c,
        )  # fmt: skip
    _draw_closest(ax, rep, t_name)
    style_top_view(ax, "top view, fleet frame (north up)")
    handles = [
        Line2D([], [], color=c, lw=2, label=tr.id)
        for c, tr in zip(colours, rep.tracks, strict=True)
    ]
    handles += [
        Line2D([], [], color="0.3", lw=1.8, label="flown (telemetry)"),
        Line2D([], [], color="0.3", lw=1.0, ls="--", label="planned"),
        Line2D([], [], ls="", marker="o", mfc="w", mec="k", label="first position"),
        Line2D([], [], ls="", marker="*", ms=10, mfc="w", mec="k", label="goal"),
    ]
    ax.legend(handles=handles[:10] if n > 10 else handles, fontsize=7, loc="upper right",
              framealpha=0.85, ncols=2)  # fmt: skip
    return handles


def _draw_closest(ax: Axes, rep: FlightReport, t_name: str = "t") -> None:
    """The closest measured approach on the top view: the pair joined, and its numbers."""
    close = rep.closest()
    if close is None:
        return
    a, b, t = close
    pts = []
    for who in (a, b):
        tr = next(x for x in rep.tracks if x.id == who)
        p = [float(np.interp(t, tr.t, tr.pos[:, k])) for k in range(3)]
        pts.append(p)
    ax.plot([pts[0][1], pts[1][1]], [pts[0][0], pts[1][0]], color=_BAD, lw=1.2, zorder=6)
    ax.plot([p[1] for p in pts], [p[0] for p in pts], "D", color=_BAD, ms=5, zorder=6)
    ax.annotate(
        f"closest (measured): {a}-{b}, {rep.min_separation:.3f} m at {t_name} = {t:.2f} s",
        (0.02, 0.02),
        xycoords="axes fraction",
        fontsize=8,
        color=_BAD,
        bbox={"boxstyle": "round", "fc": "white", "ec": _BAD, "alpha": 0.85},
    )


def timelines(fig: Figure, gs: Any, rep: FlightReport) -> list[Axes]:
    """The three time axes (altitude, separation, tracking), sharing x over the tracks' span."""
    t_lo = min(0.0, min(float(tr.t[0]) for tr in rep.tracks))
    t_hi = max(float(tr.t[-1]) for tr in rep.tracks)
    axes: list[Axes] = []
    for row in range(3):
        axr = fig.add_subplot(gs[row, 1], sharex=axes[0] if axes else None)
        axr.grid(True, alpha=0.3)
        if row < 2:
            axr.tick_params(labelbottom=False)
        axes.append(axr)
    axes[0].set_xlim(t_lo, t_hi)
    return axes


def draw_separation(ax: Axes, rep: FlightReport) -> None:
    """The measured separation over time, with R (and R + 2e) below it."""
    r = rep.safety_distance
    if len(rep.sep):
        ax.plot(rep.sep_t, rep.sep, color="k", lw=1.3, label="min over pairs (telemetry)")
        k = int(rep.sep.argmin())
        ax.plot([rep.sep_t[k]], [rep.sep[k]], "o", color=_BAD, ms=5, zorder=5)
        top = max(float(rep.sep.max()), r or 0.0) * 1.08
        ax.set_ylim(0.0, top)
    if r is not None:
        ax.axhspan(0.0, r, color=_BAD, alpha=0.07, lw=0)
        ax.axhline(r, color=_BAD, lw=1.2, label=f"R = {r:g} m")
        if rep.tracking_tolerance:
            cert = r + 2 * rep.tracking_tolerance
            ax.axhline(cert, color=_GREY, lw=1.0, ls="--", label=f"certified R + 2e = {cert:g} m")
    ax.set_ylabel("separation [m]", fontsize=8)
    ax.legend(fontsize=7, loc="upper right")


def tracking_axis(ax: Axes, rep: FlightReport) -> None:
    """The tracking axis around its curves: the budget e, limits, labels."""
    n = len(rep.tracks)
    top = max((tr.max_tracking_error or 0.0) for tr in rep.tracks)
    if rep.tracking_tolerance:
        e = rep.tracking_tolerance
        ax.axhline(e, color=_BAD, lw=1.2, ls="--")
        ax.annotate(f"budget e = {e:g} m", (0.0, e), xycoords=("axes fraction", "data"),
                    xytext=(3, 2), textcoords="offset points", fontsize=7, color=_BAD)  # fmt: skip
        top = max(top, e)
    ax.set_ylim(0.0, max(top, 1e-3) * 1.3)  # room for the legend above the curves
    ax.set_ylabel("tracking error [m]\n|flown - plan|", fontsize=8)
    if n <= 10:
        ax.legend(fontsize=7, loc="upper right", ncols=min(n, 5))


def title(fig: Figure, rep: FlightReport, plan_text: str) -> None:
    """The figure's title (mission, drones, min separation, ``plan_text``) and result."""
    r = rep.safety_distance
    ok = bool(rep.result_lines) and rep.result_lines[0].startswith("result: OK")
    sep_text = "n/a" if rep.min_separation is None else f"{rep.min_separation:.3f} m"
    r_text = f" (R = {r:g} m)" if r is not None else ""
    fig.suptitle(
        f"{rep.mission}: {len(rep.tracks)} drones flown, min separation measured {sep_text}"
        f"{r_text}, {plan_text}",
        fontsize=12,
        x=0.06,
        ha="left",
        y=0.975,
    )
    status = rep.result_lines[0].removeprefix("result: ") if rep.result_lines else "no result"
    fig.text(0.985, 0.975, status, color=_OK if ok else _BAD, fontsize=12, fontweight="bold",
             ha="right", va="top")  # fmt: skip


def make_report(
    directory: str | os.PathLike[str], mission_path: str | None = None
) -> tuple[FlightReport, list[str]]:
    """Analyse ``DIR``'s log, write ``DIR/report.png`` and ``DIR/summary.txt``."""
    d = Path(directory)
    rep = analyse(d, mission_path)
    lines = rep.summary_lines()
    lines.append(f"report: {d / PNG_NAME}")
    try:
        draw_report(rep, d / PNG_NAME)
        (d / SUMMARY_NAME).write_text("\n".join(lines) + "\n", encoding="utf-8")
    except OSError as exc:
        raise ReportError(f"{d}: cannot write the report ({exc.strerror or exc})") from None
    return rep, lines
