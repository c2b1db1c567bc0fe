"""The mission geofence on the vehicle: items and parameters from the box, the fence mission
protocol against the mock (upload, read-back, error ACKs), and the mock enforcing the fence by
itself in OFFBOARD / GUIDED once the ground link is gone."""

from __future__ import annotations

import asyncio
import math
from typing import Any

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as M

from gcs_bezier.frames import FleetFrame, geodetic_to_ned
from gcs_bezier.link import DroneLink, FenceError, FenceItem, Flavor, download_fence, upload_fence
from gcs_bezier.link.fence import clear_fence
from gcs_bezier.mission import Geofence, parse_mission
from gcs_bezier.service.fence import (
    GeofenceUnusable,
    box_corners,
    compare_items,
    upload_geofence,
    vehicle_fence,
)
from sitl_mock import MockFleet, free_port_block
from sitl_mock.autopilot import Autopilot, VehicleConfig

ORIGIN = (47.397742, 8.545594, 488.0)
FAST = dict(estimate_delay=0.2, spool_up=0.2)
BOX = Geofence(min=(-20.0, -20.0, -15.0), max=(6.0, 20.0, 0.0))
VERTEX = M.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION
VEL_ONLY = 0b1101_1100_0111  # velocity only: position, acceleration, yaw, yaw rate ignored


def run(coro: Any, timeout: float = 60.0) -> Any:
    """Run a coroutine with a hard wall-clock bound."""
    return asyncio.run(asyncio.wait_for(coro, timeout))


# ------------------------------------------------------------------ items and parameters
@pytest.mark.parametrize("projection", ["px4", "ardupilot"])
def test_corners_go_through_the_projection_and_come_back(projection: str) -> None:
    frame = FleetFrame(*ORIGIN)
    origin = tuple(float(x) for x in frame.to_geodetic(np.array([3.0, -10.0, 0.5])))
    flavor = Flavor.PX4 if projection == "px4" else Flavor.ARDUPILOT
    vf = vehicle_fence(BOX, frame, origin, projection, flavor)
    assert [it.command for it in vf.items] == [VERTEX] * 4
    assert all(it.param1 == 4 for it in vf.items)
    corners = box_corners(BOX)
    lat = np.array([it.lat for it in vf.items])
    lon = np.array([it.lon for it in vf.items])
    # back in the fleet frame: the box's corners, within the degE7 rounding (1.1 cm)
    back = frame.to_ned(lat, lon, ORIGIN[2])
    assert np.abs(back[:, :2] - corners[:, :2]).max() < 0.012
    # in the drone's own frame, its autopilot's way: where to_drone_local puts the corners
    local = geodetic_to_ned(origin, lat, lon, ORIGIN[2], projection)
    want = frame.to_drone_local(corners, origin, projection)
    assert np.abs(local[:, :2] - want[:, :2]).max() < 0.012
    assert vf.local_box[0] == pytest.approx(-23.0, abs=0.1)  # -20 - 3 m north of its origin


def test_px4_parameters_relative_to_home() -> None:
    frame = FleetFrame(*ORIGIN)
    home = (ORIGIN[0], ORIGIN[1], ORIGIN[2] + 2.0)  # home 2 m above the mission origin
    vf = vehicle_fence(BOX, frame, home, "px4", Flavor.PX4, home=home)
    assert vf.params == {"GF_ACTION": 2.0, "GF_MAX_VER_DIST": pytest.approx(13.0)}
    assert vf.ceiling == pytest.approx(13.0) and vf.floor == pytest.approx(-2.0)
    for action, code in (("land", 5), ("rtl", 3), ("report", 1)):
        vf = vehicle_fence(BOX, frame, home, "px4", Flavor.PX4, action)
        assert vf.params["GF_ACTION"] == code


