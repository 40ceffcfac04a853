"""The committed renderer (FS-RIR with its level corrector) on constructed cases: what a
physically sensible acoustic model must do, read off its predictions on the tiny test scene.

Each case compares predictions of one model on one context, so nothing here is random; the
margins are what the committed weights give, written beside each assertion.
"""

from __future__ import annotations

import numpy as np
import pytest

from activerir.data.acoustic_model import Context, Queries
from activerir.data.contexts import context_from_indices, echo_mags
from activerir.evaluation.bands import in_sight
from activerir.models.acoustic import acoustic_model_from_spec
from activerir.models.level import LevelCorrectedModel, default_level


@pytest.fixture(scope="module")
def setup(tiny_data, tiny_root):
    if default_level() is None:
        pytest.skip("this checkout has no committed level corrector")
    from activerir.scenes.scene import Scene

    d = tiny_data["test"][0]
    model = acoustic_model_from_spec("default", d.spec_profile)
    assert isinstance(model, LevelCorrectedModel)
    n = d.num_nodes * 4
    ctx = context_from_indices(d, np.arange(0, n, max(1, n // 20))[:20], echo_mags(d))
    scene = Scene.load(tiny_root / "tiny" / "scenes" / f"{d.scene_id}.npz")
    return d, model, ctx, scene


def _early(mag: np.ndarray) -> np.ndarray:
    return mag[..., :2].sum(axis=(1, 2, 3))  # (K,) the first 15.5 ms


def test_a_longer_decay_in_the_echoes_lengthens_the_predicted_tail(setup) -> None:
    d, model, ctx, _ = setup
    q = Queries(d.eval_src, d.eval_rcv)
    t = np.arange(ctx.echo_mag.shape[-1])
    slower = np.exp(0.04 * np.clip(t - 4, 0, None)).astype(np.float32)  # +0.35 dB a frame
    live = Context(ctx.poses, ctx.echo_mag * slower, ctx.rgb, ctx.depth)
    a, b = model.predict(ctx, q), model.predict(live, q)
    tail_a = a[..., 16:].sum(axis=(1, 2, 3)) / a[..., 4:8].sum(axis=(1, 2, 3))
    tail_b = b[..., 16:].sum(axis=(1, 2, 3)) / b[..., 4:8].sum(axis=(1, 2, 3))
    # the tail against the early field rises: a median of 1.97 with the committed weights
    # (level-cpu v1: 1.77; the FS-RIR alone: 1.26, so the level corrector reads the echoes'
    # decay)
    assert np.median(tail_b / tail_a) > 1.2


def test_a_query_behind_a_wall_loses_its_direct_path(setup) -> None:
    """Pairs at the same distance: those the scene's walls block get less of the first
    15.5 ms than those in sight."""
    d, model, ctx, scene = setup
    rng = np.random.default_rng(0)
    src = d.nodes[rng.integers(d.num_nodes, size=400)]
    rcv = d.nodes[rng.integers(d.num_nodes, size=400)]
    dist = np.linalg.norm(src - rcv, axis=1)
    keep = (dist > 1.5) & (dist < 4.5)
    src, rcv, dist = src[keep], rcv[keep], dist[keep]
    seen = in_sight(scene, src, rcv)
    assert seen.sum() >= 10 and (~seen).sum() >= 10
    pred = model.predict(ctx, Queries(src, np.column_stack([rcv, np.zeros(len(rcv))])))
    early = np.log(_early(pred))
    # compare within 1 m distance bins
    gaps = [early[seen & (abs(dist - c) < 0.5)].mean() - early[~seen & (abs(dist - c) < 0.5)].mean()
            for c in (2.0, 3.0, 4.0)
            if (seen & (abs(dist - c) < 0.5)).any() and (~seen & (abs(dist - c) < 0.5)).any()]
    # the committed weights: 3.8, 3.2 and 2.6 (log energy) at 2, 3 and 4 m (level-cpu v1:
    # 5.0, 4.0 and 3.0)
    assert gaps and min(gaps) > 1.0


def test_a_query_twice_as_far_arrives_weaker_and_later(setup) -> None:
    d, model, ctx, scene = setup
    # a source and receivers along one free line in sight of it
    best = None
    for s in d.nodes:
        for r in d.nodes:
            v = r - s
            dist = np.linalg.norm(v)
            if 1.0 <= dist <= 2.5:
                far = s + 2 * v
                near_far = np.array([r, far])
                if (np.abs(d.nodes[:, None] - far).max(-1) < 1e-6).any() and \
                        in_sight(scene, np.array([s, s]), near_far).all():
                    best = (s, r, far)
                    break
        if best:
            break
    assert best is not None
    s, r, far = best
    q = Queries(np.array([s, s]), np.column_stack([np.array([r, far]), [0.0, 0.0]]))
    pred = model.predict(ctx, q)
    energy = pred[..., :8].sum(axis=(1, 2))  # (2, 8) the first 62 ms by frame
    assert energy[1].sum() < energy[0].sum()  # weaker
    centroid = (energy * np.arange(8)).sum(1) / energy.sum(1)
    assert centroid[1] > centroid[0]  # later
