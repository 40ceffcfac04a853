"""``activerir train-renderer``: pre-train FS-RIR on random contexts (paper Sec. IV-B).

Contexts of 1..N samples drawn uniformly without replacement from a training scene's echo
poses, 60 queries per datapoint from the scene's training pool, Adam at lr 1e-4, FS-RIR's loss.
Checkpoints (``last.pt``) every few minutes and on interrupt, ``--resume`` continues exactly
(model, optimizer, sampler and RNG states), ``best.pt`` keeps the best validation STFT L1.
``--init-from`` starts a new run from another run's weights (see
:func:`activerir.models.checkpoint.warm_start`: a config that adds input features may differ).
Several processes or machines: launch with ``torchrun`` (DistributedDataParallel; gloo on CPU,
NCCL on GPU); each rank draws its own batches, gradients are averaged.
"""

from __future__ import annotations

import math
import time
from collections.abc import Iterator
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import torch

from activerir.data.build import iter_split, load_split
from activerir.data.contexts import (
    context_from_indices,
    echo_mags,
    eval_queries,
    eval_targets,
    random_context_indices,
)
from activerir.data.scene_data import SceneData
from activerir.models.checkpoint import (
    check_compatible,
    load_checkpoint,
    resume,
    rng_state,
    save_checkpoint,
    set_rng_state,
    warm_start,
)
from activerir.models.fsrir import FSRIR, FSRIRConfig
from activerir.models.losses import renderer_loss
from activerir.training.distributed import (
    DistInfo,
    all_gather,
    cleanup,
    device_for,
    init_distributed,
    unwrap,
    wrap_model,
)
from activerir.training.runloop import RunLoop, print_result
from activerir.training.sampler import ContextSampler


@dataclass(frozen=True)
class TrainRendererArgs:
    """activerir train-renderer"""

    preset: str = "cpu"  # FS-RIR preset: cpu, paper or tiny
    context_sight: str = "preset"  # on, off, or preset: read what the context saw along queries
    data_profile: str = "cpu"  # dataset profile to train on: tiny, cpu or paper
    root: str = "data"  # dataset root
    out: str = "runs/fsrir-cpu"  # run folder: checkpoints, logs, config
    steps: int = 20_000  # optimizer steps
    batch: int = 8  # datapoints per step (per process)
    min_context: int = 1  # smallest context drawn
    max_context: int = 20  # largest context drawn (up to 100 for the context-size experiment)
    queries: int = 60  # queries per datapoint
    clean_fraction: float = 0.0  # of them from the scene's eval queries, low-noise targets
    lr: float = 1e-4  # Adam learning rate
    grad_clip: float = 1.0  # gradient norm clip (0: off)
    seed: int = 0  # run seed
    val_every: int = 500  # steps between validations (0: only at the end)
    val_context: int = 20  # context size used for validation
    checkpoint_minutes: float = 5.0  # minutes between last.pt checkpoints
    resume: bool = False  # continue from out/last.pt
    init_from: str | None = None  # warm-start the weights from this checkpoint (fresh optimizer)
    num_train_scenes: int | None = None  # use only the first N training scenes
    num_val_scenes: int | None = None  # use only the first N validation scenes
    threads: int = 0  # torch threads (0: torch's default)
    max_minutes: float = 0.0  # stop (with a checkpoint) after this many minutes (0: no limit)
    progress: bool = True  # show a progress bar


def validate(model: FSRIR, scenes: list[SceneData], context: int, seed: int = 1234,
             cache: dict[str, tuple] | None = None) -> float:
    """Mean STFT L1 on the scenes' evaluation queries with fixed random contexts."""
    from activerir.acoustics.spectrogram import stft_l1

    errs = []
    for i, d in enumerate(scenes):
        if cache is not None and d.scene_id in cache:
            ctx, q, gt = cache[d.scene_id]
        else:
            idx = random_context_indices(d, context, seed, i, 0)
            ctx, q, gt = context_from_indices(d, idx, echo_mags(d)), eval_queries(d), \
                eval_targets(d)
            if cache is not None:
                cache[d.scene_id] = (ctx, q, gt)
        pred = model.predict(ctx, q)
        errs.append(float(stft_l1(torch.as_tensor(pred), torch.as_tensor(gt)).mean()))
    return float(np.mean(errs))


