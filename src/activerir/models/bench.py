"""Renderer benchmark: prediction latency (the RL reward's inner loop) and training throughput.

``python -m activerir.models.bench --preset cpu [--out results.json]`` prints a JSON dict:

- ``predict_ms_60q_ctx20``: median wall time of :class:`FSRIRModel` ``.predict`` for 60
  queries from a 20-sample context it has not seen, with ``torch.set_num_threads(threads)``
  (2 by default, the target machine); ``predict_cpu_ms`` is its process CPU time (less
  sensitive to a shared machine); ``..._grown_by_one``: the RL reward's case, the context
  grew by one sample since the last call (only that sample goes through the CNNs);
  ``reward_errors_ms_60q_ctx20``: what the RL reward calls (since 2026-12-17),
  :class:`~activerir.models.acoustic.ViewErrors` scoring the 60 predictions of a 20-sample
  context whose views' per-view work is kept (as in training, once every view was seen);
- ``level_predict_ms_60q_ctx20``: the same call through the level corrector over it
  (:mod:`activerir.models.level`, the committed renderer's structure), and its overhead;
  ``level_reward_errors_ms_60q_ctx20``: the reward's per-view call through it
  (:class:`~activerir.models.level.LevelViewErrors`);
- ``matmul512_ms`` and ``predict_ratio_vs_matmul512``: a 512 x 512 matmul measured in the same
  run, so a loaded machine shows in both; ``mean_echo_predict_ms``: the mean-echo baseline;
- ``train_samples_per_s``: training datapoints (20 context samples, 60 queries each) per second
  with forward + backward + Adam at ``batch``;
- ``naf_fit_s_ctx20``: wall seconds to fit the cpu-preset NAF on the 20 echoes (its default
  steps; ``naf_fit_cpu_s`` the process CPU time);
- ``params`` and the 1-minute load average at start and end (the machine may be shared).
"""

from __future__ import annotations

import argparse
import json
import os
import time
from collections.abc import Callable

import numpy as np
import torch

from activerir.data.acoustic_model import Context, Queries
from activerir.io import write_json_atomic
from activerir.models.acoustic import FSRIRModel, ViewErrors
from activerir.models.baselines import MeanEchoModel
from activerir.models.fsrir import FSRIR, FSRIRConfig, prepare_images
from activerir.models.losses import renderer_loss


def synthetic_context(cfg: FSRIRConfig, n: int, image_size: int, seed: int = 0) -> Context:
    """A context of ``n`` random samples with the config's spectrogram shape (timing only)."""
    rng = np.random.default_rng(seed)
    t = np.arange(cfg.spec_shape[2])
    mag = rng.rayleigh(0.05, size=(n, *cfg.spec_shape)) * np.exp(-t / 10.0)
    return Context(poses=np.column_stack([rng.uniform(0, 8, (n, 2)),
                                          rng.integers(0, 4, n) * np.pi / 2]),
                   echo_mag=mag.astype(np.float32),
                   rgb=rng.integers(0, 256, (n, image_size, image_size, 3), dtype=np.uint8),
                   depth=rng.uniform(0.5, 6, (n, image_size, image_size)).astype(np.float32))


def synthetic_queries(k: int, seed: int = 1) -> Queries:
    rng = np.random.default_rng(seed)
    return Queries(src=rng.uniform(0, 8, (k, 2)),
                   rcv=np.column_stack([rng.uniform(0, 8, (k, 2)), rng.uniform(-np.pi, np.pi, k)]))


def _timed(fn: Callable[[], object], reps: int, warmup: int = 3,
           setup: Callable[[], object] | None = None) -> dict[str, float]:
    """Median and min wall time and median process CPU time (ms) of ``fn``; ``setup`` runs
    before each call, untimed."""
    for _ in range(warmup):
        if setup is not None:
            setup()
        fn()
    wall, cpu = [], []
    for _ in range(reps):
        if setup is not None:
            setup()
        t0, c0 = time.perf_counter(), time.process_time()
        fn()
        wall.append(time.perf_counter() - t0)
        cpu.append(time.process_time() - c0)
    return {"median": float(np.median(wall) * 1e3), "min": float(np.min(wall) * 1e3),
            "cpu": float(np.median(cpu) * 1e3)}


