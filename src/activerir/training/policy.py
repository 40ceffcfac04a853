"""``activerir train-policy``: train the ActiveRIR sampling policy with (DD-)PPO (Sec. IV-A).

The reward is the environment's audio-visual reward with the renderer frozen (``--model``:
the committed FS-RIR by default, as in the paper; ``nearest`` for the fast nearest-echo model).
The paper's reward ablations (Table II) are named reward configs (``--reward``):

- ``activerir``: lA rA + lV rV + lN rN (the paper's);
- ``coverage`` (V), ``novelty`` (N), ``exploration`` (V + N): no acoustic term;
- ``local``: the acoustic term on the query nearest to the agent (with V + N).

Every ``--val-every`` updates the policy runs ``--val-episodes`` seeded episodes on the
validation split and the mean final STFT L1 (the renderer on the scene's evaluation queries
given the episode's samples, the paper's metric) is logged; ``best.pt`` keeps the best.
``last.pt`` is written every few minutes and on interrupt; ``--resume`` continues from it
(weights, optimizer, update count and RNG states; the environments start new episodes).
Several processes: ``torchrun --nproc-per-node P -m activerir train-policy ...`` (DD-PPO:
each process steps its own environments, gradients are averaged).
"""

from __future__ import annotations

import json
import math
import signal
import time
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np
import torch

from activerir.env.acoustic_model import AcousticModel
from activerir.env.config import EnvConfig, RewardConfig
from activerir.io import write_json_atomic
from activerir.models.acoustic import acoustic_model_from_spec
from activerir.models.checkpoint import rng_state, set_rng_state
from activerir.models.distributed import DistInfo, cleanup, init_distributed
from activerir.models.policy import ActiveRIRPolicy, PolicyConfig, load_policy, save_policy
from activerir.training.ppo import (
    PPOConfig,
    RolloutBuffer,
    bootstrap_value,
    collect_rollout,
    obs_tensors,
    ppo_update,
)

#: the paper's reward variants (Table II) as RewardConfig overrides
REWARDS: dict[str, dict[str, Any]] = {
    "activerir": {},
    "coverage": {"acoustic": 0.0, "novelty": 0.0},
    "novelty": {"acoustic": 0.0, "coverage": 0.0},
    "exploration": {"acoustic": 0.0},
    "local": {"scope": "local"},
}


@dataclass(frozen=True)
class TrainPolicyArgs:
    """activerir train-policy"""

    preset: str = "cpu"  # policy network preset: cpu, paper or tiny
    reward: str = "activerir"  # reward variant: activerir, coverage, novelty, exploration, local
    model: str = "default"  # reward renderer: default (committed FS-RIR), nearest, or a .pt
    reference_error: float | None = None  # rescale rA by 8e-3 / this (see RewardConfig)
    profile: str = "cpu"  # dataset profile: tiny, cpu or paper
    root: str = "data"  # dataset root
    out: str = "runs/policy-cpu"  # run folder: checkpoints, logs, config
    updates: int = 500  # PPO updates (each: num_envs x rollout_steps steps per process)
    num_envs: int = 8  # environments per process
    rollout_steps: int = 128  # steps per environment per update
    epochs: int = 2  # PPO epochs per update
    minibatches: int = 2  # minibatches per epoch
    lr: float = 2.5e-4  # Adam learning rate
    clip: float = 0.2  # PPO clip
    entropy_coef: float = 0.01  # entropy bonus
    reward_scale: float = 0.01  # rewards are multiplied by this for learning
    time_budget: int = 200  # T
    sample_budget: int = 20  # N
    seed: int = 0  # run seed
    val_every: int = 25  # updates between validations (0: only at the end)
    val_episodes: int = 8  # validation episodes (seeded, the same every time)
    val_split: str = "val"  # split validated on
    checkpoint_minutes: float = 5.0  # minutes between last.pt checkpoints
    max_minutes: float = 0.0  # stop (with a checkpoint) after this many minutes (0: no limit)
    resume: bool = False  # continue from out/last.pt
    threads: int = 0  # torch threads (0: torch's default)
    progress: bool = True  # show a progress bar

    def ppo(self) -> PPOConfig:
        return PPOConfig(rollout_steps=self.rollout_steps, epochs=self.epochs,
                         minibatches=self.minibatches, lr=self.lr, clip=self.clip,
                         entropy_coef=self.entropy_coef, reward_scale=self.reward_scale)

    def env_config(self) -> EnvConfig:
        if self.reward not in REWARDS:
            raise ValueError(f"unknown reward {self.reward!r}; known: {', '.join(REWARDS)}")
        over = dict(REWARDS[self.reward])
        if self.reference_error is not None:
            over["reference_error"] = self.reference_error
        return EnvConfig(time_budget=self.time_budget, sample_budget=self.sample_budget,
                         reward=replace(RewardConfig(), **over))


