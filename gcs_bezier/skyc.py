"""Export a plan as a Skybrush compiled show (``.skyc``) for fleets that fly onboard.

**The format**, as read in Skybrush's own sources (not guessed):

* A ``.skyc`` is a ZIP archive whose ``show.json`` is the show specification; Skybrush Live
  opens it by resolving ``zip:show.json`` (``src/features/show/processing.js`` in
  skybrush-io/live) and accepts only ``version: 1`` shows and ``version: 1`` trajectories,
  every drone with ``settings.trajectory``; ``environment.type`` is ``outdoor`` or ``indoor``.
* The schema (``src/features/show/types.ts`` in skybrush-io/live): ``swarm.drones[i].settings``
  holds ``name``, ``trajectory`` and optionally ``home``; a trajectory has ``version``,
  ``points``, ``takeoffTime`` and ``landingTime`` (seconds). ``points[0]`` is ``[t, [x, y, z],
  []]``, the start; every later entry ``[t, end_point, [control points between]]`` is one
  Bézier segment from the previous point to ``end_point``, its times relative to
  ``takeoffTime``. ``settings.validation`` may give ``minDistance`` and the speed limits.
* Degree limit: the server turns each segment into the onboard binary format with
  ``SegmentEncoder._encode_coordinate_series`` (``src/flockwave/server/show/formats.py`` in
  skybrush-io/skybrush-server): 0 or 1 intermediate control points (linear, quadratic raised to
  cubic), 2 (cubic) or 6 (degree 7); any other degree raises ``NotImplementedError``. The
  firmware's parser (``src/trajectory/segment.c`` and ``utils.c`` in skybrush-io/libskybrush)
  reads ``1 << bits`` coordinates per axis: 1, 2, 4 or 8. Our degree-8 segments do not fit, so
  we write **cubic** segments (the one degree every Skybrush tool handles).
* Durations are stored in whole milliseconds (``floor(duration * 1000)``, at most 65535; the
  server splits longer segments, ``TrajectorySpecification.iter_segments`` in
  ``src/flockwave/server/show/trajectory.py``, and rounds ``dt`` to 3 decimals): every
  breakpoint we write is a whole millisecond, so nothing is rounded away. Coordinates are stored
  onboard as 16-bit millimetres (times a scale of 1 below 32.767 m from the origin), truncated.
* Frame: Skybrush's show coordinate system is flat-earth ``nwu`` by default (``constants.js``
  in skybrush-io/live; ``FlatEarthToGPSCoordinateTransformation`` in skybrush-io/flockwave-gps:
  X along ``orientation`` degrees from north, Y to its left, Z up). Origin and orientation are
  set by the operator in Live, not stored in the file.

**The conversion.** NED about the mission origin to NWU about the same origin is
``(x, y, z) -> (x, -y, -z)`` (:func:`ned_to_nwu`), a rotation, so distances are unchanged. Each
trajectory is fitted by a C2 cubic spline on a millisecond grid (:func:`fit_cubic_spline`:
least squares on dense samples, with the start and end position, velocity and acceleration
kept exactly), refined until the certified deviation bound (:func:`deviation_bound`) is under
the tolerance. The pieces are then read back as a :class:`~gcs_bezier.plan.Plan` and checked by
:func:`~gcs_bezier.checker.check_plan` against the mission with the plan's tracking budget: a
conversion that is not certified is refused (:class:`SkycExportError`).
"""

from __future__ import annotations

import io
import json
import math
import os
import tempfile
import zipfile
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from . import bezier
from .errors import GcsBezierError
from .plan import BezierSegment, Plan, Trajectory

if TYPE_CHECKING:
    from .checker import CheckReport
    from .mission import Mission

__all__ = [
    "DEFAULT_TOLERANCE",
    "SkycExport",
    "SkycExportError",
    "convert_plan",
    "deviation_bound",
    "export_skyc",
    "fit_cubic_spline",
    "millisecond_knots",
    "ned_to_nwu",
    "nwu_to_ned",
    "plan_from_show",
    "read_skyc",
    "show_from_plan",
    "write_skyc",
]

