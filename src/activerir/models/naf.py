"""NAF, a per-scene neural acoustic field (Luo et al., NeurIPS 2022), the paper's second renderer.

A NAF is fitted to one scene's spectrograms and then predicts any (emitter, listener) pair in
that scene; it ignores the context at prediction time. Its inputs for one (pair, ear, bin):

- features looked up in a learnable 2-D grid over the scene's floor bounding box (0.25 m
  spacing, 64-d), Gaussian-weighted (learnable bandwidth 0.1-0.5 m and offset <= 0.1 m per
  grid point), at the listener xy and at the emitter xy;
- sin/cos encodings of the normalised listener and emitter positions and of the (freq, time)
  bin index;
- a per-ear embedding and a per-heading embedding (4 headings; in between, interpolated).

An MLP with one skip connection (the input re-injected at the middle layer) predicts the
normalised log magnitude of that bin: (log|S| - mean[f, t]) / std over the fitted data.
Training is MSE on random bins of each RIR with AdamW and an exponentially decaying learning
rate. The first layer of the MLP is linear in the concatenated input, so it splits into a part
per (pair, ear) and a part per bin; predicting a whole spectrogram adds the two instead of
building the full input, which is what makes dense prediction affordable.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from activerir.acoustics.spectrogram import get_profile, log_mag
from activerir.data.acoustic_model import Context, Queries
from activerir.models.encoding import sinusoids


@dataclass(frozen=True)
class NAFConfig:
    """A NAF and how it is fitted (defaults: the ``cpu`` preset, a fit of <= 2 min on 2 cores)."""

    preset: str = "cpu"
    """name of the preset this config came from"""
    spec_profile: str = "cpu"
    """spectrogram profile of the data it fits and predicts"""
    grid_spacing: float = 0.25
    """metres between grid points"""
    grid_dim: int = 64
    """feature size of a grid point"""
    bandwidth: tuple[float, float] = (0.1, 0.5)
    """range (m) of each grid point's learnable Gaussian bandwidth"""
    max_offset: float = 0.1
    """largest learnable shift (m) of a grid point from its lattice position"""
    pos_octaves: int = 6
    """sin/cos(2^k pi x) for k < this, on positions normalised to [-1, 1]"""
    bin_octaves: int = 8
    """the same for the (freq, time) bin index"""
    embed_dim: int = 16
    """size of the ear and heading embeddings"""
    width: int = 128
    """MLP width"""
    layers: int = 4
    """MLP hidden layers (the input is re-injected at the middle one)"""
    rirs_per_step: int = 16
    """RIRs drawn per step (all of them if fewer)"""
    bins_per_rir: int = 512
    """random (ear, freq, time) bins per drawn RIR per step"""
    steps: int = 1000
    """default number of fitting steps"""
    lr: float = 5e-4
    """initial learning rate"""
    lr_final: float = 5e-5
    """learning rate at the last step (exponential decay)"""
    weight_decay: float = 1e-4
    """AdamW weight decay"""

    def __post_init__(self) -> None:
        get_profile(self.spec_profile)
        lo, hi = self.bandwidth
        if not 0 < lo < hi:
            raise ValueError(f"bandwidth range {self.bandwidth} must satisfy 0 < low < high")
        if self.grid_spacing <= 0 or self.layers < 2:
            raise ValueError(f"grid_spacing {self.grid_spacing} must be > 0 and layers "
                             f"{self.layers} >= 2")

    @classmethod
    def preset_config(cls, name: str, **overrides: object) -> NAFConfig:
        """The named preset (``paper``, ``cpu`` or ``tiny``), with field overrides."""
        presets = {
            "cpu": {},
            "paper": dict(spec_profile="paper", pos_octaves=10, bin_octaves=10, width=512,
                          layers=8, rirs_per_step=20, bins_per_rir=2000, steps=20_000),
            "tiny": dict(width=64, layers=2, rirs_per_step=8, bins_per_rir=256, steps=300,
                         lr=5e-3, lr_final=5e-4),
        }
        if name not in presets:
            raise ValueError(f"unknown NAF preset {name!r}; known: {', '.join(presets)}")
        return cls(preset=name, **{**presets[name], **overrides})  # type: ignore[arg-type]


