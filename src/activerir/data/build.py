"""Build the per-scene dataset: scene, navigation graph, RGB-D and echo at every pose, fixed
evaluation queries with a low-noise ground truth (the mean of many independent renders), a
training query pool, and a second render for the engine's noise floor.

One file per scene under ``<root>/<profile>/<split>/<scene>.npz``, written atomically with a
format version and config hash. A build resumes: a scene whose file is present with the right
hash is skipped; a stale or corrupt one is rebuilt. Scenes are built in parallel worker
processes and can be sharded across machines (``shard=(rank, world)``).
"""

from __future__ import annotations

import multiprocessing as mp
import os
import time
from collections.abc import Callable, Iterator
from dataclasses import asdict
from pathlib import Path

import numpy as np

from activerir.data.profiles import BuildConfig, DataProfile, get_data_profile
from activerir.data.scene_data import DATA_FORMAT_VERSION, DATA_KIND, SceneData
from activerir.io import StaleFileError, config_hash, read_header, save_archive
from activerir.scenes.splits import SceneSpec, split_specs

#: bump when what a build writes changes meaning (forces a rebuild of old files)
BUILD_VERSION = 2  # 2: generator v2 (room characters), low-noise eval ground truth


def split_dir(root: str | Path, profile: str, split: str) -> Path:
    return Path(root) / profile / split


def scene_config(spec: SceneSpec, profile: DataProfile) -> dict[str, object]:
    """Everything that decides a scene file's content (hashed into the file)."""
    from activerir.acoustics.engine import EngineConfig
    from activerir.scenes.generator import GENERATOR_VERSION
    from activerir.scenes.navgrid import NavConfig
    from activerir.vision.camera import CameraConfig

    return {
        "build_version": BUILD_VERSION,
        "spec": asdict(spec),
        "profile": asdict(profile),
        "engine": asdict(_engine_config(profile, threads=1)) | {"threads": None},
        "camera": asdict(CameraConfig(size=profile.image_size)),
        "nav": asdict(NavConfig(spacing=profile.nav_spacing)),
        "engine_defaults": asdict(EngineConfig()),
        "generator_version": GENERATOR_VERSION,
    }


def _engine_config(profile: DataProfile, threads: int):  # -> EngineConfig
    from activerir.acoustics.engine import EngineConfig
    from activerir.acoustics.spectrogram import get_profile

    return EngineConfig(indirect_rays=profile.indirect_rays, threads=threads,
                        length=get_profile(profile.spec_profile).raw_length)


def _draw_queries(rng: np.random.Generator, nodes: np.ndarray, n: int
                  ) -> tuple[np.ndarray, np.ndarray]:
    """Queries uniform over (source node, receiver node, heading), as FS-RIR samples them."""
    src = nodes[rng.integers(len(nodes), size=n)]
    rcv_xy = nodes[rng.integers(len(nodes), size=n)]
    theta = rng.integers(4, size=n) * (np.pi / 2)
    return src.astype(np.float64), np.column_stack([rcv_xy, theta])


