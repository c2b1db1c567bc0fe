"""sitl_mock on the wire, seen by raw pymavlink: flights over UDP and TCP, several vehicles,
fuzzed garbage, and the command line."""

from __future__ import annotations

import asyncio
import math
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from mock_ground import (
    ARMED,
    FAST,
    PX4_OFFBOARD,
    ROOT,
    Gcs,
    M,
    ThreadedFleet,
    arm_when_ready,
    mock_cli,
    run,
    wait_estimate,
)
from pymavlink import mavutil

from sitl_mock import FleetError, MockFleet, free_port_block, parse_spawn, read_truth_csv


async def px4_flight(gcs: Gcs, target: tuple[float, float, float] = (4.0, 2.0, -3.0)) -> None:
    """Arm, take off, offboard to a target, land, disarmed: the PX4 sequence of a GCS."""
    fleet = gcs.fleet
    hb = await gcs.heartbeat(lambda m: True)
    assert hb.autopilot == M.MAV_AUTOPILOT_PX4
    assert hb.type == M.MAV_TYPE_QUADROTOR
    assert not hb.base_mode & ARMED
    await wait_estimate(gcs)
    await arm_when_ready(gcs)

    res = await gcs.command(M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, math.nan, math.nan, math.nan, math.nan)
    assert res == M.MAV_RESULT_ACCEPTED
    await fleet.wait_for(lambda: gcs.local()[2] < -2.0, timeout=20)
    x0, y0, z0 = gcs.local()

    gcs.stream(lambda t: (x0, y0, z0))
    await fleet.sleep(1.0)
    res = await gcs.command(M.MAV_CMD_DO_SET_MODE, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 6, 0)
    assert res == M.MAV_RESULT_ACCEPTED
    await gcs.heartbeat(lambda m: m.custom_mode == PX4_OFFBOARD and m.base_mode & ARMED, 3)

    gcs.stream(lambda t: target)
    await fleet.wait_for(
        lambda: math.dist(gcs.local(), target) < 0.3, timeout=20
    )  # telemetry follows the setpoints

    res = await gcs.command(M.MAV_CMD_NAV_LAND, 0, 0, 0, math.nan, math.nan, math.nan, math.nan)
    assert res == M.MAV_RESULT_ACCEPTED
    await gcs.stop_stream()
    await gcs.heartbeat(lambda m: not m.base_mode & ARMED, timeout=30)
    landed = await gcs.wait("EXTENDED_SYS_STATE", timeout=5)
    assert landed.landed_state == M.MAV_LANDED_STATE_ON_GROUND
    assert abs(gcs.local()[2]) < 0.2


def test_px4_flight_udp() -> None:
    async def main() -> None:
        port = free_port_block(1)
        async with MockFleet(1, speed_factor=8, base_port=port, **FAST) as fleet:
            rec = fleet.record(rate=50)
            async with Gcs(fleet, 0) as gcs:
                await px4_flight(gcs)
            rec.close()
            top = min(r.down for r in rec.of(1))
            assert -3.2 < top < -2.8  # the offboard target altitude, in the truth
            assert len(rec.rows) > 100
            s = fleet.stats(0)
            assert s["rx_msgs"] > 50 and s["tx_msgs"] > 100
            assert s["handler_errors"] == 0 and fleet.step_errors == 0

    run(main())


