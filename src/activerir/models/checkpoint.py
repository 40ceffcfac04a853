"""FS-RIR checkpoints: everything needed to use a renderer or resume its training.

A checkpoint is one ``torch.save`` dict, written atomically: kind, format version, the model
config (and its hash), the spectrogram profile, the state dict, the optimizer state, the step,
the RNG states (torch, numpy's global one, Python's) and any extra JSON-able state of the
training loop. It loads with ``weights_only=True`` (no arbitrary pickles), so everything in it
is tensors and plain Python values.
"""

from __future__ import annotations

import dataclasses
import random
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import nn

from activerir.io import StaleFileError, atomic_path, config_hash
from activerir.models.fsrir import FSRIR, FSRIRConfig, check_profile, config_from_dict

CHECKPOINT_KIND = "activerir-fsrir-checkpoint"
CHECKPOINT_FORMAT_VERSION = 1


def _bare(model: nn.Module) -> FSRIR:
    """The FSRIR inside a DistributedDataParallel (or similar) wrapper."""
    inner = getattr(model, "module", model)
    if not isinstance(inner, FSRIR):
        raise TypeError(f"expected an FSRIR model, got {type(inner).__name__}")
    return inner


def rng_state() -> dict[str, Any]:
    """The process's RNG states in checkpoint-safe types (tensors, ints, tuples)."""
    np_state = np.random.get_state()
    return {
        "torch": torch.get_rng_state(),
        "numpy": {"name": np_state[0], "keys": torch.from_numpy(np_state[1].astype(np.int64)),
                  "pos": int(np_state[2]), "has_gauss": int(np_state[3]),
                  "cached_gaussian": float(np_state[4])},
        "python": random.getstate(),
    }


def set_rng_state(state: dict[str, Any]) -> None:
    """Restore states saved by :func:`rng_state`."""
    torch.set_rng_state(state["torch"])
    n = state["numpy"]
    np.random.set_state((n["name"], n["keys"].numpy().astype(np.uint32), n["pos"],
                         n["has_gauss"], n["cached_gaussian"]))
    random.setstate(state["python"])


def save_checkpoint(path: str | Path, model: nn.Module,
                    optimizer: torch.optim.Optimizer | None = None, step: int = 0,
                    extra: dict[str, Any] | None = None) -> None:
    """Write an FS-RIR checkpoint atomically (a crash mid-write leaves the old file intact)."""
    fsrir = _bare(model)
    cfg = fsrir.config
    payload = {
        "kind": CHECKPOINT_KIND,
        "format_version": CHECKPOINT_FORMAT_VERSION,
        "config": dataclasses.asdict(cfg),
        "config_hash": config_hash(cfg),
        "spec_profile": cfg.spec_profile,
        "state_dict": fsrir.state_dict(),
        "optimizer": optimizer.state_dict() if optimizer is not None else None,
        "step": int(step),
        "rng": rng_state(),
        "extra": extra or {},
    }
    with atomic_path(path, suffix=".pt") as tmp:
        torch.save(payload, tmp)


@dataclass(frozen=True)
class Checkpoint:
    """A loaded checkpoint: the model (in eval mode) and the training state beside it."""

    model: FSRIR
    step: int
    optimizer_state: dict[str, Any] | None
    rng: dict[str, Any]
    extra: dict[str, Any]

    @property
    def config(self) -> FSRIRConfig:
        return self.model.config

    def check_compatible(self, spec_profile: str) -> None:
        """ValueError naming both profiles if the data's ``spec_profile`` is not the model's."""
        check_profile(self.model.config, spec_profile)


def read_versioned(path: str | Path, kind: str, version: int, what: str = "checkpoint",
                   map_location: str | torch.device = "cpu") -> dict[str, Any]:
    """A ``torch.save`` dict of the given ``kind`` and format ``version`` (loaded with
    ``weights_only``); FileNotFoundError if missing, StaleFileError if unreadable, of another
    kind or of another format version."""
    if not Path(path).exists():
        raise FileNotFoundError(f"{path}: no such {what}")
    try:
        raw = torch.load(path, map_location=map_location, weights_only=True)
    except Exception as exc:  # torch raises several types for truncated or foreign files
        raise StaleFileError(f"{path}: unreadable {what} ({exc})") from exc
    if not isinstance(raw, dict) or raw.get("kind") != kind:
        got = raw.get("kind") if isinstance(raw, dict) else type(raw).__name__
        raise StaleFileError(f"{path}: holds {got!r}, expected an {kind!r}")
    if raw.get("format_version") != version:
        raise StaleFileError(f"{path}: {what} format {raw.get('format_version')}, this version "
                             f"of activerir reads {version}")
    return raw


def read_checkpoint(path: str | Path, map_location: str | torch.device = "cpu") -> dict[str, Any]:
    """The raw FS-RIR checkpoint dict, after checking kind and format version."""
    return read_versioned(path, CHECKPOINT_KIND, CHECKPOINT_FORMAT_VERSION, "checkpoint",
                          map_location)


