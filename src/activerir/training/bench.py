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
from pathlib import Path
from typing import Any

import numpy as np
import torch

from activerir.models.policy import ActiveRIRPolicy, PolicyConfig
from activerir.training.distributed import DistInfo, barrier
from activerir.training.ppo import PPOConfig, RolloutBuffer, collect_rollout, ppo_update


class TimedModel:
    """An acoustic model that adds up the seconds spent in its predictions."""

    def __init__(self, model: Any) -> None:
        self.model = model
        self.spec_profile = model.spec_profile
        self.seconds, self.calls = 0.0, 0
        if hasattr(model, "predict_many"):
            self.predict_many = self._predict_many
        if hasattr(model, "view_errors"):
            self.view_errors = self._view_errors

    def _view_errors(self, make_context: Any) -> Any:
        views = self.model.view_errors(make_context)
        timed = self

        class TimedViews:
            def warm(self, *args: Any) -> None:
                views.warm(*args)

            def errors(self, *args: Any) -> np.ndarray:
                t0 = time.perf_counter()
                try:
                    return views.errors(*args)
                finally:
                    timed.seconds += time.perf_counter() - t0
                    timed.calls += 1

        return TimedViews()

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
                 reward_weights: str = "default", procs: int = 1) -> dict[str, object]:
    """Speeds of policy training (see the module docstring); ``steps`` 0: one episode;
    ``defer_rewards``: the acoustic rewards batched at the rollout's end, as train-policy's
    ``--defer-rewards``; ``reward_queries``: K of the acoustic reward; ``reward_weights``:
    the reward renderer (``default``: the committed renderer; a frozen-features policy then
    reads that renderer's encoders, of its preset); ``procs``: DD-PPO processes (as
    ``torchrun --nproc_per_node procs activerir train-policy``), ``num_envs`` environments
    and ``threads // procs`` torch threads each, their gradients averaged by gloo."""
    kwargs = {"preset": preset, "num_envs": num_envs, "steps": steps, "threads": threads,
              "seed": seed, "defer_rewards": defer_rewards, "reward_queries": reward_queries,
              "reward_weights": reward_weights}
    if procs < 1:
        raise ValueError(f"procs={procs}: expected at least 1 process")
    if threads < procs:
        raise ValueError(f"threads={threads} for procs={procs}: each process needs at least "
                         "one thread of the total")
    if procs == 1:
        return _bench_rank(DistInfo(), **kwargs)  # type: ignore[arg-type]
    out = _bench_ddp(procs, kwargs)
    one = _bench_rank(DistInfo(), **kwargs)  # type: ignore[arg-type]
    out["one_process"] = {k: one[k] for k in ("train_steps_per_s", "profile", "update_ms",
                                              "rollout_steps_per_s_nearest", "matmul512_ms")}
    return out


def _bench_ddp(procs: int, kwargs: dict[str, Any]) -> dict[str, object]:
    """:func:`bench_policy` over ``procs`` spawned DD-PPO processes: every rank's steps over
    the slowest rank's rollout plus update (the update's all-reduce makes each wait for it)."""
    import json
    import tempfile

    import torch.multiprocessing as mp

    from activerir.env.bench import bench_data
    from activerir.training.distributed import free_port

    bench_data(log=lambda m: print(m, file=sys.stderr))  # built here once, not by every rank
    with tempfile.TemporaryDirectory(prefix="activerir-bench-") as tmp:
        mp.spawn(_ddp_worker, args=(procs, free_port(), kwargs, tmp), nprocs=procs, join=True)
        ranks = [json.loads((Path(tmp) / f"rank{r}.json").read_text()) for r in range(procs)]
    out = dict(ranks[0])
    steps = sum(r["rollout_steps"] * r["num_envs"] for r in ranks)
    wall = max(r["rollout_s"] + r["update_ms"] / 1e3 for r in ranks)
    out |= {"procs": procs, "threads_per_process": ranks[0]["threads"],
            "threads": kwargs["threads"], "num_envs_total": procs * kwargs["num_envs"],
            "train_steps_per_s": steps / wall,
            "per_process_train_steps_per_s": [r["train_steps_per_s"] for r in ranks]}
    matmul_ms = _matmul512_ms(kwargs["threads"])
    out["matmul512_ms"] = matmul_ms
    out["update_ms_vs_matmul512"] = out["update_ms"] / matmul_ms
    out["train_steps_per_s_x_matmul512_ms"] = out["train_steps_per_s"] * matmul_ms
    out["load_avg_1min_end"] = os.getloadavg()[0]
    return out


