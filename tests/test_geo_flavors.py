"""Local projections per autopilot flavor: PX4's azimuthal equidistant ``MapProjection`` and
ArduPilot's flat-earth ``Location`` arithmetic, each against its source formulas, and the error a
ground station makes when it converts with the other flavor's one."""

from __future__ import annotations

import math
import random
import struct

import pytest

from sitl_mock.geo import (
    AP_LOCATION_SCALING_FACTOR,
    AP_LOCATION_SCALING_FACTOR_INV,
    EARTH_RADIUS,
    ArduPilotProjection,
    MapProjection,
    geodetic_to_ned,
    ned_to_geodetic,
    projection,
)

LAT0, LON0 = 47.397742, 8.545594  # the mock's default origin
E7 = 1e-7
DISTANCES = (10.0, 50.0, 100.0, 200.0, 500.0, 1000.0, 2000.0, 5000.0)
RADIUS_RATIO = 6378100.0 / 6371000.0 - 1.0  # ArduPilot's RADIUS_OF_EARTH over PX4's


def f32(x: float) -> float:
    return struct.unpack("<f", struct.pack("<f", x))[0]


def bearings(d: float, n: int = 24) -> list[tuple[float, float]]:
    """(north, east) points at distance d on n bearings."""
    return [
        (d * math.cos(2 * math.pi * k / n), d * math.sin(2 * math.pi * k / n)) for k in range(n)
    ]


# ---------------------------------------------------------------------------- choice


def test_projection_per_flavor() -> None:
    px4 = projection("px4", LAT0, LON0)
    ap = projection("ardupilot", LAT0, LON0)
    assert type(px4) is MapProjection and type(ap) is ArduPilotProjection
    for p in (px4, ap):
        assert (p.ref_lat, p.ref_lon) == (LAT0, LON0)
        assert p.project(LAT0, LON0) == (0.0, 0.0)
        assert p.reproject(0.0, 0.0) == (LAT0, LON0)
    with pytest.raises(ValueError, match="inav"):
        projection("inav", LAT0, LON0)


def test_px4_module_functions_unchanged() -> None:
    assert EARTH_RADIUS == 6371000.0
    origin = (LAT0, LON0, 488.0)
    lat, lon, alt = ned_to_geodetic(origin, 300.0, -200.0, -10.0)
    assert (lat, lon) == MapProjection(LAT0, LON0).reproject(300.0, -200.0) and alt == 498.0
    n, e, d = geodetic_to_ned(origin, lat, lon, alt)
    assert math.isclose(n, 300.0, abs_tol=1e-6) and math.isclose(e, -200.0, abs_tol=1e-6)
    assert math.isclose(d, -10.0, abs_tol=1e-9)


# ---------------------------------------------------------------------------- PX4


def test_px4_along_a_meridian_and_great_circle_distance() -> None:
    p = MapProjection(LAT0, LON0)
    n, e = p.project(LAT0 + 0.01, LON0)  # due north: the arc of the meridian, R * dlat
    assert math.isclose(n, EARTH_RADIUS * math.radians(0.01), rel_tol=1e-12) and abs(e) < 1e-9
    rng = random.Random(1)
    for _ in range(200):
        lat = LAT0 + rng.uniform(-0.05, 0.05)
        lon = LON0 + rng.uniform(-0.05, 0.05)
        n, e = p.project(lat, lon)
        # azimuthal equidistant: the distance from the reference is the great circle's (haversine)
        p1, p2 = math.radians(LAT0), math.radians(lat)
        h = (
            math.sin((p2 - p1) / 2) ** 2
            + math.cos(p1) * math.cos(p2) * math.sin(math.radians(lon - LON0) / 2) ** 2
        )
        assert math.isclose(math.hypot(n, e), 2 * EARTH_RADIUS * math.asin(math.sqrt(h)),
                            rel_tol=1e-9, abs_tol=1e-6)  # fmt: skip
        lat2, lon2 = p.reproject(n, e)
        assert abs(lat2 - lat) < 1e-12 and abs(lon2 - lon) < 1e-12
        n2, e2 = p.project(lat, 2 * LON0 - lon)  # mirrored about the reference meridian
        assert math.isclose(n2, n, abs_tol=1e-9) and math.isclose(e2, -e, abs_tol=1e-9)


# ---------------------------------------------------------------------------- ArduPilot


