"""Contexts and queries taken from a scene's dataset entry (for evaluation and validation)."""

from __future__ import annotations

import numpy as np

from activerir.acoustics.spectrogram import stft_mag
from activerir.data.acoustic_model import Context, Queries
from activerir.data.scene_data import SceneData


def echo_mags(d: SceneData) -> np.ndarray:
    """(Nn * 4, 2, F, T) linear-magnitude spectrograms of every echo, in echo_poses order."""
    return stft_mag(d.echo.reshape(-1, 2, d.echo.shape[-1]).astype(np.float32),
                    d.spec_profile).numpy()


def context_from_indices(d: SceneData, idx: np.ndarray, echo_mag: np.ndarray | None = None
                         ) -> Context:
    """The context of the echo poses ``idx`` (indices into ``d.echo_poses``)."""
    idx = np.asarray(idx, dtype=np.int64)
    rgb = d.rgb.reshape(-1, *d.rgb.shape[2:])[idx]
    depth = d.depth.reshape(-1, *d.depth.shape[2:])[idx].astype(np.float32)
    mags = echo_mags(d) if echo_mag is None else echo_mag
    return Context(poses=d.echo_poses[idx], echo_mag=mags[idx], rgb=rgb, depth=depth)


def random_context_indices(d: SceneData, size: int, seed: int, scene_index: int, repeat: int
                           ) -> np.ndarray:
    """A fixed, seeded context: ``size`` echo poses uniform without replacement (the paper's
    "random with floorplan" FS-RIR setting)."""
    if size < 1:
        raise ValueError(f"context size must be at least 1, got {size}")
    rng = np.random.default_rng([seed, scene_index, size, repeat])
    n = d.num_nodes * 4
    return rng.choice(n, size=min(size, n), replace=False)


def eval_queries(d: SceneData) -> Queries:
    """The scene's fixed evaluation queries."""
    return Queries(src=d.eval_src, rcv=d.eval_rcv)


def eval_targets(d: SceneData) -> np.ndarray:
    """(K, 2, F, T) low-noise ground-truth magnitudes of the evaluation queries (the mean of the
    build's independent renders; :attr:`SceneData.eval_clean`)."""
    return d.eval_clean.mean


def single_render_targets(d: SceneData) -> np.ndarray:
    """(K, 2, F, T) magnitudes of one engine render of the evaluation queries (``eval_wave``):
    what one more render would predict, the reference a renderer should beat."""
    return stft_mag(d.eval_wave.astype(np.float32), d.spec_profile).numpy()
