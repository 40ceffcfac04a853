"""Turn what a user typed (a scene name, a saved scene, a mesh file) into a Scene."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path
from typing import TYPE_CHECKING

from activerir.scenes.scene import Scene

if TYPE_CHECKING:
    from activerir.scenes.scans.importer import ScanOptions

MESH_SUFFIXES = (".obj", ".ply", ".glb", ".gltf")


def known_scene_names(tiny: bool = False) -> list[str]:
    from activerir.scenes.splits import split_specs

    return [s.name for split in ("train", "val", "test") for s in split_specs(split, tiny=tiny)]


def load_label_map(path: str | Path) -> dict[str, str]:
    """A label map file: a JSON object, category substring -> ``"label.material"``.

    Raises:
        FileNotFoundError: no such file.
        ValueError: not such an object, or a label or material that does not exist (the
            message names the entry and the known labels or materials).
    """
    import json

    from activerir.scenes.materials import LABELS, MATERIALS

    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"no label map file at {path}")
    try:
        data = json.loads(path.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise ValueError(f"label map {path} is not valid JSON: {exc}") from exc
    example = '{"floor": "floor.wood_floor", "wall": "wall.plaster"}'
    if not isinstance(data, dict) or not data:
        raise ValueError(f"label map {path} must be a non-empty JSON object category substring "
                         f"-> \"label.material\", like {example}; got {type(data).__name__}")
    for key, spec in data.items():
        if not key or not isinstance(spec, str) or "." not in spec:
            raise ValueError(f"label map {path}: entry {key!r}: {spec!r} must be a non-empty "
                             f"category substring -> \"label.material\", like {example}")
        label, material = spec.split(".", 1)
        if label not in LABELS:
            raise ValueError(f"label map {path}: entry {key!r}: unknown label {label!r}; "
                             f"labels: {', '.join(LABELS)}")
        if material not in MATERIALS:
            raise ValueError(f"label map {path}: entry {key!r}: unknown material {material!r}; "
                             f"materials: {', '.join(sorted(MATERIALS))}")
    return data


def resolve_scene(ref: str, *, tiny: bool = False, label_map: str | Path | None = None,
                  scan: ScanOptions | None = None) -> Scene:
    """A Scene from a name (``train-0003``), a saved ``.npz`` scene, a scan (ScanNet,
    Matterport3D, HM3D, Replica: :func:`activerir.scenes.scans.importer.import_scan`) or
    another mesh file.

    Args:
        ref: what the user typed.
        tiny: names mean the tiny profile's scenes (``DataProfile.tiny_scenes``; the caller
            reads it off the profile, so this stage does not import the data stage).
        label_map: a label map file (see :func:`load_label_map`) for a mesh whose categories
            are neither ``label.material`` names nor Matterport3D categories; for a scan,
            it is consulted before the shipped map.
        scan: how to import a scan (format, up axis, closing); a file recognised as a scan
            is imported with the defaults when None.

    Raises:
        KeyError: an unknown scene name (the message lists the known ones).
        ValueError: a mesh that needs a label map (the message lists its categories), or a
            label map given for something that is not a mesh.
    """
    from activerir.scenes.scans.formats import detect_format
    from activerir.scenes.scans.importer import ScanOptions, import_scan

    path = Path(ref)
    is_mesh = path.suffix.lower() in MESH_SUFFIXES
    opts = scan or ScanOptions()
    if label_map is not None and not is_mesh:
        raise ValueError(f"--label-map applies to mesh files ({', '.join(MESH_SUFFIXES)}), "
                         f"not to {ref!r}")
    if opts.given() and not is_mesh:
        raise ValueError(f"--format, --up and --close apply to scan files, not to {ref!r}")
    if path.suffix == ".npz" or path.suffix == ".json":
        return Scene.load(path)
    if is_mesh:
        if not path.exists():
            raise FileNotFoundError(f"no mesh at {path}")
        fmt = opts.format or detect_format(path)
        if fmt is not None:
            if label_map is not None:
                opts = replace(opts, label_map=str(label_map))
            return import_scan(path, replace(opts, format=fmt))
        if opts.close or opts.format:
            raise ValueError(f"{path}: not a scan format activerir recognises (scannet, mp3d, "
                             "hm3d, replica); --close and --format apply to scans only")
        mapping = load_label_map(label_map) if label_map is not None else None
        return Scene.from_mesh(path, mapping, up_axis=opts.up or "z")
    from activerir.scenes.generator import generate_scene
    from activerir.scenes.splits import split_specs

    for split in ("train", "val", "test"):
        for spec in split_specs(split, tiny=tiny):
            if spec.name == ref:
                return generate_scene(spec.seed, kind=spec.kind, area=spec.area, name=spec.name)
    names = known_scene_names(tiny)
    which = "tiny" if tiny else "full-size"
    raise KeyError(f"unknown scene {ref!r} ({which} scenes); known: {names[0]} .. "
                   f"{names[-1]} ({', '.join(names[:6])}, ...), or a path to a .npz scene or "
                   f"a mesh ({', '.join(MESH_SUFFIXES)})")
