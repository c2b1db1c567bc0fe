"""PX4 v1.16 offboard rules, case by case, as recorded on the real PX4 SITL (SIH quadrotor).

Ground truth: the offboard timing table of the project's shared reference recordings of PX4
v1.16.0 SITL (SIH, COM_OF_LOSS_T = 1 s, no RC) and its runs ``single_sp_then_offboard`` and
``loss_offboard``; digest in ``tests/data/ardupilot_probe_digest.md``.  Pure logic, no sockets:
the mock is driven at a fixed step and every message goes through a MAVLink 2 round trip.
"""

from __future__ import annotations

import pytest
from mock_sim import DT, Sim
from pymavlink.dialects.v20 import common as M

POS_ONLY = 0b110111111000

CUSTOM_OFFBOARD = 6 << 16  # 393216, HEARTBEAT custom_mode of OFFBOARD
CUSTOM_POSCTL = 3 << 16  # 196608
CUSTOM_LOITER = (4 << 16) | (3 << 24)  # 50593792, AUTO.LOITER

# Recorded values and the windows a faithful mock must meet --------------------------------
#: "Failsafe activated" after the (last) setpoint: recorded 1.14 s (table), 1.06 s
#: (single_sp_then_offboard), 1.07 s (loss_offboard); COM_OF_LOSS_T = 1 s
FAILSAFE_AFTER_SP = (1.0, 1.3)
#: OFFBOARD entered after the mode command: recorded 0.07 s (table), HEARTBEAT 0.22 s after the
#: setpoint in single_sp_then_offboard
ENTER_WITHIN = 0.3
#: HEARTBEAT POSCTL after the last setpoint: recorded 1.19 s (loss) and 1.21 s (single setpoint)
POSCTL_AFTER_SP = (1.0, 1.5)
#: "Landing detected" after the last setpoint when descending from ~5 m in POSCTL without RC:
#: recorded 9.79 s (loss_offboard, from 5.4 m); descent ~0.7 m/s (z -5.4 -> -0.5 in ~7.5 s)
LANDING_DETECTED_AFTER_SP = (7.0, 13.0)
DESCENT_SPEED = (0.4, 1.0)  # m/s, recorded 0.62-0.80 in loss_offboard
#: "Disarmed by landing" after "Landing detected": recorded 2.00 s and 2.00 s (COM_DISARM_LAND 2)
DISARM_AFTER_LANDING = (1.5, 2.5)
#: HEARTBEAT OFFBOARD DISARMED after "Disarmed by landing": recorded 0.40 s and 0.63 s
REVERT_AFTER_DISARM = 1.5
TEXT_NOT_AVAILABLE = "Switching to Offboard is currently not available"  # recorded text
TEXT_ARM_DENIED = "Arming denied: Resolve system health failures first"  # recorded text
TEXT_FAILSAFE = "Failsafe activated"  # recorded (sev 2, with a trailing tab on the wire)


def airborne_in_loiter() -> Sim:
    """Armed, hovering in AUTO.LOITER after a NAV_TAKEOFF, no setpoint ever sent (as in the
    recording: hovering in AUTO.LOITER with no stream for >= 5 s)."""
    sim = Sim()
    sim.run(1.0)
    assert sim.arm() == M.MAV_RESULT_ACCEPTED  # AUTO.LOITER needs no offboard signal
    assert sim.cmd(M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, float("nan"), 0, 0, float("nan")) == 0
    assert sim.run(40.0, until=lambda: sim.ap.mode == "AUTO.LOITER" and not sim.ap.landed)
    sim.run(6.0)
    assert sim.ap.armed and not sim.ap.landed and sim.ap.mode == "AUTO.LOITER"
    assert sim.hb().custom_mode == CUSTOM_LOITER
    return sim


