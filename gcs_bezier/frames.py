"""Frames: geodetic coordinates, the fleet frame and each drone's own local NED frame.

Pure numpy: no MAVLink, no asyncio. Angles are degrees, altitudes metres AMSL (what
GPS_GLOBAL_ORIGIN and HOME_POSITION report, after scaling from degE7 and mm).

**Projection.** The same flat-earth azimuthal-equidistant projection PX4 uses between global
and local positions (``MapProjection::project`` / ``reproject`` in PX4's ``lib/geo``), on a
sphere of radius ``R = 6371000 m``. About a reference ``(phi0, lambda0)``, a point
``(phi, lambda)`` with ``dl = lambda - lambda0`` maps to (forward)::

    cos c = sin(phi0) sin(phi) + cos(phi0) cos(phi) cos(dl)      (c: angular distance)
    k     = c / sin(c)                                           (k = 1 at c = 0)
    north = R k (cos(phi0) sin(phi) - sin(phi0) cos(phi) cos(dl))
    east  = R k cos(phi) sin(dl)

and back (inverse), with ``x = north / R``, ``y = east / R``, ``c = sqrt(x^2 + y^2)``::

    phi    = asin(cos(c) sin(phi0) + x (sin(c) / c) cos(phi0))
    lambda = lambda0 + atan2(y sin(c), c cos(phi0) cos(c) - x sin(phi0) sin(c))

Distances and bearings from the reference are exact on the sphere. The vertical is separate:
``down = alt0 - alt`` (the frame is flat; both this module and PX4 ignore the curvature).

**ArduPilot's conversion.** ArduPilot turns lat/lon offsets into metres its own way
(``Location::get_distance_NE`` / ``offset`` in ``AP_Common/Location.cpp``), flat, on
``RADIUS_OF_EARTH = 6378100 m``, with the longitude scaled at the middle latitude::

    north = (phi - phi0) * s        east = (lambda - lambda0) * s * max(cos(phi_mid), 0.01)

with ``s = pi / 180 * 6378100`` metres per degree (LOCATION_SCALING_FACTOR, as a float) and
``phi_mid = (phi + phi0) / 2``. A drone's local frame is converted with its own autopilot's
way (``projection="ardupilot"``): PX4's on an ArduPilot vehicle is off by about 1.1 mm per
metre from its origin (0.55 m at 500 m).

**Frames.** The *fleet frame* is local NED about the mission origin; every plan is in it. Each
drone flies in its own local NED frame about its own origin (where its estimator started). A
position is converted exactly, point by point, through geodetic coordinates (fleet
``reproject``, then the drone's ``project``), which is what the drone itself computes.

**Vectors.** Velocities and accelerations are the same vectors in both frames and are not
converted. Two azimuthal-equidistant frames whose origins are ``d`` apart differ, near the
drone, by a rotation about the vertical of the meridian convergence
``gamma ~= (east offset / R) tan(phi)`` and a scale ``k - 1 ~= (d / R)^2 / 6``. For ``d = 1 km``
east at 47.4 deg latitude, ``gamma ~= 1.7e-4 rad`` (0.01 deg): 1.7 mm/s at 10 m/s, 0.9 mm/s^2
at 5 m/s^2, and a scale error of 4e-9, far below what any autopilot tracks. (The same rotation
on positions would be 0.17 m at 1 km from the drone's origin; that is why positions are
converted exactly and not by subtracting the offset alone.)
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from typing import NamedTuple, TypeAlias

import numpy as np

from .errors import GcsBezierError

__all__ = [
    "DroneMap",
    "EARTH_RADIUS",
    "FleetFrame",
    "FrameError",
    "Geodetic",
    "Linearized",
    "PROJECTIONS",
    "geodetic_to_ned",
    "ned_to_geodetic",
    "project",
    "project_ardupilot",
    "reproject",
    "reproject_ardupilot",
]

EARTH_RADIUS = 6371000.0  # m, CONSTANTS_RADIUS_OF_EARTH in PX4
#: m per degree of latitude in ArduPilot: LOCATION_SCALING_FACTOR (m per 1e-7 deg, a float)
ARDUPILOT_M_PER_DEG = 0.011131884530186653 * 1e7
#: degrees per m in ArduPilot: LOCATION_SCALING_FACTOR_INV (1e-7 deg per m, a float)
ARDUPILOT_DEG_PER_M = 89.83204650878906 * 1e-7
PROJECTIONS = ("px4", "ardupilot")

ArrayLike: TypeAlias = np.ndarray | float | Sequence[float] | Sequence[Sequence[float]]


class FrameError(GcsBezierError, ValueError):
    """A drone's frame cannot be used: origin unknown, invalid or too far from the fleet's."""


class Geodetic(NamedTuple):
    """A geodetic point: latitude, longitude (degrees), altitude (metres AMSL)."""

    lat: float
    lon: float
    alt: float

    @classmethod
    def from_mavlink(cls, lat_e7: int, lon_e7: int, alt_mm: int) -> Geodetic:
        """From GPS_GLOBAL_ORIGIN / HOME_POSITION fields (degE7, degE7, mm AMSL)."""
        return cls(lat_e7 * 1e-7, lon_e7 * 1e-7, alt_mm * 1e-3)


OriginLike: TypeAlias = Geodetic | Sequence[float]


def project(
    ref_lat: float, ref_lon: float, lat: ArrayLike, lon: ArrayLike
) -> tuple[np.ndarray, np.ndarray]:
    """Geodetic (deg) -> ``(north, east)`` metres about ``(ref_lat, ref_lon)`` (forward eqs).

    Vectorized over ``lat``, ``lon`` (broadcast).
    """
    lat0 = math.radians(ref_lat)
    sin0, cos0 = math.sin(lat0), math.cos(lat0)
    phi = np.radians(np.asarray(lat, dtype=float))
    dl = np.radians(np.asarray(lon, dtype=float)) - math.radians(ref_lon)
    sin_phi, cos_phi, cos_dl = np.sin(phi), np.cos(phi), np.cos(dl)
    c = np.arccos(np.clip(sin0 * sin_phi + cos0 * cos_phi * cos_dl, -1.0, 1.0))
    k = 1.0 / np.sinc(c / np.pi)  # c / sin(c), 1 at c = 0
    north = k * (cos0 * sin_phi - sin0 * cos_phi * cos_dl) * EARTH_RADIUS
    east = k * cos_phi * np.sin(dl) * EARTH_RADIUS
    return north, east


def reproject(
    ref_lat: float, ref_lon: float, north: ArrayLike, east: ArrayLike
) -> tuple[np.ndarray, np.ndarray]:
    """``(north, east)`` metres about ``(ref_lat, ref_lon)`` -> geodetic (deg) (inverse eqs).

    Vectorized; the longitude is wrapped to ``[-180, 180)``. Both atan2 arguments are divided
    by ``c > 0``, which leaves the angle unchanged and makes ``c = 0`` the reference itself.
    """
    lat0 = math.radians(ref_lat)
    sin0, cos0 = math.sin(lat0), math.cos(lat0)
    x = np.asarray(north, dtype=float) / EARTH_RADIUS
    y = np.asarray(east, dtype=float) / EARTH_RADIUS
    c = np.hypot(x, y)
    s = np.sinc(c / np.pi)  # sin(c) / c, 1 at c = 0
    cos_c = np.cos(c)
    phi = np.arcsin(np.clip(cos_c * sin0 + x * s * cos0, -1.0, 1.0))
    lam = math.radians(ref_lon) + np.arctan2(y * s, cos0 * cos_c - x * sin0 * s)
    lon = (np.degrees(lam) + 180.0) % 360.0 - 180.0
    return np.degrees(phi), lon


def project_ardupilot(
    ref_lat: float, ref_lon: float, lat: ArrayLike, lon: ArrayLike
) -> tuple[np.ndarray, np.ndarray]:
    """Geodetic (deg) -> ``(north, east)`` metres about the reference, ArduPilot's way
    (``Location::get_distance_NE``; longitude difference wrapped to +-180 deg)."""
    lat = np.asarray(lat, dtype=float)
    dlon = (np.asarray(lon, dtype=float) - ref_lon + 180.0) % 360.0 - 180.0
    scale = np.maximum(np.cos(np.radians((lat + ref_lat) / 2.0)), 0.01)
    return (lat - ref_lat) * ARDUPILOT_M_PER_DEG, dlon * ARDUPILOT_M_PER_DEG * scale


def reproject_ardupilot(
    ref_lat: float, ref_lon: float, north: ArrayLike, east: ArrayLike
) -> tuple[np.ndarray, np.ndarray]:
    """``(north, east)`` metres about the reference -> geodetic (deg), ArduPilot's way
    (``Location::offset``: the longitude scale at ``ref + dlat / 2``)."""
    dlat = np.asarray(north, dtype=float) * ARDUPILOT_DEG_PER_M
    scale = np.maximum(np.cos(np.radians(ref_lat + dlat / 2.0)), 0.01)
    dlon = np.asarray(east, dtype=float) * ARDUPILOT_DEG_PER_M / scale
    return ref_lat + dlat, (ref_lon + dlon + 180.0) % 360.0 - 180.0


def _projection(kind: str):  # noqa: ANN202 - one of two (project, reproject) pairs
    if kind == "px4":
        return project, reproject
    if kind == "ardupilot":
        return project_ardupilot, reproject_ardupilot
    raise ValueError(f"projection must be one of {', '.join(PROJECTIONS)}, got {kind!r}")


def geodetic_to_ned(
    origin: OriginLike, lat: ArrayLike, lon: ArrayLike, alt: ArrayLike, projection: str = "px4"
) -> np.ndarray:
    """Geodetic points -> NED metres about ``origin`` (lat, lon, alt), shape ``(..., 3)``,
    converted PX4's way or ArduPilot's (``projection``)."""
    o = _origin(origin)
    north, east = _projection(projection)[0](o.lat, o.lon, lat, lon)
    down = o.alt - np.asarray(alt, dtype=float)
    return np.stack(np.broadcast_arrays(north, east, down), axis=-1)


def ned_to_geodetic(
    origin: OriginLike, ned: ArrayLike, projection: str = "px4"
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """NED metres ``(..., 3)`` about ``origin`` -> ``(lat, lon, alt)`` arrays of shape ``...``,
    PX4's way or ArduPilot's (``projection``)."""
    o = _origin(origin)
    p = _ned(ned)
    lat, lon = _projection(projection)[1](o.lat, o.lon, p[..., 0], p[..., 1])
    return lat, lon, o.alt - p[..., 2]


class FleetFrame:
    """The fleet frame: local NED about the mission origin, and every drone's offset from it.

    A drone origin is its LOCAL_NED origin ``(lat, lon, alt)`` as reported by
    GPS_GLOBAL_ORIGIN (or HOME_POSITION), a :class:`Geodetic` or any 3-sequence; ``None``
    means not known yet, and every method that needs it raises :class:`FrameError`.
    """

    def __init__(self, origin_lat: float, origin_lon: float, origin_alt: float) -> None:
        self.origin = _origin((origin_lat, origin_lon, origin_alt), what="fleet origin")

    @classmethod
    def from_origin(cls, origin: object) -> FleetFrame:
        """From anything with ``lat``, ``lon``, ``alt`` attributes (the mission ``origin``)."""
        return cls(origin.lat, origin.lon, origin.alt)  # type: ignore[attr-defined]

    def __repr__(self) -> str:
        o = self.origin
        return f"FleetFrame({o.lat!r}, {o.lon!r}, {o.alt!r})"

    # -- geodetic <-> fleet ------------------------------------------------------------------
    def to_ned(self, lat: ArrayLike, lon: ArrayLike, alt: ArrayLike) -> np.ndarray:
        """Geodetic points -> fleet-frame NED ``(..., 3)``."""
        return geodetic_to_ned(self.origin, lat, lon, alt)

    def to_geodetic(self, ned: ArrayLike) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Fleet-frame NED ``(..., 3)`` -> ``(lat, lon, alt)``."""
        return ned_to_geodetic(self.origin, ned)

    # -- drones ------------------------------------------------------------------------------
    def offset_of(self, drone_origin: OriginLike | None) -> np.ndarray:
        """``(north, east, down)`` of the drone's LOCAL_NED origin in the fleet frame."""
        o = _origin(drone_origin)
        return self.to_ned(o.lat, o.lon, o.alt)

    def to_drone_local(
        self, fleet_ned: ArrayLike, drone_origin: OriginLike | None, projection: str = "px4"
    ) -> np.ndarray:
        """Fleet-frame positions ``(..., 3)`` -> the drone's local NED (exact, via geodetic),
        converted the way the drone's autopilot converts (``projection``: "px4" | "ardupilot").

        ``~= fleet_ned - offset_of(drone_origin)``, up to the convergence rotation (module
        docstring) times the distance from the drone's origin. Positions only: velocities and
        accelerations are the same vectors in both frames.
        """
        o = _origin(drone_origin)
        lat, lon, alt = self.to_geodetic(fleet_ned)
        return geodetic_to_ned(o, lat, lon, alt, projection)

    def to_fleet(
        self, local_ned: ArrayLike, drone_origin: OriginLike | None, projection: str = "px4"
    ) -> np.ndarray:
        """The drone's local NED positions ``(..., 3)`` -> fleet frame (inverse of the above)."""
        o = _origin(drone_origin)
        lat, lon, alt = ned_to_geodetic(o, local_ned, projection)
        return self.to_ned(lat, lon, alt)

    def check_origin(self, drone_origin: OriginLike | None, max_distance: float) -> np.ndarray:
        """Refuse a drone whose origin is unknown or farther than ``max_distance`` (m, 3-D).

        Returns the offset (:meth:`offset_of`) when the origin is usable; raises
        :class:`FrameError` saying why otherwise.
        """
        if not (math.isfinite(max_distance) and max_distance > 0):
            raise ValueError(f"max_distance must be a positive number of metres: {max_distance}")
        off = self.offset_of(drone_origin)
        horizontal = float(math.hypot(off[0], off[1]))
        dist = float(math.hypot(horizontal, off[2]))
        if not dist <= max_distance:
            raise FrameError(
                f"drone origin {tuple(_origin(drone_origin))} is {dist:.1f} m from the fleet "
                f"origin {tuple(self.origin)} ({horizontal:.1f} m horizontally, "
                f"{-off[2]:+.1f} m in altitude), more than the {max_distance:g} m allowed"
            )
        return off


