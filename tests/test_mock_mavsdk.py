"""sitl_mock seen by MAVSDK-Python 4.x (the in-process binding of C++ MAVSDK): connect, health,
arm, take off, offboard trajectory with feed-forward, stop offboard, land, disarmed."""

from __future__ import annotations

import asyncio
import math
from typing import Any

from mavsdk.asyncio import System
from mavsdk.asyncio.plugins.action import ActionAsync
from mavsdk.asyncio.plugins.offboard import (
    AccelerationNed,
    OffboardAsync,
    PositionNedYaw,
    VelocityNedYaw,
)
from mavsdk.asyncio.plugins.telemetry import LandedState, TelemetryAsync
from mavsdk_helpers import MAVSDK_SPEED, first, mavsdk_server, systems
from mock_ground import FAST, run

from sitl_mock import MockFleet, free_port_block


def smooth(a: tuple[float, ...], b: tuple[float, ...], duration: float, t: float) -> tuple:
    """Quintic rest-to-rest from a to b: position, velocity, acceleration at time t."""
    s = min(max(t / duration, 0.0), 1.0)
    p = 10 * s**3 - 15 * s**4 + 6 * s**5
    v = (30 * s**2 - 60 * s**3 + 30 * s**4) / duration
    acc = (60 * s - 180 * s**2 + 120 * s**3) / duration**2
    d = [bj - aj for aj, bj in zip(a, b, strict=True)]
    return (
        tuple(aj + p * dj for aj, dj in zip(a, d, strict=True)),
        tuple(v * dj for dj in d),
        tuple(acc * dj for dj in d),
    )


async def mavsdk_flight(
    fleet: MockFleet,
    system: System,
    target: tuple[float, float, float],
    vehicle: int | None = None,
) -> dict[str, float]:
    """The whole MAVSDK sequence on one vehicle; returns tracking errors: as MAVSDK's
    telemetry saw them, and (``vehicle``: its index, spawned at the origin) by the mock's
    ground truth."""
    action, telemetry, offboard = ActionAsync(system), TelemetryAsync(system), OffboardAsync(system)
    await first(
        telemetry.subscribe_health(),
        lambda h: h.is_armable and h.is_local_position_ok and h.is_global_position_ok,
        timeout=20,
    )
    await action.arm()
    await first(telemetry.subscribe_armed(), bool, timeout=5)
    await action.takeoff()
    await first(telemetry.subscribe_in_air(), bool, timeout=15)
    pv = await first(
        telemetry.subscribe_position_velocity_ned(), lambda p: p.position.down_m < -2.0, 20
    )
    start = (pv.position.north_m, pv.position.east_m, pv.position.down_m)

    def setpoint(p: tuple, v: tuple, a: tuple) -> tuple[Any, Any, Any]:
        return (
            PositionNedYaw(p[0], p[1], p[2], 0.0),
            VelocityNedYaw(v[0], v[1], v[2], 0.0),
            AccelerationNed(a[0], a[1], a[2]),
        )

    await offboard.set_position_velocity_acceleration_ned(*setpoint(start, (0,) * 3, (0,) * 3))
    # MAVSDK repeats the setpoint at 20 Hz (wall) from now on; like PX4 v1.16, the mock takes
    # OFFBOARD in flight only once that stream is there, so give it a moment.
    await fleet.sleep(0.6)
    await offboard.start()
    await first(telemetry.subscribe_flight_mode(), lambda m: m.name == "OFFBOARD", 5)

    # A 6 s quintic to the target, setpoints at ~20 Hz sim; the telemetry must follow it.
    duration, t0 = 6.0, fleet.now()
    seen: list[tuple[float, tuple[float, float, float]]] = []

    async def watch() -> None:
        async for pv in telemetry.subscribe_position_velocity_ned():
            p = pv.position
            seen.append((fleet.now() - t0, (p.north_m, p.east_m, p.down_m)))

    watcher = asyncio.create_task(watch())
    rec = fleet.record(rate=25) if vehicle is not None else None
    try:
        while (t := fleet.now() - t0) < duration + 3.0:
            p, v, a = smooth(start, target, duration, t)
            await offboard.set_position_velocity_acceleration_ned(*setpoint(p, v, a))
            await fleet.sleep(0.05)
    finally:
        watcher.cancel()
        await asyncio.gather(watcher, return_exceptions=True)
        if rec is not None:
            rec.close()
    assert len(seen) > 50, "position_velocity_ned did not stream"
    errors = [math.dist(pos, smooth(start, target, duration, t)[0]) for t, pos in seen]
    final = math.dist(seen[-1][1], target)
    truth = [
        math.dist((r.north, r.east, r.down), smooth(start, target, duration, r.t - t0)[0])
        for r in (rec.rows if rec is not None else [])
        if r.sysid == (vehicle or 0) + 1 and r.t >= t0
    ]

    await offboard.stop()
    await action.land()
    await first(telemetry.subscribe_armed(), lambda a: not a, timeout=40)
    landed = await first(
        telemetry.subscribe_landed_state(), lambda s: s == LandedState.ON_GROUND, timeout=5
    )
    assert landed == LandedState.ON_GROUND
    out = {"max_error": max(errors), "final_error": final}
    if truth:
        out["max_true_error"] = max(truth)
    return out


