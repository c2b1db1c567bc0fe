"""``planner.method: ipopt[:DT]``: what users would write, the time-gridded problem in CasADi
solved by IPOPT (``DT`` seconds between instants, 1 s when not given, as the paper compares).

The problem is :mod:`.grid`'s (same instants, variables, cost eq. 26 and margins): the
position of every drone at the instants is linear in ``z``, the squared distances at the
instants ``>= R^2`` (eq. 23 at ``t_k`` only, obstacles alike) and the speed, acceleration and
geofence bounds (eq. 22) at the instants; CasADi gives IPOPT exact first and second derivatives.
CasADi is an optional extra: ``pip install 'gcs-bezier[bench]'``.
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np

from ...mission import Mission
from ..fleet import PlanResult
from . import common, grid

MAX_ITERATIONS = 3000
MISSING = "planner.method ipopt needs casadi: pip install 'gcs-bezier[bench]'"


def plan(
    mission: Mission, constraints: str | None = None, tracking_tolerance: float | None = None
) -> PlanResult:
    """Plan the gridded problem with IPOPT; the plan goes through the exact checker."""
    t0 = time.perf_counter()
    try:
        import casadi as ca
    except ImportError:
        stats = {"method": mission.planner.method}
        return PlanResult(None, None, False, MISSING, ["or use planner.method grid:DT"], stats)
    setup = common.prepare(mission, constraints, tracking_tolerance)
    if isinstance(setup, PlanResult):
        return setup
    method_dt = mission.planner.method_dt
    assert method_dt is not None  # grid:DT and ipopt[:DT] always have one
    dt = float(method_dt)
    n, d, nz = setup.shape
    z = ca.SX.sym("z", setup.n_var)
    cols = ca.reshape(z, nz, n * d)  # column i d + a: the free points of drone i, axis a
    # cost, eq. (26) up to a constant, scaled like the SLSQP baselines'
    pm, lin, scale = setup.cost_terms()
    cost = ca.sum1(ca.sum2(cols * ca.mtimes(ca.DM(pm), cols)))
    cost = (cost + 2.0 * ca.dot(ca.DM(lin.ravel()), z)) / scale
    # separation at the instants
    seg, w = grid.position_weights(setup, dt)
    ls, const, keep = common.LinearRows(0, seg, w).maps(setup)
    pos = ca.mtimes(ca.DM(ls[keep]), cols) + ca.DM(const[:, :, keep].reshape(n * d, -1).T)
    obstacles = np.einsum("qj,oqjd->oqd", w, setup.obstacle_points[:, seg])[:, keep]
    pairs = common.Pairs.of(setup.problem)
    rows, lower, upper = [], [], []
    for a, b, pair, mask, req in zip(
        pairs.a, pairs.b, pairs.pair, pairs.mask, pairs.required, strict=True
    ):
        sq: ca.SX | int = 0
        for k in np.flatnonzero(mask):
            other = pos[:, b * d + k] if pair else ca.DM(obstacles[b - n, :, k])
            sq = sq + (pos[:, a * d + k] - other) ** 2
        rows.append((sq - req**2) / req**2)
        lower.append(np.zeros(int(keep.sum())))
        upper.append(np.full(int(keep.sum()), np.inf))
    # bounds at the instants (linear)
    for lin_rows in grid.bound_rows(setup, dt):
        a_mat, lo, up = lin_rows.system(setup)
        rows.append(ca.mtimes(ca.DM(a_mat), z))
        lower.append(lo)
        upper.append(up)
    solver = ca.nlpsol(
        "gridded",
        "ipopt",
        {"x": z, "f": cost, "g": ca.vertcat(*rows)},
        {
            "print_time": False,
            "ipopt.print_level": 0,
            "ipopt.sb": "yes",
            "ipopt.max_iter": MAX_ITERATIONS,
        },
    )
    t = time.perf_counter()
    res = solver(
        x0=setup.roundabout_start(common.START_SHARE),
        lbg=np.concatenate(lower),
        ubg=np.concatenate(upper),
    )
    st = solver.stats()
    info: dict[str, Any] = {
        "solver_time_s": time.perf_counter() - t,
        "iterations": int(st.get("iter_count", 0)),
        "converged": bool(st.get("success", False)),
        "solver_status": str(st.get("return_status", "")),
        "rows": int(sum(np.size(lo) for lo in lower)),
        "variables": setup.n_var,
        "sample_period_s": dt,
    }
    return common.finish(setup, np.asarray(res["x"], dtype=float).ravel(), info, t0)
