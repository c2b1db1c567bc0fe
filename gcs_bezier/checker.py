"""Exact, planner-independent checker of a plan against its mission.

Nothing here trusts the planner: the plan's ``stats`` are never read, and every claim is
re-derived from the control points with Bézier algebra (``bezier.py``) only.

* Separation: on every time interval between consecutive breakpoints (union of all segment
  breaks), each drone's curve is re-expressed as one Bézier piece (eq. 12), so the relative
  curve ``r = p_i - p_j`` is a single Bézier curve and ``||r||^2`` (eq. 23) is a scalar Bézier of
  degree ``2 n`` with exact control points. Its true minimum over continuous time is found by
  branch and bound on de Casteljau subdivision (:func:`min_of_bezier`): the convex-hull property
  (partition of unity, eq. 9) bounds each piece from below, values at piece ends are attained.
* Obstacles: the same with ``c(t) = center + velocity * t`` (degree 1 in ``t``), elevated to the
  drone's degree (eq. 14); cylinders are infinite vertical, so only x, y count.
* Bounds: the true maximum of ``|v|`` and ``|a|`` per axis over every segment, from the
  derivative curves (eq. 20-21) by the same branch and bound on ``+f`` and ``-f``.
* Geofence (when the mission has one): the true minimum and maximum of each position
  coordinate of every drone, by the same branch and bound on ``+x`` and ``-x`` (the position
  is the derivative of order 0), against the box.
* Structure: boundary conditions, back-to-back segments, C2 joins, drone sets, dims.
* Tracking budget: with a tracking tolerance e (``limits.tracking_tolerance``, or the
  ``tracking_tolerance`` argument), all of the above is checked against the budgeted mission
  (``budget.budgeted``): separation ``R + 2e``, obstacle radii ``+ e``, geofence shrunk by
  ``e``; ``CheckReport.certified`` records R, e and the separation certified.

Equation numbers refer to Sabetghadam, Cunha, Pascoal, "Real-time Trajectory Generation for
Multiple Drones using Bézier Curves".
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

from . import bezier
from .budget import budget_record, budgeted
from .budget import tracking_tolerance as _tracking_tolerance
from .mission import MissionError
from .plan import Certified, Plan, Trajectory

if TYPE_CHECKING:
    from .mission import Mission

__all__ = [
    "BoundResult",
    "CheckReport",
    "FenceResult",
    "PairResult",
    "check_plan",
    "min_of_bezier",
]

#: relative slack on velocity / acceleration limits (no other slack is given)
LIMIT_RTOL = 1e-9
#: time tolerance for breakpoints: segments back to back, common end time
TIME_TOL = 1e-9
#: live pieces at most, over all curves of one branch-and-bound call (memory cap)
MAX_PIECES = 1 << 18
#: subdivision rounds at most (depth 60 already halves a piece below double resolution)
MAX_ROUNDS = 200
#: pair curves per batch in one branch-and-bound call (memory cap)
BATCH_CURVES = 1 << 17


# ---------------------------------------------------------------------------------------------
# Branch and bound on scalar Bézier curves
# ---------------------------------------------------------------------------------------------


@dataclass
class _Minimum:
    upper: np.ndarray  # attained value per group
    lower: np.ndarray  # certified lower bound per group
    curve: np.ndarray  # index of the curve attaining ``upper``
    tau: np.ndarray  # parameter at which ``upper`` is attained
    converged: np.ndarray  # bool: gap within tolerance


def _update_best(
    best: np.ndarray,
    best_curve: np.ndarray,
    best_tau: np.ndarray,
    grp: np.ndarray,
    curve: np.ndarray,
    val: np.ndarray,
    tau: np.ndarray,
) -> None:
    """In place: lower ``best[g]`` to the smallest candidate ``val`` of group ``g``."""
    new = best.copy()
    np.minimum.at(new, grp, val)
    improved = new < best
    if not improved.any():
        return
    hit = improved[grp] & (val == new[grp])
    best[:] = new
    best_curve[grp[hit]] = curve[hit]
    best_tau[grp[hit]] = tau[hit]


def _branch_and_bound(
    cp: np.ndarray,
    tol: np.ndarray | float,
    group: np.ndarray | None = None,
    n_groups: int | None = None,
    *,
    sqrt: bool = False,
    max_pieces: int = MAX_PIECES,
    max_rounds: int = MAX_ROUNDS,
) -> _Minimum:
    """Minimum over ``tau in [0, 1]`` and over the curves of each group.

    ``cp`` is ``(B, m + 1)``; ``group[b]`` (default ``b``) says which group curve ``b`` belongs
    to, and ``tol`` (scalar or per group) is the allowed gap ``upper - lower``. With
    ``sqrt=True`` the curves are squared quantities and the gap is measured on square roots:
    ``sqrt(upper) - sqrt(lower) <= tol``.
    """
    cp = np.asarray(cp, dtype=float)
    if cp.ndim != 2 or cp.shape[1] < 1:
        raise ValueError(f"control points must have shape (B, m + 1), got {cp.shape}")
    n_curves, m1 = cp.shape
    m = m1 - 1
    if group is None:
        group = np.arange(n_curves)
        n_groups = n_curves
    group = np.asarray(group, dtype=np.intp)
    if n_groups is None:
        n_groups = int(group.max()) + 1 if n_curves else 0
    tol_g = np.broadcast_to(np.asarray(tol, dtype=float), (n_groups,))
    if np.any(tol_g < 0):
        raise ValueError("tolerance must be >= 0")
    if not np.all(np.isfinite(cp)):
        raise ValueError("control points must be finite")

    best = np.full(n_groups, np.inf)
    best_curve = np.full(n_groups, -1, dtype=np.intp)
    best_tau = np.zeros(n_groups)
    lower = np.full(n_groups, np.inf)
    if n_curves == 0:
        return _Minimum(best, lower, best_curve, best_tau, np.ones(n_groups, dtype=bool))

    # Seed the upper bound with a few samples per curve (all are attained values).
    taus = np.linspace(0.0, 1.0, max(3, m + 1))
    vals = cp @ bezier.bernstein(m, taus).T
    vals[:, 0], vals[:, -1] = cp[:, 0], cp[:, -1]  # exact end-point interpolation (eq. 10)
    k = vals.argmin(axis=1)
    rows = np.arange(n_curves)
    _update_best(best, best_curve, best_tau, group, rows, vals[rows, k], taus[k])

    left_m, right_m = bezier.subdivision_matrices(m, 0.5)
    left_t, right_t = np.ascontiguousarray(left_m.T), np.ascontiguousarray(right_m.T)
    pieces, curve = cp, rows
    start = np.zeros(n_curves)
    width = np.ones(n_curves)
    for _ in range(max_rounds):
        grp = group[curve]
        lo = pieces.min(axis=1)  # convex hull: the piece never goes below its control points
        if sqrt:
            root_best = np.sqrt(np.maximum(best, 0.0))
            gap_ok = np.sqrt(np.maximum(lo, 0.0)) >= root_best[grp] - tol_g[grp]
        else:
            gap_ok = lo >= best[grp] - tol_g[grp]
        if gap_ok.any():
            np.minimum.at(lower, grp[gap_ok], lo[gap_ok])
            keep = ~gap_ok
            pieces, curve, start, width, lo = (
                pieces[keep],
                curve[keep],
                start[keep],
                width[keep],
                lo[keep],
            )
        n_live = len(curve)
        if n_live == 0:
            break
        n_split = min(n_live, max_pieces - n_live)
        if n_split <= 0:
            break
        split: np.ndarray | slice
        carry: np.ndarray | slice
        if n_split < n_live:  # over the cap: split the most promising pieces, carry the rest
            order = np.argpartition(lo, n_split - 1)
            split, carry = order[:n_split], order[n_split:]
        else:
            split, carry = slice(None), slice(0, 0)
        sp, sc, ss, sw = pieces[split], curve[split], start[split], width[split]
        left, right = sp @ left_t, sp @ right_t
        half = 0.5 * sw
        mid = left[:, -1]
        _update_best(best, best_curve, best_tau, group[sc], sc, mid, ss + half)
        pieces = np.concatenate([pieces[carry], left, right])
        curve = np.concatenate([curve[carry], sc, sc])
        start = np.concatenate([start[carry], ss, ss + half])
        width = np.concatenate([width[carry], half, half])
    if len(curve):  # capped: what is left still bounds the minimum from below
        np.minimum.at(lower, group[curve], pieces.min(axis=1))

    # Re-evaluate the attained values from the original curves by de Casteljau (eq. 11).
    has = best_curve >= 0
    upper = best.copy()
    if has.any():
        upper[has] = bezier.evaluate(cp[best_curve[has], :, None], best_tau[has])[:, 0]
    lower = np.minimum(lower, upper)
    if sqrt:
        gap = np.sqrt(np.maximum(upper, 0.0)) - np.sqrt(np.maximum(lower, 0.0))
    else:
        gap = upper - lower
    converged = gap <= tol_g * (1.0 + 1e-12) + 1e-15 * np.maximum(1.0, np.abs(upper))
    return _Minimum(upper, lower, best_curve, best_tau, converged)


def min_of_bezier(cp: np.ndarray, tol: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """True minimum over ``tau in [0, 1]`` of each scalar Bézier curve of ``cp`` ``(B, m + 1)``.

    Returns ``(upper, lower, tau_at_upper)``, each ``(B,)``: ``upper`` is a value the curve
    attains (at ``tau_at_upper``), ``lower`` a certified lower bound, and ``upper - lower <= tol``
    unless the piece cap was hit (then ``lower`` is still a valid, looser bound).

    Branch and bound by de Casteljau subdivision at 1/2 (eq. 11-12): a piece's lower bound is the
    minimum of its control points (convex hull, from eq. 9), the upper bound the values at piece
    ends (eq. 10); pieces whose lower bound is ``>= best upper - tol`` are pruned. All curves and
    all live pieces are processed together as numpy arrays.
    """
    res = _branch_and_bound(np.asarray(cp, dtype=float), float(tol))
    return res.upper, res.lower, res.tau


# ---------------------------------------------------------------------------------------------
# Report
# ---------------------------------------------------------------------------------------------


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
            f"Geofence: min {_pt(np.asarray(lo))}, max {_pt(np.asarray(hi))} "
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


# ---------------------------------------------------------------------------------------------
# The checks
# ---------------------------------------------------------------------------------------------


def _vec(x: Any) -> np.ndarray:
    return np.asarray(x, dtype=float).reshape(-1)


def _end_states(seg_cp: np.ndarray, duration: float, at_end: bool) -> list[np.ndarray]:
    """Position, velocity, acceleration at the start or end of a segment (eq. 10, 21)."""
    idx = -1 if at_end else 0
    out = [seg_cp[idx]]
    n = seg_cp.shape[0] - 1
    for order in (1, 2):
        if order <= n:
            out.append(bezier.derivative(seg_cp, order, duration)[idx])
        else:
            out.append(np.zeros(seg_cp.shape[1]))
    return out


def _check_structure(
    plan: Plan, mission: Mission, bc_tol: float, problems: list[str]
) -> list[Trajectory]:
    """Structure, boundary and continuity checks; returns the trajectories usable geometrically."""
    dims = int(mission.dims)
    if plan.dims != dims:
        problems.append(f"plan dims {plan.dims} != mission dims {dims}")
    if str(plan.frame) != str(mission.frame):
        problems.append(f"plan frame {plan.frame!r} != mission frame {mission.frame!r}")
    mission_ids = [str(d.id) for d in mission.drones]
    plan_ids = [tr.id for tr in plan.trajectories]
    for did in sorted({i for i in plan_ids if plan_ids.count(i) > 1}):
        problems.append(f"drone {did}: appears {plan_ids.count(did)} times in the plan")
    for did in mission_ids:
        if did not in plan_ids:
            problems.append(f"drone {did}: in the mission but missing from the plan")
    for did in plan_ids:
        if did not in mission_ids:
            problems.append(f"drone {did}: in the plan but not in the mission")

    usable: list[Trajectory] = []
    for tr in plan.trajectories:
        if not tr.segments:
            problems.append(f"drone {tr.id}: no segments")
            continue
        bad = False
        for k, seg in enumerate(tr.segments):
            cp = np.asarray(seg.control_points, dtype=float)
            where = f"drone {tr.id} segment {k}"
            if cp.ndim != 2 or cp.shape[1] != dims or cp.shape[0] < 2:
                problems.append(f"{where}: control points shape {cp.shape}, need (n + 1, {dims})")
                bad = True
            elif not np.all(np.isfinite(cp)):
                problems.append(f"{where}: non-finite control points")
                bad = True
            if not (np.isfinite(seg.t0) and np.isfinite(seg.duration) and seg.duration > 0):
                problems.append(f"{where}: t0 {seg.t0} / duration {seg.duration} invalid")
                bad = True
        if bad:
            continue
        usable.append(tr)

        segs = tr.segments
        if abs(segs[0].t0) > TIME_TOL:
            problems.append(f"drone {tr.id}: first segment starts at t0={segs[0].t0:.9g}, not 0")
        for k in range(1, len(segs)):
            prev, cur = segs[k - 1], segs[k]
            if abs(cur.t0 - prev.t1) > TIME_TOL:
                problems.append(
                    f"drone {tr.id}: segment {k} starts at {cur.t0:.9g} but segment {k - 1} "
                    f"ends at {prev.t1:.9g} (not back to back)"
                )
            a = _end_states(np.asarray(prev.control_points, float), prev.duration, True)
            b = _end_states(np.asarray(cur.control_points, float), cur.duration, False)
            for name, x, y in zip(("position", "velocity", "acceleration"), a, b, strict=True):
                err = float(np.max(np.abs(x - y)))
                if not err <= bc_tol:
                    problems.append(
                        f"drone {tr.id}: {name} jumps by {err:.3g} at the join of segments "
                        f"{k - 1} and {k} (t={cur.t0:.6g} s; tolerance {bc_tol:g})"
                    )
        md = next((d for d in mission.drones if str(d.id) == tr.id), None)
        if md is None:
            continue
        first, last = segs[0], segs[-1]
        ends = (
            (
                "start",
                md.start,
                _end_states(np.asarray(first.control_points, float), first.duration, False),
            ),
            (
                "goal",
                md.goal,
                _end_states(np.asarray(last.control_points, float), last.duration, True),
            ),
        )
        for label, state, got in ends:
            want = (state.position, state.velocity, state.acceleration)
            for name, x, raw in zip(
                ("position", "velocity", "acceleration"), got, want, strict=True
            ):
                y = _vec(raw)
                if y.shape != x.shape:
                    problems.append(
                        f"drone {tr.id}: mission {label} {name} has {y.size} numbers, "
                        f"plan has {x.size}"
                    )
                    continue
                err = float(np.max(np.abs(x - y)))
                if not err <= bc_tol:
                    problems.append(
                        f"drone {tr.id}: {label} {name} {_pt(x)} != mission {_pt(y)} "
                        f"(error {err:.3g} > {bc_tol:g})"
                    )
    if usable:
        t_ends = [tr.t_end for tr in usable]
        if max(t_ends) - min(t_ends) > TIME_TOL:
            detail = ", ".join(f"{tr.id}: {tr.t_end:.6g} s" for tr in usable)
            problems.append(f"drones do not all end at the same time ({detail})")
    return usable


def _pt(x: np.ndarray) -> str:
    return "(" + ", ".join(f"{v:.6g}" for v in x) + ")"


def _breakpoints(trajs: list[Trajectory], t_end: float) -> np.ndarray:
    """Sorted union of all segment breaks inside ``[0, t_end]`` (merged within TIME_TOL)."""
    ts = [0.0, t_end]
    for tr in trajs:
        for s in tr.segments:
            ts.extend((s.t0, s.t1))
    raw = np.unique(np.clip(np.asarray(ts, dtype=float), 0.0, t_end))
    eps = TIME_TOL * max(1.0, t_end)
    keep = [raw[0]]
    for t in raw[1:]:
        if t - keep[-1] > eps:
            keep.append(t)
    if len(keep) == 1:
        keep.append(t_end)
    keep[-1] = t_end
    return np.asarray(keep)


def _on_intervals(tr: Trajectory, edges: np.ndarray, degree: int) -> np.ndarray:
    """Control points ``(I, degree + 1, d)`` of the trajectory on each interval of ``edges``.

    Inside a segment: ``interval_matrix`` (eq. 12) then elevation to ``degree`` (eq. 14).
    Before the first segment / after the last one (or in a gap) the drone holds its position.
    """
    segs = tr.segments
    starts = np.array([s.t0 for s in segs])
    eps = TIME_TOL * max(1.0, float(edges[-1]))
    out = np.empty((len(edges) - 1, degree + 1, tr.dims))
    for i in range(len(edges) - 1):
        ta, tb = float(edges[i]), float(edges[i + 1])
        k = int(np.searchsorted(starts, ta + eps, side="right")) - 1
        if k < 0:  # before the first segment: hold the first position
            out[i] = np.asarray(segs[0].control_points, float)[0]
            continue
        seg = segs[k]
        cp = np.asarray(seg.control_points, float)
        if ta >= seg.t1 - eps:  # after this segment ended (gap or trajectory over): hold
            out[i] = cp[-1]
            continue
        a = min(max((ta - seg.t0) / seg.duration, 0.0), 1.0)
        b = min(max((tb - seg.t0) / seg.duration, a), 1.0)
        n = cp.shape[0] - 1
        piece = bezier.interval_matrix(n, a, b) @ cp
        out[i] = bezier.elevation_matrix(n, degree - n) @ piece if degree > n else piece
    return out


def _squared_norm(cp: np.ndarray) -> np.ndarray:
    """Same control points as ``bezier.squared_norm`` (Bernstein product formula), as matmuls.

    ``(||r||^2)_k = sum_{i+j=k} C(n,i) C(n,j) / C(2n,k) <r_i, r_j>``; a ``(C, n + 1, k)`` batch
    gives ``(C, 2 n + 1)``. One batched Gram product and one matmul instead of a 3-operand einsum.
    """
    n1 = cp.shape[-2]
    w = bezier.product_matrix(n1 - 1, n1 - 1).reshape(2 * n1 - 1, n1 * n1)
    gram = cp @ np.swapaxes(cp, -1, -2)
    return gram.reshape(*cp.shape[:-2], n1 * n1) @ w.T


def _separation(
    curves: np.ndarray,
    edges: np.ndarray,
    tol: float,
    groups_of_curve: np.ndarray,
    n_groups: int,
    interval_of_curve: np.ndarray,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Min distance per group from relative curves ``(C, m + 1, k)`` (eq. 23).

    Returns ``(min_distance, lower_bound, t_min)`` per group.
    """
    sq = _squared_norm(curves)
    res = _branch_and_bound(sq, tol, groups_of_curve, n_groups, sqrt=True)
    dist = np.sqrt(np.maximum(res.upper, 0.0))
    low = np.sqrt(np.maximum(res.lower, 0.0))
    iv = interval_of_curve[np.maximum(res.curve, 0)]
    t = edges[iv] + res.tau * (edges[iv + 1] - edges[iv])
    return dist, low, t


