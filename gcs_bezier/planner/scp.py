"""Sequential convex programming on QPs for a fleet of piecewise Bézier trajectories.

Every iterate solves one QP in the free control points ``z`` of all drones (``basis.py``):

- cost: eq. (26), a fixed block-diagonal quadratic;
- speed and acceleration bounds (eq. 22): linear in the derivative control points (eq. 21) of each
  constraint piece (``pieces.py``), ``|d^m y / dsigma^m| <= lim h^m`` in the segment parameter;
- the geofence, when the mission has one: the same rows with ``m = 0`` and asymmetric bounds,
  ``min <= y_k <= max`` on the position control points of each piece, which keeps the whole
  curve in the box (convex hull property, eq. 25; subdivided pieces, eq. 12);
- separation (eq. 23) between drones and from obstacles: for each piece of each relative curve a
  fixed unit direction ``n`` from the previous iterate and ``n . r_k + slack >= R`` for every
  control point ``r_k`` of the piece, which by the convex hull property keeps the distance at
  least ``R`` for all t in the piece once the slack is zero.

Drone pairs are screened first by the boxes of their control polygons per segment
(``screening.py``): only the pairs whose boxes come within reach of each other get pieces at
all. Only the candidate rows near the iterate are written out and handed to the QP solver
(``rows.py``); rows the solution violates are added and the QP solved again. Small fleets use a
dense dual active-set solver (DAQP), large ones a sparse interior-point solver (PIQP), which is
given sparse matrices built as such; OSQP is selectable for comparison (see docs/planner.md for
the measurements behind this choice).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from functools import lru_cache
from typing import Any

import daqp
import numpy as np

from .. import bezier
from ..boxes import pair_indices, point_boxes
from ..limits import DENSE_COLUMNS
from .basis import Basis, cost_matrices, cost_value, fit_free_points
from .directions import (
    around_nearest,
    best_directions,
    initial_directions,
    min_norm_directions,
    nearest_points,
    support,
)
from .pieces import PieceLibrary
from .rows import BoundBlock, BoundRows, RowSet, SeparationRows
from .screening import close_segment_pairs, pair_index, segment_boxes

INF = np.inf
REFINE_GAP = 0.02  # refine a piece when its hull is this much (of R) below the curve
BOUND_REFINE = 0.9  # refine bound pieces whose interior control points pass this share of the limit
SELECTION_RADIUS = 1.0  # rows nearer than this many R (control-point space) go to the QP
DENSE_LIMIT = DENSE_COLUMNS  # QP columns up to which the dense active-set solver is used
SCREEN_FROM = 4096  # base items from which drone pairs are screened (fewer: all go to _near)


@dataclass
class FleetProblem:
    """Everything the QP needs, in arrays; built from a mission by ``planner.problem``."""

    ids: list[str]
    basis: Basis
    cost_derivative: int
    start: np.ndarray  # (N, 3, d) position, velocity, acceleration
    goal: np.ndarray  # (N, 3, d)
    v_max: np.ndarray  # (d,)
    a_max: np.ndarray  # (d,)
    safety_distance: float
    obstacle_ids: list[str]
    obstacle_center: np.ndarray  # (O, d) at t = 0 (cylinders: vertical component 0)
    obstacle_velocity: np.ndarray  # (O, d)
    obstacle_mask: np.ndarray  # (O, d) 1 for the axes that count (cylinders ignore vertical)
    obstacle_radius: np.ndarray  # (O,)
    position_lib: PieceLibrary
    velocity_lib: PieceLibrary
    acceleration_lib: PieceLibrary
    margin: float = 1e-3  # planned clearance above R, so solver tolerances never eat into R
    bound_margin: float = 1e-4  # relative margin below v_max and a_max
    prune_margin: float = 1.0  # pieces farther than R + this (by bounding box) carry no rows
    fence_min: np.ndarray | None = None  # (d,) geofence box (fleet frame); None: no geofence
    fence_max: np.ndarray | None = None  # (d,)
    fence_lib: PieceLibrary | None = None  # pieces of the geofence rows (order 0, degree n)
    fence_margin: float = 1e-3  # planned clearance inside the geofence walls (m)

    @property
    def n_drones(self) -> int:
        return self.start.shape[0]

    @property
    def dims(self) -> int:
        return self.start.shape[2]

    @property
    def has_fence(self) -> bool:
        return self.fence_min is not None

    def bound_libraries(self) -> dict[int, PieceLibrary]:
        """Piece library of each bounded order: 0 position (the geofence, when there is one),
        1 velocity, 2 acceleration."""
        libs = {1: self.velocity_lib, 2: self.acceleration_lib}
        if self.has_fence:
            assert self.fence_lib is not None  # set with the geofence
            libs = {0: self.fence_lib, **libs}
        return libs


@dataclass
class Iterate:
    """Result of an SCP run at one duration."""

    duration: float
    control_points: np.ndarray  # (N, M, n + 1, d)
    cost: float
    max_slack: float
    iterations: int
    converged: bool
    status: str
    solver_time: float
    qp_rows: int

    @property
    def feasible(self) -> bool:
        return self.status == "solved" and self.max_slack <= 1e-6


class _Items:
    """Separation constraint items: (body a, body b or obstacle, segment, piece) + direction.

    A *base item* is a group (drone pair, then drone and obstacle) x segment x initial piece,
    numbered ``(group * M + segment) * P + k`` for the ``k``-th of the ``P`` initial pieces.
    They are never all written out: pair screening (``FleetQP._candidates``) names the ones that
    can be near an iterate, and the near ones among those become active items (rows)."""

    def __init__(self, problem: FleetProblem):
        p = problem
        n_d, n_o = p.n_drones, len(p.obstacle_ids)
        ia, ib = pair_indices(n_d)
        self.n_pairs = len(ia)
        self.segments = p.basis.segments
        self.pieces = p.position_lib.initial
        pair_a, pair_b, kind = [ia], [ib], [np.zeros(len(ia), dtype=int)]
        if n_o:
            da, ob = np.divmod(np.arange(n_d * n_o), n_o)  # every (drone, obstacle), drone-major
            pair_a.append(da)
            pair_b.append(ob)
            kind.append(np.ones(da.size, dtype=int))
        ga, gb, gk = (np.concatenate(v) for v in (pair_a, pair_b, kind))
        self.group_a, self.group_b, self.group_kind = ga, gb, gk
        self.group_body = np.where(gk == 1, n_d + gb, gb)  # obstacles come after the drones
        self.group_mask = np.ones((len(ga), p.dims))
        self.required = np.full(len(ga), p.safety_distance)  # see FleetQP._required
        self.required[gk == 1] = p.obstacle_radius[gb[gk == 1]]
        self.required += p.margin
        if n_o:
            self.group_mask[gk == 1] = p.obstacle_mask[gb[gk == 1]]
        self.masked = not self.group_mask.all()  # a cylinder: some axis left out
        self.size = len(ga) * self.segments * len(self.pieces)  # base items in all
        # the drone-obstacle base items (after every pair's): never screened
        self.obstacle_items_from = self.n_pairs * self.segments * len(self.pieces)
        self.obstacle_items = np.arange(self.obstacle_items_from, self.size)
        self.active = np.zeros(0, dtype=int)  # base items activated so far (sorted)
        # active items (rows of the QP)
        self.item_base = np.zeros(0, dtype=int)
        self.item_piece = np.zeros(0, dtype=int)
        self.direction = np.zeros((0, p.dims))

    def base_items(self, group: np.ndarray, seg: np.ndarray) -> np.ndarray:
        """Base items of every initial piece of each (group, segment), in that order."""
        n_p = len(self.pieces)
        return (((group * self.segments + seg) * n_p)[:, None] + np.arange(n_p)).ravel()

    def base_group(self, base: np.ndarray) -> np.ndarray:
        return base // (self.segments * len(self.pieces))

    def base_seg(self, base: np.ndarray) -> np.ndarray:
        return (base // len(self.pieces)) % self.segments

    def base_piece(self, base: np.ndarray) -> np.ndarray:
        return self.pieces[base % len(self.pieces)]


def _obstacle_points(
    p: FleetProblem, ob: np.ndarray, seg: np.ndarray, duration: float
) -> np.ndarray:
    """Obstacle centre on a segment as a degree-n Bézier: the degree-1 curve c(t0), c(t1),
    elevated (eq. 14) to the drones' degree."""
    n, m = p.basis.degree, p.basis.segments
    h = duration / m
    t0 = seg * h
    c0 = p.obstacle_center[ob] + p.obstacle_velocity[ob] * t0[:, None]
    c1 = c0 + p.obstacle_velocity[ob] * h
    e = bezier.elevation_matrix(1, n - 1)  # (n+1, 2)
    return e[None, :, 0, None] * c0[:, None, :] + e[None, :, 1, None] * c1[:, None, :]


