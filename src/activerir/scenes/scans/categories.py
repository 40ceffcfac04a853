"""The category tables of the scan datasets and the shipped map from their names to ours.

ScanNet labels vertices with NYU40 class ids, Matterport3D faces with mpcat40 ids; HM3D and
Replica name their objects' classes in a side file. Every id becomes a category *name* here,
and :data:`SCAN_LABEL_MAP` maps names to ``label.material`` the way
:data:`~activerir.scenes.scene.MP3D_LABEL_MAP` does for Matterport3D (case-insensitive
substring, the longest key winning), so the same kind of surface gets the same material in
every format. A user's ``--label-map`` is consulted first and this map covers what it leaves.
"""

from __future__ import annotations

from activerir.scenes.scene import MP3D_LABEL_MAP

#: NYU40 class id -> name (ScanNet's ``label`` vertex property; 0 is unannotated).
NYU40: tuple[str, ...] = (
    "unannotated", "wall", "floor", "cabinet", "bed", "chair", "sofa", "table", "door",
    "window", "bookshelf", "picture", "counter", "blinds", "desk", "shelves", "curtain",
    "dresser", "pillow", "mirror", "floor mat", "clothes", "ceiling", "books", "refrigerator",
    "television", "paper", "towel", "shower curtain", "box", "whiteboard", "person",
    "nightstand", "toilet", "sink", "lamp", "bathtub", "bag", "otherstructure",
    "otherfurniture", "otherprop",
)

#: mpcat40 id -> name (Matterport3D's per-face ``category_id``; 0 is void).
MPCAT40: tuple[str, ...] = (
    "void", "wall", "floor", "chair", "door", "table", "picture", "cabinet", "cushion",
    "window", "sofa", "bed", "curtain", "chest_of_drawers", "plant", "sink", "stairs",
    "ceiling", "toilet", "stool", "towel", "mirror", "tv_monitor", "shower", "column",
    "bathtub", "counter", "fireplace", "lighting", "beam", "railing", "shelving", "blinds",
    "gym_equipment", "seating", "board_panel", "furniture", "appliances", "clothes", "objects",
    "misc", "unlabeled",
)

#: Category name substring -> "label.material" for every scan format: SoundSpaces'
#: Matterport3D map plus the NYU40, Replica and HM3D names it does not cover. Unannotated and
#: structural leftovers are taken as hard surfaces (they are mostly wall and floor fragments).
SCAN_LABEL_MAP: dict[str, str] = MP3D_LABEL_MAP | {
    "unannotated": "wall.gypsum",
    "void": "wall.gypsum",
    "unlabeled": "wall.gypsum",
    "misc": "wall.gypsum",
    "otherstructure": "wall.gypsum",
    "column": "wall.gypsum",
    "beam": "wall.gypsum",
    "stairs": "floor.carpet",
    "railing": "table.wood",
    "board_panel": "wall.gypsum",
    "whiteboard": "window.glass",
    "picture": "wall.gypsum",
    "fireplace": "wall.gypsum",
    "blinds": "curtain.curtain_cotton",
    "bookshelf": "shelf.wood",
    "shelves": "shelf.wood",
    "shelf": "shelf.wood",
    "desk": "table.wood",
    "dresser": "cabinet.wood",
    "chest_of_drawers": "cabinet.wood",
    "nightstand": "cabinet.wood",
    "pillow": "sofa.upholstery",
    "stool": "sofa.upholstery",
    "seating": "sofa.upholstery",
    "floor mat": "rug.heavy_carpet",
    "clothes": "curtain.curtain_cotton",
    "towel": "curtain.curtain_cotton",
    "books": "shelf.wood",
    "paper": "table.wood",
    "box": "cabinet.wood",
    "bag": "sofa.upholstery",
    "person": "sofa.upholstery",
    "refrigerator": "cabinet.metal",
    "television": "window.glass",
    "lamp": "table.wood",
    "lighting": "table.wood",
    "gym_equipment": "cabinet.metal",
    "otherfurniture": "table.wood",
    "otherprop": "table.wood",
    "objects": "table.wood",
    "countertop": "counter.wood",
    "wall-plug": "wall.gypsum",
    "panel": "wall.gypsum",
    "vent": "wall.gypsum",
    "pillar": "wall.gypsum",
    "door frame": "door.wooden_door",
    "tv-screen": "window.glass",
    "monitor": "window.glass",
    "book": "shelf.wood",
    "basket": "cabinet.wood",
    "bottle": "table.wood",
    "vase": "table.wood",
    "desk-organizer": "table.wood",
    "blanket": "bed.upholstery",
    "comforter": "bed.upholstery",
    "bench": "table.wood",
    "tablet": "window.glass",
    "handrail": "table.wood",
}


def lookup(category: str, user_map: dict[str, str] | None) -> str | None:
    """``label.material`` for a category name: the user's map first, then the shipped one
    (each by longest case-insensitive substring); None when neither matches."""
    low = category.lower()
    for table in (user_map or {}, SCAN_LABEL_MAP):
        hits = [k for k in table if k.lower() in low]
        if hits:
            return table[max(hits, key=len)]
    return None
