"""One transport shared by every vehicle behind it: a telemetry radio, a router, a UDP port.

Several drones of a mission may give the same link URL (each with its own ``system_id``):
their :class:`~.connection.MavConnection` objects then share one :class:`LinkHub`, which owns
the transport (one socket, one TCP stream, one serial port), parses what arrives once (a
byte stream has one parser, however many vehicles speak on it) and hands every frame to the
connection of its source system id; frames of a system no connection claims go to a
connection still waiting to lock onto an autopilot, if there is one, else they are counted
as foreign by all and handed to :attr:`LinkHub.foreign_handlers` (traffic, :mod:`.traffic`).
Taps see the raw traffic of the link whoever it is for: :attr:`LinkHub.rx_taps` every frame
parsed (before routing, unknown message ids included), :attr:`LinkHub.tx_taps` every frame
sent (the ``.tlog``, :mod:`.tlog`, and the ground-station forward, :mod:`.forward`).
Each connection sends on the shared transport, to its own vehicle's
locked address (a listening UDP port may hear several vehicles from several addresses).

Hubs are found by URL (the same URL, the same hub) for as long as a connection holds one; the
last to leave closes the transport.
"""

from __future__ import annotations

import asyncio
import logging
import time
from collections.abc import Callable
from typing import TYPE_CHECKING, Any

from pymavlink.dialects.v20 import common as mavlink

from .errors import LinkError
from .transport import Transport, open_transport
from .url import LinkURL

if TYPE_CHECKING:
    from .connection import MavConnection

__all__ = ["LinkHub"]

log = logging.getLogger(__name__)

_INITIAL_EXPECTED = mavlink.HEADER_LEN_V1 + 2


def new_parser() -> mavlink.MAVLink:
    """A pymavlink decoder that reports bad data instead of raising."""
    p = mavlink.MAVLink(None)
    p.robust_parsing = True
    return p


def reset_parser(p: mavlink.MAVLink) -> None:
    """Drop whatever partial frame ``p`` holds (a new byte stream, or garbage)."""
    p.buf = bytearray()
    p.buf_index = 0
    p.expected_length = _INITIAL_EXPECTED


class LinkHub:
    """The shared transport of one URL and the connections on it (module docstring)."""

    _open: dict[LinkURL, LinkHub] = {}

    def __init__(self, url: LinkURL) -> None:
        self.url = url
        self.transport: Transport = open_transport(url)
        self.conns: list[MavConnection] = []
        self._parser = new_parser()
        self._opening: asyncio.Future[None] | None = None
        #: ``handler(msg, monotonic_time)`` for every frame of a system no connection claims
        self.foreign_handlers: list[Callable[[Any, float], None]] = []
        #: ``tap(msg, monotonic_time)`` for every frame parsed, before routing
        self.rx_taps: list[Callable[[Any, float], None]] = []
        #: ``tap(frame_bytes)`` for every frame sent
        self.tx_taps: list[Callable[[bytes], None]] = []

    # ------------------------------------------------------------------ registry
    @classmethod
    async def attach(cls, conn: MavConnection) -> LinkHub:
        """The hub of ``conn.url``, opened (LinkError when it cannot be), with ``conn`` on it.
        Two connections for the same vehicle on one link are refused."""
        hub = cls._open.get(conn.url)
        if hub is None:
            hub = cls._open[conn.url] = cls(conn.url)
        hub._check_joins(conn)
        hub.conns.append(conn)
        if len(hub.conns) > 1:
            log.info("%s: shared by %d vehicles", conn.url, len(hub.conns))
        try:
            await hub._ensure_open()
        except BaseException:
            hub.conns.remove(conn)
            if not hub.conns and cls._open.get(conn.url) is hub:
                del cls._open[conn.url]
            raise
        return hub

    def _check_joins(self, conn: MavConnection) -> None:
        for other in self.conns:
            if conn.peer_system is None or other.peer_system is None:
                raise LinkError(
                    f"{self.url}: several vehicles on one link need each their system_id"
                )
            if other.peer_system == conn.peer_system:
                raise LinkError(f"{self.url}: two drones with system id {conn.peer_system}")

    async def _ensure_open(self) -> None:
        if self._opening is None:
            self._opening = asyncio.ensure_future(
                self.transport.open(self._on_data, self._on_reset)
            )
        await asyncio.shield(self._opening)

    async def detach(self, conn: MavConnection) -> None:
        """``conn`` leaves; the last one closes the transport."""
        if conn in self.conns:
            self.conns.remove(conn)
        if not self.conns:
            if LinkHub._open.get(self.url) is self:
                del LinkHub._open[self.url]
            await self.transport.close()

    # ------------------------------------------------------------------ receiving
    def _on_reset(self) -> None:
        reset_parser(self._parser)

    def _count(self, key: str, n: int = 1) -> None:
        for c in self.conns:
            c.stats[key] += n

    def _on_data(self, data: bytes, addr: Any) -> None:
        self._count("rx_bytes", len(data))
        parser = self._parser
        try:
            msgs = parser.parse_buffer(data) or []
        except Exception:  # pymavlink raised despite robust parsing: drop what it holds
            self._count("bad_data")
            reset_parser(parser)
            msgs = []
        if self.transport.datagram and parser.buf_len() > 0:
            self._count("truncated")  # a datagram holds whole frames
            reset_parser(parser)
        now = time.monotonic()
        for m in msgs:
            mid = m.get_msgId()
            if mid == mavlink.MAVLINK_MSG_ID_BAD_DATA:
                self._count("bad_crc" if "CRC" in str(getattr(m, "reason", "")) else "bad_data")
                continue
            if self.rx_taps:
                self._tap(self.rx_taps, m, now)
            if isinstance(m, mavlink.MAVLink_unknown):
                self._count("unknown_id")
            else:
                self._route(m, addr, now)

    def _tap(self, taps: list[Callable[..., None]], *args: Any) -> None:
        for tap in taps:
            try:
                tap(*args)
            except Exception:
                self._count("handler_errors")
                log.exception("%s: tap failed", self.url)

    def _route(self, m: Any, addr: Any, now: float) -> None:
        src = m.get_srcSystem()
        waiting = None
        for c in self.conns:
            if c.peer_system == src:
                c.on_frame(m, addr, now)
                return
            if c.peer_system is None:
                waiting = c
        if waiting is not None:
            waiting.on_frame(m, addr, now)  # it may lock onto this one (or count it)
        else:
            self._count("foreign")
            for h in self.foreign_handlers:
                try:
                    h(m, now)
                except Exception:
                    self._count("handler_errors")
                    log.exception("%s: foreign-frame handler failed", self.url)

    # ------------------------------------------------------------------ sending
    def send(self, data: bytes, addr: Any = None) -> bool:
        """Send on the shared transport (to ``addr`` on a listening UDP port); the
        :attr:`tx_taps` see what went out."""
        ok = self.transport.send(data, addr)
        if ok and self.tx_taps:
            self._tap(self.tx_taps, data)
        return ok

    @classmethod
    def shared(cls, url: LinkURL) -> int:
        """How many connections hold the hub of ``url`` now (0: none is open)."""
        hub = cls._open.get(url)
        return len(hub.conns) if hub is not None else 0