# ------------------------------------------------------------------------ in the air
def test_one_setpoint_then_offboard_at_once_enters_then_failsafes() -> None:
    sim = airborne_in_loiter()
    sim.hold_here()
    t_sp = sim.t
    assert sim.offboard() == M.MAV_RESULT_ACCEPTED, "recorded: ACK result 0 (twice, 24 ms)"
    sim.run(ENTER_WITHIN)
    hb = sim.hb()
    assert hb.custom_mode == CUSTOM_OFFBOARD, "recorded: OFFBOARD entered after 0.07 s"
    assert hb.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED
    sim.run(2.0)
    fs = sim.text_times(TEXT_FAILSAFE, since=t_sp)
    assert fs, f"recorded: '{TEXT_FAILSAFE}' 1.14 s after the setpoint; got {sim.texts(t_sp)}"
    assert FAILSAFE_AFTER_SP[0] <= fs[0] - t_sp <= FAILSAFE_AFTER_SP[1], (
        f"recorded: failsafe 1.06-1.14 s after the single setpoint, got {fs[0] - t_sp:.3f} s"
    )
    assert sim.hb().custom_mode == CUSTOM_POSCTL, "recorded: POSCTL 1.21 s after the setpoint"


def test_one_setpoint_0p6s_before_the_mode_command_enters_then_failsafes() -> None:
    sim = airborne_in_loiter()
    sim.hold_here()
    t_sp = sim.t
    sim.run(0.6)
    assert sim.offboard() == M.MAV_RESULT_ACCEPTED, "recorded: every DO_SET_MODE ACCEPTED"
    sim.run(0.2)
    assert sim.hb().custom_mode == CUSTOM_OFFBOARD, "recorded: entered (setpoint 0.6 s old)"
    sim.run(2.0)
    fs = sim.text_times(TEXT_FAILSAFE, since=t_sp)
    assert fs, f"recorded: failsafe about 1.1 s after the setpoint; got {sim.texts(t_sp)}"
    assert FAILSAFE_AFTER_SP[0] <= fs[0] - t_sp <= FAILSAFE_AFTER_SP[1], (
        f"recorded: failsafe about 1.1 s after the setpoint, got {fs[0] - t_sp:.3f} s"
    )


@pytest.mark.parametrize("age", [1.2, None], ids=["setpoint_1p2s_old", "no_setpoint"])
def test_stale_or_no_setpoint_offboard_not_entered_but_acked(age: float | None) -> None:
    sim = airborne_in_loiter()
    if age is not None:
        sim.hold_here()
        sim.run(age)
    t_cmd = sim.t
    result = sim.offboard()
    assert result == M.MAV_RESULT_ACCEPTED, "recorded: ACKed ACCEPTED although not entered"
    sim.run(1.5)
    assert sim.hb().custom_mode == CUSTOM_LOITER, "recorded: not entered, stays AUTO.LOITER"
    assert sim.ap.mode == "AUTO.LOITER"
    assert TEXT_NOT_AVAILABLE in sim.texts(t_cmd), (
        f"recorded STATUSTEXT '{TEXT_NOT_AVAILABLE}', got {sim.texts(t_cmd)}"
    )
    assert not sim.text_times(TEXT_FAILSAFE, since=t_cmd), "recorded: no failsafe (not entered)"


def test_one_setpoint_then_20hz_stream_enters_and_stays() -> None:
    """MAVSDK's offboard.start() pattern."""
    sim = airborne_in_loiter()
    p = sim.ap.position
    hold = (p[0], p[1], p[2])
    sim.setpoint(hold)
    t0 = sim.t
    assert sim.offboard() == M.MAV_RESULT_ACCEPTED
    for _ in range(6):
        sim.run(1.0, sp=lambda: sim.setpoint(hold), rate=20.0)
        assert sim.hb().custom_mode == CUSTOM_OFFBOARD, "recorded: entered and stays"
    assert sim.ap.mode == "OFFBOARD" and not sim.ap.failsafe
    assert not sim.text_times(TEXT_FAILSAFE, since=t0), "recorded: no failsafe with a stream"


