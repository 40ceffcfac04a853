"""Binaural room impulse responses of a :class:`~activerir.scenes.scene.Scene` from SoundSpaces
2.0's acoustic engine (PyPI ``rlr_audio_propagation``, CC-BY-NC 4.0).

:class:`AcousticSimulator` loads a scene's mesh and materials into one engine context once and
renders source/receiver pairs (:meth:`~AcousticSimulator.render`) and echoes, where source and
receiver are both at the agent (:meth:`~AcousticSimulator.echoes`). It turns the engine's quiet
failures (a bare ``SystemError``, a default material silently used, an empty or NaN response)
into :class:`EngineError` naming what failed, and keeps the engine's C++ chatter off stdout.

Conventions: Z up, metres; a receiver pose is (x, y, theta), theta in radians, 0 facing +x,
counter-clockwise positive; outputs are (N, 2, length) float32 with channel 0 the LEFT ear.
The engine is Monte-Carlo: two renders of the same pair differ (see :func:`noise_floor`).

Example (run by ``tests/test_acoustics.py``): a source 2 m left of a listener facing +x.

>>> import numpy as np
>>> from activerir.scenes.scene import shoebox
>>> room = shoebox((6, 4, 3), floor="carpet", wall="brick")
>>> with AcousticSimulator(room, EngineConfig(indirect_rays=50, length=4000)) as sim:
...     rir = sim.render(np.array([[3.0, 3.0]]), np.array([[3.0, 1.0, 0.0]]))
>>> rir.shape, rir.dtype, bool((rir[0, 0] ** 2).sum() > (rir[0, 1] ** 2).sum())  # left ear
((1, 2, 4000), dtype('float32'), True)"""

from __future__ import annotations

import contextlib
import json
import logging
import math
import os
import sys
import tempfile
import warnings
import weakref
from collections import deque
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

from activerir.acoustics.engine_config import (  # noqa: F401 - re-exported
    THREADS_VAR,
    EngineConfig,
    default_threads,
)
from activerir.scenes.materials import engine_category, engine_material_database
from activerir.scenes.scans.openness import check_closed
from activerir.scenes.scene import Scene
from activerir.scenes.solids import enclosed_message, enclosing_faces

log = logging.getLogger(__name__)

#: Called after each engine call with (pairs done, pairs in total).
Progress = Callable[[int, int], None]

#: Below this indirect-ray efficiency the mesh most likely has holes (rays escape).
LOW_RAY_EFFICIENCY = 0.5

#: The low-efficiency warning looks at the best of this many recent engine calls: with
#: several threads the engine now and then reports 1/2 or 3/4 of the true value (a race in
#: its statistics; the impulse responses are unaffected), a leaky mesh is low every time.
EFFICIENCY_WINDOW = 8
#: With several threads, fewer calls than this are no evidence (one racy value): a low reading
#: is then checked by one single-threaded engine call, whose value is exact.
EFFICIENCY_MIN_CALLS = 4

#: Most listeners put in one engine call (keeps memory and progress granularity sane).
MAX_LISTENERS_PER_CALL = 64


class EngineError(RuntimeError):
    """The acoustic engine failed (or returned garbage); the message says what and where."""


# ---------------------------------------------------------------------------- pure helpers
def heading_quaternions(theta: np.ndarray) -> np.ndarray:
    """Listener orientations (N, 4) as (w, x, y, z) for headings ``theta`` (N,) in radians.

    The engine's listener frame is right +X, up +Y, back +Z. The rotation's columns are the
    world images of local right, up, back: right = forward x z, up = z, back = -forward, with
    forward = (cos theta, sin theta, 0). With the built-in HRTF this makes channel 0 the left
    ear (checked in tests/test_acoustics.py).
    """
    from scipy.spatial.transform import Rotation

    theta = np.asarray(theta, dtype=np.float64).reshape(-1)
    c, s = np.cos(theta), np.sin(theta)
    zero, one = np.zeros_like(theta), np.ones_like(theta)
    right = np.stack([s, -c, zero], axis=-1)
    up = np.stack([zero, zero, one], axis=-1)
    back = np.stack([-c, -s, zero], axis=-1)
    matrices = np.stack([right, up, back], axis=-1)  # (N, 3, 3), columns right, up, back
    xyzw = Rotation.from_matrix(matrices).as_quat()
    return np.concatenate([xyzw[:, 3:], xyzw[:, :3]], axis=1)


