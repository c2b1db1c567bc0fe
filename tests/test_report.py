"""gcs-bezier report on a log of a short real flight against MockFleet, and its bad inputs."""

from __future__ import annotations

import json
import re
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from flights import FAST, ORIGIN, SPEED, config, example_data, run

from gcs_bezier import cli
from gcs_bezier.mission import parse_mission
from gcs_bezier.plan import Plan
from gcs_bezier.service import Outcome, fly_mission, read_log
from sitl_mock import MockFleet, free_port_block

PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"


@pytest.fixture(scope="module")
def flight_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A log of a two-drone flight (takeoff, transition, the swap) against the mock."""
    log_dir = tmp_path_factory.mktemp("flight")

    async def main() -> None:
        port = free_port_block(2)
        mission = parse_mission(example_data(port, 2))
        async with MockFleet(2, speed_factor=SPEED, base_port=port, origin=ORIGIN, **FAST):
            result = await fly_mission(mission, config(log_dir=log_dir), say=lambda s: None)
            assert result.outcome is Outcome.OK, result.reason

    run(main())
    return log_dir


def _independent(lines: list[dict[str, Any]]) -> dict[str, Any]:
    """The summary's numbers computed another way (one frame offset, per-axis np.interp)."""
    # the last plan: with the autopilot's takeoff the fleet is planned again from where it hovers
    plan_row = [x for x in lines if x["kind"] == "plan"][-1]
    plan = Plan.from_dict(plan_row["plan"])
    sp = [x for x in lines if x["kind"] == "setpoint"]
    timed = [(x["t"], x["t_plan"]) for x in sp if x["t_plan"] is not None]
    timed = [p for p in timed if 0 < p[1] < plan.t_end]
    # the mission clock as the live stream told it: each clock record holds from its wall
    # time on (a stall of a busy machine stands it still, then it runs on); before the first
    # record, its line extended back
    records = [
        (float(x["wall"]), float(x["t_plan"]), float(x["rate"]))
        for x in lines
        if x["kind"] == "clock"
    ]

    def mission_clock(w: np.ndarray) -> np.ndarray:
        w = np.asarray(w, dtype=float)
        out = records[0][1] + records[0][2] * (w - records[0][0])
        for wall, t0, rate in records[1:]:
            later = w >= wall
            out[later] = t0 + rate * (w[later] - wall)
        return out

    k = records[-1][2]
    # cross-check against the setpoints sent: the same clock within the send latency (their
    # log times trail their deadlines: 2 ms wall at 5x is 0.01 s of plan time)
    t_sent, t_planned = np.array(timed).T
    lag = t_planned - mission_clock(t_sent)
    assert np.median(np.abs(lag)) < 0.02 and np.abs(lag).max() < 0.25, np.abs(lag).max()
    out: dict[str, Any] = {"speed": k, "tracking": {}, "arrival": {}, "pos": {}}
    for tr in plan.trajectories:
        mine = [x for x in sp if x["drone"] == tr.id]
        offset = np.subtract(mine[0]["fleet"], mine[0]["local"])  # one offset: the frames agree
        tel = [
            x
            for x in lines
            if x["kind"] == "telemetry" and x["drone"] == tr.id and x["msg"] == "LOCAL_POSITION_NED"
        ]
        # measured at: the mock's boot clock runs at SPEED (ground truth), its offset from the
        # least delayed message
        boot = np.array([x["fields"]["time_boot_ms"] / 1000.0 for x in tel]) / SPEED
        got = np.array([x["t"] for x in tel])
        t_meas = boot + np.min(got - boot)
        t = mission_clock(t_meas)
        pos = np.array([[x["fields"][a] for a in "xyz"] for x in tel]) + offset
        follow = (t >= 0) & (t <= plan.t_end)
        err = np.linalg.norm(pos[follow] - tr.position(t[follow]), axis=-1)
        out["tracking"][tr.id] = float(err.max())
        states = [x for x in lines if x["kind"] == "state" and x["drone"] == tr.id]
        # the arrival is measured when settling at the goal ends (then "arrived" or not)
        i = next(j for j, x in enumerate(states) if x["stage"] == "settling at goal")
        t_left = states[i + 1]["t"]
        last = max((x for x in tel if x["t"] < t_left), key=lambda x: x["t"])
        p_last = np.array([last["fields"][a] for a in "xyz"]) + offset
        out["arrival"][tr.id] = float(np.linalg.norm(p_last - tr.position(plan.t_end)))
        out["pos"][tr.id] = (t, pos)
    (ta, pa), (tb, pb) = out["pos"].values()
    # b's track interpolated per axis at a's sample times (np.interp): nearest samples are off
    # by a whole telemetry period when a loaded machine spaces the messages out
    both = (ta >= tb[0]) & (ta <= tb[-1])
    pb_at = np.stack([np.interp(ta[both], tb, pb[:, k]) for k in range(3)], axis=1)
    out["sep"] = float(np.linalg.norm(pa[both] - pb_at, axis=-1).min())
    return out


