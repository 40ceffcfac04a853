"""``activerir eval-renderer``: how well an acoustic model predicts RIRs from a context.

Errors are against the low-noise ground truth (the mean of many independent renders, see
:mod:`activerir.acoustics.clean`). Contexts are fixed and seeded: drawn uniformly without
replacement over a scene's echo poses (the paper's "random with floorplan" setting), for each
requested context size; the queries are the scene's 60 evaluation queries. Reported per context
size: STFT L1 (mean and median over queries), RT60, DRR and C50 errors, the engine's noise
floor, and a per-scene breakdown.

The waveform metrics compare waveforms made with one phase, the stored render's: the
prediction's magnitude with it, against the low-noise ground truth's magnitude with it. Scoring
them against the single render's own waveform instead measured mostly that render's noise (a
second render's DRR error was 6.0 dB against it); on the first 6 test scenes with 20 random
samples the committed FS-RIR's DRR error was 8.33 dB against the single render and 6.84 dB
against the low-noise one (the nearest echo's 7.80 and 7.72).
"""

from __future__ import annotations

import statistics
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from activerir.acoustics.spectrogram import stft_l1, stft_mag
from activerir.data.acoustic_model import AcousticModel, Context
from activerir.data.contexts import (
    context_from_indices,
    echo_mags,
    eval_queries,
    eval_targets,
    random_context_indices,
    single_render_targets,
)
from activerir.data.scene_data import SceneData

#: builds the model for one scene (NAF is fitted per scene and per context)
ModelFactory = Callable[[SceneData, Context | None], AcousticModel]
#: model specs besides checkpoint paths
BUILTIN_MODELS = ("default", "nearest", "mean", "naf-context", "naf-dense")


def score(pred_mag: np.ndarray, d: SceneData, waveform_metrics: bool = True
          ) -> dict[str, np.ndarray]:
    """Per-query errors of predicted magnitudes (K, 2, F, T) against the evaluation queries."""
    gt_wave = d.eval_wave.astype(np.float32)  # the phase for the waveform metrics
    gt = torch.as_tensor(eval_targets(d))  # the low-noise ground truth (magnitudes)
    pred = torch.as_tensor(pred_mag, dtype=torch.float32)
    out = {"stft_l1": stft_l1(pred, gt).numpy()}
    if waveform_metrics:
        from activerir.acoustics.metrics import (
            c50_error,
            drr_error,
            rt60_error,
            waveform_from_magnitude,
        )

        wave = waveform_from_magnitude(pred, gt_wave, d.spec_profile)
        wave = np.asarray(wave, dtype=np.float32)
        gt_cut = waveform_from_magnitude(gt, gt_wave, d.spec_profile)  # low-noise, same phase
        out["rt60_error_s"] = np.asarray(rt60_error(wave, gt_cut))
        out["drr_error_db"] = np.asarray(drr_error(wave, gt_cut))
        out["c50_error_db"] = np.asarray(c50_error(wave, gt_cut))
    return out


def noise_floor(d: SceneData) -> float:
    """STFT L1 between two single engine renders of the evaluation queries."""
    a = stft_mag(d.noise_wave.astype(np.float32), d.spec_profile)
    b = stft_mag(d.eval_wave.astype(np.float32), d.spec_profile)
    return float(stft_l1(a, b).mean())


def single_render_error(d: SceneData) -> float:
    """STFT L1 of one engine render to the low-noise ground truth: the error of "render once
    more" as a predictor, which a renderer with a good context should beat."""
    return float(stft_l1(torch.as_tensor(single_render_targets(d)),
                         torch.as_tensor(eval_targets(d))).mean())


def noise_floor_metrics(d: SceneData) -> dict[str, float]:
    """The engine's noise floor for every metric: a second render of the evaluation queries
    scored as a prediction (its magnitude with the first render's phase, as renderers are)."""
    errs = score(stft_mag(d.noise_wave.astype(np.float32), d.spec_profile).numpy(), d)
    return {k: _finite_mean(v) for k, v in errs.items()}


