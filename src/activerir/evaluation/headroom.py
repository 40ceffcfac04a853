"""``activerir eval-headroom``: does *where* the samples are taken change the renderer's error?

The instrument for the paper's central effect (Random 13.04 against ActiveRIR 8.08e-3 on MP3D,
a ratio of 0.62). Per scene and over the split, against the low-noise ground truth
(:mod:`activerir.acoustics.clean`):

- the noise: between two single renders (the engine's noise floor), one render against the
  low-noise ground truth, and the ground truth's own remaining noise;
- the renderer (and the nearest- and mean-echo baselines, optionally NAF) against context size
  with uniformly random contexts;
- two ways of choosing ``budget`` samples without a policy: a farthest-point spread over the
  navigation nodes, and a greedy oracle that adds, one at a time, the candidate sample that
  most lowers the renderer's error on held-apart queries (the first ``oracle_queries`` of the
  scene's training pool, single renders), scored on the evaluation queries. The oracle bounds
  what a policy could gain from choosing its samples with this renderer.

The JSON's top level holds the ratios the headroom issue sets targets for, with the numbers
behind each.
"""

from __future__ import annotations

import json
import statistics
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from activerir.acoustics.spectrogram import stft_mag
from activerir.data.acoustic_model import AcousticModel, Queries
from activerir.data.contexts import (
    context_from_indices,
    echo_mags,
    eval_queries,
    eval_targets,
    random_context_indices,
)
from activerir.data.scene_data import SceneData
from activerir.env.rewards import query_errors
from activerir.evaluation.renderer_eval import noise_floor, single_render_error
from activerir.io import save_figure_atomic, write_json_atomic, write_text_atomic

HEADROOM_FORMAT_VERSION = 1


@dataclass(frozen=True)
class HeadroomArgs:
    """activerir eval-headroom"""

    model: str = "default"  # renderer: default (committed level-cpu) or a .pt
    split: str = "test"  # split to measure on
    profile: str = "cpu"  # dataset profile
    root: str = "data"  # dataset root
    num_scenes: int | None = None  # only the first N scenes of the split
    context_sizes: tuple[int, ...] = (1, 2, 5, 10, 20, 40, 80)  # random-context sizes
    contexts_per_scene: int = 3  # random contexts per scene and size
    budget: int = 20  # samples chosen by the spread and the oracle (the paper's N)
    oracle_candidates: int = 64  # random candidate samples the oracle tries at each step
    oracle_queries: int = 60  # held-apart pool queries the oracle selects on
    oracle_selects_on: str = "pool"  # pool (single renders) or eval-half (see below)
    naf_scenes: int = 0  # also fit NAF on `budget` random echoes in the first N scenes (slow)
    seed: int = 0  # seed of contexts, spreads and candidates
    band_sizes: tuple[int, ...] = (20, 200)  # context sizes scored by frame band and sight
    json: str | None = "results/headroom_test.json"  # the report (a .md table goes beside it)
    plot: str | None = "results/headroom_test.png"  # the picture
    progress: bool = True  # show a progress bar


def farthest_point_indices(d: SceneData, size: int, seed: int) -> np.ndarray:
    """``size`` echo poses spread over the scene: farthest-point sampling over the navigation
    nodes (geodesic distance, a random first node), each with a random heading."""
    rng = np.random.default_rng([seed, 17])
    n = d.num_nodes
    picked = [int(rng.integers(n))]
    dist = d.geodesic[picked[0]].astype(np.float64).copy()
    dist[~np.isfinite(dist)] = 0.0
    while len(picked) < min(size, n):
        i = int(np.argmax(dist))
        picked.append(i)
        g = d.geodesic[i].astype(np.float64)
        dist = np.minimum(dist, np.where(np.isfinite(g), g, 0.0))
    idx = [4 * i + int(rng.integers(4)) for i in picked]
    extra = size - len(idx)  # a scene with fewer nodes than samples: other headings too
    if extra > 0:
        rest = np.setdiff1d(np.arange(4 * n), idx)
        idx += rng.choice(rest, size=min(extra, len(rest)), replace=False).tolist()
    return np.asarray(idx, dtype=np.int64)


