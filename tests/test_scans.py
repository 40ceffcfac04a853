"""Issue 22: a user's own scans (ScanNet, Matterport3D, HM3D, Replica) and scans with holes.

The tests write one small two-room flat (``scan_flat.py``: a doorway, a front door, a table, a
window) in every format themselves and import each. The importer makes the scene canonical, so
the same flat gives the same arrays in every format; comparisons are on deterministic
quantities (digests, navigation nodes, the first render of a newly made engine context, which
repeats its draws), never on Monte-Carlo luck.
"""

from __future__ import annotations

import json
import warnings
from pathlib import Path

import numpy as np
import pytest
from scan_flat import (
    CATEGORIES,
    EXPECTED,
    NYU40_ID,
    ROOM_A,
    ROOM_B,
    WRITERS,
    write_hm3d,
    write_replica,
    write_scannet,
)

from activerir.acoustics.engine import AcousticSimulator, EngineConfig
from activerir.acoustics.metrics import rt60
from activerir.cli import main
from activerir.scenes.materials import LABELS
from activerir.scenes.navgrid import scene_navgrid
from activerir.scenes.resolve import resolve_scene
from activerir.scenes.scans.importer import ScanOptions, import_scan
from activerir.scenes.scans.ply import read_ply, write_ply
from activerir.scenes.scene import Scene

ENGINE = EngineConfig(indirect_rays=300, length=8000, threads=1)
SRC, RCV = np.array([ROOM_A]), np.array([[*ROOM_B, 0.0]])


def first_render(scene: Scene, cfg: EngineConfig = ENGINE) -> np.ndarray:
    """The first render of a new engine context: the same draws for the same scene."""
    with AcousticSimulator(scene, cfg) as sim:
        return sim.render(SRC, RCV)[0]


def _flat(tmp: Path, writer: str, **variant) -> Path:
    folder = tmp / writer
    folder.mkdir(parents=True, exist_ok=True)
    return WRITERS[writer](folder, **variant)


@pytest.fixture(scope="module")
def flats(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    tmp = tmp_path_factory.mktemp("scans")
    return {name: _flat(tmp, name) for name in WRITERS}


@pytest.fixture(scope="module")
def scenes(flats: dict[str, Path]) -> dict[str, Scene]:
    return {name: import_scan(path) for name, path in flats.items()}


def test_every_format_imports_the_flat_with_its_labels_and_materials(
        scenes: dict[str, Scene]) -> None:
    for name, scene in scenes.items():
        assert scene.meta["format"] == name.split("-")[0]
        got = {f"{LABELS[lab]}.{scene.materials[mat]}"
               for lab, mat in zip(scene.face_label, scene.face_material, strict=True)}
        assert got == set(EXPECTED.values()), name
        assert scene.meta["up"] == ("y" if name in ("mp3d-glb", "hm3d") else "z"), name
        assert scene.bounds[0, 2] == 0.0 and scene.bounds[1, 2] == pytest.approx(2.5)
        assert scene.meta["openness"]["closed"] and scene.meta["openness"]["escape_fraction"] == 0
        assert scene.floor_area == pytest.approx(7.1 * 3.0)


def test_the_same_flat_in_every_format_is_the_same_scene_graph_and_rir(
        scenes: dict[str, Scene]) -> None:
    """Same digest (arrays), so the same navigation graph and the same first render."""
    digests = {name: s.digest() for name, s in scenes.items()}
    assert len(set(digests.values())) == 1, digests
    grids = {name: scene_navgrid(scenes[name]) for name in ("scannet", "hm3d")}
    assert grids["scannet"].num_nodes >= 10
    np.testing.assert_array_equal(grids["scannet"].nodes, grids["hm3d"].nodes)
    np.testing.assert_array_equal(grids["scannet"].neighbors, grids["hm3d"].neighbors)
    rirs = [first_render(scenes[name]) for name in ("scannet", "replica", "mp3d-glb")]
    assert np.abs(rirs[0]).max() > 0
    for other in rirs[1:]:
        np.testing.assert_array_equal(rirs[0], other)


def test_y_up_and_ascii_scannet_files_import_to_the_z_up_scene(
        tmp_path: Path, scenes: dict[str, Scene]) -> None:
    (tmp_path / "y").mkdir()
    (tmp_path / "a").mkdir()
    y_up = import_scan(write_scannet(tmp_path / "y", y_up=True))
    assert y_up.meta["up"] == "y"
    assert y_up.digest() == scenes["scannet"].digest()
    ascii_ply = write_scannet(tmp_path / "a", binary=False)
    assert b"format ascii" in ascii_ply.read_bytes()[:80]
    assert import_scan(ascii_ply).digest() == scenes["scannet"].digest()
    # --up given instead of detected: the same scene
    forced = import_scan(write_scannet(tmp_path / "y", y_up=True), ScanOptions(up="y"))
    assert forced.digest() == y_up.digest()


def test_regression_from_mesh_y_up_kept_the_winding_and_turned_floors_down(
        tmp_path: Path) -> None:
    """``Scene.from_mesh(up_axis="y")`` flipped every triangle after rotating +y to +z, but
    that rotation is no mirror: a floor facing +y ended up facing down, against the rule that
    normals point into the free space."""
    obj = tmp_path / "floor.obj"
    obj.write_text("v 0 0 0\nv 0 0 1\nv 1 0 0\nusemtl floor.carpet\nf 1 2 3\n")  # normal +y
    scene = Scene.from_mesh(obj, up_axis="y")
    np.testing.assert_allclose(scene.mesh.face_normals[0], [0.0, 0.0, 1.0], atol=1e-12)


def test_scannet_face_takes_the_majority_label_of_its_vertices(tmp_path: Path) -> None:
    v = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0], [0, 0, 1], [1, 0, 1]], np.float32)
    props = {"x": v[:, 0], "y": v[:, 1], "z": v[:, 2]}
    faces = {"vertex_indices": np.array([[0, 1, 2], [0, 2, 3], [0, 4, 5]], np.int32)}
    write_ply(tmp_path / "s_vh_clean_2.ply", props, faces)
    label = np.array([1, 2, 2, 2, 1, 1], np.uint16)  # face 0: wall, floor, floor -> floor
    write_ply(tmp_path / "s_vh_clean_2.labels.ply", props | {"label": label}, faces)
    from activerir.scenes.scans.formats import read_scannet

    raw = read_scannet(tmp_path / "s_vh_clean_2.ply")
    assert [raw.categories[c] for c in raw.face_category] == ["floor", "floor", "wall"]


