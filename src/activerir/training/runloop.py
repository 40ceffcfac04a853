"""What the two trainers (``train-renderer``, ``train-policy``) share around their loops.

Each trainer reads as CleanRL's linear loop with labelled blocks (rollout or batch, update,
log, checkpoint); :class:`RunLoop` holds the plumbing around it: the run folder's
``config.json`` and TensorBoard writer (rank 0), SIGINT / SIGTERM asking for a stop with a
checkpoint, the progress bar, ``--max-minutes``, the periodic checkpoint's timing (decided
on rank 0 and shared, so every rank takes part in the same checkpoints) and
``train_result.json``.
"""

from __future__ import annotations

import json
import os
import signal
import time
from pathlib import Path
from typing import Any

import torch

from activerir.io import write_json_atomic
from activerir.training.distributed import DistInfo


class RunLoop:
    """The run's plumbing; :meth:`close` (in a ``finally``) undoes what it set up.

    Args:
        info: this process's place in the job (rank 0 writes files and logs).
        out: the run folder.
        config: written to ``out/config.json`` (rank 0).
        desc, unit, total, initial: the progress bar's (shown on rank 0 when ``progress``).
        max_minutes: ask for a stop after this many minutes (0: no limit).
        checkpoint_minutes: minutes between periodic checkpoints.
    """

    def __init__(self, info: DistInfo, out: Path, config: dict[str, Any], *, desc: str,
                 unit: str, total: int, initial: int, progress: bool, max_minutes: float,
                 checkpoint_minutes: float) -> None:
        from tqdm import tqdm

        self.info, self.out = info, out
        self.max_minutes, self.checkpoint_minutes = max_minutes, checkpoint_minutes
        self.writer = None
        if info.is_main:
            out.mkdir(parents=True, exist_ok=True)
            write_json_atomic(out / "config.json", config)
            from torch.utils.tensorboard import SummaryWriter

            self.writer = SummaryWriter(str(out / "tb"))
        self.stop = False  # set by a signal or max_minutes; the loop ends with a checkpoint
        self._old_handlers = (signal.signal(signal.SIGINT, self._on_signal),
                              signal.signal(signal.SIGTERM, self._on_signal))
        self.bar = tqdm(total=total, initial=initial, desc=desc, unit=unit,
                        disable=not (progress and info.is_main))
        self.t_start = self._t_checkpoint = time.monotonic()
        self._closed = False

    def _on_signal(self, signum: int, frame: Any) -> None:  # noqa: ARG002
        self.stop = True

    def elapsed(self) -> float:
        """Seconds since the loop started."""
        return time.monotonic() - self.t_start

    def log(self, scalars: dict[str, float], step: int) -> None:
        """TensorBoard scalars at ``step`` (rank 0; nothing elsewhere)."""
        if self.writer is not None:
            for k, v in scalars.items():
                self.writer.add_scalar(k, v, step)

    def checkpoint_due(self) -> bool:
        """Whether to write the periodic checkpoint now; call once per iteration on every
        rank (collective when distributed). Rank 0's clock decides, and a stop asked on any
        rank (a signal, ``max_minutes``) stops every rank: a stopping run skips it, as the
        final checkpoint follows."""
        if self.max_minutes and self.elapsed() > 60 * self.max_minutes:
            self.stop = True
        due = torch.tensor([float(time.monotonic() - self._t_checkpoint
                                  > 60 * self.checkpoint_minutes or self.stop)])
        stop = torch.tensor([float(self.stop)])
        if self.info.distributed:
            import torch.distributed as dist

            dist.broadcast(due, 0)
            dist.all_reduce(stop)
            self.stop = bool(stop.item())
        return bool(due.item()) and not self.stop

    def checkpointed(self) -> None:
        """Restart the periodic checkpoint's clock."""
        self._t_checkpoint = time.monotonic()

    def write_result(self, result: dict[str, Any]) -> None:
        """``out/train_result.json`` (rank 0)."""
        if self.info.is_main:
            write_json_atomic(self.out / "train_result.json", result)

    def close(self) -> None:
        """Close the bar and the writer and restore the signal handlers (idempotent)."""
        if self._closed:
            return
        self._closed = True
        self.bar.close()
        signal.signal(signal.SIGINT, self._old_handlers[0])
        signal.signal(signal.SIGTERM, self._old_handlers[1])
        if self.writer is not None:
            self.writer.close()



def print_result(result: dict[str, Any]) -> bool:
    """A trainer's result (its validation history left out) as one JSON line on stdout, from
    rank 0 only (``RANK`` under torchrun): every process returns the result, but only rank 0
    validates, so another rank's line would report no best validation. True if printed."""
    if int(os.environ.get("RANK", "0")) != 0:
        return False
    print(json.dumps({k: v for k, v in result.items() if k != "history"}))
    return True


__all__ = ["RunLoop", "print_result"]
