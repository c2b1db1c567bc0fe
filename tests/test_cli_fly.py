"""``gcs-bezier fly`` as the operator meets it, against sitl_mock on loopback: ``on_abort:
rtl`` (the autopilot's own return to launch, PX4 and ArduPilot), the plan a dry run certified
saved, the mission and plans kept in the log folder for ``report``, and the output (errors
once; "preflight failed" last)."""

from __future__ import annotations

import asyncio
import math
import re
from collections.abc import Coroutine
from pathlib import Path
from typing import Any

import pytest
import yaml

from gcs_bezier import cli
from gcs_bezier.mission import parse_mission
from gcs_bezier.service import FlightConfig, FlightService, Outcome
from sitl_mock import MockFleet, free_port_block

ROOT = Path(__file__).resolve().parents[1]
EXAMPLE = ROOT / "examples" / "paper_ex2_five_drones.yaml"
ORIGIN = (47.397742, 8.545594, 488.0)
PX4_SPEED, ARDUPILOT_SPEED = 5.0, 3.0
# quick start-up, a 5 m ground grid (vertical climbs stay R + 2e apart)
FAST: dict[str, Any] = {"estimate_delay": 0.2, "spool_up": 0.2, "spawn": "grid:5"}


def _run(coro: Coroutine[Any, Any, Any], timeout: float = 90.0) -> Any:
    return asyncio.run(asyncio.wait_for(coro, timeout))


def _mission_data(port: int, n: int, flavor: str = "px4") -> dict[str, Any]:
    """The five-drone example's first ``n`` drones, linked to the mock fleet on ``port``."""
    data = yaml.safe_load(EXAMPLE.read_text())
    data["drones"] = data["drones"][:n]
    data["origin"] = dict(zip(("lat", "lon", "alt"), ORIGIN, strict=True))
    data["limits"]["tracking_tolerance"] = 1.0  # the PX4 model sped up on a busy machine
    for i, d in enumerate(data["drones"]):
        d["system_id"] = i + 1
        d["link"] = (
            f"udpin://127.0.0.1:{port + i}"
            if flavor == "px4"
            else f"tcp://127.0.0.1:{port + 10 * i}"
        )
    return data


def _fleet(n: int, port: int, flavor: str = "px4", **kw: Any) -> MockFleet:
    kw = {**FAST, **kw}
    if flavor == "px4":
        return MockFleet(n, speed_factor=PX4_SPEED, base_port=port, origin=ORIGIN, **kw)
    return MockFleet(
        n, flavor="ardupilot", transport="tcp", speed_factor=ARDUPILOT_SPEED, base_port=port,
        origin=ORIGIN, **kw,
    )  # fmt: skip


def _config(speed: float, **kw: Any) -> FlightConfig:
    kw.setdefault("clamp_limits", True)  # the example asks for more than the default limits
    return FlightConfig(speed_factor=speed, connect_timeout=5.0, **kw)


async def _following(service: FlightService, flight: asyncio.Task[Any], t: float) -> None:
    """Until ``t`` sim s into the mission's own plan (the flight ending first fails)."""
    while (now := service.stream.mission_time() if service.stream else None) is None or (
        now < service.mission_start + t
    ):
        assert not flight.done(), flight.result()
        await asyncio.sleep(0.01)


# ------------------------------------------------------------------------------- on_abort rtl


@pytest.mark.parametrize("flavor", ["px4", "ardupilot"])
def test_on_abort_rtl_returns_every_drone_to_its_launch_point(flavor: str) -> None:
    """An operator stop mid-flight with ``on_abort: rtl`` (the mission's): the fleet holds,
    then every drone flies the autopilot's own RTL (PX4 AUTO.RTL, ArduCopter RTL) home, lands
    and disarms; the ground truth puts each back on the ground where it took off."""
    px4 = flavor == "px4"
    speed = PX4_SPEED if px4 else ARDUPILOT_SPEED

    async def main() -> None:
        n = 2
        port = free_port_block(n, step=1 if px4 else 10)
        mission = parse_mission({**_mission_data(port, n, flavor), "on_abort": "rtl"})
        lines: list[str] = []
        async with _fleet(n, port, flavor) as fleet:
            for v in fleet.vehicles:  # a low return altitude: a short test
                v.params["RTL_RETURN_ALT" if px4 else "RTL_ALT"] = 4.0 if px4 else 400
            launch = [(tr.north, tr.east) for tr in fleet.truth()]
            service = FlightService(mission, _config(speed), say=lines.append)
            flight = asyncio.create_task(service.run())
            await _following(service, flight, 1.0)
            service.request_abort("test: operator stop", Outcome.INTERRUPTED)
            result = await flight
            assert result.outcome is Outcome.INTERRUPTED, result.reason
            rtl = "AUTO.RTL" if px4 else "RTL"
            for d in mission.drones:
                assert any(f"{d.id}: returning to launch" in ln and rtl in ln for ln in lines)
            assert all(s.stage == "done" for s in result.drones.values()), lines
            for v, tr, home in zip(fleet.vehicles, fleet.truth(), launch, strict=True):
                assert not v.armed
                assert tr.down > -0.2  # on the ground
                assert math.dist((tr.north, tr.east), home) < 1.0  # where it took off

    _run(main(), timeout=120.0)


