"""Pair screening by bounding boxes: which drone pairs can be near on which segment.

By the convex hull property a Bézier segment lies in the axis-aligned box of its control
points, and every constraint piece of a segment (``pieces.py``: subdivision, elevation) has its
control points in the hull of the segment's, so the relative curve of two drones on a segment has
its piece control points in the box difference ``[lo_a - hi_b, hi_a - lo_b]``. When the two
boxes are farther apart than a reach (Euclidean gap between the boxes), no piece of that pair
and segment is within the reach either. The screen finds the pairs of boxes within the reach
per segment (``boxes.close_box_pairs``: sort and sweep, then the Euclidean box gap) instead of
every pair.
"""

from __future__ import annotations

import numpy as np

from ..boxes import close_box_pairs, point_boxes


def segment_boxes(cps: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(lo, hi)``, each ``(N, M, d)``: the box of each drone's control polygon per segment,
    from control points ``(N, M, n + 1, d)``."""
    return point_boxes(cps)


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