def _finite_mean(v: np.ndarray) -> float:
    """Mean over the finite entries (RT60 fits fail on some RIRs); nan if none is."""
    v = np.asarray(v, dtype=float)
    ok = np.isfinite(v)
    return float(v[ok].mean()) if ok.any() else float("nan")


@dataclass(frozen=True)
class EvalSettings:
    context_sizes: tuple[int, ...] = (1, 2, 5, 10, 20, 40, 80)
    contexts_per_scene: int = 3
    seed: int = 0
    waveform_metrics: bool = True
    scene_root: str | None = None  # saved scenes, for line of sight (evaluation only)


def evaluate(factory: ModelFactory, scenes: list[SceneData], settings: EvalSettings,
             name: str = "model", progress: bool = True) -> dict[str, object]:
    """Evaluate a model on ``scenes``; returns a JSON-able report."""
    from tqdm import tqdm

    per_size: dict[int, dict[str, list[float]]] = {}
    per_scene: dict[str, dict[int, float]] = {}
    floors = {d.scene_id: noise_floor(d) for d in scenes}
    singles = {d.scene_id: single_render_error(d) for d in scenes}
    residuals = {d.scene_id: float(d.eval_clean.residual().mean()) for d in scenes}
    floor_metrics = ({d.scene_id: noise_floor_metrics(d) for d in scenes}
                     if settings.waveform_metrics else {})
    from activerir.evaluation.bands import band_names, band_shares, frame_edges, line_of_sight

    edges = frame_edges(scenes[0].spec_profile)
    bands: dict[int, list[np.ndarray]] = {}
    single_bands = {d.scene_id: band_shares(single_render_targets(d), eval_targets(d), edges)
                    for d in scenes}
    sight = {d.scene_id: line_of_sight(d, settings.scene_root) for d in scenes}
    total = len(scenes) * len(settings.context_sizes) * settings.contexts_per_scene
    bar = tqdm(total=total, desc=f"eval {name}", disable=not progress)
    t0 = time.perf_counter()
    for si, d in enumerate(scenes):
        q = eval_queries(d)
        echo_mag = echo_mags(d)
        gt = eval_targets(d)
        for size in settings.context_sizes:
            vals: dict[str, list[float]] = per_size.setdefault(size, {})
            scene_l1 = []
            for r in range(settings.contexts_per_scene):
                idx = random_context_indices(d, size, settings.seed, si, r)
                ctx = context_from_indices(d, idx, echo_mag)
                model = factory(d, ctx)
                pred = model.predict(ctx, q)
                errs = score(pred, d, settings.waveform_metrics)
                bands.setdefault(size, []).append(band_shares(pred, gt, edges))
                if sight[d.scene_id] is not None:
                    vals.setdefault("line_of_sight", []).extend(sight[d.scene_id].tolist())
                for k, v in errs.items():
                    vals.setdefault(k, []).extend(np.asarray(v, dtype=float).tolist())
                scene_l1.append(float(errs["stft_l1"].mean()))
                bar.update()
            per_scene.setdefault(d.scene_id, {})[size] = float(np.mean(scene_l1))
    bar.close()
    rows = []
    for size, vals in per_size.items():
        l1 = np.asarray(vals["stft_l1"])
        row = {"context_size": size, "stft_l1_mean": float(l1.mean()),
               "stft_l1_median": float(np.median(l1))}
        for k in ("rt60_error_s", "drr_error_db", "c50_error_db"):
            if k in vals:
                v = np.asarray(vals[k], dtype=float)
                ok = np.isfinite(v)  # RT60 fails on a prediction with no decay to fit
                row[k] = float(v[ok].mean()) if ok.any() else float("nan")
                row[k.rsplit("_", 1)[0] + "_valid"] = float(ok.mean())
        b = np.concatenate(bands[size])  # (queries x draws, bands)
        one = np.concatenate([np.tile(single_bands[d.scene_id], (settings.contexts_per_scene, 1))
                              for d in scenes])
        row["bands"] = dict(zip(band_names(edges), b.mean(0).tolist(), strict=True))
        row["band_ratio_to_single"] = dict(zip(band_names(edges),
                                               (b.mean(0) / one.mean(0)).tolist(), strict=True))
        row["ratio_to_single"] = float(b.sum(1).mean() / one.sum(1).mean())
        if "line_of_sight" in vals and len(vals["line_of_sight"]) == len(l1):
            los = np.asarray(vals["line_of_sight"], bool)
            for g, m in (("line_of_sight", los), ("occluded", ~los)):
                row[f"stft_l1_{g}"] = float(l1[m].mean()) if m.any() else float("nan")
                row[f"ratio_to_single_{g}"] = float(b[m].sum(1).mean() / one[m].sum(1).mean()) \
                    if m.any() else float("nan")
        rows.append(row)
    return {
        "model": name, "scenes": [d.scene_id for d in scenes],
        "settings": settings.__dict__,
        "noise_floor_stft_l1": float(statistics.mean(floors.values())),
        "noise_floor_per_scene": floors,
        "single_render_stft_l1": float(statistics.mean(singles.values())),
        "gt_residual_stft_l1": float(statistics.mean(residuals.values())),
        "noise_floor_metrics": {k: _finite_mean(np.array([m[k] for m in floor_metrics.values()]))
                                for k in next(iter(floor_metrics.values()), {})},
        "rows": rows, "per_scene": per_scene,
        "seconds": time.perf_counter() - t0,
    }


