"""Replanning in flight for an obstacle that appears (``appear_at``): a sphere put on d1's
planned path, unknown until t = 2 s of the mission. The plan made before does not clear it
(exact checker); in flight the fleet is replanned and switched to the new plan, the ground
truth keeps every drone out of the sphere and R apart, and the fleet arrives."""

from __future__ import annotations

import asyncio
import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from flights import FAST, ORIGIN, config, example_data, run

from gcs_bezier.checker import check_plan
from gcs_bezier.mission import parse_mission
from gcs_bezier.planner.fleet import plan_mission
from gcs_bezier.planner.replan import world_at
from gcs_bezier.service import FlightConfig, FlightService, Outcome, read_log
from sitl_mock import MockFleet, free_port_block, min_separation

RADIUS = 0.6  # m
APPEAR = 1.5  # s of mission time (of 7.4 s)
ON_PATH_AT = 4.6  # s: where d1's first plan passes then, 5.6 m before its goal
#: the flights that replan around the balloon: the switch lead is wall time (to plan) times the
#: speed factor, and at 5x it put the switch at 3.65 s, under a second before d1 meets the
#: balloon: a dodge so sharp that PX4's lag took d1 to 0.57 m of its centre (R 0.6 m, e 1 m)
#: (and at 5x a braking flight strayed 1.06 m, past e)
REPLAN_SPEED = 2.0


def _with_balloon(port: int, n: int, at: float | None) -> tuple[Any, np.ndarray, Any]:
    """The example with a sphere on d1's first plan at ``at`` s (None: on its goal)."""
    data = example_data(port, n)
    first = plan_mission(world_at(parse_mission(data), 0.0))
    assert first.plan is not None
    tr = first.plan.trajectory("d1")
    center = tr.position(tr.t_end if at is None else at)
    balloon = {
        "id": "balloon",
        "type": "sphere",
        "center": [float(x) for x in center],
        "radius": RADIUS,
        "appear_at": APPEAR,
    }
    far = {
        "id": "far",
        "type": "sphere",
        "center": [40.0, 40.0, -5.0],
        "radius": 1.0,
        "appear_at": APPEAR - 1.0,
    }  # out of everyone's way
    data["obstacles"] = [*data.get("obstacles", []), far, balloon]
    return parse_mission(data), center, first.plan


def test_an_obstacle_that_appears_is_replanned_for_in_flight(tmp_path: Path) -> None:
    async def main() -> None:
        n = 3
        port = free_port_block(n)
        mission, center, first = _with_balloon(port, n, ON_PATH_AT)
        assert not check_plan(first, mission).ok  # the first plan runs into it
        lines: list[str] = []
        async with MockFleet(
            n, speed_factor=REPLAN_SPEED, base_port=port, origin=ORIGIN, **FAST
        ) as fleet:
            rec = fleet.record(rate=50)
            cfg = config(REPLAN_SPEED, log_dir=tmp_path)
            service = FlightService(mission, cfg, say=lines.append)
            result = await service.run()
            rec.close()
            assert result.outcome is Outcome.OK, (result.reason, lines[-5:])
            assert any("replanned: balloon" in line for line in lines), lines
            assert any("far appeared" in line and "stays certified" in line for line in lines)
            # the ground truth, the whole flight: out of the sphere, R apart, at the goals
            for row in rec.rows:
                d = math.dist((row.north, row.east, row.down), center)
                assert d >= RADIUS, (row.sysid, row.t, d)
            assert min_separation(rec.rows, n) >= mission.limits.safety_distance
            final = {row.sysid: row for row in rec.rows}
            for i, dr in enumerate(mission.drones):
                row = final[i + 1]
                assert math.dist((row.north, row.east, row.down), dr.goal.position) < 0.5
        logged = [x for x in read_log(tmp_path / "flight.jsonl") if x["kind"] == "replan"]
        assert [x.get("kept", False) for x in logged] == [True, False]  # far kept, balloon not
        assert logged[0]["planner"] in ("process", "thread")  # where the check ran, said too
        replans = logged[1:]
        assert replans[0]["ok"]
        assert replans[0]["planner"] == "process"  # off the stream's interpreter
        assert replans[0]["t_switch"] > APPEAR
        switched = service.plan
        assert switched is not None
        t_switch = service.mission_start + replans[0]["t_switch"]
        for tr in switched.trajectories:  # the flown plan: C2 across the switch
            for f in (tr.position, tr.velocity, tr.acceleration):
                assert np.allclose(f(t_switch - 1e-7), f(t_switch + 1e-7), atol=1e-4)

    run(main(), timeout=60.0)


