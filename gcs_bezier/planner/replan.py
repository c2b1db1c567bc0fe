"""Replanning from a switch instant: the receding horizon of the paper (Section 5, example 1:
obstacles detected at t = 5.6 s and 6.8 s while the drones fly, the fleet replans from where it
is and joins its old trajectory smoothly).

:func:`replan` keeps each drone's plan up to ``t_switch`` (the segment that holds it split
there by de Casteljau, eq. 12) and plans the rest anew from the state at ``t_switch``: the
plan's own position, velocity and acceleration there (so the joined trajectory is C2), or a
measured state given for a drone that is off its plan. The new piece is planned and certified
by the exact checker against the world as known at ``t_switch`` (:func:`world_at`): the
obstacles that have appeared by then, the moving ones where they are then, and with the same
arrival time as before. Pure: no I/O, no asyncio.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from .. import bezier
from ..checker import check_plan
from ..mission import Mission, mission_to_dict, parse_mission
from ..plan import BezierSegment, Plan, Trajectory
from .fleet import PlanResult, plan_mission
from .numbers import floats

__all__ = [
    "ReplanResult",
    "State",
    "from_switch",
    "join",
    "replan",
    "replan_first",
    "since",
    "still_certified",
    "until",
    "world_at",
]

State = tuple[np.ndarray, np.ndarray, np.ndarray]  # position, velocity, acceleration
MIN_REMAINING = 0.5  # s: a replan needs some time left before the arrival


def world_at(
    mission: Mission, t: float, *, known_at: float | None = None, keep_unknown: bool = False
) -> Mission:
    """The mission as seen at mission time ``t``, with times counted from ``t``: the obstacles
    known by ``known_at`` (default ``t``; ``appear_at <= known_at``; all of them with
    ``keep_unknown``), each moving one's centre where it is at ``t`` (``center + velocity t``)."""
    data = _world_data(mission, t, known_at, keep_unknown)
    return parse_mission(data, f"<{mission.name} at t = {t:g} s>")


def _world_data(
    mission: Mission, t: float, known_at: float | None, keep_unknown: bool = False
) -> dict[str, Any]:
    """:func:`world_at` as a mission dictionary, not yet validated."""
    data = mission_to_dict(mission)
    known = t if known_at is None else known_at
    kept = []
    for o in data.get("obstacles", []):
        if not keep_unknown and float(o.get("appear_at", 0.0)) > known + 1e-12:
            continue
        v = o.get("velocity") or []
        if v:
            o["center"] = [float(c) + float(dv) * t for c, dv in zip(o["center"], v, strict=True)]
        o["appear_at"] = max(0.0, float(o.get("appear_at", 0.0)) - t)
        kept.append(o)
    data["obstacles"] = kept
    return data


def _cut(tr: Trajectory, t: float) -> list[BezierSegment]:
    """The segments of ``tr`` over ``[t_start, t]``, the last one split at ``t`` (eq. 12)."""
    out = []
    for s in tr.segments:
        if s.t1 <= t:
            out.append(s)
        elif s.t0 < t:
            left, _ = bezier.subdivide(s.control_points, (t - s.t0) / s.duration)
            out.append(BezierSegment(s.t0, t - s.t0, left))
    return out


def until(plan: Plan, t: float) -> Plan:
    """``plan`` up to mission time ``t`` (every trajectory cut there)."""
    trajs = [Trajectory(tr.id, _cut(tr, t)) for tr in plan.trajectories]
    return Plan(plan.mission, plan.frame, plan.dims, trajs, dict(plan.stats), plan.certified)


def since(plan: Plan, t: float) -> Plan:
    """``plan`` from mission time ``t`` on, with ``t`` as its ``t = 0`` (every trajectory cut
    there, eq. 12): what is left of it, to check against the world at ``t``."""
    trajs = []
    for tr in plan.trajectories:
        segs = []
        for s in tr.segments:
            if s.t1 <= t:
                continue
            cp, t0 = s.control_points, s.t0
            if t0 < t:
                _, cp = bezier.subdivide(cp, (t - t0) / s.duration)
                t0 = t
            segs.append(BezierSegment(t0 - t, s.t1 - t0, cp))
        trajs.append(Trajectory(tr.id, segs))
    return Plan(plan.mission, plan.frame, plan.dims, trajs, dict(plan.stats), plan.certified)


def join(head: Plan, tail: Plan, t: float) -> Plan:
    """``head`` up to ``t``, then ``tail`` (planned from its own ``t = 0``) from ``t`` on."""
    trajs = []
    for tr in head.trajectories:
        after = tail.trajectory(tr.id).segments
        moved = [BezierSegment(s.t0 + t, s.duration, s.control_points) for s in after]
        trajs.append(Trajectory(tr.id, _cut(tr, t) + moved))
    return Plan(head.mission, head.frame, head.dims, trajs, dict(tail.stats), tail.certified)


def state_at(tr: Trajectory, t: float) -> State:
    """Position, velocity and acceleration of ``tr`` at ``t``."""
    return tr.position(t), tr.velocity(t), tr.acceleration(t)