def markdown_table(reports: list[dict[str, object]]) -> str:
    """One markdown table: a row per (model, context size)."""
    head = ("| model | context | STFT L1 mean (1e-3) | median (1e-3) | RT60 err (s) | "
            "DRR err (dB) | C50 err (dB) |\n|---|---|---|---|---|---|---|")
    lines = [head]
    for rep in reports:
        for r in rep["rows"]:  # type: ignore[union-attr]
            def f(k: str, scale: float = 1.0, nd: int = 3, r: dict = r) -> str:
                return f"{r[k] * scale:.{nd}f}" if k in r else "-"

            rt60 = f("rt60_error_s")
            if r.get("rt60_error_valid", 1.0) < 0.995:  # RT60 fits that failed are left out
                rt60 += f" ({r['rt60_error_valid']:.0%} fit)"
            lines.append(f"| {rep['model']} | {r['context_size']} | {f('stft_l1_mean', 1e3, 2)} "
                         f"| {f('stft_l1_median', 1e3, 2)} | {rt60} | "
                         f"{f('drr_error_db', nd=2)} | {f('c50_error_db', nd=2)} |")
    floor = reports[0]["noise_floor_stft_l1"] if reports else float("nan")
    lines.append(f"\nengine noise floor (STFT L1 between two renders): {floor * 1e3:.2f} e-3")
    if reports and "single_render_stft_l1" in reports[0]:
        lines.append(f"one engine render against the low-noise ground truth: "
                     f"{float(reports[0]['single_render_stft_l1']) * 1e3:.2f} e-3; the ground "
                     f"truth's own remaining noise: "
                     f"{float(reports[0]['gt_residual_stft_l1']) * 1e3:.2f} e-3")
    fm = reports[0].get("noise_floor_metrics", {}) if reports else {}
    if fm:
        lines.append(f"engine noise floor of the other metrics (a second render scored as a "
                     f"prediction): RT60 {fm['rt60_error_s']:.3f} s, DRR "
                     f"{fm['drr_error_db']:.2f} dB, C50 {fm['c50_error_db']:.2f} dB")
    return "\n".join(lines) + "\n\n" + band_table(reports)


def band_table(reports: list[dict[str, object]]) -> str:
    """Where the error lives: per (model, context size), STFT L1 over one engine render's in
    all, for line-of-sight and occluded pairs, and each frame band's share over one render's."""
    rows = [r for rep in reports for r in rep["rows"]]  # type: ignore[union-attr]
    if not rows or "bands" not in rows[0]:
        return ""
    names = list(rows[0]["bands"])
    head = ("| model | context | / one render | line of sight | occluded | "
            + " | ".join(names) + " |")
    lines = ["Error over one engine render's (below 1: better than rendering once more), "
             "in all, by pair and by frame band (each band's share of the STFT L1):", "",
             head, "|" + "---|" * (head.count("|") - 1)]
    for rep in reports:
        for r in rep["rows"]:  # type: ignore[union-attr]
            los = r.get("ratio_to_single_line_of_sight", float("nan"))
            occ = r.get("ratio_to_single_occluded", float("nan"))
            bands = " | ".join(f"{v:.2f}" for v in r["band_ratio_to_single"].values())
            lines.append(f"| {rep['model']} | {r['context_size']} | {r['ratio_to_single']:.3f} "
                         f"| {los:.3f} | {occ:.3f} | {bands} |")
    return "\n".join(lines)


