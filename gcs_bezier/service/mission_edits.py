"""The mission and the plan edited in flight by the replanner (:mod:`.replanning`): obstacles
added or moved, drones taken out of the mission, trajectories replaced in a plan."""

from __future__ import annotations

from ..mission import Mission, Obstacle, mission_to_dict, parse_mission
from ..plan import Plan, Trajectory

__all__ = ["with_obstacles", "with_trajectories", "without_drones"]


def with_obstacles(mission: Mission, obstacles: list[Obstacle]) -> Mission:
    """``mission`` with ``obstacles`` added, each replacing the one with its id."""
    data = mission_to_dict(mission)
    new = {o.id: o.model_dump(mode="json", exclude_none=True) for o in obstacles}
    kept = [o for o in data.get("obstacles", []) if o["id"] not in new]
    data["obstacles"] = kept + list(new.values())
    return parse_mission(data, f"<{mission.name}>")


def without_drones(mission: Mission, drones: set[str]) -> Mission:
    """``mission`` without ``drones`` (lost in flight: no longer planned)."""
    data = mission_to_dict(mission)
    data["drones"] = [d for d in data["drones"] if d["id"] not in drones]
    return parse_mission(data, f"<{mission.name}>")


def with_trajectories(plan: Plan, trajectories: list[Trajectory]) -> Plan:
    """``plan`` with ``trajectories`` instead of its own (the rest as it is)."""
    return Plan(plan.mission, plan.frame, plan.dims, trajectories, dict(plan.stats), plan.certified)
