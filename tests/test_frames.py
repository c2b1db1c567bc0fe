"""Frames: PX4's azimuthal-equidistant projection, fleet frame and each drone's local NED."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st

from gcs_bezier.frames import (
    EARTH_RADIUS,
    DroneMap,
    FleetFrame,
    FrameError,
    Geodetic,
    geodetic_to_ned,
    ned_to_geodetic,
    project,
    reproject,
)
from sitl_mock.autopilot import Autopilot, VehicleConfig
from sitl_mock.geo import MapProjection

SETTINGS = settings(max_examples=80, deadline=None)
ZURICH = (47.397742, 8.545594, 488.0)  # the mock's default fleet origin
M_PER_DEG = EARTH_RADIUS * math.pi / 180.0  # 111194.93 m per degree of great circle

lats = st.floats(-80.0, 80.0, allow_nan=False)
lons = st.floats(-179.0, 179.0, allow_nan=False)
alts = st.floats(-400.0, 5000.0, allow_nan=False)
offsets = st.floats(-5000.0, 5000.0, allow_nan=False)
origins = st.tuples(lats, lons, alts)
ned_points = st.tuples(offsets, offsets, st.floats(-500.0, 500.0, allow_nan=False))


def _haversine(lat1: float, lon1: float, lat2: float, lon2: float) -> float:
    p1, p2 = math.radians(lat1), math.radians(lat2)
    dp, dl = p2 - p1, math.radians(lon2 - lon1)
    a = math.sin(dp / 2) ** 2 + math.cos(p1) * math.cos(p2) * math.sin(dl / 2) ** 2
    return 2.0 * EARTH_RADIUS * math.asin(math.sqrt(a))


# -- projection ----------------------------------------------------------------------------


def test_known_distances() -> None:
    lat0, lon0, _ = ZURICH
    north, east = project(lat0, lon0, lat0 + 1e-3, lon0)
    assert north == pytest.approx(111.19, abs=0.01) and abs(east) < 1e-9
    north, east = project(lat0, lon0, lat0, lon0 + 1e-3)
    assert east == pytest.approx(M_PER_DEG * 1e-3 * math.cos(math.radians(lat0)), abs=1e-4)
    assert abs(north) < 1e-3  # the parallel curves away from the straight east line: ~0.6 mm
    north, east = project(0.0, 0.0, 0.0, 1e-3)  # at the equator a degree is a degree
    assert east == pytest.approx(111.19, abs=0.01) and abs(north) < 1e-9
    north, east = project(lat0, lon0, lat0, lon0)
    assert north == 0.0 and east == 0.0


@SETTINGS
@given(origins, ned_points)
def test_ned_geodetic_round_trip(origin: tuple[float, float, float], p: tuple) -> None:
    lat, lon, alt = ned_to_geodetic(origin, p)
    back = geodetic_to_ned(origin, lat, lon, alt)
    np.testing.assert_allclose(back, p, atol=1e-6)


@SETTINGS
@given(origins, st.floats(-0.04, 0.04), st.floats(-0.04, 0.04), alts)
def test_geodetic_ned_round_trip(
    origin: tuple[float, float, float], dlat: float, dlon: float, alt: float
) -> None:
    lat, lon = origin[0] + dlat, origin[1] + dlon
    p = geodetic_to_ned(origin, lat, lon, alt)
    lat2, lon2, alt2 = ned_to_geodetic(origin, p)
    assert float(lat2) == pytest.approx(lat, abs=1e-10)
    assert float(lon2) == pytest.approx(lon, abs=1e-10)
    assert float(alt2) == pytest.approx(alt, abs=1e-9)


@SETTINGS
@given(origins, st.floats(-0.04, 0.04), st.floats(-0.04, 0.04))
def test_projection_is_equidistant_from_the_reference(
    origin: tuple[float, float, float], dlat: float, dlon: float
) -> None:
    lat, lon = origin[0] + dlat, origin[1] + dlon
    north, east = project(origin[0], origin[1], lat, lon)
    assert math.hypot(north, east) == pytest.approx(
        _haversine(origin[0], origin[1], lat, lon), rel=1e-9, abs=1e-6
    )


def test_vectorized_shapes_and_broadcasting() -> None:
    pts = np.random.default_rng(1).uniform(-800.0, 800.0, (4, 5, 3))
    lat, lon, alt = ned_to_geodetic(ZURICH, pts)
    assert lat.shape == lon.shape == alt.shape == (4, 5)
    back = geodetic_to_ned(ZURICH, lat, lon, alt)
    assert back.shape == (4, 5, 3)
    np.testing.assert_allclose(back, pts, atol=1e-6)
    # one altitude for many points broadcasts
    assert geodetic_to_ned(ZURICH, lat[0], lon[0], 500.0).shape == (5, 3)
    with pytest.raises(ValueError, match="shape"):
        ned_to_geodetic(ZURICH, [1.0, 2.0])


# -- consistency with the mock's own geo (scalar, written separately) ------------------------


@SETTINGS
@given(lats, lons, st.floats(-0.05, 0.05), st.floats(-0.05, 0.05))
@example(0.0, 0.0, 1.1726804475567123e-11, 0.0)  # 1.3 um north: inside the mock's cutoff
def test_same_as_sitl_mock_projection(lat0: float, lon0: float, dlat: float, dlon: float) -> None:
    mock = MapProjection(lat0, lon0)
    n_mock, e_mock = mock.project(lat0 + dlat, lon0 + dlon)
    north, east = project(lat0, lon0, lat0 + dlat, lon0 + dlon)
    assert float(north) == pytest.approx(n_mock, abs=1e-6)
    assert float(east) == pytest.approx(e_mock, abs=1e-6)
    lat_mock, lon_mock = mock.reproject(n_mock, e_mock)
    lat, lon = reproject(lat0, lon0, n_mock, e_mock)
    # the mock returns the reference itself within c < 1e-12 rad (6 um, 5.7e-11 deg) of it;
    # this module has no cutoff (k = c / sin c): they may differ by that much there
    assert float(lat) == pytest.approx(lat_mock, abs=1e-10)
    assert float(lon) == pytest.approx(lon_mock, abs=1e-10)


def test_mock_vehicles_spawned_apart_are_placed_right() -> None:
    """A mock vehicle's GPS_GLOBAL_ORIGIN is its spawn point; its LOCAL_NED is about it."""
    frame = FleetFrame(*ZURICH)
    spawns = [(0.0, 0.0), (40.0, -25.0), (-300.0, 150.0), (800.0, 600.0)]
    for i, spawn in enumerate(spawns):
        ap = Autopilot(VehicleConfig(index=i, spawn_ned=spawn, origin=ZURICH))
        origin = ap.local_origin
        np.testing.assert_allclose(frame.offset_of(origin), [spawn[0], spawn[1], 0.0], atol=1e-6)
        # the vehicle at its local (12, -7, -10) is, in truth, at local + spawn in the fleet
        # frame; the mock composes by translation, we exactly: they agree to the convergence
        # term, gamma * |local| < 1e-4 rad * 18 m = 2 mm here
        ap.physics.pos[:] = (12.0, -7.0, -10.0)
        truth = np.array(ap.truth()[:3])
        fleet = frame.to_fleet(ap.position, origin)
        np.testing.assert_allclose(fleet, truth, atol=3e-3)
        np.testing.assert_allclose(frame.to_drone_local(truth, origin), ap.position, atol=3e-3)
        # and the mock's own geodetic position maps to the same fleet point
        np.testing.assert_allclose(frame.to_ned(*ap.geodetic()), truth, atol=1e-6)


