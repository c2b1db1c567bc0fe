"""Plans for a flight: pieces joined in time, sub-missions between measured states, and the
rule that only a certified plan is flown."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from ..mission import Mission, MissionError, mission_to_dict, parse_mission
from ..plan import BezierSegment, Plan, Trajectory
from ..planner.fleet import PlanResult, plan_mission
from .config import FlightError, Outcome

__all__ = ["TRANSIT_LIMITS", "concat_plans", "plan_between", "plan_or_fail", "sub_mission"]

#: share of the mission's v_max / a_max the climb and the transition are planned with: they
#: are not the mission, and a vehicle that lags its setpoints strays farther from a plan at
#: its limits (on the fitted PX4 model, a transition at a_max strayed 0.65 m, at half 0.4 m)
TRANSIT_LIMITS = 0.5
FAR = 1.0e3  # m: the walls of a geofence that is only a floor (farther than any fleet flies)


def concat_plans(name: str, plans: Sequence[Plan]) -> Plan:
    """The plans one after the other in time (each drone in every plan, same ids).

    Every plan starts at t = 0 and is rest to rest, so the joins are continuous; each piece
    keeps its certificate over its own time span.
    """
    offset = 0.0
    segs: dict[str, list[BezierSegment]] = {tr.id: [] for tr in plans[0].trajectories}
    for p in plans:
        for tr in p.trajectories:
            segs[tr.id].extend(
                BezierSegment(s.t0 + offset, s.duration, s.control_points) for s in tr.segments
            )
        offset += p.t_end
    trajs = [Trajectory(i, s) for i, s in segs.items()]
    return Plan(name, plans[0].frame, plans[0].dims, trajs)


def sub_mission(
    mission: Mission,
    name: str,
    starts: np.ndarray,
    goals: np.ndarray,
    floor_down: float | None = None,
    ceiling_down: float | None = None,
) -> Mission:
    """The mission with other start and goal positions (at rest), minimum time and
    :data:`TRANSIT_LIMITS` of its speed and acceleration limits.

    ``floor_down``: lower the geofence floor (largest z, NED) to at least this, for the climb
    from the ground below it; ``ceiling_down``: raise it to at most this (a transition kept
    above its minimum altitude). A MissionError if a start or goal is outside the geofence.
    """
    data = mission_to_dict(mission)
    data["name"] = name
    data["planner"]["duration"] = "min"
    for key in ("v_max", "a_max"):
        data["limits"][key] = [float(x) * TRANSIT_LIMITS for x in data["limits"][key]]
    for d, s, g in zip(data["drones"], starts, goals, strict=True):
        d["start"] = {"position": [float(x) for x in s]}
        d["goal"] = {"position": [float(x) for x in g]}
    fence = data.get("geofence")
    if fence and floor_down is not None:
        fence["max"] = [*fence["max"][:2], max(float(fence["max"][2]), float(floor_down))]
    if ceiling_down is not None:
        if not fence:  # a floor only: far walls, the planner keeps the piece above it
            fence = data["geofence"] = {"min": [-FAR] * 3, "max": [FAR, FAR, FAR]}
        fence["max"] = [*fence["max"][:2], min(float(fence["max"][2]), float(ceiling_down))]
    return parse_mission(data, f"<{name}>")


def plan_between(
    mission: Mission,
    what: str,
    name: str,
    starts: np.ndarray,
    goals: np.ndarray,
    floor_down: float | None = None,
    ceiling_down: float | None = None,
) -> Plan:
    """The certified minimum-time plan of :func:`sub_mission`, or a FlightError saying why not
    (a start or goal outside the geofence included); ``what`` names it in that message."""
    try:
        sub = sub_mission(mission, name, starts, goals, floor_down, ceiling_down)
    except MissionError as exc:
        raise FlightError(Outcome.NO_PLAN, f"no plan for the {what}: {exc}") from None
    return plan_or_fail(plan_mission(sub), what)


def plan_or_fail(result: PlanResult, what: str) -> Plan:
    if result.certified and result.plan is not None:
        return result.plan
    reason = result.reason or "the planner returned no certified plan"
    hints = "".join(f"\n  hint: {h}" for h in result.hints)
    raise FlightError(Outcome.NO_PLAN, f"no plan for the {what}: {reason}{hints}")
