"""The drones lost in flight and taken back, as the replanner keeps them (``on_link_loss:
replan``, :mod:`.link_loss`): a drone lost leaves the mission and the plan replanned (its
trajectory ends at the loss; it is "released"), its failsafe region (:mod:`.lost_region`) a
static obstacle; taken back after its link returns, it joins the mission again, replanned from
rest where it holds (:class:`RestStates`). :class:`LostDrones` edits the mission and the plan
for each; :class:`~.replanning.Replanner` replans."""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..mission import Obstacle, mission_to_dict, parse_mission
from ..plan import BezierSegment, Plan, Trajectory
from ..planner.replan import State, join, until
from .context import FlightContext
from .mission_edits import with_obstacles, with_trajectories, without_drones

__all__ = ["LostDrones", "RestStates"]


@dataclass(frozen=True)
class RestStates:
    """Drones at rest at their positions, whatever the switch instant (drones taken back after
    a loss); plain data, for the worker process."""

    positions: Mapping[str, tuple[float, float, float]]

    def __call__(self, t_switch: float) -> dict[str, State]:
        zero = np.zeros(3)
        return {d: (np.asarray(p, float), zero, zero) for d, p in self.positions.items()}


class LostDrones:
    """One flight's drones lost in flight and back: those released, the losses and returns
    not replanned for yet, and what a return gives back to the mission."""

    def __init__(self, ctx: FlightContext) -> None:
        self.ctx = ctx
        #: drones lost in flight, left to their failsafe (``on_link_loss: replan``): their
        #: trajectories end at the loss, the others are replanned around their regions
        self.released: set[str] = set()
        self.losses: dict[str, Obstacle] = {}  # lost, not replanned for yet: their regions
        self.returns: dict[str, tuple[float, float, float]] = {}  # back, at rest there
        self._removed: dict[str, dict[str, Any]] = {}  # their mission entries, and regions
        self._regions: dict[str, str] = {}
        self._order = [d.id for d in ctx.mission.drones]

    def lose(self, drone: str, region: Obstacle, now: float) -> bool:
        """``drone`` lost at mission time ``now``, ``region`` its failsafe region: False if
        nobody else would be left to fly."""
        flying = [d.id for d in self.ctx.mission.drones if d.id not in self.losses]
        if flying == [drone]:
            return False
        self.losses[drone] = region.model_copy(update={"appear_at": now})  # known from now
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
        plan = with_trajectories(
            ctx.plan, [held if t.id == drone else t for t in ctx.plan.trajectories]
        )
        # every drone streamed so far has the same trajectory in both: any instant will do
        if not ctx.stream.switch(plan, math.inf):
            return False
        ctx.plan = plan
        return True

    def returned(self, drone: str, position: np.ndarray) -> None:
        """``drone``, released, is back holding ``position``: to be replanned from there."""
        self.returns[drone] = (float(position[0]), float(position[1]), float(position[2]))

    def leave(self, now: float) -> tuple[str, str]:
        """The drones lost by now leave the plan (their trajectories end here: the plan keeps
        their history) and the mission; their failsafe regions become static obstacles known
        from ``now``. Their names, and what is said of them."""
        lost, self.losses = self.losses, {}
        ctx = self.ctx
        assert ctx.plan is not None
        self.released.update(lost)
        for d in mission_to_dict(ctx.mission)["drones"]:
            if d["id"] in lost:
                self._removed[d["id"]] = d
                self._regions[d["id"]] = lost[d["id"]].id
        cut = until(ctx.plan, ctx.mission_start + now)
        trajs = [cut.trajectory(tr.id) if tr.id in lost else tr for tr in ctx.plan.trajectories]
        ctx.plan = with_trajectories(ctx.plan, trajs)
        ctx.mission = with_obstacles(without_drones(ctx.mission, set(lost)), list(lost.values()))
        label = ", ".join(lost)
        return label, f"{label} lost at t = {now:.2f} s, its failsafe region an obstacle"

    def rejoin(self, now: float) -> tuple[str, str, RestStates]:
        """The drones taken back (holding where they are, in OFFBOARD) join the mission again
        without their regions. Their names, what is said of them, and their states (at rest
        there)."""
        back, self.returns = self.returns, {}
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
        return label, head, RestStates(back)

    def flying(self, plan: Plan) -> Plan:
        """``plan`` without the released drones: what is replanned and checked."""
        if not self.released:
            return plan
        return with_trajectories(
            plan, [tr for tr in plan.trajectories if tr.id not in self.released]
        )

    def joined(self, head: Plan, tail: Plan, t: float) -> Plan:
        """:func:`~gcs_bezier.planner.replan.join` of the flying drones, the released ones'
        trajectories (ended at their loss) kept as they are."""
        flown = join(self.flying(head), tail, t)
        if not self.released:
            return flown
        trajs = [
            tr if tr.id in self.released else flown.trajectory(tr.id) for tr in head.trajectories
        ]
        return with_trajectories(flown, trajs)
