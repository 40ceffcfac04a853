"""Spectrogram profiles and the STFT used everywhere (torch, so it batches and runs on GPU).

A profile fixes how a raw 16 kHz binaural RIR becomes the (2, F, T) linear-magnitude
spectrogram that renderers predict and that the STFT L1 metric compares:

- ``paper``: FS-RIR's setting. Drop the first 128 samples, crop/pad to 16000, STFT n_fft 511,
  hop 62, win 248, Hann, centred: 2 x 256 x 259.
- ``cpu`` (default): keep the onset (no drop; our engine's direct sound arrives within the
  first 128 samples for nearby sources), crop/pad to 8000 samples (0.5 s), n_fft 255, hop 124,
  win 248: 2 x 128 x 65, small enough to train renderer and policy on 2 cores.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cache

import numpy as np
import torch

SAMPLE_RATE = 16_000
LOG_EPS = 1e-8


@dataclass(frozen=True)
class SpecProfile:
    """How a waveform becomes a spectrogram."""

    name: str
    drop: int  # samples removed from the start
    length: int  # samples kept after the drop (crop/pad)
    n_fft: int
    hop: int
    win: int

    @property
    def raw_length(self) -> int:
        """Samples a stored waveform must have: ``drop + length``."""
        return self.drop + self.length

    @property
    def n_freq(self) -> int:
        return self.n_fft // 2 + 1

    @property
    def n_frames(self) -> int:
        return self.length // self.hop + 1

    @property
    def shape(self) -> tuple[int, int, int]:
        """(channels, freq, frames) of one binaural spectrogram."""
        return (2, self.n_freq, self.n_frames)


PROFILES: dict[str, SpecProfile] = {
    "paper": SpecProfile("paper", drop=128, length=16_000, n_fft=511, hop=62, win=248),
    "cpu": SpecProfile("cpu", drop=0, length=8_000, n_fft=255, hop=124, win=248),
}


def get_profile(name: str | SpecProfile) -> SpecProfile:
    if isinstance(name, SpecProfile):
        return name
    try:
        return PROFILES[name]
    except KeyError:
        raise KeyError(f"unknown spectrogram profile {name!r}; known: "
                       f"{', '.join(PROFILES)}") from None


def fit_length(wave: np.ndarray, length: int) -> np.ndarray:
    """Crop or zero-pad the last axis to ``length`` samples."""
    n = wave.shape[-1]
    if n >= length:
        return wave[..., :length]
    pad = [(0, 0)] * (wave.ndim - 1) + [(0, length - n)]
    return np.pad(wave, pad)


@cache
def _window(win: int, n_fft: int) -> torch.Tensor:
    return torch.hann_window(win, periodic=True, dtype=torch.float32)


def stft_mag(wave: torch.Tensor | np.ndarray, profile: str | SpecProfile = "cpu") -> torch.Tensor:
    """Linear-magnitude spectrogram of waveforms (..., L) -> (..., F, T), float32.

    The waveform is cut to the profile first: ``drop`` samples removed, then crop/pad to
    ``length``. Leading axes (batch, ear) are kept.
    """
    p = get_profile(profile)
    w = torch.as_tensor(wave, dtype=torch.float32)
    w = w[..., p.drop:]
    n = w.shape[-1]
    if n < p.length:
        w = torch.nn.functional.pad(w, (0, p.length - n))
    w = w[..., : p.length]
    lead = w.shape[:-1]
    flat = w.reshape(-1, p.length)
    spec = torch.stft(flat, n_fft=p.n_fft, hop_length=p.hop, win_length=p.win,
                      window=_window(p.win, p.n_fft).to(flat.device), center=True,
                      pad_mode="constant", return_complex=True)
    return spec.abs().reshape(*lead, p.n_freq, p.n_frames)


def log_mag(mag: torch.Tensor) -> torch.Tensor:
    """The network's view of a magnitude spectrogram: log(mag + 1e-8)."""
    return torch.log(mag + LOG_EPS)


def stft_l1(pred_mag: torch.Tensor, gt_mag: torch.Tensor) -> torch.Tensor:
    """STFT L1 error per item: mean |pred - gt| over (ear, freq, frame) of linear magnitudes.

    Shapes (..., 2, F, T) -> (...). This is the paper's metric (reported there in 1e-3).
    """
    return (pred_mag - gt_mag).abs().mean(dim=(-3, -2, -1))
