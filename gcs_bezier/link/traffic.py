"""Traffic heard on the links: ADSB_VEHICLE reports and MAVLink vehicles not of the mission.

Two sources, decoded into one :class:`TrafficReport` (geodetic position, NED velocity, when):

* **ADSB_VEHICLE** (an autopilot with a transponder or an ADS-B receiver forwards what it
  hears): only the fields flagged valid are used. Without ``ADSB_FLAGS_VALID_COORDS`` the
  report is dropped; without ``VALID_ALTITUDE`` its altitude is None (a vertical column);
  the horizontal velocity needs ``VALID_VELOCITY`` and ``VALID_HEADING``, the vertical one
  ``VERTICAL_VELOCITY_VALID`` (otherwise 0). ``tslc`` (seconds since the receiver last heard
  the aircraft) is the report's age; a report older than :data:`MAX_TSLC` is dropped.
* **A foreign MAVLink vehicle**: a system id that is not one of ours, which sent a HEARTBEAT
  of a vehicle (not a ground station, not MAV_AUTOPILOT_INVALID) within :data:`HEARTBEAT_TTL`
  seconds, and then a GLOBAL_POSITION_INT (lat/lon 0/0 is "no fix" and dropped).

Implausible values (NaN, out of range) are dropped. :class:`TrafficListener` attaches to the
connections of the mission's drones: ADSB_VEHICLE from a drone's own autopilot comes through its
connection (signature checked when signing is on); frames of system ids no connection claims
come from the hub (:attr:`~.hub.LinkHub.foreign_handlers`). Nothing here knows about plans.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from typing import Any

from pymavlink.dialects.v20 import common as mavlink

from .connection import MavConnection
from .hub import LinkHub

__all__ = [
    "HEARTBEAT_TTL",
    "MAX_TSLC",
    "ForeignVehicles",
    "TrafficListener",
    "TrafficReport",
    "decode_adsb",
    "decode_global_position",
]

M = mavlink
MAX_TSLC = 10  # s: an ADS-B report older than this says where an aircraft was, not is
HEARTBEAT_TTL = 5.0  # s: a foreign system's HEARTBEAT makes it a vehicle for this long
MAX_SPEED = 400.0  # m/s: faster is not a report to trust (airliners cruise at ~250 m/s)
ALT_RANGE = (-1000.0, 30000.0)  # m AMSL

_VALID_COORDS = M.ADSB_FLAGS_VALID_COORDS
_VALID_ALT = M.ADSB_FLAGS_VALID_ALTITUDE
_VALID_HEADING = M.ADSB_FLAGS_VALID_HEADING
_VALID_VEL = M.ADSB_FLAGS_VALID_VELOCITY
_VALID_VZ = M.ADSB_FLAGS_VERTICAL_VELOCITY_VALID


@dataclass(frozen=True)
class TrafficReport:
    """One position report of an aircraft that is not one of ours.

    ``key``: ``adsb:ICAO`` (6 hex digits) or ``mav:SYSID``; ``lat``/``lon`` degrees, ``alt``
    metres AMSL (None: unknown, a vertical column); ``velocity`` NED m/s; ``received``: the
    monotonic wall time it arrived; ``age``: seconds the position was old then (ADS-B tslc).
    """

    key: str
    lat: float
    lon: float
    alt: float | None
    velocity: tuple[float, float, float]
    received: float
    age: float = 0.0
    source: int = 0  # the system id that sent the frame
    callsign: str = ""


def _finite(*xs: float) -> bool:
    return all(math.isfinite(x) for x in xs)


def _latlon(lat_e7: int, lon_e7: int) -> tuple[float, float] | None:
    lat, lon = lat_e7 * 1e-7, lon_e7 * 1e-7
    if not (-90.0 <= lat <= 90.0 and -180.0 <= lon <= 180.0) or (lat_e7 == 0 and lon_e7 == 0):
        return None
    return lat, lon


def decode_adsb(m: Any, received: float | None = None) -> TrafficReport | None:
    """The report of one ADSB_VEHICLE message (None: no valid position, or implausible)."""
    flags = int(m.flags)
    if not flags & _VALID_COORDS:
        return None
    icao = int(m.ICAO_address)
    if not 0 <= icao <= 0xFFFFFF or not 0 <= int(m.tslc) <= MAX_TSLC:
        return None
    ll = _latlon(int(m.lat), int(m.lon))
    if ll is None:
        return None
    alt = None
    if flags & _VALID_ALT:
        alt = m.altitude / 1000.0
        if not ALT_RANGE[0] <= alt <= ALT_RANGE[1]:
            return None
    vn = ve = vd = 0.0
    if flags & _VALID_VEL and flags & _VALID_HEADING:
        if not 0 <= m.heading < 36000:
            return None
        hdg = math.radians(m.heading / 100.0)
        speed = m.hor_velocity / 100.0
        vn, ve = speed * math.cos(hdg), speed * math.sin(hdg)
    if flags & _VALID_VZ:
        vd = -m.ver_velocity / 100.0  # positive up on the wire
    if not _finite(vn, ve, vd) or math.sqrt(vn * vn + ve * ve + vd * vd) > MAX_SPEED:
        return None
    callsign = m.callsign
    if isinstance(callsign, bytes):
        callsign = callsign.decode("ascii", errors="replace")
    return TrafficReport(
        key=f"adsb:{icao:06X}",
        lat=ll[0],
        lon=ll[1],
        alt=alt,
        velocity=(vn, ve, vd),
        received=time.monotonic() if received is None else received,
        age=float(m.tslc),
        source=int(m.get_srcSystem()),
        callsign=str(callsign).rstrip("\x00 ") if flags & M.ADSB_FLAGS_VALID_CALLSIGN else "",
    )


def decode_global_position(m: Any, received: float | None = None) -> TrafficReport | None:
    """The report of a foreign vehicle's GLOBAL_POSITION_INT (None: no fix, implausible)."""
    ll = _latlon(int(m.lat), int(m.lon))
    if ll is None:
        return None
    alt = m.alt / 1000.0
    v = (m.vx / 100.0, m.vy / 100.0, m.vz / 100.0)  # NED, cm/s on the wire
    if not ALT_RANGE[0] <= alt <= ALT_RANGE[1] or math.hypot(*v) > MAX_SPEED:
        return None
    sysid = int(m.get_srcSystem())
    return TrafficReport(
        key=f"mav:{sysid}",
        lat=ll[0],
        lon=ll[1],
        alt=alt,
        velocity=v,
        received=time.monotonic() if received is None else received,
        source=sysid,
    )


