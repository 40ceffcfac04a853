"""Dataset build profiles: ``tiny`` (tests), ``cpu`` (the default dataset), ``paper``.

A profile is one typed config; the three presets differ only in their values. The build's own
config (:class:`BuildConfig`, used by :mod:`activerir.data.build`) is here too, in a module
light enough for the command line to take its defaults from.
"""

from __future__ import annotations

from dataclasses import dataclass, replace


@dataclass(frozen=True)
class DataProfile:
    """What one dataset build renders per scene."""

    name: str
    spec_profile: str  # spectrogram profile the waveforms are cut for
    image_size: int  # RGB-D resolution stored per (node, heading)
    indirect_rays: int  # engine indirect rays per RIR
    num_eval_queries: int  # fixed evaluation queries per scene (the paper's K = 60)
    num_pool_queries: int  # training query pool per scene
    clean_renders: int = 8  # independent renders averaged into the eval ground truth (even)
    tiny_scenes: bool = False  # small scenes for tests
    num_scenes: tuple[int, int, int] = (56, 10, 12)  # train / val / test
    nav_spacing: float = 1.0

    def scenes_in(self, split: str) -> int:
        splits = ("train", "val", "test")
        if split not in splits:
            raise ValueError(f"unknown split {split!r}; expected one of {splits}")
        return self.num_scenes[splits.index(split)]


# Indirect rays buy little: between two renders of one pair the STFT L1 is 17.3e-3 at 100 rays,
# 15.2e-3 at 500 and 13.8e-3 at 1000, for 31, 132 and 256 ms (one thread, a 100 m^2 test flat;
# activerir.acoustics.clean). The cpu profile spends its engine time on independent renders of
# the evaluation queries instead (``clean_renders``), which is what the metric needs.
DATA_PROFILES: dict[str, DataProfile] = {
    "tiny": DataProfile("tiny", spec_profile="cpu", image_size=64, indirect_rays=100,
                        num_eval_queries=60, num_pool_queries=200, clean_renders=4,
                        tiny_scenes=True, num_scenes=(2, 1, 1)),
    "cpu": DataProfile("cpu", spec_profile="cpu", image_size=64, indirect_rays=100,
                       num_eval_queries=60, num_pool_queries=1000, clean_renders=32),
    "paper": DataProfile("paper", spec_profile="paper", image_size=128, indirect_rays=1000,
                         num_eval_queries=60, num_pool_queries=1000, clean_renders=32),
    # the paper's spectrograms and images on the tiny scenes: the paper presets' one-step
    # tests on a CPU (reproduce --preset paper)
    "tiny-paper": DataProfile("tiny-paper", spec_profile="paper", image_size=128,
                              indirect_rays=100, num_eval_queries=60, num_pool_queries=200,
                              clean_renders=2, tiny_scenes=True, num_scenes=(2, 1, 1)),
}


@dataclass(frozen=True)
class BuildConfig:
    """One dataset build (``activerir build-data``)."""

    split: str = "train"  # train, val or test
    profile: str = "cpu"  # dataset profile: tiny, cpu or paper
    root: str = "data"  # output folder
    num_scenes: int | None = None  # build only the first N scenes of the split
    workers: int = 1  # parallel scene builds (processes)
    shard: tuple[int, int] = (0, 1)  # (rank, world): this process builds scenes[rank::world]
    threads: int = 0  # engine threads per worker (0: cores / workers)
    progress: bool = True  # show a progress bar


def get_data_profile(name: str | DataProfile, **overrides: object) -> DataProfile:
    """A named profile, with field overrides (e.g. ``num_pool_queries=2000``)."""
    if isinstance(name, DataProfile):
        base = name
    else:
        try:
            base = DATA_PROFILES[name]
        except KeyError:
            raise KeyError(f"unknown dataset profile {name!r}; known: "
                           f"{', '.join(DATA_PROFILES)}") from None
    return replace(base, **overrides) if overrides else base  # type: ignore[arg-type]
