"""``activerir eval-agents``: the paper's main comparison (Table I, Fig. 3) on our scenes.

Every agent (the heuristic baselines and trained policies) runs the same seeded test episodes:
``episodes_per_scene`` per scene, episode i seeded ``seed + i`` (start pose from the
environment, the agent's own randomness from the same seed). The paper draws its test episodes
in proportion to scene sizes; here every scene gets the same number, so small apartments and
large houses weigh alike. For each episode the renderer (frozen, the reward's) predicts the
scene's 60 evaluation queries from the samples collected so far, after every sample, which
gives the final STFT L1 and the error-vs-time-step curve. Results: a JSON report, a markdown
table (mean, standard error) and a plot of the curves.
"""

from __future__ import annotations

import json
import math
import time
from collections.abc import Iterable
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

from activerir.agents import expand_agents, is_policy_path, make_agent
from activerir.agents.rollout import agent_labels
from activerir.data.acoustic_model import AcousticModel
from activerir.env.config import EnvConfig, PoseNoise
from activerir.env.environment import ActiveAcousticSamplingEnv
from activerir.io import config_hash, write_json_atomic, write_text_atomic

REPORT_FORMAT_VERSION = 1


@dataclass(frozen=True)
class EvalAgentsArgs:
    """activerir eval-agents"""

    agents: str = "all"  # baselines (all: every one), policy .pt, oracle, oracle-reach; a,b,...
    split: str = "test"  # split whose scenes the episodes run on
    episodes_per_scene: int = 4  # seeded episodes per scene
    model: str = "default"  # renderer: default (committed level-cpu), nearest, or a .pt
    profile: str = "cpu"  # dataset profile
    root: str = "data"  # dataset root
    time_budget: int = EnvConfig.time_budget  # T
    sample_budget: int = EnvConfig.sample_budget  # N
    seed: int = 0  # seed of the first episode
    num_scenes: int | None = None  # only the first N scenes of the split
    out: str = "results/agents_test"  # writes OUT.json, OUT.md and OUT.png
    reuse: bool = True  # keep the agents OUT.json holds for the same episodes, renderer, data
    reuse_from: str = ""  # more eval-agents JSON files to keep agents from, comma-separated
    pose_noise: bool = False  # noisy pose readings and actuation (PoseNoise.default_noisy)
    noise_parts: str = "both"  # with --pose-noise: both, sensor (drift) or actuation only
    pose_estimate: str = "lattice"  # the agent's pose under noise: lattice (corrected) or reading
    context_poses: str = "true"  # the renderer's sample poses: true, or reading (the agent's)
    episode_curves: bool = True  # each episode's error curve in OUT.json (off: means only)
    threads: int = 0  # torch threads (0: torch's default); 1 when evaluations run side by side
    progress: bool = True  # a progress bar over the episodes


ORACLE = "oracle"
"""Agent name of the privileged reference: frontier's motions, samples where the renderer's
error on the reward queries drops most, reading their ground truth (the imitation teacher of
:mod:`activerir.training.imitation`). Not a baseline of the paper: an upper reference for
what choosing *when* to sample along frontier's path is worth."""
REACH = "oracle-reach"
"""Agent name of the privileged teacher ``reach``: walks to the view within reach whose sample
lowers that error most (:class:`~activerir.training.imitation.ReachTeacher`): an upper
reference for what choosing *where* to sample is worth."""
PRIVILEGED = {ORACLE: "oracle", REACH: "reach"}  # agent name -> imitation teacher


class _PrivilegedOracle:
    """A privileged imitation teacher (:data:`PRIVILEGED`) acting in a single environment."""

    def __init__(self, env: ActiveAcousticSamplingEnv, model: AcousticModel, seed: int,
                 name: str = ORACLE) -> None:
        from activerir.training.imitation import OracleTeacher, ReachTeacher

        kind = OracleTeacher if PRIVILEGED[name] == "oracle" else ReachTeacher
        self.teacher = kind(env.core, model, seed)

    def act(self, obs: dict[str, Any], info: dict[str, Any] | None = None) -> int:
        batched = {k: np.asarray(v)[None] for k, v in obs.items()}
        return int(np.asarray(self.teacher.act(batched, info)).reshape(-1)[0])


