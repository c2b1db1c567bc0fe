"""Traffic as moving obstacles in flight: a 10-drone swap through the centre of a circle, and
an ADS-B intruder that every mock vehicle reports (ADSB_VEHICLE, 2 Hz) from mission time
1.5 s on, crossing the fleet's paths. The plan made before does not clear its track (exact
checker); in flight it is replanned for, and the mock's ground truth keeps every drone outside
the intruder's radius around its TRUE track and R apart; the fleet arrives (exit 0)."""

from __future__ import annotations

import asyncio
import math
from pathlib import Path
from typing import Any

import numpy as np
from test_fly import FAST, ORIGIN, config, run

from gcs_bezier.checker import check_plan
from gcs_bezier.mission import parse_mission
from gcs_bezier.planner.fleet import plan_mission
from gcs_bezier.service import EXIT_OK, FlightService, read_log
from sitl_mock import MockFleet, free_port_block, min_separation

N = 10
SPEED = 2.0  # sim s per wall s: ten vehicles and the service share one core
RADIUS = 1.5  # m, the intruder's keep-out radius for this flight (traffic_radius)
APPEAR = 0.5  # s of mission time when the intruder is first reported
#: where the intruder is at APPEAR (fleet NED, m) and how it flies: 14 m east of the circle,
#: heading west across the fleet's paths at 5 m altitude
AT_APPEAR = (3.0, 24.0, -5.0)
VELOCITY = (0.0, -2.0, 0.0)  # m/s


def _mission_data(port: int) -> dict[str, Any]:
    """Ten drones on a circle of radius 10 m at 5 m up, each to the antipodal point."""
    drones = []
    for i in range(N):
        a = 2 * math.pi * i / N
        start = [round(10 * math.cos(a), 4), round(10 * math.sin(a), 4), -5.0]
        drones.append(
            {
                "id": f"d{i + 1}",
                "link": f"udpin://127.0.0.1:{port + i}",
                "system_id": i + 1,
                "start": {"position": start},
                "goal": {"position": [-start[0], -start[1], -5.0]},
            }
        )
    return {
        "name": "swap10_traffic",
        "frame": "ned",
        "origin": dict(zip(("lat", "lon", "alt"), ORIGIN, strict=True)),
        "dims": 3,
        "planner": {"degree": 8, "segments": 1, "duration": "min", "cost_derivative": 3},
        "limits": {
            "v_max": [3.0, 3.0, 2.0],
            "a_max": [4.0, 4.0, 3.0],
            "safety_distance": 2.0,
            "tracking_tolerance": 1.0,  # as the other flight tests on the sped-up mock
        },
        "drones": drones,
        "obstacles": [],
    }


def _intruder_obstacle() -> dict[str, Any]:
    """The intruder's true track as a mission obstacle (mission time: centre at t = 0)."""
    centre = np.asarray(AT_APPEAR) - np.asarray(VELOCITY) * APPEAR
    return {
        "id": "intruder",
        "type": "sphere",
        "center": [float(x) for x in centre],
        "radius": RADIUS,
        "velocity": list(VELOCITY),
    }


def test_an_adsb_intruder_is_replanned_for_in_flight(
    tmp_path: Path, until_mission_time: Any
) -> None:
    async def main() -> None:
        port = free_port_block(N)
        data = _mission_data(port)
        mission = parse_mission(data)
        first = plan_mission(mission)
        assert first.plan is not None
        truth_world = parse_mission({**data, "obstacles": [_intruder_obstacle()]})
        assert not check_plan(first.plan, truth_world).ok  # its track crosses the first plan
        lines: list[str] = []
        async with MockFleet(N, speed_factor=SPEED, base_port=port, origin=ORIGIN, **FAST) as fleet:
            rec = fleet.record(rate=25)
            cfg = config(speed_factor=SPEED, traffic_radius=RADIUS, log_dir=tmp_path)
            service = FlightService(mission, cfg, say=lines.append)
            flight = asyncio.create_task(service.run())
            await until_mission_time(service, flight, APPEAR)
            intruder = fleet.add_intruder(
                {"icao": 0x4840D6, "start": AT_APPEAR, "velocity": VELOCITY, "callsign": "HB-ABC"}
            )
            result = await flight
            rec.close()
            replans = [
                {k: x.get(k) for k in ("t", "appeared", "t_switch", "ok", "ms", "why")}
                for x in read_log(tmp_path / "flight.jsonl")
                if x["kind"] in ("replan", "braking")
            ]
            assert result.status == EXIT_OK, (result.reason, replans)
            assert fleet.traffic.sent > 0
            assert any("traffic: adsb:4840D6 (HB-ABC)" in line for line in lines), lines
            assert any("replanned: adsb:4840D6" in line for line in lines), lines
            assert service.replanner.replans >= 1
            # the ground truth, the whole flight: outside the intruder's radius around its
            # true track (from when it was first reported), R apart, at the goals
            rows = [r for r in rec.rows if r.t >= intruder.appear]
            assert rows
            closest = min(
                math.dist((r.north, r.east, r.down), intruder.position(r.t)) for r in rows
            )
            assert closest >= RADIUS, closest
            assert min_separation(rec.rows, N) >= mission.limits.safety_distance
            final = {row.sysid: row for row in rec.rows}
            for i, dr in enumerate(mission.drones):
                row = final[i + 1]
                assert math.dist((row.north, row.east, row.down), dr.goal.position) < 0.5

    run(main(), timeout=120.0)
