"""``activerir fit-level``: fit the level corrector (:mod:`activerir.models.level`) on a split.

Examples are drawn per training scene: uniformly random contexts of several sizes (1 to 200
samples), and for each the base renderer's prediction on a subset of the scene's training
pool (single renders) and on its evaluation queries (the low-noise ground truth). The net
learns each cell's log gain by minimising the STFT L1 between cell means
(:func:`~activerir.training.level_fit.cell_l1`); one render's first 31 ms are too noisy to learn
from, so those cells learn from the low-noise targets only. Its error on the validation split
(``--val-split``), uncorrected and corrected, is printed and kept beside the weights with a
card; ``activerir eval-headroom --model PATH`` scores the corrected renderer by frame band.

With ``--examples-cache DIR`` each scene's examples are kept there (one archive per scene,
keyed by the scene's data, the base renderer's file and every setting that decides them), so
that a refit with other network settings, or one over more scenes, computes only what is new,
and an interrupted fit resumes where it stopped; a stale or corrupt archive is recomputed.
"""

from __future__ import annotations

import hashlib
import json
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import torch

from activerir.acoustics.spectrogram import stft_mag
from activerir.data.acoustic_model import AcousticModel, Queries
from activerir.data.contexts import context_from_indices, echo_mags
from activerir.data.scene_data import SceneData
from activerir.models.level import (
    ROUTE_RES_M,
    CellGrid,
    LevelConfig,
    LevelNet,
    level_features,
)
from activerir.training.level_fit import cell_l1, fit_early_head, fit_level_net


def with_cell_gains(net: LevelNet, x: np.ndarray, pred_early: np.ndarray) -> np.ndarray:
    """The base prediction's first frames ``pred_early`` (N, 2, F, E) times the cells' gains
    for features ``x``, interpolated as :meth:`LevelCorrectedModel.predict` applies them."""
    # only the first frames' gains, a chunk at a time: the whole (N, 2, F, T) gain of a fit's
    # low-noise examples took 11 GB on 168 scenes and more than the machine on 280
    first, e = net.config.first_band, pred_early.shape[-1]
    f_w, t_w = net.grid.interp_matrices(first)
    t_early = t_w[:e].T.copy()
    out = np.empty_like(pred_early, dtype=np.float32)
    for s in range(0, len(x), 4096):
        with torch.no_grad():
            g = net(torch.as_tensor(x[s:s + 4096])).numpy()
        gain = f_w @ g[..., first:] @ t_early  # CellGrid.interpolate's first e frames
        out[s:s + 4096] = pred_early[s:s + 4096] * np.exp(gain)
    return out


#: the context draws of a mirrored scene: scene index + this (no original scene's stream)
MIRROR_STREAM = 1_000_000


@dataclass(frozen=True)
class FitLevelArgs:
    """activerir fit-level"""

    model: str = "fsrir"  # base renderer: fsrir (the committed FS-RIR alone) or an FS-RIR .pt
    base_name: str = ""  # the base as the corrector's file names it (a committed file's name)
    split: str = "train"  # split the corrector is fitted on
    val_split: str = "val"  # split it is scored on (by frame band) and chosen on
    profile: str = "cpu"  # dataset profile
    root: str = "data"  # dataset root
    num_scenes: int | None = None  # only the first N scenes of the fitting split
    val_scenes: int | None = None  # only the first N scenes of the validation split
    contexts_per_scene: int = 24  # random contexts per fitting scene
    sizes: tuple[int, ...] = (1, 2, 5, 10, 20, 40, 80, 200)  # context sizes, in turn
    pool_queries: int = 200  # training-pool queries per context (single renders)
    hidden: int = 512  # the MLP's width
    epochs: int = 5  # passes over the examples (more overfit on 24 scenes: 10 and 20 worse)
    first_band: int = 0  # frame bands before this one are left to the base renderer
    clean_early: bool = True  # frame bands before 2 learn from low-noise targets only
    routes: bool = True  # features of the room source and receiver share, and of the route
    early_frames: int = 4  # first frames also corrected bin by bin (0: cells only)
    max_gain: float = 3.0  # |log gain| cap of the cells and of the early head (3: a factor 20)
    route_res: float = ROUTE_RES_M  # the route search's floor grid cell (m): coarser is faster
    mirror: bool = False  # also fit on each scene's mirror image (SceneData.mirrored)
    seed: int = 0  # contexts, query subsets, initialisation
    out: str = "runs/level/level.pt"  # the fitted corrector (a JSON report beside it)
    examples_cache: str = ""  # folder keeping each scene's examples for the next fit ("": none)
    examples_shard: str = ""  # RANK/WORLD: only make the cache's examples of every WORLD-th scene
    progress: bool = True  # show progress bars