def check_preset(config: FSRIRConfig, preset: str, path: str | Path = "") -> None:
    """ValueError naming both presets when a checkpoint's preset is not the expected one."""
    if config.preset != preset:
        where = f"{path}: " if path else ""
        raise ValueError(f"{where}checkpoint has FS-RIR preset {config.preset!r}, expected "
                         f"{preset!r}: pass a checkpoint trained with --preset {preset} or "
                         f"ask for preset {config.preset!r}")


def load_checkpoint(path: str | Path, *, spec_profile: str | None = None,
                    preset: str | None = None, restore_rng: bool = False,
                    map_location: str | torch.device = "cpu") -> Checkpoint:
    """Load an FS-RIR checkpoint.

    Args:
        spec_profile: the data's spectrogram profile; a different one in the checkpoint raises
            ValueError naming both.
        preset: the expected FS-RIR preset; a different one raises ValueError naming both.
        restore_rng: also restore the torch / numpy / Python RNG states (to resume training).
    """
    raw = read_checkpoint(path, map_location)
    cfg = config_from_dict(raw["config"])
    if preset is not None:
        check_preset(cfg, preset, path)
    if spec_profile is not None:
        check_profile(cfg, spec_profile)
    model = FSRIR(cfg)
    model.load_state_dict(raw["state_dict"])
    model.to(map_location)
    model.eval()
    if restore_rng:
        set_rng_state(raw["rng"])
    return Checkpoint(model=model, step=int(raw["step"]), optimizer_state=raw["optimizer"],
                      rng=raw["rng"], extra=raw["extra"])


def warm_start(model: nn.Module, path: str | Path) -> list[str]:
    """Copy a checkpoint's weights into a model of a (slightly) different config.

    Tensors of equal shape are copied. A 2-D weight with the same rows and more columns (a
    linear layer that now reads extra input features, e.g. ``query_geometry``) gets the old
    weight in its leading columns and zeros in the new ones, so the warm-started model computes
    exactly what the checkpoint did until training moves the new columns. Parameters the
    model declares no-ops at initialisation (:meth:`FSRIR.warm_start_additions`, e.g. the
    zero-initialised early-frame head) may be missing and keep their initial zeros. Anything
    else that differs raises ValueError naming the tensors. Returns the names of the widened
    and the added tensors.
    """
    raw = read_checkpoint(path)
    old = raw["state_dict"]
    bare = _bare(model)
    new = bare.state_dict()
    added = sorted((set(new) - set(old)) & bare.warm_start_additions())
    missing = sorted(set(new) - set(old) - set(added))
    unexpected = sorted(set(old) - set(new))
    mismatched, widened = [], []
    for name, t in new.items():
        if name not in old or old[name].shape == t.shape:
            continue
        o = old[name]
        if t.ndim == 2 and o.ndim == 2 and o.shape[0] == t.shape[0] and o.shape[1] < t.shape[1]:
            widened.append(name)
        else:
            mismatched.append(f"{name} {tuple(o.shape)} -> {tuple(t.shape)}")
    if missing or unexpected or mismatched:
        raise ValueError(f"{path}: cannot warm-start from it; missing {missing}, unexpected "
                         f"{unexpected}, incompatible shapes {mismatched}")
    with torch.no_grad():
        for name, t in new.items():
            if name in added:
                continue
            o = old[name].to(t.dtype)
            if name in widened:
                t.zero_()
                t[:, : o.shape[1]] = o
            else:
                t.copy_(o)
    return widened + added


def resume(path: str | Path, make_optimizer: Any, *, spec_profile: str | None = None,
           preset: str | None = None, map_location: str | torch.device = "cpu",
           ) -> tuple[FSRIR, torch.optim.Optimizer, Checkpoint]:
    """Model, optimizer (``make_optimizer(params)``, state restored) and checkpoint, with RNG
    states restored: training continues as if it had not stopped."""
    ckpt = load_checkpoint(path, spec_profile=spec_profile, preset=preset, restore_rng=True,
                           map_location=map_location)
    model = ckpt.model
    model.train()
    opt = make_optimizer(model.parameters())
    if ckpt.optimizer_state is None:
        raise ValueError(f"{path}: has no optimizer state to resume from")
    opt.load_state_dict(ckpt.optimizer_state)
    return model, opt, ckpt


def check_compatible(path: str | Path, spec_profile: str, preset: str | None = None) -> None:
    """ValueError naming both profiles if the checkpoint at ``path`` was trained on another
    spectrogram profile than ``spec_profile`` (the data's), or both presets if ``preset`` is
    given and differs from the checkpoint's."""
    cfg = config_from_dict(read_checkpoint(path)["config"])
    if preset is not None:
        check_preset(cfg, preset, path)
    check_profile(cfg, spec_profile)
