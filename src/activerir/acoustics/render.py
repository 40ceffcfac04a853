"""One-off renders for the command line: a single binaural RIR written to a WAV file."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from activerir.io import atomic_path
from activerir.scenes.scene import Scene


def check_navigable_point(scene: Scene, xy: np.ndarray, what: str,
                          ear_height: float = 1.5) -> None:
    """ValueError naming the point unless it is finite, above a floor inside the scene, and
    not inside a solid object at ``ear_height`` (a 2 m cabinet has the floor under it and
    its top above it, so the floor test alone let it through; issue 12)."""
    from activerir.scenes.navgrid import _floor_hits
    from activerir.scenes.solids import enclosing_faces, solid_name

    p = np.asarray(xy, dtype=np.float64)
    if not np.isfinite(p).all():
        raise ValueError(f"{what} {tuple(p.tolist())} is not finite")
    lo, hi = scene.bounds[0, :2], scene.bounds[1, :2]
    if ((p < lo) | (p > hi)).any():
        raise ValueError(f"{what} {tuple(p.round(3).tolist())} is outside the scene bounds "
                         f"{tuple(lo.round(2).tolist())}..{tuple(hi.round(2).tolist())}")
    face = int(enclosing_faces(scene, np.r_[p, ear_height][None])[0])
    if face >= 0:
        raise ValueError(f"{what} {tuple(p.round(3).tolist())} is inside "
                         f"{solid_name(scene, face)} at ear height {ear_height} m; move it into "
                         f"free space")
    ok, _ = _floor_hits(scene, p[None], 1.5, 0.0)
    if not ok[0]:
        raise ValueError(f"{what} {tuple(p.round(3).tolist())} is not above a floor in free space "
                         f"(inside furniture or outside the rooms?)")


def render_rir_wav(scene: Scene, source: tuple[float, ...], receiver: tuple[float, ...],
                   out: str | Path, rays: int, seconds: float = 1.0) -> Path:
    """Render the RIR from ``source`` (x, y) to ``receiver`` (x, y, theta in degrees) with
    ``rays`` indirect rays (a dataset profile's ``indirect_rays``, read off it by the caller)."""
    from scipy.io import wavfile

    from activerir.acoustics.engine import AcousticSimulator, EngineConfig
    from activerir.acoustics.spectrogram import SAMPLE_RATE

    src = np.asarray(source, dtype=np.float64)
    rcv = np.asarray(receiver, dtype=np.float64)
    if src.shape != (2,) or rcv.shape != (3,):
        raise ValueError(f"source must be (x, y) and receiver (x, y, theta_deg), got "
                         f"{tuple(src.tolist())} and {tuple(rcv.tolist())}")
    if not np.isfinite(rcv[2]):
        raise ValueError(f"receiver {tuple(rcv.tolist())}: heading {rcv[2]} is not a finite "
                         f"angle in degrees")
    if not (np.isfinite(seconds) and seconds > 0):
        raise ValueError(f"seconds must be a positive duration, got {seconds}")
    from activerir.scenes.scans.openness import check_closed

    check_closed(scene)  # before the point checks: an open scan's floor has nothing above it
    cfg = EngineConfig(indirect_rays=rays,
                       length=int(round(seconds * SAMPLE_RATE)))
    check_navigable_point(scene, src, "source", cfg.ear_height)
    check_navigable_point(scene, rcv[:2], "receiver", cfg.ear_height)
    with AcousticSimulator(scene, cfg) as sim:
        wave = sim.render(src[None], np.array([[rcv[0], rcv[1], np.deg2rad(rcv[2])]]))[0]
    out = Path(out)
    with atomic_path(out, suffix=".wav") as tmp:
        wavfile.write(tmp, SAMPLE_RATE, np.ascontiguousarray(wave.T.astype(np.float32)))
    return out
