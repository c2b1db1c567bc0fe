"""A certified braking trajectory: the fallback when no certified replan is found in time.

:func:`braking_plan` keeps every drone's plan up to ``t_switch`` (split there by de Casteljau,
eq. 12, with :func:`~.replan.join`) and from ``t_switch`` flies one Bézier piece that starts
with the plan's position, velocity and acceleration there (C2; or a measured state) and ends
at rest where it stops, then holds that point until a common end time. The joined plan is
certified by the exact checker (:func:`~gcs_bezier.checker.check_plan`, separation R + 2e,
obstacle radii + e, geofence shrunk by e) against the world as known (:func:`~.replan.world_at`);
only a certified plan is returned. Pure: no I/O, no asyncio.

The braking piece (equation numbers of the paper, as in :mod:`gcs_bezier.bezier`). Over
``[t_switch, t_switch + T]`` it is ``y(tau) = sum_k y_k B_{k,n}(tau)``, ``tau = (t - t_switch)/T``
(eq. 18-19), of degree n >= 5. Its velocity and acceleration are Bézier curves (eq. 20) with the
control points (eq. 21)::

    v_k = n (y_{k+1} - y_k) / T                        k = 0 .. n-1
    a_k = (n - 1) (v_{k+1} - v_k) / T                  k = 0 .. n-2

The start state (p0, v0, a0) fixes y_0, y_1, y_2 (eq. 10 and 21): ``v_0 = v0`` and
``v_1 = v0 + a0 T / (n - 1)``. At rest at the end fixes y_{n-2}, y_{n-1}, y_n: ``v_{n-1} = 0``
(zero end velocity) and ``v_{n-2} = 0`` (zero end acceleration ``a_{n-2}``); the stop point
``y_n`` is free. In between, on every axis, the velocity control points ramp linearly down::

    v_k = v_1 (n - 2 - k) / (n - 3)                    k = 1 .. n-2
    a_0 = a0,   a_k = -(n - 1) v_1 / ((n - 3) T)       k = 1 .. n-3,   a_{n-2} = 0
    y_0 = p0,   y_{k+1} = y_k + T v_k / n              (the stop point is y_n)

By the convex hull property (partition of unity, eq. 9) each axis of ``v(tau)`` and ``a(tau)``
stays between its control points, so the bounds of eq. 22 hold for all tau once, per axis with
the mission's v_max and a_max (|v0| <= v_max and |a0| <= a_max: the state at the switch)::

    (V)  |v0 + a0 T / (n - 1)| <= v_max
    (A)  |v0 + a0 T / (n - 1)| <= a_max T (n - 3) / (n - 1)

Each is a pair of inequalities linear in T, so the durations that pass form an interval per axis
(and the ramp is the best choice of v_2 .. v_{n-3} for them: going from v_1 to 0 in n - 3 steps
of at most a_max T / (n - 1) each is exactly (A)). The duration chosen is the shortest one every
axis allows: the largest lower end of the intervals, if no upper end is below it. (V) gives an
upper end only when a0 pushes the speed on towards v_max: a drone at nearly v_max and still
accelerating may have none at degree n; a higher degree shortens that phase (v_1 - v0 shrinks
as 1 / (n - 1)), so the lowest degree from the plan's up to the mission's highest that has a
duration is used (and with none, no braking plan: the reason says so).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field

import numpy as np

from ..checker import CheckReport, check_plan
from ..mission import MAX_DEGREE, Mission, MissionError, mission_to_dict, parse_mission
from ..plan import BezierSegment, Plan, Trajectory
from .numbers import floats
from .replan import State, join, since, state_at, world_at

__all__ = ["BrakingResult", "Stop", "braking_duration", "braking_piece", "braking_plan"]

MIN_DEGREE = 5  # y_0..y_2 for the start state, y_{n-2}..y_n for the rest, one ramp step between
MIN_BRAKE = 0.05  # s: the shortest braking piece (a drone already at rest still gets one)
T_SLACK = 1e-6  # relative: the duration chosen, a hair above the shortest (rounding)


@dataclass(frozen=True)
class Stop:
    """Where and when one drone stops: at rest at ``position`` from mission time ``t_stop``."""

    drone: str
    position: np.ndarray
    t_stop: float


@dataclass
class BrakingResult:
    """``plan``: the joined plan (the old one up to ``t_switch``, braking, holding until
    ``t_end``), None unless certified; ``reason`` why not; ``stops``: each drone's stop (empty
    when no duration fits the limits); ``report``: the exact checker's (None if not run)."""

    plan: Plan | None
    t_switch: float
    stops: list[Stop] = field(default_factory=list)
    reason: str = ""
    report: CheckReport | None = None

    @property
    def certified(self) -> bool:
        return self.plan is not None

    @property
    def t_stop(self) -> float:
        """When the last drone is at rest (mission time)."""
        return max((s.t_stop for s in self.stops), default=self.t_switch)


