"""Where a renderer's error lives: STFT L1 by frame band, and for line-of-sight against
occluded source-receiver pairs.

Each frame band's figure is its *share* of the whole-spectrogram mean (the bands add up to the
STFT L1), so a band's ratio to one engine render's share says whether the renderer beats one
more render there. Frame bands follow the time edges of 15.5, 31, 62, 124 and 248 ms (frames
0-2, 2-4, 4-8, 8-16, 16-32 and 32-end of the cpu profile): the first two hold the direct sound
and first reflections, the rest the reverberant tail. Line of sight is taken from the scene
mesh (for evaluation only; no renderer sees it): the segment between source and receiver at
ear height crosses no surface.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import numpy as np

from activerir.data.acoustic_model import AcousticModel
from activerir.data.contexts import (
    context_from_indices,
    echo_mags,
    eval_queries,
    eval_targets,
    random_context_indices,
    single_render_targets,
)
from activerir.data.scene_data import SceneData
from activerir.scenes.scene import Scene

EAR_HEIGHT = 1.5


def frame_edges(profile: str) -> tuple[int, ...]:
    """Frame indices of the band edges (the last is the frame count): the level corrector's
    frame bands (:data:`activerir.models.level.TIME_EDGES_MS`)."""
    from activerir.models.level import CellGrid

    return CellGrid.for_profile(profile).t_edges


def band_names(edges: tuple[int, ...]) -> list[str]:
    return [f"frames {a}-{b}" for a, b in zip(edges[:-1], edges[1:], strict=True)]


def band_shares(pred: np.ndarray, gt: np.ndarray, edges: tuple[int, ...]) -> np.ndarray:
    """(K, bands) each frame band's share of each query's mean |pred - gt| (rows add up to
    the query's STFT L1)."""
    err = np.abs(np.asarray(pred, np.float32) - gt).mean(axis=(1, 2), dtype=np.float64)  # (K,T)
    t = gt.shape[-1]
    return np.add.reduceat(err, edges[:-1], axis=1) / t


def in_sight(scene: Scene, src: np.ndarray, rcv: np.ndarray,
             height: float = EAR_HEIGHT) -> np.ndarray:
    """(K,) bool: the segment from each source (K, 2+) to its receiver (K, 2+) at ``height``
    crosses no surface of ``scene``."""
    import trimesh

    mesh = trimesh.Trimesh(scene.vertices, scene.faces, process=False)
    a = np.column_stack([np.asarray(src)[:, :2], np.full(len(src), height)])
    b = np.column_stack([np.asarray(rcv)[:, :2], np.full(len(rcv), height)])
    seg = b - a
    length = np.linalg.norm(seg, axis=1)
    visible = np.ones(len(a), bool)
    far = np.flatnonzero(length > 1e-6)
    if len(far) == 0:
        return visible
    dirs = seg[far] / length[far, None]
    loc, ray, _ = mesh.ray.intersects_location(a[far], dirs, multiple_hits=False)
    if len(ray):
        dist = np.linalg.norm(loc - a[far][ray], axis=1)
        visible[far[ray[dist < length[far][ray] - 1e-3]]] = False
    return visible


def line_of_sight(d: SceneData, scene_root: str | None) -> np.ndarray | None:
    """(K,) :func:`in_sight` of each evaluation query of ``d``, from the scene file the build
    saved under ``scene_root``; None when there is none."""
    if scene_root is None:
        return None
    path = (Path(scene_root) / d.scene_id).with_suffix(".npz")
    if not path.exists():
        return None
    return in_sight(Scene.load(path), d.eval_src, d.eval_rcv)


def band_report(scenes: list[SceneData], models: dict[str, AcousticModel],
                sizes: tuple[int, ...] = (20,), contexts_per_scene: int = 3, seed: int = 0,
                scene_root: str | None = None, waveform_metrics: bool = True,
                progress: bool = False,
                log: Callable[[str], None] | None = None) -> dict[str, object]:
    """Per model and context size: STFT L1, its frame-band shares, each as a ratio to one engine
    render's, DRR and RT60 errors, and (with ``scene_root``) the same for line-of-sight and
    occluded pairs. Contexts are the headroom benchmark's seeded random draws."""
    from tqdm import tqdm

    from activerir.evaluation.renderer_eval import score

    edges = frame_edges(scenes[0].spec_profile)
    names = band_names(edges)
    single_bands, single_l1, sight = [], [], []
    acc: dict[tuple[str, int], dict[str, list[np.ndarray]]] = {}
    for si, d in enumerate(tqdm(scenes, desc="bands", unit="scene", disable=not progress)):
        gt = eval_targets(d)
        one = single_render_targets(d)
        single_bands.append(band_shares(one, gt, edges))
        single_l1.append(single_bands[-1].sum(1))
        los = line_of_sight(d, scene_root)
        sight.append(los if los is not None else np.full(len(gt), np.nan))
        mags, q = echo_mags(d), eval_queries(d)
        for size in sizes:
            for r in range(contexts_per_scene):
                ctx = context_from_indices(d, random_context_indices(d, size, seed, si, r), mags)
                for name, model in models.items():
                    pred = np.asarray(model.predict(ctx, q), np.float32)
                    a = acc.setdefault((name, size), {"bands": [], "drr": [], "rt60": []})
                    a["bands"].append(band_shares(pred, gt, edges))
                    if waveform_metrics:
                        s = score(pred, d, waveform_metrics=True)
                        a["drr"].append(s["drr_error_db"])
                        a["rt60"].append(s["rt60_error_s"])
    sb = np.concatenate(single_bands)  # (Q, bands)
    los_all = np.concatenate(sight)
    have_sight = not np.isnan(los_all).any()
    groups = {"all": np.ones(len(sb), bool)}
    if have_sight:
        groups |= {"line of sight": los_all.astype(bool), "occluded": ~los_all.astype(bool)}

    def summarise(bands: np.ndarray) -> dict[str, object]:
        out: dict[str, object] = {}
        for g, m in groups.items():
            reps = bands.reshape(-1, len(sb), bands.shape[-1])[:, m]  # (reps, q, bands)
            mean_b = reps.mean(axis=(0, 1))
            one_b = sb[m].mean(axis=0)
            out[g] = {"queries": int(m.sum()), "stft_l1": float(mean_b.sum()),
                      "ratio_to_single": float(mean_b.sum() / one_b.sum()),
                      "bands": dict(zip(names, mean_b.tolist(), strict=True)),
                      "band_ratio_to_single": dict(zip(names, (mean_b / one_b).tolist(),
                                                       strict=True))}
        return out

    report: dict[str, object] = {
        "frame_edges": list(edges), "band_names": names, "scenes": len(scenes),
        "single_render": {g: {"stft_l1": float(sb[m].sum(1).mean()),
                              "bands": dict(zip(names, sb[m].mean(0).tolist(), strict=True))}
                          for g, m in groups.items()},
        "models": {},
    }
    summary: dict[str, float] = {}
    for (name, size), a in acc.items():
        # draws are appended scene by scene, size by size: regroup to (reps, queries, bands)
        bands = _by_rep(a["bands"], contexts_per_scene)
        entry = summarise(bands)
        if waveform_metrics:
            entry["drr_error_db"] = float(np.nanmean(np.concatenate(a["drr"])))
            entry["rt60_error_s"] = float(np.nanmean(np.concatenate(a["rt60"])))
        report["models"][f"{name}@{size}"] = entry  # type: ignore[index]
        summary[f"{name}@{size}"] = round(entry["all"]["ratio_to_single"], 4)  # type: ignore
    report["summary"] = summary
    if log is not None:
        log(markdown(report))
    return report


def _by_rep(chunks: list[np.ndarray], reps: int) -> np.ndarray:
    """Chunks appended as scene-major, repeat-minor -> (reps, all queries, bands)."""
    return np.stack([np.concatenate(chunks[r::reps]) for r in range(reps)])


def markdown(report: dict[str, object]) -> str:
    """One table row per model, size and pair group: STFT L1 / one render, then per band."""
    names = report["band_names"]  # type: ignore[index]
    head = ("| model | pairs | queries | STFT L1 (1e-3) | / one render | "
            + " | ".join(names) + " | DRR err (dB) | RT60 err (s) |")
    lines = [head, "|" + " --- |" * (head.count("|") - 1)]
    for key, entry in report["models"].items():  # type: ignore[union-attr]
        for g, e in entry.items():
            if not isinstance(e, dict):
                continue
            ratios = " | ".join(f"{v:.2f}x" for v in e["band_ratio_to_single"].values())
            drr = f"{entry.get('drr_error_db', float('nan')):.2f}" if g == "all" else ""
            rt = f"{entry.get('rt60_error_s', float('nan')):.3f}" if g == "all" else ""
            lines.append(f"| {key} | {g} | {e['queries']} | {1e3 * e['stft_l1']:.3f} | "
                         f"{e['ratio_to_single']:.3f} | {ratios} | {drr} | {rt} |")
    return "\n".join(lines)
