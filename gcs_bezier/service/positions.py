"""The fleet's latest measured positions as arrays, one row per drone, updated where each
LOCAL_POSITION_NED arrives. The separation check runs on every sample of every drone, so
moving the others to that sample's instant and measuring the distances is a few array
operations, not a Python loop over the fleet (at 50 drones the loop was an eighth of the
ground's CPU)."""

from __future__ import annotations

import numpy as np

__all__ = ["MAX_EXTRAPOLATION", "PositionTable"]

MAX_EXTRAPOLATION = 0.2  # wall s a sample is moved with its velocity, forward or back


class PositionTable:
    """Per drone: fleet-frame position, velocity and the local time it was measured at
    (``nan`` until its first sample)."""

    def __init__(self, n: int) -> None:
        self.position = np.full((n, 3), np.nan)
        self.velocity = np.zeros((n, 3))
        self.measured = np.full(n, np.nan)

    def update(
        self,
        i: int,
        position: np.ndarray,
        velocity: tuple[float, float, float] | None,
        measured: float | None,
    ) -> None:
        """Drone ``i`` measured ``position`` (fleet frame) with ``velocity`` at ``measured``
        (local monotonic s; None: moved nowhere)."""
        self.position[i] = position
        self.velocity[i] = (0.0, 0.0, 0.0) if velocity is None else velocity
        self.measured[i] = np.nan if measured is None else measured

    def forget(self, i: int) -> None:
        """Drone ``i`` has no sample any more (lost: its last one is no measure of now)."""
        self.position[i] = np.nan
        self.velocity[i] = 0.0
        self.measured[i] = np.nan

    def at(self, when: float, speed_factor: float = 1.0) -> np.ndarray:
        """Every position moved with its velocity to local time ``when`` (at most
        :data:`MAX_EXTRAPOLATION` wall s either way: the drones' latest samples were taken
        at different instants, and a distance between them would be off by speed x that gap);
        a drone without a measuring instant is not moved, one without a sample is ``nan``."""
        gap = np.nan_to_num(when - self.measured, nan=0.0)
        dt = np.clip(gap, -MAX_EXTRAPOLATION, MAX_EXTRAPOLATION) * speed_factor
        return self.position + self.velocity * dt[:, None]

    def nearest(self, i: int, when: float, speed_factor: float = 1.0) -> tuple[int, float] | None:
        """The drone nearest to drone ``i`` at ``when`` and its distance; None when no other
        drone has a sample yet."""
        q = self.at(when, speed_factor)
        d = np.linalg.norm(q - self.position[i], axis=1)
        d[i] = np.nan
        if np.all(np.isnan(d)):
            return None
        k = int(np.nanargmin(d))
        return k, float(d[k])
