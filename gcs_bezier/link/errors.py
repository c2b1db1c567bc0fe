"""Exceptions of the link layer: one type for everything a user can get wrong or lose."""

from __future__ import annotations

from ..errors import GcsBezierError

__all__ = ["LinkError", "LinkTimeout"]


class LinkError(GcsBezierError):
    """A link that cannot be opened or used: bad URL, port in use, refused connection...

    The message is one line, meant to be printed as it is.
    """


class LinkTimeout(LinkError, TimeoutError):
    """Something expected from the vehicle did not arrive in time."""
