"""The mission's geofence on each vehicle: uploaded, configured and read back before a flight.

The box (:class:`~gcs_bezier.mission.Geofence`, fleet frame) becomes, per vehicle:

* an inclusion polygon of its 4 horizontal corners (MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION,
  param1 = 4, lat/lon of the corners: the fleet frame's geodetic points, the polygon's edges as
  the autopilot draws them between those points);
* its ceiling (and, ArduPilot, its floor when that is above home) as parameters relative to the
  vehicle's home, as both autopilots measure altitude limits (PX4 ``Geofence::isBelowMaxAltitude``:
  altitude - home altitude < GF_MAX_VER_DIST; ArduPilot ``AC_Fence``: height above home);
* what the autopilot does by itself on a breach (``on_breach``):

  ========  ========================  =============================================
  on_breach PX4 GF_ACTION             ArduPilot FENCE_ACTION
  ========  ========================  =============================================
  hold      2 Hold (AUTO.LOITER)      4 Brake or Land
  land      5 Land                    2 Always Land
  rtl       3 Return                  1 RTL or Land
  report    1 Warning                 0 Report Only
  ========  ========================  =============================================

ArduPilot also gets FENCE_ENABLE = 1 and FENCE_TYPE = max altitude | polygon (| min altitude
with a floor above home); PX4 has no floor (reported in the summary).  2-D missions: polygon
only.  See ``docs/operations.md``, "Geofence on the vehicle".
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from gcs_bezier.errors import GcsBezierError
from gcs_bezier.frames import FleetFrame, OriginLike, geodetic_to_ned
from gcs_bezier.link import DroneLink, FenceError, FenceItem, Flavor, download_fence, upload_fence
from gcs_bezier.mission import Geofence

__all__ = [
    "ARDUPILOT_FENCE_ACTION",
    "FenceUpload",
    "GeofenceUnusable",
    "PX4_GF_ACTION",
    "VehicleFence",
    "box_corners",
    "compare_items",
    "upload_geofence",
    "vehicle_fence",
]

#: on_breach -> PX4 GF_ACTION (geofence_violation_action in PX4's commander failsafe)
PX4_GF_ACTION = {"report": 1, "hold": 2, "rtl": 3, "land": 5}
#: on_breach -> ArduCopter FENCE_ACTION (AC_Fence::Action)
ARDUPILOT_FENCE_ACTION = {"report": 0, "rtl": 1, "land": 2, "hold": 4}
AP_ALT_MAX, AP_POLYGON, AP_ALT_MIN = 1, 4, 8  # FENCE_TYPE bits (AC_FENCE_TYPE_*)
AP_MARGIN_DEFAULT = 2.0  # m, FENCE_MARGIN's default
LATLON_TOLERANCE = 1e-7  # deg: read-back equal within one unit of the wire's degE7


class GeofenceUnusable(GcsBezierError, ValueError):
    """The mission's geofence cannot be the vehicle's: home outside it, ceiling below home."""


@dataclass(frozen=True)
class VehicleFence:
    """What one vehicle gets: fence items, parameters, and the figures behind them."""

    items: tuple[FenceItem, ...]
    params: dict[str, float]
    corners: np.ndarray  # (4, 2) lat, lon of the box corners (deg, before rounding to degE7)
    local_box: tuple[float, float, float, float]  # n_min, n_max, e_min, e_max (drone's frame)
    ceiling: float | None  # m above home
    floor: float | None  # m above home
    notes: tuple[str, ...] = ()


@dataclass(frozen=True)
class FenceUpload:
    """Result of :func:`upload_geofence`: what was sent, what was read back, log lines."""

    fence: VehicleFence
    params: dict[str, float]  # as the vehicle echoed them
    readback: tuple[FenceItem, ...]
    lines: tuple[str, ...] = field(default=())


def box_corners(fence: Geofence) -> np.ndarray:
    """The box's 4 horizontal corners (fleet NED, z 0), counter-clockwise seen from above."""
    n0, e0 = fence.min[0], fence.min[1]
    n1, e1 = fence.max[0], fence.max[1]
    return np.array([[n0, e0, 0.0], [n1, e0, 0.0], [n1, e1, 0.0], [n0, e1, 0.0]])


