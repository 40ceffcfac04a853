"""Policy training speed: ``activerir bench policy``.

Times what ``activerir train-policy`` does, on the benchmark scenes of ``activerir bench env``
(the tiny split unless ``$ACTIVERIR_DATA_ROOT`` / ``_PROFILE`` say otherwise): a rollout of
``num_envs`` x ``steps`` environment steps with the policy acting (``rollout_steps_per_s``),
once with the nearest-echo reward and once with the committed FS-RIR (the paper's frozen
renderer, when present); the PPO update on that rollout (``update_ms``); and
``train_steps_per_s``, environment steps per second of rollout plus update with FS-RIR.

``steps`` defaults to one whole episode (T + 1 steps, the last being the autoreset), so the
rollout samples as often as training does on average (N samples per T steps; a shorter window
from the episodes' start would over-count the renderer's calls, which all fall early in an
episode of an untrained policy). ``profile`` splits each step's time into the policy (inputs
and action), the environment's own work, and the reward renderer's calls.

A 512 x 512 matmul measured in the same run is the reference (``..._vs_matmul512``).
"""

from __future__ import annotations

import dataclasses
import os
import sys
import time
from typing import Any

import numpy as np
import torch

from activerir.models.policy import ActiveRIRPolicy, PolicyConfig
from activerir.training.distributed import DistInfo
from activerir.training.ppo import PPOConfig, RolloutBuffer, collect_rollout, ppo_update


class TimedModel:
    """An acoustic model that adds up the seconds spent in its predictions."""

    def __init__(self, model: Any) -> None:
        self.model = model
        self.spec_profile = model.spec_profile
        self.seconds, self.calls = 0.0, 0
        if hasattr(model, "predict_many"):
            self.predict_many = self._predict_many

    def predict(self, context: Any, queries: Any) -> np.ndarray:
        t0 = time.perf_counter()
        try:
            return self.model.predict(context, queries)
        finally:
            self.seconds += time.perf_counter() - t0
            self.calls += 1

    def _predict_many(self, contexts: list[Any], queries: list[Any]) -> list[np.ndarray]:
        t0 = time.perf_counter()
        try:
            return self.model.predict_many(contexts, queries)
        finally:
            self.seconds += time.perf_counter() - t0
            self.calls += len(contexts)


class TimedPolicy:
    """Adds up the seconds ``collect_rollout`` spends in the policy (inputs and action)."""

    def __init__(self, policy: ActiveRIRPolicy) -> None:
        self.policy, self.seconds = policy, 0.0
        self.config = policy.config

    def inputs(self, obs: dict[str, Any]) -> dict[str, torch.Tensor]:
        t0 = time.perf_counter()
        out = self.policy.inputs(obs)
        self.seconds += time.perf_counter() - t0
        return out

    def act(self, *args: Any, **kwargs: Any) -> Any:
        t0 = time.perf_counter()
        out = self.policy.act(*args, **kwargs)
        self.seconds += time.perf_counter() - t0
        return out


def _rollout(env: Any, policy: ActiveRIRPolicy, buf: RolloutBuffer, seed: int
             ) -> tuple[float, float]:
    """Fill ``buf`` from ``env`` as train-policy does; (seconds, of which in the policy)."""
    obs, _ = env.reset(seed=seed)
    timed = TimedPolicy(policy)
    t0 = time.perf_counter()
    collect_rollout(env, timed, buf, obs, policy.initial_state(env.num_envs),  # type: ignore
                    np.zeros(env.num_envs, bool), torch.Generator().manual_seed(seed))
    return time.perf_counter() - t0, timed.seconds


