"""Issue 12: ``gymnasium.make("activerir/ActiveAcousticSampling-v0")`` on a fresh install raised
FileNotFoundError, the default dataset not being built. Then the whole missing split was built
at ``make`` (56 cpu scenes before the first observation: issue 23). Now a reset builds the one
scene its episode starts in, if missing or stale, saying so in one line, into the same
hash-checked, atomically written file ``activerir build-data`` writes; the other scenes wait
for the episodes that reach them. ``ACTIVERIR_BUILD_MISSING=0`` (or ``build_missing=False``)
turns building off, and the error then says how to build the dataset.

Run on the tiny profile (two training scenes) in an empty temporary data root.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

from activerir.data.build import split_scene_ids
from activerir.env.environment import (
    BUILD_VAR,
    ENV_ID,
    PROFILE_VAR,
    ROOT_VAR,
    ActiveAcousticSamplingEnv,
)
from activerir.io import StaleFileError


def test_regression_a_reset_builds_only_the_scene_it_starts_in(
        tiny_data, tmp_path, monkeypatch: pytest.MonkeyPatch,
        capsys: pytest.CaptureFixture[str]) -> None:
    root = tmp_path / "data"
    train = root / "tiny" / "train"
    monkeypatch.setenv(ROOT_VAR, str(root))
    monkeypatch.setenv(PROFILE_VAR, "tiny")
    monkeypatch.delenv(BUILD_VAR, raising=False)
    ids = split_scene_ids("train", "tiny")
    assert len(ids) == 2

    env = gym.make(ENV_ID)
    assert not train.exists()  # make builds nothing
    obs, info = env.reset(seed=0)
    first = info["scene_id"]
    assert [p.name for p in train.iterdir()] == [f"{first}.npz"]  # one scene, not the split
    assert env.observation_space.contains(obs)
    err = capsys.readouterr().err
    building = [line for line in err.splitlines() if "building" in line]
    assert len(building) == 1 and f"building scene {first} (missing" in building[0]
    assert f"{BUILD_VAR}=0 turns this off" in building[0]
    built = (train / f"{first}.npz").stat().st_mtime_ns

    # the same seed starts the same episode as on the whole split loaded at once
    eager = ActiveAcousticSamplingEnv("train", "tiny", scenes=tiny_data["train"])
    obs2, info2 = eager.reset(seed=0)
    assert (info2["scene_id"], info2["node"], info2["heading"]) == (
        first, info["node"], info["heading"])
    assert eager.observation_space == env.unwrapped.observation_space
    for k in ("rgb", "map", "pose"):
        np.testing.assert_array_equal(obs[k], obs2[k])

    # the other scene is built only by an episode that reaches it; turned off, a clear error
    # names the file and the command that builds it, at that reset
    other = next(i for i in ids if i != first)
    monkeypatch.setenv(BUILD_VAR, "0")
    off = gym.make(ENV_ID)
    off.reset(options={"scene_id": first})  # built already: fine
    with pytest.raises(FileNotFoundError, match=rf"{other}.npz is missing; run: activerir "
                       rf"build-data --split train --profile tiny --root {root} \(building "
                       rf"on first use is off: build_missing=False or {BUILD_VAR}=0\)"):
        off.reset(options={"scene_id": other})
    (train / f"{other}.npz").write_bytes(b"PK\x03\x04 an interrupted copy")  # never used
    with pytest.raises(StaleFileError, match="corrupt.*run: activerir build-data"):
        gym.make(ENV_ID, build_missing=False).reset(options={"scene_id": other})
    with pytest.raises(ValueError, match="unknown scene id 'nowhere'"):
        off.reset(options={"scene_id": "nowhere"})
    monkeypatch.setenv(BUILD_VAR, "maybe")
    with pytest.raises(ValueError, match=rf"\${BUILD_VAR}='maybe': expected 0"):
        gym.make(ENV_ID)
    monkeypatch.delenv(BUILD_VAR)

    # the built scene is current: later resets in it build nothing and keep its file
    capsys.readouterr()
    env.reset(seed=1, options={"scene_id": first})
    env.step(env.action_space.sample())
    env.close()
    assert "building" not in capsys.readouterr().err
    assert (train / f"{first}.npz").stat().st_mtime_ns == built