@pytest.mark.parametrize("flavor", ["px4", "ardupilot"])
def test_no_certified_replan_holds_the_fleet(tmp_path: Path, flavor: str) -> None:
    """The sphere appears over d1's goal: no replan can be certified any more, so the fleet
    brakes on a certified braking plan (logged, said), stops short of the sphere, R apart, and
    then holds there (aborted, not arrived; the reason says so); on both fitted vehicle
    models, each held in its own hold mode."""
    from flights import ardupilot_fleet

    async def main() -> None:
        n = 3
        px4 = flavor == "px4"
        port = free_port_block(n, step=1 if px4 else 10)
        mission, center, _ = _with_balloon(port, n, None)
        if not px4:  # ArduPilot SITL's TCP links (5760 + 10 i style)
            mission = mission.model_copy(
                update={
                    "drones": [
                        d.model_copy(update={"link": f"tcp://127.0.0.1:{port + 10 * i}"})
                        for i, d in enumerate(mission.drones)
                    ]
                }
            )
        lines: list[str] = []
        fleet_cm = (
            MockFleet(n, speed_factor=REPLAN_SPEED, base_port=port, origin=ORIGIN, **FAST)
            if px4
            else ardupilot_fleet(n, port, REPLAN_SPEED)
        )
        hold = "AUTO.LOITER" if px4 else "BRAKE"
        async with fleet_cm as fleet:
            rec = fleet.record(rate=25)
            cfg = config(log_dir=tmp_path, speed_factor=REPLAN_SPEED)
            result = await FlightService(mission, cfg, say=lines.append).run()
            rec.close()
            assert result.outcome is Outcome.ABORTED, result.reason
            assert "balloon appeared" in result.reason and "no certified replan" in result.reason
            assert "braked (certified): every drone at rest" in result.reason, result.reason
            assert any("braking, certified" in line and "stopping by" in line for line in lines)
            assert all(v.armed and v.mode == hold for v in fleet.vehicles), [
                v.mode for v in fleet.vehicles
            ]
            for row in rec.rows:
                assert math.dist((row.north, row.east, row.down), center) >= RADIUS
            assert min_separation(rec.rows, n) >= mission.limits.safety_distance
        logged = [x for x in read_log(tmp_path / "flight.jsonl") if x["kind"] == "braking"]
        assert len(logged) == 1 and logged[0]["ok"], logged
        brake = logged[0]
        assert APPEAR < brake["t_switch"] < brake["t_stop"]
        final = {row.sysid: row for row in rec.rows}  # the ground truth at the end: stopped
        for i, dr in enumerate(mission.drones):
            row, stop = final[i + 1], brake["stops"][dr.id]
            assert math.dist((row.north, row.east, row.down), stop) < 0.5, (dr.id, stop)
            # at rest as the service's hold watch means it (it waits for that before it ends)
            assert math.hypot(row.vn, row.ve, row.vd) <= FlightConfig().max_start_speed, dr.id
        d1 = mission.drones[0]  # short of its goal: it did not arrive
        assert math.dist(brake["stops"][d1.id], d1.goal.position) > RADIUS + 1.0

    run(main(), timeout=60.0)


