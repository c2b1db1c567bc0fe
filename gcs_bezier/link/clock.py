"""The vehicle's boot clock (``time_boot_ms`` of its messages) on the local monotonic clock.

A measurement is worth comparing with a setpoint only at the instant the vehicle took it, not
when the ground got round to reading it: network delay and a busy event loop can make a
LOCAL_POSITION_NED hundreds of milliseconds old by the time it is handled, and a drone flying
at 3 m/s would then look a metre off its plan when it is not.

The model is ``local = boot / rate + offset``. The offset is estimated as the minimum, over all
samples, of ``received - boot / rate``: every sample arrives late by some latency >= 0, so the
least delayed one is the best estimate (the same idea as NTP's minimum filter). The estimate
may rise by ``drift`` seconds per second so that a slow crystal on either side cannot pin it
to an old minimum; a boot clock that goes back by more than ``reboot_jump`` means the vehicle
rebooted, and the estimate starts again.

**Rate.** The rate starts at the nominal one (1 for a real vehicle, a sped-up simulator's speed
factor), but a SITL under load runs its clock at 0.95-0.98 of that: 1.5 s of error a minute.
So the rate is fitted online from a sliding window (``fit_window`` local seconds) of the least
delayed sample of each ``fit_bin`` seconds: the *lower envelope* of the (boot, received) points
(the line below every point that minimises the summed delays, i.e. the lower convex hull edge
over the mean boot time: the minimum-latency line fit of NTP clock discipline and of Moon,
Skelly & Towsley, "Estimation and removal of clock skew from network delay measurements",
1999). The nominal rate is kept while it misplaces the window's ends by less than the drift
allowance plus ``rate_slack``, so that a steady clock is left exactly as it was; once the fit
is taken it follows the clock (the rate survives a reboot, the window does not). A ground
reading a growing backlog sees every message later than the last, as if the clock ran slow:
TIMESYNC tells the two apart, since a fit that has the vehicle answer a request before it was
sent is no clock's; such a fit is refused.

The minimum filter cannot see a constant one-way delay. TIMESYNC round trips can: the vehicle
read its clock somewhere between our request and its reply, so the midpoint of the shortest
recent round trip places it without the delay (exact when the two directions are equally slow;
never off by more than half the round trip). When there are such exchanges, they set the
offset, bounded by the minimum filter (no message arrives before it was sent).
"""

from __future__ import annotations

import math
from collections import deque

import numpy as np

__all__ = ["BootClock", "boot_clock_offset", "combined_offset", "lower_envelope"]

SYNC_SLACK = 0.005  # s the two estimates may disagree by beyond a round trip (clock jitter)
#: the rates a vehicle's clock may run at, as a share of nominal: a SITL under load runs
#: slow (0.95-0.98 recorded), no clock runs fast. A ground draining a backlog of messages
#: looks like a fast clock to the lower envelope (5.0-5.5 fitted for a clock at 4 with 16
#: drones sped up 4x on one loop): such a fit is refused.
RATE_BOUNDS = (0.85, 1.002)
RATE_SLACK = 0.005  # s the nominal rate may misplace a fit window's ends by, beyond the drift
CHANGE_SPAN = 2.0  # s of newest samples that, all above the fitted line, show a rate change


def lower_envelope(x: np.ndarray, y: np.ndarray) -> tuple[float, float] | None:
    """Slope and intercept of the line ``y = a x + c`` below every point that minimises the
    summed residuals: the lower convex hull edge over the mean of ``x`` (a linear program
    whose optimum is that hull edge; Moon et al. 1999). ``x`` ascending. None for fewer than
    two distinct ``x``."""
    x = np.asarray(x, dtype=float)
    y = np.asarray(y, dtype=float)
    if len(x) < 2 or not x[-1] > x[0]:
        return None
    hull: list[int] = []  # Andrew's monotone chain, lower part
    xs, ys = x.tolist(), y.tolist()  # Python floats: the same doubles, without numpy scalars
    for i in range(len(xs)):
        while len(hull) >= 2:
            j, k = hull[-2], hull[-1]
            if (xs[k] - xs[j]) * (ys[i] - ys[j]) - (ys[k] - ys[j]) * (xs[i] - xs[j]) > 0:
                break  # a left turn: k stays on the lower hull
            hull.pop()
        hull.append(i)
    hx, hy = x[hull], y[hull]
    e = int(np.clip(np.searchsorted(hx, float(np.mean(x)), side="right") - 1, 0, len(hx) - 2))
    if not hx[e + 1] > hx[e]:
        return None
    a = float((hy[e + 1] - hy[e]) / (hx[e + 1] - hx[e]))
    return a, float(hy[e] - a * hx[e])