#: m: default largest distance between the exported curve and the plan
DEFAULT_TOLERANCE = 0.01
#: s: the first spline pieces are about this long (then halved until within the tolerance)
FIRST_PIECE = 0.5
#: s: pieces are never shorter than this (the refinement gives up there)
MIN_PIECE = 0.005
#: least-squares samples per spline piece
SAMPLES_PER_PIECE = 10
#: subdivisions of each difference curve before its control points bound the deviation
BOUND_SPLITS = 4
SHOW_VERSION = 1
TRAJECTORY_VERSION = 1
#: NED -> NWU (and back: the matrix is its own inverse)
_FLIP = np.array([1.0, -1.0, -1.0])


class SkycExportError(GcsBezierError):
    """The plan cannot be exported: the message says why (and by how much)."""


# ---------------------------------------------------------------------------------------------
# Frames and time grid
# ---------------------------------------------------------------------------------------------


def ned_to_nwu(p: np.ndarray) -> np.ndarray:
    """NED metres (x north, y east, z down) to Skybrush NWU (x north, y west, z up)."""
    return np.asarray(p, dtype=float) * _FLIP


def nwu_to_ned(p: np.ndarray) -> np.ndarray:
    """Skybrush NWU to NED (the same axis flip)."""
    return np.asarray(p, dtype=float) * _FLIP


def millisecond_knots(t_end: float, pieces: int) -> np.ndarray:
    """``pieces + 1`` breakpoints from 0 to ``t_end`` rounded up to a millisecond, each a whole
    millisecond (Skybrush stores durations in ms), as evenly spread as that allows."""
    end_ms = math.ceil(round(t_end * 1000.0, 6))
    ms = np.unique(np.round(np.linspace(0.0, end_ms, max(1, pieces) + 1)))
    return ms / 1000.0


# ---------------------------------------------------------------------------------------------
# Fitting
# ---------------------------------------------------------------------------------------------


def _end_state(tr: Trajectory, at_end: bool) -> np.ndarray:
    """``(3, d)``: position, velocity, acceleration at the start or the end of ``tr``."""
    seg = tr.segments[-1] if at_end else tr.segments[0]
    i = -1 if at_end else 0
    rows = [seg.control_points[i]]
    for order in (1, 2):
        n = seg.degree
        rows.append(seg.derivative_points(order)[i] if order <= n else 0 * rows[0])
    return np.asarray(rows, dtype=float)


def _sample_times(knots: np.ndarray) -> np.ndarray:
    """Least-squares sample times: Chebyshev-like points inside every piece, and the knots."""
    u = 0.5 - 0.5 * np.cos(np.pi * (np.arange(SAMPLES_PER_PIECE) + 0.5) / SAMPLES_PER_PIECE)
    inner = knots[:-1, None] + np.diff(knots)[:, None] * u[None, :]
    return np.concatenate([knots, inner.ravel()])


def fit_cubic_spline(tr: Trajectory, knots: np.ndarray) -> list[BezierSegment]:
    """C2 cubic pieces over ``knots`` fitting ``tr`` (least squares on dense samples).

    A clamped cubic B-spline: its first three and last three control points are solved so that
    position, velocity and acceleration at both ends are exactly ``tr``'s (the mission's
    boundary conditions), the others by equality-constrained least squares (KKT system). Past
    ``tr.t_end`` (under a millisecond) the target holds the end position."""
    from scipy.interpolate import BSpline  # here: importing this module stays cheap

    if len(knots) < 4:
        raise ValueError("need at least 3 spline pieces")
    t = np.concatenate([[knots[0]] * 3, knots, [knots[-1]] * 3])
    n_ctrl = len(t) - 4
    basis = BSpline(t, np.eye(n_ctrl), 3, extrapolate=False)
    ends = [basis.derivative(k) if k else basis for k in range(3)]
    cons = np.vstack([f(knots[0]) for f in ends] + [f(knots[-1]) for f in ends])  # (6, n_ctrl)
    rhs = np.vstack([_end_state(tr, False), _end_state(tr, True)])
    s = _sample_times(knots)
    a = basis(s)
    a[np.isnan(a)] = 0.0
    y = tr.position(s)
    kkt = np.block([[2.0 * a.T @ a, cons.T], [cons, np.zeros((6, 6))]])
    sol = np.linalg.solve(kkt, np.vstack([2.0 * a.T @ y, rhs]))
    pieces = _bezier_pieces(BSpline(t, sol[:n_ctrl], 3), knots)
    pieces[0].control_points[0] = rhs[0]  # exactly the start and the end (not 1e-15 off)
    pieces[-1].control_points[-1] = rhs[3]
    return pieces