class FeatureGrid(nn.Module):
    """Learnable features on a lattice over the floor, read by Gaussian-weighted lookup."""

    def __init__(self, bounds: tuple[float, float, float, float], cfg: NAFConfig) -> None:
        super().__init__()
        x0, y0, x1, y1 = bounds
        s = cfg.grid_spacing
        # one point beyond each side, so lookups at the walls still see two neighbours
        xs = torch.arange(x0 - s, x1 + 1.5 * s, s, dtype=torch.float32)
        ys = torch.arange(y0 - s, y1 + 1.5 * s, s, dtype=torch.float32)
        gx, gy = torch.meshgrid(xs, ys, indexing="ij")
        self.register_buffer("lattice", torch.stack([gx.flatten(), gy.flatten()], -1))  # (G, 2)
        g = self.lattice.shape[0]
        self.features = nn.Parameter(torch.randn(g, cfg.grid_dim) * 0.1)  # (G, D)
        self.offset_raw = nn.Parameter(torch.zeros(g, 2))
        self.bandwidth_raw = nn.Parameter(torch.zeros(g))
        self.max_offset = cfg.max_offset
        self.bw_lo, self.bw_hi = cfg.bandwidth

    def forward(self, xy: torch.Tensor) -> torch.Tensor:
        """(N, 2) positions -> (N, D) features."""
        points = self.lattice + self.max_offset * torch.tanh(self.offset_raw)  # (G, 2)
        sigma = self.bw_lo + (self.bw_hi - self.bw_lo) * torch.sigmoid(self.bandwidth_raw)  # (G,)
        d2 = torch.cdist(xy, points).square()  # (N, G)
        w = torch.exp(-d2 / (2 * sigma.square()))  # (N, G)
        w = w / w.sum(dim=1, keepdim=True).clamp_min(1e-12)
        return w @ self.features  # (N, D)


