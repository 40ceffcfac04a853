"""Table II at one equal budget: every reward row trained from the same start for the same steps.

Each row of the paper's reward ablations (``activerir.evaluation.report.ABLATIONS``) is a
``train-policy`` run under ``--out-root/<reward>``, warm-started from ``--init-from`` (the same
file for every row) and trained for ``--steps`` environment steps with the same preset,
hyperparameters, validation episodes and processes. Rows run one after another; a row that
has its steps is skipped, one that stopped part-way is resumed exactly (``--resume``), so the
command can be run again and again, on a new machine too, until every row is done. It stops,
with the row in progress checkpointed, once ``--max-minutes`` of training have been spent.

    python scripts/table2_budget.py --max-minutes 120          # and again until "all rows done"

The runs' learning curves (JSON and PNG) and cards (``RUN.md``) are train-policy's own. A
finished row's weights at the budget are kept as ``final.pt`` (its ``last.pt`` without the
optimizer); each row's ``final.pt`` is then scored on the test episodes with ``activerir
eval-agents``, published into the weights' ``ablations/`` folder with ``activerir
publish-policy`` (the same weights, one committed copy: ``final.pt`` itself is not committed)
and ``activerir reproduce`` re-scores Table II. Each invocation (``--dry-run`` too) rewrites
``--out-root``'s ``README.md`` (where every started row stands on its validation episodes)
and ``learning_curves.png`` (every row's curves on one figure). The last line printed is one
JSON object: each row's steps and whether it is done.
"""
import argparse
import json
import math
import os
import subprocess
import sys
import time
from pathlib import Path

from activerir.evaluation.report import ABLATIONS
from activerir.io import write_text_atomic
from activerir.training.curves import CURVE_JSON, load_curves, plot_curves

FINAL = "final.pt"


def row_steps(out: Path) -> int:
    """Environment steps a row's run folder holds (0 when it has not started)."""
    try:
        result = json.loads((out / "train_result.json").read_text())
    except (OSError, ValueError):
        return 0
    return int(result.get("totals", {}).get("steps", 0))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=1_000_000, help="environment steps per row")
    ap.add_argument("--rows", default=",".join(ABLATIONS.values()),
                    help="rewards, comma-separated (default: every Table II row)")
    ap.add_argument("--init-from", default="src/activerir/assets/weights/policy-cpu.pt",
                    help="the start every row is warm-started from")
    ap.add_argument("--preset", default="fast-guided")
    ap.add_argument("--out-root", default="checkpoints/table2")
    ap.add_argument("--procs", type=int, default=2, help="torchrun processes (one per core)")
    ap.add_argument("--num-envs", type=int, default=8, help="environments per process")
    ap.add_argument("--rollout-steps", type=int, default=128)
    ap.add_argument("--gamma", type=float, default=0.99,
                    help="PPO discount of every row (train-policy --gamma)")
    ap.add_argument("--entropy-coef", type=float, default=0.01,
                    help="the entropy bonus of every row (train-policy --entropy-coef)")
    ap.add_argument("--gae-lambda", type=float, default=0.95,
                    help="GAE's lambda of every row (train-policy --gae-lambda; 1: the "
                         "returns themselves, no bootstrapped critic in the advantages)")
    ap.add_argument("--max-minutes", type=float, default=120.0,
                    help="training minutes this invocation may spend over all rows")
    ap.add_argument("--compare-root", default="",
                    help="also draw the same rows of another out-root (another setting) in "
                         "the summary's table and figure")
    ap.add_argument("--dry-run", action="store_true",
                    help="print the commands (and refresh the summary) only")
    a = ap.parse_args()
    rows = [r for r in a.rows.split(",") if r]
    unknown = sorted(set(rows) - set(ABLATIONS.values()))
    if unknown:
        raise SystemExit(f"--rows: {', '.join(unknown)} not Table II rewards; expected some "
                         f"of {', '.join(ABLATIONS.values())}")
    if not Path(a.init_from).exists():
        raise SystemExit(f"--init-from {a.init_from}: no such file")
    per_update = a.procs * a.num_envs * a.rollout_steps
    updates = math.ceil(a.steps / per_update)
    t0 = time.monotonic()
    status: dict[str, dict[str, object]] = {}
    for reward in rows:
        out = Path(a.out_root) / reward
        left = a.max_minutes - (time.monotonic() - t0) / 60.0
        done = row_steps(out) >= updates * per_update
        if not done and left >= 5.0:
            cmd = [str(Path(sys.executable).parent / "torchrun"), "--nproc-per-node",
                   str(a.procs), "-m", "activerir.cli", "train-policy", "--preset", a.preset,
                   "--reward", reward, "--out", str(out), "--updates", str(updates),
                   "--num-envs", str(a.num_envs), "--rollout-steps", str(a.rollout_steps),
                   "--init-from", a.init_from, "--reward-scale", "0.001", "--critic-lr", "1e-2",
                   "--val-episodes", "40", "--val-every", "50", "--checkpoint-minutes", "5",
                   "--gamma", str(a.gamma), "--gae-lambda", str(a.gae_lambda),
                   "--entropy-coef", str(a.entropy_coef),
                   "--max-minutes", f"{left:.1f}", "--threads", "1",
                   "--no-progress", "--resume"]
            print(" ".join(cmd), file=sys.stderr, flush=True)
            if not a.dry_run:
                env = {**os.environ, "OMP_NUM_THREADS": "1", "MALLOC_ARENA_MAX": "2"}
                rc = subprocess.call(cmd, env=env)
                if rc:
                    raise SystemExit(f"row {reward}: train-policy exited with {rc}; its last "
                                     "checkpoint is kept, run this again to resume it")
            done = row_steps(out) >= updates * per_update
        if done and not a.dry_run and (out / "last.pt").exists() \
                and not (out / FINAL).exists():
            export_final(out)
        status[reward] = {"steps": row_steps(out), "done": done,
                          "final": str(out / FINAL) if (out / FINAL).exists() else None}
    summary = summarize(Path(a.out_root), rows, updates * per_update,
                        Path(a.compare_root) if a.compare_root else None)
    print(json.dumps({"steps_per_row": updates * per_update, "rows": status,
                      "all_done": all(s["done"] for s in status.values()), **summary}))


