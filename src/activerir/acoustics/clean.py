"""A low-noise ground truth: the mean magnitude spectrogram of independent engine renders.

The engine is Monte-Carlo and, beyond that, fills each impulse response's tail with noise
shaped by an energy envelope, so one render's magnitude spectrogram scatters around its
expectation bin by bin whatever the ray count (measured: 100 indirect rays 17.3e-3 STFT L1
between two renders, 500 rays 15.2e-3, 1000 rays 13.8e-3, at 1x, 4.2x and 8x the time). The
mean of R independent renders is the cheaper estimate per unit of engine time. It is kept in
two halves (each the mean of R / 2 renders): their STFT L1 divided by two estimates the
remaining noise of the full mean, so a ground truth carries its own error bar.

Independent renders must come from successive calls of one simulator: a newly built one
repeats the same draws (see :class:`~activerir.acoustics.engine.AcousticSimulator`).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from activerir.acoustics.spectrogram import stft_mag


@dataclass(frozen=True)
class CleanMagnitudes:
    """Two independent half-means of a set of queries' magnitude spectrograms.

    Attributes:
        half_a: (K, 2, F, T) mean magnitude of the first ``renders // 2`` renders.
        half_b: (K, 2, F, T) mean magnitude of the other ``renders // 2``.
        renders: R, the renders behind both halves together.
    """

    half_a: np.ndarray
    half_b: np.ndarray
    renders: int

    @property
    def mean(self) -> np.ndarray:
        """(K, 2, F, T) float32: the mean of all R renders."""
        return (0.5 * (self.half_a.astype(np.float32) + self.half_b.astype(np.float32)))

    def residual(self) -> np.ndarray:
        """(K,) estimated STFT L1 of :attr:`mean` to the noiseless expectation, per query.

        Each half's error is an independent mean of R / 2 draws, so
        ``|a - b| = |e_a - e_b|`` has twice the spread of ``(e_a + e_b) / 2``.
        """
        a, b = self.half_a.astype(np.float32), self.half_b.astype(np.float32)
        return 0.5 * np.abs(a - b).reshape(len(a), -1).mean(axis=1)


def clean_magnitudes(render: Callable[[], np.ndarray], renders: int, spec_profile: str,
                     progress: Callable[[int, int], None] | None = None) -> CleanMagnitudes:
    """Average ``renders`` successive calls of ``render`` (each (K, 2, L) waveforms).

    Args:
        render: one independent render of the fixed queries, e.g.
            ``lambda: sim.render(src, rcv)`` on one simulator.
        renders: R, an even number of at least 2.
        spec_profile: the spectrogram profile the magnitudes are taken in.
        progress: called with (renders done, renders) after each render.
    """
    if isinstance(renders, bool) or not isinstance(renders, int | np.integer) or renders < 2 \
            or renders % 2:
        raise ValueError(f"renders must be an even integer >= 2 (two halves), got {renders!r}")
    half = renders // 2
    sums: list[np.ndarray] = []
    for i in range(renders):
        mag = stft_mag(np.asarray(render(), dtype=np.float32), spec_profile).numpy()
        if i % half == 0:
            sums.append(mag.astype(np.float64))
        else:
            sums[-1] += mag
        if progress is not None:
            progress(i + 1, renders)
    return CleanMagnitudes((sums[0] / half).astype(np.float32),
                           (sums[1] / half).astype(np.float32), int(renders))
