"""The UDP peer of a mock vehicle, on loopback: the first address that sends a valid frame, moved
only by a valid frame (signed with the key when signing) from another address; garbage,
truncated, bad-CRC, unsigned, badly signed or replayed frames never redirect the telemetry."""

from __future__ import annotations

import asyncio
import hashlib
import random
import socket
import time
from typing import Any

from mock_ground import FAST, run
from pymavlink.dialects.v20 import common as mavlink

from sitl_mock import MockFleet, free_port_block
from sitl_mock.signing import signing_timestamp

M = mavlink
KEY = hashlib.sha256(b"sitl_mock peer test").digest()
WRONG_KEY = hashlib.sha256(b"an attacker's key").digest()
TELEMETRY = {"HEARTBEAT", "LOCAL_POSITION_NED"}


class Ground:
    """A raw UDP socket speaking MAVLink 2 (signed with ``key`` if given), polled from asyncio."""

    def __init__(self, port: int = 0, key: bytes | None = None, link_id: int = 1) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", port))
        self.sock.setblocking(False)
        self.addr: tuple[str, int] = self.sock.getsockname()
        self.enc = M.MAVLink(None, srcSystem=255, srcComponent=190)
        if key is not None:
            s = self.enc.signing
            s.secret_key = key
            s.link_id = link_id
            s.timestamp = signing_timestamp()
            s.sign_outgoing = True
        self.parser = M.MAVLink(None)  # no key: decodes signed frames without checking them
        self.parser.robust_parsing = True
        self.datagrams = 0
        self.types: dict[str, int] = {}

    def close(self) -> None:
        self.sock.close()

    def frame(self, msg: Any) -> bytes:
        """msg packed by this ground station (signed if it has a key)."""
        data = msg.pack(self.enc)
        self.enc.seq = (self.enc.seq + 1) & 0xFF
        return bytes(data)

    def heartbeat(self) -> bytes:
        """A HEARTBEAT of a ground control station."""
        return self.frame(M.MAVLink_heartbeat_message(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID,
                                                      0, 0, 0, 3))  # fmt: skip

    def send(self, data: bytes, to: tuple[str, int]) -> None:
        self.sock.sendto(data, to)

    def drain(self) -> tuple[str, int] | None:
        """Read every datagram waiting; returns the sender of the last one."""
        sender = None
        while True:
            try:
                data, sender = self.sock.recvfrom(65536)
            except (BlockingIOError, InterruptedError):
                return sender
            except ConnectionRefusedError:  # ICMP from an earlier send: not a datagram
                continue
            self.datagrams += 1
            for m in self.parser.parse_buffer(data) or []:
                t = m.get_type()
                self.types[t] = self.types.get(t, 0) + 1

    def reset(self) -> None:
        """Forget what was received so far."""
        self.drain()
        self.datagrams = 0
        self.types.clear()

    async def hears(self, types: set[str], wall: float = 5.0) -> tuple[str, int]:
        """Wait (bounded, wall seconds) until every type in ``types`` has arrived; returns the
        vehicle's address."""
        end = time.monotonic() + wall
        vehicle = None
        while time.monotonic() < end:
            vehicle = self.drain() or vehicle
            if vehicle is not None and types <= self.types.keys():
                return vehicle
            await asyncio.sleep(0.005)
        raise AssertionError(f"{self.addr} heard only {self.types} in {wall} s, not {types}")


async def silent(ground: Ground, wall: float) -> None:
    """Assert that nothing at all arrives at ``ground`` for ``wall`` seconds."""
    end = time.monotonic() + wall
    while time.monotonic() < end:
        ground.drain()
        assert ground.datagrams == 0, f"{ground.addr} received {ground.types}"
        await asyncio.sleep(0.01)


async def keeps_hearing(ground: Ground, wall: float = 1.0) -> None:
    """Fresh HEARTBEAT and LOCAL_POSITION_NED arrive at ``ground`` (bounded)."""
    ground.reset()
    await ground.hears(TELEMETRY, wall=max(wall, 3.0))


