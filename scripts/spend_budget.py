"""The committed policy with a "spend the budget" rule at act time: when the samples left are
at least the steps left, the action's sample bit is set. A lever measured by hand and dropped
(CHANGELOG.md, 0.1.0), on the 96 seeded test episodes of
results/levers/table2_20updates_lite.json (Table II as first trained), paired against its
agents (normal-approximation 95% CIs); the last line is one JSON object.

    .venv/bin/python scripts/spend_budget.py
"""
import json

import numpy as np

from activerir.agents import policy as pol
from activerir.evaluation.agents_eval import EvalAgentsArgs, evaluate_agents

orig = pol.PolicyAgent.act
forced = [0]


def act(self, obs, info=None):
    a = orig(self, obs, info)
    T, N = self._config.time_budget, self._config.sample_budget
    steps = np.rint(np.asarray(obs["time_left"]).reshape(-1) * T)
    left = np.rint(np.asarray(obs["samples_left"]).reshape(-1) * N)
    arr = np.atleast_1d(np.asarray(a)).copy()
    due = (left > 0) & (left >= steps) & (arr % 2 == 0)
    forced[0] += int(due.sum())
    arr[due] += 1
    # the guide was told the policy's action; only the sample bit changes, not the motion
    return int(arr[0]) if np.ndim(a) == 0 else arr


pol.PolicyAgent.act = act

a = EvalAgentsArgs(agents="src/activerir/assets/weights/policy-cpu.pt", episodes_per_scene=8,
                   out="/tmp/spend_budget_agents", reuse=False, threads=2)
rep = evaluate_agents(a, progress=False)
base = json.load(open("results/levers/table2_20updates_lite.json"))["agents"]
r = next(iter(rep["agents"].values()))
fe = np.array([e["final_error"] for e in r["episodes"]])
out = {"final_error_mean": float(fe.mean()), "samples_mean": r["samples_mean"],
       "forced": forced[0]}
for other in ("policy-cpu", "frontier", "policy-t2-uniform-sampling", "random"):
    ob = np.array([e["final_error"] for e in base[other]["episodes"]])
    d = fe - ob
    out[other] = [float(d.mean()), float(d.mean() - 1.96 * d.std(ddof=1) / np.sqrt(len(d))),
                  float(d.mean() + 1.96 * d.std(ddof=1) / np.sqrt(len(d)))]
print(json.dumps(out))