def _origin(value: OriginLike | None, what: str = "drone origin") -> Geodetic:
    if value is None:
        raise FrameError(
            f"{what} unknown: no GPS_GLOBAL_ORIGIN or HOME_POSITION received (LOCAL_NED "
            "positions cannot be placed in the fleet frame)"
        )
    try:
        lat, lon, alt = (float(v) for v in value)
    except (TypeError, ValueError):
        raise FrameError(f"{what} must be (lat, lon, alt), got {value!r}") from None
    if not all(math.isfinite(v) for v in (lat, lon, alt)):
        raise FrameError(f"{what} must be finite, got {(lat, lon, alt)!r}")
    if not (-90.0 <= lat <= 90.0 and -180.0 <= lon <= 180.0):
        raise FrameError(f"{what} latitude/longitude out of range: {(lat, lon)!r}")
    return Geodetic(lat, lon, alt)


def _ned(value: ArrayLike) -> np.ndarray:
    p = np.asarray(value, dtype=float)
    if p.ndim == 0 or p.shape[-1] != 3:
        raise ValueError(f"NED positions must have shape (..., 3), got {p.shape}")
    return p


class Linearized:
    """An exact point map ``f`` (NED ``(..., 3)`` -> NED) used per point on the receive and
    setpoint paths, linearised about an anchor: ``f(p) ~= f(a) + J (p - a)``, with ``J`` from
    central differences of ``f`` (step :attr:`STEP`), and a new anchor whenever ``p`` is more
    than :attr:`RADIUS` from it.

    Between two of this module's frames ``f`` is a shift, the meridian convergence rotation
    and curvature terms of order ``|p - a|^2 tan(phi) / R``: within 20 m of the anchor at
    47 deg latitude, under 0.1 mm (``tests/test_frames.py`` measures it against ``f``). One
    exact conversion costs about 60 us of numpy on a single point; this one a few, and 50
    drones at 50 Hz convert 2500 points a second each way.
    """

    RADIUS = 20.0  # m from the anchor before re-anchoring
    STEP = 1.0  # m, the central-difference step

    def __init__(self, f: Callable[[np.ndarray], np.ndarray]) -> None:
        self._f = f
        self._anchor: tuple[float, float, float] | None = None
        # per output axis: f(a) and its row of J, as floats (numpy on three numbers costs more
        # than the arithmetic)
        self._rows: tuple[tuple[float, ...], ...] = ()

    def _reanchor(self, p: np.ndarray) -> np.ndarray:
        h = self.STEP
        steps = np.vstack([np.zeros(3), h * np.eye(3), -h * np.eye(3)])
        out = self._f(p + steps)
        jac = ((out[1:4] - out[4:7]) / (2.0 * h)).T
        self._anchor = (float(p[0]), float(p[1]), float(p[2]))
        self._rows = tuple(tuple(map(float, r)) for r in np.column_stack([out[0], jac]))
        return np.array(out[0], dtype=float)

    def __call__(self, p: ArrayLike) -> np.ndarray:
        x, y, z = (float(c) for c in p)  # type: ignore[union-attr, arg-type]
        a = self._anchor
        if a is not None:
            dx, dy, dz = x - a[0], y - a[1], z - a[2]
            if dx * dx + dy * dy + dz * dz <= self.RADIUS * self.RADIUS:  # False for NaN
                return np.array([v + j0 * dx + j1 * dy + j2 * dz for v, j0, j1, j2 in self._rows])
        return self._reanchor(np.array((x, y, z)))


class DroneMap:
    """One drone's local NED <-> the fleet frame, each way :class:`Linearized` about where the
    drone is (:meth:`FleetFrame.to_fleet` and :meth:`FleetFrame.to_drone_local` point by
    point)."""

    def __init__(self, frame: FleetFrame, drone_origin: OriginLike, projection: str) -> None:
        self.frame, self.origin, self.projection = frame, drone_origin, projection
        self.to_fleet = Linearized(lambda p: frame.to_fleet(p, drone_origin, projection))
        self.to_local = Linearized(lambda p: frame.to_drone_local(p, drone_origin, projection))
