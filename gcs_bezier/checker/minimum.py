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


#: the live pieces of a branch and bound: control points ``(P, m + 1)``, their curve, and the
#: start and width of each in its curve's tau
_Live = tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]
#: the best attained value of each group, the curve and the tau attaining it
_Best = tuple[np.ndarray, np.ndarray, np.ndarray]


def _inputs(
    cp: np.ndarray, tol: np.ndarray | float, group: np.ndarray | None, n_groups: int | None
) -> tuple[np.ndarray, np.ndarray, int, np.ndarray]:
    """``branch_and_bound``'s arguments checked: control points, groups, their count and the
    tolerance per group."""
    cp = np.asarray(cp, dtype=float)
    if cp.ndim != 2 or cp.shape[1] < 1:
        raise ValueError(f"control points must have shape (B, m + 1), got {cp.shape}")
    n_curves = cp.shape[0]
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
    return cp, group, n_groups, tol_g


def _first_pieces(cp: np.ndarray, group: np.ndarray, best: _Best, max_pieces: int) -> _Live:
    """The upper bounds seeded with a few samples per curve (attained values), and the first
    live pieces: the curves themselves, or, when they are few, each cut in PRESPLIT (their
    first rounds would only halve them all, at a call's cost each)."""
    n_curves, m1 = cp.shape
    m = m1 - 1
    taus = np.linspace(0.0, 1.0, max(3, m + 1))
    vals = cp @ bezier.bernstein(m, taus).T
    vals[:, 0], vals[:, -1] = cp[:, 0], cp[:, -1]  # exact end-point interpolation (eq. 10)
    k = vals.argmin(axis=1)
    rows = np.arange(n_curves)
    _update_best(*best, group, rows, vals[rows, k], taus[k])
    if not (n_curves <= PRESPLIT_UP_TO and n_curves * PRESPLIT <= max_pieces):
        return cp, rows, np.zeros(n_curves), np.ones(n_curves)
    n_p = PRESPLIT
    pieces = (cp @ _presplit(m, n_p)).reshape(n_curves * n_p, m1)
    curve = np.repeat(rows, n_p)
    start = np.tile(np.arange(n_p) / n_p, n_curves)
    # each piece starts at a value its curve attains (eq. 10)
    _update_best(*best, group[curve], curve, pieces[:, 0], start)
    return pieces, curve, start, np.full(len(curve), 1.0 / n_p)


def _halve(live: _Live, lo: np.ndarray, n_split: int, best: _Best, group: np.ndarray) -> _Live:
    """One round's halving (eq. 11-12): the ``n_split`` pieces of lowest bound ``lo`` (all, if
    under the cap), the others carried; each midpoint is attained (eq. 10)."""
    pieces, curve, start, width = live
    split: np.ndarray | slice
    carry: np.ndarray | slice
    if n_split < len(curve):  # over the cap: split the most promising pieces, carry the rest
        order = np.argpartition(lo, n_split - 1)
        split, carry = order[:n_split], order[n_split:]
    else:
        split, carry = slice(None), slice(0, 0)
    sp, sc, ss, sw = pieces[split], curve[split], start[split], width[split]
    left_t, right_t = _halves(pieces.shape[1] - 1)
    left, right = sp @ left_t, sp @ right_t
    half = 0.5 * sw
    _update_best(*best, group[sc], sc, left[:, -1], ss + half)
    return (
        np.concatenate([pieces[carry], left, right]),
        np.concatenate([curve[carry], sc, sc]),
        np.concatenate([start[carry], ss, ss + half]),
        np.concatenate([width[carry], half, half]),
    )


@cache
def _halves(m: int) -> tuple[np.ndarray, np.ndarray]:
    """Transposed subdivision matrices at 1/2 (eq. 12): ``cp @ left`` is the left half."""
    left_m, right_m = bezier.subdivision_matrices(m, 0.5)
    out = np.ascontiguousarray(left_m.T), np.ascontiguousarray(right_m.T)
    for a in out:
        a.setflags(write=False)
    return out


def _gap(upper: np.ndarray, lower: np.ndarray, sqrt: bool) -> np.ndarray:
    """``upper - lower``, on square roots with ``sqrt`` (squared quantities)."""
    if sqrt:
        return np.sqrt(np.maximum(upper, 0.0)) - np.sqrt(np.maximum(lower, 0.0))
    return upper - lower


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
    cp, group, n_groups, tol_g = _inputs(cp, tol, group, n_groups)
    best = (np.full(n_groups, np.inf), np.full(n_groups, -1, dtype=np.intp), np.zeros(n_groups))
    lower = np.full(n_groups, np.inf)
    if cp.shape[0] == 0:
        return Minimum(best[0], lower, best[1], best[2], np.ones(n_groups, dtype=bool))
    live = _first_pieces(cp, group, best, max_pieces)
    for _ in range(max_rounds):
        grp = group[live[1]]
        lo = live[0].min(axis=1)  # convex hull: the piece never goes below its control points
        if sqrt:
            root_best = np.sqrt(np.maximum(best[0], 0.0))
            gap_ok = np.sqrt(np.maximum(lo, 0.0)) >= root_best[grp] - tol_g[grp]
        else:
            gap_ok = lo >= best[0][grp] - tol_g[grp]
        if gap_ok.any():
            np.minimum.at(lower, grp[gap_ok], lo[gap_ok])
            keep = ~gap_ok
            live = (live[0][keep], live[1][keep], live[2][keep], live[3][keep])
            lo = lo[keep]
        n_live = len(live[1])
        n_split = min(n_live, max_pieces - n_live)
        if n_live == 0 or n_split <= 0:
            break
        if n_live <= FAN_UP_TO and n_live * FAN <= max_pieces:
            live = _fan_out(*live, FAN)
            # each new piece starts at a value its curve attains (eq. 10)
            _update_best(*best, group[live[1]], live[1], live[0][:, 0], live[2])
        else:
            live = _halve(live, lo, n_split, best, group)
    if len(live[1]):  # capped: what is left still bounds the minimum from below
        np.minimum.at(lower, group[live[1]], live[0].min(axis=1))
    # Re-evaluate the attained values from the original curves by de Casteljau (eq. 11).
    best_val, best_curve, best_tau = best
    has = best_curve >= 0
    upper = best_val.copy()
    if has.any():
        upper[has] = bezier.evaluate(cp[best_curve[has], :, None], best_tau[has])[:, 0]
    lower = np.minimum(lower, upper)
    gap = _gap(upper, lower, sqrt)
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
