"""Vehicle models of the mock autopilot, one per flavor, behind one interface.

``make_model(kind, params, seed=0, wind=None, noise=None)`` builds one:

* ``"ideal"``: :class:`~sitl_mock.model.ideal.Quadrotor`, the double integrator with a
  cascaded P / PD law (tracks almost perfectly; the original mock vehicle);
* ``"px4"``: :class:`~sitl_mock.model.px4.PX4Model`, PX4 v1.16 PositionControl in OFFBOARD
  with the takeoff ramp (``takeoff_state``);
* ``"ardupilot"``: :class:`~sitl_mock.model.ardupilot.ArduPilotModel`, ArduCopter 4.7
  GUIDED with AC_PosControl's jerk / accel-limited input shaping.

``wind``: None | (n, e, d) m/s | mapping of :class:`~sitl_mock.model.disturbance.Wind`
fields | a ``Wind``.  ``noise``: None/False | True (the flavor's estimator error) | mapping
of :class:`~sitl_mock.model.disturbance.EstimatorNoise` fields | an object with ``step(dt)``,
``pos_err`` and ``vel_err``.  Both are off by default and seeded by ``seed``; the ideal
model ignores them.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Protocol, runtime_checkable

from sitl_mock.model.ardupilot import ArduPilotModel
from sitl_mock.model.disturbance import EstimatorNoise, Wind, make_noise, make_wind
from sitl_mock.model.ideal import GRAVITY, NAN, Gains, Limits, Quadrotor, Target
from sitl_mock.model.px4 import PX4Model, TakeoffState

__all__ = [
    "GRAVITY",
    "KINDS",
    "NAN",
    "ArduPilotModel",
    "EstimatorNoise",
    "Gains",
    "Limits",
    "PX4Model",
    "Quadrotor",
    "TakeoffState",
    "Target",
    "VehicleModel",
    "Wind",
    "make_model",
]

KINDS = ("ideal", "px4", "ardupilot")


@runtime_checkable
class VehicleModel(Protocol):
    """What the autopilot needs of a vehicle model (TRUE state in pos / vel)."""

    pos: list[float]
    vel: list[float]
    on_ground: bool
    yaw: float
    yaw_rate: float
    acc_cmd: tuple[float, float, float]

    def reset(self, position: tuple[float, float, float] = (0.0, 0.0, 0.0)) -> None:
        """Put the vehicle at rest at ``position``."""

    def step(self, dt: float, target: Target | None, thrust: bool = True) -> None:
        """Advance by ``dt`` tracking ``target`` (None: hold velocity); thrust = armed."""

    def apply_params(self, params: Mapping[str, float]) -> None:
        """Read the flavor's gains / limits by their real parameter names."""

    def attitude(self) -> tuple[float, float, float]:
        """(roll, pitch, yaw) in rad."""

    def state(self) -> tuple[float, float, float, float, float, float]:
        """TRUE (n, e, d, vn, ve, vd)."""

    def estimate(self) -> tuple[float, float, float, float, float, float]:
        """Reported (n, e, d, vn, ve, vd): truth plus the estimator error."""


def make_model(
    kind: str,
    params: Mapping[str, float] | None = None,
    seed: int = 0,
    wind: object = None,
    noise: object = None,
) -> VehicleModel:
    """Build the vehicle model ``kind`` ("ideal" | "px4" | "ardupilot") with ``params``."""
    k = kind.lower()
    if k in ("arducopter", "apm"):
        k = "ardupilot"
    if k not in KINDS:
        raise ValueError(f"unknown vehicle model {kind!r} (one of {', '.join(KINDS)})")
    w = make_wind(wind, seed)
    n = make_noise(noise, seed, k)
    if k == "ideal":
        q = Quadrotor(seed=seed)
        if params:
            q.apply_params(params)
        return q
    if k == "px4":
        return PX4Model(params, wind=w, noise=n)
    return ArduPilotModel(params, wind=w, noise=n)
