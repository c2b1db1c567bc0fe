"""What the flight tests share (not a test module): the mock's fast settings and origin, the
five-drone example's mission data on loopback ports, the service's test configuration, the
ArduPilot-SITL-like fleet over TCP, and a bounded runner for test coroutines.

The mock runs at SPEED sim seconds per wall second; the service is told the same factor."""

from __future__ import annotations

import asyncio
from collections.abc import Coroutine
from pathlib import Path
from typing import Any

import yaml

from gcs_bezier import cli
from gcs_bezier.mission import Mission, parse_mission
from gcs_bezier.service import FlightConfig, FlightService
from sitl_mock import MockFleet

ROOT = Path(__file__).resolve().parents[1]
EXAMPLE = ROOT / "examples" / "paper_ex2_five_drones.yaml"
SPEED = 5.0
# a 5 m ground grid: drones that take off vertically stand at least R + 2e apart (R 2 m, e <= 1 m)
FAST = dict(estimate_delay=0.2, spool_up=0.2, spawn="grid:5")
ORIGIN = (47.397742, 8.545594, 488.0)
# The mock tracks the setpoints' position + velocity + acceleration closely; what the ground
# truth may lose against the certified separation R.
TRACKING_TOLERANCE = 0.1  # m
# a slower speed factor than the PX4 tests: over TCP, with a takeoff and a re-plan in the
# air, a busy machine's hiccups cost more sim time at 5x
ARDUPILOT_SPEED = 3.0


def tracking_bound(mission: Mission, fleet: MockFleet) -> float:
    """What the service may measure as tracking error: 0.5 m, plus what a drone flies in the
    sim time of the worst stall of the event loop it shares with the mock (a busy test
    machine), when its setpoints went stale and the physics caught up on them."""
    return 0.5 + max(mission.limits.v_max) * SPEED * fleet.worst_lag


def run(coro: Coroutine[Any, Any, Any], timeout: float = 40.0) -> Any:
    """Run a test coroutine with a hard bound on its duration."""
    return asyncio.run(asyncio.wait_for(coro, timeout))


def example_data(port: int, n: int = 5) -> dict[str, Any]:
    """The five-drone example with links on ``port + i`` and the mock's origin."""
    data = yaml.safe_load(EXAMPLE.read_text())
    data["drones"] = data["drones"][:n]
    data["origin"] = dict(zip(("lat", "lon", "alt"), ORIGIN, strict=True))
    # sped up 5x on a shared machine, the ground's own latency counts 5x: the PX4 model then
    # strays up to ~0.95 m (0.3 m on a quiet machine), so the tests budget e = 1.0 m
    data["limits"]["tracking_tolerance"] = 1.0
    for i, d in enumerate(data["drones"]):
        d["link"] = f"udpin://127.0.0.1:{port + i}"
        d["system_id"] = i + 1
    return data


def write_mission(tmp_path: Path, data: dict[str, Any]) -> Path:
    path = tmp_path / "mission.yaml"
    path.write_text(yaml.safe_dump(data))
    return path


def config(speed_factor: float = SPEED, **kw: Any) -> FlightConfig:
    # the example asks for more than PX4's and ArduCopter's default limits (preflight refuses
    # it as it stands): the flight tests plan within them
    kw.setdefault("clamp_limits", True)
    return FlightConfig(speed_factor=speed_factor, connect_timeout=5.0, **kw)


def fly_cli(args: list[str]) -> int:
    """``gcs-bezier fly ARGS`` at SPEED, as a user runs it (its exit status)."""
    return cli.main(
        ["fly", *args, "--speed-factor", str(SPEED), "--connect-timeout", "3", "--clamp-limits"]
    )


async def when_following(service: FlightService, flight: asyncio.Task | None = None) -> None:
    """Until the mission clock has started and some plan time has passed (an AssertionError
    with the flight's result if ``flight`` ends before that)."""

    def ended() -> None:
        if flight is not None and flight.done():
            raise AssertionError(f"the flight ended before following: {flight.result()}")

    while service.stream is None or service.stream.mission_time() is None:
        ended()
        await asyncio.sleep(0.01)
    while (service.stream.mission_time() or 0.0) < 2.0:
        ended()
        await asyncio.sleep(0.01)


def ardupilot_mission(port: int, n: int) -> Any:
    """The example's first ``n`` drones on ArduPilot-SITL-like TCP links (5760 + 10 i style)."""
    data = example_data(port, n)
    for i, d in enumerate(data["drones"]):
        d["link"] = f"tcp://127.0.0.1:{port + 10 * i}"
    return parse_mission(data)


def ardupilot_fleet(
    n: int, port: int, speed: float = ARDUPILOT_SPEED, spawn_override: str | None = None
) -> MockFleet:
    """``n`` ArduPilot-SITL-like vehicles, TCP servers on ``port + 10 i``, about ORIGIN."""
    kw: dict[str, Any] = {**FAST}
    if spawn_override is not None:
        kw["spawn"] = spawn_override
    return MockFleet(
        n,
        flavor="ardupilot",
        transport="tcp",
        speed_factor=speed,
        base_port=port,
        origin=ORIGIN,
        **kw,
    )


def slow_failsafe(fleet: MockFleet, seconds: float = 3.0) -> None:
    """COM_OF_LOSS_T longer than the service needs to see a silent link (0.3 s wall = 1.5 sim
    s at SPEED): the operating rule docs/operations.md gives for real vehicles too, so that the
    fleet holds before the lost drone's own failsafe stops it."""
    for v in fleet.vehicles:
        v.params["COM_OF_LOSS_T"] = seconds
