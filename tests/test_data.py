"""The dataset builder: content, determinism, resume, stale and corrupt files, shards."""

from __future__ import annotations

import shutil
from dataclasses import replace

import numpy as np
import pytest

from activerir.acoustics.spectrogram import stft_mag
from activerir.data.build import BuildConfig, build_split, is_current, load_split, split_dir
from activerir.data.profiles import get_data_profile
from activerir.evaluation.renderer_eval import noise_floor
from activerir.io import StaleFileError
from activerir.scenes.splits import split_specs


def test_tiny_dataset_content(tiny_data):
    prof = get_data_profile("tiny")
    for split, scenes in tiny_data.items():
        assert len(scenes) == prof.scenes_in(split)
        for d in scenes:
            n = d.num_nodes
            assert d.rgb.shape == (n, 4, prof.image_size, prof.image_size, 3)
            assert d.depth.shape == (n, 4, prof.image_size, prof.image_size)
            assert d.echo.shape == (n, 4, 2, d.profile.raw_length)
            assert d.eval_wave.shape == (prof.num_eval_queries, 2, d.profile.raw_length)
            assert d.pool_wave.shape[0] == prof.num_pool_queries
            # every query sits on a navigation node; headings are multiples of 90 degrees
            for xy in np.concatenate([d.eval_src, d.eval_rcv[:, :2], d.pool_src]):
                d.node_at(xy)
            assert np.allclose(np.mod(d.eval_rcv[:, 2], np.pi / 2), 0)
            # the second render differs (Monte-Carlo) but only a little. The old bound, about
            # 0.5, held for any value (issue 13). The tiny scenes' floors measure 0.011-0.022
            # (100 rays; 0.007-0.011 in an earlier build), 0.59-0.61 of the render's mean
            # magnitude; a second render of other queries (a build bug) gives 0.90-0.99 of it
            nf = d.meta["noise_floor_stft_l1"]
            assert 0.005 < nf < 0.04
            assert nf == pytest.approx(noise_floor(d), rel=1e-5)  # the stored renders' floor
            mag = stft_mag(d.eval_wave.astype(np.float32), d.spec_profile).mean().item()
            assert 0.5 < nf / mag < 0.7
            # neighbours are symmetric: ahead at k, back at k + 2
            a, k = np.nonzero(d.neighbors >= 0)
            assert (d.neighbors[d.neighbors[a, k], (k + 2) % 4] == a).all()
    ids = [d.scene_id for s in tiny_data.values() for d in s]
    assert len(set(ids)) == len(ids)  # splits are disjoint


def test_resume_skips_current_and_rebuilds_stale(tiny_root, tmp_path):
    root = tmp_path / "data"
    shutil.copytree(tiny_root / "tiny" / "test", root / "tiny" / "test")
    prof = get_data_profile("tiny")
    spec = split_specs("test", prof.scenes_in("test"), tiny=True)[0]
    path = split_dir(root, "tiny", "test") / f"{spec.name}.npz"
    mtime = path.stat().st_mtime_ns
    build_split(BuildConfig(split="test", profile="tiny", root=str(root), progress=False),
                log=lambda _m: None)
    assert path.stat().st_mtime_ns == mtime  # up to date: not rebuilt
    assert not is_current(path, spec, replace(prof, num_pool_queries=7))  # other config: stale
    path.write_bytes(path.read_bytes()[:1000])  # corrupt it
    assert not is_current(path, spec, prof)
    with pytest.raises(StaleFileError, match="build-data"):
        load_split("test", "tiny", root)
    build_split(BuildConfig(split="test", profile="tiny", root=str(root), progress=False),
                log=lambda _m: None)
    assert is_current(path, spec, prof)
    assert load_split("test", "tiny", root)[0].scene_id == spec.name


def test_missing_split_says_how_to_build(tmp_path):
    with pytest.raises(FileNotFoundError, match="activerir build-data --split val"):
        load_split("val", "tiny", tmp_path)


def test_shards_partition_the_split():
    specs = split_specs("train", 10)
    shards = [specs[r::3] for r in range(3)]
    assert sorted(s.name for sh in shards for s in sh) == sorted(s.name for s in specs)
    with pytest.raises(ValueError, match="shard"):
        build_split(BuildConfig(split="train", profile="tiny", shard=(3, 3)))


