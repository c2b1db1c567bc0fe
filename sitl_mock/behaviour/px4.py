"""PX4 v1.16 rules, as recorded on a real PX4 SITL (SIH quadrotor).

* OFFBOARD needs an *offboard signal*: a setpoint younger than COM_OF_LOSS_T.  One is enough
  to enter OFFBOARD in the air and to arm in it; without one the mode command is still ACKed
  ACCEPTED but the mode is not entered ("Switching to Offboard is currently not available"),
  and arming is TEMPORARILY_REJECTED ("Arming denied: Resolve system health failures first").
  On the ground disarmed OFFBOARD is entered whatever the setpoints.
* Every DO_SET_MODE that names a mode is ACKed ACCEPTED, entered or not: confirm from HEARTBEAT.
  Modes that need RC (manual, stabilized, acro, altitude, position) are not entered without it.
* Offboard loss: "Failsafe activated" about 1.07 s after the last setpoint (COM_OF_LOSS_T +
  :data:`FAILSAFE_LATENCY`), then the COM_OBL_RC_ACT action.  POSCTL without RC descends at
  MPC_LAND_SPEED and lands; after the disarm the mode reads OFFBOARD again, as recorded.
* Takeoff from the ground: the vehicle model spools up (COM_SPOOLUP_TIME) and ramps
  (MPC_TKO_RAMP_T); "Takeoff detected" and the IN_AIR landed state come when the ramp starts.
* Land detector: "Landing detected" :data:`LAND_DETECT_SOFT` after a crawl touchdown
  (:data:`LAND_DETECT_HARD` after a faster one), "Disarmed by landing" COM_DISARM_LAND later.
* No "Mode: X" status texts.
* Geofence (``navigator/geofence.cpp``, ``navigator_main.cpp``, commander ``geofenceCheck.cpp``
  and ``failsafe/failsafe.cpp``): checked every :data:`GEOFENCE_CHECK_INTERVAL` while GF_ACTION
  is not 0 (None), in every mode, OFFBOARD included: the uploaded polygons (lat/lon PNPOLY),
  GF_MAX_VER_DIST above home's altitude and GF_MAX_HOR_DIST from home (each 0 = off).  A
  polygon that does not contain home is dropped at upload ("Geofence invalid, doesn't contain
  Home position").  A breach while armed: "Geofence: ..." (critical), then for GF_ACTION 2 / 3
  / 5 "Failsafe activated" and AUTO.LOITER (hold where it stops) / AUTO.RTL / AUTO.LAND, 4
  terminates (disarm), 1 only warns.  The action is taken once per breach (the mock's reading
  of the failsafe's OnModeChangeOrDisarm clear condition).
"""

from __future__ import annotations

import math

from pymavlink.dialects.v20 import common as mavlink

from sitl_mock import modes, telemetry
from sitl_mock.behaviour.base import (
    NAN3,
    TM_ACC,
    TM_FORCE,
    TM_POS,
    TM_VEL,
    Behaviour,
    finite,
    statustext,
    yaw_fields,
)
from sitl_mock.fence import FenceRules, inside_polygon
from sitl_mock.physics import NAN, Target
from sitl_mock.programs import Program

M = mavlink
SEV_INFO = M.MAV_SEVERITY_INFO
SEV_CRIT = M.MAV_SEVERITY_CRITICAL

