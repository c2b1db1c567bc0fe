"""gcs-bezier fly end to end against a faulty sitl_mock: packet loss and latency on every link,
and one drone's link cut mid-flight (a mock outage window).

Fault times are sim seconds (the mock scales them with its speed factor, like everything else on
the vehicle side). The service's command timeouts are wall seconds, so the latency is also run
once at its wall-clock value (50 ms wall = 50 ms x SPEED sim), which is the harder case for the
command / HEARTBEAT handshakes while the sim value is the right one for the vehicles' tracking.
"""

from __future__ import annotations

import asyncio
import math
from typing import Any

import pytest
from flights import (
    ARDUPILOT_SPEED,
    FAST,
    ORIGIN,
    SPEED,
    TRACKING_TOLERANCE,
    ardupilot_fleet,
    ardupilot_mission,
    config,
    example_data,
    run,
    when_following,
)

from gcs_bezier.mission import parse_mission
from gcs_bezier.service import FlightService, Outcome, fly_mission
from sitl_mock import MockFleet, free_port_block, min_separation


@pytest.mark.parametrize("latency", [0.05, 0.05 * SPEED], ids=["50ms-sim", "50ms-wall"])
def test_loss_and_latency_on_every_link_mission_completes(latency: float) -> None:
    """10% loss both ways and 50 ms one-way latency on every link: the fleet still flies the
    climb, the transition and the mission, arrives within 0.5 m (ground truth) and keeps
    separation."""

    async def main() -> None:
        n = 3
        port = free_port_block(n)
        mission = parse_mission(example_data(port, n))
        faults = {"seed": 11, "all": {"loss": 0.1, "latency": latency}}
        async with MockFleet(
            n, speed_factor=SPEED, base_port=port, origin=ORIGIN, faults=faults, **FAST
        ) as fleet:
            rec = fleet.record(rate=50)
            # At 50 ms wall, the latency is 250 ms of sim time each way: setpoints arrive late
            # and the vehicle really lags its plan (measured: up to 1.1 m; the telemetry delay
            # itself is taken out by TIMESYNC). A busy machine adds to that: the default hold
            # threshold (1.5 m) is too close, so allow twice it here.
            limit = 3.0 if latency > 0.05 else None
            result = await fly_mission(
                mission, config(max_tracking_error=limit), say=lambda s: None
            )
            rec.close()
            assert result.outcome is Outcome.OK, result.reason
            final = {row.sysid: row for row in rec.rows}
            for i, d in enumerate(mission.drones):
                row = final[i + 1]
                err = math.dist((row.north, row.east, row.down), d.goal.position)
                assert err < 0.5, (d.id, err)
                assert result.drones[d.id].stage == "done"
            r = mission.limits.safety_distance
            assert min_separation(rec.rows, n) >= r - TRACKING_TOLERANCE
            for v in fleet.vehicles:
                assert v.armed and v.mode == "AUTO.LOITER"
            # the faults really were there
            for i in range(n):
                st = fleet.stats(i)
                assert st.get("dropped_in", 0) > 0 and st.get("dropped_out", 0) > 0
            assert fleet.step_errors == 0

    run(main(), timeout=60.0)


def test_link_cut_mid_flight_others_hold_lost_drone_failsafe() -> None:
    """A finite outage of one drone's link mid-flight, longer than the link-loss timeout: the
    service reports it, the others hold (frozen setpoints, then the autopilot hold mode), the
    run ends aborted and with no exception; the lost drone runs its own failsafe and is
    never forced back into OFFBOARD when its link returns."""

    async def main() -> None:
        n = 3
        port = free_port_block(n)
        mission = parse_mission(example_data(port, n))
        lines: list[str] = []
        async with MockFleet(n, speed_factor=SPEED, base_port=port, origin=ORIGIN, **FAST) as fleet:
            service = FlightService(mission, config(link_loss_timeout=1.0), say=lines.append)
            flight = asyncio.create_task(service.run())
            await when_following(service)
            t_cut = fleet.now()
            fleet.faults(2).outage(t_cut, t_cut + 4.0 * SPEED)  # 4 s wall
            result = await flight
            assert result.outcome is Outcome.ABORTED
            assert "d3: link lost" in result.reason
            assert result.drones["d3"].stage == "link lost"
            assert any("d3: link lost" in line for line in lines)
            assert any("no position" in line or "no HEARTBEAT" in line for line in lines)
            for i in (0, 1):
                v = fleet.vehicles[i]
                assert v.armed and v.mode == "AUTO.LOITER"
                assert result.drones[f"d{i + 1}"].stage == "holding"
            # after the window the lost drone is heard again and took its own failsafe
            # (PX4 without RC: POSCTL, descend, land, disarm; the HEARTBEAT then reads
            # OFFBOARD disarmed, as recorded): the service does not touch it
            await fleet.wait_for(lambda: fleet.now() > t_cut + 4.5 * SPEED, timeout=10.0 * SPEED)
            lost = fleet.vehicles[2]
            assert (lost.armed and lost.mode == "POSCTL") or (lost.landed and not lost.armed)
            assert fleet.stats(2).get("silent_in", 0) > 0
            assert fleet.step_errors == 0

    run(main(), timeout=60.0)