def scene_examples(d: SceneData, si: int, base: AcousticModel, grid: CellGrid,
                   a: FitLevelArgs) -> tuple[np.ndarray, ...]:
    """(x, pred_lv, gt_lv, mask, clean, pred_early, gt_early) of one scene: features, the
    base prediction's and the true cell levels, which cells count (1) or not (0), which
    examples have a low-noise target (the evaluation queries), and for those the base
    prediction's and the truth's first ``early_frames`` frames, bin by bin."""
    echo_mag = echo_mags(d)
    pool_lv = grid.levels(stft_mag(d.pool_wave.astype(np.float32), d.spec_profile).numpy())
    eval_lv = grid.levels(d.eval_clean.mean)
    rng = np.random.default_rng([a.seed, 17, si])  # not the evaluation's context draws
    n = d.num_nodes * 4
    xs, ps, gs, ms, cs, pe, ge = [], [], [], [], [], [], []
    e = a.early_frames
    eval_early = d.eval_clean.mean[..., :e].astype(np.float32)  # the same in every context
    for r in range(a.contexts_per_scene):
        size = min(a.sizes[r % len(a.sizes)], n)
        ctx = context_from_indices(d, rng.choice(n, size=size, replace=False), echo_mag)
        rows = rng.choice(len(d.pool_src), size=min(a.pool_queries, len(d.pool_src)),
                          replace=False)
        q = Queries(np.concatenate([d.pool_src[rows], d.eval_src]),
                    np.concatenate([d.pool_rcv[rows], d.eval_rcv]))
        gt = np.concatenate([pool_lv[rows], eval_lv])
        pred = np.asarray(base.predict(ctx, q), np.float32)
        pred_lv = grid.levels(pred)
        xs.append(level_features(grid, ctx, q, pred_lv, routes=a.routes,
                                 route_res=a.route_res))
        cs.append(np.arange(len(q)) >= len(rows))
        pe.append(pred[len(rows):, ..., :e])
        ge.append(eval_early)
        ps.append(pred_lv)
        gs.append(gt)
        m = np.ones_like(gt)
        if a.clean_early:  # one render's first 31 ms scatter by 13 dB for one pair in ten
            m[: len(rows), ..., :2] = 0.0
        ms.append(m)
    return tuple(np.concatenate(v) for v in (xs, ps, gs, ms, cs, pe, ge))


#: what an examples archive holds (bump when :func:`scene_examples` changes what it returns)
EXAMPLES_KIND, EXAMPLES_VERSION = "level-examples", 1
#: the fit settings that decide a scene's examples (the rest only shape the network)
EXAMPLE_ARGS = ("contexts_per_scene", "sizes", "pool_queries", "clean_early", "routes",
                "early_frames", "route_res", "seed")
EXAMPLE_FIELDS = ("x", "pred_lv", "gt_lv", "mask", "clean", "pred_early", "gt_early")


