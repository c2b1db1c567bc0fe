"""What the checker found: per pair, bound and fence axis, and the report text with its verdict."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from ..plan import Certified

__all__ = ["AXIS_NAMES", "BoundResult", "CheckReport", "FenceResult", "PairResult", "fmt_point"]


@dataclass
class PairResult:
    """Closest approach of a drone to another drone or to an obstacle."""

    a: str
    b: str
    kind: str  # "drone" or "obstacle"
    min_distance: float  # attained, within tol of the true minimum over continuous time
    lower_bound: float  # certified: the distance is never below this
    t_min: float  # mission time (s) where min_distance is attained
    required: float  # safety distance (drone) or obstacle radius (obstacle)
    ok: bool

    @property
    def margin(self) -> float:
        return self.min_distance - self.required


@dataclass
class BoundResult:
    """Largest ``|v|`` or ``|a|`` along one axis for one drone."""

    drone: str
    quantity: str  # "velocity" or "acceleration"
    axis: int
    max_abs: float  # attained, within tol of the true maximum over continuous time
    limit: float
    ok: bool
    t_max: float  # mission time (s) where max_abs is attained
    upper_bound: float = math.nan  # certified: |quantity| never exceeds this


AXIS_NAMES = "xyz"


@dataclass
class FenceResult:
    """Extent of one position coordinate of one drone against the geofence."""

    drone: str
    axis: int
    min_value: float  # attained, within tol of the true minimum over continuous time
    max_value: float  # attained, within tol of the true maximum
    lower_bound: float  # certified: the coordinate never goes below this
    upper_bound: float  # certified: the coordinate never goes above this
    t_min: float  # mission time (s) where min_value is attained
    t_max: float  # mission time (s) where max_value is attained
    fence_min: float
    fence_max: float
    ok: bool  # certified: never more than tol outside [fence_min, fence_max]

    @property
    def margin(self) -> float:
        """Distance (m) kept inside the box on this axis at worst; negative: outside."""
        return min(self.min_value - self.fence_min, self.fence_max - self.max_value)


@dataclass
class CheckReport:
    """Everything the checker found; ``ok`` is the certification verdict."""

    pairs: list[PairResult] = field(default_factory=list)
    bounds: list[BoundResult] = field(default_factory=list)
    problems: list[str] = field(default_factory=list)
    min_separation: float = math.inf
    min_obstacle_clearance: float = math.inf
    t_end: float = 0.0
    #: per drone and axis, when the mission has a geofence (empty otherwise)
    geofence: list[FenceResult] = field(default_factory=list)
    #: worst ``FenceResult.margin`` (m, negative: outside the box); inf without a geofence
    min_geofence_margin: float = math.inf
    #: R, the tracking budget e and the separation R + 2e checked (None: not recorded)
    certified: Certified | None = None

    @property
    def tracking_tolerance(self) -> float:
        """The tracking budget e the plan was checked with (0 without one)."""
        return self.certified.tracking_tolerance if self.certified is not None else 0.0

    @property
    def ok(self) -> bool:
        return (
            all(p.ok for p in self.pairs)
            and all(b.ok for b in self.bounds)
            and all(f.ok for f in self.geofence)
            and not self.problems
        )

    @property
    def worst_geofence(self) -> FenceResult | None:
        """The drone axis that comes nearest to (or goes farthest out of) the geofence."""
        return min(self.geofence, key=lambda f: f.margin, default=None)

    def verdict(self) -> str:
        if self.ok:
            return "CERTIFIED"
        why = []
        bad_pairs = [p for p in self.pairs if not p.ok]
        n_drone = sum(p.kind == "drone" for p in bad_pairs)
        n_obst = len(bad_pairs) - n_drone
        e = self.tracking_tolerance
        if n_drone:
            what = "the safety distance" if e == 0 else "R + 2e"
            why.append(f"{n_drone} drone pair(s) closer than {what}")
        if n_obst:
            what = "an obstacle" if e == 0 else "an obstacle's radius + e"
            why.append(f"{n_obst} drone-obstacle pair(s) inside {what}")
        n_bounds = sum(not b.ok for b in self.bounds)
        if n_bounds:
            why.append(f"{n_bounds} velocity/acceleration bound(s) exceeded")
        n_out = len({f.drone for f in self.geofence if not f.ok})
        if n_out:
            why.append(f"{n_out} drone(s) leave the geofence")
        if self.problems:
            why.append(f"{len(self.problems)} problem(s)")
        return "NOT CERTIFIED: " + "; ".join(why)

    def table(self, max_pairs: int = 20, max_drones_listed: int = 8, max_problems: int = 40) -> str:
        """Human-readable report ending with the verdict line."""
        out: list[str] = []
        c = self.certified
        if c is not None and c.tracking_tolerance > 0:
            out.append(
                f"Tracking budget: e = {c.tracking_tolerance:g} m; checked: separation >= "
                f"{c.separation:g} m = R {c.safety_distance:g} m + 2e, obstacle radii + e, "
                "geofence shrunk by e"
            )
        n_drone_pairs = sum(p.kind == "drone" for p in self.pairs)
        out.append(
            f"Separation: {n_drone_pairs} drone pairs, {len(self.pairs) - n_drone_pairs} "
            f"drone-obstacle pairs over [0, {self.t_end:.3f}] s "
            f"(min separation {_fmt(self.min_separation)} m"
            + (
                f", min obstacle clearance {_fmt(self.min_obstacle_clearance)} m)"
                if math.isfinite(self.min_obstacle_clearance)
                else ")"
            )
        )
        if self.pairs:
            hdr = (
                f"  {'kind':<8} {'a':<10} {'b':<10} {'min_dist':>11} {'lower':>11} "
                f"{'required':>9} {'margin':>11} {'t_min':>9}  ok"
            )
            out.append(hdr)
            worst = sorted(self.pairs, key=lambda p: (p.ok, p.margin))
            for p in worst[:max_pairs]:
                out.append(
                    f"  {p.kind:<8} {p.a:<10} {p.b:<10} {p.min_distance:11.6f} "
                    f"{p.lower_bound:11.6f} {p.required:9.3f} {p.margin:+11.6f} "
                    f"{p.t_min:9.3f}  {'ok' if p.ok else 'FAIL'}"
                )
            rest = worst[max_pairs:]
            if rest:
                n_bad = sum(not p.ok for p in rest)
                tail = "all ok" if n_bad == 0 else f"{n_bad} of them FAIL"
                out.append(f"  ... {len(rest)} more pairs, {tail}")
        if self.bounds:
            drones = list(dict.fromkeys(b.drone for b in self.bounds))
            out.append("Bounds (max |value| per axis over continuous time):")
            out.append(
                f"  {'drone':<10} {'quantity':<12} {'axis':>4} {'max_abs':>11} "
                f"{'limit':>9} {'t_max':>9}  ok"
            )
            more = 0
            if len(drones) <= max_drones_listed:
                rank = {d: i for i, d in enumerate(drones)}
                rows = sorted(self.bounds, key=lambda b: rank[b.drone])  # stable: per drone
            else:
                out.append(f"  (worst per quantity and axis over {len(drones)} drones)")
                worst_b: dict[tuple[str, int], BoundResult] = {}
                for b in self.bounds:
                    key = (b.quantity, b.axis)
                    cur = worst_b.get(key)
                    if cur is None or _ratio(b) > _ratio(cur):
                        worst_b[key] = b
                rows = list(worst_b.values())
                failing = sorted(
                    (b for b in self.bounds if not b.ok and b not in rows), key=_ratio, reverse=True
                )
                rows += failing[:max_pairs]
                more = len(failing) - len(failing[:max_pairs])
            for b in rows:
                out.append(
                    f"  {b.drone:<10} {b.quantity:<12} {b.axis:>4} {b.max_abs:11.6f} "
                    f"{b.limit:9.3f} {b.t_max:9.3f}  {'ok' if b.ok else 'FAIL'}"
                )
            if more:
                out.append(f"  ... {more} more bounds exceeded")
        if self.geofence:
            out.extend(self._geofence_table(max_pairs, max_drones_listed))
        if self.problems:
            out.append(f"Problems ({len(self.problems)}):")
            out.extend(f"  - {msg}" for msg in self.problems[:max_problems])
            if len(self.problems) > max_problems:
                out.append(f"  ... {len(self.problems) - max_problems} more problems")
        out.append(self.verdict())
        return "\n".join(out)

    def _geofence_table(self, max_rows: int, max_drones_listed: int) -> list[str]:
        worst = self.worst_geofence
        assert worst is not None
        lo = [f.fence_min for f in self.geofence if f.drone == worst.drone]
        hi = [f.fence_max for f in self.geofence if f.drone == worst.drone]
        out = [
            f"Geofence: min {fmt_point(np.asarray(lo))}, max {fmt_point(np.asarray(hi))} "
            f"(worst margin {worst.margin:+.6f} m: drone {worst.drone}, axis "
            f"{AXIS_NAMES[worst.axis]})",
            f"  {'drone':<10} {'axis':>4} {'min':>11} {'max':>11} {'fence_min':>10} "
            f"{'fence_max':>10} {'margin':>11}  ok",
        ]
        drones = list(dict.fromkeys(f.drone for f in self.geofence))
        rows = self.geofence
        if len(drones) > max_drones_listed:  # the worst ones, failures first
            rows = sorted(self.geofence, key=lambda f: (f.ok, f.margin))[:max_rows]
            out.append(f"  (worst {len(rows)} of {len(self.geofence)} drone axes)")
        for f in rows:
            out.append(
                f"  {f.drone:<10} {AXIS_NAMES[f.axis]:>4} {f.min_value:11.6f} {f.max_value:11.6f} "
                f"{f.fence_min:10.3f} {f.fence_max:10.3f} {f.margin:+11.6f}  "
                f"{'ok' if f.ok else 'FAIL'}"
            )
        rest = len(self.geofence) - len(rows)
        if rest:
            n_bad = sum(not f.ok for f in self.geofence) - sum(not f.ok for f in rows)
            out.append(f"  ... {rest} more, " + (f"{n_bad} of them FAIL" if n_bad else "all ok"))
        return out


def _ratio(b: BoundResult) -> float:
    return b.max_abs / b.limit if b.limit > 0 else math.inf


def _fmt(x: float) -> str:
    return "inf" if math.isinf(x) else f"{x:.6f}"


def fmt_point(x: np.ndarray) -> str:
    return "(" + ", ".join(f"{v:.6g}" for v in x) + ")"
