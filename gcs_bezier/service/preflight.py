"""Before anything is armed: the mission is flyable, every drone connects and is ready, each
passes its checks (flavor, armable, at rest, battery, origin, geofence), the mission asks no
more than the vehicles can track, the tracking budget e is fixed, and the vehicles' own
failsafes are long enough for the service to see a lost link."""

from __future__ import annotations

import asyncio
import itertools
from collections.abc import Callable
from typing import Any

import numpy as np

from ..frames import FleetFrame, FrameError
from ..link import DroneLink, Flavor, LinkError, LinkTimeout, LinkURL
from ..link.airtime import radio_warning
from ..mission import Mission
from .agent import DroneAgent
from .config import FlightConfig, FlightError, Outcome, Stage
from .context import FlightContext
from .fence import GeofenceUnusable, upload_geofence
from .lag import DEFAULT_TRACKING_TOLERANCE
from .vehicle_limits import check_limits, clamped, read_vehicle_limits

__all__ = [
    "MIN_POSITION_TIMEOUT",
    "MONITOR_PERIOD",
    "check_failsafes",
    "check_mission",
    "check_vehicle_limits",
    "connect",
    "loss_detection_time",
    "preflight",
    "resolve_budget",
    "upload_geofences",
]

MIN_POSITION_TIMEOUT = 0.3  # wall s: a busy event loop must not look like a silent link
MONITOR_PERIOD = 0.05  # wall s between checks of links, modes, geofence and separation
PREARM_WAIT = 5.0  # wall s a ready drone may take to pass its arming checks
POSITION_MSG_ID = 32  # LOCAL_POSITION_NED
# each flavor's timeout after which a vehicle stops by itself when setpoints stop coming
SETPOINT_LOSS_PARAM = {Flavor.PX4: "COM_OF_LOSS_T", Flavor.ARDUPILOT: "GUID_TIMEOUT"}
LOSS_ACTION_PARAM = "COM_OBL_RC_ACT"  # PX4's action after the offboard loss


def check_mission(mission: Mission) -> FleetFrame:
    """The fleet frame of a mission ``fly`` can fly; a FlightError (usage) saying why not."""
    m = mission
    if m.origin is None:
        raise FlightError(
            Outcome.UNUSABLE_MISSION,
            f"mission {m.name!r} has no origin: flying needs the geodetic origin of the "
            "fleet frame (origin: {lat, lon, alt})",
        )
    if m.dims != 3:
        raise FlightError(
            Outcome.UNUSABLE_MISSION, f"mission {m.name!r} is 2-D: flying needs dims: 3"
        )
    missing = [d.id for d in m.drones if not d.link]
    if missing:
        raise FlightError(
            Outcome.UNUSABLE_MISSION, f"drones without a link URL: {', '.join(missing)}"
        )
    early = [o.id for o in m.obstacles if o.moving and o.appear_at <= 0.0]
    if early:
        raise FlightError(
            Outcome.UNUSABLE_MISSION,
            f"moving obstacles known from the start ({', '.join(early)}) are not supported by "
            "fly yet (the climb and the transition come before the mission clock); one that "
            "appears later (appear_at > 0) is replanned for in flight",
        )
    if m.on_link_return == "resume" and any(o.moving for o in m.obstacles):
        raise FlightError(
            Outcome.UNUSABLE_MISSION,
            "on_link_return: resume with moving obstacles is not supported yet (a resumed "
            "flight restarts the mission clock); use land or hold",
        )
    return FleetFrame.from_origin(m.origin)


# ------------------------------------------------------------------------------- connect


