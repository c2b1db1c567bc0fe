"""The exact minimiser: branch and bound on scalar Bézier curves by de Casteljau subdivision.

A piece's lower bound is the minimum of its control points (convex hull, from the partition of
unity, eq. 9); values at piece ends are attained (eq. 10); pieces are halved (eq. 11-12), or
cut in FAN while few are live, until the gap between the best attained value and every live
piece's bound is within tolerance.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cache

import numpy as np

from .. import bezier

__all__ = [
    "FAN_UP_TO",
    "MAX_PIECES",
    "MAX_ROUNDS",
    "Minimum",
    "branch_and_bound",
    "min_of_bezier",
]

#: live pieces at most, over all curves of one branch-and-bound call (memory cap)
MAX_PIECES = 1 << 18
#: subdivision rounds at most (depth 60 already halves a piece below double resolution)
MAX_ROUNDS = 200


@dataclass
class Minimum:
    upper: np.ndarray  # attained value per group
    lower: np.ndarray  # certified lower bound per group
    curve: np.ndarray  # index of the curve attaining ``upper``
    tau: np.ndarray  # parameter at which ``upper`` is attained
    converged: np.ndarray  # bool: gap within tolerance


#: calls with at most this many curves start each as PRESPLIT equal pieces (eq. 12): on small
#: inputs a subdivision round costs its Python overhead, not its arithmetic
PRESPLIT_UP_TO = 256
PRESPLIT = 32
#: while at most this many pieces are live, each is cut in FAN equal pieces per round instead
#: of halved (eq. 12): near a minimum a few pieces live, and a round costs its Python overhead
FAN_UP_TO = 512
FAN = 8


@cache
def _presplit(m: int, n_p: int) -> np.ndarray:
    """``(m + 1, n_p (m + 1))``: control points ``cp @ this`` are those of ``n_p`` equal pieces."""
    mats = bezier.split_matrices(m, n_p)  # (n_p, m + 1, m + 1)
    out = np.ascontiguousarray(mats.transpose(2, 0, 1).reshape(m + 1, n_p * (m + 1)))
    out.setflags(write=False)
    return out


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


def _fan_out(
    pieces: np.ndarray, curve: np.ndarray, start: np.ndarray, width: np.ndarray, k: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Every piece cut into ``k`` equal pieces (eq. 12): their control points, curves, starts
    and widths, the ``k`` of one piece together."""
    n, m1 = pieces.shape
    cut = (pieces @ _presplit(m1 - 1, k)).reshape(n * k, m1)
    step = width / k
    starts = (start[:, None] + step[:, None] * np.arange(k)).ravel()
    return cut, np.repeat(curve, k), starts, np.repeat(step, k)


def branch_and_bound(
    cp: np.ndarray,
    tol: np.ndarray | float,
    group: np.ndarray | None = None,
    n_groups: int | None = None,
    *,
    sqrt: bool = False,
    max_pieces: int = MAX_PIECES,
    max_rounds: int = MAX_ROUNDS,
) -> Minimum:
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
        return Minimum(best, lower, best_curve, best_tau, np.ones(n_groups, dtype=bool))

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
    if n_curves <= PRESPLIT_UP_TO and n_curves * PRESPLIT <= max_pieces:
        # few curves: the first rounds would only halve them all, at a call's cost each
        n_p = PRESPLIT
        pieces = (cp @ _presplit(m, n_p)).reshape(n_curves * n_p, m1)
        curve = np.repeat(rows, n_p)
        start = np.tile(np.arange(n_p) / n_p, n_curves)
        width = np.full(len(curve), 1.0 / n_p)
        # each piece starts at a value its curve attains (eq. 10)
        _update_best(best, best_curve, best_tau, group[curve], curve, pieces[:, 0], start)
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
        if n_live <= FAN_UP_TO and n_live * FAN <= max_pieces:
            pieces, curve, start, width = _fan_out(pieces, curve, start, width, FAN)
            # each new piece starts at a value its curve attains (eq. 10)
            _update_best(best, best_curve, best_tau, group[curve], curve, pieces[:, 0], start)
            continue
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
    return Minimum(upper, lower, best_curve, best_tau, converged)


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
    res = branch_and_bound(np.asarray(cp, dtype=float), float(tol))
    return res.upper, res.lower, res.tau
