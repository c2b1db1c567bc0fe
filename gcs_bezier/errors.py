"""The project's base exception, :class:`GcsBezierError`, and the command line's
:class:`UsageError`.

Every exception gcs_bezier raises on purpose derives from :class:`GcsBezierError` (keeping
its other bases, such as :class:`ValueError`), and its message is meant for the user as it is.
No exception carries an exit status: the command line maps each kind to one, in one table
(:func:`gcs_bezier.cli.exit_status`). (The flight service's ``FlightError`` carries how the
flight ends, an :class:`~gcs_bezier.service.config.Outcome`, and never leaves the service as
an exception: ``fly_mission`` returns it as ``FlightResult.outcome``, which the command line
maps to an exit status in its own table, :func:`gcs_bezier.cli.flight_status`.)
"""

from __future__ import annotations

__all__ = ["GcsBezierError", "UsageError"]


class GcsBezierError(Exception):
    """Base of the project's exceptions: a problem the user can read and act on."""


class UsageError(GcsBezierError):
    """Bad input from the user on the command line: an option, a file, a directory."""
