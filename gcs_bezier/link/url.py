"""Connection URLs of a drone link.

Accepted forms (MAVSDK-like):

``udpin://HOST:PORT``
    listen on HOST:PORT (``0.0.0.0`` for every interface); the vehicle sends there first (PX4
    SITL sends to 14540 + i) and the link answers to the address it heard the vehicle from.
``udpout://HOST:PORT``
    send to HOST:PORT from an ephemeral port (a vehicle or a router that listens).
``tcp://HOST:PORT`` (``tcpout://`` is the same)
    TCP client (ArduPilot SITL listens on 5760 + 10 i).
``serial:///dev/ttyUSB0:57600``
    serial device and baud rate (57600 when omitted); needs pyserial; Linux and macOS (not
    Windows: its event loops cannot watch a serial port).
"""

from __future__ import annotations

from dataclasses import dataclass

from .errors import LinkError

__all__ = ["LinkURL", "parse_url", "suggest", "SCHEMES"]

SCHEMES = ("udpin", "udpout", "tcp", "serial")
_ALIASES = {"tcpout": "tcp"}
DEFAULT_BAUD = 57600


@dataclass(frozen=True)
class LinkURL:
    """A parsed connection URL; ``host``/``port`` for the network schemes, ``device``/``baud``
    for serial."""

    scheme: str
    host: str = ""
    port: int = 0
    device: str = ""
    baud: int = 0

    def __str__(self) -> str:
        if self.scheme == "serial":
            return f"serial://{self.device}:{self.baud}"
        return f"{self.scheme}://{self.host}:{self.port}"


def _port(text: str, url: str) -> int:
    if not text.isdigit():
        raise LinkError(f"bad port {text!r} in link URL {url!r} (an integer 1..65535)")
    port = int(text)
    if not 1 <= port <= 65535:
        raise LinkError(f"port {port} out of range in link URL {url!r} (1..65535)")
    return port


def suggest(url: str) -> str | None:
    """This module's form of a URL written as other tools write them, or None: pymavlink's
    ``udpin:HOST:PORT``, ``udp:HOST:PORT`` (it listens), ``tcp:HOST:PORT`` and
    ``/dev/ttyUSB0,57600``; MAVSDK's ``udp://:PORT`` and ``udp://HOST:PORT`` (it listens)."""
    if not isinstance(url, str):
        return None
    text = url.strip()
    if text.startswith("/dev/") or text.upper().startswith("COM"):
        device, _, baud = text.partition(",")
        return f"serial://{device}:{baud or DEFAULT_BAUD}"
    if "://" in text:
        scheme, rest = text.split("://", 1)
        if scheme.lower() == "udp":
            host, _, port = rest.rpartition(":")
            return f"udpin://{host or '0.0.0.0'}:{port}"
        return None
    scheme, sep, rest = text.partition(":")
    names = {"udpin": "udpin", "udp": "udpin", "udpout": "udpout", "tcp": "tcp"}
    if sep and scheme.lower() in names and ":" in rest:
        return f"{names[scheme.lower()]}://{rest}"
    return None


def _hint(url: str) -> str:
    """'; did you mean ...?' when :func:`suggest` has a form that parses, else ''."""
    better = suggest(url)
    if better is None or better == url:
        return ""
    try:
        parse_url(better)
    except LinkError:
        return ""
    return f"; did you mean {better!r}?"


def parse_url(url: str) -> LinkURL:
    """Parse a link URL; :class:`LinkError` with a one-line message when it is not usable."""
    if not isinstance(url, str) or "://" not in url:
        raise LinkError(
            f"bad link URL {url!r}: expected SCHEME://..., scheme one of {', '.join(SCHEMES)}"
            + _hint(url)
        )
    scheme, rest = url.split("://", 1)
    scheme = _ALIASES.get(scheme.lower(), scheme.lower())
    if scheme not in SCHEMES:
        raise LinkError(
            f"unknown link URL scheme {scheme!r} in {url!r} (one of {', '.join(SCHEMES)})"
            + _hint(url)
        )
    if scheme == "serial":
        device, sep, baud_text = rest.rpartition(":")
        if not sep or "/" in baud_text:
            device, baud_text = rest, str(DEFAULT_BAUD)
        if not device:
            raise LinkError(f"missing serial device in link URL {url!r}")
        if not baud_text.isdigit() or int(baud_text) <= 0:
            raise LinkError(f"bad baud rate {baud_text!r} in link URL {url!r}")
        return LinkURL("serial", device=device, baud=int(baud_text))
    host, sep, port_text = rest.rpartition(":")
    if not sep:
        raise LinkError(f"missing port in link URL {url!r} (expected {scheme}://HOST:PORT)")
    if host.startswith("[") and host.endswith("]"):
        host = host[1:-1]  # [::1]
    if not host or "/" in host or "/" in port_text:
        raise LinkError(f"bad host in link URL {url!r} (expected {scheme}://HOST:PORT)")
    return LinkURL(scheme, host=host, port=_port(port_text, url))
