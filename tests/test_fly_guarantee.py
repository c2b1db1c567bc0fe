"""Separation in the air: the tracking budget e holds the fleet before two drones come closer
than R, and a measured separation below R is a safety violation with its own exit status.
Flown on the mock's fitted PX4 model (it lags and strays like PX4 SITL); ground truth from the
mock, never from the service."""

from __future__ import annotations

import asyncio
from pathlib import Path
from typing import Any

import numpy as np
from flights import FAST, ORIGIN, SPEED, config, example_data, run

from gcs_bezier.mission import parse_mission
from gcs_bezier.plan import Plan
from gcs_bezier.service import FlightService, Outcome, read_log
from sitl_mock import MockFleet, free_port_block, min_separation


async def _following(service: FlightService, flight: asyncio.Task, t: float) -> None:
    while service.stream is None or (service.stream.mission_time() or -1.0) < t:
        if flight.done():
            raise AssertionError(f"the flight ended before t = {t}: {flight.result()}")
        await asyncio.sleep(0.01)


def test_a_slowed_drone_makes_the_fleet_hold_before_separation_is_lost() -> None:
    """Mid-flight d2's speed limit drops to 0.5 m/s (a vehicle that cannot keep up): it falls
    behind its plan, the service sees it more than e from the plan on its own position
    messages and holds the fleet; the true separation never goes below R."""

    async def main() -> None:
        n = 3
        port = free_port_block(n)
        mission = parse_mission(example_data(port, n))
        lines: list[str] = []
        async with MockFleet(n, speed_factor=SPEED, base_port=port, origin=ORIGIN, **FAST) as fleet:
            rec = fleet.record(rate=50)
            service = FlightService(mission, config(), say=lines.append)
            flight = asyncio.create_task(service.run())
            await _following(service, flight, service.mission_start + 0.5)
            slow = fleet.vehicles[1]
            slow.params["MPC_XY_VEL_MAX"] = 0.5
            slow.physics.apply_params(slow.params)
            result = await flight
            rec.close()
            e = service.tracking_tolerance
            assert e == 1.0  # the tests' budget (test_fly.example_data)
            assert result.outcome is Outcome.ABORTED, result.reason
            assert "d2: tracking error" in result.reason and f"> {e:g} m" in result.reason
            r = mission.limits.safety_distance
            assert min_separation(rec.rows, n) >= r  # ground truth, the whole flight
            assert any("tracking budget e" in line for line in lines)

    run(main())


def test_separation_below_r_is_a_safety_violation_exit_6() -> None:
    """With the tracking limit lifted (50 m, given explicitly) and d1 slowed to a crawl, d2
    flies to where d1 should have left: the service measures them closer than R on a
    position message, the fleet holds, and the flight ends in a safety violation (not OK,
    not aborted)."""

    async def main() -> None:
        n = 2
        port = free_port_block(n)
        data = example_data(port, n)
        # above the mock's 5 m ground grid: d1 leaves where d2 is going
        data["drones"][0].update(start={"position": [0.0, 0.0, -5.0]},
                                 goal={"position": [0.0, -8.0, -5.0]})  # fmt: skip
        data["drones"][1].update(start={"position": [0.0, 5.0, -5.0]},
                                 goal={"position": [0.0, 0.0, -5.0]})  # fmt: skip
        mission = parse_mission(data)
        lines: list[str] = []
        async with MockFleet(n, speed_factor=SPEED, base_port=port, origin=ORIGIN, **FAST) as fleet:
            rec = fleet.record(rate=50)
            service = FlightService(mission, config(max_tracking_error=50.0), say=lines.append)
            flight = asyncio.create_task(service.run())
            await _following(service, flight, service.mission_start + 0.2)
            slow = fleet.vehicles[0]
            slow.params["MPC_XY_VEL_MAX"] = 0.1
            slow.physics.apply_params(slow.params)
            result = await flight
            rec.close()
            r = mission.limits.safety_distance
            assert result.outcome is Outcome.SAFETY, result.reason
            assert "safety violation" in result.reason and "< R = 2 m" in result.reason
            assert any("safety violation" in line for line in lines)
            # the service's measured minimum is below R, as the truth was when it held
            assert result.min_separation is not None and result.min_separation < r
            assert min_separation(rec.rows, n) < r
            for v in fleet.vehicles:
                assert v.armed and v.mode == "AUTO.LOITER"  # held, not left flying its plan

    run(main())


