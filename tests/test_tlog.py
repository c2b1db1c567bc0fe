"""``.tlog`` files (gcs_bezier/link/tlog.py): the format MAVProxy and QGroundControl replay, and
the one ``fly --log DIR`` writes beside flight.jsonl, read back with pymavlink."""

from __future__ import annotations

import asyncio
import struct
import time
from collections.abc import Coroutine
from pathlib import Path
from typing import Any

from flights import ORIGIN, example_data
from pymavlink import mavutil
from pymavlink.dialects.v20 import common as M

from gcs_bezier.link import TLOG_NAME, TlogWriter
from gcs_bezier.mission import parse_mission
from gcs_bezier.service import FlightConfig, FlightService, Outcome
from sitl_mock import MockFleet, free_port_block

SPEED = 5.0
# the ideal vehicle model (it follows its setpoints without PX4's lag, so no lag
# compensation): these tests are about the links, not about how a vehicle tracks
FAST = dict(estimate_delay=0.2, spool_up=0.2, spawn="grid:5", model="ideal")


def run(coro: Coroutine[Any, Any, Any], timeout: float = 60.0) -> Any:
    return asyncio.run(asyncio.wait_for(coro, timeout))


def read_tlog(path: Path) -> list[tuple[float, Any]]:
    """(timestamp, message) of every record, as pymavlink's tlog reader gives them."""
    conn = mavutil.mavlink_connection(str(path), dialect="common")
    out = []
    try:
        while (m := conn.recv_msg()) is not None:
            if m.get_type() != "BAD_DATA":
                out.append((m._timestamp, m))
    finally:
        conn.close()
    return out


def test_records_are_a_big_endian_microsecond_stamp_then_the_frame(tmp_path: Path) -> None:
    enc = M.MAVLink(None, srcSystem=1, srcComponent=1)
    hb = bytes(M.MAVLink_heartbeat_message(2, 12, 0, 0, 4, 3).pack(enc))
    path = tmp_path / "x.tlog"
    with TlogWriter(path) as tlog:
        tlog.write(hb, when=1_700_000_000.25)
        tlog.write(hb, when=1_700_000_000.0)  # a clock step back: the order is kept
    raw = path.read_bytes()
    n = len(hb)
    assert len(raw) == 2 * (8 + n) and tlog.frames == 2
    assert struct.unpack(">Q", raw[:8])[0] == 1_700_000_000_250_000
    assert raw[8 : 8 + n] == hb and raw[16 + n :] == hb
    assert struct.unpack(">Q", raw[8 + n : 16 + n])[0] == 1_700_000_000_250_000
    (t, m), (t2, _) = read_tlog(path)
    assert m.get_type() == "HEARTBEAT" and m.get_srcSystem() == 1
    assert t == t2 == 1_700_000_000.25


def test_a_flight_log_holds_every_link_in_a_tlog_pymavlink_reads(tmp_path: Path) -> None:
    """Three drones, flown until the mission clock runs, then stopped: DIR/flight.tlog has
    every vehicle's HEARTBEATs and the ground's setpoints to each, in time order."""

    async def main() -> float:
        n = 3
        port = free_port_block(n)
        cfg = FlightConfig(
            speed_factor=SPEED, connect_timeout=5.0, clamp_limits=True, lag_compensation=False,
            log_dir=tmp_path,
        )  # fmt: skip
        async with MockFleet(n, speed_factor=SPEED, base_port=port, origin=ORIGIN, **FAST):
            t0 = time.time()
            service = FlightService(parse_mission(example_data(port, n)), cfg, say=lambda s: None)
            flight = asyncio.create_task(service.run())
            # stopped early in the flight: a busy machine's tracking errors must not end it
            while service.stream is None or (service.stream.mission_time() or -1.0) < 0.5:
                assert not flight.done(), flight.result()
                await asyncio.sleep(0.01)
            service.request_abort("test: enough", Outcome.INTERRUPTED)
            result = await flight
            assert result.outcome is Outcome.INTERRUPTED, result.reason
        return t0

    t0 = run(main())
    records = read_tlog(tmp_path / TLOG_NAME)
    stamps = [t for t, _ in records]
    assert stamps == sorted(stamps) and t0 - 1.0 < stamps[0] < stamps[-1] < time.time()
    beats = {m.get_srcSystem() for _, m in records if m.get_type() == "HEARTBEAT"}
    assert {1, 2, 3, 254} <= beats  # every vehicle's and the ground's own (sent)
    sp = [m for _, m in records if m.get_type() == "SET_POSITION_TARGET_LOCAL_NED"]
    assert {m.target_system for m in sp} == {1, 2, 3}
    assert {m.get_srcSystem() for m in sp} == {254}
    per_drone = [sum(m.target_system == s for m in sp) for s in (1, 2, 3)]
    assert min(per_drone) > 20, per_drone  # the start hold and the plan, at 20 Hz and more
    assert any(m.get_type() == "LOCAL_POSITION_NED" for _, m in records)
