"""The flight policies of a mission end to end against sitl_mock (loopback, PX4 flavor):
``on_link_return`` (resume / land), ``on_abort: land``, the tracking-error hold, the geofence,
a drone leaving offboard by itself, a fleet that is already airborne, drones spawned at
different geodetic places, and the second Ctrl-C."""

from __future__ import annotations

import asyncio
import math
import os
import signal
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from flights import (
    ARDUPILOT_SPEED,
    FAST,
    ORIGIN,
    SPEED,
    TRACKING_TOLERANCE,
    ardupilot_fleet,
    ardupilot_mission,
    config,
    example_data,
    fly_cli,
    run,
    slow_failsafe,
    tracking_bound,
    when_following,
    write_mission,
)
from pymavlink.dialects.v20 import common as mavlink

from gcs_bezier import cli
from gcs_bezier.mission import mission_to_dict, parse_mission
from gcs_bezier.report import analyse
from gcs_bezier.service import FlightService, Outcome, fly_mission
from sitl_mock import MockFleet, free_port_block, min_separation

EARTH_RADIUS = 6371000.0  # m: the sphere of PX4's map projection, to place the mission origin


def _assert_arrived(
    mission: Any,
    rows: list[Any],
    offset: tuple[float, float] = (0.0, 0.0),
    separated: bool = True,
) -> None:
    """Ground truth (mock frame) at every goal (mission frame, ``offset`` north/east from the
    mock's origin) within 0.5 m; separation at least R minus the tracking tolerance."""
    final = {row.sysid: row for row in rows}
    for i, d in enumerate(mission.drones):
        row = final[i + 1]
        goal = np.asarray(d.goal.position) + np.array([offset[0], offset[1], 0.0])
        err = math.dist((row.north, row.east, row.down), goal)
        assert err < 0.5, (d.id, err)
    if separated:
        assert min_separation(rows, len(mission.drones)) >= (
            mission.limits.safety_distance - TRACKING_TOLERANCE
        )


def _landed(fleet: MockFleet) -> bool:
    return all(not v.armed and v.landed for v in fleet.vehicles)


@pytest.mark.parametrize("flavor", ["px4", "ardupilot"])
def test_link_back_resume_replans_to_the_goals_and_arrives(flavor: str) -> None:
    """A 4 s outage of d3 mid-flight with ``on_link_return: resume``: the others hold, d3 runs
    its failsafe (PX4: COM_OF_LOSS_T, made longer than detection; ArduPilot over TCP:
    GUID_TIMEOUT, 3 s); when it is heard again the fleet is planned from where it hovers to the
    goals, goes back into OFFBOARD / GUIDED and arrives (ground truth), separated throughout."""

    px4 = flavor == "px4"

    async def main() -> None:
        n = 3
        port = free_port_block(n, step=1 if px4 else 10)
        if px4:
            mission = parse_mission({**example_data(port, n), "on_link_return": "resume"})
            speed, hold = SPEED, "AUTO.LOITER"
            fleet_cm = MockFleet(n, speed_factor=speed, base_port=port, origin=ORIGIN, **FAST)
        else:
            mission = ardupilot_mission(port, n).model_copy(update={"on_link_return": "resume"})
            speed, hold = ARDUPILOT_SPEED, "BRAKE"
            fleet_cm = ardupilot_fleet(n, port)
        lines: list[str] = []
        async with fleet_cm as fleet:
            if px4:
                slow_failsafe(fleet)
                # without RC PX4's default loss action (POSCTL) descends and lands, as
                # recorded; a drone meant to resume must hold: COM_OBL_RC_ACT 5 (Hold)
                for v in fleet.vehicles:
                    v.params["COM_OBL_RC_ACT"] = 5
            rec = fleet.record(rate=50)
            cfg = config(speed_factor=speed, link_loss_timeout=1.0)
            service = FlightService(mission, cfg, say=lines.append)
            flight = asyncio.create_task(service.run())
            # cut at the start of the mission's own plan, where the drones are 9 m apart: the
            # fleet holds ~1.5 sim s after the cut (see docs/operations.md) without closing in
            await when_following(service)
            while (service.stream.mission_time() or 0.0) < service.mission_start + 0.3:
                await asyncio.sleep(0.01)
            t_cut = fleet.now()
            fleet.faults(2).outage(t_cut, t_cut + 4.0 * speed)
            result = await flight
            rec.close()
            assert result.outcome is Outcome.OK, result.reason
            assert any("d3: link lost" in line for line in lines)
            assert any("resuming" in line for line in lines)
            _assert_arrived(mission, rec.rows)
            assert all(s.stage == "done" for s in result.drones.values())
            for v in fleet.vehicles:
                assert v.armed and v.mode == hold

    run(main(), timeout=90.0)