# -- fleet frame and drones ----------------------------------------------------------------

# made-up drones: booted at different places, one on a hill, one in a pit
DRONES = {
    "a": Geodetic(47.397742, 8.545594, 488.0),  # at the fleet origin
    "b": Geodetic(47.397742 + 3e-4, 8.545594, 488.0),  # 33.4 m north
    "c": Geodetic(47.397742, 8.545594 - 5e-4, 500.0),  # 37.6 m west, 12 m higher
    "d": Geodetic(47.397742 - 2e-3, 8.545594 + 4e-3, 480.5),  # ~370 m SE, 7.5 m lower
}


def test_offsets_of_several_drones() -> None:
    frame = FleetFrame(*ZURICH)
    cos0 = math.cos(math.radians(ZURICH[0]))
    np.testing.assert_allclose(frame.offset_of(DRONES["a"]), [0.0, 0.0, 0.0], atol=1e-9)
    np.testing.assert_allclose(frame.offset_of(DRONES["b"]), [3e-4 * M_PER_DEG, 0, 0], atol=1e-6)
    off_c = frame.offset_of(DRONES["c"])
    assert off_c[1] == pytest.approx(-5e-4 * M_PER_DEG * cos0, abs=1e-3)
    assert off_c[2] == pytest.approx(-12.0)  # 12 m higher: negative down
    off_d = frame.offset_of(DRONES["d"])
    assert off_d[0] == pytest.approx(-2e-3 * M_PER_DEG, abs=0.01)
    cos_d = math.cos(math.radians(DRONES["d"].lat))  # east along the drone's parallel
    assert off_d[1] == pytest.approx(4e-3 * M_PER_DEG * cos_d, abs=0.01)
    assert off_d[2] == pytest.approx(7.5)
    assert np.hypot(off_d[0], off_d[1]) == pytest.approx(
        _haversine(ZURICH[0], ZURICH[1], DRONES["d"].lat, DRONES["d"].lon), abs=1e-6
    )


