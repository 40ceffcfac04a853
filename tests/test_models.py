"""Tests of the renderers (FS-RIR, NAF), their loss, baselines and checkpoints."""

from __future__ import annotations

import math

import numpy as np
import pyroomacoustics as pra
import pytest
import torch

from activerir.acoustics.spectrogram import get_profile, log_mag, stft_mag
from activerir.data.acoustic_model import AcousticModel, Context, Queries
from activerir.io import StaleFileError
from activerir.models import (
    FSRIR,
    FSRIRConfig,
    MeanEchoModel,
    NAFConfig,
    check_compatible,
    fit_naf,
    load_checkpoint,
    prepare_images,
    renderer_loss,
    resume,
    save_checkpoint,
)
from activerir.models.encoding import relative_pose5, to_frame
from activerir.models.losses import energy_decay_db

PROFILE = get_profile("cpu")
SR = 16_000


# ------------------------------------------------------------------------------ test data
def decaying_noise(rng: np.random.Generator, tau: np.ndarray) -> np.ndarray:
    """Binaural RIR-like waveforms (N, 2, L): a direct click then noise decaying with time
    constant tau (s), the right ear 3 dB quieter."""
    t = np.arange(PROFILE.raw_length) / SR
    n = len(tau)
    w = rng.standard_normal((n, 2, len(t))) * 0.05 * np.exp(-t / tau[:, None, None])
    w[:, :, 20] += 0.5
    w[:, 1] *= 0.7
    return w.astype(np.float32)


def make_context(rng: np.random.Generator, n: int, image: int = 48) -> Context:
    poses = np.column_stack([rng.uniform(0, 6, (n, 2)), rng.integers(0, 4, n) * np.pi / 2])
    mag = stft_mag(decaying_noise(rng, rng.uniform(0.03, 0.15, n)), PROFILE).numpy()
    return Context(poses=poses, echo_mag=mag,
                   rgb=rng.integers(0, 256, (n, image, image, 3), dtype=np.uint8),
                   depth=rng.uniform(0.5, 5.0, (n, image, image)).astype(np.float32))


def make_queries(rng: np.random.Generator, k: int) -> Queries:
    return Queries(src=rng.uniform(0, 6, (k, 2)),
                   rcv=np.column_stack([rng.uniform(0, 6, (k, 2)), rng.uniform(-np.pi, np.pi, k)]))


def tiny_model(seed: int = 0, **overrides: object) -> FSRIR:
    torch.manual_seed(seed)
    return FSRIR(FSRIRConfig.preset_config("tiny", **overrides)).eval()


def batch_args(ctxs: list[Context], queries: list[Queries], model: FSRIR) -> dict:
    """Pad contexts to the longest with garbage (which the masks must hide)."""
    c = max(len(x) for x in ctxs)
    size = model.config.image_size
    b = len(ctxs)
    rgbd = torch.full((b, c, 4, size, size), 123.0)
    echo = torch.full((b, c, *PROFILE.shape), 50.0)
    pose = torch.full((b, c, 3), -77.0)
    mask = torch.zeros(b, c, dtype=torch.bool)
    for i, x in enumerate(ctxs):
        n = len(x)
        rgbd[i, :n] = prepare_images(x.rgb, x.depth, size)
        echo[i, :n] = log_mag(torch.as_tensor(x.echo_mag))
        pose[i, :n] = torch.as_tensor(x.poses, dtype=torch.float32)
        mask[i, :n] = True
    return dict(ctx_rgbd=rgbd, ctx_echo=echo, ctx_pose=pose, ctx_mask=mask,
                q_src=torch.stack([torch.as_tensor(q.src, dtype=torch.float32) for q in queries]),
                q_rcv=torch.stack([torch.as_tensor(q.rcv, dtype=torch.float32) for q in queries]))


