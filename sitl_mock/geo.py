"""Local flat-earth conversion between geodetic coordinates and NED metres.

The projection is the azimuthal equidistant projection about a reference point, the one
PX4 uses for its local frame (``map_projection`` / ``MapProjection`` in PX4's geo library):
distances and bearings from the reference are exact on the sphere, and it is accurate to
millimetres over the few kilometres a fleet covers.  Altitude is handled separately
(``down`` is the negative altitude difference to the reference altitude).

ArduPilot converts differently (:class:`ArduPilotProjection`: flat earth with its own Earth
radius, on 1e-7 degree integers); :func:`projection` picks the one of a flavor.  The module-level
functions and :data:`EARTH_RADIUS` stay PX4's.
"""

from __future__ import annotations

import math
import struct

EARTH_RADIUS = 6371000.0  # metres, CONSTANTS_RADIUS_OF_EARTH in PX4
_EPS = 1e-12


def _f32(x: float) -> float:
    """x rounded to a C ``float``."""
    return struct.unpack("<f", struct.pack("<f", x))[0]


AP_RADIUS_OF_EARTH = 6378100.0  # metres, RADIUS_OF_EARTH in ArduPilot's AP_Math/definitions.h
# Location::LOCATION_SCALING_FACTOR(_INV): 1e-7 degree -> metres at the equator and back, which
# ArduPilot declares ``static constexpr float`` from the double LATLON_TO_M(_INV) macros.
AP_LOCATION_SCALING_FACTOR = _f32(0.011131884502145034)  # 1e-7 * DEG_TO_RAD * RADIUS_OF_EARTH
AP_LOCATION_SCALING_FACTOR_INV = _f32(89.83204953368922)
_E7 = 10_000_000


class MapProjection:
    """Azimuthal equidistant projection about ``(ref_lat, ref_lon)`` in degrees."""

    __slots__ = ("ref_lat", "ref_lon", "_lat0", "_lon0", "_sin_lat0", "_cos_lat0")

    def __init__(self, ref_lat: float, ref_lon: float) -> None:
        self.ref_lat = float(ref_lat)
        self.ref_lon = float(ref_lon)
        self._lat0 = math.radians(self.ref_lat)
        self._lon0 = math.radians(self.ref_lon)
        self._sin_lat0 = math.sin(self._lat0)
        self._cos_lat0 = math.cos(self._lat0)

    def project(self, lat: float, lon: float) -> tuple[float, float]:
        """Geodetic (deg) -> (north, east) metres from the reference."""
        lat_r = math.radians(lat)
        dlon = math.radians(lon) - self._lon0
        sin_lat = math.sin(lat_r)
        cos_lat = math.cos(lat_r)
        cos_dlon = math.cos(dlon)
        arg = self._sin_lat0 * sin_lat + self._cos_lat0 * cos_lat * cos_dlon
        arg = max(-1.0, min(1.0, arg))
        c = math.acos(arg)
        k = 1.0 if abs(c) < _EPS else c / math.sin(c)
        north = k * (self._cos_lat0 * sin_lat - self._sin_lat0 * cos_lat * cos_dlon) * EARTH_RADIUS
        east = k * cos_lat * math.sin(dlon) * EARTH_RADIUS
        return north, east

    def reproject(self, north: float, east: float) -> tuple[float, float]:
        """(north, east) metres from the reference -> geodetic (lat, lon) in degrees."""
        x = north / EARTH_RADIUS
        y = east / EARTH_RADIUS
        c = math.hypot(x, y)
        if c < _EPS:
            return self.ref_lat, self.ref_lon
        sin_c = math.sin(c)
        cos_c = math.cos(c)
        lat = math.asin(cos_c * self._sin_lat0 + x * sin_c * self._cos_lat0 / c)
        lon = self._lon0 + math.atan2(
            y * sin_c, c * self._cos_lat0 * cos_c - x * self._sin_lat0 * sin_c
        )
        lon_deg = (math.degrees(lon) + 180.0) % 360.0 - 180.0
        return math.degrees(lat), lon_deg


