"""Run an agent for whole episodes and record what happened: one JSON and one PNG per episode.

Each JSON (written atomically, with a format version and the config's hash) holds the
trajectory (true poses and actions per step), the samples (poses, dataset indices, steps), the
reward and its components per step, and the final acoustic error: the model's STFT L1 on the
scene's fixed *evaluation* queries given the episode's context (the paper's metric; the reward
uses training-pool queries instead). Each PNG shows the built map, the trajectory and samples.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import asdict
from pathlib import Path
from typing import Any

import numpy as np

from activerir.agents import is_policy_path, make_agent
from activerir.data.acoustic_model import AcousticModel
from activerir.data.scene_data import SceneData
from activerir.env.config import EnvConfig, action_name
from activerir.env.environment import ActiveAcousticSamplingEnv
from activerir.io import config_hash, save_figure_atomic, write_json_atomic, write_text_atomic

ROLLOUT_FORMAT_VERSION = 1


def agent_label(agent_name: str) -> str:
    """The name an agent's results go under: the baseline's; for a policy checkpoint
    ``policy-<run folder>`` (``best.pt`` / ``last.pt`` / ``final.pt`` of a run) or the file's
    stem."""
    if not is_policy_path(agent_name):
        return agent_name
    path = Path(agent_name).resolve()
    if path.stem in ("best", "last", "final"):
        run = path.parent.name
        return run if run.startswith("policy") else f"policy-{run}"
    return path.stem if path.stem.startswith("policy") else f"policy-{path.stem}"


def agent_labels(agent_names: Sequence[str]) -> dict[str, str]:
    """Each agent's label (:func:`agent_label`), told apart where several checkpoints of one
    run folder are given (``best.pt`` and ``last.pt``: ``policy-<run>-best``,
    ``policy-<run>-last``). Results go by label, so two agents under one would be one row:
    names that stay alike (one file given twice, two folders of one name) are refused."""
    base = {name: agent_label(name) for name in agent_names}
    shared = {label for label in base.values() if list(base.values()).count(label) > 1}
    out = {name: f"{label}-{Path(name).stem}" if label in shared and is_policy_path(name)
           else label for name, label in base.items()}
    seen: dict[str, str] = {}
    for name, label in out.items():
        other = seen.setdefault(label, name)
        if other != name:
            raise ValueError(f"--agents: {other} and {name} would both be reported as "
                             f"{label!r}; copy one to a file of another name")
    return out


def run_episode(env: ActiveAcousticSamplingEnv, agent_name: str, seed: int,
                model: AcousticModel, scene_id: str | None = None) -> dict[str, Any]:
    """One episode of a fresh ``agent_name`` agent, seeded ``seed`` (in scene ``scene_id``
    if given, as eval-agents' episodes); its record."""
    agent = make_agent(agent_name, env.config, seed=seed)
    obs, info = env.reset(seed=seed, options={"scene_id": scene_id} if scene_id else None)
    steps: list[dict[str, Any]] = []
    poses = [info["true_pose"].tolist()]
    truncated = False
    while not truncated:
        action = agent.act(obs, info)
        obs, reward, _, truncated, info = env.step(action)
        poses.append(info["true_pose"].tolist())
        steps.append({"action": int(action), "action_name": action_name(int(action)),
                      "reward": reward, "collision": info["collision"],
                      "sample_ignored": info["sample_ignored"],
                      "reward_components": info["reward_components"]})
    ctx = info["context"]
    comps = {k: float(sum(s["reward_components"][k] for s in steps))
             for k in steps[0]["reward_components"]}
    return {
        "agent": agent_label(agent_name), "seed": seed, "scene_id": info["scene_id"],
        "start": {"node": int(env.core.path[0, 0] // 4 - env.tables.node_offset[
            env.core.scene[0]]), "heading": int(env.core.path[0, 0] % 4)},
        "trajectory": poses, "steps": steps,
        "samples": {"poses": ctx["poses"].tolist(), "echo_index": ctx["echo_index"].tolist(),
                    "view_index": ctx["view_index"].tolist(), "step": ctx["step"].tolist()},
        "return": float(sum(s["reward"] for s in steps)), "return_components": comps,
        "collisions": int(sum(s["collision"] for s in steps)),
        "explored_area": info["explored_area"],
        "reward_query_error": info["acoustic_error"],
        "final_error": env.core.eval_error(0, model),
        "model": type(model).__name__,
    }


