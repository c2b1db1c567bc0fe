"""gcs_bezier.service.vehicle_limits: the mission's limits against each vehicle's parameters
(pure check and clamping on hand values, the reader on a fake link and on sitl_mock)."""

from __future__ import annotations

import asyncio
import itertools
import math
import time
from typing import Any

import numpy as np
import pytest

from gcs_bezier.link import DroneLink, Flavor, LinkError, LinkTimeout
from gcs_bezier.mission import Limits
from gcs_bezier.service.vehicle_limits import (
    GRAVITY,
    VehicleLimits,
    check_limits,
    clamped,
    read_vehicle_limits,
    vehicle_limits_from_values,
)
from sitl_mock import MockFleet, free_port_block

FAST = dict(estimate_delay=0.2, spool_up=0.2, model="ideal")

#: the recorded defaults (sitl_mock/data: PX4 v1.16.0 SITL, ArduCopter 4.7-dev SITL)
PX4_DEFAULTS = {
    "MPC_XY_VEL_MAX": 12.0,
    "MPC_Z_VEL_MAX_UP": 3.0,
    "MPC_Z_VEL_MAX_DN": 1.5,
    "MPC_ACC_HOR_MAX": 5.0,
    "MPC_ACC_UP_MAX": 4.0,
    "MPC_ACC_DOWN_MAX": 3.0,
    "MPC_TILTMAX_AIR": 45.0,
    "MPC_ACC_HOR": 3.0,
}
AP_DEFAULTS = {
    "WPNAV_SPEED": 1000.0,
    "WPNAV_SPEED_UP": 250.0,
    "WPNAV_SPEED_DN": 150.0,
    "WPNAV_ACCEL": 250.0,
    "WPNAV_ACCEL_Z": 100.0,
    "ANGLE_MAX": 3000.0,
    "PSC_JERK_XY": 5.0,
    "PSC_JERK_Z": 5.0,
}


def run(coro: Any, timeout: float = 20.0) -> Any:
    """Run a coroutine with a hard wall-clock bound."""
    return asyncio.run(asyncio.wait_for(coro, timeout))


def lim(v: Any, a: Any) -> Limits:
    return Limits(v_max=v, a_max=a, safety_distance=1.0)


def px4(**over: float) -> VehicleLimits:
    return vehicle_limits_from_values("px4", {**PX4_DEFAULTS, **over})


def ap(**over: float) -> VehicleLimits:
    return vehicle_limits_from_values("ardupilot", {**AP_DEFAULTS, **over})


# ---------------------------------------------------------------------- pure check
def test_mission_within_the_limits_gives_no_violation() -> None:
    ok = lim((3.0, 3.0, 1.5), (3.0, 3.0, 3.0))  # |v_xy| 4.24 < 12, |a_xy| 4.24 < 5
    assert check_limits("d1", ok, px4()) == []
    assert check_limits("d1", lim((1.0, 1.0, 1.0), (1.0, 1.0, 1.0)), ap()) == []


def test_over_a_px4_limit_names_the_parameter_and_both_values() -> None:
    out = check_limits("d2", lim((5.0, 5.0, 1.0), (1.0, 1.0, 1.0)), px4(MPC_XY_VEL_MAX=5.0))
    assert out == ["d2: limits.v_max horizontal 7.07 m/s > MPC_XY_VEL_MAX 5 m/s"]
    out = check_limits("d1", lim((1.0, 1.0, 2.0), (1.0, 1.0, 3.5)), px4())
    assert out == [
        "d1: limits.v_max vertical 2 m/s > MPC_Z_VEL_MAX_DN 1.5 m/s",
        "d1: limits.a_max vertical 3.5 m/s^2 > MPC_ACC_DOWN_MAX 3 m/s^2",
    ]
    out = check_limits("d1", lim((1.0, 1.0, 3.5), (1.0, 1.0, 4.5)), px4())
    assert "d1: limits.v_max vertical 3.5 m/s > MPC_Z_VEL_MAX_UP 3 m/s" in out
    assert "d1: limits.a_max vertical 4.5 m/s^2 > MPC_ACC_UP_MAX 4 m/s^2" in out
    out = check_limits("d3", lim((1.0, 1.0, 1.0), (4.0, 4.0, 1.0)), px4())
    assert out == ["d3: limits.a_max horizontal 5.66 m/s^2 > MPC_ACC_HOR_MAX 5 m/s^2"]


