"""Numbers as the planner writes them into mission dictionaries and plan statistics (JSON)."""

from __future__ import annotations

import math

import numpy as np

__all__ = ["floats", "stat"]


def floats(x: np.ndarray) -> list[float]:
    """A vector as plain Python floats (a mission dictionary's positions, velocities)."""
    return [float(v) for v in np.asarray(x, dtype=float).ravel()]


def stat(x: float) -> float | None:
    """A statistic rounded to 1e-6, None when not finite (JSON has no infinity)."""
    return round(float(x), 6) if math.isfinite(x) else None
