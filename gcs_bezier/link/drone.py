"""DroneLink: one drone over one MAVLink connection, as the flight service uses it.

::

    async with DroneLink("udpin://0.0.0.0:14540") as link:
        await link.wait_ready(timeout=10)              # HEARTBEAT, position and origin
        print(link.state.position, link.state.origin, link.state.mode)
        for _ in range(20):                            # PX4 wants a stream before OFFBOARD
            link.send_setpoint_local_ned(link.boot_ms(), (0, 0, -2), (0, 0, 0), (0, 0, 0))
            await asyncio.sleep(0.05)                  # (keep streaming from a task)
        if not await link.set_mode("offboard"):        # confirmed from HEARTBEAT
            ...
        res = await link.arm()                         # ActionResult: ok, ack, detail
        r = await link.command_long(mavlink.MAV_CMD_DO_SET_HOME, 1)   # CommandResult

What it does by itself once open: a HEARTBEAT (MAV_TYPE_GCS) every second to the drone; on the
first HEARTBEAT of the drone (``auto_rates``), SET_MESSAGE_INTERVAL for every stream in
:data:`~gcs_bezier.link.telemetry.DEFAULT_RATES` (REQUEST_DATA_STREAM as fallback when an
ArduPilot refuses), and REQUEST_MESSAGE for GPS_GLOBAL_ORIGIN and HOME_POSITION.

An ACK is not proof: :meth:`DroneLink.arm`, :meth:`~DroneLink.disarm`,
:meth:`~DroneLink.set_mode`, :meth:`~DroneLink.land` and :meth:`~DroneLink.takeoff` return an
:class:`~gcs_bezier.link.commands.ActionResult` that is ``ok`` only once HEARTBEAT (or, for
takeoff, telemetry) shows the effect within ``confirm_timeout`` seconds.

Timeouts are wall-clock seconds of this process.  Nothing here knows about plans or missions.
"""

from __future__ import annotations

import asyncio
import math
import os
import struct
import time
from collections.abc import Callable, Mapping, Sequence
from typing import TYPE_CHECKING, Any, TypeAlias

from pymavlink.dialects.v20 import common as mavlink

from .commands import ActionResult, CommandResult, CommandSender, command_name
from .connection import MavConnection, Message
from .errors import LinkError, LinkTimeout
from .flavor import SAFETY_ARMED, Flavor, ModeSpec, mode_spec
from .peer import DuplicatePeer
from .telemetry import DATA_STREAMS, DEFAULT_RATES, REQUEST_ONCE, TelemetryState
from .url import LinkURL

if TYPE_CHECKING:
    import numpy as np

__all__ = [
    "DroneLink",
    "GROUND_COMPONENT_ID",
    "GROUND_SYSTEM_ID",
    "TYPE_MASK_PVA",
    "TYPE_MASK_PVA_YAW",
]

M = mavlink
#: this ground's MAVLink identity by default: not QGroundControl's own 255 / 190, so that a
#: station alongside (:mod:`.forward`) and its vehicles' answers to it are told apart
GROUND_SYSTEM_ID = 254
GROUND_COMPONENT_ID = M.MAV_COMP_ID_MISSIONPLANNER  # 190
#: position + velocity + acceleration, yaw and yaw rate ignored (1024 | 2048)
TYPE_MASK_PVA = M.POSITION_TARGET_TYPEMASK_YAW_IGNORE | M.POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE
#: position + velocity + acceleration + yaw, yaw rate ignored (2048)
TYPE_MASK_PVA_YAW = M.POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE
FORCE_MAGIC = 21196  # COMPONENT_ARM_DISARM param2: force (PX4 and ArduPilot)
ORIGIN_RETRY = 1.0  # s between REQUEST_MESSAGE for a missing origin in wait_ready
STATUSTEXT_WAIT = 0.2  # s to wait for the STATUSTEXT that explains a refused command

#: three numbers: a sequence or a numpy array (the flight streams arrays)
Vec3: TypeAlias = "Sequence[float] | np.ndarray"


_INT_PARAM_TYPES = {
    M.MAV_PARAM_TYPE_UINT8: "<B",
    M.MAV_PARAM_TYPE_INT8: "<b",
    M.MAV_PARAM_TYPE_UINT16: "<H",
    M.MAV_PARAM_TYPE_INT16: "<h",
    M.MAV_PARAM_TYPE_UINT32: "<I",
    M.MAV_PARAM_TYPE_INT32: "<i",
}