@dataclass(frozen=True)
class _ItemRows:
    """Of the separation rows of one set of items (``FleetQP._item_rows``): the items they were
    made for, and per item the drones, ``coef`` (piece matrix @ S), the squared row norms per
    unit direction, the relative control points of the fixed part and the required clearance."""

    base: np.ndarray
    piece: np.ndarray
    duration: float
    a: np.ndarray  # (G,)
    b: np.ndarray  # (G,) -1 for an obstacle
    coef: np.ndarray  # (G, K, nz)
    coef_sq: np.ndarray  # (G, K): |coef_k|^2, twice for a pair (both drone blocks)
    rel0: np.ndarray  # (G, K, d)
    required: np.ndarray  # (G,)


class FleetQP:
    """The SCP solver state for one fleet problem: items, directions and the current iterate."""

    def __init__(self, problem: FleetProblem, solver: str = "auto"):
        self.p = problem
        p = problem
        self.items = _Items(p)
        self.n_z = p.basis.nz
        self.n_cols = p.n_drones * p.dims * self.n_z
        p_blk, self.q_blk = cost_matrices(p.basis, p.cost_derivative)
        self.p_blk = p_blk
        self.solver_name = solver
        self.penalty = 1e3
        self.z: np.ndarray | None = None
        self._cache_duration: float | None = None
        self._obstacle_duration: float | None = None
        self.solver_time = 0.0
        self.qp_solves = 0
        self.iterations = 0  # SCP iterations over every solve() of this instance
        # bound items: per drone, axis, segment, piece (refinable) for each bounded order:
        # 0 (position in the geofence, if any), 1 (velocity) and 2 (acceleration)
        self.bound_libs = p.bound_libraries()
        self.bound_items = {}
        for order, lib in self.bound_libs.items():
            shape = (p.n_drones, p.dims, p.basis.segments, len(lib.initial))
            d_i, d_a, d_s, k = np.unravel_index(np.arange(math.prod(shape)), shape)
            self.bound_items[order] = [d_i, d_a, d_s, lib.initial[k]]
        products = {o: _bound_products(p.basis, lib, o) for o, lib in self.bound_libs.items()}
        self.bound_pd = {o: v[0] for o, v in products.items()}  # (P, K, n + 1)
        self.bound_ps = {o: v[1] for o, v in products.items()}  # (P, M, K, nz)
        self.bound_pf = {o: v[2] for o, v in products.items()}  # (P, M, K, 6)
        self._mid_weights = bezier.bernstein(p.position_lib.rows - 1, 0.5)
        self._bound_version = 0  # counts changes of bound_items (the bound block's key)
        self._bound_key: tuple | None = None
        self._bound_cache: BoundBlock
        self._bound_rows_kept: tuple[int, list] = (-1, [])  # (_bound_version, _bound_rows())
        self.sep_ps = _separation_products(p.basis, p.position_lib)  # (P, M, K, nz)
        self._item_rows_kept: _ItemRows | None = None

    # ----------------------------------------------------------------- geometry of an iterate
    def boundary(self, duration: float) -> np.ndarray:
        """``b_h`` of every drone and axis at this duration, ``(N, d, 6)`` (cached)."""
        if self._cache_duration != duration:
            h = duration / self.p.basis.segments
            self._b_h = self.p.basis.boundary_terms(self.p.start, self.p.goal, h)
            self._cps0 = self.p.basis.constant_points(self._b_h)
            self._cache_duration = duration
        return self._b_h

    def control_points(self, z: np.ndarray, duration: float) -> np.ndarray:
        """Control points ``(N, M, n + 1, d)`` of iterate ``z``."""
        self.boundary(duration)
        p = self.p
        zz = z[: self.n_cols].reshape(p.n_drones, p.dims, self.n_z)
        return self._cps0 + p.basis.free_points(zz)

    def relative_points(
        self,
        cps: np.ndarray,
        duration: float,
        group: np.ndarray,
        seg: np.ndarray,
        piece: np.ndarray,
    ) -> np.ndarray:
        """Control points ``(G, K, d)`` of relative curves (drone minus drone, or drone minus
        obstacle centre) on the given pieces; cylinders ignore the vertical axis."""
        it = self.items
        if len(self.p.obstacle_ids):
            if self._obstacle_duration != duration:
                m = self.p.basis.segments
                ob, sg = np.divmod(np.arange(len(self.p.obstacle_ids) * m), m)
                self._obstacle_cps = _obstacle_points(self.p, ob, sg, duration).reshape(
                    len(self.p.obstacle_ids), m, -1, self.p.dims
                )
                self._obstacle_duration = duration
            cps = np.concatenate([cps, self._obstacle_cps])
        rel = cps[it.group_a[group], seg] - cps[it.group_body[group], seg]
        out = np.matmul(self.p.position_lib.matrices[piece], rel)
        if it.masked:
            out *= it.group_mask[group][:, None]
        return out

    def _constant_points(self, duration: float) -> np.ndarray:
        self.boundary(duration)
        return self._cps0

    def objective(self, cps: np.ndarray) -> float:
        """Cost (eq. 26) of control points ``(N, M, n + 1, d)``."""
        return cost_value(self.p.basis, self.p.cost_derivative, cps)

    def unconstrained(self, duration: float) -> np.ndarray:
        """The cost minimizer without inequality constraints: the straight-line guess."""
        b = self.boundary(duration)
        z = -np.linalg.solve(
            self.p_blk, np.einsum("fg,iag->fia", self.q_blk, b).reshape(self.n_z, -1)
        )
        return z.reshape(self.n_z, self.p.n_drones, self.p.dims).transpose(1, 2, 0).ravel()

    def warm_start(self, tau: np.ndarray, points: np.ndarray, duration: float) -> None:
        """Start the next :meth:`solve` from the trajectories closest to ``points (N, K, d)``
        at normalised times ``tau (K,)`` (:func:`~.basis.fit_free_points`), not from the
        straight lines: a replan starts from the plan the drones fly, so its first directions
        come from where they are headed (a straight line from a drone at speed may lead to
        the wrong side of an obstacle its momentum cannot turn away from). Each piece of a
        drone pair keeps the better of its first direction and the one that separates the
        fitted curves themselves (:func:`~.directions.best_directions`): the plan flown keeps
        the pairs apart. A drone-obstacle piece keeps its first one: a new obstacle may lie
        across the plan flown, where the fitted curve has no separating direction worth the
        name (taken for every piece, 6 of 24 replans with an obstacle that appears, examples
        1, 2 and swap16 at three instants each, found no certified plan warm, against 2 of 24
        cold, and took 176 SCP iterations against 153)."""
        z = fit_free_points(self.p.basis, tau, points, self.boundary(duration))
        self.z = z.ravel()
        cps = self.control_points(self.z, duration)
        self._start_items(cps, duration)
        it = self.items
        pair = it.item_base < it.obstacle_items_from
        if pair.any():
            base = it.item_base[pair]
            grp, seg = it.base_group(base), it.base_seg(base)
            rel = self.relative_points(cps, duration, grp, seg, it.item_piece[pair])
            it.direction[pair] = best_directions(rel, it.direction[pair])

    # ----------------------------------------------------------------- items and directions
    def _candidates(self, cps: np.ndarray) -> np.ndarray:
        """Base items (sorted) that can be near the iterate ``cps``: every piece of the drone
        pairs whose segment boxes (``screening.close_segment_pairs``) are within the pruning
        reach, and every drone-obstacle item; ``_near`` is false on all the others. A small
        fleet (fewer than ``SCREEN_FROM`` base items) has all of them tested by ``_near``."""
        p, it = self.p, self.items
        if it.size < SCREEN_FROM:
            return np.arange(it.size)
        lo, hi = segment_boxes(cps)
        reach = p.safety_distance + p.margin + p.prune_margin  # _required + prune_margin
        a, b, seg = close_segment_pairs(lo, hi, reach)
        group = pair_index(a, b, p.n_drones)
        order = np.lexsort((seg, group))
        return np.concatenate([it.base_items(group[order], seg[order]), it.obstacle_items])

    def _start_items(self, cps: np.ndarray, duration: float) -> None:
        """Activate the base items that the current iterate brings near, with first directions
        from the relative straight lines (``directions.initial_directions``)."""
        it = self.items
        cand = self._candidates(cps)
        rel = self.relative_points(
            cps, duration, it.base_group(cand), it.base_seg(cand), it.base_piece(cand)
        )
        near = self._near(rel, it.base_group(cand))
        idx = cand[near]
        it.active = idx
        it.item_base = idx
        it.item_piece = it.base_piece(idx)
        it.direction = self._first_directions(idx, it.item_piece, duration)
        grp = it.base_group(idx)
        obst = np.flatnonzero(it.group_kind[grp] == 1)
        if len(obst):
            # an obstacle's relative curve: its own nearest point, from points on the curve
            # (each piece's end control points and middle)
            r = rel[near][obst]
            mid = np.einsum("gkd,k->gd", r, self._mid_weights)
            samples = np.concatenate([r[:, 0], mid, r[:, -1]])
            nearest = nearest_points(samples, np.tile(grp[obst], 3))[grp[obst]]
            # a straight line through an obstacle's centre: the line model's side instead
            through = np.linalg.norm(nearest, axis=1) < 1e-6
            dirs = around_nearest(mid, nearest, self._required(grp[obst]))
            it.direction[obst[~through]] = dirs[~through]

    def _required(self, group: np.ndarray) -> np.ndarray:
        """The planned clearance of each group: R between drones, the radius for an obstacle,
        plus the margin."""
        return self.items.required[group]

    def _near(self, rel: np.ndarray, group: np.ndarray) -> np.ndarray:
        lo, hi = point_boxes(rel)
        out = np.maximum(lo, 0) + np.maximum(-hi, 0)
        gap = np.sqrt(np.add.reduce(out * out, axis=1))  # np.linalg.norm's own arithmetic
        return gap <= self._required(group) + self.p.prune_margin

    def _first_directions(self, base: np.ndarray, piece: np.ndarray, duration: float) -> np.ndarray:
        it, p = self.items, self.p
        grp, seg = it.base_group(base), it.base_seg(base)
        a, b = it.group_a[grp], it.group_b[grp]
        obst = it.group_kind[grp] == 1
        rs = p.start[a, 0].copy()
        rg = p.goal[a, 0].copy()
        pair = ~obst
        rs[pair] -= p.start[b[pair], 0]
        rg[pair] -= p.goal[b[pair], 0]
        mask = np.ones_like(rs)
        if obst.any():
            ob = b[obst]
            rs[obst] -= p.obstacle_center[ob]
            rg[obst] -= p.obstacle_center[ob] + p.obstacle_velocity[ob] * duration
            mask[obst] = p.obstacle_mask[ob]
        ival = p.position_lib.intervals[piece]
        tau = (seg + ival.mean(axis=1)) / p.basis.segments
        return initial_directions(rs * mask, rg * mask, tau, self._required(grp))

    def _update_items(self, cps: np.ndarray, duration: float) -> bool:
        """New directions from the iterate; activate newly near pieces; refine adaptive pieces
        whose bound is near active. Returns True when the QP pattern changed."""
        it, p = self.items, self.p
        changed = False
        grp = it.base_group(it.item_base)
        seg = it.base_seg(it.item_base)
        if len(it.item_base):
            rel = self.relative_points(cps, duration, grp, seg, it.item_piece)
            it.direction = best_directions(rel, it.direction)
            # adaptive: an interior control point near its bound means the hull, not the
            # curve, is what binds there; give that piece finer control points (eq. 12)
            lib = p.position_lib
            if lib.leaves:
                req = self._required(grp)
                proj = np.matmul(rel, it.direction[:, :, None])[:, :, 0]
                low = proj.min(axis=1)
                # points on the curve: the ends and the middle (Bernstein weights at 1/2)
                on_curve = np.minimum(np.minimum(proj[:, 0], proj[:, -1]), proj @ self._mid_weights)
                refine = (low - req < 0.05 * req + 1e-3) & (on_curve - low > REFINE_GAP * req)
                n_before = len(it.item_piece)
                it.item_piece, it.item_base, it.direction = lib.split(
                    it.item_piece, refine, it.item_base, it.direction
                )
                changed |= len(it.item_piece) != n_before
        # pruned pieces that came near (only those the pair screen leaves can be)
        idle = _sorted_difference(self._candidates(cps), it.active)
        if len(idle):
            rel = self.relative_points(
                cps, duration, it.base_group(idle), it.base_seg(idle), it.base_piece(idle)
            )
            near = self._near(rel, it.base_group(idle))
            wake = idle[near]
            if len(wake):
                changed = True
                it.active = np.sort(np.concatenate([it.active, wake]))  # disjoint
                rel_w = rel[near]
                dirs = min_norm_directions(rel_w)
                # a piece whose hull holds the origin (the iterate jumped through the other
                # body, e.g. pushed by the hard geofence rows) has no separating direction:
                # start it from the roundabout direction instead of a zero (unusable) row
                flat = np.linalg.norm(dirs, axis=1) < 0.5
                if flat.any():
                    dirs[flat] = self._first_directions(
                        wake[flat], it.base_piece(wake[flat]), duration
                    )
                it.item_base = np.concatenate([it.item_base, wake])
                it.item_piece = np.concatenate([it.item_piece, it.base_piece(wake)])
                it.direction = np.concatenate([it.direction, dirs])
        return changed

    def bound_orders(self, with_bounds: bool = True) -> list[int]:
        """The bounded orders that carry rows: the geofence (order 0) always, when there is
        one; velocity and acceleration only ``with_bounds``."""
        return [o for o in self.bound_libs if with_bounds or o == 0]

    def bound_box(
        self, order: int, duration: float, drone: np.ndarray, axis: np.ndarray, planned: bool
    ) -> tuple[np.ndarray, np.ndarray]:
        """``(lower, upper)`` per bound item on its order-``m`` control points in the segment
        parameter: ``-/+ lim h^m`` for velocity and acceleration, the geofence walls for the
        position (``m = 0``, asymmetric). ``planned``: with the planner's margins."""
        p = self.p
        if order == 0:
            assert p.fence_min is not None and p.fence_max is not None  # order 0: a geofence
            lo, up = self._fence_box(duration) if planned else (p.fence_min, p.fence_max)
            return (lo[drone, axis], up[drone, axis]) if planned else (lo[axis], up[axis])
        h = duration / p.basis.segments
        lim = (p.v_max if order == 1 else p.a_max)[axis] * h**order
        if planned:
            lim = lim * (1 - p.bound_margin)
        return -lim, lim

    def _fence_box(self, duration: float) -> tuple[np.ndarray, np.ndarray]:
        """Planned geofence ``(N, d)`` per drone: the walls moved in by ``fence_margin``, but
        never past the drone's fixed control points (start and goal, and the two each next to
        them, set by the velocity and acceleration), so that a start on a wall stays feasible;
        those may touch a wall (a fixed point outside the box leaves no plan)."""
        p = self.p
        assert p.fence_min is not None and p.fence_max is not None  # only with a geofence
        cps0 = self._constant_points(duration)  # fixed points: F b_h only
        fixed = np.concatenate([cps0[:, 0, :3], cps0[:, -1, -3:]], axis=1)  # (N, 6, d)
        # eps: room for rounding on rows that are constant (pieces made of fixed points only)
        eps = 1e-9
        lo = np.minimum(
            p.fence_min + p.fence_margin, np.maximum(fixed.min(axis=1), p.fence_min) - eps
        )
        up = np.maximum(
            p.fence_max - p.fence_margin, np.minimum(fixed.max(axis=1), p.fence_max) + eps
        )
        return lo, up

    def _refine_bounds(self, cps: np.ndarray, duration: float, with_bounds: bool = True) -> bool:
        """Adaptive: bound pieces whose interior control points come within 10% (of the box's
        half width) of a bound (at this duration) are replaced by their finest descendants."""
        changed = False
        for order in self.bound_orders(with_bounds):
            lib = self.bound_libs[order]
            if not lib.leaves:
                continue
            di, da, ds, dp = self.bound_items[order]
            refinable = lib.refinable(dp)
            if not refinable.any():
                continue
            lo, up = self.bound_box(order, duration, di, da, planned=False)
            mid, half = 0.5 * (lo + up), 0.5 * (up - lo)  # 0 and lim for symmetric bounds
            pts = np.matmul(self.bound_pd[order][dp], cps[di, ds, :, da][:, :, None])[:, :, 0]
            off = np.abs(pts[:, 1:-1] - mid[:, None]).max(axis=1)
            refine = refinable & (off > BOUND_REFINE * half)
            if refine.any():
                changed = True
                dp, di, da, ds = lib.split(dp, refine, di, da, ds)
                self.bound_items[order] = [di, da, ds, dp]
                self._bound_version += 1
        return changed

    def _refine_all(self) -> bool:
        """Replace every coarse adaptive piece (separation and bounds) by its finest
        descendants; False when there is nothing left to refine."""
        p, it = self.p, self.items
        n_before = len(it.item_piece)
        it.item_piece, it.item_base, it.direction = p.position_lib.split(
            it.item_piece, np.ones(n_before, dtype=bool), it.item_base, it.direction
        )
        changed = len(it.item_piece) != n_before
        for order, lib in self.bound_libs.items():
            di, da, ds, dp = self.bound_items[order]
            dp2, di, da, ds = lib.split(dp, np.ones(len(dp), dtype=bool), di, da, ds)
            changed |= len(dp2) != len(dp)
            self.bound_items[order] = [di, da, ds, dp2]
            self._bound_version += 1
        return changed

    # ----------------------------------------------------------------- QP assembly
    def _rows(self, duration: float, with_bounds: bool) -> RowSet:
        """All candidate rows for the current items, directions and duration."""
        it = self.items
        g = self._item_rows(duration)
        # |row|^2 = sum_d n_d^2 |coef_k|^2 per drone block, twice for a pair
        n_sq = np.einsum("gd,gd->g", it.direction, it.direction)
        norm = np.maximum(np.sqrt(g.coef_sq * n_sq[:, None]), 1e-12)
        const = np.einsum("gkd,gd->gk", g.rel0, it.direction)
        sep = SeparationRows(
            g.a, g.b, it.direction, g.coef, norm, (g.required[:, None] - const) / norm
        )
        return RowSet(sep, self._bound_block(duration, with_bounds))

    def _item_rows(self, duration: float) -> _ItemRows:
        """What the separation rows of the current items take from the items alone, not from
        their directions: kept until the items (pieces) or the duration change, so that an SCP
        iterate that only turns the directions rebuilds nothing else."""
        it = self.items
        kept = self._item_rows_kept
        if (
            kept is not None
            and kept.base is it.item_base
            and kept.piece is it.item_piece
            and kept.duration == duration
        ):
            return kept
        grp = it.base_group(it.item_base)
        seg = it.base_seg(it.item_base)
        pair = it.group_kind[grp] == 0
        coef = self.sep_ps[it.item_piece, seg]  # (G, K, nz)
        rel0 = self.relative_points(
            self._constant_points(duration), duration, grp, seg, it.item_piece
        )
        self._item_rows_kept = _ItemRows(
            it.item_base,
            it.item_piece,
            duration,
            it.group_a[grp],
            np.where(pair, it.group_b[grp], -1),
            coef,
            np.einsum("gkf,gkf->gk", coef, coef) * np.where(pair, 2.0, 1.0)[:, None],
            rel0,
            self._required(grp),
        )
        return self._item_rows_kept

    def _bound_block(self, duration: float, with_bounds: bool) -> BoundBlock:
        """The bound rows of the current bound pieces at ``duration`` (kept until either
        changes: they do not depend on the iterate)."""
        key = (duration, with_bounds, self._bound_version)
        if self._bound_key == key:
            return self._bound_cache
        p = self.p
        bounds = []
        b_h = self.boundary(duration)
        active = self.bound_orders(with_bounds)
        same_rows = self._bound_key is not None and self._bound_key[2] == self._bound_version
        for order, (unit, bnorm, pf) in zip(self.bound_libs, self._bound_rows(), strict=True):
            di, da, _, _ = self.bound_items[order]
            if order in active:
                const = np.einsum("gkf,gf->gk", pf, b_h[di, da])
                lo_b, up_b = self.bound_box(order, duration, di, da, planned=True)
                lo, up = (lo_b[:, None] - const) / bnorm, (up_b[:, None] - const) / bnorm
            else:
                lo = np.full(bnorm.shape, -INF)
                up = np.full(bnorm.shape, INF)
            bounds.append(BoundRows(di, da, unit, lo, up, order))
        written = self._bound_cache if same_rows else None
        self._bound_key = key
        self._bound_cache = BoundBlock(bounds, p.n_drones, p.dims, self.n_z, written)
        return self._bound_cache

    def _bound_rows(self) -> list[tuple[np.ndarray, np.ndarray, np.ndarray]]:
        """Per bounded order, of its current pieces: the unit rows over their drone axis block,
        the rows' norms and their fixed part's coefficients on ``b_h`` (eq. 21 on eq. 12). They
        do not depend on the duration (only the bounds do): kept until a piece is refined."""
        if self._bound_rows_kept[0] != self._bound_version:
            rows = []
            for order in self.bound_libs:
                _, _, ds, dp = self.bound_items[order]
                mat = self.bound_ps[order][dp, ds]
                bnorm = np.maximum(np.linalg.norm(mat, axis=2), 1e-12)
                rows.append((mat / bnorm[:, :, None], bnorm, self.bound_pf[order][dp, ds]))
            self._bound_rows_kept = (self._bound_version, rows)
        return self._bound_rows_kept[1]

    def backend(self) -> str:
        """The QP solver of this fleet: ``auto`` is DAQP up to ``DENSE_LIMIT`` columns, PIQP
        above."""
        if self.solver_name != "auto":
            return self.solver_name
        return "daqp" if self.n_cols <= DENSE_LIMIT else "piqp"

    def _qp_cost(
        self, duration: float, scale: float, sparse: bool = False
    ) -> tuple[Any, np.ndarray]:
        """``(P, q)`` over ``[z, slack]``: eq. (26) scaled, plus an exact l1/linf penalty on the
        single slack shared by all separation rows. ``P`` is block diagonal, one block per drone
        axis: a dense array, or with ``sparse`` its upper triangle, what the sparse solvers take,
        as a CSC matrix (never written out densely; made once per solve, not per QP)."""
        p = self.p
        nd = p.n_drones * p.dims
        blk = 2.0 * self.p_blk / scale
        if sparse:
            import scipy.sparse as sp  # the sparse solvers of large fleets import it anyway

            upper = np.triu(blk)
            hess = _canonical_csc(
                sp.block_diag([sp.kron(sp.eye(nd), upper), [[1e-6]]], format="csc")
            )
        else:
            hess = np.zeros((self.n_cols + 1, self.n_cols + 1))
            for k in range(nd):
                sl = slice(k * self.n_z, (k + 1) * self.n_z)
                hess[sl, sl] = blk
            hess[-1, -1] = 1e-6
        b = self.boundary(duration)
        q = np.concatenate(
            [2.0 * np.einsum("fg,iag->iaf", self.q_blk, b).ravel() / scale, [self.penalty]]
        )
        return hess, q

    def _qp_solve(self, hess, q, a_mat, lower, upper, x0):
        """One QP on the selected rows. ``daqp`` (dense dual active set) is fastest on small
        fleets; ``piqp`` (sparse proximal interior point) takes over on large ones; ``osqp``
        (ADMM) is kept for comparison (it needs thousands of iterations on these QPs)."""
        name = self.backend()
        t = time.perf_counter()
        x, status = _BACKENDS[name](hess, q, a_mat, lower, upper, x0)
        if x is None and name == "daqp" and status != "primal infeasible":
            # cycling or an iteration limit on a degenerate QP: ask the interior-point solver
            x, status = _BACKENDS["piqp"](hess, q, a_mat, lower, upper, x0)
        return x, status, time.perf_counter() - t

    def solve(
        self,
        duration: float,
        *,
        with_bounds: bool = True,
        max_iterations: int = 30,
        tolerance: float = 1e-3,
        adaptive_bounds: bool = True,
        stop_when_feasible: bool = False,
    ) -> Iterate:
        """Run SCP at a fixed duration from the current state (iterate, items, directions).

        Each QP carries only the rows within ``SELECTION_RADIUS`` times R of the current iterate (in
        control-point space); rows the solution then violates are added and the QP solved again,
        so the accepted iterate satisfies every candidate row. ``with_bounds=False`` leaves out
        the speed and acceleration rows; the geofence rows are always there."""
        p = self.p
        if self.z is None:
            self.z = self.unconstrained(duration)
            self._start_items(self.control_points(self.z, duration), duration)
        cps = self.control_points(self.z, duration)
        if adaptive_bounds:
            self._refine_bounds(cps, duration, with_bounds)
        cost = self.objective(cps)
        sparse = self.backend() in SPARSE_BACKENDS
        scale = max(abs(cost), 1e-9 + float(np.trace(self.p_blk)))
        hess, q = self._qp_cost(duration, scale, sparse)
        prev_cost = INF
        status, max_slack, conv = "unsolved", INF, False
        iterations = rows_used = 0
        slack_history: list[float] = []
        radius = SELECTION_RADIUS * max(p.safety_distance, 1.0)
        for _ in range(max_iterations):
            iterations += 1
            self.iterations += 1
            rowset = self._rows(duration, with_bounds)
            x, status, rows_used = self._solve_near_rows(rowset, hess, q, sparse, radius)
            if x is None and self._refine_all():
                continue  # coarse adaptive pieces were too conservative: retry on the finest
            if x is None:
                break
            self.z = x[: self.n_cols].copy()
            max_slack = float(max(x[-1], 0.0))
            cps = self.control_points(self.z, duration)
            cost = self.objective(cps)
            changed = self._update_items(cps, duration)
            if adaptive_bounds:
                changed |= self._refine_bounds(cps, duration, with_bounds)
            small_change = abs(prev_cost - cost) <= tolerance * max(abs(cost), 1e-12)
            prev_cost = cost
            if max_slack <= 1e-6 and (stop_when_feasible or (not changed and small_change)):
                conv = not changed and small_change
                break
            slack_history.append(max_slack)
            if len(slack_history) > 5 and max_slack > 0.99 * slack_history[-6]:
                break  # the violation has stopped shrinking: no safe plan this way
        return Iterate(
            duration, cps, cost, max_slack, iterations, conv, status, self.solver_time, rows_used
        )

    def _solve_near_rows(
        self, rowset: RowSet, hess: Any, q: np.ndarray, sparse: bool, radius: float
    ) -> tuple[np.ndarray | None, str, int]:
        """One SCP iterate's QP over ``[z, slack]``: the rows within ``radius`` of the current
        iterate (the slack started where the iterate is), then also those its solution
        violates, solved again, up to eight solves. Returns the solution (None: no solution),
        the solver's status and the rows the last solve carried."""
        x_cur = np.concatenate([self.z, [0.0]])
        margins = rowset.margins(x_cur)
        n_sep = rowset.sep.size
        if n_sep and margins[:n_sep].min() < 0:
            x_cur[-1] = -margins[:n_sep].min() * rowset.sep.norm.max()
            margins = rowset.margins(x_cur)
        sel = margins < radius
        sel[-1] = True
        x, status = None, "unsolved"
        for _ in range(8):
            idx = np.flatnonzero(sel)
            if sparse and not rowset.written:
                a_sub, lo, up = rowset.sparse(idx)
            else:
                a_sub, lo, up = rowset.dense(idx)
            x, status, dt = self._qp_solve(hess, q, a_sub, lo, up, x_cur)
            self.solver_time += dt
            self.qp_solves += 1
            if x is None:
                break
            viol = (rowset.margins(x) < -1e-7) & ~sel
            if not viol.any():
                break
            sel |= viol
        return x, status, int(sel.sum())

    def state(self) -> tuple:
        """The iterate and its separation items, to go back to after a failed attempt."""
        it = self.items
        assert self.z is not None  # saved after a solve
        return (
            self.z.copy(),
            it.item_base.copy(),
            it.item_piece.copy(),
            it.direction.copy(),
            it.active.copy(),
        )

    def restore(self, state: tuple) -> None:
        """Back to ``state``. Bound pieces stay as refined: finer pieces are only tighter."""
        it = self.items
        self.z, it.item_base, it.item_piece, it.direction, it.active = (a.copy() for a in state)

    # ----------------------------------------------------------------- diagnosis
    def bounds_feasible(self, duration: float, orders: tuple[int, ...]) -> np.ndarray:
        """``(N, d)`` bool: whether each drone axis can meet its bound rows of these orders
        (current pieces) at this duration. Those rows involve only the free control points of
        their own drone axis, so each is a small QP of its own (feasibility only)."""
        p = self.p
        rowset = self._rows(duration, with_bounds=True)
        rows = [b for b in rowset.bounds if b.order in orders]
        out = np.ones((p.n_drones, p.dims), dtype=bool)
        if not rows:
            return out
        drone = np.concatenate([np.repeat(b.drone, b.coef.shape[1]) for b in rows])
        axis = np.concatenate([np.repeat(b.axis, b.coef.shape[1]) for b in rows])
        coef = np.concatenate([b.coef.reshape(-1, self.n_z) for b in rows])
        lower = np.concatenate([b.lower.ravel() for b in rows])
        upper = np.concatenate([b.upper.ravel() for b in rows])
        hess, q = 2.0 * self.p_blk, np.zeros(self.n_z)
        for i in range(p.n_drones):
            for a in range(p.dims):
                m = (drone == i) & (axis == a)
                if m.any():
                    x, _ = _solve_daqp(hess, q, coef[m], lower[m], upper[m], None)
                    out[i, a] = x is not None
        return out

    def fence_clearance(self, cps: np.ndarray, duration: float) -> np.ndarray:
        """``(N, d)``: smallest distance (m) of the geofence pieces' control points to a wall,
        per drone and axis (inf without a geofence): where the fence rows bind."""
        p = self.p
        out = np.full((p.n_drones, p.dims), INF)
        if 0 not in self.bound_libs:
            return out
        di, da, ds, dp = self.bound_items[0]
        lo, up = self.bound_box(0, duration, di, da, planned=False)
        pts = np.matmul(self.bound_pd[0][dp], cps[di, ds, :, da][:, :, None])[:, :, 0]
        gap = np.minimum(pts - lo[:, None], up[:, None] - pts).min(axis=1)
        np.minimum.at(out, (di, da), gap)
        return out

    # ----------------------------------------------------------------- certificates
    def hull_margins(self, cps: np.ndarray, duration: float) -> float:
        """Smallest ``n . r_k - R`` over active pieces (the planner's own claim, not a proof)."""
        it = self.items
        if not len(it.item_base):
            return INF
        grp = it.base_group(it.item_base)
        rel = self.relative_points(cps, duration, grp, it.base_seg(it.item_base), it.item_piece)
        return float(np.min(support(rel, it.direction) - (self._required(grp) - self.p.margin)))

    def shape_duration(self, cps: np.ndarray) -> float:
        """Smallest duration at which this tau-domain shape meets the bounds on the finest
        pieces (rest-to-rest: velocity scales with 1/T, acceleration with 1/T^2; the position,
        hence the geofence, does not depend on T)."""
        p = self.p
        m = p.basis.segments
        h_min = 0.0
        for order, lib in ((1, p.velocity_lib), (2, p.acceleration_lib)):
            fine = (
                np.concatenate([lib.leaves[i] for i in lib.initial]) if lib.leaves else lib.initial
            )
            fine = np.unique(fine)
            dm = bezier.derivative_matrix(p.basis.degree, order)
            pts = np.einsum("pkl,lm,ismd->ispkd", lib.matrices[fine], dm, cps)
            peak = np.abs(pts).max(axis=(0, 1, 2, 3))  # per axis
            lim = (p.v_max if order == 1 else p.a_max) * (1 - p.bound_margin)
            h_min = max(h_min, float(np.max((peak / lim) ** (1.0 / order))))
        return h_min * m


