"""Procedural scenes: apartments, houses and offices as closed, labelled triangle meshes.

The paper trains and tests on Matterport3D homes; these are their stand-ins, made from a seed.
A layout is drawn on a 0.5 m grid: a hub (a hallway - straight, L-shaped or winding - or, in
small homes, the living room) with strips of rectangular rooms along it, and a public block
(living room, kitchen, dining room; an office's lobby) at one end. Walls are 0.1 m boxes on the
grid lines between rooms and around the outside; doorways (0.9-1.4 m wide, a lintel at 2.1 m)
and wide openings are cut into them. Floor and ceiling are one quad per room rectangle, so the
shell seen from inside is closed. Windows are glass panels on the inner face of outer walls,
and furniture, curtains and rugs are boxes. Every random choice comes from one
``numpy.random.Generator`` seeded with the scene seed: a seed gives the same scene, bit for bit.

Navigation: the agent stands on the lattice ``((i + 0.5) m, (j + 0.5) m)`` (see
``activerir.scenes.navgrid``). Walls lie on multiples of 0.5 m and every doorway is centred on a
lattice line, and the layout is checked on that lattice: every point at least
``NAV_CLEARANCE`` from all obstacles, 1 m moves kept clear by the same margin, must form one
connected component reaching every room. Furniture that would break this is not placed.

The work is split by what it does: ``layout`` (the floor plan, ``Rect``, the lattice check),
``walls`` (wall runs, doorways, windows and door leaves), ``furnishing`` (furniture boxes) and
``room_acoustics`` (materials); this module draws them in order and assembles the mesh.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from activerir.scenes.furnishing import Furnisher
from activerir.scenes.layout import (
    GRID,
    MAX_ROOMS,
    NAV_CLEARANCE,
    NAV_OFFSET,
    WALL_THICKNESS,
    Infeasible,
    Lattice,
    Plan,
    Rect,
    RectLike,
    draw_layout,
    label_grid,
    transform,
)
from activerir.scenes.materials import label_index
from activerir.scenes.room_acoustics import ROOM_CHARACTERS, draw_materials, draw_room_acoustics
from activerir.scenes.scene import Room, Scene, box_faces
from activerir.scenes.walls import (
    DOOR_HEIGHT,
    DOOR_WIDTH,
    Gap,
    Run,
    WallPiece,
    connect_rooms,
    place_openings,
    run_box,
    wall_pieces,
    wall_runs,
)

__all__ = ["AREA_LIMITS", "CEILING_RANGE", "DEFAULT_AREA", "DOOR_HEIGHT", "DOOR_WIDTH",
           "GENERATOR_VERSION", "GRID", "KINDS", "MAX_ROOMS", "NAV_CLEARANCE", "NAV_OFFSET",
           "ROOM_CHARACTERS", "ROOM_KINDS", "WALL_THICKNESS", "generate_scene"]

GENERATOR_VERSION = 2  # 2: rooms draw an acoustic character (soft, medium, hard)
KINDS: tuple[str, ...] = ("apartment", "house", "office")
ROOM_KINDS: tuple[str, ...] = ("living", "kitchen", "dining", "bedroom", "bathroom", "office",
                               "meeting", "lobby", "hallway")
#: floor area (m^2) a caller may ask for; the default scenes use 40-300
AREA_LIMITS: tuple[float, float] = (20.0, 300.0)
DEFAULT_AREA: dict[str, tuple[float, float]] = {
    "apartment": (40.0, 140.0), "house": (80.0, 300.0), "office": (60.0, 300.0)}
CEILING_RANGE: tuple[float, float] = (2.4, 3.5)
_CEILING_BY_KIND = {"apartment": (2.4, 2.8), "house": (2.4, 3.2), "office": (2.7, 3.5)}
_ATTEMPTS = 80


# ----------------------------------------------------------------------------- scene assembly
class _Builder:
    """Collects boxes and quads with per-face labels and materials."""

    def __init__(self) -> None:
        self.verts: list[np.ndarray] = []
        self.faces: list[np.ndarray] = []
        self.labels: list[np.ndarray] = []
        self.mats: list[np.ndarray] = []
        self.names: list[str] = []
        self.n = 0

    def mat(self, name: str) -> int:
        if name not in self.names:
            self.names.append(name)
        return self.names.index(name)

    def _add(self, v: np.ndarray, f: np.ndarray, label: str, mats: np.ndarray) -> None:
        self.verts.append(v)
        self.faces.append(f + self.n)
        self.labels.append(np.full(len(f), label_index(label), np.int16))
        self.mats.append(mats.astype(np.int16))
        self.n += len(v)

    def box(self, lo: tuple, hi: tuple, label: str, material: str,
            sides: dict[int, str] | None = None) -> None:
        """A box; ``sides`` maps box_faces' side index (2: -y, 3: +x, 4: +y, 5: -x) to another
        material for that side's two triangles."""
        v, f = box_faces(np.asarray(lo, np.float64), np.asarray(hi, np.float64))
        m = np.full(len(f), self.mat(material))
        for side, name in (sides or {}).items():
            m[2 * side:2 * side + 2] = self.mat(name)
        self._add(v, f, label, m)

    def quad(self, r: RectLike, z: float, label: str, material: str, up: bool) -> None:
        x0, y0, x1, y1 = r
        v = np.array([[x0, y0, z], [x1, y0, z], [x1, y1, z], [x0, y1, z]], dtype=np.float64)
        f = np.array([[0, 1, 2], [0, 2, 3]] if up else [[0, 2, 1], [0, 3, 2]], dtype=np.int64)
        self._add(v, f, label, np.full(2, self.mat(material)))


