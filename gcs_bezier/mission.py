"""Mission file format (schema v1): pydantic models, YAML loader and readable errors.

A mission describes a fleet of drones in a local NED frame (metres: x north, y east, z down),
the planner settings, the kinematic limits, and static or moving obstacles. See
``docs/mission-format.md`` for the full reference.

Use :func:`load_mission` for a YAML file and :func:`parse_mission` for an already-loaded dict.
Both raise :class:`MissionError`, whose message lists one problem per line, each naming the
field path (with the drone or obstacle id where there is one) and what is wrong.
"""

from __future__ import annotations

import difflib
import math
import os
import re
from collections.abc import Sequence
from typing import Annotated, Any, ClassVar, Literal, TypeAlias

import numpy as np
import yaml
from pydantic import (
    AfterValidator,
    BaseModel,
    BeforeValidator,
    ConfigDict,
    Field,
    Strict,
    ValidationError,
    ValidationInfo,
    WithJsonSchema,
    field_validator,
    model_validator,
)
from pydantic_core import ErrorDetails

from . import limits as lim
from .errors import GcsBezierError

__all__ = [
    "CONSTRAINT_KINDS",
    "parse_constraints",
    "Drone",
    "Geofence",
    "HorizonConfig",
    "Limits",
    "Mission",
    "MissionError",
    "Obstacle",
    "Origin",
    "PlannerConfig",
    "Signing",
    "State",
    "load_mission",
    "mission_to_dict",
    "parse_mission",
]

#: The constraint formulations accepted in ``planner.constraints`` (``elevate`` and
#: ``subdivide`` take a positive integer parameter: ``elevate:R``, ``subdivide:S``).
CONSTRAINT_KINDS = ("hull", "elevate", "subdivide", "adaptive")

MIN_DEGREE = 5
MAX_DEGREE = 20
MAX_SEGMENTS = 32
MAX_ELEVATE = 30
MAX_SUBDIVIDE = 64


# --------------------------------------------------------------------------------------------
# Errors
# --------------------------------------------------------------------------------------------


class MissionError(GcsBezierError, ValueError):
    """Bad mission input.

    ``str(err)`` is a human message, one problem per line, each naming the field path (and the
    drone or obstacle id where there is one) and what is wrong, prefixed by the source (file
    name or ``<mission>``). ``problems`` holds the same lines without the source prefix.
    """

    def __init__(self, problems: Sequence[str], source: str = "<mission>") -> None:
        self.problems: list[str] = list(problems) or ["invalid mission"]
        self.source = source
        super().__init__("\n".join(f"{source}: {p}" for p in self.problems))


# A problem found by a validator: (path segments relative to the model, message).
Problem = tuple[tuple[str, ...], str]


class _Problems(ValueError):
    """Raised inside validators to report several problems with paths relative to the model.

    Each problem is ``(path, message)`` where ``path`` is a tuple of already formatted
    segments (``"drones[d2]"``, ``"start"``, ...) appended to the location of the model.
    """

    def __init__(self, problems: list[Problem]) -> None:
        self.problems = problems
        super().__init__("; ".join(f"{'.'.join(p) or '(top level)'}: {m}" for p, m in problems))


# --------------------------------------------------------------------------------------------
# Field types
# --------------------------------------------------------------------------------------------


def _from_numpy(value: Any) -> Any:
    """Turn numpy scalars and arrays into plain Python objects before validation."""
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, np.generic):
        return value.item()
    return value


# Strict: no bool -> number, no "8" -> 8, no 8.5 -> int. Ints are accepted as floats.
Num = Annotated[float, Strict(), BeforeValidator(_from_numpy)]
Int = Annotated[int, Strict(), BeforeValidator(_from_numpy)]
Vec = Annotated[tuple[Num, ...], BeforeValidator(_from_numpy)]


# A strict finite number within ``[low, high]`` (``(low, high]`` for Length), and a tuple of
# them: written out as Annotated aliases so that type checkers see ``float`` and
# ``tuple[float, ...]``.
#: a coordinate, a length, a speed, an acceleration, a time: within physical ranges
Coord: TypeAlias = Annotated[
    float,
    Strict(),
    Field(ge=-lim.MAX_POSITION, le=lim.MAX_POSITION),
    BeforeValidator(_from_numpy),
]
Length: TypeAlias = Annotated[
    float, Strict(), Field(gt=0.0, le=lim.MAX_POSITION), BeforeValidator(_from_numpy)
]
Margin: TypeAlias = Annotated[
    float, Strict(), Field(ge=0.0, le=lim.MAX_POSITION), BeforeValidator(_from_numpy)
]
Time: TypeAlias = Annotated[
    float, Strict(), Field(ge=0.0, le=lim.MAX_DURATION), BeforeValidator(_from_numpy)
]
_StateNum: TypeAlias = Annotated[
    float, Strict(), Field(ge=-lim.MAX_STATE, le=lim.MAX_STATE), BeforeValidator(_from_numpy)
]
CoordVec: TypeAlias = Annotated[tuple[Coord, ...], BeforeValidator(_from_numpy)]
StateVec: TypeAlias = Annotated[tuple[_StateNum, ...], BeforeValidator(_from_numpy)]
Altitude: TypeAlias = Annotated[
    float, Strict(), Field(ge=-1e5, le=1e5), BeforeValidator(_from_numpy)
]


def _nonempty_id(value: str) -> str:
    if not value.strip():
        raise ValueError("must be a non-empty string")
    return value


Id = Annotated[str, Strict(), Field(min_length=1), AfterValidator(_nonempty_id)]


class _Model(BaseModel):
    """Common config: unknown keys are errors, numbers must be finite."""

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)


# --------------------------------------------------------------------------------------------
# Models
# --------------------------------------------------------------------------------------------


class Origin(_Model):
    """Geodetic origin of the local NED frame (WGS84 degrees, altitude in metres AMSL)."""

    lat: Num = Field(ge=-90.0, le=90.0)
    lon: Num = Field(ge=-180.0, le=180.0)
    alt: Altitude


