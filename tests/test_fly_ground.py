"""Per-boot origin altitudes: each vehicle's origin altitude is a GPS altitude taken at boot
(-1.7 to +0.4 m off on the recorded PX4 SITL), so through the fleet frame the drones'
altitudes are off from each other by as much. The mock reproduces it (``origin_alt_error``);
preflight says so, and ``level_ground`` puts every ground at the mission origin's altitude.
Judged by the mock's ground truth."""

from __future__ import annotations

import math

import pytest
from flights import FAST, ORIGIN, SPEED, config, example_data, run

from gcs_bezier.mission import parse_mission
from gcs_bezier.service import Outcome, fly_mission
from sitl_mock import MockFleet, free_port_block

ERRORS = (-1.7, 0.4, 0.0)  # m, as seen on PX4 SITL boots


@pytest.mark.parametrize("level", [False, True])
def test_per_boot_origin_altitudes_warned_and_levelled(level: bool) -> None:
    async def main() -> None:
        n = len(ERRORS)
        port = free_port_block(n)
        mission = parse_mission(example_data(port, n))
        lines: list[str] = []
        async with MockFleet(
            n, speed_factor=SPEED, base_port=port, origin=ORIGIN, origin_alt_error=ERRORS, **FAST
        ) as fleet:
            rec = fleet.record(rate=50)
            # this test is about altitudes: the hold on tracking (e = 1 m at 5x on a busy
            # machine) is not what it checks
            cfg = config(level_ground=level, max_tracking_error=3.0)
            result = await fly_mission(mission, cfg, say=lines.append)
            rec.close()
            assert result.outcome is Outcome.OK, result.reason
            final = {row.sysid: row for row in rec.rows}
            for i, d in enumerate(mission.drones):
                row = final[i + 1]
                up_error = row.down - d.goal.position[2]  # truth below (+) / above (-) the goal
                flat = math.dist((row.north, row.east), d.goal.position[:2])
                assert flat < 0.5
                if level:
                    assert abs(up_error) < 0.5, (d.id, up_error)
                else:
                    # the vehicle flew its own idea of the goal's altitude: off by its origin's
                    assert up_error == pytest.approx(ERRORS[i], abs=0.3), (d.id, up_error)
            warned = any("grounds differ by 2.10 m" in line for line in lines)
            assert warned is not level
            assert any("level ground: its ground" in line for line in lines) is level

    run(main())
