"""A minimal HTTP/1.1 server on asyncio streams, enough for the live view: one request per
connection (``Connection: close``), GET and POST with a small body, plain responses and
Server-Sent Events. No threads, no file I/O: a handler gets a :class:`Request` and returns a
:class:`Response`, or takes over the connection for a stream (:class:`EventStream`).

Addresses: :func:`parse_address` reads ``HOST:PORT`` (or ``PORT``: loopback); a host that is
not loopback must be an IP address given explicitly (then :func:`is_loopback` is False and the
caller warns)."""

from __future__ import annotations

import asyncio
import contextlib
import ipaddress
import json
from collections.abc import Awaitable, Callable
from dataclasses import dataclass, field
from typing import Any

__all__ = [
    "EventStream",
    "HttpServer",
    "Request",
    "Response",
    "is_loopback",
    "json_response",
    "parse_address",
]

MAX_HEAD = 16 * 1024  # bytes of request line and headers
MAX_BODY = 4 * 1024  # bytes of a POST body (the control endpoints take none)
READ_TIMEOUT = 10.0  # wall s for a client to send its request
WRITE_TIMEOUT = 5.0  # wall s for a client to take a response (a stalled stream is dropped)
DEFAULT_HOST = "127.0.0.1"
_REASONS = {
    200: "OK", 202: "Accepted", 400: "Bad Request", 403: "Forbidden", 404: "Not Found",
    405: "Method Not Allowed", 409: "Conflict", 413: "Payload Too Large",
    500: "Internal Server Error",
}  # fmt: skip


def parse_address(text: str) -> tuple[str, int]:
    """``HOST:PORT``, ``[IPv6]:PORT`` or ``PORT`` (loopback) as (host, port); a ValueError
    for anything else, or for a host name other than ``localhost`` (a name may resolve to a
    public address: give that address explicitly)."""
    text = text.strip()
    host, sep, port_text = text.rpartition(":")
    if not sep:
        host, port_text = "", text
    host = host.strip("[]") or DEFAULT_HOST
    try:
        port = int(port_text)
    except ValueError:
        raise ValueError(f"{text!r}: expected HOST:PORT or PORT, e.g. 127.0.0.1:8080") from None
    if not 0 <= port <= 65535:
        raise ValueError(f"{text!r}: port {port} out of range 0-65535")
    if host == "localhost":
        return DEFAULT_HOST, port
    try:
        ipaddress.ip_address(host)
    except ValueError:
        raise ValueError(
            f"{text!r}: give an IP address (127.0.0.1 for this machine only); a host name "
            "is not bound"
        ) from None
    return host, port


def is_loopback(host: str) -> bool:
    """Whether ``host`` (an IP address) is this machine only."""
    return ipaddress.ip_address(host).is_loopback


@dataclass
class Request:
    """One parsed request."""

    method: str
    path: str  # without the query
    headers: dict[str, str]  # lower-case names
    body: bytes = b""


@dataclass
class Response:
    """A complete response."""

    status: int
    body: bytes
    content_type: str = "text/plain; charset=utf-8"
    headers: dict[str, str] = field(default_factory=dict)

    def encode(self) -> bytes:
        head = [
            f"HTTP/1.1 {self.status} {_REASONS.get(self.status, 'Unknown')}",
            f"Content-Type: {self.content_type}",
            f"Content-Length: {len(self.body)}",
            "Cache-Control: no-store",
            "X-Content-Type-Options: nosniff",
            "Connection: close",
            *(f"{k}: {v}" for k, v in self.headers.items()),
        ]
        return ("\r\n".join(head) + "\r\n\r\n").encode("latin-1") + self.body


def json_response(data: Any, status: int = 200) -> Response:
    """``data`` as JSON (it must be finite: see :func:`gcs_bezier.web.view.finite`)."""
    body = json.dumps(data, allow_nan=False, separators=(",", ":")).encode()
    return Response(status, body, "application/json")