def parse_constraints(value: str) -> tuple[str, int]:
    """Split ``hull | adaptive | elevate:R | subdivide:S`` into ``(kind, param)``."""
    expected = "expected one of hull, elevate:R, subdivide:S, adaptive"
    text = value.strip()
    kind, sep, param = text.partition(":")
    kind = kind.strip()
    if kind not in CONSTRAINT_KINDS:
        hint = difflib.get_close_matches(kind, CONSTRAINT_KINDS, n=1)
        did = f"; did you mean '{hint[0]}'?" if hint else ""
        raise ValueError(f"unknown constraint method {value!r} ({expected}){did}")
    if kind in ("hull", "adaptive"):
        if sep:
            raise ValueError(f"{kind!r} takes no parameter (got {value!r})")
        return kind, 0
    letter, upper = ("R", MAX_ELEVATE) if kind == "elevate" else ("S", MAX_SUBDIVIDE)
    param = param.strip()
    if not sep or not param:
        raise ValueError(f"{kind} needs a parameter: write {kind}:{letter} (got {value!r})")
    if not re.fullmatch(r"[0-9]+", param):
        raise ValueError(
            f"in {value!r}, {letter} must be a positive integer (got {param!r}); "
            f"write e.g. {kind}:{4 if kind == 'elevate' else 8}"
        )
    number = int(param)
    if not 1 <= number <= upper:
        raise ValueError(f"in {value!r}, {letter} must be between 1 and {upper} (got {number})")
    return kind, number


class HorizonConfig(_Model):
    """A receding horizon (``planner.horizon``): plan ``length`` s ahead, each plan ending at
    rest in the free space, and plan again every ``period`` s (``planner/horizon.py``)."""

    length: Num = Field(ge=lim.MIN_DURATION, le=lim.MAX_DURATION)
    period: Num = Field(gt=0.0, le=lim.MAX_DURATION)

    @model_validator(mode="after")
    def _check_period(self) -> HorizonConfig:
        if self.period >= self.length:
            raise _Problems(
                [
                    (
                        ("period",),
                        f"must be shorter than the horizon length {self.length:g} s (got "
                        f"{self.period:g} s): the next plan starts before this one ends",
                    )
                ]
            )
        return self


class PlannerConfig(_Model):
    """Settings of the Bézier planner."""

    degree: Int = 8
    segments: Int = Field(default=1, ge=1, le=MAX_SEGMENTS)
    duration: Annotated[
        float | Literal["min"],
        WithJsonSchema({"anyOf": [{"type": "number", "exclusiveMinimum": 0}, {"const": "min"}]}),
    ]
    cost_derivative: Int = Field(default=3, ge=1, le=4)
    constraints: Annotated[str, Strict()] = "adaptive"
    max_iterations: Int = Field(default=30, ge=1, le=1000)
    tolerance: Num = Field(default=1e-3, gt=0.0, le=lim.MAX_POSITION)
    #: ``tolerance`` of a replan from a switch in flight (planner.replan.from_switch; not the
    #: receding horizon's periodic plans), which races that instant: on 26 replans with
    #: an obstacle that appears, 5e-3 took 18% fewer SCP iterations than 1e-3 for costs 0.24%
    #: higher in all (docs/mission-format.md)
    replan_tolerance: Num = Field(default=5e-3, gt=0.0, le=lim.MAX_POSITION)
    #: ``qp`` (ours), or a baseline to compare with: ``nlp``, ``grid:DT``, ``ipopt[:DT]``
    method: Annotated[str, Strict()] = "qp"
    #: None: plan the whole way to the goals; else a receding horizon (``HorizonConfig``)
    horizon: HorizonConfig | None = None

    #: the planners ``method`` selects (``grid`` needs ``:DT``, ``ipopt`` takes one)
    METHODS: ClassVar[tuple[str, ...]] = ("qp", "nlp", "grid", "ipopt")
    #: sampling period (s) of ``ipopt`` without ``:DT`` (the paper compares at 1 s)
    IPOPT_DEFAULT_DT: ClassVar[float] = 1.0

    @field_validator("degree")
    @classmethod
    def _check_degree(cls, v: int) -> int:
        if v < MIN_DEGREE:
            raise ValueError(
                f"{v} is too low: degree must be >= {MIN_DEGREE} because the first and last "
                "three control points are fixed by the position, velocity and acceleration "
                "boundary conditions"
            )
        if v > MAX_DEGREE:
            raise ValueError(f"{v} is too high: degree must be <= {MAX_DEGREE}")
        return v

    @field_validator("duration", mode="plain")
    @classmethod
    def _check_duration(cls, v: Any) -> float | str:
        v = _from_numpy(v)
        what = "must be a number of seconds > 0 or the string 'min'"
        if isinstance(v, str):
            if v == "min":
                return v
            raise ValueError(f"{what} (got {v!r})")
        if isinstance(v, bool) or not isinstance(v, int | float):
            raise ValueError(f"{what} (got {_show(v)})")
        v = float(v)
        if not math.isfinite(v):
            raise ValueError(f"must be a finite number (got {v})")
        if v <= 0.0:
            raise ValueError(f"{what} (got {v})")
        if not lim.MIN_DURATION <= v <= lim.MAX_DURATION:
            raise ValueError(
                f"must be between {lim.MIN_DURATION:g} and {lim.MAX_DURATION:g} s (got {v:g})"
            )
        return v

    @field_validator("constraints")
    @classmethod
    def _check_constraints(cls, v: str) -> str:
        parse_constraints(v)
        return v

    @field_validator("method")
    @classmethod
    def _check_method(cls, v: str) -> str:
        cls.parse_method(v)
        return v

    @model_validator(mode="after")
    def _check_method_duration(self) -> PlannerConfig:
        kind, dt = self.parse_method(self.method)
        if kind == "qp":
            return self
        if self.duration == "min":
            raise ValueError(
                f"method {self.method!r} plans at a fixed duration only: give duration in "
                "seconds (duration: min is for method qp)"
            )
        if dt is not None and dt >= self.duration:
            raise ValueError(
                f"method {self.method!r}: the sampling period {dt:g} s leaves no instant "
                f"inside the duration {self.duration:g} s; use a smaller DT"
            )
        return self

    @classmethod
    def parse_method(cls, value: str) -> tuple[str, float | None]:
        """Split ``qp | nlp | grid:DT | ipopt[:DT]`` into ``(kind, DT in seconds or None)``."""
        expected = "expected one of qp, nlp, grid:DT, ipopt or ipopt:DT (DT in seconds)"
        kind, sep, param = value.strip().partition(":")
        kind, param = kind.strip(), param.strip()
        if kind not in cls.METHODS:
            hint = difflib.get_close_matches(kind, cls.METHODS, n=1)
            did = f"; did you mean '{hint[0]}'?" if hint else ""
            raise ValueError(f"unknown planner method {value!r} ({expected}){did}")
        if kind in ("qp", "nlp"):
            if sep:
                raise ValueError(f"{kind!r} takes no parameter (got {value!r})")
            return kind, None
        if not sep and kind == "ipopt":
            return kind, cls.IPOPT_DEFAULT_DT
        if not param:
            raise ValueError(
                f"{kind} needs a sampling period: write {kind}:DT with DT in seconds, "
                f"e.g. {kind}:1 (got {value!r})"
            )
        try:
            dt = float(param)
        except ValueError:
            dt = math.nan
        if not math.isfinite(dt) or dt <= 0.0:
            raise ValueError(
                f"in {value!r}, DT must be a number of seconds > 0 (got {param!r}); "
                f"write e.g. {kind}:1"
            )
        if dt > lim.MAX_DURATION:
            raise ValueError(f"in {value!r}, DT must be <= {lim.MAX_DURATION:g} s")
        return kind, dt

    @property
    def method_kind(self) -> str:
        """``"qp"``, ``"nlp"``, ``"grid"`` or ``"ipopt"``."""
        return self.parse_method(self.method)[0]

    @property
    def method_dt(self) -> float | None:
        """The sampling period (s) of ``grid:DT`` and ``ipopt[:DT]``, None otherwise."""
        return self.parse_method(self.method)[1]

    @property
    def constraint_kind(self) -> str:
        """``"hull"``, ``"elevate"``, ``"subdivide"`` or ``"adaptive"``."""
        return parse_constraints(self.constraints)[0]

    @property
    def constraint_param(self) -> int:
        """R for ``elevate:R``, S for ``subdivide:S``, 0 otherwise."""
        return parse_constraints(self.constraints)[1]

    @property
    def min_time(self) -> bool:
        """True when ``duration`` is ``"min"`` (minimum-time problem)."""
        return self.duration == "min"


