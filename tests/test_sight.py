"""What the context's views saw between source and receiver (models.sight), on the tiny
dataset's generated apartments, checked against the mesh itself."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from activerir.models.sight import horizon_scan, segment_sight
from activerir.scenes.scene import Scene


def _blocked(scene: Scene, src: np.ndarray, rcv: np.ndarray, z: float = 1.5) -> np.ndarray:
    """True where the mesh cuts the straight segment from source to receiver at ear height."""
    o = np.column_stack([src, np.full(len(src), z)])
    e = np.column_stack([rcv[:, :2], np.full(len(src), z)])
    length = np.linalg.norm(e - o, axis=1)
    ok = length > 1e-6
    dirs = (e - o)[ok] / length[ok, None]
    locs, idx, _ = scene.mesh.ray.intersects_location(o[ok], dirs, multiple_hits=False)
    out = np.zeros(len(src), dtype=bool)
    rows = np.flatnonzero(ok)
    for loc, i in zip(locs, idx, strict=True):
        r = rows[i]
        out[r] |= np.linalg.norm(loc - o[r]) < length[r] - 1e-3
    return out


def _sight(d, idx: np.ndarray, src: np.ndarray, rcv: np.ndarray) -> np.ndarray:
    pose = torch.as_tensor(d.echo_poses[idx], dtype=torch.float32)[None]
    depth = torch.as_tensor(d.depth.reshape(-1, *d.depth.shape[2:])[idx].astype(np.float32))
    return segment_sight(pose, horizon_scan(depth, 10.0)[None],
                         torch.ones(1, len(idx), dtype=torch.bool),
                         torch.as_tensor(src, dtype=torch.float32)[None],
                         torch.as_tensor(rcv, dtype=torch.float32)[None])[0].numpy()


@pytest.fixture(scope="module")
def flat(tiny_root, tiny_data):
    d = tiny_data["train"][0]
    return d, Scene.load(tiny_root / "tiny" / "scenes" / d.scene_id)


def test_walls_seen_by_the_views_mark_the_blocked_segments(flat) -> None:
    d, scene = flat
    src, rcv = np.concatenate([d.eval_src, d.pool_src]), np.concatenate([d.eval_rcv, d.pool_rcv])
    blocked = _blocked(scene, src, rcv)
    assert 0.1 < blocked.mean() < 0.9  # the flat has walls between some nodes, not all
    f = _sight(d, np.arange(len(d.echo_poses)), src, rcv)  # every view as context
    crossed = f[:, 2] > 0.5
    assert crossed[blocked].mean() > 0.9, crossed[blocked].mean()
    assert crossed[~blocked].mean() < 0.2, crossed[~blocked].mean()
    # a clear segment is seen free along its length once every view is in
    assert f[~blocked & ~crossed, 0].mean() > 0.9


def test_fewer_views_see_less(flat) -> None:
    d, _ = flat
    rng = np.random.default_rng(0)
    seen = []
    for n in (1, 4, len(d.echo_poses)):
        idx = rng.choice(len(d.echo_poses), n, replace=False)
        seen.append(1.0 - _sight(d, idx, d.eval_src, d.eval_rcv)[:, 1].mean())
    assert seen[0] < seen[1] < seen[2] and seen[2] > 0.95, seen


def test_padding_views_are_ignored_and_misses_read_as_far() -> None:
    depth = torch.zeros(1, 2, 8, 8)  # nothing within range: misses
    scan = horizon_scan(depth, 10.0)
    assert torch.allclose(scan, torch.full((1, 2, 8), 10.0))
    pose = torch.tensor([[[0.0, 0.0, 0.0], [50.0, 50.0, 0.0]]])
    src, rcv = torch.tensor([[[1.0, 0.0]]]), torch.tensor([[[3.0, 0.0, 0.0]]])
    f = segment_sight(pose, scan, torch.tensor([[True, False]]), src, rcv)
    assert f[0, 0].tolist() == [1.0, 0.0, 0.0, 0.0]  # seen free by the real view, nothing crosses
    f = segment_sight(pose, scan, torch.tensor([[False, True]]), src, rcv)
    assert f[0, 0, 1] == 1.0  # the only view that saw the segment is padding: unseen