def examples_key(d: SceneData, stream: int, a: FitLevelArgs, base_digest: str) -> str:
    """The config hash of one scene's examples: the scene's data (its build's config hash and
    a digest of its ground truth, which a rebuild renders anew), the context draws' stream,
    the base renderer's file and the settings of :data:`EXAMPLE_ARGS`."""
    from activerir.io import config_hash
    from activerir.models.level import LEVEL_FORMAT_VERSION

    truth = hashlib.sha256(np.ascontiguousarray(d.eval_mag_a).tobytes()).hexdigest()[:16]
    return config_hash({
        "examples": EXAMPLES_VERSION, "features": LEVEL_FORMAT_VERSION,
        "scene": d.scene_id, "scene_config": d.meta.get("config_hash"), "truth": truth,
        "stream": stream, "base": base_digest,
        "args": {k: getattr(a, k) for k in EXAMPLE_ARGS}})


def cached_scene_examples(d: SceneData, stream: int, base: AcousticModel, grid: CellGrid,
                          a: FitLevelArgs, base_digest: str, tag: str = ""
                          ) -> tuple[tuple[np.ndarray, ...], float]:
    """:func:`scene_examples`, kept in ``a.examples_cache`` as ``<scene><tag>.npz`` (written
    atomically; one whose key differs, or that cannot be read, is computed again), and the
    seconds computing it took if it was read from there (0 if computed now): the earlier
    compute the fit's card adds up."""
    from activerir.io import StaleFileError, load_archive, save_archive

    if not a.examples_cache:
        return scene_examples(d, stream, base, grid, a), 0.0
    key = examples_key(d, stream, a, base_digest)
    path = Path(a.examples_cache) / f"{d.scene_id}{tag}.npz"
    try:
        arrays, header = load_archive(path, kind=EXAMPLES_KIND, version=EXAMPLES_VERSION,
                                      cfg_hash=key)
        return (tuple(arrays[f] for f in EXAMPLE_FIELDS),
                float(header["meta"]["seconds"]))
    except (FileNotFoundError, StaleFileError, KeyError, TypeError, ValueError):
        pass
    t0 = time.perf_counter()
    out = scene_examples(d, stream, base, grid, a)
    seconds = time.perf_counter() - t0
    Path(a.examples_cache).mkdir(parents=True, exist_ok=True)
    save_archive(path, dict(zip(EXAMPLE_FIELDS, out, strict=True)),
                 {"scene": d.scene_id, "stream": stream, "seconds": seconds},
                 kind=EXAMPLES_KIND, version=EXAMPLES_VERSION, cfg_hash=key)
    return out, 0.0


def _concatenated(parts: list[tuple[np.ndarray, ...]]) -> list[np.ndarray]:
    """The scenes' example arrays joined field by field, each scene's part of a field let go
    as soon as it is joined (``parts`` is emptied): the peak is the examples plus one field,
    not twice the examples."""
    fields = [list(f) for f in zip(*parts, strict=True)]
    parts.clear()
    out = []
    for f in fields:
        out.append(np.concatenate(f))
        f.clear()
    return out


def _shard_indices(a: FitLevelArgs, n_scenes: int) -> list[int]:
    """The fitting split's scene indices this process makes examples of: all of them, or
    with ``--examples-shard RANK/WORLD`` every WORLD-th from RANK (into the cache only)."""
    if not a.examples_shard:
        return list(range(n_scenes))
    try:
        rank, world = (int(v) for v in a.examples_shard.split("/"))
    except ValueError:
        raise ValueError(f"--examples-shard {a.examples_shard!r}: expected RANK/WORLD like "
                         "0/2") from None
    if not 0 <= rank < world:
        raise ValueError(f"--examples-shard {a.examples_shard}: expected 0 <= RANK < WORLD")
    if not a.examples_cache:
        raise ValueError("--examples-shard makes examples for the cache alone: give "
                         "--examples-cache DIR too")
    return list(range(rank, n_scenes, world))


