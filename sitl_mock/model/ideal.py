"""Ideal vehicle model ("ideal"): the double integrator of eq. (16) of the paper, p' = v, a.

The commanded acceleration is a cascaded P / PD tracking law, as in PX4's and ArduPilot's
position controllers::

    v_sp = v_ff + Kp (p_sp - p)              (per axis with a position setpoint)
    a    = a_ff + Kv (v_sp - v)

which expands to a = a_ff + Kp Kv (p_sp - p) + Kv (v_ff - v): feed-forward acceleration
plus PD on position and velocity.  Each axis is controlled by whatever the setpoint gives
(NaN = not controlled, as PX4's TrajectorySetpoint).  The velocity setpoint is limited to
the horizontal / up / down speed limits, the acceleration to the horizontal norm and the
up / down limits, and the integrated velocity is projected back into the speed limits, so
the limits hold whatever the feed-forward asks.  Integration is exact for the piecewise
constant acceleration of a fixed step (trapezoidal position update).

Ground contact at down = 0: the vehicle cannot go below it, sits still on it unless the
commanded acceleration points up, and ``on_ground`` is the landed state.  Without thrust
(disarmed) it falls freely.  The optional random disturbance (white acceleration noise,
``disturbance`` m/s^2 per axis) comes from a numpy generator seeded by ``seed``, so a run
is deterministic given the seed.  The maths is scalar Python on purpose: numpy calls on
3-vectors cost more than they save at 200 Hz for 50 vehicles.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

GRAVITY = 9.80665
NAN = math.nan
INF = math.inf
#: a vehicle hovering lower than this, descending and not climbing, has touched down
GROUND_SNAP = 0.02


def wrap_pi(angle: float) -> float:
    """Angle wrapped to [-pi, pi)."""
    return (angle + math.pi) % (2.0 * math.pi) - math.pi


@dataclass(slots=True)
class Limits:
    """Speed (m/s), acceleration (m/s^2) and yaw-rate (rad/s) limits."""

    vel_xy: float = 12.0
    vel_up: float = 3.0
    vel_down: float = 1.5
    acc_xy: float = 5.0
    acc_up: float = 4.0
    acc_down: float = 3.0
    yaw_rate: float = math.radians(45.0)


@dataclass(slots=True)
class Gains:
    """Cascaded controller gains (PX4 MPC_XY_P, MPC_XY_VEL_P_ACC, MPC_Z_P, MPC_Z_VEL_P_ACC)."""

    pos_xy: float = 0.95
    vel_xy: float = 1.8
    pos_z: float = 1.0
    vel_z: float = 4.0
    yaw: float = 2.8


@dataclass(slots=True)
class Target:
    """A setpoint in the local NED frame; NaN components are not controlled.

    ``speed_xy`` / ``speed_up`` / ``speed_down`` further cap the velocity setpoint (auto
    modes fly slower than the offboard limits); ``accel_z`` replaces the vertical acceleration
    limit of the input shaping (ArduCopter's pilot modes use PILOT_ACCEL_Z).
    """

    position: tuple[float, float, float] = (NAN, NAN, NAN)
    velocity: tuple[float, float, float] = (NAN, NAN, NAN)
    acceleration: tuple[float, float, float] = (NAN, NAN, NAN)
    yaw: float = NAN
    yaw_rate: float = NAN
    speed_xy: float = INF
    speed_up: float = INF
    speed_down: float = INF
    accel_z: float = INF


def thrust_attitude(acc_cmd: tuple[float, float, float], yaw: float) -> tuple[float, float, float]:
    """(roll, pitch, yaw) in rad of a body whose thrust axis opposes g - a (NED), ZYX."""
    ax, ay, az = acc_cmd
    zx, zy, zz = -ax, -ay, GRAVITY - az
    n = math.sqrt(zx * zx + zy * zy + zz * zz)
    if n < 1e-9:
        return 0.0, 0.0, yaw
    c = math.cos(yaw)
    s = math.sin(yaw)
    hx = c * zx + s * zy
    hy = -s * zx + c * zy
    roll = math.asin(max(-1.0, min(1.0, -hy / n)))
    pitch = math.atan2(hx, zz)
    return roll, pitch, yaw


def _fin(x: float) -> bool:
    return x == x and x not in (INF, -INF)


class Quadrotor:
    """Double-integrator vehicle state and its tracking controller."""

    def __init__(
        self,
        limits: Limits | None = None,
        gains: Gains | None = None,
        seed: int = 0,
        disturbance: float = 0.0,
    ) -> None:
        self.limits = limits if limits is not None else Limits()
        self.gains = gains if gains is not None else Gains()
        self.disturbance = float(disturbance)
        self._rng = np.random.default_rng(seed)
        self._noise = np.empty(0)
        self._noise_i = 0
        self.reset()

    def reset(self, position: tuple[float, float, float] = (0.0, 0.0, 0.0)) -> None:
        """Put the vehicle at rest at ``position`` (on the ground when down >= 0)."""
        self.pos = [float(position[0]), float(position[1]), min(0.0, float(position[2]))]
        self.vel = [0.0, 0.0, 0.0]
        self.acc_cmd = (0.0, 0.0, 0.0)
        self.yaw = 0.0
        self.yaw_rate = 0.0
        self.on_ground = self.pos[2] >= 0.0

    # -- helpers ---------------------------------------------------------------------------
    def _draw(self) -> tuple[float, float, float]:
        if self._noise_i + 3 > self._noise.size:
            self._noise = self._rng.standard_normal(3 * 1024)
            self._noise_i = 0
        i = self._noise_i
        self._noise_i = i + 3
        n = self._noise
        return float(n[i]), float(n[i + 1]), float(n[i + 2])

    def command(self, target: Target) -> tuple[float, float, float]:
        """Saturated acceleration command (NED, m/s^2) for a target at the current state."""
        lim = self.limits
        g = self.gains
        p = self.pos
        v = self.vel
        tp = target.position
        tv = target.velocity
        ta = target.acceleration
        # velocity setpoint per axis
        vsp = [NAN, NAN, NAN]
        for i in range(3):
            kp = g.pos_z if i == 2 else g.pos_xy
            if _fin(tp[i]):
                vsp[i] = kp * (tp[i] - p[i]) + (tv[i] if _fin(tv[i]) else 0.0)
            elif _fin(tv[i]):
                vsp[i] = tv[i]
        vmax = min(lim.vel_xy, target.speed_xy)
        if vsp[0] == vsp[0] and vsp[1] == vsp[1]:
            s = math.hypot(vsp[0], vsp[1])
            if s > vmax:
                k = vmax / s
                vsp[0] *= k
                vsp[1] *= k
        else:
            for i in (0, 1):
                if vsp[i] == vsp[i]:
                    vsp[i] = max(-vmax, min(vmax, vsp[i]))
        if vsp[2] == vsp[2]:
            up = min(lim.vel_up, target.speed_up)
            down = min(lim.vel_down, target.speed_down)
            vsp[2] = max(-up, min(down, vsp[2]))
        # acceleration
        a = [0.0, 0.0, 0.0]
        for i in range(3):
            kv = g.vel_z if i == 2 else g.vel_xy
            ai = ta[i] if _fin(ta[i]) else 0.0
            if vsp[i] == vsp[i]:
                ai += kv * (vsp[i] - v[i])
            a[i] = ai
        s = math.hypot(a[0], a[1])
        if s > lim.acc_xy:
            k = lim.acc_xy / s
            a[0] *= k
            a[1] *= k
        a[2] = max(-lim.acc_up, min(lim.acc_down, a[2]))
        return a[0], a[1], a[2]

    def _yaw_step(self, dt: float, target: Target) -> None:
        if _fin(target.yaw):
            r = self.gains.yaw * wrap_pi(target.yaw - self.yaw)
            if _fin(target.yaw_rate):
                r += target.yaw_rate
        elif _fin(target.yaw_rate):
            r = target.yaw_rate
        else:
            r = 0.0
        rmax = self.limits.yaw_rate
        r = max(-rmax, min(rmax, r))
        self.yaw_rate = r
        self.yaw = wrap_pi(self.yaw + r * dt)

    # -- integration -----------------------------------------------------------------------
    def step(self, dt: float, target: Target | None, thrust: bool = True) -> None:
        """Advance by ``dt`` seconds tracking ``target`` (None: hold the current velocity)."""
        p = self.pos
        v = self.vel
        if not thrust:
            self.acc_cmd = (0.0, 0.0, 0.0)
            self.yaw_rate = 0.0
            if self.on_ground:
                v[0] = v[1] = v[2] = 0.0
                return
            ax, ay, az = 0.0, 0.0, GRAVITY  # free fall
            clamp = False
        else:
            if target is None:
                ax, ay, az = 0.0, 0.0, 0.0
            else:
                ax, ay, az = self.command(target)
            self.acc_cmd = (ax, ay, az)
            if self.on_ground and az >= 0.0:
                # resting on the ground: no sliding, no climbing
                v[0] = v[1] = v[2] = 0.0
                self.acc_cmd = (0.0, 0.0, 0.0)
                self.yaw_rate = 0.0
                return
            if target is not None:
                self._yaw_step(dt, target)
            if self.disturbance > 0.0:
                nx, ny, nz = self._draw()
                d = self.disturbance
                ax += d * nx
                ay += d * ny
                az += d * nz
            clamp = True
        vx = v[0] + ax * dt
        vy = v[1] + ay * dt
        vz = v[2] + az * dt
        if clamp:
            lim = self.limits
            s = math.hypot(vx, vy)
            if s > lim.vel_xy:
                k = lim.vel_xy / s
                vx *= k
                vy *= k
            vz = max(-lim.vel_up, min(lim.vel_down, vz))
        p[0] += 0.5 * (v[0] + vx) * dt
        p[1] += 0.5 * (v[1] + vy) * dt
        pz = p[2] + 0.5 * (v[2] + vz) * dt
        v[0] = vx
        v[1] = vy
        v[2] = vz
        if pz >= 0.0 or (thrust and pz > -GROUND_SNAP and vz >= 0.0 and az >= 0.0):
            p[2] = 0.0
            v[0] = v[1] = v[2] = 0.0
            self.on_ground = True
        else:
            p[2] = pz
            self.on_ground = False

    # -- outputs ---------------------------------------------------------------------------
    def attitude(self) -> tuple[float, float, float]:
        """(roll, pitch, yaw) in rad of a body whose thrust axis opposes g - a_cmd."""
        return thrust_attitude(self.acc_cmd, self.yaw)

    def state(self) -> tuple[float, float, float, float, float, float]:
        """(north, east, down, vn, ve, vd) in the local frame."""
        p = self.pos
        v = self.vel
        return p[0], p[1], p[2], v[0], v[1], v[2]

    def estimate(self) -> tuple[float, float, float, float, float, float]:
        """What the autopilot reports: the ideal vehicle knows its state exactly."""
        return self.state()

    def apply_params(self, params: Mapping[str, float]) -> None:
        """Read the gains and limits by their PX4 (MPC_*) or ArduCopter (PSC_*, WPNAV_* in cm)
        names, whichever are present; missing names keep theirs."""
        g = self.gains
        lim = self.limits

        def get(name: str, default: float) -> float:
            v = params.get(name)
            try:
                f = float(v) if v is not None else default
            except (TypeError, ValueError):
                return default
            return f if _fin(f) else default

        g.pos_xy = get("MPC_XY_P", g.pos_xy)
        g.vel_xy = get("MPC_XY_VEL_P_ACC", g.vel_xy)
        g.pos_z = get("MPC_Z_P", g.pos_z)
        g.vel_z = get("MPC_Z_VEL_P_ACC", g.vel_z)
        lim.vel_xy = get("MPC_XY_VEL_MAX", lim.vel_xy)
        lim.vel_up = get("MPC_Z_VEL_MAX_UP", lim.vel_up)
        lim.vel_down = get("MPC_Z_VEL_MAX_DN", lim.vel_down)
        lim.acc_xy = get("MPC_ACC_HOR_MAX", lim.acc_xy)
        lim.acc_up = get("MPC_ACC_UP_MAX", lim.acc_up)
        lim.acc_down = get("MPC_ACC_DOWN_MAX", lim.acc_down)
        if "WPNAV_SPEED" in params:  # ArduCopter (AC_PosControl defaults, cm units)
            g.pos_xy = get("PSC_POSXY_P", g.pos_xy)
            g.vel_xy = get("PSC_VELXY_P", g.vel_xy)
            g.pos_z = get("PSC_POSZ_P", g.pos_z)
            g.vel_z = get("PSC_VELZ_P", g.vel_z)
            lim.vel_xy = get("WPNAV_SPEED", lim.vel_xy * 100.0) / 100.0
            lim.vel_up = get("WPNAV_SPEED_UP", lim.vel_up * 100.0) / 100.0
            lim.vel_down = get("WPNAV_SPEED_DN", lim.vel_down * 100.0) / 100.0
            lim.acc_xy = get("WPNAV_ACCEL", lim.acc_xy * 100.0) / 100.0
            lim.acc_up = get("WPNAV_ACCEL_Z", lim.acc_up * 100.0) / 100.0
            lim.acc_down = lim.acc_up
