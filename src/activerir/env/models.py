"""Acoustic models that need no training, so the acoustic reward works end to end.

:class:`NearestEchoModel` answers a query with the echo of the context sample nearest to the
query's receiver. It ignores the source, so it is a weak but honest renderer: more samples
spread over the scene lower its error, which is what the acoustic reward measures.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from activerir.data.acoustic_model import Context, Queries


@dataclass(frozen=True)
class NearestEchoModel:
    """Predict the spectrogram of the context echo nearest to each query's receiver.

    Ties in distance (within 1 mm) go to the smallest heading difference, then to the earliest
    sample.
    """

    spec_profile: str = "cpu"

    def predict(self, context: Context, queries: Queries) -> np.ndarray:
        return context.echo_mag[self.choose(context.poses, queries.rcv)]

    @staticmethod
    def choose(poses: np.ndarray, rcv: np.ndarray) -> np.ndarray:
        """(K,) index of the context pose (C, 3) serving each receiver (K, 3)."""
        d = np.round(np.linalg.norm(rcv[:, None, :2] - poses[None, :, :2], axis=2), 3)  # (K, C)
        dth = np.abs(np.angle(np.exp(1j * (rcv[:, None, 2] - poses[None, :, 2]))))
        nearest = d == d.min(axis=1, keepdims=True)
        # argmin returns the first of equal values: the earliest sample breaks the last ties
        return np.argmin(np.where(nearest, np.round(dth, 6), np.inf), axis=1)