def test_link_back_land_lands_the_fleet() -> None:
    """``on_link_return: land``: when the lost drone is heard again every drone lands and
    disarms (ground truth on the ground), and the run ends aborted, saying why."""

    async def main() -> None:
        n = 3
        port = free_port_block(n)
        mission = parse_mission({**example_data(port, n), "on_link_return": "land"})
        async with MockFleet(n, speed_factor=SPEED, base_port=port, origin=ORIGIN, **FAST) as fleet:
            slow_failsafe(fleet)
            service = FlightService(mission, config(link_loss_timeout=1.0), say=lambda s: None)
            flight = asyncio.create_task(service.run())
            await when_following(service)
            fleet.faults(2).outage(fleet.now(), fleet.now() + 3.0 * SPEED)
            result = await flight
            assert result.outcome is Outcome.ABORTED
            assert "d3: link lost" in result.reason and "lands" in result.reason
            assert _landed(fleet), [(v.armed, v.position) for v in fleet.vehicles]
            assert all(s.stage == "done" for s in result.drones.values())

    run(main(), timeout=60.0)


def test_on_abort_land_after_an_operator_stop() -> None:
    """``on_abort: land``: an operator stop (what Ctrl-C does) holds, then lands everyone."""

    async def main() -> None:
        n = 2
        port = free_port_block(n)
        mission = parse_mission({**example_data(port, n), "on_abort": "land"})
        async with MockFleet(n, speed_factor=SPEED, base_port=port, origin=ORIGIN, **FAST) as fleet:
            service = FlightService(mission, config(), say=lambda s: None)
            flight = asyncio.create_task(service.run())
            await when_following(service)
            service.request_abort("SIGINT: test", Outcome.INTERRUPTED)
            result = await flight
            assert result.outcome is Outcome.INTERRUPTED
            assert _landed(fleet)

    run(main(), timeout=60.0)


def test_tracking_error_above_the_mission_threshold_holds_the_fleet() -> None:
    """A threshold below what the vehicles achieve (2 cm): the first drone past it makes the
    fleet hold; the reason names it and the measured error."""

    async def main() -> None:
        n = 2
        port = free_port_block(n)
        mission = parse_mission({**example_data(port, n), "max_tracking_error": 0.02})
        async with MockFleet(n, speed_factor=SPEED, base_port=port, origin=ORIGIN, **FAST) as fleet:
            result = await fly_mission(mission, config(), say=lambda s: None)
            assert result.outcome is Outcome.ABORTED
            assert "tracking error" in result.reason and "> 0.02 m" in result.reason
            for v in fleet.vehicles:
                assert v.armed and v.mode == "AUTO.LOITER"
            assert max(s.max_tracking_error for s in result.drones.values()) > 0.02

    run(main())


