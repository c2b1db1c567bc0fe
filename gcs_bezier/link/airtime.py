"""What a shared radio can carry: the bytes per second of a drone's traffic against the rate
of the link that carries it.

A drone streaming setpoints costs its setpoints and HEARTBEAT going out and its telemetry
(:data:`~.telemetry.DEFAULT_RATES`) and HEARTBEAT coming in. A MAVLink 2 frame is its payload
plus 12 bytes (10 of header, 2 of CRC), plus 13 with a signature; MAVLink 2 drops trailing
zero bytes of a payload, so these are upper bounds. A serial link carries ``baud / 10`` bytes
a second (8N1: ten bits a byte), and a half-duplex telemetry radio (SiK) shares that between
both directions; the network links have no such bound here.
"""

from __future__ import annotations

from collections.abc import Mapping

from pymavlink.dialects.v20 import common as mavlink

from .telemetry import DEFAULT_RATES
from .url import LinkURL

__all__ = ["drone_load", "frame_bytes", "link_capacity", "radio_warning"]

FRAME_OVERHEAD = 12  # MAVLink 2 header (10) and CRC (2)
SIGNATURE_BYTES = 13
WARN_SHARE = 0.8  # of a link's rate: beyond this, frames queue and drop


def frame_bytes(msg_id: int, signed: bool = False) -> int:
    """Bytes of one MAVLink 2 frame of ``msg_id`` at most (full payload)."""
    payload = mavlink.mavlink_map[msg_id].unpacker.size
    return payload + FRAME_OVERHEAD + (SIGNATURE_BYTES if signed else 0)


def drone_load(
    setpoint_rate_hz: float,
    telemetry_rates: Mapping[int, float] = DEFAULT_RATES,
    signed: bool = False,
) -> float:
    """Bytes per second one drone's traffic takes, both directions."""
    heartbeat = frame_bytes(mavlink.MAVLINK_MSG_ID_HEARTBEAT, signed)
    out = setpoint_rate_hz * frame_bytes(
        mavlink.MAVLINK_MSG_ID_SET_POSITION_TARGET_LOCAL_NED, signed
    )
    came = sum(rate * frame_bytes(mid, signed) for mid, rate in telemetry_rates.items())
    return out + came + 2 * heartbeat


def link_capacity(url: LinkURL) -> float | None:
    """Bytes per second the link carries (serial: ``baud / 10``); None: not bounded here."""
    return url.baud / 10.0 if url.scheme == "serial" and url.baud > 0 else None


def radio_warning(
    url: LinkURL, drones: int, setpoint_rate_hz: float, signed: bool = False
) -> str | None:
    """A warning when ``drones`` on ``url`` would take more than 80 % of its rate."""
    cap = link_capacity(url)
    if cap is None:
        return None
    load = drones * drone_load(setpoint_rate_hz, signed=signed)
    if load <= WARN_SHARE * cap:
        return None
    fits = max(0, int(WARN_SHARE * cap // drone_load(setpoint_rate_hz, signed=signed)))
    return (
        f"{url} carries {drones} drone(s): about {load:,.0f} B/s of its {cap:,.0f} B/s "
        f"({100 * load / cap:.0f} %); {fits} fit at {setpoint_rate_hz:g} Hz setpoints: fewer "
        "drones per radio, a lower stream_rate_hz, or a faster radio"
    )
