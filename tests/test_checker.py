"""Tests of the exact plan checker against closed-form geometry and brute force."""

from __future__ import annotations

import math
import time
from math import comb
from typing import Any

import numpy as np
import pytest
from numpy.polynomial import Polynomial

from gcs_bezier import bezier
from gcs_bezier.checker import check_plan, min_of_bezier
from gcs_bezier.checker.minimum import FAN_UP_TO, PRESPLIT_UP_TO, branch_and_bound
from gcs_bezier.checker.separation import squared_norm
from gcs_bezier.checker.structure import _end_states
from gcs_bezier.mission import Mission, parse_mission
from gcs_bezier.plan import BezierSegment, Plan, Trajectory

# ---------------------------------------------------------------------------------------------
# helpers
# ---------------------------------------------------------------------------------------------


def line(p0: Any, p1: Any, t0: float, duration: float, degree: int = 6) -> BezierSegment:
    """Constant-velocity straight segment: evenly spaced control points (linear precision)."""
    p0, p1 = np.asarray(p0, float), np.asarray(p1, float)
    s = np.linspace(0.0, 1.0, degree + 1)[:, None]
    return BezierSegment(t0, duration, p0 + s * (p1 - p0))


def split(seg: BezierSegment, fractions: list[float]) -> list[BezierSegment]:
    """Cut a segment at the given fractions of its duration (exact, eq. 12)."""
    edges = [0.0, *fractions, 1.0]
    n = seg.degree
    return [
        BezierSegment(
            seg.t0 + a * seg.duration,
            (b - a) * seg.duration,
            bezier.interval_matrix(n, a, b) @ seg.control_points,
        )
        for a, b in zip(edges[:-1], edges[1:], strict=True)
    ]


def state(seg: BezierSegment, end: bool) -> dict[str, list[float]]:
    k = -1 if end else 0
    return {
        "position": seg.control_points[k].tolist(),
        "velocity": seg.derivative_points(1)[k].tolist(),
        "acceleration": seg.derivative_points(2)[k].tolist(),
    }


def mission_for(
    trajs: list[Trajectory],
    *,
    dims: int = 3,
    safety: float = 1.0,
    v_max: Any = 100.0,
    a_max: Any = 100.0,
    obstacles: list[dict[str, Any]] | None = None,
    drones: list[dict[str, Any]] | None = None,
) -> Mission:
    """A mission whose drone start/goal states are those of the given trajectories."""
    if drones is None:
        drones = [
            {
                "id": tr.id,
                "start": state(tr.segments[0], False),
                "goal": state(tr.segments[-1], True),
            }
            for tr in trajs
        ]
    return parse_mission(
        {
            "name": "test",
            "dims": dims,
            "planner": {
                "degree": 8,
                "segments": 1,
                "duration": 10.0,
                "cost_derivative": 3,
                "constraints": "hull",
            },
            "limits": {"v_max": v_max, "a_max": a_max, "safety_distance": safety},
            "drones": drones,
            "obstacles": obstacles or [],
        }
    )


def plan_of(trajs: list[Trajectory], dims: int = 3) -> Plan:
    return Plan("test", "ned", dims, trajs, stats={"certified": True, "min_separation": 99.0})


def crossing(d: float) -> tuple[Trajectory, Trajectory]:
    """Two drones on parallel lines, opposite directions, lateral gap ``d``.

    Relative x = (-10 + 2t) - (13 - 2t) = 4t - 23: closest approach ``d`` at t = 5.75 s.
    Drone a has three segments at uneven breaks and degree 7, drone b one segment of degree 5.
    """
    a = Trajectory("a", split(line([-10, 0, 0], [10, 0, 0], 0.0, 10.0, 7), [0.17, 0.61]))
    b = Trajectory("b", [line([13, d, 0], [-7, d, 0], 0.0, 10.0, 5)])
    return a, b