def test_report_png_and_summary_agree_with_the_log(
    flight_dir: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    assert cli.main(["report", str(flight_dir)]) == 0
    out = capsys.readouterr().out
    png = (flight_dir / "report.png").read_bytes()
    assert png[:8] == PNG_SIGNATURE and len(png) > 10_000
    summary = (flight_dir / "summary.txt").read_text()
    assert summary.strip() in out.strip()
    assert "R = 2 m" in summary  # the safety distance, from the log's own summary line
    # the budget the plans were certified with, and the measured tracking against it
    assert re.search(r"tracking budget\s+e = 1 m: plans certified 4 m apart", summary)
    assert "within e" in summary

    ref = _independent(read_log(flight_dir / "flight.jsonl"))
    sep = float(re.search(r"min separation\s+([0-9.]+) m measured", summary).group(1))
    # interpolated on a grid vs nearest samples: the drones move < 3 m/s, samples ~30 Hz sim
    assert sep == pytest.approx(ref["sep"], abs=0.05)
    assert sep >= 2.0 - 0.1
    speed = float(re.search(r"speed factor ([0-9.]+)", summary).group(1))
    assert speed == pytest.approx(SPEED, rel=0.01) and ref["speed"] == pytest.approx(SPEED, 0.01)
    for drone in ("d1", "d2"):
        m = re.search(
            rf"{drone}: max tracking error ([0-9.]+) m at t = [0-9.]+ s, arrival error ([0-9.]+) m",
            summary,
        )
        assert m, summary
        # 0.02 m at 3 m/s is 1.3 ms of wall time at SPEED 5: how well two clock estimates from
        # log timestamps agree on a loaded machine
        assert float(m.group(1)) == pytest.approx(ref["tracking"][drone], abs=0.02)
        assert float(m.group(2)) == pytest.approx(ref["arrival"][drone], abs=0.002)
        assert float(m.group(2)) < 0.5
        assert 0.0 < float(m.group(1)) < 1.0


def test_report_bad_inputs_exit_2(
    tmp_path: Path, flight_dir: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    assert cli.main(["report", str(tmp_path / "nope")]) == 2
    assert "not a directory" in capsys.readouterr().err
    assert cli.main(["report", str(tmp_path)]) == 2
    assert "no flight log" in capsys.readouterr().err

    (tmp_path / "flight.jsonl").write_text('{"t": 0, "kind": "event"}\n{"t": 1, "kind": \n')
    assert cli.main(["report", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert "flight.jsonl:2: corrupt log line" in err and len(err.strip().splitlines()) == 1

    # a truncated real log: the plan line cut in half
    lines = (flight_dir / "flight.jsonl").read_text().splitlines()
    k = next(i for i, line in enumerate(lines) if '"kind":"plan"' in line)
    (tmp_path / "flight.jsonl").write_text("\n".join(lines[:k] + [lines[k][:200]]) + "\n")
    assert cli.main(["report", str(tmp_path)]) == 2
    assert "corrupt log line" in capsys.readouterr().err

    # valid JSON, wrong content: a plan that is not a plan
    bad = [json.loads(line) for line in lines[: k + 1]]
    bad[k]["plan"] = {"drones": "x"}
    (tmp_path / "flight.jsonl").write_text("\n".join(json.dumps(x) for x in bad) + "\n")
    assert cli.main(["report", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert "corrupt" in err and "Traceback" not in err
    assert not (tmp_path / "report.png").exists()


def test_report_of_a_flight_aborted_before_its_mission_clock(tmp_path: Path) -> None:
    """Aborted during the start hold (after the takeoff): no mission clock ever ran, yet the
    report draws the flight up to then, says the clock never started, and measures no
    tracking (there was no plan time to be on)."""
    from gcs_bezier.report import make_report
    from gcs_bezier.service import FlightService

    async def main() -> None:
        import asyncio

        port = free_port_block(2)
        mission = parse_mission(example_data(port, 2))
        async with MockFleet(2, speed_factor=SPEED, base_port=port, origin=ORIGIN, **FAST):
            service = FlightService(mission, config(log_dir=tmp_path), say=lambda s: None)
            flight = asyncio.create_task(service.run())
            while service.stream is None:
                assert not flight.done(), flight.result() if flight.done() else None
                await asyncio.sleep(0.01)
            service.request_abort("test: stop before the clock")
            result = await flight
            assert result.outcome is Outcome.ABORTED

    run(main())
    summary = [x for x in read_log(tmp_path / "flight.jsonl") if x["kind"] == "summary"]
    assert [x["outcome"] for x in summary] == ["ABORTED"]
    rep, lines = make_report(tmp_path)
    assert any(re.fullmatch(r"flight result +FAILED: aborted", line) for line in lines), lines
    assert not rep.clock_started
    assert any("never started" in line for line in lines)
    assert rep.max_tracking_error is None
    for tr in rep.tracks:
        assert float(np.max(-tr.pos[:, 2])) > 2.0  # the takeoff is in the picture
        assert float(np.max(tr.t)) >= 0.0 and float(np.min(tr.t)) < -1.0
    assert (tmp_path / "report.png").stat().st_size > 10_000


def test_separation_goes_on_between_the_drones_still_measured() -> None:
    """A drone whose telemetry ends (its link lost): the separation of the others is still
    measured after that, and the lost one is never taken for the closest."""
    from gcs_bezier.report import DroneTrack, _separation

    def track(name: str, t: np.ndarray, y: float) -> DroneTrack:
        pos = np.stack([t, np.full_like(t, y), np.zeros_like(t)], axis=1)
        empty = np.zeros(0)
        return DroneTrack(name, t, pos, empty, empty, None, pos[-1])

    t = np.linspace(0.0, 10.0, 101)
    tracks = [track("a", t, 0.0), track("b", t, 3.0), track("lost", t[:40], 1.0)]
    grid, sep, pa, pb = _separation(tracks)
    assert grid[0] == 0.0 and grid[-1] == 10.0
    before = grid < 3.8
    assert np.allclose(sep[before], 1.0)  # a-lost closest while lost is measured
    assert np.allclose(sep[grid > 4.0], 3.0)  # then a-b, to the end
    assert {int(pa[-1]), int(pb[-1])} == {0, 1}


def test_a_log_written_before_outcomes_reads_each_exit_status_as_its_outcome() -> None:
    """Logs written before outcomes end ``result: FAILED (exit 4)``: each status is read as the
    outcome ``fly`` exits with it today; today's lines, and statuses ``fly`` never had, as
    they are."""
    from gcs_bezier.report import result_line

    for outcome in Outcome:
        status = cli.flight_status(outcome)
        verdict = "OK" if outcome is Outcome.OK else "FAILED"
        assert result_line(f"result: {verdict} (exit {status})") == outcome.result_line
    assert result_line("result: FAILED (exit 5)") == "result: FAILED: not arrived"
    for line in ("result: FAILED: safety violation", "result: FAILED (exit 99)", "reason: x"):
        assert result_line(line) == line


def test_report_of_a_log_written_before_outcomes(tmp_path: Path) -> None:
    """The result an old log's summary gives, in the report: its outcome, not its status."""
    from gcs_bezier.report import flight_facts

    rows = [{"t": 1.0, "kind": "summary", "lines": ["result: FAILED (exit 6)", "reason: R"]}]
    *_, lines = flight_facts(tmp_path, rows, None)
    assert lines == ["result: FAILED: safety violation", "reason: R"]
