"""Receding horizon (``planner.horizon``): plan ``length`` s ahead, ending at rest in the free
space, and plan again every ``period`` s (the paper, Section 5: the optimization problem solved
in a receding horizon manner, each new piece joined C2 to the old one).

**Safe terminal set.** Each horizon plan ends every drone *at rest* (velocity and acceleration
zero, eq. 10 and 21 at ``tau = 1``) at a terminal point chosen so that resting there forever is
safe: inside the geofence, clear of every static obstacle, clear of every moving obstacle's path
from the end of the horizon on (its centre ``c + v t`` for ``t >= length``, as far as the
obstacles are known at the switch), and ``R + 2e`` (plus a margin) from every other drone's
terminal point. The plan itself is made by :func:`~.fleet.plan_mission` on a sub-mission whose
goals are these points and whose duration is ``length``, so the exact checker certifies it over
the whole horizon. If no later plan is found the drones simply stop there: the trajectory
flown is never uncertified.

**Terminal points, the cost toward the goal.** A drone at ``p`` heading for ``g`` along the unit
``u = (g - p) / |g - p|`` can cover, rest to rest in time ``H`` with the per-axis limits
(``v_u = min_k v_max,k / |u_k|``, ``a_u`` alike), at most the trapezoid distance
``D(H) = v_u (H - v_u / a_u)`` (``a_u H^2 / 4`` when ``H < 2 v_u / a_u``). A Bézier curve of
fixed degree (eq. 18) is smoother than bang-bang, so a fraction of it is used (``REACH``,
smaller fractions tried when the plan is not found). Candidates lie on the line from ``p`` to
``g`` and beside it (steps of 1.1 (R + 2e) to either side, horizontally), within that reach of
``p``; the free one nearest ``g`` is taken, drones nearest their goals first (a drone left no
free candidate chooses first on the next try). A replan knows where each drone's plan flown
ends at rest (its last terminal point, free then and reachable by that plan): it is one more
candidate for its own drone, and no drone that chooses earlier may take a point within
``R + 2e`` of it. Every drone whose point is within its reach can then at worst keep it, so
the choice does not box one in by the order it is made in (slow vehicles, near each other,
reach little). When every drone
can reach its goal, the goals are the terminal points and the plan is the last one (a shorter
duration, :func:`reach_time` of the distances over the fraction, is tried first).

**The loop** (:func:`plan_receding`): a horizon from the start, then one from the joined plan's
state every ``period`` s (C2 joins by de Casteljau splits, eq. 12, :func:`~.replan.join`); a
replan not found keeps the plan flown, which stops the drones (held at rest past its end), and
the next period tries again; it stops when a horizon ends at the goals (the joined plan is then
checked against the whole mission), or gives up after ``max_steps`` replans or ``patience``
replans in a row that bring the drones no nearer their goals.

**Subdivision near the present.** Each plan covers ``[t, t + H]`` only: the adaptive
strategy's de Casteljau refinements (eq. 11-12) are spent on the horizon, none on the remote
future, as the paper suggests (Section 4.1).

Limits: the terminal choice is greedy and local (a drone boxed in by a concave obstacle can
stop for good: the receding loop then reports the goals not reached); a moving obstacle whose
known path crosses every candidate leaves no terminal point. Pure: no I/O, no asyncio.
"""

from __future__ import annotations

import math
import time
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..budget import budgeted
from ..budget import tracking_tolerance as _tolerance
from ..checker import CheckReport, check_plan
from ..mission import Mission, MissionError, Obstacle, mission_to_dict, parse_mission
from ..plan import BezierSegment, Plan, Trajectory
from .fleet import PlanResult, plan_mission
from .numbers import floats, stat
from .replan import ReplanResult, State, join, state_at, world_at

__all__ = [
    "HorizonResult",
    "HorizonStep",
    "RecedingResult",
    "REACH",
    "ends_at_goals",
    "first_horizon",
    "horizon_mission",
    "horizon_replan",
    "plan_horizon",
    "plan_receding",
    "reach_distance",
    "reach_time",
    "replan_horizon",
    "rest_point_free",
    "terminal_points",
]

