"""Bézier algebra on control points, vectorized and degree-generic.

Conventions: a curve of degree ``n`` in ``d`` dimensions has control points of shape
``(..., n + 1, d)`` (a scalar curve has shape ``(..., n + 1)`` where a function says so).
Every linear operation is also offered as a matrix ``M`` acting on the left of the control
points (``M @ cp``), because the planner needs them as linear maps on its variables.
The parameter is ``tau in [0, 1]``; with a duration ``T`` the time is ``t = tau * T`` (eq. 19).

Equation numbers refer to Sabetghadam, Cunha, Pascoal, "Real-time Trajectory Generation for
Multiple Drones using Bézier Curves".
"""

from __future__ import annotations

from functools import cache, lru_cache
from math import comb

import numpy as np

__all__ = [
    "bernstein",
    "de_casteljau",
    "derivative",
    "derivative_matrix",
    "elevation_matrix",
    "evaluate",
    "gram_matrix",
    "interval_matrix",
    "product",
    "product_matrix",
    "split_matrices",
    "squared_norm",
    "subdivide",
    "subdivision_matrices",
]


def _readonly(a: np.ndarray) -> np.ndarray:
    a.setflags(write=False)
    return a


@cache
def _binomials(n: int) -> tuple[float, ...]:
    return tuple(float(comb(n, k)) for k in range(n + 1))


@cache
def _exponents(n: int) -> tuple[np.ndarray, np.ndarray]:
    i = np.arange(n + 1)
    return _readonly(i), _readonly(n - i)


def bernstein(n: int, tau: np.ndarray | float) -> np.ndarray:
    """Bernstein basis ``B_{i,n}(tau) = C(n,i) (1-tau)^(n-i) tau^i`` (eq. 8).

    Returns shape ``tau.shape + (n + 1,)``.
    """
    if isinstance(tau, float):  # one instant (the receive and setpoint paths): plain floats
        return np.array(_bernstein_at(n, tau))
    tau = np.asarray(tau, dtype=float)[..., None]
    i, n_i = _exponents(n)
    return np.array(_binomials(n)) * (1.0 - tau) ** n_i * tau**i


def _bernstein_at(n: int, tau: float) -> list[float]:
    """Eq. 8 at one ``tau`` by running products of ``tau`` and ``1 - tau``."""
    u = 1.0 - tau
    t_pow = [1.0] * (n + 1)
    u_pow = [1.0] * (n + 1)
    for k in range(1, n + 1):
        t_pow[k] = t_pow[k - 1] * tau
        u_pow[k] = u_pow[k - 1] * u
    c = _binomials(n)
    return [c[k] * u_pow[n - k] * t_pow[k] for k in range(n + 1)]


