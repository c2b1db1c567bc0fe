"""MAVLink fuzz against the service's link (gcs_bezier.link), over loopback: this test plays the
vehicle on its own UDP socket (the link's locked peer) and sends random bytes, truncated and
corrupted frames, MAVLink 1, frames from other system and component ids, and the telemetry the
service reads with any value (NaN, infinities, extremes); with signing, also replays of its own
signed frames and frames signed with another key. The link never raises, no handler fails, a
value that is not finite never reaches the telemetry state, and a valid frame after all of it
is still taken."""

from __future__ import annotations

import asyncio
import hashlib
import math
import socket
from typing import Any

from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from pymavlink.dialects.v20 import common as mavlink

from gcs_bezier.link import DroneLink
from gcs_bezier.link.connection import signing_timestamp
from sitl_mock import free_port_block

M = mavlink
KEY = hashlib.sha256(b"link fuzz").digest()
OTHER_KEY = hashlib.sha256(b"not the key").digest()

anyfloat = st.floats(allow_nan=True, allow_infinity=True, width=32)
u8, u16, u32 = st.integers(0, 255), st.integers(0, 0xFFFF), st.integers(0, 2**32 - 1)
i32 = st.integers(-(2**31), 2**31 - 1)


def _floats(n: int) -> Any:
    return st.lists(anyfloat, min_size=n, max_size=n)


#: what a vehicle sends, with any field value
telemetry = st.one_of(
    st.builds(
        lambda t, a, b, c, s: M.MAVLink_heartbeat_message(t, a, b, c, s, 3), u8, u8, u8, u32, u8
    ),
    st.builds(lambda t, f: M.MAVLink_local_position_ned_message(t, *f), u32, _floats(6)),
    st.builds(
        lambda t, la, lo, al, r, v: M.MAVLink_global_position_int_message(t, la, lo, al, r, *v, 0),
        u32,
        i32,
        i32,
        i32,
        i32,
        st.lists(st.integers(-32768, 32767), min_size=3, max_size=3),
    ),
    st.builds(lambda la, lo, al: M.MAVLink_gps_global_origin_message(la, lo, al, 0), i32, i32, i32),
    st.builds(
        lambda p, f: M.MAVLink_home_position_message(*p, *f, [1, 0, 0, 0], 0, 0, 0, 0),
        st.lists(i32, min_size=3, max_size=3),
        _floats(3),
    ),
    st.builds(lambda c, r: M.MAVLink_command_ack_message(c, r, 0, 0, 255, 190), u16, u8),
    st.builds(lambda s, t: M.MAVLink_statustext_message(s, t), u8, st.binary(max_size=50)),
    st.builds(lambda v, ls: M.MAVLink_extended_sys_state_message(v, ls), u8, u8),
    st.builds(lambda t, f: M.MAVLink_attitude_message(t, *f), u32, _floats(6)),
    st.builds(
        lambda a, b: M.MAVLink_timesync_message(a, b),
        st.integers(-(2**63), 2**63 - 1),
        st.integers(-(2**63), 2**63 - 1),
    ),
    st.builds(
        lambda p, h, r: M.MAVLink_sys_status_message(p, p, h, 0, 12000, -1, r, 0, 0, 0, 0, 0, 0),
        u32,
        u32,
        st.integers(-128, 127),
    ),
)


def _pack(
    msg: Any,
    sysid: int = 1,
    compid: int = 1,
    v1: bool = False,
    key: bytes | None = None,
    ts: int = 0,
) -> bytes:
    enc = M.MAVLink(None, srcSystem=sysid, srcComponent=compid)
    if key is not None:
        s = enc.signing
        s.secret_key, s.link_id, s.timestamp, s.sign_outgoing = key, 0, ts, True
    try:
        return bytes(msg.pack(enc, force_mavlink1=v1))
    except Exception:  # a value the message cannot carry (MAVLink 1 of a v2-only id): noise
        return b"\xfe\x00"