#: fractions of the trapezoid reach D(H) tried in turn for the terminal points
REACH = (0.6, 0.35, 0.15)
#: relative margin: rest points (1 + MARGIN)(R + 2e) apart, (1 + MARGIN)(radius + e) clear
MARGIN = 0.05
LATERAL = 3  # candidates up to this many steps of 1.1 (R + 2e) to either side of the line
ALONG = 12  # candidates per side line, from the drone to its reach
AT_GOAL = 1e-6  # m: a terminal point this close to the goal is the goal
SHORTER = 0.9  # a last horizon shorter than this fraction of the length is tried first
MIN_FINAL = 0.5  # s: the shortest last horizon tried
PROGRESS = 0.01  # m: a replan that brings the fleet's terminal points no nearer is idle


def _along(direction: np.ndarray, v_max: np.ndarray, a_max: np.ndarray) -> tuple[float, float]:
    """The speed and acceleration limits along the unit ``direction`` with per-axis limits:
    ``min_k v_max,k / |u_k|`` and the same for ``a_max`` (0, 0 for no direction)."""
    u = np.abs(np.asarray(direction, float))
    on = u > 1e-12
    if not on.any():
        return 0.0, 0.0
    v = float(np.min(np.asarray(v_max, float)[on] / u[on]))
    return v, float(np.min(np.asarray(a_max, float)[on] / u[on]))


def reach_distance(direction: np.ndarray, v_max: np.ndarray, a_max: np.ndarray, h: float) -> float:
    """The farthest rest-to-rest distance along the unit ``direction`` in time ``h`` with the
    per-axis limits: the trapezoid ``v (h - v / a)``, or ``a h^2 / 4`` (module docstring)."""
    v, a = _along(direction, v_max, a_max)
    if v == 0.0:
        return 0.0
    return v * (h - v / a) if h >= 2.0 * v / a else a * h * h / 4.0


def _obstacle_clear(q: np.ndarray, ob: Obstacle, t_from: float, need: float) -> bool:
    """Whether ``q`` is ``need`` m from the centre of ``ob`` for every ``t >= t_from`` (the ray
    ``c + v t``; one point for a static obstacle), horizontally for a cylinder."""
    c0 = np.asarray(ob.center_at(t_from), float)
    v = np.asarray(ob.velocity, float)
    x = np.asarray(q, float)[: len(c0)]
    vv = float(v @ v)
    s = max(0.0, float((x - c0) @ v) / vv) if vv > 0 else 0.0  # nearest point of the ray
    return float(np.linalg.norm(x - (c0 + s * v))) >= need


def rest_point_free(q: np.ndarray, world: Mission, t_rest: float, placed: list[np.ndarray]) -> bool:
    """Whether resting at ``q`` from ``t_rest`` on is safe in ``world`` (a budgeted mission:
    R + 2e, radii + e, the fence shrunk by e), with margin ``MARGIN``: inside the geofence,
    clear of every obstacle from then on, and apart from the rest points ``placed``."""
    r = float(world.limits.safety_distance) * (1.0 + MARGIN)
    fence = world.geofence
    if fence is not None and not fence.contains(q, MARGIN * r):
        return False
    for ob in world.obstacles:
        if not _obstacle_clear(q, ob, t_rest, float(ob.radius) * (1.0 + MARGIN)):
            return False
    return all(float(np.linalg.norm(q - o)) >= r for o in placed)


def _side(u: np.ndarray) -> np.ndarray:
    """A horizontal unit vector perpendicular to ``u`` (x north when ``u`` is vertical)."""
    w = np.zeros_like(u)
    w[0], w[1] = -u[1], u[0]
    n = float(np.linalg.norm(w))
    if n < 1e-9:
        w[:] = 0.0
        w[0] = 1.0
        return w
    return w / n


def _candidates(p: np.ndarray, g: np.ndarray, reach: float, step: float) -> list[np.ndarray]:
    """Points on and beside the line from ``p`` to ``g`` within ``reach`` of ``p`` (``g``
    itself when it is within reach), nearest ``g`` first (module docstring)."""
    dist = float(np.linalg.norm(g - p))
    if dist <= AT_GOAL:
        return [g.copy()]
    u, w = (g - p) / dist, _side((g - p) / dist)
    pts = [
        p + s * u + k * step * w
        for s in np.linspace(0.0, min(reach, dist), ALONG + 1)
        for k in range(-LATERAL, LATERAL + 1)
    ]
    pts = [q for q in pts if float(np.linalg.norm(q - p)) <= reach * (1 + 1e-9)]
    if dist <= reach:
        pts.append(g.copy())
    return sorted(pts, key=lambda q: float(np.linalg.norm(q - g)))


