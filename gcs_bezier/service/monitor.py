"""Watching the fleet in flight. Where each LOCAL_POSITION_NED arrives: the drone's tracking
error against its plan at the instant it measured, and its distance to every other drone at
that instant (below R: a safety violation). Every :data:`~.preflight.MONITOR_PERIOD`: links,
modes and the geofence. Any of them makes the whole fleet hold
(:meth:`~.context.FlightContext.request_abort`), but a lost link that ``ctx.on_lost`` takes
(``on_link_loss: replan``): that drone is released, no longer watched, until it is heard again
(``ctx.on_back``).
"""

from __future__ import annotations

import asyncio
import math
import time

import numpy as np

from ..plan import min_pair_distance
from .agent import DroneAgent
from .config import Outcome, Stage
from .context import FlightContext
from .positions import PositionTable
from .preflight import MIN_POSITION_TIMEOUT, MONITOR_PERIOD, duplicate_id

__all__ = ["OVERLOAD_TIME", "Monitor"]

OVERLOAD_TIME = 1.0  # wall s of positions read late (a backlog, not one stall) before holding
LATE_POSITION = 1.0  # sim s after its measurement a position counts as read late
MIN_LATE_POSITION = 0.5  # wall s: a busy shared machine reads 0.3 s late at times


class Monitor:
    """The checks of one flight; :meth:`on_position` on the receive path, :meth:`run` as a
    task for the periodic ones."""

    def __init__(self, ctx: FlightContext) -> None:
        self.ctx = ctx
        self._positions: PositionTable | None = None

    # -- the receive path --------------------------------------------------------------------
    def on_position(self, a: DroneAgent) -> None:
        """Every LOCAL_POSITION_NED, where it arrives: tracking against the plan and the
        separation from the others at the instant it was measured."""
        recorded = self._record(a)
        if a.stage is Stage.FOLLOWING:
            self._measure_tracking(a)
        if self.ctx.monitoring:
            if not a.released:
                self._check_age(a)
            if recorded:
                self._check_separation(a)

    def _check_age(self, a: DroneAgent) -> None:
        """Positions read more than :data:`LATE_POSITION` late for longer than
        :data:`OVERLOAD_TIME` (a link whose delay grew, or a ground whose loop reads a
        backlog): the ground sees the fleet in the past, and a silent-link check on arrival
        times cannot see that. The fleet holds."""
        cfg = self.ctx.config
        measured = a.link.state.position_measured
        if measured is None:
            return
        now = time.monotonic()
        age = now - measured
        if age <= max(cfg.wall(LATE_POSITION), MIN_LATE_POSITION):
            a.late_since = None
            return
        if a.late_since is None:
            a.late_since = now
        elif now - a.late_since > OVERLOAD_TIME:
            a.set_stage(Stage.FAILED, f"positions read {age:.2f} s late")
            self.ctx.request_abort(
                f"{a.id}'s positions are read {age:.2f} s after it measured them, for "
                f"{now - a.late_since:.1f} s: the ground flies blind (a slow link, or an "
                "overloaded ground: fly fewer drones per ground)"
            )

    def _table(self) -> PositionTable:
        n = len(self.ctx.agents)
        if self._positions is None or len(self._positions.position) != n:
            self._positions = PositionTable(n)
        return self._positions

    def _record(self, a: DroneAgent) -> bool:
        """``a``'s latest sample into the fleet's table; False when it has none yet (or, for a
        drone released to its failsafe, none since its release)."""
        st = a.link.state
        p = a.fleet_position(self.ctx.fleet_frame)
        if p is None or (a.released and st.position_measured == a.released_sample):
            return False
        self._table().update(a.index, p, st.velocity, st.position_measured)
        return True

    def _check_separation(self, a: DroneAgent) -> None:
        """The distance from ``a`` (as it measured itself) to every other drone at that
        instant; below R: a safety violation, the fleet holds, the outcome says so."""
        ctx = self.ctx
        st = a.link.state
        if st.position_measured is None or len(ctx.agents) < 2:
            return
        near = self._table().nearest(a.index, st.position_measured, ctx.config.speed_factor)
        if near is None:
            return
        k, d = near
        ctx.min_separation = min(ctx.min_separation, d)
        r = float(ctx.mission.limits.safety_distance)
        if d < r and not ctx.safety_violation:
            ctx.safety_violation = True
            b = ctx.agents[k]
            why = f"safety violation: {a.id} and {b.id} measured {d:.2f} m apart < R = {r:g} m"
            ctx.log.write("safety", a.id, other=b.id, distance=d, safety_distance=r)
            ctx.request_abort(why, Outcome.SAFETY)

    def _measure_tracking(self, a: DroneAgent) -> None:
        """|measured - planned| at the instant the vehicle measured (its boot clock), once per
        LOCAL_POSITION_NED: not against the setpoint of now, which a late message would make
        look like the drone falling behind."""
        ctx = self.ctx
        st = a.link.state
        stream, plan = ctx.stream, ctx.plan
        if stream is None or plan is None or stream.paused or st.position_measured is None:
            return
        if st.position_measured == a.tracked_at:
            return
        a.tracked_at = st.position_measured
        t = stream.mission_time(st.position_measured)
        meas = a.fleet_position(ctx.fleet_frame)
        if t is None or meas is None or a.id in stream.frozen:
            return
        err = float(np.linalg.norm(meas - plan.trajectory(a.id).position(t)))
        a.tracking_error = err
        a.max_tracking_error = max(a.max_tracking_error, err)
        ctx.log.write("tracking", a.id, t_plan=t, error=err)
        limit = ctx.tracking_limit
        if err > limit and ctx.monitoring:
            a.set_stage(Stage.FAILED, f"tracking error {err:.2f} m > {limit:g} m")
            ctx.request_abort(f"{a.id}: tracking error {err:.2f} m > {limit:g} m")
            return
        drift, e = ctx.config.replan_drift, ctx.tracking_tolerance
        if ctx.on_drift is not None and drift and e and err > drift * e and ctx.monitoring:
            v = np.asarray(st.velocity if st.velocity is not None else (0.0, 0.0, 0.0), float)
            ctx.on_drift(a.id, t, meas, v)

    # -- operator takeover -------------------------------------------------------------------
    def operator_command(self, system_id: int, what: str) -> None:
        """A ground station alongside (link/forward.py) sent ``what`` to the vehicle of
        ``system_id``: that drone is the operator's from now on (:meth:`take_over`)."""
        for a in self.ctx.agents:
            if a.link.system_id == system_id and not a.hands_off:
                self.take_over(a, f"{what} from the ground station")

    def take_over(self, a: DroneAgent, why: str, abort: bool = True) -> None:
        """``a`` is no longer commanded (no setpoint, no hold, no land: stage "operator");
        the others hold (``abort``): the separation from a drone the service does not
        command cannot be certified."""
        if a.hands_off:
            return
        a.hands_off = True
        a.set_stage(Stage.OPERATOR, why)
        self.ctx.say(f"{a.id}: taken over by the operator ({why}): no longer commanded")
        if abort:
            self.ctx.request_abort(
                f"{a.id} taken over by the operator ({why}); not commanded any more"
            )

    # -- the periodic checks -----------------------------------------------------------------
    async def run(self) -> None:
        """Link loss, mode changes and the geofence of any drone make the fleet hold; the
        separation of the fleet moved to one instant is measured meanwhile."""
        ctx, cfg = self.ctx, self.ctx.config
        stale = max(cfg.wall(cfg.position_timeout), MIN_POSITION_TIMEOUT)
        woke = time.monotonic()
        grace_until = 0.0
        while True:
            await asyncio.sleep(MONITOR_PERIOD)
            now = time.monotonic()
            if now - woke > 2 * MONITOR_PERIOD:
                # this loop itself was stalled: what the sockets hold has not been read yet,
                # so silence proves nothing until a few more periods have passed
                grace_until = now + 3 * MONITOR_PERIOD
            woke = now
            self._measure_common(now)
            if not ctx.monitoring:
                continue
            for a in ctx.agents:
                why = self._drone_fault(a, now, stale if now >= grace_until else math.inf)
                if why:
                    ctx.request_abort(why)
            if ctx.aborted:
                ctx.monitoring = False

    def _measure_common(self, now: float) -> None:
        ctx = self.ctx
        recorded = [self._record(a) for a in ctx.agents]
        if not all(ok or a.released for a, ok in zip(ctx.agents, recorded, strict=True)):
            return
        rows = [i for i, ok in enumerate(recorded) if ok]  # released drones: once heard again
        if len(rows) < 2:
            return
        common = self._table().at(now, ctx.config.speed_factor)[rows]
        dmin = min_pair_distance(common[:, None, :])[0][0]
        ctx.min_separation = min(ctx.min_separation, float(dmin))

    def _release(self, a: DroneAgent, quiet: float) -> bool:
        """``on_link_loss: replan``: the loss of ``a`` (silent ``quiet`` wall s since its last
        position arrived; counted from when it was measured, if earlier) is handed to
        ``ctx.on_lost``; True if it took it (``a`` released: its row forgotten, the fleet
        flies on), False if the fleet must hold."""
        on_lost, measured = self.ctx.on_lost, a.link.state.position_measured
        if measured is not None:
            quiet = max(quiet, time.monotonic() - measured)
        if on_lost is None or not on_lost(a, quiet * self.ctx.config.speed_factor):
            return False
        self._table().forget(a.index)
        return True

    def _drone_fault(self, a: DroneAgent, now: float, stale: float) -> str:
        """Why ``a`` makes the fleet hold now ("" if it does not); its stage says so."""
        st = a.link.state
        quiet = now - st.position_time if st.position_time is not None else math.inf
        fence = self.ctx.mission.geofence
        if a.released:  # lost, left to its own failsafe: not the service's to watch
            heard = a.link.alive and quiet <= stale
            fresh = heard and st.position_measured != a.released_sample
            if fresh and self.ctx.on_back is not None and not a.rejoining:
                self.ctx.on_back(a)  # heard again: whether it is taken back is the policy's
            return ""
        if a.link.duplicate_peer is not None:
            a.set_stage(Stage.FAILED, f"duplicate system id {a.drone.system_id}")
            return f"{a.id}: {duplicate_id(a)}"
        if not a.link.alive:
            a.set_stage(Stage.LOST, f"no HEARTBEAT for {st.heartbeat_age():.1f} s")
            return "" if self._release(a, quiet) else f"{a.id}: link lost"
        if quiet > stale:
            # the drone's own offboard-loss failsafe (PX4 COM_OF_LOSS_T, 1 s) may stop it
            # before its HEARTBEAT times out: the others must not fly on meanwhile
            a.set_stage(Stage.LOST, f"no position for {quiet:.2f} s")
            return "" if self._release(a, quiet) else f"{a.id}: link lost (telemetry silent)"
        if a.hands_off:
            return ""  # the operator has it (take_over): not the service's to watch
        if st.mode != a.link.mode_spec("offboard").name or not st.armed:
            what = "disarmed" if not st.armed else f"mode {st.mode}"
            self.take_over(a, f"left offboard by itself: {what}", abort=False)
            return f"{a.id} left offboard ({what}): taken over; not forced back"
        p = a.fleet_position(self.ctx.fleet_frame)
        if fence is not None and p is not None and a.airborne and not fence.contains(p):
            where = np.round(p, 2).tolist()
            a.set_stage(Stage.FAILED, f"outside the geofence at {where}")
            return f"{a.id} measured outside the geofence at {where}"
        return ""
