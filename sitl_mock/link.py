"""MAVLink 2 transports of one mock vehicle: PX4-SITL-like UDP and ArduPilot-SITL-like TCP.

Both are asyncio protocols driven by the event loop (no polling).  Decoding uses pymavlink with
robust parsing: garbage, truncated frames, bad CRCs, unknown message ids and messages addressed
to other systems are counted in :class:`LinkStats` and never reach the vehicle.  Faults
(:mod:`sitl_mock.faults`) are applied here, per MAVLink message, in both directions.

With a signing key (:mod:`sitl_mock.signing`) every frame sent is signed, and incoming frames
that are unsigned or badly signed are dropped and counted (``unsigned_dropped``,
``bad_signature``) unless their message id is on the flavor's accept list
(``unsigned_accepted``).

A UDP vehicle answers one peer: the first address that sends it a valid frame, moved only by a
valid frame from another address (see :class:`UdpLink`).
"""

from __future__ import annotations

import asyncio
import logging
from collections.abc import Callable, Iterable
from typing import Any, Protocol

from pymavlink.dialects.v20 import common as mavlink

from . import framing
from .faults import Faults
from .shared import SharedTcp, SharedUdp
from .signing import OK, new_signing, signed_frame, signing_timestamp, verify

__all__ = ["Clock", "LinkStats", "VehicleLink", "UdpLink", "TcpLink", "Handler"]

log = logging.getLogger(__name__)

Handler = Callable[[Any], Iterable[Any]]
"""Called with each decoded message for this vehicle; returns the replies to send."""

_MARKER_V1 = 0xFE
_MARKER_V2 = 0xFD
_INITIAL_EXPECTED = mavlink.HEADER_LEN_V1 + 2
_TCP_MAX_BUFFER = 256 * 1024


class Clock(Protocol):
    """Sim clock of the fleet."""

    speed_factor: float

    def now(self) -> float:
        """Sim seconds since the mock started."""
        ...


class LinkStats(dict):
    """Per-vehicle link counters; a dict so that it prints and merges easily."""

    KEYS = (
        "rx_msgs",
        "rx_bytes",
        "tx_msgs",
        "tx_bytes",
        "garbage",
        "bad_crc",
        "bad_frame",
        "truncated",
        "unknown_id",
        "mavlink1",
        "foreign",
        "unsigned_dropped",
        "bad_signature",
        "unsigned_accepted",
        "dropped_in",
        "dropped_out",
        "silent_in",
        "silent_out",
        "duplicated",
        "reordered",
        "send_errors",
        "handler_errors",
        "clients",
        "peer_changes",
    )

    def __init__(self) -> None:
        super().__init__((k, 0) for k in self.KEYS)

    def inc(self, key: str, n: int = 1) -> None:
        """Add n to a counter."""
        self[key] = self.get(key, 0) + n


def new_parser() -> mavlink.MAVLink:
    """A pymavlink parser that returns bad data instead of raising."""
    p = mavlink.MAVLink(None)
    p.robust_parsing = True
    return p


def reset_parser(p: mavlink.MAVLink) -> None:
    """Drop whatever partial frame a parser holds."""
    p.buf = bytearray()
    p.buf_index = 0
    p.expected_length = _INITIAL_EXPECTED


def decode_datagram(p: mavlink.MAVLink, data: bytes) -> list[Any] | None:
    """A datagram that is one whole unsigned MAVLink 2 frame, decoded as ``p.parse_buffer``
    would (the same ``p.decode``, without the byte-by-byte buffering); None for anything
    else, bad CRCs included, which ``parse_buffer`` then classifies."""
    n = len(data)
    if n < 12 or data[0] != _MARKER_V2 or data[2] != 0 or data[1] + 12 != n or p.buf_len():
        return None
    m = framing.unpack(data)
    if m is not None:
        return [m]
    try:
        return [p.decode(bytearray(data))]
    except mavlink.MAVError:
        return None


