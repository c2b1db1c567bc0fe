"""Airframe shared by the flavor models: point mass, thrust-vector lag, ground, wind, estimate.

The flavor's controller (``_control``) turns the target and the ESTIMATED state into a
commanded acceleration (NED, m/s^2).  The airframe produces it after a pure delay
``delay`` and a first-order lag ``tau`` (attitude loop + motors: the thrust vector cannot
turn or grow at once)::

    a' = (a_cmd(t - delay) - a) / tau,   v' = a + a_wind,   p' = v

Ground contact at down = 0: the vehicle rests on it (no sliding) while the produced
acceleration does not point up; without thrust it falls freely.  Scalar Python on purpose
(numpy on 3-vectors costs more than it saves at 250 Hz x 50 vehicles).
"""

from __future__ import annotations

import math
from collections.abc import Mapping

from sitl_mock.model.disturbance import Wind
from sitl_mock.model.ideal import GRAVITY, NAN, Target, thrust_attitude, wrap_pi

__all__ = ["Airframe", "GRAVITY", "INF", "NAN", "Target", "clamp", "fin", "param"]


INF = math.inf


def fin(x: float) -> bool:
    """True for a finite float (not NaN, not +-inf); hot paths inline ``-INF < x < INF``."""
    return -INF < x < INF


def clamp(x: float, lo: float, hi: float) -> float:
    """``max(lo, min(hi, x))`` exactly (NaN and signed zeros included), for less than the
    two builtin calls cost."""
    m = x if x < hi else hi
    return m if m > lo else lo


def param(params: Mapping[str, float] | None, name: str, default: float) -> float:
    """``params[name]`` as float, or ``default`` when missing or not a number."""
    if params is None:
        return default
    v = params.get(name)
    if v is None:
        return default
    try:
        f = float(v)
    except (TypeError, ValueError):
        return default
    return f if fin(f) else default


