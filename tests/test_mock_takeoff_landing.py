"""PX4 offboard takeoff and AUTO.LAND on the fitted PX4 model, against the recorded runs.

Recorded on PX4 v1.16.0 SITL (SIH), runs takeoff_1..3 and land_auto of the project's
reference recordings: a 1 s hold-at-ground setpoint stream, DO_SET_MODE OFFBOARD, ARM, then a
minimum-jerk climb of 5 m over 5 s from the ARM ACK, 5 s of hover, AUTO.LAND.
"""

from __future__ import annotations

from mock_sim import Sim
from pymavlink.dialects.v20 import common as M

#: "Takeoff detected" after the ARM ACK: recorded 1.79 / 1.84 / 1.79 s
TAKEOFF_DETECTED = (1.5, 2.1)
#: first estimate 0.1 m up and climbing 0.2 m/s: recorded 2.52 / 3.27 / 3.20 s
LIFTOFF = (2.3, 3.5)
#: AUTO.LAND from 5 m, from the command: touchdown recorded 9.2-10.75 s; ON_GROUND 11.8-13.9 s;
#: disarmed 14.1-16.5 s
TOUCHDOWN = (8.5, 11.5)
ON_GROUND = (10.5, 14.5)
DISARMED = (12.5, 17.0)


def _climb(t: float) -> float:
    s = min(1.0, max(0.0, t / 5.0))
    return -5.0 * (10 * s**3 - 15 * s**4 + 6 * s**5)


def test_offboard_takeoff_spools_up_ramps_then_climbs_as_recorded() -> None:
    sim = Sim()  # the default: the fitted PX4 model
    sim.run(1.0, sp=lambda: sim.setpoint((0.0, 0.0, 0.0)))
    assert sim.offboard() == M.MAV_RESULT_ACCEPTED
    sim.setpoint((0.0, 0.0, 0.0))
    assert sim.arm() == M.MAV_RESULT_ACCEPTED
    t_arm = sim.t
    liftoff: list[float] = []

    def climb() -> None:
        sim.setpoint((0.0, 0.0, _climb(sim.t - t_arm)))
        p, v = sim.ap.position, sim.ap.velocity
        if not liftoff and p[2] < -0.1 and v[2] < -0.2:
            liftoff.append(sim.t - t_arm)

    sim.run(10.0, sp=climb, rate=50.0)
    detected = [t - t_arm for t in sim.text_times("Takeoff detected")]
    assert len(detected) == 1 and TAKEOFF_DETECTED[0] <= detected[0] <= TAKEOFF_DETECTED[1], (
        f"recorded 1.79-1.84 s after the ARM ACK, got {detected}"
    )
    assert liftoff and LIFTOFF[0] <= liftoff[0] <= LIFTOFF[1], (
        f"recorded lift-off 2.5-3.3 s after the ARM ACK, got {liftoff}"
    )
    assert abs(sim.ap.position[2] + 5.0) < 0.3, "recorded: 5 m reached before the hover ends"


def test_auto_land_from_5m_touchdown_detection_and_disarm_as_recorded() -> None:
    sim = Sim()
    sim.run(1.0, sp=lambda: sim.setpoint((0.0, 0.0, 0.0)))
    sim.offboard()
    sim.setpoint((0.0, 0.0, 0.0))
    sim.arm()
    t_arm = sim.t
    sim.run(10.0, sp=lambda: sim.setpoint((0.0, 0.0, _climb(sim.t - t_arm))), rate=50.0)
    assert sim.cmd(M.MAV_CMD_NAV_LAND) == M.MAV_RESULT_ACCEPTED
    t_cmd = sim.t
    times: dict[str, float] = {}

    def watch() -> bool:
        ap = sim.ap
        if "touchdown" not in times and ap.landed:
            times["touchdown"] = sim.t - t_cmd
        if "on_ground" not in times and ap.landed_state() == M.MAV_LANDED_STATE_ON_GROUND:
            times["on_ground"] = sim.t - t_cmd
        if not ap.armed:
            times["disarmed"] = sim.t - t_cmd
            return True
        return False

    assert sim.run(25.0, until=watch), "recorded: AUTO.LAND disarms by itself"
    for key, (lo, hi) in (
        ("touchdown", TOUCHDOWN),
        ("on_ground", ON_GROUND),
        ("disarmed", DISARMED),
    ):
        assert lo <= times[key] <= hi, f"{key}: recorded window {lo}-{hi} s, got {times}"
    assert "Landing detected" in sim.texts(t_cmd) and "Disarmed by landing" in sim.texts(t_cmd)
