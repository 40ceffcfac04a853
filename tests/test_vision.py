"""The RGB-D camera and the depth-to-map projection, on tiny scenes built here."""

from __future__ import annotations

import math

import numpy as np
import pytest

from activerir.scenes.materials import TEXTURES, get_material, label_index
from activerir.scenes.scene import Scene, box_faces, shoebox
from activerir.vision.camera import CameraConfig, RGBDCamera, pixel_directions
from activerir.vision.projection import (
    MapConfig,
    cell_centres,
    depth_to_points,
    project_cells,
)

ROOM = (6.0, 5.0, 2.5)


def with_boxes(room: Scene, boxes: list[tuple[tuple, tuple, str, str]]) -> Scene:
    """``room`` plus axis-aligned boxes (lo, hi, label, material)."""
    verts, faces = [room.vertices], [room.faces]
    labels, mats = [room.face_label], [room.face_material]
    names = list(room.materials)
    offset = len(room.vertices)
    for lo, hi, label, material in boxes:
        v, f = box_faces(np.array(lo, float), np.array(hi, float))
        if material not in names:
            names.append(material)
        verts.append(v)
        faces.append(f + offset)
        offset += len(v)
        labels.append(np.full(len(f), label_index(label), np.int16))
        mats.append(np.full(len(f), names.index(material), np.int16))
    return Scene(name=room.name + "+boxes", vertices=np.concatenate(verts),
                 faces=np.concatenate(faces), face_label=np.concatenate(labels),
                 face_material=np.concatenate(mats), materials=tuple(names), kind="shoebox",
                 ceiling_height=room.ceiling_height)


def unit(c: np.ndarray) -> np.ndarray:
    c = np.asarray(c, dtype=np.float64)
    return c / np.linalg.norm(c, axis=-1, keepdims=True)


@pytest.fixture(scope="module")
def room() -> Scene:
    return shoebox(ROOM, floor="linoleum", wall="gypsum", ceiling="ceiling_plasterboard")


# ---------------------------------------------------------------------- geometry
def test_wall_ahead_reads_its_distance_and_constant_z_depth(room: Scene) -> None:
    cam = RGBDCamera(room, CameraConfig(size=33))  # odd: one pixel on the optical axis
    for x, y, theta, dist in [(2.0, 2.5, 0.0, 4.0), (2.0, 1.0, math.pi / 2, 4.0),
                              (4.5, 2.0, math.pi, 4.5), (1.0, 3.2, -math.pi / 2, 3.2)]:
        _, depth = cam.render(x, y, theta)
        assert depth[16, 16] == pytest.approx(dist, abs=0.01)
        # Every pixel that sees the facing wall has the same z-depth (not slant range): those
        # whose ray meets the wall's plane inside the wall, 10 cm clear of its edges.
        right, up = pixel_directions(cam.config)
        c, s = math.cos(theta), math.sin(theta)
        px = x + dist * (c + right * s)
        py = y + dist * (s - right * c)
        pz = 1.5 + dist * up
        on_wall = ((px > 0.1) & (px < ROOM[0] - 0.1) | (abs(c) > 0.5)) \
            & ((py > 0.1) & (py < ROOM[1] - 0.1) | (abs(s) > 0.5)) & (pz > 0.1) & (pz < 2.4)
        assert on_wall.sum() > 100
        np.testing.assert_allclose(depth[on_wall], dist, atol=1e-3)


def first_hit_distance(o: np.ndarray, d: np.ndarray, room: tuple, boxes: list) -> np.ndarray:
    """Distance (M,) along unit rays (M, 3) from ``o`` inside a shoebox ``room`` holding solid
    boxes [(lo, hi)], by the slab method: an independent reference for the ray caster."""
    with np.errstate(divide="ignore", invalid="ignore"):
        inv = 1.0 / d
        exit_room = np.where(d > 0, (np.array(room) - o) * inv, -o * inv)
        best = np.nanmin(np.where(np.isfinite(exit_room), exit_room, np.inf), axis=1)
        for lo, hi in boxes:
            t0, t1 = (np.array(lo) - o) * inv, (np.array(hi) - o) * inv
            near = np.nanmax(np.minimum(t0, t1), axis=1)
            far = np.nanmin(np.maximum(t0, t1), axis=1)
            hits = (near <= far) & (near > 0)
            best = np.where(hits & (near < best), near, best)
    return best


