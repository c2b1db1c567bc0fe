"""What every step of one flight shares: the mission and settings, the drones, the plan and
its stream, the tracking budget, the measured separation, and the abort (one event, one
reason, one outcome)."""

from __future__ import annotations

import asyncio
import math
from collections.abc import Callable

import numpy as np

from ..frames import FleetFrame
from ..link import Flavor
from ..mission import Mission
from ..plan import Plan
from ..streaming import SetpointStream
from .agent import DroneAgent
from .config import FlightConfig, Outcome, Say
from .log import FlightLog

__all__ = ["FlightContext"]


class FlightContext:
    """One flight's shared state; the steps (:mod:`.preflight`, :mod:`.planning`,
    :mod:`.fleet_ops`, :mod:`.monitor`) read and write it, :mod:`.flight` sequences them."""

    def __init__(self, mission: Mission, config: FlightConfig, say: Say, log: FlightLog) -> None:
        self.mission = mission
        self.config = config
        self.log = log
        self._print = say
        self.frame: FleetFrame | None = None
        self.agents: list[DroneAgent] = []
        self._by_id: dict[str, DroneAgent] = {}
        self.flavor: Flavor | None = None  # the fleet's autopilot flavor (after preflight)
        self.airborne_start = False  # every drone already flying (after preflight)
        self.tracking_tolerance: float | None = None  # e (after preflight)
        self.tracking_limit = float(config.max_tracking_error or math.inf)
        self.plan: Plan | None = None
        self.mission_start = 0.0  # plan time at which the mission's own plan begins
        #: mission time up to which obstacles are known (``appear_at``): 0 until a replan
        self.known_at = 0.0
        self.resumed = False  # the plan is a resumed flight's, on a restarted mission clock
        self.plan_seconds = 0.0  # wall s the mission's own plan took (a replan's first guess)
        self.stream: SetpointStream | None = None
        self.min_separation = math.inf
        self.safety_violation = False
        self.monitoring = False  # the mission clock runs: separation and tracking enforced
        self.abort = asyncio.Event()
        self.abort_reason = ""
        self.abort_outcome = Outcome.ABORTED
        self.note = ""  # the latest event line
        #: a drone measured off its plan beyond the drift threshold (``replan_drift`` of e):
        #: ``on_drift(drone, plan time, position, velocity)``, the replanner's (None: not)
        self.on_drift: Callable[[str, float, np.ndarray, np.ndarray], None] | None = None
        #: a drone's link is lost in flight (``on_lost(agent, silent sim s)``): True if it was
        #: released to its failsafe and the others fly on (``on_link_loss: replan``), False
        #: (or None here) if the fleet holds
        self.on_lost: Callable[[DroneAgent, float], bool] | None = None
        #: a drone released so is heard again, with fresh positions (``on_back(agent)``)
        self.on_back: Callable[[DroneAgent], None] | None = None

    # -- output ------------------------------------------------------------------------------
    def say(self, line: str) -> None:
        """One event line: printed (or shown by the live status) and logged."""
        self.note = line
        self._print(f"fly: {line}")
        self.log.write("event", text=line)

    # -- drones ------------------------------------------------------------------------------
    @property
    def fleet_frame(self) -> FleetFrame:
        """The fleet frame (set by the mission check, before anything connects)."""
        assert self.frame is not None, "the mission was not checked"
        return self.frame

    def agent(self, drone: str) -> DroneAgent:
        return self._by_id[drone]

    def add_agent(self, agent: DroneAgent) -> None:
        self.agents.append(agent)
        self._by_id = {a.id: a for a in self.agents}

    @property
    def autopilot_takeoff(self) -> bool:
        """The drones take off with the autopilot's own NAV_TAKEOFF (ArduPilot always; PX4
        unless ``px4_takeoff`` is "offboard"), then the plan starts from where they hover."""
        return self.flavor is Flavor.ARDUPILOT or self.config.px4_takeoff == "autopilot"

    # -- abort -------------------------------------------------------------------------------
    @property
    def aborted(self) -> bool:
        return self.abort.is_set()

    def request_abort(self, reason: str, outcome: Outcome = Outcome.ABORTED) -> None:
        """Stop the flight: the fleet holds (frozen setpoints, then hold mode), the sequence
        ends with ``outcome``. The first reason wins."""
        if self.abort.is_set():
            return
        self.abort_reason, self.abort_outcome = reason, outcome
        if self.stream is not None:
            self.stream.freeze_all()
        self.say(f"ABORT: {reason}; the fleet holds")
        self.abort.set()

    def clear_abort(self) -> None:
        """A new start after the policies dealt with the abort (resume)."""
        self.abort = asyncio.Event()
        self.abort_reason, self.abort_outcome = "", Outcome.ABORTED

    async def sleep_sim(self, sim_seconds: float) -> bool:
        """Sleep ``sim_seconds``; True if an abort came first."""
        try:
            # asyncio.timeout, not wait_for: Python 3.11's wait_for loses a cancellation (the
            # second Ctrl-C) that arrives together with the abort it is waiting for
            async with asyncio.timeout(self.config.wall(sim_seconds)):
                await self.abort.wait()
        except TimeoutError:
            return False
        return True
