"""Fleet planner: from a mission to a certified plan (the paper's method, on QPs).

``plan_mission(mission)`` returns a :class:`PlanResult` with the :class:`~gcs_bezier.plan.Plan`,
the exact checker's report and the reason when no safe plan was found. A plan is *certified*
only when the independent checker (``gcs_bezier.checker``) agrees, never on the planner's word.

With a tracking tolerance e (``limits.tracking_tolerance`` or the ``tracking_tolerance``
argument) the plan is made and checked for ``budget.budgeted(mission, e)``: separation R + 2e
(eq. 24-25 with R + 2e), obstacle radii + e, the geofence shrunk by e; ``Plan.certified`` says so.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..boxes import close_box_pairs
from ..budget import budget_record, budgeted
from ..checker import CheckReport, check_plan
from ..mission import Mission, MissionError, Obstacle, parse_constraints
from ..plan import BezierSegment, Certified, Plan, Trajectory, fleet_positions
from .basis import make_basis
from .numbers import stat
from .pieces import make_library
from .scp import FleetProblem, FleetQP, Iterate

__all__ = [
    "PlanResult",
    "plan_mission",
    "build_problem",
    "ADAPTIVE_SEPARATION_LEVELS",
    "ADAPTIVE_BOUND_LEVELS",
]

# adaptive: (start, finest) subdivision levels; level L cuts a segment into 2^L pieces
ADAPTIVE_SEPARATION_LEVELS = (3, 4)
ADAPTIVE_BOUND_LEVELS = (0, 3)


@dataclass
class PlanResult:
    plan: Plan | None
    report: CheckReport | None
    certified: bool
    reason: str = ""  # why there is no certified plan
    hints: list[str] = field(default_factory=list)
    stats: dict[str, Any] = field(default_factory=dict)


def build_problem(
    mission: Mission, constraints: str | None = None, tracking_tolerance: float | None = None
) -> FleetProblem:
    """Arrays of the mission for the QP, with the piece libraries of a constraint strategy.

    The arrays are those of ``budgeted(mission, tracking_tolerance)`` (R + 2e, radii + e,
    geofence shrunk by e); a mission without a tracking tolerance is used as it is.
    """
    mission = budgeted(mission, tracking_tolerance)
    cfg = mission.planner
    kind, param = (
        parse_constraints(constraints)
        if constraints
        else (cfg.constraint_kind, cfg.constraint_param)
    )
    d = mission.dims
    n = cfg.degree
    start = np.array(
        [[dr.start.position, dr.start.velocity, dr.start.acceleration] for dr in mission.drones],
        dtype=float,
    )
    goal = np.array(
        [[dr.goal.position, dr.goal.velocity, dr.goal.acceleration] for dr in mission.drones],
        dtype=float,
    )
    centers, vels, masks, radii = [], [], [], []
    for ob in mission.obstacles:
        c = np.zeros(d)
        v = np.zeros(d)
        mask = np.ones(d)
        k = len(ob.center)
        c[:k] = ob.center
        v[:k] = ob.velocity[:k]
        if ob.type == "cylinder" and d == 3:
            mask[2] = 0.0
        centers.append(c)
        vels.append(v)
        masks.append(mask)
        radii.append(ob.radius)

    def lib(deg: int, levels: tuple[int, int]):
        return make_library(deg, kind, param, *levels)

    fence = mission.geofence
    return FleetProblem(
        ids=[dr.id for dr in mission.drones],
        basis=make_basis(n, cfg.segments),
        cost_derivative=cfg.cost_derivative,
        start=start,
        goal=goal,
        v_max=np.array(mission.limits.v_max, dtype=float),
        a_max=np.array(mission.limits.a_max, dtype=float),
        safety_distance=float(mission.limits.safety_distance),
        obstacle_ids=[ob.id for ob in mission.obstacles],
        obstacle_center=np.array(centers).reshape(-1, d),
        obstacle_velocity=np.array(vels).reshape(-1, d),
        obstacle_mask=np.array(masks).reshape(-1, d),
        obstacle_radius=np.array(radii, dtype=float),
        position_lib=lib(n, ADAPTIVE_SEPARATION_LEVELS),
        velocity_lib=lib(n - 1, ADAPTIVE_BOUND_LEVELS),
        acceleration_lib=lib(n - 2, ADAPTIVE_BOUND_LEVELS),
        # the geofence: position (order 0) bound rows, on pieces like the other bounds
        fence_min=None if fence is None else np.array(fence.min, dtype=float),
        fence_max=None if fence is None else np.array(fence.max, dtype=float),
        fence_lib=None if fence is None else lib(n, ADAPTIVE_BOUND_LEVELS),
    )


AXES = "xyz"


def _fence_text(mission: Mission, e: float = 0.0) -> str:
    """The geofence of a (budgeted) mission; with e > 0 it is the one shrunk by e."""
    fence = mission.geofence
    assert fence is not None
    text = f"geofence (min {_vec_text(fence.min)}, max {_vec_text(fence.max)}"
    return text + (f"; shrunk by e = {e:g} m)" if e > 0 else ")")


def _budget_text(cert: Certified) -> str:
    """`` (R 2 m + 2e, e = 0.45 m)`` when there is a tracking budget, else nothing."""
    e = cert.tracking_tolerance
    return f" (R {cert.safety_distance:g} m + 2e, e = {e:g} m)" if e > 0 else ""


def _vec_text(v) -> str:
    return "[" + ", ".join(f"{x:g}" for x in v) + "]"


def _closest_pair_within(pos: np.ndarray, r: float) -> tuple[int, int, float] | None:
    """The first pair ``(i, j, distance)``, ``i < j`` in order, of points ``(N, d)`` less than
    ``r`` apart, or None: the points are screened as boxes of their own
    (``boxes.close_box_pairs``), so only the few pairs near ``r`` are measured."""
    for i, j in zip(*close_box_pairs(pos, pos, r), strict=True):
        dist = float(np.linalg.norm(pos[i] - pos[j]))
        if dist < r:
            return int(i), int(j), dist
    return None


def _first_inside(
    pos: np.ndarray, obstacles: Sequence[Obstacle], moving: bool
) -> tuple[int, Obstacle, float] | None:
    """The first drone (in order, then the first obstacle) whose position ``pos[i]`` is inside
    an obstacle's radius about its centre at t = 0, with that distance; ``moving``: moving
    obstacles count too (at the goal, where one is depends on T: they do not)."""
    dist = np.full((len(pos), len(obstacles)), np.inf)
    radius = np.array([ob.radius for ob in obstacles], dtype=float)
    for k, ob in enumerate(obstacles):
        if moving or not any(v != 0 for v in ob.velocity):
            c = np.asarray(ob.center, dtype=float)  # a cylinder's: its horizontal axes only
            dist[:, k] = np.linalg.norm(pos[:, : len(c)] - c, axis=1)
    hits = np.argwhere(dist < radius)
    if not len(hits):
        return None
    i, k = hits[0]
    return int(i), obstacles[k], float(dist[i, k])


def _precheck(mission: Mission, cert: Certified | None = None) -> tuple[str, list[str]] | None:
    """Geometric impossibilities that no trajectory can fix, with what would help.

    ``mission`` is the budgeted one; ``cert`` (its :class:`Certified`) names R and e.
    """
    lim = mission.limits
    r = lim.safety_distance
    e = cert.tracking_tolerance if cert is not None else 0.0
    need = f"the safety distance {r} m"
    if cert is not None and e > 0:
        need = f"R + 2e = {r:g} m{_budget_text(cert)}"
    lower = "limits.safety_distance" + (" or limits.tracking_tolerance" if e > 0 else "")
    ids = [dr.id for dr in mission.drones]
    for which in ("start", "goal"):
        pos = np.array([getattr(dr, which).position for dr in mission.drones], dtype=float)
        close = _closest_pair_within(pos, r)
        if close is not None:
            i, j, dist = close
            return (
                f"drones {ids[i]} and {ids[j]}: their {which} positions are "
                f"{dist:.3f} m apart, less than {need}",
                [f"move the {which} positions at least {r} m apart, or lower {lower}"],
            )
        inside = _first_inside(pos, mission.obstacles, moving=which == "start")
        if inside is not None:
            i, ob, dist = inside
            dr = mission.drones[i]
            return (
                f"drone {dr.id}: its {which} position is inside obstacle {ob.id} "
                f"({dist:.3f} m from its centre, keep-out radius {ob.radius} m"
                + (f" = radius + e, e = {e:g} m)" if e > 0 else ")"),
                [
                    f"move the {which} of {dr.id} out of {ob.id}"
                    + (" or lower limits.tracking_tolerance" if e > 0 else "")
                ],
            )
    fence = mission.geofence
    if fence is not None:  # the mission checks this too, but a model can be changed after
        for dr in mission.drones:
            for which in ("start", "goal"):
                pos = getattr(dr, which).position
                if not fence.contains(pos):
                    return (
                        f"drone {dr.id}: its {which} position {_vec_text(pos)} is outside the "
                        f"{_fence_text(mission, e)}",
                        [
                            f"move the {which} of {dr.id} inside the geofence, or enlarge geofence"
                            + (" or lower limits.tracking_tolerance" if e > 0 else "")
                        ],
                    )
    for dr in mission.drones:
        for which in ("start", "goal"):
            st = getattr(dr, which)
            for name, val, bound in (
                ("velocity", st.velocity, lim.v_max),
                ("acceleration", st.acceleration, lim.a_max),
            ):
                for axis, (x, b) in enumerate(zip(val, bound, strict=True)):
                    if abs(x) > b:
                        return (
                            f"drone {dr.id}: {which} {name} on axis {axis} is {x} but the "
                            f"limit is {b}",
                            [f"raise limits.{'v_max' if name == 'velocity' else 'a_max'}"],
                        )
    return None


def _lower_duration(problem: FleetProblem) -> float:
    """A lower bound on T for any rest-to-rest trajectory: per axis, distance D needs at least
    D / v_max and the bang-bang time 2 sqrt(D / a_max)."""
    dist = np.abs(problem.goal[:, 0] - problem.start[:, 0])
    t = np.maximum(dist / problem.v_max, 2.0 * np.sqrt(dist / problem.a_max))
    return float(max(t.max(), 1e-3))


def _min_time(
    qp: FleetQP, iters: int, tol: float, rel_tol: float = 0.01
) -> tuple[Iterate | None, dict]:
    """Smallest common duration with a feasible plan.

    Rest to rest, the tau-domain path (hence separation and the cost, eq. 26) does not depend on
    T, while speed scales with 1/T and acceleration with 1/T^2: the separation-only optimum gives
    in closed form the shortest T for its shape (an upper bound). A bisection between that and a
    physical lower bound then looks for shorter T with other shapes.
    """
    p = qp.p
    info: dict[str, Any] = {}
    rest = not np.any(p.start[:, 1:]) and not np.any(p.goal[:, 1:])
    t_lo = _lower_duration(p)
    if rest:
        shape = qp.solve(1.0, with_bounds=False, max_iterations=iters, tolerance=tol)
        if not shape.feasible:
            return None, {"reason": "separation", "iterate": shape}
        t_hi = qp.shape_duration(shape.control_points) * (1 + 1e-6)
        info["closed_form_duration"] = t_hi
        best = None  # the shape itself is feasible at t_hi (finest pieces), no QP needed
    else:
        t_hi = max(2 * t_lo, 1.0)
        best = None
        for _ in range(8):
            cand = qp.solve(t_hi, max_iterations=iters, tolerance=tol)
            if cand.feasible:
                best = cand
                break
            t_lo, t_hi = t_hi, 2 * t_hi
        if best is None:
            return None, {"reason": "duration", "iterate": cand}
    snap = qp.state()
    steps = 0
    while t_hi - t_lo > rel_tol * t_hi and steps < 12:
        steps += 1
        mid = 0.5 * (t_lo + t_hi)
        cand = qp.solve(mid, max_iterations=min(iters, 4), tolerance=tol, stop_when_feasible=True)
        if cand.feasible:
            t_hi, snap = mid, qp.state()
        else:
            t_lo = mid
            qp.restore(snap)
    qp.restore(snap)
    best = qp.solve(t_hi, max_iterations=iters, tolerance=tol)
    info["bisection_steps"] = steps
    info["duration_lower_bound"] = t_lo
    return best, info


def _to_plan(mission: Mission, it: Iterate) -> Plan:
    m = mission.planner.segments
    h = it.duration / m
    trajs = []
    for i, dr in enumerate(mission.drones):
        segs = [BezierSegment(s * h, h, it.control_points[i, s].copy()) for s in range(m)]
        trajs.append(Trajectory(dr.id, segs))
    return Plan(mission.name, mission.frame, mission.dims, trajs)


def plan_mission(
    mission: Mission,
    constraints: str | None = None,
    solver: str = "auto",
    tracking_tolerance: float | None = None,
    initial: Plan | None = None,
) -> PlanResult:
    """Plan the whole fleet; certify with the exact checker; say why when it cannot.

    ``initial``: a plan to start the sequential convex programme from (a warm start, e.g.
    the plan flown, from the replan's switch on), for a fixed duration; default the straight
    lines.

    ``tracking_tolerance`` (e; default the mission's ``limits.tracking_tolerance``, or 0): plan
    and check ``budgeted(mission, e)`` so that drones within e of their plans stay R apart;
    the plan's ``certified`` record says R, e and the separation R + 2e.
    """
    if mission.planner.method_kind != "qp":  # a baseline to compare with (planner.method)
        from .baselines import plan_baseline

        return plan_baseline(mission, constraints, tracking_tolerance)
    t0 = time.perf_counter()
    cfg = mission.planner
    strategy = constraints or cfg.constraints
    cert = budget_record(mission, tracking_tolerance)
    e = cert.tracking_tolerance
    try:
        target = budgeted(mission, e)
    except MissionError as exc:
        hint = "enlarge the geofence or lower limits.tracking_tolerance"
        return PlanResult(
            None, None, False, "; ".join(exc.problems), [hint], {"constraints": strategy}
        )
    pre = _precheck(target, cert)
    if pre:
        return PlanResult(None, None, False, pre[0], pre[1], {"constraints": strategy})
    problem = build_problem(target, constraints, 0.0)
    qp = FleetQP(problem, solver)
    info: dict[str, Any] = {}
    if cfg.duration == "min":
        it, info = _min_time(qp, cfg.max_iterations, cfg.tolerance)
    else:
        if initial is not None:
            _warm_start(qp, initial, float(cfg.duration))
        it = qp.solve(
            float(cfg.duration), max_iterations=cfg.max_iterations, tolerance=cfg.tolerance
        )
    solve_time = time.perf_counter() - t0
    stats: dict[str, Any] = {
        "method": "qp",
        "constraints": strategy,
        "solve_time_s": round(solve_time, 6),
    }
    if it is None or not it.feasible:
        last = it if it is not None else info.get("iterate")
        reason, hints = _diagnose(target, qp, last, strategy, e)
        stats.update(_iterate_stats(last, qp))
        return PlanResult(None, None, False, reason, hints, stats)
    plan = _to_plan(mission, it)
    plan.certified = cert
    report = check_plan(plan, mission, tracking_tolerance=e)
    stats.update(_iterate_stats(it, qp))
    stats.update(
        {
            "duration": round(it.duration, 6),
            "min_separation": stat(report.min_separation),
            "min_obstacle_clearance": stat(report.min_obstacle_clearance),
            "certified": bool(report.ok),
            "cost": round(it.cost, 6),
            "hull_margin": stat(qp.hull_margins(it.control_points, it.duration)),
        }
    )
    stats.update(
        {k: (round(v, 6) if isinstance(v, float) else v) for k, v in info.items() if k != "iterate"}
    )
    plan.stats = stats
    reason = "" if report.ok else "the exact checker rejected the plan: " + report.verdict()
    return PlanResult(plan, report, bool(report.ok), reason, [], stats)


def _warm_start(qp: FleetQP, initial: Plan, duration: float) -> None:
    """Start ``qp`` from ``initial``'s trajectories, sampled a few times per control point."""
    basis = qp.p.basis
    tau = np.linspace(0.0, 1.0, 2 * basis.segments * (basis.degree + 1))
    pts = fleet_positions([initial.trajectory(i) for i in qp.p.ids], tau * duration)
    qp.warm_start(tau, pts[..., : qp.p.dims], duration)


def _iterate_stats(it: Iterate | None, qp: FleetQP) -> dict[str, Any]:
    out = {"iterations": qp.iterations, "qp_solves": qp.qp_solves}
    if it is None:
        return out
    return {
        **out,
        "final_iterations": it.iterations,
        "solver_time_s": round(it.solver_time, 6),
        "qp_rows": it.qp_rows,
        "converged": it.converged,
        "max_slack": round(it.max_slack, 9) if np.isfinite(it.max_slack) else None,
        "solver_status": it.status,
    }


def _diagnose_fence_limits(
    mission: Mission, qp: FleetQP, duration: float, e: float = 0.0
) -> tuple[str, list[str]] | None:
    """An infeasible QP with a geofence: the bound rows (geofence, speed, acceleration) are the
    only hard ones, and they split by drone and axis. Name the drone axes that cannot stay in
    the box, alone or within the limits; None when the limits alone are what fails."""
    ids, dims = qp.p.ids, qp.p.dims
    fence_ok = qp.bounds_feasible(duration, (0,))
    if fence_ok.all():
        limits_ok = qp.bounds_feasible(duration, (1, 2))
        if not limits_ok.all():
            return None  # the speed and acceleration limits alone: the usual diagnosis
        both_ok = qp.bounds_feasible(duration, (0, 1, 2))
        if both_ok.all():
            return None
        bad, alone = ~both_ok, False
    else:
        bad, alone = ~fence_ok, True
    where = [
        f"{ids[i]} on {', '.join(AXES[a] for a in range(dims) if bad[i, a])}"
        for i in range(len(ids))
        if bad[i].any()
    ]
    names = ", ".join(ids[i] for i in range(len(ids)) if bad[i].any())
    if alone:
        reason = (
            f"no trajectory keeps {'; '.join(where)} inside the {_fence_text(mission, e)}: the "
            "start or goal velocity and acceleration lead out of it"
        )
        hints = [
            f"enlarge geofence, or move the start/goal of {names} away from its walls (or "
            "change the start/goal velocity and acceleration there)"
        ]
    else:
        reason = (
            f"no plan keeps {'; '.join(where)} inside the {_fence_text(mission, e)} within the "
            f"speed and acceleration limits with duration {duration:.3f} s"
        )
        hints = [
            f"enlarge geofence or move the start/goal of {names} away from its walls, or give a "
            "longer planner.duration (or duration: min), or raise limits.v_max / a_max"
        ]
    return reason, hints


def _diagnose(
    mission: Mission, qp: FleetQP, it: Iterate | None, strategy: str, e: float = 0.0
) -> tuple[str, list[str]]:
    """Which drones and which constraint stood in the way, and what would help.

    ``mission`` is the budgeted one (tracking tolerance ``e`` already in R, radii, geofence).
    """
    cfg = mission.planner
    hints = []
    if it is not None and it.status == "primal infeasible" and mission.geofence is not None:
        fenced = _diagnose_fence_limits(mission, qp, it.duration, e)
        if fenced is not None:
            return fenced
    if it is None or it.status == "primal infeasible":
        duration = it.duration if it else cfg.duration
        reason = (
            f"no plan meets the speed and acceleration limits with duration {duration:.3f} s "
            "(the QP of the limits is infeasible)"
        )
        hints.append(
            "give a longer planner.duration (or duration: min), raise limits.v_max / a_max, "
            "or use a higher planner.degree or more planner.segments (more free control points)"
        )
        return reason, hints
    if it.status != "solved":
        reason = f"the QP solver gave up ({it.status}) after {it.iterations} iterations"
        hints.append("try another --solver (auto picks DAQP or PIQP)")
        return reason, hints
    # separation slack: name the worst pairs
    items = qp.items
    grp = items.base_group(items.item_base)
    from .directions import support

    rel = qp.relative_points(
        it.control_points, it.duration, grp, items.base_seg(items.item_base), items.item_piece
    )
    short = qp._required(grp) - qp.p.margin - support(rel, items.direction)
    worst = np.argsort(-short)[:3]
    names = []
    for k in worst:
        if short[k] <= 0:
            continue
        g = grp[k]
        a = qp.p.ids[items.group_a[g]]
        b = (
            qp.p.ids[items.group_b[g]]
            if items.group_kind[g] == 0
            else "obstacle " + qp.p.obstacle_ids[items.group_b[g]]
        )
        names.append(f"{a} / {b} (short by {short[k]:.3f} m)")
    reason = (
        "no collision-free plan found after "
        f"{it.iterations} iterations: separation cannot be kept between "
        + (", ".join(dict.fromkeys(names)) or "some pairs")
    )
    if mission.geofence is not None:
        # the fence rows are hard: where they bind, the box is what leaves too little room
        involved = sorted(
            {int(items.group_a[grp[k]]) for k in worst if short[k] > 0}
            | {
                int(items.group_b[grp[k]])
                for k in worst
                if short[k] > 0 and items.group_kind[grp[k]] == 0
            }
        )
        clear = qp.fence_clearance(it.control_points, it.duration)
        binding = clear <= 2 * qp.p.fence_margin + 1e-6
        drones = [i for i in involved if binding[i].any()]
        if drones:
            ids = ", ".join(qp.p.ids[i] for i in drones)
            axes = "".join(AXES[a] for a in range(qp.p.dims) if binding[drones, a].any())
            reason = reason.replace(
                "no collision-free plan found", "no collision-free plan inside the geofence found"
            )
            reason += f"; the {_fence_text(mission, e)} binds {ids} on {', '.join(axes)}"
            hints.append(
                f"enlarge geofence (geofence.min / geofence.max on {', '.join(axes)}) to leave "
                f"room for the drones to pass each other, or move the start/goal of {ids} "
                "away from its walls"
            )
    if strategy.split(":")[0] in ("hull", "elevate"):
        hints.append(
            "hull and elevate use one separating plane per pair and segment, which "
            "cannot let two drones swap places; use constraints: adaptive or "
            "subdivide:S, or more planner.segments"
        )
    if e > 0:
        reason += (
            f" (required: R + 2e = {mission.limits.safety_distance:g} m and obstacle radii + e, "
            f"with the tracking tolerance e = {e:g} m)"
        )
        hints.append("lower limits.tracking_tolerance (e) if the drones track their plans better")
    hints.append("give a longer planner.duration, a higher planner.degree or more planner.segments")
    return reason, hints
