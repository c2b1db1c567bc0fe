"""Replanning in flight for obstacles the mission says appear later (``appear_at``): each is
unknown until the mission clock reaches its instant; then the fleet is replanned from a
switch instant a little ahead (:func:`~gcs_bezier.planner.replan.replan`: C2 with the plan
flown, certified by the exact checker with R + 2e against the world known then), off the
event loop, and the setpoint stream switches to the joined plan exactly at that instant;
unless the plan flown, checked against that world, is still certified (an obstacle out of
everyone's way): then it is kept.
A replan that finds no certified plan, or is not ready before its switch instant, falls back
to braking (:func:`~gcs_bezier.planner.braking.braking_plan`): from the earliest switch instant
the same lead allows, every drone stops within v_max/a_max and holds, certified by the exact
checker against the world known then; the stream switches to it, and once every drone is at
rest in it the fleet holds (the flight ends as an abort, not an arrival). Braking that is not
certified either (or not ready in time) holds the fleet at once, as the plan flown is not
certified against the world any more.
A drone lost in flight (``on_link_loss: replan``, :mod:`.link_loss`) is replanned for the same
way: it leaves the mission and the plan replanned (its trajectory ends at the loss; it is
"released"), its failsafe region (:mod:`.lost_region`) becomes a static obstacle; taken back
after its link returns, it joins the mission again, replanned from rest where it holds.
"""

from __future__ import annotations

import asyncio
import contextlib
import functools
import math
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any, TypeVar

import numpy as np

from ..mission import Mission, Obstacle, mission_to_dict, parse_mission
from ..plan import BezierSegment, Plan, Trajectory
from ..planner.braking import BrakingResult, braking_plan
from ..planner.horizon import ends_at_goals, horizon_replan
from ..planner.replan import (
    ReplanResult,
    State,
    join,
    replan_first,
    since,
    still_certified,
    until,
)
from .context import FlightContext
from .worker import PlanningWorker, WorkerDied

__all__ = ["REPLAN_LEAD", "Replanner", "with_obstacles", "without_drones"]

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
BRAKE_SETTLE = 0.3  # sim s after the last drone is at rest in the braking plan: then hold
BRAKE_HOLD = 2.0  # sim s the braking plan holds the stops after that (the stream runs on)
DRIFT_QUIET = 1.0  # mission s after a drift replan before the same drone may trigger another
DIED = "the planning process died"
#: periods a receding-horizon piece holds the drones at rest past its end, waiting for the next
#: piece (``planner.horizon``): if none comes, the flight ends there, at rest, not arrived
HORIZON_HOLD = 10
WORKER_WAIT = 3.0  # wall s the rehearsal waits for the planning worker to be up


@dataclass(frozen=True)
class Drift:
    """A drone measured off its plan: at plan time ``t``, ``position`` and ``velocity``."""

    t: float
    position: np.ndarray
    velocity: np.ndarray


def drift_state(
    tr: Trajectory, drift: Drift, t_switch: float, v_max: np.ndarray, a_max: np.ndarray
) -> State:
    """The state a drone off its plan is replanned from at plan time ``t_switch``: its plan's
    state there, moved by the deviation measured at ``drift.t`` (position and velocity; the
    acceleration the plan's), as if the deviation held until the switch; the velocity and
    acceleration clipped to the limits per axis (a pushed drone may move faster than any plan
    may start: the vehicle is then commanded back within them)."""
    dp = drift.position - tr.position(drift.t)
    dv = drift.velocity - tr.velocity(drift.t)
    v = np.clip(tr.velocity(t_switch) + dv, -v_max, v_max)
    a = np.clip(tr.acceleration(t_switch), -a_max, a_max)
    return tr.position(t_switch) + dp, v, a


@dataclass(frozen=True)
class DriftStates:
    """Per mission switch instant, the states the drones off ``plan`` are replanned from
    (:func:`drift_state`); plain data, so that a replan in the worker process can take it."""

    plan: Plan
    drifts: Mapping[str, Drift]
    mission_start: float
    v_max: np.ndarray
    a_max: np.ndarray

    def __call__(self, t_switch: float) -> dict[str, State]:
        t = self.mission_start + t_switch
        return {
            d: drift_state(self.plan.trajectory(d), x, t, self.v_max, self.a_max)
            for d, x in self.drifts.items()
        }


