"""Telemetry streams: default rates per flavor, interval bookkeeping and message builders.

PX4 streams a default set from boot (rates below, in Hz; MAV_CMD_SET_MESSAGE_INTERVAL
changes them, interval 0 restores the default, -1 stops the message).  ArduPilot streams
nothing but HEARTBEAT until the ground station asks, with SET_MESSAGE_INTERVAL or the
legacy REQUEST_DATA_STREAM (stream groups as in ArduCopter's GCS_Mavlink.cpp, reduced to the
messages the mock produces); its default for "interval 0" is therefore "off".
HEARTBEAT is sent at 1 Hz by both flavors and is not affected by interval requests.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

from pymavlink.dialects.v20 import common as mavlink

if TYPE_CHECKING:  # pragma: no cover
    from sitl_mock.autopilot import Autopilot

M = mavlink
HEARTBEAT_INTERVAL = 1.0

#: PX4 default stream rates (Hz)
PX4_DEFAULT_RATES: dict[int, float] = {
    M.MAVLINK_MSG_ID_SYS_STATUS: 1.0,
    M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: 2.0,
    M.MAVLINK_MSG_ID_LOCAL_POSITION_NED: 30.0,
    M.MAVLINK_MSG_ID_ATTITUDE: 20.0,
    M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: 10.0,
    M.MAVLINK_MSG_ID_GPS_RAW_INT: 2.0,
    M.MAVLINK_MSG_ID_BATTERY_STATUS: 0.5,
    M.MAVLINK_MSG_ID_HOME_POSITION: 0.5,
    M.MAVLINK_MSG_ID_GPS_GLOBAL_ORIGIN: 0.2,
}
ARDUPILOT_DEFAULT_RATES: dict[int, float] = {}

#: ArduPilot REQUEST_DATA_STREAM groups (MAV_DATA_STREAM id -> message ids)
ARDUPILOT_STREAM_GROUPS: dict[int, tuple[int, ...]] = {
    M.MAV_DATA_STREAM_RAW_SENSORS: (),
    M.MAV_DATA_STREAM_EXTENDED_STATUS: (
        M.MAVLINK_MSG_ID_SYS_STATUS,
        M.MAVLINK_MSG_ID_GPS_RAW_INT,
        M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE,
    ),
    M.MAV_DATA_STREAM_RC_CHANNELS: (),
    M.MAV_DATA_STREAM_RAW_CONTROLLER: (),
    M.MAV_DATA_STREAM_POSITION: (
        M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT,
        M.MAVLINK_MSG_ID_LOCAL_POSITION_NED,
    ),
    M.MAV_DATA_STREAM_EXTRA1: (M.MAVLINK_MSG_ID_ATTITUDE,),
    M.MAV_DATA_STREAM_EXTRA2: (M.MAVLINK_MSG_ID_VFR_HUD,),
    M.MAV_DATA_STREAM_EXTRA3: (M.MAVLINK_MSG_ID_BATTERY_STATUS,),
}

#: messages that exist only once the ArduPilot position estimate does
ESTIMATE_GATED = frozenset(
    {
        M.MAVLINK_MSG_ID_LOCAL_POSITION_NED,
        M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT,
        M.MAVLINK_MSG_ID_HOME_POSITION,
        M.MAVLINK_MSG_ID_GPS_GLOBAL_ORIGIN,
    }
)

# SYS_STATUS sensor bits
S = M
SENSORS_PRESENT = (
    S.MAV_SYS_STATUS_SENSOR_3D_GYRO
    | S.MAV_SYS_STATUS_SENSOR_3D_ACCEL
    | S.MAV_SYS_STATUS_SENSOR_3D_MAG
    | S.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE
    | S.MAV_SYS_STATUS_SENSOR_GPS
    | S.MAV_SYS_STATUS_SENSOR_ANGULAR_RATE_CONTROL
    | S.MAV_SYS_STATUS_SENSOR_ATTITUDE_STABILIZATION
    | S.MAV_SYS_STATUS_SENSOR_YAW_POSITION
    | S.MAV_SYS_STATUS_SENSOR_Z_ALTITUDE_CONTROL
    | S.MAV_SYS_STATUS_SENSOR_XY_POSITION_CONTROL
    | S.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS
    | S.MAV_SYS_STATUS_AHRS
    | S.MAV_SYS_STATUS_SENSOR_BATTERY
    | S.MAV_SYS_STATUS_PREARM_CHECK
)
_CONTROL_BITS = (
    S.MAV_SYS_STATUS_SENSOR_ANGULAR_RATE_CONTROL
    | S.MAV_SYS_STATUS_SENSOR_ATTITUDE_STABILIZATION
    | S.MAV_SYS_STATUS_SENSOR_YAW_POSITION
    | S.MAV_SYS_STATUS_SENSOR_Z_ALTITUDE_CONTROL
    | S.MAV_SYS_STATUS_SENSOR_XY_POSITION_CONTROL
    | S.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS
)


class Streams:
    """Per-message intervals and due times of one vehicle.

    ``phase`` (0 to 1): where in each interval the vehicle's streams fall after boot. A fleet
    of real vehicles booted one by one, each on its own computer, so their messages do not
    arrive together; a mock fleet boots at one instant, and with every vehicle's telemetry on
    the same physics step a ground of 100 drones had to read 100 datagrams at once (its setpoint
    ticks were then up to 20 ms late, p99 9.3 ms; with phases apart 4.5 ms and 1.5 ms). A
    running stream whose interval is set again keeps its phase, as PX4's ``MavlinkStream``
    keeps its last send time; one that was off starts at once."""

    def __init__(self, default_rates: dict[int, float], phase: float = 0.0) -> None:
        if not 0.0 <= phase < 1.0:
            raise ValueError(f"stream phase must be in [0, 1), got {phase!r}")
        self.phase = phase
        self.default_rates = dict(default_rates)
        self.intervals: dict[int, float] = {}
        self.next_due: dict[int, float] = {}
        # the earliest due time, so that the due() of every physics step can return at once
        # (-inf: not known, scan the streams)
        self._earliest = -math.inf
        self.reset(0.0)

    def reset(self, now: float) -> None:
        """Back to the flavor's defaults (boot)."""
        self.intervals = {k: 1.0 / r for k, r in self.default_rates.items() if r > 0}
        self.next_due = {k: now + self.phase * iv for k, iv in self.intervals.items()}
        self._earliest = -math.inf

    def set_interval(self, msg_id: int, interval_s: float | None, now: float) -> None:
        """Set an interval in seconds; None restores the default, <= 0 stops the message."""
        self._earliest = -math.inf
        if interval_s is None:
            rate = self.default_rates.get(msg_id, 0.0)
            interval_s = 1.0 / rate if rate > 0 else 0.0
        if interval_s <= 0.0:
            self.intervals.pop(msg_id, None)
            self.next_due.pop(msg_id, None)
            return
        old = self.intervals.get(msg_id)
        self.intervals[msg_id] = interval_s
        if old is None:
            self.next_due[msg_id] = now
        else:  # last sent at next_due - old; the new interval from there
            self.next_due[msg_id] = max(now, self.next_due[msg_id] - old + interval_s)

    def interval_us(self, msg_id: int) -> int:
        """Current interval in microseconds, -1 when off (MESSAGE_INTERVAL convention)."""
        iv = self.intervals.get(msg_id)
        return -1 if iv is None else int(round(iv * 1e6))

    def due(self, now: float) -> list[int]:
        """Message ids due at ``now``; advances their due times."""
        if now + 1e-9 < self._earliest:
            return []
        out = []
        earliest = math.inf
        for msg_id, t in self.next_due.items():
            if now + 1e-9 >= t:
                out.append(msg_id)
                iv = self.intervals[msg_id]
                t += iv
                if t < now:  # fell behind (large time step): do not burst
                    t = now + iv
                self.next_due[msg_id] = t
            if t < earliest:
                earliest = t
        self._earliest = earliest
        return out


