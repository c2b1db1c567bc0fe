"""Plans: per-drone piecewise Bézier trajectories, sampling, and the JSON plan format.

The JSON format (``docs/plan-format.md``) is meant to be checked without this code: times are
absolute seconds from mission start and each segment carries its own control points.
"""

from __future__ import annotations

import bisect
import json
import math
import os
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from . import bezier
from . import limits as lim
from .boxes import pair_indices
from .errors import GcsBezierError

PLAN_FORMAT_VERSION = 1


class PlanFormatError(GcsBezierError, ValueError):
    """A plan file that cannot be read; the message says where and why."""


@dataclass(frozen=True)
class BezierSegment:
    """One Bézier piece over ``[t0, t0 + duration]`` (absolute mission seconds)."""

    t0: float
    duration: float
    control_points: np.ndarray  # (n + 1, d)
    #: derivative control points by order, worked out once (control_points are not changed
    #: once a plan is made)
    _derivatives: dict[int, np.ndarray] = field(
        default_factory=dict, init=False, repr=False, compare=False
    )

    @property
    def degree(self) -> int:
        return self.control_points.shape[0] - 1

    @property
    def t1(self) -> float:
        return self.t0 + self.duration

    def derivative_points(self, order: int) -> np.ndarray:
        """Control points of the ``order``-th time derivative (eq. 21), kept once worked out
        (the setpoint path asks for velocity and acceleration at every tick)."""
        d = self._derivatives.get(order)
        if d is None:
            d = bezier.derivative(self.control_points, order, self.duration)
            d.setflags(write=False)  # shared by every later caller
            self._derivatives[order] = d
        return d


@dataclass
class Trajectory:
    """A drone's trajectory: Bézier segments back to back in time."""

    id: str
    segments: list[BezierSegment]
    _starts: list[float] = field(default_factory=list, init=False, repr=False, compare=False)

    @property
    def t_start(self) -> float:
        return self.segments[0].t0

    @property
    def t_end(self) -> float:
        return self.segments[-1].t1

    @property
    def dims(self) -> int:
        return self.segments[0].control_points.shape[1]

    def sample(self, t: np.ndarray | float, order: int = 0) -> np.ndarray:
        """Position (``order=0``), velocity (1) or acceleration (2) at times ``t``.

        Vectorized over ``t``; returns ``t.shape + (d,)``. Outside ``[t_start, t_end]`` the
        trajectory holds its end state (position frozen, zero derivatives).
        """
        t = np.asarray(t, dtype=float)
        if t.ndim == 0:
            return self._sample_one(float(t), order)
        out = np.zeros(t.shape + (self.dims,))
        starts = np.array(self._segment_starts())
        idx = np.clip(np.searchsorted(starts, t, side="right") - 1, 0, len(self.segments) - 1)
        for k, seg in enumerate(self.segments):
            mask = idx == k
            if not mask.any():
                continue
            tau = np.clip((t[mask] - seg.t0) / seg.duration, 0.0, 1.0)
            cp = seg.derivative_points(order) if order else seg.control_points
            out[mask] = bezier.evaluate(cp, tau)
        if order:
            out[(t < self.t_start) | (t > self.t_end)] = 0.0
        return out

    def _segment_starts(self) -> list[float]:
        """Each segment's ``t0``, kept (the receive and setpoint paths ask at every message)."""
        if len(self._starts) != len(self.segments):
            self._starts[:] = [s.t0 for s in self.segments]
        return self._starts

    def _sample_one(self, t: float, order: int) -> np.ndarray:
        """:meth:`sample` at one instant (the receive and setpoint paths ask one at a time):
        the segment by bisection, the point as Bernstein weights times control points (eq. 7)."""
        segs = self.segments
        if order and not segs[0].t0 <= t <= segs[-1].t1:
            return np.zeros(self.dims)
        k = min(max(bisect.bisect_right(self._segment_starts(), t) - 1, 0), len(segs) - 1)
        seg = segs[k]
        tau = min(max((t - seg.t0) / seg.duration, 0.0), 1.0)
        cp = seg.derivative_points(order) if order else seg.control_points
        return bezier.bernstein(cp.shape[0] - 1, tau) @ cp

    def position(self, t: np.ndarray | float) -> np.ndarray:
        return self.sample(t, 0)

    def velocity(self, t: np.ndarray | float) -> np.ndarray:
        return self.sample(t, 1)

    def acceleration(self, t: np.ndarray | float) -> np.ndarray:
        return self.sample(t, 2)