def test_geofence_drone_outside_is_not_flown_and_takeoff_point_checked() -> None:
    """A drone standing outside the fence (horizontally): not ready, nothing armed. A fence
    whose ceiling is below the takeoff altitude: not ready, with what to change."""

    async def main() -> None:
        n = 2
        port = free_port_block(n)
        data = example_data(port, n)
        async with MockFleet(n, speed_factor=SPEED, base_port=port, origin=ORIGIN, **FAST) as fleet:
            # the mock spawns d2 at east 5 m: a fence ending at east 2.5 m leaves it outside
            fenced = {**data, "geofence": {"min": [-12, -12, -8], "max": [12, 2.5, 0]}}
            fenced["drones"] = [
                {
                    **d,
                    "start": {"position": [p[0], min(p[1], 2.0), p[2]]},
                    "goal": {"position": [p[0], min(p[1], 2.0), p[2]]},
                }
                for d in data["drones"]
                for p in [d["start"]["position"]]
            ]
            result = await fly_mission(parse_mission(fenced), config(), say=lambda s: None)
            assert result.outcome is Outcome.NOT_READY
            assert "d2: outside the geofence" in result.reason
            # takeoff to 2.5 m above ground, ceiling at 2 m
            low = {**data, "geofence": {"min": [-12, -12, -2], "max": [12, 12, 0]}}
            low["drones"] = [
                {
                    **d,
                    "start": {"position": [*d["start"]["position"][:2], -1.5]},
                    "goal": {"position": [*d["goal"]["position"][:2], -1.5]},
                }
                for d in data["drones"]
            ]
            result = await fly_mission(parse_mission(low), config(), say=lambda s: None)
            assert result.outcome is Outcome.NOT_READY
            assert "takeoff point" in result.reason and "takeoff_altitude" in result.reason
            assert not any(v.armed for v in fleet.vehicles)

    run(main())


def test_geofence_flight_stays_inside() -> None:
    """A fence around the mission: flown to completion, every ground-truth sample inside."""

    async def main() -> None:
        n = 3
        port = free_port_block(n)
        fence = {"min": [-11.0, -10.0, -7.0], "max": [11.0, 10.0, 0.5]}
        mission = parse_mission({**example_data(port, n), "geofence": fence})
        async with MockFleet(n, speed_factor=SPEED, base_port=port, origin=ORIGIN, **FAST) as fleet:
            rec = fleet.record(rate=50)
            result = await fly_mission(mission, config(), say=lambda s: None)
            rec.close()
            assert result.outcome is Outcome.OK, result.reason
            _assert_arrived(mission, rec.rows)
            pos = np.array([(r.north, r.east, r.down) for r in rec.rows])
            lo, hi = np.array(fence["min"]), np.array(fence["max"])
            assert np.all(pos >= lo - TRACKING_TOLERANCE) and np.all(pos <= hi + TRACKING_TOLERANCE)
            # every vehicle got the fence (one 4-vertex polygon) and the action to take itself
            for v in fleet.vehicles:
                assert [len(p) for p in v.fence.polygons()] == [4]
                assert v.params["GF_ACTION"] == 2  # Hold: the mission's default on_breach
                assert v.params["GF_MAX_VER_DIST"] == pytest.approx(7.0, abs=0.01)

    run(main())


@pytest.mark.parametrize("flavor", ["px4", "ardupilot"])
def test_geofence_floor_above_the_ground(flavor: str) -> None:
    """A fence whose floor is 1 m above the ground the drones stand on: they are below it
    until airborne, which is no breach; the flight completes and, once above the floor,
    every ground-truth sample stays inside."""

    px4 = flavor == "px4"

    async def main() -> None:
        n = 3
        port = free_port_block(n, step=1 if px4 else 10)
        fence = {"min": [-11.0, -10.0, -7.0], "max": [11.0, 10.0, -1.0]}
        if px4:
            mission = parse_mission({**example_data(port, n), "geofence": fence})
            speed = SPEED
            fleet_cm = MockFleet(n, speed_factor=speed, base_port=port, origin=ORIGIN, **FAST)
        else:
            base = ardupilot_mission(port, n)
            mission = parse_mission({**mission_to_dict(base), "geofence": fence})
            speed = ARDUPILOT_SPEED
            fleet_cm = ardupilot_fleet(n, port)
        async with fleet_cm as fleet:
            rec = fleet.record(rate=50)
            result = await fly_mission(mission, config(speed_factor=speed), say=lambda s: None)
            rec.close()
            assert result.outcome is Outcome.OK, result.reason
            _assert_arrived(mission, rec.rows)
            for sysid in range(1, n + 1):
                rows = [r for r in rec.rows if r.sysid == sysid]
                above = next(k for k, r in enumerate(rows) if r.down < fence["max"][2])
                pos = np.array([(r.north, r.east, r.down) for r in rows[above:]])
                lo, hi = np.array(fence["min"]), np.array(fence["max"])
                assert np.all(pos >= lo - TRACKING_TOLERANCE)
                assert np.all(pos <= hi + TRACKING_TOLERANCE)

    run(main(), timeout=90.0)


