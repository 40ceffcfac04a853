"""What the critic and the reward give PPO, measured on fresh rollouts of a policy run.

    python scripts/ppo_diagnostics.py --checkpoint checkpoints/policy-paper/last.pt \
        --rollouts 8 --out results/levers/ppo_diagnostics_paper.json

The run's own settings (read from the checkpoint: preset, reward, renderer, environments per
process, PPO's discount and reward scale) make the environment; the checkpoint's policy acts,
sampling its actions as in training. For each rollout, as ``ppo_update`` sees it:

- the critic's explained variance of the GAE returns, and the same for the best fit of the
  returns by the time left alone (a quadratic in t, fitted in-sample: a floor any working
  critic should clear);
- each reward term's share of the per-step reward variance (acoustic, coverage, novelty);
- the advantage of a step against the acoustic reward the step earned (their correlation: how
  much of what PPO pushes on is the acoustic signal).

The best linear critic over the same inputs is fitted too (ridge regression on the first
half of the rollouts, scored on the second): on the critic head's input (the GRU's output),
on it with the time and samples left beside it, and on those two alone. It tells whether the
critic lacks the information or only the training.

With ``--fit-critic K``, the critic's head is then trained alone for K updates (PPO's value
loss, one fresh rollout each, Adam at ``--critic-lr``: a critic warm-up at another learning
rate) and the same measurements are taken again on ``--rollouts`` more: whether the critic's
inputs hold what the returns need, and the learning rate kept it from it.

Prints one JSON object as its last line and writes it to ``--out``.
"""

from __future__ import annotations

import argparse
import json
import time
from dataclasses import fields
from pathlib import Path

import numpy as np
import torch


