"""ArduCopter 4.7 rules, as recorded on a real ArduCopter SITL (the probes and runs of the
project's reference recordings).

* Start-up: nothing but HEARTBEAT until streams are requested; the EKF origin is set about
  19.5 s after boot (GPS_GLOBAL_ORIGIN and HOME_POSITION exist from then, and are sent once
  unrequested), the position estimate (LOCAL_POSITION_NED, GLOBAL_POSITION_INT) exists from
  about 41 s, arming passes from about 42 s ("Arm: Need Position Estimate", FAILED, before).
  TIMESYNC requests every 10 s from 9.8 s.  No "Mode: X" status texts.
* GUIDED follows SET_POSITION_TARGET_LOCAL_NED: position+velocity(+acceleration) targets are
  advanced by their velocity and acceleration between messages (ModeGuided's
  posvelaccel_control_run); GUID_TIMEOUT after the last one the velocity and acceleration
  are zeroed and the vehicle stops about the advanced position, still in GUIDED.  Position
  only never times out.  A frame or a type_mask it cannot use makes it stop where it is
  (``mode_guided.init(true)``), silently.  Setpoints never lift it off the ground: only
  NAV_TAKEOFF does, its climb starting after the spool-up (landed state TAKEOFF then).
* Modes that need RC (LOITER, ALT_HOLD, POSHOLD, STABILIZE) read throttle 1000 without it
  and sink at PILOT_SPEED_DN (PILOT_SPEED_UP when 0: 2.5 m/s) to the ground.
* LAND descends at LAND_SPEED below LAND_ALT_LOW, reports ON_GROUND
  :data:`LAND_COMPLETE_DELAY` after touchdown and disarms :data:`LAND_DISARM_DELAY` later;
  on the ground armed and idle it disarms after DISARM_DELAY.
* Geofence (``AC_Fence.cpp``, ``AC_PolyFence_loader.cpp``, ArduCopter ``fence.cpp``): checked
  at 25 Hz in every mode, GUIDED included, while FENCE_ENABLE = 1, for the FENCE_TYPE bits:
  1 max altitude (height above home >= FENCE_ALT_MAX), 2 circle (FENCE_RADIUS about home),
  4 the uploaded polygons (in the local frame, ArduPilot's projection about the EKF origin),
  8 min altitude (enabled only once the vehicle is FENCE_MARGIN above FENCE_ALT_MIN, "Min Alt
  fence enabled (auto enable)").  A new breach while armed: "<fences> breached" (notice), then
  unless FENCE_ACTION is 0: disarm on the ground, LAND when more than 100 m outside, else
  1 RTL (LAND if refused), 2 LAND, 4 BRAKE (LAND if refused); 3 and 5 (SmartRTL, not modelled)
  fall back to RTL / LAND.  "Fence breach cleared" once back inside.
"""

from __future__ import annotations

import math

from pymavlink.dialects.v20 import common as mavlink

from sitl_mock import modes, telemetry
from sitl_mock.behaviour.base import (
    NAN3,
    TM_ACC,
    TM_POS,
    TM_VEL,
    Behaviour,
    finite,
    statustext,
    yaw_fields,
)
from sitl_mock.fence import FenceRules, distance_outside, inside_polygon
from sitl_mock.physics import Target
from sitl_mock.programs import Program

M = mavlink
SEV_CRIT = M.MAV_SEVERITY_CRITICAL
SEV_WARN = M.MAV_SEVERITY_WARNING

