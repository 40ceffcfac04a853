"""FS-RIR's output decoders (query token -> log-magnitude spectrogram) and its locality bias.

Split from :mod:`activerir.models.fsrir`, which re-exports every name here. Module names are
kept as they were, so checkpoints' state-dict keys do not change.
"""

from __future__ import annotations

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from activerir.models.fsrir_config import FSRIRConfig
from activerir.models.resnet import norm2d

#: for output phase a (row or column 2m + a) of a kernel-4 stride-2 padding-1 transposed
#: convolution, the kernel tap read at input offset e = -1, 0, +1 from m (None: no tap)
_PHASE_TAPS = ((3, 1, None), (None, 2, 0))


def subpixel_weight(w: torch.Tensor) -> torch.Tensor:
    """A ConvTranspose2d weight (C_in, C_out, 4, 4) (stride 2, padding 1) as the weight
    (4 C_out, C_in, 3, 3) of a padding-1 convolution whose output, pixel-shuffled by 2, is the
    transposed convolution's: output row 2m + a sums input rows m + e with tap
    ``_PHASE_TAPS[a][e + 1]`` (and likewise for columns)."""
    c_in, c_out = w.shape[:2]
    out = w.new_zeros(c_out, 2, 2, c_in, 3, 3)  # (o, a, b, c, ey, ex): pixel_shuffle order
    for a in range(2):
        for b in range(2):
            for ey, ky in enumerate(_PHASE_TAPS[a]):
                for ex, kx in enumerate(_PHASE_TAPS[b]):
                    if ky is not None and kx is not None:
                        out[:, a, b, :, ey, ex] = w[:, :, ky, kx].T  # (C_out, C_in)
    return out.reshape(4 * c_out, c_in, 3, 3).contiguous(memory_format=torch.channels_last)


