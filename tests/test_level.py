"""The level corrector (per-query cell gains over a renderer) and the error by frame band."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch

from activerir.data.acoustic_model import Queries
from activerir.data.contexts import context_from_indices, echo_mags, eval_queries
from activerir.evaluation.bands import band_shares, frame_edges, in_sight
from activerir.models.baselines import MeanEchoModel
from activerir.models.level import (
    CellGrid,
    LevelConfig,
    LevelCorrectedModel,
    LevelNet,
    is_level,
    level_features,
)
from activerir.scenes.scene import shoebox, with_box
from activerir.training.level_fit import fit_level_net


@pytest.fixture(scope="module")
def scene(tiny_data):
    d = tiny_data["train"][0]
    return d, echo_mags(d)


def test_cell_grid_of_the_cpu_profile() -> None:
    g = CellGrid.for_profile("cpu")
    # 7.75 ms frames: 15.5, 31, 62, 124, 248 ms are frames 2, 4, 8, 16, 32 (of 65)
    assert g.t_edges == (0, 2, 4, 8, 16, 32, 65)
    assert g.f_edges == (0, 8, 24, 64, 128)  # 500, 1500, 4000 Hz at 62.7 Hz a bin
    assert frame_edges("cpu") == g.t_edges
    mag = np.full((3, 2, 128, 65), 0.25, np.float32)
    assert np.allclose(g.levels(mag), np.log(0.25), atol=1e-4)
    cells = np.arange(g.shape[0] * g.shape[1], dtype=np.float32).reshape(g.shape)
    full = g.expand(cells)
    assert full.shape == (128, 65) and full[10, 3] == cells[1, 1] and full[127, 64] == cells[-1, -1]


def test_cell_levels_are_each_cells_mean_and_the_gains_interpolate_between_centres() -> None:
    g = CellGrid.for_profile("cpu")
    rng = np.random.default_rng(3)
    mag = rng.lognormal(-6.0, 2.0, (5, 2, 128, 65)).astype(np.float32)
    lv = g.levels(mag)
    fe, te = g.f_edges, g.t_edges
    for i, j in [(0, 0), (1, 2), (3, 5)]:
        cell = mag[..., fe[i]:fe[i + 1], te[j]:te[j + 1]].astype(np.float64).mean((-2, -1))
        assert np.allclose(lv[..., i, j], np.log(cell + 1e-6), atol=1e-5)
    assert g.levels(mag[0, 0]).shape == g.shape  # no leading axes
    with pytest.raises(ValueError, match="magnitude"):
        g.levels(mag[..., :64])
    # a gain set only in one cell peaks at that cell's centre and fades linearly to its
    # neighbours' centres; the frames before the first corrected band get none
    cells = np.zeros((2, *g.shape), np.float32)
    cells[1, 2, 3] = 1.0
    gain = g.interpolate(cells, first_band=2)
    assert gain.shape == (2, 128, 65) and not gain[0].any()
    fc, tc = (fe[2] + fe[3] - 1) / 2.0, (te[3] + te[4] - 1) / 2.0  # bins 43.5, frames 11.5
    peak = np.unravel_index(gain[1].argmax(), gain[1].shape)
    assert abs(peak[0] - fc) <= 1 and abs(peak[1] - tc) <= 1 and gain[1].max() > 0.9
    assert gain[1, :, :te[2]].max() == 0.0 and gain[1, 0, 0] == 0.0  # far cells: none
    assert 0.3 < gain[1, int(fc), te[3]] < 0.9  # part way to the previous band's centre

def test_band_shares_add_up_to_the_stft_l1() -> None:
    rng = np.random.default_rng(0)
    pred, gt = rng.random((4, 2, 128, 65)), rng.random((4, 2, 128, 65))
    shares = band_shares(pred, gt, frame_edges("cpu"))
    assert shares.shape == (4, 6)
    assert np.allclose(shares.sum(1), np.abs(pred - gt).mean(axis=(1, 2, 3)))


def test_in_sight_is_blocked_by_a_wall_and_not_by_the_room() -> None:
    room = shoebox((6.0, 4.0, 3.0))
    wall = with_box(room, (2.9, 0.0, 0.0), (3.1, 3.0, 3.0))  # a wall, the door at y > 3
    src = np.array([[1.0, 1.0], [1.0, 1.0], [1.0, 3.5], [4.0, 2.0]])
    rcv = np.array([[5.0, 1.0], [1.0, 2.5], [5.0, 3.5], [4.0, 2.0]])
    # across the wall; same side; through the door gap; the same point
    assert in_sight(wall, src, rcv).tolist() == [False, True, True, True]
    assert in_sight(room, src, rcv).all()


def _examples(d, mags, base, grid, gain: float, reps: int = 8):
    rng = np.random.default_rng(0)
    n = d.num_nodes * 4
    xs, ps, ctxs = [], [], []
    late = np.zeros((2, *grid.shape), np.float32)
    late[..., 2:] = gain  # frame bands from 31 ms on
    for _ in range(reps):
        ctx = context_from_indices(d, rng.choice(n, size=int(rng.integers(5, 15)),
                                                 replace=False), mags)
        q = eval_queries(d)
        ctxs.append(ctx)
        pred = np.asarray(base.predict(ctx, q), np.float32)
        xs.append(level_features(grid, ctx, q, grid.levels(pred)))
        ps.append(grid.levels(pred))
    x, p = np.concatenate(xs), np.concatenate(ps)
    return x, p, p + late, np.ones_like(p), ctxs


def test_corrector_starts_as_the_base_and_learns_a_known_gain(scene, tmp_path) -> None:
    d, mags = scene
    base = MeanEchoModel(spec_profile=d.spec_profile)
    grid = CellGrid.for_profile(d.spec_profile)
    q = eval_queries(d)
    x, pred_lv, gt_lv, mask, contexts = _examples(d, mags, base, grid, gain=0.7)
    ctx = contexts[0]
    untrained = LevelCorrectedModel(base, LevelNet(x.shape[1], grid, LevelConfig()))
    assert np.allclose(untrained.predict(ctx, q), base.predict(ctx, q))  # zero-initialised
    net = fit_level_net(x, pred_lv, gt_lv, mask, grid, LevelConfig(epochs=60, batch=32, hidden=32))
    model = LevelCorrectedModel(base, net)
    ratio = model.predict(ctx, q) / base.predict(ctx, q)
    assert np.allclose(ratio[..., 4:], np.exp(0.7), rtol=0.1)  # frames from 31 ms: scaled
    assert np.allclose(ratio[..., :4], 1.0, atol=0.1)  # the first 31 ms: left alone
    unrounded = model.predict(ctx, q)
    path = net.save(tmp_path / "level.pt", {"base": "fsrir"})
    assert is_level(path)
    again, meta = LevelNet.load(path)
    assert meta == {"base": "fsrir"}
    # the file holds the weights in half precision: the net rounded to it predicts exactly so
    assert np.array_equal(LevelCorrectedModel(base, again).predict(ctx, q),
                          LevelCorrectedModel(base, net.round_weights()).predict(ctx, q))
    assert np.allclose(LevelCorrectedModel(base, again).predict(ctx, q), unrounded, rtol=1e-2)


@pytest.mark.parametrize("routes", [False, True])
def test_level_features_read_the_depth_views(scene, routes) -> None:
    """What the context's views saw of a query's path enters the features (and so the gains):
    blank the depth frames and the sight features change, the acoustic ones do not; with
    ``routes``, the route and the shared room's echoes change too."""
    d, mags = scene
    grid = CellGrid.for_profile(d.spec_profile)
    ctx = context_from_indices(d, np.arange(0, 60, 5), mags)
    q = Queries(d.eval_src[:20], d.eval_rcv[:20])
    lv = np.zeros((20, 2, *grid.shape), np.float32)
    a = level_features(grid, ctx, q, lv, routes=routes)
    blind = context_from_indices(d, np.arange(0, 60, 5), mags)
    blind.depth[:] = 0.0  # every pixel a miss
    b = level_features(grid, blind, q, lv, routes=routes)
    changed = np.flatnonzero(np.abs(a - b).max(0) > 1e-6)
    assert len(changed) > 0
    n_acoustic = lv[0].size + 5 * grid.shape[0] * grid.shape[1] + 4
    assert changed.min() >= n_acoustic  # only the sight block moved
    if routes:  # the last three: the route, which no longer meets a seen wall
        assert a.shape[1] == n_acoustic + 2 * (grid.shape[0] * grid.shape[1] + 1) + 4 + 6 + 2 \
            + grid.shape[0] * grid.shape[1] + 3
        assert set(range(a.shape[1] - 3, a.shape[1])) & set(changed.tolist())


