"""Time for a simulated world that shares its process with the ground station: wall time less
the time the process waited for a CPU.

The mock's vehicles and the service under test run in one process (the test suite), the
vehicles usually sped up. On a busy machine that process is *runnable but not running* for
tens to hundreds of milliseconds at a time. When it runs again the physics catches up, and
the vehicles have flown those instants on setpoints the ground never had the chance to send,
stretched by the speed factor: 0.3 s of waiting at 3x is almost a second of flight
unattended. A real vehicle does not stop while the ground waits, but neither does it stop
because *its simulator's* machine is busy; in one process the two cannot be told apart.

Linux counts, per thread, the time it waited on a run queue (``/proc/<pid>/task/<tid>/
schedstat``, second field, nanoseconds; the kernel's ``Documentation/scheduler/
sched-stats.rst``). This clock is ``time.monotonic()`` less that wait of the event loop's
thread: it stands still while the loop could not run, and runs at the wall's rate otherwise,
while the process computes, blocks or sleeps. So a busy machine slows a flight down instead
of making it stray, and a service that blocks its own loop is still seen to be late.

:func:`stall_free_time` installs it as ``time.monotonic`` (which asyncio's loop reads) for
one process; where the kernel does not count run-queue waits, it takes none out.

The simulator's own work can be taken out too (:meth:`StallFreeClock.exclude`): the mock's
fleet does it for a physics step that starts behind its schedule, the share of the loop that
the vehicles' own computers would have done (docs/sitl-mock.md).
"""

from __future__ import annotations

import contextlib
import os
import threading
import time
from collections.abc import Callable, Iterator

__all__ = ["REFRESH", "StallFreeClock", "installed", "stall_free_time"]

#: wall s between two reads of the kernel's count: read on every call, the clock cost a
#: sixth of the CPU a 50-vehicle flight uses (a pread of /proc per time.monotonic); a wait
#: shows within this much of the thread's running again
REFRESH = 0.001


class StallFreeClock:
    """``monotonic()`` less the run-queue wait of one thread since this clock was made.

    Never goes back: a thread reading it while the watched thread waits on a run queue sees
    the wait only once that thread runs again, and the clock then stands still until the wall
    has caught up with what it already returned. The count is read at most every
    ``refresh`` wall seconds.
    """

    def __init__(
        self,
        thread: threading.Thread | None = None,
        wall: Callable[[], float] = time.monotonic,
        refresh: float = REFRESH,
        *,
        count_waits: bool = True,
    ) -> None:
        tid = (thread or threading.main_thread()).native_id
        self._fd: int | None = None
        if count_waits:
            try:
                self._fd = os.open(f"/proc/self/task/{tid}/schedstat", os.O_RDONLY)
                self._read_wait()
            except (OSError, IndexError, ValueError):  # no run-queue statistics here
                self.close()
        #: whether run-queue waits are taken out (else only :meth:`exclude`'s work)
        self.counts_waits = self._fd is not None
        self._wall = wall
        self.refresh = refresh
        self._wait0 = self._read_wait()
        self._waited = 0.0
        self.excluded = 0.0  # s of the simulator's work taken out (:meth:`exclude`)
        self._read_at = -float("inf")
        self._last = -float("inf")

    def _read_wait(self) -> int:
        if self._fd is None:
            return 0
        # fields: time on the CPU, time waiting on a run queue (ns), timeslices
        return int(os.pread(self._fd, 64, 0).split()[1])

    def waited(self) -> float:
        """Seconds the thread has waited for a CPU since this clock was made."""
        return (self._read_wait() - self._wait0) * 1e-9

    def monotonic(self) -> float:
        w = self._wall()
        if not w - self._read_at < self.refresh:
            self._waited = self.waited()
            self._read_at = w
        t = w - self._waited - self.excluded
        if t < self._last:
            return self._last
        self._last = t
        return t

    def exclude(self, seconds: float) -> None:
        """Take ``seconds`` of work out of this clock: it stands still until the wall has
        made them up (the simulator's physics when it runs behind, :class:`~sitl_mock.fleet.
        MockFleet`)."""
        if seconds > 0.0:
            self.excluded += seconds

    def monotonic_ns(self) -> int:
        return int(self.monotonic() * 1e9)

    def close(self) -> None:
        if self._fd is not None:
            os.close(self._fd)
            self._fd = None


@contextlib.contextmanager
def stall_free_time() -> Iterator[StallFreeClock]:
    """Within the block, ``time.monotonic`` and ``time.monotonic_ns`` of this process are a
    :class:`StallFreeClock` of the main thread; yields it. Where the kernel keeps no run-queue
    statistics it takes out only the simulator's excluded work (``counts_waits`` False)."""
    wall, wall_ns = time.monotonic, time.monotonic_ns
    clock = StallFreeClock(wall=wall)
    clock.monotonic()
    time.monotonic, time.monotonic_ns = clock.monotonic, clock.monotonic_ns  # type: ignore[assignment]
    global _installed
    outer, _installed = _installed, clock
    try:
        yield clock
    finally:
        time.monotonic, time.monotonic_ns = wall, wall_ns  # type: ignore[assignment]
        _installed = outer
        clock.close()


_installed: StallFreeClock | None = None


def installed() -> StallFreeClock | None:
    """The clock :func:`stall_free_time` has installed, if any (None: the wall's)."""
    return _installed