def test_on_abort_rtl_on_the_command_line_and_in_the_mission() -> None:
    """``--on-abort rtl`` parses and overrides the mission; ``on_abort: rtl`` is a mission
    value; anything else is refused with the choices."""
    args = cli.build_parser().parse_args(["fly", "m.yaml", "--on-abort", "rtl"])
    assert args.on_abort == "rtl"
    mission = parse_mission({**_mission_data(14540, 1), "on_abort": "rtl"})
    assert mission.on_abort == "rtl"
    assert FlightConfig().resolved(mission).on_abort == "rtl"
    assert FlightConfig(on_abort="hold").resolved(mission).on_abort == "hold"
    with pytest.raises(ValueError, match="hold, land or rtl"):
        FlightConfig(on_abort="home")  # type: ignore[arg-type]


# ------------------------------------------------------------------------------- files kept


def _fly_cli(args: list[str], speed: float = PX4_SPEED) -> int:
    return cli.main(
        ["fly", *args, "--speed-factor", str(speed), "--connect-timeout", "3", "--clamp-limits"]
    )


def _write(tmp_path: Path, data: dict[str, Any]) -> Path:
    path = tmp_path / "my-mission.yaml"
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    return path


def test_dry_run_saves_the_plan_it_certified(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """``fly --dry-run --plan-out FILE``: the plan certified from the measured states is
    written (a plan file ``check`` reads: every drone, from where it stands); nothing armed."""
    from gcs_bezier.plan import Plan

    async def main() -> int:
        n = 2
        port = free_port_block(n)
        path = _write(tmp_path, _mission_data(port, n))
        out = tmp_path / "dry.plan.json"
        async with _fleet(n, port) as fleet:
            status = await asyncio.to_thread(
                _fly_cli, [str(path), "--dry-run", "--plan-out", str(out)]
            )
            assert all(not v.armed for v in fleet.vehicles)
            stands = [(tr.north, tr.east, tr.down) for tr in fleet.truth()]
        plan = Plan.load(out)
        assert [tr.id for tr in plan.trajectories] == ["d1", "d2"]
        for tr, p in zip(plan.trajectories, stands, strict=True):
            start = tr.position(tr.t_start)  # from where it stands (PX4: above it, once up)
            assert math.dist(start[:2], p[:2]) < 0.5
        return status

    assert _run(main()) == cli.EXIT_OK
    out = capsys.readouterr().out
    assert "plan: " in out
    assert re.search(r"^result: OK \(exit 0\)$", out, re.M), out  # the status fly exits with


def test_fly_log_keeps_the_mission_and_plan_and_report_uses_them(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    """``fly --log DIR`` keeps the mission file as given and the certified plan in DIR;
    ``report DIR`` then knows R from it (never "R unknown") and draws its geofence."""
    from gcs_bezier import report
    from gcs_bezier.plan import Plan

    fence = {"min": [-11.0, -10.0, -7.0], "max": [11.0, 10.0, 0.5]}
    log = tmp_path / "log"

    async def main() -> int:
        n = 2
        port = free_port_block(n)
        data = {**_mission_data(port, n), "geofence": fence}
        data["limits"]["safety_distance"] = 1.75  # not the example's: read from DIR
        path = _write(tmp_path, data)
        async with _fleet(n, port):
            return await asyncio.to_thread(_fly_cli, [str(path), "--log", str(log)])

    assert _run(main()) == cli.EXIT_OK
    given = (tmp_path / "my-mission.yaml").read_text()
    assert (log / "mission.yaml").read_text() == given  # the mission as given, byte for byte
    plan = Plan.load(log / "plan.json")
    assert [tr.id for tr in plan.trajectories] == ["d1", "d2"]
    drawn: list[Any] = []
    monkeypatch.setattr(report, "draw_geofence", lambda ax, f: drawn.append(f))
    capsys.readouterr()
    assert cli.main(["report", str(log)]) == cli.EXIT_OK
    out = capsys.readouterr().out
    assert "R unknown" not in out and "R = 1.75 m" in out
    assert [list(f.min) for f in drawn] == [fence["min"]]


# ------------------------------------------------------------------------------- output


def test_an_error_is_printed_once(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """A drone failing preflight (its origin 50 m off, 20 m allowed): the reason once, on
    stderr, nothing armed; no "error:" event line repeating it on stdout, and no "preflight ok"
    said of the other drone."""

    async def main() -> int:
        n = 2
        port = free_port_block(n)
        path = _write(tmp_path, _mission_data(port, n))
        async with _fleet(n, port, spawn=[(50.0, 0.0), (0.0, 0.0)]) as fleet:
            status = await asyncio.to_thread(_fly_cli, [str(path), "--max-origin-distance", "20"])
            assert all(not v.armed for v in fleet.vehicles)
        return status

    assert _run(main()) == cli.EXIT_NOT_READY
    captured = capsys.readouterr()
    both = captured.out + captured.err
    assert both.count("20 m allowed") == 1, both
    assert "preflight failed" in captured.err and "error:" not in captured.out
    assert re.search(r"^result: FAILED: not ready \(exit 3\)$", captured.err, re.M)
    assert "preflight ok" not in both  # d2 passed its own checks, but the fleet failed
