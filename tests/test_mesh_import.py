"""Issue 12: a user's own mesh (the hand-built flat of ``flat_mesh.py``, not our generator).

Importing it needs a label map unless its categories are known ones; sources, receivers and
echo poses inside a solid object (a tall cabinet, a closet, a thick wall) are refused by the
Python API and by ``activerir rir``, naming the object; the free space (a door, above a bed)
and every navigation node of our generated scenes are accepted.
"""

from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np
import pytest
from flat_mesh import (
    FLAT_LABEL_MAP,
    FLOOR_AREA,
    FREE_BEDROOM,
    FREE_LIVING,
    IN_CABINET,
    IN_CLOSET,
    IN_DOOR,
    IN_OUTER_WALL,
    IN_WALL,
    ON_BED,
    build_flat_glb,
    write_label_map,
)

from activerir.acoustics.engine import AcousticSimulator, EngineConfig
from activerir.cli import main
from activerir.scenes.generator import generate_scene
from activerir.scenes.navgrid import build_navgrid
from activerir.scenes.resolve import load_label_map, resolve_scene
from activerir.scenes.scene import Scene, shoebox
from activerir.scenes.solids import enclosing_faces
from activerir.scenes.splits import split_specs

INSIDE = [(IN_CABINET, "'Cabinet_tall' (cabinet.laminate)"), (IN_CLOSET, "'Closet' (cabinet.wood)"),
          (IN_WALL, "'Wall_partition_south' (wall.plaster)"),
          (IN_OUTER_WALL, "'Wall_south' (wall.plaster)")]
FREE = [FREE_LIVING, FREE_BEDROOM, IN_DOOR, ON_BED]