def greedy_oracle_indices(d: SceneData, model: AcousticModel, size: int, candidates: int,
                          queries: int, seed: int, echo_mag: np.ndarray,
                          select: tuple[Queries, np.ndarray] | None = None) -> np.ndarray:
    """Grow a context one sample at a time, each time adding the best of ``candidates`` random
    unused echo poses by the model's STFT L1 on the scene's first ``queries`` pool queries
    (single renders), or on ``select`` (queries, target magnitudes) when given."""
    rng = np.random.default_rng([seed, 23])
    if select is None:
        k = min(queries, len(d.pool_src))
        q = Queries(d.pool_src[:k], d.pool_rcv[:k])
        target = stft_mag(d.pool_wave[:k].astype(np.float32), d.spec_profile).numpy()
    else:
        q, target = select
    chosen: list[int] = []
    free = np.ones(d.num_nodes * 4, dtype=bool)
    for _ in range(min(size, len(free))):
        pool = np.flatnonzero(free)
        cand = rng.choice(pool, size=min(candidates, len(pool)), replace=False)
        errs = [float(query_errors(model.predict(
            context_from_indices(d, np.asarray(chosen + [int(c)]), echo_mag), q), target).mean())
            for c in cand]
        best = int(cand[int(np.argmin(errs))])
        chosen.append(best)
        free[best] = False
    return np.asarray(chosen, dtype=np.int64)


def _error(model: AcousticModel, d: SceneData, idx: np.ndarray, echo_mag: np.ndarray,
           gt: np.ndarray, rows: slice = slice(None)) -> float:
    """Mean STFT L1 on the evaluation queries ``rows`` (``gt`` holds all of them)."""
    q = eval_queries(d)
    pred = model.predict(context_from_indices(d, idx, echo_mag), Queries(q.src[rows], q.rcv[rows]))
    return float(query_errors(np.asarray(pred, np.float32), gt[rows]).mean())


def scene_headroom(d: SceneData, si: int, models: dict[str, AcousticModel], renderer: str,
                   a: HeadroomArgs, naf: Callable[[SceneData], AcousticModel] | None = None
                   ) -> dict[str, object]:
    """Every headroom number of one scene (errors are mean STFT L1 over the eval queries)."""
    gt = eval_targets(d)
    echo_mag = echo_mags(d)
    out: dict[str, object] = {
        "noise_floor": noise_floor(d), "single_render": single_render_error(d),
        "gt_residual": float(d.eval_clean.residual().mean()),
        "clean_renders": d.eval_clean.renders,
    }
    random: dict[str, dict[int, float]] = {}
    for name, model in models.items():
        random[name] = {}
        for size in a.context_sizes:
            errs = [_error(model, d, random_context_indices(d, size, a.seed, si, r), echo_mag, gt)
                    for r in range(a.contexts_per_scene)]
            random[name][size] = float(np.mean(errs))
    out["random"] = random
    model = models[renderer]
    # "pool": the oracle selects on single-render pool queries, everything is scored on all the
    # evaluation queries. "eval-half": it selects on the even evaluation queries (low-noise
    # ground truth) and the budget contexts are scored on the odd ones: a single render's
    # scatter is larger than the differences between contexts the oracle has to see.
    rows, select = slice(None), None
    if a.oracle_selects_on == "eval-half":
        q = eval_queries(d)
        rows = slice(1, None, 2)
        select = (Queries(q.src[0::2], q.rcv[0::2]), gt[0::2])
    elif a.oracle_selects_on != "pool":
        raise ValueError(f"oracle_selects_on {a.oracle_selects_on!r}: expected pool or "
                         "eval-half")
    draws = [random_context_indices(d, a.budget, a.seed, si, r)
             for r in range(a.contexts_per_scene)]
    out["random_budget"] = float(np.mean([_error(model, d, i, echo_mag, gt, rows)
                                          for i in draws]))
    out["spread_budget"] = _error(model, d, farthest_point_indices(d, a.budget, a.seed + si),
                                  echo_mag, gt, rows)
    oracle = greedy_oracle_indices(d, model, a.budget, a.oracle_candidates, a.oracle_queries,
                                   a.seed + si, echo_mag, select)
    out["oracle_budget"] = _error(model, d, oracle, echo_mag, gt, rows)
    if naf is not None:
        out["naf_budget"] = _error(naf(d), d, draws[0], echo_mag, gt)
    return out


def _ratio(a: float, b: float) -> float:
    return float(a / b) if b > 0 else float("nan")


