"""``planner.method: nlp``: the paper's formulation as a nonlinear programme, solved by SLSQP.

Variables: the free control points ``z`` of our planner (``x = S z + F b_h``, boundary
conditions fixed). Constraints on the pieces of the mission's constraint strategy (for
``adaptive``: its finest pieces on every segment, 16 for separation and 8 for the bounds):

* separation (eq. 23 through eq. 25): the control points of each pair's squared-distance
  Bézier ``||r(tau)||^2`` (degree ``2 n``, Bernstein product) after the same de Casteljau
  subdivision (eq. 12) ``>= R^2``, nonlinear (quadratic) in ``z``; obstacles likewise with the
  centre ``c(t)`` elevated to degree ``n`` (eq. 14) and the radius;
* the derivative control points (eq. 21) on pieces within the speed and acceleration limits
  (eq. 22), and the position control points inside the geofence: linear.

Cost: eq. (26), exactly ours. SciPy SLSQP with exact gradients from the straight lines.
"""

from __future__ import annotations

import time

import numpy as np

from ... import bezier
from ...mission import Mission
from ..fleet import ADAPTIVE_BOUND_LEVELS, ADAPTIVE_SEPARATION_LEVELS, PlanResult
from ..pieces import make_library
from . import common

MAX_ITERATIONS = 500


def piece_matrices(degree: int, kind: str, param: int, finest: int) -> np.ndarray:
    """``(P, K, degree + 1)``: the pieces of a strategy (``adaptive``: its finest level)."""
    if kind == "adaptive":
        lib = make_library(degree, kind, param, finest, finest)
    else:
        lib = make_library(degree, kind, param, 0, 0)
    return lib.matrices[lib.initial]


def separation_rows(setup: common.Setup) -> common.QuadraticRows:
    """Quadratic forms ``C_{p,k} = sum_l L_p[k, l] W[l]`` with ``W`` the Bernstein product
    (``||r||^2`` has control points ``sum_ij W[l, i, j] r_i . r_j``) and ``L_p`` the piece."""
    p = setup.problem
    n, m = p.basis.degree, p.basis.segments
    kind, param = setup.strategy
    pieces = piece_matrices(2 * n, kind, param, ADAPTIVE_SEPARATION_LEVELS[1])
    forms = np.einsum("pkl,lij->pkij", pieces, bezier.product_matrix(n, n))
    forms = forms.reshape(-1, n + 1, n + 1)
    seg = np.repeat(np.arange(m), len(forms))
    return common.QuadraticRows.of(setup, seg, np.tile(forms, (m, 1, 1)))


def bound_rows(setup: common.Setup) -> list[common.LinearRows]:
    """Derivative control points of order m (eq. 21, segment parameter) on the pieces."""
    p = setup.problem
    n, m = p.basis.degree, p.basis.segments
    kind, param = setup.strategy
    out = []
    for order in common.bound_orders(p):
        pieces = piece_matrices(n - order, kind, param, ADAPTIVE_BOUND_LEVELS[1])
        mats = np.matmul(pieces, bezier.derivative_matrix(n, order)).reshape(-1, n + 1)
        seg = np.repeat(np.arange(m), len(mats))
        out.append(common.LinearRows(order, seg, np.tile(mats, (m, 1))))
    return out


def plan(
    mission: Mission, constraints: str | None = None, tracking_tolerance: float | None = None
) -> PlanResult:
    """Plan with the paper's nonlinear programme; the plan goes through the exact checker."""
    t0 = time.perf_counter()
    setup = common.prepare(mission, constraints, tracking_tolerance)
    if isinstance(setup, PlanResult):
        return setup
    z, info = common.solve_slsqp(setup, separation_rows(setup), bound_rows(setup), MAX_ITERATIONS)
    return common.finish(setup, z, info, t0)
