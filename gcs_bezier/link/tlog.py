"""Telemetry logs (``.tlog``) of the links, as MAVProxy and QGroundControl write and replay them.

A ``.tlog`` is a plain sequence of records, one per MAVLink frame: an 8-byte big-endian
unsigned integer, microseconds since the Unix epoch, then the frame's bytes exactly as they
went over the wire (MAVLink 1 or 2, signed or not).  pymavlink reads one with
``mavutil.mavlink_connection("flight.tlog")``; QGroundControl replays it (Analyze > Log
Replay) and MAVProxy with ``mavproxy.py --master=flight.tlog``.

:class:`TlogWriter` records every frame received on a :class:`~.hub.LinkHub` (whoever it
was from, parsed once by the hub) and every frame sent on it (the ground's own and what a
ground-station forward relays, :mod:`.forward`): both directions of every link in one file,
in the order they happened, timestamps never going back.
"""

from __future__ import annotations

import logging
import os
import struct
import time
from pathlib import Path
from typing import IO, Any

from .hub import LinkHub

__all__ = ["TLOG_NAME", "TlogWriter"]

log = logging.getLogger(__name__)

TLOG_NAME = "flight.tlog"
_STAMP = struct.Struct(">Q")


class TlogWriter:
    """Appends ``(timestamp, frame)`` records to one ``.tlog`` file (module docstring)."""

    def __init__(self, path: str | os.PathLike[str]) -> None:
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._file: IO[bytes] | None = open(self.path, "wb", buffering=1 << 16)  # noqa: SIM115
        self._last_us = 0
        self._hubs: list[LinkHub] = []
        self.frames = 0
        self.errors = 0

    def write(self, frame: bytes, when: float | None = None) -> None:
        """One record: ``frame`` at ``when`` (Unix seconds; now when None)."""
        f = self._file
        if f is None or not frame:
            return
        us = int((time.time() if when is None else when) * 1e6)
        us = self._last_us = max(us, self._last_us)  # in time order, even if the clock steps
        try:
            f.write(_STAMP.pack(us) + bytes(frame))
        except OSError as exc:
            self.errors += 1
            if self.errors == 1:
                log.warning("%s: cannot write the tlog (%s)", self.path, exc)
            return
        self.frames += 1

    def _on_received(self, m: Any, now: float) -> None:
        self.write(m.get_msgbuf())

    def _on_sent(self, data: bytes) -> None:
        self.write(data)

    def attach(self, hub: LinkHub | None) -> None:
        """Record both directions of ``hub`` from now on (once, however often asked)."""
        if hub is None or hub in self._hubs:
            return
        self._hubs.append(hub)
        hub.rx_taps.append(self._on_received)
        hub.tx_taps.append(self._on_sent)

    def close(self) -> None:
        """Stop recording and close the file.  Idempotent."""
        for hub in self._hubs:
            if self._on_received in hub.rx_taps:
                hub.rx_taps.remove(self._on_received)
            if self._on_sent in hub.tx_taps:
                hub.tx_taps.remove(self._on_sent)
        self._hubs.clear()
        if self._file is not None:
            try:
                self._file.close()
            except OSError as exc:
                log.warning("%s: cannot close the tlog (%s)", self.path, exc)
            self._file = None

    def __enter__(self) -> TlogWriter:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