#: the fields of a plan's ``certified`` record, in file order
CERTIFIED_FIELDS = (
    "safety_distance",
    "tracking_tolerance",
    "separation",
    "obstacle_margin",
    "geofence_margin",
)


@dataclass(frozen=True)
class Certified:
    """What a plan was certified for (metres): with the mission's safety distance R and the
    tracking budget e, plans ``separation = R + 2e`` apart, ``obstacle_margin = e`` outside
    every obstacle radius and ``geofence_margin = e`` inside every geofence wall, so that
    drones each within e of their plan stay R apart, clear of obstacles and in the fence."""

    safety_distance: float
    tracking_tolerance: float
    separation: float
    obstacle_margin: float
    geofence_margin: float

    @classmethod
    def of(cls, safety_distance: float, tracking_tolerance: float) -> Certified:
        """The record for R and e: separation R + 2e, margins e."""
        r, e = float(safety_distance), float(tracking_tolerance)
        return cls(r, e, r + 2.0 * e, e, e)

    def to_dict(self) -> dict[str, float]:
        return {name: float(getattr(self, name)) for name in CERTIFIED_FIELDS}

    @classmethod
    def from_dict(cls, data: Any, where: str = "certified") -> Certified:
        """Strict: a JSON object of exactly these finite numbers, consistent with R and e."""
        if not isinstance(data, dict):
            raise PlanFormatError(f"{where} must be a JSON object")
        unknown = sorted(set(data) - set(CERTIFIED_FIELDS))
        if unknown:
            raise PlanFormatError(
                f"{where}: unknown field {unknown[0]!r} (allowed: {', '.join(CERTIFIED_FIELDS)})"
            )
        values: dict[str, float] = {}
        for name in CERTIFIED_FIELDS:
            if name not in data:
                raise PlanFormatError(f"{where}: missing field {name!r}")
            v = data[name]
            problem = lim.number_problem(v, -math.inf, math.inf)
            if problem:
                raise PlanFormatError(f"{where}.{name}: {problem}")
            if v < 0 or (name == "safety_distance" and v == 0):
                op = "> 0" if name == "safety_distance" else ">= 0"
                raise PlanFormatError(f"{where}.{name}: must be {op} (got {v})")
            values[name] = float(v)
        want = cls.of(values["safety_distance"], values["tracking_tolerance"])
        for name in ("separation", "obstacle_margin", "geofence_margin"):
            if abs(values[name] - getattr(want, name)) > 1e-9 * max(1.0, getattr(want, name)):
                raise PlanFormatError(
                    f"{where}.{name}: {values[name]} does not match safety_distance "
                    f"{values['safety_distance']} and tracking_tolerance "
                    f"{values['tracking_tolerance']} (expected {getattr(want, name)})"
                )
        return cls(**values)