def test_ardupilot_constants_are_its_floats() -> None:
    assert AP_LOCATION_SCALING_FACTOR == f32(1e-7 * math.pi / 180 * 6378100)
    assert AP_LOCATION_SCALING_FACTOR == 0.011131884530186653
    assert AP_LOCATION_SCALING_FACTOR_INV == f32(1 / (1e-7 * math.pi / 180 * 6378100))
    assert AP_LOCATION_SCALING_FACTOR_INV == 89.83204650878906
    assert 0 < 1 - AP_LOCATION_SCALING_FACTOR * AP_LOCATION_SCALING_FACTOR_INV < 4e-8
    assert ArduPilotProjection.longitude_scale(0) == 1.0
    assert ArduPilotProjection.longitude_scale(900_000_000) == 0.01  # MAX(scale, 0.01)
    assert ArduPilotProjection.diff_longitude(-1_799_999_999, 1_799_999_999) == 2
    assert ArduPilotProjection.diff_longitude(1_799_999_999, -1_799_999_999) == -2


def test_ardupilot_get_distance_ne_by_hand() -> None:
    p = ArduPilotProjection(LAT0, LON0)
    f = AP_LOCATION_SCALING_FACTOR
    # 0.001 deg = 10000 units north: 10000 * LOCATION_SCALING_FACTOR, whatever the longitude
    assert p.project(LAT0 + 0.001, LON0) == (10000 * f, 0.0)
    assert p.project(LAT0 + 0.001, LON0) == (111.31884530186653, 0.0)
    assert p.project(LAT0 + 0.001, LON0 + 0.3)[0] == 10000 * f
    # east on the reference latitude: scaled by cos(ref)
    n, e = p.project(LAT0, LON0 + 0.001)
    assert n == 0.0 and math.isclose(e, 10000 * f * math.cos(math.radians(LAT0)), rel_tol=1e-15)
    assert math.isclose(e, 75.35228057463735, rel_tol=1e-12)
    # off the reference latitude: at the mean latitude (int32 division), (lat + ref) / 2
    n, e = p.project(LAT0 + 0.001, LON0 + 0.001)
    mid = (473_977_420 + 473_987_420) // 2 * E7
    assert math.isclose(e, 10000 * f * math.cos(math.radians(mid)), rel_tol=1e-15)
    # points are Location's 1e-7 degree integers: rounded to the nearest
    assert p.project(LAT0 + 0.4e-7, LON0) == (0.0, 0.0)
    assert p.project(LAT0 + 0.6e-7, LON0) == (f, 0.0)


