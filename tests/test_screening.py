"""Pair screening (planner/screening.py) against brute-force pair loops, and the planner with
the screen against the planner that looks at every pair: the same rows, the same plans."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from gcs_bezier import boxes
from gcs_bezier.boxes import close_box_pairs, point_boxes
from gcs_bezier.mission import load_mission
from gcs_bezier.planner import fleet, scp
from gcs_bezier.planner.fleet import build_problem, plan_mission
from gcs_bezier.planner.scp import FleetQP, _canonical_csc
from gcs_bezier.planner.screening import close_segment_pairs, pair_index, segment_boxes

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"


def brute_gap(lo_a, hi_a, lo_b, hi_b) -> float:
    """Euclidean gap between two boxes, one axis at a time."""
    total = 0.0
    for la, ha, lb, hb in zip(lo_a, hi_a, lo_b, hi_b, strict=True):
        sep = max(la - hb, lb - ha, 0.0)
        total += sep * sep
    return total**0.5


def random_polygons(rng, n, m, dims, spread, k=9):
    """Control polygons ``(n, m, k, dims)``: drones along random lines, bent at random, some
    standing still, some on top of each other."""
    base = rng.uniform(-spread, spread, size=(n, 1, 1, dims))
    step = rng.normal(size=(n, 1, 1, dims)) * rng.uniform(0, 3, size=(n, 1, 1, 1))
    t = np.arange(m * k).reshape(1, m, k, 1) / k
    cps = base + step * t + rng.normal(scale=0.5, size=(n, m, k, dims))
    cps[rng.random(n) < 0.1] = cps[0]  # coincident drones
    still = rng.random(n) < 0.1
    cps[still] = base[still]  # point boxes
    return cps


@pytest.mark.parametrize("sweep", [True, False])
@pytest.mark.parametrize("seed", range(8))
def test_screen_keeps_every_pair_of_boxes_within_reach(monkeypatch, seed, sweep):
    """Never drops a (pair, segment) whose box gap is within the reach, against a loop over all
    pairs; and keeps nothing that is clearly farther. Both ways: sort and sweep, pair by pair."""
    monkeypatch.setattr(boxes, "SWEEP_FROM", 0 if sweep else 10**9)
    rng = np.random.default_rng(seed)
    n, m, dims = int(rng.integers(2, 70)), int(rng.integers(1, 4)), int(rng.integers(2, 4))
    cps = random_polygons(rng, n, m, dims, spread=float(rng.uniform(2, 30)))
    reach = float(rng.uniform(0.5, 4.0))
    lo, hi = segment_boxes(cps)
    a, b, seg = close_segment_pairs(lo, hi, reach)
    got = set(zip(a.tolist(), b.tolist(), seg.tolist(), strict=True))
    assert len(got) == len(a)  # no pair twice
    assert np.all(a < b)
    for s in range(m):
        for i in range(n):
            for j in range(i + 1, n):
                box_i = (cps[i, s].min(axis=0), cps[i, s].max(axis=0))
                box_j = (cps[j, s].min(axis=0), cps[j, s].max(axis=0))
                gap = brute_gap(*box_i, *box_j)
                if gap <= reach:
                    assert (i, j, s) in got, (i, j, s, gap)
                elif gap > reach + 1e-6:
                    assert (i, j, s) not in got, (i, j, s, gap)


@pytest.mark.parametrize("sweep", [True, False])
def test_screen_on_touching_and_sorted_boxes(monkeypatch, sweep):
    """Boxes exactly ``reach`` apart stay; pairs come sorted by (i, j)."""
    monkeypatch.setattr(boxes, "SWEEP_FROM", 0 if sweep else 10**9)
    lo = np.array([[0.0, 0.0], [3.0, 0.0], [6.0, 0.0], [0.0, 3.0], [0.0, 0.0]])
    hi = lo + 1.0
    a, b = close_box_pairs(lo, hi, 2.0)
    assert list(zip(a.tolist(), b.tolist(), strict=True)) == [(0, 1), (0, 3), (0, 4), (1, 2)] + [
        (1, 4),
        (3, 4),
    ]
    a, b = close_box_pairs(lo[:1], hi[:1], 2.0)
    assert len(a) == len(b) == 0


def test_pair_index_is_the_triu_order():
    n = 17
    ia, ib = np.triu_indices(n, 1)
    np.testing.assert_array_equal(pair_index(ia, ib, n), np.arange(len(ia)))


@pytest.mark.parametrize("n", [0, 1, 2, 5, boxes.KEPT_PAIRS, boxes.KEPT_PAIRS + 1, 100])
def test_pair_indices_are_triu_indices_and_the_kept_ones_read_only(n):
    a, b = boxes.pair_indices(n)
    ta, tb = np.triu_indices(n, 1)
    np.testing.assert_array_equal(a, ta)
    np.testing.assert_array_equal(b, tb)
    if n <= boxes.KEPT_PAIRS:
        assert boxes.pair_indices(n)[0] is a  # the same arrays every time
        with pytest.raises(ValueError):
            a[...] = 0


def exhaustive_candidates(qp: FleetQP, cps: np.ndarray) -> np.ndarray:
    """Every base item: the planner before pair screening."""
    it = qp.items
    return np.arange(len(it.group_a) * it.segments * len(it.pieces))


@pytest.fixture
def screen_all(monkeypatch):
    """Pair screening on every fleet, however small (not only from ``SCREEN_FROM`` items)."""
    monkeypatch.setattr(scp, "SCREEN_FROM", 0)


def screened_mission(name: str, segments: int | None = None):
    mission = load_mission(EXAMPLES / f"{name}.yaml")
    if segments is not None:
        mission = mission.model_copy(deep=True)
        mission.planner.segments = segments
    return mission


@pytest.mark.parametrize(
    "name,segments", [("swap16", 2), ("paper_ex1_two_drones", 3), ("swap50", None)]
)
def test_candidates_hold_every_item_near_an_iterate(screen_all, name, segments):
    """On iterates around the straight lines and on random control polygons, every base item
    that ``_near`` (the exact pruning test, on every pair) keeps is among the candidates."""
    problem = build_problem(screened_mission(name, segments))
    qp = FleetQP(problem)
    rng = np.random.default_rng(3)
    duration = 20.0
    z0 = qp.unconstrained(duration)
    every = exhaustive_candidates(qp, qp.control_points(z0, duration))
    it = qp.items
    shape = (problem.n_drones, problem.basis.segments, problem.dims)
    iterates = [
        qp.control_points(z0 + rng.normal(scale=s, size=z0.shape), duration) for s in (0, 2)
    ]
    iterates += [
        random_polygons(rng, *shape, spread, k=problem.basis.degree + 1) for spread in (3, 10, 20)
    ]
    for cps in iterates:
        rel = qp.relative_points(
            cps, duration, it.base_group(every), it.base_seg(every), it.base_piece(every)
        )
        near = every[qp._near(rel, it.base_group(every))]
        cand = qp._candidates(cps)
        assert np.all(np.diff(cand) > 0)
        assert np.isin(near, cand).all(), np.setdiff1d(near, cand)[:5]


@pytest.mark.parametrize(
    "name,segments,solver",
    [
        ("paper_ex1_two_drones", None, "auto"),
        ("paper_ex2_five_drones", 2, "auto"),
        ("swap16", 3, "auto"),
        ("swap16", None, "piqp"),
        ("swap50", None, "auto"),
    ],
)
def test_plans_with_the_screen_are_those_without(screen_all, monkeypatch, name, segments, solver):
    """The screen only leaves out items the exact test would prune: the plan is the same, to
    the last bit, as the one of the planner that tests every pair."""
    mission = screened_mission(name, segments)
    screened = plan_mission(mission, solver=solver)
    monkeypatch.setattr(FleetQP, "_candidates", exhaustive_candidates)
    every = plan_mission(mission, solver=solver)
    assert screened.certified and every.certified
    assert screened.plan is not None and every.plan is not None
    for ta, tb in zip(screened.plan.trajectories, every.plan.trajectories, strict=True):
        for sa, sb in zip(ta.segments, tb.segments, strict=True):
            np.testing.assert_array_equal(sa.control_points, sb.control_points)


def test_sparse_rows_and_cost_are_the_dense_ones():
    """What the sparse solvers get, built sparse, is what they got from the dense matrices."""
    problem = build_problem(screened_mission("swap16", 2))
    qp = FleetQP(problem, solver="piqp")
    duration = 20.0
    qp.z = qp.unconstrained(duration)
    qp._start_items(qp.control_points(qp.z, duration), duration)
    rowset = qp._rows(duration, with_bounds=True)
    idx = np.sort(np.random.default_rng(0).choice(rowset.lower.size, 300, replace=False))
    idx = np.concatenate([idx, [rowset.lower.size - 1]])  # and the slack row
    dense, lo_d, up_d = rowset.dense(idx)
    sparse, lo_s, up_s = rowset.sparse(idx)
    np.testing.assert_array_equal(sparse.toarray(), dense)
    np.testing.assert_array_equal(lo_s, lo_d)
    np.testing.assert_array_equal(up_s, up_d)
    for a, b in ((_canonical_csc(sparse), _canonical_csc(dense)),):
        for attr in ("data", "indices", "indptr"):
            np.testing.assert_array_equal(getattr(a, attr), getattr(b, attr))
    h_dense, q_dense = qp._qp_cost(duration, 3.0)
    h_sparse, q_sparse = qp._qp_cost(duration, 3.0, sparse=True)
    np.testing.assert_array_equal(h_sparse.toarray(), np.triu(h_dense))  # the upper triangle
    np.testing.assert_array_equal(q_sparse, q_dense)


@pytest.mark.parametrize("seed", range(5))
def test_closest_pair_within_is_the_first_pair_of_a_loop(seed):
    """The precheck's close start/goal pair is the one a loop over all pairs finds first."""
    rng = np.random.default_rng(seed)
    pos = rng.uniform(-6, 6, size=(int(rng.integers(1, 60)), 3))
    pos[rng.random(len(pos)) < 0.1] = pos[0]
    r = 1.5
    expected = None
    for i in range(len(pos)):
        for j in range(i + 1, len(pos)):
            dist = float(np.linalg.norm(pos[i] - pos[j]))
            if expected is None and dist < r:
                expected = (i, j, dist)
    assert fleet._closest_pair_within(pos, r) == expected


