"""Extremes of each coordinate of a derivative, per drone and axis, over continuous time: the
velocity and acceleration bounds (eq. 20-22) and the geofence (order 0, the position)."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from .. import bezier
from ..plan import Trajectory
from .curves import vec
from .minimum import Minimum, branch_and_bound
from .report import BoundResult, CheckReport, FenceResult

if TYPE_CHECKING:
    from ..mission import Mission

__all__ = ["LIMIT_RTOL", "axis_extremes", "check_bounds", "check_geofence"]

#: relative slack on velocity / acceleration limits (no other slack is given)
LIMIT_RTOL = 1e-9


def axis_extremes(
    trajs: list[Trajectory], order: int, dims: int, degree: int, tol: float, *, absolute: bool
) -> tuple[Minimum, np.ndarray]:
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
    res = branch_and_bound(curves, tol, grp, n_groups)
    s_idx = seg_of[res.curve]
    t_at = np.asarray(seg_t0)[s_idx] + res.tau * np.asarray(seg_dur)[s_idx]
    return res, t_at


def check_bounds(
    trajs: list[Trajectory], mission: Mission, degree: int, tol: float, report: CheckReport
) -> None:
    """The true maximum of ``|v|`` and ``|a|`` per drone and axis against the limits (eq.
    20-22), into ``report``."""
    dims, limits = int(mission.dims), mission.limits
    ids = [tr.id for tr in trajs]
    for quantity, order, raw in (("velocity", 1, limits.v_max), ("acceleration", 2, limits.a_max)):
        lim = vec(raw)
        if lim.size != dims:
            report.problems.append(f"limits: {quantity} limit has {lim.size} numbers, need {dims}")
            continue
        res, t_at = axis_extremes(trajs, order, dims, degree, tol, absolute=True)
        for q in range(len(trajs)):
            for ax in range(dims):
                g = q * dims + ax
                max_abs, ub = float(-res.upper[g]), float(-res.lower[g])
                bound = float(lim[ax]) * (1.0 + LIMIT_RTOL)
                ok = bool(max_abs <= bound and ub <= bound + tol)
                report.bounds.append(
                    BoundResult(
                        ids[q], quantity, ax, max_abs, float(lim[ax]), ok, float(t_at[g]), ub
                    )
                )


def check_geofence(
    trajs: list[Trajectory], mission: Mission, degree: int, tol: float, report: CheckReport
) -> None:
    """Exact extent of every drone's position per axis against the geofence box."""
    fence = mission.geofence
    assert fence is not None  # called only with a geofence
    dims = int(mission.dims)
    lo, hi = vec(fence.min), vec(fence.max)
    if lo.size != dims or hi.size != dims:
        report.problems.append(
            f"geofence: min has {lo.size} numbers and max {hi.size}, need {dims}"
        )
        return
    res, t_at = axis_extremes(trajs, 0, dims, degree, tol, absolute=False)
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