def test_depth_matches_an_independent_ray_box_reference(room: Scene) -> None:
    boxes = [((3.0, 1.0, 0.0), (3.6, 1.8, 0.7)), ((1.5, 3.0, 0.5), (2.5, 4.2, 2.1))]
    scene = with_boxes(room, [(lo, hi, "table", "wood") for lo, hi in boxes])
    cam = RGBDCamera(scene, CameraConfig(size=40))
    right, up = pixel_directions(cam.config)
    for pose in [(1.2, 2.0, -0.4), (4.5, 4.0, 2.6), (0.4, 0.5, 0.9)]:
        _, depth = cam.render(*pose)
        c, s = math.cos(pose[2]), math.sin(pose[2])
        d = np.stack([c + right * s, s - right * c, up], axis=-1).reshape(-1, 3)
        norm = np.linalg.norm(d, axis=1)
        ref = first_hit_distance(np.array([pose[0], pose[1], 1.5]), d / norm[:, None], ROOM,
                                 boxes) / norm  # slant range -> z-depth
        np.testing.assert_allclose(depth.ravel(), ref, atol=1e-4)


def test_floor_below_ceiling_above_at_the_right_depths(room: Scene) -> None:
    cam = RGBDCamera(room)
    rgb, depth = cam.render(3.0, 2.5, 0.3)
    _, up = pixel_directions(cam.config)
    # Bottom rows see the floor 1.5 m below, top rows the ceiling 1.0 m above.
    np.testing.assert_allclose(depth[-1], 1.5 / -up[-1], rtol=1e-4)
    np.testing.assert_allclose(depth[0], 1.0 / up[0], rtol=1e-4)
    floor_hue = unit(get_material("linoleum").color)
    ceiling_hue = unit(get_material("ceiling_plasterboard").color)
    assert (unit(rgb[-8:]) @ floor_hue > 0.999).all()
    assert (unit(rgb[:8]) @ ceiling_hue > 0.999).all()
    assert (unit(rgb[-8:]) @ ceiling_hue < 0.99).all()


def test_box_on_the_left_appears_in_the_left_half(room: Scene) -> None:
    scene = with_boxes(room, [((2.5, 3.4, 0.0), (3.1, 4.0, 1.2), "cabinet", "wood")])
    cam = RGBDCamera(scene, CameraConfig(size=64))
    empty = RGBDCamera(room, cam.config)
    # The box is at +y of the agent: on its left facing +x, on its right facing -x, and
    # facing +y from beside it, on the left once the agent stands at larger x.
    for pose, left in [((1.5, 2.5, 0.0), True), ((4.5, 2.5, math.pi), False),
                       ((3.9, 2.0, math.pi / 2), True), ((1.8, 2.0, math.pi / 2), False)]:
        changed = np.abs(cam.render(*pose)[1] - empty.render(*pose)[1]) > 0.05
        assert changed.sum() > 50
        cols = np.nonzero(changed)[1]
        assert ((cols < 32) if left else (cols >= 32)).all(), f"{pose}: columns {cols.min()}.."


def test_far_wall_beyond_max_depth_reads_zero() -> None:
    hall = shoebox((30.0, 4.0, 2.5), floor="linoleum", wall="gypsum")
    cam = RGBDCamera(hall, CameraConfig(size=33, max_depth=10.0))
    rgb, depth = cam.render(1.0, 2.0, 0.0)
    assert depth[16, 16] == 0.0 and (rgb[16, 16] == 0).all()
    assert depth.max() <= 10.0
    assert 0 < depth[-1, 16] < 10.0  # the floor nearby is seen


