"""Commands to the whole fleet at once, each confirmed per drone from what the vehicle reports:
the autopilot's takeoff, OFFBOARD (GUIDED) and arming, hold (watched until the drones are
still), land (until disarmed) and disarm. A failure never leaves a drone armed in the air
without a command: on the ground it is disarmed, in the air it holds, and the line says so."""

from __future__ import annotations

import asyncio
import time
from collections.abc import Awaitable, Callable
from typing import Any

import numpy as np

from ..link import ActionResult, Flavor, LinkError
from .agent import DroneAgent
from .config import FlightError, Outcome, Stage
from .context import FlightContext
from .tasks import stop_task

__all__ = [
    "HOLD_STILL_TIMEOUT",
    "arm_sequence",
    "autopilot_takeoff",
    "confirm_all",
    "disarm_all",
    "enter_offboard",
    "hold_airborne",
    "hold_all",
    "land_all",
    "rtl_all",
    "stream_start_hold",
    "wait_still",
]

Command = Callable[[DroneAgent], Awaitable[ActionResult]]
HOLD_STILL_TIMEOUT = 10.0  # sim s for a held drone to come to rest (PX4 brakes at MPC_ACC_HOR)
HOLD_MAX_SINK = 1.0  # m a held drone may come down while it brakes (more: the hold sinks)


def _offboard(a: DroneAgent) -> Awaitable[ActionResult]:
    return a.link.set_mode("offboard")


def _arm(a: DroneAgent) -> Awaitable[ActionResult]:
    return a.link.arm()


def _guided(a: DroneAgent) -> Awaitable[ActionResult]:
    return a.link.set_mode("guided")


async def confirm_all(
    ctx: FlightContext, what: str, command: Command, stage: Stage, detail: str = ""
) -> list[str]:
    """``command`` on every drone at once, each confirmed; ``stage`` for those that did; the
    errors (an abort meanwhile is one)."""

    async def one(a: DroneAgent) -> str | None:
        res = await command(a)
        if not res.ok:
            return f"{a.id}: {what}: {res.detail}"
        a.set_stage(stage, detail)
        return None

    if ctx.aborted:
        return [ctx.abort_reason]
    gathered = asyncio.gather(*(one(a) for a in ctx.agents))
    stop = asyncio.ensure_future(ctx.abort.wait())
    either: set[asyncio.Future[Any]] = {gathered, stop}
    try:
        await asyncio.wait(either, return_when=asyncio.FIRST_COMPLETED)
    finally:
        stop.cancel()
    if not gathered.done():  # an abort (Ctrl-C): no drone waits for its confirmation longer
        await stop_task(gathered)
        return [ctx.abort_reason]
    errors = [e for e in gathered.result() if e]
    if ctx.aborted:
        errors.append(ctx.abort_reason)
    return errors


def _failed(ctx: FlightContext, what: str, errors: list[str]) -> FlightError:
    """The error of a fleet step: the abort's outcome when an abort stopped it (interrupted
    for the operator's Ctrl-C), else aborted."""
    outcome = ctx.abort_outcome if ctx.aborted else Outcome.ABORTED
    return FlightError(outcome, f"{what} failed: " + "; ".join(errors))


# ------------------------------------------------------------------------------- takeoff


async def autopilot_takeoff(ctx: FlightContext) -> None:
    """(ArduPilot: GUIDED,) arm, NAV_TAKEOFF to ``takeoff_altitude`` (PX4: AUTO.TAKEOFF, then
    AUTO.LOITER up there) and wait until every drone is up there at rest (no setpoints
    meanwhile: they would replace the takeoff). A failure on the ground disarms everything;
    once some drone is airborne, the airborne ones hold."""
    alt = float(ctx.config.takeoff_altitude or 0.0)

    def takeoff(a: DroneAgent) -> Awaitable[ActionResult]:
        return a.link.takeoff(alt)

    steps: list[tuple[str, Command, Stage, str]] = [
        ("arm", _arm, Stage.ARMED, ""),
        ("takeoff", takeoff, Stage.TAKEOFF, f"{alt:g} m"),
    ]
    if ctx.flavor is Flavor.ARDUPILOT:  # PX4 arms in its hold mode; NAV_TAKEOFF switches it
        steps.insert(0, ("guided", _guided, Stage.GUIDED, ""))
    for what, command, stage, detail in steps:
        errors = await confirm_all(ctx, what, command, stage, detail)
        if errors:
            await (disarm_all(ctx) if stage is not Stage.TAKEOFF else hold_airborne(ctx))
            raise _failed(ctx, what, errors)
    results = await asyncio.gather(*(_wait_up(ctx, a) for a in ctx.agents))
    errors = [e for e in results if e]
    if ctx.aborted:
        errors.append(ctx.abort_reason)
    if errors:
        await hold_airborne(ctx)
        raise _failed(ctx, "airborne", errors)


