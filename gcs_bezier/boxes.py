"""Axis-aligned boxes: the gap between two boxes and the pairs of boxes within a reach of each
other, by sort and sweep on one axis (the axis that leaves the fewest candidates) and then the
Euclidean box gap on all axes: O(N log N + candidates) instead of every pair.

By the convex hull property a Bézier curve lies in the box of its control points, so boxes bound
where drones can be: the planner screens its drone pairs with them (``planner/screening.py``),
and the mission's memory estimate counts the pairs whose straight lines can come near
(``limits.py``).
"""

from __future__ import annotations

import numpy as np

__all__ = ["box_gaps", "close_box_pairs", "count_close_box_pairs", "pair_indices", "point_boxes"]

# added to the reach, relative to the size of the coordinates: the screen only ever keeps more
# pairs than the exact box gap would, never fewer, whatever the rounding of the piece points
SLACK = 1e-9
SWEEP_FROM = 32  # boxes from which the sort and sweep is used; fewer are tested pair by pair
MAX_COUNTED = 1_000_000  # candidate pairs written out at most to count the close ones


KEPT_PAIRS = 64  # up to this many items, pair_indices keeps its arrays


def _kept_pairs(n: int) -> tuple[np.ndarray, np.ndarray]:
    a, b = np.triu_indices(n, 1)
    a.setflags(write=False)
    b.setflags(write=False)
    return a, b


_PAIRS = [_kept_pairs(n) for n in range(KEPT_PAIRS + 1)]


def pair_indices(n: int) -> tuple[np.ndarray, np.ndarray]:
    """``numpy.triu_indices(n, 1)``: every pair ``i < j`` of ``n`` items, in that order. Kept
    (read-only) for up to ``KEPT_PAIRS`` items: building them costs more than many a small
    plan's arithmetic."""
    return _PAIRS[n] if n <= KEPT_PAIRS else np.triu_indices(n, 1)


def point_boxes(points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(lo, hi)``: the box of each set of points ``(..., K, d)`` over its ``K`` points, each
    ``(..., d)``. The same numbers as ``points.min(axis=-2)`` and ``max``, by one elementwise
    pass per point: numpy reduces over an inner axis of a few points several times slower."""
    lo = points[..., 0, :].copy()
    hi = lo.copy()
    for k in range(1, points.shape[-2]):
        q = points[..., k, :]
        np.minimum(lo, q, out=lo)
        np.maximum(hi, q, out=hi)
    return lo, hi


def box_gaps(lo_a: np.ndarray, hi_a: np.ndarray, lo_b: np.ndarray, hi_b: np.ndarray) -> np.ndarray:
    """Euclidean distance between boxes ``a`` and ``b`` (0 where they overlap), over the last
    axis."""
    sep = np.maximum(np.maximum(lo_a - hi_b, lo_b - hi_a), 0.0)
    return np.sqrt((sep * sep).sum(axis=-1))


def _sweep_counts(lo: np.ndarray, hi: np.ndarray, reach: float) -> tuple[np.ndarray, np.ndarray]:
    """Sort and sweep on one axis (intervals ``[lo, hi]``, ``(N,)``): the order by ``lo`` and,
    at each sorted position, how many of the next intervals start within ``hi + reach``."""
    order = np.argsort(lo, kind="stable")
    end = np.searchsorted(lo[order], hi[order] + reach, side="right")
    return order, np.maximum(end - np.arange(1, len(lo) + 1), 0)


def _sweep(lo: np.ndarray, hi: np.ndarray, reach: float) -> tuple[np.ndarray, np.ndarray]:
    """Pairs ``(i, j)`` of intervals at most ``reach`` apart on one axis: sorted by ``lo``, the
    partners of ``i`` are the next ones that start before ``hi_i + reach``."""
    order, count = _sweep_counts(lo, hi, reach)
    i_pos = np.repeat(np.arange(len(lo)), count)
    offset = np.arange(count.sum()) - np.repeat(np.cumsum(count) - count, count)
    return order[i_pos], order[i_pos + 1 + offset]


def close_box_pairs(lo: np.ndarray, hi: np.ndarray, reach: float) -> tuple[np.ndarray, np.ndarray]:
    """Pairs ``(i, j)``, ``i < j``, sorted, of boxes ``(N, d)`` whose Euclidean gap is at most
    ``reach`` (plus a rounding slack): a superset of the pairs whose boxes are that near."""
    if len(lo) < 2:
        empty = np.zeros(0, dtype=int)
        return empty, empty
    reach = reach + SLACK * (1.0 + max(float(hi.max()), -float(lo.min()), 0.0))  # lo <= hi
    if len(lo) <= SWEEP_FROM:  # few boxes: every pair, in order, costs less than the sweep
        a, b = pair_indices(len(lo))
        keep = box_gaps(lo[a], hi[a], lo[b], hi[b]) <= reach
        return a[keep], b[keep]
    axis = min(range(lo.shape[1]), key=lambda k: _sweep_counts(lo[:, k], hi[:, k], reach)[1].sum())
    a, b = _sweep(lo[:, axis], hi[:, axis], reach)
    keep = box_gaps(lo[a], hi[a], lo[b], hi[b]) <= reach
    a, b = np.minimum(a[keep], b[keep]), np.maximum(a[keep], b[keep])
    order = np.lexsort((b, a))
    return a[order], b[order]


def count_close_box_pairs(lo: np.ndarray, hi: np.ndarray, reach: float) -> int:
    """How many pairs of boxes ``(N, d)`` are within ``reach`` of each other (as
    :func:`close_box_pairs` finds them). The candidates of the sort and sweep's best axis are
    written out only up to :data:`MAX_COUNTED`; beyond that, their number itself (an upper
    bound) is returned, so that counting stays cheap for a fleet whose boxes all overlap."""
    n = len(lo)
    if n < 2:
        return 0
    reach_eps = reach + SLACK * (1.0 + max(float(hi.max()), -float(lo.min()), 0.0))
    bound = min(
        int(_sweep_counts(lo[:, k], hi[:, k], reach_eps)[1].sum()) for k in range(lo.shape[1])
    )
    if bound > MAX_COUNTED:
        return bound
    return len(close_box_pairs(lo, hi, reach)[0])
