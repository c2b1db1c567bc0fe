"""The replans of a flight in its report: when and where the plan was switched in flight
(``replan`` and ``braking`` lines of the log), the plan flown in the end, and the mission's
obstacles where they were at each switch (the picture of the paper's Fig. 6: paths, obstacles
as they were detected, and the points the fleet replanned from)."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
from matplotlib.axes import Axes
from matplotlib.patches import Circle

from .plan import Plan, PlanFormatError

__all__ = [
    "LostRegion",
    "Switch",
    "draw_lost_regions",
    "draw_obstacles",
    "draw_switches",
    "final_plan",
    "lost_regions",
    "switches",
]

_SWITCH = "#6a3d9a"  # the replan markers (purple: neither a drone's colour nor "bad" red)
_BRAKE = "#b15928"
_OBSTACLE = "0.45"


@dataclass(frozen=True)
class Switch:
    """One switch of plans in flight, at plan time ``t`` (the report's time axis)."""

    kind: str  # "replan" or "braking"
    t: float
    appeared: str  # what the switch was for (obstacle ids)
    ms: float | None  # wall ms the planner took
    known_at: float | None  # plan time the obstacles became known, if logged


@dataclass(frozen=True)
class LostRegion:
    """A drone lost in flight (``on_link_loss: replan``): its failsafe region (fleet frame),
    the keep-out radius the others were replanned with (region + R), and where the model had
    it start and stop."""

    drone: str
    shape: str  # "sphere" or "cylinder"
    center: tuple[float, ...]
    radius: float
    keep_out: float
    start: tuple[float, ...]
    stop: tuple[float, ...]


def lost_regions(rows: list[dict[str, Any]], since: float) -> list[LostRegion]:
    """The failsafe regions logged after log time ``since`` (``lost_region`` records)."""
    return [
        LostRegion(
            drone=str(r.get("drone", "?")),
            shape=str(r.get("shape", "sphere")),
            center=tuple(float(x) for x in r["center"]),
            radius=float(r["radius"]),
            keep_out=float(r.get("keep_out", r["radius"])),
            start=tuple(float(x) for x in r.get("start", r["center"])),
            stop=tuple(float(x) for x in r.get("stop", r["center"])),
        )
        for r in rows
        if r["kind"] == "lost_region" and float(r["t"]) >= since
    ]


def draw_lost_regions(ax: Axes, regions: list[LostRegion]) -> None:
    """Each lost drone's failsafe region on the top view (hatched), the others' keep-out
    circle about it (dotted) and the modelled path from its last position to its stop."""
    for reg in regions:
        at = (reg.center[1], reg.center[0])
        ax.add_patch(Circle(at, reg.radius, fc="none", ec=_BRAKE, hatch="///", lw=0.8, zorder=2))
        ax.add_patch(Circle(at, reg.keep_out, fc="none", ec=_BRAKE, ls=":", lw=0.8, zorder=2))
        ax.plot([reg.start[1], reg.stop[1]], [reg.start[0], reg.stop[0]], color=_BRAKE, lw=1.0)
        ax.annotate(
            f"{reg.drone} lost: failsafe region",
            at,
            xytext=(0, -10),
            textcoords="offset points",
            fontsize=7,
            color=_BRAKE,
            ha="center",
        )


def switches(rows: list[dict[str, Any]], since: float) -> list[Switch]:
    """The switches logged after log time ``since`` (the flight's last plan), in order."""
    out = []
    for r in rows:
        if r["kind"] not in ("replan", "braking") or float(r["t"]) < since:
            continue
        if not r.get("ok") or r.get("kept") or "plan" not in r:
            continue
        start = float(r.get("mission_start", 0.0))
        out.append(
            Switch(
                kind=str(r["kind"]),
                t=start + float(r["t_switch"]),
                appeared=str(r.get("appeared", "")),
                ms=None if r.get("ms") is None else float(r["ms"]),
                known_at=None if r.get("known_at") is None else start + float(r["known_at"]),
            )
        )
    return out


def final_plan(rows: list[dict[str, Any]], since: float, plan: Plan, where: str) -> Plan:
    """The plan the fleet flew in the end: the last switch's (its past is the plan before it,
    unchanged) or ``plan`` when nothing was switched."""
    last = None
    for r in rows:
        if r["kind"] in ("replan", "braking") and float(r["t"]) >= since and r.get("ok"):
            last = r.get("plan", last)
    if last is None:
        return plan
    try:
        return Plan.from_dict(last, where)
    except PlanFormatError:
        return plan  # a corrupt replan line: the plan before it still says what was meant


def draw_switches(
    top: Axes,
    timelines: list[Axes],
    plan: Plan,
    events: list[Switch],
    x_of: Callable[[float], float] | None = None,
    prefix: str = "",
) -> None:
    """Each switch on the top view (every drone's planned point at that instant, numbered
    ``prefix`` k) and as a vertical line on the time axes, at ``x_of(t)`` (default: the plan
    time itself)."""
    for k, ev in enumerate(events, 1):
        x = ev.t if x_of is None else x_of(ev.t)
        colour = _BRAKE if ev.kind == "braking" else _SWITCH
        pts = np.array([tr.position(ev.t) for tr in plan.trajectories])
        top.plot(pts[:, 1], pts[:, 0], "X", color=colour, mec="w", mew=0.6, ms=8, zorder=7)
        label = f"{prefix}{k}" if ev.kind == "replan" else f"{prefix}{k} brake"
        for p in pts:
            top.annotate(
                label,
                (p[1], p[0]),
                xytext=(5, -10),
                textcoords="offset points",
                fontsize=7,
                color=colour,
                fontweight="bold",
            )
        for ax in timelines:
            ax.axvline(x, color=colour, lw=1.0, ls="-.", alpha=0.8)
        took = "" if ev.ms is None else f", {ev.ms:.0f} ms"
        timelines[0].annotate(
            f"{label}: {ev.appeared}{took}",
            (x, 0.0),
            xycoords=("data", "axes fraction"),
            xytext=(2, 3 + 9 * ((k - 1) % 3)),
            textcoords="offset points",
            fontsize=7,
            color=colour,
        )


def draw_obstacles(ax: Axes, mission: Any, mission_start: float, events: list[Switch]) -> None:
    """The mission's obstacles on the top view: a static one as its keep-out circle; a moving
    one where it was when it became known (solid, with its velocity as an arrow) and where it
    is at each later switch (faint); one that appears in flight is labelled with its time."""
    for ob in mission.obstacles:
        c = np.asarray(ob.center, dtype=float)
        v = np.asarray(ob.velocity if ob.velocity else np.zeros(len(c)), dtype=float)
        first = max(0.0, float(ob.appear_at))
        moments = [first] + [ev.t - mission_start for ev in events if ev.t - mission_start > first]
        for k, t in enumerate(moments):
            at = c + v * t
            ax.add_patch(
                Circle(
                    (at[1], at[0]),
                    float(ob.radius),
                    fc=_OBSTACLE,
                    alpha=0.35 if k == 0 else 0.12,
                    ec="0.2",
                    lw=0.6,
                    zorder=2,
                )
            )
        at = c + v * first
        if np.any(v):
            ax.annotate(
                "",
                (at[1] + v[1], at[0] + v[0]),
                (at[1], at[0]),
                arrowprops={"arrowstyle": "->", "color": "0.2", "lw": 0.9},
                zorder=4,
            )
        when = f" (t = {first:g} s)" if first > 0 else ""
        ax.annotate(
            f"{ob.id}{when}",
            (at[1], at[0]),
            xytext=(0, 0),
            textcoords="offset points",
            fontsize=7,
            color="0.15",
            ha="center",
            va="center",
            zorder=4,
        )
