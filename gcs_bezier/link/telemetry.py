"""The vehicle's state as told by its messages, and the telemetry rates a ground station asks for.

:class:`TelemetryState` is updated by every accepted message (``update``): local NED position
and velocity (LOCAL_POSITION_NED), geodetic position (GLOBAL_POSITION_INT), the LOCAL_NED origin
(GPS_GLOBAL_ORIGIN; else derived from HOME_POSITION's geodetic and local position), armed flag
and mode from HEARTBEAT (decoded with the flavor), landed state (EXTENDED_SYS_STATE), battery
(BATTERY_STATUS, else SYS_STATUS), attitude, recent STATUSTEXTs, the time of the last HEARTBEAT
(``time.monotonic()``) and the measured rate of each message type.

A real ArduCopter sends nothing but HEARTBEAT until asked, and PX4's defaults are not what a
flight service needs, so :data:`DEFAULT_RATES` are requested explicitly with
MAV_CMD_SET_MESSAGE_INTERVAL; :data:`DATA_STREAMS` maps them onto the legacy
REQUEST_DATA_STREAM groups for autopilots that refuse the command.  :data:`REQUEST_ONCE` are
asked for with MAV_CMD_REQUEST_MESSAGE.
"""

from __future__ import annotations

import math
import time
from collections import deque
from typing import Any

from pymavlink.dialects.v20 import common as mavlink

from .clock import BootClock
from .flavor import SAFETY_ARMED, Flavor, decode_mode, detect_flavor

__all__ = [
    "TelemetryState",
    "RateMeter",
    "DEFAULT_RATES",
    "DATA_STREAMS",
    "REQUEST_ONCE",
    "origin_from_home",
]

M = mavlink
EARTH_RADIUS = 6371000.0

#: message id -> rate (Hz) requested with SET_MESSAGE_INTERVAL
TIMESYNC_MAX_AGE = 10.0  # s: a TIMESYNC reply to a request older than this is ignored

DEFAULT_RATES: dict[int, float] = {
    M.MAVLINK_MSG_ID_LOCAL_POSITION_NED: 30.0,
    M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: 5.0,
    M.MAVLINK_MSG_ID_ATTITUDE: 10.0,
    M.MAVLINK_MSG_ID_SYS_STATUS: 1.0,
    M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: 2.0,
    M.MAVLINK_MSG_ID_BATTERY_STATUS: 0.5,
}
#: asked for once with MAV_CMD_REQUEST_MESSAGE (and again while missing)
REQUEST_ONCE: tuple[int, ...] = (
    M.MAVLINK_MSG_ID_GPS_GLOBAL_ORIGIN,
    M.MAVLINK_MSG_ID_HOME_POSITION,
)
#: REQUEST_DATA_STREAM group -> the messages of DEFAULT_RATES it carries (ArduCopter)
DATA_STREAMS: dict[int, tuple[int, ...]] = {
    M.MAV_DATA_STREAM_POSITION: (
        M.MAVLINK_MSG_ID_LOCAL_POSITION_NED,
        M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT,
    ),
    M.MAV_DATA_STREAM_EXTENDED_STATUS: (
        M.MAVLINK_MSG_ID_SYS_STATUS,
        M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE,
    ),
    M.MAV_DATA_STREAM_EXTRA1: (M.MAVLINK_MSG_ID_ATTITUDE,),
    M.MAV_DATA_STREAM_EXTRA3: (M.MAVLINK_MSG_ID_BATTERY_STATUS,),
}

_LANDED_NAMES = {
    k: v.name.removeprefix("MAV_LANDED_STATE_")
    for k, v in M.enums["MAV_LANDED_STATE"].items()
    if not v.name.endswith("ENUM_END")
}


def origin_from_home(
    home: tuple[float, float, float], home_local: tuple[float, float, float]
) -> tuple[float, float, float]:
    """LOCAL_NED origin (lat, lon, alt AMSL) from home's geodetic and local NED position
    (a tangent-plane step, exact enough over the few hundred metres between the two)."""
    lat, lon, alt = home
    x, y, z = home_local
    lat0 = lat - math.degrees(x / EARTH_RADIUS)
    lon0 = lon - math.degrees(y / (EARTH_RADIUS * math.cos(math.radians(lat0))))
    return lat0, lon0, alt + z