def terminal_points(
    world: Mission,
    states: Mapping[str, State],
    length: float,
    fraction: float,
    kept: Mapping[str, np.ndarray] | None = None,
) -> dict[str, np.ndarray] | str:
    """Each drone's terminal rest point (module docstring) for a horizon of ``length`` s in
    ``world`` (budgeted, times from the switch), ``fraction`` of the reach; or why there is
    none. ``kept``: where each drone's plan flown ends at rest, a candidate for it that the
    drones choosing before it leave free. Drones nearest their goals choose first; a drone the
    earlier choices leave no free candidate chooses first on the next try."""
    far = {
        d.id: float(np.linalg.norm(np.asarray(d.goal.position) - states[d.id][0]))
        for d in world.drones
    }
    order = sorted(world.drones, key=lambda d: far[d.id])
    why = ""
    for _ in range(len(order)):
        placed, stuck, reach = _place(world, states, length, fraction, order, far, kept or {})
        if stuck is None:
            return placed
        why = f"drone {stuck.id}: no free rest point within {reach:.3g} m of "
        why += _pt(states[stuck.id][0])
        if order[0] is stuck:
            break
        order = [stuck, *(d for d in order if d is not stuck)]
    return why


def _place(
    world: Mission,
    states: Mapping[str, State],
    length: float,
    fraction: float,
    order: list[Any],
    far: Mapping[str, float],
    kept: Mapping[str, np.ndarray],
) -> tuple[dict[str, np.ndarray], Any, float]:
    """The drones' terminal points chosen in ``order``, each the free candidate nearest its
    goal, clear of the ``kept`` points of the drones after it; the first drone left none
    (None: every one has its point) and its reach."""
    v_max, a_max = np.asarray(world.limits.v_max), np.asarray(world.limits.a_max)
    step = float(world.limits.safety_distance) * (1.0 + 2.0 * MARGIN)
    r = float(world.limits.safety_distance) * (1.0 + MARGIN)  # as rest_point_free keeps
    placed: dict[str, np.ndarray] = {}
    for i, d in enumerate(order):
        p, g = np.asarray(states[d.id][0], float), np.asarray(d.goal.position, float)
        u = (g - p) / far[d.id] if far[d.id] > 0 else np.zeros_like(p)
        reach = fraction * reach_distance(u, v_max, a_max, length)
        own = np.asarray(kept[d.id], float) if d.id in kept else None
        cands = _candidates(p, g, reach, step)
        if own is not None and float(np.linalg.norm(own - p)) <= reach * (1 + 1e-9):
            cands = sorted([*cands, own], key=lambda q: float(np.linalg.norm(q - g)))
        guard = [np.asarray(kept[o.id], float) for o in order[i + 1 :] if o.id in kept]
        free = (
            q
            for q in cands
            if rest_point_free(q, world, length, list(placed.values()))
            and (q is own or all(float(np.linalg.norm(q - k)) >= r for k in guard))
        )
        q = next(free, None)
        if q is None:
            return placed, d, reach
        placed[d.id] = q
    return placed, None, 0.0


def horizon_mission(
    world: Mission, states: Mapping[str, State], ends: Mapping[str, np.ndarray], length: float
) -> Mission:
    """The sub-mission of one horizon: ``world`` (times from the switch) with every drone
    starting from its state, ending at rest at its terminal point (at its mission goal state
    when every terminal point is the goal), over ``length`` s."""
    data = mission_to_dict(world)
    data["name"] = f"{world.name}-horizon"
    data["planner"]["duration"] = float(length)
    data["planner"].pop("horizon", None)
    final = _all_at_goal(world, ends)
    zero = [0.0] * int(world.dims)
    for d in data["drones"]:
        p, v, a = states[d["id"]]
        d["start"] = {"position": floats(p), "velocity": floats(v), "acceleration": floats(a)}
        if not final:
            d["goal"] = {"position": floats(ends[d["id"]]), "velocity": zero, "acceleration": zero}
    return parse_mission(data, f"<{data['name']}>")


@dataclass
class HorizonResult:
    """One horizon: ``result`` of the planner on ``mission`` (the sub-mission, times from the
    switch), ``final`` if it ends at the goals, ``fraction`` of the reach used, ``reason`` why
    there is no certified plan."""

    result: PlanResult | None
    mission: Mission | None
    final: bool = False
    fraction: float = 0.0
    reason: str = ""

    @property
    def plan(self) -> Plan | None:
        r = self.result
        return r.plan if r is not None and r.certified else None


