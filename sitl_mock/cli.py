"""``sitl-mock``: run a fleet of mock MAVLink vehicles until Ctrl-C or SIGTERM."""

from __future__ import annotations

import argparse
import asyncio
import gc
import math
import signal
import sys
from collections.abc import Sequence

from .faults import FaultError
from .fleet import DEFAULT_ORIGIN, MODELS, FleetError, MockFleet
from .signing import SigningError, read_signing_key_file
from .traffic import Intruder, parse_intruder

__all__ = ["main", "build_parser"]


class _Formatter(argparse.ArgumentDefaultsHelpFormatter):
    """``(default: X)`` after every option's help that has a default to show (not None or
    off) and does not say it already."""

    def _get_help_string(self, action: argparse.Action) -> str:
        text = action.help or ""
        default = action.default
        shown = not (default is None or default is False or default == [])
        if not shown or default is argparse.SUPPRESS or "(default" in text:
            return text
        return super()._get_help_string(action) or text


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> None:  # type: ignore[override]
        """One clear line, exit 2."""
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def _origin(text: str) -> tuple[float, float, float]:
    parts = text.split(",")
    try:
        lat, lon, alt = (float(p) for p in parts)
    except ValueError as e:
        raise argparse.ArgumentTypeError(
            f"expected LAT,LON,ALT in degrees and metres, got {text!r}"
        ) from e
    if not all(math.isfinite(x) for x in (lat, lon, alt)):
        raise argparse.ArgumentTypeError(f"origin must be finite, got {text!r}")
    if not (-90 <= lat <= 90 and -180 <= lon <= 180):
        raise argparse.ArgumentTypeError(f"latitude/longitude out of range in {text!r}")
    return lat, lon, alt


def _positive_int(text: str) -> int:
    try:
        v = int(text)
    except ValueError as e:
        raise argparse.ArgumentTypeError(f"expected a whole number, got {text!r}") from e
    if v < 1:
        raise argparse.ArgumentTypeError(f"must be at least 1, got {v}")
    return v


def _positive_float(text: str) -> float:
    try:
        v = float(text)
    except ValueError as e:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from e
    if not (v > 0 and math.isfinite(v)):
        raise argparse.ArgumentTypeError(f"must be > 0, got {text}")
    return v


def _nonneg_float(text: str) -> float:
    try:
        v = float(text)
    except ValueError as e:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from e
    if not (v >= 0 and math.isfinite(v)):
        raise argparse.ArgumentTypeError(f"must be >= 0, got {text}")
    return v


def _wind(text: str) -> dict:
    """N,E[,D[,GUST]] in m/s -> a wind spec of sitl_mock.model."""
    try:
        parts = [float(x) for x in text.split(",")]
    except ValueError as e:
        raise argparse.ArgumentTypeError(f"bad wind {text!r}: expected N,E[,D[,GUST]]") from e
    if not 2 <= len(parts) <= 4 or not all(math.isfinite(x) for x in parts):
        raise argparse.ArgumentTypeError(f"bad wind {text!r}: expected N,E[,D[,GUST]]")
    steady = tuple(parts[:3]) + (0.0,) * (3 - len(parts[:3]))
    gust = parts[3] if len(parts) == 4 else 0.0
    if gust < 0:
        raise argparse.ArgumentTypeError(f"bad wind {text!r}: gusts must be >= 0")
    return {"steady": steady, "gust_sigma": (gust, gust, gust / 2.0)}


def _intruder(text: str) -> Intruder:
    try:
        return parse_intruder(text)
    except ValueError as e:
        raise argparse.ArgumentTypeError(str(e)) from e


def _port(text: str) -> int:
    v = _positive_int(text)
    if v > 65535:
        raise argparse.ArgumentTypeError(f"port must be 1..65535, got {v}")
    return v


