"""gcs-bezier fly end to end against sitl_mock on loopback (real UDP sockets, PX4 flavor).

The mock runs at SPEED sim seconds per wall second; the service is told the same factor. The
mock's own spawn layout (grid:3, 3 m apart) is where the drones stand, so the service has to
plan the climb and the transition to the mission start states before the mission itself.
"""

from __future__ import annotations

import asyncio
import gc
import math
from pathlib import Path
from typing import Any

import numpy as np
from flights import (
    FAST,
    ORIGIN,
    SPEED,
    TRACKING_TOLERANCE,
    config,
    example_data,
    fly_cli,
    run,
    tracking_bound,
    when_following,
    write_mission,
)

from gcs_bezier import cli
from gcs_bezier.mission import Mission, parse_mission
from gcs_bezier.service import FlightService, Outcome, fly_mission, read_log
from sitl_mock import MockFleet, free_port_block, min_separation


def test_five_drones_flown_to_completion(tmp_path: Path) -> None:
    """From the ground at the spawn points, through the certified climb and transition, the
    five-drone swap; arrival and ground-truth separation checked."""

    async def main() -> None:
        n = 5
        port = free_port_block(n)
        mission: Mission = parse_mission(example_data(port, n))
        async with MockFleet(n, speed_factor=SPEED, base_port=port, origin=ORIGIN, **FAST) as fleet:
            rec = fleet.record(rate=50)
            frozen: list[int] = []  # objects the collector never walks, at each line printed
            result = await fly_mission(
                mission,
                config(log_dir=tmp_path / "log"),
                say=lambda s: frozen.append(gc.get_freeze_count()),
            )
            rec.close()
            assert result.outcome is Outcome.OK, result.reason
            # the heap from before the flight (imports, this test session) stayed frozen
            assert min(frozen) > 50_000 and gc.get_freeze_count() == 0
            r = mission.limits.safety_distance
            # ground truth, in the common frame about the mock origin = the mission origin
            assert min_separation(rec.rows, n) >= r - TRACKING_TOLERANCE
            final = {row.sysid: row for row in rec.rows}
            for i, d in enumerate(mission.drones):
                row = final[i + 1]
                err = math.dist((row.north, row.east, row.down), d.goal.position)
                assert err < 0.5, (d.id, err)
                summary = result.drones[d.id]
                assert summary.arrival_error is not None and summary.arrival_error < 0.5
                assert summary.stage == "done"
                assert summary.max_tracking_error < tracking_bound(mission, fleet), (
                    d.id,
                    fleet.worst_lag,
                )
            assert result.min_separation is not None
            assert result.min_separation >= r - TRACKING_TOLERANCE
            # the climb and transition came first: the mission's own plan starts later
            assert result.mission_start is not None and result.mission_start > 0
            # on arrival (hold): every vehicle armed, in the autopilot's hold mode, in the air
            for v, row in zip(fleet.vehicles, (final[i + 1] for i in range(n)), strict=True):
                assert v.armed and v.mode == "AUTO.LOITER"
                assert row.down < -4.0
            assert fleet.step_errors == 0

        lines = read_log(tmp_path / "log" / "flight.jsonl")
        kinds = {line["kind"] for line in lines}
        assert {"setpoint", "telemetry", "tracking", "state", "plan", "summary"} <= kinds
        summary = [line for line in lines if line["kind"] == "summary"]  # how it ended, by name
        assert [(s["outcome"], s["lines"][0]) for s in summary] == [("OK", "result: OK")]
        for d in mission.drones:  # the summary's maximum is the logged samples' maximum
            errs = [x["error"] for x in lines if x["kind"] == "tracking" and x["drone"] == d.id]
            assert max(errs) == result.drones[d.id].max_tracking_error
        sp = [line for line in lines if line["kind"] == "setpoint"]
        assert {line["drone"] for line in sp} == {d.id for d in mission.drones}
        assert all(len(line["local"]) == 3 for line in sp[:50])
        tel = [line for line in lines if line["kind"] == "telemetry"]
        assert any(line["msg"] == "LOCAL_POSITION_NED" for line in tel)
        times = [line["t"] for line in lines]
        assert times == sorted(times)

    run(main())


def test_land_on_arrival_two_drones() -> None:
    """``on_arrival: land``: both drones land and disarm at their goals."""

    async def main() -> None:
        n = 2
        port = free_port_block(n)
        data = example_data(port, n)
        mission = parse_mission(data)
        async with MockFleet(n, speed_factor=SPEED, base_port=port, origin=ORIGIN, **FAST) as fleet:
            result = await fly_mission(mission, config(on_arrival="land"), say=lambda s: None)
            assert result.outcome is Outcome.OK, result.reason
            for v, tr in zip(fleet.vehicles, fleet.truth(), strict=True):
                assert not v.armed
                assert tr.down > -0.2  # on the ground
            for d, tr in zip(mission.drones, fleet.truth(), strict=True):
                assert math.dist((tr.north, tr.east), d.goal.position[:2]) < 0.5

    run(main())