def _positive_vector(v: tuple[float, ...], high: float) -> tuple[float, ...]:
    if not v:
        raise ValueError("must not be empty")
    bad = [x for x in v if x <= 0.0]
    if bad:
        raise ValueError(f"must be > 0 (got {bad[0]})")
    big = [x for x in v if x > high]
    if big:
        raise ValueError(f"must be <= {high:g} (got {big[0]:g})")
    return v


def _scalar_to_tuple(value: Any) -> Any:
    value = _from_numpy(value)
    if isinstance(value, int | float) and not isinstance(value, bool):
        return (value,)
    return value


class Limits(_Model):
    """Kinematic limits, the safety distance and the tracking budget.

    ``v_max`` and ``a_max`` are per-axis bounds on the absolute value of each velocity and
    acceleration component. In a :class:`Mission` they are always of length ``dims``: a
    scalar is expanded to all axes. (A ``Limits`` built on its own turns a scalar into a
    1-tuple.)

    ``tracking_tolerance`` (e, metres) is how far a drone may stray from its plan: plans are
    made and checked ``R + 2e`` apart, ``e`` clear of obstacles and ``e`` inside the geofence
    (see :mod:`gcs_bezier.budget`). None: not given (``plan`` / ``check`` use 0).
    """

    v_max: Annotated[Vec, BeforeValidator(_scalar_to_tuple)]
    a_max: Annotated[Vec, BeforeValidator(_scalar_to_tuple)]
    safety_distance: Length
    tracking_tolerance: Margin | None = None

    @field_validator("v_max", "a_max")
    @classmethod
    def _check_positive(cls, v: tuple[float, ...], info: ValidationInfo) -> tuple[float, ...]:
        return _positive_vector(v, lim.MAX_SPEED if info.field_name == "v_max" else lim.MAX_ACCEL)


class State(_Model):
    """Position, velocity and acceleration of a drone (NED, m, m/s, m/s^2).

    ``velocity`` and ``acceleration`` default to zeros of the length of ``position``.
    """

    position: CoordVec
    velocity: StateVec = ()
    acceleration: StateVec = ()

    @model_validator(mode="after")
    def _fill_zeros(self) -> State:
        zeros = (0.0,) * len(self.position)
        for name in ("velocity", "acceleration"):
            if name not in self.model_fields_set:
                setattr(self, name, zeros)
                # Still a default: keep it out of model_fields_set (see Mission checks).
                self.__pydantic_fields_set__.discard(name)
        return self


class Drone(_Model):
    """One drone of the fleet."""

    id: Id
    link: Annotated[str, Strict()] | None = None
    system_id: Int | None = Field(default=None, ge=1, le=255)
    start: State
    goal: State


