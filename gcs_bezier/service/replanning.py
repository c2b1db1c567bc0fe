"""Replanning in flight: :class:`Replanner`, the task that picks what triggers a replan and
the path every replan takes.

Obstacles the mission says appear later (``appear_at``), and those of the live feed
(:meth:`Replanner.add`), are unknown until the mission clock reaches their instant; then the
fleet is replanned from a switch instant a little ahead
(:func:`~gcs_bezier.planner.replan.replan`: C2 with the plan flown, certified by the exact
checker with R + 2e against the world known then), off the event loop (:mod:`.replan_jobs`,
in the planning worker), and the setpoint stream switches to the joined plan exactly at that
instant; unless the plan flown, checked against that world, is still certified (an obstacle
out of everyone's way): then it is kept. A replan that finds no certified plan, or is not
ready before its switch instant, falls back to braking (:mod:`.braking`).
The other triggers take the same path: a drone off its plan (:mod:`.drift`), a drone lost in
flight or taken back (:mod:`.lost_drones`), and with ``planner.horizon`` the periodic replan
that extends the plan flown by one more piece.
"""

from __future__ import annotations

import asyncio
import contextlib
import time
from collections.abc import Callable, Mapping
from typing import Any, TypeVar

import numpy as np

from ..mission import Obstacle
from ..plan import Plan
from ..planner.horizon import ends_at_goals
from ..planner.replan import State, since, still_certified
from .braking import Braking, braking_job
from .context import FlightContext
from .drift import Drift, DriftStates, DriftWatch, drift_state
from .lost_drones import LostDrones, RestStates
from .mission_edits import with_obstacles, without_drones
from .replan_jobs import DIED, HORIZON_HOLD, Replanned, rehearsal_job, replan_job
from .worker import PlanningWorker, WorkerDied

__all__ = [
    "HORIZON_HOLD",
    "REPLAN_LEAD",
    "Drift",
    "DriftStates",
    "Replanned",
    "Replanner",
    "RestStates",
    "braking_job",
    "drift_state",
    "rehearsal_job",
    "replan_job",
    "with_obstacles",
    "without_drones",
]

T = TypeVar("T")

REPLAN_LEAD = 0.2  # sim s at least between an obstacle's appearance and its switch instant
REPLAN_WALL = 0.05  # wall s allowed a replan besides its expected time (a busy machine)
LEAD_PER_PLAN = 4.0  # and this many times its expected time: the last replan's, at first the
#: mission plan's (as long as a replan, or longer)
POLL = 0.01  # wall s between looks at the mission clock
RETRIES = 3  # replans tried with a later switch when one finds no certified plan
RETRY_STEP = 0.1  # sim s later each time, at least
RETRY_FACTOR = 1.5  # and this many times the expected replan time (sped up)
SWITCH_MARGIN = 0.02  # sim s a plan must be back before the stream samples its switch
WORKER_WAIT = 3.0  # wall s the rehearsal waits for the planning worker to be up


