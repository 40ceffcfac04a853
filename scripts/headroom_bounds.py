"""How far below one engine render can a predictor get on our scenes? (issue 8)

Per test scene, against the low-noise ground truth of the 60 evaluation queries, the STFT L1
(1e-3) of predictors that the headroom targets can be read against, split by frame range
(each range's share of the whole-spectrogram mean, so the ranges add up to it):

- ``single``: one engine render of the query (the headroom benchmark's reference);
- ``single_smoothed``: that render box-filtered over 9 frequency bins and 3 frames (one render,
  denoised: still the query's own engine run);
- ``pool_knn10``: privileged dense data, the mean of the 10 renders of the scene's 1,000-query
  training pool nearest the query in (source, receiver, heading);
- ``distance_bins``: privileged, the mean ground truth of the scene's evaluation queries in the
  query's 1.5 m distance bin;
- ``fsrir20``: the committed FS-RIR on uniformly random 20-sample contexts (``--draws`` each);
- ``naf_dense`` (first ``--naf-scenes`` scenes): NAF fitted on the scene's dense pool;
- ``gt_smoothed``: the ground truth itself box-filtered over 5 bins and 3 frames (how smooth the
  target is).

Writes ``--out`` .json and .md; the last line printed is one JSON object.

    .venv/bin/python scripts/headroom_bounds.py --num-scenes 12 --naf-scenes 4 \
        --out results/levers/headroom_bounds
"""
import argparse
import json
import time

import numpy as np
import torch
from scipy.ndimage import uniform_filter
from scipy.spatial import cKDTree

from activerir.acoustics.spectrogram import stft_mag
from activerir.data.build import load_split
from activerir.data.contexts import (
    context_from_indices,
    echo_mags,
    eval_queries,
    eval_targets,
    random_context_indices,
    single_render_targets,
)
from activerir.evaluation.renderer_eval import model_factory
from activerir.io import write_json_atomic, write_text_atomic

RANGES = ((0, 2), (2, 4), (4, 8), (8, 16), (16, 32), (32, None))


def by_range(pred: np.ndarray, gt: np.ndarray) -> np.ndarray:
    """Each frame range's share of the mean |pred - gt| (they add up to the whole mean)."""
    t = gt.shape[-1]
    err = np.abs(pred - gt, dtype=np.float32).mean(axis=(0, 1, 2), dtype=np.float64)  # (T,)
    return np.array([err[a:b if b else t].sum() / t for a, b in RANGES])


def pose_features(src: np.ndarray, rcv: np.ndarray) -> np.ndarray:
    return np.column_stack([src, rcv[:, :2], 0.5 * np.cos(rcv[:, 2]), 0.5 * np.sin(rcv[:, 2])])


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--root", default="data")
    p.add_argument("--num-scenes", type=int, default=12)
    p.add_argument("--draws", type=int, default=2)
    p.add_argument("--naf-scenes", type=int, default=0)
    p.add_argument("--naf-steps", type=int, default=3000)
    p.add_argument("--threads", type=int, default=1)
    p.add_argument("--out", default="results/levers/headroom_bounds")
    a = p.parse_args()
    torch.set_num_threads(a.threads)
    _, fsrir = model_factory("default", "cpu")
    _, naf = model_factory("naf-dense", "cpu", naf_steps=a.naf_steps)
    scenes = {}
    for si, d in enumerate(load_split("test", "cpu", a.root, a.num_scenes)):
        t0 = time.perf_counter()
        gt, one, q = eval_targets(d), single_render_targets(d), eval_queries(d)
        row = {"single": by_range(one, gt),
               "single_smoothed": by_range(uniform_filter(one, size=(1, 1, 9, 3)), gt),
               "gt_smoothed": by_range(uniform_filter(gt, size=(1, 1, 5, 3)), gt)}
        pool = stft_mag(d.pool_wave.astype(np.float32), d.spec_profile).numpy()
        _, nn = cKDTree(pose_features(d.pool_src, d.pool_rcv)).query(
            pose_features(d.eval_src, d.eval_rcv), k=10)
        row["pool_knn10"] = by_range(pool[nn].mean(1), gt)
        dist = np.linalg.norm(d.eval_src - d.eval_rcv[:, :2], axis=1)
        bins = (dist / 1.5).astype(int)
        binned = np.empty_like(gt)
        for b in np.unique(bins):
            binned[bins == b] = gt[bins == b].mean(0)
        row["distance_bins"] = by_range(binned, gt)
        mags, model = echo_mags(d), fsrir(d, None)
        row["fsrir20"] = np.mean([by_range(model.predict(context_from_indices(
            d, random_context_indices(d, 20, 0, si, r), mags), q), gt)
            for r in range(a.draws)], axis=0)
        if si < a.naf_scenes:
            row["naf_dense"] = by_range(naf(d, None).predict(None, q), gt)
        scenes[d.scene_id] = {k: (v * 1e3).round(4).tolist() for k, v in row.items()}
        print(d.scene_id, f"{time.perf_counter() - t0:.0f} s",
              {k: round(float(sum(v)), 3) for k, v in scenes[d.scene_id].items()}, flush=True)
    names = list(next(iter(scenes.values())))
    summary = {}
    for k in names:
        have = [s[k] for s in scenes.values() if k in s]
        ref = [s["single"] for s in scenes.values() if k in s]
        total = float(np.mean([sum(v) for v in have]))
        summary[k] = {"scenes": len(have), "stft_l1": round(total, 3),
                      "over_single": round(total / float(np.mean([sum(v) for v in ref])), 3),
                      "by_range": np.mean(have, axis=0).round(3).tolist()}
    out = {"ranges": [f"{a_}-{b_ or 'end'}" for a_, b_ in RANGES], "summary": summary,
           "scenes": scenes, "args": vars(a)}
    write_json_atomic(f"{a.out}.json", out)
    lines = ["| predictor | scenes | STFT L1 (1e-3) | / one render (same scenes) | "
             + " | ".join(f"frames {r}" for r in out["ranges"]) + " |",
             "|" + " --- |" * (4 + len(RANGES))]
    for k, s in summary.items():
        lines.append(f"| {k} | {s['scenes']} | {s['stft_l1']:.3f} | {s['over_single']:.3f} | "
                     + " | ".join(f"{v:.3f}" for v in s["by_range"]) + " |")
    write_text_atomic(f"{a.out}.md", "\n".join(lines) + "\n")
    print("\n".join(lines))
    print(json.dumps({k: s["over_single"] for k, s in summary.items()}))


if __name__ == "__main__":
    main()
