"""The vehicle brain of the mock: the MAVLink protocol core of one vehicle.

Pure logic, no sockets and no asyncio: the fleet feeds parsed messages to :meth:`Autopilot.handle`,
advances time with :meth:`Autopilot.step` at a fixed step and sends what
:meth:`Autopilot.telemetry` returns.  ``now`` is sim seconds since the mock started.

What both autopilots do the same way lives here (message dispatch, parameters, message
intervals, PING / TIMESYNC, the flight programs).  What differs (mode rules, arming rules,
setpoint semantics, start-up, failsafes, timings) lives in one behaviour class per flavor,
:mod:`sitl_mock.behaviour.px4` and :mod:`sitl_mock.behaviour.ardupilot`; the vehicle's motion
comes from :mod:`sitl_mock.model` (the fitted model of the flavor by default).

State attributes for tests and faults (read them, do not assign them):

``armed`` (bool), ``mode`` (str: PX4 "AUTO.LOITER", "AUTO.TAKEOFF", "AUTO.LAND", "AUTO.RTL",
"AUTO.MISSION", "OFFBOARD", "POSCTL", "ALTCTL", ...; ArduPilot "STABILIZE", "GUIDED", "LOITER",
"RTL", "LAND", "BRAKE", "ALT_HOLD", "POSHOLD"), ``landed`` (bool, on the ground), ``position``
and ``velocity`` (local NED tuples about the vehicle's origin, as the vehicle estimates them),
``params`` (dict name -> value, ints for integer parameters), ``failsafe`` (bool),
``estimate_ready`` (bool), ``boot_time`` (sim s), ``home`` (lat, lon, alt AMSL),
``local_origin`` (lat, lon, alt of the spawn point), ``battery_remaining`` (percent),
``physics`` (the vehicle model), ``behaviour``, ``streams`` (the
:class:`~sitl_mock.telemetry.Streams`), ``fence`` (the :class:`~sitl_mock.fence.FenceServer`:
uploaded fence items, kept across reboots), ``stats`` (counters), ``config``.
"""

from __future__ import annotations

import math
import random
from dataclasses import dataclass, replace

from pymavlink.dialects.v20 import common as mavlink

from sitl_mock import telemetry
from sitl_mock.behaviour import make_behaviour
from sitl_mock.behaviour.base import as_int, finite, statustext
from sitl_mock.fence import FENCE, FenceServer
from sitl_mock.geo import MapProjection, projection
from sitl_mock.model import make_model
from sitl_mock.params import ParamTable
from sitl_mock.physics import NAN, Target
from sitl_mock.programs import Program, RtlPhase

M = mavlink

HOLD_STOPPED_SPEED = 0.1  # m/s: braking ends and the position is held below this speed
RTL_REACHED = 0.3  # m and m/s: an RTL phase ends this close to its target
MAX_SUBSTEP = 0.005  # s, physics sub-step when step() is called with a larger dt
FLAVORS = ("px4", "ardupilot")

STATS_KEYS = (
    "rx",
    "ignored_other_system",
    "ignored_other_component",
    "unknown_messages",
    "commands",
    "unsupported_commands",
    "setpoints",
    "setpoints_rejected",
    "setpoints_ignored",
    "param_sets",
    "param_unknown",
    "errors",
    "reboots",
)


@dataclass
class VehicleConfig:
    """Static configuration of one mock vehicle.

    The start-up times (ArduPilot) are sim seconds after boot; None takes the recorded
    ArduCopter 4.7 timeline (EKF origin 19.5 s, LOCAL_POSITION_NED 41 s, arming 42 s), scaled
    to ``estimate_delay`` when only that is given.
    """

    index: int  # vehicle i: MAVLink system id i + 1, component 1
    flavor: str = "px4"  # "px4" | "ardupilot"
    spawn_ned: tuple[float, float] = (0.0, 0.0)  # (north, east) of the spawn point, m
    origin: tuple[float, float, float] = (47.397742, 8.545594, 488.0)  # fleet origin
    model: str | None = None  # "ideal" | "px4" | "ardupilot"; None: the flavor's fitted model
    estimate_delay: float | None = None  # ArduPilot: position estimate (LOCAL_POSITION_NED)
    origin_delay: float | None = None  # ArduPilot: EKF origin set
    arm_delay: float | None = None  # ArduPilot: arming checks pass
    spool_up: float | None = None  # ArduPilot: NAV_TAKEOFF to the start of the climb, s
    clock_rate: float = 1.0  # vehicle boot-clock seconds per sim second
    #: m its origin altitude (a GPS altitude at boot) is off the true ground's: PX4 SITL
    #: showed -1.7 to +0.4 m per boot; the vehicle's AMSL figures carry it, the truth does not
    origin_alt_error: float = 0.0
    wind: object | None = None  # a sitl_mock.model wind spec (None: still air)
    noise: object | None = None  # a sitl_mock.model estimate-noise spec (None: exact estimate)
    seed: int = 0
    refuse_arm: bool = False  # fault: every arm request is DENIED with a STATUSTEXT
    boot_time: float = 0.0  # sim time of boot (time_boot_ms counts from it)


