"""Learning curves of a policy run: ``learning_curve.json`` and ``learning_curve.png``.

``train-policy`` keeps two series against the run's environment steps (every run that
continued it counted, so a resumed run's curve goes on where it stopped):

- ``val``: one row per validation, the mean final STFT L1 of the seeded validation episodes
  and their mean return (the choice of checkpoint is made on these);
- ``train``: one row per update that finished training episodes, their mean return and samples.

Both are kept in the run's checkpoints and rewritten, as JSON and as a two-panel PNG, at every
validation and when the run stops. :func:`plot_curves` redraws the PNG from a JSON file (and
several runs' curves on one figure, for Table II).
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

from activerir.io import save_figure_atomic, write_json_atomic

CURVE_FORMAT_VERSION = 1
CURVE_JSON, CURVE_PNG = "learning_curve.json", "learning_curve.png"


def curve_record(val: Sequence[dict[str, float]], train: Sequence[dict[str, float]],
                 meta: dict[str, Any]) -> dict[str, Any]:
    """The JSON object of a run's curves (``meta``: what made them: preset, reward, ...)."""
    for name, rows in (("val", val), ("train", train)):
        for r in rows:
            if "steps" not in r:
                raise ValueError(f"a {name} row without its environment steps: {r}")
    return {"format_version": CURVE_FORMAT_VERSION, "meta": meta, "val": list(val),
            "train": list(train)}


def write_curves(out: str | Path, val: Sequence[dict[str, float]],
                 train: Sequence[dict[str, float]], meta: dict[str, Any]) -> tuple[Path, Path]:
    """Write ``out/learning_curve.json`` and ``.png`` atomically; returns both paths."""
    out = Path(out)
    record = curve_record(val, train, meta)
    write_json_atomic(out / CURVE_JSON, record)
    png = plot_curves({str(meta.get("label", out.name)): record}, out / CURVE_PNG)
    return out / CURVE_JSON, png


def load_curves(path: str | Path) -> dict[str, Any]:
    """A ``learning_curve.json``; ValueError for another format or a file that is not one."""
    import json

    try:
        record = json.loads(Path(path).read_text())
    except (OSError, ValueError) as e:
        raise ValueError(f"{path}: not a readable learning curve ({e})") from None
    if not isinstance(record, dict) or record.get("format_version") != CURVE_FORMAT_VERSION:
        got = record.get("format_version") if isinstance(record, dict) else None
        raise ValueError(f"{path}: learning-curve format {got!r}, expected "
                         f"{CURVE_FORMAT_VERSION}")
    return record


def _smooth(ys: list[float], window: int) -> list[float]:
    out, acc = [], 0.0
    for i, y in enumerate(ys):
        acc += y
        if i >= window:
            acc -= ys[i - window]
        out.append(acc / min(i + 1, window))
    return out


def plot_curves(records: dict[str, dict[str, Any]], path: str | Path) -> Path:
    """Validation final STFT L1 (left) and return (right) against environment steps, one
    line per record (label -> :func:`curve_record`); training returns smoothed, dotted."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (ax, bx) = plt.subplots(1, 2, figsize=(11, 4))
    for i, (label, rec) in enumerate(records.items()):
        color = f"C{i % 10}"
        val = rec.get("val", [])
        if val:
            xs = [r["steps"] / 1e6 for r in val]
            ax.plot(xs, [r["val_final_error"] * 1e3 for r in val], "o-", ms=3, color=color,
                    label=label)
            bx.plot(xs, [r["val_return"] for r in val], "o-", ms=3, color=color,
                    label=f"{label}, validation")
        train = [r for r in rec.get("train", []) if "return" in r]
        if train:
            bx.plot([r["steps"] / 1e6 for r in train],
                    _smooth([r["return"] for r in train], 20), ":", color=color, alpha=0.8,
                    label=f"{label}, training (smoothed)")
    ax.set(xlabel="environment steps (millions)", ylabel="validation final STFT L1 (1e-3)",
           title="validation episodes: final error")
    bx.set(xlabel="environment steps (millions)", ylabel="episode return",
           title="return")
    for a in (ax, bx):
        a.grid(alpha=0.3)
        if a.lines:
            a.legend(fontsize=7)
    fig.tight_layout()
    return save_figure_atomic(fig, path)


RUN_CARD = "RUN.md"


def run_card(result: dict[str, Any], args: dict[str, Any], commands: list[str],
             world_size: int = 1, renderer: str = "") -> str:
    """A run folder's card (Markdown): what trained it (every run's command line, in order,
    and the reward's renderer), its compute added up over every run that continued it (and
    the warm starts it stands on), and its validation curve's best point."""
    tot = result["totals"]
    lines = [f"# Policy run `{Path(args['out']).name}`: preset {args['preset']}, reward "
             f"{args['reward']}", "",
             f"Trained by {world_size} process(es)"
             + (f" (`torchrun --nproc-per-node {world_size} -m activerir.cli train-policy "
                "...`)" if world_size > 1 else "")
             + ". The last command with `--resume` (or `--resume-from last.pt`), launched the "
             "same way, continues it exactly: the same data, renderer and number of "
             "processes.", "",
             "## Commands, one per run", ""]
    lines += [f"{i + 1}. `{c}`" for i, c in enumerate(commands)]
    if renderer:
        lines += ["", f"Reward renderer: {renderer}."]
    lines += ["", "## Compute", "",
              f"- this run folder: {int(tot['steps']):,} environment steps, "
              f"{float(tot['wall_s']) / 3600:.2f} h wall over {int(tot['runs'])} run(s), "
              f"{int(result['update'])} updates"]
    warm = tot.get("init_from")
    steps, hours = int(tot["steps"]), float(tot["wall_s"]) / 3600
    while isinstance(warm, dict):
        lines.append(f"- after the warm start `{warm.get('checkpoint', '?')}`: "
                     f"{int(warm.get('steps', 0)):,} steps, "
                     f"{float(warm.get('wall_s', 0.0)) / 3600:.2f} h")
        steps += int(warm.get("steps", 0))
        hours += float(warm.get("wall_s", 0.0)) / 3600
        warm = warm.get("init_from")
    lines.append(f"- in all: {steps:,} environment steps, {hours:.2f} h")
    val = result.get("history", [])
    if val:
        best = min(val, key=lambda r: r["val_final_error"])
        lines += ["", "## Validation", "",
                  f"{len(val)} validations on split {args['val_split']} "
                  f"({args['val_episodes']} seeded episodes each); best final STFT L1 "
                  f"{best['val_final_error'] * 1e3:.3f}e-3 at {int(best['steps']):,} steps "
                  f"(update {int(best['update'])}, `best.pt`); last "
                  f"{val[-1]['val_final_error'] * 1e3:.3f}e-3 at {int(val[-1]['steps']):,}.",
                  "", f"![learning curve]({CURVE_PNG})"]
    return "\n".join(lines) + "\n"


__all__ = ["CURVE_FORMAT_VERSION", "CURVE_JSON", "CURVE_PNG", "RUN_CARD", "curve_record",
           "load_curves", "plot_curves", "run_card", "write_curves"]
