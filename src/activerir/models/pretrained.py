"""Where the committed demo weights live (written by ``activerir publish-weights``)."""

from __future__ import annotations

from pathlib import Path

ASSETS = Path(__file__).resolve().parents[1] / "assets" / "weights"
#: the cpu-preset FS-RIR trained on the default dataset, with its card beside it
DEFAULT_WEIGHTS = ASSETS / "fsrir-cpu.pt"
#: the cpu-preset ActiveRIR policy trained against it (``activerir publish-policy``)
DEFAULT_POLICY = ASSETS / "policy-cpu.pt"


def default_policy() -> Path | None:
    """The committed cpu-preset sampling policy, or None if this checkout has none."""
    return DEFAULT_POLICY if DEFAULT_POLICY.exists() else None


def default_weights() -> Path | None:
    """The committed cpu-preset FS-RIR, or None if this checkout has none."""
    return DEFAULT_WEIGHTS if DEFAULT_WEIGHTS.exists() else None


def resolve_weights(spec: str) -> Path | None:
    """The checkpoint a command-line model spec names: ``default`` is the committed FS-RIR
    (None if this checkout has none), anything else a path (None if it does not exist)."""
    path = default_weights() if spec == "default" else Path(spec)
    return path if path is not None and path.exists() else None
