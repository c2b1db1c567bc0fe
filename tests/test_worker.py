"""The planning worker: a replan runs in a process of its own once the worker is up, the same
call in a thread before that, with the same result; a process that dies under a job loses
that job (said, never run again in the service) and is replaced."""

from __future__ import annotations

import asyncio
import os
from pathlib import Path

import numpy as np

from gcs_bezier.mission import load_mission
from gcs_bezier.planner.fleet import plan_mission
from gcs_bezier.planner.replan import replan_first
from gcs_bezier.service.replanning import Drift, DriftStates
from gcs_bezier.service.worker import PlanningWorker, WorkerDied

EXAMPLES = Path(__file__).resolve().parent.parent / "examples"


def _pid() -> int:
    return os.getpid()


def _die_unless(pid: int) -> int:
    if os.getpid() != pid:
        os._exit(3)
    return pid


def test_calls_run_in_another_process_once_ready_and_in_a_thread_before() -> None:
    async def main() -> tuple[int, int, bool, int]:
        w = PlanningWorker()
        before = await w.call(_pid)  # not started: a thread of this process
        w.start()
        up = await w.wait_ready(60.0)
        after = await w.call(_pid)
        w.close()
        closed = await w.call(_pid)  # closed: a thread again
        return before, after, up, closed

    before, after, up, closed = asyncio.run(main())
    assert up
    assert before == os.getpid() and closed == os.getpid()
    assert after != os.getpid()


def test_a_job_that_kills_its_process_is_lost_and_the_process_replaced() -> None:
    async def main() -> tuple[str, int, int]:
        w = PlanningWorker()
        w.start()
        assert await w.wait_ready(60.0)
        first = await w.call(_pid)
        try:
            await w.call(_die_unless, os.getpid())
            outcome = "returned"
        except WorkerDied:
            outcome = "died"
        assert await w.wait_ready(60.0)
        second = await w.call(_pid)
        w.close()
        return outcome, first, second

    outcome, first, second = asyncio.run(main())
    assert outcome == "died"  # not run again in this process (it would have returned)
    assert second not in (first, os.getpid())


def test_a_drift_replan_in_the_worker_equals_the_same_replan_here() -> None:
    mission = load_mission(EXAMPLES / "paper_ex2_five_drones.yaml")
    plan = plan_mission(mission).plan
    assert plan is not None
    tr = plan.trajectories[0]
    t = 0.4 * plan.t_end
    drift = Drift(t, tr.position(t) + np.array([0.3, 0.0, 0.0]), tr.velocity(t))
    lim = mission.limits
    states = DriftStates(
        plan, {tr.id: drift}, 0.0, np.asarray(lim.v_max, float), np.asarray(lim.a_max, float)
    )
    switches = [t + 0.2, t + 0.3]

    async def main():  # type: ignore[no-untyped-def]
        w = PlanningWorker()
        w.start()
        assert await w.wait_ready(60.0)
        try:
            return await w.call(
                replan_first, mission, plan, switches, states_at=states, tracking_tolerance=0.1
            )
        finally:
            w.close()

    there = asyncio.run(main())
    here = replan_first(mission, plan, switches, states_at=states, tracking_tolerance=0.1)
    assert there.t_switch == here.t_switch
    assert (there.plan is None) == (here.plan is None)
    if here.plan is not None:
        for a, b in zip(there.plan.trajectories, here.plan.trajectories, strict=True):
            ts = np.linspace(0.0, here.plan.t_end, 50)
            np.testing.assert_allclose(a.position(ts), b.position(ts), atol=1e-9)