@dataclass
class ReplanResult:
    """``plan``: the joined plan (None without a certified piece); ``piece``: the planner's
    result for the part from ``t_switch`` (its plan from ``t = 0``); ``world``: the mission
    it was planned and certified against."""

    plan: Plan | None
    piece: PlanResult
    world: Mission
    t_switch: float


def replan(
    mission: Mission,
    plan: Plan,
    t_switch: float,
    states: Mapping[str, State] | None = None,
    *,
    constraints: str | None = None,
    solver: str = "auto",
    tracking_tolerance: float | None = None,
    known_at: float | None = None,
) -> ReplanResult:
    """Plan every drone anew from ``t_switch`` (module docstring). ``states``: measured
    states (fleet frame) for the drones that are off their plans; the others join their own
    plan in position, velocity and acceleration. ``known_at``: the mission time the world is
    known at (default ``t_switch``; a replan started before its switch knows less)."""
    piece_mission = from_switch(mission, plan, t_switch, states, known_at=known_at)
    piece = plan_mission(
        piece_mission, constraints, solver, tracking_tolerance, initial=since(plan, t_switch)
    )
    if not piece.certified:  # the straight lines, where the plan flown led nowhere
        cold = plan_mission(piece_mission, constraints, solver, tracking_tolerance)
        piece = cold if cold.certified else piece
    joined = join(plan, piece.plan, t_switch) if piece.certified and piece.plan else None
    return ReplanResult(joined, piece, piece_mission, t_switch)


def replan_first(
    mission: Mission,
    plan: Plan,
    switches: Sequence[float],
    states_at: Callable[[float], Mapping[str, State]] | None = None,
    *,
    ready_by: Sequence[float] | None = None,
    planner: Callable[..., ReplanResult] | None = None,
    **kwargs: Any,
) -> ReplanResult:
    """:func:`replan` (or ``planner``, with its arguments: the receding horizon's,
    :func:`~.horizon.horizon_replan`) at each switch instant in turn until one is certified
    (the last result otherwise): the planner is a local method (sequential convex
    programming), and a switch a little later starts it from other directions where the first
    found no plan.
    ``states_at(t_switch)``: the measured states of the drones off their plans, at each.
    ``ready_by``: per switch instant, the ``time.monotonic()`` by which its plan is needed; an
    instant that the last attempt's time would overrun is skipped, and a plan found after its
    instant's deadline is dropped for the next instant (a plan too late is of no use)."""
    if not switches:
        raise ValueError("no switch instant given")
    result, took, last = None, 0.0, len(switches) - 1
    for i, t in enumerate(switches):
        started = time.monotonic()
        if ready_by is not None and started + took > ready_by[i] and i < last:
            continue  # too late for this one: the next instant may not be
        states = None if states_at is None else states_at(t)
        result = (planner or replan)(mission, plan, t, states, **kwargs)
        took = time.monotonic() - started
        in_time = ready_by is None or time.monotonic() <= ready_by[i]
        if result.plan is not None and (in_time or i == last):
            return result
    assert result is not None  # the last instant is always tried
    return result


def from_switch(
    mission: Mission,
    plan: Plan,
    t_switch: float,
    states: Mapping[str, State] | None = None,
    *,
    known_at: float | None = None,
) -> Mission:
    """The mission from ``t_switch`` on (times from there): the world known at ``known_at``
    (:func:`world_at`), every drone starting from its state then (the plan's, or the measured
    one in ``states``), the goals and arrival time unchanged, planned to the mission's
    ``planner.replan_tolerance``."""
    remaining = plan.t_end - t_switch
    if not (0.0 <= t_switch and remaining >= MIN_REMAINING):
        raise ValueError(
            f"t_switch {t_switch:g} s leaves {remaining:.3g} s of a {plan.t_end:g} s plan: "
            f"a replan needs at least {MIN_REMAINING:g} s"
        )
    data = _world_data(mission, t_switch, known_at)  # validated once, below
    data["name"] = f"{mission.name}-replan-{t_switch:g}"
    data["planner"]["duration"] = float(remaining)
    data["planner"]["tolerance"] = mission.planner.replan_tolerance
    given = states or {}
    for d in data["drones"]:
        p, v, a = given.get(d["id"]) or state_at(plan.trajectory(d["id"]), t_switch)
        d["start"] = {"position": floats(p), "velocity": floats(v), "acceleration": floats(a)}
    return parse_mission(data, f"<{data['name']}>")


def still_certified(
    mission: Mission,
    plan: Plan,
    t_switch: float,
    *,
    known_at: float | None = None,
    tracking_tolerance: float | None = None,
) -> bool:
    """Whether ``plan`` from ``t_switch`` on passes the exact checker against the world known
    at ``known_at``: then nothing needs replanning (a new obstacle out of everyone's way)."""
    world = from_switch(mission, plan, t_switch, known_at=known_at)
    return check_plan(since(plan, t_switch), world, tracking_tolerance=tracking_tolerance).ok
