"""The baselines of ``planner.method`` (nlp, grid:DT, ipopt): each plan through the exact
checker, nlp against ours, a gridded plan's violation between samples, exact gradients."""

from __future__ import annotations

import sys

import numpy as np
import pytest
from scipy.optimize import approx_fprime

from gcs_bezier import bezier
from gcs_bezier.mission import MissionError, parse_mission
from gcs_bezier.planner.baselines import common, grid, nlp
from gcs_bezier.planner.baselines import ipopt as ipopt_baseline
from gcs_bezier.planner.fleet import plan_mission

R = 2.0


def crossing(method: str = "qp", **planner) -> dict:
    """Two drones whose straight paths cross at the same instant (R = 2 m)."""
    return {
        "name": "crossing",
        "frame": "ned",
        "dims": 2,
        "planner": {"degree": 8, "segments": 1, "duration": 10.0, "method": method, **planner},
        "limits": {"v_max": 4.0, "a_max": 4.0, "safety_distance": R},
        "drones": [
            {"id": "a", "start": {"position": [0.0, 0.0]}, "goal": {"position": [12.0, 6.0]}},
            {"id": "b", "start": {"position": [0.0, 6.0]}, "goal": {"position": [12.0, 0.0]}},
        ],
    }


def swap(method: str) -> dict:
    """Built for a gridded plan to fail: two drones swap places 0.5 m apart in 3 s and meet
    at t = 1.5 s, half way between the instants of grid:1 (0, 1, 2, 3 s), where the straight
    lines are still 5.8 m apart."""
    return {
        "name": "swap",
        "frame": "ned",
        "dims": 2,
        "planner": {"degree": 8, "segments": 1, "duration": 3.0, "method": method},
        "limits": {"v_max": 10.0, "a_max": 20.0, "safety_distance": R},
        "drones": [
            {"id": "a", "start": {"position": [0.0, 0.0]}, "goal": {"position": [10.0, 0.0]}},
            {"id": "b", "start": {"position": [10.0, 0.5]}, "goal": {"position": [0.0, 0.5]}},
        ],
    }


def rich() -> dict:
    """3-D, two segments, a moving sphere, a cylinder and a geofence: every kind of row."""
    return {
        "name": "rich",
        "frame": "ned",
        "dims": 3,
        "planner": {"degree": 7, "segments": 2, "duration": 12.0, "method": "nlp"},
        "limits": {"v_max": [3.0, 3.0, 2.0], "a_max": [3.0, 3.0, 2.0], "safety_distance": R},
        "geofence": {"min": [-5.0, -8.0, -12.0], "max": [20.0, 8.0, 0.0]},
        "drones": [
            {"id": "a", "start": {"position": [0, 0, -5]}, "goal": {"position": [15, 2, -6]}},
            {"id": "b", "start": {"position": [0, 3, -5]}, "goal": {"position": [15, -2, -4]}},
            {"id": "c", "start": {"position": [15, 0, -5]}, "goal": {"position": [0, 0, -5]}},
        ],
        "obstacles": [
            {"id": "pole", "type": "cylinder", "center": [7.0, 5.0], "radius": 1.0},
            {
                "id": "ball",
                "type": "sphere",
                "center": [7.0, -6.0, -5.0],
                "velocity": [0.0, 1.0, 0.0],
                "radius": 1.0,
            },
        ],
    }


def plan(data: dict):
    return plan_mission(parse_mission(data))


def sample_distances(result, times) -> np.ndarray:
    pa = result.plan.trajectory("a").position(times)
    pb = result.plan.trajectory("b").position(times)
    return np.linalg.norm(pa - pb, axis=1)


# --------------------------------------------------------------------------------------------
# planner.method in the mission file
# --------------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "text, kind, dt",
    [("qp", "qp", None), ("nlp", "nlp", None), ("grid:1", "grid", 1.0),
     ("grid:0.25", "grid", 0.25), ("ipopt", "ipopt", 1.0), (" ipopt:2 ", "ipopt", 2.0)],
)  # fmt: skip
def test_method_parsed(text, kind, dt):
    cfg = parse_mission(crossing(text)).planner
    assert (cfg.method_kind, cfg.method_dt) == (kind, dt)


def test_method_defaults_to_qp():
    data = crossing()
    del data["planner"]["method"]
    assert parse_mission(data).planner.method_kind == "qp"


