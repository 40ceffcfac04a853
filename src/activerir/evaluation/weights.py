"""``activerir publish-weights``: turn a trained checkpoint into the committed demo weights.

The published file is the checkpoint without its optimizer state (an FS-RIR checkpoint that
``load_checkpoint`` and ``eval-renderer --model`` read), next to a card in Markdown and JSON:
the command and config that trained it, the dataset it saw (profile and config hash), and
what it scores in an evaluation report from ``activerir eval-renderer --json``.
"""

from __future__ import annotations

import json
import math
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from activerir.io import atomic_path, write_json_atomic
from activerir.models.pretrained import DEFAULT_WEIGHTS, default_weights

MAX_BYTES = 30 * 2**20


@dataclass(frozen=True)
class PublishArgs:
    """activerir publish-weights"""

    checkpoint: str = "runs/fsrir-cpu/best.pt"  # trained checkpoint (train-renderer's best.pt)
    eval_json: str = "results/renderer_test.json"  # eval-renderer --json report of it
    out: str = str(DEFAULT_WEIGHTS)  # where the published weights go (a card goes beside)
    context: int = 20  # the context size whose scores the card headlines
    note: str = ""  # free text for the card (e.g. the machine and wall time of the training)
    half: bool = False  # store the weight matrices in half precision (half the file)


def _checked_size(out: Path, ckpt: Path) -> int:
    """Bytes of the published file; removes it and raises ValueError if over the limit."""
    size = out.stat().st_size
    if size > MAX_BYTES:
        out.unlink()
        raise ValueError(f"{ckpt}: {size / 2**20:.1f} MiB published is over the "
                         f"{MAX_BYTES / 2**20:.0f} MiB limit; publish a smaller preset")
    return size


def _row(report: dict, size: int) -> dict:
    for r in report["rows"]:
        if r["context_size"] == size:
            return r
    raise ValueError(f"the evaluation report of {report['model']} has no context size {size}")


