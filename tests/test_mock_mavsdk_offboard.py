"""MAVSDK-Python's canonical offboard pattern on a two-vehicle mock fleet (loopback only).

For each vehicle: connect, health, arm, ``action.takeoff()``, in air, ``set_position_ned`` ONCE,
``offboard.start()`` at once (the pattern the real PX4 v1.16 accepts: one setpoint, then the mode
command, then MAVSDK's own 20 Hz repeat; see ``tests/data/ardupilot_probe_digest.md``), a few
metres with a setpoint stream, ``offboard.stop()``, ``action.land()``, landed and disarmed.
Every await is bounded in wall time.
"""

from __future__ import annotations

import asyncio
import math

from mavsdk.asyncio.plugins.action import ActionAsync
from mavsdk.asyncio.plugins.offboard import OffboardAsync, PositionNedYaw
from mavsdk.asyncio.plugins.telemetry import LandedState, TelemetryAsync
from mavsdk_helpers import MAVSDK_SPEED, first, mavsdk_server, systems
from mock_ground import FAST, run

from sitl_mock import MockFleet, free_port_block

STEP_NORTH = 3.0  # m flown in offboard
ARRIVE_TOL = 0.6  # m


async def canonical_offboard(
    fleet: MockFleet, system, name: str, need_home: bool = True
) -> dict[str, float]:
    action, telemetry, offboard = ActionAsync(system), TelemetryAsync(system), OffboardAsync(system)
    await first(
        telemetry.subscribe_health(),
        lambda h: (
            h.is_armable and h.is_global_position_ok and (h.is_home_position_ok or not need_home)
        ),
        timeout=30,
    )
    await asyncio.wait_for(action.arm(), 10)
    await first(telemetry.subscribe_armed(), bool, timeout=5)
    await asyncio.wait_for(action.takeoff(), 10)
    await first(telemetry.subscribe_in_air(), bool, timeout=20)
    pv = await first(
        telemetry.subscribe_position_velocity_ned(), lambda p: p.position.down_m < -1.5, 30
    )
    start = (pv.position.north_m, pv.position.east_m, pv.position.down_m)

    await asyncio.wait_for(offboard.set_position_ned(PositionNedYaw(*start, 0.0)), 5)  # ONCE
    await asyncio.wait_for(offboard.start(), 10)  # immediately, no extra stream first
    mode = await first(telemetry.subscribe_flight_mode(), lambda m: m.name == "OFFBOARD", 5)
    assert mode.name == "OFFBOARD", f"{name}: PX4 enters OFFBOARD with one setpoint + stream"

    duration, t0 = 5.0, fleet.now()
    while (t := fleet.now() - t0) < duration + 3.0:
        s = min(t / duration, 1.0)
        north = start[0] + STEP_NORTH * (10 * s**3 - 15 * s**4 + 6 * s**5)
        await asyncio.wait_for(
            offboard.set_position_ned(PositionNedYaw(north, start[1], start[2], 0.0)), 5
        )
        await fleet.sleep(0.05)
    pv = await first(telemetry.subscribe_position_velocity_ned(), lambda p: True, 5)
    end = (pv.position.north_m, pv.position.east_m, pv.position.down_m)
    target = (start[0] + STEP_NORTH, start[1], start[2])

    await asyncio.wait_for(offboard.stop(), 10)
    await asyncio.wait_for(action.land(), 10)
    await first(telemetry.subscribe_armed(), lambda a: not a, timeout=60)
    landed = await first(
        telemetry.subscribe_landed_state(), lambda st: st == LandedState.ON_GROUND, timeout=10
    )
    assert landed == LandedState.ON_GROUND
    return {"arrive_error": math.dist(end, target)}


def test_mavsdk_canonical_offboard_two_px4_vehicles() -> None:
    async def main() -> None:
        port = free_port_block(2)
        async with MockFleet(
            2, speed_factor=MAVSDK_SPEED, base_port=port, spawn="grid:4", **FAST
        ) as fleet:
            async with await mavsdk_server(fleet.urls()) as mavsdk:
                found = await systems(mavsdk, 2)
                assert sorted(found) == [1, 2]
                results = await asyncio.gather(
                    *(canonical_offboard(fleet, found[k], f"vehicle {k}") for k in sorted(found))
                )
            for r in results:
                assert r["arrive_error"] < ARRIVE_TOL, results
            for i in range(2):
                assert fleet.stats(i)["handler_errors"] == 0

    run(main(), timeout=150)