def test_label_map_overrides_the_shipped_map(flats: dict[str, Path], tmp_path: Path) -> None:
    labels = tmp_path / "labels.json"
    labels.write_text(json.dumps({"floor": "floor.wood_floor", "wall": "wall.brick"}))
    scene = resolve_scene(str(flats["replica"]), label_map=labels)
    names = set(scene.face_material_names())
    assert {"wood_floor", "brick", "glass", "wood"} <= names and "carpet" not in names


# ---------------------------------------------------------------------------- open scans
@pytest.fixture(scope="module")
def open_top(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return _flat(tmp_path_factory.mktemp("open"), "scannet", ceiling=False)


def test_open_topped_flat_is_refused_with_its_leak_and_the_option(open_top: Path,
                                                                   tmp_path: Path) -> None:
    scene = import_scan(open_top)
    op = scene.meta["openness"]
    assert not op["closed"] and op["escape_fraction"] > 0.1
    assert op["open_floor_m2"] == op["floor_m2"] > 15
    out = tmp_path / "x.wav"
    with pytest.raises(SystemExit) as info:
        main(["rir", "--scene", str(open_top), f"--source={ROOM_A[0]},{ROOM_A[1]}",
              f"--receiver={ROOM_B[0]},{ROOM_B[1]},0", "--out", str(out)])
    msg = str(info.value.code)
    assert msg.startswith("activerir rir: error: scan ") and "\n" not in msg
    assert f"{op['escape_fraction']:.1%} of rays cast from ear height" in msg
    assert "--close" in msg and not out.exists()
    with pytest.raises(ValueError, match="is not closed"):
        AcousticSimulator(scene, ENGINE)


def test_closed_open_topped_flat_renders_with_the_closed_flats_rt60(
        open_top: Path, scenes: dict[str, Scene], tmp_path: Path) -> None:
    with pytest.warns(UserWarning, match=r"a ceiling of 21\.3 m² added at 2\.50 m"):
        closed = import_scan(open_top, ScanOptions(close=True))
    assert closed.meta["openness"]["closed"]
    assert closed.meta["closed_by"]["ceiling_m2"] == pytest.approx(21.3)
    cfg = EngineConfig(indirect_rays=500, length=16000, threads=1)
    ref = rt60(first_render(scenes["scannet"], cfg)).mean()
    got = rt60(first_render(closed, cfg)).mean()
    assert ref > 0.1
    assert abs(got - ref) / ref < 0.2, (got, ref)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)
        assert main(["rir", "--scene", str(open_top), "--close", f"--source={ROOM_A[0]},"
                     f"{ROOM_A[1]}", f"--receiver={ROOM_B[0]},{ROOM_B[1]},0", "--out",
                     str(tmp_path / "x.wav"), "--rays", "100", "--seconds", "0.25"]) == 0
    assert (tmp_path / "x.wav").stat().st_size > 1000


def test_walls_ending_at_1_2_m_are_named_below_the_ear_height(tmp_path: Path) -> None:
    low = _flat(tmp_path, "scannet", ceiling=False, top=1.2)
    with pytest.raises(SystemExit) as info:
        main(["rir", "--scene", str(low), f"--source={ROOM_A[0]},{ROOM_A[1]}",
              f"--receiver={ROOM_B[0]},{ROOM_B[1]},0", "--out", str(tmp_path / "x.wav")])
    msg = str(info.value.code)
    assert "walls end below the ear height 1.5 m: wall at x 0.00..7.10 m" in msg
    assert "top 1.20 m" in msg and "--close --close-height 2.5" in msg
    with pytest.raises(ValueError, match=r"top of its walls \(1\.20 m\).*--close-height"):
        import_scan(low, ScanOptions(close=True))
    with pytest.warns(UserWarning, match=r"wall\(s\) raised"):
        closed = import_scan(low, ScanOptions(close=True, close_height=2.5))
    assert closed.meta["openness"]["closed"] and closed.meta["closed_by"]["walls_raised"] >= 3
    assert closed.bounds[1, 2] == pytest.approx(2.5)