def bench_renderer(preset: str = "cpu", threads: int = 2, reps: int = 30, batch: int = 8,
                   train_steps: int = 5, n_context: int = 20, n_queries: int = 60,
                   image_size: int | None = None, seed: int = 0, naf_steps: int | None = None
                   ) -> dict[str, float | int | str]:
    """Time one FS-RIR preset; see the module docstring for the keys (``naf_steps``: the
    NAF fit's steps, default its preset's)."""
    old_threads = torch.get_num_threads()
    torch.set_num_threads(threads)
    try:
        torch.manual_seed(seed)
        cfg = FSRIRConfig.preset_config(preset)
        size = image_size or cfg.image_size
        model = FSRIR(cfg)
        adapter = FSRIRModel(model)
        ctx = synthetic_context(cfg, n_context, size, seed)
        queries = synthetic_queries(n_queries, seed + 1)
        load = os.getloadavg()[0]

        # cold: a context the model has not seen (every sample through the CNNs)
        cold = _timed(lambda: adapter.predict(ctx, queries), reps,
                      setup=adapter.clear_cache)
        # the RL reward's case: the context grew by one sample since the last call
        head = Context(ctx.poses[:-1], ctx.echo_mag[:-1], ctx.rgb[:-1], ctx.depth[:-1])
        grown = _timed(lambda: adapter.predict(ctx, queries), reps,
                       setup=lambda: adapter.predict(head, queries))
        # what the RL reward now calls: errors by view id, every view's per-view work kept
        views = ViewErrors(adapter, lambda ids: Context(ctx.poses[ids], ctx.echo_mag[ids],
                                                        ctx.rgb[ids], ctx.depth[ids]))
        ids = np.arange(n_context)
        target = np.full((n_queries, *cfg.spec_shape), 1e-3, np.float32)
        views.warm(ids, 0, queries, target)
        reward = _timed(lambda: views.errors(ids, 0, queries, target), reps)
        mean_model = MeanEchoModel(cfg.spec_profile)
        base = _timed(lambda: mean_model.predict(ctx, queries), reps)
        # the level corrector over it (the committed renderer's structure, random weights)
        from activerir.models.level import (
            CellGrid,
            LevelConfig,
            LevelCorrectedModel,
            LevelNet,
            default_level,
            level_features,
        )

        grid = CellGrid.for_profile(cfg.spec_profile)
        # the committed corrector's structure (routes, their grid, an early head), else v2's
        committed = default_level()
        lcfg = (LevelNet.load(committed)[0].config if committed is not None
                else LevelConfig(routes=True, early_frames=4))
        dim = level_features(grid, ctx, queries, grid.levels(adapter.predict(ctx, queries)),
                             routes=lcfg.routes, route_res=lcfg.route_res)
        level = LevelCorrectedModel(adapter, LevelNet(dim.shape[1], grid, lcfg))
        cold_level = _timed(lambda: level.predict(ctx, queries), reps,
                            setup=adapter.clear_cache)
        # and the reward's per-view path through it (LevelViewErrors)
        level_views = level.view_errors(lambda ids: Context(
            ctx.poses[ids], ctx.echo_mag[ids], ctx.rgb[ids], ctx.depth[ids]))
        level_views.warm(ids, 0, queries, target)
        level_reward = _timed(lambda: level_views.errors(ids, 0, queries, target), reps)
        a, b = torch.randn(512, 512), torch.randn(512, 512)
        matmul = _timed(lambda: a @ b, reps)  # a fixed reference: shows the machine's speed

        # training throughput: a batch of identical-shape datapoints, full context
        ctx_t = model.context_tensors(ctx)
        rgbd = prepare_images(ctx.rgb, ctx.depth, cfg.image_size, cfg.max_depth)
        args = dict(
            ctx_rgbd=rgbd[None].expand(batch, -1, -1, -1, -1).contiguous(),
            ctx_echo=ctx_t["ctx_echo"].expand(batch, -1, -1, -1, -1).contiguous(),
            ctx_pose=ctx_t["ctx_pose"].expand(batch, -1, -1).contiguous(),
            ctx_mask=torch.ones(batch, n_context, dtype=torch.bool),
            q_src=torch.as_tensor(queries.src, dtype=torch.float32)[None].repeat(batch, 1, 1),
            q_rcv=torch.as_tensor(queries.rcv, dtype=torch.float32)[None].repeat(batch, 1, 1),
        )
        target = torch.exp(args["ctx_echo"][:, :1]).expand(-1, n_queries, -1, -1, -1)
        opt = torch.optim.Adam(model.parameters(), lr=1e-4)
        model.train()

        def step() -> None:
            loss = renderer_loss(model(**args), target).total
            opt.zero_grad(set_to_none=True)
            loss.backward()
            opt.step()

        train = _timed(step, train_steps, warmup=1)

        # NAF (cpu preset) fitted on the 20-sample context's echoes: Fig. 4 (left)'s unit of work
        from activerir.models.naf import NAFConfig, fit_naf

        naf_cfg = NAFConfig.preset_config("cpu", spec_profile=cfg.spec_profile)
        t0, c0 = time.perf_counter(), time.process_time()
        fit_naf(ctx.poses[:, :2], ctx.poses, ctx.echo_mag, (0.0, 0.0, 8.0, 8.0), naf_cfg,
                steps=naf_steps)
        naf_wall, naf_cpu = time.perf_counter() - t0, time.process_time() - c0
        load_end = os.getloadavg()[0]
        return {
            "preset": preset,
            "threads": threads,
            "params": sum(p.numel() for p in model.parameters()),
            "predict_ms_60q_ctx20": round(cold["median"], 2),
            "predict_ms_min": round(cold["min"], 2),
            "predict_cpu_ms": round(cold["cpu"], 2),
            "predict_ms_60q_ctx20_grown_by_one": round(grown["median"], 2),
            "predict_grown_ms_min": round(grown["min"], 2),
            "reward_errors_ms_60q_ctx20": round(reward["median"], 2),
            "level_predict_ms_60q_ctx20": round(cold_level["median"], 2),
            "level_overhead_ms": round(cold_level["median"] - cold["median"], 2),
            "level_reward_errors_ms_60q_ctx20": round(level_reward["median"], 2),
            "level_route_res_m": lcfg.route_res if lcfg.routes else None,
            "mean_echo_predict_ms": round(base["median"], 3),
            "matmul512_ms": round(matmul["median"], 3),
            "predict_ratio_vs_matmul512": round(cold["median"] / max(matmul["median"], 1e-6), 1),
            "train_batch": batch,
            "train_step_ms": round(train["median"], 1),
            "train_samples_per_s": round(batch / (train["median"] / 1e3), 2),
            "naf_fit_s_ctx20": round(naf_wall, 1),
            "naf_fit_cpu_s": round(naf_cpu, 1),
            "naf_fit_steps": naf_steps or naf_cfg.steps,
            "load_avg_1min_start": round(load, 2),
            "load_avg_1min_end": round(load_end, 2),
        }
    finally:
        torch.set_num_threads(old_threads)


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--preset", default="cpu", help="FS-RIR preset: cpu, paper or tiny")
    ap.add_argument("--threads", type=int, default=2, help="torch threads")
    ap.add_argument("--reps", type=int, default=30, help="timed predict calls")
    ap.add_argument("--batch", type=int, default=8, help="training batch (datapoints)")
    ap.add_argument("--out", default=None, help="also write the result to this JSON file")
    a = ap.parse_args(argv)
    res = bench_renderer(a.preset, threads=a.threads, reps=a.reps, batch=a.batch)
    print(json.dumps(res, sort_keys=True))
    if a.out:
        write_json_atomic(a.out, res)


if __name__ == "__main__":
    main()
