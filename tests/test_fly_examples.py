"""The examples flown end to end as a user flies them, on the mock's fitted vehicle models (PX4
and ArduCopter) with wind and gusts on: OK, every drone arrived, the ground truth never
closer than R, and every drone's true position within the tracking budget e of its plan at
the instant the mission clock gave (the mock's truth against the service's clock, not the
service's own measurement), and the service's own hold at e never called. The budget is
e = 0.6 m for both flavors, PX4's default (on a quiet machine, flown alone: PX4 0.24-0.30 m,
ArduCopter 0.16-0.23 m). paper_ex1 is planar: flown in its plane at the takeoff altitude,
its obstacles as cylinders, with e = 0.3 m, and its walkers appear at 5.6 s and 6.8 s: two
replans in flight, the ground truth outside every obstacle from its replan on.

The two small examples start from a grid of vehicles on the ground, so their flights include
the transition to the mission's start states; the swaps start from vehicles spawned below
their start positions (swap50's upper layer 3 m inwards of the lower one, which is right
below it), so that their flights are the mission, not a long transition. swap50 puts 50 mock
vehicles and the service in one process, at half real time (SPEED_BY_SIZE)."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml
from flights import FAST, ORIGIN, config, run

from gcs_bezier.mission import parse_mission
from gcs_bezier.service import FlightService, Outcome
from gcs_bezier.streaming import mission_times
from sitl_mock import MockFleet, free_port_block, min_separation

EXAMPLES = Path(__file__).resolve().parent.parent / "examples"
WIND = {"steady": (1.5, -1.0, 0.0), "gust_sigma": 0.5}  # m/s: a light breeze, gusty
SPEED = 2.0  # slower than the other flight tests: e is 0.6 m, not their 1.0 m
#: sim s per wall s where 2 is too fast for one core (50 vehicles and the service), or for a
#: replan window
SPEED_BY_SIZE = {
    # real time, as the paper flies it: walker2 leaves a window of about 0.9 s (7.75 s on,
    # every replan is uncertified), and at 2x a loaded machine's replan lead filled it (PX4,
    # its 0.3 s setpoint lead added: switch at 7.8 s, no certified replan, braked); ArduCopter
    # has no setpoint lead, but beside two busy processes at 2x its replan came too late too
    ("paper_ex1_two_drones", "px4"): 1.0,
    ("paper_ex1_two_drones", "ardupilot"): 1.0,
    # half real time: the one process running the 50 vehicles and the service took 0.86-0.94
    # of a core at 0.75-1x on this 2-core machine in a slow hour (its speed varies twofold
    # within minutes), and a saturated loop reads positions late and sends setpoints late;
    # at 0.5x it took 0.52-0.53 (stream p99 lateness 18-21 ms, no tick missed)
    ("swap50", "px4"): 0.5,
    ("swap50", "ardupilot"): 0.5,
}
SPAWN_AT_START = ("swap16", "swap50")
PULL_IN = 3.0  # m a vehicle is spawned inwards of one already below its start position
BUDGET = 0.6  # m, the tracking budget e of every flight here
#: example 1's corridor leaves room for about 0.5 m more on every distance, and its second
#: replan (walker2) for less: e = 0.3 m (measured on ex1: PX4 0.10 m, ArduCopter 0.15 m)
BUDGETS = {"paper_ex1_two_drones": 0.3}
TRUTH_SLACK = 0.1  # m the true position may add to e: the estimate lags the truth a little


def _mission(name: str, flavor: str, port: int) -> Any:
    data = yaml.safe_load((EXAMPLES / f"{name}.yaml").read_text())
    data["origin"] = dict(zip(("lat", "lon", "alt"), ORIGIN, strict=True))
    for i, d in enumerate(data["drones"]):
        tcp = f"tcp://127.0.0.1:{port + 10 * i}"
        d["link"] = f"udpin://127.0.0.1:{port + i}" if flavor == "px4" else tcp
        d["system_id"] = i + 1
    data["limits"]["tracking_tolerance"] = BUDGETS.get(name, BUDGET)
    return parse_mission(data)


def _true_tracking(service: FlightService, fleet: MockFleet, rows: list[Any]) -> dict[str, float]:
    """Per drone, the largest |true position - plan| over the plan, the plan evaluated at the
    mission time the service's clock gave at the instant of each truth sample."""
    assert service.stream is not None and service.plan is not None
    segments = service.stream.clock_segments
    out = {}
    for i, tr in enumerate(service.plan.trajectories):
        mine = [r for r in rows if r.sysid == i + 1]
        t_sim = np.array([r.t for r in mine])
        t_plan = mission_times(segments, fleet.wall_time(t_sim))
        keep = (t_plan >= 0.0) & (t_plan <= service.plan.t_end)
        truth = np.array([(r.north, r.east, r.down) for r in mine])[keep]
        out[tr.id] = float(np.max(np.linalg.norm(truth - tr.position(t_plan[keep]), axis=1)))
    return out