def test_bad_corrector_files_are_refused(tmp_path, scene) -> None:
    from activerir.models.acoustic import acoustic_model_from_spec

    bad = tmp_path / "bad.pt"
    bad.write_bytes(b"not a checkpoint")
    assert not is_level(bad) and not is_level(tmp_path / "missing.pt")
    with pytest.raises(ValueError, match="no such renderer"):
        acoustic_model_from_spec(str(tmp_path / "missing.pt"), "cpu")
    other = tmp_path / "other.pt"
    torch.save({"kind": "something-else"}, other)
    with pytest.raises(ValueError, match="not a level-corrector"):
        LevelNet.load(other)


@pytest.mark.parametrize("routes", [False, True])
def test_corrected_reward_by_view_id_equals_predict(tiny_root, routes) -> None:
    """The corrector's per-view reward path (its features' per-view parts kept per view id)
    gives the errors of ``predict`` on a fresh Context, for contexts that grow, repeat a view
    or start over, warmed or not; and the gains do change the errors. With ``routes`` (the
    features of the shared room and the route, on a coarser route grid than the default, which
    both paths must take from the config) and an early head (level-cpu v2) as without."""
    from activerir.env.config import EnvConfig
    from activerir.env.core import EpisodeBatch
    from activerir.env.environment import load_scenes
    from activerir.env.rewards import query_errors
    from activerir.env.tables import build_env_tables
    from activerir.models.acoustic import FSRIRModel
    from activerir.models.level import LevelViewErrors
    from activerir.models.pretrained import default_weights

    scenes = load_scenes("train", "tiny", tiny_root, None)
    cfg = EnvConfig(time_budget=6, sample_budget=4)
    tables = build_env_tables(scenes, cfg)
    base = FSRIRModel.load(default_weights(), spec_profile=scenes[0].spec_profile)
    grid = CellGrid.for_profile(scenes[0].spec_profile)
    st = tables.scenes[0]
    probe = EpisodeBatch(tables, cfg, 1, base)._context_of_global_views(np.arange(4))
    q0 = Queries(st.query_src, st.query_rcv)
    dim = level_features(grid, probe, q0, grid.levels(base.predict(probe, q0)),
                         routes=routes).shape[1]
    torch.manual_seed(0)
    net = LevelNet(dim, grid, LevelConfig(hidden=32, first_band=1, routes=routes,
                                          early_frames=4 if routes else 0, route_res=0.4))
    torch.nn.init.normal_(net.net[-1].weight, std=0.05)  # nonzero gains
    if routes:  # and the early head's, per bin
        torch.nn.init.normal_(net.early[-1].weight, std=0.05)
    model = LevelCorrectedModel(base, net.eval())
    lazy, warm = (EpisodeBatch(tables, cfg, 1, model) for _ in range(2))
    assert isinstance(lazy._view_errors, LevelViewErrors)
    assert warm.warm_reward_views() == 4 * int(tables.node_offset[-1])
    rng = np.random.default_rng(3)
    for sc, st in enumerate(tables.scenes):
        first = 4 * int(tables.node_offset[sc])
        views = rng.choice(np.arange(first, 4 * int(tables.node_offset[sc + 1])), 6,
                           replace=False)
        queries = Queries(st.query_src, st.query_rcv)
        for ctx in (views[:1], views[:3], views[:6], views[[2, 2, 5]], views[[4, 0]]):
            context = lazy._context_of_global_views(ctx)
            want = query_errors(model.predict(context, queries), st.query_mag)
            for core in (lazy, warm):
                got = core._view_errors.errors(ctx, sc, queries, st.query_mag)
                assert got.shape == want.shape and got.dtype == np.float64
                np.testing.assert_allclose(got, want, rtol=2e-5, atol=1e-9)
            plain = query_errors(base.predict(context, queries), st.query_mag)
            assert np.abs(want - plain).max() > 1e-3 * plain.mean()  # the gains act
    with pytest.raises(ValueError, match="no per-view path"):
        LevelCorrectedModel(MeanEchoModel(spec_profile=base.spec_profile), net).view_errors(
            lambda v: probe)