# ---------------------------------------------------------------------- appearance
def test_centre_colour_has_the_wall_material_hue(room: Scene) -> None:
    hues = {}
    for wall in ("gypsum", "leather", "linoleum"):
        scene = shoebox(ROOM, floor="carpet", wall=wall)
        rgb, _ = RGBDCamera(scene, CameraConfig(size=33)).render(3.0, 2.5, 0.0)
        hues[wall] = unit(rgb[16, 16])
        assert hues[wall] @ unit(get_material(wall).color) > 0.999
    assert hues["gypsum"] @ hues["leather"] < 0.98
    assert hues["leather"] @ hues["linoleum"] < 0.98


@pytest.mark.parametrize("material", ["wood_panel", "acoustic_tile", "brick", "carpet",
                                      "concrete", "glass"])
def test_textures_tell_surfaces_apart(material: str) -> None:
    """A textured wall varies across the image far more than a plain one of the same view."""
    assert get_material(material).texture != "plain"

    def spread(wall: str) -> float:
        rgb, _ = RGBDCamera(shoebox(ROOM, wall=wall)).render(3.0, 2.5, 0.0)
        patch = rgb[52:76, 52:76].astype(np.float64).mean(-1)  # the facing wall, 3 m away
        return float(patch.std() / patch.mean())

    assert spread(material) > 4 * spread("gypsum")


def test_shading_darkens_oblique_and_distant_surfaces(room: Scene) -> None:
    cam = RGBDCamera(room, CameraConfig(size=33))
    rgb, _ = cam.render(3.0, 2.5, 0.0)
    near, _ = cam.render(5.0, 2.5, 0.0)
    assert near[16, 16].sum() > rgb[16, 16].sum()  # 1 m beats 3 m
    assert rgb[16, 16].sum() > rgb[16, 0].sum()  # head-on beats the oblique edge


def test_every_texture_has_a_material() -> None:
    from activerir.scenes.materials import MATERIALS

    assert {m.texture for m in MATERIALS.values()} == set(TEXTURES)


# ---------------------------------------------------------------------- batching, determinism
def test_render_batch_equals_render_and_is_deterministic(room: Scene) -> None:
    scene = with_boxes(room, [((3.5, 2.8, 0.0), (4.3, 3.6, 0.9), "sofa", "upholstery"),
                              ((5.9, 1.0, 0.8), (6.0, 2.2, 2.0), "window", "glass")])
    cam = RGBDCamera(scene, CameraConfig(size=48))
    rng = np.random.default_rng(3)
    poses = np.column_stack([rng.uniform(0.3, 5.7, 7), rng.uniform(0.3, 4.7, 7),
                             rng.uniform(-math.pi, math.pi, 7)])
    cam.max_rays_per_call = 3 * 48 * 48  # several chunks
    rgb, depth = cam.render_batch(poses)
    assert rgb.shape == (7, 48, 48, 3) and rgb.dtype == np.uint8
    assert depth.shape == (7, 48, 48) and depth.dtype == np.float32
    for i, pose in enumerate(poses):
        r, d = cam.render(*pose)
        np.testing.assert_array_equal(r, rgb[i])
        np.testing.assert_array_equal(d, depth[i])
    np.testing.assert_array_equal(cam.depth_batch(poses), depth)
    rgb2, depth2 = RGBDCamera(scene, CameraConfig(size=48)).render_batch(poses)
    np.testing.assert_array_equal(rgb2, rgb)
    np.testing.assert_array_equal(depth2, depth)


