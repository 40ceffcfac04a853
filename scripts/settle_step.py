"""When each agent's error stops falling: the step its mean error curve settles for good.

Reads an ``eval-agents`` JSON (its agents' ``curve_mean``: the mean final-STFT-L1-so-far at
every step) and prints, per agent, the first step after which the curve stays within
``--within`` (default 5%) of its final value, and the error at ``--at`` steps relative to the
final one. An agent that has taken its samples stops improving, so the settling step tells
when a policy spends its sample budget: Table II's rows with a free sample bit settle within
the first quarter of the episode, the sampling schedules near its end.

    python scripts/settle_step.py results/table2_test.json

The last line printed is one JSON object: each agent's settling step, error at ``--at`` over
final, and final error (1e-3).
"""
import argparse
import json
from pathlib import Path

from activerir.evaluation.agents_eval import settle_step


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("report", help="an eval-agents JSON file")
    ap.add_argument("--within", type=float, default=0.05, help="fraction of the final error")
    ap.add_argument("--at", type=int, default=50, help="the step to compare with the final")
    a = ap.parse_args()
    agents = json.loads(Path(a.report).read_text())["agents"]
    rows = {}
    for name, r in sorted(agents.items(), key=lambda kv: kv[1]["final_error_mean"]):
        curve = r["curve_mean"]
        if not 0 <= a.at < len(curve):
            raise SystemExit(f"--at {a.at}: the curves have {len(curve)} steps")
        try:
            settled = settle_step(curve, a.within)
        except ValueError as e:
            raise SystemExit(f"{name}: {e}") from None
        rows[name] = {"settle_step": settled,
                      "at_over_final": round(curve[a.at] / curve[-1], 3),
                      "final_1e3": round(1e3 * curve[-1], 3)}
    print(f"| agent | final (1e-3) | settles at step (within {a.within:.0%}) | "
          f"error at step {a.at} / final |\n|---|---|---|---|")
    for name, r in rows.items():
        print(f"| {name} | {r['final_1e3']:.3f} | {r['settle_step']} | {r['at_over_final']:.3f} |")
    print(json.dumps(rows))


if __name__ == "__main__":
    main()