def build_parser() -> argparse.ArgumentParser:
    """The command line parser."""
    p = _Parser(
        prog="sitl-mock",
        description="Mock PX4/ArduPilot SITL vehicles speaking MAVLink 2 on loopback.",
        formatter_class=_Formatter,
    )
    p.add_argument("--vehicles", "-n", type=_positive_int, default=1, help="number of vehicles")
    p.add_argument(
        "--flavor", choices=("px4", "ardupilot"), default="px4", help="autopilot to mock"
    )
    p.add_argument(
        "--origin",
        type=_origin,
        default=DEFAULT_ORIGIN,
        metavar="LAT,LON,ALT",
        help="geodetic origin of the fleet frame (default: %(default)s)",
    )
    p.add_argument(
        "--spawn",
        default="grid:3",
        metavar="grid:SPACING|FILE",
        help="spawn layout: square grid SPACING m apart, or a YAML list of [north, east]",
    )
    p.add_argument("--speed-factor", type=_positive_float, default=1.0, help="sim s per wall s")
    p.add_argument("--faults", metavar="FILE", help="YAML fault file (see docs/sitl-mock.md)")
    p.add_argument("--record", metavar="CSV", help="write ground truth t,sysid,north,...,vd")
    p.add_argument(
        "--record-rate", type=_positive_float, metavar="HZ", help="truth rate (default: physics)"
    )
    p.add_argument("--tcp", action="store_true", help="ArduPilot-SITL-like TCP servers")
    p.add_argument(
        "--shared-link",
        action="store_true",
        help="every vehicle behind one UDP port / one TCP server, as behind one radio or "
        "router (give each drone its system_id)",
    )
    p.add_argument("--host", default="127.0.0.1", help="address to bind and send to")
    p.add_argument(
        "--base-port",
        type=_port,
        help="UDP port vehicle 0 sends to (default 14540, +1 per vehicle) or TCP port it "
        "listens on (default 5760, +10 per vehicle)",
    )
    p.add_argument(
        "--physics-rate",
        type=_positive_float,
        default=250.0,
        metavar="HZ",
        help="physics steps per sim second",
    )
    p.add_argument("--seed", type=int, default=0, help="seed of the noise and gusts")
    p.add_argument(
        "--model",
        choices=MODELS,
        help="vehicle model: the fitted px4 or ardupilot controller, or the ideal double "
        "integrator (default: the flavor's own)",
    )
    p.add_argument(
        "--clock-rate",
        type=_positive_float,
        default=1.0,
        metavar="R",
        help="vehicle boot-clock seconds per sim second, like a SITL under load",
    )
    p.add_argument(
        "--wind",
        type=_wind,
        metavar="N,E[,D[,GUST]]",
        help="steady wind (m/s, NED, blowing towards) plus gusts of GUST m/s RMS (default none)",
    )
    p.add_argument(
        "--noise", action="store_true", help="position-estimate error like the flavor's SITL"
    )
    p.add_argument(
        "--estimate-delay",
        type=_nonneg_float,
        metavar="S",
        help="ArduPilot: position estimate S s after boot (default 41, the recorded ArduCopter "
        "start-up; origin and arming scale with it)",
    )
    p.add_argument(
        "--spool-up",
        type=_nonneg_float,
        metavar="S",
        help="ArduPilot: NAV_TAKEOFF to the start of the climb (default 3.35)",
    )
    p.add_argument(
        "--duration", type=_positive_float, metavar="S", help="stop after S wall seconds"
    )
    p.add_argument(
        "--signing-key-file",
        metavar="FILE",
        help="MAVLink 2 signing key shared by all vehicles: 32 raw bytes, 64 hex digits or a "
        "passphrase (SHA-256 of it); unsigned or badly signed messages are then dropped",
    )
    p.add_argument(
        "--adsb-intruder",
        type=_intruder,
        action="append",
        default=[],
        metavar="ICAO:N,E,D:VN,VE,VD[:T]",
        help="an aircraft every vehicle reports with ADSB_VEHICLE at 2 Hz: hex ICAO address, "
        "at N,E,D m (fleet NED) at sim time T (default 0) flying VN,VE,VD m/s (repeatable)",
    )
    return p