def test_drone_leaving_offboard_by_itself_holds_the_others() -> None:
    """Another ground station puts d2 into AUTO.LOITER (hold) mid-flight: the service never
    forces it back; the others hold; the operator is told.  (POSCTL, the pilot's switch,
    is not entered without RC on PX4, as recorded.)"""

    async def main() -> None:
        n = 3
        port = free_port_block(n)
        mission = parse_mission(example_data(port, n))
        lines: list[str] = []
        async with MockFleet(n, speed_factor=SPEED, base_port=port, origin=ORIGIN, **FAST) as fleet:
            service = FlightService(mission, config(), say=lines.append)
            flight = asyncio.create_task(service.run())
            await when_following(service)
            auto, loiter = 4, 3  # PX4 AUTO.LOITER: main mode 4, sub mode 3 (param2, param3)
            cmd = mavlink.MAVLink_command_long_message(
                2, 1, mavlink.MAV_CMD_DO_SET_MODE, 0, 1, auto, loiter, 0, 0, 0, 0
            )
            fleet.vehicles[1].handle(cmd, fleet.now())
            result = await flight
            assert result.outcome is Outcome.ABORTED
            assert "d2 left offboard" in result.reason and "not forced back" in result.reason
            assert any("left offboard" in line for line in lines)
            assert fleet.vehicles[1].mode == "AUTO.LOITER"
            for i in (0, 2):
                assert fleet.vehicles[i].mode == "AUTO.LOITER" and fleet.vehicles[i].armed

    run(main())


def test_fleet_already_airborne_is_flown_from_where_it_hovers() -> None:
    """Fly the swap and hold; then fly it back from the hovering fleet: no climb, no arming,
    OFFBOARD from hold; arrival at the original starts (ground truth)."""

    async def main() -> None:
        n = 3
        port = free_port_block(n)
        data = example_data(port, n)
        there = parse_mission(data)
        back_data = {**data, "name": "swap-back"}
        back_data["drones"] = [
            {**d, "start": d["goal"], "goal": d["start"]} for d in data["drones"]
        ]
        back = parse_mission(back_data)
        # 3x, not 5x: from the hover the mission clock starts at once, as the flight's planning
        # worker starts; at 5x beside the suite's other process d3 strayed 1.02 m (e = 1 m)
        speed = ARDUPILOT_SPEED
        async with MockFleet(n, speed_factor=speed, base_port=port, origin=ORIGIN, **FAST) as fleet:
            first = await fly_mission(there, config(speed), say=lambda s: None)
            assert first.outcome is Outcome.OK, first.reason
            lines: list[str] = []
            rec = fleet.record(rate=50)
            second = await fly_mission(back, config(speed), say=lines.append)
            rec.close()
            assert second.outcome is Outcome.OK, second.reason
            assert any("airborne" in line for line in lines)
            assert not any("planning the climb" in line for line in lines)
            _assert_arrived(back, rec.rows)

    run(main(), timeout=60.0)