async def connect(
    ctx: FlightContext,
    on_position: Callable[[DroneAgent], None],
    on_open: Callable[[DroneAgent], None] | None = None,
) -> None:
    """One DroneLink per drone, opened; every drone ready (HEARTBEAT, position, origin) and,
    where it says so, passing its pre-arm checks. ``on_position`` gets every
    LOCAL_POSITION_NED where it arrives; ``on_open`` each drone whose link just opened."""
    cfg = ctx.config
    for i, d in enumerate(ctx.mission.drones):
        assert d.link is not None  # validated: every drone has a link URL
        try:
            link = DroneLink(
                d.link,
                system_id=d.system_id,
                ground_system_id=cfg.ground_system_id,
                ground_component_id=cfg.ground_component_id,
                link_timeout=cfg.link_loss_timeout,
                clock_rate=cfg.speed_factor,
                signing_key=cfg.signing_key,
                allow_unsigned=cfg.allow_unsigned,
            )
        except LinkError as exc:
            raise FlightError(Outcome.UNUSABLE_MISSION, f"{d.id}: {exc}") from None
        agent = DroneAgent(i, d, link, ctx.say, ctx.log)

        def on_telemetry(m: Any, drone: str = d.id) -> None:
            ctx.log.telemetry(drone, m)

        def on_message(m: Any, a: DroneAgent = agent) -> None:
            if m.get_msgId() == POSITION_MSG_ID:
                on_position(a)

        link.conn.add_handler(on_telemetry)
        link.conn.add_handler(on_message)
        ctx.add_agent(agent)
    for a in ctx.agents:
        try:
            await a.link.open()
        except LinkError as exc:
            raise FlightError(Outcome.NOT_READY, f"{a.id}: {exc}") from None
        if on_open is not None:
            on_open(a)
        a.set_stage(Stage.CONNECTING, a.drone.link)
    results = await asyncio.gather(*(_ready(a, cfg) for a in ctx.agents))
    errors = [e for e in results if e]
    if errors:
        raise FlightError(Outcome.NOT_READY, "\n  ".join(["not ready:", *errors]))


async def _ready(a: DroneAgent, cfg: FlightConfig) -> str | None:
    try:
        await a.link.wait_ready(timeout=cfg.connect_timeout)
    except LinkError as exc:
        a.set_stage(Stage.FAILED, "not ready")
        return f"{a.id}: {exc}"
    try:  # ArduCopter passes its arming checks ~1 s after its position appears
        await a.link.wait_until(lambda s: s.prearm_ok is not False, PREARM_WAIT, "pre-arm checks")
    except LinkTimeout:
        pass  # preflight says so
    a.set_stage(Stage.READY, f"{a.link.flavor.value}, mode {a.link.state.mode}")
    return None


# ------------------------------------------------------------------------------- checks


def preflight(ctx: FlightContext) -> None:
    """Every drone's own checks, then the fleet's (all up or all down, geofence, one flavor,
    a vertical takeoff that stays separated); a FlightError listing every problem."""
    frame = ctx.fleet_frame
    problems = []
    for a in ctx.agents:
        why = _drone_problems(a, ctx.config)
        try:
            a.offset = frame.check_origin(a.link.state.origin, ctx.config.max_origin_distance)
            a.origin = a.link.state.origin
        except FrameError as exc:
            why.append(str(exc))
        if why:
            problems.append(f"{a.id}: {'; '.join(why)}")
            a.set_stage(Stage.FAILED, "preflight")
    if not problems:
        _level_grounds(ctx)
        problems = _fleet_problems(ctx)
    if problems:
        raise FlightError(Outcome.NOT_READY, "\n  ".join(["preflight failed:", *problems]))
    flavors = {a.link.flavor for a in ctx.agents}
    if len(flavors) > 1:
        names = ", ".join(f"{a.id} {a.link.flavor.value}" for a in ctx.agents)
        raise FlightError(Outcome.NOT_READY, f"preflight failed: mixed autopilot flavors ({names})")
    ctx.flavor = flavors.pop()
    if ctx.autopilot_takeoff and not ctx.airborne_start:
        _check_vertical_climb(ctx)
    # only once nothing failed: "preflight ok" is never said of a fleet that failed it
    for a in ctx.agents:
        a.set_stage(Stage.PREFLIGHT_OK, f"origin offset {np.round(a.offset, 2).tolist()}")
    _warn_shared_radios(ctx)


def _warn_shared_radios(ctx: FlightContext) -> None:
    """A link (a serial radio) that the drones on it would fill beyond 80 %: said, not
    refused (the rates asked for may be more than the mission needs)."""
    counts: dict[LinkURL, int] = {}
    for a in ctx.agents:
        counts[a.link.url] = counts.get(a.link.url, 0) + 1
    signed = ctx.config.signing_key is not None
    rate_hz = ctx.config.rate_hz
    assert rate_hz is not None  # the config is resolved against the mission
    for url, n in counts.items():
        why = radio_warning(url, n, rate_hz, signed)
        if why:
            ctx.say(f"warning: {why}")
            ctx.log.write("warning", None, text=why)


