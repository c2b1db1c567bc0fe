"""MAVLink 2 message signing of the mock vehicles: keys, timestamps, what is accepted unsigned.

Outgoing frames are signed by pymavlink (``MAVLink.signing``).  Incoming signatures are checked
here (:func:`check_signature`, :func:`verify`) as the C MAVLink library the autopilots use does
it (``mavlink_helpers.h``, ``mavlink_signature_check``): the SHA-256 signature first, then the
timestamp of the frame's (system id, component id, link id) stream, which must be strictly
greater than the stream's last one, or for a new stream not more than one minute behind the
local timestamp.  Only a frame that passes records its stream's timestamp and moves the local
one forward: a frame signed with another key changes nothing.  (pymavlink's own check records
the timestamp before comparing the signature, so one forged frame could lock a stream out;
its parsers are given no key.)  Key formats are those of the ground
side (MAVProxy, QGroundControl): 32 raw bytes, 64 hex digits, or a passphrase whose SHA-256
digest is the key.  It imports nothing from ``gcs_bezier``.

With a key, a vehicle signs everything it sends and drops every incoming message that is
unsigned or badly signed (wrong key, replayed or too old timestamp), except the few message
ids its autopilot accepts anyway:

* PX4 (``src/modules/mavlink/mavlink_sign_control.cpp``, ``unsigned_messages``): RADIO_STATUS,
  ADSB_VEHICLE, COLLISION.
* ArduPilot (``libraries/GCS_MAVLink/GCS_Signing.cpp``, ``accept_list``): RADIO_STATUS (and
  RADIO, which is not in the common dialect).

Both autopilots take these through the MAVLink library's ``accept_unsigned_callback``, which is
asked for unsigned and for badly signed frames alike; pymavlink does the same.
"""

from __future__ import annotations

import hashlib
import time
from collections.abc import Mapping
from pathlib import Path

from pymavlink.dialects.v20 import common as mavlink

__all__ = [
    "SigningError",
    "UNSIGNED_ACCEPTED",
    "parse_signing_key",
    "read_signing_key_file",
    "signing_timestamp",
    "new_signing",
    "check_signature",
    "verify",
]

SIGNING_EPOCH = 1420070400  # 2015-01-01 00:00 UTC: the MAVLink signing time base
KEY_LEN = 32
NEW_STREAM_WINDOW = 6000 * 1000  # one minute in 10 us units, as in the C library
_SIG_BLOCK = 13  # link id (1), timestamp (6), signature (6)
_MIN_SIGNED_LEN = 10 + 2 + _SIG_BLOCK

OK = "ok"
BAD_SIGNATURE = "bad signature"
REPLAY = "replayed timestamp"
OLD_TIMESTAMP = "new stream too old"

Stream = tuple[int, int, int]  # (system id, component id, link id)

UNSIGNED_ACCEPTED: dict[str, frozenset[int]] = {
    "px4": frozenset(
        {
            mavlink.MAVLINK_MSG_ID_RADIO_STATUS,
            mavlink.MAVLINK_MSG_ID_ADSB_VEHICLE,
            mavlink.MAVLINK_MSG_ID_COLLISION,
        }
    ),
    "ardupilot": frozenset({mavlink.MAVLINK_MSG_ID_RADIO_STATUS}),
}
"""Message ids a signing vehicle still accepts unsigned (or badly signed), per flavor."""


class SigningError(ValueError):
    """A signing key that cannot be used."""


def signing_timestamp() -> int:
    """Now in MAVLink signing units: 10 us since 2015-01-01 (wall clock, not sim time)."""
    return int((max(time.time(), SIGNING_EPOCH) - SIGNING_EPOCH) * 100_000)


