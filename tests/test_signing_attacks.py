"""MAVLink 2 signing attacks, on loopback: a forged frame (wrong key, future timestamp) must
not lock a stream out, neither in the service's link nor in the mock; replays and older
timestamps are dropped; RADIO_STATUS alone is taken unsigned; link ids are distinct; the
outgoing timestamp never goes back across runs.  The service's checks
(:mod:`gcs_bezier.link.signing`) and the mock's (:mod:`sitl_mock.signing`) run the same vectors."""

from __future__ import annotations

import asyncio
import hashlib
import socket
import time
from pathlib import Path
from typing import Any

import pytest
from mav_frames import frame, heartbeat, position
from mock_ground import FAST, run
from pymavlink.dialects.v20 import common as mavlink

from gcs_bezier.link import DroneLink, MavConnection
from sitl_mock import MockFleet, free_port_block

M = mavlink
KEY = hashlib.sha256(b"signing attacks test").digest()
WRONG_KEY = hashlib.sha256(b"the attacker's guess").digest()
DAY = 24 * 3600 * 100_000  # one day in signing units (10 us)
MINUTE = 60 * 100_000


def now_ts() -> int:
    """Now in signing units: 10 us since 2015-01-01."""
    return int((time.time() - 1420070400) * 100_000)


def timestamp_of(data: bytes) -> int:
    """The signing timestamp of a signed MAVLink 2 frame."""
    assert data[0] == 0xFD and data[2] & 1, "not a signed frame"
    return int.from_bytes(data[-12:-6], "little")


