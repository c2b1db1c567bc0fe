"""Stopping a helper task without swallowing the caller's own cancellation."""

from __future__ import annotations

import asyncio
from typing import Any

__all__ = ["stop_task"]


async def stop_task(task: asyncio.Future[Any]) -> None:
    """Cancel ``task`` and wait until it has ended. ``await task`` in a
    ``suppress(CancelledError)`` would also swallow a cancellation of the caller that arrives
    meanwhile (a second Ctrl-C, which must stop the flight at once); this does not."""
    task.cancel()
    await asyncio.wait([task])
    if not task.cancelled():
        task.exception()  # retrieved: an error on its way out is not reported as unretrieved
