"""MAVLink frames the attack tests build by hand (not a test module): a heartbeat and a
position, packed as any system, signed or not."""

from __future__ import annotations

from typing import Any

from pymavlink.dialects.v20 import common as mavlink

M = mavlink


def frame(
    msg: Any, sysid: int, compid: int, key: bytes | None, ts: int = 0, link_id: int = 0
) -> bytes:
    """``msg`` packed as sent by (sysid, compid), signed with ``key`` at timestamp ``ts``."""
    enc = M.MAVLink(None, srcSystem=sysid, srcComponent=compid)
    if key is not None:
        s = enc.signing
        s.secret_key, s.link_id, s.timestamp, s.sign_outgoing = key, link_id, ts, True
    return bytes(msg.pack(enc))


def heartbeat() -> Any:
    return M.MAVLink_heartbeat_message(M.MAV_TYPE_QUADROTOR, M.MAV_AUTOPILOT_PX4, 29, 0, 3, 3)


def position(x: float) -> Any:
    return M.MAVLink_local_position_ned_message(0, x, 0.0, -1.0, 0, 0, 0)
