"""The acoustic model an exploration leaves behind, as an object a user queries and listens to.

``activerir.load_context("room.acx")`` returns a :class:`RoomAcoustics`: the saved context with
its renderer loaded. :meth:`RoomAcoustics.predict` gives, for batches of source/receiver
poses, the renderer's binaural magnitude spectrograms and waveforms (phase by Griffin-Lim,
:func:`activerir.acoustics.phase.griffin_lim`); :meth:`RoomAcoustics.render_wav` writes one RIR
as a 2-channel 16 kHz WAV and optionally a dry recording auralized through it.

Every query is checked against the scene the context came from: a source or receiver outside
the scene, or not above a floor in free space (inside furniture), is a ValueError naming it.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from activerir.data.acoustic_model import Queries
from activerir.product.context_file import ExploredContext, RendererInfo, file_digest
from activerir.scenes.scene import Scene


@dataclass(frozen=True)
class Prediction:
    """Predicted RIRs of K queries: ``magnitude`` (K, 2, F, T) linear, ``waveform`` (K, 2, L)
    at 16 kHz (None when not asked for), left ear first."""

    magnitude: np.ndarray
    waveform: np.ndarray | None


def load_context(path: str | Path, renderer: str | None = None) -> RoomAcoustics:
    """A saved exploration (``activerir explore``) ready to query.

    Args:
        path: the ``.acx`` file.
        renderer: the FS-RIR to predict with (``default`` or a ``.pt``); None uses the one the
            context was explored for, which must still be the same file (same digest).

    Raises:
        FileNotFoundError: no such file.
        StaleFileError: another format version, or a corrupt file.
        ValueError: the renderer does not read the context's spectrogram profile, or (with
            ``renderer=None``) the recorded renderer's weights changed since.
    """
    return RoomAcoustics(ExploredContext.load(path), renderer)


class RoomAcoustics:
    """A context and its renderer (see the module docstring).

    Args:
        explored: the loaded context file.
        renderer: as in :func:`load_context`.
        gl_iters: Griffin-Lim iterations for waveforms.
    """

    def __init__(self, explored: ExploredContext, renderer: str | None = None,
                 gl_iters: int = 100) -> None:
        from activerir.models.acoustic import load_renderer

        self.explored = explored
        self.meta = explored.meta
        self.spec_profile = str(self.meta["spec_profile"])
        recorded = explored.renderer
        if renderer is None:
            if not Path(recorded.path).exists() and recorded.spec != "default":
                raise ValueError(f"the context was explored for renderer {recorded.path}, which "
                                 "no longer exists; pass renderer='default' or a .pt")
            info = RendererInfo.resolve(recorded.spec, self.spec_profile)
            if info.digest != recorded.digest:
                raise ValueError(
                    f"the context was explored for renderer {recorded.spec!r} with weights "
                    f"{recorded.digest}, but that renderer is now {info.digest}; pass the "
                    f"renderer explicitly (--renderer {recorded.spec}) to use the new weights, "
                    "or explore again")
        else:
            info = RendererInfo.resolve(renderer, self.spec_profile)
        if recorded.spec_profile != self.spec_profile:
            raise ValueError(f"context file is inconsistent: renderer profile "
                             f"{recorded.spec_profile!r} vs data {self.spec_profile!r}")
        self.renderer = info
        # the checkpoint's own profile must be the context's: ValueError naming both
        self.model = load_renderer(info.path, spec_profile=self.spec_profile)
        self.gl_iters = gl_iters
        self._scene: Scene | None = None

    # ------------------------------------------------------------------ the scene
    @property
    def context(self):  # -> Context
        return self.explored.context

    @property
    def nodes(self) -> np.ndarray:
        """(Nn, 2) the scene's navigation nodes."""
        return self.explored.nodes

    @property
    def scene(self) -> Scene:
        """The scene the context came from, resolved from its reference and checked against
        its digest (a scene file changed since the exploration is a ValueError)."""
        if self._scene is None:
            from activerir.data.profiles import get_data_profile
            from activerir.product.explore import resolve_imported

            ref = self.meta["scene"]
            tiny = get_data_profile(self.meta["dataset_profile"]).tiny_scenes
            # a scan is imported again as it was for the exploration (format, map, closing)
            scene = resolve_imported(ref["ref"], tiny, ref.get("import", {}))
            if scene.digest() != ref["digest"]:
                raise ValueError(f"scene {ref['ref']} has digest {scene.digest()} but the "
                                 f"context was explored in {ref['digest']}: the scene changed; "
                                 "explore it again")
            self._scene = scene
        return self._scene

    def check_queries(self, queries: Queries) -> None:
        """ValueError naming the first source or receiver outside the scene or not in free
        space above its floor."""
        from activerir.acoustics.render import check_navigable_point

        scene = self.scene
        for i in range(len(queries)):
            check_navigable_point(scene, queries.src[i], f"query {i}: source")
            check_navigable_point(scene, queries.rcv[i, :2], f"query {i}: receiver")

    # ------------------------------------------------------------------ predictions
    def predict(self, sources: Any, receivers: Any, *, waveforms: bool = True,
                check: bool = True) -> Prediction:
        """Predicted binaural RIRs for K source/receiver pairs.

        Args:
            sources: (K, 2) source x, y in metres (or one (2,) pair).
            receivers: (K, 3) receiver x, y and heading theta in **radians** (or one (3,)).
            waveforms: also reconstruct waveforms (Griffin-Lim, the renderer predicts
                magnitudes only).
            check: refuse queries outside the scene or inside objects.
        """
        src = np.atleast_2d(np.asarray(sources, dtype=np.float64))
        rcv = np.atleast_2d(np.asarray(receivers, dtype=np.float64))
        queries = Queries(src, rcv)
        if check:
            self.check_queries(queries)
        mag = np.asarray(self.model.predict(self.context, queries), np.float32)
        wave = None
        if waveforms:
            from activerir.acoustics.phase import griffin_lim

            wave = griffin_lim(mag, self.spec_profile, n_iter=self.gl_iters)
        return Prediction(mag, wave)

    def rir(self, source: Any, receiver_deg: Any) -> np.ndarray:
        """(2, L) one predicted RIR; the receiver's heading in degrees (as on the command line)."""
        src, rcv = _pose_args(source, receiver_deg)
        wave = self.predict(src, rcv).waveform
        assert wave is not None
        return wave[0]

    def render_wav(self, source: Any, receiver_deg: Any, out: str | Path,
                   audio: str | Path | Sequence[str | Path] | None = None,
                   out_audio: str | Path | None = None) -> dict[str, Any]:
        """Write the predicted RIR from ``source`` (x, y) to ``receiver_deg`` (x, y, theta in
        degrees) as a 2-channel 16 kHz float WAV; with ``audio``, also that dry recording
        convolved with it to ``out_audio`` (peak-normalised to -1 dBFS). Returns what was
        written (paths, lengths in samples, conversions of the dry file, the gain applied).

        Several sources: ``source`` (K, 2) and ``audio`` K dry files, one per source; each RIR
        goes to ``out`` with ``.1``, ``.2``, ... before its suffix and the auralized file is
        their mix at the listener: the sum of the K single-source auralizations before the one
        normalising gain (``wet_gain``), which the summary reports so it can be undone."""
        from activerir.acoustics.audio import PEAK, mix, read_dry, write_wav
        from activerir.acoustics.spectrogram import SAMPLE_RATE

        src = np.asarray(source, dtype=np.float64)
        single = src.ndim == 1
        src = np.atleast_2d(src)
        if src.ndim != 2 or src.shape[1] != 2 or not len(src):
            raise ValueError(f"need one source X,Y or several (K, 2), got {src.tolist()}")
        if audio is not None and out_audio is None:
            raise ValueError("--audio needs --out-audio: where to write the auralized file")
        if out_audio is not None and audio is None:
            raise ValueError("--out-audio needs --audio: the dry recording to auralize")
        files = None if audio is None else [audio] if isinstance(audio, str | Path) \
            else list(audio)
        if files is not None and len(files) != len(src):
            raise ValueError(f"{len(src)} source(s) need one dry file each, got {len(files)} "
                             f"({', '.join(map(str, files))})")
        # read first: a bad dry file fails before anything is written
        drys = [read_dry(f, SAMPLE_RATE) for f in files] if files is not None else []
        rirs = np.stack([self.rir(s, receiver_deg) for s in src])
        if not np.isfinite(rirs).all() or not (np.abs(rirs).max(axis=(1, 2)) > 0).all():
            raise ValueError("the renderer predicted a silent or non-finite RIR; nothing written")
        out = Path(out)
        outs = [out] if len(src) == 1 else [out.with_name(f"{out.stem}.{k + 1}{out.suffix}")
                                            for k in range(len(src))]
        for path, rir in zip(outs, rirs, strict=True):
            write_wav(path, rir)
        one = single or len(src) == 1
        summary: dict[str, Any] = {"rir_wav": str(outs[0]) if one else list(map(str, outs)),
                                   "rir_samples": int(rirs.shape[2]), "sample_rate": SAMPLE_RATE}
        if drys and out_audio is not None:
            wet = mix([d for d, _ in drys], rirs)
            gain = PEAK / float(np.abs(wet).max())
            lengths = [len(d) for d, _ in drys]
            convs = [c for _, c in drys]
            summary |= {"wet_wav": str(write_wav(out_audio, wet * gain)),
                        "dry_samples": lengths[0] if one else lengths,
                        "wet_samples": int(wet.shape[1]),
                        "dry_conversion": convs[0] if one else convs, "wet_gain": gain}
        return summary


def _pose_args(source: Any, receiver_deg: Any) -> tuple[np.ndarray, np.ndarray]:
    src = np.asarray(source, dtype=np.float64).ravel()
    rcv = np.asarray(receiver_deg, dtype=np.float64).ravel()
    if src.shape != (2,) or rcv.shape != (3,):
        raise ValueError(f"need a source X,Y and a receiver X,Y,THETA_DEG, got "
                         f"{src.tolist()} and {rcv.tolist()}")
    if not (np.isfinite(src).all() and np.isfinite(rcv).all()):
        raise ValueError(f"source {src.tolist()} and receiver {rcv.tolist()} must be finite")
    return src, np.array([rcv[0], rcv[1], np.deg2rad(rcv[2])])


__all__ = ["Prediction", "RoomAcoustics", "file_digest", "load_context"]
