"""The materials of a procedural scene: per-label choices, and each room's acoustic character.

Generator version 2 gives every room a character (soft, medium or hard) and draws its floor,
wall and ceiling from it, from a random stream of its own so that the layout and furniture of
a seed do not depend on it.
"""

from __future__ import annotations

import numpy as np

from activerir.scenes.layout import Plan, choice
from activerir.scenes.materials import LABEL_MATERIALS, LABELS


def draw_materials(rng: np.random.Generator, plans: list[Plan], scene_kind: str
                    ) -> tuple[dict[str, str], list[str], list[str]]:
    """Per-label materials for the scene, and per-room floor and wall materials."""
    per_label = {lab: choice(rng, LABEL_MATERIALS[lab]) for lab in LABELS}
    wet = ("kitchen", "bathroom")
    floors = LABEL_MATERIALS["floor"]
    wet_floors = tuple(m for m in ("tile_floor", "linoleum", "marble", "concrete_floor")
                       if m in floors)
    dry_floors = tuple(m for m in floors if m != "tile_floor") if scene_kind != "office" else \
        tuple(m for m in ("carpet", "linoleum", "concrete_floor", "wood_floor") if m in floors)
    main_floor, wet_floor = choice(rng, dry_floors), choice(rng, wet_floors)
    walls = LABEL_MATERIALS["wall"]
    main_wall = choice(rng, tuple(m for m in walls if m != "wood_panel"))
    wet_wall = choice(rng, tuple(m for m in ("painted_block", "plaster", "gypsum", "concrete")
                                  if m in walls))
    floor_of, wall_of = [], []
    for p in plans:
        floor_of.append(wet_floor if p.kind in wet else main_floor)
        if p.kind in wet:
            wall_of.append(wet_wall)
        elif p.kind in ("living", "bedroom", "office", "meeting", "dining") and rng.random() < 0.2:
            wall_of.append(choice(rng, walls))  # an accent wall finish in this room
        else:
            wall_of.append(main_wall)
    return per_label, floor_of, wall_of


#: The surfaces a room of each acoustic character draws from: (floors, walls, ceilings).
#: A furnished bedroom under an absorbing ceiling and a tiled bathroom differ several-fold in
#: reverberation time; that spread within one home is what makes an echo in a room tell
#: something about that room (scene-wide ceilings made every room sound alike).
ROOM_CHARACTERS: dict[str, tuple[tuple[str, ...], tuple[str, ...], tuple[str, ...]]] = {
    "soft": (("carpet", "heavy_carpet"), ("gypsum", "wood_panel", "plaster"),
             ("acoustic_tile", "perforated_gypsum")),
    "medium": (("wood_floor", "linoleum", "carpet"), ("gypsum", "plaster", "brick"),
               ("ceiling_plasterboard", "acoustic_tile", "plaster")),
    "hard": (("tile_floor", "marble", "concrete_floor"),
             ("painted_block", "concrete", "plaster", "brick"),
             ("plaster", "concrete", "ceiling_plasterboard")),
}
#: P(soft, medium, hard) of each room kind.
_CHARACTER_ODDS: dict[str, tuple[float, float, float]] = {
    "bedroom": (0.6, 0.3, 0.1), "living": (0.35, 0.4, 0.25), "office": (0.4, 0.4, 0.2),
    "meeting": (0.5, 0.3, 0.2), "dining": (0.2, 0.4, 0.4), "kitchen": (0.0, 0.25, 0.75),
    "bathroom": (0.0, 0.0, 1.0), "lobby": (0.1, 0.3, 0.6), "hallway": (0.1, 0.3, 0.6),
}


def draw_room_acoustics(seed: int, plans: list[Plan]
                         ) -> tuple[list[str], list[str], list[str], list[str]]:
    """Per-room character, floor, wall and ceiling materials, from a random stream of their own
    (so the layout and furniture of a seed do not depend on them)."""
    rng = np.random.default_rng([int(seed), 0xAC])
    names = tuple(ROOM_CHARACTERS)
    character, floor_of, wall_of, ceiling_of = [], [], [], []
    for p in plans:
        c = names[int(rng.choice(len(names), p=_CHARACTER_ODDS[p.kind]))]
        floors, walls, ceilings = ROOM_CHARACTERS[c]
        character.append(c)
        floor_of.append(choice(rng, floors))
        wall_of.append(choice(rng, walls))
        ceiling_of.append(choice(rng, ceilings))
    return character, floor_of, wall_of, ceiling_of
