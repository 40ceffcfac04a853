"""An onset correction: re-level the frames where the route says the first sound arrives.

``scripts/drr_peaks.py`` finds the renderer's DRR error in the frames around the direct sound
(with the truth there, an oracle, DRR and STFT L1 both fall far), and that the route through
the context's seen free space puts the frame of arrival within one frame of the truth's for
most channels. This measures a method built on that, with nothing privileged at inference:

- the arrival frame ``f = round(route / c * sample_rate / hop)`` of each query, from the route
  (``activerir.models.freespace.route_lengths``) through what the context's depth views saw;
- gains fitted on the training split's evaluation queries (low-noise truth, random contexts
  of ``--size`` samples) from the query's geometry (route, straight line, detour, the
  segment's sight features, the source's direction, the arrival's offset within its frame,
  the frame itself) and the renderer's own levels there: a ridge regression on the log ratio
  of the truth's to the renderer's mean magnitude in the frames f - 1, f, f + 1 by frequency
  band and ear, and an MLP fitted on the L1 of the re-levelled magnitudes there (the
  renderer's own loss); with ``--direct`` the features also hold the levels, at the same
  frames, of the query's sound in free field (the engine's render of the same offset and
  heading with no room around it: the direct sound from the query's geometry alone), between
  a floor and a ceiling (``planes``: the direct sound and their two reflections), or in a
  proxy of the scene built from the context's depth views (``proxy``);
- the prediction multiplied by those gains (capped), scored on ``--split`` like
  ``scripts/metric_oracles.py`` (STFT L1 over one render, by pair kind, RT60 and DRR, the
  renderer evaluation's frame bands), beside the oracle that puts the truth's levels in the
  same frames (all three, and each alone), and beside the prediction with those renders put
  in the frames up to the arrival (the pairs in sight; with ``proxy`` every pair, and the
  proxy's render alone).

    .venv/bin/python scripts/onset_lever.py --split test --out results/levers/onset_lever_test

Writes ``--out`` .json and .md; the last line printed is one JSON object.
"""
import argparse
import glob
import json
import sys
import time
from pathlib import Path

import numpy as np
import torch

from activerir.acoustics.spectrogram import SAMPLE_RATE, get_profile, stft_l1
from activerir.data import contexts as cx
from activerir.data.scene_data import SceneData
from activerir.evaluation.bands import line_of_sight
from activerir.io import write_json_atomic, write_text_atomic
from activerir.models.acoustic import acoustic_model_from_spec
from activerir.models.freespace import route_lengths
from activerir.models.level import ROUTE_RES_M, SIGHT_MAX_DEPTH, _sight_features
from activerir.models.sight import horizon_scan

SPEED_OF_SOUND = 343.0
#: frequency bands of the gains (bins of 62.5 Hz on the cpu profile): 16 of equal width
N_BANDS = 16
#: frames corrected around the arrival frame
OFFSETS = (-1, 0, 1)
#: the renderer evaluation's frame bands (15.5 / 31 / 62 / 124 / 248 ms)
FRAME_BANDS = ((0, 2), (2, 4), (4, 8), (8, 16), (16, 32), (32, 65))
MAX_LOG_GAIN = 3.0
#: a pair counts as in sight when its route is at most this much longer than the straight line
LOS_RATIO = 1.05


def direct_before_arrival(pred: np.ndarray, direct: np.ndarray, frames: np.ndarray,
                          los: np.ndarray, through: int = -1) -> np.ndarray:
    """``pred`` with the free-field direct sound, bin by bin, in every frame up to
    ``frames + through`` of the pairs ``los`` marks in sight: before the first reflection
    nothing but the direct sound has arrived."""
    out = pred.copy()
    for k in np.flatnonzero(los):
        last = min(int(frames[k]) + through, pred.shape[-1] - 1)
        if last >= 0:
            out[k, ..., : last + 1] = direct[k, ..., : last + 1]
    return out


