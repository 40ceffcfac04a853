"""Turn what a user typed (a scene name, a saved scene, a mesh file) into a Scene."""

from __future__ import annotations

from pathlib import Path

from activerir.scenes.scene import Scene

MESH_SUFFIXES = (".obj", ".ply", ".glb", ".gltf")


def known_scene_names(tiny: bool = False) -> list[str]:
    from activerir.scenes.splits import split_specs

    return [s.name for split in ("train", "val", "test") for s in split_specs(split, tiny=tiny)]


def resolve_scene(ref: str, profile: str = "cpu") -> Scene:
    """A Scene from a name (``train-0003``), a saved ``.npz`` scene, or a mesh file.

    Raises:
        KeyError: an unknown scene name (the message lists the known ones).
    """
    path = Path(ref)
    if path.suffix == ".npz" or (path.suffix == ".json" and path.with_suffix(".npz").exists()):
        return Scene.load(path)
    if path.suffix.lower() in MESH_SUFFIXES:
        from activerir.scenes.scene import MP3D_LABEL_MAP

        try:
            return Scene.from_mesh(path)
        except (KeyError, ValueError):
            return Scene.from_mesh(path, MP3D_LABEL_MAP, default="wall.gypsum")
    from activerir.data.profiles import get_data_profile
    from activerir.scenes.generator import generate_scene
    from activerir.scenes.splits import split_specs

    tiny = get_data_profile(profile).tiny_scenes
    for split in ("train", "val", "test"):
        for spec in split_specs(split, tiny=tiny):
            if spec.name == ref:
                return generate_scene(spec.seed, kind=spec.kind, area=spec.area, name=spec.name)
    names = known_scene_names(tiny)
    raise KeyError(f"unknown scene {ref!r} (profile {profile}); known: {names[0]} .. "
                   f"{names[-1]} ({', '.join(names[:6])}, ...), or a path to a .npz scene or "
                   f"a mesh ({', '.join(MESH_SUFFIXES)})")
