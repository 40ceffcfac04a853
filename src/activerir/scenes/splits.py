"""Train / val / test scene lists drawn from disjoint seed ranges.

The default sizes are the paper's Matterport3D split (56 / 10 / 12 scenes). Every split holds
large scenes (150 m^2 and more): the second of every four scenes is a large house. A scene's
specification depends only on its split and index, so the first ``n`` scenes of a split are the
same whatever ``n`` is asked for.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

SPLITS: tuple[str, ...] = ("train", "val", "test")
DEFAULT_SIZES: dict[str, int] = {"train": 56, "val": 10, "test": 12}
#: first seed of each split; each range holds 10,000 seeds, so the splits never share a seed
SEED_BASE: dict[str, int] = {"train": 10_000, "val": 20_000, "test": 30_000}
SEED_RANGE = 10_000
LARGE_AREA: tuple[float, float] = (150.0, 300.0)
#: small scenes for the tiny profile (tests): 2-3 rooms' worth of floor
TINY_AREA: tuple[float, float] = (24.0, 40.0)
_KIND_CYCLE: tuple[str, ...] = ("apartment", "house", "office", "apartment")
_NORMAL_AREA: dict[str, tuple[float, float]] = {
    "apartment": (40.0, 140.0), "house": (80.0, 150.0), "office": (60.0, 150.0)}


@dataclass(frozen=True)
class SceneSpec:
    """What the generator needs to make one scene of a split."""

    name: str
    seed: int
    kind: str
    area: tuple[float, float]


def split_specs(split: str, num_scenes: int | None = None, tiny: bool = False) -> list[SceneSpec]:
    """The first ``num_scenes`` scenes of ``split`` (default: the paper's split size)."""
    if split not in SPLITS:
        raise ValueError(f"unknown split {split!r}; expected one of {', '.join(SPLITS)}")
    n = DEFAULT_SIZES[split] if num_scenes is None else num_scenes
    if isinstance(n, bool) or not isinstance(n, int | np.integer) or not 1 <= n <= SEED_RANGE:
        raise ValueError(f"num_scenes must be an integer in [1, {SEED_RANGE}], got {n!r}")
    specs = []
    for i in range(int(n)):
        seed = SEED_BASE[split] + i
        if tiny:
            kind, area = "apartment", TINY_AREA
        else:
            kind = _KIND_CYCLE[i % len(_KIND_CYCLE)]
            # each second scene of four is a large house, so every split holds large scenes
            area = LARGE_AREA if i % 4 == 1 else _NORMAL_AREA[kind]
        # names identify scenes across splits (scene files share one folder per profile)
        prefix = f"tiny-{split}" if tiny else split
        specs.append(SceneSpec(f"{prefix}-{i:03d}-{kind}", seed, kind, area))
    return specs
