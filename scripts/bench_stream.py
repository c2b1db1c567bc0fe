#!/usr/bin/env python3
"""Benchmark the flight service's streaming: one process, N DroneLinks, 50 Hz setpoints.

The mock fleet (``python -m sitl_mock``, PX4 flavor over UDP, real time) runs in a subprocess on
free loopback ports, so that only the service side is measured here. This process connects one
:class:`~gcs_bezier.link.DroneLink` per vehicle (ground HEARTBEAT, telemetry parsing, commands),
waits until every one is ready, streams the start hold through a
:class:`~gcs_bezier.streaming.SetpointStream` while it switches them to OFFBOARD and arms them
(the service's own sequence), then measures a second stream over ``--duration`` s: a 2 m Bézier
climb and a hover, sent as SET_POSITION_TARGET_LOCAL_NED (position + velocity + acceleration).

Reported: p50 / p99 / max deadline lateness of the ticks (deadline -> first send of the tick,
and -> last send returned), missed deadlines, and this process's CPU use over the measured
window (``time.process_time`` over wall time, one core = 100%), as a markdown table with the
machine and the command.

With ``--replan MISSION`` (an example's name), that mission is replanned half way, back to
back, during the measured window: in the service's planning worker process
(:class:`~gcs_bezier.service.worker.PlanningWorker`, as ``fly`` replans in flight), or with
``--planner thread`` in a thread of this process (``asyncio.to_thread``, as it did before),
which shares the stream's interpreter. The ticks' lateness shows what each costs the stream.

    python scripts/bench_stream.py                     # 50 vehicles, 50 Hz, 20 s
    python scripts/bench_stream.py --vehicles 10 --duration 5
    python scripts/bench_stream.py --vehicles 10 --replan swap50
    python scripts/bench_stream.py --replan swap50 --planner thread
    python scripts/bench_stream.py --replan swap50 --mock-nice 10

``--mock-nice N`` runs the mock at niceness N: real vehicles fly on computers of their own, and
here the mock's 50 vehicles take a core's share from the ground's processes.
"""

from __future__ import annotations

import argparse
import asyncio
import os
import shlex
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

from sitl_mock import free_port_block

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from gcs_bezier.bench import machine_line  # noqa: E402
from gcs_bezier.link import DroneLink  # noqa: E402
from gcs_bezier.plan import BezierSegment, Plan, Trajectory  # noqa: E402
from gcs_bezier.service.replanning import replan_job  # noqa: E402
from gcs_bezier.service.worker import PlanningWorker  # noqa: E402
from gcs_bezier.streaming import SetpointStream  # noqa: E402


def climb_plan(n: int, height: float, duration: float) -> Plan:
    """Every drone (in its own local NED) from its ground point up ``height`` m, rest to rest,
    then holding (the stream holds the end of a plan)."""
    trajs = []
    for i in range(n):
        p0, p1 = np.zeros(3), np.array([0.0, 0.0, -height])
        cps = np.array([p0, p0, p0, p1, p1, p1])
        trajs.append(Trajectory(f"v{i}", [BezierSegment(0.0, duration, cps)]))
    return Plan("bench-climb", "ned", 3, trajs)


async def bench(
    args: argparse.Namespace, base: int, job: tuple[Any, Any] | None
) -> dict[str, float]:
    n = args.vehicles
    links = [
        DroneLink(f"udpin://127.0.0.1:{base + i}", system_id=i + 1, link_timeout=3.0)
        for i in range(n)
    ]
    for link in links:
        await link.open()
    try:
        await asyncio.gather(*(link.wait_ready(timeout=30.0) for link in links))
        by_id = {f"v{i}": link for i, link in enumerate(links)}

        def send(d: str, _t: float | None, pos, vel, acc) -> None:  # type: ignore[no-untyped-def]
            link = by_id[d]
            link.send_setpoint_local_ned(link.boot_ms(), pos, vel, acc)

        plan = climb_plan(n, 2.0, 4.0)
        # warm-up: start hold, then OFFBOARD and arm as the service does
        hold = SetpointStream(plan, send, rate_hz=args.rate)
        task = asyncio.create_task(hold.run())
        await asyncio.sleep(1.2)
        modes = await asyncio.gather(*(link.set_mode("offboard") for link in links))
        arms = await asyncio.gather(*(link.arm() for link in links))
        armed = sum(1 for m, a in zip(modes, arms, strict=True) if m.ok and a.ok)
        await asyncio.sleep(max(0.0, args.warmup - 1.2))
        hold.stop()
        await task
        worker = PlanningWorker()
        if job is not None and args.planner == "process":
            worker.start()  # and up before the measured window
            if not await worker.wait_ready(30.0):
                raise SystemExit("the planning worker did not start")
        # the measured window: a fresh stream, clock started at once
        stream = SetpointStream(plan, send, rate_hz=args.rate)
        stream.start()
        c0, w0 = time.process_time(), time.monotonic()
        task = asyncio.create_task(stream.run(until=w0 + args.duration))
        replans = asyncio.create_task(_replan_load(job, task, worker)) if job is not None else None
        await task
        n_replans = await replans if replans is not None else 0
        cpu = (time.process_time() - c0) / (time.monotonic() - w0)
        st = stream.stats()
        flying = sum(
            1 for link in links if link.state.position is not None and link.state.position[2] < -1
        )
        return {
            "ticks": st.ticks,
            "missed": st.missed,
            "p50": st.lateness.p50,
            "p99": st.lateness.p99,
            "max": st.lateness.max,
            "p50_last": st.lateness_last.p50,
            "p99_last": st.lateness_last.p99,
            "cpu": cpu,
            "setpoints": sum(st.setpoints.values()),
            "errors": sum(st.errors.values()),
            "armed": armed,
            "flying": flying,
            "replans": n_replans,
        }
    finally:
        await asyncio.gather(*(link.close() for link in links), return_exceptions=True)


