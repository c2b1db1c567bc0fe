"""Wind and position-estimate error for the vehicle models; both OFF unless configured.

Both are first-order Gauss-Markov processes (exact discretisation)::

    x_{k+1} = phi x_k + sigma sqrt(1 - phi^2) w_k,   phi = exp(-dt / tau),  w_k ~ N(0, 1)

so ``sigma`` is the stationary standard deviation and ``tau`` the correlation time.  Random
numbers come from a ``random.Random`` seeded by the model's seed (scalar draws are cheaper
than numpy for 3 values a step), so a run is deterministic given the seed.

* :class:`Wind`: steady vector + gusts; it pushes the vehicle with ``a = k_drag w``. Linear
  drag on the air-relative velocity is ``-k_drag (v - w)``; its still-air part ``-k_drag v``
  is already in the fitted models (fitted to SITL flights without wind, drag and all), so the
  wind adds only ``k_drag w``: zero wind flies exactly as no wind.
* :class:`EstimatorNoise`: what the autopilot's estimator gets wrong.  A slow Gauss-Markov
  position offset (reported minus true), a slow Gauss-Markov velocity bias and white velocity
  noise.  The velocity error is NOT the derivative of the position error, as in PX4 SIH's
  LOCAL_POSITION_NED (README: 0.1-0.3 m/s RMS inconsistency, estimate 0.2-0.6 m off a
  constant setpoint at rest: with the controller closing the loop on the estimate the
  reported position settles ``bias / MPC_XY_P`` away from the setpoint).
* :class:`ReplayedEstimatorError`: a recorded velocity-inconsistency trace played back as the
  velocity error (used to replay PX4 recordings; see :mod:`sitl_mock.model.replay`).
"""

from __future__ import annotations

import bisect
import math
import random
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field


class _GaussMarkov3:
    """Three independent first-order Gauss-Markov processes with per-axis sigma."""

    __slots__ = ("sigma", "tau", "x", "_dt", "_phi", "_q")

    def __init__(self, sigma: Sequence[float], tau: float) -> None:
        self.sigma = [float(s) for s in sigma]
        self.tau = max(float(tau), 1e-6)
        self.x = [0.0, 0.0, 0.0]
        self._dt = -1.0
        self._phi = 0.0
        self._q = [0.0, 0.0, 0.0]

    def start(self, rng: random.Random) -> None:
        """Draw the initial value from the stationary distribution."""
        self.x = [s * rng.gauss(0.0, 1.0) for s in self.sigma]

    def step(self, dt: float, rng: random.Random) -> None:
        if dt != self._dt:
            self._dt = dt
            self._phi = math.exp(-dt / self.tau)
            k = math.sqrt(max(0.0, 1.0 - self._phi * self._phi))
            self._q = [s * k for s in self.sigma]
        phi = self._phi
        q = self._q
        x = self.x
        g = rng.gauss
        for i in range(3):
            if q[i]:
                x[i] = phi * x[i] + q[i] * g(0.0, 1.0)


@dataclass
class Wind:
    """Steady wind (NED, m/s) plus Gauss-Markov gusts, felt as the push ``k_drag w`` (the
    still-air drag is the fitted model's)."""

    steady: tuple[float, float, float] = (0.0, 0.0, 0.0)
    gust_sigma: tuple[float, float, float] = (0.0, 0.0, 0.0)
    gust_tau: float = 3.0
    k_drag: float = 0.3  # 1/s: a 1 kg quad with ~0.3 N per m/s of airspeed
    seed: int = 0
    _gust: _GaussMarkov3 = field(init=False, repr=False)
    _rng: random.Random = field(init=False, repr=False)

    def __post_init__(self) -> None:
        self._rng = random.Random(f"{self.seed}:wind")
        self._gust = _GaussMarkov3(self.gust_sigma, self.gust_tau)
        self._gust.start(self._rng)

    def reseed(self, seed: int) -> None:
        """Restart the gust process from ``seed`` (the model's seed)."""
        self.seed = seed
        self.__post_init__()

    def step(self, dt: float) -> None:
        self._gust.step(dt, self._rng)

    def velocity(self) -> tuple[float, float, float]:
        """Current wind velocity (NED, m/s)."""
        g = self._gust.x
        s = self.steady
        return s[0] + g[0], s[1] + g[1], s[2] + g[2]

    def accel(self, v: Sequence[float]) -> tuple[float, float, float]:
        """What the wind adds to still-air flight at velocity ``v``: of the drag
        ``-k (v - w)``, the part ``k w`` (``-k v`` is the fitted model's own)."""
        w = self.velocity()
        k = self.k_drag
        return k * w[0], k * w[1], k * w[2]


