"""Peer locking on a listening UDP port (gcs_bezier.link.peer): the vehicle's address is set by
its first HEARTBEAT; spoofed frames from another address change nothing and draw no setpoint;
two addresses at once are the duplicate-system-id alarm, and a fleet in the air holds on it."""

from __future__ import annotations

import asyncio
import socket
from typing import Any

from flights import FAST, ORIGIN, SPEED, config, example_data, run
from mav_frames import frame, heartbeat, position
from pymavlink.dialects.v20 import common as mavlink

from gcs_bezier.link import DroneLink
from gcs_bezier.link.peer import PeerLock
from gcs_bezier.mission import parse_mission
from gcs_bezier.service import Outcome, fly_mission
from sitl_mock import MockFleet, free_port_block, min_separation

A, B = ("127.0.0.1", 14540), ("127.0.0.1", 40000)


def test_lock_is_set_by_the_first_heartbeat() -> None:
    lock = PeerLock(loss_timeout=3.0)
    assert not lock.admit(A, 0.0, heartbeat=False, signed=False, signing=False)
    assert lock.address is None
    assert lock.admit(A, 0.1, heartbeat=True, signed=False, signing=False)
    assert lock.address == A
    assert lock.admit(A, 0.2, heartbeat=False, signed=False, signing=False)
    assert lock.admit(None, 0.2, heartbeat=False, signed=False, signing=False)  # a byte stream


def test_another_address_while_the_locked_one_lives_is_a_duplicate() -> None:
    lock = PeerLock(loss_timeout=3.0)
    lock.admit(A, 0.0, heartbeat=True, signed=False, signing=False)
    assert not lock.admit(B, 1.0, heartbeat=True, signed=False, signing=False)
    dup = lock.duplicate
    assert dup is not None and dup.locked == A and dup.other == B
    assert "127.0.0.1:14540" in str(dup) and "127.0.0.1:40000" in str(dup)
    assert lock.address == A and lock.refused == 1


def test_the_lock_moves_only_after_silence_and_a_while_of_valid_traffic() -> None:
    lock = PeerLock(loss_timeout=3.0, move_after=1.0)
    lock.admit(A, 0.0, heartbeat=True, signed=False, signing=False)
    # A silent from t = 0; B speaks from t = 4 (past the timeout): not at once
    assert not lock.admit(B, 4.0, heartbeat=True, signed=False, signing=False)
    assert not lock.admit(B, 4.5, heartbeat=False, signed=False, signing=False)
    assert lock.admit(B, 5.0, heartbeat=False, signed=False, signing=False)
    assert lock.address == B and lock.moves == 1 and lock.duplicate is None
    assert not lock.admit(A, 5.1, heartbeat=True, signed=False, signing=False)  # now A is other


def test_with_signing_only_signed_frames_move_the_lock() -> None:
    lock = PeerLock(loss_timeout=3.0, move_after=1.0)
    lock.admit(A, 0.0, heartbeat=True, signed=True, signing=True)
    for t in (4.0, 4.5, 5.0, 6.0):  # unsigned (allow_unsigned): never
        assert not lock.admit(B, t, heartbeat=True, signed=False, signing=True)
    assert lock.address == A
    assert lock.admit(B, 6.5, heartbeat=True, signed=True, signing=True)
    assert lock.address == B


def _attacker() -> socket.socket:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    s.setblocking(False)
    return s


def _received_setpoints(sock: socket.socket) -> int:
    """SET_POSITION_TARGET_LOCAL_NED frames that reached the attacker's socket."""
    parser = mavlink.MAVLink(None)
    parser.robust_parsing = True
    n = 0
    while True:
        try:
            data = sock.recv(65536)
        except BlockingIOError:
            return n
        for m in parser.parse_buffer(data) or []:
            n += m.get_type() == "SET_POSITION_TARGET_LOCAL_NED"


