"""The acoustic engine's settings (:class:`EngineConfig`) and its thread count.

Split from :mod:`activerir.acoustics.engine`, which re-exports every name here.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

#: environment variable: the engine threads ``EngineConfig(threads=0)`` uses (default: every
#: core). The engine repeats its Monte-Carlo draws in a newly constructed context only when it
#: runs on one thread (two fresh 2-thread contexts gave renders up to 0.4 apart), so the test
#: suite sets it to 1: every render there is repeatable.
THREADS_VAR = "ACTIVERIR_ENGINE_THREADS"


def default_threads() -> int:
    """``$ACTIVERIR_ENGINE_THREADS`` if set, else ``os.cpu_count()``."""
    value = os.environ.get(THREADS_VAR, "").strip()
    if not value:
        return os.cpu_count() or 1
    if not value.isdigit() or int(value) < 1:
        raise ValueError(f"${THREADS_VAR}={value!r}: expected a positive number of engine "
                         "threads, or unset for every core")
    return int(value)


@dataclass(frozen=True)
class EngineConfig:
    """Settings of the acoustic engine (SoundSpaces 2.0 uses 500 indirect rays)."""

    sample_rate: int = 16_000
    """Output sample rate (Hz)."""
    indirect_rays: int = 500
    """Rays traced from each listener for the reverberant part (the engine's default is 5000)."""
    ray_depth: int = 200
    """Most reflections per indirect ray."""
    direct_rays: int = 500
    """Rays used to estimate direct-sound visibility (occlusion and diffraction)."""
    source_rays: int = 200
    """Rays traced from each source (the bidirectional part of the path tracer)."""
    threads: int = 0
    """Engine threads; 0 uses every core (``os.cpu_count()``), or ``$ACTIVERIR_ENGINE_THREADS``."""
    transmission: bool = True
    """Let sound pass through surfaces by their transmission coefficient."""
    diffraction: bool = True
    """Model diffraction around edges."""
    ear_height: float = 1.5
    """Height (m) of the agent's ears and speaker; 2-D points are placed at it."""
    listener_radius: float = 0.1
    """Radius (m) of the listener's capture sphere."""
    hrtf_sofa: str | None = None
    """A SOFA file replacing the engine's built-in HRTF, or None for the built-in one."""
    length: int = 8_000
    """Samples in every output (cropped or zero-padded), e.g. a profile's ``raw_length``."""

    def __post_init__(self) -> None:
        positive = ("sample_rate", "indirect_rays", "ray_depth", "direct_rays", "source_rays",
                    "length")
        for name in positive:
            value = getattr(self, name)
            if not isinstance(value, int | np.integer) or value <= 0:
                raise ValueError(f"EngineConfig.{name} must be a positive integer, got {value!r}")
        if self.threads < 0:
            raise ValueError(f"EngineConfig.threads must be >= 0 (0 = all cores), "
                             f"got {self.threads}")
        if not (math.isfinite(self.ear_height) and self.ear_height > 0):
            raise ValueError(f"EngineConfig.ear_height must be a positive height in metres, "
                             f"got {self.ear_height}")
        if not (math.isfinite(self.listener_radius) and self.listener_radius > 0):
            raise ValueError(f"EngineConfig.listener_radius must be positive (m), "
                             f"got {self.listener_radius}")
        if self.hrtf_sofa is not None and not Path(self.hrtf_sofa).is_file():
            raise ValueError(f"EngineConfig.hrtf_sofa {self.hrtf_sofa!r} is not a file; give a "
                             f"SOFA HRTF file or None for the built-in HRTF")

    @property
    def thread_count(self) -> int:
        """The number of engine threads actually used."""
        return self.threads or default_threads()

    def engine_config(self) -> Any:
        """This config as the engine's ``rlr_audio_propagation.Config``."""
        import rlr_audio_propagation as rlr

        cfg = rlr.Config()
        cfg.sample_rate = float(self.sample_rate)
        cfg.indirect_ray_count = int(self.indirect_rays)
        cfg.indirect_ray_depth = int(self.ray_depth)
        cfg.direct_ray_count = int(self.direct_rays)
        cfg.source_ray_count = int(self.source_rays)
        cfg.thread_count = int(self.thread_count)
        cfg.transmission = int(self.transmission)
        cfg.diffraction = int(self.diffraction)
        # The engine does not honour max_ir_length as a cap (we crop ourselves), but keep it
        # at least as long as the output so it never truncates what we keep.
        cfg.max_ir_length = max(float(cfg.max_ir_length), self.length / self.sample_rate + 0.5)
        return cfg

