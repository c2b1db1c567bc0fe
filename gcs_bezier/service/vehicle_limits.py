"""Preflight: the mission's kinematic limits against each vehicle's own parameters.

A plan faster or harder than the vehicle's configured envelope is not flown as planned:
PX4 saturates the velocity setpoint and the tilt, ArduCopter's shaper falls behind and
overshoots. :func:`read_vehicle_limits` reads the parameters of one drone (concurrently,
bounded in time), :func:`check_limits` compares them with ``mission.limits`` (pure: one line
per problem, the service refuses the mission on any), :func:`clamped` lowers the mission's
per-axis limits until every drone can fly them (``--clamp-limits``).

Parameters (SI after conversion; ``enforced`` ones are compared with the mission):

============  =====================  ===========================================  ========
quantity      PX4 v1.16              ArduCopter 4.7                               enforced
============  =====================  ===========================================  ========
vel_xy        MPC_XY_VEL_MAX m/s     WPNAV_SPEED cm/s                             yes
vel_up        MPC_Z_VEL_MAX_UP m/s   WPNAV_SPEED_UP cm/s                          yes
vel_down      MPC_Z_VEL_MAX_DN m/s   WPNAV_SPEED_DN cm/s (sign ignored)           yes
acc_xy        MPC_ACC_HOR_MAX m/s^2  WPNAV_ACCEL cm/s^2                           yes
acc_up        MPC_ACC_UP_MAX m/s^2   WPNAV_ACCEL_Z cm/s^2                         yes
acc_down      MPC_ACC_DOWN_MAX m/s^2 WPNAV_ACCEL_Z cm/s^2                         yes
tilt          MPC_TILTMAX_AIR deg    ANGLE_MAX centidegrees                       yes
acc_xy_auto   MPC_ACC_HOR m/s^2      -                                            no
jerk_xy       -                      PSC_JERK_XY m/s^3                            see below
jerk_z        -                      PSC_JERK_Z m/s^3                             see below
============  =====================  ===========================================  ========

A tilt limit ``T`` bounds the horizontal acceleration: ``|a_xy| <= g tan(T)`` (PX4
``PositionControl::_accelerationControl`` tilts body z from ``(-ax, -ay, g)``, with
MPC_ACC_DECOUPLE 1, the default, and ``ControlMath::limitTilt``; ArduCopter
``AC_PosControl::update_NE_controller`` limits the acceleration target to
``angle_rad_to_accel_mss(ANGLE_MAX)``).

What the sources say (PX4 v1.16 ``src/modules/mc_pos_control``, ArduCopter 4.7
``mode_guided.cpp``, ``AC_PosControl.cpp``, ``AP_Math/control.cpp``):

* PX4 OFFBOARD: SET_POSITION_TARGET_LOCAL_NED becomes a ``trajectory_setpoint`` that
  ``MulticopterPositionControl::Run`` feeds to ``PositionControl`` with no flight task or
  smoothing; it sets ``setVelocityLimits(MPC_XY_VEL_MAX, MPC_Z_VEL_MAX_UP, MPC_Z_VEL_MAX_DN)``
  (offboard overrides the constraints with these two) and ``setTiltLimit(MPC_TILTMAX_AIR)``.
  So velocity and tilt are hard saturations. No acceleration parameter is applied in
  OFFBOARD: MPC_ACC_HOR, MPC_ACC_UP_MAX and MPC_ACC_DOWN_MAX go to ``GotoControl`` and the
  auto flight tasks, MPC_ACC_HOR_MAX to the manual / position flight tasks. MPC_ACC_HOR
  (auto modes) is reported, not enforced; MPC_ACC_HOR_MAX, the vehicle's maximum horizontal
  acceleration, and MPC_ACC_UP_MAX / MPC_ACC_DOWN_MAX are enforced as the configured
  envelope (a policy, not a saturation of the controller). MPC_JERK_* are flight task
  parameters, unused in OFFBOARD.
* ArduCopter GUIDED (``posvelaccel_control_run``): ``pva_control_start`` sets the shaper's
  limits to WPNAV_SPEED / WPNAV_ACCEL and WPNAV_SPEED_UP / WPNAV_SPEED_DN / WPNAV_ACCEL_Z;
  ``input_pos_vel_accel_NE_cm(..., limit_output=false)`` then bounds the shaper's
  *correction* by them and adds the target's velocity and acceleration unclipped, so a plan
  beyond them still gets flown, but with no correction authority left (enforced, as the
  configured envelope). ``shape_accel`` / ``shape_accel_xy`` limit the rate of change of the
  total shaped acceleration (feed-forward included) to PSC_JERK_XY / PSC_JERK_Z: a hard
  limit (``set_max_speed_accel_NE_cm`` may lower it further from the ATC rate limits). The
  mission has no jerk bound, so they are only checked when :func:`check_limits` is given
  the plan's peak jerk (``jerk=``); otherwise they are reported in :class:`VehicleLimits`.

Mapping of the mission's per-axis bounds (``limits.v_max``, ``limits.a_max``, NED):

* horizontal: ``hypot(x, y)`` of the bound against the horizontal limit, since a plan may
  use both axes at their bound at once (``v_max`` against vel_xy; ``a_max`` against acc_xy
  and against ``g tan(tilt)``);
* vertical (3-D only): the z bound against both the up and the down limit;
* a 1-tuple (a :class:`~gcs_bezier.mission.Limits` built on its own from a scalar) applies to
  the three axes; a 2-D mission's vertical is not checked.

A parameter that could not be read, or read as a value that is not a positive finite number,
is a problem line of its own ("could not be read"), never taken as "ok".
"""