def build_scene(spec: SceneSpec, profile: DataProfile, out_path: Path, threads: int = 0,
                scene_dir: Path | None = None) -> dict[str, float]:
    """Build one scene's file; returns timings (s)."""
    from activerir.acoustics.clean import clean_magnitudes
    from activerir.acoustics.engine import AcousticSimulator
    from activerir.scenes.generator import generate_scene
    from activerir.scenes.navgrid import NavConfig, build_navgrid, navgrid_report
    from activerir.vision.camera import CameraConfig, RGBDCamera

    t0 = time.perf_counter()
    cfg = scene_config(spec, profile)
    h = config_hash(cfg)
    scene = generate_scene(spec.seed, kind=spec.kind, area=spec.area, name=spec.name)
    if scene_dir is not None:
        scene.save(scene_dir / spec.name)
    grid = build_navgrid(scene, NavConfig(spacing=profile.nav_spacing))
    t_scene = time.perf_counter()

    poses = np.column_stack([np.repeat(grid.nodes, 4, axis=0),
                             np.tile(np.arange(4) * (np.pi / 2), grid.num_nodes)])
    cam = RGBDCamera(scene, CameraConfig(size=profile.image_size))
    rgb, depth = cam.render_batch(poses)
    s = profile.image_size
    rgb = rgb.reshape(grid.num_nodes, 4, s, s, 3)
    depth = depth.reshape(grid.num_nodes, 4, s, s).astype(np.float16)
    t_vision = time.perf_counter()

    rng = np.random.default_rng([spec.seed, 7])  # queries depend on the scene seed only
    eval_src, eval_rcv = _draw_queries(rng, grid.nodes, profile.num_eval_queries)
    pool_src, pool_rcv = _draw_queries(rng, grid.nodes, profile.num_pool_queries)
    sim = AcousticSimulator(scene, _engine_config(profile, threads))
    echo = sim.echoes(poses).reshape(grid.num_nodes, 4, 2, -1)
    eval_wave = sim.render(eval_src, eval_rcv)
    pool_wave = sim.render(pool_src, pool_rcv)
    noise_wave = sim.render(eval_src, eval_rcv)  # an independent second render
    clean = clean_magnitudes(lambda: sim.render(eval_src, eval_rcv), profile.clean_renders,
                             profile.spec_profile)
    t_audio = time.perf_counter()

    from activerir.acoustics.spectrogram import stft_l1, stft_mag

    noise_floor = float(stft_l1(stft_mag(noise_wave, profile.spec_profile),
                                stft_mag(eval_wave, profile.spec_profile)).mean())
    meta = {
        "scene_id": spec.name, "dataset_profile": profile.name,
        "spec_profile": profile.spec_profile, "scene_digest": scene.digest(),
        "scene_kind": scene.kind, "scene_seed": scene.seed, "floor_area": scene.floor_area,
        "num_nodes": grid.num_nodes, "navgrid": navgrid_report(grid),
        "noise_floor_stft_l1": noise_floor,
        "clean_renders": clean.renders, "clean_residual_stft_l1": float(clean.residual().mean()),
        "ray_efficiency": float(getattr(sim, "ray_efficiency", float("nan"))),
        "timings": {"scene_s": t_scene - t0, "vision_s": t_vision - t_scene,
                    "audio_s": t_audio - t_vision},
        "config": cfg,
    }
    f16 = np.float16
    save_archive(out_path, {
        "nodes": grid.nodes, "neighbors": grid.neighbors, "geodesic": grid.geodesic.astype(
            np.float32), "rgb": rgb, "depth": depth, "echo": echo.astype(f16),
        "eval_src": eval_src, "eval_rcv": eval_rcv, "eval_wave": eval_wave.astype(f16),
        "pool_src": pool_src, "pool_rcv": pool_rcv, "pool_wave": pool_wave.astype(f16),
        "noise_wave": noise_wave.astype(f16), "eval_mag_a": clean.half_a.astype(f16),
        "eval_mag_b": clean.half_b.astype(f16),
    }, meta, kind=DATA_KIND, version=DATA_FORMAT_VERSION, cfg_hash=h, compress=True)
    return {"total_s": time.perf_counter() - t0, **meta["timings"]}


def is_current(path: Path, spec: SceneSpec, profile: DataProfile) -> bool:
    """True if ``path`` holds this scene built with this exact config (and is readable)."""
    if not path.exists():
        return False
    try:
        header = read_header(path)
    except StaleFileError:
        return False
    return (header.get("format_version") == DATA_FORMAT_VERSION
            and header.get("config_hash") == config_hash(scene_config(spec, profile)))


