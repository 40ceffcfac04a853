"""``activerir acoustic-map``: a room-acoustic parameter over the navigation graph, for a source.

For one source, the receiver is put at every node of the scene's graph (at one heading) and a
parameter of the predicted RIR is drawn there: ``energy`` (dB, total energy of the magnitude
spectrogram, both ears), ``rt60`` (s), ``c50`` or ``drr`` (dB; these three from the
Griffin-Lim waveforms, mean of the ears). Where the scene can be rendered, the engine's map
(the same parameter of engine renders, averaged over ``renders`` independent ones) and the
error map sit beside it, with the Pearson correlation of the two over the nodes. The
context's samples are overlaid.
"""

from __future__ import annotations

import contextlib
import warnings
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from activerir.product.room import RoomAcoustics

METRICS = ("energy", "rt60", "c50", "drr")
UNITS = {"energy": "dB", "rt60": "s", "c50": "dB", "drr": "dB"}


def check_metric(metric: str) -> str:
    if metric not in METRICS:
        raise ValueError(f"--metric {metric!r}: expected one of {', '.join(METRICS)}")
    return metric


def energy_db(mag: np.ndarray) -> np.ndarray:
    """(K, 2, F, T) linear magnitudes -> (K,) total energy in dB (sum of squares)."""
    e = (np.asarray(mag, np.float64) ** 2).sum(axis=(1, 2, 3))
    return 10.0 * np.log10(np.maximum(e, 1e-30))


def wave_metric(metric: str, wave: np.ndarray) -> np.ndarray:
    """(K, 2, L) waveforms -> (K,) ``rt60``, ``c50`` or ``drr``, mean of the ears (nan where
    neither ear can be measured)."""
    from activerir.acoustics import metrics

    fn = {"rt60": metrics.rt60, "c50": metrics.c50, "drr": metrics.drr}[metric]
    vals = fn(wave)  # (K, 2)
    with np.errstate(all="ignore"), _quiet():
        return np.nanmean(vals, axis=-1)


@contextlib.contextmanager
def _quiet() -> Iterator[None]:
    """No "mean of empty slice" warnings: a node where no ear is measurable is nan."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        yield


def pearson(a: np.ndarray, b: np.ndarray) -> float:
    """Pearson r of two maps over the nodes where both are finite (nan if < 3 such nodes)."""
    ok = np.isfinite(a) & np.isfinite(b)
    if ok.sum() < 3 or np.std(a[ok]) == 0 or np.std(b[ok]) == 0:
        return float("nan")
    return float(np.corrcoef(a[ok], b[ok])[0, 1])


@dataclass(frozen=True)
class AcousticMap:
    """One map: the receiver nodes (Nn, 2) at ``heading`` (radians), the source, the predicted
    values (Nn,), the engine's (or None) and their Pearson r."""

    metric: str
    source: np.ndarray
    heading: float
    nodes: np.ndarray
    predicted: np.ndarray
    engine: np.ndarray | None
    pearson_r: float | None

    def summary(self) -> dict[str, Any]:
        out: dict[str, Any] = {"metric": self.metric, "unit": UNITS[self.metric],
                               "source": self.source.tolist(),
                               "heading_deg": float(np.rad2deg(self.heading)),
                               "nodes": len(self.nodes), "pearson_r": self.pearson_r}
        if self.engine is not None:
            err = np.abs(self.predicted - self.engine)
            out["mean_abs_error"] = float(np.nanmean(err))
            out["max_abs_error"] = float(np.nanmax(err))
        return out


def compute_map(room: RoomAcoustics, source: Any, metric: str = "energy",
                heading_deg: float = 0.0, engine: bool = True, renders: int = 2
                ) -> AcousticMap:
    """The predicted (and, with ``engine``, the engine's) map of ``metric`` for ``source``."""
    check_metric(metric)
    src = np.asarray(source, dtype=np.float64).ravel()
    if src.shape != (2,) or not np.isfinite(src).all():
        raise ValueError(f"--source must be two finite numbers X,Y, got {src.tolist()}")
    if not np.isfinite(heading_deg):
        raise ValueError(f"--heading {heading_deg} is not a finite angle in degrees")
    theta = float(np.deg2rad(heading_deg))
    nodes = room.nodes
    srcs = np.repeat(src[None], len(nodes), axis=0)
    rcvs = np.column_stack([nodes, np.full(len(nodes), theta)])
    from activerir.acoustics.render import check_navigable_point

    check_navigable_point(room.scene, src, "source")  # the nodes are navigable by construction
    pred = room.predict(srcs, rcvs, waveforms=metric != "energy", check=False)
    values = (energy_db(pred.magnitude) if metric == "energy"
              else wave_metric(metric, pred.waveform))  # type: ignore[arg-type]
    truth = None
    if engine:
        truth = engine_map(room, srcs, rcvs, metric, renders)
    r = pearson(values, truth) if truth is not None else None
    return AcousticMap(metric, src, theta, nodes, values, truth, r)


