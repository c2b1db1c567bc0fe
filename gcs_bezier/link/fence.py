"""The MAVLink mission protocol for the geofence (``mission_type`` MAV_MISSION_TYPE_FENCE).

Upload: MISSION_COUNT, then the vehicle asks for each item (MISSION_REQUEST_INT on PX4,
MISSION_REQUEST on ArduPilot: both are answered) and the last MISSION_ITEM_INT is answered by a
MISSION_ACK.  Download: MISSION_REQUEST_LIST, MISSION_COUNT, MISSION_REQUEST_INT /
MISSION_ITEM_INT per item, MISSION_ACK from us.  Clear: MISSION_CLEAR_ALL, MISSION_ACK.

Lost messages: without a first request MISSION_COUNT is sent again (PX4 and ArduPilot restart
the upload for the same sender); without the next request the last item is sent again (PX4
ignores a repeated item, ArduPilot answers MAV_MISSION_INVALID_SEQUENCE and goes on: that ACK
does not end the transfer) and both vehicles ask again by themselves.  Any other MISSION_ACK
that is not MAV_MISSION_ACCEPTED ends the transfer with :class:`FenceError`, as does silence.

It knows nothing about missions or planning: items are given in geodetic coordinates.
"""

from __future__ import annotations

import asyncio
import time
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

from pymavlink.dialects.v20 import common as mavlink

from .errors import LinkError

if TYPE_CHECKING:  # pragma: no cover
    from .drone import DroneLink

__all__ = [
    "FENCE",
    "FenceError",
    "FenceItem",
    "clear_fence",
    "download_fence",
    "mission_result_name",
    "upload_fence",
]

M = mavlink
FENCE = M.MAV_MISSION_TYPE_FENCE
_REQUESTS = ("MISSION_REQUEST_INT", "MISSION_REQUEST")
_RESULT_NAMES = {
    k: v.name for k, v in M.enums["MAV_MISSION_RESULT"].items() if not v.name.endswith("ENUM_END")
}


class FenceError(LinkError):
    """A fence transfer refused (MAV_MISSION_* error) or not answered in time."""


def mission_result_name(result: int) -> str:
    """MAV_MISSION_RESULT name ("MAV_MISSION_INVALID_SEQUENCE")."""
    return _RESULT_NAMES.get(result, f"MAV_MISSION_RESULT_{result}")


@dataclass(frozen=True)
class FenceItem:
    """One fence item: a MAV_CMD_NAV_FENCE_* command at ``lat_e7``, ``lon_e7`` (degE7).

    A polygon vertex has ``param1`` = the polygon's vertex count; a circle has ``param1`` =
    radius (m).  ``frame`` is MAV_FRAME_GLOBAL (what QGroundControl sends and ArduPilot
    returns); ``alt`` is unused by both autopilots' fences.
    """

    command: int
    lat_e7: int
    lon_e7: int
    param1: float = 0.0
    param2: float = 0.0
    param3: float = 0.0
    param4: float = 0.0
    alt: float = 0.0
    frame: int = M.MAV_FRAME_GLOBAL

    @classmethod
    def at(cls, command: int, lat: float, lon: float, param1: float = 0.0) -> FenceItem:
        """An item at ``lat``, ``lon`` in degrees (rounded to the nearest 1e-7 degree)."""
        return cls(command, round(lat * 1e7), round(lon * 1e7), float(param1))

    @classmethod
    def vertex(cls, lat: float, lon: float, count: int, inclusion: bool = True) -> FenceItem:
        """A vertex of an inclusion (or exclusion) polygon of ``count`` vertices."""
        cmd = (
            M.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION
            if inclusion
            else M.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION
        )
        return cls.at(cmd, lat, lon, count)

    @property
    def lat(self) -> float:
        """Latitude, degrees."""
        return self.lat_e7 * 1e-7

    @property
    def lon(self) -> float:
        """Longitude, degrees."""
        return self.lon_e7 * 1e-7

    def message(self, target: int, seq: int) -> Any:
        """The MISSION_ITEM_INT carrying this item as number ``seq``."""
        return M.MAVLink_mission_item_int_message(
            target, 1, seq, self.frame, self.command, 0, 1,
            self.param1, self.param2, self.param3, self.param4,
            self.lat_e7, self.lon_e7, self.alt, FENCE,
        )  # fmt: skip

    @classmethod
    def from_message(cls, m: Any) -> FenceItem:
        """From a received MISSION_ITEM_INT."""
        return cls(
            int(m.command), int(m.x), int(m.y), float(m.param1), float(m.param2),
            float(m.param3), float(m.param4), float(m.z), int(m.frame),
        )  # fmt: skip


class _Inbox:
    """The fence-protocol messages of one link, queued while a transfer runs."""

    def __init__(self, types: Sequence[str]) -> None:
        self.types = frozenset(types)
        self.queue: asyncio.Queue[Any] = asyncio.Queue()

    def __call__(self, m: Any) -> None:
        if m.get_type() in self.types and getattr(m, "mission_type", FENCE) == FENCE:
            self.queue.put_nowait(m)

    async def get(self, timeout: float) -> Any | None:
        """The next message, None after ``timeout`` seconds."""
        try:
            async with asyncio.timeout(max(timeout, 0.0)):
                return await self.queue.get()
        except TimeoutError:
            return None


