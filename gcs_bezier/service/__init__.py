"""The flight service behind ``gcs-bezier fly``: :mod:`.flight` (the fleet sequence and its
policies) composes :mod:`.preflight` (checks before arming, the tracking budget),
:mod:`.planning` (the certified climb, transition, mission and resume plans), :mod:`.fleet_ops`
(confirmed commands to the whole fleet: takeoff, offboard, arm, hold, land) and
:mod:`.monitor` (tracking, separation, links, modes, geofence), sharing one
:mod:`.context`; :mod:`.agent` (one drone), :mod:`.plans` (certified pieces joined in time),
:mod:`.config` (settings, results, stages), :mod:`.status` (the live table), :mod:`.log` (the
JSON-lines flight log)."""

from .config import (
    EXIT_ABORTED,
    EXIT_INTERRUPTED,
    EXIT_NO_PLAN,
    EXIT_NOT_ARRIVED,
    EXIT_NOT_READY,
    EXIT_OK,
    EXIT_SAFETY,
    EXIT_USAGE,
    DroneSummary,
    FlightConfig,
    FlightError,
    FlightResult,
    Stage,
)
from .flight import FlightService, concat_plans, fly_mission
from .log import LOG_NAME, FlightLog, read_log

__all__ = [
    "EXIT_ABORTED",
    "EXIT_INTERRUPTED",
    "EXIT_NO_PLAN",
    "EXIT_NOT_ARRIVED",
    "EXIT_NOT_READY",
    "EXIT_SAFETY",
    "EXIT_OK",
    "EXIT_USAGE",
    "LOG_NAME",
    "DroneSummary",
    "FlightConfig",
    "FlightError",
    "FlightLog",
    "FlightResult",
    "FlightService",
    "Stage",
    "concat_plans",
    "fly_mission",
    "read_log",
]
