"""A live obstacle feed: a local UDP endpoint taking JSON obstacle updates while the fleet
flies, for a detector, a tracker or an operator's script (``scripts/send_obstacle.py``).

Each datagram is one JSON object, or a list of them, in the fleet frame (NED metres about the
mission origin) with the fields of a mission obstacle (``docs/mission-format.md``)::

    {"id": "balloon", "type": "sphere", "center": [2.0, -1.5, -5.0], "radius": 0.8,
     "velocity": [0.0, 0.5, 0.0], "t": 3.2}

``t`` (optional) is the mission time the centre was measured at (default: when it arrives).
An update is known from the mission time it arrives: the obstacle is added to the mission (or
replaces the one with its id) with its centre moved back to ``t = 0`` (``center - velocity
t``) and ``appear_at`` its arrival, and the fleet is replanned (:mod:`.replanning`). What is
not valid JSON or not a valid obstacle is counted and said, never raised.
"""

from __future__ import annotations

import asyncio
import json
import math
from collections.abc import Callable
from typing import Any

from ..mission import MissionError, Obstacle

__all__ = ["MAX_DATAGRAM", "ObstacleFeed", "parse_update"]

MAX_DATAGRAM = 8192  # bytes: an update is small; a bigger datagram is refused unread


def parse_update(data: bytes, now: float) -> tuple[list[Obstacle], list[str]]:
    """The obstacles of one datagram received at mission time ``now`` (centres moved to
    ``t = 0``, ``appear_at`` = ``now``), and what was wrong with the rest."""
    if len(data) > MAX_DATAGRAM:
        return [], [f"datagram of {len(data)} bytes (at most {MAX_DATAGRAM})"]
    try:
        doc = json.loads(data.decode("utf-8"))
    except (UnicodeDecodeError, ValueError) as exc:
        return [], [f"not JSON ({exc})"]
    items = doc if isinstance(doc, list) else [doc]
    out, errors = [], []
    for item in items:
        if not isinstance(item, dict):
            errors.append(f"an update is a JSON object, got {type(item).__name__}")
            continue
        fields = dict(item)
        t = fields.pop("t", now)
        if not isinstance(t, int | float) or not math.isfinite(t):
            errors.append(f"{fields.get('id', '?')}: t must be a number, got {t!r}")
            continue
        v = fields.get("velocity") or []
        centre = fields.get("center")
        try:
            if v and isinstance(centre, list):
                fields["center"] = [
                    float(c) - float(dv) * float(t) for c, dv in zip(centre, v, strict=True)
                ]
            fields["appear_at"] = max(0.0, float(now))
            out.append(Obstacle.model_validate(fields))
        except (MissionError, ValueError, TypeError) as exc:
            errors.append(f"{fields.get('id', '?')}: {' '.join(str(exc).split())[:200]}")
    return out, errors


class _Protocol(asyncio.DatagramProtocol):
    def __init__(self, feed: ObstacleFeed) -> None:
        self.feed = feed

    def datagram_received(self, data: bytes, addr: Any) -> None:
        self.feed.received(data)


class ObstacleFeed:
    """The UDP endpoint: ``on_update(obstacles)`` for every datagram with valid obstacles,
    ``on_error(text)`` for what is not; ``mission_time()`` says when it arrives (None: the
    mission clock has not started, and the update is taken as known at t = 0)."""

    def __init__(
        self,
        host: str,
        port: int,
        mission_time: Callable[[], float | None],
        on_update: Callable[[list[Obstacle]], None],
        on_error: Callable[[str], None],
    ) -> None:
        self.host, self.port = host, port
        self.mission_time = mission_time
        self.on_update = on_update
        self.on_error = on_error
        self.updates = 0
        self.errors = 0
        self._transport: asyncio.DatagramTransport | None = None

    async def open(self) -> None:
        """Listen (OSError when the address cannot be bound)."""
        loop = asyncio.get_running_loop()
        self._transport, _ = await loop.create_datagram_endpoint(
            lambda: _Protocol(self), local_addr=(self.host, self.port)
        )
        self.port = self._transport.get_extra_info("sockname")[1]

    def close(self) -> None:
        if self._transport is not None:
            self._transport.close()
            self._transport = None

    def received(self, data: bytes) -> None:
        obstacles, errors = parse_update(data, self.mission_time() or 0.0)
        for e in errors:
            self.errors += 1
            self.on_error(e)
        if obstacles:
            self.updates += 1
            self.on_update(obstacles)