@contextmanager
def _inbox(link: DroneLink, *types: str) -> Iterator[_Inbox]:
    box = _Inbox(types)
    link.conn.add_handler(box)
    try:
        yield box
    finally:
        link.conn.remove_handler(box)


def _target(link: DroneLink) -> int:
    if link.conn.peer_system is None:
        raise FenceError(f"{link.url}: no vehicle heard yet (no HEARTBEAT)")
    return link.conn.peer_system


def _refused(link: DroneLink, what: str, result: int) -> FenceError:
    name = mission_result_name(result)
    return FenceError(f"{link.url}: fence {what} refused by the vehicle: {name}")


async def upload_fence(
    link: DroneLink,
    items: Sequence[FenceItem],
    *,
    timeout: float = 10.0,
    item_timeout: float = 1.5,
    retries: int = 3,
) -> None:
    """Replace the vehicle's fence by ``items`` (none: clear it), ACCEPTED or FenceError.

    ``item_timeout``: seconds to wait for each request before sending again (at most
    ``retries`` times in a row); ``timeout``: for the whole transfer.
    """
    target = _target(link)
    n = len(items)
    end = time.monotonic() + timeout
    count = M.MAVLink_mission_count_message(target, 1, n, FENCE)
    with _inbox(link, *_REQUESTS, "MISSION_ACK") as box:
        link.conn.send(count)
        last: int | None = None
        silent = 0
        while True:
            m = await box.get(min(item_timeout, end - time.monotonic()))
            if m is None:
                silent += 1
                if silent > retries or time.monotonic() >= end:
                    at = "MISSION_COUNT" if last is None else f"item {last}"
                    raise FenceError(
                        f"{link.url}: fence upload of {n} item(s): no answer after {at} "
                        f"({silent} tries, {timeout:g} s at most)"
                    )
                link.conn.send(count if last is None else items[last].message(target, last))
                continue
            if m.get_type() == "MISSION_ACK":
                if m.type == M.MAV_MISSION_ACCEPTED and (n == 0 or last == n - 1):
                    return
                if m.type == M.MAV_MISSION_INVALID_SEQUENCE and last is not None:
                    continue  # ArduPilot's answer to a repeated item: the transfer goes on
                if m.type == M.MAV_MISSION_ACCEPTED:
                    raise FenceError(f"{link.url}: fence upload ACCEPTED before item {n - 1}")
                raise _refused(link, f"upload (at item {last})", m.type)
            if not 0 <= m.seq < n:
                raise FenceError(f"{link.url}: fence upload: vehicle asked for item {m.seq} of {n}")
            last, silent = m.seq, 0
            link.conn.send(items[last].message(target, last))


async def _exchange(
    link: DroneLink, box: _Inbox, request: Any, accept: Any, what: str,
    item_timeout: float, retries: int,
) -> Any:  # fmt: skip
    """Send ``request`` until a message for which ``accept(m)`` is true answers; an error ACK
    or silence after ``retries`` more tries is a FenceError."""
    for _ in range(retries + 1):
        link.conn.send(request)
        end = time.monotonic() + item_timeout
        while (m := await box.get(end - time.monotonic())) is not None:
            if accept(m):
                return m
            if m.get_type() == "MISSION_ACK" and m.type != M.MAV_MISSION_ACCEPTED:
                raise _refused(link, what, m.type)
    raise FenceError(f"{link.url}: fence {what}: no answer after {retries + 1} tries")


async def download_fence(
    link: DroneLink, *, item_timeout: float = 1.5, retries: int = 3
) -> list[FenceItem]:
    """The vehicle's fence items, read back with the mission protocol."""
    target = _target(link)
    with _inbox(link, "MISSION_COUNT", "MISSION_ITEM_INT", "MISSION_ACK") as box:
        first = await _exchange(
            link, box, M.MAVLink_mission_request_list_message(target, 1, FENCE),
            lambda m: m.get_type() == "MISSION_COUNT", "download (count)", item_timeout, retries,
        )  # fmt: skip
        items: list[FenceItem] = []
        for seq in range(first.count):
            m = await _exchange(
                link, box, M.MAVLink_mission_request_int_message(target, 1, seq, FENCE),
                lambda m, s=seq: m.get_type() == "MISSION_ITEM_INT" and m.seq == s,
                f"download (item {seq})", item_timeout, retries,
            )  # fmt: skip
            items.append(FenceItem.from_message(m))
        link.conn.send(M.MAVLink_mission_ack_message(target, 1, M.MAV_MISSION_ACCEPTED, FENCE))
    return items


async def clear_fence(link: DroneLink, *, item_timeout: float = 1.5, retries: int = 3) -> None:
    """MISSION_CLEAR_ALL of the fence; ACCEPTED or FenceError."""
    target = _target(link)
    with _inbox(link, "MISSION_ACK") as box:
        m = await _exchange(
            link, box, M.MAVLink_mission_clear_all_message(target, 1, FENCE),
            lambda m: m.get_type() == "MISSION_ACK", "clear", item_timeout, retries,
        )  # fmt: skip
    if m.type != M.MAV_MISSION_ACCEPTED:
        raise _refused(link, "clear", m.type)
