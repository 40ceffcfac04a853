"""The way sound has to go: source-receiver path lengths through the space the views saw free.

A wall between a source and a receiver does not silence the late field; it sends it round,
through the doors. How far round is what the level of an occluded pair's reverberation depends
on most after which rooms the two are in, and no per-point feature says it: whether the straight
segment is blocked (:mod:`activerir.models.sight`) tells that there is a detour, not its length.
:func:`route_features` reads it off the context alone: each view's horizon depth row is cast
back as 64 rays onto a floor grid (free where a ray passed, a wall where it stopped), and a
shortest path from receiver to source is taken through it, at cost 1 a metre in free cells and
:data:`UNSEEN_COST` in cells no view saw, never through a seen wall. With few views most of the
floor is unseen and the path is about ``UNSEEN_COST`` times the straight line; as the views
cover the rooms, it settles to the walking distance through the doors.
"""

from __future__ import annotations

import numpy as np

#: floor grid resolution (m) by default (level-cpu v2's); ``res`` arguments override it
RES_M = 0.25
#: cost per metre of a cell no view saw (a seen free cell costs 1)
UNSEEN_COST = 1.5
#: free cells stop this far (m) short of the surface a ray hit
WALL_MARGIN_M = 0.15
#: the grid reaches this far (m) beyond every pose, source and receiver
GRID_MARGIN_M = 1.0
#: route features per query (see :func:`route_features`)
ROUTE_DIM = 3

_FREE, _WALL = 1, 2


def floor_grid(poses: np.ndarray, scan: np.ndarray, lo: np.ndarray, shape: tuple[int, int],
               fov_deg: float = 90.0, max_depth: float = 10.0, res: float = RES_M
               ) -> np.ndarray:
    """(nx, ny) int8 cells: 0 unseen, 1 free, 2 wall, from views at ``poses`` (C, 3) with
    horizon z-depth ``scan`` (C, W) (:func:`~activerir.models.sight.horizon_scan`, column 0 on
    the left); cell (i, j) covers ``lo + (i, j) * res`` onwards."""
    nx, ny = shape
    state = np.zeros(shape, np.int8)
    poses = np.asarray(poses, np.float64)
    scan = np.asarray(scan, np.float64)
    if len(poses) == 0:
        return state
    w = scan.shape[1]
    half = np.tan(np.radians(fov_deg) / 2.0)
    slope = ((np.arange(w) + 0.5) / w * 2.0 - 1.0) * half  # (W,) to the right
    cos, sin = np.cos(poses[:, 2:3]), np.sin(poses[:, 2:3])  # (C, 1)
    # a column's ray: forward + slope * right, right = (sin, -cos); its range from the z-depth
    dx, dy = cos + slope * sin, sin - slope * cos  # (C, W)
    norm = np.sqrt(1.0 + slope * slope)  # (W,)
    rng = scan * norm
    ux, uy = dx / norm, dy / norm
    step = res / 2.0
    t = np.arange(0.0, max_depth * float(norm.max()), step)  # (S,)
    free = t[None, None, :] < (rng - WALL_MARGIN_M)[..., None]  # (C, W, S)
    px = poses[:, 0, None, None] + t * ux[..., None]
    py = poses[:, 1, None, None] + t * uy[..., None]
    _mark(state, lo, px[free], py[free], _FREE, res)
    hit = scan < max_depth - 1e-3
    hx = (poses[:, 0:1] + rng * ux)[hit]
    hy = (poses[:, 1:2] + rng * uy)[hit]
    _mark(state, lo, hx, hy, _WALL, res)  # walls win over free
    return state


def _mark(state: np.ndarray, lo: np.ndarray, x: np.ndarray, y: np.ndarray, value: int,
          res: float) -> None:
    i = np.floor((x - lo[0]) / res).astype(np.int64)
    j = np.floor((y - lo[1]) / res).astype(np.int64)
    ok = (i >= 0) & (i < state.shape[0]) & (j >= 0) & (j < state.shape[1])
    i, j = i[ok], j[ok]
    state[i, j] = np.maximum(state[i, j], value)