def validate_material_database(db: Mapping[str, Any],
                               categories: Sequence[str] | None = None) -> None:
    """Check an engine material database before the engine sees it; ValueError otherwise.

    The engine rejects a material without ``density`` or ``speed`` by failing without a
    Python exception, and silently falls back to a default material (absorption 0.1) for a
    mesh category that matches no entry, so both are caught here: every entry needs labels,
    positive ``density`` and ``speed``, and absorption/scattering/transmission given as
    [freq, value, ...] with values in [0, 1]; every category in ``categories`` must contain
    one of the entries' labels as a substring (the engine's matching rule).
    """
    entries = db.get("materials") if isinstance(db, Mapping) else None
    if not isinstance(entries, list) or not entries:
        raise ValueError("the material database must be {'materials': [entry, ...]} with at "
                         f"least one entry, got {type(db).__name__} with keys "
                         f"{sorted(db) if isinstance(db, Mapping) else '-'}")
    for k, entry in enumerate(entries):
        name = entry.get("name", f"#{k}") if isinstance(entry, Mapping) else f"#{k}"
        if not isinstance(entry, Mapping):
            raise ValueError(f"material database entry {name} is a {type(entry).__name__}, "
                             f"expected a mapping")
        labels = entry.get("labels")
        if not isinstance(labels, list) or not labels or not all(
                isinstance(x, str) and x for x in labels):
            raise ValueError(f"material {name!r}: 'labels' must be a non-empty list of strings, "
                             f"got {labels!r}")
        for key in ("density", "speed"):
            value = entry.get(key)
            if not isinstance(value, int | float) or not math.isfinite(value) or value <= 0:
                raise ValueError(
                    f"material {name!r}: {key!r} is {value!r}, expected a positive number "
                    f"(the engine fails to load a material without {key}); add it "
                    f"(kg/m^3 for density, m/s for speed)")
        for key in ("absorption", "scattering", "transmission"):
            coeffs = entry.get(key)
            if (not isinstance(coeffs, list) or len(coeffs) < 2 or len(coeffs) % 2
                    or not all(isinstance(x, int | float) for x in coeffs)):
                raise ValueError(f"material {name!r}: {key!r} must be [freq, value, freq, value, "
                                 f"...], got {coeffs!r}")
            freqs, values = coeffs[0::2], coeffs[1::2]
            if not all(math.isfinite(f) and f > 0 for f in freqs):
                raise ValueError(f"material {name!r}: {key} frequencies {freqs} must be > 0 Hz")
            if not all(0.0 <= v <= 1.0 for v in values):
                raise ValueError(f"material {name!r}: {key} values {values} outside [0, 1]")
    for category in categories or ():
        if not any(label in category for entry in entries for label in entry["labels"]):
            known = sorted(label for entry in entries for label in entry["labels"])
            raise ValueError(f"mesh category {category!r} matches no material in the database "
                             f"(labels: {', '.join(known)}); the engine would silently use its "
                             f"default material. Add an entry whose label occurs in it.")


def _check_points(points: np.ndarray, lo: np.ndarray, hi: np.ndarray, what: str,
                  scene: str, poses: np.ndarray | None = None) -> None:
    """ValueError naming the first non-finite pose or point (N, 3) outside the mesh bounds.

    ``poses`` are the inputs the points come from (named in the message), default the points.
    """
    poses = points if poses is None else poses
    bad = ~np.isfinite(poses).all(axis=1)
    if bad.any():
        i = int(np.flatnonzero(bad)[0])
        raise ValueError(f"{what} {i} is {poses[i].tolist()}: NaN or inf; every pose must be "
                         f"finite (scene {scene})")
    outside = ((points <= lo) | (points >= hi)).any(axis=1)
    if outside.any():
        i = int(np.flatnonzero(outside)[0])
        raise ValueError(f"{what} {i} {poses[i].tolist()} puts a point at {points[i].tolist()}, "
                         f"outside the mesh bounds of scene {scene} ({lo.tolist()} .. "
                         f"{hi.tolist()}); pass points inside the scene")


