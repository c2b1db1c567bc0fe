"""The vehicle boot clock's rate fitted online (lower envelope): synthetic samples of a slow
simulator, a rate change, a reboot, a steady clock left alone; and over loopback a mock
vehicle whose clock runs at 0.96 of its sim time, placed by ``position_measured``."""

from __future__ import annotations

import asyncio
from typing import Any

import numpy as np
import pytest

from gcs_bezier.link import DroneLink
from gcs_bezier.link.clock import BootClock, lower_envelope
from sitl_mock import MockFleet, free_port_block

OFFSET = 1234.5  # local monotonic time of the vehicle's boot
FAST = dict(estimate_delay=0.2, spool_up=0.2, model="ideal")


def _latencies(n: int, seed: int) -> np.ndarray:
    """One-way delays: 2 ms plus an exponential 5 ms, one message in 20 held 0.3 s."""
    rng = np.random.default_rng(seed)
    return 0.002 + rng.exponential(0.005, n) + (rng.random(n) < 0.05) * 0.3


def _feed(clock: BootClock, local: np.ndarray, boot: np.ndarray, seed: int = 1) -> np.ndarray:
    """Observe every (boot, received) pair; each sample's mapping error (s) once received."""
    lat = _latencies(len(local), seed)
    err = np.empty(len(local))
    for i, (t, b, d) in enumerate(zip(local, boot, lat, strict=True)):
        clock.observe(b, OFFSET + t + d)
        err[i] = clock.local_time(b) - (OFFSET + t)
    return err


@pytest.mark.parametrize("nominal", [1.0, 5.0])
def test_a_slow_simulator_clock_is_fitted_where_a_fixed_rate_is_seconds_off(
    nominal: float,
) -> None:
    """Vehicle clock at 0.95 of the nominal rate, 50 Hz for 60 s: the rate to 0.2 %, each
    sample placed within 20 ms once 5 s of samples are in; the fixed rate: ~3 s off."""
    true = 0.95 * nominal
    local = np.arange(0.0, 60.0, 0.02)
    fitted, fixed = BootClock(nominal), BootClock(nominal, fit_window=None)
    err = _feed(fitted, local, local * true)
    stuck = _feed(fixed, local, local * true)
    assert fitted.rate_fitted and fitted.nominal_rate == nominal
    assert fitted.rate == pytest.approx(true, rel=2e-3)
    assert np.abs(err[local > 5.0]).max() < 0.020
    assert abs(err[-1]) < 0.020
    assert fixed.rate == nominal and stuck[-1] == pytest.approx(-0.05 * 60.0, abs=0.1)


def test_the_fit_follows_a_change_of_rate() -> None:
    """The load grows after 60 s: 0.97 -> 0.95. The window is cut to the samples since the
    change, so the error stays a few tens of ms and then goes back to the latency floor."""
    local = np.arange(0.0, 120.0, 0.02)
    boot = np.where(local < 60.0, 0.97 * local, 0.97 * 60.0 + 0.95 * (local - 60.0))
    clock = BootClock(1.0)
    err = _feed(clock, local, boot, seed=3)
    assert np.abs(err[(local > 5.0) & (local < 60.0)]).max() < 0.005
    assert np.abs(err[local >= 60.0]).max() < 0.050
    assert np.abs(err[local > 75.0]).max() < 0.005
    assert clock.rate == pytest.approx(0.95, rel=1e-4)


def test_a_reboot_restarts_the_offset_and_the_window_and_keeps_the_rate() -> None:
    local = np.arange(0.0, 30.0, 0.02)
    clock = BootClock(1.0)
    _feed(clock, local, 0.95 * local)
    rate = clock.rate
    # rebooted 10 s later: its clock starts again from 0, at the same (slow) rate
    again = 40.0 + np.arange(0.0, 20.0, 0.02)
    clock.observe(0.0, OFFSET + 40.0 + 0.002)
    assert clock.offset == pytest.approx(OFFSET + 40.002) and clock.rate == rate
    assert clock.local_time(0.0) == pytest.approx(OFFSET + 40.002)
    err = _feed(clock, again, 0.95 * (again - 40.0), seed=5)
    assert np.abs(err).max() < 0.020
    assert clock.rate == pytest.approx(0.95, rel=2e-3)


def test_a_steady_clock_keeps_the_nominal_rate_and_the_min_filter() -> None:
    """Within the drift allowance the rate is not touched: the offsets are the plain minimum
    filter's, bit for bit."""
    local = np.arange(0.0, 90.0, 0.02)
    plain, clock = BootClock(2.0, fit_window=None), BootClock(2.0)
    a = _feed(plain, local, local * 2.0 * (1 + 2e-5))  # a 20 ppm crystal
    b = _feed(clock, local, local * 2.0 * (1 + 2e-5))
    assert not clock.rate_fitted and clock.rate == 2.0
    np.testing.assert_array_equal(a, b)


def test_lower_envelope_is_the_linear_programs_optimum() -> None:
    """Its definition: the line under every point that minimises the summed residuals, i.e.
    maximises ``a sum(x) + c n`` subject to ``a x_i + c <= y_i`` (scipy's ``linprog``)."""
    from scipy.optimize import linprog

    rng = np.random.default_rng(5)
    for n in (3, 17, 120):
        x = np.sort(rng.uniform(0.0, 60.0, n))
        y = 0.97 * x + rng.exponential(0.02, n)
        a, c = lower_envelope(x, y)
        lp = linprog(
            [-x.sum(), -float(n)],
            A_ub=np.stack([x, np.ones(n)], 1),
            b_ub=y,
            bounds=[(None, None)] * 2,
        )
        assert lp.success
        assert a * x.sum() + c * n == pytest.approx(-lp.fun, rel=1e-9, abs=1e-9)
        assert np.all(y - (a * x + c) >= -1e-9)