def expand_eval_agents(spec: str) -> list[str]:
    """:func:`~activerir.agents.expand_agents` plus the privileged ones (:data:`PRIVILEGED`)."""
    items = spec.split(",")
    rest = ",".join(i for i in items if i not in PRIVILEGED)
    names = expand_agents(rest) if rest else []
    return names + [p for p in PRIVILEGED if p in items]


def run_agent_episode(env: ActiveAcousticSamplingEnv, agent_name: str, seed: int,
                      scene_id: str, model: AcousticModel, context_poses: str = "true"
                      ) -> dict[str, Any]:
    """One seeded episode; its return, samples, explored area, collisions and error curve
    (``curve[t]``: the error after t steps, t = 0..T), the renderer given the samples' true
    poses or (``context_poses="reading"``) the agent's estimates of them."""
    agent = (_PrivilegedOracle(env, model, seed, agent_name) if agent_name in PRIVILEGED
             else make_agent(agent_name, env.config, seed=seed))
    obs, info = env.reset(seed=seed, options={"scene_id": scene_id})
    ret, collisions, truncated = 0.0, 0, False
    while not truncated:
        obs, reward, _, truncated, info = env.step(agent.act(obs, info))
        ret += reward
        collisions += int(info["collision"])
    steps = np.asarray(info["context"]["step"], np.int64)  # action index of each sample
    t = np.arange(env.config.time_budget + 1)
    taken = np.searchsorted(np.sort(steps) + 1, t, side="right")  # samples after t steps
    # the error given the first k samples, k = 0..C (k = 0: predicting silence, the reward's L_0)
    errs = np.array([env.core.eval_error(0, model, k, poses=context_poses)
                     for k in range(len(steps) + 1)])
    return {"seed": seed, "scene_id": scene_id, "return": ret, "samples": len(steps),
            "explored_area": float(info["explored_area"]), "collisions": collisions,
            "final_error": float(errs[-1]), "curve": errs[taken].tolist()}


def episodes_key(a: EvalAgentsArgs, scenes: list[Any]) -> str:
    """What an agent's episodes depend on besides the agent: the seeded plan, the budgets,
    the renderer (its weights files' digest: a level corrector's and its base's) and the
    scenes (their build hashes)."""
    from activerir.models.acoustic import renderer_digest

    digest = renderer_digest(a.model) if a.model != "nearest" else None
    noise: dict[str, Any] = ({"pose_noise": asdict(PoseNoise.default_noisy(a.noise_parts))}
                             if a.pose_noise else {})
    if a.pose_noise and a.pose_estimate != "reading":  # without noise both are the reading
        noise["pose_estimate"] = a.pose_estimate
    if a.context_poses != "true":
        noise["context_poses"] = a.context_poses
    return config_hash({
        "plan": [a.split, a.profile, a.episodes_per_scene, a.seed, a.num_scenes],
        "budgets": [a.time_budget, a.sample_budget], "eval_format": REPORT_FORMAT_VERSION,
        "model": digest if digest is not None else a.model,
        "scenes": [[d.scene_id, d.meta.get("config_hash"), d.meta.get("scene_digest")]
                   for d in scenes], **noise})


def agent_key(name: str) -> str:
    """A baseline by name; a policy by its network (config and weights), so a training
    checkpoint and the same policy published without its optimizer state are one agent."""
    if not is_policy_path(name):
        return name
    import hashlib

    from activerir.models.policy import load_policy

    policy, _ = load_policy(name)
    cfg = asdict(policy.config)
    if not str(cfg.get("sampling")).startswith("spread"):  # as before the spread schedule
        cfg.pop("spread_cells", None)
    if cfg.get("sampling") == "policy":  # keys as before the sampling field existed
        del cfg["sampling"]
    if cfg.get("guide") == "none":  # an unguided policy's key as before the guide existed
        cfg = {k: v for k, v in cfg.items() if k not in ("guide", "guide_prior")}
    h = hashlib.sha256(json.dumps(cfg, sort_keys=True).encode())
    for k, v in sorted(policy.state_dict().items()):
        h.update(k.encode())
        h.update(v.detach().cpu().contiguous().numpy().tobytes())
    return f"policy:{h.hexdigest()[:16]}"