def plan_horizon(
    world: Mission,
    states: Mapping[str, State],
    length: float,
    *,
    constraints: str | None = None,
    solver: str = "auto",
    tracking_tolerance: float | None = None,
    kept: Mapping[str, np.ndarray] | None = None,
) -> HorizonResult:
    """Plan ``length`` s ahead from ``states`` in ``world`` (times from the switch), every
    drone ending at rest at its terminal point (module docstring), each fraction of ``REACH``
    in turn until the plan is certified by the exact checker. ``kept``: where each drone rests
    at the end of the plan flown (:func:`terminal_points`; default: the drones at rest in
    ``states`` rest where they are). When the terminal points are the goals, a shorter
    duration that the reach estimate allows is tried first (:func:`reach_time`), then
    ``length``."""
    e = _tolerance(world, tracking_tolerance)
    safe = budgeted(world, e)
    if kept is None:
        kept = {d: s[0] for d, s in states.items() if not (np.any(s[1]) or np.any(s[2]))}
    last = HorizonResult(None, None, reason="no fraction of the reach tried")
    for fraction in REACH:
        ends = terminal_points(safe, states, length, fraction, kept)
        if isinstance(ends, str):
            last = HorizonResult(None, None, fraction=fraction, reason=ends)
            continue
        final = _all_at_goal(world, ends)
        need = _final_time(safe, states, fraction) if final else length
        for duration in [need, length] if need < SHORTER * length else [length]:
            try:
                sub = horizon_mission(world, states, ends, duration)
            except MissionError as exc:
                last = HorizonResult(None, None, fraction=fraction, reason=str(exc))
                continue
            res = plan_mission(sub, constraints, solver, e)
            last = HorizonResult(res, sub, final, fraction, res.reason)
            if res.certified:
                return last
    return last


def reach_time(direction: np.ndarray, v_max: np.ndarray, a_max: np.ndarray, dist: float) -> float:
    """The shortest ``h`` with ``reach_distance(direction, v_max, a_max, h) >= dist``: the
    trapezoid ``dist / v + v / a``, or ``2 sqrt(dist / a)`` when ``dist < v^2 / a``."""
    v, a = _along(direction, v_max, a_max)
    if v == 0.0 or dist <= 0.0:
        return 0.0
    return dist / v + v / a if dist >= v * v / a else 2.0 * math.sqrt(dist / a)


def _final_time(world: Mission, states: Mapping[str, State], fraction: float) -> float:
    """The duration of a last horizon (every drone to its goal): the longest of the drones'
    :func:`reach_time` for their distances over ``fraction``, at least ``MIN_FINAL`` s."""
    v_max, a_max = np.asarray(world.limits.v_max), np.asarray(world.limits.a_max)
    need = MIN_FINAL
    for d in world.drones:
        gap = np.asarray(d.goal.position, float) - states[d.id][0]
        dist = float(np.linalg.norm(gap))
        if dist > AT_GOAL:
            need = max(need, reach_time(gap / dist, v_max, a_max, dist / fraction))
    return need


@dataclass
class HorizonStep:
    """One replan of the receding loop: at mission time ``t_switch``, how long it took
    (``solve_time_s``, wall clock), whether it was certified and ended at the goals."""

    t_switch: float
    solve_time_s: float
    certified: bool
    final: bool
    fraction: float
    reason: str = ""
    horizon: HorizonResult | None = field(default=None, repr=False)


@dataclass
class RecedingResult:
    """The receding-horizon plan: ``plan`` (the pieces joined, None unless it reaches the
    goals and passes the exact checker against the mission, ``report``), ``steps`` (one per
    replan), ``reason`` why not; ``joined``: the pieces joined so far (at rest at its end, as
    every horizon plan), also when the goals were not reached."""

    plan: Plan | None
    report: CheckReport | None
    steps: list[HorizonStep]
    reason: str = ""
    joined: Plan | None = field(default=None, repr=False)

    @property
    def reached(self) -> bool:
        return self.plan is not None


