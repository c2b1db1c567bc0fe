"""Compatibility re-export: the ideal vehicle now lives in :mod:`sitl_mock.model.ideal`."""

from __future__ import annotations

from sitl_mock.model.ideal import (
    GRAVITY,
    GROUND_SNAP,
    INF,
    NAN,
    Gains,
    Limits,
    Quadrotor,
    Target,
    wrap_pi,
)

__all__ = [
    "GRAVITY",
    "GROUND_SNAP",
    "INF",
    "NAN",
    "Gains",
    "Limits",
    "Quadrotor",
    "Target",
    "wrap_pi",
]
