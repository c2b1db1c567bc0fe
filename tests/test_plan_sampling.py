"""Sampling a fleet's trajectories together (``plan.fleet_positions``) against its definition,
each trajectory's own :meth:`Trajectory.position`: shared and differing segment times, pieces
of several degrees, instants before the start and after the end."""

from __future__ import annotations

import numpy as np

from gcs_bezier.plan import BezierSegment, Trajectory, fleet_positions


def _trajectory(
    rng: np.random.Generator, name: str, breaks: list[float], degrees: list[int]
) -> Trajectory:
    segs = [
        BezierSegment(t0, t1 - t0, rng.uniform(-5.0, 5.0, (n + 1, 3)))
        for t0, t1, n in zip(breaks[:-1], breaks[1:], degrees, strict=True)
    ]
    return Trajectory(name, segs)


def test_fleet_positions_are_each_trajectorys_positions() -> None:
    rng = np.random.default_rng(7)
    shared = [0.0, 1.5, 4.0, 6.0]
    trs = [_trajectory(rng, f"s{i}", shared, [6, 6, 6]) for i in range(5)]
    trs += [_trajectory(rng, "other", [0.0, 3.0, 6.0], [6, 6])]  # its own segment times
    trs += [_trajectory(rng, "mixed", shared, [6, 4, 6])]  # pieces of several degrees
    trs += [_trajectory(rng, "late", [2.0, 5.0], [5])]  # starts later, ends earlier
    t = np.concatenate([[-1.0, 0.0, 1.5, 6.0, 7.5], rng.uniform(-0.5, 6.5, 40)])
    got = fleet_positions(trs, t)
    assert got.shape == (len(trs), len(t), 3)
    for tr, g in zip(trs, got, strict=True):
        np.testing.assert_allclose(g, tr.position(t), rtol=0, atol=1e-12)


def test_one_instant_is_the_vectorized_sampling_at_every_order() -> None:
    """The receive and setpoint paths' one-instant sampling (Bernstein weights in floats,
    derivative control points kept per segment) against the vectorized de Casteljau one."""
    rng = np.random.default_rng(3)
    tr = _trajectory(rng, "a", [0.0, 1.5, 4.0, 6.0], [6, 4, 7])
    t = np.concatenate([[-1.0, 0.0, 1.5, 4.0, 6.0, 7.5], rng.uniform(0.0, 6.0, 30)])
    for order in (0, 1, 2):
        vec = tr.sample(t, order)
        for k, ti in enumerate(t):
            np.testing.assert_allclose(tr.sample(float(ti), order), vec[k], rtol=0, atol=1e-9)
    seg = tr.segments[1]
    kept = seg.derivative_points(2)
    assert seg.derivative_points(2) is kept and not kept.flags.writeable