def parse_signing_key(value: bytes | bytearray | str) -> bytes:
    """A 32-byte signing key from raw bytes, 64 hex digits, or a passphrase (SHA-256 of its
    UTF-8 text, as MAVProxy's ``signing setup`` and QGroundControl derive it).

    Text is stripped of surrounding whitespace first; bytes must be exactly 32 long.
    """
    if isinstance(value, bytes | bytearray):
        if len(value) != KEY_LEN:
            raise SigningError(f"signing key must be {KEY_LEN} bytes, got {len(value)}")
        return bytes(value)
    if not isinstance(value, str):
        raise SigningError(f"signing key must be bytes or text, got {type(value).__name__}")
    text = value.strip()
    if len(text) == 2 * KEY_LEN:
        try:
            return bytes.fromhex(text)
        except ValueError:
            pass  # 64 characters that are not hex: a passphrase
    if not text:
        raise SigningError("empty signing key")
    return hashlib.sha256(text.encode()).digest()


def read_signing_key_file(path: str | Path) -> bytes:
    """The key held in a file: exactly 32 bytes are the raw key; anything else is text
    (whitespace stripped), 64 hex digits or a passphrase."""
    path = Path(path)
    try:
        data = path.read_bytes()
    except OSError as e:
        raise SigningError(f"cannot read signing key file {path}: {e.strerror or e}") from e
    if len(data) == KEY_LEN:
        return data
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError:
        raise SigningError(
            f"signing key file {path}: {len(data)} bytes of binary data; expected {KEY_LEN} "
            "raw bytes, 64 hex digits or a passphrase"
        ) from None
    if not text.strip():
        raise SigningError(f"signing key file {path} is empty")
    return parse_signing_key(text)


def new_signing(
    key: bytes, accepted_unsigned: frozenset[int], link_id: int = 0
) -> mavlink.MAVLinkSigning:
    """Signing state of one vehicle link (like the one ``mavlink_signing_t`` of a channel in
    the C library): its encoder signs with it, :func:`verify` checks incoming frames against
    it (the parsers get no key), and a good signed frame moves the outgoing timestamp forward.
    ``allow_unsigned_callback`` is kept for reference: the link applies ``accepted_unsigned``."""
    s = mavlink.MAVLinkSigning()
    s.secret_key = key
    s.link_id = link_id
    s.timestamp = signing_timestamp()
    s.sign_outgoing = True
    s.allow_unsigned_callback = lambda _mav, msg_id: msg_id in accepted_unsigned
    return s


def signed_frame(frame: bytes) -> bool:
    """A MAVLink 2 frame whose header flags a signature block."""
    return len(frame) > 2 and frame[0] == mavlink.PROTOCOL_MARKER_V2 and bool(frame[2] & 1)


def check_signature(
    key: bytes, frame: bytes, streams: Mapping[Stream, int], local_timestamp: int
) -> tuple[str, Stream, int]:
    """Verdict on a signed frame, in the C library's order: the signature (SHA-256 of key,
    frame up to the link id and timestamp, first 6 bytes), then the stream's timestamp.  Pure:
    returns (status, stream, timestamp) and leaves recording an :data:`OK` one to the caller."""
    if len(frame) < _MIN_SIGNED_LEN or not signed_frame(frame):
        return BAD_SIGNATURE, (0, 0, 0), 0
    block = frame[-_SIG_BLOCK:]
    stream = (frame[5], frame[6], block[0])
    ts = int.from_bytes(block[1:7], "little")
    if hashlib.sha256(key + frame[:-6]).digest()[:6] != frame[-6:]:
        return BAD_SIGNATURE, stream, ts
    last = streams.get(stream)
    if last is None:
        if ts + NEW_STREAM_WINDOW < local_timestamp:
            return OLD_TIMESTAMP, stream, ts
    elif ts <= last:
        return REPLAY, stream, ts
    return OK, stream, ts


def verify(signing: mavlink.MAVLinkSigning, frame: bytes) -> str:
    """Check a signed frame against a link's signing state (key, ``stream_timestamps`` keyed
    by :data:`Stream`, local ``timestamp``); only an :data:`OK` frame updates that state."""
    assert signing.secret_key is not None
    streams = signing.stream_timestamps
    status, stream, ts = check_signature(signing.secret_key, frame, streams, signing.timestamp)
    if status == OK:
        streams[stream] = ts
        signing.timestamp = max(signing.timestamp, ts)
    return status