@pytest.fixture(autouse=True)
def _state_dir(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """Signing timestamps persist in the test's own directory."""
    monkeypatch.setenv("GCS_BEZIER_STATE_DIR", str(tmp_path / "state"))


def radio_status() -> Any:
    return M.MAVLink_radio_status_message(200, 180, 90, 10, 20, 0, 0)


def inject(data: bytes, port: int) -> None:
    """Send one datagram to 127.0.0.1:port from a socket of its own (the attacker)."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.sendto(data, ("127.0.0.1", port))


# ------------------------------------------------------------------------- the attacks
def test_forged_future_frame_does_not_lock_the_service_out_of_a_drone() -> None:
    async def main() -> None:
        port = free_port_block(1)
        async with MockFleet(1, speed_factor=4, base_port=port, signing_key=KEY, **FAST) as fleet:
            link = DroneLink(f"udpin://127.0.0.1:{port}", signing_key=KEY, auto_rates=False)
            positions: list[float] = []
            link.conn.add_handler(
                lambda m: positions.append(m.x) if m.get_type() == "LOCAL_POSITION_NED" else None
            )
            async with link:
                await link.wait_ready(10)
                vehicle_link_id = fleet.links[0].signing.link_id
                bad_before = link.stats["bad_signature"]
                ts = now_ts() + DAY
                for m in (heartbeat(), position(999.0)):  # claims drone 1's own stream
                    inject(frame(m, 1, 1, WRONG_KEY, ts, vehicle_link_id), port)
                await asyncio.sleep(0.5)
                n = len(positions)
                await asyncio.sleep(1.5)
                assert len(positions) > n + 3, "real signed frames dropped after the forgery"
                assert 999.0 not in positions and link.alive
                assert link.stats["bad_signature"] >= bad_before + 2

    run(main())


def test_forged_frame_claiming_the_ground_does_not_silence_it_on_the_mock() -> None:
    async def main() -> None:
        port = free_port_block(1)
        async with MockFleet(1, speed_factor=4, base_port=port, signing_key=KEY, **FAST) as fleet:
            async with DroneLink(f"udpin://127.0.0.1:{port}", signing_key=KEY) as link:
                await link.wait_ready(10)
                vlink = fleet.links[0]
                ts = now_ts() + DAY
                hb = M.MAVLink_heartbeat_message(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID,
                                                 0, 0, 0, 3)  # fmt: skip
                for lid in range(256):  # whatever link id the ground signs with
                    inject(frame(hb, 254, 190, WRONG_KEY, ts, lid), vlink.local_port)
                    if lid % 16 == 15:  # paced: a burst of 256 overflows a busy socket's buffer
                        await asyncio.sleep(0.005)
                # the mock reads them when its loop gets to it (later on a busy machine)
                async with asyncio.timeout(10.0):
                    while vlink.stats["bad_signature"] < 256:
                        await asyncio.sleep(0.01)
                result = await link.arm()
                assert result.ok, result
                assert fleet.vehicles[0].armed

    run(main())


# ------------------------------------------------------------- the rules, both sides
def vectors(now: int) -> list[tuple[str, bytes, bool]]:
    """(what, signed frame from system 1 component 1, accepted?) applied in order."""
    t = now + 10
    good = frame(heartbeat(), 1, 1, KEY, t)
    return [
        ("first frame of a stream", good, True),
        ("the same frame replayed", good, False),
        ("same timestamp, other content", frame(position(1.0), 1, 1, KEY, t), False),
        ("older timestamp", frame(position(2.0), 1, 1, KEY, t - 5), False),
        ("wrong key, one day ahead", frame(position(3.0), 1, 1, WRONG_KEY, t + DAY), False),
        ("the real stream goes on", frame(position(4.0), 1, 1, KEY, t + 1), True),
        ("new stream 2 min behind", frame(heartbeat(), 1, 1, KEY, now - 2 * MINUTE, 7), False),
        ("new stream 30 s behind", frame(heartbeat(), 1, 1, KEY, now - MINUTE // 2, 8), True),
        ("tampered signature", flip_last(frame(position(5.0), 1, 1, KEY, t + 2)), False),
    ]


def flip_last(data: bytes) -> bytes:
    """``data`` with its last bit flipped (the signature's, here)."""
    return data[:-1] + bytes([data[-1] ^ 1])


def test_service_checker_and_mock_verify_agree_on_the_vectors() -> None:
    from gcs_bezier.link import signing as ground_signing
    from sitl_mock import signing as mock_signing

    now = now_ts()
    checker = ground_signing.SignatureChecker(KEY, now)
    mock_state = mock_signing.new_signing(KEY, frozenset())
    mock_state.timestamp = now
    for what, data, accepted in vectors(now):
        assert (checker.check(data) == ground_signing.OK) is accepted, what
        assert (mock_signing.verify(mock_state, data) == mock_signing.OK) is accepted, what
    assert checker.timestamp == mock_state.timestamp == now + 11  # moved by good frames only


def test_service_connection_applies_the_rules_to_what_it_hears() -> None:
    conn = MavConnection("udpin://127.0.0.1:9", peer_system=1, peer_component=1, signing_key=KEY)
    heard: list[Any] = []
    conn.add_handler(heard.append)
    now = now_ts()
    for what, data, accepted in vectors(now):
        n = len(heard)
        conn._on_data(data, ("127.0.0.1", 1))
        assert (len(heard) == n + 1) is accepted, what
        assert not heard or heard[-1].get_signed()
    assert conn.stats["bad_signature"] == 6


def test_radio_status_alone_is_taken_unsigned() -> None:
    conn = MavConnection("udpin://127.0.0.1:9", peer_system=1, peer_component=None,
                         signing_key=KEY)  # fmt: skip
    heard: list[str] = []
    conn.add_handler(lambda m: heard.append(m.get_type()))
    vehicle = ("127.0.0.1", 1)
    conn._on_data(frame(heartbeat(), 1, 1, KEY, now_ts()), vehicle)  # signed: locks the peer
    for m in (radio_status(), heartbeat(), position(1.0)):
        conn._on_data(frame(m, 1, 68, None), vehicle)
    assert heard == ["HEARTBEAT", "RADIO_STATUS"]
    assert conn.stats["unsigned_dropped"] == 2


# ------------------------------------------------------------------------ outgoing
def test_link_ids_are_distinct_across_drone_links() -> None:
    links = [DroneLink(f"udpin://127.0.0.1:{9 + i}", signing_key=KEY) for i in range(4)]
    ids = [dl.conn.signing_link_id for dl in links]
    assert len(set(ids)) == 4 and all(i is not None for i in ids)

    async def close() -> None:
        for dl in links:
            await dl.close()

    run(close())


def _sent_timestamps(sock: socket.socket) -> list[int]:
    """Signing timestamps of every datagram waiting on ``sock``."""
    out = []
    sock.settimeout(0.5)
    try:
        while True:
            out.append(timestamp_of(sock.recv(65536)))
            sock.settimeout(0.05)
    except TimeoutError:
        return out


def test_outgoing_timestamp_never_goes_back_across_runs(monkeypatch: pytest.MonkeyPatch) -> None:
    async def one_run(port: int) -> None:
        conn = MavConnection(f"udpout://127.0.0.1:{port}", signing_key=KEY)
        async with conn:
            for _ in range(3):
                assert conn.send(heartbeat())

    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as rx:
        rx.bind(("127.0.0.1", 0))
        port = rx.getsockname()[1]
        run(one_run(port))
        first = _sent_timestamps(rx)
        real = time.time
        monkeypatch.setattr(time, "time", lambda: real() - 3600)  # the clock goes back
        run(one_run(port))
        second = _sent_timestamps(rx)
    assert len(first) == len(second) == 3
    assert first == sorted(first) and second == sorted(second)
    assert second[0] > first[-1], "the second run signed with an older timestamp"
