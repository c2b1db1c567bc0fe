"""Constraint pieces: the control points on which the finite constraints (eq. 25) are imposed.

A *piece library* is a stack of matrices ``(P, K, n + 1)``; piece ``p`` maps a segment's control
points to ``K`` points whose convex hull contains that part of the curve:

- ``hull``: the raw control points (eq. 25), one piece;
- ``elevate:R``: the control points after degree elevation by R (eq. 14), one piece;
- ``subdivide:S``: de Casteljau subdivision into S equal pieces (eq. 12);
- ``adaptive``: a binary tree of subdivisions; constraints start on a coarse level and only the
  pieces whose bound is near active are replaced by their finest descendants, so remote or slack
  parts of the trajectory cost few rows.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import cache, cached_property

import numpy as np

from .. import bezier


@dataclass(frozen=True, eq=False)  # compared and hashed as itself: make_library caches them
class PieceLibrary:
    matrices: np.ndarray  # (P, K, n + 1)
    intervals: np.ndarray  # (P, 2) local parameter interval of each piece
    initial: np.ndarray  # piece ids used at the start
    leaves: dict[int, np.ndarray] = field(default_factory=dict)  # refinement: id -> finest ids

    @property
    def rows(self) -> int:
        return self.matrices.shape[1]

    @cached_property
    def _refinable(self) -> np.ndarray:
        mask = np.zeros(len(self.matrices), dtype=bool)
        mask[list(self.leaves)] = True
        return mask

    def refinable(self, ids: np.ndarray) -> np.ndarray:
        """Whether each piece ``ids`` has finer descendants."""
        return self._refinable[ids]

    def split(self, ids: np.ndarray, mask: np.ndarray, *carried: np.ndarray):
        """Replace the pieces ``ids[mask]`` by their finest descendants. Arrays in ``carried``
        (one entry per piece: drone, direction, ...) are repeated alongside. Returns the new
        ids followed by the new carried arrays."""
        mask = mask & self.refinable(ids)
        if not mask.any():
            return (ids, *carried)
        kids = np.stack([self.leaves[int(i)] for i in ids[mask]])  # (R, fan)
        fan = kids.shape[1]
        out = [np.concatenate([ids[~mask], kids.ravel()])]
        out += [np.concatenate([c[~mask], np.repeat(c[mask], fan, axis=0)]) for c in carried]
        return tuple(out)


@cache
def make_library(
    degree: int, kind: str, param: int, start_level: int, max_level: int
) -> PieceLibrary:
    """Piece library for curves of ``degree`` under a constraint strategy (cached: its arrays
    are read-only)."""
    lib = _build_library(degree, kind, param, start_level, max_level)
    for a in (lib.matrices, lib.intervals, lib.initial, *lib.leaves.values()):
        a.setflags(write=False)
    return lib


def _build_library(
    degree: int, kind: str, param: int, start_level: int, max_level: int
) -> PieceLibrary:
    n = degree
    if kind == "hull":
        return PieceLibrary(np.eye(n + 1)[None], np.array([[0.0, 1.0]]), np.array([0]))
    if kind == "elevate":
        return PieceLibrary(
            bezier.elevation_matrix(n, param)[None], np.array([[0.0, 1.0]]), np.array([0])
        )
    if kind == "subdivide":
        edges = np.linspace(0.0, 1.0, param + 1)
        return PieceLibrary(
            bezier.split_matrices(n, param),
            np.stack([edges[:-1], edges[1:]], axis=1),
            np.arange(param),
        )
    if kind != "adaptive":
        raise ValueError(f"unknown constraint strategy {kind!r}")
    mats: list[np.ndarray] = []
    ivals: list[tuple[float, float]] = []
    level_ids: list[np.ndarray] = []
    for level in range(max_level + 1):
        cnt = 2**level
        level_ids.append(np.arange(len(mats), len(mats) + cnt))
        for s in range(cnt):
            a, b = s / cnt, (s + 1) / cnt
            mats.append(bezier.interval_matrix(n, a, b))
            ivals.append((a, b))
    leaves = {}
    finest = level_ids[max_level]
    per = 1
    for level in range(max_level - 1, start_level - 1, -1):
        per *= 2
        for s, pid in enumerate(level_ids[level]):
            leaves[int(pid)] = finest[s * per : (s + 1) * per]
    return PieceLibrary(np.stack(mats), np.array(ivals), level_ids[start_level], leaves)
