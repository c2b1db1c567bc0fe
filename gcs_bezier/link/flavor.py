"""Autopilot flavor (PX4 or ArduPilot Copter) from HEARTBEAT, and its flight-mode encodings.

PX4 packs its mode into HEARTBEAT ``custom_mode`` as main mode << 16 | sub mode << 24
(``px4_custom_mode.h``); DO_SET_MODE takes param1 = MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
param2 = main, param3 = sub.  ArduCopter's ``custom_mode`` is the mode number, the same number
goes to DO_SET_MODE param2.

Modes are asked for by a flavor-neutral name: ``offboard`` (PX4 OFFBOARD, ArduPilot GUIDED),
``guided`` (the same), ``hold`` (PX4 AUTO.LOITER, ArduPilot BRAKE), ``land``, ``rtl``,
``takeoff`` (PX4 only), ``position`` (PX4 POSCTL, ArduPilot POSHOLD), ``brake``,
``stabilize``, or by the flavor's own name (``"AUTO.LOITER"``, ``"BRAKE"``).
"""

from __future__ import annotations

import enum

from pymavlink.dialects.v20 import common as mavlink

__all__ = [
    "Flavor",
    "ModeSpec",
    "detect_flavor",
    "decode_mode",
    "mode_spec",
    "PX4_MODES",
    "ARDUPILOT_MODES",
]

CUSTOM_MODE_ENABLED = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
SAFETY_ARMED = mavlink.MAV_MODE_FLAG_SAFETY_ARMED


class Flavor(enum.Enum):
    """Which autopilot software talks on the link."""

    PX4 = "px4"
    ARDUPILOT = "ardupilot"
    GENERIC = "generic"


def detect_flavor(autopilot: int) -> Flavor:
    """Flavor from the HEARTBEAT ``autopilot`` field (MAV_AUTOPILOT)."""
    if autopilot == mavlink.MAV_AUTOPILOT_PX4:
        return Flavor.PX4
    if autopilot == mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA:
        return Flavor.ARDUPILOT
    return Flavor.GENERIC


#: PX4 mode name -> (main mode, sub mode)
PX4_MODES: dict[str, tuple[int, int]] = {
    "MANUAL": (1, 0),
    "ALTCTL": (2, 0),
    "POSCTL": (3, 0),
    "AUTO.READY": (4, 1),
    "AUTO.TAKEOFF": (4, 2),
    "AUTO.LOITER": (4, 3),
    "AUTO.MISSION": (4, 4),
    "AUTO.RTL": (4, 5),
    "AUTO.LAND": (4, 6),
    "AUTO.FOLLOW_TARGET": (4, 8),
    "AUTO.PRECLAND": (4, 9),
    "ACRO": (5, 0),
    "OFFBOARD": (6, 0),
    "STABILIZED": (7, 0),
}
_PX4_BY_CODE = {v: k for k, v in PX4_MODES.items()}

#: ArduCopter mode number -> name
ARDUPILOT_MODES: dict[int, str] = {
    0: "STABILIZE",
    1: "ACRO",
    2: "ALT_HOLD",
    3: "AUTO",
    4: "GUIDED",
    5: "LOITER",
    6: "RTL",
    7: "CIRCLE",
    9: "LAND",
    11: "DRIFT",
    13: "SPORT",
    14: "FLIP",
    15: "AUTOTUNE",
    16: "POSHOLD",
    17: "BRAKE",
    18: "THROW",
    19: "AVOID_ADSB",
    20: "GUIDED_NOGPS",
    21: "SMART_RTL",
    22: "FLOWHOLD",
    23: "FOLLOW",
    24: "ZIGZAG",
    25: "SYSTEMID",
    26: "AUTOROTATE",
    27: "AUTO_RTL",
}
_ARDUPILOT_NUMBERS = {v: k for k, v in ARDUPILOT_MODES.items()}