def decode_param_value(value: float, param_type: int, flavor: Flavor) -> float:
    """PARAM_VALUE's float field as the parameter's value. PX4 sends integer parameters bit for
    bit in it (MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE); ArduPilot casts them."""
    fmt = _INT_PARAM_TYPES.get(param_type)
    if fmt is None or flavor is not Flavor.PX4:
        return float(value)
    raw = struct.pack("<f", value)
    return float(struct.unpack(fmt, raw[: struct.calcsize(fmt)])[0])


def encode_param_value(value: float, param_type: int, flavor: Flavor) -> float:
    """The PARAM_SET float field for a value: integer types bit for bit on PX4 (inverse of
    :func:`decode_param_value`), the number itself otherwise."""
    fmt = _INT_PARAM_TYPES.get(param_type)
    if fmt is None or flavor is not Flavor.PX4:
        return float(value)
    raw = struct.pack(fmt, int(round(value))).ljust(4, b"\x00")
    return float(struct.unpack("<f", raw)[0])


def _same_param(got: float, want: float, param_type: int) -> bool:
    if param_type in _INT_PARAM_TYPES:
        return got == round(want)
    return abs(got - want) <= 1e-6 * max(1.0, abs(want))  # a float32 of the value


def _vec3(v: Vec3, name: str) -> tuple[float, float, float]:
    if len(v) != 3:
        raise ValueError(f"{name} must have 3 components, got {len(v)}")
    out = (float(v[0]), float(v[1]), float(v[2]))
    if not all(math.isfinite(x) for x in out):
        raise ValueError(f"{name} must be finite, got {out}")
    return out


#: s (vehicle time) to see a NAV_TAKEOFF take effect: ArduCopter reports the landed state
#: TAKEOFF 3.0-3.4 s after the ACK and leaves the ground 3.8 s after it (recorded)
TAKEOFF_CONFIRM = 8.0