def test_ardupilot_parameters_with_a_floor_above_home() -> None:
    frame = FleetFrame(*ORIGIN)
    fence = Geofence(min=(-20.0, -20.0, -15.0), max=(6.0, 20.0, -3.0), on_breach="land")
    vf = vehicle_fence(fence, frame, ORIGIN, "ardupilot", Flavor.ARDUPILOT)
    assert vf.params == {
        "FENCE_ACTION": 2.0,
        "FENCE_ALT_MAX": 15.0,
        "FENCE_ALT_MIN": 3.0,
        "FENCE_TYPE": 1.0 + 4.0 + 8.0,
        "FENCE_ENABLE": 1.0,
    }
    tight = Geofence(min=(-20.0, -20.0, -6.0), max=(6.0, 20.0, -3.0))
    vf = vehicle_fence(tight, frame, ORIGIN, "ardupilot", Flavor.ARDUPILOT)
    assert vf.params["FENCE_MARGIN"] == pytest.approx(0.75)  # 3 m span > 2 * margin
    flat = Geofence(min=(-20.0, -20.0), max=(6.0, 20.0))
    vf = vehicle_fence(flat, frame, ORIGIN, "ardupilot", Flavor.ARDUPILOT)
    assert vf.params == {"FENCE_ACTION": 4.0, "FENCE_TYPE": 4.0, "FENCE_ENABLE": 1.0}
    vf = vehicle_fence(flat, frame, ORIGIN, "px4", Flavor.PX4)
    assert vf.params == {"GF_ACTION": 2.0, "GF_MAX_VER_DIST": 0.0}


def test_unusable_fences_are_refused() -> None:
    frame = FleetFrame(*ORIGIN)
    outside = tuple(float(x) for x in frame.to_geodetic(np.array([10.0, 0.0, 0.0])))
    with pytest.raises(GeofenceUnusable, match="home"):
        vehicle_fence(BOX, frame, outside, "px4", Flavor.PX4)
    high_home = (ORIGIN[0], ORIGIN[1], ORIGIN[2] + 20.0)
    with pytest.raises(GeofenceUnusable, match="below home"):
        vehicle_fence(BOX, frame, high_home, "px4", Flavor.PX4)


def test_compare_items_tolerance() -> None:
    a = [FenceItem.vertex(47.0, 8.0, 3)] * 3
    assert compare_items(a, a) == ([], 0.0)
    b = [FenceItem.vertex(47.0, 8.0000002, 3)] * 3
    problems, worst = compare_items(a, b)
    assert len(problems) == 3 and worst == pytest.approx(2e-7)
    assert compare_items(a, a[:2])[0] == ["2 item(s) read back, 3 uploaded"]


def test_mission_on_breach_and_upload() -> None:
    base = {
        "name": "m",
        "planner": {"duration": 10.0},
        "limits": {"v_max": 3.0, "a_max": 2.0, "safety_distance": 0.5},
        "drones": [
            {"id": "a", "start": {"position": [0, 0, -2]}, "goal": {"position": [1, 0, -2]}}
        ],
    }
    m = parse_mission({**base, "geofence": {"min": [-5, -5, -9], "max": [5, 5, 0]}})
    assert m.geofence is not None and m.geofence.on_breach == "hold" and m.geofence.upload
    fence = {"min": [-5, -5, -9], "max": [5, 5, 0], "on_breach": "land", "upload": False}
    m = parse_mission({**base, "geofence": fence})
    assert m.geofence.on_breach == "land" and not m.geofence.upload
    with pytest.raises(ValueError, match="on_breach"):
        parse_mission({**base, "geofence": {**fence, "on_breach": "loiter"}})


# ------------------------------------------------------------------ protocol, no sockets
class Wire:
    """One mock vehicle and a ground station (255/190), every message packed and parsed."""

    def __init__(self, flavor: str) -> None:
        self.ap = Autopilot(VehicleConfig(index=0, flavor=flavor, **FAST))
        self.gcs = M.MAVLink(None, srcSystem=255, srcComponent=190)
        self.vmav = M.MAVLink(None, srcSystem=1, srcComponent=1)
        self.t = 0.0

    def send(self, msg: Any) -> list:
        parsed = M.MAVLink(None).parse_buffer(msg.pack(self.gcs))[0]
        out = self.ap.handle(parsed, self.t)
        return [M.MAVLink(None).parse_buffer(m.pack(self.vmav))[0] for m in out]

    def item(self, seq: int, count: float = 4, lat: float = 47.3976, lon: float = 8.5455) -> list:
        it = FenceItem.vertex(lat + 1e-4 * (seq in (1, 2)), lon + 1e-4 * (seq in (2, 3)), 0)
        it = FenceItem(it.command, it.lat_e7, it.lon_e7, float(count))
        return self.send(it.message(1, seq))

    def count(self, n: int) -> list:
        return self.send(M.MAVLink_mission_count_message(1, 1, n, M.MAV_MISSION_TYPE_FENCE))


def acks(replies: list) -> list[int]:
    return [m.type for m in replies if m.get_type() == "MISSION_ACK"]