def test_the_auto_mode_acceleration_is_reported_not_enforced() -> None:
    """MPC_ACC_HOR (3 m/s^2) is not applied in OFFBOARD: 4.24 m/s^2 passes."""
    vl = px4()
    assert vl["acc_xy_auto"].value == 3.0 and not vl["acc_xy_auto"].enforced
    assert check_limits("d1", lim(1.0, (3.0, 3.0, 1.0)), vl) == []


def test_ardupilot_cm_units_are_converted() -> None:
    vl = ap(WPNAV_SPEED=500.0, WPNAV_SPEED_DN=-150.0)  # a negative descent speed is a speed
    assert vl["vel_xy"].value == pytest.approx(5.0)
    assert vl["vel_down"].value == pytest.approx(1.5)
    assert vl["acc_xy"].value == pytest.approx(2.5) and vl["acc_up"].value == pytest.approx(1.0)
    assert vl["tilt"].value == pytest.approx(30.0)
    out = check_limits("d1", lim((4.0, 4.0, 2.0), (1.0, 1.0, 1.5)), vl)
    assert out == [
        "d1: limits.v_max horizontal 5.66 m/s > WPNAV_SPEED 5 m/s (500 cm/s)",
        "d1: limits.v_max vertical 2 m/s > WPNAV_SPEED_DN 1.5 m/s (-150 cm/s)",
        "d1: limits.a_max vertical 1.5 m/s^2 > WPNAV_ACCEL_Z 1 m/s^2 (100 cm/s^2)",  # once
    ]
    assert check_limits("d1", lim((2.5, 2.5, 1.5), (1.7, 1.7, 1.0)), ap()) == []  # 2.4 < 2.5


def test_horizontal_bound_is_the_norm_of_x_and_y() -> None:
    """Each axis under the limit is not enough: both can be at their bound at once."""
    vl = px4(MPC_XY_VEL_MAX=5.0)
    assert check_limits("d1", lim((4.0, 4.0, 1.0), 1.0), vl) == [
        "d1: limits.v_max horizontal 5.66 m/s > MPC_XY_VEL_MAX 5 m/s"
    ]
    assert check_limits("d1", lim((3.0, 4.0, 1.0), 1.0), vl) == []  # exactly 5
    assert check_limits("d1", lim((0.5, 5.0, 1.0), 1.0), vl) != []  # 5.02
    # a 2-D mission: horizontal only
    assert check_limits("d1", lim((3.0, 3.0), (3.0, 3.0)), px4(MPC_Z_VEL_MAX_DN=0.1)) == []
    # a scalar bound applies to the three axes
    assert check_limits("d1", lim(2.0, 1.0), px4()) == [
        "d1: limits.v_max vertical 2 m/s > MPC_Z_VEL_MAX_DN 1.5 m/s"
    ]


def test_float32_parameters_do_not_fail_an_equal_bound() -> None:
    """0.7 stored as float32 is 0.699999988; a bound of 0.7 fits."""
    f32 = float(np.float32(0.7))
    assert f32 < 0.7
    assert check_limits("d1", lim((0.1, 0.1, 0.7), 0.5), px4(MPC_Z_VEL_MAX_DN=f32)) == []


def test_tilt_bounds_the_horizontal_acceleration() -> None:
    g_tan20 = GRAVITY * math.tan(math.radians(20.0))  # 3.57
    vl = px4(MPC_TILTMAX_AIR=20.0, MPC_ACC_HOR_MAX=10.0)
    assert vl.tilt_acc == pytest.approx(g_tan20)
    out = check_limits("d4", lim(1.0, (3.0, 3.0, 1.0)), vl)
    assert out == [
        "d4: limits.a_max horizontal 4.24 m/s^2 > g tan(MPC_TILTMAX_AIR 20 deg) 3.57 m/s^2"
    ]
    assert check_limits("d4", lim(1.0, (2.5, 2.5, 1.0)), vl) == []  # 3.54
    # ArduCopter: ANGLE_MAX 3000 cdeg, g tan(30 deg) = 5.66 m/s^2
    vl = ap(WPNAV_ACCEL=1000.0, ANGLE_MAX=2000.0)
    out = check_limits("d1", lim(1.0, (3.0, 3.0, 1.0)), vl)
    assert out == [
        "d1: limits.a_max horizontal 4.24 m/s^2 > g tan(ANGLE_MAX 20 deg (2000 cdeg)) 3.57 m/s^2"
    ]


