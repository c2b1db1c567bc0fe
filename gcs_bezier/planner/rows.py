"""Constraint rows of one SCP iterate, kept factored so that only the rows near the iterate are
ever written out as a dense QP matrix.

Columns are ``[z, slack]`` with ``z`` ordered (drone, axis, free control point). Every row is
scaled to unit length in ``z``, so a row's margin at an iterate is the distance, in control-point
space, from that iterate to the row's hyperplane; that is what ``select`` compares with a radius.
"""

from __future__ import annotations

import math
from collections.abc import Iterator
from dataclasses import dataclass

import numpy as np


@dataclass
class SeparationRows:
    """``n . (r_k(z)) + slack >= R`` for each item (piece of a relative curve) and control point
    ``k`` (eq. 23 through eq. 25), divided by the row norm."""

    a: np.ndarray  # (G,) drone index
    b: np.ndarray  # (G,) other drone index, -1 for an obstacle
    direction: np.ndarray  # (G, d)
    coef: np.ndarray  # (G, K, nz): piece matrix @ S for the item's segment
    norm: np.ndarray  # (G, K)
    rhs: np.ndarray  # (G, K) lower bound after moving the constant part over, divided by norm

    @property
    def size(self) -> int:
        return self.rhs.size

    def values(self, zz: np.ndarray, slack: float) -> np.ndarray:
        diff = zz[self.a] - np.where((self.b >= 0)[:, None, None], zz[self.b], 0.0)
        val = np.einsum("gd,gkf,gdf->gk", self.direction, self.coef, diff)
        return ((val + slack) / self.norm).ravel()

    def matrix(self, n_drones: int) -> np.ndarray:
        """Every row over ``[z, slack]``, ``(size, N d nz + 1)``: ``n c_k / |row|`` on drone a's
        block, its negative on drone b's, ``1 / |row|`` on the slack. Written by broadcasting
        (a sign per item and drone), without a fancy index per block."""
        g, k, nz = self.coef.shape
        d = self.direction.shape[1]
        inv = 1.0 / self.norm
        per_point = self.direction[:, None, :, None] * (self.coef * inv[:, :, None])[:, :, None, :]
        sign = np.zeros((g, n_drones))
        sign[np.arange(g), self.a] = 1.0
        pair = np.flatnonzero(self.b >= 0)
        sign[pair, self.b[pair]] = -1.0
        n_z = n_drones * d * nz
        out = np.empty((g * k, n_z + 1))
        blocks = sign[:, None, :, None] * per_point.reshape(g, k, 1, d * nz)  # (G, K, N, d nz)
        out[:, :-1] = blocks.reshape(g * k, n_z)
        out[:, -1] = inv.ravel()
        return out


@dataclass
class BoundRows:
    """``lower <= d^m y / dsigma^m <= upper`` on the control points of order-``m`` pieces.

    ``m = 1, 2``: ``-lim h^m <= ... <= lim h^m`` on derivative control points (eq. 21-22);
    ``m = 0``: the position's own control points inside the geofence box (asymmetric bounds).
    """

    drone: np.ndarray  # (B,)
    axis: np.ndarray  # (B,)
    coef: np.ndarray  # (B, K, nz), unit rows
    lower: np.ndarray  # (B, K)
    upper: np.ndarray  # (B, K)
    order: int = 1  # 0 position (geofence), 1 velocity, 2 acceleration

    @property
    def size(self) -> int:
        return self.lower.size

    def values(self, zz: np.ndarray) -> np.ndarray:
        return np.einsum("gkf,gf->gk", self.coef, zz[self.drone, self.axis]).ravel()


DENSE_BLOCK = 200_000  # entries up to which a block of rows is written out as a matrix
DENSE_ROWS = 200_000  # entries up to which every candidate row of an iterate is written out
MATRIX_VALUES = 20_000  # entries up to which row values come from that matrix


