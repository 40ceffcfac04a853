"""Acoustic materials: frequency-dependent absorption from the Vorländer tables that ship in
pyroomacoustics' materials database, plus scattering, transmission, and a look for the camera.

Every surface label (floor, wall, sofa, ...) draws its material per scene from a plausible set,
so two scenes with the same layout can sound different, and the camera sees what a surface is
made of through its colour and texture.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from functools import cache
from importlib import resources

import numpy as np

#: Octave-band centres (Hz) at which every coefficient is given.
BANDS_HZ: tuple[int, ...] = (125, 250, 500, 1000, 2000, 4000)

#: Texture kinds the camera knows how to draw (see activerir.vision.camera).
TEXTURES: tuple[str, ...] = ("plain", "grain", "tiles", "bricks", "weave", "speckle", "glass")


@dataclass(frozen=True)
class Material:
    """One acoustic material with a visual appearance.

    Attributes:
        name: our identifier, unique.
        absorption: energy absorption per band in ``BANDS_HZ``.
        scattering: scattering coefficient per band.
        transmission: energy transmission per band (sound passing through the surface).
        color: base RGB colour, 0..255.
        texture: one of ``TEXTURES``.
        source: the pyroomacoustics table entry the absorption comes from.
        density: kg/m^3, needed by the engine's material database.
        speed: speed of sound in the material (m/s), needed by the engine too.
    """

    name: str
    absorption: tuple[float, ...]
    scattering: tuple[float, ...]
    transmission: tuple[float, ...]
    color: tuple[int, int, int]
    texture: str
    source: str
    density: float = 1000.0
    speed: float = 2000.0

    def __post_init__(self) -> None:
        for field in ("absorption", "scattering", "transmission"):
            values = getattr(self, field)
            if len(values) != len(BANDS_HZ):
                raise ValueError(
                    f"material {self.name!r}: {field} has {len(values)} bands, "
                    f"expected {len(BANDS_HZ)} at {BANDS_HZ} Hz"
                )
            if not all(0.0 <= v <= 1.0 for v in values):
                raise ValueError(f"material {self.name!r}: {field} {values} outside [0, 1]")
        if self.texture not in TEXTURES:
            raise ValueError(f"material {self.name!r}: texture {self.texture!r} not in {TEXTURES}")

    @property
    def mean_absorption(self) -> float:
        return float(np.mean(self.absorption))

    def engine_entry(self, category: str) -> dict[str, object]:
        """This material as one entry of the engine's JSON material database."""

        def interleave(values: tuple[float, ...]) -> list[float]:
            out: list[float] = []
            for f, v in zip(BANDS_HZ, values, strict=True):
                out += [float(f), float(v)]
            return out

        return {
            "name": self.name,
            "labels": [category],
            "absorption": interleave(self.absorption),
            "scattering": interleave(self.scattering),
            "transmission": interleave(self.transmission),
            "damping": interleave((0.0,) * len(BANDS_HZ)),
            "density": float(self.density),
            "speed": float(self.speed),
        }


@cache
def _pra_table() -> dict[str, list[float]]:
    text = resources.files("pyroomacoustics").joinpath("data/materials.json").read_text()
    data = json.loads(text)
    flat: dict[str, list[float]] = {}
    for group in data["absorption"].values():
        for key, entry in group.items():
            flat[key] = list(entry["coeffs"])
    return flat


def _absorption(key: str) -> tuple[float, ...]:
    coeffs = _pra_table()[key]
    # Some entries stop at 4 kHz, some go to 8 kHz; keep 125..4000 Hz.
    return tuple(float(c) for c in coeffs[: len(BANDS_HZ)])


def _flat(value: float) -> tuple[float, ...]:
    return (value,) * len(BANDS_HZ)


def _ramp(low: float, high: float) -> tuple[float, ...]:
    return tuple(float(v) for v in np.linspace(low, high, len(BANDS_HZ)))


