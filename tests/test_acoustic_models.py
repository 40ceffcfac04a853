"""The renderers through the environment's AcousticModel protocol, on the real tiny dataset:
FS-RIR from a checkpoint, NAF fitted on a context, the mean-echo baseline."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from activerir.data.acoustic_model import AcousticModel, Context, Queries
from activerir.data.contexts import context_from_indices, echo_mags, eval_queries
from activerir.models.acoustic import FSRIRModel, MeanEchoModel, NAFContextModel, scene_bounds
from activerir.models.checkpoint import save_checkpoint
from activerir.models.fsrir import FSRIR, FSRIRConfig


@pytest.fixture(scope="module")
def scene(tiny_data):
    d = tiny_data["test"][0]
    return d, echo_mags(d)


def _context(scene, idx) -> Context:
    d, mags = scene
    return context_from_indices(d, np.asarray(idx), mags)


@pytest.fixture(scope="module")
def checkpoint(tmp_path_factory, scene):
    torch.manual_seed(0)
    model = FSRIR(FSRIRConfig.preset_config("tiny", spec_profile=scene[0].spec_profile))
    path = tmp_path_factory.mktemp("ckpt") / "fsrir.pt"
    save_checkpoint(path, model)
    return path, model.eval()


def test_fsrir_checkpoint_through_the_protocol(scene, checkpoint) -> None:
    d, _ = scene
    path, model = checkpoint
    fs = FSRIRModel.load(path, spec_profile=d.spec_profile, bounds=scene_bounds(d))
    assert isinstance(fs, AcousticModel) and fs.spec_profile == d.spec_profile
    ctx, q = _context(scene, [3, 17, 40, 8, 61]), eval_queries(d)
    pred = fs.predict(ctx, q)
    assert pred.shape == (len(q), *d.profile.shape) and pred.dtype == np.float32
    assert np.isfinite(pred).all() and (pred > 0).all()
    assert np.allclose(pred, model.predict(ctx, q), rtol=1e-4, atol=1e-9)
    assert not torch.is_grad_enabled() or not fs.model.training


def test_fsrir_feature_cache_gives_the_uncached_predictions(scene, checkpoint) -> None:
    """A growing context reuses the encoded samples; any change to an earlier sample, or a new
    context, must not reuse stale features."""
    d, _ = scene
    path, model = checkpoint
    fs = FSRIRModel.load(path)
    q = Queries(d.eval_src[:6], d.eval_rcv[:6])
    order = [5, 30, 12, 70, 2, 44]
    for n in range(1, len(order) + 1):
        ctx = _context(scene, order[:n])
        assert np.allclose(fs.predict(ctx, q), model.predict(ctx, q), rtol=1e-4, atol=1e-9), n
    swapped = _context(scene, [5, 31, 12, 70, 2, 44])  # sample 1 differs, the rest are equal
    assert np.allclose(fs.predict(swapped, q), model.predict(swapped, q), rtol=1e-4, atol=1e-9)
    shorter = _context(scene, [5, 31])
    assert np.allclose(fs.predict(shorter, q), model.predict(shorter, q), rtol=1e-4, atol=1e-9)


def test_fsrir_cache_survives_buffers_refilled_in_place(scene, checkpoint) -> None:
    """A caller (an environment) may keep its samples in preallocated buffers and refill them
    for the next episode: contexts that are views of the same memory must not hit a stale
    cache."""
    d, _ = scene
    path, model = checkpoint
    fs = FSRIRModel.load(path)
    q = Queries(d.eval_src[:4], d.eval_rcv[:4])
    full = _context(scene, [5, 30, 12])
    buf = Context(full.poses.copy(), full.echo_mag.copy(), full.rgb.copy(), full.depth.copy())
    fs.predict(buf, q)
    other = _context(scene, [40, 2, 66])
    for name in ("poses", "echo_mag", "rgb", "depth"):
        getattr(buf, name)[:] = getattr(other, name)  # same arrays, new episode's samples
    assert np.allclose(fs.predict(buf, q), model.predict(other, q), rtol=1e-4, atol=1e-9)


def test_fsrir_cache_serves_interleaved_episodes(scene, checkpoint) -> None:
    """A vector env's episodes call the renderer in turn: each growing context must find its
    own cached samples (only the new one goes through the CNNs) and predict as uncached."""
    d, _ = scene
    path, model = checkpoint
    fs = FSRIRModel.load(path)
    encoded: list[int] = []
    inner = fs.model.encode_features

    def counting(rgbd, echo):  # noqa: ANN001, ANN202
        encoded.append(len(echo))
        return inner(rgbd, echo)

    fs.model.encode_features = counting  # type: ignore[method-assign]
    q = Queries(d.eval_src[:4], d.eval_rcv[:4])
    episodes = [[5, 30, 12, 70], [40, 2, 66, 9], [11, 23, 35, 47]]
    for n in range(1, 5):
        for order in episodes:
            ctx = _context(scene, order[:n])
            assert np.allclose(fs.predict(ctx, q), model.predict(ctx, q), rtol=1e-4, atol=1e-9)
    assert encoded == [1] * 12  # every call encoded only its new sample


def test_regression_training_forward_sees_the_views_as_prediction_does(scene, checkpoint
                                                                         ) -> None:
    """The training batches hold views at the data's resolution (64 here) and the forward pass
    resizes them for the visual encoder, but it read the context's sight (the horizon scan of
    its depth) at 64 columns while every prediction path read it at the preset's 32: a renderer
    was trained on other sight features than it was scored with (log magnitudes up to 0.5
    apart on the tiny data). Both now resize the depth first (FSRIR.context_sight)."""
    from activerir.acoustics.spectrogram import log_mag

    d, _ = scene
    _, model = checkpoint
    ctx, q = _context(scene, [3, 17, 40, 8]), eval_queries(d)
    assert ctx.depth.shape[-1] != model.config.image_size  # the case that went wrong
    rgbd = torch.cat([torch.as_tensor(ctx.rgb).movedim(-1, 1).float() / 255.0,
                      torch.as_tensor(ctx.depth)[:, None] / model.config.max_depth], 1)
    with torch.no_grad():
        log_pred = model(rgbd[None], log_mag(torch.as_tensor(ctx.echo_mag))[None],
                         torch.as_tensor(ctx.poses, dtype=torch.float32)[None],
                         torch.ones(1, len(ctx), dtype=torch.bool),
                         torch.as_tensor(q.src, dtype=torch.float32)[None],
                         torch.as_tensor(q.rcv, dtype=torch.float32)[None])
    assert np.allclose(log_pred[0].exp().numpy(), model.predict(ctx, q), rtol=1e-4, atol=1e-9)


def test_fsrir_bad_input(scene, checkpoint) -> None:
    d, _ = scene
    path, _ = checkpoint
    fs = FSRIRModel.load(path, bounds=scene_bounds(d))
    ctx = _context(scene, [0, 1])
    with pytest.raises(ValueError, match="'cpu'.*'paper'"):
        FSRIRModel.load(path, spec_profile="paper")
    with pytest.raises(ValueError, match="'tiny'.*'cpu'"):
        FSRIRModel.load(path, preset="cpu")
    with pytest.raises(ValueError, match="empty context"):
        _context(scene, [])
    with pytest.raises(ValueError, match="NaN"):
        Queries(np.array([[1.0, np.nan]]), np.array([[1.0, 1.0, 0.0]]))
    far = Queries(np.array([[1.0, 1.0]]), np.array([[40.0, 1.0, 0.0]]))
    with pytest.raises(ValueError, match=r"query 0: receiver at \(40, 1\) is outside"):
        fs.predict(ctx, far)
    nan_echo = ctx.echo_mag.copy()
    nan_echo[0, 0, 0, 0] = np.nan
    with pytest.raises(ValueError, match="finite"):
        fs.predict(Context(ctx.poses, nan_echo, ctx.rgb, ctx.depth), eval_queries(d))


def test_mean_echo_through_the_protocol(scene) -> None:
    d, _ = scene
    ctx, q = _context(scene, [4, 9, 22]), eval_queries(d)
    mean = MeanEchoModel(d.spec_profile)
    assert isinstance(mean, AcousticModel)
    pred = mean.predict(ctx, q)
    assert pred.shape == (len(q), *d.profile.shape) and pred.dtype == np.float32
    assert np.allclose(pred[7], ctx.echo_mag.mean(axis=0), atol=1e-7)


def test_naf_fitted_on_a_context_through_the_protocol(scene) -> None:
    """NAF fitted on a context's echoes reproduces them better than their mean, refits only
    for a new context, and its fit is seeded."""
    d, _ = scene
    ctx = _context(scene, np.arange(0, 76, 4))  # 19 echoes over the whole scene
    at_ctx = Queries(ctx.poses[:, :2], ctx.poses)  # the echoes themselves: src = rcv
    naf = NAFContextModel.for_scene(d, preset="tiny", steps=200, seed=1)
    assert isinstance(naf, AcousticModel) and naf.spec_profile == d.spec_profile
    pred = naf.predict(ctx, at_ctx)
    assert pred.shape == ctx.echo_mag.shape and pred.dtype == np.float32
    first = naf._fitted[1]  # noqa: SLF001
    assert naf.predict(ctx, eval_queries(d)).shape == (60, *d.profile.shape)
    assert naf._fitted[1] is first, "the same context must not be refitted"  # noqa: SLF001

    def log_err(p: np.ndarray) -> float:  # what a NAF fits: log magnitude
        return float(np.mean((np.log(p + 1e-8) - np.log(ctx.echo_mag + 1e-8)) ** 2))

    log_mean = np.exp(np.log(ctx.echo_mag + 1e-8).mean(axis=0, keepdims=True))  # (1, 2, F, T)
    baseline = log_err(np.broadcast_to(log_mean, ctx.echo_mag.shape))
    assert log_err(pred) < 0.9 * baseline, (log_err(pred), baseline)
    again = NAFContextModel.for_scene(d, preset="tiny", steps=200, seed=1).predict(ctx, at_ctx)
    # threaded sums may differ in the last bits; a seeded fit must not differ more
    assert np.abs(np.log(again) - np.log(pred)).max() < 1e-2
    with pytest.raises(ValueError, match="outside"):
        naf.predict(ctx, Queries(np.array([[-30.0, 1.0]]), np.array([[1.0, 1.0, 0.0]])))
