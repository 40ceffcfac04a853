"""Renderer training data: random contexts and queries drawn from the per-scene dataset.

As FS-RIR trains: a context of ``c`` samples (c uniform in [min, max]) drawn uniformly without
replacement from a scene's echo poses, and ``K`` queries drawn from the scene's training pool
(optionally a fraction of them from its evaluation queries with their low-noise ground truth).
Spectrograms and network-ready views are computed once per scene at construction, so drawing a
batch is indexing.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass

import numpy as np
import torch

from activerir.acoustics.spectrogram import log_mag, stft_mag
from activerir.data.scene_data import SceneData


def _mags(wave: np.ndarray, profile: str, chunk: int = 512) -> torch.Tensor:
    out = [stft_mag(torch.as_tensor(wave[i:i + chunk], dtype=torch.float32), profile)
           for i in range(0, len(wave), chunk)]
    return torch.cat(out).to(torch.float16)


@dataclass
class SceneTensors:
    """One scene, network-ready: echo log-mags and views per pose, pool magnitudes."""

    scene_id: str
    poses: torch.Tensor  # (P, 3) x, y, theta of every echo pose
    echo_log: torch.Tensor  # (P, 2, F, T) float16 log magnitude
    echo_mag: torch.Tensor  # (P, 2, F, T) float16 linear magnitude
    rgbd: torch.Tensor  # (P, 4, H, W) float16, rgb/255 and depth/max_depth
    pool_src: torch.Tensor  # (Q, 2)
    pool_rcv: torch.Tensor  # (Q, 3)
    pool_mag: torch.Tensor  # (Q, 2, F, T) float16
    clean_src: torch.Tensor  # (K, 2) the evaluation queries, with
    clean_rcv: torch.Tensor  # (K, 3)
    clean_mag: torch.Tensor  # (K, 2, F, T) float16 their low-noise ground truth

    @classmethod
    def from_scene(cls, d: SceneData, max_depth: float = 10.0,
                   with_pool: bool = True) -> SceneTensors:
        prof = d.spec_profile
        p = d.num_nodes * 4
        echo_mag = _mags(d.echo.reshape(p, 2, -1), prof)
        rgb = torch.as_tensor(d.rgb.reshape(p, *d.rgb.shape[2:]))
        depth = torch.as_tensor(d.depth.reshape(p, *d.depth.shape[2:]).astype(np.float32))
        rgbd = torch.cat([rgb.movedim(-1, 1).float() / 255.0, (depth / max_depth)[:, None]], 1)
        pool_mag = _mags(d.pool_wave, prof) if with_pool else torch.zeros(0)
        return cls(scene_id=d.scene_id,
                   poses=torch.as_tensor(d.echo_poses, dtype=torch.float32),
                   echo_log=log_mag(echo_mag.float()).to(torch.float16), echo_mag=echo_mag,
                   rgbd=rgbd.to(torch.float16),
                   pool_src=torch.as_tensor(d.pool_src, dtype=torch.float32),
                   pool_rcv=torch.as_tensor(d.pool_rcv, dtype=torch.float32),
                   pool_mag=pool_mag,
                   clean_src=torch.as_tensor(d.eval_src, dtype=torch.float32),
                   clean_rcv=torch.as_tensor(d.eval_rcv, dtype=torch.float32),
                   clean_mag=torch.as_tensor(d.eval_clean.mean).to(torch.float16))


class ContextSampler:
    """Draws training batches: (context, queries, targets) from random scenes."""

    def __init__(self, scenes: Iterable[SceneData], *, min_context: int = 1,
                 max_context: int = 20, queries: int = 60, seed: int = 0,
                 max_depth: float = 10.0, clean_fraction: float = 0.0) -> None:
        if not 1 <= min_context <= max_context:
            raise ValueError(f"context sizes must satisfy 1 <= min ({min_context}) <= max "
                             f"({max_context})")
        if not 0.0 <= clean_fraction <= 1.0:
            raise ValueError(f"clean_fraction {clean_fraction} must lie in [0, 1]")
        # one scene at a time: given :func:`~activerir.data.build.iter_split`, the split's
        # raw arrays (waveforms, full views) are never all in memory at once
        self.scenes = [SceneTensors.from_scene(d, max_depth) for d in scenes]
        if not self.scenes:
            raise ValueError("ContextSampler needs at least one scene")
        # Queries per datapoint taken from the scene's evaluation queries with their low-noise
        # ground truth instead of the single-render pool. L1 on single renders teaches the
        # median of each bin's render-to-render scatter, which lies below its mean (the
        # low-noise ground truth) in the noise-filled tail.
        self.clean_queries = int(round(clean_fraction * queries))
        self.min_context, self.max_context, self.queries = min_context, max_context, queries
        self.rng = np.random.default_rng(seed)

    def state(self) -> dict[str, object]:
        return {"rng": self.rng.bit_generator.state}

    def load_state(self, state: dict[str, object]) -> None:
        self.rng.bit_generator.state = state["rng"]  # type: ignore[assignment]

    def sample(self, batch: int) -> dict[str, torch.Tensor]:
        """A batch: ctx_* (B, Cmax, ...) with padding after the real samples, q_* (B, K, ...),
        target (B, K, 2, F, T) linear magnitude."""
        rng = self.rng
        cmax = self.max_context
        items = []
        for _ in range(batch):
            s = self.scenes[rng.integers(len(self.scenes))]
            n_pose = len(s.poses)
            c = int(rng.integers(self.min_context, min(cmax, n_pose) + 1))
            ctx = torch.as_tensor(rng.choice(n_pose, size=c, replace=False))
            n_pool = self.queries - self.clean_queries
            q = torch.as_tensor(rng.integers(len(s.pool_src), size=n_pool))
            qc = torch.as_tensor(rng.integers(len(s.clean_src), size=self.clean_queries))
            items.append((s, ctx, q, qc))
        spec = items[0][0].echo_log.shape[1:]
        img = items[0][0].rgbd.shape[1:]
        out = {
            "ctx_rgbd": torch.zeros(batch, cmax, *img),
            "ctx_echo": torch.zeros(batch, cmax, *spec),
            "ctx_pose": torch.zeros(batch, cmax, 3),
            "ctx_mask": torch.zeros(batch, cmax, dtype=torch.bool),
            "q_src": torch.zeros(batch, self.queries, 2),
            "q_rcv": torch.zeros(batch, self.queries, 3),
            "target": torch.zeros(batch, self.queries, *spec),
        }
        for b, (s, ctx, q, qc) in enumerate(items):
            c = len(ctx)
            out["ctx_rgbd"][b, :c] = s.rgbd[ctx].float()
            out["ctx_echo"][b, :c] = s.echo_log[ctx].float()
            out["ctx_pose"][b, :c] = s.poses[ctx]
            out["ctx_mask"][b, :c] = True
            out["q_src"][b] = torch.cat([s.pool_src[q], s.clean_src[qc]])
            out["q_rcv"][b] = torch.cat([s.pool_rcv[q], s.clean_rcv[qc]])
            out["target"][b] = torch.cat([s.pool_mag[q], s.clean_mag[qc]]).float()
        return out
