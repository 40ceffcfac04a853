"""Sampling schedules a policy may follow instead of (or as a prior on) its own Sample/Skip
choice: uniform in time, or spread over the explored map.

Split from :mod:`activerir.models.policy`, which re-exports every name here.
"""

from __future__ import annotations

import torch

from activerir.models.policy_config import (
    MASKED_LOGIT,
    SAMPLED_CHANNEL,
    SPREAD_PACE,
    UNIFORM_PRIOR_LOGIT,
)


def uniform_sampling_due(time_left: torch.Tensor, samples_left: torch.Tensor) -> torch.Tensor:
    """(...,) bool: the uniform schedule samples now (every T / N steps, from the first).
    ``time_left`` is steps left / T and ``samples_left`` samples left / N: with k samples
    taken they meet at t = k T / N."""
    left = samples_left[..., 0]
    return (left > 0) & (left >= time_left[..., 0] - 1e-4)


def spread_sampling_due(map_obs: torch.Tensor, time_left: torch.Tensor,
                        samples_left: torch.Tensor, radius_cells: int) -> torch.Tensor:
    """(...,) bool: the spread schedule samples now. Read from one observation: ``map_obs``
    (..., S, S, 4) the egocentric map crop (the agent at pixel (S/2, S/2); channel
    :data:`SAMPLED_CHANNEL` marks the cells of earlier samples), ``time_left`` and
    ``samples_left`` (..., 1) as fractions of T and N. Due, while samples are left, for the
    first sample; where no earlier sample lies closer than ``radius_cells`` and the agent is less
    than :data:`SPREAD_PACE` of the budget ahead of the uniform schedule; where none lies closer
    than half that radius and it is more than that behind; and anywhere once it is twice that
    behind or has more than twice the uniform schedule's share of the budget left (near the
    end: so the budget is spent)."""
    s = map_obs.shape[-2]
    off = torch.arange(s, device=map_obs.device) - s // 2
    d2 = off[:, None] ** 2 + off[None, :] ** 2  # (S, S) squared distance in cells
    sampled = map_obs[..., SAMPLED_CHANNEL] > 0  # (..., S, S)
    near = (sampled & (d2 < radius_cells ** 2)).flatten(-2).any(-1)
    close = (sampled & (4 * d2 < radius_cells ** 2)).flatten(-2).any(-1)
    left = samples_left[..., 0].to(torch.float32)
    time = time_left[..., 0].to(torch.float32)
    behind = left - time  # > 0: behind the uniform schedule
    first = left >= 1.0 - 1e-4
    # the fallback: far behind, or (near the end) more than twice as many left as the time
    spend = (behind > 2 * SPREAD_PACE) | (left > 2 * time)
    due = first | (~near & (behind > -SPREAD_PACE)) | (~close & (behind > SPREAD_PACE)) | spend
    return (left > 0) & due


def apply_schedule(logits: torch.Tensor, due: torch.Tensor, soft: bool) -> torch.Tensor:
    """``logits`` (..., 6) under a sampling schedule that is ``due`` (...,) now: the actions
    whose sample bit (action % 2) disagrees with it set to :data:`MASKED_LOGIT`, or, ``soft``,
    the sample actions' logits raised by :data:`UNIFORM_PRIOR_LOGIT` where it is due and
    lowered by as much where it is not (skipping actions stay)."""
    bit = torch.arange(logits.shape[-1], device=logits.device) % 2 == 1  # (6,) sample actions
    agrees = bit == due[..., None]
    if soft:
        return logits + UNIFORM_PRIOR_LOGIT * bit * (agrees.to(logits.dtype) * 2 - 1)
    return logits.masked_fill(~agrees, MASKED_LOGIT)


def uniform_sampling_mask(logits: torch.Tensor, time_left: torch.Tensor,
                          samples_left: torch.Tensor) -> torch.Tensor:
    """``logits`` (..., 6) masked to the uniform schedule (:func:`apply_schedule`)."""
    due = uniform_sampling_due(time_left.to(logits.dtype), samples_left.to(logits.dtype))
    return apply_schedule(logits, due, soft=False)


def uniform_sampling_prior(logits: torch.Tensor, time_left: torch.Tensor,
                           samples_left: torch.Tensor) -> torch.Tensor:
    """``logits`` (..., 6) with the uniform schedule as a soft prior (:func:`apply_schedule`)."""
    due = uniform_sampling_due(time_left.to(logits.dtype), samples_left.to(logits.dtype))
    return apply_schedule(logits, due, soft=True)

