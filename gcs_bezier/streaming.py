"""Setpoint streaming: sample a plan for the whole fleet on absolute monotonic deadlines.

asyncio, but no MAVLink: the caller supplies ``send(drone_id, t_plan, position, velocity,
acceleration)`` (plain or ``async``), which converts to the drone's frame and transmits.

**Deadlines.** One scheduler for the fleet. Tick ``k`` is due at ``t_k = t0 + k / rate`` (``t0``
is when :meth:`SetpointStream.run` began, or a point of the ``t_start + k / rate`` grid when the
clock was started first), computed from ``k`` and never by adding periods, so it does not drift.
The task sleeps (``clock.sleep``, no busy waiting) until the next deadline.
When it wakes to find a later deadline also due (a stall: the event loop or a ``send`` was
blocked for more than a period), the older deadlines are dropped and counted as *missed*, and
only the most recent due one is sent: at most one tick per period, never a catch-up burst.

**Mission clock.** All drones share one time base, the plan's ``t = (t_k - t_start) *
time_scale`` at each tick (``time_scale = 1`` in real flight; the sim-seconds-per-second of a
sped-up mock otherwise). ``t_start`` is set by :meth:`SetpointStream.start` when the fleet
starts. Each tick samples every drone at the same ``t`` (de Casteljau, eq. 11, on the
derivative control points, eq. 21): exactly what ``Trajectory.position / velocity /
acceleration`` give, including their hold outside the trajectory's time span.

**Phases.** Before ``start`` (and before the drone's first segment) a drone streams its start
hold: the first control point, zero velocity and acceleration. After its last segment it holds
its final position. :meth:`freeze` / :meth:`freeze_all` hold the last setpoint sent (zero
velocity and acceleration) for link loss or a fleet hold; ``freeze_all`` also pauses the
mission clock, so that :meth:`resume` continues the plan from where the fleet stopped.

**Clock segments.** The mission clock is piecewise linear in monotonic time: ``on_clock(wall,
mission, rate)`` is called (and :attr:`SetpointStream.clock_segments` extended) whenever it
(re)starts, stands still or runs on: from monotonic ``wall`` on, ``t = mission + rate * (now -
wall)`` (``rate`` 0 while it stands still), replacing whatever was said for ``wall`` and later.
A stall is reported once it is over, with its beginning in the past. :func:`mission_times`
evaluates such a list (a flight log's, for the report) exactly as :meth:`mission_time` does.
"""

from __future__ import annotations

import asyncio
import bisect
import inspect
import logging
import math
import time
from collections import deque
from collections.abc import Awaitable, Callable, Mapping, Sequence
from dataclasses import dataclass
from enum import StrEnum
from typing import Protocol

import numpy as np

from . import bezier
from .plan import Plan, Trajectory

__all__ = [
    "DEFAULT_RATE_HZ",
    "MAX_RATE_HZ",
    "Clock",
    "Percentiles",
    "Phase",
    "RealClock",
    "SendFn",
    "SetpointStream",
    "StreamStats",
    "mission_times",
]

log = logging.getLogger(__name__)

DEFAULT_RATE_HZ = 20.0
MAX_RATE_HZ = 100.0
MAX_LEAD = 2.0  # s: a setpoint lead beyond this is no lag compensation

SendFn = Callable[[str, float | None, np.ndarray, np.ndarray, np.ndarray], Awaitable[None] | None]
#: ``on_clock(wall, mission, rate)``: from monotonic ``wall`` on, mission time is
#: ``mission + rate * (now - wall)``
ClockFn = Callable[[float, float, float], None]


class Clock(Protocol):
    """A monotonic clock and a way to sleep on it (seconds)."""

    def monotonic(self) -> float: ...

    async def sleep(self, seconds: float) -> None: ...


class RealClock:
    """``time.monotonic`` (the clock asyncio's loop uses) and ``asyncio.sleep``."""

    def monotonic(self) -> float:
        return time.monotonic()

    async def sleep(self, seconds: float) -> None:
        await asyncio.sleep(seconds)


class Phase(StrEnum):
    """What a drone's setpoint is at the moment."""

    HOLD_START = "hold_start"  # mission not started or before its first segment
    PLAN = "plan"  # following the plan
    HOLD_END = "hold_end"  # past its last segment: holding the final position
    FROZEN = "frozen"  # freeze / freeze_all: holding the last setpoint sent


@dataclass(frozen=True)
class Percentiles:
    """p50 / p99 / max of a series of durations (seconds); NaN while empty."""

    p50: float
    p99: float
    max: float
    count: int


