"""A ground station alongside: every vehicle's traffic relayed to it, its frames back.

:class:`GroundForward` opens one more link URL (``udpout://127.0.0.1:14550``: QGroundControl
listens there; ``udpin://0.0.0.0:14551``: a station that sends first; ``tcp://HOST:PORT``: one
that listens) and relays at the link layer, without looking at what the frames mean:

* vehicle -> station: every frame the vehicles' links parse (:attr:`~.hub.LinkHub.rx_taps`,
  every system heard on them, not only the mission's), raw, as received (signed or not);
* station -> vehicles: each frame to the vehicle it targets (``target_system``; 0 and
  messages without a target go to every vehicle, a target no link claims to every link),
  raw, on the vehicle's own link and locked address (what the ground itself sends on).

The ground's own identity must differ from the station's (254 / 190 by default against
QGroundControl's 255 / 190): a vehicle answers the station with ``target_system`` 255, which
the ground's connections then ignore as not for them, and the station sees those answers.

Operator takeover: a frame from the station that takes control of a vehicle (a mode change,
arming or disarming, land, return, takeoff, reposition, mission start, manual control or its
own setpoints: :data:`TAKEOVER_COMMANDS`, :data:`TAKEOVER_MESSAGES`) is reported to
:attr:`GroundForward.on_takeover` as ``(vehicle system id, what)`` *before* it is relayed; what
the service does about it is not this module's business (it stops commanding that vehicle).

Signing: with a ``signing_key`` the vehicles drop what is not signed with it. A station's
frame correctly signed with that key (the station has it) is relayed as it is; any other is
refused and counted (``refused_unsigned``, ``refused_bad_signature``), unless ``trust``: then
an unsigned frame is re-signed here, with the station's own source ids, a link id of its own
and a timestamp that never goes back (a badly signed one is always refused). Without a key
everything is relayed. Nothing is relayed to the station re-signed: it gets the vehicles'
frames as they are.
"""

from __future__ import annotations

import logging
import os
from collections.abc import Callable, Sequence
from typing import Any

from pymavlink.dialects.v20 import common as mavlink

from . import signing as sig
from .connection import MavConnection
from .errors import LinkError
from .hub import LinkHub, new_parser, reset_parser
from .transport import Transport, open_transport
from .url import LinkURL, parse_url

__all__ = [
    "GroundForward",
    "TAKEOVER_COMMANDS",
    "TAKEOVER_MESSAGES",
    "open_forwards",
    "takeover_of",
]

log = logging.getLogger(__name__)

M = mavlink
#: COMMAND_LONG / COMMAND_INT commands with which a station takes a vehicle
TAKEOVER_COMMANDS = frozenset({
    M.MAV_CMD_DO_SET_MODE,
    M.MAV_CMD_COMPONENT_ARM_DISARM,
    M.MAV_CMD_NAV_LAND,
    M.MAV_CMD_NAV_RETURN_TO_LAUNCH,
    M.MAV_CMD_NAV_TAKEOFF,
    M.MAV_CMD_NAV_LOITER_UNLIM,
    M.MAV_CMD_DO_REPOSITION,
    M.MAV_CMD_DO_PAUSE_CONTINUE,
    M.MAV_CMD_DO_FLIGHTTERMINATION,
    M.MAV_CMD_MISSION_START,
})  # fmt: skip
#: messages with which a station takes a vehicle
TAKEOVER_MESSAGES = frozenset({
    M.MAVLINK_MSG_ID_SET_MODE,
    M.MAVLINK_MSG_ID_MANUAL_CONTROL,
    M.MAVLINK_MSG_ID_RC_CHANNELS_OVERRIDE,
    M.MAVLINK_MSG_ID_SET_POSITION_TARGET_LOCAL_NED,
    M.MAVLINK_MSG_ID_SET_POSITION_TARGET_GLOBAL_INT,
    M.MAVLINK_MSG_ID_SET_ATTITUDE_TARGET,
})  # fmt: skip
_COMMANDS = (M.MAVLINK_MSG_ID_COMMAND_LONG, M.MAVLINK_MSG_ID_COMMAND_INT)