def _build_one(args: tuple[SceneSpec, DataProfile, str, int, str]) -> tuple[str, dict[str, float]]:
    spec, profile, out, threads, scene_dir = args
    return spec.name, build_scene(spec, profile, Path(out), threads, Path(scene_dir))


def build_split(config: BuildConfig, log: Callable[[str], None] = print) -> list[Path]:
    """Build (or resume) a split; returns the paths of all its scene files of this shard."""
    profile = get_data_profile(config.profile)
    n = config.num_scenes if config.num_scenes is not None else profile.scenes_in(config.split)
    specs = split_specs(config.split, n, tiny=profile.tiny_scenes)
    rank, world = config.shard
    if not (0 <= rank < world):
        raise ValueError(f"shard {rank}/{world}: expected 0 <= rank < world")
    specs = specs[rank::world]
    out_dir = split_dir(config.root, profile.name, config.split)
    scene_dir = Path(config.root) / profile.name / "scenes"
    out_dir.mkdir(parents=True, exist_ok=True)
    scene_dir.mkdir(parents=True, exist_ok=True)
    paths = [out_dir / f"{s.name}.npz" for s in specs]
    todo = [(s, p) for s, p in zip(specs, paths, strict=True) if not is_current(p, s, profile)]
    log(f"{config.split}/{profile.name}: {len(specs)} scenes, {len(specs) - len(todo)} "
        f"up to date, {len(todo)} to build -> {out_dir}")
    if not todo:
        return paths
    workers = max(1, min(config.workers, len(todo)))
    from activerir.acoustics.engine_config import default_threads

    threads = config.threads or max(1, default_threads() // workers)
    jobs = [(s, profile, str(p), threads, str(scene_dir)) for s, p in todo]
    from tqdm import tqdm

    bar = tqdm(total=len(jobs), desc=f"build {config.split}", unit="scene",
               disable=not config.progress)
    try:
        if workers == 1:
            for job in jobs:
                name, t = _build_one(job)
                bar.set_postfix_str(f"{name} {t['total_s']:.1f}s")
                bar.update()
        else:
            with mp.get_context("spawn").Pool(workers) as pool:
                for name, t in pool.imap_unordered(_build_one, jobs):
                    bar.set_postfix_str(f"{name} {t['total_s']:.1f}s")
                    bar.update()
    finally:
        bar.close()
    return paths


def ensure_split(split: str, profile: str = "cpu", root: str | Path = "data",
                 build_missing: bool = True, log: Callable[[str], None] = print,
                 switch: str = "") -> list[SceneData]:
    """Load a built split, first building its missing or stale scenes if ``build_missing``
    (with a progress bar; files written atomically and hash-checked like every build, so an
    interrupted first use resumes). Without ``build_missing`` the error of :func:`load_split`
    says how to build it; ``switch`` names the caller's option that turns building on or off.
    """
    try:
        return load_split(split, profile, root)
    except (FileNotFoundError, StaleFileError) as exc:
        if not build_missing:
            if switch:
                raise type(exc)(f"{exc} (building on first use is off: {switch})") from exc
            raise
        reason = str(exc).split("; run:")[0]
    prof = get_data_profile(profile)
    workers = max(1, os.cpu_count() or 1)
    off = f" ({switch} turns this off)" if switch else ""
    log(f"activerir: the {prof.name} {split} split under {Path(root).resolve()} is not built "
        f"({reason}); building its missing scenes now with {workers} worker(s), a one-off that "
        f"resumes if interrupted{off}")
    build_split(BuildConfig(split=split, profile=prof.name, root=str(root), workers=workers,
                            threads=1), log=log)
    return load_split(split, profile, root)


def split_scene_ids(split: str, profile: str = "cpu") -> list[str]:
    """The scene ids of a split of ``profile``, in order, whether built or not."""
    prof = get_data_profile(profile)
    return [s.name for s in split_specs(split, prof.scenes_in(split), tiny=prof.tiny_scenes)]


def ensure_scene(split: str, scene_id: str, profile: str = "cpu", root: str | Path = "data",
                 build_missing: bool = True, log: Callable[[str], None] = print,
                 switch: str = "") -> SceneData:
    """One scene of a split, loaded; first built (one line logged saying what and where) if
    its file is missing or stale and ``build_missing``, else the error says how to build it.
    The file is the one :func:`build_split` writes (atomic, hash-checked), so an environment
    that builds its scenes as episodes reach them and ``activerir build-data`` share them."""
    prof = get_data_profile(profile)
    specs = {s.name: s for s in split_specs(split, prof.scenes_in(split),
                                            tiny=prof.tiny_scenes)}
    if scene_id not in specs:
        raise ValueError(f"unknown scene id {scene_id!r} in the {prof.name} {split} split; "
                         f"available: {', '.join(specs)}")
    spec = specs[scene_id]
    path = split_dir(root, prof.name, split) / f"{scene_id}.npz"
    h = config_hash(scene_config(spec, prof))
    hint = f"run: activerir build-data --split {split} --profile {prof.name} --root {root}"
    if not is_current(path, spec, prof):
        if not build_missing:
            off = f" (building on first use is off: {switch})" if switch else ""
            if not path.exists():
                raise FileNotFoundError(f"{path} is missing; {hint}{off}")
            try:
                SceneData.load(path, cfg_hash=h)
            except StaleFileError as exc:
                raise StaleFileError(f"{exc}; {hint}{off}") from exc
            raise StaleFileError(f"{path} was built by another version or config; {hint}{off}")
        from activerir.acoustics.engine_config import default_threads

        threads = default_threads()
        on = f"; {switch} turns this off" if switch else ""
        log(f"activerir: building scene {scene_id} ({'stale' if path.exists() else 'missing'}"
            f", 1 of the {len(specs)} of the {prof.name} {split} split, the others as episodes "
            f"reach them) -> {path}{on}")
        scene_dir = Path(root) / prof.name / "scenes"
        path.parent.mkdir(parents=True, exist_ok=True)
        scene_dir.mkdir(parents=True, exist_ok=True)
        build_scene(spec, prof, path, threads, scene_dir)
    try:
        return SceneData.load(path, cfg_hash=h)
    except StaleFileError as exc:
        raise StaleFileError(f"{exc}; {hint}") from exc


def load_split(split: str, profile: str = "cpu", root: str | Path = "data",
               num_scenes: int | None = None) -> list[SceneData]:
    """Load a built split; a clear error says how to build it if it is missing or stale."""
    return list(iter_split(split, profile, root, num_scenes))


def iter_split(split: str, profile: str = "cpu", root: str | Path = "data",
               num_scenes: int | None = None, only: set[int] | None = None
               ) -> Iterator[SceneData]:
    """The scenes of :func:`load_split`, loaded one at a time (a consumer that keeps none
    holds one scene in memory, not the split); every file is checked to exist before the
    first is loaded, so a missing one stops the work before it starts. ``only``: the indices
    (in split order) of the scenes to load, the others skipped unread."""
    prof = get_data_profile(profile)
    n = num_scenes if num_scenes is not None else prof.scenes_in(split)
    specs = split_specs(split, n, tiny=prof.tiny_scenes)
    out_dir = split_dir(root, prof.name, split)
    hint = f"run: activerir build-data --split {split} --profile {prof.name} --root {root}"
    paths = [out_dir / f"{spec.name}.npz" for spec in specs]
    for path in paths:
        if not path.exists():
            raise FileNotFoundError(f"{path} is missing; {hint}")
    for i, (spec, path) in enumerate(zip(specs, paths, strict=True)):
        if only is not None and i not in only:
            continue
        try:
            yield SceneData.load(path, cfg_hash=config_hash(scene_config(spec, prof)))
        except StaleFileError as exc:
            raise StaleFileError(f"{exc}; {hint}") from exc
