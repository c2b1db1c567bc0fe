"""One mission drone in a flight: its link, its frame offset, its stage and what was measured
of it."""

from __future__ import annotations

from typing import Any

import numpy as np

from ..frames import DroneMap, FleetFrame
from ..link import DroneLink, Flavor
from .config import Say, Stage
from .log import FlightLog

__all__ = ["AIRBORNE_HEIGHT", "DroneAgent"]

AIRBORNE_HEIGHT = 0.3  # m above its local origin: airborne, for a vehicle without landed state
AIRBORNE_STATES = ("IN_AIR", "TAKEOFF", "LANDING")  # MAV_LANDED_STATE names


class DroneAgent:
    """One mission drone: its link, its frame offset and its stage."""

    def __init__(self, index: int, drone: Any, link: DroneLink, say: Say, log: FlightLog):
        self.index = index
        self.id: str = drone.id
        self.drone = drone
        self.link = link
        self.stage = Stage.CONNECTING
        self.origin: tuple[float, float, float] | None = None
        self.offset = np.zeros(3)  # the drone's LOCAL_NED origin in the fleet frame
        self.max_tracking_error = 0.0
        self.tracked_at: float | None = None  # position_measured of the last tracking sample
        self.tracking_error: float | None = None  # m, the latest sample
        self.late_since: float | None = None  # monotonic s since its positions are read late
        self.hands_off = False  # it left offboard by itself: never commanded again
        #: lost in flight and left to its own failsafe (``on_link_loss: replan``): out of the
        #: plan, not commanded, not watched; ``released_sample``: its last position's instant
        self.released = False
        self.released_sample: float | None = None
        #: released, heard again and being taken back (``on_link_return: resume``): streamed
        #: its hold, then OFFBOARD, then replanned to its goal with the others
        self.rejoining = False
        #: its setpoint-loss timeout (PX4 COM_OF_LOSS_T, ArduPilot GUID_TIMEOUT), s, and PX4's
        #: offboard-loss action (COM_OBL_RC_ACT), as read in preflight (None: not read)
        self.setpoint_loss_timeout: float | None = None
        self.loss_action: int | None = None
        self.arrival_error: float | None = None
        self._fleet_key: Any = None  # the position message converted last
        self._map: DroneMap | None = None
        self._fleet_pos: np.ndarray | None = None
        self._say = say
        self._log = log

    def set_stage(self, stage: Stage, detail: str = "") -> None:
        self.stage = stage
        self._say(f"{self.id}: {stage.value}" + (f" ({detail})" if detail else ""))
        self._log.write("state", self.id, stage=stage.value, detail=detail)

    @property
    def projection(self) -> str:
        """How the drone's autopilot converts lat/lon to its local frame ("px4" | "ardupilot")."""
        return "ardupilot" if self.link.flavor is Flavor.ARDUPILOT else "px4"

    @property
    def airborne(self) -> bool:
        """Armed and off the ground: EXTENDED_SYS_STATE's landed state where reported (taking
        off and landing count as airborne), else 0.3 m above its local origin."""
        s = self.link.state
        if not s.armed:
            return False
        if s.landed_state_name in AIRBORNE_STATES:
            return True
        if s.landed_state_name and s.landed_state_name != "UNDEFINED":
            return False
        return s.position is not None and s.position[2] < -AIRBORNE_HEIGHT

    def speed(self) -> float | None:
        """The measured speed (m/s), None before any velocity."""
        v = self.link.state.velocity
        return None if v is None else float(np.linalg.norm(v))

    @property
    def commandable(self) -> bool:
        """Heard, not lost, not taken over: the service may still command it (hold, land)."""
        return (
            self.link.alive
            and self.stage is not Stage.LOST
            and not self.hands_off
            and (not self.released or self.rejoining)
        )

    def frame_map(self, frame: FleetFrame) -> DroneMap | None:
        """Its local NED <-> the fleet frame (linearised where it flies, :class:`DroneMap`);
        None before its origin is known. Rebuilt when the origin or the frame changes."""
        if self.origin is None:
            return None
        m = self._map
        if m is None or m.frame is not frame or m.origin is not self.origin:
            m = self._map = DroneMap(frame, self.origin, self.projection)
        return m

    def fleet_position(self, frame: FleetFrame) -> np.ndarray | None:
        """The measured position in the fleet frame (None before any LOCAL_POSITION_NED),
        converted once per position message: every other drone's sample asks for it."""
        pos = self.link.state.position
        m = self.frame_map(frame)
        if pos is None or m is None:
            return None
        if pos is not self._fleet_key:
            self._fleet_key = pos
            self._fleet_pos = m.to_fleet(pos)
        return self._fleet_pos