def summarize(per_scene: dict[str, dict], a: HeadroomArgs, renderer: str) -> dict[str, object]:
    """Means over scenes and the ratios the headroom issue sets targets for."""
    def mean(key: str) -> float:
        return float(statistics.mean(float(s[key]) for s in per_scene.values()))

    models = next(iter(per_scene.values()))["random"]
    curves = {m: {str(size): float(statistics.mean(s["random"][m][size]
                                                   for s in per_scene.values()))
                  for size in a.context_sizes} for m in models}
    fs = curves[renderer]
    small, budget = str(min(a.context_sizes)), str(a.budget)
    largest = str(max(a.context_sizes))
    r1 = fs[small]
    rb = mean("random_budget")
    out: dict[str, object] = {
        "noise_floor": mean("noise_floor"), "single_render": mean("single_render"),
        "gt_residual": mean("gt_residual"),
        "random_curves": curves,
        "random_budget": rb, "spread_budget": mean("spread_budget"),
        "oracle_budget": mean("oracle_budget"),
    }
    naf = [float(s["naf_budget"]) for s in per_scene.values() if "naf_budget" in s]
    if naf:
        out["naf_budget"] = float(np.mean(naf))
    out["ratios"] = {
        f"gt_residual_over_fsrir{budget}": _ratio(mean("gt_residual"), rb),
        f"fsrir{budget}_over_single_render": _ratio(rb, mean("single_render")),
        f"fsrir{budget}_over_fsrir{small}": _ratio(fs.get(budget, rb), r1),
        f"fsrir{largest}_over_fsrir{small}": _ratio(fs[largest], r1),
        f"oracle{budget}_over_random{budget}": _ratio(mean("oracle_budget"), rb),
        f"spread{budget}_over_random{budget}": _ratio(mean("spread_budget"), rb),
    }
    return out


def markdown(report: dict[str, object]) -> str:
    """The report as markdown: the ratios, then one row per scene."""
    s = report["summary"]  # type: ignore[index]
    a = report["args"]  # type: ignore[index]
    b = a["budget"]
    lines = [f"# Headroom: {report['split']} split, renderer {report['renderer']}", "",
             "STFT L1 in 1e-3 against the low-noise ground truth (mean of "
             f"{report['clean_renders']} renders); random contexts: "
             f"{a['contexts_per_scene']} draws per scene and size.", "",
             "| ratio | measured |", "|---|---|"]
    for k, v in s["ratios"].items():
        lines.append(f"| {k} | {v:.3f} |")
    sizes = list(next(iter(s["random_curves"].values())))
    lines += ["", "| | " + " | ".join(f"{m}" for m in s["random_curves"]) + " |",
              "|---|" + "---|" * len(s["random_curves"])]
    for size in sizes:
        lines.append(f"| random {size} | " + " | ".join(
            f"{c[size] * 1e3:.2f}" for c in s["random_curves"].values()) + " |")
    lines += ["", f"| scene | noise floor | one render | GT residual | random {b} | "
              f"spread {b} | oracle {b} | oracle / random |", "|---|---|---|---|---|---|---|---|"]
    rows = list(report["per_scene"].items()) + [("**mean**", s)]  # type: ignore[union-attr]
    for name, r in rows:
        lines.append(f"| {name} | {r['noise_floor'] * 1e3:.2f} | {r['single_render'] * 1e3:.2f} "
                     f"| {r['gt_residual'] * 1e3:.2f} | {r['random_budget'] * 1e3:.2f} | "
                     f"{r['spread_budget'] * 1e3:.2f} | {r['oracle_budget'] * 1e3:.2f} | "
                     f"{_ratio(r['oracle_budget'], r['random_budget']):.3f} |")
    if "naf_budget" in s:
        lines.append(f"\nNAF on {b} random echoes: {s['naf_budget'] * 1e3:.2f}e-3 "
                     f"(first {a['naf_scenes']} scenes)")
    if report.get("bands"):
        from activerir.evaluation.bands import markdown as band_markdown

        lines += ["", "## By frame band and line of sight", "",
                  "Each band: its share of the STFT L1 over its share for one engine render "
                  "(below 1: better than rendering once more). Line of sight from the scene "
                  "mesh, for evaluation only.", "", band_markdown(report["bands"])]
    return "\n".join(lines) + "\n"


