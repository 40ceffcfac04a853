"""A two-process DistributedDataParallel step on the CPU (gloo) equals one process stepping on
the whole batch: the property that lets `activerir train-renderer` run under torchrun."""

from __future__ import annotations

import os
from pathlib import Path

import pytest
import torch
import torch.multiprocessing as mp

from activerir.acoustics.spectrogram import get_profile
from activerir.models.fsrir import FSRIR, FSRIRConfig
from activerir.models.losses import renderer_loss
from activerir.training.distributed import (
    cleanup,
    free_port,
    init_distributed,
    set_local_rank_env,
    shard,
    unwrap,
    wrap_model,
)

BATCH, CTX, QUERIES, WORLD = 4, 3, 2, 2
LR = 0.5


def make_batch() -> tuple[dict[str, torch.Tensor], torch.Tensor]:
    """A fixed batch (contexts of sizes 3, 1, 2, 3, padded) and its targets."""
    g = torch.Generator().manual_seed(7)
    spec = get_profile("cpu").shape
    mask = torch.tensor([[1, 1, 1], [1, 0, 0], [1, 1, 0], [1, 1, 1]], dtype=torch.bool)
    args = {
        "ctx_rgbd": torch.rand(BATCH, CTX, 4, 32, 32, generator=g),
        "ctx_echo": torch.randn(BATCH, CTX, *spec, generator=g) - 5.0,
        "ctx_pose": torch.rand(BATCH, CTX, 3, generator=g) * 4.0,
        "ctx_mask": mask,
        "q_src": torch.rand(BATCH, QUERIES, 2, generator=g) * 4.0,
        "q_rcv": torch.rand(BATCH, QUERIES, 3, generator=g) * 4.0,
    }
    target = torch.rand(BATCH, QUERIES, *spec, generator=g) * 0.01
    return args, target


def make_model() -> FSRIR:
    torch.manual_seed(3)
    return FSRIR(FSRIRConfig.preset_config("tiny"))  # GroupNorm: items do not interact


def sgd_step(model: torch.nn.Module, args: dict[str, torch.Tensor], target: torch.Tensor
             ) -> float:
    opt = torch.optim.SGD(model.parameters(), lr=LR)
    loss = renderer_loss(model(**args), target).total
    opt.zero_grad()
    loss.backward()
    opt.step()
    return float(loss.detach())


def _worker(rank: int, port: int, out: str) -> None:
    torch.set_num_threads(1)
    set_local_rank_env(rank, WORLD, port)
    info = init_distributed("gloo")
    try:
        assert info.distributed and info.rank == rank
        args, target = make_batch()
        mine = shard(BATCH, info)
        net = wrap_model(make_model(), info)
        assert isinstance(net, torch.nn.parallel.DistributedDataParallel)
        sgd_step(net, {k: v[mine] for k, v in args.items()}, target[mine])
        if info.is_main:
            torch.save(unwrap(net).state_dict(), out)
        del net  # before the group goes: a wrapper freed after it can abort the process
    finally:
        cleanup(info)


def test_two_process_ddp_step_equals_one_process_on_the_whole_batch(tmp_path: Path) -> None:
    torch.set_num_threads(1)
    args, target = make_batch()
    start = make_model().state_dict()
    single = make_model()
    sgd_step(single, args, target)

    out = tmp_path / "rank0.pt"
    mp.spawn(_worker, args=(free_port(), str(out)), nprocs=WORLD, join=True)
    ddp = torch.load(out, weights_only=True)

    moved = 0
    for name, p in single.state_dict().items():
        update_single = p - start[name]
        update_ddp = ddp[name] - start[name]
        # float32 rounding of the parameters themselves bounds how well updates can agree
        rounding = 4 * torch.finfo(torch.float32).eps * start[name].abs().max()
        worst = float((update_ddp - update_single).abs().max())
        scale = float(update_single.abs().max())
        assert worst <= 1e-3 * scale + rounding, (name, worst, scale)
        moved += scale > 1e-6
    assert moved > 10, "the step should move most parameters"
    # and the shards alone would not: half a batch gives a different update
    half = make_model()
    sgd_step(half, {k: v[:2] for k, v in args.items()}, target[:2])
    diff = max(float((half.state_dict()[n] - single.state_dict()[n]).abs().max())
               for n in start)
    assert diff > 1e-4


def _renderer_worker(rank: int, port: int, args: dict, rng_out: str) -> None:
    from activerir.training.renderer import TrainRendererArgs, train_renderer

    torch.set_num_threads(1)
    set_local_rank_env(rank, WORLD, port)
    train_renderer(TrainRendererArgs(**args))
    torch.save(torch.get_rng_state(), f"{rng_out}{rank}.pt")


def test_regression_each_rank_resumes_its_own_rng_state(tiny_root, tmp_path: Path) -> None:
    """train-renderer saved only rank 0's RNG states and every rank restored them on resume,
    so under torchrun a resumed rank 1 drew rank 0's random numbers (issue 13). Two processes,
    4 steps in one go against 2 + 2 resumed: each rank ends on its own uninterrupted state."""
    base = dict(preset="tiny", data_profile="tiny", root=str(tiny_root), batch=2,
                max_context=3, queries=4, val_every=0, progress=False, seed=3)
    runs = {"whole": [dict(steps=4)], "cut": [dict(steps=2), dict(steps=4, resume=True)]}
    for name, parts in runs.items():
        for part in parts:
            args = {**base, **part, "out": str(tmp_path / name)}
            mp.spawn(_renderer_worker, args=(free_port(), args, str(tmp_path / f"{name}-rng")),
                     nprocs=WORLD, join=True)
    states = {(n, r): torch.load(tmp_path / f"{n}-rng{r}.pt") for n in runs for r in (0, 1)}
    assert not torch.equal(states["whole", 0], states["whole", 1])  # the ranks differ
    for r in (0, 1):
        assert torch.equal(states["whole", r], states["cut", r]), r


def test_a_local_rank_outside_the_world_is_refused_and_sets_nothing(monkeypatch):
    monkeypatch.delenv("RANK", raising=False)
    with pytest.raises(ValueError, match="rank 2 of world 2"):
        set_local_rank_env(2, WORLD, free_port())
    assert "RANK" not in os.environ
