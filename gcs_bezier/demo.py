"""The demo harness behind ``gcs-bezier demo`` (what ``make demo`` runs): an example mission
flown against an in-process mock fleet (:mod:`sitl_mock`), its flight log and report, and a
verdict against the mock's ground truth; or, with ``--plan-only``, the plan alone.

Each entry point returns whether the demo passed (having said why not); the command line
(:mod:`gcs_bezier.cli`) turns that into the exit status.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, NamedTuple

from .cli_common import (
    Rejected,
    certify,
    err,
    make_dir,
    print_summary,
    save_outputs,
    say_no_plan,
    shown,
    summary_lines,
    writable_target,
)
from .errors import UsageError
from .example_missions import PACKAGE, ExamplesMissing, example
from .mission import load_mission

if TYPE_CHECKING:
    from .mission import Mission
    from .service import FlightResult

__all__ = [
    "DEMO_ARRIVAL_TOLERANCE",
    "DEMO_MODEL",
    "DEMO_OUT",
    "DEMO_SPEED",
    "DEMO_TIMEOUT",
    "SCENARIOS",
    "Scenario",
    "fly_demo",
    "plan_demo",
    "scenario_mission",
]

DEMO_OUT = Path("out") / "demo"
#: sim seconds per wall second of the demo's mock fleet
DEMO_SPEED = 3.0
#: m: largest ground-truth distance from the goal at the end of the demo
DEMO_ARRIVAL_TOLERANCE = 0.5
#: wall s: the demo gives up after this long
DEMO_TIMEOUT = 120.0
#: the demo's mock vehicle model: the one fitted to real PX4 SITL flights
DEMO_MODEL = "px4"


class Scenario(NamedTuple):
    """A ``demo --scenario``: its example mission, what the demo sets in it where it says
    nothing (``origin``, ``tracking_tolerance``) and its speed factor."""

    mission: str
    defaults: dict[str, Any]
    speed: float


#: ``demo --scenario``
SCENARIOS: dict[str, Scenario] = {
    "paper-ex2": Scenario("paper_ex2_five_drones", {}, DEMO_SPEED),
    # example 1 has no origin, and its corridor leaves about 0.5 m on every distance: e = 0.3.
    # Its walker2 must be replanned for within about 0.9 s of mission time; a replan's lead
    # (wall time to plan, times the speed factor, and PX4's 0.3 s setpoint lead) on a busy
    # machine filled it at 3x, and once at 2x: real time, as the paper flies it
    "paper-ex1": Scenario(
        "paper_ex1_two_drones",
        {"origin": {"lat": 47.397742, "lon": 8.545594, "alt": 488.0}, "tracking_tolerance": 0.3},
        1.0,
    ),
}


def scenario_mission(name: str) -> Path:
    """The mission file of scenario ``name``, from the installed example missions."""
    try:
        path = example(SCENARIOS[name].mission)
    except ExamplesMissing as exc:
        raise UsageError(f"{exc}; pass --mission MISSION.yaml") from None
    if not path.is_file():
        raise UsageError(
            f"{path}: the demo mission is not there (the example missions installed as "
            f"{PACKAGE}); pass --mission MISSION.yaml"
        )
    return path


# ---------------------------------------------------------------------------------------------
# --plan-only
# ---------------------------------------------------------------------------------------------


def plan_demo(out_dir: Path, mission_path: Path) -> bool:
    """Plan ``mission_path``, certify, write ``plan.json`` and ``plan.png`` into ``out_dir``;
    True if the plan read back from its file is certified."""
    mission = load_mission(str(mission_path))
    make_dir(out_dir)
    plan_path, plot_path = out_dir / "plan.json", out_dir / "plan.png"
    writable_target(plan_path, "plan")
    plan, report, reason, hints = certify(mission, None, "auto")
    if plan is None or report is None:
        say_no_plan(reason, hints)
        return False
    try:
        reread = save_outputs(plan, mission, report, plan_path, plot_path)
    except Rejected as exc:
        say_no_plan(f"the plan as written to a file fails the check: {exc}", [])
        return False
    print_summary(summary_lines(mission, plan, report, shown(mission_path)))
    print(f"\nchecker on {plan_path}, read back from the file: {reread.verdict()}")
    print(f"plan: {plan_path}")
    print(f"plot: {plot_path}")
    return reread.ok


# ---------------------------------------------------------------------------------------------
# The flight
# ---------------------------------------------------------------------------------------------


@dataclass
class DemoFlight:
    """What the demo flight gives: the service's result, and the mock's ground truth."""

    result: FlightResult
    #: m: the smallest true distance between two vehicles (None: not measured)
    truth_separation: float | None
    #: m, per drone: its true final distance to its goal (None: not seen)
    arrival: list[float | None]


def with_defaults(mission: Mission, defaults: dict[str, Any]) -> Mission:
    """``mission`` with a scenario's ``origin`` and ``tracking_tolerance`` where it has none."""
    from .mission import mission_to_dict, parse_mission

    data = mission_to_dict(mission)
    missing, used = [], []
    if mission.origin is None and "origin" in defaults:
        data["origin"] = defaults["origin"]
        missing.append("origin")
        used.append("origin {lat}, {lon}, {alt} m".format(**defaults["origin"]))
    if mission.limits.tracking_tolerance is None and "tracking_tolerance" in defaults:
        data["limits"]["tracking_tolerance"] = defaults["tracking_tolerance"]
        missing.append("tracking budget")
        used.append(f"tracking budget e = {defaults['tracking_tolerance']:g} m")
    if not missing:
        return mission
    print(f"demo: the mission gives no {' and no '.join(missing)}: using {'; '.join(used)}")
    return parse_mission(data, mission.name)


