"""A small two-room flat written as a scan in each format activerir reads (ScanNet,
Matterport3D region PLY and habitat GLB, HM3D, Replica), the way those datasets store it.

Plan (metres, Z up): room A x 0..4, room B x 4.1..7.1, both y 0..3, split by a 0.1 m
partition with a 1 m doorway (y 1..2, 2.1 m high); a front door (x 1..1.9, 2 m high) in room
A's north wall, a 1.2 x 1 m window in room B's south wall (z 1..2), a 0.75 m table in room A.
Walls are single inward-facing surfaces, as a reconstruction gives them; each surface with an
opening is a conforming grid of quads around it, so the opening's edges are shared with the
door or window pane that fills it (or are a hole when the pane is left out).

Variants: ``top`` the height of the walls (a low top makes walls end below the ear),
``ceiling`` whether there is one, ``window`` whether the pane fills its opening.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from activerir.scenes.scans.ply import write_ply

#: free points of each room, and a point over the table
ROOM_A, ROOM_B, OVER_TABLE = (3.0, 2.4), (6.0, 1.8), (2.0, 1.2)
NYU40_ID = {"wall": 1, "floor": 2, "table": 7, "door": 8, "window": 9, "ceiling": 22}
MPCAT40_ID = {"wall": 1, "floor": 2, "door": 4, "table": 5, "window": 9, "ceiling": 17}
CATEGORIES = ("wall", "floor", "ceiling", "door", "table", "window")
#: what the shipped map makes of each category
EXPECTED = {"wall": "wall.gypsum", "floor": "floor.carpet", "ceiling": "ceiling.acoustic_tile",
            "door": "door.wooden_door", "table": "table.wood", "window": "window.glass"}
X_A, X_P, X_B, DEPTH = 4.0, 4.1, 7.1, 3.0


def _wall(axis: str, at: float, normal: float, us: list[float], zs: list[float],
          skip: set[tuple[int, int]] = frozenset()) -> list[np.ndarray]:
    """Quads of a vertical surface on the grid ``us`` x ``zs`` (u along x or y), facing
    ``normal`` (+1/-1 along the other axis), leaving out cells ``skip``."""
    quads = []
    for i in range(len(us) - 1):
        for j in range(len(zs) - 1):
            if (i, j) in skip:
                continue
            u0, u1, z0, z1 = us[i], us[i + 1], zs[j], zs[j + 1]
            pts = [(u0, z0), (u1, z0), (u1, z1), (u0, z1)]
            if axis == "y":  # surface y = at, u along x
                q = np.array([(u, at, z) for u, z in pts])
                facing = +1.0  # ccw (u, z) seen from +y... computed below
            else:  # surface x = at, u along y
                q = np.array([(at, u, z) for u, z in pts])
                facing = +1.0
            n = np.cross(q[1] - q[0], q[2] - q[0])
            idx = 1 if axis == "y" else 0
            if np.sign(n[idx]) != np.sign(normal) * facing:
                q = q[::-1]
            quads.append(q)
    return quads


def _horizontal(x0: float, x1: float, y0: float, y1: float, z: float, up: bool) -> np.ndarray:
    q = np.array([(x0, y0, z), (x1, y0, z), (x1, y1, z), (x0, y1, z)])
    return q if up else q[::-1]


def flat_objects(top: float = 2.5, ceiling: bool = True, window: bool = True
                 ) -> list[tuple[str, list[np.ndarray]]]:
    """(category, quads) of every object; a quad is (4, 3), counter-clockwise seen from the
    free space."""
    door_h, gap_h = min(2.0, top), min(2.1, top)
    zs_door = sorted({0.0, door_h, top})
    zs_win = [0.0, 1.0, min(2.0, top), top] if top > 2.0 else sorted({0.0, 1.0, top})
    win_cell = (1, 1) if top > 2.0 else None
    south = _wall("y", 0.0, +1, [0.0, 5.0, 6.2, X_B], zs_win,
                  {win_cell} if win_cell and (top > 2.0 or not window) else set())
    if top <= 2.0:  # low walls: no window opening, a plain surface
        south = _wall("y", 0.0, +1, [0.0, X_B], [0.0, top])
    north = _wall("y", DEPTH, -1, [0.0, 1.0, 1.9, X_B], zs_door, {(1, 0)})
    walls = south + north + _wall("x", 0.0, +1, [0.0, DEPTH], [0.0, top])
    walls += _wall("x", X_B, -1, [0.0, DEPTH], [0.0, top])
    zs_gap = sorted({0.0, gap_h, top})
    for x, nx in ((X_A, -1), (X_P, +1)):
        walls += _wall("x", x, nx, [0.0, 1.0, 2.0, DEPTH], zs_gap, {(1, 0)})
    walls += _wall("y", 1.0, +1, [X_A, X_P], [0.0, gap_h])  # door jambs
    walls += _wall("y", 2.0, -1, [X_A, X_P], [0.0, gap_h])
    if gap_h < top:
        walls.append(_horizontal(X_A, X_P, 1.0, 2.0, gap_h, up=False))  # lintel underside
    objects = [("wall", walls), ("floor", [_horizontal(0.0, X_B, 0.0, DEPTH, 0.0, up=True)])]
    if ceiling:
        objects.append(("ceiling", [_horizontal(0.0, X_B, 0.0, DEPTH, top, up=False)]))
    objects.append(("door", _wall("y", DEPTH, -1, [1.0, 1.9], [0.0, door_h])))
    if window and top > 2.0:
        objects.append(("window", _wall("y", 0.0, +1, [5.0, 6.2], [1.0, 2.0])))
    t0, t1, s0, s1, h = 1.5, 2.5, 0.8, 1.6, 0.75
    table = [_horizontal(t0, t1, s0, s1, h, up=True)]
    table += _wall("y", s0, -1, [t0, t1], [0.0, h]) + _wall("y", s1, +1, [t0, t1], [0.0, h])
    table += _wall("x", t0, -1, [s0, s1], [0.0, h]) + _wall("x", t1, +1, [s0, s1], [0.0, h])
    objects.append(("table", table))
    return objects


def _arrays(objects: list[tuple[str, list[np.ndarray]]], y_up: bool = False
            ) -> tuple[np.ndarray, np.ndarray, list[str], np.ndarray]:
    """Vertices (4 per quad), quads (Q, 4), the category and object id of each quad."""
    verts, cats, obj = [], [], []
    for k, (cat, quads) in enumerate(objects):
        for q in quads:
            verts.append(q)
            cats.append(cat)
            obj.append(k)
    v = np.concatenate(verts).astype(np.float32)
    if y_up:  # a Z-up point (x, y, z) is stored as (x, z, -y)
        v = np.column_stack([v[:, 0], v[:, 2], -v[:, 1]])
    return v, np.arange(len(v), dtype=np.int32).reshape(-1, 4), cats, np.asarray(obj, np.int32)


def _tris(quads: np.ndarray) -> np.ndarray:
    return np.concatenate([quads[:, [0, 1, 2]], quads[:, [0, 2, 3]]])


def _vertex_props(v: np.ndarray) -> dict[str, np.ndarray]:
    grey = np.full(len(v), 200, np.uint8)
    return {"x": v[:, 0], "y": v[:, 1], "z": v[:, 2], "red": grey, "green": grey, "blue": grey}


def write_scannet(folder: Path, y_up: bool = False, binary: bool = True, **variant) -> Path:
    v, quads, cats, _ = _arrays(flat_objects(**variant), y_up)
    label = np.repeat([NYU40_ID[c] for c in cats], 4).astype(np.uint16)
    tris = _tris(quads)
    mesh = folder / "scene0000_00_vh_clean_2.ply"
    props = _vertex_props(v) | {"alpha": np.full(len(v), 255, np.uint8)}
    write_ply(mesh, props, {"vertex_indices": tris}, binary=binary)
    write_ply(folder / "scene0000_00_vh_clean_2.labels.ply", props | {"label": label},
              {"vertex_indices": tris}, binary=binary)
    return mesh


def write_mp3d_ply(folder: Path, **variant) -> Path:
    v, quads, cats, obj = _arrays(flat_objects(**variant))
    cat = np.array([MPCAT40_ID[c] for c in cats], np.int32)
    path = folder / "region0.ply"
    write_ply(path, {"x": v[:, 0], "y": v[:, 1], "z": v[:, 2]},
              {"vertex_indices": _tris(quads), "material_id": np.tile(obj, 2),
               "segment_id": np.tile(obj, 2), "category_id": np.tile(cat, 2)})
    return path


def _glb(path: Path, parts: list[tuple[str, np.ndarray, np.ndarray, np.ndarray | None]]) -> Path:
    import trimesh

    scene = trimesh.Scene()
    for name, v, f, colour in parts:
        mesh = trimesh.Trimesh(v, f, process=False)
        if colour is not None:
            mesh.visual = trimesh.visual.ColorVisuals(mesh, vertex_colors=colour)
        scene.add_geometry(mesh, node_name=name, geom_name=name)
    path.write_bytes(scene.export(file_type="glb"))
    return path


def write_mp3d_glb(folder: Path, **variant) -> Path:
    """A habitat GLB (y-up) with one node per object named after its mpcat40 category."""
    parts = []
    for k, (cat, quads) in enumerate(flat_objects(**variant)):
        v, q, _, _ = _arrays([(cat, quads)], y_up=True)
        parts.append((f"{cat}_{k}", v, _tris(q), None))
    return _glb(folder / "house.glb", parts)


def write_hm3d(folder: Path, **variant) -> Path:
    """``flat.semantic.glb`` (y-up, each object one flat vertex colour) and its table."""
    parts, lines = [], ["HM3D Semantic Annotations"]
    for k, (cat, quads) in enumerate(flat_objects(**variant)):
        v, q, _, _ = _arrays([(cat, quads)], y_up=True)
        rgb = np.array([40 * k + 10, 255 - 30 * k, 7 * k + 3], np.uint8)
        parts.append((f"object_{k}", v, _tris(q), np.tile([*rgb, 255], (len(v), 1))))
        lines.append(f'{k + 1},{rgb[0]:02X}{rgb[1]:02X}{rgb[2]:02X},"{cat}",0')
    (folder / "flat.semantic.txt").write_text("\n".join(lines) + "\n")
    return _glb(folder / "flat.semantic.glb", parts)


def write_replica(folder: Path, **variant) -> Path:
    """``mesh.ply`` (quads) and ``habitat/mesh_semantic.ply`` with per-face object ids and
    ``habitat/info_semantic.json`` naming each object's class."""
    objects = flat_objects(**variant)
    v, quads, cats, obj = _arrays(objects)
    (folder / "habitat").mkdir(parents=True, exist_ok=True)
    write_ply(folder / "mesh.ply", _vertex_props(v), {"vertex_indices": quads})
    object_ids = obj + 100
    write_ply(folder / "habitat" / "mesh_semantic.ply", _vertex_props(v),
              {"vertex_indices": quads, "object_id": object_ids})
    classes = [{"id": i + 1, "name": c} for i, c in enumerate(CATEGORIES)]
    info = {"classes": classes,
            "objects": [{"id": k + 100, "class_id": CATEGORIES.index(c) + 1,
                         "class_name": c} for k, (c, _) in enumerate(objects)]}
    (folder / "habitat" / "info_semantic.json").write_text(json.dumps(info))
    return folder / "mesh.ply"


WRITERS = {"scannet": write_scannet, "mp3d": write_mp3d_ply, "mp3d-glb": write_mp3d_glb,
           "hm3d": write_hm3d, "replica": write_replica}
