"""Readers of the labelled scan formats: ScanNet, Matterport3D, HM3D and Replica.

Each reader returns a :class:`RawScan`: the triangles in the file's own frame and, per face,
the dataset's category name (and an object id where the format has one, so that messages can
name a wall). Mapping names to our labels, the up axis and holes are the importer's business
(:mod:`activerir.scenes.scans.importer`). Which files each format needs is in the README,
"Your own scans".
"""

from __future__ import annotations

import csv
import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from activerir.scenes.scans.categories import MPCAT40, NYU40
from activerir.scenes.scans.ply import faces_of, read_ply

FORMATS = ("scannet", "mp3d", "hm3d", "replica")


@dataclass(frozen=True)
class RawScan:
    """A scan as read: (V, 3) vertices, (F, 3) triangles, per face an index into
    ``categories`` and an object id (-1: none), the files read and the dataset's up axis."""

    format: str
    vertices: np.ndarray
    faces: np.ndarray
    face_category: np.ndarray
    categories: tuple[str, ...]
    face_object: np.ndarray
    files: tuple[str, ...]
    up: str | None = None  # the format's convention, when it has one


def _names_to_index(names: list[str]) -> tuple[np.ndarray, tuple[str, ...]]:
    cats, inverse = np.unique(np.asarray(names, dtype=object).astype(str), return_inverse=True)
    return inverse.astype(np.int64), tuple(str(c) for c in cats)


def _vertices(path: Path, vertex: dict[str, Any] | None) -> np.ndarray:
    if not vertex or not all(k in vertex for k in "xyz"):
        raise ValueError(f"PLY file {path} has no vertex x, y, z properties")
    v = np.column_stack([vertex[k] for k in "xyz"]).astype(np.float64)
    if len(v) == 0:
        raise ValueError(f"PLY file {path} has no vertices")
    if not np.isfinite(v).all():
        raise ValueError(f"PLY file {path} has non-finite vertex coordinates")
    return v


def _mesh_ply(path: Path) -> tuple[dict[str, dict[str, Any]], np.ndarray, np.ndarray, np.ndarray]:
    """A PLY mesh: its elements, vertices, triangles and each triangle's polygon index."""
    ply = read_ply(path)
    v = _vertices(path, ply.get("vertex"))
    if "face" not in ply:
        raise ValueError(f"PLY file {path} has no face element: a point cloud, not a mesh")
    tris, poly = faces_of(path, ply["face"])
    if len(tris) == 0:
        raise ValueError(f"PLY file {path} has no faces")
    if tris.min() < 0 or tris.max() >= len(v):
        raise ValueError(f"PLY file {path}: a face refers to vertex {int(tris.max())}, but the "
                         f"file has {len(v)} vertices")
    return ply, v, tris, poly


def _unknown(path: Path, what: str, ids: np.ndarray, valid: str) -> ValueError:
    vals, counts = np.unique(ids, return_counts=True)
    listed = ", ".join(f"{v} ({c}x)" for v, c in zip(vals[:8].tolist(), counts[:8].tolist(),
                                                      strict=True))
    more = f" and {len(vals) - 8} more" if len(vals) > 8 else ""
    return ValueError(f"{path}: unknown {what} {listed}{more}; expected {valid}")


# ---------------------------------------------------------------------------- ScanNet
def scannet_files(path: Path) -> tuple[Path, Path]:
    """(mesh, labels) of a ScanNet scan given either file."""
    if path.name.endswith(".labels.ply"):
        mesh = path.with_name(path.name[: -len(".labels.ply")] + ".ply")
        return (mesh if mesh.is_file() else path), path
    return path, path.with_name(path.stem + ".labels.ply")


