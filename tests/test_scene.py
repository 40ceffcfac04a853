"""The scene type: materials, save/load, export and import of meshes, and bad input."""

from __future__ import annotations

import numpy as np
import pytest

from activerir.scenes.materials import LABEL_MATERIALS, MATERIALS, get_material, label_index
from activerir.scenes.scene import Scene, shoebox


def test_materials_come_from_the_tables_and_are_plausible():
    # carpet absorbs far more at high frequencies than concrete; glass transmits
    assert get_material("carpet").absorption[-1] > 5 * get_material("concrete").absorption[-1]
    assert get_material("glass").transmission[0] > get_material("brick").transmission[0]
    for label, names in LABEL_MATERIALS.items():
        label_index(label)
        for n in names:
            assert n in MATERIALS


def test_unknown_material_and_label_name_the_known_ones():
    with pytest.raises(KeyError, match="known materials: .*carpet"):
        get_material("unobtainium")
    with pytest.raises(KeyError, match="known labels: floor"):
        label_index("spaceship")


def test_save_load_roundtrip_and_corruption(tmp_path):
    s = shoebox((4, 3, 2.5), floor="carpet", wall="brick")
    p = s.save(tmp_path / "room")
    t = Scene.load(p)
    assert t.digest() == s.digest() and t.materials == s.materials
    p.write_bytes(p.read_bytes()[:100])
    with pytest.raises(ValueError, match="corrupt"):
        Scene.load(p)


def test_export_import_identity(tmp_path):
    s = shoebox((5, 4, 3), floor="wood_floor", wall="plaster", ceiling="acoustic_tile")
    obj = s.export_mesh(tmp_path / "room.obj")
    t = Scene.from_mesh(obj)
    assert sorted(t.materials) == sorted(s.materials)
    assert np.isclose(t.floor_area, s.floor_area)
    names_s = sorted(zip(s.face_label.tolist(), s.face_material_names(), strict=True))
    names_t = sorted(zip(t.face_label.tolist(), t.face_material_names(), strict=True))
    assert names_s == names_t


def test_from_mesh_with_label_map_and_unmatched_category(tmp_path):
    obj = tmp_path / "scan.obj"
    obj.write_text("v 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nusemtl Floor_01\nf 1 2 3 4\n"
                   "v 0 0 2\nv 1 0 2\nv 1 1 2\nusemtl mystery\nf 5 6 7\n")
    with pytest.raises(KeyError, match="mystery"):
        Scene.from_mesh(obj, {"floor": "floor.carpet"})
    s = Scene.from_mesh(obj, {"floor": "floor.carpet"}, default="wall.gypsum")
    assert len(s.faces) == 3  # the quad was fanned into two triangles
    assert s.face_material_names().count("carpet") == 2
    with pytest.raises(KeyError, match="unobtainium"):
        Scene.from_mesh(obj, {"floor": "floor.unobtainium"}, default="wall.gypsum")


def test_bad_scene_arrays_are_rejected():
    s = shoebox((2, 2, 2))
    with pytest.raises(ValueError, match="non-finite"):
        Scene(name="bad", vertices=np.full_like(s.vertices, np.nan), faces=s.faces,
              face_label=s.face_label, face_material=s.face_material, materials=s.materials)
    with pytest.raises(ValueError, match="one label and one material"):
        Scene(name="bad", vertices=s.vertices, faces=s.faces, face_label=s.face_label[:3],
              face_material=s.face_material, materials=s.materials)
    with pytest.raises(KeyError, match="known materials"):
        Scene(name="bad", vertices=s.vertices, faces=s.faces, face_label=s.face_label,
              face_material=s.face_material, materials=("vibranium",) * 3)


def test_regression_missing_npz_is_reported_as_missing_npz(tmp_path):
    """``Scene.load`` read the .json sidecar first, so a scene whose .npz was missing was
    reported as a missing .json (issue 12). Each missing file is named now."""
    p = shoebox((3, 3, 2.5)).save(tmp_path / "room")
    p.unlink()
    with pytest.raises(FileNotFoundError, match=r"arrays file .*room\.npz is missing"):
        Scene.load(p)
    with pytest.raises(FileNotFoundError, match=r"room\.npz is missing"):
        Scene.load(tmp_path / "room.json")
    q = shoebox((3, 3, 2.5)).save(tmp_path / "other")
    q.with_suffix(".json").unlink()
    with pytest.raises(FileNotFoundError, match=r"sidecar file .*other\.json is missing"):
        Scene.load(q)
