"""Plans: per-drone piecewise Bézier trajectories, sampling, and the JSON plan format.

The JSON format (``docs/plan-format.md``) is meant to be checked without this code: times are
absolute seconds from mission start and each segment carries its own control points.
"""

from __future__ import annotations

import json
import math
import os
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from . import bezier

PLAN_FORMAT_VERSION = 1


class PlanFormatError(ValueError):
    """A plan file that cannot be read; the message says where and why."""


@dataclass(frozen=True)
class BezierSegment:
    """One Bézier piece over ``[t0, t0 + duration]`` (absolute mission seconds)."""

    t0: float
    duration: float
    control_points: np.ndarray  # (n + 1, d)

    @property
    def degree(self) -> int:
        return self.control_points.shape[0] - 1

    @property
    def t1(self) -> float:
        return self.t0 + self.duration

    def derivative_points(self, order: int) -> np.ndarray:
        """Control points of the ``order``-th time derivative (eq. 21)."""
        return bezier.derivative(self.control_points, order, self.duration)


@dataclass
class Trajectory:
    """A drone's trajectory: Bézier segments back to back in time."""

    id: str
    segments: list[BezierSegment]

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
        out = np.zeros(t.shape + (self.dims,))
        starts = np.array([s.t0 for s in self.segments])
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
            if isinstance(v, bool) or not isinstance(v, int | float):
                raise PlanFormatError(f"{where}.{name}: expected a number (got {v!r})")
            if not math.isfinite(v):
                raise PlanFormatError(f"{where}.{name}: must be a finite number (got {v})")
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
        if data.get("version") != PLAN_FORMAT_VERSION:
            raise bad(f"version must be {PLAN_FORMAT_VERSION} (got {data.get('version')!r})")
        dims = data.get("dims")
        if dims not in (2, 3):
            raise bad(f"dims must be 2 or 3 (got {dims!r})")
        drones = data.get("drones")
        if not isinstance(drones, list) or not drones:
            raise bad("drones must be a non-empty list")
        trajectories = []
        for i, d in enumerate(drones):
            did = d.get("id", f"#{i}") if isinstance(d, dict) else f"#{i}"
            segs = d.get("segments") if isinstance(d, dict) else None
            if not isinstance(segs, list) or not segs:
                raise bad(f"drones[{did}].segments must be a non-empty list")
            segments = []
            for k, s in enumerate(segs):
                where = f"drones[{did}].segments[{k}]"
                try:
                    cp = np.asarray(s["control_points"], dtype=float)
                    t0, dur = float(s["t0"]), float(s["duration"])
                except (KeyError, TypeError, ValueError) as exc:
                    raise bad(f"{where}: needs t0, duration and control_points ({exc})") from None
                if cp.ndim != 2 or cp.shape[1] != dims or cp.shape[0] < 2:
                    raise bad(f"{where}.control_points must be a list of {dims}-vectors")
                if not (np.all(np.isfinite(cp)) and np.isfinite(t0) and dur > 0):
                    raise bad(f"{where}: values must be finite and duration > 0")
                segments.append(BezierSegment(t0, dur, cp))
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
            with open(path, encoding="utf-8") as fh:
                data = json.load(fh)
        except OSError as exc:
            raise PlanFormatError(f"{path}: cannot read plan ({exc.strerror})") from None
        except UnicodeDecodeError as exc:
            raise PlanFormatError(f"{path}: not a JSON text file ({exc.reason})") from None
        except json.JSONDecodeError as exc:
            raise PlanFormatError(f"{path}: not valid JSON ({exc})") from None
        return cls.from_dict(data, source=str(path))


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


PAIR_CHUNK = 256  # drone pairs per numpy block: bounds the memory of a 200-drone fleet


def min_pair_distance(pos: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per instant, the smallest distance over all drone pairs and which pair it is.

    ``pos`` is ``(D, T, d)``; returns ``(dmin (T,), a (T,), b (T,))`` (drone indices).
    """
    n_drones, n_t, _ = pos.shape
    dmin = np.full(n_t, np.inf)
    a = np.zeros(n_t, dtype=int)
    b = np.zeros(n_t, dtype=int)
    ii, jj = np.triu_indices(n_drones, 1)
    for s in range(0, len(ii), PAIR_CHUNK):
        ci, cj = ii[s : s + PAIR_CHUNK], jj[s : s + PAIR_CHUNK]
        dist = np.linalg.norm(pos[ci] - pos[cj], axis=-1)  # (P, T)
        k = dist.argmin(axis=0)
        best = dist[k, np.arange(n_t)]
        better = best < dmin
        dmin[better] = best[better]
        a[better], b[better] = ci[k[better]], cj[k[better]]
    return dmin, a, b
