"""``activerir eval-noise``: where the cost of pose and actuation noise comes from.

One agent (the committed policy by default) runs the same seeded test episodes under six
settings, each an :func:`~activerir.evaluation.agents_eval.evaluate_agents` run (kept in
``OUT/`` and reused when run again):

=================  ============================  ==================  ====================
setting            noise                         the agent's pose    the renderer's poses
=================  ============================  ==================  ====================
``clean``          none                          exact               true
``behaviour``      sensor drift and actuation    noisy reading       true
``sensor``         sensor drift only             noisy reading       true
``actuation``      actuation only                noisy reading       true
``believed``       sensor drift and actuation    noisy reading       the agent's readings
``lattice``        sensor drift and actuation    lattice estimate    the agent's estimates
=================  ============================  ==================  ====================

``behaviour`` takes the raw reading as the pose (the noise acts on what the agent observes, so
on where it goes and samples); ``believed`` adds what a real system pays too, the renderer
placing the samples where the agent thinks it took them. Their costs against ``clean`` (paired
over the episodes) split the raw reading's total into the agent's behaviour and the renderer's
misplaced samples; ``sensor`` and ``actuation`` split the behaviour cost by the noise's two
halves. ``lattice`` is the system as it runs by default (``EnvConfig.pose_estimate``): the pose
corrected by dead reckoning snapped to the action lattice
(:func:`~activerir.env.pose.snap_increment`), the renderer given the corrected poses; it is the
report's robustness row.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import Any

from activerir.env.config import EnvConfig
from activerir.evaluation.agents_eval import (
    EvalAgentsArgs,
    evaluate_agents,
    paired_stats,
    without_episode_curves,
)
from activerir.io import write_json_atomic, write_text_atomic

NOISE_FORMAT_VERSION = 1
#: setting -> the eval-agents options that make it (on top of the clean run's)
SETTINGS: dict[str, dict[str, Any]] = {
    "clean": {},
    "behaviour": {"pose_noise": True, "pose_estimate": "reading"},
    "sensor": {"pose_noise": True, "noise_parts": "sensor", "pose_estimate": "reading"},
    "actuation": {"pose_noise": True, "noise_parts": "actuation", "pose_estimate": "reading"},
    "believed": {"pose_noise": True, "context_poses": "reading", "pose_estimate": "reading"},
    "lattice": {"pose_noise": True, "context_poses": "reading", "pose_estimate": "lattice"},
}


@dataclass(frozen=True)
class EvalNoiseArgs:
    """activerir eval-noise"""

    agent: str = "default"  # the agent: default (the committed policy), a policy .pt or baseline
    split: str = "test"  # split whose scenes the episodes run on
    episodes_per_scene: int = 8  # seeded episodes per scene
    model: str = "default"  # renderer: default (the committed one), fsrir, or a .pt
    profile: str = "cpu"  # dataset profile
    root: str = "data"  # dataset root
    time_budget: int = EnvConfig.time_budget  # T
    sample_budget: int = EnvConfig.sample_budget  # N
    seed: int = 0  # seed of the first episode
    num_scenes: int | None = None  # only the first N scenes of the split
    settings: tuple[str, ...] = tuple(SETTINGS)  # which settings to run
    out: str = "results/noise_test"  # OUT.json and OUT.md; each setting's run in OUT/
    threads: int = 0  # torch threads (0: torch's default)


def _agent(spec: str) -> str:
    if spec != "default":
        return spec
    from activerir.models.pretrained import default_policy

    path = default_policy()
    if path is None:
        raise ValueError("--agent default: this checkout has no committed policy")
    return str(path)


def evaluate_noise(a: EvalNoiseArgs, progress: bool = True) -> dict[str, Any]:
    """Run each setting (reusing its earlier run) and split the noise's cost."""
    unknown = [s for s in a.settings if s not in SETTINGS]
    if unknown or "clean" not in a.settings:
        raise ValueError(f"--settings {','.join(a.settings)}: expected 'clean' and any of "
                         f"{', '.join(SETTINGS)}")
    agent = _agent(a.agent)
    out = Path(a.out)
    base = EvalAgentsArgs(agents=agent, split=a.split, episodes_per_scene=a.episodes_per_scene,
                          model=a.model, profile=a.profile, root=a.root, seed=a.seed,
                          time_budget=a.time_budget, sample_budget=a.sample_budget,
                          num_scenes=a.num_scenes, episode_curves=False, threads=a.threads)
    runs: dict[str, dict[str, Any]] = {}
    for name in a.settings:
        args = replace(base, out=str(out / name), **SETTINGS[name])
        report = evaluate_agents(args, progress=progress)
        out.mkdir(parents=True, exist_ok=True)
        write_json_atomic(out / f"{name}.json", without_episode_curves(report))
        runs[name] = report
    label = next(iter(runs["clean"]["agents"]))

    def final(name: str) -> float:
        return float(runs[name]["agents"][label]["final_error_mean"])

    def cost(name: str, ref: str = "clean") -> dict[str, float]:
        return paired_stats(_pair(runs[name], runs[ref], label), "a", "b")

    summary: dict[str, Any] = {"agent": label,
                               "final_error": {n: final(n) for n in runs},
                               "explored_area": {n: float(runs[n]["agents"][label]
                                                          ["explored_area_mean"]) for n in runs},
                               "ratio_to_clean": {n: final(n) / final("clean") for n in runs},
                               "cost": {n: cost(n) for n in runs if n != "clean"}}
    if "believed" in runs and "behaviour" in runs:
        total = final("believed") - final("clean")
        behaviour = final("behaviour") - final("clean")
        summary["shares"] = {
            "total_cost": total,
            "behaviour": behaviour, "renderer_poses": total - behaviour,
            "renderer_poses_paired": cost("believed", "behaviour")}
    report = {"format_version": NOISE_FORMAT_VERSION, "kind": "activerir-noise-eval",
              "args": asdict(a), "settings": {n: SETTINGS[n] for n in runs},
              "summary": summary}
    return report


