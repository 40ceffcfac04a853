"""``activerir reproduce``: the paper's experiments on our scenes, as one report.

One command writes ``OUT/README.md`` with its figures and JSON beside it, every number in it
measured by this run (or read from the headroom report it names, which says so):

- **Table I** (the paper's main comparison): every baseline agent and the committed policies on
  the same seeded test episodes, scored by the frozen renderer against the low-noise ground
  truth, with paired differences and 95% confidence intervals (``eval-agents``);
- **Table II** (reward ablations): one row per ablation; those without committed weights are
  listed as not trained rather than left out;
- **Fig. 3**: error against time step per agent;
- **Fig. 4**: left, a NAF fitted on the ActiveRIR policy's samples against one fitted on
  Random's (the same seeded episodes); right, the renderer with uniformly random samples
  against context size, beside the agents' final errors, and how many random samples match the
  best policy's 20;
- **the headroom** (``eval-headroom``): noise, context size and the greedy oracle;
- a summary that sets each of the paper's claims beside what we measured, holding or not.

``--quick`` runs the same pipeline on the tiny profile (built on first use), with the
nearest-echo renderer and short episodes: the test suite runs it.
"""

from __future__ import annotations

import json
import math
import time
from collections.abc import Iterable
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from activerir.env.config import EnvConfig

# The report's text and figures live in evaluation/report.py; its names stay importable here.
from activerir.evaluation.report import (  # noqa: F401 - re-exported
    ABLATIONS,
    BASELINE_AGENTS,
    PAPER_RANDOM_SAMPLES_TO_MATCH,
    PAPER_TABLE_I,
    PAPER_TABLE_II,
    _changed_flags,
    _claims,
    _plot_fig4,
    _plot_fig4_naf,
    _readme,
)
from activerir.io import write_json_atomic, write_text_atomic

REPORT_FORMAT_VERSION = 1


@dataclass(frozen=True)
class ReproduceArgs:
    """activerir reproduce"""

    out: str = "results/report"  # folder of the report (README.md, figures, JSON)
    quick: bool = False  # tiny profile, nearest-echo renderer, short episodes (a smoke run)
    preset: str = "cpu"  # cpu (these defaults) or paper (the paper's profile and sizes: GPUs)
    root: str = "data"  # dataset root
    profile: str = "cpu"  # dataset profile (quick: tiny)
    split: str = "test"  # split the episodes run on
    model: str = "default"  # renderer: default (committed level-cpu), nearest, or a .pt
    episodes_per_scene: int = 8  # seeded episodes per scene and agent (Table I and II)
    time_budget: int = EnvConfig.time_budget  # T (quick: 40)
    sample_budget: int = EnvConfig.sample_budget  # N (quick: 5)
    num_scenes: int | None = None  # only the first N scenes of the split
    context_sizes: tuple[int, ...] = (1, 2, 5, 10, 20, 40, 80, 200)  # Fig. 4 right's contexts
    headroom: str = "results/headroom_test.json"  # headroom report to include ('': run, off)
    weights_dir: str = ""  # policy-cpu.pt and ablations/policy-<reward>.pt ('': committed)
    reuse_from: str = ""  # eval-agents JSON files whose agents of the same episodes are kept
    pose_noise: bool = True  # also evaluate the ActiveRIR policy with pose and actuation noise
    naf_scenes: int = 6  # Fig. 4 left: NAF fitted on the contexts of the first N scenes (0: off)
    naf_episodes: int = 1  # Fig. 4 left: episodes per scene (the first of the evaluation's)
    naf_preset: str = "cpu"  # Fig. 4 left: NAF preset (quick: tiny)
    naf_steps: int = 300  # Fig. 4 left: NAF fitting steps (300 fits 20 echoes better than 1000)
    progress: bool = True  # show progress bars


#: ``--preset paper``: the paper's data profile, NAF and Fig. 4 sizes (fields still at their
#: defaults take these; the renderer and the policies must be paper-preset ones the user names)
PAPER_PRESET: dict[str, Any] = {"profile": "paper", "naf_preset": "paper", "naf_steps": 20_000,
                                "naf_scenes": 12, "context_sizes": (1, 2, 5, 10, 20, 40, 80,
                                                                    120, 200)}