@dataclass
class EstimatorNoise:
    """Seeded estimate error: GM position offset, GM velocity bias, white velocity noise.

    Defaults are PX4 SIH's (README of the reference recordings); see :func:`px4_sih_noise`
    and :func:`ardupilot_sitl_noise`.
    """

    pos_sigma: tuple[float, float, float] = (0.2, 0.2, 0.15)
    pos_tau: float = 20.0
    vel_bias_sigma: tuple[float, float, float] = (0.2, 0.25, 0.1)
    vel_bias_tau: float = 4.0
    vel_white: float = 0.05
    seed: int = 0
    _pos: _GaussMarkov3 = field(init=False, repr=False)
    _vel: _GaussMarkov3 = field(init=False, repr=False)
    _rng: random.Random = field(init=False, repr=False)

    def __post_init__(self) -> None:
        self._rng = random.Random(f"{self.seed}:estimator")
        self._pos = _GaussMarkov3(self.pos_sigma, self.pos_tau)
        self._vel = _GaussMarkov3(self.vel_bias_sigma, self.vel_bias_tau)
        self._pos.start(self._rng)
        self._vel.start(self._rng)
        self.pos_err = self._pos.x
        self.vel_err = [0.0, 0.0, 0.0]

    def reseed(self, seed: int) -> None:
        """Restart both processes from ``seed`` (the model's seed)."""
        self.seed = seed
        self.__post_init__()

    def step(self, dt: float) -> None:
        """Advance the error processes by ``dt``; updates ``pos_err`` / ``vel_err``."""
        rng = self._rng
        self._pos.step(dt, rng)
        self._vel.step(dt, rng)
        b = self._vel.x
        w = self.vel_white
        if w:
            g = rng.gauss
            self.vel_err = [b[0] + w * g(0.0, 1.0), b[1] + w * g(0.0, 1.0), b[2] + w * g(0.0, 1.0)]
        else:
            self.vel_err = list(b)
        self.pos_err = self._pos.x


def px4_sih_noise(seed: int = 0) -> EstimatorNoise:
    """PX4 v1.16 SIH-like estimate error (0.1-0.3 m/s velocity inconsistency, slow)."""
    return EstimatorNoise(seed=seed)


def ardupilot_sitl_noise(seed: int = 0) -> EstimatorNoise:
    """ArduCopter SITL-like estimate error: velocity consistent with position to 0.02 m/s."""
    return EstimatorNoise(
        pos_sigma=(0.02, 0.02, 0.02),
        pos_tau=20.0,
        vel_bias_sigma=(0.01, 0.01, 0.01),
        vel_bias_tau=4.0,
        vel_white=0.015,
        seed=seed,
    )


class ReplayedEstimatorError:
    """A recorded velocity-estimate error ``(t, (en, ee, ed))`` played back on the model clock.

    Time starts at 0 at the first :meth:`step`'s end; values are linearly interpolated and
    held at the ends.  Position error stays 0 (it is unobservable in a recording).
    """

    def __init__(self, times: Sequence[float], vel_err: Sequence[Sequence[float]]) -> None:
        self.times = [float(t) for t in times]
        self.values = [tuple(float(x) for x in v) for v in vel_err]
        self.t = 0.0
        self.pos_err = [0.0, 0.0, 0.0]
        self.vel_err = list(self.values[0]) if self.values else [0.0, 0.0, 0.0]

    def reseed(self, seed: int) -> None:  # deterministic: nothing to do
        """No randomness: kept for the interface."""

    def step(self, dt: float) -> None:
        self.t += dt
        ts = self.times
        if not ts:
            return
        i = bisect.bisect_right(ts, self.t)
        if i <= 0:
            self.vel_err = list(self.values[0])
        elif i >= len(ts):
            self.vel_err = list(self.values[-1])
        else:
            t0, t1 = ts[i - 1], ts[i]
            a, b = self.values[i - 1], self.values[i]
            f = (self.t - t0) / (t1 - t0)
            self.vel_err = [a[k] + f * (b[k] - a[k]) for k in range(3)]


def make_wind(spec: object, seed: int) -> Wind | None:
    """A :class:`Wind` from None | Wind | (n, e, d) | mapping of Wind fields."""
    if spec is None or spec is False:
        return None
    if isinstance(spec, Wind):
        return spec  # keeps its own seed
    if isinstance(spec, Mapping):
        kw = dict(spec)
        for k in ("steady", "gust_sigma"):
            if k in kw:
                v = kw[k]
                kw[k] = (float(v),) * 3 if isinstance(v, int | float) else tuple(v)
        return Wind(seed=seed, **kw)
    n, e, d = spec  # type: ignore[misc]
    return Wind(steady=(float(n), float(e), float(d)), seed=seed)


def make_noise(spec: object, seed: int, flavor: str) -> object | None:
    """Estimator error from None/False | True (flavor default) | object with step() | mapping."""
    if spec is None or spec is False:
        return None
    if spec is True:
        return ardupilot_sitl_noise(seed) if flavor == "ardupilot" else px4_sih_noise(seed)
    if isinstance(spec, Mapping):
        kw = dict(spec)
        for k in ("pos_sigma", "vel_bias_sigma"):
            if k in kw and isinstance(kw[k], int | float):
                kw[k] = (float(kw[k]),) * 3
        return EstimatorNoise(seed=seed, **kw)
    if hasattr(spec, "step") and hasattr(spec, "vel_err"):
        return spec  # an EstimatorNoise / ReplayedEstimatorError keeps its own seed
    raise TypeError(f"unsupported noise spec {spec!r}")
