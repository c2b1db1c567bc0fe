"""Braking, the fallback of an in-flight replan that finds no certified plan or is not ready
before its switch instant (:mod:`.replanning`): from the earliest switch instant the same lead
allows, every drone stops within v_max/a_max and holds
(:func:`~gcs_bezier.planner.braking.braking_plan`, run in the planning worker as
:func:`braking_job`), certified by the exact checker against the world known then; the stream
switches to it, and once every drone is at rest in it the fleet holds (the flight ends as an
abort, not an arrival). Braking that is not certified either (or not ready in time) holds the
fleet at once, as the plan flown is not certified against the world any more."""

from __future__ import annotations

import time
from typing import TYPE_CHECKING, Any

from ..planner.braking import BrakingResult, braking_plan
from ..planner.replan import since
from .replan_jobs import DIED

if TYPE_CHECKING:
    from .replanning import Replanner

__all__ = ["BRAKE_HOLD", "BRAKE_SETTLE", "Braking", "braking_job"]

BRAKE_SETTLE = 0.3  # sim s after the last drone is at rest in the braking plan: then hold
BRAKE_HOLD = 2.0  # sim s the braking plan holds the stops after that (the stream runs on)


def braking_job(*args: Any, **kwargs: Any) -> BrakingResult:
    """:func:`~gcs_bezier.planner.braking.braking_plan` without the checker's report."""
    r = braking_plan(*args, **kwargs)
    r.report = None
    return r


class Braking:
    """A replanner's braking: planned in its worker, switched to on its stream."""

    def __init__(self, replanner: Replanner) -> None:
        self.replanner = replanner
        self.braked = False  # the stream switched to a braking plan

    async def brake(self, names: str, head: str) -> None:
        """No certified replan in time (``head`` says why): switch to a certified braking plan
        at the earliest switch instant and hold once every drone is at rest in it; without
        one (not certified, past the plan's end, or too late for its switch), hold now."""
        r = self.replanner
        ctx = r.ctx
        assert ctx.plan is not None and ctx.stream is not None
        now = r.mission_time() or 0.0
        mission_plan = since(r.lost_drones.flying(ctx.plan), ctx.mission_start)
        t_switch = now + r.lead(r.check_duration)
        if t_switch >= mission_plan.t_end:
            ctx.log.write("braking", None, appeared=names, t_switch=t_switch, ok=False)
            ctx.request_abort(f"{head}; no braking either: t = {t_switch:.2f} s is past the plan")
            return
        started = time.monotonic()
        result = await r.job(
            braking_job,
            mission_plan,
            ctx.mission,
            t_switch,
            tracking_tolerance=ctx.tracking_tolerance,
            known_at=now,
            hold=BRAKE_SETTLE + BRAKE_HOLD,
        )
        if result is None:
            ctx.log.write("braking", None, appeared=names, t_switch=t_switch, ok=False, why=DIED)
            ctx.request_abort(f"{head}; no braking either ({DIED})")
            return
        ms = 1000 * (time.monotonic() - started)
        at = ctx.mission_start + t_switch
        tail = None if result.plan is None else since(result.plan, t_switch)
        full = None if tail is None else r.lost_drones.joined(ctx.plan, tail, at)
        if full is None or not ctx.stream.switch(full, at):
            why = result.reason or f"ready after {ms:.0f} ms, past its switch t = {t_switch:.2f} s"
            ctx.log.write("braking", None, appeared=names, t_switch=t_switch, ok=False, why=why)
            what = "not certified" if full is None else "not in time"
            ctx.request_abort(f"{head}; braking {what} either ({why})")
            return
        self.braked = True
        stops = {s.drone: [float(x) for x in s.position] for s in result.stops}
        r.switched("braking", full, names, now, t_switch, ms, t_stop=result.t_stop, stops=stops)
        ctx.say(
            f"{head}: braking, certified in {ms:.0f} ms, switched at t = {t_switch:.2f} s, "
            f"stopping by t = {result.t_stop:.2f} s"
        )
        await self._hold_at_rest(head, result.t_stop)

    async def _hold_at_rest(self, head: str, t_stop: float) -> None:
        """Once every drone is at rest in the braking plan (``t_stop``, and ``BRAKE_SETTLE``
        more), the fleet holds: the flight ends as an abort, never as an arrival."""
        await self.replanner.sleep_until(t_stop + BRAKE_SETTLE)
        self.replanner.ctx.request_abort(
            f"{head}; braked (certified): every drone at rest by t = {t_stop:.2f} s"
        )
