"""ArduCopter 4.7 start-up, GUIDED and mode rules, as recorded on the real ArduCopter SITL.

Ground truth: the project's shared reference recordings of ArduCopter 4.7-dev SITL (``--model +``,
``copter.parm`` defaults): ``startup_probe.json`` and ``behaviour_probe.json`` (two boots, values
given as "a / b"), ``loss_guided*.csv``, ``land_mode.csv``, ``takeoff_*.csv``; digest in
``tests/data/ardupilot_probe_digest.md``.  Written for the mock's DEFAULT configuration (the
recorded start-up times).  Pure logic, no sockets: a fixed step, every message through a
MAVLink 2 round trip, a ground station (255/190) sending HEARTBEAT at 1 Hz as the probes did.
"""

from __future__ import annotations

import math

import mock_sim
import pytest
from pymavlink.dialects.v20 import common as M

DT = 0.004  # fixed step while flying
DT_IDLE = 0.02  # fixed step while waiting on the ground for the estimate
NAN = float("nan")
PVA = 3072  # position + velocity + acceleration (recorded runs)
PV = 3520
POS_ONLY = 3576
VEL_ONLY = 0b110111000111  # 3527
ACC_ONLY = 0b110000111111  # 3135
F_LOCAL_NED, F_LOCAL_OFFSET_NED, F_BODY_NED = 1, 7, 8
GUIDED, LOITER, ALT_HOLD, LAND = 4, 5, 2, 9
ON_GROUND, IN_AIR, TAKEOFF, LANDING = 1, 2, 3, 4

# Recorded start-up times (s after boot) ----------------------------------------------------
#: "EKF3 IMU0 origin set", GPS_GLOBAL_ORIGIN / HOME_POSITION sent unrequested: 19.46 / 19.82 s
ORIGIN_S = 19.5
ORIGIN_WINDOW = (18.5, 21.0)
#: first LOCAL_POSITION_NED (after "EKF3 IMU0 is using GPS" 41.06 / 41.42 s): 41.11 / 41.51 s
LPN_S = 41.0
LPN_WINDOW = (40.0, 43.0)
#: arming refused at 40.05 / 40.55 s, accepted at 41.13 / 42.05 / 42.55 s
ARM_S = 42.0
ARM_REFUSED_UNTIL = 40.5
ARM_ACCEPTED_BY = 42.6
#: vehicle TIMESYNC requests (tc1 = 0), unrequested: first at 9.44 / 9.80 s, then every ~10 s
TIMESYNC_FIRST_WINDOW = (8.5, 11.0)
#: HEARTBEAT system_status BOOT until 2.48 / 2.84 s, then STANDBY
BOOT_STATUS_UNTIL = (1.5, 3.5)
TEXT_NEED_POS = "Arm: Need Position Estimate"  # sev 2, each refused ARM
TEXT_ARMING = "Arming motors"
TEXT_DISARMING = "Disarming motors"

# Recorded flight figures ----------------------------------------------------------------
#: NAV_TAKEOFF 5 m, after its ACK: landed_state TAKEOFF 3.31-3.37 s; 0.1 m (vz < -0.2)
#: 3.82-3.85 s; max climb 1.79-1.80 m/s; 4.9 m 7.80-7.88 s; IN_AIR 8.17 s
TKO_STATE_WINDOW = (3.0, 3.6)
TKO_LIFTOFF_WINDOW = (3.5, 4.2)
TKO_CLIMB_WINDOW = (1.6, 2.0)
TKO_4P9_WINDOW = (7.4, 8.3)
TKO_IN_AIR_WINDOW = (7.6, 8.8)
#: LAND from 5 m: LANDING 0.11-0.13 s, descent from 0.27-0.30 s at 0.49-0.50 m/s (3 m .. 0.5 m),
#: ON_GROUND 12.0-12.13 s after the command, disarm 0.37-0.55 s after ON_GROUND
LAND_LANDING_BY = 0.5
LAND_DESCENT_START = (0.15, 0.6)  # first vz > 0.1 m/s (0.23 m/s at 0.5 s)
LAND_SPEED_WINDOW = (0.45, 0.55)
LAND_ON_GROUND_WINDOW = (11.0, 13.0)
LAND_DISARM_AFTER_ON_GROUND = (0.3, 0.7)
#: stream at 2 m/s stopped: 2.0 m/s kept for 3.0 s (GUID_TIMEOUT 3), vx 0.28 at 4 s, then back;
#: max 7.42 m and final 6.01 m beyond the last setpoint; speed < 0.1 from ~8 s; still GUIDED
LOSS_CARRY_SPEED = (1.8, 2.2)
LOSS_FINAL_BEYOND = (5.0, 7.0)
LOSS_MAX_BEYOND = (6.0, 8.5)
#: hover hold stream stopped: within 0.026 m and 0.026 m/s for 15 s
HOLD_MAX_DEV = 0.1
#: LOITER without RC from 5 m: "SIM Hit ground at 2.445570 m/s" 2.85 s after the mode change
#: (PILOT_SPEED_DN 0 -> PILOT_SPEED_UP 2.5 m/s)
NO_RC_GROUND_AFTER = (2.3, 3.6)
NO_RC_DESCENT_SPEED = (2.2, 2.8)
#: armed on the ground in GUIDED, setpoints 5 m up: no lift-off (0.001 m); "Disarming motors"
#: 9.93 s after arming (DISARM_DELAY 10)
GROUND_DISARM_AFTER_ARM = (9.0, 11.0)