def _reusable(a: EvalAgentsArgs, key: str) -> dict[str, Any]:
    """Agents of an earlier ``OUT.json`` (and of ``reuse_from``'s files) of the same episodes
    (``episodes_key``), by ``agent_key``; a file that is missing, unreadable or of other
    episodes gives none (its agents run again); nothing at all if reuse is off."""
    if not a.reuse:
        return {}
    found: dict[str, Any] = {}
    extra = [Path(p) for p in a.reuse_from.split(",") if p]
    for path in extra:
        if not path.exists():
            raise ValueError(f"--reuse-from {path}: no such file")
    for path in [*extra, Path(a.out).with_suffix(".json")]:  # OUT.json's own last
        try:
            old = json.loads(path.read_text())
        except (OSError, ValueError):
            continue
        if old.get("format_version") == REPORT_FORMAT_VERSION and \
                old.get("episodes_key") == key:
            found |= {r["agent_key"]: r for r in old.get("agents", {}).values()
                      if "agent_key" in r}
    return found


def evaluate_agents(a: EvalAgentsArgs, progress: bool = True) -> dict[str, Any]:
    from tqdm import tqdm

    from activerir.data.build import load_split
    from activerir.env.tables import build_env_tables
    from activerir.models.acoustic import acoustic_model_from_spec

    names = expand_eval_agents(a.agents)
    label = agent_labels(names)
    if a.episodes_per_scene < 1:
        raise ValueError(f"episodes_per_scene={a.episodes_per_scene}: expected at least 1")
    if a.threads < 0:
        raise ValueError(f"--threads {a.threads}: expected 0 (torch's default) or more")
    if a.threads:
        import torch

        torch.set_num_threads(a.threads)
    scenes = load_split(a.split, a.profile, a.root, a.num_scenes)
    model = acoustic_model_from_spec(a.model, scenes[0].spec_profile)
    if a.context_poses not in ("true", "reading"):
        raise ValueError(f"--context-poses {a.context_poses!r}: expected true or reading")
    cfg = EnvConfig(time_budget=a.time_budget, sample_budget=a.sample_budget,
                    pose_noise=(PoseNoise.default_noisy(a.noise_parts) if a.pose_noise
                                else PoseNoise()), pose_estimate=a.pose_estimate)
    env = ActiveAcousticSamplingEnv(a.split, a.profile, scenes=scenes, acoustic_model=model,
                                    config=cfg, tables=build_env_tables(scenes, cfg))
    plan = [(a.seed + i, scenes[i % len(scenes)].scene_id)
            for i in range(a.episodes_per_scene * len(scenes))]
    key = episodes_key(a, scenes)
    done = _reusable(a, key)
    report: dict[str, Any] = {
        "format_version": REPORT_FORMAT_VERSION, "kind": "activerir-agents-eval",
        "args": asdict(a), "config": asdict(cfg), "config_hash": config_hash(cfg),
        "episodes_key": key, "model": type(model).__name__, "agents": {}, "reused": []}
    bar = tqdm(total=len(names) * len(plan), desc="eval-agents", disable=not progress)
    t0 = time.perf_counter()
    for name in names:
        akey = agent_key(name)
        if akey in done:  # the same agent on the same episodes: kept, not run again
            report["agents"][label[name]] = {**done[akey], "spec": name}
            report["reused"].append(label[name])
            bar.update(len(plan))
            continue
        eps = []
        for seed, sid in plan:
            eps.append(run_agent_episode(env, name, seed, sid, model, a.context_poses))
            bar.update()
        final = np.array([e["final_error"] for e in eps])
        report["agents"][label[name]] = {
            "spec": name, "agent_key": akey, "episodes": eps,
            "final_error_mean": float(final.mean()),
            "final_error_sem": float(final.std(ddof=1) / np.sqrt(len(final)))
            if len(final) > 1 else 0.0,
            "samples_mean": float(np.mean([e["samples"] for e in eps])),
            "explored_area_mean": float(np.mean([e["explored_area"] for e in eps])),
            "collisions_mean": float(np.mean([e["collisions"] for e in eps])),
            "return_mean": float(np.mean([e["return"] for e in eps])),
            "curve_mean": np.mean([e["curve"] for e in eps], axis=0).tolist()}
    bar.close()
    report["seconds"] = time.perf_counter() - t0
    # the trained policies against every other agent (the policy issue's acceptance): the
    # first policy's summary also sits at the top level
    policies = [label for label, r in report["agents"].items() if is_policy_path(r["spec"])]
    report["policies"] = {p: policy_summary(report, p) for p in policies}
    if policies:
        report.update({k: v for k, v in report["policies"][policies[0]].items()
                       if k in ("agent", "paired", "ratio_to_random", "steps_to_uniform_final")})
    return report