def read_scannet(path: Path) -> RawScan:
    """``sceneXXXX_XX_vh_clean_2.ply`` and its ``.labels.ply`` (per-vertex NYU40 ``label``);
    a face takes the label two or three of its vertices share (the first vertex's when all
    three differ)."""
    mesh, labels = scannet_files(path)
    if not labels.is_file():
        raise FileNotFoundError(f"ScanNet mesh {mesh}: its labels file {labels} is missing "
                                "(download the _vh_clean_2.labels.ply of the scan)")
    _, v, tris, _ = _mesh_ply(mesh)
    vertex = read_ply(labels).get("vertex")
    if not vertex or "label" not in vertex:
        raise ValueError(f"ScanNet labels file {labels} has no per-vertex 'label' property "
                         f"(it has {', '.join(vertex or {}) or 'no vertex element'})")
    lab = np.asarray(vertex["label"], dtype=np.int64)
    if len(lab) != len(v):
        raise ValueError(f"ScanNet labels file {labels} has {len(lab)} vertices but the mesh "
                         f"{mesh} has {len(v)}: they are not from the same scan")
    bad = (lab < 0) | (lab >= len(NYU40))
    if bad.any():
        raise _unknown(labels, "NYU40 class ids", lab[bad], f"0..{len(NYU40) - 1} "
                       "(the scan's labels must be NYU40 ids, as in ScanNet's labels.ply)")
    a, b, c = lab[tris].T
    face_lab = np.where((a == b) | (a == c), a, np.where(b == c, b, a))
    return RawScan("scannet", v, tris, face_lab, NYU40, np.full(len(tris), -1),
                   tuple(dict.fromkeys([str(mesh), str(labels)])), "z")


# ---------------------------------------------------------------------------- Matterport3D
def read_mp3d_ply(path: Path) -> RawScan:
    """A house or region segmentation PLY: per-face ``category_id`` (mpcat40; -1 taken as
    void) and ``segment_id`` (the object, when present)."""
    ply, v, tris, poly = _mesh_ply(path)
    face = ply["face"]
    if "category_id" not in face:
        raise ValueError(f"Matterport3D file {path} has no per-face 'category_id' property")
    cat = np.asarray(face["category_id"], dtype=np.int64)
    cat = np.where(cat == -1, 0, cat)
    bad = (cat < 0) | (cat >= len(MPCAT40))
    if bad.any():
        raise _unknown(path, "mpcat40 category ids", cat[bad], f"0..{len(MPCAT40) - 1} "
                       "(-1 counts as void)")
    obj = np.asarray(face.get("segment_id", np.full(len(cat), -1)), np.int64)
    return RawScan("mp3d", v, tris, cat[poly], MPCAT40, obj[poly], (str(path),), "z")


def _glb_parts(path: Path) -> list[tuple[str, Any]]:
    """(node name, geometry in world frame) of every mesh node of a GLB/glTF file."""
    import trimesh

    if path.stat().st_size == 0:
        raise ValueError(f"mesh file {path} is empty")
    try:
        loaded = trimesh.load(path, process=False, maintain_order=True)
    except Exception as exc:  # trimesh raises many kinds on a broken file
        raise ValueError(f"mesh file {path} cannot be read as {path.suffix[1:]}: {exc}") from None
    if not isinstance(loaded, trimesh.Scene):
        return [(path.stem, loaded)]
    parts = []
    for node in loaded.graph.nodes_geometry:
        transform, geom_name = loaded.graph[node]
        geom = loaded.geometry[geom_name].copy()
        geom.apply_transform(transform)
        parts.append((str(node), geom))
    if not parts:
        raise ValueError(f"mesh file {path} holds no triangles")
    return parts


def read_mp3d_glb(path: Path) -> RawScan:
    """A habitat Matterport3D GLB: each object's category is its material or node name."""
    from activerir.scenes.scene import _category_of

    verts, faces, names, objs = [], [], [], []
    offset = 0
    for i, (node, geom) in enumerate(_glb_parts(path)):
        f = np.asarray(geom.faces, np.int64)
        verts.append(np.asarray(geom.vertices, np.float64))
        faces.append(f + offset)
        offset += len(geom.vertices)
        names += [_category_of(geom, node)] * len(f)
        objs.append(np.full(len(f), i))
    idx, cats = _names_to_index(names)
    return RawScan("mp3d", np.concatenate(verts), np.concatenate(faces), idx, cats,
                   np.concatenate(objs), (str(path),), "y")


