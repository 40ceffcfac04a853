"""Environment speed benchmark: ``activerir bench env`` or
``python -m activerir.env.bench [--root R --profile P]``.

Measures steps per second of the single environment and of the batched one (64 episodes,
64 x 64 images), both without the acoustic reward (its weight set to 0: it is the acoustic
model's cost, reported separately), the milliseconds the acoustic reward costs per sample with
:class:`~activerir.env.models.NearestEchoModel`, and, as a reference measured in the same run,
a raw numpy loop doing the gathers a batched step's observation needs (rgb, depth, map crop and
echo indexing for 64 episodes); ratios compare against it. ``activerir bench env`` adds the
guided env's rate (:func:`activerir.agents.guide.bench_guide`).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from collections.abc import Callable, Sequence

import numpy as np

from activerir.data.scene_data import SceneData
from activerir.env.config import RewardConfig
from activerir.env.environment import PROFILE_VAR, ROOT_VAR, ActiveAcousticSamplingEnv
from activerir.env.vector import ActiveAcousticSamplingVectorEnv

NO_ACOUSTIC = RewardConfig(acoustic=0.0, final=0.0)


def _steps_per_s(step, n: int) -> float:
    t0 = time.perf_counter()
    for _ in range(n):
        step()
    return n / (time.perf_counter() - t0)


DEFAULT_ROOT = ".cache/data"


def bench_data(root: str | None = None, profile: str | None = None, split: str = "train",
               log: Callable[[str], None] = print) -> tuple[list[SceneData], dict[str, object]]:
    """The benchmark's scenes and a description of them: ``split`` of ``profile`` (default
    ``$ACTIVERIR_DATA_PROFILE`` or tiny) under ``root`` (default ``$ACTIVERIR_DATA_ROOT`` or
    .cache/data). A missing or stale tiny split is built there first (about a minute)."""
    from activerir.data.build import BuildConfig, build_split, load_split
    from activerir.io import StaleFileError

    root = root or os.environ.get(ROOT_VAR) or DEFAULT_ROOT
    profile = profile or os.environ.get(PROFILE_VAR) or "tiny"
    try:
        scenes = load_split(split, profile, root)
    except (FileNotFoundError, StaleFileError):
        if profile != "tiny":
            raise
        build_split(BuildConfig(split=split, profile=profile, root=root, progress=False),
                    log=log)
        scenes = load_split(split, profile, root)
    desc = {"root": str(root), "profile": profile, "split": split,
            "scenes": [s.scene_id for s in scenes],
            "nodes": int(sum(s.num_nodes for s in scenes))}
    return scenes, desc


def bench_env(scenes: Sequence[SceneData] | None = None, num_envs: int = 64,
              image_size: int = 64, steps: int = 2000, batched_steps: int = 200, seed: int = 0,
              ) -> dict[str, object]:
    """Speeds on ``scenes`` (default: :func:`bench_data`'s; see the module docstring); all
    rates in steps per second, ``data`` says which scenes were used."""
    data: dict[str, object] = {"scenes": [s.scene_id for s in scenes or []]}
    if scenes is None:
        scenes, data = bench_data(log=lambda m: print(m, file=sys.stderr))
    rng = np.random.default_rng(seed)
    env = ActiveAcousticSamplingEnv(scenes=scenes, reward=NO_ACOUSTIC, image_size=image_size)
    env.reset(seed=seed)
    actions = rng.integers(6, size=steps)
    it = iter(actions)

    def single() -> None:
        _, _, _, trunc, _ = env.step(int(next(it)))
        if trunc:
            env.reset()

    single_rate = _steps_per_s(single, steps)

    venv = ActiveAcousticSamplingVectorEnv(num_envs, scenes=scenes, reward=NO_ACOUSTIC,
                                           image_size=image_size, tables=None)
    venv.reset(seed=seed)
    batch_actions = rng.integers(6, size=(batched_steps, num_envs))
    bit = iter(batch_actions)
    batched_rate = _steps_per_s(lambda: venv.step(next(bit)), batched_steps) * num_envs

    # acoustic reward: time the model's calls on sampling steps of a full-budget episode
    aenv = ActiveAcousticSamplingEnv(scenes=scenes, image_size=image_size)
    aenv.reset(seed=seed)
    core = aenv.core
    n_samples, t_acoustic = 0, 0.0
    for _ in range(aenv.config.sample_budget):
        aenv.step(1)  # MoveForward + Sample: every step adds one sample
        t0 = time.perf_counter()
        core.context_errors(0)
        t_acoustic += time.perf_counter() - t0
        n_samples += 1
    reward_ms = 1e3 * t_acoustic / n_samples

    # reference: the observation gathers of one batched step, as a bare numpy loop
    tab = venv.tables
    nv = len(tab.rgb)
    views = rng.integers(nv, size=(batched_steps, num_envs))
    grid = np.zeros((num_envs, tab.grid_size), np.uint32)
    centre = rng.integers(tab.grid_size // 3, tab.grid_size // 2, size=num_envs)
    base = (np.arange(num_envs) * tab.grid_size + centre)[:, None, None]

    counter = iter(range(batched_steps))

    def raw() -> None:
        v = views[next(counter)]
        _ = (tab.rgb[v], tab.depth[v], tab.echo_logmag[v], grid.reshape(-1)[base + tab.crop[v % 4]])

    raw_rate = _steps_per_s(raw, batched_steps) * num_envs
    return {
        "data": data,
        "single_env_steps_per_s": single_rate,
        "batched_steps_per_s": batched_rate,
        "num_envs": float(num_envs),
        "image_size": float(image_size),
        "reward_ms_per_sample": reward_ms,
        "reference_gather_steps_per_s": raw_rate,
        "batched_over_reference": batched_rate / raw_rate,
        "single_over_reference": single_rate / raw_rate,
    }


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--root", default=None, help=f"dataset root (default: ${ROOT_VAR} or "
                   f"{DEFAULT_ROOT})")
    p.add_argument("--profile", default=None, help=f"dataset profile (default: ${PROFILE_VAR} "
                   "or tiny)")
    p.add_argument("--split", default="train")
    args = p.parse_args(argv)
    scenes, data = bench_data(args.root, args.profile, args.split,
                              log=lambda m: print(m, file=sys.stderr))
    result = bench_env(scenes)
    result["data"] = data
    print(json.dumps(result, sort_keys=True))  # the last line: one JSON object


if __name__ == "__main__":
    main()