PRESETS = ("cpu", "paper")


def _resolved(a: ReproduceArgs) -> ReproduceArgs:
    from dataclasses import fields

    from activerir.io import field_default

    if a.preset not in PRESETS:
        raise ValueError(f"--preset {a.preset!r}: expected one of {', '.join(PRESETS)}")
    if a.preset == "paper":
        if a.quick:
            raise ValueError("--quick is the tiny profile's smoke run; --preset paper is the "
                             "full one: give one of them")
        if a.model == "default":
            raise ValueError("--preset paper: the committed FS-RIR is the cpu preset's; name a "
                             "renderer for the paper's profile with --model (a checkpoint of "
                             "`activerir train-renderer --preset paper`, or nearest)")
        if not a.weights_dir:
            raise ValueError("--preset paper: the committed policies read the cpu profile; name "
                             "the folder of paper-preset policies with --weights-dir "
                             "(policy-cpu.pt and ablations/policy-<reward>.pt, written by "
                             "`activerir publish-policy`)")
        at_default = {f.name for f in fields(a) if getattr(a, f.name) == field_default(f)}
        a = replace(a, **{k: v for k, v in PAPER_PRESET.items() if k in at_default})
        if a.headroom == field_default(next(f for f in fields(a) if f.name == "headroom")):
            a = replace(a, headroom="")  # the committed headroom report is the cpu profile's
    if not a.quick:
        return a
    return replace(a, profile="tiny", model="nearest", episodes_per_scene=min(
        a.episodes_per_scene, 2), time_budget=40, sample_budget=5, context_sizes=(1, 2, 5),
        headroom="", naf_scenes=min(a.naf_scenes, 1), naf_preset="tiny", naf_steps=min(
            a.naf_steps, 40))


def policy_weights(weights_dir: str) -> dict[str, Path]:
    """The ActiveRIR policy of Table I (``policy-cpu.pt``), by reward name ``activerir``; the
    committed ablations are in :func:`ablation_weights`."""
    from activerir.models.pretrained import ASSETS

    path = (Path(weights_dir) if weights_dir else ASSETS) / "policy-cpu.pt"
    return {"activerir": path} if path.exists() else {}


def ablation_weights(weights_dir: str) -> dict[str, Path]:
    """Table II's policies by reward name: ``ablations/policy-<reward>.pt`` (every row trained
    with one recipe), else ``policy-<reward>.pt``; the full reward's row falls back to Table
    I's policy."""
    from activerir.models.pretrained import ASSETS

    folder = Path(weights_dir) if weights_dir else ASSETS
    found = {}
    for reward in ABLATIONS.values():
        for path in (folder / "ablations" / f"policy-{reward}.pt", folder / f"policy-{reward}.pt"):
            if path.exists():
                found[reward] = path
                break
    main = policy_weights(weights_dir)
    if "activerir" not in found and main:
        found["activerir"] = main["activerir"]
    return found


def trained_steps(weights: Path) -> int | None:
    """The environment steps a published policy was trained for (its card's ``compute``,
    every run of it, the run it was warm-started from not counted); ``None`` without a card."""
    try:
        card = json.loads(weights.with_suffix(".card.json").read_text())
    except (OSError, ValueError):
        return None
    steps = (card.get("compute") or {}).get("steps")
    return int(steps) if steps is not None else None


def samples_to_match(sizes: list[int], errors: list[float], level: float) -> float | None:
    """Random-context size at which the renderer's error curve reaches ``level`` (log-linear
    interpolation between measured sizes); None if it never does."""
    for i in range(len(sizes) - 1):
        (s0, e0), (s1, e1) = (sizes[i], errors[i]), (sizes[i + 1], errors[i + 1])
        if e0 > level >= e1:
            f = (e0 - level) / max(e0 - e1, 1e-12)
            return float(math.exp(math.log(s0) + f * (math.log(s1) - math.log(s0))))
    return float(sizes[0]) if errors and errors[0] <= level else None