class Sim(mock_sim.Sim):
    """One ArduCopter vehicle, a ground station and a sim clock."""

    def __init__(self, **kw: object) -> None:
        super().__init__("ardupilot", **kw)

    def cmd_replies(self, command: int, *params: float, tsys: int = 1, tcomp: int = 1) -> list:
        p = list(params) + [0.0] * (7 - len(params))
        return self.send(M.MAVLink_command_long_message(tsys, tcomp, command, 0, *p))

    def cmd(self, command: int, *params: float) -> int:
        replies = self.cmd_replies(command, *params, tsys=self.ap.system_id)
        acks = [r for r in replies if r.get_type() == "COMMAND_ACK" and r.command == command]
        assert len(acks) == 1, f"one COMMAND_ACK expected for {command}, got {replies}"
        assert acks[0].target_system == 255 and acks[0].target_component == 190
        return acks[0].result

    def mode(self, number: int) -> int:
        return self.cmd(M.MAV_CMD_DO_SET_MODE, 1, number)

    def arm(self) -> int:
        return self.cmd(M.MAV_CMD_COMPONENT_ARM_DISARM, 1)

    def request(self, msg_id: int, hz: float) -> int:
        return self.cmd(M.MAV_CMD_SET_MESSAGE_INTERVAL, msg_id, 1e6 / hz)

    def sp(self, mask=PVA, pos=(0.0, 0.0, 0.0), vel=(0.0, 0.0, 0.0), acc=(0.0, 0.0, 0.0),
           frame=F_LOCAL_NED) -> list:  # fmt: skip
        return self.send(
            M.MAVLink_set_position_target_local_ned_message(
                int(self.t * 1000), self.ap.system_id, 1, frame, mask, *pos, *vel, *acc, 0, 0
            )
        )

    def run(self, seconds: float, sp=None, rate: float = 50.0, until=None, dt: float = DT):
        return super().run(seconds, sp, rate, until, dt)

    def hb(self):
        return self.rt([self.ap.heartbeat()])[-1]

    def of(self, mtype: str, since: float = -1.0, until: float = math.inf) -> list:
        return [(t, m) for t, m in self.out if m.get_type() == mtype and since <= t <= until]

    def texts(self, since: float = -1.0) -> list[str]:
        return [m.text.strip() for _t, m in self.of("STATUSTEXT", since)]

    def landed_changes(self, since: float = -1.0) -> list[tuple[float, int]]:
        changes: list[tuple[float, int]] = []
        for t, m in self.of("EXTENDED_SYS_STATE", since):
            if not changes or changes[-1][1] != m.landed_state:
                changes.append((t, m.landed_state))
        return changes


def ready_armed_guided(sim: Sim) -> float:
    """The probes' start: streams requested, GUIDED, ARM retried every 2 s until accepted (at
    the recorded ~42 s); returns the time of the accepted ARM."""
    sim.run(1.0)
    assert sim.request(M.MAVLINK_MSG_ID_LOCAL_POSITION_NED, 50) == M.MAV_RESULT_ACCEPTED
    assert sim.request(M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE, 20) == M.MAV_RESULT_ACCEPTED
    assert sim.mode(GUIDED) == M.MAV_RESULT_ACCEPTED
    for _ in range(40):
        if sim.arm() == M.MAV_RESULT_ACCEPTED:
            return sim.t
        sim.run(2.0, dt=DT_IDLE)
    raise AssertionError(f"never armable (recorded: from ~{ARM_S} s); texts {sim.texts()[-5:]}")


def hover(sim: Sim, alt: float = 5.0) -> tuple[float, float, float]:
    """Boot, arm, NAV_TAKEOFF, settled hover in GUIDED; returns the hover position."""
    ready_armed_guided(sim)
    assert sim.cmd(M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, alt) == M.MAV_RESULT_ACCEPTED
    z0 = sim.ap.position[2]
    assert sim.run(25.0, until=lambda: sim.ap.position[2] < z0 - alt + 0.1)
    sim.run(4.0)
    p = sim.ap.position
    assert not sim.ap.landed and sim.ap.armed and abs(p[2] - (z0 - alt)) < 0.3
    return p


def trace(sim: Sim, seconds: float, **kw) -> list[tuple[float, tuple, tuple]]:
    rows: list[tuple[float, tuple, tuple]] = []

    def rec() -> bool:
        rows.append((sim.t, sim.ap.position, sim.ap.velocity))
        return False

    sim.run(seconds, until=rec, **kw)
    return rows