def _mock_mission(base: Mission, port: int, source: Path, out_dir: Path) -> Mission:
    """``base`` with its drones linked to the mock fleet's vehicles on ``port`` and up (vehicle
    i: system id i + 1, port + i), also written into ``out_dir`` for ``report``."""
    import yaml

    from .mission import mission_to_dict, parse_mission
    from .report import MISSION_NAME

    data = mission_to_dict(base)
    if "max_tracking_error" not in base.model_fields_set:
        data.pop("max_tracking_error", None)  # the tracking budget e is the limit then
    for i, d in enumerate(data["drones"]):
        d["link"] = f"udpin://127.0.0.1:{port + i}"
        d["system_id"] = i + 1
    mission = parse_mission(data, f"{source} (links to the mock fleet)")
    try:
        (out_dir / MISSION_NAME).write_text(yaml.safe_dump(data, sort_keys=False))
    except OSError as exc:
        raise UsageError(f"{out_dir}: cannot write ({exc.strerror or exc})") from None
    return mission


async def _fly_mock(
    mission: Mission,
    out_dir: Path,
    port: int,
    speed_factor: float,
    model: str,
    http: str | None,
    http_control: bool,
) -> DemoFlight:
    """Fly ``mission`` against a mock fleet on ``port`` and up, recording its true states."""
    from sitl_mock import MockFleet, min_separation

    from .planar import lift_planar
    from .service import FlightConfig, fly_mission

    n = len(mission.drones)
    assert mission.origin is not None
    o = mission.origin
    origin = (float(o.lat), float(o.lon), float(o.alt))
    # a 4 m ground grid: the drones take off vertically R + 2e apart (R 2 m, e 0.6 m)
    async with MockFleet(
        n, speed_factor=speed_factor, base_port=port, origin=origin, model=model,
        spawn="grid:4",
    ) as fleet:  # fmt: skip
        rec = fleet.record(rate=50)
        try:
            result = await fly_mission(
                mission,
                FlightConfig(
                    speed_factor=speed_factor,
                    connect_timeout=10.0,
                    log_dir=out_dir,
                    clamp_limits=True,  # the paper's limits exceed PX4's defaults
                    http=http,
                    http_control=http_control,
                ),
                say=lambda line: print(line, flush=True),
            )
        finally:
            rec.close()
        truth_sep = min_separation(rec.rows, n)
        final = {row.sysid: row for row in fleet.truth()}
        arrival: list[float | None] = []
        for i, d in enumerate(lift_planar(mission, mission.takeoff_altitude).drones):
            row = final.get(i + 1)
            pos = None if row is None else (row.north, row.east, row.down)
            arrival.append(None if pos is None else math.dist(pos, d.goal.position))
        return DemoFlight(result, truth_sep, arrival)


def _report_lines(out_dir: Path) -> list[str]:
    """Make the report from the flight log and print it; its summary lines (none: failed)."""
    from .report import MISSION_NAME, ReportError, make_report

    try:
        _, lines = make_report(out_dir, str(out_dir / MISSION_NAME))
    except ReportError as exc:
        err(f"demo: no report: {exc}")
        return []
    if lines:
        print("\nreport (from the flight log):")
        print("\n".join(lines))
    return lines