async def _wait_up(ctx: FlightContext, a: DroneAgent) -> str | None:
    """Until ``a`` is at its takeoff altitude and at rest."""
    cfg = ctx.config
    alt = float(cfg.takeoff_altitude or 0.0)

    def up(s: Any) -> bool:
        if s.position is None or s.velocity is None:
            return False
        high = -s.position[2] >= alt - cfg.takeoff_tolerance
        return high and float(np.linalg.norm(s.velocity)) < cfg.max_start_speed

    try:
        await a.link.wait_until(up, cfg.wall(cfg.takeoff_timeout) + 2.0, f"{alt:g} m")
    except LinkError as exc:
        return f"{a.id}: takeoff: {exc}"
    a.set_stage(Stage.AIRBORNE, f"{-a.link.state.position[2]:.2f} m up")  # type: ignore[index]
    return None


async def hold_airborne(ctx: FlightContext) -> None:
    """Before the stream: drones off the ground hold, watched until still; the armed ones
    on the ground are disarmed."""
    live = [a for a in ctx.agents if a.commandable]  # not one the operator took
    flying = [a for a in live if a.airborne]
    grounded = [a for a in live if a.link.state.armed and not a.airborne]
    await asyncio.gather(*(a.link.disarm() for a in grounded), return_exceptions=True)
    await _hold(ctx, flying, "hold mode")


# ------------------------------------------------------------------------------- offboard


async def stream_start_hold(ctx: FlightContext) -> None:
    """The start hold streams for ``start_hold`` (and a margin) before any mode change."""
    for a in ctx.agents:
        a.set_stage(Stage.STREAMING)
    if await ctx.sleep_sim(ctx.config.start_hold * 1.2):
        raise FlightError(ctx.abort_outcome, ctx.abort_reason)


async def arm_sequence(ctx: FlightContext) -> None:
    """Start hold stream >= start_hold, OFFBOARD, arm; any failure: disarm, no flight."""
    await stream_start_hold(ctx)
    for what, command, stage in (("offboard", _offboard, Stage.OFFBOARD),
                                 ("arm", _arm, Stage.ARMED)):  # fmt: skip
        errors = await confirm_all(ctx, what, command, stage)
        if errors:
            await disarm_all(ctx)
            raise _failed(ctx, what, errors)


async def enter_offboard(ctx: FlightContext) -> None:
    """Airborne and armed, the stream running: start hold >= start_hold, then OFFBOARD
    (GUIDED) on every drone, confirmed; a failure: the FlightError (the caller holds)."""
    await stream_start_hold(ctx)
    errors = await confirm_all(ctx, "offboard", _offboard, Stage.OFFBOARD)
    if errors:
        raise _failed(ctx, "offboard", errors)


# ------------------------------------------------------------------------------- hold, land


async def disarm_all(ctx: FlightContext) -> None:
    """On the ground before the clock starts: disarm every drone heard that is not airborne
    (one whose arm was cut short may not have said yet that it armed), then hold mode."""
    live = [a for a in ctx.agents if a.commandable]  # not one the operator took
    grounded = [a for a in live if not a.airborne]
    await asyncio.gather(*(a.link.disarm() for a in grounded), return_exceptions=True)
    await asyncio.gather(*(a.link.set_mode("hold") for a in live), return_exceptions=True)


async def hold_all(ctx: FlightContext, why: str) -> None:
    """Frozen setpoints for a moment, then the autopilot's hold mode on every drone heard,
    watched until each is still; the stream stops."""
    assert ctx.stream is not None
    if why != "arrived":
        ctx.stream.freeze_all()
        await asyncio.sleep(ctx.config.wall(ctx.config.abort_hold_time))
    live = [a for a in ctx.agents if a.commandable]
    await _hold(ctx, live, "hold mode", arrived=why == "arrived", then=ctx.stream.stop)