def plot_reports(reports: list[dict[str, object]], out: str | Path) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from activerir.io import save_figure_atomic

    fig, ax = plt.subplots(figsize=(6, 4))
    for rep in reports:
        rows = rep["rows"]  # type: ignore[assignment]
        xs = [r["context_size"] for r in rows]
        ax.plot(xs, [r["stft_l1_mean"] * 1e3 for r in rows], "o-", label=str(rep["model"]))
    if reports:
        ax.axhline(float(reports[0]["noise_floor_stft_l1"]) * 1e3, color="gray", ls="--",
                   label="engine noise floor")
    ax.set_xscale("log")
    ax.set_xlabel("context size (samples)")
    ax.set_ylabel("STFT L1 (1e-3)")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    return save_figure_atomic(fig, out)


def model_factory(spec: str, data_profile_spec: str, naf_preset: str = "cpu",
                  naf_steps: int | None = None) -> tuple[str, ModelFactory]:
    """(display name, factory) for a model spec: a checkpoint path or a built-in name."""
    if spec == "nearest":
        from activerir.env.models import NearestEchoModel

        m = NearestEchoModel(spec_profile=data_profile_spec)
        return "nearest echo", lambda d, c: m
    if spec == "mean":
        from activerir.models.baselines import MeanEchoModel

        mm = MeanEchoModel(spec_profile=data_profile_spec)
        return "mean echo", lambda d, c: mm
    if spec in ("naf-context", "naf-dense"):
        from activerir.acoustics.spectrogram import stft_mag
        from activerir.models.naf import NAFConfig, fit_naf

        cfg = NAFConfig.preset_config(naf_preset, spec_profile=data_profile_spec)
        dense_cache: dict[str, AcousticModel] = {}

        def naf(d: SceneData, c: Context | None) -> AcousticModel:
            lo, hi = d.nodes.min(0) - 1.0, d.nodes.max(0) + 1.0
            bounds = (float(lo[0]), float(lo[1]), float(hi[0]), float(hi[1]))
            if spec == "naf-dense":
                if d.scene_id not in dense_cache:
                    mag = stft_mag(d.pool_wave.astype(np.float32), d.spec_profile).numpy()
                    dense_cache[d.scene_id] = fit_naf(d.pool_src, d.pool_rcv, mag, bounds, cfg,
                                                      steps=naf_steps)
                return dense_cache[d.scene_id]
            assert c is not None
            return fit_naf(c.poses[:, :2], c.poses, c.echo_mag, bounds, cfg, steps=naf_steps)

        return f"NAF ({'dense pool' if spec == 'naf-dense' else 'context echoes'})", naf
    from activerir.models.acoustic import acoustic_model_from_spec
    from activerir.models.level import LevelCorrectedModel

    try:  # as eval-agents and the reward
        model = acoustic_model_from_spec(spec, data_profile_spec)
    except ValueError as exc:
        raise SystemExit(f"{exc} (or one of {', '.join(BUILTIN_MODELS)})") from None
    if isinstance(model, LevelCorrectedModel):
        return f"FS-RIR + level ({Path(spec).stem if spec != 'default' else 'default'})", \
            lambda d, c: model
    path = resolve_weights_path(spec)
    # a run's best.pt / last.pt by its run folder, a published file by its own name
    name = path.parent.name if path.stem in ("best", "last") and path.parent.name else path.stem
    return f"FS-RIR ({name})", lambda d, c: model


def resolve_weights_path(spec: str) -> Path:
    from activerir.models.pretrained import resolve_weights

    path = resolve_weights("default" if spec == "fsrir" else spec)
    assert path is not None  # acoustic_model_from_spec loaded it
    return path
