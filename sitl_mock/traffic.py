"""Intruders: aircraft that are not in the fleet, flying straight at a constant velocity.

``kind="adsb"`` (manned traffic with a transponder): every vehicle reports it with
ADSB_VEHICLE at ``rate`` Hz from its own autopilot (system id, component 1), as a PX4 or an
ArduPilot with an ADS-B receiver forwards what it hears: position (1e-7 deg, mm AMSL,
geometric altitude), heading and horizontal speed, vertical speed (positive up), all flagged
valid, ``tslc`` 0. ``kind="mavlink"``: a foreign drone of system id ``sysid`` heard on every
vehicle's link, sending HEARTBEAT (1 Hz) and GLOBAL_POSITION_INT (``rate`` Hz) itself.

The true track is :meth:`Intruder.position` (fleet frame, NED metres about the fleet origin,
sim seconds): the ground truth tests compare drones with. Intruders report from ``appear``
(sim s) on, until ``until`` if given.

Spec strings (``sitl-mock --adsb-intruder``, :func:`parse_intruder`)::

    ICAO:N,E,D:VN,VE,VD[:APPEAR]        e.g.  4840D6:60,-5,-5:-6,0,0:10
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

from pymavlink.dialects.v20 import common as mavlink

from .geo import ned_to_geodetic

__all__ = ["Intruder", "TrafficSource", "parse_intruder"]

M = mavlink
ADSB_FLAGS = (
    M.ADSB_FLAGS_VALID_COORDS
    | M.ADSB_FLAGS_VALID_ALTITUDE
    | M.ADSB_FLAGS_VALID_HEADING
    | M.ADSB_FLAGS_VALID_VELOCITY
    | M.ADSB_FLAGS_VALID_CALLSIGN
    | M.ADSB_FLAGS_VERTICAL_VELOCITY_VALID
)
HEARTBEAT_INTERVAL = 1.0  # s, a foreign drone's


@dataclass
class Intruder:
    """One intruder: at ``start`` (NED m about the fleet origin) at sim time ``t0``, flying
    ``velocity`` (NED m/s); reported from ``appear`` to ``until`` (sim s)."""

    icao: int = 0xABCDEF
    start: tuple[float, float, float] = (0.0, 0.0, -5.0)
    velocity: tuple[float, float, float] = (0.0, 0.0, 0.0)
    t0: float = 0.0
    appear: float = 0.0
    until: float | None = None
    callsign: str = "INTRUDER"
    rate: float = 2.0  # Hz of reports (ADS-B receivers forward at 1-2 Hz)
    kind: str = "adsb"  # or "mavlink"
    sysid: int = 200  # kind "mavlink"
    emitter_type: int = M.ADSB_EMITTER_TYPE_LIGHT

    def __post_init__(self) -> None:
        if self.kind not in ("adsb", "mavlink"):
            raise ValueError(f"intruder kind must be adsb or mavlink, got {self.kind!r}")
        if not 0 <= self.icao <= 0xFFFFFF:
            raise ValueError(f"ICAO address is 24 bits, got {self.icao:#x}")
        if not 1 <= self.sysid <= 255:
            raise ValueError(f"system id must be 1..255, got {self.sysid}")
        if not (self.rate > 0 and math.isfinite(self.rate)):
            raise ValueError(f"report rate must be > 0 Hz, got {self.rate}")
        vals = (*self.start, *self.velocity, self.t0, self.appear)
        if len(self.start) != 3 or len(self.velocity) != 3 or not all(map(math.isfinite, vals)):
            raise ValueError("intruder start and velocity: three finite numbers each")

    def position(self, t: float) -> tuple[float, float, float]:
        """The true position at sim time ``t`` (fleet frame, NED m)."""
        dt = t - self.t0
        s, v = self.start, self.velocity
        return (s[0] + v[0] * dt, s[1] + v[1] * dt, s[2] + v[2] * dt)

    def active(self, t: float) -> bool:
        """Reported at sim time ``t``."""
        return t >= self.appear and (self.until is None or t <= self.until)


def parse_intruder(text: str) -> Intruder:
    """``ICAO:N,E,D:VN,VE,VD[:APPEAR]`` (hex ICAO, metres, m/s, sim s) -> an ADS-B intruder
    (at ``N,E,D`` at sim time APPEAR, reported from then)."""
    parts = text.split(":")
    if len(parts) not in (3, 4):
        raise ValueError(f"expected ICAO:N,E,D:VN,VE,VD[:APPEAR], got {text!r}")
    try:
        icao = int(parts[0], 16)
        start = tuple(float(x) for x in parts[1].split(","))
        vel = tuple(float(x) for x in parts[2].split(","))
        appear = float(parts[3]) if len(parts) == 4 else 0.0
    except ValueError as exc:
        raise ValueError(f"bad intruder {text!r}: {exc}") from None
    if len(start) != 3 or len(vel) != 3:
        raise ValueError(f"bad intruder {text!r}: three numbers for position and velocity")
    return Intruder(icao=icao, start=start, velocity=vel, t0=appear, appear=appear)  # type: ignore[arg-type]


@dataclass
class _Due:
    report: float
    heartbeat: float = -math.inf


@dataclass
class TrafficSource:
    """The intruders of a fleet and when each vehicle reports each next."""

    origin: tuple[float, float, float]
    intruders: list[Intruder] = field(default_factory=list)
    sent: int = 0
    _due: dict[tuple[int, int], _Due] = field(default_factory=dict)
    _encoders: dict[int, Any] = field(default_factory=dict)

    def add(self, intruder: Intruder) -> None:
        """One more intruder (also while the fleet runs)."""
        self.intruders.append(intruder)

    def step(self, sim: float, vehicles: Sequence[Any]) -> None:
        """Send what is due at sim time ``sim`` on each vehicle's link (``vehicles``: objects
        with ``index``, ``ap`` and ``link``)."""
        for k, it in enumerate(self.intruders):
            if not it.active(sim):
                continue
            for v in vehicles:
                due = self._due.get((k, v.index))
                if due is None:  # each receiver hears on its own phase
                    phase = (v.index * 0.6180339887) % 1.0 / it.rate
                    due = self._due[(k, v.index)] = _Due(sim + phase)
                if it.kind == "mavlink" and sim >= due.heartbeat:
                    due.heartbeat = sim + HEARTBEAT_INTERVAL
                    self._send_as(it, v, self._heartbeat())
                if sim < due.report:
                    continue
                due.report = max(due.report + 1.0 / it.rate, sim)
                if it.kind == "adsb":
                    v.link.send([self.adsb_vehicle(it, sim)])
                else:
                    self._send_as(it, v, self.global_position(it, sim, v.ap))
                self.sent += 1

    def _geodetic(self, it: Intruder, sim: float) -> tuple[float, float, float]:
        n, e, d = it.position(sim)
        return ned_to_geodetic(self.origin, n, e, d)

    def adsb_vehicle(self, it: Intruder, sim: float) -> Any:
        """The ADSB_VEHICLE a receiver forwards for ``it`` at sim time ``sim``."""
        lat, lon, alt = self._geodetic(it, sim)
        vn, ve, vd = it.velocity
        heading = int(round(math.degrees(math.atan2(ve, vn)) * 100.0)) % 36000
        return M.MAVLink_adsb_vehicle_message(
            it.icao,
            int(round(lat * 1e7)),
            int(round(lon * 1e7)),
            M.ADSB_ALTITUDE_TYPE_GEOMETRIC,
            int(round(alt * 1000.0)),
            heading,
            min(0xFFFF, int(round(math.hypot(vn, ve) * 100.0))),
            max(-32768, min(32767, int(round(-vd * 100.0)))),
            it.callsign.encode()[:9],
            it.emitter_type,
            0,
            ADSB_FLAGS,
            1200,
        )

    def global_position(self, it: Intruder, sim: float, ap: Any) -> Any:
        """A foreign drone's GLOBAL_POSITION_INT (its time stamp the reporting vehicle's)."""
        lat, lon, alt = self._geodetic(it, sim)
        vn, ve, vd = (max(-32768, min(32767, int(round(x * 100.0)))) for x in it.velocity)
        hdg = int(round(math.degrees(math.atan2(ve, vn)) * 100.0)) % 36000
        ms = int(ap.boot_seconds(sim) * 1000.0) & 0xFFFFFFFF
        return M.MAVLink_global_position_int_message(
            ms,
            int(round(lat * 1e7)),
            int(round(lon * 1e7)),
            int(round(alt * 1000.0)),
            int(round((alt - self.origin[2]) * 1000.0)),
            vn,
            ve,
            vd,
            hdg,
        )

    @staticmethod
    def _heartbeat() -> Any:
        return M.MAVLink_heartbeat_message(
            M.MAV_TYPE_QUADROTOR,
            M.MAV_AUTOPILOT_PX4,
            M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | M.MAV_MODE_FLAG_SAFETY_ARMED,
            0,
            M.MAV_STATE_ACTIVE,
            3,
        )

    def _send_as(self, it: Intruder, v: Any, msg: Any) -> None:
        """``msg`` from the foreign drone's own system id, on ``v``'s link (unsigned, no
        faults: another radio heard on the same channel)."""
        enc = self._encoders.get(it.sysid)
        if enc is None:
            enc = self._encoders[it.sysid] = M.MAVLink(None, srcSystem=it.sysid, srcComponent=1)
        data = msg.pack(enc)
        enc.seq = (enc.seq + 1) & 0xFF
        v.link._write(data)  # noqa: SLF001 - beside the vehicle's own encoder and faults
