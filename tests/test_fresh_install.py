"""Issue 12: ``gymnasium.make("activerir/ActiveAcousticSampling-v0")`` on a fresh install raised
FileNotFoundError, the default dataset not being built. Now the missing (or stale) scenes are
built on first use, with a progress bar, into the same hash-checked, atomically written files
``activerir build-data`` writes; ``ACTIVERIR_BUILD_MISSING=0`` (or ``build_missing=False``)
turns that off, and the error then says how to build the dataset.

Run on the tiny profile in a temporary data root: one of its two training scenes is copied in
from the test dataset (current: it must be kept), the other is missing, then corrupt.
"""

from __future__ import annotations

import shutil
from pathlib import Path

import gymnasium as gym
import pytest

from activerir.data.build import load_split
from activerir.env.environment import BUILD_VAR, ENV_ID, PROFILE_VAR, ROOT_VAR
from activerir.io import StaleFileError

KEPT, BUILT = "tiny-train-000-apartment.npz", "tiny-train-001-apartment.npz"


def test_regression_gym_make_with_defaults_builds_the_missing_scenes(
        tiny_root: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
        capsys: pytest.CaptureFixture[str]) -> None:
    root = tmp_path / "data"
    train = root / "tiny" / "train"
    train.mkdir(parents=True)
    shutil.copy(tiny_root / "tiny" / "train" / KEPT, train / KEPT)
    kept_mtime = (train / KEPT).stat().st_mtime_ns
    monkeypatch.setenv(ROOT_VAR, str(root))
    monkeypatch.setenv(PROFILE_VAR, "tiny")

    # turned off: a clear error naming the file and the command that builds it
    monkeypatch.delenv(BUILD_VAR, raising=False)
    with pytest.raises(FileNotFoundError, match="building on first use is off"):
        gym.make(ENV_ID, build_missing=False)
    monkeypatch.setenv(BUILD_VAR, "0")
    with pytest.raises(FileNotFoundError, match=rf"{BUILT} is missing; run: activerir "
                       rf"build-data --split train --profile tiny --root {root} \(building "
                       rf"on first use is off: build_missing=False or {BUILD_VAR}=0\)"):
        gym.make(ENV_ID)
    (train / BUILT).write_bytes(b"PK\x03\x04 an interrupted copy")  # corrupt: never used
    with pytest.raises(StaleFileError, match="corrupt.*run: activerir build-data"):
        gym.make(ENV_ID)
    monkeypatch.setenv(BUILD_VAR, "maybe")
    with pytest.raises(ValueError, match=rf"\${BUILD_VAR}='maybe': expected 0"):
        gym.make(ENV_ID)
    capsys.readouterr()

    # the default: built on first use, the current file kept, nothing half-written left
    monkeypatch.delenv(BUILD_VAR)
    env = gym.make(ENV_ID)
    obs, info = env.reset(seed=0)
    assert info["scene_id"] in (KEPT[:-4], BUILT[:-4])
    env.step(env.action_space.sample())
    env.close()
    err = capsys.readouterr().err
    assert "not built" in err and f"{BUILD_VAR}=0 turns this off" in err
    assert "build train" in err and "1/1" in err  # the progress bar, one scene to build
    assert (train / KEPT).stat().st_mtime_ns == kept_mtime
    assert sorted(p.name for p in train.iterdir()) == [KEPT, BUILT]
    assert [s.scene_id for s in load_split("train", "tiny", root)] == [KEPT[:-4], BUILT[:-4]]

    # a second make finds everything current and builds nothing
    gym.make(ENV_ID).close()
    assert "build" not in capsys.readouterr().err
