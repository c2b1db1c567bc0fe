"""gcs_bezier.link against sitl_mock over loopback: URLs, transports, readiness, confirmed
arming and mode changes (PX4 and ArduPilot flavors), sender filtering, retries, signing."""

from __future__ import annotations

import asyncio
import math
import os
import socket
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import pytest
from mock_ground import IDEAL_FAST
from pymavlink.dialects.v20 import common as mavlink

from gcs_bezier.link import (
    TYPE_MASK_PVA,
    TYPE_MASK_PVA_YAW,
    DroneLink,
    Flavor,
    LinkError,
    LinkTimeout,
    LinkURL,
    MavConnection,
    decode_mode,
    mode_spec,
    parse_signing_key,
    parse_url,
)
from sitl_mock import MockFleet, free_port_block

M = mavlink
ROOT = Path(__file__).resolve().parents[1]
KEY = bytes(range(32))
OTHER_KEY = bytes(range(1, 33))


def run(coro: Any, timeout: float = 20.0) -> Any:
    """Run a coroutine with a hard wall-clock bound."""
    return asyncio.run(asyncio.wait_for(coro, timeout))


class Streamer:
    """Sends a fixed setpoint at ``rate`` Hz (sim) from a task while in the ``with`` block."""

    def __init__(self, link: DroneLink, fleet: MockFleet, pos: tuple[float, float, float]):
        self.link, self.fleet, self.pos = link, fleet, pos
        self.task: asyncio.Task[None] | None = None

    async def _run(self, rate: float) -> None:
        while True:
            self.link.send_setpoint_local_ned(self.link.boot_ms(), self.pos, (0, 0, 0), (0, 0, 0))
            await self.fleet.sleep(1.0 / rate)

    async def __aenter__(self) -> Streamer:
        self.task = asyncio.create_task(self._run(20.0))
        return self

    async def __aexit__(self, *exc: object) -> None:
        assert self.task is not None
        self.task.cancel()
        try:
            await self.task
        except asyncio.CancelledError:
            pass


# ---------------------------------------------------------------------- URLs, flavor, pure
@pytest.mark.parametrize(
    "url, expected",
    [
        ("udpin://0.0.0.0:14540", LinkURL("udpin", "0.0.0.0", 14540)),
        ("udpout://127.0.0.1:14550", LinkURL("udpout", "127.0.0.1", 14550)),
        ("tcp://127.0.0.1:5760", LinkURL("tcp", "127.0.0.1", 5760)),
        ("tcpout://127.0.0.1:5770", LinkURL("tcp", "127.0.0.1", 5770)),
        ("UDPIN://[::1]:14540", LinkURL("udpin", "::1", 14540)),
        ("serial:///dev/ttyUSB0:921600", LinkURL("serial", device="/dev/ttyUSB0", baud=921600)),
        ("serial:///dev/ttyACM0", LinkURL("serial", device="/dev/ttyACM0", baud=57600)),
    ],
)
def test_parse_url(url: str, expected: LinkURL) -> None:
    assert parse_url(url) == expected
    assert parse_url(str(expected)) == expected


@pytest.mark.parametrize(
    "copied, meant",
    [
        ("udpin:127.0.0.1:14540", "udpin://127.0.0.1:14540"),  # what the mock prints for pymavlink
        ("udp:127.0.0.1:14540", "udpin://127.0.0.1:14540"),  # pymavlink's udp listens
        ("tcp:127.0.0.1:5760", "tcp://127.0.0.1:5760"),
        ("udp://:14541", "udpin://0.0.0.0:14541"),  # MAVSDK's listen form
        ("/dev/ttyUSB0,115200", "serial:///dev/ttyUSB0:115200"),
    ],
)
def test_urls_copied_from_other_tools_get_a_suggestion(copied: str, meant: str) -> None:
    with pytest.raises(LinkError, match="did you mean") as e:
        parse_url(copied)
    assert repr(meant) in str(e.value) and "\n" not in str(e.value)
    parse_url(meant)  # and the suggestion is a URL that parses