# -- message builders ----------------------------------------------------------------------
def _ms(ap: Autopilot, now: float) -> int:
    return int(ap.boot_seconds(now) * 1000.0) & 0xFFFFFFFF


def _us(ap: Autopilot, now: float) -> int:
    return int(ap.boot_seconds(now) * 1e6)


def _e7(deg: float) -> int:
    return int(round(deg * 1e7))


def _i16(x: float) -> int:
    return max(-32768, min(32767, int(round(x))))


def sys_status(ap: Autopilot, now: float) -> mavlink.MAVLink_sys_status_message:
    """SYS_STATUS with sensor bits; PREARM_CHECK healthy while the vehicle is armable."""
    present = SENSORS_PRESENT
    enabled = present
    health = present & ~S.MAV_SYS_STATUS_PREARM_CHECK
    if not ap.estimate_ready:
        health &= ~(S.MAV_SYS_STATUS_SENSOR_GPS | S.MAV_SYS_STATUS_AHRS)
    if not ap.armed:
        enabled &= ~_CONTROL_BITS
    if ap.armed or ap.armable():
        health |= S.MAV_SYS_STATUS_PREARM_CHECK
    remaining = ap.battery_remaining
    return mavlink.MAVLink_sys_status_message(
        present,
        enabled,
        health,
        250 if ap.armed else 100,
        ap.battery_voltage_mv(),
        ap.battery_current_ca(),
        int(remaining),
        0,
        0,
        0,
        0,
        0,
        0,
    )


