"""Frontier exploration: go to the nearest frontier of the built map by a shortest path over
known free space, sampling every T / N steps.

The agent keeps its own allocentric map in the start frame, pasting in each egocentric map
crop it observes (un-rotated by its heading reading, placed at its position reading; exact
without pose noise). It plans on the lattice of its own 1 m moves (the start pose plus integer
metres):

- a lattice node is *free* if the map cell under it is explored and no occupied cell lies
  within the agent's radius (or if the agent has stood there);
- an edge between neighbouring nodes is *passable* unless an occupied cell (dilated by the
  agent's radius) lies on the straight move, or a MoveForward along it collided;
- a *frontier* is a free, unvisited node with a passable edge to a neighbour whose 1 m block
  is less than half explored.

Each step it takes a breadth-first shortest path over free nodes and passable edges to the
nearest frontier and turns towards, or moves to, the path's next node; with no frontier left it
falls back to a forward-biased random walk.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from activerir.agents.base import Agent
from activerir.env.config import MOVE_FORWARD, TURN_LEFT, TURN_RIGHT, EnvConfig
from activerir.env.mapping import crop_deltas

#: lattice steps (d_col, d_row) of headings +x, +y, -x, -y in the start frame
_STEPS = np.array([[1, 0], [0, 1], [-1, 0], [0, -1]])


@dataclass
class _EpisodeMap:
    known: np.ndarray  # (G, G) bool: explored cells
    occupied: np.ndarray  # (G, G) bool
    blocked_cells: np.ndarray  # (G, G) bool: occupied dilated by the agent's radius
    visited: set[tuple[int, int]] = field(default_factory=set)  # lattice (col, row)
    blocked: set[tuple[int, int, int]] = field(default_factory=set)  # (col, row, heading)
    # (n, n) explored cells per lattice block, kept as cells become known (what _lattice
    # asks of `known` every step; counting it anew cost a third of a step)
    known_blocks: np.ndarray | None = None
    # (n, n) bool: the visited nodes inside the planned lattice, indexed [row, col]
    visited_lattice: np.ndarray | None = None


def _first_frontier(e_ok: np.ndarray, n_ok: np.ndarray, front: np.ndarray, start: int
                    ) -> int | None:
    """The first node of a shortest path from ``start`` to the nearest ``front`` node over the
    (n, n) lattice's passable edges east ``e_ok`` (n, n-1) and north ``n_ok`` (n-1, n), or None.

    A breadth-first search that visits each node's neighbours in increasing flat index (south,
    west, east, north) and stops at the first frontier node it discovers: the node, and the
    path, that a full search's discovery order would give first, without building the graph
    or searching the rest of the map."""
    n = e_ok.shape[0]
    east, north, is_front = e_ok.ravel().tolist(), n_ok.ravel().tolist(), front.ravel().tolist()
    pred = {start: start}
    queue = deque([start])
    while queue:
        v = queue.popleft()
        r, c = divmod(v, n)
        for ok, w in ((r > 0 and north[v - n], v - n), (c > 0 and east[v - r - 1], v - 1),
                      (c < n - 1 and east[v - r], v + 1), (r < n - 1 and north[v], v + n)):
            if ok and w not in pred:
                pred[w] = v
                if is_front[w]:
                    while pred[w] != start:
                        w = pred[w]
                    return w
                queue.append(w)
    return None


def _dilate(grid: np.ndarray, steps: int) -> np.ndarray:
    """``grid`` dilated ``steps`` times by the 4-neighbour cross, cells outside it empty: every
    cell within Manhattan distance ``steps`` of a set one (``ndimage.binary_dilation`` with
    ``iterations=steps``, as shifted ORs: a fraction of its cost on the small windows here)."""
    out = grid.copy()
    h, w = grid.shape
    for dr in range(-steps, steps + 1):
        for dc in range(-(steps - abs(dr)), steps - abs(dr) + 1):
            if (dr or dc) and abs(dr) < h and abs(dc) < w:
                out[max(dr, 0): h + min(dr, 0), max(dc, 0): w + min(dc, 0)] |= \
                    grid[max(-dr, 0): h + min(-dr, 0), max(-dc, 0): w + min(-dc, 0)]
    return out


def _pack_bits(grid: np.ndarray) -> np.ndarray:
    """A (G, G) bool grid as compressed bits (uint8; mostly empty maps take a few KB)."""
    import zlib

    return np.frombuffer(zlib.compress(np.packbits(grid).tobytes(), 6), np.uint8).copy()


def _unpack_bits(data: np.ndarray, g: int) -> np.ndarray:
    """Inverse of :func:`_pack_bits` for a (g, g) grid; ValueError if it is not one."""
    import zlib

    try:
        bits = np.frombuffer(zlib.decompress(np.asarray(data, np.uint8).tobytes()), np.uint8)
    except zlib.error as e:
        raise ValueError(f"a frontier map that does not decompress ({e})") from None
    if len(bits) != (g * g + 7) // 8:
        raise ValueError(f"a frontier map of {len(bits) * 8} cells; this agent plans on "
                         f"({g}, {g}) (another map_cell or lattice?)")
    return np.unpackbits(bits, count=g * g).reshape(g, g).astype(bool)


class FrontierAgent(Agent):
    """Frontier exploration on the agent's own map.

    Args:
        map_cell: the environment's map cell (m); must match its ``EnvConfig.map_cell``.
        map_size: the environment's map crop side (cells).
        lattice_radius: lattice nodes planned over in each direction from the start (m).
        radius: the agent's radius (m) for clearance checks.
        time_budget, sample_budget, seed: see :class:`~activerir.agents.base.Agent`.
    """

    name = "frontier"

    def __init__(self, time_budget: int = EnvConfig.time_budget,
                 sample_budget: int = EnvConfig.sample_budget,
                 seed: int | None = None, map_cell: float = 0.1, map_size: int = 64,
                 lattice_radius: int = 25, radius: float = 0.2) -> None:
        super().__init__(time_budget, sample_budget, seed)
        block = round(1.0 / map_cell)
        if abs(block * map_cell - 1.0) > 1e-6:
            raise ValueError(f"map_cell={map_cell}: the frontier agent needs a cell that "
                             "divides the 1 m step")
        self.cell, self.size, self.block = map_cell, map_size, block
        self.lat = lattice_radius
        self.n_lat = 2 * lattice_radius + 1
        self.pad = map_size // 2 + 1
        self.grid = self.n_lat * block + 2 * self.pad
        self.centre0 = self.pad + lattice_radius * block + block // 2  # cell of lattice (0, 0)
        self.clearance = int(np.ceil(radius / map_cell))
        # crop pixel -> (d_col, d_row) in the start frame, per relative heading
        self._dx, self._dy = crop_deltas(map_size)
        self._maps: list[_EpisodeMap] = []

    def state_dict(self) -> dict[str, Any]:
        """The base agent's state and every episode's map (grids, visited and blocked nodes
        as integer arrays)."""
        maps = [{"known": _pack_bits(m.known), "occupied": _pack_bits(m.occupied),
                 "blocked_cells": _pack_bits(m.blocked_cells),
                 "visited": np.array(sorted(m.visited), np.int64).reshape(-1, 2),
                 "blocked": np.array(sorted(m.blocked), np.int64).reshape(-1, 3)}
                for m in self._maps]
        return {**super().state_dict(), "maps": maps}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        super().load_state_dict(state)
        g = self.grid
        maps = []
        for m in state["maps"]:
            known, occupied, blocked = (_unpack_bits(m[k], g) for k in
                                        ("known", "occupied", "blocked_cells"))
            maps.append(_EpisodeMap(known, occupied, blocked,
                {(int(c), int(r)) for c, r in np.asarray(m["visited"]).reshape(-1, 2)},
                {(int(c), int(r), int(k)) for c, r, k in np.asarray(m["blocked"]).reshape(-1, 3)},
                self._count_blocks(known)))
            maps[-1].visited_lattice = self._visited_lattice(maps[-1].visited)
        self._maps = maps

    def _count_blocks(self, known: np.ndarray) -> np.ndarray:
        """(n, n) explored cells per lattice block of a (G, G) map."""
        n, b, p = self.n_lat, self.block, self.pad
        return known[p: p + n * b, p: p + n * b].reshape(n, b, n, b).sum(axis=(1, 3))

    def _visited_lattice(self, visited: set[tuple[int, int]]) -> np.ndarray:
        """(n, n) bool [row, col] of the ``visited`` nodes inside the planned lattice."""
        out = np.zeros((self.n_lat, self.n_lat), bool)
        for cx, cy in visited:
            if abs(cx) <= self.lat and abs(cy) <= self.lat:
                out[cy + self.lat, cx + self.lat] = True
        return out

    def start_batch(self, num_envs: int) -> None:
        self._maps = [self._new_map() for _ in range(num_envs)]

    def start_episodes(self, rows: np.ndarray, obs: dict[str, np.ndarray]) -> None:
        for r in rows:
            self._maps[r] = self._new_map()

    def _new_map(self) -> _EpisodeMap:
        g, n = self.grid, self.n_lat
        return _EpisodeMap(np.zeros((g, g), bool), np.zeros((g, g), bool),
                           np.zeros((g, g), bool), known_blocks=np.zeros((n, n), np.int64),
                           visited_lattice=np.zeros((n, n), bool))

    # ------------------------------------------------------------------ acting
    def motions(self, obs: dict[str, np.ndarray], collided: np.ndarray) -> np.ndarray:
        out = np.empty(len(collided), np.int64)
        for i in range(len(collided)):
            out[i] = self._motion(i, {k: v[i] for k, v in obs.items()}, bool(collided[i]))
        return out

    def _motion(self, i: int, obs: dict[str, np.ndarray], collided: bool) -> int:
        m = self._maps[i]
        x, y, s, c = (float(v) for v in obs["pose"])
        k = int(np.round(np.arctan2(s, c) / (np.pi / 2))) % 4
        here = (int(round(x)), int(round(y)))
        if collided and self._last_motion is not None:
            m.blocked.add((*here, k))
        m.visited.add(here)
        if abs(here[0]) <= self.lat and abs(here[1]) <= self.lat:
            assert m.visited_lattice is not None
            m.visited_lattice[here[1] + self.lat, here[0] + self.lat] = True
        self._paste(m, obs["map"], x, y, k)
        nxt = self._next_node(m, here)
        if nxt is None:  # nothing left to explore: wander
            if collided or self.rng.random() < 0.3:
                return int(self.random_turns(1)[0])
            return MOVE_FORWARD
        want = int(np.flatnonzero((_STEPS == np.subtract(nxt, here)).all(axis=1))[0])
        if want == k:
            return MOVE_FORWARD
        return TURN_RIGHT if want == (k + 3) % 4 else TURN_LEFT

    def _paste(self, m: _EpisodeMap, crop: np.ndarray, x: float, y: float, k: int) -> None:
        col = self.centre0 + int(round(x / self.cell))
        row = self.centre0 + int(round(y / self.cell))
        cols, rows = col + self._dx[k], row + self._dy[k]
        ok = (cols >= 0) & (cols < self.grid) & (rows >= 0) & (rows < self.grid)
        explored = (crop[..., 1] > 0) & ok
        occupied = (crop[..., 0] > 0) & ok
        r_e, c_e = rows[explored], cols[explored]
        new = ~m.known[r_e, c_e]
        if new.any():  # count each newly known cell once in its lattice block
            cells = np.unique(r_e[new] * self.grid + c_e[new])
            br, bc = (cells // self.grid - self.pad) // self.block, \
                (cells % self.grid - self.pad) // self.block
            inside = (br >= 0) & (br < self.n_lat) & (bc >= 0) & (bc < self.n_lat)
            assert m.known_blocks is not None
            np.add.at(m.known_blocks, (br[inside], bc[inside]), 1)
        m.known[r_e, c_e] = True
        r_occ, c_occ = rows[occupied], cols[occupied]
        if not len(r_occ):
            return
        m.occupied[r_occ, c_occ] = True
        # Dilation is local (a cell is blocked iff an occupied cell lies within `clearance`
        # cross-steps), so only the window around the new cells changes: re-dilating it alone
        # equals dilating the whole map, at a fraction of the cost (26 ms a step on the whole).
        cl, g = self.clearance, self.grid
        r0, r1 = max(int(r_occ.min()) - cl, 0), min(int(r_occ.max()) + cl + 1, g)
        c0, c1 = max(int(c_occ.min()) - cl, 0), min(int(c_occ.max()) + cl + 1, g)
        R0, R1, C0, C1 = max(r0 - cl, 0), min(r1 + cl, g), max(c0 - cl, 0), min(c1 + cl, g)
        win = _dilate(m.occupied[R0:R1, C0:C1], cl)
        m.blocked_cells[r0:r1, c0:c1] = win[r0 - R0: r1 - R0, c0 - C0: c1 - C0]

    # ------------------------------------------------------------------ planning
    def _lattice(self, m: _EpisodeMap) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """free (n, n), passable edges east (n, n-1) and north (n-1, n), block known (n, n);
        arrays indexed [row, col] of lattice nodes."""
        n, b = self.n_lat, self.block
        c0 = self.pad + b // 2  # the cell of the first lattice centre; then every b-th
        centres = slice(c0, c0 + (n - 1) * b + 1, b)  # (strided views, no gathers)
        blocked = m.blocked_cells
        assert m.visited_lattice is not None
        free = (m.known[centres, centres] & ~blocked[centres, centres]) | m.visited_lattice
        # no blocked cell on each straight move between neighbouring centres (the cells after
        # one centre up to and including the next)
        span = slice(c0 + 1, c0 + (n - 1) * b + 1)
        east = ~blocked[centres, span].reshape(n, n - 1, b).any(axis=2)
        north = ~blocked[span, centres].reshape(n - 1, b, n).any(axis=1)
        for cx, cy, k in m.blocked:
            r, c = cy + self.lat, cx + self.lat
            dc, dr = _STEPS[k]
            if k in (0, 2):
                cc = c if dc > 0 else c - 1
                if 0 <= r < n and 0 <= cc < n - 1:
                    east[r, cc] = False
            else:
                rr = r if dr > 0 else r - 1
                if 0 <= rr < n - 1 and 0 <= c < n:
                    north[rr, c] = False
        assert m.known_blocks is not None
        known = m.known_blocks / float(b * b)  # the explored fraction of each block
        return free, east, north, known

    def _next_node(self, m: _EpisodeMap, here: tuple[int, int]) -> tuple[int, int] | None:
        """The first node of a shortest path to the nearest frontier, or None."""
        n, lat = self.n_lat, self.lat
        if abs(here[0]) > lat or abs(here[1]) > lat:
            return None
        free, east, north, known = self._lattice(m)
        e_ok = east & free[:, :-1] & free[:, 1:]
        n_ok = north & free[:-1, :] & free[1:, :]
        # frontier: free, unvisited, with a passable edge into a mostly unknown block
        unknown = known < 0.5
        front = np.zeros((n, n), bool)
        front[:, :-1] |= east & unknown[:, 1:]
        front[:, 1:] |= east & unknown[:, :-1]
        front[:-1, :] |= north & unknown[1:, :]
        front[1:, :] |= north & unknown[:-1, :]
        assert m.visited_lattice is not None
        front &= free & ~m.visited_lattice
        v = _first_frontier(e_ok, n_ok, front, (here[1] + lat) * n + here[0] + lat)
        if v is None:
            return None
        row, col = divmod(v, n)
        return (col - lat, row - lat)
