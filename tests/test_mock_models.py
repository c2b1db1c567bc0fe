"""Vehicle models per flavor: limits, live parameters, PX4 takeoff phases, noise, interface."""

from __future__ import annotations

import math

import pytest

from sitl_mock.model import KINDS, TakeoffState, Target, VehicleModel, make_model
from sitl_mock.model.replay import setpoint
from sitl_mock.physics import Quadrotor

DT = 0.004


def _fly(m, target: Target, seconds: float) -> list[tuple[float, ...]]:
    out = []
    for _ in range(int(round(seconds / DT))):
        m.step(DT, target, True)
        out.append(m.state())
    return out


@pytest.mark.parametrize("kind", KINDS)
def test_interface(kind: str) -> None:
    m = make_model(kind, {})
    assert isinstance(m, VehicleModel)
    m.reset((1.0, 2.0, -5.0))
    assert m.state() == (1.0, 2.0, -5.0, 0.0, 0.0, 0.0)
    assert m.estimate() == m.state()  # noise off
    m.step(DT, None, True)
    assert len(m.attitude()) == 3 and len(m.acc_cmd) == 3


def test_physics_reexport_is_the_ideal_model() -> None:
    assert isinstance(make_model("ideal", {}), Quadrotor)
    with pytest.raises(ValueError):
        make_model("betaflight", {})


def test_px4_limits_hold_on_a_far_step() -> None:
    m = make_model("px4", {"MPC_XY_VEL_MAX": 6.0, "MPC_TILTMAX_AIR": 30.0})
    m.reset((0.0, 0.0, -50.0))
    tilt_max = 0.0
    vmax = 0.0
    for s in _fly(m, Target(position=(300.0, -200.0, -80.0)), 60.0):
        vmax = max(vmax, math.hypot(s[3], s[4]))
        roll, pitch, _ = m.attitude()
        tilt_max = max(tilt_max, math.acos(math.cos(roll) * math.cos(pitch)))
        assert -3.0 - 0.3 <= s[5] <= 1.5 + 0.3  # MPC_Z_VEL_MAX_UP / DN (small overshoot)
    # the velocity SETPOINT is limited; the P loop overshoots it a little, as PX4 does
    assert 5.0 < vmax <= 6.0 * 1.1
    assert tilt_max <= math.radians(30.0) + 1e-6


def test_ardupilot_limits_hold_on_a_far_step() -> None:
    m = make_model("ardupilot", {"WPNAV_SPEED": 500, "WPNAV_SPEED_UP": 150})
    m.reset((0.0, 0.0, -50.0))
    vmax = vup = 0.0
    for s in _fly(m, Target(position=(300.0, 0.0, -90.0)), 40.0):
        vmax = max(vmax, math.hypot(s[3], s[4]))
        vup = max(vup, -s[5])
    assert 4.5 < vmax <= 5.0 * 1.05
    assert 1.3 < vup <= 1.5 * 1.05


@pytest.mark.parametrize(
    "kind,params",
    [("px4", {"MPC_XY_P": 0.3}), ("ardupilot", {"WPNAV_ACCEL": 80}), ("ideal", {"MPC_XY_P": 0.3})],
)
def test_params_applied_live_change_behaviour(kind: str, params: dict) -> None:
    def dist_after(p: dict | None) -> float:
        m = make_model(kind, {})
        m.reset((0.0, 0.0, -10.0))
        if p:
            m.apply_params(p)
        _fly(m, Target(position=(10.0, 0.0, -10.0)), 3.0)
        return m.pos[0]

    assert dist_after(params) < 0.8 * dist_after(None)


def _px4_takeoff() -> tuple[list[TakeoffState], float]:
    """Offboard takeoff as recorded: ARM at t=0, min-jerk 5 m climb over 5 s from the ground."""
    m = make_model("px4", {})
    m.reset((0.0, 0.0, 0.0))
    exp = {"p0": [0.0, 0.0, 0.0], "p1": [0.0, 0.0, -5.0], "T": 5.0}
    states = []
    liftoff = math.nan
    t = 0.0
    while t < 8.0:
        p, v, a = setpoint(exp, t)
        m.step(DT, Target(position=p, velocity=v, acceleration=a), True)
        t += DT
        states.append(m.takeoff_state)
        if liftoff != liftoff and m.pos[2] < -0.1 and m.vel[2] < -0.2:
            liftoff = t
    return states, liftoff