class ArduPilotProjection:
    """ArduPilot's flat-earth conversion about ``(ref_lat, ref_lon)`` in degrees.

    From ``libraries/AP_Common/Location.cpp``: :meth:`project` is ``Location::get_distance_NE``
    from the origin and :meth:`reproject` is ``Location::offset`` (``offset_latlng``) of the
    origin.  North is ``dlat * LOCATION_SCALING_FACTOR``; east is ``diff_longitude *
    LOCATION_SCALING_FACTOR * longitude_scale(mid)`` with ``longitude_scale(lat) =
    max(cos(lat), 0.01)``.  Both take the longitude scale at the middle latitude of the two
    points: ``(lat + ref)/2`` in ``get_distance_NE``, ``ref + dlat/2`` in ``offset`` (equal but
    for the integer rounding), so the two are inverses.  The constants are the ``float``
    values ArduPilot uses (RADIUS_OF_EARTH 6378100 m); their product is 1 - 3.1e-8.

    With ``integer`` (default) positions are ``Location``'s int32 1e-7 degrees, as ArduPilot
    holds them (about 1.1 cm of latitude): the reference and the points given to
    :meth:`project` are rounded to the nearest 1e-7 degree (ArduPilot receives them as integers
    over MAVLink), and :meth:`reproject` truncates toward zero like the C integer conversions of
    ``offset_latlng``, so it lands up to 1e-7 degree short, toward the reference, and a
    round trip may lose one unit per axis.  ``integer=False`` keeps the same formulas on real
    numbers (no rounding at all).  The arithmetic is in double, as ``ftype`` in SITL builds
    and the ``_double`` variants; ArduPilot's ``Vector2f`` results would round to ``float``
    (below 0.1 mm at a few km).
    """

    __slots__ = ("ref_lat", "ref_lon", "integer", "_lat0", "_lon0")

    def __init__(self, ref_lat: float, ref_lon: float, *, integer: bool = True) -> None:
        self.integer = integer
        if integer:
            self._lat0: float = round(float(ref_lat) * _E7)
            self._lon0: float = round(float(ref_lon) * _E7)
            self.ref_lat = self._lat0 / _E7
            self.ref_lon = self._lon0 / _E7
        else:
            self.ref_lat = float(ref_lat)
            self.ref_lon = float(ref_lon)
            self._lat0 = self.ref_lat * _E7
            self._lon0 = self.ref_lon * _E7

    @staticmethod
    def longitude_scale(lat_e7: float) -> float:
        """``Location::longitude_scale``: cos of a latitude in 1e-7 degrees, at least 0.01."""
        return max(math.cos(lat_e7 * (1.0e-7 * math.pi / 180.0)), 0.01)

    @staticmethod
    def diff_longitude(lon1_e7: float, lon2_e7: float) -> float:
        """``Location::diff_longitude``: lon1 - lon2 in 1e-7 degrees, wrapped to +-180e7."""
        d = lon1_e7 - lon2_e7
        if d > 1_800_000_000:
            d -= 3_600_000_000
        elif d < -1_800_000_000:
            d += 3_600_000_000
        return d

    def project(self, lat: float, lon: float) -> tuple[float, float]:
        """Geodetic (deg) -> (north, east) metres from the reference (``get_distance_NE``)."""
        if self.integer:
            lat_e7: float = round(lat * _E7)
            lon_e7: float = round(lon * _E7)
            mid = int((lat_e7 + self._lat0) / 2)  # C int32 division: toward zero
        else:
            lat_e7 = lat * _E7
            lon_e7 = lon * _E7
            mid = (lat_e7 + self._lat0) / 2
        north = (lat_e7 - self._lat0) * AP_LOCATION_SCALING_FACTOR
        east = (
            self.diff_longitude(lon_e7, self._lon0)
            * AP_LOCATION_SCALING_FACTOR
            * self.longitude_scale(mid)
        )
        return north, east

    def reproject(self, north: float, east: float) -> tuple[float, float]:
        """(north, east) metres from the reference -> geodetic (lat, lon) in degrees
        (``Location::offset_latlng`` of the reference)."""
        dlat = north * AP_LOCATION_SCALING_FACTOR_INV
        if self.integer:
            dlat = int(dlat)  # const int32_t dlat = ofs_north * INV: toward zero
            mid = self._lat0 + int(dlat / 2)
        else:
            mid = self._lat0 + dlat / 2
        dlng = east * AP_LOCATION_SCALING_FACTOR_INV / self.longitude_scale(mid)
        if self.integer:
            dlng = int(dlng)  # const int64_t dlng = ...: toward zero
        lat = self._lat0 + dlat
        if lat > 900_000_000:  # limit_lattitude
            lat = 1_800_000_000 - lat
        elif lat < -900_000_000:
            lat = -(1_800_000_000 + lat)
        lon = self._lon0 + dlng
        if lon > 1_800_000_000:  # wrap_longitude
            lon -= 3_600_000_000
        elif lon < -1_800_000_000:
            lon += 3_600_000_000
        return lat / _E7, lon / _E7


Projection = MapProjection | ArduPilotProjection


def projection(flavor: str, lat: float, lon: float) -> Projection:
    """The local projection of an autopilot flavor about (lat, lon) degrees: PX4's azimuthal
    equidistant :class:`MapProjection` for ``"px4"``, :class:`ArduPilotProjection` for
    ``"ardupilot"``."""
    if flavor == "px4":
        return MapProjection(lat, lon)
    if flavor == "ardupilot":
        return ArduPilotProjection(lat, lon)
    raise ValueError(f"unknown autopilot flavor {flavor!r}: expected 'px4' or 'ardupilot'")


def ned_to_geodetic(
    origin: tuple[float, float, float], north: float, east: float, down: float
) -> tuple[float, float, float]:
    """NED metres about ``origin`` (lat, lon deg, alt m AMSL) -> (lat, lon, alt AMSL)."""
    lat, lon = MapProjection(origin[0], origin[1]).reproject(north, east)
    return lat, lon, origin[2] - down


def geodetic_to_ned(
    origin: tuple[float, float, float], lat: float, lon: float, alt: float
) -> tuple[float, float, float]:
    """Geodetic (lat, lon deg, alt m AMSL) -> NED metres about ``origin``."""
    north, east = MapProjection(origin[0], origin[1]).project(lat, lon)
    return north, east, origin[2] - alt