def run_reproduce(a: ReproduceArgs) -> dict[str, Any]:
    from activerir.data.build import BuildConfig, build_split, load_split
    from activerir.evaluation.agents_eval import (
        EvalAgentsArgs,
        agents_table,
        evaluate_agents,
        paired_stats,
        paired_table,
        plot_curves,
        policy_summary,
        settle_step,
    )
    from activerir.evaluation.renderer_eval import EvalSettings, evaluate, model_factory

    given, a = a, _resolved(a)
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    if a.quick:
        build_split(BuildConfig(split=a.split, profile=a.profile, root=a.root))
    scenes = load_split(a.split, a.profile, a.root, a.num_scenes)
    weights, ablations = policy_weights(a.weights_dir), ablation_weights(a.weights_dir)
    labels = {str(p): ("policy-" + r) for r, p in ablations.items()}
    labels.update({str(p): ("policy-" + r) for r, p in weights.items()})
    agents = list(BASELINE_AGENTS) + list(dict.fromkeys(
        [str(p) for p in weights.values()] + [str(p) for p in ablations.values()]))
    eval_args = EvalAgentsArgs(agents=",".join(agents), split=a.split,
                               episodes_per_scene=a.episodes_per_scene, model=a.model,
                               profile=a.profile, root=a.root, num_scenes=a.num_scenes,
                               time_budget=a.time_budget, sample_budget=a.sample_budget,
                               out=str(out / "agents"), reuse_from=a.reuse_from)
    report = evaluate_agents(eval_args, progress=a.progress)
    by_reward = {r: _label(report, str(p), labels) for r, p in ablations.items()}
    policy = _label(report, str(weights["activerir"]), labels) if weights else None
    table_i = _table_i_report(report, policy, set(by_reward.values()))
    # per-episode curves for Table I's agents; Table II's rows keep their means (5 MB budget)
    write_json_atomic(out / "agents.json", compact_curves(report, curves_of=table_i["agents"]))
    plot_curves(table_i, out / "fig3_error_vs_step.png")  # the paper's Fig. 3: Table I's agents
    noise = None
    if a.pose_noise and policy is not None:  # the paper's robustness row, the same episodes
        # the whole system: its pose estimate (the default, lattice) as the agent's pose and
        # as the poses the renderer places the samples at (eval-noise's ``lattice`` setting)
        noisy = evaluate_agents(replace(eval_args, agents=str(weights["activerir"]),
                                        out=str(out / "agents_noisy"), pose_noise=True,
                                        context_poses="reading"),
                                progress=a.progress)
        write_json_atomic(out / "agents_noisy.json", compact_curves(noisy))
        noise = _noise_row(report, noisy, policy)
    pictures = _extreme_episodes(a, report, policy, weights, scenes, out) if policy else {}
    naf = _naf_on_contexts(a, report, policy, weights, scenes, out) \
        if policy and a.naf_scenes > 0 and "random" in report["agents"] else None

    # Fig. 4: the renderer with uniformly random samples against context size
    name, factory = model_factory(a.model, scenes[0].spec_profile)
    curve = evaluate(factory, scenes, EvalSettings(context_sizes=a.context_sizes,
                                                   contexts_per_scene=2, waveform_metrics=False),
                     name=name, progress=a.progress)
    sizes = [int(r["context_size"]) for r in curve["rows"]]
    errors = [float(r["stft_l1_mean"]) for r in curve["rows"]]
    best = min(report["agents"], key=lambda n: report["agents"][n]["final_error_mean"])
    match_level = report["agents"][policy or best]["final_error_mean"]
    fig4 = _plot_fig4(sizes, errors, report, out / "fig4_random_samples.png")

    headroom = _headroom(a, out)
    results: dict[str, Any] = {
        "format_version": REPORT_FORMAT_VERSION, "kind": "activerir-reproduce",
        "args": asdict(a), "renderer": report["model"], "episodes_per_agent":
            len(next(iter(report["agents"].values()))["episodes"]),
        "table_i": {n: r["final_error_mean"] for n, r in report["agents"].items()},
        "table_ii": {label: report["agents"][by_reward[r]]["final_error_mean"]
                     if r in by_reward else None for label, r in ABLATIONS.items()},
        "policies": {n: policy_summary(report, n) for n in dict.fromkeys(
            ([policy] if policy else []) + list(by_reward.values()))},
        "table_ii_agents": by_reward,
        "table_ii_steps": {label: trained_steps(ablations[r]) for label, r in ABLATIONS.items()
                           if r in ablations},
        "table_ii_settle": {label: settle_step(report["agents"][by_reward[r]]["curve_mean"])
                            for label, r in ABLATIONS.items() if r in by_reward},
        "table_ii_paired": {label: paired_stats(report, by_reward[r], by_reward["activerir"])
                            for label, r in ABLATIONS.items()
                            if r in by_reward and "activerir" in by_reward},
        "fig4": {"sizes": sizes, "stft_l1": errors, "level_agent": policy or best,
                 "random_samples_to_match": samples_to_match(sizes, errors, match_level)},
        "headroom": headroom, "best_agent": best, "activerir_agent": policy,
        "pose_noise": noise, "episode_pictures": pictures, "fig4_naf": naf,
        "reused": {"agents": report["reused"], "from": [f for f in (
            str(out / "agents.json"), *a.reuse_from.split(",")) if f]},
    }
    results["seconds"] = time.perf_counter() - t0
    write_json_atomic(out / "results.json", results)
    text = _readme(results, agents_table(table_i), paired_table(table_i), a, given)
    write_text_atomic(out / "README.md", text)
    results["files"] = [str(p) for p in (out / "README.md", fig4,
                                         out / "fig3_error_vs_step.png")] + [
        str(out / e["file"]) for e in pictures.values()] + (
        [str(out / naf["figure"])] if naf else [])
    return results