class EventStream:
    """A Server-Sent Events stream to one client: :meth:`send` queues an event (a client that
    falls behind is dropped), the server writes them until the client goes or :meth:`close`."""

    def __init__(self, queue_size: int = 256) -> None:
        self._queue: asyncio.Queue[bytes | None] = asyncio.Queue(queue_size)
        self.closed = False

    def send(self, event: str, payload: str) -> None:
        """Queue one event whose data is ``payload`` (one line of JSON, encoded once for every
        client); a full queue closes the stream."""
        if self.closed:
            return
        try:
            self._queue.put_nowait(f"event: {event}\ndata: {payload}\n\n".encode())
        except asyncio.QueueFull:
            self.close()

    def close(self) -> None:
        """End the stream (after what is queued)."""
        if not self.closed:
            self.closed = True
            with contextlib.suppress(asyncio.QueueFull):
                self._queue.put_nowait(None)

    async def pump(self, writer: asyncio.StreamWriter, keepalive: float = 15.0) -> None:
        """Write the stream's head and events until closed or the client is gone."""
        head = "HTTP/1.1 200 OK\r\nContent-Type: text/event-stream\r\nCache-Control: no-store\r\n"
        writer.write((head + "Connection: close\r\n\r\nretry: 2000\n\n").encode())
        while True:
            try:
                chunk = await asyncio.wait_for(self._queue.get(), keepalive)
            except TimeoutError:
                chunk = b": keepalive\n\n"
            if chunk is None:
                return
            writer.write(chunk)
            await asyncio.wait_for(writer.drain(), WRITE_TIMEOUT)


Handler = Callable[[Request], Awaitable[Response | EventStream]]


class HttpServer:
    """Serves ``handler`` on ``host:port`` (port 0: any free one, see :attr:`port`)."""

    def __init__(self, handler: Handler, host: str, port: int) -> None:
        self.handler = handler
        self.host, self.port = host, port
        self._server: asyncio.Server | None = None
        self._tasks: set[asyncio.Task[None]] = set()

    async def start(self) -> None:
        """Bind and listen (an OSError if the address cannot be bound)."""
        self._server = await asyncio.start_server(
            self._connection, self.host, self.port, limit=MAX_HEAD
        )
        self.port = int(self._server.sockets[0].getsockname()[1])

    async def close(self, grace: float = 0.5) -> None:
        """Stop listening; the open connections get ``grace`` wall seconds to finish (a stream
        closed before writes what it has queued), then they are ended."""
        if self._server is not None:
            self._server.close()
        if self._tasks:
            await asyncio.wait(set(self._tasks), timeout=grace)
        for task in list(self._tasks):
            task.cancel()
        await asyncio.gather(*self._tasks, return_exceptions=True)
        if self._server is not None:
            await self._server.wait_closed()
            self._server = None

    async def _connection(self, reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
        task = asyncio.current_task()
        assert task is not None
        self._tasks.add(task)
        try:
            await self._serve(reader, writer)
        except (OSError, TimeoutError, asyncio.IncompleteReadError, asyncio.LimitOverrunError):
            pass  # the client went away or was too slow: nothing to answer
        finally:
            self._tasks.discard(task)
            writer.close()
            with contextlib.suppress(Exception):
                await asyncio.wait_for(writer.wait_closed(), 1.0)

    async def _serve(self, reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
        request = await asyncio.wait_for(_read_request(reader), READ_TIMEOUT)
        if isinstance(request, Response):
            out: Response | EventStream = request
        else:
            try:
                out = await self.handler(request)
            except Exception as exc:  # the view must never stop the flight
                out = Response(500, f"{type(exc).__name__}: {exc}\n".encode())
        if isinstance(out, EventStream):
            try:
                await out.pump(writer)
            finally:
                out.close()
            return
        writer.write(out.encode())
        await asyncio.wait_for(writer.drain(), WRITE_TIMEOUT)


async def _read_request(reader: asyncio.StreamReader) -> Request | Response:
    """The request, or the error response to a malformed one."""
    try:
        head = await reader.readuntil(b"\r\n\r\n")
    except asyncio.LimitOverrunError:
        return Response(413, b"request head too large\n")
    if len(head) > MAX_HEAD:
        return Response(413, b"request head too large\n")
    lines = head.decode("latin-1").split("\r\n")
    parts = lines[0].split(" ")
    if len(parts) != 3 or not parts[2].startswith("HTTP/1."):
        return Response(400, b"bad request line\n")
    headers = {}
    for line in lines[1:]:
        name, sep, value = line.partition(":")
        if sep:
            headers[name.strip().lower()] = value.strip()
    try:
        length = int(headers.get("content-length", "0"))
    except ValueError:
        return Response(400, b"bad Content-Length\n")
    if length > MAX_BODY or length < 0:
        return Response(413, b"request body too large\n")
    body = await reader.readexactly(length) if length else b""
    return Request(parts[0].upper(), parts[1].split("?", 1)[0], headers, body)