def _hold(plan: Plan, t_until: float) -> Plan:
    """``plan`` with every drone held at rest at its last point up to ``t_until`` (the plan
    ends at rest: the terminal set)."""
    trajs = []
    for tr in plan.trajectories:
        last = tr.segments[-1]
        segs = list(tr.segments)
        if t_until - last.t1 > 1e-9:
            cp = np.repeat(last.control_points[-1:], len(last.control_points), axis=0)
            segs.append(BezierSegment(last.t1, t_until - last.t1, cp))
        trajs.append(Trajectory(tr.id, segs))
    return Plan(plan.mission, plan.frame, plan.dims, trajs, dict(plan.stats), plan.certified)


def plan_receding(
    mission: Mission,
    *,
    constraints: str | None = None,
    solver: str = "auto",
    tracking_tolerance: float | None = None,
    max_steps: int = 200,
    patience: int = 12,
) -> RecedingResult:
    """Plan ``mission`` with its ``planner.horizon`` (length H, period P): a horizon from the
    start, then from the joined plan's state every P s (C2 joins, :func:`~.replan.join`), a
    failed replan keeping the plan that ends at rest, until a horizon ends at the goals; the
    joined plan is checked by the exact checker against ``mission``. Gives up after
    ``max_steps`` replans, or ``patience`` replans in a row that bring the fleet no nearer its
    goals (``PROGRESS``). Every obstacle is known from the start, as ``gcs-bezier plan`` takes
    them (:func:`~.replan.world_at`)."""
    cfg = mission.planner.horizon
    if cfg is None:
        raise ValueError(f"mission {mission.name!r} has no planner.horizon")
    e = _tolerance(mission, tracking_tolerance)
    kw: dict[str, Any] = {"constraints": constraints, "solver": solver, "tracking_tolerance": e}
    plan: Plan | None = None
    steps: list[HorizonStep] = []
    t, best, idle = 0.0, math.inf, 0
    while len(steps) < max_steps and idle < patience:
        started = time.perf_counter()
        if plan is None:
            starts = {d.id: _start(mission, d.id) for d in mission.drones}
            h = plan_horizon(world_at(mission, t, keep_unknown=True), starts, cfg.length, **kw)
            joined = h.plan
        else:
            plan = _hold(plan, t)
            joined, h = replan_horizon(mission, plan, t, keep_unknown=True, **kw)
        took = time.perf_counter() - started
        ok = joined is not None
        steps.append(HorizonStep(t, took, ok, h.final and ok, h.fraction, h.reason, h))
        if joined is not None:
            plan = joined
            if h.final:
                return _finish(mission, plan, steps, e, constraints)
        elif plan is None:
            return RecedingResult(None, None, steps, f"no first horizon plan: {h.reason}")
        left = _left(mission, plan)
        best, idle = (left, 0) if left < best - PROGRESS else (best, idle + 1)
        t += cfg.period
    why = f"goals not reached in {len(steps)} replans" + (
        f" (the last {idle} brought the drones no nearer their goals)" if idle >= patience else ""
    )
    return RecedingResult(None, None, steps, why, plan)


def replan_horizon(
    mission: Mission,
    plan: Plan,
    t_switch: float,
    states: Mapping[str, State] | None = None,
    *,
    known_at: float | None = None,
    keep_unknown: bool = False,
    constraints: str | None = None,
    solver: str = "auto",
    tracking_tolerance: float | None = None,
) -> tuple[Plan | None, HorizonResult]:
    """One receding-horizon replan of ``plan`` (mission times) at ``t_switch``, e.g. the plan
    flown: every drone from its state there (the plan's, held at rest past its end, or a
    measured one in ``states``), ``planner.horizon.length`` s ahead in the world known at
    ``known_at`` (:func:`~.replan.world_at`; default ``t_switch``). The joined plan (``plan``
    up to ``t_switch``, then the new piece, C2), None unless the piece is certified, and the
    horizon's result."""
    cfg = mission.planner.horizon
    if cfg is None:
        raise ValueError(f"mission {mission.name!r} has no planner.horizon")
    held = _hold(plan, t_switch)
    given = states or {}
    now = {tr.id: given.get(tr.id) or state_at(tr, t_switch) for tr in held.trajectories}
    world = world_at(mission, t_switch, known_at=known_at, keep_unknown=keep_unknown)
    ends = {tr.id: tr.position(held.t_end) for tr in held.trajectories}
    h = plan_horizon(
        world,
        now,
        cfg.length,
        constraints=constraints,
        solver=solver,
        tracking_tolerance=tracking_tolerance,
        kept=ends,
    )
    return (join(held, h.plan, t_switch) if h.plan is not None else None), h


