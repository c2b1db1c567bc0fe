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
(:meth:`FlightService.request_abort`, Ctrl-C / SIGTERM in the CLI) does the same.

Times: plan and mission times are *sim* seconds, i.e. wall seconds times ``speed_factor``
(1 against real vehicles; the mock's speed factor in tests). Link timeouts are wall seconds.
"""

from __future__ import annotations

import asyncio
import itertools
import math
import signal
import time
from typing import Any

import numpy as np

from ..frames import FleetFrame, FrameError
from ..link import DroneLink, Flavor, LinkError, LinkTimeout
from ..mission import Mission
from ..plan import Plan, min_pair_distance
from ..planner.fleet import plan_mission
from ..streaming import MAX_RATE_HZ, SetpointStream
from .agent import DroneAgent
from .config import (
    EXIT_ABORTED,
    EXIT_INTERRUPTED,
    EXIT_NO_PLAN,
    EXIT_NOT_ARRIVED,
    EXIT_NOT_READY,
    EXIT_OK,
    EXIT_SAFETY,
    EXIT_USAGE,
    DroneSummary,
    FlightConfig,
    FlightError,
    FlightResult,
    Say,
    Stage,
)
from .lag import DEFAULT_TRACKING_TOLERANCE, setpoint_lead
from .log import FlightLog
from .plans import concat_plans, plan_between, plan_or_fail, sub_mission
from .status import DroneRow, FleetStatus, StatusDisplay
from .vehicle_limits import check_limits, clamped, read_vehicle_limits

MIN_POSITION_TIMEOUT = 0.3  # wall s: a busy event loop must not look like a silent link
PREARM_WAIT = 5.0  # wall s a ready drone may take to pass its arming checks
POSITION_MSG_ID = 32  # LOCAL_POSITION_NED
MONITOR_PERIOD = 0.05  # wall s between checks of links, modes, geofence and separation
# each flavor's timeout after which a vehicle stops by itself when setpoints stop coming
SETPOINT_LOSS_PARAM = {Flavor.PX4: "COM_OF_LOSS_T", Flavor.ARDUPILOT: "GUID_TIMEOUT"}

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
        self.mission = mission
        # a tracking limit the user gave; otherwise the tracking budget e is the limit
        self._explicit_tracking_limit = (
            config is not None and config.max_tracking_error is not None
        ) or "max_tracking_error" in mission.model_fields_set
        self.config = (config or FlightConfig()).resolved(mission)
        self.tracking_tolerance: float | None = None  # e (after preflight)
        self.tracking_limit = float(self.config.max_tracking_error or math.inf)
        self.safety_violation = False
        self._print = say or (lambda line: print(line, flush=True))
        self.log = FlightLog(self.config.log_dir)
        self.frame: FleetFrame | None = None
        self.agents: list[DroneAgent] = []
        self.stream: SetpointStream | None = None
        self.plan: Plan | None = None
        self.mission_start = 0.0
        self.min_separation = math.inf
        self._abort: asyncio.Event | None = None
        self._abort_reason = ""
        self._abort_status = EXIT_ABORTED
        self._monitoring = False
        self._stream_task: asyncio.Task[None] | None = None
        self._t_clock: float | None = None
        self.flavor: Flavor | None = None  # the fleet's autopilot flavor (after preflight)
        self.airborne_start = False  # every drone already flying (after preflight)
        self.note = ""  # the latest event line

    # -- output ------------------------------------------------------------------------------
    def say(self, line: str) -> None:
        self.note = line
        self._print(f"fly: {line}")
        self.log.write("event", text=line)

    def _status_time(self) -> float | None:
        """Mission time for the display, held at the plan's end once there."""
        assert self.stream is not None
        t = self.stream.mission_time()
        return None if t is None else min(t, self.plan.t_end) if self.plan is not None else t

    def snapshot(self) -> FleetStatus:
        """What the live status display shows (:mod:`.status`)."""
        rates = self.stream.measured_rates() if self.stream is not None else {}
        rows = []
        for a in self.agents:
            st = a.link.state
            age = st.heartbeat_age()
            if a.link.alive:
                link = "ok"
            else:
                link = f"lost {age:.1f} s" if math.isfinite(age) else "waiting"
            pos = a.fleet_position(self.frame) if self.frame is not None else None
            rows.append(
                DroneRow(
                    id=a.id,
                    link=link,
                    mode=st.mode or "-",
                    armed=st.armed,
                    stage=a.stage.value,
                    position=None if pos is None else (float(pos[0]), float(pos[1]), float(pos[2])),
                    tracking_error=a.tracking_error if a.stage is Stage.FOLLOWING else None,
                    setpoint_rate=rates.get(a.id),
                )
            )
        started = self.stream is not None and self.stream.started
        return FleetStatus(
            mission=self.mission.name,
            mission_time=self._status_time() if started else None,
            plan_end=self.plan.t_end if self.plan is not None else None,
            drones=rows,
            min_separation=self.min_separation if math.isfinite(self.min_separation) else None,
            safety_distance=float(self.mission.limits.safety_distance),
            note=self.note,
        )

    # -- abort -------------------------------------------------------------------------------
    def request_abort(self, reason: str, status: int = EXIT_ABORTED) -> None:
        """Stop the flight: the fleet holds (frozen setpoints, then hold mode) and run returns."""
        if self._abort is None or self._abort.is_set():
            return
        self._abort_reason, self._abort_status = reason, status
        if self.stream is not None:
            self.stream.freeze_all()
        self.say(f"ABORT: {reason}; the fleet holds")
        self._abort.set()

    # -- run ---------------------------------------------------------------------------------
    async def run(self) -> FlightResult:
        """The whole sequence; never raises for flight problems (see ``status``)."""
        self._abort = asyncio.Event()
        status, reason = EXIT_OK, ""
        flight_time = None
        try:
            self._check_mission()
            await self._connect()
            self._preflight()
            await self._check_vehicle_limits()
            self._resolve_budget()
            await self._check_failsafes()
            await self._plan(airborne=self.airborne_start)
            if self.config.dry_run:
                self.say("dry run: nothing armed")
            else:
                t0 = time.monotonic()
                await self._fly()
                flight_time = time.monotonic() - t0
        except FlightError as exc:
            status, reason = exc.status, str(exc)
            self.say(f"error: {reason}")
        except asyncio.CancelledError:
            status, reason = EXIT_INTERRUPTED, "cancelled"
            raise
        finally:
            await self._shutdown()
        if self.safety_violation and status != EXIT_SAFETY:
            # whatever came after it (even arrival), the flight broke its promise
            status, reason = EXIT_SAFETY, "; ".join(
                x for x in ("safety violation (measured separation below R)", reason) if x
            )
        result = FlightResult(
            status=status,
            reason=reason,
            drones={
                a.id: DroneSummary(
                    a.id,
                    a.stage.value,
                    a.arrival_error,
                    a.max_tracking_error,
                    self.stream.stats().setpoints.get(a.id, 0) if self.stream else 0,
                )
                for a in self.agents
            },
            min_separation=self.min_separation if math.isfinite(self.min_separation) else None,
            plan=self.plan,
            mission_start=self.mission_start if self.plan is not None else None,
            flight_time=flight_time,
            tracking_tolerance=self.tracking_tolerance,
        )
        self.log.write("summary", lines=result.lines(self.mission.limits.safety_distance))
        self.log.close()
        return result

    async def _shutdown(self) -> None:
        if self.stream is not None:
            self.stream.stop()
        if self._stream_task is not None:
            self._stream_task.cancel()
            try:
                await self._stream_task
            except (asyncio.CancelledError, Exception):
                pass
        await asyncio.gather(*(a.link.close() for a in self.agents), return_exceptions=True)

    # -- steps -------------------------------------------------------------------------------
    def _check_mission(self) -> None:
        m = self.mission
        if m.origin is None:
            raise FlightError(
                EXIT_USAGE,
                f"mission {m.name!r} has no origin: flying needs the geodetic origin of the "
                "fleet frame (origin: {lat, lon, alt})",
            )
        if m.dims != 3:
            raise FlightError(EXIT_USAGE, f"mission {m.name!r} is 2-D: flying needs dims: 3")
        missing = [d.id for d in m.drones if not d.link]
        if missing:
            raise FlightError(EXIT_USAGE, f"drones without a link URL: {', '.join(missing)}")
        if any(o.moving for o in m.obstacles):
            raise FlightError(
                EXIT_USAGE, "moving obstacles are not supported by fly yet (transition timing)"
            )
        self.frame = FleetFrame.from_origin(m.origin)

    async def _connect(self) -> None:
        cfg = self.config
        for i, d in enumerate(self.mission.drones):
            try:
                link = DroneLink(
                    d.link,
                    system_id=d.system_id,
                    ground_system_id=cfg.ground_system_id,
                    link_timeout=cfg.link_loss_timeout,
                    clock_rate=cfg.speed_factor,
                    signing_key=cfg.signing_key,
                    allow_unsigned=cfg.allow_unsigned,
                )
            except LinkError as exc:
                raise FlightError(EXIT_USAGE, f"{d.id}: {exc}") from None
            agent = DroneAgent(i, d, link, self.say, self.log)
            link.conn.add_handler(lambda m, drone=d.id: self.log.telemetry(drone, m))
            link.conn.add_handler(
                lambda m, a=agent: self._on_position(a)
                if m.get_msgId() == POSITION_MSG_ID
                else None
            )
            self.agents.append(agent)
        for a in self.agents:
            try:
                await a.link.open()
            except LinkError as exc:
                raise FlightError(EXIT_NOT_READY, f"{a.id}: {exc}") from None
            a.set_stage(Stage.CONNECTING, a.drone.link)

        async def ready(a: DroneAgent) -> str | None:
            try:
                await a.link.wait_ready(timeout=cfg.connect_timeout)
            except LinkError as exc:
                a.set_stage(Stage.FAILED, "not ready")
                return f"{a.id}: {exc}"
            try:  # ArduCopter passes its arming checks ~1 s after its position appears
                await a.link.wait_until(
                    lambda s: s.prearm_ok is not False, PREARM_WAIT, "pre-arm checks"
                )
            except LinkTimeout:
                pass  # preflight says so
            a.set_stage(Stage.READY, f"{a.link.flavor.value}, mode {a.link.state.mode}")
            return None

        errors = [e for e in await asyncio.gather(*(ready(a) for a in self.agents)) if e]
        if errors:
            raise FlightError(EXIT_NOT_READY, "\n  ".join(["not ready:", *errors]))

    def _preflight(self) -> None:
        assert self.frame is not None
        cfg = self.config
        problems = []
        for a in self.agents:
            s = a.link.state
            why = []
            if a.link.flavor not in (Flavor.PX4, Flavor.ARDUPILOT):
                why.append(f"flavor {a.link.flavor.value}: only PX4 and ArduPilot are supported")
            if s.armed and not self._in_air(a):
                why.append("armed on the ground: disarm it, or take it off first")
            if s.prearm_ok is False:
                why.append("not armable (pre-arm checks fail)")
            if s.battery_remaining is not None and s.battery_remaining < cfg.min_battery:
                why.append(f"battery {s.battery_remaining:.0f}% < {cfg.min_battery:g}%")
            if s.velocity is not None and float(np.linalg.norm(s.velocity)) > cfg.max_start_speed:
                why.append(f"moving ({np.linalg.norm(s.velocity):.2f} m/s): must be at rest")
            try:
                a.offset = self.frame.check_origin(s.origin, cfg.max_origin_distance)
                a.origin = s.origin
            except FrameError as exc:
                why.append(str(exc))
            if why:
                problems.append(f"{a.id}: {'; '.join(why)}")
                a.set_stage(Stage.FAILED, "preflight")
            else:
                a.set_stage(Stage.PREFLIGHT_OK, f"origin offset {np.round(a.offset, 2).tolist()}")
        if not problems:
            problems = self._preflight_fleet()
        if problems:
            raise FlightError(EXIT_NOT_READY, "\n  ".join(["preflight failed:", *problems]))
        flavors = {a.link.flavor for a in self.agents}
        if len(flavors) > 1:
            names = ", ".join(f"{a.id} {a.link.flavor.value}" for a in self.agents)
            raise FlightError(
                EXIT_NOT_READY, f"preflight failed: mixed autopilot flavors ({names})"
            )
        self.flavor = flavors.pop()
        if self.autopilot_takeoff and not self.airborne_start:
            self._check_vertical_climb()

    @property
    def autopilot_takeoff(self) -> bool:
        """The drones take off with the autopilot's own NAV_TAKEOFF (ArduPilot always; PX4
        unless ``px4_takeoff`` is "offboard"), then the plan starts from where they hover."""
        return self.flavor is Flavor.ARDUPILOT or self.config.px4_takeoff == "autopilot"

    async def _check_vehicle_limits(self) -> None:
        """Read each drone's own speed / acceleration / tilt limits; refuse a mission that
        asks for more (or, with ``clamp_limits``, plan within the fleet's smallest)."""
        limits = await asyncio.gather(
            *(read_vehicle_limits(a.link, timeout=1.0, retries=5) for a in self.agents)
        )
        by_id = {a.id: vl for a, vl in zip(self.agents, limits, strict=True)}
        for drone, vl in by_id.items():
            self.log.write("vehicle_limits", drone, lines=vl.lines())
        if self.config.clamp_limits:
            try:
                new, notes = clamped(self.mission.limits, by_id)
            except ValueError as exc:
                raise FlightError(EXIT_NOT_READY, f"preflight failed: {exc}") from None
            for note in notes:
                self.say(f"clamp limits: {note}")
            self.mission = self.mission.model_copy(update={"limits": new})
        problems = [
            p for d, vl in by_id.items() for p in check_limits(d, self.mission.limits, vl)
        ]
        if problems:
            problems.append("lower the mission's limits, or fly with --clamp-limits")
            raise FlightError(
                EXIT_NOT_READY, "\n  ".join(["preflight failed: vehicle limits:", *problems])
            )

    def _resolve_budget(self) -> None:
        """The tracking budget e: the mission's ``limits.tracking_tolerance``, else what the
        fleet's autopilot tracks to (service/lag.py). Plans are certified R + 2e apart; a
        drone measured farther than e from its plan makes the fleet hold."""
        assert self.flavor is not None
        lim = self.mission.limits
        e = lim.tracking_tolerance
        source = "the mission's"
        if e is None:
            e = DEFAULT_TRACKING_TOLERANCE.get(self.flavor, 0.5)
            source = f"the {self.flavor.value} default"
            self.mission = self.mission.model_copy(
                update={"limits": lim.model_copy(update={"tracking_tolerance": e})}
            )
        self.tracking_tolerance = float(e)
        if not self._explicit_tracking_limit and e > 0:
            self.tracking_limit = float(e)
        r = float(lim.safety_distance)
        self.say(
            f"tracking budget e = {e:g} m ({source}): plans certified {r + 2 * e:g} m apart "
            f"(R {r:g} m + 2e); the fleet holds when a drone is {self.tracking_limit:g} m off "
            "its plan, and a measured separation below R is a safety violation"
        )
        self.log.write("budget", safety_distance=r, tracking_tolerance=e,
                       tracking_limit=self.tracking_limit)  # fmt: skip

    def loss_detection_time(self) -> float:
        """Sim seconds from a drone's last position to the fleet holding, at worst."""
        cfg = self.config
        stale = max(cfg.wall(cfg.position_timeout), MIN_POSITION_TIMEOUT)
        return (stale + MONITOR_PERIOD) * cfg.speed_factor

    async def _check_failsafes(self) -> None:
        """Read each drone's setpoint-loss timeout (PX4 COM_OF_LOSS_T, ArduPilot GUID_TIMEOUT)
        and warn where it is shorter than the service needs to see a lost link: that drone
        would stop by itself while the others still fly their plan (docs/operations.md)."""
        assert self.flavor is not None
        name = SETPOINT_LOSS_PARAM[self.flavor]
        need = self.loss_detection_time()

        async def one(a: DroneAgent) -> None:
            try:
                value = await a.link.read_param(name, timeout=0.5)
            except LinkError as exc:
                self.say(f"{a.id}: could not read {name} ({exc}); check it is > {need:.2f} s")
                return
            self.log.write("param", a.id, name=name, value=value)
            if value < need:
                self.say(
                    f"warning: {a.id}: {name} = {value:g} s is shorter than the {need:.2f} s "
                    "the service needs to see a lost link: on a link loss it would stop while "
                    f"the others fly on; raise {name}"
                )

        await asyncio.gather(*(one(a) for a in self.agents))

    def _preflight_fleet(self) -> list[str]:
        """All drones airborne (then no climb: the plan starts where they hover) or all on the
        ground; each inside the geofence, or on the ground under it with its takeoff point
        inside."""
        assert self.frame is not None
        cfg, fence = self.config, self.mission.geofence
        in_air = [self._in_air(a) for a in self.agents]
        if any(in_air) and not all(in_air):
            up = ", ".join(a.id for a, f in zip(self.agents, in_air, strict=True) if f)
            return [f"{up} airborne, the others on the ground: a fleet starts all up or all down"]
        self.airborne_start = all(in_air)
        if self.airborne_start:
            self.say("every drone is airborne: no climb, the plan starts where they hover")
        if fence is None:
            return []
        problems = []
        for a in self.agents:
            p = a.fleet_position(self.frame)
            assert p is not None
            where = np.round(p, 2).tolist()
            if self.airborne_start:
                if not fence.contains(p):
                    problems.append(f"{a.id}: outside the geofence at {where}")
                continue
            ground = float(a.link.state.position[2])  # type: ignore[index]
            up = p.copy()
            up[2] -= max(0.0, float(cfg.takeoff_altitude or 0.0) + ground)
            if not fence.contains(np.r_[p[:2], fence.min[2]]) or p[2] < fence.min[2]:
                problems.append(f"{a.id}: outside the geofence at {where}")
            elif not fence.contains(up):
                problems.append(
                    f"{a.id}: its takeoff point {np.round(up, 2).tolist()} is outside the "
                    f"geofence (z from {fence.min[2]:g} to {fence.max[2]:g}): change "
                    "takeoff_altitude or the geofence"
                )
        return problems

    def _check_vertical_climb(self) -> None:
        """NAV_TAKEOFF climbs straight up, outside any plan: safe only when every pair stands
        at least R apart horizontally (the distance then never drops below it)."""
        assert self.frame is not None
        r = self.mission.limits.safety_distance
        pos = [a.fleet_position(self.frame) for a in self.agents]
        for (a, p), (b, q) in itertools.combinations(zip(self.agents, pos, strict=True), 2):
            if p is None or q is None:
                continue
            d = float(np.linalg.norm(p[:2] - q[:2]))
            if d < r:
                raise FlightError(
                    EXIT_NOT_READY,
                    f"preflight failed: {a.id} and {b.id} stand {d:.2f} m apart, less than "
                    f"R = {r:g} m: {self.flavor.value}'s vertical NAV_TAKEOFF climb would not be "
                    "separated",
                )

    async def _plan(self, airborne: bool = False) -> None:
        """Climb + transition from the measured states, then the mission; all certified.

        With the autopilot's takeoff: no climb piece (NAV_TAKEOFF does it); before takeoff the
        transition starts from the expected airborne states, with ``airborne`` from the
        measured ones."""
        assert self.frame is not None
        cfg, m = self.config, self.mission
        measured = np.array([a.fleet_position(self.frame) for a in self.agents], dtype=float)
        local_down = np.array([a.link.state.position[2] for a in self.agents], dtype=float)
        climb = np.maximum(0.0, cfg.takeoff_altitude + local_down)  # m to climb, per drone
        if airborne:
            climb[:] = 0.0
        above = measured.copy()
        above[:, 2] -= climb
        mission_start = np.array([d.start.position for d in m.drones], dtype=float)
        pieces: list[Plan] = []
        if self.autopilot_takeoff and not airborne and np.any(climb > 0):
            self.say(
                f"{self.flavor.value}: NAV_TAKEOFF to {cfg.takeoff_altitude:g} m first; planning "
                "from the expected airborne states (planned again from the measured ones after "
                "takeoff)"
            )
        elif np.any(climb > 0):
            self.say(f"planning the climb to {cfg.takeoff_altitude:g} m")
            piece = await self._plan_piece(
                "climb",
                "climb from the measured states",
                measured,
                above,
                floor=measured[:, 2] - self._ground_down() + 0.05,
                floor_down=float(np.max(measured[:, 2])) + 0.01,
            )
            pieces.append(piece)
        if float(np.max(np.linalg.norm(above - mission_start, axis=1))) > 0.05:
            self.say("planning the transition to the mission start states")
            pieces.append(
                await self._plan_piece(
                    "transition", "transition to the mission start states", above, mission_start
                )
            )
        self.mission_start = sum(p.t_end for p in pieces)
        self.say("planning the mission")
        res = await asyncio.to_thread(plan_mission, m)
        pieces.append(plan_or_fail(res, "mission"))
        self.plan = concat_plans(m.name, pieces)
        self.log.write("plan", plan=self.plan.to_dict(), mission_start=self.mission_start)
        if not airborne:
            for a in self.agents:
                a.set_stage(Stage.PLANNED)
        self.say(
            f"plan certified: {len(pieces)} piece(s), {self.plan.t_end:.2f} s "
            f"(mission part from t = {self.mission_start:.2f} s)"
        )

    async def _plan_piece(
        self,
        label: str,
        what: str,
        starts: np.ndarray,
        goals: np.ndarray,
        floor: np.ndarray | None = None,
        floor_down: float | None = None,
    ) -> Plan:
        """A certified minimum-time piece between two fleet states, planned off the event loop,
        every drone above ``floor`` (its largest local down; default: ``min_transit_altitude``
        up); ``floor_down`` lowers the geofence floor (:func:`~.plans.sub_mission`)."""
        m = self.mission
        ceiling_down = None
        if floor is None:
            floor = np.full(len(self.agents), -self.config.min_transit_altitude)
            # a geofence floor near the ground would let the piece dip below the transit
            # altitude: keep its floor above it (the budget shrinks the fence by e again)
            e = self.tracking_tolerance or 0.0
            ceiling_down = float(np.min(self._ground_down() + floor)) + e
        plan = await asyncio.to_thread(
            plan_between, m, what, f"{m.name}-{label}", starts, goals, floor_down, ceiling_down
        )
        if ceiling_down is None:
            self._check_floor(plan, floor, label)
        # else the exact checker certified the piece inside the geofence floor (its control
        # points may come lower: the hull is conservative, the curve is not)
        return plan

    def _ground_down(self) -> np.ndarray:
        """Each drone's ground (its local origin) as fleet-frame down."""
        return np.array([a.offset[2] for a in self.agents])

    def _check_floor(self, plan: Plan, max_local_down: np.ndarray, what: str) -> None:
        """Every control point (hence, by the convex hull, the curve) above the floor."""
        ground = self._ground_down()
        for i, a in enumerate(self.agents):
            tr = plan.trajectory(a.id)
            low = max(float(np.max(s.control_points[:, 2])) for s in tr.segments) - ground[i]
            if low > max_local_down[i] + 1e-9:
                raise FlightError(
                    EXIT_NO_PLAN,
                    f"no plan for the {what}: {a.id} would come down to {-low:.2f} m above "
                    f"its ground (floor {-max_local_down[i]:.2f} m)",
                )

    # -- flight ------------------------------------------------------------------------------
    def _send(
        self, drone: str, t: float | None, pos: np.ndarray, vel: np.ndarray, acc: np.ndarray
    ) -> None:
        """SetpointStream callback: fleet frame -> the drone's local NED, one setpoint."""
        assert self.frame is not None
        a = self.agents_by_id[drone]
        local = self.frame.to_drone_local(pos, a.origin, a.projection)
        a.link.send_setpoint_local_ned(a.link.boot_ms(), local, vel, acc)
        self.log.write("setpoint", drone, t_plan=t, fleet=pos, local=local, vel=vel, acc=acc)

    def _on_position(self, a: DroneAgent) -> None:
        """Every LOCAL_POSITION_NED, where it arrives: tracking against the plan and the
        separation from the others at the instant it was measured."""
        if a.stage is Stage.FOLLOWING:
            self._measure_tracking(a)
        if self._monitoring:
            self._check_separation(a)

    def _check_separation(self, a: DroneAgent) -> None:
        """The distance from ``a`` (as it measured itself) to every other drone at that instant;
        below R: a safety violation, the fleet holds, the exit status says so."""
        assert self.frame is not None
        st = a.link.state
        p = a.fleet_position(self.frame)
        if p is None or st.position_measured is None or len(self.agents) < 2:
            return
        others = [b for b in self.agents if b is not a]
        q = [b.fleet_position_at(self.frame, st.position_measured, self.config.speed_factor)
             for b in others]  # fmt: skip
        known = [(b, x) for b, x in zip(others, q, strict=True) if x is not None]
        if not known:
            return
        dist = np.linalg.norm(np.array([x for _b, x in known]) - p, axis=1)
        k = int(np.argmin(dist))
        d = float(dist[k])
        self.min_separation = min(self.min_separation, d)
        r = float(self.mission.limits.safety_distance)
        if d < r and not self.safety_violation:
            self.safety_violation = True
            b = known[k][0]
            why = f"safety violation: {a.id} and {b.id} measured {d:.2f} m apart < R = {r:g} m"
            self.log.write("safety", a.id, other=b.id, distance=d, safety_distance=r)
            self.request_abort(why, EXIT_SAFETY)

    def _measure_tracking(self, a: DroneAgent) -> None:
        """|measured - planned| at the instant the vehicle measured (its boot clock), once per
        LOCAL_POSITION_NED: not against the setpoint of now, which a late message would make
        look like the drone falling behind."""
        assert self.frame is not None and self.plan is not None
        st = a.link.state
        if self.stream is None or self.stream.paused or st.position_measured is None:
            return
        if st.position_measured == a.tracked_at:
            return
        a.tracked_at = st.position_measured
        t = self.stream.mission_time(st.position_measured)
        meas = a.fleet_position(self.frame)
        if t is None or meas is None or a.id in self.stream.frozen:
            return
        planned = self.plan.trajectory(a.id).position(t)
        err = float(np.linalg.norm(meas - planned))
        a.tracking_error = err
        a.max_tracking_error = max(a.max_tracking_error, err)
        self.log.write("tracking", a.id, t_plan=t, error=err)
        limit = self.tracking_limit
        if err > limit and self._monitoring:
            a.set_stage(Stage.FAILED, f"tracking error {err:.2f} m > {limit:g} m")
            self.request_abort(f"{a.id}: tracking error {err:.2f} m > {limit:g} m")

    async def _monitor(self) -> None:
        """Link loss and mode changes of any drone make the fleet hold; separation measured."""
        assert self.frame is not None
        period = MONITOR_PERIOD
        offboard = {a.id: a.link.mode_spec("offboard").name for a in self.agents}
        fence = self.mission.geofence
        stale = max(self.config.wall(self.config.position_timeout), MIN_POSITION_TIMEOUT)
        woke = time.monotonic()
        grace_until = 0.0
        while True:
            await asyncio.sleep(period)
            now = time.monotonic()
            if now - woke > 2 * period:
                # this loop itself was stalled: what the sockets hold has not been read yet, so
                # silence proves nothing until a few more periods have passed
                grace_until = now + 3 * period
            woke = now
            pos = [a.fleet_position(self.frame) for a in self.agents]
            common = [
                a.fleet_position_at(self.frame, now, self.config.speed_factor) for a in self.agents
            ]
            if all(p is not None for p in common) and len(common) > 1:
                dmin = min_pair_distance(np.asarray(common, dtype=float)[:, None, :])[0][0]
                self.min_separation = min(self.min_separation, float(dmin))
            if not self._monitoring:
                continue
            for a, p in zip(self.agents, pos, strict=True):
                seen = a.link.state.position_time
                quiet = now - seen if seen is not None else math.inf
                if not a.link.alive:
                    age = a.link.state.heartbeat_age()
                    a.set_stage(Stage.LOST, f"no HEARTBEAT for {age:.1f} s")
                    self.request_abort(f"{a.id}: link lost")
                elif quiet > stale and now >= grace_until:
                    # the drone's own offboard-loss failsafe (PX4 COM_OF_LOSS_T, 1 s) may stop
                    # it before its HEARTBEAT times out: the others must not fly on meanwhile
                    a.set_stage(Stage.LOST, f"no position for {quiet:.2f} s")
                    self.request_abort(f"{a.id}: link lost (telemetry silent)")
                elif a.link.state.mode != offboard[a.id] or not a.link.state.armed:
                    what = "disarmed" if not a.link.state.armed else f"mode {a.link.state.mode}"
                    a.hands_off = True  # whoever took it has it: no hold, no land from here
                    a.set_stage(Stage.FAILED, f"left offboard by itself: {what}")
                    self.request_abort(f"{a.id} left offboard ({what}); not forced back")
                elif fence is not None and p is not None and not fence.contains(p):
                    where = np.round(p, 2).tolist()
                    a.set_stage(Stage.FAILED, f"outside the geofence at {where}")
                    self.request_abort(f"{a.id} measured outside the geofence at {where}")
            if self._abort is not None and self._abort.is_set():
                self._monitoring = False

    async def _sleep_sim(self, sim_seconds: float) -> bool:
        """Sleep ``sim_seconds``; True if an abort came first."""
        assert self._abort is not None
        try:
            # asyncio.timeout, not wait_for: Python 3.11's wait_for loses a cancellation (the
            # second Ctrl-C) that arrives together with the abort it is waiting for
            async with asyncio.timeout(self.config.wall(sim_seconds)):
                await self._abort.wait()
        except TimeoutError:
            return False
        return True

    def _start_stream(self) -> SetpointStream:
        """The setpoint stream of ``self.plan`` (start hold until the clock starts), running."""
        assert self.plan is not None
        cfg = self.config
        wall_rate = min(MAX_RATE_HZ, max(1.0, cfg.rate_hz * cfg.speed_factor))
        self.stream = SetpointStream(
            self.plan,
            self._send,
            rate_hz=wall_rate,
            drones=[a.id for a in self.agents],
            time_scale=cfg.speed_factor,
            slip_on_stall=True,  # a stalled ground must not send the fleet racing after its plan
            lead=(
                {a.id: setpoint_lead(a.link.flavor) for a in self.agents}
                if cfg.lag_compensation
                else None
            ),
        )
        self._stream_task = asyncio.create_task(self.stream.run(), name="setpoints")
        return self.stream

    async def _fly(self) -> None:
        assert self.plan is not None and self._abort is not None
        cfg = self.config
        self.agents_by_id = {a.id: a for a in self.agents}
        monitor = asyncio.create_task(self._monitor(), name="monitor")
        try:
            if self.airborne_start:
                self._start_stream()
                await self._enter_offboard()
            elif self.autopilot_takeoff:
                await self._autopilot_takeoff()
                try:
                    await self._plan(airborne=True)
                except FlightError:
                    await self._hold_airborne()
                    raise
                self._start_stream()
                try:
                    if self.flavor is Flavor.ARDUPILOT:
                        await self._stream_start_hold()  # GUIDED already: the stream takes over
                    else:
                        await self._enter_offboard()  # PX4: from AUTO.LOITER, stream running
                except FlightError:
                    await self._hold_all(self._abort_reason or "offboard failed")
                    raise
            else:
                self._start_stream()
                await self._arm_sequence()
            while not await self._follow():
                await self._hold_all(self._abort_reason)  # whatever comes next, hold first
                if not await self._after_abort():
                    raise FlightError(self._abort_status, self._abort_reason)
            self._monitoring = False
            far = self._not_arrived()
            if cfg.on_arrival == "land":
                errors = await self._land_all()
                if errors:
                    raise FlightError(EXIT_ABORTED, "landing: " + "; ".join(errors))
            else:
                await self._hold_all("arrived")
            if far:
                raise FlightError(
                    EXIT_NOT_ARRIVED,
                    f"not arrived (farther than {cfg.arrival_tolerance:g} m from the goal after "
                    f"settling): {', '.join(far)}",
                )
        finally:
            self._monitoring = False
            monitor.cancel()
            try:
                await monitor
            except asyncio.CancelledError:
                pass

    async def _follow(self) -> bool:
        """Start the mission clock, follow the plan, settle at the goals: True on arrival,
        False on an abort (the fleet's setpoints frozen)."""
        assert self.stream is not None and self.plan is not None and self._abort is not None
        self._check_at_start()
        if self._abort.is_set():
            return False
        self._t_clock = self.stream.start()
        self._monitoring = True
        for a in self.agents:
            a.set_stage(Stage.FOLLOWING)
        self.say(f"mission clock started ({self.plan.t_end:.2f} s of plan)")
        while not self.stream.finished and not self._abort.is_set():
            await self._sleep_sim(0.1)
        if not self._abort.is_set():
            for a in self.agents:
                a.set_stage(Stage.SETTLING)
            if not await self._sleep_sim(self.config.settle_time):
                self._measure_arrival()
        return not self._abort.is_set()

    def _check_at_start(self) -> None:
        """The mission clock starts only with every drone within e of its start state (it has
        been holding there for the start hold); otherwise the fleet holds."""
        assert self.frame is not None and self.plan is not None
        e = self.tracking_tolerance
        if not e or self.stream is None or self.stream.started:
            return
        for a in self.agents:
            p = a.fleet_position(self.frame)
            start = self.plan.trajectory(a.id).position(self.plan.trajectory(a.id).t_start)
            if p is not None and float(np.linalg.norm(p - start)) > e:
                d = float(np.linalg.norm(p - start))
                self.request_abort(
                    f"{a.id} is {d:.2f} m from its start state (> e = {e:g} m): the mission "
                    "clock does not start"
                )
                return

    async def _after_abort(self) -> bool:
        """The fleet holds; apply the policies. A lost link that comes back within
        ``link_return_timeout``: ``on_link_return`` resume (True: a new plan is streaming, every
        drone in offboard) or land; any other abort: ``on_abort`` (hold or land). False ends the
        flight with the abort's status and reason."""
        cfg = self.config
        lost = [a for a in self.agents if a.stage is Stage.LOST]
        if lost and self._abort_status == EXIT_ABORTED and cfg.on_link_return != "hold":
            names = ", ".join(a.id for a in lost)
            self.say(
                f"waiting up to {cfg.link_return_timeout:g} s for {names} "
                f"(on_link_return: {cfg.on_link_return})"
            )
            if not await self._links_back(lost):
                self._abort_reason += f"; {names} not back within {cfg.link_return_timeout:g} s"
                return False
            if cfg.on_link_return == "resume":
                try:
                    await self._resume()
                    return True
                except FlightError as exc:
                    self.say(f"cannot resume: {exc}; landing")
                    self._abort_reason += f"; cannot resume ({exc})"
                    await self._hold_all(str(exc))
            self._abort_reason += "; link back: the fleet lands"
            land = True
        else:
            land = cfg.on_abort == "land"
        if land:
            errors = await self._land_all()
            if errors:
                self._abort_reason += "; landing: " + "; ".join(errors)
        return False

    async def _links_back(self, lost: list[DroneAgent]) -> bool:
        """Wait until every ``lost`` drone is heard again (True) or the timeout (False)."""
        cfg = self.config
        deadline = time.monotonic() + cfg.wall(cfg.link_return_timeout)
        fresh = max(cfg.wall(cfg.position_timeout), MIN_POSITION_TIMEOUT)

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
        assert self.frame is not None
        cfg, m = self.config, self.mission
        await self._wait_at_rest(cfg.wall(cfg.takeoff_timeout))
        down = [a.id for a in self.agents if not self._in_air(a)]
        if down:
            raise FlightError(EXIT_ABORTED, f"not airborne: {', '.join(down)}")
        self.say("resuming: planning from the measured states to the goals")
        measured = np.array([a.fleet_position(self.frame) for a in self.agents], dtype=float)
        goals = np.array([d.goal.position for d in m.drones], dtype=float)
        plan = await self._plan_piece("resume", "resumed flight to the goals", measured, goals)
        self.plan, self.mission_start = plan, 0.0
        self.log.write("plan", plan=plan.to_dict(), mission_start=0.0, resumed=True)
        self._abort = asyncio.Event()
        self._abort_reason, self._abort_status = "", EXIT_ABORTED
        self._start_stream()
        await self._enter_offboard()

    async def _wait_at_rest(self, timeout: float) -> None:
        """Until every drone reports a speed below ``max_start_speed`` (or the timeout)."""
        cfg = self.config
        deadline = time.monotonic() + timeout

        def resting(a: DroneAgent) -> bool:
            v = a.link.state.velocity
            return v is not None and float(np.linalg.norm(v)) <= cfg.max_start_speed

        while not all(resting(a) for a in self.agents) and time.monotonic() < deadline:
            await asyncio.sleep(min(0.1, cfg.wall(0.1)))

    @staticmethod
    def _in_air(a: DroneAgent) -> bool:
        """Armed and off the ground (EXTENDED_SYS_STATE where reported, else 0.3 m up)."""
        s = a.link.state
        if not s.armed:
            return False
        if s.landed_state_name:
            return s.landed_state_name == "IN_AIR"
        return s.position is not None and s.position[2] < -0.3

    async def _autopilot_takeoff(self) -> None:
        """(ArduPilot: GUIDED,) arm, NAV_TAKEOFF to ``takeoff_altitude`` (PX4: AUTO.TAKEOFF,
        then AUTO.LOITER up there) and wait until every drone is up there at rest (no
        setpoints meanwhile: they would replace the takeoff). A failure on the ground disarms
        everything; once some drone is airborne, the airborne ones hold."""
        cfg = self.config

        async def step(a: DroneAgent, action: str) -> str | None:
            if action == "guided":
                res = await a.link.set_mode("guided")
                stage = Stage.GUIDED
            elif action == "arm":
                res = await a.link.arm()
                stage = Stage.ARMED
            else:
                res = await a.link.takeoff(cfg.takeoff_altitude)
                stage = Stage.TAKEOFF
            if not res.ok:
                return f"{a.id}: {action}: {res.detail}"
            a.set_stage(stage, f"{cfg.takeoff_altitude:g} m" if action == "takeoff" else "")
            return None

        def up(s: Any) -> bool:
            if s.position is None or s.velocity is None:
                return False
            high = -s.position[2] >= cfg.takeoff_altitude - cfg.takeoff_tolerance
            return high and float(np.linalg.norm(s.velocity)) < cfg.max_start_speed

        async def airborne(a: DroneAgent) -> str | None:
            try:
                await a.link.wait_until(
                    up, cfg.wall(cfg.takeoff_timeout) + 2.0, f"{cfg.takeoff_altitude:g} m"
                )
            except LinkError as exc:
                return f"{a.id}: takeoff: {exc}"
            a.set_stage(Stage.AIRBORNE, f"{-a.link.state.position[2]:.2f} m up")
            return None

        actions = ("guided", "arm", "takeoff", "airborne")
        if self.flavor is Flavor.PX4:
            actions = actions[1:]  # arms in its hold mode; NAV_TAKEOFF switches AUTO.TAKEOFF
        for action in actions:
            if action == "airborne":
                results = await asyncio.gather(*(airborne(a) for a in self.agents))
            else:
                results = await asyncio.gather(*(step(a, action) for a in self.agents))
            errors = [e for e in results if e]
            if self._abort is not None and self._abort.is_set():
                errors.append(self._abort_reason)
            if errors:
                if action in ("guided", "arm"):
                    await self._disarm_all()
                else:
                    await self._hold_airborne()
                raise FlightError(EXIT_ABORTED, f"{action} failed: " + "; ".join(errors))

    async def _hold_airborne(self) -> None:
        """Before the stream: drones off the ground hold (BRAKE), the others are disarmed."""
        live = [a for a in self.agents if a.link.alive]
        flying = [
            a
            for a in live
            if a.link.state.armed and a.link.state.position and a.link.state.position[2] < -0.3
        ]
        grounded = [a for a in live if a.link.state.armed and a not in flying]
        await asyncio.gather(
            *(a.link.set_mode("hold") for a in flying),
            *(a.link.disarm() for a in grounded),
            return_exceptions=True,
        )
        for a in flying:
            a.set_stage(Stage.HOLDING, "hold mode")

    async def _arm_sequence(self) -> None:
        """Start hold stream >= start_hold, OFFBOARD, arm; any failure: disarm, no flight."""
        await self._stream_start_hold()
        for action in ("offboard", "arm"):
            errors = await self._switch_all(action)
            if errors:
                await self._disarm_all()
                raise FlightError(EXIT_ABORTED, f"{action} failed: " + "; ".join(errors))

    async def _enter_offboard(self) -> None:
        """Airborne and armed, the stream running: start hold >= start_hold, then OFFBOARD
        (GUIDED) on every drone, confirmed; a failure: the FlightError (the caller holds)."""
        await self._stream_start_hold()
        errors = await self._switch_all("offboard")
        if errors:
            raise FlightError(EXIT_ABORTED, "offboard failed: " + "; ".join(errors))

    async def _stream_start_hold(self) -> None:
        for a in self.agents:
            a.set_stage(Stage.STREAMING)
        if await self._sleep_sim(self.config.start_hold * 1.2):
            raise FlightError(self._abort_status, self._abort_reason)

    async def _switch_all(self, action: str) -> list[str]:
        """``offboard`` or ``arm`` on every drone at once, each confirmed from HEARTBEAT; the
        errors (an abort meanwhile is one)."""

        async def step(a: DroneAgent) -> str | None:
            res = await (a.link.set_mode("offboard") if action == "offboard" else a.link.arm())
            if not res.ok:
                return f"{a.id}: {action}: {res.detail}"
            a.set_stage(Stage.OFFBOARD if action == "offboard" else Stage.ARMED)
            return None

        errors = [e for e in await asyncio.gather(*(step(a) for a in self.agents)) if e]
        if self._abort is not None and self._abort.is_set():
            errors.append(self._abort_reason)
        return errors

    async def _disarm_all(self) -> None:
        """On the ground before the clock starts: disarm whatever got armed, then hold mode."""
        armed = [a for a in self.agents if a.link.state.armed]
        await asyncio.gather(*(a.link.disarm() for a in armed), return_exceptions=True)
        await asyncio.gather(
            *(a.link.set_mode("hold") for a in self.agents if a.link.alive),
            return_exceptions=True,
        )

    async def _hold_all(self, why: str) -> None:
        """Frozen setpoints for a moment, then the autopilot's hold mode on every drone heard."""
        assert self.stream is not None
        if why != "arrived":
            self.stream.freeze_all()
            await asyncio.sleep(self.config.wall(self.config.abort_hold_time))
        live = [a for a in self.agents if a.commandable]
        results = await asyncio.gather(
            *(a.link.set_mode("hold") for a in live), return_exceptions=True
        )
        for a, r in zip(live, results, strict=True):
            ok = not isinstance(r, BaseException) and r.ok
            if ok:
                if a.stage is not Stage.FAILED:
                    done = why == "arrived" and a.stage is not Stage.NOT_ARRIVED
                    a.set_stage(Stage.DONE if done else Stage.HOLDING, "hold mode")
            else:
                a.set_stage(Stage.FAILED, f"hold mode not confirmed: {r}")
        self.stream.stop()

    async def _land_all(self) -> list[str]:
        """LAND on every drone heard, then wait until each has disarmed; the errors."""
        assert self.stream is not None
        cfg = self.config
        live = [a for a in self.agents if a.commandable]
        results = await asyncio.gather(*(a.link.land() for a in live))
        for a, r in zip(live, results, strict=True):
            a.set_stage(Stage.LANDING if r.ok else Stage.FAILED, r.detail)
        self.stream.stop()
        errors = [
            f"{a.id}: land not confirmed" for a, r in zip(live, results, strict=True) if not r.ok
        ]

        async def landed(a: DroneAgent) -> str | None:
            try:
                await a.link.wait_until(
                    lambda s: not s.armed, cfg.wall(cfg.land_timeout) + 5.0, "disarmed"
                )
            except LinkError as exc:
                return f"{a.id}: {exc}"
            a.set_stage(Stage.DONE, "landed, disarmed")
            return None

        landing = [a for a, r in zip(live, results, strict=True) if r.ok]
        errors += [e for e in await asyncio.gather(*(landed(a) for a in landing)) if e]
        return errors

    def _measure_arrival(self) -> None:
        """After settling: "arrived" within ``arrival_tolerance`` of the goal, measured
        before any landing starts; "not arrived" otherwise (or without a position)."""
        assert self.frame is not None
        tol = self.config.arrival_tolerance
        for a in self.agents:
            meas = a.fleet_position(self.frame)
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
            for a in self.agents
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
    instead of ``say``."""
    if status:
        holder: list[FlightService] = []
        display = StatusDisplay(lambda: holder[0].snapshot())
        service = FlightService(mission, config, display.say)
        holder.append(service)
        async with display:
            return await _run_service(service, handle_signals)
    return await _run_service(FlightService(mission, config, say), handle_signals)


async def _run_service(service: FlightService, handle_signals: bool) -> FlightResult:
    if not handle_signals:
        return await service.run()
    loop = asyncio.get_running_loop()
    task = asyncio.current_task()
    hits = 0

    def on_signal(name: str) -> None:
        nonlocal hits
        hits += 1
        if hits == 1 and service.stream is not None:
            service.request_abort(f"{name}: the operator stopped the flight", EXIT_INTERRUPTED)
        elif task is not None:  # nothing armed yet, or the second signal: stop at once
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