def _table_i_report(report: dict[str, Any], policy: str | None,
                    ablations: set[str]) -> dict[str, Any]:
    """``report`` narrowed to Table I's agents (the baselines and the ActiveRIR policy) for the
    markdown; Table II's rows have their own table, and results.json keeps every comparison."""
    names = [n for n in report["agents"] if n == policy or n not in ablations]
    policies = {n: {**p, "paired": {o: s for o, s in p["paired"].items() if o in names}}
                for n, p in report.get("policies", {}).items() if n == policy}
    return {**report, "agents": {n: report["agents"][n] for n in names}, "policies": policies}


def compact_curves(report: dict[str, Any], digits: int = 4,
                   curves_of: Iterable[str] | None = None) -> dict[str, Any]:
    """A copy of ``report`` with each episode's error curve rounded to ``digits`` significant
    digits, and, given ``curves_of``, only those agents' episodes holding curves (the report's
    JSON stays within its size budget; final errors and mean curves stay exact)."""
    from activerir.evaluation.agents_eval import without_episode_curves

    out = without_episode_curves(report, report["agents"] if curves_of is None else curves_of)
    for name, r in out["agents"].items():
        if any("curve" in e for e in r.get("episodes", [])):
            out["agents"][name] = {**r, "episodes": [
                {**e, "curve": [float(f"{v:.{digits}g}") for v in e["curve"]]}
                if "curve" in e else e for e in r["episodes"]]}
    return out


def _noise_row(clean: dict[str, Any], noisy: dict[str, Any], policy: str) -> dict[str, Any]:
    """The policy's final error without and with pose noise over the same episodes, and the
    paired difference (noisy - clean) with its 95% confidence interval."""
    from activerir.evaluation.agents_eval import paired_stats

    both = {"agents": {"clean": clean["agents"][policy],
                       "noisy": next(iter(noisy["agents"].values()))}}
    return {"agent": policy, "clean": both["agents"]["clean"]["final_error_mean"],
            "noisy": both["agents"]["noisy"]["final_error_mean"],
            "noise": noisy["config"]["pose_noise"],
            "pose_estimate": noisy["config"].get("pose_estimate", "reading"),
            "context_poses": noisy["args"].get("context_poses", "true"),
            "paired": paired_stats(both, "noisy", "clean")}


