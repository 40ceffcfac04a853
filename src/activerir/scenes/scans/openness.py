"""What a scan is missing, and closing it: rays escaping from ear height, walls that end low,
floor under no ceiling, holes.

Real reconstructions end below the ceiling and have holes at windows; sound leaks out of them,
so the engine's reverberation is too weak and nothing tells the user. :func:`measure_openness`
measures the leak; an open scene is refused by every renderer (:func:`check_closed`) with the
figures and the option that fixes it, and :func:`close_scene` closes it on request: a ceiling
at the top of the walls (or a given height) over the floor that has none, the walls raised to
it, and boundary loops up to a size capped.
"""

from __future__ import annotations

import warnings
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

from activerir.scenes.materials import label_index
from activerir.scenes.scene import Scene
from activerir.scenes.solids import enclosing_faces

#: A scene leaks when more than this fraction of rays cast from ear height escape it.
LEAK_TOLERANCE = 0.01
#: Sample points for the leak are on this xy lattice (m) at ear height over the floor.
SAMPLE_SPACING = 0.5
#: Directions cast from every sample point (a Fibonacci sphere).
SAMPLE_DIRECTIONS = 200
#: Wall pieces smaller than this (m^2) are scan debris, not walls to report or raise.
MIN_WALL_AREA = 0.1
#: Labels of the building's envelope: the surfaces --close raises to the ceiling.
ENVELOPE = ("wall", "door", "window")
#: Holes whose largest extent is at most this (m) are capped by --close.
HOLE_CAP = 1.5


@dataclass(frozen=True)
class Openness:
    """What is missing from a scene, measured from ear height."""

    escape_fraction: float  # rays from ear height that hit nothing
    points: int  # sample points the rays came from
    ear_height: float
    wall_top: float  # the highest wall top (m above the floor; nan: no wall)
    low_walls: tuple[str, ...]  # walls whose top is below the ear height, described
    open_floor_m2: float  # sampled floor with nothing above it
    floor_m2: float  # sampled free floor
    closed: bool

    def as_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d["low_walls"] = list(self.low_walls)
        d["wall_top"] = None if np.isnan(self.wall_top) else self.wall_top
        return d


def _fibonacci(n: int) -> np.ndarray:
    i = np.arange(n) + 0.5
    z = 1 - 2 * i / n
    r = np.sqrt(1 - z * z)
    a = np.pi * (1 + 5 ** 0.5) * i
    return np.column_stack([r * np.cos(a), r * np.sin(a), z])


def _face_areas(scene: Scene, mask: np.ndarray) -> np.ndarray:
    tri = scene.vertices[scene.faces[mask]]
    return 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)