#: "Failsafe activated" this long after COM_OF_LOSS_T has elapsed (recorded 1.055-1.14 s
#: after the last setpoint with COM_OF_LOSS_T 1 s)
FAILSAFE_LATENCY = 0.07
#: touchdown to "Landing detected": recorded 1.1 s after a 0.7 m/s descent, 3.0-4.7 s after
#: AUTO.LAND's 0.3 m/s crawl (PX4's land detector waits for the thrust to come down)
LAND_DETECT_HARD = 1.1
LAND_DETECT_SOFT = 3.0
HARD_TOUCHDOWN = 0.5
#: takeoff ramp start to "Takeoff detected" (recorded 1.79-1.84 s after the ARM ACK, the
#: ramp starting after COM_SPOOLUP_TIME = 1 s)
TAKEOFF_DETECT = 0.78  # m/s: a touchdown at least this fast is detected quickly
#: "Disarmed by landing" came 2.0-2.7 s after "Landing detected" with COM_DISARM_LAND 2 s
DISARM_LATENCY = 0.0
#: PX4's event texts end in a tab on the wire (recorded: "Failsafe activated\t")
EVENT_END = "\t"
MPC_LAND_ALT3 = 1.0  # m, PX4's default: below this AUTO.LAND crawls at MPC_LAND_CRWL
GEOFENCE_CHECK_INTERVAL = 0.2  # s, Navigator::geofence_breach_check
#: GF_ACTION -> mode of the geofence failsafe (geofence_violation_action; "" = terminate)
GEOFENCE_ACTIONS = {2: "AUTO.LOITER", 3: "AUTO.RTL", 4: "", 5: "AUTO.LAND"}
#: mavlink_mission.cpp: MISSION_REQUEST_INT, again after the 250 ms retry timeout, 5 s protocol
#: timeout (no ACK), out-of-sequence items ignored, a polygon of < 3 vertices refused at once
FENCE_RULES = FenceRules(
    request_int=True,
    resend=0.25,
    give_up=5.0,
    wrong_seq_ack=None,
    validate_each=True,
    keeps_frame=True,
    no_transfer_text="IGN MISSION_ITEM: No transfer\t",
    busy_text="WPM: REJ. CMD: Busy\t",
    cancel_ack=False,
)

CAPABILITIES = (
    M.MAV_PROTOCOL_CAPABILITY_MAVLINK2
    | M.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
    | M.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE
    | M.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED
    | M.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_GLOBAL_INT
)
SW_VERSION = (1 << 24) | (16 << 16) | (0 << 8) | 255  # v1.16.0 release

#: COM_OBL_RC_ACT value -> PX4 mode ("" = disarm: terminate / disarm actions)
OFFBOARD_LOSS_ACTIONS = {
    0: "POSCTL",
    1: "ALTCTL",
    2: "STABILIZED",
    3: "AUTO.RTL",
    4: "AUTO.LAND",
    5: "AUTO.LOITER",
    6: "",
    7: "",
}
#: modes that need stick input: not entered without RC; flown as a descent in a failsafe
NEEDS_RC = frozenset({"MANUAL", "ACRO", "STABILIZED", "ALTCTL", "POSCTL"})
_NAMES = {
    "MANUAL": "Manual",
    "ACRO": "Acro",
    "STABILIZED": "Stabilized",
    "ALTCTL": "Altitude",
    "POSCTL": "Position",
    "OFFBOARD": "Offboard",
}


