"""A ground station alongside (``fly --forward``, gcs_bezier/link/forward.py), on loopback.

A second pymavlink client plays QGroundControl (255 / 190) on a free UDP port: it sees every
vehicle of a three-drone flight on sitl_mock, reads a parameter of one, and changes the mode
of another, which the service then leaves alone (checked on the mock's own setpoint counters)
while the others hold. The signing policy of the forward is checked link to link.
"""

from __future__ import annotations

import asyncio
import time
from collections.abc import Callable, Coroutine
from typing import Any

from flights import EXAMPLE, ORIGIN, example_data
from pymavlink import mavutil
from pymavlink.dialects.v20 import common as M

from gcs_bezier.link import DroneLink, Flavor, GroundForward, MavConnection
from gcs_bezier.link.drone import decode_param_value
from gcs_bezier.mission import parse_mission
from gcs_bezier.service import FlightConfig, FlightService, Outcome
from sitl_mock import MockFleet, free_port_block

SPEED = 5.0
# the ideal vehicle model (it follows its setpoints without PX4's lag, so no lag
# compensation): these tests are about the links, not about how a vehicle tracks
FAST = dict(estimate_delay=0.2, spool_up=0.2, spawn="grid:5", model="ideal")
PX4_AUTO, PX4_LOITER = 4, 3  # DO_SET_MODE param2 / param3 of AUTO.LOITER
KEY = b"k" * 32
OTHER_KEY = b"o" * 32


def run(coro: Coroutine[Any, Any, Any], timeout: float = 60.0) -> Any:
    return asyncio.run(asyncio.wait_for(coro, timeout))


def config(**kw: Any) -> FlightConfig:
    return FlightConfig(
        speed_factor=SPEED, connect_timeout=5.0, clamp_limits=True, lag_compensation=False, **kw
    )


def setpoints_heard(fleet: MockFleet, i: int) -> int:
    """SET_POSITION_TARGET_* the mock vehicle ``i`` received (taken, refused or ignored)."""
    st = fleet.vehicles[i].stats
    return int(st["setpoints"] + st["setpoints_rejected"] + st["setpoints_ignored"])


class Station:
    """QGroundControl's stand-in: pymavlink's mavutil listening on UDP, polled from asyncio."""

    def __init__(self, port: int) -> None:
        self.conn = mavutil.mavlink_connection(
            f"udpin:127.0.0.1:{port}", source_system=255, source_component=190, dialect="common"
        )
        self.heard: list[Any] = []
        self._task: asyncio.Task[None] | None = None

    async def _reader(self) -> None:
        while True:
            while (m := self.conn.recv_msg()) is not None:
                if m.get_type() != "BAD_DATA":
                    self.heard.append(m)
            await asyncio.sleep(0.005)

    async def __aenter__(self) -> Station:
        self._task = asyncio.create_task(self._reader())
        return self

    async def __aexit__(self, *exc: object) -> None:
        if self._task is not None:
            self._task.cancel()
            try:
                await self._task
            except asyncio.CancelledError:
                pass
        self.conn.close()

    def kinds(self) -> set[tuple[int, str]]:
        return {(m.get_srcSystem(), m.get_type()) for m in self.heard}

    async def wait(self, pred: Callable[[Any], bool], timeout: float, what: str) -> Any:
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            for m in self.heard:
                if pred(m):
                    return m
            await asyncio.sleep(0.01)
        raise AssertionError(f"the station did not see {what} within {timeout:g} s")


async def clock_started(service: FlightService, flight: asyncio.Task[Any]) -> None:
    """Until the mission clock runs (the drones follow the transition): a takeover early in
    the flight, so that a busy machine's tracking errors do not end it first."""
    while service.stream is None or (service.stream.mission_time() or -1.0) < 0.5:
        assert not flight.done(), flight.result()
        await asyncio.sleep(0.01)