class RateMeter:
    """Messages per second of each type over a sliding window (wall seconds)."""

    def __init__(self, window: float = 2.0) -> None:
        self.window = window
        self.counts: dict[str, int] = {}
        self._times: dict[str, deque[float]] = {}

    def add(self, mtype: str, now: float) -> None:
        """Count one message received at ``now``."""
        self.counts[mtype] = self.counts.get(mtype, 0) + 1
        dq = self._times.get(mtype)
        if dq is None:
            dq = self._times[mtype] = deque()
        dq.append(now)
        limit = now - self.window
        while dq[0] < limit:
            dq.popleft()

    def rate(self, mtype: str, now: float | None = None) -> float:
        """Hz of one type over the last window."""
        dq = self._times.get(mtype)
        if not dq:
            return 0.0
        now = time.monotonic() if now is None else now
        limit = now - self.window
        while dq and dq[0] < limit:
            dq.popleft()
        return len(dq) / self.window

    def rates(self) -> dict[str, float]:
        """Hz of every type seen."""
        now = time.monotonic()
        return {k: self.rate(k, now) for k in sorted(self._times)}


class TelemetryState:
    """What the vehicle told us last; None where nothing has been heard yet."""

    def __init__(self, clock_rate: float = 1.0) -> None:
        self.flavor = Flavor.GENERIC
        self.autopilot: int | None = None
        self.vehicle_type: int | None = None
        self.base_mode = 0
        self.custom_mode = 0
        self.system_status: int | None = None
        self.armed = False
        self.mode = ""
        self.heartbeats = 0
        self.last_heartbeat: float | None = None
        self.position: tuple[float, float, float] | None = None
        self.velocity: tuple[float, float, float] | None = None
        self.position_time: float | None = None  # local monotonic time of receipt
        # local time the vehicle measured it: its time_boot_ms on boot_clock (rate fitted)
        self.position_measured: float | None = None
        self.time_boot_ms: int | None = None
        self.boot_clock = BootClock(clock_rate)
        self.geodetic: tuple[float, float, float] | None = None
        self.relative_alt: float | None = None
        self.origin: tuple[float, float, float] | None = None
        self.origin_source: str | None = None
        self.home: tuple[float, float, float] | None = None
        self.home_local: tuple[float, float, float] | None = None
        self.landed_state: int | None = None
        self.battery_remaining: float | None = None
        self.battery_voltage: float | None = None
        self.attitude: tuple[float, float, float] | None = None
        self.prearm_ok: bool | None = None
        self.statustexts: deque[tuple[float, int, str]] = deque(maxlen=20)
        self.rates = RateMeter()
        self.implausible = 0  # messages not taken: a value read here not finite, or off Earth

    # ------------------------------------------------------------------ derived
    @property
    def landed_state_name(self) -> str:
        """MAV_LANDED_STATE name ("ON_GROUND", "IN_AIR", ...), "" before EXTENDED_SYS_STATE."""
        if self.landed_state is None:
            return ""
        return _LANDED_NAMES.get(self.landed_state, str(self.landed_state))

    def heartbeat_age(self, now: float | None = None) -> float:
        """Seconds since the last HEARTBEAT (inf before the first)."""
        if self.last_heartbeat is None:
            return math.inf
        return (time.monotonic() if now is None else now) - self.last_heartbeat

    def last_statustext(self, since: float = 0.0) -> str:
        """Text of the newest STATUSTEXT received after ``since`` (monotonic), or ""."""
        if self.statustexts and self.statustexts[-1][0] >= since:
            return self.statustexts[-1][2]
        return ""

    def as_dict(self) -> dict[str, Any]:
        """A plain snapshot (for logs and status lines)."""
        return {
            "flavor": self.flavor.value,
            "mode": self.mode,
            "armed": self.armed,
            "landed_state": self.landed_state_name,
            "position": self.position,
            "velocity": self.velocity,
            "geodetic": self.geodetic,
            "origin": self.origin,
            "origin_source": self.origin_source,
            "battery_remaining": self.battery_remaining,
            "heartbeat_age": self.heartbeat_age(),
        }

    # ------------------------------------------------------------------ update
    def update(self, m: Any, now: float) -> None:
        """Fold one accepted message into the state; ``now`` is ``time.monotonic()``."""
        mtype = m.get_type()
        self.rates.add(mtype, now)
        boot_ms = getattr(m, "time_boot_ms", None)
        if boot_ms is not None:
            self.boot_clock.observe(boot_ms / 1000.0, now)
        handler = _HANDLERS.get(mtype)
        if handler is not None:
            if not plausible(m):
                self.implausible += 1
                return
            handler(self, m, now)

    def _heartbeat(self, m: Any, now: float) -> None:
        self.autopilot = m.autopilot
        self.vehicle_type = m.type
        self.flavor = detect_flavor(m.autopilot)
        self.base_mode = m.base_mode
        self.custom_mode = m.custom_mode
        self.system_status = m.system_status
        self.armed = bool(m.base_mode & SAFETY_ARMED)
        self.mode = decode_mode(self.flavor, m.base_mode, m.custom_mode)
        self.heartbeats += 1
        self.last_heartbeat = now

    def _local_position(self, m: Any, now: float) -> None:
        self.position = (m.x, m.y, m.z)
        self.velocity = (m.vx, m.vy, m.vz)
        self.position_time = now
        self.time_boot_ms = m.time_boot_ms
        measured = self.boot_clock.local_time(m.time_boot_ms / 1000.0)
        self.position_measured = now if measured is None else min(measured, now)

    def _timesync(self, m: Any, now: float) -> None:
        # a reply to one of ours (ts1: our monotonic ns when we asked); tc1 = 0 is a request
        sent = m.ts1 / 1e9
        if m.tc1 > 0 and now - TIMESYNC_MAX_AGE <= sent <= now:
            self.boot_clock.observe_exchange(m.tc1 / 1e9, sent, now)

    def _global_position(self, m: Any, now: float) -> None:
        self.geodetic = (m.lat / 1e7, m.lon / 1e7, m.alt / 1000.0)
        self.relative_alt = m.relative_alt / 1000.0

    def _origin(self, m: Any, now: float) -> None:
        self.origin = (m.latitude / 1e7, m.longitude / 1e7, m.altitude / 1000.0)
        self.origin_source = "GPS_GLOBAL_ORIGIN"

    def _home(self, m: Any, now: float) -> None:
        self.home = (m.latitude / 1e7, m.longitude / 1e7, m.altitude / 1000.0)
        self.home_local = (m.x, m.y, m.z)
        if self.origin_source != "GPS_GLOBAL_ORIGIN":
            self.origin = origin_from_home(self.home, self.home_local)
            self.origin_source = "HOME_POSITION"

    def _extended(self, m: Any, now: float) -> None:
        self.landed_state = m.landed_state

    def _sys_status(self, m: Any, now: float) -> None:
        bit = M.MAV_SYS_STATUS_PREARM_CHECK
        if m.onboard_control_sensors_present & bit:
            self.prearm_ok = bool(m.onboard_control_sensors_health & bit)
        if "BATTERY_STATUS" not in self.rates.counts:
            if m.battery_remaining >= 0:
                self.battery_remaining = float(m.battery_remaining)
            if m.voltage_battery != 0xFFFF:
                self.battery_voltage = m.voltage_battery / 1000.0

    def _battery(self, m: Any, now: float) -> None:
        if m.battery_remaining >= 0:
            self.battery_remaining = float(m.battery_remaining)
        cells = [v for v in m.voltages if v != 0xFFFF]
        if cells:
            self.battery_voltage = sum(cells) / 1000.0

    def _attitude(self, m: Any, now: float) -> None:
        self.attitude = (m.roll, m.pitch, m.yaw)

    def _statustext(self, m: Any, now: float) -> None:
        text = m.text
        if isinstance(text, bytes):
            text = text.decode("ascii", "replace")
        self.statustexts.append((now, m.severity, text.rstrip("\x00")))


