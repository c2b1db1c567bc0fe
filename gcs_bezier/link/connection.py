"""One MAVLink 2 connection: codec, sender filtering, signing, message waiters.

:class:`MavConnection` owns a transport (:mod:`.transport`), encodes with a pymavlink
``MAVLink`` instance of its own system / component id and decodes with a robust parser:
garbage, bad CRCs, truncated frames and unknown ids are counted, never raised.

Who is heard: with ``peer_system`` set, only that system id (and ``peer_component``, 1 =
MAV_COMP_ID_AUTOPILOT1, unless None); without it, the connection locks onto the first autopilot
it hears (a HEARTBEAT from component ``peer_component`` whose ``autopilot`` is not
MAV_AUTOPILOT_INVALID) and ignores every other sender from then on.  Messages addressed to
another system (``target_system``) are ignored too.  On a listening UDP port the vehicle's
address is locked as well (:mod:`.peer`): frames with its id from any other address are
dropped, and two at once raise :attr:`MavConnection.duplicate_peer`.  Each reason has its
counter in :attr:`MavConnection.stats`.

Signing (MAVLink 2): with a 32-byte ``signing_key`` every outgoing frame is signed by pymavlink
with this connection's own link id and a timestamp that never goes back, not even across runs
(:mod:`.signing`).  Incoming frames are checked by :mod:`.signing` as the C MAVLink library
does it, signature before timestamp, so that a forged frame changes no state.  Unsigned frames
are dropped unless ``allow_unsigned`` (RADIO_STATUS is always taken); badly signed ones (wrong
key, replayed or too old timestamp) always are.
"""

from __future__ import annotations

import asyncio
import hashlib
import logging
import os
from collections.abc import Callable
from pathlib import Path
from typing import Any

from pymavlink.dialects.v20 import common as mavlink

from . import signing as sig
from .errors import LinkError, LinkTimeout
from .hub import LinkHub
from .peer import DuplicatePeer, PeerLock
from .transport import Transport
from .url import LinkURL, parse_url

__all__ = ["MavConnection", "parse_signing_key", "signing_timestamp"]

log = logging.getLogger(__name__)

Message = Any  # a pymavlink MAVLink_message
Handler = Callable[[Message], None]

_MARKER_V1 = 0xFE

STAT_KEYS = (
    "rx_msgs",
    "rx_bytes",
    "tx_msgs",
    "tx_bytes",
    "tx_errors",
    "tx_no_peer",
    "bad_data",
    "bad_crc",
    "truncated",
    "unknown_id",
    "mavlink1",
    "foreign",
    "other_component",
    "not_for_us",
    "other_address",
    "unlocked",
    "unsigned_dropped",
    "bad_signature",
    "handler_errors",
)


signing_timestamp = sig.signing_timestamp


def parse_signing_key(value: bytes | str) -> bytes:
    """A 32-byte signing key from raw bytes, 64 hex digits, or a passphrase (SHA-256 of it,
    as MAVProxy's ``signing setup`` and QGroundControl derive it)."""
    if isinstance(value, bytes | bytearray):
        if len(value) != 32:
            raise LinkError(f"signing key must be 32 bytes, got {len(value)}")
        return bytes(value)
    text = value.strip()
    if len(text) == 64:
        try:
            return bytes.fromhex(text)
        except ValueError:
            pass
    if not text:
        raise LinkError("empty signing key")
    return hashlib.sha256(text.encode()).digest()


def read_signing_key_file(path: str | os.PathLike[str]) -> bytes:
    """The key in a key file: exactly 32 bytes are the raw key; anything else is text (64 hex
    digits or a passphrase, surrounding whitespace ignored). LinkError if unreadable or empty."""
    try:
        raw = Path(path).read_bytes()
    except OSError as exc:
        raise LinkError(f"cannot read signing key file {path} ({exc.strerror})") from None
    if len(raw) == 32:
        return raw
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError:
        raise LinkError(
            f"signing key file {path}: neither 32 raw bytes nor text ({len(raw)} bytes)"
        ) from None
    return parse_signing_key(text)