def test_several_vehicles_one_process_common_frame(tmp_path: Path) -> None:
    async def main() -> None:
        n = 3
        port = free_port_block(n)
        csv = tmp_path / "truth.csv"
        async with MockFleet(
            n, speed_factor=8, base_port=port, spawn="grid:5", record=csv, record_rate=20, **FAST
        ) as fleet:
            gcss = [Gcs(fleet, i) for i in range(n)]
            for g in gcss:
                await g.__aenter__()
            try:
                targets = [(2.0 + i, -1.0, -3.0 - i) for i in range(n)]
                await asyncio.gather(
                    *(px4_flight(g, t) for g, t in zip(gcss, targets, strict=True))
                )
                sysids = {g.log[-1][1].get_srcSystem() for g in gcss}
                assert sysids == {1, 2, 3}
            finally:
                for g in gcss:
                    await g.__aexit__(None, None, None)
        rows = read_truth_csv(csv)
        assert {r.sysid for r in rows} == {1, 2, 3}
        # vehicle 1 (index 1) spawned 5 m east of the origin on a 2x2 grid; its truth is in
        # the fleet frame: its local target (3, -1) is (3, 4) there.
        # (the fitted PX4 model comes within the 0.3 m the ground station waits for)
        near = [r for r in rows if r.sysid == 2 and abs(r.down + 4.0) < 0.3]
        assert near, "vehicle 2 never reached its target altitude"
        assert any(math.dist((r.north, r.east, r.down), (3.0, 4.0, -4.0)) < 0.35 for r in near)
        # 20 Hz at a 250 Hz physics step: samples at the first step past each 50 ms mark.
        t1 = [r.t for r in rows if r.sysid == 1]
        dts = {round(b - a, 3) for a, b in zip(t1, t1[1:], strict=False)}
        assert dts <= {0.048, 0.052}, dts
        assert abs((t1[-1] - t1[0]) / (len(t1) - 1) - 0.05) < 1e-3

    run(main(), timeout=90)


def test_px4_flight_tcp() -> None:
    async def main() -> None:
        port = free_port_block(1)
        async with MockFleet(1, speed_factor=8, transport="tcp", base_port=port, **FAST) as fleet:
            assert fleet.url(0, "pymavlink") == f"tcp:127.0.0.1:{port}"
            async with Gcs(fleet, 0) as gcs:
                await px4_flight(gcs)

    run(main())


async def ardupilot_flight(
    gcs: Gcs, target: tuple[float, float, float] = (3.0, -2.0, -4.0)
) -> None:
    """ArduCopter sequence of a GCS: ask for streams, GUIDED, arm, NAV_TAKEOFF, setpoints, LAND."""
    fleet = gcs.fleet
    hb = await gcs.heartbeat(lambda m: True)
    assert hb.autopilot == M.MAV_AUTOPILOT_ARDUPILOTMEGA and hb.custom_mode == 0  # STABILIZE
    await fleet.sleep(1.0)
    # no streams before asked; only what real ArduCopter sends unrequested once its origin
    # is set (recorded: GPS_GLOBAL_ORIGIN, HOME_POSITION, TIMESYNC requests)
    unasked = {"HEARTBEAT", "GPS_GLOBAL_ORIGIN", "HOME_POSITION", "TIMESYNC"}
    assert {m.get_type() for _, m in gcs.log} <= unasked, "ArduPilot talks before asked"
    gcs.mav.request_data_stream_send(gcs.sysid, 1, M.MAV_DATA_STREAM_ALL, 10, 1)
    await wait_estimate(gcs)
    gcs.mav.set_mode_send(gcs.sysid, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 4)  # GUIDED
    await gcs.heartbeat(lambda m: m.custom_mode == 4, 3)
    await arm_when_ready(gcs)
    res = await gcs.command(M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 3.0)
    assert res == M.MAV_RESULT_ACCEPTED
    await fleet.wait_for(lambda: gcs.local()[2] < -2.8, timeout=20)
    gcs.stream(lambda t: target)
    await fleet.wait_for(lambda: math.dist(gcs.local(), target) < 0.3, timeout=20)
    await gcs.stop_stream()
    res = await gcs.command(M.MAV_CMD_DO_SET_MODE, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 9)
    assert res == M.MAV_RESULT_ACCEPTED  # LAND
    await gcs.heartbeat(lambda m: not m.base_mode & ARMED, timeout=30)
    assert abs(gcs.local()[2]) < 0.2


def test_ardupilot_flight_tcp() -> None:
    async def main() -> None:
        port = free_port_block(1)
        async with MockFleet(
            1, flavor="ardupilot", speed_factor=8, transport="tcp", base_port=port, **FAST
        ) as fleet:
            async with Gcs(fleet, 0) as gcs:
                await ardupilot_flight(gcs)
            assert fleet.stats(0)["clients"] == 1

    run(main())