def test_one_fleet_setpoint_in_each_drones_frame() -> None:
    frame = FleetFrame(*ZURICH)
    target = np.array([10.0, 20.0, -5.0])  # 5 m above the fleet origin's altitude
    for drone, origin in DRONES.items():
        local = frame.to_drone_local(target, origin)
        off = frame.offset_of(origin)
        # each drone's local target is the fleet target minus its origin's offset, up to the
        # convergence rotation (< 2e-4 rad at these distances times < 400 m)
        np.testing.assert_allclose(local, target - off, atol=0.08, err_msg=drone)
        assert local[2] == pytest.approx(target[2] - off[2], abs=1e-9)  # altitude is exact
        # and every drone flies to the same geodetic point
        np.testing.assert_allclose(ned_to_geodetic(origin, local), frame.to_geodetic(target))
    # the drone at the fleet origin needs no conversion
    np.testing.assert_allclose(frame.to_drone_local(target, DRONES["a"]), target, atol=1e-9)
    # a drone's own origin is its local zero
    for origin in DRONES.values():
        np.testing.assert_allclose(
            frame.to_drone_local(frame.offset_of(origin), origin), 0.0, atol=1e-6
        )


@SETTINGS
@given(origins, st.floats(-0.02, 0.02), st.floats(-0.02, 0.02), alts, ned_points)
def test_fleet_drone_round_trip(
    fleet: tuple[float, float, float], dlat: float, dlon: float, alt: float, p: tuple
) -> None:
    frame = FleetFrame(*fleet)
    drone = Geodetic(fleet[0] + dlat, fleet[1] + dlon, alt)
    local = frame.to_drone_local(p, drone)
    np.testing.assert_allclose(frame.to_fleet(local, drone), p, atol=1e-6)
    many = np.array([p, p, [0.0, 0.0, 0.0]])
    np.testing.assert_allclose(
        frame.to_fleet(frame.to_drone_local(many, drone), drone), many, atol=1e-6
    )