def _altitudes(
    fence: Geofence, frame: FleetFrame, home_alt: float
) -> tuple[float | None, float | None]:
    """(ceiling, floor) in m above home; None for a 2-D fence."""
    if len(fence.min) < 3:
        return None, None
    alt0 = frame.origin.alt
    return (alt0 - fence.min[2]) - home_alt, (alt0 - fence.max[2]) - home_alt


def _params(
    flavor: Flavor, action: str, ceiling: float | None, floor: float | None, margin: float
) -> tuple[dict[str, float], list[str]]:
    """The flavor's fence parameters, and notes on what it cannot enforce."""
    notes: list[str] = []
    if flavor is Flavor.PX4:  # the limit first, then the action that turns the check on
        params = {"GF_MAX_VER_DIST": ceiling if ceiling is not None else 0.0}
        params["GF_ACTION"] = float(PX4_GF_ACTION[action])
        if floor is not None and floor > 0:
            notes.append(f"floor {floor:.1f} m above home not enforced by PX4 (no such limit)")
        return params, notes
    if flavor is not Flavor.ARDUPILOT:
        raise GeofenceUnusable(f"no geofence parameters for a {flavor.value} autopilot")
    kinds = AP_POLYGON | (AP_ALT_MAX if ceiling is not None else 0)
    params = {"FENCE_ACTION": float(ARDUPILOT_FENCE_ACTION[action])}
    if ceiling is not None:
        params["FENCE_ALT_MAX"] = ceiling
    if floor is not None and floor > 0:
        kinds |= AP_ALT_MIN
        params["FENCE_ALT_MIN"] = floor
        notes.append("floor enforced once the vehicle is above it (ArduPilot's min-alt fence)")
        if ceiling is not None and ceiling - floor <= 2 * margin:
            params["FENCE_MARGIN"] = (ceiling - floor) / 4  # AC_Fence's pre-arm check
    params["FENCE_TYPE"] = float(kinds)
    params["FENCE_ENABLE"] = 1.0
    return params, notes


def vehicle_fence(
    fence: Geofence,
    frame: FleetFrame,
    origin: OriginLike,
    projection: str,
    flavor: Flavor,
    action: str | None = None,
    *,
    home: OriginLike | None = None,
    margin: float = AP_MARGIN_DEFAULT,
) -> VehicleFence:
    """One vehicle's fence (pure): ``origin`` its LOCAL_NED origin, ``projection`` its
    autopilot's ("px4" | "ardupilot"), ``home`` its home (None: the origin), ``margin`` its
    FENCE_MARGIN (ArduPilot)."""
    action = fence.on_breach if action is None else action
    if action not in PX4_GF_ACTION:
        raise ValueError(f"on_breach must be one of {', '.join(PX4_GF_ACTION)}, got {action!r}")
    corners = box_corners(fence)
    lat, lon, _ = frame.to_geodetic(corners)
    latlon = np.stack([lat, lon], axis=-1)
    items = tuple(FenceItem.vertex(float(a), float(b), len(corners)) for a, b in latlon)
    local = frame.to_drone_local(corners, origin, projection)
    home = origin if home is None else home
    h = geodetic_to_ned(origin, home[0], home[1], home[2], projection)
    if not _inside(local[:, :2], h[:2]):
        raise GeofenceUnusable(
            f"home {tuple(round(float(x), 7) for x in home)} is outside the geofence "
            "(PX4 drops such a polygon, ArduPilot refuses to arm)"
        )
    ceiling, floor = _altitudes(fence, frame, float(home[2]))
    if ceiling is not None and ceiling <= 0:
        raise GeofenceUnusable(f"the geofence ceiling is {-ceiling:.1f} m below home")
    params, notes = _params(flavor, action, ceiling, floor, margin)
    box = (
        float(local[:, 0].min()),
        float(local[:, 0].max()),
        float(local[:, 1].min()),
        float(local[:, 1].max()),
    )
    return VehicleFence(items, params, latlon, box, ceiling, floor, tuple(notes))