# ------------------------------------------------------------------------------ geometry
def test_to_frame_puts_points_in_the_reference_pose_frame() -> None:
    ref = torch.tensor([[1.0, 2.0, math.pi / 2]])  # at (1, 2) facing +y
    pts = torch.tensor([[[1.0, 3.0], [0.0, 2.0]]])  # 1 m ahead of it, 1 m to its left
    assert torch.allclose(to_frame(pts, ref), torch.tensor([[[1.0, 0.0], [0.0, 1.0]]]),
                          atol=1e-6)
    p5 = relative_pose5(pts[:, :1], torch.tensor([[[1.0, 3.0, 0.0]]]), ref)
    assert torch.allclose(p5, torch.tensor([[[1.0, 0.0, 1.0, 0.0, -math.pi / 2]]]), atol=1e-6)


# ------------------------------------------------------------------------------ FS-RIR
def test_output_shapes_and_masks_for_every_context_size() -> None:
    """A padded batch of contexts of sizes 1..20 predicts each item as it is predicted alone."""
    rng = np.random.default_rng(0)
    model = tiny_model()
    ctxs = [make_context(rng, n) for n in range(1, 21)]
    queries = [make_queries(rng, 3) for _ in ctxs]
    with torch.no_grad():
        batched = model(**batch_args(ctxs, queries, model))
        assert batched.shape == (20, 3, *PROFILE.shape)
        assert torch.isfinite(batched).all()
        for i, (x, q) in enumerate(zip(ctxs, queries, strict=True)):
            alone = model(**batch_args([x], [q], model))
            assert torch.allclose(batched[i], alone[0], atol=1e-4), f"context size {len(x)}"
    pred = model.predict(ctxs[4], queries[4])
    assert pred.shape == (3, *PROFILE.shape) and pred.dtype == np.float32
    assert np.allclose(pred, np.exp(batched[4].numpy()), rtol=1e-3, atol=1e-7)


def test_queries_are_independent() -> None:
    rng = np.random.default_rng(1)
    model = tiny_model()
    ctx, q = make_context(rng, 6), make_queries(rng, 5)
    base = model.predict(ctx, q)
    src, rcv = q.src.copy(), q.rcv.copy()
    src[2] += [1.5, -0.5]
    rcv[2, 2] += 1.0
    moved = model.predict(ctx, Queries(src, rcv))
    others = [0, 1, 3, 4]
    assert np.allclose(moved[others], base[others], rtol=1e-4, atol=1e-8)
    assert not np.allclose(moved[2], base[2], rtol=1e-3)
    perm = np.array([4, 2, 0, 3, 1])
    permuted = model.predict(ctx, Queries(q.src[perm], q.rcv[perm]))
    assert np.allclose(permuted, base[perm], rtol=1e-4, atol=1e-8)