#: recorded start-up timeline (s after boot): EKF origin, LOCAL_POSITION_NED, arming allowed
ORIGIN_DELAY = 19.5
ESTIMATE_DELAY = 41.0
ARM_DELAY = 42.0
BOOT_STATE_TIME = 2.8  # HEARTBEAT system_status reads BOOT this long (recorded 2.8 s)
TIMESYNC_FIRST = 9.8  # s after boot of the first unrequested TIMESYNC, then every
TIMESYNC_PERIOD = 10.0
#: NAV_TAKEOFF to the landed state TAKEOFF and the start of the climb (recorded 3.34-3.37 s)
SPOOL_UP = 3.35
TAKEOFF_DONE = 0.02  # fraction of the takeoff altitude: within it the takeoff is complete
LAND_COMPLETE_DELAY = 1.5  # touchdown to ON_GROUND (recorded 1.5-1.6 s)
LAND_DISARM_DELAY = 0.5  # ON_GROUND to the disarm in LAND (recorded 0.44-0.55 s)
FORCE_ARM = 2989  # ArduPilot's own force-arm value
SEV_NOTICE = M.MAV_SEVERITY_NOTICE
FENCE_CHECK_INTERVAL = 0.04  # s, Copter::fence_checks_async (25 Hz)
FENCE_GIVE_UP_DISTANCE = 100.0  # m, AC_FENCE_GIVE_UP_DISTANCE: farther out, LAND
F_ALT_MAX, F_CIRCLE, F_POLYGON, F_ALT_MIN = 1, 2, 4, 8  # AC_FENCE_TYPE_*
FENCE_NAMES = ("Max Alt", "Circle", "Polygon", "Min Alt")  # AC_Fence::get_fence_names
#: FENCE_ACTION -> modes tried in turn (AC_Fence::Action; SmartRTL is not modelled)
FENCE_ACTIONS = {1: ("RTL", "LAND"), 2: ("LAND",), 3: ("RTL", "LAND"), 4: ("BRAKE", "LAND"),
                 5: ("LAND",)}  # fmt: skip
#: MissionItemProtocol(_Fence).cpp: MISSION_REQUEST, again after 1 s, given up after 8 s
#: (OPERATION_CANCELLED), INVALID_SEQUENCE for an item out of sequence, the fence validated
#: when complete (validate_fence), read back as MAV_FRAME_GLOBAL with z = 0
FENCE_RULES = FenceRules(
    request_int=False,
    resend=1.0,
    give_up=8.0,
    wrong_seq_ack=M.MAV_MISSION_INVALID_SEQUENCE,
    validate_each=False,
    keeps_frame=False,
    timeout_text="Fence upload timeout",
    failed_text="Fence validation failed",
)


def fence_names(fences: int) -> str:
    """The names of the fences in a bitmask, as AC_Fence::get_fence_names writes them."""
    names = [n for i, n in enumerate(FENCE_NAMES) if fences >> i & 1]
    text = names[0] if len(names) == 1 else ", ".join(names[:-1]) + " and " + names[-1]
    return text + (" fences" if len(names) > 1 else " fence")


STOPPED_SPEED = 0.1  # m/s: a stopping vehicle holds its position below this

CAPABILITIES = (
    M.MAV_PROTOCOL_CAPABILITY_MAVLINK2
    | M.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
    | M.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT
    | M.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_C_CAST
    | M.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED
    | M.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_GLOBAL_INT
)
SW_VERSION = (4 << 24) | (7 << 16) | (0 << 8) | 0  # 4.7.0-dev
NEEDS_POSITION = frozenset({"GUIDED", "LOITER", "RTL", "LAND", "POSHOLD", "BRAKE"})
NOT_ARMABLE = frozenset({"RTL", "LAND", "BRAKE"})
NEEDS_RC = frozenset({"STABILIZE", "ALT_HOLD", "LOITER", "POSHOLD"})
_FRAMES = (
    M.MAV_FRAME_LOCAL_NED,
    M.MAV_FRAME_LOCAL_OFFSET_NED,
    M.MAV_FRAME_BODY_NED,
    M.MAV_FRAME_BODY_OFFSET_NED,
)


def _advance(t: Target, dt: float) -> Target:
    """A position+velocity(+acceleration) target moved on by ``dt`` (update_pos_vel_accel)."""
    p, v, a = t.position, t.velocity, t.acceleration
    ax = tuple(x if x == x else 0.0 for x in a)
    pos = tuple(p[i] + v[i] * dt + 0.5 * ax[i] * dt * dt for i in range(3))
    vel = tuple(v[i] + ax[i] * dt for i in range(3))
    return Target(position=pos, velocity=vel, acceleration=a, yaw=t.yaw, yaw_rate=t.yaw_rate)


