"""The replanner's jobs in the planning worker (:mod:`.worker`): a replan from a choice of
switch instants, and the same timed and thrown away (a rehearsal); module-level functions of
plain data, as the worker's process takes them pickled. The braking job is
:func:`.braking.braking_job`."""

from __future__ import annotations

import functools
import time
from dataclasses import dataclass
from typing import Any

from ..mission import Mission
from ..plan import Plan
from ..planner.horizon import horizon_replan
from ..planner.replan import ReplanResult, replan_first

__all__ = ["DIED", "HORIZON_HOLD", "Replanned", "rehearsal_job", "replan_job"]

DIED = "the planning process died"
#: periods a receding-horizon piece holds the drones at rest past its end, waiting for the next
#: piece (``planner.horizon``): if none comes, the flight ends there, at rest, not arrived
HORIZON_HOLD = 10


@dataclass(frozen=True)
class Replanned:
    """What a replan sends back to the service: the joined plan (None: none certified), the
    switch instant it is for, and why not. The planner's full result (its world, the checker's
    report) stays in the worker: unpickled here, it held the interpreter for milliseconds."""

    plan: Plan | None
    t_switch: float
    reason: str = ""


def replan_job(*args: Any, ready_in: list[float] | None = None, **kwargs: Any) -> Replanned:
    """:func:`~gcs_bezier.planner.replan.replan_first`, as the worker runs it. ``ready_in``:
    per switch instant, the seconds from now by which its plan must be back (the worker's
    process reads them on its own clock: a deadline on the service's may not be its own)."""
    if ready_in is not None:
        now = time.monotonic()
        kwargs["ready_by"] = [now + s for s in ready_in]
    r = _replan_first(*args, **kwargs)
    return Replanned(r.plan, r.t_switch, r.piece.reason)


def rehearsal_job(*args: Any, **kwargs: Any) -> None:
    """A replan timed and thrown away (:meth:`.replanning.Replanner._rehearse`)."""
    _replan_first(*args, **kwargs)


def _replan_first(mission: Mission, *args: Any, **kwargs: Any) -> ReplanResult:
    """:func:`~gcs_bezier.planner.replan.replan_first`; with ``planner.horizon`` every replan
    plans a horizon ahead (:func:`~gcs_bezier.planner.horizon.horizon_replan`), each piece
    held at rest :data:`HORIZON_HOLD` periods past its end for the next one."""
    cfg = mission.planner.horizon
    if cfg is not None:
        kwargs["planner"] = functools.partial(horizon_replan, hold=HORIZON_HOLD * cfg.period)
    return replan_first(mission, *args, **kwargs)
