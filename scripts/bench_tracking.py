#!/usr/bin/env python3
"""Benchmark how closely the drones fly their plans: per vehicle model, with and without lag
compensation.

Each example mission is flown by the flight service (``fly_mission``) against an in-process
mock fleet of the given vehicle model (PX4 flavor over UDP; the fitted ``px4`` model, the
fitted ``ardupilot`` model, or ``ideal``), as ``gcs-bezier fly`` flies it (the vehicles' own
limits, the flavor's tracking budget e, PX4's own takeoff), with the tracking limit raised so
that every flight runs to its end. The tracking error is then measured from the flight log by
``gcs-bezier report``'s own analysis (each LOCAL_POSITION_NED against the plan at the instant
the vehicle took it, while following): the maximum over every drone of the whole flight, and
the maximum and the 99th percentile of the mission proper (after the climb and the transition),
with the tracking budget ``e`` that mission allows (its maximum, rounded up to 5 cm).

**The ground must keep up.** The mock and the service share one event loop, and both cost CPU
in proportion to drones x speed factor. Past about 32 drone-speeds on a 2-core machine (16
drones at speed factor 4) the service falls behind: telemetry waits seconds in the sockets'
receive buffers and setpoint ticks are missed, so the mission clock stands still for them
(``slip_on_stall``) and runs slower than the vehicles' clocks. Such a flight measures the
ground, not the vehicle: the vehicles still get the plan's full-speed feed-forward while its
position creeps, and the service measures positions seconds old. So each example is flown at
``min(4, 20 / drones)`` unless ``--speed`` says otherwise, and every row reports the mission
clock's rate against the nominal one and the age of the telemetry when the service read it; a
flight whose clock slipped more than 2 % or whose telemetry was older than 0.25 sim s (99th
percentile) is "ground overloaded" and flown again at half the speed (``--retries`` times);
a row still overloaded says so.

paper_ex1_two_drones is planar with moving obstacles, which ``fly`` does not fly: it is flown
lifted to 5 m above the origin (dims 3), with its static obstacles and without the moving
ones.

    python scripts/bench_tracking.py                          # all examples, px4 and ardupilot
    python scripts/bench_tracking.py --models px4 --examples swap16 --speed 2
"""

from __future__ import annotations

import argparse
import asyncio
import json
import math
import os
import shlex
import sys
import tempfile
import time
import traceback
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import yaml

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from gcs_bezier.bench import machine_line  # noqa: E402
from gcs_bezier.cli import flight_status  # noqa: E402
from gcs_bezier.mission import parse_mission  # noqa: E402
from gcs_bezier.report import ReportError, analyse  # noqa: E402
from gcs_bezier.service import FlightConfig, fly_mission  # noqa: E402
from sitl_mock import MockFleet, free_port_block  # noqa: E402

EXAMPLES = ("paper_ex1_two_drones", "paper_ex2_five_drones", "swap16", "swap50")
MODELS = ("px4", "ardupilot")
ORIGIN = {"lat": 47.397742, "lon": 8.545594, "alt": 488.0}  # for a mission without one
MAX_SPEED = 4.0  # sim s per wall s at most
DRONE_SPEED_BUDGET = 20.0  # drones x speed factor the shared event loop keeps up with
PLANAR_ALTITUDE = 5.0  # m: a planar example is flown this high (NED z = -5)
MAX_SLIP = 0.02  # the mission clock may run this much slower than nominal
MAX_TELEMETRY_AGE = 0.25  # sim s: older telemetry means the ground fell behind


@dataclass
class Run:
    """One flight's outcome and measurements."""

    model: str
    example: str
    compensate: bool
    drones: int = 0
    speed: float = math.nan
    status: str = "-"  # the exit status, or "error"
    reason: str = ""  # why it failed or what is wrong with the measurement
    whole: tuple[float, float] = (math.nan, math.nan)  # max, p99
    mission: tuple[float, float] = (math.nan, math.nan)
    clock_rate: float = math.nan  # mission clock, sim s per wall s
    telemetry_age: float = math.nan  # sim s, the oldest LOCAL_POSITION_NED when read
    telemetry_age_p99: float = math.nan  # sim s, its 99th percentile
    wall: float = math.nan
    notes: list[str] = field(default_factory=list)

    @property
    def overloaded(self) -> bool:
        slipped = self.clock_rate < self.speed * (1.0 - MAX_SLIP)
        return bool(slipped or self.telemetry_age_p99 > MAX_TELEMETRY_AGE)


