"""PX4 v1.16 multicopter position control in OFFBOARD, with the takeoff ramp.

An offboard SET_POSITION_TARGET_LOCAL_NED becomes a ``trajectory_setpoint`` that
mc_pos_control feeds straight to ``PositionControl`` (no smoothing in v1.16, NaN = axis not
controlled).  Implemented, after src/modules/mc_pos_control:

* ``PositionControl::_positionControl``: ``v_sp = v_ff + MPC_XY_P / MPC_Z_P (p_sp - p)``,
  horizontal norm limited with ``ControlMath::constrainXY`` (position part first) to
  MPC_XY_VEL_MAX, vertical to [-speed_up, MPC_Z_VEL_MAX_DN].
* ``PositionControl::_velocityControl``: PID, ``a = a_ff + P (v_sp - v) + I - D v_dot`` with
  ``v_dot`` the 5 Hz low-passed derivative of the velocity estimate (MPC_VELD_LP),
  vertical integral clamped to +-g, tracking anti-windup horizontally (gain 2 / P).
* ``PositionControl::_accelerationControl`` + thrust saturation: body z from
  (-ax, -ay, g) (MPC_ACC_DECOUPLE), tilt limited to MPC_TILTMAX_AIR, collective thrust
  ``(a_z h / g - h) / cos``; vertical thrust has priority, horizontal gets what is left of
  MPC_THR_MAX.  The produced acceleration is what that thrust gives.
* ``Takeoff.cpp`` (``TakeoffHandling``): DISARMED -> SPOOLUP (COM_SPOOLUP_TIME) ->
  READY_FOR_TAKEOFF -> RAMPUP (offboard ``want_takeoff``: armed and the setpoint asks to go
  up) -> FLIGHT after MPC_TKO_RAMP_T.  Before RAMPUP the setpoint is replaced by "no thrust"
  (MulticopterPositionControl: ``not_taken_off``) and integrals are reset; during RAMPUP the
  upward velocity limit ramps from ``-g / MPC_Z_VEL_P_ACC`` to MPC_Z_VEL_MAX_UP
  (``updateRamp``) and the z acceleration feed-forward is dropped.

Fitted to the recordings (the only constants not read from parameters):

* ``TAU`` 0.10 s: first-order lag of the produced acceleration (attitude + rate loops,
  SIH motor dynamics).
* ``DELAY`` 0.10 s: pure delay from setpoint to thrust (mavlink -> trajectory_setpoint ->
  EKF2-timestamped control loop -> attitude setpoint -> actuators).
"""

from __future__ import annotations

import enum
import functools
import math
from collections.abc import Mapping
from dataclasses import dataclass

from sitl_mock.model.base import GRAVITY, INF, NAN, Airframe, Target, clamp, param
from sitl_mock.model.disturbance import Wind

#: fitted (see module docstring)
TAU = 0.10
DELAY = 0.0
INPUT_DELAY = 0.30
INPUT_DELAY_Z = 0.15


class TakeoffState(enum.IntEnum):
    """PX4's ``TakeoffState`` (Takeoff.hpp), same order."""

    DISARMED = 0
    SPOOLUP = 1
    READY_FOR_TAKEOFF = 2
    RAMPUP = 3
    FLIGHT = 4


@dataclass(slots=True)
class PX4Gains:
    """MPC_XY_P, MPC_XY_VEL_P/I/D_ACC, MPC_Z_P, MPC_Z_VEL_P/I/D_ACC (PX4 v1.16 defaults)."""

    pos_xy: float = 0.95
    vel_xy_p: float = 1.8
    vel_xy_i: float = 0.4
    vel_xy_d: float = 0.2
    pos_z: float = 1.0
    vel_z_p: float = 4.0
    vel_z_i: float = 2.0
    vel_z_d: float = 0.0
    yaw: float = 2.8  # MC_YAW_P