def export_final(out: Path) -> Path:
    """``out/final.pt``: the weights a finished row ends with (its ``last.pt`` without the
    optimizer and the processes' running state, 0.4 MB against 3.3), which Table II scores:
    every row at the budget, none picked by its validation episodes (on which several rows
    never beat their start, so ``best.pt`` would be the start itself)."""
    from activerir.models.policy import load_policy
    from activerir.training.policy import save_slim

    policy, ck = load_policy(out / "last.pt")
    extra = {k: v for k, v in ck["extra"].items() if k not in ("ranks", "train_curve")}
    return save_slim(out / FINAL, policy, extra)


def summarize(root: Path, rows: list[str], budget: int,
              compare: Path | None = None) -> dict[str, object]:
    """Every started row's validation curve on one figure (``learning_curves.png``) and a
    table of where each stands (``README.md``), both under ``root``; their paths. With
    ``compare``, the same rows under that out-root too, labelled by its folder name."""
    records, folders = {}, {}
    for where in (root, compare) if compare is not None else (root,):
        for reward in rows:
            key = reward if compare is None else f"{reward} ({where.name})"
            try:
                records[key] = load_curves(where / reward / CURVE_JSON)
            except ValueError:
                continue  # not started
            folders[key] = where / reward
    if not records:
        return {}
    label = {v: k for k, v in ABLATIONS.items()}
    lines = [f"# Table II at one budget: {budget:,} environment steps a row", "",
             "Written by `python scripts/table2_budget.py` from each row's "
             "`learning_curve.json`: validation final STFT L1 on the rows' own seeded "
             "validation episodes (40, the same for every row). Every row starts from the "
             "same weights (its step 0; the uniform-sampling row samples on the fixed schedule, "
             "so its step 0 scores otherwise). `last` is the weights at the end, a finished "
             "row's `final.pt`, which Table II scores (published as "
             "`src/activerir/assets/weights/ablations/policy-<reward>.pt`); `best` is the best "
             "validation point (train-policy's `best.pt`, at step 0 when a row never beat its "
             "start).", "",
             "| row | reward | steps | best (1e-3) | at steps | last (1e-3) | done |",
             "|---|---|---|---|---|---|---|"]
    for reward, rec in records.items():
        val = rec["val"]
        finished = row_steps(folders[reward])  # 0 until the row's run has ended once
        done = finished >= budget
        steps = max([finished] + [int(r["steps"]) for r in rec["train"]])
        best = min(val, key=lambda r: r["val_final_error"]) if val else None
        cells = ([f"{best['val_final_error'] * 1e3:.3f}", f"{int(best['steps']):,}",
                  f"{val[-1]['val_final_error'] * 1e3:.3f}"] if best else ["", "", ""])
        name = folders[reward].name  # the reward, without the out-root's label
        where = "" if compare is None else f" ({folders[reward].parent.name})"
        lines.append(f"| {label.get(name, name)}{where} | {name} | {steps:,} | "
                     + " | ".join(cells) + f" | {'yes' if done else 'no'} |")
    png = plot_curves(records, root / "learning_curves.png")
    lines += ["", "![validation curves of every row](learning_curves.png)", ""]
    write_text_atomic(root / "README.md", "\n".join(lines))
    return {"summary": str(root / "README.md"), "curves": str(png)}


if __name__ == "__main__":
    main()