def horizon_replan(
    mission: Mission,
    plan: Plan,
    t_switch: float,
    states: Mapping[str, State] | None = None,
    *,
    hold: float = 0.0,
    **kwargs: Any,
) -> ReplanResult:
    """:func:`replan_horizon` as :func:`~.replan.replan` answers, for
    :func:`~.replan.replan_first` (the flight's replans with a horizon): the joined plan,
    held at rest ``hold`` s past its end unless it ends at the goals (a flight follows it
    there until the next replan), and the horizon's planner result."""
    joined, h = replan_horizon(mission, plan, t_switch, states, **kwargs)
    if joined is not None and not h.final:
        joined = _hold(joined, joined.t_end + hold)
    piece = h.result or PlanResult(None, None, False, h.reason)
    world = h.mission or world_at(mission, t_switch, known_at=kwargs.get("known_at"))
    return ReplanResult(joined, piece, world, t_switch)


def first_horizon(world: Mission, *, hold: float = 0.0, **kwargs: Any) -> PlanResult:
    """The first piece of a receding-horizon flight (:func:`plan_horizon` from the mission's
    start states, ``world``'s horizon length), as :func:`~.fleet.plan_mission` answers; held at
    rest ``hold`` s past its end unless it ends at the goals."""
    cfg = world.planner.horizon
    if cfg is None:
        raise ValueError(f"mission {world.name!r} has no planner.horizon")
    starts = {d.id: _start(world, d.id) for d in world.drones}
    h = plan_horizon(world, starts, cfg.length, **kwargs)
    res = h.result or PlanResult(None, None, False, h.reason)
    if h.plan is not None and not h.final:
        res = PlanResult(_hold(h.plan, h.plan.t_end + hold), res.report, True, "", [], res.stats)
    return res


def _left(mission: Mission, plan: Plan) -> float:
    """How far the drones are from their goals at the end of ``plan`` (sum, metres)."""
    return sum(
        float(np.linalg.norm(plan.trajectory(d.id).position(plan.t_end) - d.goal.position))
        for d in mission.drones
    )


def _finish(
    mission: Mission, plan: Plan, steps: list[HorizonStep], e: float, constraints: str | None
) -> RecedingResult:
    """The joined plan checked against ``mission`` by the exact checker, with its stats."""
    plan.mission = mission.name
    report = check_plan(plan, mission, tracking_tolerance=e)
    plan.certified = report.certified if report.ok else None
    cfg, times = mission.planner, [s.solve_time_s for s in steps]
    assert cfg.horizon is not None
    plan.stats = {
        "method": cfg.method,
        "constraints": constraints or cfg.constraints,
        "horizon": {
            "length": cfg.horizon.length,
            "period": cfg.horizon.period,
            "replans": len(steps),
            "certified_replans": sum(s.certified for s in steps),
            "max_replan_time_s": round(max(times), 6),
        },
        "solve_time_s": round(sum(times), 6),
        "duration": round(plan.t_end, 6),
        "min_separation": stat(report.min_separation),
        "min_obstacle_clearance": stat(report.min_obstacle_clearance),
        "certified": bool(report.ok),
    }
    if not report.ok:
        why = "the joined plan fails the check: " + report.verdict()
        return RecedingResult(None, report, steps, why, plan)
    return RecedingResult(plan, report, steps, "", plan)


def _start(mission: Mission, drone: str) -> State:
    st = mission.drone(drone).start
    return (
        np.asarray(st.position, float),
        np.asarray(st.velocity, float),
        np.asarray(st.acceleration, float),
    )


def ends_at_goals(mission: Mission, plan: Plan) -> bool:
    """Whether ``plan`` ends every drone of ``mission`` at its goal: its last piece was the
    last (a receding flight plans no more)."""
    return _all_at_goal(
        mission, {d.id: plan.trajectory(d.id).position(plan.t_end) for d in mission.drones}
    )


def _all_at_goal(world: Mission, ends: Mapping[str, np.ndarray]) -> bool:
    return all(
        float(np.linalg.norm(ends[d.id] - np.asarray(d.goal.position))) <= AT_GOAL
        for d in world.drones
    )


def _pt(x: np.ndarray) -> str:
    return "(" + ", ".join(f"{v:.3g}" for v in np.asarray(x, float).ravel()) + ")"
