"""Separation: drone against drone and drone against obstacle, over continuous time.

On each common time interval the relative curve ``r = p_i - p_j`` (or drone minus obstacle
centre ``c(t) = center + velocity t``, degree 1 in ``t``, elevated to the drone's degree, eq.
14) is one Bézier curve, and ``||r||^2`` (eq. 23) a scalar Bézier of degree ``2 n`` with exact
control points; its minimum comes from the exact minimiser. Cylinders are infinite vertical:
only x and y count.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from .. import bezier
from ..boxes import pair_indices
from .curves import vec
from .minimum import branch_and_bound
from .report import CheckReport, PairResult, fmt_point

if TYPE_CHECKING:
    from ..mission import Mission

__all__ = ["check_drone_pairs", "check_obstacles", "separation", "squared_norm"]

#: pair curves per batch in one branch-and-bound call (memory cap)
BATCH_CURVES = 1 << 17


def squared_norm(cp: np.ndarray) -> np.ndarray:
    """Same control points as ``bezier.squared_norm`` (Bernstein product formula), as matmuls.

    ``(||r||^2)_k = sum_{i+j=k} C(n,i) C(n,j) / C(2n,k) <r_i, r_j>``; a ``(C, n + 1, k)`` batch
    gives ``(C, 2 n + 1)``. One batched Gram product and one matmul instead of a 3-operand einsum.
    """
    n1 = cp.shape[-2]
    w = bezier.product_matrix(n1 - 1, n1 - 1).reshape(2 * n1 - 1, n1 * n1)
    gram = cp @ np.swapaxes(cp, -1, -2)
    return gram.reshape(*cp.shape[:-2], n1 * n1) @ w.T


def separation(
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
    sq = squared_norm(curves)
    res = branch_and_bound(sq, tol, groups_of_curve, n_groups, sqrt=True)
    dist = np.sqrt(np.maximum(res.upper, 0.0))
    low = np.sqrt(np.maximum(res.lower, 0.0))
    iv = interval_of_curve[np.maximum(res.curve, 0)]
    t = edges[iv] + res.tau * (edges[iv + 1] - edges[iv])
    return dist, low, t


def pair_batches(n_pairs: int, per_pair: int) -> list[slice]:
    """Slices of the pairs, each at most :data:`BATCH_CURVES` curves of ``per_pair``."""
    step = max(1, BATCH_CURVES // max(1, per_pair))
    return [slice(s, min(s + step, n_pairs)) for s in range(0, n_pairs, step)]


def check_drone_pairs(
    xs: np.ndarray, ids: list[str], edges: np.ndarray, safety: float, tol: float
) -> list[PairResult]:
    """Every drone pair's closest approach against the safety distance; ``xs`` ``(D, I, N + 1,
    d)``: each drone's control points on each interval of ``edges``."""
    n_drones, n_int, n1, dims = xs.shape
    ii, jj = pair_indices(n_drones)
    out = []
    for sl in pair_batches(len(ii), n_int):
        bi, bj = ii[sl], jj[sl]
        rel = (xs[bi] - xs[bj]).reshape(-1, n1, dims)  # (P * I, N+1, d)
        n_p = len(bi)
        grp = np.repeat(np.arange(n_p), n_int)
        ivl = np.tile(np.arange(n_int), n_p)
        dist, low, t = separation(rel, edges, tol, grp, n_p, ivl)
        for q in range(n_p):
            d, lb = float(dist[q]), float(low[q])
            ok = bool(d >= safety and lb >= safety - tol)
            out.append(PairResult(ids[bi[q]], ids[bj[q]], "drone", d, lb, float(t[q]), safety, ok))
    return out


def check_obstacles(
    xs: np.ndarray,
    ids: list[str],
    edges: np.ndarray,
    mission: Mission,
    tol: float,
    report: CheckReport,
) -> None:
    """Every drone's closest approach to every obstacle's centre against its radius, into
    ``report`` (an obstacle that does not fit the mission's dims: a problem). All obstacles in
    one call of the minimiser: a cylinder's relative curve has its vertical axis zeroed."""
    n_drones, n_int, n1, dims = xs.shape
    e1 = bezier.elevation_matrix(1, n1 - 2)
    kept, rels = [], []
    for ob in mission.obstacles:
        center, vel = vec(ob.center), vec(ob.velocity)
        kdim = 2 if (ob.type == "cylinder" or dims == 2) else dims
        if center.size < kdim or vel.size != center.size:
            report.problems.append(
                f"obstacle {ob.id}: center {fmt_point(center)} / velocity {fmt_point(vel)} do "
                f"not fit a {ob.type} in {dims} dims"
            )
            continue
        center, vel = center[:kdim], vel[:kdim]
        ends = np.stack([center + vel * edges[:-1, None], center + vel * edges[1:, None]], 1)
        obst = np.zeros((n_int, n1, dims))
        obst[..., :kdim] = e1 @ ends  # (I, N+1, k): c(t) is degree 1 in t, elevated (eq. 14)
        rel = xs - obst[None]
        rel[..., kdim:] = 0.0  # an infinite vertical cylinder: only x and y count
        kept.append(ob)
        rels.append(rel.reshape(-1, n1, dims))
    if not kept:
        return
    n_groups = len(kept) * n_drones  # group o * D + q: obstacle o, drone q
    grp = np.repeat(np.arange(n_groups), n_int)
    ivl = np.tile(np.arange(n_int), n_groups)
    dist, low, t = separation(np.concatenate(rels), edges, tol, grp, n_groups, ivl)
    for o, ob in enumerate(kept):
        radius = float(ob.radius)
        for q in range(n_drones):
            g = o * n_drones + q
            d, lb = float(dist[g]), float(low[g])
            ok = bool(d >= radius and lb >= radius - tol)
            report.pairs.append(
                PairResult(ids[q], str(ob.id), "obstacle", d, lb, float(t[g]), radius, ok)
            )
