"""Where do the renderer's DRR and RT60 errors live, and do the echoes' decays fix its tail?

On a split's evaluation queries, with uniformly random contexts of ``--size`` samples (the
renderer evaluation's draws), the committed renderer's prediction is scored (STFT L1 over one
engine render, RT60 and DRR errors, each for line-of-sight and occluded pairs) as it is and
after edits of two kinds:

- oracles (privileged: they read the low-noise ground truth; a measurement of headroom, not a
  method): the truth put in a range of frames, each bin's level over a range of frames
  matched to the truth's energy, or each cell's mean magnitude matched to the truth's (the
  level corrector's cells, or its frame bands by 16 frequency bands of 500 Hz), the
  prediction's shape kept;
- levers (nothing privileged): the prediction's late decay (frames from 62 ms) tilted, per
  frequency band, towards the decay slope measured in the context's echoes (kernel-weighted
  around the source and the receiver), or towards a per-band linear calibration of the
  renderer's own slope fitted on ``--calibrate-split``.

Writes ``--out`` .json and .md; the last line printed is one JSON object.

    .venv/bin/python scripts/metric_oracles.py --split val --out results/levers/metric_oracles_val
"""
import argparse
import glob
import json
import time
from collections.abc import Callable

import numpy as np
import torch

from activerir.acoustics.spectrogram import stft_l1
from activerir.data import contexts as cx
from activerir.data.scene_data import SceneData
from activerir.evaluation.bands import line_of_sight
from activerir.evaluation.renderer_eval import score
from activerir.io import write_json_atomic, write_text_atomic
from activerir.models.acoustic import acoustic_model_from_spec
from activerir.models.level import CellGrid

#: frequency bands (bins of 62.5 Hz on the cpu profile: 0-500, 500-1500, 1500-4000, 4000+ Hz)
BIN_EDGES = (0, 8, 24, 64, 128)
#: the frames a decay slope is fitted over (62 to 403 ms) and the tilt starts at
FIT_FRAMES = (8, 52)

Edit = Callable[[dict, np.ndarray], np.ndarray]


def slopes(mag: np.ndarray) -> np.ndarray:
    """(..., F, T) magnitudes -> (..., bands) least-squares slope of the log band energy per
    frame over :data:`FIT_FRAMES`."""
    a, b = FIT_FRAMES
    tc = np.arange(b - a) - (b - a - 1) / 2
    out = []
    for lo, hi in zip(BIN_EDGES[:-1], BIN_EDGES[1:], strict=True):
        e = np.log((mag[..., lo:hi, a:b] ** 2).mean(-2) + 1e-12)
        out.append((e * tc).sum(-1) / (tc ** 2).sum())
    return np.stack(out, -1)


def tilt(pred: np.ndarray, delta: np.ndarray) -> np.ndarray:
    """``pred`` (K, 2, F, T) with its log energy after :data:`FIT_FRAMES`' start changed by
    ``delta`` (K, 2, bands) per frame."""
    out = pred.copy()
    ramp = np.clip(np.arange(pred.shape[-1]) - FIT_FRAMES[0], 0, None).astype(np.float32)
    for k, (lo, hi) in enumerate(zip(BIN_EDGES[:-1], BIN_EDGES[1:], strict=True)):
        out[:, :, lo:hi] *= np.exp(0.5 * delta[:, :, k, None, None] * ramp)
    return out


def collect(model, split: str, root: str, size: int, draws: int, num_scenes: int | None,
            scene_root: str | None, with_truth: bool = True) -> list[dict]:
    files = sorted(glob.glob(f"{root}/cpu/{split}/*.npz"))[:num_scenes]
    if not files:
        raise SystemExit(f"no scenes under {root}/cpu/{split}: build them with "
                         f"`activerir build-data --split {split} --profile cpu`")
    rows = []
    for si, f in enumerate(files):
        d = SceneData.load(f)
        q, em = cx.eval_queries(d), cx.echo_mags(d)
        gt = cx.eval_targets(d)
        los = line_of_sight(d, scene_root) if with_truth else None
        one = stft_l1(torch.as_tensor(cx.single_render_targets(d)),
                      torch.as_tensor(gt)).numpy() if with_truth else None  # per query
        for r in range(draws):
            ctx = cx.context_from_indices(d, cx.random_context_indices(d, size, 0, si, r), em)
            pred = np.asarray(model.predict(ctx, q), np.float32)
            if not with_truth:  # a calibration draw: its slopes only
                rows.append({"s_pred": slopes(pred), "s_gt": slopes(gt)})
                continue
            rows.append({"d": d, "ctx": ctx, "q": q, "pred": pred, "gt": gt, "los": los,
                         "one": one})
    return rows