def _axis_extremes(
    trajs: list[Trajectory], order: int, dims: int, degree: int, tol: float, *, absolute: bool
) -> tuple[_Minimum, np.ndarray]:
    """Exact extremes per drone and axis of the ``order``-th derivative over every segment
    (order 0: the position itself; eq. 20-21), by branch and bound on ``+f`` and ``-f``.

    ``absolute``: one group per (drone, axis), ``g = drone * dims + axis``, whose minimum is
    ``-max |f|``. Otherwise two groups per (drone, axis), ``2 g`` with ``min f`` and ``2 g + 1``
    with ``-max f``. Returns the branch and bound result and the mission time of each group's
    attained value.
    """
    m = max(degree - order, 1)
    cps, seg_t0, seg_dur, owner = [], [], [], []
    for q, tr in enumerate(trajs):
        for s in tr.segments:
            cp = np.asarray(s.control_points, float)
            n = cp.shape[0] - 1
            if n >= order:
                dcp = bezier.derivative(cp, order, s.duration)
                if m > n - order:
                    dcp = bezier.elevation_matrix(n - order, m - (n - order)) @ dcp
            else:  # derivative of order > degree is identically zero
                dcp = np.zeros((m + 1, dims))
            cps.append(dcp)
            seg_t0.append(s.t0)
            seg_dur.append(s.duration)
            owner.append(q)
    f = np.stack(cps)  # (S, m+1, d)
    n_seg = f.shape[0]
    # curves (segment, axis, sign); group (drone, axis[, sign]); min of -|f| = -max|f|
    curves = np.stack([f, -f], axis=-1).transpose(0, 2, 3, 1).reshape(-1, m + 1)
    seg_of = np.repeat(np.arange(n_seg), dims * 2)
    axis_of = np.tile(np.repeat(np.arange(dims), 2), n_seg)
    owner_a = np.asarray(owner)
    grp = owner_a[seg_of] * dims + axis_of
    n_groups = len(trajs) * dims
    if not absolute:
        grp = 2 * grp + np.tile([0, 1], n_seg * dims)
        n_groups *= 2
    res = _branch_and_bound(curves, tol, grp, n_groups)
    s_idx = seg_of[res.curve]
    t_at = np.asarray(seg_t0)[s_idx] + res.tau * np.asarray(seg_dur)[s_idx]
    return res, t_at