class VehicleLink:
    """Encoding, decoding and faults of one vehicle's link; transports subclass it."""

    kind = "?"

    def __init__(
        self,
        sysid: int,
        compid: int,
        handler: Handler,
        clock: Clock,
        faults: Faults | None = None,
        signing_key: bytes | None = None,
        accepted_unsigned: frozenset[int] = frozenset(),
    ) -> None:
        self.sysid = sysid
        self.compid = compid
        self.handler = handler
        self.clock = clock
        self.faults = faults if faults is not None else Faults()
        self.stats = LinkStats()
        self.rebooting = False
        # pymavlink signing state shared by the encoder and the parsers (None: no signing).
        self.signing: mavlink.MAVLinkSigning | None = None
        if signing_key is not None:
            self.signing = new_signing(signing_key, accepted_unsigned)
        self._encoder = self._new_encoder()
        self._held: bytes | None = None
        self._held_timer: asyncio.TimerHandle | None = None
        self._loop: asyncio.AbstractEventLoop | None = None
        self._closed = False

    def _count_sent(self, data: bytes, msgs: int = 1) -> None:
        self.stats["tx_msgs"] += msgs
        self.stats["tx_bytes"] += len(data)

    def _write_all(self, frames: list[bytes]) -> None:
        """Frames sent together (one step's telemetry): one by one, as datagrams go."""
        for data in frames:
            self._write(data)

    # ------------------------------------------------------------------ lifecycle
    async def start(self) -> None:
        """Open the transport."""
        self._loop = asyncio.get_running_loop()

    async def close(self) -> None:
        """Close the transport."""
        self._closed = True
        if self._held_timer is not None:
            self._held_timer.cancel()

    @property
    def url(self) -> str:
        """Where a ground station finds this vehicle (MAVSDK form)."""
        raise NotImplementedError

    @property
    def pymavlink_url(self) -> str:
        """Where a ground station finds this vehicle (pymavlink ``mavutil`` form)."""
        raise NotImplementedError

    def _new_encoder(self) -> mavlink.MAVLink:
        enc = mavlink.MAVLink(None, srcSystem=self.sysid, srcComponent=self.compid)
        if self.signing is not None:
            enc.signing = self.signing
        return enc

    def make_parser(self) -> mavlink.MAVLink:
        """A robust parser for one ground connection.  It has no key: signatures are checked
        by :meth:`_check_signature` (pymavlink's check would be poisoned by forged frames)."""
        return new_parser()

    def reset_encoder(self) -> None:
        """Restart the outgoing sequence numbers, as after a reboot (which also forgets the
        last signing timestamp seen per incoming stream; the outgoing one never goes back)."""
        self._encoder = self._new_encoder()
        if self.signing is not None:
            self.signing.stream_timestamps.clear()

    def silent(self, now: float) -> bool:
        """True when nothing goes in or out (outage window or reboot)."""
        return self.rebooting or (bool(self.faults.outages) and self.faults.in_outage(now))

    # ------------------------------------------------------------------ outgoing
    def send(self, msgs: Iterable[Any]) -> None:
        """Encode and send messages from the vehicle, through the faults."""
        if self._closed:
            return
        if self.signing is not None:
            s = self.signing  # never behind the clock, e.g. after a long quiet spell
            now_ts = signing_timestamp()
            if now_ts > s.timestamp:
                s.timestamp = now_ts
        f = self.faults
        if not f.active and not self.rebooting:
            self._write_all([self._encode(m) for m in msgs])
            return
        now = self.clock.now()
        for m in msgs:
            if self.silent(now):
                self.stats.inc("silent_out")
                continue
            if f.loss_out and f.rng_out.random() < f.loss_out:
                self.stats.inc("dropped_out")
                continue
            if f.noise_pos or f.noise_vel:
                f.add_noise(m)
            data = self._encode(m)
            copies = 1
            if f.duplicate and f.rng_out.random() < f.duplicate:
                copies = 2
                self.stats.inc("duplicated")
            delay = f.delay_out()
            for _ in range(copies):
                if f.reorder and self._held is None and f.rng_out.random() < f.reorder:
                    self._hold(data)
                    continue
                self._emit(data, delay)

    def _encode(self, m: Any) -> bytes:
        enc = self._encoder
        data = framing.pack(m, enc)
        enc.seq = (enc.seq + 1) & 0xFF
        return data

    def _emit(self, data: bytes, delay: float) -> None:
        if delay > 0 and self._loop is not None:
            self._loop.call_later(delay / self.clock.speed_factor, self._write_later, data)
        else:
            self._write(data)
        if self._held is not None:
            # The held packet goes out right after this one: the two arrive swapped.
            held, self._held = self._held, None
            if self._held_timer is not None:
                self._held_timer.cancel()
                self._held_timer = None
            self.stats.inc("reordered")
            self._emit(held, delay)

    def _hold(self, data: bytes) -> None:
        self._held = data
        if self._loop is not None:
            # Never hold a packet for ever when nothing follows it.
            self._held_timer = self._loop.call_later(
                0.2 / self.clock.speed_factor, self._release_held
            )

    def _release_held(self) -> None:
        self._held_timer = None
        if self._held is not None:
            held, self._held = self._held, None
            self._write_later(held)

    def _write_later(self, data: bytes) -> None:
        if not self._closed:
            self._write(data)

    def _write(self, data: bytes) -> None:
        raise NotImplementedError

    # ------------------------------------------------------------------ incoming
    def receive(self, data: bytes, parser: mavlink.MAVLink, datagram: bool) -> bool:
        """Feed bytes from a ground station; one UDP datagram, or a chunk of a TCP stream.

        Returns whether a valid frame was among them (see :meth:`authentic`)."""
        msgs, valid = self._decode(data, parser, datagram)
        self._deliver(msgs)
        return valid

    def authentic(self, m: Any) -> bool:
        """A whole frame of a known message with a good CRC, and signed with a good signature
        when this link signs (an unsigned frame let through by the accept list is not)."""
        if m.get_msgId() == mavlink.MAVLINK_MSG_ID_BAD_DATA or isinstance(
            m, mavlink.MAVLink_unknown
        ):
            return False  # unknown ids are returned by pymavlink before any CRC check
        return self.signing is None or bool(m.get_signed())

    def _decode(
        self, data: bytes, parser: mavlink.MAVLink, datagram: bool
    ) -> tuple[list[Any], bool]:
        """Parse and classify: the messages for this vehicle, and whether a frame was valid."""
        st = self.stats
        st["rx_bytes"] += len(data)
        msgs = decode_datagram(parser, data) if datagram else None
        if msgs is None:
            try:
                msgs = parser.parse_buffer(data) or []
            except Exception:  # pymavlink raised despite robust parsing: drop the frame
                st.inc("bad_frame")
                reset_parser(parser)
                msgs = []
        if datagram and parser.buf_len() > 0:
            # A datagram holds whole frames: what is left is a truncated one.
            st.inc("truncated")
            reset_parser(parser)
        valid = False
        accepted = []
        for m in msgs:
            m = self._check_signature(m)
            valid = valid or self.authentic(m)
            if self._accept(m):
                accepted.append(m)
        return accepted, valid

    def _check_signature(self, m: Any) -> Any:
        """The message, marked signed when its signature verifies; a MAVLink_bad_data in its
        place when it is unsigned or badly signed and not on the accept list."""
        s = self.signing
        if s is None or isinstance(m, mavlink.MAVLink_bad_data | mavlink.MAVLink_unknown):
            return m
        buf = bytes(m.get_msgbuf())
        if signed_frame(buf) and verify(s, buf) == OK:
            m._signed = True  # what get_signed() reports: verified by us, not by pymavlink
            return m
        if s.allow_unsigned_callback is not None and s.allow_unsigned_callback(None, m.get_msgId()):
            return m  # the flavor's accept list, asked for unsigned and badly signed alike
        return mavlink.MAVLink_bad_data(bytearray(buf), "Invalid signature")

    def _deliver(self, msgs: list[Any]) -> None:
        for m in msgs:
            self.stats["rx_msgs"] += 1
            self._incoming(m)

    def _accept(self, m: Any) -> bool:
        st = self.stats
        mid = m.get_msgId()
        if mid == mavlink.MAVLINK_MSG_ID_BAD_DATA:
            reason = str(getattr(m, "reason", ""))
            if reason == "Invalid signature":
                # Refused by pymavlink's signature check (only asked when signing).
                buf = bytes(m.data)
                signed = len(buf) > 2 and buf[0] == _MARKER_V2 and buf[2] & 1
                st.inc("bad_signature" if signed else "unsigned_dropped")
            elif reason.startswith("Bad prefix"):
                st.inc("garbage")
            elif "CRC" in reason:
                st.inc("bad_crc")
            else:
                st.inc("bad_frame")
            return False
        if isinstance(m, mavlink.MAVLink_unknown):
            st.inc("unknown_id")
            return False
        if self.signing is not None and not m.get_signed():
            st.inc("unsigned_accepted")  # let through by the flavor's accept list
        buf = m.get_msgbuf()
        if buf and buf[0] == _MARKER_V1:
            st.inc("mavlink1")
        target = getattr(m, "target_system", 0)
        if target not in (0, self.sysid):
            st.inc("foreign")
            return False
        return True

    def _incoming(self, m: Any) -> None:
        f = self.faults
        if f.active or self.rebooting:
            now = self.clock.now()
            if self.silent(now):
                self.stats.inc("silent_in")
                return
            if f.loss_in and f.rng_in.random() < f.loss_in:
                self.stats.inc("dropped_in")
                return
            delay = f.delay_in()
            if delay > 0 and self._loop is not None:
                self._loop.call_later(delay / self.clock.speed_factor, self._dispatch, m)
                return
        self._dispatch(m)

    def _dispatch(self, m: Any) -> None:
        if self._closed:
            return
        try:
            replies = list(self.handler(m))
        except Exception:
            self.stats.inc("handler_errors")
            if self.stats["handler_errors"] == 1:
                log.exception("sysid %d: vehicle failed to handle %s", self.sysid, m.get_type())
            return
        if replies:
            self.send(replies)


