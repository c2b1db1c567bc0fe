"""Setpoint streaming: absolute deadlines, no bursts, plan sampling, holds, freeze, real clock."""

from __future__ import annotations

import asyncio
import math
import random
import time
from collections.abc import Callable

import numpy as np
import pytest

from gcs_bezier.plan import BezierSegment, Plan, Trajectory
from gcs_bezier.streaming import Phase, RealClock, SetpointStream, mission_times

EPOCH = 1000.0


class FakeClock:
    """Monotonic time that only moves when the stream sleeps (or a test advances it)."""

    def __init__(self, t: float = EPOCH, overshoot: Callable[[], float] | None = None) -> None:
        self.t = t
        self.overshoot = overshoot or (lambda: 0.0)
        self.sleeps: list[float] = []

    def monotonic(self) -> float:
        return self.t

    async def sleep(self, seconds: float) -> None:
        assert seconds > 0.0
        self.sleeps.append(seconds)
        self.t += seconds + self.overshoot()
        await asyncio.sleep(0)


class Recorder:
    """A ``send`` that records every call with the clock's time, with optional hooks."""

    def __init__(self, clock: FakeClock | RealClock) -> None:
        self.clock = clock
        self.calls: list[tuple[str, float | None, np.ndarray, np.ndarray, np.ndarray, float]] = []
        self.hooks: dict[tuple[str, int], Callable[[], None]] = {}  # (drone, n-th call) -> hook
        self.n: dict[str, int] = {}

    def __call__(self, drone: str, t: float | None, p: np.ndarray, v: np.ndarray, a: np.ndarray):
        self.calls.append((drone, t, p.copy(), v.copy(), a.copy(), self.clock.monotonic()))
        n = self.n.get(drone, 0)
        self.n[drone] = n + 1
        hook = self.hooks.get((drone, n))
        if hook is not None:
            hook()

    def of(
        self, drone: str
    ) -> list[tuple[float | None, np.ndarray, np.ndarray, np.ndarray, float]]:
        return [c[1:] for c in self.calls if c[0] == drone]


def hand_plan() -> Plan:
    """Drone a: a cubic then a quintic (t in [0, 2] and [2, 5]); drone b: one quartic [0, 4]."""
    a1 = np.array([[0.0, 0.0, -2.0], [1.0, 0.5, -2.5], [2.0, 1.5, -3.0], [3.0, 2.0, -3.0]])
    a2 = np.array(
        [
            [3.0, 2.0, -3.0],
            [4.0, 2.5, -3.0],
            [5.0, 4.0, -3.5],
            [6.0, 4.0, -4.0],
            [7.5, 3.0, -4.0],
            [8.0, 3.0, -4.0],
        ]
    )
    b1 = np.array(
        [[10.0, 0.0, -2.0], [9.0, 1.0, -2.0], [7.0, 3.0, -3.0], [6.0, 5.0, -3.0], [5.0, 5.0, -3.0]]
    )
    return Plan(
        mission="hand",
        frame="ned",
        dims=3,
        trajectories=[
            Trajectory("a", [BezierSegment(0.0, 2.0, a1), BezierSegment(2.0, 3.0, a2)]),
            Trajectory("b", [BezierSegment(0.0, 4.0, b1)]),
        ],
    )


def run(stream: SetpointStream, until: float) -> None:
    asyncio.run(stream.run(until=until))


# -- deadlines -----------------------------------------------------------------------------


def test_deadlines_are_absolute_no_drift_after_10000_ticks() -> None:
    rng = random.Random(4)
    clock = FakeClock(overshoot=lambda: rng.uniform(0.0, 0.01))  # every wake-up 0-10 ms late
    rec = Recorder(clock)
    stream = SetpointStream(hand_plan(), rec, rate_hz=20.0, clock=clock)
    stream.start()
    assert stream.t_start == EPOCH
    run(stream, until=EPOCH + 10_000 / 20.0)
    st = stream.stats()
    assert st.ticks == 10_000 and st.missed == 0
    assert st.setpoints == {"a": 10_000, "b": 10_000}
    sends = rec.of("a")
    for k in (0, 1, 2, 4_999, 9_998, 9_999):
        t_plan, *_, at = sends[k]
        deadline = EPOCH + k / 20.0
        assert t_plan == pytest.approx(k / 20.0, abs=1e-9)  # on the grid, from k
        assert deadline <= at < deadline + 0.0101  # late by this wake-up only, not a sum
    # a scheduler that slept one period after each send would be ~50 s behind by now
    assert sends[-1][-1] < EPOCH + 9_999 / 20.0 + 0.0101
    assert len(clock.sleeps) <= st.ticks + 1  # one sleep per tick: no busy waiting
    assert 0.0 <= st.lateness.p50 <= 0.01 and st.lateness.max <= 0.0101
    assert st.lateness.count == 10_000


