"""The fitted vehicle models reproduce golden traces of themselves: a regression test for any
rewrite of the mock's physics (a change of behaviour shows here before it shows in a flight).

Golden traces (``tests/data/mock_golden.npz``, 5 Hz samples) were recorded from the PX4 and
ArduCopter models as they are fitted to the real SITL recordings; run this file as a script to
re-record them, only after a change of behaviour that was meant (and checked against the
recordings by tests/test_mock_replay.py)::

    python tests/test_mock_golden.py

Per flavor model, VEHICLES vehicles each fly their own seeded schedule: disarmed on the ground,
armed takeoff, random targets (position / velocity / acceleration with NaN axes, yaw, speed
caps, targets held as one object or streamed as a new object every step, no target), a
parameter change mid-run, a descent to the ground, disarm, a second takeoff.  Case "noise":
the flavor's estimator error on; case "wind": steady wind and gusts on, noise off.  Both are
compared exactly (not statistically): wind and noise stay per-vehicle objects with their own
seeded random sequences.
"""

from __future__ import annotations

import math
import random
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from sitl_mock.model import Target, make_model

DT = 0.004
STEPS = 6000  # 24 s
EVERY = 50  # record at 5 Hz
VEHICLES = 3
KINDS = ("px4", "ardupilot")
CASES: dict[str, dict[str, Any]] = {
    "noise": {"noise": True, "wind": None},
    "wind": {"noise": None, "wind": {"steady": (1.5, -1.0, 0.0), "gust_sigma": 0.5}},
}
PARAMS = {
    "px4": {"MPC_XY_VEL_MAX": 4.0, "MPC_Z_VEL_MAX_UP": 2.0, "MPC_TILTMAX_AIR": 30.0},
    "ardupilot": {"WPNAV_SPEED": 400.0, "WPNAV_ACCEL": 200.0, "PSC_JERK_XY": 8.0},
}
GOLDEN = Path(__file__).resolve().parent / "data" / "mock_golden.npz"
NAN = math.nan

#: a segment: (steps, thrust, make_target(k) -> Target | None, params or None)
Segment = tuple[int, bool, Callable[[int], Target | None], dict[str, float] | None]


def _rand_target(rng: random.Random) -> Callable[[int], Target | None]:
    """A random setpoint kind; held (one object) or streamed (a new object every step)."""
    x, y, z = rng.uniform(-15, 15), rng.uniform(-15, 15), rng.uniform(-12, -2)
    vx, vy, vz = rng.uniform(-3, 3), rng.uniform(-3, 3), rng.uniform(-1, 1)
    ax, ay, az = rng.uniform(-2, 2), rng.uniform(-2, 2), rng.uniform(-1, 1)
    kind = rng.choice(["p", "pv", "pva", "v", "a", "z", "pxy_vz", "none", "yaw", "slow", "pz_vxy"])
    yaw = rng.uniform(-3, 3) if kind == "yaw" else NAN
    yr = rng.uniform(-1, 1) if rng.random() < 0.3 else NAN
    mk: dict[str, Callable[[], Target | None]] = {
        "p": lambda: Target(position=(x, y, z), yaw=yaw, yaw_rate=yr),
        "pv": lambda: Target(position=(x, y, z), velocity=(vx, vy, vz)),
        "pva": lambda: Target(position=(x, y, z), velocity=(vx, vy, vz), acceleration=(ax, ay, az)),
        "v": lambda: Target(velocity=(vx, vy, vz), yaw_rate=yr),
        "a": lambda: Target(acceleration=(ax, ay, az)),
        "z": lambda: Target(position=(NAN, NAN, z)),
        "pxy_vz": lambda: Target(position=(x, y, NAN), velocity=(NAN, NAN, vz)),
        "pz_vxy": lambda: Target(position=(NAN, NAN, z), velocity=(vx, vy, NAN)),
        "none": lambda: None,
        "yaw": lambda: Target(position=(x, y, z), yaw=yaw),
        "slow": lambda: Target(position=(x, y, z), speed_xy=1.0, speed_up=0.5, speed_down=0.5),
    }
    make = mk[kind]
    if rng.random() < 0.4 and kind not in ("none", "a"):
        # streamed: a setpoint moving along its velocity, a new object every step
        def stream(k: int) -> Target | None:
            t = make()
            if t is None or not math.isfinite(t.position[0]):
                return t
            s = k * DT
            p = (t.position[0] + vx * s, t.position[1] + vy * s, t.position[2])
            return Target(position=p, velocity=t.velocity, acceleration=t.acceleration)

        return stream
    held = make()
    return lambda k: held


