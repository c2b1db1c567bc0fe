"""How far ahead of the mission clock each autopilot's setpoints are sent (lag compensation).

A vehicle that follows its position + velocity + acceleration setpoints ``tau`` seconds late
flies the plan ``tau`` late and strays ``|v| tau`` from it; the setpoints of the plan at
``t + tau`` (the plan is a Bézier curve: exact at every instant) make it fly the plan on time.
The leads are the best-fit lags of the recorded flights with type_mask 3072:

* PX4 v1.16 (SIH): horizontal 0.25-0.43 s (lines and circles, 1.9-4.5 m/s), vertical
  0.19-0.24 s; taken 0.30 s and 0.15 s, which on the mock's PX4 model cuts the maximum
  tracking error of a 10 m line in 5 s from 1.33 m to 0.31 m, of a 6 m diagonal climb in
  4 s from 1.40 m to 0.45 m (``scripts/bench_tracking.py``);
* ArduCopter 4.7: 0.02-0.09 s within its limits, where a lead only adds error: none.
"""

from __future__ import annotations

from ..link import Flavor

#: flavor -> the tracking budget e (m) a mission gets when it gives none: what the flavor's
#: recorded tracking allows at the examples' speeds (docs/benchmarks.md, "Tracking"; PX4 with
#: the lead: 0.35-0.43 m on the fitted model; ArduCopter within its limits: 0.21-0.25 m)
DEFAULT_TRACKING_TOLERANCE: dict[Flavor, float] = {Flavor.PX4: 0.6, Flavor.ARDUPILOT: 0.3}

#: flavor -> (horizontal, vertical) lead, seconds of plan time
SETPOINT_LEAD: dict[Flavor, tuple[float, float]] = {
    Flavor.PX4: (0.30, 0.15),
    Flavor.ARDUPILOT: (0.0, 0.0),
}


def setpoint_lead(flavor: Flavor) -> tuple[float, float]:
    """The (horizontal, vertical) lead of a flavor's setpoints (none for an unknown one)."""
    return SETPOINT_LEAD.get(flavor, (0.0, 0.0))