def garbage(rng: random.Random, valid: bytes, n: int) -> list[bytes]:
    """n random datagrams, then truncated frames, bad CRCs, frames of an unknown message id and
    valid frames cut inside noise: none of them whole and valid."""
    out = [rng.randbytes(rng.randrange(0, 300)) for _ in range(n)]
    # random bytes that start like MAVLink 2 frames
    out += [bytes([0xFD]) + rng.randbytes(rng.randrange(1, 280)) for _ in range(n // 4)]
    for _ in range(50):
        out.append(valid[: rng.randrange(1, len(valid))])
    for _ in range(50):
        k = rng.randrange(1, len(valid))
        out.append(valid[:k] + bytes([valid[k] ^ rng.randrange(1, 256)]) + valid[k + 1 :])
    unknown = bytearray(valid)
    unknown[7:10] = (60000).to_bytes(3, "little")  # a message id no dialect knows
    out.append(bytes(unknown))
    for _ in range(20):
        out.append(rng.randbytes(20) + valid[: rng.randrange(1, len(valid))])
    rng.shuffle(out)
    return out


async def flood(attacker: Ground, to: tuple[str, int], datagrams: list[bytes]) -> None:
    """Send datagrams, yielding to the event loop now and then so that the vehicle reads them."""
    for i, d in enumerate(datagrams):
        attacker.send(d, to)
        if i % 20 == 19:
            await asyncio.sleep(0.002)
    await asyncio.sleep(0.1)


# ---------------------------------------------------------------------------- (a)


def test_garbage_flood_does_not_move_the_peer() -> None:
    async def main() -> None:
        port = free_port_block(1)
        gcs = Ground(port)  # the configured remote, 127.0.0.1:base_port
        attacker = Ground()
        try:
            async with MockFleet(1, speed_factor=4, base_port=port, **FAST) as fleet:
                vehicle = await gcs.hears({"HEARTBEAT"})  # PX4 talks first
                gcs.send(gcs.heartbeat(), vehicle)  # the ground station answers: the peer
                await keeps_hearing(gcs)
                assert fleet.stats(0)["clients"] == 1

                rng = random.Random(20240611)
                junk = garbage(rng, attacker.heartbeat(), 300)
                await flood(attacker, vehicle, junk)
                await keeps_hearing(gcs)
                await silent(attacker, 0.5)
                await flood(attacker, vehicle, junk[:100])  # again, while telemetry flows
                await keeps_hearing(gcs)
                await silent(attacker, 0.3)

                s = fleet.stats(0)
                print({k: s[k] for k in ("garbage", "truncated", "bad_crc", "bad_frame",
                                         "unknown_id", "peer_changes", "clients")})  # fmt: skip
                assert s["garbage"] + s["truncated"] + s["bad_crc"] + s["bad_frame"] > 300
                assert s["unknown_id"] > 0
                assert s["peer_changes"] == 0 and s["clients"] == 1
                assert s["handler_errors"] == 0
        finally:
            gcs.close()
            attacker.close()

    run(main(), timeout=60)


# ---------------------------------------------------------------------------- (b)


def test_valid_frame_from_a_new_address_moves_the_peer() -> None:
    async def main() -> None:
        port = free_port_block(1)
        first = Ground(port)
        second: Ground | None = None
        try:
            async with MockFleet(1, speed_factor=4, base_port=port, **FAST) as fleet:
                vehicle = await first.hears({"HEARTBEAT"})
                first.send(first.heartbeat(), vehicle)
                await keeps_hearing(first)
                first.close()  # the ground station restarts, on another port

                second = Ground()
                assert second.addr != first.addr
                await silent(second, 0.5)  # nobody talked from there yet
                # garbage from the new address first: still not the peer
                await flood(second, vehicle, garbage(random.Random(7), second.heartbeat(), 50))
                await silent(second, 0.3)
                assert fleet.stats(0)["peer_changes"] == 0

                second.send(second.heartbeat(), vehicle)  # one valid frame
                await second.hears(TELEMETRY)
                s = fleet.stats(0)
                assert s["peer_changes"] == 1 and s["clients"] == 2, s

                # and a ping from there is answered there
                second.reset()
                second.send(second.frame(M.MAVLink_ping_message(42, 9, 0, 0)), vehicle)
                await second.hears({"PING"})
        finally:
            first.close()
            if second is not None:
                second.close()

    run(main(), timeout=60)


# ---------------------------------------------------------------------------- (c)


def test_signing_unsigned_or_badly_signed_frames_do_not_move_the_peer() -> None:
    async def main() -> None:
        port = free_port_block(1)
        gcs = Ground(port, key=KEY)
        unsigned = Ground()
        wrong = Ground(key=WRONG_KEY)
        replayer = Ground()
        later: Ground | None = None
        try:
            async with MockFleet(
                1, speed_factor=4, base_port=port, signing_key=KEY, **FAST
            ) as fleet:
                vehicle = await gcs.hears({"HEARTBEAT"})
                hb = gcs.heartbeat()
                gcs.send(hb, vehicle)
                await keeps_hearing(gcs)

                radio = M.MAVLink_radio_status_message(200, 190, 100, 0, 0, 0, 0)
                for _ in range(20):
                    unsigned.send(unsigned.heartbeat(), vehicle)  # valid, but unsigned
                    # on PX4's accept list: taken unsigned, but no peer for all that
                    unsigned.send(unsigned.frame(radio), vehicle)
                    wrong.send(wrong.heartbeat(), vehicle)  # signed with another key
                    replayer.send(hb, vehicle)  # the ground's own signed frame, replayed
                    await asyncio.sleep(0.005)
                await keeps_hearing(gcs)
                for g in (unsigned, wrong, replayer):
                    await silent(g, 0.2)

                s = fleet.stats(0)
                print({k: s[k] for k in ("unsigned_dropped", "bad_signature",
                                         "unsigned_accepted", "peer_changes")})  # fmt: skip
                assert s["unsigned_dropped"] >= 20 and s["bad_signature"] >= 40, s
                assert s["unsigned_accepted"] >= 20, s
                assert s["peer_changes"] == 0 and s["clients"] == 1, s

                # with the key, another address does take over
                later = Ground(key=KEY, link_id=2)
                later.send(later.heartbeat(), vehicle)
                await later.hears(TELEMETRY)
                assert fleet.stats(0)["peer_changes"] == 1
        finally:
            for g in (gcs, unsigned, wrong, replayer, later):
                if g is not None:
                    g.close()

    run(main(), timeout=60)
