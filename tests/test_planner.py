"""Planner tests. Safety is always judged by the exact checker or by dense sampling of the
plan (ground truth), never by the planner's own stats."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from gcs_bezier import bezier
from gcs_bezier.checker import check_plan
from gcs_bezier.mission import load_mission, parse_mission
from gcs_bezier.planner.basis import cost_matrices, cost_value, fit_free_points, make_basis
from gcs_bezier.planner.directions import initial_directions, min_norm_directions, support
from gcs_bezier.planner.fleet import build_problem, plan_mission
from gcs_bezier.planner.pieces import make_library
from gcs_bezier.planner.scp import FleetQP

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"


def sampled_truth(plan, mission, n=4001):
    """Minimum pairwise distance, obstacle clearance and peak |v|, |a| per axis from dense
    sampling: an independent (if approximate) ground truth."""
    t = np.linspace(0.0, plan.t_end, n)
    pos = np.stack([tr.position(t) for tr in plan.trajectories])
    vel = np.stack([tr.velocity(t) for tr in plan.trajectories])
    acc = np.stack([tr.acceleration(t) for tr in plan.trajectories])
    d_min = np.inf
    for i in range(len(pos)):
        for j in range(i + 1, len(pos)):
            d_min = min(d_min, float(np.linalg.norm(pos[i] - pos[j], axis=1).min()))
    clear = np.inf
    for ob in mission.obstacles:
        c = np.asarray(ob.center_at(t))
        k = 2 if ob.type == "cylinder" else c.shape[1]
        for p in pos:
            dist = np.linalg.norm(p[:, :k] - c[:, :k], axis=1) - ob.radius
            clear = min(clear, float(dist.min()))
    return d_min, clear, np.abs(vel).max(axis=(0, 1)), np.abs(acc).max(axis=(0, 1))


def assert_safe(plan, mission):
    d_min, clear, v_peak, a_peak = sampled_truth(plan, mission)
    lim = mission.limits
    assert d_min >= lim.safety_distance - 1e-9
    assert clear >= -1e-9
    assert np.all(v_peak <= np.asarray(lim.v_max) * (1 + 1e-9))
    assert np.all(a_peak <= np.asarray(lim.a_max) * (1 + 1e-9))
    assert check_plan(plan, mission).ok


# ------------------------------------------------------------------------ basis and pieces
@pytest.mark.parametrize("n,m", [(5, 1), (6, 1), (8, 1), (7, 2), (8, 3), (9, 4)])
def test_basis_meets_boundary_conditions_and_c2_joins(n, m):
    rng = np.random.default_rng(n * 10 + m)
    basis = make_basis(n, m)
    h = 2.5
    start = rng.normal(size=(1, 3, 3))
    goal = rng.normal(size=(1, 3, 3))
    z = rng.normal(size=(1, 3, basis.nz))
    cps = basis.control_points(z, basis.boundary_terms(start, goal, h))[0]  # (M, n+1, d)
    for order in range(3):
        d0 = bezier.derivative(cps[0], order, h)[0]
        d1 = bezier.derivative(cps[-1], order, h)[-1]
        np.testing.assert_allclose(d0, start[0, order], atol=1e-9)
        np.testing.assert_allclose(d1, goal[0, order], atol=1e-9)
        for s in range(m - 1):
            left = bezier.derivative(cps[s], order, h)[-1]
            right = bezier.derivative(cps[s + 1], order, h)[0]
            np.testing.assert_allclose(left, right, atol=1e-9)


def test_cost_matrices_match_gram_cost():
    rng = np.random.default_rng(3)
    basis = make_basis(8, 2)
    p, q = cost_matrices(basis, 3)
    b = rng.normal(size=(1, 1, 6))
    z = rng.normal(size=(1, 1, basis.nz))
    cps = basis.control_points(z, b)
    zero = basis.control_points(np.zeros_like(z), b)
    direct = cost_value(basis, 3, cps) - cost_value(basis, 3, zero)
    quad = float(z[0, 0] @ p @ z[0, 0] + 2 * z[0, 0] @ q @ b[0, 0])
    assert direct == pytest.approx(quad, rel=1e-9)


def test_adaptive_library_leaves_cover_their_parent():
    lib = make_library(8, "adaptive", 0, 2, 4)
    cp = np.random.default_rng(0).normal(size=(9, 3))
    for parent, leaves in lib.leaves.items():
        a, b = lib.intervals[parent]
        edges = lib.intervals[leaves]
        assert edges[0, 0] == pytest.approx(a) and edges[-1, 1] == pytest.approx(b)
        tau = np.linspace(0, 1, 7)
        for leaf in leaves:
            la, lb = lib.intervals[leaf]
            np.testing.assert_allclose(
                bezier.evaluate(lib.matrices[leaf] @ cp, tau),
                bezier.evaluate(cp, la + (lb - la) * tau),
                atol=1e-12,
            )


# ------------------------------------------------------------------------ directions
def test_head_on_directions_turn_the_same_way_for_both_orders_of_a_pair():
    r0 = np.array([[4.0, 0.0, 0.0]])
    tau = np.linspace(0, 1, 9)
    n_ij = initial_directions(np.repeat(r0, 9, 0), np.repeat(-r0, 9, 0), tau, np.full(9, 2.0))
    n_ji = initial_directions(np.repeat(-r0, 9, 0), np.repeat(r0, 9, 0), tau, np.full(9, 2.0))
    np.testing.assert_allclose(n_ij, -n_ji, atol=1e-12)
    # turns from +x through a horizontal perpendicular to -x, never crossing the origin line
    assert n_ij[0, 0] > 0.5 and n_ij[-1, 0] < -0.5
    assert abs(n_ij[4, 0]) < 1e-9 and abs(n_ij[4, 1]) == pytest.approx(1.0)
    assert np.all(np.abs(n_ij[:, 2]) < 1e-12)
    # consecutive directions never flip
    assert np.all(np.einsum("gd,gd->g", n_ij[1:], n_ij[:-1]) > 0)


def test_min_norm_direction_separates_a_point_set_from_the_origin():
    rng = np.random.default_rng(5)
    pts = rng.normal(size=(200, 9, 3)) * 0.5 + np.array([3.0, 1.0, -2.0])
    n = min_norm_directions(pts)
    assert np.allclose(np.linalg.norm(n, axis=1), 1.0)
    assert np.all(support(pts, n) > 0)


# ------------------------------------------------------------------------ examples
@pytest.mark.parametrize(
    "name", ["paper_ex1_two_drones", "paper_ex2_five_drones", "swap16", "swap50"]
)
def test_every_example_plans_and_certifies(name):
    mission = load_mission(EXAMPLES / f"{name}.yaml")
    result = plan_mission(mission)
    assert result.certified, result.reason
    assert result.plan.stats["certified"] is True
    assert_safe(result.plan, mission)


def test_min_time_duration_is_not_below_a_physical_lower_bound():
    mission = load_mission(EXAMPLES / "paper_ex2_five_drones.yaml")
    result = plan_mission(mission)
    t = result.stats["duration"]
    # any rest-to-rest flight over distance D needs D / v_max and 2 sqrt(D / a_max) per axis
    for dr in mission.drones:
        dist = np.abs(np.subtract(dr.goal.position, dr.start.position))
        need = np.maximum(dist / mission.limits.v_max, 2 * np.sqrt(dist / mission.limits.a_max))
        assert t >= need.max()
    # and it improves on the closed-form duration of the separation-only shape
    assert t <= result.stats["closed_form_duration"]


@pytest.mark.parametrize("name", ["paper_ex1_two_drones", "paper_ex2_five_drones", "swap16"])
def test_adaptive_costs_at_most_two_percent_above_subdivide8(name):
    mission = load_mission(EXAMPLES / f"{name}.yaml")
    adaptive = plan_mission(mission, "adaptive")
    fine = plan_mission(mission, "subdivide:8")
    assert adaptive.certified and fine.certified
    if mission.planner.duration == "min":
        assert adaptive.stats["duration"] <= fine.stats["duration"] * 1.02
    else:
        assert adaptive.stats["cost"] <= fine.stats["cost"] * 1.02


def test_hull_cannot_swap_places_and_says_what_would_help():
    mission = load_mission(EXAMPLES / "paper_ex2_five_drones.yaml")
    result = plan_mission(mission, "hull")
    assert not result.certified and result.plan is None
    assert "separation" in result.reason
    assert any("adaptive" in h for h in result.hints)


@pytest.mark.parametrize("other", ["piqp", "osqp"])
def test_solver_backends_solve_the_same_qp(other):
    """The SCP is path dependent, so compare one QP from the same state, not whole runs."""
    mission = load_mission(EXAMPLES / "paper_ex2_five_drones.yaml")
    problem = build_problem(mission)
    ref = FleetQP(problem, "daqp")
    alt = FleetQP(problem, other)
    a = ref.solve(12.0, max_iterations=1)
    b = alt.solve(12.0, max_iterations=1)
    assert a.status == b.status == "solved"
    np.testing.assert_allclose(a.control_points, b.control_points, atol=1e-4)


# ------------------------------------------------------------------------ infeasible input
def _mission(drones, **kw):
    data = {
        "name": "t",
        "dims": kw.pop("dims", 3),
        "planner": {"degree": 8, "duration": kw.pop("duration", 10.0), **kw.pop("planner", {})},
        "limits": {"v_max": 3.0, "a_max": 3.0, "safety_distance": 2.0, **kw.pop("limits", {})},
        "drones": drones,
        "obstacles": kw.pop("obstacles", []),
    }
    return parse_mission(data)


def test_goals_closer_than_r_are_reported_infeasible():
    m = _mission(
        [
            {"id": "alpha", "start": {"position": [0, 0, -5]}, "goal": {"position": [10, 0, -5]}},
            {"id": "bravo", "start": {"position": [0, 5, -5]}, "goal": {"position": [10, 1, -5]}},
        ]
    )
    result = plan_mission(m)
    assert not result.certified and result.plan is None
    assert "alpha" in result.reason and "bravo" in result.reason and "goal" in result.reason
    assert result.hints


def test_start_inside_an_obstacle_is_reported():
    m = _mission(
        [{"id": "a", "start": {"position": [0, 0, -5]}, "goal": {"position": [10, 0, -5]}}],
        obstacles=[{"id": "rock", "type": "sphere", "center": [0.5, 0, -5], "radius": 1.0}],
    )
    result = plan_mission(m)
    assert not result.certified and "rock" in result.reason


def test_goal_inside_a_cylinder_is_reported_and_a_moving_obstacle_there_is_not():
    m = _mission(
        [
            {"id": "a", "start": {"position": [0, 0, -5]}, "goal": {"position": [10, 0, -5]}},
            {"id": "b", "start": {"position": [0, 6, -5]}, "goal": {"position": [10, 6, -5]}},
        ],
        obstacles=[  # the ball sits on a's goal at t = 0 but moves: where it is at T counts
            {
                "id": "ball",
                "type": "sphere",
                "center": [10, 0, -5],
                "radius": 1.0,
                "velocity": [0, -1, 0],
            },
            {"id": "tower", "type": "cylinder", "center": [10.5, 6], "radius": 1.0},
        ],
    )
    result = plan_mission(m)
    assert not result.certified and result.plan is None
    assert result.reason.startswith("drone b: its goal position is inside obstacle tower")
    assert "0.500 m from its centre" in result.reason


def test_too_short_a_duration_is_reported_not_planned():
    m = _mission(
        [{"id": "a", "start": {"position": [0, 0, -5]}, "goal": {"position": [30, 0, -5]}}],
        duration=3.0,
    )
    result = plan_mission(m)
    assert not result.certified and result.plan is None
    assert "duration" in " ".join(result.hints)


# ------------------------------------------------------------------------ random missions
def random_mission(seed: int):
    rng = np.random.default_rng(seed)
    dims = int(rng.choice([2, 3]))
    n_drones = int(rng.integers(2, 5))
    r = 1.5
    box = 12.0

    def spread(k):  # k points at least 2R apart
        out = []
        while len(out) < k:
            p = rng.uniform(-box, box, size=dims)
            if dims == 3:
                p[2] = rng.uniform(-8, -3)
            if all(np.linalg.norm(p - q) > 2 * r for q in out):
                out.append(p)
        return out

    starts, goals = spread(n_drones), spread(n_drones)
    if rng.random() < 0.05:  # now and then an impossible mission: two goals too close
        goals[1] = goals[0] + 0.5 * r
    pts = starts + goals
    drones = [
        {
            "id": f"u{i}",
            "start": {"position": starts[i].tolist()},
            "goal": {"position": goals[i].tolist()},
        }
        for i in range(n_drones)
    ]
    obstacles = []
    if rng.random() < 0.4:
        c = rng.uniform(-4, 4, size=2)
        if all(min(np.linalg.norm(q[:2] - c) for q in pts) > 2.0 for _ in [0]):
            obstacles.append(
                {"id": "post", "type": "cylinder", "center": c.tolist(), "radius": 1.0}
            )
    duration = "min" if rng.random() < 0.3 else float(rng.uniform(8, 20))
    return _mission(
        drones,
        dims=dims,
        duration=duration,
        planner={"degree": int(rng.integers(6, 10)), "segments": int(rng.integers(1, 3))},
        limits={
            "v_max": float(rng.uniform(2, 5)),
            "a_max": float(rng.uniform(2, 5)),
            "safety_distance": r,
        },
        obstacles=obstacles,
    )


@pytest.mark.parametrize("block", range(10))
def test_random_missions_plan_and_certify_or_report_cleanly(block):
    """200 seeded random small missions (20 per block)."""
    certified = 0
    for seed in range(block * 20, block * 20 + 20):
        mission = random_mission(seed)
        result = plan_mission(mission)
        if result.certified:
            certified += 1
            assert result.plan is not None and result.plan.stats["certified"] is True
            assert_safe(result.plan, mission)
        else:
            assert result.reason, f"seed {seed}: no reason given"
            # never a plan marked certified that the checker rejects
            if result.plan is not None:
                assert not check_plan(result.plan, mission).ok
    assert certified >= 15  # these missions are roomy; most must be solved


def test_min_time_with_moving_start_and_several_segments():
    """Not rest to rest: no closed form, the duration is bracketed by doubling."""
    m = _mission(
        [
            {
                "id": "a",
                "start": {"position": [0, 0, -5], "velocity": [1, 0, 0]},
                "goal": {"position": [15, 0, -5]},
            },
            {
                "id": "b",
                "start": {"position": [15, 1, -5], "velocity": [-1, 0, 0]},
                "goal": {"position": [0, 1, -5]},
            },
        ],
        duration="min",
        planner={"segments": 2},
        obstacles=[{"id": "c", "type": "cylinder", "center": [7, -3], "radius": 1.0}],
    )
    result = plan_mission(m)
    assert result.certified, result.reason
    assert "closed_form_duration" not in result.stats
    assert_safe(result.plan, m)
    np.testing.assert_allclose(result.plan.trajectory("a").velocity(0.0), [1, 0, 0], atol=1e-9)


def test_fit_free_points_recovers_a_trajectory_of_the_basis() -> None:
    """The warm start's least-squares fit (planner/basis.fit_free_points) against its
    definition: points sampled from any trajectory of the basis (free points z, boundary
    terms b_h) give back that z."""
    rng = np.random.default_rng(5)
    for degree, segments in ((5, 1), (6, 2), (8, 3)):
        basis = make_basis(degree, segments)
        z = rng.normal(size=(2, 3, basis.nz))
        b_h = rng.normal(size=(2, 3, 6))
        cps = basis.control_points(z, b_h)  # (2, M, n + 1, 3)
        tau = np.linspace(0.0, 1.0, 4 * segments * (degree + 1))
        seg = np.minimum((tau * segments).astype(int), segments - 1)
        pts = np.stack(
            [
                [
                    bezier.evaluate(cps[i, s], t * segments - s)
                    for s, t in zip(seg, tau, strict=True)
                ]
                for i in range(2)
            ]
        )
        assert np.allclose(fit_free_points(basis, tau, pts, b_h), z, atol=1e-8)