# ---------------------------------------------------------------------------- HM3D
def hm3d_txt(path: Path) -> Path:
    return path.with_name(path.name[: -len(".glb")] + ".txt") if path.name.endswith(".glb") \
        else path.with_suffix(".txt")


def _read_semantic_txt(path: Path) -> dict[int, tuple[int, str]]:
    """``*.semantic.txt``: colour (0xRRGGBB) -> (object id, category name)."""
    if not path.is_file():
        raise FileNotFoundError(f"HM3D semantic table {path} is missing (it goes beside the "
                                ".semantic.glb)")
    out: dict[int, tuple[int, str]] = {}
    for n, row in enumerate(csv.reader(path.read_text().splitlines()), 1):
        if not row or not row[0].strip().isdigit():
            continue  # the "HM3D Semantic Annotations" title line
        if len(row) < 3:
            raise ValueError(f"HM3D semantic table {path} line {n}: expected 'id,RRGGBB,"
                             f"\"category\",region', got {','.join(row)!r}")
        try:
            out[int(row[1].strip(), 16)] = (int(row[0]), row[2].strip())
        except ValueError:
            raise ValueError(f"HM3D semantic table {path} line {n}: {row[1]!r} is not a hex "
                             "colour RRGGBB") from None
    if not out:
        raise ValueError(f"HM3D semantic table {path} lists no objects")
    return out


def _face_colours(geom: Any) -> np.ndarray:
    """(F,) 0xRRGGBB per face: the colour two or three of its vertices share."""
    visual = geom.visual
    if visual.kind == "face":
        rgb = np.asarray(visual.face_colors)[:, :3].astype(np.int64)
        return (rgb[:, 0] << 16) | (rgb[:, 1] << 8) | rgb[:, 2]
    if visual.kind == "texture":
        uv = getattr(visual, "uv", None)
        if uv is None or getattr(visual.material, "image", None) is None:
            main = np.asarray(visual.material.main_color)[:3].astype(np.int64)
            return np.full(len(geom.faces), (main[0] << 16) | (main[1] << 8) | main[2])
        visual = visual.to_color()
    rgb = np.asarray(visual.vertex_colors)[:, :3].astype(np.int64)
    key = (rgb[:, 0] << 16) | (rgb[:, 1] << 8) | rgb[:, 2]
    a, b, c = key[np.asarray(geom.faces)].T
    return np.where((a == b) | (a == c), a, np.where(b == c, b, a))


def read_hm3d(path: Path) -> RawScan:
    """``*.semantic.glb`` (objects painted in flat colours) with ``*.semantic.txt``."""
    table = _read_semantic_txt(hm3d_txt(path))
    verts, faces, colours = [], [], []
    offset = 0
    for _, geom in _glb_parts(path):
        verts.append(np.asarray(geom.vertices, np.float64))
        faces.append(np.asarray(geom.faces, np.int64) + offset)
        offset += len(geom.vertices)
        colours.append(_face_colours(geom))
    col = np.concatenate(colours)
    known = np.isin(col, list(table))
    if not known.all():
        hexes = np.array([f"{c:06X}" for c in col[~known]])
        raise _unknown(path, "object colours", hexes, f"a colour listed in {hm3d_txt(path)}")
    idx, cats = _names_to_index([table[c][1] for c in col.tolist()])
    obj = np.array([table[c][0] for c in col.tolist()], np.int64)
    return RawScan("hm3d", np.concatenate(verts), np.concatenate(faces), idx, cats, obj,
                   (str(path), str(hm3d_txt(path))), "y")


# ---------------------------------------------------------------------------- Replica
def replica_files(path: Path) -> tuple[Path, Path]:
    """(PLY with per-face object_id, info_semantic.json) of a Replica scene given its mesh."""
    folder = path.parent
    info = next((p for p in (folder / "habitat" / "info_semantic.json",
                             folder / "info_semantic.json") if p.is_file()),
                folder / "habitat" / "info_semantic.json")
    mesh = path
    if path.is_file() and path.stat().st_size and "object_id" not in read_ply(path).get("face",
                                                                                       {}):
        mesh = folder / "habitat" / "mesh_semantic.ply"
    return mesh, info