# name: (pyroomacoustics key, scattering, transmission, colour, texture, density, speed)
_SPECS: dict[str, tuple[str, tuple[float, ...], tuple[float, ...], tuple[int, int, int], str,
                        float, float]] = {
    # floors
    "carpet": ("carpet_tufted_9.5mm", _flat(0.3), _flat(0.0), (122, 84, 70), "weave", 300, 500),
    "heavy_carpet": ("carpet_cotton", _flat(0.4), _flat(0.0), (150, 40, 45), "weave", 400, 500),
    "wood_floor": ("stage_floor", _ramp(0.1, 0.3), _flat(0.01), (170, 120, 70), "grain", 700,
                   3300),
    "tile_floor": ("ceramic_tiles", _ramp(0.05, 0.2), _flat(0.0), (215, 215, 205), "tiles",
                   2300, 3500),
    "concrete_floor": ("concrete_floor", _ramp(0.1, 0.3), _flat(0.0), (150, 150, 150), "speckle",
                       2300, 3400),
    "linoleum": ("linoleum_on_concrete", _ramp(0.05, 0.15), _flat(0.0), (95, 140, 120), "plain",
                 1200, 1800),
    "marble": ("marble_floor", _ramp(0.05, 0.15), _flat(0.0), (230, 225, 215), "speckle", 2700,
               3800),
    # walls
    "gypsum": ("plasterboard", _ramp(0.1, 0.3), _ramp(0.05, 0.005), (235, 232, 220), "plain",
               800, 2000),
    "plaster": ("rough_lime_wash", _ramp(0.1, 0.4), _ramp(0.02, 0.002), (225, 215, 190),
                "speckle", 1400, 2500),
    "brick": ("brickwork", _ramp(0.2, 0.5), _flat(0.001), (160, 75, 55), "bricks", 1900, 3600),
    "concrete": ("rough_concrete", _ramp(0.1, 0.4), _flat(0.001), (135, 135, 130), "speckle",
                 2300, 3400),
    "painted_block": ("smooth_brickwork_flush_pointing", _ramp(0.1, 0.3), _flat(0.002),
                      (200, 205, 215), "bricks", 2000, 3600),
    "wood_panel": ("wooden_lining", _ramp(0.1, 0.3), _ramp(0.05, 0.005), (140, 95, 55), "grain",
                   600, 3300),
    # ceilings
    "acoustic_tile": ("ceiling_fissured_tile", _ramp(0.1, 0.3), _flat(0.01), (245, 245, 240),
                      "tiles", 300, 1500),
    "ceiling_plasterboard": ("ceiling_plasterboard", _ramp(0.1, 0.3), _ramp(0.05, 0.005),
                             (250, 250, 245), "plain", 800, 2000),
    "perforated_gypsum": ("ceiling_perforated_gypsum_board", _ramp(0.2, 0.5), _flat(0.02),
                          (240, 240, 250), "speckle", 700, 2000),
    # openings and furniture
    "glass": ("glass_window", _flat(0.05), _ramp(0.1, 0.02), (170, 210, 230), "glass", 2500,
              5000),
    "wood": ("wood_1.6cm", _ramp(0.1, 0.3), _ramp(0.03, 0.005), (120, 80, 45), "grain", 700,
             3300),
    "wooden_door": ("wooden_door", _ramp(0.1, 0.3), _ramp(0.05, 0.01), (100, 65, 40), "grain",
                    700, 3300),
    "upholstery": ("chairs_medium_upholstered", _ramp(0.4, 0.7), _flat(0.0), (80, 95, 140),
                   "weave", 200, 400),
    "leather": ("chairs_upholstered_leather", _ramp(0.3, 0.6), _flat(0.0), (90, 55, 35), "plain",
                900, 1000),
    "curtain_velvet": ("curtains_velvet", _ramp(0.3, 0.6), _ramp(0.3, 0.1), (120, 30, 60),
                       "weave", 300, 400),
    "curtain_cotton": ("curtains_cotton_0.5", _ramp(0.3, 0.6), _ramp(0.3, 0.1), (200, 190, 150),
                       "weave", 300, 400),
    "felt": ("felt_5mm", _flat(0.3), _flat(0.0), (70, 70, 80), "weave", 300, 500),
    "metal": ("hard_surface", _ramp(0.05, 0.2), _flat(0.0), (190, 195, 200), "plain", 7800, 5000),
    "ceramic": ("ceramic_tiles", _ramp(0.05, 0.2), _flat(0.0), (245, 245, 250), "plain", 2400,
                4000),
    "laminate": ("plywood_thin", _ramp(0.1, 0.3), _ramp(0.05, 0.005), (210, 200, 180), "plain",
                 700, 3000),
}


def _build() -> dict[str, Material]:
    out = {}
    for name, (key, scat, trans, color, tex, dens, speed) in _SPECS.items():
        out[name] = Material(name, _absorption(key), scat, trans, color, tex, key, dens, speed)
    return out


#: Every material by name.
MATERIALS: dict[str, Material] = _build()

#: Semantic surface labels, in a fixed order (a face stores the index).
LABELS: tuple[str, ...] = (
    "floor", "wall", "ceiling", "window", "door", "sofa", "bed", "table", "cabinet", "shelf",
    "counter", "bathtub", "curtain", "rug",
)  # fmt: skip

#: The plausible materials each label draws from, per scene.
LABEL_MATERIALS: dict[str, tuple[str, ...]] = {
    "floor": ("carpet", "wood_floor", "tile_floor", "concrete_floor", "linoleum", "marble"),
    "wall": ("gypsum", "plaster", "brick", "concrete", "painted_block", "wood_panel"),
    "ceiling": ("acoustic_tile", "ceiling_plasterboard", "plaster", "concrete",
                "perforated_gypsum"),
    "window": ("glass",),
    "door": ("wooden_door",),
    "sofa": ("upholstery", "leather"),
    "bed": ("upholstery",),
    "table": ("wood", "laminate"),
    "cabinet": ("wood", "laminate"),
    "shelf": ("wood", "laminate"),
    "counter": ("marble", "tile_floor", "wood", "laminate"),
    "bathtub": ("ceramic", "metal"),
    "curtain": ("curtain_velvet", "curtain_cotton"),
    "rug": ("heavy_carpet", "felt"),
}  # fmt: skip


def get_material(name: str) -> Material:
    """The material called ``name``; KeyError naming the known ones otherwise."""
    try:
        return MATERIALS[name]
    except KeyError:
        raise KeyError(
            f"unknown material {name!r}; known materials: {', '.join(sorted(MATERIALS))}"
        ) from None


def label_index(label: str) -> int:
    """The index of a semantic label in ``LABELS``; KeyError naming the known ones otherwise."""
    try:
        return LABELS.index(label)
    except ValueError:
        raise KeyError(f"unknown label {label!r}; known labels: {', '.join(LABELS)}") from None


def engine_category(material: str) -> str:
    """The mesh category name under which the engine finds ``material``.

    The engine picks the material whose label substrings occur most often in a category name,
    so each name is wrapped in double underscores: ``__carpet__`` is not a substring of
    ``__heavy_carpet__``.
    """
    return f"__{material}__"


def engine_material_database(names: list[str] | tuple[str, ...]) -> dict[str, object]:
    """The engine's JSON material database for the given material names."""
    return {"materials": [get_material(n).engine_entry(engine_category(n)) for n in names]}