def _episode_env(a: ReproduceArgs, scenes: list[Any]) -> tuple[Any, Any]:
    """(environment over ``scenes`` as the evaluation's, its renderer) to run episodes again."""
    from activerir.env.environment import ActiveAcousticSamplingEnv
    from activerir.env.tables import build_env_tables
    from activerir.models.acoustic import acoustic_model_from_spec

    model = acoustic_model_from_spec(a.model, scenes[0].spec_profile)
    cfg = EnvConfig(time_budget=a.time_budget, sample_budget=a.sample_budget)
    return ActiveAcousticSamplingEnv(a.split, a.profile, scenes=scenes, acoustic_model=model,
                                     config=cfg, tables=build_env_tables(scenes, cfg)), model


NAF_CACHE_KIND, NAF_CACHE_VERSION = "activerir-fig4-naf", 1


def _naf_on_contexts(a: ReproduceArgs, report: dict[str, Any], policy: str,
                     weights: dict[str, Path], scenes: list[Any], out: Path) -> dict[str, Any]:
    """Fig. 4 left: a NAF fitted on the final context of the ActiveRIR policy's episodes and
    one fitted on Random's in the same seeded episodes (the first ``naf_episodes`` of each of
    the first ``naf_scenes`` scenes), each scored on the scene's evaluation queries against
    the low-noise ground truth. Fits already in ``OUT/fig4_naf.json`` for the same episodes,
    agents and NAF settings are kept (a rerun resumes); ``fig4_naf.png`` draws them."""
    from tqdm import tqdm

    from activerir.agents.rollout import run_episode
    from activerir.evaluation.agents_eval import paired_stats
    from activerir.models.acoustic import NAFContextModel

    path = out / "fig4_naf.json"
    cache: dict[str, Any] = {}
    if path.exists():
        try:
            old = json.loads(path.read_text())
            if old.get("kind") == NAF_CACHE_KIND and old.get("format_version") == \
                    NAF_CACHE_VERSION:
                cache = old["fits"]
        except (OSError, ValueError, KeyError):  # unreadable: fitted again, then replaced
            cache = {}
    agents = {"activerir": (policy, str(weights["activerir"])), "random": ("random", "random")}
    env, model = _episode_env(a, scenes)
    todo = []
    for d in scenes[:a.naf_scenes]:
        eps = [e for e in report["agents"][policy]["episodes"] if e["scene_id"] == d.scene_id]
        todo += [(d, e["seed"]) for e in eps[:a.naf_episodes]]
    fits: dict[str, Any] = {}
    rows: dict[str, list[dict[str, Any]]] = {"activerir": [], "random": []}
    bar = tqdm(total=2 * len(todo), desc="Fig. 4 left: NAF fits", disable=not a.progress)
    for d, seed in todo:
        for who, (label, spec) in agents.items():
            key = json.dumps([report["episodes_key"], report["agents"][label]["agent_key"],
                              d.scene_id, seed, a.naf_preset, a.naf_steps])
            if key not in cache:
                record = run_episode(env, spec, seed, model, d.scene_id)
                naf = NAFContextModel.for_scene(d, a.naf_preset, steps=a.naf_steps, seed=seed)
                t0 = time.perf_counter()
                cache[key] = {"scene_id": d.scene_id, "seed": seed, "agent": label,
                              "samples": len(record["samples"]["poses"]),
                              "renderer_error": record["final_error"],
                              "final_error": env.core.eval_error(0, naf),
                              "fit_seconds": time.perf_counter() - t0}
                write_json_atomic(path, {"kind": NAF_CACHE_KIND, "format_version":
                                         NAF_CACHE_VERSION, "fits": {**cache, **fits}})
            fits[key] = cache[key]
            rows[who].append(cache[key])
            bar.update(1)
    bar.close()
    write_json_atomic(path, {"kind": NAF_CACHE_KIND, "format_version": NAF_CACHE_VERSION,
                             "fits": fits})
    both = {"agents": {w: {"episodes": r} for w, r in rows.items()}}
    summary = {w: float(np.mean([e["final_error"] for e in r])) for w, r in rows.items()}
    fig = _plot_fig4_naf(rows, out / "fig4_naf.png")
    return {"agents": {w: agents[w][0] for w in agents}, "scenes": a.naf_scenes,
            "episodes": len(todo), "queries_per_scene": int(scenes[0].eval_src.shape[0]),
            "naf_preset": a.naf_preset, "naf_steps": a.naf_steps, "final_error_mean": summary,
            "renderer_error_mean": {w: float(np.mean([e["renderer_error"] for e in r]))
                                    for w, r in rows.items()},
            "paired": paired_stats(both, "activerir", "random"), "figure": fig.name,
            "rows": rows}