@pytest.mark.parametrize(
    "url, words",
    [
        ("http://127.0.0.1:80", "unknown link URL scheme"),
        ("udp:127.0.0.1:14540", "expected SCHEME://"),
        ("udpin://127.0.0.1", "missing port"),
        ("udpin://127.0.0.1:abc", "bad port"),
        ("tcp://127.0.0.1:0", "out of range"),
        ("tcp://127.0.0.1:70000", "out of range"),
        ("udpout://:14540", "bad host"),
        ("serial:///dev/ttyUSB0:fast", "bad baud"),
        ("serial://", "missing serial device"),
    ],
)
def test_parse_url_errors_are_one_line(url: str, words: str) -> None:
    with pytest.raises(LinkError) as e:
        parse_url(url)
    assert words in str(e.value) and "\n" not in str(e.value)


def test_flavor_mode_encodings() -> None:
    off = mode_spec(Flavor.PX4, "offboard")
    assert off.name == "OFFBOARD" and off.command_params() == (1.0, 6.0, 0.0)
    assert off.matches(1, 6 << 16) and not off.matches(0, 6 << 16)
    hold = mode_spec(Flavor.PX4, "hold")
    assert hold.command_params() == (1.0, 4.0, 3.0)
    assert hold.matches(29, 0x03040000) and not hold.matches(29, 0x06040000)  # LOITER, not LAND
    assert mode_spec(Flavor.PX4, "land").command_params() == (1.0, 4.0, 6.0)
    assert mode_spec(Flavor.ARDUPILOT, "guided").command_params() == (1.0, 4.0, 0.0)
    assert mode_spec(Flavor.ARDUPILOT, "offboard").name == "GUIDED"
    # BRAKE: LOITER needs RC (without it ArduCopter sinks to the ground)
    assert mode_spec(Flavor.ARDUPILOT, "hold").command_params()[1] == 17.0
    assert mode_spec(Flavor.ARDUPILOT, "land").matches(81, 9)
    assert decode_mode(Flavor.PX4, 157, 0x03040000) == "AUTO.LOITER"
    assert decode_mode(Flavor.PX4, 1, 6 << 16) == "OFFBOARD"
    assert decode_mode(Flavor.ARDUPILOT, 89, 4) == "GUIDED"
    with pytest.raises(ValueError):
        mode_spec(Flavor.ARDUPILOT, "takeoff")
    with pytest.raises(ValueError):
        mode_spec(Flavor.GENERIC, "hold")


def test_signing_key_forms_and_setpoint_validation() -> None:
    assert parse_signing_key(KEY) == KEY
    assert parse_signing_key(KEY.hex()) == KEY
    assert len(parse_signing_key("a passphrase")) == 32
    with pytest.raises(LinkError, match="32 bytes"):
        parse_signing_key(b"short")
    assert (TYPE_MASK_PVA, TYPE_MASK_PVA_YAW) == (3072, 2048)
    link = DroneLink("udpout://127.0.0.1:9")  # never opened: validation comes first
    with pytest.raises(ValueError, match="finite"):
        link.send_setpoint_local_ned(0, (0, 0, math.nan), (0, 0, 0), (0, 0, 0))
    with pytest.raises(ValueError, match="3 components"):
        link.send_setpoint_local_ned(0, (0, 0), (0, 0, 0), (0, 0, 0))


def test_link_imports_no_planning_and_no_mock() -> None:
    code = (
        "import importlib, pkgutil, sys, gcs_bezier.link as L\n"
        "for m in pkgutil.iter_modules(L.__path__):\n"
        "    importlib.import_module(L.__name__ + '.' + m.name)\n"
        "bad = [m for m in sys.modules if m.startswith(('sitl_mock', 'gcs_bezier.planner',"
        " 'gcs_bezier.plan', 'gcs_bezier.mission'))]\n"
        "print(bad)"
    )
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT,
                       env={**os.environ}, timeout=30)  # fmt: skip
    assert r.returncode == 0 and r.stdout.strip() == "[]", r


# ---------------------------------------------------------------------- transports
def test_port_in_use_and_refused_connection_are_link_errors() -> None:
    async def main() -> None:
        port = free_port_block(1)
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as other_program:
            other_program.bind(("127.0.0.1", port))
            with pytest.raises(LinkError, match="in use") as e:
                async with DroneLink(f"udpin://127.0.0.1:{port}"):
                    pass
            assert "\n" not in str(e.value)
        async with DroneLink(f"udpin://127.0.0.1:{port}"):  # ours: shared, with system ids
            with pytest.raises(LinkError, match="each their system_id"):
                async with DroneLink(f"udpin://127.0.0.1:{port}"):
                    pass
        with pytest.raises(LinkError, match="refused"):
            async with DroneLink(f"tcp://127.0.0.1:{free_port_block(1)}"):
                pass

    run(main())