def save_picture(env: ActiveAcousticSamplingEnv, record: dict[str, Any], path: Path) -> None:
    """The episode's map, trajectory and samples, and its final view, as a PNG."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from activerir.env.render import map_image

    pic = map_image(env.core, 0, scale=4)
    traj = pic.to_pixel(np.array(record["trajectory"])[:, :2])
    fig, (ax, ax2) = plt.subplots(1, 2, figsize=(11, 5.5),
                                  gridspec_kw={"width_ratios": [2, 1]})
    ax.imshow(pic.image)
    nodes = pic.to_pixel(env.tables.scenes[env.core.scene[0]].scene.nodes)
    ax.plot(nodes[:, 0], nodes[:, 1], ".", color="0.55", ms=3, label="graph nodes")
    ax.plot(traj[:, 0], traj[:, 1], "-", color="tab:orange", lw=1.5, alpha=0.8,
            label="trajectory")
    ax.plot(*traj[0], "o", color="tab:green", ms=8, label="start")
    ax.plot(*traj[-1], "s", color="tab:green", ms=7, label="end")
    if record["samples"]["poses"]:
        sp = np.array(record["samples"]["poses"])
        spx = pic.to_pixel(sp[:, :2])
        ax.quiver(spx[:, 0], spx[:, 1], np.cos(sp[:, 2]), np.sin(sp[:, 2]), color="tab:red",
                  scale=25, width=0.006, label="samples (heading)")
        for j, p in enumerate(spx):
            ax.annotate(str(j + 1), p, color="tab:red", fontsize=7, xytext=(3, 3),
                        textcoords="offset points")
    ax.legend(loc="upper center", bbox_to_anchor=(0.5, 0.0), ncol=5, fontsize=7, framealpha=0.8)
    ax.set_title(f"{record['agent']} on {record['scene_id']} (seed {record['seed']}): "
                 f"{len(record['samples']['poses'])} samples, "
                 f"{record['explored_area']:.1f} m2 seen, "
                 f"STFT L1 {record['final_error'] * 1e3:.2f}e-3", fontsize=9)
    ax.set_axis_off()
    ax2.imshow(env.tables.rgb[env.core.view[0]])
    ax2.set_title("final view", fontsize=9)
    ax2.set_axis_off()
    fig.tight_layout()
    save_figure_atomic(fig, path, dpi=110)


def run_rollouts(agent_name: str, split: str = "val", episodes: int = 4,
                 out_dir: str | Path = "rollouts", *, profile: str | None = None,
                 data_root: str | Path | None = None, scenes: Sequence[SceneData] | None = None,
                 seed: int = 0, model: AcousticModel | None = None,
                 config: EnvConfig | None = None, pictures: bool = True,
                 **env_kwargs: Any) -> str:
    """Run ``episodes`` episodes of a baseline and write ``<out_dir>/<agent>/episode_<i>.json``
    (and ``.png``), plus ``summary.json`` and ``summary.txt``; returns the summary table.

    Episode i is seeded ``seed + i`` (scene and start pose from the environment, the agent's
    own randomness from the same seed). ``model`` scores the final context (default: the
    environment's, :class:`~activerir.env.models.NearestEchoModel`).
    """
    if episodes < 1:
        raise ValueError(f"episodes={episodes}: expected at least 1")
    env = ActiveAcousticSamplingEnv(split, profile, data_root=data_root, scenes=scenes,
                                    acoustic_model=model, config=config, **env_kwargs)
    model = env.acoustic_model
    out = Path(out_dir) / agent_label(agent_name)
    header = {"format_version": ROLLOUT_FORMAT_VERSION, "kind": "activerir-rollout",
              "config_hash": config_hash(env.config), "config": asdict(env.config),
              "split": split}
    rows = []
    for i in range(episodes):
        rec = run_episode(env, agent_name, seed + i, model)
        write_json_atomic(out / f"episode_{i:03d}.json", header | rec)
        if pictures:
            save_picture(env, rec, out / f"episode_{i:03d}.png")
        rows.append(rec)
    table = summary_table(agent_label(agent_name), rows)
    write_json_atomic(out / "summary.json", header | {
        "agent": agent_label(agent_name), "episodes": [
            {k: r[k] for k in ("seed", "scene_id", "return", "final_error", "explored_area",
                               "collisions")} | {"samples": len(r["samples"]["poses"])}
            for r in rows],
        "mean_final_error": float(np.mean([r["final_error"] for r in rows])),
        "mean_return": float(np.mean([r["return"] for r in rows]))})
    write_text_atomic(out / "summary.txt", table + "\n")
    return table


def summary_table(agent_name: str, rows: list[dict[str, Any]]) -> str:
    """A plain-text table: one line per episode and their mean."""
    w = max([14] + [len(r["scene_id"]) for r in rows])
    n = max(9, len(agent_name))
    head = (f"{'agent':<{n}} {'ep':>3} {'scene':<{w}} {'samples':>7} {'area m2':>8} "
            f"{'collide':>7} {'return':>10} {'STFT L1 e-3':>11}")
    lines = [head, "-" * len(head)]
    for i, r in enumerate(rows):
        lines.append(f"{agent_name:<{n}} {i:>3} {r['scene_id']:<{w}} "
                     f"{len(r['samples']['poses']):>7} {r['explored_area']:>8.1f} "
                     f"{r['collisions']:>7} {r['return']:>10.1f} {r['final_error'] * 1e3:>11.3f}")
    lines.append(f"{agent_name:<{n}} {'all':>3} {'(mean)':<{w}} "
                 f"{np.mean([len(r['samples']['poses']) for r in rows]):>7.1f} "
                 f"{np.mean([r['explored_area'] for r in rows]):>8.1f} "
                 f"{np.mean([r['collisions'] for r in rows]):>7.1f} "
                 f"{np.mean([r['return'] for r in rows]):>10.1f} "
                 f"{np.mean([r['final_error'] for r in rows]) * 1e3:>11.3f}")
    return "\n".join(lines)
