"""The scene value type: a Z-up triangle mesh whose faces carry a semantic label and a material.

Generated scenes also keep their layout (rooms, furniture boxes) for pictures; imported meshes
have only the mesh. Everything downstream (acoustics, camera, navigation) reads the mesh, so a
generated scene and its export re-imported with :meth:`Scene.from_mesh` behave the same.
"""

from __future__ import annotations

import json
import re
from collections.abc import Mapping
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from activerir.io import atomic_path, config_hash, write_json_atomic
from activerir.scenes.materials import LABELS, MATERIALS, get_material, label_index

if TYPE_CHECKING:
    import trimesh

SCENE_FORMAT_VERSION = 1


@dataclass(frozen=True)
class Room:
    """A room of a generated layout: axis-aligned rectangles (a hallway may have several)."""

    kind: str
    rects: tuple[tuple[float, float, float, float], ...]  # (xmin, ymin, xmax, ymax)

    @property
    def area(self) -> float:
        return float(sum((x1 - x0) * (y1 - y0) for x0, y0, x1, y1 in self.rects))


@dataclass(frozen=True)
class Box:
    """A furniture item as an axis-aligned box."""

    label: str
    lo: tuple[float, float, float]
    hi: tuple[float, float, float]


@dataclass(eq=False)
class Scene:
    """A triangle mesh with per-face label and material, Z up, metres.

    Attributes:
        name: identifier, e.g. ``house-0012``.
        vertices: (V, 3) float64 positions.
        faces: (F, 3) int64 vertex indices, normals pointing into the free space.
        face_label: (F,) int16 index into ``materials.LABELS``.
        face_material: (F,) int16 index into ``materials``.
        materials: the material names this scene uses.
        kind: apartment, house, office, shoebox or imported.
        seed: the generator seed (-1 for imported meshes).
        ceiling_height: metres (the highest ceiling for imported meshes).
        rooms: generated layout rooms (empty when imported).
        furniture: generated furniture boxes (empty when imported).
    """

    name: str
    vertices: np.ndarray
    faces: np.ndarray
    face_label: np.ndarray
    face_material: np.ndarray
    materials: tuple[str, ...]
    kind: str = "imported"
    seed: int = -1
    ceiling_height: float = 2.5
    rooms: tuple[Room, ...] = ()
    furniture: tuple[Box, ...] = ()
    meta: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        self.vertices = np.ascontiguousarray(self.vertices, dtype=np.float64)
        self.faces = np.ascontiguousarray(self.faces, dtype=np.int64)
        self.face_label = np.ascontiguousarray(self.face_label, dtype=np.int16)
        self.face_material = np.ascontiguousarray(self.face_material, dtype=np.int16)
        n = len(self.faces)
        if self.vertices.ndim != 2 or self.vertices.shape[1] != 3:
            raise ValueError(f"scene {self.name}: vertices must be (V, 3), got "
                             f"{self.vertices.shape}")
        if self.faces.ndim != 2 or self.faces.shape[1] != 3:
            raise ValueError(f"scene {self.name}: faces must be (F, 3), got {self.faces.shape}")
        if len(self.face_label) != n or len(self.face_material) != n:
            raise ValueError(f"scene {self.name}: one label and one material per face expected")
        if n and (self.faces.min() < 0 or self.faces.max() >= len(self.vertices)):
            raise ValueError(f"scene {self.name}: face index outside the vertex array")
        if n and (self.face_label.min() < 0 or self.face_label.max() >= len(LABELS)):
            raise ValueError(f"scene {self.name}: face label index outside LABELS")
        if n and self.face_material.max() >= len(self.materials):
            raise ValueError(f"scene {self.name}: face material index outside materials")
        if not np.isfinite(self.vertices).all():
            raise ValueError(f"scene {self.name}: non-finite vertex coordinates")
        for m in self.materials:
            get_material(m)  # raises naming the known ones

    # ------------------------------------------------------------------ derived views
    @cached_property
    def mesh(self) -> trimesh.Trimesh:
        """The trimesh of this scene (no vertex merging, face order kept)."""
        import trimesh

        return trimesh.Trimesh(self.vertices, self.faces, process=False)

    @property
    def bounds(self) -> np.ndarray:
        """(2, 3) min and max corner."""
        return np.stack([self.vertices.min(0), self.vertices.max(0)])

    @property
    def floor_area(self) -> float:
        """Area of upward floor faces (m^2)."""
        floor = self.face_label == label_index("floor")
        tri = self.vertices[self.faces[floor]]
        cross = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
        return float(0.5 * np.abs(cross[:, 2]).sum())

    def face_material_names(self) -> list[str]:
        return [self.materials[i] for i in self.face_material]

    def digest(self) -> str:
        """A hash of geometry, labels and materials: two scenes that render alike share it."""
        import hashlib

        h = hashlib.sha256()
        for arr in (np.round(self.vertices, 6), self.faces, self.face_label, self.face_material):
            h.update(np.ascontiguousarray(arr).tobytes())
        h.update(json.dumps(list(self.materials)).encode())
        return h.hexdigest()[:16]

    # ------------------------------------------------------------------ save / load
    def _sidecar(self) -> dict[str, Any]:
        return {
            "format_version": SCENE_FORMAT_VERSION,
            "name": self.name,
            "kind": self.kind,
            "seed": self.seed,
            "ceiling_height": self.ceiling_height,
            "materials": list(self.materials),
            "rooms": [{"kind": r.kind, "rects": [list(x) for x in r.rects]} for r in self.rooms],
            "furniture": [{"label": b.label, "lo": list(b.lo), "hi": list(b.hi)}
                          for b in self.furniture],
            "meta": self.meta,
            "digest": self.digest(),
        }

    def save(self, path: str | Path) -> Path:
        """Write ``path`` (.npz: exact arrays) and ``path``.json (layout, materials), atomically."""
        path = Path(path).with_suffix(".npz")
        side = self._sidecar()
        with atomic_path(path, suffix=".npz") as tmp:
            with open(tmp, "wb") as fh:
                np.savez_compressed(fh, vertices=self.vertices, faces=self.faces,
                                    face_label=self.face_label, face_material=self.face_material)
        write_json_atomic(path.with_suffix(".json"), side)
        return path

    @classmethod
    def load(cls, path: str | Path) -> Scene:
        """Read a scene written by :meth:`save`; ValueError if it is stale or corrupt."""
        path = Path(path).with_suffix(".npz")
        # Check both files first: reading the sidecar first reported a missing .npz as a
        # missing .json (issue 12).
        for need, what in ((path, "arrays"), (path.with_suffix(".json"), "sidecar")):
            if not need.is_file():
                raise FileNotFoundError(
                    f"no saved scene at {path}: its {what} file {need} is missing (a saved "
                    f"scene is NAME.npz with NAME.json beside it, written by Scene.save)")
        try:
            side = json.loads(path.with_suffix(".json").read_text())
            with np.load(path) as z:
                arrays = {k: z[k] for k in ("vertices", "faces", "face_label", "face_material")}
        except FileNotFoundError:
            raise
        except Exception as exc:  # corrupt zip, bad JSON, missing array
            raise ValueError(f"scene file {path} is corrupt: {exc}") from exc
        if side.get("format_version") != SCENE_FORMAT_VERSION:
            raise ValueError(f"scene file {path}: format {side.get('format_version')}, "
                             f"expected {SCENE_FORMAT_VERSION}")
        scene = cls(
            name=side["name"], materials=tuple(side["materials"]), kind=side["kind"],
            seed=side["seed"], ceiling_height=side["ceiling_height"],
            rooms=tuple(Room(r["kind"], tuple(tuple(x) for x in r["rects"]))
                        for r in side["rooms"]),
            furniture=tuple(Box(b["label"], tuple(b["lo"]), tuple(b["hi"]))
                            for b in side["furniture"]),
            meta=side.get("meta", {}), **arrays,
        )
        if scene.digest() != side.get("digest"):
            raise ValueError(f"scene file {path}: arrays do not match the sidecar digest")
        return scene

    def export_mesh(self, path: str | Path) -> Path:
        """Write a Wavefront OBJ whose groups are named ``label.material`` (any tool reads it),
        so :meth:`from_mesh` with :data:`IDENTITY_LABEL_MAP` re-imports it exactly."""
        path = Path(path)
        lines = [f"# activerir scene {self.name}"]
        lines += [f"v {x:.6f} {y:.6f} {z:.6f}" for x, y, z in self.vertices]
        key = self.face_label.astype(np.int64) * 10_000 + self.face_material
        for k in np.unique(key):
            lab, mat = LABELS[int(k // 10_000)], self.materials[int(k % 10_000)]
            lines.append(f"g {lab}.{mat}")
            lines.append(f"usemtl {lab}.{mat}")
            for a, b, c in self.faces[key == k] + 1:
                lines.append(f"f {a} {b} {c}")
        with atomic_path(path, suffix=path.suffix) as tmp:
            tmp.write_text("\n".join(lines) + "\n")
        return path

    @classmethod
    def from_mesh(
        cls,
        path: str | Path,
        label_map: Mapping[str, str] | None = None,
        *,
        up_axis: str = "z",
        name: str | None = None,
        default: str | None = None,
    ) -> Scene:
        """Import a user's mesh (OBJ/PLY/GLB: Matterport3D, HM3D, Replica, a scan).

        Each mesh part (OBJ group or material, GLB node) has a category name. ``label_map`` maps a
        category to ``"label.material"`` (e.g. ``{"wall": "wall.gypsum"}``), matched as a
        case-insensitive substring of the category name, the longest key winning, as SoundSpaces
        matches MP3D categories. With ``label_map=None`` the category names must already be
        ``label.material`` (what :meth:`export_mesh` writes) or all match a key of
        :data:`MP3D_LABEL_MAP` (a Matterport3D mesh); any other mesh needs a label map, and the
        ValueError lists its categories and the material each would get from the
        Matterport3D map (the guess a silent fallback would make: a floor as carpet).

        Args:
            path: the mesh file.
            label_map: category substring -> ``"label.material"``.
            up_axis: ``"z"`` (kept) or ``"y"`` (rotated so that +y becomes +z, as in habitat GLBs).
            name: scene name (default: the file stem).
            default: ``"label.material"`` for categories that match nothing; without it an
                unmatched category raises KeyError naming it.
        """
        import trimesh

        path = Path(path)
        if not path.exists():
            raise FileNotFoundError(f"no mesh at {path}")
        parts: list[tuple[str, np.ndarray, np.ndarray]]
        if path.suffix.lower() == ".obj":
            parts = _read_obj_groups(path)
        else:
            loaded = trimesh.load(path, process=False, maintain_order=True)
            if isinstance(loaded, trimesh.Scene):
                parts = []
                for node in loaded.graph.nodes_geometry:
                    transform, geom_name = loaded.graph[node]
                    geom = loaded.geometry[geom_name].copy()
                    geom.apply_transform(transform)
                    parts.append((_category_of(geom, str(node)), np.asarray(geom.vertices),
                                  np.asarray(geom.faces)))
            else:
                parts = [(_category_of(loaded, path.stem), np.asarray(loaded.vertices),
                          np.asarray(loaded.faces))]

        categories = [category for category, _, _ in parts]
        if label_map is None:
            label_map = _known_label_map(path, categories, default)

        def resolve(category: str) -> tuple[str, str]:
            if label_map is None:
                spec = category
            else:
                hits = [k for k in label_map if k.lower() in category.lower()]
                if hits:
                    spec = label_map[max(hits, key=len)]
                elif default is not None:
                    spec = default
                else:
                    unmatched = [c for c in categories
                                 if not any(k.lower() in c.lower() for k in label_map)]
                    raise KeyError(f"mesh {path.name}: categories {unmatched} match no key of "
                                   f"the label map ({', '.join(sorted(label_map))}); add a key "
                                   f"that occurs in each (or pass default=)")
            if "." not in spec:
                raise ValueError(f"label map value {spec!r} must be 'label.material'")
            lab, mat = spec.split(".", 1)
            label_index(lab)
            get_material(mat)
            return lab, mat

        verts, faces, labels, mats = [], [], [], []
        mat_names: list[str] = []
        offset = 0
        for category, v, f in parts:
            lab, mat = resolve(category)
            if mat not in mat_names:
                mat_names.append(mat)
            v = np.asarray(v, dtype=np.float64)
            f = np.asarray(f, dtype=np.int64)
            verts.append(v)
            faces.append(f + offset)
            offset += len(v)
            labels.append(np.full(len(f), label_index(lab), np.int16))
            mats.append(np.full(len(f), mat_names.index(mat), np.int16))
        vertices = np.concatenate(verts)
        if up_axis == "y":
            vertices = vertices[:, [0, 2, 1]] * np.array([1.0, -1.0, 1.0])
        elif up_axis != "z":
            raise ValueError(f"up_axis must be 'z' or 'y', got {up_axis!r}")
        # (x, y, z) -> (x, -z, y) is a rotation (+90 degrees about x), not a mirror: the
        # winding stays, and with it the normals (flipping it turned a floor face down)
        faces_arr = np.concatenate(faces)
        height = float(vertices[:, 2].max() - vertices[:, 2].min())
        return cls(
            name=name or path.stem, vertices=vertices, faces=faces_arr,
            face_label=np.concatenate(labels), face_material=np.concatenate(mats),
            materials=tuple(mat_names), kind="imported", seed=-1, ceiling_height=height,
            meta={"source": str(path), "label_map": dict(label_map) if label_map else None,
                  # mesh part names in face order, so errors can name the object
                  "parts": [[c, len(f)] for c, _, f in parts]},
        )

    def config_hash(self) -> str:
        return config_hash({"digest": self.digest()})


def _read_obj_groups(path: Path) -> list[tuple[str, np.ndarray, np.ndarray]]:
    """Parse a Wavefront OBJ into (category, vertices, faces) per ``usemtl``/``g`` group.

    Polygons are fanned into triangles; ``v/vt/vn`` indices and negative indices are handled.
    All groups share the file's vertex list; each part gets the vertices it uses.
    """
    verts: list[tuple[float, float, float]] = []
    groups: dict[str, list[list[int]]] = {}
    current = path.stem
    for raw in path.read_text(errors="replace").splitlines():
        tok = raw.split()
        if not tok:
            continue
        if tok[0] == "v":
            verts.append((float(tok[1]), float(tok[2]), float(tok[3])))
        elif tok[0] in ("usemtl", "g", "o") and len(tok) > 1:
            current = " ".join(tok[1:])
        elif tok[0] == "f":
            idx = []
            for t in tok[1:]:
                i = int(t.split("/")[0])
                idx.append(i - 1 if i > 0 else len(verts) + i)
            tris = groups.setdefault(current, [])
            for k in range(1, len(idx) - 1):
                tris.append([idx[0], idx[k], idx[k + 1]])
    if not groups:
        raise ValueError(f"{path}: no faces found in the OBJ file")
    vert_arr = np.asarray(verts, dtype=np.float64)
    parts = []
    for cat, tris in groups.items():
        f = np.asarray(tris, dtype=np.int64)
        used, inverse = np.unique(f, return_inverse=True)
        parts.append((cat, vert_arr[used], inverse.reshape(f.shape)))
    return parts


def _is_label_material(category: str) -> bool:
    lab, _, mat = category.partition(".")
    return lab in LABELS and mat in MATERIALS


def _known_label_map(path: Path, categories: list[str], default: str | None
                     ) -> dict[str, str] | None:
    """The label map of a mesh imported without one: None when every category already is
    ``label.material`` (or ``default`` covers the rest), :data:`MP3D_LABEL_MAP` when every
    category contains one of its keys; otherwise ValueError listing what each category would
    get from the Matterport3D map, so that a user sees what a silent guess would have done."""
    if all(map(_is_label_material, categories)) or default is not None:
        return None
    lowered = [(c, [k for k in MP3D_LABEL_MAP if k in c.lower()]) for c in categories]
    if all(hits for _, hits in lowered):
        return MP3D_LABEL_MAP
    guesses = [f"{c!r} -> {MP3D_LABEL_MAP[max(hits, key=len)] if hits else 'no match'}"
               for c, hits in dict(lowered).items()]
    example = {"floor": "floor.wood_floor", "wall": "wall.plaster"}
    raise ValueError(
        f"mesh {path.name}: its categories are neither 'label.material' names nor all "
        f"Matterport3D categories, so say what each is made of with a label map (--label-map "
        f"FILE: a JSON object category substring -> \"label.material\", e.g. "
        f"{json.dumps(example)}; label_map= in Python). Categories found, with what the "
        f"Matterport3D map would give them: {'; '.join(guesses)}. Labels: {', '.join(LABELS)}; "
        f"materials: {', '.join(sorted(MATERIALS))}")


def _category_of(geom: Any, fallback: str) -> str:
    """The category name of a loaded mesh part: its material name, else its node name."""
    mat = getattr(getattr(geom, "visual", None), "material", None)
    mat_name = getattr(mat, "name", None)
    name = mat_name or geom.metadata.get("name") or fallback
    return re.sub(r"\s+", " ", str(name)).strip()


#: SoundSpaces' Matterport3D category -> material map, in our label.material terms.
MP3D_LABEL_MAP: dict[str, str] = {
    "floor": "floor.carpet",
    "wall": "wall.gypsum",
    "ceiling": "ceiling.acoustic_tile",
    "door": "door.wooden_door",
    "table": "table.wood",
    "furniture": "table.wood",
    "cabinet": "cabinet.wood",
    "shelving": "shelf.wood",
    "counter": "counter.wood",
    "bed": "bed.upholstery",
    "sofa": "sofa.upholstery",
    "chair": "sofa.upholstery",
    "cushion": "sofa.upholstery",
    "curtain": "curtain.curtain_cotton",
    "window": "window.glass",
    "mirror": "window.glass",
    "tv_monitor": "window.glass",
    "appliances": "cabinet.metal",
    "sink": "bathtub.metal",
    "bathtub": "bathtub.metal",
    "toilet": "bathtub.ceramic",
    "shower": "bathtub.ceramic",
    "rug": "rug.heavy_carpet",
    "plant": "curtain.curtain_cotton",
}


def box_faces(lo: np.ndarray, hi: np.ndarray, inward: bool = False
              ) -> tuple[np.ndarray, np.ndarray]:
    """Vertices (8, 3) and triangles (12, 3) of an axis-aligned box, normals outward
    (or inward, for a room shell seen from inside)."""
    x0, y0, z0 = lo
    x1, y1, z1 = hi
    v = np.array([[x0, y0, z0], [x1, y0, z0], [x1, y1, z0], [x0, y1, z0],
                  [x0, y0, z1], [x1, y0, z1], [x1, y1, z1], [x0, y1, z1]], dtype=np.float64)
    f = np.array([[0, 2, 1], [0, 3, 2],  # bottom (-z)
                  [4, 5, 6], [4, 6, 7],  # top (+z)
                  [0, 1, 5], [0, 5, 4],  # -y
                  [1, 2, 6], [1, 6, 5],  # +x
                  [2, 3, 7], [2, 7, 6],  # +y
                  [3, 0, 4], [3, 4, 7]],  # -x
                 dtype=np.int64)
    if inward:
        f = f[:, ::-1].copy()
    return v, f


def shoebox(
    size: tuple[float, float, float],
    *,
    floor: str = "concrete_floor",
    wall: str = "concrete",
    ceiling: str | None = None,
    name: str | None = None,
) -> Scene:
    """A closed rectangular room from (0, 0, 0) to ``size``: the reference case for physics
    tests (Eyring's formula applies)."""
    lx, ly, lz = size
    if min(size) <= 0:
        raise ValueError(f"shoebox size must be positive, got {size}")
    ceiling = ceiling or wall
    v, f = box_faces(np.zeros(3), np.array(size, dtype=np.float64), inward=True)
    # faces 0-1 bottom, 2-3 top, rest walls (see box_faces)
    labels = np.array([label_index("floor")] * 2 + [label_index("ceiling")] * 2
                      + [label_index("wall")] * 8, dtype=np.int16)
    mats = tuple(dict.fromkeys([floor, ceiling, wall]))
    midx = np.array([mats.index(floor)] * 2 + [mats.index(ceiling)] * 2
                    + [mats.index(wall)] * 8, dtype=np.int16)
    # subdivide so the camera and the engine see reasonably sized triangles
    return Scene(name=name or f"shoebox-{lx:g}x{ly:g}x{lz:g}", vertices=v, faces=f,
                 face_label=labels, face_material=midx, materials=mats, kind="shoebox",
                 ceiling_height=lz, rooms=(Room("room", ((0.0, 0.0, lx, ly),)),))


def with_box(scene: Scene, lo: tuple[float, float, float], hi: tuple[float, float, float],
             label: str = "wall") -> Scene:
    """A copy of ``scene`` with a solid axis-aligned box added (a partition, a pillar): its
    faces labelled ``label`` and made of the material of the scene's first face so labelled
    (else of its first face)."""
    v, f = box_faces(np.asarray(lo, np.float64), np.asarray(hi, np.float64))
    lab = label_index(label)
    same = np.flatnonzero(scene.face_label == lab)
    mat = scene.face_material[same[0] if len(same) else 0]
    return Scene(name=f"{scene.name}+{label}", vertices=np.concatenate([scene.vertices, v]),
                 faces=np.concatenate([scene.faces, f + len(scene.vertices)]),
                 face_label=np.concatenate([scene.face_label,
                                            np.full(len(f), lab, scene.face_label.dtype)]),
                 face_material=np.concatenate([scene.face_material,
                                               np.full(len(f), mat,
                                                       scene.face_material.dtype)]),
                 materials=scene.materials)