def test_sorted_difference_is_setdiff1d():
    """The idle items of an iteration: candidates not active yet."""
    rng = np.random.default_rng(1)
    for _ in range(300):
        a = np.unique(rng.integers(0, 50, int(rng.integers(0, 40))))
        b = np.unique(rng.integers(0, 50, int(rng.integers(0, 40))))
        np.testing.assert_array_equal(
            scp._sorted_difference(a, b), np.setdiff1d(a, b, assume_unique=True)
        )


def test_counting_close_boxes_matches_listing_them_and_caps_its_work(monkeypatch) -> None:
    rng = np.random.default_rng(7)
    lo = rng.uniform(-50.0, 50.0, (300, 3))
    hi = lo + rng.uniform(0.0, 8.0, (300, 3))
    exact = len(close_box_pairs(lo, hi, 2.0)[0])
    assert 0 < exact < 300 * 299 // 2
    assert boxes.count_close_box_pairs(lo, hi, 2.0) == exact
    monkeypatch.setattr(boxes, "MAX_COUNTED", 10)  # more candidates than that: a bound
    bound = boxes.count_close_box_pairs(lo, hi, 2.0)
    assert bound > 10 and bound >= exact


def test_point_boxes_are_the_minimum_and_maximum_over_the_points() -> None:
    """The box of each set of points is, number for number, ``min`` and ``max`` over the
    points' axis, whatever the leading axes."""
    rng = np.random.default_rng(11)
    for shape in [(1, 3), (7, 9, 3), (4, 5, 2, 3), (6, 1, 2)]:
        pts = rng.normal(size=shape)
        lo, hi = point_boxes(pts)
        assert np.array_equal(lo, pts.min(axis=-2)) and np.array_equal(hi, pts.max(axis=-2))
        assert lo.shape == pts.shape[:-2] + pts.shape[-1:]
