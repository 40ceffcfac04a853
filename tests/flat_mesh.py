"""A hand-built two-room flat, as a user's own model would be: trimesh primitives (not our
generator) exported as GLB with named nodes, so importing it exercises what a scan meets.

Plan (metres, Z up, inner faces of the outer walls at x = 0, 8 and y = 0, 5, ceiling 2.6):
a living room x < 4.5 and a bedroom x > 4.6, split by a 0.1 m wall with a 1 m door
(y 2..3, 2.1 m high, a lintel above); a 2 m tall cabinet against the living room's west wall,
a closet (a closed box up to 2.4 m) in the bedroom's north-east corner and a double bed
across the bedroom. Floor and ceiling are open quads, walls and furniture closed boxes.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

#: Category substring -> label.material for the flat (what a user would write).
FLAT_LABEL_MAP = {
    "wall": "wall.plaster",
    "floor": "floor.wood_floor",
    "ceiling": "ceiling.ceiling_plasterboard",
    "closet": "cabinet.wood",
    "cabinet": "cabinet.laminate",
    "bed": "bed.upholstery",
}

CEILING = 2.6
#: Points (x, y) in free space, inside each object, and inside a wall.
FREE_LIVING = (2.5, 1.5)
FREE_BEDROOM = (6.5, 3.5)
IN_CABINET = (0.3, 2.5)
IN_CLOSET = (7.6, 4.5)
IN_WALL = (4.55, 1.0)  # inside the partition, beside the door
IN_OUTER_WALL = (3.0, -0.07)
IN_DOOR = (4.55, 2.5)  # the door opening: free
ON_BED = (6.5, 1.3)  # the bed is 0.5 m high: ears at 1.5 m are free above it

# name: (lo, hi) of the closed boxes
_BOXES: dict[str, tuple[tuple[float, float, float], tuple[float, float, float]]] = {
    "Wall_south": ((-0.15, -0.15, 0.0), (8.15, 0.0, CEILING)),
    "Wall_north": ((-0.15, 5.0, 0.0), (8.15, 5.15, CEILING)),
    "Wall_west": ((-0.15, 0.0, 0.0), (0.0, 5.0, CEILING)),
    "Wall_east": ((8.0, 0.0, 0.0), (8.15, 5.0, CEILING)),
    "Wall_partition_south": ((4.5, 0.0, 0.0), (4.6, 2.0, CEILING)),
    "Wall_partition_north": ((4.5, 3.0, 0.0), (4.6, 5.0, CEILING)),
    "Wall_door_lintel": ((4.5, 2.0, 2.1), (4.6, 3.0, CEILING)),
    "Cabinet_tall": ((0.0, 1.5, 0.0), (0.6, 3.5, 2.0)),
    "Closet": ((7.2, 4.0, 0.0), (8.0, 5.0, 2.4)),
    "Bed_double": ((5.5, 0.6, 0.0), (7.5, 2.2, 0.5)),
}


def _quad(z: float, up: bool):
    import trimesh

    v = np.array([[0, 0, z], [8, 0, z], [8, 5, z], [0, 5, z]], dtype=np.float64)
    f = np.array([[0, 1, 2], [0, 2, 3]] if up else [[0, 2, 1], [0, 3, 2]])
    return trimesh.Trimesh(v, f, process=False)


def build_flat_glb(path: str | Path) -> Path:
    """Write the flat as a GLB whose nodes are named after what they are."""
    import trimesh

    scene = trimesh.Scene()
    scene.add_geometry(_quad(0.0, up=True), node_name="Floor", geom_name="Floor")
    scene.add_geometry(_quad(CEILING, up=False), node_name="Ceiling", geom_name="Ceiling")
    for name, (lo, hi) in _BOXES.items():
        lo_a, hi_a = np.asarray(lo), np.asarray(hi)
        box = trimesh.creation.box(extents=hi_a - lo_a)
        box.apply_translation(0.5 * (lo_a + hi_a))
        scene.add_geometry(box, node_name=name, geom_name=name)
    path = Path(path)
    path.write_bytes(scene.export(file_type="glb"))
    return path


def write_label_map(path: str | Path, label_map: dict[str, str] | None = None) -> Path:
    path = Path(path)
    path.write_text(json.dumps(label_map or FLAT_LABEL_MAP))
    return path
