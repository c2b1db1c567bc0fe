"""Input limits shared by the mission and plan readers (see the Limits sections of
``docs/mission-format.md`` and ``docs/plan-format.md``).

Every bound is checked once, before any planning or checking work, so that hostile or
mistaken input ends in a clear message (exit 2) instead of a crash or a memory blow-up.
"""

from __future__ import annotations

import math
import os
from typing import Any

import numpy as np

from .boxes import count_close_box_pairs
from .errors import GcsBezierError

#: bytes: a mission or plan file larger than this is refused before it is parsed
MAX_FILE_BYTES = 10 * 1024 * 1024
#: levels of nesting (lists and mappings, aliases expanded) in a mission or plan file
MAX_DEPTH = 20
#: YAML nodes after expanding aliases (a "billion laughs" document is refused early)
MAX_NODES = 1_000_000
#: m: largest absolute coordinate (positions, control points, geofence, obstacle centres)
MAX_POSITION = 1e6
#: m/s and m/s^2: largest speed and acceleration limits (v_max, a_max)
MAX_SPEED = 1e3
MAX_ACCEL = 1e4
#: m/s or m/s^2: largest component of a boundary velocity/acceleration or obstacle velocity
MAX_STATE = 1e6
#: s: a mission's duration is within [MIN_DURATION, MAX_DURATION]
MIN_DURATION = 1e-3
MAX_DURATION = 1e5
#: s: shortest plan segment (a mission of MIN_DURATION cut into 32 segments fits)
MIN_SEGMENT_DURATION = 1e-5
#: control points of one plan segment (degree <= 63) and segments of one plan drone
MAX_CONTROL_POINTS = 64
MAX_PLAN_SEGMENTS = 1024
#: drones of one plan, and of one mission
MAX_PLAN_DRONES = 1000
#: bytes: estimated planner memory above which a mission is refused up front
MAX_PROBLEM_BYTES = 1 << 30


#: float64 values held per separation-row coefficient (pieces, copies, work arrays); fitted to
#: the measured peak memory of ``plan`` on examples/swap50.yaml (about 33 kB per drone pair)
ROW_COPIES = 16
#: QP columns up to which the planner's QP is dense (DAQP); beyond, its matrices are sparse
DENSE_COLUMNS = 200
#: the drone pairs counted as able to come near: their straight lines' boxes within this many
#: times R + 2e of each other (the planner's iterates bend away from the straight lines by a
#: few R)
NEAR_REACH = 3.0


class FileTooLarge(GcsBezierError, ValueError):
    """A file larger than :data:`MAX_FILE_BYTES` (not read then)."""


def read_bounded(path: str | os.PathLike[str]) -> bytes:
    """The bytes of ``path``; :class:`FileTooLarge` past :data:`MAX_FILE_BYTES`."""
    with open(path, "rb") as f:
        raw = f.read(MAX_FILE_BYTES + 1)
    if len(raw) > MAX_FILE_BYTES:
        raise FileTooLarge(f"file too large: more than {MAX_FILE_BYTES // 2**20} MiB")
    return raw


def int_limit_message(exc: ValueError) -> str:
    """Python's int-str limit error (a parser met a very long integer), without the advice."""
    return "value refused: " + str(exc).split("; use")[0]


def problem_bytes(
    drones: int, obstacles: int, dims: int, degree: int, segments: int, pairs: int | None = None
) -> int:
    """Rough planner memory (bytes): the separation rows of ``pairs`` drone pairs (default:
    every pair) and of every drone and obstacle (segments x control points each, over a
    segment's control points per axis), the index of every pair, and the dense QP Hessian of a
    fleet small enough for the dense solver (free coefficients of all drones, squared)."""
    every = drones * (drones - 1) // 2
    nz = max(segments * (degree - 2) - 3, 1)
    groups = (every if pairs is None else pairs) + drones * obstacles
    rows = groups * segments * (degree + 1)
    cols = drones * dims * nz
    dense = cols * cols if cols <= DENSE_COLUMNS else 0
    return 8 * (ROW_COPIES * rows * dims * (degree + 1) + dense + 2 * every)


