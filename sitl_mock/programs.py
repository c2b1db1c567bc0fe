"""Flight programs and their phases: what the vehicle is doing, whatever the mode is called.

A mode (PX4 "AUTO.LAND", ArduCopter "LAND", ...) runs one program; the flavor's behaviour
module maps its modes onto these.
"""

from __future__ import annotations

from enum import Enum


class Program(Enum):
    """What the position controller is given to track."""

    HOLD = "hold"  #: brake, then hold the position where the vehicle stopped
    SETPOINT = "setpoint"  #: the ground's setpoints (PX4 OFFBOARD, ArduCopter GUIDED)
    TAKEOFF = "takeoff"  #: PX4 AUTO.TAKEOFF: climb to the takeoff altitude, then AUTO.LOITER
    GUIDED_TAKEOFF = "guided_takeoff"  #: ArduCopter NAV_TAKEOFF in GUIDED: spool-up, climb
    LAND = "land"  #: descend at the land speed and disarm on the ground
    RTL = "rtl"  #: climb, return home, land (phases in RtlPhase)
    DESCEND = "descend"  #: a mode that needs RC flown without it: hold x/y, sink to the ground


class RtlPhase(Enum):
    """Phases of the return-to-launch program."""

    CLIMB = "climb"
    RETURN = "return"
    LAND = "land"


#: programs that end on the ground (the landed state reads LANDING while they descend)
DESCENDING = frozenset({Program.LAND, Program.DESCEND})
