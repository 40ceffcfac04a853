"""Stable-Baselines3 PPO (``MultiInputPolicy``) on ``activerir/ActiveAcousticSampling-v0``.

A conformance check that the environment works with a standard RL library, not a trained
policy: ``pip install -e .[sb3]``, then

    python scripts/sb3_ppo.py --root .cache/test-data --profile tiny --steps 2048

The last line printed is one JSON object (steps done, wall time, episodes finished, ...).
"""

from __future__ import annotations

import argparse
import json
import time


def main(argv: list[str] | None = None) -> dict[str, object]:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--root", default="data", help="dataset root")
    p.add_argument("--profile", default="cpu", help="dataset profile: tiny, cpu or paper")
    p.add_argument("--split", default="train", help="split the episodes are drawn from")
    p.add_argument("--steps", type=int, default=2048, help="environment steps to train for")
    p.add_argument("--n-steps", type=int, default=512, help="PPO rollout length")
    p.add_argument("--batch-size", type=int, default=128, help="PPO minibatch size")
    p.add_argument("--epochs", type=int, default=2, help="PPO epochs per rollout")
    p.add_argument("--time-budget", type=int, default=200, help="T, steps per episode")
    p.add_argument("--seed", type=int, default=0, help="seed of the run")
    p.add_argument("--threads", type=int, default=1, help="torch threads")
    a = p.parse_args(argv)

    import gymnasium as gym
    import torch
    from stable_baselines3 import PPO
    from stable_baselines3.common.monitor import Monitor

    import activerir  # noqa: F401  (registers the environment)
    from activerir.env import ENV_ID

    torch.set_num_threads(a.threads)
    env = Monitor(gym.make(ENV_ID, split=a.split, profile=a.profile, data_root=a.root,
                           time_budget=a.time_budget))
    model = PPO("MultiInputPolicy", env, n_steps=a.n_steps, batch_size=a.batch_size,
                n_epochs=a.epochs, seed=a.seed, device="cpu", verbose=0)
    t0 = time.perf_counter()
    model.learn(total_timesteps=a.steps)
    wall = time.perf_counter() - t0
    returns = env.get_episode_rewards()
    result: dict[str, object] = {
        "steps": int(model.num_timesteps), "wall_s": wall,
        "steps_per_s": model.num_timesteps / wall, "episodes": len(returns),
        "mean_return": float(sum(returns) / len(returns)) if returns else None,
        "policy": type(model.policy).__name__,
        "observation_keys": sorted(env.observation_space.spaces),
    }
    env.close()
    print(json.dumps(result))
    return result


if __name__ == "__main__":
    main()