def test_drones_spawned_at_different_geodetic_places() -> None:
    """The mission origin 40 m north and 25 m east of the mock's, the vehicles spread over
    tens of metres (each reports its own origin where it booted): the service converts every
    frame and the fleet arrives at the mission goals, checked in the mock's own frame."""

    async def main() -> None:
        n = 3
        port = free_port_block(n)
        dn, de = 40.0, 25.0
        lat0, lon0, alt0 = ORIGIN
        lat = lat0 + math.degrees(dn / EARTH_RADIUS)
        lon = lon0 + math.degrees(de / (EARTH_RADIUS * math.cos(math.radians(lat0))))
        data = example_data(port, n)
        data["origin"] = {"lat": lat, "lon": lon, "alt": alt0}
        mission = parse_mission(data)
        spawn = [[dn - 9.0, de + 9.0], [dn + 10.0, de - 8.0], [dn + 2.0, de + 12.0]]
        async with MockFleet(
            n, speed_factor=SPEED, base_port=port, origin=ORIGIN, **{**FAST, "spawn": spawn}
        ) as fleet:
            rec = fleet.record(rate=50)
            result = await fly_mission(mission, config(), say=lambda s: None)
            rec.close()
            assert result.outcome is Outcome.OK, result.reason
            # 40 m by the small-angle shift vs the projection: well under a millimetre
            _assert_arrived(mission, rec.rows, offset=(dn, de))
            for d in mission.drones:
                assert result.drones[d.id].max_tracking_error < tracking_bound(mission, fleet)

    run(main(), timeout=60.0)


@pytest.mark.parametrize("hits", [1, 2])
def test_ctrl_c_holds_and_a_second_one_exits_at_once(hits: int) -> None:
    """SIGINT to this process while flying: one holds the fleet (interrupted); a second one right
    after cancels the run at once (the vehicles are left to their own failsafe)."""

    async def main() -> None:
        n = 2
        port = free_port_block(n)
        mission = parse_mission(example_data(port, n))
        async with MockFleet(n, speed_factor=SPEED, base_port=port, origin=ORIGIN, **FAST) as fleet:
            lines: list[str] = []

            def say(line: str) -> None:
                lines.append(line)
                if hits == 2 and "operator stopped" in line:
                    # pressed again as soon as the first was taken, while the fleet is set to
                    # hold (two signals that arrive before the loop reads them are one to
                    # Python; polled from the test, the hold could end first on a busy machine)
                    os.kill(os.getpid(), signal.SIGINT)

            flight = asyncio.create_task(
                fly_mission(mission, config(), say=say, handle_signals=True)
            )
            while not any("mission clock started" in line for line in lines):
                await asyncio.sleep(0.01)
            os.kill(os.getpid(), signal.SIGINT)
            if hits == 1:
                result = await flight
                assert result.outcome is Outcome.INTERRUPTED
                for v in fleet.vehicles:
                    assert v.armed and v.mode == "AUTO.LOITER"
            else:
                with pytest.raises(asyncio.CancelledError):
                    await flight
                assert any("exiting at once" in line for line in lines)
                # nobody put them in hold: they are still in OFFBOARD, now without a stream
                assert all(v.mode == "OFFBOARD" for v in fleet.vehicles)

    run(main())


@pytest.mark.parametrize("flavor", ["px4", "ardupilot"])
def test_ctrl_c_while_arming_disarms_everything_and_exits_130(flavor: str) -> None:
    """SIGINT the moment the first vehicle has armed, before the service has confirmed the
    others: no confirmation is waited for, every vehicle is disarmed on the ground (even one
    whose arm had not been reported yet), interrupted; nothing ever leaves the ground."""

    px4 = flavor == "px4"

    async def main() -> None:
        n = 3
        port = free_port_block(n, step=1 if px4 else 10)
        if px4:
            mission, speed = parse_mission(example_data(port, n)), SPEED
            fleet_cm = MockFleet(n, speed_factor=SPEED, base_port=port, origin=ORIGIN, **FAST)
        else:
            mission, speed = ardupilot_mission(port, n), ARDUPILOT_SPEED
            fleet_cm = ardupilot_fleet(n, port)
        async with fleet_cm as fleet:
            rec = fleet.record(rate=50)
            flight = asyncio.create_task(
                fly_mission(mission, config(speed), say=lambda s: None, handle_signals=True)
            )
            while not any(v.armed for v in fleet.vehicles):
                assert not flight.done(), flight.result()
                await asyncio.sleep(0.002)
            os.kill(os.getpid(), signal.SIGINT)
            result = await flight
            assert result.outcome is Outcome.INTERRUPTED, result.reason
            await fleet.sleep(1.0)  # whatever was still on its way has arrived
            assert not any(v.armed for v in fleet.vehicles)
            rec.close()
            assert max(-row.down for row in rec.rows) < 0.1  # never off the ground

    run(main())


