"""The failsafe region of a lost drone (gcs_bezier/service/lost_region.py) against its
definition: flown on at the last velocity, braked, held (a ball) or landed (a vertical
cylinder), with the margin; and the obstacle that keeps the others R (+ the planner's e) out."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from gcs_bezier.budget import budgeted
from gcs_bezier.mission import parse_mission
from gcs_bezier.service.lost_region import failsafe_region, region_obstacle

finite = st.floats(-20.0, 20.0, allow_nan=False)
vec = st.tuples(finite, finite, finite).map(np.array)


def test_at_rest_the_region_is_the_margin_about_the_last_position() -> None:
    r = failsafe_region(np.array([1.0, 2.0, -5.0]), np.zeros(3), 1.5, 3.0, 0.4, may_land=False)
    assert r.center == (1.0, 2.0, -5.0) and r.radius == pytest.approx(0.4)
    assert not r.cylinder and r.stop == r.start


def test_flown_on_then_braked_along_the_velocity() -> None:
    """2 m/s north for 1.5 s (3 m), then 2^2 / (2 * 4) = 0.5 m of braking: stop 3.5 m on."""
    r = failsafe_region(np.zeros(3), np.array([2.0, 0.0, 0.0]), 1.5, 4.0, 1.0, may_land=False)
    assert r.stop == pytest.approx((3.5, 0.0, 0.0))
    assert r.center == pytest.approx((1.75, 0.0, 0.0))
    assert r.radius == pytest.approx(1.75 + 1.0)
    assert r.contains(np.array([3.5 + 1.0, 0.0, 0.0]))
    assert not r.contains(np.array([3.5 + 1.01, 0.0, 0.0]))
    assert not r.contains(np.array([-1.01, 0.0, 0.0]))


def test_a_drone_that_may_land_is_a_vertical_cylinder_about_its_horizontal_path() -> None:
    r = failsafe_region(
        np.array([0.0, 0.0, -5.0]), np.array([0.0, 1.0, 1.0]), 1.0, 2.0, 0.5, may_land=True
    )
    assert r.cylinder
    stop = np.array(r.stop)
    k = 1.0 + math.sqrt(2.0) / (2.0 * 2.0)  # flown 1 s, then |v| / (2 a) more along v
    assert stop == pytest.approx((0.0, k, -5.0 + k))
    half = 0.5 * float(np.linalg.norm(stop[:2]))
    assert r.radius == pytest.approx(half + 0.5)
    # any altitude below (and above) its horizontal path is in it: a landing drone descends
    assert r.contains(np.array([0.0, stop[1], 0.0]))
    assert r.contains(np.array([0.0, 0.0, -40.0]))
    ob = region_obstacle(r, "lost-d1", 2.0, appear_at=3.0)
    assert ob.type == "cylinder" and len(ob.center) == 2
    assert ob.radius == pytest.approx(r.radius + 2.0) and ob.appear_at == 3.0


@settings(max_examples=200, deadline=None)
@given(
    vec, vec, st.tuples(finite, finite, finite).map(lambda a: np.array(a) / 5.0),
    st.floats(0.0, 5.0), st.floats(0.5, 10.0), st.floats(0.0, 2.0), st.booleans(),
)  # fmt: skip
def test_the_modelled_path_lies_in_the_region(
    p: np.ndarray,
    v: np.ndarray,
    acc: np.ndarray,
    fly: float,
    decel: float,
    margin: float,
    land: bool,
) -> None:
    """Every point of the modelled path (flown on with the setpoint's acceleration, braked
    at ``decel``, held; landing: any point below), moved by up to ``margin``, is in the
    region."""
    r = failsafe_region(p, v, fly, decel, margin, may_land=land, acceleration=acc)
    w = v + acc * fly
    speed = float(np.linalg.norm(w))
    u = w / speed if speed > 0 else np.zeros(3)
    brake = speed / decel
    off = np.array([1.0, -1.0, 0.5]) / np.linalg.norm([1.0, -1.0, 0.5])
    for t in np.linspace(0.0, fly + brake + 1.0, 41):
        if t <= fly:
            q = p + v * t + 0.5 * acc * t * t
        else:
            tb = min(t - fly, brake)
            q = p + v * fly + 0.5 * acc * fly * fly + u * (speed * tb - 0.5 * decel * tb * tb)
        assert r.contains(q), (t, q, r)
        assert r.contains(q + margin * 0.999 * off), (t, q, r)
        if land:
            assert r.contains(q + np.array([0.0, 0.0, 30.0]))


def test_the_setpoint_acceleration_carries_the_drone_on() -> None:
    """ArduPilot advances its last target with the acceleration too: 1 m/s^2 north for 2 s
    from rest ends 2 m on at 2 m/s, then brakes 2^2 / (2 * 2) = 1 m: stop 3 m on; the ball
    is the segment's and |a| T^2 / 8 = 0.5 m more, whatever the acceleration's direction (a
    drone whose acceleration reverses it comes back along its chord)."""
    r = failsafe_region(np.zeros(3), np.zeros(3), 2.0, 2.0, 0.0, False, np.array([1.0, 0, 0]))
    assert r.stop == pytest.approx((3.0, 0.0, 0.0))
    assert r.center == pytest.approx((1.5, 0.0, 0.0)) and r.radius == pytest.approx(1.5 + 0.5)
    # reversed within the flight: out 0.5 m and back to the start, where it stops at once
    r = failsafe_region(np.zeros(3), np.array([1.0, 0, 0]), 2.0, 1.0, 0.0, False,
                        np.array([-1.0, 0, 0]))  # fmt: skip
    assert r.contains(np.array([0.5, 0.0, 0.0])) and r.radius >= 0.5
    # sideways: the parabola bows off its chord by |a| T^2 / 8
    r = failsafe_region(np.zeros(3), np.array([1.0, 0, 0]), 2.0, 100.0, 0.0, False,
                        np.array([0.0, 1.0, 0.0]))  # fmt: skip
    assert r.contains(np.array([1.0, 0.5, 0.0]))  # t = 1 s: 1 m north, 0.5 m east
    assert r.radius > 0.5 * math.hypot(2.0, 2.0)


def test_the_obstacle_keeps_the_others_r_from_the_region_with_their_budget() -> None:
    """Keep-out radius = region radius + R; the planner's budget adds the others' e: a plan
    that far from the centre, flown within e, is at least R from every point of the region."""
    r = failsafe_region(np.zeros(3), np.array([1.0, 0.0, 0.0]), 1.0, 2.0, 0.3, may_land=False)
    ob = region_obstacle(r, "lost-d2", 2.0)
    assert ob.type == "sphere" and ob.radius == pytest.approx(r.radius + 2.0)
    mission = parse_mission(
        {
            "name": "m",
            "planner": {"degree": 5, "duration": 5.0},
            "limits": {"v_max": 3, "a_max": 3, "safety_distance": 2.0, "tracking_tolerance": 0.5},
            "drones": [{"id": "a", "start": {"position": [9, 9, -5]},
                        "goal": {"position": [9, -9, -5]}}],
            "obstacles": [ob.model_dump(mode="json")],
        }
    )  # fmt: skip
    keep_out = budgeted(mission).obstacles[0].radius
    assert keep_out == pytest.approx(r.radius + 2.0 + 0.5)
    # the worst case: a plan point at the keep-out distance, the drone e nearer, the lost
    # drone on the region's edge towards it
    centre = np.array(r.center)
    plan_point = centre + np.array([0.0, keep_out, 0.0])
    drone = plan_point - np.array([0.0, 0.5, 0.0])
    lost = centre + np.array([0.0, r.radius, 0.0])
    assert float(np.linalg.norm(drone - lost)) == pytest.approx(2.0)


@pytest.mark.parametrize(
    ("fly", "decel", "margin"), [(-1.0, 1.0, 0.0), (1.0, 0.0, 0.0), (1.0, 1.0, -0.1)]
)
def test_bad_arguments_are_refused(fly: float, decel: float, margin: float) -> None:
    with pytest.raises(ValueError):
        failsafe_region(np.zeros(3), np.zeros(3), fly, decel, margin, may_land=False)


def test_on_link_loss_policy_in_the_mission_the_config_and_fly(fly_configs: list) -> None:
    """``on_link_loss``: hold by default, replan on request; the config takes the mission's
    unless told otherwise, and ``fly --on-link-loss`` tells it."""
    from pathlib import Path

    import yaml

    from gcs_bezier import cli
    from gcs_bezier.mission import MissionError, mission_to_dict
    from gcs_bezier.service import FlightConfig

    example = Path(__file__).resolve().parents[1] / "examples" / "paper_ex2_five_drones.yaml"
    data = yaml.safe_load(example.read_text())
    assert parse_mission(data).on_link_loss == "hold"
    m = parse_mission({**data, "on_link_loss": "replan"})
    assert m.on_link_loss == "replan" and parse_mission(mission_to_dict(m)) == m
    with pytest.raises(MissionError, match="on_link_loss"):
        parse_mission({**data, "on_link_loss": "land"})
    assert FlightConfig().resolved(m).on_link_loss == "replan"
    assert FlightConfig(on_link_loss="hold").resolved(m).on_link_loss == "hold"
    with pytest.raises(ValueError, match="on_link_loss"):
        FlightConfig(on_link_loss="resume")  # type: ignore[arg-type]
    seen = fly_configs
    assert cli.main(["fly", str(example)]) == 130
    assert cli.main(["fly", str(example), "--on-link-loss", "replan"]) == 130
    assert [c.on_link_loss for c in seen] == [None, "replan"]


@pytest.mark.parametrize(
    ("flavor", "action", "expected"),
    [
        ("px4", None, True),  # unread: taken to come down
        ("px4", 0, True),  # Position mode without RC: a descent
        ("px4", 4, True),  # Land
        ("px4", 5, False),  # Hold: a ball
        ("px4", 3, None),  # RTL: not bounded, the fleet holds
        ("ardupilot", None, True),  # GUIDED stops; its GCS failsafe may land it
    ],
)
def test_which_failsafes_come_down_and_which_are_not_bounded(
    flavor: str, action: int | None, expected: bool | None
) -> None:
    from types import SimpleNamespace

    from gcs_bezier.link import Flavor
    from gcs_bezier.service.link_loss import loss_outcome

    fl = Flavor.PX4 if flavor == "px4" else Flavor.ARDUPILOT
    agent = SimpleNamespace(link=SimpleNamespace(flavor=fl), loss_action=action)
    out = loss_outcome(agent)  # type: ignore[arg-type]
    assert (out if out is None else out[0]) == expected
