"""The renderer's training loss (FS-RIR, Majumder et al. 2022).

The network predicts log magnitude; the loss compares linear magnitudes, exp(prediction)
against the ground truth, with an L1 (the paper's STFT L1 metric itself), plus 1e-2 times an
energy-decay loss: per ear and frame, the frequency-summed magnitude squared; its reverse
cumulative sum over time (Schroeder's backward integration, on frames); in dB relative to the
first frame; L1 between predicted and true curves. The energy term cares about how the
reverberant tail decays, which the bin-wise L1 hardly sees because tail bins are small.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch

EDC_WEIGHT = 1e-2
_ENERGY_EPS = 1e-12  # keeps log10 finite for silent tails; far below any audible energy


def energy_decay_db(mag: torch.Tensor) -> torch.Tensor:
    """Energy decay curve in dB relative to the first frame: (..., F, T) -> (..., T)."""
    energy = mag.sum(dim=-2) ** 2  # (..., T): sum over frequency, then square (FS-RIR's order)
    remaining = torch.flip(torch.cumsum(torch.flip(energy, dims=(-1,)), dim=-1), dims=(-1,))
    db = 10.0 * torch.log10(remaining + _ENERGY_EPS)  # (..., T)
    return db - db[..., :1]


def energy_decay_loss(pred_mag: torch.Tensor, gt_mag: torch.Tensor) -> torch.Tensor:
    """Mean |EDC_pred - EDC_gt| (dB) per item: (..., 2, F, T) -> (...)."""
    return (energy_decay_db(pred_mag) - energy_decay_db(gt_mag)).abs().mean(dim=(-2, -1))


@dataclass(frozen=True)
class LossTerms:
    """The loss and its parts (scalars); ``total`` is what to backpropagate."""

    total: torch.Tensor
    stft_l1: torch.Tensor
    energy_decay: torch.Tensor

    def as_dict(self) -> dict[str, float]:
        """Plain floats under stable metric names, for logging."""
        return {"losses/total": float(self.total.detach()),
                "losses/stft_l1": float(self.stft_l1.detach()),
                "losses/energy_decay": float(self.energy_decay.detach())}


def renderer_loss(pred_log: torch.Tensor, gt_mag: torch.Tensor, mask: torch.Tensor | None = None,
                  edc_weight: float = EDC_WEIGHT) -> LossTerms:
    """FS-RIR's loss on predicted log magnitudes.

    Args:
        pred_log: (..., 2, F, T) predicted log magnitude (the model's output).
        gt_mag: (..., 2, F, T) ground-truth linear magnitude.
        mask: optional (...) bool, True for the items (queries) that count.
        edc_weight: weight of the energy-decay term.
    """
    if pred_log.shape != gt_mag.shape:
        raise ValueError(f"prediction {tuple(pred_log.shape)} and target {tuple(gt_mag.shape)}"
                         " must have the same shape")
    pred_mag = torch.exp(pred_log)
    l1 = (pred_mag - gt_mag).abs().mean(dim=(-3, -2, -1))  # (...)
    edl = energy_decay_loss(pred_mag, gt_mag)  # (...)
    if mask is None:
        l1, edl = l1.mean(), edl.mean()
    else:
        if mask.shape != l1.shape:
            raise ValueError(f"mask {tuple(mask.shape)} must match the items {tuple(l1.shape)}")
        w = mask.to(l1.dtype)
        n = w.sum().clamp_min(1.0)
        l1, edl = (l1 * w).sum() / n, (edl * w).sum() / n
    return LossTerms(total=l1 + edc_weight * edl, stft_l1=l1, energy_decay=edl)