def _early_case(scene):
    """A mean-echo base on ``scene``, its examples with nothing for the cells to learn, its
    predictions of the evaluation queries in every context, and a per-bin gain (below 500 Hz
    x2, above x0.5: nothing four frequency bands can express) for an early head to learn."""
    d, mags = scene
    base = MeanEchoModel(spec_profile=d.spec_profile)
    grid = CellGrid.for_profile(d.spec_profile)
    x, pred_lv, _, mask, contexts = _examples(d, mags, base, grid, gain=0.0)
    q = eval_queries(d)
    pred = np.concatenate([np.asarray(base.predict(c, q), np.float32) for c in contexts])
    want = np.where(np.arange(grid.f_edges[-1])[:, None] % 2 == 0, 2.0, 0.5)  # (F, 1)
    return base, grid, x, pred_lv, mask, contexts, q, pred, want


def test_early_head_learns_a_per_bin_gain_of_the_first_frames(scene) -> None:
    """An early head learns a gain that varies bin by bin in the first frames (below 500 Hz
    x2, above x0.5), which the cells' four frequency bands cannot express, and leaves the
    frames after it alone."""
    from activerir.models.level import EARLY_FRAMES
    from activerir.training.level_fit import fit_early_head

    base, grid, x, pred_lv, mask, contexts, q, pred, want = _early_case(scene)
    cfg = LevelConfig(epochs=1, batch=32, hidden=32, early_frames=EARLY_FRAMES, early_epochs=80)
    net = fit_level_net(x, pred_lv, pred_lv, mask, grid, cfg)  # cells: nothing to learn
    fit_early_head(net, x, pred[..., :EARLY_FRAMES], pred[..., :EARLY_FRAMES] * want)
    model = LevelCorrectedModel(base, net)
    ratio = model.predict(contexts[0], q) / base.predict(contexts[0], q)
    assert np.allclose(ratio[..., :EARLY_FRAMES].mean(axis=(0, 1, 3)), want[:, 0], rtol=0.15)
    assert np.allclose(ratio[..., EARLY_FRAMES:], 1.0, atol=0.05)
    with pytest.raises(ValueError, match="no early head"):
        fit_early_head(fit_level_net(x, pred_lv, pred_lv, mask, grid, LevelConfig(epochs=1)),
                       x, pred[..., :4], pred[..., :4])


