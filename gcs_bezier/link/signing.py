"""MAVLink 2 signature checks done as the C MAVLink library does them, and our timestamps.

The C library (``mavlink_helpers.h``, ``mavlink_signature_check``; state types in
``mavlink_types.h``) first compares the signature, ``SHA-256(secret key + header + payload +
CRC + link id + timestamp)[:6]``, and only for a good one looks at the timestamp of the frame's
stream, keyed by (system id, component id, link id): a known stream needs a timestamp strictly
greater than its last one; a new stream is refused when its timestamp is more than one minute
behind the local timestamp (no bound ahead).  Only an accepted frame records the stream's
timestamp and moves the local timestamp forward to it, so a frame signed with another key
changes nothing.  pymavlink records the timestamp *before* comparing the signature: one forged
frame with a future timestamp would lock a stream out; it is therefore not asked to check.

Outgoing, the timestamp must never go back, not even across runs: it is the largest of the
clock (10 us units since 2015-01-01), the value persisted for the key (:class:`TimestampStore`)
and any timestamp accepted from the peer.  Each connection of one process signs with its own
link id (:func:`allocate_link_id`).
"""

from __future__ import annotations

import hashlib
import logging
import os
import time
from collections.abc import Mapping
from pathlib import Path

__all__ = [
    "BAD_SIGNATURE",
    "OK",
    "OLD_TIMESTAMP",
    "REPLAY",
    "UNSIGNED_ACCEPTED",
    "SignatureChecker",
    "TimestampStore",
    "allocate_link_id",
    "check_signature",
    "frame_signature",
    "is_signed_frame",
    "release_link_id",
    "signing_timestamp",
]

log = logging.getLogger(__name__)

SIGNING_EPOCH = 1420070400  # 2015-01-01 00:00 UTC: the MAVLink signing time base
NEW_STREAM_WINDOW = 6000 * 1000  # one minute in 10 us units, as in the C library
SIGNATURE_BLOCK_LEN = 13  # link id (1), timestamp (6), signature (6)
_HEADER_LEN_V2 = 10
_MARKER_V2 = 0xFD
_IFLAG_SIGNED = 0x01
_STATE_ENV = "GCS_BEZIER_STATE_DIR"

UNSIGNED_ACCEPTED = frozenset({109})
"""Message ids taken unsigned on a signing link: RADIO_STATUS, as the spec and MAVProxy allow."""

OK = "ok"
BAD_SIGNATURE = "bad signature"
REPLAY = "replayed timestamp"
OLD_TIMESTAMP = "new stream too old"

StreamKey = tuple[int, int, int]  # (system id, component id, link id)


def signing_timestamp() -> int:
    """Now in MAVLink signing units (10 us since 2015-01-01)."""
    return int((max(time.time(), SIGNING_EPOCH) - SIGNING_EPOCH) * 100_000)


def is_signed_frame(frame: bytes) -> bool:
    """A MAVLink 2 frame whose header says it carries a signature block."""
    return len(frame) > 2 and frame[0] == _MARKER_V2 and bool(frame[2] & _IFLAG_SIGNED)


def frame_signature(key: bytes, frame: bytes) -> bytes:
    """The 6 signature bytes a signed ``frame`` should end with under ``key``."""
    return hashlib.sha256(key + frame[:-6]).digest()[:6]


def stream_of(frame: bytes) -> tuple[StreamKey, int]:
    """(system id, component id, link id) and timestamp of a signed MAVLink 2 frame."""
    block = frame[-SIGNATURE_BLOCK_LEN:]
    return (frame[5], frame[6], block[0]), int.from_bytes(block[1:7], "little")


