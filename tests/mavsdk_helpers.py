"""What the MAVSDK tests share (not a test module): a mavsdk_server per test, the first item
of a telemetry stream that passes a test, and the systems discovered."""

from __future__ import annotations

import asyncio
import time
from collections.abc import AsyncIterator, Callable
from typing import Any

from mavsdk.asyncio import ComponentType, Configuration, Mavsdk, System

MAVSDK_SPEED = 3.0  # MAVSDK's own timers run on the wall clock: keep the sim close to it


async def first(gen: AsyncIterator[Any], cond: Callable[[Any], bool], timeout: float) -> Any:
    """First item of an async generator satisfying cond, within timeout wall seconds."""

    async def scan() -> Any:
        async for item in gen:
            if cond(item):
                return item
        raise AssertionError("subscription ended")

    try:
        return await asyncio.wait_for(scan(), timeout)
    finally:
        await gen.aclose()


async def systems(mavsdk: Mavsdk, n: int, timeout: float = 15.0) -> dict[int, System]:
    """The n autopilots MAVSDK discovered, by system id."""
    end = time.monotonic() + timeout
    while True:
        found = {}
        for s in await mavsdk.get_systems():
            if await s.has_autopilot() and await s.is_connected():
                found[await s.get_system_id()] = s
        if len(found) >= n:
            return found
        if time.monotonic() > end:
            raise TimeoutError(f"MAVSDK found {sorted(found)}, expected {n} autopilots")
        await asyncio.sleep(0.1)


async def mavsdk_server(urls: list[str]) -> Mavsdk:
    config = Configuration.create_with_component_type(ComponentType.GROUND_STATION)
    mavsdk = Mavsdk(config)
    for url in urls:
        await mavsdk.add_any_connection(url)
    return mavsdk