def test_a_split_early_head_fits_its_later_frames_and_keeps_the_first_heads(scene) -> None:
    """A second early head over frames 4-8 (``early_split`` 4) fitted alone learns a per-bin
    gain there, while the first head's frames keep exactly what that head gave them; a split
    outside the head is refused."""
    from activerir.training.level_fit import fit_early_head

    base, grid, x, pred_lv, mask, contexts, q, pred, want = _early_case(scene)
    cfg = LevelConfig(epochs=1, batch=32, hidden=32, early_frames=8, early_split=4,
                      early_epochs=80)
    net = fit_level_net(x, pred_lv, pred_lv, mask, grid, cfg)
    fit_early_head(net, x, pred[..., :8], pred[..., :8] * 0.5)  # both heads: x0.5
    first = net.early_gains(torch.as_tensor(x))[..., :4].clone()
    target = pred[..., :8] * np.concatenate([np.full((grid.f_edges[-1], 4), 9.0),
                                             np.repeat(want, 4, axis=1)], axis=1)
    fit_early_head(net, x, pred[..., :8], target, late_only=True)
    assert torch.equal(net.early_gains(torch.as_tensor(x))[..., :4], first)
    ratio = (LevelCorrectedModel(base, net).predict(contexts[0], q)
             / base.predict(contexts[0], q))
    assert np.allclose(ratio[..., :4], 0.5, rtol=0.15)
    assert np.allclose(ratio[..., 4:8].mean(axis=(0, 1, 3)), want[:, 0], rtol=0.15)
    assert np.allclose(ratio[..., 8:], 1.0, atol=0.05)
    with pytest.raises(ValueError, match="early_split 8"):
        LevelNet(x.shape[1], grid, LevelConfig(early_frames=8, early_split=8))
    with pytest.raises(ValueError, match="split early head"):
        fit_early_head(fit_level_net(x, pred_lv, pred_lv, mask, grid, LevelConfig(
            epochs=1, early_frames=4)), x, pred[..., :4], pred[..., :4], late_only=True)