class _UdpProtocol(asyncio.DatagramProtocol):
    def __init__(self, link: UdpLink) -> None:
        self.link = link

    def datagram_received(self, data: bytes, addr: tuple[str, int]) -> None:
        self.link.datagram(data, addr)

    def error_received(self, exc: Exception) -> None:
        # ICMP port unreachable when no ground station listens yet: normal.
        self.link.stats.inc("send_errors")


class UdpLink(VehicleLink):
    """PX4-SITL-like UDP: sends from its own socket to ``remote``, its one peer.

    ``remote`` starts as the configured ``host:remote_port`` (14540+i), where the vehicle talks
    before any ground station does.  The first address that sends a valid frame becomes the
    peer (``peer``, None until then); the peer moves to another address only when a valid frame
    comes from there.  Valid: parsed whole, known message id, good CRC and, when signing, signed
    with a good signature (see :meth:`VehicleLink.authentic`; a foreign target system is still
    valid).  Garbage, truncated frames, bad CRCs, unknown ids, unsigned or badly signed frames
    never move it, and nothing moves it while the link is silent (outage or reboot).  Counted:
    ``clients`` (distinct addresses that have been the peer) and ``peer_changes`` (times the
    peer moved from one ground address to another).
    """

    kind = "udp"

    def __init__(
        self,
        sysid: int,
        compid: int,
        handler: Handler,
        clock: Clock,
        faults: Faults | None = None,
        *,
        host: str = "127.0.0.1",
        remote_port: int = 14540,
        local_port: int = 0,
        signing_key: bytes | None = None,
        accepted_unsigned: frozenset[int] = frozenset(),
        shared: SharedUdp | None = None,
    ) -> None:
        super().__init__(sysid, compid, handler, clock, faults, signing_key, accepted_unsigned)
        self.shared = shared
        self.host = host
        self.remote_port = remote_port
        self.local_port = local_port
        self.remote: tuple[str, int] = (host, remote_port)
        self._transport: asyncio.DatagramTransport | None = None
        self._parser = self.make_parser()
        self.peer: tuple[str, int] | None = None
        self._peers: set[tuple[str, int]] = set()

    async def start(self) -> None:
        await super().start()
        assert self._loop is not None
        if self.shared is not None:
            self._transport = await self.shared.join(self)
        else:
            self._transport, _ = await self._loop.create_datagram_endpoint(
                lambda: _UdpProtocol(self), local_addr=(self.host, self.local_port)
            )
        self.local_port = self._transport.get_extra_info("sockname")[1]

    async def close(self) -> None:
        await super().close()
        if self.shared is not None:
            await self.shared.leave(self)
        elif self._transport is not None:
            self._transport.close()
        self._transport = None

    @property
    def url(self) -> str:
        return f"udpin://0.0.0.0:{self.remote_port}"

    @property
    def pymavlink_url(self) -> str:
        return f"udpin:{self.host}:{self.remote_port}"

    def datagram(self, data: bytes, addr: tuple[str, int]) -> None:
        """One datagram from a ground station (or anyone): a valid frame makes addr the peer,
        before its messages are handled, so that the replies go there."""
        msgs, valid = self._decode(data, self._parser, datagram=True)
        if valid and addr != self.peer and not self.silent(self.clock.now()):
            self._set_peer(addr)
        self._deliver(msgs)

    def _set_peer(self, addr: tuple[str, int]) -> None:
        if self.peer is not None:
            self.stats.inc("peer_changes")
            log.info("sysid %d: UDP peer %s:%d -> %s:%d", self.sysid, *self.peer, *addr)
        self.peer = addr
        self.remote = addr
        if addr not in self._peers:
            self._peers.add(addr)
            self.stats["clients"] = len(self._peers)

    def _write(self, data: bytes) -> None:
        t = self._transport
        if t is None:
            return
        try:
            t.sendto(data, self.remote)
        except OSError:
            self.stats.inc("send_errors")
            return
        self._count_sent(data)


