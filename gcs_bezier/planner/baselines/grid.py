"""``planner.method: grid:DT``: time gridding, the constraints at sampled instants only.

The instants ``t_k = k DT`` in ``[0, T]`` (the paper compares with DT = 1 s). At each, with
``sigma`` the parameter in its segment and ``B`` the Bernstein basis (eq. 8):

* separation: ``||p_i(t_k) - p_j(t_k)||^2 >= R^2`` (eq. 23 at ``t_k`` only; obstacles alike),
  the quadratic form ``C = w w^T`` with ``w = B_n(sigma)`` on the segment's control points;
* speed and acceleration (eq. 22 at ``t_k``): ``|B_{n-m}(sigma) D_m y| <= lim h^m`` with ``D_m``
  the derivative matrix (eq. 21); the geofence on the position at ``t_k``.

Same variables, cost (eq. 26) and solver (SLSQP, exact gradients) as :mod:`.nlp`. Nothing is
imposed between the samples: the exact checker reports how far the plan breaks R there.
"""

from __future__ import annotations

import time

import numpy as np

from ... import bezier
from ...mission import Mission
from ..fleet import PlanResult
from . import common

MAX_ITERATIONS = 500


def samples(setup: common.Setup, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """``(seg, sigma)`` of the instants ``k dt`` in ``[0, T]``."""
    m = setup.problem.basis.segments
    t = dt * np.arange(int(np.floor(setup.duration / dt * (1 + 1e-12))) + 1)
    seg = np.minimum((t / setup.h).astype(int), m - 1)
    return seg, t / setup.h - seg


def position_weights(setup: common.Setup, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """``(seg, w)``: the position at each instant is ``w @ y_seg`` (``w = B_n(sigma)``)."""
    seg, sigma = samples(setup, dt)
    return seg, bezier.bernstein(setup.problem.basis.degree, sigma)


def separation_rows(setup: common.Setup, dt: float) -> common.QuadraticRows:
    """The squared distance at each instant as the form ``w w^T``."""
    seg, w = position_weights(setup, dt)
    return common.QuadraticRows.of(setup, seg, w[:, :, None] * w[:, None, :])


def bound_rows(setup: common.Setup, dt: float) -> list[common.LinearRows]:
    """Derivatives of order m (segment parameter) at each instant: ``B_{n-m}(sigma) D_m``."""
    n = setup.problem.basis.degree
    seg, sigma = samples(setup, dt)
    return [
        common.LinearRows(
            order, seg, bezier.bernstein(n - order, sigma) @ bezier.derivative_matrix(n, order)
        )
        for order in common.bound_orders(setup.problem)
    ]


def plan(
    mission: Mission, constraints: str | None = None, tracking_tolerance: float | None = None
) -> PlanResult:
    """Plan with the constraints at ``planner.method``'s instants only; then the checker."""
    t0 = time.perf_counter()
    setup = common.prepare(mission, constraints, tracking_tolerance)
    if isinstance(setup, PlanResult):
        return setup
    method_dt = mission.planner.method_dt
    assert method_dt is not None  # grid:DT and ipopt[:DT] always have one
    dt = float(method_dt)
    quad, linear = separation_rows(setup, dt), bound_rows(setup, dt)
    z, info = common.solve_slsqp(setup, quad, linear, MAX_ITERATIONS)
    info["sample_period_s"] = dt
    return common.finish(setup, z, info, t0)