def check_signature(
    key: bytes, frame: bytes, streams: Mapping[StreamKey, int], local_timestamp: int
) -> tuple[str, StreamKey, int]:
    """Verdict on a signed frame, as ``mavlink_signature_check``: signature first, then the
    stream's timestamp.  Pure: returns (status, stream, timestamp); the caller records the
    stream's timestamp only when the status is :data:`OK`."""
    if len(frame) < _HEADER_LEN_V2 + 2 + SIGNATURE_BLOCK_LEN or not is_signed_frame(frame):
        return BAD_SIGNATURE, (0, 0, 0), 0
    stream, ts = stream_of(frame)
    if frame_signature(key, frame) != frame[-6:]:
        return BAD_SIGNATURE, stream, ts
    last = streams.get(stream)
    if last is None:
        if ts + NEW_STREAM_WINDOW < local_timestamp:
            return OLD_TIMESTAMP, stream, ts
    elif ts <= last:
        return REPLAY, stream, ts
    return OK, stream, ts


class SignatureChecker:
    """Incoming signature checks of one link: its key, streams and local timestamp (the C
    library's ``mavlink_signing_t`` + ``mavlink_signing_streams_t``)."""

    def __init__(self, key: bytes, timestamp: int = 0) -> None:
        self.key = key
        self.timestamp = timestamp
        self.streams: dict[StreamKey, int] = {}

    def check(self, frame: bytes) -> str:
        """Check a signed frame; only an :data:`OK` one updates the stream and timestamp."""
        status, stream, ts = check_signature(self.key, frame, self.streams, self.timestamp)
        if status == OK:
            self.streams[stream] = ts
            self.timestamp = max(self.timestamp, ts)
        return status


# ------------------------------------------------------------------------------- link ids
_link_ids: set[int] = set()


def allocate_link_id() -> int:
    """The lowest signing link id no live connection of this process uses (0..255)."""
    for i in range(256):
        if i not in _link_ids:
            _link_ids.add(i)
            return i
    raise ValueError("all 256 signing link ids are in use")


def release_link_id(link_id: int) -> None:
    """Give back a link id from :func:`allocate_link_id` (no error if it was not taken)."""
    _link_ids.discard(link_id)


# ------------------------------------------------------------------------------ timestamps
def default_state_dir() -> Path:
    """Where signing timestamps persist: ``$GCS_BEZIER_STATE_DIR``, else the XDG state
    directory (``$XDG_STATE_HOME`` or ``~/.local/state``) / gcs-bezier."""
    if os.environ.get(_STATE_ENV):
        return Path(os.environ[_STATE_ENV])
    base = os.environ.get("XDG_STATE_HOME") or Path.home() / ".local" / "state"
    return Path(base) / "gcs-bezier"


class TimestampStore:
    """The last outgoing signing timestamp used with one key, kept in a small text file named
    after a hash of the key (never the key itself).  I/O errors are logged, not raised."""

    SAVE_EVERY = 10.0  # s between periodic saves while sending

    def __init__(self, key: bytes, directory: str | os.PathLike[str] | None = None) -> None:
        name = hashlib.sha256(b"gcs-bezier signing timestamp\0" + key).hexdigest()[:20]
        self.path = Path(directory if directory is not None else default_state_dir()) / (
            f"signing-{name}.ts"
        )
        self._saved_at = 0.0
        self._warned = False

    def load(self) -> int:
        """The persisted timestamp (0 when there is none or it cannot be read)."""
        try:
            return int(self.path.read_text().strip())
        except (OSError, ValueError):
            return 0

    def start(self) -> int:
        """The first outgoing timestamp: after the persisted one and not behind the clock."""
        return max(self.load() + 1, signing_timestamp())

    def save(self, timestamp: int, *, force: bool = True) -> None:
        """Persist ``timestamp`` (never lowering what is stored); unless ``force``, at most
        every :attr:`SAVE_EVERY` seconds."""
        now = time.monotonic()
        if not force and now - self._saved_at < self.SAVE_EVERY:
            return
        self._saved_at = now
        value = max(timestamp, self.load())
        tmp = self.path.with_name(f"{self.path.name}.{os.getpid()}.tmp")
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            tmp.write_text(f"{value}\n")
            os.replace(tmp, self.path)
        except OSError as exc:
            if not self._warned:
                log.warning("cannot save signing timestamp to %s (%s)", self.path, exc)
                self._warned = True