def test_lower_envelope_is_the_line_under_every_point() -> None:
    rng = np.random.default_rng(7)
    x = np.sort(rng.uniform(0.0, 100.0, 400))
    y = 3.0 + 1.05 * x + rng.exponential(0.01, 400)
    a, c = lower_envelope(x, y)
    assert a == pytest.approx(1.05, rel=1e-4) and c == pytest.approx(3.0, abs=2e-3)
    assert np.all(y - (a * x + c) >= -1e-9)
    assert lower_envelope(x[:1], y[:1]) is None
    assert lower_envelope(np.array([1.0, 1.0]), np.array([2.0, 3.0])) is None


# -- over loopback -------------------------------------------------------------------------


def test_position_measured_of_a_mock_whose_clock_runs_at_096() -> None:
    """A mock vehicle (speed factor 5) whose boot clock runs at 0.96 of its sim time, as a
    loaded SITL does: each LOCAL_POSITION_NED is placed within 25 ms of the instant its
    physics step was due (the mock's schedule, on the local monotonic clock), once the fit has
    3 s; a fixed rate would be off by 4 % of the time elapsed. Not the instant the mock made
    the message: a physics step run late to catch up is the state of its due instant."""
    speed, wall, rate = 5.0, 7.0, 0.96
    placed: list[tuple[int, float, float]] = []  # (time_boot_ms, position_measured, received)

    async def main() -> MockFleet:
        port = free_port_block(1)
        fleet = MockFleet(1, base_port=port, speed_factor=speed, clock_rate=rate, **FAST)
        async with fleet:
            async with DroneLink(f"udpin://127.0.0.1:{port}", clock_rate=speed) as link:
                st = link.state

                def on_message(m: Any) -> None:
                    if m.get_type() == "LOCAL_POSITION_NED":
                        placed.append((m.time_boot_ms, st.position_measured, st.position_time))

                link.conn.add_handler(on_message)  # after the link's own: its state is updated
                await asyncio.sleep(wall)
                assert st.boot_clock.rate_fitted
                assert st.boot_clock.rate == pytest.approx(rate * speed, rel=2e-3)
        return fleet

    fleet = asyncio.run(asyncio.wait_for(main(), wall + 15.0))
    boot, measured, received = np.array(placed).T
    sim = boot / 1000.0 / rate + fleet.vehicles[0].boot_time  # the vehicle's clock reading
    truth = fleet.wall_time(sim)
    late = truth > truth[0] + 4.0
    assert late.sum() > 100
    err = measured - truth
    assert np.abs(err[late]).max() < 0.025
    fixed = received[0] + (boot - boot[0]) / 1000.0 / speed  # the fixed rate, first sample
    assert (truth - fixed)[-1] > 0.04 * (truth[-1] - truth[0]) * 0.8


def test_a_draining_backlog_is_not_taken_for_a_fast_clock() -> None:
    """A ground that catches up on a backlog (read 3 s late, then less by 0.1 s per second)
    looks to the lower envelope like a clock 11 % fast; no clock runs fast, so the fit is
    refused and the nominal rate kept."""
    clock = BootClock(4.0)
    local = np.arange(0.0, 30.0, 0.02)
    for t in local:
        clock.observe(4.0 * t, OFFSET + t + 0.002 + 3.0 - 0.1 * t)
    assert clock.rate == 4.0 and not clock.rate_fitted


def _fly_with_exchanges(
    clock: BootClock, rate: float, backlog: Any, exchanges: bool, since: float = 0.0
) -> float:
    """30 s of positions at 50 Hz from a vehicle whose clock runs at ``rate`` of local time,
    read ``backlog(t)`` s late by the ground, with a TIMESYNC request every second (answered
    at once, the reply read as late as the positions): the worst mapping error (s) from
    ``since`` on."""
    worst = 0.0
    for i in range(1500):
        t = 0.02 * i
        if exchanges and i % 50 == 0:
            clock.observe_exchange(rate * (t + 0.002), OFFSET + t, OFFSET + t + 0.004 + backlog(t))
        clock.observe(rate * t, OFFSET + t + 0.002 + backlog(t))
        if t >= since:
            worst = max(worst, abs(clock.local_time(rate * t) - (OFFSET + t)))
    return worst


def test_a_growing_backlog_is_not_taken_for_a_slow_clock() -> None:
    """A ground that falls behind (read 0.4 s later over 10 s, as a saturated one did) sees
    every position later than the last: to the lower envelope alone, a clock 2 % slow, and the
    newest positions placed 0.4 s too late. TIMESYNC tells: that line has the vehicle answer
    the earlier requests before they were sent, so the fit is refused."""

    def backlog(t: float) -> float:
        return 0.4 * min(max((t - 10.0) / 10.0, 0.0), 1.0)

    blind = BootClock(1.0)
    assert _fly_with_exchanges(blind, 1.0, backlog, exchanges=False) > 0.3
    assert blind.rate_fitted and blind.rate < 0.99
    clock = BootClock(1.0)
    assert _fly_with_exchanges(clock, 1.0, backlog, exchanges=True) < 0.005
    assert clock.rate == 1.0 and not clock.rate_fitted


def test_a_slow_clock_is_fitted_with_timesync_exchanges_too() -> None:
    """The exchanges of a clock that really runs slow agree with its fitted line: the fit is
    taken as without them: each position placed within 20 ms once 5 s of samples are in (the
    fixed rate: 1.5 s off at 30 s)."""
    clock = BootClock(1.0)
    worst = _fly_with_exchanges(clock, 0.95, lambda t: 0.0, exchanges=True, since=5.0)
    assert clock.rate_fitted and clock.rate == pytest.approx(0.95, rel=2e-3)
    assert worst < 0.020
