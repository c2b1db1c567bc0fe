"""The mock's vehicle clock (``clock_rate``) and per-flavor geodesy, seen from the wire."""

from __future__ import annotations

import math

import pytest
from pymavlink.dialects.v20 import common as M

from sitl_mock.autopilot import Autopilot, VehicleConfig
from sitl_mock.geo import ArduPilotProjection, MapProjection

DT = 0.004
ORIGIN = (47.397742, 8.545594, 488.0)


def _run(ap: Autopilot, seconds: float, t: float = 0.0) -> tuple[float, list]:
    out = []
    for _ in range(int(round(seconds / DT))):
        t += DT
        ap.step(DT, t)
        out += [(t, m) for m in ap.telemetry(t)]
    return t, out


@pytest.mark.parametrize("rate", [1.0, 0.95])
def test_clock_rate_scales_time_boot_ms_and_timesync(rate: float) -> None:
    """A SITL under load runs its boot clock at 0.95-0.98 of wall time (recorded)."""
    ap = Autopilot(VehicleConfig(index=0, model="ideal", clock_rate=rate))
    t, out = _run(ap, 20.0)
    lpn = [(ts, m.time_boot_ms) for ts, m in out if m.get_type() == "LOCAL_POSITION_NED"]
    (t0, b0), (t1, b1) = lpn[0], lpn[-1]
    assert (b1 - b0) / 1000.0 / (t1 - t0) == pytest.approx(rate, abs=2e-4)
    reply = ap.handle(M.MAVLink_timesync_message(0, 123), t)[0]
    assert reply.tc1 / 1e9 == pytest.approx(t * rate, abs=1e-6)


def test_clock_rate_must_be_positive() -> None:
    with pytest.raises(ValueError, match="clock rate"):
        Autopilot(VehicleConfig(index=0, clock_rate=0.0))


def _fix(ap: Autopilot) -> tuple[float, float, tuple[float, float, float]]:
    """(lat, lon) of GLOBAL_POSITION_INT and the local (x, y, z) of LOCAL_POSITION_NED."""
    gpi = ap.telemetry_message(M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, ap.now)
    lpn = ap.telemetry_message(M.MAVLINK_MSG_ID_LOCAL_POSITION_NED, ap.now)
    return gpi.lat / 1e7, gpi.lon / 1e7, (lpn.x, lpn.y, lpn.z)


@pytest.mark.parametrize("flavor", ["px4", "ardupilot"])
def test_each_flavor_converts_its_local_frame_its_own_way(flavor: str) -> None:
    """A vehicle 500 m from the fleet origin, flown 400 m further: its reported lat/lon is
    its local position converted with its autopilot's projection, its truth the same point in
    the fleet frame; the other flavor's projection misplaces it by ~1.1 mm per metre."""
    ap = Autopilot(
        VehicleConfig(index=0, flavor=flavor, model="ideal", spawn_ned=(300.0, 400.0),
                      estimate_delay=0.0, origin=ORIGIN)
    )  # fmt: skip
    ap.physics.reset((250.0, -320.0, -10.0))  # where a long flight took it (local frame)
    lat, lon, local = _fix(ap)
    o_lat, o_lon, _alt = ap.local_origin
    own = MapProjection(o_lat, o_lon) if flavor == "px4" else ArduPilotProjection(o_lat, o_lon)
    other = ArduPilotProjection(o_lat, o_lon) if flavor == "px4" else MapProjection(o_lat, o_lon)
    n, e = own.project(lat, lon)
    assert math.hypot(n - local[0], e - local[1]) < 0.03  # 1e-7 deg integers: ~1 cm
    n2, e2 = other.project(lat, lon)
    wrong = math.hypot(n2 - local[0], e2 - local[1])
    assert 0.3 < wrong < 0.5, f"{wrong:.3f} m at {math.hypot(*local[:2]):.0f} m"
    truth = ap.truth()
    fleet = MapProjection(ORIGIN[0], ORIGIN[1])
    tn, te = fleet.project(lat, lon)
    assert math.hypot(truth[0] - tn, truth[1] - te) < 0.03