def plot(report: dict[str, object], out: str | Path) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    s = report["summary"]  # type: ignore[index]
    b = report["args"]["budget"]  # type: ignore[index]
    fig, (ax, bx) = plt.subplots(1, 2, figsize=(11, 4), gridspec_kw={"width_ratios": [3, 2]})
    for name, curve in s["random_curves"].items():
        xs = [int(k) for k in curve]
        ax.plot(xs, [v * 1e3 for v in curve.values()], "o-", label=f"{name}, random")
    ax.plot([b], [s["spread_budget"] * 1e3], "s", ms=9, label="renderer, farthest-point spread")
    ax.plot([b], [s["oracle_budget"] * 1e3], "*", ms=13, label="renderer, greedy oracle")
    for key, style, label in (("single_render", "--", "one engine render"),
                              ("noise_floor", ":", "two renders (noise floor)"),
                              ("gt_residual", "-.", "ground truth's own noise")):
        ax.axhline(s[key] * 1e3, color="gray", ls=style, label=label)
    ax.set_xscale("log")
    ax.set_xlabel("context size (samples)")
    ax.set_ylabel("STFT L1 (1e-3), low-noise ground truth")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7)
    names = list(report["per_scene"])  # type: ignore[arg-type]
    ratio = [_ratio(r["oracle_budget"], r["random_budget"])
             for r in report["per_scene"].values()]  # type: ignore[union-attr]
    bx.barh(range(len(names)), ratio, color="tab:purple")
    bx.axvline(1.0, color="gray")
    bx.axvline(0.62, color="tab:red", ls="--", label="paper: ActiveRIR / Random = 0.62")
    bx.set_yticks(range(len(names)), names, fontsize=7)
    bx.set_xlabel(f"oracle {b} / random {b}")
    bx.legend(fontsize=7)
    fig.tight_layout()
    return save_figure_atomic(fig, out)


def run_headroom(a: HeadroomArgs, echo: bool = False) -> dict[str, object]:
    """Measure, write ``a.json`` (with a .md beside it) and ``a.plot``; the report."""
    from tqdm import tqdm

    from activerir.data.build import load_split
    from activerir.env.models import NearestEchoModel
    from activerir.models.acoustic import acoustic_model_from_spec
    from activerir.models.baselines import MeanEchoModel

    if a.budget < 1 or a.oracle_candidates < 1 or a.contexts_per_scene < 1:
        raise ValueError(f"--budget {a.budget}, --oracle-candidates {a.oracle_candidates} and "
                         f"--contexts-per-scene {a.contexts_per_scene} must be at least 1")
    scenes = load_split(a.split, a.profile, a.root, a.num_scenes)
    prof = scenes[0].spec_profile
    renderer = "renderer"
    models: dict[str, AcousticModel] = {
        renderer: acoustic_model_from_spec(a.model, prof),
        "nearest echo": NearestEchoModel(spec_profile=prof),
        "mean echo": MeanEchoModel(spec_profile=prof),
    }
    from activerir.models.acoustic import NAFContextModel

    t0 = time.perf_counter()
    per_scene: dict[str, dict] = {}
    for si, d in enumerate(tqdm(scenes, desc="headroom", unit="scene", disable=not a.progress)):
        naf = NAFContextModel.for_scene if si < a.naf_scenes else None
        per_scene[d.scene_id] = scene_headroom(d, si, models, renderer, a, naf)
    summary = summarize(per_scene, a, renderer)
    from activerir.evaluation.bands import band_report

    bands = band_report(scenes, {renderer: models[renderer]}, sizes=a.band_sizes,
                        contexts_per_scene=a.contexts_per_scene, seed=a.seed,
                        scene_root=str(Path(a.root) / a.profile / "scenes"),
                        progress=a.progress) if a.band_sizes else None
    report = {
        "format_version": HEADROOM_FORMAT_VERSION, "split": a.split, "profile": a.profile,
        "renderer": a.model, "clean_renders": scenes[0].eval_clean.renders,
        "args": asdict(a), **summary["ratios"],  # type: ignore[dict-item]
        "summary": summary, "per_scene": per_scene, "bands": bands,
        "seconds": time.perf_counter() - t0,
    }
    text = markdown(report)
    if echo:
        print(text)
    if a.json:
        write_json_atomic(a.json, report)
        md = Path(a.json).with_suffix(".md")
        write_text_atomic(md, text)
        if echo:
            print(f"wrote {a.json} and {md}")
    if a.plot:
        path = plot(report, a.plot)
        if echo:
            print(f"wrote {path}")
    return report


def cmd_eval_headroom(a: HeadroomArgs) -> int:
    try:
        report = run_headroom(a, echo=True)
    except ValueError as exc:
        raise SystemExit(str(exc)) from None
    print(json.dumps(report["summary"]["ratios"]))  # type: ignore[index]
    return 0