def paired_difference(report: dict[str, Any], agent: str, reference: str) -> tuple[float, float]:
    """Mean and standard error of ``agent``'s final error minus ``reference``'s over the same
    seeded episodes (the episodes are paired: same scene, start and seed)."""
    a = np.array([e["final_error"] for e in report["agents"][agent]["episodes"]])
    b = np.array([e["final_error"] for e in report["agents"][reference]["episodes"]])
    d = a - b
    return float(d.mean()), float(d.std(ddof=1) / np.sqrt(len(d))) if len(d) > 1 else 0.0


def paired_stats(report: dict[str, Any], agent: str, reference: str) -> dict[str, float]:
    """Mean of (agent - reference) in final STFT L1 over the paired episodes, with a 95%
    confidence interval (Student's t)."""
    from scipy import stats

    a = np.array([e["final_error"] for e in report["agents"][agent]["episodes"]])
    b = np.array([e["final_error"] for e in report["agents"][reference]["episodes"]])
    d = a - b
    n = len(d)
    half = (float(stats.t.ppf(0.975, n - 1) * d.std(ddof=1) / math.sqrt(n)) if n > 1
            else float("inf"))
    return {"mean": float(d.mean()), "ci95_low": float(d.mean() - half),
            "ci95_high": float(d.mean() + half), "episodes": n}


def steps_to_reach(curve: list[float], level: float) -> int | None:
    """The first time step at which ``curve`` (error after t steps) is at or below ``level``."""
    hit = np.flatnonzero(np.asarray(curve) <= level)
    return int(hit[0]) if len(hit) else None


def settle_step(curve: list[float], within: float = 0.05) -> int:
    """The first time step from which ``curve`` (error after t steps) stays within ``within``
    (a fraction) of its last value: when an agent has, in effect, spent its samples."""
    if not curve:
        raise ValueError("an empty curve has no settling step")
    if not 0.0 < within < 1.0:
        raise ValueError(f"within={within}: expected a fraction in (0, 1)")
    above = np.flatnonzero(np.asarray(curve) > curve[-1] * (1.0 + within))
    return int(above[-1]) + 1 if len(above) else 0


def policy_summary(report: dict[str, Any], policy: str) -> dict[str, Any]:
    """What the policy issue asks of a policy: paired differences to every other agent, its
    final error over Random's, and the first step its mean curve reaches Uniform's final."""
    agents = report["agents"]
    out: dict[str, Any] = {"agent": policy, "final_error_mean": agents[policy]["final_error_mean"],
                           "paired": {n: paired_stats(report, policy, n) for n in agents
                                      if n != policy}}
    if "random" in agents:
        out["ratio_to_random"] = (agents[policy]["final_error_mean"]
                                  / agents["random"]["final_error_mean"])
    if "uniform" in agents:
        out["steps_to_uniform_final"] = steps_to_reach(agents[policy]["curve_mean"],
                                                       agents["uniform"]["final_error_mean"])
    return out


