"""torch.distributed plumbing shared by the renderer and policy training loops.

Launched by ``torchrun`` (which sets RANK, WORLD_SIZE, LOCAL_RANK, MASTER_ADDR, MASTER_PORT),
:func:`init_distributed` joins the process group; launched plainly, it returns a
single-process :class:`DistInfo` and everything below degrades to the identity, so one
training script serves both. Gradients are averaged by DistributedDataParallel (as in DD-PPO,
Wijmans et al. 2020); a loss that is a mean over each rank's equal share of the batch then
gives exactly the single-process gradient of the whole batch. PPO, whose updates differ per
rank in which parameters get gradients, averages them itself with :func:`all_reduce_mean`.
"""

from __future__ import annotations

import gc
import os
import socket
from collections.abc import Iterable
from dataclasses import dataclass
from typing import Any

import torch
import torch.distributed as dist
from torch import nn


@dataclass(frozen=True)
class DistInfo:
    """Where this process stands in the job."""

    rank: int = 0
    world_size: int = 1
    local_rank: int = 0
    backend: str | None = None  # None: not distributed

    @property
    def is_main(self) -> bool:
        """Rank 0 logs and writes checkpoints."""
        return self.rank == 0

    @property
    def distributed(self) -> bool:
        return self.world_size > 1


def init_distributed(backend: str | None = None) -> DistInfo:
    """Join the process group described by torchrun's environment variables, if any.

    Args:
        backend: ``gloo`` or ``nccl``; default nccl when CUDA is available, else gloo.
    """
    world = int(os.environ.get("WORLD_SIZE", "1"))
    if world <= 1:
        return DistInfo()
    missing = [k for k in ("RANK", "MASTER_ADDR", "MASTER_PORT") if k not in os.environ]
    if missing:
        raise RuntimeError(f"WORLD_SIZE={world} but {', '.join(missing)} not set: launch with "
                           "torchrun, or set all of RANK, WORLD_SIZE, MASTER_ADDR, MASTER_PORT")
    rank = int(os.environ["RANK"])
    local_rank = int(os.environ.get("LOCAL_RANK", rank))
    backend = backend or ("nccl" if torch.cuda.is_available() else "gloo")
    if not dist.is_initialized():
        dist.init_process_group(backend, init_method="env://", rank=rank, world_size=world)
    if backend == "nccl":
        torch.cuda.set_device(local_rank)
    return DistInfo(rank=rank, world_size=world, local_rank=local_rank, backend=backend)


def device_for(info: DistInfo) -> torch.device:
    """This rank's device: its local GPU if there is one, else the CPU."""
    if torch.cuda.is_available():
        return torch.device("cuda", info.local_rank)
    return torch.device("cpu")


def wrap_model(model: nn.Module, info: DistInfo) -> nn.Module:
    """DistributedDataParallel around ``model`` when distributed, else ``model`` itself."""
    if not info.distributed:
        return model
    dev = next(model.parameters()).device
    ids = [dev.index] if dev.type == "cuda" else None
    return nn.parallel.DistributedDataParallel(model, device_ids=ids)


def unwrap(model: nn.Module) -> nn.Module:
    """The module inside a DDP wrapper (for saving, predicting, reading its config)."""
    return model.module if isinstance(model, nn.parallel.DistributedDataParallel) else model


def shard(n: int, info: DistInfo) -> slice:
    """This rank's contiguous share of ``n`` items (n must divide evenly: equal shares keep the
    averaged gradient equal to the whole batch's)."""
    if n % info.world_size:
        raise ValueError(f"batch of {n} does not split evenly over {info.world_size} ranks; use "
                         "a batch size divisible by the world size")
    per = n // info.world_size
    return slice(info.rank * per, (info.rank + 1) * per)


def all_reduce_mean(x: torch.Tensor, info: DistInfo) -> torch.Tensor:
    """``x`` averaged over ranks, in place (gradients, statistics), and returned; the
    identity when not distributed."""
    if info.distributed:
        dist.all_reduce(x, op=dist.ReduceOp.SUM)
        x /= info.world_size
    return x


def average_gradients(params: Iterable[torch.Tensor], info: DistInfo) -> None:
    """Average the gradients of ``params`` over ranks (PPO and imitation, which run no DDP
    wrapper); a parameter without a gradient on this rank (e.g. the echo encoder when no echo
    was heard) counts as zeros, so every rank reduces every tensor in the same order."""
    if not info.distributed:
        return
    for p in params:
        if p.grad is None:
            p.grad = torch.zeros_like(p)
        all_reduce_mean(p.grad, info)


def all_gather(obj: Any, info: DistInfo) -> list[Any]:
    """Every rank's picklable ``obj`` (on every rank), in rank order."""
    if not info.distributed:
        return [obj]
    out: list[Any] = [None] * info.world_size
    dist.all_gather_object(out, obj)
    return out


def barrier(info: DistInfo) -> None:
    if info.distributed:
        dist.barrier()


def cleanup(info: DistInfo) -> None:
    """Leave the process group (idempotent).

    Drop every DistributedDataParallel wrapper before calling it: a wrapper (its reducer holds
    the gloo group) freed after the group is destroyed, e.g. when the training function
    returns, can abort the process in gloo's teardown ("terminate called without an active
    exception"; about one two-process exit in ten on two cores). Wrappers dropped but still in
    a reference cycle are collected here first.
    """
    if info.distributed and dist.is_initialized():
        gc.collect()
        dist.destroy_process_group()


def set_local_rank_env(rank: int, world: int, port: int) -> None:
    """Set, in this process, what ``torchrun`` would set for process ``rank`` of ``world`` on
    this machine with its rendezvous at 127.0.0.1:``port`` (for ``mp.spawn`` workers; then
    ``init_distributed`` or any training entry point joins the group)."""
    if not 0 <= rank < world:
        raise ValueError(f"rank {rank} of world {world}: expected 0 <= rank < world")
    os.environ.update(MASTER_ADDR="127.0.0.1", MASTER_PORT=str(port), RANK=str(rank),
                      WORLD_SIZE=str(world), LOCAL_RANK=str(rank))


def free_port() -> int:
    """A TCP port on 127.0.0.1 that nothing listens on right now (for MASTER_PORT)."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])
