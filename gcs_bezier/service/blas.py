"""The planner's linear algebra on one thread while the service flies.

numpy's BLAS (OpenBLAS in its wheels) runs a large enough matrix product on a thread per core,
and its threads spin while they wait for the next one. In a flight the planner shares the
machine with the setpoint stream and the receive path: those threads take the cores they need.
Measured on a 2-core machine (``scripts/bench_stream.py --replan swap50``, three runs each way,
docs/benchmarks.md): with BLAS's own threads the planning worker replanned swap50 141-183 times
in 20 s, with one thread 221-278 times. A plan of swap50 on its own took 8-12% less wall time
with the threads, at twice the CPU.

:func:`one_blas_thread` holds the limit for the service's process while it flies (restored on
leaving, for a caller that embeds the service); :func:`limit_blas_threads` sets it for good in
the planning worker's own process. threadpoolctl finds whichever BLAS numpy and scipy loaded.
"""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager

from threadpoolctl import threadpool_limits

__all__ = ["limit_blas_threads", "one_blas_thread"]


def limit_blas_threads() -> None:
    """One BLAS thread in this process from now on (the planning worker's initializer)."""
    threadpool_limits(limits=1, user_api="blas")


@contextmanager
def one_blas_thread() -> Iterator[None]:
    """One BLAS thread in this process while inside; the limits before on leaving."""
    with threadpool_limits(limits=1, user_api="blas"):
        yield
