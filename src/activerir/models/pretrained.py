"""Where the committed demo weights live (written by ``activerir publish-weights``)."""

from __future__ import annotations

from pathlib import Path

ASSETS = Path(__file__).resolve().parents[1] / "assets" / "weights"
#: the committed renderer: the reward's and every evaluation's FS-RIR (preset cpu-lite,
#: distilled from CPU_WEIGHTS and fine-tuned; fsrir-cpu-lite v1, 2026-12-17), with its card
#: beside it
DEFAULT_WEIGHTS = ASSETS / "fsrir-cpu-lite.pt"
#: the cpu-preset FS-RIR trained on the default dataset: the lite renderer's teacher, and the
#: renderer whose encoders the policies published before 2026-12-17 read (their files say
#: ``frozen_from: "default"``, which meant this file then)
CPU_WEIGHTS = ASSETS / "fsrir-cpu.pt"
#: the cpu-preset ActiveRIR policy trained against it (``activerir publish-policy``)
DEFAULT_POLICY = ASSETS / "policy-cpu.pt"


def default_policy() -> Path | None:
    """The committed cpu-preset sampling policy, or None if this checkout has none."""
    return DEFAULT_POLICY if DEFAULT_POLICY.exists() else None


def default_weights() -> Path | None:
    """The committed FS-RIR (the reward's and evaluations' renderer), or None if this
    checkout has none."""
    return DEFAULT_WEIGHTS if DEFAULT_WEIGHTS.exists() else None


#: committed renderers a published frozen-features policy may take its encoders from, by the
#: name its file records (``frozen_from``)
FROZEN_SOURCES = {"default": CPU_WEIGHTS, DEFAULT_WEIGHTS.name: DEFAULT_WEIGHTS}


def frozen_source(name: str) -> Path | None:
    """The committed renderer a published policy's ``frozen_from`` names (None if this
    checkout lacks it); ValueError for a name that is none of them."""
    if name not in FROZEN_SOURCES:
        raise ValueError(f"frozen_from {name!r}: expected one of {', '.join(FROZEN_SOURCES)}")
    path = FROZEN_SOURCES[name]
    return path if path.exists() else None


def resolve_weights(spec: str) -> Path | None:
    """The checkpoint a command-line model spec names: ``default`` is the committed FS-RIR
    (None if this checkout has none), anything else a path, or the name of a committed file
    (a level corrector's file may name its base so, ``fsrir-cpu-lite.pt``); None if it does not
    exist."""
    path = default_weights() if spec == "default" else Path(spec)
    if path is not None and not path.exists() and spec == Path(spec).name:
        path = ASSETS / spec
    return path if path is not None and path.exists() else None