class ArduPilotBehaviour(Behaviour):
    """ArduCopter 4.7 (see the module docstring)."""

    flavor = "ardupilot"
    autopilot_type = M.MAV_AUTOPILOT_ARDUPILOTMEGA
    capabilities = CAPABILITIES
    sw_version = SW_VERSION
    boot_mode = modes.ARDUPILOT_BOOT_MODE
    land_mode = "LAND"
    rtl_mode = "RTL"
    set_mode_ack_id = M.MAVLINK_MSG_ID_SET_MODE  # ArduPilot acknowledges with the message id
    request_unknown_result = M.MAV_RESULT_FAILED
    disarm_denied_result = M.MAV_RESULT_FAILED
    disarm_text = "Disarming motors"
    checks_target_component = False  # recorded: a command to component 42 is ACKed
    default_rates = telemetry.ARDUPILOT_DEFAULT_RATES
    fence_rules = FENCE_RULES
    programs = {
        "GUIDED": Program.SETPOINT,
        "LAND": Program.LAND,
        "RTL": Program.RTL,
        **{name: Program.DESCEND for name in NEEDS_RC},
    }

    def __init__(self, ap) -> None:  # noqa: ANN001 - the Autopilot core
        super().__init__(ap)
        c = ap.config
        est = ESTIMATE_DELAY if c.estimate_delay is None else float(c.estimate_delay)
        scale = est / ESTIMATE_DELAY
        self.estimate_delay = est
        self.origin_delay = ORIGIN_DELAY * scale if c.origin_delay is None else c.origin_delay
        self.arm_delay = ARM_DELAY * scale if c.arm_delay is None else c.arm_delay
        self.boot_state_time = BOOT_STATE_TIME * min(1.0, scale)
        self.spool_up = SPOOL_UP if c.spool_up is None else float(c.spool_up)
        self._polygons: list[list[tuple[float, float]]] = []  # (north, east) about the origin
        self._exclusions: list[list[tuple[float, float]]] = []

    def boot(self, now: float) -> None:
        self._next_timesync = now + TIMESYNC_FIRST
        self._origin_sent = False
        self._home_sent: tuple[float, float, float] | None = None
        self._sp_timeout = False  # GUID_TIMEOUT applies to the current setpoint
        self._stopping: Target | None = None  # after a timeout or a bad setpoint
        self._takeoff_t0: float | None = None
        self._touchdown: float | None = None
        self._land_complete: float | None = None
        self._fence_next = now
        self._breaches = 0
        self._floor_on = False

    # -- readiness -------------------------------------------------------------------------
    def _age(self, now: float) -> float:
        return now - self.ap.boot_time

    def origin_ready(self, now: float) -> bool:
        """The EKF origin (and home) is set."""
        return self._age(now) >= self.origin_delay

    def estimate_ready(self, now: float) -> bool:
        return self._age(now) >= self.estimate_delay

    def armable(self, now: float) -> bool:
        return self._age(now) >= self.arm_delay and self.ap.mode not in NOT_ARMABLE

    def can_send(self, msg_id: int, now: float) -> bool:
        if msg_id in (M.MAVLINK_MSG_ID_GPS_GLOBAL_ORIGIN, M.MAVLINK_MSG_ID_HOME_POSITION):
            return self.origin_ready(now)
        if msg_id in telemetry.ESTIMATE_GATED:
            return self.estimate_ready(now)
        return True

    def unrequested(self, now: float, out: list) -> None:
        ap = self.ap
        if now + 1e-9 >= self._next_timesync:
            self._next_timesync += TIMESYNC_PERIOD
            out.append(mavlink.MAVLink_timesync_message(0, int(ap.boot_seconds(now) * 1e9)))
        if not self.origin_ready(now):
            return
        if not self._origin_sent:
            self._origin_sent = True
            out.append(telemetry.gps_global_origin(ap, now))
        if self._home_sent != ap.home:
            self._home_sent = ap.home
            out.append(telemetry.home_position(ap, now))

    # -- encodings -------------------------------------------------------------------------
    def mode_words(self) -> tuple[int, int]:
        ap = self.ap
        return modes.ardupilot_base_mode(ap.mode, ap.armed), modes.ardupilot_custom_mode(ap.mode)

    def system_status(self) -> int:
        """BOOT at first, ACTIVE only while flying (armed on the ground reads STANDBY)."""
        ap = self.ap
        if self._age(ap.now) < self.boot_state_time:
            return M.MAV_STATE_BOOT
        if ap.armed and self.landed_state() != M.MAV_LANDED_STATE_ON_GROUND:
            return M.MAV_STATE_CRITICAL if ap.failsafe else M.MAV_STATE_ACTIVE
        return M.MAV_STATE_STANDBY

    def landed_state(self) -> int:
        ap = self.ap
        if ap.program is Program.GUIDED_TAKEOFF and ap.armed:
            if self._takeoff_t0 is not None and ap.now - self._takeoff_t0 >= self.spool_up:
                return M.MAV_LANDED_STATE_TAKEOFF
            return M.MAV_LANDED_STATE_ON_GROUND
        if not ap.armed or self._land_complete is not None:
            return M.MAV_LANDED_STATE_ON_GROUND
        if ap.physics.on_ground and not ap.has_flown:
            return M.MAV_LANDED_STATE_ON_GROUND
        if ap.program is Program.LAND or (ap.descending() and ap.program is Program.RTL):
            return M.MAV_LANDED_STATE_LANDING
        return M.MAV_LANDED_STATE_IN_AIR

    # -- arming ----------------------------------------------------------------------------
    def is_force(self, param2: int, arm: bool) -> bool:
        return super().is_force(param2, arm) or (arm and param2 == FORCE_ARM)

    def arm(self, force: bool, now: float, out: list) -> int:
        ap = self.ap
        if self._age(now) < self.arm_delay:
            out.append(statustext(SEV_CRIT, "Arm: Need Position Estimate"))
            return M.MAV_RESULT_FAILED
        if not force and ap.mode in NOT_ARMABLE:
            out.append(statustext(SEV_CRIT, "Arm: Mode not armable"))
            return M.MAV_RESULT_FAILED
        self._touchdown = None
        self._land_complete = None
        ap.do_arm(now, "Arming motors", out)
        return M.MAV_RESULT_ACCEPTED

    def on_disarm(self) -> None:
        self._takeoff_t0 = None
        self._touchdown = None
        self._land_complete = None

    # -- modes -----------------------------------------------------------------------------
    def set_mode_numbers(self, main: int, sub: int, now: float, out: list) -> int:
        return self._mode_number(main, now, out)

    def set_mode_word(self, custom_mode: int, now: float, out: list) -> int:
        return self._mode_number(custom_mode, now, out)

    def _mode_number(self, number: int, now: float, out: list) -> int:
        name = modes.ARDUPILOT_MODES.get(number)
        if name is None:
            out.append(statustext(SEV_WARN, f"No such mode {number}"))
            return M.MAV_RESULT_FAILED
        return self.switch(name, now, out)

    def switch(self, name: str, now: float, out: list) -> int:
        ap = self.ap
        if name == ap.mode:
            return M.MAV_RESULT_ACCEPTED
        if name == "AUTO_RTL":  # needs a DO_LAND_START in a mission: the mock has none
            out.append(statustext(SEV_WARN, "Mode change to AUTO RTL failed: No return path or "))
            out.append(statustext(SEV_WARN, "landing sequence found"))
            return M.MAV_RESULT_FAILED
        if ap.armed and name in NEEDS_POSITION and not self.estimate_ready(now):
            out.append(statustext(SEV_WARN, f"Mode change failed: {name} requires position"))
            return M.MAV_RESULT_FAILED
        ap.set_mode(name)
        return M.MAV_RESULT_ACCEPTED

    def on_mode(self, name: str) -> None:
        self._takeoff_t0 = None
        if name == "GUIDED":
            self.ap.setpoint = None  # GUIDED starts by holding where it is
            self._stopping = None

    # -- takeoff ---------------------------------------------------------------------------
    def takeoff(self, alt: float, frame: int | None, now: float, out: list) -> int:
        """NAV_TAKEOFF: GUIDED, armed, on the ground, altitude > 0 (relative, metres)."""
        ap = self.ap
        if (
            ap.mode != "GUIDED"
            or not ap.armed
            or not ap.physics.on_ground
            or not finite(alt)
            or alt <= 0.0
        ):
            return M.MAV_RESULT_FAILED
        ap.takeoff_down = ap.position[2] - alt
        self._takeoff_t0 = now
        ap.program = Program.GUIDED_TAKEOFF
        p = ap.position
        ap.program_target = Target(position=(p[0], p[1], p[2]))  # spool-up: stay down
        return M.MAV_RESULT_ACCEPTED

    def takeoff_target(self, now: float) -> Target | None:
        ap = self.ap
        t0 = self._takeoff_t0
        if t0 is not None and now - t0 >= self.spool_up:
            p = ap.program_target.position
            if p[2] != ap.takeoff_down:
                ap.program_target = Target(
                    position=(p[0], p[1], ap.takeoff_down), velocity=(0.0, 0.0, 0.0)
                )
        return ap.program_target

    # -- setpoints -------------------------------------------------------------------------
    def setpoint_local_ned(self, msg: mavlink.MAVLink_message, now: float) -> list:
        ap = self.ap
        frame = msg.coordinate_frame
        if ap.mode != "GUIDED":
            ap.stats["setpoints_ignored"] += 1
            return []
        if frame not in _FRAMES:
            return self._stop(now)
        mask = msg.type_mask
        raw_p = (msg.x, msg.y, msg.z)
        raw_v = (msg.vx, msg.vy, msg.vz)
        raw_a = (msg.afx, msg.afy, msg.afz)
        body = frame in (M.MAV_FRAME_BODY_NED, M.MAV_FRAME_BODY_OFFSET_NED)
        pos = ap.rotate(raw_p) if body else raw_p
        if frame != M.MAV_FRAME_LOCAL_NED:
            cur = ap.position
            pos = (pos[0] + cur[0], pos[1] + cur[1], pos[2] + cur[2])
        vel = ap.rotate(raw_v) if body else raw_v
        acc = ap.rotate(raw_a) if body else raw_a
        return self._guided(
            pos if not any(mask & b for b in TM_POS) else NAN3,
            vel if not any(mask & b for b in TM_VEL) else NAN3,
            acc if not any(mask & b for b in TM_ACC) else NAN3,
            yaw_fields(mask, msg.yaw, msg.yaw_rate),
            now,
        )

    def setpoint_global(
        self, msg: mavlink.MAVLink_message, ned: tuple[float, float, float], now: float
    ) -> list:
        if self.ap.mode != "GUIDED":
            self.ap.stats["setpoints_ignored"] += 1
            return []
        mask = msg.type_mask
        return self._guided(
            NAN3 if any(mask & b for b in TM_POS) else ned,
            NAN3 if any(mask & b for b in TM_VEL) else (msg.vx, msg.vy, msg.vz),
            NAN3 if any(mask & b for b in TM_ACC) else (msg.afx, msg.afy, msg.afz),
            yaw_fields(mask, msg.yaw, msg.yaw_rate),
            now,
        )

    def _stop(self, now: float) -> list:
        """Input it cannot use: stop where it is (mode_guided.init(true)), no text."""
        ap = self.ap
        ap.stats["setpoints_rejected"] += 1
        ap.setpoint = None
        ap.setpoint_time = now
        self._stopping = None
        ap.set_hold(None)
        return []

    def _guided(self, pos, vel, acc, yaw: tuple[float, float], now: float) -> list:
        if any(not math.isfinite(x) for x in (*pos, *vel, *acc) if x == x):
            return self._stop(now)
        use_p, use_v, use_a = pos[0] == pos[0], vel[0] == vel[0], acc[0] == acc[0]
        if not (use_v or (use_a and not use_p) or (use_p and not use_a)):
            return self._stop(now)  # nothing, or position + acceleration without velocity
        if use_p and not use_v:
            acc = NAN3  # position only: set_destination
        target = Target(position=pos, velocity=vel, acceleration=acc, yaw=yaw[0], yaw_rate=yaw[1])
        self.ap.accept_setpoint(target, now)
        self._sp_timeout = use_v or use_a
        self._stopping = None
        return []

    def setpoint_target(self, now: float) -> Target | None:
        ap = self.ap
        sp = ap.setpoint
        if sp is None or ap.physics.on_ground:
            return ap.hold_target()  # setpoints never lift it off the ground
        if self._stopping is not None:
            return self._stopping
        if self._sp_timeout and now - ap.setpoint_time > ap.params["GUID_TIMEOUT"]:
            return self._timed_out(sp, now)
        return sp  # the same object: the vehicle model advances it between messages

    def _timed_out(self, sp: Target, now: float) -> Target:
        """GUID_TIMEOUT: velocity and acceleration zeroed; stop about the position the target
        was advanced to (velocity or acceleration only: brake and hold where it stops)."""
        ap = self.ap
        if sp.position[0] == sp.position[0]:
            p = _advance(sp, now - ap.setpoint_time).position
            self._stopping = Target(position=p, velocity=(0.0, 0.0, 0.0), yaw=sp.yaw)
            return self._stopping
        ap.setpoint = None
        ap.set_hold(None)
        return ap.hold_target()

    # -- flight ----------------------------------------------------------------------------
    def after_step(self, now: float, out: list) -> None:
        ap = self.ap
        if not ap.armed:
            return
        on_ground = ap.physics.on_ground
        if ap.program is Program.GUIDED_TAKEOFF:
            self._takeoff_step(now)
            return
        if not on_ground:
            ap.has_flown = True
            self._touchdown = None
            self._land_complete = None
            return
        if self._touchdown is None:
            self._touchdown = now
        if self._land_complete is None and ap.has_flown:
            if now - self._touchdown < LAND_COMPLETE_DELAY:
                return
            self._land_complete = now
        since = self._land_complete if self._land_complete is not None else self._touchdown
        if ap.program is Program.LAND or (ap.descending() and ap.program is Program.RTL):
            limit = LAND_DISARM_DELAY if ap.has_flown else float(ap.params["DISARM_DELAY"])
        else:
            limit = float(ap.params["DISARM_DELAY"])
        if limit > 0 and now - since >= limit:
            ap.do_disarm("Disarming motors", out)

    def _takeoff_step(self, now: float) -> None:
        ap = self.ap
        if ap.physics.on_ground:
            return
        ap.has_flown = True
        alt = ap.home_local[2] - ap.takeoff_down
        if abs(ap.position[2] - ap.takeoff_down) <= TAKEOFF_DONE * max(alt, 1.0):
            p = ap.program_target.position
            ap.program = Program.SETPOINT
            ap.accept_setpoint(Target(position=p), now)
            ap.stats["setpoints"] -= 1  # the takeoff's own target, not a received setpoint
            self._sp_timeout = False
            self._takeoff_t0 = None

    def descent_speed(self) -> float:
        ap = self.ap
        p = ap.params
        if ap.program is Program.DESCEND:
            dn = p.get("PILOT_SPEED_DN", 0) or p.get("PILOT_SPEED_UP", 250)
            return dn / 100.0
        if -ap.position[2] > p["LAND_ALT_LOW"] / 100.0:
            high = p["LAND_SPEED_HIGH"] if p["LAND_SPEED_HIGH"] > 0 else p["WPNAV_SPEED_DN"]
            return high / 100.0
        return p["LAND_SPEED"] / 100.0

    def descent_accel(self) -> float:
        """Pilot modes shape the climb rate with PILOT_ACCEL_Z."""
        if self.ap.program is Program.DESCEND:
            return self.ap.params.get("PILOT_ACCEL_Z", 250) / 100.0
        return math.inf

    def rtl_altitude(self) -> float:
        return self.ap.params["RTL_ALT"] / 100.0

    def rtl_speeds(self) -> tuple[float, float, float]:
        p = self.ap.params
        xy = p["RTL_SPEED"] if p["RTL_SPEED"] > 0 else p["WPNAV_SPEED"]
        return xy / 100.0, p["WPNAV_SPEED_UP"] / 100.0, p["WPNAV_SPEED_DN"] / 100.0

    # -- geofence --------------------------------------------------------------------------
    def on_fence_loaded(self, out: list) -> None:
        """The loader's polygons in the local frame; FENCE_TOTAL as write_fence sets it."""
        ap = self.ap
        proj = ap.local_proj.project
        self._polygons = [[proj(*v) for v in poly] for poly in ap.fence.polygons()]
        self._exclusions = [[proj(*v) for v in poly] for poly in ap.fence.polygons(False)]
        total = sum(len(p) for p in self._polygons + self._exclusions)
        ap.params["FENCE_TOTAL"] = total + 2 if total >= 3 else 0

    def _fence_check(self, texts: list[str]) -> tuple[int, float]:
        """(bitmask of the enabled fences breached now, largest distance outside, m)."""
        ap = self.ap
        p = ap.params
        kinds = int(p["FENCE_TYPE"])
        pos = ap.position
        alt = ap.home_local[2] - pos[2]
        floor_up = alt >= p["FENCE_ALT_MIN"] + p["FENCE_MARGIN"]
        if kinds & F_ALT_MIN and not self._floor_on and floor_up:
            self._floor_on = True
            texts.append("Min Alt fence enabled (auto enable)")
        found: dict[int, float] = {}
        if kinds & F_ALT_MAX and alt >= p["FENCE_ALT_MAX"]:
            found[F_ALT_MAX] = alt - p["FENCE_ALT_MAX"]
        home = math.hypot(pos[0] - ap.home_local[0], pos[1] - ap.home_local[1])
        if kinds & F_CIRCLE and home >= p["FENCE_RADIUS"]:
            found[F_CIRCLE] = home - p["FENCE_RADIUS"]
        if kinds & F_POLYGON:
            out = [q for q in self._polygons if not inside_polygon(pos[0], pos[1], q)]
            out += [q for q in self._exclusions if inside_polygon(pos[0], pos[1], q)]
            if out:
                found[F_POLYGON] = max(distance_outside(pos[0], pos[1], q) for q in out)
        if self._floor_on and kinds & F_ALT_MIN and alt <= p["FENCE_ALT_MIN"]:
            found[F_ALT_MIN] = p["FENCE_ALT_MIN"] - alt
        return sum(found), max(found.values(), default=0.0)

    def fence_step(self, now: float, out: list) -> None:
        ap = self.ap
        if now + 1e-9 < self._fence_next:
            return
        self._fence_next = now + FENCE_CHECK_INTERVAL
        if int(ap.params["FENCE_ENABLE"]) != 1:
            self._breaches, self._floor_on = 0, False
            return
        texts: list[str] = []
        breaches, distance = self._fence_check(texts)
        new = breaches & ~self._breaches
        on_ground = ap.physics.on_ground
        if self._breaches and not breaches and not on_ground:
            texts.append("Fence breach cleared")
        self._breaches = breaches
        if new and ap.armed and not on_ground:
            texts.append(f"{fence_names(new)} breached")
        out.extend(statustext(SEV_NOTICE, t) for t in texts)
        if new and ap.armed and int(ap.params["FENCE_ACTION"]) != 0:
            self._fence_action(int(ap.params["FENCE_ACTION"]), distance, now, out)

    def _fence_action(self, action: int, distance: float, now: float, out: list) -> None:
        """Copter::fence_check: disarm on the ground, LAND far out, else the action's modes."""
        if self.ap.physics.on_ground:
            self.ap.do_disarm("Disarming motors", out)
            return
        far = distance > FENCE_GIVE_UP_DISTANCE
        modes_ = ("LAND",) if far else FENCE_ACTIONS.get(action, ("RTL", "LAND"))
        for name in modes_:
            if self.switch(name, now, out) == M.MAV_RESULT_ACCEPTED:
                return

    def other_command(self, command: int, p: tuple[float, ...], now: float) -> int | None:
        if command == M.MAV_CMD_DO_SET_CAM_TRIGG_DIST:
            return M.MAV_RESULT_ACCEPTED  # recorded: accepted without a camera
        return None

    # -- legacy streams --------------------------------------------------------------------
    def request_data_stream(self, msg: mavlink.MAVLink_message, now: float) -> list:
        sid = msg.req_stream_id
        if sid == M.MAV_DATA_STREAM_ALL:
            groups = list(telemetry.ARDUPILOT_STREAM_GROUPS.values())
        else:
            groups = [telemetry.ARDUPILOT_STREAM_GROUPS.get(sid, ())]
        rate = msg.req_message_rate
        streams = self.ap.streams
        for group in groups:
            for msg_id in group:
                if msg.start_stop and rate > 0:
                    streams.set_interval(msg_id, 1.0 / rate, now)
                else:
                    streams.set_interval(msg_id, 0.0, now)
        return []
