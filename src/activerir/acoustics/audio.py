"""Audio files in and out: dry recordings, auralization with a binaural RIR, a dry test signal.

Conversions are documented, never silent guesses: a dry file of another sample rate is
resampled to 16 kHz (polyphase, :func:`scipy.signal.resample_poly`); a stereo file is mixed
to mono (the mean of its channels: one dry source played through the binaural RIR, which
supplies the spatial image); integer PCM is scaled to [-1, 1]. Anything else (not a WAV file,
no samples, more than two channels, NaN) is a ValueError naming the file and what to do.
"""

from __future__ import annotations

from math import gcd
from pathlib import Path

import numpy as np

from activerir.acoustics.spectrogram import SAMPLE_RATE
from activerir.io import atomic_path

#: peak level of a normalised output (-1 dBFS): headroom so a float file never clips
PEAK = 10 ** (-1.0 / 20.0)


def read_dry(path: str | Path, sample_rate: int = SAMPLE_RATE) -> tuple[np.ndarray, dict]:
    """A dry recording as mono float64 at ``sample_rate``, and what was converted.

    Returns:
        (L,) samples in [-1, 1] and ``{"rate_in", "channels_in", "resampled", "mixed"}``.

    Raises:
        FileNotFoundError: no such file.
        ValueError: not a readable WAV file, empty, more than 2 channels, or not finite.
    """
    from scipy.io import wavfile

    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"dry audio {path}: no such file")
    try:
        rate, data = wavfile.read(path)
    except (ValueError, EOFError, OSError) as exc:
        raise ValueError(f"dry audio {path} is not a WAV file scipy can read ({exc}); convert "
                         "it to PCM or float WAV, e.g. ffmpeg -i IN -ar 16000 OUT.wav") from None
    x = np.asarray(data)
    if x.ndim == 1:
        x = x[:, None]
    if x.ndim != 2 or x.shape[0] == 0 or x.shape[1] == 0:
        raise ValueError(f"dry audio {path} has no samples (shape {data.shape}); give a "
                         "non-empty recording")
    channels = x.shape[1]
    if channels > 2:
        raise ValueError(f"dry audio {path} has {channels} channels; expected mono or stereo "
                         "(mix it down first)")
    if np.issubdtype(x.dtype, np.integer):
        info = np.iinfo(x.dtype)
        if x.dtype == np.uint8:  # 8-bit WAV is unsigned, centred on 128
            x = (x.astype(np.float64) - 128.0) / 128.0
        else:
            x = x.astype(np.float64) / float(-info.min)
    else:
        x = x.astype(np.float64)
    if not np.isfinite(x).all():
        raise ValueError(f"dry audio {path} contains NaN or inf samples")
    mono = x.mean(axis=1)
    resampled = int(rate) != sample_rate
    if resampled:
        if rate <= 0:
            raise ValueError(f"dry audio {path} declares sample rate {rate} Hz")
        g = gcd(int(rate), sample_rate)
        from scipy.signal import resample_poly

        mono = resample_poly(mono, sample_rate // g, int(rate) // g)
    return mono, {"rate_in": int(rate), "channels_in": int(channels), "resampled": resampled,
                  "mixed": channels == 2}


def auralize(dry: np.ndarray, rir: np.ndarray) -> np.ndarray:
    """Mono dry (L,) convolved with a binaural RIR (2, M): (2, L + M - 1), peak-normalised to
    :data:`PEAK` (both ears by one gain, keeping the interaural level difference)."""
    from scipy.signal import fftconvolve

    d = np.asarray(dry, dtype=np.float64)
    h = np.asarray(rir, dtype=np.float64)
    if d.ndim != 1 or len(d) == 0 or h.ndim != 2 or h.shape[0] != 2 or h.shape[1] == 0:
        raise ValueError(f"auralize needs a mono dry signal (L,) and a binaural RIR (2, M), got "
                         f"{d.shape} and {h.shape}")
    wet = fftconvolve(d[None], h, axes=1)  # (2, L + M - 1)
    return normalise(wet)


def mix(drys: list[np.ndarray], rirs: np.ndarray) -> np.ndarray:
    """Several sources heard at one listener: the sum over k of mono dry k (L_k,) convolved
    with its binaural RIR ``rirs[k]`` (2, M), (2, max L_k + M - 1), not normalised (sound
    adds linearly, so this is the sum of the single-source renders)."""
    from scipy.signal import fftconvolve

    h = np.asarray(rirs, dtype=np.float64)
    if h.ndim != 3 or h.shape[1] != 2 or len(h) != len(drys) or not len(drys):
        raise ValueError(f"mix needs one binaural RIR (2, M) per dry signal, got {len(drys)} "
                         f"dry signals and RIRs of shape {h.shape}")
    out = np.zeros((2, max(len(d) for d in drys) + h.shape[2] - 1))
    for d, rir in zip(drys, h, strict=True):
        wet = fftconvolve(np.asarray(d, np.float64)[None], rir, axes=1)
        out[:, :wet.shape[1]] += wet
    return out


def normalise(x: np.ndarray, peak: float = PEAK) -> np.ndarray:
    """``x`` scaled so its largest absolute sample is ``peak``; ValueError if it is silent."""
    top = float(np.max(np.abs(x))) if x.size else 0.0
    if not np.isfinite(top) or top <= 0.0:
        raise ValueError(f"cannot normalise a silent or non-finite signal (peak {top})")
    return x * (peak / top)


def write_wav(path: str | Path, wave: np.ndarray, sample_rate: int = SAMPLE_RATE) -> Path:
    """Write (C, L) float samples as a float32 WAV, atomically; ValueError if not finite."""
    from scipy.io import wavfile

    w = np.asarray(wave, dtype=np.float32)
    if w.ndim == 1:
        w = w[None]
    if not np.isfinite(w).all():
        raise ValueError(f"refusing to write {path}: the waveform contains NaN or inf")
    out = Path(path)
    with atomic_path(out, suffix=".wav") as tmp:
        wavfile.write(tmp, sample_rate, np.ascontiguousarray(w.T))
    return out


def dry_test_signal(sample_rate: int = SAMPLE_RATE, seconds: float = 2.0) -> np.ndarray:
    """A short dry signal made here (no recording shipped): a click train, a logarithmic
    sine sweep from 100 Hz to 7 kHz and a decaying harmonic tone, separated by silence, so that
    an auralization lets one hear the decay, the colouring and the early echoes."""
    n = int(round(seconds * sample_rate))
    t = np.arange(n) / sample_rate
    x = np.zeros(n)
    for k in range(4):  # clicks: 2 ms Hann bursts, 0.12 s apart
        at = int((0.02 + 0.12 * k) * sample_rate)
        w = np.hanning(int(0.002 * sample_rate))
        x[at: at + len(w)] += w * (1.0 if k % 2 == 0 else -1.0)
    s0, s1 = int(0.55 * sample_rate), int(1.25 * sample_rate)  # sweep 0.7 s
    ts = t[: s1 - s0]
    f0, f1, dur = 100.0, 7000.0, ts[-1] + 1.0 / sample_rate
    k = np.log(f1 / f0)
    sweep = np.sin(2 * np.pi * f0 * dur / k * (np.exp(ts / dur * k) - 1.0))
    x[s0:s1] += 0.5 * sweep * np.hanning(len(ts)) ** 0.25
    n0 = int(1.4 * sample_rate)  # a 220 Hz tone with 6 harmonics, 0.4 s decay
    tt = t[: n - n0]
    tone = sum(np.sin(2 * np.pi * 220.0 * h * tt) / h for h in range(1, 7))
    x[n0:] += 0.4 * tone * np.exp(-tt / 0.12) * np.minimum(1.0, tt / 0.005)
    return (x / np.max(np.abs(x)) * PEAK).astype(np.float32)