def _describe(fleet: MockFleet) -> list[str]:
    kind = "TCP" if fleet.transport == "tcp" else "UDP"
    o = fleet.origin
    lines = [
        f"sitl-mock: {fleet.n} {fleet.flavor} vehicle(s) over {kind}, origin "
        f"{o[0]:.6f},{o[1]:.6f},{o[2]:.1f}, speed factor {fleet.speed_factor:g}, "
        f"physics {fleet.physics_rate:g} Hz"
        + (", MAVLink 2 signing on" if fleet.signing_key is not None else "")
        + (", all behind one shared link" if fleet.shared_link else "")
    ]
    for i in range(fleet.n):
        n, e = fleet.spawn[i]
        where = (
            f"sends to {fleet.host}:{fleet.port(i)}"
            if fleet.transport == "udp"
            else f"listens on {fleet.host}:{fleet.port(i)}"
        )
        lines.append(
            f"  vehicle {i}: sysid {i + 1}, spawn N {n:g} E {e:g}, {where}  "
            f"MAVSDK: {fleet.url(i, 'mavsdk')}  pymavlink: {fleet.url(i, 'pymavlink')}"
        )
    lines.append("Ctrl-C or SIGTERM to stop.")
    return lines


def _fleet_kwargs(args: argparse.Namespace) -> dict:
    """MockFleet arguments from the command line (one place for validation and the run).

    Reads the signing key file, if any: FleetError when it cannot be used."""
    signing_key = None
    if args.signing_key_file is not None:
        try:
            signing_key = read_signing_key_file(args.signing_key_file)
        except SigningError as e:
            raise FleetError(str(e)) from e
    return dict(
        n=args.vehicles,
        flavor=args.flavor,
        origin=args.origin,
        spawn=args.spawn,
        speed_factor=args.speed_factor,
        faults=args.faults,
        record=args.record,
        record_rate=args.record_rate,
        transport="tcp" if args.tcp else "udp",
        shared_link=args.shared_link,
        host=args.host,
        base_port=args.base_port,
        seed=args.seed,
        physics_rate=args.physics_rate,
        estimate_delay=args.estimate_delay,
        spool_up=args.spool_up,
        signing_key=signing_key,
        model=args.model,
        clock_rate=args.clock_rate,
        wind=args.wind,
        noise=True if args.noise else None,
        intruders=args.adsb_intruder,
    )


async def _run(args: argparse.Namespace, kwargs: dict) -> int:
    fleet = MockFleet(**kwargs)
    stop = asyncio.Event()
    loop = asyncio.get_running_loop()
    for sig in (signal.SIGINT, signal.SIGTERM):
        loop.add_signal_handler(sig, stop.set)
    # the vehicles fly in real time: a full collection over the imports' objects would stall
    # the physics; only what is allocated from here on is ever walked
    gc.freeze()
    try:
        await fleet.start()
    except FleetError as e:
        print(f"sitl-mock: error: {e}", file=sys.stderr)
        await fleet.stop()
        return 2
    except OSError as e:
        print(
            f"sitl-mock: error: cannot open a socket on {args.host}: {e.strerror or e}",
            file=sys.stderr,
        )
        await fleet.stop()
        return 1
    try:
        print("\n".join(_describe(fleet)), flush=True)
        if args.duration is not None:
            try:
                await asyncio.wait_for(stop.wait(), args.duration)
            except TimeoutError:
                pass
        else:
            await stop.wait()
    finally:
        await fleet.stop()
        for sig in (signal.SIGINT, signal.SIGTERM):
            loop.remove_signal_handler(sig)
    print("\n".join(fleet.stats_lines()), flush=True)
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``sitl-mock``; returns the exit status."""
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        # Validate everything (spawn file, faults file, key file, ports) before opening any
        # socket; the key file is read once, here.
        kwargs = _fleet_kwargs(args)
        MockFleet(**{**kwargs, "record": None})
    except (FleetError, FaultError) as e:
        print(f"sitl-mock: error: {e}", file=sys.stderr)
        return 2
    try:
        return asyncio.run(_run(args, kwargs))
    except KeyboardInterrupt:  # a second Ctrl-C during shutdown
        return 130


if __name__ == "__main__":
    sys.exit(main())