def load_example(example: str) -> tuple[dict, list[str]]:
    """The example's mission data, made flyable where it is not (planar); with notes."""
    data = yaml.safe_load((ROOT / "examples" / f"{example}.yaml").read_text())
    notes: list[str] = []
    if data.get("dims", 3) == 2:
        z = -PLANAR_ALTITUDE
        data["dims"] = 3
        for d in data["drones"]:
            for end in ("start", "goal"):
                s = d.get(end) or {}
                for key, extra in (("position", z), ("velocity", 0.0), ("acceleration", 0.0)):
                    if key in s:
                        s[key] = [*s[key], extra]
        kept = []
        for o in data.get("obstacles") or []:
            if any(float(v) != 0.0 for v in o.get("velocity") or []):
                continue
            if o.get("type") == "sphere":
                o["center"] = [*o["center"], z]
            o.pop("appear_at", None)
            kept.append(o)
        dropped = len(data.get("obstacles") or []) - len(kept)
        data["obstacles"] = kept
        notes.append(f"planar: flown at {PLANAR_ALTITUDE:g} m, {dropped} moving obstacles left out")
    return data, notes


def speed_for(n: int, forced: float | None) -> float:
    if forced is not None:
        return forced
    return min(MAX_SPEED, DRONE_SPEED_BUDGET / n)


def ground_health(log: Path, speed: float) -> tuple[float, float, float]:
    """(mission clock rate in sim s per wall s, the oldest telemetry and its 99th percentile in
    sim s) from a flight log.

    The clock rate: plan time over wall time of the first drone's setpoints while the plan
    time advances. The telemetry age: each LOCAL_POSITION_NED's receipt minus the instant its
    vehicle took it (``time_boot_ms`` over the speed factor, the offset by the minimum filter,
    per drone), over the flight's mission clock (from its start to the last setpoint)."""
    plan_t: list[tuple[float, float]] = []
    pos: dict[str, list[tuple[float, float]]] = {}
    first = None
    with open(log) as f:
        for line in f:
            if '"setpoint"' in line:
                d = json.loads(line)
                if d.get("kind") == "setpoint" and d.get("t_plan") is not None:
                    if first is None:
                        first = d["drone"]
                    if d["drone"] == first:
                        plan_t.append((d["t"], d["t_plan"]))
            elif "LOCAL_POSITION_NED" in line:
                d = json.loads(line)
                if d.get("kind") == "telemetry" and d.get("msg") == "LOCAL_POSITION_NED":
                    boot = d["fields"]["time_boot_ms"] / 1000.0
                    pos.setdefault(d["drone"], []).append((d["t"], boot))
    rate = math.nan
    if len(plan_t) > 2:
        a = np.array(plan_t)
        moving = np.r_[False, np.diff(a[:, 1]) > 0]
        if moving.sum() > 2:
            m = a[moving]
            if m[-1, 0] > m[0, 0]:
                rate = float((m[-1, 1] - m[0, 1]) / (m[-1, 0] - m[0, 0]))
    ages: list[np.ndarray] = []
    if plan_t and pos:
        t0, t1 = plan_t[0][0], plan_t[-1][0]
        for samples in pos.values():
            s = np.array(samples)
            late = s[:, 0] - s[:, 1] / speed
            late -= late.min()
            sel = (s[:, 0] >= t0) & (s[:, 0] <= t1)
            ages.append(late[sel] * speed)
    age = np.concatenate(ages) if ages else np.zeros(0)
    if not len(age):
        return rate, math.nan, math.nan
    return rate, float(age.max()), float(np.percentile(age, 99))