class TcpLink(VehicleLink):
    """ArduPilot-SITL-like TCP server; every connected client gets the vehicle's stream. The
    server is a :class:`~sitl_mock.shared.SharedTcp` of its own, or ``shared`` with other
    vehicles (one server for the fleet)."""

    kind = "tcp"

    def __init__(
        self,
        sysid: int,
        compid: int,
        handler: Handler,
        clock: Clock,
        faults: Faults | None = None,
        *,
        host: str = "127.0.0.1",
        port: int = 5760,
        signing_key: bytes | None = None,
        accepted_unsigned: frozenset[int] = frozenset(),
        shared: SharedTcp | None = None,
    ) -> None:
        super().__init__(sysid, compid, handler, clock, faults, signing_key, accepted_unsigned)
        self.server = shared if shared is not None else SharedTcp(host, port)
        self.host = host
        self.port = port

    async def start(self) -> None:
        await super().start()
        await self.server.join(self)
        self.port = self.server.port

    async def close(self) -> None:
        await super().close()
        await self.server.leave(self)

    @property
    def url(self) -> str:
        return f"tcpout://{self.host}:{self.port}"

    @property
    def pymavlink_url(self) -> str:
        return f"tcp:{self.host}:{self.port}"

    def _write(self, data: bytes) -> None:
        self._write_all([data])

    def _write_all(self, frames: list[bytes]) -> None:
        """One write per client for the frames of a step: a byte stream has no message
        boundaries to keep, and a write is a system call."""
        if not frames:
            return
        data = frames[0] if len(frames) == 1 else b"".join(frames)
        for w in self.server.writers:
            if w.is_closing():
                continue
            if w.transport.get_write_buffer_size() > _TCP_MAX_BUFFER:
                self.stats.inc("send_errors")  # client not reading: drop, as a full buffer would
                continue
            w.write(data)
            self._count_sent(data, len(frames))


def free_port_block(n: int, step: int = 1, host: str = "127.0.0.1") -> int:
    """A base port such that base + step*i (i < n) are free for UDP and TCP on ``host`` now.

    Taken below the kernel's ephemeral range, so that sockets bound to port 0 cannot take it
    in the meantime. For tests and demos that start a mock fleet next to a ground station.
    """
    import random
    import socket

    rng = random.Random()
    for _ in range(200):
        base = rng.randrange(20000, 32000 - step * n)
        ok = True
        for i in range(n):
            for kind in (socket.SOCK_DGRAM, socket.SOCK_STREAM):
                with socket.socket(socket.AF_INET, kind) as sock:
                    try:
                        sock.bind((host, base + step * i))
                    except OSError:
                        ok = False
            if not ok:
                break
        if ok:
            return base
    raise OSError(f"no block of {n} free ports (step {step}) on {host}")
