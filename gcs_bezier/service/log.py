"""JSON-lines flight log: one object per line, every setpoint sent and message received.

Each line has ``t`` (seconds since the log was opened, monotonic wall clock), ``kind``
(``event``, ``state``, ``setpoint``, ``telemetry``, ``tracking``, ``plan``, ``summary``) and
``drone`` where it concerns one drone; the rest depends on the kind. The first line (``log``)
holds ``monotonic_origin``, the monotonic time of ``t = 0``. A setpoint line holds the
mission time ``t_plan`` and the fleet-frame and drone-local position, velocity and
acceleration; a telemetry line the MAVLink message as ``msg`` (its type) and its fields; a
tracking line the service's own tracking error ``error`` (m) of one LOCAL_POSITION_NED, at the
mission time ``t_plan`` the vehicle measured it. The last line (``summary``) holds how the
flight ended, ``outcome`` (an :class:`~gcs_bezier.service.config.Outcome`'s name, such as
``OK`` or ``ABORTED``), and the result's ``lines`` as printed (logs written before outcomes
hold no ``outcome`` and say ``result: FAILED (exit 4)``: :mod:`gcs_bezier.report` reads both).

Beside it, ``flight.tlog``: every frame of every link, received and sent, raw, in the format
MAVProxy and QGroundControl replay (:mod:`gcs_bezier.link.tlog`); :meth:`FlightLog.attach_link`
adds a link to it.
"""

from __future__ import annotations

import json
import time
from pathlib import Path
from typing import IO, Any

import numpy as np

from ..link import TLOG_NAME, LinkHub, TlogWriter

__all__ = ["FlightLog", "LOG_NAME", "TLOG_NAME", "read_log"]

LOG_NAME = "flight.jsonl"


def _plain(value: Any) -> Any:
    """JSON fallback for numpy values and bytes."""
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, bytes | bytearray):
        return value.hex()
    return str(value)


class FlightLog:
    """Appends JSON lines to ``DIR/flight.jsonl``; without a directory it records nothing."""

    def __init__(self, directory: str | Path | None = None) -> None:
        self.t0 = time.monotonic()
        self.path: Path | None = None
        self._file: IO[str] | None = None
        self.lines = 0
        self.tlog: TlogWriter | None = None
        if directory is not None:
            d = Path(directory)
            d.mkdir(parents=True, exist_ok=True)
            self.path = d / LOG_NAME
            self._file = open(self.path, "w", encoding="utf-8", buffering=1 << 16)  # noqa: SIM115
            # t = monotonic - this: places the TIMESYNC requests (their ts1) on the log's clock
            self.write("log", monotonic_origin=self.t0)
            self.tlog = TlogWriter(d / TLOG_NAME)

    @property
    def enabled(self) -> bool:
        return self._file is not None

    def write(self, kind: str, drone: str | None = None, **fields: Any) -> None:
        """One line: ``t``, ``kind``, ``drone`` (if given) and ``fields``."""
        if self._file is None:
            return
        row: dict[str, Any] = {"t": round(time.monotonic() - self.t0, 6), "kind": kind}
        if drone is not None:
            row["drone"] = drone
        row.update(fields)
        self._file.write(json.dumps(row, default=_plain, separators=(",", ":")) + "\n")
        self.lines += 1

    def telemetry(self, drone: str, msg: Any) -> None:
        """A received MAVLink message with all its fields."""
        if self._file is None:
            return
        fields = msg.to_dict()
        mtype = fields.pop("mavpackettype", msg.get_type())
        self.write("telemetry", drone, msg=mtype, fields=fields)

    def attach_link(self, hub: LinkHub | None) -> None:
        """Record every frame of ``hub`` (both directions) in the ``.tlog``, if one is kept."""
        if self.tlog is not None:
            self.tlog.attach(hub)

    def close(self) -> None:
        """Close the log and the ``.tlog``.  Idempotent."""
        if self.tlog is not None:
            self.tlog.close()
        if self._file is not None:
            self._file.close()
            self._file = None

    def __enter__(self) -> FlightLog:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def read_log(path: str | Path) -> list[dict[str, Any]]:
    """All lines of a flight log as dicts."""
    with open(path, encoding="utf-8") as fh:
        return [json.loads(line) for line in fh if line.strip()]
