"""Settings, outcomes and stages of a flight: :class:`FlightConfig` (the mission file gives
the flight policy, the command line may override it), :class:`Outcome` (how a flight ends)
and :class:`FlightResult`, and :class:`Stage`, the per-drone state machine the log shows.

The service speaks in outcomes, never in exit statuses: the command line alone maps an
outcome to one (:data:`gcs_bezier.cli.OUTCOME_STATUSES`)."""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from enum import Enum, StrEnum
from pathlib import Path
from typing import Literal

from ..errors import GcsBezierError
from ..mission import Mission
from ..plan import Plan

__all__ = [
    "DroneSummary",
    "FlightConfig",
    "FlightError",
    "FlightResult",
    "Outcome",
    "Say",
    "Stage",
]

Say = Callable[[str], None]


class Outcome(Enum):
    """How a flight ends (:attr:`FlightResult.outcome`); its value is the words the summary
    says it in. Only :attr:`OK` is a success."""

    #: every drone arrived within arrival_tolerance (a dry run: its plan certified)
    OK = "ok"
    #: no certified plan for the fleet: nothing armed (planning again once airborne: the
    #: fleet holds)
    NO_PLAN = "no plan"
    #: the mission cannot be flown as written (no origin, 2-D, a bad or missing link URL, an
    #: unsupported policy): nothing connected
    UNUSABLE_MISSION = "unusable mission"
    #: a drone not ready or failing preflight, or a resource taken (a port): nothing armed
    NOT_READY = "not ready"
    #: stopped in flight (a lost link, a drone off its plan, a failed step): the fleet held,
    #: then hold, land or RTL as on_abort says
    ABORTED = "aborted"
    #: flown to the end, but a drone settled farther than arrival_tolerance from its goal
    NOT_ARRIVED = "not arrived"
    #: two drones were measured closer than R: a safety violation (the fleet held)
    SAFETY = "safety violation"
    #: the operator stopped it (Ctrl-C, SIGTERM, the browser view): the fleet held first
    INTERRUPTED = "interrupted"

    @property
    def result_line(self) -> str:
        """The summary's first line: ``result: OK``, else ``result: FAILED: `` and the words."""
        return "result: OK" if self is Outcome.OK else f"result: FAILED: {self.value}"


class Stage(StrEnum):
    """Where one drone is in the flight sequence."""

    CONNECTING = "connecting"
    READY = "ready"
    PREFLIGHT_OK = "preflight ok"
    PLANNED = "planned"
    STREAMING = "streaming start hold"
    OFFBOARD = "offboard"
    ARMED = "armed"
    FOLLOWING = "following"
    SETTLING = "settling at goal"
    ARRIVED = "arrived"
    NOT_ARRIVED = "not arrived"
    HOLDING = "holding"
    LANDING = "landing"
    RETURNING = "returning to launch"
    GUIDED = "guided"
    TAKEOFF = "taking off"
    AIRBORNE = "airborne"
    DONE = "done"
    FAILED = "failed"
    LOST = "link lost"
    OPERATOR = "operator"  # taken over (a mode the service did not command): not commanded


class FlightError(GcsBezierError):
    """The flight cannot go on; ``outcome`` is how it ends (:attr:`FlightResult.outcome`),
    the message one clear line."""

    def __init__(self, outcome: Outcome, message: str) -> None:
        super().__init__(message)
        self.outcome = outcome