def _replica_classes(info: Path) -> dict[int, str]:
    """Object id -> class name from ``info_semantic.json``."""
    if not info.is_file():
        raise FileNotFoundError(f"Replica class table {info} is missing (habitat/"
                                "info_semantic.json beside mesh.ply)")
    try:
        data = json.loads(info.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise ValueError(f"Replica class table {info} is not valid JSON: {exc}") from None
    classes = {int(c["id"]): str(c["name"]) for c in data.get("classes", [])}
    out: dict[int, str] = {}
    for obj in data.get("objects", []):
        name = obj.get("class_name") or classes.get(int(obj.get("class_id", -1)))
        out[int(obj["id"])] = str(name or "unannotated")
    for oid, cid in enumerate(data.get("id_to_label", [])):
        out.setdefault(oid, classes.get(int(cid), "unannotated"))
    if not out:
        raise ValueError(f"Replica class table {info} has no 'objects' or 'id_to_label'")
    return out


def read_replica(path: Path) -> RawScan:
    """``mesh.ply`` (or ``habitat/mesh_semantic.ply``) with a per-face ``object_id`` and
    ``habitat/info_semantic.json`` mapping objects to classes. Quads are split in two."""
    mesh, info = replica_files(path)
    classes = _replica_classes(info)
    if not mesh.is_file():
        raise ValueError(f"Replica mesh {path} has no per-face object_id and {mesh} is missing")
    ply, v, tris, poly = _mesh_ply(mesh)
    if "object_id" not in ply["face"]:
        raise ValueError(f"Replica mesh {mesh} has no per-face 'object_id' property")
    obj = np.asarray(ply["face"]["object_id"], np.int64)[poly]
    known = np.isin(obj, list(classes))
    if not known.all():
        raise _unknown(mesh, "object ids", obj[~known], f"an object of {info}")
    idx, cats = _names_to_index([classes[o] for o in obj.tolist()])
    return RawScan("replica", v, tris, idx, cats, obj, (str(mesh), str(info)), "z")


def detect_format(path: Path) -> str | None:
    """The scan format of ``path`` from its name, the files beside it and its PLY properties;
    None for a mesh that is none of them (the generic importer's business)."""
    name = path.name.lower()
    if name.endswith(".semantic.glb"):
        return "hm3d"
    if name.endswith(".labels.ply") or (name.endswith(".ply")
                                        and scannet_files(path)[1].is_file()):
        return "scannet"
    if name.endswith(".ply"):
        if not path.is_file() or path.stat().st_size == 0:
            return None
        ply = read_ply(path)
        if "label" in ply.get("vertex", {}):
            return "scannet"
        if "category_id" in ply.get("face", {}):
            return "mp3d"
        if "object_id" in ply.get("face", {}) or replica_files(path)[1].is_file():
            return "replica"
    if name.endswith((".glb", ".gltf")) and path.is_file() and path.stat().st_size:
        from activerir.scenes.scene import MP3D_LABEL_MAP, _category_of, _is_label_material

        cats = [_category_of(geom, node) for node, geom in _glb_parts(path)]
        if not all(map(_is_label_material, cats)) and all(
                any(k in c.lower() for k in MP3D_LABEL_MAP) for c in cats):
            return "mp3d"
    return None


READERS = {"scannet": read_scannet, "hm3d": read_hm3d, "replica": read_replica}


def read_scan(path: Path, fmt: str) -> RawScan:
    if fmt not in FORMATS:
        raise ValueError(f"unknown scan format {fmt!r}; formats: {', '.join(FORMATS)}")
    if not path.is_file():
        raise FileNotFoundError(f"no scan file at {path}")
    if path.stat().st_size == 0:
        raise ValueError(f"scan file {path} is empty")
    if fmt == "mp3d":
        return read_mp3d_glb(path) if path.suffix.lower() in (".glb", ".gltf") \
            else read_mp3d_ply(path)
    return READERS[fmt](path)