def _check_geofence(
    trajs: list[Trajectory], mission: Mission, degree: int, tol: float, report: CheckReport
) -> None:
    """Exact extent of every drone's position per axis against the geofence box."""
    fence = mission.geofence
    assert fence is not None  # called only with a geofence
    dims = int(mission.dims)
    lo, hi = _vec(fence.min), _vec(fence.max)
    if lo.size != dims or hi.size != dims:
        report.problems.append(
            f"geofence: min has {lo.size} numbers and max {hi.size}, need {dims}"
        )
        return
    res, t_at = _axis_extremes(trajs, 0, dims, degree, tol, absolute=False)
    for q, tr in enumerate(trajs):
        for ax in range(dims):
            g = 2 * (q * dims + ax)
            # certified bounds; "+ 0.0" turns the -0.0 of a negated zero into 0.0
            low, high = float(res.lower[g]) + 0.0, float(-res.lower[g + 1]) + 0.0
            report.geofence.append(
                FenceResult(
                    tr.id,
                    ax,
                    min_value=float(res.upper[g]) + 0.0,
                    max_value=float(-res.upper[g + 1]) + 0.0,
                    lower_bound=low,
                    upper_bound=high,
                    t_min=float(t_at[g]),
                    t_max=float(t_at[g + 1]),
                    fence_min=float(lo[ax]),
                    fence_max=float(hi[ax]),
                    ok=bool(low >= lo[ax] - tol and high <= hi[ax] + tol),
                )
            )
    report.min_geofence_margin = min(f.margin for f in report.geofence)