def echo_decay(kernel_m: float, weight: float) -> Edit:
    def edit(row: dict, pred: np.ndarray) -> np.ndarray:
        ctx, q = row["ctx"], row["q"]
        xy = ctx.poses[:, :2]
        w = (np.exp(-0.5 * (np.linalg.norm(q.src[:, None] - xy, axis=-1) / kernel_m) ** 2) +
             np.exp(-0.5 * (np.linalg.norm(q.rcv[:, None, :2] - xy, axis=-1) / kernel_m) ** 2)
             + 1e-9)
        est = (w / w.sum(1, keepdims=True)) @ slopes(ctx.echo_mag).mean(1)  # (K, bands)
        return tilt(pred, weight * (est[:, None] - slopes(pred)))
    return edit


def calibrated(coef: list[np.ndarray], weight: float) -> Edit:
    def edit(row: dict, pred: np.ndarray) -> np.ndarray:
        s = slopes(pred)
        target = np.stack([np.polyval(c, s[..., k]) for k, c in enumerate(coef)], -1)
        return tilt(pred, weight * (target - s))
    return edit


def truth_in(a: int, b: int) -> Edit:
    def edit(row: dict, pred: np.ndarray) -> np.ndarray:
        out = pred.copy()
        out[..., a:b] = row["gt"][..., a:b]
        return out
    return edit


def energy_level(a: int, b: int) -> Edit:
    def edit(row: dict, pred: np.ndarray) -> np.ndarray:
        out = pred.copy()
        ratio = (row["gt"][..., a:b] ** 2).sum(-1) / ((pred[..., a:b] ** 2).sum(-1) + 1e-12)
        out[..., a:b] *= np.sqrt(ratio)[..., None]
        return out
    return edit


def cell_levels(f_bands: int) -> Edit:
    """Each cell's mean magnitude set to the truth's, the shape inside it kept: the level
    corrector's frame bands by ``f_bands`` frequency bands (4: its own grid)."""
    grid = CellGrid.for_profile("cpu")
    if f_bands == 4:
        f_edges = grid.f_edges
    else:
        n_freq = grid.f_edges[-1]  # bands of equal width
        f_edges = tuple(round(i * n_freq / f_bands) for i in range(f_bands + 1))

    def edit(row: dict, pred: np.ndarray) -> np.ndarray:
        out = pred.copy()
        for f0, f1 in zip(f_edges[:-1], f_edges[1:], strict=True):
            for t0, t1 in zip(grid.t_edges[:-1], grid.t_edges[1:], strict=True):
                g = row["gt"][..., f0:f1, t0:t1].mean((-2, -1), keepdims=True)
                p = pred[..., f0:f1, t0:t1].mean((-2, -1), keepdims=True)
                out[..., f0:f1, t0:t1] *= g / (p + 1e-12)
        return out
    return edit


def measure(rows: list[dict], edit: Edit) -> dict[str, float]:
    l1, one, rt, drr, los = [], [], [], [], []
    for row in rows:
        s = score(edit(row, row["pred"]), row["d"])
        l1.append(s["stft_l1"])
        one.append(row["one"])
        rt.append(s["rt60_error_s"])
        drr.append(s["drr_error_db"])
        los.append(row["los"] if row["los"] is not None else np.ones(len(s["stft_l1"]), bool))
    l1, one = np.concatenate(l1), np.concatenate(one)
    rt, drr = np.concatenate(rt), np.concatenate(drr)
    los = np.concatenate(los).astype(bool)
    # as eval-renderer: the mean error over the mean of one render's, in all and per pair kind
    out = {"over_one_render": float(l1.mean() / one.mean()),
           "over_one_render_los": float(l1[los].mean() / one[los].mean()),
           "over_one_render_occluded": float(l1[~los].mean() / one[~los].mean())}
    for name, m in (("all", np.ones_like(los)), ("los", los), ("occluded", ~los)):
        out[f"rt60_s_{name}"] = float(np.nanmean(rt[m]))
        out[f"drr_db_{name}"] = float(drr[m].mean())
    return out


def context_args(doc: str, out: str) -> argparse.ArgumentParser:
    """The options every script on these contexts takes (split, data, renderer, draws)."""
    ap = argparse.ArgumentParser(description=doc.splitlines()[0])
    ap.add_argument("--split", default="val")
    ap.add_argument("--root", default="data")
    ap.add_argument("--scene-root", default="data/cpu/scenes", help="saved scenes (occlusion)")
    ap.add_argument("--model", default="default")
    ap.add_argument("--size", type=int, default=20)
    ap.add_argument("--draws", type=int, default=2)
    ap.add_argument("--num-scenes", type=int, default=None)
    ap.add_argument("--out", default=out)
    return ap