def test_px4_takeoff_phases_and_liftoff_delay() -> None:
    states, liftoff = _px4_takeoff()
    first = {s: states.index(s) * DT for s in TakeoffState if s in states}
    assert TakeoffState.DISARMED not in first  # armed from the first step
    assert first[TakeoffState.SPOOLUP] == 0.0
    # spool-up done at COM_SPOOLUP_TIME; the climbing setpoint moves READY_FOR_TAKEOFF on to
    # RAMPUP in the same update (Takeoff.cpp's fall-through switch)
    assert first[TakeoffState.RAMPUP] == pytest.approx(1.0, abs=0.01)
    assert first[TakeoffState.FLIGHT] == pytest.approx(4.0, abs=0.02)  # + MPC_TKO_RAMP_T
    # recorded (takeoff_1..3): the vehicle leaves the ground 2.5-3.3 s after the ARM ack
    assert 2.5 <= liftoff <= 3.3


def test_px4_disarm_and_ground() -> None:
    m = make_model("px4", {})
    m.reset((0.0, 0.0, 0.0))
    for _ in range(100):
        m.step(DT, Target(position=(0.0, 0.0, -5.0)), False)
    assert m.takeoff_state == TakeoffState.DISARMED and m.on_ground
    # armed but still spooling up: does not move
    for _ in range(200):
        m.step(DT, Target(position=(3.0, 0.0, -5.0)), True)
    assert m.takeoff_state == TakeoffState.SPOOLUP and m.state()[:3] == (0.0, 0.0, 0.0)


def test_ardupilot_position_target_ignored_on_the_ground_unless_climbing() -> None:
    m = make_model("ardupilot", {})
    m.reset((0.0, 0.0, 0.0))
    _fly(m, Target(position=(5.0, 0.0, 0.0)), 2.0)
    assert m.on_ground and m.pos[0] == 0.0
    _fly(m, Target(position=(0.0, 0.0, -3.0)), 6.0)
    assert not m.on_ground and m.pos[2] == pytest.approx(-3.0, abs=0.2)


@pytest.mark.parametrize("kind", ["px4", "ardupilot"])
def test_noise_and_wind_are_seeded_and_off_by_default(kind: str) -> None:
    def run(seed: int, noise: object, wind: object) -> list[tuple[float, ...]]:
        m = make_model(kind, {}, seed=seed, noise=noise, wind=wind)
        m.reset((0.0, 0.0, -10.0))
        out = []
        for k in range(1500):
            m.step(DT, Target(position=(0.0, 0.0, -10.0)), True)
            if k % 100 == 0:
                out.append(m.estimate() + m.state())
        return out

    assert run(1, None, None) == run(2, None, None)
    a = run(3, True, {"steady": (3.0, 0.0, 0.0), "gust_sigma": 1.0})
    assert a == run(3, True, {"steady": (3.0, 0.0, 0.0), "gust_sigma": 1.0})
    assert a != run(4, True, {"steady": (3.0, 0.0, 0.0), "gust_sigma": 1.0})
    m = make_model(kind, {}, seed=3, noise=True)
    m.reset((0.0, 0.0, -10.0))
    m.step(DT, None, True)
    assert m.estimate() != m.state()


@pytest.mark.parametrize("kind", ["px4", "ardupilot"])
def test_still_air_flies_as_no_wind_and_wind_pushes_with_k_drag_w(kind: str) -> None:
    """The fitted models already fly still air (drag included): zero wind changes nothing on a
    3 m/s dash, and a steady wind adds exactly ``k_drag w`` to the acceleration."""
    from sitl_mock.model.disturbance import Wind

    def dash(wind: object) -> list[tuple[float, ...]]:
        m = make_model(kind, {}, seed=5, wind=wind)
        m.reset((0.0, 0.0, -10.0))
        out = []
        for k in range(1000):
            x = min(3.0 * k * DT, 12.0)
            m.step(DT, Target(position=(x, 0.0, -10.0), velocity=(3.0, 0.0, 0.0)), True)
            out.append(m.state())
        return out

    assert dash({"steady": (0.0, 0.0, 0.0)}) == dash(None)
    w = Wind(steady=(2.0, -1.0, 0.5), k_drag=0.3)
    assert w.accel((3.0, 4.0, 0.0)) == pytest.approx((0.6, -0.3, 0.15))


def test_px4_noise_makes_the_estimate_wander_at_rest() -> None:
    m = make_model("px4", {}, seed=11, noise=True)
    m.reset((0.0, 0.0, -10.0))
    worst = 0.0
    for s in _fly(m, Target(position=(0.0, 0.0, -10.0)), 30.0):
        del s
        e = m.estimate()
        worst = max(worst, math.hypot(e[0], e[1]))
    assert 0.1 < worst < 1.5  # README: 0.2-0.6 m off a constant setpoint


def test_wind_is_rejected_by_the_integrator() -> None:
    m = make_model("px4", {}, wind=(4.0, 0.0, 0.0))
    m.reset((0.0, 0.0, -10.0))
    _fly(m, Target(position=(0.0, 0.0, -10.0)), 30.0)
    assert math.hypot(m.pos[0], m.pos[1]) < 0.1
