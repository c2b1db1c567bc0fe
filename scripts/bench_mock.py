#!/usr/bin/env python3
"""Benchmark sitl_mock: N vehicles in one process at real time, setpoints in, telemetry out.

The mock fleet runs in this process; the ground side (a subprocess, so that its CPU does not
count) listens on every vehicle's port, drains the telemetry, streams
SET_POSITION_TARGET_LOCAL_NED at ``--setpoint-rate`` Hz to every vehicle, switches them to
OFFBOARD and arms them, so they fly small circles.  Reported: worst and mean physics lag behind
the real-time schedule, and the mock's CPU use (time.process_time over wall time), as a
markdown table with the machine.

    python scripts/bench_mock.py                      # 50 vehicles, 30 s
    python scripts/bench_mock.py --vehicles 10 --duration 10
    python scripts/bench_mock.py --flavor ardupilot      # GUIDED + NAV_TAKEOFF, fitted model
    python scripts/bench_mock.py --model ideal           # another vehicle model

``--flavor`` picks the protocol (PX4: OFFBOARD; ArduPilot: GUIDED, arm, NAV_TAKEOFF 3 m), both
over UDP; ``--model`` the vehicle model (default: the flavor's fitted model).
"""

from __future__ import annotations

import argparse
import asyncio
import math
import selectors
import socket
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from gcs_bezier.bench import machine_line  # noqa: E402

# ---------------------------------------------------------------------------- ground side


def _commands(flavor: str, sysid: int, stage: str) -> list[object]:
    """The one-off commands of ``stage``: "mode" (OFFBOARD, PX4 main mode 6 / GUIDED,
    ArduCopter 4, and ArduPilot's data streams), "arm", "takeoff" (ArduPilot: 3 m)."""
    from pymavlink.dialects.v20 import common as M

    if stage == "mode":
        custom = 6 if flavor == "px4" else 4
        out = [M.MAVLink_command_long_message(sysid, 1, 176, 0, 1, custom, 0, 0, 0, 0, 0)]
        if flavor == "ardupilot":  # ArduPilot streams only what is requested
            out.append(M.MAVLink_request_data_stream_message(sysid, 1, 0, 10, 1))
        return out
    if stage == "arm":
        return [M.MAVLink_command_long_message(sysid, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0)]
    if stage == "takeoff" and flavor == "ardupilot":
        return [M.MAVLink_command_long_message(sysid, 1, 22, 0, 0, 0, 0, 0, 0, 0, 3.0)]
    return []


def ground(base_port: int, n: int, duration: float, rate: float, flavor: str = "px4") -> None:
    """Ground station for all vehicles: drain telemetry, stream setpoints, mode, arm (and
    NAV_TAKEOFF on ArduPilot)."""
    from pymavlink.dialects.v20 import common as M

    enc = M.MAVLink(None, srcSystem=255, srcComponent=190)
    sel = selectors.DefaultSelector()
    socks = []
    for i in range(n):
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        s.bind(("127.0.0.1", base_port + i))
        s.setblocking(False)
        sel.register(s, selectors.EVENT_READ, i)
        socks.append(s)
    addr: list[tuple[str, int] | None] = [None] * n
    rx = 0
    t0 = time.monotonic()
    next_sp = t0
    period = 1.0 / rate
    due: dict[str, float | None] = {"mode": t0 + 1.0, "arm": t0 + 2.0, "takeoff": t0 + 2.5}
    tx = 0
    while True:
        now = time.monotonic()
        if now - t0 > duration:
            break
        timeout = max(0.0, next_sp - now)
        for key, _ in sel.select(timeout):
            s = key.fileobj
            while True:
                try:
                    _data, a = s.recvfrom(65536)  # type: ignore[union-attr]
                except BlockingIOError:
                    break
                addr[key.data] = a
                rx += 1
        now = time.monotonic()
        if now < next_sp:
            continue
        next_sp += period
        t = now - t0
        for i, s in enumerate(socks):
            a = addr[i]
            if a is None:
                continue
            ph = 2 * math.pi * (0.1 * t + i / n)
            x, y, z = 2.0 * math.cos(ph), 2.0 * math.sin(ph), -3.0
            vx, vy = -2.0 * 0.2 * math.pi * math.sin(ph), 2.0 * 0.2 * math.pi * math.cos(ph)
            msg = M.MAVLink_set_position_target_local_ned_message(
                int(t * 1000), i + 1, 1, M.MAV_FRAME_LOCAL_NED, 0b0000_1111_1100_0000,
                x, y, z, vx, vy, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0,
            )  # fmt: skip
            msgs = [msg]
            for stage in [k for k, at in due.items() if at is not None and now > at]:
                msgs += _commands(flavor, i + 1, stage)
            if int(t) != int(t - period):
                msgs.append(M.MAVLink_heartbeat_message(6, 8, 0, 0, 0, 3))
            for m in msgs:
                data = m.pack(enc)
                enc.seq = (enc.seq + 1) & 0xFF
                s.sendto(data, a)
                tx += 1
        for k, at in due.items():
            if at is not None and now > at:
                due[k] = None  # sent once
    print(f"ground: received {rx} datagrams, sent {tx}", file=sys.stderr)