def _bezier_pieces(spline: Any, knots: np.ndarray) -> list[BezierSegment]:
    """The cubic Bézier pieces of ``spline`` between knots (Hermite form, exact for a cubic)."""
    p, v = spline(knots), spline.derivative(1)(knots)
    out = []
    for k in range(len(knots) - 1):
        h = float(knots[k + 1] - knots[k])
        cp = np.stack([p[k], p[k] + h * v[k] / 3.0, p[k + 1] - h * v[k + 1] / 3.0, p[k + 1]])
        out.append(BezierSegment(float(knots[k]), h, cp))
    return out


def _restricted(tr: Trajectory, a: float, b: float, degree: int) -> np.ndarray:
    """Control points of ``tr`` on ``[a, b]`` inside one of its segments (or past its end),
    at ``degree``."""
    k = max(
        0,
        min(
            len(tr.segments) - 1,
            int(np.searchsorted([s.t0 for s in tr.segments], a, side="right")) - 1,
        ),
    )
    seg = tr.segments[k]
    cp = np.asarray(seg.control_points, float)
    if a >= seg.t1:  # past the end: the drone holds its end position
        return np.repeat(cp[-1:], degree + 1, axis=0)
    lo = min(max((a - seg.t0) / seg.duration, 0.0), 1.0)
    hi = min(max((b - seg.t0) / seg.duration, lo), 1.0)
    piece = bezier.interval_matrix(seg.degree, lo, hi) @ cp
    return bezier.elevation_matrix(seg.degree, degree - seg.degree) @ piece


def deviation_bound(tr: Trajectory, pieces: list[BezierSegment]) -> float:
    """A certified upper bound (m) on ``max_t |pieces(t) - tr(t)|`` over continuous time.

    On every interval between breakpoints of both, the difference is one Bézier curve of the
    larger degree; split in :data:`BOUND_SPLITS`, the norm of its control points bounds it
    (convex hull, the norm being convex)."""
    n = max(max(s.degree for s in tr.segments), 3)
    split = bezier.split_matrices(n, BOUND_SPLITS)
    breaks = [s.t0 for s in tr.segments[1:]] + [tr.t_end]
    worst = 0.0
    for piece in pieces:
        inside = [x for x in breaks if piece.t0 < x < piece.t1]
        edges = [piece.t0, *inside, piece.t1]
        for a, b in zip(edges[:-1], edges[1:], strict=True):
            lo, hi = (a - piece.t0) / piece.duration, (b - piece.t0) / piece.duration
            ours = bezier.interval_matrix(3, lo, hi) @ piece.control_points
            diff = bezier.elevation_matrix(3, n - 3) @ ours - _restricted(tr, a, b, n)
            worst = max(worst, float(np.linalg.norm(split @ diff, axis=-1).max()))
    return worst


# ---------------------------------------------------------------------------------------------
# Plan <-> show
# ---------------------------------------------------------------------------------------------


@dataclass
class SkycExport:
    """A converted plan: the show specification, the plan read back from it, its report."""

    show: dict[str, Any]
    plan: Plan
    report: CheckReport
    deviation: float  # m: certified bound on the distance to the original plan
    pieces: int  # cubic pieces per drone
    tolerance: float


