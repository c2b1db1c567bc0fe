"""Free-variable parametrization of a drone's piecewise Bézier trajectory.

Each drone axis has ``M`` segments of degree ``n`` and equal duration ``h = T / M``. The first
three control points of segment 0 and the last three of segment ``M - 1`` are fixed by the
boundary conditions (eq. 21 read backwards); the first three of every later segment follow from
C2 continuity with the previous one. What remains is the vector ``z`` of free control points:

    x = S z + F b_h,    b_h = [p0, v0 h, a0 h^2, pf, vf h, af h^2]

with ``x`` the stacked control points ``(M (n + 1),)`` of one axis. ``S`` and ``F`` do not depend on
``T``: the duration enters only through ``b_h``, which keeps the QP's sparsity and values fixed
when the minimum-time search changes ``T``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cache

import numpy as np

from .. import bezier


@dataclass(frozen=True, eq=False)  # compared and hashed as itself: make_basis caches them
class Basis:
    degree: int
    segments: int
    S: np.ndarray  # (M, n + 1, nz)
    F: np.ndarray  # (M, n + 1, 6)

    @property
    def nz(self) -> int:
        return self.S.shape[2]

    def boundary_terms(self, start: np.ndarray, goal: np.ndarray, h: float) -> np.ndarray:
        """``b_h`` for arrays ``start``/``goal`` of shape ``(..., 3, d)`` (position, velocity,
        acceleration rows); returns ``(..., d, 6)``."""
        scale = np.array([1.0, h, h * h])
        b = np.concatenate([start * scale[:, None], goal * scale[:, None]], axis=-2)
        return np.swapaxes(b, -1, -2)

    def control_points(self, z: np.ndarray, b_h: np.ndarray) -> np.ndarray:
        """Control points ``(..., M, n + 1, d)`` from ``z (..., d, nz)`` and ``b_h (..., d, 6)``."""
        return self.constant_points(b_h) + self.free_points(z)

    def free_points(self, z: np.ndarray) -> np.ndarray:
        """The ``S z`` part alone, ``(..., M, n + 1, d)``."""
        return _apply(self.S, z)

    def constant_points(self, b_h: np.ndarray) -> np.ndarray:
        """The ``F b_h`` part alone, ``(..., M, n + 1, d)``."""
        return _apply(self.F, b_h)


def _apply(mat: np.ndarray, v: np.ndarray) -> np.ndarray:
    """``mat (M, K, f)`` applied to ``v (..., d, f)``: ``(..., M, K, d)``, as one matrix product
    (``np.tensordot``'s own, without its axis bookkeeping, which costs more on the small
    arrays of an SCP iteration)."""
    m, k, f = mat.shape
    flat = v.reshape(math.prod(v.shape[:-1]), f) @ mat.transpose(2, 0, 1).reshape(f, m * k)
    nb = v.ndim - 2  # batch axes before d
    return flat.reshape(*v.shape[:-1], m, k).transpose(*range(nb), nb + 1, nb + 2, nb)


def fit_free_points(
    basis: Basis, tau: np.ndarray, points: np.ndarray, b_h: np.ndarray
) -> np.ndarray:
    """The free control points ``z (N, d, nz)`` whose trajectories pass closest, in least
    squares, through ``points (N, K, d)`` at the normalised times ``tau (K,)`` in ``[0, 1]``
    (the whole trajectory's), the boundary terms ``b_h (N, d, 6)`` kept: a warm start from
    a trajectory the drones already fly (eq. 7 at each sample: Bernstein weights times ``S z +
    F b_h`` of the segment it falls in)."""
    m, n = basis.segments, basis.degree
    seg = np.minimum((tau * m).astype(int), m - 1)
    w = bezier.bernstein(n, tau * m - seg)  # (K, n + 1)
    a = np.einsum("kj,kjf->kf", w, basis.S[seg])  # (K, nz)
    fixed = np.einsum("kj,kjf,idf->ikd", w, basis.F[seg], b_h)  # (N, K, d)
    rhs = (points - fixed).transpose(1, 0, 2).reshape(len(tau), -1)  # (K, N d)
    z, *_ = np.linalg.lstsq(a, rhs, rcond=None)
    return z.T.reshape(points.shape[0], points.shape[2], basis.nz)


@cache
def make_basis(degree: int, segments: int) -> Basis:
    """Build ``S`` and ``F`` for degree ``n >= 5`` and ``M >= 1`` segments (cached, read-only)."""
    n, m = degree, segments
    if n < 5:
        raise ValueError("degree must be >= 5 for position, velocity and acceleration conditions")
    nz = m * (n - 2) - 3
    e = np.zeros((m, n + 1, nz + 6))
    p0, v0, a0, pf, vf, af = (nz + i for i in range(6))
    c1, c2 = 1.0 / n, 1.0 / (n * (n - 1))
    e[0, 0, p0] = 1.0
    e[0, 1, [p0, v0]] = [1.0, c1]
    e[0, 2, [p0, v0, a0]] = [1.0, 2 * c1, c2]
    k = 0
    for s in range(m):
        if s > 0:  # C2 join with equal durations
            prev = e[s - 1]
            e[s, 0] = prev[n]
            e[s, 1] = 2 * prev[n] - prev[n - 1]
            e[s, 2] = prev[n - 2] - 4 * prev[n - 1] + 4 * prev[n]
        last = n if s < m - 1 else n - 3
        for i in range(3, last + 1):
            e[s, i, k] = 1.0
            k += 1
    e[m - 1, n, pf] = 1.0
    e[m - 1, n - 1, [pf, vf]] = [1.0, -c1]
    e[m - 1, n - 2, [pf, vf, af]] = [1.0, -2 * c1, c2]
    assert k == nz
    return Basis(n, m, _readonly(e[:, :, :nz].copy()), _readonly(e[:, :, nz:].copy()))


def _readonly(a: np.ndarray) -> np.ndarray:
    a.setflags(write=False)
    return a


def cost_matrices(basis: Basis, k: int) -> tuple[np.ndarray, np.ndarray]:
    """``(P, Q)`` with the cost (eq. 26) of one axis ``J = z^T P z + 2 z^T Q b_h + const``.

    The integral is over the whole trajectory in the normalized time ``tau = t / T``; a segment's
    local parameter is ``sigma = M tau - s``, so each segment's Gram matrix is weighted by
    ``M^(2k - 1)``.
    """
    g = bezier.gram_matrix(basis.degree, k) * basis.segments ** (2 * k - 1)
    p = np.einsum("skf,kl,slg->fg", basis.S, g, basis.S)
    q = np.einsum("skf,kl,slg->fg", basis.S, g, basis.F)
    return p, q


def cost_value(basis: Basis, k: int, cps: np.ndarray) -> float:
    """Cost (eq. 26) of control points ``(N, M, n + 1, d)``."""
    g = bezier.gram_matrix(basis.degree, k) * basis.segments ** (2 * k - 1)
    return float(np.einsum("iska,kl,isla->", cps, g, cps))