class NAFModel(nn.Module):
    """A fitted NAF for one scene; :meth:`predict` implements the AcousticModel protocol."""

    def __init__(self, bounds: tuple[float, float, float, float], config: NAFConfig | None = None,
                 log_mean: torch.Tensor | None = None, log_std: float = 1.0) -> None:
        super().__init__()
        cfg = config or NAFConfig()
        x0, y0, x1, y1 = (float(v) for v in bounds)
        if not (x1 > x0 and y1 > y0 and all(map(math.isfinite, (x0, y0, x1, y1)))):
            raise ValueError(f"bounds {bounds} must be finite (xmin, ymin, xmax, ymax) with "
                             "xmax > xmin and ymax > ymin")
        self.config = cfg
        self.spec_profile = cfg.spec_profile
        self.bounds = (x0, y0, x1, y1)
        _, n_freq, n_frames = get_profile(cfg.spec_profile).shape
        self.n_freq, self.n_frames = n_freq, n_frames
        self.grid = FeatureGrid(self.bounds, cfg)
        self.ear = nn.Embedding(2, cfg.embed_dim)
        self.heading = nn.Parameter(torch.randn(4, cfg.embed_dim) * 0.1)
        self.register_buffer("centre", torch.tensor([(x0 + x1) / 2, (y0 + y1) / 2]))
        self.register_buffer("half_size", torch.tensor([(x1 - x0) / 2, (y1 - y0) / 2]))
        self.register_buffer("pos_freqs", math.pi * 2.0 ** torch.arange(cfg.pos_octaves).float(),
                             persistent=False)
        self.register_buffer("bin_freqs", math.pi * 2.0 ** torch.arange(cfg.bin_octaves).float(),
                             persistent=False)
        mean = torch.zeros(n_freq, n_frames) if log_mean is None else log_mean.float()
        self.register_buffer("log_mean", mean.reshape(n_freq, n_frames))  # (F, T)
        self.register_buffer("log_std", torch.tensor(float(log_std)))
        f_idx, t_idx = torch.meshgrid(torch.linspace(-1, 1, n_freq),
                                      torch.linspace(-1, 1, n_frames), indexing="ij")
        self.register_buffer("bin_coords", torch.stack([f_idx.flatten(), t_idx.flatten()], -1),
                             persistent=False)  # (F*T, 2)
        pos_dim = 2 * cfg.grid_dim + 4 * 2 * cfg.pos_octaves + 2 * cfg.embed_dim
        bin_dim = 2 * 2 * cfg.bin_octaves
        w = cfg.width
        self.in_pos, self.in_bin = nn.Linear(pos_dim, w), nn.Linear(bin_dim, w, bias=False)
        self.skip_pos, self.skip_bin = nn.Linear(pos_dim, w), nn.Linear(bin_dim, w, bias=False)
        self.hidden = nn.ModuleList(nn.Linear(w, w) for _ in range(cfg.layers - 1))
        self.skip_at = cfg.layers // 2  # hidden layer index that gets the input again
        self.head = nn.Linear(w, 1)
        self.fit_loss = float("nan")  # last training MSE (normalised units), set by fit_naf

    # ------------------------------------------------------------------------------ network
    def _pos_features(self, src: torch.Tensor, rcv: torch.Tensor) -> torch.Tensor:
        """(N, 2) emitter xy, (N, 3) listener x, y, theta -> (N, 2 ears, pos_dim)."""
        n = src.shape[0]
        local = [self.grid(rcv[:, :2]), self.grid(src)]  # 2 x (N, D)
        norm = torch.cat([(rcv[:, :2] - self.centre) / self.half_size,
                          (src - self.centre) / self.half_size], dim=-1)  # (N, 4) in [-1, 1]
        pe = sinusoids(norm, self.pos_freqs)  # (N, 4 * 2 * octaves)
        u = torch.remainder(rcv[:, 2] / (math.pi / 2), 4.0)  # heading in units of 90 degrees
        i0 = torch.floor(u).long() % 4
        frac = (u - torch.floor(u))[:, None]
        head = (1 - frac) * self.heading[i0] + frac * self.heading[(i0 + 1) % 4]  # (N, E)
        shared = torch.cat([*local, pe, head], dim=-1)  # (N, pos_dim - E)
        ears = self.ear.weight  # (2, E)
        return torch.cat([shared[:, None].expand(n, 2, -1), ears[None].expand(n, 2, -1)],
                         dim=-1)  # (N, 2, pos_dim)

    def _mlp(self, pos: torch.Tensor, pair: torch.Tensor, bins: torch.Tensor) -> torch.Tensor:
        """Normalised log magnitude at (pair, bin) index pairs.

        Args:
            pos: (P, pos_dim) features of each (query, ear) pair.
            pair: (S,) or (S1, 1) index into pos; bins: (S,) or (1, S2) bin index (f * T + t);
                broadcast against each other.
        """
        bin_feat = sinusoids(self.bin_coords, self.bin_freqs)  # (F*T, bin_dim)
        in_p, skip_p = self.in_pos(pos), self.skip_pos(pos)  # (P, w)
        in_b, skip_b = self.in_bin(bin_feat), self.skip_bin(bin_feat)  # (F*T, w)
        h = F.leaky_relu(in_p[pair] + in_b[bins], 0.1)  # (..., w)
        for i, layer in enumerate(self.hidden):
            z = layer(h)
            if i + 1 == self.skip_at:
                z = z + skip_p[pair] + skip_b[bins]
            h = F.leaky_relu(z, 0.1)
        return self.head(h)[..., 0]  # (...)

    def forward(self, src: torch.Tensor, rcv: torch.Tensor, ear: torch.Tensor,
                bins: torch.Tensor, rir: torch.Tensor) -> torch.Tensor:
        """Normalised log magnitude of sampled bins: rir, ear, bins (S,) index (N,) pairs."""
        pos = self._pos_features(src, rcv).reshape(-1, self._pos_dim)  # (N*2, pos_dim)
        return self._mlp(pos, rir * 2 + ear, bins)  # (S,)

    @property
    def _pos_dim(self) -> int:
        return self.in_pos.in_features

    def predict_log(self, src: torch.Tensor, rcv: torch.Tensor, chunk: int = 4) -> torch.Tensor:
        """Full log-magnitude spectrograms (N, 2, F, T) for (N, 2) sources, (N, 3) receivers."""
        n = src.shape[0]
        pos = self._pos_features(src, rcv).reshape(n * 2, -1)  # (N*2, pos_dim)
        bins = torch.arange(self.n_freq * self.n_frames, device=src.device)[None]  # (1, F*T)
        out = []
        for start in range(0, n * 2, 2 * chunk):  # chunks bound the (pairs, F*T, width) memory
            pair = torch.arange(start, min(start + 2 * chunk, n * 2), device=src.device)[:, None]
            out.append(self._mlp(pos, pair, bins))  # (chunk*2, F*T)
        norm = torch.cat(out).view(n, 2, self.n_freq, self.n_frames)
        return norm * self.log_std + self.log_mean  # (N, 2, F, T)

    def predict(self, context: Context | None, queries: Queries) -> np.ndarray:
        """(K, 2, F, T) float32 linear magnitudes. The context is ignored: a NAF is per scene."""
        dev = self.log_mean.device
        src = torch.as_tensor(queries.src, dtype=torch.float32, device=dev)
        rcv = torch.as_tensor(queries.rcv, dtype=torch.float32, device=dev)
        was_training = self.training
        self.eval()
        try:
            with torch.inference_mode():
                log = self.predict_log(src, rcv)
        finally:
            self.train(was_training)
        return torch.exp(log).cpu().numpy().astype(np.float32)


