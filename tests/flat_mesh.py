"""A hand-built two-bedroom flat, as a user's own model would be: trimesh primitives (not our
generator) exported as GLB with named nodes, so importing it exercises what a scan meets.

Plan (metres, Z up, ceiling 2.6): a living room (x 0..4.5, y 0..5) and a bedroom (x 4.6..8,
y 0..5), split by a 0.1 m wall with a 1 m door (y 2..3, 2.1 m high, a lintel above); north of
the living room a guest bedroom (x 1.6..4.5, y 5.15..9), entered through a 0.8 m door in the
living room's 0.15 m north wall (x 2.6..3.4). A 2 m tall cabinet stands against the living
room's west wall, a closet (a closed box up to 2.4 m) in the bedroom's north-east corner, a
double bed across the bedroom, and a double bed across the guest bedroom that leaves a 0.8 m
passage to the strip behind it (x 3.7..4.5). Floors and ceilings are open quads, walls and
furniture closed boxes.

What a 1 m navigation lattice meets here (issue 12): with nodes at x = k + 0.5, the guest
door's jambs (x 2.6 and 3.4) are 0.1 m from the nodes beside them, so nothing passes the door,
and the bed covers x 2.5 and 3.5 while x 4.5 is in the wall, so the strip behind the bed is cut
off from the door side of the room.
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
FREE_GUEST = (3.0, 5.6)  # the guest bedroom, between its door and its bed
BEHIND_GUEST_BED = (3.0, 8.4)  # the strip behind the guest bed
#: the guest bed's footprint and the strip behind it (x lo, x hi, y lo, y hi)
GUEST_BED = (1.6, 3.7, 6.2, 7.8)
GUEST_STRIP = (1.6, 4.5, 7.8, 9.0)
#: door openings: name -> footprint (x lo, x hi, y lo, y hi) of the gap in the wall
DOORS = {"bedroom": (4.5, 4.6, 2.0, 3.0), "guest": (2.6, 3.4, 5.0, 5.15)}

# name: (lo, hi) of the closed boxes
_BOXES: dict[str, tuple[tuple[float, float, float], tuple[float, float, float]]] = {
    "Wall_south": ((-0.15, -0.15, 0.0), (8.15, 0.0, CEILING)),
    "Wall_north_west": ((-0.15, 5.0, 0.0), (2.6, 5.15, CEILING)),
    "Wall_north_east": ((3.4, 5.0, 0.0), (8.15, 5.15, CEILING)),
    "Wall_guest_door_lintel": ((2.6, 5.0, 2.1), (3.4, 5.15, CEILING)),
    "Wall_guest_west": ((1.45, 5.15, 0.0), (1.6, 9.15, CEILING)),
    "Wall_guest_east": ((4.5, 5.15, 0.0), (4.65, 9.15, CEILING)),
    "Wall_guest_north": ((1.6, 9.0, 0.0), (4.5, 9.15, CEILING)),
    "Wall_west": ((-0.15, 0.0, 0.0), (0.0, 5.0, CEILING)),
    "Wall_east": ((8.0, 0.0, 0.0), (8.15, 5.0, CEILING)),
    "Wall_partition_south": ((4.5, 0.0, 0.0), (4.6, 2.0, CEILING)),
    "Wall_partition_north": ((4.5, 3.0, 0.0), (4.6, 5.0, CEILING)),
    "Wall_door_lintel": ((4.5, 2.0, 2.1), (4.6, 3.0, CEILING)),
    "Cabinet_tall": ((0.0, 1.5, 0.0), (0.6, 3.5, 2.0)),
    "Closet": ((7.2, 4.0, 0.0), (8.0, 5.0, 2.4)),
    "Bed_double": ((5.5, 0.6, 0.0), (7.5, 2.2, 0.5)),
    "Bed_guest": ((GUEST_BED[0], GUEST_BED[2], 0.0), (GUEST_BED[1], GUEST_BED[3], 0.5)),
}
#: name: (x lo, y lo), (x hi, y hi) of the floor and ceiling quads
_QUADS = {"": ((0.0, 0.0), (8.0, 5.0)), "_guest": ((1.6, 5.0), (4.5, 9.0))}
FLOOR_AREA = sum((hi[0] - lo[0]) * (hi[1] - lo[1]) for lo, hi in _QUADS.values())


def _quad(lo: tuple[float, float], hi: tuple[float, float], z: float, up: bool):
    import trimesh

    v = np.array([[lo[0], lo[1], z], [hi[0], lo[1], z], [hi[0], hi[1], z], [lo[0], hi[1], z]],
                 dtype=np.float64)
    f = np.array([[0, 1, 2], [0, 2, 3]] if up else [[0, 2, 1], [0, 3, 2]])
    return trimesh.Trimesh(v, f, process=False)


def build_flat_glb(path: str | Path) -> Path:
    """Write the flat as a GLB whose nodes are named after what they are."""
    import trimesh

    scene = trimesh.Scene()
    for suffix, (lo, hi) in _QUADS.items():
        for name, z, up in (("Floor", 0.0, True), ("Ceiling", CEILING, False)):
            scene.add_geometry(_quad(lo, hi, z, up), node_name=name + suffix,
                               geom_name=name + suffix)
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


def main() -> None:
    """``python tests/flat_mesh.py [OUT_DIR]``: the flat's default and fitted navigation grids,
    what each drops and what each costs (the fit's time as a ratio to one default build,
    measured in the same run, median of 5); one JSON line."""
    import os
    import sys
    import tempfile
    import time

    from activerir.scenes.navgrid import build_navgrid, fit_navgrid, navgrid_report
    from activerir.scenes.scene import Scene

    folder = Path(sys.argv[1]) if len(sys.argv) > 1 else Path(tempfile.mkdtemp())
    scene = Scene.from_mesh(build_flat_glb(folder / "flat.glb"), FLAT_LABEL_MAP)
    out: dict[str, object] = {"load_average_start": os.getloadavg()}
    times: dict[str, list[float]] = {"build_s": [], "fit_s": []}
    for _ in range(5):
        for key, fn in (("build_s", build_navgrid), ("fit_s", fit_navgrid)):
            t0 = time.perf_counter()
            grid = fn(scene)
            times[key].append(time.perf_counter() - t0)
            out[key[:-2]] = navgrid_report(grid)
    med = {k: float(np.median(v)) for k, v in times.items()}
    out |= {k: round(v, 3) for k, v in med.items()}
    out["fit_over_build"] = round(med["fit_s"] / med["build_s"], 1)
    out["load_average_end"] = os.getloadavg()
    print(json.dumps(out))


if __name__ == "__main__":
    main()
