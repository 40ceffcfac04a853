"""The acoustic reward over every place the next sample could be taken: what PPO can learn.

    python scripts/reward_field.py --split val --agent frontier --episodes 10 \
        --out results/levers/reward_field_val.json

An agent (a baseline or a policy checkpoint) runs its episodes; after its k-th sample (each
``--at``), the acoustic reward r^A = L_{t-1} - L_t (on the reward's fixed queries, with their
low-noise targets) is computed for every view of the scene as if it were sampled next
(``EpisodeBatch.context_errors(row, extra_view)``; the episode itself goes on unchanged). Of
that field, per state:

- its mean and spread across views, and the share of views whose sample would raise the
  error (a negative reward);
- how smooth it is over the floor: the correlation of r at a view with r at the view of the
  same heading on the neighbouring node (1 m away), and the share of the field's variance
  between nodes (the heading averaged out) against within a node (the four headings);
- what choosing well is worth: the best view within 3 m of the agent (geodesic) against the
  median one there and against where the agent did sample next (and that view's rank
  among those within reach: 0 the best, 1 the worst).

Rewards are in 1e-3 STFT L1, as the final errors.

Prints one JSON object as its last line and writes it to ``--out``.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

NEAR_M = 3.0  # the reach the best-choice figures look within (geodesic metres)


def field_stats(r: np.ndarray, neighbors: np.ndarray, near: np.ndarray,
                nxt: int | None) -> dict[str, float]:
    """Statistics of one reward field ``r`` (V,) over a scene's views (local view v is node
    v // 4, heading v % 4). ``neighbors`` (N, 4) local node ahead at each heading or -1,
    ``near`` (V,) views within reach, ``nxt`` the local view the agent sampled next."""
    v = np.arange(len(r))
    node, head = v // 4, v % 4
    pairs = [(i, 4 * int(neighbors[node[i], k]) + head[i]) for i in v for k in range(4)
             if neighbors[node[i], k] >= 0]
    a = np.array([r[i] for i, _ in pairs])
    b = np.array([r[j] for _, j in pairs])
    by_node = r.reshape(-1, 4)
    total = float(r.var())
    between = float(by_node.mean(1).var())
    milli = 1e3  # the figures in 1e-3 STFT L1, as the final errors
    out = {
        "mean": milli * float(r.mean()), "std": milli * float(r.std()),
        "negative_share": float((r < 0).mean()),
        "neighbour_corr": float(np.corrcoef(a, b)[0, 1]) if len(pairs) > 2 else float("nan"),
        "between_nodes_share": between / total if total > 0 else float("nan"),
        "best_near": milli * float(r[near].max()),
        "median_near": milli * float(np.median(r[near])),
        "views": int(len(r)), "views_near": int(near.sum()),
    }
    if nxt is not None:
        out["next"] = milli * float(r[nxt])
        out["next_rank_near"] = float((r[near] > r[nxt]).mean())  # 0: the best near view
    return out


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--split", default="val")
    p.add_argument("--profile", default="cpu")
    p.add_argument("--root", default="data")
    p.add_argument("--renderer", default="default", help="the reward's renderer (a spec)")
    p.add_argument("--agent", default="frontier", help="a baseline name or a policy .pt")
    p.add_argument("--episodes", type=int, default=10)
    p.add_argument("--at", default="1,3,6,10,15", help="probe after these sample counts")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--threads", type=int, default=1)
    p.add_argument("--out", default="results/levers/reward_field.json")
    a = p.parse_args()
    import torch

    from activerir.agents import make_agent
    from activerir.env.environment import ActiveAcousticSamplingEnv
    from activerir.io import write_json_atomic
    from activerir.models.acoustic import load_renderer, resolve_renderer

    torch.set_num_threads(a.threads)
    at = sorted({int(s) for s in a.at.split(",")})
    t0 = time.perf_counter()
    model = load_renderer(resolve_renderer(a.renderer), spec_profile="cpu")
    env = ActiveAcousticSamplingEnv(a.split, a.profile, data_root=a.root, acoustic_model=model)
    states: list[dict[str, object]] = []
    for ep in range(a.episodes):
        seed = a.seed + ep
        agent = make_agent(a.agent, env.config, seed=seed)
        obs, info = env.reset(seed=seed)
        core, tab = env.core, env.tables
        pending: dict[str, object] | None = None
        truncated = False
        while not truncated:
            before = int(core.taken[0])
            obs, _, _, truncated, info = env.step(agent.act(obs, info))
            taken = int(core.taken[0])
            if taken == before:
                continue
            sc = int(core.scene[0])
            lo, hi = 4 * tab.node_offset[sc], 4 * tab.node_offset[sc + 1]
            view = int(core.context[0, taken - 1])
            if pending is not None:  # where the agent sampled after the probed state
                pending["stats"] = field_stats(*pending.pop("args"), view - lo)  # type: ignore
                states.append(pending)
                pending = None
            if taken not in at:
                continue
            now = core.context_errors(0).mean()
            r = np.array([now - core.context_errors(0, extra_view=v).mean()
                          for v in range(lo, hi)])
            n0, n1 = tab.node_offset[sc], tab.node_offset[sc + 1]
            nb = tab.neighbors[n0:n1]
            nb = np.where(nb >= 0, nb - n0, -1)
            here = (view - lo) // 4
            geo = tab.scenes[sc].scene.geodesic[here]
            near = np.repeat(geo <= NEAR_M, 4)
            pending = {"episode": ep, "scene": tab.scenes[sc].scene.scene_id, "samples": taken,
                       "args": (r, nb, near)}
        if pending is not None:  # no further sample: the state is kept without a next view
            pending["stats"] = field_stats(*pending.pop("args"), None)  # type: ignore
            states.append(pending)
        print(f"episode {ep}: {len(states)} states, {time.perf_counter() - t0:.0f} s",
              flush=True)

    def summary(rows: list[dict[str, object]]) -> dict[str, float]:
        keys = rows[0]["stats"].keys()  # type: ignore[union-attr]
        return {k: float(np.nanmedian([s["stats"][k] for s in rows  # type: ignore[index]
                                       if k in s["stats"]]))  # type: ignore[operator]
                for k in keys}

    by_k = {str(k): summary([s for s in states if s["samples"] == k]) for k in at
            if any(s["samples"] == k for s in states)}
    result = {"args": vars(a), "renderer": str(resolve_renderer(a.renderer)),
              "states": len(states), "seconds": round(time.perf_counter() - t0, 1),
              "median_by_samples": by_k, "per_state": states}
    Path(a.out).parent.mkdir(parents=True, exist_ok=True)
    write_json_atomic(a.out, result)
    print(json.dumps({k: v for k, v in result.items() if k != "per_state"}))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