class Obstacle(_Model):
    """A sphere (disc in 2-D) or an infinite vertical cylinder, possibly moving.

    Its centre at time ``t`` (seconds from mission start) is ``center + velocity * t``, for
    all ``t``; ``appear_at`` is when the obstacle becomes known to the planner. ``radius`` is
    the keep-out radius for a drone's centre, margins included.
    """

    id: Id
    type: Literal["sphere", "cylinder"]
    center: CoordVec
    radius: Length
    velocity: StateVec = ()
    appear_at: Time = 0.0

    @model_validator(mode="after")
    def _check_velocity(self) -> Obstacle:
        if "velocity" not in self.model_fields_set:
            self.velocity = (0.0,) * len(self.center)
            self.__pydantic_fields_set__.discard("velocity")
        elif len(self.velocity) != len(self.center):
            raise _Problems(
                [
                    (
                        ("velocity",),
                        f"expected {len(self.center)} numbers (same as center), "
                        f"got {len(self.velocity)}",
                    )
                ]
            )
        return self

    @property
    def moving(self) -> bool:
        """True if the velocity is not zero."""
        return any(v != 0.0 for v in self.velocity)

    def center_at(self, t: np.ndarray | float) -> np.ndarray:
        """Centre at time(s) ``t``: ``center + velocity * t``, shape ``(..., len(center))``."""
        tt = np.asarray(t, dtype=float)[..., None]
        return np.asarray(self.center, dtype=float) + np.asarray(self.velocity, dtype=float) * tt


class Geofence(_Model):
    """An axis-aligned box of the fleet frame (NED metres) that every drone keeps inside at
    every instant. NED: ``max`` of z is the floor (down is positive), ``min`` the ceiling.

    ``upload``: ``gcs-bezier fly`` also uploads it to every vehicle (fence mission items and
    parameters), so that the autopilot enforces it by itself if the ground or the link dies;
    ``on_breach`` is what the autopilot then does by itself: ``hold`` (stop and hover where it
    is: PX4 Hold, ArduPilot Brake), ``land``, ``rtl`` (flies across the fleet) or ``report``.
    """

    min: CoordVec
    max: CoordVec
    on_breach: Literal["hold", "land", "rtl", "report"] = "hold"
    upload: Annotated[bool, Strict()] = True

    @model_validator(mode="after")
    def _check_order(self) -> Geofence:
        if len(self.min) == len(self.max):
            bad = [k for k, (lo, hi) in enumerate(zip(self.min, self.max, strict=True)) if lo >= hi]
            if bad:
                axis = "xyz"[bad[0]] if bad[0] < 3 else str(bad[0])
                raise _Problems(
                    [
                        (
                            ("min",),
                            f"must be below max on every axis; on {axis}: "
                            f"{self.min[bad[0]]} >= {self.max[bad[0]]}",
                        )
                    ]
                )
        return self

    def contains(self, p: Any, margin: float = 0.0) -> bool:
        """``p`` (fleet frame, first ``len(min)`` axes) inside, ``margin`` metres to spare."""
        q = np.asarray(p, dtype=float)[: len(self.min)]
        return bool(
            np.all(q >= np.asarray(self.min) + margin)
            and np.all(q <= np.asarray(self.max) - margin)
        )


class Signing(_Model):
    """MAVLink 2 message signing for every link: the key is read from ``key_file`` (relative
    to the mission file; 64 hex digits, 32 raw bytes or a passphrase), never written here."""

    key_file: Annotated[str, Strict(), Field(min_length=1)]
    allow_unsigned: Annotated[bool, Strict()] = False


def _as_list(value: Any) -> list[Any] | None:
    value = _from_numpy(value)
    return list(value) if isinstance(value, list | tuple) else None


def _entry_label(entry: Any, index: int) -> str:
    """The id of a drone/obstacle entry if it has a usable one, else its 0-based index."""
    if isinstance(entry, dict) and isinstance(entry.get("id"), str) and entry["id"].strip():
        return entry["id"]
    return str(index)


def _shape_problems(data: dict[str, Any]) -> list[Problem]:
    """Vector lengths against ``dims`` and duplicate ids, checked on plain (raw or dumped) data.

    Works on partially invalid input too (anything of the wrong type is skipped: the field
    validators report it), so that one pass reports dimension problems along with the others.
    """
    dims = data.get("dims", 3)
    problems: list[Problem] = []
    if type(dims) is not int or dims not in (2, 3):
        return problems

    def need(path: tuple[str, ...], value: Any, n: int, why: str) -> None:
        vec = _as_list(value)
        if vec is not None and len(vec) != n:
            problems.append((path, f"expected {n} numbers ({why}), got {len(vec)}"))

    limits = data.get("limits")
    if isinstance(limits, dict):
        for key in ("v_max", "a_max"):
            need(("limits", key), limits.get(key), dims, f"dims: {dims}, or one number")
    fence = data.get("geofence")
    if isinstance(fence, dict):
        for key in ("min", "max"):
            need(("geofence", key), fence.get(key), dims, f"dims: {dims}")
    for field, kind in (("drones", "drone"), ("obstacles", "obstacle")):
        entries = data.get(field)
        if not isinstance(entries, list):
            continue
        seen: dict[str, int] = {}
        for i, entry in enumerate(entries):
            if not isinstance(entry, dict):
                continue
            base = f"{field}[{_entry_label(entry, i)}]"
            if field == "drones":
                for which in ("start", "goal"):
                    state = entry.get(which)
                    if isinstance(state, dict):
                        for key in ("position", "velocity", "acceleration"):
                            need((base, which, key), state.get(key), dims, f"dims: {dims}")
            else:
                center = _as_list(entry.get("center"))
                if entry.get("type") == "cylinder":
                    need((base, "center"), center, 2, "a cylinder's center is always [x, y]")
                elif entry.get("type") == "sphere":
                    need((base, "center"), center, dims, f"dims: {dims}")
                velocity = _as_list(entry.get("velocity"))
                if center is not None and velocity is not None and len(velocity) != len(center):
                    problems.append(
                        (
                            (base, "velocity"),
                            f"expected {len(center)} numbers (same as center), got {len(velocity)}",
                        )
                    )
            ident = entry.get("id")
            if isinstance(ident, str) and ident.strip():
                if ident in seen:
                    problems.append(
                        (
                            (base, "id"),
                            f"duplicate {kind} id {ident!r} (entries {seen[ident]} and {i}, "
                            "counting from 0); ids must be unique",
                        )
                    )
                else:
                    seen[ident] = i
    return problems