def de_casteljau(cp: np.ndarray, tau0: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """De Casteljau's recursion (eq. 11) at ``tau0``.

    Returns ``(point, left, right)``: the point ``r(tau0)`` and the control points of the two
    pieces ``[0, tau0]`` and ``[tau0, 1]`` (eq. 12). ``cp`` has shape ``(..., n + 1, d)``.
    """
    cp = np.asarray(cp, dtype=float)
    n = cp.shape[-2] - 1
    left = [cp[..., 0, :]]
    right = [cp[..., n, :]]
    r = cp
    for _ in range(n):
        r = (1.0 - tau0) * r[..., :-1, :] + tau0 * r[..., 1:, :]
        left.append(r[..., 0, :])
        right.append(r[..., -1, :])
    return r[..., 0, :], np.stack(left, axis=-2), np.stack(right[::-1], axis=-2)


def evaluate(cp: np.ndarray, tau: np.ndarray | float) -> np.ndarray:
    """Point(s) of the curve at ``tau`` by de Casteljau (eq. 11), vectorized over ``tau``.

    ``cp`` has shape ``(n + 1, d)`` (or ``(..., n + 1, d)``, broadcast against ``tau``);
    returns ``tau.shape + (d,)``.
    """
    cp = np.asarray(cp, dtype=float)
    tau = np.asarray(tau, dtype=float)
    t = tau[..., None, None]
    r = np.broadcast_to(cp, tau.shape + cp.shape[-2:]) if cp.ndim == 2 else cp
    for _ in range(cp.shape[-2] - 1):
        r = (1.0 - t) * r[..., :-1, :] + t * r[..., 1:, :]
    return r[..., 0, :]


@cache
def _derivative_matrix(n: int, order: int) -> np.ndarray:
    m = np.eye(n + 1)
    for j in range(order):
        k = n - j
        d = np.zeros((k, k + 1))
        idx = np.arange(k)
        d[idx, idx] = -k
        d[idx, idx + 1] = k
        m = d @ m
    return _readonly(m)


def derivative_matrix(n: int, order: int = 1, duration: float = 1.0) -> np.ndarray:
    """Matrix of shape ``(n - order + 1, n + 1)`` giving the control points of the
    ``order``-th time derivative of a degree-``n`` curve over ``[0, duration]`` (eq. 21).

    For ``order = 1``: ``v_k = n (y_{k+1} - y_k) / T``; for ``order = 2``:
    ``a_k = n (n-1) (y_{k+2} - 2 y_{k+1} + y_k) / T^2``.
    """
    if not 0 <= order <= n:
        raise ValueError(f"derivative order {order} out of range for degree {n}")
    return _derivative_matrix(n, order) / duration**order


def derivative(cp: np.ndarray, order: int = 1, duration: float = 1.0) -> np.ndarray:
    """Control points of the ``order``-th time derivative (eq. 20-21)."""
    cp = np.asarray(cp, dtype=float)
    return derivative_matrix(cp.shape[-2] - 1, order, duration) @ cp


@lru_cache(maxsize=256)  # bounded: a replan in flight asks for a new tau0 each time
def _subdivision_matrices(n: int, tau0: float) -> tuple[np.ndarray, np.ndarray]:
    _, left, right = de_casteljau(np.eye(n + 1), tau0)
    return _readonly(left), _readonly(right)


def subdivision_matrices(n: int, tau0: float) -> tuple[np.ndarray, np.ndarray]:
    """Matrices ``(L, R)``, each ``(n + 1, n + 1)``, with ``L @ cp`` and ``R @ cp`` the control
    points of the pieces ``[0, tau0]`` and ``[tau0, 1]`` (eq. 12)."""
    return _subdivision_matrices(int(n), float(tau0))


def subdivide(cp: np.ndarray, tau0: float) -> tuple[np.ndarray, np.ndarray]:
    """Control points of the two pieces of the curve split at ``tau0`` (eq. 12), as the
    subdivision matrices times ``cp``: a fleet's curves split at the same ``tau0`` share
    them (de Casteljau's recurrence per curve took 60 us of Python; a product, 3 us)."""
    cp = np.asarray(cp, dtype=float)
    left, right = _subdivision_matrices(cp.shape[-2] - 1, float(tau0))
    return left @ cp, right @ cp


@cache
def _interval_matrix(n: int, a: float, b: float) -> np.ndarray:
    _, right = _subdivision_matrices(n, a)
    if a >= 1.0:
        return _readonly(np.tile(right[-1:], (n + 1, 1)))
    left, _ = _subdivision_matrices(n, (b - a) / (1.0 - a))
    return _readonly(left @ right)


def interval_matrix(n: int, a: float, b: float) -> np.ndarray:
    """Matrix giving the control points of the piece ``[a, b]`` of the curve, re-parametrized
    over ``[0, 1]``: a split at ``a`` (eq. 12), then a split of the right part at
    ``(b - a) / (1 - a)``."""
    if not 0.0 <= a <= b <= 1.0:
        raise ValueError(f"need 0 <= a <= b <= 1, got a={a}, b={b}")
    return _interval_matrix(int(n), float(a), float(b))


def split_matrices(n: int, pieces: int) -> np.ndarray:
    """Stack ``(pieces, n + 1, n + 1)`` of matrices for ``pieces`` equal sub-intervals (eq. 12)."""
    edges = np.linspace(0.0, 1.0, pieces + 1)
    return np.stack([interval_matrix(n, edges[s], edges[s + 1]) for s in range(pieces)])


@cache
def _elevation_matrix(n: int, r: int) -> np.ndarray:
    # Row j of the elevated curve: sum_i C(n,i) C(r,j-i) / C(n+r,j) * cp_i  (eq. 14)
    e = np.zeros((n + r + 1, n + 1))
    for j in range(n + r + 1):
        for i in range(max(0, j - r), min(n, j) + 1):
            e[j, i] = comb(n, i) * comb(r, j - i) / comb(n + r, j)
    return _readonly(e)


def elevation_matrix(n: int, r: int = 1) -> np.ndarray:
    """Matrix ``(n + r + 1, n + 1)`` raising the degree by ``r`` without changing the curve
    (eq. 14; for ``r = 1`` it is eq. 15)."""
    if r < 0:
        raise ValueError("elevation r must be >= 0")
    return _elevation_matrix(int(n), int(r))


@cache
def _product_weights(n: int, m: int) -> np.ndarray:
    w = np.zeros((n + m + 1, n + 1, m + 1))
    for i in range(n + 1):
        for j in range(m + 1):
            w[i + j, i, j] = comb(n, i) * comb(m, j) / comb(n + m, i + j)
    return _readonly(w)


def product_matrix(n: int, m: int) -> np.ndarray:
    """Tensor ``W`` of shape ``(n + m + 1, n + 1, m + 1)`` of the Bernstein product formula:
    ``(f g)_k = sum_{i+j=k} C(n,i) C(m,j) / C(n+m,k) f_i g_j``."""
    return _product_weights(int(n), int(m))


def product(f: np.ndarray, g: np.ndarray) -> np.ndarray:
    """Control points of the product of two scalar Bézier curves, shapes ``(..., n + 1)`` and
    ``(..., m + 1)``; returns ``(..., n + m + 1)``."""
    f = np.asarray(f, dtype=float)
    g = np.asarray(g, dtype=float)
    w = product_matrix(f.shape[-1] - 1, g.shape[-1] - 1)
    return np.einsum("kij,...i,...j->...k", w, f, g)


def squared_norm(cp: np.ndarray) -> np.ndarray:
    """Control points of ``||r(tau)||^2`` for a vector curve ``(..., n + 1, d)``: a scalar
    Bézier of degree ``2 n`` with exact control points ``(..., 2 n + 1)`` (used for eq. 23)."""
    cp = np.asarray(cp, dtype=float)
    n = cp.shape[-2] - 1
    w = product_matrix(n, n)
    gram = np.matmul(cp, np.swapaxes(cp, -1, -2))  # r_i . r_j, (..., n + 1, n + 1)
    return np.tensordot(gram, w, axes=([-2, -1], [1, 2]))


@cache
def _bernstein_gram(m: int) -> np.ndarray:
    # int_0^1 B_{i,m} B_{j,m} dtau = C(m,i) C(m,j) / ((2m + 1) C(2m, i+j))
    g = np.empty((m + 1, m + 1))
    for i in range(m + 1):
        for j in range(m + 1):
            g[i, j] = comb(m, i) * comb(m, j) / ((2 * m + 1) * comb(2 * m, i + j))
    return _readonly(g)


@cache
def _gram_matrix(n: int, k: int) -> np.ndarray:
    d = _derivative_matrix(n, k)
    return _readonly(d.T @ _bernstein_gram(n - k) @ d)


def gram_matrix(n: int, k: int) -> np.ndarray:
    """Closed-form ``G`` with ``cp^T G cp = int_0^1 ||d^k y / dtau^k||^2 dtau`` (the cost, eq. 26)
    for a degree-``n`` curve; shape ``(n + 1, n + 1)``, symmetric positive semidefinite."""
    if not 0 <= k <= n:
        raise ValueError(f"derivative order {k} out of range for degree {n}")
    return _gram_matrix(int(n), int(k))