def test_jerk_is_checked_only_when_given_and_only_on_ardupilot() -> None:
    ok = lim(1.0, 1.0)
    assert check_limits("d1", ok, ap()) == []
    assert check_limits("d1", ok, ap(), jerk=(4.0, 4.0, 6.0)) == [
        "d1: plan jerk horizontal 5.66 m/s^3 > PSC_JERK_XY 5 m/s^3",
        "d1: plan jerk vertical 6 m/s^3 > PSC_JERK_Z 5 m/s^3",
    ]
    assert check_limits("d1", ok, px4(), jerk=(40.0, 40.0, 40.0)) == []  # no such limit


def test_an_unreadable_parameter_is_reported_never_ok() -> None:
    values = dict(PX4_DEFAULTS)
    del values["MPC_XY_VEL_MAX"]
    vl = vehicle_limits_from_values("px4", values, {"MPC_XY_VEL_MAX": "no answer"})
    assert not vl["vel_xy"].ok and vl["vel_xy"].value is None
    out = check_limits("d1", lim(0.1, 0.1), vl)
    assert out == [
        "d1: MPC_XY_VEL_MAX could not be read (no answer): limits.v_max horizontal not checked"
    ]
    # read, but not a usable limit
    out = check_limits("d1", lim(0.1, 0.1), px4(MPC_ACC_UP_MAX=0.0))
    assert out == [
        "d1: MPC_ACC_UP_MAX could not be read (read as 0, not a usable limit): "
        "limits.a_max vertical not checked"
    ]
    # every unreadable parameter is listed, reported-only ones (PSC_JERK_*) too
    problems = vehicle_limits_from_values("ardupilot", {}).problems
    assert len(problems) == 8 and "PSC_JERK_Z could not be read: not read" in problems
    # unknown flavor: nothing checked, and said so
    out = check_limits("d1", lim(0.1, 0.1), vehicle_limits_from_values(Flavor.GENERIC, {}))
    assert out == ["d1: autopilot flavor generic: vehicle limits not checked"]


# ---------------------------------------------------------------------- clamped
def test_clamped_leaves_fitting_limits_alone() -> None:
    ok = lim((3.0, 3.0, 1.5), (1.5, 1.5, 1.0))  # |a_xy| 2.12 < WPNAV_ACCEL 2.5
    new, notes = clamped(ok, {"d1": px4(), "d2": ap()})
    assert notes == [] and new == ok


def test_clamped_against_its_definition() -> None:
    """For any bounds and fleet: the result fits every drone (check_limits is empty), no
    bound is raised, x:y keeps its ratio, and each lowered quantity is tight against the
    fleet's smallest limit (so nothing was lowered more than needed)."""
    rng = np.random.default_rng(7)
    for _ in range(200):
        v = tuple(float(x) for x in rng.uniform(0.2, 15.0, 3))
        a = tuple(float(x) for x in rng.uniform(0.2, 12.0, 3))
        fleet = {
            "p": px4(
                MPC_XY_VEL_MAX=float(rng.uniform(1, 12)),
                MPC_Z_VEL_MAX_DN=float(rng.uniform(0.5, 3)),
                MPC_TILTMAX_AIR=float(rng.uniform(10, 60)),
                MPC_ACC_HOR_MAX=float(rng.uniform(1, 10)),
            ),
            "a": ap(WPNAV_ACCEL=float(rng.uniform(100, 800))),
        }
        mission = lim(v, a)
        new, notes = clamped(mission, fleet)
        for d, vl in fleet.items():
            assert check_limits(d, new, vl) == [], (mission, new)
        for old, now in ((v, new.v_max), (a, new.a_max)):
            assert all(n <= o + 1e-12 for o, n in zip(old, now, strict=True))
            assert now[0] / now[1] == pytest.approx(old[0] / old[1])
        vh = min(vl["vel_xy"].value or 0 for vl in fleet.values())
        vz = min(min(vl["vel_up"].value or 0, vl["vel_down"].value or 0) for vl in fleet.values())
        ah = min(min(vl["acc_xy"].value or 0, vl.tilt_acc or 0) for vl in fleet.values())
        az = min(min(vl["acc_up"].value or 0, vl["acc_down"].value or 0) for vl in fleet.values())
        for old, now, h, z in ((v, new.v_max, vh, vz), (a, new.a_max, ah, az)):
            if math.hypot(now[0], now[1]) < math.hypot(old[0], old[1]):
                assert math.hypot(now[0], now[1]) == pytest.approx(h)
            if now[2] < old[2]:
                assert now[2] == pytest.approx(z)
        changed = new.v_max != mission.v_max or new.a_max != mission.a_max
        assert bool(notes) == changed