def _pair_batches(n_pairs: int, per_pair: int) -> list[slice]:
    step = max(1, BATCH_CURVES // max(1, per_pair))
    return [slice(s, min(s + step, n_pairs)) for s in range(0, n_pairs, step)]


def check_plan(
    plan: Plan,
    mission: Mission,
    *,
    tol: float = 1e-6,
    bc_tol: float = 1e-6,
    tracking_tolerance: float | None = None,
) -> CheckReport:
    """Check ``plan`` against ``mission`` exactly (see module docstring).

    ``tol`` bounds the gap between the attained extreme values reported and the certified bounds
    (metres for distances, m/s and m/s^2 for bounds); ``bc_tol`` is the absolute tolerance on
    boundary conditions and on C2 continuity at segment joins. ``tracking_tolerance`` (e,
    default the mission's ``limits.tracking_tolerance`` or 0): check against
    ``budget.budgeted(mission, e)``, i.e. separation R + 2e, radii + e, geofence shrunk by e.
    """
    e = _tracking_tolerance(mission, tracking_tolerance)
    report = CheckReport(certified=budget_record(mission, e))
    try:
        mission = budgeted(mission, e)
    except MissionError as exc:  # the geofence shrunk by e is empty: nothing can pass
        report.problems.extend(exc.problems)
        return report
    problems = report.problems
    trajs = _check_structure(plan, mission, bc_tol, problems)
    if not trajs:
        if not problems:
            problems.append("the plan has no usable trajectory")
        return report
    dims = int(mission.dims)
    t_end = max(tr.t_end for tr in trajs)
    report.t_end = t_end
    edges = _breakpoints(trajs, t_end)
    n_int = len(edges) - 1
    degree = max(max(s.degree for s in tr.segments) for tr in trajs)
    ids = [tr.id for tr in trajs]
    xs = np.stack([_on_intervals(tr, edges, degree) for tr in trajs])  # (D, I, N+1, d)
    n_drones = len(trajs)

    # --- drone-drone ---------------------------------------------------------------------------
    safety = float(mission.limits.safety_distance)
    ii, jj = np.triu_indices(n_drones, 1)
    for sl in _pair_batches(len(ii), n_int):
        bi, bj = ii[sl], jj[sl]
        rel = (xs[bi] - xs[bj]).reshape(-1, degree + 1, dims)  # (P * I, N+1, d)
        n_p = len(bi)
        grp = np.repeat(np.arange(n_p), n_int)
        ivl = np.tile(np.arange(n_int), n_p)
        dist, low, t = _separation(rel, edges, tol, grp, n_p, ivl)
        for q in range(n_p):
            d, lb = float(dist[q]), float(low[q])
            report.pairs.append(
                PairResult(
                    ids[bi[q]],
                    ids[bj[q]],
                    "drone",
                    d,
                    lb,
                    float(t[q]),
                    safety,
                    ok=bool(d >= safety and lb >= safety - tol),
                )
            )

    # --- drone-obstacle ------------------------------------------------------------------------
    obstacles = list(getattr(mission, "obstacles", []) or [])
    e1 = bezier.elevation_matrix(1, degree - 1)
    for ob in obstacles:
        center = _vec(ob.center)
        vel = _vec(ob.velocity) if getattr(ob, "velocity", None) is not None else 0 * center
        kdim = 2 if (ob.type == "cylinder" or dims == 2) else dims
        if center.size < kdim or vel.size != center.size:
            problems.append(
                f"obstacle {ob.id}: center {_pt(center)} / velocity {_pt(vel)} do not fit "
                f"a {ob.type} in {dims} dims"
            )
            continue
        center, vel = center[:kdim], vel[:kdim]
        ends = np.stack([center + vel * edges[:-1, None], center + vel * edges[1:, None]], 1)
        obst = e1 @ ends  # (I, N+1, k): c(t) is degree 1 in t, elevated (eq. 14)
        rel = (xs[:, :, :, :kdim] - obst[None]).reshape(-1, degree + 1, kdim)
        grp = np.repeat(np.arange(n_drones), n_int)
        ivl = np.tile(np.arange(n_int), n_drones)
        dist, low, t = _separation(rel, edges, tol, grp, n_drones, ivl)
        radius = float(ob.radius)
        for q in range(n_drones):
            d, lb = float(dist[q]), float(low[q])
            report.pairs.append(
                PairResult(
                    ids[q],
                    str(ob.id),
                    "obstacle",
                    d,
                    lb,
                    float(t[q]),
                    radius,
                    ok=bool(d >= radius and lb >= radius - tol),
                )
            )

    drone_d = [p.min_distance for p in report.pairs if p.kind == "drone"]
    obst_d = [p.min_distance - p.required for p in report.pairs if p.kind == "obstacle"]
    report.min_separation = min(drone_d, default=math.inf)
    report.min_obstacle_clearance = min(obst_d, default=math.inf)

    # --- velocity and acceleration bounds (eq. 20-22) ------------------------------------------
    limits = mission.limits
    for quantity, order, raw in (("velocity", 1, limits.v_max), ("acceleration", 2, limits.a_max)):
        lim = _vec(raw)
        if lim.size != dims:
            problems.append(f"limits: {quantity} limit has {lim.size} numbers, need {dims}")
            continue
        res, t_at = _axis_extremes(trajs, order, dims, degree, tol, absolute=True)
        for q in range(n_drones):
            for ax in range(dims):
                g = q * dims + ax
                max_abs, ub = float(-res.upper[g]), float(-res.lower[g])
                bound = float(lim[ax]) * (1.0 + LIMIT_RTOL)
                report.bounds.append(
                    BoundResult(
                        ids[q],
                        quantity,
                        ax,
                        max_abs,
                        float(lim[ax]),
                        ok=bool(max_abs <= bound and ub <= bound + tol),
                        t_max=float(t_at[g]),
                        upper_bound=ub,
                    )
                )

    # --- geofence: exact extent of each coordinate (position = derivative of order 0) ----------
    if getattr(mission, "geofence", None) is not None:
        _check_geofence(trajs, mission, degree, tol, report)
    return report
