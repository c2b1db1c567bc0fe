"""A flight resumed after a link loss in its report: its legs.

``on_link_return: resume`` holds the fleet when a link is lost, and when it is back plans the
fleet again from where it hovers to the goals and flies that plan on a restarted mission clock
(``plan`` line with ``resumed``, then new ``clock`` lines from ``t_plan = 0``). Each such plan
starts a *leg*; within a leg the last plan line counts (the one after the takeoff), with its
replans in flight joined on, as for a flight of one leg.

* **Tracking** on each leg against its own plan on its own clock, while it followed: from the
  leg's plan line until its clock stopped for good (the fleet held; the last leg: to the end).
* **Separation** from the measured positions on the log's own time axis (wall seconds since
  the log opened), over the whole flight: it needs no mission clock.
* **Arrival** against the last leg's goals.
* **Picture** on log time: every leg's planned and flown paths (the earlier ones fainter), where
  the flight stopped (x) and where it resumed (square), the gap between the legs shaded.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.axes import Axes
from matplotlib.lines import Line2D

from .plan import Plan
from .plot import _GREY, _colours, _lines, draw_geofence, sample_plan
from .report import (
    LOG_NAME,
    SEPARATION_STEP,
    DroneTrack,
    FlightReport,
    MissionClock,
    ReportError,
    _arrival,
    _clock_segments,
    _mission_clock,
    _separation,
    arrival_text,
    draw_separation,
    draw_top_common,
    flight_facts,
    measured_positions,
    report_figure,
    table,
    timelines,
    title,
    tracking_axis,
)
from .report_replans import Switch, draw_obstacles, draw_switches, final_plan, switches

__all__ = ["Leg", "LegBounds", "analyse_legs", "draw_legs", "leg_bounds", "legs_summary"]

_EARLIER = 0.35  # alpha of the earlier legs' paths
_STOP = "#333333"  # where the flight stopped / resumed


@dataclass(frozen=True)
class LegBounds:
    """Where a leg is in the log: its first plan line, its last one (the one flown), and the
    row after it (the next leg's first plan line, or the end)."""

    first: int
    plan: int
    end: int


@dataclass
class Leg:
    """One leg of a resumed flight: its plan, clock and tracking (mission time of its own)."""

    number: int  # 1, 2, ...
    plan: Plan  # what the leg flew in the end (its replans joined on)
    first_plan: Plan | None  # the plan before its first replan, if any
    mission_start: float
    start: float  # log time of the leg's plan line
    clock_start: float | None  # log time its mission clock started (None: it never did)
    stopped: float | None  # log time its clock stopped for good (the fleet held); last: None
    reason: str  # why it stopped (the abort), "" if unknown or the last leg
    switches: list[Switch]
    tracks: list[DroneTrack]  # tracked samples only: t = tracking_t, mission time of the leg
    tracking_wall: list[np.ndarray] = field(default_factory=list)  # their log times, per drone
    plan_wall: np.ndarray = field(default_factory=lambda: np.zeros(0))  # log times while flown
    plan_m: np.ndarray = field(default_factory=lambda: np.zeros(0))  # the clock's time then

    @property
    def max_tracking_error(self) -> float | None:
        values = [tr.max_tracking_error for tr in self.tracks if tr.max_tracking_error is not None]
        return max(values) if values else None

    def wall_of(self, m: float) -> float:
        """Log time at which the leg's clock read ``m`` (first time; clamped to the flown)."""
        if not len(self.plan_m):
            return self.start
        return float(
            self.plan_wall[min(int(np.searchsorted(self.plan_m, m)), len(self.plan_m) - 1)]
        )


# --------------------------------------------------------------------------------- reading


def leg_bounds(rows: list[dict[str, Any]], at: list[int]) -> list[LegBounds]:
    """The legs of the log from its plan lines ``at``: a new one at a plan line marked
    ``resumed``, or one logged after the mission clock ran (older logs)."""
    firsts = [at[0]]
    for prev, i in zip(at, at[1:], strict=False):
        ran = any(r["kind"] == "clock" for r in rows[prev:i])
        if rows[i].get("resumed") or ran:
            firsts.append(i)
    ends = [*firsts[1:], len(rows)]
    return [
        LegBounds(lo, max(i for i in at if lo <= i < hi), hi)
        for lo, hi in zip(firsts, ends, strict=True)
    ]


@dataclass
class _Clock:
    """A leg's mission clock: log time -> its mission time (None: it never ran), its rate."""

    mission_time: MissionClock | None
    rate: float | None
    start: float | None
    stopped: float | None


def _leg_clock(
    log: Path, rows: list[dict[str, Any]], b: LegBounds, plan: Plan, last: bool
) -> _Clock:
    """The leg's mission clock from its clock lines (or setpoints), and where it stopped."""
    since = float(rows[b.plan]["t"])
    sp = [r for r in rows[b.plan : b.end] if r["kind"] == "setpoint"]
    segments = _clock_segments(rows[: b.end], b.plan)
    if not (segments or any(0 < (r.get("t_plan") or 0) < plan.t_end for r in sp)):
        return _Clock(None, None, None, None if last else float(rows[b.end]["t"]))
    mission_time, k = _mission_clock(log, plan, [r for r in sp if r["t"] >= since], segments)
    running = [r for r in sp if r.get("t_plan") is not None]
    start = segments[0][0] if segments else float(running[0]["t"]) if running else since
    stopped = None
    if not last:
        stopped = segments[-1][0] if segments and segments[-1][2] == 0 else rows[b.end]["t"]
    return _Clock(mission_time, float(k), float(start), None if stopped is None else float(stopped))


def _reason(rows: list[dict[str, Any]], b: LegBounds) -> str:
    """Why the leg stopped: its first abort line."""
    for r in rows[b.plan : b.end]:
        text = str(r.get("text", "")) if r["kind"] == "event" else ""
        if text.startswith("ABORT: "):
            return text.removeprefix("ABORT: ")
    return ""


def _leg_tracks(
    plan: Plan, clock: _Clock, since: float, wall: dict[str, np.ndarray], pos: dict[str, Any]
) -> tuple[list[DroneTrack], list[np.ndarray]]:
    """Each drone's tracking against the leg's plan on the leg's clock, while it followed."""
    tracks, walls = [], []
    hi = np.inf if clock.stopped is None else clock.stopped
    for tr in plan.trajectories:
        t_wall, p = wall[tr.id], pos[tr.id]
        goal = np.asarray(tr.position(plan.t_end), dtype=float)
        if clock.mission_time is None:
            empty = np.zeros(0)
            tracks.append(DroneTrack(tr.id, empty, np.zeros((0, 3)), empty, empty, None, goal))
            walls.append(empty)
            continue
        m = clock.mission_time(t_wall)
        follow = (t_wall >= since) & (t_wall <= hi) & (m >= 0.0) & (m <= plan.t_end)
        err = np.linalg.norm(p[follow] - tr.position(m[follow]), axis=-1)
        tracks.append(DroneTrack(tr.id, m[follow], p[follow], m[follow], err, None, goal))
        walls.append(t_wall[follow])
    return tracks, walls


def _leg(
    log: Path,
    rows: list[dict[str, Any]],
    n: int,
    b: LegBounds,
    measured: tuple[dict[str, np.ndarray], dict[str, Any]] | None = None,
) -> tuple[Leg, _Clock]:
    """Leg ``n`` (its tracking once ``measured`` positions are given)."""
    first = Plan.from_dict(rows[b.plan]["plan"], str(log))
    if first.dims != 3:
        raise ReportError(f"{log}: the plan is {first.dims}-D; a flight is 3-D")
    since = float(rows[b.plan]["t"])
    leg_rows = rows[b.first : b.end]
    plan = final_plan(leg_rows, since, first, str(log))
    clock = _leg_clock(log, rows, b, plan, last=b.end == len(rows))
    tracks, walls = _leg_tracks(plan, clock, since, *measured) if measured else ([], [])
    leg = Leg(
        number=n,
        plan=plan,
        first_plan=first if plan is not first else None,
        mission_start=float(rows[b.plan].get("mission_start", 0.0)),
        start=since,
        clock_start=clock.start,
        stopped=clock.stopped,
        reason=_reason(rows, b) if clock.stopped is not None else "",
        switches=switches(leg_rows, since),
        tracks=tracks,
        tracking_wall=walls,
    )
    if clock.mission_time is not None and clock.start is not None:
        end = clock.stopped if clock.stopped is not None else float(rows[-1]["t"])
        leg.plan_wall = np.linspace(clock.start, max(end, clock.start), 600)
        leg.plan_m = np.maximum.accumulate(clock.mission_time(leg.plan_wall))
    return leg, clock


def analyse_legs(
    d: Path, rows: list[dict[str, Any]], mission_path: str | None, bounds: list[LegBounds]
) -> FlightReport:
    """A resumed flight measured leg by leg (module docstring)."""
    log = d / LOG_NAME
    plain = [_leg(log, rows, n, b) for n, b in enumerate(bounds, 1)]  # clocks, plans
    budget = [r for r in rows if r["kind"] == "budget"]
    e = budget[-1].get("tracking_tolerance") if budget else None
    rates = [c.rate for _leg_, c in plain if c.rate is not None]
    k = rates[-1] if rates else float(budget[-1].get("speed_factor", 1.0)) if budget else 1.0
    sp = [r for r in rows if r["kind"] == "setpoint" and r["t"] >= rows[bounds[0].plan]["t"]]
    last_plan = plain[-1][0].plan
    wall, pos = {}, {}
    for tr in last_plan.trajectories:
        wall[tr.id], pos[tr.id] = measured_positions(log, rows, tr.id, sp, k)
    legs = [_leg(log, rows, n, b, (wall, pos))[0] for n, b in enumerate(bounds, 1)]
    last = legs[-1]
    tracks = []
    for i, tr in enumerate(last_plan.trajectories):
        goal = np.asarray(tr.position(last_plan.t_end), dtype=float)
        arrival = _arrival(rows[bounds[-1].first :], tr.id, wall[tr.id], pos[tr.id], goal)
        t_follow = np.concatenate([leg.tracking_wall[i] for leg in legs])
        err = np.concatenate([leg.tracks[i].tracking for leg in legs])
        tracks.append(DroneTrack(tr.id, wall[tr.id], pos[tr.id], t_follow, err, arrival, goal))
    grid, sep, pa, pb = _separation(tracks, SEPARATION_STEP / k)
    world, r, r_source, result_lines = flight_facts(d, rows, mission_path)
    return FlightReport(
        mission=legs[0].plan.mission or "(unnamed)",
        plan=last.plan,
        mission_start=last.mission_start,
        speed_factor=float(k),
        safety_distance=r,
        r_source=r_source,
        tracks=tracks,
        sep_t=grid,
        sep=sep,
        sep_pair=(pa, pb),
        result_lines=result_lines,
        tracking_tolerance=None if e is None else float(e),
        clock_started=last.clock_start is not None,
        first_plan=last.first_plan,
        switches=last.switches,
        world=world,
        legs=legs,
    )


# --------------------------------------------------------------------------------- summary


def leg_at(rep: FlightReport, t: float) -> int:
    """The number of the leg flying at log time ``t``."""
    return max((leg.number for leg in rep.legs if leg.start <= t), default=1)


def _leg_row(leg: Leg) -> tuple[str, str]:
    plan = f"{leg.plan.t_end:.2f} s of plan"
    if leg.mission_start > 0:
        plan += f" (mission part from t = {leg.mission_start:.2f} s)"
    if leg.clock_start is None:
        flown = "its mission clock never started"
    else:
        flown = f"clock started at log t = {leg.clock_start:.2f} s"
    if leg.stopped is not None:
        flown += f", stopped at log t = {leg.stopped:.2f} s"
        flown += f" ({leg.reason})" if leg.reason else ""
    replans = f", {len(leg.switches)} replan(s)" if leg.switches else ""
    return (f"leg {leg.number}", f"{plan}; {flown}{replans}")


def legs_summary(rep: FlightReport) -> list[str]:
    """The summary of a resumed flight: every leg, each drone's tracking per leg."""
    rows: list[tuple[str, str]] = [("mission", f"{rep.mission} ({len(rep.tracks)} drones)")]
    if rep.result_lines:
        rows.append(("flight result", rep.result_lines[0].removeprefix("result: ")))
    rows.append(
        (
            "legs",
            f"{len(rep.legs)} (resumed {len(rep.legs) - 1}x after the fleet held), "
            f"speed factor {rep.speed_factor:.3g}",
        )
    )
    rows += [_leg_row(leg) for leg in rep.legs]
    rows += rep.budget_rows()
    rows.append(rep.separation_row(lambda t: f"log t = {t:.2f} s, leg {leg_at(rep, t)}"))
    out = table(rows)
    out.append("per drone (measured from telemetry, fleet frame; tracking per leg):")
    for i, tr in enumerate(rep.tracks):
        parts = []
        for leg in rep.legs:
            lt = leg.tracks[i]
            mte, mtt = lt.max_tracking_error, lt.max_tracking_time
            parts.append(f"leg {leg.number} " + ("n/a" if mte is None else
                                                 f"{mte:.3f} m at t = {mtt:.2f} s"))  # fmt: skip
        out.append(
            f"  {tr.id}: max tracking error {'; '.join(parts)}, arrival error {arrival_text(tr)}"
        )
    out.append(
        "times: tracking in each leg's mission time (sim s, 0 = that leg's clock start); "
        "separation and the picture in log time (wall s since the log opened)"
    )
    return out


# --------------------------------------------------------------------------------- drawing


def _at(tr: DroneTrack, t: float, before: bool) -> np.ndarray | None:
    """The drone's last measured position at or before ``t`` (``before``), else its first at
    or after; None if there is none."""
    o = np.argsort(tr.t, kind="stable")
    ts, ps = tr.t[o], tr.pos[o]
    k = int(np.searchsorted(ts, t, side="right")) - 1 if before else int(np.searchsorted(ts, t))
    return ps[k] if 0 <= k < len(ts) else None


def _resumed_at(leg: Leg) -> float:
    """Log time the leg's flight began: its clock start, else its plan line."""
    return leg.clock_start if leg.clock_start is not None else leg.start


def _draw_legs_top(ax: Axes, rep: FlightReport, colours: list[Any]) -> None:
    """Every leg's planned (dashed) and flown (solid) paths, the earlier legs faint; an x where
    the flight stopped and a square where it resumed."""
    for leg in rep.legs:
        faint = leg is not rep.legs[-1]
        s = sample_plan(leg.plan)
        _lines(ax, s.pos[:, :, 1], s.pos[:, :, 0], colours, linewidths=0.8 if faint else 1.0,
               linestyles="--", alpha=_EARLIER if faint else 0.8)  # fmt: skip
        hi = np.inf if leg.stopped is None else leg.stopped
        nxt = rep.legs[leg.number] if faint else None
        upto = np.inf if nxt is None else _resumed_at(nxt)
        lo = -np.inf if leg.number == 1 else _resumed_at(leg)
        for c, tr in zip(colours, rep.tracks, strict=True):
            here = (tr.t >= lo) & (tr.t < upto)
            o = np.argsort(tr.t[here], kind="stable")
            ax.plot(tr.pos[here][o, 1], tr.pos[here][o, 0], color=c, lw=1.4 if faint else 1.8,
                    alpha=_EARLIER if faint else 0.9, zorder=3)  # fmt: skip
            stop = _at(tr, hi, before=True) if leg.stopped is not None else None
            back = _at(tr, upto, before=False) if nxt is not None else None
            if stop is not None:
                ax.plot(stop[1], stop[0], "X", color=c, mec=_STOP, mew=0.8, ms=9, zorder=6)
            if back is not None:
                ax.plot(back[1], back[0], "s", color=c, mec=_STOP, mew=0.8, ms=6, zorder=6)


def _draw_legs_time(axes: list[Axes], rep: FlightReport, colours: list[Any]) -> None:
    """On log time: each leg's clock start, the gaps shaded, planned vs flown altitude and the
    tracking per leg."""
    for leg in rep.legs:
        if leg.clock_start is not None:
            for axr in axes:
                axr.axvline(leg.clock_start, color=_GREY, lw=0.8, ls=":")
            axes[0].annotate(f"leg {leg.number}", (leg.clock_start, 1.0), xycoords=("data",
                             "axes fraction"), xytext=(2, -9), textcoords="offset points",
                             fontsize=7, color=_GREY)  # fmt: skip
        if leg.stopped is not None:
            for axr in axes:
                axr.axvspan(leg.stopped, _resumed_at(rep.legs[leg.number]), color=_STOP,
                            alpha=0.08, lw=0)  # fmt: skip
            axes[0].annotate("held: link lost", (leg.stopped, 1.0), xycoords=("data",
                             "axes fraction"), xytext=(2, -18), textcoords="offset points",
                             fontsize=7, color=_STOP)  # fmt: skip
        faint = leg is not rep.legs[-1]
        if len(leg.plan_wall):
            m = np.clip(leg.plan_m, 0.0, leg.plan.t_end)
            z = np.stack([tr.position(m)[:, 2] for tr in leg.plan.trajectories])
            _lines(axes[0], leg.plan_wall, -z, colours, linewidths=1.0, linestyles="--",
                   alpha=_EARLIER + 0.2 if faint else 0.8)  # fmt: skip
        for i, c in enumerate(colours):
            label = rep.tracks[i].id if not faint else None
            axes[2].plot(leg.tracking_wall[i], leg.tracks[i].tracking, color=c, lw=1.2,
                         alpha=0.6 if faint else 1.0, label=label)  # fmt: skip
    for c, tr in zip(colours, rep.tracks, strict=True):
        o = np.argsort(tr.t, kind="stable")
        axes[0].plot(tr.t[o], -tr.pos[o, 2], color=c, lw=1.4)
    axes[0].set_ylabel("altitude [m]\n(flown -, planned --)", fontsize=8)
    axes[-1].set_xlabel("log time [s] (wall seconds since the log opened; legs on their own "
                        "mission clocks)")  # fmt: skip


def draw_legs(rep: FlightReport, path: str | os.PathLike[str]) -> None:
    """The report's picture of a resumed flight (module docstring), on log time."""
    colours = _colours(len(rep.tracks))
    fig, gs = report_figure()
    ax = fig.add_subplot(gs[:, 0])
    if rep.world is not None:
        draw_obstacles(ax, rep.world, rep.mission_start, rep.switches)
        draw_geofence(ax, rep.world.geofence)
    _draw_legs_top(ax, rep, colours)
    handles = draw_top_common(ax, rep, colours, "log t")
    axes = timelines(fig, gs, rep)
    _draw_legs_time(axes, rep, colours)
    draw_separation(axes[1], rep)
    tracking_axis(axes[2], rep)
    for leg in rep.legs:
        if leg.switches:
            draw_switches(ax, axes, leg.plan, leg.switches, leg.wall_of, f"{leg.number}.")
    handles += [
        Line2D([], [], color="0.3", lw=1.4, alpha=_EARLIER, label="earlier legs"),
        Line2D([], [], ls="", marker="X", mfc="w", mec=_STOP, ms=8, label="held (link lost)"),
        Line2D([], [], ls="", marker="s", mfc="w", mec=_STOP, label="resumed from"),
    ]
    ax.legend(handles=handles[:10] + handles[-3:] if len(handles) > 13 else handles, fontsize=7,
              loc="upper right", framealpha=0.85, ncols=2)  # fmt: skip
    plans = " + ".join(f"{leg.plan.t_end:.1f}" for leg in rep.legs)
    title(fig, rep, f"{len(rep.legs)} legs (resumed), plans {plans} s")
    fig.savefig(os.fspath(path))