class ForeignVehicles:
    """Frames of system ids that are not ours -> reports: a HEARTBEAT of a vehicle makes a
    system one for :data:`HEARTBEAT_TTL` s, its GLOBAL_POSITION_INT is then a report; an
    ADSB_VEHICLE (a stand-alone receiver on the link) is decoded as any other."""

    def __init__(self, own: Iterable[int] = ()) -> None:
        self.own = set(own)
        self.heartbeats: dict[int, float] = {}

    def decode(self, m: Any, received: float | None = None) -> TrafficReport | None:
        """The report in one frame, if it is one."""
        now = time.monotonic() if received is None else received
        mid = m.get_msgId()
        if mid == M.MAVLINK_MSG_ID_ADSB_VEHICLE:
            return decode_adsb(m, now)
        src = int(m.get_srcSystem())
        if src in self.own:
            return None
        if mid == M.MAVLINK_MSG_ID_HEARTBEAT:
            if m.type != M.MAV_TYPE_GCS and m.autopilot != M.MAV_AUTOPILOT_INVALID:
                self.heartbeats[src] = now
            return None
        if mid == M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT:
            seen = self.heartbeats.get(src)
            if seen is not None and now - seen <= HEARTBEAT_TTL:
                return decode_global_position(m, now)
        return None


class TrafficListener:
    """Calls ``on_report(report)`` for the traffic heard on the connections it is attached to
    (in the event loop: keep it short). ``foreign``: also take MAVLink vehicles that are not
    ``own`` (system ids), heard on the same transports."""

    def __init__(
        self,
        on_report: Callable[[TrafficReport], None],
        own: Iterable[int] = (),
        foreign: bool = True,
    ) -> None:
        self.on_report = on_report
        self.foreign = ForeignVehicles(own)
        self.take_foreign = foreign
        self.reports = 0
        self._conns: list[MavConnection] = []
        self._hubs: list[LinkHub] = []

    def attach(self, conn: MavConnection) -> None:
        """Listen on ``conn`` (open: its hub is known) and, once, on its hub's foreign frames."""
        conn.add_handler(self._own_frame)
        self._conns.append(conn)
        hub = conn.hub
        if self.take_foreign and hub is not None and hub not in self._hubs:
            hub.foreign_handlers.append(self._foreign_frame)
            self._hubs.append(hub)

    def close(self) -> None:
        """Stop listening."""
        for c in self._conns:
            c.remove_handler(self._own_frame)
        for h in self._hubs:
            if self._foreign_frame in h.foreign_handlers:
                h.foreign_handlers.remove(self._foreign_frame)
        self._conns, self._hubs = [], []

    def _emit(self, r: TrafficReport | None) -> None:
        if r is not None:
            self.reports += 1
            self.on_report(r)

    def _own_frame(self, m: Any) -> None:
        if m.get_msgId() == M.MAVLINK_MSG_ID_ADSB_VEHICLE:
            self._emit(decode_adsb(m))

    def _foreign_frame(self, m: Any, received: float) -> None:
        self._emit(self.foreign.decode(m, received))