# ---------------------------------------------------------------------------- fuzzing


def _frame(msg: Any, sysid: int = 255, v1: bool = False) -> bytes:
    enc = M.MAVLink(None, srcSystem=sysid, srcComponent=190)
    return msg.pack(enc, force_mavlink1=v1)


finite = st.floats(allow_nan=True, allow_infinity=True, width=32)
valid_messages = st.one_of(
    st.builds(
        lambda c, p: M.MAVLink_command_long_message(1, 1, c, 0, *p),
        st.sampled_from([400, 176, 22, 21, 20, 511, 512, 520, 246, 0, 65535]),
        st.lists(finite, min_size=7, max_size=7),
    ),
    st.builds(
        lambda frame, mask, p: M.MAVLink_set_position_target_local_ned_message(
            0, 1, 1, frame, mask, *p
        ),
        st.integers(0, 21),
        st.integers(0, 0xFFFF),
        st.lists(finite, min_size=11, max_size=11),
    ),
    st.builds(
        lambda mode, cm: M.MAVLink_set_mode_message(1, mode, cm),
        st.integers(0, 255),
        st.integers(0, 2**32 - 1),
    ),
    st.builds(
        lambda n, v: M.MAVLink_param_set_message(1, 1, n, v, 9),
        st.text(st.characters(min_codepoint=32, max_codepoint=126), max_size=16).map(str.encode),
        finite,
    ),
    st.just(M.MAVLink_param_request_list_message(1, 1)),
    st.builds(
        lambda t, s: M.MAVLink_ping_message(t, s, 0, 0),
        st.integers(0, 2**63),
        st.integers(0, 2**32 - 1),
    ),
)


@st.composite
def junk(draw: st.DrawFn) -> bytes:
    """One datagram of garbage: random bytes, truncated, corrupted, MAVLink 1, foreign."""
    kind = draw(
        st.sampled_from(["random", "truncated", "bad_crc", "v1", "foreign", "valid", "mix"])
    )
    if kind == "random":
        return draw(st.binary(min_size=0, max_size=300))
    msg = draw(valid_messages)
    if kind == "foreign":
        for attr in ("target_system",):
            if hasattr(msg, attr):
                setattr(msg, attr, draw(st.integers(2, 255)))
    frame = _frame(msg, v1=kind == "v1")
    if kind == "truncated":
        return frame[: draw(st.integers(1, len(frame) - 1))]
    if kind == "bad_crc":
        k = draw(st.integers(1, len(frame) - 1))
        return frame[:k] + bytes([frame[k] ^ draw(st.integers(1, 255))]) + frame[k + 1 :]
    if kind == "mix":
        noise = draw(st.binary(max_size=40))
        return noise + frame + draw(st.binary(max_size=40))
    return frame


def _ping_answered(ground: socket.socket, addr: Any, seq: int) -> bool:
    enc = M.MAVLink(None, srcSystem=255, srcComponent=190)
    ping = M.MAVLink_ping_message(123456, seq, 0, 0).pack(enc)
    parser = M.MAVLink(None)
    parser.robust_parsing = True
    ground.settimeout(0.05)
    for _ in range(10):
        ground.sendto(ping, addr)
        end = time.monotonic() + 0.3
        while time.monotonic() < end:
            try:
                data, _ = ground.recvfrom(4096)
            except TimeoutError:
                continue
            for m in parser.parse_buffer(data) or []:
                if m.get_type() == "PING" and m.seq == seq:
                    return True
    return False