@st.composite
def datagram(draw: st.DrawFn) -> bytes:
    """One datagram a broken or hostile vehicle side might send."""
    kind = draw(
        st.sampled_from(
            [
                "random",
                "truncated",
                "bad_crc",
                "v1",
                "other_system",
                "other_component",
                "valid",
                "mix",
            ]
        )
    )
    if kind == "random":
        return draw(st.binary(max_size=300))
    msg = draw(telemetry)
    frame = _pack(
        msg,
        sysid=draw(st.integers(2, 255)) if kind == "other_system" else 1,
        compid=draw(st.integers(2, 255)) if kind == "other_component" else 1,
        v1=kind == "v1",
    )
    if kind == "truncated" and len(frame) > 1:
        return frame[: draw(st.integers(1, len(frame) - 1))]
    if kind == "bad_crc" and len(frame) > 1:
        k = draw(st.integers(1, len(frame) - 1))
        return frame[:k] + bytes([frame[k] ^ draw(st.integers(1, 255))]) + frame[k + 1 :]
    if kind == "mix":
        return draw(st.binary(max_size=40)) + frame + draw(st.binary(max_size=40))
    return frame


def _state_is_finite(link: DroneLink) -> None:
    st_ = link.state
    for name in ("position", "velocity", "geodetic", "origin", "home", "attitude"):
        value = getattr(st_, name)
        if value is not None:
            assert all(math.isfinite(x) for x in value), (name, value)
    if st_.position_measured is not None:
        assert math.isfinite(st_.position_measured)


async def _fly_junk(datagrams: list[bytes], signing: bool) -> None:
    port = free_port_block(1)
    key = KEY if signing else None
    link = DroneLink(f"udpin://127.0.0.1:{port}", system_id=1, signing_key=key, auto_rates=False)
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as vehicle:
        vehicle.bind(("127.0.0.1", 0))
        ts = signing_timestamp()  # now: a new stream may be at most a minute behind

        def send(msg: Any) -> bytes:
            nonlocal ts
            ts += 1000
            data = _pack(msg, key=key, ts=ts)
            vehicle.sendto(data, ("127.0.0.1", port))
            return data

        async with link:
            hb = M.MAVLink_heartbeat_message(M.MAV_TYPE_QUADROTOR, M.MAV_AUTOPILOT_PX4, 29, 0, 3, 3)
            first = send(hb)
            await link.wait_heartbeat(5.0)
            for i, data in enumerate(datagrams):
                if signing and i % 7 == 0:
                    vehicle.sendto(first, ("127.0.0.1", port))  # a replay
                    vehicle.sendto(_pack(hb, key=OTHER_KEY, ts=ts + 10**9), ("127.0.0.1", port))
                vehicle.sendto(data, ("127.0.0.1", port))
                if i % 20 == 0:
                    await asyncio.sleep(0)
                    _state_is_finite(link)
            for sysid, compid in ((7, 1), (1, 42)):  # another vehicle, another component
                vehicle.sendto(_pack(hb, sysid, compid, key=key, ts=ts + 1), ("127.0.0.1", port))
            vehicle.sendto(
                _pack(
                    M.MAVLink_local_position_ned_message(0, math.nan, 0.0, -1.0, 0.0, 0.0, 0.0),
                    key=key,
                    ts=ts + 2,
                ),
                ("127.0.0.1", port),
            )
            ts += 3
            await asyncio.sleep(0.05)
            _state_is_finite(link)
            send(M.MAVLink_local_position_ned_message(123, 1.5, -2.5, -3.5, 0.0, 0.0, 0.0))
            for _ in range(100):
                if link.state.position == (1.5, -2.5, -3.5):
                    break
                await asyncio.sleep(0.01)
            assert link.state.position == (1.5, -2.5, -3.5), "a valid frame after the junk"
            stats = link.stats
            assert stats["handler_errors"] == 0, stats
            assert stats["foreign"] > 0 and stats["other_component"] > 0, stats
            assert stats["implausible"] > 0, stats
            if signing:
                assert stats["bad_signature"] > 0, stats


SETTINGS = settings(
    max_examples=4, deadline=None, database=None, suppress_health_check=list(HealthCheck)
)


@SETTINGS
@given(st.lists(datagram(), min_size=150, max_size=150))
def test_link_survives_any_datagram_from_its_vehicle(datagrams: list[bytes]) -> None:
    asyncio.run(asyncio.wait_for(_fly_junk(datagrams, signing=False), 20.0))


@SETTINGS
@given(st.lists(datagram(), min_size=150, max_size=150))
def test_signed_link_survives_junk_replays_and_forgeries(datagrams: list[bytes]) -> None:
    asyncio.run(asyncio.wait_for(_fly_junk(datagrams, signing=True), 20.0))
