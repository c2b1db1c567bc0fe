"""Structure checks: dims and frame, drone sets, segments back to back, C2 joins (eq. 10, 21)
and the mission's boundary conditions."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from ..plan import Plan, Trajectory
from .curves import TIME_TOL, vec
from .report import fmt_point

if TYPE_CHECKING:
    from ..mission import Drone, Mission

__all__ = ["check_structure"]


def _end_states(seg_cp: np.ndarray, duration: float, at_end: bool) -> list[np.ndarray]:
    """Position, velocity, acceleration at the start or end of a segment (eq. 10): the end
    control points of the curve and of its derivatives, eq. 21's differences of the last
    three control points (not the whole derivative curves, which cost more than the check)."""
    n = seg_cp.shape[0] - 1
    p = seg_cp[::-1] if at_end else seg_cp  # the end: the same differences backwards
    vel = (p[0] - p[1] if at_end else p[1] - p[0]) * (n / duration)
    acc = (p[2] - 2.0 * p[1] + p[0]) * (n * (n - 1) / duration**2) if n >= 2 else 0.0 * p[0]
    return [p[0], vel, acc]


_STATES = ("position", "velocity", "acceleration")


def check_structure(
    plan: Plan, mission: Mission, bc_tol: float, problems: list[str]
) -> list[Trajectory]:
    """Structure, boundary and continuity checks; returns the trajectories usable geometrically."""
    dims = int(mission.dims)
    if plan.dims != dims:
        problems.append(f"plan dims {plan.dims} != mission dims {dims}")
    if str(plan.frame) != str(mission.frame):
        problems.append(f"plan frame {plan.frame!r} != mission frame {mission.frame!r}")
    _check_ids(plan, mission, problems)
    starts_goals = {str(d.id): d for d in mission.drones}
    usable: list[Trajectory] = []
    for tr in plan.trajectories:
        if not _segments_usable(tr, dims, problems):
            continue
        usable.append(tr)
        _check_joins(tr, bc_tol, problems)
        md = starts_goals.get(tr.id)
        if md is not None:
            _check_ends(tr, md, bc_tol, problems)
    if usable:
        t_ends = [tr.t_end for tr in usable]
        if max(t_ends) - min(t_ends) > TIME_TOL:
            detail = ", ".join(f"{tr.id}: {tr.t_end:.6g} s" for tr in usable)
            problems.append(f"drones do not all end at the same time ({detail})")
    return usable


def _check_ids(plan: Plan, mission: Mission, problems: list[str]) -> None:
    """The plan's drones are the mission's, each once."""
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


def _segments_usable(tr: Trajectory, dims: int, problems: list[str]) -> bool:
    """Whether every segment of ``tr`` has finite control points of the right shape and a
    positive finite duration (the geometric checks need all of them)."""
    if not tr.segments:
        problems.append(f"drone {tr.id}: no segments")
        return False
    ok = True
    for k, seg in enumerate(tr.segments):
        cp = np.asarray(seg.control_points, dtype=float)
        where = f"drone {tr.id} segment {k}"
        if cp.ndim != 2 or cp.shape[1] != dims or cp.shape[0] < 2:
            problems.append(f"{where}: control points shape {cp.shape}, need (n + 1, {dims})")
            ok = False
        elif not np.all(np.isfinite(cp)):
            problems.append(f"{where}: non-finite control points")
            ok = False
        if not (np.isfinite(seg.t0) and np.isfinite(seg.duration) and seg.duration > 0):
            problems.append(f"{where}: t0 {seg.t0} / duration {seg.duration} invalid")
            ok = False
    return ok


def _check_joins(tr: Trajectory, bc_tol: float, problems: list[str]) -> None:
    """Segments start at 0, back to back, and join C2 (eq. 10, 21)."""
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
        errs = np.abs(np.array(a) - np.array(b)).max(axis=1).tolist()
        for name, err in zip(_STATES, errs, strict=True):
            if not err <= bc_tol:
                problems.append(
                    f"drone {tr.id}: {name} jumps by {err:.3g} at the join of segments "
                    f"{k - 1} and {k} (t={cur.t0:.6g} s; tolerance {bc_tol:g})"
                )


def _check_ends(tr: Trajectory, md: Drone, bc_tol: float, problems: list[str]) -> None:
    """The first segment starts in the mission drone ``md``'s start state, the last ends in its
    goal state (position, velocity, acceleration)."""
    first, last = tr.segments[0], tr.segments[-1]
    got = _end_states(np.asarray(first.control_points, float), first.duration, False)
    got += _end_states(np.asarray(last.control_points, float), last.duration, True)
    want = [
        vec(v) for st in (md.start, md.goal) for v in (st.position, st.velocity, st.acceleration)
    ]
    names = [(label, name) for label in ("start", "goal") for name in _STATES]
    sized = []
    for k, (label, name) in enumerate(names):
        if want[k].shape == got[k].shape:
            sized.append(k)
        else:
            problems.append(
                f"drone {tr.id}: mission {label} {name} has {want[k].size} numbers, plan has "
                f"{got[k].size}"
            )
    if not sized:
        return
    # one array operation for the drone's six states: this runs for every drone of a plan
    err = np.abs(np.array([got[k] for k in sized]) - np.array([want[k] for k in sized])).max(1)
    for k, e in zip(sized, err.tolist(), strict=True):
        if not e <= bc_tol:
            label, name = names[k]
            problems.append(
                f"drone {tr.id}: {label} {name} {fmt_point(got[k])} != mission "
                f"{fmt_point(want[k])} (error {e:.3g} > {bc_tol:g})"
            )