# ------------------------------------------------------------------------ start-up
def test_only_heartbeat_and_boot_chatter_until_streams_requested() -> None:
    sim = Sim()
    sim.run(ORIGIN_WINDOW[0] - 0.5, dt=DT_IDLE)
    types = {m.get_type() for _t, m in sim.out}
    allowed = {"HEARTBEAT", "STATUSTEXT", "PARAM_VALUE", "TIMESYNC"}
    assert types <= allowed, (
        f"recorded: no telemetry stream before a request (only HEARTBEAT, boot STATUSTEXT, "
        f"PARAM_VALUE, TIMESYNC); got extra {sorted(types - allowed)}"
    )
    n_hb = len(sim.of("HEARTBEAT", 0.0, 10.0))
    assert 9 <= n_hb <= 13, f"recorded: HEARTBEAT ~1 Hz (12 in the first 10 s), got {n_hb}"


def test_heartbeat_boot_then_standby() -> None:
    sim = Sim()
    sim.run(5.0, dt=DT_IDLE)
    hbs = sim.of("HEARTBEAT")
    assert hbs and all(
        m.type == M.MAV_TYPE_QUADROTOR and m.autopilot == M.MAV_AUTOPILOT_ARDUPILOTMEGA
        and m.custom_mode == 0 for _t, m in hbs
    ), "recorded: type 2, autopilot 3, STABILIZE (custom_mode 0) at boot"  # fmt: skip
    assert hbs[0][1].system_status == M.MAV_STATE_BOOT, "recorded: first HEARTBEAT MAV_STATE_BOOT"
    first_standby = next(t for t, m in hbs if m.system_status == M.MAV_STATE_STANDBY)
    assert BOOT_STATUS_UNTIL[0] <= first_standby <= BOOT_STATUS_UNTIL[1], (
        f"recorded: STANDBY from 2.48 / 2.84 s, got {first_standby:.2f} s"
    )


def test_timesync_origin_and_home_sent_unrequested() -> None:
    sim = Sim()
    sim.run(ORIGIN_WINDOW[1] + 2.0, dt=DT_IDLE)
    ts = sim.of("TIMESYNC")
    assert ts, "recorded: the vehicle sends TIMESYNC (tc1 = 0) unrequested from 9.44 / 9.80 s"
    assert TIMESYNC_FIRST_WINDOW[0] <= ts[0][0] <= TIMESYNC_FIRST_WINDOW[1], (
        f"recorded: first TIMESYNC at 9.44 / 9.80 s, got {ts[0][0]:.2f} s"
    )
    assert ts[0][1].tc1 == 0, "recorded: the vehicle's TIMESYNC is a request (tc1 = 0)"
    for mtype in ("GPS_GLOBAL_ORIGIN", "HOME_POSITION"):
        got = sim.of(mtype)
        assert got, f"recorded: {mtype} sent unrequested once the origin is set (19.46 s)"
        assert ORIGIN_WINDOW[0] <= got[0][0] <= ORIGIN_WINDOW[1], (
            f"recorded: first {mtype} at the origin, 19.46 s (origin set 19.46 / 19.82 s), "
            f"got {got[0][0]:.2f} s"
        )
    assert not sim.of("LOCAL_POSITION_NED"), "recorded: no LOCAL_POSITION_NED without a request"


def test_interval_requests_accepted_before_the_estimate_position_appears_later() -> None:
    sim = Sim()
    sim.run(2.0, dt=DT_IDLE)
    assert sim.request(M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE, 5) == M.MAV_RESULT_ACCEPTED
    sim.run(8.0, dt=DT_IDLE)
    assert sim.request(M.MAVLINK_MSG_ID_LOCAL_POSITION_NED, 10) == M.MAV_RESULT_ACCEPTED, (
        "recorded: SET_MESSAGE_INTERVAL(LOCAL_POSITION_NED) at 10 s ACCEPTED"
    )
    n_ess = len(sim.of("EXTENDED_SYS_STATE", 2.0, 5.0))
    assert n_ess >= 10, f"recorded: EXTENDED_SYS_STATE flows at once (4.3 Hz), got {n_ess} in 3 s"
    sim.run(3.0, dt=DT_IDLE)
    assert not sim.of("LOCAL_POSITION_NED"), "recorded: 0 Hz LOCAL_POSITION_NED 3 s after the ACK"
    replies = sim.cmd_replies(M.MAV_CMD_GET_MESSAGE_INTERVAL, 32)
    iv = [r for r in replies if r.get_type() == "MESSAGE_INTERVAL"]
    assert iv and iv[0].interval_us == 100000, "recorded: MESSAGE_INTERVAL 100000 us at 13 s"
    sim.run(2.5, dt=DT_IDLE)
    t_req = sim.t
    assert sim.cmd(M.MAV_CMD_REQUEST_MESSAGE, 242) == M.MAV_RESULT_ACCEPTED, (
        "recorded: REQUEST_MESSAGE(HOME_POSITION) at 15.5 s ACCEPTED"
    )
    sim.run(1.0, dt=DT_IDLE)
    assert not sim.of("HOME_POSITION", t_req), "recorded: no HOME_POSITION before the origin"
    sim.run(LPN_WINDOW[1] + 1.0 - sim.t, dt=DT_IDLE)
    lpn = sim.of("LOCAL_POSITION_NED")
    assert lpn, f"recorded: first LOCAL_POSITION_NED at 41.11 / 41.51 s (LPN_S {LPN_S})"
    assert LPN_WINDOW[0] <= lpn[0][0] <= LPN_WINDOW[1], (
        f"recorded: first LOCAL_POSITION_NED at 41.11 / 41.51 s, got {lpn[0][0]:.2f} s"
    )