def wall_pieces(scene: Scene) -> list[tuple[np.ndarray, float, str]]:
    """Connected pieces of the envelope (wall, door and window faces sharing a vertex): (face
    indices, top z, description), debris under :data:`MIN_WALL_AREA` left out. A door that
    ends where its wall does belongs to the wall's piece and is raised with it."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    walls = np.flatnonzero(np.isin(scene.face_label, [label_index(k) for k in ENVELOPE]))
    if not len(walls):
        return []
    f = scene.faces[walls]
    rows = np.repeat(np.arange(len(walls)), 3)
    graph = coo_matrix((np.ones(len(rows)), (rows, f.ravel())),
                       shape=(len(walls), len(scene.vertices))).tocsr()
    _, comp = connected_components(graph @ graph.T, directed=False)
    areas = _face_areas(scene, walls)
    out = []
    for c in np.unique(comp):
        faces = walls[comp == c]
        if areas[comp == c].sum() < MIN_WALL_AREA:
            continue
        v = scene.vertices[scene.faces[faces].ravel()]
        lo, hi = v.min(0), v.max(0)
        out.append((faces, float(hi[2]), f"wall at x {lo[0]:.2f}..{hi[0]:.2f} m, y "
                                         f"{lo[1]:.2f}..{hi[1]:.2f} m, top {hi[2]:.2f} m"))
    return out


def measure_openness(scene: Scene, ear_height: float = 1.5) -> Openness:
    """The leak of ``scene`` (Z up, floor at z = 0) seen from ear height; see the module."""
    floor = np.isin(scene.face_label, [label_index("floor"), label_index("rug")])
    if not floor.any():
        raise ValueError(f"scene {scene.name}: no face is labelled floor")
    mesh = scene.mesh
    lo, hi = scene.bounds[0, :2], scene.bounds[1, :2]
    pts = np.zeros((0, 3))
    for spacing in (SAMPLE_SPACING, SAMPLE_SPACING / 2, SAMPLE_SPACING / 4):
        xs = np.arange(lo[0] + spacing / 2, hi[0], spacing)
        ys = np.arange(lo[1] + spacing / 2, hi[1], spacing)
        gx, gy = np.meshgrid(xs, ys, indexing="ij")
        cand = np.column_stack([gx.ravel(), gy.ravel(), np.full(gx.size, ear_height)])
        down = np.tile([0.0, 0.0, -1.0], (len(cand), 1))
        tri = np.asarray(mesh.ray.intersects_first(cand, down), np.int64)
        on_floor = (tri >= 0) & floor[np.maximum(tri, 0)]
        cand = cand[on_floor]
        cand = cand[enclosing_faces(scene, cand) < 0]
        if len(cand):
            pts = cand
            break
    if not len(pts):
        raise ValueError(f"scene {scene.name}: no free floor under ear height "
                         f"({ear_height} m) to measure from")
    dirs = _fibonacci(SAMPLE_DIRECTIONS)
    origins = np.repeat(pts, len(dirs), axis=0)
    hit = mesh.ray.intersects_any(origins, np.tile(dirs, (len(pts), 1)))
    up = mesh.ray.intersects_any(pts, np.tile([0.0, 0.0, 1.0], (len(pts), 1)))
    cell = spacing * spacing
    pieces = wall_pieces(scene)
    tops = [top for _, top, _ in pieces]
    low = tuple(desc for _, top, desc in pieces if top < ear_height)
    escape = float(1.0 - hit.mean())
    return Openness(escape_fraction=round(escape, 4), points=len(pts), ear_height=ear_height,
                    wall_top=float(max(tops)) if tops else float("nan"), low_walls=low,
                    open_floor_m2=round(float((~up).sum() * cell), 2),
                    floor_m2=round(float(len(pts) * cell), 2),
                    closed=escape <= LEAK_TOLERANCE)


def open_message(scene: Scene, op: dict[str, Any]) -> str:
    """Why ``scene`` is refused, with the figures and the option that fixes it (one line)."""
    src = scene.meta.get("source", scene.name)
    ear = op["ear_height"]
    parts = [f"scan {src} is not closed, so its reverberation would be too weak: "
             f"{op['escape_fraction']:.1%} of rays cast from ear height ({ear:g} m) escape the "
             f"mesh (at most {LEAK_TOLERANCE:.0%} allowed), {op['open_floor_m2']:.1f} of "
             f"{op['floor_m2']:.1f} m² of floor is under no ceiling"]
    top = op.get("wall_top")
    if op["low_walls"]:
        shown = "; ".join(op["low_walls"][:4])
        more = f" and {len(op['low_walls']) - 4} more" if len(op["low_walls"]) > 4 else ""
        parts.append(f"walls end below the ear height {ear:g} m: {shown}{more}")
    if scene.meta.get("closed_by"):
        parts.append("it is still open after --close: raise --close-height or fill the "
                     "holes in the mesh")
    elif top is None or top <= ear + 0.1:
        parts.append("close it with a ceiling height above the ear: --close --close-height 2.5 "
                     "(close=True, close_height=2.5 in Python)")
    else:
        parts.append(f"close it with --close (a ceiling at the top of the walls, {top:.2f} m; "
                     f"--close-height H for another; close=True in Python)")
    return "; ".join(parts)


def check_closed(scene: Scene) -> None:
    """ValueError (see :func:`open_message`) when ``scene`` was measured open; scenes without
    a measurement (generated, other meshes) pass."""
    op = scene.meta.get("openness")
    if op is not None and not op["closed"]:
        raise ValueError(open_message(scene, op))


def _boundary_loops(faces: np.ndarray) -> list[tuple[np.ndarray, np.ndarray]]:
    """Connected groups of boundary edges (used by one face): (edges (E, 2), owner faces)."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    edges = np.sort(faces[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2), axis=1)
    uniq, inverse, counts = np.unique(edges, axis=0, return_inverse=True, return_counts=True)
    once = counts[inverse.ravel()] == 1
    b_edges, owners = edges[once], np.flatnonzero(once) // 3
    if not len(b_edges):
        return []
    n = int(faces.max()) + 1
    g = coo_matrix((np.ones(len(b_edges)), (b_edges[:, 0], b_edges[:, 1])), shape=(n, n))
    _, comp = connected_components(g, directed=False)
    edge_comp = comp[b_edges[:, 0]]
    return [(b_edges[edge_comp == c], owners[edge_comp == c]) for c in np.unique(edge_comp)]