def duplicate_id(a: DroneAgent) -> str:
    """What to say of a drone whose system id is heard from two addresses at once."""
    return (
        f"duplicate system id {a.drone.system_id}: {a.link.duplicate_peer} (a second vehicle "
        "with the same id, or a spoofer; give every vehicle its own MAV_SYS_ID)"
    )


def _drone_problems(a: DroneAgent, cfg: FlightConfig) -> list[str]:
    s = a.link.state
    why = []
    if a.link.flavor not in (Flavor.PX4, Flavor.ARDUPILOT):
        why.append(f"flavor {a.link.flavor.value}: only PX4 and ArduPilot are supported")
    if a.link.duplicate_peer is not None:
        why.append(duplicate_id(a))
    if s.armed and not a.airborne:
        why.append("armed on the ground: disarm it, or take it off first")
    if s.prearm_ok is False:
        why.append("not armable (pre-arm checks fail)")
    if s.battery_remaining is not None and s.battery_remaining < cfg.min_battery:
        why.append(f"battery {s.battery_remaining:.0f}% < {cfg.min_battery:g}%")
    speed = a.speed()
    if speed is not None and speed > cfg.max_start_speed:
        why.append(f"moving ({speed:.2f} m/s): must be at rest")
    return why


def _level_grounds(ctx: FlightContext) -> None:
    """Where the drones stand on the ground, each one's origin altitude places its ground in
    the fleet frame; they differ per boot (a GPS altitude), and so would the drones'
    altitudes in flight. With ``level_ground`` each ground is put at the mission origin's
    altitude (its origin altitude corrected); without it, a spread of more than
    ``max_ground_spread`` is warned about."""
    cfg = ctx.config
    local_down = {
        a.id: float(a.link.state.position[2])
        for a in ctx.agents
        if not a.airborne and a.link.state.position is not None and a.origin is not None
    }
    if not local_down:
        return
    grounds = {a.id: float(a.offset[2]) + local_down[a.id] for a in ctx.agents
               if a.id in local_down}  # fmt: skip
    if cfg.level_ground:
        alt = float(ctx.fleet_frame.origin.alt)
        for a in ctx.agents:
            if a.id in local_down and a.origin is not None:
                a.origin = (a.origin[0], a.origin[1], alt + local_down[a.id])
                a.offset = ctx.fleet_frame.offset_of(a.origin)
                ctx.say(
                    f"{a.id}: level ground: its ground taken at the mission origin's altitude "
                    f"(by its own origin {-grounds[a.id]:+.2f} m)"
                )
        ctx.log.write("level_ground", grounds=grounds)
        return
    spread = max(grounds.values()) - min(grounds.values())
    if spread > cfg.max_ground_spread:
        ctx.say(
            f"warning: the drones' grounds differ by {spread:.2f} m in altitude by their own "
            "origins (a per-boot GPS altitude): their altitudes in flight are off from each "
            "other by as much; on level ground fly with --level-ground"
        )


def _fleet_problems(ctx: FlightContext) -> list[str]:
    """All drones airborne (then no climb: the plan starts where they hover) or all on the
    ground; each inside the geofence, or on the ground with its takeoff point inside."""
    in_air = [a.airborne for a in ctx.agents]
    if any(in_air) and not all(in_air):
        up = ", ".join(a.id for a, f in zip(ctx.agents, in_air, strict=True) if f)
        return [f"{up} airborne, the others on the ground: a fleet starts all up or all down"]
    ctx.airborne_start = all(in_air)
    if ctx.airborne_start:
        ctx.say("every drone is airborne: no climb, the plan starts where they hover")
    if ctx.mission.geofence is None:
        return []
    return [p for a in ctx.agents if (p := _fence_problem(ctx, a))]