class SpecDecoder(nn.Module):
    """(N, d_model) tokens -> (N, 2, F, T) log magnitude: a linear map to a small grid, then
    x2 transposed convolutions (kernel 4) with norm + ReLU, then a convolution to 2 channels
    (optionally sub-pixel, upsampling x r), cropped (or edge-padded) to F x T."""

    def __init__(self, cfg: FSRIRConfig) -> None:
        super().__init__()
        _, self.n_freq, self.n_frames = cfg.spec_shape
        self.start = cfg.dec_start
        c0 = cfg.dec_channels[0]
        self.fc = nn.Linear(cfg.d_model, c0 * cfg.dec_start[0] * cfg.dec_start[1])
        ups: list[nn.Module] = []
        for c_in, c_out in zip(cfg.dec_channels[:-1], cfg.dec_channels[1:], strict=True):
            ups += [nn.ConvTranspose2d(c_in, c_out, 4, stride=2, padding=1, bias=False),
                    norm2d(cfg.dec_norm or cfg.norm, c_out), nn.ReLU(inplace=True)]
        self.ups = nn.Sequential(*ups)
        k, r = cfg.dec_out_kernel, cfg.dec_out_upsample
        self.r = r
        self.out = nn.Conv2d(cfg.dec_channels[-1], 2 * r * r, k, padding=k // 2)
        nn.init.constant_(self.out.bias, cfg.out_bias_init)
        scale = 2 ** (len(cfg.dec_channels) - 1) * r
        self.grid = (cfg.dec_start[0] * scale, cfg.dec_start[1] * scale)
        if self.grid[0] < self.n_freq:
            raise ValueError(f"decoder grid {self.grid} has fewer than {self.n_freq} frequency "
                             "rows: enlarge dec_start or add a dec_channels entry")
        self.n_early = min(cfg.early_frames, self.n_frames)
        self.early = None
        if self.n_early:
            self.early = nn.Linear(cfg.d_model, 2 * self.n_freq * self.n_early)
            nn.init.zeros_(self.early.weight)
            nn.init.zeros_(self.early.bias)

    def _subpixel_weights(self) -> list[torch.Tensor]:
        """Each x2 transposed convolution's weight as a 3x3 convolution to 4 C_out channels
        (cached until the weights change), for :meth:`_ups_subpixel`."""
        deconvs = [m for m in self.ups if isinstance(m, nn.ConvTranspose2d)]
        key = tuple((m.weight.data_ptr(), m.weight._version) for m in deconvs)
        if getattr(self, "_subpixel_key", None) != key:
            self._subpixel = [subpixel_weight(m.weight.detach()) for m in deconvs]
            self._subpixel_key = key
        return self._subpixel

    def _ups_subpixel(self, h: torch.Tensor) -> torch.Tensor:
        """``self.ups(h)`` computed with each transposed convolution (kernel 4, stride 2,
        padding 1) as a 3x3 convolution to 4 C_out channels and a x2 pixel shuffle: the same
        sums (up to rounding); on CPUs oneDNN's transposed convolutions are slow at these
        sizes (1.2 to 1.5x on the upsampling alone at one thread; no visible gain on a whole
        prediction on a loaded machine: BENCHMARKS.md, issue 9)."""
        weights = iter(self._subpixel_weights())
        for m in self.ups:
            if isinstance(m, nn.ConvTranspose2d):
                h = F.pixel_shuffle(F.conv2d(h, next(weights), padding=1), 2)  # (N, C, 2f, 2t)
                h = h.contiguous(memory_format=torch.channels_last)
            else:
                h = m(h)
        return h

    def forward(self, tokens: torch.Tensor) -> torch.Tensor:
        n, r = tokens.shape[0], self.r
        h = F.relu(self.fc(tokens)).view(n, -1, *self.start)  # (N, c0, f0, t0)
        h = h.contiguous(memory_format=torch.channels_last)  # oneDNN's fast layout on CPU
        # without autograd (prediction: the reward, evaluation) the faster equivalent
        ups = self._ups_subpixel if not torch.is_grad_enabled() else self.ups
        h = self.out(ups(h))  # (N, 2 r^2, f, t), f = f0 2^n
        # sub-pixel shuffle (as nn.PixelShuffle: channel c r^2 + i r + j -> pixel
        # (r f + i, r t + j))
        # done by hand so only the columns that survive the crop are copied
        f, t = h.shape[-2:]
        keep_t = min(t, -(-self.n_frames // r))
        h = h.permute(0, 2, 3, 1)[:, :, :keep_t]  # (N, f, t', 2 r^2): a view when channels_last
        h = h.reshape(n, f, keep_t, 2, r, r).permute(0, 3, 1, 4, 2, 5)  # (N, 2, f, r, t', r)
        h = h.reshape(n, 2, f * r, keep_t * r)[:, :, : self.n_freq, : self.n_frames]
        if h.shape[-1] < self.n_frames:  # the paper's 256-wide grid is 3 frames short of 259
            h = F.pad(h, (0, self.n_frames - h.shape[-1], 0, 0), mode="replicate")
        h = h.contiguous()  # (N, 2, F, T)
        if self.early is not None:
            e = self.n_early
            h[..., :e] += self.early(tokens).view(n, 2, self.n_freq, e)
        return h


class BasisDecoder(nn.Module):
    """(N, d_model) tokens -> (N, 2, F, T) log magnitude: a learned mean spectrogram plus R
    learned basis spectrograms, weighted by a two-hidden-layer MLP of the token (not in FS-RIR).

    One matrix product per batch of queries in place of a stack of convolutions per query.
    :meth:`init_from_outputs` sets the mean and basis to the principal components of example
    outputs (a teacher's), so distillation starts from the right subspace.
    """

    def __init__(self, cfg: FSRIRConfig) -> None:
        super().__init__()
        self.shape = cfg.spec_shape
        n, r, h = int(np.prod(self.shape)), cfg.dec_basis, cfg.dec_basis_hidden
        self.coef = nn.Sequential(nn.Linear(cfg.d_model, h), nn.ReLU(inplace=True),
                                  nn.Linear(h, h), nn.ReLU(inplace=True), nn.Linear(h, r))
        self.mean = nn.Parameter(torch.full((n,), float(cfg.out_bias_init)))
        self.basis = nn.Parameter(torch.randn(r, n) / np.sqrt(n))

    def forward(self, tokens: torch.Tensor) -> torch.Tensor:
        out = torch.addmm(self.mean, self.coef(tokens), self.basis)  # (N, F * T * 2)
        return out.view(tokens.shape[0], *self.shape)

    def exp_l1(self, tokens: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
        """(N,) float64 mean |exp(forward(tokens)) - target| of each token's output against
        linear magnitudes ``target`` (N, 2, F, T): the STFT L1 straight from the tokens, in
        place in one buffer (equal to scoring :meth:`forward` up to float32 summation)."""
        out = torch.mm(self.coef(tokens), self.basis).add_(self.mean)  # (N, F * T * 2)
        out.exp_().sub_(target.reshape(out.shape)).abs_()
        return out.sum(-1).double() / out.shape[1]

    @torch.no_grad()
    def init_from_outputs(self, log_mag: torch.Tensor) -> torch.Tensor:
        """Mean and basis from example outputs (M, 2, F, T) (M >= R): the mean and the top R
        principal directions, each scaled by its component's standard deviation, so unit
        coefficients are typical. Returns the (M, R) coefficients of the examples."""
        y = log_mag.reshape(log_mag.shape[0], -1).float()
        r = self.basis.shape[0]
        if y.shape[0] < r:
            raise ValueError(f"{y.shape[0]} example outputs for a basis of {r}: give at least R")
        mu = y.mean(0)
        # randomized SVD (Halko et al. 2011): a full one of tens of thousands of examples
        # by 16,640 bins takes minutes and gigabytes; the top R are all that is needed
        q = min(r + 16, *y.shape)
        _, s, v = torch.svd_lowrank(y - mu, q=q, niter=4)  # v: (n, q)
        v = v[:, :r].T  # (R, n)
        scale = (s[:r] / np.sqrt(max(y.shape[0] - 1, 1))).clamp_min(1e-6)  # (R,)
        self.mean.copy_(mu)
        self.basis.copy_(v * scale[:, None])
        return (y - mu) @ v.T / scale


class LocalityBias(nn.Module):
    """Additive cross-attention logits from query-to-sample distances (not in FS-RIR).

    For head h, query k and context sample c: ``-(w_h0 d(src_k, x_c) + w_h1 d(rcv_k, x_c))``
    with ``x_c`` the sample's position; the same for every modality token of the sample. The
    weights start at zero (no bias), and training may make them either sign. They are stored
    divided by ``SCALE``: Adam moves a parameter by about the learning rate per step whatever
    its gradient, and at the renderer's 1e-4 a weight of order 1 per metre would take 10,000
    steps (measured: 0.01 after 119 steps unscaled).
    """

    SCALE = 50.0

    def __init__(self, n_heads: int) -> None:
        super().__init__()
        self.n_heads = n_heads
        self.weight = nn.Parameter(torch.zeros(n_heads, 2))

    def forward(self, ctx_pose: torch.Tensor, q_src: torch.Tensor, q_rcv: torch.Tensor,
                modalities: int) -> torch.Tensor:
        """(B, C, 3) / (B, K, 2) / (B, K, 3) -> (B, H, K, M*C) logits to add."""
        xy = ctx_pose[..., :2]
        d_src = torch.cdist(q_src, xy)  # (B, K, C)
        d_rcv = torch.cdist(q_rcv[..., :2], xy)  # (B, K, C)
        w = self.SCALE * self.weight[None, :, :, None, None]  # (1, H, 2, 1, 1) per metre
        bias = -(w[:, :, 0] * d_src[:, None] + w[:, :, 1] * d_rcv[:, None])  # (B, H, K, C)
        return bias.repeat(1, 1, 1, modalities)  # (B, H, K, M*C), modality-major like memory