class EpisodeStats:
    """Per-environment running returns; finished episodes' returns and final errors."""

    def __init__(self, num_envs: int) -> None:
        self.ret = np.zeros(num_envs)
        self.done: list[dict[str, float]] = []

    def add(self, rewards: np.ndarray, valid: np.ndarray) -> None:
        self.ret += np.where(valid, rewards, 0.0)

    def finish(self, i: int, **values: float) -> None:
        self.done.append({"return": float(self.ret[i]), **values})
        self.ret[i] = 0.0

    def pop(self) -> dict[str, float]:
        if not self.done:
            return {}
        keys = self.done[0].keys()
        out = {f"episode/{k}": float(np.mean([d[k] for d in self.done])) for k in keys}
        out["episode/count"] = float(len(self.done))
        self.done = []
        return out


def run_policy_episodes(policy: ActiveRIRPolicy, env: Any, model: AcousticModel, seed: int,
                        deterministic: bool = False) -> list[dict[str, float]]:
    """One episode in each of a vector env's environments, seeded ``seed + i``; per episode
    the return, final STFT L1 on the evaluation queries, samples taken and explored area."""
    from activerir.agents.rollout import eval_error

    b = env.num_envs
    obs, _ = env.reset(seed=seed)
    state = policy.initial_state(b)
    gen = torch.Generator().manual_seed(seed)
    ret = np.zeros(b)
    out: list[dict[str, float] | None] = [None] * b
    for _ in range(env.config.time_budget):
        o = obs_tensors(obs)
        starts = o["time_left"][:, 0] >= 1.0
        action, _, _, state = policy.act(o, state, starts, deterministic, gen)
        obs, rew, _, trunc, info = env.step(action.numpy())
        ret += rew
        for i in np.flatnonzero(trunc):
            out[i] = {"return": float(ret[i]), "final_error": eval_error(env.core, i, model),
                      "samples": float(info["context_count"][i]),
                      "explored_area": float(info["explored_area"][i])}
    assert all(o is not None for o in out), "every episode ends after T steps"
    return out  # type: ignore[return-value]