def test_mavsdk_single_vehicle_flight() -> None:
    async def main() -> None:
        port = free_port_block(1)
        async with MockFleet(1, speed_factor=MAVSDK_SPEED, base_port=port, **FAST) as fleet:
            async with await mavsdk_server(fleet.urls()) as mavsdk:
                found = await systems(mavsdk, 1)
                assert list(found) == [1]
                err = await mavsdk_flight(fleet, found[1], (5.0, 3.0, -4.0), vehicle=0)
            assert err["final_error"] < 0.3, err
            # the fitted PX4 model lags like PX4 SIH (recorded: 0.9 m at 1.9 m/s, 0.32 s late),
            # by the truth: MAVSDK's telemetry reaches the test through mavsdk_server, another
            # process, whose delay on a busy machine counts threefold at 3x (1.21 m seen)
            assert err["max_true_error"] < 1.0, err
            truth = fleet.truth()[0]
            assert abs(truth.down) < 0.05
            assert math.hypot(truth.north - 5.0, truth.east - 3.0) < 0.5
            assert fleet.stats(0)["handler_errors"] == 0

    run(main(), timeout=120)


def test_mavsdk_three_vehicles_one_instance() -> None:
    async def main() -> None:
        n = 3
        port = free_port_block(n)
        async with MockFleet(
            n, speed_factor=MAVSDK_SPEED, base_port=port, spawn="grid:4", **FAST
        ) as fleet:
            async with await mavsdk_server(fleet.urls()) as mavsdk:
                found = await systems(mavsdk, n)
                assert sorted(found) == [1, 2, 3]
                targets = {k: (2.0, 1.0 * k, -3.0 - 0.5 * k) for k in found}
                errs = await asyncio.gather(
                    *(mavsdk_flight(fleet, found[k], targets[k]) for k in sorted(found))
                )
            for e in errs:
                assert e["final_error"] < 0.3, errs
            # One common frame: vehicle index 1 spawned 4 m east of the origin.
            t1 = fleet.truth()[1]
            assert abs(t1.north - 2.0) < 0.5 and abs(t1.east - (4.0 + 2.0)) < 0.5

    run(main(), timeout=120)


def test_mavsdk_tcp_ardupilot_like_server() -> None:
    async def main() -> None:
        port = free_port_block(1, step=10)
        async with MockFleet(1, transport="tcp", base_port=port, **FAST) as fleet:
            assert fleet.urls() == [f"tcpout://127.0.0.1:{port}"]
            async with await mavsdk_server(fleet.urls()) as mavsdk:
                found = await systems(mavsdk, 1)
                telemetry = TelemetryAsync(found[1])
                health = await first(telemetry.subscribe_health(), lambda h: h.is_armable, 10)
                assert health.is_local_position_ok
            assert fleet.stats(0)["clients"] == 1

    run(main(), timeout=60)