def extended_sys_state(ap: Autopilot, now: float) -> mavlink.MAVLink_extended_sys_state_message:
    """EXTENDED_SYS_STATE with the landed state."""
    return mavlink.MAVLink_extended_sys_state_message(
        mavlink.MAV_VTOL_STATE_UNDEFINED, ap.landed_state()
    )


def local_position_ned(ap: Autopilot, now: float) -> mavlink.MAVLink_local_position_ned_message:
    """LOCAL_POSITION_NED in the vehicle's own frame (origin = spawn point), as estimated."""
    n, e, d, vn, ve, vd = ap.physics.estimate()
    return mavlink.MAVLink_local_position_ned_message(_ms(ap, now), n, e, d, vn, ve, vd)


def attitude(ap: Autopilot, now: float) -> mavlink.MAVLink_attitude_message:
    """ATTITUDE from the commanded thrust direction."""
    roll, pitch, yaw, rr, pr, yr = ap.attitude_and_rates(now)
    return mavlink.MAVLink_attitude_message(_ms(ap, now), roll, pitch, yaw, rr, pr, yr)


def attitude_quaternion(ap: Autopilot, now: float) -> mavlink.MAVLink_attitude_quaternion_message:
    """ATTITUDE_QUATERNION (same attitude as ATTITUDE, ZYX Euler order)."""
    roll, pitch, yaw, rr, pr, yr = ap.attitude_and_rates(now)
    cr, sr = math.cos(roll / 2), math.sin(roll / 2)
    cp, sp = math.cos(pitch / 2), math.sin(pitch / 2)
    cy, sy = math.cos(yaw / 2), math.sin(yaw / 2)
    q1 = cr * cp * cy + sr * sp * sy
    q2 = sr * cp * cy - cr * sp * sy
    q3 = cr * sp * cy + sr * cp * sy
    q4 = cr * cp * sy - sr * sp * cy
    return mavlink.MAVLink_attitude_quaternion_message(
        _ms(ap, now), q1, q2, q3, q4, rr, pr, yr, (0.0, 0.0, 0.0, 0.0)
    )


def global_position_int(ap: Autopilot, now: float) -> mavlink.MAVLink_global_position_int_message:
    """GLOBAL_POSITION_INT: geodetic position consistent with the fleet origin."""
    lat, lon, alt = ap.geodetic()
    _n, _e, _d, vn, ve, vd = ap.physics.estimate()
    hdg = int(round(math.degrees(ap.physics.yaw) * 100.0)) % 36000
    return mavlink.MAVLink_global_position_int_message(
        _ms(ap, now),
        _e7(lat),
        _e7(lon),
        int(round(alt * 1000.0)),
        int(round((alt - ap.home[2]) * 1000.0)),
        _i16(vn * 100.0),
        _i16(ve * 100.0),
        _i16(vd * 100.0),
        hdg,
    )


def gps_raw_int(ap: Autopilot, now: float) -> mavlink.MAVLink_gps_raw_int_message:
    """GPS_RAW_INT: a 3D fix at the true position."""
    lat, lon, alt = ap.geodetic()
    _n, _e, _d, vn, ve, _vd = ap.physics.state()
    speed = math.hypot(vn, ve)
    cog = int(round(math.degrees(math.atan2(ve, vn)) * 100.0)) % 36000 if speed > 0.1 else 0
    fix = mavlink.GPS_FIX_TYPE_3D_FIX
    return mavlink.MAVLink_gps_raw_int_message(
        _us(ap, now),
        fix,
        _e7(lat),
        _e7(lon),
        int(round(alt * 1000.0)),
        70,
        100,
        int(round(speed * 100.0)),
        cog,
        12,
        int(round((alt + 47.0) * 1000.0)),
        500,
        800,
        200,
        0,
        0,
    )


def gps_global_origin(ap: Autopilot, now: float) -> mavlink.MAVLink_gps_global_origin_message:
    """GPS_GLOBAL_ORIGIN: the spawn point (the origin of LOCAL_POSITION_NED)."""
    lat, lon, alt = ap.local_origin
    return mavlink.MAVLink_gps_global_origin_message(
        _e7(lat), _e7(lon), int(round(alt * 1000.0)), _us(ap, now)
    )