def _fence_problem(ctx: FlightContext, a: DroneAgent) -> str:
    """In the air: inside the fence. On the ground: inside it horizontally, whatever its
    altitude (the ground may lie below the floor, and each vehicle's origin altitude differs
    per boot), with its takeoff point (``takeoff_altitude`` above its own ground) inside."""
    fence = ctx.mission.geofence
    assert fence is not None
    p = a.fleet_position(ctx.fleet_frame)
    assert p is not None
    where = np.round(p, 2).tolist()
    if ctx.airborne_start:
        return "" if fence.contains(p) else f"{a.id}: outside the geofence at {where}"
    if not fence.contains(np.r_[p[:2], 0.5 * (fence.min[2] + fence.max[2])]):
        return f"{a.id}: outside the geofence at {where}"
    up = p.copy()
    up[2] = a.offset[2] - float(ctx.config.takeoff_altitude or 0.0)
    if not fence.contains(up):
        return (
            f"{a.id}: its takeoff point {np.round(up, 2).tolist()} is outside the geofence "
            f"(z from {fence.min[2]:g} to {fence.max[2]:g}): change takeoff_altitude or the "
            "geofence"
        )
    return ""


def _check_vertical_climb(ctx: FlightContext) -> None:
    """NAV_TAKEOFF climbs straight up, outside any plan: safe only when every pair stands
    at least R apart horizontally (the distance then never drops below it)."""
    r = ctx.mission.limits.safety_distance
    pos = [a.fleet_position(ctx.fleet_frame) for a in ctx.agents]
    for (a, p), (b, q) in itertools.combinations(zip(ctx.agents, pos, strict=True), 2):
        if p is None or q is None:
            continue
        d = float(np.linalg.norm(p[:2] - q[:2]))
        if d < r:
            assert ctx.flavor is not None
            raise FlightError(
                Outcome.NOT_READY,
                f"preflight failed: {a.id} and {b.id} stand {d:.2f} m apart, less than "
                f"R = {r:g} m: {ctx.flavor.value}'s vertical NAV_TAKEOFF climb would not be "
                "separated",
            )


# ------------------------------------------------------------------------------- vehicles


async def check_vehicle_limits(ctx: FlightContext) -> None:
    """Read each drone's own speed / acceleration / tilt limits; refuse a mission that asks
    for more (or, with ``clamp_limits``, plan within the fleet's smallest)."""
    limits = await asyncio.gather(
        *(read_vehicle_limits(a.link, timeout=1.0, retries=5) for a in ctx.agents)
    )
    by_id = {a.id: vl for a, vl in zip(ctx.agents, limits, strict=True)}
    for drone, vl in by_id.items():
        ctx.log.write("vehicle_limits", drone, lines=vl.lines())
    if ctx.config.clamp_limits:
        try:
            new, notes = clamped(ctx.mission.limits, by_id)
        except ValueError as exc:
            raise FlightError(Outcome.NOT_READY, f"preflight failed: {exc}") from None
        for note in notes:
            ctx.say(f"clamp limits: {note}")
        ctx.mission = ctx.mission.model_copy(update={"limits": new})
    problems = [p for d, vl in by_id.items() for p in check_limits(d, ctx.mission.limits, vl)]
    if problems:
        problems.append("lower the mission's limits, or fly with --clamp-limits")
        raise FlightError(
            Outcome.NOT_READY, "\n  ".join(["preflight failed: vehicle limits:", *problems])
        )


def resolve_budget(ctx: FlightContext, explicit_limit: bool) -> None:
    """The tracking budget e: the mission's ``limits.tracking_tolerance``, else what the
    fleet's autopilot tracks to (service/lag.py). Plans are certified R + 2e apart; a drone
    measured farther than e from its plan makes the fleet hold (unless the user gave the
    tracking limit: ``explicit_limit``)."""
    assert ctx.flavor is not None
    lim = ctx.mission.limits
    e = lim.tracking_tolerance
    source = "the mission's"
    if e is None:
        e = DEFAULT_TRACKING_TOLERANCE.get(ctx.flavor, 0.5)
        source = f"the {ctx.flavor.value} default"
        ctx.mission = ctx.mission.model_copy(
            update={"limits": lim.model_copy(update={"tracking_tolerance": e})}
        )
    ctx.tracking_tolerance = float(e)
    if not explicit_limit and e > 0:
        ctx.tracking_limit = float(e)
    r = float(lim.safety_distance)
    ctx.say(
        f"tracking budget e = {e:g} m ({source}): plans certified {r + 2 * e:g} m apart "
        f"(R {r:g} m + 2e); the fleet holds when a drone is {ctx.tracking_limit:g} m off "
        "its plan, and a measured separation below R is a safety violation"
    )
    ctx.log.write("budget", safety_distance=r, tracking_tolerance=e,
                  tracking_limit=ctx.tracking_limit,
                  speed_factor=ctx.config.speed_factor)  # fmt: skip


