"""All the vehicles of a fleet behind one endpoint, as behind one telemetry radio or one
MAVLink router: one UDP socket (every vehicle sends from it to the ground's one port) or one
TCP server (every client gets every vehicle's stream). What arrives goes to every vehicle's
link, and each takes what is addressed to it (``target_system`` 0 or its own), exactly as
each vehicle behind a router does.
"""

from __future__ import annotations

import asyncio
import logging
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from .link import TcpLink, UdpLink

__all__ = ["SharedTcp", "SharedUdp"]

log = logging.getLogger(__name__)


class _SharedUdpProtocol(asyncio.DatagramProtocol):
    def __init__(self, owner: SharedUdp) -> None:
        self.owner = owner

    def datagram_received(self, data: bytes, addr: tuple[str, int]) -> None:
        for link in list(self.owner.links):
            link.datagram(data, addr)

    def error_received(self, exc: Exception) -> None:
        for link in self.owner.links:
            link.stats.inc("send_errors")


class SharedUdp:
    """One UDP socket on ``host:port`` (0: any free port) for several vehicle links."""

    def __init__(self, host: str = "127.0.0.1", port: int = 0) -> None:
        self.host = host
        self.port = port
        self.links: list[UdpLink] = []
        self.transport: asyncio.DatagramTransport | None = None
        self._lock = asyncio.Lock()

    async def join(self, link: UdpLink) -> asyncio.DatagramTransport:
        """``link`` sends and hears through the shared socket (opened by the first)."""
        async with self._lock:
            if self.transport is None:
                loop = asyncio.get_running_loop()
                self.transport, _ = await loop.create_datagram_endpoint(
                    lambda: _SharedUdpProtocol(self), local_addr=(self.host, self.port)
                )
                self.port = self.transport.get_extra_info("sockname")[1]
            self.links.append(link)
            return self.transport

    async def leave(self, link: UdpLink) -> None:
        """``link`` is closed; the last one closes the socket."""
        if link in self.links:
            self.links.remove(link)
        if not self.links and self.transport is not None:
            self.transport.close()
            self.transport = None


class SharedTcp:
    """One TCP server on ``host:port`` for one vehicle link or several: each client gets every
    vehicle's stream, and its bytes go to every vehicle (each with its own parser)."""

    def __init__(self, host: str = "127.0.0.1", port: int = 0) -> None:
        self.host = host
        self.port = port
        self.links: list[TcpLink] = []
        self.writers: list[asyncio.StreamWriter] = []
        self._server: asyncio.base_events.Server | None = None
        self._tasks: set[asyncio.Task[None]] = set()
        self._lock = asyncio.Lock()

    async def join(self, link: TcpLink) -> None:
        async with self._lock:
            if self._server is None:
                self._server = await asyncio.start_server(self._client, self.host, self.port)
                self.port = self._server.sockets[0].getsockname()[1]
            self.links.append(link)

    async def leave(self, link: TcpLink) -> None:
        if link in self.links:
            self.links.remove(link)
        if self.links or self._server is None:
            return
        server, self._server = self._server, None
        server.close()
        for w in self.writers:
            w.close()  # the client tasks see EOF and end by themselves
        if self._tasks:
            _, pending = await asyncio.wait(set(self._tasks), timeout=1.0)
            for t in pending:
                t.cancel()
            if pending:
                await asyncio.wait(pending, timeout=1.0)
        await server.wait_closed()

    async def _client(self, reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
        task = asyncio.current_task()
        if task is not None:
            self._tasks.add(task)
        self.writers.append(writer)
        parsers: dict[Any, Any] = {}
        for link in self.links:
            link.stats.inc("clients")
            parsers[link] = link.make_parser()
        try:
            while True:
                data = await reader.read(65536)
                if not data:
                    break
                for link in list(self.links):
                    link.receive(data, parsers.setdefault(link, link.make_parser()), False)
        except (ConnectionError, OSError):
            pass
        except asyncio.CancelledError:
            pass  # ended by leave(); returning normally keeps the server callback quiet
        finally:
            if writer in self.writers:
                self.writers.remove(writer)
            writer.close()
            if task is not None:
                self._tasks.discard(task)