def close_scene(scene: Scene, height: float | None = None, ear_height: float = 1.5,
                hole_cap: float = HOLE_CAP) -> Scene:
    """``scene`` made closed for rendering (see the module); warns with the areas added."""
    from activerir.scenes.scans.categories import SCAN_LABEL_MAP
    from activerir.scenes.scans.importer import canonical_scene

    before = measure_openness(scene, ear_height)
    top = before.wall_top
    h = float(height) if height is not None else top
    if h is None or not np.isfinite(h) or h <= ear_height + 0.1:
        low = "; ".join(before.low_walls[:4]) or "no wall found"
        raise ValueError(f"scan {scene.meta.get('source', scene.name)}: cannot close it at the "
                         f"top of its walls ({'none' if np.isnan(top) else f'{top:.2f} m'}), "
                         f"which is not above the ear height {ear_height:g} m ({low}); give "
                         f"the ceiling height: --close --close-height 2.5")
    v = scene.vertices.copy()
    faces = scene.faces.copy()
    labels, mats = scene.face_label.copy(), scene.face_material.copy()
    names = list(scene.materials)
    raised, wall_m2 = 0, 0.0
    for piece, ptop, _ in wall_pieces(scene):
        if ptop >= h - 0.01:
            continue
        a0 = _face_areas(scene, piece).sum()
        # copy the piece's vertices so that raising them moves no other object
        used, inv = np.unique(faces[piece], return_inverse=True)
        nv = v[used].copy()
        nv[nv[:, 2] >= ptop - 0.02, 2] = h
        faces[piece] = len(v) + inv.reshape(-1, 3)
        v = np.concatenate([v, nv])
        tri = v[faces[piece]]
        wall_m2 += float(0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0],
                                                       tri[:, 2] - tri[:, 0]), axis=1).sum() - a0)
        raised += 1
    staged = Scene(scene.name, v, faces, labels, mats, tuple(names))
    ceiling = label_index("ceiling")
    have = scene.face_material[scene.face_label == ceiling]
    c_mat = names[int(np.bincount(have).argmax())] if len(have) else \
        SCAN_LABEL_MAP["ceiling"].split(".", 1)[1]
    if c_mat not in names:
        names.append(c_mat)
    floor = np.flatnonzero(scene.face_label == label_index("floor"))
    cent = v[faces[floor]].mean(1) + np.array([0.0, 0.0, 0.01])
    locs, ray, tri_idx = staged.mesh.ray.intersects_location(
        cent, np.tile([0.0, 0.0, 1.0], (len(cent), 1)), multiple_hits=True)
    covered = np.zeros(len(floor), bool)
    covered[ray[(labels[tri_idx] == ceiling) | (locs[:, 2] >= h - 0.05)]] = True
    bare = floor[~covered]
    new_v, new_f = [v], [faces]
    new_l, new_m = [labels], [mats]
    if len(bare):
        top_v = v[faces[bare]].reshape(-1, 3).copy()
        top_v[:, 2] = h
        base = sum(len(x) for x in new_v)
        new_v.append(top_v)
        new_f.append(base + np.arange(len(top_v)).reshape(-1, 3)[:, ::-1])
        new_l.append(np.full(len(bare), ceiling, np.int16))
        new_m.append(np.full(len(bare), names.index(c_mat), np.int16))
    ceiling_m2 = float(_face_areas(scene, bare).sum()) if len(bare) else 0.0
    # holes: boundary loops small enough to be a window or a gap, away from the ceiling
    allv, allf = np.concatenate(new_v), np.concatenate(new_f)
    merged, inv = np.unique(np.round(allv, 6), axis=0, return_inverse=True)
    mf = inv.ravel()[allf]
    all_l, all_m = np.concatenate(new_l), np.concatenate(new_m)
    holes, hole_m2 = 0, 0.0
    for edges, owners in _boundary_loops(mf):
        pts = merged[edges.ravel()]
        ext = pts.max(0) - pts.min(0)
        # the open bottom of an object standing on the floor lets no sound out
        if (ext.max() > hole_cap or pts[:, 2].max() >= h - 0.05 or pts[:, 2].max() < 0.05
                or len(edges) < 3):
            continue
        centre = pts.mean(0)
        tris = np.concatenate([merged[edges], np.repeat(centre[None, None], len(edges), 0)],
                              axis=1)  # (E, 3, 3): each boundary edge fanned to the centre
        tris = np.concatenate([tris, tris[:, ::-1]])  # both sides: the winding is unknown
        base = len(allv)
        allv = np.concatenate([allv, tris.reshape(-1, 3)])
        allf = np.concatenate([allf, base + np.arange(len(tris) * 3).reshape(-1, 3)])
        lab = int(np.bincount(all_l[owners]).argmax())
        mat = int(np.bincount(all_m[owners][all_l[owners] == lab]).argmax())
        all_l = np.concatenate([all_l, np.full(len(tris), lab, np.int16)])
        all_m = np.concatenate([all_m, np.full(len(tris), mat, np.int16)])
        hole_m2 += float(0.5 * np.linalg.norm(np.cross(tris[:, 1] - tris[:, 0],
                                                       tris[:, 2] - tris[:, 0]), axis=1).sum() / 2)
        holes += 1
    added = {"height": round(h, 3), "ceiling_m2": round(ceiling_m2, 2), "walls_raised": raised,
             "wall_m2": round(wall_m2, 2), "holes_capped": holes, "hole_m2": round(hole_m2, 2)}
    meta = dict(scene.meta) | {"closed_by": added}
    closed = canonical_scene(scene.name, allv, allf, all_l, all_m, names, meta)
    after = measure_openness(closed, ear_height)
    closed.meta["openness"] = after.as_dict()
    closed.meta["openness_before_close"] = before.as_dict()
    warnings.warn(
        f"scan {scene.meta.get('source', scene.name)} closed for rendering (--close): a "
        f"ceiling of {ceiling_m2:.1f} m² added at {h:.2f} m, {raised} wall(s) raised to it "
        f"({wall_m2:.1f} m² of wall added), {holes} hole(s) capped ({hole_m2:.2f} m²); rays "
        f"escaping from ear height {before.escape_fraction:.1%} -> {after.escape_fraction:.1%}",
        UserWarning, stacklevel=2)
    return closed