def loss_detection_time(cfg: FlightConfig) -> float:
    """Sim seconds from a drone's last position to the fleet holding, at worst."""
    stale = max(cfg.wall(cfg.position_timeout), MIN_POSITION_TIMEOUT)
    return (stale + MONITOR_PERIOD) * cfg.speed_factor


async def check_failsafes(ctx: FlightContext) -> None:
    """Read each drone's setpoint-loss timeout (PX4 COM_OF_LOSS_T, ArduPilot GUID_TIMEOUT)
    and warn where it is shorter than the service needs to see a lost link: that drone would
    stop by itself while the others still fly their plan (docs/operations.md)."""
    assert ctx.flavor is not None
    name = SETPOINT_LOSS_PARAM[ctx.flavor]
    need = loss_detection_time(ctx.config)

    async def one(a: DroneAgent) -> None:
        value = await _read_param(ctx, a, name, f"check it is > {need:.2f} s")
        if value is None:
            return
        a.setpoint_loss_timeout = float(value)
        if ctx.config.on_link_loss == "replan" and ctx.flavor is Flavor.PX4:
            await _read_loss_action(ctx, a)
        if value < need:
            ctx.say(
                f"warning: {a.id}: {name} = {value:g} s is shorter than the {need:.2f} s the "
                "service needs to see a lost link: on a link loss it would stop while the "
                f"others fly on; raise {name}"
            )

    await asyncio.gather(*(one(a) for a in ctx.agents))


async def _read_loss_action(ctx: FlightContext, a: DroneAgent) -> None:
    """PX4's offboard-loss action (COM_OBL_RC_ACT) into ``a``: whether its failsafe region
    is a hold or a descent (service/lost_region.py); unread, a descent is assumed."""
    value = await _read_param(ctx, a, LOSS_ACTION_PARAM, "a loss is taken to land it")
    if value is not None:
        a.loss_action = int(value)


async def _read_param(ctx: FlightContext, a: DroneAgent, name: str, unread: str) -> float | None:
    """Parameter ``name`` of ``a``, logged; None, and ``unread`` said, when it cannot be read."""
    try:
        value = await a.link.read_param(name, timeout=0.5)
    except LinkError as exc:
        ctx.say(f"{a.id}: could not read {name} ({exc}); {unread}")
        return None
    ctx.log.write("param", a.id, name=name, value=value)
    return value


async def upload_geofences(ctx: FlightContext) -> None:
    """The mission's geofence onto every vehicle (fence items, its parameters, read back),
    so that each enforces it by itself if the ground or the link dies (docs/operations.md,
    "Geofence on the vehicle"); a FlightError naming the vehicle's answer if one refuses."""
    fence = ctx.mission.geofence
    if fence is None or not fence.upload:
        return
    if ctx.config.dry_run:
        ctx.say("dry run: the geofence is not uploaded (nothing on the vehicles is changed)")
        return
    assert ctx.flavor is not None
    flavor = ctx.flavor

    async def one(a: DroneAgent) -> str | None:
        st = a.link.state
        assert a.origin is not None and st.origin is not None
        # home as the vehicle has it, moved with its origin (--level-ground moves that)
        home = st.home if st.home is not None else st.origin
        home = (home[0], home[1], home[2] + a.origin[2] - st.origin[2])
        try:
            up = await upload_geofence(
                a.link, fence, ctx.fleet_frame, a.origin, a.projection, flavor, home=home
            )
        except (GeofenceUnusable, LinkError) as exc:
            return f"{a.id}: {exc}"
        ctx.log.write("fence", a.id, lines=up.lines)
        return None

    errors = [e for e in await asyncio.gather(*(one(a) for a in ctx.agents)) if e]
    if errors:
        raise FlightError(
            Outcome.NOT_READY, "\n  ".join(["preflight failed: geofence upload:", *errors])
        )
    ctx.say(
        f"geofence uploaded to every drone and read back: each takes its on_breach action "
        f"({fence.on_breach}) by itself outside it"
    )
