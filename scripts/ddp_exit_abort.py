"""How often a two-process gloo run aborts as it ends, by the order of its teardown.

Runs ``tests/test_ddp.py``'s DDP step (two processes, gloo) ``N`` times in one of three
orders and counts the runs a process died in ("terminate called without an active
exception", SIGABRT): ``none``, the DistributedDataParallel wrapper freed when the worker
returns, after the group is destroyed (the order before the fix); ``barrier``, the same with
a barrier first; ``del``, the wrapper dropped before ``cleanup`` (the order the trainers and
the test now use). On two cores: none 4 of 40, barrier 1 of 40, del 0 of 100.

    python scripts/ddp_exit_abort.py del 100
"""
import gc
import sys
from pathlib import Path

import torch
import torch.distributed as dist
import torch.multiprocessing as mp

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
from test_ddp import BATCH, WORLD, make_batch, make_model, sgd_step  # noqa: E402

from activerir.training.distributed import (  # noqa: E402
    cleanup,
    free_port,
    init_distributed,
    set_local_rank_env,
    shard,
    wrap_model,
)


def worker(rank: int, port: int, order: str) -> None:
    torch.set_num_threads(1)
    set_local_rank_env(rank, WORLD, port)
    info = init_distributed("gloo")
    try:
        args, target = make_batch()
        mine = shard(BATCH, info)
        net = wrap_model(make_model(), info)
        sgd_step(net, {k: v[mine] for k, v in args.items()}, target[mine])
        if order == "del":
            del net
            gc.collect()
        elif order == "barrier":
            dist.barrier()
    finally:
        cleanup(info)


def main() -> None:
    order, n = sys.argv[1], int(sys.argv[2])
    if order not in ("none", "barrier", "del"):
        raise SystemExit(f"order {order!r}: expected none, barrier or del")
    fails = 0
    for _ in range(n):
        try:
            mp.spawn(worker, args=(free_port(), order), nprocs=WORLD, join=True)
        except mp.ProcessExitedException:
            fails += 1
    print(f'{{"order": "{order}", "runs": {n}, "aborted": {fails}}}')


if __name__ == "__main__":
    main()