@dataclass
class Plan:
    """A fleet plan as written to and read from plan JSON.

    ``certified`` (None in plan files written before it existed) says what the plan was
    certified for: R, the tracking budget e and the separation R + 2e.
    """

    mission: str
    frame: str
    dims: int
    trajectories: list[Trajectory]
    stats: dict[str, Any] = field(default_factory=dict)
    certified: Certified | None = None

    def trajectory(self, drone_id: str) -> Trajectory:
        for tr in self.trajectories:
            if tr.id == drone_id:
                return tr
        raise KeyError(f"no drone {drone_id!r} in plan")

    @property
    def t_end(self) -> float:
        return max(tr.t_end for tr in self.trajectories)

    def to_dict(self) -> dict[str, Any]:
        return {
            "version": PLAN_FORMAT_VERSION,
            "mission": self.mission,
            "frame": self.frame,
            "dims": self.dims,
            "drones": [
                {
                    "id": tr.id,
                    "segments": [
                        {
                            "t0": float(s.t0),
                            "duration": float(s.duration),
                            "control_points": s.control_points.tolist(),
                        }
                        for s in tr.segments
                    ],
                }
                for tr in self.trajectories
            ],
            "stats": _jsonable(self.stats),
        } | ({} if self.certified is None else {"certified": self.certified.to_dict()})

    def save(self, path: str | os.PathLike) -> None:
        with open(path, "w", encoding="utf-8") as fh:
            json.dump(self.to_dict(), fh, indent=1)
            fh.write("\n")

    @classmethod
    def from_dict(cls, data: Any, source: str = "<plan>") -> Plan:
        def bad(msg: str) -> PlanFormatError:
            return PlanFormatError(f"{source}: {msg}")

        if not isinstance(data, dict):
            raise bad("top level must be a JSON object")
        version = data.get("version")
        if type(version) is not int or version != PLAN_FORMAT_VERSION:
            raise bad(f"version must be {PLAN_FORMAT_VERSION} (got {_brief(version)})")
        dims = data.get("dims")
        if type(dims) is not int or dims not in (2, 3):
            raise bad(f"dims must be 2 or 3 (got {_brief(dims)})")
        drones = data.get("drones")
        if not isinstance(drones, list) or not drones:
            raise bad("drones must be a non-empty list")
        if len(drones) > lim.MAX_PLAN_DRONES:
            raise bad(f"drones: more than {lim.MAX_PLAN_DRONES} drones")
        trajectories: list[Trajectory] = []
        for i, d in enumerate(drones):
            did = d.get("id", f"#{i}") if isinstance(d, dict) else f"#{i}"
            if not isinstance(did, str):
                raise bad(f"drones[{i}].id must be a string (got {_brief(did)})")
            segs = d.get("segments") if isinstance(d, dict) else None
            if not isinstance(segs, list) or not segs:
                raise bad(f"drones[{did}].segments must be a non-empty list")
            if len(segs) > lim.MAX_PLAN_SEGMENTS:
                raise bad(f"drones[{did}]: more than {lim.MAX_PLAN_SEGMENTS} segments")
            segments = []
            for k, s in enumerate(segs):
                where = f"drones[{did}].segments[{k}]"
                try:
                    segments.append(_segment(s, int(dims)))
                except PlanFormatError as exc:
                    raise bad(f"{where}{exc}") from None
            if any(tr.id == str(did) for tr in trajectories):
                raise bad(f"drones[{did}]: the id appears twice")
            trajectories.append(Trajectory(str(did), segments))
        stats = data.get("stats") or {}
        if not isinstance(stats, dict):
            raise bad("stats must be a JSON object")
        certified = None
        if data.get("certified") is not None:
            try:
                certified = Certified.from_dict(data["certified"])
            except PlanFormatError as exc:
                raise bad(str(exc)) from None
        return cls(
            mission=str(data.get("mission", "")),
            frame=str(data.get("frame", "ned")),
            dims=int(dims),
            trajectories=trajectories,
            stats=dict(stats),
            certified=certified,
        )

    @classmethod
    def load(cls, path: str | os.PathLike) -> Plan:
        try:
            data = json.loads(lim.read_bounded(path).decode("utf-8"))
        except OSError as exc:
            raise PlanFormatError(f"{path}: cannot read plan ({exc.strerror})") from None
        except UnicodeDecodeError as exc:
            raise PlanFormatError(f"{path}: not a JSON text file ({exc.reason})") from None
        except json.JSONDecodeError as exc:
            raise PlanFormatError(f"{path}: not valid JSON ({exc})") from None
        except RecursionError:
            raise PlanFormatError(f"{path}: nested more than {lim.MAX_DEPTH} levels") from None
        except lim.FileTooLarge as exc:
            raise PlanFormatError(f"{path}: {exc}") from None
        except ValueError as exc:  # an integer longer than Python's int-str limit
            raise PlanFormatError(f"{path}: {lim.int_limit_message(exc)}") from None
        depth = lim.depth_problem(data)
        if depth:
            raise PlanFormatError(f"{path}: {depth}")
        return cls.from_dict(data, source=str(path))


def _brief(value: Any) -> str:
    """A short, safe rendering of a bad value."""
    if isinstance(value, int) and value.bit_length() > 100:
        return "a huge integer"
    text = repr(value)
    return text if len(text) <= 40 else text[:37] + "..."