from __future__ import annotations

import asyncio
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Protocol

from ..link.errors import LinkError, LinkTimeout
from ..link.flavor import Flavor
from ..mission import Limits

__all__ = [
    "GRAVITY",
    "PARAMS",
    "ParamReader",
    "VehicleLimit",
    "VehicleLimits",
    "check_limits",
    "clamped",
    "read_vehicle_limits",
    "vehicle_limits_from_values",
]

GRAVITY = 9.80665  # m/s^2 (PX4 CONSTANTS_ONE_G, ArduPilot GRAVITY_MSS)
REL_TOL = 1e-6  # parameters are float32: 0.7 is read as 0.69999999


@dataclass(frozen=True)
class _ParamSpec:
    key: str  # quantity (see the module table)
    name: str  # parameter name
    scale: float  # SI value = scale * raw (abs for WPNAV_SPEED_DN)
    unit: str  # SI unit of the value
    raw_unit: str  # unit of the parameter as stored
    enforced: bool


_CM = 0.01
#: the parameters read for each flavor, in the order of the module table
PARAMS: dict[Flavor, tuple[_ParamSpec, ...]] = {
    Flavor.PX4: (
        _ParamSpec("vel_xy", "MPC_XY_VEL_MAX", 1.0, "m/s", "m/s", True),
        _ParamSpec("vel_up", "MPC_Z_VEL_MAX_UP", 1.0, "m/s", "m/s", True),
        _ParamSpec("vel_down", "MPC_Z_VEL_MAX_DN", 1.0, "m/s", "m/s", True),
        _ParamSpec("acc_xy", "MPC_ACC_HOR_MAX", 1.0, "m/s^2", "m/s^2", True),
        _ParamSpec("acc_up", "MPC_ACC_UP_MAX", 1.0, "m/s^2", "m/s^2", True),
        _ParamSpec("acc_down", "MPC_ACC_DOWN_MAX", 1.0, "m/s^2", "m/s^2", True),
        _ParamSpec("tilt", "MPC_TILTMAX_AIR", 1.0, "deg", "deg", True),
        _ParamSpec("acc_xy_auto", "MPC_ACC_HOR", 1.0, "m/s^2", "m/s^2", False),
    ),
    Flavor.ARDUPILOT: (
        _ParamSpec("vel_xy", "WPNAV_SPEED", _CM, "m/s", "cm/s", True),
        _ParamSpec("vel_up", "WPNAV_SPEED_UP", _CM, "m/s", "cm/s", True),
        _ParamSpec("vel_down", "WPNAV_SPEED_DN", _CM, "m/s", "cm/s", True),
        _ParamSpec("acc_xy", "WPNAV_ACCEL", _CM, "m/s^2", "cm/s^2", True),
        _ParamSpec("acc_up", "WPNAV_ACCEL_Z", _CM, "m/s^2", "cm/s^2", True),
        _ParamSpec("acc_down", "WPNAV_ACCEL_Z", _CM, "m/s^2", "cm/s^2", True),
        _ParamSpec("tilt", "ANGLE_MAX", _CM, "deg", "cdeg", True),
        _ParamSpec("jerk_xy", "PSC_JERK_XY", 1.0, "m/s^3", "m/s^3", False),
        _ParamSpec("jerk_z", "PSC_JERK_Z", 1.0, "m/s^3", "m/s^3", False),
    ),
}


class ParamReader(Protocol):
    """What :func:`read_vehicle_limits` needs: :class:`~gcs_bezier.link.DroneLink` fits."""

    @property
    def flavor(self) -> Flavor: ...

    async def read_param(self, name: str, timeout: float = 1.0, retries: int = 2) -> float: ...