@pytest.fixture(scope="module")
def flat_files(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    """The flat as GLB and its label map as a JSON file."""
    folder = tmp_path_factory.mktemp("flat")
    return build_flat_glb(folder / "flat.glb"), write_label_map(folder / "labels.json")


@pytest.fixture(scope="module")
def flat(flat_files: tuple[Path, Path]) -> Scene:
    return Scene.from_mesh(flat_files[0], FLAT_LABEL_MAP)


def test_the_flat_imports_with_its_named_parts_and_label_map(flat: Scene) -> None:
    names = [name for name, _ in flat.meta["parts"]]
    assert {"Floor", "Ceiling", "Cabinet_tall", "Closet", "Bed_double", "Bed_guest",
            "Wall_door_lintel", "Wall_guest_door_lintel"} <= set(names)
    assert sum(n for _, n in flat.meta["parts"]) == len(flat.faces)
    assert set(flat.materials) == {"plaster", "wood_floor", "ceiling_plasterboard", "wood",
                                   "laminate", "upholstery"}
    assert flat.floor_area == pytest.approx(FLOOR_AREA)  # the two floor quads


def test_regression_mesh_without_label_map_is_refused_listing_categories(
        flat_files: tuple[Path, Path], tmp_path: Path) -> None:
    """``activerir rir --scene flat.glb`` silently fell back to the Matterport3D label map:
    the wood floor became carpet, the ceiling acoustic tile and the closet (no MP3D category)
    gypsum wall. Now a mesh whose categories are not known needs --label-map, and the error
    lists each category and what the Matterport3D map would have given it."""
    glb, labels = flat_files
    with pytest.raises(ValueError, match="label map") as info:
        Scene.from_mesh(glb)
    msg = str(info.value)
    assert "'Floor' -> floor.carpet" in msg and "'Closet' -> no match" in msg
    with pytest.raises(SystemExit, match=r"--label-map FILE.*'Cabinet_tall' -> cabinet\.wood"):
        main(["rir", "--scene", str(glb), "--source=2.5,1.5", "--receiver=6.5,3.5,0",
              "--out", str(tmp_path / "x.wav")])
    # the same file with the label map renders, and show-scene takes the map too
    assert main(["rir", "--scene", str(glb), "--label-map", str(labels), "--source=2.5,1.5",
                 "--receiver=6.5,3.5,0", "--out", str(tmp_path / "x.wav"), "--seconds",
                 "0.25", "--rays", "100"]) == 0
    assert (tmp_path / "x.wav").stat().st_size > 1000
    assert main(["show-scene", str(glb), "--label-map", str(labels), "--views", "1",
                 "--out", str(tmp_path / "flat.png")]) == 0


def test_known_categories_need_no_label_map(tmp_path: Path) -> None:
    """Our own export (label.material groups) and Matterport3D categories import as before."""
    room = shoebox((4, 3, 2.5), floor="wood_floor", wall="plaster")
    assert set(Scene.from_mesh(room.export_mesh(tmp_path / "room.obj")).materials) == \
        {"wood_floor", "plaster"}
    mp3d = tmp_path / "mp3d.obj"
    mp3d.write_text("v 0 0 0\nv 1 0 0\nv 1 1 0\nusemtl floor\nf 1 2 3\n"
                    "v 0 0 2\nv 1 0 2\nv 1 1 2\nusemtl wall_12\nf 4 5 6\n")
    assert Scene.from_mesh(mp3d).face_material_names() == ["carpet", "gypsum"]


@pytest.mark.parametrize(("content", "match"), [
    ("[1, 2]", "non-empty JSON object"),
    ("{not json", "not valid JSON"),
    ('{"wall": "plaster"}', "label.material"),
    ('{"wall": "partition.plaster"}', "unknown label 'partition'"),
    ('{"wall": "wall.unobtainium"}', "unknown material 'unobtainium'"),
])
def test_bad_label_map_files_are_named(tmp_path: Path, content: str, match: str) -> None:
    path = tmp_path / "labels.json"
    path.write_text(content)
    with pytest.raises(ValueError, match=match):
        load_label_map(path)


def test_label_map_for_a_non_mesh_or_unmatched_category_is_an_error(
        flat_files: tuple[Path, Path], tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="applies to mesh files"):
        resolve_scene("tiny-train-000-apartment", tiny=True, label_map=flat_files[1])
    partial = write_label_map(tmp_path / "partial.json", {"wall": "wall.plaster"})
    with pytest.raises(KeyError, match=r"\['Bed_guest', 'Bed_double', 'Closet', 'Cabinet_tall'"):
        resolve_scene(str(flat_files[0]), label_map=partial)


@pytest.mark.parametrize(("xy", "name"), INSIDE)
def test_regression_source_inside_a_closed_object_exits_1_naming_it(
        flat_files: tuple[Path, Path], tmp_path: Path, xy: tuple[float, float],
        name: str) -> None:
    """An ear inside a 2 m cabinet or a thick wall passed the CLI's free-space check (the
    downward ray found the floor, the object's top counted as something above) and rendered
    at -12 to -15 dB without a warning. Acceptance 3 of issue 12: exit status 1, the object
    named."""
    glb, labels = flat_files
    for args in ([f"--source={xy[0]},{xy[1]}", "--receiver=2.5,1.5,0"],
                 ["--source=2.5,1.5", f"--receiver={xy[0]},{xy[1]},90"]):
        with pytest.raises(SystemExit) as info:
            main(["rir", "--scene", str(glb), "--label-map", str(labels), *args,
                  "--out", str(tmp_path / "x.wav")])
        msg = str(info.value.code)
        assert msg.startswith("activerir rir: error:")  # SystemExit(str): exit status 1
        assert f"inside the object {name}" in msg
    assert not (tmp_path / "x.wav").exists()


@pytest.mark.parametrize(("xy", "name"), INSIDE)
def test_regression_api_refuses_points_inside_solids(flat: Scene, xy: tuple[float, float],
                                                     name: str) -> None:
    """``AcousticSimulator.render`` and ``echoes`` did not check at all (issue 12)."""
    sim = AcousticSimulator(flat, EngineConfig(indirect_rays=50, length=500))
    free = np.array([FREE_LIVING, FREE_BEDROOM])
    name = re.escape(name)
    with sim:
        with pytest.raises(ValueError, match=rf"source 1 .* is inside the object {name}"):
            sim.render(np.array([FREE_LIVING, xy]), np.column_stack([free, [0.0, 0.0]]))
        with pytest.raises(ValueError, match=rf"receiver 0 .* is inside the object {name}"):
            sim.render(free[:1], np.array([[*xy, 1.0]]))
        with pytest.raises(ValueError, match=rf"pose 2 .* is inside the object {name}"):
            sim.echoes(np.array([[*FREE_LIVING, 0.0], [*FREE_BEDROOM, 0.0], [*xy, 3.0]]))


def test_free_space_of_the_flat_renders(flat: Scene) -> None:
    """The door opening, the space above the bed and the rooms are free."""
    assert (enclosing_faces(flat, np.column_stack([FREE, np.full(len(FREE), 1.5)])) < 0).all()
    with AcousticSimulator(flat, EngineConfig(indirect_rays=100, length=2000)) as sim:
        pts = np.array(FREE)
        waves = sim.render(pts, np.column_stack([pts[::-1], np.zeros(len(pts))]))
        echoes = sim.echoes(np.column_stack([pts, np.zeros(len(pts))]))
    assert np.isfinite(waves).all() and (np.abs(waves).reshape(len(pts), -1).max(1) > 0).all()
    assert (np.abs(echoes).reshape(len(pts), -1).max(1) > 0).all()


def test_no_navigation_node_of_generated_scenes_is_inside_a_solid(tiny_data) -> None:
    """The check must not refuse what the dataset renders: every navigation node of tiny
    dataset scenes (their stored nodes), of a few generated apartments, houses and offices,
    and of a shoebox (one-sided walls with inward normals) is free at ear height."""
    scenes = [shoebox((5, 4, 3))]
    scenes += [generate_scene(s.seed, kind=s.kind, area=s.area, name=s.name)
               for s in split_specs("train", tiny=False)[:3]]
    grids = [(s, build_navgrid(s).nodes) for s in scenes]
    for data in tiny_data["train"][:6] + tiny_data["test"][:3]:
        grids.append((resolve_scene(data.scene_id, tiny=True), data.nodes))
    kinds = {s.kind for s, _ in grids}
    assert {"apartment", "house", "office", "shoebox"} <= kinds
    total = 0
    for scene, nodes in grids:
        faces = enclosing_faces(scene, np.column_stack([nodes, np.full(len(nodes), 1.5)]))
        assert (faces < 0).all(), (scene.name, nodes[faces >= 0])
        total += len(nodes)
    assert total > 300


def test_furniture_taller_than_the_ears_of_generated_scenes_is_solid() -> None:
    """The check sees generated furniture too (boxes with outward normals)."""
    scene = generate_scene(split_specs("train", tiny=False)[1].seed)
    tall = [b for b in scene.furniture if b.hi[2] > 1.7 and b.lo[2] < 1.3
            and min(b.hi[0] - b.lo[0], b.hi[1] - b.lo[1]) > 0.2]
    assert tall, "no tall furniture in the scene"
    centres = np.array([[0.5 * (b.lo[0] + b.hi[0]), 0.5 * (b.lo[1] + b.hi[1]), 1.5]
                        for b in tall])
    assert (enclosing_faces(scene, centres) >= 0).all()


def test_scene_save_keeps_the_part_names(flat: Scene, tmp_path: Path) -> None:
    loaded = Scene.load(flat.save(tmp_path / "flat"))
    assert loaded.meta["parts"] == json.loads(json.dumps(flat.meta["parts"]))
