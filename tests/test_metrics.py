"""Room-acoustic parameters on synthetic impulse responses whose true values are known."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from scipy.signal import butter, sosfiltfilt

from activerir.acoustics import metrics as M
from activerir.acoustics.spectrogram import PROFILES, stft_mag

FS = 16_000


def decaying_noise(rt60: float, seconds: float = 1.0, n: int = 1, seed: int = 0) -> np.ndarray:
    """(n, L) white noise whose energy falls 60 dB in ``rt60`` seconds."""
    t = np.arange(int(seconds * FS)) / FS
    rng = np.random.default_rng(seed)
    return rng.standard_normal((n, len(t))) * 10.0 ** (-3.0 * t / rt60)


@pytest.mark.parametrize("true_rt60", [0.3, 0.8])
@pytest.mark.parametrize("decay_db", [20.0, 30.0])
def test_rt60_of_exponential_decay_within_10_percent(true_rt60: float, decay_db: float) -> None:
    h = decaying_noise(true_rt60, n=4, seed=int(true_rt60 * 10))
    measured = M.rt60(h, FS, decay_db=decay_db)
    assert measured.shape == (4,)
    np.testing.assert_allclose(measured, true_rt60, rtol=0.10)


def test_rt60_in_a_band_sees_that_bands_decay() -> None:
    """Low frequencies decaying in 0.8 s, high ones in 0.25 s: each band reports its own."""
    low = sosfiltfilt(butter(6, 1000, fs=FS, output="sos"), decaying_noise(0.8, seed=1)[0])
    high = sosfiltfilt(butter(6, 3000, btype="high", fs=FS, output="sos"),
                       decaying_noise(0.25, seed=2)[0])
    h = low + high
    assert M.rt60(h, FS, band=(300, 700)) == pytest.approx(0.8, rel=0.15)
    assert M.rt60(h, FS, band=(4000, 7000)) == pytest.approx(0.25, rel=0.15)
    with pytest.raises(ValueError, match="Nyquist"):
        M.rt60(h, FS, band=(1000, 9000))


def test_edt_follows_the_early_decay_rt60_the_late_one() -> None:
    h = decaying_noise(0.6, seed=3)[0]
    assert M.edt(h, FS) == pytest.approx(0.6, rel=0.15)  # one slope: EDT = RT60
    # Double slope: a loud part decaying in 0.15 s over a quiet one decaying in 1 s. The first
    # 10 dB follow the fast part, the -5 to -35 dB range mostly the slow one.
    double = 10.0 * decaying_noise(0.15, seed=4)[0] + decaying_noise(1.0, seed=5)[0]
    early = float(M.edt(double, FS))
    assert 0.1 < early < 0.3
    assert M.rt60(double, FS, decay_db=30) > 2 * early


def test_drr_of_pure_impulse_is_high_and_matches_energy_split() -> None:
    impulse = np.zeros(4000)
    impulse[200] = 1.0
    assert M.drr(impulse, FS) >= 99.0
    # Impulse (energy 1) plus a tail starting after the 3 ms direct window, of energy 0.1.
    h = impulse.copy()
    tail_start = 200 + int(0.003 * FS) + 1
    rng = np.random.default_rng(0)
    tail = rng.standard_normal(2000) * 0.01
    tail *= np.sqrt(0.1 / (tail**2).sum())
    h[tail_start:tail_start + 2000] = tail
    assert M.drr(h, FS) == pytest.approx(10.0, abs=1e-6)
    louder_tail = impulse.copy()
    louder_tail[tail_start:tail_start + 2000] = 3 * tail
    assert M.drr(louder_tail, FS) < M.drr(h, FS)


def test_c50_splits_at_50_ms_after_the_peak() -> None:
    h = np.zeros(FS)
    peak = 160
    h[peak] = 1.0
    h[peak + int(0.050 * FS) + 1] = 0.5  # just after the early window
    h[peak + 100] = 0.5  # inside it
    expected = 10 * np.log10((1.0 + 0.25) / 0.25)
    assert M.c50(h, FS) == pytest.approx(expected, abs=1e-6)


def test_unmeasurable_inputs_give_nan() -> None:
    silent = np.zeros((2, 4000))
    for fn in (M.rt60, M.edt, M.drr, M.c50):
        assert np.isnan(fn(silent, FS)).all(), fn.__name__
    impulse = np.zeros(4000)
    impulse[10] = 1.0
    assert np.isnan(M.rt60(impulse, FS))  # no decay to fit
    assert np.isnan(M.edt(impulse, FS))
    # The curve must reach -(5 + decay_db) dB: a 0.1 s crop of a 2 s decay does not.
    assert np.isnan(M.rt60(decaying_noise(2.0, seconds=0.1)[0], FS))


def test_errors_are_per_item_absolute_and_per_ear() -> None:
    short = decaying_noise(0.3, n=2, seed=5)
    long = decaying_noise(0.8, n=2, seed=6)
    pred = np.stack([short, long])  # (N=2, ears=2, L)
    gt = np.stack([long, long])
    err = M.rt60_error(pred, gt, FS)
    assert err.shape == (2,)
    assert err[0] == pytest.approx(0.5, abs=0.08)
    assert err[1] == pytest.approx(0.0, abs=1e-12)
    for fn in (M.drr_error, M.c50_error, M.edt_error):
        assert fn(gt, gt, FS) == pytest.approx(np.zeros(2), abs=1e-12)
        assert fn(pred, gt, FS)[0] > 0.0
    # Swapped ears are an error even though the ear-averaged DRR is unchanged.
    impulse = np.zeros(4000)
    impulse[100] = 1.0
    binaural = np.stack([impulse + 0.01 * short[0, :4000], impulse + 0.1 * short[0, :4000]])
    d = M.drr(binaural, FS)
    swapped = M.drr_error(binaural[None, ::-1], binaural[None], FS)
    assert swapped[0] == pytest.approx(abs(d[0] - d[1]), rel=1e-9)
    assert swapped[0] > 5.0
    with pytest.raises(ValueError, match="same"):
        M.rt60_error(pred, gt[:1], FS)


@pytest.mark.parametrize("profile", ["cpu", "paper"])
def test_waveform_from_magnitude_inverts_with_ground_truth_phase(profile: str) -> None:
    p = PROFILES[profile]
    gt = decaying_noise(0.4, seconds=p.raw_length / FS, n=6, seed=7).reshape(3, 2, -1)
    gt = gt.astype(np.float32)
    mag = stft_mag(gt, profile)
    back = M.waveform_from_magnitude(mag, gt, profile)
    assert back.shape == (3, 2, p.length) and back.dtype == np.float32
    np.testing.assert_allclose(back, M.cut_to_profile(gt, profile), atol=1e-5)
    # Scaling the magnitude scales the waveform (the phase is the ground truth's).
    doubled = M.waveform_from_magnitude(2 * mag, torch.as_tensor(gt), profile)
    np.testing.assert_allclose(doubled, 2 * back, atol=1e-5)
    # A magnitude that is not the ground truth's gives a different waveform, same metrics API.
    other = M.waveform_from_magnitude(stft_mag(gt[::-1].copy(), profile), gt, profile)
    assert np.abs(other - back).mean() > 1e-3
    with pytest.raises(ValueError, match="expected"):
        M.waveform_from_magnitude(mag[..., :-1], gt, profile)


def test_direct_peak_is_the_first_arrival_not_a_louder_later_spike() -> None:
    """Regression: with 500 rays the engine's early reflections are Monte-Carlo spikes, and
    one several metres later can be twice the direct sound of a far source; taking argmax
    as the direct sound put DRR's window on the spike (DRR then rose with distance)."""
    h = np.zeros(4000)
    h[300:304] = [0.02, 0.3, 0.5, 0.1]  # the direct sound, with a little pre-ringing
    h[700] = 1.0  # a later spike, twice as large
    h[701:3000] = 0.01 * np.random.default_rng(0).standard_normal(2299)
    assert M.direct_peak(h, FS) == 302
    direct_energy = (h[: 302 + 49] ** 2).sum()
    assert M.drr(h, FS) == pytest.approx(10 * np.log10(direct_energy / (h[351:] ** 2).sum()))