def schedule(kind: str, seed: int) -> list[Segment]:
    """One vehicle's flight (see the module docstring)."""
    rng = random.Random(f"{kind}:{seed}")
    up = Target(position=(rng.uniform(-2, 2), rng.uniform(-2, 2), -5.0))
    segs: list[Segment] = [
        (rng.randint(20, 150), False, lambda k: None, None),
        (1500, True, lambda k: up, None),
    ]
    for _ in range(8):
        segs.append((rng.randint(10, 400), True, _rand_target(rng), None))
    segs.append((rng.randint(50, 200), True, _rand_target(rng), PARAMS[kind]))
    down = Target(position=(NAN, NAN, NAN), velocity=(NAN, NAN, 1.0))
    segs.append((1800, True, lambda k: down, None))
    segs.append((rng.randint(100, 300), False, lambda k: None, None))
    segs.append((1200, True, lambda k: Target(position=(3.0, -2.0, -4.0)), None))
    while sum(s[0] for s in segs) < STEPS:
        segs.append((rng.randint(10, 300), True, _rand_target(rng), None))
    return segs


class Driver:
    """Feeds one vehicle its schedule, one step at a time."""

    def __init__(self, kind: str, seed: int) -> None:
        self.segs = schedule(kind, seed)
        self.si = 0
        self.k = 0

    def next(self) -> tuple[Target | None, bool, dict[str, float] | None]:
        """(target, thrust, params to apply before this step or None)."""
        n, thrust, make, params = self.segs[self.si]
        p = params if self.k == 0 else None
        t = make(self.k)
        self.k += 1
        if self.k >= n:
            self.si += 1
            self.k = 0
        return t, thrust, p


def sample(m: Any) -> list[float]:
    """What is compared: truth, estimate, attitude, yaw rate, ground and takeoff state."""
    ts = getattr(m, "takeoff_state", -1)
    return [*m.state(), *m.estimate(), *m.attitude(), m.yaw_rate, float(m.on_ground), float(ts)]


def fly(models: Sequence[Any], kind: str) -> np.ndarray:
    """Fly ``models`` (vehicle i on schedule seed i) for STEPS; samples (rows, N, 17)."""
    drivers = [Driver(kind, i) for i in range(len(models))]
    for i, m in enumerate(models):
        m.reset((3.0 * i, -2.0 * i, 0.0))
    rows = []
    for k in range(STEPS):
        for m, d in zip(models, drivers, strict=True):
            t, thrust, params = d.next()
            if params:
                m.apply_params(params)
            m.step(DT, t, thrust)
        if k % EVERY == EVERY - 1:
            rows.append([sample(m) for m in models])
    return np.asarray(rows, dtype=float)


def record() -> dict[str, np.ndarray]:
    """All golden traces of the current code, one at a time."""
    out = {}
    for kind in KINDS:
        for case, kw in CASES.items():
            models = [make_model(kind, {}, seed=100 + i, **kw) for i in range(VEHICLES)]
            out[f"{kind}_{case}"] = fly(models, kind)
    return out


def _models(kind: str, case: str) -> list[Any]:
    return [make_model(kind, {}, seed=100 + i, **CASES[case]) for i in range(VEHICLES)]


def _same(a: np.ndarray, b: np.ndarray) -> None:
    """Positions / velocities / estimates within 1e-6, attitude 1e-6 rad, states equal."""
    assert a.shape == b.shape
    assert np.array_equal(np.isnan(a), np.isnan(b))
    np.testing.assert_allclose(a[:, :, :16], b[:, :, :16], rtol=0.0, atol=1e-6)
    assert np.array_equal(a[:, :, 16:], b[:, :, 16:])  # on_ground, takeoff_state


@pytest.mark.parametrize("case", list(CASES))
@pytest.mark.parametrize("kind", KINDS)
def test_one_vehicle_at_a_time_reproduces_the_golden_traces(kind: str, case: str) -> None:
    _same(fly(_models(kind, case), kind), np.load(GOLDEN)[f"{kind}_{case}"])


if __name__ == "__main__":
    data = record()
    np.savez_compressed(GOLDEN, **data)
    for k, v in data.items():
        print(k, v.shape, "ground frac", v[:, :, 15].mean())
    print(GOLDEN.stat().st_size, "bytes")