def test_stall_skips_deadlines_and_does_not_burst() -> None:
    clock = FakeClock()
    rec = Recorder(clock)
    stream = SetpointStream(hand_plan(), rec, rate_hz=20.0, clock=clock)
    stream.start()

    def stall() -> None:
        clock.t += 0.503  # the send to "a" of tick 20 blocks for 0.503 s

    rec.hooks[("a", 20)] = stall
    run(stream, until=EPOCH + 3.0)
    st = stream.stats()
    # deadlines 21..29 passed during the stall: dropped and counted, 30 sent at once
    assert st.missed == 9
    assert st.ticks + st.missed == 60
    ts = [round(t * 20.0) for t, *_ in rec.of("b")]
    assert ts[:21] == list(range(21)) and ts[21:23] == [30, 31] and ts[-1] == 59
    assert ts == sorted(set(ts))  # strictly increasing: each deadline at most once
    times = [at for *_, at in rec.of("b")]
    # no burst: after the stall one tick now, the next one on its own deadline
    assert times[21] == pytest.approx(EPOCH + 1.503) and times[22] == pytest.approx(EPOCH + 1.55)
    assert sum(EPOCH + 1.0 < at < EPOCH + 1.55 for at in times) == 2  # ticks 20 (b) and 30
    assert st.lateness_last.max == pytest.approx(0.503)
    assert st.lateness.max == pytest.approx(0.003)  # tick 30 began 3 ms after its deadline


def test_slip_on_stall_the_mission_clock_stands_still() -> None:
    """The same 0.503 s stall with ``slip_on_stall``: deadlines 21..29 are still dropped, but
    tick 30 carries the plan time tick 21 would have had, for every drone, and mission_time of
    an instant before or during the stall is what it was then."""
    clock = FakeClock()
    rec = Recorder(clock)
    stream = SetpointStream(hand_plan(), rec, rate_hz=20.0, clock=clock, slip_on_stall=True)
    stream.start()
    rec.hooks[("a", 20)] = lambda: setattr(clock, "t", clock.t + 0.503)
    run(stream, until=EPOCH + 3.0)
    assert stream.stats().missed == 9
    assert stream.slipped == pytest.approx(9 * 0.05)
    for drone in ("a", "b"):
        ts = [round(t * 20.0) for t, *_ in rec.of(drone)]
        assert ts == list(range(len(ts)))  # one period of plan time per tick sent, no jump
    assert stream.mission_time(EPOCH + 0.5) == pytest.approx(0.5)  # before the stall
    assert stream.mission_time(EPOCH + 1.2) == pytest.approx(1.05)  # during: stood still
    after = EPOCH + 2.0
    assert stream.mission_time(after) == pytest.approx(2.0 - 9 * 0.05)
    assert stream.mission_time() == pytest.approx((clock.t - EPOCH) - 9 * 0.05)


def test_event_loop_stall_while_sleeping_skips_too() -> None:
    late = iter([0.0] * 10 + [0.7])
    clock = FakeClock(overshoot=lambda: next(late, 0.0))  # the 11th wake-up comes 0.7 s late
    rec = Recorder(clock)
    stream = SetpointStream(hand_plan(), rec, rate_hz=10.0, clock=clock)
    run(stream, until=EPOCH + 3.0)
    st = stream.stats()
    assert st.ticks + st.missed == 30 and st.missed == 7
    times = [at for *_, at in rec.of("a")]
    assert all(b - a > 0.05 for a, b in zip(times, times[1:], strict=False))


# -- sampling and phases -------------------------------------------------------------------