@pytest.mark.parametrize(
    "text, fragment",
    [
        ("grid", "grid needs a sampling period: write grid:DT"),
        ("grid:", "grid needs a sampling period"),
        ("grid:-1", "DT must be a number of seconds > 0"),
        ("grid:abc", "DT must be a number of seconds > 0"),
        ("grid:nan", "DT must be a number of seconds > 0"),
        ("nlp:2", "'nlp' takes no parameter"),
        ("nlq", "did you mean 'nlp'?"),
        ("grid:30", "leaves no instant inside the duration 10 s"),
    ],
)
def test_method_rejected(text, fragment):
    with pytest.raises(MissionError) as info:
        parse_mission(crossing(text))
    assert "planner" in str(info.value) and fragment in str(info.value)


def test_baselines_refuse_minimum_time():
    with pytest.raises(MissionError, match="plans at a fixed duration only"):
        parse_mission(crossing("nlp", duration="min"))
    # a mission changed after validation is refused by the planner, not planned
    m = parse_mission(crossing("nlp"))
    m = m.model_copy(update={"planner": m.planner.model_copy(update={"duration": "min"})})
    result = plan_mission(m)
    assert result.plan is None and not result.certified
    assert "fixed duration only" in result.reason


# --------------------------------------------------------------------------------------------
# each baseline on a small case, through the exact checker
# --------------------------------------------------------------------------------------------


def test_nlp_certified_and_cost_near_ours():
    ours, theirs = plan(crossing("qp")), plan(crossing("nlp"))
    assert ours.certified and theirs.certified, theirs.reason
    assert theirs.stats["method"] == "nlp" and ours.stats["method"] == "qp"
    assert theirs.report is not None and theirs.report.ok
    assert theirs.report.min_separation >= R
    assert theirs.stats["converged"]
    assert abs(theirs.stats["cost"] - ours.stats["cost"]) <= 0.03 * ours.stats["cost"]
    # the plan's cost is eq. (26) of its control points
    cps = np.stack([t.segments[0].control_points[None] for t in theirs.plan.trajectories])
    from gcs_bezier.planner.basis import cost_value, make_basis

    assert cost_value(make_basis(8, 1), 3, cps) == pytest.approx(theirs.stats["cost"], rel=1e-6)


def test_grid_plan_checked_on_crossing():
    result = plan(crossing("grid:1"))
    assert result.report is not None and result.stats["certified"] == result.report.ok
    assert result.stats["method"] == "grid:1" and result.stats["sample_period_s"] == 1.0
    # at the instants it was given, the plan keeps R
    assert sample_distances(result, np.arange(11.0)).min() >= R - 1e-6


def test_grid_breaks_separation_between_samples():
    """The checker finds how far a grid:1 plan goes inside R between its instants, while a
    finer grid, nlp and ours keep R on the same mission."""
    result = plan(swap("grid:1"))
    assert result.plan is not None and not result.certified
    assert "exact checker rejected" in result.reason
    worst = min(result.report.pairs, key=lambda p: p.min_distance)
    assert worst.min_distance < R and not worst.ok
    assert result.stats["separation_violation"] == pytest.approx(R - worst.min_distance, abs=1e-6)
    assert result.stats["separation_violation"] > 0.5
    assert 1.0 < worst.t_min < 2.0  # between two instants
    assert sample_distances(result, np.arange(4.0)).min() >= R - 1e-6  # kept at the instants
    for method in ("qp", "nlp"):
        assert plan(swap(method)).certified, method


@pytest.fixture
def casadi():
    return pytest.importorskip(
        "casadi", reason="planner.method ipopt needs casadi: pip install 'gcs-bezier[bench]'"
    )


def test_ipopt_plan_checked(casadi):
    result = plan(crossing("ipopt:1"))
    assert result.report is not None and result.stats["certified"] == result.report.ok
    assert result.stats["converged"], result.stats["solver_status"]
    assert sample_distances(result, np.arange(11.0)).min() >= R - 1e-6
    ours = plan(crossing("qp"))
    assert abs(result.stats["cost"] - ours.stats["cost"]) <= 0.05 * ours.stats["cost"]


def test_ipopt_gridded_breaks_separation_between_samples(casadi):
    result = plan(swap("ipopt"))  # ipopt alone: instants 1 s apart
    assert result.plan is not None and not result.certified
    assert result.report.min_separation < R
    assert result.stats["separation_violation"] > 0.5


def test_ipopt_without_casadi_says_how_to_get_it(monkeypatch):
    monkeypatch.setitem(sys.modules, "casadi", None)  # import casadi raises ImportError
    result = plan(crossing("ipopt"))
    assert result.plan is None and not result.certified
    assert result.reason == ipopt_baseline.MISSING
    assert "pip install 'gcs-bezier[bench]'" in result.reason


