"""What the baselines share: the problem's arrays, the constraint rows, SLSQP, the checker.

Every baseline optimises the free control points ``z`` of :mod:`..basis` (``x = S z + F b_h``,
the boundary conditions fixed) for the cost of eq. (26), at a fixed duration, from the straight
lines (the cost's unconstrained minimiser), as ours does. The constraints are of two kinds:

* :class:`QuadraticRows`: ``r^T C_q r >= R^2`` on the relative control points ``r`` of a pair
  (drone minus drone, or minus an obstacle centre) on one segment, summed over the axes that
  count: the control points of the squared-distance polynomial (eq. 23) on a piece (``nlp``),
  or the squared distance at a sampled instant (``grid``, ``C = w w^T``);
* :class:`LinearRows`: ``lower <= L_q y <= upper`` on a segment's control points ``y``: the
  derivative control points (eq. 21) on pieces or the derivatives at sampled instants, against
  the speed and acceleration limits (eq. 22) or the geofence.

Rows whose value does not depend on ``z`` (fixed by the boundary conditions) are left out.
The margins are the QP's (``FleetProblem.margin``, ``bound_margin``, ``fence_margin``), so a
baseline's tolerance never eats into R. Every plan goes through the exact checker.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from functools import cached_property
from typing import Any

import numpy as np

from ... import bezier
from ...budget import budget_record, budgeted
from ...checker import check_plan
from ...mission import Mission, MissionError, parse_constraints
from ...plan import Certified
from ..basis import cost_matrices, cost_value
from ..directions import _perpendicular
from ..fleet import PlanResult, _precheck, _to_plan, build_problem
from ..numbers import stat
from ..scp import FleetProblem, Iterate, _obstacle_points

EPS = 1e-12  # a row coefficient below this is zero (the row is a constant)
START_SHARE = 1.0  # of R: the roundabout nudge of the start (:meth:`Setup.roundabout_start`)


@dataclass
class Setup:
    """A mission ready for a baseline: the budgeted problem's arrays at a fixed duration."""

    mission: Mission  # as given (the plan is checked against it, with the budget e)
    problem: FleetProblem  # arrays of the budgeted mission
    duration: float
    cert: Certified
    method: str
    constraints: str

    @property
    def strategy(self) -> tuple[str, int]:
        """``(kind, param)`` of the constraint strategy (``planner.constraints``)."""
        return parse_constraints(self.constraints)

    @property
    def e(self) -> float:
        return self.cert.tracking_tolerance

    @property
    def h(self) -> float:
        return self.duration / self.problem.basis.segments

    @property
    def shape(self) -> tuple[int, int, int]:
        """``(N, d, nz)``: the layout of ``z``."""
        p = self.problem
        return p.n_drones, p.dims, p.basis.nz

    @property
    def n_var(self) -> int:
        return int(np.prod(self.shape))

    @cached_property
    def b_h(self) -> np.ndarray:
        """``b_h (N, d, 6)`` of every drone axis."""
        p = self.problem
        return p.basis.boundary_terms(p.start, p.goal, self.h)

    @cached_property
    def fixed_points(self) -> np.ndarray:
        """``F b_h``: the control points at ``z = 0``, ``(N, M, n + 1, d)``."""
        return self.problem.basis.constant_points(self.b_h)

    @cached_property
    def obstacle_points(self) -> np.ndarray:
        """Obstacle centres as degree-n curves per segment, ``(O, M, n + 1, d)``."""
        p = self.problem
        n_o, m = len(p.obstacle_ids), p.basis.segments
        ob, sg = np.meshgrid(np.arange(n_o), np.arange(m), indexing="ij")
        pts = _obstacle_points(p, ob.ravel(), sg.ravel(), self.duration)
        return pts.reshape(n_o, m, p.basis.degree + 1, p.dims)

    def control_points(self, z: np.ndarray) -> np.ndarray:
        """Control points ``(N, M, n + 1, d)`` of ``z`` (flat or ``(N, d, nz)``)."""
        return self.problem.basis.control_points(np.reshape(z, self.shape), self.b_h)

    @cached_property
    def _cost(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
        """``P``, ``Q b_h (N, d, nz)``, the straight lines and the cost scale."""
        p = self.problem
        pm, qm = cost_matrices(p.basis, p.cost_derivative)
        lin = np.einsum("fg,iag->iaf", qm, self.b_h)
        z0 = -np.linalg.solve(pm, lin.reshape(-1, p.basis.nz).T).T.ravel()
        return pm, lin, z0, max(self.cost(z0), 1.0)

    def straight_lines(self) -> np.ndarray:
        """The cost's unconstrained minimiser (flat ``z``): where ours starts too."""
        return self._cost[2].copy()

    def roundabout_start(self, share: float = 1.0) -> np.ndarray:
        """The straight lines, deformed where two of them come closer than R, as ours' first
        separating directions read them (``directions.initial_directions``): the point ``w``
        of the relative straight line nearest the origin is pushed out to ``share * R``,
        along ``w`` or, for a head-on line, along a fixed-handed horizontal perpendicular
        (a roundabout). Each drone of the pair moves its free control points half the way
        (divided by the most the free points' Bernstein weights add up to, so that the curve,
        not only its control points, moves). From the exact straight lines, drones meeting at
        one instant give gradients that cannot pick a side, and SLSQP stalls there."""
        p = self.problem
        r = p.safety_distance
        ia, ib = np.triu_indices(p.n_drones, 1)
        rs = p.start[ia, 0] - p.start[ib, 0]
        line = p.goal[ia, 0] - p.goal[ib, 0] - rs
        ll = np.einsum("gd,gd->g", line, line)
        tstar = np.clip(-np.einsum("gd,gd->g", rs, line) / np.maximum(ll, 1e-18), 0.0, 1.0)
        w = rs + tstar[:, None] * line
        w_len = np.linalg.norm(w, axis=1)
        head_on = w_len < 1e-6 * max(r, 1.0)
        side = np.where(head_on[:, None], _perpendicular(line), w)
        side /= np.maximum(np.linalg.norm(side, axis=1, keepdims=True), 1e-12)
        gap = np.maximum(share * r - w_len, 0.0)
        # the curve's displacement when every free point moves by 1: B(sigma) S 1, at most
        moved = bezier.bernstein(p.basis.degree, np.linspace(0, 1, 33)) @ p.basis.S.sum(axis=2).T
        reach = float(moved.max())
        push = 0.5 * (gap / max(reach, 1e-6))[:, None] * side
        shift = np.zeros((p.n_drones, p.dims))
        np.add.at(shift, ia, push)
        np.add.at(shift, ib, -push)
        # obstacles: the sampled point of the relative curve nearest the centre (as ours'
        # ``directions.around_nearest``), pushed out to share * radius by the drone alone
        pairs = Pairs.of(p)
        obst = ~pairs.pair
        if obst.any():
            z0 = self.straight_lines()
            bodies = np.concatenate([self.control_points(z0), self.obstacle_points])
            a, b, mask = pairs.a[obst], pairs.b[obst], pairs.mask[obst]
            rel = (bodies[a] - bodies[b]) * mask[:, None, None, :]  # (G, M, n + 1, d)
            sigma = np.linspace(0.0, 1.0, 65)
            pts = np.einsum("kj,gsjd->gskd", bezier.bernstein(p.basis.degree, sigma), rel)
            pts = pts.reshape(len(a), -1, p.dims)
            dist = np.linalg.norm(pts, axis=2)
            g = np.arange(len(a))
            w, w_len = pts[g, dist.argmin(axis=1)], dist.min(axis=1)
            through = w_len < 1e-6 * max(r, 1.0)
            side = np.where(through[:, None], _perpendicular(pts[:, -1] - pts[:, 0]), w)
            side /= np.maximum(np.linalg.norm(side, axis=1, keepdims=True), 1e-12)
            radius = p.obstacle_radius[b - p.n_drones]
            gap = np.maximum(share * radius - w_len, 0.0)
            np.add.at(shift, a, (gap / max(reach, 1e-6))[:, None] * side * mask)
        return (np.reshape(self.straight_lines(), self.shape) + shift[:, :, None]).ravel()

    def cost(self, z: np.ndarray) -> float:
        """Eq. (26) of ``z``."""
        p = self.problem
        return cost_value(p.basis, p.cost_derivative, self.control_points(z))

    def scaled_cost(self, z: np.ndarray) -> tuple[float, np.ndarray]:
        """Eq. (26) divided by its value on the straight lines, and its exact gradient
        (``J = sum z^T P z + 2 z^T Q b_h + const`` per drone axis)."""
        pm, lin, _, scale = self._cost
        return self.cost(z) / scale, (2.0 * (np.reshape(z, self.shape) @ pm + lin) / scale).ravel()

    def cost_terms(self) -> tuple[np.ndarray, np.ndarray, float]:
        """``(P, Q b_h (N, d, nz), scale)``: eq. (26) is ``sum z^T P z + 2 z^T Q b_h`` plus a
        constant per drone axis (for a modelling language)."""
        pm, lin, _, scale = self._cost
        return pm, lin, scale


def prepare(
    mission: Mission, constraints: str | None, tracking_tolerance: float | None
) -> Setup | PlanResult:
    """The :class:`Setup`, or a :class:`PlanResult` saying why there is none (duration ``min``,
    a geofence the budget leaves empty, a start or goal no trajectory can leave)."""
    cfg = mission.planner
    strategy = constraints or cfg.constraints
    stats: dict[str, Any] = {"method": cfg.method, "constraints": strategy}
    if cfg.duration == "min":
        reason = (
            f"planner.method {cfg.method} plans at a fixed duration only (duration: min is "
            "for method qp)"
        )
        hint = "give planner.duration in seconds, e.g. the duration method qp finds"
        return PlanResult(None, None, False, reason, [hint], stats)
    cert = budget_record(mission, tracking_tolerance)
    try:
        target = budgeted(mission, cert.tracking_tolerance)
    except MissionError as exc:
        hint = "enlarge the geofence or lower limits.tracking_tolerance"
        return PlanResult(None, None, False, "; ".join(exc.problems), [hint], stats)
    pre = _precheck(target, cert)
    if pre:
        return PlanResult(None, None, False, pre[0], pre[1], stats)
    problem = build_problem(target, constraints, 0.0)
    return Setup(mission, problem, float(cfg.duration), cert, cfg.method, strategy)


# --------------------------------------------------------------------------------------------
# Rows
# --------------------------------------------------------------------------------------------


@dataclass
class Pairs:
    """Who must keep apart: every drone pair, then every drone and obstacle."""

    a: np.ndarray  # (G,) drone
    b: np.ndarray  # (G,) body: a drone, or N + obstacle index
    pair: np.ndarray  # (G,) bool: b is a drone
    mask: np.ndarray  # (G, d) 1 on the axes that count (a cylinder ignores the vertical)
    required: np.ndarray  # (G,) R or the obstacle radius, plus the QP's margin

    @classmethod
    def of(cls, problem: FleetProblem) -> Pairs:
        p = problem
        n, n_o = p.n_drones, len(p.obstacle_ids)
        ia, ib = np.triu_indices(n, 1)
        da, ob = (g.ravel() for g in np.meshgrid(np.arange(n), np.arange(n_o), indexing="ij"))
        mask = np.concatenate([np.ones((len(ia), p.dims)), p.obstacle_mask[ob]])
        required = (
            np.concatenate([np.full(len(ia), p.safety_distance), p.obstacle_radius[ob]]) + p.margin
        )
        return cls(
            np.concatenate([ia, da]),
            np.concatenate([ib, n + ob]),
            np.arange(len(ia) + len(da)) < len(ia),
            mask,
            required,
        )


@dataclass
class QuadraticRows:
    """``sum_axes r^T C_q r >= required^2`` for every pair and form ``q`` on segment
    ``seg[q]``, scaled as ``(r^T C_q r - required^2) / required^2 >= 0``."""

    seg: np.ndarray  # (Q,)
    forms: np.ndarray  # (Q, n + 1, n + 1) symmetric
    forms_s: np.ndarray  # (Q, n + 1, nz): C_q S[seg_q], the chain rule to z

    @classmethod
    def of(cls, setup: Setup, seg: np.ndarray, forms: np.ndarray) -> QuadraticRows:
        """Keep the forms that depend on ``z`` (``C_q S`` not zero)."""
        cs = np.einsum("qij,qif->qjf", forms, setup.problem.basis.S[seg])
        keep = np.abs(cs).max(axis=(1, 2)) > EPS * np.abs(forms).max(axis=(1, 2))
        return cls(seg[keep], forms[keep], cs[keep])

    def size(self, pairs: Pairs) -> int:
        return len(pairs.a) * len(self.seg)

    def relative(self, setup: Setup, pairs: Pairs, z: np.ndarray) -> np.ndarray:
        """Relative control points ``(G, Q, n + 1, d)`` of every pair on every form's
        segment (cylinders: the vertical axis zeroed)."""
        bodies = np.concatenate([setup.control_points(z), setup.obstacle_points])
        rel = bodies[pairs.a] - bodies[pairs.b]  # (G, M, n + 1, d)
        return rel[:, self.seg] * pairs.mask[:, None, None, :]

    def values(self, setup: Setup, pairs: Pairs, z: np.ndarray) -> np.ndarray:
        """Scaled row values ``(G Q,)``; >= 0 is feasible."""
        rel = self.relative(setup, pairs, z)
        val = np.einsum("gqid,qij,gqjd->gq", rel, self.forms, rel, optimize=True)
        req2 = pairs.required[:, None] ** 2
        return ((val - req2) / req2).ravel()

    def jacobian(self, setup: Setup, pairs: Pairs, z: np.ndarray) -> np.ndarray:
        """Exact Jacobian ``(G Q, N d nz)`` of :meth:`values`: ``d(r^T C r)/dr = 2 C r``,
        through ``r = S (z_a - z_b) + const`` (``-`` only for a drone pair)."""
        rel = self.relative(setup, pairs, z)
        grad = 2.0 * np.einsum("gqjd,qjf->gqdf", rel, self.forms_s)
        grad *= (pairs.mask / pairs.required[:, None] ** 2)[:, None, :, None]
        n_g, n_q = grad.shape[:2]
        n, d, nz = setup.shape
        jac = np.zeros((n_g, n_q, n, d, nz))
        g = np.arange(n_g)
        jac[g, :, pairs.a] += grad
        jac[g[pairs.pair], :, pairs.b[pairs.pair]] -= grad[pairs.pair]
        return jac.reshape(n_g * n_q, -1)


@dataclass
class LinearRows:
    """``lower <= L_q y_seg <= upper`` on one order's values for every drone axis:
    ``m = 1, 2`` against ``lim h^m`` (the derivative in the segment parameter, eq. 21-22),
    ``m = 0`` the position inside the geofence."""

    order: int
    seg: np.ndarray  # (Q,)
    mats: np.ndarray  # (Q, n + 1)

    def maps(self, setup: Setup) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(LS (Q, nz), const (N, d, Q), keep (Q,))``: the values are ``LS z_ia + const_ia``
        for drone ``i`` and axis ``a``; ``keep`` marks the rows that depend on ``z``."""
        p = setup.problem
        ls = np.einsum("qj,qjf->qf", self.mats, p.basis.S[self.seg])
        lf = np.einsum("qj,qjk->qk", self.mats, p.basis.F[self.seg])
        keep = np.linalg.norm(ls, axis=1) > EPS * max(np.abs(self.mats).max(), 1.0)
        return ls, np.einsum("qk,iak->iaq", lf, setup.b_h), keep

    def system(self, setup: Setup) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(A, lower, upper)`` over flat ``z``, rows ``(drone, axis, q)``; constant rows
        left out; each row scaled to unit length (a margin in control-point space)."""
        n, d, nz = setup.shape
        ls, const, keep = self.maps(setup)
        ls, const = ls[keep], const[:, :, keep]
        norm = np.linalg.norm(ls, axis=1)
        lo, up = self._box(setup)  # (N, d) each
        a_mat = np.zeros((n, d, len(ls), n, d, nz))
        i, a = np.meshgrid(np.arange(n), np.arange(d), indexing="ij")
        a_mat[i, a, :, i, a] = ls / norm[:, None]
        lower = (lo[:, :, None] - const) / norm
        upper = (up[:, :, None] - const) / norm
        return a_mat.reshape(-1, n * d * nz), lower.ravel(), upper.ravel()

    def _box(self, setup: Setup) -> tuple[np.ndarray, np.ndarray]:
        p = setup.problem
        n = p.n_drones
        if self.order == 0:
            # the walls moved in by the QP's margin, never past a drone's fixed points
            assert p.fence_min is not None and p.fence_max is not None  # order 0: a geofence
            cps0 = setup.fixed_points
            fixed = np.concatenate([cps0[:, 0, :3], cps0[:, -1, -3:]], axis=1)  # (N, 6, d)
            lo = np.minimum(p.fence_min + p.fence_margin, fixed.min(axis=1) - 1e-9)
            up = np.maximum(p.fence_max - p.fence_margin, fixed.max(axis=1) + 1e-9)
            return lo, up
        lim = (p.v_max if self.order == 1 else p.a_max) * setup.h**self.order
        lim = np.broadcast_to(lim * (1 - p.bound_margin), (n, p.dims))
        return -lim, lim


def stack_linear(setup: Setup, rows: list[LinearRows]) -> tuple[np.ndarray, np.ndarray, int]:
    """All linear rows as ``G z >= g`` (two-sided rows split in two), and how many rows
    there were before the split."""
    parts = [r.system(setup) for r in rows]
    a_mat = np.concatenate([q[0] for q in parts] or [np.zeros((0, setup.n_var))])
    lower = np.concatenate([q[1] for q in parts] or [np.zeros(0)])
    upper = np.concatenate([q[2] for q in parts] or [np.zeros(0)])
    lo, up = np.isfinite(lower), np.isfinite(upper)
    g_mat = np.concatenate([a_mat[lo], -a_mat[up]])
    return g_mat, np.concatenate([lower[lo], -upper[up]]), len(lower)


def bound_orders(problem: FleetProblem) -> tuple[int, ...]:
    """The bounded orders: the geofence (0) when there is one, velocity (1), acceleration (2)."""
    return (0, 1, 2) if problem.has_fence else (1, 2)


# --------------------------------------------------------------------------------------------
# SLSQP and the result
# --------------------------------------------------------------------------------------------


def solve_slsqp(
    setup: Setup,
    quad: QuadraticRows,
    linear: list[LinearRows],
    max_iterations: int,
    start_share: float = START_SHARE,
) -> tuple[np.ndarray, dict[str, Any]]:
    """Minimise eq. (26) under the rows with SciPy's SLSQP, exact gradients, from the
    straight lines. Returns ``z`` and solver facts."""
    from scipy.optimize import minimize

    pairs = Pairs.of(setup.problem)
    g_mat, g_rhs, n_linear = stack_linear(setup, linear)
    cache: dict[str, Any] = {}

    def sep(z: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        if cache.get("z") is None or not np.array_equal(cache["z"], z):
            cache["z"] = z.copy()
            cache["val"] = quad.values(setup, pairs, z)
            cache["jac"] = quad.jacobian(setup, pairs, z)
        return cache["val"], cache["jac"]

    cons = [
        {"type": "ineq", "fun": lambda z: sep(z)[0], "jac": lambda z: sep(z)[1]},
        {"type": "ineq", "fun": lambda z: g_mat @ z - g_rhs, "jac": lambda z: g_mat},
    ]
    z0 = setup.roundabout_start(start_share)
    t = time.perf_counter()
    res = minimize(
        setup.scaled_cost,
        z0,
        jac=True,
        method="SLSQP",
        constraints=cons,
        options={"maxiter": max_iterations, "ftol": 1e-10},
    )
    z = np.asarray(res.x, dtype=float)
    viol = min(float(np.min(sep(z)[0], initial=0.0)), float(np.min(g_mat @ z - g_rhs, initial=0)))
    return z, {
        "solver_time_s": time.perf_counter() - t,
        "iterations": int(res.nit),
        "converged": bool(res.success),
        "solver_status": str(res.message),
        "rows": quad.size(pairs) + n_linear,
        "variables": setup.n_var,
        "max_row_violation": -viol,
    }


def finish(setup: Setup, z: np.ndarray, info: dict[str, Any], t0: float) -> PlanResult:
    """The plan of ``z`` through the exact checker (against the mission with the budget e),
    as :func:`..fleet.plan_mission` does; ``t0`` is when planning began."""
    solve_time = time.perf_counter() - t0
    stats: dict[str, Any] = {
        "method": setup.method,
        "constraints": setup.constraints,
        "solve_time_s": round(solve_time, 6),
    }
    if not np.all(np.isfinite(z)):
        stats.update(info)
        reason = f"{setup.method}: the solver returned no finite point ({info['solver_status']})"
        return PlanResult(None, None, False, reason, [], stats)
    cps = setup.control_points(z)
    cost = setup.cost(z)
    it = Iterate(
        setup.duration, cps, cost, 0.0, info["iterations"], info["converged"],
        info["solver_status"], info["solver_time_s"], info["rows"],
    )  # fmt: skip
    plan = _to_plan(setup.mission, it)
    plan.certified = setup.cert
    report = check_plan(plan, setup.mission, tracking_tolerance=setup.e)
    required = setup.problem.safety_distance
    stats.update(
        {k: (round(v, 9) if isinstance(v, float) else v) for k, v in info.items()}
        | {
            "duration": round(setup.duration, 6),
            "cost": round(cost, 6),
            "min_separation": stat(report.min_separation),
            "min_obstacle_clearance": stat(report.min_obstacle_clearance),
            # how far the plan goes inside R (0 when it keeps R), by the exact checker
            "separation_violation": round(max(0.0, required - report.min_separation), 9),
            "certified": bool(report.ok),
        }
    )
    plan.stats = stats
    reason = ""
    if not report.ok:
        reason = f"the exact checker rejected the {setup.method} plan: " + report.verdict()
    elif not info["converged"]:
        stats["note"] = f"the solver did not converge ({info['solver_status']})"
    return PlanResult(plan, report, bool(report.ok), reason, [], stats)
