"""The tracking budget: the mission a plan must satisfy so that the drones, not just the plans,
are safe.

Drones do not fly their plans exactly. If every drone stays within ``e`` metres of its plan
(``limits.tracking_tolerance``), then by the triangle inequality

* plans ``R + 2e`` apart keep the drones at least ``R`` apart:
  ``|x_i - x_j| >= |p_i - p_j| - |x_i - p_i| - |x_j - p_j| >= R + 2e - 2e``;
* a plan ``r + e`` from an obstacle centre keeps the drone ``r`` from it (also for a moving
  obstacle at every instant, and for a cylinder: the horizontal deviation is at most ``e``);
* a plan ``e`` inside every wall of the geofence keeps the drone inside the geofence.

:func:`budgeted` builds that mission (the paper's separation constraint, eq. 24-25, and the
obstacle constraint then hold with these numbers), :func:`budget_record` says what it
certifies. The planner (``planner.fleet.plan_mission``) and the exact checker
(``checker.check_plan``) apply it to every mission they are given.
"""

from __future__ import annotations

import math

from .mission import Mission, MissionError
from .plan import Certified

__all__ = ["Certified", "budget_record", "budgeted", "tracking_tolerance"]

AXES = "xyz"


def tracking_tolerance(mission: Mission, e: float | None = None) -> float:
    """``e`` if given, else the mission's ``limits.tracking_tolerance``, else 0 (metres)."""
    if e is None:
        e = getattr(getattr(mission, "limits", None), "tracking_tolerance", None)
    if e is None:
        return 0.0
    if isinstance(e, bool) or not isinstance(e, int | float) or not math.isfinite(e) or e < 0:
        raise ValueError(f"tracking tolerance must be a finite number >= 0 (got {e!r})")
    return float(e)


def budget_record(mission: Mission, e: float | None = None) -> Certified:
    """R, e and what a plan of :func:`budgeted` certifies: separation R + 2e, margins e."""
    return Certified.of(float(mission.limits.safety_distance), tracking_tolerance(mission, e))


def budgeted(mission: Mission, e: float | None = None) -> Mission:
    """The mission a plan must satisfy for tracking tolerance ``e`` (default: the mission's own
    ``limits.tracking_tolerance``, or 0).

    ``limits.safety_distance`` becomes ``R + 2e``, every obstacle's radius ``radius + e``
    (static or moving, ``appear_at`` unchanged), the geofence shrinks by ``e`` on every side;
    the copy's ``limits.tracking_tolerance`` is 0 (its budget is spent), so budgeting it again
    changes nothing. Nothing else changes. With ``e = 0`` and no tracking tolerance in the
    mission, the mission itself is returned. A geofence that ``e`` leaves empty on some axis is
    a :class:`~gcs_bezier.mission.MissionError`. Start and goal positions are not checked
    against the shrunk geofence here (the planner reports them).
    """
    e = tracking_tolerance(mission, e)
    limits = mission.limits
    if e == 0.0 and not limits.tracking_tolerance:
        return mission
    update: dict[str, object] = {
        "limits": limits.model_copy(
            update={
                "safety_distance": float(limits.safety_distance) + 2.0 * e,
                "tracking_tolerance": 0.0,
            }
        ),
        "obstacles": [
            ob.model_copy(update={"radius": float(ob.radius) + e}) for ob in mission.obstacles
        ],
    }
    fence = mission.geofence
    if fence is not None and e > 0.0:
        lo = tuple(float(x) + e for x in fence.min)
        hi = tuple(float(x) - e for x in fence.max)
        for k, (a, b) in enumerate(zip(lo, hi, strict=True)):
            if a >= b:
                axis = AXES[k] if k < len(AXES) else str(k)
                raise MissionError(
                    [
                        f"limits.tracking_tolerance: the geofence shrunk by e = {e:g} m on "
                        f"every side is empty on {axis} (min {fence.min[k]:g} + e >= "
                        f"max {fence.max[k]:g} - e); enlarge the geofence or lower "
                        "limits.tracking_tolerance"
                    ],
                    f"<{mission.name}>",
                )
        update["geofence"] = fence.model_copy(update={"min": lo, "max": hi})
    return mission.model_copy(update=update)