@dataclass(frozen=True)
class VehicleLimit:
    """One limit of a vehicle: ``value`` in SI units (m/s, m/s^2, deg, m/s^3), ``raw`` as
    the parameter holds it, or ``error`` (and both None) when it could not be read."""

    key: str
    param: str
    value: float | None
    raw: float | None
    unit: str
    raw_unit: str
    enforced: bool
    error: str | None = None

    @property
    def ok(self) -> bool:
        """Read, and a positive finite number."""
        return self.error is None and self.value is not None

    def describe(self) -> str:
        """``MPC_XY_VEL_MAX 5 m/s`` or ``WPNAV_SPEED 5 m/s (500 cm/s)``."""
        if self.value is None:
            return f"{self.param} ({self.error})"
        text = f"{self.param} {_num(self.value)} {self.unit}"
        if self.raw is not None and self.raw_unit != self.unit:
            text += f" ({_num(self.raw)} {self.raw_unit})"
        return text


@dataclass(frozen=True)
class VehicleLimits:
    """The limits of one vehicle, by quantity (``vel_xy``, ``tilt``, ... see the module)."""

    flavor: Flavor
    limits: Mapping[str, VehicleLimit]

    def __getitem__(self, key: str) -> VehicleLimit:
        return self.limits[key]

    def get(self, key: str) -> VehicleLimit | None:
        """The limit for ``key``, None when the flavor has none."""
        return self.limits.get(key)

    @property
    def tilt_acc(self) -> float | None:
        """``g tan(tilt)``: the horizontal acceleration the tilt limit allows (m/s^2)."""
        t = self.limits.get("tilt")
        if t is None or not t.ok or t.value is None:
            return None
        return GRAVITY * math.tan(math.radians(min(t.value, 89.9)))

    @property
    def problems(self) -> list[str]:
        """One line per parameter that could not be read (enforced or not)."""
        return [f"{lim.param} could not be read: {lim.error}" for lim in self._unread()]

    def _unread(self) -> list[VehicleLimit]:
        seen: set[str] = set()
        out = []
        for lim in self.limits.values():
            if not lim.ok and lim.param not in seen:
                seen.add(lim.param)
                out.append(lim)
        return out

    def lines(self) -> list[str]:
        """Human summary, one line per quantity."""
        out = []
        for key, lim in self.limits.items():
            mark = "" if lim.enforced else " (reported)"
            out.append(f"{key}: {lim.describe()}{mark}")
        acc = self.tilt_acc
        if acc is not None:
            out.append(f"tilt as acceleration: g tan(tilt) = {_num(acc)} m/s^2")
        return out


def _num(x: float) -> str:
    """A compact number: 7.07, 5, 1.5, 0.005."""
    if x != 0 and abs(x) < 0.1:
        return f"{x:.3g}"
    return f"{x:.2f}".rstrip("0").rstrip(".")


def _flavor(flavor: Flavor | str) -> Flavor:
    return flavor if isinstance(flavor, Flavor) else Flavor(str(flavor).lower())


def _limit(spec: _ParamSpec, raw: float | None, error: str | None) -> VehicleLimit:
    if error is None and raw is not None:
        value = abs(raw) * spec.scale if spec.key == "vel_down" else raw * spec.scale
        if math.isfinite(value) and value > 0:
            return VehicleLimit(
                spec.key, spec.name, value, raw, spec.unit, spec.raw_unit, spec.enforced
            )
        error = f"read as {raw:g}, not a usable limit"
    return VehicleLimit(
        spec.key, spec.name, None, None, spec.unit, spec.raw_unit, spec.enforced, error
    )


def vehicle_limits_from_values(
    flavor: Flavor | str, values: Mapping[str, float], errors: Mapping[str, str] | None = None
) -> VehicleLimits:
    """:class:`VehicleLimits` from parameter values by name (raw units, as the vehicle holds
    them); a name missing from ``values`` is "not read" (with ``errors[name]`` if given)."""
    fl = _flavor(flavor)
    errors = errors or {}
    out: dict[str, VehicleLimit] = {}
    for spec in PARAMS.get(fl, ()):
        if spec.name in values:
            out[spec.key] = _limit(spec, float(values[spec.name]), None)
        else:
            out[spec.key] = _limit(spec, None, errors.get(spec.name, "not read"))
    return VehicleLimits(fl, out)


