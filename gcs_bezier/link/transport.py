"""Non-blocking asyncio transports: UDP in / out, TCP client, serial.

A transport moves bytes only.  It is opened with a callback ``on_data(data, addr)`` that the
event loop calls for every datagram or chunk of a byte stream (no polling thread, no loop that
waits on a socket), and it sends with :meth:`Transport.send`, which never blocks: what cannot
be sent now is counted and dropped, as a radio would drop it.
"""

from __future__ import annotations

import asyncio
import errno
import logging
import os
from collections.abc import Callable
from typing import Any

from .errors import LinkError
from .url import LinkURL

__all__ = ["Transport", "UdpIn", "UdpOut", "TcpClient", "SerialPort", "open_transport"]

log = logging.getLogger(__name__)

OnData = Callable[[bytes, Any], None]
TCP_CONNECT_TIMEOUT = 5.0
TCP_RECONNECT_DELAY = 1.0
TCP_MAX_BUFFER = 256 * 1024
SERIAL_MAX_BACKLOG = 4096  # bytes of whole frames waiting behind a partly written one


def _os_error(url: LinkURL, e: OSError, what: str) -> LinkError:
    if e.errno == errno.EADDRINUSE:
        return LinkError(f"{url}: port {url.port} in use")
    if e.errno == errno.EADDRNOTAVAIL:
        return LinkError(f"{url}: address {url.host} not available on this machine")
    if e.errno == errno.ECONNREFUSED:
        return LinkError(f"{url}: connection refused (nothing listens on {url.host}:{url.port})")
    reason = e.strerror or str(e) or type(e).__name__
    return LinkError(f"{url}: cannot {what}: {reason}")


class Transport:
    """Base class; ``datagram`` tells whether one read holds whole frames, ``needs_peer``
    whether a send needs the address to send to (a listening UDP port)."""

    datagram = True
    needs_peer = False

    def __init__(self, url: LinkURL) -> None:
        self.url = url
        self.on_data: OnData = lambda data, addr: None
        self.on_reset: Callable[[], None] = lambda: None
        self.tx_bytes = 0
        self.tx_errors = 0
        self.tx_no_peer = 0
        self.closed = False

    async def open(self, on_data: OnData, on_reset: Callable[[], None] | None = None) -> None:
        """Open; ``on_data`` gets every chunk received, ``on_reset`` a new byte stream."""
        self.on_data = on_data
        if on_reset is not None:
            self.on_reset = on_reset

    def send(self, data: bytes, addr: Any = None) -> bool:
        """Send now without blocking (to ``addr`` where :attr:`needs_peer`); False (and
        counted) when it could not go out."""
        raise NotImplementedError

    @property
    def connected(self) -> bool:
        """True when sending can reach the other side."""
        return not self.closed

    async def close(self) -> None:
        """Close; idempotent."""
        self.closed = True


class _Datagram(asyncio.DatagramProtocol):
    def __init__(self, owner: _UdpBase) -> None:
        self.owner = owner

    def datagram_received(self, data: bytes, addr: Any) -> None:
        self.owner.on_data(data, addr)

    def error_received(self, exc: Exception) -> None:
        self.owner.tx_errors += 1  # ICMP port unreachable: nobody listens (yet)


class _UdpBase(Transport):
    def __init__(self, url: LinkURL) -> None:
        super().__init__(url)
        self._transport: asyncio.DatagramTransport | None = None
        self.peer: Any = None

    def send(self, data: bytes, addr: Any = None) -> bool:
        t = self._transport
        if t is None or t.is_closing():
            self.tx_errors += 1
            return False
        dest = addr if self.needs_peer else self.peer
        if dest is None:
            self.tx_no_peer += 1
            return False
        try:
            if isinstance(self, UdpOut):
                t.sendto(data)
            else:
                t.sendto(data, dest)
        except OSError:
            self.tx_errors += 1
            return False
        self.tx_bytes += len(data)
        return True

    @property
    def connected(self) -> bool:
        return not self.closed and self.peer is not None

    async def close(self) -> None:
        await super().close()
        if self._transport is not None:
            self._transport.close()
            self._transport = None


class UdpIn(_UdpBase):
    """Listen on HOST:PORT; each send goes to the address given (the vehicle's locked one:
    several vehicles may send to one port from several addresses)."""

    needs_peer = True

    async def open(self, on_data: OnData, on_reset: Callable[[], None] | None = None) -> None:
        await super().open(on_data, on_reset)
        loop = asyncio.get_running_loop()
        try:
            self._transport, _ = await loop.create_datagram_endpoint(
                lambda: _Datagram(self), local_addr=(self.url.host, self.url.port)
            )
        except OSError as e:
            raise _os_error(self.url, e, "listen") from None

    @property
    def connected(self) -> bool:
        return not self.closed and self._transport is not None


class UdpOut(_UdpBase):
    """Send to HOST:PORT from an ephemeral port; hear only what comes back from there."""

    async def open(self, on_data: OnData, on_reset: Callable[[], None] | None = None) -> None:
        await super().open(on_data, on_reset)
        loop = asyncio.get_running_loop()
        try:
            self._transport, _ = await loop.create_datagram_endpoint(
                lambda: _Datagram(self), remote_addr=(self.url.host, self.url.port)
            )
        except OSError as e:
            raise _os_error(self.url, e, "open a UDP socket") from None
        self.peer = (self.url.host, self.url.port)


class _Stream(asyncio.Protocol):
    def __init__(self, owner: TcpClient) -> None:
        self.owner = owner

    def data_received(self, data: bytes) -> None:
        self.owner.on_data(data, None)

    def connection_lost(self, exc: Exception | None) -> None:
        self.owner._lost()


