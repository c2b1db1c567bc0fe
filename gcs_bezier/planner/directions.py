"""Separating directions for the linearized distance constraints.

For a relative curve ``r(t)`` (two drones, or a drone and an obstacle centre) on one piece, a unit
direction ``n`` with ``n . r_k >= R`` for every control point ``r_k`` of the piece implies
``||r(t)|| >= n . r(t) >= R`` for the whole piece (convex hull property, eq. 25). These functions
pick ``n``: from the straight-line guess for the first iterate, then from the previous iterate.
"""

from __future__ import annotations

import numpy as np


def _unit(v: np.ndarray, eps: float = 1e-12) -> tuple[np.ndarray, np.ndarray]:
    norm = np.sqrt(np.add.reduce(v * v, axis=-1))  # np.linalg.norm's sum, without its checks
    return v / np.maximum(norm, eps)[..., None], norm


def _perpendicular(line: np.ndarray) -> np.ndarray:
    """A fixed-handed horizontal perpendicular of each relative path (a roundabout about the
    vertical axis): the same sense for every pair, so crossing pairs all turn the same way."""
    d = line.shape[-1]
    if d == 2:
        return np.stack([-line[..., 1], line[..., 0]], axis=-1)
    up = np.zeros_like(line)
    up[..., 2] = 1.0
    perp = np.cross(up, line)
    vertical = np.linalg.norm(perp, axis=-1) < 1e-9 * np.maximum(np.linalg.norm(line, axis=-1), 1)
    if vertical.any():  # a purely vertical relative path: turn about the north axis instead
        north = np.zeros_like(line)
        north[..., 0] = 1.0
        perp[vertical] = np.cross(north[vertical], line[vertical])
    return perp


def initial_directions(
    r_start: np.ndarray, r_goal: np.ndarray, tau: np.ndarray, clearance: np.ndarray
) -> np.ndarray:
    """Directions along the relative straight line ``r(tau) = r_start + tau (r_goal - r_start)``.

    Let ``w`` be the point of that line closest to the origin, at ``tau*``. If the line keeps a
    clearance of at least ``R``, the direction is simply ``r(tau)/|r(tau)|``. If it comes closer,
    ``w`` is pushed out to length ``R`` (or, for a head-on line through the origin, replaced by
    ``R`` times a fixed-handed horizontal perpendicular), and the direction
    ``w_eff + (tau - tau*) (r_goal - r_start)`` turns smoothly from the start side to the goal
    side around the other drone instead of flipping across it.

    Shapes: ``r_start, r_goal (G, d)``, ``tau (G,)`` in ``[0, 1]``, ``clearance (G,)``.
    """
    line = r_goal - r_start
    ll = np.einsum("gd,gd->g", line, line)
    tstar = np.where(
        ll > 1e-18, np.clip(-np.einsum("gd,gd->g", r_start, line) / np.maximum(ll, 1e-18), 0, 1), 0
    )
    w = r_start + tstar[:, None] * line
    w_hat, w_len = _unit(w)
    head_on = w_len < 1e-6 * np.maximum(np.sqrt(ll), 1.0)
    if head_on.any():
        w_hat[head_on] = _unit(_perpendicular(line[head_on]))[0]
    w_eff = w_hat * np.maximum(w_len, clearance)[:, None]
    return _unit(w_eff + (tau - tstar)[:, None] * line)[0]


def nearest_points(samples: np.ndarray, group: np.ndarray) -> np.ndarray:
    """For each group id, the sample ``(S, d)`` nearest the origin; returns ``(max id + 1, d)``
    (rows of ids that do not occur are zero)."""
    out = np.zeros((group.max() + 1 if len(group) else 0, samples.shape[1]))
    if not len(group):
        return out
    dist = np.linalg.norm(samples, axis=1)
    order = np.lexsort((dist, group))
    first = order[np.r_[True, group[order][1:] != group[order][:-1]]]
    out[group[first]] = samples[first]
    return out


def around_nearest(points: np.ndarray, nearest: np.ndarray, clearance: np.ndarray) -> np.ndarray:
    """Directions of curve points ``(G, d)`` after shifting the curve so that its point nearest
    the origin, ``nearest (G, d)``, is at least ``clearance`` away (used for obstacles, whose
    relative curve is not a straight line when they move)."""
    w_hat, w_len = _unit(nearest)
    w_eff = w_hat * np.maximum(w_len, clearance)[:, None]
    return _unit(points - nearest + w_eff)[0]


def min_norm_directions(points: np.ndarray, iterations: int = 4) -> np.ndarray:
    """Approximate ``argmax_{|n|=1} min_k n . r_k`` for each point set ``(G, K, d)``.

    That maximizer is the direction of the point of the convex hull closest to the origin;
    it is found by a few vectorized Frank-Wolfe steps with exact line search, started at the
    closest control point.
    """
    # ufunc reductions rather than np.sum, np.argmin and np.clip: the same arithmetic without
    # their Python wrappers, which cost more than the arithmetic on these small arrays
    add, g_idx = np.add.reduce, np.arange(points.shape[0])
    x = points[g_idx, add(points * points, axis=2).argmin(axis=1)]
    for _ in range(iterations):
        s = points[g_idx, np.matmul(points, x[:, :, None])[:, :, 0].argmin(axis=1)]
        dx = s - x
        step = -add(x * dx, axis=1) / np.maximum(add(dx * dx, axis=1), 1e-18)
        x = x + np.minimum(np.maximum(step, 0.0), 1.0)[:, None] * dx
    return _unit(x)[0]


def support(points: np.ndarray, directions: np.ndarray) -> np.ndarray:
    """``min_k n . r_k`` for point sets ``(G, K, d)`` and directions ``(G, d)``."""
    return np.matmul(points, directions[:, :, None])[:, :, 0].min(axis=1)


def best_directions(points: np.ndarray, previous: np.ndarray) -> np.ndarray:
    """The better of the previous and the min-norm direction for each piece, so that an iterate
    that satisfied its constraints still satisfies the next ones (the SCP stays monotone)."""
    fresh = min_norm_directions(points)
    # a piece whose hull holds the origin has no separating direction: keep the old one
    degenerate = np.add.reduce(fresh * fresh, axis=1) < 0.25
    keep = degenerate | (support(points, previous) >= support(points, fresh))
    return np.where(keep[:, None], previous, fresh)
