"""A receding-horizon flight (``planner.horizon``): the fleet flies its first piece, which
ends every drone at rest short of its goal, and is replanned every period from the plan flown
(C2 joins) until a piece ends at the goals; the ground truth keeps the drones R apart all the
way and they arrive."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from flights import FAST, ORIGIN, ardupilot_fleet, config, example_data, run

from gcs_bezier.mission import parse_mission
from gcs_bezier.plan import Plan
from gcs_bezier.service import FlightService, Outcome, read_log
from sitl_mock import MockFleet, free_port_block, min_separation

SPEED = 2.0  # replans in flight: their lead is wall time times the speed factor
HORIZON = {"length": 4.0, "period": 1.5}


@pytest.mark.parametrize("flavor", ["px4", "ardupilot"])
def test_a_receding_horizon_flight_extends_its_plan_every_period(
    tmp_path: Path, flavor: str
) -> None:
    """On both flavors' fitted vehicle models (ArduCopter over TCP, as its SITL serves)."""

    async def main() -> None:
        n = 3
        px4 = flavor == "px4"
        port = free_port_block(n, step=1 if px4 else 10)
        data = example_data(port, n)
        data["planner"]["horizon"] = HORIZON
        if not px4:
            for i, d in enumerate(data["drones"]):
                d["link"] = f"tcp://127.0.0.1:{port + 10 * i}"
        mission = parse_mission(data)
        lines: list[str] = []
        fleet_cm = (
            MockFleet(n, speed_factor=SPEED, base_port=port, origin=ORIGIN, **FAST)
            if px4
            else ardupilot_fleet(n, port, SPEED)
        )
        async with fleet_cm as fleet:
            rec = fleet.record(rate=50)
            service = FlightService(mission, config(SPEED, log_dir=tmp_path), say=lines.append)
            result = await service.run()
            rec.close()
        assert result.outcome is Outcome.OK, (result.reason, lines[-5:])
        # ground truth, the whole flight: R apart, and at the goals at the end
        assert min_separation(rec.rows, n) >= mission.limits.safety_distance
        final = {row.sysid: row for row in rec.rows}
        for i, dr in enumerate(mission.drones):
            row = final[i + 1]
            assert math.dist((row.north, row.east, row.down), dr.goal.position) < 0.5
        log = read_log(tmp_path / "flight.jsonl")
        first = Plan.from_dict(next(x for x in log if x["kind"] == "plan")["plan"])
        # the first piece stops short of the goals (at rest), held there for the next one
        short = [
            float(np.linalg.norm(first.trajectory(dr.id).position(first.t_end) - dr.goal.position))
            for dr in mission.drones
        ]
        assert max(short) > 1.0, short
        periodic = [x for x in log if x["kind"] == "replan" and x.get("cause") == "period"]
        assert len(periodic) >= 2 and all(x["ok"] for x in periodic), periodic
        # planned a period apart (from each one's start), each switched in after its start
        started = [x["known_at"] for x in periodic]
        assert np.all(np.diff(started) >= HORIZON["period"] - 1e-3), started
        switches = [x["t_switch"] for x in periodic]
        assert all(s > k for s, k in zip(switches, started, strict=True)), (switches, started)
        flown = service.plan
        assert flown is not None
        for t in switches:  # the flown plan: C2 across every switch
            t_abs = service.mission_start + t
            for tr in flown.trajectories:
                for f in (tr.position, tr.velocity, tr.acceleration):
                    assert np.allclose(f(t_abs - 1e-7), f(t_abs + 1e-7), atol=1e-4)

    run(main(), timeout=120.0)
