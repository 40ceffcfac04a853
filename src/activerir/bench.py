"""``activerir bench {sim,env,renderer,policy}``: speed benchmarks. Each prints one JSON object
as its last line, with ratios against a reference measured in the same run."""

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

    target: str  # what to measure: sim, env, renderer or policy
    pairs: int = 40  # sim: source/receiver pairs timed through engine and wrapper
    frames: int = 256  # sim: RGB-D frames timed
    scenes: int = 12  # sim: default scenes timed for scene_generate_s
    root: str = "data"  # sim: dataset root whose stored build timings give scene_build_s
    seed: int = 0  # benchmark seed
    policy_preset: str = "fast"  # policy: the policy preset timed (fast, cpu, paper, tiny)
    policy_steps: int = 0  # policy: rollout steps per environment (0: one episode, T + 1)
    policy_defer: bool = False  # policy: acoustic rewards batched at the rollout's end
    policy_queries: int = 60  # policy: K, fixed queries of the acoustic reward
    policy_threads: int = 2  # policy: torch threads in all (the target is for 2 cores)
    policy_procs: int = 2  # policy: DD-PPO processes sharing the threads (1: one process)
    policy_reward: str = "default"  # policy: reward renderer: default (FS-RIR) or a .pt (or level)
    renderer_preset: str = "default"  # renderer: FS-RIR preset timed (default: the committed's)


def machine() -> dict[str, object]:
    return {"cpus": os.cpu_count(), "python": platform.python_version(),
            "platform": platform.platform(terse=True)}


def bench_sim(a: BenchArgs) -> dict[str, object]:
    """The world: engine vs wrapper cost, camera throughput, noise floor, scene build time.

    Engine and wrapper run the same pairs with the same config (rays, threads, IR length),
    interleaved pair by pair (see :func:`activerir.acoustics.bench.bench_engine`). The noise
    floor of each spectrogram profile is measured with the rays of the dataset profile that
    uses it (cpu: 500, paper: 1000), as the dataset stores it. The machine's load average is
    reported at the start and the end: on a shared machine every number here is depressed.
    """
    from activerir.acoustics.bench import bench_engine
    from activerir.acoustics.engine import AcousticSimulator, EngineConfig
    from activerir.acoustics.spectrogram import PROFILES, stft_l1, stft_mag
    from activerir.data.profiles import DATA_PROFILES
    from activerir.scenes.generator import generate_scene
    from activerir.scenes.navgrid import build_navgrid
    from activerir.scenes.splits import split_specs
    from activerir.vision.bench import bench_rgbd

    t_start = time.perf_counter()
    load_start = os.getloadavg()
    specs = split_specs("train")[: a.scenes]
    build_s = []
    for spec in specs:
        t0 = time.perf_counter()
        scene = generate_scene(spec.seed, kind=spec.kind, area=spec.area, name=spec.name)
        build_navgrid(scene)
        build_s.append(time.perf_counter() - t0)
    scene = generate_scene(specs[0].seed, kind=specs[0].kind, area=specs[0].area,
                           name=specs[0].name)
    grid = build_navgrid(scene)
    length = max(p.raw_length for p in PROFILES.values())
    cfg = EngineConfig(indirect_rays=DATA_PROFILES["cpu"].indirect_rays, length=length)
    out: dict[str, object] = {"scene": scene.name, "floor_area_m2": round(scene.floor_area, 1)}
    out.update(bench_engine(scene, a.pairs, cfg, seed=a.seed))
    out.update(bench_rgbd(scene, n_frames=a.frames, size=128, seed=a.seed))

    rng = np.random.default_rng(a.seed)
    src = grid.nodes[rng.integers(grid.num_nodes, size=a.pairs)]
    rcv = np.column_stack([grid.nodes[rng.integers(grid.num_nodes, size=a.pairs)],
                           rng.integers(4, size=a.pairs) * np.pi / 2])
    floors, floor_rays = {}, {}
    for data in (DATA_PROFILES["cpu"], DATA_PROFILES["paper"]):
        sp = PROFILES[data.spec_profile]
        sim = AcousticSimulator(scene, EngineConfig(indirect_rays=data.indirect_rays,
                                                    length=sp.raw_length))
        w1, w2 = sim.render(src, rcv), sim.render(src, rcv)
        sim.close()
        floors[sp.name] = float(stft_l1(stft_mag(w1, sp), stft_mag(w2, sp)).mean())
        floor_rays[sp.name] = data.indirect_rays
    out["noise_floor_stft_l1"] = floors
    out["noise_floor_rays"] = floor_rays
    out["noise_floor_pairs"] = a.pairs
    out["scene_generate_s"] = statistics.median(build_s)
    out["scene_generate_s_max"] = max(build_s)
    out["scene_generate_what"] = f"generate_scene + build_navgrid, {len(build_s)} train scenes"
    out.update(dataset_build_stats(a.root))
    out["targets"] = {"overhead_ratio_max": 1.10, "rgbd_fps_min": 200.0}
    out["load_average"] = {"start": list(load_start), "end": list(os.getloadavg())}
    out["bench_s"] = time.perf_counter() - t_start
    out["machine"] = machine()
    return out