@dataclass(slots=True)
class PX4Limits:
    """Velocity / tilt / thrust / takeoff limits (PX4 v1.16 defaults)."""

    vel_xy: float = 12.0  # MPC_XY_VEL_MAX
    vel_up: float = 3.0  # MPC_Z_VEL_MAX_UP
    vel_down: float = 1.5  # MPC_Z_VEL_MAX_DN
    tilt: float = math.radians(45.0)  # MPC_TILTMAX_AIR
    tilt_land: float = math.radians(12.0)  # MPC_TILTMAX_LND
    thr_hover: float = 0.5  # MPC_THR_HOVER
    thr_min: float = 0.12  # MPC_THR_MIN
    thr_max: float = 1.0  # MPC_THR_MAX
    thr_xy_margin: float = 0.3  # MPC_THR_XY_MARG
    veld_lp: float = 5.0  # MPC_VELD_LP (Hz)
    spoolup_time: float = 1.0  # COM_SPOOLUP_TIME
    tko_ramp_t: float = 3.0  # MPC_TKO_RAMP_T
    tko_speed: float = 1.5  # MPC_TKO_SPEED (auto takeoff; kept for the behaviour layer)
    yaw_rate: float = math.radians(60.0)  # MPC_MAN_Y_MAX
    # flight-task limits (auto modes; offboard does not use them), kept for callers
    acc_xy: float = 3.0  # MPC_ACC_HOR
    acc_xy_max: float = 5.0  # MPC_ACC_HOR_MAX
    acc_up: float = 4.0  # MPC_ACC_UP_MAX
    acc_down: float = 3.0  # MPC_ACC_DOWN_MAX
    jerk: float = 8.0  # MPC_JERK_MAX


