"""Reference renderers without learning, for comparisons and benchmarks.

:class:`MeanEchoModel` predicts, for every query, the mean of the context's echo spectrograms:
it knows the scene's overall reverberation from the samples but nothing about where the query
is. (The nearest-echo baseline lives with the environment, :mod:`activerir.env`.)
"""

from __future__ import annotations

import numpy as np

from activerir.acoustics.spectrogram import get_profile
from activerir.data.acoustic_model import Context, Queries


class MeanEchoModel:
    """Every query gets the context's mean echo magnitude spectrogram."""

    def __init__(self, spec_profile: str = "cpu") -> None:
        self.spec_profile = get_profile(spec_profile).name

    def predict(self, context: Context, queries: Queries) -> np.ndarray:
        """(K, 2, F, T) float32: the mean context echo, repeated per query."""
        shape = get_profile(self.spec_profile).shape
        echo = np.asarray(context.echo_mag, dtype=np.float32)
        if echo.shape[1:] != shape:
            raise ValueError(f"context echoes are {echo.shape[1:]} per sample; spectrogram profile "
                             f"{self.spec_profile!r} expects {shape}")
        if not np.isfinite(echo).all():
            raise ValueError("context echo magnitudes contain NaN or inf")
        mean = echo.mean(axis=0)  # (2, F, T)
        return np.broadcast_to(mean, (len(queries), *shape)).copy()