def test_samples_equal_trajectory_sampling_with_holds() -> None:
    plan = hand_plan()
    clock = FakeClock()
    rec = Recorder(clock)
    stream = SetpointStream(plan, rec, rate_hz=20.0, clock=clock)
    phases: list[tuple[Phase, Phase]] = []
    rec.hooks[("b", 9)] = lambda: phases.append((stream.phase("a"), stream.phase("b")))
    rec.hooks[("b", 19)] = stream.start  # started during tick 19: t = 0 is tick 20 exactly
    run(stream, until=EPOCH + 7.0)
    assert phases == [(Phase.HOLD_START, Phase.HOLD_START)]
    for tr in plan.trajectories:
        sends = rec.of(tr.id)
        assert len(sends) == 140
        # before the start: the start hold (first control point, still), no mission time
        for t, p, v, a, _ in sends[:20]:
            assert t is None
            np.testing.assert_array_equal(p, tr.segments[0].control_points[0])
            assert not v.any() and not a.any()
        assert sends[20][0] == 0.0
        t_plan = np.array([s[0] for s in sends[20:]])
        np.testing.assert_allclose(np.diff(t_plan), 0.05, atol=1e-9)
        for k, want in enumerate(
            (tr.position(t_plan), tr.velocity(t_plan), tr.acceleration(t_plan))
        ):
            got = np.array([s[1 + k] for s in sends[20:]])
            np.testing.assert_allclose(got, want, rtol=0, atol=1e-12)
        # after the end: the final position, still
        after = [s for s in sends if s[0] is not None and s[0] > tr.t_end]
        assert len(after) >= 15
        for _, p, v, a, _ in after:
            np.testing.assert_array_equal(p, tr.segments[-1].control_points[-1])
            assert not v.any() and not a.any()
    # the join of drone a (t = 2: the quintic's start, as Trajectory.sample takes it)
    t2 = [s for s in rec.of("a") if s[0] is not None and abs(s[0] - 2.0) < 1e-9]
    np.testing.assert_allclose(t2[0][2], plan.trajectory("a").segments[1].derivative_points(1)[0])
    assert stream.finished and stream.phase("a") == stream.phase("b") == Phase.HOLD_END


def test_scheduled_start_and_time_scale() -> None:
    plan = hand_plan()
    clock = FakeClock()
    rec = Recorder(clock)
    stream = SetpointStream(plan, rec, rate_hz=10.0, clock=clock, time_scale=4.0)
    stream.start(at=EPOCH + 0.5)  # plan t = 0 half a second after the stream begins
    assert stream.mission_time(EPOCH) == pytest.approx(-2.0)
    run(stream, until=EPOCH + 2.0)
    sends = rec.of("b")
    t_plan = [t for t, *_ in sends]
    np.testing.assert_allclose(t_plan, (np.arange(20) * 0.1 - 0.5) * 4.0, atol=1e-9)
    tr = plan.trajectory("b")
    for t, p, v, a, _ in sends:
        np.testing.assert_allclose(p, tr.position(t), atol=1e-12)
        if t < 0:  # a negative mission time is still the start hold
            assert not v.any() and not a.any()
    with pytest.raises(RuntimeError):
        stream.start()


def test_start_before_run_keeps_the_grid() -> None:
    clock = FakeClock()
    rec = Recorder(clock)
    stream = SetpointStream(hand_plan(), rec, rate_hz=20.0, clock=clock)
    assert stream.start() == EPOCH and stream.mission_time() == 0.0
    clock.t += 0.33  # run() begins a while later: no deadlines were missed, t stays on 0.05 s
    run(stream, until=EPOCH + 1.0)
    st = stream.stats()
    assert st.missed == 0 and st.ticks == 14  # the first at once: the grid point just due
    np.testing.assert_allclose([t for t, *_ in rec.of("a")], 0.30 + 0.05 * np.arange(14))


def test_2d_plan_and_subset_of_drones() -> None:
    tr = Trajectory("x", [BezierSegment(0.0, 1.0, np.array([[0.0, 0.0], [1.0, 1.0], [2.0, 0.0]]))])
    plan = Plan("flat", "ned", 2, [tr, Trajectory("y", [BezierSegment(0.0, 1.0, np.eye(2))])])
    clock = FakeClock()
    rec = Recorder(clock)
    stream = SetpointStream(plan, rec, rate_hz=10.0, clock=clock, drones=["x"])
    stream.start()
    run(stream, until=EPOCH + 1.0)
    assert {c[0] for c in rec.calls} == {"x"}
    assert all(c[2].shape == (2,) for c in rec.calls)
    np.testing.assert_allclose(rec.calls[5][2], tr.position(0.5), atol=1e-12)
    with pytest.raises(KeyError):
        SetpointStream(plan, rec, drones=["z"])


# -- freeze / resume -----------------------------------------------------------------------


