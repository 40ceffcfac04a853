"""Waveforms from magnitude spectrograms alone: Griffin-Lim phase reconstruction.

Renderers predict linear magnitudes (:mod:`activerir.acoustics.spectrogram`); to listen to a
prediction it needs a phase. :func:`griffin_lim` is the fast Griffin-Lim algorithm (Perraudin,
Balazs and Sondergaard, "A fast Griffin-Lim algorithm", WASPAA 2013; Griffin and Lim, IEEE
TASSP 1984), in torch with exactly the profile's STFT (``n_fft``, ``hop``, Hann window of
``win``, centred, zero padding), so the waveform's |STFT| is directly comparable with the
magnitudes it came from. It batches over any leading axes (queries, ears).

:func:`griffin_lim_pyroomacoustics` runs pyroomacoustics' implementation (a library already in
the environment) for comparison; its STFT framing differs (non-centred, window = FFT size), so
it cannot reconstruct a magnitude of our profile directly: ``activerir phase-bench`` compares
the two on the same waveforms, each in its own framing.
"""

from __future__ import annotations

import numpy as np
import torch

from activerir.acoustics.spectrogram import SpecProfile, get_profile


def _stft(x: torch.Tensor, p: SpecProfile, window: torch.Tensor) -> torch.Tensor:
    return torch.stft(x, n_fft=p.n_fft, hop_length=p.hop, win_length=p.win, window=window,
                      center=True, pad_mode="constant", return_complex=True)


def _istft(spec: torch.Tensor, p: SpecProfile, window: torch.Tensor) -> torch.Tensor:
    return torch.istft(spec, n_fft=p.n_fft, hop_length=p.hop, win_length=p.win, window=window,
                       center=True, length=p.length)


def griffin_lim(mag: np.ndarray | torch.Tensor, profile: str | SpecProfile = "cpu", *,
                n_iter: int = 100, momentum: float = 0.99, seed: int = 0) -> np.ndarray:
    """A waveform whose magnitude spectrogram approaches ``mag``, by fast Griffin-Lim.

    Args:
        mag: (..., F, T) linear magnitudes of the profile's shape (e.g. (K, 2, F, T)).
        profile: the spectrogram profile the magnitudes were made with.
        n_iter: iterations (each one iSTFT and one STFT of the whole batch).
        momentum: the fast variant's extrapolation (0 is the classic algorithm; 0.99 as in
            Perraudin et al. converges in far fewer iterations).
        seed: seeds the initial random phase, so a reconstruction is reproducible.

    Returns:
        (..., profile.length) float32 waveforms (the profile's cut: ``drop`` samples removed).
    """
    p = get_profile(profile)
    m = torch.as_tensor(np.asarray(mag, dtype=np.float32) if not isinstance(mag, torch.Tensor)
                        else mag.detach().float().cpu())
    if tuple(m.shape[-2:]) != (p.n_freq, p.n_frames):
        raise ValueError(f"magnitudes have shape {tuple(m.shape)}; profile {p.name!r} expects "
                         f"(..., {p.n_freq}, {p.n_frames})")
    if not torch.isfinite(m).all() or (m < 0).any():
        raise ValueError("magnitudes must be finite and >= 0 (got NaN, inf or negative values)")
    if n_iter < 0 or not 0.0 <= momentum < 1.0:
        raise ValueError(f"n_iter={n_iter} must be >= 0 and momentum={momentum} in [0, 1)")
    lead = m.shape[:-2]
    m = m.reshape(-1, p.n_freq, p.n_frames)
    window = torch.hann_window(p.win, periodic=True, dtype=torch.float32)
    gen = torch.Generator().manual_seed(int(seed))
    angles = torch.exp(2j * torch.pi * torch.rand(m.shape, generator=gen))
    prev = torch.zeros_like(angles)
    tiny = torch.finfo(torch.float32).tiny
    for _ in range(n_iter):
        rebuilt = _stft(_istft(m * angles, p, window), p, window)  # the nearest consistent STFT
        angles = rebuilt - (momentum / (1.0 + momentum)) * prev
        angles = angles / (angles.abs() + tiny)
        prev = rebuilt
    wave = _istft(m * angles, p, window)
    return wave.reshape(*lead, p.length).numpy().astype(np.float32)


def griffin_lim_pyroomacoustics(wave: np.ndarray, n_fft: int = 256, hop: int = 128,
                                n_iter: int = 100, seed: int = 0) -> np.ndarray:
    """pyroomacoustics' Griffin-Lim on the magnitude of ``wave`` (L,) in its own framing
    (Hann window of ``n_fft``, hop ``hop``); a reference for :func:`griffin_lim`."""
    import pyroomacoustics as pra

    x = np.asarray(wave, dtype=np.float64)
    win = pra.hann(n_fft)
    mag = np.abs(pra_analysis(x, n_fft, hop))
    rng = np.random.default_rng(seed)
    ini = np.exp(2j * np.pi * rng.random(mag.shape))
    out = pra.phase.griffin_lim(mag, hop, win, n_iter=n_iter, ini=ini)
    return np.asarray(out, dtype=np.float64)[: len(x)]


def pra_analysis(x: np.ndarray, n_fft: int = 256, hop: int = 128) -> np.ndarray:
    """pyroomacoustics' (streaming) STFT of ``x`` with a Hann window of ``n_fft``."""
    import pyroomacoustics as pra

    engine = pra.transform.STFT(n_fft, hop=hop, analysis_window=pra.hann(n_fft))
    return engine.analysis(np.asarray(x, dtype=np.float64))


def spectral_convergence(wave: np.ndarray, target_mag: np.ndarray,
                         profile: str | SpecProfile = "cpu") -> float:
    """|| |STFT(wave)| - target || / || target || (Frobenius), in the profile's STFT."""
    from activerir.acoustics.spectrogram import stft_mag

    got = stft_mag(wave, profile).numpy()
    return float(np.linalg.norm(got - target_mag)) / max(float(np.linalg.norm(target_mag)), 1e-30)