def _replan_job(name: str) -> tuple[Any, Any]:
    """Example ``name``'s mission and its plan, planned here before anything is measured."""
    import yaml

    from gcs_bezier.mission import parse_mission
    from gcs_bezier.planner.fleet import plan_mission

    mission = parse_mission(yaml.safe_load((ROOT / "examples" / f"{name}.yaml").read_text()))
    first = plan_mission(mission).plan
    assert first is not None
    return mission, first


async def _replan_load(
    job: tuple[Any, Any], stream: asyncio.Task[None], worker: PlanningWorker
) -> int:
    """Replan ``job`` (a mission and its plan) half way, back to back in ``worker`` (in its
    process once started, else in a thread), until ``stream`` ends; the number of replans."""
    mission, first = job
    count = 0
    try:
        while not stream.done():
            await worker.call(replan_job, mission, first, [0.5 * first.t_end])
            count += 1
    finally:
        worker.close()
    return count


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--vehicles", type=int, default=50)
    ap.add_argument("--rate", type=float, default=50.0, help="setpoints per second per drone")
    ap.add_argument("--duration", type=float, default=20.0, help="measured wall seconds")
    ap.add_argument("--warmup", type=float, default=4.0, help="wall s of start hold + arming")
    ap.add_argument("--replan", metavar="EXAMPLE", help="replan this example meanwhile")
    ap.add_argument(
        "--planner",
        choices=("process", "thread"),
        default="process",
        help="where --replan plans: the service's worker process, or a thread (as before)",
    )
    ap.add_argument(
        "--mock-nice",
        type=int,
        default=0,
        metavar="N",
        help="run the mock at this niceness (as if the vehicles had computers of their own)",
    )
    args = ap.parse_args()
    n = args.vehicles
    base = free_port_block(n)
    mock_cmd = [
        sys.executable, "-m", "sitl_mock", "--vehicles", str(n), "--base-port", str(base),
        "--spawn", "grid:3", "--estimate-delay", "0.5", "--spool-up", "0.2",
        "--duration", str(args.duration + args.warmup + 40.0),
    ]  # fmt: skip
    mock = subprocess.Popen(
        mock_cmd,
        cwd=ROOT,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
        preexec_fn=(lambda: os.nice(args.mock_nice)) if args.mock_nice else None,
    )
    try:
        job = _replan_job(args.replan) if args.replan else None
        res = asyncio.run(
            asyncio.wait_for(bench(args, base, job), args.duration + args.warmup + 60)
        )
    finally:
        mock.terminate()
        try:
            mock.wait(timeout=10)
        except subprocess.TimeoutExpired:
            mock.kill()
            mock.wait()
    cmd = "python scripts/bench_stream.py " + shlex.join(sys.argv[1:])
    print(f"Machine: {machine_line()}.")
    print(f"Command: `{cmd.strip()}` (mock: `python -m sitl_mock --vehicles {n}` in a subprocess)")
    print()
    print(
        "| vehicles | rate | measured | ticks | missed | lateness p50 | p99 | max "
        "| last send p50 | p99 | CPU (one core = 100%) | setpoints | errors | armed | flying "
        "| replans meanwhile |"
    )
    print("|" + "---|" * 16)
    ms = 1000.0
    planner = f"({args.planner})" if args.replan else ""
    print(
        f"| {n} | {args.rate:g} Hz | {args.duration:g} s | {res['ticks']} | {res['missed']} "
        f"| {res['p50'] * ms:.2f} ms | {res['p99'] * ms:.2f} ms | {res['max'] * ms:.2f} ms "
        f"| {res['p50_last'] * ms:.2f} ms | {res['p99_last'] * ms:.2f} ms "
        f"| {res['cpu'] * 100:.0f}% | {res['setpoints']} | {res['errors']} "
        f"| {res['armed']}/{n} | {res['flying']}/{n} "
        f"| {res['replans']} {args.replan or ''} {planner} |"
    )
    ok = res["p99"] < 0.005 and res["cpu"] < 0.5
    print()
    print(f"targets (p99 < 5 ms, CPU < 50%): {'met' if ok else 'MISSED'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
