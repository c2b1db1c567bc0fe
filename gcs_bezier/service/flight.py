"""The flight service: fly a mission over MAVLink in offboard mode (PX4) or GUIDED (ArduPilot).

It composes the layers below it and adds none of their logic: :mod:`gcs_bezier.link`
(:class:`~gcs_bezier.link.DroneLink`, one per drone), :mod:`gcs_bezier.frames` (the fleet frame
and each drone's own local NED), :mod:`gcs_bezier.planner` (certified plans) and
:mod:`gcs_bezier.streaming` (setpoints on absolute deadlines).

Sequence, per drone a state machine (:class:`Stage`, shown in the log) and for the fleet::

    connect -> ready (HEARTBEAT, position, origin) -> preflight (flavor, armable, at rest,
    battery, origin near the mission's) -> plan (climb + transition from the MEASURED
    states to the mission start states, then the mission itself; every piece certified) ->
    stream the start hold -> OFFBOARD -> arm (both confirmed from HEARTBEAT) -> shared mission
    clock starts -> follow -> settle at the goal -> hold (autopilot hold mode) or land -> done

ArduPilot (Copter): setpoints never lift it off the ground, so the climb is not part of the
plan. The plan made before anything is armed starts from the *expected* airborne states
(measured ground position, ``takeoff_altitude`` up) and only proves that a plan exists; then
GUIDED -> arm -> NAV_TAKEOFF (a vertical climb: preflight requires the drones to stand at least
R apart horizontally) -> the transition and the mission are planned again from the MEASURED
airborne states -> stream the start hold -> shared mission clock ... as above; hold = BRAKE.

No plan, no flight: nothing is armed unless every piece of the plan is certified. During the
flight, a drone whose link goes silent or that leaves OFFBOARD by itself makes the whole fleet
hold (frozen setpoints, then the autopilot's hold mode on every drone still heard); an abort
(:meth:`FlightService.request_abort`, Ctrl-C / SIGTERM in the CLI) does the same. With
``on_link_loss: replan`` a lost drone is released to its own failsafe instead and the others
are replanned around where it can be (:mod:`.link_loss`).

Times: plan and mission times are *sim* seconds, i.e. wall seconds times ``speed_factor``
(1 against real vehicles; the mock's speed factor in tests). Link timeouts are wall seconds.
"""

from __future__ import annotations

import asyncio
import dataclasses
import math
import signal
import time
from typing import TYPE_CHECKING

import numpy as np

from ..link import Flavor, GroundForward, LinkError, open_forwards
from ..mission import Mission
from ..plan import Plan
from ..planar import lift_planar
from ..streaming import MAX_RATE_HZ, SetpointStream
from . import fleet_ops, preflight
from .agent import DroneAgent
from .blas import one_blas_thread
from .config import (
    DroneSummary,
    FlightConfig,
    FlightError,
    FlightResult,
    Outcome,
    Say,
    Stage,
)
from .context import FlightContext
from .heap import frozen_heap
from .lag import setpoint_lead
from .link_loss import LinkLossPolicy
from .log import FlightLog
from .monitor import Monitor
from .obstacle_feed import ObstacleFeed
from .planning import plan_flight, plan_resume
from .plans import concat_plans, sub_mission
from .replanning import Replanner
from .status import DroneRow, FleetStatus, StatusDisplay
from .tasks import stop_task
from .traffic import TrafficTracker, open_traffic
from .worker import PlanningWorker

if TYPE_CHECKING:
    from ..web import LiveView

__all__ = [
    "DroneAgent",
    "FlightService",
    "concat_plans",
    "fly_mission",
    "sub_mission",
]


# ------------------------------------------------------------------------------- service