@dataclass
class FlightConfig:
    """Settings of one flight. Those left ``None`` come from the mission file (its
    ``on_arrival``, ``on_abort``, ``on_link_return``, ``on_link_loss``, ``takeoff_altitude``,
    ``stream_rate_hz`` and ``max_tracking_error``): see :meth:`resolved`."""

    on_arrival: Literal["hold", "land"] | None = None
    #: what an abort or Ctrl-C ends with, once the fleet holds: stay, land where it is, or
    #: the autopilot's own return to launch (PX4 AUTO.RTL, ArduCopter RTL)
    on_abort: Literal["hold", "land", "rtl"] | None = None
    on_link_return: Literal["hold", "resume", "land"] | None = None
    #: a drone lost in flight: the others hold (then ``on_link_return``), or fly on,
    #: replanned around its failsafe region (service/lost_region.py)
    on_link_loss: Literal["hold", "replan"] | None = None
    takeoff_altitude: float | None = None  # m above each drone's ground (its local origin)
    rate_hz: float | None = None  # setpoints per sim second (wall rate = this * speed factor)
    max_tracking_error: float | None = None  # m; above it the fleet holds
    min_transit_altitude: float = 0.5  # m: the transition plan may not come lower than this
    max_origin_distance: float = 1000.0  # m between a drone's origin and the mission origin
    speed_factor: float = 1.0  # sim seconds per wall second (a sped-up mock)
    connect_timeout: float = 15.0  # wall s for HEARTBEAT, position and origin
    link_loss_timeout: float = 3.0  # wall s without HEARTBEAT during the flight
    position_timeout: float = 0.5  # sim s without LOCAL_POSITION_NED while following: lost
    link_return_timeout: float = 30.0  # sim s to wait for a lost link (resume / land policy)
    start_hold: float = 1.0  # sim s of start-hold setpoints before OFFBOARD and arming
    settle_time: float = 2.0  # sim s holding the goal before arrival errors are measured
    arrival_tolerance: float = 0.5  # m: farther from its goal after settling is "not arrived"
    abort_hold_time: float = 0.5  # sim s of frozen setpoints before the autopilot hold mode
    max_start_speed: float = 0.5  # m/s: a drone must be at rest to be planned from
    min_battery: float = 20.0  # % (when the drone reports it)
    land_timeout: float = 60.0  # sim s for every drone to land and disarm
    rtl_timeout: float = 300.0  # sim s for every drone to return to launch, land and disarm
    takeoff_timeout: float = 30.0  # sim s for every ArduPilot drone to reach takeoff altitude
    takeoff_tolerance: float = 0.2  # m below the takeoff altitude that counts as reached
    dry_run: bool = False  # connect, check, plan, print; arm nothing
    log_dir: str | Path | None = None
    #: this ground's MAVLink identity (not QGroundControl's 255 / 190: see link/forward.py)
    ground_system_id: int = 254
    ground_component_id: int = 190
    #: ground stations alongside (link URLs, link/forward.py): every vehicle's traffic to
    #: them, their frames to the vehicles; an operator's takeover is respected
    forward: tuple[str, ...] = ()
    #: with signing: re-sign a forwarded station's unsigned frames instead of refusing them
    forward_trust: bool = False
    signing_key: bytes | None = None  # 32-byte MAVLink 2 signing key (None: no signing)
    allow_unsigned: bool = False  # with a key: accept unsigned messages too
    lag_compensation: bool = True  # send setpoints ahead by the flavor's lag (service/lag.py)
    #: PX4's takeoff: "autopilot" (NAV_TAKEOFF, then the plan from where the drones hover) or
    #: "offboard" (a certified climb from the ground: PX4 leaves the ground 2.5-3.3 s after
    #: arming, while the plan's climb has begun, and strays up to 2.5 m from it)
    px4_takeoff: Literal["autopilot", "offboard"] = "autopilot"
    clamp_limits: bool = False  # plan within every drone's own limits instead of refusing
    #: the drones stand on level ground at the mission origin's altitude: each drone's ground
    #: is put at fleet z = 0 instead of trusting its origin altitude, which differs per boot
    #: (PX4 SITL: -1.7 to +0.4 m seen) and so offsets the drones' altitudes from each other
    level_ground: bool = False
    max_ground_spread: float = 0.5  # m of disagreement between grounds that preflight warns of
    #: HOST:PORT of a UDP endpoint taking JSON obstacle updates in flight (service/obstacle_feed)
    obstacle_feed: str | None = None
    #: traffic heard on the links as moving obstacles (service/traffic.py): ADSB_VEHICLE
    #: reports (keep-out radius ``traffic_radius``, m: manned aircraft) and MAVLink vehicles
    #: that are not the mission's (``traffic_drone_radius``, m: small drones)
    traffic: bool = True
    traffic_radius: float = 10.0
    traffic_drone_radius: float = 2.0
    #: a drone measured more than this share of e off its plan is replanned from its measured
    #: state (service/drift.py), before it reaches e and holds the fleet; None: never (the
    #: default: a drone off its plan has often used up the margin a certified replan needs)
    replan_drift: float | None = None
    #: HOST:PORT of the live view in a browser (gcs_bezier/web; loopback unless an address
    #: is given); ``http_control``: its hold all / land all buttons work (off: 403)
    http: str | None = None
    http_control: bool = False

    def __post_init__(self) -> None:
        if self.on_arrival not in (None, "hold", "land"):
            raise ValueError(f"on_arrival must be hold or land, got {self.on_arrival!r}")
        if self.on_abort not in (None, "hold", "land", "rtl"):
            raise ValueError(f"on_abort must be hold, land or rtl, got {self.on_abort!r}")
        if self.on_link_return not in (None, "hold", "resume", "land"):
            raise ValueError(
                f"on_link_return must be hold, resume or land, got {self.on_link_return!r}"
            )
        if self.on_link_loss not in (None, "hold", "replan"):
            raise ValueError(f"on_link_loss must be hold or replan, got {self.on_link_loss!r}")
        if self.px4_takeoff not in ("autopilot", "offboard"):
            raise ValueError(f"px4_takeoff must be autopilot or offboard, got {self.px4_takeoff!r}")
        if not (self.speed_factor > 0 and math.isfinite(self.speed_factor)):
            raise ValueError(f"speed factor must be > 0, got {self.speed_factor}")
        if self.replan_drift is not None and not 0.0 < self.replan_drift < 1.0:
            raise ValueError(
                f"replan_drift must be a share of e in (0, 1), got {self.replan_drift}"
            )
        for name in ("traffic_radius", "traffic_drone_radius"):
            if not (getattr(self, name) > 0 and math.isfinite(getattr(self, name))):
                raise ValueError(f"{name} must be > 0 m, got {getattr(self, name)}")
        for name in ("takeoff_altitude", "rate_hz", "max_tracking_error", "arrival_tolerance"):
            value = getattr(self, name)
            if value is not None and not (value > 0 and math.isfinite(value)):
                raise ValueError(f"{name} must be > 0, got {value}")
        for name in ("ground_system_id", "ground_component_id"):
            if not 1 <= getattr(self, name) <= 255:
                raise ValueError(f"{name} must be 1..255, got {getattr(self, name)}")
        if self.signing_key is not None and len(self.signing_key) != 32:
            raise ValueError(f"a signing key has 32 bytes, got {len(self.signing_key)}")

    def resolved(self, mission: Mission) -> FlightConfig:
        """A copy with every ``None`` taken from ``mission``."""
        return replace(
            self,
            on_arrival=self.on_arrival or mission.on_arrival,
            on_abort=self.on_abort or mission.on_abort,
            on_link_return=self.on_link_return or mission.on_link_return,
            on_link_loss=self.on_link_loss or mission.on_link_loss,
            takeoff_altitude=self.takeoff_altitude or float(mission.takeoff_altitude),
            rate_hz=self.rate_hz or float(mission.stream_rate_hz),
            max_tracking_error=self.max_tracking_error or float(mission.max_tracking_error),
        )

    def wall(self, sim_seconds: float) -> float:
        """Wall seconds of ``sim_seconds``."""
        return sim_seconds / self.speed_factor