def test_arming_refused_until_the_position_estimate() -> None:
    sim = Sim()
    sim.run(15.0, dt=DT_IDLE)
    assert sim.mode(GUIDED) == M.MAV_RESULT_ACCEPTED, (
        "recorded: GUIDED accepted disarmed at 15.0 s, before the estimate"
    )
    sim.run(0.2)
    assert sim.hb().custom_mode == GUIDED
    attempts: list[tuple[float, int, list[str]]] = []
    sim.run(1.0, dt=DT_IDLE)
    while sim.t < ARM_ACCEPTED_BY + 2.0:
        t = sim.t
        result = sim.arm()
        sim.run(0.1)
        attempts.append((t, result, sim.texts(t)))
        if result == M.MAV_RESULT_ACCEPTED:
            break
        sim.run(1.9, dt=DT_IDLE)
    for t, result, texts in attempts:
        if t <= ARM_REFUSED_UNTIL:
            assert result == M.MAV_RESULT_FAILED, (
                f"recorded: ARM before ~41 s refused with MAV_RESULT_FAILED (4), got {result} "
                f"at {t:.1f} s"
            )
            assert TEXT_NEED_POS in texts, f"recorded: '{TEXT_NEED_POS}' (sev 2), got {texts}"
    t_ok, result, texts = attempts[-1]
    assert result == M.MAV_RESULT_ACCEPTED and ARM_REFUSED_UNTIL < t_ok <= ARM_ACCEPTED_BY, (
        f"recorded: refused at 40.05 / 40.55 s, accepted at 42.05 / 42.55 s; last attempt "
        f"{t_ok:.1f} s result {result}"
    )
    assert TEXT_ARMING in texts, f"recorded: '{TEXT_ARMING}' on arming, got {texts}"
    crit = [m for _t, m in sim.of("STATUSTEXT") if m.text.strip() == TEXT_NEED_POS]
    assert crit and all(m.severity == M.MAV_SEVERITY_CRITICAL for m in crit)


# ------------------------------------------------------------------------ modes
def test_mode_numbers_on_the_ground_disarmed_and_no_mode_texts() -> None:
    sim = Sim()
    sim.run(LPN_WINDOW[1], dt=DT_IDLE)
    t0 = sim.t
    for number in (0, 2, 3, 5, 6, 9, 16, 17, 21, 4):
        assert sim.mode(number) == M.MAV_RESULT_ACCEPTED, (
            f"recorded: mode {number} ACCEPTED on the ground, disarmed"
        )
        sim.run(0.05)
        assert sim.hb().custom_mode == number, f"recorded: HEARTBEAT custom_mode {number}"
    mode_texts = [t for t in sim.texts(t0) if t.startswith("Mode")]
    assert not mode_texts, f"recorded: no 'Mode: X' status texts, got {mode_texts}"


def test_auto_rtl_and_unknown_modes_refused() -> None:
    sim = Sim()
    sim.run(LPN_WINDOW[1], dt=DT_IDLE)
    assert sim.mode(LOITER) == M.MAV_RESULT_ACCEPTED
    t0 = sim.t
    result = sim.mode(27)
    sim.run(0.1)
    assert result == M.MAV_RESULT_FAILED, f"recorded: AUTO_RTL (27) -> FAILED (4), got {result}"
    assert any(t.startswith("Mode change to AUTO RTL failed") for t in sim.texts(t0)), (
        f"recorded: 'Mode change to AUTO RTL failed: No return path or landing sequence found' "
        f"(sev 4), got {sim.texts(t0)}"
    )
    assert sim.hb().custom_mode == LOITER, "recorded: mode unchanged"
    t1 = sim.t
    result = sim.mode(99)
    sim.run(0.1)
    assert result == M.MAV_RESULT_FAILED, f"recorded: mode 99 -> FAILED (4), got {result}"
    assert "No such mode 99" in sim.texts(t1), f"recorded 'No such mode 99', got {sim.texts(t1)}"
    assert sim.hb().custom_mode == LOITER, "recorded: mode unchanged"


