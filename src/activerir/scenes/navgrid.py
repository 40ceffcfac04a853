"""The navigation graph: where an agent of radius 0.2 m can stand and move on a 1 m grid.

Built from the mesh alone (so it works for imported meshes too):
1. horizontal sections of the mesh at a few heights across the agent's body give the obstacle
   outlines, rasterised on a fine grid; a distance transform gives each fine cell's clearance;
2. a grid point is a node if its clearance is at least the agent radius and a ray cast down
   from above hits a floor (or rug) face first, and a ray cast up hits a ceiling-level surface;
3. two 4-neighbours are joined if every point of the straight move between them is clear and
   has floor under it;
4. only the largest connected component is kept.
Headings: index k means theta = k * 90 degrees; k = 0 faces +x, counter-clockwise positive.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np
from scipy import ndimage
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components, shortest_path

from activerir.scenes.materials import label_index
from activerir.scenes.scene import Scene

#: unit steps of the 4 headings: +x, +y, -x, -y
HEADING_STEPS = np.array([[1, 0], [0, 1], [-1, 0], [0, -1]], dtype=np.int64)


@dataclass(frozen=True)
class NavConfig:
    """How the navigation grid is built."""

    spacing: float = 1.0  # metres between nodes (the agent's forward step)
    radius: float = 0.2  # agent radius (m)
    body_heights: tuple[float, ...] = (0.12, 0.35, 0.7, 1.1, 1.5, 1.8)  # section heights (m)
    fine: float = 0.05  # raster resolution for clearance (m)
    offset: float = 0.5  # node coordinates are (i + offset) * spacing


@dataclass(frozen=True)
class NavGrid:
    """Nodes, the 4-neighbour graph and geodesic distances of one scene."""

    config: NavConfig
    nodes: np.ndarray  # (Nn, 2) float64 xy
    ij: np.ndarray  # (Nn, 2) int64 integer grid coordinates
    neighbors: np.ndarray  # (Nn, 4) int64 node ahead at heading k, or -1
    floor_z: np.ndarray  # (Nn,) floor height under each node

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


def build_navgrid(scene: Scene, config: NavConfig = NavConfig()) -> NavGrid:
    """The navigation grid of ``scene`` (see the module docstring)."""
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
    segs = _section_segments(scene, config.body_heights, floor_level)
    occ = _rasterise(segs, origin, shape, res)
    clearance = ndimage.distance_transform_edt(~occ) * res  # metres to the nearest outline

    def clear_at(pts: np.ndarray) -> np.ndarray:
        idx = np.floor((pts - origin) / res).astype(int)
        inside = (idx >= 0).all(1) & (idx[:, 0] < shape[0]) & (idx[:, 1] < shape[1])
        out = np.zeros(len(pts), dtype=bool)
        # a fine cell's centre may be up to res/sqrt(2) from the point: be conservative
        out[inside] = clearance[idx[inside, 0], idx[inside, 1]] >= config.radius + 0.75 * res
        return out

    s, off = config.spacing, config.offset
    i0 = np.floor(lo / s - off).astype(int) - 1
    i1 = np.ceil(hi / s - off).astype(int) + 1
    gi, gj = np.meshgrid(np.arange(i0[0], i1[0] + 1), np.arange(i0[1], i1[1] + 1), indexing="ij")
    ij = np.column_stack([gi.ravel(), gj.ravel()])
    xy = (ij + off) * s
    inb = ((xy > lo) & (xy < hi)).all(1)
    ij, xy = ij[inb], xy[inb]
    cand = clear_at(xy)
    ij, xy = ij[cand], xy[cand]
    has_floor, fz = _floor_hits(scene, xy, floor_level + 1.5, floor_level)
    ij, xy, fz = ij[has_floor], xy[has_floor], fz[has_floor]

    lookup = {tuple(p): n for n, p in enumerate(ij.tolist())}
    nbr = np.full((len(ij), 4), -1, dtype=np.int64)
    steps = np.linspace(0.0, 1.0, max(3, int(np.ceil(s / (0.5 * res))) + 1))
    for k, step in enumerate(HEADING_STEPS[:2]):  # +x and +y; the reverse edges mirror them
        cand_pairs = [(a, lookup.get((p[0] + step[0], p[1] + step[1])))
                      for a, p in enumerate(ij.tolist())]
        pairs = np.array([(a, b) for a, b in cand_pairs if b is not None], dtype=np.int64)
        if not len(pairs):
            continue
        pa, pb = xy[pairs[:, 0]], xy[pairs[:, 1]]
        pts = pa[:, None] + steps[None, :, None] * (pb - pa)[:, None]  # (E, S, 2)
        free = clear_at(pts.reshape(-1, 2)).reshape(len(pairs), len(steps)).all(1)
        mids = 0.5 * (pa + pb)
        quarter = pa + 0.25 * (pb - pa), pa + 0.75 * (pb - pa)
        floor_ok = np.ones(len(pairs), dtype=bool)
        for m in (mids, *quarter):
            floor_ok &= _floor_hits(scene, m, floor_level + 1.5, floor_level)[0]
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
    keep = comp == np.bincount(comp).argmax()
    remap = np.full(n, -1, dtype=np.int64)
    remap[keep] = np.arange(keep.sum())
    nbr = nbr[keep]
    nbr = np.where(nbr >= 0, remap[np.maximum(nbr, 0)], -1)
    return NavGrid(config=config, nodes=xy[keep], ij=ij[keep], neighbors=nbr, floor_z=fz[keep])
