#!/usr/bin/env python3
"""Benchmark how closely the drones fly their plans: per vehicle model, with and without lag
compensation.

Each example mission is flown by the flight service (``fly_mission``) against an in-process
mock fleet of the given vehicle model (PX4 flavor over UDP; the fitted ``px4`` model, the
fitted ``ardupilot`` model, or ``ideal``), as ``gcs-bezier fly`` flies it (the vehicles' own
limits, the flavor's tracking budget e, PX4's own takeoff), with the tracking limit raised so
that every flight runs to its end. The tracking error is then measured from the flight log by
``gcs-bezier report``'s own analysis (each LOCAL_POSITION_NED against the plan at the instant
the vehicle took it, while following): the maximum and the 99th percentile over every drone, and the
tracking budget ``e`` that would have covered the flight (the maximum, rounded up to 5 cm).

    python scripts/bench_tracking.py                          # px4 and ardupilot models
    python scripts/bench_tracking.py --models px4 --examples paper_ex2_five_drones
"""

from __future__ import annotations

import argparse
import asyncio
import math
import shlex
import sys
import tempfile
from pathlib import Path

import numpy as np
import yaml

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from gcs_bezier.bench import machine_line  # noqa: E402
from gcs_bezier.mission import parse_mission  # noqa: E402
from gcs_bezier.report import ReportError, analyse  # noqa: E402
from gcs_bezier.service import FlightConfig, fly_mission  # noqa: E402
from sitl_mock import MockFleet, free_port_block  # noqa: E402

#: the 3-D examples (paper_ex1 is planar: it is planned, not flown)
EXAMPLES = ("paper_ex2_five_drones", "swap16", "swap50")
ORIGIN = {"lat": 47.397742, "lon": 8.545594, "alt": 488.0}  # for a mission without one
SPEED = 4.0  # sim s per wall s: the mock and the service share one event loop


async def fly(
    example: str, model: str, compensate: bool, out: Path
) -> tuple[int, np.ndarray, np.ndarray]:
    """Fly one example; returns the exit status, every tracking sample (m) and those of the
    mission proper (after the climb and the transition)."""
    data = yaml.safe_load((ROOT / "examples" / f"{example}.yaml").read_text())
    n = len(data["drones"])
    port = free_port_block(n)
    for i, d in enumerate(data["drones"]):
        d["link"] = f"udpin://127.0.0.1:{port + i}"
        d["system_id"] = i + 1
    o = data.setdefault("origin", ORIGIN)
    mission = parse_mission(data, example)
    async with MockFleet(
        n, speed_factor=SPEED, base_port=port, origin=(o["lat"], o["lon"], o["alt"]),
        model=model, spawn="grid:4",
    ):  # fmt: skip
        result = await fly_mission(
            mission,
            FlightConfig(
                speed_factor=SPEED,
                connect_timeout=20.0,
                max_tracking_error=50.0,
                lag_compensation=compensate,
                clamp_limits=True,  # within each vehicle's own limits, as the service flies
                log_dir=out,
            ),
            say=lambda line: None,
        )
    try:
        report = analyse(out)
    except ReportError as exc:  # the flight never reached the mission clock
        print(f"{example} ({model}): exit {result.status}: {result.reason} ({exc})", flush=True)
        return result.status, np.zeros(0), np.zeros(0)
    start = result.mission_start if result.mission_start is not None else math.inf
    every = [tr.tracking for tr in report.tracks]
    mission = [tr.tracking[tr.tracking_t >= start] for tr in report.tracks]
    return result.status, np.concatenate(every), np.concatenate(mission)


def _stats(err: np.ndarray) -> tuple[float, float]:
    if not len(err):
        return math.nan, math.nan
    return float(err.max()), float(np.percentile(err, 99))


def _budget(x: float) -> float:
    """The tracking budget e that covers a maximum error: rounded up to 5 cm."""
    return math.ceil(x / 0.05) * 0.05 if math.isfinite(x) else math.nan


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--models", nargs="+", default=["px4", "ardupilot"])
    ap.add_argument("--examples", nargs="+", default=list(EXAMPLES))
    args = ap.parse_args()
    rows = []
    for model in args.models:
        for example in args.examples:
            for compensate in (False, True):
                with tempfile.TemporaryDirectory() as tmp:
                    status, every, mission = asyncio.run(
                        fly(example, model, compensate, Path(tmp))
                    )
                row = (model, example, compensate, status, *_stats(every), *_stats(mission))
                print(" ".join(str(x) for x in row), flush=True)
                rows.append(row)
    print()
    command = " ".join(["python scripts/bench_tracking.py", shlex.join(sys.argv[1:])]).strip()
    print(f"Machine: {machine_line()}. Command: `{command}`")
    print()
    print("| model | example | lag compensation | exit | whole flight: max [m] | p99 [m] | "
          "mission proper: max [m] | p99 [m] | e it needs [m] |")  # fmt: skip
    print("|---|---|---|---|---|---|---|---|---|")
    for model, example, comp, status, mx, p99, mmx, mp99 in rows:
        print(f"| {model} | {example} | {'on' if comp else 'off'} | {status} | {mx:.2f} | "
              f"{p99:.2f} | {mmx:.2f} | {mp99:.2f} | {_budget(mmx):.2f} |")  # fmt: skip
    return 0


if __name__ == "__main__":
    sys.exit(main())