def test_spoofed_frames_from_another_port_change_nothing_on_the_link() -> None:
    async def main() -> None:
        port = free_port_block(1)
        async with MockFleet(1, speed_factor=4, base_port=port, **FAST):
            link = DroneLink(f"udpin://127.0.0.1:{port}", system_id=1)
            xs: list[float] = []
            link.conn.add_handler(
                lambda m: xs.append(m.x) if m.get_type() == "LOCAL_POSITION_NED" else None
            )
            async with link:
                await link.wait_ready(10)
                evil = _attacker()
                spoofer = evil.getsockname()
                try:
                    for _ in range(5):
                        evil.sendto(frame(heartbeat(), 1, 1, None), ("127.0.0.1", port))
                        evil.sendto(frame(position(999.0), 1, 1, None), ("127.0.0.1", port))
                        await asyncio.sleep(0.1)
                    zero = (0.0, 0.0, 0.0)
                    for _ in range(20):
                        link.send_setpoint_local_ned(link.boot_ms(), (0.0, 0.0, -1.0), zero, zero)
                        await asyncio.sleep(0.02)
                    await asyncio.sleep(0.2)
                    assert _received_setpoints(evil) == 0
                finally:
                    evil.close()
                assert 999.0 not in xs and link.alive
                dup = link.conn.duplicate_peer
                assert dup is not None and dup.other == spoofer
                assert link.stats["other_address"] >= 10

    run(main())


def test_duplicate_system_id_in_flight_holds_the_fleet() -> None:
    """Spoofed HEARTBEATs claiming d1 from another port once the mission runs: no setpoint
    goes to the spoofer, the fleet holds, the exit status and the reason say why; the ground
    truth stays R apart."""

    async def main() -> None:
        n = 2
        port = free_port_block(n)
        mission = parse_mission(example_data(port, n))
        evil = _attacker()
        lines: list[str] = []

        async def spoof(fleet: Any) -> None:
            while not any(v.armed for v in fleet.vehicles):
                await asyncio.sleep(0.05)
            await asyncio.sleep(3.0 / SPEED)
            while True:
                evil.sendto(frame(heartbeat(), 1, 1, None), ("127.0.0.1", port))
                await asyncio.sleep(0.2)

        try:
            async with MockFleet(
                n, speed_factor=SPEED, base_port=port, origin=ORIGIN, **FAST
            ) as fleet:
                rec = fleet.record(rate=50)
                task = asyncio.create_task(spoof(fleet))
                result = await fly_mission(mission, config(), say=lines.append)
                task.cancel()
                rec.close()
                assert result.outcome is Outcome.ABORTED, result.reason
                assert "duplicate system id" in result.reason, result.reason
                assert f"127.0.0.1:{evil.getsockname()[1]}" in result.reason
                assert _received_setpoints(evil) == 0
                assert min_separation(rec.rows, n) >= mission.limits.safety_distance
                assert all(v.armed for v in fleet.vehicles)  # held in the air, not dropped
        finally:
            evil.close()

    run(main(), timeout=60.0)


def test_a_second_fleet_with_the_same_ids_on_the_same_ports_is_refused_before_arming() -> None:
    """Two mock fleets (two SITL runs) both sending to our ports with system ids 1 and 2: the
    ground cannot tell which is the mission's. Heard before arming (as nearly always), preflight
    fails naming both addresses (not ready) and neither fleet is armed; heard only after (a busy
    machine delays the second fleet's first frames), the fleet holds in the air (aborted)."""

    async def main() -> None:
        n = 2
        port = free_port_block(n)
        mission = parse_mission(example_data(port, n))
        ours = MockFleet(n, speed_factor=SPEED, base_port=port, origin=ORIGIN, **FAST)
        theirs = MockFleet(n, speed_factor=SPEED, base_port=port, origin=ORIGIN, **FAST)
        async with ours, theirs:
            result = await fly_mission(mission, config(), say=lambda s: None)
            assert "duplicate system id" in result.reason, result.reason
            if result.outcome is Outcome.NOT_READY:
                # each drone whose second address was heard by then is named: on a busy
                # machine the second fleet's drone 2 may not have spoken yet
                named = {i for i in (1, 2) if f"duplicate system id {i}:" in result.reason}
                assert named, result.reason
                assert not any(v.armed for v in [*ours.vehicles, *theirs.vehicles])
            else:
                assert result.outcome is Outcome.ABORTED, result.reason
                armed = [v for v in [*ours.vehicles, *theirs.vehicles] if v.armed]
                assert armed and all(v.mode == "AUTO.LOITER" for v in armed)  # held

    run(main())