class FlightService:
    """Flies ``mission`` with ``config``; :meth:`run` returns a :class:`FlightResult`."""

    def __init__(
        self,
        mission: Mission,
        config: FlightConfig | None = None,
        say: Say | None = None,
    ) -> None:
        # a tracking limit the user gave; otherwise the tracking budget e is the limit
        self._explicit_tracking_limit = (
            config is not None and config.max_tracking_error is not None
        ) or "max_tracking_error" in mission.model_fields_set
        cfg = (config or FlightConfig()).resolved(mission)
        printer = say or (lambda line: print(line, flush=True))
        self.planar_altitude: float | None = None
        if mission.dims == 2:  # flown in its plane at the takeoff altitude (gcs_bezier.planar)
            self.planar_altitude = float(cfg.takeoff_altitude or mission.takeoff_altitude)
            mission = lift_planar(mission, self.planar_altitude)
        self.ctx = FlightContext(mission, cfg, printer, FlightLog(cfg.log_dir))
        self.monitor = Monitor(self.ctx)
        self._stream_task: asyncio.Task[None] | None = None
        #: the first command to a vehicle is about to go out (or went): from here a Ctrl-C
        #: holds, lands or disarms the fleet rather than just exiting
        self.commanding = False
        self.replanner = Replanner(self.ctx)
        self._feed: ObstacleFeed | None = None
        self._traffic: TrafficTracker | None = None  # ADSB / foreign vehicles (.traffic)
        self._forwards: list[GroundForward] = []  # ground stations alongside (--forward)

    # -- what tests and the status display read ----------------------------------------------
    @property
    def config(self) -> FlightConfig:
        return self.ctx.config

    @property
    def mission(self) -> Mission:
        return self.ctx.mission

    @property
    def stream(self) -> SetpointStream | None:
        return self.ctx.stream

    @property
    def plan(self) -> Plan | None:
        return self.ctx.plan

    @property
    def mission_start(self) -> float:
        return self.ctx.mission_start

    @property
    def tracking_tolerance(self) -> float | None:
        return self.ctx.tracking_tolerance

    @property
    def agents(self) -> list[DroneAgent]:
        return self.ctx.agents

    def say(self, line: str) -> None:
        self.ctx.say(line)

    def request_abort(self, reason: str, outcome: Outcome = Outcome.ABORTED) -> None:
        """Stop the flight: the fleet holds (frozen setpoints, then hold mode) and run returns
        with ``outcome``."""
        self.ctx.request_abort(reason, outcome)

    def request_stop(self, reason: str, land: bool = False) -> None:
        """The operator's stop from elsewhere than the terminal (the browser view): what
        Ctrl-C does (interrupted), the fleet then holding where it is or, with ``land``, landing
        (``on_abort``; a lost link is not waited for, nor the flight resumed)."""
        self.ctx.config = dataclasses.replace(
            self.ctx.config, on_abort="land" if land else "hold", on_link_return="hold"
        )
        self.request_abort(reason, Outcome.INTERRUPTED)

    def loss_detection_time(self) -> float:
        """Sim seconds from a drone's last position to the fleet holding, at worst."""
        return preflight.loss_detection_time(self.ctx.config)

    def snapshot(self) -> FleetStatus:
        """What the live status display shows (:mod:`.status`)."""
        ctx = self.ctx
        rates = ctx.stream.measured_rates() if ctx.stream is not None else {}
        rows = [self._row(a, rates.get(a.id)) for a in ctx.agents]
        started = ctx.stream is not None and ctx.stream.started
        t = ctx.stream.mission_time() if started and ctx.stream is not None else None
        if t is not None and ctx.plan is not None:
            t = min(t, ctx.plan.t_end)  # held at the plan's end once there
        return FleetStatus(
            mission=ctx.mission.name,
            mission_time=t,
            plan_end=ctx.plan.t_end if ctx.plan is not None else None,
            drones=rows,
            min_separation=ctx.min_separation if math.isfinite(ctx.min_separation) else None,
            safety_distance=float(ctx.mission.limits.safety_distance),
            note=ctx.note,
        )

    def _row(self, a: DroneAgent, rate: float | None) -> DroneRow:
        st = a.link.state
        age = st.heartbeat_age()
        if a.link.alive:
            link = "ok"
        else:
            link = f"lost {age:.1f} s" if math.isfinite(age) else "waiting"
        pos = a.fleet_position(self.ctx.frame) if self.ctx.frame is not None else None
        return DroneRow(
            id=a.id,
            link=link,
            mode=st.mode or "-",
            armed=st.armed,
            stage=a.stage.value,
            position=None if pos is None else (float(pos[0]), float(pos[1]), float(pos[2])),
            tracking_error=a.tracking_error if a.stage is Stage.FOLLOWING else None,
            setpoint_rate=rate,
        )

    # -- run ---------------------------------------------------------------------------------
    async def run(self) -> FlightResult:
        """The whole sequence; never raises for flight problems (its outcome says them)."""
        ctx = self.ctx
        outcome, reason = Outcome.OK, ""
        flight_time = None
        try:
            # frozen: the imports' and the caller's objects; BLAS: the cores are the stream's too
            with frozen_heap(), one_blas_thread():
                await self._prepare()
                if ctx.config.dry_run:
                    ctx.say("dry run: nothing armed")
                else:
                    t0 = time.monotonic()
                    with frozen_heap():  # and the plans
                        await self._fly()
                    flight_time = time.monotonic() - t0
        except FlightError as exc:
            outcome, reason = exc.outcome, str(exc)
            ctx.log.write("event", text=f"error: {reason}")  # printed once, by the caller
        except asyncio.CancelledError:
            outcome, reason = Outcome.INTERRUPTED, "cancelled"
            raise
        finally:
            await self._shutdown()
        if ctx.safety_violation and outcome is not Outcome.SAFETY:
            # whatever came after it (even arrival), the flight broke its promise
            outcome, reason = (
                Outcome.SAFETY,
                "; ".join(
                    x for x in ("safety violation (measured separation below R)", reason) if x
                ),
            )
        result = self._result(outcome, reason, flight_time)
        ctx.log.write(
            "summary",
            outcome=outcome.name,
            lines=result.lines(ctx.mission.limits.safety_distance),
        )
        ctx.log.close()
        return result

    async def _prepare(self) -> None:
        """Everything before arming: checks, vehicle limits, budget, failsafes, the plan."""
        ctx = self.ctx
        if self.planar_altitude is not None:
            ctx.say(
                f"planar mission: flown in its plane at {self.planar_altitude:g} m, every "
                "obstacle a vertical cylinder"
            )
        ctx.frame = preflight.check_mission(ctx.mission)
        await self._open_forwards()
        await preflight.connect(ctx, self.monitor.on_position, self._link_opened)
        preflight.preflight(ctx)
        await preflight.check_vehicle_limits(ctx)
        preflight.resolve_budget(ctx, self._explicit_tracking_limit)
        await preflight.check_failsafes(ctx)
        await preflight.upload_geofences(ctx)
        await plan_flight(ctx, airborne=ctx.airborne_start)

    def _result(self, outcome: Outcome, reason: str, flight_time: float | None) -> FlightResult:
        ctx = self.ctx
        counts = ctx.stream.stats().setpoints if ctx.stream is not None else {}
        return FlightResult(
            outcome=outcome,
            reason=reason,
            drones={
                a.id: DroneSummary(
                    a.id,
                    a.stage.value,
                    a.arrival_error,
                    a.max_tracking_error,
                    counts.get(a.id, 0),
                )
                for a in ctx.agents
            },
            min_separation=ctx.min_separation if math.isfinite(ctx.min_separation) else None,
            plan=ctx.plan,
            mission_start=ctx.mission_start if ctx.plan is not None else None,
            flight_time=flight_time,
            tracking_tolerance=ctx.tracking_tolerance,
        )

    async def _open_forwards(self) -> None:
        """The ground stations alongside (``forward``, link/forward.py), before any link."""
        ctx, cfg = self.ctx, self.ctx.config
        try:
            self._forwards = await open_forwards(
                cfg.forward, signing_key=cfg.signing_key, trust=cfg.forward_trust,
                on_takeover=self.monitor.operator_command, on_refused=ctx.say,
            )  # fmt: skip
        except LinkError as exc:
            raise FlightError(Outcome.NOT_READY, f"forward: {exc}") from None
        for fw in self._forwards:
            ctx.say(f"forward: {fw.url} (every vehicle's traffic; the operator's frames back)")

    def _link_opened(self, a: DroneAgent) -> None:
        """A drone's link is open: into the ``.tlog`` and to the ground stations alongside."""
        self.ctx.log.attach_link(a.link.conn.hub)
        for fw in self._forwards:
            fw.add_vehicle(a.link.conn)

    async def _shutdown(self) -> None:
        if self.ctx.stream is not None:
            self.ctx.stream.stop()
        if self._stream_task is not None:
            await stop_task(self._stream_task)
        await asyncio.gather(*(a.link.close() for a in self.ctx.agents), return_exceptions=True)
        await asyncio.gather(*(fw.close() for fw in self._forwards), return_exceptions=True)

    # -- flight ------------------------------------------------------------------------------
    def _send(
        self, drone: str, t: float | None, pos: np.ndarray, vel: np.ndarray, acc: np.ndarray
    ) -> None:
        """SetpointStream callback: fleet frame -> the drone's local NED, one setpoint."""
        a = self.ctx.agent(drone)
        if a.hands_off or (a.released and not a.rejoining):
            return  # taken over by the operator, or left to its failsafe: not one more setpoint
        m = a.frame_map(self.ctx.fleet_frame)
        assert m is not None  # streamed only to drones whose origin is known
        local = m.to_local(pos)
        a.link.send_setpoint_local_ned(a.link.boot_ms(), local, vel, acc)
        self.ctx.log.write("setpoint", drone, t_plan=t, fleet=pos, local=local, vel=vel, acc=acc)

    def _start_stream(self) -> SetpointStream:
        """The setpoint stream of the plan (start hold until the clock starts), running."""
        ctx = self.ctx
        assert ctx.plan is not None
        cfg = ctx.config
        assert cfg.rate_hz is not None  # the config is resolved against the mission
        wall_rate = min(MAX_RATE_HZ, max(1.0, cfg.rate_hz * cfg.speed_factor))
        ctx.stream = SetpointStream(
            ctx.plan,
            self._send,
            rate_hz=wall_rate,
            drones=[a.id for a in ctx.agents],
            time_scale=cfg.speed_factor,
            slip_on_stall=True,  # a stalled ground must not send the fleet racing after its plan
            on_clock=self._log_clock,
            lead=(
                {a.id: setpoint_lead(a.link.flavor) for a in ctx.agents}
                if cfg.lag_compensation
                else None
            ),
        )
        self._stream_task = asyncio.create_task(ctx.stream.run(), name="setpoints")
        return ctx.stream

    def _log_clock(self, wall: float, t_plan: float, rate: float) -> None:
        """The mission clock from ``wall`` on (log clock), for the report's time base."""
        self.ctx.log.write("clock", wall=wall - self.ctx.log.t0, t_plan=t_plan, rate=rate)

    async def _fly(self) -> None:
        ctx = self.ctx
        self.commanding = True
        worker = PlanningWorker()
        worker.start()  # up by the time the mission clock starts (the climb comes first)
        self.replanner = Replanner(ctx, worker)
        await self._open_feed()
        self._traffic = open_traffic(ctx, self.replanner.add)
        if ctx.config.replan_drift is not None:
            ctx.on_drift = self.replanner.drifted
        policy = LinkLossPolicy(ctx, self.replanner)
        if ctx.config.on_link_loss == "replan":
            ctx.on_lost, ctx.on_back = policy.on_lost, policy.on_back
        monitor = asyncio.create_task(self.monitor.run(), name="monitor")
        try:
            await self._take_off()
            while not await self._follow():
                await fleet_ops.hold_all(ctx, ctx.abort_reason)  # whatever comes next, hold
                if not await self._after_abort():
                    raise FlightError(ctx.abort_outcome, ctx.abort_reason)
            ctx.monitoring = False
            await self._end_at_goals()
        finally:
            ctx.monitoring = False
            policy.close()
            worker.close()
            if self._feed is not None:
                self._feed.close()
            if self._traffic is not None:
                self._traffic.close()
            await stop_task(monitor)

    async def _open_feed(self) -> None:
        """The live obstacle feed, when the config names one (:mod:`.obstacle_feed`)."""
        ctx, where = self.ctx, self.ctx.config.obstacle_feed
        if not where:
            return
        host, _, port = where.rpartition(":")

        def mission_time() -> float | None:
            t = ctx.stream.mission_time() if ctx.stream is not None else None
            return None if t is None else t - ctx.mission_start

        def refused(why: str) -> None:
            ctx.say(f"obstacle feed: refused: {why}")
            ctx.log.write("feed_error", None, text=why)

        feed = ObstacleFeed(
            host or "127.0.0.1", int(port), mission_time, self.replanner.add, refused
        )
        try:
            await feed.open()
        except OSError as exc:
            raise FlightError(Outcome.NOT_READY, f"obstacle feed {where}: {exc.strerror}") from None
        self._feed = feed
        ctx.say(f"obstacle feed: listening on udp {feed.host}:{feed.port} (JSON obstacles)")

    async def _take_off(self) -> None:
        """Up to the start hold, streaming, every drone in OFFBOARD (GUIDED) and armed: from
        the air as it is, by the autopilot's takeoff (then planned again from where the drones
        hover), or by an offboard climb from the ground."""
        ctx = self.ctx
        if ctx.airborne_start:
            self._start_stream()
            await fleet_ops.enter_offboard(ctx)
        elif ctx.autopilot_takeoff:
            await fleet_ops.autopilot_takeoff(ctx)
            try:
                await plan_flight(ctx, airborne=True)
            except FlightError:
                await fleet_ops.hold_airborne(ctx)
                raise
            self._start_stream()
            try:
                if ctx.flavor is Flavor.ARDUPILOT:
                    await fleet_ops.stream_start_hold(ctx)  # GUIDED already: the stream leads
                else:
                    await fleet_ops.enter_offboard(ctx)  # PX4: from AUTO.LOITER
            except FlightError:
                await fleet_ops.hold_all(ctx, ctx.abort_reason or "offboard failed")
                raise
        else:
            self._start_stream()
            await fleet_ops.arm_sequence(ctx)

    async def _end_at_goals(self) -> None:
        """Arrived (or not): land or hold as ``on_arrival`` says; not arrived is an error."""
        cfg = self.ctx.config
        far = self._not_arrived()
        released = [a.id for a in self.ctx.agents if a.released]
        if released:
            self.ctx.say(
                f"{', '.join(released)}: lost in flight, left to its own failsafe (the "
                "autopilot's job): not commanded since the loss"
            )
        if cfg.on_arrival == "land":
            errors = await fleet_ops.land_all(self.ctx)
            if errors:
                raise FlightError(Outcome.ABORTED, "landing: " + "; ".join(errors))
        else:
            await fleet_ops.hold_all(self.ctx, "arrived")
        lost = "".join(f"; {d}: link lost in flight, left to its failsafe" for d in released)
        if far:
            raise FlightError(
                Outcome.NOT_ARRIVED,
                f"not arrived (farther than {cfg.arrival_tolerance:g} m from the goal after "
                f"settling): {', '.join(far)}{lost}",
            )
        if lost:
            raise FlightError(Outcome.NOT_ARRIVED, "not arrived: " + lost.removeprefix("; "))

    async def _follow(self) -> bool:
        """Start the mission clock, follow the plan, settle at the goals: True on arrival,
        False on an abort (the fleet's setpoints frozen)."""
        ctx = self.ctx
        assert ctx.stream is not None and ctx.plan is not None
        self._check_at_start()
        if ctx.aborted:
            return False
        ctx.stream.start()
        ctx.monitoring = True
        for a in ctx.agents:
            a.set_stage(Stage.FOLLOWING)
        ctx.say(f"mission clock started ({ctx.plan.t_end:.2f} s of plan)")
        replanner = self.replanner
        task = None
        live = self._feed is not None or self._traffic is not None or ctx.on_drift is not None
        live = live or ctx.on_lost is not None or ctx.mission.planner.horizon is not None
        if (replanner.instants or live) and not ctx.resumed:
            task = asyncio.create_task(replanner.run(), name="replanner")
        try:
            while not ctx.stream.finished and not ctx.aborted:
                await ctx.sleep_sim(0.1)
        finally:
            if task is not None:
                await stop_task(task)
        if not ctx.aborted:
            for a in ctx.agents:
                if not a.released:  # a lost one stays "link lost"
                    a.set_stage(Stage.SETTLING)
            if not await ctx.sleep_sim(ctx.config.settle_time):
                self._measure_arrival()
        return not ctx.aborted

    def _check_at_start(self) -> None:
        """The mission clock starts only with every drone within e of its start state (it has
        been holding there for the start hold); otherwise the fleet holds."""
        ctx = self.ctx
        e = ctx.tracking_tolerance
        if not e or ctx.stream is None or ctx.stream.started or ctx.plan is None:
            return
        for a in ctx.agents:
            p = a.fleet_position(ctx.fleet_frame)
            tr = ctx.plan.trajectory(a.id)
            d = math.inf if p is None else float(np.linalg.norm(p - tr.position(tr.t_start)))
            if d > e:
                ctx.request_abort(
                    f"{a.id} is {d:.2f} m from its start state (> e = {e:g} m): the mission "
                    "clock does not start"
                )
                return

    # -- after an abort ----------------------------------------------------------------------
    async def _after_abort(self) -> bool:
        """The fleet holds; apply the policies. A lost link that comes back within
        ``link_return_timeout``: ``on_link_return`` resume (True: a new plan is streaming, every
        drone in offboard) or land; any other abort: ``on_abort`` (hold or land). False ends the
        flight with the abort's outcome and reason."""
        ctx, cfg = self.ctx, self.ctx.config
        lost = [a for a in ctx.agents if a.stage is Stage.LOST and not a.released]
        if lost and ctx.abort_outcome is Outcome.ABORTED and cfg.on_link_return != "hold":
            names = ", ".join(a.id for a in lost)
            ctx.say(
                f"waiting up to {cfg.link_return_timeout:g} s for {names} "
                f"(on_link_return: {cfg.on_link_return})"
            )
            if not await self._links_back(lost):
                ctx.abort_reason += f"; {names} not back within {cfg.link_return_timeout:g} s"
                return False
            if cfg.on_link_return == "resume":
                try:
                    await self._resume()
                    return True
                except FlightError as exc:
                    ctx.say(f"cannot resume: {exc}; landing")
                    ctx.abort_reason += f"; cannot resume ({exc})"
                    await fleet_ops.hold_all(ctx, str(exc))
            ctx.abort_reason += "; link back: the fleet lands"
            land = True
        else:
            land = cfg.on_abort == "land"
            if cfg.on_abort == "rtl":  # the autopilots' own return to launch
                errors = await fleet_ops.rtl_all(ctx)
                if errors:
                    ctx.abort_reason += "; return to launch: " + "; ".join(errors)
        if land:
            errors = await fleet_ops.land_all(ctx)
            if errors:
                ctx.abort_reason += "; landing: " + "; ".join(errors)
        return False

    async def _links_back(self, lost: list[DroneAgent]) -> bool:
        """Wait until every ``lost`` drone is heard again (True) or the timeout (False)."""
        cfg = self.ctx.config
        deadline = time.monotonic() + cfg.wall(cfg.link_return_timeout)
        fresh = max(cfg.wall(cfg.position_timeout), preflight.MIN_POSITION_TIMEOUT)

        def back(a: DroneAgent) -> bool:
            seen = a.link.state.position_time
            return a.link.alive and seen is not None and time.monotonic() - seen < fresh

        while not all(back(a) for a in lost):
            if time.monotonic() > deadline:
                return False
            await asyncio.sleep(min(0.1, cfg.wall(0.1)))
        for a in lost:
            a.set_stage(Stage.HOLDING, f"link back, mode {a.link.state.mode}")
        return True

    async def _resume(self) -> None:
        """Plan from the measured (airborne, at rest) states to the goals and enter offboard
        again; a FlightError if a drone is not airborne or no plan is certified."""
        ctx = self.ctx
        if any(a.released for a in ctx.agents):  # out of the plan and the mission
            raise FlightError(Outcome.ABORTED, "a drone was released to its failsafe")
        await fleet_ops.wait_still(ctx, ctx.agents, ctx.config.takeoff_timeout)
        down = [a.id for a in ctx.agents if not a.airborne]
        if down:
            raise FlightError(Outcome.ABORTED, f"not airborne: {', '.join(down)}")
        await plan_resume(ctx)
        ctx.resumed = True
        ctx.clear_abort()
        self._start_stream()
        await fleet_ops.enter_offboard(ctx)

    # -- arrival -----------------------------------------------------------------------------
    def _measure_arrival(self) -> None:
        """After settling: "arrived" within ``arrival_tolerance`` of the goal, measured
        before any landing starts; "not arrived" otherwise (or without a position)."""
        tol = self.ctx.config.arrival_tolerance
        for a in self.ctx.agents:
            if a.released:
                continue  # lost in flight: it stays "link lost"
            meas = a.fleet_position(self.ctx.fleet_frame)
            if meas is not None:
                a.arrival_error = float(np.linalg.norm(meas - np.asarray(a.drone.goal.position)))
            if a.arrival_error is not None and a.arrival_error <= tol:
                a.set_stage(Stage.ARRIVED, f"{a.arrival_error:.2f} m from its goal")
            else:
                far = "no position" if a.arrival_error is None else f"{a.arrival_error:.2f} m"
                a.set_stage(Stage.NOT_ARRIVED, f"{far} from its goal > {tol:g} m")

    def _not_arrived(self) -> list[str]:
        return [
            f"{a.id} {a.arrival_error:.2f} m" if a.arrival_error is not None else a.id
            for a in self.ctx.agents
            if a.stage is Stage.NOT_ARRIVED
        ]