def _assert_clear(service: FlightService, fleet: MockFleet, rows: list[Any]) -> None:
    """The ground truth outside every obstacle's radius (horizontally: the planar example's
    obstacles fly as cylinders): the static ones the whole flight, one that appears from the
    replan it caused on; one replan per appearance."""
    mission = service.mission
    late = sorted({o.appear_at for o in mission.obstacles if o.appear_at > 0})
    switches = service.replanner.switches
    assert len(switches) == len(late), switches
    t_plan = mission_times(service.stream.clock_segments, fleet.wall_time([r.t for r in rows]))
    t_mission = t_plan - service.mission_start
    xy = np.array([(r.north, r.east) for r in rows])
    for o in mission.obstacles:
        since = 0.0 if o.appear_at == 0 else switches[late.index(o.appear_at)]
        keep = t_mission >= since if o.appear_at > 0 else np.ones(len(rows), bool)
        v = np.asarray(o.velocity[:2] if o.velocity else (0.0, 0.0))
        centre = np.asarray(o.center[:2]) + np.outer(np.clip(t_mission, 0, None), v)
        d = np.linalg.norm(xy - centre, axis=1)[keep]
        assert d.min() >= o.radius - TRUTH_SLACK, (o.id, float(d.min()))


@pytest.mark.parametrize("flavor", ["px4", "ardupilot"])
@pytest.mark.parametrize(
    "example",
    [
        "paper_ex1_two_drones",
        "paper_ex2_five_drones",
        "swap16",
        pytest.param("swap50", marks=pytest.mark.long_flight),
    ],
)
def test_example_flown_in_wind_on_the_fitted_model(example: str, flavor: str) -> None:
    px4 = flavor == "px4"

    async def main() -> None:
        n = len(yaml.safe_load((EXAMPLES / f"{example}.yaml").read_text())["drones"])
        speed = SPEED_BY_SIZE.get((example, flavor), SPEED)
        port = free_port_block(n, step=1 if px4 else 10)
        mission = _mission(example, flavor, port)
        spawn = {**FAST, "spawn": _spawn(mission) if example in SPAWN_AT_START else "grid:5"}
        async with MockFleet(
            n,
            flavor=flavor,
            transport="udp" if px4 else "tcp",
            speed_factor=speed,
            base_port=port,
            origin=ORIGIN,
            wind=WIND,
            **spawn,
        ) as fleet:
            rec = fleet.record(rate=25)
            lines: list[str] = []
            cfg = config(speed_factor=speed)
            service = FlightService(mission, cfg, say=lines.append)
            result = await service.run()
            rec.close()
            e = service.tracking_tolerance
            assert e == BUDGETS.get(example, BUDGET)
            assert result.outcome is Outcome.OK, (result.reason, lines[-6:], fleet.timing())
            assert all(s.stage == "done" for s in result.drones.values()), result.drones
            r = mission.limits.safety_distance
            assert min_separation(rec.rows, n) >= r  # ground truth, the whole flight
            worst = _true_tracking(service, fleet, rec.rows)
            assert max(worst.values()) <= e + TRUTH_SLACK, worst
            if mission.obstacles:
                _assert_clear(service, fleet, rec.rows)

    run(main(), timeout=420.0)


def _spawn(mission: Any) -> list[tuple[float, float]]:
    """Each vehicle on the ground below its start position, or :data:`PULL_IN` inwards of it
    where another vehicle already stands there (a layer above another)."""
    out: list[tuple[float, float]] = []
    for d in mission.drones:
        x, y = (float(c) for c in d.start.position[:2])
        if any(math.dist((x, y), q) < mission.limits.safety_distance + 1.0 for q in out):
            r = math.hypot(x, y)
            x, y = x * (r - PULL_IN) / r, y * (r - PULL_IN) / r
        out.append((x, y))
    return out
