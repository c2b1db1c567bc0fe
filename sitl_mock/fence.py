"""The mock's geofence: the server side of the fence mission protocol, and the geometry.

One :class:`FenceServer` per vehicle stores the fence items (``mission_type``
MAV_MISSION_TYPE_FENCE) and runs uploads (MISSION_COUNT, MISSION_REQUEST(_INT),
MISSION_ITEM_INT, MISSION_ACK), downloads (MISSION_REQUEST_LIST, MISSION_COUNT,
MISSION_REQUEST_INT, MISSION_ITEM_INT) and MISSION_CLEAR_ALL.  What differs between the
autopilots is a :class:`FenceRules` the flavor's behaviour gives (``fence_rules``), from PX4's
``mavlink_mission.cpp`` and ArduPilot's ``MissionItemProtocol.cpp`` /
``MissionItemProtocol_Fence.cpp`` / ``AC_PolyFence_loader.cpp``:

* the request sent: MISSION_REQUEST_INT (PX4) or MISSION_REQUEST (ArduPilot), again after
  ``resend`` seconds without the item, the upload given up after ``give_up`` seconds;
* an item out of sequence: ignored (PX4) or answered MAV_MISSION_INVALID_SEQUENCE (ArduPilot,
  the upload goes on);
* a polygon of fewer than 3 vertices, or vertices of one polygon disagreeing on the count:
  MAV_MISSION_ERROR at that item (PX4) or when the last item arrives (ArduPilot,
  ``validate_fence``), with the vehicle's STATUSTEXT;
* read back: PX4 returns the frame and altitude it got, ArduPilot MAV_FRAME_GLOBAL and 0.

The behaviour checks the vehicle against the stored fence (:func:`inside_polygon`,
:meth:`FenceServer.polygons`) and takes the action; see ``behaviour/px4.py`` and
``behaviour/ardupilot.py``.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

from pymavlink.dialects.v20 import common as mavlink

M = mavlink
FENCE = M.MAV_MISSION_TYPE_FENCE
VERTEX_CMDS = (
    M.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION,
    M.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION,
)
CIRCLE_CMDS = (M.MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION, M.MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION)
KNOWN_CMDS = (*VERTEX_CMDS, *CIRCLE_CMDS, M.MAV_CMD_NAV_FENCE_RETURN_POINT)
GLOBAL_FRAMES = (
    M.MAV_FRAME_GLOBAL,
    M.MAV_FRAME_GLOBAL_INT,
    M.MAV_FRAME_GLOBAL_RELATIVE_ALT,
    M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
    M.MAV_FRAME_GLOBAL_TERRAIN_ALT,
    M.MAV_FRAME_GLOBAL_TERRAIN_ALT_INT,
)
MAX_ITEMS = 100


def statustext(severity: int, text: str) -> M.MAVLink_statustext_message:
    """A STATUSTEXT, as :func:`sitl_mock.behaviour.base.statustext` (the behaviours import
    this module, so it cannot import theirs)."""
    return M.MAVLink_statustext_message(severity, text.encode("ascii", "replace")[:50], 0, 0)


@dataclass(frozen=True)
class FenceRules:
    """How one autopilot runs the fence protocol (see the module docstring)."""

    request_int: bool  # MISSION_REQUEST_INT (else MISSION_REQUEST)
    resend: float  # s without the item before the request is sent again
    give_up: float  # s without any item before the upload is abandoned
    wrong_seq_ack: int | None  # ACK for an out-of-sequence item (None: ignored)
    validate_each: bool  # vertex count checked per item (else once complete)
    keeps_frame: bool  # read back with the frame and altitude uploaded
    timeout_text: str = ""  # STATUSTEXT when an upload is given up
    failed_text: str = ""  # STATUSTEXT after a failed validation of the whole fence
    no_transfer_text: str = ""  # STATUSTEXT for an item without an upload
    busy_text: str | None = None  # MISSION_COUNT after the first item: ERROR and this (PX4)
    cancel_ack: bool = True  # an abandoned upload is ACKed MAV_MISSION_OPERATION_CANCELLED


@dataclass(frozen=True)
class StoredItem:
    """One stored fence item."""

    command: int
    frame: int
    param1: float
    x: int
    y: int
    z: float

    @property
    def lat(self) -> float:
        """Latitude, degrees."""
        return self.x * 1e-7

    @property
    def lon(self) -> float:
        """Longitude, degrees."""
        return self.y * 1e-7


@dataclass
class _Upload:
    partner: tuple[int, int]
    count: int
    items: list[StoredItem] = field(default_factory=list)
    last_heard: float = 0.0
    last_request: float = 0.0


class FenceServer:
    """The fence items of one vehicle and the transfers in progress."""

    def __init__(self, rules: FenceRules, on_loaded: Callable[[list], None]) -> None:
        self.rules = rules
        self.on_loaded = on_loaded  # called with the reply list after a new fence is stored
        self.items: list[StoredItem] = []
        self.uploads = 0  # completed uploads (clears included)
        self._up: _Upload | None = None

    # -- queries -------------------------------------------------------------------------
    def polygons(self, inclusion: bool = True) -> list[list[tuple[float, float]]]:
        """The stored polygons, each a list of (lat, lon) degrees."""
        cmd = VERTEX_CMDS[0] if inclusion else VERTEX_CMDS[1]
        out: list[list[tuple[float, float]]] = []
        i = 0
        while i < len(self.items):
            it = self.items[i]
            n = max(1, int(round(it.param1))) if it.command in VERTEX_CMDS else 1
            if it.command == cmd:
                out.append([(p.lat, p.lon) for p in self.items[i : i + n]])
            i += n
        return out

    @property
    def receiving(self) -> bool:
        """An upload is in progress."""
        return self._up is not None

    # -- messages ------------------------------------------------------------------------
    def _ack(self, to: tuple[int, int], result: int) -> M.MAVLink_message:
        return M.MAVLink_mission_ack_message(to[0], to[1], result, FENCE)

    def _request(self, up: _Upload, now: float) -> M.MAVLink_message:
        up.last_request = now
        make = (
            M.MAVLink_mission_request_int_message
            if self.rules.request_int
            else M.MAVLink_mission_request_message
        )
        return make(up.partner[0], up.partner[1], len(up.items), FENCE)

    def count(self, src: tuple[int, int], count: int, now: float) -> list:
        """MISSION_COUNT: start (or restart) an upload; 0 clears the fence."""
        up = self._up
        if up is not None and up.partner != src:
            return [self._ack(src, M.MAV_MISSION_DENIED)]
        busy = self.rules.busy_text
        if up is not None and up.items and busy is not None:
            return [statustext(M.MAV_SEVERITY_CRITICAL, busy), self._ack(src, M.MAV_MISSION_ERROR)]
        if count > MAX_ITEMS:
            return [self._ack(src, M.MAV_MISSION_NO_SPACE)]
        if count == 0:
            self._up = None
            return self._store([], src)
        self._up = _Upload(src, count, last_heard=now)
        return [self._request(self._up, now)]

    def item(self, src: tuple[int, int], m: M.MAVLink_message, now: float) -> list:
        """MISSION_ITEM_INT of an upload."""
        up = self._up
        if up is None or up.partner != src:
            out = [statustext(M.MAV_SEVERITY_CRITICAL, self.rules.no_transfer_text)]
            return (out if self.rules.no_transfer_text else []) + [
                self._ack(src, M.MAV_MISSION_ERROR)
            ]
        if m.seq != len(up.items):
            code = self.rules.wrong_seq_ack
            return [] if code is None else [self._ack(src, code)]
        result = self._check_item(m)
        if result != M.MAV_MISSION_ACCEPTED:
            self._up = None
            return self._fail(src, result)
        it = StoredItem(int(m.command), int(m.frame), float(m.param1), int(m.x), int(m.y), m.z)
        up.items.append(it)
        up.last_heard = now
        if len(up.items) < up.count:
            return [self._request(up, now)]
        self._up = None
        problem = None if self.rules.validate_each else _vertex_problem(up.items)
        if problem is not None:
            return self._fail(src, M.MAV_MISSION_ERROR, problem)
        return self._store(up.items, src)

    def _check_item(self, m: M.MAVLink_message) -> int:
        if m.frame not in GLOBAL_FRAMES:
            return M.MAV_MISSION_UNSUPPORTED_FRAME
        if not math.isfinite(m.param1):
            return M.MAV_MISSION_INVALID_PARAM1
        if m.command not in KNOWN_CMDS:
            return M.MAV_MISSION_UNSUPPORTED
        if self.rules.validate_each and m.command in VERTEX_CMDS and m.param1 < 3:
            return M.MAV_MISSION_ERROR
        return M.MAV_MISSION_ACCEPTED

    def _fail(self, src: tuple[int, int], result: int, problem: str | None = None) -> list:
        texts = [] if problem is None else [problem, self.rules.failed_text]
        out = [statustext(M.MAV_SEVERITY_WARNING, t) for t in texts if t]
        return [*out, self._ack(src, result)]

    def _store(self, items: Sequence[StoredItem], src: tuple[int, int]) -> list:
        self.items = list(items)
        self.uploads += 1
        out = [self._ack(src, M.MAV_MISSION_ACCEPTED)]
        self.on_loaded(out)
        return out

    def clear(self, src: tuple[int, int]) -> list:
        """MISSION_CLEAR_ALL (refused during an upload)."""
        if self._up is not None:
            return [self._ack(src, M.MAV_MISSION_ERROR)]
        return self._store([], src)

    def request_list(self, src: tuple[int, int]) -> list:
        """MISSION_REQUEST_LIST: the number of stored items (DENIED during an upload)."""
        if self._up is not None:
            return [self._ack(src, M.MAV_MISSION_DENIED)]
        return [M.MAVLink_mission_count_message(src[0], src[1], len(self.items), FENCE)]

    def send_item(self, src: tuple[int, int], seq: int) -> list:
        """MISSION_REQUEST(_INT) of a download: the item, or INVALID_SEQUENCE."""
        if self._up is not None:
            return [self._ack(src, M.MAV_MISSION_DENIED)]
        if not 0 <= seq < len(self.items):
            return [self._ack(src, M.MAV_MISSION_INVALID_SEQUENCE)]
        it = self.items[seq]
        frame, z = (it.frame, it.z) if self.rules.keeps_frame else (M.MAV_FRAME_GLOBAL, 0.0)
        return [
            M.MAVLink_mission_item_int_message(
                src[0], src[1], seq, frame, it.command, 0, 1,
                it.param1, 0.0, 0.0, 0.0, it.x, it.y, z, FENCE,
            )
        ]  # fmt: skip

    def tick(self, now: float) -> list:
        """Request the missing item again, or give the upload up."""
        up = self._up
        if up is None:
            return []
        r = self.rules
        if now - up.last_heard > r.give_up:
            self._up = None
            out = [statustext(M.MAV_SEVERITY_WARNING, r.timeout_text)] if r.timeout_text else []
            if r.cancel_ack:
                out.append(self._ack(up.partner, M.MAV_MISSION_OPERATION_CANCELLED))
            return out
        if now - up.last_request > r.resend:
            return [self._request(up, now)]
        return []


def _vertex_problem(items: Sequence[StoredItem]) -> str | None:
    """What ArduPilot's ``validate_fence`` says of the first bad polygon, or None."""
    i = 0
    while i < len(items):
        it = items[i]
        if it.command not in VERTEX_CMDS:
            i += 1
            continue
        n = int(round(it.param1))
        if n < 3:
            return f"Invalid vertex count ({n})"
        for g in items[i : i + n]:
            if g.command != it.command:
                return f"Received incorrect vertex type (want={it.command} got={g.command})"
            if int(round(g.param1)) != n:
                return f"Unexpected vertex count want={n} got={int(round(g.param1))}"
        if len(items) - i < n:
            return "Incorrect item count"
        i += n
    return None


def inside_polygon(x: float, y: float, poly: Sequence[tuple[float, float]]) -> bool:
    """Point in polygon (PNPOLY, as PX4's ``Geofence::insidePolygon``; any consistent axes)."""
    c = False
    j = len(poly) - 1
    for i in range(len(poly)):
        xi, yi = poly[i]
        xj, yj = poly[j]
        if (yi >= y) != (yj >= y) and x <= (xj - xi) * (y - yi) / (yj - yi) + xi:
            c = not c
        j = i
    return c


def distance_outside(x: float, y: float, poly: Sequence[tuple[float, float]]) -> float:
    """Distance from (x, y) to the polygon's nearest edge (same units as the vertices)."""
    best = math.inf
    for i in range(len(poly)):
        ax, ay = poly[i - 1]
        bx, by = poly[i]
        dx, dy = bx - ax, by - ay
        L2 = dx * dx + dy * dy
        t = 0.0 if L2 == 0 else max(0.0, min(1.0, ((x - ax) * dx + (y - ay) * dy) / L2))
        best = min(best, math.hypot(x - ax - t * dx, y - ay - t * dy))
    return best