class TcpClient(Transport):
    """TCP client; reconnects by itself (every second) when the server goes away."""

    datagram = False

    def __init__(self, url: LinkURL) -> None:
        super().__init__(url)
        self._transport: asyncio.Transport | None = None
        self._reconnect: asyncio.Task[None] | None = None
        self.reconnects = 0

    async def _connect(self) -> None:
        loop = asyncio.get_running_loop()
        transport, _ = await asyncio.wait_for(
            loop.create_connection(lambda: _Stream(self), self.url.host, self.url.port),
            TCP_CONNECT_TIMEOUT,
        )
        self._transport = transport  # type: ignore[assignment]

    async def open(self, on_data: OnData, on_reset: Callable[[], None] | None = None) -> None:
        await super().open(on_data, on_reset)
        try:
            await self._connect()
        except TimeoutError:
            raise LinkError(f"{self.url}: no answer within {TCP_CONNECT_TIMEOUT:g} s") from None
        except OSError as e:
            raise _os_error(self.url, e, "connect") from None

    def _lost(self) -> None:
        self._transport = None
        if not self.closed and self._reconnect is None:
            self._reconnect = asyncio.get_running_loop().create_task(self._reconnect_loop())

    async def _reconnect_loop(self) -> None:
        try:
            while not self.closed:
                await asyncio.sleep(TCP_RECONNECT_DELAY)
                try:
                    await self._connect()
                except (OSError, TimeoutError):
                    continue
                self.reconnects += 1
                self.on_reset()
                return
        finally:
            self._reconnect = None

    def send(self, data: bytes, addr: Any = None) -> bool:
        t = self._transport
        if t is None or t.is_closing() or t.get_write_buffer_size() > TCP_MAX_BUFFER:
            self.tx_errors += 1
            return False
        t.write(data)
        self.tx_bytes += len(data)
        return True

    @property
    def connected(self) -> bool:
        return not self.closed and self._transport is not None

    async def close(self) -> None:
        await super().close()
        if self._reconnect is not None:
            self._reconnect.cancel()
            try:
                await self._reconnect
            except asyncio.CancelledError:
                pass
        if self._transport is not None:
            self._transport.close()
            self._transport = None


class SerialPort(Transport):
    """Serial device through pyserial, read from the event loop when the fd is readable (POSIX
    only: Windows' event loops cannot watch a serial handle, so it is refused there).

    A frame goes out whole or not at all: when the device takes only part of it (its buffer
    is full), the tail is written as soon as the device can take more, and frames sent
    meanwhile wait whole behind it (up to ``SERIAL_MAX_BACKLOG`` bytes); a frame the device
    takes nothing of, or one that would pass that bound, is dropped whole and counted, as a
    radio drops what it cannot send. A half frame on the wire would corrupt the next one."""

    datagram = False

    def __init__(self, url: LinkURL) -> None:
        super().__init__(url)
        self._port: Any = None
        self._loop: asyncio.AbstractEventLoop | None = None
        self._tail = bytearray()  # the unwritten rest of frames the device took in part

    async def open(self, on_data: OnData, on_reset: Callable[[], None] | None = None) -> None:
        await super().open(on_data, on_reset)
        if os.name == "nt":
            raise LinkError(f"{self.url}: serial links are not supported on Windows")
        try:
            import serial  # type: ignore[import-untyped]
        except ImportError:
            raise LinkError(
                f"{self.url}: serial links need pyserial (pip install pyserial)"
            ) from None
        try:
            self._port = serial.Serial(self.url.device, self.url.baud, timeout=0, write_timeout=0)
        except (OSError, ValueError, serial.SerialException) as e:
            raise LinkError(f"{self.url}: cannot open serial device: {e}") from None
        self._loop = asyncio.get_running_loop()
        self._loop.add_reader(self._port.fileno(), self._readable)

    def _readable(self) -> None:
        try:
            data = os.read(self._port.fileno(), 4096)
        except OSError:
            return
        if data:
            self.on_data(data, None)

    def send(self, data: bytes, addr: Any = None) -> bool:
        if self._port is None:
            self.tx_errors += 1
            return False
        if self._tail:
            if len(self._tail) + len(data) > SERIAL_MAX_BACKLOG:
                self.tx_errors += 1
                return False
            self._tail += data  # behind the tail, whole
            return True
        try:
            n = os.write(self._port.fileno(), data)
        except BlockingIOError:
            n = 0
        except OSError:
            self.tx_errors += 1
            return False
        if n == 0:
            self.tx_errors += 1  # no room at all: dropped whole
            return False
        self.tx_bytes += n
        if n < len(data):
            self._tail += data[n:]
            assert self._loop is not None
            self._loop.add_writer(self._port.fileno(), self._writable)
        return True

    def _writable(self) -> None:
        fd = self._port.fileno()
        try:
            n = os.write(fd, self._tail)
        except BlockingIOError:
            return
        except OSError:
            n = len(self._tail)
            self.tx_errors += 1
        else:
            self.tx_bytes += n
        del self._tail[:n]
        if not self._tail:
            assert self._loop is not None
            self._loop.remove_writer(fd)

    @property
    def backlog(self) -> int:
        """Bytes taken but not yet written to the device."""
        return len(self._tail)

    async def close(self) -> None:
        await super().close()
        if self._port is not None:
            if self._loop is not None:
                self._loop.remove_reader(self._port.fileno())
                self._loop.remove_writer(self._port.fileno())
            self._port.close()
            self._port = None
        self._tail.clear()


_KINDS: dict[str, type[Transport]] = {
    "udpin": UdpIn,
    "udpout": UdpOut,
    "tcp": TcpClient,
    "serial": SerialPort,
}


def open_transport(url: LinkURL) -> Transport:
    """The (not yet opened) transport of a parsed URL."""
    return _KINDS[url.scheme](url)