def _check_area(area: tuple[float, float]) -> tuple[float, float]:
    try:
        lo, hi = (float(a) for a in area)
    except (TypeError, ValueError):
        raise ValueError(f"area must be a (min, max) pair of floor areas in m^2, got {area!r}"
                         ) from None
    if not (math.isfinite(lo) and math.isfinite(hi)) or not \
            AREA_LIMITS[0] <= lo <= hi <= AREA_LIMITS[1]:
        raise ValueError(f"area range {area!r} must satisfy {AREA_LIMITS[0]:g} <= min <= max <= "
                         f"{AREA_LIMITS[1]:g} m^2 (the default scenes use 40-300)")
    return lo, hi


def generate_scene(seed: int, *, kind: str | None = None,
                   area: tuple[float, float] | None = None, name: str | None = None,
                   room_acoustics: bool = True) -> Scene:
    """A procedural apartment, house or office, the same for the same arguments.

    Args:
        seed: a non-negative integer; every random choice is drawn from it.
        kind: ``apartment``, ``house`` or ``office`` (drawn from the seed when None).
        area: (min, max) floor area in m^2, within ``AREA_LIMITS`` (default: ``DEFAULT_AREA``
            of the kind). The floor area is the footprint inside the outer walls' centre lines,
            which is what ``Scene.floor_area`` measures.
        name: the scene name (default ``<kind>-<seed>``).
        room_acoustics: each room draws an acoustic character (soft, medium or hard; see
            ``ROOM_CHARACTERS``) and its floor, wall and ceiling from it; False gives generator
            version 1's materials (one ceiling for the scene). The layout is the same either way.
    """
    if isinstance(seed, bool) or not isinstance(seed, int | np.integer) or seed < 0:
        raise ValueError(f"seed must be a non-negative integer, got {seed!r}")
    if kind is not None and kind not in KINDS:
        raise ValueError(f"unknown scene kind {kind!r}; expected one of {', '.join(KINDS)} "
                         "(or None to draw one from the seed)")
    if area is not None:
        area = _check_area(area)
    rng = np.random.default_rng(int(seed))
    if kind is None:
        kind = KINDS[int(rng.choice(len(KINDS), p=(0.45, 0.3, 0.25)))]
    lo, hi = area if area is not None else DEFAULT_AREA[kind]
    h = round(round(rng.uniform(*_CEILING_BY_KIND[kind]) / 0.05) * 0.05, 2)

    shell = _draw_shell(rng, kind, lo, hi, h)
    if shell is None:
        raise RuntimeError(f"seed {seed}: no valid {kind} layout with floor area in [{lo}, {hi}] "
                           f"m^2 after {_ATTEMPTS} draws; try another seed or a wider range")
    plans, runs, gaps, lattice = shell.plans, shell.runs, shell.gaps, shell.lattice

    per_label, floor_of, wall_of = draw_materials(rng, plans, kind)  # also keeps rng's stream
    ceiling_of = [per_label["ceiling"]] * len(plans)
    character = ["scene"] * len(plans)
    if room_acoustics:
        character, floor_of, wall_of, ceiling_of = draw_room_acoustics(seed, plans)
    b = _Builder()
    for i, p in enumerate(plans):
        for r in p.rects:
            b.quad(r, 0.0, "floor", floor_of[i], up=True)
            b.quad(r, h, "ceiling", ceiling_of[i], up=False)
    for k, lo3, hi3, _solid in shell.pieces:
        run = runs[k]
        low = wall_of[run.low] if run.low >= 0 else wall_of[run.high]
        high = wall_of[run.high] if run.high >= 0 else wall_of[run.low]
        sides = {5: low, 3: high} if run.axis == 0 else {2: low, 4: high}
        b.box(lo3, hi3, "wall", low, sides)

    furn = Furnisher(rng, plans, lattice, h, shell.grid)
    lattice.need = (np.bincount(lattice.room[lattice.free], minlength=len(plans)) * 0.3
                    ).astype(np.int64)
    meta_doors = [_doorway(runs[g.run], g) for g in gaps]
    for g in gaps:  # keep the floor in front of each doorway clear
        run = runs[g.run]
        for side, room in ((-1, run.low), (1, run.high)):
            furn.reserved[room].append(
                Rect.of_box(*run_box(run, g.a - 0.1, g.b + 0.1, 0, 0, *sorted((0.0, side * 1.0)))))
    meta_windows: list[dict] = []
    place_openings(rng, plans, runs, gaps, furn, h, kind, meta_windows)
    furn.furnish()
    for box in furn.boxes:
        b.box(box.lo, box.hi, box.label, per_label[box.label])

    total = float(sum(p.area for p in plans))
    meta = {
        "generator_version": GENERATOR_VERSION, "layout": shell.template, "num_rooms": len(plans),
        "floor_area": total, "footprint": [shell.w, shell.d], "area_range": [lo, hi],
        "doorways": meta_doors, "windows": meta_windows,
        "nav_spacing": 1.0, "nav_offset": NAV_OFFSET,
        "materials": {"label": per_label, "room_floor": floor_of, "room_wall": wall_of,
                      "room_ceiling": ceiling_of, "room_character": character},
    }
    return Scene(
        name=name or f"{kind}-{seed}", vertices=np.concatenate(b.verts),
        faces=np.concatenate(b.faces), face_label=np.concatenate(b.labels),
        face_material=np.concatenate(b.mats), materials=tuple(b.names), kind=kind,
        seed=int(seed), ceiling_height=float(h),
        rooms=tuple(Room(p.kind, tuple(p.rects)) for p in plans),
        furniture=tuple(furn.boxes), meta=meta,
    )