def test_serial_needs_pyserial(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setitem(sys.modules, "serial", None)  # as if pyserial were not installed

    async def main() -> None:
        with pytest.raises(LinkError, match="pyserial"):
            async with DroneLink("serial:///dev/ttyUSB0:57600"):
                pass

    run(main())


@pytest.mark.skipif(os.name != "posix", reason="a pseudo-terminal stands in for the radio")
def test_serial_never_sends_half_a_frame() -> None:
    """Frames sent faster than the device takes them (a pseudo-terminal nobody reads yet, its
    buffer full): each frame is on the wire whole or not at all; what was taken all arrives,
    in order, and parses without one bad byte."""
    import tty

    master, slave = os.openpty()
    tty.setraw(master)
    os.set_blocking(master, False)
    path = os.ttyname(slave)

    async def main() -> tuple[int, int, bytes]:
        conn = MavConnection(f"serial://{path}:115200", peer_system=1)
        await conn.open()
        taken = 0
        for i in range(400):  # 400 x 53 bytes, far more than a pty buffers
            msg = mavlink.MAVLink_set_position_target_local_ned_message(
                i, 1, 1, 1, 0x0DF8, float(i), 0, 0, 0, 0, 0, 0, 0, 0, 0, 0
            )
            taken += conn.send(msg)
        dropped = conn.transport.tx_errors
        received = bytearray()
        quiet = 0
        while quiet < 20:  # the reader drains the radio; the tail and the backlog follow
            try:
                chunk = os.read(master, 65536)
            except BlockingIOError:
                chunk = b""
            received += chunk
            quiet = 0 if chunk else quiet + 1
            await asyncio.sleep(0.005)
        await conn.close()
        return taken, dropped, bytes(received)

    try:
        taken, dropped, received = asyncio.run(asyncio.wait_for(main(), 20.0))
    finally:
        os.close(master)
        os.close(slave)
    assert dropped > 0, "the device never filled up: nothing was tested"
    parser = mavlink.MAVLink(None)
    parser.robust_parsing = True
    msgs = parser.parse_buffer(received) or []
    bad = [m for m in msgs if m.get_msgId() == mavlink.MAVLINK_MSG_ID_BAD_DATA]
    good = [m for m in msgs if m.get_type() == "SET_POSITION_TARGET_LOCAL_NED"]
    assert not bad and parser.buf_len() == 0
    assert len(good) == taken and taken + dropped == 400
    xs = [m.x for m in good]
    assert xs == sorted(xs)  # in order; the dropped ones simply missing


# ---------------------------------------------------------------------- PX4 flavor
def test_px4_ready_offboard_arm_needs_stream_then_climbs() -> None:
    async def main() -> None:
        port = free_port_block(1)
        async with MockFleet(1, speed_factor=10, base_port=port, **IDEAL_FAST) as fleet:
            ap = fleet.vehicles[0]
            async with DroneLink(f"udpin://127.0.0.1:{port}") as link:
                await link.wait_ready(5)
                s = link.state
                assert link.flavor is Flavor.PX4 and link.system_id == 1
                assert s.position is not None and abs(s.position[2]) < 0.1
                # both are requested at once; whichever answer comes first gives the origin
                assert s.origin is not None
                assert s.origin_source in ("GPS_GLOBAL_ORIGIN", "HOME_POSITION")
                assert math.dist(s.origin[:2], ap.local_origin[:2]) < 1e-6
                assert abs(s.origin[2] - ap.local_origin[2]) < 0.01
                assert s.mode == "AUTO.LOITER" and not s.armed and link.alive
                assert all(r.accepted for r in link.rate_results.values()), link.rate_results

                res = await link.set_mode("offboard")  # accepted while disarmed, no stream
                assert res.ok and res.confirmed and link.state.mode == "OFFBOARD"
                res = await link.arm()
                assert not res.ok and res.ack is not None
                assert res.ack.name == "TEMPORARILY_REJECTED"
                assert "Resolve system health failures" in res.detail  # PX4 v1.16's text
                await fleet.sleep(1.0)
                assert not link.state.armed and not ap.armed

                async with Streamer(link, fleet, (0.0, 0.0, -2.0)):
                    await fleet.sleep(1.0)
                    res = await link.arm()
                    assert res.ok, res
                    assert link.state.armed and ap.armed
                    await link.wait_until(lambda st: st.position[2] < -1.5, 3.0, "climb")
                    assert link.state.mode == "OFFBOARD"

                # the mock reads type_mask 3072 as p + v + a without yaw, 2048 with yaw
                link.send_setpoint_local_ned(
                    link.boot_ms(), (1.0, 2.0, -2.5), (0.1, 0.2, -0.3), (0.01, 0.02, 0.03)
                )
                await fleet.sleep(0.02)
                t = ap.current_target()
                assert t.position == pytest.approx((1.0, 2.0, -2.5))
                assert t.velocity == pytest.approx((0.1, 0.2, -0.3))
                assert t.acceleration == pytest.approx((0.01, 0.02, 0.03))
                assert math.isnan(t.yaw) and math.isnan(t.yaw_rate)
                link.send_setpoint_local_ned(
                    link.boot_ms(), (1.0, 2.0, -2.5), (0, 0, 0), (0, 0, 0), yaw=0.5
                )
                await fleet.sleep(0.02)
                t = ap.current_target()
                assert t.yaw == pytest.approx(0.5) and math.isnan(t.yaw_rate)

    run(main())


def test_px4_flying_offboard_switch_without_stream_is_not_confirmed() -> None:
    async def main() -> None:
        port = free_port_block(1)
        async with MockFleet(1, speed_factor=10, base_port=port, **IDEAL_FAST):
            async with DroneLink(f"udpin://127.0.0.1:{port}", confirm_timeout=1.0) as link:
                await link.wait_ready(5)
                assert (await link.arm()).ok  # in AUTO.LOITER: no stream needed
                res = await link.takeoff(3.0)
                assert res.ok, res
                await link.wait_until(lambda st: st.position[2] < -2.0, 5.0, "takeoff")
                res = await link.set_mode("offboard")
                assert res.ack is not None and res.ack.accepted  # the ACK says yes...
                assert not res.ok and not res.confirmed  # ...HEARTBEAT says no
                assert "not confirmed" in res.detail
                assert link.state.mode.startswith("AUTO.") and link.state.armed
                res = await link.land()
                assert res.ok and link.state.mode == "AUTO.LAND"
                await link.wait_until(lambda st: not st.armed, 5.0, "landed and disarmed")

    run(main())


# ---------------------------------------------------------------------- ArduPilot flavor
def test_ardupilot_tcp_silent_until_asked_then_guided_takeoff() -> None:
    async def main() -> None:
        port = free_port_block(2, 10)
        fleet = MockFleet(2, flavor="ardupilot", transport="tcp", base_port=port,
                          speed_factor=10, **IDEAL_FAST)  # fmt: skip
        async with fleet:
            a = DroneLink(f"tcp://127.0.0.1:{port}", auto_rates=False)
            b = DroneLink(f"tcp://127.0.0.1:{port + 10}", auto_rates=False)
            async with a, b:
                await a.wait_heartbeat(3)
                await b.wait_heartbeat(3)
                await fleet.sleep(2.0)  # estimate settled long ago: still no stream
                assert a.flavor is Flavor.ARDUPILOT and a.state.mode == "STABILIZE"
                assert a.state.position is None
                # TIMESYNC: the answers to the link's own requests; GPS_GLOBAL_ORIGIN and
                # HOME_POSITION: sent once, unrequested, when the EKF origin is set (how soon
                # after the heartbeat depends on how busy the machine is); none a stream
                once = {"GPS_GLOBAL_ORIGIN", "HOME_POSITION"}
                assert set(a.state.rates.counts) <= {"HEARTBEAT", "STATUSTEXT", "TIMESYNC", *once}
                assert all(a.state.rates.counts.get(k, 0) <= 1 for k in once)

                results = await a.request_rates()
                assert results and all(r.accepted for r in results.values())
                b.request_data_streams()  # the legacy way, no ACK
                await a.wait_ready(5)
                await b.wait_ready(5)
                assert b.used_data_streams and b.state.position is not None
                assert a.state.rates.counts.get("LOCAL_POSITION_NED", 0) > 0

                res = await a.set_mode("guided")
                assert res.ok and a.state.mode == "GUIDED"
                res = await a.arm()
                assert res.ok, res
                res = await a.takeoff(2.5)
                assert res.ok, res
                await a.wait_until(lambda st: st.position[2] < -2.0, 5.0, "climb")
                assert fleet.truth()[0].down < -2.0
                assert b.state.position[2] == pytest.approx(0.0, abs=0.05)  # b untouched

    run(main(), timeout=30)


# ---------------------------------------------------------------------- sender filtering
def _frame(sysid: int, compid: int, msg: Any, seq: int = 0) -> bytes:
    mav = M.MAVLink(None, srcSystem=sysid, srcComponent=compid)
    mav.seq = seq
    return msg.pack(mav)


def test_first_autopilot_heard_wins_other_senders_ignored() -> None:
    async def main() -> None:
        port = free_port_block(1)
        inject = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        inject.bind(("127.0.0.1", 0))
        dest = ("127.0.0.1", port)
        try:
            async with DroneLink(f"udpin://127.0.0.1:{port}") as link:
                gcs_hb = M.MAVLink_heartbeat_message(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID,
                                                     0, 0, 4, 3)  # fmt: skip
                inject.sendto(_frame(200, 190, gcs_hb), dest)  # another ground station
                pos = M.MAVLink_local_position_ned_message(0, 99.0, 99.0, -99.0, 0, 0, 0)
                inject.sendto(_frame(7, 1, pos), dest)  # telemetry before any HEARTBEAT
                await asyncio.sleep(0.1)
                assert link.system_id is None and link.stats["unlocked"] == 2

                async with MockFleet(1, speed_factor=10, base_port=port, **IDEAL_FAST) as fleet:
                    await link.wait_ready(5)
                    assert link.system_id == 1
                    armed_hb = M.MAVLink_heartbeat_message(
                        M.MAV_TYPE_QUADROTOR, M.MAV_AUTOPILOT_PX4, 157, 6 << 16, 4, 3
                    )
                    for k in range(5):
                        inject.sendto(_frame(7, 1, armed_hb, k), dest)
                        inject.sendto(_frame(7, 1, pos, k), dest)
                    inject.sendto(_frame(1, 154, armed_hb), dest)  # a gimbal of system 1
                    ack = M.MAVLink_command_ack_message(400, 0, 0, 0, 42, 190)
                    inject.sendto(_frame(1, 1, ack), dest)  # for another ground station
                    await fleet.sleep(1.0)
                    st = link.stats
                    assert st["foreign"] >= 10
                    assert st["other_component"] == 1 and st["not_for_us"] == 1
                    assert not link.state.armed and link.state.mode == "AUTO.LOITER"
                    assert abs(link.state.position[0]) < 0.5
                    # the injected datagrams did not steal the reply address
                    res = await link.request_message(M.MAVLINK_MSG_ID_HOME_POSITION)
                    assert res.accepted
        finally:
            inject.close()

    run(main())


def test_configured_system_id_ignores_the_others() -> None:
    async def main() -> None:
        port = free_port_block(2)
        async with MockFleet(2, speed_factor=10, base_port=port, **IDEAL_FAST):
            async with DroneLink(f"udpin://127.0.0.1:{port}", system_id=2) as wrong, \
                    DroneLink(f"udpin://127.0.0.1:{port + 1}", system_id=2) as right:  # fmt: skip
                await right.wait_ready(5)
                with pytest.raises(LinkTimeout, match="HEARTBEAT"):
                    await wrong.wait_heartbeat(0.5)
                assert wrong.stats["foreign"] > 10 and wrong.stats["rx_msgs"] == 0

    run(main())


# ---------------------------------------------------------------------- commands
def test_commands_retry_through_loss_and_time_out_in_an_outage() -> None:
    async def main() -> None:
        port = free_port_block(1)
        async with MockFleet(1, speed_factor=10, base_port=port, **IDEAL_FAST) as fleet:
            # auto_rates off: no background request shares the counters (PX4 streams anyway)
            async with DroneLink(f"udpin://127.0.0.1:{port}", auto_rates=False) as link:
                await link.wait_ready(5)
                before = link.stats["command_retries"]
                fleet.faults(0).loss_in = 0.4  # 40% of ground-to-vehicle messages lost
                results = [
                    await link.command_long(
                        M.MAV_CMD_REQUEST_MESSAGE,
                        M.MAVLINK_MSG_ID_HEARTBEAT,
                        timeout=0.1,
                        retries=12,
                    )  # fmt: skip
                    for _ in range(20)
                ]
                assert all(r.accepted for r in results), [str(r) for r in results]
                assert sum(r.attempts for r in results) > 20
                assert link.stats["command_retries"] - before == sum(
                    r.attempts - 1 for r in results
                )
                assert fleet.stats(0)["dropped_in"] > 0

                fleet.faults(0).loss_in = 0.0
                fleet.faults(0).outage(fleet.now(), fleet.now() + 1000)
                res = await link.command_long(M.MAV_CMD_REQUEST_MESSAGE, 0, timeout=0.05,
                                              retries=2)  # fmt: skip
                assert res.timed_out and res.name == "TIMEOUT" and res.attempts == 3
                assert not link.alive or link.state.heartbeat_age() > 0.1

    run(main())


# ---------------------------------------------------------------------- signing
class FakeVehicle:
    """A vehicle made of a MavConnection: HEARTBEAT + LOCAL_POSITION_NED every 20 ms."""

    def __init__(self, port: int, key: bytes | None) -> None:
        self.conn = MavConnection(
            f"udpout://127.0.0.1:{port}",
            system_id=1,
            component_id=1,
            peer_system=254,  # the ground (GROUND_SYSTEM_ID)
            peer_component=None,
            signing_key=key,
        )
        self.heard: list[Any] = []
        self.conn.add_handler(self.heard.append)
        self.task: asyncio.Task[None] | None = None

    async def _run(self) -> None:
        hb = M.MAVLink_heartbeat_message(M.MAV_TYPE_QUADROTOR, M.MAV_AUTOPILOT_PX4, 29,
                                         0x03040000, 3, 3)  # fmt: skip
        pos = M.MAVLink_local_position_ned_message(0, 1.0, 2.0, -3.0, 0, 0, 0)
        while True:
            self.conn.send(hb)
            self.conn.send(pos)
            await asyncio.sleep(0.02)

    async def __aenter__(self) -> FakeVehicle:
        await self.conn.open()
        self.task = asyncio.create_task(self._run())
        return self

    async def __aexit__(self, *exc: object) -> None:
        assert self.task is not None
        self.task.cancel()
        try:
            await self.task
        except asyncio.CancelledError:
            pass
        await self.conn.close()


@pytest.mark.parametrize(
    "vehicle_key, allow_unsigned, accepted, counter",
    [
        (KEY, False, True, None),
        (None, False, False, "unsigned_dropped"),
        (OTHER_KEY, False, False, "bad_signature"),
        (None, True, True, None),
        (OTHER_KEY, True, False, "bad_signature"),  # allow_unsigned never lets a bad one in
    ],
    ids=["signed", "unsigned", "wrong-key", "unsigned-allowed", "wrong-key-allowed"],
)
def test_signing_between_two_own_connections(
    vehicle_key: bytes | None, allow_unsigned: bool, accepted: bool, counter: str | None
) -> None:
    async def main() -> None:
        port = free_port_block(1)
        ground = DroneLink(f"udpin://127.0.0.1:{port}", signing_key=KEY,
                           allow_unsigned=allow_unsigned, auto_rates=False)  # fmt: skip
        async with ground, FakeVehicle(port, vehicle_key) as vehicle:
            if accepted:
                await ground.wait_until(lambda s: s.position is not None, 3.0, "position")
                assert ground.state.position == (1.0, 2.0, -3.0)
                assert ground.system_id == 1 and ground.flavor is Flavor.PX4
                if not vehicle.heard:  # the ground greets as soon as it hears the vehicle
                    await vehicle.conn.wait_message(lambda m: m.get_type() == "HEARTBEAT", 3.0)
            else:
                with pytest.raises(LinkTimeout):
                    await ground.wait_heartbeat(0.5)
                assert ground.stats["rx_msgs"] == 0 and ground.state.position is None
                assert ground.stats[counter] > 10
            if vehicle_key == KEY:  # the vehicle checked the ground's signatures too
                assert vehicle.heard and all(m.get_signed() for m in vehicle.heard)
                assert vehicle.conn.stats["bad_signature"] == 0

    run(main())


def test_signed_ground_flies_the_mock_only_when_unsigned_replies_are_allowed() -> None:
    # sitl_mock does not sign (nor check signatures): its unsigned telemetry is dropped by a
    # signing ground station unless allow_unsigned, and our signed commands still work on it.
    async def main() -> None:
        port = free_port_block(2)
        async with MockFleet(2, speed_factor=10, base_port=port, **IDEAL_FAST) as fleet:
            strict = DroneLink(f"udpin://127.0.0.1:{port}", signing_key=KEY)
            lax = DroneLink(f"udpin://127.0.0.1:{port + 1}", signing_key=KEY, allow_unsigned=True)
            async with strict, lax:
                with pytest.raises(LinkTimeout, match="not ready"):
                    await strict.wait_ready(0.5)
                assert strict.stats["unsigned_dropped"] > 10
                await lax.wait_ready(5)
                assert (await lax.arm()).ok and fleet.vehicles[1].armed
                assert not fleet.vehicles[0].armed

    run(main())


def test_wait_ready_timeout_names_what_is_missing() -> None:
    async def main() -> None:
        port = free_port_block(1)
        t0 = time.monotonic()
        async with DroneLink(f"udpin://127.0.0.1:{port}") as link:
            with pytest.raises(LinkTimeout) as e:
                await link.wait_ready(0.3)
        assert "no HEARTBEAT" in str(e.value) and "origin" in str(e.value)
        assert time.monotonic() - t0 < 2.0

    run(main())


def test_tcp_link_reconnects_when_the_server_comes_back() -> None:
    async def main() -> None:
        port = free_port_block(1, 10)
        kw: dict[str, Any] = dict(flavor="ardupilot", transport="tcp", base_port=port,
                                  speed_factor=10, **IDEAL_FAST)  # fmt: skip
        link = DroneLink(f"tcp://127.0.0.1:{port}")
        try:
            async with MockFleet(1, **kw):
                await link.open()
                await link.wait_heartbeat(3)
            n = link.state.heartbeats
            await asyncio.sleep(0.3)  # the server is gone
            assert not link.conn.connected
            async with MockFleet(1, **kw):
                await link.wait_until(lambda s: s.heartbeats > n + 2, 3.0, "heartbeats again")
                assert link.conn.connected and link.conn.transport.reconnects == 1
        finally:
            await link.close()

    run(main())


# ---------------------------------------------------------------------- parameters
@pytest.mark.parametrize("flavor", ["px4", "ardupilot"])
def test_read_param_floats_and_integers_as_each_flavor_encodes_them(flavor: str) -> None:
    """PARAM_REQUEST_READ by name: a float parameter, an integer one (PX4 sends its bits in
    the float field, ArduPilot a cast) and an unknown name (no answer: LinkTimeout)."""
    px4 = flavor == "px4"
    names = ("COM_OF_LOSS_T", "MAV_SYS_ID") if px4 else ("GUID_TIMEOUT", "MAV_SYSID")

    async def main() -> None:
        port = free_port_block(2, 10)
        kw: dict[str, Any] = {} if px4 else {"flavor": "ardupilot", "transport": "tcp"}
        async with MockFleet(2, base_port=port, speed_factor=10, **kw, **IDEAL_FAST) as fleet:
            ap = fleet.vehicles[1]
            ap.params[names[0]] = 2.5
            url = f"udpin://127.0.0.1:{port + 1}" if px4 else f"tcp://127.0.0.1:{port + 10}"
            async with DroneLink(url) as link:
                await link.wait_heartbeat(3)
                assert await link.read_param(names[0]) == pytest.approx(2.5)
                assert await link.read_param(names[1]) == 2.0  # vehicle 1 is system 2
                with pytest.raises(LinkTimeout):
                    await link.read_param("NO_SUCH_PARAM", timeout=0.1, retries=1)

    run(main())


def test_timesync_places_measurements_without_the_network_delay() -> None:
    """80 ms of latency each way on the vehicle's link: a LOCAL_POSITION_NED is read 80 ms
    after the vehicle measured it; the link's TIMESYNC exchanges (one per HEARTBEAT) say so,
    where the minimum filter alone would take it for fresh."""

    async def main() -> None:
        port = free_port_block(1)
        faults = {"all": {"latency": 0.08}}
        async with MockFleet(1, base_port=port, faults=faults, **IDEAL_FAST):
            async with DroneLink(f"udpin://127.0.0.1:{port}") as link:
                await link.wait_ready(5)
                clock = link.state.boot_clock
                while clock.best_rtt is None:
                    await asyncio.sleep(0.05)
                await asyncio.sleep(0.1)  # positions received after the exchange
                assert clock.best_rtt == pytest.approx(0.16, abs=0.03)
                st = link.state
                assert st.position_time is not None and st.position_measured is not None
                delay = st.position_time - st.position_measured
                assert delay == pytest.approx(0.08, abs=0.02)

    run(main(), timeout=20.0)


def test_ardupilot_takeoff_confirmed_with_the_recorded_spool_up_at_real_time() -> None:
    """Real time and the recorded NAV_TAKEOFF timing (landed state TAKEOFF 3.35 s after the
    ACK): the takeoff is confirmed, not given up after the 3 s other confirmations wait."""

    async def main() -> None:
        port = free_port_block(1, 10)
        fleet = MockFleet(1, flavor="ardupilot", transport="tcp", base_port=port,
                          speed_factor=1, estimate_delay=0.2, model="ideal")  # fmt: skip
        async with fleet:
            link = DroneLink(f"tcp://127.0.0.1:{port}", clock_rate=1.0)
            async with link:
                await link.wait_ready(5)
                assert (await link.set_mode("guided")).ok
                assert (await link.arm()).ok
                t0 = time.monotonic()
                res = await link.takeoff(2.5)
                assert res.ok, res
                assert time.monotonic() - t0 > link.confirm_timeout  # it did need the longer wait

    run(main(), timeout=30)


def test_confirmations_wait_in_the_vehicle_s_seconds_when_it_runs_slow() -> None:
    """A simulator slowed to 0.2 of real time sends its 1 Hz HEARTBEAT every 5 wall s: a 3 s
    confirmation would always time out (seen flying 50 mock drones at 0.2)."""
    assert DroneLink("udpout://127.0.0.1:9", clock_rate=0.2).confirm_timeout == pytest.approx(15.0)
    assert DroneLink("udpout://127.0.0.1:9", clock_rate=4.0).confirm_timeout == 3.0


def _dropping(ap: Any, drop: Any) -> None:
    """Make mock vehicle ``ap`` leave out of its replies every message ``drop(msg, reply)``
    names (a lossy link that loses exactly those)."""
    handle = ap.handle
    ap.handle = lambda msg, now: [r for r in handle(msg, now) if not drop(msg, r)]


def _takeoff_ack(msg: Any, reply: Any) -> bool:
    return reply.get_type() == "COMMAND_ACK" and reply.command == mavlink.MAV_CMD_NAV_TAKEOFF


def test_a_takeoff_whose_acks_are_all_lost_is_confirmed_by_telemetry() -> None:
    """Every COMMAND_ACK of NAV_TAKEOFF lost (at 10% loss both ways, all four attempts' were
    once, in CI): the climb the telemetry shows is the answer."""

    async def main() -> None:
        port = free_port_block(1)
        async with MockFleet(1, speed_factor=10, base_port=port, **IDEAL_FAST) as fleet:
            _dropping(fleet.vehicles[0], _takeoff_ack)
            async with DroneLink(f"udpin://127.0.0.1:{port}", command_timeout=0.2) as link:
                await link.wait_ready(5)
                assert (await link.arm()).ok
                res = await link.takeoff(3.0)
                assert res.ok and res.confirmed, res
                assert res.ack is not None and res.ack.result is None
                assert res.ack.attempts == 4 and "no ACK" in res.detail
                await link.wait_until(lambda st: st.position[2] < -2.0, 5.0, "climbing")

    run(main())


def test_a_takeoff_neither_acked_nor_flown_is_a_timeout() -> None:
    """NAV_TAKEOFF lost on the way to the vehicle every time: no ACK and no climb, so it
    fails, and says it timed out."""

    async def main() -> None:
        port = free_port_block(1)
        async with MockFleet(1, speed_factor=10, base_port=port, **IDEAL_FAST) as fleet:
            ap = fleet.vehicles[0]
            handle = ap.handle
            takeoff = mavlink.MAV_CMD_NAV_TAKEOFF
            ap.handle = lambda msg, now: (
                [] if getattr(msg, "command", None) == takeoff else handle(msg, now)
            )
            async with DroneLink(f"udpin://127.0.0.1:{port}", command_timeout=0.2) as link:
                await link.wait_ready(5)
                assert (await link.arm()).ok
                res = await link.takeoff(3.0, timeout=1.5)
                assert not res.ok and not res.confirmed
                assert "TIMEOUT" in res.detail, res
                assert fleet.truth()[0].down > -0.1  # still on the ground

    run(main())