def convert_plan(plan: Plan, tolerance: float = DEFAULT_TOLERANCE) -> tuple[Plan, float, int]:
    """Cubic C2 pieces for every drone on one millisecond grid, halved until every drone is
    within ``tolerance`` (m); returns the cubic plan, its deviation bound and pieces per drone."""
    if plan.dims != 3:
        raise SkycExportError(f"a Skybrush show needs a 3-D plan (this one has dims {plan.dims})")
    if not (math.isfinite(tolerance) and tolerance > 0):
        raise SkycExportError(f"the tolerance must be a number > 0 (got {tolerance!r})")
    t_end = plan.t_end
    pieces = max(3, math.ceil(t_end / FIRST_PIECE))
    while True:
        knots = millisecond_knots(t_end, pieces)
        fitted = [Trajectory(tr.id, fit_cubic_spline(tr, knots)) for tr in plan.trajectories]
        dev = max(
            deviation_bound(tr, f.segments) for tr, f in zip(plan.trajectories, fitted, strict=True)
        )
        if dev <= tolerance:
            break
        if t_end / (2 * pieces) < MIN_PIECE:
            raise SkycExportError(
                f"cubic pieces of {1000 * t_end / pieces:.3g} ms still leave {dev:.3g} m from "
                f"the plan (tolerance {tolerance:g} m); give a larger --tolerance"
            )
        pieces *= 2
    out = Plan(plan.mission, plan.frame, plan.dims, fitted, certified=plan.certified)
    return out, dev, len(knots) - 1


def _trajectory_json(tr: Trajectory) -> dict[str, Any]:
    """One drone's Skybrush trajectory (NWU, times relative to takeoff at mission time 0)."""
    first = tr.segments[0]
    points: list[Any] = [[round(first.t0, 3), ned_to_nwu(first.control_points[0]).tolist(), []]]
    for seg in tr.segments:
        cp = ned_to_nwu(seg.control_points)
        points.append([round(seg.t1, 3), cp[-1].tolist(), cp[1:-1].tolist()])
    return {
        "version": TRAJECTORY_VERSION,
        "points": points,
        "takeoffTime": 0.0,
        "landingTime": round(tr.t_end, 3),
    }


def show_from_plan(cubic: Plan, mission: Mission) -> dict[str, Any]:
    """The ``show.json`` of a cubic plan (see the module docstring for the schema)."""
    vmax = [float(v) for v in mission.limits.v_max]
    return {
        "version": SHOW_VERSION,
        "environment": {"type": "outdoor"},
        "meta": {"title": str(mission.name)},
        "settings": {
            "validation": {
                "minDistance": float(mission.limits.safety_distance),
                "maxVelocityXY": math.hypot(vmax[0], vmax[1]),
                "maxVelocityZ": vmax[2],
            }
        },
        "swarm": {
            "drones": [
                {"type": "generic", "settings": {"name": tr.id, "trajectory": _trajectory_json(tr)}}
                for tr in cubic.trajectories
            ]
        },
    }


def _segments_from_points(points: list[Any]) -> list[BezierSegment]:
    """Bézier segments (NED) from a Skybrush ``points`` list."""
    segs = []
    for (t0, start, _), (t1, end, ctrl) in zip(points[:-1], points[1:], strict=True):
        if len(ctrl) not in (0, 1, 2, 6):
            raise SkycExportError(f"a segment with {len(ctrl)} control points is not Skybrush's")
        cp = nwu_to_ned(np.array([start, *ctrl, end], dtype=float))
        segs.append(BezierSegment(float(t0), float(t1) - float(t0), cp))
    return segs