def _ddp_worker(rank: int, procs: int, port: int, kwargs: dict[str, Any], tmp: str) -> None:
    import json

    import torch.distributed as dist

    dist.init_process_group("gloo", init_method=f"tcp://127.0.0.1:{port}", rank=rank,
                            world_size=procs)
    try:
        info = DistInfo(rank=rank, world_size=procs, local_rank=rank, backend="gloo")
        threads = max(1, kwargs["threads"] // procs)
        res = _bench_rank(info, **{**kwargs, "threads": threads})
        (Path(tmp) / f"rank{rank}.json").write_text(json.dumps(res, default=str))
    finally:
        dist.destroy_process_group()


def _matmul512_ms(threads: int) -> float:
    """Milliseconds of a 512 x 512 float32 matmul on ``threads`` threads (the reference)."""
    old = torch.get_num_threads()
    torch.set_num_threads(threads)
    try:
        a, b = torch.randn(512, 512), torch.randn(512, 512)
        for _ in range(3):
            a @ b
        t0 = time.perf_counter()
        for _ in range(20):
            a @ b
        return (time.perf_counter() - t0) / 20 * 1e3
    finally:
        torch.set_num_threads(old)


def _bench_rank(info: DistInfo, preset: str, num_envs: int, steps: int, threads: int,
                seed: int, defer_rewards: bool, reward_queries: int, reward_weights: str
                ) -> dict[str, object]:
    """One process's :func:`bench_policy` (``info``: its place in a DD-PPO job)."""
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
        source = None  # the FS-RIR whose encoders a frozen-features policy copies
        if weights is not None:
            from activerir.models.acoustic import load_renderer
            from activerir.training.policy import _frozen_source

            reward = load_renderer(weights, spec_profile=scenes[0].spec_profile)
            source = _frozen_source(reward, reward_weights)
        torch.manual_seed(seed)  # after the renderer's construction: the policy's init as before
        pcfg = PolicyConfig.preset_config(preset)
        if pcfg.features == "frozen" and source is not None:
            pcfg = dataclasses.replace(pcfg, frozen_preset=source.config.preset)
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
            out["reward_model"] = type(reward).__name__
            out["reward_preset"] = source.config.preset
        if policy.frozen is not None:
            if source is None:
                raise ValueError(f"policy preset {preset!r} reads the committed FS-RIR's "
                                 "encoders, and this checkout has none")
            policy.load_frozen_encoders(source)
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
            if timed is not None:  # once per scene table, as train-policy does before it trains
                t0 = time.perf_counter()
                env.core.warm_reward_views()
                out["reward_warm_s"] = time.perf_counter() - t0
                timed.seconds, timed.calls = 0.0, 0
            barrier(info)
            secs, policy_s = _rollout(env, policy, buf, seed + 1000 * info.rank)
            n = steps * num_envs
            out[f"rollout_steps_per_s_{name}"] = n / secs
            if timed is not None:
                profile |= {"policy_ms_per_step": policy_s / n * 1e3,
                            "renderer_ms_per_step": timed.seconds / n * 1e3,
                            "env_ms_per_step": (secs - policy_s - timed.seconds) / n * 1e3,
                            "renderer_calls_per_step": timed.calls / n,
                            "renderer_ms_per_call": timed.seconds / max(timed.calls, 1) * 1e3}
        barrier(info)
        t0 = time.perf_counter()
        ppo_update(policy, opt, buf, torch.zeros(num_envs), ppo, info)
        update_s = time.perf_counter() - t0
        out["update_ms"] = update_s * 1e3
        profile["update_ms_per_step"] = update_s / (steps * num_envs) * 1e3
        out["profile"] = profile
        rollout_key = "rollout_steps_per_s_fsrir" if "fsrir" in models else \
            "rollout_steps_per_s_nearest"
        rollout_s = steps * num_envs / float(out[rollout_key])  # type: ignore[arg-type]
        out["rollout_s"] = rollout_s
        out["train_steps_per_s"] = steps * num_envs / (rollout_s + update_s)
        out["train_reward_model"] = "fsrir" if "fsrir" in models else "nearest"
        matmul_ms = _matmul512_ms(threads)
        out["matmul512_ms"] = matmul_ms
        out["update_ms_vs_matmul512"] = out["update_ms"] / matmul_ms  # type: ignore[operator]
        out["train_steps_per_s_x_matmul512_ms"] = float(out["train_steps_per_s"]) * matmul_ms  # type: ignore[arg-type]
        out["load_avg_1min_end"] = os.getloadavg()[0]
        return out
    finally:
        torch.set_num_threads(old)


__all__ = ["bench_policy"]