def explained_variance(pred: np.ndarray, target: np.ndarray) -> float:
    var = float(np.var(target))
    return float("nan") if var == 0 else 1.0 - float(np.var(target - pred)) / var


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--checkpoint", required=True, help="a train-policy last.pt (resumable)")
    p.add_argument("--rollouts", type=int, default=8, help="rollouts to measure")
    p.add_argument("--seed", type=int, default=12_345, help="episodes' seed")
    p.add_argument("--threads", type=int, default=1, help="torch threads")
    p.add_argument("--fit-critic", type=int, default=0,
                   help="critic-only updates between the two measurements (0: one measurement)")
    p.add_argument("--critic-lr", type=float, default=1e-3, help="their Adam learning rate")
    p.add_argument("--out", default="", help="JSON file to write")
    cli = p.parse_args()
    if cli.rollouts < 1:
        raise SystemExit(f"--rollouts {cli.rollouts}: expected at least 1")
    if cli.fit_critic < 0 or not cli.critic_lr > 0:
        raise SystemExit(f"--fit-critic {cli.fit_critic} / --critic-lr {cli.critic_lr}: "
                         "expected >= 0 updates and a positive rate")
    torch.set_num_threads(cli.threads)

    from activerir.env.core import COMPONENTS
    from activerir.env.tables import build_env_tables
    from activerir.env.vector import ActiveAcousticSamplingVectorEnv
    from activerir.io import write_json_atomic
    from activerir.models.acoustic import acoustic_model_from_spec, renderer_digest
    from activerir.models.policy import load_policy
    from activerir.training.distributed import DistInfo
    from activerir.training.policy import TrainPolicyArgs, _scenes, warm_frozen_features
    from activerir.training.ppo import (
        RolloutBuffer,
        bootstrap_value,
        collect_rollout,
        compute_gae,
        ppo_update,
    )

    raw = torch.load(cli.checkpoint, map_location="cpu", weights_only=False)
    extra = raw.get("extra", raw)
    saved = extra.get("args")
    if not isinstance(saved, dict):
        raise SystemExit(f"{cli.checkpoint}: no run settings in it (a train-policy last.pt "
                         "or best.pt is expected)")
    known = {f.name for f in fields(TrainPolicyArgs)}
    a = TrainPolicyArgs(**{k: (tuple(v) if isinstance(v, list) else v)
                           for k, v in saved.items() if k in known})
    cfg_env, ppo = a.env_config(), a.ppo()
    scenes = _scenes("train", a, a.num_train_scenes)
    model = acoustic_model_from_spec(a.model, scenes[0].spec_profile)
    recorded = (extra.get("run") or {}).get("renderer")
    digest = renderer_digest(a.model)
    if recorded and recorded != digest:
        raise SystemExit(f"{cli.checkpoint}: trained against renderer {recorded}, the "
                         f"renderer '{a.model}' is now {digest}")
    env = ActiveAcousticSamplingVectorEnv(a.num_envs, config=cfg_env, acoustic_model=model,
                                          tables=build_env_tables(scenes, cfg_env))
    env.core.warm_reward_views()
    policy, _ = load_policy(cli.checkpoint)
    if policy.config.guided:
        from activerir.agents.guide import GuidedVectorEnv

        env = GuidedVectorEnv(env, seed=cli.seed)
    warm_frozen_features(policy, env.tables)
    policy.train()  # sampled actions, as in a rollout of training

    buf = RolloutBuffer.for_policy(ppo.rollout_steps, a.num_envs, policy,
                                   env.single_observation_space)
    gen = torch.Generator().manual_seed(cli.seed)
    obs, _ = env.reset(seed=cli.seed)
    state = policy.initial_state(a.num_envs)
    pending = np.zeros(a.num_envs, bool)
    comps: list[np.ndarray] = []
    seen: list[torch.Tensor] = []  # the critic head's inputs, one block per forward
    policy.critic.register_forward_hook(lambda mod, inp, out: seen.append(inp[0].detach()))
    fits: list[tuple[np.ndarray, np.ndarray, np.ndarray]] = []  # (y, budgets, returns)

    def on_step(rew, valid, trunc, infos) -> None:
        comps.append(np.asarray(env.core.components, np.float64).copy())

    def measure(count: int) -> list[dict]:
        nonlocal obs, state, pending
        rows = []
        for r in range(count):
            comps.clear()
            seen.clear()
            with torch.no_grad():
                obs, state, pending = collect_rollout(env, policy, buf, obs, state, pending, gen,
                                                      on_step)
                y = torch.cat([b.reshape(-1, b.shape[-1]) for b in seen]).numpy()
                last = bootstrap_value(policy, obs, state)
            adv, ret = compute_gae(buf.rewards * ppo.reward_scale, buf.values, buf.dones, last,
                                   ppo.gamma, ppo.gae_lambda)
            m = buf.valid.numpy()
            v, g, a_ = buf.values.numpy()[m], ret.numpy()[m], adv.numpy()[m]
            tleft = (buf.obs["time_left"][..., 0].numpy()[m] if "time_left" in buf.obs
                     else None)
            row = {"rollout": r, "valid_steps": int(m.sum()),
                   "value_loss": float(0.5 * np.mean((v - g) ** 2)),
                   "explained_variance": explained_variance(v, g),
                   "return_std": float(np.std(g)), "advantage_std": float(np.std(a_))}
            if tleft is not None:
                design = np.stack([np.ones_like(tleft), tleft, tleft ** 2], axis=1)
                coef, *_ = np.linalg.lstsq(design, g, rcond=None)
                row["explained_variance_time_only"] = explained_variance(design @ coef, g)
            c = np.stack(comps)  # (L, terms, B)
            rc = cfg_env.reward
            weights = np.array([rc.acoustic, rc.coverage, rc.novelty, rc.final])
            c = np.transpose(c, (0, 2, 1))[m] * weights * ppo.reward_scale  # (valid, terms)
            total = c.sum(1)
            row["reward_std"] = float(np.std(total))
            # the terms add up to what the buffer holds (a check on this accounting)
            row["reward_accounting_error"] = float(np.abs(
                total - buf.rewards.numpy()[m] * ppo.reward_scale).max())
            row["reward_variance_share"] = {
                name: float(np.cov(c[:, i], total)[0, 1] / max(np.var(total), 1e-12))
                for i, name in enumerate(COMPONENTS)}
            ac = c[:, COMPONENTS.index("acoustic")]
            row["advantage_corr_acoustic"] = (float(np.corrcoef(a_, ac)[0, 1])
                                              if np.std(ac) > 0 else float("nan"))
            sample = (buf.actions.numpy()[m] % 2) == 1
            row["sample_steps"] = int(sample.sum())
            if sample.any() and (~sample).any():
                row["advantage_sample_minus_move"] = float(a_[sample].mean() - a_[~sample].mean())
            if tleft is not None and "samples_left" in buf.obs and len(y) == m.size:
                budgets = np.stack([tleft, tleft ** 2,
                                    buf.obs["samples_left"][..., 0].numpy()[m]], axis=1)
                fits.append((y.reshape(*m.shape, -1)[m], budgets, g))
            rows.append(row)
            print(json.dumps(row), flush=True)
        return rows

    def linear_critics(parts: list[tuple[np.ndarray, ...]]) -> dict[str, float] | None:
        """Out-of-sample explained variance of ridge fits (first half -> second half)."""
        if len(parts) < 2:
            return None
        half = len(parts) // 2

        def stack(sel, which):
            return np.concatenate([np.concatenate([p[i] for i in which], axis=1)
                                   for p in sel])

        out = {}
        for name, which in (("gru_output", (0,)), ("gru_output_and_budgets", (0, 1)),
                            ("budgets_only", (1,))):
            xtr, xte = stack(parts[:half], which), stack(parts[half:], which)
            gtr = np.concatenate([p[2] for p in parts[:half]])
            gte = np.concatenate([p[2] for p in parts[half:]])
            mu, sd = xtr.mean(0), xtr.std(0) + 1e-6
            xtr, xte = (xtr - mu) / sd, (xte - mu) / sd
            xtr, xte = (np.concatenate([np.ones((len(x), 1)), x], 1) for x in (xtr, xte))
            reg = 1.0 * np.eye(xtr.shape[1])
            reg[0, 0] = 0.0
            w = np.linalg.solve(xtr.T @ xtr + reg, xtr.T @ gtr)
            out[name] = explained_variance(xte @ w, gte)
        return out

    def mean_of(rows: list[dict], key: str) -> float:
        vals = [r[key] for r in rows if key in r and np.isfinite(r[key])]
        return float(np.mean(vals)) if vals else float("nan")

    keys = ("value_loss", "explained_variance", "explained_variance_time_only", "return_std",
            "advantage_corr_acoustic", "advantage_sample_minus_move")
    t0 = time.perf_counter()
    rows = measure(cli.rollouts)
    linear = linear_critics(fits)
    after = None
    if cli.fit_critic:
        opt = torch.optim.Adam(policy.critic.parameters(), lr=cli.critic_lr, eps=ppo.eps)
        for _ in range(cli.fit_critic):
            with torch.no_grad():
                obs, state, pending = collect_rollout(env, policy, buf, obs, state, pending,
                                                      gen)
                last = bootstrap_value(policy, obs, state)
            losses = ppo_update(policy, opt, buf, last, ppo, DistInfo(), generator=gen,
                                critic_only=True)
            print(json.dumps({"critic_update_value_loss": losses["losses/value"]}), flush=True)
        later = measure(cli.rollouts)
        after = {"critic_lr": cli.critic_lr, "updates": cli.fit_critic,
                 **{k: mean_of(later, k) for k in keys}, "per_rollout": later}

    summary = {
        "checkpoint": cli.checkpoint, "renderer": digest, "preset": a.preset,
        "reward": a.reward, "num_envs": a.num_envs, "rollout_steps": ppo.rollout_steps,
        "rollouts": cli.rollouts, "seed": cli.seed, "seconds": time.perf_counter() - t0,
        **{k: mean_of(rows, k) for k in keys},
        "linear_critic_explained_variance_held_out": linear,
        "reward_variance_share": {name: float(np.mean([r["reward_variance_share"][name]
                                                       for r in rows]))
                                  for name in COMPONENTS},
        "per_rollout": rows, "after_critic_fit": after,
    }
    if cli.out:
        write_json_atomic(Path(cli.out), summary)
    if after is not None:
        summary["after_critic_fit_short"] = {k: v for k, v in after.items()
                                             if k != "per_rollout"}
    print(json.dumps({k: v for k, v in summary.items()
                      if k not in ("per_rollout", "after_critic_fit")}))


if __name__ == "__main__":
    main()
