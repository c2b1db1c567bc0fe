"""The constraint rows of an SCP iterate written out whole (small fleets) against the same rows
written block by block (large fleets): the same matrix, bounds and margins."""

from __future__ import annotations

import copy
from pathlib import Path

import numpy as np
import pytest

from gcs_bezier.mission import load_mission
from gcs_bezier.planner.fleet import build_problem
from gcs_bezier.planner.scp import FleetQP

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"


@pytest.mark.parametrize(
    "name, duration",
    [("paper_ex1_two_drones", 15.0), ("paper_ex2_five_drones", 8.0)],
)
def test_written_rows_are_the_rows_written_block_by_block(name, duration):
    qp = FleetQP(build_problem(load_mission(EXAMPLES / f"{name}.yaml")))
    it = qp.solve(duration, max_iterations=2)  # directions from an iterate, refined pieces
    assert it.iterations >= 1
    rowset = qp._rows(duration, with_bounds=True)
    by_block = copy.copy(rowset)
    by_block.written = False
    assert rowset.written
    assert rowset.sep.size and rowset.block.size
    rng = np.random.default_rng(1)
    idx = np.sort(rng.choice(rowset.lower.size - 1, min(200, rowset.lower.size - 1), replace=False))
    idx = np.concatenate([idx, [rowset.lower.size - 1]])  # and the slack row
    for rows in (idx, np.arange(rowset.lower.size)):
        a, lo, up = rowset.dense(rows)
        b, lo_b, up_b = by_block.dense(rows)
        np.testing.assert_allclose(a, b, rtol=1e-12, atol=1e-12)
        np.testing.assert_array_equal(lo, lo_b)
        np.testing.assert_array_equal(up, up_b)
    for x in (np.concatenate([qp.z, [0.0]]), rng.normal(size=rowset.n_cols)):
        np.testing.assert_allclose(rowset.margins(x), by_block.margins(x), rtol=1e-9, atol=1e-9)
        # and the margins are those of the written matrix itself
        a, lo, up = rowset.dense(np.arange(rowset.lower.size))
        v = a @ x
        np.testing.assert_allclose(rowset.margins(x), np.minimum(v - lo, up - v), atol=1e-9)