def max_drones(obstacles: int, dims: int, degree: int, segments: int) -> int:
    """The largest fleet whose :func:`problem_bytes` (every pair near) fits in
    :data:`MAX_PROBLEM_BYTES`."""
    lo, hi = 1, 2
    while problem_bytes(hi, obstacles, dims, degree, segments) <= MAX_PROBLEM_BYTES:
        lo, hi = hi, hi * 2
    while hi - lo > 1:
        mid = (lo + hi) // 2
        fits = problem_bytes(mid, obstacles, dims, degree, segments) <= MAX_PROBLEM_BYTES
        lo, hi = (mid, hi) if fits else (lo, mid)
    return lo


def near_pairs(starts: np.ndarray, goals: np.ndarray, reach: float) -> int:
    """How many drone pairs can come near: the boxes of their straight lines from ``starts``
    to ``goals`` (``(N, d)``; a rest-to-rest straight line's control points span that box)
    within ``reach`` (``boxes.count_close_box_pairs``). The planner screens its pairs by the
    same boxes of its iterates, which bend away from the straight lines by a few R."""
    lo, hi = np.minimum(starts, goals), np.maximum(starts, goals)
    return count_close_box_pairs(lo, hi, reach)


def size_problem(
    drones: int, obstacles: int, dims: int, degree: int, segments: int, pairs: int | None = None
) -> str:
    """A message if the problem would not fit in memory, else ``""``; ``pairs``: the drone
    pairs that can come near (:func:`near_pairs`; default every pair)."""
    if drones > MAX_PLAN_DRONES:
        return f"too large to plan: {drones} drones, at most {MAX_PLAN_DRONES} in one mission"
    need = problem_bytes(drones, obstacles, dims, degree, segments, pairs)
    if need <= MAX_PROBLEM_BYTES:
        return ""
    every = drones * (drones - 1) // 2
    limit = f"{need / 2**30:.1f} GiB (limit {MAX_PROBLEM_BYTES / 2**30:g} GiB)"
    if pairs is None:
        fit = max_drones(obstacles, dims, degree, segments)
        return (
            f"too large to plan: {drones} drones x {segments} segments x {degree + 1} control "
            f"points x {every} pairs would need about {limit}; with these settings at most "
            f"{fit} drones fit (fewer segments or a lower degree let more fit)"
        )
    per_pair = problem_bytes(drones, obstacles, dims, degree, segments, pairs + 1) - need
    fit = max(0, pairs - (need - MAX_PROBLEM_BYTES + per_pair - 1) // per_pair)
    return (
        f"too large to plan: {drones} drones, {pairs} of their {every} pairs can come near "
        f"each other, x {segments} segments x {degree + 1} control points would need about "
        f"{limit}; with these settings at most {fit} pairs near each other fit (spread the "
        "drones out, fewer segments or a lower degree)"
    )


def number_problem(value: Any, low: float, high: float, unit: str = "") -> str:
    """Why ``value`` is not a real number (not bool, not str) within ``[low, high]``, or ``""``."""
    if isinstance(value, bool) or not isinstance(value, int | float):
        return f"expected a number (got {_short(value)})"
    try:
        x = float(value)
    except OverflowError:
        # only an int overflows float()
        assert isinstance(value, int)
        digits = int(abs(value).bit_length() * math.log10(2)) + 1
        return f"number too large (got an integer of about {digits} digits)"
    if not math.isfinite(x):
        return f"must be a finite number (got {x})"
    if not low <= x <= high:
        return f"must be between {low:g} and {high:g}{unit} (got {x:g})"
    return ""


def depth_problem(data: Any) -> str:
    """A message if ``data`` (lists and dicts) nests deeper than MAX_DEPTH, else ``""``."""
    stack: list[tuple[Any, int]] = [(data, 1)]
    while stack:
        node, depth = stack.pop()
        if not isinstance(node, list | dict):
            continue
        if depth > MAX_DEPTH:
            return f"nested more than {MAX_DEPTH} levels deep"
        children = node.values() if isinstance(node, dict) else node
        stack.extend((child, depth + 1) for child in children)
    return ""


def _short(value: Any, limit: int = 40) -> str:
    if isinstance(value, dict):
        return "a mapping"
    if isinstance(value, list):
        return f"a list of {len(value)} items"
    text = repr(value) if not isinstance(value, int) or abs(value) < 10**30 else "a huge integer"
    return text if len(text) <= limit else text[: limit - 3] + "..."