class Mission(_Model):
    """A complete mission: fleet, planner settings, limits and obstacles."""

    name: Id
    frame: Literal["ned"] = "ned"
    origin: Origin | None = None
    dims: Literal[2, 3] = 3
    planner: PlannerConfig
    limits: Limits
    drones: list[Drone] = Field(min_length=1)
    obstacles: list[Obstacle] = Field(default_factory=list)
    geofence: Geofence | None = None
    # How ``gcs-bezier fly`` flies it (planning ignores these).
    takeoff_altitude: Length = 2.5
    stream_rate_hz: Num = Field(default=20.0, ge=1.0, le=100.0)
    on_arrival: Literal["hold", "land"] = "hold"
    on_abort: Literal["hold", "land", "rtl"] = "hold"  # rtl: the autopilot's return to launch
    on_link_return: Literal["hold", "resume", "land"] = "hold"
    #: a drone lost in flight: the others hold, or fly on replanned around its failsafe region
    on_link_loss: Literal["hold", "replan"] = "hold"
    max_tracking_error: Length = 1.5
    signing: Signing | None = None

    @model_validator(mode="before")
    @classmethod
    def _expand_scalar_limits(cls, data: Any) -> Any:
        """Expand scalar ``v_max`` / ``a_max`` to ``dims`` axes before field validation."""
        if not isinstance(data, dict):
            return data
        dims = data.get("dims", 3)
        limits = data.get("limits")
        if type(dims) is not int or dims not in (2, 3) or not isinstance(limits, dict):
            return data
        new_limits = dict(limits)
        for key in ("v_max", "a_max"):
            value = _from_numpy(new_limits.get(key))
            if isinstance(value, int | float) and not isinstance(value, bool):
                new_limits[key] = [value] * dims
        return {**data, "limits": new_limits}

    @model_validator(mode="after")
    def _check_dimensions(self) -> Mission:
        """Check every vector against ``dims`` and that ids are unique."""
        # Only what was given: defaulted zeros follow the length of the position, not dims.
        problems = _shape_problems(self.model_dump(exclude_unset=True))
        if problems:
            raise _Problems(problems)
        if self.geofence is not None:
            fence = self.geofence
            for d in self.drones:
                for which in ("start", "goal"):
                    p = getattr(d, which).position
                    if not fence.contains(p):
                        problems.append(
                            (
                                (f"drones[{d.id}]", which, "position"),
                                f"{list(p)} is outside the geofence "
                                f"(min {list(fence.min)}, max {list(fence.max)})",
                            )
                        )
        if problems:
            raise _Problems(problems)
        return self

    @model_validator(mode="after")
    def _check_shared_links(self) -> Mission:
        """Drones that share a link (one radio, one router) each need a distinct system id:
        it is how their frames are told apart."""
        by_link: dict[str, list[Drone]] = {}
        for d in self.drones:
            if d.link is not None:
                by_link.setdefault(d.link.strip(), []).append(d)
        problems: list[tuple[tuple[Any, ...], str]] = []
        for link, drones in by_link.items():
            if len(drones) < 2:
                continue
            names = ", ".join(d.id for d in drones)
            if any(d.system_id is None for d in drones):
                where = (f"drones[{drones[0].id}]", "system_id")
                problems.append((where, f"{names} share the link {link}: each needs its system_id"))
                continue
            ids: dict[int, str] = {}
            for d in drones:
                assert d.system_id is not None
                if d.system_id in ids:
                    why = (
                        f"system id {d.system_id} of {ids[d.system_id]} and {d.id}, which "
                        f"share the link {link}"
                    )
                    problems.append(((f"drones[{d.id}]", "system_id"), why))
                ids[d.system_id] = d.id
        if problems:
            raise _Problems(problems)
        return self

    def drone(self, id: str) -> Drone:
        """The drone with this id; ``KeyError`` if there is none."""
        for d in self.drones:
            if d.id == id:
                return d
        raise KeyError(f"no drone with id {id!r} (have: {', '.join(d.id for d in self.drones)})")

    def obstacle(self, id: str) -> Obstacle:
        """The obstacle with this id; ``KeyError`` if there is none."""
        for o in self.obstacles:
            if o.id == id:
                return o
        raise KeyError(f"no obstacle with id {id!r}")

    @property
    def drone_ids(self) -> list[str]:
        """Drone ids in file order."""
        return [d.id for d in self.drones]


# --------------------------------------------------------------------------------------------
# ValidationError -> readable lines
# --------------------------------------------------------------------------------------------

# Sub-model reached through each field, to name the allowed keys of an unknown-key error.
_CHILDREN: dict[type[BaseModel], dict[str, type[BaseModel]]] = {
    Mission: {
        "origin": Origin,
        "planner": PlannerConfig,
        "limits": Limits,
        "drones": Drone,
        "obstacles": Obstacle,
    },
    Drone: {"start": State, "goal": State},
    PlannerConfig: {"horizon": HorizonConfig},
}
_ID_LISTS = ("drones", "obstacles")


def _show(value: Any, limit: int = 60) -> str:
    if isinstance(value, int) and value.bit_length() > 1000:
        text = "a huge integer"
    elif isinstance(value, dict):
        text = "a mapping"
    elif isinstance(value, list | tuple) and len(repr(value)) > limit:
        text = f"a list of {len(value)} items"
    else:
        text = repr(value)
    return text if len(text) <= limit else text[: limit - 3] + "..."


def _format_loc(loc: tuple[Any, ...], data: Any) -> tuple[str, type[BaseModel] | None]:
    """Readable path for a pydantic location, using drone/obstacle ids where known.

    Also returns the model class at that location (for unknown-key suggestions).
    """
    text = ""
    node: Any = data
    model: type[BaseModel] | None = Mission
    for depth, item in enumerate(loc):
        if isinstance(item, int):
            label = str(item)
            if depth == 1 and loc[0] in _ID_LISTS and isinstance(node, list) and item < len(node):
                label = _entry_label(node[item], item)
            text += f"[{label}]"
            node = node[item] if isinstance(node, list | tuple) and 0 <= item < len(node) else None
        else:
            key = str(item)
            text += f".{key}" if text else key
            node = node.get(item) if isinstance(node, dict) else None
            if model is not None:
                model = _CHILDREN.get(model, {}).get(key)
    return text, model