class BoundBlock:
    """The bound rows of every bounded order (geofence, velocity, acceleration) as one block.

    They do not change between SCP iterates at one duration until a bound piece is refined, so
    the planner keeps the block across iterations: its bounds in one array and, when small,
    its rows written out once as a matrix over ``z`` (the small fleets' hot path)."""

    def __init__(
        self,
        bounds: list[BoundRows],
        n_drones: int,
        dims: int,
        nz: int,
        same_rows: BoundBlock | None = None,
    ):
        """``same_rows``: a block with the same rows (bound pieces), at another duration or
        with other bounds; its written matrices serve this one too."""
        self.bounds = bounds
        self.shape = (n_drones, dims, nz)
        self.size = sum(b.size for b in bounds)
        self.lower = np.concatenate([b.lower.ravel() for b in bounds] + [np.zeros(0)])
        self.upper = np.concatenate([b.upper.ravel() for b in bounds] + [np.zeros(0)])
        self._matrix: np.ndarray | None = None
        self._with_slack: np.ndarray | None = None
        if same_rows is not None:
            self._matrix, self._with_slack = same_rows._matrix, same_rows._with_slack

    def matrix(self) -> np.ndarray:
        """Every row over ``z`` (``(size, N d nz)``), written once when first asked for: a view
        of :meth:`matrix_with_slack`."""
        if self._matrix is None:
            self._matrix = self.matrix_with_slack()[:-1, :-1]
        return self._matrix

    def matrix_with_slack(self) -> np.ndarray:
        """Every row over ``[z, slack]`` (a zero slack column) and below them the row
        ``slack >= 0``, ``(size + 1, N d nz + 1)``; written once, in place (copied there from a
        matrix over ``z``, it cost example 2 ten times the write itself)."""
        if self._with_slack is None:
            n_d, d, nz = self.shape
            n_cols = n_d * d * nz + 1
            out = np.zeros((self.size + 1, n_cols))
            flat = out.reshape(-1)  # a view: out is contiguous
            offset = 0
            for b in self.bounds:
                row = offset + np.arange(b.size)
                start = row * n_cols + np.repeat(b.drone * d + b.axis, b.coef.shape[1]) * nz
                flat[start[:, None] + np.arange(nz)] = b.coef.reshape(-1, nz)
                offset += b.size
            out[-1, -1] = 1.0
            self._with_slack = out
        return self._with_slack

    def values(self, zz: np.ndarray) -> np.ndarray:
        if self._matrix is not None and self._matrix.size <= MATRIX_VALUES:
            return self._matrix @ zz.ravel()  # one product beats a call per order here
        return np.concatenate([b.values(zz) for b in self.bounds] + [np.zeros(0)])