def test_prediction_depends_on_context_echoes_and_views() -> None:
    rng = np.random.default_rng(2)
    model = tiny_model()
    ctx, q = make_context(rng, 4), make_queries(rng, 2)
    base = model.predict(ctx, q)
    louder = Context(ctx.poses, ctx.echo_mag * 10.0, ctx.rgb, ctx.depth)
    darker = Context(ctx.poses, ctx.echo_mag, ctx.rgb // 4, ctx.depth)
    assert not np.allclose(model.predict(louder, q), base, rtol=1e-3)
    assert not np.allclose(model.predict(darker, q), base, rtol=1e-3)


def test_prediction_is_invariant_to_moving_the_whole_scene() -> None:
    """Poses are relative to the first sample: a rigidly moved scene predicts the same."""
    rng = np.random.default_rng(3)
    model = tiny_model()
    ctx, q = make_context(rng, 5), make_queries(rng, 4)
    a, t = 0.7, np.array([3.0, -2.0])
    rot = np.array([[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]])

    def move(xy: np.ndarray) -> np.ndarray:
        return xy @ rot.T + t

    moved_ctx = Context(np.column_stack([move(ctx.poses[:, :2]), ctx.poses[:, 2] + a]),
                        ctx.echo_mag, ctx.rgb, ctx.depth)
    moved_q = Queries(move(q.src), np.column_stack([move(q.rcv[:, :2]), q.rcv[:, 2] + a]))
    assert np.allclose(model.predict(moved_ctx, moved_q), model.predict(ctx, q), rtol=1e-3,
                       atol=1e-7)


def test_images_are_resized_to_the_preset() -> None:
    rng = np.random.default_rng(4)
    model = tiny_model()
    ctx_big, q = make_context(rng, 3, image=64), make_queries(rng, 2)
    x = prepare_images(ctx_big.rgb, ctx_big.depth, 32)
    assert x.shape == (3, 4, 32, 32)
    # area interpolation of a 64 image to 32 averages 2 x 2 blocks
    block = ctx_big.rgb[0, :2, :2, 0].astype(np.float64).mean() / 255.0
    assert x[0, 0, 0, 0].item() == pytest.approx(block, abs=1e-6)
    pred = model.predict(ctx_big, q)
    assert pred.shape == (2, *PROFILE.shape)


def test_loss_falls_on_a_tiny_overfit() -> None:
    """Targets whose decay depends on the source-receiver distance are learnt in a few steps."""
    rng = np.random.default_rng(5)
    torch.manual_seed(5)
    model = FSRIR(FSRIRConfig.preset_config("tiny"))
    ctxs = [make_context(rng, 4), make_context(rng, 3)]
    queries = [make_queries(rng, 4) for _ in ctxs]
    args = batch_args(ctxs, queries, model)
    dist = np.concatenate([np.linalg.norm(q.src - q.rcv[:, :2], axis=1) for q in queries])
    target = stft_mag(decaying_noise(rng, 0.02 + 0.03 * dist), PROFILE).view(2, 4, *PROFILE.shape)
    opt = torch.optim.Adam(model.parameters(), lr=3e-3)
    losses = []
    for _ in range(40):
        terms = renderer_loss(model(**args), target)
        opt.zero_grad()
        terms.total.backward()
        opt.step()
        losses.append(terms.as_dict()["losses/total"])
    assert losses[-1] < 0.5 * losses[0], losses[::5]


def test_renderer_loss_terms() -> None:
    rng = np.random.default_rng(6)
    gt = stft_mag(decaying_noise(rng, np.array([0.05, 0.1, 0.2])), PROFILE)  # (3, 2, F, T)
    exact = renderer_loss(log_mag(gt), gt)
    assert exact.stft_l1.item() < 1e-6 and exact.energy_decay.item() < 1e-3
    edc = energy_decay_db(gt)  # (3, 2, T)
    assert (edc[..., 0] == 0).all() and (edc.diff(dim=-1) <= 1e-4).all()
    # a longer tail decays more slowly: higher curve
    assert (edc[2, :, 20] > edc[0, :, 20]).all()
    wrong = log_mag(gt[[1, 0, 2]])  # items 0 and 1 swapped, item 2 right
    swapped = renderer_loss(wrong, gt)
    assert swapped.energy_decay.item() > 1.0 and swapped.stft_l1.item() > 1e-4
    only_right = renderer_loss(wrong, gt, mask=torch.tensor([False, False, True]))
    assert only_right.total.item() < 1e-3
    with pytest.raises(ValueError, match="same shape"):
        renderer_loss(wrong[:2], gt)


def test_paper_preset_builds_and_runs_one_forward() -> None:
    cfg = FSRIRConfig.preset_config("paper")
    assert cfg.spec_shape == (2, 256, 259) and cfg.image_size == 128
    torch.manual_seed(0)
    model = FSRIR(cfg).eval()
    n_params = sum(p.numel() for p in model.parameters())
    # two ResNet-18s (~11M each) and a 6 + 6 layer, d_model 1024 transformer (~126M)
    assert 130e6 < n_params < 180e6, n_params
    rng = np.random.default_rng(7)
    ctx = Context(poses=np.array([[0.0, 0.0, 0.0], [1.0, 0.0, np.pi / 2]]),
                  echo_mag=rng.uniform(0, 0.1, (2, 2, 256, 259)).astype(np.float32),
                  rgb=rng.integers(0, 256, (2, 128, 128, 3), dtype=np.uint8),
                  depth=rng.uniform(0, 5, (2, 128, 128)).astype(np.float32))
    pred = model.predict(ctx, make_queries(rng, 1))
    assert pred.shape == (1, 2, 256, 259) and np.isfinite(pred).all()


def test_bad_input_errors() -> None:
    rng = np.random.default_rng(8)
    model = tiny_model()
    ctx, q = make_context(rng, 3), make_queries(rng, 2)
    with pytest.raises(ValueError, match="empty context"):
        Context(np.zeros((0, 3)), np.zeros((0, *PROFILE.shape), np.float32),
                np.zeros((0, 8, 8, 3), np.uint8), np.zeros((0, 8, 8), np.float32))
    with pytest.raises(ValueError, match="queries contain NaN"):
        model.predict(ctx, Queries(np.array([[0.0, np.nan]]), np.zeros((1, 3))))
    nan_echo = ctx.echo_mag.copy()
    nan_echo[1, 0, 3, 3] = np.nan
    with pytest.raises(ValueError, match="finite"):
        model.predict(Context(ctx.poses, nan_echo, ctx.rgb, ctx.depth), q)
    with pytest.raises(ValueError, match="finite"):
        model.predict(Context(ctx.poses, -ctx.echo_mag, ctx.rgb, ctx.depth), q)
    nan_depth = ctx.depth.copy()
    nan_depth[0, 0, 0] = np.nan
    with pytest.raises(ValueError, match="depth"):
        model.predict(Context(ctx.poses, ctx.echo_mag, ctx.rgb, nan_depth), q)
    paper_echo = np.zeros((3, 2, 256, 259), np.float32)
    with pytest.raises(ValueError, match="'cpu'"):
        model.predict(Context(ctx.poses, paper_echo, ctx.rgb, ctx.depth), q)
    args = batch_args([ctx], [q], model)
    args["ctx_mask"][0, 0] = False
    with pytest.raises(ValueError, match="index 0"):
        model(**args)
    with pytest.raises(ValueError, match="divisible"):
        FSRIRConfig(d_model=30, n_heads=4)
    with pytest.raises(ValueError, match="unknown FS-RIR preset"):
        FSRIRConfig.preset_config("huge")


def test_renderers_implement_the_protocol() -> None:
    rng = np.random.default_rng(9)
    ctx, q = make_context(rng, 5), make_queries(rng, 7)
    mean = MeanEchoModel("cpu")
    for model in (mean, tiny_model()):
        assert isinstance(model, AcousticModel)
        assert model.spec_profile == "cpu"
    pred = mean.predict(ctx, q)
    assert pred.shape == (7, *PROFILE.shape)
    assert np.allclose(pred[3], ctx.echo_mag.mean(axis=0)) and np.allclose(pred[0], pred[6])


# ------------------------------------------------------------------------------ checkpoints
def _train_steps(model: FSRIR, opt: torch.optim.Optimizer, n: int) -> None:
    """Steps on data drawn from the torch RNG, so resuming must restore it to agree."""
    rng = np.random.default_rng(int(torch.randint(0, 2**31, ()).item()))
    ctx, q = make_context(rng, 3), make_queries(rng, 2)
    args = batch_args([ctx], [q], model)
    for _ in range(n):
        noise = torch.rand(1, 2, *PROFILE.shape) * 0.1
        terms = renderer_loss(model(**args), noise)
        opt.zero_grad()
        terms.total.backward()
        opt.step()


def test_checkpoint_save_load_resume(tmp_path) -> None:
    rng = np.random.default_rng(10)
    torch.manual_seed(10)
    model = FSRIR(FSRIRConfig.preset_config("tiny"))
    opt = torch.optim.Adam(model.parameters(), lr=1e-3)
    _train_steps(model, opt, 2)
    path = tmp_path / "ckpt" / "fsrir.pt"
    save_checkpoint(path, model, opt, step=2, extra={"epoch": 1})
    ctx, q = make_context(rng, 4), make_queries(rng, 3)
    before = model.predict(ctx, q)
    saved_opt = {k: v["exp_avg_sq"].clone() for k, v in opt.state_dict()["state"].items()}
    _train_steps(model, opt, 2)  # the uninterrupted run
    rng_after = torch.get_rng_state()

    ckpt = load_checkpoint(path, spec_profile="cpu")
    assert ckpt.step == 2 and ckpt.extra == {"epoch": 1} and ckpt.config == model.config
    assert not ckpt.model.training
    assert np.array_equal(ckpt.model.predict(ctx, q), before)

    # the resumed run: optimizer state and RNG as saved, so it retraces the uninterrupted one
    model2, opt2, _ = resume(path, lambda p: torch.optim.Adam(p, lr=1e-3))
    state2 = opt2.state_dict()["state"]
    assert saved_opt.keys() == state2.keys()
    assert all(torch.equal(saved_opt[k], state2[k]["exp_avg_sq"]) for k in saved_opt)
    _train_steps(model2, opt2, 2)
    assert torch.equal(torch.get_rng_state(), rng_after)
    for (n, a), (_, b) in zip(model.state_dict().items(), model2.state_dict().items(),
                              strict=True):
        assert torch.allclose(a, b, atol=1e-6), n


def test_checkpoint_preset_or_profile_mismatch_and_corruption(tmp_path) -> None:
    path = tmp_path / "fsrir.pt"
    save_checkpoint(path, tiny_model())
    check_compatible(path, "cpu")
    with pytest.raises(ValueError, match="'cpu'.*'paper'"):
        check_compatible(path, "paper")
    with pytest.raises(ValueError, match="'cpu'.*'paper'"):
        load_checkpoint(path, spec_profile="paper")
    with pytest.raises(ValueError, match="'cpu'.*'paper'"):
        tiny_model().check_compatible("paper")
    check_compatible(path, "cpu", preset="tiny")
    with pytest.raises(ValueError, match="preset 'tiny', expected 'cpu'"):
        check_compatible(path, "cpu", preset="cpu")
    with pytest.raises(ValueError, match="preset 'tiny', expected 'paper'"):
        load_checkpoint(path, preset="paper")
    path.write_bytes(path.read_bytes()[:200])
    with pytest.raises(StaleFileError):
        load_checkpoint(path)
    assert not list(tmp_path.glob(".*tmp")), "an atomic write left its temporary file"


# ------------------------------------------------------------------------------ NAF
def shoebox_pairs(src: np.ndarray, rcv: np.ndarray) -> np.ndarray:
    """Binaural-ish spectrograms (M, 2, F, T) from pyroomacoustics' image-source shoebox: two
    microphones 18 cm apart across each receiver's heading, left one first."""
    mags = []
    for s, r in zip(src, rcv, strict=True):
        room = pra.ShoeBox([6.0, 5.0, 3.0], fs=SR, materials=pra.Material(0.25), max_order=10)
        room.add_source([s[0], s[1], 1.5])
        left = np.array([-np.sin(r[2]), np.cos(r[2])]) * 0.09
        mics = np.array([[r[0] + left[0], r[1] + left[1], 1.5], [r[0] - left[0], r[1] - left[1],
                                                                  1.5]]).T
        room.add_microphone_array(mics)
        room.compute_rir()
        n = max(len(room.rir[0][0]), len(room.rir[1][0]))
        w = np.zeros((2, n))
        for e in range(2):
            w[e, : len(room.rir[e][0])] = room.rir[e][0]
        mags.append(stft_mag(w, PROFILE).numpy())
    return np.stack(mags)


def test_naf_overfits_a_handful_of_rirs_and_depends_on_positions() -> None:
    rng = np.random.default_rng(11)
    src = rng.uniform(0.5, 5.5, (6, 2)) * [1.0, 0.8]
    rcv = np.column_stack([rng.uniform(0.5, 5.5, (6, 2)) * [1.0, 0.8],
                           rng.integers(0, 4, 6) * np.pi / 2])
    mag = shoebox_pairs(src, rcv)
    bounds = (0.0, 0.0, 6.0, 5.0)
    cfg = NAFConfig.preset_config("tiny")
    naf = fit_naf(src, rcv, mag, bounds, cfg, steps=200, seed=0)
    assert isinstance(naf, AcousticModel)
    fitted = naf.predict(None, Queries(src, rcv))
    assert fitted.shape == mag.shape and fitted.dtype == np.float32

    def log_err(pred: np.ndarray) -> float:
        return float(np.mean((np.log(pred + 1e-8) - np.log(mag + 1e-8)) ** 2))

    mean_pred = np.exp(np.log(mag + 1e-8).mean(axis=(0, 1)))[None, None]
    assert log_err(fitted) < 0.5 * log_err(np.broadcast_to(mean_pred, mag.shape)), \
        (log_err(fitted), log_err(np.broadcast_to(mean_pred, mag.shape)))
    # moving the emitter, or the listener, changes the prediction
    moved_src = naf.predict(None, Queries(src[[1, 0, 2, 3, 4, 5]], rcv))
    moved_rcv = naf.predict(None, Queries(src, rcv[[1, 0, 2, 3, 4, 5]]))
    loud = mag[0] > 1e-5  # the silent tail past the shoebox's RIRs is the same everywhere
    for moved in (moved_src, moved_rcv):
        assert np.abs(np.log(moved[0] + 1e-8) - np.log(fitted[0] + 1e-8))[loud].mean() > 0.1
    # seeded fits agree
    again = fit_naf(src, rcv, mag, bounds, cfg, steps=20, seed=3).predict(None, Queries(src, rcv))
    once = fit_naf(src, rcv, mag, bounds, cfg, steps=20, seed=3).predict(None, Queries(src, rcv))
    # (threaded sums may differ in the last bits, which a fit amplifies a little)
    assert np.abs(np.log(again + 1e-8) - np.log(once + 1e-8)).max() < 1e-2


def test_naf_bad_input_errors() -> None:
    src, rcv = np.zeros((2, 2)), np.zeros((2, 3))
    mag = np.ones((2, *PROFILE.shape), np.float32)
    cfg = NAFConfig.preset_config("tiny")
    with pytest.raises(ValueError, match="profile 'cpu'"):
        fit_naf(src, rcv, np.ones((2, 2, 256, 259)), (0, 0, 1, 1), cfg, steps=1)
    bad = mag.copy()
    bad[0, 0, 0, 0] = np.nan
    with pytest.raises(ValueError, match="NaN"):
        fit_naf(src, rcv, bad, (0, 0, 1, 1), cfg, steps=1)
    with pytest.raises(ValueError, match="bounds"):
        fit_naf(src, rcv, mag, (1, 0, 0, 1), cfg, steps=1)
    with pytest.raises(ValueError, match="at least one"):
        fit_naf(src[:0], rcv[:0], mag[:0], (0, 0, 1, 1), cfg, steps=1)


# ------------------------------------------------------------------------------ warm start
def test_query_geometry_encodes_distance_and_bearing() -> None:
    from activerir.models.encoding import source_in_receiver_frame

    rcv = torch.tensor([[[1.0, 1.0, math.pi / 2], [0.0, 0.0, 0.0]]])  # facing +y, facing +x
    src = torch.tensor([[[0.0, 1.0], [0.0, -2.0]]])
    geo = source_in_receiver_frame(src, rcv)[0]
    assert torch.allclose(geo[:, 0], torch.tensor([1.0, 2.0]))
    # the first receiver faces +y, so a source at -x is on its left; the second has it on its right
    assert torch.allclose(geo[:, 1], torch.tensor([math.pi / 2, -math.pi / 2]), atol=1e-6)


def test_warm_start_from_a_checkpoint_without_query_geometry(tmp_path) -> None:
    from activerir.models.checkpoint import warm_start

    rng = np.random.default_rng(11)
    old = tiny_model(3, query_geometry=False, early_frames=0, context_sight=False,
                     query_locality=False)
    path = tmp_path / "old.pt"
    save_checkpoint(path, old)
    # the fields are missing from checkpoints written before they existed: they load as trained
    raw = torch.load(path, weights_only=True)
    for name in ("query_geometry", "early_frames", "context_sight", "query_locality"):
        del raw["config"][name]
    torch.save(raw, path)
    cfg = load_checkpoint(path).config
    assert not cfg.query_geometry and cfg.early_frames == 0 and not cfg.context_sight
    assert not cfg.query_locality

    # query_geometry and context_sight: the query projection reads more inputs; early_frames
    # and query_locality: new zero-initialised parameters
    new = tiny_model(4)
    ctx, q = make_context(rng, 5), make_queries(rng, 6)
    assert not np.allclose(new.predict(ctx, q), old.predict(ctx, q))
    assert warm_start(new, path) == ["query_proj.weight", "locality.weight",
                                     "spec_decoder.early.bias", "spec_decoder.early.weight"]
    # new input columns start at zero: the same function as the checkpoint until trained
    assert np.allclose(new.predict(ctx, q), old.predict(ctx, q), atol=1e-6)
    with pytest.raises(ValueError, match="incompatible shapes.*d_model|cannot warm-start"):
        warm_start(tiny_model(0, d_model=16, n_heads=2), path)


def test_early_frame_head_corrects_only_the_first_frames() -> None:
    rng = np.random.default_rng(12)
    model = tiny_model(5, early_frames=6)
    ctx, q = make_context(rng, 3), make_queries(rng, 4)
    before = model.predict(ctx, q)
    with torch.no_grad():
        model.spec_decoder.early.bias.fill_(0.5)  # x e^0.5 on the first 6 frames
    after = model.predict(ctx, q)
    assert np.allclose(after[..., :6], before[..., :6] * np.exp(0.5), rtol=1e-4)
    assert np.array_equal(after[..., 6:], before[..., 6:])


def test_locality_bias_makes_queries_listen_to_nearby_samples() -> None:
    """With a positive locality weight a query's prediction follows what the samples near it
    heard: changing the echo of a sample beside it moves the prediction much more, relative to
    changing a sample 8 m away, than without the bias (zero weights, as initialised)."""
    rng = np.random.default_rng(13)
    model = tiny_model(6)
    assert model.locality is not None and torch.count_nonzero(model.locality.weight) == 0
    ctx = make_context(rng, 6)
    poses = ctx.poses.copy()
    poses[:, :2] = [[1, 1], [1.5, 1], [7, 7], [7.5, 7], [7, 7.5], [6.5, 7]]
    ctx = Context(poses, ctx.echo_mag, ctx.rgb, ctx.depth)
    q = Queries(src=np.array([[1.2, 1.0]]), rcv=np.array([[1.0, 1.4, 0.0]]))
    with torch.no_grad():
        model.locality.weight.fill_(3.0 / model.locality.SCALE)  # 3 logits per metre

    def swapped_echo(i: int) -> np.ndarray:
        echo = ctx.echo_mag.copy()
        echo[i] = echo[i] * 4.0 + 1e-3
        return model.predict(Context(ctx.poses, echo, ctx.rgb, ctx.depth), q)

    def near_over_far() -> float:
        base = model.predict(ctx, q)
        return float(np.abs(swapped_echo(1) - base).mean() / np.abs(swapped_echo(3) - base).mean())

    local = near_over_far()
    model.locality.weight.data.zero_()  # as initialised: no bias
    unbiased = near_over_far()
    # (the encoder's self-attention still mixes the samples, so a far one never drops out)
    assert local > 3 * unbiased, (local, unbiased)
    # the bias depends on the poses only, and training reaches it: it has a gradient
    args = batch_args([ctx], [q], model)
    model(**args).sum().backward()
    assert model.locality.weight.grad is not None
    assert torch.count_nonzero(model.locality.weight.grad) > 0
    blind = tiny_model(6, context_sight=False)
    memory, pad = blind.encode_context(args["ctx_rgbd"], args["ctx_echo"], args["ctx_pose"],
                                       args["ctx_mask"])
    with pytest.raises(ValueError, match="ctx_pose"):
        blind.decode_queries(memory, pad, args["ctx_pose"][:, 0], args["q_src"], args["q_rcv"])


def test_decoding_queries_that_see_only_themselves_equals_the_decoder_module() -> None:
    """The eval-mode decoder path (each query's self-attention is its own value) gives the
    nn.TransformerDecoder's output, with a padding mask and with additive locality logits."""
    from activerir.models.fsrir import _decode_own_queries, _plain_post_norm

    torch.manual_seed(0)
    model = FSRIR(FSRIRConfig.preset_config("cpu-lite")).eval()
    assert _plain_post_norm(model.decoder)
    b, k, m, heads = 2, 7, 6, model.config.n_heads
    q, memory = torch.randn(b, k, model.config.d_model), torch.randn(b, m, model.config.d_model)
    pad = torch.zeros(b, m, dtype=torch.bool)
    pad[1, 4:] = True  # the second context is shorter
    only_self = ~torch.eye(k, dtype=torch.bool)
    bias = torch.randn(b, heads, k, m).masked_fill(pad[:, None, None, :], float("-inf"))
    with torch.no_grad():
        padded = model.decoder(q, memory, tgt_mask=only_self, memory_key_padding_mask=pad)
        got = _decode_own_queries(model.decoder, q, memory, ~pad[:, None, None, :])
        assert torch.allclose(got, padded, atol=1e-5)
        want = model.decoder(q, memory, tgt_mask=only_self,
                             memory_mask=bias.reshape(b * heads, k, m))
        got = _decode_own_queries(model.decoder, q, memory, bias)
        assert torch.allclose(got, want, atol=1e-5)
        # the padding matters: attending to it would change the short context's queries
        loose = _decode_own_queries(model.decoder, q, memory, torch.ones(b, 1, 1, m, dtype=bool))
        assert torch.allclose(loose[0], padded[0], atol=1e-5)
        assert not torch.allclose(loose[1], padded[1], atol=1e-3)


def test_renderer_benchmark_times_the_reward_call_by_view_id() -> None:
    from activerir.models.bench import bench_renderer

    r = bench_renderer("tiny-lite", reps=2, train_steps=1, naf_steps=2)
    for key in ("predict_ms_60q_ctx20", "predict_ms_60q_ctx20_grown_by_one",
                "reward_errors_ms_60q_ctx20", "matmul512_ms", "train_step_ms"):
        assert r[key] > 0, key
    assert r["preset"] == "tiny-lite" and r["naf_fit_steps"] == 2
    # the level corrector's figures are of the committed one's structure (its route grid)
    from activerir.models.level import LevelNet, default_level

    committed = LevelNet.load(default_level())[0].config
    assert r["level_predict_ms_60q_ctx20"] > 0 and r["level_reward_errors_ms_60q_ctx20"] > 0
    assert r["level_route_res_m"] == committed.route_res
