"""``activerir phase-bench``: what the phase step costs, measured on a real context.

The renderer predicts magnitudes; a waveform needs a phase. For the scene's evaluation queries
this compares, against their low-noise ground truth, the STFT L1 of the predicted magnitude
with that of the |STFT| of its Griffin-Lim waveform (the ratio issue 11 bounds by 1.2), for
several iteration counts, and the ground truth's own phase as the unreachable reference. It
also times this module's torch Griffin-Lim against pyroomacoustics' on the ground-truth
renders, each in its own STFT framing, by their spectral convergence after 100 iterations.
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

import numpy as np


def phase_bench(context: str | Path, root: str | Path, iters: tuple[int, ...] = (0, 10, 30, 100)
                ) -> dict[str, Any]:
    from activerir.acoustics.metrics import waveform_from_magnitude
    from activerir.acoustics.phase import (
        griffin_lim,
        griffin_lim_pyroomacoustics,
        spectral_convergence,
    )
    from activerir.acoustics.spectrogram import stft_mag
    from activerir.data.contexts import eval_targets
    from activerir.product.explore import find_built
    from activerir.product.room import load_context

    room = load_context(context)
    m = room.meta
    data = find_built(m["scene"]["name"], m["dataset_profile"], root)
    if data is None:
        raise ValueError(f"scene {m['scene']['name']} has no built {m['dataset_profile']!r} "
                         f"dataset under {root}: its ground truth is needed")
    gt = eval_targets(data)
    pred = room.predict(data.eval_src, data.eval_rcv, waveforms=False, check=False).magnitude
    prof = room.spec_profile

    def l1(mag: np.ndarray) -> float:
        return float(np.abs(mag - gt).mean())

    base = l1(pred)
    out: dict[str, Any] = {"scene": data.scene_id, "queries": len(gt),
                           "pred_stft_l1": base, "griffin_lim": []}
    for n in iters:
        t0 = time.perf_counter()
        wave = griffin_lim(pred, prof, n_iter=n)
        dt = time.perf_counter() - t0
        err = l1(stft_mag(wave, prof).numpy())
        out["griffin_lim"].append({"iters": n, "stft_l1": err, "ratio": err / base,
                                   "seconds": round(dt, 3)})
    oracle = waveform_from_magnitude(pred, data.eval_wave.astype(np.float32), prof)
    out["gt_phase_ratio"] = l1(stft_mag(oracle, prof).numpy()) / base
    # torch vs pyroomacoustics on the same ground-truth renders (8 of them, left ear)
    waves = data.eval_wave[:8, 0].astype(np.float64)
    t0 = time.perf_counter()
    ours = griffin_lim(stft_mag(waves, prof).numpy(), prof, n_iter=100)
    t_ours = time.perf_counter() - t0
    sc_ours = spectral_convergence(ours, stft_mag(waves, prof).numpy(), prof)
    t0 = time.perf_counter()
    theirs = [griffin_lim_pyroomacoustics(w, n_iter=100) for w in waves]
    t_theirs = time.perf_counter() - t0
    sc_theirs = float(np.mean([_pra_convergence(w, y) for w, y in zip(waves, theirs,
                                                                        strict=True)]))
    out["torch_vs_pyroomacoustics"] = {
        "iters": 100, "torch_spectral_convergence": sc_ours,
        "pyroomacoustics_spectral_convergence": sc_theirs,
        "torch_s": round(t_ours, 3), "pyroomacoustics_s": round(t_theirs, 3),
        "speed_ratio": round(t_theirs / max(t_ours, 1e-9), 2)}
    return out


def _pra_convergence(x: np.ndarray, y: np.ndarray, n_fft: int = 256, hop: int = 128) -> float:
    """Spectral convergence of ``y`` against ``x`` in pyroomacoustics' framing."""
    from activerir.acoustics.phase import pra_analysis

    a, b = np.abs(pra_analysis(x, n_fft, hop)), np.abs(pra_analysis(y[: len(x)], n_fft, hop))
    k = min(len(a), len(b))
    return float(np.linalg.norm(a[:k] - b[:k])) / max(float(np.linalg.norm(a[:k])), 1e-30)