async def read_vehicle_limits(
    link: ParamReader,
    flavor: Flavor | str | None = None,
    *,
    timeout: float = 1.0,
    retries: int = 2,
    deadline: float | None = None,
) -> VehicleLimits:
    """Read the limit parameters of one vehicle (``flavor``: the link's by default), all at
    once; each read is PARAM_REQUEST_READ with ``timeout`` s and ``retries`` more tries, and
    the whole takes at most ``deadline`` s (default ``(retries + 1) * timeout + 1``).
    A parameter not answered (LinkTimeout: unknown name or lost link) or failing with another
    LinkError is recorded as unread, with the reason; nothing raises."""
    fl = _flavor(flavor if flavor is not None else link.flavor)
    specs = PARAMS.get(fl, ())
    names = sorted({s.name for s in specs})
    if deadline is None:
        deadline = (retries + 1) * timeout + 1.0
    tasks = {n: asyncio.ensure_future(link.read_param(n, timeout, retries)) for n in names}
    values: dict[str, float] = {}
    errors: dict[str, str] = {}
    if tasks:
        done, pending = await asyncio.wait(tasks.values(), timeout=deadline)
        for t in pending:
            t.cancel()
        await asyncio.gather(*pending, return_exceptions=True)
        for name, t in tasks.items():
            if t in pending:
                errors[name] = f"no answer within the {deadline:g} s deadline"
                continue
            exc = t.exception()
            if exc is None:
                values[name] = float(t.result())
            elif isinstance(exc, LinkTimeout):
                errors[name] = (
                    f"no answer to {retries + 1} request(s) of {timeout:g} s "
                    "(unknown name or lost link)"
                )
            elif isinstance(exc, LinkError):
                errors[name] = str(exc)
            else:
                raise exc
    return vehicle_limits_from_values(fl, values, errors)


# ------------------------------------------------------------------------------ the check
@dataclass(frozen=True)
class _Need:
    """One comparison: a mission quantity against one vehicle limit."""

    what: str  # "limits.v_max horizontal"
    asked: float
    unit: str
    key: str  # vehicle quantity (vel_xy, ..., or "tilt" for g tan(tilt))


def _axes(v: Sequence[float]) -> tuple[float, ...]:
    t = tuple(float(x) for x in v)
    if len(t) == 1:
        return t * 3
    if len(t) not in (2, 3):
        raise ValueError(f"expected 1, 2 or 3 components, got {len(t)}")
    return t


def _needs(mission_limits: Limits, jerk: Sequence[float] | None) -> list[_Need]:
    v = _axes(mission_limits.v_max)
    a = _axes(mission_limits.a_max)
    vh, ah = math.hypot(v[0], v[1]), math.hypot(a[0], a[1])
    out = [
        _Need("limits.v_max horizontal", vh, "m/s", "vel_xy"),
        _Need("limits.a_max horizontal", ah, "m/s^2", "acc_xy"),
        _Need("limits.a_max horizontal", ah, "m/s^2", "tilt"),
    ]
    if len(v) == 3:
        out += [
            _Need("limits.v_max vertical", v[2], "m/s", "vel_up"),
            _Need("limits.v_max vertical", v[2], "m/s", "vel_down"),
            _Need("limits.a_max vertical", a[2], "m/s^2", "acc_up"),
            _Need("limits.a_max vertical", a[2], "m/s^2", "acc_down"),
        ]
    if jerk is not None:
        j = _axes(jerk)
        out.append(_Need("plan jerk horizontal", math.hypot(j[0], j[1]), "m/s^3", "jerk_xy"))
        if len(j) == 3:
            out.append(_Need("plan jerk vertical", j[2], "m/s^3", "jerk_z"))
    return out


def _over(asked: float, limit: float) -> bool:
    return asked > limit * (1.0 + REL_TOL) + 1e-9