@lru_cache(maxsize=64)
def _bound_products(
    basis: Basis, lib: PieceLibrary, order: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Of the bound rows of one order on each piece: piece @ derivative ``(P, K, n + 1)``, and
    that @ S and @ F per segment, ``(P, M, K, nz)`` and ``(P, M, K, 6)`` (eq. 21 on eq. 12;
    order 0, the geofence, has the identity for derivative). Cached per basis and library,
    themselves cached, so that planning a mission again does not rebuild them."""
    dm = bezier.derivative_matrix(basis.degree, order)
    out = (
        np.matmul(lib.matrices, dm),
        np.einsum("pkl,lm,smf->pskf", lib.matrices, dm, basis.S),
        np.einsum("pkl,lm,smf->pskf", lib.matrices, dm, basis.F),
    )
    for a in out:
        a.setflags(write=False)
    return out


@lru_cache(maxsize=64)
def _separation_products(basis: Basis, lib: PieceLibrary) -> np.ndarray:
    """Piece @ S per segment, ``(P, M, K, nz)``, of the separation rows (cached as above)."""
    out = np.einsum("pkl,slf->pskf", lib.matrices, basis.S)
    out.setflags(write=False)
    return out


def _sorted_difference(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """The entries of sorted ``a`` that are not in sorted ``b`` (``numpy.setdiff1d`` for sorted
    unique arrays, at a tenth of its cost on the small ones of every iteration)."""
    if not len(b):
        return a
    pos = np.minimum(np.searchsorted(b, a), len(b) - 1)
    return a[b[pos] != a]


def _canonical_csc(mat):
    """``mat`` (dense or sparse) as a CSC matrix without stored zeros, indices sorted: the same
    arrays whether it was built sparse or converted from a dense matrix."""
    import scipy.sparse as sp

    out = sp.csc_matrix(mat, copy=sp.issparse(mat))
    out.eliminate_zeros()
    out.sort_indices()
    return out


def _upper(hess):
    """The sparse solvers' Hessian: ``hess`` as given when sparse (``FleetQP._qp_cost`` makes
    its upper triangle), else the dense matrix's upper triangle, as canonical CSC."""
    import scipy.sparse as sp

    return hess if sp.issparse(hess) else _canonical_csc(np.triu(hess))


