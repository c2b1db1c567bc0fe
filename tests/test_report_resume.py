"""The report of a flight resumed after a link loss covers every leg: a synthetic two-leg log
(known numbers) and a real resumed flight against the mock (ground truth)."""

from __future__ import annotations

import asyncio
import json
import math
import re
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from flights import FAST, ORIGIN, SPEED, config, example_data, run, slow_failsafe, when_following

from gcs_bezier.mission import parse_mission
from gcs_bezier.plan import BezierSegment, Plan, Trajectory
from gcs_bezier.report import make_report
from gcs_bezier.report_legs import leg_at
from gcs_bezier.service import FlightService, Outcome
from sitl_mock import MockFleet, free_port_block, min_separation

PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
SHIFT = {"d1": np.array([1.0, 2.0, 0.0]), "d2": np.array([-3.0, 0.5, 0.0])}  # fleet - local
ERR1 = np.array([0.0, 0.3, 0.0])  # the known tracking error of leg 1 (m)
ERR2 = np.array([0.0, 0.0, 0.1])  # and of leg 2
# leg 1: clock from log 1 s, stopped at log 7 s (mission 6 s: the fleet held); leg 2: planned
# at log 8 s from where the fleet held, its clock from log 9 s on (t_plan from 0 again)
CLOCK1 = [(1.0, 0.0, 1.0), (7.0, 6.0, 0.0)]
CLOCK2 = [(9.0, 0.0, 1.0)]
STOP, T2 = 6.0, 6.0


def _cubic(pts: list[list[float]], t_end: float) -> list[BezierSegment]:
    return [BezierSegment(0.0, t_end, np.array(pts, dtype=float))]


def _plans() -> tuple[Plan, Plan]:
    """Leg 1: d1 north along y = 0, d2 dipping towards it (closest 2.03 m at mission 5 s,
    before the stop); leg 2: from where they held (plus leg 1's error) apart to the goals."""
    d1 = _cubic([[0, 0, -5], [10 / 3, 0, -5], [20 / 3, 0, -5], [10, 0, -5]], 10.0)
    d2 = _cubic([[0, 8, -5], [3, 0, -5], [6, 0, -5], [10, 8, -5]], 10.0)
    leg1 = Plan(mission="two-legs", frame="ned", dims=3,
                trajectories=[Trajectory("d1", d1), Trajectory("d2", d2)])  # fmt: skip
    trs = []
    for tr, goal in zip(leg1.trajectories, ([12.0, -3.0, -5.0], [12.0, 8.0, -5.0]), strict=True):
        a = tr.position(STOP) + ERR1
        trs.append(Trajectory(tr.id, _cubic([a, a + (goal - a) / 3, a + 2 * (goal - a) / 3,
                                             goal], T2)))  # fmt: skip
    return leg1, Plan(mission="two-legs-resume", frame="ned", dims=3, trajectories=trs)


def _flown(leg1: Plan, leg2: Plan, drone: str, t: float) -> tuple[np.ndarray, float | None]:
    """Where the drone is at log time ``t`` (fleet frame) and the plan time then streamed."""
    if t < 7.0:
        m = min(max(t - 1.0, 0.0), STOP)
        return leg1.trajectory(drone).position(m) + ERR1, (t - 1.0) if t >= 1.0 else None
    if t < 9.0:
        return leg1.trajectory(drone).position(STOP) + ERR1, None
    m = min(t - 9.0, T2)
    return leg2.trajectory(drone).position(m) + ERR2, m


def _log(tmp_path: Path) -> Path:
    """The two-leg log: plan, clock, setpoint, telemetry (20 Hz), state lines."""
    leg1, leg2 = _plans()
    rows: list[dict[str, Any]] = [
        {"t": 0.0, "kind": "budget", "tracking_tolerance": 1.0, "speed_factor": 1.0},
        {"t": 0.5, "kind": "plan", "plan": leg1.to_dict(), "mission_start": 0.0},
        {"t": 8.0, "kind": "plan", "plan": leg2.to_dict(), "mission_start": 0.0, "resumed": True},
        {"t": 7.0, "kind": "event", "text": "ABORT: d2: link lost (telemetry silent)"},
        {"t": 16.9, "kind": "summary", "lines": ["result: OK (exit 0)", "sep (R = 2 m)"]},
    ]
    rows += [{"t": w, "kind": "clock", "wall": w, "t_plan": m, "rate": r} for w, m, r in CLOCK1]
    rows += [{"t": w, "kind": "clock", "wall": w, "t_plan": m, "rate": r} for w, m, r in CLOCK2]
    for d in ("d1", "d2"):
        for t in np.arange(0.5, 16.5, 0.05):
            p, m = _flown(leg1, leg2, d, float(t))
            rows.append({"t": float(t) + 0.001, "kind": "setpoint", "drone": d, "t_plan": m,
                         "fleet": list(p), "local": list(p - SHIFT[d])})  # fmt: skip
            x, y, z = p - SHIFT[d]
            fields = {"x": x, "y": y, "z": z}
            rows.append({"t": float(t) + 0.002, "kind": "telemetry", "drone": d,
                         "msg": "LOCAL_POSITION_NED", "fields": fields})  # fmt: skip
        rows.append({"t": 15.5, "kind": "state", "drone": d, "stage": "settling at goal"})
        rows.append({"t": 16.0, "kind": "state", "drone": d, "stage": "arrived"})
    rows.sort(key=lambda r: r["t"])
    (tmp_path / "flight.jsonl").write_text("".join(json.dumps(r) + "\n" for r in rows))
    return tmp_path