class PX4Model(Airframe):
    """PX4 v1.16 OFFBOARD position control on the shared airframe (see module docstring)."""

    tau = TAU
    delay = DELAY
    input_delay = INPUT_DELAY

    def __init__(
        self,
        params: Mapping[str, float] | None = None,
        wind: Wind | None = None,
        noise: object | None = None,
    ) -> None:
        self.gains = PX4Gains()
        self.limits = PX4Limits()
        self._time_armed = 0.0
        self._ramp = 0.0
        self._tstate = TakeoffState.DISARMED
        super().__init__(wind=wind, noise=noise)
        self.apply_params(params or {})

    # -- parameters ------------------------------------------------------------------------
    def apply_params(self, params: Mapping[str, float]) -> None:
        """Read PX4 parameters by name (missing ones keep their value); effective at once."""
        g = self.gains
        lim = self.limits
        g.pos_xy = param(params, "MPC_XY_P", g.pos_xy)
        g.vel_xy_p = param(params, "MPC_XY_VEL_P_ACC", g.vel_xy_p)
        g.vel_xy_i = param(params, "MPC_XY_VEL_I_ACC", g.vel_xy_i)
        g.vel_xy_d = param(params, "MPC_XY_VEL_D_ACC", g.vel_xy_d)
        g.pos_z = param(params, "MPC_Z_P", g.pos_z)
        g.vel_z_p = param(params, "MPC_Z_VEL_P_ACC", g.vel_z_p)
        g.vel_z_i = param(params, "MPC_Z_VEL_I_ACC", g.vel_z_i)
        g.vel_z_d = param(params, "MPC_Z_VEL_D_ACC", g.vel_z_d)
        g.yaw = param(params, "MC_YAW_P", g.yaw)
        lim.vel_xy = param(params, "MPC_XY_VEL_MAX", lim.vel_xy)
        lim.vel_up = param(params, "MPC_Z_VEL_MAX_UP", lim.vel_up)
        lim.vel_down = param(params, "MPC_Z_VEL_MAX_DN", lim.vel_down)
        lim.tilt = math.radians(param(params, "MPC_TILTMAX_AIR", math.degrees(lim.tilt)))
        lim.tilt_land = math.radians(param(params, "MPC_TILTMAX_LND", math.degrees(lim.tilt_land)))
        lim.thr_hover = max(0.05, param(params, "MPC_THR_HOVER", lim.thr_hover))
        lim.thr_min = param(params, "MPC_THR_MIN", lim.thr_min)
        lim.thr_max = param(params, "MPC_THR_MAX", lim.thr_max)
        lim.thr_xy_margin = param(params, "MPC_THR_XY_MARG", lim.thr_xy_margin)
        lim.veld_lp = param(params, "MPC_VELD_LP", lim.veld_lp)
        lim.spoolup_time = param(params, "COM_SPOOLUP_TIME", lim.spoolup_time)
        lim.tko_ramp_t = param(params, "MPC_TKO_RAMP_T", lim.tko_ramp_t)
        lim.tko_speed = param(params, "MPC_TKO_SPEED", lim.tko_speed)
        lim.acc_xy = param(params, "MPC_ACC_HOR", lim.acc_xy)
        lim.acc_xy_max = param(params, "MPC_ACC_HOR_MAX", lim.acc_xy_max)
        lim.acc_up = param(params, "MPC_ACC_UP_MAX", lim.acc_up)
        lim.acc_down = param(params, "MPC_ACC_DOWN_MAX", lim.acc_down)
        lim.jerk = param(params, "MPC_JERK_MAX", lim.jerk)
        lim.yaw_rate = math.radians(param(params, "MPC_MAN_Y_MAX", math.degrees(lim.yaw_rate)))
        self.yaw_p = g.yaw
        self.yaw_rate_max = lim.yaw_rate

    # -- takeoff ---------------------------------------------------------------------------
    @property
    def takeoff_state(self) -> TakeoffState:
        """PX4 ``TakeoffHandling`` state (Takeoff.cpp ``updateTakeoffState``)."""
        return self._tstate

    def _reset_controller(self) -> None:
        self._vint = [0.0, 0.0, 0.0]
        self._vlp_prev: tuple[float, float, float] | None = None
        self._vdot = [0.0, 0.0, 0.0]
        self._tstate = TakeoffState.DISARMED if self.on_ground else TakeoffState.FLIGHT
        self._armed = not self.on_ground
        self._time_armed = 0.0
        self._ramp = 0.0
        self._zbuf_n = max(0, int(round(INPUT_DELAY_Z / 0.004)))
        self._zbuf: list[Target | None] = []
        self._zi = 0
        self._merged: tuple[Target, Target, Target] | None = None

    def _delayed_z(self, target: Target | None) -> Target | None:
        """The target received INPUT_DELAY_Z ago (vertical axis)."""
        n = self._zbuf_n
        if not n:
            return target
        if not self._zbuf:
            self._zbuf = [target] * n
        i = self._zi
        out = self._zbuf[i]
        self._zbuf[i] = target
        self._zi = (i + 1) % n
        return out if out is not None else target

    def _update_takeoff(self, dt: float, armed: bool, want_takeoff: bool) -> None:
        """``TakeoffHandling::updateTakeoffState`` (fallthrough switch) and ramp progress."""
        lim = self.limits
        if not armed:
            self._tstate = _DISARMED
            self._time_armed = 0.0
            return
        self._time_armed += dt
        s = self._tstate
        if s == _DISARMED:
            s = _SPOOLUP
        if s == _SPOOLUP and self._time_armed >= lim.spoolup_time:
            s = _READY
        if s == _READY and want_takeoff:
            s = _RAMPUP
            self._ramp = 0.0
        if s == _RAMPUP:
            if lim.tko_ramp_t > dt:
                self._ramp += dt / lim.tko_ramp_t
            else:
                self._ramp = 1.0
            if self._ramp >= 1.0:
                s = _FLIGHT
        if s == _FLIGHT and self.on_ground and not want_takeoff:
            s = _READY  # landed again
        self._tstate = s

    def _speed_up(self) -> float:
        """``TakeoffHandling::updateRamp``: upward velocity limit (m/s, may be negative)."""
        lim = self.limits
        vz_init = -GRAVITY / max(self.gains.vel_z_p, 0.01)
        if self._tstate < _RAMPUP:
            return vz_init
        if self._tstate == _RAMPUP and self._ramp < 1.0:
            return vz_init + self._ramp * (lim.vel_up - vz_init)
        return lim.vel_up

    # -- control ---------------------------------------------------------------------------
    # Scalar code on purpose, with ``-INF < x < INF`` as the finiteness test (False for NaN):
    # it runs 250 times a second per vehicle.
    def _control(
        self, dt: float, target: Target, est: tuple[float, float, float, float, float, float]
    ) -> tuple[float, float, float]:
        """PositionControl::update (position P, velocity PID, acceleration -> thrust)."""
        g = self.gains
        s0, s1, s2 = self._position_control(target, est)
        # _velocityControl
        vint = self._vint
        vint[2] = clamp(vint[2], -GRAVITY, GRAVITY)
        vd = self._vdot
        tax, tay, taz = target.acceleration
        tvz = target.velocity[2]
        ffx = tax if -INF < tax < INF else NAN
        ffy = tay if -INF < tay < INF else NAN
        rampup_vz = self._tstate == _RAMPUP and -INF < tvz < INF
        ffz = taz if -INF < taz < INF and not rampup_vz else NAN
        e0, a0 = _pid(s0, est[3], vint[0], vd[0], g.vel_xy_p, g.vel_xy_d, ffx)
        e1, a1 = _pid(s1, est[4], vint[1], vd[1], g.vel_xy_p, g.vel_xy_d, ffy)
        e2, a2 = _pid(s2, est[5], vint[2], vd[2], g.vel_z_p, g.vel_z_d, ffz)
        return self._acceleration_control(dt, a0, a1, a2, e0, e1, e2)

    def _position_control(
        self, target: Target, est: tuple[float, float, float, float, float, float]
    ) -> tuple[float, float, float]:
        """``_positionControl``: the limited velocity setpoint (NaN: axis not controlled)."""
        g = self.gains
        lim = self.limits
        tpx, tpy, tpz = target.position
        tvx, tvy, tvz = target.velocity
        if -INF < tpx < INF:
            px, py = g.pos_xy * (tpx - est[0]), g.pos_xy * (tpy - est[1])
        else:
            px = py = 0.0
        s0 = _axis_setpoint(tpx, tvx, px)
        s1 = _axis_setpoint(tpy, tvy, py)
        s2 = _axis_setpoint(tpz, tvz, g.pos_z * (tpz - est[2]))
        if s0 == s0:
            s0, s1 = _constrain_xy(px, py, s0 - px, s1 - py, min(lim.vel_xy, target.speed_xy))
        if s2 == s2:
            up = min(self._speed_up(), lim.vel_up, target.speed_up)
            down = max(min(lim.vel_down, target.speed_down), 0.0)
            # math::constrain(v, -up, down) as PX4 writes it (lower bound wins if crossed)
            s2 = -up if s2 < -up else (down if s2 > down else s2)
        return s0, s1, s2

    def _acceleration_control(
        self, dt: float, a0: float, a1: float, a2: float, e0: float, e1: float, e2: float
    ) -> tuple[float, float, float]:
        """``_accelerationControl`` + thrust saturation: the acceleration the thrust gives
        for the demanded ``a``; integrates the velocity errors ``e`` with anti-windup."""
        g = self.gains
        lim = self.limits
        # body z from (-ax, -ay, g), tilt limit, collective thrust
        h = lim.thr_hover
        bx, by, bz = -a0, -a1, GRAVITY
        n = math.sqrt(bx * bx + by * by + bz * bz)
        bx, by, bz = bx / n, by / n, bz / n
        flight = self._tstate >= _FLIGHT
        tilt_max = lim.tilt if flight else lim.tilt_land
        cos_max = math.cos(tilt_max)
        if bz < cos_max:
            k = math.sin(tilt_max) / math.hypot(bx, by)
            bx, by, bz = bx * k, by * k, cos_max
        thr_z_ned = a2 * (h / GRAVITY) - h
        thr_min = lim.thr_min if flight else 0.0
        coll = thr_z_ned / bz
        if -thr_min < coll:  # min(coll, -thr_min) without the builtin's cost, NaN alike
            coll = -thr_min
        tx, ty, tz = bx * coll, by * coll, bz * coll
        # anti-windup z: thrust at a limit and the error pushing further
        if (tz >= -thr_min and e2 >= 0.0) or (tz <= -lim.thr_max and e2 <= 0.0):
            e2 = 0.0
        # vertical priority, horizontal margin
        txy = math.hypot(tx, ty)
        tmax2 = lim.thr_max * lim.thr_max
        alloc = min(txy, lim.thr_xy_margin)
        tz = max(tz, -math.sqrt(max(0.0, tmax2 - alloc * alloc)))
        txy_max = math.sqrt(max(0.0, tmax2 - tz * tz))
        if txy > txy_max:
            tx *= txy_max / txy
            ty *= txy_max / txy
        kg = GRAVITY / h
        ax, ay, az = tx * kg, ty * kg, tz * kg + GRAVITY
        # tracking anti-windup horizontally (Rundqwist)
        if a0 * a0 + a1 * a1 > ax * ax + ay * ay:
            arw = 2.0 / max(g.vel_xy_p, 1e-6)
            e0 -= arw * (a0 - ax)
            e1 -= arw * (a1 - ay)
        vint = self._vint
        vint[0] += e0 * g.vel_xy_i * dt
        vint[1] += e1 * g.vel_xy_i * dt
        vint[2] += e2 * g.vel_z_i * dt
        return ax, ay, az

    def _update_vdot(self, dt: float, vx: float, vy: float, vz: float) -> None:
        """Velocity derivative low-passed at MPC_VELD_LP (set_vehicle_states)."""
        prev = self._vlp_prev
        self._vlp_prev = (vx, vy, vz)
        if prev is None or dt <= 0.0:
            return
        k = _lowpass_gain(dt, self.limits.veld_lp)
        d = self._vdot
        d[0] += k * ((vx - prev[0]) / dt - d[0])
        d[1] += k * ((vy - prev[1]) / dt - d[1])
        d[2] += k * ((vz - prev[2]) / dt - d[2])

    # -- step ------------------------------------------------------------------------------
    def step(self, dt: float, target: Target | None, thrust: bool = True) -> None:
        """Advance by ``dt`` (armed = ``thrust``) tracking ``target`` on the estimate."""
        nz = self.noise
        if nz is not None:
            nz.step(dt)  # type: ignore[attr-defined]
        est = self._est()
        self._update_vdot(dt, est[3], est[4], est[5])
        want = thrust and target is not None and _wants_up(target, est[2])
        was_flying = self._tstate >= _FLIGHT
        self._update_takeoff(dt, thrust, want or (was_flying and not self.on_ground))
        if not thrust:
            self._vint = [0.0, 0.0, 0.0]
            self._integrate(dt, (0.0, 0.0, 0.0), False)
            return
        if self._tstate < _RAMPUP:
            # not_taken_off: empty setpoint with a high downward acceleration, no integral
            self._vint = [0.0, 0.0, 0.0]
            self._integrate(dt, (0.0, 0.0, GRAVITY), True)
            return
        target = self._delayed_target(target)
        if target is None:
            self._integrate(dt, self._hover_cmd(), True)
            return
        cmd = self._control(dt, target, est)
        self._yaw_step(dt, target)
        self._integrate(dt, cmd, True)

    def _delayed_target(self, target: Target | None) -> Target | None:
        """The target as the controller sees it: horizontal axes and yaw INPUT_DELAY old,
        the vertical axis INPUT_DELAY_Z old (one merged object per pair of inputs)."""
        tz = self._delayed_z(target)
        target = self._delayed(target)
        if tz is target or tz is None or target is None:
            return target
        merged = self._merged
        if merged is not None and merged[0] is target and merged[1] is tz:
            return merged[2]
        out = Target(
            position=(target.position[0], target.position[1], tz.position[2]),
            velocity=(target.velocity[0], target.velocity[1], tz.velocity[2]),
            acceleration=(target.acceleration[0], target.acceleration[1], tz.acceleration[2]),
            yaw=target.yaw,
            yaw_rate=target.yaw_rate,
            speed_xy=target.speed_xy,
            speed_up=tz.speed_up,
            speed_down=tz.speed_down,
        )
        self._merged = (target, tz, out)
        return out


