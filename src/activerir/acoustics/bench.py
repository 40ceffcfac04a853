"""Benchmark of the engine wrapper: the rlr engine called directly versus the same pairs
through :meth:`AcousticSimulator.render`, measured in the same run (the CLI prints it).

The direct loop is what a user of ``rlr_audio_propagation`` would write: one context with the
same material database, mesh and settings, one binaural listener and one source moved to
each pair, ``simulate()`` and ``get_audio()``. The wrapper renders the same pairs one call per
pair, so the ratio measures its overhead alone (input checks, output capture, cropping).
"""

from __future__ import annotations

import json
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

from activerir.acoustics.engine import (
    AcousticSimulator,
    EngineConfig,
    _engine_call,
    _EngineOutput,
    heading_quaternions,
)
from activerir.scenes.materials import engine_category, engine_material_database
from activerir.scenes.scene import Scene


def sample_pairs(scene: Scene, n: int, ear_height: float, *, seed: int = 0,
                 margin: float = 0.3) -> tuple[np.ndarray, np.ndarray]:
    """``n`` random (source xy, receiver x y theta) pairs inside the scene's rooms (or its
    bounds when it has no layout), ``margin`` m from the walls, outside furniture at ear
    height."""
    rng = np.random.default_rng(seed)
    rects = [r for room in scene.rooms for r in room.rects]
    if not rects:
        lo, hi = scene.bounds
        rects = [(lo[0], lo[1], hi[0], hi[1])]
    rects = [r for r in rects if r[2] - r[0] > 2 * margin and r[3] - r[1] > 2 * margin]
    if not rects:
        raise ValueError(f"scene {scene.name} has no room wider than {2 * margin} m to sample in")
    areas = np.array([(x1 - x0) * (y1 - y0) for x0, y0, x1, y1 in rects])

    def inside_furniture(p: np.ndarray) -> bool:
        return any(b.lo[0] <= p[0] <= b.hi[0] and b.lo[1] <= p[1] <= b.hi[1]
                   and b.lo[2] <= ear_height <= b.hi[2] for b in scene.furniture)

    def point() -> np.ndarray:
        for _ in range(1000):
            x0, y0, x1, y1 = rects[rng.choice(len(rects), p=areas / areas.sum())]
            p = rng.uniform([x0 + margin, y0 + margin], [x1 - margin, y1 - margin])
            if not inside_furniture(p):
                return p
        raise ValueError(f"scene {scene.name}: found no free point in 1000 tries")

    src = np.array([point() for _ in range(n)])
    rcv = np.array([np.r_[point(), rng.uniform(0, 2 * np.pi)] for _ in range(n)])
    return src, rcv


def _direct_context(scene: Scene, config: EngineConfig, out: _EngineOutput) -> Any:
    """The engine set up by hand, as the direct baseline (no wrapper code in the loop)."""
    import rlr_audio_propagation as rlr

    ctx = _engine_call(out, "creating its context", rlr.Context, config.engine_config())
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "materials.json"
        path.write_text(json.dumps(engine_material_database(scene.materials)))
        _engine_call(out, "loading materials", ctx.set_material_database_json, str(path))
    with out.capture():
        ctx.add_object()
        ctx.add_mesh_vertices(scene.vertices.astype(np.float32).ravel().tolist())
        for i in np.unique(scene.face_material):
            faces = scene.faces[scene.face_material == i]
            ctx.add_mesh_indices(faces.ravel().tolist(), 3, engine_category(scene.materials[i]))
        ctx.finalize_object_mesh(0)
        ctx.add_listener(rlr.ChannelLayout(rlr.ChannelLayoutType.Binaural, 2))
        ctx.set_listener_radius(0, config.listener_radius)
        ctx.add_source()
    return ctx


def bench_engine(scene: Scene, n_pairs: int = 20, config: EngineConfig | None = None, *,
                 rounds: int = 2, seed: int = 0) -> dict[str, Any]:
    """Time the engine directly and through the wrapper on the same pairs and settings.

    Both get the same pairs, the same engine config (rays, threads, IR length) and one engine
    call per pair. The two are interleaved pair by pair, which of them goes first alternating
    from pair to pair and round to round, so a burst of load from other processes hits both
    alike; ``rounds`` passes over the pairs after one warm-up pass.

    Returns:
        ``engine_ms_per_rir``, ``wrapper_ms_per_rir`` (mean over pairs and rounds),
        ``overhead_ratio`` (wrapper / engine total time, target at most 1.10),
        ``overhead_ratio_median`` (median over pairs of the per-pair ratio: robust to load
        bursts), and the settings: ``n_pairs``, ``rounds``, ``threads``, ``indirect_rays``,
        ``sample_rate``, ``length``, ``scene``.
    """
    if n_pairs < 1 or rounds < 1:
        raise ValueError(f"n_pairs and rounds must be >= 1, got {n_pairs} and {rounds}")
    config = config or EngineConfig()
    src, rcv = sample_pairs(scene, n_pairs, config.ear_height, seed=seed)
    src3 = np.column_stack([src, np.full(n_pairs, config.ear_height)]).tolist()
    ears = np.column_stack([rcv[:, :2], np.full(n_pairs, config.ear_height)]).tolist()
    quats = heading_quaternions(rcv[:, 2]).tolist()

    out = _EngineOutput()
    ctx = _direct_context(scene, config, out)
    sim = AcousticSimulator(scene, config)

    def direct(i: int) -> None:
        ctx.set_listener_position(0, ears[i])
        ctx.set_listener_orientation_quaternion(0, quats[i])
        ctx.set_source_position(0, src3[i])
        ctx.simulate()
        ctx.get_audio()

    def wrapped(i: int) -> None:
        sim.render(src[i:i + 1], rcv[i:i + 1])

    def timed(fn: Any, i: int) -> float:
        t0 = time.perf_counter()
        fn(i)
        return time.perf_counter() - t0

    with out.capture():  # warm-up (first calls allocate)
        for i in range(n_pairs):
            direct(i)
    for i in range(n_pairs):
        wrapped(i)
    engine_s = np.zeros((rounds, n_pairs))
    wrapper_s = np.zeros((rounds, n_pairs))
    # The direct loop's engine output is kept off stdout too (one capture around each pass,
    # so the direct timing carries none of the wrapper's per-call redirection).
    for r in range(rounds):
        for i in range(n_pairs):
            if (i + r) % 2 == 0:
                with out.capture():
                    engine_s[r, i] = timed(direct, i)
                wrapper_s[r, i] = timed(wrapped, i)
            else:
                wrapper_s[r, i] = timed(wrapped, i)
                with out.capture():
                    engine_s[r, i] = timed(direct, i)
    sim.close()
    out.close()
    engine_ms = 1e3 * float(engine_s.mean())
    wrapper_ms = 1e3 * float(wrapper_s.mean())
    return {
        "engine_ms_per_rir": engine_ms,
        "wrapper_ms_per_rir": wrapper_ms,
        "overhead_ratio": wrapper_ms / engine_ms,
        "overhead_ratio_median": float(np.median(wrapper_s.sum(0) / engine_s.sum(0))),
        "n_pairs": n_pairs,
        "rounds": rounds,
        "threads": config.thread_count,
        "indirect_rays": config.indirect_rays,
        "sample_rate": config.sample_rate,
        "length": config.length,
        "scene": scene.name,
    }
