"""Replanning from a switch instant (gcs_bezier.planner.replan), on the paper's example 1:
obstacles that appear at 5.6 s and 6.8 s while the drones fly. The joined trajectory is C2 at
each switch, unchanged before it, and the part after it is certified by the exact checker
against the world known then, where the plan made before the obstacles appeared is not. The
braking fallback (gcs_bezier.planner.braking): from a switch instant every drone brakes on one
Bézier piece, C2 with its plan, within v_max/a_max, at rest where it stops, holding there; the
joined plan is certified by the exact checker, and refused when a drone would stop in an
obstacle."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml

from gcs_bezier import bezier
from gcs_bezier.checker import check_plan
from gcs_bezier.mission import Mission, State, mission_to_dict, parse_mission
from gcs_bezier.plan import BezierSegment, Plan
from gcs_bezier.planner.braking import (
    MIN_BRAKE,
    BrakingResult,
    braking_duration,
    braking_piece,
    braking_plan,
)
from gcs_bezier.planner.fleet import plan_mission
from gcs_bezier.planner.replan import (
    from_switch,
    replan,
    replan_first,
    since,
    still_certified,
    until,
    world_at,
)

EXAMPLE = Path(__file__).resolve().parent.parent / "examples" / "paper_ex1_two_drones.yaml"
T_SWITCH = 3.0  # s: mid-flight, both drones moving and accelerating


@pytest.fixture(scope="module")
def mission() -> Mission:
    return parse_mission(yaml.safe_load(EXAMPLE.read_text()))


@pytest.fixture(scope="module")
def first(mission: Mission) -> Plan:
    """The plan made at t = 0, with only the obstacles known then."""
    r = plan_mission(world_at(mission, 0.0))
    assert r.certified and r.plan is not None
    return r.plan


def test_world_at_moves_moving_obstacles_and_keeps_only_the_known(mission: Mission) -> None:
    w0 = world_at(mission, 0.0)
    assert [o.id for o in w0.obstacles] == ["pillar", "disc"]
    w = world_at(mission, 6.8)
    walker1 = next(o for o in w.obstacles if o.id == "walker1")
    src = next(o for o in mission.obstacles if o.id == "walker1")
    want = np.asarray(src.center) + 6.8 * np.asarray(src.velocity)
    assert np.allclose(walker1.center, want) and walker1.appear_at == 0.0
    assert len(w.obstacles) == 4


def test_replan_joins_c2_and_leaves_the_past_alone(mission: Mission, first: Plan) -> None:
    t_s = 5.6
    r = replan(mission, first, t_s)
    assert r.plan is not None and r.piece.certified, r.piece.reason
    ts = np.linspace(0.0, t_s, 57)
    for old, new in zip(first.trajectories, r.plan.trajectories, strict=True):
        assert np.allclose(old.position(ts), new.position(ts), atol=1e-12)
        seg = next(s for s in new.segments if abs(s.t0 - t_s) < 1e-12)  # the new piece
        for order, f in ((0, old.position), (1, old.velocity), (2, old.acceleration)):
            cp = seg.derivative_points(order) if order else seg.control_points
            assert np.allclose(bezier.evaluate(cp, 0.0), f(t_s), atol=1e-9), (old.id, order)
    assert r.plan.t_end == pytest.approx(first.t_end)  # the same arrival time


def test_the_replan_is_certified_where_the_old_plan_is_not(mission: Mission, first: Plan) -> None:
    t_s = 5.6
    world = world_at(mission, t_s)
    stale = since(first, t_s)
    stale_world = world.model_copy(
        update={
            "drones": [
                d.model_copy(update={"start": _state(first, d.id, t_s)}) for d in world.drones
            ]
        }
    )
    stale_report = check_plan(stale, stale_world)
    bad = [(p.kind, p.b) for p in stale_report.pairs if not p.ok]
    assert not stale_report.ok and ("obstacle", "walker1") in bad, bad  # in its way
    r = replan(mission, first, t_s)
    assert r.piece.plan is not None
    report = check_plan(r.piece.plan, r.world)  # the exact checker, called again here
    assert report.ok, report.problems
    again = replan(mission, r.plan, 6.8)  # walker2 appears: a second switch
    assert again.plan is not None and check_plan(again.piece.plan, again.world).ok
    for tr, d in zip(again.plan.trajectories, mission.drones, strict=True):
        assert np.allclose(tr.position(tr.t_end), d.goal.position, atol=1e-6)


def test_a_warm_start_from_the_plan_flown_finds_replans_the_straight_lines_miss(
    mission: Mission,
) -> None:
    """Example 1's second replan (walker2 known at 6.8 s) over a range of switch instants: the
    SCP started from the plan flown is certified at more of them than started from the
    straight lines, and every plan it gives passes the exact checker."""
    e = 0.3  # as flown (tests/test_fly_examples.py)
    at_start = plan_mission(world_at(mission, 0.0), tracking_tolerance=e).plan
    assert at_start is not None
    flown = replan(mission, at_start, 5.8, tracking_tolerance=e, known_at=5.6).plan
    assert flown is not None
    warm = cold = 0
    for t_s in np.arange(6.85, 7.75, 0.05):
        world = from_switch(mission, flown, float(t_s), known_at=6.8)
        w = plan_mission(world, tracking_tolerance=e, initial=since(flown, float(t_s)))
        c = plan_mission(world, tracking_tolerance=e)
        for r in (w, c):
            if r.certified:
                assert check_plan(r.plan, world, tracking_tolerance=e).ok
        warm += w.certified
        cold += c.certified
    assert warm > cold, (warm, cold)  # measured: 16 and 11 of 19


def test_a_drone_off_its_plan_replans_from_its_measured_state(
    mission: Mission, first: Plan
) -> None:
    t_s = 5.6
    tr = first.trajectory("d1")
    p = tr.position(t_s) + np.array([0.3, -0.2])
    v = tr.velocity(t_s) * 0.8
    a = np.zeros(2)
    r = replan(mission, first, t_s, {"d1": (p, v, a)})
    assert r.plan is not None, r.piece.reason
    seg = next(s for s in r.plan.trajectory("d1").segments if abs(s.t0 - t_s) < 1e-12)
    assert np.allclose(bezier.evaluate(seg.control_points, 0.0), p, atol=1e-9)
    assert np.allclose(bezier.evaluate(seg.derivative_points(1), 0.0), v, atol=1e-9)
    assert until(r.plan, t_s).t_end == pytest.approx(t_s)


def test_a_switch_instant_whose_plan_would_be_late_is_skipped(
    mission: Mission, first: Plan
) -> None:
    """replan_first with ``ready_by``: an instant already past its deadline is not planned
    (the next one is), a plan found after it is dropped for the next instant; the last one is
    always tried."""
    import time

    now = time.monotonic()
    switches = [5.6, 5.8]
    skipped = replan_first(mission, first, switches, ready_by=[now - 1.0, now + 60.0])
    assert skipped.t_switch == 5.8 and skipped.plan is not None
    last = replan_first(mission, first, switches, ready_by=[now - 1.0, now - 1.0])
    assert last.t_switch == 5.8  # tried although late: the service then sees it is late
    kept = replan_first(mission, first, switches, ready_by=[now + 60.0, now + 60.0])
    assert kept.t_switch == 5.6 and kept.plan is not None
    soon = time.monotonic() + 1e-4  # over before a replan can finish: its plan comes too late
    dropped = replan_first(mission, first, switches, ready_by=[soon, time.monotonic() + 60.0])
    assert dropped.t_switch == 5.8 and dropped.plan is not None


def test_no_replan_without_time_left(mission: Mission, first: Plan) -> None:
    with pytest.raises(ValueError, match="needs at least"):
        replan(mission, first, first.t_end - 0.1)


def _state(plan: Plan, drone: str, t: float) -> State:
    tr = plan.trajectory(drone)
    return State(
        position=tuple(tr.position(t)),
        velocity=tuple(tr.velocity(t)),
        acceleration=tuple(tr.acceleration(t)),
    )


def test_a_plan_out_of_the_way_of_what_appears_stays_certified(
    mission: Mission, first: Plan
) -> None:
    # known at 0: nothing new, the plan passes; known at 5.6: walker1 is in d2's way
    assert still_certified(mission, first, 5.6, known_at=0.0)
    assert not still_certified(mission, first, 5.6)
    # a sphere that appears at 5 s far from both paths: known, and out of the way
    data = mission_to_dict(mission)
    data["obstacles"] = [o for o in data["obstacles"] if not o["id"].startswith("walker")]
    data["obstacles"].append(
        {"id": "far", "type": "sphere", "center": [10.0, 30.0], "radius": 1.0, "appear_at": 5.0}
    )
    far = parse_mission(data)
    assert [o.id for o in world_at(far, 5.6).obstacles] == ["pillar", "disc", "far"]
    assert still_certified(far, first, 5.6)


# -- braking ------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def braked(mission: Mission, first: Plan) -> BrakingResult:
    b = braking_plan(first, mission, T_SWITCH, tracking_tolerance=0.1, t_end=first.t_end)
    assert b.plan is not None, b.reason
    return b


def _piece(plan: Plan, drone: str, t: float) -> BezierSegment:  # the segment starting at t
    return next(s for s in plan.trajectory(drone).segments if abs(s.t0 - t) < 1e-12)


def test_braking_joins_the_plan_c2_and_leaves_the_past_alone(
    first: Plan, braked: BrakingResult
) -> None:
    plan = braked.plan
    assert plan is not None
    ts = np.linspace(0.0, T_SWITCH, 31)
    for old in first.trajectories:
        assert np.allclose(old.position(ts), plan.trajectory(old.id).position(ts), atol=1e-12)
        assert np.linalg.norm(old.velocity(T_SWITCH)) > 0.5  # really moving: braking to do
        seg = _piece(plan, old.id, T_SWITCH)
        for order, f in ((0, old.position), (1, old.velocity), (2, old.acceleration)):
            cp = seg.derivative_points(order) if order else seg.control_points
            assert np.allclose(bezier.evaluate(cp, 0.0), f(T_SWITCH), atol=1e-9), (old.id, order)


def test_braking_ends_at_rest_and_holds(first: Plan, braked: BrakingResult) -> None:
    plan = braked.plan
    assert plan is not None and plan.t_end == pytest.approx(first.t_end)
    for stop in braked.stops:
        tr = plan.trajectory(stop.drone)
        assert T_SWITCH + MIN_BRAKE <= stop.t_stop < first.t_end
        ts = np.linspace(stop.t_stop, tr.t_end, 50)
        assert np.allclose(tr.position(ts), stop.position, atol=1e-9)
        assert np.allclose(tr.velocity(ts), 0.0, atol=1e-9)
        assert np.allclose(tr.acceleration(ts), 0.0, atol=1e-9)
        seg = _piece(plan, stop.drone, T_SWITCH)
        assert seg.t1 == pytest.approx(stop.t_stop)
        assert np.allclose(seg.derivative_points(1)[-1], 0.0, atol=1e-9)
        assert np.allclose(seg.derivative_points(2)[-1], 0.0, atol=1e-9)
    assert braked.t_stop == max(s.t_stop for s in braked.stops)


def test_braking_stays_within_the_limits_sampled_densely(
    mission: Mission, braked: BrakingResult
) -> None:
    plan = braked.plan
    assert plan is not None
    ts = np.linspace(T_SWITCH, plan.t_end, 20001)
    v_max, a_max = np.asarray(mission.limits.v_max), np.asarray(mission.limits.a_max)
    worst_a = 0.0
    for tr in plan.trajectories:
        assert np.all(np.abs(tr.velocity(ts)) <= v_max * (1 + 1e-9)), tr.id
        acc = np.abs(tr.acceleration(ts))
        assert np.all(acc <= a_max * (1 + 1e-9)), tr.id
        worst_a = max(worst_a, float((acc / a_max).max()))
    assert worst_a > 0.5  # the shortest duration uses the acceleration it is allowed


def test_braking_is_the_shortest_within_the_hull_bounds() -> None:
    rng = np.random.default_rng(7)
    v_max, a_max = np.array([3.0, 2.0, 1.0]), np.array([3.0, 3.0, 2.0])
    for _ in range(200):
        v0 = rng.uniform(-1, 1, 3) * v_max * 0.8
        a0 = rng.uniform(-1, 1, 3) * a_max
        for n in (5, 8):
            t = braking_duration(v0, a0, v_max, a_max, n)
            if t is None:
                continue
            state = (np.zeros(3), v0, a0)
            assert _hull_ok(braking_piece(state, t, n), t, v_max, a_max)
            if t > MIN_BRAKE * 1.01:
                assert not _hull_ok(braking_piece(state, 0.99 * t, n), 0.99 * t, v_max, a_max)
    # at nearly v_max and accelerating on: no duration at degree 5
    assert braking_duration(np.array([2.95]), np.array([3.0]), [3.0], [3.0], 5) is None
    assert braking_duration(np.array([0.0]), np.array([0.0]), [3.0], [3.0], 5) == MIN_BRAKE


def _hull_ok(cp: np.ndarray, t: float, v_max: Any, a_max: Any) -> bool:
    """Every velocity and acceleration control point (eq. 21) within the limits."""
    v, a = bezier.derivative(cp, 1, t), bezier.derivative(cp, 2, t)
    v_max, a_max = np.asarray(v_max) * (1 + 1e-9), np.asarray(a_max) * (1 + 1e-9)
    return bool(np.all(np.abs(v) <= v_max) and np.all(np.abs(a) <= a_max))


def test_braking_is_certified_by_the_exact_checker(
    mission: Mission, first: Plan, braked: BrakingResult
) -> None:
    assert braked.report is not None and braked.report.ok
    assert braked.plan is not None and braked.plan.certified is not None
    assert braked.plan.certified.separation == pytest.approx(2.0 + 2 * 0.1)
    # independently: the whole joined plan from t = 0, against the mission known at 0 with
    # every drone's goal its stop, at rest
    data = mission_to_dict(world_at(mission, 0.0))
    where = {s.drone: s.position for s in braked.stops}
    for d in data["drones"]:
        d["goal"] = {"position": [float(x) for x in where[d["id"]]]}
    report = check_plan(braked.plan, parse_mission(data), tracking_tolerance=0.1)
    assert report.ok, report.table()
    assert not check_plan(first, parse_mission(data)).ok  # the old plan does not stop there


def test_braking_into_an_obstacle_is_refused(mission: Mission, first: Plan) -> None:
    free = braking_plan(first, mission, T_SWITCH, tracking_tolerance=0.1)
    assert free.plan is not None
    stop = next(s for s in free.stops if s.drone == "d1")
    data = mission_to_dict(mission)
    rock = {"id": "rock", "type": "sphere", "center": [float(x) for x in stop.position]}
    data["obstacles"].append(rock | {"radius": 0.5, "appear_at": T_SWITCH - 1.0})
    rocky = parse_mission(data)
    b = braking_plan(first, rocky, T_SWITCH, tracking_tolerance=0.1, known_at=T_SWITCH - 0.5)
    assert b.plan is None and b.report is not None and not b.report.ok
    assert "obstacle" in b.reason
    assert any(p.b == "rock" and p.a == "d1" and not p.ok for p in b.report.pairs)
    # known before the rock appeared: it is not in the world yet, and braking is certified
    b = braking_plan(first, rocky, T_SWITCH, tracking_tolerance=0.1, known_at=T_SWITCH - 1.5)
    assert b.plan is not None, b.reason


def test_braking_from_a_measured_state(mission: Mission, first: Plan) -> None:
    p = first.trajectory("d2").position(T_SWITCH) + np.array([0.3, 0.0])
    state = (p, np.array([1.0, -0.5]), np.array([0.5, 0.0]))
    b = braking_plan(first, mission, T_SWITCH, tracking_tolerance=0.1, states={"d2": state})
    assert b.plan is not None, b.reason
    seg = _piece(b.plan, "d2", T_SWITCH)
    for order, want in enumerate(state):
        cp = seg.derivative_points(order) if order else seg.control_points
        assert np.allclose(bezier.evaluate(cp, 0.0), want, atol=1e-9)
    # near v_max, accelerating on: none at the plan's degree 6, a higher degree brakes it
    near = (p, np.array([2.95, 0.0]), np.array([0.2, 0.0]))
    assert braking_duration(near[1], near[2], [3.0, 3.0], [3.0, 3.0], 6) is None
    b = braking_plan(first, mission, T_SWITCH, tracking_tolerance=0.1, states={"d2": near})
    assert b.plan is not None, b.reason
    seg = _piece(b.plan, "d2", T_SWITCH)
    assert seg.degree > 6 and _hull_ok(seg.control_points, seg.duration, [3.0, 3.0], [3.0, 3.0])
    fast = (p, np.array([2.99, 0.0]), np.array([3.0, 0.0]))  # at v_max, accelerating hard
    b = braking_plan(first, mission, T_SWITCH, tracking_tolerance=0.1, states={"d2": fast})
    assert b.plan is None and "no braking duration" in b.reason and not b.stops


def test_a_replan_is_planned_to_the_replan_tolerance(mission: Mission, first: Plan) -> None:
    """The piece after the switch stops at ``planner.replan_tolerance``: a looser one stops in
    no more SCP iterations, and both are certified by the exact checker."""
    assert from_switch(mission, first, 5.6).planner.tolerance == mission.planner.replan_tolerance
    iterations = []
    for tol in (1e-4, 5e-2):
        data = mission_to_dict(mission)
        data["planner"]["replan_tolerance"] = tol
        world = from_switch(parse_mission(data), first, 5.6)
        assert world.planner.tolerance == tol
        r = plan_mission(world, initial=since(first, 5.6))
        assert r.certified and check_plan(r.plan, world).ok
        iterations.append(r.stats["iterations"])
    assert iterations[1] < iterations[0], iterations
