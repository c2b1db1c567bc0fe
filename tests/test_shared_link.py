"""Several drones on one link (one radio, one router): the mock's ``shared_link`` puts every
vehicle behind one UDP port or one TCP server; the mission gives every drone the same URL and
its own system id; the fleet flies to its goals (ground truth), separated."""

from __future__ import annotations

import math
from typing import Any

import pytest
from flights import FAST, ORIGIN, SPEED, config, example_data, run

from gcs_bezier.link import LinkHub, parse_url
from gcs_bezier.mission import MissionError, parse_mission
from gcs_bezier.service import FlightService, Outcome
from sitl_mock import MockFleet, free_port_block, min_separation


def _shared_mission(port: int, n: int, url: str) -> Any:
    data = example_data(port, n)
    for i, d in enumerate(data["drones"]):
        d["link"] = url
        d["system_id"] = i + 1
    return parse_mission(data)


@pytest.mark.parametrize(
    ("flavor", "scheme"), [("px4", "udpin"), ("px4", "udpout"), ("ardupilot", "tcp")]
)
def test_fleet_on_one_link_flies_to_its_goals(flavor: str, scheme: str) -> None:
    """udpin: the vehicles send to the ground's port (a router pushing); udpout: the ground
    sends to the vehicles' one port (a router that listens); tcp: one server."""
    px4 = flavor == "px4"

    async def main() -> None:
        n = 3
        port = free_port_block(2)
        vehicles_port = port + 1  # where the shared vehicles listen (udpout)
        url = f"{scheme}://127.0.0.1:{vehicles_port if scheme == 'udpout' else port}"
        mission = _shared_mission(port, n, url)
        speed = SPEED if px4 else 3.0
        async with MockFleet(
            n,
            flavor=flavor,
            transport="udp" if px4 else "tcp",
            shared_link=True,
            speed_factor=speed,
            base_port=port,
            local_base_port=vehicles_port if scheme == "udpout" else None,
            origin=ORIGIN,
            **FAST,
        ) as fleet:
            rec = fleet.record(rate=50)
            service = FlightService(mission, config(speed), say=lambda s: None)
            shared: list[int] = []
            service.ctx.say = lambda s: shared.append(LinkHub.shared(parse_url(url)))
            result = await service.run()
            rec.close()
            assert result.outcome is Outcome.OK, result.reason
            assert max(shared) == n  # one transport held by all three drones
            assert LinkHub.shared(parse_url(url)) == 0  # closed with the last
            final = {row.sysid: row for row in rec.rows}
            for i, d in enumerate(mission.drones):
                row = final[i + 1]
                assert math.dist((row.north, row.east, row.down), d.goal.position) < 0.5
            assert min_separation(rec.rows, n) >= mission.limits.safety_distance
            for i in range(n):  # every vehicle was commanded by the service, none by another
                assert fleet.stats(i).get("setpoints", 0) > 100

    run(main(), timeout=60.0)


def test_drones_sharing_a_link_need_distinct_system_ids() -> None:
    data = example_data(14540, 3)
    for d in data["drones"]:
        d["link"] = "udpin://0.0.0.0:14550"
    data["drones"][2].pop("system_id")
    with pytest.raises(MissionError, match="each needs its system_id"):
        parse_mission(data)
    data["drones"][2]["system_id"] = 1
    with pytest.raises(MissionError, match="system id 1 of d1 and d3"):
        parse_mission(data)


def test_a_shared_serial_radio_beyond_its_rate_is_warned_about() -> None:
    from gcs_bezier.link.airtime import drone_load, frame_bytes, radio_warning

    # SET_POSITION_TARGET_LOCAL_NED: 53 bytes of payload, 12 of header and CRC, 13 signed
    assert frame_bytes(84) == 65 and frame_bytes(84, signed=True) == 78
    one = drone_load(20.0)
    assert 2500 < one < 4000  # B/s: 20 Hz setpoints out, the telemetry asked for in
    radio = parse_url("serial:///dev/ttyUSB0:57600")  # 5,760 B/s
    assert radio_warning(radio, 1, 20.0) is None
    why = radio_warning(radio, 3, 20.0)
    assert why is not None and "3 drone(s)" in why and "1 fit" in why
    assert radio_warning(parse_url("serial:///dev/ttyUSB0:921600"), 3, 20.0) is None
    assert radio_warning(parse_url("udpin://0.0.0.0:14550"), 50, 20.0) is None