def every_source_r(room: RoomAcoustics, metric: str = "energy", heading_deg: float = 0.0,
                   renders: int = 2) -> dict[str, Any]:
    """Pearson r of the predicted against the engine's map with each navigation node in turn
    as the source: how well the context's model holds over the whole scene, not one source."""
    from tqdm import tqdm

    nodes = tqdm(room.nodes, desc="every source", unit="map", disable=None)  # off if no tty
    rs = np.array([compute_map(room, node, metric, heading_deg, True, renders).pearson_r
                   for node in nodes], dtype=np.float64)
    ok = rs[np.isfinite(rs)]
    stats = ({"median": float(np.median(ok)), "mean": float(ok.mean()), "min": float(ok.min()),
              "share_r_ge_0.8": float(np.mean(ok >= 0.8))} if ok.size else {})
    return {"sources": len(rs), "scored": int(ok.size), **stats,
            "r": [float(r) if np.isfinite(r) else None for r in rs]}


def engine_map(room: RoomAcoustics, srcs: np.ndarray, rcvs: np.ndarray, metric: str,
               renders: int) -> np.ndarray:
    """The engine's value of ``metric`` at each query: energy of the mean magnitude of
    ``renders`` renders, or the mean of the waveform parameter over them."""
    from activerir.acoustics.engine import AcousticSimulator, EngineConfig
    from activerir.acoustics.metrics import cut_to_profile
    from activerir.acoustics.spectrogram import get_profile, stft_mag
    from activerir.data.profiles import get_data_profile

    if renders < 1:
        raise ValueError(f"--renders {renders}: expected at least 1 engine render")
    prof = get_data_profile(room.meta["dataset_profile"])
    spec = get_profile(room.spec_profile)
    sim = AcousticSimulator(room.scene, EngineConfig(indirect_rays=prof.indirect_rays,
                                                     length=spec.raw_length))
    try:
        waves = [sim.render(srcs, rcvs) for _ in range(renders)]
    finally:
        sim.close()
    if metric == "energy":
        mags = np.mean([stft_mag(w, spec).numpy() for w in waves], axis=0)
        return energy_db(mags)
    vals = [wave_metric(metric, cut_to_profile(w, spec)) for w in waves]
    with np.errstate(all="ignore"), _quiet():
        return np.nanmean(vals, axis=0)


def plot_map(room: RoomAcoustics, amap: AcousticMap, out: str | Path) -> Path:
    """The map(s) as a PNG: predicted, engine and |error| panels, graph edges, the source and
    the context's samples (arrows: their headings)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from activerir.io import save_figure_atomic

    panels = [("predicted", amap.predicted)]
    if amap.engine is not None:
        panels += [("engine", amap.engine), ("|error|", np.abs(amap.predicted - amap.engine))]
    fig, axes = plt.subplots(1, len(panels), figsize=(4.6 * len(panels), 4.4), squeeze=False)
    finite = np.concatenate([p[1][np.isfinite(p[1])] for p in panels[:2]])
    lo, hi = (float(finite.min()), float(finite.max())) if finite.size else (0.0, 1.0)
    unit = UNITS[amap.metric]
    samples = room.context.poses
    for ax, (name, vals) in zip(axes[0], panels, strict=True):
        b = room.meta.get("bounds")
        if b:
            ax.add_patch(plt.Rectangle((b[0], b[1]), b[2] - b[0], b[3] - b[1], fill=False,
                                       color="0.7", lw=0.8))
        err = name == "|error|"
        sc = ax.scatter(amap.nodes[:, 0], amap.nodes[:, 1], c=vals, s=140, marker="s",
                        cmap="magma" if err else "viridis",
                        vmin=None if err else lo, vmax=None if err else hi)
        fig.colorbar(sc, ax=ax, shrink=0.8, label=f"{amap.metric} ({unit})")
        ax.quiver(samples[:, 0], samples[:, 1], np.cos(samples[:, 2]), np.sin(samples[:, 2]),
                  color="tab:red", scale=18, width=0.008, label="samples")
        ax.plot(*amap.source, "*", color="white", mec="black", ms=16, label="source")
        title = f"{name} {amap.metric}"
        if name == "engine" and amap.pearson_r is not None:
            title += f" (Pearson r {amap.pearson_r:.2f})"
        ax.set_title(title, fontsize=9)
        ax.set_aspect("equal")
        ax.legend(loc="lower right", fontsize=7, framealpha=0.8)
    fig.suptitle(f"{room.meta['scene']['name']}: {len(samples)} samples by "
                 f"{room.meta['agent']}, receivers at {np.rad2deg(amap.heading):.0f} deg",
                 fontsize=10)
    fig.tight_layout()
    return save_figure_atomic(fig, out)
