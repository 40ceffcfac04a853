"""The audio-visual reward's components (ActiveRIR, Sec. IV-A.2) as pure array functions.

r^V = (V_t - V_{t-1}) / V_{t-1} (area coverage), r^N = 1 / sqrt(n(m_t)) (novelty),
r^A = L_{t-1} - L_t (acoustic prediction improvement, on a sampling step). The weights and
the error scale live in :class:`~activerir.env.config.RewardConfig`.
"""

from __future__ import annotations

import numpy as np


def coverage_reward(area_prev: np.ndarray, area_new: np.ndarray,
                    floor: float) -> np.ndarray:
    """Relative increase of the explored area, (V_t - V_{t-1}) / max(V_{t-1}, floor).

    ``floor`` (one map cell's area) keeps the ratio finite when the first view saw nothing
    (e.g. facing open space beyond the depth range).
    """
    prev = np.maximum(np.asarray(area_prev, np.float64), floor)
    return (np.asarray(area_new, np.float64) - np.asarray(area_prev, np.float64)) / prev


def novelty_reward(visits: np.ndarray) -> np.ndarray:
    """1 / sqrt(n) of visit counts n >= 1 (the count after the current visit)."""
    n = np.asarray(visits, np.float64)
    if (n < 1).any():
        raise ValueError(f"visit counts must be >= 1 after a visit, got {n.min()}")
    return 1.0 / np.sqrt(n)


def query_errors(pred_mag: np.ndarray, gt_mag: np.ndarray) -> np.ndarray:
    """(K,) float64 STFT L1 per query: mean |pred - gt| over (ear, freq, frame).

    The same metric as :func:`activerir.acoustics.spectrogram.stft_l1`, in numpy.
    """
    if pred_mag.shape != gt_mag.shape:
        raise ValueError(f"prediction shape {pred_mag.shape} does not match the targets' "
                         f"{gt_mag.shape}; the model must return one (2, F, T) per query")
    return np.abs(pred_mag - gt_mag, dtype=np.float32).mean(axis=(-3, -2, -1), dtype=np.float64)


def empty_context_errors(gt_mag: np.ndarray) -> np.ndarray:
    """L_0 per query: the error of predicting all-zero spectrograms, i.e. the mean magnitude."""
    return np.abs(gt_mag).mean(axis=(-3, -2, -1), dtype=np.float64)


def nearest_query(xy: np.ndarray, theta: float, rcv: np.ndarray) -> int:
    """Index of the query whose receiver (K, 3) is nearest to (xy, theta): by distance, then
    by heading difference, then by index (the local acoustic reward's query)."""
    d = np.round(np.linalg.norm(rcv[:, :2] - np.asarray(xy)[None], axis=1), 6)
    dth = np.round(np.abs(np.angle(np.exp(1j * (rcv[:, 2] - theta)))), 6)
    return int(np.lexsort((np.arange(len(rcv)), dth, d))[0])


def acoustic_reward(err_prev: np.ndarray, err_new: np.ndarray, scope: str,
                    local_query: int | None = None) -> float:
    """L_{t-1} - L_t over per-query errors (K,): their means (global) or at one query (local)."""
    if scope == "global":
        return float(err_prev.mean() - err_new.mean())
    if scope == "local":
        if local_query is None:
            raise ValueError("the local acoustic reward needs the query nearest to the agent")
        return float(err_prev[local_query] - err_new[local_query])
    raise ValueError(f"acoustic reward scope {scope!r}: expected 'global' or 'local'")