def braking_duration(
    v0: np.ndarray, a0: np.ndarray, v_max: np.ndarray, a_max: np.ndarray, degree: int
) -> float | None:
    """The shortest T passing (V) and (A) on every axis (module docstring), at least
    ``MIN_BRAKE``; None if no T does (or the start state itself is out of the limits)."""
    n = int(degree)
    if n < MIN_DEGREE:
        raise ValueError(f"a braking piece needs degree >= {MIN_DEGREE} (got {n})")
    v0, a0 = np.asarray(v0, float).ravel(), np.asarray(a0, float).ravel()
    vm = np.broadcast_to(np.asarray(v_max, float), v0.shape)
    am = np.broadcast_to(np.asarray(a_max, float), v0.shape)
    if np.any(np.abs(v0) > vm * (1 + 1e-9)) or np.any(np.abs(a0) > am * (1 + 1e-9)):
        return None
    c, k = n - 1.0, am * (n - 3.0) / (n - 1.0)
    lo, hi = 0.0, math.inf
    # every constraint as alpha T >= beta: (V) as -v_max <= v0 + a0 T / c <= v_max, (A) as
    # +-(v0 + a0 T / c) <= k T
    rows = [(-a0 / c, v0 - vm), (a0 / c, -vm - v0), (k - a0 / c, v0), (k + a0 / c, -v0)]
    for alpha, beta in rows:
        for al, be in zip(alpha, beta, strict=True):
            if al > 0:
                lo = max(lo, be / al)
            elif al < 0:
                hi = min(hi, be / al)
            elif be > 0:
                return None
    t = max(MIN_BRAKE, lo * (1.0 + T_SLACK))
    if t <= hi:
        return t
    return lo if MIN_BRAKE <= lo <= hi else None


def braking_piece(state: State, duration: float, degree: int) -> np.ndarray:
    """Control points ``(degree + 1, d)`` of the braking piece from ``state`` over
    ``duration`` (module docstring): the start state matched, at rest at the end."""
    p0, v0, a0 = (np.asarray(x, float).ravel() for x in state)
    n, big_t = int(degree), float(duration)
    v1 = v0 + a0 * big_t / (n - 1)
    ramp = (n - 2 - np.arange(1, n - 1)) / (n - 3.0)  # v_1 .. v_{n-2}: from v_1 down to 0
    vel = np.vstack([v0, ramp[:, None] * v1, np.zeros_like(v0)])  # v_0 .. v_{n-1}
    return np.vstack([p0, p0 + np.cumsum(vel, axis=0) * big_t / n])


