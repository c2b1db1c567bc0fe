"""The vehicle boot clock on the local clock: the minimum filter and the offline fit."""

from __future__ import annotations

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as mavlink

from gcs_bezier.link.clock import BootClock, boot_clock_offset
from gcs_bezier.link.telemetry import TelemetryState

OFFSET = 1234.5  # local monotonic time of the vehicle's boot


def _latencies(n: int, seed: int = 1) -> np.ndarray:
    """Delays >= 2 ms, most small, some long (a busy loop), one sample at exactly 2 ms."""
    rng = np.random.default_rng(seed)
    lat = 0.002 + rng.exponential(0.01, n) + (rng.random(n) < 0.05) * 0.3
    lat[n // 3] = 0.002
    return lat


@pytest.mark.parametrize("rate", [1.0, 5.0])
def test_min_filter_finds_the_least_delayed_sample(rate: float) -> None:
    clock = BootClock(rate, drift=0.0)
    boot = np.arange(300) * 0.033 * rate  # vehicle seconds, 30 Hz of local time
    lat = _latencies(len(boot))
    for b, d in zip(boot, lat, strict=True):
        clock.observe(b, OFFSET + b / rate + d)
    assert clock.offset == pytest.approx(OFFSET + 0.002, abs=1e-9)
    # a message that sat 0.3 s in a queue is placed when it was measured, not when it was read
    assert clock.local_time(boot[-1]) == pytest.approx(OFFSET + boot[-1] / rate + 0.002)


def test_estimate_follows_a_clock_that_runs_slow_and_restarts_on_reboot() -> None:
    clock = BootClock(1.0, drift=1e-3)
    # the vehicle's crystal 500 ppm slow: the true offset rises by 0.5 ms per second
    for k in range(2000):
        b = k * 0.05
        clock.observe(b, OFFSET + b * 1.0005 + 0.001)
    true_now = OFFSET + 99.95 * 0.0005 + 0.001
    assert clock.local_time(0.0) == pytest.approx(true_now, abs=2e-3)
    # without drift allowance it would stick to the first sample's offset
    stuck = BootClock(1.0, drift=0.0)
    for k in range(2000):
        stuck.observe(k * 0.05, OFFSET + k * 0.05 * 1.0005 + 0.001)
    assert stuck.local_time(0.0) == pytest.approx(OFFSET + 0.001)
    # reboot: boot time starts again from 0, 10 s later
    clock.observe(0.5, OFFSET + 200.0)
    assert clock.local_time(0.5) == pytest.approx(OFFSET + 200.0)


def test_clock_rate_must_be_positive() -> None:
    with pytest.raises(ValueError):
        BootClock(0.0)


def test_offline_offset_is_the_least_delayed_sample() -> None:
    boot = np.arange(600) * 0.02 * 3.0
    lat = _latencies(len(boot), seed=2)
    offset = boot_clock_offset(boot, OFFSET + boot / 3.0 + lat, rate=3.0)
    assert offset == pytest.approx(OFFSET + 0.002, abs=1e-9)
    with pytest.raises(ValueError):
        boot_clock_offset(np.array([]), np.array([]))
    # 40 ms more each way, always: only a round trip (the shortest of three) takes it out
    late = OFFSET + boot / 3.0 + lat + 0.04
    assert boot_clock_offset(boot, late, rate=3.0) == pytest.approx(OFFSET + 0.042)
    exchanges = np.array(
        [
            [(s + 0.042 + q - OFFSET) * 3.0, s, s + 0.084 + 2 * q]
            for s, q in [(OFFSET + 2.0, 0.02), (OFFSET + 3.0, 0.0), (OFFSET + 4.0, 0.05)]
        ]
    )
    assert boot_clock_offset(boot, late, 3.0, exchanges) == pytest.approx(OFFSET, abs=1e-9)


def test_telemetry_state_places_a_late_position_at_its_measurement_time() -> None:
    st = TelemetryState(clock_rate=1.0)
    for k in range(50):  # a steady stream, 5 ms latency
        m = mavlink.MAVLink_local_position_ned_message(k * 20, k, 0.0, -2.0, 1.0, 0.0, 0.0)
        st.update(m, OFFSET + k * 0.020 + 0.005)
    assert st.position_measured == pytest.approx(OFFSET + 49 * 0.020 + 0.005)
    # the next one is read 250 ms late
    m = mavlink.MAVLink_local_position_ned_message(50 * 20, 50.0, 0.0, -2.0, 1.0, 0.0, 0.0)
    st.update(m, OFFSET + 50 * 0.020 + 0.255)
    assert st.position_time == pytest.approx(OFFSET + 1.255)
    assert st.position_measured == pytest.approx(OFFSET + 1.005)


def test_timesync_round_trips_remove_a_constant_delay() -> None:
    """50 ms each way, always: the minimum filter keeps the 50 ms (nothing arrives sooner);
    TIMESYNC exchanges (midpoint of the shortest round trip) take it out."""
    clock = BootClock(2.0)
    for k in range(100):  # vehicle clock at twice the local rate (a sped-up simulator)
        local = OFFSET + 10.0 + k * 0.02
        boot = (local - OFFSET) * 2.0
        clock.observe(boot, local + 0.05)
    assert clock.local_time(20.0) == pytest.approx(OFFSET + 10.05)
    for k, extra in enumerate([0.03, 0.0, 0.01]):  # one round trip without extra queueing
        sent = OFFSET + 12.0 + k
        boot_at_reply = (sent + 0.05 + extra - OFFSET) * 2.0
        clock.observe_exchange(boot_at_reply, sent, sent + 0.1 + 2 * extra)
    assert clock.best_rtt == pytest.approx(0.1)
    assert clock.local_time(20.0) == pytest.approx(OFFSET + 10.0, abs=1e-9)


def test_timesync_on_another_clock_is_ignored() -> None:
    """A TIMESYNC reply whose clock is not the boot clock (here: seconds since 1970) would put
    every measurement decades away: it is not used."""
    clock = BootClock()
    for k in range(50):
        clock.observe(k * 0.02, OFFSET + k * 0.02 + 0.004)
    clock.observe_exchange(1.76e9, OFFSET + 1.0, OFFSET + 1.01)
    assert clock.local_time(0.5) == pytest.approx(OFFSET + 0.504)


def test_the_shortest_round_trip_is_the_windows_minimum_as_exchanges_come_and_go() -> None:
    """The kept shortest exchange is, after every exchange, the minimum of those of the last
    ``sync_window`` s (brute force), also when the shortest one leaves the window."""
    rng = np.random.default_rng(3)
    clock = BootClock(1.0, sync_window=2.0)
    seen: list[tuple[float, float]] = []  # (received, rtt)
    t = 0.0
    for _ in range(400):
        t += float(rng.uniform(0.01, 0.1))
        rtt = float(rng.uniform(0.001, 0.2))
        clock.observe_exchange(t + 5.0, t - rtt, t)
        seen.append((t, rtt))
        window = [r for rec, r in seen if rec >= t - 2.0]
        assert clock.best_rtt == pytest.approx(min(window))