def test_vectors_differ_by_the_documented_rotation_only() -> None:
    """1 km east at 47.4 deg: the drone's axes are turned by gamma ~= (e / R) tan(lat)."""
    frame = FleetFrame(*ZURICH)
    lat, lon, _ = frame.to_geodetic([0.0, 1000.0, 0.0])
    drone = (float(lat), float(lon), ZURICH[2])
    h = 1.0
    jac = np.stack(
        [
            (frame.to_fleet(h * e, drone) - frame.to_fleet(-h * e, drone)) / (2 * h)
            for e in np.eye(3)
        ],
        axis=1,
    )
    gamma = 1000.0 / EARTH_RADIUS * math.tan(math.radians(ZURICH[0]))
    assert gamma == pytest.approx(1.7e-4, rel=0.01)
    assert abs(math.atan2(jac[1, 0], jac[0, 0])) == pytest.approx(gamma, rel=1e-3)
    np.testing.assert_allclose(jac, np.eye(3), atol=2e-4)  # a velocity is off by < 0.02 %
    # on positions the rotation is not negligible far from the drone's origin: 0.17 m at 1 km
    far = frame.to_drone_local([0.0, 0.0, 0.0], drone) - (-frame.offset_of(drone))
    assert np.linalg.norm(far) == pytest.approx(1000.0 * gamma, rel=1e-2)


def test_check_origin() -> None:
    frame = FleetFrame(*ZURICH)
    np.testing.assert_allclose(frame.check_origin(DRONES["c"], 100.0), frame.offset_of(DRONES["c"]))
    with pytest.raises(FrameError, match="unknown"):
        frame.check_origin(None, 100.0)
    with pytest.raises(FrameError, match=r"3\d\d\.\d m from the fleet origin.*100 m allowed"):
        frame.check_origin(DRONES["d"], 100.0)
    frame.check_origin(DRONES["d"], 500.0)
    # altitude counts: a wrong altitude datum (ellipsoid vs AMSL, ~50 m here) is refused
    with pytest.raises(FrameError, match=r"\+48\.0 m in altitude"):
        frame.check_origin((ZURICH[0], ZURICH[1], ZURICH[2] + 48.0), 30.0)
    for bad in [(math.nan, 8.5, 400.0), (91.0, 8.5, 400.0), (47.0, 8.5), "origin"]:
        with pytest.raises(FrameError):
            frame.check_origin(bad, 100.0)  # type: ignore[arg-type]
    for method in (frame.offset_of, lambda o: frame.to_drone_local([0, 0, 0], o)):
        with pytest.raises(FrameError, match="unknown"):
            method(None)
    with pytest.raises(ValueError):
        frame.check_origin(DRONES["a"], 0.0)


def test_mavlink_units_and_mission_origin() -> None:
    o = Geodetic.from_mavlink(473977420, 85455940, 488000)
    assert o == pytest.approx(ZURICH)

    class Origin:  # duck-typed like the mission's origin model
        lat, lon, alt = ZURICH

    frame = FleetFrame.from_origin(Origin())
    assert frame.origin == ZURICH
    assert "FleetFrame(47.397742" in repr(frame)
    with pytest.raises(FrameError):
        FleetFrame(100.0, 0.0, 0.0)


@pytest.mark.parametrize("projection", ["px4", "ardupilot"])
def test_linearized_drone_map_matches_the_exact_conversion(projection: str) -> None:
    """A flight's worth of points, 1 km from the fleet origin and wandering 400 m: each way
    within 0.1 mm of the exact conversion (the map re-anchors every 20 m)."""
    frame = FleetFrame(47.397742, 8.545594, 488.0)
    origin = (47.4065, 8.5580, 489.7)  # about 1 km north-east, 1.7 m higher
    m = DroneMap(frame, origin, projection)
    rng = np.random.default_rng(7)
    walk = np.cumsum(rng.normal(0.0, 2.0, (3000, 3)), axis=0)  # 2 m steps, hundreds of metres
    walk[:, 2] = -np.abs(walk[:, 2]) / 10.0
    for p in walk[::7]:
        exact = frame.to_fleet(p, origin, projection)
        assert np.linalg.norm(m.to_fleet(p) - exact) < 1e-4
        back = frame.to_drone_local(exact, origin, projection)
        assert np.linalg.norm(m.to_local(exact) - back) < 1e-4
    assert np.abs(walk).max() > 100.0  # it did wander far enough to re-anchor many times
