"""By-hand sampling rules on frontier's motions, from the agent's own pose readings (the
exploration behind the spread schedule; CHANGELOG.md, 0.1.0). Each RULE is MODE:D:

- ``A:_``: the uniform schedule (a sample every T / N steps), postponed until the agent stands
  at least 0.75 m from every earlier sample; the rest spent in the last steps;
- ``B:D``: a sample on reaching a place at least D m from every earlier one, at least 3 steps
  after the last, unless 2 or more samples ahead of the uniform schedule; at least 1 m away
  when 2 or more behind; the rest spent in the last steps;
- ``C:D``: as B, but only where the view's mean depth is at least its running mean over the
  episode's eligible places;
- ``M:CELLS``: the spread schedule as a policy gets it (``spread_sampling_due``, the rule
  behind ``--reward spread-sampling`` and ``activerir-spread-prior``), read from the map
  observation, radius CELLS map cells (20: 2 m).

Paired against the agents of an eval-agents JSON of the same 96 seeded test episodes (95% CIs,
1e-3); the last line is one JSON object.

    .venv/bin/python scripts/frontier_rules.py A:_ B:2 C:2 M:20 [--against JSON]
"""
import argparse
import json

import numpy as np
import torch

import activerir.agents as agents
from activerir.agents.frontier import FrontierAgent
from activerir.evaluation.agents_eval import EvalAgentsArgs, evaluate_agents
from activerir.models.policy import spread_sampling_due


class RuleFrontier(FrontierAgent):
    mode, dist = "B", 2.0

    def start_batch(self, b):
        super().start_batch(b)
        self._pos = [[] for _ in range(b)]
        self._last = np.zeros(b, int)
        self._score_sum, self._score_n = np.zeros(b), np.zeros(b)

    def start_episodes(self, rows, obs):
        super().start_episodes(rows, obs)
        for r in rows:
            self._pos[r] = []
            self._score_sum[r] = self._score_n[r] = 0.0

    def samples(self, obs):
        if self.mode == "M":
            return spread_sampling_due(
                torch.as_tensor(obs["map"]), torch.as_tensor(obs["time_left"]),
                torch.as_tensor(obs["samples_left"]), int(self.dist)).numpy()
        per = self.time_budget // self.sample_budget
        out = np.zeros(len(self._t), bool)
        for i in range(len(out)):
            t, k = int(self._t[i]), len(self._pos[i])
            left = self.sample_budget - k
            if left <= 0:
                continue
            p = np.asarray(obs["pose"][i][:2], float)
            d = min((np.linalg.norm(p - q) for q in self._pos[i]), default=np.inf)
            must = self.time_budget - t <= left
            ahead = k - t / per
            if self.mode == "A":
                s = (t >= k * per and d >= 0.75) or must
            else:
                eligible = d >= self.dist and t - self._last[i] >= 3 and ahead < 2
                if self.mode == "C" and eligible:
                    score = float(np.asarray(obs["depth"][i]).mean())
                    self._score_sum[i] += score
                    self._score_n[i] += 1
                    eligible = score >= self._score_sum[i] / self._score_n[i]
                s = k == 0 or must or eligible or (ahead < -2 and d >= 1.0)
            if s:
                out[i] = True
                self._pos[i].append(p)
                self._last[i] = t
        return out


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("rules", nargs="+")
    p.add_argument("--against", default="results/policy_test.json")
    p.add_argument("--threads", type=int, default=1)
    a = p.parse_args()
    base = json.load(open(a.against))["agents"]
    out = {}
    for rule in a.rules:
        mode, d = rule.split(":")
        name = f"frontier-rule-{mode}{d}"
        agents.BASELINES[name] = type(name, (RuleFrontier,), {
            "mode": mode, "dist": float(d) if d not in ("", "_") else 0.0, "name": name})
        rep = evaluate_agents(EvalAgentsArgs(agents=name, episodes_per_scene=8, reuse=False,
                                             out=f"/tmp/{name}_agents", threads=a.threads),
                              progress=False)
        r = rep["agents"][name]
        fe = np.array([e["final_error"] for e in r["episodes"]])
        row = {"final_error_mean": float(fe.mean()), "samples_mean": r["samples_mean"]}
        for other in ("frontier", "uniform", "random"):
            diff = (fe - np.array([e["final_error"] for e in base[other]["episodes"]])) * 1e3
            h = 1.96 * diff.std(ddof=1) / np.sqrt(len(diff))
            row[f"minus_{other}"] = [float(diff.mean()), float(diff.mean() - h),
                                     float(diff.mean() + h)]
        out[name] = row
        print(name, json.dumps(row), flush=True)
    print(json.dumps(out))


if __name__ == "__main__":
    main()
