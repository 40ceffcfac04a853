"""Room-acoustic parameters of impulse responses and the errors renderers are judged by.

FS-RIR (and the ActiveRIR paper after it) report, besides the STFT L1, the error of a
predicted RIR's reverberation time, direct-to-reverberant ratio and clarity against the
ground truth; a predicted magnitude spectrogram gets the ground-truth phase to become a
waveform (:func:`waveform_from_magnitude`). Definitions used here:

- Every parameter is measured per channel: ``wave`` (..., L) gives (...). The ``*_error``
  functions take binaural (N, 2, L) (or mono (N, L)) arrays and return, per item, the absolute
  error of each ear averaged over the two ears (so swapped ears count as an error).
- The direct-path peak (:func:`direct_peak`): the largest sample within 1 ms after the first
  sample reaching -20 dB of the maximum. Not the maximum itself: the engine's Monte-Carlo
  early reflections are spiky, and with 500 rays a spike several metres later is sometimes
  twice the direct sound of a far source.
- RT60 (s): pyroomacoustics' Schroeder-integration fit, by default over the -5 to -25 dB
  range of the energy decay curve (T20) extrapolated to 60 dB, optionally in a frequency band.
- EDT (s): the Schroeder curve from the direct-path peak, least-squares line from 0 to -10 dB,
  times 6.
- DRR (dB): energy in [0, peak + 3 ms] over the energy after it. Nothing precedes the direct
  sound in a simulated RIR except the HRTF filter's pre-ringing, so the window starts at 0.
- C50 (dB): energy in [0, peak + 50 ms] over the energy after it (ISO 3382 counts from the
  direct sound's arrival).
- A parameter that cannot be measured (silence, no decay to fit, a non-decaying curve) is nan;
  the energy ratios are bounded at +-100 dB (an ideal impulse has no reverberant energy).
"""

from __future__ import annotations

import warnings
from collections.abc import Callable

import numpy as np
import torch

from activerir.acoustics.spectrogram import SAMPLE_RATE, SpecProfile, fit_length, get_profile

#: Direct-sound window after the peak (FS-RIR's DRR uses 3 ms).
DIRECT_MS = 3.0
#: Early window of the clarity index C50.
CLARITY_MS = 50.0
#: The direct sound is looked for from the first sample this far below the maximum (dB) ...
_ONSET_DB = -20.0
#: ... over this window (ms).
_PEAK_SEARCH_MS = 1.0
#: RT60 is unmeasurable when its fit range ends in this last fraction of the response.
_CROP_TAIL = 0.1
#: Energy ratios are computed with this floor relative to the total (bounds them at +-100 dB).
_RATIO_FLOOR = 1e-10


# ---------------------------------------------------------------------------- helpers
def _as_2d(wave: np.ndarray | torch.Tensor) -> tuple[np.ndarray, tuple[int, ...]]:
    """(..., L) -> (M, L) float64 and the leading shape."""
    if isinstance(wave, torch.Tensor):
        wave = wave.detach().cpu().numpy()
    arr = np.asarray(wave, dtype=np.float64)
    if arr.ndim == 0:
        raise ValueError("expected a waveform (..., L), got a scalar")
    return arr.reshape(-1, arr.shape[-1]), arr.shape[:-1]


def _per_channel(fn: Callable[[np.ndarray], float], wave: np.ndarray | torch.Tensor) -> np.ndarray:
    flat, lead = _as_2d(wave)
    return np.array([fn(h) for h in flat], dtype=np.float64).reshape(lead)


def schroeder_db(h: np.ndarray) -> np.ndarray:
    """Energy decay curve of one channel (L,): remaining energy from each sample on, in dB
    relative to the total (0 dB at the start, -inf after the last non-zero sample)."""
    energy = np.cumsum((np.asarray(h, dtype=np.float64) ** 2)[::-1])[::-1]
    with np.errstate(divide="ignore"):
        return 10.0 * np.log10(energy / energy[0]) if energy[0] > 0 else np.full(len(h), np.nan)


def direct_peak(h: np.ndarray, sample_rate: float = SAMPLE_RATE) -> int:
    """Index of the direct-path peak of one channel (see the module docstring); 0 if silent."""
    mag = np.abs(np.asarray(h, dtype=np.float64))
    top = mag.max() if len(mag) else 0.0
    if not np.isfinite(top) or top <= 0:
        return 0
    onset = int(np.argmax(mag >= top * 10.0 ** (_ONSET_DB / 20.0)))
    stop = onset + int(round(_PEAK_SEARCH_MS * 1e-3 * sample_rate)) + 1
    return onset + int(np.argmax(mag[onset:stop]))


def _energy_ratio_db(h: np.ndarray, split: int) -> float:
    energy = h**2
    total = float(energy.sum())
    if not np.isfinite(total) or total <= 0:
        return float("nan")
    floor = _RATIO_FLOOR * total
    early = float(energy[:split].sum())
    return 10.0 * np.log10((early + floor) / (total - early + floor))