class Autopilot:
    """One mock PX4 or ArduPilot vehicle (see the module docstring for its state)."""

    def __init__(self, config: VehicleConfig) -> None:
        if config.flavor not in FLAVORS:
            raise ValueError(f"unknown flavor {config.flavor!r} (px4 | ardupilot)")
        if not (finite(config.clock_rate) and config.clock_rate > 0):
            raise ValueError(f"clock rate must be > 0, got {config.clock_rate!r}")
        self.config = config
        self.flavor = config.flavor
        self.system_id = config.index + 1
        self.component_id = 1
        self._params = ParamTable(self.flavor, self.system_id)
        self.params = self._params.values
        self.stats: dict[str, int] = dict.fromkeys(STATS_KEYS, 0)
        origin = config.origin
        self._fleet_proj = MapProjection(origin[0], origin[1])
        self.spawn = (float(config.spawn_ned[0]), float(config.spawn_ned[1]))
        lat, lon = self._fleet_proj.reproject(*self.spawn)
        self.local_origin = (lat, lon, float(origin[2]) + float(config.origin_alt_error))
        self.local_proj = projection(self.flavor, lat, lon)
        self.model_kind = config.model or self.flavor
        self.physics = make_model(
            self.model_kind, self.params, seed=config.seed, wind=config.wind, noise=config.noise
        )
        self.behaviour = make_behaviour(self)
        # where in each interval its messages fall (telemetry.Streams), from its seed
        self.phase = random.Random(f"stream phase {config.seed}").random()
        self.streams = telemetry.Streams(self.behaviour.default_rates, self.phase)
        # the fence items survive a reboot (stored like the parameters)
        self.fence = FenceServer(self.behaviour.fence_rules, self.behaviour.on_fence_loaded)
        self._boot(config.boot_time)

    # -- boot ------------------------------------------------------------------------------
    def _boot(self, now: float) -> None:
        self.boot_time = float(now)
        self._now = float(now)
        self.armed = False
        self.failsafe = False
        self.mode = self.behaviour.boot_mode
        self.physics.reset()
        self.streams.reset(now)
        self._next_heartbeat = float(now) + self.phase * telemetry.HEARTBEAT_INTERVAL
        self.home = self.local_origin
        self.home_local = (0.0, 0.0, 0.0)
        self.battery_remaining = 100.0
        self.setpoint: Target | None = None  # latest accepted setpoint (local frame)
        self.setpoint_time: float | None = None
        self.armed_time = 0.0
        self.has_flown = False
        self.program = Program.HOLD
        self.rtl_phase = RtlPhase.CLIMB
        self._hold: Target | None = None  # anchored hold target, None while braking
        self._brake = Target(velocity=(0.0, 0.0, 0.0))
        self.program_target: Target | None = None
        self.takeoff_down = 0.0
        self._rtl_down = 0.0
        self._last_target: Target | None = None
        self._att_cache: tuple[float, float, float, float, float, float] = (0.0,) * 6
        self._att_time = -math.inf
        self._att_prev: tuple[float, float, float, float] | None = None
        self.behaviour.boot(now)
        self.enter_program()

    def reboot(self, now: float) -> None:
        """Come back disarmed on the ground at the spawn point in the boot mode."""
        self.stats["reboots"] += 1
        self._boot(now)

    # -- public state ----------------------------------------------------------------------
    @property
    def now(self) -> float:
        """Sim time of the latest message or step."""
        return self._now

    @property
    def landed(self) -> bool:
        """True while the vehicle sits on the ground."""
        return self.physics.on_ground

    @property
    def position(self) -> tuple[float, float, float]:
        """Local NED position as the vehicle estimates it (about its origin)."""
        s = self.physics.estimate()
        return s[0], s[1], s[2]

    @property
    def velocity(self) -> tuple[float, float, float]:
        """Local NED velocity as the vehicle estimates it."""
        s = self.physics.estimate()
        return s[3], s[4], s[5]

    @property
    def estimate_ready(self) -> bool:
        """The position estimate exists (LOCAL_POSITION_NED and friends can be sent)."""
        return self.behaviour.estimate_ready(self._now)

    def boot_seconds(self, now: float) -> float:
        """Seconds on the vehicle's boot clock (``time_boot_ms`` / 1000) at sim time ``now``."""
        return max(0.0, now - self.boot_time) * self.config.clock_rate

    def geodetic(self) -> tuple[float, float, float]:
        """(lat, lon, alt AMSL) the vehicle reports: its estimated local position converted
        the flavor's way (its own projection about its origin)."""
        p = self.position
        lat, lon = self.local_proj.reproject(p[0], p[1])
        return lat, lon, self.local_origin[2] - p[2]

    def truth(self) -> tuple[float, float, float, float, float, float]:
        """True (north, east, down, vn, ve, vd) in the fleet frame (about the fleet origin)."""
        p = self.physics.pos
        v = self.physics.vel
        lat, lon = self.local_proj.reproject(p[0], p[1])
        n, e = self._fleet_proj.project(lat, lon)
        return n, e, p[2], v[0], v[1], v[2]

    def armable(self) -> bool:
        """Whether an arm request would pass the checks now (PREARM_CHECK health)."""
        return self.behaviour.armable(self._now)

    def landed_state(self) -> int:
        """MAV_LANDED_STATE for EXTENDED_SYS_STATE."""
        return self.behaviour.landed_state()

    def current_target(self) -> Target:
        """The setpoint the controller tracked in the last step."""
        return self._last_target if self._last_target is not None else Target()

    def attitude_and_rates(self, now: float) -> tuple[float, float, float, float, float, float]:
        """(roll, pitch, yaw, rollspeed, pitchspeed, yawspeed) from the thrust direction."""
        if now == self._att_time:
            return self._att_cache
        roll, pitch, yaw = self.physics.attitude()
        rr = pr = 0.0
        prev = self._att_prev
        if prev is not None and now > prev[3]:
            dt = now - prev[3]
            rr = (roll - prev[0]) / dt
            pr = (pitch - prev[1]) / dt
        self._att_prev = (roll, pitch, yaw, now)
        self._att_time = now
        self._att_cache = (roll, pitch, yaw, rr, pr, self.physics.yaw_rate)
        return self._att_cache

    def battery_voltage_mv(self) -> int:
        """Pack voltage of a 4S LiPo at the current charge, mV."""
        return int(4 * (3.5 + 0.7 * self.battery_remaining / 100.0) * 1000.0)

    def battery_current_ca(self) -> int:
        """Battery current, cA."""
        if not self.armed:
            return 30
        return 200 if self.physics.on_ground else 1500

    def battery_consumed_mah(self) -> float:
        """Charge drawn from a 5000 mAh pack, mAh."""
        return 5000.0 * (100.0 - self.battery_remaining) / 100.0

    # -- messages in -------------------------------------------------------------------------
    def handle(self, msg: mavlink.MAVLink_message, now: float) -> list[mavlink.MAVLink_message]:
        """Process one parsed message; returns the replies to send now."""
        self.stats["rx"] += 1
        self._now = max(self._now, float(now))
        try:
            return self._handle(msg, float(now))
        except Exception:  # never let one message take the vehicle down
            self.stats["errors"] += 1
            return []

    def _handle(self, msg: mavlink.MAVLink_message, now: float) -> list[mavlink.MAVLink_message]:
        mtype = msg.get_type()
        if mtype == "PING":
            return self._on_ping(msg)
        target = getattr(msg, "target_system", None)
        if target is not None and target not in (0, self.system_id):
            self.stats["ignored_other_system"] += 1
            return []
        comp = getattr(msg, "target_component", None)
        if (
            comp is not None
            and comp not in (0, self.component_id)
            and self.behaviour.checks_target_component
        ):
            self.stats["ignored_other_component"] += 1
            return []
        handler = self._HANDLERS.get(mtype)
        if handler is None:
            if mtype != "HEARTBEAT":
                self.stats["unknown_messages"] += 1
            return []
        return handler(self, msg, now)

    def _on_ping(self, msg: mavlink.MAVLink_message) -> list[mavlink.MAVLink_message]:
        if msg.target_system != 0:  # a reply to someone's ping, or addressed elsewhere
            if msg.target_system != self.system_id:
                self.stats["ignored_other_system"] += 1
            return []
        return [
            mavlink.MAVLink_ping_message(
                msg.time_usec, msg.seq, msg.get_srcSystem(), msg.get_srcComponent()
            )
        ]

    def _on_timesync(self, msg: mavlink.MAVLink_message, now: float) -> list:
        if msg.tc1 != 0:
            return []  # a reply to a request of ours
        tc1 = int(self.boot_seconds(now) * 1e9)
        return [mavlink.MAVLink_timesync_message(tc1, msg.ts1)]

    def ack(self, msg: mavlink.MAVLink_message, command: int, result: int) -> M.MAVLink_message:
        """COMMAND_ACK of ``command`` to the sender of ``msg``."""
        return mavlink.MAVLink_command_ack_message(
            command, result, 0, 0, msg.get_srcSystem(), msg.get_srcComponent()
        )

    def _on_command_long(self, msg: mavlink.MAVLink_message, now: float) -> list:
        params = (
            msg.param1,
            msg.param2,
            msg.param3,
            msg.param4,
            msg.param5,
            msg.param6,
            msg.param7,
        )
        return self._command(msg, msg.command, params, None, now)

    def _on_command_int(self, msg: mavlink.MAVLink_message, now: float) -> list:
        params = (msg.param1, msg.param2, msg.param3, msg.param4, msg.x, msg.y, msg.z)
        return self._command(msg, msg.command, params, msg.frame, now)

    def _command(
        self,
        msg: mavlink.MAVLink_message,
        command: int,
        p: tuple[float, ...],
        frame: int | None,
        now: float,
    ) -> list[mavlink.MAVLink_message]:
        self.stats["commands"] += 1
        out: list[mavlink.MAVLink_message] = []
        extra: list[mavlink.MAVLink_message] = []
        b = self.behaviour
        if command == M.MAV_CMD_COMPONENT_ARM_DISARM:
            result = self._cmd_arm(p, now, out)
        elif command == M.MAV_CMD_DO_SET_MODE:
            result = self._cmd_set_mode(p[0], p[1], p[2], now, out)
        elif command == M.MAV_CMD_NAV_TAKEOFF:
            result = b.takeoff(p[6], frame, now, out)
        elif command == M.MAV_CMD_NAV_LAND:
            result = b.switch(b.land_mode, now, out)
        elif command == M.MAV_CMD_NAV_RETURN_TO_LAUNCH:
            result = b.switch(b.rtl_mode, now, out)
        elif command == M.MAV_CMD_SET_MESSAGE_INTERVAL:
            result = self._cmd_set_interval(p[0], p[1], now)
        elif command == M.MAV_CMD_GET_MESSAGE_INTERVAL:
            msg_id = as_int(p[0])
            if msg_id is None:
                result = M.MAV_RESULT_DENIED
            else:
                result = M.MAV_RESULT_ACCEPTED
                extra.append(self._message_interval(msg_id))
        elif command == M.MAV_CMD_REQUEST_MESSAGE:
            result = self._cmd_request_message(p, now, extra)
        elif command == M.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES:
            result = M.MAV_RESULT_ACCEPTED
            if finite(p[0]) and p[0] >= 0.5:
                extra.append(self.autopilot_version())
        elif command == M.MAV_CMD_DO_REPOSITION:
            result = b.reposition(p, frame, now, out)
        else:
            other = b.other_command(command, p, now)
            if other is None:
                self.stats["unsupported_commands"] += 1
                other = M.MAV_RESULT_UNSUPPORTED
            result = other
        acks = [self.ack(msg, command, result)]
        if command == M.MAV_CMD_DO_SET_MODE:
            acks *= b.mode_ack_count
        return [*acks, *extra, *out]

    def _on_set_mode(self, msg: mavlink.MAVLink_message, now: float) -> list:
        out: list[mavlink.MAVLink_message] = []
        if not msg.base_mode & mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
            result = M.MAV_RESULT_DENIED
        else:
            result = self.behaviour.set_mode_word(msg.custom_mode, now, out)
        return [self.ack(msg, self.behaviour.set_mode_ack_id, result), *out]

    # -- commands ---------------------------------------------------------------------------
    def _cmd_arm(self, p: tuple[float, ...], now: float, out: list) -> int:
        arm = finite(p[0]) and p[0] >= 0.5
        force = finite(p[1]) and self.behaviour.is_force(int(p[1]), arm)
        if arm:
            if self.config.refuse_arm:
                text = "Arming denied: vehicle refuses to arm"
                out.append(statustext(M.MAV_SEVERITY_CRITICAL, text))
                return M.MAV_RESULT_DENIED
            if self.armed:
                return M.MAV_RESULT_ACCEPTED
            return self.behaviour.arm(force, now, out)
        if not self.armed:
            return M.MAV_RESULT_ACCEPTED
        return self.behaviour.disarm(force, now, out)

    def do_arm(self, now: float, text: str, out: list) -> None:
        """Arm now: home is set here and the mode's program starts from the armed state."""
        self.armed = True
        self.armed_time = now
        self.has_flown = not self.physics.on_ground
        self.home = self.geodetic()
        self.home_local = self.position
        self.enter_program()
        out.append(statustext(M.MAV_SEVERITY_INFO, text))

    def do_disarm(self, text: str, out: list) -> None:
        """Disarm now (motors stop; a vehicle in the air falls)."""
        self.armed = False
        self.failsafe = False
        self.behaviour.on_disarm()
        if self.program is Program.GUIDED_TAKEOFF:
            self.program = Program.SETPOINT
        out.append(statustext(M.MAV_SEVERITY_INFO, text))

    def _cmd_set_mode(self, base: float, custom: float, sub: float, now: float, out: list) -> int:
        base_i = as_int(base)
        if base_i is None or not base_i & mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
            return M.MAV_RESULT_DENIED
        main = as_int(custom)
        if main is None:
            return M.MAV_RESULT_DENIED
        return self.behaviour.set_mode_numbers(main, as_int(sub) or 0, now, out)

    def set_mode(self, name: str, failsafe: bool = False) -> None:
        """Enter a mode now and start its program."""
        self.mode = name
        self.failsafe = failsafe
        self.behaviour.on_mode(name)
        self.enter_program()

    def _cmd_set_interval(self, msg_id_f: float, interval_f: float, now: float) -> int:
        msg_id = as_int(msg_id_f)
        interval = as_int(interval_f)
        if msg_id is None or interval is None:
            return M.MAV_RESULT_DENIED
        if msg_id == M.MAVLINK_MSG_ID_HEARTBEAT:
            return M.MAV_RESULT_ACCEPTED  # heartbeat stays at 1 Hz
        if msg_id not in telemetry.BUILDERS:
            return M.MAV_RESULT_FAILED
        if interval == 0:
            self.streams.set_interval(msg_id, None, now)
        elif interval < 0:
            self.streams.set_interval(msg_id, 0.0, now)
        else:
            self.streams.set_interval(msg_id, interval / 1e6, now)
        return M.MAV_RESULT_ACCEPTED

    def _message_interval(self, msg_id: int) -> mavlink.MAVLink_message_interval_message:
        if msg_id == M.MAVLINK_MSG_ID_HEARTBEAT:
            us = int(telemetry.HEARTBEAT_INTERVAL * 1e6)
        elif msg_id in telemetry.BUILDERS:
            us = self.streams.interval_us(msg_id)
        else:
            us = 0  # not available
        return mavlink.MAVLink_message_interval_message(msg_id & 0xFFFF, us)

    def _cmd_request_message(self, p: tuple[float, ...], now: float, extra: list) -> int:
        msg_id = as_int(p[0])
        if msg_id is None:
            return M.MAV_RESULT_DENIED
        if msg_id == M.MAVLINK_MSG_ID_AUTOPILOT_VERSION:
            extra.append(self.autopilot_version())
            return M.MAV_RESULT_ACCEPTED
        if msg_id == M.MAVLINK_MSG_ID_HEARTBEAT:
            extra.append(self.heartbeat())
            return M.MAV_RESULT_ACCEPTED
        if msg_id == M.MAVLINK_MSG_ID_MESSAGE_INTERVAL:
            req = as_int(p[1])
            if req is None:
                return M.MAV_RESULT_DENIED
            extra.append(self._message_interval(req))
            return M.MAV_RESULT_ACCEPTED
        if msg_id in telemetry.BUILDERS:
            message = self.telemetry_message(msg_id, now)
            if message is not None:  # else accepted, sent once it exists (ArduPilot)
                extra.append(message)
            return M.MAV_RESULT_ACCEPTED
        return self.behaviour.request_unknown_result

    def _on_request_data_stream(self, msg: mavlink.MAVLink_message, now: float) -> list:
        return self.behaviour.request_data_stream(msg, now)

    # -- mission protocol: the geofence only (sitl_mock.fence); other types are empty --------
    @staticmethod
    def _src(msg: mavlink.MAVLink_message) -> tuple[int, int]:
        return msg.get_srcSystem(), msg.get_srcComponent()

    def _on_mission_request_list(self, msg: mavlink.MAVLink_message, now: float) -> list:
        if msg.mission_type == FENCE:
            return self.fence.request_list(self._src(msg))
        return [
            mavlink.MAVLink_mission_count_message(
                msg.get_srcSystem(), msg.get_srcComponent(), 0, msg.mission_type
            )
        ]

    def _on_mission_count(self, msg: mavlink.MAVLink_message, now: float) -> list:
        if msg.mission_type == FENCE:
            return self.fence.count(self._src(msg), msg.count, now)
        src = self._src(msg)
        return [
            mavlink.MAVLink_mission_ack_message(
                src[0], src[1], M.MAV_MISSION_UNSUPPORTED, msg.mission_type
            )
        ]

    def _on_mission_item_int(self, msg: mavlink.MAVLink_message, now: float) -> list:
        if msg.mission_type != FENCE:
            return []
        return self.fence.item(self._src(msg), msg, now)

    def _on_mission_request_int(self, msg: mavlink.MAVLink_message, now: float) -> list:
        if msg.mission_type != FENCE:
            return []
        return self.fence.send_item(self._src(msg), msg.seq)

    def _on_mission_clear_all(self, msg: mavlink.MAVLink_message, now: float) -> list:
        if msg.mission_type not in (FENCE, M.MAV_MISSION_TYPE_ALL):
            return []
        return self.fence.clear(self._src(msg))

    def _on_mission_ack(self, msg: mavlink.MAVLink_message, now: float) -> list:
        return []  # the end of a download: nothing to do

    # -- parameters --------------------------------------------------------------------------
    def _on_param_request_list(self, msg: mavlink.MAVLink_message, now: float) -> list:
        return [self._params.message(name) for name in self._params.names]

    @staticmethod
    def _param_name(raw: str | bytes) -> str:
        if isinstance(raw, bytes):
            raw = raw.decode("ascii", "replace")
        return raw.split("\x00", 1)[0]

    def _on_param_request_read(self, msg: mavlink.MAVLink_message, now: float) -> list:
        if msg.param_index >= 0:
            if msg.param_index >= len(self._params):
                self.stats["param_unknown"] += 1
                return []
            name = self._params.names[msg.param_index]
        else:
            name = self._param_name(msg.param_id)
            if name not in self._params.defs:
                self.stats["param_unknown"] += 1
                return []
        return [self._params.message(name)]

    def _on_param_set(self, msg: mavlink.MAVLink_message, now: float) -> list:
        name = self._param_name(msg.param_id)
        if name not in self._params.defs:
            self.stats["param_unknown"] += 1
            return []
        try:
            self._params.set_wire(name, msg.param_value)
        except (ValueError, OverflowError):
            return [self._params.message(name)]
        self.stats["param_sets"] += 1
        self.physics.apply_params(self.params)  # gains and limits are read live
        return [self._params.message(name)]

    # -- setpoints ---------------------------------------------------------------------------
    def _on_set_position_target_local_ned(self, msg: mavlink.MAVLink_message, now: float) -> list:
        return self.behaviour.setpoint_local_ned(msg, now)

    def _on_set_position_target_global_int(self, msg: mavlink.MAVLink_message, now: float) -> list:
        frame = msg.coordinate_frame
        if frame in (M.MAV_FRAME_GLOBAL_INT, M.MAV_FRAME_GLOBAL):
            down = self.local_origin[2] - msg.alt
        elif frame in (M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, M.MAV_FRAME_GLOBAL_RELATIVE_ALT):
            down = self.local_origin[2] - (self.home[2] + msg.alt)
        else:
            return self.reject_setpoint(
                f"SET_POSITION_TARGET_GLOBAL_INT invalid coordinate frame {frame}"
            )
        n, e = self.local_proj.project(msg.lat_int / 1e7, msg.lon_int / 1e7)
        return self.behaviour.setpoint_global(msg, (n, e, down), now)

    def reject_setpoint(self, text: str) -> list:
        """Count a refused setpoint and say why."""
        self.stats["setpoints_rejected"] += 1
        return [statustext(M.MAV_SEVERITY_CRITICAL, text)]

    def accept_setpoint(self, target: Target, now: float) -> None:
        """The new setpoint target (NaN = not set)."""
        self.stats["setpoints"] += 1
        self.setpoint = target
        self.setpoint_time = now

    def rotate(self, v: tuple[float, float, float]) -> tuple[float, float, float]:
        """A body-frame (forward, right, down) vector in local NED, by the current yaw."""
        c = math.cos(self.physics.yaw)
        s = math.sin(self.physics.yaw)
        return c * v[0] - s * v[1], s * v[0] + c * v[1], v[2]

    # -- flight programs ---------------------------------------------------------------------
    def enter_program(self) -> None:
        """Start the flight program of the current mode from the current state."""
        prog = self.behaviour.program_of(self.mode)
        self.program = prog
        self._hold = None
        self.program_target = None
        p = self.position
        if prog is Program.HOLD and self.physics.on_ground:
            self._hold = Target(position=(p[0], p[1], p[2]))
        elif prog is Program.TAKEOFF:
            self.program_target = Target(
                position=(p[0], p[1], self.takeoff_down), speed_up=self.behaviour.takeoff_speed()
            )
        elif prog in (Program.LAND, Program.DESCEND):
            self.program_target = self._descent_target(p)
        elif prog is Program.RTL:
            self._start_rtl()
        self.behaviour.on_program(prog)

    @staticmethod
    def _descent_target(p: tuple[float, float, float]) -> Target:
        return Target(position=(p[0], p[1], NAN), velocity=(NAN, NAN, 0.5))

    def _start_rtl(self) -> None:
        p = self.position
        if self.physics.on_ground and not self.armed:
            self.rtl_phase = RtlPhase.LAND
            self.program_target = self._descent_target(p)
            return
        self._rtl_down = min(p[2], self.home_local[2] - self.behaviour.rtl_altitude())
        xy, up, down = self.behaviour.rtl_speeds()
        self.rtl_phase = RtlPhase.CLIMB
        self.program_target = Target(
            position=(p[0], p[1], self._rtl_down), speed_xy=xy, speed_up=up, speed_down=down
        )

    def descending(self) -> bool:
        """True while a program is bringing the vehicle down to land."""
        return self.program in (Program.LAND, Program.DESCEND) or (
            self.program is Program.RTL and self.rtl_phase is RtlPhase.LAND
        )

    def _target(self, now: float) -> Target | None:
        """The target the controller tracks this step (None: no setpoint to track)."""
        prog = self.program
        if prog is Program.HOLD:
            return self.hold_target()
        if prog is Program.SETPOINT:
            return self.behaviour.setpoint_target(now)
        if self.descending():
            t = self.program_target
            speed = self.behaviour.descent_speed()
            if t.velocity[2] != speed:  # a new target object: models notice a new setpoint
                accel = self.behaviour.descent_accel()
                t = self.program_target = replace(t, velocity=(NAN, NAN, speed), accel_z=accel)
            return t
        if prog is Program.GUIDED_TAKEOFF:
            return self.behaviour.takeoff_target(now)
        return self.program_target

    def set_hold(self, target: Target | None) -> None:
        """Hold at ``target`` (None: brake, then hold where the vehicle stops)."""
        self._hold = target

    def hold_target(self) -> Target:
        """Brake, then hold the position where the vehicle stopped."""
        if self._hold is not None:
            return self._hold
        p = self.position
        v = self.velocity
        if self.physics.on_ground or v[0] * v[0] + v[1] * v[1] + v[2] * v[2] < (
            HOLD_STOPPED_SPEED * HOLD_STOPPED_SPEED
        ):
            self._hold = Target(position=(p[0], p[1], p[2]))
            return self._hold
        return self._brake

    def _rtl_step(self) -> None:
        """RTL phase transitions: climb, return over home, land."""
        p = self.position
        if self.rtl_phase is RtlPhase.CLIMB and abs(p[2] - self._rtl_down) < RTL_REACHED:
            xy, up, down = self.behaviour.rtl_speeds()
            h = self.home_local
            self.rtl_phase = RtlPhase.RETURN
            self.program_target = Target(
                position=(h[0], h[1], self._rtl_down), speed_xy=xy, speed_up=up, speed_down=down
            )
        elif self.rtl_phase is RtlPhase.RETURN:
            tp = self.program_target.position
            v = self.velocity
            if (
                math.hypot(p[0] - tp[0], p[1] - tp[1]) < RTL_REACHED
                and math.hypot(v[0], v[1]) < RTL_REACHED
            ):
                self.rtl_phase = RtlPhase.LAND
                self.program_target = self._descent_target(tp)

    # -- time --------------------------------------------------------------------------------
    def step(self, dt: float, now: float) -> list[mavlink.MAVLink_message]:
        """Advance physics and the state machine by ``dt`` sim seconds ending at ``now``."""
        out: list[mavlink.MAVLink_message] = []
        now = float(now)
        if now > self._now:
            self._now = now
        if dt > MAX_SUBSTEP:
            n = max(1, int(math.ceil(dt / MAX_SUBSTEP - 1e-9)))
            h = dt / n
            for k in range(n):
                self._substep(now - (n - 1 - k) * h, h, out)
        else:
            self._substep(now, dt, out)
        self._drain(dt)
        return out

    def _substep(self, t: float, h: float, out: list[mavlink.MAVLink_message]) -> None:
        """One physics step of ``h`` ending at ``t``, with the flavor's checks around it."""
        b = self.behaviour
        b.before_step(t, h, out)
        target = self._target(t)
        self._last_target = target
        self.physics.step(h, target, self.armed)
        if self.program is Program.RTL and self.armed:
            self._rtl_step()
        b.after_step(t, out)
        b.fence_step(t, out)

    def _drain(self, dt: float) -> None:
        if self.armed:
            per_min = 0.4 if self.physics.on_ground else 2.0
        else:
            per_min = 0.01
        self.battery_remaining = max(0.0, self.battery_remaining - per_min * dt / 60.0)

    # -- messages out ------------------------------------------------------------------------
    def heartbeat(self) -> mavlink.MAVLink_heartbeat_message:
        """HEARTBEAT with this flavor's mode encoding."""
        b = self.behaviour
        base, custom = b.mode_words()
        return mavlink.MAVLink_heartbeat_message(
            M.MAV_TYPE_QUADROTOR, b.autopilot_type, base, custom, b.system_status(), 3
        )

    def autopilot_version(self) -> mavlink.MAVLink_autopilot_version_message:
        """AUTOPILOT_VERSION with the capabilities MAVSDK looks for."""
        b = self.behaviour
        uid = (0x4D4F434B << 16) | self.system_id  # "MOCK" + system id
        return mavlink.MAVLink_autopilot_version_message(
            b.capabilities,
            b.sw_version,
            b.sw_version,
            0,
            0,
            [0] * 8,
            [0] * 8,
            [0] * 8,
            0,
            0,
            uid,
            [0] * 18,
        )

    def telemetry_message(self, msg_id: int, now: float) -> mavlink.MAVLink_message | None:
        """Build one streamable message now (None if it cannot be produced yet)."""
        builder = telemetry.BUILDERS.get(msg_id)
        if builder is None or not self.behaviour.can_send(msg_id, float(now)):
            return None
        return builder(self, float(now))

    def telemetry(self, now: float) -> list[mavlink.MAVLink_message]:
        """Messages due at sim time ``now`` (HEARTBEAT at 1 Hz plus the active streams)."""
        now = float(now)
        self._now = max(self._now, now)
        out: list[mavlink.MAVLink_message] = []
        if now + 1e-9 >= self._next_heartbeat:
            out.append(self.heartbeat())
            self._next_heartbeat += telemetry.HEARTBEAT_INTERVAL
            if self._next_heartbeat < now:
                self._next_heartbeat = now + telemetry.HEARTBEAT_INTERVAL
        due = self.streams.due(now)
        if due:
            can_send = self.behaviour.can_send
            builders = telemetry.BUILDERS
            for msg_id in due:
                if can_send(msg_id, now):
                    out.append(builders[msg_id](self, now))
        self.behaviour.unrequested(now, out)
        out += self.fence.tick(now)
        return out

    _HANDLERS = {
        "COMMAND_LONG": _on_command_long,
        "COMMAND_INT": _on_command_int,
        "SET_MODE": _on_set_mode,
        "TIMESYNC": _on_timesync,
        "PARAM_REQUEST_LIST": _on_param_request_list,
        "PARAM_REQUEST_READ": _on_param_request_read,
        "PARAM_SET": _on_param_set,
        "SET_POSITION_TARGET_LOCAL_NED": _on_set_position_target_local_ned,
        "SET_POSITION_TARGET_GLOBAL_INT": _on_set_position_target_global_int,
        "REQUEST_DATA_STREAM": _on_request_data_stream,
        "MISSION_REQUEST_LIST": _on_mission_request_list,
        "MISSION_COUNT": _on_mission_count,
        "MISSION_ITEM_INT": _on_mission_item_int,
        "MISSION_REQUEST_INT": _on_mission_request_int,
        "MISSION_CLEAR_ALL": _on_mission_clear_all,
        "MISSION_ACK": _on_mission_ack,
    }
