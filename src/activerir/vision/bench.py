"""RGB-D throughput benchmark: frames per second of :class:`RGBDCamera`, batched and one by one.

Run it as a command (``python -m activerir.vision.bench --out bench/vision.json``); it prints
the numbers as JSON, with two ratios against references measured in the same run: batched over
one-frame-per-call rendering, and full RGB-D over depth alone (the cost of colour and shading
on top of the Embree ray casting).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import time
from dataclasses import dataclass

import numpy as np

from activerir.io import write_json_atomic
from activerir.scenes.scene import Box, Scene, box_faces, shoebox
from activerir.vision.camera import CameraConfig, RGBDCamera


def bench_poses(scene: Scene, n: int, seed: int = 0) -> np.ndarray:
    """(n, 3) poses at the scene's navigation nodes (random headings), or uniformly inside its
    bounds when it has no navigable node."""
    from activerir.scenes.navgrid import build_navgrid

    rng = np.random.default_rng(seed)
    nodes = build_navgrid(scene).nodes
    if len(nodes) == 0:
        lo, hi = scene.bounds[0, :2] + 0.3, scene.bounds[1, :2] - 0.3
        nodes = rng.uniform(lo, hi, size=(n, 2))
    xy = nodes[rng.integers(len(nodes), size=n)]
    return np.column_stack([xy, rng.uniform(-np.pi, np.pi, size=n)])


def bench_rgbd(
    scene: Scene,
    n_frames: int = 256,
    size: int = 128,
    batch: int = 32,
    poses: np.ndarray | None = None,
    seed: int = 0,
    repeats: int = 3,
) -> dict[str, float | int | str]:
    """Frames per second on ``scene``, all measured in this one call.

    Each method renders the same ``n_frames`` poses ``repeats`` times, the methods taking turns,
    and keeps its best time, so a burst of load from other processes on a shared machine
    spoils one repeat rather than the comparison.

    Returns:
        ``rgbd_fps`` (``render_batch`` on ``batch`` frames per call), ``rgbd_fps_single``
        (``render`` per frame), ``depth_fps`` (``depth_batch``: the ray casting alone), their
        ratios, the same rates in CPU time of this process (``*_cpu_fps``), and the settings.
    """
    if n_frames < 1 or batch < 1 or repeats < 1:
        raise ValueError(f"n_frames, batch and repeats must be positive, got {n_frames}, "
                         f"{batch} and {repeats}")
    camera = RGBDCamera(scene, CameraConfig(size=size))
    if poses is None:
        poses = bench_poses(scene, n_frames, seed)
    poses = np.asarray(poses, dtype=np.float64)[:n_frames]
    n = len(poses)
    camera.render_batch(poses[:2])  # warm up (Embree builds its BVH on the first cast)

    def batched() -> None:
        for i in range(0, n, batch):
            camera.render_batch(poses[i:i + batch])

    def single() -> None:
        for x, y, theta in poses:
            camera.render(x, y, theta)

    def depth() -> None:
        for i in range(0, n, batch):
            camera.depth_batch(poses[i:i + batch])

    methods = {"rgbd": batched, "rgbd_single": single, "depth": depth}
    wall = dict.fromkeys(methods, math.inf)
    cpu = dict.fromkeys(methods, math.inf)
    for _ in range(repeats):
        for name, run in methods.items():
            w0, c0 = time.perf_counter(), time.process_time()
            run()
            wall[name] = min(wall[name], time.perf_counter() - w0)
            cpu[name] = min(cpu[name], time.process_time() - c0)

    return {
        "scene": scene.name,
        "n_faces": int(len(scene.faces)),
        "n_frames": int(n),
        "size": int(size),
        "batch": int(batch),
        "rgbd_fps": n / wall["rgbd"],
        "rgbd_fps_single": n / wall["rgbd_single"],
        "depth_fps": n / wall["depth"],
        "batch_over_single": wall["rgbd_single"] / wall["rgbd"],
        "rgbd_over_depth": wall["depth"] / wall["rgbd"],
        "rgbd_cpu_fps": n / cpu["rgbd"],
        "rgbd_single_cpu_fps": n / cpu["rgbd_single"],
        "depth_cpu_fps": n / cpu["depth"],
        "cpu_count": os.cpu_count() or 0,
        "load_average_1min": os.getloadavg()[0],
        "machine": platform.processor() or platform.machine(),
    }


def furnished_shoebox() -> Scene:
    """A 7 x 5 x 2.7 m room with a few furniture boxes: the benchmark scene when the scene
    generator is not available."""
    room = shoebox((7.0, 5.0, 2.7), floor="wood_floor", wall="brick", ceiling="acoustic_tile")
    items = [Box("sofa", (0.4, 3.6, 0.0), (2.4, 4.6, 0.8)),
             Box("table", (3.0, 2.0, 0.0), (4.2, 2.8, 0.75)),
             Box("cabinet", (6.3, 0.3, 0.0), (6.8, 1.8, 2.0)),
             Box("window", (6.95, 2.5, 0.9), (7.0, 4.0, 2.1))]
    mats = {"sofa": "upholstery", "table": "wood", "cabinet": "laminate", "window": "glass"}
    from activerir.scenes.materials import label_index

    names = list(room.materials)
    verts, faces = [room.vertices], [room.faces]
    labels, mat_idx = [room.face_label], [room.face_material]
    for item in items:
        v, f = box_faces(np.array(item.lo), np.array(item.hi))
        if mats[item.label] not in names:
            names.append(mats[item.label])
        faces.append(f + sum(len(x) for x in verts))
        verts.append(v)
        labels.append(np.full(len(f), label_index(item.label), np.int16))
        mat_idx.append(np.full(len(f), names.index(mats[item.label]), np.int16))
    return Scene(name="bench-shoebox", vertices=np.concatenate(verts),
                 faces=np.concatenate(faces), face_label=np.concatenate(labels),
                 face_material=np.concatenate(mat_idx), materials=tuple(names), kind="shoebox",
                 ceiling_height=2.7, rooms=room.rooms, furniture=tuple(items))


@dataclass(frozen=True)
class BenchArgs:
    """Command-line settings of the RGB-D benchmark."""

    n_frames: int = 256
    """Frames rendered by each method."""
    size: int = 128
    """Image side in pixels."""
    batch: int = 32
    """Frames per render_batch call."""
    seed: int = 0
    """Seed of the generated scene and of the poses."""
    repeats: int = 3
    """Timed passes per method; the best counts."""
    out: str = ""
    """Write the results here as JSON (nothing written when empty)."""


def main(argv: list[str] | None = None) -> dict[str, object]:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    for name, default in vars(BenchArgs()).items():
        parser.add_argument(f"--{name.replace('_', '-')}", type=type(default), default=default)
    args = BenchArgs(**vars(parser.parse_args(argv)))
    results: dict[str, object] = {"config": vars(args)}
    scenes = [furnished_shoebox()]
    try:  # bench a generated scene too where this checkout has the generator
        from activerir.scenes.generator import generate_scene
    except ImportError:
        pass
    else:
        scenes.append(generate_scene(args.seed))
    for scene in scenes:
        results[scene.name] = bench_rgbd(scene, args.n_frames, args.size, args.batch,
                                         seed=args.seed, repeats=args.repeats)
    print(json.dumps(results, indent=2))
    if args.out:
        write_json_atomic(args.out, results)
    return results


if __name__ == "__main__":
    main()