def publish(a: PublishArgs) -> dict[str, object]:
    import torch

    from activerir.models.checkpoint import read_checkpoint

    ckpt = Path(a.checkpoint)
    raw = read_checkpoint(ckpt)
    raw["optimizer"] = None
    if a.half:  # loading casts them back to float32: the model computes with the rounded values
        raw["state_dict"] = {k: v.half() if v.is_floating_point() and v.dim() >= 2 else v
                             for k, v in raw["state_dict"].items()}
    run_dir = ckpt.parent
    run_cfg = json.loads((run_dir / "config.json").read_text()) if \
        (run_dir / "config.json").exists() else {}
    doc = json.loads(Path(a.eval_json).read_text())
    reports = doc["reports"] if isinstance(doc, dict) and "reports" in doc else [doc]
    scores = {rep["model"]: _row(rep, a.context) for rep in reports}
    out = Path(a.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    with atomic_path(out, suffix=".pt") as tmp:
        torch.save(raw, tmp)
    size = _checked_size(out, ckpt)
    args = raw["extra"].get("args", run_cfg.get("args", {}))
    command = "activerir train-renderer " + " ".join(
        f"--{k.replace('_', '-')} {v}" for k, v in sorted(args.items())
        if not isinstance(v, bool) and v is not None)
    card = {
        "weights": out.name, "bytes": size, "step": raw["step"], "preset": raw["config"],
        "spec_profile": raw["spec_profile"], "config_hash": raw["config_hash"],
        "trained_with": command, "train_args": args,
        "dataset_hash": run_cfg.get("dataset_hash"),
        "train_scenes": len(run_cfg.get("train_scenes", [])),
        "world_size": run_cfg.get("world_size"),
        "best_val_stft_l1": raw["extra"].get("best_val"),
        "evaluation": {"report": str(a.eval_json), "context_size": a.context, "scores": scores,
                       "noise_floor_stft_l1": reports[0].get("noise_floor_stft_l1"),
                       "split": doc.get("split"), "profile": doc.get("profile"),
                       "scenes": len(reports[0].get("scenes", []))},
        "published": time.strftime("%Y-%m-%d"), "note": a.note,
        "half_precision_matrices": a.half,
    }
    write_json_atomic(out.with_suffix(".card.json"), card)
    lines = [f"# {out.name}: the {args.get('preset', '?')}-preset FS-RIR", "",
             f"- trained with: `{command}`",
             f"- dataset: profile `{args.get('data_profile', '?')}`, "
             f"{card['train_scenes']} training scenes, config hash `{card['dataset_hash']}`",
             f"- step {raw['step']}, best validation STFT L1 {card['best_val_stft_l1']}",
             f"- {size / 2**20:.1f} MiB, spectrogram profile `{raw['spec_profile']}`",
             *([f"- {a.note}"] if a.note else []), "",
             f"## Scores (context {a.context}, `{a.eval_json}`)", "",
             "| model | STFT L1 mean (1e-3) | RT60 err (s) | DRR err (dB) | C50 err (dB) |",
             "|---|---|---|---|---|"]
    for name, r in scores.items():
        lines.append(f"| {name} | {r['stft_l1_mean'] * 1e3:.2f} | "
                     f"{r.get('rt60_error_s', float('nan')):.3f} | "
                     f"{r.get('drr_error_db', float('nan')):.2f} | "
                     f"{r.get('c50_error_db', float('nan')):.2f} |")
    nf = card["evaluation"]["noise_floor_stft_l1"]
    if nf is not None:
        lines += ["", f"Engine noise floor: {nf * 1e3:.2f} e-3."]
    with atomic_path(out.with_suffix(".card.md"), suffix=".md") as tmp:
        Path(tmp).write_text("\n".join(lines) + "\n")
    return card


__all__ = ["DEFAULT_WEIGHTS", "PublishArgs", "PublishPolicyArgs", "cmd_publish",
           "cmd_publish_policy", "default_weights", "publish", "publish_policy"]


def cmd_publish(a: PublishArgs) -> int:
    card = publish(a)
    print(json.dumps({"weights": a.out, "bytes": card["bytes"]}))
    return 0


@dataclass(frozen=True)
class PublishPolicyArgs:
    """activerir publish-policy"""

    checkpoint: str = "runs/policy-cpu/best.pt"  # trained policy (train-policy's best.pt)
    eval_json: str = "results/agents_test.json"  # eval-agents report that includes it
    out: str = "src/activerir/assets/weights/policy-cpu.pt"  # published weights (card beside)
    note: str = ""  # free text for the card


def publish_policy(a: PublishPolicyArgs) -> dict[str, object]:
    """Write the policy without its optimizer state, and a card: how it was trained (the
    run's resolved config), its validation history, and every agent's score in the report."""
    from activerir.agents.rollout import agent_label
    from activerir.models.policy import load_policy, save_policy, slim_state

    ckpt = Path(a.checkpoint)
    policy, raw = load_policy(ckpt)
    run_cfg = json.loads((ckpt.parent / "config.json").read_text()) if \
        (ckpt.parent / "config.json").exists() else {}
    report = json.loads(Path(a.eval_json).read_text())
    if report.get("kind") != "activerir-agents-eval":
        raise ValueError(f"{a.eval_json}: not an eval-agents report (kind "
                         f"{report.get('kind')!r})")
    label = agent_label(str(ckpt))
    if label not in report["agents"]:
        raise ValueError(f"{a.eval_json} has no episodes of {label} (agents: "
                         f"{', '.join(report['agents'])}); run eval-agents with "
                         f"--agents all,{ckpt}")
    out = Path(a.out)
    # not the training state (every rank's episodes): the published file is for acting
    extra = {k: v for k, v in raw["extra"].items() if k != "ranks"}
    state, refs = slim_state(policy)  # a frozen-features policy: the encoders by reference
    save_policy(out, policy, extra | refs, state_dict=state)
    size = _checked_size(out, ckpt)
    args = raw["extra"].get("args", run_cfg.get("args", {}))
    from activerir.training.policy import train_command

    command = train_command(args)
    scores = {name: {k: r[k] for k in ("final_error_mean", "final_error_sem", "samples_mean",
                                       "explored_area_mean")}
              for name, r in report["agents"].items()}
    card = {"weights": out.name, "bytes": size, "update": raw["extra"].get("update"),
            "policy": raw["config"], "config_hash": raw["config_hash"],
            "trained_with": command, "train_args": args, "env": raw["extra"].get("env"),
            "reward_model": run_cfg.get("reward_model"),
            "best_val_final_error": _finite_or_none(raw["extra"].get("best_val")),
            "history": raw["extra"].get("history", []),
            "compute": raw["extra"].get("totals"),
            "evaluation": {"report": a.eval_json, "agent": label, "scores": scores,
                           "episodes": len(report["agents"][label]["episodes"]),
                           "split": report["args"]["split"], "renderer": report["model"]},
            "published": time.strftime("%Y-%m-%d"), "note": a.note}
    write_json_atomic(out.with_suffix(".card.json"), card)
    n = card["evaluation"]["episodes"]
    reward = args.get("reward", "activerir")
    lines = [f"# {out.name}: the {raw['config'].get('preset', '?')}-preset policy, reward "
             f"{reward}", "",
             f"- trained with: `{command}`",
             f"- {card['update']} "
             f"{'imitation (teacher ' + args['imitate'] + ')' if args.get('imitate') else 'PPO'}"
             f" updates, reward renderer {card['reward_model']}, "
             + (f"best validation final STFT L1 {card['best_val_final_error']}"
                if card["best_val_final_error"] is not None else "no validation run"),
             *([_compute_line(card["compute"])] if card["compute"] else []),
             f"- {size / 2**20:.1f} MiB", *([f"- {a.note}"] if a.note else []), "",
             f"## Scores ({n} {card['evaluation']['split']} episodes per agent, "
             f"`{a.eval_json}`)", "",
             "| agent | final STFT L1 (1e-3) | ± s.e. | samples | explored m² |",
             "|---|---|---|---|---|"]
    for name, r in sorted(scores.items(), key=lambda kv: kv[1]["final_error_mean"]):
        mark = " (this policy)" if name == label else ""
        lines.append(f"| {name}{mark} | {r['final_error_mean'] * 1e3:.3f} | "
                     f"{r['final_error_sem'] * 1e3:.3f} | {r['samples_mean']:.1f} | "
                     f"{r['explored_area_mean']:.1f} |")
    with atomic_path(out.with_suffix(".card.md"), suffix=".md") as tmp:
        Path(tmp).write_text("\n".join(lines) + "\n")
    return card


def _finite_or_none(value: float | None) -> float | None:
    """A run's best validation error for the card; None where none was measured (a run with
    ``--val-episodes 0`` keeps infinity, which strict JSON cannot hold)."""
    return float(value) if value is not None and math.isfinite(value) else None


def _warm_chain(totals: dict[str, Any]) -> list[dict[str, Any]]:
    """The runs a policy's compute totals stand on: its own, then each warm start's in turn."""
    chain = [totals]
    while isinstance(chain[-1].get("init_from"), dict):
        chain.append(chain[-1]["init_from"])
    return chain


def _compute_line(totals: dict[str, Any]) -> str:
    """The card's line on a policy's training compute: this run's, and the sum over every run
    it was warm-started from, each warm start named."""
    chain = _warm_chain(totals)
    line = (f"- total compute: {totals['steps']:,} environment steps, "
            f"{totals['wall_s'] / 3600:.2f} h wall over {totals['runs']} run(s)")
    if len(chain) > 1:
        starts = ", ".join(f"`{w['checkpoint']}` ({w['steps']:,} steps, {w['wall_s'] / 3600:.2f} h)"
                           for w in chain[1:])
        line += (f", after warm starts from {starts}; with them "
                 f"{sum(int(w['steps']) for w in chain):,} steps, "
                 f"{sum(float(w['wall_s']) for w in chain) / 3600:.2f} h over "
                 f"{sum(int(w.get('runs', 1)) for w in chain)} runs")
    return line


def cmd_publish_policy(a: PublishPolicyArgs) -> int:
    card = publish_policy(a)
    print(json.dumps({"weights": a.out, "bytes": card["bytes"]}))
    return 0
