"""Command line: ``gcs-bezier plan | check | bench | demo | fly | report | export``.

Exit statuses: :data:`EXIT_CODES`, the one table both ``--help`` texts print (``fly`` adds
3 to 6 to the planner's 0, 1, 2 and 130), :func:`exit_status`, the one place an error
becomes one, and :func:`flight_status`, the one place how a flight ended (the service's
:class:`~gcs_bezier.service.Outcome`) becomes one. A plan that is not certified is never
written. The demo harness is :mod:`gcs_bezier.demo`.
"""

from __future__ import annotations

import argparse
import math
import os
import sys
import textwrap
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

from .cli_common import (
    Rejected,
    certify,
    check_plot_format,
    err,
    print_summary,
    save_outputs,
    say_no_plan,
    summary_lines,
    writable_target,
    write_atomically,
)
from .demo import DEMO_MODEL, DEMO_OUT, DEMO_SPEED, SCENARIOS
from .errors import GcsBezierError, UsageError
from .mission import load_mission, parse_constraints
from .plan import Plan

if TYPE_CHECKING:
    from .mission import Mission
    from .service import FlightConfig, FlightResult, Outcome

PROG = "gcs-bezier"
SOLVERS = ("auto", "daqp", "piqp", "osqp")
EXIT_OK, EXIT_NO_PLAN, EXIT_USAGE, EXIT_INTERRUPTED = 0, 1, 2, 130
#: ``fly`` only: how a flight ended (:data:`OUTCOME_STATUSES`)
EXIT_NOT_READY, EXIT_ABORTED, EXIT_NOT_ARRIVED, EXIT_SAFETY = 3, 4, 5, 6
#: the output pipe was closed early (``gcs-bezier check ... | head``): 128 + SIGPIPE
EXIT_PIPE = 141
#: every exit status and its meaning: the one table the top-level and ``fly`` helps print
EXIT_CODES: tuple[tuple[int, str], ...] = (
    (EXIT_OK, "ok: a certified plan, a check passed; fly: every drone arrived"),
    (EXIT_NO_PLAN, "no certified plan, or the check failed (fly: nothing armed)"),
    (EXIT_USAGE, "bad input: a mission or plan file, an option, a URL, a key file"),
    (EXIT_NOT_READY, "fly: a drone not ready or failing preflight (nothing armed)"),
    (EXIT_ABORTED, "fly: aborted in flight (then hold, land or RTL as on_abort says)"),
    (EXIT_NOT_ARRIVED, "fly: flown, but a drone settled over 0.5 m from its goal"),
    (EXIT_SAFETY, "fly: safety violation, two drones measured closer than R"),
    (EXIT_INTERRUPTED, "interrupted (Ctrl-C, SIGTERM; fly: the fleet holds first)"),
    (EXIT_PIPE, "the output pipe was closed early"),
)
#: how a flight ends (a :class:`~gcs_bezier.service.Outcome`, by name: the service is not
#: imported for the planner's commands) and the exit status ``fly`` ends with: the one table
#: from outcomes to statuses (a test checks it names every outcome once)
OUTCOME_STATUSES: dict[str, int] = {
    "OK": EXIT_OK,
    "NO_PLAN": EXIT_NO_PLAN,
    "UNUSABLE_MISSION": EXIT_USAGE,
    "NOT_READY": EXIT_NOT_READY,
    "ABORTED": EXIT_ABORTED,
    "NOT_ARRIVED": EXIT_NOT_ARRIVED,
    "SAFETY": EXIT_SAFETY,
    "INTERRUPTED": EXIT_INTERRUPTED,
}
#: the statuses ``gcs-bezier fly`` can end with (its bad options and files: 2, Ctrl-C: 130)
FLY_EXIT_CODES = tuple(sorted(set(OUTCOME_STATUSES.values())))


def exit_status_text(codes: Sequence[int] | None = None) -> str:
    """The exit-status table (of ``codes``, default all) as help text, one status a line."""
    rows = [(c, text) for c, text in EXIT_CODES if codes is None or c in codes]
    return "exit status:\n" + "\n".join(f"  {c:>3}  {text}" for c, text in rows)


def _wrapped(text: str) -> str:
    """``text`` filled to 78 columns (for the raw help formatter, which does not wrap)."""
    return textwrap.fill(" ".join(text.split()), 78)


def _version() -> str:
    from importlib import metadata  # only for --version: a tenth of every command's start-up

    try:
        return metadata.version("gcs-bezier")
    except metadata.PackageNotFoundError:  # running from a source tree that is not installed
        return "unknown"


