"""The planner's linear algebra on one thread while the service flies (gcs_bezier/service/blas.py):
in the service's process for the flight, restored after it, and for good in the planning
worker's process, whatever numpy's BLAS would start on its own."""

from __future__ import annotations

import os
import subprocess
import sys
from typing import Any

import pytest
from flights import FAST, ORIGIN, SPEED, config, example_data, run
from threadpoolctl import threadpool_info, threadpool_limits

from gcs_bezier.mission import parse_mission
from gcs_bezier.service import FlightService, Outcome, planning
from gcs_bezier.service.blas import one_blas_thread
from sitl_mock import MockFleet, free_port_block

SUITE_BLAS_VARS = ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")  # conftest.py


def blas_threads() -> list[int]:
    """The thread count of every BLAS library this process has loaded."""
    return [lib["num_threads"] for lib in threadpool_info() if lib["user_api"] == "blas"]


needs_blas = pytest.mark.skipif(not blas_threads(), reason="numpy loaded no BLAS library here")
needs_cores = pytest.mark.skipif(
    (os.cpu_count() or 1) < 2, reason="one core: BLAS starts one thread of its own anyway"
)


@needs_blas
def test_one_blas_thread_inside_and_the_limits_before_after() -> None:
    with threadpool_limits(limits=2, user_api="blas"):
        with one_blas_thread():
            assert set(blas_threads()) == {1}
        assert set(blas_threads()) == {2}


WORKER_PROBE = """
import asyncio
import numpy  # its BLAS, loaded as the service's process has it
from threadpoolctl import threadpool_info
from gcs_bezier.service.worker import PlanningWorker

def blas_threads():
    return [lib["num_threads"] for lib in threadpool_info() if lib["user_api"] == "blas"]

async def main():
    w = PlanningWorker()
    w.start()
    try:
        assert await w.wait_ready(60.0)
        return await w.call(blas_threads)
    finally:
        w.close()

if __name__ == "__main__":
    print(max(blas_threads()), max(asyncio.run(main())))
"""


@needs_blas
@needs_cores
def test_the_planning_worker_runs_on_one_blas_thread(tmp_path: Any) -> None:
    """In a process of its own, without the suite's one-thread environment: numpy's BLAS starts
    more than one thread there, the planning worker's runs on one."""
    env = {k: v for k, v in os.environ.items() if k not in SUITE_BLAS_VARS}
    probe = tmp_path / "probe.py"
    probe.write_text(WORKER_PROBE)
    out = subprocess.run(
        [sys.executable, str(probe)], capture_output=True, text=True, env=env, timeout=120
    )
    assert out.returncode == 0, out.stderr[-2000:]
    here, worker = (int(v) for v in out.stdout.split())
    assert here > 1
    assert worker == 1


@needs_blas
def test_the_service_plans_on_one_blas_thread_and_restores_the_limits(monkeypatch: Any) -> None:
    seen: list[list[int]] = []
    plan = planning._plan_mission

    def recorded(world: Any) -> Any:
        seen.append(blas_threads())  # in the thread the service plans its flight in
        return plan(world)

    monkeypatch.setattr(planning, "_plan_mission", recorded)

    async def main() -> None:
        n = 2
        port = free_port_block(n)
        mission = parse_mission(example_data(port, n))
        async with MockFleet(n, speed_factor=SPEED, base_port=port, origin=ORIGIN, **FAST):
            service = FlightService(mission, config(dry_run=True), say=lambda _: None)
            result = await service.run()
            assert result.outcome is Outcome.OK, result.reason

    with threadpool_limits(limits=2, user_api="blas"):
        run(main())
        assert set(blas_threads()) == {2}  # restored
    assert seen and all(set(s) == {1} for s in seen), seen