def power_basis(cp: np.ndarray) -> Polynomial:
    n = cp.size - 1
    x = Polynomial([0.0, 1.0])
    return sum(
        (cp[i] * comb(n, i) * x**i * (1 - x) ** (n - i) for i in range(n + 1)), Polynomial([0.0])
    )


# ---------------------------------------------------------------------------------------------
# min_of_bezier
# ---------------------------------------------------------------------------------------------


@pytest.mark.parametrize("n_curves", [40, PRESPLIT_UP_TO + 1])  # pre-split or not
@pytest.mark.parametrize("degree", [1, 2, 5, 8, 16])
def test_min_of_bezier_against_dense_sampling(degree: int, n_curves: int) -> None:
    rng = np.random.default_rng(degree)
    cp = rng.normal(0.0, 5.0, (n_curves, degree + 1))
    tol = 1e-6
    upper, lower, tau = min_of_bezier(cp, tol)
    assert upper.shape == lower.shape == tau.shape == (n_curves,)
    grid = np.linspace(0.0, 1.0, 100_001)
    dense = (cp @ bezier.bernstein(degree, grid).T).min(axis=1)
    assert np.all(upper - lower <= tol + 1e-12)
    assert np.all(lower <= dense + 1e-12)  # a certified lower bound
    assert np.all(upper <= dense + tol)  # dense sampling cannot beat it by more than tol
    # upper is attained at tau
    at = bezier.evaluate(cp[:, :, None], tau)[:, 0]
    assert np.allclose(at, upper, rtol=0, atol=1e-12)
    assert np.all((tau >= 0) & (tau <= 1))


@pytest.mark.parametrize("degree", [3, 6, 10, 14])
def test_min_of_bezier_against_derivative_roots(degree: int) -> None:
    rng = np.random.default_rng(100 + degree)
    cp = rng.uniform(-3.0, 3.0, (25, degree + 1))
    tol = 1e-9
    upper, lower, _ = min_of_bezier(cp, tol)
    for k in range(cp.shape[0]):
        p = power_basis(cp[k])
        crit = [r.real for r in p.deriv().roots() if abs(r.imag) < 1e-7 and 0 <= r.real <= 1]
        exact = min(p(t) for t in [0.0, 1.0, *crit])
        assert lower[k] <= exact + 1e-9
        assert upper[k] >= exact - 1e-9
        assert upper[k] - exact <= tol + 1e-9


def test_min_of_bezier_halving_many_live_pieces_against_derivative_roots() -> None:
    """More live pieces than FAN_UP_TO: the first rounds halve them (eq. 12), later ones fan
    out; the minima still those of the derivative's roots."""
    rng = np.random.default_rng(7)
    cp = rng.uniform(-3.0, 3.0, (FAN_UP_TO + PRESPLIT_UP_TO, 9))
    tol = 1e-9
    upper, lower, _ = min_of_bezier(cp, tol)
    for k in range(0, cp.shape[0], 31):
        p = power_basis(cp[k])
        crit = [r.real for r in p.deriv().roots() if abs(r.imag) < 1e-7 and 0 <= r.real <= 1]
        exact = min(p(t) for t in [0.0, 1.0, *crit])
        assert lower[k] <= exact + 1e-9
        assert exact - 1e-9 <= upper[k] <= exact + tol + 1e-9


def test_min_of_bezier_flat_and_constant_curves() -> None:
    grid = np.linspace(0.0, 1.0, 17)
    b = bezier.bernstein(16, grid)
    flat16 = np.linalg.solve(b, (grid - 0.3) ** 16)  # very flat minimum 0 at tau = 0.3
    cp = np.vstack([np.full(17, 2.5), flat16, -flat16])
    upper, lower, tau = min_of_bezier(cp, 1e-10)
    assert upper[0] == pytest.approx(2.5) and lower[0] == pytest.approx(2.5)
    assert abs(upper[1]) < 1e-9 and lower[1] <= 1e-12
    assert upper[2] == pytest.approx(-(0.7**16), abs=1e-9)
    assert tau[2] == pytest.approx(1.0)