NAN3 = (NAN, NAN, NAN)
_DISARMED = TakeoffState.DISARMED
_SPOOLUP = TakeoffState.SPOOLUP
_READY = TakeoffState.READY_FOR_TAKEOFF
_RAMPUP = TakeoffState.RAMPUP
_FLIGHT = TakeoffState.FLIGHT


@functools.lru_cache(maxsize=16)
def _lowpass_gain(dt: float, fc: float) -> float:
    """Gain per step ``dt`` of a first-order low-pass at ``fc`` Hz (1: no filter)."""
    return 1.0 if fc <= 0.0 else dt / (dt + 1.0 / (2.0 * math.pi * fc))


def _wants_up(target: Target, down: float) -> bool:
    """Offboard ``want_takeoff``: the setpoint asks to go up (position above ``down``, else
    an upward velocity, else an upward acceleration)."""
    tpz = target.position[2]
    if -INF < tpz < INF:
        return tpz < down
    tvz = target.velocity[2]
    if -INF < tvz < INF:
        return tvz < 0.0
    return -INF < target.acceleration[2] < 0.0


def _axis_setpoint(p: float, v: float, p_term: float) -> float:
    """One axis of ``_positionControl``: ``p_term + v_ff`` with a position setpoint ``p``,
    else the velocity setpoint ``v``, else NaN."""
    if -INF < p < INF:
        return p_term + (v if -INF < v < INF else 0.0)
    return v if -INF < v < INF else NAN