_GENERIC_PX4 = {
    "offboard": "OFFBOARD",
    "guided": "OFFBOARD",
    "hold": "AUTO.LOITER",
    "loiter": "AUTO.LOITER",
    "land": "AUTO.LAND",
    "rtl": "AUTO.RTL",
    "takeoff": "AUTO.TAKEOFF",
    "mission": "AUTO.MISSION",
    "position": "POSCTL",
    "altitude": "ALTCTL",
    "stabilize": "STABILIZED",
    "manual": "MANUAL",
}
_GENERIC_ARDUPILOT = {
    "offboard": "GUIDED",
    "guided": "GUIDED",
    # LOITER needs RC: without it the throttle reads 1000 and the copter sinks at 2.5 m/s to
    # the ground (recorded on ArduCopter 4.7 SITL); BRAKE stops and holds with no pilot
    "hold": "BRAKE",
    "loiter": "LOITER",
    "land": "LAND",
    "rtl": "RTL",
    "mission": "AUTO",
    "position": "POSHOLD",
    "altitude": "ALT_HOLD",
    "stabilize": "STABILIZE",
    "brake": "BRAKE",
}


class ModeSpec:
    """How to command a mode and how to recognise it in HEARTBEAT."""

    __slots__ = ("flavor", "name", "main", "sub")

    def __init__(self, flavor: Flavor, name: str, main: int, sub: int = 0) -> None:
        self.flavor = flavor
        self.name = name
        self.main = main
        self.sub = sub

    def command_params(self) -> tuple[float, float, float]:
        """DO_SET_MODE param1..3."""
        return float(CUSTOM_MODE_ENABLED), float(self.main), float(self.sub)

    def matches(self, base_mode: int, custom_mode: int) -> bool:
        """True when a HEARTBEAT's mode fields show this mode."""
        if not base_mode & CUSTOM_MODE_ENABLED:
            return False
        if self.flavor is Flavor.PX4:
            main = (custom_mode >> 16) & 0xFF
            sub = (custom_mode >> 24) & 0xFF
            return main == self.main and (self.main != 4 or sub == self.sub)
        return custom_mode == self.main

    def __repr__(self) -> str:
        return f"ModeSpec({self.flavor.value}, {self.name!r})"


def mode_spec(flavor: Flavor, name: str) -> ModeSpec:
    """The encoding of a mode name for a flavor; ValueError when the flavor has no such mode."""
    if flavor is Flavor.PX4:
        native = _GENERIC_PX4.get(name.lower(), name.upper())
        if native not in PX4_MODES:
            raise ValueError(f"PX4 has no mode {name!r}")
        main, sub = PX4_MODES[native]
        return ModeSpec(flavor, native, main, sub)
    if flavor is Flavor.ARDUPILOT:
        native = _GENERIC_ARDUPILOT.get(name.lower(), name.upper())
        if native not in _ARDUPILOT_NUMBERS:
            raise ValueError(f"ArduPilot Copter has no mode {name!r}")
        return ModeSpec(flavor, native, _ARDUPILOT_NUMBERS[native])
    raise ValueError(f"cannot set mode {name!r}: autopilot flavor unknown (no HEARTBEAT yet?)")


def decode_mode(flavor: Flavor, base_mode: int, custom_mode: int) -> str:
    """The flavor's name of a HEARTBEAT mode ("OFFBOARD", "GUIDED", "CUSTOM(0x...)")."""
    if base_mode & CUSTOM_MODE_ENABLED:
        if flavor is Flavor.PX4:
            main = (custom_mode >> 16) & 0xFF
            sub = (custom_mode >> 24) & 0xFF if main == 4 else 0
            name = _PX4_BY_CODE.get((main, sub))
            if name is not None:
                return name
        elif flavor is Flavor.ARDUPILOT:
            name = ARDUPILOT_MODES.get(custom_mode)
            if name is not None:
                return name
        return f"CUSTOM(0x{custom_mode:08x})"
    return f"BASE({base_mode})"
