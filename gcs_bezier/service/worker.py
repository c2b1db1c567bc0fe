"""Planning in flight off the service's interpreter: one worker process per flight.

A replan of a large fleet is tens of milliseconds of numpy, scipy and QP solving. Run in a
thread, it shares the interpreter lock with the setpoint stream and the receive path, so the
stream misses ticks and a replan's time depends on what else the process does (the switch
lead it was given is then a guess). Run here, in its own process, it takes a core of its own.

The process is forked from a fork server that has the planner imported once per service
process (``forkserver``; ``spawn`` where there is none), so a flight's worker is ready in
milliseconds, and runs its linear algebra on one thread (``blas.py``). Until it is ready the
same calls run in a thread, as before: slower to the stream, never lost. A job whose process
dies is not run again here (what killed the process would kill the service): it raises
:class:`WorkerDied`, and a new process is started.
"""

from __future__ import annotations

import asyncio
import functools
import logging
import multiprocessing
import threading
from collections.abc import Callable
from concurrent.futures import Future, ProcessPoolExecutor
from concurrent.futures.process import BrokenProcessPool
from typing import Any, TypeVar

from ..errors import GcsBezierError
from .blas import limit_blas_threads

__all__ = ["PlanningWorker", "WorkerDied"]

log = logging.getLogger(__name__)

T = TypeVar("T")

RESTARTS = 3  # new processes after one died; then every call runs in a thread


class WorkerDied(GcsBezierError, RuntimeError):
    """The planning process died while it ran a job (the job's result is lost)."""


#: what the worker imports before its first job (what a replan and its check need)
PRELOAD = ["gcs_bezier.planner.replan", "gcs_bezier.planner.braking"]


def _ready() -> bool:
    """The worker's first job: importing the planner (preloaded by the fork server)."""
    import gcs_bezier.planner.braking  # noqa: F401
    import gcs_bezier.planner.replan  # noqa: F401

    return True


def _spawn(pool: ProcessPoolExecutor, warm: Future[bool]) -> None:
    """Start ``pool``'s process; ``warm`` done when it has the planner imported."""
    try:
        job = pool.submit(_ready)
    except Exception as exc:  # whatever stopped it, the calls go to threads
        warm.set_exception(exc)
        return

    def done(f: Future[bool]) -> None:
        exc = f.exception()
        if exc is not None:
            warm.set_exception(exc)
        else:
            warm.set_result(f.result())

    job.add_done_callback(done)


def _context() -> multiprocessing.context.BaseContext:
    try:
        ctx = multiprocessing.get_context("forkserver")
    except ValueError:  # no fork server on this platform
        return multiprocessing.get_context("spawn")
    ctx.set_forkserver_preload(PRELOAD)
    return ctx


class PlanningWorker:
    """One process for a flight's plans: :meth:`start`, then ``await call(fn, ...)``."""

    def __init__(self) -> None:
        self._pool: ProcessPoolExecutor | None = None
        self._warm: Future[bool] | None = None
        self.deaths = 0  # processes that died under a job
        self.broken = False  # no process (none could start, or too many died): threads only
        self.last_where = ""  # where the last call ran: "process" or "thread"

    def start(self) -> None:
        """Start the process and its imports in the background (idempotent): from a thread,
        since the first start of the fork server blocks until it has imported the planner."""
        if self._pool is not None or self.broken:
            return
        try:
            self._pool = ProcessPoolExecutor(
                max_workers=1, mp_context=_context(), initializer=limit_blas_threads
            )
        except (OSError, RuntimeError) as exc:  # no processes here: plan in threads
            log.warning("planning worker not started (%s): planning in a thread", exc)
            self._pool, self.broken = None, True
            return
        self._warm = Future()
        threading.Thread(
            target=_spawn, args=(self._pool, self._warm), name="planning-worker", daemon=True
        ).start()

    @property
    def ready(self) -> bool:
        """The process is up with the planner imported."""
        w = self._warm
        return (
            not self.broken
            and w is not None
            and w.done()
            and not w.cancelled()
            and w.exception() is None
        )

    async def wait_ready(self, timeout: float) -> bool:
        """Wait up to ``timeout`` wall s for :attr:`ready`."""
        if self._warm is None or self.broken:
            return False
        try:
            await asyncio.wait_for(asyncio.shield(asyncio.wrap_future(self._warm)), timeout)
        except (TimeoutError, BrokenProcessPool, OSError):
            return False
        return self.ready

    async def call(self, fn: Callable[..., T], *args: Any, **kwargs: Any) -> T:
        """``fn(*args, **kwargs)`` in the worker when it is ready, else in a thread; the
        arguments and the result are pickled (module-level functions and plain data)."""
        job = functools.partial(fn, *args, **kwargs)
        if self.ready:
            assert self._pool is not None
            self.last_where = "process"
            try:
                return await asyncio.get_running_loop().run_in_executor(self._pool, job)
            except BrokenProcessPool:
                self._died()
                raise WorkerDied("the planning process died") from None
        self.last_where = "thread"
        return await asyncio.to_thread(job)

    def _died(self) -> None:
        self.deaths += 1
        self.close()
        if self.deaths > RESTARTS:
            log.warning("planning worker died %d times: planning in a thread", self.deaths)
            self.broken = True
        else:
            log.warning("planning worker died: starting another")
            self.start()

    def close(self) -> None:
        """Stop the process (a job still running is finished first, in the background)."""
        pool, self._pool, self._warm = self._pool, None, None
        if pool is not None:
            pool.shutdown(wait=False, cancel_futures=True)
