"""``on_link_loss: replan``: a drone whose link is lost in flight is released to its own
failsafe and the others fly on, replanned around where that failsafe can take it (its
failsafe region, :mod:`.lost_region`, from what preflight read of its setpoint-loss timeout
and, on PX4, its offboard-loss action).

The released drone is never commanded again by this flight (no setpoint, no hold, no land):
it is armed in the air without the ground's commands, and its own failsafe flies it, which
is the autopilot's job; the log says so. A loss the policy cannot take (before the mission's
own plan, the last drone flying, a PX4 whose loss action is a return to launch across the
fleet, no position measured) makes the fleet hold, as with ``on_link_loss: hold``.

A released drone heard again is taken back with ``on_link_return: resume`` (at rest in its
failsafe hold: its hold streamed, OFFBOARD / GUIDED, then replanned from there to its goal
with the others as they fly, :meth:`LinkLossPolicy.rejoin`); else it is left to its failsafe.
"""

from __future__ import annotations

import asyncio

import numpy as np

from ..link import Flavor
from . import fleet_ops
from .agent import DroneAgent
from .config import Stage
from .context import FlightContext
from .lost_region import FAILSAFE_LATENCY, FailsafeRegion, failsafe_region, region_obstacle
from .preflight import LOSS_ACTION_PARAM, SETPOINT_LOSS_PARAM
from .replanning import Replanner

__all__ = ["DEFAULT_SETPOINT_LOSS", "LinkLossPolicy", "loss_outcome"]

#: the autopilots' defaults, for a drone whose timeout could not be read (s)
DEFAULT_SETPOINT_LOSS = {Flavor.PX4: 1.0, Flavor.ARDUPILOT: 3.0}
REJOIN_STILL = 10.0  # sim s a drone heard again may take to come to rest before it is taken back
#: PX4 COM_OBL_RC_ACT values: 5 holds where it stops; 3 returns to launch (not bounded);
#: the others descend (Position / Altitude / Stabilized without RC), land or disarm
PX4_HOLD, PX4_RTL = 5, 3


def loss_outcome(a: DroneAgent) -> tuple[bool, str] | None:
    """Whether ``a``'s failsafe may bring it down (its region a vertical cylinder) and what
    it does, in words; None when it is not bounded (a return to launch)."""
    if a.link.flavor is Flavor.ARDUPILOT:
        # GUIDED stops about the advanced target after GUID_TIMEOUT; a GCS failsafe may land it
        return True, "GUIDED: stops after GUID_TIMEOUT, holds (its GCS failsafe may land it)"
    action = a.loss_action
    if action == PX4_RTL:
        return None
    if action == PX4_HOLD:
        return False, f"{LOSS_ACTION_PARAM} {action}: Hold where it stops"
    said = "not read" if action is None else str(action)
    return True, f"{LOSS_ACTION_PARAM} {said}: it descends or lands"


