"""Atomic, versioned, hash-checked files: everything activerir writes goes through here.

A file is written to a temporary name beside its target and renamed into place, so an
interrupted write never leaves a partial file. Every archive carries a format version and the
hash of the config that produced it; readers compare both and treat a mismatch (or a corrupt
file) as stale, so callers rebuild instead of using it.
"""

from __future__ import annotations

import contextlib
import dataclasses
import hashlib
import json
import os
import shlex
import tempfile
import zipfile
from collections.abc import Iterator, Mapping
from pathlib import Path
from typing import Any

import numpy as np


class StaleFileError(RuntimeError):
    """A cached file exists but was made by another format version or config, or is corrupt."""


def _jsonable(obj: Any) -> Any:
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        return {f.name: _jsonable(getattr(obj, f.name)) for f in dataclasses.fields(obj)}
    if isinstance(obj, Mapping):
        return {str(k): _jsonable(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [_jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, Path):
        return str(obj)
    return obj


def to_jsonable(obj: Any) -> Any:
    """Dataclasses, mappings, sequences and numpy values as plain JSON types."""
    return _jsonable(obj)


def config_hash(config: Any, length: int = 16) -> str:
    """A stable short hash of a config (dataclass, mapping or JSON-able value)."""
    blob = json.dumps(_jsonable(config), sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(blob.encode()).hexdigest()[:length]


def file_digest(path: str | Path) -> str:
    """The first 16 hex digits of a file's SHA-256 (identifies a weights file)."""
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()[:16]


@contextlib.contextmanager
def atomic_path(path: str | os.PathLike[str], suffix: str = "") -> Iterator[Path]:
    """Yield a temporary path beside ``path``; rename it onto ``path`` only on success."""
    target = Path(path)
    target.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{target.name}.", suffix=suffix + ".tmp", dir=target.parent)
    os.close(fd)
    tmp_path = Path(tmp)
    umask = os.umask(0)
    os.umask(umask)
    os.chmod(tmp_path, 0o666 & ~umask)  # mkstemp makes 0600; the result is an ordinary file
    try:
        yield tmp_path
        os.replace(tmp_path, target)
    finally:
        if tmp_path.exists():
            tmp_path.unlink()


def write_text_atomic(path: str | os.PathLike[str], text: str) -> None:
    with atomic_path(path) as tmp:
        tmp.write_text(text)


def save_figure_atomic(fig: Any, path: str | os.PathLike[str], dpi: int = 120) -> Path:
    """Write a matplotlib figure as a PNG atomically and close it; returns the path."""
    import matplotlib.pyplot as plt

    with atomic_path(path, suffix=".png") as tmp:
        fig.savefig(tmp, dpi=dpi, format="png")
    plt.close(fig)
    return Path(path)


def write_json_atomic(path: str | os.PathLike[str], obj: Any) -> None:
    write_text_atomic(path, json.dumps(_jsonable(obj), indent=2, sort_keys=True) + "\n")


def save_archive(
    path: str | os.PathLike[str],
    arrays: Mapping[str, np.ndarray],
    meta: Mapping[str, Any],
    *,
    kind: str,
    version: int,
    cfg_hash: str,
    compress: bool = False,
) -> None:
    """Write arrays plus JSON metadata as one ``.npz``, atomically, with version and hash."""
    header = {"kind": kind, "format_version": version, "config_hash": cfg_hash, "meta": meta}
    payload = {k: np.asarray(v) for k, v in arrays.items()}
    payload["__header__"] = np.frombuffer(
        json.dumps(_jsonable(header)).encode(), dtype=np.uint8
    )
    with atomic_path(path, suffix=".npz") as tmp:
        with open(tmp, "wb") as fh:
            (np.savez_compressed if compress else np.savez)(fh, **payload)


def read_header(path: str | os.PathLike[str]) -> dict[str, Any]:
    """The header of an archive written by :func:`save_archive`; StaleFileError if unreadable."""
    try:
        with np.load(path, allow_pickle=False) as z:
            return json.loads(bytes(z["__header__"]).decode())
    except (OSError, KeyError, ValueError, zipfile.BadZipFile, EOFError) as exc:
        raise StaleFileError(f"{path}: unreadable or corrupt archive ({exc})") from exc


def load_archive(
    path: str | os.PathLike[str],
    *,
    kind: str,
    version: int,
    cfg_hash: str | None = None,
) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
    """Read an archive, checking kind, format version and (if given) config hash.

    Raises:
        FileNotFoundError: no such file.
        StaleFileError: corrupt, or written by another version or config.
    """
    if not Path(path).exists():
        raise FileNotFoundError(path)
    header = read_header(path)
    if header.get("kind") != kind:
        raise StaleFileError(f"{path}: holds a {header.get('kind')!r}, expected {kind!r}")
    if header.get("format_version") != version:
        raise StaleFileError(
            f"{path}: format version {header.get('format_version')}, expected {version}; rebuild it"
        )
    if cfg_hash is not None and header.get("config_hash") != cfg_hash:
        raise StaleFileError(
            f"{path}: config hash {header.get('config_hash')}, expected {cfg_hash}; rebuild it"
        )
    try:
        with np.load(path, allow_pickle=False) as z:
            arrays = {k: z[k] for k in z.files if k != "__header__"}
    except (OSError, ValueError, zipfile.BadZipFile, EOFError) as exc:
        raise StaleFileError(f"{path}: corrupt archive ({exc})") from exc
    return arrays, header


def field_default(f: dataclasses.Field) -> Any:
    """A dataclass field's default (its factory's value), or None if it has none."""
    if f.default is not dataclasses.MISSING:
        return f.default
    return f.default_factory() if f.default_factory is not dataclasses.MISSING else None


def changed_flags(obj: Any, skip: tuple[str, ...] = ("progress",)) -> str:
    """The command-line flags of dataclass ``obj`` whose values differ from the class's
    defaults (``" --a 1 --no-b"``): with the command's name, a replayable command line."""
    flags = []
    for f in dataclasses.fields(type(obj)):
        v = getattr(obj, f.name)
        if f.name in skip or v == field_default(f):
            continue
        name = "--" + f.name.replace("_", "-")
        if isinstance(v, bool):
            flags.append(name if v else "--no-" + f.name.replace("_", "-"))
        elif isinstance(v, (tuple, list)):
            flags.append(f"{name} {','.join(str(x) for x in v)}")
        elif v is None:
            continue  # a default that is not None, set to None: no flag spells it
        else:
            flags.append(f"{name} {shlex.quote(str(v)) if str(v) else repr('')}")
    return "".join(" " + f for f in flags)
