"""The formulations users would write instead of ours, to compare with (``planner.method``).

* ``nlp`` (:mod:`.nlp`): the paper's nonlinear programme, SLSQP with exact gradients;
* ``grid:DT`` (:mod:`.grid`): the constraints at instants DT seconds apart only, SLSQP;
* ``ipopt[:DT]`` (:mod:`.ipopt`): the time-gridded problem in CasADi with IPOPT (optional
  extra ``bench``).

Each returns the :class:`~gcs_bezier.planner.fleet.PlanResult` of ``plan_mission``, its plan
passed through the exact checker. They plan at a fixed ``planner.duration`` only.
"""

from __future__ import annotations

from types import ModuleType

from ...mission import Mission
from ..fleet import PlanResult

__all__ = ["plan_baseline"]


def plan_baseline(
    mission: Mission, constraints: str | None = None, tracking_tolerance: float | None = None
) -> PlanResult:
    """Plan ``mission`` with the baseline its ``planner.method`` names."""
    kind = mission.planner.method_kind
    module: ModuleType
    if kind == "nlp":
        from . import nlp as module
    elif kind == "grid":
        from . import grid as module
    elif kind == "ipopt":
        from . import ipopt as module
    else:
        raise ValueError(f"planner.method {mission.planner.method!r} is not a baseline")
    return module.plan(mission, constraints, tracking_tolerance)