class Replanner:
    """One flight's in-flight replans, run as a task while the mission is followed: for the
    mission's scripted appearances, and for the updates :meth:`add` is given (the live feed,
    :mod:`.obstacle_feed`), several at once in one replan."""

    def __init__(self, ctx: FlightContext, worker: PlanningWorker | None = None) -> None:
        self.ctx = ctx
        #: where replans run: a process of their own once started (else a thread)
        self.worker = worker if worker is not None else PlanningWorker()
        self.instants = sorted(
            {float(o.appear_at) for o in ctx.mission.obstacles if o.appear_at > 0.0}
        )
        self.last_duration = 0.0  # wall s of the last replan
        self.check_duration = 0.0  # wall s of the last exact check (a braking plan's guess)
        self.replans = 0
        self.switches: list[float] = []  # mission times the stream switched plans at
        self._fed: list[Obstacle] = []
        self._drifts = DriftWatch()
        self.lost_drones = LostDrones(ctx)
        self.braking = Braking(self)
        self.running = False  # run() is on: a loss can be replanned for
        #: planner.horizon: mission time of the next periodic replan (None: none, or the
        #: plan flown ends at the goals)
        self._next_horizon: float | None = None
        self._wake = asyncio.Event()

    @property
    def braked(self) -> bool:
        """The stream switched to a braking plan."""
        return self.braking.braked

    @property
    def released(self) -> set[str]:
        """The drones lost in flight, left to their failsafe (:class:`.LostDrones`)."""
        return self.lost_drones.released

    def add(self, obstacles: list[Obstacle]) -> None:
        """New or moved obstacles, known from now (their ``appear_at``)."""
        self._fed.extend(obstacles)
        self._wake.set()

    def drifted(self, drone: str, t: float, position: np.ndarray, velocity: np.ndarray) -> None:
        """The monitor: ``drone`` measured ``position`` and ``velocity`` (fleet frame) at plan
        time ``t``, off its plan by more than the drift threshold: replanned from its measured
        state (once per :data:`~.drift.DRIFT_QUIET` s of mission time per drone)."""
        now = self.mission_time()
        if now is None or now < 0.0 or t < self.ctx.mission_start:
            return  # the climb and the transition come before the mission: not replanned
        if self._drifts.note(drone, now, t, position, velocity):
            self._wake.set()

    def lost(self, drone: str, region: Obstacle) -> bool:
        """``drone``'s link is lost: replan the others around ``region`` (its failsafe region,
        :mod:`.lost_region`) without it. False when that cannot be done (no mission clock in
        the mission's own plan, the replanner not running, nobody left to fly): the caller
        holds the fleet instead."""
        now = self.mission_time()
        if not self.running or now is None or now < 0.0:
            return False
        if not self.lost_drones.lose(drone, region, now):
            return False
        self._wake.set()
        return True

    def hold_in_plan(self, drone: str, position: np.ndarray) -> bool:
        """A released ``drone`` heard again, at rest at ``position``: held there in the plan
        streamed (:meth:`.LostDrones.hold_in_plan`). False without a plan or stream."""
        return self.lost_drones.hold_in_plan(drone, position)

    def back(self, drone: str, position: np.ndarray) -> None:
        """``drone``, released, is back under the ground's commands holding ``position``
        (:meth:`hold_in_plan`): replan it into the fleet, from there to its goal."""
        self.lost_drones.returned(drone, position)
        self._wake.set()

    def mission_time(self) -> float | None:
        """The stream's mission clock, from the mission's start (None: none yet)."""
        stream = self.ctx.stream
        t = stream.mission_time() if stream is not None else None
        return None if t is None else t - self.ctx.mission_start

    async def sleep_until(self, t: float) -> None:
        """Until mission time ``t``, or the flight's abort."""
        ctx = self.ctx
        while not ctx.aborted and (self.mission_time() or 0.0) < t:
            await ctx.sleep_sim(POLL * ctx.config.speed_factor)

    async def run(self) -> None:
        """Until the flight holds (cancelled at its end)."""
        pending = list(self.instants)
        horizon = self.ctx.mission.planner.horizon
        if horizon is not None and not self._at_goals():
            self._next_horizon = horizon.period
        self.running = True
        try:
            await self._rehearse()
            await self._loop(pending)
        finally:
            self.running = False

    async def _loop(self, pending: list[float]) -> None:
        ctx = self.ctx
        while not ctx.aborted:
            now = self.mission_time()
            if now is not None and self.lost_drones.losses:
                await self._replan_lost(now)
                continue
            if now is not None and self.lost_drones.returns:
                await self._replan_back(now)
                continue
            due = [t for t in pending if now is not None and now >= t]
            if now is not None and (due or self._fed):
                pending = [t for t in pending if t not in due]
                await self._replan_appeared(now, due)
                continue
            if now is not None and self._drifts.pending:
                await self._replan_drifts(now)
                continue
            if now is not None and self._next_horizon is not None and now >= self._next_horizon:
                await self._replan_horizon(now)
                continue
            self._wake.clear()
            with contextlib.suppress(TimeoutError):
                async with asyncio.timeout(POLL):
                    await self._wake.wait()

    async def _rehearse(self) -> None:
        """One replan of the plan flown, half way through it, planned and thrown away at the
        start: the first real replan's switch lead is then learnt from a replan's own time,
        not from the mission plan's (a minimum-time search of many solves: on ten drones its
        time, four times over and sped up, put the switch seconds ahead)."""
        ctx = self.ctx
        now = self.mission_time()
        if ctx.plan is None or now is None:
            return
        mission_plan = since(self.lost_drones.flying(ctx.plan), ctx.mission_start)
        t = max(now + 1.0, 0.5 * mission_plan.t_end)
        if t > mission_plan.t_end - 1.0:
            return
        await self.worker.wait_ready(WORKER_WAIT)
        started = time.monotonic()
        e = ctx.tracking_tolerance
        await self.job(
            rehearsal_job, ctx.mission, mission_plan, [t], tracking_tolerance=e, known_at=now
        )
        if not self.last_duration:  # a real replan that finished meanwhile knows better
            self.last_duration = time.monotonic() - started

    async def job(self, fn: Callable[..., T], *args: Any, **kwargs: Any) -> T | None:
        """``fn(*args, **kwargs)`` in the planning worker; None if its process died under it
        (said: the caller falls back as it does when nothing certified was found)."""
        try:
            return await self.worker.call(fn, *args, **kwargs)
        except WorkerDied:
            self.ctx.say(f"{DIED}; another is started")
            return None

    def _ready_in(self, switches: list[float]) -> list[float]:
        """Per switch instant (mission time), the wall seconds from now by which its plan must
        be back: before the stream samples past it (its lag-compensation lead included)."""
        ctx, now = self.ctx, self.mission_time()
        assert ctx.stream is not None and now is not None
        ahead = ctx.stream.max_lead + SWITCH_MARGIN
        return [ctx.config.wall(t - ahead - now) for t in switches]

    def lead(self, expected: float) -> float:
        """Sim s from now to a switch instant for a computation expected to take ``expected``
        wall s: after every setpoint sampled before it is ready, the stream's lag-compensation
        lead included."""
        ctx = self.ctx
        assert ctx.stream is not None
        wall = REPLAN_WALL + LEAD_PER_PLAN * expected
        return max(REPLAN_LEAD, wall * ctx.config.speed_factor) + ctx.stream.max_lead

    async def _kept(
        self, names: str, head: str, now: float, t_switch: float, mission_plan: Plan
    ) -> bool | None:
        """Whether the plan flown stays certified against the world known ``now`` from
        ``t_switch`` on (then it is kept, and said); times the exact check either way. None:
        the worker died (not kept)."""
        ctx, started = self.ctx, time.monotonic()
        e = ctx.tracking_tolerance
        kept = await self.job(
            still_certified, ctx.mission, mission_plan, t_switch, known_at=now, tracking_tolerance=e
        )
        self.check_duration = time.monotonic() - started
        if kept:
            ms = 1000 * self.check_duration
            ctx.log.write(
                "replan",
                None,
                appeared=names,
                t_switch=t_switch,
                ok=True,
                kept=True,
                ms=ms,
                planner=self.worker.last_where,  # where the check ran, as for a replan
            )
            ctx.say(
                f"{head}: the plan flown stays certified (checked in {ms:.0f} ms), not replanned"
            )
            ctx.known_at = now
        return kept

    async def _replan_appeared(self, now: float, due: list[float]) -> None:
        """The mission's obstacles that appear at the instants ``due``, and those fed since
        the last replan (added to the mission), replanned for at once."""
        ctx = self.ctx
        names = [o.id for o in ctx.mission.obstacles if o.appear_at in due]
        fed, self._fed = self._fed, []
        if fed:
            ctx.mission = with_obstacles(ctx.mission, fed)
            names += [o.id for o in fed]
        label = ", ".join(dict.fromkeys(names))
        await self._replan(label, f"{label} appeared at t = {now:.2f} s", now)

    async def _replan_lost(self, now: float) -> None:
        """The drones lost by now, out of the plan and the mission, their regions obstacles
        (:meth:`.LostDrones.leave`): the others are replanned around them (braking if no plan
        is certified; the fleet holds if it is too near the plan's end to replan)."""
        label, head = self.lost_drones.leave(now)
        if not await self._replan(label, head, now, kind="lost"):
            self.ctx.request_abort(f"{head}: too near the plan's end to replan")

    async def _replan_back(self, now: float) -> None:
        """The drones taken back, in the mission again (:meth:`.LostDrones.rejoin`), are
        replanned from rest where they hold to their goals, with the others as they fly
        (braking if no plan is certified)."""
        label, head, states = self.lost_drones.rejoin(now)
        if not await self._replan(label, head, now, states, kind="back"):
            self.ctx.say(f"{head}: too near the plan's end; it holds where it is")

    async def _replan_drifts(self, now: float) -> None:
        """Replan the drones off their plans from their measured states (the others from
        their plans): a deviation measured at plan time ``t`` is carried to the switch
        instant (:func:`~.drift.drift_state`)."""
        ctx = self.ctx
        assert ctx.plan is not None
        label, head, states = self._drifts.take(now, ctx.plan, ctx.mission, ctx.mission_start)
        await self._replan(label, head, now, states, kind="drifted")

    async def _replan_horizon(self, now: float) -> None:
        """``planner.horizon``: the next piece, a period after the last one, from the plan
        flown; not found, the plan flown is kept (it ends at rest) and the next period tries
        again; once the plan ends at the goals, no more."""
        cfg = self.ctx.mission.planner.horizon
        assert cfg is not None and self._next_horizon is not None
        self._next_horizon = now + cfg.period  # from this one's start: late ones do not bunch
        await self._replan(
            "horizon", f"the horizon's replan at t = {now:.2f} s", now, kind="period"
        )
        if self._at_goals():
            self._next_horizon = None

    def _at_goals(self) -> bool:
        """Whether the plan flown ends every flying drone at its goal."""
        ctx = self.ctx
        return ctx.plan is not None and ends_at_goals(ctx.mission, ctx.plan)

    async def _keep_flying(self, names: str, head: str) -> None:
        """A periodic horizon replan not found: the plan flown stays (certified, it stops the
        drones at rest); the next period tries again."""
        self.ctx.say(f"{head}; the plan flown is kept: it stops the drones at rest")

    async def _replan(
        self,
        names: str,
        head: str,
        appear: float,
        states: Callable[[float], Mapping[str, State]] | None = None,
        kind: str = "appeared",
    ) -> bool:
        """Replan the fleet for ``head`` (what happened, said and logged with ``names`` as
        ``kind``); ``states``: the measured states of drones off their plans, per switch.
        False: too near the plan's end, nothing done (else kept, replanned or braking)."""
        ctx = self.ctx
        assert ctx.plan is not None and ctx.stream is not None
        now = self.mission_time() or appear
        # the check whether the plan flown stays certified comes first, from the same lead
        t_switch = now + self.lead((self.last_duration or ctx.plan_seconds) + self.check_duration)
        mission_plan = since(self.lost_drones.flying(ctx.plan), ctx.mission_start)
        if t_switch > mission_plan.t_end - 0.5:
            ctx.say(f"{head}, too near the plan's end: not replanned")
            return False
        started = time.monotonic()
        periodic = kind == "period"  # the plan flown is certified: it is being extended
        if (
            states is None
            and not periodic
            and await self._kept(names, head, now, t_switch, mission_plan)
        ):
            return True
        result = await self._plan_switches(mission_plan, t_switch, now, states)
        fail = self._keep_flying if periodic else self.braking.brake
        if result is None:
            ctx.log.write("replan", None, appeared=names, t_switch=t_switch, ok=False, why=DIED)
            await fail(names, f"{head}: no certified replan ({DIED})")
            return True
        t_switch = result.t_switch
        self.last_duration = time.monotonic() - started
        ms = 1000 * self.last_duration
        if result.plan is None:
            why = result.reason or "no certified plan"
            ctx.log.write("replan", None, appeared=names, t_switch=t_switch, ok=False, why=why)
            await fail(names, f"{head}: no certified replan ({why})")
            return True
        tail = since(result.plan, t_switch)
        full = self.lost_drones.joined(ctx.plan, tail, ctx.mission_start + t_switch)
        if not ctx.stream.switch(full, ctx.mission_start + t_switch):
            ctx.log.write("replan", None, appeared=names, t_switch=t_switch, ok=False, ms=ms)
            late = f"the replan took {ms:.0f} ms, past its switch at t = {t_switch:.2f} s"
            await fail(names, f"{head}: no certified replan in time ({late})")
            return True
        self.replans += 1
        self.switched("replan", full, names, now, t_switch, ms, cause=kind)
        ctx.say(f"replanned: {head}; certified in {ms:.0f} ms, switched at t = {t_switch:.2f} s")
        return True

    async def _plan_switches(
        self,
        mission_plan: Plan,
        t_switch: float,
        now: float,
        states: Callable[[float], Mapping[str, State]] | None,
    ) -> Replanned | None:
        """The replan job in the worker from ``t_switch``: a failed try, then a switch later (a
        local planner, other directions), as much later as a try takes; only instants that
        leave the plan half a second. None: the worker died."""
        ctx = self.ctx
        expected = self.last_duration or ctx.plan_seconds
        step = max(RETRY_STEP, RETRY_FACTOR * ctx.config.speed_factor * expected)
        switches = [t_switch + step * k for k in range(RETRIES + 1)]
        switches = [t for t in switches if t <= mission_plan.t_end - 0.5] or [t_switch]
        return await self.job(
            replan_job,
            ctx.mission,
            mission_plan,
            switches,
            states_at=states,
            ready_in=self._ready_in(switches),
            tracking_tolerance=ctx.tracking_tolerance,
            known_at=now,
        )

    def switched(
        self,
        kind: str,
        full: Plan,
        names: str,
        now: float,
        t_switch: float,
        ms: float,
        **extra: Any,
    ) -> None:
        """The stream switched to ``full`` at ``t_switch`` (mission time): it is the plan now,
        the world known at ``now``; logged as ``kind`` with the plan, for the report."""
        ctx = self.ctx
        ctx.plan, ctx.known_at = full, now
        self.switches.append(t_switch)
        ctx.log.write(
            kind,
            None,
            appeared=names,
            t_switch=t_switch,
            known_at=now,
            ok=True,
            ms=ms,
            plan=full.to_dict(),
            mission_start=ctx.mission_start,
            planner=self.worker.last_where,
            **extra,
        )