@dataclass
class DroneSummary:
    """Per drone, at the end of a flight."""

    id: str
    stage: str
    arrival_error: float | None = None  # m, measured position vs goal after settling
    max_tracking_error: float = 0.0  # m, measured vs setpoint while following
    setpoints: int = 0


@dataclass
class FlightResult:
    """What :meth:`FlightService.run` returns."""

    outcome: Outcome
    reason: str = ""
    drones: dict[str, DroneSummary] = field(default_factory=dict)
    min_separation: float | None = None  # m, from telemetry (fleet frame)
    plan: Plan | None = None
    mission_start: float | None = None  # plan time at which the mission's own plan begins
    flight_time: float | None = None  # wall s from the clock start to the end
    tracking_tolerance: float | None = None  # the budget e the plans were certified with

    @property
    def ok(self) -> bool:
        """Whether the flight succeeded: every drone arrived (a dry run: a certified plan)."""
        return self.outcome is Outcome.OK

    def lines(self, safety_distance: float | None = None) -> list[str]:
        """Plain summary lines: :attr:`Outcome.result_line`, then :meth:`details`."""
        return [self.outcome.result_line, *self.details(safety_distance)]

    def details(self, safety_distance: float | None = None) -> list[str]:
        """The summary lines after the first: the reason, each drone, the min separation."""
        out = []
        if self.reason:
            out.append(f"reason: {self.reason}")
        for s in self.drones.values():
            if s.setpoints == 0:
                out.append(f"  {s.id}: {s.stage}, not flown")
                continue
            arr = "n/a" if s.arrival_error is None else f"{s.arrival_error:.3f} m"
            out.append(
                f"  {s.id}: {s.stage}, arrival error {arr}, max tracking error "
                f"{s.max_tracking_error:.3f} m, {s.setpoints} setpoints"
            )
        if self.min_separation is not None:
            r = f" (R = {safety_distance:g} m)" if safety_distance else ""
            out.append(f"min separation (telemetry): {self.min_separation:.3f} m{r}")
        return out