def agents_table(report: dict[str, Any], reference: str = "random") -> str:
    """Markdown: one row per agent, best final error first, with the paired difference to
    ``reference`` (when it was evaluated)."""
    rows = sorted(report["agents"].items(), key=lambda kv: kv[1]["final_error_mean"])
    n = len(next(iter(report["agents"].values()))["episodes"]) if rows else 0
    paired = reference in report["agents"]
    lines = [f"{n} episodes per agent on {report['args']['split']}, renderer "
             f"{report['model']}, T={report['config']['time_budget']}, "
             f"N={report['config']['sample_budget']}", "",
             "| agent | final STFT L1 (1e-3) | ± s.e. |"
             + (f" minus {reference}, paired (1e-3) |" if paired else "")
             + " samples | explored m² | collisions | return |",
             "|---|---|---|" + ("---|" if paired else "") + "---|---|---|---|"]
    for name, r in rows:
        diff = ""
        if paired:
            m, se = paired_difference(report, name, reference) if name != reference else (0, 0)
            diff = f" {m * 1e3:+.3f} ± {se * 1e3:.3f} |" if name != reference else " - |"
        lines.append(f"| {name} | {r['final_error_mean'] * 1e3:.3f} | "
                     f"{r['final_error_sem'] * 1e3:.3f} |{diff} {r['samples_mean']:.1f} | "
                     f"{r['explored_area_mean']:.1f} | {r['collisions_mean']:.1f} | "
                     f"{r['return_mean']:.0f} |")
    return "\n".join(lines)


def paired_table(report: dict[str, Any]) -> str:
    """Markdown: each trained policy minus every other agent, paired, with 95% CIs."""
    lines = []
    for name, p in report.get("policies", {}).items():
        extra = []
        if "ratio_to_random" in p:
            extra.append(f"final error / random's {p['ratio_to_random']:.3f}")
        if "steps_to_uniform_final" in p:
            extra.append(f"reaches uniform's final error at step {p['steps_to_uniform_final']}")
        lines += [f"{name} minus each agent, final STFT L1 (1e-3), paired; "
                  + "; ".join(extra), "", "| agent | mean | 95% CI |", "|---|---|---|"]
        lines += [f"| {o} | {s['mean'] * 1e3:+.3f} | [{s['ci95_low'] * 1e3:+.3f}, "
                  f"{s['ci95_high'] * 1e3:+.3f}] |" for o, s in p["paired"].items()]
        lines.append("")
    return "\n".join(lines)


def plot_curves(report: dict[str, Any], out: str | Path) -> Path:
    """STFT L1 vs time step per agent (the paper's Fig. 3)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from activerir.io import save_figure_atomic

    fig, ax = plt.subplots(figsize=(6, 4))
    for name, r in report["agents"].items():
        curve = np.asarray(r["curve_mean"]) * 1e3
        ax.plot(np.arange(1, len(curve)), curve[1:], label=name)
    ax.set_xlabel("time step")
    ax.set_ylabel("STFT L1 (1e-3), evaluation queries")
    ax.set_yscale("log")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    ax.set_title(f"renderer: {report['model']}")
    fig.tight_layout()
    return save_figure_atomic(fig, out)


def without_episode_curves(report: dict[str, Any], keep: Iterable[str] = ()) -> dict[str, Any]:
    """A copy of ``report`` whose agents, except those named in ``keep``, hold no per-episode
    error curve (a tenth of the file); their mean curve, final errors and every statistic stay,
    and the file is as reusable as before."""
    keep = set(keep)
    agents = {n: r if n in keep else {**r, "episodes": [
        {k: v for k, v in e.items() if k != "curve"} for e in r.get("episodes", [])]}
        for n, r in report["agents"].items()}
    return {**report, "agents": agents}


def cmd_eval_agents(a: EvalAgentsArgs) -> int:
    try:
        report = evaluate_agents(a, progress=a.progress)
    except (FileNotFoundError, ValueError) as exc:
        raise SystemExit(str(exc)) from None
    out = Path(a.out)
    write_json_atomic(out.with_suffix(".json"),
                      report if a.episode_curves else without_episode_curves(report))
    table = agents_table(report)
    paired = paired_table(report)
    if paired:
        table += "\n\n" + paired
    write_text_atomic(out.with_suffix(".md"), table + "\n")
    plot_curves(report, out.with_suffix(".png"))
    print(table)
    if report["reused"]:
        print(f"reused from earlier reports ({out.with_suffix('.json')}, --reuse-from) of the "
              "same episodes, renderer and data (--no-reuse runs them again): "
              f"{', '.join(report['reused'])}")
    print(f"wrote {out.with_suffix('.json')}, .md and .png")
    print(json.dumps({k: v["final_error_mean"] for k, v in report["agents"].items()}))
    return 0