class LinkLossPolicy:
    """``ctx.on_lost`` and ``ctx.on_back`` for ``on_link_loss: replan`` (:meth:`on_lost`,
    :meth:`on_back`)."""

    def __init__(self, ctx: FlightContext, replanner: Replanner) -> None:
        self.ctx = ctx
        self.replanner = replanner
        self._heard: set[str] = set()  # released drones heard again (dealt with once)
        self._tasks: set[asyncio.Task[None]] = set()

    def region(self, a: DroneAgent, silent: float, may_land: bool) -> FailsafeRegion | None:
        """``a``'s failsafe region after ``silent`` sim s without its positions (None: no
        position measured)."""
        ctx = self.ctx
        p = a.fleet_position(ctx.fleet_frame)
        if p is None:
            return None
        v = np.asarray(a.link.state.velocity or (0.0, 0.0, 0.0), float)
        flavor = a.link.flavor or Flavor.PX4
        timeout = a.setpoint_loss_timeout
        if timeout is None:
            timeout = DEFAULT_SETPOINT_LOSS[flavor]
        fly = silent + timeout + FAILSAFE_LATENCY  # it may have had setpoints until now
        deceleration = float(min(ctx.mission.limits.a_max))
        margin = ctx.tracking_tolerance or 0.0
        acc = self.setpoint_acceleration(a)
        return failsafe_region(p, v, fly, deceleration, margin, may_land, acc)

    def setpoint_acceleration(self, a: DroneAgent) -> np.ndarray | None:
        """The acceleration of the last setpoint ``a`` had: its plan's where it was last
        measured, plus the stream's lead (ArduPilot advances its target with it)."""
        ctx, measured = self.ctx, a.link.state.position_measured
        if ctx.stream is None or ctx.plan is None or measured is None:
            return None
        t = ctx.stream.mission_time(measured)
        if t is None:
            return None
        tr = ctx.plan.trajectory(a.id)
        return tr.acceleration(min(t + ctx.stream.max_lead, tr.t_end))

    def on_lost(self, a: DroneAgent, silent: float) -> bool:
        """``a``'s link is lost (silent for ``silent`` sim s): True if it was released and the
        others are being replanned around its failsafe region, False if the fleet holds."""
        ctx = self.ctx
        outcome = loss_outcome(a)
        if outcome is None:
            ctx.say(
                f"{a.id}: its loss action is a return to launch ({LOSS_ACTION_PARAM} "
                f"{PX4_RTL}), which no region bounds: on_link_loss: replan cannot apply"
            )
            return False
        may_land, what = outcome
        region = self.region(a, silent, may_land)
        if region is None:
            return False
        r = float(ctx.mission.limits.safety_distance)
        obstacle = region_obstacle(region, f"lost-{a.id}", r)
        if not self.replanner.lost(a.id, obstacle):
            return False
        a.released = True
        a.released_sample = a.link.state.position_measured
        if ctx.stream is not None:
            ctx.stream.mute(a.id)  # not one more setpoint
        shape = "cylinder" if region.cylinder else "sphere"
        name = SETPOINT_LOSS_PARAM.get(a.link.flavor or Flavor.PX4, "timeout")
        ctx.say(
            f"{a.id}: link lost: released to its own failsafe ({what}; {name} "
            f"{a.setpoint_loss_timeout if a.setpoint_loss_timeout is not None else 'unread'}"
            "): armed in the air without the ground's commands, flown by its autopilot's "
            f"failsafe; not commanded again. The others fly on around its failsafe region, a "
            f"{shape} of {region.radius:.2f} m (+ R = {r:g} m) about "
            f"{[round(c, 2) for c in region.center]}"
        )
        ctx.log.write(
            "lost_region", a.id, shape=shape, center=list(region.center), radius=region.radius,
            keep_out=float(obstacle.radius), start=list(region.start), stop=list(region.stop),
            silent=silent,
        )  # fmt: skip
        return True

    def _mute(self, a: DroneAgent, muted: bool) -> None:
        if self.ctx.stream is not None:
            self.ctx.stream.mute(a.id, muted)

    def close(self) -> None:
        """The flight is over: a drone still being taken back is not any more."""
        for task in self._tasks:
            task.cancel()

    def on_back(self, a: DroneAgent) -> None:
        """``a``, released, is heard again with fresh positions: with ``on_link_return:
        resume`` it is taken back (:meth:`rejoin`, a task), else left in its failsafe; once."""
        if a.id in self._heard:
            return
        self._heard.add(a.id)
        ctx = self.ctx
        mode = a.link.state.mode or "?"
        if ctx.config.on_link_return != "resume":
            ctx.say(
                f"{a.id}: heard again (mode {mode}): left to its failsafe, not commanded "
                f"(on_link_return: {ctx.config.on_link_return}; resume takes it back)"
            )
            return
        task = asyncio.create_task(self.rejoin(a), name=f"rejoin-{a.id}")
        self._tasks.add(task)
        task.add_done_callback(self._tasks.discard)

    async def rejoin(self, a: DroneAgent) -> None:
        """Take ``a`` back: at rest and airborne in its failsafe hold, it is streamed a hold
        where it is (``start_hold``), switched to OFFBOARD (GUIDED), confirmed, watched again
        and replanned from there to its goal with the others as they fly. Whatever fails on
        the way leaves it in its failsafe (said)."""
        ctx = self.ctx
        ctx.say(f"{a.id}: heard again: taking it back into the fleet once it is at rest")
        moving = await fleet_ops.wait_still(ctx, [a], REJOIN_STILL)
        why = ""
        if ctx.aborted or not ctx.monitoring or not self.replanner.running:
            why = "the flight holds or its plan is over"
        elif moving or not a.airborne:
            why = "not airborne" if not a.airborne else "not at rest"
        p = a.fleet_position(ctx.fleet_frame)
        if not why and (p is None or not self.replanner.hold_in_plan(a.id, p)):
            why = "no plan to hold it in"
        if not why:
            assert p is not None
            ctx.say(f"{a.id}: at rest in {a.link.state.mode}: streaming its hold, then offboard")
            a.rejoining = True  # streamed its hold from the next tick
            self._mute(a, False)
            await asyncio.sleep(ctx.config.wall(ctx.config.start_hold))  # PX4: setpoints first
            res = await a.link.set_mode("offboard")
            why = "" if res.ok else f"offboard: {res.detail}"
        if why:
            a.rejoining = False
            self._mute(a, True)
            ctx.say(f"{a.id}: not taken back ({why}): left to its failsafe")
            return
        assert p is not None
        # under the ground's commands again: watched, held with the fleet if it holds
        a.released, a.rejoining = False, False
        a.set_stage(Stage.FOLLOWING, "back in the fleet, holding where it is until replanned")
        if not ctx.aborted:
            self.replanner.back(a.id, p)