def _inside(poly: np.ndarray, p: np.ndarray) -> bool:
    """``p`` (2,) strictly inside the convex polygon ``poly`` (k, 2), either orientation."""
    edges = np.roll(poly, -1, axis=0) - poly
    rel = p - poly
    cross = edges[:, 0] * rel[:, 1] - edges[:, 1] * rel[:, 0]
    return bool(np.all(cross > 0) or np.all(cross < 0))


def compare_items(
    sent: Sequence[FenceItem], got: Sequence[FenceItem], tolerance: float = LATLON_TOLERANCE
) -> tuple[list[str], float]:
    """Differences between the uploaded items and the read-back ones (command, vertex count,
    lat/lon within ``tolerance`` degrees; frame and altitude are not kept by ArduPilot), and the
    largest lat/lon deviation in degrees."""
    if len(sent) != len(got):
        return [f"{len(got)} item(s) read back, {len(sent)} uploaded"], float("inf")
    problems: list[str] = []
    worst = 0.0
    for i, (a, b) in enumerate(zip(sent, got, strict=True)):
        dev = max(abs(a.lat - b.lat), abs(a.lon - b.lon))
        worst = max(worst, dev)
        if a.command != b.command or round(a.param1) != round(b.param1):
            problems.append(f"item {i}: command {b.command} param1 {b.param1:g} read back")
        elif dev > tolerance + 1e-12:
            problems.append(f"item {i}: ({b.lat:.7f}, {b.lon:.7f}) read back, {dev:.1e} deg off")
    return problems, worst


async def _set_params(link: DroneLink, params: dict[str, float]) -> dict[str, float]:
    return {name: await link.set_param(name, value) for name, value in params.items()}


def _summary(vf: VehicleFence, action: str, echoed: dict[str, float], worst: float) -> list[str]:
    n0, n1, e0, e1 = vf.local_box
    lines = [
        f"geofence: {len(vf.items)}-vertex inclusion polygon uploaded and read back "
        f"(largest deviation {worst:.1e} deg)",
        f"geofence walls in the vehicle's frame: north {n0:.2f}..{n1:.2f} m, "
        f"east {e0:.2f}..{e1:.2f} m",
    ]
    if vf.ceiling is not None:
        lines.append(f"geofence ceiling {vf.ceiling:.2f} m above home, floor {vf.floor:.2f} m")
    settings = ", ".join(f"{k}={v:g}" for k, v in echoed.items())
    lines.append(f"geofence on breach: {action} ({settings})")
    lines += [f"geofence: {n}" for n in vf.notes]
    return lines


async def upload_geofence(
    link: DroneLink,
    fence: Geofence,
    frame: FleetFrame,
    origin: OriginLike,
    projection: str,
    flavor: Flavor,
    action: str | None = None,
    *,
    home: OriginLike | None = None,
    timeout: float = 10.0,
) -> FenceUpload:
    """Upload the mission geofence to one vehicle, set its fence parameters (each read back),
    download the fence again and check it (lat/lon within 1e-7 deg).

    ``origin``: the vehicle's LOCAL_NED origin; ``projection``: its autopilot's; ``home``:
    None takes the link's HOME_POSITION (else the origin); ``action``: None is
    ``fence.on_breach``.  GeofenceUnusable (bad geometry) or FenceError / LinkError.
    """
    action = fence.on_breach if action is None else action
    if home is None:
        home = link.state.home if link.state.home is not None else origin
    margin = AP_MARGIN_DEFAULT
    if flavor is Flavor.ARDUPILOT and len(fence.min) >= 3:
        margin = await link.read_param("FENCE_MARGIN")
    vf = vehicle_fence(fence, frame, origin, projection, flavor, action, home=home, margin=margin)
    await upload_fence(link, vf.items, timeout=timeout)
    echoed = await _set_params(link, vf.params)
    readback = await download_fence(link)
    problems, worst = compare_items(vf.items, readback)
    if problems:
        raise FenceError(f"{link.url}: geofence read back differs: " + "; ".join(problems))
    return FenceUpload(vf, echoed, tuple(readback), tuple(_summary(vf, action, echoed, worst)))