class BootClock:
    """Min-filter estimate of ``local = boot / rate + offset`` from (boot, received) pairs,
    the rate fitted online (module docstring).

    ``rate`` (the argument) is the nominal vehicle seconds per local second (1 for a real
    vehicle; a sped-up simulator's speed factor); the attribute ``rate`` is the estimate in
    use, ``nominal_rate`` the argument, ``rate_fitted`` whether the fit has replaced it. Times
    are seconds; ``boot`` is the vehicle's, ``received`` local monotonic. ``fit_window`` None:
    the rate stays nominal.
    """

    def __init__(
        self,
        rate: float = 1.0,
        drift: float = 1e-4,
        reboot_jump: float = 1.0,
        sync_window: float = 30.0,
        *,
        fit_window: float | None = 60.0,
        fit_bin: float = 0.5,
        fit_min_span: float = 3.0,
        rate_slack: float = RATE_SLACK,
    ) -> None:
        if not (rate > 0 and math.isfinite(rate)):
            raise ValueError(f"clock rate must be > 0, got {rate}")
        self.nominal_rate = rate
        self.rate = rate
        self.rate_fitted = False
        self.drift = drift
        self.reboot_jump = reboot_jump
        self.offset: float | None = None  # the minimum filter's
        self.samples = 0
        self.sync_window = sync_window
        self.fit_window = fit_window
        self.fit_bin = fit_bin
        self.fit_min_span = fit_min_span
        self.rate_slack = rate_slack
        # (received, rtt, boot, midpoint): the offset is worked out with the rate of the moment
        self._exchanges: deque[tuple[float, float, float, float]] = deque()
        self._shortest: tuple[float, float, float, float] | None = None  # of _exchanges
        self._bins: deque[tuple[float, float]] = deque()  # least delayed (boot, received)
        self._bin_key: int | None = None
        self._last_boot: float | None = None
        self._last_received = 0.0

    def observe(self, boot: float, received: float) -> None:
        """One message: the vehicle's ``boot`` time and the local time it was ``received``."""
        if self._last_boot is not None and boot < self._last_boot - self.reboot_jump:
            self._restart()  # rebooted: its old clock says nothing about the new one
        sample = received - boot / self.rate
        if self.offset is None:
            self.offset = sample
        else:
            aged = self.offset + self.drift * max(0.0, received - self._last_received)
            self.offset = min(sample, aged)
        self._last_boot = boot
        self._last_received = received
        self.samples += 1
        if self.fit_window is not None:
            self._add_to_window(boot, received)

    def _restart(self) -> None:
        """After a reboot: no offset, no exchanges, an empty fit window (the rate is kept: the
        same computer runs the new boot as slowly as the old)."""
        self.offset = None
        self._exchanges.clear()
        self._shortest = None
        self._bins.clear()
        self._bin_key = None

    def _add_to_window(self, boot: float, received: float) -> None:
        """Keep the least delayed sample of each ``fit_bin``; refit when a bin closes."""
        key = math.floor(received / self.fit_bin)
        if key == self._bin_key:
            b, r = self._bins[-1]
            if received - boot / self.rate < r - b / self.rate:
                self._bins[-1] = (boot, received)
            return
        self._bin_key = key
        self._refit()  # over the closed bins
        self._bins.append((boot, received))
        assert self.fit_window is not None
        while self._bins[0][1] < received - self.fit_window:
            self._bins.popleft()

    def _refit(self) -> None:
        """Lower-envelope fit of the window (at least ``fit_min_span`` s of it, or the
        ``CHANGE_SPAN`` since a rate change or reboot once fitted); the nominal rate is left
        while it misplaces the window by less than the drift allowance and ``rate_slack``."""
        if len(self._bins) < 3:
            return
        win = np.array(self._bins)
        span = win[-1, 1] - win[0, 1]
        if span < (CHANGE_SPAN if self.rate_fitted else self.fit_min_span):
            return
        fit = self._fit(win)
        if fit is None:
            return
        a, c = fit
        if not RATE_BOUNDS[0] <= 1.0 / (a * self.nominal_rate) <= RATE_BOUNDS[1]:
            return  # a draining backlog of messages, not the vehicle's clock
        if not self._after_requests(a, c):
            return  # a growing backlog of messages, not the vehicle's clock
        if not self.rate_fitted:
            misplaced = abs(a - 1.0 / self.nominal_rate) * (win[-1, 0] - win[0, 0])
            if misplaced <= self.drift * span + self.rate_slack:
                return
            self.rate_fitted = True
        self.rate = 1.0 / a
        self.offset = c  # the minimum over the window on the fitted line

    def _after_requests(self, a: float, c: float) -> bool:
        """Whether the line ``local = a boot + c`` has the vehicle read its clock for each
        recent TIMESYNC reply no earlier than the request was sent (less ``SYNC_SLACK``). A
        ground reading a growing backlog receives every message later than the last: the lower
        envelope takes that for a slow clock (0.86 fitted for a clock at exactly 1 on a ground
        falling 0.4 s behind), and places the newest positions that much too late. The
        requests went out on time, so such a line puts the older replies before them."""
        return all(a * b + c >= r - rtt - SYNC_SLACK for r, rtt, b, _ in self._exchanges)

    def _fit(self, win: np.ndarray) -> tuple[float, float] | None:
        """The window's lower envelope; when its newest samples all lie above it by more than
        ``rate_slack`` the rate has changed: the window is cut to the samples since then."""
        b, r = win[:, 0], win[:, 1]
        fit = lower_envelope(b, r)
        if fit is None or not fit[0] > 0:
            return None
        resid = r - (fit[0] * b + fit[1])
        recent = r >= r[-1] - CHANGE_SPAN
        if not self.rate_fitted or resid[recent].min() <= self.rate_slack:
            return fit
        close = np.flatnonzero(resid <= 0.5 * self.rate_slack)
        start = int(close[-1]) + 1 if len(close) else 0
        for _ in range(start):
            self._bins.popleft()
        fit = lower_envelope(b[start:], r[start:])
        return fit if fit is not None and fit[0] > 0 else None

    def observe_exchange(self, boot: float, sent: float, received: float) -> None:
        """A TIMESYNC round trip: request ``sent`` and reply ``received`` (local), the reply
        carrying the vehicle's clock ``boot``."""
        rtt = received - sent
        if rtt < 0:
            return
        if self._last_boot is not None and boot < self._last_boot - self.reboot_jump:
            return  # from before a reboot the other messages have already shown
        new = (received, rtt, boot, 0.5 * (sent + received))
        self._exchanges.append(new)
        if self._shortest is not None and rtt < self._shortest[1]:
            self._shortest = new
        while self._exchanges and self._exchanges[0][0] < received - self.sync_window:
            if self._exchanges.popleft() is self._shortest:
                self._shortest = None

    def _best(self) -> tuple[float, float] | tuple[None, None]:
        """(round trip, offset) of the shortest exchange of the last ``sync_window`` s."""
        if not self._exchanges:
            return None, None
        if self._shortest is None:  # every position asks: the minimum is kept, not redone
            self._shortest = min(self._exchanges, key=lambda e: e[1])
        _, rtt, boot, mid = self._shortest
        return rtt, mid - boot / self.rate

    @property
    def sync_offset(self) -> float | None:
        """The offset from the shortest round trip of the last ``sync_window`` s, if any."""
        return self._best()[1]

    @property
    def best_rtt(self) -> float | None:
        """The shortest recent TIMESYNC round trip (s), if any."""
        return self._best()[0]

    def local_time(self, boot: float) -> float | None:
        """Local monotonic time at which the vehicle's clock read ``boot`` (None if unknown)."""
        if self.offset is None:
            return None
        rtt, sync = self._best()
        return boot / self.rate + combined_offset(self.offset, sync, rtt)


