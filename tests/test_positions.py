"""The fleet's position table against its definition: each other drone's latest sample moved
with its velocity to the asking sample's instant (at most 0.2 wall s either way), the nearest
one found; drones without a sample never nearest."""

from __future__ import annotations

import numpy as np

from gcs_bezier.service.positions import MAX_EXTRAPOLATION, PositionTable


def _brute(pos, vel, measured, i, when, speed):  # type: ignore[no-untyped-def]
    best = None
    for k in range(len(pos)):
        if k == i or np.isnan(pos[k]).any():
            continue
        dt = 0.0 if np.isnan(measured[k]) else when - measured[k]
        dt = min(max(dt, -MAX_EXTRAPOLATION), MAX_EXTRAPOLATION) * speed
        d = float(np.linalg.norm(pos[k] + vel[k] * dt - pos[i]))
        if best is None or d < best[1]:
            best = (k, d)
    return best


def test_nearest_matches_a_loop_over_the_fleet() -> None:
    rng = np.random.default_rng(3)
    for _ in range(200):
        n = int(rng.integers(2, 12))
        table = PositionTable(n)
        pos = rng.uniform(-10, 10, (n, 3))
        vel = rng.uniform(-5, 5, (n, 3))
        measured = rng.uniform(0, 1, n)
        missing = rng.random(n) < 0.2
        for k in range(n):
            if missing[k]:
                pos[k] = np.nan
                continue
            m = None if rng.random() < 0.1 else float(measured[k])
            if m is None:
                measured[k] = np.nan
            table.update(k, pos[k], tuple(vel[k]), m)
        i = int(np.flatnonzero(~missing)[0]) if (~missing).any() else None
        if i is None:
            continue
        when, speed = float(rng.uniform(0, 1)), float(rng.choice([0.5, 1.0, 4.0]))
        got = table.nearest(i, when, speed)
        want = _brute(pos, vel, measured, i, when, speed)
        if want is None:
            assert got is None
        else:
            assert got is not None and got[0] == want[0]
            assert abs(got[1] - want[1]) < 1e-9


def test_a_drone_alone_has_no_nearest() -> None:
    table = PositionTable(3)
    table.update(1, np.array([1.0, 2.0, -3.0]), (1.0, 0.0, 0.0), 5.0)
    assert table.nearest(1, 5.0) is None
    table.update(2, np.array([1.0, 2.0, -3.0]), None, None)
    assert table.nearest(1, 5.0) == (2, 0.0)