def dataset_build_stats(root: str, profile: str = "cpu") -> dict[str, object]:
    """``scene_build_s``: the median time one default scene took to build in full (geometry,
    RGB-D, echoes, queries, noise floor), read from the timings each dataset file stores, with
    the dataset's size on disk. Files built on a loaded machine carry that load in their time."""
    from activerir.io import StaleFileError, read_header

    base = os.path.join(root, profile)
    totals, size, files = [], 0, 0
    for split in ("train", "val", "test"):
        folder = os.path.join(base, split)
        if not os.path.isdir(folder):
            continue
        for name in sorted(os.listdir(folder)):
            if not name.endswith(".npz"):
                continue
            path = os.path.join(folder, name)
            try:
                meta = read_header(path)["meta"]
            except (StaleFileError, KeyError):
                continue
            t = meta.get("timings", {})
            totals.append(sum(float(v) for v in t.values()))
            size += os.path.getsize(path)
            files += 1
    if not totals:
        return {"scene_build_s": None, "scene_build_what": f"no {profile} dataset under {root}: "
                f"run activerir build-data --profile {profile}"}
    return {"scene_build_s": statistics.median(totals), "scene_build_s_max": max(totals),
            "scene_build_what": f"full per-scene build, {files} {profile} dataset files",
            "dataset_files": files, "dataset_bytes": size}


def committed_preset() -> str:
    """The FS-RIR preset of the committed renderer (cpu if this checkout has none)."""
    from activerir.models.checkpoint import read_checkpoint
    from activerir.models.pretrained import default_weights

    weights = default_weights()
    return "cpu" if weights is None else str(read_checkpoint(weights)["config"]["preset"])


def cmd_bench(a: BenchArgs) -> int:
    if a.target == "sim":
        result = bench_sim(a)
    elif a.target == "env":
        import sys

        from activerir.agents.guide import bench_guide
        from activerir.env.bench import bench_data, bench_env

        scenes, data = bench_data(log=lambda m: print(m, file=sys.stderr))
        result = bench_env(scenes)
        result["data"] = data
        result.update(bench_guide(scenes, result["batched_steps_per_s"]))
        result["machine"] = machine()
    elif a.target == "renderer":
        from activerir.models.bench import bench_renderer

        result = bench_renderer(committed_preset() if a.renderer_preset == "default"
                                else a.renderer_preset)
        result["machine"] = machine()
    elif a.target == "policy":
        from activerir.training.bench import bench_policy

        result = bench_policy(preset=a.policy_preset, steps=a.policy_steps, seed=a.seed,
                              defer_rewards=a.policy_defer, reward_queries=a.policy_queries,
                              threads=a.policy_threads, reward_weights=a.policy_reward,
                              procs=a.policy_procs)
        result["machine"] = machine()
    else:
        raise SystemExit(f"unknown bench target {a.target!r}; expected sim, env, renderer or "
                         "policy")
    print(json.dumps(result, sort_keys=True))
    return 0


COMMANDS = {"bench": (BenchArgs, cmd_bench, "speed benchmarks (last line: JSON)", ("target",))}