class PX4Behaviour(Behaviour):
    """PX4 v1.16 (see the module docstring)."""

    flavor = "px4"
    autopilot_type = M.MAV_AUTOPILOT_PX4
    capabilities = CAPABILITIES
    sw_version = SW_VERSION
    boot_mode = modes.PX4_BOOT_MODE
    land_mode = "AUTO.LAND"
    rtl_mode = "AUTO.RTL"
    set_mode_ack_id = M.MAV_CMD_DO_SET_MODE  # PX4 acknowledges SET_MODE as DO_SET_MODE
    request_unknown_result = M.MAV_RESULT_DENIED
    disarm_denied_result = M.MAV_RESULT_TEMPORARILY_REJECTED
    disarm_text = "Disarmed by external command"
    mode_ack_count = 2  # recorded: PX4 v1.16 ACKs every DO_SET_MODE twice
    default_rates = telemetry.PX4_DEFAULT_RATES
    fence_rules = FENCE_RULES
    programs = {
        "AUTO.TAKEOFF": Program.TAKEOFF,
        "AUTO.LAND": Program.LAND,
        "AUTO.RTL": Program.RTL,
        "OFFBOARD": Program.SETPOINT,
        **{name: Program.DESCEND for name in NEEDS_RC},
    }

    def __init__(self, ap) -> None:  # noqa: ANN001 - the Autopilot core
        super().__init__(ap)
        self._gf_polygons: list[list[tuple[float, float]]] = []  # kept across reboots

    def boot(self, now: float) -> None:
        self.setpoint_seen = False  # any offboard setpoint since boot (base_mode STABILIZE)
        self._failsafe_from = ""  # the mode a failsafe left, restored after its disarm
        self._airborne = False  # takeoff detected, not yet landing detected
        self._touchdown: float | None = None
        self._touchdown_speed = 0.0
        self._landed_detected: float | None = None
        self._prev_vd = 0.0
        self._ramp_start: float | None = None
        self._gf_next = now  # next geofence check
        self._gf_breached = False

    # -- readiness -------------------------------------------------------------------------
    def offboard_signal(self, now: float) -> bool:
        """A setpoint younger than COM_OF_LOSS_T (PX4's offboard availability)."""
        t = self.ap.setpoint_time
        return t is not None and now - t <= self.ap.params["COM_OF_LOSS_T"]

    def armable(self, now: float) -> bool:
        return self.ap.mode != "OFFBOARD" or self.offboard_signal(now)

    # -- encodings -------------------------------------------------------------------------
    def mode_words(self) -> tuple[int, int]:
        ap = self.ap
        return (
            modes.px4_base_mode(ap.mode, ap.armed, self.setpoint_seen),
            modes.px4_custom_mode(ap.mode),
        )

    def landed_state(self) -> int:
        ap = self.ap
        if ap.program is Program.TAKEOFF and ap.armed:
            return M.MAV_LANDED_STATE_TAKEOFF
        if ap.descending() and self._airborne:
            return M.MAV_LANDED_STATE_LANDING
        if self._airborne or not ap.physics.on_ground:
            return M.MAV_LANDED_STATE_IN_AIR
        return M.MAV_LANDED_STATE_ON_GROUND

    # -- arming ----------------------------------------------------------------------------
    def arm(self, force: bool, now: float, out: list) -> int:
        ap = self.ap
        if not force and ap.mode == "OFFBOARD" and not self.offboard_signal(now):
            out.append(statustext(SEV_CRIT, "Arming denied: Resolve system health failures first"))
            return M.MAV_RESULT_TEMPORARILY_REJECTED
        self._airborne = not ap.physics.on_ground
        self._touchdown = None
        self._landed_detected = None
        ap.do_arm(now, "Armed by external command" + EVENT_END, out)
        return M.MAV_RESULT_ACCEPTED

    def on_disarm(self) -> None:
        self._airborne = False
        self._touchdown = None
        self._landed_detected = None

    # -- modes -----------------------------------------------------------------------------
    def set_mode_numbers(self, main: int, sub: int, now: float, out: list) -> int:
        name = modes.px4_mode_from_custom(main, sub)
        return M.MAV_RESULT_DENIED if name is None else self.switch(name, now, out)

    def set_mode_word(self, custom_mode: int, now: float, out: list) -> int:
        name = modes.px4_mode_from_custom_mode(custom_mode)
        return M.MAV_RESULT_DENIED if name is None else self.switch(name, now, out)

    def switch(self, name: str, now: float, out: list) -> int:
        """Every named mode is ACKed ACCEPTED; whether it is entered is for HEARTBEAT to say."""
        ap = self.ap
        if name == ap.mode and not ap.failsafe:
            return M.MAV_RESULT_ACCEPTED
        if name in NEEDS_RC or (name == "OFFBOARD" and ap.armed and not self.offboard_signal(now)):
            out.append(
                statustext(SEV_CRIT, f"Switching to {_NAMES[name]} is currently not available")
            )
            return M.MAV_RESULT_ACCEPTED
        if name == "AUTO.TAKEOFF":
            ap.takeoff_down = self._takeoff_down(NAN, None, out)
        self._failsafe_from = ""
        ap.set_mode(name)
        return M.MAV_RESULT_ACCEPTED

    # -- takeoff, reposition ---------------------------------------------------------------
    def _takeoff_down(self, alt: float, frame: int | None, out: list) -> float:
        """Local down of the takeoff target: the requested altitude, at least MIS_TAKEOFF_ALT
        above home (PX4's Takeoff::set_takeoff_position, home being valid), so that a
        repeated NAV_TAKEOFF in the climb keeps its target."""
        ap = self.ap
        min_alt = ap.params["MIS_TAKEOFF_ALT"]
        min_down = ap.home_local[2] - min_alt
        if finite(alt):
            relative = frame in (
                M.MAV_FRAME_GLOBAL_RELATIVE_ALT,
                M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
            )
            amsl = ap.home[2] + alt if relative else alt
            down = ap.local_origin[2] - amsl
            if down <= min_down:
                return down
            sev = SEV_CRIT
        else:
            sev = SEV_INFO
        out.append(statustext(sev, f"Using minimum takeoff altitude: {min_alt:.2f} m"))
        return min_down

    def takeoff(self, alt: float, frame: int | None, now: float, out: list) -> int:
        ap = self.ap
        ap.takeoff_down = self._takeoff_down(alt, frame, out)
        if ap.mode == "AUTO.TAKEOFF":
            ap.enter_program()
        else:
            self._failsafe_from = ""
            ap.set_mode("AUTO.TAKEOFF")
        return M.MAV_RESULT_ACCEPTED

    def takeoff_speed(self) -> float:
        return self.ap.params["MPC_TKO_SPEED"]

    def reposition(self, p: tuple[float, ...], frame: int | None, now: float, out: list) -> int:
        """DO_REPOSITION: go to lat/lon/alt and hold there (AUTO.LOITER)."""
        ap = self.ap
        if not ap.armed or ap.physics.on_ground:
            return M.MAV_RESULT_TEMPORARILY_REJECTED
        lat, lon, alt = p[4], p[5], p[6]
        if frame is not None:
            lat = lat / 1e7 if finite(lat) else NAN
            lon = lon / 1e7 if finite(lon) else NAN
        cur = ap.position
        if finite(lat) and finite(lon) and not (lat == 0 and lon == 0):
            n, e = ap.local_proj.project(lat, lon)
        else:
            n, e = cur[0], cur[1]
        if finite(alt):
            relative = frame in (
                M.MAV_FRAME_GLOBAL_RELATIVE_ALT,
                M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
            )
            d = ap.local_origin[2] - (ap.home[2] + alt if relative else alt)
        else:
            d = cur[2]
        if ap.mode != "AUTO.LOITER":
            ap.set_mode("AUTO.LOITER")
        xy, up, down = self.rtl_speeds()
        ap.set_hold(Target(position=(n, e, d), speed_xy=xy, speed_up=up, speed_down=down))
        return M.MAV_RESULT_ACCEPTED

    # -- setpoints -------------------------------------------------------------------------
    def setpoint_local_ned(self, msg: mavlink.MAVLink_message, now: float) -> list:
        ap = self.ap
        frame = msg.coordinate_frame
        mask = msg.type_mask
        raw_v = (msg.vx, msg.vy, msg.vz)
        raw_a = (msg.afx, msg.afy, msg.afz)
        if frame == M.MAV_FRAME_LOCAL_NED:
            raw_p = (msg.x, msg.y, msg.z)
            pos = tuple(NAN if mask & b else raw_p[i] for i, b in enumerate(TM_POS))
            vel = tuple(NAN if mask & b else raw_v[i] for i, b in enumerate(TM_VEL))
            acc = tuple(NAN if mask & b else raw_a[i] for i, b in enumerate(TM_ACC))
        elif frame == M.MAV_FRAME_BODY_NED:
            pos = NAN3
            vel = self._body_group(raw_v, mask, TM_VEL)
            acc = self._body_group(raw_a, mask, TM_ACC)
        else:
            return ap.reject_setpoint(f"SET_POSITION_TARGET_LOCAL_NED frame {frame} unsupported")
        return self._setpoint(pos, vel, acc, mask, msg.yaw, msg.yaw_rate, now)

    def setpoint_global(
        self, msg: mavlink.MAVLink_message, ned: tuple[float, float, float], now: float
    ) -> list:
        mask = msg.type_mask
        pos = NAN3 if any(mask & b for b in TM_POS) else ned
        raw_v = (msg.vx, msg.vy, msg.vz)
        raw_a = (msg.afx, msg.afy, msg.afz)
        vel = tuple(NAN if mask & b else raw_v[i] for i, b in enumerate(TM_VEL))
        acc = tuple(NAN if mask & b else raw_a[i] for i, b in enumerate(TM_ACC))
        return self._setpoint(pos, vel, acc, mask, msg.yaw, msg.yaw_rate, now)

    def _body_group(
        self, raw: tuple[float, float, float], mask: int, bits: tuple[int, int, int]
    ) -> tuple[float, float, float]:
        """BODY_NED: a group is used unless all its bits are set; ignored axes are 0."""
        if all(mask & b for b in bits):
            return NAN3
        body = tuple(0.0 if mask & b else raw[i] for i, b in enumerate(bits))
        return self.ap.rotate(body)

    def _setpoint(self, pos, vel, acc, mask: int, yaw: float, yaw_rate: float, now: float):
        ap = self.ap
        values = [x for x in (*pos, *vel, *acc) if x == x]
        if not values or any(not math.isfinite(x) for x in values):
            return ap.reject_setpoint("SET_POSITION_TARGET_LOCAL_NED invalid")
        if mask & TM_FORCE and any(x == x for x in acc):
            return ap.reject_setpoint("SET_POSITION_TARGET_LOCAL_NED force not supported")
        y, r = yaw_fields(mask, yaw, yaw_rate)
        target = Target(position=pos, velocity=vel, acceleration=acc, yaw=y, yaw_rate=r)
        ap.accept_setpoint(target, now)
        self.setpoint_seen = True
        return []

    # -- flight ----------------------------------------------------------------------------
    def before_step(self, now: float, dt: float, out: list) -> None:
        ap = self.ap
        if not (ap.armed and ap.mode == "OFFBOARD"):
            return
        last = ap.setpoint_time if ap.setpoint_time is not None else ap.armed_time
        if now - last <= ap.params["COM_OF_LOSS_T"] + FAILSAFE_LATENCY:
            return
        action = OFFBOARD_LOSS_ACTIONS.get(int(ap.params["COM_OBL_RC_ACT"]), "POSCTL")
        out.append(statustext(SEV_CRIT, "Failsafe activated" + EVENT_END))
        self._failsafe_from = ap.mode
        if action:
            ap.set_mode(action, failsafe=True)
        else:
            ap.set_mode("AUTO.LOITER", failsafe=True)
            ap.do_disarm("Disarmed by failsafe", out)

    def after_step(self, now: float, out: list) -> None:
        ap = self.ap
        if not ap.armed:
            return
        if ap.program is Program.TAKEOFF:
            target = ap.program_target.position
            if abs(ap.position[2] - target[2]) < ap.params["NAV_MC_ALT_RAD"]:
                ap.set_mode("AUTO.LOITER")
                ap.set_hold(Target(position=target))
        if not self._airborne and self._took_off(now):
            self._airborne = True
            ap.has_flown = True
            self._touchdown = None
            out.append(statustext(SEV_INFO, "Takeoff detected" + EVENT_END))
        self._land_detector(now, out)
        vd = ap.physics.vel[2]
        if not ap.physics.on_ground:
            self._prev_vd = vd

    def _took_off(self, now: float) -> bool:
        """PX4's land detector reports the takeoff :data:`TAKEOFF_DETECT` after the takeoff
        ramp starts (or when the vehicle is up, for a model without a takeoff ramp)."""
        phys = self.ap.physics
        state = getattr(phys, "takeoff_state", None)
        if state is None:
            return not phys.on_ground
        if state.name not in ("RAMPUP", "FLIGHT"):
            self._ramp_start = None
            return False
        if self._ramp_start is None:
            self._ramp_start = now
        return now - self._ramp_start >= TAKEOFF_DETECT or not phys.on_ground

    def _land_detector(self, now: float, out: list) -> None:
        ap = self.ap
        on_ground = ap.physics.on_ground
        if not on_ground:
            self._touchdown = None
            self._landed_detected = None
            return
        if not ap.has_flown:
            if now - ap.armed_time >= ap.params["COM_DISARM_PRFLT"] > 0:
                ap.do_disarm("Disarmed by auto preflight disarming", out)
            return
        if self._touchdown is None:
            self._touchdown = now
            self._touchdown_speed = max(0.0, self._prev_vd)
        if self._landed_detected is None:
            hard = self._touchdown_speed >= HARD_TOUCHDOWN
            if now - self._touchdown >= (LAND_DETECT_HARD if hard else LAND_DETECT_SOFT):
                self._landed_detected = now
                self._airborne = False
                out.append(statustext(SEV_INFO, "Landing detected" + EVENT_END))
            return
        limit = ap.params["COM_DISARM_LAND"]
        if limit > 0 and now - self._landed_detected >= limit + DISARM_LATENCY:
            restore = self._failsafe_from if ap.failsafe else ""
            ap.do_disarm("Disarmed by landing" + EVENT_END, out)
            if restore:
                ap.set_mode(restore)
                self._failsafe_from = ""

    # -- geofence --------------------------------------------------------------------------
    def on_fence_loaded(self, out: list) -> None:
        """Geofence::_updateFence: keep the inclusion polygons that contain home (and the
        vehicle, when it flies with GF_ACTION set)."""
        ap = self.ap
        keep = []
        flying = ap.armed and not ap.physics.on_ground and ap.params["GF_ACTION"] != 0
        lat, lon, _ = ap.geodetic()
        for poly in ap.fence.polygons():
            if not inside_polygon(ap.home[0], ap.home[1], poly):
                text = "Geofence invalid, doesn't contain Home position"
            elif flying and not inside_polygon(lat, lon, poly):
                text = "Geofence invalid, doesn't contain current vehicle position"
            else:
                keep.append(poly)
                continue
            out.append(statustext(SEV_CRIT, text + EVENT_END))
        self._gf_polygons = keep

    def _geofence_breaches(self) -> list[str]:
        """The "Geofence: ..." texts of what is breached now (geofenceCheck.cpp)."""
        ap = self.ap
        p = ap.params
        lat, lon, alt = ap.geodetic()
        out = []
        if p["GF_MAX_HOR_DIST"] > 0:
            pos, home = ap.position, ap.home_local
            if math.hypot(pos[0] - home[0], pos[1] - home[1]) >= p["GF_MAX_HOR_DIST"]:
                out.append("Geofence: exceeding maximum distance to Home")
        if p["GF_MAX_VER_DIST"] > 0 and alt - ap.home[2] >= p["GF_MAX_VER_DIST"]:
            out.append("Geofence: exceeding maximum altitude above Home")
        if any(not inside_polygon(lat, lon, poly) for poly in self._gf_polygons):
            out.append("Geofence: approaching or outside geofence")
        return out

    def fence_step(self, now: float, out: list) -> None:
        ap = self.ap
        if now + 1e-9 < self._gf_next:
            return
        self._gf_next = now + GEOFENCE_CHECK_INTERVAL
        action = int(ap.params["GF_ACTION"])
        texts = self._geofence_breaches() if action != 0 and ap.armed else []
        if texts and not self._gf_breached:
            out.extend(statustext(SEV_CRIT, t) for t in texts)
            self._geofence_action(action, out)
        self._gf_breached = bool(texts)

    def _geofence_action(self, action: int, out: list) -> None:
        mode = GEOFENCE_ACTIONS.get(action)
        if mode is None:
            return  # 1: warning only
        ap = self.ap
        out.append(statustext(SEV_CRIT, "Failsafe activated" + EVENT_END))
        self._failsafe_from = ""
        if mode:
            ap.set_mode(mode, failsafe=True)
        else:
            ap.do_disarm("Disarmed by failsafe", out)

    def descent_speed(self) -> float:
        """AUTO.LAND's profile (FlightTaskAuto): MPC_Z_V_AUTO_DN above MPC_LAND_ALT1, blending
        to MPC_LAND_SPEED at MPC_LAND_ALT2, MPC_LAND_CRWL below MPC_LAND_ALT3; a descent in a
        mode that needs RC sinks at MPC_LAND_SPEED."""
        ap = self.ap
        p = ap.params
        slow = p["MPC_LAND_SPEED"]
        if ap.program is Program.DESCEND:
            return slow
        h = -ap.position[2]
        if h <= MPC_LAND_ALT3:
            return p.get("MPC_LAND_CRWL", slow)
        fast = max(slow, p["MPC_Z_V_AUTO_DN"])
        alt1, alt2 = p["MPC_LAND_ALT1"], p["MPC_LAND_ALT2"]
        if h <= alt2:
            return slow
        if h >= alt1 or alt1 <= alt2:
            return fast
        return slow + (fast - slow) * (h - alt2) / (alt1 - alt2)

    def rtl_altitude(self) -> float:
        return self.ap.params["RTL_RETURN_ALT"]

    def rtl_speeds(self) -> tuple[float, float, float]:
        p = self.ap.params
        return p["MPC_XY_CRUISE"], p["MPC_Z_V_AUTO_UP"], p["MPC_Z_V_AUTO_DN"]