@dataclass(frozen=True)
class RestStates:
    """Drones at rest at their positions, whatever the switch instant (drones taken back after
    a loss); plain data, for the worker process."""

    positions: Mapping[str, tuple[float, float, float]]

    def __call__(self, t_switch: float) -> dict[str, State]:
        zero = np.zeros(3)
        return {d: (np.asarray(p, float), zero, zero) for d, p in self.positions.items()}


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
    """A replan timed and thrown away (:meth:`Replanner._rehearse`)."""
    _replan_first(*args, **kwargs)


def _replan_first(mission: Mission, *args: Any, **kwargs: Any) -> ReplanResult:
    """:func:`~gcs_bezier.planner.replan.replan_first`; with ``planner.horizon`` every replan
    plans a horizon ahead (:func:`~gcs_bezier.planner.horizon.horizon_replan`), each piece
    held at rest :data:`HORIZON_HOLD` periods past its end for the next one."""
    cfg = mission.planner.horizon
    if cfg is not None:
        kwargs["planner"] = functools.partial(horizon_replan, hold=HORIZON_HOLD * cfg.period)
    return replan_first(mission, *args, **kwargs)


def braking_job(*args: Any, **kwargs: Any) -> BrakingResult:
    """:func:`~gcs_bezier.planner.braking.braking_plan` without the checker's report."""
    r = braking_plan(*args, **kwargs)
    r.report = None
    return r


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
        self.braked = False  # the stream switched to a braking plan
        self.replans = 0
        self.switches: list[float] = []  # mission times the stream switched plans at
        self._fed: list[Obstacle] = []
        self._drifts: dict[str, Drift] = {}
        self._quiet_until: dict[str, float] = {}  # mission time a drone may drift again
        #: drones lost in flight, left to their failsafe (``on_link_loss: replan``): their
        #: trajectories end at the loss, the others are replanned around their regions
        self.released: set[str] = set()
        self._lost: dict[str, Obstacle] = {}
        self._removed: dict[str, dict[str, Any]] = {}  # their mission entries, and regions
        self._regions: dict[str, str] = {}
        self._back: dict[str, tuple[float, float, float]] = {}  # back, at rest there
        self._order = [d.id for d in ctx.mission.drones]
        self.running = False  # run() is on: a loss can be replanned for
        #: planner.horizon: mission time of the next periodic replan (None: none, or the
        #: plan flown ends at the goals)
        self._next_horizon: float | None = None
        self._wake = asyncio.Event()

    def add(self, obstacles: list[Obstacle]) -> None:
        """New or moved obstacles, known from now (their ``appear_at``)."""
        self._fed.extend(obstacles)
        self._wake.set()

    def drifted(self, drone: str, t: float, position: np.ndarray, velocity: np.ndarray) -> None:
        """The monitor: ``drone`` measured ``position`` and ``velocity`` (fleet frame) at plan
        time ``t``, off its plan by more than the drift threshold: replanned from its measured
        state (once per :data:`DRIFT_QUIET` s of mission time per drone)."""
        now = self._mission_time()
        if now is None or now < 0.0 or t < self.ctx.mission_start:
            return  # the climb and the transition come before the mission: not replanned
        if drone in self._drifts or now < self._quiet_until.get(drone, -math.inf):
            return
        self._drifts[drone] = Drift(t, np.asarray(position, float), np.asarray(velocity, float))
        self._wake.set()

    def lost(self, drone: str, region: Obstacle) -> bool:
        """``drone``'s link is lost: replan the others around ``region`` (its failsafe region,
        :mod:`.lost_region`) without it. False when that cannot be done (no mission clock in
        the mission's own plan, the replanner not running, nobody left to fly): the caller
        holds the fleet instead."""
        now = self._mission_time()
        flying = [d.id for d in self.ctx.mission.drones if d.id not in self._lost]
        if not self.running or now is None or now < 0.0 or flying == [drone]:
            return False
        self._lost[drone] = region.model_copy(update={"appear_at": now})  # known from now
        self._wake.set()
        return True

    def hold_in_plan(self, drone: str, position: np.ndarray) -> bool:
        """A released ``drone`` heard again, at rest at ``position``: from the end of its
        trajectory (its loss) to the plan's end it holds there, in the plan streamed (what it
        is sent once it is taken back). False without a plan or stream."""
        ctx = self.ctx
        if ctx.plan is None or ctx.stream is None or drone not in self.released:
            return False
        tr = ctx.plan.trajectory(drone)
        last = tr.segments[-1]
        p = np.asarray(position, float).reshape(1, -1)
        stub = BezierSegment(tr.t_end, max(ctx.plan.t_end - tr.t_end, 1e-3),
                             np.repeat(p, last.degree + 1, axis=0))  # fmt: skip
        held = Trajectory(drone, [*tr.segments, stub])
        plan = _with_trajectories(
            ctx.plan, [held if t.id == drone else t for t in ctx.plan.trajectories]
        )
        # every drone streamed so far has the same trajectory in both: any instant will do
        if not ctx.stream.switch(plan, math.inf):
            return False
        ctx.plan = plan
        return True

    def back(self, drone: str, position: np.ndarray) -> None:
        """``drone``, released, is back under the ground's commands holding ``position``
        (:meth:`hold_in_plan`): replan it into the fleet, from there to its goal."""
        self._back[drone] = (float(position[0]), float(position[1]), float(position[2]))
        self._wake.set()

    def _mission_time(self) -> float | None:
        stream = self.ctx.stream
        t = stream.mission_time() if stream is not None else None
        return None if t is None else t - self.ctx.mission_start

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
            now = self._mission_time()
            if now is not None and self._lost:
                await self._replan_lost(now)
                continue
            if now is not None and self._back:
                await self._replan_back(now)
                continue
            due = [t for t in pending if now is not None and now >= t]
            if now is not None and (due or self._fed):
                pending = [t for t in pending if t not in due]
                names = [o.id for o in ctx.mission.obstacles if o.appear_at in due]
                fed, self._fed = self._fed, []
                if fed:
                    ctx.mission = with_obstacles(ctx.mission, fed)
                    names += [o.id for o in fed]
                label = ", ".join(dict.fromkeys(names))
                await self._replan(label, f"{label} appeared at t = {now:.2f} s", now)
                continue
            if now is not None and self._drifts:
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
        now = self._mission_time()
        if ctx.plan is None or now is None:
            return
        mission_plan = since(self._flying(ctx.plan), ctx.mission_start)
        t = max(now + 1.0, 0.5 * mission_plan.t_end)
        if t > mission_plan.t_end - 1.0:
            return
        await self.worker.wait_ready(WORKER_WAIT)
        started = time.monotonic()
        e = ctx.tracking_tolerance
        await self._job(
            rehearsal_job, ctx.mission, mission_plan, [t], tracking_tolerance=e, known_at=now
        )
        if not self.last_duration:  # a real replan that finished meanwhile knows better
            self.last_duration = time.monotonic() - started

    async def _job(self, fn: Callable[..., T], *args: Any, **kwargs: Any) -> T | None:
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
        ctx, now = self.ctx, self._mission_time()
        assert ctx.stream is not None and now is not None
        ahead = ctx.stream.max_lead + SWITCH_MARGIN
        return [ctx.config.wall(t - ahead - now) for t in switches]

    def _lead(self, expected: float) -> float:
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
        kept = await self._job(
            still_certified, ctx.mission, mission_plan, t_switch, known_at=now, tracking_tolerance=e
        )
        self.check_duration = time.monotonic() - started
        if kept:
            ms = 1000 * self.check_duration
            ctx.log.write(
                "replan", None, appeared=names, t_switch=t_switch, ok=True, kept=True, ms=ms
            )
            ctx.say(
                f"{head}: the plan flown stays certified (checked in {ms:.0f} ms), not replanned"
            )
            ctx.known_at = now
        return kept

    async def _replan_lost(self, now: float) -> None:
        """The drones lost by now leave the plan (their trajectories end here: the plan keeps
        their history) and the mission; their failsafe regions become static obstacles known
        from ``now``; the others are replanned around them (braking if no plan is certified;
        the fleet holds if it is too near the plan's end to replan)."""
        lost, self._lost = self._lost, {}
        ctx = self.ctx
        assert ctx.plan is not None
        self.released.update(lost)
        for d in mission_to_dict(ctx.mission)["drones"]:
            if d["id"] in lost:
                self._removed[d["id"]] = d
                self._regions[d["id"]] = lost[d["id"]].id
        cut = until(ctx.plan, ctx.mission_start + now)
        trajs = [cut.trajectory(tr.id) if tr.id in lost else tr for tr in ctx.plan.trajectories]
        ctx.plan = _with_trajectories(ctx.plan, trajs)
        ctx.mission = with_obstacles(without_drones(ctx.mission, set(lost)), list(lost.values()))
        label = ", ".join(lost)
        head = f"{label} lost at t = {now:.2f} s, its failsafe region an obstacle"
        if not await self._replan(label, head, now, kind="lost"):
            ctx.request_abort(f"{head}: too near the plan's end to replan")

    async def _replan_back(self, now: float) -> None:
        """The drones taken back (holding where they are, in OFFBOARD) join the mission again
        without their regions and are replanned from rest there to their goals, with the
        others as they fly (braking if no plan is certified)."""
        back, self._back = self._back, {}
        ctx = self.ctx
        data = mission_to_dict(ctx.mission)
        gone = {self._regions.pop(d, "") for d in back}
        data["obstacles"] = [o for o in data.get("obstacles", []) if o["id"] not in gone]
        data["drones"] += [self._removed.pop(d) for d in back if d in self._removed]
        data["drones"].sort(key=lambda d: self._order.index(d["id"]))
        ctx.mission = parse_mission(data, f"<{ctx.mission.name}>")
        self.released.difference_update(back)
        label = ", ".join(back)
        head = f"{label} back at t = {now:.2f} s, replanned from where it holds to its goal"
        if not await self._replan(label, head, now, RestStates(back), kind="back"):
            ctx.say(f"{head}: too near the plan's end; it holds where it is")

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

    def _flying(self, plan: Plan) -> Plan:
        """``plan`` without the released drones: what is replanned and checked."""
        if not self.released:
            return plan
        return _with_trajectories(
            plan, [tr for tr in plan.trajectories if tr.id not in self.released]
        )

    def _joined(self, head: Plan, tail: Plan, t: float) -> Plan:
        """:func:`~gcs_bezier.planner.replan.join` of the flying drones, the released ones'
        trajectories (ended at their loss) kept as they are."""
        flown = join(self._flying(head), tail, t)
        if not self.released:
            return flown
        trajs = [
            tr if tr.id in self.released else flown.trajectory(tr.id) for tr in head.trajectories
        ]
        return _with_trajectories(flown, trajs)

    async def _replan_drifts(self, now: float) -> None:
        """Replan the drones off their plans from their measured states (the others from
        their plans): a deviation measured at plan time ``t`` is carried to the switch
        instant (:func:`drift_state`)."""
        drifts, self._drifts = self._drifts, {}
        ctx = self.ctx
        assert ctx.plan is not None
        plan, start = ctx.plan, ctx.mission_start
        for d in drifts:
            self._quiet_until[d] = now + DRIFT_QUIET
        off = ", ".join(
            f"{d} {np.linalg.norm(x.position - plan.trajectory(d).position(x.t)):.2f} m"
            for d, x in drifts.items()
        )
        label = ", ".join(drifts)
        head = f"off their plans at t = {now:.2f} s: {off}"

        lim = ctx.mission.limits
        v_max, a_max = np.asarray(lim.v_max, float), np.asarray(lim.a_max, float)
        states = DriftStates(plan, drifts, start, v_max, a_max)
        await self._replan(label, head, now, states, kind="drifted")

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
        now = self._mission_time() or appear
        # the check whether the plan flown stays certified comes first, from the same lead
        t_switch = now + self._lead((self.last_duration or ctx.plan_seconds) + self.check_duration)
        mission_plan = since(self._flying(ctx.plan), ctx.mission_start)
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
        fail = self._keep_flying if periodic else self._brake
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
        full = self._joined(ctx.plan, tail, ctx.mission_start + t_switch)
        if not ctx.stream.switch(full, ctx.mission_start + t_switch):
            ctx.log.write("replan", None, appeared=names, t_switch=t_switch, ok=False, ms=ms)
            late = f"the replan took {ms:.0f} ms, past its switch at t = {t_switch:.2f} s"
            await fail(names, f"{head}: no certified replan in time ({late})")
            return True
        self.replans += 1
        self._switched("replan", full, names, now, t_switch, ms, cause=kind)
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
        return await self._job(
            replan_job,
            ctx.mission,
            mission_plan,
            switches,
            states_at=states,
            ready_in=self._ready_in(switches),
            tracking_tolerance=ctx.tracking_tolerance,
            known_at=now,
        )

    def _switched(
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

    async def _keep_flying(self, names: str, head: str) -> None:
        """A periodic horizon replan not found: the plan flown stays (certified, it stops the
        drones at rest); the next period tries again."""
        self.ctx.say(f"{head}; the plan flown is kept: it stops the drones at rest")

    async def _brake(self, names: str, head: str) -> None:
        """No certified replan in time (``head`` says why): switch to a certified braking plan
        at the earliest switch instant and hold once every drone is at rest in it; without
        one (not certified, past the plan's end, or too late for its switch), hold now."""
        ctx = self.ctx
        assert ctx.plan is not None and ctx.stream is not None
        now = self._mission_time() or 0.0
        mission_plan = since(self._flying(ctx.plan), ctx.mission_start)
        t_switch = now + self._lead(self.check_duration)
        if t_switch >= mission_plan.t_end:
            ctx.log.write("braking", None, appeared=names, t_switch=t_switch, ok=False)
            ctx.request_abort(f"{head}; no braking either: t = {t_switch:.2f} s is past the plan")
            return
        started = time.monotonic()
        result = await self._job(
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
        full = None if tail is None else self._joined(ctx.plan, tail, at)
        if full is None or not ctx.stream.switch(full, at):
            why = result.reason or f"ready after {ms:.0f} ms, past its switch t = {t_switch:.2f} s"
            ctx.log.write("braking", None, appeared=names, t_switch=t_switch, ok=False, why=why)
            what = "not certified" if full is None else "not in time"
            ctx.request_abort(f"{head}; braking {what} either ({why})")
            return
        self.braked = True
        stops = {s.drone: [float(x) for x in s.position] for s in result.stops}
        self._switched("braking", full, names, now, t_switch, ms, t_stop=result.t_stop, stops=stops)
        ctx.say(
            f"{head}: braking, certified in {ms:.0f} ms, switched at t = {t_switch:.2f} s, "
            f"stopping by t = {result.t_stop:.2f} s"
        )
        await self._hold_at_rest(head, result.t_stop)

    async def _hold_at_rest(self, head: str, t_stop: float) -> None:
        """Once every drone is at rest in the braking plan (``t_stop``, and ``BRAKE_SETTLE``
        more), the fleet holds: the flight ends as an abort, never as an arrival."""
        ctx = self.ctx
        while not ctx.aborted and (self._mission_time() or 0.0) < t_stop + BRAKE_SETTLE:
            await ctx.sleep_sim(POLL * ctx.config.speed_factor)
        ctx.request_abort(f"{head}; braked (certified): every drone at rest by t = {t_stop:.2f} s")


def without_drones(mission: Mission, drones: set[str]) -> Mission:
    """``mission`` without ``drones`` (lost in flight: no longer planned)."""
    data = mission_to_dict(mission)
    data["drones"] = [d for d in data["drones"] if d["id"] not in drones]
    return parse_mission(data, f"<{mission.name}>")


def _with_trajectories(plan: Plan, trajectories: list[Trajectory]) -> Plan:
    return Plan(plan.mission, plan.frame, plan.dims, trajectories, dict(plan.stats), plan.certified)


def with_obstacles(mission: Mission, obstacles: list[Obstacle]) -> Mission:
    """``mission`` with ``obstacles`` added, each replacing the one with its id."""
    data = mission_to_dict(mission)
    new = {o.id: o.model_dump(mode="json", exclude_none=True) for o in obstacles}
    kept = [o for o in data.get("obstacles", []) if o["id"] not in new]
    data["obstacles"] = kept + list(new.values())
    return parse_mission(data, f"<{mission.name}>")