def test_station_alongside_sees_every_vehicle_reads_a_param_and_takes_one_over() -> None:
    async def main() -> None:
        n = 3
        port = free_port_block(n + 1)
        mission = parse_mission(example_data(port, n))
        fwd = f"udpout://127.0.0.1:{port + n}"
        lines: list[str] = []
        async with (
            MockFleet(n, speed_factor=SPEED, base_port=port, origin=ORIGIN, **FAST) as fleet,
            Station(port + n) as station,
        ):
            service = FlightService(mission, config(forward=(fwd,)), say=lines.append)
            flight = asyncio.create_task(service.run())
            await clock_started(service, flight)
            every = {(s, k) for s in range(1, n + 1) for k in ("HEARTBEAT", "LOCAL_POSITION_NED")}
            assert every <= station.kinds(), every - station.kinds()

            station.conn.mav.param_request_read_send(3, 1, b"MAV_SYS_ID", -1)
            pv = await station.wait(
                lambda m: m.get_type() == "PARAM_VALUE" and m.param_id == "MAV_SYS_ID",
                3.0,
                "PARAM_VALUE MAV_SYS_ID",
            )
            assert pv.get_srcSystem() == 3
            assert decode_param_value(pv.param_value, pv.param_type, Flavor.PX4) == 3

            streamed = setpoints_heard(fleet, 1)
            await asyncio.sleep(0.2)
            assert setpoints_heard(fleet, 1) > streamed > 0  # commanded until now
            station.conn.mav.command_long_send(
                2, 1, M.MAV_CMD_DO_SET_MODE, 0, 1, PX4_AUTO, PX4_LOITER, 0, 0, 0, 0
            )
            while service.agents[1].stage.value != "operator":
                assert not flight.done(), flight.result()
                await asyncio.sleep(0.002)
            at_takeover = [setpoints_heard(fleet, i) for i in range(n)]
            ack = await station.wait(  # (it sees the ACKs to the service, 254, too)
                lambda m: m.get_type() == "COMMAND_ACK" and m.target_system == 255,
                3.0,
                "the operator's COMMAND_ACK",
            )
            assert ack.get_srcSystem() == 2 and ack.command == M.MAV_CMD_DO_SET_MODE
            assert ack.result == M.MAV_RESULT_ACCEPTED
            result = await flight
            assert result.outcome is Outcome.ABORTED
            assert "d2 taken over by the operator" in result.reason, result.reason
            # the others got their frozen setpoints until their hold mode; d2 not one more
            # (taken over before its command was relayed: one on the way at most)
            assert all(setpoints_heard(fleet, i) >= at_takeover[i] + 3 for i in (0, 2))
            assert setpoints_heard(fleet, 1) <= at_takeover[1] + 1
            assert result.drones["d2"].stage == "operator"
            assert fleet.vehicles[1].mode == "AUTO.LOITER" and fleet.vehicles[1].armed
            for i in (0, 2):
                assert fleet.vehicles[i].mode == "AUTO.LOITER" and fleet.vehicles[i].armed
                assert result.drones[f"d{i + 1}"].stage == "holding"
            assert any("taken over by the operator" in line for line in lines)

    run(main())


def test_a_mode_change_the_service_did_not_command_is_a_takeover() -> None:
    """No forward: the mode changes on the vehicle itself (RC, another station): the same
    path, stage "operator", no more setpoints to it, the others hold."""

    async def main() -> None:
        n = 3
        port = free_port_block(n)
        mission = parse_mission(example_data(port, n))
        async with MockFleet(n, speed_factor=SPEED, base_port=port, origin=ORIGIN, **FAST) as fleet:
            service = FlightService(mission, config(), say=lambda s: None)
            flight = asyncio.create_task(service.run())
            await clock_started(service, flight)
            cmd = M.MAVLink_command_long_message(
                3, 1, M.MAV_CMD_DO_SET_MODE, 0, 1, PX4_AUTO, PX4_LOITER, 0, 0, 0, 0
            )
            fleet.vehicles[2].handle(cmd, fleet.now())
            while service.agents[2].stage.value != "operator":
                assert not flight.done(), flight.result()
                await asyncio.sleep(0.002)
            seen = [setpoints_heard(fleet, i) for i in range(n)]
            result = await flight
            assert result.outcome is Outcome.ABORTED and "d3 left offboard" in result.reason
            assert all(setpoints_heard(fleet, i) >= seen[i] + 3 for i in (0, 1))
            assert setpoints_heard(fleet, 2) <= seen[2] + 1
            assert result.drones["d3"].stage == "operator"
            assert [result.drones[d].stage for d in ("d1", "d2")] == ["holding", "holding"]

    run(main())


# ------------------------------------------------------------------------ signing, link level
class Vehicle:
    """A signing vehicle made of a MavConnection: a HEARTBEAT every 50 ms, what it hears kept
    (unsigned frames too, to see whether any came)."""

    def __init__(self, port: int) -> None:
        self.conn = MavConnection(
            f"udpout://127.0.0.1:{port}", system_id=1, component_id=1, peer_system=None,
            peer_component=None, lock_on_autopilot=False, signing_key=KEY, allow_unsigned=True,
        )  # fmt: skip
        self.heard: list[Any] = []
        self.conn.add_handler(self.heard.append)
        self._task: asyncio.Task[None] | None = None

    async def _beat(self) -> None:
        hb = M.MAVLink_heartbeat_message(M.MAV_TYPE_QUADROTOR, M.MAV_AUTOPILOT_PX4, 0, 0, 4, 3)
        while True:
            self.conn.send(hb)
            await asyncio.sleep(0.05)

    async def __aenter__(self) -> Vehicle:
        await self.conn.open()
        self._task = asyncio.create_task(self._beat())
        return self

    async def __aexit__(self, *exc: object) -> None:
        if self._task is not None:
            self._task.cancel()
        await self.conn.close()

    def commands(self) -> list[Any]:
        return [m for m in self.heard if m.get_type() == "COMMAND_LONG"]


