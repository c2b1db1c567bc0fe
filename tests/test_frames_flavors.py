"""Each drone's local frame converted the way its own autopilot converts it.

ArduPilot turns lat/lon offsets into metres with its flat-earth formula on 6378100 m, PX4
with an azimuthal equidistant projection on 6371000 m; the fleet frame must use each drone's
own, or an ArduPilot fleet spread over a few hundred metres is misplaced by decimetres.
"""

from __future__ import annotations

import asyncio
import itertools
import math

import numpy as np
import pytest
from mock_ground import IDEAL_FAST

from gcs_bezier.frames import (
    ARDUPILOT_M_PER_DEG,
    FleetFrame,
    project_ardupilot,
    reproject_ardupilot,
)
from gcs_bezier.link import DroneLink
from sitl_mock import MockFleet, free_port_block
from sitl_mock.geo import ArduPilotProjection

ORIGIN = (47.397742, 8.545594, 488.0)


def test_ardupilot_conversion_against_its_definition() -> None:
    lat0, lon0 = ORIGIN[:2]
    lat, lon = lat0 + 0.002, lon0 - 0.003
    n, e = project_ardupilot(lat0, lon0, lat, lon)
    assert float(n) == pytest.approx(0.002 * ARDUPILOT_M_PER_DEG, rel=1e-9)
    scale = math.cos(math.radians(lat0 + 0.001))  # middle latitude
    assert float(e) == pytest.approx(-0.003 * ARDUPILOT_M_PER_DEG * scale, rel=1e-9)
    # the inverse, and agreement with the mock's own (scalar, ArduPilot-sourced) version
    back = reproject_ardupilot(lat0, lon0, n, e)
    assert float(back[0]) == pytest.approx(lat, abs=1e-10)
    assert float(back[1]) == pytest.approx(lon, abs=1e-10)
    mock = ArduPilotProjection(lat0, lon0, integer=False)
    assert mock.project(lat, lon) == pytest.approx((float(n), float(e)), abs=1e-6)


def test_fleet_frame_round_trip_per_projection_and_their_difference() -> None:
    frame = FleetFrame(*ORIGIN)
    drone_origin = frame.to_geodetic(np.array([300.0, -400.0, 0.0]))
    drone_origin = tuple(float(x) for x in drone_origin)
    p = np.array([[20.0, 30.0, -5.0], [-150.0, 420.0, -12.0]])
    for kind in ("px4", "ardupilot"):
        local = frame.to_drone_local(p, drone_origin, kind)
        assert np.allclose(frame.to_fleet(local, drone_origin, kind), p, atol=1e-7)
    px4 = frame.to_drone_local(p, drone_origin, "px4")
    ap = frame.to_drone_local(p, drone_origin, "ardupilot")
    # ~1.1 mm per metre from the drone's origin (the ratio of the two Earth radii)
    dist = np.linalg.norm(px4[:, :2], axis=1)
    diff = np.linalg.norm(px4[:, :2] - ap[:, :2], axis=1)
    assert np.all(np.abs(diff / dist - 1.114e-3) < 0.05e-3), (diff, dist)
    with pytest.raises(ValueError, match="projection"):
        frame.to_fleet(p, drone_origin, "gps")


def test_ardupilot_vehicles_500_m_apart_separation_agrees_with_truth() -> None:
    """Two ArduPilot vehicles whose origins are 500 m apart, each flown 250 m towards the
    other: the separation measured from their telemetry in the fleet frame agrees with the
    mock's ground truth within 5 cm (PX4's projection would be ~0.3 m off)."""

    async def main() -> None:
        port = free_port_block(2, 10)
        spawn = [(0.0, 0.0), (0.0, 500.0)]
        async with MockFleet(
            2, flavor="ardupilot", transport="tcp", base_port=port, origin=ORIGIN,
            spawn=spawn, speed_factor=5, **IDEAL_FAST,
        ) as fleet:  # fmt: skip
            fleet.vehicles[0].physics.reset((10.0, 240.0, -5.0))
            fleet.vehicles[1].physics.reset((12.0, -245.0, -5.0))
            links = [DroneLink(f"tcp://127.0.0.1:{port + 10 * i}") for i in range(2)]
            for link in links:
                await link.open()
            try:
                await asyncio.gather(*(link.wait_ready(10) for link in links))
                await fleet.sleep(0.5)
                frame = FleetFrame(*ORIGIN)
                measured = {
                    kind: [frame.to_fleet(k.state.position, k.state.origin, kind) for k in links]
                    for kind in ("ardupilot", "px4")
                }
                truth = fleet.truth()
                true_sep = math.dist(truth[0][2:5], truth[1][2:5])
                for kind, (a, b) in measured.items():
                    sep = float(np.linalg.norm(a - b))
                    if kind == "ardupilot":
                        assert abs(sep - true_sep) < 0.05, (sep, true_sep)
                    else:
                        assert abs(sep - true_sep) > 0.2, (sep, true_sep)
            finally:
                for link in links:
                    await link.close()

    asyncio.run(asyncio.wait_for(main(), 30))


def test_pairs_of_projections_are_distinct() -> None:
    frame = FleetFrame(*ORIGIN)
    o = tuple(float(x) for x in frame.to_geodetic(np.array([0.0, 800.0, 0.0])))
    p = np.array([0.0, 0.0, -3.0])
    outs = [frame.to_drone_local(p, o, kind) for kind in ("px4", "ardupilot")]
    for a, b in itertools.combinations(outs, 2):
        assert 0.7 < float(np.linalg.norm(a - b)) < 1.1  # ~0.9 m at 800 m
