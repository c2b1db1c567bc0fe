"""Every drone's plan re-expressed on common time intervals: the union of all segment breaks,
one Bézier piece per drone and interval (eq. 12), elevated to a common degree (eq. 14)."""

from __future__ import annotations

from typing import Any

import numpy as np

from .. import bezier
from ..plan import Trajectory

__all__ = ["TIME_TOL", "breakpoints", "on_intervals", "vec"]

#: time tolerance for breakpoints: segments back to back, common end time
TIME_TOL = 1e-9


def vec(x: Any) -> np.ndarray:
    """``x`` as a flat float array."""
    return np.asarray(x, dtype=float).reshape(-1)


def breakpoints(trajs: list[Trajectory], t_end: float) -> np.ndarray:
    """Sorted union of all segment breaks inside ``[0, t_end]`` (merged within TIME_TOL)."""
    ts = [0.0, t_end]
    for tr in trajs:
        for s in tr.segments:
            ts.extend((s.t0, s.t1))
    # sorted, not np.unique: the merge below drops the repeats, and np.unique imports numpy.ma
    # (6 ms of a small mission's start-up)
    raw = np.sort(np.clip(np.asarray(ts, dtype=float), 0.0, t_end))
    eps = TIME_TOL * max(1.0, t_end)
    keep = [raw[0]]
    for t in raw[1:]:
        if t - keep[-1] > eps:
            keep.append(t)
    if len(keep) == 1:
        keep.append(t_end)
    keep[-1] = t_end
    return np.asarray(keep)


def on_intervals(tr: Trajectory, edges: np.ndarray, degree: int) -> np.ndarray:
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
