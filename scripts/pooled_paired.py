"""Paired differences of one agent against others, pooled over several eval-agents reports.

Each report's episodes are paired by (scene, seed) as in ``activerir eval-agents``; the reports
must hold disjoint episodes (different ``--seed``s), so pooling them is one larger paired test.
Prints a markdown table (per report and pooled, Student's t 95% CIs as eval-agents computes
them); the last line is one JSON object.

    .venv/bin/python scripts/pooled_paired.py results/levers/policy_test_lite.json \
        results/levers/fresh96_lite.json results/levers/fresh192_lite.json \
        --agent policy-cpu --against frontier,policy-exploration
"""
import argparse
import json
import sys

from activerir.evaluation.agents_eval import paired_stats


def episodes(report: dict, agent: str, path: str) -> dict[tuple, dict]:
    if agent not in report["agents"]:
        sys.exit(f"{path}: no agent {agent!r} (has {', '.join(report['agents'])})")
    return {(e["scene_id"], e["seed"]): e for e in report["agents"][agent]["episodes"]}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("reports", nargs="+", help="eval-agents JSON files")
    ap.add_argument("--agent", default="policy-cpu")
    ap.add_argument("--against", default="frontier,policy-exploration")
    a = ap.parse_args()
    others = [o for o in a.against.split(",") if o]
    reports = {p: json.load(open(p)) for p in a.reports}
    pooled: dict[str, dict[tuple, dict]] = {n: {} for n in [a.agent, *others]}
    rows, out = [], {"agent": a.agent, "reports": a.reports, "per_report": {}, "pooled": {}}
    for path, rep in reports.items():
        mine = episodes(rep, a.agent, path)
        out["per_report"][path] = {}
        for o in others:
            theirs = episodes(rep, o, path)
            if set(theirs) != set(mine):
                sys.exit(f"{path}: {o!r} and {a.agent!r} were not run on the same episodes")
            s = paired_stats(rep, a.agent, o)
            out["per_report"][path][o] = s
            rows.append((path, o, s))
        for n in pooled:
            eps = episodes(rep, n, path)
            if set(eps) & set(pooled[n]):
                sys.exit(f"{path}: episodes already in another report (use disjoint --seed)")
            pooled[n].update(eps)
    keys = sorted(pooled[a.agent])
    merged = {"agents": {n: {"episodes": [pooled[n][k] for k in keys]} for n in pooled}}
    for o in others:
        s = paired_stats(merged, a.agent, o)
        out["pooled"][o] = s
        rows.append(("pooled", o, s))
    print(f"| {a.agent} minus | report | episodes | mean (1e-3) | 95% CI |")
    print("|---|---|---|---|---|")
    for path, o, s in rows:
        print(f"| {o} | {path} | {s['episodes']} | {s['mean'] * 1e3:+.3f} | "
              f"[{s['ci95_low'] * 1e3:+.3f}, {s['ci95_high'] * 1e3:+.3f}] |")
    print(json.dumps(out))


if __name__ == "__main__":
    main()
