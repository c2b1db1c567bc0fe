"""One behaviour class per autopilot flavor, chosen by the vehicle's flavor (as a ground
station tells PX4 from ArduPilot by HEARTBEAT.autopilot)."""

from __future__ import annotations

from typing import TYPE_CHECKING

from sitl_mock.behaviour.ardupilot import ArduPilotBehaviour
from sitl_mock.behaviour.base import Behaviour
from sitl_mock.behaviour.px4 import PX4Behaviour

if TYPE_CHECKING:  # pragma: no cover
    from sitl_mock.autopilot import Autopilot

__all__ = ["ArduPilotBehaviour", "Behaviour", "PX4Behaviour", "BEHAVIOURS", "make_behaviour"]

BEHAVIOURS: dict[str, type[Behaviour]] = {"px4": PX4Behaviour, "ardupilot": ArduPilotBehaviour}


def make_behaviour(ap: Autopilot) -> Behaviour:
    """The behaviour of ``ap.flavor``."""
    return BEHAVIOURS[ap.flavor](ap)