# ------------------------------------------------------------------------ GUIDED on the ground
def test_armed_on_the_ground_setpoints_do_not_lift_off_and_auto_disarm() -> None:
    sim = Sim()
    t_arm = ready_armed_guided(sim)
    z0 = sim.ap.position[2]
    sim.run(3.0, sp=lambda: sim.sp(PVA, pos=(0.0, 0.0, z0 - 5.0)), rate=20.0)
    sim.run(9.0, until=lambda: not sim.ap.armed)
    assert abs(sim.ap.position[2] - z0) < 0.05, "recorded: max height 0.001 m (no lift-off)"
    assert not sim.ap.armed, "recorded: auto-disarm 9.93 s after arming (DISARM_DELAY 10)"
    t_dis = [t for t, m in sim.of("STATUSTEXT", t_arm) if m.text.strip() == TEXT_DISARMING]
    assert t_dis and GROUND_DISARM_AFTER_ARM[0] <= t_dis[0] - t_arm <= GROUND_DISARM_AFTER_ARM[1], (
        f"recorded: '{TEXT_DISARMING}' 9.93 s after arming, got {[x - t_arm for x in t_dis]}"
    )


# ------------------------------------------------------------------------ takeoff
def test_guided_nav_takeoff_timing() -> None:
    sim = Sim()
    ready_armed_guided(sim)
    z0 = sim.ap.position[2]
    assert sim.cmd(M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 5.0) == M.MAV_RESULT_ACCEPTED
    t_ack = sim.t
    status: dict[float, int] = {}

    def watch() -> bool:
        k = round((sim.t - t_ack) / DT)
        if k in (round(2.0 / DT), round(4.0 / DT)):
            status[round(sim.t - t_ack, 1)] = sim.hb().system_status
        return False

    rows: list = []

    def rec() -> bool:
        rows.append((sim.t - t_ack, sim.ap.position, sim.ap.velocity))
        return watch()

    sim.run(10.0, until=rec)
    liftoff = next((t for t, p, v in rows if p[2] < z0 - 0.1 and v[2] < -0.2), None)
    assert liftoff is not None and TKO_LIFTOFF_WINDOW[0] <= liftoff <= TKO_LIFTOFF_WINDOW[1], (
        f"recorded: first 0.1 m of climb 3.82-3.85 s after the ACK, got {liftoff}"
    )
    climb = max(-v[2] for _t, _p, v in rows)
    assert TKO_CLIMB_WINDOW[0] <= climb <= TKO_CLIMB_WINDOW[1], (
        f"recorded: max climb 1.79-1.80 m/s, got {climb:.2f}"
    )
    t49 = next((t for t, p, _v in rows if p[2] <= z0 - 4.9), None)
    assert t49 is not None and TKO_4P9_WINDOW[0] <= t49 <= TKO_4P9_WINDOW[1], (
        f"recorded: 4.9 m reached 7.80-7.88 s after the ACK, got {t49}"
    )
    changes = [(round(t - t_ack, 2), s) for t, s in sim.landed_changes(t_ack)]
    states = [s for _t, s in changes]
    assert states[:3] == [ON_GROUND, TAKEOFF, IN_AIR] or states[:2] == [TAKEOFF, IN_AIR], (
        f"recorded: ON_GROUND -> TAKEOFF (3.37 s) -> IN_AIR (8.17 s), got {changes}"
    )
    t_tko = next(t for t, s in changes if s == TAKEOFF)
    t_air = next(t for t, s in changes if s == IN_AIR)
    assert TKO_STATE_WINDOW[0] <= t_tko <= TKO_STATE_WINDOW[1], (
        f"recorded: landed_state TAKEOFF 3.31-3.37 s after the ACK, got {t_tko}"
    )
    assert TKO_IN_AIR_WINDOW[0] <= t_air <= TKO_IN_AIR_WINDOW[1], (
        f"recorded: landed_state IN_AIR 8.17 s after the ACK (altitude reached), got {t_air}"
    )
    assert status == {2.0: M.MAV_STATE_STANDBY, 4.0: M.MAV_STATE_ACTIVE}, (
        f"recorded: HEARTBEAT STANDBY while armed on the ground, ACTIVE from ~3.3 s; {status}"
    )