def _check_fit_inputs(src: np.ndarray, rcv: np.ndarray, mag: np.ndarray,
                      cfg: NAFConfig) -> None:
    m = len(src)
    shape = get_profile(cfg.spec_profile).shape
    if m == 0:
        raise ValueError("fit_naf needs at least one spectrogram, got none")
    if src.shape != (m, 2) or rcv.shape != (m, 3):
        raise ValueError(f"src must be (M, 2) and rcv (M, 3); got {src.shape} and {rcv.shape}")
    if mag.shape != (m, *shape):
        raise ValueError(f"mag must be (M, {shape}) for spectrogram profile "
                         f"{cfg.spec_profile!r}; got {mag.shape}")
    for name, a in (("src", src), ("rcv", rcv), ("mag", mag)):
        if not np.isfinite(a).all():
            raise ValueError(f"fit_naf: {name} contains NaN or inf")
    if (mag < 0).any():
        raise ValueError("fit_naf: magnitudes must be >= 0")


def fit_naf(src: np.ndarray, rcv: np.ndarray, mag: np.ndarray,
            bounds: tuple[float, float, float, float], config: NAFConfig | None = None,
            steps: int | None = None, seed: int = 0) -> NAFModel:
    """Fit a NAF to one scene's spectrograms.

    Args:
        src: (M, 2) emitter xy; rcv: (M, 3) listener x, y, theta (for an agent's echoes,
            source = receiver position).
        mag: (M, 2, F, T) linear-magnitude spectrograms.
        bounds: (xmin, ymin, xmax, ymax) of the scene's floor.
        config: the NAF config (default: the cpu preset); steps: overrides config.steps.
        seed: seeds initialisation and bin sampling (the global torch RNG is left untouched).
    """
    cfg = config or NAFConfig()
    src, rcv, mag = (np.asarray(a, dtype=np.float32) for a in (src, rcv, mag))
    _check_fit_inputs(src, rcv, mag, cfg)
    n_steps = cfg.steps if steps is None else steps
    target_log = log_mag(torch.from_numpy(mag))  # (M, 2, F, T)
    mean = target_log.mean(dim=(0, 1))  # (F, T)
    std = float((target_log - mean).std().clamp_min(1e-3)) if target_log.numel() > 1 else 1.0
    target = ((target_log - mean) / std).flatten(2)  # (M, 2, F*T) normalised
    src_t, rcv_t = torch.from_numpy(src), torch.from_numpy(rcv)
    m, n_bins = len(src), target.shape[-1]

    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(seed)
        model = NAFModel(bounds, cfg, log_mean=mean, log_std=std)
        gen = torch.Generator().manual_seed(seed)
        opt = torch.optim.AdamW(model.parameters(), lr=cfg.lr, weight_decay=cfg.weight_decay)
        gamma = (cfg.lr_final / cfg.lr) ** (1.0 / max(n_steps, 1))
        sched = torch.optim.lr_scheduler.ExponentialLR(opt, gamma)
        model.train()
        r = min(cfg.rirs_per_step, m)
        for _ in range(n_steps):
            chosen = torch.randperm(m, generator=gen)[:r]  # (R,)
            ear = torch.randint(0, 2, (r, cfg.bins_per_rir), generator=gen)  # (R, S)
            bins = torch.randint(0, n_bins, (r, cfg.bins_per_rir), generator=gen)  # (R, S)
            local = torch.arange(r)[:, None].expand_as(bins)  # (R, S) row in the chosen batch
            pred = model(src_t[chosen], rcv_t[chosen], ear.flatten(), bins.flatten(),
                         local.flatten())  # (R*S,)
            loss = F.mse_loss(pred, target[chosen[:, None], ear, bins].flatten())
            opt.zero_grad(set_to_none=True)
            loss.backward()
            opt.step()
            sched.step()
    model.eval()
    model.fit_loss = float(loss.detach()) if n_steps > 0 else float("nan")
    return model
