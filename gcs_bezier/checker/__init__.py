"""Exact, planner-independent checker of a plan against its mission.

The package: :mod:`.minimum` (the exact minimiser), :mod:`.curves` (the plan on common time
intervals), :mod:`.structure`, :mod:`.separation`, :mod:`.extremes` (bounds and geofence): the
checks, each by what it checks; :mod:`.report` (the results and the report text).

Nothing here trusts the planner: the plan's ``stats`` are never read, and every claim is
re-derived from the control points with Bézier algebra (``bezier.py``) only.

* Separation: on every time interval between consecutive breakpoints (union of all segment
  breaks), each drone's curve is re-expressed as one Bézier piece (eq. 12), so the relative
  curve ``r = p_i - p_j`` is a single Bézier curve and ``||r||^2`` (eq. 23) is a scalar Bézier of
  degree ``2 n`` with exact control points. Its true minimum over continuous time is found by
  branch and bound on de Casteljau subdivision (:func:`min_of_bezier`): the convex-hull property
  (partition of unity, eq. 9) bounds each piece from below, values at piece ends are attained.
* Obstacles: the same with ``c(t) = center + velocity * t`` (degree 1 in ``t``), elevated to the
  drone's degree (eq. 14); cylinders are infinite vertical, so only x, y count.
* Bounds: the true maximum of ``|v|`` and ``|a|`` per axis over every segment, from the
  derivative curves (eq. 20-21) by the same branch and bound on ``+f`` and ``-f``.
* Geofence (when the mission has one): the true minimum and maximum of each position
  coordinate of every drone, by the same branch and bound on ``+x`` and ``-x`` (the position
  is the derivative of order 0), against the box.
* Structure: boundary conditions, back-to-back segments, C2 joins, drone sets, dims.
* Tracking budget: with a tracking tolerance e (``limits.tracking_tolerance``, or the
  ``tracking_tolerance`` argument), all of the above is checked against the budgeted mission
  (``budget.budgeted``): separation ``R + 2e``, obstacle radii ``+ e``, geofence shrunk by
  ``e``; ``CheckReport.certified`` records R, e and the separation certified.

Equation numbers refer to Sabetghadam, Cunha, Pascoal, "Real-time Trajectory Generation for
Multiple Drones using Bézier Curves".
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np

from ..budget import budget_record, budgeted
from ..budget import tracking_tolerance as _tracking_tolerance
from ..mission import MissionError
from ..plan import Plan
from .curves import breakpoints, on_intervals
from .extremes import check_bounds, check_geofence
from .minimum import min_of_bezier
from .report import BoundResult, CheckReport, FenceResult, PairResult
from .separation import check_drone_pairs, check_obstacles
from .structure import check_structure

if TYPE_CHECKING:
    from ..mission import Mission

__all__ = [
    "BoundResult",
    "CheckReport",
    "FenceResult",
    "PairResult",
    "check_plan",
    "min_of_bezier",
]


def check_plan(
    plan: Plan,
    mission: Mission,
    *,
    tol: float = 1e-6,
    bc_tol: float = 1e-6,
    tracking_tolerance: float | None = None,
) -> CheckReport:
    """Check ``plan`` against ``mission`` exactly (see the package docstring).

    ``tol`` bounds the gap between the attained extreme values reported and the certified bounds
    (metres for distances, m/s and m/s^2 for bounds); ``bc_tol`` is the absolute tolerance on
    boundary conditions and on C2 continuity at segment joins. ``tracking_tolerance`` (e,
    default the mission's ``limits.tracking_tolerance`` or 0): check against
    ``budget.budgeted(mission, e)``, i.e. separation R + 2e, radii + e, geofence shrunk by e.
    """
    e = _tracking_tolerance(mission, tracking_tolerance)
    report = CheckReport(certified=budget_record(mission, e))
    try:
        mission = budgeted(mission, e)
    except MissionError as exc:  # the geofence shrunk by e is empty: nothing can pass
        report.problems.extend(exc.problems)
        return report
    trajs = check_structure(plan, mission, bc_tol, report.problems)
    if not trajs:
        if not report.problems:
            report.problems.append("the plan has no usable trajectory")
        return report
    report.t_end = max(tr.t_end for tr in trajs)
    edges = breakpoints(trajs, report.t_end)
    degree = max(max(s.degree for s in tr.segments) for tr in trajs)
    ids = [tr.id for tr in trajs]
    xs = np.stack([on_intervals(tr, edges, degree) for tr in trajs])  # (D, I, N+1, d)

    safety = float(mission.limits.safety_distance)
    report.pairs.extend(check_drone_pairs(xs, ids, edges, safety, tol))
    check_obstacles(xs, ids, edges, mission, tol, report)
    drone_d = [p.min_distance for p in report.pairs if p.kind == "drone"]
    obst_d = [p.min_distance - p.required for p in report.pairs if p.kind == "obstacle"]
    report.min_separation = min(drone_d, default=math.inf)
    report.min_obstacle_clearance = min(obst_d, default=math.inf)

    check_bounds(trajs, mission, degree, tol, report)
    if mission.geofence is not None:
        check_geofence(trajs, mission, degree, tol, report)
    return report