def _number(value: Any, low: float, high: float, where: str) -> float:
    """``value`` as a float if it is a JSON number (not a string or boolean) in range."""
    problem = lim.number_problem(value, low, high)
    if problem:
        raise PlanFormatError(f"{where}: {problem}")
    return float(value)


def _segment(s: Any, dims: int) -> BezierSegment:
    """One segment object, strictly typed and bounded; errors start with the field path."""
    if not isinstance(s, dict) or not {"t0", "duration", "control_points"} <= set(s):
        raise PlanFormatError(": needs t0, duration and control_points")
    t0 = _number(s["t0"], 0.0, lim.MAX_DURATION, ".t0")
    dur = _number(s["duration"], lim.MIN_SEGMENT_DURATION, lim.MAX_DURATION, ".duration")
    pts = s["control_points"]
    n_max = lim.MAX_CONTROL_POINTS
    shape_ok = isinstance(pts, list) and 2 <= len(pts) <= n_max
    if not shape_ok or not all(isinstance(p, list) and len(p) == dims for p in pts):
        raise PlanFormatError(
            f".control_points must be a list of 2 to {n_max} points of {dims} numbers"
        )
    big = lim.MAX_POSITION
    cp = [[_number(x, -big, big, f".control_points[{i}]") for x in p] for i, p in enumerate(pts)]
    return BezierSegment(t0, dur, np.asarray(cp, dtype=float))


def _jsonable(value: Any) -> Any:
    if isinstance(value, dict):
        return {str(k): _jsonable(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_jsonable(v) for v in value]
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, np.generic):
        return value.item()
    return value


def fleet_positions(trajectories: list[Trajectory], t: np.ndarray) -> np.ndarray:
    """Positions ``(N, K, d)`` of ``N`` trajectories at the same times ``t (K,)``, each as
    :meth:`Trajectory.position` gives them. The trajectories of a fleet plan share their
    segment times, so those that do are evaluated together: per instant, the Bernstein weights
    of its segment (eq. 8) times every trajectory's control points of that segment (eq. 7)."""
    t = np.asarray(t, dtype=float)
    out = np.empty((len(trajectories), t.size, trajectories[0].dims))
    groups: dict[tuple[tuple[float, float, int], ...], list[int]] = {}
    for i, tr in enumerate(trajectories):
        key = tuple((s.t0, s.duration, s.degree) for s in tr.segments)
        groups.setdefault(key, []).append(i)
    for key, members in groups.items():
        degree = key[0][2]
        if any(k[2] != degree for k in key):  # pieces of several degrees: one at a time
            for i in members:
                out[i] = trajectories[i].position(t)
            continue
        starts = np.array([k[0] for k in key])
        durations = np.array([k[1] for k in key])
        idx = np.clip(np.searchsorted(starts, t, side="right") - 1, 0, len(key) - 1)
        tau = np.clip((t - starts[idx]) / durations[idx], 0.0, 1.0)
        cps = np.array([[s.control_points for s in trajectories[i].segments] for i in members])
        out[members] = np.einsum("kc,gkcd->gkd", bezier.bernstein(degree, tau), cps[:, idx])
    return out


PAIR_CHUNK = 256  # drone pairs per numpy block: bounds the memory of a 200-drone fleet


def min_pair_distance(pos: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per instant, the smallest distance over all drone pairs and which pair it is.

    ``pos`` is ``(D, T, d)``; returns ``(dmin (T,), a (T,), b (T,))`` (drone indices).
    """
    n_drones, n_t, _ = pos.shape
    dmin = np.full(n_t, np.inf)
    a = np.zeros(n_t, dtype=int)
    b = np.zeros(n_t, dtype=int)
    ii, jj = pair_indices(n_drones)
    for s in range(0, len(ii), PAIR_CHUNK):
        ci, cj = ii[s : s + PAIR_CHUNK], jj[s : s + PAIR_CHUNK]
        dist = np.linalg.norm(pos[ci] - pos[cj], axis=-1)  # (P, T)
        k = dist.argmin(axis=0)
        best = dist[k, np.arange(n_t)]
        better = best < dmin
        dmin[better] = best[better]
        a[better], b[better] = ci[k[better]], cj[k[better]]
    return dmin, a, b