def test_bad_poses_and_configs_raise(room: Scene) -> None:
    cam = RGBDCamera(room, CameraConfig(size=8))
    with pytest.raises(ValueError, match="pose"):
        cam.render(float("nan"), 1.0, 0.0)
    with pytest.raises(ValueError, match="pose"):
        cam.render(1.0, 1.0, float("inf"))
    with pytest.raises(ValueError, match=r"x=7\.000.*outside"):
        cam.render(7.0, 1.0, 0.0)
    with pytest.raises(ValueError, match="outside"):
        cam.render_batch(np.array([[1.0, 1.0, 0.0], [1.0, -0.5, 0.0]]))
    with pytest.raises(ValueError, match="shape"):
        cam.render_batch(np.zeros((3, 2)))
    with pytest.raises(ValueError, match="height"):
        RGBDCamera(room, CameraConfig(height=3.0))
    for bad in ({"size": 0}, {"fov_deg": 180.0}, {"max_depth": -1.0}, {"ambient": 2.0}):
        with pytest.raises(ValueError, match=next(iter(bad))):
            CameraConfig(**bad)


# ---------------------------------------------------------------------- projection
SMALL = (4.0, 3.5, 2.5)


def test_points_lie_on_the_room_surfaces() -> None:
    scene = shoebox(SMALL)
    cam = RGBDCamera(scene)
    pose = (1.3, 1.1, 0.7)
    _, depth = cam.render(*pose)
    pts = depth_to_points(depth, pose, cam.config)
    assert len(pts) == depth.size  # a closed room: every ray hits
    to_plane = np.min(np.abs(np.column_stack([pts, pts - np.array(SMALL)])), axis=1)
    assert to_plane.max() < 1e-3


def test_shoebox_map_marks_walls_occupied_and_the_floor_free() -> None:
    scene = shoebox(SMALL)
    cam = RGBDCamera(scene)
    pose = (2.0, 1.75, 0.0)
    _, depth = cam.render(*pose)
    mc = MapConfig()
    occupied, free = project_cells(depth, pose, cam.config, mc)
    assert occupied.dtype == np.int64 and free.dtype == np.int64
    occ_xy, free_xy = cell_centres(occupied, mc), cell_centres(free, mc)
    # Occupied cells hug the walls: within a cell of x = 4, y = 0 or y = 3.5.
    wall_gap = np.min(np.abs(np.column_stack([occ_xy[:, 0] - SMALL[0], occ_xy[:, 1],
                                              occ_xy[:, 1] - SMALL[1]])), axis=1)
    assert wall_gap.max() < 0.1
    assert (occupied[:, 0] == 39).sum() >= 20  # the facing wall is found along its width
    # Free cells lie inside the room, and free and occupied never share a cell.
    assert (free_xy > 0).all() and (free_xy < SMALL[:2]).all()
    assert not set(map(tuple, free)) & set(map(tuple, occupied))
    # The visible floor: 1.5 m (bottom of the 90 deg view) to 2 m ahead, a wedge of ~1.75 m^2.
    assert 1.2 < len(free) * mc.cell**2 < 2.0
    # Nothing behind or beside the camera is marked.
    assert (free_xy[:, 0] > pose[0] + 1.4).all() and (occ_xy[:, 0] > pose[0] + 1.6).all()


