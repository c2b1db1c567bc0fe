"""The mock's vehicle brain: PX4 and ArduPilot protocol semantics, driven without sockets.

Every message the vehicle produces is packed with a pymavlink MAVLink 2 instance and parsed
back (so its fields are in range and packable); every message it receives went through the
same round trip from a ground-station instance (system 255, component 190).
"""

from __future__ import annotations

import math
import struct

import pytest
from pymavlink import mavutil
from pymavlink.dialects.v20 import common as M

from sitl_mock.autopilot import Autopilot, VehicleConfig
from sitl_mock.geo import EARTH_RADIUS, MapProjection, geodetic_to_ned, ned_to_geodetic
from sitl_mock.modes import PX4_MODES as PX4_MODE_NUMBERS
from sitl_mock.params import PX4_PARAMS

DT = 0.004
NAN = float("nan")
ORIGIN = (47.397742, 8.545594, 488.0)
POS_ONLY = 0b110111111000  # position, no yaw / yaw rate
VEL_ONLY = 0b110111000111
PVA = 0b110000000000


class Sim:
    """One vehicle, a ground station and a sim clock."""

    def __init__(self, flavor: str = "px4", **kw: object) -> None:
        index = int(kw.pop("index", 0))
        kw.setdefault("model", "ideal")  # protocol tests: the exact double integrator
        self.ap = Autopilot(VehicleConfig(index=index, flavor=flavor, **kw))
        self.t = 0.0
        self.gcs = M.MAVLink(None, srcSystem=255, srcComponent=190)
        self.vmav = M.MAVLink(None, srcSystem=self.ap.system_id, srcComponent=1)
        self.events: list = []  # (t, msg) from step()
        self.tel: list = []  # (t, msg) from telemetry()

    def rt(self, msgs: list) -> list:
        """Pack each message as the vehicle and parse it back."""
        out = []
        for m in msgs:
            parsed = M.MAVLink(None).parse_buffer(m.pack(self.vmav))
            assert parsed is not None and len(parsed) == 1
            assert parsed[0].get_type() == m.get_type()
            assert parsed[0].get_srcSystem() == self.ap.system_id
            out.append(parsed[0])
        return out

    def send(self, msg: M.MAVLink_message) -> list:
        parsed = M.MAVLink(None).parse_buffer(msg.pack(self.gcs))[0]
        return self.rt(self.ap.handle(parsed, self.t))

    def cmd(self, command: int, *params: float, target: int | None = None) -> tuple:
        p = list(params) + [0.0] * (7 - len(params))
        tgt = self.ap.system_id if target is None else target
        replies = self.send(M.MAVLink_command_long_message(tgt, 1, command, 0, *p))
        acks = [r for r in replies if r.get_type() == "COMMAND_ACK"]
        # PX4 v1.16 ACKs a DO_SET_MODE twice (recorded), everything else once
        twice = self.ap.flavor == "px4" and command == M.MAV_CMD_DO_SET_MODE
        assert len(acks) == (2 if twice else 1)
        assert all(a.result == acks[0].result for a in acks)
        assert acks[0].command == command
        assert acks[0].target_system == 255 and acks[0].target_component == 190
        return acks[0].result, [r for r in replies if r.get_type() != "COMMAND_ACK"]

    def mode(self, name: str) -> int:
        if self.ap.flavor == "px4":
            from sitl_mock.modes import PX4_MODES

            main, sub = PX4_MODES[name]
            return self.cmd(M.MAV_CMD_DO_SET_MODE, 1, main, sub)[0]
        from sitl_mock.modes import ARDUPILOT_NUMBERS

        return self.cmd(M.MAV_CMD_DO_SET_MODE, 1, ARDUPILOT_NUMBERS[name])[0]

    def arm(self, force: bool = False) -> int:
        return self.cmd(M.MAV_CMD_COMPONENT_ARM_DISARM, 1, 21196 if force else 0)[0]

    def setpoint(self, mask: int, pos=(0.0, 0.0, 0.0), vel=(0.0, 0.0, 0.0), frame: int = 1):
        return self.send(
            M.MAVLink_set_position_target_local_ned_message(
                0, self.ap.system_id, 1, frame, mask, *pos, *vel, 0.0, 0.0, 0.0, 0.0, 0.0
            )
        )

    def run(self, seconds: float, sp=None, rate: float = 20.0, until=None) -> None:
        """Step for ``seconds``; ``sp()`` is called at ``rate`` Hz (a setpoint stream)."""
        every = max(1, round(1.0 / (rate * DT)))
        for k in range(int(round(seconds / DT))):
            self.t += DT
            if sp is not None and k % every == 0:
                sp()
            self.events += [(self.t, m) for m in self.rt(self.ap.step(DT, self.t))]
            self.tel += [(self.t, m) for m in self.rt(self.ap.telemetry(self.t))]
            if until is not None and until():
                return

    def texts(self) -> list[str]:
        """STATUSTEXTs of step(); PX4's event texts end in a tab on the wire, dropped here."""
        return [m.text.rstrip("\t") for _t, m in self.events if m.get_type() == "STATUSTEXT"]

    def hb(self) -> M.MAVLink_heartbeat_message:
        return self.rt([self.ap.heartbeat()])[0]

    def tel_of(self, mtype: str, since: float = -1.0) -> list:
        return [m for t, m in self.tel if m.get_type() == mtype and t > since]


def hover_sp(sim: Sim, down: float = -5.0, north: float = 0.0):
    return lambda: sim.setpoint(POS_ONLY, pos=(north, 0.0, down))


# ------------------------------------------------------------------------------- geo
def test_geo_round_trip_and_distances() -> None:
    proj = MapProjection(ORIGIN[0], ORIGIN[1])
    for n, e in [(0.0, 0.0), (100.0, -50.0), (-2500.0, 3000.0), (1e-4, 0.0)]:
        lat, lon = proj.reproject(n, e)
        n2, e2 = proj.project(lat, lon)
        assert n2 == pytest.approx(n, abs=1e-6) and e2 == pytest.approx(e, abs=1e-6)
    lat, _ = proj.reproject(1000.0, 0.0)  # 1 km north is 1000/R rad of latitude
    assert math.radians(lat - ORIGIN[0]) * EARTH_RADIUS == pytest.approx(1000.0, rel=1e-9)
    lat, lon, alt = ned_to_geodetic(ORIGIN, 30.0, 40.0, -12.0)
    assert alt == pytest.approx(500.0)
    assert geodetic_to_ned(ORIGIN, lat, lon, alt) == pytest.approx((30.0, 40.0, -12.0))


