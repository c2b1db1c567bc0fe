"""ArduCopter 4.7 GUIDED position control: jerk/accel-limited input shaping, then PID.

What SET_POSITION_TARGET_LOCAL_NED does in GUIDED (ArduCopter/mode_guided.cpp,
libraries/AC_AttitudeControl/AC_PosControl.cpp, libraries/AP_Math/control.cpp):

* ``ModeGuided::set_destination_posvelaccel`` / ``set_destination`` store the target; every
  loop ``input_pos_vel_accel_xy`` / ``_z`` first advance it by its own velocity and
  acceleration (``update_pos_vel_accel``: the target keeps moving between messages and after
  the stream stops), then ``shape_pos_vel_accel(_xy)`` moves the position controller's
  DESIRED state towards it: a square-root position controller (``sqrt_controller``, gain
  ``0.5 jerk / accel``, braking ``0.5 accel``) gives a velocity correction added to the
  target velocity; ``shape_vel_accel(_xy)`` turns the velocity error into an acceleration
  (gain ``jerk / accel``), limited to WPNAV_ACCEL (corner-limited horizontally,
  ``limit_accel_corner_xy``) plus the target acceleration (not limited: GUIDED passes
  ``limit_output = false``), and ``shape_accel`` limits its rate to PSC_JERK_XY / PSC_JERK_Z.
  The jerk limit is why a trajectory with more jerk than 5 m/s^3 (10 m in 3.5 s) overshoots
  by metres: the desired state falls behind and the square-root law then catches up fast.
* ``update_xy_controller`` / ``update_z_controller``: ``v = v_des + PSC_POSXY_P (p_des - p)``,
  ``a = a_des + PID(v - v_est)`` (PSC_VELXY_P/I/D with the 5 Hz error / derivative filters of
  ``AC_PID_2D``; PSC_POSZ_P, PSC_VELZ_P), lean angle limited to ANGLE_MAX.
* Speed limits WPNAV_SPEED / WPNAV_SPEED_UP / WPNAV_SPEED_DN bound the shaped velocity.

Fitted to the recordings:

* ``TAU`` 0.08 s: lag of the produced acceleration (ATC_INPUT_TC 0.15 s attitude input
  shaping + rate loop; throttle loop PSC_ACCZ_P/I vertically).
* ``DELAY`` 0.02 s: scheduler / EKF output latency.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Mapping
from dataclasses import dataclass

from sitl_mock.model.base import GRAVITY, Airframe, Target, clamp, fin, param
from sitl_mock.model.disturbance import Wind

#: fitted (see module docstring)
TAU = 0.08
DELAY = 0.02
#: latency (s) from a received setpoint to the position controller using it
INPUT_DELAY = 0.06
#: filter cut-offs of AC_PID_2D / AC_PID_Basic (PSC_VELXY_FLTE/FLTD, PSC_VELZ_FLTE), Hz
VEL_FILT_E = 5.0
VEL_FILT_D = 5.0
#: GUIDED's limit_output for the horizontal shaping
LIMIT_TOTAL_XY = True
DAMP_XY = False


@dataclass(slots=True)
class APGains:
    """PSC_POSXY_P, PSC_VELXY_P/I/D, PSC_POSZ_P, PSC_VELZ_P, PSC_ACCZ_P/I (4.7 defaults)."""

    pos_xy: float = 1.0
    vel_xy_p: float = 2.0
    vel_xy_i: float = 1.0
    vel_xy_d: float = 0.25
    pos_z: float = 1.0
    vel_z_p: float = 5.0
    acc_z_p: float = 0.5
    acc_z_i: float = 1.0
    yaw: float = 4.5  # ATC_ANG_YAW_P


@dataclass(slots=True)
class APLimits:
    """Shaping limits in SI units (WPNAV_* are cm in the parameters)."""

    vel_xy: float = 10.0  # WPNAV_SPEED
    acc_xy: float = 2.5  # WPNAV_ACCEL
    vel_up: float = 2.5  # WPNAV_SPEED_UP
    vel_down: float = 1.5  # WPNAV_SPEED_DN
    acc_z: float = 1.0  # WPNAV_ACCEL_Z
    jerk_xy: float = 5.0  # PSC_JERK_XY
    jerk_z: float = 5.0  # PSC_JERK_Z
    angle_max: float = math.radians(30.0)  # ANGLE_MAX (centidegrees)
    yaw_rate: float = math.radians(90.0)  # ATC_RATE_Y_MAX / behaviour


def sqrt_controller(error: float, p: float, second_ord_lim: float, dt: float) -> float:
    """AP_Math control.cpp ``sqrt_controller``: linear near 0, sqrt(2 a e) beyond."""
    if second_ord_lim <= 0.0:
        rate = error * p
    elif p == 0.0:
        rate = math.copysign(math.sqrt(2.0 * second_ord_lim * abs(error)), error)
    else:
        lin = second_ord_lim / (p * p)
        if error > lin:
            rate = math.sqrt(2.0 * second_ord_lim * (error - lin / 2.0))
        elif error < -lin:
            rate = -math.sqrt(2.0 * second_ord_lim * (-error - lin / 2.0))
        else:
            rate = error * p
    if dt > 0.0:
        lim = abs(error) / dt
        rate = clamp(rate, -lim, lim)
    return rate


def _limit2(x: float, y: float, m: float) -> tuple[float, float]:
    n = math.hypot(x, y)
    if n > m > 0.0:
        return x * m / n, y * m / n
    return x, y


def _limit_accel_corner_xy(
    vx: float, vy: float, ax: float, ay: float, amax: float
) -> tuple[float, float]:
    """``limit_accel_corner_xy``: braking along the velocity first, then cross-track."""
    vn = math.hypot(vx, vy)
    if vn == 0.0:
        return _limit2(ax, ay, amax)
    ax, ay = _limit2(ax, ay, 2.0 * amax)
    ux, uy = vx / vn, vy / vn
    along = ax * ux + ay * uy
    cx, cy = ax - along * ux, ay - along * uy
    if along > 0.0:
        cm = min(math.hypot(cx, cy), amax)
        amax_along = math.sqrt(max(0.0, amax * amax - cm * cm))
        cx, cy = _limit2(cx, cy, amax)
        along = min(along, amax_along)
    else:
        along = max(along, -amax)
        cx, cy = _limit2(cx, cy, math.sqrt(max(0.0, amax * amax - along * along)))
    return cx + along * ux, cy + along * uy


@functools.lru_cache(maxsize=8)
def _filter_gains(dt: float) -> tuple[float, float]:
    """Low-pass gains per step ``dt`` of the velocity error (FLTE) and its derivative (FLTD)."""
    ke = dt / (dt + 1.0 / (2.0 * math.pi * VEL_FILT_E))
    kd = dt / (dt + 1.0 / (2.0 * math.pi * VEL_FILT_D))
    return ke, kd


class ArduPilotModel(Airframe):
    """ArduCopter GUIDED position control on the shared airframe (see module docstring)."""

    tau = TAU
    delay = DELAY
    input_delay = INPUT_DELAY

    def __init__(
        self,
        params: Mapping[str, float] | None = None,
        wind: Wind | None = None,
        noise: object | None = None,
    ) -> None:
        self.gains = APGains()
        self.limits = APLimits()
        super().__init__(wind=wind, noise=noise)
        self.apply_params(params or {})

    def apply_params(self, params: Mapping[str, float]) -> None:
        """Read ArduCopter parameters by name (cm units for WPNAV_*); effective at once."""
        g = self.gains
        lim = self.limits
        g.pos_xy = param(params, "PSC_POSXY_P", g.pos_xy)
        g.vel_xy_p = param(params, "PSC_VELXY_P", g.vel_xy_p)
        g.vel_xy_i = param(params, "PSC_VELXY_I", g.vel_xy_i)
        g.vel_xy_d = param(params, "PSC_VELXY_D", g.vel_xy_d)
        g.pos_z = param(params, "PSC_POSZ_P", g.pos_z)
        g.vel_z_p = param(params, "PSC_VELZ_P", g.vel_z_p)
        g.acc_z_p = param(params, "PSC_ACCZ_P", g.acc_z_p)
        g.acc_z_i = param(params, "PSC_ACCZ_I", g.acc_z_i)
        g.yaw = param(params, "ATC_ANG_YAW_P", g.yaw)
        lim.vel_xy = max(0.1, param(params, "WPNAV_SPEED", lim.vel_xy * 100.0) / 100.0)
        lim.acc_xy = max(0.1, param(params, "WPNAV_ACCEL", lim.acc_xy * 100.0) / 100.0)
        lim.vel_up = max(0.1, param(params, "WPNAV_SPEED_UP", lim.vel_up * 100.0) / 100.0)
        lim.vel_down = max(0.1, abs(param(params, "WPNAV_SPEED_DN", lim.vel_down * 100.0)) / 100.0)
        lim.acc_z = max(0.1, param(params, "WPNAV_ACCEL_Z", lim.acc_z * 100.0) / 100.0)
        lim.jerk_xy = max(0.1, param(params, "PSC_JERK_XY", lim.jerk_xy))
        lim.jerk_z = max(0.1, param(params, "PSC_JERK_Z", lim.jerk_z))
        lim.angle_max = math.radians(
            param(params, "ANGLE_MAX", math.degrees(lim.angle_max) * 100.0) / 100.0
        )
        self.yaw_p = g.yaw
        self.yaw_rate_max = lim.yaw_rate

    # -- state -----------------------------------------------------------------------------
    def _reset_controller(self) -> None:
        self._target: Target | None = None
        self._active = False
        # guided input target (advanced between messages) and shaped desired state
        self._ip = [0.0, 0.0, 0.0]
        self._iv = [0.0, 0.0, 0.0]
        self._ia = [0.0, 0.0, 0.0]
        self._imode = ["pos", "pos"]  # xy, z: "pos" | "vel" | "acc"
        self._dp = [0.0, 0.0, 0.0]
        self._dv = [0.0, 0.0, 0.0]
        self._da = [0.0, 0.0, 0.0]
        self._eflt = [0.0, 0.0, 0.0]  # filtered velocity error (AC_PID FLTE)
        self._dflt = [0.0, 0.0]  # filtered error derivative (FLTD)
        self._vi = [0.0, 0.0]  # velocity integrator xy

    def _init_desired(self, est: tuple[float, ...]) -> None:
        """``init_xy_controller`` / ``init_z_controller``: desired = current state."""
        self._dp = [est[0], est[1], est[2]]
        self._dv = [est[3], est[4], est[5]]
        self._da = list(self.acc)
        self._eflt = [0.0, 0.0, 0.0]
        self._dflt = [0.0, 0.0]
        self._vi = [self.acc[0], self.acc[1]]
        self._active = True

    def _set_input(self, target: Target) -> None:
        """``set_destination_posvelaccel`` / ``set_velaccel`` / ``set_accel`` per axis group."""
        tp, tv, ta = target.position, target.velocity, target.acceleration
        for grp, axes in ((0, (0, 1)), (1, (2,))):
            i0 = axes[0]
            if fin(tp[i0]):
                mode = "pos"
            elif fin(tv[i0]):
                mode = "vel"
            elif fin(ta[i0]):
                mode = "acc"
            else:
                mode = "hold"
            self._imode[grp] = mode
            for i in axes:
                self._ip[i] = tp[i] if fin(tp[i]) else self._dp[i]
                self._iv[i] = tv[i] if fin(tv[i]) else 0.0
                self._ia[i] = ta[i] if fin(ta[i]) else 0.0
                if mode == "hold":
                    self._ip[i] = self._dp[i]

    # -- shaping (AP_Math control.cpp) -------------------------------------------------------
    def _shape_xy(self, dt: float, vmax: float) -> None:
        """``shape_pos_vel_accel_xy`` / ``shape_vel_accel_xy`` / ``shape_accel_xy``."""
        lim = self.limits
        amax, jmax = lim.acc_xy, lim.jerk_xy
        ip, iv, ia, dp, dv, da = self._ip, self._iv, self._ia, self._dp, self._dv, self._da
        mode = self._imode[0]
        if mode == "acc":
            tx, ty = ia[0], ia[1]
        else:
            vtx, vty = iv[0], iv[1]
            if mode in ("pos", "hold"):
                ex, ey = ip[0] - dp[0], ip[1] - dp[1]
                en = math.hypot(ex, ey)
                if en > 0.0:
                    kv = 0.5 * jmax / amax
                    alim = 0.5 * amax
                    c = sqrt_controller(en, kv, alim, dt)
                    if DAMP_XY:
                        # sqrt_controller_accel: closing-rate term (newer control.cpp)
                        vproj = ((dv[0] - iv[0]) * ex + (dv[1] - iv[1]) * ey) / en
                        if c * vproj > 0.0:
                            lin = alim / (kv * kv)
                            ac = -kv * vproj if en <= lin else -(alim / abs(c)) * vproj
                            c += ac / kv
                    c = min(c, vmax)
                    vtx += ex * c / en
                    vty += ey * c / en
                if LIMIT_TOTAL_XY:
                    vtx, vty = _limit2(vtx, vty, vmax)
            # shape_vel_accel_xy
            kpa = jmax / amax
            evx, evy = vtx - dv[0], vty - dv[1]
            en = math.hypot(evx, evy)
            if en > 0.0:
                c = sqrt_controller(en, kpa, jmax, dt)
                tx, ty = evx * c / en, evy * c / en
            else:
                tx = ty = 0.0
            tx, ty = _limit_accel_corner_xy(dv[0], dv[1], tx, ty, amax)
            tx += ia[0]
            ty += ia[1]
            if LIMIT_TOTAL_XY:
                tx, ty = _limit2(tx, ty, amax)
        # shape_accel_xy: jerk limit
        dx, dy = _limit2(tx - da[0], ty - da[1], jmax * dt)
        da[0] += dx
        da[1] += dy

    def _shape_z(self, dt: float, vup: float, vdown: float) -> None:
        """``shape_pos_vel_accel`` / ``shape_vel_accel`` / ``shape_accel`` (1-D, NED z)."""
        lim = self.limits
        amax, jmax = lim.acc_z, lim.jerk_z
        t_acc = self._target.accel_z if self._target is not None else math.inf
        if math.isfinite(t_acc) and t_acc > 0.0:
            amax = t_acc  # set_max_speed_accel_z of the pilot modes
        ip, iv, ia, dp, dv, da = self._ip, self._iv, self._ia, self._dp, self._dv, self._da
        mode = self._imode[1]
        if mode == "acc":
            t = ia[2]
        else:
            vt = iv[2]
            if mode in ("pos", "hold"):
                c = sqrt_controller(ip[2] - dp[2], 0.5 * jmax / amax, 0.5 * amax, dt)
                vt += clamp(c, -vup, vdown)
            ev = vt - dv[2]
            c = sqrt_controller(ev, jmax / amax, jmax, dt)
            t = clamp(c, -amax, amax) + ia[2]
        d = t - da[2]
        step = jmax * dt
        da[2] += clamp(d, -step, step)

    def _advance(self, dt: float) -> None:
        """``update_pos_vel_accel``: move the input target and the desired state by ``dt``."""
        ip, iv, ia, dp, dv, da = self._ip, self._iv, self._ia, self._dp, self._dv, self._da
        h = 0.5 * dt * dt
        for i in range(3):
            ip[i] += iv[i] * dt + ia[i] * h
            iv[i] += ia[i] * dt
            dp[i] += dv[i] * dt + da[i] * h
            dv[i] += da[i] * dt

    # -- vehicle control ----------------------------------------------------------------------
    def _control(
        self, dt: float, target: Target, est: tuple[float, float, float, float, float, float]
    ) -> tuple[float, float, float]:
        """Shaping, then ``update_xy_controller`` / ``update_z_controller``."""
        g = self.gains
        lim = self.limits
        if target is not self._target:
            self._target = target
            self._set_input(target)
        vmax = min(lim.vel_xy, target.speed_xy)
        vup = min(lim.vel_up, target.speed_up)
        vdown = min(lim.vel_down, target.speed_down)
        if math.isfinite(target.accel_z):
            # pilot modes replace the vertical limits (set_max_speed_accel_z): the target's
            # own climb rate is the limit
            vz = target.velocity[2]
            if fin(vz):
                vup, vdown = max(vup, -vz), max(vdown, vz)
        self._shape_xy(dt, vmax)
        self._shape_z(dt, vup, vdown)
        self._advance(dt)
        dp, dv, da = self._dp, self._dv, self._da
        # speed limits on the shaped velocity
        dv[0], dv[1] = _limit2(dv[0], dv[1], vmax)
        dv[2] = clamp(dv[2], -vup, vdown)
        # xy: P position, PID velocity (AC_PID_2D with error / derivative filters)
        ke, kd = _filter_gains(dt)
        ax = self._pid_xy(0, dt, ke, kd, est[0], est[3])
        ay = self._pid_xy(1, dt, ke, kd, est[1], est[4])
        vi = self._vi
        vi[0], vi[1] = _limit2(vi[0], vi[1], 10.0)  # PSC_VELXY_IMAX 1000 cm/s^2
        ax, ay = _limit2(ax, ay, GRAVITY * math.tan(lim.angle_max))
        # z: P position, P velocity (filtered error), acceleration loop folded into the lag
        ef = self._eflt
        vt = dv[2] + g.pos_z * (dp[2] - est[2])
        ef[2] += ke * (vt - est[5] - ef[2])
        az = da[2] + g.vel_z_p * ef[2]
        return ax, ay, clamp(az, -GRAVITY, 0.8 * GRAVITY)

    def _pid_xy(self, i: int, dt: float, ke: float, kd: float, p: float, v: float) -> float:
        """Horizontal axis ``i`` of ``update_xy_controller``: the acceleration for the
        estimated position ``p`` and velocity ``v`` (updates the filters and integrator)."""
        g = self.gains
        ef, df, vi = self._eflt, self._dflt, self._vi
        prev = ef[i]
        e = ef[i] = prev + ke * (self._dv[i] + g.pos_xy * (self._dp[i] - p) - v - prev)
        df[i] += kd * ((e - prev) / dt - df[i])
        vi[i] += g.vel_xy_i * e * dt
        return self._da[i] + g.vel_xy_p * e + vi[i] + g.vel_xy_d * df[i]

    def step(self, dt: float, target: Target | None, thrust: bool = True) -> None:
        """Advance by ``dt`` (armed = ``thrust``) tracking ``target`` on the estimate."""
        nz = self.noise
        if nz is not None:
            nz.step(dt)  # type: ignore[attr-defined]
        est = self._est()
        if not thrust:
            self._active = False
            self._integrate(dt, (0.0, 0.0, 0.0), False)
            return
        if target is None:
            target = Target(velocity=(self._dv[0], self._dv[1], self._dv[2]))
            if not self._active:
                target = Target(velocity=(est[3], est[4], est[5]))
        if self.on_ground:
            tp = target.position
            tv = target.velocity
            wants_up = (fin(tp[2]) and tp[2] < est[2] - 0.05) or (
                not fin(tp[2]) and fin(tv[2]) and tv[2] < 0.0
            )
            if not wants_up:
                self._active = False
                self._integrate(dt, (0.0, 0.0, GRAVITY), True)
                return
        if not self._active:
            self._init_desired(est)
            self._target = None
            self._tbuf = []
        target = self._delayed(target)  # type: ignore[assignment]
        cmd = self._control(dt, target, est)
        self._yaw_step(dt, target)
        self._integrate(dt, cmd, True)