def test_piece_cap_keeps_the_bound_valid() -> None:
    """With a tiny piece budget the gap may exceed tol, but lower stays a true lower bound."""

    rng = np.random.default_rng(11)
    cp = rng.normal(0.0, 5.0, (30, 11))
    res = branch_and_bound(cp, 1e-12, max_pieces=40, max_rounds=4)
    dense = (cp @ bezier.bernstein(10, np.linspace(0.0, 1.0, 100_001)).T).min(axis=1)
    assert np.all(res.lower <= dense + 1e-12)
    assert np.all(res.upper >= dense - 1e-9)
    assert not res.converged.all()  # the budget really was too small
    full = branch_and_bound(cp, 1e-9)
    assert full.converged.all()
    assert np.all(full.upper - full.lower <= 1e-9 + 1e-15)


def test_fast_squared_norm_equals_beziersquared_norm() -> None:
    r = np.random.default_rng(7).normal(size=(30, 9, 3))
    assert np.allclose(squared_norm(r), bezier.squared_norm(r), atol=1e-12)


# ---------------------------------------------------------------------------------------------
# drone-drone separation
# ---------------------------------------------------------------------------------------------


@pytest.mark.parametrize("d", [0.7, 1.25, 3.0, 7.5])
def test_head_on_pair_gap_in_closed_form(d: float) -> None:
    a, b = crossing(d)
    plan = plan_of([a, b])
    report = check_plan(plan, mission_for([a, b], safety=1.3, v_max=2.5, a_max=1.0))
    assert not report.problems
    (pair,) = report.pairs
    assert pair.kind == "drone" and {pair.a, pair.b} == {"a", "b"}
    assert pair.min_distance == pytest.approx(d, abs=1e-6)
    assert pair.lower_bound <= d + 1e-12 and pair.min_distance >= pair.lower_bound
    assert pair.t_min == pytest.approx(5.75, abs=1e-3)
    assert report.min_separation == pair.min_distance
    assert report.min_obstacle_clearance == math.inf
    assert pair.ok is (d >= 1.3)
    assert report.ok is (d >= 1.3)
    last = report.table().splitlines()[-1]
    assert last == "CERTIFIED" if d >= 1.3 else last.startswith("NOT CERTIFIED:")


def test_separation_exactly_at_required_distance_and_just_below() -> None:
    a, b = crossing(2.0)
    ok = check_plan(plan_of([a, b]), mission_for([a, b], safety=2.0))
    assert ok.pairs[0].ok and ok.ok
    short = check_plan(plan_of([a, b]), mission_for([a, b], safety=2.0 + 1e-5))
    assert not short.pairs[0].ok and not short.ok
    assert "closer than the safety distance" in short.table()


def test_checker_ignores_planner_claims() -> None:
    a, b = crossing(0.5)
    plan = plan_of([a, b])
    assert plan.stats["certified"] is True  # the planner's claim, deliberately wrong
    report = check_plan(plan, mission_for([a, b], safety=1.0))
    assert not report.ok and report.min_separation == pytest.approx(0.5, abs=1e-6)


def test_finished_drone_holds_last_position() -> None:
    """Drone a stops at the origin at t = 5; b passes it at t = 8 with a gap of 0.8."""
    a = Trajectory("a", [line([-5, 0, 0], [0, 0, 0], 0.0, 5.0)])
    b = Trajectory("b", [line([-8, 0.8, 0], [2, 0.8, 0], 0.0, 10.0)])
    report = check_plan(plan_of([a, b]), mission_for([a, b], safety=0.5))
    (pair,) = report.pairs
    assert pair.min_distance == pytest.approx(0.8, abs=1e-6)
    assert pair.t_min == pytest.approx(8.0, abs=1e-3)
    assert any("same time" in p for p in report.problems)
    assert not report.ok


