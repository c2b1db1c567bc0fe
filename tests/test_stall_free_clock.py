"""The stall-free clock: wall time less the main thread's run-queue wait."""

from __future__ import annotations

import os
import threading
import time

import pytest

from sitl_mock.stall_free_clock import StallFreeClock, stall_free_time

needs_schedstat = pytest.mark.skipif(
    not os.path.exists(f"/proc/self/task/{threading.main_thread().native_id}/schedstat"),
    reason="the kernel keeps no run-queue statistics here",
)


def _real() -> float:
    """The wall's monotonic clock (the suite runs on a stall-free one)."""
    return time.clock_gettime(time.CLOCK_MONOTONIC)


class _Wall:
    """A wall clock the test moves by hand."""

    def __init__(self) -> None:
        self.t = 100.0

    def __call__(self) -> float:
        return self.t


@needs_schedstat
def test_the_clock_is_the_wall_less_the_wait_and_never_goes_back() -> None:
    wall = _Wall()
    clock = StallFreeClock(wall=wall)
    waits = iter([0, 0, 300_000_000, 300_000_000, 300_000_000])
    base = clock._wait0
    clock._read_wait = lambda: base + next(waits)  # type: ignore[method-assign]
    try:
        assert clock.monotonic() == 100.0
        wall.t = 100.5
        assert clock.monotonic() == 100.5
        # the loop waited 0.3 s of the last 0.4 s for a CPU: the clock moved 0.1 s
        wall.t = 100.9
        assert clock.monotonic() == pytest.approx(100.6)
        # read from another thread before the wait was counted, the clock ran ahead to 100.6;
        # once it is counted, it stands still rather than going back
        wall.t = 100.8
        assert clock.monotonic() == pytest.approx(100.6)
        wall.t = 101.0
        assert clock.monotonic() == pytest.approx(100.7)
    finally:
        clock.close()


@needs_schedstat
def test_the_kernels_count_is_read_at_most_once_per_refresh() -> None:
    """Many reads within ``refresh`` of the wall cost one read of /proc; a wait counted
    meanwhile shows at the first read after it."""
    wall = _Wall()
    clock = StallFreeClock(wall=wall, refresh=0.001)
    reads: list[int] = []
    base = clock._wait0

    def read() -> int:
        reads.append(1)
        return base + (0 if wall.t < 100.01 else 5_000_000)

    clock._read_wait = read  # type: ignore[method-assign]
    try:
        for i in range(100):
            wall.t = 100.0 + i * 1e-6
            clock.monotonic()
        assert len(reads) == 1
        wall.t = 100.02  # the loop waited 5 ms for a CPU in the last 20
        assert clock.monotonic() == pytest.approx(100.015)
        assert len(reads) == 2
    finally:
        clock.close()


@needs_schedstat
def test_sleeping_and_computing_both_count_as_time() -> None:
    """Only waiting for a CPU is taken out: a thread that sleeps or computes is on time (a
    service that blocks its own loop is seen to be late)."""
    clock = StallFreeClock(wall=_real)
    try:
        t0, w0 = clock.monotonic(), _real()
        time.sleep(0.05)
        end = _real() + 0.05
        while _real() < end:
            pass
        elapsed, wall = clock.monotonic() - t0, _real() - w0
        assert wall - elapsed == pytest.approx(clock.waited(), abs=1e-3)
        assert clock.waited() < wall
    finally:
        clock.close()


@needs_schedstat
def test_the_wait_is_the_kernels_run_queue_delay() -> None:
    """A thread kept from a CPU by busy processes accumulates run-queue wait; the clock loses
    exactly that (the busy processes are this test's own, bounded in time)."""
    import subprocess
    import sys

    n = (os.cpu_count() or 1) + 1
    spin = "import time\nend = time.monotonic() + 1.5\nwhile time.monotonic() < end: pass"
    procs = [subprocess.Popen([sys.executable, "-c", spin]) for _ in range(n)]
    clock = StallFreeClock(wall=_real)
    try:
        w0, t0 = _real(), clock.monotonic()
        end = w0 + 0.8
        while _real() < end:
            pass
        lost = (_real() - w0) - (clock.monotonic() - t0)
        assert lost == pytest.approx(clock.waited(), abs=2e-3)
        assert lost > 0.05  # n + 1 busy threads on n cores: this one waited
    finally:
        clock.close()
        for p in procs:
            p.wait(timeout=10)


def test_installed_it_is_the_process_monotonic_and_then_restored() -> None:
    wall = time.monotonic
    with stall_free_time() as clock:
        assert clock is not None
        assert time.monotonic == clock.monotonic
        assert abs(time.monotonic_ns() * 1e-9 - time.monotonic()) < 0.01
    assert time.monotonic is wall


def test_excluded_work_stops_the_clock_until_the_wall_makes_it_up() -> None:
    """Also where the kernel counts no run-queue waits (or the clock is told not to)."""
    wall = _Wall()
    clock = StallFreeClock(wall=wall, count_waits=False)
    assert not clock.counts_waits and clock.waited() == 0.0
    try:
        assert clock.monotonic() == 100.0
        wall.t = 100.2
        clock.exclude(0.15)  # the simulator's share of the last 0.2 s
        assert clock.monotonic() == pytest.approx(100.05)
        wall.t = 100.3
        clock.exclude(-1.0)  # nothing to take out: ignored
        assert clock.monotonic() == pytest.approx(100.15)
        clock.exclude(0.2)  # taken out after the clock was read: it stands still, not back
        assert clock.monotonic() == pytest.approx(100.15)
        wall.t = 100.6
        assert clock.monotonic() == pytest.approx(100.25)
    finally:
        clock.close()


def _fly_one_blocked(block: float) -> tuple[dict[str, float], float]:
    """One mock vehicle at real time whose loop is kept busy for ``block`` wall s: its timing,
    and the CPU time of the blocking."""
    import asyncio

    from sitl_mock import MockFleet, free_port_block

    async def main() -> tuple[dict[str, float], float]:
        async with MockFleet(1, base_port=free_port_block(1), spawn="grid:5") as fleet:
            await asyncio.sleep(0.2)
            cpu, end = time.thread_time(), _real() + block
            while _real() < end:  # the ground's own work, on the loop the vehicles share
                pass
            cpu = time.thread_time() - cpu
            await asyncio.sleep(0.2)
            return fleet.timing(), cpu

    return asyncio.run(asyncio.wait_for(main(), 20.0))


def test_a_physics_step_behind_schedule_is_left_out_of_the_installed_clock() -> None:
    """The vehicles' physics, once behind its schedule, is taken out of the stall-free clock
    (the vehicles' own computers would have run it); the ground's blocking stays in."""
    from sitl_mock.stall_free_clock import installed

    clock = installed()
    assert clock is not None  # the suite's own (tests/conftest.py)
    before, cpu = clock.excluded, time.thread_time()
    tm, blocked = _fly_one_blocked(0.15)
    cpu = time.thread_time() - cpu
    assert tm["late_steps"] > 0 and tm["excluded_steps"] > 0
    taken = clock.excluded - before
    assert 0.0 < taken < tm["excluded_steps"] * 0.05  # CPU of those steps, not wall time
    # the blocking is not taken out: what was is CPU time of this thread besides it
    assert blocked > 0.0 and taken + blocked <= cpu + 1e-3
    with stall_free_time() as inner:
        assert installed() is inner
    assert installed() is clock
