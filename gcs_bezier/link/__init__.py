"""MAVLink link layer: one asyncio connection per drone (PX4 or ArduPilot).

Modules, one concern each: :mod:`.url` (connection URLs), :mod:`.transport` (UDP / TCP /
serial), :mod:`.hub` (one transport shared by the drones on one URL), :mod:`.connection`
(sender filtering, signing), :mod:`.peer` (the locked UDP address, duplicate system ids),
:mod:`.signing` (signature checks,
link ids, persisted timestamps), :mod:`.commands` (COMMAND_ACK
matching, retries), :mod:`.telemetry` (vehicle state, rates), :mod:`.flavor` (PX4 vs
ArduPilot modes), :mod:`.drone` (:class:`DroneLink`, what the flight service uses), :mod:`.fence`
(the geofence over the mission protocol), :mod:`.forward` (a ground station alongside:
QGroundControl), :mod:`.tlog` (``.tlog`` files of the links).

It knows nothing about plans or missions.
"""

from .commands import ActionResult, CommandResult
from .connection import MavConnection, parse_signing_key, read_signing_key_file
from .drone import (
    GROUND_COMPONENT_ID,
    GROUND_SYSTEM_ID,
    TYPE_MASK_PVA,
    TYPE_MASK_PVA_YAW,
    DroneLink,
)
from .errors import LinkError, LinkTimeout
from .fence import FenceError, FenceItem, clear_fence, download_fence, upload_fence
from .flavor import Flavor, ModeSpec, decode_mode, detect_flavor, mode_spec
from .forward import GroundForward, open_forwards
from .hub import LinkHub
from .telemetry import DEFAULT_RATES, TelemetryState
from .tlog import TLOG_NAME, TlogWriter
from .url import LinkURL, parse_url

__all__ = [
    "ActionResult",
    "CommandResult",
    "DEFAULT_RATES",
    "DroneLink",
    "FenceError",
    "FenceItem",
    "Flavor",
    "GROUND_COMPONENT_ID",
    "GROUND_SYSTEM_ID",
    "GroundForward",
    "LinkError",
    "LinkHub",
    "LinkTimeout",
    "LinkURL",
    "MavConnection",
    "ModeSpec",
    "TYPE_MASK_PVA",
    "TLOG_NAME",
    "TYPE_MASK_PVA_YAW",
    "TelemetryState",
    "TlogWriter",
    "clear_fence",
    "decode_mode",
    "detect_flavor",
    "download_fence",
    "mode_spec",
    "open_forwards",
    "parse_signing_key",
    "read_signing_key_file",
    "parse_url",
    "upload_fence",
]