class Airframe:
    """State, integration and outputs common to the PX4 and ArduPilot models."""

    #: time constant (s) of the produced acceleration; set by the flavor
    tau: float = 0.1
    #: pure delay (s) between the controller's command and the airframe; set by the flavor
    delay: float = 0.0
    #: yaw P gain (1/s) and rate limit (rad/s); set by the flavor
    yaw_p: float = 2.8
    yaw_rate_max: float = math.radians(60.0)
    #: latency (s) from a received setpoint to the controller acting on it; set by the flavor
    input_delay: float = 0.0

    def __init__(self, wind: Wind | None = None, noise: object | None = None) -> None:
        self.wind = wind
        self.noise = noise
        self.reset()

    # -- state -----------------------------------------------------------------------------
    def reset(self, position: tuple[float, float, float] = (0.0, 0.0, 0.0)) -> None:
        """Put the vehicle at rest at ``position`` (on the ground when down >= 0)."""
        self.pos = [float(position[0]), float(position[1]), min(0.0, float(position[2]))]
        self.vel = [0.0, 0.0, 0.0]
        self.acc = [0.0, 0.0, 0.0]  # produced acceleration (lagged command)
        self.acc_cmd = (0.0, 0.0, 0.0)
        self.yaw = 0.0
        self.yaw_rate = 0.0
        self.on_ground = self.pos[2] >= 0.0
        n = max(0, int(round(self.delay / 0.004)))
        self._buf: list[tuple[float, float, float]] = [(0.0, 0.0, 0.0)] * n
        self._bi = 0
        self._tbuf_n = max(0, int(round(self.input_delay / 0.004)))
        self._tbuf: list[Target | None] = []
        self._ti = 0
        self._reset_controller()

    def _delayed(self, target: Target | None) -> Target | None:
        """The target received ``input_delay`` ago (250 Hz steps; the first one until then)."""
        n = self._tbuf_n
        if not n:
            return target
        if not self._tbuf:
            self._tbuf = [target] * n
        i = self._ti
        out = self._tbuf[i]
        self._tbuf[i] = target
        self._ti = (i + 1) % n
        return out if out is not None else target

    def _reset_controller(self) -> None:  # pragma: no cover - overridden
        pass

    def _hover_cmd(self) -> tuple[float, float, float]:
        """Command while airborne with no target (hold the current velocity)."""
        return 0.0, 0.0, 0.0

    def _est(self) -> tuple[float, float, float, float, float, float]:
        p = self.pos
        v = self.vel
        nz = self.noise
        if nz is None:
            return p[0], p[1], p[2], v[0], v[1], v[2]
        ep = nz.pos_err  # type: ignore[attr-defined]
        ev = nz.vel_err  # type: ignore[attr-defined]
        return (p[0] + ep[0], p[1] + ep[1], p[2] + ep[2], v[0] + ev[0], v[1] + ev[1], v[2] + ev[2])

    # -- integration -----------------------------------------------------------------------
    def _yaw_step(self, dt: float, target: Target) -> None:
        yaw = target.yaw
        yaw_rate = target.yaw_rate
        if -INF < yaw < INF:
            r = self.yaw_p * wrap_pi(yaw - self.yaw)
            if -INF < yaw_rate < INF:
                r += yaw_rate
        elif -INF < yaw_rate < INF:
            r = yaw_rate
        else:
            r = 0.0
        rmax = self.yaw_rate_max
        r = clamp(r, -rmax, rmax)
        self.yaw_rate = r
        self.yaw = wrap_pi(self.yaw + r * dt)

    def _integrate(self, dt: float, cmd: tuple[float, float, float], thrust: bool) -> None:
        """Delay + lag the command, add wind, integrate (trapezoidal), handle the ground."""
        p = self.pos
        v = self.vel
        a = self.acc
        if self._buf:
            i = self._bi
            cmd, self._buf[i] = self._buf[i], cmd
            self._bi = (i + 1) % len(self._buf)
        if not thrust:
            a[0] = a[1] = a[2] = 0.0
            self.acc_cmd = (0.0, 0.0, 0.0)
            self.yaw_rate = 0.0
            if self.on_ground:
                v[0] = v[1] = v[2] = 0.0
                return
            ax, ay, az = 0.0, 0.0, GRAVITY  # free fall
        else:
            k = dt / (self.tau + dt) if self.tau > 0.0 else 1.0
            a[0] += k * (cmd[0] - a[0])
            a[1] += k * (cmd[1] - a[1])
            a[2] += k * (cmd[2] - a[2])
            ax, ay, az = a[0], a[1], a[2]
            self.acc_cmd = (ax, ay, az)
            if self.on_ground and az >= 0.0:
                v[0] = v[1] = v[2] = 0.0
                if cmd[2] >= 0.0:
                    a[0] = a[1] = a[2] = 0.0
                self.acc_cmd = (0.0, 0.0, 0.0)
                self.yaw_rate = 0.0
                return
        w = self.wind
        if w is not None:
            w.step(dt)
            wx, wy, wz = w.accel(v)
            ax += wx
            ay += wy
            az += wz
        vx = v[0] + ax * dt
        vy = v[1] + ay * dt
        vz = v[2] + az * dt
        p[0] += 0.5 * (v[0] + vx) * dt
        p[1] += 0.5 * (v[1] + vy) * dt
        pz = p[2] + 0.5 * (v[2] + vz) * dt
        v[0] = vx
        v[1] = vy
        v[2] = vz
        if pz >= 0.0:
            p[2] = 0.0
            v[0] = v[1] = v[2] = 0.0
            a[0] = a[1] = a[2] = 0.0
            self.on_ground = True
        else:
            p[2] = pz
            self.on_ground = False

    # -- outputs ---------------------------------------------------------------------------
    def attitude(self) -> tuple[float, float, float]:
        """(roll, pitch, yaw) in rad of a body whose thrust axis opposes g - a."""
        return thrust_attitude(self.acc_cmd, self.yaw)

    def state(self) -> tuple[float, float, float, float, float, float]:
        """TRUE (north, east, down, vn, ve, vd) in the local frame."""
        p = self.pos
        v = self.vel
        return p[0], p[1], p[2], v[0], v[1], v[2]

    def estimate(self) -> tuple[float, float, float, float, float, float]:
        """What LOCAL_POSITION_NED reports: truth plus the estimator error (if any)."""
        return self._est()