def braking_plan(
    plan: Plan,
    mission: Mission,
    t_switch: float,
    *,
    tracking_tolerance: float | None,
    known_at: float | None = None,
    states: Mapping[str, State] | None = None,
    t_end: float | None = None,
    hold: float = 0.0,
    degree: int | None = None,
) -> BrakingResult:
    """Brake every drone from ``t_switch`` and hold (module docstring), certified or None.

    ``states``: measured states (fleet frame) for drones that are off their plans; the others
    brake from their plan's state (C2). ``known_at``: the mission time the world is known at
    (default ``t_switch``). The plan is certified from ``known_at`` on (from ``t_switch`` when
    measured states are given: they are where the plan starts), as the world is known then.
    The common end time is ``t_end``, or when the last drone is at rest plus ``hold`` s if
    that is later. ``degree``: of the braking pieces (default: the lowest, from the plan's
    highest and at least 5 up to the mission's highest, that has a duration within the
    limits)."""
    if not plan.trajectories[0].t_start <= t_switch < plan.t_end:
        raise ValueError(f"t_switch {t_switch:g} s is outside the plan [0, {plan.t_end:g}] s")
    n0 = max(MIN_DEGREE, degree or max(s.degree for tr in plan.trajectories for s in tr.segments))
    degrees = [n0] if degree else list(range(n0, MAX_DEGREE + 1))
    given = states or {}
    v_max, a_max = np.asarray(mission.limits.v_max), np.asarray(mission.limits.a_max)
    pieces, stops = [], []
    for tr in plan.trajectories:
        st = given.get(tr.id) or state_at(tr, t_switch)
        fit = next(
            ((n, t) for n in degrees if (t := braking_duration(st[1], st[2], v_max, a_max, n))),
            None,
        )
        if fit is None:
            why = (
                f"drone {tr.id}: no braking duration within v_max/a_max from velocity "
                f"{_pt(st[1])}, acceleration {_pt(st[2])} at degree {degrees[0]}"
                + (f" to {degrees[-1]}" if len(degrees) > 1 else "")
            )
            return BrakingResult(None, t_switch, reason=why)
        n, dur = fit
        cp = braking_piece(st, dur, n)
        pieces.append((tr.id, cp, dur))
        stops.append(Stop(tr.id, cp[-1].copy(), t_switch + dur))
    end = max(max(s.t_stop for s in stops) + float(hold), float(t_end or 0.0))
    tail = _tail(plan, pieces, end - t_switch)
    joined = join(plan, tail, t_switch)
    t_check = t_switch if given or known_at is None else min(float(known_at), t_switch)
    try:
        world = _stop_world(mission, joined, t_check, stops, known_at)
    except MissionError as exc:  # e.g. two drones would stop closer than the mission allows
        return BrakingResult(None, t_switch, stops, f"the stops are not a mission: {exc}")
    report = check_plan(since(joined, t_check), world, tracking_tolerance=tracking_tolerance)
    if not report.ok:
        return BrakingResult(None, t_switch, stops, report.verdict(), report)
    joined.certified = report.certified
    joined.stats = {"braking": {"t_switch": t_switch, "t_stop": max(s.t_stop for s in stops)}}
    return BrakingResult(joined, t_switch, stops, "", report)


def _tail(plan: Plan, pieces: list[tuple[str, np.ndarray, float]], length: float) -> Plan:
    """The plan from ``t_switch`` (its ``t = 0``): each drone's braking piece, then a hold at
    its stop point up to ``length`` (none when it stops just then)."""
    trajs = []
    for did, cp, dur in pieces:
        segs = [BezierSegment(0.0, dur, cp)]
        if length - dur > 1e-6:
            segs.append(BezierSegment(dur, length - dur, np.repeat(cp[-1:], len(cp), axis=0)))
        trajs.append(Trajectory(did, segs))
    return Plan(plan.mission, plan.frame, plan.dims, trajs, {}, None)


def _stop_world(
    mission: Mission, joined: Plan, t_check: float, stops: list[Stop], known_at: float | None
) -> Mission:
    """The mission from ``t_check`` on as known at ``known_at`` (:func:`~.replan.world_at`):
    every drone starting from its joined plan's state then, its goal its stop, at rest."""
    data = mission_to_dict(world_at(mission, t_check, known_at=known_at))
    data["name"] = f"{mission.name}-braking-{t_check:g}"
    data["planner"]["duration"] = float(joined.t_end - t_check)
    where = {s.drone: s.position for s in stops}
    zero = [0.0] * int(mission.dims)
    for d in data["drones"]:
        p, v, a = state_at(joined.trajectory(d["id"]), t_check)
        d["start"] = {"position": floats(p), "velocity": floats(v), "acceleration": floats(a)}
        d["goal"] = {"position": floats(where[d["id"]]), "velocity": zero, "acceleration": zero}
    return parse_mission(data, f"<{data['name']}>")


def _pt(x: np.ndarray) -> str:
    return "(" + ", ".join(f"{v:.3g}" for v in np.asarray(x, float).ravel()) + ")"