def test_geodetic_messages_consistent_with_truth_for_two_vehicles() -> None:
    sims = [Sim(index=0, spawn_ned=(0.0, 0.0)), Sim(index=1, spawn_ned=(40.0, -25.0))]
    fleet = MapProjection(ORIGIN[0], ORIGIN[1])
    for sim in sims:
        sim.mode("OFFBOARD")
        sim.run(0.3, sp=hover_sp(sim, -6.0, 3.0))
        assert sim.arm() == M.MAV_RESULT_ACCEPTED
        sim.run(8.0, sp=hover_sp(sim, -6.0, 3.0))
    truths = []
    for sim in sims:
        ap = sim.ap
        n, e, d, _vn, _ve, _vd = ap.truth()
        truths.append((n, e, d))
        gpi = sim.tel_of("GLOBAL_POSITION_INT")[-1]
        lpn = sim.tel_of("LOCAL_POSITION_NED")[-1]
        origin = sim.tel_of("GPS_GLOBAL_ORIGIN")[-1]
        home = sim.tel_of("HOME_POSITION")[-1]
        # GLOBAL_POSITION_INT in the fleet frame equals truth (degE7 ~ 1 cm)
        gn, ge = fleet.project(gpi.lat / 1e7, gpi.lon / 1e7)
        assert (gn, ge) == pytest.approx((n, e), abs=0.03)
        assert ORIGIN[2] - gpi.alt / 1000.0 == pytest.approx(d, abs=0.01)
        assert gpi.relative_alt / 1000.0 == pytest.approx(-d, abs=0.01)
        # the local frame is the spawn point: origin + local = truth
        on, oe = fleet.project(origin.latitude / 1e7, origin.longitude / 1e7)
        assert (on, oe) == pytest.approx(ap.spawn, abs=0.02)
        assert origin.altitude == 488000
        assert (lpn.x + on, lpn.y + oe) == pytest.approx((n, e), abs=0.05)
        hn, he = fleet.project(home.latitude / 1e7, home.longitude / 1e7)
        assert (hn, he) == pytest.approx(ap.spawn, abs=0.02)
        assert (home.x, home.y, home.z) == pytest.approx((0.0, 0.0, 0.0), abs=1e-6)
        raw = sim.tel_of("GPS_RAW_INT")[-1]
        assert raw.fix_type == 3 and raw.lat == pytest.approx(gpi.lat, abs=200)
    (n0, e0, _), (n1, e1, _) = truths
    assert (n1 - n0, e1 - e0) == pytest.approx((40.0, -25.0), abs=0.05)


# ------------------------------------------------------------------------ heartbeats
def test_px4_boot_heartbeat_and_mode_encodings() -> None:
    sim = Sim()
    hb = sim.hb()
    assert hb.type == M.MAV_TYPE_QUADROTOR and hb.autopilot == M.MAV_AUTOPILOT_PX4
    assert hb.custom_mode == 0x03040000 and hb.base_mode == 29
    assert hb.system_status == M.MAV_STATE_STANDBY
    assert mavutil.mode_string_v10(hb) == "LOITER"
    expected = {
        "OFFBOARD": (0x00060000, 1, "OFFBOARD"),
        "AUTO.LAND": (0x06040000, 29, "LAND"),
        "AUTO.RTL": (0x05040000, 29, "RTL"),
        "AUTO.TAKEOFF": (0x02040000, 29, "TAKEOFF"),
        "AUTO.LOITER": (0x03040000, 29, "LOITER"),
    }
    for name, (custom, base, decoded) in expected.items():
        assert sim.mode(name) == M.MAV_RESULT_ACCEPTED
        hb = sim.hb()
        assert sim.ap.mode == name
        assert (hb.custom_mode, hb.base_mode) == (custom, base)
        assert mavutil.mode_string_v10(hb) == decoded
    # armed in an AUTO mode: 157
    assert sim.arm() == M.MAV_RESULT_ACCEPTED
    hb = sim.hb()
    assert hb.base_mode == 157 and hb.system_status == M.MAV_STATE_ACTIVE


def test_px4_offboard_armed_heartbeat_is_145() -> None:
    sim = Sim()
    sim.mode("OFFBOARD")
    sim.run(0.5, sp=hover_sp(sim))
    assert sim.arm() == M.MAV_RESULT_ACCEPTED
    hb = sim.hb()
    assert (hb.custom_mode, hb.base_mode) == (0x00060000, 145)
    assert mavutil.mode_string_v10(hb) == "OFFBOARD"


def test_px4_rc_modes_acked_but_not_entered_without_rc_and_unknown_mode_denied() -> None:
    sim = Sim()
    for name, text in (("MANUAL", "Manual"), ("POSCTL", "Position"), ("ALTCTL", "Altitude")):
        result, others = sim.cmd(M.MAV_CMD_DO_SET_MODE, 1, *PX4_MODE_NUMBERS[name])
        assert result == M.MAV_RESULT_ACCEPTED  # PX4 ACKs every mode command
        assert sim.ap.mode == "AUTO.LOITER"
        assert [o.text for o in others] == [f"Switching to {text} is currently not available"]
    assert sim.cmd(M.MAV_CMD_DO_SET_MODE, 1, 42, 0)[0] == M.MAV_RESULT_DENIED
    assert sim.cmd(M.MAV_CMD_DO_SET_MODE, 1, 4, 77)[0] == M.MAV_RESULT_DENIED


def test_legacy_set_mode_message() -> None:
    sim = Sim()
    replies = sim.send(M.MAVLink_set_mode_message(1, 1, 0x00060000))
    assert replies[0].get_type() == "COMMAND_ACK" and replies[0].command == 176
    assert replies[0].result == M.MAV_RESULT_ACCEPTED and sim.ap.mode == "OFFBOARD"
    ap_sim = Sim("ardupilot")
    replies = ap_sim.send(M.MAVLink_set_mode_message(1, 1, 4))
    assert replies[0].command == M.MAVLINK_MSG_ID_SET_MODE  # ArduPilot acks with msg id 11
    assert ap_sim.ap.mode == "GUIDED"


