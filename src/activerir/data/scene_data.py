"""One scene's dataset entry, as every consumer (environment, renderer training, evaluation)
reads it. Written by :mod:`activerir.data.build`.

Conventions: Z up, metres; a heading index k in 0..3 means theta = k * 90 degrees, heading 0
facing +x, counter-clockwise positive. Waveforms are binaural (left ear first), 16 kHz,
``profile.raw_length`` samples, float16 on disk.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path
from typing import Any

import numpy as np

from activerir.acoustics.clean import CleanMagnitudes
from activerir.acoustics.spectrogram import SpecProfile, get_profile
from activerir.io import load_archive

#: heading index k of a pose (theta = k pi / 2) -> the index of its mirror image (pi - theta)
MIRROR_HEADING = (2, 1, 0, 3)

DATA_FORMAT_VERSION = 2  # 2: the evaluation queries' low-noise ground truth (eval_mag_a/b)
DATA_KIND = "activerir-scene-data"


@dataclass(eq=False)
class SceneData:
    """Everything precomputed for one scene.

    Attributes:
        scene_id: the scene's name (e.g. ``train-0003``).
        dataset_profile: ``tiny``, ``cpu`` or ``paper`` (the build profile).
        spec_profile: the spectrogram profile name the waveforms are cut for.
        nodes: (Nn, 2) navigation node positions (x, y).
        neighbors: (Nn, 4) index of the node one step ahead at heading k, or -1 (no edge).
        geodesic: (Nn, Nn) shortest-path distance in metres over the graph.
        rgb: (Nn, 4, H, W, 3) uint8 view at each (node, heading).
        depth: (Nn, 4, H, W) float16 metres, 0 where nothing was hit within range.
        echo: (Nn, 4, 2, L) float16 echo (source = receiver at the agent) at each pose.
        eval_src, eval_rcv, eval_wave: the fixed evaluation queries: (K, 2) source xy,
            (K, 3) receiver x, y, theta (radians), (K, 2, L) ground-truth RIR.
        pool_src, pool_rcv, pool_wave: the training query pool, same layout.
        noise_wave: (K, 2, L) a second independent render of the evaluation queries, for the
            engine's noise floor.
        eval_mag_a, eval_mag_b: (K, 2, F, T) float16 low-noise ground truth of the evaluation
            queries: each the mean magnitude of ``meta["clean_renders"] / 2`` further
            independent renders (:mod:`activerir.acoustics.clean`); see :attr:`eval_clean`.
        meta: build config, config hash, scene digest, floor area, timings.
    """

    scene_id: str
    dataset_profile: str
    spec_profile: str
    nodes: np.ndarray
    neighbors: np.ndarray
    geodesic: np.ndarray
    rgb: np.ndarray
    depth: np.ndarray
    echo: np.ndarray
    eval_src: np.ndarray
    eval_rcv: np.ndarray
    eval_wave: np.ndarray
    pool_src: np.ndarray
    pool_rcv: np.ndarray
    pool_wave: np.ndarray
    noise_wave: np.ndarray
    eval_mag_a: np.ndarray
    eval_mag_b: np.ndarray
    meta: dict[str, Any] = field(default_factory=dict)

    ARRAYS = ("nodes", "neighbors", "geodesic", "rgb", "depth", "echo", "eval_src", "eval_rcv",
              "eval_wave", "pool_src", "pool_rcv", "pool_wave", "noise_wave", "eval_mag_a",
              "eval_mag_b")

    @cached_property
    def eval_clean(self) -> CleanMagnitudes:
        """The evaluation queries' low-noise ground truth, with its own remaining noise."""
        return CleanMagnitudes(self.eval_mag_a, self.eval_mag_b,
                               int(self.meta.get("clean_renders", 0)))

    @property
    def profile(self) -> SpecProfile:
        return get_profile(self.spec_profile)

    @property
    def num_nodes(self) -> int:
        return len(self.nodes)

    @property
    def image_size(self) -> int:
        return int(self.rgb.shape[2])

    @cached_property
    def echo_poses(self) -> np.ndarray:
        """(Nn * 4, 3) x, y, theta of every echo, in the order of ``echo.reshape(-1, 2, L)``."""
        xy = np.repeat(self.nodes, 4, axis=0)
        theta = np.tile(np.arange(4) * (np.pi / 2), self.num_nodes)
        return np.column_stack([xy, theta])

    def node_at(self, xy: np.ndarray | tuple[float, float], tol: float = 1e-3) -> int:
        """Index of the node at ``xy``; ValueError naming the point if there is none."""
        d = np.linalg.norm(self.nodes - np.asarray(xy, dtype=np.float64)[None], axis=1)
        i = int(np.argmin(d))
        if d[i] > tol:
            raise ValueError(f"{self.scene_id}: no navigation node at {tuple(np.round(xy, 3))}"
                             f" (nearest {tuple(self.nodes[i])})")
        return i

    def mirrored(self) -> SceneData:
        """The same scene reflected across the plane x = 0: every x negated, every heading
        theta turned to pi - theta (the views of heading index k are those of index
        ``MIRROR_HEADING[k]``, flipped left to right), the two ears of every RIR swapped. A
        valid scene of its own, for augmenting a fit; mirroring twice gives the scene back."""
        k = list(MIRROR_HEADING)

        def reflect(p: np.ndarray) -> np.ndarray:
            out = np.array(p, copy=True)
            out[:, 0] = -out[:, 0]
            if out.shape[1] > 2:
                out[:, 2] = np.mod(np.pi - out[:, 2], 2.0 * np.pi)  # stored in [0, 2 pi)
            return out

        ears = slice(None, None, -1)
        return SceneData(
            scene_id=f"{self.scene_id}-mirrored", dataset_profile=self.dataset_profile,
            spec_profile=self.spec_profile, meta={**self.meta, "mirrored": True},
            nodes=reflect(self.nodes), neighbors=self.neighbors[:, k], geodesic=self.geodesic,
            rgb=self.rgb[:, k, :, ::-1], depth=self.depth[:, k, :, ::-1],
            echo=self.echo[:, k, ears], eval_src=reflect(self.eval_src),
            eval_rcv=reflect(self.eval_rcv), eval_wave=self.eval_wave[:, ears],
            pool_src=reflect(self.pool_src), pool_rcv=reflect(self.pool_rcv),
            pool_wave=self.pool_wave[:, ears], noise_wave=self.noise_wave[:, ears],
            eval_mag_a=self.eval_mag_a[:, ears], eval_mag_b=self.eval_mag_b[:, ears])

    @classmethod
    def load(cls, path: str | Path, cfg_hash: str | None = None) -> SceneData:
        arrays, header = load_archive(path, kind=DATA_KIND, version=DATA_FORMAT_VERSION,
                                      cfg_hash=cfg_hash)
        meta = header["meta"]
        return cls(scene_id=meta["scene_id"], dataset_profile=meta["dataset_profile"],
                   spec_profile=meta["spec_profile"], meta=meta,
                   **{k: arrays[k] for k in cls.ARRAYS})
