"""How much of the renderer's DRR error is where its waveform puts the direct sound?

The DRR (``activerir.acoustics.metrics.drr``) splits each channel at its own direct-path peak
plus 3 ms. A prediction (its magnitude with the truth's phase) whose first frames are too weak
or too strong can have that peak found elsewhere than the truth's, and then the two DRRs
compare different windows. On a split's evaluation queries, with the renderer evaluation's
random contexts (``scripts/metric_oracles.py``'s draws), this reports, for line-of-sight and
occluded pairs: the DRR error as scored, the signed error (prediction minus truth), the error
with the prediction split at the truth's peak instead (a diagnosis, not a metric: it reads the
truth), the share of channels whose peaks differ by more than 1 ms, and the early (to the peak
+ 3 ms) and late energies' signed errors in dB. Then two measures of what an onset-aware
renderer could gain: the prediction with the truth put in the three frames around the truth's
direct-sound peak (an oracle), and how often the frame of arrival that the route through the
context's seen free space implies (its length over the speed of sound; nothing privileged) is
within one frame of the truth's.

    .venv/bin/python scripts/drr_peaks.py --split test --out results/levers/drr_peaks_test

Writes ``--out`` .json and .md; the last line printed is one JSON object.
"""
import json
import sys
import time
from pathlib import Path

import numpy as np
import torch

from activerir.acoustics.metrics import DIRECT_MS, direct_peak, waveform_from_magnitude
from activerir.acoustics.spectrogram import SAMPLE_RATE
from activerir.io import write_json_atomic, write_text_atomic
from activerir.models.acoustic import acoustic_model_from_spec


def _oracles():
    """scripts/metric_oracles.py, beside this script, as a module (its contexts, scenes)."""
    sys.path.insert(0, str(Path(__file__).parent))
    import metric_oracles

    return metric_oracles


def split_db(h: np.ndarray, at: int) -> tuple[float, float]:
    """(early, late) energies of one channel in dB, split after sample ``at``."""
    e = h.astype(np.float64) ** 2
    floor = 1e-10 * e.sum() + 1e-30
    return 10 * np.log10(e[:at].sum() + floor), 10 * np.log10(e[at:].sum() + floor)


#: speed of sound (m/s) for the route's arrival time
SPEED_OF_SOUND = 343.0


def onset_frames(gt_wave: np.ndarray, hop: int) -> np.ndarray:
    """(K, 2) the frame (centred STFT: frame t centred on sample t * hop) of each channel's
    direct-sound peak."""
    return np.array([[round(direct_peak(h) / hop) for h in item] for item in gt_wave])


def truth_at_onset(pred: np.ndarray, gt: np.ndarray, frames: np.ndarray) -> np.ndarray:
    """``pred`` (K, 2, F, T) with the truth in the three frames around each onset frame."""
    out = pred.copy()
    n_t = pred.shape[-1]
    for k, ear in np.ndindex(frames.shape):
        lo, hi = max(frames[k, ear] - 1, 0), min(frames[k, ear] + 2, n_t)
        out[k, ear, :, lo:hi] = gt[k, ear, :, lo:hi]
    return out


def channel_rows(pred_wave: np.ndarray, gt_wave: np.ndarray, los: np.ndarray) -> list[dict]:
    after = int(round(DIRECT_MS * 1e-3 * SAMPLE_RATE)) + 1
    out = []
    for k in range(len(pred_wave)):
        for ear in range(pred_wave.shape[1]):
            p, g = pred_wave[k, ear], gt_wave[k, ear]
            pp, gp = direct_peak(p), direct_peak(g)
            pe, pl = split_db(p, pp + after)
            ge, gl = split_db(g, gp + after)
            xe, xl = split_db(p, gp + after)  # the prediction split at the truth's peak
            out.append({"los": bool(los[k]), "signed": (pe - pl) - (ge - gl),
                        "at_truth_peak": (xe - xl) - (ge - gl),
                        "peak_off_ms": abs(pp - gp) * 1e3 / SAMPLE_RATE,
                        "early_db": xe - ge, "late_db": xl - gl})
    return out


def summary(rows: list[dict]) -> dict[str, float]:
    s = np.array([r["signed"] for r in rows])
    t = np.array([r["at_truth_peak"] for r in rows])
    return {"channels": len(rows), "drr_error_db": float(np.abs(s).mean()),
            "signed_db": float(s.mean()), "at_truth_peak_db": float(np.abs(t).mean()),
            "at_truth_peak_signed_db": float(t.mean()),
            "peak_moved_share": float(np.mean([r["peak_off_ms"] > 1.0 for r in rows])),
            "early_signed_db": float(np.mean([r["early_db"] for r in rows])),
            "late_signed_db": float(np.mean([r["late_db"] for r in rows]))}