# ---------------------------------------------------------------------- PX4 offboard
def test_px4_arming_in_offboard_without_stream_is_temporarily_rejected() -> None:
    sim = Sim()
    assert sim.mode("OFFBOARD") == M.MAV_RESULT_ACCEPTED  # disarmed: taken without setpoints
    assert sim.ap.mode == "OFFBOARD"
    result, others = sim.cmd(M.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    assert result == M.MAV_RESULT_TEMPORARILY_REJECTED
    assert any(o.get_type() == "STATUSTEXT" for o in others)
    # the recorded text, cut to the 50 characters of STATUSTEXT.text
    assert [o.text for o in others] == ["Arming denied: Resolve system health failures firs"]
    sim.run(1.0)
    assert not sim.ap.armed and not sim.hb().base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED
    # one setpoint is an offboard signal for COM_OF_LOSS_T (1 s), no longer
    hover_sp(sim)()
    sim.run(1.2)
    assert sim.arm() == M.MAV_RESULT_TEMPORARILY_REJECTED
    stale = sim.t
    sim.run(1.0)  # SYS_STATUS at 1 Hz: the next one, at the vehicle's phase, says so too
    sys_status = sim.tel_of("SYS_STATUS", stale)
    assert sys_status and not sys_status[-1].onboard_control_sensors_health & (
        M.MAV_SYS_STATUS_PREARM_CHECK
    )
    # forced arming skips the check
    assert sim.arm(force=True) == M.MAV_RESULT_ACCEPTED


def test_px4_arming_with_20hz_stream_climbs_to_setpoint() -> None:
    sim = Sim()
    sim.mode("OFFBOARD")
    sim.run(1.1, sp=hover_sp(sim, -5.0))
    sys_status = sim.tel_of("SYS_STATUS")[-1]
    assert sys_status.onboard_control_sensors_health & M.MAV_SYS_STATUS_PREARM_CHECK
    assert sim.arm() == M.MAV_RESULT_ACCEPTED
    assert sim.ap.armed
    sim.run(10.0, sp=hover_sp(sim, -5.0))
    n, e, d = sim.ap.position
    assert d == pytest.approx(-5.0, abs=0.05) and abs(n) < 0.01 and abs(e) < 0.01
    assert "Takeoff detected" in sim.texts()
    assert sim.tel_of("EXTENDED_SYS_STATE")[-1].landed_state == M.MAV_LANDED_STATE_IN_AIR
    lpn = sim.tel_of("LOCAL_POSITION_NED")[-1]
    assert lpn.z == pytest.approx(-5.0, abs=0.05)
    att = sim.tel_of("ATTITUDE")[-1]
    assert abs(att.roll) < 0.01 and abs(att.pitch) < 0.01


def test_px4_flying_switch_to_offboard_without_stream_acked_but_not_taken() -> None:
    sim = Sim()
    sim.arm()
    assert sim.cmd(M.MAV_CMD_NAV_TAKEOFF, *[NAN] * 7)[0] == M.MAV_RESULT_ACCEPTED
    sim.run(6.0)
    assert sim.ap.mode == "AUTO.LOITER" and not sim.ap.landed
    assert sim.mode("OFFBOARD") == M.MAV_RESULT_ACCEPTED  # the trap: ACCEPTED ...
    sim.run(1.0)
    assert sim.ap.mode == "AUTO.LOITER"  # ... but not taken
    assert mavutil.mode_string_v10(sim.hb()) == "LOITER"
    # with a stream the switch happens
    sim.run(0.5, sp=hover_sp(sim, -4.0))
    assert sim.mode("OFFBOARD") == M.MAV_RESULT_ACCEPTED
    assert sim.ap.mode == "OFFBOARD"
    sim.run(5.0, sp=hover_sp(sim, -4.0))
    assert sim.ap.position[2] == pytest.approx(-4.0, abs=0.05)


def _offboard_flying(sim: Sim, down: float = -5.0) -> None:
    sim.mode("OFFBOARD")
    sim.run(0.5, sp=hover_sp(sim, down))
    assert sim.arm() == M.MAV_RESULT_ACCEPTED
    sim.run(6.0, sp=hover_sp(sim, down))


def test_px4_offboard_loss_failsafe_after_com_of_loss_t() -> None:
    sim = Sim()
    _offboard_flying(sim)
    last = sim.t
    sim.setpoint(VEL_ONLY, vel=(2.0, 0.0, 0.0))  # last setpoint: fly north
    sim.run(5.0)
    failsafe = "Failsafe activated\t"  # PX4's event text, with its tab
    times = [t for t, m in sim.events if m.get_type() == "STATUSTEXT" and m.text == failsafe]
    assert len(times) == 1
    loss_t = sim.ap.params["COM_OF_LOSS_T"]
    assert loss_t < times[0] - last < loss_t + 0.15  # recorded 1.055-1.14 s with 1.0 s
    assert sim.ap.mode == "POSCTL"  # COM_OBL_RC_ACT 0: Position mode
    hb = sim.hb()
    assert hb.custom_mode == 0x00030000 and mavutil.mode_string_v10(hb) == "POSCTL"
    assert hb.system_status == M.MAV_STATE_CRITICAL
    # until the failsafe it kept the last setpoint (2 m/s north), then, in POSCTL without RC,
    # it stops over the ground and descends at MPC_LAND_SPEED, lands and disarms (recorded)
    sim.run(3.0)
    assert sim.ap.velocity[2] == pytest.approx(sim.ap.params["MPC_LAND_SPEED"], abs=0.02)
    assert math.hypot(*sim.ap.velocity[:2]) < 0.05 and 0.5 < sim.ap.position[0] < 3.0
    sim.run(10.0)
    assert sim.ap.landed and not sim.ap.armed
    assert "Landing detected" in sim.texts() and "Disarmed by landing" in sim.texts()
    assert sim.ap.mode == "OFFBOARD"  # recorded: the failsafe ends with the disarm


def test_px4_offboard_loss_action_and_timeout_follow_params() -> None:
    sim = Sim()
    assert sim.send(M.MAVLink_param_set_message(1, 1, b"COM_OF_LOSS_T", 3.0, 9))
    value = struct.unpack("<f", struct.pack("<i", 4))[0]
    sim.send(M.MAVLink_param_set_message(1, 1, b"COM_OBL_RC_ACT", value, 6))
    _offboard_flying(sim)
    last = sim.t
    sim.run(6.0)
    t_fs = next(t for t, m in sim.events if m.get_type() == "STATUSTEXT" and "Failsafe" in m.text)
    assert 3.0 < t_fs - last < 4.0
    assert sim.ap.mode in ("AUTO.LAND",) or not sim.ap.armed  # Land mode


def test_px4_auto_disarm_after_com_disarm_prflt() -> None:
    sim = Sim()
    assert sim.arm() == M.MAV_RESULT_ACCEPTED
    sim.run(9.5)
    assert sim.ap.armed
    sim.run(1.0)
    assert not sim.ap.armed
    assert "Disarmed by auto preflight disarming" in sim.texts()
    # shorter by parameter
    sim.send(M.MAVLink_param_set_message(1, 1, b"COM_DISARM_PRFLT", 3.0, 9))
    sim.arm()
    t0 = sim.t
    sim.run(5.0, until=lambda: not sim.ap.armed)
    assert sim.t - t0 == pytest.approx(3.0, abs=0.05)


def test_px4_takeoff_to_mis_takeoff_alt_then_land_and_disarm() -> None:
    sim = Sim()
    sim.arm()
    assert sim.cmd(M.MAV_CMD_NAV_TAKEOFF, *[NAN] * 7)[0] == M.MAV_RESULT_ACCEPTED
    assert sim.ap.mode == "AUTO.TAKEOFF"
    assert mavutil.mode_string_v10(sim.hb()) == "TAKEOFF"
    sim.run(1.0)
    assert sim.tel_of("EXTENDED_SYS_STATE")[-1].landed_state == M.MAV_LANDED_STATE_TAKEOFF
    sim.run(7.0)
    assert sim.ap.mode == "AUTO.LOITER"
    assert -sim.ap.position[2] == pytest.approx(2.5, abs=0.05)  # MIS_TAKEOFF_ALT
    assert sim.tel_of("EXTENDED_SYS_STATE")[-1].landed_state == M.MAV_LANDED_STATE_IN_AIR
    assert sim.cmd(M.MAV_CMD_NAV_LAND, 0, 0, 0, NAN, NAN, NAN, NAN)[0] == M.MAV_RESULT_ACCEPTED
    assert sim.ap.mode == "AUTO.LAND"
    sim.run(1.0)
    assert sim.tel_of("EXTENDED_SYS_STATE")[-1].landed_state == M.MAV_LANDED_STATE_LANDING
    assert sim.ap.velocity[2] == pytest.approx(0.7, abs=0.05)  # MPC_LAND_SPEED
    sim.run(10.0)
    assert sim.ap.landed and not sim.ap.armed
    texts = sim.texts()
    assert "Landing detected" in texts and "Disarmed by landing" in texts


def test_px4_takeoff_altitude_from_param_and_command() -> None:
    sim = Sim()
    sim.send(M.MAVLink_param_set_message(1, 1, b"MIS_TAKEOFF_ALT", 6.0, 9))
    sim.arm()
    sim.cmd(M.MAV_CMD_NAV_TAKEOFF, *[NAN] * 7)
    sim.run(12.0)
    assert -sim.ap.position[2] == pytest.approx(6.0, abs=0.05)
    # param7 is AMSL in PX4: 488 + 10 = 10 m above home
    sim2 = Sim()
    sim2.arm()
    sim2.cmd(M.MAV_CMD_NAV_TAKEOFF, NAN, NAN, NAN, NAN, NAN, NAN, 498.0)
    sim2.run(15.0)
    assert -sim2.ap.position[2] == pytest.approx(10.0, abs=0.05)


def test_px4_rtl_returns_home_and_lands() -> None:
    sim = Sim()
    sim.send(M.MAVLink_param_set_message(1, 1, b"RTL_RETURN_ALT", 8.0, 9))
    _offboard_flying(sim)
    sim.run(8.0, sp=hover_sp(sim, -5.0, 15.0))
    assert sim.ap.position[0] == pytest.approx(15.0, abs=0.2)
    assert sim.cmd(M.MAV_CMD_NAV_RETURN_TO_LAUNCH)[0] == M.MAV_RESULT_ACCEPTED
    assert sim.ap.mode == "AUTO.RTL"
    peak = 0.0
    for _ in range(60):
        sim.run(0.5)
        peak = max(peak, -sim.ap.position[2])
        if not sim.ap.armed:
            break
    assert not sim.ap.armed and sim.ap.landed
    assert peak == pytest.approx(8.0, abs=0.3)
    assert math.hypot(*sim.ap.position[:2]) < 0.3


def test_px4_disarm_in_flight_needs_force() -> None:
    sim = Sim()
    _offboard_flying(sim)
    result, _ = sim.cmd(M.MAV_CMD_COMPONENT_ARM_DISARM, 0)
    assert result == M.MAV_RESULT_TEMPORARILY_REJECTED and sim.ap.armed
    result, _ = sim.cmd(M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 21196)
    assert result == M.MAV_RESULT_ACCEPTED and not sim.ap.armed
    sim.run(2.0, sp=hover_sp(sim))
    assert sim.ap.landed and sim.ap.position[2] == 0.0  # fell, did not go through


def test_refuse_arm_fault_denies_with_statustext() -> None:
    for flavor in ("px4", "ardupilot"):
        sim = Sim(flavor, refuse_arm=True, estimate_delay=0.0)
        result, others = sim.cmd(M.MAV_CMD_COMPONENT_ARM_DISARM, 1, 21196)
        assert result == M.MAV_RESULT_DENIED and not sim.ap.armed
        assert others and others[0].get_type() == "STATUSTEXT"
        sim.ap.config.refuse_arm = False  # faults flip it at runtime
        if flavor == "ardupilot":
            sim.mode("GUIDED")
        assert sim.arm() == M.MAV_RESULT_ACCEPTED


def test_attitude_follows_commanded_acceleration() -> None:
    sim = Sim()
    _offboard_flying(sim)
    start = sim.t
    sim.run(0.5, sp=lambda: sim.setpoint(VEL_ONLY, vel=(5.0, 0.0, 0.0)))
    att = sim.tel_of("ATTITUDE", since=start)[-1]
    assert att.pitch < -0.1 and abs(att.roll) < 0.01  # accelerating north: nose down
    q = sim.rt([sim.ap.telemetry_message(M.MAVLINK_MSG_ID_ATTITUDE_QUATERNION, sim.t)])
    assert q[0].q1 ** 2 + q[0].q2 ** 2 + q[0].q3 ** 2 + q[0].q4 ** 2 == pytest.approx(1.0)


# -------------------------------------------------------------- setpoint type masks
def test_every_type_mask_and_frame_is_handled_without_errors() -> None:
    for flavor in ("px4", "ardupilot"):
        sim = Sim(flavor, estimate_delay=0.0)
        if flavor == "ardupilot":
            sim.mode("GUIDED")
        for frame in (1, 7, 8, 9, 0, 4, 21):
            for mask in range(0, 1 << 12, 3):
                sim.setpoint(mask, pos=(1.0, 2.0, -3.0), vel=(0.5, 0.0, -0.2), frame=frame)
        assert sim.ap.stats["errors"] == 0
        assert sim.ap.stats["setpoints"] > 0 and sim.ap.stats["setpoints_rejected"] > 0


def test_px4_frames_body_ned_rotates_and_other_frames_rejected() -> None:
    sim = Sim()
    replies = sim.setpoint(POS_ONLY, pos=(1.0, 0.0, -2.0), frame=M.MAV_FRAME_LOCAL_ENU)
    assert replies and replies[0].get_type() == "STATUSTEXT" and "unsupported" in replies[0].text
    replies = sim.setpoint(POS_ONLY, pos=(1.0, 0.0, -2.0), frame=M.MAV_FRAME_LOCAL_OFFSET_NED)
    assert replies and replies[0].get_type() == "STATUSTEXT"
    force = M.POSITION_TARGET_TYPEMASK_FORCE_SET | 0b110000111111
    replies = sim.setpoint(force)
    assert replies and "force" in replies[0].text
    _offboard_flying(sim)
    sim.ap.physics.yaw = math.pi / 2  # facing east: body forward is east
    sim.run(3.0, sp=lambda: sim.setpoint(VEL_ONLY | 1024, vel=(2.0, 0.0, 0.0), frame=8))
    vn, ve, _vd = sim.ap.velocity
    assert ve == pytest.approx(2.0, abs=0.05) and abs(vn) < 0.05


def test_px4_position_velocity_acceleration_setpoint_tracked() -> None:
    sim = Sim()
    _offboard_flying(sim)
    w, amp, t0 = 0.5, 3.0, sim.t

    def sp() -> None:
        t = sim.t - t0
        sim.send(
            M.MAVLink_set_position_target_local_ned_message(
                0, 1, 1, 1, PVA, amp * math.sin(w * t), 0.0, -5.0,
                amp * w * math.cos(w * t), 0.0, 0.0,
                -amp * w * w * math.sin(w * t), 0.0, 0.0, 0.0, 0.0,
            )
        )  # fmt: skip

    sim.run(20.0, sp=sp, rate=50.0)
    t = sim.t - t0
    assert sim.ap.position[0] == pytest.approx(amp * math.sin(w * t), abs=0.1)


def test_set_position_target_global_int() -> None:
    sim = Sim(spawn_ned=(10.0, 10.0))
    _offboard_flying(sim)
    lat, lon = MapProjection(*sim.ap.local_origin[:2]).reproject(8.0, -6.0)
    msg = M.MAVLink_set_position_target_global_int_message(
        0, 1, 1, M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, POS_ONLY,
        int(round(lat * 1e7)), int(round(lon * 1e7)), 7.0, 0, 0, 0, 0, 0, 0, 0, 0,
    )  # fmt: skip
    sim.run(12.0, sp=lambda: sim.send(msg))
    assert sim.ap.position == pytest.approx((8.0, -6.0, -7.0), abs=0.05)


# ------------------------------------------------------------------------- commands
def test_unsupported_and_other_system_commands() -> None:
    sim = Sim()
    result, _ = sim.cmd(M.MAV_CMD_DO_SET_SERVO, 1, 1500)
    assert result == M.MAV_RESULT_UNSUPPORTED
    replies = sim.send(M.MAVLink_command_int_message(1, 1, 0, 31000, 0, 0, 0, 0, 0, 0, 0, 0, 0))
    assert replies[0].result == M.MAV_RESULT_UNSUPPORTED
    assert sim.ap.stats["unsupported_commands"] == 2
    # addressed to system 7: no reply at all, counted
    before = sim.ap.stats["ignored_other_system"]
    msg = M.MAVLink_command_long_message(
        7, 1, M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0
    )
    assert sim.send(msg) == [] and not sim.ap.armed
    assert sim.send(M.MAVLink_param_request_list_message(7, 1)) == []
    assert sim.ap.stats["ignored_other_system"] == before + 2
    # broadcast is for everyone
    assert sim.cmd(M.MAV_CMD_COMPONENT_ARM_DISARM, 1, target=0)[0] == M.MAV_RESULT_ACCEPTED


def test_command_int_set_mode_and_takeoff() -> None:
    sim = Sim()
    sim.arm()
    replies = sim.send(
        M.MAVLink_command_int_message(
            1, 1, M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, M.MAV_CMD_NAV_TAKEOFF, 0, 0,
            NAN, NAN, NAN, NAN, 0, 0, 4.0,
        )
    )  # fmt: skip
    assert replies[0].result == M.MAV_RESULT_ACCEPTED
    sim.run(10.0)
    assert -sim.ap.position[2] == pytest.approx(4.0, abs=0.05)


def test_request_message_and_capabilities() -> None:
    for flavor, enc in (
        ("px4", M.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE),
        ("ardupilot", M.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_C_CAST),
    ):
        sim = Sim(flavor, estimate_delay=0.0)
        result, others = sim.cmd(M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_AUTOPILOT_VERSION)
        assert result == M.MAV_RESULT_ACCEPTED and others[0].get_type() == "AUTOPILOT_VERSION"
        caps = others[0].capabilities
        for bit in (
            M.MAV_PROTOCOL_CAPABILITY_MAVLINK2,
            M.MAV_PROTOCOL_CAPABILITY_COMMAND_INT,
            M.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED,
            enc,
        ):
            assert caps & bit
        assert not caps & M.MAV_PROTOCOL_CAPABILITY_FTP  # not implemented: not advertised
        result, others = sim.cmd(M.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES, 1)
        assert result == M.MAV_RESULT_ACCEPTED and others[0].get_type() == "AUTOPILOT_VERSION"
        for msg_id, mtype in (
            (M.MAVLINK_MSG_ID_HOME_POSITION, "HOME_POSITION"),
            (M.MAVLINK_MSG_ID_GPS_GLOBAL_ORIGIN, "GPS_GLOBAL_ORIGIN"),
            (M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE, "EXTENDED_SYS_STATE"),
        ):
            result, others = sim.cmd(M.MAV_CMD_REQUEST_MESSAGE, msg_id)
            assert result == M.MAV_RESULT_ACCEPTED and others[0].get_type() == mtype
        result, others = sim.cmd(M.MAV_CMD_REQUEST_MESSAGE, 12345)
        assert result in (M.MAV_RESULT_DENIED, M.MAV_RESULT_FAILED) and not others


def test_set_message_interval_rates_off_and_default() -> None:
    sim = Sim()
    lpn = M.MAVLINK_MSG_ID_LOCAL_POSITION_NED
    assert sim.cmd(M.MAV_CMD_SET_MESSAGE_INTERVAL, lpn, 200000)[0] == M.MAV_RESULT_ACCEPTED
    t0 = sim.t
    sim.run(2.0)
    assert len(sim.tel_of("LOCAL_POSITION_NED", t0)) == pytest.approx(10, abs=1)
    result, others = sim.cmd(M.MAV_CMD_GET_MESSAGE_INTERVAL, lpn)
    assert others[0].get_type() == "MESSAGE_INTERVAL" and others[0].interval_us == 200000
    sim.cmd(M.MAV_CMD_SET_MESSAGE_INTERVAL, lpn, -1)
    t0 = sim.t
    sim.run(1.0)
    assert sim.tel_of("LOCAL_POSITION_NED", t0) == []
    sim.cmd(M.MAV_CMD_SET_MESSAGE_INTERVAL, lpn, 0)  # back to the default 30 Hz
    t0 = sim.t
    sim.run(1.0)
    assert len(sim.tel_of("LOCAL_POSITION_NED", t0)) == pytest.approx(30, abs=1)
    assert len(sim.tel_of("HEARTBEAT", t0)) == 1
    assert sim.cmd(M.MAV_CMD_SET_MESSAGE_INTERVAL, 12345, 1000)[0] == M.MAV_RESULT_FAILED
    alt = M.MAVLINK_MSG_ID_ALTITUDE  # off by default, available on request
    assert sim.cmd(M.MAV_CMD_SET_MESSAGE_INTERVAL, alt, 100000)[0] == M.MAV_RESULT_ACCEPTED
    t0 = sim.t
    sim.run(1.0)
    assert len(sim.tel_of("ALTITUDE", t0)) == pytest.approx(10, abs=1)


def test_vehicles_stream_at_their_own_phase_and_keep_it_when_a_rate_is_set() -> None:
    """Vehicles of one fleet (their seeds apart) send LOCAL_POSITION_NED on different physics
    steps, each within one interval of boot at its phase; a new rate for a running stream
    counts from its last message (PX4's MavlinkStream), one that was off starts at once."""
    sims = [Sim(index=i, seed=i) for i in range(8)]
    firsts = []
    for sim in sims:
        sim.run(0.2)
        t_first = next(t for t, m in sim.tel if m.get_type() == "LOCAL_POSITION_NED")
        assert t_first == pytest.approx(sim.ap.phase / 30.0, abs=DT + 1e-9)
        firsts.append(round(t_first / DT))
    assert len(set(firsts)) >= 4, firsts  # over the 8 steps of a 30 Hz interval (before: 1)
    sim = sims[0]
    lpn = M.MAVLINK_MSG_ID_LOCAL_POSITION_NED
    last = max(t for t, m in sim.tel if m.get_type() == "LOCAL_POSITION_NED")
    sim.cmd(M.MAV_CMD_SET_MESSAGE_INTERVAL, lpn, 100000)  # 10 Hz
    t0 = sim.t
    sim.run(0.3)
    nxt = min(t for t, m in sim.tel if m.get_type() == "LOCAL_POSITION_NED" and t > t0)
    assert nxt == pytest.approx(last + 0.1, abs=DT + 1e-9)
    alt = M.MAVLINK_MSG_ID_ALTITUDE  # off until asked
    sim.cmd(M.MAV_CMD_SET_MESSAGE_INTERVAL, alt, 100000)
    t0 = sim.t
    sim.run(0.05)
    assert min(t for t, m in sim.tel if m.get_type() == "ALTITUDE") <= t0 + DT + 1e-9


def test_ping_and_timesync() -> None:
    sim = Sim()
    sim.t = 2.5
    replies = sim.send(M.MAVLink_ping_message(123456, 7, 0, 0))
    assert len(replies) == 1 and replies[0].seq == 7 and replies[0].time_usec == 123456
    assert (replies[0].target_system, replies[0].target_component) == (255, 190)
    replies = sim.send(M.MAVLink_timesync_message(0, 987654321))
    assert replies[0].ts1 == 987654321 and replies[0].tc1 == int(2.5e9)
    assert sim.send(M.MAVLink_timesync_message(5, 6)) == []  # a reply: not answered


def test_never_raises_on_any_common_message() -> None:
    """Every message of the common dialect, with zero / empty fields, for both flavors."""
    for flavor in ("px4", "ardupilot"):
        sim = Sim(flavor)
        n = 0
        for cls in M.mavlink_map.values():
            args = []
            for name, ftype in zip(cls.fieldnames, cls.fieldtypes, strict=True):
                length = cls.array_lengths[cls.ordered_fieldnames.index(name)]
                if ftype == "char":
                    args.append(b"")
                elif length:
                    args.append([0] * length)
                elif ftype in ("float", "double"):
                    args.append(0.0)
                else:
                    args.append(0)
            msg = cls(*args)
            sim.ap.handle(msg, sim.t)  # no round trip needed: raw objects are fine too
            sim.run(0.004)
            n += 1
        assert n > 200 and sim.ap.stats["errors"] == 0
        assert sim.ap.stats["unknown_messages"] > 100


def test_reboot_comes_back_on_the_ground_with_a_new_boot_time() -> None:
    sim = Sim(spawn_ned=(5.0, 5.0))
    _offboard_flying(sim)
    sim.ap.reboot(sim.t)
    assert not sim.ap.armed and sim.ap.landed and sim.ap.mode == "AUTO.LOITER"
    assert sim.ap.truth()[:3] == pytest.approx((5.0, 5.0, 0.0), abs=1e-6)
    assert sim.ap.boot_time == sim.t and sim.ap.stats["reboots"] == 1
    sim.run(0.1)
    assert sim.tel_of("LOCAL_POSITION_NED")[-1].time_boot_ms <= 100


# ----------------------------------------------------------------------- parameters
def test_param_list_is_complete_and_int_params_are_bytewise() -> None:
    sim = Sim(index=2)
    values = sim.send(M.MAVLink_param_request_list_message(3, 1))
    assert len(values) == len(PX4_PARAMS)
    assert sorted(v.param_index for v in values) == list(range(len(values)))
    assert all(v.param_count == len(values) for v in values)
    by_name = {v.param_id: v for v in values}
    for name in (
        "CAL_ACC0_ID", "CAL_GYRO0_ID", "CAL_MAG0_ID", "SYS_HITL", "MIS_TAKEOFF_ALT",
        "COM_OF_LOSS_T", "COM_OBL_RC_ACT", "COM_DISARM_PRFLT", "MPC_XY_VEL_MAX",
        "MPC_Z_VEL_MAX_UP", "MPC_Z_VEL_MAX_DN", "MPC_ACC_HOR_MAX", "RTL_RETURN_ALT",
    ):  # fmt: skip
        assert name in by_name
    acc = by_name["CAL_ACC0_ID"]
    assert acc.param_type == M.MAV_PARAM_TYPE_INT32
    assert struct.unpack("<i", struct.pack("<f", acc.param_value))[0] == 1310988
    sysid = by_name["MAV_SYS_ID"]
    assert struct.unpack("<i", struct.pack("<f", sysid.param_value))[0] == 3
    assert by_name["MIS_TAKEOFF_ALT"].param_type == M.MAV_PARAM_TYPE_REAL32
    assert by_name["MIS_TAKEOFF_ALT"].param_value == pytest.approx(2.5)
    # read by index and by name; unknown names get no answer
    r = sim.send(M.MAVLink_param_request_read_message(3, 1, b"", acc.param_index))
    assert r[0].param_id == "CAL_ACC0_ID"
    r = sim.send(M.MAVLink_param_request_read_message(3, 1, b"SYS_HITL", -1))
    assert r[0].param_id == "SYS_HITL" and r[0].param_index == by_name["SYS_HITL"].param_index
    assert sim.send(M.MAVLink_param_request_read_message(3, 1, b"NO_SUCH_PARAM", -1)) == []


def test_param_set_round_trip_and_obeyed() -> None:
    sim = Sim()
    wire = struct.unpack("<f", struct.pack("<i", 5))[0]
    r = sim.send(M.MAVLink_param_set_message(1, 1, b"COM_OBL_RC_ACT", wire, 6))
    assert r[0].param_id == "COM_OBL_RC_ACT" and r[0].param_type == M.MAV_PARAM_TYPE_INT32
    assert struct.unpack("<i", struct.pack("<f", r[0].param_value))[0] == 5
    assert sim.ap.params["COM_OBL_RC_ACT"] == 5
    r = sim.send(M.MAVLink_param_set_message(1, 1, b"MPC_XY_VEL_MAX", 3.0, 9))
    assert r[0].param_value == pytest.approx(3.0) and sim.ap.params["MPC_XY_VEL_MAX"] == 3.0
    _offboard_flying(sim)
    top = 0.0
    for _ in range(20):
        sim.run(0.25, sp=lambda: sim.setpoint(VEL_ONLY, vel=(10.0, 0.0, 0.0)))
        top = max(top, math.hypot(*sim.ap.velocity[:2]))
    assert 2.95 < top <= 3.0 + 1e-9
    assert sim.ap.mode == "OFFBOARD"


def test_ardupilot_params_are_c_cast() -> None:
    sim = Sim("ardupilot")
    r = sim.send(M.MAVLink_param_request_read_message(1, 1, b"DISARM_DELAY", -1))
    assert r[0].param_type == M.MAV_PARAM_TYPE_INT8 and r[0].param_value == 10.0
    r = sim.send(M.MAVLink_param_request_read_message(1, 1, b"GUID_TIMEOUT", -1))
    assert r[0].param_type == M.MAV_PARAM_TYPE_REAL32 and r[0].param_value == 3.0
    r = sim.send(M.MAVLink_param_set_message(1, 1, b"DISARM_DELAY", 4.0, 2))
    assert r[0].param_value == 4.0 and sim.ap.params["DISARM_DELAY"] == 4


# ------------------------------------------------------------------------ ArduPilot
def test_ardupilot_silent_until_asked_and_gated_by_the_estimate() -> None:
    sim = Sim("ardupilot", estimate_delay=2.0)  # origin at 2.0 * 19.5 / 41 = 0.95 s
    sim.run(0.9)
    assert {m.get_type() for _t, m in sim.tel} == {"HEARTBEAT"}
    sim.run(0.1)  # the origin is set: GPS_GLOBAL_ORIGIN and HOME_POSITION come unrequested
    assert {m.get_type() for _t, m in sim.tel} == {
        "HEARTBEAT",
        "GPS_GLOBAL_ORIGIN",
        "HOME_POSITION",
    }
    hb = sim.hb()
    assert hb.autopilot == M.MAV_AUTOPILOT_ARDUPILOTMEGA and hb.custom_mode == 0
    assert mavutil.mode_string_v10(hb) == "STABILIZE"
    lpn = M.MAVLINK_MSG_ID_LOCAL_POSITION_NED
    for msg_id in (lpn, M.MAVLINK_MSG_ID_HOME_POSITION, M.MAVLINK_MSG_ID_SYS_STATUS):
        assert sim.cmd(M.MAV_CMD_SET_MESSAGE_INTERVAL, msg_id, 100000)[0] == (M.MAV_RESULT_ACCEPTED)
    t_asked = sim.t
    sim.run(0.9)  # t = 1.9: estimate not there yet
    assert sim.tel_of("LOCAL_POSITION_NED") == []
    assert len(sim.tel_of("HOME_POSITION", since=t_asked)) >= 8  # the origin exists
    status = sim.tel_of("SYS_STATUS")[-1]
    assert not status.onboard_control_sensors_health & M.MAV_SYS_STATUS_PREARM_CHECK
    sim.run(0.5)
    assert len(sim.tel_of("LOCAL_POSITION_NED")) >= 3 and sim.tel_of("HOME_POSITION")
    status = sim.tel_of("SYS_STATUS")[-1]
    assert status.onboard_control_sensors_health & M.MAV_SYS_STATUS_PREARM_CHECK


def test_ardupilot_request_data_stream() -> None:
    sim = Sim("ardupilot", estimate_delay=0.0)
    sim.send(M.MAVLink_request_data_stream_message(1, 1, M.MAV_DATA_STREAM_POSITION, 10, 1))
    sim.send(M.MAVLink_request_data_stream_message(1, 1, M.MAV_DATA_STREAM_EXTRA1, 4, 1))
    sim.run(1.0)
    assert len(sim.tel_of("GLOBAL_POSITION_INT")) == pytest.approx(10, abs=1)
    assert len(sim.tel_of("LOCAL_POSITION_NED")) == pytest.approx(10, abs=1)
    assert len(sim.tel_of("ATTITUDE")) == pytest.approx(4, abs=1)
    sim.send(M.MAVLink_request_data_stream_message(1, 1, M.MAV_DATA_STREAM_ALL, 0, 0))
    t0 = sim.t
    sim.run(1.0)
    assert {m.get_type() for t, m in sim.tel if t > t0} == {"HEARTBEAT"}


def test_ardupilot_mode_numbers_decode() -> None:
    sim = Sim("ardupilot", estimate_delay=0.0)
    for name, number in (("GUIDED", 4), ("LOITER", 5), ("RTL", 6), ("LAND", 9)):
        assert sim.mode(name) == M.MAV_RESULT_ACCEPTED
        hb = sim.hb()
        assert hb.custom_mode == number and mavutil.mode_string_v10(hb) == name
    assert sim.cmd(M.MAV_CMD_DO_SET_MODE, 1, 99)[0] == M.MAV_RESULT_FAILED


def test_ardupilot_guided_disarmed_and_arming_needs_the_estimate() -> None:
    sim = Sim("ardupilot", estimate_delay=1.0)
    assert sim.mode("GUIDED") == M.MAV_RESULT_ACCEPTED  # disarmed, before the estimate
    result, others = sim.cmd(M.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    assert result == M.MAV_RESULT_FAILED and not sim.ap.armed
    assert others[0].get_type() == "STATUSTEXT" and "Need Position Estimate" in others[0].text
    sim.run(1.1)
    assert sim.arm() == M.MAV_RESULT_ACCEPTED and sim.ap.armed
    hb = sim.hb()
    # armed on the ground reads STANDBY: ArduCopter is ACTIVE only while flying (recorded)
    assert hb.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED and hb.system_status == M.MAV_STATE_STANDBY


def test_ardupilot_setpoints_never_lift_off_only_takeoff_does() -> None:
    sim = Sim("ardupilot", estimate_delay=0.0, spool_up=1.0)
    sim.mode("GUIDED")
    sim.arm()
    sim.run(3.0, sp=hover_sp(sim, -5.0))
    assert sim.ap.landed and sim.ap.position[2] == 0.0 and sim.ap.armed
    result, _ = sim.cmd(M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 10.0)
    assert result == M.MAV_RESULT_ACCEPTED
    sim.run(0.9)
    assert sim.ap.landed and sim.ap.armed  # spooling up: still ON_GROUND (as recorded)
    ess = sim.rt([sim.ap.telemetry_message(M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE, sim.t)])[0]
    assert ess.landed_state == M.MAV_LANDED_STATE_ON_GROUND
    sim.run(0.2)
    ess = sim.rt([sim.ap.telemetry_message(M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE, sim.t)])[0]
    assert ess.landed_state == M.MAV_LANDED_STATE_TAKEOFF
    sim.run(2.9)  # up to speed at WPNAV_ACCEL_Z (1 m/s^2), still far from 10 m
    d0, t0 = sim.ap.position[2], sim.t
    sim.run(1.0)
    climb = -(sim.ap.position[2] - d0) / (sim.t - t0)
    assert climb == pytest.approx(sim.ap.params["WPNAV_SPEED_UP"] / 100.0, abs=0.02)
    sim.run(8.0)
    assert -sim.ap.position[2] == pytest.approx(10.0, abs=0.05) and sim.ap.mode == "GUIDED"
    # takeoff is refused when not GUIDED / not armed / flying
    assert sim.cmd(M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 6.0)[0] == M.MAV_RESULT_FAILED


def _ardupilot_flying(sim: Sim) -> None:
    sim.mode("GUIDED")
    sim.arm()
    sim.cmd(M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 5.0)
    sim.run(8.0)
    assert -sim.ap.position[2] == pytest.approx(5.0, abs=0.1)


def test_ardupilot_guid_timeout_keeps_velocity_then_holds() -> None:
    sim = Sim("ardupilot", estimate_delay=0.0, spool_up=0.2)
    _ardupilot_flying(sim)
    sim.run(3.0, sp=lambda: sim.setpoint(VEL_ONLY, vel=(2.0, 0.0, 0.0)))
    last = sim.t
    sim.run(2.8)  # stream stopped: the last velocity is kept for GUID_TIMEOUT
    assert sim.ap.velocity[0] == pytest.approx(2.0, abs=0.01)
    sim.run(4.0)  # then it stops and holds
    assert math.hypot(*sim.ap.velocity) < 0.05 and sim.ap.mode == "GUIDED"
    n = sim.ap.position[0]
    sim.run(2.0)
    assert sim.ap.position[0] == pytest.approx(n, abs=0.05)
    assert sim.t - last > sim.ap.params["GUID_TIMEOUT"]


def test_ardupilot_land_at_half_a_metre_per_second_and_disarm() -> None:
    sim = Sim("ardupilot", estimate_delay=0.0, spool_up=0.2)
    _ardupilot_flying(sim)
    assert sim.cmd(M.MAV_CMD_NAV_LAND)[0] == M.MAV_RESULT_ACCEPTED
    assert sim.ap.mode == "LAND" and mavutil.mode_string_v10(sim.hb()) == "LAND"
    sim.run(3.0)
    assert sim.ap.velocity[2] == pytest.approx(0.5, abs=0.01)
    sim.run(12.0)
    assert sim.ap.landed and not sim.ap.armed


def test_ardupilot_auto_disarm_after_disarm_delay() -> None:
    sim = Sim("ardupilot", estimate_delay=0.0)
    sim.mode("GUIDED")
    sim.arm()
    sim.run(9.5)
    assert sim.ap.armed
    sim.run(1.0)
    assert not sim.ap.armed