def _num(value: Any) -> str:
    """A bound as written by a person: 0 rather than 0.0."""
    if isinstance(value, float) and value.is_integer():
        return str(int(value))
    return str(value)


def _literal_choices(expected: str) -> str:
    return ", ".join(part.strip().strip("'") for part in re.split(r",| or ", expected))


def _looks_like_number(text: str) -> bool:
    try:
        float(text)
    except ValueError:
        return False
    return True


def _message(err: ErrorDetails) -> str:
    """One readable message (without the path) for a pydantic error."""
    kind = err["type"]
    ctx = err.get("ctx") or {}
    got = _show(err.get("input"))
    if kind in ("int_type", "int_parsing", "int_from_float"):
        return f"expected an integer (got {got})"
    if kind in ("float_type", "float_parsing"):
        value = err.get("input")
        if isinstance(value, str) and _looks_like_number(value):
            return (
                f"expected a number (got the string {got}; write it without quotes, and "
                "with a dot before any exponent, e.g. 1.0e-3)"
            )
        return f"expected a number (got {got})"
    if kind == "finite_number":
        return f"must be a finite number (got {got})"
    if kind in ("string_type", "str_type"):
        return f"expected a string (got {got})"
    if kind in ("tuple_type", "list_type"):
        return f"expected a list (got {got})"
    if kind in ("model_type", "model_attributes_type", "dict_type"):
        return f"expected a mapping (got {got})"
    if kind == "literal_error":
        return f"must be one of {_literal_choices(str(ctx.get('expected', '')))} (got {got})"
    if kind == "greater_than":
        return f"must be > {_num(ctx['gt'])} (got {got})"
    if kind == "greater_than_equal":
        return f"must be >= {_num(ctx['ge'])} (got {got})"
    if kind == "less_than":
        return f"must be < {_num(ctx['lt'])} (got {got})"
    if kind == "less_than_equal":
        return f"must be <= {_num(ctx['le'])} (got {got})"
    if kind == "too_short":
        n = ctx.get("min_length", 1)
        items = "item" if n == 1 else "items"
        return f"must have at least {n} {items} (got {ctx.get('actual_length')})"
    if kind == "string_too_short":
        return "must be a non-empty string"
    if kind == "value_error":
        return str(ctx.get("error", err["msg"]))
    return f"{err['msg']} (got {got})"


def _problem_lines(exc: ValidationError, data: Any) -> list[str]:
    lines: list[str] = []
    for err in exc.errors():
        loc = tuple(err["loc"])
        kind = err["type"]
        error = (err.get("ctx") or {}).get("error")
        if kind == "missing":
            path, _ = _format_loc(loc[:-1], data)
            lines.append(f"{path or '(top level)'}: missing field '{loc[-1]}'")
        elif kind == "extra_forbidden":
            path, _ = _format_loc(loc, data)
            _, model = _format_loc(loc[:-1], data)
            msg = "unknown field"
            if model is not None:
                allowed = list(model.model_fields)
                hint = difflib.get_close_matches(str(loc[-1]), allowed, n=1)
                if hint:
                    msg += f"; did you mean '{hint[0]}'?"
                msg += f" (allowed: {', '.join(allowed)})"
            lines.append(f"{path}: {msg}")
        elif kind == "invalid_key":
            path, _ = _format_loc(loc[:-1], data)
            lines.append(f"{path or '(top level)'}: keys must be strings (got {_show(loc[-1])})")
        elif kind == "value_error" and isinstance(error, _Problems):
            base, _ = _format_loc(loc, data)
            for sub, msg in error.problems:
                path = ".".join(p for p in (base, *sub) if p)
                lines.append(f"{path or '(top level)'}: {msg}")
        else:
            path, _ = _format_loc(loc, data)
            lines.append(f"{path or '(top level)'}: {_message(err)}")
    return list(dict.fromkeys(lines))


# --------------------------------------------------------------------------------------------
# Public functions
# --------------------------------------------------------------------------------------------


_GEODETIC_KEYS = ("lat", "lon", "alt")


def _geodetic_positions(data: dict[str, Any]) -> tuple[dict[str, Any], list[str]]:
    """Drone start / goal states given as ``{lat, lon, alt}`` (WGS84 degrees, metres AMSL like
    the origin; no ``alt`` in a planar mission) instead of a ``position``, converted into the
    fleet frame about the mission's origin (:class:`~gcs_bezier.frames.FleetFrame`, PX4's
    projection); the data with NED positions and the problems."""
    drones = data.get("drones")
    if not isinstance(drones, list) or not any(
        isinstance(d, dict) and isinstance(d.get(w), dict) and set(d[w]) & {"lat", "lon"}
        for d in drones
        for w in ("start", "goal")
    ):
        return data, []
    frame, problems = _geodetic_frame(data.get("origin")), []
    planar = data.get("dims", 3) == 2
    out = []
    for i, d in enumerate(drones):
        if isinstance(d, dict):
            d = dict(d)
            for which in ("start", "goal"):
                where = f"drones[{_entry_label(d, i)}].{which}"
                state = d.get(which)
                if isinstance(state, dict) and set(state) & {"lat", "lon"}:
                    d[which], why = _geodetic_state(state, frame, planar)
                    problems += [f"{where}: {w}" for w in why]
        out.append(d)
    return {**data, "drones": out}, problems


def _geodetic_frame(origin: Any) -> Any:
    """The fleet frame of a usable ``origin`` mapping, else None."""
    from .frames import FleetFrame

    try:
        o = Origin.model_validate(origin)
    except ValidationError:
        return None
    return FleetFrame(float(o.lat), float(o.lon), float(o.alt))