# ------------------------------------------------------------------------ on the ground
@pytest.mark.parametrize("n_setpoints", [0, 1, 40])
def test_on_the_ground_disarmed_offboard_entered_with_any_number_of_setpoints(
    n_setpoints: int,
) -> None:
    sim = Sim()
    sim.run(1.0)
    if n_setpoints:
        sim.run(n_setpoints / 20.0, sp=lambda: sim.setpoint((0.0, 0.0, 0.0)), rate=20.0)
        sim.run(2.0)  # even a stale stream: "any number of setpoints"
    assert sim.offboard() == M.MAV_RESULT_ACCEPTED
    sim.run(0.3)
    assert sim.hb().custom_mode == CUSTOM_OFFBOARD, (
        f"recorded: on the ground disarmed, OFFBOARD entered with any number of setpoints "
        f"({n_setpoints})"
    )
    assert not sim.ap.armed


@pytest.mark.parametrize("age", [0.02, 0.6], ids=["fresh_20ms", "0p6s_old"])
def test_arming_in_offboard_with_one_recent_setpoint_accepted(age: float) -> None:
    sim = Sim()
    sim.run(1.0)
    assert sim.offboard() == M.MAV_RESULT_ACCEPTED
    sim.run(3.0)
    sim.setpoint((0.0, 0.0, 0.0))
    sim.run(age)
    assert sim.arm() == M.MAV_RESULT_ACCEPTED, (
        f"recorded: arming with a setpoint less than 50 ms or 0.6 s old is accepted ({age} s)"
    )
    sim.run(0.1)
    assert sim.ap.armed


@pytest.mark.parametrize("age", [1.2, None], ids=["setpoint_1p2s_old", "no_setpoint"])
def test_arming_in_offboard_without_a_recent_setpoint_temporarily_rejected(
    age: float | None,
) -> None:
    sim = Sim()
    sim.run(1.0)
    assert sim.offboard() == M.MAV_RESULT_ACCEPTED
    sim.run(3.0)
    if age is not None:
        sim.setpoint((0.0, 0.0, 0.0))
        sim.run(age)
    t = sim.t
    result = sim.arm()
    assert result == M.MAV_RESULT_TEMPORARILY_REJECTED, (
        f"recorded: TEMPORARILY_REJECTED (1), got {result}"
    )
    assert TEXT_ARM_DENIED[:50] in sim.texts(t), (
        f"(50-byte STATUSTEXT field) recorded '{TEXT_ARM_DENIED}', got {sim.texts(t)}"
    )
    sim.run(0.5)
    assert not sim.ap.armed


# ------------------------------------------------------------------------ stream loss
def _offboard_hover_then_stop(sim: Sim) -> float:
    """OFFBOARD hover at 5 m with a 20 Hz hold stream, then the stream stops (loss_offboard:
    hold streamed 5 s, then no more setpoints, GCS HEARTBEAT kept at 1 Hz); the last
    setpoint's time."""
    p = sim.ap.position
    hover = (p[0], p[1], -5.0)
    sim.run(1.0, sp=lambda: sim.setpoint(hover), rate=20.0)  # valid under any entry rule
    assert sim.offboard() == M.MAV_RESULT_ACCEPTED
    sim.run(10.0, sp=lambda: sim.setpoint(hover), rate=20.0)
    assert sim.ap.mode == "OFFBOARD" and abs(sim.ap.position[2] + 5.0) < 0.6
    sim.setpoint(hover)
    return sim.t