KEY = "gcs-bezier test fleet key"  # a passphrase: SHA-256 of it on both sides


@pytest.mark.parametrize(
    ("ground_key", "vehicle_key", "flies"),
    [(KEY, KEY, True), (KEY, None, False), (None, KEY, False), (KEY, "another key", False)],
    ids=["both", "vehicle-unsigned", "ground-unsigned", "wrong-key"],
)
def test_signing_flies_only_with_the_same_key_on_both_sides(
    ground_key: str | None, vehicle_key: str | None, flies: bool
) -> None:
    """MAVLink 2 signing end to end: with the same key the mission flies and nothing is
    dropped; a vehicle without the key (or with another) is never armed."""
    from gcs_bezier.link import parse_signing_key

    async def main() -> None:
        n = 2
        port = free_port_block(n)
        mission = parse_mission(example_data(port, n))
        key = parse_signing_key(ground_key) if ground_key else None
        cfg = config(signing_key=key)
        async with MockFleet(
            n, speed_factor=SPEED, base_port=port, origin=ORIGIN, signing_key=vehicle_key, **FAST
        ) as fleet:
            result = await fly_mission(mission, cfg, say=lambda s: None)
            if flies:
                assert result.outcome is Outcome.OK, result.reason
                for i in range(n):
                    st = fleet.stats(i)
                    assert st.get("unsigned_dropped", 0) == 0 and st.get("bad_signature", 0) == 0
            else:
                assert result.outcome is not Outcome.OK
                assert not any(v.armed for v in fleet.vehicles)
                if ground_key and vehicle_key is None:
                    assert result.outcome is Outcome.NOT_READY  # nothing it sends is accepted
                if ground_key is None:
                    assert sum(fleet.stats(i).get("unsigned_dropped", 0) for i in range(n)) > 0

    run(main())


def test_cli_port_in_use_and_bad_signing_key_file(tmp_path: Path, capsys: Any) -> None:
    """``fly`` with a link port another program holds: exit 3 naming the drone and the port;
    a signing key file that cannot be read, or --allow-unsigned without a key: exit 2."""
    import socket

    port = free_port_block(1)
    data = example_data(port, 1)
    path = write_mission(tmp_path, data)
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as holder:
        holder.bind(("127.0.0.1", port))
        assert fly_cli([str(path), "--connect-timeout", "1"]) == cli.EXIT_NOT_READY
    err = capsys.readouterr().err
    assert "d1" in err and "in use" in err and "Traceback" not in err

    assert fly_cli([str(path), "--signing-key-file", str(tmp_path / "nope.key")]) == 2
    assert "cannot read" in capsys.readouterr().err
    assert fly_cli([str(path), "--allow-unsigned"]) == 2
    assert "needs a signing key" in capsys.readouterr().err
    signed = write_mission(tmp_path, {**data, "signing": {"key_file": "missing.key"}})
    assert fly_cli([str(signed)]) == 2
    assert "signing.key_file" in capsys.readouterr().err