def test_fit_level_writes_a_renderer_with_its_card(tiny_root, tmp_path) -> None:
    """``activerir fit-level`` end to end on the tiny dataset: the corrector (routes and early
    head) loads as a renderer over the committed FS-RIR, changes its prediction, and its card
    names the command's config and the validation scores."""
    import json

    from activerir.models.acoustic import load_renderer
    from activerir.models.pretrained import default_weights
    from activerir.training.level import FitLevelArgs, run_fit_level

    out = tmp_path / "level.pt"
    for bad in (0.0, -1.0, float("nan")):  # refused before any data is read
        with pytest.raises(ValueError, match="max-gain"):
            run_fit_level(FitLevelArgs(root=str(tmp_path / "none"), max_gain=bad))
        with pytest.raises(ValueError, match="route-res"):
            run_fit_level(FitLevelArgs(root=str(tmp_path / "none"), route_res=bad))
    report = run_fit_level(FitLevelArgs(profile="tiny", root=str(tiny_root), contexts_per_scene=2,
                                        sizes=(5, 10), pool_queries=20, hidden=16, epochs=2,
                                        max_gain=5.0, mirror=True, route_res=0.4, out=str(out),
                                        progress=False))
    from activerir.data.build import load_split

    train = load_split("train", "tiny", tiny_root)  # each scene and its mirror image
    assert report["examples"] == sum(2 * 2 * (min(20, len(d.pool_src)) + len(d.eval_src))
                                     for d in train)
    val = report["val"]
    assert {"cell_l1_corrected", "early_l1_uncorrected", "early_l1_corrected"} <= set(val)
    card = json.loads(out.with_suffix(".card.json").read_text())
    assert card["args"]["routes"] and card["args"]["early_frames"] == 4
    assert "early head" in out.with_suffix(".card.md").read_text()
    d = load_split_tiny(tiny_root)
    model = load_renderer(out, spec_profile=d.spec_profile)
    assert model.net.config.routes and model.net.early is not None
    card_md = out.with_suffix(".card.md").read_text()
    assert model.net.config.max_gain == 5.0 and "max log gain 5" in card_md
    assert "mirror image" in card_md
    assert model.net.config.route_res == 0.4 and "grid 0.4 m" in card_md
    from activerir.models.acoustic import FSRIRModel

    ctx = context_from_indices(d, np.arange(0, 40, 4))
    q = eval_queries(d)
    plain = FSRIRModel.load(default_weights(), spec_profile=d.spec_profile).predict(ctx, q)
    assert np.abs(model.predict(ctx, q) - plain).max() > 0  # the gains act


def load_split_tiny(root):
    from activerir.data.build import load_split

    return load_split("val", "tiny", root)[0]