def band_edges(n_freq: int) -> np.ndarray:
    return np.round(np.linspace(0, n_freq, N_BANDS + 1)).astype(int)


def onset_levels(mag: np.ndarray, frames: np.ndarray) -> np.ndarray:
    """(K, 2, F, T) magnitudes -> (K, 2, len(OFFSETS), N_BANDS) log mean magnitude in the
    frames around each query's arrival frame (frames past the end read the last one)."""
    k, _, n_f, n_t = mag.shape
    edges = band_edges(n_f)
    out = np.empty((k, 2, len(OFFSETS), N_BANDS), np.float64)
    for i, off in enumerate(OFFSETS):
        t = np.clip(frames + off, 0, n_t - 1)
        sel = mag[np.arange(k), :, :, t]  # (K, 2, F)
        for b in range(N_BANDS):
            out[:, :, i, b] = np.log(sel[..., edges[b]:edges[b + 1]].mean(-1) + 1e-8)
    return out


def onset_bins(mag: np.ndarray, frames: np.ndarray) -> np.ndarray:
    """(K, 2, len(OFFSETS), F) magnitudes in the frames around each arrival frame (zeros
    past either end)."""
    k, _, n_f, n_t = mag.shape
    out = np.zeros((k, 2, len(OFFSETS), n_f), np.float32)
    for i, off in enumerate(OFFSETS):
        t = frames + off
        ok = np.flatnonzero((t >= 0) & (t < n_t))
        out[ok, :, i] = mag[ok, :, :, t[ok]]
    return out


class OnsetNet(torch.nn.Module):
    """An MLP from the features to log gains (2, len(OFFSETS), N_BANDS), fitted on the L1
    of the re-levelled onset magnitudes against the truth's (the renderer's own loss)."""

    def __init__(self, in_dim: int, hidden: int = 256) -> None:
        super().__init__()
        self.net = torch.nn.Sequential(
            torch.nn.Linear(in_dim, hidden), torch.nn.GELU(), torch.nn.Linear(hidden, hidden),
            torch.nn.GELU(), torch.nn.Linear(hidden, 2 * len(OFFSETS) * N_BANDS))
        torch.nn.init.zeros_(self.net[-1].weight)
        torch.nn.init.zeros_(self.net[-1].bias)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return MAX_LOG_GAIN * torch.tanh(self.net(x).view(-1, 2, len(OFFSETS), N_BANDS)
                                         / MAX_LOG_GAIN)


