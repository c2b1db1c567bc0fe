"""The drift trigger of in-flight replans (``replan_drift``): a drone the monitor measures off
its plan is replanned from its measured state, carried to the switch instant
(:func:`drift_state`); which drones drifted, and how long each is quiet after its replan
(:data:`DRIFT_QUIET`), is kept by :class:`DriftWatch`."""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from ..mission import Mission
from ..plan import Plan, Trajectory
from ..planner.replan import State

__all__ = ["DRIFT_QUIET", "Drift", "DriftStates", "DriftWatch", "drift_state"]

DRIFT_QUIET = 1.0  # mission s after a drift replan before the same drone may trigger another


@dataclass(frozen=True)
class Drift:
    """A drone measured off its plan: at plan time ``t``, ``position`` and ``velocity``."""

    t: float
    position: np.ndarray
    velocity: np.ndarray


def drift_state(
    tr: Trajectory, drift: Drift, t_switch: float, v_max: np.ndarray, a_max: np.ndarray
) -> State:
    """The state a drone off its plan is replanned from at plan time ``t_switch``: its plan's
    state there, moved by the deviation measured at ``drift.t`` (position and velocity; the
    acceleration the plan's), as if the deviation held until the switch; the velocity and
    acceleration clipped to the limits per axis (a pushed drone may move faster than any plan
    may start: the vehicle is then commanded back within them)."""
    dp = drift.position - tr.position(drift.t)
    dv = drift.velocity - tr.velocity(drift.t)
    v = np.clip(tr.velocity(t_switch) + dv, -v_max, v_max)
    a = np.clip(tr.acceleration(t_switch), -a_max, a_max)
    return tr.position(t_switch) + dp, v, a


@dataclass(frozen=True)
class DriftStates:
    """Per mission switch instant, the states the drones off ``plan`` are replanned from
    (:func:`drift_state`); plain data, so that a replan in the worker process can take it."""

    plan: Plan
    drifts: Mapping[str, Drift]
    mission_start: float
    v_max: np.ndarray
    a_max: np.ndarray

    def __call__(self, t_switch: float) -> dict[str, State]:
        t = self.mission_start + t_switch
        return {
            d: drift_state(self.plan.trajectory(d), x, t, self.v_max, self.a_max)
            for d, x in self.drifts.items()
        }


class DriftWatch:
    """The drones measured off their plans and not replanned for yet, and the mission time
    until which each is quiet after its replan."""

    def __init__(self) -> None:
        self.pending: dict[str, Drift] = {}
        self._quiet_until: dict[str, float] = {}  # mission time a drone may drift again

    def note(
        self, drone: str, now: float, t: float, position: np.ndarray, velocity: np.ndarray
    ) -> bool:
        """``drone`` measured off its plan (:class:`Drift`) at mission time ``now``: False if
        it is already waiting for its replan, or quiet after one."""
        if drone in self.pending or now < self._quiet_until.get(drone, -math.inf):
            return False
        self.pending[drone] = Drift(t, np.asarray(position, float), np.asarray(velocity, float))
        return True

    def take(
        self, now: float, plan: Plan, mission: Mission, mission_start: float
    ) -> tuple[str, str, DriftStates]:
        """The drifts pending at ``now``, taken for one replan from ``plan`` (each drone quiet
        from then on): the drones' names, what is said of them, and their states."""
        drifts, self.pending = self.pending, {}
        for d in drifts:
            self._quiet_until[d] = now + DRIFT_QUIET
        off = ", ".join(
            f"{d} {np.linalg.norm(x.position - plan.trajectory(d).position(x.t)):.2f} m"
            for d, x in drifts.items()
        )
        label = ", ".join(drifts)
        head = f"off their plans at t = {now:.2f} s: {off}"

        lim = mission.limits
        v_max, a_max = np.asarray(lim.v_max, float), np.asarray(lim.a_max, float)
        return label, head, DriftStates(plan, drifts, mission_start, v_max, a_max)
