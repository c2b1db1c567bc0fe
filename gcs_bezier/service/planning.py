"""The flight's plans, all certified before they are flown: the climb and the transition from
the measured states to the mission's start states, the mission itself, and the resumed flight
from where the fleet holds to the goals. Planning runs off the event loop."""

from __future__ import annotations

import asyncio
import time

import numpy as np

from ..mission import Mission
from ..plan import Plan
from ..planner.fleet import PlanResult, plan_mission
from ..planner.horizon import first_horizon
from ..planner.replan import world_at
from .config import FlightError, Outcome, Stage
from .context import FlightContext
from .plans import concat_plans, plan_between, plan_or_fail
from .replan_jobs import HORIZON_HOLD

__all__ = ["ground_down", "plan_flight", "plan_piece", "plan_resume"]


async def plan_flight(ctx: FlightContext, airborne: bool = False) -> None:
    """Climb + transition from the measured states, then the mission; all certified, into
    ``ctx.plan`` (``ctx.mission_start``: where the mission's own part begins).

    With the autopilot's takeoff: no climb piece (NAV_TAKEOFF does it); before takeoff the
    transition starts from the expected airborne states, with ``airborne`` from the measured
    ones."""
    cfg, m = ctx.config, ctx.mission
    measured = _measured(ctx)
    downs: list[float] = []
    for a in ctx.agents:
        position = a.link.state.position
        assert position is not None  # connected: every drone has sent its position
        downs.append(position[2])
    local_down = np.array(downs, dtype=float)
    assert cfg.takeoff_altitude is not None  # the config is resolved against the mission
    climb = np.maximum(0.0, cfg.takeoff_altitude + local_down)  # m to climb, per drone
    if airborne:
        climb[:] = 0.0
    above = measured.copy()
    above[:, 2] -= climb
    mission_start = np.array([d.start.position for d in m.drones], dtype=float)
    pieces: list[Plan] = []
    if ctx.autopilot_takeoff and not airborne and np.any(climb > 0):
        assert ctx.flavor is not None
        ctx.say(
            f"{ctx.flavor.value}: NAV_TAKEOFF to {cfg.takeoff_altitude:g} m first; planning "
            "from the expected airborne states (planned again from the measured ones after "
            "takeoff)"
        )
    elif np.any(climb > 0):
        ctx.say(f"planning the climb to {cfg.takeoff_altitude:g} m")
        floor = measured[:, 2] - ground_down(ctx) + 0.05
        floor_down = float(np.max(measured[:, 2])) + 0.01
        pieces.append(
            await plan_piece(
                ctx, "climb", "climb from the measured states", measured, above, floor, floor_down
            )  # fmt: skip
        )
    if float(np.max(np.linalg.norm(above - mission_start, axis=1))) > 0.05:
        ctx.say("planning the transition to the mission start states")
        pieces.append(
            await plan_piece(
                ctx, "transition", "transition to the mission start states", above, mission_start
            )
        )
    ctx.mission_start = sum(p.t_end for p in pieces)
    ctx.say("planning the mission")
    started = time.monotonic()
    res = await asyncio.to_thread(_plan_mission, world_at(m, 0.0))  # what is known at t = 0
    ctx.plan_seconds = time.monotonic() - started
    pieces.append(plan_or_fail(res, "mission"))
    ctx.plan = concat_plans(m.name, pieces)
    ctx.log.write("plan", plan=ctx.plan.to_dict(), mission_start=ctx.mission_start)
    if not airborne:
        for a in ctx.agents:
            a.set_stage(Stage.PLANNED)
    ctx.say(
        f"plan certified: {len(pieces)} piece(s), {ctx.plan.t_end:.2f} s "
        f"(mission part from t = {ctx.mission_start:.2f} s)"
    )


def _plan_mission(world: Mission) -> PlanResult:
    """The mission's own part: the whole way, or with ``planner.horizon`` its first piece,
    held at rest past its end for the in-flight replans that extend it
    (:data:`~.replan_jobs.HORIZON_HOLD`)."""
    cfg = world.planner.horizon
    if cfg is None:
        return plan_mission(world)
    return first_horizon(world, hold=HORIZON_HOLD * cfg.period)


async def plan_resume(ctx: FlightContext) -> None:
    """From the measured (airborne, at rest) states to the goals, certified, into
    ``ctx.plan`` from t = 0."""
    ctx.say("resuming: planning from the measured states to the goals")
    goals = np.array([d.goal.position for d in ctx.mission.drones], dtype=float)
    plan = await plan_piece(ctx, "resume", "resumed flight to the goals", _measured(ctx), goals)
    ctx.plan, ctx.mission_start = plan, 0.0
    ctx.log.write("plan", plan=plan.to_dict(), mission_start=0.0, resumed=True)


async def plan_piece(
    ctx: FlightContext,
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
    m = world_at(ctx.mission, 0.0, known_at=ctx.known_at)  # the obstacles known by now
    ceiling_down = None
    if floor is None:
        floor = np.full(len(ctx.agents), -ctx.config.min_transit_altitude)
        # a geofence floor near the ground would let the piece dip below the transit
        # altitude: keep its floor above it (the budget shrinks the fence by e again). One
        # floor serves the fleet: the highest ground's, but never above a start or a goal
        # (grounds spread by per-boot origin altitudes; preflight warned of that)
        e = ctx.tracking_tolerance or 0.0
        lowest_end = float(np.max(np.r_[starts[:, 2], goals[:, 2]])) + 1e-3
        ceiling_down = max(float(np.min(ground_down(ctx) + floor)), lowest_end) + e
    plan = await asyncio.to_thread(
        plan_between, m, what, f"{m.name}-{label}", starts, goals, floor_down, ceiling_down
    )
    if ceiling_down is None:
        _check_floor(ctx, plan, floor, label)
    # else the exact checker certified the piece inside the geofence floor (its control
    # points may come lower: the hull is conservative, the curve is not)
    return plan


def ground_down(ctx: FlightContext) -> np.ndarray:
    """Each drone's ground (its local origin) as fleet-frame down."""
    return np.array([a.offset[2] for a in ctx.agents])


def _measured(ctx: FlightContext) -> np.ndarray:
    return np.array([a.fleet_position(ctx.fleet_frame) for a in ctx.agents], dtype=float)


def _check_floor(ctx: FlightContext, plan: Plan, max_local_down: np.ndarray, what: str) -> None:
    """Every control point (hence, by the convex hull, the curve) above the floor."""
    ground = ground_down(ctx)
    for i, a in enumerate(ctx.agents):
        tr = plan.trajectory(a.id)
        low = max(float(np.max(s.control_points[:, 2])) for s in tr.segments) - ground[i]
        if low > max_local_down[i] + 1e-9:
            raise FlightError(
                Outcome.NO_PLAN,
                f"no plan for the {what}: {a.id} would come down to {-low:.2f} m above "
                f"its ground (floor {-max_local_down[i]:.2f} m)",
            )