def _bandpass(h: np.ndarray, band: tuple[float, float], sample_rate: float) -> np.ndarray:
    from scipy.signal import butter, sosfiltfilt

    lo, hi = band
    if not 0 < lo < hi < sample_rate / 2:
        raise ValueError(f"band {band} Hz must satisfy 0 < low < high < {sample_rate / 2:g} "
                         f"(the Nyquist frequency)")
    sos = butter(4, [lo, hi], btype="band", fs=sample_rate, output="sos")
    return sosfiltfilt(sos, h)


# ---------------------------------------------------------------------------- parameters
def rt60(wave: np.ndarray | torch.Tensor, sample_rate: float = SAMPLE_RATE, *,
         decay_db: float = 20.0, band: tuple[float, float] | None = None) -> np.ndarray:
    """Reverberation time (s) per channel, (..., L) -> (...), nan where it cannot be measured.

    Uses ``pyroomacoustics.experimental.rt60.measure_rt60``: a line fitted to the Schroeder
    curve from -5 dB down ``decay_db`` dB more, extrapolated to 60 dB. T20 (the default) needs
    the curve to reach -25 dB, which a 0.5 s crop of a long-reverberant room still does; a
    crop shorter than the decay biases it low (the Schroeder curve of a truncated RIR bends
    down). ``band`` (low, high) Hz first band-passes each channel (4th-order Butterworth,
    zero phase), e.g. (354, 2828) for the 500 Hz to 2 kHz octaves.
    """
    from pyroomacoustics.experimental.rt60 import measure_rt60

    def one(h: np.ndarray) -> float:
        if band is not None:
            h = _bandpass(h, band, sample_rate)
        curve = schroeder_db(h)
        # pyroomacoustics silently fits a shorter range when the curve does not reach the
        # requested one; and every Schroeder curve plunges to -inf at the end of a cropped
        # response. A range ending in that last stretch is a crop artefact: unmeasurable.
        if not np.isfinite(curve[0]):
            return float("nan")
        reached = np.flatnonzero(curve < -(5.0 + decay_db))
        last = np.flatnonzero(np.isfinite(curve))[-1]
        if len(reached) == 0 or reached[0] > (1.0 - _CROP_TAIL) * last:
            return float("nan")
        with warnings.catch_warnings(), np.errstate(all="ignore"):
            warnings.simplefilter("ignore")
            try:
                value = float(measure_rt60(h, fs=sample_rate, decay_db=decay_db))
            except (ValueError, np.linalg.LinAlgError, FloatingPointError):
                return float("nan")
        return value if np.isfinite(value) and value > 0 else float("nan")

    return _per_channel(one, wave)


def edt(wave: np.ndarray | torch.Tensor, sample_rate: float = SAMPLE_RATE) -> np.ndarray:
    """Early decay time (s) per channel: 6 x the time the Schroeder curve, taken from the
    direct-path peak, needs to fall 10 dB (least-squares line over 0 to -10 dB)."""

    def one(h: np.ndarray) -> float:
        if not np.isfinite(h).all() or not h.any():
            return float("nan")
        curve = schroeder_db(h[direct_peak(h, sample_rate):])
        below = np.flatnonzero(curve < -10.0)
        if len(below) == 0:
            return float("nan")
        end = int(below[0])
        if end < 3:  # too few points for a line: use the interpolated crossing time
            if end == 0 or not np.isfinite(curve[end]):  # nothing after the peak decays
                return float("nan")
            frac = (-10.0 - curve[end - 1]) / (curve[end] - curve[end - 1])
            return float(6.0 * (end - 1 + frac) / sample_rate)
        t = np.arange(end + 1) / sample_rate
        slope = np.polyfit(t, curve[: end + 1], 1)[0]
        return float(-60.0 / slope) if slope < 0 else float("nan")

    return _per_channel(one, wave)


def drr(wave: np.ndarray | torch.Tensor, sample_rate: float = SAMPLE_RATE, *,
        direct_ms: float = DIRECT_MS) -> np.ndarray:
    """Direct-to-reverberant ratio (dB) per channel: energy in [0, peak + direct_ms] over
    the energy after it (see the module docstring)."""
    after = int(round(direct_ms * 1e-3 * sample_rate))

    def one(h: np.ndarray) -> float:
        return _energy_ratio_db(h, direct_peak(h, sample_rate) + after + 1)

    return _per_channel(one, wave)


def c50(wave: np.ndarray | torch.Tensor, sample_rate: float = SAMPLE_RATE) -> np.ndarray:
    """Clarity C50 (dB) per channel: energy in [0, peak + 50 ms] over the energy after it."""
    after = int(round(CLARITY_MS * 1e-3 * sample_rate))

    def one(h: np.ndarray) -> float:
        return _energy_ratio_db(h, direct_peak(h, sample_rate) + after + 1)

    return _per_channel(one, wave)


