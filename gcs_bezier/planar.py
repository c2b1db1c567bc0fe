"""A planar mission (``dims: 2``) as the 3-D mission that flies it at one altitude.

Positions ``[x, y]`` become ``[x, y, -altitude]`` (NED: down is negative up), velocities and
accelerations gain a zero vertical component, and every obstacle becomes a vertical cylinder
through its centre: in the plane a disc keeps a drone at a horizontal distance, which is what a
cylinder does at any altitude (a sphere would leave room above and below the plane, which a
planar plan does not use). The vertical limits are the smaller horizontal ones. With start,
goal and every obstacle at one altitude and no reason to climb, the 3-D plan stays in the plane:
its separation and clearance are the planar ones.
"""

from __future__ import annotations

from typing import Any

from .mission import Mission, mission_to_dict, parse_mission

__all__ = ["FENCE_HEADROOM", "lift_planar"]

FENCE_HEADROOM = 100.0  # m above the plane a lifted planar geofence reaches (its floor: ground)


def _lift(v: Any, z: float) -> list[float]:
    return [float(v[0]), float(v[1]), z]


def lift_planar(mission: Mission, altitude: float) -> Mission:
    """The 3-D mission flying planar ``mission`` at ``altitude`` m above the origin."""
    if mission.dims != 2:
        return mission
    if not altitude > 0.0:
        raise ValueError(f"a planar mission needs an altitude above 0 m, got {altitude}")
    z = -float(altitude)
    data = mission_to_dict(mission)
    data["dims"] = 3
    for d in data["drones"]:
        for which in ("start", "goal"):
            state = d[which]
            state["position"] = _lift(state["position"], z)
            for k in ("velocity", "acceleration"):
                if state.get(k):
                    state[k] = _lift(state[k], 0.0)
    for o in data.get("obstacles", []):
        o["type"] = "cylinder"  # its centre and velocity stay [x, y]
    lim = data["limits"]
    for k in ("v_max", "a_max"):
        v = lim[k]
        lim[k] = [float(v[0]), float(v[1]), min(float(v[0]), float(v[1]))]
    fence = data.get("geofence")
    if fence:
        fence["min"] = [*map(float, fence["min"][:2]), z - FENCE_HEADROOM]
        fence["max"] = [*map(float, fence["max"][:2]), 0.0]
    data["name"] = mission.name
    return parse_mission(data, f"<{mission.name} at {altitude:g} m>")
