"""A scan file made into a :class:`~activerir.scenes.scene.Scene`: the format's reader, the
category map, the up axis, the floor put at z = 0, the leak measured (and closed on request).

The scene is canonical: coincident vertices merged, vertices in coordinate order, faces
sorted, materials in name order. So the same flat stored in any of the four formats (or
y-up instead of z-up) imports to the same arrays and digest, and renders the same RIRs.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from activerir.scenes.materials import LABELS, get_material, label_index
from activerir.scenes.scans.categories import lookup
from activerir.scenes.scans.formats import FORMATS, RawScan, detect_format, read_scan
from activerir.scenes.scene import Scene

#: Categories that match neither the user's map nor the shipped one get this (a warning names
#: them): an object of unknown kind, taken as a hard piece of furniture.
UNMAPPED = "table.wood"


@dataclass(frozen=True)
class ScanOptions:
    """How to import a scan (the command line's --format, --up, --label-map, --close)."""

    format: str | None = None  # scannet, mp3d, hm3d or replica; None: recognised from the files
    up: str | None = None  # y or z; None: detected from the floor's normals
    label_map: str | None = None  # JSON file, category substring -> "label.material"
    close: bool = False  # close an open scan (ceiling at the wall tops, holes capped)
    close_height: float | None = None  # the ceiling height for close (default: wall tops)

    def __post_init__(self) -> None:
        if self.format is not None and self.format not in FORMATS:
            raise ValueError(f"--format {self.format!r}: expected one of {', '.join(FORMATS)}")
        if self.up is not None and self.up not in ("y", "z"):
            raise ValueError(f"--up {self.up!r}: expected y or z")
        if self.close_height is not None and not (np.isfinite(self.close_height)
                                                  and self.close_height > 0):
            raise ValueError(f"--close-height {self.close_height}: expected a height in metres")

    def given(self) -> bool:
        return self != ScanOptions()

    def as_dict(self) -> dict[str, Any]:
        return {k: v for k, v in self.__dict__.items() if v not in (None, False)}


def canonical_scene(name: str, vertices: np.ndarray, faces: np.ndarray, labels: np.ndarray,
                    materials: np.ndarray, names: list[str], meta: dict[str, Any]) -> Scene:
    """A Scene whose arrays depend only on the geometry, not on the file's order (see the
    module docstring); degenerate triangles are dropped."""
    verts, inv = np.unique(np.round(np.asarray(vertices, np.float64), 6) + 0.0, axis=0,
                           return_inverse=True)
    f = inv.ravel()[np.asarray(faces, np.int64)]
    ok = (f[:, 0] != f[:, 1]) & (f[:, 1] != f[:, 2]) & (f[:, 0] != f[:, 2])
    f, labels, materials = f[ok], np.asarray(labels)[ok], np.asarray(materials)[ok]
    # rotate each triangle to start at its smallest index (the winding is kept)
    shift = np.argmin(f, axis=1)
    f = np.take_along_axis(f, (shift[:, None] + np.arange(3)) % 3, axis=1)
    order_names = sorted(set(np.asarray(names)[np.unique(materials)].tolist()))
    mat = np.array([order_names.index(n) if n in order_names else -1 for n in names],
                   np.int64)
    m = mat[materials] if len(materials) else materials
    order = np.lexsort((f[:, 2], f[:, 1], f[:, 0], m, labels))
    return Scene(name=name, vertices=verts, faces=f[order], face_label=labels[order],
                 face_material=m[order], materials=tuple(order_names), kind="imported", seed=-1,
                 ceiling_height=float(verts[:, 2].max() - verts[:, 2].min()), meta=meta)


def _mapped(raw: RawScan, path: Path, user: dict[str, str] | None
            ) -> tuple[np.ndarray, np.ndarray, list[str], dict[str, str], list[str]]:
    """Per-face label and material indices from the categories."""
    specs, unmapped = {}, []
    for cat in raw.categories:
        spec = lookup(cat, user)
        if spec is None:
            unmapped.append(cat)
            spec = UNMAPPED
        specs[cat] = spec
    if unmapped:
        warnings.warn(f"scan {path}: categories {unmapped[:10]} match no key of the label map; "
                      f"taken as {UNMAPPED} (map them with --label-map)", UserWarning,
                      stacklevel=3)
    names: list[str] = []
    lab_of, mat_of = [], []
    for cat in raw.categories:
        lab, mat = specs[cat].split(".", 1)
        label_index(lab)
        get_material(mat)
        if mat not in names:
            names.append(mat)
        lab_of.append(label_index(lab))
        mat_of.append(names.index(mat))
    return (np.asarray(lab_of, np.int16)[raw.face_category],
            np.asarray(mat_of, np.int16)[raw.face_category], names, specs, unmapped)


def detect_up(path: Path, vertices: np.ndarray, faces: np.ndarray, floor: np.ndarray) -> str:
    """``"y"`` or ``"z"``: the axis the floor faces' normals point along (area-weighted)."""
    tri = vertices[faces[floor]]
    n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    weight = np.abs(n).sum(0)
    axis = int(np.argmax(weight))
    if axis == 0 or weight.max() <= 0:
        raise ValueError(f"scan {path}: its floor faces point along x, not y or z; rotate the "
                         "mesh so that up is +y or +z (or give --up)")
    up = "yz"[axis - 1]
    if n[:, axis].sum() < 0 and np.median(tri[:, :, axis]) > np.median(vertices[:, axis]):
        raise ValueError(f"scan {path}: its floor faces down -{up} and lies above the rest of "
                         f"the mesh: the file is upside down; flip it, then import it")
    return up


def import_scan(path: str | Path, options: ScanOptions = ScanOptions(), *,
                name: str | None = None) -> Scene:
    """Read a ScanNet, Matterport3D, HM3D or Replica scan (see the README, "Your own scans").

    Raises:
        FileNotFoundError: the file or a side file it needs is missing.
        ValueError: an unreadable file, labels that do not match the mesh, class ids the
            dataset does not have, no floor, or an up axis that cannot be found; each message
            names the file and what is wrong.
    """
    from activerir.scenes.resolve import load_label_map
    from activerir.scenes.scans.openness import close_scene, measure_openness

    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"no scan file at {path}")
    if path.stat().st_size == 0:
        raise ValueError(f"scan file {path} is empty")
    fmt = options.format or detect_format(path)
    if fmt is None:
        raise ValueError(f"{path}: not a scan format activerir recognises ({', '.join(FORMATS)}"
                         "; see the README, \"Your own scans\"); give --format, or import it "
                         "as a plain mesh")
    raw = read_scan(path, fmt)
    user = load_label_map(options.label_map) if options.label_map else None
    labels, mats, names, specs, unmapped = _mapped(raw, path, user)
    floor = labels == label_index("floor")
    if not floor.any():
        found = ", ".join(sorted(set(raw.categories[i] for i in np.unique(raw.face_category))))
        raise ValueError(f"scan {path} has no floor: no face's category maps to the floor label "
                         f"(categories: {found}); map the floor's category with --label-map")
    up = options.up or detect_up(path, raw.vertices, raw.faces, floor)
    v = raw.vertices
    if up == "y":  # +y up: rotate +90 degrees about x, (x, y, z) -> (x, -z, y)
        v = np.column_stack([v[:, 0], -v[:, 2], v[:, 1]])
    tri = v[raw.faces[floor]]
    area = 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
    z = tri[:, :, 2].mean(1)
    order = np.argsort(z)
    level = float(z[order][np.searchsorted(np.cumsum(area[order]), 0.5 * area.sum())])
    v = v - np.array([0.0, 0.0, level])
    meta = {"source": str(path), "format": fmt, "files": list(raw.files), "up": up,
            "floor_shift_m": round(-level, 6), "label_map": specs,
            "unmapped_categories": unmapped, "import": options.as_dict(),
            "labels_found": sorted({LABELS[i] for i in np.unique(labels)})}
    scene = canonical_scene(name or path.name.split(".")[0], v, raw.faces, labels, mats, names,
                            meta)
    scene.meta["openness"] = measure_openness(scene).as_dict()
    if options.close:
        scene = close_scene(scene, options.close_height)
    return scene