# ------------------------------------------------------------------------ stream loss
def test_stream_stopped_at_2mps_carries_velocity_until_guid_timeout_then_brakes_and_holds() -> None:
    sim = Sim()
    p0 = hover(sim)
    sim.run(2.0, sp=lambda: sim.sp(PVA, pos=p0), rate=50.0)
    t0 = sim.t
    ramp, v_max = 2.0, 2.0

    def along(t: float) -> tuple[float, float, float]:
        if t < ramp:
            s = t / ramp
            x = v_max * ramp * (2.5 * s**4 - 3 * s**5 + s**6)
            v = v_max * (10 * s**3 - 15 * s**4 + 6 * s**5)
            a = v_max * (30 * s**2 - 60 * s**3 + 30 * s**4) / ramp
            return x, v, a
        return v_max * ramp / 2 + v_max * (t - ramp), v_max, 0.0

    last: list = []

    def stream() -> None:
        x, v, a = along(sim.t - t0)
        last[:] = [p0[0] + x]
        sim.sp(PVA, pos=(p0[0] + x, p0[1], p0[2]), vel=(v, 0, 0), acc=(a, 0, 0))

    sim.run(7.0, sp=stream, rate=50.0)
    t_last, x_last = sim.t, last[0]
    rows = trace(sim, 12.0)
    vx_at = {
        k: next(v[0] for t, _p, v in rows if t - t_last >= k) for k in (0.5, 1.0, 2.0, 2.5, 4.0)
    }
    for k in (0.5, 1.0, 2.0, 2.5):
        assert LOSS_CARRY_SPEED[0] <= vx_at[k] <= LOSS_CARRY_SPEED[1], (
            f"recorded: vx 2.01-2.02 m/s until GUID_TIMEOUT (3 s); at {k} s got {vx_at[k]:.2f}"
        )
    assert vx_at[4.0] < 1.0, f"recorded: braking, vx 0.28 m/s at 4 s, got {vx_at[4.0]:.2f}"
    beyond = [p[0] - x_last for _t, p, _v in rows]
    assert LOSS_MAX_BEYOND[0] <= max(beyond) <= LOSS_MAX_BEYOND[1], (
        f"recorded: 7.42 m at the farthest beyond the last setpoint, got {max(beyond):.2f}"
    )
    assert LOSS_FINAL_BEYOND[0] <= beyond[-1] <= LOSS_FINAL_BEYOND[1], (
        f"recorded: holds 6.01 m beyond the last setpoint, got {beyond[-1]:.2f}"
    )
    assert all(math.hypot(*v) < 0.15 for t, _p, v in rows if t - t_last > 10.0), (
        "recorded: at rest (0.009 m/s at 8 s) and holding"
    )
    assert sim.ap.mode == "GUIDED" and sim.hb().custom_mode == GUIDED, "recorded: still GUIDED"
    assert not sim.texts(t_last), f"recorded: no status text, got {sim.texts(t_last)}"


def test_hover_hold_stream_stopped_nothing_happens() -> None:
    sim = Sim()
    p0 = hover(sim)
    sim.run(5.0, sp=lambda: sim.sp(PVA, pos=p0), rate=50.0)
    t_last = sim.t
    rows = trace(sim, 15.0)
    dev = max(math.dist(p, p0) for _t, p, _v in rows)
    speed = max(math.hypot(*v) for _t, _p, v in rows)
    assert dev < HOLD_MAX_DEV, f"recorded: within 0.026 m of the hover for 15 s, got {dev:.3f}"
    assert speed < HOLD_MAX_DEV, f"recorded: max speed 0.026 m/s, got {speed:.3f}"
    assert sim.hb().custom_mode == GUIDED and sim.ap.armed, "recorded: no mode change"
    assert not sim.texts(t_last), f"recorded: no status text, got {sim.texts(t_last)}"


# ------------------------------------------------------------------------ no RC
@pytest.mark.parametrize("number", [LOITER, ALT_HOLD], ids=["LOITER", "ALT_HOLD"])
def test_pilot_modes_without_rc_descend_to_the_ground(number: int) -> None:
    """Recorded for LOITER; the reference notes say ALT_HOLD does the same (throttle 1000)."""
    sim = Sim()
    p0 = hover(sim)
    ground = p0[2] + 5.0
    assert sim.mode(number) == M.MAV_RESULT_ACCEPTED
    t0 = sim.t
    sim.sp(PVA, pos=(p0[0] + 2.0, p0[1], p0[2]))  # ignored outside GUIDED (moved 0.009 m)
    vz_max = 0.0

    def down() -> bool:
        nonlocal vz_max
        vz_max = max(vz_max, sim.ap.velocity[2])
        return sim.ap.landed or sim.ap.position[2] >= ground - 0.02

    assert sim.run(8.0, until=down), "recorded: descends to the ground (hit 2.85 s after LOITER)"
    t_ground = sim.t - t0
    assert NO_RC_GROUND_AFTER[0] <= t_ground <= NO_RC_GROUND_AFTER[1], (
        f"recorded: 'SIM Hit ground' 2.85 s after the mode change, got {t_ground:.2f} s"
    )
    assert NO_RC_DESCENT_SPEED[0] <= vz_max <= NO_RC_DESCENT_SPEED[1], (
        f"recorded: hit the ground at 2.45 m/s (PILOT_SPEED_UP 2.5), got {vz_max:.2f}"
    )
    assert abs(sim.ap.position[0] - p0[0]) < 0.2, "recorded: setpoint in LOITER ignored"
    assert sim.hb().custom_mode == number


