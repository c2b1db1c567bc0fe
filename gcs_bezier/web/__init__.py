"""The live view of a flight in a browser (``gcs-bezier fly --http 127.0.0.1:8080``):
:mod:`.view` (the routes, the status, the operator's hold and land), :mod:`.server` (a minimal
asyncio HTTP/1.1 server with Server-Sent Events) and ``index.html`` (the page: inline script
and SVG, nothing fetched from elsewhere)."""

from .server import is_loopback, parse_address
from .view import CONTROL_HEADER, LiveView, finite, serving, tee

__all__ = ["CONTROL_HEADER", "LiveView", "finite", "is_loopback", "parse_address", "serving", "tee"]