def test_synthetic_two_legs_every_leg_on_its_own_clock(tmp_path: Path) -> None:
    """Separation over the whole flight (its minimum in leg 1, below all of leg 2's),
    tracking per leg against its own plan on its own clock, arrival at leg 2's goals."""
    rep, lines = make_report(_log(tmp_path))
    assert [leg.number for leg in rep.legs] == [1, 2]
    leg1, leg2 = rep.legs
    assert leg1.clock_start == pytest.approx(1.0) and leg1.stopped == pytest.approx(7.0)
    assert leg2.clock_start == pytest.approx(9.0) and leg2.stopped is None
    assert "link lost" in leg1.reason
    for tr1, tr2 in zip(leg1.tracks, leg2.tracks, strict=True):
        assert tr1.max_tracking_error == pytest.approx(0.3, abs=0.01)  # ERR1
        assert tr2.max_tracking_error == pytest.approx(0.1, abs=0.02)  # ERR2 (the jump at 9 s)
        assert float(tr1.tracking_t.max()) <= STOP + 1e-9
    assert rep.max_tracking_error == pytest.approx(0.3, abs=0.01)
    for tr in rep.tracks:
        assert tr.arrival_error == pytest.approx(0.1, abs=0.01)
        assert np.allclose(tr.goal, rep.legs[-1].plan.trajectory(tr.id).position(T2))
    # the separation from the flown positions themselves, every leg
    a, b = _plans()
    ts = np.arange(0.5, 16.5, 0.01)
    sep = np.array(
        [np.linalg.norm(_flown(a, b, "d1", t)[0] - _flown(a, b, "d2", t)[0]) for t in ts]
    )
    assert rep.min_separation == pytest.approx(sep.min(), abs=0.02)
    close = rep.closest()
    assert close is not None and 1.0 < close[2] < 7.0 and leg_at(rep, close[2]) == 1
    assert rep.min_separation < sep[ts >= 8.0].min() - 0.1  # not only the last leg
    summary = (tmp_path / "summary.txt").read_text()
    assert re.search(r"leg 1\s+10\.00 s of plan; clock started at log t = 1\.00 s", summary)
    assert "d1: max tracking error leg 1 0.300 m" in summary and "leg 2 0.1" in summary
    assert "log t = " in summary and ", leg 1;" in summary
    assert re.search(r"^flight result +OK$", summary, re.M)  # the log's "OK (exit 0)", read
    assert lines[-1].startswith("report: ")
    png = (tmp_path / "report.png").read_bytes()
    assert png[:8] == PNG_SIGNATURE and len(png) > 10_000


def test_resumed_flight_report_covers_both_legs(tmp_path: Path) -> None:
    """A real resumed flight (d3's link cut 4 s at the start of the mission, ``on_link_return:
    resume``, as tests/test_fly_policies.py flies it): the report has both legs, its minimum
    separation is ground truth's over the whole flight, and both legs' tracking is measured."""

    async def main() -> list[Any]:
        n = 3
        port = free_port_block(n)
        mission = parse_mission({**example_data(port, n), "on_link_return": "resume"})
        async with MockFleet(n, speed_factor=SPEED, base_port=port, origin=ORIGIN, **FAST) as fleet:
            slow_failsafe(fleet)
            for v in fleet.vehicles:
                v.params["COM_OBL_RC_ACT"] = 5  # hold on the loss, to resume from
            rec = fleet.record(rate=50)
            cfg = config(speed_factor=SPEED, link_loss_timeout=1.0, log_dir=tmp_path)
            lines: list[str] = []
            service = FlightService(mission, cfg, say=lines.append)
            flight = asyncio.create_task(service.run())
            await when_following(service, flight)
            while (service.stream.mission_time() or 0.0) < service.mission_start + 0.3:
                await asyncio.sleep(0.01)
            t_cut = fleet.now()
            fleet.faults(2).outage(t_cut, t_cut + 4.0 * SPEED)
            result = await flight
            rec.close()
            assert result.outcome is Outcome.OK, result.reason
            assert any("resuming" in line for line in lines)
            return list(rec.rows)

    truth = run(main(), timeout=90.0)
    rep, _lines = make_report(tmp_path)
    assert len(rep.legs) == 2, [leg.start for leg in rep.legs]
    leg1, leg2 = rep.legs
    assert leg1.stopped is not None and leg2.clock_start is not None
    assert leg1.stopped < leg2.clock_start
    # measured over the whole flight: ground truth's minimum within the estimate's lag
    true_min = min_separation(truth, 3)
    assert true_min is not None and rep.min_separation is not None
    assert rep.min_separation == pytest.approx(true_min, abs=0.1)
    assert float(rep.sep_t.min()) < leg1.stopped and float(rep.sep_t.max()) > leg2.clock_start
    # tracking on each leg's own clock, every drone, within the budget e = 1 m
    for leg in rep.legs:
        for tr in leg.tracks:
            assert len(tr.tracking) > 10, (leg.number, tr.id)
            assert tr.max_tracking_error is not None and tr.max_tracking_error < 1.0
    for tr in rep.tracks:
        goal = rep.legs[-1].plan.trajectory(tr.id).position(rep.legs[-1].plan.t_end)
        assert tr.arrival_error is not None and tr.arrival_error < 0.5
        assert math.dist(tr.goal, goal) < 1e-9
    summary = (tmp_path / "summary.txt").read_text()
    assert "leg 1 " in summary and "leg 2 " in summary
    png = (tmp_path / "report.png").read_bytes()
    assert png[:8] == PNG_SIGNATURE and len(png) > 10_000