def test_clamped_notes_say_what_was_lowered_and_why() -> None:
    new, notes = clamped(lim((5.0, 5.0, 2.0), (4.0, 4.0, 3.0)), {"d1": px4(), "d2": ap()})
    assert new.v_max == pytest.approx((5.0, 5.0, 1.5))
    assert new.a_max == pytest.approx((2.5 / math.sqrt(2),) * 2 + (1.0,))
    assert notes == [
        "limits.v_max z 2 -> 1.5 m/s (MPC_Z_VEL_MAX_DN 1.5 m/s of d1)",
        "limits.a_max x 4 -> 1.77, y 4 -> 1.77 m/s^2 "
        "(horizontal 5.66 > WPNAV_ACCEL 2.5 m/s^2 (250 cm/s^2) of d2)",
        "limits.a_max z 3 -> 1 m/s^2 (WPNAV_ACCEL_Z 1 m/s^2 (100 cm/s^2) of d2)",
    ]


def test_clamped_refuses_without_every_limit() -> None:
    values = dict(PX4_DEFAULTS)
    del values["MPC_TILTMAX_AIR"]
    vl = vehicle_limits_from_values("px4", values, {"MPC_TILTMAX_AIR": "no answer"})
    with pytest.raises(ValueError, match="d2: MPC_TILTMAX_AIR could not be read: no answer"):
        clamped(lim(1.0, 1.0), {"d1": px4(), "d2": vl})


# ---------------------------------------------------------------------- the reader
class FakeLink:
    """A parameter reader: answers from ``values``, times out (LinkTimeout) for names it does
    not have, never answers the names in ``hang``, fails with LinkError for ``broken``."""

    def __init__(
        self,
        flavor: Flavor,
        values: dict[str, float],
        hang: frozenset[str] = frozenset(),
        broken: frozenset[str] = frozenset(),
    ) -> None:
        self.flavor, self.values, self.hang, self.broken = flavor, values, hang, broken
        self.asked: list[str] = []
        self.in_flight = self.max_in_flight = 0

    async def read_param(self, name: str, timeout: float = 1.0, retries: int = 2) -> float:
        self.asked.append(name)
        self.in_flight += 1
        self.max_in_flight = max(self.max_in_flight, self.in_flight)
        try:
            await asyncio.sleep(0.01)
            if name in self.hang:
                await asyncio.sleep(3600)
            if name in self.broken:
                raise LinkError("connection closed")
            if name not in self.values:
                await asyncio.sleep(timeout * (retries + 1))
                raise LinkTimeout(f"no PARAM_VALUE {name} within {timeout:g} s")
            return self.values[name]
        finally:
            self.in_flight -= 1


def test_reader_reads_concurrently_and_reports_every_failure_bounded_in_time() -> None:
    values = dict(PX4_DEFAULTS)
    del values["MPC_ACC_HOR_MAX"]
    link = FakeLink(
        Flavor.PX4,
        values,
        hang=frozenset({"MPC_TILTMAX_AIR"}),
        broken=frozenset({"MPC_ACC_UP_MAX"}),
    )

    async def main() -> tuple[VehicleLimits, float]:
        t0 = time.monotonic()
        vl = await read_vehicle_limits(link, timeout=0.05, retries=1, deadline=0.4)
        return vl, time.monotonic() - t0

    vl, took = run(main())
    assert took < 1.0
    assert sorted(link.asked) == sorted(PX4_DEFAULTS) and link.max_in_flight == len(link.asked)
    assert vl.flavor is Flavor.PX4 and vl["vel_xy"].value == 12.0
    assert vl["acc_xy"].error == "no answer to 2 request(s) of 0.05 s (unknown name or lost link)"
    assert vl["tilt"].error == "no answer within the 0.4 s deadline"
    assert vl["acc_up"].error == "connection closed"
    out = check_limits("d1", lim(1.0, 1.0), vl)
    assert [line.split(" (")[0] for line in out] == [
        "d1: MPC_ACC_HOR_MAX could not be read",
        "d1: MPC_TILTMAX_AIR could not be read",
        "d1: MPC_ACC_UP_MAX could not be read",
    ]