def test_a_window_hole_is_capped_and_reported(tmp_path: Path) -> None:
    holed = import_scan(_flat(tmp_path, "replica", window=False))
    assert not holed.meta["openness"]["closed"]
    with pytest.warns(UserWarning, match=r"1 hole\(s\) capped \(1\.20 m²\)"):
        capped = import_scan(holed.meta["source"], ScanOptions(close=True))
    assert capped.meta["openness"]["escape_fraction"] == 0.0


def test_show_scene_reports_what_a_scan_is_missing(open_top: Path, tmp_path: Path,
                                                   capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["show-scene", str(open_top), "--views", "1",
                 "--out", str(tmp_path / "s.png")]) == 0
    out, err = capsys.readouterr()
    report = json.loads(out.strip().splitlines()[-1])
    assert report["openness"]["open_floor_m2"] > 15 and not report["openness"]["closed"]
    assert "is not closed" in err and (tmp_path / "s.png").exists()


# ---------------------------------------------------------------------------- bad input
def _one_line(args: list[str]) -> str:
    with pytest.raises(SystemExit) as info:
        main(args)
    msg = str(info.value.code)
    assert msg.startswith("activerir ") and "\n" not in msg
    return msg


def test_bad_scan_files_are_one_line_errors_naming_the_file(tmp_path: Path) -> None:
    out = tmp_path / "x.wav"
    rir = ["--source=3,2.4", "--receiver=6,1.8,0", "--out", str(out)]
    # a labels file of another scan (fewer vertices)
    bad = tmp_path / "count"
    bad.mkdir()
    mesh = write_scannet(bad)
    labels = mesh.with_name(mesh.stem + ".labels.ply")
    ply = read_ply(labels)
    keep = {k: v[:-4] for k, v in ply["vertex"].items()}
    write_ply(labels, keep, {"vertex_indices": ply["face"]["vertex_indices"][:-2]})
    msg = _one_line(["rir", "--scene", str(mesh), *rir])
    assert str(labels) in msg and "vertices but the mesh" in msg
    # a class id NYU40 does not have
    ply["vertex"]["label"][:4] = 57
    write_ply(labels, ply["vertex"], ply["face"])
    msg = _one_line(["show-scene", str(mesh), "--out", str(tmp_path / "s.png")])
    assert "unknown NYU40 class ids 57 (4x)" in msg and str(labels) in msg
    # an object the Replica table does not list, a colour the HM3D table does not list
    (tmp_path / "rep").mkdir()
    rep = write_replica(tmp_path / "rep")
    info = rep.parent / "habitat" / "info_semantic.json"
    table = json.loads(info.read_text())
    table["objects"] = table["objects"][1:]
    info.write_text(json.dumps(table))
    assert "unknown object ids 100" in _one_line(["rir", "--scene", str(rep), *rir])
    (tmp_path / "hm").mkdir()
    hm = write_hm3d(tmp_path / "hm")
    txt = hm.with_name("flat.semantic.txt")
    txt.write_text("\n".join(txt.read_text().splitlines()[:-1]) + "\n")
    assert "unknown object colours" in _one_line(["rir", "--scene", str(hm), *rir])
    # a mesh without a floor: every floor vertex relabelled as wall
    (tmp_path / "nofloor").mkdir()
    nf = write_scannet(tmp_path / "nofloor")
    nfl = nf.with_name(nf.stem + ".labels.ply")
    ply = read_ply(nfl)
    ply["vertex"]["label"][ply["vertex"]["label"] == NYU40_ID["floor"]] = NYU40_ID["wall"]
    write_ply(nfl, ply["vertex"], ply["face"])
    msg = _one_line(["rir", "--scene", str(nf), *rir])
    assert f"scan {nf} has no floor" in msg and "--label-map" in msg
    # empty files
    empty = tmp_path / "empty_vh_clean_2.ply"
    empty.write_bytes(b"")
    assert f"scan file {empty} is empty" in _one_line(["rir", "--scene", str(empty), "--format",
                                                        "scannet", *rir])
    (tmp_path / "e.semantic.glb").write_bytes(b"")
    assert "is empty" in _one_line(["rir", "--scene", str(tmp_path / "e.semantic.glb"), *rir])
    cut = tmp_path / "cut_vh_clean_2.labels.ply"
    cut.write_bytes(labels.read_bytes()[:400])
    assert "ends before its" in _one_line(["rir", "--scene", str(cut), "--format", "scannet",
                                           *rir])
    assert not out.exists()  # nothing half-written
    assert sorted(CATEGORIES) == sorted(EXPECTED)
