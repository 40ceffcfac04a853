"""Atomic, versioned, hash-checked files."""

from __future__ import annotations

import numpy as np
import pytest

from activerir.io import StaleFileError, atomic_path, config_hash, load_archive, save_archive


def test_roundtrip_and_header(tmp_path):
    p = tmp_path / "a.npz"
    save_archive(p, {"x": np.arange(5)}, {"note": "hi"}, kind="k", version=3, cfg_hash="abc")
    arrays, header = load_archive(p, kind="k", version=3, cfg_hash="abc")
    assert arrays["x"].tolist() == [0, 1, 2, 3, 4]
    assert header["meta"]["note"] == "hi"


@pytest.mark.parametrize("kw", [{"version": 4}, {"cfg_hash": "other"}, {"kind": "other"}])
def test_stale_files_are_detected(tmp_path, kw):
    p = tmp_path / "a.npz"
    save_archive(p, {"x": np.zeros(2)}, {}, kind="k", version=3, cfg_hash="abc")
    args = {"kind": "k", "version": 3, "cfg_hash": "abc"} | kw
    with pytest.raises(StaleFileError):
        load_archive(p, **args)


def test_corrupt_file_is_detected(tmp_path):
    p = tmp_path / "a.npz"
    save_archive(p, {"x": np.zeros(1000)}, {}, kind="k", version=1, cfg_hash="h")
    p.write_bytes(p.read_bytes()[:200])  # truncated, as after a crash mid-copy
    with pytest.raises(StaleFileError):
        load_archive(p, kind="k", version=1, cfg_hash="h")


def test_interrupted_write_leaves_no_file(tmp_path):
    target = tmp_path / "out.bin"
    with pytest.raises(KeyboardInterrupt):
        with atomic_path(target) as tmp:
            tmp.write_bytes(b"partial")
            raise KeyboardInterrupt
    assert not target.exists()
    assert list(tmp_path.iterdir()) == []


def test_config_hash_is_stable_and_sensitive():
    assert config_hash({"a": 1, "b": [1, 2]}) == config_hash({"b": [1, 2], "a": 1})
    assert config_hash({"a": 1}) != config_hash({"a": 2})