def _station_frame(key: bytes | None) -> bytes:
    """A DO_SET_MODE from QGroundControl's ids to system 1, signed with ``key`` or not."""
    enc = M.MAVLink(None, srcSystem=255, srcComponent=190)
    if key is not None:
        enc.signing.secret_key, enc.signing.link_id, enc.signing.sign_outgoing = key, 7, True
        enc.signing.timestamp = int((time.time() - 1420070400) * 100_000)
    cmd = M.MAVLink_command_long_message(1, 1, M.MAV_CMD_DO_SET_MODE, 0, 1, 4, 3, 0, 0, 0, 0)
    return bytes(cmd.pack(enc))


async def _relay(key: bytes | None, trust: bool) -> tuple[Vehicle, GroundForward, list[Any]]:
    """One station frame through a signing ground's forward; what the vehicle heard of it."""
    port = free_port_block(2)
    taken: list[Any] = []
    ground = DroneLink(f"udpin://127.0.0.1:{port}", signing_key=KEY, auto_rates=False)
    fw = GroundForward(f"udpin://127.0.0.1:{port + 1}", signing_key=KEY, trust=trust)
    fw.on_takeover.append(lambda sysid, what: taken.append((sysid, what)))
    fw.on_refused.append(taken.append)
    loop = asyncio.get_running_loop()
    async with ground, fw, Vehicle(port) as vehicle:
        fw.add_vehicle(ground.conn)
        await ground.wait_heartbeat(3.0)
        station, _ = await loop.create_datagram_endpoint(
            asyncio.DatagramProtocol, remote_addr=("127.0.0.1", port + 1)
        )
        try:
            for _ in range(3):
                station.sendto(_station_frame(key))
                await asyncio.sleep(0.1)
        finally:
            station.close()
        await asyncio.sleep(0.2)
        assert fw.stats["to_station"] > 0  # the station, heard, got the vehicle's frames
    return vehicle, fw, taken


def test_signing_an_unsigned_station_frame_is_refused_by_default() -> None:
    async def main() -> None:
        vehicle, fw, taken = await _relay(None, trust=False)
        assert fw.stats["refused_unsigned"] == 3 and fw.stats["relayed"] == 0
        assert vehicle.commands() == []
        assert len(taken) == 1 and "--forward-trust" in taken[0]  # said once, no takeover

    run(main(), 20.0)


def test_signing_forward_trust_re_signs_the_station_frame() -> None:
    async def main() -> None:
        vehicle, fw, taken = await _relay(None, trust=True)
        cmds = vehicle.commands()
        assert len(cmds) == 3 and all(m.get_signed() for m in cmds)
        assert vehicle.conn.stats["bad_signature"] == 0
        assert {(m.get_srcSystem(), m.get_srcComponent()) for m in cmds} == {(255, 190)}
        assert taken == [(1, "DO_SET_MODE")] * 3 and fw.stats["resigned"] == 3

    run(main(), 20.0)


def test_signing_a_station_with_the_key_is_relayed_and_a_wrong_key_never() -> None:
    async def main() -> None:
        vehicle, fw, _ = await _relay(KEY, trust=False)
        assert len(vehicle.commands()) == 3 and fw.stats["resigned"] == 0
        vehicle, fw, taken = await _relay(OTHER_KEY, trust=True)
        assert vehicle.commands() == [] and fw.stats["refused_bad_signature"] == 3
        assert not any(isinstance(t, tuple) for t in taken)  # no takeover from a forgery

    run(main(), 30.0)


# ------------------------------------------------------------------------------ command line
def test_fly_options_forward_and_ground_identity(capsys: Any) -> None:
    from gcs_bezier import cli

    args = cli.build_parser().parse_args(
        ["fly", "m.yaml", "--forward", "udpout://127.0.0.1:14550",
         "--forward", "udpin://0.0.0.0:14551", "--ground-system-id", "200"]
    )  # fmt: skip
    assert args.forward == ["udpout://127.0.0.1:14550", "udpin://0.0.0.0:14551"]
    assert (args.ground_system_id, args.ground_component_id) == (200, 190)
    defaults = cli.build_parser().parse_args(["fly", "m.yaml"])
    assert (defaults.ground_system_id, defaults.forward) == (254, [])
    assert FlightConfig().ground_system_id == 254 != 255  # QGroundControl's own
    for bad in (["--forward", "udp:127.0.0.1:14550"], ["--ground-system-id", "256"]):
        try:
            cli.build_parser().parse_args(["fly", "m.yaml", *bad])
        except SystemExit as exc:
            assert exc.code == 2
        else:
            raise AssertionError(f"{bad} accepted")
    err = capsys.readouterr().err
    assert "did you mean 'udpin://127.0.0.1:14550'" in err and "1..255" in err


def test_fly_forward_trust_needs_a_forward_and_a_key(capsys: Any) -> None:
    from gcs_bezier import cli

    assert cli.main(["fly", str(EXAMPLE), "--forward-trust"]) == 2
    assert "--forward-trust needs --forward and a signing key" in capsys.readouterr().err