def test_many_pairs_table_summarises_the_rest() -> None:
    trajs = [
        Trajectory(f"d{i}", [line([10.0 * i, 0, 0], [10.0 * i, 5, 0], 0.0, 4.0)]) for i in range(8)
    ]
    report = check_plan(plan_of(trajs), mission_for(trajs, safety=2.0))
    assert len(report.pairs) == 28
    assert report.min_separation == pytest.approx(10.0, abs=1e-6)
    text = report.table()
    assert "... 8 more pairs, all ok" in text
    assert text.splitlines()[-1] == "CERTIFIED"


# ---------------------------------------------------------------------------------------------
# obstacles
# ---------------------------------------------------------------------------------------------


def test_static_sphere_and_cylinder_at_known_distance() -> None:
    """Drone on the x axis at z = 0; sphere at (1.3, 4, 3): distance 5; cylinder at (1.3, 4): 4."""
    tr = Trajectory("a", [line([-10, 0, 0], [10, 0, 0], 0.0, 10.0, 8)])
    obstacles = [
        {"id": "ball", "type": "sphere", "center": [1.3, 4.0, 3.0], "radius": 2.0},
        {"id": "post", "type": "cylinder", "center": [1.3, 4.0], "radius": 4.5},
    ]
    report = check_plan(plan_of([tr]), mission_for([tr], obstacles=obstacles))
    by = {p.b: p for p in report.pairs}
    assert by["ball"].kind == "obstacle"
    assert by["ball"].min_distance == pytest.approx(5.0, abs=1e-6)
    assert by["ball"].required == 2.0 and by["ball"].ok
    assert by["ball"].t_min == pytest.approx(5.65, abs=1e-3)
    assert by["post"].min_distance == pytest.approx(4.0, abs=1e-6)  # z ignored: infinite vertical
    assert not by["post"].ok
    assert report.min_obstacle_clearance == pytest.approx(-0.5, abs=1e-6)
    assert report.min_separation == math.inf
    assert not report.ok
    assert "inside an obstacle" in report.table()


def test_moving_obstacle_crossing_the_path() -> None:
    """Drone x = -10 + 2t; obstacle (2, -10 + 2t): relative (2t - 12, 10 - 2t), min sqrt(2) at
    t = 5.5. The obstacle counts from t = 0 even though it appears later."""
    tr = Trajectory("a", [line([-10, 0, 0], [10, 0, 0], 0.0, 10.0, 6)])
    ob = {
        "id": "bus",
        "type": "sphere",
        "center": [2.0, -10.0, 0.0],
        "velocity": [0.0, 2.0, 0.0],
        "radius": 1.0,
        "appear_at": 6.0,
    }
    report = check_plan(plan_of([tr]), mission_for([tr], obstacles=[ob]))
    (pair,) = report.pairs
    assert pair.min_distance == pytest.approx(math.sqrt(2.0), abs=1e-6)
    assert pair.t_min == pytest.approx(5.5, abs=1e-3)
    assert pair.ok and report.ok
    assert report.min_obstacle_clearance == pytest.approx(math.sqrt(2.0) - 1.0, abs=1e-6)
    bigger = check_plan(plan_of([tr]), mission_for([tr], obstacles=[{**ob, "radius": 1.5}]))
    assert not bigger.ok and not bigger.pairs[0].ok


def test_moving_obstacle_with_uneven_breaks_matches_brute_force() -> None:
    seg = BezierSegment(
        0.0,
        9.0,
        np.array(
            [[0, 0, 0], [3, 8, 1], [9, -4, 2], [6, 6, -1], [12, 2, 0], [14, 5, 1], [15, 0, 0]],
            float,
        ),
    )
    tr = Trajectory("a", split(seg, [0.123, 0.5, 0.77]))
    ob = {
        "id": "o",
        "type": "cylinder",
        "center": [20.0, 3.0],
        "velocity": [-1.7, 0.1],
        "radius": 0.5,
    }
    report = check_plan(plan_of([tr]), mission_for([tr], obstacles=[ob]))
    (pair,) = report.pairs
    t = np.linspace(0.0, 9.0, 200_001)
    rel = tr.position(t)[:, :2] - (np.array([20.0, 3.0]) + np.outer(t, [-1.7, 0.1]))
    brute = np.linalg.norm(rel, axis=1).min()
    assert pair.lower_bound <= brute + 1e-12
    assert brute - 1e-6 <= pair.min_distance <= brute + 1e-6