def _geodetic_state(state: dict[str, Any], frame: Any, planar: bool) -> tuple[Any, list[str]]:
    """One ``{lat, lon[, alt], velocity, acceleration}`` state with its NED ``position``."""
    needed = ("lat", "lon") if planar else _GEODETIC_KEYS
    if frame is None:
        return state, ["a position in lat / lon needs the mission's origin (lat, lon, alt)"]
    if "position" in state:
        return state, ["give either position or lat / lon, not both"]
    if planar and "alt" in state:
        return state, ["a planar mission (dims: 2) flies at takeoff_altitude: no alt"]
    missing = [k for k in needed if k not in state]
    if missing:
        return state, [f"a position in lat / lon needs {', '.join(needed)} (missing {missing[0]})"]
    values = [state[k] for k in needed]
    if not all(isinstance(v, int | float) and not isinstance(v, bool) for v in values):
        return state, [f"lat, lon and alt must be numbers (got {_show(values)})"]
    lat, lon = float(values[0]), float(values[1])
    if not (-90.0 <= lat <= 90.0 and -180.0 <= lon <= 180.0 and math.isfinite(sum(values))):
        return state, [f"lat / lon out of range (got {lat}, {lon})"]
    alt = float(values[2]) if not planar else frame.origin.alt
    ned = [float(x) for x in frame.to_ned(lat, lon, alt)]
    rest = {k: v for k, v in state.items() if k not in _GEODETIC_KEYS}
    return {**rest, "position": ned[:2] if planar else ned}, []


def parse_mission(data: dict[str, Any], source: str = "<mission>") -> Mission:
    """Validate a mission given as a dict (e.g. from YAML); raise :class:`MissionError`."""
    if not isinstance(data, dict):
        raise MissionError(
            [f"top level must be a mapping of mission fields (got {_kind_of(data)})"], source
        )
    too_big = _size_problem(data)
    if too_big:
        raise MissionError([too_big], source)
    depth = lim.depth_problem(data)
    if depth:
        raise MissionError([f"(top level): {depth}"], source)
    data, geodetic = _geodetic_positions(data)
    if geodetic:
        raise MissionError(geodetic, source)
    try:
        return Mission.model_validate(data)
    except ValidationError as exc:
        lines = _problem_lines(exc, data)
        # Field errors stop the Mission-level checks: report dimension problems anyway.
        lines += [f"{'.'.join(path)}: {msg}" for path, msg in _shape_problems(data)]
        raise MissionError(list(dict.fromkeys(lines)), source) from None


def _size_problem(data: dict[str, Any]) -> str:
    """The memory estimate of :func:`limits.size_problem` on raw data (defaults if unusable)."""

    def count(key: str) -> int:
        value = data.get(key)
        return len(value) if isinstance(value, list) else 0

    planner: dict[str, Any] = data["planner"] if isinstance(data.get("planner"), dict) else {}

    def setting(key: str, default: int, high: int) -> int:
        value = planner.get(key)
        return value if type(value) is int and 1 <= value <= high else default

    dims = data["dims"] if data.get("dims") in (2, 3) else 3
    degree = setting("degree", 8, MAX_DEGREE)
    segments = setting("segments", 1, MAX_SEGMENTS)
    n, obstacles = count("drones"), count("obstacles")
    problem = lim.size_problem(n, obstacles, dims, degree, segments)
    if problem and 1 < n <= lim.MAX_PLAN_DRONES:  # every pair too many: count the near ones
        # (only then: every replan parses its mission, and most fit with every pair counted)
        pairs = _near_pairs(data, dims)
        if pairs is not None:
            problem = lim.size_problem(n, obstacles, dims, degree, segments, pairs)
    return f"drones: {problem}" if problem else ""


def _near_pairs(data: dict[str, Any], dims: int) -> int | None:
    """:func:`limits.near_pairs` on raw data: None (every pair counts) unless every drone has
    a start and a goal position of ``dims`` plain numbers in the fleet frame."""
    ends: list[list[float]] = []
    for d in data["drones"]:
        for which in ("start", "goal"):
            state = d.get(which) if isinstance(d, dict) else None
            p = state.get("position") if isinstance(state, dict) else None
            if not (isinstance(p, list) and len(p) == dims and all(_plain_number(x) for x in p)):
                return None
            ends.append([float(x) for x in p])
    points = np.asarray(ends).reshape(-1, 2, dims)
    if not np.all(np.isfinite(points)):
        return None
    given = data.get("limits")
    limits: dict[str, Any] = given if isinstance(given, dict) else {}
    r, e = (limits.get(k) for k in ("safety_distance", "tracking_tolerance"))
    reach = lim.NEAR_REACH * (_magnitude(r) + 2 * _magnitude(e))
    return lim.near_pairs(points[:, 0], points[:, 1], reach)


def _magnitude(x: Any) -> float:
    """``|x|`` for a plain number, else 0."""
    return abs(float(x)) if _plain_number(x) else 0.0


def _plain_number(x: Any) -> bool:
    """A finite real number that is not a bool (an int too large for a float is not)."""
    if isinstance(x, bool) or not isinstance(x, int | float):
        return False
    try:
        return math.isfinite(float(x))
    except OverflowError:
        return False


def _kind_of(value: Any) -> str:
    if value is None:
        return "nothing: the document is empty"
    if isinstance(value, list):
        return "a list"
    if isinstance(value, str):
        return f"a string {_show(value)}"
    return f"{type(value).__name__} {_show(value)}"


class _Loader(yaml.SafeLoader):
    """Safe YAML loader that rejects duplicate keys, reads ``1e-3`` as a number and bounds
    the nesting depth and the size of the document with its aliases expanded."""

    def compose_node(self, parent: Any, index: Any) -> Any:
        """Compose as PyYAML does, refusing nesting beyond ``MAX_DEPTH`` as it is read."""
        self._depth = getattr(self, "_depth", 0) + 1
        try:
            if self._depth > lim.MAX_DEPTH:
                mark = self.peek_event().start_mark
                raise _LimitError(None, None, _TOO_DEEP, mark)
            return super().compose_node(parent, index)
        finally:
            self._depth -= 1

    def construct_document(self, node: Any) -> Any:
        """Check the expanded size and depth of the node graph before building objects."""
        _check_expansion(node, {}, set())
        return super().construct_document(node)