def run_fit_level(a: FitLevelArgs) -> dict[str, object]:
    from tqdm import tqdm

    from activerir.data.build import iter_split, split_dir
    from activerir.data.profiles import get_data_profile
    from activerir.models.acoustic import acoustic_model_from_spec, renderer_digest

    if not (a.max_gain > 0 and np.isfinite(a.max_gain)):
        raise ValueError(f"--max-gain {a.max_gain}: expected a positive number")
    if not (np.isfinite(a.route_res) and 0.05 <= a.route_res <= 1.0):
        raise ValueError(f"--route-res {a.route_res}: expected a grid cell of 0.05 to 1 m")
    t0 = time.perf_counter()
    # one scene in memory at a time: the examples are what is kept (168 cpu scenes loaded
    # at once took 17 GB)
    n_scenes = (a.num_scenes if a.num_scenes is not None
                else get_data_profile(a.profile).scenes_in(a.split))
    indices = _shard_indices(a, n_scenes)
    scenes = zip(indices, iter_split(a.split, a.profile, a.root, a.num_scenes,
                                     only=None if a.examples_shard == "" else set(indices)),
                 strict=True)
    parts, base, grid, count, kept = [], None, None, 0, 0.0
    base_digest = renderer_digest(a.model) or a.model
    for si, d in tqdm(scenes, desc="level examples", unit="scene", total=len(indices),
                      disable=not a.progress):
        if base is None:
            base = acoustic_model_from_spec(a.model, d.spec_profile)
            grid = CellGrid.for_profile(d.spec_profile)
        part, seconds = cached_scene_examples(d, si, base, grid, a, base_digest)
        parts.append(part)
        kept += seconds
        if a.mirror:  # the mirror-image scene: other contexts, ears and headings swapped
            part, seconds = cached_scene_examples(d.mirrored(), MIRROR_STREAM + si, base,
                                                  grid, a, base_digest, tag="-mirror")
            parts.append(part)
            kept += seconds
        count += 1
        del d
    if base is None:
        raise FileNotFoundError("fit-level: no scenes in "
                                f"{split_dir(a.root, a.profile, a.split)}")
    if a.examples_shard:  # this process's share of the cache is made; the fit is another's
        return {"examples_shard": a.examples_shard, "scenes": count,
                "seconds": time.perf_counter() - t0, "examples_kept_s": kept}
    x, pred_lv, gt_lv, mask, clean, pred_early, gt_early = _concatenated(parts)
    t_data = time.perf_counter() - t0
    cfg = LevelConfig(hidden=a.hidden, epochs=a.epochs, seed=a.seed, first_band=a.first_band,
                      routes=a.routes, early_frames=a.early_frames, max_gain=a.max_gain,
                      route_res=a.route_res)
    net = fit_level_net(x, pred_lv, gt_lv, mask, grid, cfg, progress=a.progress)
    if a.early_frames:  # on top of the fitted cells, from the low-noise examples only
        fit_early_head(net, x[clean], with_cell_gains(net, x[clean], pred_early), gt_early,
                       progress=a.progress)
    net.round_weights()  # scored as saved
    t_fit = time.perf_counter() - t0 - t_data
    val = [cached_scene_examples(d, 1000 + si, base, grid, a, base_digest)[0] for si, d in
           enumerate(iter_split(a.val_split, a.profile, a.root, a.val_scenes))]
    n_val = len(val)
    vx, vp, vg, vm, vc, vpe, vge = (np.concatenate(p) for p in zip(*val, strict=True))
    vx, vp, vg, vm = (torch.as_tensor(v) for v in (vx, vp, vg, vm))
    area = torch.as_tensor(np.outer(np.diff(grid.f_edges), np.diff(grid.t_edges)),
                           dtype=torch.float32)
    with torch.no_grad():
        g = net(vx)
        before = float(cell_l1(torch.zeros_like(g), vp, vg, vm, area).mean())
        after = float(cell_l1(g, vp, vg, vm, area).mean())
        scores = {"cell_l1_uncorrected": before, "cell_l1_corrected": after}
        if a.early_frames:  # the first frames' STFT L1, bin by bin, on low-noise targets
            xc = vx[torch.as_tensor(vc)]
            cells = torch.as_tensor(with_cell_gains(net, xc.numpy(), vpe))
            full = cells * net.early_gains(xc).exp()
            gt = torch.as_tensor(vge)
            scores.update({f"early_l1_{k}": float((v - gt).abs().mean()) for k, v in (
                ("uncorrected", torch.as_tensor(vpe)), ("cells", cells), ("corrected", full))})
    report = {
        "args": asdict(a), "scenes": count, "examples": len(x), "features": x.shape[1],
        "grid": asdict(grid), "seconds": {"examples": t_data, "fit": t_fit,
                                             "examples_kept": kept},
        "val": {"scenes": n_val, "examples": len(vx), **scores},
    }
    net.save(a.out, {"base": a.base_name or a.model, "split": a.split, "scenes": count,
                     "report": {k: v for k, v in report.items() if k != "args"}})
    from activerir.io import write_json_atomic

    write_json_atomic(Path(a.out).with_suffix(".json"), report)
    write_card(a, report)
    return report