def test_planar_mission() -> None:
    """dims 2: a sphere is a disc; the relative curve is planar."""
    a = Trajectory("a", [line([0, 0], [10, 0], 0.0, 5.0)])
    b = Trajectory("b", [line([10, 3], [0, 3], 0.0, 5.0)])
    disc = {"id": "disc", "type": "sphere", "center": [5.0, -2.5], "radius": 2.0}
    report = check_plan(
        plan_of([a, b], dims=2), mission_for([a, b], dims=2, obstacles=[disc], safety=2.9)
    )
    assert not report.problems
    assert report.min_separation == pytest.approx(3.0, abs=1e-6)
    by = {(p.a, p.b): p for p in report.pairs}
    assert by[("a", "disc")].min_distance == pytest.approx(2.5, abs=1e-6)
    assert by[("b", "disc")].min_distance == pytest.approx(5.5, abs=1e-6)
    assert report.ok


# ---------------------------------------------------------------------------------------------
# velocity and acceleration bounds
# ---------------------------------------------------------------------------------------------


def smoothstep(length: float, duration: float) -> Trajectory:
    """x(t) = L (3 s^2 - 2 s^3), s = t / T, elevated to degree 7: max |v| = 1.5 L / T at
    t = T / 2, max |a| = 6 L / T^2 at both ends; y, z at rest."""
    cp = np.zeros((4, 3))
    cp[:, 0] = length * np.array([0.0, 0.0, 1.0, 1.0])
    cp = bezier.elevation_matrix(3, 4) @ cp
    return Trajectory("s", split(BezierSegment(0.0, duration, cp), [0.4]))


def test_velocity_bound_violated_by_known_speed() -> None:
    tr = smoothstep(10.0, 5.0)  # v max 3.0 at t = 2.5; a max 2.4 at t = 0 and 5
    mission = mission_for([tr], v_max=[2.9, 1.0, 1.0], a_max=[2.4, 1.0, 1.0])
    report = check_plan(plan_of([tr]), mission)
    assert not report.problems
    b = {(x.quantity, x.axis): x for x in report.bounds}
    assert len(report.bounds) == 6
    assert b["velocity", 0].max_abs == pytest.approx(3.0, abs=1e-6)
    assert b["velocity", 0].t_max == pytest.approx(2.5, abs=1e-3)
    assert not b["velocity", 0].ok
    assert b["acceleration", 0].max_abs == pytest.approx(2.4, abs=1e-6)
    assert b["acceleration", 0].ok  # exactly at the limit is allowed
    assert b["velocity", 1].max_abs == pytest.approx(0.0, abs=1e-12) and b["velocity", 1].ok
    assert not report.ok
    assert "bound(s) exceeded" in report.table().splitlines()[-1]
    relaxed = check_plan(plan_of([tr]), mission_for([tr], v_max=3.0, a_max=2.4))
    assert relaxed.ok, relaxed.table()
    tight = check_plan(plan_of([tr]), mission_for([tr], v_max=3.0, a_max=2.4 * (1 - 1e-7)))
    assert not tight.ok


def test_straight_line_speed_per_axis() -> None:
    tr = Trajectory("a", [line([0, 0, 0], [20, 10, 0], 0.0, 4.0)])  # v = (5, 2.5, 0)
    report = check_plan(plan_of([tr]), mission_for([tr], v_max=[4.0, 10.0, 10.0]))
    vel = {x.axis: x for x in report.bounds if x.quantity == "velocity"}
    assert vel[0].max_abs == pytest.approx(5.0, abs=1e-9) and not vel[0].ok
    assert vel[1].max_abs == pytest.approx(2.5, abs=1e-9) and vel[1].ok
    assert not report.ok


# ---------------------------------------------------------------------------------------------
# structure, boundary conditions, continuity
# ---------------------------------------------------------------------------------------------


