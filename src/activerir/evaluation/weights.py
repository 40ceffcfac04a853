"""``activerir publish-weights``: turn a trained checkpoint into the committed demo weights.

The published file is the checkpoint without its optimizer state (an FS-RIR checkpoint that
``load_checkpoint`` and ``eval-renderer --model`` read), next to a card in Markdown and JSON:
the command and config that trained it, the dataset it saw (profile and config hash), and
what it scores in an evaluation report from ``activerir eval-renderer --json``.
"""

from __future__ import annotations

import json
import time
from dataclasses import dataclass
from pathlib import Path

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
    size = out.stat().st_size
    if size > MAX_BYTES:
        out.unlink()
        raise ValueError(f"{ckpt}: {size / 2**20:.1f} MiB published is over the "
                         f"{MAX_BYTES / 2**20:.0f} MiB limit; publish a smaller preset")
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


__all__ = ["DEFAULT_WEIGHTS", "PublishArgs", "cmd_publish", "default_weights", "publish"]


def cmd_publish(a: PublishArgs) -> int:
    card = publish(a)
    print(json.dumps({"weights": a.out, "bytes": card["bytes"]}))
    return 0