# --------------------------------------------------------------------------------------------
# exact gradients and what the rows mean
# --------------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def rich_setup():
    setup = common.prepare(parse_mission(rich()), None, None)
    assert isinstance(setup, common.Setup)
    return setup


def _numeric_jacobian(fun, z: np.ndarray, step: float = 1e-6) -> np.ndarray:
    cols = []
    for k in range(len(z)):
        e = np.zeros_like(z)
        e[k] = step
        cols.append((fun(z + e) - fun(z - e)) / (2 * step))
    return np.stack(cols, axis=1)


@pytest.mark.parametrize("which", ["nlp", "grid"])
def test_separation_jacobian_matches_finite_differences(rich_setup, which):
    s = rich_setup
    quad = nlp.separation_rows(s) if which == "nlp" else grid.separation_rows(s, 1.0)
    pairs = common.Pairs.of(s.problem)
    assert (~pairs.pair).sum() == 2 * 3  # both obstacles for every drone
    z = s.straight_lines() + np.random.default_rng(1).normal(scale=0.5, size=s.n_var)
    jac = quad.jacobian(s, pairs, z)
    num = _numeric_jacobian(lambda x: quad.values(s, pairs, x), z)
    assert jac.shape == num.shape == (quad.size(pairs), s.n_var)
    assert np.abs(jac).max() > 0.1
    np.testing.assert_allclose(jac, num, rtol=1e-5, atol=1e-6 * np.abs(num).max())


def test_cost_gradient_matches_check_grad(rich_setup):
    from scipy.optimize import check_grad

    s = rich_setup
    z = s.straight_lines() + np.random.default_rng(2).normal(size=s.n_var)
    err = check_grad(lambda x: s.scaled_cost(x)[0], lambda x: s.scaled_cost(x)[1], z)
    assert err < 1e-5 * np.linalg.norm(s.scaled_cost(z)[1])
    # the straight lines are the cost's minimiser: zero gradient there
    assert np.abs(s.scaled_cost(s.straight_lines())[1]).max() < 1e-8


def test_linear_rows_are_their_jacobian(rich_setup):
    s = rich_setup
    g_mat, g_rhs, _ = common.stack_linear(s, nlp.bound_rows(s))
    z = s.straight_lines() + np.random.default_rng(3).normal(size=s.n_var)
    num = approx_fprime(z, lambda x: g_mat @ x - g_rhs, 1e-6)
    np.testing.assert_allclose(num, g_mat, atol=1e-5)


def test_grid_rows_are_squared_distances_at_the_instants(rich_setup):
    s = rich_setup
    quad = grid.separation_rows(s, 1.0)
    pairs = common.Pairs.of(s.problem)
    z = s.straight_lines() + np.random.default_rng(4).normal(size=s.n_var)
    cps = s.control_points(z)
    seg, sigma = grid.samples(s, 1.0)
    assert len(seg) == 13 and len(quad.seg) == 11  # 0 and T are fixed: left out
    seg, sigma = seg[1:-1], sigma[1:-1]
    pa = bezier.evaluate(cps[0, seg], sigma)  # drone a at the instants, (K, d)
    pb = bezier.evaluate(cps[1, seg], sigma)
    req = pairs.required[0]
    got = quad.values(s, pairs, z).reshape(len(pairs.a), -1)[0] * req**2 + req**2
    np.testing.assert_allclose(got, np.sum((pa - pb) ** 2, axis=1), rtol=1e-10)


def test_nlp_rows_bound_the_squared_distance_from_below(rich_setup):
    """The subdivided control points of ||r||^2 (eq. 12, 23, 25) never exceed the curve on
    their segment, and come close to its minimum."""
    s = rich_setup
    quad = nlp.separation_rows(s)
    pairs = common.Pairs.of(s.problem)
    z = s.straight_lines() + np.random.default_rng(5).normal(size=s.n_var)
    req2 = pairs.required[:, None] ** 2
    rows = quad.values(s, pairs, z).reshape(len(pairs.a), -1) * req2 + req2  # (G, Q)
    bodies = np.concatenate([s.control_points(z), s.obstacle_points])
    rel = (bodies[pairs.a] - bodies[pairs.b]) * pairs.mask[:, None, None, :]  # (G, M, n+1, d)
    taus = np.linspace(0.0, 1.0, 401)
    exact = np.sum(bezier.evaluate(rel, taus[:, None, None]) ** 2, axis=-1).min(axis=0)  # (G, M)
    for seg in range(s.problem.basis.segments):
        low = rows[:, quad.seg == seg].min(axis=1)
        assert np.all(low <= exact[:, seg] + 1e-9)
        assert np.all(low >= exact[:, seg] - 0.02 * (1.0 + exact[:, seg]))
