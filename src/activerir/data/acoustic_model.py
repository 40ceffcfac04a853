"""The acoustic-model interface: what the environment's reward, the renderers and every evaluation
exchange (a context of samples, query poses, predicted magnitudes).

An acoustic model (a renderer) predicts linear-magnitude spectrograms of the RIRs at query
poses from an audio-visual context. The environment ships :class:`NearestEchoModel`; the
FS-RIR and NAF renderers in :mod:`activerir.models` implement the same protocol.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import numpy as np


@dataclass(frozen=True)
class Context:
    """The samples an agent collected: one entry per Sample action, in order.

    Attributes:
        poses: (C, 3) x, y, theta (radians) in scene coordinates.
        echo_mag: (C, 2, F, T) float32 linear-magnitude echo spectrograms.
        rgb: (C, H, W, 3) uint8 views.
        depth: (C, H, W) float32 depth (m).
    """

    poses: np.ndarray
    echo_mag: np.ndarray
    rgb: np.ndarray
    depth: np.ndarray

    def __post_init__(self) -> None:
        c = len(self.poses)
        if c == 0:
            raise ValueError("empty context: an acoustic model needs at least one sample")
        for name in ("echo_mag", "rgb", "depth"):
            if len(getattr(self, name)) != c:
                raise ValueError(f"context has {c} poses but {len(getattr(self, name))} {name}")
        if not np.isfinite(self.poses).all():
            raise ValueError(f"context poses contain NaN or inf: {self.poses}")

    def __len__(self) -> int:
        return len(self.poses)


@dataclass(frozen=True)
class Queries:
    """Source/receiver queries: (K, 2) source xy and (K, 3) receiver x, y, theta (radians)."""

    src: np.ndarray
    rcv: np.ndarray

    def __post_init__(self) -> None:
        if self.src.ndim != 2 or self.src.shape[1] != 2:
            raise ValueError(f"query sources must be (K, 2), got {self.src.shape}")
        if self.rcv.ndim != 2 or self.rcv.shape[1] != 3 or len(self.rcv) != len(self.src):
            raise ValueError(f"query receivers must be (K, 3) matching sources, got "
                             f"{self.rcv.shape} for {self.src.shape}")
        if not (np.isfinite(self.src).all() and np.isfinite(self.rcv).all()):
            raise ValueError("queries contain NaN or inf")

    def __len__(self) -> int:
        return len(self.src)


@runtime_checkable
class AcousticModel(Protocol):
    """Anything that predicts RIR spectrograms from a context."""

    @property
    def spec_profile(self) -> str:
        """The spectrogram profile of its predictions (see activerir.acoustics.spectrogram);
        a plain attribute satisfies it."""
        ...

    def predict(self, context: Context, queries: Queries) -> np.ndarray:
        """(K, 2, F, T) float32 linear-magnitude spectrograms, one per query."""
        ...