def test_freeze_one_then_all_then_resume() -> None:
    plan = hand_plan()
    clock = FakeClock()
    rec = Recorder(clock)
    stream = SetpointStream(plan, rec, rate_hz=20.0, clock=clock)
    stream.start()
    jumps: dict[str, float] = {}
    rec.hooks[("b", 20)] = lambda: stream.freeze("a")  # a's link lost after tick 20 (t = 1)
    rec.hooks[("b", 40)] = stream.freeze_all  # the fleet holds after tick 40 (t = 2)
    rec.hooks[("b", 50)] = lambda: jumps.update(stream.resume())  # resume after ten holds
    seen: dict[int, tuple] = {}
    for k in (30, 45):
        rec.hooks[("a", k)] = lambda k=k: seen.update(
            {k: (stream.phase("a"), stream.phase("b"), stream.paused, stream.frozen)}
        )
    run(stream, until=EPOCH + 4.0)
    a, b = rec.of("a"), rec.of("b")
    pa, pb = plan.trajectory("a"), plan.trajectory("b")
    held_a = pa.position(1.0)
    for _, p, v, acc, _ in a[21:51]:  # frozen: the last setpoint, still
        np.testing.assert_allclose(p, held_a, atol=1e-12)
        assert not v.any() and not acc.any()
    for t, p, *_ in b[21:41]:  # b follows the running clock while only a is frozen
        np.testing.assert_allclose(p, pb.position(t), atol=1e-12)
    assert [round(t * 20) for t, *_ in b[41:51]] == [40] * 10  # the clock is paused at t = 2
    for _, p, v, acc, _ in b[41:51]:
        np.testing.assert_allclose(p, pb.position(2.0), atol=1e-12)
        assert not v.any() and not acc.any()
    assert seen[30] == (Phase.FROZEN, Phase.PLAN, False, frozenset({"a"}))
    assert seen[45] == (Phase.FROZEN, Phase.FROZEN, True, frozenset({"a", "b"}))
    # resume: the plan continues one tick after where it paused, for both drones
    assert [round(t * 20) for t, *_ in b[51:54]] == [41, 42, 43]
    for tr, sends in ((pa, a), (pb, b)):
        for t, p, v, _, _ in sends[51:]:
            np.testing.assert_allclose(p, tr.position(t), atol=1e-12)
            np.testing.assert_allclose(v, tr.velocity(t), atol=1e-12)
    assert jumps["b"] == pytest.approx(np.linalg.norm(pb.position(2.05) - pb.position(2.0)))
    assert jumps["a"] == pytest.approx(np.linalg.norm(pa.position(2.05) - held_a))
    assert jumps["a"] > 1.0 > jumps["b"]
    assert not stream.frozen and not stream.paused


def test_freeze_before_start_holds_the_start() -> None:
    plan = hand_plan()
    clock = FakeClock()
    rec = Recorder(clock)
    stream = SetpointStream(plan, rec, rate_hz=10.0, clock=clock)
    stream.freeze_all()
    with pytest.raises(RuntimeError, match="resume"):
        stream.start()
    rec.hooks[("a", 5)] = stream.resume
    rec.hooks[("b", 10)] = stream.start
    run(stream, until=EPOCH + 2.0)
    a = rec.of("a")
    for t, p, *_ in a[:11]:
        assert t is None
        np.testing.assert_array_equal(p, plan.trajectory("a").position(0.0))
    assert a[11][0] == 0.0 and a[12][0] == pytest.approx(0.1)


# -- errors, async send, statistics --------------------------------------------------------


def test_failing_and_async_send() -> None:
    clock = FakeClock(overshoot=lambda: 0.002)
    got: list[str] = []

    async def send(drone: str, t: float | None, p: np.ndarray, v: np.ndarray, a: np.ndarray):
        if drone == "a" and len(got) % 3 == 0:
            got.append("x")
            raise OSError("link down")
        await asyncio.sleep(0)
        got.append(drone)

    stream = SetpointStream(hand_plan(), send, rate_hz=20.0, clock=clock)
    stream.start()
    run(stream, until=EPOCH + 3.0)
    st = stream.stats()
    assert st.ticks == 60 and st.setpoints["b"] == 60  # b unaffected by a's failures
    assert st.errors["a"] == got.count("x") > 0 and st.errors["b"] == 0
    assert st.setpoints["a"] == 60 - st.errors["a"]
    assert st.measured_rate_hz["b"] == pytest.approx(20.0, abs=1.0)
    assert st.lateness.p50 == pytest.approx(0.002) and st.lateness.p99 == pytest.approx(0.002)