def _power_of_two_chunks(n: int, max_size: int) -> list[int]:
    """Chunk sizes summing to ``n``: ``max_size`` (a power of two) while it fits, then the
    binary digits of the rest, largest first (11 -> 8, 2, 1)."""
    sizes = [max_size] * (n // max_size)
    rest = n % max_size
    bit = max_size
    while rest:
        bit //= 2
        if rest >= bit:
            sizes.append(bit)
            rest -= bit
    return sizes


def _grouped(keys: np.ndarray, max_size: int) -> list[np.ndarray]:
    """Indices of rows sharing a key, in chunks whose sizes are powers of two up to
    ``max_size``, so that few listener counts (engine contexts) are needed."""
    _, inverse = np.unique(keys, axis=0, return_inverse=True)
    inverse = inverse.reshape(-1)
    order = np.argsort(inverse, kind="stable")
    bounds = np.flatnonzero(np.diff(inverse[order])) + 1
    groups = []
    for g in np.split(order, bounds):
        start = 0
        for size in _power_of_two_chunks(len(g), max_size):
            groups.append(g[start:start + size])
            start += size
    return groups


# ---------------------------------------------------------------------------- engine output
class _EngineOutput:
    """Redirects the process's stdout/stderr file descriptors while the engine runs.

    The engine's C++ side writes to fds 1 and 2 directly ("CreateContext: Context created",
    material warnings, error reports), which would corrupt JSON written by the CLI. What it
    writes is kept (the errors go into :class:`EngineError` messages) and logged at DEBUG.
    Not thread-safe: output of other threads during an engine call is captured too.
    """

    def __init__(self) -> None:
        self._file = tempfile.TemporaryFile()
        self.text = ""

    @contextlib.contextmanager
    def capture(self) -> Iterator[None]:
        for stream in (sys.stdout, sys.stderr):
            with contextlib.suppress(Exception):
                stream.flush()
        start = self._file.seek(0, os.SEEK_END)
        saved = [os.dup(1), os.dup(2)]
        try:
            os.dup2(self._file.fileno(), 1)
            os.dup2(self._file.fileno(), 2)
            yield
        finally:
            os.dup2(saved[0], 1)
            os.dup2(saved[1], 2)
            os.close(saved[0])
            os.close(saved[1])
            self._file.seek(start)
            self.text = self._file.read().decode(errors="replace")
            if self.text:
                log.debug("engine output: %s", self.text.strip())

    def close(self) -> None:
        self._file.close()


def _engine_call(out: _EngineOutput, what: str, fn: Callable[..., Any], *args: Any,
                 fail_if: str | None = None) -> Any:
    """Call the engine, turning its bare SystemError (or, for the calls that fail without
    one, its output containing ``fail_if``) into an EngineError saying ``what`` failed."""
    try:
        with out.capture():
            result = fn(*args)
    except SystemError as exc:
        detail = " ".join(out.text.split()) or "no message from the engine"
        raise EngineError(f"the acoustic engine failed {what}: {detail}") from exc
    if fail_if is not None and fail_if in out.text:
        raise EngineError(f"the acoustic engine failed {what}: {' '.join(out.text.split())}")
    return result


# ---------------------------------------------------------------------------- the simulator
class AcousticSimulator:
    """One scene loaded into the acoustic engine, rendering binaural RIRs.

    The material database is written from the scene's materials, validated, loaded, and the
    mesh is loaded once (one mesh part per material, so each face's category is its
    material's); every render reuses it, only moving the source and listeners.

    Args:
        scene: the scene to render.
        config: engine settings.
        material_database: an engine database to use instead of the one built from the
            scene's materials (for custom materials); validated the same way.
    """

    def __init__(self, scene: Scene, config: EngineConfig | None = None, *,
                 material_database: Mapping[str, Any] | None = None) -> None:
        import rlr_audio_propagation as rlr

        self.scene = scene
        self.config = config or EngineConfig()
        self._rlr = rlr
        self._out = _EngineOutput()
        self._efficiency = float("nan")
        self._recent_efficiency: deque[float] = deque(maxlen=EFFICIENCY_WINDOW)
        # Closes the engine-output file when the simulator is collected without close():
        # it left a ResourceWarning about an unclosed file (issue 12).
        self._finalizer = weakref.finalize(self, self._out.close)
        self._contexts: dict[int, Any] = {}  # listener count -> rlr_audio_propagation.Context
        self._probe: AcousticSimulator | None = None  # one thread, for the leak check
        self._free_points: set[tuple[float, float, float]] = set()  # checked, not in a solid
        self._closed = False
        bounds = scene.bounds
        self._lo, self._hi = bounds[0], bounds[1]
        if not (self._lo[2] < self.config.ear_height < self._hi[2]):
            raise ValueError(f"ear height {self.config.ear_height} m is outside scene "
                             f"{scene.name}'s vertical extent {self._lo[2]:g}..{self._hi[2]:g} m")
        if len(scene.faces) == 0:
            raise ValueError(f"scene {scene.name} has no faces: nothing to reflect sound")
        check_closed(scene)  # an imported scan measured open leaks sound: refused, saying why

        used = np.unique(scene.face_material)
        categories = [engine_category(scene.materials[i]) for i in used]
        db = (dict(material_database) if material_database is not None
              else engine_material_database(scene.materials))
        validate_material_database(db, categories)

        self._db, self._used, self._categories = db, used, categories
        self._context(1)  # loads the HRTF now: a bad SOFA file fails here

    # ------------------------------------------------------------------ public API
    @property
    def ray_efficiency(self) -> float:
        """The engine's indirect-ray efficiency of the last engine call (nan before any).

        About 0.6 to 1 in a closed room, 0.1 to 0.4 when rays escape through holes in the
        mesh. With several threads the engine sometimes reports 1/2 or 3/4 of the true value.
        """
        return self._efficiency

    def render(self, sources: np.ndarray, receivers: np.ndarray, *,
               progress: Progress | None = None) -> np.ndarray:
        """Binaural RIRs for source/receiver pairs.

        Args:
            sources: (N, 2) source xy at ear height, or (N, 3) xyz.
            receivers: (N, 3) receiver x, y, theta (radians); the ears are at ear height.
            progress: called with (pairs done, pairs in total) after each engine call.

        Returns:
            (N, 2, length) float32, channel 0 the left ear.
        """
        src = np.asarray(sources, dtype=np.float64)
        rcv = np.asarray(receivers, dtype=np.float64)
        if src.ndim != 2 or src.shape[1] not in (2, 3):
            raise ValueError(f"sources must be (N, 2) xy or (N, 3) xyz, got shape {src.shape}")
        if rcv.ndim != 2 or rcv.shape[1] != 3 or len(rcv) != len(src):
            raise ValueError(f"receivers must be (N, 3) x, y, theta matching {len(src)} "
                             f"sources, got shape {rcv.shape}")
        name = self.scene.name
        src_xyz = src
        if src.shape[1] == 2:
            src_xyz = np.column_stack([src, np.full(len(src), self.config.ear_height)])
        _check_points(src_xyz, self._lo, self._hi, "source", name, src)
        ears = np.column_stack([rcv[:, :2], np.full(len(rcv), self.config.ear_height)])
        _check_points(ears, self._lo, self._hi, "receiver", name, rcv)
        self._check_free(src_xyz, "source", src)
        self._check_free(ears, "receiver", rcv)
        src = src_xyz
        return self._run(src, ears, rcv[:, 2], _grouped(src, MAX_LISTENERS_PER_CALL), progress)

    def echoes(self, poses: np.ndarray, *, progress: Progress | None = None) -> np.ndarray:
        """Echoes: source and receiver co-located at the agent, binaural at its heading.

        Args:
            poses: (N, 3) x, y, theta (radians). Poses sharing a position (e.g. the 4 headings
                of a node) share one engine call.
            progress: called with (poses done, poses in total) after each engine call.

        Returns:
            (N, 2, length) float32, channel 0 the left ear.
        """
        poses = np.asarray(poses, dtype=np.float64)
        if poses.ndim != 2 or poses.shape[1] != 3:
            raise ValueError(f"poses must be (N, 3) x, y, theta, got shape {poses.shape}")
        at = np.column_stack([poses[:, :2], np.full(len(poses), self.config.ear_height)])
        _check_points(at, self._lo, self._hi, "pose", self.scene.name, poses)
        self._check_free(at, "pose", poses)
        return self._run(at, at, poses[:, 2], _grouped(at, MAX_LISTENERS_PER_CALL), progress)

    def close(self) -> None:
        """Release the engine contexts (also done when the simulator is garbage-collected).
        Idempotent."""
        self._contexts.clear()
        if self._probe is not None:
            self._probe.close()
            self._probe = None
        self._closed = True
        self._finalizer()

    def __enter__(self) -> AcousticSimulator:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # ------------------------------------------------------------------ checks
    def _check_free(self, points: np.ndarray, what: str, poses: np.ndarray) -> None:
        """ValueError naming the first point (N, 3) inside a solid object (a closed cabinet,
        a thick wall), which the engine renders muffled without complaint (issue 12).

        Each distinct point is checked once per simulator (a dataset build renders thousands
        of pairs between a few hundred points): a few horizontal rays, about 0.02 ms a point.
        """
        if len(points) == 0:
            return
        keys = [tuple(p) for p in np.round(points, 6).tolist()]
        todo = sorted({k for k in keys if k not in self._free_points})
        if not todo:
            return
        faces = enclosing_faces(self.scene, np.asarray(todo))
        inside = {k: int(f) for k, f in zip(todo, faces.tolist(), strict=True) if f >= 0}
        for i, k in enumerate(keys):
            if k in inside:
                raise ValueError(enclosed_message(self.scene, what, i, poses[i], points[i],
                                                  inside[k]))
        self._free_points.update(todo)

    def _leak_evidence(self, source: np.ndarray, ear: np.ndarray, quat: np.ndarray) -> float:
        """The best recent indirect-ray efficiency, trusted whatever the thread count.

        With several threads a reading can be 1/2 or 3/4 of the true value, so a low best of
        fewer than EFFICIENCY_MIN_CALLS readings is measured again by one single-threaded
        engine call (with one thread the leaky-mesh warning came for a single render, with
        several it did not; issue 12). The extra call happens only for such a low reading.
        """
        recent = self._recent_efficiency
        best = max(recent)
        if (best >= LOW_RAY_EFFICIENCY or self.config.thread_count == 1
                or len(recent) >= EFFICIENCY_MIN_CALLS):
            return best
        if self._probe is None:
            self._probe = AcousticSimulator(self.scene, replace(self.config, threads=1),
                                            material_database=self._db)
        self._probe._simulate(source, ear[None], quat[None])
        exact = self._probe._efficiency
        recent.append(exact)
        return max(best, exact)

    # ------------------------------------------------------------------ engine calls
    def _run(self, src: np.ndarray, ears: np.ndarray, theta: np.ndarray,
             groups: list[np.ndarray], progress: Progress | None) -> np.ndarray:
        if self._closed:
            raise EngineError(f"the simulator of scene {self.scene.name} was closed")
        out = np.zeros((len(src), 2, self.config.length), dtype=np.float32)
        if len(src) == 0:
            return out
        quats = heading_quaternions(theta)
        done = 0
        for idx in groups:
            out[idx] = self._simulate(src[idx[0]], ears[idx], quats[idx])
            self._recent_efficiency.append(self._efficiency)
            done += len(idx)
            if progress is not None:
                progress(done, len(src))
        if not groups:
            return out
        last = groups[-1][0]
        best = self._leak_evidence(src[last], ears[last], quats[last])
        if best < LOW_RAY_EFFICIENCY:
            recent = self._recent_efficiency
            warnings.warn(f"scene {self.scene.name}: indirect-ray efficiency {best:.3f} "
                          f"(best of the last {len(recent)} engine calls) is below "
                          f"{LOW_RAY_EFFICIENCY}: rays escape, does the mesh have holes? The "
                          f"reverberation will be too weak", RuntimeWarning, stacklevel=3)
        return out

    def _context(self, listeners: int) -> Any:
        """The engine context with exactly ``listeners`` binaural listeners, made on first use.

        Changing the listener count of a context that has simulated corrupts the engine's
        memory (seen: a segfault or a bare SystemError reading the IR after going from 1 to 10
        listeners), so each count has its own context, kept for the simulator's life. Keeping
        them matters too: the engine's random state lives in the context, and a fresh context
        renders the same noise again, so two renders of the same pairs would agree exactly.
        Counts are powers of two (see :func:`_power_of_two_chunks`), so there are a few.
        """
        if listeners in self._contexts:
            return self._contexts[listeners]
        scene, used, categories, db = self.scene, self._used, self._categories, self._db
        ctx = _engine_call(self._out, "creating its context", self._rlr.Context,
                           self.config.engine_config())
        where = f"for scene {scene.name}"
        # The engine reads the file when it is set, so the temporary copy can go right away.
        with tempfile.TemporaryDirectory(prefix="activerir-materials-") as tmp:
            path = Path(tmp) / "materials.json"
            path.write_text(json.dumps(db))
            _engine_call(self._out, f"loading the material database {where}",
                         ctx.set_material_database_json, str(path))
        _engine_call(self._out, f"adding the mesh object {where}", ctx.add_object)
        _engine_call(self._out, f"loading the mesh vertices {where}", ctx.add_mesh_vertices,
                     scene.vertices.astype(np.float32).ravel().tolist())
        for i, category in zip(used, categories, strict=True):
            faces = scene.faces[scene.face_material == i]
            # A category matching no material only prints a warning ("... was not found.
            # Using default material instead.") and gets absorption 0.1.
            _engine_call(self._out, f"finding a material for mesh category {category!r} "
                         f"{where}", ctx.add_mesh_indices, faces.ravel().tolist(), 3, category,
                         fail_if="was not found")
        _engine_call(self._out, f"finalizing the mesh {where}", ctx.finalize_object_mesh, 0)
        _engine_call(self._out, f"adding the source {where}", ctx.add_source)
        cfg = self.config
        layout = self._rlr.ChannelLayout(self._rlr.ChannelLayoutType.Binaural, 2)
        for i in range(listeners):
            ctx.add_listener(layout)
            ctx.set_listener_radius(i, cfg.listener_radius)
            if cfg.hrtf_sofa is not None:
                _engine_call(self._out, f"loading the HRTF {cfg.hrtf_sofa} {where}",
                             ctx.set_listener_hrtf, i, cfg.hrtf_sofa, fail_if="Error")
        self._contexts[listeners] = ctx
        return ctx

    def _simulate(self, source: np.ndarray, ears: np.ndarray, quats: np.ndarray) -> np.ndarray:
        """One engine call: one source, len(ears) binaural listeners -> (M, 2, length)."""
        m = len(ears)
        ctx, cfg, out = self._context(m), self.config, self._out
        where = f"for scene {self.scene.name}"
        for i in range(m):
            ctx.set_listener_position(i, ears[i].tolist())
            ctx.set_listener_orientation_quaternion(i, quats[i].tolist())
        ctx.set_source_position(0, source.tolist())
        _engine_call(out, f"simulating source {source.tolist()} {where}", ctx.simulate)
        self._efficiency = float(ctx.get_indirect_ray_efficiency())
        result = np.zeros((m, 2, cfg.length), dtype=np.float32)
        for i in range(m):
            for ch in range(2):
                wave = ctx.get_ir_channel(i, 0, ch)
                n = min(len(wave), cfg.length)
                result[i, ch, :n] = wave[:n]
            ir = result[i]
            if not np.isfinite(ir).all() or not ir.any():
                what = "NaN or inf" if not np.isfinite(ir).all() else "an all-zero response"
                raise EngineError(
                    f"the acoustic engine returned {what} {where}, source {source.tolist()}, "
                    f"listener {ears[i].tolist()}: is the point inside a closed object? "
                    f"({' '.join(out.text.split()) or 'no message from the engine'})")
        return result


def noise_floor(sim: AcousticSimulator, sources: np.ndarray, receivers: np.ndarray,
                profile: str | Any = "cpu") -> float:
    """The engine's Monte-Carlo noise floor: the STFT L1 between two independent renders of
    the same queries, averaged over them, for a spectrogram profile. No renderer can be
    expected to beat this error against a single ground-truth render."""
    from activerir.acoustics.spectrogram import stft_l1, stft_mag

    first = sim.render(sources, receivers)
    second = sim.render(sources, receivers)
    return float(stft_l1(stft_mag(first, profile), stft_mag(second, profile)).mean())

