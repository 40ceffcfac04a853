"""The navigation graph: where an agent of radius 0.2 m can stand and move on a 1 m grid.

Built from the mesh alone (so it works for imported meshes too):
1. horizontal sections of the mesh at a few heights across the agent's body give the obstacle
   outlines, rasterised on a fine grid; a distance transform gives each fine cell's clearance;
2. a grid point is a node if its clearance is at least the agent radius and a ray cast down
   from above hits a floor (or rug) face first, and a ray cast up hits a ceiling-level surface;
3. two 4-neighbours are joined if every point of the straight move between them is clear and
   has floor under it;
4. only the largest connected component is kept. What the grid leaves out (the discarded
   components, free floor no kept node stands on) is reported in ``NavGrid.dropped``.

Generated scenes put their walls on multiples of 0.5 m and their doors on the lattice, so the
default lattice (nodes at k + 0.5 m) fits them. A user's mesh does not: :func:`fit_navgrid`
tries every sub-metre shift of the lattice (5 cm steps in x and y) and keeps the one whose
largest component has the most nodes; :func:`scene_navgrid` fits imported meshes only.
Headings: index k means theta = k * 90 degrees; k = 0 faces +x, counter-clockwise positive.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from functools import cached_property

import numpy as np
from scipy import ndimage
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components, shortest_path

from activerir.scenes.materials import label_index
from activerir.scenes.scene import Scene

#: unit steps of the 4 headings: +x, +y, -x, -y
HEADING_STEPS = np.array([[1, 0], [0, 1], [-1, 0], [0, -1]], dtype=np.int64)
#: side of the cells on which the free floor a grid leaves out is measured (m)
DROPPED_CELL = 0.1
#: lattice shifts fit_navgrid builds in full after scoring them all on a raster
FIT_CANDIDATES = 3
#: free floor farther than this many spacings (along x or y) from every kept node is unreached
REACH = 0.75


@dataclass(frozen=True)
class NavConfig:
    """How the navigation grid is built."""

    spacing: float = 1.0  # metres between nodes (the agent's forward step)
    radius: float = 0.2  # agent radius (m)
    body_heights: tuple[float, ...] = (0.12, 0.35, 0.7, 1.1, 1.5, 1.8)  # section heights (m)
    fine: float = 0.05  # raster resolution for clearance (m)
    # node coordinates are (i + offset) * spacing; a pair shifts x and y apart (fit_navgrid)
    offset: float | tuple[float, float] = 0.5


@dataclass(frozen=True)
class NavDropped:
    """What a grid leaves out of the free space.

    ``free_area`` is the floor where the agent's centre fits (its clearance test, on cells of
    ``cell`` metres); ``unreached`` lists the centres of those cells farther than ``REACH``
    spacings (along x or y) from every kept node of their free region: a strip behind a bed,
    a room behind a door the lattice cannot pass.
    """

    components: tuple[np.ndarray, ...]  # (k, 2) node xy of each discarded component
    unreached: np.ndarray  # (M, 2) centres of free cells no kept node covers
    cell: float  # side of those cells (m)
    free_area: float  # m^2 of floor where the agent's centre fits

    @property
    def unreached_area(self) -> float:
        return float(len(self.unreached) * self.cell ** 2)

    @property
    def discarded_nodes(self) -> int:
        return int(sum(len(c) for c in self.components))

    def summary(self) -> str:
        """One line, e.g. ``9.6 of 38.2 m^2 free floor not reached; 2 components (7 nodes)
        discarded``."""
        return (f"{self.unreached_area:.1f} of {self.free_area:.1f} m^2 free floor not "
                f"reached; {len(self.components)} component(s) ({self.discarded_nodes} nodes) "
                "discarded")


@dataclass(frozen=True)
class NavFit:
    """The lattice shift :func:`fit_navgrid` chose."""

    offset: tuple[float, float]  # chosen (x, y) offset, in units of the spacing
    nodes: int  # nodes of the largest component at that offset (the search's count)
    base_nodes: int  # the same at the configured offset
    tried: int  # offsets tried


@dataclass(frozen=True)
class NavGrid:
    """Nodes, the 4-neighbour graph and geodesic distances of one scene."""

    config: NavConfig
    nodes: np.ndarray  # (Nn, 2) float64 xy
    ij: np.ndarray  # (Nn, 2) int64 integer grid coordinates
    neighbors: np.ndarray  # (Nn, 4) int64 node ahead at heading k, or -1
    floor_z: np.ndarray  # (Nn,) floor height under each node
    dropped: NavDropped | None = None  # what the grid leaves out of the free space
    fit: NavFit | None = None  # the lattice shift, for a grid built by fit_navgrid

    @property
    def num_nodes(self) -> int:
        return len(self.nodes)

    @cached_property
    def geodesic(self) -> np.ndarray:
        """(Nn, Nn) shortest-path distance in metres over the graph."""
        src, k = np.nonzero(self.neighbors >= 0)
        dst = self.neighbors[src, k]
        n = self.num_nodes
        adj = coo_matrix((np.ones(len(src)), (src, dst)), shape=(n, n)).tocsr()
        return shortest_path(adj, directed=False, unweighted=True) * self.config.spacing

    def node_at(self, xy: np.ndarray | tuple[float, float], tol: float = 1e-3) -> int:
        """Index of the node at ``xy``; ValueError naming the point if it is not navigable."""
        p = np.asarray(xy, dtype=np.float64)
        if p.shape != (2,) or not np.isfinite(p).all():
            raise ValueError(f"pose position must be two finite numbers, got {xy!r}")
        d = np.linalg.norm(self.nodes - p[None], axis=1)
        i = int(np.argmin(d))
        if d[i] > tol:
            raise ValueError(f"position {tuple(p.round(3).tolist())} is not a navigation node "
                             f"(nearest node: {tuple(self.nodes[i].round(3).tolist())})")
        return i


def _offset_xy(config: NavConfig) -> np.ndarray:
    off = np.broadcast_to(np.asarray(config.offset, dtype=np.float64), (2,))
    if not np.isfinite(off).all():
        raise ValueError(f"NavConfig.offset={config.offset!r}: expected one or two finite "
                         "numbers (fractions of the spacing)")
    return off.copy()


def _section_segments(scene: Scene, heights: tuple[float, ...], z0: float) -> np.ndarray:
    import trimesh

    segs = []
    lines = trimesh.intersections.mesh_multiplane(
        scene.mesh, plane_origin=[0, 0, z0], plane_normal=[0, 0, 1], heights=list(heights)
    )[0]
    for ln in lines:
        if len(ln):
            segs.append(np.asarray(ln)[:, :, :2])
    return np.concatenate(segs) if segs else np.zeros((0, 2, 2))


def _rasterise(segs: np.ndarray, origin: np.ndarray, shape: tuple[int, int], res: float
               ) -> np.ndarray:
    occ = np.zeros(shape, dtype=bool)
    if not len(segs):
        return occ
    length = np.linalg.norm(segs[:, 1] - segs[:, 0], axis=1)
    n = np.maximum(2, np.ceil(length / (0.5 * res)).astype(int) + 1)
    seg_id = np.repeat(np.arange(len(segs)), n)
    t = np.concatenate([np.linspace(0, 1, k) for k in n])
    pts = segs[seg_id, 0] + t[:, None] * (segs[seg_id, 1] - segs[seg_id, 0])
    idx = np.floor((pts - origin) / res).astype(int)
    ok = (idx >= 0).all(1) & (idx[:, 0] < shape[0]) & (idx[:, 1] < shape[1])
    occ[idx[ok, 0], idx[ok, 1]] = True
    return occ


def _floor_hits(scene: Scene, xy: np.ndarray, z_top: float, floor_level: float
                ) -> tuple[np.ndarray, np.ndarray]:
    """Cast rays down from ``z_top`` at ``xy``: (has floor first, hit z)."""
    n = len(xy)
    origins = np.column_stack([xy, np.full(n, z_top)])
    dirs = np.tile([0.0, 0.0, -1.0], (n, 1))
    locs, ray_idx, tri_idx = scene.mesh.ray.intersects_location(origins, dirs, multiple_hits=False)
    ok = np.zeros(n, dtype=bool)
    z = np.full(n, np.nan)
    floorish = np.isin(scene.face_label[tri_idx], [label_index("floor"), label_index("rug")])
    near = np.abs(locs[:, 2] - floor_level) < 0.1
    ok[ray_idx] = floorish & near
    z[ray_idx] = locs[:, 2]
    # something must be above too (inside the building, not outside an open mesh)
    up_o = np.column_stack([xy, np.full(n, floor_level + 0.3)])
    up = scene.mesh.ray.intersects_any(up_o, np.tile([0.0, 0.0, 1.0], (n, 1)))
    return ok & up, z


@dataclass(frozen=True)
class _FreeSpace:
    """The clearance raster of one scene and the tests every grid of it shares."""

    scene: Scene
    config: NavConfig
    floor_level: float
    origin: np.ndarray
    clearance: np.ndarray  # metres from each fine cell to the nearest obstacle outline

    @classmethod
    def of(cls, scene: Scene, config: NavConfig) -> _FreeSpace:
        floor_faces = scene.face_label == label_index("floor")
        if not floor_faces.any():
            raise ValueError(f"scene {scene.name}: no face is labelled 'floor'; cannot navigate")
        tri = scene.vertices[scene.faces[floor_faces]]
        up_facing = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])[:, 2] != 0
        floor_level = float(np.median(tri[up_facing][:, :, 2])) if up_facing.any() else 0.0
        lo, hi = scene.bounds[0, :2], scene.bounds[1, :2]
        res = config.fine
        origin = lo - 2 * res
        shape = tuple(np.ceil((hi - lo) / res).astype(int) + 4)
        occ = _rasterise(_section_segments(scene, config.body_heights, floor_level), origin,
                         shape, res)
        clearance = ndimage.distance_transform_edt(~occ) * res
        return cls(scene, config, floor_level, origin, clearance)

    def clear_at(self, pts: np.ndarray) -> np.ndarray:
        """True where the agent's body fits at ``pts`` (N, 2)."""
        res, shape = self.config.fine, self.clearance.shape
        idx = np.floor((pts - self.origin) / res).astype(int)
        inside = (idx >= 0).all(1) & (idx[:, 0] < shape[0]) & (idx[:, 1] < shape[1])
        out = np.zeros(len(pts), dtype=bool)
        # a fine cell's centre may be up to res/sqrt(2) from the point: be conservative
        out[inside] = (self.clearance[idx[inside, 0], idx[inside, 1]]
                       >= self.config.radius + 0.75 * res)
        return out

    def floor_at(self, pts: np.ndarray) -> np.ndarray:
        """True where a floor is under ``pts`` (N, 2) and something above."""
        return _floor_hits(self.scene, pts, self.floor_level + 1.5, self.floor_level)[0]

    def segment_steps(self) -> np.ndarray:
        s, res = self.config.spacing, self.config.fine
        return np.linspace(0.0, 1.0, max(3, int(np.ceil(s / (0.5 * res))) + 1))