def combined_offset(offset: float, sync: float | None, rtt: float | None) -> float:
    """The minimum filter's ``offset`` corrected by a TIMESYNC ``sync`` offset (its round trip
    ``rtt``): no message arrives before it was sent (so at most ``offset``), and the one-way
    delay the minimum filter kept is less than a round trip; a TIMESYNC estimate far below is
    on another clock than the boot time the other messages carry, and is ignored."""
    if sync is not None and rtt is not None and offset - sync <= rtt + SYNC_SLACK:
        return min(offset, sync)
    return offset


def boot_clock_offset(
    boot: np.ndarray,
    received: np.ndarray,
    rate: float = 1.0,
    exchanges: np.ndarray | None = None,
) -> float:
    """Offline offset with ``local = boot / rate + offset`` from a whole log: the minimum filter
    of the module docstring over every sample, corrected by the shortest TIMESYNC round trip
    among ``exchanges`` (rows of vehicle boot time, request sent, reply received) if any. The
    rate is given, not fitted (a flight report replays :class:`BootClock` instead, which fits
    it as the live service did)."""
    boot = np.asarray(boot, dtype=float)
    received = np.asarray(received, dtype=float)
    if len(boot) == 0:
        raise ValueError("no samples")
    offset = float(np.min(received - boot / rate))
    if exchanges is None or len(exchanges) == 0:
        return offset
    ex = np.asarray(exchanges, dtype=float).reshape(-1, 3)
    rtt = ex[:, 2] - ex[:, 1]
    ok = rtt >= 0
    if not ok.any():
        return offset
    i = int(np.argmin(np.where(ok, rtt, np.inf)))
    sync = 0.5 * (ex[i, 1] + ex[i, 2]) - ex[i, 0] / rate
    return combined_offset(offset, sync, float(rtt[i]))