@pytest.mark.parametrize("flavor", ["px4", "ardupilot"])
def test_mock_upload_download_clear(flavor: str) -> None:
    w = Wire(flavor)
    want = "MISSION_REQUEST_INT" if flavor == "px4" else "MISSION_REQUEST"
    r = w.count(4)
    assert [m.get_type() for m in r] == [want] and r[0].seq == 0
    for seq in range(3):
        assert [(m.get_type(), m.seq) for m in w.item(seq)] == [(want, seq + 1)]
    assert acks(w.item(3)) == [M.MAV_MISSION_ACCEPTED]
    assert len(w.ap.fence.items) == 4 and w.ap.fence.polygons()[0][0][0] == pytest.approx(47.3976)
    r = w.send(M.MAVLink_mission_request_list_message(1, 1, M.MAV_MISSION_TYPE_FENCE))
    assert r[0].get_type() == "MISSION_COUNT" and r[0].count == 4
    r = w.send(M.MAVLink_mission_request_int_message(1, 1, 2, M.MAV_MISSION_TYPE_FENCE))
    assert r[0].get_type() == "MISSION_ITEM_INT" and r[0].seq == 2 and r[0].param1 == 4
    r = w.send(M.MAVLink_mission_request_int_message(1, 1, 9, M.MAV_MISSION_TYPE_FENCE))
    assert acks(r) == [M.MAV_MISSION_INVALID_SEQUENCE]
    if flavor == "ardupilot":
        assert w.ap.params["FENCE_TOTAL"] == 6  # 4 vertices + 2, as write_fence sets it
    assert acks(w.send(M.MAVLink_mission_clear_all_message(1, 1, 1))) == [0]
    assert w.ap.fence.items == []


@pytest.mark.parametrize("flavor", ["px4", "ardupilot"])
def test_mock_bad_sequences_get_the_autopilots_answers(flavor: str) -> None:
    w = Wire(flavor)
    # an item without an upload
    r = w.item(0)
    assert acks(r) == [M.MAV_MISSION_ERROR]
    if flavor == "px4":
        assert r[0].get_type() == "STATUSTEXT" and r[0].text.startswith("IGN MISSION_ITEM")
    # an item out of sequence: PX4 ignores it, ArduPilot says INVALID_SEQUENCE and goes on
    w.count(4)
    r = w.item(2)
    assert acks(r) == ([] if flavor == "px4" else [M.MAV_MISSION_INVALID_SEQUENCE])
    assert w.ap.fence.receiving
    # a download is refused while receiving (ArduPilot: DENIED)
    if flavor == "ardupilot":
        r = w.send(M.MAVLink_mission_request_list_message(1, 1, M.MAV_MISSION_TYPE_FENCE))
        assert acks(r) == [M.MAV_MISSION_DENIED]
    # a polygon of 2 vertices: PX4 refuses the item, ArduPilot the complete fence
    w.count(2)
    r = w.item(0, count=2)
    if flavor == "px4":
        assert acks(r) == [M.MAV_MISSION_ERROR]
    else:
        assert acks(r) == []
        r = w.item(1, count=2)
        texts = [m.text for m in r if m.get_type() == "STATUSTEXT"]
        assert texts == ["Invalid vertex count (2)", "Fence validation failed"]
        assert acks(r) == [M.MAV_MISSION_ERROR]
    assert w.ap.fence.items == [] and not w.ap.fence.receiving
    # a local frame is not a fence frame
    w.count(4)
    bad = FenceItem(VERTEX, 1, 1, 4.0, frame=M.MAV_FRAME_LOCAL_NED)
    assert acks(w.send(bad.message(1, 0))) == [M.MAV_MISSION_UNSUPPORTED_FRAME]


@pytest.mark.parametrize("flavor", ["px4", "ardupilot"])
def test_mock_requests_again_then_gives_up(flavor: str) -> None:
    w = Wire(flavor)
    w.count(4)
    w.t = 1.1
    again = w.ap.fence.tick(w.t)
    assert len(again) == 1 and again[0].seq == 0  # the lost request sent again
    w.t = 9.0
    out = w.ap.fence.tick(w.t)
    assert not w.ap.fence.receiving
    if flavor == "ardupilot":
        assert [m.get_type() for m in out] == ["STATUSTEXT", "MISSION_ACK"]
        assert out[1].type == M.MAV_MISSION_OPERATION_CANCELLED
    else:
        assert out == []  # PX4 goes idle without an ACK