class _LimitError(yaml.MarkedYAMLError):
    """A document past one of the limits of :mod:`gcs_bezier.limits`."""


_TOO_DEEP = f"nested more than {lim.MAX_DEPTH} levels deep (aliases expanded)"


def _check_expansion(node: Any, sizes: dict[int, tuple[int, int]], active: set[int]) -> int:
    """Nodes under ``node`` with aliases expanded (memoized); a YAML error past the limits.

    ``sizes`` maps a node id to ``(nodes, depth)``; ``active`` holds the nodes being visited
    (an alias to one of them is a recursive document).
    """
    key = id(node)
    if key in sizes:
        return sizes[key][0]
    if key in active:
        raise _LimitError(
            None, None, "recursive alias (an alias inside its own anchor)", node.start_mark
        )
    children: list[Any] = []
    if isinstance(node, yaml.SequenceNode):
        children = list(node.value)
    elif isinstance(node, yaml.MappingNode):
        children = [n for pair in node.value for n in pair]
    active.add(key)
    count, depth = 1, 1
    for child in children:
        count += _check_expansion(child, sizes, active)
        depth = max(depth, sizes[id(child)][1] + 1)
        if depth > lim.MAX_DEPTH:
            raise _LimitError(None, None, _TOO_DEEP, node.start_mark)
        if count > lim.MAX_NODES:
            raise _LimitError(
                None,
                None,
                f"more than {lim.MAX_NODES:,} values with aliases expanded (an alias bomb?)",
                node.start_mark,
            )
    active.discard(key)
    sizes[key] = (count, depth)
    return count


def _construct_mapping(loader: _Loader, node: yaml.MappingNode) -> dict[Any, Any]:
    """Like PyYAML's mapping constructor, but a key written twice is an error.

    Keys brought in by a merge (``<<: *defaults``) may still be overridden.
    """
    seen: set[Any] = set()
    for key_node, _ in node.value:
        if key_node.tag == "tag:yaml.org,2002:merge":
            continue
        key = loader.construct_object(key_node, deep=True)
        try:
            duplicate = key in seen
        except TypeError:
            raise yaml.constructor.ConstructorError(
                "while constructing a mapping",
                node.start_mark,
                "found an unhashable key",
                key_node.start_mark,
            ) from None
        if duplicate:
            raise yaml.constructor.ConstructorError(
                "while constructing a mapping",
                node.start_mark,
                f"found duplicate key {key!r}",
                key_node.start_mark,
            )
        seen.add(key)
    return yaml.constructor.SafeConstructor.construct_mapping(loader, node, deep=True)


_Loader.add_constructor(yaml.resolver.BaseResolver.DEFAULT_MAPPING_TAG, _construct_mapping)
# YAML 1.1 (PyYAML) reads 1e-3 as a string; accept exponent floats without a dot (YAML 1.2).
_Loader.add_implicit_resolver(
    "tag:yaml.org,2002:float",
    re.compile(r"^[-+]?(?:[0-9][0-9_]*)(?:\.[0-9_]*)?[eE][-+]?[0-9]+$"),
    list("-+0123456789"),
)


def _yaml_problem(exc: yaml.YAMLError, text: str) -> str:
    """One line for a YAML error, with the line and column (counting from 1)."""

    def at(mark: Any) -> str:
        return f"line {mark.line + 1}, column {mark.column + 1}"

    if isinstance(exc, yaml.reader.ReaderError):
        line = text.count("\n", 0, exc.position) + 1
        column = exc.position - (text.rfind("\n", 0, exc.position) + 1) + 1
        code = exc.character if isinstance(exc.character, int) else ord(exc.character)
        return f"line {line}, column {column}: YAML error: {exc.reason} (character U+{code:04X})"
    if not isinstance(exc, yaml.MarkedYAMLError):
        return f"YAML error: {exc}"
    mark = exc.problem_mark or exc.context_mark
    where = f"{at(mark)}: " if mark is not None else ""
    problem = exc.problem or "invalid YAML"
    if isinstance(exc, _LimitError):
        return f"{where}{problem}"
    if problem.startswith("found duplicate key"):
        key = problem.removeprefix("found duplicate key ")
        return f"{where}duplicate key {key}: a key may appear only once in a mapping"
    context = ""
    if exc.context:
        started = ""
        if exc.context_mark is not None and exc.context_mark is not mark:
            started = f" started at {at(exc.context_mark)}"
        context = f" ({exc.context}{started})"
    return f"{where}YAML syntax error: {problem}{context}"


def load_mission(path: str | os.PathLike[str]) -> Mission:
    """Read and validate a YAML mission file; raise :class:`MissionError` on any problem."""
    source = os.fspath(path)
    try:
        text = lim.read_bounded(source).decode("utf-8")
    except FileNotFoundError:
        raise MissionError(["file not found"], source) from None
    except IsADirectoryError:
        raise MissionError(["is a directory, not a mission file"], source) from None
    except UnicodeDecodeError as exc:
        raise MissionError([f"not UTF-8 text ({exc.reason} at byte {exc.start})"], source) from None
    except lim.FileTooLarge as exc:
        raise MissionError([str(exc)], source) from None
    except OSError as exc:
        raise MissionError([f"cannot read file: {exc.strerror or exc}"], source) from None
    try:
        data = yaml.load(text, Loader=_Loader)  # _Loader is a SafeLoader
    except yaml.YAMLError as exc:
        raise MissionError([_yaml_problem(exc, text)], source) from None
    except ValueError as exc:  # an integer longer than Python's int-str limit
        raise MissionError([lim.int_limit_message(exc)], source) from None
    return parse_mission(data, source)


def mission_to_dict(m: Mission) -> dict[str, Any]:
    """Plain dict (lists, floats, strings; no ``None``) that :func:`parse_mission` accepts.

    Suitable for ``yaml.safe_dump``; ``parse_mission(mission_to_dict(m)) == m``.
    """
    return m.model_dump(mode="json", exclude_none=True)