def _pair(a: dict[str, Any], b: dict[str, Any], label: str) -> dict[str, Any]:
    """Two runs' episodes of one agent as a report of agents "a" and "b" (for paired_stats)."""
    return {"agents": {"a": a["agents"][label], "b": b["agents"][label]}}


def markdown(report: dict[str, Any]) -> str:
    s = report["summary"]
    lines = [f"# Pose and actuation noise: {s['agent']}", "",
             "Final STFT L1 (1e-3) over the same seeded episodes; cost: paired mean against "
             "`clean` with its 95% CI (`activerir eval-noise`, `activerir.evaluation.noise`).",
             "", "| setting | final | / clean | cost | 95% CI | explored m² |",
             "|---|---|---|---|---|---|"]
    for name, v in s["final_error"].items():
        c = s["cost"].get(name)
        ci = f"[{c['ci95_low'] * 1e3:+.3f}, {c['ci95_high'] * 1e3:+.3f}]" if c else ""
        mean = f"{c['mean'] * 1e3:+.3f}" if c else ""
        lines.append(f"| {name} | {v * 1e3:.3f} | {s['ratio_to_clean'][name]:.3f} | "
                     f"{mean} | {ci} | {s['explored_area'][name]:.1f} |")
    sh = s.get("shares")
    if sh:
        t = sh["total_cost"]
        lines += ["", f"Of the total cost ({t * 1e3:+.3f}e-3, `believed` against `clean`): the "
                  f"agent's behaviour {sh['behaviour'] * 1e3:+.3f} "
                  f"({100 * sh['behaviour'] / t if t else 0:.0f}%), the renderer placing the "
                  f"samples at the believed poses {sh['renderer_poses'] * 1e3:+.3f} "
                  f"({100 * sh['renderer_poses'] / t if t else 0:.0f}%)."]
    return "\n".join(lines) + "\n"


def cmd_eval_noise(a: EvalNoiseArgs) -> int:
    report = evaluate_noise(a)
    out = Path(a.out)
    write_json_atomic(out.with_suffix(".json"), report)
    write_text_atomic(out.with_suffix(".md"), markdown(report))
    print(json.dumps(report["summary"]))
    return 0


__all__ = ["SETTINGS", "EvalNoiseArgs", "cmd_eval_noise", "evaluate_noise", "markdown"]
