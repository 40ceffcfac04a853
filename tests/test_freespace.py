"""Routes through the space the views saw free (activerir.models.freespace), on constructed
rooms rendered by the real ray caster."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from activerir.models.freespace import (
    RES_M,
    UNSEEN_COST,
    floor_grid,
    route_features,
    route_lengths,
)
from activerir.models.sight import horizon_scan
from activerir.scenes.scene import Scene, shoebox, with_box
from activerir.vision.camera import CameraConfig, RGBDCamera

#: an 8 x 4 m room; the wall splits it at x = 4 and leaves a 1 m door at y > 3
ROOM = shoebox((8.0, 4.0, 3.0))
SPLIT = with_box(ROOM, (3.9, 0.0, 0.0), (4.1, 3.0, 3.0))
#: views from both halves, looking along the room and at the wall
POSES = np.array([[1.0, 1.0, 0.0], [1.0, 3.0, 0.0], [1.0, 2.0, 0.5], [7.0, 1.0, np.pi],
                  [7.0, 3.0, np.pi], [7.0, 2.0, np.pi - 0.5], [3.0, 3.5, 0.0]])


def _scan(scene: Scene, poses: np.ndarray) -> np.ndarray:
    depth = RGBDCamera(scene, CameraConfig(size=64)).depth_batch(poses)
    return horizon_scan(torch.as_tensor(depth, dtype=torch.float32), 10.0).numpy()


@pytest.mark.parametrize("res", [RES_M, 0.4])
def test_a_seen_wall_sends_the_route_through_the_door(res) -> None:
    """On the default grid and on a coarser one (faster, the same door found)."""
    src, rcv = np.array([[2.0, 1.0]]), np.array([[6.0, 1.0]])
    split = route_lengths(POSES, _scan(SPLIT, POSES), src, rcv, res)[0]
    open_room = route_lengths(POSES, _scan(ROOM, POSES), src, rcv, res)[0]
    # through the door at (4, 3.5): about 2 x sqrt(2^2 + 2.5^2) = 6.4 m, not the 4 m straight
    assert 6.0 < split < 8.5
    assert 4.0 <= open_room < 4.6  # seen free, the straight line (give or take the grid)
    feats = route_features(POSES, _scan(SPLIT, POSES), src, rcv, res)
    assert feats.shape == (1, 3) and feats[0, 2] == 1.0  # a detour
    assert route_features(POSES, _scan(ROOM, POSES), src, rcv, res)[0, 2] == 0.0


def test_unseen_space_costs_more_and_no_route_is_shorter_than_the_straight_line() -> None:
    rng = np.random.default_rng(0)
    src, rcv = rng.uniform([0.5, 0.5], [7.5, 3.5], (40, 2)), rng.uniform([0.5, 0.5], [7.5, 3.5],
                                                                          (40, 2))
    straight = np.linalg.norm(src - rcv, axis=1)
    none = route_lengths(np.zeros((0, 3)), np.zeros((0, 64)), src, rcv)
    # nothing seen: every cell costs UNSEEN_COST a metre, the path follows the straight line
    # up to the 8-neighbour grid's detour (at most 8 %) and a cell at each end
    assert np.all(none >= straight)
    assert np.all(none <= UNSEEN_COST * (1.083 * straight + 2 * RES_M) + 1e-6)
    seen = route_lengths(POSES, _scan(ROOM, POSES), src, rcv)
    assert np.all(seen >= straight) and seen.mean() < none.mean()  # seen free space is cheaper
    # the way back is as long (the search starts from whichever end repeats more)
    scan = _scan(SPLIT, POSES)
    one_src = np.repeat(src[:1], len(rcv), axis=0)
    np.testing.assert_allclose(route_lengths(POSES, scan, one_src, rcv),
                               route_lengths(POSES, scan, rcv, one_src))


def test_floor_grid_is_free_along_a_ray_and_a_wall_where_it_stops() -> None:
    pose = np.array([[1.0, 2.0, 0.0]])  # facing +x, towards the wall at x = 3.9
    state = floor_grid(pose, _scan(SPLIT, pose), np.array([0.0, 0.0]), (32, 16))
    j = int(2.0 / RES_M)
    row = state[:, j]
    assert row[int(1.5 / RES_M)] == 1 and row[int(3.4 / RES_M)] == 1  # free up to the wall
    assert row[int(3.9 / RES_M)] == 2  # the wall's face
    assert np.all(row[int(4.2 / RES_M):] == 0)  # behind it: unseen
    assert np.all(state[: int(0.9 / RES_M)] == 0)  # behind the camera: unseen


@pytest.mark.parametrize("bad", [np.zeros((3, 2)), np.zeros((2, 64))])
def test_route_inputs_of_the_wrong_shape_are_refused(bad) -> None:
    with pytest.raises(ValueError, match="one horizon row per pose"):
        route_lengths(POSES, bad, np.zeros((1, 2)), np.ones((1, 2)))
    with pytest.raises(ValueError, match="matching"):
        route_lengths(POSES, _scan(ROOM, POSES), np.zeros((2, 2)), np.ones((1, 2)))


@pytest.mark.parametrize("res", [0.0, -0.25, 2.0, float("nan")])
def test_a_route_grid_cell_out_of_range_is_refused(res) -> None:
    with pytest.raises(ValueError, match="grid cell"):
        route_lengths(POSES, _scan(ROOM, POSES), np.zeros((1, 2)), np.ones((1, 2)), res)
