"""A hold holds: after an abort mid-flight every drone is in its autopilot's hold mode (PX4
AUTO.LOITER, ArduPilot BRAKE) and the service watches until it is still; the mock's ground
truth shows it stopped and neither drifting nor sinking. A hold that sinks (ArduCopter LOITER
with no RC) is reported as a failure, not as "holding"."""

from __future__ import annotations

import asyncio

import numpy as np
import pytest
from flights import (
    ARDUPILOT_SPEED,
    FAST,
    ORIGIN,
    SPEED,
    ardupilot_fleet,
    ardupilot_mission,
    config,
    example_data,
    run,
    when_following,
)

from gcs_bezier.link import flavor as flavor_mod
from gcs_bezier.mission import parse_mission
from gcs_bezier.service import FlightService, Outcome
from sitl_mock import MockFleet, free_port_block

WATCH = 4.0  # sim s of ground truth after the service returned


def _fleet_and_mission(px4: bool, n: int) -> tuple[MockFleet, object, float]:
    port = free_port_block(n, step=1 if px4 else 10)
    if px4:
        fleet = MockFleet(n, speed_factor=SPEED, base_port=port, origin=ORIGIN, **FAST)
        return fleet, parse_mission(example_data(port, n)), SPEED
    return ardupilot_fleet(n, port), ardupilot_mission(port, n), ARDUPILOT_SPEED


async def _abort_mid_flight(fleet: MockFleet, mission: object, speed: float) -> tuple:
    """Fly, abort 1 s into the mission proper (drones at speed), return the result, the
    event lines and the ground truth of the WATCH sim seconds after the service returned."""
    lines: list[str] = []
    rec = fleet.record(rate=50)
    service = FlightService(mission, config(speed_factor=speed), say=lines.append)  # type: ignore[arg-type]
    flight = asyncio.create_task(service.run())
    await when_following(service, flight)
    assert service.stream is not None
    while (service.stream.mission_time() or 0.0) < service.mission_start + 1.0:
        await asyncio.sleep(0.01)
    service.request_abort("test: operator stop", Outcome.INTERRUPTED)
    result = await flight
    t_end = fleet.now()
    await asyncio.sleep(WATCH / speed)
    rec.close()
    after = [r for r in rec.rows if r.t >= t_end]
    return result, lines, after


@pytest.mark.parametrize("flavor", ["px4", "ardupilot"])
def test_hold_after_abort_is_watched_until_still_and_stays(flavor: str) -> None:
    px4 = flavor == "px4"

    async def main() -> None:
        n = 2
        fleet_cm, mission, speed = _fleet_and_mission(px4, n)
        async with fleet_cm as fleet:
            result, lines, after = await _abort_mid_flight(fleet, mission, speed)
            assert result.outcome is Outcome.INTERRUPTED, result.reason
            for s in result.drones.values():
                assert s.stage == "holding", (s, lines)
            assert any("hold mode, still" in line for line in lines)
            hold = "AUTO.LOITER" if px4 else "BRAKE"
            for v in fleet.vehicles:
                assert v.armed and v.mode == hold
            for sysid in range(1, n + 1):
                rows = [r for r in after if r.sysid == sysid]
                assert len(rows) > 20
                p = np.array([(r.north, r.east, r.down) for r in rows])
                v = np.array([(r.vn, r.ve, r.vd) for r in rows])
                # the service returned only once the drone was still: it stays where it is
                assert float(np.max(np.linalg.norm(p - p[0], axis=1))) < 0.3
                assert float(np.max(np.linalg.norm(v, axis=1))) < 0.5
                assert p[0, 2] < -1.0  # still in the air

    run(main(), timeout=90.0)


def test_a_hold_that_sinks_is_a_failure(monkeypatch: pytest.MonkeyPatch) -> None:
    """With "hold" mapped to ArduCopter's LOITER (which sinks at 2.5 m/s without RC, as
    recorded), the service does not report "holding": the drones sink (still moving, or come
    down farther than braking explains) and it says so."""
    table = dict(flavor_mod._GENERIC_ARDUPILOT)
    table["hold"] = "LOITER"
    monkeypatch.setattr(flavor_mod, "_GENERIC_ARDUPILOT", table)

    async def main() -> None:
        fleet_cm, mission, speed = _fleet_and_mission(False, 2)
        async with fleet_cm as fleet:
            result, lines, _after = await _abort_mid_flight(fleet, mission, speed)
            assert all(s.stage == "failed" for s in result.drones.values()), lines
            said = [line for line in lines if "still moving" in line or "does not hold" in line]
            assert said, lines

    run(main(), timeout=90.0)