def home_position(ap: Autopilot, now: float) -> mavlink.MAVLink_home_position_message:
    """HOME_POSITION: geodetic and local home (set at boot and on arming)."""
    lat, lon, alt = ap.home
    x, y, z = ap.home_local
    return mavlink.MAVLink_home_position_message(
        _e7(lat),
        _e7(lon),
        int(round(alt * 1000.0)),
        x,
        y,
        z,
        (1.0, 0.0, 0.0, 0.0),
        0.0,
        0.0,
        0.0,
        _us(ap, now),
    )


def battery_status(ap: Autopilot, now: float) -> mavlink.MAVLink_battery_status_message:
    """BATTERY_STATUS of a 4S pack draining slowly."""
    voltages = [ap.battery_voltage_mv()] + [65535] * 9
    return mavlink.MAVLink_battery_status_message(
        0,
        mavlink.MAV_BATTERY_FUNCTION_ALL,
        mavlink.MAV_BATTERY_TYPE_LIPO,
        32767,
        voltages,
        ap.battery_current_ca(),
        int(ap.battery_consumed_mah()),
        -1,
        int(ap.battery_remaining),
        0,
        mavlink.MAV_BATTERY_CHARGE_STATE_OK,
        (0, 0, 0, 0),
        0,
        0,
    )


def altitude(ap: Autopilot, now: float) -> mavlink.MAVLink_altitude_message:
    """ALTITUDE (monotonic, AMSL, local, relative, no terrain)."""
    _lat, _lon, alt = ap.geodetic()
    d = ap.physics.pos[2]
    rel = alt - ap.home[2]
    return mavlink.MAVLink_altitude_message(_us(ap, now), alt, alt, -d, rel, math.nan, max(0.0, -d))


def vfr_hud(ap: Autopilot, now: float) -> mavlink.MAVLink_vfr_hud_message:
    """VFR_HUD (speeds, heading, throttle, altitude AMSL, climb)."""
    _lat, _lon, alt = ap.geodetic()
    _n, _e, _d, vn, ve, vd = ap.physics.state()
    heading = int(round(math.degrees(ap.physics.yaw))) % 360
    throttle = 50 if ap.armed and not ap.physics.on_ground else 0
    speed = math.hypot(vn, ve)
    return mavlink.MAVLink_vfr_hud_message(speed, speed, heading, throttle, alt, -vd)


def position_target_local_ned(
    ap: Autopilot, now: float
) -> mavlink.MAVLink_position_target_local_ned_message:
    """POSITION_TARGET_LOCAL_NED: the setpoint currently tracked (NaN where not controlled)."""
    t = ap.current_target()
    mask = 0
    for i, bit in enumerate((1, 2, 4)):
        if t.position[i] != t.position[i]:
            mask |= bit
    for i, bit in enumerate((8, 16, 32)):
        if t.velocity[i] != t.velocity[i]:
            mask |= bit
    for i, bit in enumerate((64, 128, 256)):
        if t.acceleration[i] != t.acceleration[i]:
            mask |= bit
    if t.yaw != t.yaw:
        mask |= 1024
    if t.yaw_rate != t.yaw_rate:
        mask |= 2048
    return mavlink.MAVLink_position_target_local_ned_message(
        _ms(ap, now),
        mavlink.MAV_FRAME_LOCAL_NED,
        mask,
        *t.position,
        *t.velocity,
        *t.acceleration,
        t.yaw,
        t.yaw_rate,
    )


BUILDERS = {
    M.MAVLINK_MSG_ID_SYS_STATUS: sys_status,
    M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: extended_sys_state,
    M.MAVLINK_MSG_ID_LOCAL_POSITION_NED: local_position_ned,
    M.MAVLINK_MSG_ID_ATTITUDE: attitude,
    M.MAVLINK_MSG_ID_ATTITUDE_QUATERNION: attitude_quaternion,
    M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: global_position_int,
    M.MAVLINK_MSG_ID_GPS_RAW_INT: gps_raw_int,
    M.MAVLINK_MSG_ID_GPS_GLOBAL_ORIGIN: gps_global_origin,
    M.MAVLINK_MSG_ID_HOME_POSITION: home_position,
    M.MAVLINK_MSG_ID_BATTERY_STATUS: battery_status,
    M.MAVLINK_MSG_ID_ALTITUDE: altitude,
    M.MAVLINK_MSG_ID_VFR_HUD: vfr_hud,
    M.MAVLINK_MSG_ID_POSITION_TARGET_LOCAL_NED: position_target_local_ned,
}
"""Streamable messages: id -> builder(autopilot, now)."""