def _graph(state: np.ndarray, res: float = RES_M):
    """The grid's 8-neighbour graph (cells ``res`` m wide; a diagonal step only where both
    cells beside it are open), edge weights the mean cost of its two cells times the step
    length."""
    from scipy.sparse import coo_matrix

    nx, ny = state.shape
    cost = np.where(state == _FREE, 1.0, UNSEEN_COST)
    wall = state == _WALL
    idx = np.arange(nx * ny).reshape(nx, ny)
    rows, cols, vals = [], [], []

    def add(a: tuple[slice, slice], b: tuple[slice, slice], length: float,
            beside: tuple[np.ndarray, ...] = ()) -> None:
        ok = ~(wall[a] | wall[b])
        for m in beside:
            ok &= ~m
        v = 0.5 * (cost[a] + cost[b])[ok] * length
        rows.append(idx[a][ok])
        cols.append(idx[b][ok])
        vals.append(v)

    s, e, al = slice(0, -1), slice(1, None), slice(None)
    add((s, al), (e, al), res)
    add((al, s), (al, e), res)
    diag = res * np.sqrt(2.0)
    add((s, s), (e, e), diag, (wall[e, s], wall[s, e]))
    add((s, e), (e, s), diag, (wall[e, e], wall[s, s]))
    r, c, v = (np.concatenate(x) for x in (rows, cols, vals))
    return coo_matrix((v, (r, c)), shape=(nx * ny, nx * ny)).tocsr()


def route_lengths(poses: np.ndarray, scan: np.ndarray, src: np.ndarray, rcv: np.ndarray,
                  res: float = RES_M) -> np.ndarray:
    """(K,) shortest receiver-to-source path lengths (m, weighted as the module docstring says)
    for source and receiver xy ``src``, ``rcv`` (K, 2), never shorter than the straight line;
    a pair the seen walls separate gets 3x its straight line plus 5 m. ``res``: the floor
    grid's cell side (m); the search's cost grows about as its inverse cube."""
    if not (np.isfinite(res) and 0.05 <= res <= 1.0):
        raise ValueError(f"route_lengths: grid cell res={res} m: expected 0.05 .. 1 m")
    from scipy.sparse.csgraph import dijkstra

    poses, scan = np.asarray(poses, np.float64).reshape(-1, 3), np.asarray(scan)
    if scan.ndim != 2 or len(scan) != len(poses):
        raise ValueError(f"route_lengths: one horizon row per pose expected: {len(poses)} "
                         f"poses, scan of shape {scan.shape}")
    if (np.ndim(src) != 2 or np.ndim(rcv) != 2 or len(src) != len(rcv)
            or min(np.shape(src)[1], np.shape(rcv)[1]) < 2):
        raise ValueError(f"route_lengths: sources {np.shape(src)} and receivers "
                         f"{np.shape(rcv)} must be matching (K, 2+) arrays")
    src = np.asarray(src, np.float64)[:, :2]
    rcv = np.asarray(rcv, np.float64)[:, :2]
    pts = np.concatenate([src, rcv, poses[:, :2]])
    lo = np.floor((pts.min(0) - GRID_MARGIN_M) / res) * res  # on the lattice: repeatable
    shape = tuple(int(v) for v in np.ceil((pts.max(0) + GRID_MARGIN_M - lo) / res) + 1)
    state = floor_grid(poses, scan, lo, shape, res=res)

    def cell(p: np.ndarray) -> np.ndarray:
        ij = np.clip(np.floor((p - lo) / res).astype(np.int64), 0, np.array(shape) - 1)
        return ij[:, 0] * shape[1] + ij[:, 1]

    cs, cr = cell(src), cell(rcv)
    flat = state.reshape(-1)  # a source or receiver stands in open space: its cell is no wall
    ends = np.concatenate([cs, cr])
    flat[ends] = np.where(flat[ends] == _WALL, 0, flat[ends])
    if len(np.unique(cs)) < len(np.unique(cr)):  # the graph is symmetric: start at the fewer
        cs, cr = cr, cs
    starts, inverse = np.unique(cr, return_inverse=True)
    dist = dijkstra(_graph(state, res), indices=starts, directed=False)[inverse.reshape(-1), cs]
    straight = np.linalg.norm(src - rcv, axis=1)
    dist = np.where(np.isfinite(dist), dist, 3.0 * straight + 5.0)
    return np.maximum(dist, straight)


def route_features(poses: np.ndarray, scan: np.ndarray, src: np.ndarray, rcv: np.ndarray,
                   res: float = RES_M) -> np.ndarray:
    """(K, 3) float32 per query: log(route + 0.25), log((route + 0.25) / (straight + 0.25))
    and whether the route is a detour (over 1.3x the straight line plus 0.5 m); the routes
    searched on a grid of ``res`` m cells."""
    route = route_lengths(poses, scan, src, rcv, res)
    straight = np.linalg.norm(np.asarray(src)[:, :2] - np.asarray(rcv)[:, :2], axis=1)
    return np.stack([np.log(route + 0.25), np.log((route + 0.25) / (straight + 0.25)),
                     (route > 1.3 * straight + 0.5).astype(np.float64)], axis=1).astype(np.float32)