# ------------------------------------------------------------------------ landing
@pytest.mark.parametrize("how", ["DO_SET_MODE_LAND", "NAV_LAND"])
def test_land_descends_at_0p5_and_disarms_after_on_ground(how: str) -> None:
    sim = Sim()
    p0 = hover(sim)
    ground = p0[2] + 5.0
    sim.run(2.0, sp=lambda: sim.sp(PVA, pos=p0), rate=50.0)
    if how == "NAV_LAND":
        assert sim.cmd(M.MAV_CMD_NAV_LAND) == M.MAV_RESULT_ACCEPTED
    else:
        assert sim.mode(LAND) == M.MAV_RESULT_ACCEPTED
    t0 = sim.t
    rows: list = []
    t_disarm: list[float] = []

    def rec() -> bool:
        rows.append((sim.t - t0, sim.ap.position, sim.ap.velocity))
        if not sim.ap.armed:
            t_disarm.append(sim.t - t0)
            return True
        return False

    sim.run(16.0, until=rec)
    assert sim.hb().custom_mode == LAND, "recorded: HEARTBEAT custom_mode 9 (LAND)"
    start = next((t for t, _p, v in rows if v[2] > 0.1), None)
    assert start is not None and LAND_DESCENT_START[0] <= start <= LAND_DESCENT_START[1], (
        f"recorded: descent starts 0.27-0.30 s after the command, got {start}"
    )
    mid = [v[2] for _t, p, v in rows if 0.5 <= ground - p[2] <= 3.0]
    assert mid and all(LAND_SPEED_WINDOW[0] <= vz <= LAND_SPEED_WINDOW[1] for vz in mid), (
        f"recorded: 0.49-0.50 m/s from 3 m to 0.5 m (LAND_SPEED 50), got "
        f"{min(mid or [0]):.2f}-{max(mid or [0]):.2f}"
    )
    changes = [(t - t0, s) for t, s in sim.landed_changes(t0)]
    t_landing = next((t for t, s in changes if s == LANDING), None)
    assert t_landing is not None and t_landing <= LAND_LANDING_BY, (
        f"recorded: landed_state LANDING 0.11-0.13 s after the command, got {changes}"
    )
    t_on = next((t for t, s in changes if s == ON_GROUND), None)
    assert t_on is not None and LAND_ON_GROUND_WINDOW[0] <= t_on <= LAND_ON_GROUND_WINDOW[1], (
        f"recorded: ON_GROUND 12.0-12.13 s after the command, got {changes}"
    )
    assert t_disarm, "recorded: LAND disarms by itself"
    gap = t_disarm[0] - t_on
    assert LAND_DISARM_AFTER_ON_GROUND[0] <= gap <= LAND_DISARM_AFTER_ON_GROUND[1], (
        f"recorded: disarm 0.37-0.55 s after ON_GROUND, got {gap:.2f} s"
    )
    assert TEXT_DISARMING in sim.texts(t0), f"recorded: '{TEXT_DISARMING}', got {sim.texts(t0)}"


# ------------------------------------------------------------------------ frames and masks
def test_local_offset_ned_single_message_is_relative_to_the_current_position() -> None:
    sim = Sim()
    p0 = hover(sim)
    sim.sp(PVA, pos=(2.0, 0.0, 0.0), frame=F_LOCAL_OFFSET_NED)
    sim.run(6.0)
    p = sim.ap.position
    assert abs(p[0] - p0[0] - 2.0) < 0.15, f"recorded: moved 2.007 m north, got {p[0] - p0[0]:.3f}"
    assert abs(p[2] - p0[2]) < 0.05 and abs(p[1] - p0[1]) < 0.1, "recorded: moved down 0.001 m"


def test_local_offset_ned_streamed_offsets_follow_the_vehicle() -> None:
    sim = Sim()
    p0 = hover(sim)
    sim.run(1.0, sp=lambda: sim.sp(POS_ONLY, pos=(1.0, 0, 0), frame=F_LOCAL_OFFSET_NED), rate=20)
    sim.run(6.0)
    moved = sim.ap.position[0] - p0[0]
    assert 1.1 <= moved <= 1.6, (
        f"recorded: 1 m offset streamed for 1 s moved 1.316 m (each relative to the current "
        f"position), got {moved:.3f}"
    )


def test_body_ned_offset_is_relative_to_the_current_position() -> None:
    sim = Sim()
    p0 = hover(sim)
    sim.sp(POS_ONLY, pos=(2.0, 0.0, 0.0), frame=F_BODY_NED)
    sim.run(6.0)
    p = sim.ap.position
    moved = math.hypot(p[0] - p0[0], p[1] - p0[1])
    assert 1.8 <= moved <= 2.3, f"recorded: moved (-1.70, -1.19) = 2.08 m, got {moved:.3f}"
    assert abs(p[2] - p0[2]) < 0.05, "recorded: moved down -0.001 m"


def test_wrong_frame_while_hovering_is_silently_a_stop() -> None:
    sim = Sim()
    p0 = hover(sim)
    t0 = sim.t
    replies = sim.sp(PVA, pos=(p0[0] + 2.0, p0[1], p0[2]), frame=M.MAV_FRAME_GLOBAL)
    sim.run(4.0)
    assert abs(sim.ap.position[0] - p0[0]) < 0.1, "recorded: moved north -0.006 m"
    assert sim.hb().custom_mode == GUIDED, "recorded: still GUIDED"
    assert not replies and not sim.texts(t0), (
        f"recorded: no ACK and no status text for SET_POSITION_TARGET_*, got "
        f"{[r.get_type() for r in replies]} {sim.texts(t0)}"
    )


