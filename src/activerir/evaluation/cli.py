"""Evaluation sub-commands: ``eval-renderer``, ``eval-headroom``, ``eval-agents``, publishing."""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

from activerir.evaluation.agents_eval import EvalAgentsArgs, cmd_eval_agents
from activerir.evaluation.headroom import HeadroomArgs, cmd_eval_headroom
from activerir.evaluation.noise import EvalNoiseArgs, cmd_eval_noise
from activerir.evaluation.renderer_eval import (
    EvalSettings,
    evaluate,
    markdown_table,
    model_factory,
    plot_reports,
)
from activerir.evaluation.reproduce import ReproduceArgs, cmd_reproduce
from activerir.evaluation.weights import (
    PublishArgs,
    PublishPolicyArgs,
    cmd_publish,
    cmd_publish_policy,
)
from activerir.io import write_json_atomic


@dataclass(frozen=True)
class EvalRendererArgs:
    """activerir eval-renderer"""

    model: str = "nearest"  # .pt, default (level-cpu), nearest, mean, naf-context, naf-dense
    compare: tuple[str, ...] = ()  # more models evaluated in the same run (same syntax)
    split: str = "test"  # split to evaluate on
    profile: str = "cpu"  # dataset profile
    root: str = "data"  # dataset root
    context_sizes: tuple[int, ...] = (1, 2, 5, 10, 20, 40, 80)  # context sizes to evaluate
    contexts_per_scene: int = 3  # fixed random contexts per scene and size
    num_scenes: int | None = None  # evaluate only the first N scenes
    seed: int = 0  # seed of the fixed contexts
    naf_steps: int | None = None  # NAF fitting steps (default: the NAF preset's)
    naf_preset: str = "cpu"  # NAF preset
    waveform_metrics: bool = True  # also RT60, DRR and C50 errors (ground-truth phase)
    json: str | None = None  # write the report here
    plot: str | None = None  # write STFT L1 vs context size here (PNG)


def cmd_eval_renderer(a: EvalRendererArgs) -> int:
    from activerir.data.build import load_split

    scenes = load_split(a.split, a.profile, a.root, a.num_scenes)
    settings = EvalSettings(context_sizes=a.context_sizes,
                            contexts_per_scene=a.contexts_per_scene, seed=a.seed,
                            waveform_metrics=a.waveform_metrics,
                            scene_root=str(Path(a.root) / a.profile / "scenes"))
    reports = []
    for spec in (a.model, *a.compare):
        name, factory = model_factory(spec, scenes[0].spec_profile, a.naf_preset, a.naf_steps)
        rep = evaluate(factory, scenes, settings, name=name)
        rep["spec"] = spec
        reports.append(rep)
    print(markdown_table(reports))
    if a.json:
        write_json_atomic(a.json, {"split": a.split, "profile": a.profile, "reports": reports})
        print(f"wrote {a.json}")
    if a.plot:
        print(f"wrote {plot_reports(reports, a.plot)}")
    print(json.dumps({r["spec"]: {row["context_size"]: row["stft_l1_mean"]
                                  for row in r["rows"]} for r in reports}))
    return 0


COMMANDS = {
    "eval-agents": (EvalAgentsArgs, cmd_eval_agents,
                    "run baselines and trained policies on seeded test episodes (Table I)", ()),
    "eval-headroom": (HeadroomArgs, cmd_eval_headroom,
                      "does where the samples are taken matter? noise, context size, oracle", ()),
    "eval-noise": (EvalNoiseArgs, cmd_eval_noise,
                   "where the cost of pose and actuation noise comes from, setting by setting",
                   ()),
    "eval-renderer": (EvalRendererArgs, cmd_eval_renderer,
                      "evaluate acoustic models over context sizes", ()),
    "reproduce": (ReproduceArgs, cmd_reproduce,
                  "the paper's experiments on our scenes: Table I, II, figures, one report", ()),
    "publish-weights": (PublishArgs, cmd_publish,
                        "package a trained FS-RIR checkpoint with its card", ()),
    "publish-policy": (PublishPolicyArgs, cmd_publish_policy,
                       "package a trained policy checkpoint with its card", ()),
}