def main() -> None:
    ap = context_args(__doc__, "results/levers/metric_oracles_val")
    ap.add_argument("--calibrate-split", default="train")
    a = ap.parse_args()
    torch.set_num_threads(1)
    t0 = time.perf_counter()
    model = acoustic_model_from_spec(a.model, "cpu")
    cal = collect(model, a.calibrate_split, a.root, a.size, 1, a.num_scenes, None, False)
    sp = np.concatenate([r["s_pred"].reshape(-1, 4) for r in cal])
    sg = np.concatenate([r["s_gt"].reshape(-1, 4) for r in cal])
    coef = [np.polyfit(sp[:, k], sg[:, k], 1) for k in range(4)]
    del cal
    rows = collect(model, a.split, a.root, a.size, a.draws, a.num_scenes, a.scene_root)
    edits: dict[str, Edit] = {"prediction": lambda row, p: p}
    for lo, hi in ((0, 2), (2, 4), (0, 4), (4, 8), (8, 16), (16, 65), (4, 65), (8, 65)):
        edits[f"oracle: truth in frames {lo}-{hi}"] = truth_in(lo, hi)
    edits["oracle: energy per bin, frames 0-4"] = energy_level(0, 4)
    edits["oracle: energy per bin, frames 4-65"] = energy_level(4, 65)
    for n in (4, 16):
        edits[f"oracle: each cell's level, {n} frequency bands"] = cell_levels(n)
    for w in (0.5, 1.0):
        edits[f"lever: echoes' decay, 2 m kernel, weight {w}"] = echo_decay(2.0, w)
        edits[f"lever: calibrated slope ({a.calibrate_split}), weight {w}"] = calibrated(coef, w)
    results = {name: measure(rows, e) for name, e in edits.items()}
    slope_err = {"renderer": float(np.mean([np.abs(slopes(r["pred"]) - slopes(r["gt"])).mean()
                                            for r in rows])),
                 "echoes, 2 m kernel": None}
    est = [echo_decay(2.0, 1.0)(r, r["pred"]) for r in rows]
    slope_err["echoes, 2 m kernel"] = float(np.mean(
        [np.abs(slopes(e) - slopes(r["gt"])).mean() for e, r in zip(est, rows, strict=True)]))
    report = {"format_version": 1, "kind": "activerir-metric-oracles", "args": vars(a),
              "scenes": len({r["d"].scene_id for r in rows}), "contexts": len(rows),
              "slope_abs_error_per_frame": slope_err,
              "calibration": [c.tolist() for c in coef], "results": results,
              "seconds": time.perf_counter() - t0}
    cols = ("over_one_render", "over_one_render_los", "over_one_render_occluded",
            "rt60_s_all", "rt60_s_los", "rt60_s_occluded", "drr_db_all", "drr_db_los",
            "drr_db_occluded")
    lines = [f"# Where the DRR and RT60 errors live ({a.split} split, {a.size} random samples, "
             f"{len(rows)} contexts, model {a.model})", "",
             f"Written by `.venv/bin/python scripts/metric_oracles.py --split {a.split} "
             f"--out {a.out}`. Oracles read the low-noise ground truth (headroom, not methods); "
             "levers read only the context.", "",
             "| edit | / one render | LOS | occluded | RT60 err (s) | RT60 LOS | RT60 occluded "
             "| DRR err (dB) | DRR LOS | DRR occluded |", "|---" * 10 + "|"]
    for name, r in results.items():
        lines.append(f"| {name} | " + " | ".join(
            f"{r[c]:.3f}" if c.startswith(("over", "rt60")) else f"{r[c]:.2f}" for c in cols)
            + " |")
    lines += ["", "Mean absolute error of the late decay slope (log energy per frame, frames "
              f"{FIT_FRAMES[0]}-{FIT_FRAMES[1]}, per band and ear): the renderer "
              f"{slope_err['renderer']:.4f}, the echoes' estimate "
              f"{slope_err['echoes, 2 m kernel']:.4f}."]
    write_json_atomic(f"{a.out}.json", report)
    write_text_atomic(f"{a.out}.md", "\n".join(lines) + "\n")
    print("\n".join(lines))
    print(json.dumps({"split": a.split, "prediction": results["prediction"],
                      "seconds": round(report["seconds"], 1)}))


if __name__ == "__main__":
    main()
