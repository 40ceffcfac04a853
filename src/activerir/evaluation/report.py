"""The ``activerir reproduce`` report's text and figures: the paper's numbers, the claims set
beside ours, the README and the Fig. 4 plots.

Split from :mod:`activerir.evaluation.reproduce` (which runs the experiments and re-exports
every name here): this module only formats a finished report dict.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from activerir.io import save_figure_atomic

if TYPE_CHECKING:
    from activerir.evaluation.reproduce import ReproduceArgs


#: the paper's MP3D results (STFT L1, 1e-3; reference.md Sec. 1)
PAPER_TABLE_I = {"greedy": 14.46, "forward": 14.68, "random": 13.04, "activerir": 8.08}
PAPER_TABLE_II = {"uniform sampling": 8.24, "V": 8.15, "N": 8.11, "V+N": 8.15, "V+A": 8.21,
                  "N+A": 8.15, "local acoustic": 8.11, "ActiveRIR (V+N+A)": 8.08}
PAPER_RANDOM_SAMPLES_TO_MATCH = 86
#: Table II rows: label -> the ``train-policy --reward`` name whose committed weights score it
ABLATIONS = {"uniform sampling": "uniform-sampling", "V": "coverage", "N": "novelty",
             "V+N": "exploration", "V+A": "coverage-acoustic", "N+A": "novelty-acoustic",
             "local acoustic": "local", "ActiveRIR (V+N+A)": "activerir"}
BASELINE_AGENTS = ("random", "forward", "greedy", "uniform", "frontier")
def _plot_fig4_naf(rows: dict[str, list[dict[str, Any]]], path: Path) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names = [f"{e['scene_id']}\nseed {e['seed']}" for e in rows["activerir"]]
    x = np.arange(len(names))
    fig, ax = plt.subplots(figsize=(max(6.0, 0.9 * len(names) + 2), 4))
    for i, (who, colour) in enumerate((("activerir", "tab:purple"), ("random", "tab:gray"))):
        vals = [e["final_error"] * 1e3 for e in rows[who]]
        ax.bar(x + (i - 0.5) * 0.38, vals, 0.38, color=colour,
               label=f"NAF on {who}'s context (mean {np.mean(vals):.2f})")
    ax.set_xticks(x, names, fontsize=6, rotation=30, ha="right")
    ax.set_ylabel("STFT L1 (1e-3), low-noise ground truth")
    ax.set_title("Fig. 4 left: NAF fitted on each agent's samples")
    ax.legend(fontsize=7)
    ax.grid(axis="y", alpha=0.3)
    fig.tight_layout()
    return save_figure_atomic(fig, path)


def _plot_fig4(sizes: list[int], errors: list[float], report: dict[str, Any], path: Path
               ) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 4))
    ax.plot(sizes, [e * 1e3 for e in errors], "o-", color="k",
            label="renderer, uniformly random samples")
    for i, (name, r) in enumerate(sorted(report["agents"].items())):
        ax.axhline(r["final_error_mean"] * 1e3, color=f"C{i}", ls="--", lw=1,
                   label=f"{name} ({r['samples_mean']:.0f} samples)")
    ax.set_xscale("log")
    ax.set_xlabel("random samples in the context")
    ax.set_ylabel("STFT L1 (1e-3), low-noise ground truth")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7)
    fig.tight_layout()
    return save_figure_atomic(fig, path)


def _claims(r: dict[str, Any]) -> list[tuple[str, str, str, bool | None]]:
    """(claim, paper, ours, holds) rows of the summary."""
    t1 = r["table_i"]
    rows: list[tuple[str, str, str, bool | None]] = []
    pol = r["policies"].get(r["activerir_agent"] or "")
    if pol is not None and "ratio_to_random" in pol:
        beats = all(pol["paired"][b]["ci95_high"] < 0 for b in BASELINE_AGENTS
                    if b in pol["paired"])
        rows.append(("ActiveRIR beats every baseline (paired 95% CI below 0)", "yes",
                     "yes" if beats else "no", beats))
        rows.append(("ActiveRIR / Random final error", f"{8.08 / 13.04:.2f}",
                     f"{pol['ratio_to_random']:.2f}", pol["ratio_to_random"] <= 0.8))
    else:
        rows.append(("ActiveRIR beats every baseline", "yes", "no committed policy", None))
    if "random" in t1 and "greedy" in t1:
        rows.append(("Random beats Greedy", "yes (13.04 vs 14.46)",
                     f"{'yes' if t1['random'] < t1['greedy'] else 'no'} ({t1['random'] * 1e3:.2f}"
                     f" vs {t1['greedy'] * 1e3:.2f})", t1["random"] < t1["greedy"]))
    m = r["fig4"]["random_samples_to_match"]
    n = r["args"]["sample_budget"]
    rows.append((f"random samples the renderer needs to match {r['fig4']['level_agent']}'s {n}",
                 str(PAPER_RANDOM_SAMPLES_TO_MATCH), "never (within the sizes tried)"
                 if m is None else f"{m:.0f}", None if m is None else m > n))
    nf = r.get("fig4_naf")
    if nf is not None:
        p = nf["paired"]
        rows.append(("NAF fitted on ActiveRIR's samples beats NAF on Random's (paired 95% CI "
                     "below 0)", "yes (Fig. 4 left)",
                     f"{nf['final_error_mean']['activerir'] * 1e3:.2f} vs "
                     f"{nf['final_error_mean']['random'] * 1e3:.2f} ({nf['episodes']} episodes)",
                     p["ci95_high"] < 0))
    t2 = {k: v for k, v in r["table_ii"].items() if v is not None}
    full = "ActiveRIR (V+N+A)"
    if full in t2 and len(t2) > 1:
        top = min(t2, key=t2.__getitem__)
        rows.append(("the full reward is Table II's best row", "yes (8.08)",
                     f"{'yes' if top == full else 'no'} (best: {top} {t2[top] * 1e3:.2f}, full "
                     f"{t2[full] * 1e3:.2f})", top == full))
    nz = r.get("pose_noise")
    if nz is not None:  # the paper's robustness row: +0.2% with noise; "little" here: <= 5%
        rows.append(("pose and actuation noise costs ActiveRIR little (at most 5%)",
                     "8.08 -> 8.10", f"{nz['clean'] * 1e3:.2f} -> {nz['noisy'] * 1e3:.2f}",
                     nz["noisy"] <= 1.05 * nz["clean"]))
    h = r["headroom"]
    key = f"oracle{n}_over_random{n}"
    if h is not None and key in h["ratios"]:
        o = h["ratios"][key]
        rows.append((f"where the samples are taken matters: greedy oracle {n} / random {n}",
                     "0.62 (ActiveRIR / Random agent)", f"{o:.2f}", o <= 0.75))
    return rows


def _changed_flags(a: ReproduceArgs) -> str:
    """The command-line flags that differ from the defaults (as given, before --quick)."""
    from activerir.io import changed_flags

    return changed_flags(a)


def _readme(r: dict[str, Any], table_i: str, paired: str, a: ReproduceArgs,
            given: ReproduceArgs) -> str:
    yes = {True: "holds", False: "**does not hold**", None: "n/a"}
    cmd = "activerir reproduce" + _changed_flags(given)
    lines = [f"# ActiveRIR reproduced on our scenes ({a.profile} profile, {a.split} split)", "",
             f"Regenerate with `{cmd}` ({r['seconds'] / 60:.1f} min on this machine). Every "
             "number below was measured by that command, except the headroom ratios, which "
             f"come from `{(r['headroom'] or {}).get('source')}`"
             + (f", and the episodes of {', '.join(r['reused']['agents'])}, kept from "
                f"{' and '.join('`' + f + '`' for f in r['reused']['from'])} (eval-agents runs "
                "of the same seeded episodes, renderer and data; without those files they run "
                "again)" if r.get("reused", {}).get("agents") else "")
             + ". STFT L1 in 1e-3 against the "
             f"low-noise ground truth; renderer {r['renderer']}; "
             f"{r['episodes_per_agent']} seeded episodes per agent.", "",
             "## Summary: the paper's claims, as measured", "",
             "| claim | paper (MP3D) | ours | |", "|---|---|---|---|"]
    lines += [f"| {c} | {p} | {o} | {yes[h]} |" for c, p, o, h in _claims(r)]
    lines += ["", "## Table I: agents", "", table_i, "",
              "Paper (MP3D): " + ", ".join(f"{k} {v}" for k, v in PAPER_TABLE_I.items()), ""]
    lines += [paired, ""]
    if r.get("table_ii_agents"):
        lines += ["Table II's policies are compared in Table II (`results.json` has each "
                  f"one's paired differences to every agent); the best agent of all is "
                  f"{r['best_agent']} ({r['table_i'][r['best_agent']] * 1e3:.3f}e-3).", ""]
    full = r.get("table_ii_agents", {}).get("activerir")
    lines += ["## Table II: reward ablations", "",
              "Each row is the policy trained with that reward (committed in the weights' "
              "`ablations/` folder, its card says how; `RL steps` is its training's "
              "environment steps, from its card; `settles` is the first step from which "
              "its mean error stays within 5% of its final value, about when it has spent "
              "its samples); the last column is its final error "
              f"minus the full reward's row ({full}), paired over the same episodes.", "",
              "| reward | paper | ours | policy | RL steps | settles | "
              "minus the full reward, 95% CI |",
              "|---|---|---|---|---|---|---|"]
    steps, settle = r.get("table_ii_steps", {}), r.get("table_ii_settle", {})
    for label, v in r["table_ii"].items():
        ours = "not trained (no committed weights)" if v is None else f"{v * 1e3:.3f}"
        who = r.get("table_ii_agents", {}).get(ABLATIONS[label], "")
        pd = r.get("table_ii_paired", {}).get(label)
        diff = "" if pd is None or who == full else (
            f"{pd['mean'] * 1e3:+.3f} [{pd['ci95_low'] * 1e3:+.3f}, "
            f"{pd['ci95_high'] * 1e3:+.3f}]")
        n = steps.get(label)
        lines.append(f"| {label} | {PAPER_TABLE_II[label]} | {ours} | {who} | "
                     f"{'' if n is None else f'{n:,}'} | {settle.get(label, '')} | {diff} |")
    t2 = {k: v for k, v in r["table_ii"].items() if v is not None}
    if t2:
        top = min(t2, key=t2.__getitem__)
        lines += ["", f"The best row: {top} ({t2[top] * 1e3:.3f}e-3)."]
    f4 = r["fig4"]
    lines += ["", "## Figures", "", "Fig. 3, error against time step:", "",
              "![error vs step](fig3_error_vs_step.png)", "",
              "Fig. 4, the renderer with uniformly random samples against context size, beside "
              "the agents' final errors:", "", "![random samples](fig4_random_samples.png)", "",
              "| random samples | " + " | ".join(str(s) for s in f4["sizes"]) + " |",
              "|---|" + "---|" * len(f4["sizes"]),
              "| STFT L1 | " + " | ".join(f"{e * 1e3:.2f}" for e in f4["stft_l1"]) + " |", ""]
    nf = r.get("fig4_naf")
    if nf is not None:
        p, m = nf["paired"], nf["final_error_mean"]
        lines += ["Fig. 4 left, a NAF fitted on the agent's samples (preset "
                  f"{nf['naf_preset']}, {nf['naf_steps']} steps) of {nf['episodes']} episodes "
                  f"(the first of each of {nf['scenes']} scenes), scored on the "
                  f"{nf['queries_per_scene']} evaluation queries of each scene (the paper uses "
                  f"100): {nf['agents']['activerir']}'s context {m['activerir'] * 1e3:.2f}e-3, "
                  f"Random's {m['random'] * 1e3:.2f}e-3; paired difference "
                  f"{p['mean'] * 1e3:+.2f}e-3, 95% CI [{p['ci95_low'] * 1e3:+.2f}, "
                  f"{p['ci95_high'] * 1e3:+.2f}]. The renderer on the same contexts: "
                  f"{nf['renderer_error_mean']['activerir'] * 1e3:.2f} and "
                  f"{nf['renderer_error_mean']['random'] * 1e3:.2f}e-3.", "",
                  f"![NAF on the agents' contexts]({nf['figure']})", ""]
    nz = r.get("pose_noise")
    if nz is not None:
        p = nz["paired"]
        lines += ["## Pose and actuation noise", "",
                  f"{nz['agent']} over the same episodes with noisy pose readings and "
                  f"actuation ({', '.join(f'{k} {v:.4g}' for k, v in nz['noise'].items())}; "
                  f"metres and radians), the agent's pose its {nz.get('pose_estimate', 'reading')}"
                  f" estimate, the renderer given "
                  f"{'those poses' if nz.get('context_poses') == 'reading' else 'the true poses'}"
                  ": final STFT L1 "
                  f"{nz['clean'] * 1e3:.3f} -> {nz['noisy'] * 1e3:.3f}e-3 (the paper: 8.08 -> "
                  f"8.10); noisy minus clean, paired: {p['mean'] * 1e3:+.3f}e-3, 95% CI "
                  f"[{p['ci95_low'] * 1e3:+.3f}, {p['ci95_high'] * 1e3:+.3f}].", ""]
    pics = r.get("episode_pictures") or {}
    if pics:
        lines += ["## ActiveRIR's best and worst test episodes", ""]
        for which, e in pics.items():
            lines += [f"{which.capitalize()}: {e['scene_id']}, seed {e['seed']}, final STFT L1 "
                      f"{e['final_error'] * 1e3:.3f}e-3 (run again for the picture: "
                      f"{e['rerun_final_error'] * 1e3:.3f}e-3), {e['explored_area']:.0f} m² "
                      "explored.", "", f"![{which} episode]({e['file']})", ""]
    if r["headroom"] is not None:
        lines += ["## Headroom", "", "| ratio | measured |", "|---|---|"]
        lines += [f"| {k} | {v:.3f} |" for k, v in r["headroom"]["ratios"].items()]
        lines.append("")
    return "\n".join(lines)