def _extreme_episodes(a: ReproduceArgs, report: dict[str, Any], policy: str,
                      weights: dict[str, Path], scenes: list[Any], out: Path
                      ) -> dict[str, Any]:
    """The ActiveRIR policy's best and worst test episodes (final error) run again, seeded
    as in the evaluation, and drawn: ``episode_best.png`` and ``episode_worst.png``."""
    from activerir.agents.rollout import run_episode, save_picture

    eps = report["agents"][policy]["episodes"]
    env, model = _episode_env(a, scenes)
    found = {}
    for which, ep in (("best", min(eps, key=lambda e: e["final_error"])),
                      ("worst", max(eps, key=lambda e: e["final_error"]))):
        record = run_episode(env, str(weights["activerir"]), ep["seed"], model, ep["scene_id"])
        path = out / f"episode_{which}.png"
        save_picture(env, record, path)
        found[which] = {"file": path.name, "scene_id": ep["scene_id"], "seed": ep["seed"],
                        "final_error": ep["final_error"],
                        "rerun_final_error": record["final_error"],
                        "explored_area": record["explored_area"]}
    return found


def _label(report: dict[str, Any], spec: str, labels: dict[str, str]) -> str:
    for name, r in report["agents"].items():
        if r["spec"] == spec:
            return name
    return labels[spec]


def _headroom(a: ReproduceArgs, out: Path) -> dict[str, Any] | None:
    """The headroom ratios: read from ``a.headroom`` when it names a report of this split and
    profile, else measured here (small settings in quick mode)."""
    from activerir.evaluation.headroom import HeadroomArgs, run_headroom

    if a.headroom == "off":
        return None
    path = Path(a.headroom) if a.headroom else None
    if path is not None and path.exists():
        rep = json.loads(path.read_text())
        if rep.get("split") == a.split and rep.get("profile") == a.profile:
            return {"source": str(path), "ratios": rep["summary"]["ratios"],
                    "seconds": rep.get("seconds")}
    h = HeadroomArgs(model=a.model, split=a.split, profile=a.profile, root=a.root,
                     num_scenes=a.num_scenes, context_sizes=(1, 5, 20) if a.quick else
                     a.context_sizes, contexts_per_scene=1 if a.quick else 3,
                     budget=a.sample_budget, oracle_candidates=4 if a.quick else 32,
                     json=str(out / "headroom.json"), plot=str(out / "headroom.png"),
                     progress=a.progress)
    rep = run_headroom(h)
    return {"source": h.json, "ratios": rep["summary"]["ratios"], "seconds": rep["seconds"]}


def cmd_reproduce(a: ReproduceArgs) -> int:
    try:
        r = run_reproduce(a)
    except (FileNotFoundError, ValueError) as exc:
        raise SystemExit(str(exc)) from None
    print(f"wrote {Path(a.out) / 'README.md'} ({r['seconds'] / 60:.1f} min)")
    print(json.dumps({"table_i": r["table_i"], "best_agent": r["best_agent"],
                      "random_samples_to_match": r["fig4"]["random_samples_to_match"]}))
    return 0