def test_wrong_frame_while_moving_stops_the_vehicle() -> None:
    """Reference notes: "A wrong frame makes it stop" (instead of carrying the last velocity
    for GUID_TIMEOUT = 3 s, i.e. 3 m at 1 m/s)."""
    sim = Sim()
    p0 = hover(sim)
    t0 = sim.t

    def stream() -> None:
        t = sim.t - t0
        sim.sp(PV, pos=(p0[0] + t, p0[1], p0[2]), vel=(1.0, 0, 0))

    sim.run(3.0, sp=stream, rate=20.0)
    sim.sp(PVA, pos=(p0[0] + 10.0, p0[1], p0[2]), frame=M.MAV_FRAME_GLOBAL)
    x_bad = sim.ap.position[0]
    rows = trace(sim, 4.0)
    assert abs(rows[-1][1][0] - x_bad) < 1.0, (
        f"a wrong frame makes it stop: moved {rows[-1][1][0] - x_bad:.2f} m after it "
        f"(the GUID_TIMEOUT carry would be ~3 m)"
    )
    assert math.hypot(*rows[-1][2]) < 0.1 and sim.hb().custom_mode == GUIDED


def test_acceleration_only_setpoints_are_kept_until_guid_timeout() -> None:
    sim = Sim()
    p0 = hover(sim)
    t0 = sim.t
    sim.run(1.06, sp=lambda: sim.sp(ACC_ONLY, acc=(0.5, 0.0, 0.0)), rate=20.0)
    rows = trace(sim, 9.0)
    vmax, t_vmax = max((v[0], t - t0) for t, _p, v in rows)
    assert 1.6 <= vmax <= 2.4 and 3.6 <= t_vmax <= 4.8, (
        f"recorded: 0.5 m/s^2 kept until GUID_TIMEOUT: vn max 2.018 m/s at 4.26 s, got "
        f"{vmax:.2f} m/s at {t_vmax:.2f} s"
    )
    moved = rows[-1][1][0] - p0[0]
    assert 4.5 <= moved <= 7.0, f"recorded: moved 5.81 m north, got {moved:.2f}"
    assert all(abs(v[0]) < 0.1 for t, _p, v in rows if t - t0 > 7.5), (
        "recorded: vn < 0.1 m/s after 5.96 s"
    )


def test_guid_timeout_parameter_sets_the_carry_time() -> None:
    sim = Sim()
    p0 = hover(sim)
    replies = sim.send(
        M.MAVLink_param_set_message(1, 1, b"GUID_TIMEOUT", 1.0, M.MAV_PARAM_TYPE_REAL32)
    )
    echo = [r for r in replies if r.get_type() == "PARAM_VALUE"]
    assert echo and echo[0].param_value == pytest.approx(1.0), "recorded: GUID_TIMEOUT 1.0 echoed"
    sim.run(2.139, sp=lambda: sim.sp(VEL_ONLY, vel=(1.0, 0.0, 0.0)), rate=20.0)
    t_stop, x_stop = sim.t, sim.ap.position[0]
    rows = trace(sim, 6.0)
    travel = rows[-1][1][0] - x_stop
    assert 1.3 <= travel <= 2.2, f"recorded: 1.77 m after the stop (1 s carry), got {travel:.2f}"
    still = next(t - t_stop for t, _p, v in rows if t - t_stop > 1.0 and abs(v[0]) < 0.1)
    assert 1.6 <= still <= 3.2, f"recorded: vn < 0.1 m/s 2.33 s after the stop, got {still:.2f}"
    assert abs(sim.ap.position[2] - p0[2]) < 0.1


# ------------------------------------------------------------------------ commands
def test_unsupported_commands_and_foreign_targets() -> None:
    sim = Sim()
    sim.run(2.0, dt=DT_IDLE)
    for command in (31000, 45000):
        result = sim.cmd(command)
        assert result == M.MAV_RESULT_UNSUPPORTED, f"recorded: {command} -> UNSUPPORTED (3)"
    for p1 in (0.0, 10.0):
        result = sim.cmd(M.MAV_CMD_DO_SET_CAM_TRIGG_DIST, p1)
        assert result == M.MAV_RESULT_ACCEPTED, "recorded: DO_SET_CAM_TRIGG_DIST -> ACCEPTED"
    assert sim.cmd_replies(M.MAV_CMD_REQUEST_MESSAGE, 148, tsys=42, tcomp=1) == [], (
        "recorded: a command to system 42 gets no ACK at all"
    )
    for tsys, tcomp in ((0, 0), (1, 42)):
        replies = sim.cmd_replies(M.MAV_CMD_REQUEST_MESSAGE, 148, tsys=tsys, tcomp=tcomp)
        types = [r.get_type() for r in replies]
        acks = [r for r in replies if r.get_type() == "COMMAND_ACK"]
        assert acks and acks[0].result == M.MAV_RESULT_ACCEPTED and "AUTOPILOT_VERSION" in types, (
            f"recorded: target {tsys}/{tcomp}: ACK ACCEPTED and AUTOPILOT_VERSION, got {types}"
        )