def build_navgrid(scene: Scene, config: NavConfig = NavConfig()) -> NavGrid:
    """The navigation grid of ``scene`` at ``config.offset`` (see the module docstring)."""
    space = _FreeSpace.of(scene, config)
    grid, discarded = _build(scene, config, space)
    return replace(grid, dropped=_dropped(space, grid.nodes, discarded))


def _build(scene: Scene, config: NavConfig, space: _FreeSpace
           ) -> tuple[NavGrid, tuple[np.ndarray, ...]]:
    """The grid at ``config.offset`` and the node xy of each component it discards."""
    lo, hi = scene.bounds[0, :2], scene.bounds[1, :2]
    s, off = config.spacing, _offset_xy(config)
    i0 = np.floor(lo / s - off).astype(int) - 1
    i1 = np.ceil(hi / s - off).astype(int) + 1
    gi, gj = np.meshgrid(np.arange(i0[0], i1[0] + 1), np.arange(i0[1], i1[1] + 1), indexing="ij")
    ij = np.column_stack([gi.ravel(), gj.ravel()])
    xy = (ij + off) * s
    inb = ((xy > lo) & (xy < hi)).all(1)
    ij, xy = ij[inb], xy[inb]
    cand = space.clear_at(xy)
    ij, xy = ij[cand], xy[cand]
    has_floor, fz = _floor_hits(scene, xy, space.floor_level + 1.5, space.floor_level)
    ij, xy, fz = ij[has_floor], xy[has_floor], fz[has_floor]

    lookup = {tuple(p): n for n, p in enumerate(ij.tolist())}
    nbr = np.full((len(ij), 4), -1, dtype=np.int64)
    steps = space.segment_steps()
    for k, step in enumerate(HEADING_STEPS[:2]):  # +x and +y; the reverse edges mirror them
        cand_pairs = [(a, lookup.get((p[0] + step[0], p[1] + step[1])))
                      for a, p in enumerate(ij.tolist())]
        pairs = np.array([(a, b) for a, b in cand_pairs if b is not None], dtype=np.int64)
        if not len(pairs):
            continue
        pa, pb = xy[pairs[:, 0]], xy[pairs[:, 1]]
        pts = pa[:, None] + steps[None, :, None] * (pb - pa)[:, None]  # (E, S, 2)
        free = space.clear_at(pts.reshape(-1, 2)).reshape(len(pairs), len(steps)).all(1)
        floor_ok = np.ones(len(pairs), dtype=bool)
        for t in (0.25, 0.5, 0.75):
            floor_ok &= space.floor_at(pa + t * (pb - pa))
        good = pairs[free & floor_ok]
        nbr[good[:, 0], k] = good[:, 1]
        nbr[good[:, 1], k + 2] = good[:, 0]

    # keep the largest connected component
    n = len(ij)
    if n == 0:
        raise ValueError(f"scene {scene.name}: no navigable node found")
    src, kk = np.nonzero(nbr >= 0)
    adj = coo_matrix((np.ones(len(src)), (src, nbr[src, kk])), shape=(n, n))
    _, comp = connected_components(adj, directed=False)
    sizes = np.bincount(comp)
    keep = comp == sizes.argmax()
    others = [c for c in np.argsort(-sizes, kind="stable") if c != sizes.argmax()]
    remap = np.full(n, -1, dtype=np.int64)
    remap[keep] = np.arange(keep.sum())
    nbr = nbr[keep]
    nbr = np.where(nbr >= 0, remap[np.maximum(nbr, 0)], -1)
    grid = NavGrid(config=config, nodes=xy[keep], ij=ij[keep], neighbors=nbr, floor_z=fz[keep])
    return grid, tuple(xy[comp == c] for c in others)