# ---------------------------------------------------------------------------- mock side


async def bench(args: argparse.Namespace) -> dict[str, float]:
    """Run the fleet and the ground subprocess; return the measurements."""
    from sitl_mock import MockFleet

    cmd = [
        sys.executable, __file__, "--ground", "--vehicles", str(args.vehicles),
        "--base-port", str(args.base_port), "--duration", str(args.duration + 1.0),
        "--setpoint-rate", str(args.setpoint_rate), "--flavor", args.flavor,
    ]  # fmt: skip
    proc = subprocess.Popen(cmd)
    try:
        await asyncio.sleep(0.5)  # let the ground side bind its ports
        fleet = MockFleet(
            args.vehicles,
            flavor=args.flavor,
            model=args.model,
            transport="udp",
            base_port=args.base_port,
            physics_rate=args.physics_rate,
            spawn="grid:6",
            estimate_delay=0.5,
            spool_up=0.5,
        )
        async with fleet:
            await asyncio.sleep(args.warmup)
            # Measure after the start-up: fresh counters.
            fleet.worst_lag = 0.0
            fleet.late_steps = 0
            steps0, wall0, cpu0 = fleet.steps, time.monotonic(), time.process_time()
            await asyncio.sleep(args.duration - args.warmup)
            steps, wall, cpu = fleet.steps - steps0, time.monotonic() - wall0, 0.0
            cpu = time.process_time() - cpu0
            rx = sum(fleet.stats(i)["rx_msgs"] for i in range(fleet.n))
            tx = sum(fleet.stats(i)["tx_msgs"] for i in range(fleet.n))
            armed = sum(
                1
                for r in fleet.truth()
                if r.down < -1.0  # flying
            )
            out = {
                "steps": steps,
                "wall": wall,
                "rate": steps / wall,
                "worst_lag_ms": fleet.worst_lag * 1000,
                "late": fleet.late_steps,
                "resyncs": fleet.resyncs,
                "cpu": cpu / wall,
                "rx_per_s": rx / fleet.now(),
                "tx_per_s": tx / fleet.now(),
                "flying": armed,
                "errors": fleet.step_errors
                + sum(fleet.stats(i)["handler_errors"] for i in range(fleet.n)),
            }
    finally:
        proc.wait(timeout=30)
    return out


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--vehicles", type=int, default=50)
    p.add_argument("--duration", type=float, default=30.0, help="wall seconds")
    p.add_argument("--warmup", type=float, default=5.0, help="seconds not measured")
    p.add_argument("--physics-rate", type=float, default=250.0)
    p.add_argument("--setpoint-rate", type=float, default=50.0)
    p.add_argument("--base-port", type=int, default=24540)
    p.add_argument("--flavor", choices=("px4", "ardupilot"), default="px4")
    p.add_argument(
        "--model", choices=("ideal", "px4", "ardupilot"), default=None,
        help="vehicle model (default: the flavor's fitted model)",
    )  # fmt: skip
    p.add_argument("--ground", action="store_true", help=argparse.SUPPRESS)
    args = p.parse_args()
    if args.ground:
        ground(args.base_port, args.vehicles, args.duration, args.setpoint_rate, args.flavor)
        return 0
    r = asyncio.run(bench(args))
    cmd = "python scripts/bench_mock.py " + " ".join(sys.argv[1:])
    print(f"Machine: {machine_line()}")
    print(f"Command: `{cmd.strip()}`\n")
    print(
        "| vehicles | flavor / model | physics | setpoints in | measured | steps/s | worst lag "
        "| late steps | CPU (one core = 100%) | msgs in/s | msgs out/s | flying | errors |"
    )
    print("|---|---|---|---|---|---|---|---|---|---|---|---|---|")
    print(
        f"| {args.vehicles} | {args.flavor} / {args.model or args.flavor} "
        f"| {args.physics_rate:g} Hz | {args.setpoint_rate:g} Hz each "
        f"| {r['wall']:.0f} s | {r['rate']:.1f} | {r['worst_lag_ms']:.1f} ms | {r['late']} "
        f"| {r['cpu'] * 100:.0f}% | {r['rx_per_s']:.0f} | {r['tx_per_s']:.0f} "
        f"| {r['flying']}/{args.vehicles} | {r['errors']} |"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
