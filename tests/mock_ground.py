"""What the mock's wire-level tests share (not a test module): a raw pymavlink ground
station (:class:`Gcs`), a mock fleet in a thread of its own, the mock's command line, its fast
settings and a bounded runner."""

from __future__ import annotations

import asyncio
import subprocess
import sys
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from pymavlink import mavutil
from pymavlink.dialects.v20 import common as mavlink

from sitl_mock import MockFleet

M = mavlink
ROOT = Path(__file__).resolve().parents[1]

PX4_OFFBOARD = 6 << 16
ARMED = M.MAV_MODE_FLAG_SAFETY_ARMED
# Sub-mode of AUTO in PX4's custom_mode (bits 24-31): 2 takeoff, 3 loiter, 6 land.
PX4_AUTO = 4 << 16

POS_ONLY = 0b0000_1111_1111_1000  # ignore velocity, acceleration, yaw, yaw rate
POS_VEL_ACC = 0b0000_1100_0000_0000  # position + velocity + acceleration, no yaw / yaw rate


class Gcs:
    """A minimal ground station on pymavlink's mavutil, polled from asyncio (non-blocking)."""

    def __init__(self, fleet: MockFleet, i: int) -> None:
        self.fleet = fleet
        self.sysid = i + 1
        self.conn = mavutil.mavlink_connection(
            fleet.url(i, "pymavlink"), source_system=255, source_component=190, dialect="common"
        )
        self.log: list[tuple[float, Any]] = []
        self.last: dict[str, Any] = {}
        self._task: asyncio.Task[None] | None = None
        self._stream: asyncio.Task[None] | None = None
        self._setpoint: Callable[[float], tuple[Any, ...]] | None = None
        self._next_hb = 0.0

    async def __aenter__(self) -> Gcs:
        self._task = asyncio.create_task(self._reader())
        return self

    async def __aexit__(self, *exc: object) -> None:
        for t in (self._stream, self._task):
            if t is not None:
                t.cancel()
                try:
                    await t
                except asyncio.CancelledError:
                    pass
        self.conn.close()

    def pump(self) -> None:
        """Read every message available now."""
        while True:
            try:
                m = self.conn.recv_msg()
            except (ConnectionError, OSError):
                return
            if m is None:
                return
            if m.get_type() == "BAD_DATA" or m.get_srcSystem() != self.sysid:
                continue
            self.log.append((self.fleet.now(), m))
            self.last[m.get_type()] = m

    async def _reader(self) -> None:
        while True:
            self.pump()
            now = self.fleet.now()
            if now >= self._next_hb and self.conn.mav is not None and self._heard():
                self._next_hb = now + 1.0
                self.conn.mav.heartbeat_send(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, 0)
            await asyncio.sleep(0.001)

    def _heard(self) -> bool:
        return bool(self.log) or self.fleet.transport == "tcp"

    @property
    def mav(self) -> Any:
        """The pymavlink encoder of the ground side."""
        return self.conn.mav

    async def wait(
        self, mtype: str, cond: Callable[[Any], bool] = lambda m: True, timeout: float = 10.0
    ) -> Any:
        """The first message of a type received from now on that satisfies cond."""
        start = len(self.log)
        end = self.fleet.now() + timeout
        wall_end = time.monotonic() + timeout / self.fleet.speed_factor + 10.0
        while True:
            while start < len(self.log):
                m = self.log[start][1]
                start += 1
                if m.get_type() == mtype and cond(m):
                    return m
            if self.fleet.now() > end or time.monotonic() > wall_end:
                raise TimeoutError(f"no {mtype} matching within {timeout} sim s")
            await asyncio.sleep(0.001)

    async def command(self, cmd: int, *params: float, timeout: float = 3.0) -> int:
        """COMMAND_LONG; returns the COMMAND_ACK result."""
        p = [*params, 0, 0, 0, 0, 0, 0, 0][:7]
        self.mav.command_long_send(self.sysid, 1, cmd, 0, *p)
        ack = await self.wait("COMMAND_ACK", lambda m: m.command == cmd, timeout)
        return ack.result

    async def heartbeat(self, cond: Callable[[Any], bool], timeout: float = 10.0) -> Any:
        """The first HEARTBEAT from now on that satisfies cond."""
        return await self.wait("HEARTBEAT", cond, timeout)

    def send_setpoint(self, x: float, y: float, z: float, vx=0.0, vy=0.0, vz=0.0, ax=0.0,
                      ay=0.0, az=0.0, mask: int = POS_ONLY) -> None:  # fmt: skip
        """One SET_POSITION_TARGET_LOCAL_NED in MAV_FRAME_LOCAL_NED."""
        t = int(self.fleet.now() * 1000) & 0xFFFFFFFF
        self.mav.set_position_target_local_ned_send(
            t, self.sysid, 1, M.MAV_FRAME_LOCAL_NED, mask, x, y, z, vx, vy, vz, ax, ay, az, 0, 0
        )

    def stream(self, setpoint: Callable[[float], tuple[Any, ...]], rate: float = 20.0) -> None:
        """Send setpoint(t) at ``rate`` Hz sim until stop_stream(); (x, y, z, vx..az, mask)."""
        self._setpoint = setpoint

        async def run() -> None:
            while True:
                assert self._setpoint is not None
                self.send_setpoint(*self._setpoint(self.fleet.now()))
                await self.fleet.sleep(1.0 / rate)

        if self._stream is None:
            self._stream = asyncio.create_task(run())

    async def stop_stream(self) -> None:
        """Stop the setpoint stream."""
        if self._stream is not None:
            self._stream.cancel()
            try:
                await self._stream
            except asyncio.CancelledError:
                pass
            self._stream = None

    def local(self) -> tuple[float, float, float]:
        """Last LOCAL_POSITION_NED (x, y, z)."""
        m = self.last["LOCAL_POSITION_NED"]
        return m.x, m.y, m.z

    def armed(self) -> bool:
        """Armed according to the last HEARTBEAT."""
        return bool(self.last["HEARTBEAT"].base_mode & ARMED)


