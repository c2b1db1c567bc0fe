"""The fleet's latest measured positions as arrays, one row per drone, updated where each
LOCAL_POSITION_NED arrives. The separation check runs on every sample of every drone, so
moving the others to that sample's instant and measuring the distances is a few array
operations, not a Python loop over the fleet (at 50 drones the loop was an eighth of the
ground's CPU)."""

from __future__ import annotations

import math

import numpy as np

__all__ = ["MAX_EXTRAPOLATION", "PositionTable"]

MAX_EXTRAPOLATION = 0.2  # wall s a sample is moved with its velocity, forward or back
#: m a drone without a sample stands from everything in the nearest search, so that the
#: search needs no nan handling (squared, three times over, still a finite double)
FAR = 1e150


class PositionTable:
    """Per drone: fleet-frame position (``nan`` until its first sample), velocity and the
    local time it was measured at."""

    def __init__(self, n: int) -> None:
        self.position = np.full((n, 3), np.nan)
        # for the search on every sample: the positions with FAR for none; each velocity, zero
        # without a measuring instant (which may then be any number: 0)
        self._where = np.full((n, 3), FAR)
        self._motion = np.zeros((n, 3))
        self._instant = np.zeros(n)

    def update(
        self,
        i: int,
        position: np.ndarray,
        velocity: tuple[float, float, float] | None,
        measured: float | None,
    ) -> None:
        """Drone ``i`` measured ``position`` (fleet frame) with ``velocity`` at ``measured``
        (local monotonic s; None: moved nowhere)."""
        self.position[i] = self._where[i] = position
        self._motion[i] = 0.0 if measured is None or velocity is None else velocity
        self._instant[i] = 0.0 if measured is None else measured

    def forget(self, i: int) -> None:
        """Drone ``i`` has no sample any more (lost: its last one is no measure of now)."""
        self.position[i] = np.nan
        self._where[i] = FAR
        self._motion[i] = 0.0
        self._instant[i] = 0.0

    def at(self, when: float, speed_factor: float = 1.0) -> np.ndarray:
        """Every position moved with its velocity to local time ``when`` (at most
        :data:`MAX_EXTRAPOLATION` wall s either way: the drones' latest samples were taken
        at different instants, and a distance between them would be off by speed x that gap);
        a drone without a measuring instant is not moved, one without a sample is ``nan``."""
        return self.position + self._moved(when, speed_factor)

    def _moved(self, when: float, speed_factor: float) -> np.ndarray:
        """How far each drone moves from its sample to ``when`` (zero without an instant)."""
        dt = np.clip(when - self._instant, -MAX_EXTRAPOLATION, MAX_EXTRAPOLATION)
        dt *= speed_factor
        return self._motion * dt[:, None]

    def nearest(self, i: int, when: float, speed_factor: float = 1.0) -> tuple[int, float] | None:
        """The drone nearest to drone ``i`` at ``when`` and its distance; None when no other
        drone has a sample yet."""
        q = self._moved(when, speed_factor)
        q += self._where
        q -= self.position[i]
        d2 = np.einsum("ij,ij->i", q, q)
        d2[i] = np.inf
        k = int(np.argmin(d2))
        if not d2[k] < FAR * FAR:
            return None
        return k, math.sqrt(d2[k])