class MavConnection:
    """A MAVLink 2 connection to one peer system over one transport."""

    def __init__(
        self,
        url: str | LinkURL,
        *,
        system_id: int = 254,
        component_id: int = mavlink.MAV_COMP_ID_MISSIONPLANNER,
        peer_system: int | None = None,
        peer_component: int | None = mavlink.MAV_COMP_ID_AUTOPILOT1,
        lock_on_autopilot: bool = True,
        signing_key: bytes | str | None = None,
        signing_link_id: int | None = None,
        allow_unsigned: bool = False,
        signing_state_dir: str | os.PathLike[str] | None = None,
        peer_timeout: float = 3.0,
    ) -> None:
        self.url = url if isinstance(url, LinkURL) else parse_url(url)
        for name, v in (("system id", system_id), ("component id", component_id)):
            if not 1 <= v <= 255:
                raise LinkError(f"{name} must be 1..255, got {v}")
        if peer_system is not None and not 1 <= peer_system <= 255:
            raise LinkError(f"vehicle system id must be 1..255, got {peer_system}")
        self.system_id = system_id
        self.component_id = component_id
        self.peer_system = peer_system
        self.peer_component = peer_component
        self.lock_on_autopilot = lock_on_autopilot
        self.peer_lock = PeerLock(peer_timeout)
        self.stats: dict[str, int] = dict.fromkeys(STAT_KEYS, 0)
        self._mav = mavlink.MAVLink(None, srcSystem=system_id, srcComponent=component_id)
        self.signing = signing_key is not None
        self.allow_unsigned = allow_unsigned
        self._checker: sig.SignatureChecker | None = None
        self._store: sig.TimestampStore | None = None
        self._own_link_id: int | None = None
        if signing_key is not None:
            self._setup_signing(parse_signing_key(signing_key), signing_link_id, signing_state_dir)
        self._hub: LinkHub | None = None
        self._handlers: list[Handler] = []
        self._waiters: list[tuple[Callable[[Message], bool], asyncio.Future[Message]]] = []
        self.opened = False

    def _setup_signing(
        self, key: bytes, link_id: int | None, state_dir: str | os.PathLike[str] | None
    ) -> None:
        """Sign outgoing frames (pymavlink) and check incoming ones (:mod:`.signing`); the
        parser keeps no key, so that pymavlink's own check never runs."""
        if link_id is None:
            try:
                link_id = self._own_link_id = sig.allocate_link_id()
            except ValueError as exc:
                raise LinkError(str(exc)) from None
        elif not 0 <= link_id <= 255:
            raise LinkError(f"signing link id must be 0..255, got {link_id}")
        self._store = sig.TimestampStore(key, state_dir)
        s = self._mav.signing
        s.secret_key = key
        s.link_id = link_id
        s.timestamp = self._store.start()
        s.sign_outgoing = True
        self._checker = sig.SignatureChecker(key, s.timestamp)

    @property
    def signing_link_id(self) -> int | None:
        """The link id this connection signs with (None without signing)."""
        return self._mav.signing.link_id if self.signing else None

    @property
    def tx_timestamp(self) -> int:
        """The timestamp the next signed frame goes out with (0 without signing)."""
        return self._mav.signing.timestamp if self.signing else 0

    # ------------------------------------------------------------------ lifecycle
    @property
    def transport(self) -> Transport:
        """The transport this connection sends on (shared with the other vehicles of its
        URL, :mod:`.hub`); LinkError before :meth:`open`."""
        if self._hub is None:
            raise LinkError(f"{self.url}: not open")
        return self._hub.transport

    @property
    def hub(self) -> LinkHub | None:
        """The shared transport this connection is on (None before :meth:`open`)."""
        return self._hub

    async def open(self) -> None:
        """Open the URL's transport, or join it if another vehicle's connection has (LinkError
        when it cannot be)."""
        if self._hub is None:
            self._hub = await LinkHub.attach(self)
        self.opened = True

    async def close(self) -> None:
        """Leave the transport (the last one closes it); pending waiters get LinkError.
        Idempotent."""
        if self._hub is not None:
            hub, self._hub = self._hub, None
            await hub.detach(self)
        if self._store is not None:
            self._store.save(self._mav.signing.timestamp)
        if self._own_link_id is not None:
            sig.release_link_id(self._own_link_id)
            self._own_link_id = None
        for _, fut in self._waiters:
            if not fut.done():
                fut.set_exception(LinkError(f"{self.url}: link closed"))
        self._waiters.clear()

    async def __aenter__(self) -> MavConnection:
        await self.open()
        return self

    async def __aexit__(self, *exc: object) -> None:
        await self.close()

    # ------------------------------------------------------------------ sending
    def send(self, msg: Message) -> bool:
        """Encode (and sign) one message and send it now; False when it could not go out."""
        mav = self._mav
        if self._checker is not None:
            s = mav.signing  # never behind the clock nor behind a timestamp accepted
            s.timestamp = max(s.timestamp, self._checker.timestamp, signing_timestamp())
        data = msg.pack(mav)
        if self._store is not None:
            self._store.save(mav.signing.timestamp, force=False)
        mav.seq = (mav.seq + 1) & 0xFF
        st = self.stats
        hub = self._hub
        if hub is None:
            st["tx_errors"] += 1
            return False
        t = hub.transport
        ok = hub.send(data, self.peer_lock.address)
        if ok:
            st["tx_msgs"] += 1
            st["tx_bytes"] += len(data)
        st["tx_errors"] = t.tx_errors
        st["tx_no_peer"] = t.tx_no_peer
        return ok

    @property
    def connected(self) -> bool:
        """True when sending can reach the peer (UDP in: after it was heard)."""
        if self._hub is None:
            return False
        t = self._hub.transport
        if t.needs_peer:
            return t.connected and self.peer_lock.address is not None
        return t.connected

    @property
    def duplicate_peer(self) -> DuplicatePeer | None:
        """Two addresses claiming the vehicle's system id at once (:mod:`.peer`), if heard."""
        return self.peer_lock.duplicate

    # ------------------------------------------------------------------ receiving
    def add_handler(self, handler: Handler) -> None:
        """Call ``handler(msg)`` for every accepted message (in the event loop, keep it short)."""
        self._handlers.append(handler)

    def remove_handler(self, handler: Handler) -> None:
        """Stop calling ``handler`` (no error if it was not registered)."""
        if handler in self._handlers:
            self._handlers.remove(handler)

    async def wait_message(
        self, predicate: Callable[[Message], bool], timeout: float, what: str = "message"
    ) -> Message:
        """The first accepted message from now on for which ``predicate`` is true."""
        fut: asyncio.Future[Message] = asyncio.get_running_loop().create_future()
        entry = (predicate, fut)
        self._waiters.append(entry)
        try:
            async with asyncio.timeout(timeout):  # not wait_for: it can lose a cancellation
                return await fut
        except TimeoutError:
            raise LinkTimeout(f"{self.url}: no {what} within {timeout:g} s") from None
        finally:
            if entry in self._waiters:
                self._waiters.remove(entry)

    def on_frame(self, m: Message, addr: Any, now: float) -> None:
        """One decoded frame from this connection's link (its hub routed it here)."""
        if self._accept(m, addr, now):
            self.stats["rx_msgs"] += 1
            self._dispatch(m)

    def _on_data(self, data: bytes, addr: Any) -> None:
        """Bytes as the transport delivers them (tests feed frames this way)."""
        if self._hub is None:
            self._hub = LinkHub(self.url)
            self._hub.conns.append(self)
        self._hub._on_data(data, addr)

    def _accept(self, m: Message, addr: Any, now: float) -> bool:
        st = self.stats
        mid = m.get_msgId()
        buf = bytes(m.get_msgbuf())
        if self._checker is not None and not self._authentic(m, buf):
            return False
        if buf and buf[0] == _MARKER_V1:
            st["mavlink1"] += 1
        src_sys = m.get_srcSystem()
        src_comp = m.get_srcComponent()
        if self.peer_system is None:
            if not self.lock_on_autopilot:
                pass
            elif (
                mid == mavlink.MAVLINK_MSG_ID_HEARTBEAT
                and (self.peer_component is None or src_comp == self.peer_component)
                and m.autopilot != mavlink.MAV_AUTOPILOT_INVALID
                and m.type != mavlink.MAV_TYPE_GCS
            ):
                self.peer_system = src_sys
                log.info("%s: locked onto system %d", self.url, src_sys)
            else:
                st["unlocked"] += 1
                return False
        elif src_sys != self.peer_system:
            st["foreign"] += 1
            return False
        if self.peer_component is not None and src_comp != self.peer_component:
            st["other_component"] += 1
            return False
        target = getattr(m, "target_system", 0)
        if target not in (0, self.system_id) and mid != mavlink.MAVLINK_MSG_ID_PING:
            st["not_for_us"] += 1
            return False
        if self.lock_on_autopilot or self.peer_system is not None:
            heartbeat = mid == mavlink.MAVLINK_MSG_ID_HEARTBEAT
            signed = bool(getattr(m, "_signed", False))
            if not self.peer_lock.admit(
                addr, now, heartbeat=heartbeat, signed=signed, signing=self.signing
            ):
                st["other_address"] += 1
                return False
        return True

    def _authentic(self, m: Message, buf: bytes) -> bool:
        """Signature check before anything else looks at the frame; counts what it drops."""
        checker = self._checker
        assert checker is not None
        if not sig.is_signed_frame(buf):
            if self.allow_unsigned or m.get_msgId() in sig.UNSIGNED_ACCEPTED:
                return True
            self.stats["unsigned_dropped"] += 1
            return False
        checker.timestamp = max(checker.timestamp, self._mav.signing.timestamp)
        status = checker.check(buf)
        if status != sig.OK:
            self.stats["bad_signature"] += 1
            log.debug("%s: dropped %s (%s)", self.url, m.get_type(), status)
            return False
        m._signed = True  # what get_signed() reports: verified here, not by pymavlink
        return True

    def _dispatch(self, m: Message) -> None:
        for h in self._handlers:
            try:
                h(m)
            except Exception:
                self.stats["handler_errors"] += 1
                if self.stats["handler_errors"] == 1:
                    log.exception("%s: handler failed on %s", self.url, m.get_type())
        if self._waiters:
            for pred, fut in list(self._waiters):
                if fut.done():
                    continue
                try:
                    if pred(m):
                        fut.set_result(m)
                except Exception as e:
                    fut.set_exception(e)
