"""Replanning from a switch instant (gcs_bezier.planner.replan), on the paper's example 1:
obstacles that appear at 5.6 s and 6.8 s while the drones fly. The joined trajectory is C2 at
each switch, unchanged before it, and the part after it is certified by the exact checker
against the world known then, where the plan made before the obstacles appeared is not."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import yaml

from gcs_bezier import bezier
from gcs_bezier.checker import check_plan
from gcs_bezier.mission import Mission, State, mission_to_dict, parse_mission
from gcs_bezier.plan import Plan
from gcs_bezier.planner.fleet import plan_mission
from gcs_bezier.planner.replan import replan, since, still_certified, until, world_at

EXAMPLE = Path(__file__).resolve().parent.parent / "examples" / "paper_ex1_two_drones.yaml"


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
