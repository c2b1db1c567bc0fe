"""What every flavor's behaviour provides to the protocol core, and the parts they share."""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

from pymavlink.dialects.v20 import common as mavlink

from sitl_mock.fence import FenceRules
from sitl_mock.physics import NAN, Target
from sitl_mock.programs import Program

if TYPE_CHECKING:  # pragma: no cover
    from sitl_mock.autopilot import Autopilot

M = mavlink
NAN3 = (NAN, NAN, NAN)

TM_POS = (
    M.POSITION_TARGET_TYPEMASK_X_IGNORE,
    M.POSITION_TARGET_TYPEMASK_Y_IGNORE,
    M.POSITION_TARGET_TYPEMASK_Z_IGNORE,
)
TM_VEL = (
    M.POSITION_TARGET_TYPEMASK_VX_IGNORE,
    M.POSITION_TARGET_TYPEMASK_VY_IGNORE,
    M.POSITION_TARGET_TYPEMASK_VZ_IGNORE,
)
TM_ACC = (
    M.POSITION_TARGET_TYPEMASK_AX_IGNORE,
    M.POSITION_TARGET_TYPEMASK_AY_IGNORE,
    M.POSITION_TARGET_TYPEMASK_AZ_IGNORE,
)
TM_FORCE = M.POSITION_TARGET_TYPEMASK_FORCE_SET
TM_YAW = M.POSITION_TARGET_TYPEMASK_YAW_IGNORE
TM_YAW_RATE = M.POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE
FORCE_MAGIC = 21196  # COMPONENT_ARM_DISARM param2: force arm / disarm (PX4 and ArduPilot)


def finite(x: float) -> bool:
    """A real, finite number."""
    return isinstance(x, (int, float)) and math.isfinite(x)


def as_int(x: float) -> int | None:
    """A command parameter as an integer, None when it is not a finite number."""
    return int(round(x)) if finite(x) else None


def statustext(severity: int, text: str) -> mavlink.MAVLink_statustext_message:
    """A STATUSTEXT (text cut to the 50 bytes of the field)."""
    return mavlink.MAVLink_statustext_message(severity, text.encode("ascii", "replace")[:50], 0, 0)


def yaw_fields(mask: int, yaw: float, yaw_rate: float) -> tuple[float, float]:
    """(yaw, yaw_rate) of a setpoint as its type_mask says (NaN = not set)."""
    y = NAN if mask & TM_YAW or not math.isfinite(yaw) else yaw
    r = NAN if mask & TM_YAW_RATE or not math.isfinite(yaw_rate) else yaw_rate
    return y, r