class _VersionAction(argparse.Action):
    """``--version``, with the version looked up only when asked for."""

    def __init__(self, option_strings: list[str], dest: str = argparse.SUPPRESS, **kw: Any):
        super().__init__(option_strings, dest, nargs=0, default=argparse.SUPPRESS, **kw)

    def __call__(self, parser: argparse.ArgumentParser, *args: Any) -> None:
        sys.stdout.write(f"{parser.prog} {_version()}\n")  # as argparse's own, on stdout
        parser.exit()


# ---------------------------------------------------------------------------------------------
# Argument parsing
# ---------------------------------------------------------------------------------------------


def _constraints_arg(text: str) -> str:
    """argparse type for ``--constraints``: the mission file's syntax and messages."""
    try:
        parse_constraints(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None
    return text.strip()


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of ``gcs-bezier`` (the ``bench`` arguments are not parsed here)."""
    parser = argparse.ArgumentParser(
        prog=PROG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
        description=_wrapped(
            "Plan certified collision-free Bézier trajectories for a fleet of drones "
            "(Sabetghadam, Cunha, Pascoal) and fly them over MAVLink on PX4 or ArduPilot. "
            "Every plan is checked over continuous time by an exact checker; a plan that fails "
            "is never written."
        ),
        epilog=exit_status_text(),
    )
    parser.add_argument("--version", action=_VersionAction, help="show the version and exit")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True
    _add_plan_parser(sub)
    _add_check_parser(sub)
    sub.add_parser(
        "bench",
        help="run the planner benchmark (gcs-bezier bench --help for its options)",
        add_help=False,
    )
    _add_demo_parser(sub)
    _add_report_parser(sub)
    _add_fly_parser(sub)
    _add_export_parser(sub)
    return parser


def _add_plan_parser(sub: Any) -> None:
    """The ``plan`` subcommand's arguments."""
    p = sub.add_parser(
        "plan",
        help="plan a mission, certify it, write the plan JSON",
        description=(
            "Plan MISSION (YAML, see docs/mission-format.md), certify the plan with the exact "
            "checker and write it as JSON (docs/plan-format.md). Exit 0 if certified; exit 1 "
            "and write nothing if no certified plan was found (an existing output file is "
            "left untouched)."
        ),
    )
    p.add_argument("mission", metavar="MISSION.yaml", help="mission file")
    p.add_argument(
        "-o",
        "--output",
        metavar="PLAN.json",
        help="where to write the plan (default: the mission's name with .plan.json for .yaml, "
        "in the current directory: swap16.yaml gives ./swap16.plan.json)",
    )
    p.add_argument("--plot", metavar="PLAN.png", help="also draw the plan into this image")
    p.add_argument(
        "--constraints",
        type=_constraints_arg,
        metavar="METHOD",
        help="override planner.constraints: hull, elevate:R, subdivide:S or adaptive",
    )
    p.add_argument(
        "--solver", choices=SOLVERS, default="auto", help="QP solver (default: %(default)s)"
    )
    p.add_argument("-q", "--quiet", action="store_true", help="print nothing on success")


def _add_check_parser(sub: Any) -> None:
    """The ``check`` subcommand's arguments."""
    c = sub.add_parser(
        "check",
        help="check a plan JSON against its mission",
        description=(
            "Check PLAN against MISSION over continuous time (separation, obstacles, speed and "
            "acceleration limits, boundary conditions, continuity) and print the report. "
            "Exit 0 if certified, 1 if not."
        ),
    )
    c.add_argument("plan", metavar="PLAN.json", help="plan file")
    c.add_argument("--mission", required=True, metavar="MISSION.yaml", help="mission file")


def _add_demo_parser(sub: Any) -> None:
    """The ``demo`` subcommand's arguments (gcs_bezier/demo.py does the work)."""
    d = sub.add_parser(
        "demo",
        help="fly the five-drone example against the in-process mock fleet; write the report",
        description=(
            "Start sitl_mock in-process (loopback, sped up), fly MISSION against it, write the "
            "flight log, report.png and summary.txt into DIR and print the summary. Exit 0 only "
            "if every drone arrived within 0.5 m of its goal and the ground-truth minimum "
            "separation stayed at least R; exit 1 otherwise. "
            "With --plan-only: plan, certify and draw the mission (plan.json, plan.png)."
        ),
    )
    d.add_argument(
        "--out",
        metavar="DIR",
        default=str(DEMO_OUT),
        help="output directory, created if needed (default: %(default)s)",
    )
    d.add_argument(
        "--mission",
        metavar="MISSION.yaml",
        help="mission to fly (default: the scenario's, from the example missions installed "
        "with the package)",
    )
    d.add_argument(
        "--scenario",
        choices=tuple(SCENARIOS),
        default="paper-ex2",
        help="paper-ex2: the paper's five drones swapping places (minimum time); paper-ex1: "
        "its two drones in the plane, whose moving obstacles appear at t = 5.6 s and 6.8 s "
        "and are replanned for in flight (default: %(default)s)",
    )
    d.add_argument(
        "--model",
        choices=("ideal", "px4", "ardupilot"),
        default=DEMO_MODEL,
        help="the mock's vehicle model: ideal tracking, or the controller fitted to real PX4 "
        "or ArduCopter SITL flights (default: %(default)s)",
    )
    d.add_argument(
        "--plan-only",
        action="store_true",
        help="only plan, certify and draw the mission (plan.json, plan.png); fly nothing",
    )
    d.add_argument(
        "--speed-factor",
        type=_positive_float,
        default=None,
        metavar="F",
        help=f"sim seconds per wall second of the mock fleet (default: {DEMO_SPEED:g}; "
        f"paper-ex1: {SCENARIOS['paper-ex1'].speed:g})",
    )
    _add_http_args(d)


def _add_report_parser(sub: Any) -> None:
    """The ``report`` subcommand's arguments."""
    r = sub.add_parser(
        "report",
        help="turn a flight log (fly --log DIR) into report.png and summary.txt",
        description=(
            "Read DIR/flight.jsonl, draw planned vs flown paths, the measured separation over "
            "time with R and each drone's tracking error into DIR/report.png, and print and "
            "write the summary (DIR/summary.txt). Exit 0 on success, 2 if DIR or its log is "
            "missing or corrupt."
        ),
    )
    r.add_argument("dir", metavar="DIR", help="the flight's log directory")
    r.add_argument(
        "--mission",
        metavar="MISSION.yaml",
        help="mission flown, for its safety distance R (default: DIR/mission.yaml, else the "
        "log's summary)",
    )


def _positive_float(text: str) -> float:
    """argparse type: a finite number > 0."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
    if not (math.isfinite(value) and value > 0):
        raise argparse.ArgumentTypeError(f"must be a number > 0, got {text!r}")
    return value


def _add_fly_parser(sub: Any) -> None:
    """The ``fly`` subcommand's arguments."""
    f = sub.add_parser(
        "fly",
        help="fly a mission over MAVLink: PX4 (offboard) or ArduPilot (GUIDED)",
        formatter_class=argparse.RawDescriptionHelpFormatter,
        description=_wrapped(
            "Connect to every drone of MISSION (its link URLs; PX4 or ArduPilot), check them, "
            "plan a certified climb and transition from where they are to the mission start "
            "states and the mission itself, then arm and stream setpoints (PX4: offboard, "
            "ArduPilot: GUIDED) until every drone has arrived."
        ),
        epilog=exit_status_text(FLY_EXIT_CODES),
    )
    f.add_argument("mission", metavar="MISSION.yaml", help="mission file (with origin and links)")
    f.add_argument(
        "--dry-run",
        action="store_true",
        help="connect, check and plan; arm nothing (--plan-out saves the plan certified)",
    )
    f.add_argument(
        "--plan-out",
        metavar="PLAN.json",
        help="write the certified plan (climb, transition and mission, fleet frame; the last "
        "one after a replan or resume) to this file; --log DIR keeps it as DIR/plan.json too",
    )
    f.add_argument(
        "--clamp-limits",
        action="store_true",
        help="lower the mission's v_max / a_max to what every drone's own parameters allow "
        "instead of refusing the mission (preflight reads them)",
    )
    f.add_argument(
        "--level-ground",
        action="store_true",
        help="the drones stand on level ground at the mission origin's altitude: place each "
        "one's ground there instead of trusting its origin altitude (which differs per boot)",
    )
    f.add_argument(
        "--no-lag-compensation",
        dest="lag_compensation",
        action="store_false",
        help="send the plan as it is, not ahead of the mission clock by each autopilot's "
        "recorded lag (by default PX4's setpoints lead by 0.30 s horizontally and 0.15 s "
        "vertically; ArduPilot's by nothing)",
    )
    f.add_argument(
        "--log",
        metavar="DIR",
        help="write the JSON-lines flight log into DIR, with the mission file as given "
        "(DIR/mission.yaml) and the certified plan (DIR/plan.json): what gcs-bezier report DIR "
        "reads; and every link's frames as DIR/flight.tlog (MAVProxy / QGroundControl replay)",
    )
    _add_fly_traffic_args(f)
    _add_fly_policy_args(f)
    _add_fly_link_args(f)
    _add_ground_args(f)
    _add_http_args(f)


def _add_fly_traffic_args(f: argparse.ArgumentParser) -> None:
    """``fly``'s obstacles and traffic in flight, replanning, and a sped-up mock's factor."""
    f.add_argument(
        "--obstacle-feed",
        metavar="HOST:PORT",
        help="take JSON obstacle updates on this UDP endpoint in flight and replan for them "
        "(scripts/send_obstacle.py sends one; see docs/operations.md)",
    )
    f.add_argument(
        "--no-traffic",
        action="store_true",
        help="do not take ADSB_VEHICLE reports and MAVLink vehicles that are not the "
        "mission's, heard on the links, as moving obstacles (taken by default)",
    )
    f.add_argument(
        "--replan-drift",
        type=_positive_float,
        default=None,
        metavar="SHARE",
        help="replan a drone measured more than SHARE x e off its plan (0 < SHARE < 1) from "
        "its measured state, before it reaches e and holds the fleet (default: off)",
    )
    f.add_argument(
        "--traffic-radius",
        type=_positive_float,
        default=10.0,
        metavar="M",
        help="keep-out radius of an ADS-B intruder, m (default: %(default)s)",
    )
    f.add_argument(
        "--traffic-drone-radius",
        type=_positive_float,
        default=2.0,
        metavar="M",
        help="keep-out radius of a MAVLink vehicle that is not the mission's, m "
        "(default: %(default)s)",
    )
    f.add_argument(
        "--speed-factor",
        type=_positive_float,
        default=1.0,
        metavar="F",
        help="sim seconds per wall second, for a sped-up sitl_mock (default: %(default)s)",
    )


def _add_fly_policy_args(f: argparse.ArgumentParser) -> None:
    """``fly``'s flight policy: what the mission file says, overridden."""
    policy = "default: the mission's, else %s"
    f.add_argument(
        "--on-arrival",
        choices=("hold", "land"),
        help="at the goals: hold (the autopilot's hold mode) or land (" + policy % "hold" + ")",
    )
    f.add_argument(
        "--on-abort",
        choices=("hold", "land", "rtl"),
        help="after an abort or Ctrl-C, once the fleet holds: stay, land, or return to launch "
        "with the autopilot's own RTL (not deconflicted; " + policy % "hold" + ")",
    )
    f.add_argument(
        "--on-link-return",
        choices=("hold", "resume", "land"),
        help="a lost link that comes back: keep holding and stop, re-plan to the goals and go "
        "on, or land the fleet (" + policy % "hold" + ")",
    )
    f.add_argument(
        "--on-link-loss",
        choices=("hold", "replan"),
        help="a drone lost in flight: the others hold, or fly on replanned around where its "
        "failsafe can take it (" + policy % "hold" + ")",
    )
    f.add_argument(
        "--takeoff-altitude",
        type=_positive_float,
        metavar="M",
        help="climb before the transition, metres above ground (" + policy % "2.5" + ")",
    )
    f.add_argument(
        "--stream-rate",
        type=_positive_float,
        metavar="HZ",
        help="setpoints per second per drone, up to 100 (" + policy % "20" + ")",
    )
    f.add_argument(
        "--max-tracking-error",
        type=_positive_float,
        metavar="M",
        help="hold the fleet when a drone is this far off its plan (" + policy % "1.5" + ")",
    )


def _add_fly_link_args(f: argparse.ArgumentParser) -> None:
    """``fly``'s links: signing, the connection timeout, how far a drone's origin may be."""
    f.add_argument(
        "--signing-key-file",
        metavar="FILE",
        help="MAVLink 2 signing key (64 hex digits, 32 bytes or a passphrase): sign what is "
        "sent, drop what arrives unsigned (default: the mission's signing.key_file, else none)",
    )
    f.add_argument(
        "--allow-unsigned",
        action="store_true",
        help="with a signing key: accept unsigned messages too",
    )
    f.add_argument(
        "--connect-timeout",
        type=_positive_float,
        default=15.0,
        metavar="S",
        help="seconds to wait for each drone's HEARTBEAT, position and origin "
        "(default: %(default)s)",
    )
    f.add_argument(
        "--max-origin-distance",
        type=_positive_float,
        default=1000.0,
        metavar="M",
        help="refuse a drone whose origin is farther than this from the mission origin "
        "(default: %(default)s)",
    )


def _http_address(text: str) -> str:
    """A ``--http`` address: ``HOST:PORT`` or ``PORT`` (loopback)."""
    from .web import parse_address

    try:
        parse_address(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None
    return text


def _add_http_args(p: argparse.ArgumentParser) -> None:
    """The live view in a browser (gcs_bezier.web): ``--http``, ``--http-control``."""
    p.add_argument(
        "--http",
        type=_http_address,
        metavar="HOST:PORT",
        help="serve a live view of the flight to a browser, e.g. 127.0.0.1:8080 (a PORT alone: "
        "this machine only; another address must be given as an IP and is warned about)",
    )
    p.add_argument(
        "--http-control",
        action="store_true",
        help="with --http: the page's hold all / land all buttons work (off: they answer 403)",
    )


def _link_url_arg(text: str) -> str:
    """A ``--forward`` URL, checked as a link URL is (with a suggestion when refused)."""
    from .link import LinkError, parse_url

    try:
        parse_url(text)
    except LinkError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None
    return text


def _mavlink_id(text: str) -> int:
    if not text.isdigit() or not 1 <= int(text) <= 255:
        raise argparse.ArgumentTypeError(f"a MAVLink id is 1..255, got {text!r}")
    return int(text)


def _add_ground_args(f: argparse.ArgumentParser) -> None:
    """``fly``'s ground identity and ground stations alongside (QGroundControl)."""
    f.add_argument(
        "--ground-system-id",
        type=_mavlink_id,
        default=254,
        metavar="N",
        help="this ground's MAVLink system id (default: %(default)s; QGroundControl is 255)",
    )
    f.add_argument(
        "--ground-component-id",
        type=_mavlink_id,
        default=190,
        metavar="N",
        help="this ground's MAVLink component id (default: %(default)s)",
    )
    f.add_argument(
        "--forward",
        action="append",
        default=[],
        type=_link_url_arg,
        metavar="URL",
        help="relay every vehicle's traffic to a ground station and its frames back, e.g. "
        "udpout://127.0.0.1:14550 for QGroundControl (repeatable); a mode change from it "
        "takes that drone over: the service stops commanding it, the others hold",
    )
    f.add_argument(
        "--forward-trust",
        action="store_true",
        help="with signing: sign the ground station's unsigned frames with the fleet's key "
        "instead of refusing them",
    )


def cmd_fly(args: argparse.Namespace) -> int:
    """``gcs-bezier fly``: the flight service (gcs_bezier.service)."""
    import asyncio

    from .service import fly_mission

    mission = load_mission(args.mission)
    if args.stream_rate is not None and args.stream_rate > 100:
        raise UsageError(f"--stream-rate: at most 100 Hz (got {args.stream_rate:g})")
    if args.replan_drift is not None and not args.replan_drift < 1.0:
        raise UsageError(f"--replan-drift: a share of e below 1 (got {args.replan_drift:g})")
    key, allow_unsigned = _signing(args, mission)
    if args.http_control and not args.http:
        raise UsageError("--http-control needs --http HOST:PORT")
    if args.forward_trust and (key is None or not args.forward):
        raise UsageError("--forward-trust needs --forward and a signing key")
    plan_out = Path(args.plan_out) if args.plan_out else None
    if plan_out is not None:
        writable_target(plan_out, "plan")
    if args.log:
        _keep_mission(Path(args.mission), Path(args.log))
    config = _flight_config(args, key, allow_unsigned)
    try:
        result = asyncio.run(fly_mission(mission, config, handle_signals=True, status=True))
    except asyncio.CancelledError:
        err(f"{PROG}: interrupted")
        return EXIT_INTERRUPTED
    status = flight_status(result.outcome)
    out = sys.stdout if result.ok else sys.stderr
    print("\n".join(flight_lines(result, status, float(mission.limits.safety_distance))), file=out)
    targets = [plan_out] if plan_out is not None else []
    targets += [Path(args.log) / FLIGHT_PLAN_NAME] if args.log else []
    if result.plan is not None:
        for path in targets:
            _save_flight_plan(result.plan, path)
    return status


def flight_status(outcome: Outcome) -> int:
    """The exit status ``fly`` ends with after a flight that ended with ``outcome``
    (:data:`OUTCOME_STATUSES`)."""
    return OUTCOME_STATUSES[outcome.name]


def flight_lines(result: FlightResult, status: int, safety_distance: float) -> list[str]:
    """The service's summary of ``result``, its first line followed by the exit status
    (``result: FAILED: aborted (exit 4)``)."""
    return [f"{result.outcome.result_line} (exit {status})", *result.details(safety_distance)]


def _flight_config(
    args: argparse.Namespace, key: bytes | None, allow_unsigned: bool
) -> FlightConfig:
    """The :class:`~gcs_bezier.service.FlightConfig` of ``fly``'s options."""
    from .service import FlightConfig

    return FlightConfig(
        on_arrival=args.on_arrival,
        on_abort=args.on_abort,
        on_link_return=args.on_link_return,
        on_link_loss=args.on_link_loss,
        takeoff_altitude=args.takeoff_altitude,
        rate_hz=args.stream_rate,
        max_tracking_error=args.max_tracking_error,
        max_origin_distance=args.max_origin_distance,
        speed_factor=args.speed_factor,
        connect_timeout=args.connect_timeout,
        dry_run=args.dry_run,
        log_dir=args.log,
        signing_key=key,
        allow_unsigned=allow_unsigned,
        lag_compensation=args.lag_compensation,
        clamp_limits=args.clamp_limits,
        level_ground=args.level_ground,
        obstacle_feed=args.obstacle_feed,
        traffic=not args.no_traffic,
        replan_drift=args.replan_drift,
        traffic_radius=args.traffic_radius,
        traffic_drone_radius=args.traffic_drone_radius,
        ground_system_id=args.ground_system_id,
        ground_component_id=args.ground_component_id,
        forward=tuple(args.forward),
        forward_trust=args.forward_trust,
        http=args.http,
        http_control=args.http_control,
    )


#: what ``fly --log DIR`` keeps beside the flight log (``report`` reads the mission)
FLIGHT_MISSION_NAME, FLIGHT_PLAN_NAME = "mission.yaml", "plan.json"


def _keep_mission(mission: Path, log_dir: Path) -> None:
    """Copy the mission file as given into the log folder (before anything connects)."""
    import shutil

    target = log_dir / FLIGHT_MISSION_NAME
    try:
        log_dir.mkdir(parents=True, exist_ok=True)
        if target.exists() and target.samefile(mission):
            return
        write_atomically(target, lambda tmp: shutil.copyfile(mission, tmp))
    except OSError as exc:
        raise UsageError(
            f"{log_dir}: cannot keep the mission there ({exc.strerror or exc})"
        ) from None


def _save_flight_plan(plan: Plan, path: Path) -> None:
    """Write the plan the flight certified; a failure is said, not fatal (the flight is over)."""
    try:
        write_atomically(path, plan.save)
    except OSError as exc:
        err(f"{PROG}: cannot write the plan to {path}: {exc.strerror or exc}")
        return
    print(f"plan: {path}")


def _signing(args: argparse.Namespace, mission: Mission) -> tuple[bytes | None, bool]:
    """The signing key (``--signing-key-file``, else the mission's ``signing.key_file``
    relative to the mission file) and whether unsigned messages are accepted."""
    from .link import LinkError, read_signing_key_file

    allow = bool(args.allow_unsigned or (mission.signing and mission.signing.allow_unsigned))
    if args.signing_key_file:
        path, what = Path(args.signing_key_file), "--signing-key-file"
    elif mission.signing is not None:
        path = Path(args.mission).parent / mission.signing.key_file
        what = f"{args.mission}: signing.key_file"
    else:
        if args.allow_unsigned:
            raise UsageError("--allow-unsigned needs a signing key (--signing-key-file)")
        return None, False
    try:
        return read_signing_key_file(path), allow
    except LinkError as exc:
        raise UsageError(f"{what}: {exc}") from None


# ---------------------------------------------------------------------------------------------
# Commands
# ---------------------------------------------------------------------------------------------


def cmd_plan(args: argparse.Namespace) -> int:
    """``gcs-bezier plan``: plan, certify, write."""
    mission = load_mission(args.mission)
    out = Path(args.output) if args.output else Path(f"{Path(args.mission).stem}.plan.json")
    plot = Path(args.plot) if args.plot else None
    writable_target(out, "plan")
    if plot is not None:
        check_plot_format(plot)
        writable_target(plot, "plot")
    plan, report, reason, hints = certify(mission, args.constraints, args.solver)
    if plan is None or report is None:
        say_no_plan(reason, hints)
        return EXIT_NO_PLAN
    try:
        save_outputs(plan, mission, report, out, plot)
    except Rejected as exc:
        say_no_plan(f"the plan as written to a file fails the check: {exc}", [])
        return EXIT_NO_PLAN
    if not args.quiet:
        lines = summary_lines(mission, plan, report, args.mission)
        lines.append(f"{'plan':<22}  {out}")
        if plot is not None:
            lines.append(f"{'plot':<22}  {plot}")
        print_summary(lines)
    return EXIT_OK


def cmd_check(args: argparse.Namespace) -> int:
    """``gcs-bezier check``: the exact checker's report; exit 0 if certified."""
    from .checker import check_plan

    plan = Plan.load(args.plan)
    mission = load_mission(args.mission)
    if plan.mission and plan.mission != mission.name:
        err(
            f"warning: the plan was made for mission {plan.mission!r}, "
            f"checking it against {mission.name!r}"
        )
    report = check_plan(plan, mission)
    made, now = plan.certified, report.certified
    if made is not None and now is not None and made.separation != now.separation:
        err(
            f"warning: the plan was certified for separation {made.separation:g} m (R "
            f"{made.safety_distance:g} m, e = {made.tracking_tolerance:g} m), checking it for "
            f"{now.separation:g} m (R {now.safety_distance:g} m, e = {now.tracking_tolerance:g} m)"
        )
    print(report.table())
    return EXIT_OK if report.ok else EXIT_NO_PLAN


def _add_export_parser(sub: Any) -> None:
    """The ``export`` subcommand's arguments (gcs_bezier/skyc.py does the work)."""
    from .skyc import DEFAULT_TOLERANCE

    x = sub.add_parser(
        "export",
        help="export a plan for onboard execution (Skybrush .skyc), certified after conversion",
        description=(
            "Convert PLAN to cubic Bézier pieces in Skybrush's NWU show frame, check the "
            "converted trajectories against MISSION with the plan's tracking budget and write "
            "them as a Skybrush show file (see docs/operations.md). Exit 0 if written; exit 1 "
            "and write nothing if the conversion is not certified."
        ),
    )
    x.add_argument("plan", metavar="PLAN.json", help="plan file")
    x.add_argument("--mission", required=True, metavar="MISSION.yaml", help="mission file")
    x.add_argument(
        "--format", choices=("skyc",), default="skyc", help="skyc: a Skybrush show (default)"
    )
    x.add_argument("-o", "--output", required=True, metavar="SHOW.skyc", help="file to write")
    x.add_argument(
        "--tolerance",
        type=_positive_float,
        default=DEFAULT_TOLERANCE,
        metavar="M",
        help="largest distance (m) of the cubic pieces from the plan (default: %(default)g)",
    )
    x.add_argument("-q", "--quiet", action="store_true", help="print nothing on success")


def cmd_export(args: argparse.Namespace) -> int:
    """``gcs-bezier export``: write the Skybrush show if its conversion is certified."""
    from .skyc import SkycExportError, export_skyc

    plan = Plan.load(args.plan)
    mission = load_mission(args.mission)
    out = Path(args.output)
    writable_target(out, "show file")
    try:
        done = export_skyc(plan, mission, out, args.tolerance)
    except SkycExportError as exc:
        err(f"not exported: {exc}")
        return EXIT_NO_PLAN
    if not args.quiet:
        print(
            f"{out}: {len(done.plan.trajectories)} drones, {done.pieces} cubic pieces each, "
            f"within {done.deviation:.3g} m of the plan (tolerance {done.tolerance:g} m); "
            f"min separation {done.report.min_separation:.4g} m; {done.report.verdict()}"
        )
    return EXIT_OK


def cmd_bench(argv: list[str]) -> int:
    """``gcs-bezier bench ARGS``: hand every argument to ``gcs_bezier.bench.main``."""
    from . import bench

    try:
        status = bench.main(argv)
    except SystemExit as exc:  # argparse inside the benchmark (--help, usage errors)
        code = exc.code
        return code if isinstance(code, int) else (0 if code is None else EXIT_USAGE)
    except NotImplementedError:
        err(f"{PROG} bench: the benchmark is not available in this version")
        return EXIT_NO_PLAN
    return int(status or 0)


def cmd_demo(args: argparse.Namespace) -> int:
    """``gcs-bezier demo``: what ``make demo`` runs (a flight; ``--plan-only``: a plan)."""
    from .demo import fly_demo, plan_demo, scenario_mission

    scenario = SCENARIOS[args.scenario]
    mission = Path(args.mission) if args.mission else scenario_mission(args.scenario)
    if args.plan_only:
        return EXIT_OK if plan_demo(Path(args.out), mission) else EXIT_NO_PLAN
    speed = args.speed_factor if args.speed_factor is not None else scenario.speed
    if args.http_control and not args.http:
        raise UsageError("--http-control needs --http HOST:PORT")
    ok = fly_demo(
        Path(args.out), mission, speed, args.model, scenario.defaults, args.http, args.http_control
    )
    return EXIT_OK if ok else EXIT_NO_PLAN


def cmd_report(args: argparse.Namespace) -> int:
    """``gcs-bezier report DIR``: report.png and summary.txt from DIR/flight.jsonl."""
    from .report import make_report

    _, lines = make_report(args.dir, args.mission)
    print_summary(lines)
    return EXIT_OK


# ---------------------------------------------------------------------------------------------
# Entry point
# ---------------------------------------------------------------------------------------------


def main(argv: Sequence[str] | None = None) -> int:
    """Run ``gcs-bezier`` with ``argv`` (default: ``sys.argv[1:]``); returns the exit status."""
    args_list = list(sys.argv[1:] if argv is None else argv)
    try:
        if args_list[:1] == ["bench"]:
            return cmd_bench(args_list[1:])
        parser = build_parser()
        try:
            args = parser.parse_args(args_list)
        except SystemExit as exc:  # --help, --version, usage errors (argparse printed them)
            return exc.code if isinstance(exc.code, int) else EXIT_USAGE
        commands = {
            "plan": cmd_plan,
            "check": cmd_check,
            "demo": cmd_demo,
            "fly": cmd_fly,
            "report": cmd_report,
            "export": cmd_export,
        }
        status = commands[args.command](args)
        sys.stdout.flush()  # a closed output pipe shows up here, not at interpreter exit
        return status
    except GcsBezierError as exc:  # bad input, or what a command could not do: one message
        err(str(exc))
        return exit_status(exc)
    except KeyboardInterrupt:
        err(f"{PROG}: interrupted")
        return EXIT_INTERRUPTED
    except BrokenPipeError:
        _silence_stdout()
        return EXIT_PIPE


#: each kind of error a command lets through (module.class) and its exit status, the first
#: match winning; any other project error: the command could not do its work
ERROR_STATUSES: tuple[tuple[str, int], ...] = (
    *(
        (f"gcs_bezier.{kind}", EXIT_USAGE)
        for kind in (
            "errors.UsageError",
            "mission.MissionError",
            "plan.PlanFormatError",
            "limits.FileTooLarge",
            "report.ReportError",
            "link.errors.LinkError",
            "frames.FrameError",
            "service.fence.GeofenceUnusable",
            "example_missions.ExamplesMissing",
        )
    ),
    ("gcs_bezier.skyc.SkycExportError", EXIT_NO_PLAN),
    ("gcs_bezier.cli_common.Rejected", EXIT_NO_PLAN),
)


def exit_status(exc: GcsBezierError) -> int:
    """The exit status of ``exc``, an error a command let through: the one mapping from the
    project's exceptions to exit statuses (:data:`ERROR_STATUSES`). A kind whose module was
    never imported is skipped, not imported (some are slow to): ``exc`` cannot be one."""
    for qualified, status in ERROR_STATUSES:
        module, _, name = qualified.rpartition(".")
        kind = getattr(sys.modules.get(module), name, None)
        if isinstance(kind, type) and isinstance(exc, kind):
            return status
    return EXIT_NO_PLAN


def _silence_stdout() -> None:
    """Point stdout at the null device so that the exit-time flush to a closed pipe stays
    quiet (no "Exception ignored" message)."""
    try:
        fd = sys.stdout.fileno()
    except (AttributeError, OSError, ValueError):  # replaced by a test harness: nothing to do
        return
    devnull = os.open(os.devnull, os.O_WRONLY)
    os.dup2(devnull, fd)
    os.close(devnull)


if __name__ == "__main__":
    sys.exit(main())