def check_limits(
    drone_id: str,
    mission_limits: Limits,
    vehicle_limits: VehicleLimits,
    *,
    jerk: Sequence[float] | None = None,
) -> list[str]:
    """Problems of flying ``mission_limits`` on this vehicle, one line each (empty: fits),
    e.g. ``d2: limits.v_max horizontal 7.07 m/s > MPC_XY_VEL_MAX 5 m/s``.

    Horizontal: ``hypot`` of the x and y bounds against MPC_XY_VEL_MAX / WPNAV_SPEED,
    MPC_ACC_HOR_MAX / WPNAV_ACCEL and ``g tan(MPC_TILTMAX_AIR / ANGLE_MAX)``; vertical
    (3-D): the z bound against the up and the down limits. ``jerk``: the plan's peak |jerk|
    per axis (m/s^3), checked against PSC_JERK_XY / PSC_JERK_Z where the vehicle has them.
    A limit that could not be read is a problem too ("... not checked")."""
    fl = vehicle_limits.flavor
    if fl not in PARAMS:
        return [f"{drone_id}: autopilot flavor {fl.value}: vehicle limits not checked"]
    out: list[str] = []
    reported: set[str] = set()
    compared: set[tuple[str, str]] = set()
    for need in _needs(mission_limits, jerk):
        lim = vehicle_limits.get(need.key)
        if lim is None:
            continue  # this flavor has no such limit (jerk on PX4)
        if not lim.ok:
            if lim.param not in reported:
                reported.add(lim.param)
                out.append(
                    f"{drone_id}: {lim.param} could not be read ({lim.error}): "
                    f"{need.what} not checked"
                )
            continue
        assert lim.value is not None
        if need.key == "tilt":
            acc = vehicle_limits.tilt_acc
            assert acc is not None
            if _over(need.asked, acc):
                out.append(
                    f"{drone_id}: {need.what} {_num(need.asked)} {need.unit} > "
                    f"g tan({lim.describe()}) {_num(acc)} m/s^2"
                )
        elif _over(need.asked, lim.value) and (need.what, lim.param) not in compared:
            compared.add((need.what, lim.param))  # ArduPilot: WPNAV_ACCEL_Z up and down
            out.append(f"{drone_id}: {need.what} {_num(need.asked)} {need.unit} > {lim.describe()}")
    return out


# ------------------------------------------------------------------------------ clamping
def _fleet_min(fleet: Mapping[str, VehicleLimits], keys: Sequence[str]) -> tuple[float, str] | None:
    """The smallest of the ``keys`` limits over the fleet and what it is (``tilt`` as
    ``g tan(tilt)``); None when no drone has any."""
    best: tuple[float, str] | None = None
    for drone_id, vl in fleet.items():
        for key in keys:
            lim = vl.get(key)
            if lim is None or lim.value is None:
                continue
            if key == "tilt":
                value, what = vl.tilt_acc, f"g tan({lim.describe()})"
            else:
                value, what = lim.value, lim.describe()
            assert value is not None
            if best is None or value < best[0]:
                best = (value, f"{what} of {drone_id}")
    return best


def clamped(
    mission_limits: Limits, vehicle_limits: Mapping[str, VehicleLimits]
) -> tuple[Limits, list[str]]:
    """Per-axis ``v_max`` / ``a_max`` that every drone of ``vehicle_limits`` (by drone id)
    can fly: each bound is only lowered, never raised. Horizontal: x and y are scaled by
    the same factor until ``hypot(x, y)`` is the fleet's smallest horizontal limit (shape
    of the bound kept); vertical: z lowered to the smallest up / down limit. Returns the new
    limits and one note per lowered quantity; :func:`check_limits` passes on the result.
    Raises ValueError when a limit could not be read or a flavor is not supported."""
    bad = [f"{d}: {p}" for d, vl in vehicle_limits.items() for p in vl.problems] + [
        f"{d}: autopilot flavor {vl.flavor.value} not supported"
        for d, vl in vehicle_limits.items()
        if vl.flavor not in PARAMS
    ]
    if bad:
        raise ValueError("cannot clamp the limits:\n  " + "\n  ".join(bad))
    notes: list[str] = []
    v = list(_axes(mission_limits.v_max))
    a = list(_axes(mission_limits.a_max))
    for name, vec, unit, h_keys, z_keys in (
        ("v_max", v, "m/s", ("vel_xy",), ("vel_up", "vel_down")),
        ("a_max", a, "m/s^2", ("acc_xy", "tilt"), ("acc_up", "acc_down")),
    ):
        h = _fleet_min(vehicle_limits, h_keys)
        norm = math.hypot(vec[0], vec[1])
        if h is not None and _over(norm, h[0]):
            k = h[0] / norm
            old = (vec[0], vec[1])
            vec[0], vec[1] = vec[0] * k, vec[1] * k
            notes.append(
                f"limits.{name} x {_num(old[0])} -> {_num(vec[0])}, y {_num(old[1])} -> "
                f"{_num(vec[1])} {unit} (horizontal {_num(norm)} > {h[1]})"
            )
        if len(vec) == 3:
            z = _fleet_min(vehicle_limits, z_keys)
            if z is not None and _over(vec[2], z[0]):
                notes.append(f"limits.{name} z {_num(vec[2])} -> {_num(z[0])} {unit} ({z[1]})")
                vec[2] = z[0]
    return mission_limits.model_copy(update={"v_max": tuple(v), "a_max": tuple(a)}), notes