def test_ardupilot_offset_by_hand() -> None:
    p = ArduPilotProjection(LAT0, LON0)
    inv = AP_LOCATION_SCALING_FACTOR_INV
    # dlat = int32(100 * 89.832046...) = 8983, truncated toward zero both ways
    assert p.reproject(100.0, 0.0) == ((473_977_420 + 8983) / 1e7, LON0)
    assert p.reproject(-100.0, 0.0) == ((473_977_420 - 8983) / 1e7, LON0)
    # dlng = int64(100 * INV / longitude_scale(lat + dlat / 2)), here on the reference latitude
    dlng = int(100.0 * inv / math.cos(math.radians(LAT0)))
    assert dlng == 13270
    assert p.reproject(0.0, 100.0) == (LAT0, (85_455_940 + dlng) / 1e7)
    assert p.reproject(0.0, -100.0) == (LAT0, (85_455_940 - dlng) / 1e7)
    # north and east: the longitude scale at the reference + half the (truncated) dlat
    lat, lon = p.reproject(1000.0, 1000.0)
    dlat = int(1000.0 * inv)
    dlng = int(1000.0 * inv / math.cos((473_977_420 + dlat // 2) * E7 * math.pi / 180))
    assert (lat, lon) == ((473_977_420 + dlat) / 1e7, (85_455_940 + dlng) / 1e7)


def test_ardupilot_round_trips_and_symmetry() -> None:
    exact = ArduPilotProjection(LAT0, LON0, integer=False)
    ints = ArduPilotProjection(LAT0, LON0)
    f = AP_LOCATION_SCALING_FACTOR
    for d in DISTANCES:
        for n, e in bearings(d):
            # offset() and get_distance_NE() take the same (middle) latitude: inverses, but for
            # the float constants whose product is 1 - 3.1e-8
            n2, e2 = exact.project(*exact.reproject(n, e))
            tol = 3.2e-8 * d + 1e-12
            assert abs(n2 - n) < tol and abs(e2 - e) < tol, (n, e, n2, e2)
            # on integers, the truncation of offset() loses at most one unit, toward the origin
            n3, e3 = ints.project(*ints.reproject(n, e))
            assert abs(n3 - n) <= f * 1.0001 and abs(e3 - e) <= f * 1.0001, (n, e, n3, e3)
            assert abs(n3) <= abs(n) + 1e-9 and abs(e3) <= abs(e) + 1e-9
            # and the integer result is within 1e-7 degree of the exact one
            lat, lon = ints.reproject(n, e)
            lat_x, lon_x = exact.reproject(n, e)
            assert abs(lat - lat_x) <= 1.0001e-7 and abs(lon - lon_x) <= 1.0001e-7
            # flat earth: north does not depend on the east offset; east is odd in it
            assert exact.project(lat_x, lon_x)[0] == exact.project(lat_x, LON0)[0]
            n4, e4 = exact.project(lat_x, 2 * LON0 - lon_x)
            assert math.isclose(n4, n2, abs_tol=1e-9) and math.isclose(e4, -e2, abs_tol=1e-9)
            # north is odd in the latitude offset
            assert math.isclose(exact.project(2 * LAT0 - lat_x, LON0)[0], -n2, abs_tol=1e-9)
    # the 1e-7 degree grid: reproject of the result of project gives the same integers back
    # but for a unit of truncation
    rng = random.Random(3)
    for _ in range(200):
        lat = round((LAT0 + rng.uniform(-0.03, 0.03)) * 1e7)
        lon = round((LON0 + rng.uniform(-0.03, 0.03)) * 1e7)
        lat2, lon2 = ints.reproject(*ints.project(lat / 1e7, lon / 1e7))
        assert abs(round(lat2 * 1e7) - lat) <= 1 and abs(round(lon2 * 1e7) - lon) <= 1


def test_ardupilot_wraps_the_antimeridian() -> None:
    p = ArduPilotProjection(-16.5, 179.9999)
    lat, lon = p.reproject(0.0, 50.0)
    assert -180.0 <= lon < -179.999
    n, e = p.project(lat, lon)
    assert abs(n) < 1e-9 and abs(e - 50.0) < 0.02


# ---------------------------------------------------------------------------- wrong flavor


def wrong_flavor_error(d: float, integer: bool) -> tuple[float, float]:
    """Worst horizontal error (m) at distance d from the origin: a vehicle reports its lat/lon
    the ArduPilot way and the ground converts with PX4's, and the other way round."""
    px4 = MapProjection(LAT0, LON0)
    ap = ArduPilotProjection(LAT0, LON0, integer=integer)
    ap_read_as_px4 = px4_read_as_ap = 0.0
    for n, e in bearings(d):
        n2, e2 = px4.project(*ap.reproject(n, e))
        ap_read_as_px4 = max(ap_read_as_px4, math.hypot(n2 - n, e2 - e))
        n3, e3 = ap.project(*px4.reproject(n, e))
        px4_read_as_ap = max(px4_read_as_ap, math.hypot(n3 - n, e3 - e))
    return ap_read_as_px4, px4_read_as_ap


def test_wrong_projection_error_grows_with_distance() -> None:
    print(f"\nradius ratio - 1 = {RADIUS_RATIO:.4e}")
    print("distance m | AP->PX4 m | PX4->AP m | AP->PX4 on 1e-7 deg ints m | error/distance")
    exact = [wrong_flavor_error(d, integer=False) for d in DISTANCES]
    ints = [wrong_flavor_error(d, integer=True) for d in DISTANCES]
    for d, (a, b), (c, _) in zip(DISTANCES, exact, ints, strict=True):
        print(f"{d:10.0f} | {a:9.4f} | {b:9.4f} | {c:9.4f} | {a / d:.4e}")
    for (a, b), d in zip(exact, DISTANCES, strict=True):
        # mostly the two Earth radii: 1.1e-3 of the distance, a little more far out
        assert RADIUS_RATIO * 0.99 < a / d < RADIUS_RATIO * 1.1, (d, a)
        assert math.isclose(a, b, rel_tol=0.02), (d, a, b)
    worst = [a for a, _ in exact]
    assert all(x < y for x, y in zip(worst, worst[1:], strict=False)), worst
    at500 = worst[DISTANCES.index(500.0)]
    assert 0.5 < at500 < 0.6
    # on integers the 1e-7 degree grid adds up to ~1.5 cm, and the growth still shows
    for (a, _), (c, _) in zip(exact, ints, strict=True):
        assert abs(c - a) < 0.02
    assert 0.5 < ints[DISTANCES.index(500.0)][0] < 0.6
    coarse = [ints[DISTANCES.index(d)][0] for d in (50.0, 200.0, 1000.0, 5000.0)]
    assert all(x < y for x, y in zip(coarse, coarse[1:], strict=False)), coarse