def main() -> None:
    mo = _oracles()
    a = mo.context_args(__doc__, "results/levers/drr_peaks_val").parse_args()
    torch.set_num_threads(1)
    t0 = time.perf_counter()
    model = acoustic_model_from_spec(a.model, "cpu")
    from activerir.acoustics.spectrogram import get_profile, stft_l1
    from activerir.models.freespace import route_lengths
    from activerir.models.level import ROUTE_RES_M, SIGHT_MAX_DEPTH
    from activerir.models.sight import horizon_scan

    rows, oracle_rows, l1, l1_oracle, one, hits = [], [], [], [], [], []
    for row in mo.collect(model, a.split, a.root, a.size, a.draws, a.num_scenes, a.scene_root):
        d, q, ctx = row["d"], row["q"], row["ctx"]
        hop = get_profile(d.spec_profile).hop
        gt_wave = d.eval_wave.astype(np.float32)
        pred = np.asarray(waveform_from_magnitude(row["pred"], gt_wave, d.spec_profile))
        gt = np.asarray(waveform_from_magnitude(row["gt"], gt_wave, d.spec_profile))
        rows += channel_rows(pred, gt, row["los"])
        frames = onset_frames(gt, hop)
        fixed = truth_at_onset(row["pred"], row["gt"], frames)
        oracle_rows += channel_rows(np.asarray(waveform_from_magnitude(
            fixed, gt_wave, d.spec_profile)), gt, row["los"])
        gt_mag = torch.as_tensor(row["gt"])
        l1.append(stft_l1(torch.as_tensor(row["pred"]), gt_mag).numpy())
        l1_oracle.append(stft_l1(torch.as_tensor(fixed), gt_mag).numpy())
        one.append(row["one"])
        scan = horizon_scan(torch.as_tensor(ctx.depth, dtype=torch.float32),
                            SIGHT_MAX_DEPTH).numpy()
        route = route_lengths(ctx.poses, scan, q.src[:, :2], q.rcv[:, :2], ROUTE_RES_M)
        est = np.round(route / SPEED_OF_SOUND * SAMPLE_RATE / hop)
        for k, ear in np.ndindex(frames.shape):
            hits.append({"los": bool(row["los"][k]),
                         "hit": bool(abs(frames[k, ear] - est[k]) <= 1)})
    l1, l1_oracle, one = np.concatenate(l1), np.concatenate(l1_oracle), np.concatenate(one)

    def hit_share(sel: list[dict]) -> float:
        return float(np.mean([h["hit"] for h in sel])) if sel else float("nan")
    res = {"split": a.split, "model": a.model, "size": a.size, "draws": a.draws,
           "all": summary(rows), "los": summary([r for r in rows if r["los"]]),
           "occluded": summary([r for r in rows if not r["los"]]),
           "oracle_at_onset": {name: summary([r for r in oracle_rows if keep(r)])
                               for name, keep in (("all", lambda r: True),
                                                  ("los", lambda r: r["los"]),
                                                  ("occluded", lambda r: not r["los"]))},
           "over_one_render": float(l1.mean() / one.mean()),
           "oracle_at_onset_over_one_render": float(l1_oracle.mean() / one.mean()),
           "route_onset_within_one_frame": {
               "all": hit_share(hits), "los": hit_share([h for h in hits if h["los"]]),
               "occluded": hit_share([h for h in hits if not h["los"]])},
           "seconds": round(time.perf_counter() - t0, 1)}
    lines = [f"# The DRR error and the direct-sound peak ({a.split} split, {a.size} random "
             f"samples, {a.draws} contexts a scene, model {a.model})", "",
             f"Written by `.venv/bin/python scripts/drr_peaks.py --split {a.split} --out "
             f"{a.out}`. Per channel; signed: prediction minus truth. \"At the truth's peak\" "
             "splits the prediction where the truth's direct window ends (a diagnosis: it "
             "reads the truth).", "",
             "| pairs | channels | DRR error (dB) | signed | at the truth's peak | signed | "
             "peak moved > 1 ms | early energy (dB, signed) | late energy |",
             "|---|---|---|---|---|---|---|---|---|"]
    for name in ("all", "los", "occluded"):
        s = res[name]
        lines.append(f"| {name} | {s['channels']} | {s['drr_error_db']:.2f} | "
                     f"{s['signed_db']:+.2f} | {s['at_truth_peak_db']:.2f} | "
                     f"{s['at_truth_peak_signed_db']:+.2f} | {s['peak_moved_share']:.2f} | "
                     f"{s['early_signed_db']:+.2f} | {s['late_signed_db']:+.2f} |")
    lines += ["", "With the truth in the three frames around its direct-sound peak (an oracle; "
              f"STFT L1 {res['over_one_render']:.3f} -> "
              f"{res['oracle_at_onset_over_one_render']:.3f} of one render):", "",
              "| pairs | DRR error (dB) | signed | early energy (dB, signed) |",
              "|---|---|---|---|"]
    for name, s in res["oracle_at_onset"].items():
        lines.append(f"| {name} | {s['drr_error_db']:.2f} | {s['signed_db']:+.2f} | "
                     f"{s['early_signed_db']:+.2f} |")
    hit = res["route_onset_within_one_frame"]
    lines += ["", "The frame of arrival from the route through the context's seen free space "
              f"within one frame of the truth's: {hit['all']:.2f} of the channels "
              f"(line of sight {hit['los']:.2f}, occluded {hit['occluded']:.2f})."]
    write_json_atomic(Path(a.out).with_suffix(".json"), res)
    write_text_atomic(Path(a.out).with_suffix(".md"), "\n".join(lines) + "\n")
    print("\n".join(lines))
    print(json.dumps(res))


if __name__ == "__main__":
    main()