def plan_from_show(show: dict[str, Any], like: Plan | None = None) -> Plan:
    """The plan (fleet frame NED, mission seconds) a show specification flies."""
    trajectories = []
    for i, drone in enumerate(show["swarm"]["drones"]):
        settings = drone["settings"]
        traj = settings["trajectory"]
        offset = float(traj.get("takeoffTime", 0.0))
        segs = _segments_from_points(traj["points"])
        segs = [BezierSegment(s.t0 + offset, s.duration, s.control_points) for s in segs]
        trajectories.append(Trajectory(str(settings.get("name", f"#{i}")), segs))
    mission = like.mission if like is not None else str(show.get("meta", {}).get("title", ""))
    certified = like.certified if like is not None else None
    return Plan(mission, "ned", 3, trajectories, certified=certified)


# ---------------------------------------------------------------------------------------------
# Files and the whole export
# ---------------------------------------------------------------------------------------------


def write_skyc(show: dict[str, Any], path: str | os.PathLike) -> None:
    """Write ``show`` as ``path`` (a ZIP with ``show.json``), atomically."""
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", compression=zipfile.ZIP_DEFLATED) as zf:
        zf.writestr("show.json", json.dumps(show, separators=(",", ":")))
    target = Path(path)
    fd, tmp = tempfile.mkstemp(prefix=".skyc-", dir=target.parent if str(target.parent) else ".")
    try:
        with os.fdopen(fd, "wb") as fh:
            fh.write(buf.getvalue())
        os.replace(tmp, target)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def read_skyc(path: str | os.PathLike) -> dict[str, Any]:
    """The ``show.json`` of a ``.skyc`` file."""
    with zipfile.ZipFile(path) as zf:
        return json.loads(zf.read("show.json").decode("utf-8"))


def shortfall(report: CheckReport) -> list[str]:
    """What fails in ``report``, each with by how much (at most a few lines of each kind)."""
    lines = []
    for p in sorted((p for p in report.pairs if not p.ok), key=lambda p: p.margin)[:3]:
        lines.append(
            f"{p.a}-{p.b}: {p.min_distance:.4f} m apart at t = {p.t_min:.3f} s, "
            f"{p.required - p.min_distance:.4f} m short of {p.required:g} m"
        )
    for b in sorted((b for b in report.bounds if not b.ok), key=lambda b: b.limit - b.max_abs)[:3]:
        lines.append(
            f"{b.drone}: |{b.quantity}| on {'xyz'[b.axis]} reaches {b.max_abs:.4f}, "
            f"{b.max_abs - b.limit:.4f} over its limit {b.limit:g}"
        )
    for f in [f for f in report.geofence if not f.ok][:3]:
        lines.append(f"{f.drone}: {-f.margin:.4f} m outside the geofence on {'xyz'[f.axis]}")
    lines.extend(report.problems[:3])
    return lines


def export_skyc(
    plan: Plan, mission: Mission, path: str | os.PathLike, tolerance: float = DEFAULT_TOLERANCE
) -> SkycExport:
    """Convert, certify the conversion as read back from the show, and write ``path``.

    Nothing is written unless the exported trajectories are certified by ``check_plan`` with
    the tracking budget the plan was certified for (else the mission's)."""
    from .checker import check_plan

    e = plan.certified.tracking_tolerance if plan.certified is not None else None
    before = check_plan(plan, mission, tracking_tolerance=e)
    if not before.ok:
        detail = "; ".join(shortfall(before))
        raise SkycExportError(
            f"the plan itself is not certified for this mission ({before.verdict()}): {detail}"
        )
    cubic, dev, pieces = convert_plan(plan, tolerance)
    show = show_from_plan(cubic, mission)
    flown = plan_from_show(json.loads(json.dumps(show)), like=plan)
    report = check_plan(flown, mission, tracking_tolerance=e)
    if not report.ok:
        detail = "; ".join(shortfall(report))
        raise SkycExportError(
            f"the exported show is not certified ({report.verdict()}): {detail}; cubic pieces "
            f"stay within {dev:.3g} m of the plan, try a smaller --tolerance"
        )
    write_skyc(show, path)
    return SkycExport(show, flown, report, dev, pieces, tolerance)