def test_map_bands_low_box_free_tall_box_occupied_and_range_limit() -> None:
    scene = with_boxes(shoebox((8.0, 4.0, 2.5)),
                       [((2.6, 0.6, 0.0), (3.2, 1.6, 0.1), "rug", "heavy_carpet"),
                        ((2.6, 2.4, 0.0), (3.2, 3.4, 0.8), "cabinet", "wood")])
    cam = RGBDCamera(scene)
    pose = (0.5, 2.0, 0.0)
    _, depth = cam.render(*pose)
    occupied, free = project_cells(depth, pose, cam.config, MapConfig())
    occ_xy = cell_centres(occupied, MapConfig())
    on_cabinet = (occ_xy[:, 1] > 2.4) & (occ_xy[:, 1] < 3.4) & (np.abs(occ_xy[:, 0] - 2.6) < 0.1)
    assert on_cabinet.sum() >= 8  # the cabinet's front face
    rug = (occ_xy[:, 1] > 0.5) & (occ_xy[:, 1] < 1.7) & (occ_xy[:, 0] < 3.3)
    assert not rug.any()  # the 10 cm rug is floor
    free_xy = cell_centres(free, MapConfig())
    assert ((free_xy[:, 1] > 0.6) & (free_xy[:, 1] < 1.6) & (free_xy[:, 0] > 2.6)
            & (free_xy[:, 0] < 3.2)).sum() >= 10
    # The far wall (7.5 m) is beyond the 3 m map range; with a 10 m range it is found.
    assert not (occ_xy[:, 0] > 7.5).any()
    occupied_far, _ = project_cells(depth, pose, cam.config, MapConfig(max_range=10.0))
    assert (cell_centres(occupied_far, MapConfig())[:, 0] > 7.9).sum() >= 20


def test_map_origin_shifts_cell_indices() -> None:
    scene = shoebox(SMALL)
    cam = RGBDCamera(scene, CameraConfig(size=32))
    pose = (2.0, 1.75, 1.0)
    _, depth = cam.render(*pose)
    occ0, free0 = project_cells(depth, pose, cam.config, MapConfig())
    occ1, free1 = project_cells(depth, pose, cam.config, MapConfig(origin=(-1.0, 0.5)))
    np.testing.assert_array_equal(occ1, occ0 + [10, -5])
    np.testing.assert_array_equal(free1, free0 + [10, -5])


def test_projection_bad_input_raises() -> None:
    cfg = CameraConfig(size=8)
    good = np.ones((8, 8), np.float32)
    with pytest.raises(ValueError, match="shape"):
        depth_to_points(np.ones((9, 8)), (1.0, 1.0, 0.0), cfg)
    with pytest.raises(ValueError, match="non-finite"):
        depth_to_points(np.where(np.eye(8) > 0, np.nan, good), (1.0, 1.0, 0.0), cfg)
    with pytest.raises(ValueError, match="negative"):
        project_cells(-good, (1.0, 1.0, 0.0), cfg)
    with pytest.raises(ValueError, match="pose"):
        project_cells(good, (1.0, float("nan"), 0.0), cfg)
    with pytest.raises(ValueError, match="cell"):
        MapConfig(cell=0.0)
    with pytest.raises(ValueError, match="obstacle_min"):
        MapConfig(obstacle_min=1.6)
    assert depth_to_points(np.zeros((8, 8)), (1.0, 1.0, 0.0), cfg).shape == (0, 3)
    occ, free = project_cells(np.zeros((8, 8)), (1.0, 1.0, 0.0), cfg)
    assert occ.shape == (0, 2) and free.shape == (0, 2)


def test_bench_reports_batched_and_single_frame_rates() -> None:
    from activerir.vision.bench import bench_rgbd, furnished_shoebox

    scene = furnished_shoebox()
    out = bench_rgbd(scene, n_frames=6, size=16, batch=4, repeats=2)  # 2: past first-call costs
    assert out["n_frames"] == 6 and out["size"] == 16 and out["n_faces"] == len(scene.faces)
    for key in ("rgbd_fps", "rgbd_fps_single", "depth_fps"):
        assert out[key] > 0
    assert out["batch_over_single"] == pytest.approx(out["rgbd_fps"] / out["rgbd_fps_single"])
    # depth alone skips the colour pass: 2.6-6 times the RGB-D rate measured at this size
    # on 2 loaded cores (0.8-1.1 if the depth timing ran the RGB-D path)
    assert out["rgbd_over_depth"] == pytest.approx(out["rgbd_fps"] / out["depth_fps"])
    assert out["depth_fps"] > 1.5 * out["rgbd_fps"]
    with pytest.raises(ValueError, match="n_frames"):
        bench_rgbd(scene, n_frames=0)