class Behaviour:
    """One autopilot flavor's rules.  Subclasses set the class attributes and override the
    hooks; ``ap`` is the protocol core whose state they read and change."""

    flavor = "?"
    autopilot_type = M.MAV_AUTOPILOT_GENERIC
    capabilities = 0
    sw_version = 0
    boot_mode = ""
    land_mode = ""
    rtl_mode = ""
    set_mode_ack_id = M.MAV_CMD_DO_SET_MODE  # COMMAND_ACK.command answering a SET_MODE message
    request_unknown_result = M.MAV_RESULT_DENIED
    checks_target_component = True  # messages for another component are ignored
    mode_ack_count = 1  # COMMAND_ACKs sent for one DO_SET_MODE
    disarm_denied_result = M.MAV_RESULT_FAILED  # a disarm refused in the air
    disarm_text = "Disarming motors"
    default_rates: dict[int, float] = {}
    programs: dict[str, Program] = {}
    fence_rules = FenceRules(
        request_int=True, resend=1.0, give_up=5.0, wrong_seq_ack=None, validate_each=True,
        keeps_frame=True,
    )  # fmt: skip

    def __init__(self, ap: Autopilot) -> None:
        self.ap = ap

    # -- lifecycle -------------------------------------------------------------------------
    def boot(self, now: float) -> None:
        """Reset the flavor's own state at (re)boot."""

    def on_mode(self, name: str) -> None:
        """A mode was entered (before its program starts)."""

    def on_program(self, program: Program) -> None:
        """A program was started."""

    def on_disarm(self) -> None:
        """The motors were stopped."""

    # -- readiness -------------------------------------------------------------------------
    def estimate_ready(self, now: float) -> bool:
        """The position estimate exists."""
        return True

    def armable(self, now: float) -> bool:
        """An arm request would pass the checks now."""
        return True

    def can_send(self, msg_id: int, now: float) -> bool:
        """A streamable message can be produced now."""
        return True

    def unrequested(self, now: float, out: list) -> None:
        """Append what the autopilot sends without being asked (besides HEARTBEAT)."""

    # -- encodings -------------------------------------------------------------------------
    def mode_words(self) -> tuple[int, int]:
        """(base_mode, custom_mode) of the HEARTBEAT."""
        raise NotImplementedError

    def system_status(self) -> int:
        """HEARTBEAT system_status."""
        ap = self.ap
        if ap.armed:
            return M.MAV_STATE_CRITICAL if ap.failsafe else M.MAV_STATE_ACTIVE
        return M.MAV_STATE_STANDBY

    def landed_state(self) -> int:
        """MAV_LANDED_STATE for EXTENDED_SYS_STATE."""
        raise NotImplementedError

    def program_of(self, mode: str) -> Program:
        """The flight program a mode runs."""
        return self.programs.get(mode, Program.HOLD)

    # -- commands --------------------------------------------------------------------------
    def is_force(self, param2: int, arm: bool) -> bool:
        """COMPONENT_ARM_DISARM param2 asks to force."""
        return param2 == FORCE_MAGIC

    def arm(self, force: bool, now: float, out: list) -> int:
        """Arm request of a disarmed vehicle; returns the MAV_RESULT."""
        raise NotImplementedError

    def disarm(self, force: bool, now: float, out: list) -> int:
        """Disarm request of an armed vehicle: refused in the air unless forced."""
        if not force and not self.ap.physics.on_ground:
            out.append(statustext(M.MAV_SEVERITY_CRITICAL, "Disarming denied: not landed"))
            return self.disarm_denied_result
        self.ap.do_disarm(self.disarm_text, out)
        return M.MAV_RESULT_ACCEPTED

    def switch(self, name: str, now: float, out: list) -> int:
        """Commanded change to a named mode; returns the MAV_RESULT."""
        raise NotImplementedError

    def set_mode_numbers(self, main: int, sub: int, now: float, out: list) -> int:
        """DO_SET_MODE with custom main / sub mode numbers."""
        raise NotImplementedError

    def set_mode_word(self, custom_mode: int, now: float, out: list) -> int:
        """SET_MODE message with a custom_mode word."""
        raise NotImplementedError

    def takeoff(self, alt: float, frame: int | None, now: float, out: list) -> int:
        """MAV_CMD_NAV_TAKEOFF."""
        raise NotImplementedError

    def reposition(self, p: tuple[float, ...], frame: int | None, now: float, out: list) -> int:
        """MAV_CMD_DO_REPOSITION (unsupported unless a flavor implements it)."""
        self.ap.stats["unsupported_commands"] += 1
        return M.MAV_RESULT_UNSUPPORTED

    def other_command(self, command: int, p: tuple[float, ...], now: float) -> int | None:
        """A command the flavor handles beyond the common set (None: unsupported)."""
        return None

    def request_data_stream(self, msg: mavlink.MAVLink_message, now: float) -> list:
        """Legacy REQUEST_DATA_STREAM (not implemented unless a flavor does)."""
        self.ap.stats["unknown_messages"] += 1
        return []

    # -- setpoints -------------------------------------------------------------------------
    def setpoint_local_ned(self, msg: mavlink.MAVLink_message, now: float) -> list:
        """SET_POSITION_TARGET_LOCAL_NED."""
        raise NotImplementedError

    def setpoint_global(
        self, msg: mavlink.MAVLink_message, ned: tuple[float, float, float], now: float
    ) -> list:
        """SET_POSITION_TARGET_GLOBAL_INT, its position already converted to local NED."""
        raise NotImplementedError

    def setpoint_target(self, now: float) -> Target | None:
        """What the SETPOINT program tracks now."""
        sp = self.ap.setpoint
        return self.ap.hold_target() if sp is None else sp

    # -- flight ----------------------------------------------------------------------------
    def before_step(self, now: float, dt: float, out: list) -> None:
        """Failsafes and timers, before the physics step."""

    def after_step(self, now: float, out: list) -> None:
        """Transitions after the physics step (takeoff and landing detection, disarm)."""

    def on_fence_loaded(self, out: list) -> None:
        """A new fence was stored (``ap.fence.items``); append what the vehicle says."""

    def fence_step(self, now: float, out: list) -> None:
        """Check the vehicle against its fence and take the breach action (every sub-step;
        the flavor keeps its own check rate)."""

    def takeoff_target(self, now: float) -> Target | None:
        """What the GUIDED_TAKEOFF program tracks now."""
        return self.ap.program_target

    def takeoff_speed(self) -> float:
        """Climb speed of the TAKEOFF program, m/s."""
        return math.inf

    def descent_speed(self) -> float:
        """Sink rate of the descending programs now, m/s."""
        raise NotImplementedError

    def descent_accel(self) -> float:
        """Vertical acceleration limit of the descent now (inf: the position controller's)."""
        return math.inf

    def rtl_altitude(self) -> float:
        """Return altitude above home, m."""
        raise NotImplementedError

    def rtl_speeds(self) -> tuple[float, float, float]:
        """(horizontal, up, down) speeds of the RTL program, m/s."""
        raise NotImplementedError
