"""The flight service behind ``gcs-bezier fly``: :mod:`.flight` (the fleet sequence and its
policies) composes :mod:`.preflight` (checks before arming, the tracking budget),
:mod:`.planning` (the certified climb, transition, mission and resume plans), :mod:`.fleet_ops`
(confirmed commands to the whole fleet: takeoff, offboard, arm, hold, land) and
:mod:`.monitor` (tracking, separation, links, modes, geofence), sharing one
:mod:`.context`; :mod:`.agent` (one drone), :mod:`.plans` (certified pieces joined in time),
:mod:`.config` (settings, outcomes and results, stages), :mod:`.status` (the live table),
:mod:`.log` (the JSON-lines flight log)."""

from .config import (
    DroneSummary,
    FlightConfig,
    FlightError,
    FlightResult,
    Outcome,
    Stage,
)
from .flight import FlightService, concat_plans, fly_mission
from .log import LOG_NAME, FlightLog, read_log

__all__ = [
    "LOG_NAME",
    "DroneSummary",
    "FlightConfig",
    "FlightError",
    "FlightLog",
    "FlightResult",
    "FlightService",
    "Outcome",
    "Stage",
    "concat_plans",
    "fly_mission",
    "read_log",
]