class DroneLink:
    """One drone: connection, ground heartbeat, telemetry state, commands, setpoints.

    ``system_id``: the drone's MAVLink system id; None locks onto the first autopilot heard.
    ``ground_system_id`` / ``ground_component_id``: this station's identity (254 / 190
    MAV_COMP_ID_MISSIONPLANNER, :data:`GROUND_SYSTEM_ID`: QGroundControl is 255 / 190; 191
    MAV_COMP_ID_ONBOARD_COMPUTER on a companion).
    ``signing_key``: 32 bytes, 64 hex digits or a passphrase; outgoing frames are signed and
    unsigned incoming ones dropped unless ``allow_unsigned``; ``signing_link_id`` None picks one
    no other link of this process uses; the outgoing timestamp persists in
    ``signing_state_dir`` (None: the default, see :mod:`.signing`).
    ``clock_rate``: the vehicle's nominal seconds per local second (1, or a sped-up
    simulator's speed factor), where :class:`~.clock.BootClock` starts; it fits the rate the
    vehicle's clock really runs at (:attr:`vehicle_clock_rate`), which places
    ``state.position_measured``.
    """

    def __init__(
        self,
        url: str | LinkURL,
        *,
        system_id: int | None = None,
        ground_system_id: int = GROUND_SYSTEM_ID,
        ground_component_id: int = GROUND_COMPONENT_ID,
        signing_key: bytes | str | None = None,
        allow_unsigned: bool = False,
        signing_link_id: int | None = None,
        signing_state_dir: str | os.PathLike[str] | None = None,
        heartbeat_interval: float = 1.0,
        auto_rates: bool = True,
        rates: Mapping[int, float] | None = None,
        command_timeout: float = 0.5,
        command_retries: int = 3,
        confirm_timeout: float = 3.0,
        link_timeout: float = 3.0,
        clock_rate: float = 1.0,
    ) -> None:
        self.conn = MavConnection(
            url,
            system_id=ground_system_id,
            component_id=ground_component_id,
            peer_system=system_id,
            signing_key=signing_key,
            signing_link_id=signing_link_id,
            allow_unsigned=allow_unsigned,
            signing_state_dir=signing_state_dir,
            peer_timeout=link_timeout,
        )
        self.url = self.conn.url
        self.state = TelemetryState(clock_rate)
        self.commands = CommandSender(self.conn, timeout=command_timeout, retries=command_retries)
        self.heartbeat_interval = heartbeat_interval
        self.auto_rates = auto_rates
        self.rates_wanted: dict[int, float] = dict(DEFAULT_RATES if rates is None else rates)
        # a simulator slowed below real time (clock_rate < 1) confirms in its own seconds: its
        # 1 Hz HEARTBEAT comes every 1 / clock_rate wall seconds
        self.confirm_timeout = confirm_timeout * max(1.0, 1.0 / clock_rate)
        self.clock_rate = clock_rate
        self.link_timeout = link_timeout
        self.rate_results: dict[str, CommandResult] = {}
        self.used_data_streams = False
        self._t0 = time.monotonic()
        self._tasks: list[asyncio.Task[Any]] = []
        self._setup: asyncio.Task[Any] | None = None
        self._greeted = False
        self._heartbeat_msg = M.MAVLink_heartbeat_message(
            M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, M.MAV_STATE_ACTIVE, 3
        )
        self.conn.add_handler(self._on_message)

    # ------------------------------------------------------------------ lifecycle
    async def open(self) -> None:
        """Open the connection and start the ground heartbeat (LinkError on failure)."""
        await self.conn.open()
        loop = asyncio.get_running_loop()
        self._tasks.append(loop.create_task(self._heartbeat_loop(), name=f"{self.url} hb"))

    async def close(self) -> None:
        """Stop the tasks and close the connection.  Idempotent."""
        tasks = [t for t in (*self._tasks, self._setup) if t is not None]
        self._tasks.clear()
        self._setup = None
        for t in tasks:
            t.cancel()
        for t in tasks:
            try:
                await t
            except (asyncio.CancelledError, LinkError):
                pass
        await self.conn.close()

    async def __aenter__(self) -> DroneLink:
        try:
            await self.open()
        except BaseException:
            await self.close()
            raise
        return self

    async def __aexit__(self, *exc: object) -> None:
        await self.close()

    async def _heartbeat_loop(self) -> None:
        loop = asyncio.get_running_loop()
        hb = self._heartbeat_msg
        deadline = loop.time()
        while True:
            self.conn.send(hb)
            # a TIMESYNC request along with it: the reply places the vehicle's clock without
            # the network delay (clock.BootClock); ts1 is our monotonic time in ns
            self.conn.send(M.MAVLink_timesync_message(0, time.monotonic_ns()))
            deadline += self.heartbeat_interval
            now = loop.time()
            if deadline < now:
                deadline = now + self.heartbeat_interval  # no catch-up burst
            await asyncio.sleep(deadline - now)

    def _on_message(self, m: Message) -> None:
        self.state.update(m, time.monotonic())
        if not self._greeted:
            self._greeted = True
            self.conn.send(self._heartbeat_msg)  # UDP in: the first one could not go out
        if self.auto_rates and self._setup is None and m.get_msgId() == M.MAVLINK_MSG_ID_HEARTBEAT:
            self._setup = asyncio.get_running_loop().create_task(self._initial_requests())

    async def _initial_requests(self) -> None:
        await self.request_rates()
        for msg_id in REQUEST_ONCE:
            await self.request_message(msg_id)

    # ------------------------------------------------------------------ state
    @property
    def system_id(self) -> int | None:
        """The drone's system id (None until locked)."""
        return self.conn.peer_system

    @property
    def flavor(self) -> Flavor:
        """PX4, ARDUPILOT or GENERIC (before the first HEARTBEAT)."""
        return self.state.flavor

    @property
    def duplicate_peer(self) -> DuplicatePeer | None:
        """The vehicle's system id heard from a second address at once (UDP in), if it was."""
        return self.conn.duplicate_peer

    @property
    def alive(self) -> bool:
        """A HEARTBEAT arrived within ``link_timeout`` seconds."""
        return self.state.heartbeat_age() < self.link_timeout

    @property
    def stats(self) -> dict[str, int]:
        """Counters: link (rx/tx, dropped by reason), commands, received messages by type."""
        out = dict(self.conn.stats)
        out.update(self.commands.stats)
        out["heartbeats"] = self.state.heartbeats
        out["implausible"] = self.state.implausible
        for k, v in self.state.rates.counts.items():
            out[f"rx_{k}"] = v
        return out

    @property
    def rates(self) -> dict[str, float]:
        """Measured Hz of each message type received over the last 2 s."""
        return self.state.rates.rates()

    @property
    def vehicle_clock_rate(self) -> float:
        """The vehicle's boot-clock seconds per local second, as fitted (BootClock.rate)."""
        return self.state.boot_clock.rate

    def boot_ms(self) -> int:
        """Milliseconds since this link was created (for setpoint ``time_boot_ms``)."""
        return int((time.monotonic() - self._t0) * 1000) & 0xFFFFFFFF

    async def wait_until(
        self, predicate: Callable[[TelemetryState], Any], timeout: float, what: str = "condition"
    ) -> None:
        """Wait until ``predicate(state)`` is true (checked on each message); LinkTimeout."""
        if predicate(self.state):
            return
        await self.conn.wait_message(lambda m: bool(predicate(self.state)), timeout, what)

    async def wait_heartbeat(self, timeout: float = 5.0) -> None:
        """Wait for the drone's first HEARTBEAT."""
        await self.wait_until(lambda s: s.heartbeats > 0, timeout, "HEARTBEAT")

    def _silence_hint(self) -> str:
        """What to check when not one valid frame of the vehicle has arrived."""
        if self.state.heartbeats or self.conn.stats["rx_msgs"]:
            return ""
        url = self.url
        if url.scheme == "udpin":
            where = f"sending to UDP port {url.port} here"
        elif url.scheme == "serial":
            where = f"on {url.device} at {url.baud} baud"
        else:
            where = f"listening at {url.host}:{url.port}"
        heard = self.conn.stats["rx_bytes"]
        extra = f"; {heard} bytes came but no valid frame (wrong baud rate or signing key?)"
        return f" (is the autopilot running, and {where}?{extra if heard else ''})"

    def _missing(self, need_origin: bool) -> list[str]:
        s = self.state
        out = []
        if s.heartbeats == 0:
            out.append("no HEARTBEAT")
        if s.position is None:
            out.append("no LOCAL_POSITION_NED")
        if need_origin and s.origin is None:
            out.append("no origin (GPS_GLOBAL_ORIGIN / HOME_POSITION)")
        return out

    async def wait_ready(self, timeout: float = 10.0, need_origin: bool = True) -> None:
        """Wait for HEARTBEAT, local position and (``need_origin``) the LOCAL_NED origin,
        asking for a missing origin again every second; LinkTimeout says what is missing."""
        end = time.monotonic() + timeout
        next_request = 0.0
        while True:
            missing = self._missing(need_origin)
            if not missing:
                return
            now = time.monotonic()
            if now >= end:
                raise LinkTimeout(
                    f"{self.url}: not ready after {timeout:g} s: {', '.join(missing)}"
                    + self._silence_hint()
                )
            if need_origin and self.state.origin is None and self.state.heartbeats:
                if now >= next_request:
                    next_request = now + ORIGIN_RETRY
                    for msg_id in REQUEST_ONCE:
                        self.commands.send_once(M.MAV_CMD_REQUEST_MESSAGE, msg_id)
            try:
                await self.wait_until(
                    lambda s: not self._missing(need_origin),
                    min(end - now, ORIGIN_RETRY),
                    "readiness",
                )
            except LinkTimeout:
                pass

    # ------------------------------------------------------------------ commands
    async def command_long(
        self,
        command: int,
        *params: float,
        timeout: float | None = None,
        retries: int | None = None,
    ) -> CommandResult:
        """COMMAND_LONG to the autopilot; see :class:`~gcs_bezier.link.commands.CommandSender`."""
        return await self.commands.command_long(command, *params, timeout=timeout, retries=retries)

    async def command_int(
        self,
        command: int,
        frame: int,
        params: Sequence[float] = (),
        x: int = 0,
        y: int = 0,
        z: float = 0.0,
        *,
        timeout: float | None = None,
        retries: int | None = None,
    ) -> CommandResult:
        """COMMAND_INT to the autopilot."""
        return await self.commands.command_int(
            command, frame, params, x, y, z, timeout=timeout, retries=retries
        )

    async def read_param(self, name: str, timeout: float = 1.0, retries: int = 2) -> float:
        """PARAM_REQUEST_READ by name: the value of the PARAM_VALUE that answers (see
        :func:`decode_param_value`); LinkTimeout after ``retries`` more tries."""
        m = await self._param_exchange(name, self._param_read_request(name), timeout, retries)
        return decode_param_value(m.param_value, m.param_type, self.flavor)

    async def set_param(
        self,
        name: str,
        value: float,
        *,
        param_type: int | None = None,
        timeout: float = 1.0,
        retries: int = 2,
    ) -> float:
        """PARAM_SET and read-back: the value the vehicle's PARAM_VALUE echo reports.

        ``param_type`` (MAV_PARAM_TYPE): None asks the vehicle first (PARAM_REQUEST_READ), as
        PX4 wants integers bit for bit in the float field.  LinkError when the echoed value is
        not the one asked for (the vehicle clamped or refused it); LinkTimeout without echo.
        """
        if not math.isfinite(value):
            raise ValueError(f"parameter {name}: value must be finite, got {value}")
        if param_type is None:
            first = await self._param_exchange(
                name, self._param_read_request(name), timeout, retries
            )
            param_type = int(first.param_type)
        request = M.MAVLink_param_set_message(
            self.conn.peer_system or 0,
            1,
            name.encode()[:16],
            encode_param_value(value, param_type, self.flavor),
            param_type,
        )
        m = await self._param_exchange(name, request, timeout, retries)
        got = decode_param_value(m.param_value, m.param_type, self.flavor)
        if not _same_param(got, value, param_type):
            raise LinkError(f"{self.url}: PARAM_SET {name}={value:g}: the vehicle kept {got:g}")
        return got

    def _param_read_request(self, name: str) -> Message:
        return M.MAVLink_param_request_read_message(
            self.conn.peer_system or 0, 1, name.encode()[:16], -1
        )

    async def _param_exchange(
        self, name: str, request: Message, timeout: float, retries: int
    ) -> Message:
        """Send ``request`` until the PARAM_VALUE of ``name`` answers (``retries`` more)."""

        def answers(m: Any) -> bool:
            if m.get_type() != "PARAM_VALUE":
                return False
            pid = (
                m.param_id.decode(errors="replace") if isinstance(m.param_id, bytes) else m.param_id
            )
            return str(pid).rstrip("\x00") == name

        for attempt in range(retries + 1):
            self.conn.send(request)
            try:
                return await self.conn.wait_message(answers, timeout, f"PARAM_VALUE {name}")
            except LinkTimeout:
                if attempt == retries:
                    raise
        raise AssertionError("unreachable")

    async def request_message(self, msg_id: int) -> CommandResult:
        """MAV_CMD_REQUEST_MESSAGE: the autopilot sends that message once."""
        return await self.command_long(M.MAV_CMD_REQUEST_MESSAGE, msg_id)

    async def set_message_interval(self, msg_id: int, rate_hz: float) -> CommandResult:
        """MAV_CMD_SET_MESSAGE_INTERVAL (rate <= 0 stops the message)."""
        interval = 1e6 / rate_hz if rate_hz > 0 else -1
        return await self.command_long(M.MAV_CMD_SET_MESSAGE_INTERVAL, msg_id, interval)

    async def request_rates(
        self, rates: Mapping[int, float] | None = None, fallback: bool | None = None
    ) -> dict[str, CommandResult]:
        """Ask for each message id at its rate (Hz) with SET_MESSAGE_INTERVAL, one after the
        other (ACKs name only the command).  ``fallback``: also send REQUEST_DATA_STREAM —
        None: when the drone is not PX4 and some request was not accepted."""
        if rates is None:
            rates = self.rates_wanted
        results: dict[str, CommandResult] = {}
        for msg_id, hz in rates.items():
            name = M.mavlink_map[msg_id].msgname if msg_id in M.mavlink_map else str(msg_id)
            results[name] = await self.set_message_interval(msg_id, hz)
        self.rate_results.update(results)
        if fallback is None:
            fallback = self.flavor is not Flavor.PX4 and not all(
                r.accepted for r in results.values()
            )
        if fallback:
            self.request_data_streams(rates)
        return results

    def request_data_streams(self, rates: Mapping[int, float] | None = None) -> None:
        """Legacy REQUEST_DATA_STREAM (ArduPilot): each group that carries a wanted message at
        the highest wanted rate of its messages (whole Hz, at least 1).  No ACK exists."""
        if rates is None:
            rates = self.rates_wanted
        self.used_data_streams = True
        target = self.conn.peer_system or 0
        for stream_id, msg_ids in DATA_STREAMS.items():
            wanted = [rates[i] for i in msg_ids if i in rates and rates[i] > 0]
            if not wanted:
                continue
            hz = max(1, min(0xFFFF, math.ceil(max(wanted))))
            self.conn.send(M.MAVLink_request_data_stream_message(target, 1, stream_id, hz, 1))

    # ------------------------------------------------------------------ confirmed actions
    async def _confirmed(
        self,
        command: int,
        params: Sequence[float],
        check: Callable[[Message], bool],
        what: str,
        timeout: float | None,
    ) -> ActionResult:
        """Send a command and wait for a message (registered before sending) that shows its
        effect; ok with both an ACCEPTED ACK and the confirmation, or with the confirmation
        alone when no ACK came back to any retry (a lossy link: the vehicle's telemetry shows
        what it did, a refusal would have been ACKed)."""
        timeout = self.confirm_timeout if timeout is None else timeout
        since = time.monotonic()
        confirm = asyncio.ensure_future(self.conn.wait_message(check, timeout, what))
        try:
            ack = await self.command_long(command, *params)
            if ack.result is None:
                try:
                    await confirm
                    return ActionResult(True, ack, True, f"{what}: confirmed, no ACK came")
                except LinkTimeout:
                    pass  # reported as the timeout it is, below
            if not ack.accepted:
                text = self.state.last_statustext(since)
                if not text:  # the reason (STATUSTEXT) may follow the ACK by a moment
                    try:
                        await self.conn.wait_message(
                            lambda m: m.get_msgId() == M.MAVLINK_MSG_ID_STATUSTEXT,
                            STATUSTEXT_WAIT,
                        )
                        text = self.state.last_statustext(since)
                    except LinkTimeout:
                        pass
                extra = f" ({text})" if text else ""
                return ActionResult(
                    False, ack, False, f"{command_name(command)}: {ack.name}{extra}"
                )
            try:
                await confirm
            except LinkTimeout:
                return ActionResult(
                    False,
                    ack,
                    False,
                    f"{what} not confirmed within {timeout:g} s although ACCEPTED",
                )
            return ActionResult(True, ack, True, f"{what}: confirmed")
        finally:
            if not confirm.done():
                confirm.cancel()
                try:
                    await confirm
                except (asyncio.CancelledError, LinkError):
                    pass

    @staticmethod
    def _is_heartbeat(m: Message) -> bool:
        return m.get_msgId() == M.MAVLINK_MSG_ID_HEARTBEAT

    async def arm(self, force: bool = False, timeout: float | None = None) -> ActionResult:
        """Arm; ok once HEARTBEAT shows SAFETY_ARMED.  ``force`` skips the pre-arm checks."""
        return await self._confirmed(
            M.MAV_CMD_COMPONENT_ARM_DISARM,
            (1, FORCE_MAGIC if force else 0),
            lambda m: self._is_heartbeat(m) and bool(m.base_mode & SAFETY_ARMED),
            "armed",
            timeout,
        )

    async def disarm(self, force: bool = False, timeout: float | None = None) -> ActionResult:
        """Disarm; ok once HEARTBEAT shows the vehicle disarmed (``force``: even in the air)."""
        return await self._confirmed(
            M.MAV_CMD_COMPONENT_ARM_DISARM,
            (0, FORCE_MAGIC if force else 0),
            lambda m: self._is_heartbeat(m) and not m.base_mode & SAFETY_ARMED,
            "disarmed",
            timeout,
        )

    def mode_spec(self, name: str) -> ModeSpec:
        """Encoding of a mode name for this drone's flavor (ValueError if it has none)."""
        return mode_spec(self.flavor, name)

    async def set_mode(self, name: str, timeout: float | None = None) -> ActionResult:
        """DO_SET_MODE to a flavor-neutral or native mode name (see :mod:`.flavor`); ok once
        HEARTBEAT shows the mode.  PX4 v1.16 ACKs an OFFBOARD switch it does not make while
        flying without a setpoint stream: that is reported as not confirmed."""
        if self.state.heartbeats == 0:
            return ActionResult(False, None, False, f"mode {name}: no HEARTBEAT yet")
        spec = self.mode_spec(name)
        return await self._confirmed(
            M.MAV_CMD_DO_SET_MODE,
            spec.command_params(),
            lambda m: self._is_heartbeat(m) and spec.matches(m.base_mode, m.custom_mode),
            f"mode {spec.name}",
            timeout,
        )

    async def land(self, timeout: float | None = None) -> ActionResult:
        """MAV_CMD_NAV_LAND here; ok once HEARTBEAT shows the flavor's land mode."""
        nan = math.nan
        if self.flavor is Flavor.GENERIC:
            ack = await self.command_long(M.MAV_CMD_NAV_LAND, 0, 0, 0, nan, nan, nan, nan)
            return ActionResult(False, ack, False, f"land: {ack.name}, flavor unknown")
        spec = self.mode_spec("land")
        return await self._confirmed(
            M.MAV_CMD_NAV_LAND,
            (0, 0, 0, nan, nan, nan, nan),
            lambda m: self._is_heartbeat(m) and spec.matches(m.base_mode, m.custom_mode),
            f"mode {spec.name}",
            timeout,
        )

    async def takeoff(self, altitude: float, timeout: float | None = None) -> ActionResult:
        """MAV_CMD_NAV_TAKEOFF to ``altitude`` metres above home (armed first; ArduPilot also
        in GUIDED).  ok once telemetry shows the climb (landed state or 0.3 m up)."""
        if not (altitude > 0 and math.isfinite(altitude)):
            raise ValueError(f"takeoff altitude must be > 0 m, got {altitude}")
        nan = math.nan
        s = self.state
        if self.flavor is Flavor.PX4:
            # PX4 takes an AMSL altitude (NaN: its MIS_TAKEOFF_ALT)
            base = s.home[2] if s.home else (s.geodetic[2] if s.geodetic else None)
            alt = base + altitude if base is not None else nan
        else:
            alt = altitude  # ArduPilot: relative to home
        z0 = s.position[2] if s.position else None
        flying = (M.MAV_LANDED_STATE_TAKEOFF, M.MAV_LANDED_STATE_IN_AIR)

        def climbing(m: Message) -> bool:
            if m.get_msgId() == M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE:
                return m.landed_state in flying
            if m.get_msgId() == M.MAVLINK_MSG_ID_LOCAL_POSITION_NED and z0 is not None:
                return m.z < z0 - 0.3
            return False

        if timeout is None:  # vehicle seconds, as recorded, at the link's clock rate
            timeout = max(self.confirm_timeout, TAKEOFF_CONFIRM / self.clock_rate)
        return await self._confirmed(
            M.MAV_CMD_NAV_TAKEOFF, (0, 0, 0, nan, nan, nan, alt), climbing, "takeoff", timeout
        )

    # ------------------------------------------------------------------ setpoints
    def send_setpoint_local_ned(
        self,
        t_boot_ms: int,
        pos: Vec3,
        vel: Vec3,
        acc: Vec3,
        yaw: float | None = None,
    ) -> bool:
        """One SET_POSITION_TARGET_LOCAL_NED in MAV_FRAME_LOCAL_NED with position, velocity and
        acceleration (type_mask 3072: yaw and yaw rate ignored; 2048 with ``yaw`` in rad).
        Non-blocking; False when it could not be sent (no peer yet, link down)."""
        x, y, z = _vec3(pos, "position")
        vx, vy, vz = _vec3(vel, "velocity")
        ax, ay, az = _vec3(acc, "acceleration")
        if yaw is None:
            mask, yaw_v = TYPE_MASK_PVA, 0.0
        else:
            if not math.isfinite(yaw):
                raise ValueError(f"yaw must be finite, got {yaw}")
            mask, yaw_v = TYPE_MASK_PVA_YAW, float(yaw)
        msg = M.MAVLink_set_position_target_local_ned_message(
            int(t_boot_ms) & 0xFFFFFFFF, self.conn.peer_system or 0, 1, M.MAV_FRAME_LOCAL_NED,
            mask, x, y, z, vx, vy, vz, ax, ay, az, yaw_v, 0.0,
        )  # fmt: skip
        return self.conn.send(msg)