def test_an_obstacle_from_the_live_feed_is_replanned_for(
    tmp_path: Path, until_mission_time: Any
) -> None:
    """The same sphere sent over the live feed (UDP JSON, ``fly --obstacle-feed``) at t = 1.5 s,
    after a datagram that is not JSON: the junk is refused and said, the sphere is replanned
    for, the ground truth stays out of it, the fleet arrives."""
    import json
    import socket

    async def main() -> None:
        n = 3
        port = free_port_block(n + 1)
        feed = port + n
        mission, center, _ = _with_balloon(port, n, ON_PATH_AT)
        mission = mission.model_copy(update={"obstacles": mission.obstacles[:-2]})  # not scripted
        lines: list[str] = []
        async with MockFleet(
            n, speed_factor=REPLAN_SPEED, base_port=port, origin=ORIGIN, **FAST
        ) as fleet:
            rec = fleet.record(rate=50)
            cfg = config(REPLAN_SPEED, obstacle_feed=f"127.0.0.1:{feed}")
            service = FlightService(mission, cfg, say=lines.append)
            flight = asyncio.create_task(service.run())
            await until_mission_time(service, flight, APPEAR)
            update = {
                "id": "balloon",
                "type": "sphere",
                "center": list(map(float, center)),
                "radius": RADIUS,
            }
            with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
                s.sendto(b"{not json", ("127.0.0.1", feed))
                s.sendto(json.dumps(update).encode(), ("127.0.0.1", feed))
            result = await flight
            rec.close()
            assert result.outcome is Outcome.OK, (result.reason, lines[-5:])
            assert any("obstacle feed: refused: not JSON" in line for line in lines), lines
            assert any("replanned: balloon" in line for line in lines), lines
            for row in rec.rows:
                assert math.dist((row.north, row.east, row.down), center) >= RADIUS
            assert min_separation(rec.rows, n) >= mission.limits.safety_distance

    run(main(), timeout=60.0)


def test_feed_updates_are_moved_to_mission_time_zero_and_checked() -> None:
    from gcs_bezier.service.obstacle_feed import MAX_DATAGRAM, parse_update

    ok, errors = parse_update(
        b'{"id": "w", "type": "sphere", "center": [1, 2, -5], "radius": 1,'
        b' "velocity": [0, -1, 0], "t": 4.0}',
        now=5.0,
    )
    assert not errors and len(ok) == 1
    assert ok[0].center == (1.0, 6.0, -5.0) and ok[0].appear_at == 5.0  # center + v t = [1, 2]
    for bad, why in [
        (b"{", "not JSON"),
        (b'{"id": "x", "type": "sphere", "center": [0, 0, 0]}', "radius"),
        (b'{"id": "x", "type": "sphere", "center": [0, 0, 0], "radius": 1, "t": "now"}', "t "),
        (b"[1]", "JSON object"),
        (b" " * (MAX_DATAGRAM + 1), "at most"),
    ]:
        ok, errors = parse_update(bad, now=1.0)
        assert not ok and errors and why in errors[0], (bad[:40], errors)


def test_a_drift_is_carried_to_the_switch_within_the_limits() -> None:
    """drift_state: the plan's state at the switch moved by the deviation measured earlier
    (position and velocity), the velocity clipped to v_max and the acceleration to a_max."""
    from gcs_bezier.plan import BezierSegment, Trajectory
    from gcs_bezier.service.replanning import Drift, drift_state

    rng = np.random.default_rng(2)
    tr = Trajectory("d1", [BezierSegment(0.0, 4.0, rng.normal(size=(8, 3)))])
    measured = Drift(1.0, tr.position(1.0) + [0.5, -0.2, 0.0], tr.velocity(1.0) + [0.3, 0.0, 9.0])
    v_max, a_max = np.array([3.0, 3.0, 1.0]), np.array([2.0, 2.0, 2.0])
    p, v, a = drift_state(tr, measured, 2.5, v_max, a_max)
    assert np.allclose(p, tr.position(2.5) + [0.5, -0.2, 0.0])
    want_v = np.clip(tr.velocity(2.5) + [0.3, 0.0, 9.0], -v_max, v_max)
    assert np.allclose(v, want_v) and v[2] == 1.0  # the 9 m/s push clipped to v_max z
    assert np.allclose(a, np.clip(tr.acceleration(2.5), -a_max, a_max))