def fit_mlp(x: np.ndarray, p_on: np.ndarray, g_on: np.ndarray, epochs: int, seed: int = 0
            ) -> tuple[np.ndarray, np.ndarray, OnsetNet]:
    torch.manual_seed(seed)
    mu, sd = x.mean(0), x.std(0) + 1e-6
    xt = torch.as_tensor((x - mu) / sd, dtype=torch.float32)
    pt, gt = torch.as_tensor(p_on), torch.as_tensor(g_on)
    widths = np.diff(band_edges(p_on.shape[-1]))
    net = OnsetNet(x.shape[1])
    opt = torch.optim.AdamW(net.parameters(), lr=1e-3, weight_decay=1e-4)
    rng = np.random.default_rng(seed)
    for _ in range(epochs):
        for idx in np.array_split(rng.permutation(len(xt)), max(len(xt) // 256, 1)):
            g = net(xt[idx]).repeat_interleave(torch.as_tensor(widths), dim=-1)
            loss = (torch.exp(g) * pt[idx] - gt[idx]).abs().mean()
            opt.zero_grad()
            loss.backward()
            opt.step()
    return mu, sd, net


def mlp_gain(fit: tuple[np.ndarray, np.ndarray, OnsetNet], x: np.ndarray) -> np.ndarray:
    mu, sd, net = fit
    with torch.no_grad():
        return net(torch.as_tensor((x - mu) / sd, dtype=torch.float32)).numpy()


def apply_gains(pred: np.ndarray, frames: np.ndarray, log_gain: np.ndarray) -> np.ndarray:
    """``pred`` with each query's frames around its arrival scaled by exp(log_gain) (K, 2,
    len(OFFSETS), N_BANDS), capped at +-MAX_LOG_GAIN."""
    out = pred.copy()
    k, _, n_f, n_t = pred.shape
    edges = band_edges(n_f)
    g = np.exp(np.clip(log_gain, -MAX_LOG_GAIN, MAX_LOG_GAIN))
    for i, off in enumerate(OFFSETS):
        t = frames + off
        ok = (t >= 0) & (t < n_t)
        for b in range(N_BANDS):
            q = np.flatnonzero(ok)
            out[q, :, edges[b]:edges[b + 1], t[q]] *= g[q, :, i, b][..., None]
    return out


_FREE_FIELD: list = []


def free_field(q) -> np.ndarray:
    """(K, 2, F, T) magnitudes of each query's sound in free field: the engine's render of
    the same source-receiver offset and heading in the middle of a 200 x 200 x 40 m felt box,
    ears 20 m up, so nothing but the direct sound (HRTF, distance) arrives in its first
    100 ms. It needs no scene: the query's geometry alone."""
    from activerir.acoustics.engine import AcousticSimulator, EngineConfig
    from activerir.acoustics.spectrogram import stft_mag
    from activerir.scenes.scene import shoebox

    if not _FREE_FIELD:
        cfg = EngineConfig(indirect_rays=1, ray_depth=1, source_rays=1, direct_rays=100,
                           ear_height=20.0, threads=1, length=8000)
        _FREE_FIELD.append(AcousticSimulator(shoebox((200.0, 200.0, 40.0), floor="felt",
                                                     wall="felt"), cfg))
    rel = q.src[:, :2] - q.rcv[:, :2]
    src = np.column_stack([100.0 + rel, np.full(len(rel), 20.0)])
    rcv = np.column_stack([np.full((len(rel), 2), 100.0), q.rcv[:, 2]])
    return stft_mag(_FREE_FIELD[0].render(src, rcv), "cpu").numpy()


_PLANES: dict[float, object] = {}


def two_planes(q, height: float, renders: int = 4) -> np.ndarray:
    """(K, 2, F, T) mean magnitudes of ``renders`` engine renders of each query's offset and
    heading between a floor and a ceiling ``height`` apart (a 200 x 200 m room: its walls'
    echoes arrive after 0.5 s): the direct sound and the floor's and ceiling's reflections,
    from the query's geometry and the room height alone."""
    from activerir.acoustics.engine import AcousticSimulator, EngineConfig
    from activerir.acoustics.spectrogram import stft_mag
    from activerir.scenes.scene import shoebox

    key = round(float(height), 2)
    if key not in _PLANES:
        cfg = EngineConfig(indirect_rays=2000, ray_depth=3, source_rays=200, direct_rays=100,
                           threads=1, length=8000)
        _PLANES[key] = AcousticSimulator(shoebox((200.0, 200.0, key), floor="wood_floor",
                                                 wall="felt", ceiling="ceiling_plasterboard"),
                                         cfg)
    rel = q.src[:, :2] - q.rcv[:, :2]
    rcv = np.column_stack([np.full((len(rel), 2), 100.0), q.rcv[:, 2]])
    return np.mean([stft_mag(_PLANES[key].render(100.0 + rel, rcv), "cpu").numpy()
                    for _ in range(renders)], axis=0)


def proxy_render(ctx, q, height: float, cell: float = 0.2, renders: int = 2) -> np.ndarray:
    """(K, 2, F, T) mean magnitudes of ``renders`` engine renders of the queries in a proxy of
    the scene built from the context's depth views alone: every ``cell`` m floor cell where
    the views saw a surface between 0.3 m and the ceiling becomes a plaster box up to the
    highest point seen there (cells within 0.35 m of a query point or a context pose left
    out), inside a felt-walled box of the seen extent with a wooden floor and a plasterboard
    ceiling ``height`` up."""
    from activerir.acoustics.engine import AcousticSimulator, EngineConfig
    from activerir.acoustics.spectrogram import stft_mag
    from activerir.scenes.materials import label_index
    from activerir.scenes.scene import Scene, box_faces, shoebox
    from activerir.vision.camera import CameraConfig
    from activerir.vision.projection import depth_to_points

    cam = CameraConfig(size=int(ctx.depth.shape[-1]))
    pts = np.concatenate([depth_to_points(np.asarray(dep, np.float64), pose, cam, max_range=8.0)
                          for dep, pose in zip(ctx.depth, ctx.poses, strict=True)])
    pts = pts[(pts[:, 2] > 0.3) & (pts[:, 2] < height - 0.1)]
    keys = np.floor(pts[:, :2] / cell).astype(np.int64)
    uniq, inv = np.unique(keys, axis=0, return_inverse=True)
    top = np.zeros(len(uniq))
    np.maximum.at(top, inv.ravel(), pts[:, 2])
    centres = (uniq + 0.5) * cell
    keep_out = np.concatenate([q.src[:, :2], q.rcv[:, :2], np.asarray(ctx.poses)[:, :2]])
    near = np.linalg.norm(centres[:, None] - keep_out[None], axis=-1).min(axis=1) < 0.35
    uniq, top = uniq[~near], top[~near]
    every = np.concatenate([uniq * cell, (uniq + 1) * cell, keep_out])
    lo, hi = every.min(axis=0) - 1.0, every.max(axis=0) + 1.0
    shell = shoebox((float(hi[0] - lo[0]), float(hi[1] - lo[1]), float(height)),
                    floor="wood_floor", wall="felt", ceiling="ceiling_plasterboard")
    verts, faces = [shell.vertices], [shell.faces]
    n_v = len(shell.vertices)
    for (i, j), z in zip(uniq, top, strict=True):
        v, f = box_faces(np.array([i * cell - lo[0], j * cell - lo[1], 0.01]),
                         np.array([(i + 1) * cell - lo[0], (j + 1) * cell - lo[1],
                                   min(z + 0.1, height - 0.01)]))
        verts.append(v)
        faces.append(f + n_v)
        n_v += len(v)
    n_box = sum(len(f) for f in faces[1:])
    mats = (*shell.materials, "plaster")
    scene = Scene(name="proxy", vertices=np.concatenate(verts), faces=np.concatenate(faces),
                  face_label=np.concatenate([shell.face_label, np.full(
                      n_box, label_index("wall"), shell.face_label.dtype)]),
                  face_material=np.concatenate([shell.face_material, np.full(
                      n_box, len(mats) - 1, shell.face_material.dtype)]),
                  materials=mats, kind="imported", ceiling_height=float(height))
    cfg = EngineConfig(indirect_rays=500, ray_depth=3, source_rays=200, threads=1,
                       length=8000)
    src = q.src[:, :2] - lo
    rcv = np.column_stack([q.rcv[:, :2] - lo, q.rcv[:, 2]])
    with AcousticSimulator(scene, cfg) as sim:
        return np.mean([stft_mag(sim.render(src, rcv), "cpu").numpy()
                        for _ in range(renders)], axis=0)


def features(ctx, q, pred: np.ndarray, hop: int, direct: np.ndarray | None = None
             ) -> tuple[np.ndarray, np.ndarray]:
    """(K, D) features and (K,) arrival frames of the queries, from the context and the
    renderer's prediction only (and, given ``direct``, the free-field direct sound's levels
    at the arrival frames)."""
    scan = horizon_scan(torch.as_tensor(ctx.depth, dtype=torch.float32), SIGHT_MAX_DEPTH)
    route = route_lengths(ctx.poses, scan.numpy(), q.src[:, :2], q.rcv[:, :2], ROUTE_RES_M)
    straight = np.linalg.norm(q.src[:, :2] - q.rcv[:, :2], axis=1)
    arrival = route / SPEED_OF_SOUND * SAMPLE_RATE / hop
    frames = np.round(arrival).astype(int)
    sight = _sight_features(ctx.poses, scan, q)
    ang = np.arctan2(q.src[:, 1] - q.rcv[:, 1], q.src[:, 0] - q.rcv[:, 0]) - q.rcv[:, 2]
    base = onset_levels(pred, frames).reshape(len(q), -1)
    before = onset_levels(pred, np.maximum(frames - 3, 0)).reshape(len(q), 2, -1).mean(-1)
    geo = np.column_stack([np.log(route + 0.25), np.log(straight + 0.25),
                           np.log((route + 0.25) / (straight + 0.25)),
                           (route > 1.3 * straight + 0.5), sight, np.cos(ang), np.sin(ang),
                           arrival - frames, frames / 10.0, 1.0 / (route + 0.25)])
    parts = [geo, base, before]
    if direct is not None:
        parts.append(onset_levels(direct, frames).reshape(len(q), -1))
    return np.column_stack(parts).astype(np.float64), frames


def scene_rows(model, split: str, root: str, size: int, draws: int, num_scenes: int | None,
               scene_root: str, seed: int, with_direct: str = ""):
    files = sorted(glob.glob(f"{root}/cpu/{split}/*.npz"))[:num_scenes]
    if not files:
        raise SystemExit(f"no scenes under {root}/cpu/{split}: build them with "
                         f"`activerir build-data --split {split} --profile cpu`")
    for si, f in enumerate(files):
        d = SceneData.load(f)
        q, em, gt = cx.eval_queries(d), cx.echo_mags(d), cx.eval_targets(d)
        hop = get_profile(d.spec_profile).hop
        los = line_of_sight(d, scene_root)
        one = stft_l1(torch.as_tensor(cx.single_render_targets(d)), torch.as_tensor(gt)).numpy()
        direct = None
        if with_direct == "free":
            direct = free_field(q)
        elif with_direct == "planes":  # the room height: the scene file's (what depth sees)
            meta = json.loads((Path(scene_root) / f"{d.scene_id}.json").read_text())
            direct = two_planes(q, float(meta["ceiling_height"]))
        for r in range(draws):
            ctx = cx.context_from_indices(d, cx.random_context_indices(d, size, seed, si, r), em)
            pred = np.asarray(model.predict(ctx, q), np.float32)
            if with_direct == "proxy":  # a proxy of the scene from this context's views
                meta = json.loads((Path(scene_root) / f"{d.scene_id}.json").read_text())
                direct = proxy_render(ctx, q, float(meta["ceiling_height"]))
            x, frames = features(ctx, q, pred, hop, direct)
            # capped as applied: a frame before the sound arrives is near silence in both,
            # and its log ratio says nothing a gain should follow
            y = np.clip(onset_levels(gt, frames) - onset_levels(pred, frames),
                        -MAX_LOG_GAIN, MAX_LOG_GAIN)
            yield {"d": d, "pred": pred, "gt": gt, "x": x, "y": y, "frames": frames,
                   "direct": direct, "los_est": x[:, 2] < np.log(LOS_RATIO),
                   "los": los, "one": one, "p_on": onset_bins(pred, frames),
                   "g_on": onset_bins(gt, frames)}


def ridge(x: np.ndarray, y: np.ndarray, lam: float) -> tuple[np.ndarray, ...]:
    mu, sd = x.mean(0), x.std(0) + 1e-6
    z = (x - mu) / sd
    ym = y.mean(0)
    w = np.linalg.solve(z.T @ z + lam * len(z) * np.eye(z.shape[1]), z.T @ (y - ym))
    return mu, sd, w, ym


def predict_gain(fit: tuple[np.ndarray, ...], x: np.ndarray) -> np.ndarray:
    mu, sd, w, ym = fit
    return ((x - mu) / sd) @ w + ym


def _oracles():
    """scripts/metric_oracles.py, beside this script, as a module (its scoring)."""
    sys.path.insert(0, str(Path(__file__).parent))
    import metric_oracles

    return metric_oracles


def measure(rows: list[dict], preds: list[np.ndarray]) -> dict[str, float]:
    """``scripts/metric_oracles.py``'s scores of ``preds`` (one per row), and the error of each
    of :data:`FRAME_BANDS` over one render's."""
    by_row = {id(r): p for r, p in zip(rows, preds, strict=True)}
    out = _oracles().measure(rows, lambda row, _: by_row[id(row)])
    for a, b in FRAME_BANDS:
        e = sum(float(np.abs(p[..., a:b] - r["gt"][..., a:b]).sum())
                for r, p in zip(rows, preds, strict=True))
        ref = sum(float(np.abs(cx.single_render_targets(r["d"])[..., a:b]
                               - r["gt"][..., a:b]).sum()) for r in rows)
        out[f"band_{a}_{b}_over_one_render"] = e / ref
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--split", default="val")
    ap.add_argument("--fit-split", default="train")
    ap.add_argument("--root", default="data")
    ap.add_argument("--scene-root", default="data/cpu/scenes")
    ap.add_argument("--model", default="default")
    ap.add_argument("--size", type=int, default=20)
    ap.add_argument("--draws", type=int, default=2, help="contexts a scene scored")
    ap.add_argument("--fit-draws", type=int, default=2, help="contexts a fitting scene")
    ap.add_argument("--num-scenes", type=int, default=None)
    ap.add_argument("--fit-scenes", type=int, default=None)
    ap.add_argument("--lams", default="0.001,0.01,0.1", help="ridge strengths tried")
    ap.add_argument("--direct", default="", choices=("", "free", "planes", "proxy"),
                    help="add the levels of the query's sound in free field, or between a floor "
                         "and a ceiling, to the features (and try them in the onset frames)")
    ap.add_argument("--mlp-epochs", default="10,30", help="MLP fits tried (epochs)")
    ap.add_argument("--weights", default="0.5,1.0", help="shares of the fitted gain applied")
    ap.add_argument("--out", default="results/levers/onset_lever_val")
    a = ap.parse_args()
    torch.set_num_threads(1)
    t0 = time.perf_counter()
    model = acoustic_model_from_spec(a.model, "cpu")
    xs, ys, ps, gs = [], [], [], []
    for row in scene_rows(model, a.fit_split, a.root, a.size, a.fit_draws, a.fit_scenes,
                          a.scene_root, seed=1, with_direct=a.direct):
        xs.append(row["x"])
        ys.append(row["y"].reshape(len(row["x"]), -1))
        ps.append(row["p_on"])
        gs.append(row["g_on"])
    x, y = np.concatenate(xs), np.concatenate(ys)
    p_on, g_on = np.concatenate(ps), np.concatenate(gs)
    t_fit = time.perf_counter() - t0
    rows = list(scene_rows(model, a.split, a.root, a.size, a.draws, a.num_scenes,
                           a.scene_root, seed=0, with_direct=a.direct))
    res = {"split": a.split, "fit_split": a.fit_split, "fit_examples": len(x),
           "size": a.size, "variants": {}}
    res["variants"]["prediction"] = measure(rows, [r["pred"] for r in rows])
    oracle = [apply_gains(r["pred"], r["frames"], r["y"]) for r in rows]
    res["variants"]["oracle: the truth's levels at the route's arrival frames"] = \
        measure(rows, oracle)
    for i, off in enumerate(OFFSETS):  # each frame alone
        only = [np.where(np.arange(len(OFFSETS))[None, None, :, None] == i, r["y"], 0.0)
                for r in rows]
        res["variants"][f"oracle: the truth's levels at the arrival frame {off:+d} only"] = \
            measure(rows, [apply_gains(r["pred"], r["frames"], y)
                           for r, y in zip(rows, only, strict=True)])
    if a.direct:
        est = np.concatenate([r["los_est"] for r in rows])
        true = np.concatenate([r["los"] for r in rows]).astype(bool)
        res["los_estimate"] = {"accuracy": float((est == true).mean()),
                               "in_sight_share_true": float(true.mean()),
                               "precision": float(true[est].mean()) if est.any() else None}
        if a.direct == "proxy":  # the proxy knows the seen walls: every pair, and alone
            res["variants"]["the proxy's render alone"] = measure(rows, [r["direct"]
                                                                         for r in rows])
            for through in (-1, 0, 1):
                every = [np.ones(len(r["pred"]), bool) for r in rows]
                res["variants"][f"the proxy's render to the arrival frame {through:+d}, "
                                "every pair"] = measure(rows, [
                    direct_before_arrival(r["pred"], r["direct"], r["frames"], e, through)
                    for r, e in zip(rows, every, strict=True)])
        for through in (-1, 0, 1):
            for kind in ("estimated", "true"):
                preds = [direct_before_arrival(r["pred"], r["direct"], r["frames"],
                                               r["los_est"] if kind == "estimated"
                                               else r["los"].astype(bool), through)
                         for r in rows]
                name = (f"direct sound to the arrival frame {through:+d}, {kind} line of sight"
                        + (" (an oracle)" if kind == "true" else ""))
                res["variants"][name] = measure(rows, preds)
    for lam in (float(v) for v in a.lams.split(",") if v):
        fit = ridge(x, y, lam)
        resid = y - predict_gain(fit, x)
        for wgt in (float(v) for v in a.weights.split(",")):
            preds = [apply_gains(r["pred"], r["frames"], wgt * predict_gain(fit, r["x"])
                                 .reshape(r["y"].shape)) for r in rows]
            name = f"onset gains, ridge {lam:g}, weight {wgt:g}"
            res["variants"][name] = {**measure(rows, preds),
                                     "fit_residual_rms": float(np.sqrt((resid ** 2).mean()))}
    for epochs in (int(v) for v in a.mlp_epochs.split(",") if v):
        fit_m = fit_mlp(x, p_on, g_on, epochs)
        for wgt in (float(v) for v in a.weights.split(",")):
            preds = [apply_gains(r["pred"], r["frames"], wgt * mlp_gain(fit_m, r["x"]))
                     for r in rows]
            res["variants"][f"onset gains, MLP on L1, {epochs} epochs, weight {wgt:g}"] = \
                measure(rows, preds)
    res["fit_target_rms"] = float(np.sqrt(((y - y.mean(0)) ** 2).mean()))
    res["seconds"] = {"fit_data": round(t_fit, 1), "all": round(time.perf_counter() - t0, 1)}
    cols = ["over_one_render", "over_one_render_los", "over_one_render_occluded",
            *[f"band_{a}_{b}_over_one_render" for a, b in FRAME_BANDS],
            "rt60_s_all", "drr_db_all", "drr_db_los", "drr_db_occluded"]
    lines = [f"# Onset gains at the route's arrival frame ({a.split} split, {a.size} random "
             f"samples, {a.draws} contexts a scene; fitted on {a.fit_split}, {len(x)} queries)",
             "", f"Written by `.venv/bin/python scripts/onset_lever.py {' '.join(sys.argv[1:])}`. "
             "STFT L1 over one engine render (all, line of sight, occluded, then "
             "by frame band), RT60 error (s), DRR error (dB): all, line of sight, occluded. "
             f"The fit's target spread (rms log gain) is {res['fit_target_rms']:.3f}.", "",
             "| variant | " + " | ".join(c.replace("_over_one_render", "")
                                         .replace("over_one_render", "L1") for c in cols)
             + " |", "|---" * (len(cols) + 1) + "|"]
    for name, v in res["variants"].items():
        lines.append(f"| {name} | " + " | ".join(f"{v[c]:.3f}" for c in cols) + " |")
    write_json_atomic(f"{a.out}.json", res)
    write_text_atomic(f"{a.out}.md", "\n".join(lines) + "\n")
    print("\n".join(lines))
    print(json.dumps({"split": a.split, **{k: v["over_one_render"]
                                           for k, v in res["variants"].items()}}))


if __name__ == "__main__":
    main()