async def wait_estimate(gcs: Gcs, timeout: float = 20.0) -> None:
    """Wait until the vehicle reports a position (LOCAL_POSITION_NED arrives)."""
    await gcs.wait("LOCAL_POSITION_NED", timeout=timeout)


async def arm_when_ready(gcs: Gcs, timeout: float = 20.0) -> None:
    """Arm, retrying while the vehicle says it is not ready yet (as a ground station would)."""
    end = gcs.fleet.now() + timeout
    while True:
        res = await gcs.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1)
        if res == M.MAV_RESULT_ACCEPTED:
            await gcs.heartbeat(lambda m: m.base_mode & ARMED, timeout=3)
            return
        if gcs.fleet.now() > end:
            raise TimeoutError(f"arming refused until the end: result {res}")
        await gcs.fleet.sleep(0.5)


FAST = dict(estimate_delay=0.2, spool_up=0.2)


def run(coro: Any, timeout: float = 60.0) -> Any:
    """Run a coroutine with a hard wall-clock bound."""
    return asyncio.run(asyncio.wait_for(coro, timeout))


class ThreadedFleet:
    """A MockFleet running in its own thread and loop, so that hypothesis can drive it."""

    def __init__(self, **kw: Any) -> None:
        self.kw = kw
        self.fleet: MockFleet | None = None
        self.loop: asyncio.AbstractEventLoop | None = None
        self._stop: asyncio.Event | None = None
        self._ready = threading.Event()
        self.error: BaseException | None = None
        self.thread = threading.Thread(target=self._main, daemon=True)

    def _main(self) -> None:
        async def body() -> None:
            self.loop = asyncio.get_running_loop()
            self._stop = asyncio.Event()
            async with MockFleet(**self.kw) as fleet:
                self.fleet = fleet
                self._ready.set()
                await self._stop.wait()

        try:
            asyncio.run(body())
        except BaseException as e:  # noqa: BLE001 - reported by the test
            self.error = e
            self._ready.set()

    def __enter__(self) -> ThreadedFleet:
        self.thread.start()
        assert self._ready.wait(10), "fleet did not start"
        if self.error:
            raise self.error
        return self

    def __exit__(self, *exc: object) -> None:
        if self.loop is not None and self._stop is not None:
            self.loop.call_soon_threadsafe(self._stop.set)
        self.thread.join(10)
        assert not self.thread.is_alive(), "fleet did not stop"


def mock_cli(*args: str, **kw: Any) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "sitl_mock", *args],
        capture_output=True,
        text=True,
        timeout=30,
        cwd=ROOT,
        **kw,
    )


IDEAL_FAST = dict(estimate_delay=0.2, spool_up=0.2, model="ideal")