def bench_policy(preset: str = "fast", num_envs: int = 8, steps: int = 0, threads: int = 2,
                 seed: int = 0, defer_rewards: bool = False, reward_queries: int = 60,
                 reward_weights: str = "default") -> dict[str, object]:
    """Speeds of policy training (see the module docstring); ``steps`` 0: one episode;
    ``defer_rewards``: the acoustic rewards batched at the rollout's end, as train-policy's
    ``--defer-rewards``; ``reward_queries``: K of the acoustic reward; ``reward_weights``:
    the reward renderer (``default``: the committed FS-RIR; a frozen-features policy then
    reads that renderer's encoders, of its preset)."""
    from activerir.env.bench import bench_data
    from activerir.env.config import EnvConfig
    from activerir.env.environment import observation_space
    from activerir.env.tables import build_env_tables
    from activerir.env.vector import ActiveAcousticSamplingVectorEnv
    from activerir.models.pretrained import resolve_weights

    old = torch.get_num_threads()
    torch.set_num_threads(threads)
    try:
        scenes, data = bench_data(log=lambda m: print(m, file=sys.stderr))
        from activerir.env.config import RewardConfig

        cfg = EnvConfig(reward=RewardConfig(num_queries=reward_queries))
        steps = steps or cfg.time_budget + 1
        tables = build_env_tables(scenes, cfg)
        weights = resolve_weights(reward_weights)
        if weights is None and reward_weights != "default":
            raise FileNotFoundError(f"reward renderer {reward_weights!r}: no such checkpoint")
        reward = None
        if weights is not None:
            from activerir.models.acoustic import FSRIRModel

            reward = FSRIRModel.load(weights, spec_profile=scenes[0].spec_profile)
        torch.manual_seed(seed)  # after the renderer's construction: the policy's init as before
        pcfg = PolicyConfig.preset_config(preset)
        if pcfg.features == "frozen" and reward is not None:
            pcfg = dataclasses.replace(pcfg, frozen_preset=reward.model.config.preset)
        policy = ActiveRIRPolicy(pcfg)
        ppo = PPOConfig(rollout_steps=steps)
        opt = torch.optim.Adam(policy.trainable_parameters(), lr=ppo.lr, eps=ppo.eps)
        out: dict[str, object] = {"data": data, "preset": preset, "num_envs": num_envs,
                                  "defer_rewards": defer_rewards,
                                  "reward_queries": reward_queries,
                                  "rollout_steps": steps, "threads": threads,
                                  "policy_params": sum(p.numel() for p in
                                                       policy.trainable_parameters()),
                                  "load_avg_1min_start": os.getloadavg()[0]}
        models: dict[str, object] = {"nearest": None}
        if reward is not None:
            models["fsrir"] = reward
            out["reward_weights"] = str(weights)
            out["reward_preset"] = reward.model.config.preset
        if policy.frozen is not None:
            if "fsrir" not in models:
                raise ValueError(f"policy preset {preset!r} reads the committed FS-RIR's "
                                 "encoders, and this checkout has none")
            policy.load_frozen_encoders(models["fsrir"].model)  # type: ignore[attr-defined]
        from activerir.training.policy import warm_frozen_features

        out["frozen_warm_s"] = warm_frozen_features(policy, tables)
        buf = RolloutBuffer.for_policy(steps, num_envs, policy,
                                       observation_space(tables, cfg))
        profile: dict[str, float] = {}
        for name, model in models.items():
            timed = None if model is None else TimedModel(model)
            env = ActiveAcousticSamplingVectorEnv(num_envs, config=cfg, tables=tables,
                                                  acoustic_model=timed)  # type: ignore[arg-type]
            env.core.defer_acoustic = defer_rewards
            secs, policy_s = _rollout(env, policy, buf, seed)
            n = steps * num_envs
            out[f"rollout_steps_per_s_{name}"] = n / secs
            if timed is not None:
                profile |= {"policy_ms_per_step": policy_s / n * 1e3,
                            "renderer_ms_per_step": timed.seconds / n * 1e3,
                            "env_ms_per_step": (secs - policy_s - timed.seconds) / n * 1e3,
                            "renderer_calls_per_step": timed.calls / n,
                            "renderer_ms_per_call": timed.seconds / max(timed.calls, 1) * 1e3}
        t0 = time.perf_counter()
        ppo_update(policy, opt, buf, torch.zeros(num_envs), ppo, DistInfo())
        update_s = time.perf_counter() - t0
        out["update_ms"] = update_s * 1e3
        profile["update_ms_per_step"] = update_s / (steps * num_envs) * 1e3
        out["profile"] = profile
        rollout_key = "rollout_steps_per_s_fsrir" if "fsrir" in models else \
            "rollout_steps_per_s_nearest"
        rollout_s = steps * num_envs / float(out[rollout_key])  # type: ignore[arg-type]
        out["train_steps_per_s"] = steps * num_envs / (rollout_s + update_s)
        out["train_reward_model"] = "fsrir" if "fsrir" in models else "nearest"
        a, b = torch.randn(512, 512), torch.randn(512, 512)
        for _ in range(3):
            a @ b
        t0 = time.perf_counter()
        for _ in range(20):
            a @ b
        matmul_ms = (time.perf_counter() - t0) / 20 * 1e3
        out["matmul512_ms"] = matmul_ms
        out["update_ms_vs_matmul512"] = out["update_ms"] / matmul_ms  # type: ignore[operator]
        out["train_steps_per_s_x_matmul512_ms"] = float(out["train_steps_per_s"]) * matmul_ms  # type: ignore[arg-type]
        out["load_avg_1min_end"] = os.getloadavg()[0]
        return out
    finally:
        torch.set_num_threads(old)


__all__ = ["bench_policy"]
