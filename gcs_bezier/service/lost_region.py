"""Where a drone whose link was lost can be from now on: its *failsafe region*, as a static
obstacle the others are replanned around (``on_link_loss: replan``). Pure: no asyncio, no
MAVLink.

The model, after what the autopilots do when setpoints stop (PX4: the last setpoint is
flown for ``COM_OF_LOSS_T`` plus a latency, then the ``COM_OBL_RC_ACT`` action; ArduPilot:
the last setpoint advanced by its velocity and acceleration for ``GUID_TIMEOUT``, then a stop
about it):

1. from its last measured position ``p`` the drone flies on at its last measured velocity
   ``v``, with the acceleration ``a`` of its last setpoint (0 if not given), for
   ``fly_time``: the time the ground took to see the loss (it may have kept streaming until
   then) plus the setpoint-loss timeout plus the failsafe's latency, to
   ``q = p + v T + a T^2 / 2``, at velocity ``w = v + a T``;
2. then it brakes along ``w`` at ``deceleration`` (its limits), to the stop point
   ``s = q + w |w| / (2 deceleration)``;
3. then it holds there, or, if its failsafe may land it, comes down below that point.

That path is the arc of a parabola from ``p`` to ``q``, which stays within ``|a| T^2 / 8`` of
its chord, and the segment from ``q`` to ``s``: it lies in the ball about the centre of the
bounding box of ``p``, ``q``, ``s`` whose radius is the farthest of them plus ``|a| T^2 / 8``
plus ``margin`` (the drone's own deviation from the model: the tracking budget e). For a
drone that may land, the region is the infinite vertical cylinder built so from the
horizontal coordinates: a landing drone descends anywhere below its path.

The obstacle (:func:`region_obstacle`) keeps the *other* drones' centres ``R`` out of it:
a mission obstacle's ``radius`` is the keep-out radius of a drone's centre, margins included
(:class:`~gcs_bezier.mission.Obstacle`), so its radius is ``region radius + R``. The planner
and the checker add the others' tracking budget e themselves (:func:`~gcs_bezier.budget.
budgeted`: radius + e; R + 2e is for pairs of drones, not obstacles): a plan that far from
the centre keeps every other drone, flown within e of its plan, at least ``R`` from every
point of the region, and so from the lost drone as long as it stays in its region. It is a
model of the autopilot's failsafe, not a reachability bound: a drone that does something
else (a return to launch across the fleet, a wind stronger than it can brake against) leaves
it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..mission import Obstacle

__all__ = ["FAILSAFE_LATENCY", "FailsafeRegion", "failsafe_region", "region_obstacle"]

#: s between the setpoint-loss timeout and the failsafe taking over: PX4 v1.16 SITL recorded
#: 1.055-1.14 s after the last setpoint with COM_OF_LOSS_T 1 s (ArduPilot acts on the timeout)
FAILSAFE_LATENCY = 0.2


@dataclass(frozen=True)
class FailsafeRegion:
    """A ball (``cylinder`` False) or an infinite vertical cylinder (True, ``center``'s z
    ignored) of ``radius`` about ``center`` (fleet frame), with the path it bounds."""

    center: tuple[float, float, float]
    radius: float
    cylinder: bool
    start: tuple[float, float, float]  # the last measured position
    stop: tuple[float, float, float]  # where the model stops

    def contains(self, point: np.ndarray) -> bool:
        """Whether ``point`` lies in the region (the horizontal distance for a cylinder)."""
        d = np.asarray(point, float) - np.asarray(self.center, float)
        if self.cylinder:
            d = d[:2]
        return float(np.linalg.norm(d)) <= self.radius + 1e-9


def failsafe_region(
    position: np.ndarray,
    velocity: np.ndarray,
    fly_time: float,
    deceleration: float,
    margin: float,
    may_land: bool,
    acceleration: np.ndarray | None = None,
) -> FailsafeRegion:
    """The failsafe region of a drone last measured at ``position`` with ``velocity`` (fleet
    frame), its last setpoint's ``acceleration``: flown on for ``fly_time`` s, braked at
    ``deceleration`` m/s^2, held or landed (``may_land``), bounded with ``margin`` m to spare
    (module docstring)."""
    if not (fly_time >= 0.0 and math.isfinite(fly_time)):
        raise ValueError(f"fly_time must be a finite number >= 0, got {fly_time}")
    if not (deceleration > 0.0 and math.isfinite(deceleration)):
        raise ValueError(f"deceleration must be > 0, got {deceleration}")
    if not (margin >= 0.0 and math.isfinite(margin)):
        raise ValueError(f"margin must be a finite number >= 0, got {margin}")
    p = np.asarray(position, float).reshape(3)
    v = np.asarray(velocity, float).reshape(3)
    acc = np.zeros(3) if acceleration is None else np.asarray(acceleration, float).reshape(3)
    t = float(fly_time)
    q = p + v * t + 0.5 * acc * t * t
    w = v + acc * t
    stop = q + w * (float(np.linalg.norm(w)) / (2.0 * deceleration))
    k = 2 if may_land else 3
    points = np.stack([p, q, stop])[:, :k]
    mid = 0.5 * (points.min(axis=0) + points.max(axis=0))
    bow = float(np.linalg.norm(acc[:k])) * t * t / 8.0  # the parabola off its chord
    radius = float(np.max(np.linalg.norm(points - mid, axis=1))) + bow + margin
    center = (float(mid[0]), float(mid[1]), float(p[2] if may_land else mid[2]))
    return FailsafeRegion(center, radius, may_land, _tuple(p), _tuple(stop))


def region_obstacle(
    region: FailsafeRegion, obstacle_id: str, safety_distance: float, appear_at: float = 0.0
) -> Obstacle:
    """The static obstacle that keeps the others' centres ``safety_distance`` (R) out of
    ``region`` (the planner adds their e); known from mission time ``appear_at``."""
    center = region.center[:2] if region.cylinder else region.center  # a cylinder's is [x, y]
    return Obstacle(
        id=obstacle_id,
        type="cylinder" if region.cylinder else "sphere",
        center=center,
        radius=region.radius + float(safety_distance),
        appear_at=max(0.0, float(appear_at)),
    )


def _tuple(x: np.ndarray) -> tuple[float, float, float]:
    return float(x[0]), float(x[1]), float(x[2])