def _pid(
    sp: float, v: float, vint: float, vdot: float, kp: float, kd: float, a_ff: float
) -> tuple[float, float]:
    """One axis of ``_velocityControl``: (velocity error, acceleration) for the velocity
    setpoint ``sp`` (NaN: only the feed-forward ``a_ff``, itself NaN when absent)."""
    if sp == sp:
        e = sp - v
        return e, kp * e + vint - kd * vdot + (a_ff if a_ff == a_ff else 0.0)
    return 0.0, a_ff if a_ff == a_ff else 0.0


def _constrain_xy(
    v0x: float, v0y: float, v1x: float, v1y: float, vmax: float
) -> tuple[float, float]:
    """ControlMath::constrainXY: v0 + v1 limited to ``vmax``, v0 (position part) first."""
    sx, sy = v0x + v1x, v0y + v1y
    if math.hypot(sx, sy) <= vmax:
        return sx, sy
    n0 = math.hypot(v0x, v0y)
    if n0 >= vmax:
        return v0x / n0 * vmax, v0y / n0 * vmax
    if math.hypot(v1x - v0x, v1y - v0y) < 0.001:
        return v0x / n0 * vmax, v0y / n0 * vmax
    if n0 < 0.001:
        n1 = math.hypot(v1x, v1y)
        return v1x / n1 * vmax, v1y / n1 * vmax
    # find s >= 0 with |v0 + s u1| = vmax, u1 = v1 / |v1|
    n1 = math.hypot(v1x, v1y)
    ux, uy = v1x / n1, v1y / n1
    b = v0x * ux + v0y * uy
    c = n0 * n0 - vmax * vmax
    s = -b + math.sqrt(max(0.0, b * b - c))
    return v0x + s * ux, v0y + s * uy
