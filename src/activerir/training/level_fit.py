"""Fitting the level corrector's net (:class:`~activerir.models.level.LevelNet`): its cells'
gains on the STFT L1 between cell means, then its early head on the low-noise first frames.
``activerir fit-level`` (:mod:`activerir.training.level`) draws the examples and calls these."""

from __future__ import annotations

import numpy as np
import torch

from activerir.models.level import CellGrid, LevelConfig, LevelNet


def cell_l1(gains: torch.Tensor, pred_lv: torch.Tensor, gt_lv: torch.Tensor,
            mask: torch.Tensor, area: torch.Tensor) -> torch.Tensor:
    """The STFT L1 between cell means, summed over each query's cells: what the gains must
    lower. Over-prediction costs what was predicted, under-prediction what was missed, as in
    the metric (a weight on the true level alone would let over-predicted silent cells pass)."""
    err = (torch.exp(pred_lv + gains) - torch.exp(gt_lv)).abs() * area * mask
    return err.sum(dim=(-3, -2, -1)) / area.sum() / 2.0


def fit_level_net(x: np.ndarray, pred_lv: np.ndarray, gt_lv: np.ndarray, mask: np.ndarray,
                  grid: CellGrid, config: LevelConfig | None = None,
                  progress: bool = False) -> LevelNet:
    """Fit on features ``x`` (N, D), the base prediction's cell levels ``pred_lv`` and the true
    ones ``gt_lv`` (N, 2, nf, nt), minimising :func:`cell_l1`; ``mask`` (same shape, 0 or 1)
    leaves cells out (one render's first 31 ms, say); ``config`` None: the defaults."""
    config = config or LevelConfig()
    torch.manual_seed(config.seed)
    net = LevelNet(x.shape[1], grid, config)
    xt, pt, gt, mt = (torch.as_tensor(a, dtype=torch.float32) for a in (x, pred_lv, gt_lv, mask))
    mt = mt.clone()
    mt[..., :config.first_band] = 0.0
    area = torch.as_tensor(np.outer(np.diff(grid.f_edges), np.diff(grid.t_edges)),
                           dtype=torch.float32)
    net.mu.copy_(xt.mean(0))
    sd = xt.std(0)
    # a feature constant in the examples (one context size, say) is left unscaled, so that a
    # new value at inference is not blown up by a near-zero spread
    net.sd.copy_(torch.where(sd < 1e-3, torch.ones_like(sd), sd))
    cells = [p for n, p in net.named_parameters() if not n.startswith("early.")]
    opt = torch.optim.AdamW(cells, lr=config.lr, weight_decay=config.weight_decay)
    steps = config.epochs * max(1, len(xt) // config.batch)
    sched = torch.optim.lr_scheduler.CosineAnnealingLR(opt, steps)
    gen = torch.Generator().manual_seed(config.seed)
    from tqdm import tqdm

    for _ in tqdm(range(config.epochs), desc="fit level", unit="epoch", disable=not progress):
        perm = torch.randperm(len(xt), generator=gen)
        for i in range(0, len(xt) - config.batch + 1, config.batch):
            b = perm[i:i + config.batch]
            loss = cell_l1(net(xt[b]), pt[b], gt[b], mt[b], area).mean()
            opt.zero_grad()
            loss.backward()
            opt.step()
            sched.step()
    return net.eval()


def fit_early_head(net: LevelNet, x: np.ndarray, pred_early: np.ndarray, gt_early: np.ndarray,
                   progress: bool = False, late_only: bool = False) -> LevelNet:
    """Fit ``net``'s early head (its cells fitted, left as they are) on features ``x`` (N, D),
    the prediction with the cells' gains applied ``pred_early`` and the low-noise truth
    ``gt_early`` (N, 2, F, early_frames), minimising their mean L1 (the metric on those bins).
    ``late_only``: fit only the second head of a split one (``LevelConfig.early_split``), on
    its frames, the first head left as it is."""
    if net.early is None:
        raise ValueError("fit_early_head: the net has no early head (LevelConfig.early_frames 0)")
    if late_only and net.early_late is None:
        raise ValueError("fit_early_head: late_only needs a split early head "
                         "(LevelConfig.early_split)")
    config = net.config
    torch.manual_seed(config.seed + 1)
    first = config.early_split if late_only else 0
    xt, pt, gt = (torch.as_tensor(a, dtype=torch.float32) for a in (x, pred_early, gt_early))
    heads = [net.early_late] if late_only else [net.early, net.early_late]
    opt = torch.optim.AdamW([q for h in heads if h is not None for q in h.parameters()],
                            lr=config.lr, weight_decay=config.weight_decay)
    batch = min(config.batch, len(xt))
    steps = config.early_epochs * max(1, len(xt) // batch)
    sched = torch.optim.lr_scheduler.CosineAnnealingLR(opt, steps)
    gen = torch.Generator().manual_seed(config.seed + 1)
    from tqdm import tqdm

    net.train()
    for _ in tqdm(range(config.early_epochs), desc="fit early head", unit="epoch",
                  disable=not progress):
        perm = torch.randperm(len(xt), generator=gen)
        for i in range(0, len(xt) - batch + 1, batch):
            b = perm[i:i + batch]
            gain = net.early_gains(xt[b])[..., first:]
            loss = (pt[b, ..., first:] * gain.exp() - gt[b, ..., first:]).abs().mean()
            opt.zero_grad()
            loss.backward()
            opt.step()
            sched.step()
    return net.eval()