def _dropped(space: _FreeSpace, kept: np.ndarray, components: tuple[np.ndarray, ...]
             ) -> NavDropped:
    """The free floor (cells of DROPPED_CELL) no kept node reaches: farther than REACH times
    the spacing (along x or y) from every kept node of the same free region (4-connected free
    cells), so floor beyond a wall is never reached from the other side."""
    lo, hi = space.scene.bounds[0, :2], space.scene.bounds[1, :2]
    c = DROPPED_CELL
    xs, ys = (np.arange(lo[a] + 0.5 * c, hi[a], c) for a in (0, 1))
    pts = np.stack(np.meshgrid(xs, ys, indexing="ij"), -1)  # (X, Y, 2)
    free = space.clear_at(pts.reshape(-1, 2)).reshape(pts.shape[:2])
    free[free] = space.floor_at(pts[free])
    region, _ = ndimage.label(free)
    reached = np.zeros_like(free)
    w = int(np.floor(REACH * space.config.spacing / c + 1e-9))
    for x, y in kept:
        i, j = int((x - lo[0]) // c), int((y - lo[1]) // c)
        if not (0 <= i < free.shape[0] and 0 <= j < free.shape[1]) or not region[i, j]:
            continue
        win = np.s_[max(0, i - w): i + w + 1, max(0, j - w): j + w + 1]
        reached[win] |= region[win] == region[i, j]
    return NavDropped(components=components, unreached=pts[free & ~reached], cell=c,
                      free_area=float(free.sum() * c * c))


def fit_navgrid(scene: Scene, config: NavConfig = NavConfig(), step: float = 0.05) -> NavGrid:
    """The grid of ``scene`` at the lattice shift whose largest component has the most nodes.

    Every shift of the lattice by a multiple of about ``step`` in x and in y is scored on one
    precomputed ``step/2`` raster of the same node and move tests :func:`build_navgrid` makes;
    the best ``FIT_CANDIDATES`` shifts and ``config.offset`` are then built in full and the one
    with the most nodes kept (never fewer than at ``config.offset``); ties go to the shift
    nearest ``config.offset``, so a scene the default lattice fits keeps it. ``grid.fit`` says
    which shift and what it gained.
    """
    space = _FreeSpace.of(scene, config)
    s = config.spacing
    n = max(4, 4 * round(s / (4 * step)))  # lattice positions per spacing; quarter points too
    h = s / (2 * n)  # half-step raster: the moves' clearance is tested every half step
    lo, hi = scene.bounds[0, :2], scene.bounds[1, :2]
    m0 = np.floor(lo / (2 * h)).astype(int) - 1
    m1 = np.ceil(hi / (2 * h)).astype(int) + 1
    xs, ys = (np.arange(2 * m0[a], 2 * m1[a] + 1) * h for a in (0, 1))
    half = np.stack(np.meshgrid(xs, ys, indexing="ij"), -1)  # (X, Y, 2)
    clear_h = space.clear_at(half.reshape(-1, 2)).reshape(half.shape[:2])
    pts = half[::2, ::2]  # the step raster (lattice positions)
    inb = ((pts > lo) & (pts < hi)).all(-1)
    floor = np.zeros(inb.shape, dtype=bool)
    floor[inb] = space.floor_at(pts[inb])
    node = inb & clear_h[::2, ::2] & floor

    def move_ok(axis: int) -> np.ndarray:
        """[i, j]: the move of one spacing along ``axis`` from raster point (i, j) is free."""
        blocked = np.cumsum(np.insert(~clear_h, 0, False, axis=axis), axis=axis)
        w = 2 * n  # half steps per move
        span = np.take(blocked, np.arange(w + 1, blocked.shape[axis]), axis=axis) - \
            np.take(blocked, np.arange(0, blocked.shape[axis] - w - 1), axis=axis)
        free = (span == 0)[::2, ::2]
        ok = np.zeros(node.shape, dtype=bool)
        sl = [slice(None), slice(None)]
        sl[axis] = slice(0, free.shape[axis])
        ok[tuple(sl)] = free
        for q in (n // 4, n // 2, 3 * n // 4, n):
            ok &= np.roll(floor if q < n else node, -q, axis=axis)
        return ok & node

    mx, my = move_ok(0), move_ok(1)
    base = np.round(_offset_xy(config) * n).astype(int) % n
    x0 = int(np.round(xs[0] / (2 * h)))  # raster index 0 is lattice position x0 (mod n)
    y0 = int(np.round(ys[0] / (2 * h)))
    base_ab = (int(base[0]), int(base[1]))

    def near_base(a: int, b: int) -> float:
        da, db = abs(a - base_ab[0]), abs(b - base_ab[1])
        return float(np.hypot(min(da, n - da), min(db, n - db)))

    scored = sorted((-_largest_component(node[ia::n, ib::n], mx[ia::n, ib::n],
                                         my[ia::n, ib::n]), near_base(a, b), a, b)
                    for a in range(n) for b in range(n)
                    for ia, ib in [((a - x0) % n, (b - y0) % n)])
    # the raster's count can differ from the builder's by a node where a point falls on a
    # fine cell's edge: build the best few shifts and the configured one, keep the best built
    cands = [(a, b) for _, _, a, b in scored[:FIT_CANDIDATES]]
    cands += [base_ab] if base_ab not in cands else []
    built = {ab: _build(scene, replace(config, offset=(ab[0] / n, ab[1] / n)), space)
             for ab in cands}
    a, b = min(cands, key=lambda ab: (-built[ab][0].num_nodes, near_base(*ab), ab))
    grid, discarded = built[a, b]
    fit = NavFit(offset=grid.config.offset, nodes=grid.num_nodes,  # type: ignore[arg-type]
                 base_nodes=built[base_ab][0].num_nodes, tried=n * n)
    return replace(grid, dropped=_dropped(space, grid.nodes, discarded), fit=fit)


def _largest_component(node: np.ndarray, mx: np.ndarray, my: np.ndarray) -> int:
    """Nodes in the largest component of a lattice: ``node[i, j]``, moves (i, j) -> (i + 1, j)
    where ``mx`` and (i, j) -> (i, j + 1) where ``my``."""
    if not node.any():
        return 0
    index = np.full(node.shape, -1, dtype=np.int64)
    index[node] = np.arange(int(node.sum()))
    ex = mx[:-1] & node[1:] if node.shape[0] > 1 else np.zeros((0, node.shape[1]), bool)
    ey = my[:, :-1] & node[:, 1:] if node.shape[1] > 1 else np.zeros((node.shape[0], 0), bool)
    src = np.concatenate([index[:-1][ex], index[:, :-1][ey]])
    dst = np.concatenate([index[1:][ex], index[:, 1:][ey]])
    k = int(node.sum())
    adj = coo_matrix((np.ones(len(src)), (src, dst)), shape=(k, k))
    _, comp = connected_components(adj, directed=False)
    return int(np.bincount(comp).max())


def scene_navgrid(scene: Scene, config: NavConfig = NavConfig(), fit: bool | None = None
                  ) -> NavGrid:
    """The grid a command uses for ``scene``: fitted (:func:`fit_navgrid`) for an imported
    mesh, the default lattice for our generated scenes (whose datasets were built on it);
    ``fit`` forces either."""
    if fit is None:
        fit = scene.kind == "imported"
    return fit_navgrid(scene, config) if fit else build_navgrid(scene, config)


def navgrid_report(grid: NavGrid) -> dict[str, object]:
    """What a grid kept and dropped, as JSON-ready numbers (for metadata and logs)."""
    out: dict[str, object] = {"nodes": grid.num_nodes, "offset": grid.config.offset}
    if grid.fit is not None:
        out["default_offset_nodes"] = grid.fit.base_nodes
    d = grid.dropped
    if d is not None:
        out |= {"free_area_m2": round(d.free_area, 2),
                "unreached_area_m2": round(d.unreached_area, 2),
                "discarded_components": len(d.components),
                "discarded_nodes": d.discarded_nodes}
    return out