def test_broken_boundary_conditions_are_problems() -> None:
    tr = smoothstep(10.0, 5.0)
    drones = [
        {"id": "s", "start": state(tr.segments[0], False), "goal": state(tr.segments[-1], True)}
    ]
    drones[0]["start"]["position"] = [0.0, 0.001, 0.0]
    drones[0]["goal"]["velocity"] = [0.5, 0.0, 0.0]
    report = check_plan(plan_of([tr]), mission_for([tr], drones=drones))
    assert any("start position" in p for p in report.problems)
    assert any("goal velocity" in p for p in report.problems)
    assert not any("acceleration" in p for p in report.problems)
    assert not report.ok
    assert "problem(s)" in report.table().splitlines()[-1]
    # within bc_tol it is fine
    drones[0]["start"]["position"] = [0.0, 1e-7, 0.0]
    drones[0]["goal"]["velocity"] = [0.0, 0.0, 0.0]
    assert check_plan(plan_of([tr]), mission_for([tr], drones=drones)).ok


@pytest.mark.parametrize("degree", [1, 2, 3, 6, 8])
def test_end_states_are_the_ends_of_the_derivative_curves(degree: int) -> None:
    """Eq. 21's differences of the end control points, against the derivative curves' own
    end points (``bezier.derivative``) at both ends; zero acceleration for a line."""
    rng = np.random.default_rng(degree)
    cp, duration = rng.uniform(-3.0, 3.0, (degree + 1, 3)), float(rng.uniform(0.5, 4.0))
    for at_end in (False, True):
        idx = -1 if at_end else 0
        want = [cp[idx], *(bezier.derivative(cp, k, duration)[idx] for k in (1, 2) if k <= degree)]
        want += [np.zeros(3)] * (3 - len(want))
        for got, w in zip(_end_states(cp, duration, at_end), want, strict=True):
            np.testing.assert_allclose(got, w, rtol=1e-12, atol=1e-12)


def test_c2_discontinuous_join_is_a_problem() -> None:
    tr = smoothstep(10.0, 5.0)
    first, second = tr.segments
    cp = second.control_points.copy()
    cp[2, 1] += 0.05  # moves y_2 only: position and velocity still join, acceleration jumps
    bad = Trajectory("s", [first, BezierSegment(second.t0, second.duration, cp)])
    mission = mission_for([tr])
    report = check_plan(plan_of([bad]), mission)
    assert any("acceleration jumps" in p for p in report.problems)
    assert not any("position jumps" in p or "velocity jumps" in p for p in report.problems)
    assert not report.ok
    assert check_plan(plan_of([tr]), mission).ok


def test_segments_not_back_to_back_and_late_start() -> None:
    a = Trajectory(
        "a", [line([0, 0, 0], [1, 0, 0], 0.0, 1.0), line([1, 0, 0], [2, 0, 0], 1.1, 0.9)]
    )
    b = Trajectory("b", [line([0, 5, 0], [2, 5, 0], 0.2, 1.8)])
    mission = mission_for([a, b], v_max=10.0)
    report = check_plan(plan_of([a, b]), mission)
    assert any("not back to back" in p for p in report.problems)
    assert any("not 0" in p for p in report.problems)
    assert not report.ok


def test_missing_extra_and_wrong_dims() -> None:
    a, b = crossing(3.0)
    mission = mission_for([a, b])
    missing = check_plan(plan_of([a]), mission)
    assert any("b" in p and "missing" in p for p in missing.problems)
    assert not missing.ok
    c = Trajectory("c", [line([50, 50, 0], [60, 50, 0], 0.0, 10.0)])
    extra = check_plan(plan_of([a, b, c]), mission)
    assert any("c" in p and "not in the mission" in p for p in extra.problems)
    assert len(extra.pairs) == 3  # the extra drone is still checked for separation
    twice = check_plan(plan_of([a, b, b]), mission)
    assert any("appears 2 times" in p for p in twice.problems)
    flat = Trajectory("a", [BezierSegment(0.0, 10.0, a.segments[0].control_points[:, :2])])
    dims = check_plan(Plan("test", "ned", 2, [flat, b]), mission)
    assert any("plan dims 2" in p for p in dims.problems)
    assert any("control points shape" in p for p in dims.problems)
    assert not dims.ok
    assert check_plan(plan_of([a, b]), mission).ok