STAT_KEYS = (
    "to_station",
    "to_station_dropped",
    "from_station",
    "relayed",
    "resigned",
    "refused_unsigned",
    "refused_bad_signature",
    "takeovers",
    "bad_data",
)


def takeover_of(m: Any) -> str | None:
    """What a station's message takes over (a short name), or None when it does not."""
    mid = m.get_msgId()
    if mid in _COMMANDS and m.command in TAKEOVER_COMMANDS:
        name = M.enums["MAV_CMD"][m.command].name
        return name.removeprefix("MAV_CMD_")
    if mid in TAKEOVER_MESSAGES:
        return str(m.get_type())
    return None


class _Resigner:
    """Signs a station's unsigned frames with the fleet's key (``trust``), keeping its ids."""

    def __init__(self, key: bytes, state_dir: str | os.PathLike[str] | None) -> None:
        try:
            self.link_id = sig.allocate_link_id()
        except ValueError as exc:
            raise LinkError(str(exc)) from None
        self._store = sig.TimestampStore(key, state_dir)
        self._mav = M.MAVLink(None)
        s = self._mav.signing
        s.secret_key, s.link_id, s.sign_outgoing = key, self.link_id, True
        s.timestamp = self._store.start()

    def sign(self, m: Any) -> bytes:
        mav, s = self._mav, self._mav.signing
        s.timestamp = max(s.timestamp, sig.signing_timestamp())
        mav.srcSystem, mav.srcComponent = m.get_srcSystem(), m.get_srcComponent()
        mav.seq = m.get_seq()
        data = bytes(m.pack(mav))
        self._store.save(s.timestamp, force=False)
        return data

    def close(self) -> None:
        self._store.save(self._mav.signing.timestamp)
        sig.release_link_id(self.link_id)


