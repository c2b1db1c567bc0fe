"""Flight-mode names and their HEARTBEAT / DO_SET_MODE encodings for both flavors.

PX4: ``custom_mode`` carries the main mode in bits 16-23 and the sub mode in bits 24-31
(``px4_custom_mode.h``).  ``base_mode`` is built the way PX4's HEARTBEAT stream builds it
from ``vehicle_control_mode``: CUSTOM_MODE_ENABLED always, SAFETY_ARMED when armed,
MANUAL_INPUT for the stick modes, STABILIZE when attitude control runs, and
AUTO | GUIDED | STABILIZE for the auto modes.  Offboard only sets STABILIZE once an offboard
setpoint has been received (PX4 derives the control flags from offboard_control_mode), so a
freshly booted vehicle switched to OFFBOARD reports 1 disarmed and 145 armed.

ArduPilot Copter: ``custom_mode`` is the mode number; ``base_mode`` is
CUSTOM_MODE_ENABLED | STABILIZE | MANUAL_INPUT, plus GUIDED in the modes that run the position
controller (armed or not, as recorded: GUIDED reads 89 disarmed, 217 armed) and SAFETY_ARMED
when armed (``GCS_MAVLINK_Copter::base_mode``).
"""

from __future__ import annotations

from pymavlink.dialects.v20 import common as mavlink

CUSTOM = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
ARMED_FLAG = mavlink.MAV_MODE_FLAG_SAFETY_ARMED
_AUTO_FLAGS = (
    mavlink.MAV_MODE_FLAG_AUTO_ENABLED
    | mavlink.MAV_MODE_FLAG_GUIDED_ENABLED
    | mavlink.MAV_MODE_FLAG_STABILIZE_ENABLED
)
_STAB = mavlink.MAV_MODE_FLAG_STABILIZE_ENABLED
_MANUAL = mavlink.MAV_MODE_FLAG_MANUAL_INPUT_ENABLED

# PX4 main modes and AUTO sub modes (px4_custom_mode.h)
PX4_MAIN_MANUAL = 1
PX4_MAIN_ALTCTL = 2
PX4_MAIN_POSCTL = 3
PX4_MAIN_AUTO = 4
PX4_MAIN_ACRO = 5
PX4_MAIN_OFFBOARD = 6
PX4_MAIN_STABILIZED = 7
PX4_SUB_TAKEOFF = 2
PX4_SUB_LOITER = 3
PX4_SUB_MISSION = 4
PX4_SUB_RTL = 5
PX4_SUB_LAND = 6

#: PX4 mode name -> (main mode, sub mode)
PX4_MODES: dict[str, tuple[int, int]] = {
    "MANUAL": (PX4_MAIN_MANUAL, 0),
    "ALTCTL": (PX4_MAIN_ALTCTL, 0),
    "POSCTL": (PX4_MAIN_POSCTL, 0),
    "AUTO.TAKEOFF": (PX4_MAIN_AUTO, PX4_SUB_TAKEOFF),
    "AUTO.LOITER": (PX4_MAIN_AUTO, PX4_SUB_LOITER),
    "AUTO.MISSION": (PX4_MAIN_AUTO, PX4_SUB_MISSION),
    "AUTO.RTL": (PX4_MAIN_AUTO, PX4_SUB_RTL),
    "AUTO.LAND": (PX4_MAIN_AUTO, PX4_SUB_LAND),
    "ACRO": (PX4_MAIN_ACRO, 0),
    "OFFBOARD": (PX4_MAIN_OFFBOARD, 0),
    "STABILIZED": (PX4_MAIN_STABILIZED, 0),
}
PX4_BOOT_MODE = "AUTO.LOITER"
#: PX4 modes that need stick input (no RC on a mock: switching there is rejected)
PX4_MANUAL_ONLY = frozenset({"MANUAL", "ACRO", "STABILIZED"})

#: ArduCopter mode number -> name (the subset the mock flies)
ARDUPILOT_MODES: dict[int, str] = {
    0: "STABILIZE",
    2: "ALT_HOLD",
    3: "AUTO",
    4: "GUIDED",
    5: "LOITER",
    6: "RTL",
    9: "LAND",
    16: "POSHOLD",
    17: "BRAKE",
    21: "SMART_RTL",
    27: "AUTO_RTL",
}
ARDUPILOT_NUMBERS: dict[str, int] = {v: k for k, v in ARDUPILOT_MODES.items()}
ARDUPILOT_BOOT_MODE = "STABILIZE"
_ARDUPILOT_POSITION_MODES = frozenset(
    {"AUTO", "GUIDED", "LOITER", "RTL", "LAND", "POSHOLD", "BRAKE", "SMART_RTL", "AUTO_RTL"}
)


def px4_custom_mode(name: str) -> int:
    """PX4 ``custom_mode`` word of a mode name."""
    main, sub = PX4_MODES[name]
    return (main << 16) | (sub << 24)


def px4_mode_from_custom(main: int, sub: int) -> str | None:
    """PX4 mode name for a (main, sub) pair as DO_SET_MODE gives it, None if unknown."""
    if main == PX4_MAIN_AUTO:
        if sub == 0:
            sub = PX4_SUB_MISSION  # PX4 treats AUTO without sub mode as mission
        for name, (m, s) in PX4_MODES.items():
            if m == PX4_MAIN_AUTO and s == sub:
                return name
        return None
    for name, (m, _s) in PX4_MODES.items():
        if m == main:
            return name
    return None


def px4_mode_from_custom_mode(custom_mode: int) -> str | None:
    """PX4 mode name of a full ``custom_mode`` word (SET_MODE message), None if unknown."""
    return px4_mode_from_custom((custom_mode >> 16) & 0xFF, (custom_mode >> 24) & 0xFF)


def px4_base_mode(name: str, armed: bool, offboard_setpoint_seen: bool) -> int:
    """PX4 HEARTBEAT ``base_mode`` for a mode."""
    base = CUSTOM | (ARMED_FLAG if armed else 0)
    main, _sub = PX4_MODES[name]
    if main == PX4_MAIN_AUTO:
        base |= _AUTO_FLAGS
    elif main == PX4_MAIN_OFFBOARD:
        if offboard_setpoint_seen:
            base |= _STAB
    elif main == PX4_MAIN_ACRO:
        base |= _MANUAL
    else:  # MANUAL, ALTCTL, POSCTL, STABILIZED: sticks plus attitude control
        base |= _MANUAL | _STAB
    return base


def ardupilot_custom_mode(name: str) -> int:
    """ArduCopter mode number of a mode name."""
    return ARDUPILOT_NUMBERS[name]


def ardupilot_base_mode(name: str, armed: bool) -> int:
    """ArduCopter HEARTBEAT ``base_mode`` for a mode."""
    base = CUSTOM | _STAB | _MANUAL
    if name in _ARDUPILOT_POSITION_MODES:
        base |= mavlink.MAV_MODE_FLAG_GUIDED_ENABLED  # recorded 89 disarmed, 217 armed
    if armed:
        base |= ARMED_FLAG
    return base
