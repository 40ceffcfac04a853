"""The agent's top-down map: a world grid accumulated from depth frames, as array operations.

Every episode owns one flat ``uint32`` grid of ``rows * cols`` cells. A cell's four bytes are
the four channels of the map observation (:data:`MAP_CHANNELS`: occupied, explored, visited by
the agent, sampled there), each 0 or 255, so an observation crop is one gather viewed as bytes.
A grid starts empty; a step ORs in the cells its view marks. Those cells are precomputed per
(node, heading) at load, so marking B episodes is one gather plus one scatter over the
concatenated cell lists (a CSR table).

Cell (i, j) covers x in [x0 + j * cell, x0 + (j + 1) * cell) and y likewise with i; the flat
index is ``i * cols + j``. Origins are chosen so that navigation nodes lie at cell centres.

The observation is an egocentric crop: the agent's cell at pixel (S/2, S/2), its heading
pointing up (towards row 0), its left to the left. Headings are multiples of 90 degrees, so the
rotated crop is an exact gather through one offset table per heading.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

#: map observation channels, in order: byte c of a grid cell is channel c
MAP_CHANNELS = ("occupied", "explored", "visited", "sampled")


def _channel_flag(c: int) -> np.uint32:
    """The uint32 whose byte c (in memory order, whatever the machine's endianness) is 255."""
    b = np.zeros(4, np.uint8)
    b[c] = 255
    return b.view(np.uint32)[0]


OCCUPIED, EXPLORED, VISITED, SAMPLED = (_channel_flag(c) for c in range(4))


@dataclass(frozen=True)
class GridLayout:
    """Where a scene's world grid lies: origin (x0, y0) of cell (0, 0)'s corner, cell side (m),
    and shape (rows along y, cols along x)."""

    origin: tuple[float, float]
    cell: float
    rows: int
    cols: int

    @property
    def size(self) -> int:
        return self.rows * self.cols

    def cell_ij(self, xy: np.ndarray) -> np.ndarray:
        """(..., 2) int (row, col) of the cells holding points (..., 2)."""
        xy = np.asarray(xy, dtype=np.float64)
        j = np.floor((xy[..., 0] - self.origin[0]) / self.cell).astype(np.int64)
        i = np.floor((xy[..., 1] - self.origin[1]) / self.cell).astype(np.int64)
        return np.stack([i, j], axis=-1)

    def flat(self, xy: np.ndarray) -> np.ndarray:
        """Flat indices of the cells holding points (..., 2); ValueError if any is outside."""
        ij = self.cell_ij(xy)
        inside = ((ij[..., 0] >= 0) & (ij[..., 0] < self.rows)
                  & (ij[..., 1] >= 0) & (ij[..., 1] < self.cols))
        if not inside.all():
            bad = np.asarray(xy)[~inside][0]
            raise ValueError(f"point {tuple(np.round(bad, 3))} lies outside the map grid "
                             f"(origin {self.origin}, {self.rows} x {self.cols} cells of "
                             f"{self.cell} m); enlarge the grid margin")
        return ij[..., 0] * self.cols + ij[..., 1]

    def centre(self, flat: np.ndarray) -> np.ndarray:
        """(..., 2) xy of the centres of cells given by flat indices."""
        flat = np.asarray(flat)
        i, j = np.divmod(flat, self.cols)
        return np.stack([self.origin[0] + (j + 0.5) * self.cell,
                         self.origin[1] + (i + 0.5) * self.cell], axis=-1)


def grid_extent(nodes: np.ndarray, cell: float, margin: float) -> tuple[tuple[float, float],
                                                                        int, int]:
    """Origin and shape of a grid covering ``nodes`` (Nn, 2) plus ``margin`` metres on each
    side, placed so that nodes lie at cell centres (their spacing being a multiple of ``cell``
    or not, the lowest node always does)."""
    lo = nodes.min(axis=0)
    hi = nodes.max(axis=0)
    pad = int(math.ceil(margin / cell))
    origin = (float(lo[0] - (pad + 0.5) * cell), float(lo[1] - (pad + 0.5) * cell))
    cols = int(math.ceil((hi[0] - lo[0]) / cell + 1e-9)) + 2 * pad + 1
    rows = int(math.ceil((hi[1] - lo[1]) / cell + 1e-9)) + 2 * pad + 1
    return origin, rows, cols


@dataclass(frozen=True)
class CellTable:
    """Ragged per-view cell lists, concatenated (CSR): view v marks
    ``cells[start[v] : start[v] + length[v]]``."""

    cells: np.ndarray  # (M,) int64 flat grid indices
    start: np.ndarray  # (V,) int64
    length: np.ndarray  # (V,) int64

    @classmethod
    def from_lists(cls, lists: list[np.ndarray]) -> CellTable:
        length = np.array([len(c) for c in lists], dtype=np.int64)
        start = np.concatenate([[0], np.cumsum(length)[:-1]]).astype(np.int64)
        cells = (np.concatenate(lists).astype(np.int64) if lists and length.sum()
                 else np.zeros(0, np.int64))
        return cls(cells=cells, start=start, length=length)

    @classmethod
    def concat(cls, tables: list[CellTable]) -> CellTable:
        """One table whose views are those of ``tables`` in order."""
        offsets = np.cumsum([0] + [len(t.cells) for t in tables[:-1]])
        return cls(cells=np.concatenate([t.cells for t in tables]),
                   start=np.concatenate([t.start + o for t, o in zip(tables, offsets,
                                                                     strict=True)]),
                   length=np.concatenate([t.length for t in tables]))

    def gather(self, views: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(episode row, cell) pairs of views (B,): row b repeated once per cell of view b."""
        if len(views) == 1:  # the single environment's case, without the repeat machinery
            s, n = int(self.start[views[0]]), int(self.length[views[0]])
            return np.zeros(n, np.int64), self.cells[s: s + n]
        lengths = self.length[views]
        total = int(lengths.sum())
        rows = np.repeat(np.arange(len(views)), lengths)
        within = np.arange(total) - np.repeat(np.cumsum(lengths) - lengths, lengths)
        return rows, self.cells[np.repeat(self.start[views], lengths) + within]


def mark_views(grid: np.ndarray, explored: CellTable, occupied: CellTable,
               views: np.ndarray, rows: np.ndarray | None = None) -> np.ndarray:
    """OR the cells of ``views`` (B,) into uint32 grids (B, G) in place; returns the number of cells
    (B,) that were unexplored before. ``rows`` picks the grid rows (default 0..B-1).

    Each view's explored list must hold unique cells (the count relies on it).
    """
    g = grid.shape[1]
    flat = grid.reshape(-1)
    which = np.arange(len(views)) if rows is None else np.asarray(rows)
    r, c = explored.gather(views)
    idx = which[r] * g + c
    new = np.bincount(r, weights=(flat[idx] & EXPLORED) == 0, minlength=len(views))
    flat[idx] |= EXPLORED
    r, c = occupied.gather(views)
    flat[which[r] * g + c] |= OCCUPIED
    return new.astype(np.int64)


def crop_deltas(size: int) -> tuple[np.ndarray, np.ndarray]:
    """(dx, dy), each (4, S, S) int64: the cell offsets of the egocentric crop's pixels from the
    agent's cell, one table per heading. Pixel (r, c) lies S/2 - r cells ahead of the agent
    and S/2 - c cells to its left."""
    half = size // 2
    ahead = (half - np.arange(size))[:, None] * np.ones((1, size), np.int64)
    left = np.ones((size, 1), np.int64) * (half - np.arange(size))[None, :]
    dx = np.empty((4, size, size), dtype=np.int64)
    dy = np.empty((4, size, size), dtype=np.int64)
    # (forward, left) unit vectors in (dx, dy) cells for headings +x, +y, -x, -y
    for k, ((fx, fy), (lx, ly)) in enumerate((((1, 0), (0, 1)), ((0, 1), (-1, 0)),
                                              ((-1, 0), (0, -1)), ((0, -1), (1, 0)))):
        dx[k] = ahead * fx + left * lx
        dy[k] = ahead * fy + left * ly
    return dx, dy


def crop_offsets(size: int, cols: int) -> np.ndarray:
    """(4, S, S) flat-index offsets of the crop's pixels (see :func:`crop_deltas`) on a grid
    of ``cols`` columns."""
    dx, dy = crop_deltas(size)
    return dy * cols + dx


def egocentric_crop(grid: np.ndarray, rows: np.ndarray, centre: np.ndarray,
                    heading: np.ndarray, offsets: np.ndarray) -> np.ndarray:
    """(R, S, S, 4) uint8 map observations (0 or 255 per channel of :data:`MAP_CHANNELS`) of
    rows ``rows`` (R,) of the uint32 grids (B, G), around cells ``centre`` (R,) facing
    ``heading`` (R,) in 0..3.

    The grids must carry a margin of S/2 cells around every reachable cell (see
    :func:`grid_extent`), so no offset leaves its grid.
    """
    g = grid.shape[1]
    idx = (np.asarray(rows) * g + centre)[:, None, None] + offsets[heading]
    crop = grid.reshape(-1)[idx]  # (R, S, S) uint32, a fresh array
    return crop.view(np.uint8).reshape(*crop.shape, 4)