class GroundForward:
    """One ground station's link and the relay to and from the vehicles (module docstring)."""

    def __init__(
        self,
        url: str | LinkURL,
        *,
        signing_key: bytes | None = None,
        trust: bool = False,
        signing_state_dir: str | os.PathLike[str] | None = None,
    ) -> None:
        self.url = url if isinstance(url, LinkURL) else parse_url(url)
        self.transport: Transport = open_transport(self.url)
        self.stats: dict[str, int] = dict.fromkeys(STAT_KEYS, 0)
        #: ``on_takeover(vehicle system id, what)`` before a takeover frame is relayed
        self.on_takeover: list[Callable[[int, str], None]] = []
        #: ``on_refused(why)`` for a frame refused (signing); the first of each kind only
        self.on_refused: list[Callable[[str], None]] = []
        self.trust = trust
        self._key = signing_key
        self._checker = (
            sig.SignatureChecker(signing_key, sig.signing_timestamp()) if signing_key else None
        )
        self._resigner = (
            _Resigner(signing_key, signing_state_dir) if signing_key and trust else None
        )
        self._parser = new_parser()
        self._vehicles: list[MavConnection] = []
        self._hubs: list[LinkHub] = []
        self._station: Any = None  # the station's address on a listening UDP port
        self._said: set[str] = set()

    # ------------------------------------------------------------------ lifecycle
    async def open(self) -> None:
        """Open the station's link (LinkError when it cannot be)."""
        await self.transport.open(self._on_data, lambda: reset_parser(self._parser))

    def add_vehicle(self, conn: MavConnection) -> None:
        """Relay ``conn``'s link (every frame parsed on it) and let the station reach its
        vehicle; ``conn`` must be open."""
        if conn not in self._vehicles:
            self._vehicles.append(conn)
        hub = conn.hub
        if hub is not None and hub not in self._hubs:
            self._hubs.append(hub)
            hub.rx_taps.append(self._from_vehicle)

    async def close(self) -> None:
        """Stop relaying and close the station's link.  Idempotent."""
        for hub in self._hubs:
            if self._from_vehicle in hub.rx_taps:
                hub.rx_taps.remove(self._from_vehicle)
        self._hubs.clear()
        self._vehicles.clear()
        if self._resigner is not None:
            self._resigner.close()
            self._resigner = None
        await self.transport.close()

    async def __aenter__(self) -> GroundForward:
        await self.open()
        return self

    async def __aexit__(self, *exc: object) -> None:
        await self.close()

    # ------------------------------------------------------------------ vehicle -> station
    def _from_vehicle(self, m: Any, now: float) -> None:
        t = self.transport
        if t.send(bytes(m.get_msgbuf()), self._station):
            self.stats["to_station"] += 1
        else:
            self.stats["to_station_dropped"] += 1  # no station heard yet (udpin), or down

    # ------------------------------------------------------------------ station -> vehicle
    def _on_data(self, data: bytes, addr: Any) -> None:
        if self.transport.needs_peer:
            self._station = addr  # answer the station that spoke last
        parser = self._parser
        try:
            msgs = parser.parse_buffer(data) or []
        except Exception:
            reset_parser(parser)
            msgs = []
        if self.transport.datagram and parser.buf_len() > 0:
            reset_parser(parser)
        for m in msgs:
            if m.get_msgId() == M.MAVLINK_MSG_ID_BAD_DATA:
                self.stats["bad_data"] += 1
                continue
            self.stats["from_station"] += 1
            self._to_vehicles(m)

    def _authorised(self, m: Any) -> bytes | None:
        """The bytes to relay (as received, or re-signed), None when refused (signing)."""
        raw = bytes(m.get_msgbuf())
        if self._checker is None:
            return raw
        if sig.is_signed_frame(raw):
            if self._checker.check(raw) == sig.OK:
                return raw
            self._refuse("refused_bad_signature", f"a badly signed {m.get_type()}")
            return None
        if self._resigner is not None and not isinstance(m, M.MAVLink_unknown):
            self.stats["resigned"] += 1
            return self._resigner.sign(m)
        self._refuse("refused_unsigned", f"an unsigned {m.get_type()}")
        return None

    def _refuse(self, key: str, what: str) -> None:
        self.stats[key] += 1
        if key in self._said:
            return
        self._said.add(key)
        why = f"{self.url}: refused {what} from the ground station (signing is on"
        why += ")" if key == "refused_bad_signature" else "; --forward-trust re-signs it)"
        log.warning("%s", why)
        for cb in self.on_refused:
            cb(why)

    def _targets(self, m: Any) -> list[MavConnection]:
        target = getattr(m, "target_system", 0)
        live = [c for c in self._vehicles if c.hub is not None]
        if target == 0:
            return live
        mine = [c for c in live if c.peer_system == target]
        return mine or live  # another system behind one of the links: every link

    def _tell_takeover(self, system: int, what: str) -> None:
        for cb in self.on_takeover:
            try:
                cb(system, what)
            except Exception:
                log.exception("%s: takeover handler failed", self.url)

    def _to_vehicles(self, m: Any) -> None:
        data = self._authorised(m)
        if data is None:
            return
        targets = self._targets(m)
        what = takeover_of(m)
        if what is not None:
            self.stats["takeovers"] += 1
            target = getattr(m, "target_system", 0)
            for c in targets:
                if c.peer_system is not None and target in (0, c.peer_system):
                    self._tell_takeover(c.peer_system, what)
        sent: set[tuple[int, Any]] = set()
        for c in targets:
            hub, addr = c.hub, c.peer_lock.address
            if hub is None or (id(hub), addr) in sent:
                continue
            sent.add((id(hub), addr))
            if hub.send(data, addr):
                self.stats["relayed"] += 1


async def open_forwards(
    urls: Sequence[str | LinkURL],
    *,
    signing_key: bytes | None = None,
    trust: bool = False,
    on_takeover: Callable[[int, str], None] | None = None,
    on_refused: Callable[[str], None] | None = None,
) -> list[GroundForward]:
    """One open :class:`GroundForward` per URL, each telling ``on_takeover`` and
    ``on_refused``; LinkError (the ones opened closed again) when one cannot be opened."""
    opened: list[GroundForward] = []
    try:
        for url in urls:
            fw = GroundForward(url, signing_key=signing_key, trust=trust)
            opened.append(fw)
            if on_takeover is not None:
                fw.on_takeover.append(on_takeover)
            if on_refused is not None:
                fw.on_refused.append(on_refused)
            await fw.open()
    except BaseException:
        for fw in opened:
            await fw.close()
        raise
    return opened