def test_table_lists_bounds_and_problems_then_verdict() -> None:
    a, b = crossing(0.5)
    report = check_plan(plan_of([a]), mission_for([a, b], safety=1.0, v_max=1.0))
    text = report.table()
    assert "Bounds" in text and "velocity" in text and "acceleration" in text
    assert "Problems (1):" in text and "missing from the plan" in text
    assert text.splitlines()[-1].startswith("NOT CERTIFIED: ")


# ---------------------------------------------------------------------------------------------
# performance
# ---------------------------------------------------------------------------------------------


def random_fleet(n_drones: int, degree: int, segments: int, seed: int = 0) -> list[Trajectory]:
    rng = np.random.default_rng(seed)
    trajs = []
    for i in range(n_drones):
        p0, p1 = rng.uniform(-100, 100, 3), rng.uniform(-100, 100, 3)
        k = segments * degree + 1
        cps = np.linspace(p0, p1, k) + rng.normal(0, 3, (k, 3))
        segs = [
            BezierSegment(5.0 * k, 5.0, cps[k * degree : (k + 1) * degree + 1])
            for k in range(segments)
        ]
        trajs.append(Trajectory(f"d{i}", segs))
    return trajs


def test_fifty_drones_check_fast() -> None:
    trajs = random_fleet(50, 8, 4)
    mission = mission_for(trajs, v_max=1e3, a_max=1e3)
    plan = plan_of(trajs)
    check_plan(plan, mission)  # warm the matrix caches
    start = time.perf_counter()
    report = check_plan(plan, mission)
    elapsed = time.perf_counter() - start
    assert len(report.pairs) == 1225
    assert all(p.min_distance - p.lower_bound <= 1e-6 + 1e-12 for p in report.pairs)
    assert elapsed < 2.0  # typically a few tens of milliseconds
    # spot-check the closest pair by brute force
    worst = min(report.pairs, key=lambda p: p.min_distance)
    t = np.linspace(0.0, plan.t_end, 200_001)
    ta, tb = plan.trajectory(worst.a), plan.trajectory(worst.b)
    brute = np.linalg.norm(ta.position(t) - tb.position(t), axis=1).min()
    assert abs(brute - worst.min_distance) <= 1e-6


def test_batched_pairs_give_the_same_result(monkeypatch: pytest.MonkeyPatch) -> None:
    from gcs_bezier.checker import separation

    trajs = random_fleet(9, 6, 3, seed=4)
    mission = mission_for(trajs, v_max=1e3, a_max=1e3)
    whole = check_plan(plan_of(trajs), mission)
    monkeypatch.setattr(separation, "BATCH_CURVES", 7)  # 2 pairs (3 intervals each) per batch
    batched = check_plan(plan_of(trajs), mission)
    assert [(p.a, p.b) for p in whole.pairs] == [(p.a, p.b) for p in batched.pairs]
    assert np.allclose(
        [p.min_distance for p in whole.pairs], [p.min_distance for p in batched.pairs], atol=1e-6
    )


def test_plan_file_with_duplicate_ids_or_bad_stats_is_a_format_error():
    from gcs_bezier.plan import Plan, PlanFormatError

    seg = {"t0": 0.0, "duration": 1.0, "control_points": [[0, 0], [1, 1]]}
    base = {"version": 1, "dims": 2, "drones": [{"id": "a", "segments": [seg]}]}
    Plan.from_dict(base)
    with pytest.raises(PlanFormatError, match="twice"):
        Plan.from_dict({**base, "drones": base["drones"] * 2})
    with pytest.raises(PlanFormatError, match="stats"):
        Plan.from_dict({**base, "stats": [1, 2]})