class RowSet:
    """All candidate rows of an iterate: separation rows, bound rows (geofence, velocity,
    acceleration; a :class:`BoundBlock`), and ``slack >= 0``.

    When they are few (``written``: at most ``DENSE_ROWS`` entries), every row is written out
    once as two matrices over ``[z, slack]``: the separation rows, new with each iterate's
    directions, and the bound rows with the slack row, kept with the block across iterates.
    Row values are then two matrix products, and a selection of rows two row gathers."""

    def __init__(self, sep: SeparationRows, block: BoundBlock):
        self.sep = sep
        self.block = block
        self.bounds = block.bounds
        self.shape = block.shape
        self.n_cols = math.prod(self.shape) + 1
        self.lower = np.concatenate([sep.rhs.ravel(), block.lower, [0.0]])
        self.upper = np.concatenate([np.full(sep.size, np.inf), block.upper, [np.inf]])
        self.written = len(self.lower) * self.n_cols <= DENSE_ROWS
        self._sep_matrix: np.ndarray | None = None

    def _matrices(self) -> tuple[np.ndarray, np.ndarray]:
        if self._sep_matrix is None:
            self._sep_matrix = self.sep.matrix(self.shape[0])
        return self._sep_matrix, self.block.matrix_with_slack()

    def values(self, x: np.ndarray) -> np.ndarray:
        if self.written:
            sep, rest = self._matrices()
            return np.concatenate([sep @ x, rest @ x])
        zz = x[:-1].reshape(self.shape)
        return np.concatenate([self.sep.values(zz, x[-1]), self.block.values(zz), x[-1:]])

    def margins(self, x: np.ndarray) -> np.ndarray:
        """Signed distance of ``x`` inside each row's feasible side (negative: violated)."""
        v = self.values(x)
        return np.minimum(v - self.lower, self.upper - v)

    def entries(self, idx: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(row, column, value)`` of the selected rows' coefficients over ``[z, slack]``, row
        ``r`` being ``idx[r]``; every drone block of a row is written in full."""
        nz = self.shape[2]
        parts = [self._separation_entries(idx)]
        for r, cols, coef in self._bound_selection(idx):
            parts.append((np.repeat(r, nz), cols.ravel(), coef.ravel()))
        r = np.flatnonzero(idx == self.sep.size + self.block.size)  # slack >= 0
        parts.append((r, np.full(len(r), self.n_cols - 1), np.ones(len(r))))
        rows, cols, vals = zip(*parts, strict=True)
        return np.concatenate(rows), np.concatenate(cols), np.concatenate(vals)

    def _separation_values(
        self, idx: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Of the selected rows ``idx``: the positions ``r`` of the separation rows, their group
        ``g`` and control point ``k``, and their coefficients ``n c_k / |row|`` on drone a's
        block (``(len(r), d nz)``)."""
        _, d, nz = self.shape
        k_sep = self.sep.coef.shape[1] if self.sep.size else 1
        r = np.flatnonzero(idx < self.sep.size)
        g, k = np.divmod(idx[r], k_sep)
        vals = (
            self.sep.direction[g][:, :, None]
            * self.sep.coef[g, k][:, None, :]
            / self.sep.norm[g, k][:, None, None]
        ).reshape(len(r), d * nz)
        return r, g, k, vals

    def _separation_entries(self, idx: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """:meth:`entries` of the selected separation rows: ``+n c_k / |row|`` on drone a's
        block, the negative on drone b's (pairs), ``1 / |row|`` on the slack."""
        n_d, d, nz = self.shape
        r, g, k, vals = self._separation_values(idx)
        block = np.arange(d * nz)
        pair = self.sep.b[g] >= 0
        rows = [np.repeat(r, d * nz), np.repeat(r[pair], d * nz), r]
        cols = [
            ((self.sep.a[g] * d * nz)[:, None] + block).ravel(),
            ((self.sep.b[g][pair] * d * nz)[:, None] + block).ravel(),
            np.full(len(r), self.n_cols - 1),
        ]
        values = [vals.ravel(), -vals[pair].ravel(), 1.0 / self.sep.norm[g, k]]
        return np.concatenate(rows), np.concatenate(cols), np.concatenate(values)

    def dense(self, idx: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The selected rows ``idx`` (ascending) as a dense matrix over ``[z, slack]`` with their
        bounds (the matrix of :meth:`entries`): gathered from the written rows when
        ``written``, else written block by block."""
        if self.written:
            sep, rest = self._matrices()
            cut = int(np.searchsorted(idx, self.sep.size))
            out = np.concatenate([sep[idx[:cut]], rest[idx[cut:] - self.sep.size]])
            return out, self.lower[idx], self.upper[idx]
        n_d, d, nz = self.shape
        out = np.zeros((len(idx), self.n_cols))
        r, g, k, vals = self._separation_values(idx)
        if len(r):
            block = np.arange(d * nz)
            out[r[:, None], (self.sep.a[g] * d * nz)[:, None] + block] = vals
            pair = self.sep.b[g] >= 0
            out[r[pair][:, None], (self.sep.b[g][pair] * d * nz)[:, None] + block] = -vals[pair]
            out[r, -1] = 1.0 / self.sep.norm[g, k]
        offset = self.sep.size
        size = self.block.size
        if len(idx) == len(self.lower) and size * self.n_cols <= DENSE_BLOCK:
            out[offset : offset + size, :-1] = self.block.matrix()  # every row: as written
        else:
            for r, cols, coef in self._bound_selection(idx):
                out[r[:, None], cols] = coef
        out[idx == offset + size, -1] = 1.0
        return out, self.lower[idx], self.upper[idx]

    def _bound_selection(
        self, idx: np.ndarray
    ) -> Iterator[tuple[np.ndarray, np.ndarray, np.ndarray]]:
        """Per bound order, of the selected rows ``idx``: the positions ``r`` of its rows, their
        columns and their coefficients (both ``(len(r), nz)``, the row's drone axis block)."""
        _, d, nz = self.shape
        offset = self.sep.size
        for b in self.bounds:
            r = np.flatnonzero((idx >= offset) & (idx < offset + b.size))
            if len(r):
                g, k = np.divmod(idx[r] - offset, b.coef.shape[1])
                cols = ((b.drone[g] * d + b.axis[g]) * nz)[:, None] + np.arange(nz)
                yield r, cols, b.coef[g, k]
            offset += b.size

    def sparse(self, idx: np.ndarray):
        """:meth:`dense` as a ``scipy.sparse`` CSC matrix, never written out densely, with the
        bounds."""
        import scipy.sparse as sp  # only for the sparse solvers of large fleets

        row, col, val = self.entries(idx)
        out = sp.csc_matrix((val, (row, col)), shape=(len(idx), self.n_cols))
        return out, self.lower[idx], self.upper[idx]