# ------------------------------------------------------------------ loopback, DroneLink
async def _ready(fleet: MockFleet, port: int) -> DroneLink:
    link = DroneLink(f"tcp://127.0.0.1:{port}")
    await link.open()
    await link.wait_ready(10)
    return link


@pytest.mark.parametrize("flavor", ["px4", "ardupilot"])
def test_upload_geofence_read_back_equal(flavor: str) -> None:
    async def main() -> None:
        port = free_port_block(1, 10)
        async with MockFleet(
            1, flavor=flavor, transport="tcp", base_port=port, origin=ORIGIN,
            spawn=[(0.0, 0.0)], speed_factor=5, **FAST,
        ) as fleet:  # fmt: skip
            link = await _ready(fleet, port)
            try:
                frame = FleetFrame(*ORIGIN)
                res = await upload_geofence(
                    link, BOX, frame, link.state.origin, flavor, link.flavor
                )
                ap = fleet.vehicles[0]
                assert len(ap.fence.items) == 4 and len(res.readback) == 4
                stored = [(it.x, it.y, round(it.param1)) for it in ap.fence.items]
                assert stored == [(it.lat_e7, it.lon_e7, 4) for it in res.fence.items]
                assert {k: float(ap.params[k]) for k in res.params} == res.params
                assert res.params == pytest.approx(res.fence.params)
                assert any("read back" in line for line in res.lines)
                assert compare_items(res.fence.items, await download_fence(link))[0] == []
                await clear_fence(link)
                assert ap.fence.items == [] and await download_fence(link) == []
            finally:
                await link.close()

    run(main())


def test_bad_upload_raises_with_the_vehicles_answer() -> None:
    async def main() -> None:
        port = free_port_block(1, 10)
        async with MockFleet(
            1, flavor="ardupilot", transport="tcp", base_port=port, origin=ORIGIN,
            spawn=[(0.0, 0.0)], speed_factor=5, **FAST,
        ) as fleet:  # fmt: skip
            link = await _ready(fleet, port)
            try:
                two = [FenceItem.vertex(47.3976, 8.5455, 2), FenceItem.vertex(47.3977, 8.5455, 2)]
                with pytest.raises(FenceError, match="MAV_MISSION_ERROR"):
                    await upload_fence(link, two)
                bad = [FenceItem(VERTEX, 1, 1, 3.0, frame=M.MAV_FRAME_LOCAL_NED)] * 3
                with pytest.raises(FenceError, match="UNSUPPORTED_FRAME"):
                    await upload_fence(link, bad)
                assert fleet.vehicles[0].fence.items == []
            finally:
                await link.close()

    run(main())


def test_upload_survives_lost_requests() -> None:
    async def main() -> None:
        port = free_port_block(1, 10)
        faults = {"sysid": {1: {"loss_out": 0.3, "loss_in": 0.3}}}
        async with MockFleet(
            1, flavor="px4", transport="udp", base_port=port, origin=ORIGIN, faults=faults,
            spawn=[(0.0, 0.0)], speed_factor=2, seed=3, **FAST,
        ) as fleet:  # fmt: skip
            async with DroneLink(f"udpin://127.0.0.1:{port}") as link:
                await link.wait_ready(20)
                items = vehicle_fence(
                    BOX, FleetFrame(*ORIGIN), link.state.origin, "px4", Flavor.PX4
                ).items
                await upload_fence(link, items, item_timeout=0.5, retries=8, timeout=30)
                assert len(fleet.vehicles[0].fence.items) == 4

    run(main())


# ------------------------------------------------------------------ enforcement by the vehicle
async def _fly_out(flavor: str, on_breach: str) -> tuple[Any, list[Any], list[str]]:
    """Fence uploaded, vehicle flying north at 3 m/s in OFFBOARD / GUIDED toward the wall 6 m
    north; the link dies 2 m before the wall.  Returns the vehicle, the truth trace after the
    link died and the STATUSTEXTs the vehicle sent from its physics steps."""
    port = free_port_block(1, 10)
    async with MockFleet(
        1, flavor=flavor, transport="tcp", base_port=port, origin=ORIGIN,
        spawn=[(0.0, 0.0)], speed_factor=4, **FAST,
    ) as fleet:  # fmt: skip
        ap = fleet.vehicles[0]
        texts: list[str] = []  # what the vehicle says, sent into the dead link or not
        step = ap.step

        def recording_step(dt: float, now: float) -> list:
            out = step(dt, now)
            texts.extend(m.text for m in out if m.get_type() == "STATUSTEXT")
            return out

        ap.step = recording_step  # type: ignore[method-assign]
        link = await _ready(fleet, port)
        try:
            fence = Geofence(min=BOX.min, max=BOX.max, on_breach=on_breach)  # type: ignore[arg-type]
            await upload_geofence(link, fence, FleetFrame(*ORIGIN), link.state.origin,
                                  flavor, link.flavor)  # fmt: skip
            await _takeoff_offboard(link, flavor)
            await fleet.wait_for(lambda: ap.truth()[0] > 4.0, timeout=10)
            now = fleet.now()
            fleet.faults(0).outage(now, now + 1000.0)  # the ground link is gone, both ways
            trace = []
            end = now + 12.0
            while fleet.now() < end:
                trace.append((fleet.now(), ap.mode, ap.truth()))
                await fleet.sleep(0.05)
            assert not link.alive
            return ap, trace, texts
        finally:
            await link.close()


