"""Is a point inside a solid object of the mesh (a closed cabinet, a thick wall)?

The acoustic engine renders a source or an ear inside a closed box without complaint (about
-12 to -15 dB, muffled), and a downward ray finds the floor under a 2 m cabinet just as under
free space, so a separate test is needed. Here a point is cast rays in several horizontal
directions (floors and ceilings are open quads, so vertical rays say little); each ray votes
"inside" when the first surface it meets is seen from its back, that is from the solid side
(scene faces have their normals pointing into the free space). A majority of votes makes the
point inside the solid whose faces got the most votes. A majority tolerates the odd one-sided
surface (a curtain seen from behind) and a ray that slips through a crack.
"""

from __future__ import annotations

import numpy as np

from activerir.scenes.materials import LABELS
from activerir.scenes.scene import Scene

#: Horizontal rays cast from each point; the angles are offset so that no ray runs along an
#: axis-aligned wall or through a box's edge.
SOLID_RAYS = 8
_ANGLE_OFFSET = 0.1234


def _directions(k: int = SOLID_RAYS) -> np.ndarray:
    a = 2 * np.pi * np.arange(k) / k + _ANGLE_OFFSET
    return np.column_stack([np.cos(a), np.sin(a), np.zeros(k)])


def enclosing_faces(scene: Scene, points: np.ndarray) -> np.ndarray:
    """For points (N, 3), the index of a face of the solid each is inside, or -1 if free.

    The face returned is one hit from behind by the most common label among the votes, so its
    label and material name the object.
    """
    pts = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    n = len(pts)
    out = np.full(n, -1, dtype=np.int64)
    if n == 0 or len(scene.faces) == 0:
        return out
    dirs = _directions()
    k = len(dirs)
    origins = np.repeat(pts, k, axis=0)
    rays = np.tile(dirs, (n, 1))
    tri = np.asarray(scene.mesh.ray.intersects_first(origins, rays), dtype=np.int64)
    normals = scene.mesh.face_normals
    back = np.zeros(len(tri), dtype=bool)
    hit = tri >= 0
    back[hit] = np.einsum("ij,ij->i", normals[tri[hit]], rays[hit]) > 1e-9
    back = back.reshape(n, k)
    tri = tri.reshape(n, k)
    for i in np.flatnonzero(back.sum(1) * 2 > k):
        faces = tri[i][back[i]]
        labels = scene.face_label[faces]
        top = np.bincount(labels).argmax()
        out[i] = faces[labels == top][0]
    return out


def solid_name(scene: Scene, face: int) -> str:
    """How an error names the object a face belongs to: the mesh part of an imported scene
    (``'Closet' (cabinet.wood)``), else the label and material (``a cabinet (wood)``)."""
    label, material = LABELS[scene.face_label[face]], scene.materials[scene.face_material[face]]
    parts = scene.meta.get("parts") if isinstance(scene.meta, dict) else None
    if parts:
        stops = np.cumsum([int(n) for _, n in parts])
        k = int(np.searchsorted(stops, face, side="right"))
        if k < len(parts):
            return f"the object {parts[k][0]!r} ({label}.{material})"
    return f"a {label} ({material})"


def enclosed_message(scene: Scene, what: str, index: int, pose: np.ndarray, point: np.ndarray,
                     face: int) -> str:
    """The error for ``what`` ``index`` (given as ``pose``, at ``point``) inside a solid."""
    return (f"{what} {index} {np.round(pose, 3).tolist()} is inside {solid_name(scene, face)} "
            f"of scene {scene.name} (point {np.round(point, 3).tolist()}: rays from it meet "
            f"that object's surfaces from behind); move it into free space. If every point is "
            f"refused, the mesh's normals may point away from the rooms: fix its winding")


def check_free_points(scene: Scene, points: np.ndarray, what: str,
                      poses: np.ndarray | None = None) -> None:
    """ValueError naming the first point (N, 3) inside a solid object, and the object.

    ``poses`` are the inputs the points come from (named in the message), default the points.
    """
    pts = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    faces = enclosing_faces(scene, pts)
    bad = np.flatnonzero(faces >= 0)
    if len(bad):
        i = int(bad[0])
        shown = (pts if poses is None else np.asarray(poses, dtype=np.float64))[i]
        raise ValueError(enclosed_message(scene, what, i, shown, pts[i], int(faces[i])))