def test_a_gust_pushing_a_drone_off_its_plan_makes_the_fleet_hold() -> None:
    """A 1.5 s side gust (12 m/s of wind) hits d2 mid-flight: it is pushed off its plan, the
    service holds the fleet on d2's own position messages (more than e off), and the true
    separation never goes below R."""
    from sitl_mock.model.disturbance import Wind

    async def main() -> None:
        n = 3
        port = free_port_block(n)
        mission = parse_mission(example_data(port, n))
        async with MockFleet(n, speed_factor=SPEED, base_port=port, origin=ORIGIN, **FAST) as fleet:
            rec = fleet.record(rate=50)
            service = FlightService(mission, config(), say=lambda s: None)
            flight = asyncio.create_task(service.run())
            await _following(service, flight, service.mission_start + 1.0)
            hit = fleet.vehicles[1].physics
            hit.wind = Wind(steady=(0.0, 12.0, 0.0), k_drag=0.5)
            asyncio.get_running_loop().call_later(1.5 / SPEED, setattr, hit, "wind", None)
            result = await flight
            rec.close()
            assert result.outcome is Outcome.ABORTED, result.reason
            assert "d2: tracking error" in result.reason
            assert min_separation(rec.rows, n) >= mission.limits.safety_distance

    run(main())


def test_positions_read_late_make_the_fleet_hold() -> None:
    """Mid-flight d2's link delay grows by 0.5 s of wall time per second (as a ground reading
    a growing backlog would see it): its positions keep arriving, so no link is silent, but the
    service sees d2 further and further in the past. After 1 s beyond 0.3 s late the fleet
    holds, saying why."""

    async def main() -> None:
        n = 3
        port = free_port_block(n)
        mission = parse_mission(example_data(port, n))
        async with MockFleet(n, speed_factor=SPEED, base_port=port, origin=ORIGIN, **FAST) as fleet:
            service = FlightService(mission, config(max_tracking_error=50.0), say=lambda s: None)
            flight = asyncio.create_task(service.run())
            await _following(service, flight, service.mission_start + 0.5)

            async def grow() -> None:
                while fleet.faults(1).latency < 3.0 * SPEED:
                    fleet.faults(1).latency += 0.5 * 0.02 * SPEED  # sim s, every 0.02 s wall
                    await asyncio.sleep(0.02)

            growing = asyncio.create_task(grow())
            result = await flight
            growing.cancel()
            assert result.outcome is Outcome.ABORTED, result.reason
            assert "d2's positions are read" in result.reason and "flies blind" in result.reason
            assert "link lost" not in result.reason

    run(main())


def test_a_drone_pushed_off_its_plan_is_replanned_from_its_measured_state(
    tmp_path: Path, until_mission_time: Any
) -> None:
    """Drift replans on (``replan_drift`` 0.55 e, e = 1 m): a gust (4 m/s eastwards for 1 s)
    pushes d2 about 0.7 m off its plan, towards d3, before it is e off, and a replan from its
    measured state is tried. Both outcomes are honest and both are checked, the ground truth
    R apart either way: certified, the stream switches and d2's new plan starts where it was
    pushed to (its old plan's point moved by the measured deviation), the others' where they
    were, and the fleet arrives; or refused (from there d2 is closer to d3 than R + 2e, which
    no certified plan can start from, or its velocity leaves no plan within the limits), and
    the fleet brakes or holds. Measured: both happen, with the same push, from run to run."""
    from sitl_mock.model.disturbance import Wind

    async def main() -> None:
        n = 3
        port = free_port_block(n)
        mission = parse_mission(example_data(port, n))
        # at 5x the replan's switch lead (wall time times the speed factor) let the gust take
        # d2 1.65 m off its plan before the switch, past e: replanning flights fly at 2x
        speed = 2.0
        async with MockFleet(n, speed_factor=speed, base_port=port, origin=ORIGIN, **FAST) as fleet:
            rec = fleet.record(rate=50)
            cfg = config(speed, replan_drift=0.55, log_dir=tmp_path)
            service = FlightService(mission, cfg, say=lambda s: None)
            flight = asyncio.create_task(service.run())
            await until_mission_time(service, flight, 1.0)
            before = service.plan
            hit = fleet.vehicles[1].physics
            hit.wind = Wind(steady=(0.0, 4.0, 0.0), k_drag=0.5)
            asyncio.get_running_loop().call_later(1.0 / speed, setattr, hit, "wind", None)
            result = await flight
            rec.close()
            assert min_separation(rec.rows, n) >= mission.limits.safety_distance
            tried = [
                x
                for x in read_log(tmp_path / "flight.jsonl")
                if x["kind"] == "replan" and x.get("appeared") == "d2"
            ]
            assert tried, result.reason  # the push crossed the drift threshold
            switched = [x for x in tried if x["ok"]]
            if switched:  # d2's new plan starts off its old one; the others' do not
                x = switched[0]
                t = x["mission_start"] + x["t_switch"]
                new = Plan.from_dict(x["plan"], "log")
                jump = {
                    d: float(np.linalg.norm(new.trajectory(d).position(t) - old.position(t)))
                    for d, old in ((d, before.trajectory(d)) for d in ("d1", "d2", "d3"))
                }
                assert jump["d2"] > 0.2 and jump["d1"] < 1e-6 and jump["d3"] < 1e-6, jump
            if result.outcome is Outcome.OK:
                assert switched, tried
            else:
                assert result.outcome is Outcome.ABORTED, result.reason
                refused = [x for x in tried if not x["ok"]]
                assert refused and refused[-1]["why"], (result.reason, tried)
                assert result.reason.startswith("off their plans at t = ")

    run(main(), timeout=60.0)