async def _takeoff_offboard(link: DroneLink, flavor: str) -> None:
    """Arm, take off to 3 m, then OFFBOARD / GUIDED at 3 m/s north (velocity setpoints)."""
    if flavor == "ardupilot":
        assert (await link.set_mode("guided")).ok
    assert (await link.arm()).ok
    assert (await link.takeoff(3.0)).ok
    await link.wait_until(lambda s: s.position[2] < -2.7, 20.0, "takeoff")
    loop = asyncio.get_running_loop()

    async def stream() -> None:
        while True:
            msg = M.MAVLink_set_position_target_local_ned_message(
                link.boot_ms(), link.system_id or 1, 1, M.MAV_FRAME_LOCAL_NED, VEL_ONLY,
                0, 0, 0, 3.0, 0, 0, 0, 0, 0, 0, 0,
            )  # fmt: skip
            link.conn.send(msg)
            await asyncio.sleep(0.02)

    link._tasks.append(loop.create_task(stream()))  # stopped by link.close()
    await asyncio.sleep(0.3)
    if flavor == "px4":
        assert (await link.set_mode("offboard")).ok


@pytest.mark.parametrize(
    ("flavor", "mode", "text"),
    [
        ("px4", "AUTO.LOITER", "Geofence: approaching or outside geofence"),
        ("ardupilot", "BRAKE", "Polygon fence breached"),
    ],
)
def test_vehicle_holds_by_itself_after_the_link_is_gone(flavor: str, mode: str, text: str) -> None:
    ap, trace, texts = run(_fly_out(flavor, "hold"), timeout=90)
    modes = [m for _, m, _ in trace]
    assert modes[0] == ("OFFBOARD" if flavor == "px4" else "GUIDED")
    assert ap.mode == mode and ap.armed
    i = modes.index(mode)
    north_at_action = trace[i][2][0]
    assert 6.0 <= north_at_action < 7.5, north_at_action  # within a check period of the wall
    final = trace[-1][2]
    assert math.hypot(*final[3:6]) < 0.2  # stopped and holding (ground truth)
    # braked from 3 m/s just outside the wall, at its altitude
    assert north_at_action < final[0] < north_at_action + 4.0 and abs(final[2] + 3.0) < 0.6, final
    assert text in [t.strip() for t in texts]
    if flavor == "px4":
        assert "Failsafe activated" in [t.strip() for t in texts]


def test_ardupilot_lands_when_told_to() -> None:
    ap, trace, _ = run(_fly_out("ardupilot", "land"), timeout=90)
    assert "LAND" in [m for _, m, _ in trace]
    assert trace[-1][2][2] > trace[0][2][2] + 1.0  # coming down (ground truth)


def test_px4_ceiling_enforced_in_offboard() -> None:
    """A climb through GF_MAX_VER_DIST in OFFBOARD: Hold, "exceeding maximum altitude"."""
    w = Wire("px4")
    ap = w.ap
    ap.params["GF_MAX_VER_DIST"] = 10.0
    ap.params["GF_ACTION"] = 2
    ap.physics.reset((0.0, 0.0, -9.0))
    ap.setpoint_time = 0.0
    ap.armed = True
    ap.set_mode("OFFBOARD")
    out: list = []
    ap.behaviour.fence_step(0.0, out)
    assert out == [] and ap.mode == "OFFBOARD"
    ap.physics.reset((0.0, 0.0, -10.5))
    ap.behaviour.fence_step(0.3, out)
    assert ap.mode == "AUTO.LOITER"
    assert [m.text.strip() for m in out] == [
        "Geofence: exceeding maximum altitude above Home",
        "Failsafe activated",
    ]
