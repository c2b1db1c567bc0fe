"""Pair screening by bounding boxes: which drone pairs can be near on which segment.

By the convex hull property a Bézier segment lies in the axis-aligned box of its control
points, and every constraint piece of a segment (``pieces.py``: subdivision, elevation) has its
control points in the hull of the segment's, so the relative curve of two drones on a segment has
its piece control points in the box difference ``[lo_a - hi_b, hi_a - lo_b]``. When the two
boxes are farther apart than a reach (Euclidean gap between the boxes), no piece of that pair
and segment is within the reach either. The screen finds the pairs of boxes within the reach by
sort and sweep on one axis (the axis that leaves the fewest candidates), then checks the
Euclidean box gap on all axes: O(N log N + candidates) per segment instead of every pair.
"""

from __future__ import annotations

import numpy as np

# added to the reach, relative to the size of the coordinates: the screen only ever keeps more
# pairs than the exact box gap would, never fewer, whatever the rounding of the piece points
SLACK = 1e-9
SWEEP_FROM = 32  # boxes from which the sort and sweep is used; fewer are tested pair by pair


def segment_boxes(cps: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(lo, hi)``, each ``(N, M, d)``: the box of each drone's control polygon per segment,
    from control points ``(N, M, n + 1, d)``."""
    return cps.min(axis=2), cps.max(axis=2)


_PAIRS = [np.triu_indices(n, 1) for n in range(SWEEP_FROM + 1)]  # every pair of n boxes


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
        a, b = _PAIRS[len(lo)] if len(lo) < len(_PAIRS) else np.triu_indices(len(lo), 1)
        keep = box_gaps(lo[a], hi[a], lo[b], hi[b]) <= reach
        return a[keep], b[keep]
    axis = min(range(lo.shape[1]), key=lambda k: _sweep_counts(lo[:, k], hi[:, k], reach)[1].sum())
    a, b = _sweep(lo[:, axis], hi[:, axis], reach)
    keep = box_gaps(lo[a], hi[a], lo[b], hi[b]) <= reach
    a, b = np.minimum(a[keep], b[keep]), np.maximum(a[keep], b[keep])
    order = np.lexsort((b, a))
    return a[order], b[order]


def close_segment_pairs(
    lo: np.ndarray, hi: np.ndarray, reach: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(i, j, segment)`` for every segment and pair of drones ``i < j`` whose boxes
    ``(N, M, d)`` on that segment are within ``reach`` (:func:`close_box_pairs`)."""
    out = [close_box_pairs(lo[:, s], hi[:, s], reach) for s in range(lo.shape[1])]
    seg = np.concatenate([np.full(len(a), s, dtype=int) for s, (a, _) in enumerate(out)])
    return (
        np.concatenate([a for a, _ in out]).astype(int),
        np.concatenate([b for _, b in out]).astype(int),
        seg,
    )


def pair_index(a: np.ndarray, b: np.ndarray, n: int) -> np.ndarray:
    """Position of pair ``(a, b)``, ``a < b``, in ``numpy.triu_indices(n, 1)`` order."""
    return a * (2 * n - a - 1) // 2 + (b - a - 1)
