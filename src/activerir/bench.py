"""``activerir bench {sim,env,renderer}``: speed benchmarks. Each prints one JSON object as its
last line, with ratios against a reference measured in the same run."""

from __future__ import annotations

import json
import os
import platform
import statistics
import time
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class BenchArgs:
    """activerir bench"""

    target: str  # what to measure: sim, env or renderer
    pairs: int = 40  # sim: source/receiver pairs timed through engine and wrapper
    frames: int = 256  # sim: RGB-D frames timed
    scenes: int = 12  # sim: default scenes timed for scene_build_s
    seed: int = 0  # benchmark seed


def machine() -> dict[str, object]:
    return {"cpus": os.cpu_count(), "python": platform.python_version(),
            "platform": platform.platform(terse=True)}


def bench_sim(a: BenchArgs) -> dict[str, object]:
    """The world: engine vs wrapper cost, camera throughput, noise floor, scene build time."""
    from activerir.acoustics.bench import bench_engine
    from activerir.acoustics.engine import AcousticSimulator, EngineConfig
    from activerir.acoustics.spectrogram import PROFILES, stft_l1, stft_mag
    from activerir.data.profiles import get_data_profile
    from activerir.scenes.generator import generate_scene
    from activerir.scenes.navgrid import build_navgrid
    from activerir.scenes.splits import split_specs
    from activerir.vision.bench import bench_rgbd

    specs = split_specs("train")[: a.scenes]
    build_s = []
    for spec in specs:
        t0 = time.perf_counter()
        scene = generate_scene(spec.seed, kind=spec.kind, area=spec.area, name=spec.name)
        grid = build_navgrid(scene)
        build_s.append(time.perf_counter() - t0)
    scene = generate_scene(specs[0].seed, kind=specs[0].kind, area=specs[0].area,
                           name=specs[0].name)
    grid = build_navgrid(scene)
    prof = get_data_profile("cpu")
    cfg = EngineConfig(indirect_rays=prof.indirect_rays,
                       length=max(p.raw_length for p in PROFILES.values()))
    out: dict[str, object] = {"scene": scene.name, "floor_area_m2": round(scene.floor_area, 1)}
    out.update(bench_engine(scene, a.pairs, cfg))
    out.update(bench_rgbd(scene, n_frames=a.frames, size=128))

    rng = np.random.default_rng(a.seed)
    src = grid.nodes[rng.integers(grid.num_nodes, size=a.pairs)]
    rcv = np.column_stack([grid.nodes[rng.integers(grid.num_nodes, size=a.pairs)],
                           rng.integers(4, size=a.pairs) * np.pi / 2])
    sim = AcousticSimulator(scene, cfg)
    w1, w2 = sim.render(src, rcv), sim.render(src, rcv)
    out["noise_floor_stft_l1"] = {
        name: float(stft_l1(stft_mag(w1, p), stft_mag(w2, p)).mean())
        for name, p in PROFILES.items()
    }
    out["scene_build_s"] = statistics.median(build_s)
    out["scene_build_s_max"] = max(build_s)
    out["machine"] = machine()
    return out


def cmd_bench(a: BenchArgs) -> int:
    if a.target == "sim":
        result = bench_sim(a)
    elif a.target == "env":
        from activerir.env.bench import bench_env

        result = bench_env()
        result["machine"] = machine()
    elif a.target == "renderer":
        from activerir.models.bench import bench_renderer

        result = bench_renderer()
        result["machine"] = machine()
    else:
        raise SystemExit(f"unknown bench target {a.target!r}; expected sim, env or renderer")
    print(json.dumps(result, sort_keys=True))
    return 0


COMMANDS = {"bench": (BenchArgs, cmd_bench, "speed benchmarks (last line: JSON)", ("target",))}