def test_fuzzed_input_never_crashes_nor_stalls_physics() -> None:
    port = free_port_block(1)
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as ground:
        ground.bind(("127.0.0.1", port))
        ground.settimeout(5)
        with ThreadedFleet(n=1, speed_factor=4, base_port=port, **FAST) as tf:
            _, addr = ground.recvfrom(4096)  # the vehicle talks first, like PX4
            fleet = tf.fleet
            assert fleet is not None

            @settings(max_examples=400, deadline=None, database=None,
                      suppress_health_check=list(HealthCheck))  # fmt: skip
            @given(datagram=junk())
            def send(datagram: bytes) -> None:
                ground.sendto(datagram, addr)
                assert tf.thread.is_alive() and tf.error is None

            steps = fleet.steps
            send()
            assert _ping_answered(ground, addr, 77), "vehicle stopped answering after fuzzing"
            time.sleep(0.1)
            assert fleet.steps > steps, "physics stopped stepping"
            s = fleet.stats(0)
            bad = s["garbage"] + s["bad_crc"] + s["truncated"] + s["bad_frame"]
            assert bad > 50 and s["mavlink1"] > 0 and s["foreign"] > 0, s
            assert s["handler_errors"] == 0, "the vehicle raised on some decoded message"
            assert s.get("errors", 0) == 0, "the vehicle logic caught an error of its own"
            assert fleet.step_errors == 0
            for row in fleet.truth():
                assert all(math.isfinite(x) for x in row), row


def test_spawn_layouts(tmp_path: Path) -> None:
    assert parse_spawn("grid:5", 5) == [(0, 0), (0, 5), (0, 10), (5, 0), (5, 5)]
    f = tmp_path / "spawn.yaml"
    f.write_text("- [1, 2]\n- [-3.5, 4]\n")
    assert parse_spawn(f, 2) == [(1.0, 2.0), (-3.5, 4.0)]
    with pytest.raises(FleetError, match="2 positions for 3"):
        parse_spawn(str(f), 3)


# ---------------------------------------------------------------------------- command line


@pytest.mark.parametrize(
    "args",
    [
        ["--vehicles", "0"],
        ["--origin", "47,8"],
        ["--spawn", "grid:x"],
        ["--spawn", "/nonexistent/spawn.yaml"],
        ["--speed-factor", "-1"],
        ["--flavor", "inav"],
        ["--base-port", "65535", "--vehicles", "3"],
        ["--faults", "/nonexistent/faults.yaml"],
        ["--bogus"],
    ],
)
def test_cli_bad_arguments_one_line_exit_2(args: list[str]) -> None:
    r = mock_cli(*args)
    assert r.returncode == 2, r
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and "error" in lines[0], r.stderr


def test_cli_runs_prints_urls_and_stats_on_sigterm(tmp_path: Path) -> None:
    port = free_port_block(2)
    csv = tmp_path / "t.csv"
    proc = subprocess.Popen(
        [sys.executable, "-m", "sitl_mock", "--vehicles", "2", "--base-port", str(port),
         "--speed-factor", "5", "--record", str(csv), "--record-rate", "10"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=ROOT,
    )  # fmt: skip
    try:
        assert proc.stdout is not None
        lines = [proc.stdout.readline() for _ in range(4)]
        assert f"udpin://0.0.0.0:{port + 1}" in lines[2], lines
        assert f"udpin:127.0.0.1:{port}" in lines[1], lines
        conn = mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}", dialect="common")
        hb = conn.wait_heartbeat(timeout=5)
        assert hb is not None and hb.get_srcSystem() == 1
        conn.close()
        proc.send_signal(signal.SIGTERM)
        out, err = proc.communicate(timeout=15)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == 0, err
    stats = [ln for ln in out.splitlines() if ln.startswith("sysid ")]
    assert len(stats) == 2 and "tx_msgs=" in stats[0]
    assert "physics:" in out
    rows = read_truth_csv(csv)
    assert rows and {r.sysid for r in rows} == {1, 2}


def test_no_gcs_bezier_import() -> None:
    code = (
        "import importlib, pkgutil, sys, sitl_mock\n"
        "for m in pkgutil.iter_modules(sitl_mock.__path__):\n"
        "    if m.name != '__main__': importlib.import_module('sitl_mock.' + m.name)\n"
        "print(any(m.startswith('gcs_bezier') for m in sys.modules))"
    )
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT,
                       env={**os.environ}, timeout=30)  # fmt: skip
    assert r.stdout.strip() == "False", r
