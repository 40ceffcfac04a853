"""Shared fixtures: the real tiny dataset, built once by the project's own builder.

The build is cached under ``.cache/test-data`` (hash-checked like every build: a stale or
corrupt file is rebuilt, never used), so a second test run starts at once.
"""

from __future__ import annotations

import functools
import os
from pathlib import Path

import pytest
import torch

# One intra-op thread: on a 2-core machine that is also building data, torch's spinning worker
# threads made single NAF fits take minutes instead of seconds.
os.environ.setdefault("OMP_NUM_THREADS", "1")
torch.set_num_threads(int(os.environ["OMP_NUM_THREADS"]))
# One engine thread: a newly constructed engine context repeats its Monte-Carlo draws only on
# one thread (reference.md Sec. 6; two fresh 2-thread contexts differed), so every render in
# the tests (and the tiny dataset they build) comes out the same on every run of a machine.
os.environ.setdefault("ACTIVERIR_ENGINE_THREADS", "1")

ROOT = Path(__file__).resolve().parents[1]
TEST_DATA = Path(os.environ.get("ACTIVERIR_TEST_DATA", ROOT / ".cache" / "test-data"))


# Built and loaded once per test process (cached here, so a fixture of any scope may use them).
@functools.cache
def _built_tiny_root() -> Path:
    from activerir.data.build import BuildConfig, build_split

    for split in ("train", "val", "test"):
        build_split(BuildConfig(split=split, profile="tiny", root=str(TEST_DATA), progress=False),
                    log=lambda _msg: None)
    return TEST_DATA


@functools.cache
def _loaded_tiny_data() -> dict:
    from activerir.data.build import load_split

    root = _built_tiny_root()
    return {s: load_split(s, "tiny", root) for s in ("train", "val", "test")}


@pytest.fixture(scope="package")
def tiny_root() -> Path:
    """Root folder holding the tiny dataset's train, val and test splits."""
    return _built_tiny_root()


@pytest.fixture(scope="package")
def tiny_data(tiny_root: Path):
    """The tiny dataset as {split: list[SceneData]} (the same objects in every test: do not
    modify them)."""
    return _loaded_tiny_data()


@pytest.fixture(autouse=True)
def _torch_seeded() -> None:
    """Every test starts from the same torch random state whatever ran before it (the suite
    runs in a random order: an unseeded model's weights would otherwise follow the order)."""
    torch.manual_seed(0)
