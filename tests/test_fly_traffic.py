"""Moving obstacles that appear in flight, on a 10-drone swap through the centre of a circle:
an ADS-B intruder that every mock vehicle reports (ADSB_VEHICLE, 2 Hz) from mission time
0.5 s on, and the same track sent once over the live obstacle feed (UDP JSON), crossing the
fleet's paths. The plan made before does not clear the track (exact checker); in flight it is
replanned for, and the mock's ground truth keeps every drone outside the radius around the
TRUE track and R apart; the fleet arrives (OK)."""

from __future__ import annotations

import asyncio
import json
import math
import socket
from collections.abc import Awaitable, Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from flights import FAST, ORIGIN, config, run

from gcs_bezier.checker import check_plan
from gcs_bezier.mission import parse_mission
from gcs_bezier.planner.fleet import plan_mission
from gcs_bezier.service import FlightService, Outcome, read_log
from gcs_bezier.streaming import mission_times
from sitl_mock import MockFleet, free_port_block, min_separation

N = 10
#: sim s per wall s: ten vehicles and the service share one core (at 2x, beside the other test
#: worker, an ArduCopter drone strayed 1.02 m, past e = 1 m, after its second replan)
SPEED = 1.5
RADIUS = 1.5  # m, the intruder's keep-out radius for this flight (traffic_radius)
APPEAR = 0.5  # s of mission time when the intruder is first reported
#: where the intruder is at APPEAR (fleet NED, m) and how it flies: 14 m east of the circle,
#: heading west across the fleet's paths at 5 m altitude
AT_APPEAR = (3.0, 24.0, -5.0)
VELOCITY = (0.0, -2.0, 0.0)  # m/s


def _mission_data(port: int, flavor: str) -> dict[str, Any]:
    """Ten drones on a circle of radius 10 m at 5 m up, each to the antipodal point; PX4
    SITL's UDP links or ArduPilot SITL's TCP ones."""
    drones = []
    for i in range(N):
        a = 2 * math.pi * i / N
        start = [round(10 * math.cos(a), 4), round(10 * math.sin(a), 4), -5.0]
        drones.append(
            {
                "id": f"d{i + 1}",
                "link": f"udpin://127.0.0.1:{port + i}"
                if flavor == "px4"
                else f"tcp://127.0.0.1:{port + 10 * i}",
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


Track = Callable[[np.ndarray], np.ndarray]  # sim times -> true centres (n, 3)
#: puts the moving obstacle into the flight at APPEAR (mission time): its true track
Inject = Callable[[MockFleet, FlightService], Awaitable[Track]]


def _fly_swap10(
    tmp_path: Path, until_mission_time: Any, inject: Inject, feed: bool, flavor: str = "px4"
) -> None:
    """The ten-drone swap flown with ``inject`` putting the moving obstacle in at APPEAR (with
    ``feed``: the live feed on, traffic off); the ground truth checked against its true track
    from then on: outside its radius, R apart, every drone at its goal, OK, and at least
    one replan for it, planned in the worker process."""

    async def main() -> None:
        px4 = flavor == "px4"
        port = free_port_block(N + 1) if px4 else free_port_block(N, step=10)  # + the feed's
        data = _mission_data(port, flavor)
        mission = parse_mission(data)
        first = plan_mission(mission)
        assert first.plan is not None
        truth_world = parse_mission({**data, "obstacles": [_intruder_obstacle()]})
        assert not check_plan(first.plan, truth_world).ok  # its track crosses the first plan
        lines: list[str] = []
        async with MockFleet(
            N,
            flavor=flavor,
            transport="udp" if px4 else "tcp",
            speed_factor=SPEED,
            base_port=port,
            origin=ORIGIN,
            **FAST,
        ) as fleet:
            rec = fleet.record(rate=25)
            live = {"obstacle_feed": f"127.0.0.1:{port + N}", "traffic": False} if feed else {}
            conf = config(speed_factor=SPEED, traffic_radius=RADIUS, log_dir=tmp_path, **live)
            service = FlightService(mission, conf, say=lines.append)
            flight = asyncio.create_task(service.run())
            await until_mission_time(service, flight, APPEAR)
            track = await inject(fleet, service)
            result = await flight
            rec.close()
            replans = [
                {k: x.get(k) for k in ("t", "appeared", "t_switch", "ok", "ms", "why", "planner")}
                for x in read_log(tmp_path / "flight.jsonl")
                if x["kind"] in ("replan", "braking")
            ]
            assert result.outcome is Outcome.OK, (result.reason, replans)
            assert service.replanner.replans >= 1, (lines, replans)
            assert all(x["planner"] == "process" for x in replans if x["ok"]), replans
            # the ground truth, from the obstacle's appearance on: outside its radius around
            # its true track, R apart the whole flight, at the goals
            t = np.array([r.t for r in rec.rows])
            truth = np.array([(r.north, r.east, r.down) for r in rec.rows])
            centres = track(t)
            keep = ~np.isnan(centres[:, 0])
            assert keep.any()
            closest = float(np.min(np.linalg.norm(truth[keep] - centres[keep], axis=1)))
            assert closest >= RADIUS, closest
            assert min_separation(rec.rows, N) >= mission.limits.safety_distance
            final = {row.sysid: row for row in rec.rows}
            for i, dr in enumerate(mission.drones):
                row = final[i + 1]
                assert math.dist((row.north, row.east, row.down), dr.goal.position) < 0.5

    run(main(), timeout=120.0)


@pytest.mark.parametrize("flavor", ["px4", "ardupilot"])
def test_an_adsb_intruder_is_replanned_for_in_flight(
    tmp_path: Path, until_mission_time: Any, flavor: str
) -> None:
    async def inject(fleet: MockFleet, _service: FlightService) -> Track:
        intruder = fleet.add_intruder(
            {"icao": 0x4840D6, "start": AT_APPEAR, "velocity": VELOCITY, "callsign": "HB-ABC"}
        )

        def track(t: np.ndarray) -> np.ndarray:  # the mock's own true track (sim time)
            out = np.array([intruder.position(x) for x in t], float)
            out[t < intruder.appear] = np.nan
            return out

        return track

    _fly_swap10(tmp_path, until_mission_time, inject, feed=False, flavor=flavor)


def test_a_moving_obstacle_from_the_live_feed_is_replanned_for_in_flight(
    tmp_path: Path, until_mission_time: Any
) -> None:
    """The same track sent once over the live feed (UDP JSON, with its velocity and the
    mission time of its centre) instead of by ADS-B; traffic off."""

    async def inject(fleet: MockFleet, service: FlightService) -> Track:
        update = {
            "id": "walker",
            "type": "sphere",
            "center": list(AT_APPEAR),
            "velocity": list(VELOCITY),
            "radius": RADIUS,
            "t": APPEAR,
        }
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
            host, _, port = str(service.config.obstacle_feed).rpartition(":")
            s.sendto(json.dumps(update).encode(), (host, int(port)))
        assert service.stream is not None
        stream = service.stream

        def track(t: np.ndarray) -> np.ndarray:  # the declared track, in mission time
            tau = mission_times(stream.clock_segments, fleet.wall_time(t)) - service.mission_start
            out = np.asarray(AT_APPEAR) + np.outer(tau - APPEAR, VELOCITY)
            out[tau < APPEAR] = np.nan
            return out

        return track

    _fly_swap10(tmp_path, until_mission_time, inject, feed=True)