def test_infeasible_mission_nothing_armed(tmp_path: Path, capsys: Any) -> None:
    """Goals closer than R: no certified plan, exit 1, the reason printed, nothing armed."""

    async def main() -> int:
        n = 3
        port = free_port_block(n)
        data = example_data(port, n)
        data["drones"][1]["goal"]["position"] = [
            x + 0.5 for x in data["drones"][0]["goal"]["position"]
        ]
        path = write_mission(tmp_path, data)
        async with MockFleet(n, speed_factor=SPEED, base_port=port, origin=ORIGIN, **FAST) as fleet:
            status = await asyncio.to_thread(fly_cli, [str(path)])
            assert all(not v.armed for v in fleet.vehicles)
            assert all(fleet.stats(i).get("setpoints", 0) == 0 for i in range(n))
        return status

    assert run(main()) == cli.EXIT_NO_PLAN
    err = capsys.readouterr().err
    assert "no plan for the mission" in err and "R + 2e" in err  # R and the tracking budget


def test_missing_drone_clear_error_nothing_armed(tmp_path: Path, capsys: Any) -> None:
    """A mission drone with no vehicle on its port: exit 3 naming it, nothing armed."""

    async def main() -> int:
        port = free_port_block(3)
        path = write_mission(tmp_path, example_data(port, 3))
        async with MockFleet(2, speed_factor=SPEED, base_port=port, origin=ORIGIN, **FAST) as fleet:
            status = await asyncio.to_thread(fly_cli, [str(path)])
            assert all(not v.armed for v in fleet.vehicles)
        return status

    assert run(main()) == cli.EXIT_NOT_READY
    err = capsys.readouterr().err
    assert "d3" in err and "not ready" in err and "no HEARTBEAT" in err
    assert "is the autopilot running, and sending to UDP port" in err  # what to check
    # the reason: a heading, then one indented line per drone that is not ready
    lines = err.splitlines()
    start = next(i for i, line in enumerate(lines) if line.startswith("reason:"))
    blamed = [line for line in lines[start + 1 :] if line.startswith("  ") and "not ready" in line]
    assert len(blamed) == 1 and blamed[0].startswith("  d3: ")  # only d3 is blamed


def test_dry_run_plans_and_arms_nothing(tmp_path: Path, capsys: Any) -> None:
    """--dry-run: connects, checks and plans from the measured states; no setpoint, no arming."""

    async def main() -> int:
        n = 2
        port = free_port_block(n)
        path = write_mission(tmp_path, example_data(port, n))
        async with MockFleet(n, speed_factor=SPEED, base_port=port, origin=ORIGIN, **FAST) as fleet:
            status = await asyncio.to_thread(
                fly_cli, [str(path), "--dry-run", "--log", str(tmp_path / "log")]
            )
            assert all(not v.armed for v in fleet.vehicles)
            assert all(fleet.stats(i).get("setpoints", 0) == 0 for i in range(n))
        return status

    assert run(main()) == cli.EXIT_OK
    out = capsys.readouterr().out
    assert "plan certified" in out and "dry run" in out
    lines = read_log(tmp_path / "log" / "flight.jsonl")
    assert not any(line["kind"] == "setpoint" for line in lines)


def test_mission_without_origin_refused(tmp_path: Path, capsys: Any) -> None:
    data = example_data(free_port_block(1), 1)
    del data["origin"]
    status = fly_cli([str(write_mission(tmp_path, data))])
    assert status == cli.EXIT_USAGE
    assert "has no origin" in capsys.readouterr().err


def test_drone_origin_too_far_refused() -> None:
    """A vehicle spawned 50 m away with a 20 m limit fails preflight; nothing armed."""

    async def main() -> None:
        port = free_port_block(1)
        mission = parse_mission(example_data(port, 1))
        async with MockFleet(
            1, speed_factor=SPEED, base_port=port, origin=ORIGIN, **{**FAST, "spawn": [(50.0, 0.0)]}
        ) as fleet:
            result = await fly_mission(
                mission, config(max_origin_distance=20.0), say=lambda s: None
            )
            assert result.outcome is Outcome.NOT_READY
            assert "preflight failed" in result.reason and "20 m allowed" in result.reason
            assert not fleet.vehicles[0].armed

    run(main())


def test_unknown_link_scheme_is_bad_input(tmp_path: Path, capsys: Any) -> None:
    data = example_data(free_port_block(1), 1)
    data["drones"][0]["link"] = "carrier-pigeon://127.0.0.1:1"
    assert fly_cli([str(write_mission(tmp_path, data))]) == cli.EXIT_USAGE
    assert "d1" in capsys.readouterr().err