# ---------------------------------------------------------------------------- errors
def _error(metric: Callable[..., np.ndarray], pred: np.ndarray | torch.Tensor,
           gt: np.ndarray | torch.Tensor, **kwargs: object) -> np.ndarray:
    p, g = metric(pred, **kwargs), metric(gt, **kwargs)
    if p.shape != g.shape:
        raise ValueError(f"predicted waveforms give shape {p.shape} but ground truth {g.shape}; "
                         f"pass arrays of the same (N, 2, L) layout")
    err = np.abs(p - g)
    # (N, 2) binaural -> mean over the ears; (N,) mono stays.
    return err.mean(axis=-1) if err.ndim >= 2 else err


def rt60_error(pred: np.ndarray | torch.Tensor, gt: np.ndarray | torch.Tensor,
               sample_rate: float = SAMPLE_RATE, **kwargs: object) -> np.ndarray:
    """Per-item absolute RT60 error (s), averaged over the ears; kwargs go to :func:`rt60`."""
    return _error(rt60, pred, gt, sample_rate=sample_rate, **kwargs)


def edt_error(pred: np.ndarray | torch.Tensor, gt: np.ndarray | torch.Tensor,
              sample_rate: float = SAMPLE_RATE) -> np.ndarray:
    """Per-item absolute EDT error (s), averaged over the ears."""
    return _error(edt, pred, gt, sample_rate=sample_rate)


def drr_error(pred: np.ndarray | torch.Tensor, gt: np.ndarray | torch.Tensor,
              sample_rate: float = SAMPLE_RATE, **kwargs: object) -> np.ndarray:
    """Per-item absolute DRR error (dB), averaged over the ears; kwargs go to :func:`drr`."""
    return _error(drr, pred, gt, sample_rate=sample_rate, **kwargs)


def c50_error(pred: np.ndarray | torch.Tensor, gt: np.ndarray | torch.Tensor,
              sample_rate: float = SAMPLE_RATE) -> np.ndarray:
    """Per-item absolute C50 error (dB), averaged over the ears."""
    return _error(c50, pred, gt, sample_rate=sample_rate)


# ---------------------------------------------------------------------------- waveforms
def cut_to_profile(wave: np.ndarray | torch.Tensor, profile: str | SpecProfile) -> np.ndarray:
    """The part of a stored waveform a profile's spectrogram sees: ``drop`` samples removed,
    then crop/pad to ``length``. Compare :func:`waveform_from_magnitude` output with this."""
    p = get_profile(profile)
    arr = wave.detach().cpu().numpy() if isinstance(wave, torch.Tensor) else np.asarray(wave)
    return fit_length(arr[..., p.drop:], p.length).astype(np.float32)


def waveform_from_magnitude(pred_mag: np.ndarray | torch.Tensor,
                            gt_wave: np.ndarray | torch.Tensor,
                            profile: str | SpecProfile = "cpu") -> np.ndarray:
    """A waveform from a predicted linear-magnitude spectrogram and the ground truth's phase.

    Renderers predict magnitudes only; as in FS-RIR, the waveform metrics use the phase of the
    ground-truth RIR: the ground truth is cut to the profile (:func:`cut_to_profile`), its STFT
    is taken with the profile's parameters (n_fft, hop, Hann window of ``win``, centred), its
    magnitude is replaced by ``pred_mag`` and ``torch.istft`` inverts it. Feeding the ground
    truth's own magnitude gives the cut ground truth back (up to float error).

    Args:
        pred_mag: (..., F, T) predicted linear magnitude, the profile's shape.
        gt_wave: (..., L) ground-truth waveform as stored (``profile.raw_length`` samples, or
            any length: it is cut like :func:`~activerir.acoustics.spectrogram.stft_mag` does).
        profile: the spectrogram profile the magnitudes were made with.

    Returns:
        (..., profile.length) float32 waveforms, aligned with ``cut_to_profile(gt_wave)``.
    """
    p = get_profile(profile)
    mag = torch.as_tensor(pred_mag, dtype=torch.float32).detach().cpu()
    gt = torch.as_tensor(cut_to_profile(gt_wave, p))
    if tuple(mag.shape[-2:]) != (p.n_freq, p.n_frames) or mag.shape[:-2] != gt.shape[:-1]:
        raise ValueError(f"pred_mag has shape {tuple(mag.shape)}; expected "
                         f"{tuple(gt.shape[:-1]) + (p.n_freq, p.n_frames)} for profile "
                         f"{p.name} and ground truth of shape {tuple(gt.shape)}")
    lead = gt.shape[:-1]
    window = torch.hann_window(p.win, periodic=True, dtype=torch.float32)  # as stft_mag
    spec = torch.stft(gt.reshape(-1, p.length), n_fft=p.n_fft, hop_length=p.hop,
                      win_length=p.win, window=window, center=True, pad_mode="constant",
                      return_complex=True)
    phase = torch.exp(1j * torch.angle(spec))
    combined = mag.reshape(-1, p.n_freq, p.n_frames) * phase
    wave = torch.istft(combined, n_fft=p.n_fft, hop_length=p.hop, win_length=p.win,
                       window=window, center=True, length=p.length)
    return wave.reshape(*lead, p.length).numpy().astype(np.float32)