@dataclass
class _Shell:
    """A layout that passed the navigation check, with its walls and doorways."""

    plans: list[Plan]
    template: str
    w: float
    d: float
    grid: np.ndarray
    runs: list[Run]
    gaps: list[Gap]
    pieces: list[WallPiece]
    lattice: Lattice


def _draw_shell(rng: np.random.Generator, kind: str, lo: float, hi: float, h: float
                ) -> _Shell | None:
    """Layouts drawn until one's walls leave its lattice connected (None after _ATTEMPTS)."""
    for _ in range(_ATTEMPTS):
        try:
            plans, template, w, d = draw_layout(rng, kind, lo, hi)
            w, d = transform(plans, w, d, *(bool(b) for b in rng.random(3) < 0.5))
            grid = label_grid(plans, w, d)
            runs = wall_runs(grid)
            gaps = connect_rooms(rng, plans, runs, h, kind)
            pieces = wall_pieces(runs, gaps, h)
            lattice = Lattice(grid, len(plans))
            walls = np.array([Rect.of_box(lo3, hi3) for _, lo3, hi3, solid in pieces if solid])
            pm, em = lattice.blocked(walls)
            lattice.free &= ~pm
            lattice.efree &= ~em
            if not lattice.ok(lattice.free, lattice.efree):
                raise Infeasible
            return _Shell(plans, template, w, d, grid, runs, gaps, pieces, lattice)
        except Infeasible:
            continue
    return None


def _doorway(run: Run, g: Gap) -> dict:
    """The metadata of a doorway or opening: the rooms it joins, where and how large."""
    mid = (g.a + g.b) / 2
    centre = (run.q, mid) if run.axis == 0 else (mid, run.q)
    return {"rooms": [run.low, run.high], "kind": g.kind, "normal": "xy"[run.axis],
            "center": [centre[0], centre[1]], "width": round(g.b - g.a, 3),
            "height": round(g.top, 3)}