def test_bad_profile_and_split_names():
    with pytest.raises(KeyError, match="known: tiny"):
        get_data_profile("huge")
    with pytest.raises(ValueError, match="unknown split"):
        get_data_profile("tiny").scenes_in("holdout")


def test_a_mirrored_scene_is_the_mirror_images_views_and_mirrors_back(tiny_data, tiny_root):
    """SceneData.mirrored: its depth views are what the camera sees in the mirror-image mesh
    at the mirrored poses (the flip and the heading permutation agree with the ray caster),
    the route through the views is unchanged, and mirroring twice gives the scene back."""
    import dataclasses

    import torch

    from activerir.data.scene_data import SceneData
    from activerir.models.freespace import route_lengths
    from activerir.models.sight import horizon_scan
    from activerir.scenes.scene import Scene
    from activerir.vision.camera import CameraConfig, RGBDCamera

    d = tiny_data["val"][0]
    m = d.mirrored()
    back = m.mirrored()
    for name in SceneData.ARRAYS:  # headings to rounding
        assert np.allclose(getattr(back, name), getattr(d, name), rtol=0, atol=1e-9), name
    assert not np.array_equal(m.echo, d.echo) and not np.array_equal(m.nodes, d.nodes)
    # the camera in the mirror-image mesh (x negated, winding reversed) sees the mirrored views
    scene = Scene.load(tiny_root / "tiny" / "scenes" / f"{d.scene_id}.npz")
    v = scene.vertices.copy()
    v[:, 0] = -v[:, 0]
    cam = RGBDCamera(dataclasses.replace(scene, vertices=v, faces=scene.faces[:, ::-1].copy()),
                     CameraConfig(size=d.image_size))
    views = np.arange(0, d.num_nodes * 4, max(1, d.num_nodes * 4 // 12))
    depth = cam.depth_batch(m.echo_poses[views])
    want = m.depth.reshape(-1, *m.depth.shape[2:])[views].astype(np.float32)
    close = np.abs(depth - want) < 0.02 + 0.01 * want
    assert close.mean() > 0.99, close.mean()
    # a wrong flip or permutation is far off: the unflipped views of the same headings
    wrong = d.depth.reshape(-1, *d.depth.shape[2:])[views].astype(np.float32)
    assert (np.abs(depth - wrong) < 0.02 + 0.01 * wrong).mean() < 0.9
    # routes through what the views saw do not change under the mirror (to the grid's cell)
    idx = np.arange(0, d.num_nodes * 4, 3)

    def routes(s: SceneData) -> np.ndarray:
        scan = horizon_scan(torch.as_tensor(s.depth.reshape(-1, *s.depth.shape[2:])[idx],
                                            dtype=torch.float32), 10.0).numpy()
        return route_lengths(s.echo_poses[idx], scan, s.eval_src, s.eval_rcv)

    assert np.abs(routes(m) - routes(d)).max() < 0.75


def test_a_split_streams_scene_by_scene_and_a_missing_file_stops_it_first(tiny_root,
                                                                         tmp_path) -> None:
    """``iter_split`` (what fit-level reads its scenes with) gives the scenes of
    ``load_split`` one at a time; with one file missing it fails before loading any."""
    import shutil

    from activerir.data.build import iter_split, load_split, split_dir

    whole = load_split("train", "tiny", tiny_root)
    streamed = list(iter_split("train", "tiny", tiny_root))
    assert [d.scene_id for d in streamed] == [d.scene_id for d in whole] and len(whole) > 1
    np.testing.assert_array_equal(streamed[-1].pool_wave, whole[-1].pool_wave)
    src = split_dir(tiny_root, "tiny", "train")
    dst = split_dir(tmp_path, "tiny", "train")
    shutil.copytree(src, dst)
    last = sorted(dst.glob("*.npz"))[-1]
    last.unlink()
    it = iter_split("train", "tiny", tmp_path)
    with pytest.raises(FileNotFoundError, match=f"{last.name} is missing; run: activerir "
                                                "build-data"):
        next(it)