def test_reader_asks_ardupilot_names_once() -> None:
    link = FakeLink(Flavor.ARDUPILOT, dict(AP_DEFAULTS))
    vl = run(read_vehicle_limits(link))
    assert sorted(link.asked) == sorted(AP_DEFAULTS)  # WPNAV_ACCEL_Z once for up and down
    assert vl["acc_up"].value == vl["acc_down"].value == pytest.approx(1.0)
    assert check_limits("d1", lim(1.0, 1.0), vl) == []


# ---------------------------------------------------------------------- against sitl_mock
def si(values: dict[str, float], flavor: str) -> dict[str, float]:
    """The recorded defaults as the check sees them (SI; ArduPilot cm and cdeg / 100)."""
    vl = vehicle_limits_from_values(flavor, values)
    return {k: v.value for k, v in vl.limits.items() if v.value is not None}


@pytest.mark.parametrize("flavor", ["px4", "ardupilot"])
def test_read_the_mock_vehicles_limits_then_a_changed_parameter_is_named(flavor: str) -> None:
    """The recorded defaults come back over MAVLink (PX4 UDP, ArduPilot TCP); after a
    parameter change on the vehicle the check names it with both values."""
    is_px4 = flavor == "px4"
    param, new = ("MPC_XY_VEL_MAX", 2.0) if is_px4 else ("WPNAV_SPEED", 200.0)
    defaults = PX4_DEFAULTS if is_px4 else AP_DEFAULTS
    mission = lim((1.5, 1.5, 1.0), (0.7, 0.7, 0.5))  # |v_xy| 2.12, |a_xy| 0.99

    async def main() -> None:
        port = free_port_block(1, 10)
        kw: dict[str, Any] = {} if is_px4 else {"flavor": "ardupilot", "transport": "tcp"}
        async with MockFleet(1, base_port=port, speed_factor=10, **kw, **FAST) as fleet:
            url = f"udpin://127.0.0.1:{port}" if is_px4 else f"tcp://127.0.0.1:{port}"
            async with DroneLink(url) as link:
                await link.wait_heartbeat(3)
                assert link.flavor is Flavor(flavor)
                vl = await read_vehicle_limits(link, timeout=0.5, retries=2)
                assert vl.problems == []
                got = {k: v.value for k, v in vl.limits.items()}
                assert got == pytest.approx(si(defaults, flavor))
                assert check_limits("d1", mission, vl) == []

                fleet.vehicles[0].params[param] = new
                vl = await read_vehicle_limits(link, timeout=0.5, retries=2)
                want = (
                    "d1: limits.v_max horizontal 2.12 m/s > MPC_XY_VEL_MAX 2 m/s"
                    if is_px4
                    else "d1: limits.v_max horizontal 2.12 m/s > WPNAV_SPEED 2 m/s (200 cm/s)"
                )
                assert check_limits("d1", mission, vl) == [want]

    run(main(), timeout=30.0)


def test_the_mock_does_not_answer_names_it_lacks_and_the_check_says_so() -> None:
    """ArduCopter names asked of a PX4 vehicle: no PARAM_VALUE, each one "could not be read",
    within the deadline."""

    async def main() -> None:
        port = free_port_block(1)
        async with MockFleet(1, base_port=port, speed_factor=10, **FAST):
            async with DroneLink(f"udpin://127.0.0.1:{port}") as link:
                await link.wait_heartbeat(3)
                t0 = time.monotonic()
                vl = await read_vehicle_limits(link, "ardupilot", timeout=0.1, retries=1)
                assert time.monotonic() - t0 < 1.5
                out = check_limits("d1", lim(1.0, 1.0), vl)
                names = ["WPNAV_SPEED", "WPNAV_ACCEL", "ANGLE_MAX", "WPNAV_SPEED_UP"]
                names += ["WPNAV_SPEED_DN", "WPNAV_ACCEL_Z"]
                assert len(out) == len(names)
                for line, name in itertools.zip_longest(out, names):
                    assert line.startswith(f"d1: {name} could not be read (no answer"), line

    run(main(), timeout=20.0)
