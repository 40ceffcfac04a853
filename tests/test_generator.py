"""The procedural scene generator and the splits: determinism, the layout's ranges, labels and
materials, windows, the navigation grid it promises, and bad input."""

from __future__ import annotations

import hashlib
import json
from collections import Counter

import numpy as np
import pytest
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components

from activerir.scenes.generator import ROOM_CHARACTERS, generate_scene
from activerir.scenes.materials import LABEL_MATERIALS, LABELS, label_index
from activerir.scenes.navgrid import HEADING_STEPS, build_navgrid
from activerir.scenes.splits import DEFAULT_SIZES, SPLITS, split_specs
from activerir.vision.camera import CameraConfig, RGBDCamera

SEEDS = range(20)
FURNITURE = ("sofa", "bed", "table", "cabinet", "shelf", "counter", "bathtub", "curtain", "rug",
             "window", "door")


@pytest.fixture(scope="module")
def scenes():
    """The default scenes of 20 seeds (about 1 s to make)."""
    return [generate_scene(s) for s in SEEDS]


def _inside(scene, x: float, y: float) -> bool:
    return any(r[0] < x < r[2] and r[1] < y < r[3] for room in scene.rooms for r in room.rects)


# ---------------------------------------------------------------------------- determinism
def test_same_seed_same_scene_grid_and_images_other_seed_differs() -> None:
    a, b = generate_scene(12), generate_scene(12)
    for field in ("vertices", "faces", "face_label", "face_material"):
        np.testing.assert_array_equal(getattr(a, field), getattr(b, field))
    assert a.materials == b.materials and a.meta == b.meta and a.rooms == b.rooms
    assert a.furniture == b.furniture and a.digest() == b.digest()
    ga, gb = build_navgrid(a), build_navgrid(b)
    np.testing.assert_array_equal(ga.nodes, gb.nodes)
    np.testing.assert_array_equal(ga.neighbors, gb.neighbors)
    poses = np.column_stack([ga.nodes[:: max(1, ga.num_nodes // 4)][:4],
                             np.arange(4)[: min(4, ga.num_nodes)] * np.pi / 2])
    rgb_a, depth_a = RGBDCamera(a, CameraConfig(size=32)).render_batch(poses)
    rgb_b, depth_b = RGBDCamera(b, CameraConfig(size=32)).render_batch(poses)
    np.testing.assert_array_equal(rgb_a, rgb_b)
    np.testing.assert_array_equal(depth_a, depth_b)
    assert rgb_a.std() > 5 and (depth_a > 0).mean() > 0.9  # real pictures, not blanks
    others = {generate_scene(s).digest() for s in (13, 14, 15)}
    assert a.digest() not in others and len(others) == 3
    # and with explicit arguments
    c = generate_scene(12, kind="office", area=(60.0, 90.0))
    assert c.digest() == generate_scene(12, kind="office", area=(60.0, 90.0)).digest()
    assert c.digest() != a.digest()


#: (seed, arguments) -> fingerprint of every array, name, room, box and metadata field, taken
#: from the generator before it was split into layout, walls, furnishing and room_acoustics
#: (issue 13). The built dataset's scene hash holds only GENERATOR_VERSION, so a change here
#: without a version bump would silently disagree with the scenes already built.
PINNED = [
    (0, {}, "778000fa7ba2c0ee"), (1, {}, "246debf8a570c7eb"), (2, {}, "b2f070f988c50805"),
    (5, {}, "3ff6ccf9618d20c5"), (7, {"kind": "apartment"}, "bb82ee72a33dd80d"),
    (8, {"kind": "house"}, "0924fa523bf5f839"), (9, {"kind": "office"}, "c9c01a85472490a5"),
    (12, {"kind": "office", "area": (60.0, 90.0)}, "cb8dc25817bd6cbd"),
    (3, {"kind": "house", "room_acoustics": False}, "69bc233d39abc6ef"),
    (21, {"kind": "apartment", "area": (20.0, 30.0)}, "6954c03f39d63c5d"),
    (33, {"kind": "house", "area": (250.0, 300.0)}, "fadea68ee2dd6473"),
]


def _fingerprint(s) -> str:
    """Everything a scene holds, bit for bit (``Scene.digest`` rounds vertices and skips meta)."""
    h = hashlib.sha256()
    for a in (s.vertices, s.faces, s.face_label, s.face_material):
        h.update(str(a.dtype).encode())
        h.update(np.ascontiguousarray(a).tobytes())
    h.update(repr((s.name, s.kind, s.seed, s.ceiling_height, s.materials, s.rooms,
                   s.furniture)).encode())
    h.update(json.dumps(s.meta, sort_keys=True).encode())
    return h.hexdigest()[:16]


@pytest.mark.parametrize(("seed", "kwargs", "expected"), PINNED)
def test_generator_output_is_pinned_bit_for_bit(seed: int, kwargs: dict, expected: str) -> None:
    """Refactoring the generator must not change a scene; change GENERATOR_VERSION if it must."""
    assert _fingerprint(generate_scene(seed, **kwargs)) == expected


# ---------------------------------------------------------------------------- layout ranges
def test_room_count_floor_area_and_ceilings_in_range(scenes) -> None:
    rooms = [s.meta["num_rooms"] for s in scenes]
    assert all(3 <= n <= 12 for n in rooms), rooms
    assert len(set(rooms)) >= 4  # not one size fits all
    for s in scenes:
        assert len(s.rooms) == s.meta["num_rooms"]
        assert 40.0 <= s.floor_area <= 300.0, (s.name, s.floor_area)
        # the mesh's floor faces and the layout agree
        assert s.floor_area == pytest.approx(sum(r.area for r in s.rooms), rel=1e-9)
        assert 2.4 <= s.ceiling_height <= 3.5
        ceiling = s.vertices[s.faces[s.face_label == label_index("ceiling")]][..., 2]
        np.testing.assert_allclose(ceiling, s.ceiling_height)
    assert {s.kind for s in scenes} == {"apartment", "house", "office"}
    kinds = Counter(r.kind for s in scenes for r in s.rooms)
    for kind in ("living", "kitchen", "bedroom", "bathroom", "office", "hallway"):
        assert kinds[kind] > 0, kinds
    assert {s.meta["layout"] for s in scenes} >= {"straight", "l_shaped", "winding"}


def test_doorways_are_09_to_14_m_wide_and_21_m_high(scenes) -> None:
    doors = [d for s in scenes for d in s.meta["doorways"] if d["kind"] == "door"]
    assert len(doors) > 50
    widths = np.array([d["width"] for d in doors])
    assert widths.min() >= 0.9 - 1e-9 and widths.max() <= 1.4 + 1e-9
    assert widths.max() - widths.min() > 0.3  # drawn from the range, not one value
    assert all(d["height"] == pytest.approx(2.1) for d in doors)
    # open connections exist too, and every doorway joins two rooms
    assert any(d["kind"] == "opening" for s in scenes for d in s.meta["doorways"])
    for s in scenes:
        for d in s.meta["doorways"]:
            lo, hi = d["rooms"]
            assert 0 <= lo < len(s.rooms) and 0 <= hi < len(s.rooms) and lo != hi


# ---------------------------------------------------------------------------- labels, materials
def test_every_face_has_a_label_and_a_plausible_material(scenes) -> None:
    seen: set[str] = set()
    for s in scenes:
        assert len(s.face_label) == len(s.face_material) == len(s.faces)
        labels = np.array(LABELS)[s.face_label]
        mats = np.array(s.materials)[s.face_material]
        for lab, mat in set(zip(labels.tolist(), mats.tolist(), strict=True)):
            surfaces = ("floor", "wall", "ceiling")
            by_room = {m for c in ROOM_CHARACTERS.values() for m in c[surfaces.index(lab)]} \
                if lab in surfaces else set()
            assert mat in set(LABEL_MATERIALS[lab]) | by_room, (s.name, lab, mat)
        for lab in ("floor", "wall", "ceiling"):
            assert (labels == lab).any(), (s.name, lab)
        assert len(set(labels.tolist()) & set(FURNITURE)) >= 6, s.name
        seen |= set(labels.tolist())
    assert seen >= set(FURNITURE)


def test_windows_are_glass_on_outer_walls(scenes) -> None:
    for s in scenes:
        win = s.face_label == label_index("window")
        assert win.any() and len(s.meta["windows"]) > 0, s.name
        assert {s.materials[m] for m in s.face_material[win]} == {"glass"}
        for w in s.meta["windows"]:
            # a step through the wall either way: inside a room on one side, outdoors on the
            # other (the footprint can be L-shaped, so its bounding box would not do)
            cx, cy = w["center"]
            sides = [(cx + d, cy) if w["normal"] == "x" else (cx, cy + d) for d in (-0.3, 0.3)]
            assert sorted(_inside(s, *p) for p in sides) == [False, True], (s.name, w)
            assert 0.0 < w["sill"] < w["head"] < s.ceiling_height


def test_materials_vary_between_scenes(scenes) -> None:
    per_label = {lab: {s.meta["materials"]["label"].get(lab) for s in scenes}
                 for lab in ("ceiling", "sofa", "table", "rug")}
    floors = {m for s in scenes for m in s.meta["materials"]["room_floor"]}
    walls = {m for s in scenes for m in s.meta["materials"]["room_wall"]}
    assert len(floors) >= 4 and len(walls) >= 4, (floors, walls)
    assert len(per_label["ceiling"]) >= 3
    assert len({tuple(s.materials) for s in scenes}) == len(scenes)
    # the mean absorption of the surfaces differs: scenes sound different
    from activerir.scenes.materials import get_material

    mean_abs = [np.mean([get_material(s.materials[m]).mean_absorption
                         for m in s.face_material]) for s in scenes]
    assert max(mean_abs) > 1.5 * min(mean_abs)


# ---------------------------------------------------------------------------- navigation
@pytest.mark.parametrize("seed", [0, 2, 4, 8, 14, 16])
def test_navgrid_is_one_4_connected_component_reaching_every_room(seed: int) -> None:
    scene = generate_scene(seed)
    g = build_navgrid(scene)
    assert g.num_nodes >= 0.4 * scene.floor_area  # most of the 1 m lattice is free
    src, k = np.nonzero(g.neighbors >= 0)
    dst = g.neighbors[src, k]
    # edges join 4-neighbours, one metre apart, and come in both directions
    np.testing.assert_array_equal(g.ij[dst] - g.ij[src], HEADING_STEPS[k])
    np.testing.assert_array_equal(g.neighbors[dst, (k + 2) % 4], src)
    adj = coo_matrix((np.ones(len(src)), (src, dst)), shape=(g.num_nodes,) * 2)
    assert connected_components(adj, directed=False)[0] == 1
    assert np.isfinite(g.geodesic).all()
    for room in scene.rooms:
        assert any(any(r[0] < x < r[2] and r[1] < y < r[3] for r in room.rects)
                   for x, y in g.nodes), (scene.name, room.kind)


# ---------------------------------------------------------------------------- splits
def test_splits_have_disjoint_seeds_default_sizes_and_stable_prefixes() -> None:
    """Names are unique across splits, tiny ones too: the scene files of a profile share one
    folder (regression: every split's first tiny scene was ``tiny-000-apartment``, so the
    train split's scene file was overwritten by the test split's)."""
    specs = {sp: split_specs(sp) for sp in SPLITS}
    assert {sp: len(v) for sp, v in specs.items()} == DEFAULT_SIZES == {
        "train": 56, "val": 10, "test": 12}
    seeds = [{s.seed for s in v} for v in specs.values()]
    assert sum(map(len, seeds)) == 78 and len(set.union(*seeds)) == 78
    names = [s.name for v in specs.values() for s in v]
    assert len(set(names)) == 78
    assert split_specs("train", 5) == specs["train"][:5]
    tiny = split_specs("test", tiny=True)
    assert tiny[0].name == "tiny-test-000-apartment"
    tiny_names = [s.name for sp in SPLITS for s in split_specs(sp, tiny=True)]
    assert len(set(tiny_names)) == len(tiny_names) == 78
    assert {s.seed for s in tiny} <= seeds[2]  # tiny test scenes stay in the test range


def test_every_split_holds_large_scenes_that_are_large() -> None:
    for sp in SPLITS:
        large = [s for s in split_specs(sp) if s.area[0] >= 150.0]
        assert len(large) >= 2, sp
        for spec in large[:3]:
            scene = generate_scene(spec.seed, kind=spec.kind, area=spec.area, name=spec.name)
            assert 150.0 <= scene.floor_area <= 300.0, (spec, scene.floor_area)
            assert scene.name == spec.name


def test_explicit_kind_and_area_are_honoured() -> None:
    for kind in ("apartment", "house", "office"):
        s = generate_scene(3, kind=kind, area=(60.0, 80.0))
        assert s.kind == kind and 60.0 <= s.floor_area <= 80.0 and s.name == f"{kind}-3"
    assert generate_scene(3, name="mine").name == "mine"


# ---------------------------------------------------------------------------- bad input
@pytest.mark.parametrize(("kwargs", "match"), [
    ({"seed": -1}, "non-negative integer, got -1"),
    ({"seed": 1.5}, "non-negative integer"),
    ({"seed": True}, "non-negative integer"),
    ({"seed": 1, "kind": "castle"}, "unknown scene kind 'castle'.*apartment"),
    ({"seed": 1, "area": (5.0, 50.0)}, "area range"),
    ({"seed": 1, "area": (120.0, 60.0)}, "min <= max"),
    ({"seed": 1, "area": (np.nan, 60.0)}, "area range"),
    ({"seed": 1, "area": (50.0, 400.0)}, "300"),
    ({"seed": 1, "area": "big"}, "pair of floor areas"),
])
def test_bad_generator_input_names_the_value(kwargs: dict, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        generate_scene(**kwargs)


def test_bad_split_input_names_the_value() -> None:
    with pytest.raises(ValueError, match="unknown split 'dev'.*train"):
        split_specs("dev")
    for n in (0, -3, 10_001, 2.0):
        with pytest.raises(ValueError, match="num_scenes"):
            split_specs("train", n)  # type: ignore[arg-type]


def test_rooms_of_one_home_differ_acoustically(scenes) -> None:
    """Each room draws a character (soft, medium, hard) and its floor, wall and ceiling from it:
    wet rooms are hard, and a home mixes absorbing and reflective rooms (a scene-wide ceiling
    made every room sound alike, so a sample in one room told nothing about another)."""
    from activerir.scenes.materials import get_material

    mixed = 0
    for s in scenes:
        m = s.meta["materials"]
        chars = m["room_character"]
        assert len(chars) == len(s.rooms) == len(m["room_ceiling"]) == len(m["room_floor"])
        for room, c, ceil, floor in zip(s.rooms, chars, m["room_ceiling"], m["room_floor"],
                                        strict=True):
            assert ceil in ROOM_CHARACTERS[c][2] and floor in ROOM_CHARACTERS[c][0]
            if room.kind == "bathroom":
                assert c == "hard"
        absorb = [get_material(f).mean_absorption + get_material(c).mean_absorption
                  for f, c in zip(m["room_floor"], m["room_ceiling"], strict=True)]
        mixed += max(absorb) > 4 * min(absorb)
    assert mixed >= len(scenes) // 2, mixed


def test_room_acoustics_off_keeps_the_layout_and_one_ceiling() -> None:
    a = generate_scene(5, kind="apartment")
    b = generate_scene(5, kind="apartment", room_acoustics=False)
    assert [r.rects for r in a.rooms] == [r.rects for r in b.rooms]
    assert a.furniture == b.furniture
    assert len(set(b.meta["materials"]["room_ceiling"])) == 1