async def fly(run: Run, data: dict, out: Path, wind: dict | None = None) -> None:
    """Fly one example (in ``wind``: MockFleet's wind spec); fills ``run``."""
    n = len(data["drones"])
    port = free_port_block(n)
    for i, d in enumerate(data["drones"]):
        d["link"] = f"udpin://127.0.0.1:{port + i}"
        d["system_id"] = i + 1
    o = data.setdefault("origin", ORIGIN)
    mission = parse_mission(data, run.example)
    speed = run.speed
    wall_limit = 120.0 + 400.0 / speed  # generous: takeoff, transition, mission, settling
    async with MockFleet(
        n, speed_factor=speed, base_port=port, origin=(o["lat"], o["lon"], o["alt"]),
        model=run.model, spawn="grid:4", wind=wind,
    ):  # fmt: skip
        result = await asyncio.wait_for(
            fly_mission(
                mission,
                FlightConfig(
                    speed_factor=speed,
                    connect_timeout=20.0,
                    # wall s; a vehicle slowed below real time sends its 1 Hz HEARTBEAT less
                    # often than every 3 wall s (speed 0.4: every 2.5 s)
                    link_loss_timeout=3.0 / min(1.0, speed),
                    max_tracking_error=50.0,
                    lag_compensation=run.compensate,
                    clamp_limits=True,  # within each vehicle's own limits, as the service flies
                    log_dir=out,
                ),
                say=lambda line: None,
            ),
            wall_limit,
        )
    run.status = str(flight_status(result.outcome))
    if not result.ok:
        run.reason = result.reason
    try:
        run.clock_rate, run.telemetry_age, run.telemetry_age_p99 = ground_health(
            out / "flight.jsonl", speed
        )
    except (OSError, ValueError, KeyError) as exc:
        run.notes.append(f"ground health not measured ({exc})")
    try:
        report = analyse(out)
    except ReportError as exc:  # the flight never reached the mission clock
        run.reason = "; ".join(x for x in (run.reason, f"no report: {exc}") if x)
        return
    start = result.mission_start if result.mission_start is not None else math.inf
    every = [tr.tracking for tr in report.tracks]
    proper = [tr.tracking[tr.tracking_t >= start] for tr in report.tracks]
    run.whole = _stats(np.concatenate(every) if every else np.zeros(0))
    run.mission = _stats(np.concatenate(proper) if proper else np.zeros(0))
    if math.isnan(run.mission[0]):
        run.notes.append("no samples in the mission proper")


def fly_one(
    model: str, example: str, compensate: bool, speed: float | None, wind: dict | None = None
) -> Run:
    """One flight in its own event loop and log directory; never raises."""
    run = Run(model, example, compensate)
    t0 = time.monotonic()
    try:
        data, notes = load_example(example)
        run.notes += notes
        run.drones = len(data["drones"])
        run.speed = speed_for(run.drones, speed)
        with tempfile.TemporaryDirectory() as tmp:
            asyncio.run(fly(run, data, Path(tmp), wind))
    except KeyboardInterrupt:
        raise
    except TimeoutError:
        run.status = "error"
        run.reason = "the flight did not end in time"
    except BaseException as exc:  # a failed run is a row saying why, not a traceback
        run.status = "error"
        run.reason = f"{type(exc).__name__}: {exc}".strip()
        if os.environ.get("BENCH_TRACEBACK"):
            traceback.print_exc()
    run.wall = time.monotonic() - t0
    if run.status not in ("-", "error") and run.overloaded:
        run.notes.append(
            f"ground overloaded (mission clock {run.clock_rate:.2f} of {run.speed:g} sim s/s, "
            f"telemetry p99 {run.telemetry_age_p99:.2f} sim s old): not a measurement of the "
            "vehicle; lower --speed"
        )
    return run


def _stats(err: np.ndarray) -> tuple[float, float]:
    if not len(err):
        return math.nan, math.nan
    return float(err.max()), float(np.percentile(err, 99))


def _budget(x: float) -> float:
    """The tracking budget e that covers a maximum error: rounded up to 5 cm."""
    return math.ceil(x / 0.05 - 1e-9) * 0.05 if math.isfinite(x) else math.nan


def _f(x: float) -> str:
    return "-" if not math.isfinite(x) else f"{x:.2f}"


