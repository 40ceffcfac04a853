"""Frontier's motions with the spread schedule's sample bit (``spread_sampling_due``, the rule
behind ``--reward spread-sampling`` and ``activerir-spread-prior``): does *when* a frontier
explorer samples matter, with no learning? A lever measured by hand (BENCHMARKS.md, session 10)
on the 96 seeded test episodes, paired against the agents of an eval-agents JSON of the same
episodes (normal-approximation 95% CIs, in 1e-3); the last line is one JSON object.

    .venv/bin/python scripts/frontier_spread.py [RADIUS_CELLS ...] [--against JSON]
"""
import argparse
import json

import numpy as np
import torch

import activerir.agents as agents
from activerir.agents.frontier import FrontierAgent
from activerir.evaluation.agents_eval import EvalAgentsArgs, evaluate_agents
from activerir.models.policy import spread_sampling_due


class SpreadFrontier(FrontierAgent):
    """Frontier exploration; samples when the spread schedule is due."""

    cells = 20

    def samples(self, obs):
        return spread_sampling_due(torch.as_tensor(obs["map"]), torch.as_tensor(obs["time_left"]),
                                   torch.as_tensor(obs["samples_left"]), self.cells).numpy()


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("cells", nargs="*", type=int, default=[20])
    p.add_argument("--against", default="results/policy_test.json")
    p.add_argument("--threads", type=int, default=1)
    a = p.parse_args()
    base = json.load(open(a.against))["agents"]
    out = {}
    for cells in a.cells:
        name = f"frontier-spread{cells}"
        agents.BASELINES[name] = type(name, (SpreadFrontier,), {"cells": cells, "name": name})
        rep = evaluate_agents(EvalAgentsArgs(agents=name, episodes_per_scene=8, reuse=False,
                                             out=f"/tmp/{name}_agents", threads=a.threads),
                              progress=False)
        r = rep["agents"][name]
        fe = np.array([e["final_error"] for e in r["episodes"]])
        row = {"final_error_mean": float(fe.mean()), "samples_mean": r["samples_mean"]}
        for other in ("frontier", "uniform", "random"):
            d = (fe - np.array([e["final_error"] for e in base[other]["episodes"]])) * 1e3
            h = 1.96 * d.std(ddof=1) / np.sqrt(len(d))
            row[f"minus_{other}"] = [float(d.mean()), float(d.mean() - h), float(d.mean() + h)]
        out[name] = row
        print(name, json.dumps(row), flush=True)
    print(json.dumps(out))


if __name__ == "__main__":
    main()
