"""The report on the live service's time base: a synthetic flight log (the JSON lines
``service/log.py`` writes) with a stall of the mission clock and a vehicle clock at 0.96."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from gcs_bezier.plan import BezierSegment, Plan, Trajectory
from gcs_bezier.report import analyse
from gcs_bezier.streaming import mission_times

ORIGIN = 5000.0  # monotonic time of the log's t = 0
SCALE = 2.0  # mission clock: plan seconds per wall second (a sped-up flight)
VEHICLE = 0.96 * SCALE  # the vehicle's boot clock: a loaded SITL, 4 % slow
BOOTED = -30.0  # log time at which the vehicles booted
SHIFT = {"d1": np.array([1.0, 2.0, 0.0]), "d2": np.array([-3.0, 0.5, 0.0])}  # fleet - local
# the live clock: started at 5 s, the ground stalled 12.0-13.5 s (the clock stood still)
SEGMENTS = [(5.0, 0.0, SCALE), (12.0, 14.0, 0.0), (13.5, 14.0, SCALE)]
RATE_HZ = 20.0


def _plan() -> Plan:
    """Two drones 10 m apart flying north 60 m in 30 s of plan (2 m/s, curving east)."""
    pts = np.array([[0.0, 0.0, -5.0], [20.0, 0.0, -5.0], [40.0, 6.0, -5.0], [60.0, 6.0, -5.0]])
    return Plan(
        mission="clock", frame="ned", dims=3,
        trajectories=[Trajectory("d1", [BezierSegment(0.0, 30.0, pts)]),
                      Trajectory("d2", [BezierSegment(0.0, 30.0, pts + [0.0, 10.0, 0.0])])],
    )  # fmt: skip


def _error(m: np.ndarray) -> np.ndarray:
    """The known tracking error (m) at mission time m: 0.25-0.35 m east, 0.1 m down."""
    e = np.zeros((len(m), 3))
    e[:, 1] = 0.3 + 0.05 * np.sin(m)
    e[:, 2] = 0.1
    return e


def _row(t: float, kind: str, drone: str | None = None, **fields: Any) -> dict[str, Any]:
    row: dict[str, Any] = {"t": round(float(t), 6), "kind": kind}
    if drone is not None:
        row["drone"] = drone
    row.update(fields)
    return row


def _telemetry(plan: Plan, drone: str, rng: np.random.Generator) -> list[dict[str, Any]]:
    """LOCAL_POSITION_NED at 30 Hz from 1 s to 24 s (one-way delay 2 ms + exp 4 ms, one in
    20 held 0.2 s) and TIMESYNC round trips at 1 Hz (1-4 ms each way); the position is the
    plan at the live mission time of the measurement plus the known error."""
    tr, rows = plan.trajectory(drone), []
    boot_ms = np.round((np.arange(1.0, 24.0, 1 / 30) - BOOTED) * VEHICLE * 1000.0).astype(int)
    measured = boot_ms / 1000.0 / VEHICLE + BOOTED  # exactly when the clock read that
    m = mission_times(SEGMENTS, measured)
    pos = tr.position(np.clip(m, 0.0, 30.0)) + _error(np.clip(m, 0.0, 30.0))
    delay = 0.002 + rng.exponential(0.004, len(m)) + (rng.random(len(m)) < 0.05) * 0.2
    for b, t, p in zip(boot_ms, measured + delay, pos - SHIFT[drone], strict=True):
        fields = {"time_boot_ms": int(b), "x": p[0], "y": p[1], "z": p[2], "vx": 0.0,
                  "vy": 0.0, "vz": 0.0}  # fmt: skip
        rows.append(_row(t, "telemetry", drone, msg="LOCAL_POSITION_NED", fields=fields))
    for sent in np.arange(1.5, 24.0, 1.0):
        there, back = rng.uniform(0.001, 0.004, 2)
        tc1 = int((sent + there - BOOTED) * VEHICLE * 1e9)
        fields = {"tc1": tc1, "ts1": int((sent + ORIGIN) * 1e9)}
        rows.append(_row(sent + there + back, "telemetry", drone, msg="TIMESYNC", fields=fields))
    return rows


def _setpoints(plan: Plan, rng: np.random.Generator) -> list[dict[str, Any]]:
    """Every tick of the live stream: t_plan None before the start, none during the stall,
    each logged 0-10 ms after its deadline (send time)."""
    rows = []
    for deadline in np.arange(1.0, 24.0, 1 / RATE_HZ):
        if 12.0 <= deadline < 13.5:
            continue
        t_plan = None if deadline < 5.0 else float(mission_times(SEGMENTS, deadline))
        late = rng.uniform(0.0, 0.01)
        for tr in plan.trajectories:
            fleet = tr.position(0.0 if t_plan is None else t_plan)
            local = fleet - SHIFT[tr.id]
            rows.append(_row(deadline + late, "setpoint", tr.id, t_plan=t_plan,
                             fleet=fleet.tolist(), local=local.tolist()))  # fmt: skip
    return rows


def _write_log(d: Path, clock_records: bool) -> None:
    rng = np.random.default_rng(11)
    plan = _plan()
    rows = [_row(0.0, "log", monotonic_origin=ORIGIN),
            _row(0.5, "plan", plan=plan.to_dict(), mission_start=0.0)]  # fmt: skip
    if clock_records:  # as the service logs on_clock: written when told (a stall: after it)
        told = [4.99, 13.52, 13.52]
        rows += [_row(t, "clock", wall=w, t_plan=m, rate=r)
                 for t, (w, m, r) in zip(told, SEGMENTS, strict=True)]  # fmt: skip
    rows += _setpoints(plan, rng)
    for drone in ("d1", "d2"):
        rows += _telemetry(plan, drone, rng)
    rows.sort(key=lambda r: r["t"])  # the log is written in time order
    with open(d / "flight.jsonl", "w", encoding="utf-8") as fh:
        for r in rows:
            fh.write(json.dumps(r, separators=(",", ":")) + "\n")


def test_report_tracking_error_on_the_live_time_base(tmp_path: Path) -> None:
    _write_log(tmp_path, clock_records=True)
    rep = analyse(tmp_path)
    assert rep.speed_factor == SCALE
    for tr in rep.tracks:
        truth = np.linalg.norm(_error(tr.tracking_t), axis=1)
        assert len(tr.tracking) > 400
        assert np.abs(tr.tracking - truth).max() < 0.02
        assert tr.max_tracking_error == pytest.approx(np.hypot(0.35, 0.1), abs=0.02)
    assert rep.min_separation == pytest.approx(10.0, abs=0.1)


def test_the_old_time_base_is_off_by_construction() -> None:
    """What the report did before, worked out on the same numbers: the vehicle's clock taken
    to run at the mission clock's rate (its offset from the earliest sample) places the
    measurements late in the flight half a second early: a metre at 2 m/s of plan."""
    measured = np.arange(1.0, 24.0, 1 / 30)
    boot = (measured - BOOTED) * VEHICLE
    assumed = boot / SCALE + np.min(measured - boot / SCALE)
    wrong = measured - assumed  # s of log time
    assert wrong[-1] == pytest.approx(0.04 * 23.0, abs=0.05)
    plan_speed = 2.0  # m per plan second (at least, along the straight parts)
    assert plan_speed * SCALE * wrong[-1] > 0.5 > 0.02


def test_without_clock_records_the_setpoints_give_the_clock(tmp_path: Path) -> None:
    """An older log: the mission clock from the setpoints (their send time, up to 10 ms
    late), the vehicle clock still fitted: within a few centimetres."""
    _write_log(tmp_path, clock_records=False)
    rep = analyse(tmp_path)
    assert rep.speed_factor == pytest.approx(SCALE, rel=0.01)
    for tr in rep.tracks:
        truth = np.linalg.norm(_error(tr.tracking_t), axis=1)
        assert np.abs(tr.tracking - truth).max() < 0.1
