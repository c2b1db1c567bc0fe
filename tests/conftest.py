"""Session-wide test settings."""

from __future__ import annotations

import asyncio
import os
import tempfile
from collections.abc import Awaitable, Callable
from typing import Any

import pytest

from sitl_mock.stall_free_clock import stall_free_time

# MAVLink signing persists each key's last outgoing timestamp (gcs_bezier/link/signing.py):
# the tests' keys must not leave files in the user's state directory
os.environ["GCS_BEZIER_STATE_DIR"] = tempfile.mkdtemp(prefix="gcs-bezier-test-state-")

# One BLAS thread per test process: the suite runs in several workers on a 2-core machine, and
# a planner test's OpenBLAS threads on both cores would stall another worker's flight (whose
# mock vehicles fly in real time)
for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")


def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    """The minutes-long flights first (marker ``long_flight``), so that the workers do not
    wait for them at the end of the suite."""
    items.sort(key=lambda item: item.get_closest_marker("long_flight") is None)


@pytest.fixture(scope="session", autouse=True)
def _stall_free_time() -> Any:
    """The suite's flights share their process with the mock vehicles they fly, sped up: on a
    busy machine, the time the process waits for a CPU is taken out of its clock, so that load
    slows a flight down rather than letting its vehicles fly unattended while the ground waits
    (sitl_mock/stall_free_clock.py). Processes the tests start keep the wall's clock."""
    with stall_free_time() as clock:
        yield clock


@pytest.fixture
def until_mission_time() -> Callable[[Any, asyncio.Task[Any], float], Awaitable[None]]:
    """``await until_mission_time(service, flight, t)``: wait until ``service``'s mission clock
    (flying as the task ``flight``) reaches mission time ``t``; the flight ending first fails
    the test with its result."""

    async def wait(service: Any, flight: asyncio.Task[Any], t: float) -> None:
        while (now := service.stream.mission_time() if service.stream else None) is None or (
            now - service.mission_start < t
        ):
            assert not flight.done(), flight.result()
            await asyncio.sleep(0.005)

    return wait


@pytest.fixture
def fly_configs(monkeypatch: pytest.MonkeyPatch) -> list[Any]:
    """The ``FlightConfig`` each ``gcs-bezier fly`` of the test hands the service, in order;
    the flight itself is not flown (cancelled at once: the command exits 130)."""
    import gcs_bezier.service as service

    seen: list[Any] = []

    async def fake_fly(mission: Any, config: Any, **kw: Any) -> Any:
        seen.append(config)
        raise asyncio.CancelledError

    monkeypatch.setattr(service, "fly_mission", fake_fly)
    return seen