def test_link_cut_under_loss_and_latency_no_crash() -> None:
    """The same cut with 10% loss and 50 ms latency on every link: still a clean abort."""

    async def main() -> Any:
        n = 2
        port = free_port_block(n)
        mission = parse_mission(example_data(port, n))
        faults = {"seed": 5, "all": {"loss": 0.1, "latency": 0.05}}
        async with MockFleet(
            n, speed_factor=SPEED, base_port=port, origin=ORIGIN, faults=faults, **FAST
        ) as fleet:
            service = FlightService(mission, config(link_loss_timeout=1.0), say=lambda s: None)
            flight = asyncio.create_task(service.run())
            await when_following(service, flight)
            fleet.faults(0).outage(fleet.now(), fleet.now() + 60.0 * SPEED)
            result = await flight
            assert result.outcome is Outcome.ABORTED
            assert result.drones["d1"].stage == "link lost"
            assert result.drones["d2"].stage == "holding"
            assert fleet.vehicles[1].armed and fleet.vehicles[1].mode == "AUTO.LOITER"

    run(main(), timeout=60.0)


# ------------------------------------------------------------------------------ ArduPilot
# (here rather than in test_fly.py, which another change is editing)


@pytest.mark.parametrize("on_arrival", ["hold", "land"])
def test_ardupilot_guided_takeoff_then_plan_from_airborne_state(on_arrival: str) -> None:
    """ArduPilot over TCP: GUIDED, arm, NAV_TAKEOFF to the takeoff altitude, the transition
    planned from the measured airborne states, the mission streamed, then LOITER (hold) or
    LAND; arrival within 0.5 m and ground-truth separation checked."""

    async def main() -> None:
        n = 3
        port = free_port_block(n, step=10)
        mission = ardupilot_mission(port, n)
        lines: list[str] = []
        speed = ARDUPILOT_SPEED
        async with ardupilot_fleet(n, port) as fleet:
            rec = fleet.record(rate=50)
            cfg = config(speed_factor=speed, on_arrival=on_arrival)
            result = await fly_mission(mission, cfg, say=lines.append)
            rec.close()
            assert result.outcome is Outcome.OK, result.reason
            text = "\n".join(lines)
            assert "taking off" in text and "airborne" in text
            assert "NAV_TAKEOFF" in text  # the pre-arm plan said what it planned from
            r = mission.limits.safety_distance
            assert min_separation(rec.rows, n) >= r - TRACKING_TOLERANCE
            # every vehicle went up to the takeoff altitude before the plan was streamed
            for i in range(n):
                assert min(row.down for row in rec.rows if row.sysid == i + 1) < -2.0
            assert result.mission_start is not None and result.mission_start > 0
            final = {row.sysid: row for row in rec.rows}
            for i, d in enumerate(mission.drones):
                row = final[i + 1]
                summary = result.drones[d.id]
                assert summary.stage == "done"
                assert summary.arrival_error is not None and summary.arrival_error < 0.5
                if on_arrival == "hold":
                    err = math.dist((row.north, row.east, row.down), d.goal.position)
                    assert err < 0.5, (d.id, err)
                else:
                    err = math.dist((row.north, row.east), d.goal.position[:2])
                    assert err < 0.5, (d.id, err)
                    assert row.down > -0.2
            for v in fleet.vehicles:
                if on_arrival == "hold":
                    assert v.armed and v.mode == "BRAKE"
                else:
                    assert not v.armed
            assert fleet.step_errors == 0

    run(main(), timeout=60.0)


def test_ardupilot_too_close_for_vertical_takeoff_refused() -> None:
    """Two ArduPilot drones standing closer than R: the vertical NAV_TAKEOFF climb would not be
    separated, so preflight refuses and nothing is armed."""

    async def main() -> None:
        n = 2
        port = free_port_block(n, step=10)
        mission = ardupilot_mission(port, n)
        async with ardupilot_fleet(n, port, speed=SPEED, spawn_override="grid:1") as fleet:
            result = await fly_mission(mission, config(), say=lambda s: None)
            assert result.outcome is Outcome.NOT_READY
            assert "vertical NAV_TAKEOFF" in result.reason
            assert all(not v.armed for v in fleet.vehicles)

    run(main(), timeout=30.0)