def train_renderer(a: TrainRendererArgs) -> dict[str, object]:
    if a.val_every < 0:
        raise ValueError(f"--val-every {a.val_every}: expected 0 (only at the end) or more")
    info: DistInfo = init_distributed()
    if a.threads:
        torch.set_num_threads(a.threads)
    out = Path(a.out)
    last, best = out / "last.pt", out / "best.pt"
    device = device_for(info)
    torch.manual_seed(a.seed + info.rank)

    val = load_split("val", a.data_profile, a.root, a.num_val_scenes)
    train: list[tuple[str, str]] = []  # (scene id, digest) of each training scene
    profiles: set[str] = set()

    def stream() -> Iterator[SceneData]:  # the sampler keeps its tensors, not the scenes
        for d in iter_split("train", a.data_profile, a.root, a.num_train_scenes):
            train.append(_scene_key(d))
            profiles.add(d.spec_profile)
            yield d

    sampler = ContextSampler(stream(), min_context=a.min_context, max_context=a.max_context,
                             queries=a.queries, seed=a.seed * 1000 + info.rank,
                             clean_fraction=a.clean_fraction)
    (spec_profile,) = profiles  # a built split has one spectrogram profile

    def make_opt(params):  # noqa: ANN001, ANN202
        return torch.optim.Adam(params, lr=a.lr)

    step, best_val = 0, math.inf
    if a.resume and last.exists():
        model, opt, ckpt = resume(last, make_opt, spec_profile=spec_profile, map_location=device)
        step = ckpt.step
        best_val = float(ckpt.extra.get("best_val", math.inf))
        states = ckpt.extra.get("sampler", {})
        if str(info.rank) in states:
            sampler.load_state(states[str(info.rank)])
        # resume() restored the saving process's RNG states; each rank takes back its own
        # (checkpoints from before this key: every rank continues with rank 0's)
        ranks_rng = ckpt.extra.get("rng_ranks", {})
        if str(info.rank) in ranks_rng:
            set_rng_state(ranks_rng[str(info.rank)])
    else:
        if a.context_sight not in ("on", "off", "preset"):
            raise ValueError(f"--context-sight {a.context_sight!r}: expected on, off or preset")
        overrides = ({} if a.context_sight == "preset"
                     else {"context_sight": a.context_sight == "on"})
        cfg = FSRIRConfig.preset_config(a.preset, **overrides)
        model = FSRIR(cfg)
        model.check_compatible(spec_profile)
        if a.init_from:
            check_compatible(a.init_from, spec_profile, preset=a.preset)
            widened = warm_start(model, a.init_from)
            if info.is_main:
                print(f"warm start from {a.init_from}" +
                      (f" (zero-initialised or widened with zero columns: {', '.join(widened)})"
                       if widened else ""))
        model.to(device)
        opt = make_opt(model.parameters())
    net = wrap_model(model, info)
    fsrir = unwrap(net)

    run = RunLoop(info, out, {"args": asdict(a), "model": asdict(fsrir.config),
                              "world_size": info.world_size,
                              "train_scenes": [k[0] for k in train],
                              "dataset_hash": _dataset_hash(train +
                                                            [_scene_key(d) for d in val])},
                  desc="train-renderer", unit="step", total=a.steps, initial=step,
                  progress=a.progress, max_minutes=a.max_minutes,
                  checkpoint_minutes=a.checkpoint_minutes)

    def checkpoint(path: Path) -> None:
        states = _gather_sampler_states(sampler, info)
        rngs = {str(r): s for r, s in enumerate(all_gather(rng_state(), info))}
        if info.is_main:
            save_checkpoint(path, fsrir, opt, step, {"best_val": best_val, "sampler": states,
                                                     "rng_ranks": rngs, "args": asdict(a)})

    val_cache: dict[str, tuple] = {}
    seen, t_rate = 0, time.monotonic()
    history = []
    try:
        while step < a.steps and not run.stop:
            batch = {k: v.to(device) for k, v in sampler.sample(a.batch).items()}
            target = batch.pop("target")
            net.train()
            pred = net(**batch)  # (B, K, 2, F, T) log magnitude
            terms = renderer_loss(pred, target)
            opt.zero_grad(set_to_none=True)
            terms.total.backward()
            if a.grad_clip > 0:
                torch.nn.utils.clip_grad_norm_(net.parameters(), a.grad_clip)
            opt.step()
            step += 1
            seen += a.batch * info.world_size
            run.bar.update()
            if info.is_main and step % 20 == 0:
                now = time.monotonic()
                run.log({**terms.as_dict(),
                         "perf/samples_per_s": seen / max(now - t_rate, 1e-9)}, step)
                seen, t_rate = 0, now
                run.bar.set_postfix_str(f"l1 {terms.as_dict()['losses/stft_l1'] * 1e3:.2f}e-3")
            if (a.val_every and step % a.val_every == 0) or step == a.steps:
                if info.is_main:
                    v = validate(fsrir, val, a.val_context, cache=val_cache)
                    history.append({"step": step, "val_stft_l1": v})
                    run.log({"eval/val_stft_l1": v}, step)
                    if v < best_val:
                        best_val = v
                        save_checkpoint(best, fsrir, None, step, {"best_val": v,
                                                                  "args": asdict(a)})
                    run.bar.write(f"step {step}: val STFT L1 {v * 1e3:.3f}e-3 "
                                  f"(best {best_val * 1e3:.3f}e-3)")
            # every rank takes part in a checkpoint (the samplers' states are gathered)
            if run.checkpoint_due() and step < a.steps:
                checkpoint(last)
                run.checkpointed()
    finally:
        run.bar.close()
        checkpoint(last)
        run.close()
        del net  # the DDP wrapper goes before its process group (see `cleanup`)
        cleanup(info)
    result = {"step": step, "best_val_stft_l1": best_val, "history": history,
              "stopped_early": step < a.steps}
    run.write_result(result)
    return result


def _scene_key(d: SceneData) -> tuple[str, str]:
    return d.scene_id, d.meta.get("scene_digest", "")


def _dataset_hash(scenes: list[tuple[str, str]]) -> str:
    """The hash of the (scene id, digest) pairs of a run's scenes."""
    from activerir.io import config_hash

    return config_hash(sorted(scenes))


def _gather_sampler_states(sampler: ContextSampler, info: DistInfo) -> dict[str, object]:
    return {str(r): s for r, s in enumerate(all_gather(sampler.state(), info))}


def cmd_train_renderer(a: TrainRendererArgs) -> int:
    print_result(train_renderer(a))
    return 0


__all__ = ["TrainRendererArgs", "cmd_train_renderer", "load_checkpoint", "train_renderer",
           "validate"]