def _progress(r: Run) -> None:
    print(
        f"{r.model} {r.example} comp={'on' if r.compensate else 'off'} speed={r.speed:g} "
        f"exit={r.status} whole={_f(r.whole[0])} mission={_f(r.mission[0])}/{_f(r.mission[1])} "
        f"clock={_f(r.clock_rate)} age={_f(r.telemetry_age_p99)}/{_f(r.telemetry_age)} "
        f"wall={r.wall:.0f}s load={os.getloadavg()[0]:.2f} {r.reason} {'; '.join(r.notes)}",
        flush=True,
    )


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--models", nargs="+", default=list(MODELS))
    ap.add_argument("--examples", nargs="+", default=list(EXAMPLES))
    ap.add_argument(
        "--speed", type=float, default=None,
        help=f"speed factor of every flight (default min({MAX_SPEED:g}, "
        f"{DRONE_SPEED_BUDGET:g} / drones))",
    )  # fmt: skip
    ap.add_argument(
        "--retries", type=int, default=1,
        help="flights again at half the speed when the ground was overloaded (default 1)",
    )  # fmt: skip
    ap.add_argument(
        "--compensation", choices=("both", "off", "on"), default="both",
        help="fly without and/or with lag compensation",
    )  # fmt: skip
    ap.add_argument(
        "--wind", default=None, metavar="N,E,GUST",
        help="steady wind north, east and the gusts' standard deviation (m/s) on every vehicle",
    )  # fmt: skip
    args = ap.parse_args()
    wind = None
    if args.wind is not None:
        try:
            north, east, gust = (float(x) for x in args.wind.split(","))
        except ValueError:
            ap.error(f"--wind wants N,E,GUST in m/s, got {args.wind!r}")
        wind = {"steady": (north, east, 0.0), "gust_sigma": gust}
    if args.speed is not None and not (args.speed > 0 and math.isfinite(args.speed)):
        ap.error(f"--speed must be > 0, got {args.speed}")
    comps = {"both": (False, True), "off": (False,), "on": (True,)}[args.compensation]
    load = os.getloadavg()
    rows: list[Run] = []
    for model in args.models:
        for example in args.examples:
            for compensate in comps:
                r = fly_one(model, example, compensate, args.speed, wind)
                for _ in range(max(0, args.retries)):
                    if r.status in ("-", "error") or not r.overloaded:
                        break
                    _progress(r)
                    first = r
                    r = fly_one(model, example, compensate, first.speed / 2.0, wind)
                    r.notes.insert(0, f"flown again: overloaded at speed {first.speed:g}")
                _progress(r)
                rows.append(r)
    end_load = os.getloadavg()
    print()
    command = " ".join(["python scripts/bench_tracking.py", shlex.join(sys.argv[1:])]).strip()
    print(f"Machine: {machine_line()}. Command: `{command}`. Load average (1/5/15 min) at the "
          f"start {load[0]:.2f}/{load[1]:.2f}/{load[2]:.2f}, at the end "
          f"{end_load[0]:.2f}/{end_load[1]:.2f}/{end_load[2]:.2f}.")  # fmt: skip
    print()
    print("| model | example | drones | speed | lag compensation | exit | whole flight: max [m] "
          "| mission proper: max [m] | p99 [m] | e it allows [m] | mission clock [sim s/s] "
          "| telemetry age p99 / max [sim s] | notes |")  # fmt: skip
    print("|---|---|---|---|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        notes = "; ".join(x for x in (r.reason, *r.notes) if x).replace("|", "/")
        speed = "-" if not math.isfinite(r.speed) else f"{r.speed:g}"
        print(f"| {r.model} | {r.example} | {r.drones or '-'} | {speed} | "
              f"{'on' if r.compensate else 'off'} | {r.status} | {_f(r.whole[0])} | "
              f"{_f(r.mission[0])} | {_f(r.mission[1])} | {_f(_budget(r.mission[0]))} | "
              f"{_f(r.clock_rate)} | {_f(r.telemetry_age_p99)} / {_f(r.telemetry_age)} | "
              f"{notes} |")  # fmt: skip
    return 0 if all(r.status != "error" for r in rows) else 1


if __name__ == "__main__":
    sys.exit(main())