def test_bad_arguments() -> None:
    plan = hand_plan()
    for rate in (0.0, -1.0, 101.0, math.nan):
        with pytest.raises(ValueError, match="rate_hz"):
            SetpointStream(plan, print, rate_hz=rate)
    with pytest.raises(ValueError, match="time_scale"):
        SetpointStream(plan, print, time_scale=0.0)
    with pytest.raises(ValueError, match="distinct"):
        SetpointStream(plan, print, drones=["a", "a"])
    stream = SetpointStream(plan, print)
    with pytest.raises(KeyError):
        stream.freeze("nope")
    st = stream.stats()
    assert st.ticks == 0 and math.isnan(st.lateness.p99)
    SetpointStream(plan, print, rate_hz=100.0)  # the maximum is allowed


# -- real clock ----------------------------------------------------------------------------


def test_real_clock_50hz_for_one_second() -> None:
    clock = RealClock()
    rec = Recorder(clock)
    plan = hand_plan()
    stream = SetpointStream(plan, rec, rate_hz=50.0)

    async def main() -> float:
        stream.start()
        t_start = stream.t_start
        assert t_start is not None
        await stream.run(until=t_start + 1.0)
        return time.monotonic() - t_start

    elapsed = asyncio.run(main())
    st = stream.stats()
    assert 0.95 < elapsed < 1.5
    assert st.ticks + st.missed == 50  # every deadline in the second, sent or counted
    assert st.ticks >= 40 and st.setpoints == {"a": st.ticks, "b": st.ticks}
    assert st.lateness.p99 < 0.05 and st.lateness_last.p99 < 0.05  # loose: shared machines
    assert st.measured_rate_hz["a"] >= 35.0
    a = rec.of("a")
    t_plan = [t for t, *_ in a]
    assert t_plan[0] == 0.0 and t_plan == sorted(set(t_plan))
    for t, p, *_ in a:
        np.testing.assert_allclose(p, plan.trajectory("a").position(t), atol=1e-12)
    # every setpoint was sent at or after its deadline, in order
    times = [at - stream.t_start for *_, at in a]
    assert times == sorted(times)
    assert all(at >= t - 1e-9 for t, at in zip(t_plan, times, strict=True))


def test_send_may_modify_its_arrays() -> None:
    """A send that converts in place (p -= offset) changes neither the hold nor the plan."""
    plan = hand_plan()
    clock = FakeClock()
    got: list[tuple[float | None, np.ndarray]] = []

    def send(drone: str, t: float | None, p: np.ndarray, v: np.ndarray, a: np.ndarray) -> None:
        if drone == "a":
            got.append((t, p.copy()))
            if len(got) == 10:
                stream.freeze("a")  # the stream below, called from within its own tick
        p -= 100.0
        v *= 0.0

    stream = SetpointStream(plan, send, rate_hz=10.0, clock=clock)
    stream.start()
    run(stream, until=EPOCH + 2.0)
    tr = plan.trajectory("a")
    for t, p in got[:10]:
        np.testing.assert_allclose(p, tr.position(t), atol=1e-12)
    for _, p in got[10:]:
        np.testing.assert_allclose(p, tr.position(0.9), atol=1e-12)


def test_lead_sends_each_axis_of_the_plan_ahead_and_stops_at_its_end() -> None:
    """Lag compensation: drone a's horizontal setpoints are the plan 0.3 s ahead, its vertical
    ones 0.15 s ahead, t_plan stays the mission time; drone b (no lead) is the plan itself;
    past the end the led setpoints are the end at rest."""
    plan = hand_plan()
    clock = FakeClock()
    rec = Recorder(clock)
    stream = SetpointStream(
        plan, rec, rate_hz=20.0, clock=clock, lead={"a": (0.3, 0.15), "b": (0.0, 0.0)}
    )
    stream.start()
    run(stream, until=EPOCH + 6.0)
    ta, tb = plan.trajectory("a"), plan.trajectory("b")
    sent = rec.of("a")
    assert len(sent) > 100
    for t, p, v, a, _at in sent:
        assert t is not None
        ahead = t + 0.3  # past the end: the end at rest (Trajectory.sample semantics)
        assert np.allclose(p[:2], ta.position(ahead)[:2])
        assert np.allclose(p[2], ta.position(t + 0.15)[2])
        assert np.allclose(v[:2], ta.velocity(ahead)[:2])
        assert np.allclose(a[:2], ta.acceleration(ahead)[:2])
        assert np.allclose(v[2], ta.velocity(t + 0.15)[2])
    for t, p, v, _a, _at in rec.of("b"):
        assert np.allclose(p, tb.position(t)) and np.allclose(v, tb.velocity(t))
    with pytest.raises(ValueError, match="lead of a"):
        SetpointStream(plan, rec, clock=clock, lead={"a": (-0.1, 0.0)})