def _solve_daqp(hess, q, a_mat, lower, upper, x0):
    bu = np.where(np.isfinite(upper), upper, 1e30)
    bl = np.where(np.isfinite(lower), lower, -1e30)
    sense = np.zeros(len(bu), dtype=np.intc)
    x, _, flag, _ = daqp.solve(hess, q, np.ascontiguousarray(a_mat), bu, bl, sense, primal_tol=1e-9)
    if flag in (1, 2):
        return np.asarray(x), "solved"
    return None, {
        -1: "primal infeasible",
        -2: "cycling",
        -3: "unbounded",
        -4: "iteration limit",
    }.get(flag, f"daqp exit {flag}")


def _solve_piqp(hess, q, a_mat, lower, upper, x0):
    # imported when a large fleet needs them: with scipy.sparse they are half of a small
    # mission's planning process (its start-up)
    import piqp

    solver = piqp.SparseSolver()
    solver.settings.verbose = False
    solver.setup(_upper(hess), q, None, None, _canonical_csc(a_mat), lower, upper)
    status = solver.solve()
    if status == piqp.PIQP_SOLVED:
        return np.asarray(solver.result.x), "solved"
    return None, str(status).rsplit(".", 1)[-1].lower().replace("piqp_", "").replace("_", " ")


def _solve_osqp(hess, q, a_mat, lower, upper, x0):
    import osqp  # only when asked for (solver="osqp"): it imports scipy.sparse and jinja2

    solver = osqp.OSQP()
    solver.setup(
        _upper(hess),
        q,
        _canonical_csc(a_mat),
        lower,
        upper,
        eps_abs=1e-7,
        eps_rel=1e-7,
        polishing=True,
        max_iter=100000,
        verbose=False,
    )
    solver.warm_start(x=x0)
    res = solver.solve(raise_error=False)
    if res.info.status == "solved" and res.x is not None:
        return np.asarray(res.x), "solved"
    return None, str(res.info.status)


_BACKENDS = {"daqp": _solve_daqp, "piqp": _solve_piqp, "osqp": _solve_osqp}
SPARSE_BACKENDS = ("piqp", "osqp")  # given sparse rows and cost (dense ones work too)
SOLVERS = ("auto", *_BACKENDS)
