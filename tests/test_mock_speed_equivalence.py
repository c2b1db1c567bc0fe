"""The mock's fast paths say exactly what the slow ones said.

* :func:`sitl_mock.framing.pack` frames every message of the common dialect byte for byte as
  pymavlink's ``pack`` does (random field values, all-zero payloads, any sequence number and
  ids; signed frames are left to pymavlink).
* :func:`sitl_mock.link.decode_datagram` decodes a datagram of one whole frame as
  pymavlink's ``parse_buffer`` does, and leaves everything else to it.
* :meth:`sitl_mock.telemetry.Streams.due` with its earliest-due shortcut returns what a scan
  of every stream returns.

The vehicle models' scalar rewrite is covered by tests/test_mock_golden.py and
tests/test_mock_replay.py.
"""

from __future__ import annotations

import random

import pytest
from pymavlink.dialects.v20 import common as M

from sitl_mock import framing
from sitl_mock.link import decode_datagram, new_parser
from sitl_mock.telemetry import PX4_DEFAULT_RATES, Streams

INT_RANGES = {
    "uint8_t": (0, 0xFF),
    "int8_t": (-0x80, 0x7F),
    "uint16_t": (0, 0xFFFF),
    "int16_t": (-0x8000, 0x7FFF),
    "uint32_t": (0, 0xFFFFFFFF),
    "int32_t": (-0x80000000, 0x7FFFFFFF),
    "uint64_t": (0, 0xFFFFFFFFFFFFFFFF),
    "int64_t": (-0x8000000000000000, 0x7FFFFFFFFFFFFFFF),
}
MESSAGES = sorted(M.mavlink_map.values(), key=lambda c: c.id)


def _value(rng: random.Random, ftype: str, zero: bool) -> object:
    if ftype in ("float", "double"):
        return 0.0 if zero else rng.choice([rng.uniform(-1e4, 1e4), float("nan"), 1.5, -0.0])
    if ftype == "char":
        return b"" if zero else bytes(rng.choice(b"abcXYZ_09") for _ in range(rng.randint(1, 5)))
    lo, hi = INT_RANGES[ftype]
    return 0 if zero else rng.choice([lo, hi, rng.randint(lo, hi), 0, 1])


def _message(cls: type, rng: random.Random, zero: bool) -> M.MAVLink_message:
    args = []
    for ftype, n in zip(cls.fieldtypes, _array_lengths(cls), strict=True):
        if n and ftype != "char":
            args.append([_value(rng, ftype, zero) for _ in range(n)])
        else:
            args.append(_value(rng, ftype, zero))
    return cls(*args)


def _array_lengths(cls: type) -> list[int]:
    """Array length per field in ``fieldnames`` order (pymavlink lists them in wire order)."""
    by_name = dict(zip(cls.ordered_fieldnames, cls.array_lengths, strict=True))
    return [by_name[f] for f in cls.fieldnames]


def _encoder(rng: random.Random) -> M.MAVLink:
    enc = M.MAVLink(None, srcSystem=rng.randint(1, 255), srcComponent=rng.randint(0, 255))
    enc.seq = rng.randint(0, 255)
    return enc


@pytest.mark.parametrize("cls", MESSAGES, ids=lambda c: c.msgname)
def test_fast_framing_is_pymavlinks_byte_for_byte(cls: type) -> None:
    rng = random.Random(cls.id)
    for k in range(8):
        m = _message(cls, rng, zero=k == 0)
        enc = _encoder(rng)
        fast = framing.pack(m, enc)
        assert fast == bytes(m.pack(enc)), cls.msgname
        parsed = M.MAVLink(None).parse_buffer(fast)
        assert parsed is not None and parsed[0].get_type() == cls.msgname


def test_signed_frames_are_left_to_pymavlink() -> None:
    rng = random.Random(7)
    enc = _encoder(rng)
    enc.signing.secret_key = bytes(range(32))
    enc.signing.sign_outgoing = True
    enc.signing.timestamp = 123456
    m = M.MAVLink_attitude_message(1, 0.1, 0.2, 0.3, 0.0, 0.0, 0.0)
    fast = framing.pack(m, enc)
    enc.signing.timestamp = 123456
    assert fast == bytes(m.pack(enc))
    assert fast[2] & M.MAVLINK_IFLAG_SIGNED


def _state(m: M.MAVLink_message) -> str:
    """Everything a decoded message holds (its header by value), NaN-proof."""
    return repr(sorted({**vars(m), "_header": vars(m.get_header())}.items()))


@pytest.mark.parametrize("cls", MESSAGES, ids=lambda c: c.msgname)
def test_one_frame_datagrams_decode_as_parse_buffer_does(cls: type) -> None:
    rng = random.Random(cls.id)
    for k in range(3):
        frame = framing.pack(_message(cls, rng, zero=k == 0), _encoder(rng))
        fast = decode_datagram(new_parser(), frame)
        slow = new_parser().parse_buffer(frame)
        assert fast is not None and slow is not None and len(fast) == len(slow) == 1
        assert type(fast[0]) is type(slow[0]) and _state(fast[0]) == _state(slow[0])
        assert bytes(fast[0].get_msgbuf()) == frame


def test_other_datagrams_are_left_to_parse_buffer() -> None:
    rng = random.Random(5)
    frame = framing.pack(M.MAVLink_attitude_message(1, 0.1, 0.2, 0.3, 0.0, 0.0, 0.0), _encoder(rng))
    bad_crc = frame[:-1] + bytes([frame[-1] ^ 0xFF])
    signed = frame[:2] + bytes([M.MAVLINK_IFLAG_SIGNED]) + frame[3:]
    for data in (frame + frame, frame[:-3], bad_crc, signed, b"\x00" + frame, b"", b"\xfd"):
        assert decode_datagram(new_parser(), data) is None


def _due_by_scan(s: Streams, now: float) -> list[int]:
    """Streams.due without the shortcut (the original loop)."""
    out = []
    for msg_id, t in s.next_due.items():
        if now + 1e-9 >= t:
            out.append(msg_id)
            iv = s.intervals[msg_id]
            t += iv
            if t < now:
                t = now + iv
            s.next_due[msg_id] = t
    return out


def test_streams_due_shortcut_matches_a_full_scan() -> None:
    rng = random.Random(3)
    fast, slow = Streams(PX4_DEFAULT_RATES), Streams(PX4_DEFAULT_RATES)
    now = 0.0
    for k in range(20000):
        now += rng.choice([0.004, 0.004, 0.004, 0.02, 0.5])
        if k % 997 == 0:
            msg_id = rng.choice([*PX4_DEFAULT_RATES, M.MAVLINK_MSG_ID_VFR_HUD])
            interval = rng.choice([None, 0.0, 0.01, 0.3, -1.0])
            for s in (fast, slow):
                s.set_interval(msg_id, interval, now)
        if k == 15000:
            for s in (fast, slow):
                s.reset(now)
        assert fast.due(now) == _due_by_scan(slow, now)
    assert fast.next_due == slow.next_due