def write_card(a: FitLevelArgs, report: dict[str, object]) -> None:
    """``<out>.card.json`` and ``.card.md`` beside the weights: command, data, config, score."""
    import sys

    from activerir.io import file_digest, write_json_atomic, write_text_atomic

    out = Path(a.out)
    val = report["val"]  # type: ignore[index]
    card = {
        "name": out.name, "kind": "level-corrector", "digest": file_digest(out),
        "command": "activerir fit-level " + " ".join(sys.argv[2:]) if sys.argv[1:2] == [
            "fit-level"] else "activerir fit-level (from Python)",
        "args": asdict(a), "base": a.base_name or a.model,
        "fitted_on": f"{a.profile} {a.split} split "
        f"({report['scenes']} scenes, {report['examples']} examples)",
        "validation": val, "seconds": report["seconds"],
    }
    write_json_atomic(out.with_suffix(".card.json"), card)
    lines = [f"# {out.name}: level corrector over `{a.base_name or a.model}`", "",
             f"- made by: `{card['command']}`", f"- fitted on: {card['fitted_on']}",
             f"- config: hidden {a.hidden}, epochs {a.epochs}, first band {a.first_band}, "
             f"clean early {a.clean_early}, routes {a.routes}"
             f"{f' (grid {a.route_res:g} m)' if a.routes else ''}, early frames per bin "
             f"{a.early_frames}, max log gain {a.max_gain:g}, "
             f"{'each scene and its mirror image, ' if a.mirror else ''}contexts per scene "
             f"{a.contexts_per_scene} of sizes "
             f"{', '.join(map(str, a.sizes))}, {a.pool_queries} pool queries per context",
             f"- validation ({val['scenes']} {a.val_split} scenes): cell-mean STFT L1 "
             f"{1e3 * val['cell_l1_uncorrected']:.3f}e-3 uncorrected -> "
             f"{1e3 * val['cell_l1_corrected']:.3f}e-3 corrected" + (
                 f"; the first {a.early_frames} frames, bin by bin (low-noise targets): "
                 f"{1e3 * val['early_l1_uncorrected']:.3f}e-3 uncorrected, "
                 f"{1e3 * val['early_l1_cells']:.3f} with the cells' gains, "
                 f"{1e3 * val['early_l1_corrected']:.3f} with the early head"
                 if "early_l1_corrected" in val else ""),
             f"- compute: {sum(report['seconds'].values()):.0f} s on the CPU"  # type: ignore
             + (f" ({report['seconds']['examples_kept']:.0f} s of it for the examples read "  # type: ignore
                f"back from {a.examples_cache}, when they were computed)"
                if report["seconds"]["examples_kept"] else "")]  # type: ignore
    write_text_atomic(out.with_suffix(".card.md"), "\n".join(lines) + "\n")


def cmd_fit_level(a: FitLevelArgs) -> int:
    report = run_fit_level(a)
    print(json.dumps(report.get("val", report)))  # a shard's report: what it made
    return 0