def test_loss_failsafe_without_rc_posctl_descends_lands_and_disarms() -> None:
    sim = airborne_in_loiter()
    t_last = _offboard_hover_then_stop(sim)
    z0 = sim.ap.position[2]
    modes_seen: list[tuple[float, int]] = []
    vz_max = 0.0

    def watch() -> bool:
        nonlocal vz_max
        vz_max = max(vz_max, sim.ap.velocity[2])
        if int(round(sim.t / DT)) % 25 == 0:
            modes_seen.append((sim.t - t_last, sim.hb().custom_mode))
        return not sim.ap.armed

    sim.run(20.0, until=watch)
    fs = sim.text_times(TEXT_FAILSAFE, since=t_last)
    assert fs and FAILSAFE_AFTER_SP[0] <= fs[0] - t_last <= FAILSAFE_AFTER_SP[1], (
        f"recorded: '{TEXT_FAILSAFE}' 1.07 s after the last setpoint, got "
        f"{[round(t - t_last, 3) for t in fs]}"
    )
    first_posctl = next((dt for dt, c in modes_seen if c == CUSTOM_POSCTL), None)
    assert first_posctl is not None, "recorded: HEARTBEAT OFFBOARD -> POSCTL at 1.19 s"
    assert POSCTL_AFTER_SP[0] <= first_posctl <= POSCTL_AFTER_SP[1] + 0.1, (
        f"recorded: POSCTL 1.19 s after the last setpoint, got {first_posctl:.2f} s"
    )
    landed = sim.text_times("Landing detected", since=t_last)
    assert landed, f"recorded: descends while in POSCTL and lands; texts {sim.texts(t_last)}"
    assert LANDING_DETECTED_AFTER_SP[0] <= landed[0] - t_last <= LANDING_DETECTED_AFTER_SP[1], (
        f"recorded: 'Landing detected' 9.8 s after the last setpoint (from 5.4 m), got "
        f"{landed[0] - t_last:.2f} s"
    )
    assert all(
        c == CUSTOM_POSCTL for dt, c in modes_seen if first_posctl <= dt < landed[0] - t_last
    )
    assert DESCENT_SPEED[0] <= vz_max <= DESCENT_SPEED[1], (
        f"recorded: descent at about 0.7 m/s, got max {vz_max:.2f} m/s (from z {z0:.2f})"
    )
    disarmed = sim.text_times("Disarmed by landing", since=t_last)
    assert disarmed, f"recorded: 'Disarmed by landing' 11.8 s; texts {sim.texts(t_last)}"
    assert DISARM_AFTER_LANDING[0] <= disarmed[0] - landed[0] <= DISARM_AFTER_LANDING[1], (
        f"recorded: disarmed 2.0 s after 'Landing detected', got {disarmed[0] - landed[0]:.2f} s"
    )
    assert not sim.ap.armed and sim.ap.landed


def test_after_loss_landing_heartbeat_reverts_to_offboard_disarmed() -> None:
    """Recorded in both runs: once disarmed by landing, HEARTBEAT shows 393216/17 OFFBOARD
    DISARMED (0.4-0.6 s after 'Disarmed by landing')."""
    sim = airborne_in_loiter()
    t_last = _offboard_hover_then_stop(sim)
    sim.run(25.0, until=lambda: not sim.ap.armed)
    assert not sim.ap.armed, "recorded: disarmed by landing 11.8 s after the last setpoint"
    sim.run(REVERT_AFTER_DISARM)
    hb = sim.hb()
    assert (hb.custom_mode, hb.base_mode) == (CUSTOM_OFFBOARD, 17), (
        f"recorded: '393216/17 OFFBOARD DISARMED' after the landing, got "
        f"{hb.custom_mode}/{hb.base_mode} ({sim.t - t_last:.1f} s after the last setpoint)"
    )


# ------------------------------------------------------------------------ ACKs
def test_every_do_set_mode_acked_accepted_whether_or_not_entered() -> None:
    sim = airborne_in_loiter()
    results = {}
    results["offboard_no_setpoint"] = sim.offboard()  # not entered
    sim.run(0.5)
    assert sim.ap.mode == "AUTO.LOITER"
    sim.hold_here()
    results["offboard_one_setpoint"] = sim.offboard()  # entered
    sim.run(0.3)
    assert sim.ap.mode == "OFFBOARD"
    results["loiter"] = sim.set_mode(4, 3)
    sim.run(0.3)
    assert sim.ap.mode == "AUTO.LOITER"
    assert all(r == M.MAV_RESULT_ACCEPTED for r in results.values()), (
        f"recorded: every DO_SET_MODE ACKed ACCEPTED, got {results}"
    )