def test_preflight_warns_when_the_setpoint_loss_failsafe_is_faster_than_detection() -> None:
    """COM_OF_LOSS_T (1 s, PX4's default) against what the service needs at SPEED (0.35 s wall
    = 1.75 sim s): a warning naming the drone and the parameter; raised to 3 s: none. The
    values read are logged."""

    async def main() -> None:
        n = 2
        port = free_port_block(n)
        mission = parse_mission(example_data(port, n))
        async with MockFleet(n, speed_factor=SPEED, base_port=port, origin=ORIGIN, **FAST) as fleet:
            fleet.vehicles[1].params["COM_OF_LOSS_T"] = 3.0
            lines: list[str] = []
            service = FlightService(mission, config(dry_run=True), say=lines.append)
            result = await service.run()
            assert result.outcome is Outcome.OK, result.reason
            assert service.loss_detection_time() == pytest.approx((0.3 + 0.05) * SPEED)
            warned = [line for line in lines if "warning:" in line]
            assert len(warned) == 1 and "d1: COM_OF_LOSS_T = 1 s" in warned[0], warned

    run(main())


def test_a_stalled_ground_loop_is_not_a_lost_link(tmp_path: Path) -> None:
    """Two 0.4 s stalls of the event loop mid-flight (a busy machine; the mock shares the loop,
    so the vehicles stall too): no position is read for longer than the 0.35 s that means a
    silent link, yet that is no link loss, and the flight completes. (Below the mock's 0.5 s
    resync, after which its clock would jump back as no vehicle's clock does.)"""
    import time

    async def main() -> None:
        n = 3
        port = free_port_block(n)
        mission = parse_mission(example_data(port, n))
        async with MockFleet(n, speed_factor=SPEED, base_port=port, origin=ORIGIN, **FAST) as fleet:
            rec = fleet.record(rate=50)
            lines: list[str] = []
            # 0.4 s wall is 2 sim s of stale setpoints: the drones really fall behind by more
            # than the default hold threshold, which is right but not what this test is about
            cfg = config(max_tracking_error=8.0, log_dir=tmp_path)
            service = FlightService(mission, cfg, say=lines.append)
            # 0.4 s wall is 2 sim s: longer than PX4's offboard loss (COM_OF_LOSS_T 1 s), as a
            # stall would not be at real speed; the operating rule for real vehicles applies
            slow_failsafe(fleet)
            flight = asyncio.create_task(service.run())
            await when_following(service)
            loop = asyncio.get_running_loop()
            # 1.5 s apart: each stall's backlog is read before the next one (two in a row
            # make the positions read late for over a second, which is an overload)
            for at in (0.0, 1.5):
                loop.call_later(at, time.sleep, 0.4)
            result = await flight
            rec.close()
            assert fleet.worst_lag >= 0.38 and fleet.resyncs == 0  # the stalls happened
            assert result.outcome is Outcome.OK, result.reason
            assert not any("link lost" in line for line in lines)
            assert service.stream is not None and service.stream.slipped > 0.6  # clock stood
            # 2 sim s on stale setpoints is a flight no plan covers (1.86 m for R = 2 m seen;
            # 1.0 m before the mission clock stood still for stalls): arrival only
            _assert_arrived(mission, rec.rows, separated=False)
            # the report is on the live service's time base (the mission clock stood still for
            # the stalls in both): the same tracking error, not the 0.9-1.0 m it once read
            rep = analyse(tmp_path)
            for track in rep.tracks:
                live = result.drones[track.id].max_tracking_error
                assert track.max_tracking_error == pytest.approx(live, abs=0.05), track.id

    run(main())


def test_ctrl_c_while_connecting_exits_130_at_once(tmp_path: Path) -> None:
    """SIGINT to ``gcs-bezier fly`` while it waits for vehicles that are not there: exit 130 at
    once, one line, no traceback (nothing was commanded, so nothing to hold or disarm)."""
    import subprocess
    import sys
    import time

    port = free_port_block(2)
    path = write_mission(tmp_path, example_data(port, 2))
    proc = subprocess.Popen(
        [sys.executable, "-m", "gcs_bezier", "fly", str(path), "--connect-timeout", "60"],
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )
    try:
        time.sleep(3.0)  # imports, parsing, the links opened: waiting for a HEARTBEAT
        assert proc.poll() is None, proc.communicate()[0]
        proc.send_signal(signal.SIGINT)
        out, _ = proc.communicate(timeout=10)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == cli.EXIT_INTERRUPTED, out
    assert "Traceback" not in out