# -- clock segments ------------------------------------------------------------------------


def test_clock_segments_give_the_mission_time_of_every_tick_across_stalls_and_a_pause() -> None:
    """on_clock is told of the start, each stall (once it is over: stood still from its
    beginning, running again from its end), the pause and the resume; mission_times() of what
    it was told is the t_plan of every tick sent, and the stream's own mission_time."""
    clock = FakeClock()
    rec = Recorder(clock)
    told: list[tuple[float, float, float]] = []
    stream = SetpointStream(hand_plan(), rec, rate_hz=20.0, clock=clock, time_scale=2.0,
                            slip_on_stall=True, on_clock=lambda *seg: told.append(seg))  # fmt: skip
    rec.hooks[("b", 5)] = stream.start  # t = 0 at tick 6
    rec.hooks[("a", 20)] = lambda: setattr(clock, "t", clock.t + 0.503)  # stall: 9 ticks
    rec.hooks[("a", 40)] = lambda: setattr(clock, "t", clock.t + 0.2)  # stall: 3 ticks
    rec.hooks[("b", 50)] = stream.freeze_all
    rec.hooks[("b", 60)] = stream.resume
    run(stream, until=EPOCH + 5.0)
    assert told == stream.clock_segments
    start = EPOCH + 6 / 20.0
    assert told[0] == (start, 0.0, 2.0)
    begin, held = EPOCH + 21 / 20.0, (21 - 6) / 20.0 * 2.0
    assert told[1] == pytest.approx((begin, held, 0.0))
    assert told[2] == pytest.approx((begin + 9 / 20.0, held, 2.0))
    assert [s[2] for s in told] == [2.0, 0.0, 2.0, 0.0, 2.0, 0.0, 2.0]
    sent = [(t, at) for t, *_, at in rec.of("a") if t is not None]
    t_plan, at = np.array(sent).T
    deadline = EPOCH + np.floor((at - EPOCH) * 20.0 + 1e-6) / 20.0  # one 3 ms late
    np.testing.assert_allclose(mission_times(told, deadline), t_plan, atol=1e-9)
    later = np.array([clock.t, clock.t + 1.0])
    np.testing.assert_allclose(
        mission_times(told, later), [stream.mission_time(x) for x in later], atol=1e-9
    )


def test_mission_times_before_the_start_and_a_stall_reported_late() -> None:
    """Before the first segment its line extended back (negative mission time before the
    start); a segment replaces every one told before it for its wall time and later."""
    segs = [(10.0, 0.0, 5.0)]
    np.testing.assert_allclose(mission_times(segs, [9.0, 10.0, 11.0]), [-5.0, 0.0, 5.0])
    # the clock was scheduled to start at 10 but the ground stalled from 9.5 to 10.5
    segs += [(9.5, -2.5, 0.0), (10.5, -2.5, 5.0)]
    np.testing.assert_allclose(
        mission_times(segs, [9.0, 9.6, 10.2, 11.0, 12.0]), [-5.0, -2.5, -2.5, 0.0, 5.0]
    )
    with pytest.raises(ValueError):
        mission_times([], [1.0])


def test_a_failing_on_clock_does_not_stop_the_stream() -> None:
    clock = FakeClock()
    rec = Recorder(clock)

    def broken(*seg: float) -> None:
        raise RuntimeError("log full")

    stream = SetpointStream(hand_plan(), rec, rate_hz=20.0, clock=clock, on_clock=broken)
    stream.start()
    run(stream, until=EPOCH + 1.0)
    assert stream.stats().ticks == 20 and stream.clock_segments == [(EPOCH, 0.0, 1.0)]


# -- switching plans -----------------------------------------------------------------------