def train_policy(a: TrainPolicyArgs) -> dict[str, Any]:
    from activerir.env.environment import load_scenes
    from activerir.env.tables import build_env_tables
    from activerir.env.vector import ActiveAcousticSamplingVectorEnv

    info: DistInfo = init_distributed()
    if a.threads:
        torch.set_num_threads(a.threads)
    out = Path(a.out)
    last, best = out / "last.pt", out / "best.pt"
    cfg_env, ppo = a.env_config(), a.ppo()
    torch.manual_seed(a.seed * 1000 + info.rank)

    train_scenes = load_scenes("train", a.profile, a.root, None, build_missing=False)
    model = acoustic_model_from_spec(a.model, train_scenes[0].spec_profile)
    env = ActiveAcousticSamplingVectorEnv(
        a.num_envs, config=cfg_env, acoustic_model=model,
        tables=build_env_tables(train_scenes, cfg_env))
    val_env = None
    if info.is_main and a.val_episodes > 0:
        val_scenes = load_scenes(a.val_split, a.profile, a.root, None, build_missing=False)
        val_env = ActiveAcousticSamplingVectorEnv(
            a.val_episodes, config=cfg_env, acoustic_model=model,
            tables=build_env_tables(val_scenes, cfg_env))

    update, best_val = 0, math.inf
    history: list[dict[str, float]] = []
    if a.resume and last.exists():
        policy, raw = load_policy(last)
        policy.train()
        opt = torch.optim.Adam(policy.parameters(), lr=ppo.lr, eps=ppo.eps)
        opt.load_state_dict(raw["optimizer"])
        extra = raw["extra"]
        update, best_val = int(extra["update"]), float(extra["best_val"])
        history = list(extra.get("history", []))
        set_rng_state(extra["rng"][str(info.rank)] if str(info.rank) in extra["rng"]
                      else extra["rng"]["0"])
    else:
        policy = ActiveRIRPolicy(PolicyConfig.preset_config(a.preset))
        opt = torch.optim.Adam(policy.parameters(), lr=ppo.lr, eps=ppo.eps)
    if info.distributed:  # every process starts from rank 0's weights
        import torch.distributed as dist

        for p in policy.state_dict().values():
            dist.broadcast(p, 0)

    writer = None
    if info.is_main:
        out.mkdir(parents=True, exist_ok=True)
        write_json_atomic(out / "config.json", {
            "args": asdict(a), "policy": asdict(policy.config), "ppo": asdict(ppo),
            "env": asdict(cfg_env), "world_size": info.world_size,
            "reward_model": type(model).__name__,
            "train_scenes": env.tables.scene_ids})
        from torch.utils.tensorboard import SummaryWriter

        writer = SummaryWriter(str(out / "tb"))

    def extra_state() -> dict[str, Any]:
        return {"update": update, "best_val": best_val, "history": history,
                "rng": {"0": rng_state()}, "args": asdict(a), "env": asdict(cfg_env)}

    def validate() -> float:
        assert val_env is not None
        eps = run_policy_episodes(policy.eval(), val_env, model, seed=10_000)
        policy.train()
        v = float(np.mean([e["final_error"] for e in eps]))
        row = {"update": update, "val_final_error": v,
               "val_return": float(np.mean([e["return"] for e in eps])),
               "val_samples": float(np.mean([e["samples"] for e in eps])),
               "val_explored_area": float(np.mean([e["explored_area"] for e in eps]))}
        history.append(row)
        if writer is not None:
            for k, val in row.items():
                if k != "update":
                    writer.add_scalar(f"eval/{k[4:]}", val, update)
        return v

    stop = {"flag": False}

    def on_signal(signum, frame):  # noqa: ANN001, ARG001
        stop["flag"] = True

    old = signal.signal(signal.SIGINT, on_signal), signal.signal(signal.SIGTERM, on_signal)
    from tqdm import tqdm

    bar = tqdm(total=a.updates, initial=update, desc="train-policy", unit="update",
               disable=not (a.progress and info.is_main))
    buf = RolloutBuffer.for_space(ppo.rollout_steps, a.num_envs, env.single_observation_space,
                                  policy.config.hidden)
    gen = torch.Generator().manual_seed(a.seed * 1000 + info.rank + 7 * update)
    obs, _ = env.reset(seed=(a.seed * 1000 + info.rank) * a.num_envs + update)
    state = policy.initial_state(a.num_envs)
    pending = np.zeros(a.num_envs, bool)  # awaiting the autoreset step
    stats = EpisodeStats(a.num_envs)

    def on_step(rew: np.ndarray, valid: np.ndarray, trunc: np.ndarray,
                infos: dict[str, Any]) -> None:
        stats.add(rew, valid)
        if info.is_main:
            for i in np.flatnonzero(trunc):
                stats.finish(i, samples=float(infos["context_count"][i]),
                             explored_area=float(infos["explored_area"][i]))

    t_start = t_ckpt = time.monotonic()
    steps_done = 0
    try:
        while update < a.updates and not stop["flag"]:
            policy.train()
            t_roll = time.monotonic()
            obs, state, pending = collect_rollout(env, policy, buf, obs, state, pending, gen,
                                                  on_step)
            last_value = bootstrap_value(policy, obs, state)
            steps_done += ppo.rollout_steps * a.num_envs * info.world_size
            rollout_s = time.monotonic() - t_roll
            losses = ppo_update(policy, opt, buf, last_value, ppo, info, generator=gen)
            update += 1
            bar.update()
            if writer is not None:
                ep = stats.pop()
                for k, v in {**losses, **ep}.items():
                    writer.add_scalar(k, v, update)
                writer.add_scalar("perf/steps_per_s", steps_done / (time.monotonic() - t_start),
                                  update)
                writer.add_scalar("perf/rollout_s", rollout_s, update)
                if "episode/return" in ep:
                    bar.set_postfix_str(f"return {ep['episode/return']:.1f}")
            if info.is_main and val_env is not None and (
                    (a.val_every and update % a.val_every == 0) or update == a.updates):
                v = validate()
                if v < best_val:
                    best_val = v
                    save_policy(best, policy, extra_state())
                bar.write(f"update {update}: val final STFT L1 {v * 1e3:.3f}e-3 "
                          f"(best {best_val * 1e3:.3f}e-3)")
            if a.max_minutes and time.monotonic() - t_start > 60 * a.max_minutes:
                stop["flag"] = True
            if info.is_main and time.monotonic() - t_ckpt > 60 * a.checkpoint_minutes:
                save_policy(last, policy, extra_state(), opt)
                t_ckpt = time.monotonic()
    finally:
        bar.close()
        if info.is_main:
            save_policy(last, policy, extra_state(), opt)
        signal.signal(signal.SIGINT, old[0])
        signal.signal(signal.SIGTERM, old[1])
        if writer is not None:
            writer.close()
        cleanup(info)
    result = {"update": update, "best_val_final_error": best_val, "history": history,
              "stopped_early": update < a.updates,
              "steps_per_s": steps_done / max(time.monotonic() - t_start, 1e-9)}
    if info.is_main:
        write_json_atomic(out / "train_result.json", result)
    return result


def cmd_train_policy(a: TrainPolicyArgs) -> int:
    result = train_policy(a)
    print(json.dumps({k: v for k, v in result.items() if k != "history"}))
    return 0


__all__ = ["REWARDS", "TrainPolicyArgs", "cmd_train_policy", "run_policy_episodes",
           "train_policy"]