async def _hold(
    ctx: FlightContext,
    drones: list[DroneAgent],
    detail: str,
    arrived: bool = False,
    then: Callable[[], None] | None = None,
) -> None:
    """Hold mode on ``drones`` (PX4 AUTO.LOITER, ArduPilot BRAKE), confirmed, ``then``, and
    watched until each is still: a hold that drifts or sinks is a failure, said so."""
    results = await asyncio.gather(
        *(a.link.set_mode("hold") for a in drones), return_exceptions=True
    )
    held = []
    for a, r in zip(drones, results, strict=True):
        if isinstance(r, BaseException) or not r.ok:
            a.set_stage(Stage.FAILED, f"hold mode not confirmed: {r}")
        else:
            held.append(a)
    if then is not None:
        then()
    down0 = {a.id: _down(a) for a in held}
    moving = await wait_still(ctx, held, HOLD_STILL_TIMEOUT)
    for a in held:
        sank = _down(a) - down0[a.id]
        if a in moving:
            a.set_stage(Stage.FAILED, f"{detail}, still moving at {a.speed() or 0.0:.2f} m/s")
        elif sank > HOLD_MAX_SINK or not a.airborne:
            a.set_stage(Stage.FAILED, f"{detail}, came down {sank:.2f} m: it does not hold")
        elif a.stage is not Stage.FAILED:
            done = arrived and a.stage is not Stage.NOT_ARRIVED
            a.set_stage(Stage.DONE if done else Stage.HOLDING, f"{detail}, still")


def _down(a: DroneAgent) -> float:
    pos = a.link.state.position
    return float(pos[2]) if pos is not None else 0.0


async def wait_still(
    ctx: FlightContext, drones: list[DroneAgent], sim_timeout: float
) -> set[DroneAgent]:
    """Wait until every drone of ``drones`` is heard at rest (speed <= ``max_start_speed``,
    twice in a row, 0.2 sim s apart); the ones that are not by ``sim_timeout``."""
    cfg = ctx.config
    deadline = time.monotonic() + cfg.wall(sim_timeout)
    still_since: dict[str, int] = {a.id: 0 for a in drones}
    while True:
        for a in drones:
            speed = a.speed() if a.link.alive else None
            ok = speed is not None and speed <= cfg.max_start_speed
            still_since[a.id] = still_since[a.id] + 1 if ok else 0
        moving = {a for a in drones if still_since[a.id] < 2}
        if not moving or time.monotonic() > deadline:
            return moving
        await asyncio.sleep(cfg.wall(0.2))


async def land_all(ctx: FlightContext) -> list[str]:
    """LAND on every drone heard, then wait until each has disarmed; the errors."""
    return await _until_disarmed(
        ctx, "land", lambda a: a.link.land(), Stage.LANDING, ctx.config.land_timeout
    )


async def rtl_all(ctx: FlightContext) -> list[str]:
    """The autopilot's own return to launch on every drone heard (PX4 AUTO.RTL, ArduCopter
    RTL: climb to its return altitude, fly home, land), then wait until each has disarmed;
    the errors. The autopilots' return paths are not planned: they are not deconflicted."""
    return await _until_disarmed(
        ctx, "return to launch", lambda a: a.link.set_mode("rtl"), Stage.RETURNING,
        ctx.config.rtl_timeout,
    )  # fmt: skip


async def _until_disarmed(
    ctx: FlightContext, what: str, command: Command, stage: Stage, sim_timeout: float
) -> list[str]:
    """``command`` on every drone heard (confirmed: ``stage``), the stream stopped, then wait
    up to ``sim_timeout`` until each has disarmed; the errors."""
    assert ctx.stream is not None
    cfg = ctx.config
    live = [a for a in ctx.agents if a.commandable]
    results = await asyncio.gather(*(command(a) for a in live))
    for a, r in zip(live, results, strict=True):
        a.set_stage(stage if r.ok else Stage.FAILED, r.detail)
    ctx.stream.stop()
    errors = [
        f"{a.id}: {what} not confirmed" for a, r in zip(live, results, strict=True) if not r.ok
    ]

    async def landed(a: DroneAgent) -> str | None:
        try:
            await a.link.wait_until(lambda s: not s.armed, cfg.wall(sim_timeout) + 5.0, "disarmed")
        except LinkError as exc:
            return f"{a.id}: {exc}"
        a.set_stage(Stage.DONE, "landed, disarmed")
        return None

    landing = [a for a, r in zip(live, results, strict=True) if r.ok]
    errors += [e for e in await asyncio.gather(*(landed(a) for a in landing)) if e]
    return errors