# ------------------------------------------------------------------------------- entry


async def fly_mission(
    mission: Mission,
    config: FlightConfig | None = None,
    say: Say | None = None,
    handle_signals: bool = False,
    status: bool = False,
) -> FlightResult:
    """Fly ``mission``; with ``handle_signals``, Ctrl-C / SIGTERM hold the fleet and a second
    one cancels at once; with ``status``, a live table in a terminal (event lines elsewhere),
    instead of ``say``; with ``config.http``, the live view in a browser (:mod:`gcs_bezier.web`)."""
    from ..web import LiveView, tee

    view = LiveView.from_config(config)
    if status:
        holder: list[FlightService] = []
        display = StatusDisplay(lambda: holder[0].snapshot())
        service = FlightService(mission, config, tee(view, display.say))
        holder.append(service)
        async with display:
            return await _serve_and_run(view, service, handle_signals)
    return await _serve_and_run(
        view, FlightService(mission, config, tee(view, say)), handle_signals
    )


async def _serve_and_run(
    view: LiveView | None, service: FlightService, signals: bool
) -> FlightResult:
    """The flight, with ``view`` served while it lasts (its address taken: not ready, nothing
    connected)."""
    from ..web import serving

    try:
        async with serving(view, service):
            return await _run_service(service, signals)
    except FlightError as exc:
        service.ctx.log.close()
        return FlightResult(outcome=exc.outcome, reason=str(exc))


async def _run_service(service: FlightService, handle_signals: bool) -> FlightResult:
    if not handle_signals:
        return await service.run()
    loop = asyncio.get_running_loop()
    task = asyncio.current_task()
    hits = 0

    def on_signal(name: str) -> None:
        nonlocal hits
        hits += 1
        if hits == 1 and service.commanding:
            service.request_abort(f"{name}: the operator stopped the flight", Outcome.INTERRUPTED)
        elif task is not None:  # nothing commanded yet, or the second signal: stop at once
            service.say(f"{name}: exiting at once")
            task.cancel()

    sigs = []
    for sig in (signal.SIGINT, signal.SIGTERM):
        try:
            loop.add_signal_handler(sig, on_signal, sig.name)
        except (ValueError, RuntimeError, NotImplementedError):  # not the main thread, Windows
            continue
        sigs.append(sig)
    try:
        return await service.run()
    finally:
        for sig in sigs:
            loop.remove_signal_handler(sig)
