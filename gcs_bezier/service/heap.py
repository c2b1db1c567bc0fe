"""The cyclic garbage collector kept off the flight's event loop.

A full (generation 2) collection walks every object the process holds, and the event loop that
streams setpoints and reads positions stands still meanwhile: measured on a 2-core test
machine, 13 ms for the ~64,000 objects a ``fly`` process holds after its imports
(``scripts/bench_gc.py``), but 0.10-0.55 s in a full test session whose heap has grown to
170,000-200,000 objects, as a long-running process's may. A drone at 3 m/s covers 0.3-1.6 m in
such a stall on stale setpoints (five times that on a mock sped up five times). :func:`frozen_heap`
moves everything alive into the permanent generation (:func:`gc.freeze`), so that collections
during the flight walk only what the flight itself allocates; on leaving, the heap is handed
back to the collector (:func:`gc.unfreeze`). Nothing is collected on entry (that would be the
stall itself): cycles already dead wait, frozen, until the flight is over.
"""

from __future__ import annotations

import gc
from collections.abc import Iterator
from contextlib import contextmanager

__all__ = ["frozen_heap"]

_depth = 0


@contextmanager
def frozen_heap() -> Iterator[None]:
    """Freeze what is alive now (again on every nested entry, so that what was built in
    between is frozen too); the outermost exit unfreezes."""
    global _depth
    gc.freeze()
    _depth += 1
    try:
        yield
    finally:
        _depth -= 1
        if _depth == 0:
            gc.unfreeze()
