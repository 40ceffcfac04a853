"""The ``.acx`` file: what one exploration leaves behind, saved so a user can query it later.

An ``.acx`` is an archive of :func:`activerir.io.save_archive` (an ``.npz``: atomic, with a
format version and a config hash) of kind ``activerir-context``. It holds the context (the
echoes' magnitude spectrograms, the RGB-D views and the poses of the samples), the trajectory,
the scene's navigation nodes, and in its metadata the scene reference and digest, the
renderer's identity (spec, file digest, spectrogram profile), the agent and the budgets.

Reading checks the kind and the format version (another version: :class:`StaleFileError`
saying to explore again); the renderer is checked when the context is loaded for queries
(:mod:`activerir.product.room`).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from activerir.data.acoustic_model import Context
from activerir.io import StaleFileError, file_digest, load_archive, save_archive

CONTEXT_KIND = "activerir-context"
CONTEXT_FORMAT_VERSION = 1
ARRAYS = ("poses", "echo_mag", "rgb", "depth", "trajectory", "nodes")



@dataclass(frozen=True)
class RendererInfo:
    """Which renderer a context is meant for: its spec (``default`` or a path), the resolved
    checkpoint, its digest and the spectrogram profile it reads and predicts."""

    spec: str
    path: str
    digest: str
    spec_profile: str

    @classmethod
    def resolve(cls, spec: str, spec_profile: str) -> RendererInfo:
        """The renderer ``spec`` names (``default``: the committed renderer; ``fsrir``: the
        committed FS-RIR alone; or a ``.pt`` of an FS-RIR or a level corrector)."""
        from activerir.models.acoustic import resolve_renderer

        path = resolve_renderer(spec)
        if path is None:
            raise ValueError(f"renderer {spec!r}: no such renderer; expected default "
                             "(the committed renderer), fsrir (the committed FS-RIR alone) or "
                             "a .pt file from activerir train-renderer or fit-level")
        return cls(spec=spec, path=str(Path(path).resolve()), digest=file_digest(path),
                   spec_profile=spec_profile)


@dataclass(frozen=True)
class ExploredContext:
    """One exploration's result (see the module docstring).

    Attributes:
        context: the samples as the renderers read them.
        trajectory: (T + 1, 3) true poses x, y, theta (radians) step by step.
        nodes: (Nn, 2) the scene's navigation nodes (where acoustic maps are drawn).
        meta: scene (``ref``, ``name``, ``digest``, ``source``), ``dataset_profile``,
            ``spec_profile``, ``renderer`` (a :class:`RendererInfo` as a dict), ``agent``,
            ``seed``, ``time_budget``, ``sample_budget``, ``explored_area``,
            ``eval_stft_l1`` (the renderer's error on the scene's evaluation queries given this
            context, when the scene came from a built dataset; else None).
    """

    context: Context
    trajectory: np.ndarray
    nodes: np.ndarray
    meta: dict[str, Any] = field(default_factory=dict)

    @property
    def renderer(self) -> RendererInfo:
        return RendererInfo(**self.meta["renderer"])

    def save(self, path: str | Path) -> Path:
        c = self.context
        arrays = {"poses": c.poses, "echo_mag": np.asarray(c.echo_mag, np.float32),
                  "rgb": c.rgb, "depth": np.asarray(c.depth, np.float32),
                  "trajectory": self.trajectory, "nodes": self.nodes}
        save_archive(path, arrays, self.meta, kind=CONTEXT_KIND,
                     version=CONTEXT_FORMAT_VERSION, cfg_hash=renderer_hash(self.meta),
                     compress=True)
        return Path(path)

    @classmethod
    def load(cls, path: str | Path) -> ExploredContext:
        """Read an ``.acx``; StaleFileError for another kind, version or a corrupt file."""
        try:
            arrays, header = load_archive(path, kind=CONTEXT_KIND,
                                          version=CONTEXT_FORMAT_VERSION)
        except StaleFileError as exc:
            raise StaleFileError(f"{exc}. Context files of format version "
                                 f"{CONTEXT_FORMAT_VERSION} are read here; run activerir "
                                 "explore again to make one") from None
        meta = header["meta"]
        missing = [k for k in ARRAYS if k not in arrays]
        if missing or "renderer" not in meta or header.get("config_hash") != renderer_hash(meta):
            raise StaleFileError(f"{path}: a damaged context file (missing {missing or 'none'}"
                                 ", or its renderer record does not match its hash); run "
                                 "activerir explore again")
        ctx = Context(poses=arrays["poses"], echo_mag=arrays["echo_mag"], rgb=arrays["rgb"],
                      depth=arrays["depth"])
        return cls(ctx, arrays["trajectory"], arrays["nodes"], meta)


def renderer_hash(meta: dict[str, Any]) -> str:
    """The archive's config hash: the renderer record and the spectrogram profile."""
    from activerir.io import config_hash

    return config_hash({"renderer": meta.get("renderer"),
                        "spec_profile": meta.get("spec_profile")})