def test_switch_to_a_replanned_plan_is_continuous_and_exact() -> None:
    """A replan joined at t = 5.6 s (the paper's example 1, walker1 appears), switched to while
    the stream runs: setpoints before 5.6 s are the old plan's, from 5.6 s the new one's, and
    the step across the switch is no jump (under 1.5 times its neighbours); a switch asked for
    once the stream has sampled past its instant is refused and changes nothing."""
    from pathlib import Path

    import yaml

    from gcs_bezier.mission import parse_mission
    from gcs_bezier.planner.fleet import plan_mission
    from gcs_bezier.planner.replan import replan, world_at

    example = Path(__file__).resolve().parent.parent / "examples" / "paper_ex1_two_drones.yaml"
    mission = parse_mission(yaml.safe_load(example.read_text()))
    old = plan_mission(world_at(mission, 0.0)).plan
    assert old is not None
    t_s = 5.6
    new = replan(mission, old, t_s).plan
    assert new is not None
    clock = FakeClock()
    rec = Recorder(clock)
    stream = SetpointStream(old, rec, rate_hz=20.0, clock=clock)
    answers: list[bool] = []
    rec.hooks[("d1", 0)] = stream.start
    rec.hooks[("d2", 100)] = lambda: answers.append(stream.switch(new, t_s))  # t = 5.0 s
    rec.hooks[("d2", 130)] = lambda: answers.append(stream.switch(old, t_s))  # t = 6.5 s
    run(stream, until=EPOCH + 10.0)
    assert answers == [True, False]
    assert stream.plan is new
    for d in ("d1", "d2"):
        sends = [s for s in rec.of(d) if s[0] is not None]
        t = np.array([s[0] for s in sends])
        pos = np.array([s[1] for s in sends])
        vel = np.array([s[2] for s in sends])
        before, after = t < t_s - 1e-9, t >= t_s - 1e-9
        np.testing.assert_allclose(pos[before], old.trajectory(d).position(t[before]), atol=1e-12)
        np.testing.assert_allclose(pos[after], new.trajectory(d).position(t[after]), atol=1e-12)
        np.testing.assert_allclose(vel[after], new.trajectory(d).velocity(t[after]), atol=1e-12)
        steps = np.linalg.norm(np.diff(pos, axis=0), axis=1)
        k = int(np.argmax(after))  # the first setpoint of the new plan
        assert steps[k - 1] < 1.5 * max(steps[k - 2], steps[k])  # no jump at the switch


def test_one_instant_sampled_as_many_are() -> None:
    """The receive and setpoint paths sample one instant at a time (a fast path): the same
    values as the vectorized sampling, before, across and after three segments, every order."""
    rng = np.random.default_rng(11)
    segs, t0 = [], 0.0
    for dur in (1.5, 0.7, 2.2):
        segs.append(BezierSegment(t0, dur, rng.normal(size=(8, 3))))
        t0 += dur
    tr = Trajectory("d1", segs)
    ts = np.concatenate([np.linspace(-1.0, 5.5, 263), [0.0, 1.5, 2.2, 4.4]])
    for order in (0, 1, 2):
        many = tr.sample(ts, order)
        one = np.array([tr.sample(float(t), order) for t in ts])
        assert np.allclose(one, many, rtol=0.0, atol=1e-12), order


def test_a_muted_drone_is_sent_nothing_until_unmuted() -> None:
    """``mute``: a drone lost and left to its failsafe gets no setpoint (nor counts one),
    the other and the clock go on; unmuted, it gets the plan of the running clock again."""
    plan = hand_plan()
    clock = FakeClock()
    rec = Recorder(clock)
    stream = SetpointStream(plan, rec, rate_hz=20.0, clock=clock)
    stream.start()
    rec.hooks[("b", 20)] = lambda: stream.mute("a")  # after tick 20 (t = 1)
    rec.hooks[("b", 40)] = lambda: stream.mute("a", False)  # after tick 40 (t = 2)
    run(stream, until=EPOCH + 3.0)
    a, b = rec.of("a"), rec.of("b")
    assert [round(t * 20) for t, *_ in b] == list(range(60))  # b: every tick
    assert [round(t * 20) for t, *_ in a] == [*range(21), *range(41, 60)]
    for t, p, *_ in a[21:]:
        np.testing.assert_allclose(p, plan.trajectory("a").position(t), atol=1e-12)
    assert stream.stats().setpoints == {"a": 40, "b": 60}
    assert stream.muted == frozenset()
    with pytest.raises(KeyError):
        stream.mute("c")