def _sep_text(flight: DemoFlight) -> str:
    """The ground-truth minimum separation as printed."""
    sep = flight.truth_separation
    return "n/a" if sep is None else f"{sep:.3f} m"


def _print_truth(mission: Mission, flight: DemoFlight, out_dir: Path) -> None:
    """The certified, measured and true separations side by side, and the true arrivals."""
    r = float(mission.limits.safety_distance)
    e = flight.result.tracking_tolerance
    print("\nseparation, side by side:")
    if e is not None:
        print(f"  certified by the plan   >= {r + 2 * e:.3f} m  (R {r:g} m + 2e, e = {e:g} m)")
    sep = flight.result.min_separation
    measured = "n/a" if sep is None else f"{sep:.3f} m"
    print(f"  measured (telemetry)    {measured}")
    print(f"  ground truth (the mock) {_sep_text(flight)}  (must be >= R = {r:g} m)")
    print("\nground truth (the mock's true states, fleet frame about the mission origin):")
    for d, dist in zip(mission.drones, flight.arrival, strict=True):
        print(f"  {d.id}: final distance to goal " + ("n/a" if dist is None else f"{dist:.3f} m"))
    print(f"flight log: {out_dir / 'flight.jsonl'}\nreport: {out_dir / 'report.png'}")


def _failures(mission: Mission, flight: DemoFlight, reported: bool) -> list[str]:
    """Why the demo failed: the flight, a drone far from its goal, the true separation below
    R, no report; empty if it passed."""
    r = float(mission.limits.safety_distance)
    result, truth_sep = flight.result, flight.truth_separation
    reasons = []
    if not result.ok:
        reasons.append(f"the flight failed ({result.outcome.value}): {result.reason}")
    far = [
        d.id
        for d, dist in zip(mission.drones, flight.arrival, strict=True)
        if dist is None or dist > DEMO_ARRIVAL_TOLERANCE
    ]
    if far:
        reasons.append(f"not within {DEMO_ARRIVAL_TOLERANCE:g} m of the goal: {', '.join(far)}")
    if len(mission.drones) >= 2 and (truth_sep is None or truth_sep < r):
        reasons.append(f"ground-truth min separation {_sep_text(flight)} < R = {r:g} m")
    if not reported:
        reasons.append("no report")
    return reasons


def fly_demo(
    out_dir: Path,
    mission_path: Path,
    speed_factor: float = DEMO_SPEED,
    model: str = DEMO_MODEL,
    defaults: dict[str, Any] | None = None,
    http: str | None = None,
    http_control: bool = False,
) -> bool:
    """Fly ``mission_path`` against an in-process mock fleet; log, report and verdict (True:
    passed). ``defaults``: the scenario's ``origin`` and ``tracking_tolerance`` where the
    mission has none; ``http``: the live view's address (``fly --http``)."""
    import asyncio

    from sitl_mock import free_port_block

    base = with_defaults(load_mission(str(mission_path)), defaults or {})
    if base.origin is None:
        raise UsageError(f"{mission_path}: the demo needs a mission with an origin")
    make_dir(out_dir)
    n = len(base.drones)
    try:
        port = free_port_block(n)
    except OSError as exc:
        raise UsageError(f"demo: {exc}") from None
    mission = _mock_mission(base, port, mission_path, out_dir)
    print(
        f"demo: {n} mock vehicles ({model} model) on 127.0.0.1:{port}..{port + n - 1}, speed "
        f"factor {speed_factor:g}; flying {shown(mission_path)}",
        flush=True,
    )
    flight = _fly_mock(mission, out_dir, port, speed_factor, model, http, http_control)
    try:
        done = asyncio.run(asyncio.wait_for(flight, DEMO_TIMEOUT))
    except TimeoutError:
        err(f"demo: FAILED: the flight did not finish within {DEMO_TIMEOUT:g} s")
        return False
    print("\n".join(done.result.lines(float(mission.limits.safety_distance))))
    reported = bool(_report_lines(out_dir))
    _print_truth(mission, done, out_dir)
    reasons = _failures(mission, done, reported)
    if reasons:
        err("demo: FAILED: " + "; ".join(reasons))
        return False
    r = float(mission.limits.safety_distance)
    print(
        f"demo: OK: every drone within {DEMO_ARRIVAL_TOLERANCE:g} m of its goal, ground-truth "
        f"min separation {_sep_text(done)} >= {r:g} m"
    )
    return True