@dataclass(frozen=True)
class StreamStats:
    """A snapshot of :meth:`SetpointStream.stats`."""

    rate_hz: float  # configured rate
    ticks: int  # ticks sent
    missed: int  # deadlines dropped after a stall
    setpoints: dict[str, int]  # setpoints sent per drone
    errors: dict[str, int]  # send() calls that raised, per drone
    measured_rate_hz: dict[str, float]  # setpoints per drone over the last second
    lateness: Percentiles  # deadline -> first send() of the tick
    lateness_last: Percentiles  # deadline -> last send() of the tick returned


class _Series:
    """A ring buffer of the last ``size`` values, with an all-time maximum."""

    def __init__(self, size: int) -> None:
        self._buf = np.zeros(size)
        self._n = 0
        self._max = -math.inf

    def add(self, value: float) -> None:
        self._buf[self._n % self._buf.size] = value
        self._n += 1
        if value > self._max:
            self._max = value

    def summary(self) -> Percentiles:
        if self._n == 0:
            return Percentiles(math.nan, math.nan, math.nan, 0)
        values = self._buf[: min(self._n, self._buf.size)]
        p50, p99 = np.percentile(values, [50.0, 99.0])
        return Percentiles(float(p50), float(p99), float(self._max), self._n)


class _FleetSampler:
    """Samples many trajectories at once: ``Trajectory.sample`` semantics, one numpy call per
    degree and derivative order for the whole fleet."""

    def __init__(self, trajectories: Sequence[Trajectory]) -> None:
        self.n = len(trajectories)
        self.dims = trajectories[0].dims
        self.starts = [[s.t0 for s in tr.segments] for tr in trajectories]
        self.t_first = np.array([tr.t_start for tr in trajectories])
        self.t_last = np.array([tr.t_end for tr in trajectories])
        # per drone, per segment: (t0, duration, degree, (P, V, A) control points)
        self.segs = [
            [
                (
                    s.t0,
                    s.duration,
                    s.degree,
                    (s.control_points, s.derivative_points(1), s.derivative_points(2)),
                )
                for s in tr.segments
            ]
            for tr in trajectories
        ]
        self._key: tuple[int, ...] | None = None
        self._groups: list[tuple[np.ndarray, np.ndarray, np.ndarray, list[np.ndarray]]] = []

    def _regroup(self, idx: tuple[int, ...]) -> None:
        by_degree: dict[int, list[int]] = {}
        for i, k in enumerate(idx):
            by_degree.setdefault(self.segs[i][k][2], []).append(i)
        self._groups = []
        for rows in by_degree.values():
            segs = [self.segs[i][idx[i]] for i in rows]
            t0 = np.array([s[0] for s in segs])
            dur = np.array([s[1] for s in segs])
            cps = [np.stack([s[3][o] for s in segs]) for o in range(3)]
            self._groups.append((np.array(rows), t0, dur, cps))
        self._key = idx

    def sample(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Positions, velocities, accelerations ``(n, d)`` of every drone at plan time ``t``."""
        idx = tuple(
            max(bisect.bisect_right(st, t) - 1, 0) if len(st) > 1 else 0 for st in self.starts
        )
        if idx != self._key:
            self._regroup(idx)
        out = [np.empty((self.n, self.dims)) for _ in range(3)]
        for rows, t0, dur, cps in self._groups:
            tau = np.clip((t - t0) / dur, 0.0, 1.0)
            for o in range(3):
                out[o][rows] = bezier.evaluate(cps[o], tau)
        outside = (t < self.t_first) | (t > self.t_last)
        out[1][outside] = 0.0
        out[2][outside] = 0.0
        return out[0], out[1], out[2]


class SetpointStream:
    """Streams every drone's setpoints from ``plan`` at ``rate_hz`` through ``send``.

    ``send(drone_id, t_plan, position, velocity, acceleration)`` is called once per drone and
    tick, in ``drones`` order; ``t_plan`` is the tick's mission time (``None`` before
    :meth:`start`; negative before a scheduled start; held while the clock is paused), the
    vectors are fleet-frame numpy arrays of the plan's ``dims``. A ``send`` that raises is
    counted (``errors``) and logged; the other drones still get theirs.

    ``slip_on_stall``: when ticks are missed (the event loop was stalled), the mission clock
    stands still for the stall instead of jumping ahead: the next tick is one period of plan
    time after the last one sent, for every drone alike, so that nobody is sent racing after a
    plan that moved on without them. :meth:`mission_time` of an instant before or during a
    stall still gives the mission time of that instant.

    ``lead``: per drone, (horizontal, vertical) seconds of plan time by which its setpoints
    run ahead of the mission clock, so that a vehicle that follows its setpoints that late
    flies the plan on time (a lag compensation); the ``t_plan`` passed to ``send`` stays the
    mission time of the tick.

    ``on_clock(wall, mission, rate)``: told of every change of the mission clock (module
    docstring, *Clock segments*); an exception it raises is logged and otherwise ignored.
    """

    def __init__(
        self,
        plan: Plan,
        send: SendFn,
        *,
        rate_hz: float = DEFAULT_RATE_HZ,
        drones: Sequence[str] | None = None,
        time_scale: float = 1.0,
        clock: Clock | None = None,
        history: int = 65536,
        slip_on_stall: bool = False,
        lead: Mapping[str, tuple[float, float]] | None = None,
        on_clock: ClockFn | None = None,
    ) -> None:
        if not (math.isfinite(rate_hz) and 0.0 < rate_hz <= MAX_RATE_HZ):
            raise ValueError(f"rate_hz must be in (0, {MAX_RATE_HZ:g}], got {rate_hz}")
        if not (math.isfinite(time_scale) and time_scale > 0.0):
            raise ValueError(f"time_scale must be positive, got {time_scale}")
        ids = [tr.id for tr in plan.trajectories] if drones is None else [str(d) for d in drones]
        if not ids or len(set(ids)) != len(ids):
            raise ValueError(f"drones must be distinct and non-empty, got {ids}")
        self.plan = plan
        self.rate_hz = float(rate_hz)
        self.period = 1.0 / self.rate_hz
        self.time_scale = float(time_scale)
        self.drones: tuple[str, ...] = tuple(ids)
        self._send = send
        self._clock: Clock = clock if clock is not None else RealClock()
        trajectories = [plan.trajectory(d) for d in ids]  # KeyError for a drone not in it
        self._sampler = _FleetSampler(trajectories)
        self._index = {d: i for i, d in enumerate(ids)}
        self._lead = self._lead_groups(lead or {})
        self._max_lead = max((max(h, v) for h, v, _ in self._lead), default=0.0)
        self._sampled_until = -math.inf  # the latest plan time sampled (a switch must be later)
        self._t_first = {d: tr.t_start for d, tr in zip(ids, trajectories, strict=True)}
        self._t_last = {d: tr.t_end for d, tr in zip(ids, trajectories, strict=True)}
        self._start_hold = {
            d: tr.position(tr.t_start) for d, tr in zip(ids, trajectories, strict=True)
        }
        self.slip_on_stall = slip_on_stall
        self._slips: list[tuple[float, float]] = []  # (monotonic stall start, its length)
        self._on_clock = on_clock
        self._segments: list[tuple[float, float, float]] = []  # (wall, mission, rate)
        self._epoch: float | None = None
        self._k = 0  # next deadline index
        self._t_start: float | None = None
        self._paused_at: float | None = None  # mission time the clock is paused at
        self._resume_pending = False
        self._frozen: dict[str, np.ndarray] = {}
        self._muted: set[str] = set()  # sent nothing (a drone lost, left to its failsafe)
        self._last_pos: np.ndarray | None = None  # setpoints of the last tick, (n, d)
        self._last_t: float | None = None  # mission time of the last tick (None: not started)
        self._running = False
        self._stopping = False
        self._in_tick = False
        self._epoch_provisional = False  # set by start() before run(): moved onto now by run()
        self._ticks = 0
        self._missed = 0
        self._count = dict.fromkeys(ids, 0)
        self._errors = dict.fromkeys(ids, 0)
        self._recent: dict[str, deque[float]] = {d: deque() for d in ids}
        self._lateness = _Series(history)
        self._lateness_last = _Series(history)

    def _lead_groups(
        self, lead: Mapping[str, tuple[float, float]]
    ) -> list[tuple[float, float, np.ndarray]]:
        groups: dict[tuple[float, float], list[int]] = {}
        for d, (horizontal, vertical) in lead.items():
            if not all(math.isfinite(x) and 0.0 <= x <= MAX_LEAD for x in (horizontal, vertical)):
                raise ValueError(f"lead of {d} must be in [0, {MAX_LEAD:g}] s, got {lead[d]}")
            if horizontal or vertical:
                groups.setdefault((float(horizontal), float(vertical)), []).append(self._index[d])
        return [(h, v, np.array(rows)) for (h, v), rows in groups.items()]

    @property
    def max_lead(self) -> float:
        """The largest lag-compensation lead (plan s ahead a setpoint is sampled)."""
        return self._max_lead

    def switch(self, plan: Plan, t_switch: float) -> bool:
        """Stream ``plan`` from now on, provided no setpoint has been sampled at or after
        mission time ``t_switch`` yet (the leads included). For a plan that agrees with the
        current one before ``t_switch`` (a replan's joined plan) the switch then happens
        exactly there, continuous as the plans are. False: too late, nothing changed."""
        if self._sampled_until >= t_switch:
            return False
        trajectories = [plan.trajectory(d) for d in self.drones]
        self.plan = plan
        self._sampler = _FleetSampler(trajectories)
        self._t_first = {d: tr.t_start for d, tr in zip(self.drones, trajectories, strict=True)}
        self._t_last = {d: tr.t_end for d, tr in zip(self.drones, trajectories, strict=True)}
        return True

    def _sample(self, t: float | None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The plan at mission time ``t``, each drone's axes at ``t`` plus its lead."""
        if t is None:
            return self._sampler.sample(-math.inf)
        self._sampled_until = max(self._sampled_until, t + self._max_lead)
        pos, vel, acc = self._sampler.sample(t)
        vertical = self._sampler.dims == 3
        for horizontal_lead, vertical_lead, rows in self._lead:
            for lead, cols in ((horizontal_lead, slice(0, 2)), (vertical_lead, slice(2, 3))):
                if lead == 0.0 or (cols.start == 2 and not vertical):
                    continue
                p, v, a = self._sampler.sample(t + lead)
                pos[rows, cols] = p[rows, cols]
                vel[rows, cols] = v[rows, cols]
                acc[rows, cols] = a[rows, cols]
        return pos, vel, acc

    # -- mission clock -----------------------------------------------------------------------
    @property
    def t_start(self) -> float | None:
        """Monotonic time of plan ``t = 0`` (``None`` until :meth:`start`)."""
        return self._t_start

    @property
    def started(self) -> bool:
        return self._t_start is not None

    @property
    def paused(self) -> bool:
        """The mission clock is paused (:meth:`freeze_all` until :meth:`resume`)."""
        return self._paused_at is not None

    def start(self, at: float | None = None) -> float:
        """Start the mission clock: plan ``t = 0`` at monotonic ``at``; returns ``t_start``.

        Without ``at``: the next deadline (so that ``t = 0`` is sent exactly), or now when
        :meth:`run` has not begun (its deadlines are then ``t_start + k / rate``).
        """
        if self._t_start is not None:
            raise RuntimeError("the mission clock has already started")
        if self._frozen:
            raise RuntimeError(f"{sorted(self._frozen)} frozen: resume() before start()")
        if at is None:
            now = self._clock.monotonic()
            if self._epoch is None:
                self._epoch = at = now
                self._epoch_provisional = True
            else:
                # the next deadline not yet sampled (the tick being sent has been)
                k = self._k + 1 if self._in_tick else self._k
                k = max(k, math.ceil((now - self._epoch) * self.rate_hz))
                at = self._deadline(k)
                if at < now:
                    at = self._deadline(k + 1)
        self._t_start = float(at)
        self._clock_changed(self._t_start, 0.0, self.time_scale)
        return self._t_start

    def mission_time(self, now: float | None = None) -> float | None:
        """Plan time at monotonic ``now`` (default: the clock's now); ``None`` before start."""
        if self._t_start is None:
            return None
        if self._paused_at is not None:
            return self._paused_at
        if now is None:
            now = self._clock.monotonic()
        t0 = self._t_start
        for begin, length in reversed(self._slips):
            if now >= begin + length:
                break  # this slip and every older one happened before ``now``
            t0 -= length
            now = min(now, begin)  # during a stall the clock stood still
        return (now - t0) * self.time_scale

    @property
    def finished(self) -> bool:
        """Every drone is past its last segment (holding its final position)."""
        t = self._last_t
        return t is not None and all(t > self._t_last[d] for d in self.drones)

    def phase(self, drone_id: str) -> Phase:
        """The drone's current :class:`Phase` (as of the last tick)."""
        if drone_id in self._frozen:
            return Phase.FROZEN
        t = self._last_t
        if t is None or t < self._t_first[drone_id]:
            return Phase.HOLD_START
        return Phase.HOLD_END if t > self._t_last[drone_id] else Phase.PLAN

    # -- freeze / resume ---------------------------------------------------------------------
    @property
    def frozen(self) -> frozenset[str]:
        return frozenset(self._frozen)

    @property
    def muted(self) -> frozenset[str]:
        return frozenset(self._muted)

    def mute(self, drone_id: str, muted: bool = True) -> None:
        """Send this drone nothing from the next tick on (``muted``), or again (False); the
        others and the clock are not affected."""
        if drone_id not in self._index:
            raise KeyError(f"no drone {drone_id!r} in the stream")
        if muted:
            self._muted.add(drone_id)
        else:
            self._muted.discard(drone_id)

    def freeze(self, drone_id: str) -> None:
        """Hold this drone at its last setpoint (zero velocity, acceleration); the clock runs."""
        if drone_id not in self._index:
            raise KeyError(f"no drone {drone_id!r} in the stream")
        if drone_id not in self._frozen:
            if self._last_pos is None:
                pos = self._start_hold[drone_id]
            else:
                pos = self._last_pos[self._index[drone_id]]
            self._frozen[drone_id] = np.array(pos, dtype=float)

    def freeze_all(self) -> None:
        """Hold every drone at its last setpoint and pause the mission clock."""
        for d in self.drones:
            self.freeze(d)
        if self._t_start is not None and self._paused_at is None:
            t = self._last_t if self._last_t is not None else self.mission_time()
            self._paused_at = t
            if t is not None:
                self._clock_changed(self._clock.monotonic(), t, 0.0)
        self._resume_pending = False

    def resume(self) -> dict[str, float]:
        """Unfreeze every drone; a paused clock continues from where it stopped.

        Returns, per resumed drone, how far (m) its next setpoint is from the held one: about
        one tick of motion after :meth:`freeze_all`, but after a single :meth:`freeze` the
        clock ran on and the drone would jump to where the plan is now (replan instead).
        """
        t_next: float | None
        if self._paused_at is not None:
            t_next = self._paused_at + self.period * self.time_scale
        elif self._epoch is None:
            t_next = self.mission_time()
        else:
            t_next = self._tick_time(self._deadline(self._k + 1 if self._in_tick else self._k))
        pos = self._sampler.sample(-math.inf if t_next is None else t_next)[0]
        jumps = {
            d: float(np.linalg.norm(pos[self._index[d]] - held)) for d, held in self._frozen.items()
        }
        self._frozen.clear()
        if self._paused_at is not None:
            self._resume_pending = True
        return jumps

    # -- statistics --------------------------------------------------------------------------
    @property
    def slipped(self) -> float:
        """Wall seconds the mission clock stood still for stalls (``slip_on_stall``)."""
        return sum(length for _, length in self._slips)

    @property
    def clock_segments(self) -> list[tuple[float, float, float]]:
        """Every (wall, mission, rate) told to ``on_clock`` so far, in that order."""
        return list(self._segments)

    def _clock_changed(self, wall: float, mission: float, rate: float) -> None:
        """Record a clock segment and tell ``on_clock`` (whose failure must not stop us)."""
        seg = (float(wall), float(mission), float(rate))
        self._segments.append(seg)
        if self._on_clock is not None:
            try:
                self._on_clock(*seg)
            except Exception as exc:
                log.warning("on_clock%r failed: %r", seg, exc)

    def measured_rates(self) -> dict[str, float]:
        """Setpoints per drone over the last second (cheap: for a live display)."""
        now = self._clock.monotonic()
        rates = {}
        for d, q in self._recent.items():
            while q and q[0] <= now - 1.0:
                q.popleft()
            rates[d] = float(len(q))
        return rates

    def stats(self) -> StreamStats:
        """Counts, rates and lateness percentiles (percentiles over the whole history)."""
        rates = self.measured_rates()
        return StreamStats(
            rate_hz=self.rate_hz,
            ticks=self._ticks,
            missed=self._missed,
            setpoints=dict(self._count),
            errors=dict(self._errors),
            measured_rate_hz=rates,
            lateness=self._lateness.summary(),
            lateness_last=self._lateness_last.summary(),
        )

    # -- scheduler ---------------------------------------------------------------------------
    def stop(self) -> None:
        """Ask :meth:`run` to return (before its next tick, at most one period later)."""
        self._stopping = True

    def _deadline(self, k: int) -> float:
        assert self._epoch is not None
        return self._epoch + k / self.rate_hz

    def _tick_time(self, deadline: float) -> float | None:
        if self._t_start is None:
            return None
        if self._paused_at is not None:
            return self._paused_at
        return (deadline - self._t_start) * self.time_scale

    async def run(self, until: float | None = None) -> None:
        """Stream until :meth:`stop` (or monotonic ``until``); may be cancelled."""
        if self._running:
            raise RuntimeError("this stream is already running")
        self._running = True
        self._stopping = False
        clock = self._clock
        try:
            now = clock.monotonic()
            if self._epoch is None:
                self._epoch = now
            elif self._epoch_provisional:  # keep t_start on the grid: begin at the last due point
                self._epoch += max(0, math.floor((now - self._epoch) * self.rate_hz)) / self.rate_hz
            self._epoch_provisional = False
            while not self._stopping:
                deadline = self._deadline(self._k)
                if until is not None and deadline >= until:
                    break
                now = clock.monotonic()
                if now < deadline:
                    await clock.sleep(deadline - now)
                    continue
                # the most recent due deadline: drop (count) older ones instead of bursting
                j = max(self._k, math.floor((now - self._epoch) * self.rate_hz))
                while j > self._k and self._deadline(j) > now:
                    j -= 1
                if j > self._k:
                    self._missed += j - self._k
                    if self.slip_on_stall and self._t_start is not None and not self.paused:
                        begin, length = self._deadline(self._k), (j - self._k) * self.period
                        held = (begin - self._t_start) * self.time_scale
                        self._t_start += length
                        self._slips.append((begin, length))
                        self._clock_changed(begin, held, 0.0)
                        self._clock_changed(begin + length, held, self.time_scale)
                    self._k = j
                    deadline = self._deadline(j)
                    if until is not None and deadline >= until:
                        break
                self._in_tick = True
                try:
                    await self._tick(deadline)
                finally:
                    self._in_tick = False
                self._k += 1
        finally:
            self._running = False

    async def _tick(self, deadline: float) -> None:
        clock = self._clock
        if self._resume_pending:
            assert self._paused_at is not None and self._t_start is not None
            # the first tick after the pause is one period of plan time after the held one
            self._t_start = deadline - self._paused_at / self.time_scale - self.period
            self._paused_at = None
            self._resume_pending = False
            self._clock_changed(deadline, (deadline - self._t_start) * self.time_scale,
                                self.time_scale)  # fmt: skip
        t = self._tick_time(deadline)
        pos, vel, acc = self._sample(t)
        for d, held in self._frozen.items():
            i = self._index[d]
            pos[i] = held
            vel[i] = 0.0
            acc[i] = 0.0
        self._last_t = t
        self._last_pos = pos.copy()  # what freeze() holds from now on, even during this tick
        self._lateness.add(clock.monotonic() - deadline)
        for i, d in enumerate(self.drones):
            if d in self._muted:
                continue
            try:
                res = self._send(d, t, pos[i], vel[i], acc[i])
                if inspect.isawaitable(res):
                    await res
            except Exception as exc:  # one drone's failure must not stop the fleet's stream
                self._errors[d] += 1
                n = self._errors[d]
                if n == 1 or n % 1000 == 0:
                    log.warning("setpoint send to %s failed (%d times): %r", d, n, exc)
                continue
            self._count[d] += 1
            now = clock.monotonic()
            q = self._recent[d]
            q.append(now)
            while q[0] <= now - 1.0:
                q.popleft()
        self._lateness_last.add(clock.monotonic() - deadline)
        self._ticks += 1


def mission_times(
    segments: Sequence[tuple[float, float, float]], wall: np.ndarray | Sequence[float] | float
) -> np.ndarray:
    """Mission time at each ``wall`` time from clock segments ``(wall, mission, rate)`` in the
    order they were told (each replaces the ones before for its ``wall`` and later; module
    docstring); before the second, the first one's line (extended back before its ``wall``).
    ``ValueError`` without segments."""
    starts: list[float] = []  # from when each kept segment holds (the first: always before)
    kept: list[tuple[float, float, float]] = []
    for seg in segments:
        while len(kept) > 1 and starts[-1] >= seg[0]:
            starts.pop()
            kept.pop()
        starts.append(-math.inf if not kept else float(seg[0]))
        kept.append((float(seg[0]), float(seg[1]), float(seg[2])))
    if not kept:
        raise ValueError("no clock segments")
    w0, m0, r0 = (np.array(x) for x in zip(*kept, strict=True))
    t = np.asarray(wall, dtype=float)
    i = np.searchsorted(np.array(starts), t, side="right") - 1
    return m0[i] + r0[i] * (t - w0[i])