#: the float fields the handlers read (NaN or an infinity there: the message is not taken;
#: fields the spec lets be NaN, like HOME_POSITION's approach, are not read)
_FLOATS = {
    "LOCAL_POSITION_NED": ("x", "y", "z", "vx", "vy", "vz"),
    "HOME_POSITION": ("x", "y", "z"),
    "ATTITUDE": ("roll", "pitch", "yaw"),
}
#: (latitude, longitude) fields in degE7 the handlers read
_LATLON = {
    "GLOBAL_POSITION_INT": ("lat", "lon"),
    "GPS_GLOBAL_ORIGIN": ("latitude", "longitude"),
    "HOME_POSITION": ("latitude", "longitude"),
}


def plausible(m: Any) -> bool:
    """Every value the state would take from ``m`` is finite, and a latitude / longitude is
    one on the Earth: a broken or hostile sender must not put NaN into a position."""
    mtype = m.get_type()
    if not all(math.isfinite(getattr(m, f)) for f in _FLOATS.get(mtype, ())):
        return False
    ll = _LATLON.get(mtype)
    if ll is not None:
        lat, lon = getattr(m, ll[0]), getattr(m, ll[1])
        return abs(lat) <= 900_000_000 and abs(lon) <= 1_800_000_000
    return True


_HANDLERS = {
    "HEARTBEAT": TelemetryState._heartbeat,
    "LOCAL_POSITION_NED": TelemetryState._local_position,
    "TIMESYNC": TelemetryState._timesync,
    "GLOBAL_POSITION_INT": TelemetryState._global_position,
    "GPS_GLOBAL_ORIGIN": TelemetryState._origin,
    "HOME_POSITION": TelemetryState._home,
    "EXTENDED_SYS_STATE": TelemetryState._extended,
    "SYS_STATUS": TelemetryState._sys_status,
    "BATTERY_STATUS": TelemetryState._battery,
    "ATTITUDE": TelemetryState._attitude,
    "STATUSTEXT": TelemetryState._statustext,
}