def test_fit_level_examples_cache_is_reused_and_rebuilt_when_stale(tiny_root, tmp_path) -> None:
    """``--examples-cache``: a second fit reads every scene's examples back (the same
    corrector, the first run's example seconds carried into its card), a corrupt archive or
    one made with other example settings is computed again, and network settings alone do
    not invalidate it."""
    import json

    from activerir.io import read_header
    from activerir.training.level import FitLevelArgs, run_fit_level

    def weights(name: str) -> list[torch.Tensor]:  # the file's meta holds the run's seconds
        return list(LevelNet.load(tmp_path / name)[0].state_dict().values())

    def same(a: str, b: str) -> bool:
        return all(torch.equal(x, y) for x, y in zip(weights(a), weights(b), strict=True))

    cache = tmp_path / "examples"
    args = dict(profile="tiny", root=str(tiny_root), contexts_per_scene=2, sizes=(5,),
                pool_queries=10, hidden=16, epochs=1, route_res=0.4, progress=False,
                examples_cache=str(cache))
    first = run_fit_level(FitLevelArgs(out=str(tmp_path / "a.pt"), **args))
    files = sorted(cache.glob("*.npz"))
    assert [f.stem.split("-")[1] for f in files] == ["train", "train", "val"]
    assert first["seconds"]["examples_kept"] == 0.0
    stamps = {f: f.stat().st_mtime_ns for f in files}
    second = run_fit_level(FitLevelArgs(out=str(tmp_path / "b.pt"), **args))
    assert same("a.pt", "b.pt")
    assert second["val"] == first["val"]
    assert {f: f.stat().st_mtime_ns for f in files} == stamps  # read, not written
    assert second["seconds"]["examples_kept"] > 0
    card = json.loads((tmp_path / "b.card.json").read_text())
    assert card["seconds"]["examples_kept"] == second["seconds"]["examples_kept"]
    # a wider network reuses them too
    run_fit_level(FitLevelArgs(out=str(tmp_path / "c.pt"), **{**args, "hidden": 32}))
    assert {f: f.stat().st_mtime_ns for f in files} == stamps
    # a corrupt archive is recomputed (and the fit is the same as from scratch)
    files[0].write_bytes(b"not an archive")
    run_fit_level(FitLevelArgs(out=str(tmp_path / "d.pt"), **args))
    assert read_header(files[0])["kind"] == "level-examples"
    assert same("d.pt", "a.pt")
    # other example settings: every archive is stale and computed again
    keys = {f: read_header(f)["config_hash"] for f in files}
    other = run_fit_level(FitLevelArgs(out=str(tmp_path / "e.pt"), **{**args,
                                                                        "pool_queries": 12}))
    assert all(read_header(f)["config_hash"] != keys[f] for f in files)
    assert other["examples"] != first["examples"]


def test_fit_level_examples_shards_fill_the_cache_for_one_fit(tiny_root, tmp_path) -> None:
    """``--examples-shard RANK/WORLD``: each process makes the examples of its share of the
    scenes into the cache and fits nothing; the fit after them reads every scene back and
    equals a fit that made them all itself."""
    from activerir.training.level import FitLevelArgs, run_fit_level

    args = dict(profile="tiny", root=str(tiny_root), contexts_per_scene=2, sizes=(5,),
                pool_queries=10, hidden=16, epochs=1, route_res=0.4, progress=False)
    cache = tmp_path / "examples"
    for rank in (0, 1):
        out = run_fit_level(FitLevelArgs(out=str(tmp_path / "s.pt"), examples_cache=str(cache),
                                         examples_shard=f"{rank}/2", **args))
        assert out["scenes"] == 1 and not (tmp_path / "s.pt").exists()
        assert len(list(cache.glob("tiny-train-*.npz"))) == rank + 1
    sharded = run_fit_level(FitLevelArgs(out=str(tmp_path / "a.pt"), examples_cache=str(cache),
                                         **args))
    alone = run_fit_level(FitLevelArgs(out=str(tmp_path / "b.pt"), **args))
    assert sharded["seconds"]["examples_kept"] > 0 and sharded["val"] == alone["val"]
    a, b = (LevelNet.load(tmp_path / n)[0].state_dict() for n in ("a.pt", "b.pt"))
    assert all(torch.equal(a[k], b[k]) for k in a)
    with pytest.raises(ValueError, match="examples-cache"):
        run_fit_level(FitLevelArgs(examples_shard="0/2", **args))
    with pytest.raises(ValueError, match="RANK/WORLD"):
        run_fit_level(FitLevelArgs(examples_cache=str(cache), examples_shard="two", **args))


def test_a_committed_base_is_named_by_its_file_name(tmp_path, monkeypatch) -> None:
    """A corrector's file names its base; a bare file name is a committed file (whatever the
    working folder), a path is a path, and a name that is neither resolves to nothing."""
    from activerir.models.acoustic import resolve_renderer
    from activerir.models.pretrained import ASSETS, DEFAULT_WEIGHTS

    monkeypatch.chdir(tmp_path)
    assert resolve_renderer(DEFAULT_WEIGHTS.name) == ASSETS / DEFAULT_WEIGHTS.name
    assert resolve_renderer("no-such-weights.pt") is None
    (tmp_path / "mine.pt").write_bytes(b"x")
    assert resolve_renderer("mine.pt") == Path("mine.pt")  # a local file comes first
    assert resolve_renderer(f"sub/{DEFAULT_WEIGHTS.name}") is None
