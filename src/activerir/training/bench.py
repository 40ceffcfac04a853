"""Policy training speed: ``activerir bench policy``.

Times what one PPO update of ``activerir train-policy`` does, on the benchmark scenes of
``activerir bench env`` (the tiny split unless ``$ACTIVERIR_DATA_ROOT`` / ``_PROFILE`` say
otherwise): a rollout of ``num_envs`` x ``steps`` environment steps with the policy acting
(``rollout_steps_per_s``), once with the nearest-echo reward and once with the committed FS-RIR
(the paper's frozen renderer, when present); the PPO update on that rollout (``update_ms``);
and ``train_steps_per_s``, environment steps per second of rollout plus update with FS-RIR.
A 512 x 512 matmul measured in the same run is the reference (``..._vs_matmul512``).
"""

from __future__ import annotations

import os
import sys
import time
from typing import Any

import numpy as np
import torch

from activerir.models.distributed import DistInfo
from activerir.models.policy import ActiveRIRPolicy, PolicyConfig
from activerir.training.ppo import PPOConfig, RolloutBuffer, collect_rollout, ppo_update


def _rollout(env: Any, policy: ActiveRIRPolicy, buf: RolloutBuffer, seed: int) -> float:
    """Fill ``buf`` from ``env`` as train-policy does; seconds taken."""
    obs, _ = env.reset(seed=seed)
    t0 = time.perf_counter()
    collect_rollout(env, policy, buf, obs, policy.initial_state(env.num_envs),
                    np.zeros(env.num_envs, bool), torch.Generator().manual_seed(seed))
    return time.perf_counter() - t0


def bench_policy(preset: str = "cpu", num_envs: int = 8, steps: int = 64, threads: int = 2,
                 seed: int = 0) -> dict[str, object]:
    from activerir.env.bench import bench_data
    from activerir.env.config import EnvConfig
    from activerir.env.environment import observation_space
    from activerir.env.tables import build_env_tables
    from activerir.env.vector import ActiveAcousticSamplingVectorEnv
    from activerir.models.pretrained import default_weights

    old = torch.get_num_threads()
    torch.set_num_threads(threads)
    try:
        scenes, data = bench_data(log=lambda m: print(m, file=sys.stderr))
        cfg = EnvConfig()
        tables = build_env_tables(scenes, cfg)
        torch.manual_seed(seed)
        policy = ActiveRIRPolicy(PolicyConfig.preset_config(preset))
        ppo = PPOConfig(rollout_steps=steps)
        opt = torch.optim.Adam(policy.parameters(), lr=ppo.lr, eps=ppo.eps)
        out: dict[str, object] = {"data": data, "preset": preset, "num_envs": num_envs,
                                  "rollout_steps": steps, "threads": threads,
                                  "policy_params": sum(p.numel() for p in policy.parameters()),
                                  "load_avg_1min_start": os.getloadavg()[0]}
        buf = RolloutBuffer.for_space(steps, num_envs, observation_space(tables, cfg),
                                      policy.config.hidden)
        models: dict[str, object] = {"nearest": None}
        weights = default_weights()
        if weights is not None:
            from activerir.models.acoustic import FSRIRModel

            models["fsrir"] = FSRIRModel.load(weights, spec_profile=scenes[0].spec_profile)
        for name, model in models.items():
            env = ActiveAcousticSamplingVectorEnv(num_envs, config=cfg, tables=tables,
                                                  acoustic_model=model)  # type: ignore[arg-type]
            secs = _rollout(env, policy, buf, seed)
            out[f"rollout_steps_per_s_{name}"] = steps * num_envs / secs
        t0 = time.perf_counter()
        ppo_update(policy, opt, buf, torch.zeros(num_envs), ppo, DistInfo())
        update_s = time.perf_counter() - t0
        out["update_ms"] = update_s * 1e3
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
        out["load_avg_1min_end"] = os.getloadavg()[0]
        return out
    finally:
        torch.set_num_threads(old)


__all__ = ["bench_policy"]