def test_concat_plans_is_continuous() -> None:
    """Pieces one after the other: times shifted, positions continuous at the joins."""
    from gcs_bezier.planner.fleet import plan_mission
    from gcs_bezier.service import concat_plans
    from gcs_bezier.service.flight import sub_mission

    mission = parse_mission(example_data(1000, 2))
    start = np.array([d.start.position for d in mission.drones])
    goal = np.array([d.goal.position for d in mission.drones])
    a = plan_mission(sub_mission(mission, "a", start, goal)).plan
    b = plan_mission(sub_mission(mission, "b", goal, start)).plan
    assert a is not None and b is not None
    joined = concat_plans("ab", [a, b])
    assert joined.t_end == a.t_end + b.t_end
    for tr in joined.trajectories:
        t = a.t_end
        assert np.allclose(tr.position(t - 1e-9), tr.position(t + 1e-9), atol=1e-6)
        assert np.allclose(
            tr.position(joined.t_end), start[[d.id for d in mission.drones].index(tr.id)]
        )


def test_abort_mid_flight_puts_every_drone_in_hold() -> None:
    """What Ctrl-C / SIGTERM do (request_abort): frozen setpoints, then hold mode, interrupted."""

    async def main() -> None:
        n = 3
        port = free_port_block(n)
        mission = parse_mission(example_data(port, n))
        async with MockFleet(n, speed_factor=SPEED, base_port=port, origin=ORIGIN, **FAST) as fleet:
            service = FlightService(mission, config(), say=lambda s: None)
            flight = asyncio.create_task(service.run())
            await when_following(service)
            service.request_abort("SIGINT: test", Outcome.INTERRUPTED)
            result = await flight
            assert result.outcome is Outcome.INTERRUPTED
            for v in fleet.vehicles:
                assert v.armed and v.mode == "AUTO.LOITER"
            assert all(s.stage == "holding" for s in result.drones.values())

    run(main())


def test_link_loss_of_one_drone_others_hold() -> None:
    """One vehicle goes silent mid-flight: reported, the others hold, no crash, aborted."""

    async def main() -> None:
        n = 3
        port = free_port_block(n)
        mission = parse_mission(example_data(port, n))
        async with MockFleet(n, speed_factor=SPEED, base_port=port, origin=ORIGIN, **FAST) as fleet:
            service = FlightService(mission, config(link_loss_timeout=1.0), say=lambda s: None)
            flight = asyncio.create_task(service.run())
            await when_following(service)
            fleet.faults(1).outage(fleet.now(), fleet.now() + 120.0)
            result = await flight
            assert result.outcome is Outcome.ABORTED
            assert "d2: link lost" in result.reason
            assert result.drones["d2"].stage == "link lost"
            for i in (0, 2):
                v = fleet.vehicles[i]
                assert v.armed and v.mode == "AUTO.LOITER"
                assert result.drones[f"d{i + 1}"].stage == "holding"

    run(main())


def test_a_drone_that_settles_away_from_its_goal_is_not_arrived(tmp_path: Path) -> None:
    """'Arrived' means within arrival_tolerance of the goal after settling, measured before
    any landing: with a tolerance no drone can meet, the plan is flown to its end, every drone
    is reported 'not arrived' with its distance, the fleet still holds (on_arrival) and the
    exit status is 5, not 0."""

    async def main() -> None:
        n = 2
        port = free_port_block(n)
        mission = parse_mission(example_data(port, n))
        lines: list[str] = []
        async with MockFleet(n, speed_factor=SPEED, base_port=port, origin=ORIGIN, **FAST) as fleet:
            result = await fly_mission(mission, config(arrival_tolerance=1e-6), say=lines.append)
            assert result.outcome is Outcome.NOT_ARRIVED, result.reason
            assert result.reason.startswith("not arrived") and "d1" in result.reason
            for d in mission.drones:
                s = result.drones[d.id]
                assert s.arrival_error is not None and 1e-6 < s.arrival_error < 0.5
                assert s.stage == "holding"  # the policy applied; not "done"
                assert any(f"{d.id}: not arrived" in line for line in lines)
            for v in fleet.vehicles:
                assert v.armed and v.mode == "AUTO.LOITER"

    run(main())


def test_a_mission_beyond_the_vehicles_limits_is_refused_before_arming() -> None:
    """The five-drone example asks for 2 m/s vertically; PX4 descends at most at
    MPC_Z_VEL_MAX_DN (1.5 m/s by default): refused in preflight, naming the drone, the
    parameter and both values, with nothing armed (not ready)."""

    async def main() -> None:
        n = 2
        port = free_port_block(n)
        mission = parse_mission(example_data(port, n))
        async with MockFleet(n, speed_factor=SPEED, base_port=port, origin=ORIGIN, **FAST) as fleet:
            fleet.vehicles[1].params["MPC_XY_VEL_MAX"] = 2.0
            result = await fly_mission(mission, config(clamp_limits=False), say=lambda s: None)
            assert result.outcome is Outcome.NOT_READY, result.reason
            assert "vehicle limits" in result.reason
            assert "d1: limits.v_max vertical 2 m/s > MPC_Z_VEL_MAX_DN 1.5 m/s" in result.reason
            assert "d2: limits.v_max horizontal 4.24 m/s > MPC_XY_VEL_MAX 2 m/s" in result.reason
            assert not any(v.armed for v in fleet.vehicles)

    run(main())
