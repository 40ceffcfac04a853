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
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components

from activerir.scenes.materials import LABEL_MATERIALS, LABELS, label_index
from activerir.scenes.scene import Box, Room, Scene, box_faces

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
MAX_ROOMS = 12
DOOR_WIDTH: tuple[float, float] = (0.9, 1.4)
DOOR_HEIGHT = 2.1
WALL_THICKNESS = 0.1
GRID = 0.5  # layout resolution (m)
NAV_CLEARANCE = 0.25  # agent radius 0.2 m plus a margin for the mesh-based navigation grid
NAV_OFFSET = 0.5  # lattice points are (i + NAV_OFFSET, j + NAV_OFFSET) metres

_HALF = WALL_THICKNESS / 2
_MIN_ROOM = 2.0  # narrowest room side (m)
_MIN_DEPTH = 2.5  # shallowest strip of rooms (m)
_BODY = (0.1, 1.85)  # a box counts as an obstacle if it overlaps this height band
_ATTEMPTS = 80

Rect = tuple[float, float, float, float]  # xmin, ymin, xmax, ymax


class _Infeasible(Exception):
    """This draw of the layout does not work out; the caller draws again."""


def _pick(rng: np.random.Generator, lo: float, hi: float) -> float:
    """A multiple of GRID drawn uniformly from [lo, hi]."""
    a, b = math.ceil(lo / GRID - 1e-9), math.floor(hi / GRID + 1e-9)
    if b < a:
        raise _Infeasible
    return float(rng.integers(a, b + 1)) * GRID


def _choice(rng: np.random.Generator, options: tuple[str, ...] | list[str]) -> str:
    return options[int(rng.integers(len(options)))]


def _area(r: Rect) -> float:
    return (r[2] - r[0]) * (r[3] - r[1])


# ----------------------------------------------------------------------------- layout
@dataclass
class _Plan:
    """A room of the layout being drawn."""

    kind: str
    rects: list[Rect]
    role: str  # "hub", "public" or "strip"

    @property
    def area(self) -> float:
        return sum(_area(r) for r in self.rects)


@dataclass(frozen=True)
class _Region:
    """A strip of rooms along the hub, sliced side by side along axis ``along``."""

    rect: Rect
    along: int
    hub_low: bool  # the hub is on the low side of the other axis
    slice_end: float | None = None  # cut only up to here; the last room runs to the rect end

    @property
    def span(self) -> tuple[float, float]:
        end = self.rect[self.along + 2] if self.slice_end is None else self.slice_end
        return self.rect[self.along], end


def _footprint(rng: np.random.Generator, lo: float, hi: float) -> tuple[float, float]:
    """A W x D rectangle (multiples of GRID, W the long side when possible) with area in range."""
    for _ in range(40):
        a = rng.uniform(lo, hi)
        w = round(math.sqrt(a * rng.uniform(1.0, 1.9)) / GRID) * GRID
        d = round(a / w / GRID) * GRID if w > 0 else 0.0
        if lo <= w * d <= hi and min(w, d) >= 5.0:
            return w, d
    # tiny or narrow ranges: every rectangle that fits, one drawn
    fits = [(w, d) for w in np.arange(4.0, 30.01, GRID) for d in np.arange(5.0, 25.01, GRID)
            if lo <= w * d <= hi and max(w, d) / min(w, d) <= 2.5]
    if not fits:
        raise ValueError(f"no footprint of 0.5 m steps has a floor area in [{lo}, {hi}] m^2; "
                         "ask for a wider area range")
    w, d = fits[int(rng.integers(len(fits)))]
    return float(w), float(d)


def _public_block(rng: np.random.Generator, xl: float, d: float, scene_kind: str, n: int,
                  y0: float, y1: float) -> tuple[list[_Plan], list[_Region]]:
    """The column ``[0, xl] x [0, d]`` at the hallway's start ``y0..y1``: a living room (an
    office's lobby) the hallway opens into, a kitchen and dining room beside it in homes, and
    what is left as regions of further rooms (reached through the public rooms)."""
    main = "lobby" if scene_kind == "office" else "living"
    # where the main room may lie: around the hallway's end, leaving nothing or a room's depth
    # on either side
    spans = []
    for depth in np.arange(3.5, 6.51, GRID):
        for p0 in np.arange(0.0, d - depth + 1e-9, GRID):
            below, above = p0, d - p0 - depth
            if p0 <= y0 + 1e-9 and p0 + depth >= y1 - 1e-9 and \
                    (below < 1e-9 or below >= _MIN_DEPTH) and (above < 1e-9 or above >= _MIN_DEPTH):
                spans.append((float(p0), float(p0 + depth)))
    if not spans:
        raise _Infeasible
    p0, p1 = spans[int(rng.integers(len(spans)))]
    stack = [(main, p0, p1)]
    wanted = []
    if scene_kind != "office" and n >= 5 and d >= 6.0:
        wanted.append(("kitchen", _MIN_DEPTH, 4.0))
        if n >= 7:
            wanted.append(("dining", 3.0, 4.5))
    for kind, lo, hi in wanted:
        sides = sorted(((p0, 0), (d - p1, 1)), key=lambda t: (-t[0], t[1]))
        room, side = sides[0]
        if room < lo:
            continue
        k = _pick(rng, lo, min(hi, room))
        if side == 0:
            stack.insert(0, (kind, p0 - k, p0))
            p0 -= k
        else:
            stack.append((kind, p1, p1 + k))
            p1 += k
    regions = []
    if 0 < p0 < _MIN_DEPTH:  # too thin for a room: the public room grows instead
        stack[0] = (stack[0][0], 0.0, stack[0][2])
    elif p0 > 0:
        regions.append(_Region((0.0, 0.0, xl, p0), 0, hub_low=False))
    if 0 < d - p1 < _MIN_DEPTH:
        stack[-1] = (stack[-1][0], stack[-1][1], d)
    elif p1 < d:
        regions.append(_Region((0.0, p1, xl, d), 0, hub_low=True))
    return [_Plan(kind, [(0.0, a, xl, b)], "public") for kind, a, b in stack], regions


def _template(rng: np.random.Generator, name: str, w: float, d: float, n: int,
              scene_kind: str, notch: float) -> tuple[list[_Plan], list[_Region]]:
    """Hub and public rooms of one layout template, and the regions left for strip rooms."""
    if name == "open":
        hub_kind = "office" if scene_kind == "office" else "living"
        if d >= 8.0 and n >= 5 and rng.random() < 0.5:
            yb = _pick(rng, _MIN_DEPTH, d - 5.5)
            yt = _pick(rng, yb + 3.0, min(d - _MIN_DEPTH, yb + 6.0))
            hub = _Plan(hub_kind, [(0.0, yb, w, yt)], "hub")
            return [hub], [_Region((0.0, 0.0, w, yb), 0, False), _Region((0.0, yt, w, d), 0, True)]
        yl = _pick(rng, max(_MIN_DEPTH, min(0.45 * d, d - _MIN_DEPTH)), min(d - _MIN_DEPTH, 6.5))
        if d - yl > 7.0:
            raise _Infeasible
        return [_Plan(hub_kind, [(0.0, 0.0, w, yl)], "hub")], [_Region((0.0, yl, w, d), 0, True)]

    c = 2.0 if scene_kind == "office" and rng.random() < 0.4 else 1.5
    lo_xl, hi_xl = (3.0, 5.0) if scene_kind == "office" else (3.5, 6.0)
    xl = _pick(rng, lo_xl, min(hi_xl, max(lo_xl, 0.4 * w)))
    deep = 8.0 if scene_kind == "office" else 6.5  # deeper strips are split front/back later
    if name == "straight":
        if d < c + _MIN_DEPTH or w - xl < 2 * _MIN_ROOM:
            raise _Infeasible
        if d - c >= 2 * _MIN_DEPTH and rng.random() < 0.8:
            yc = _pick(rng, max(_MIN_DEPTH, d - c - 2 * deep), min(d - c - _MIN_DEPTH, 2 * deep))
        else:
            yc = 0.0
        # an L-shaped footprint: the top strip stops short of the far end
        top_end = w
        if notch > 0:
            cut = min(round(notch / (d - yc - c) / GRID) * GRID, w - xl - 2 * _MIN_ROOM)
            if cut >= _MIN_ROOM:
                top_end = w - cut
        hub = _Plan("hallway", [(xl, yc, w, yc + c)], "hub")
        public, regions = _public_block(rng, xl, d, scene_kind, n, yc, yc + c)
        regions.append(_Region((xl, yc + c, top_end, d), 0, True))
        if yc > 0:
            regions.append(_Region((xl, 0.0, w, yc), 0, False))
        return [hub, *public], regions
    if name == "l_shaped":
        if w - xl < _MIN_ROOM + c + _MIN_DEPTH or d < 2 * _MIN_DEPTH + c:
            raise _Infeasible
        # the leg goes down from the hallway's far end; the rooms right of it run up past the
        # corner, so the top strip is kept shallow and the right strip narrow
        xv = _pick(rng, max(xl + _MIN_ROOM, w - c - 5.5), w - c - _MIN_DEPTH)
        yc = _pick(rng, max(_MIN_DEPTH, d - c - 4.5), d - c - _MIN_DEPTH)
        hub = _Plan("hallway", [(xl, yc, xv + c, yc + c), (xv, 0.0, xv + c, yc)], "hub")
        public, regions = _public_block(rng, xl, d, scene_kind, n, yc, yc + c)
        inside = (xl, 0.0, xv, yc)
        regions += [_Region((xl, yc + c, xv + c, d), 0, True),
                    _Region(inside, 0, False) if xv - xl >= yc else _Region(inside, 1, False),
                    _Region((xv + c, 0.0, w, d), 1, True, slice_end=yc + c)]
        return [hub, *public], regions
    if name == "winding":
        if w - xl < _MIN_ROOM + c + _MIN_DEPTH or d < 2 * _MIN_DEPTH + c + 1.0:
            raise _Infeasible
        y2 = 0.0
        if d >= 2 * _MIN_DEPTH + 2 * c + 1.0 + _MIN_DEPTH and rng.random() < 0.5:
            y2 = _pick(rng, _MIN_DEPTH, d - 2 * c - 1.0 - 2 * _MIN_DEPTH)
        y1 = _pick(rng, max(_MIN_DEPTH, y2 + c + 1.0), d - c - _MIN_DEPTH)
        xv = _pick(rng, xl + _MIN_ROOM, w - c - _MIN_DEPTH)
        hub = _Plan("hallway", [(xl, y1, xv + c, y1 + c), (xv, y2 + c, xv + c, y1),
                                (xv, y2, w, y2 + c)], "hub")
        public, regions = _public_block(rng, xl, d, scene_kind, n, y1, y1 + c)
        regions += [_Region((xl, y1 + c, xv + c, d), 0, True),
                    _Region((xv + c, y2 + c, w, d), 0, True),
                    _Region((xl, 0.0, xv, y1), 0, False)]
        if y2 > 0:
            regions.append(_Region((xv, 0.0, w, y2), 0, False))
        return [hub, *public], regions
    raise ValueError(f"unknown layout template {name!r}")


def _allocate(regions: list[_Region], rooms: int, budget: int, min_avg: float, max_avg: float
              ) -> list[int]:
    """Rooms per region: enough that none is wider than ``max_avg`` on average (at most
    ``budget`` in all), then more, to the region whose rooms would stay widest, until there are
    ``rooms``."""
    lengths = [r.span[1] - r.span[0] for r in regions]
    k = [max(1, math.ceil(x / max_avg - 1e-9)) for x in lengths]
    while sum(k) > budget and max(k) > 1:
        worst = min((i for i in range(len(k)) if k[i] > 1), key=lambda i: (lengths[i] / k[i], i))
        k[worst] -= 1
    for _ in range(max(0, rooms - sum(k))):
        best = max(range(len(regions)), key=lambda i: (lengths[i] / (k[i] + 1), -i))
        if lengths[best] / (k[best] + 1) < min_avg:
            break
        k[best] += 1
    return k


def _slice(rng: np.random.Generator, region: _Region, k: int) -> list[Rect]:
    """Cut ``region`` into ``k`` rooms side by side, each at least _MIN_ROOM wide."""
    a, b = region.span
    total, unit = round((b - a) / GRID), round(_MIN_ROOM / GRID)
    k = max(1, min(k, total // unit))
    extra = rng.multinomial(total - k * unit, rng.dirichlet(np.full(k, 3.0)))
    edges = a + GRID * np.concatenate([[0], np.cumsum(unit + extra)])
    edges[-1] = region.rect[region.along + 2]
    out = []
    x0, y0, x1, y1 = region.rect
    for s, e in zip(edges[:-1], edges[1:], strict=True):
        out.append((float(s), y0, float(e), y1) if region.along == 0 else (x0, float(s), x1,
                                                                             float(e)))
    return out


def _split_deep(rng: np.random.Generator, rect: Rect, region: _Region, max_depth: float
                ) -> list[Rect]:
    """A room deeper than ``max_depth`` becomes a front room (on the hub) and a back room."""
    ax = 1 - region.along
    lo, hi = rect[ax], rect[ax + 2]
    if hi - lo <= max_depth or rect[region.along + 2] - rect[region.along] < _MIN_ROOM:
        return [rect]
    front = _pick(rng, _MIN_DEPTH + 0.5, hi - lo - _MIN_DEPTH)
    cut = lo + front if region.hub_low else hi - front
    a, b = list(rect), list(rect)
    a[ax + 2], b[ax] = cut, cut
    near, far = (tuple(a), tuple(b)) if region.hub_low else (tuple(b), tuple(a))
    return [near, far]  # type: ignore[list-item]


def _assign_kinds(plans: list[_Plan], scene_kind: str) -> None:
    """Name the strip rooms: bathrooms smallest, then kitchen, then bedrooms or offices."""
    strip = [i for i, p in enumerate(plans) if p.role == "strip"]
    order = sorted(strip, key=lambda i: (plans[i].area, i))
    has_kitchen = any(p.kind == "kitchen" for p in plans)
    n_bath = 1 + (len(strip) >= 6)
    if scene_kind == "office":
        n_bath = 1 + (len(strip) >= 7)
    for i in order[:n_bath]:
        plans[i].kind = "bathroom"
    rest = order[n_bath:]
    if not has_kitchen and len(rest) >= 2 and (scene_kind != "office" or len(rest) >= 3):
        plans[rest[0]].kind = "kitchen"
        rest = rest[1:]
    if scene_kind == "office":
        for j, i in enumerate(reversed(rest)):
            plans[i].kind = "meeting" if j == 1 else "office"
        return
    for i in rest:
        plans[i].kind = "bedroom"
    if len(rest) >= 4:
        plans[rest[0]].kind = "office"


def _layout(rng: np.random.Generator, scene_kind: str, lo: float, hi: float
            ) -> tuple[list[_Plan], str, float, float]:
    """Rooms (rectangles on the GRID, in a W x D footprint), the template name, W and D."""
    notch_wanted = scene_kind == "house" and rng.random() < 0.4
    w, d = _footprint(rng, lo, hi)
    if d > w and w >= 5.0:
        w, d = d, w
    a = w * d
    per_room = 28.0 if scene_kind == "office" else 22.0
    n = int(np.clip(round(3 + (a - 35) / per_room + rng.normal(0, 0.8)), 3, MAX_ROOMS))
    if n <= 4 or d < 6.0 or (n <= 6 and rng.random() < 0.3):
        name = "open"
    else:
        weights = {"apartment": (0.45, 0.3, 0.25), "house": (0.35, 0.35, 0.3),
                   "office": (0.45, 0.3, 0.25)}[scene_kind]
        name = ("straight", "l_shaped", "winding")[int(rng.choice(3, p=weights))]
    notch = 0.0
    if notch_wanted and name == "straight":
        notch = a * rng.uniform(0.08, 0.18)
    fixed, regions = _template(rng, name, w, d, n, scene_kind, notch)
    office = scene_kind == "office"
    max_avg = max(8.0 if office else 5.5, 1.3 * math.sqrt(a / MAX_ROOMS))
    counts = _allocate(regions, n - len(fixed), MAX_ROOMS - len(fixed), 3.0 if office else 2.8,
                       max_avg)
    plans = list(fixed)
    deep = 7.5 if scene_kind == "office" else 6.0
    cut = [(rect, region) for region, k in zip(regions, counts, strict=True)
           for rect in _slice(rng, region, k)]
    for j, (rect, region) in enumerate(cut):
        room_left = MAX_ROOMS - len(plans) - (len(cut) - j)  # rooms still free to add
        parts = _split_deep(rng, rect, region, deep) if room_left >= 1 else [rect]
        plans += [_Plan("room", [p], "strip") for p in parts]
    if len(plans) > MAX_ROOMS or len(plans) < 3:
        raise _Infeasible
    total = sum(p.area for p in plans)
    if not lo - 1e-6 <= total <= hi + 1e-6:
        raise _Infeasible
    _assign_kinds(plans, scene_kind)
    return plans, name, w, d


def _transform(plans: list[_Plan], w: float, d: float, swap: bool, flip_x: bool, flip_y: bool
               ) -> tuple[float, float]:
    """Mirror and transpose the layout in place so scenes do not all face the same way."""
    for p in plans:
        out = []
        for x0, y0, x1, y1 in p.rects:
            if flip_x:
                x0, x1 = w - x1, w - x0
            if flip_y:
                y0, y1 = d - y1, d - y0
            if swap:
                x0, y0, x1, y1 = y0, x0, y1, x1
            out.append((x0, y0, x1, y1))
        p.rects = out
    return (d, w) if swap else (w, d)


# ----------------------------------------------------------------------------- walls and doors
@dataclass(frozen=True)
class _Run:
    """A straight wall between two labels: the line x = q (axis 0) or y = q (axis 1)."""

    axis: int
    q: float
    t0: float
    t1: float
    low: int  # room on the low-coordinate side, -1 outside
    high: int

    @property
    def length(self) -> float:
        return self.t1 - self.t0


@dataclass(frozen=True)
class _Gap:
    """A doorway or opening cut into a run, from ``a`` to ``b`` along it, up to ``top``."""

    run: int
    a: float
    b: float
    top: float
    kind: str  # "door" or "opening"
    full: bool = False  # the whole run is removed


def _label_grid(plans: list[_Plan], w: float, d: float) -> np.ndarray:
    grid = np.full((round(d / GRID), round(w / GRID)), -1, dtype=np.int64)
    for i, p in enumerate(plans):
        for x0, y0, x1, y1 in p.rects:
            grid[round(y0 / GRID):round(y1 / GRID), round(x0 / GRID):round(x1 / GRID)] = i
    return grid


def _runs(grid: np.ndarray) -> list[_Run]:
    """Maximal wall runs between differing labels (outside is -1)."""
    pad = np.pad(grid, 1, constant_values=-1)
    out: list[_Run] = []
    ny, nx = grid.shape
    for axis, count in ((0, nx + 1), (1, ny + 1)):
        for i in range(count):
            a = pad[1:-1, i] if axis == 0 else pad[i, 1:-1]
            b = pad[1:-1, i + 1] if axis == 0 else pad[i + 1, 1:-1]
            k, m = 0, len(a)
            while k < m:
                if a[k] == b[k]:
                    k += 1
                    continue
                s = k
                while k < m and a[k] == a[s] and b[k] == b[s]:
                    k += 1
                out.append(_Run(axis, i * GRID, s * GRID, k * GRID, int(a[s]), int(b[s])))
    return out


def _door_centres(run: _Run, width: float) -> list[float]:
    """Lattice lines along ``run`` on which a doorway of ``width`` fits between the walls."""
    out = []
    c = math.floor(run.t0 - NAV_OFFSET) + NAV_OFFSET
    while c <= run.t1:
        if c - width / 2 >= run.t0 + _HALF - 1e-6 and c + width / 2 <= run.t1 - _HALF + 1e-6:
            out.append(c)
        c += 1.0
    return out


_OPEN_PAIRS = {
    frozenset(("living", "kitchen")): 0.6, frozenset(("living", "dining")): 0.7,
    frozenset(("kitchen", "dining")): 0.6, frozenset(("living", "hallway")): 0.5,
    frozenset(("lobby", "hallway")): 0.7, frozenset(("office", "hallway")): 0.2,
}


def _make_gap(rng: np.random.Generator, run_id: int, run: _Run, kinds: tuple[str, str], h: float
              ) -> _Gap:
    p_open = _OPEN_PAIRS.get(frozenset(kinds), 0.0)
    if run.length >= 1.5 and rng.random() < p_open:
        top = h if rng.random() < 0.5 else round(rng.uniform(DOOR_HEIGHT, max(DOOR_HEIGHT,
                                                                             h - 0.2)), 2)
        if run.length <= 3.0 or rng.random() < 0.4:
            return _Gap(run_id, run.t0 + _HALF, run.t1 - _HALF, top, "opening", full=True)
        width = round(rng.uniform(1.5, min(3.5, run.length - 0.4)), 2)
        centres = _door_centres(run, width)
        if centres:
            c = centres[int(rng.integers(len(centres)))]
            return _Gap(run_id, c - width / 2, c + width / 2, top, "opening")
    width = 0.9 + 0.05 * int(rng.integers(0, 11))
    centres = _door_centres(run, width)
    while not centres:  # the run is short: the widest door that fits
        width = round(width - 0.05, 2)
        centres = _door_centres(run, width)
    c = centres[int(rng.integers(len(centres)))]
    return _Gap(run_id, c - width / 2, c + width / 2, DOOR_HEIGHT, "door")


def _connect(rng: np.random.Generator, plans: list[_Plan], runs: list[_Run], h: float,
             scene_kind: str) -> list[_Gap]:
    """Doorways so every room is reachable from the hub (never through a bathroom), plus a few
    extra ones for loops and open plans."""
    best: dict[tuple[int, int], int] = {}
    for k, r in enumerate(runs):
        if r.low >= 0 and r.high >= 0:
            key = (min(r.low, r.high), max(r.low, r.high))
            if key not in best or r.length > runs[best[key]].length:
                best[key] = k
    usable = {key: k for key, k in best.items() if _door_centres(runs[k], DOOR_WIDTH[0])}
    rank = {"hallway": 0, "living": 1, "lobby": 1, "dining": 2, "kitchen": 3, "office": 4,
            "meeting": 4, "bedroom": 5}
    bath_rank = {"hallway": 0, "bedroom": 1, "living": 2, "lobby": 2, "office": 3}
    hub = next(i for i, p in enumerate(plans) if p.role == "hub")
    connected, gaps = [hub], []
    linked: set[tuple[int, int]] = set()
    progress = True
    while progress:
        progress = False
        for i in range(len(plans)):
            if i in connected:
                continue
            table = bath_rank if plans[i].kind == "bathroom" else rank
            cands = [(table.get(plans[j].kind, 9), j) for j in connected
                     if plans[j].kind != "bathroom" and (min(i, j), max(i, j)) in usable]
            if not cands:
                continue
            j = min(cands)[1]
            key = (min(i, j), max(i, j))
            gaps.append(_make_gap(rng, usable[key], runs[usable[key]],
                                  (plans[i].kind, plans[j].kind), h))
            linked.add(key)
            connected.append(i)
            progress = True
    if len(connected) < len(plans):
        raise _Infeasible
    p_loop = 0.25 if scene_kind == "office" else 0.12
    for key in sorted(usable):
        if key in linked:
            continue
        kinds = (plans[key[0]].kind, plans[key[1]].kind)
        if "bathroom" in kinds:
            continue
        if frozenset(kinds) in _OPEN_PAIRS and kinds[0] != kinds[1]:
            p = 0.6
        else:
            p = p_loop
        if rng.random() < p:
            gaps.append(_make_gap(rng, usable[key], runs[usable[key]], kinds, h))
            linked.add(key)
    return gaps


def _run_box(run: _Run, a: float, b: float, z0: float, z1: float, off0: float = -_HALF,
             off1: float = _HALF) -> tuple[tuple[float, float, float], tuple[float, float, float]]:
    """The box from ``a`` to ``b`` along ``run``, ``off0..off1`` across it, ``z0..z1`` high."""
    if run.axis == 0:
        return (run.q + off0, a, z0), (run.q + off1, b, z1)
    return (a, run.q + off0, z0), (b, run.q + off1, z1)


def _wall_pieces(runs: list[_Run], gaps: list[_Gap], h: float
                 ) -> list[tuple[int, tuple, tuple, bool]]:
    """(run id, lo, hi, is_solid) wall boxes: runs minus gaps, lintels above doors."""
    by_run: dict[int, list[_Gap]] = {}
    for g in gaps:
        by_run.setdefault(g.run, []).append(g)
    out = []
    z0, z1 = -_HALF, h + _HALF
    for k, run in enumerate(runs):
        s = run.t0 - _HALF
        for g in sorted(by_run.get(k, []), key=lambda g: g.a):
            a, b = (run.t0 - _HALF, run.t1 + _HALF) if g.full else (g.a, g.b)
            if a > s + 1e-9:
                out.append((k, *_run_box(run, s, a, z0, z1), True))
            if g.top < h - 1e-6:
                out.append((k, *_run_box(run, a, b, g.top, z1), False))
            s = b
        if run.t1 + _HALF > s + 1e-9:
            out.append((k, *_run_box(run, s, run.t1 + _HALF, z0, z1), True))
    return out


# ----------------------------------------------------------------------------- navigation check
class _Lattice:
    """The agent's 1 m lattice over the footprint, with points and moves blocked by boxes."""

    def __init__(self, grid: np.ndarray, n_rooms: int) -> None:
        ny, nx = grid.shape
        xs = np.arange(NAV_OFFSET, nx * GRID, 1.0)
        ys = np.arange(NAV_OFFSET, ny * GRID, 1.0)
        gx, gy = np.meshgrid(xs, ys, indexing="xy")
        pts = np.column_stack([gx.ravel(), gy.ravel()])
        cell = grid[np.floor(pts[:, 1] / GRID + 0.5).astype(int).clip(0, ny - 1),
                    np.floor(pts[:, 0] / GRID + 0.5).astype(int).clip(0, nx - 1)]
        keep = cell >= 0
        self.pts, self.room = pts[keep], cell[keep]
        index = {(round(x * 2), round(y * 2)): i for i, (x, y) in enumerate(self.pts)}
        edges = []
        for i, (x, y) in enumerate(self.pts):
            for dx, dy in ((1.0, 0.0), (0.0, 1.0)):
                j = index.get((round((x + dx) * 2), round((y + dy) * 2)))
                if j is not None:
                    edges.append((i, j))
        self.edges = np.array(edges, dtype=np.int64).reshape(-1, 2)
        lo = np.minimum(self.pts[self.edges[:, 0]], self.pts[self.edges[:, 1]])
        hi = np.maximum(self.pts[self.edges[:, 0]], self.pts[self.edges[:, 1]])
        self.edge_rect = np.column_stack([lo, hi])
        self.free = np.ones(len(self.pts), dtype=bool)
        self.efree = np.ones(len(self.edges), dtype=bool)
        self.n_rooms = n_rooms
        self.need = np.zeros(n_rooms, dtype=np.int64)

    def blocked(self, rects: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Points and moves closer than NAV_CLEARANCE to any of ``rects`` (M, 4)."""
        rects = np.asarray(rects, dtype=np.float64).reshape(-1, 4)
        if not len(rects):
            return np.zeros(len(self.pts), bool), np.zeros(len(self.edges), bool)

        def near(box: np.ndarray) -> np.ndarray:  # box (K, 4): rect-to-rect distance
            dx = np.maximum(0.0, np.maximum(rects[None, :, 0] - box[:, None, 2],
                                            box[:, None, 0] - rects[None, :, 2]))
            dy = np.maximum(0.0, np.maximum(rects[None, :, 1] - box[:, None, 3],
                                            box[:, None, 1] - rects[None, :, 3]))
            return (np.hypot(dx, dy) < NAV_CLEARANCE).any(1)

        return near(np.column_stack([self.pts, self.pts])), near(self.edge_rect)

    def ok(self, free: np.ndarray, efree: np.ndarray) -> bool:
        """One connected component of free points, each room keeping what it needs."""
        if not free.any():
            return False
        counts = np.bincount(self.room[free], minlength=self.n_rooms)
        if (counts < np.maximum(self.need, 1)).any():
            return False
        use = efree & free[self.edges[:, 0]] & free[self.edges[:, 1]]
        idx = np.flatnonzero(free)
        remap = np.full(len(free), -1)
        remap[idx] = np.arange(len(idx))
        e = remap[self.edges[use]]
        adj = coo_matrix((np.ones(len(e)), (e[:, 0], e[:, 1])), shape=(len(idx), len(idx)))
        return connected_components(adj, directed=False)[0] == 1

    def try_add(self, rects: np.ndarray) -> bool:
        """Block ``rects`` if the lattice stays connected; report whether it did."""
        pm, em = self.blocked(rects)
        free, efree = self.free & ~pm, self.efree & ~em
        if not self.ok(free, efree):
            return False
        self.free, self.efree = free, efree
        return True


def _is_obstacle(lo: tuple, hi: tuple) -> bool:
    return lo[2] < _BODY[1] and hi[2] > _BODY[0]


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

    def quad(self, r: Rect, z: float, label: str, material: str, up: bool) -> None:
        x0, y0, x1, y1 = r
        v = np.array([[x0, y0, z], [x1, y0, z], [x1, y1, z], [x0, y1, z]], dtype=np.float64)
        f = np.array([[0, 1, 2], [0, 2, 3]] if up else [[0, 2, 1], [0, 3, 2]], dtype=np.int64)
        self._add(v, f, label, np.full(2, self.mat(material)))


def _draw_materials(rng: np.random.Generator, plans: list[_Plan], scene_kind: str
                    ) -> tuple[dict[str, str], list[str], list[str]]:
    """Per-label materials for the scene, and per-room floor and wall materials."""
    per_label = {lab: _choice(rng, LABEL_MATERIALS[lab]) for lab in LABELS}
    wet = ("kitchen", "bathroom")
    floors = LABEL_MATERIALS["floor"]
    wet_floors = tuple(m for m in ("tile_floor", "linoleum", "marble", "concrete_floor")
                       if m in floors)
    dry_floors = tuple(m for m in floors if m != "tile_floor") if scene_kind != "office" else \
        tuple(m for m in ("carpet", "linoleum", "concrete_floor", "wood_floor") if m in floors)
    main_floor, wet_floor = _choice(rng, dry_floors), _choice(rng, wet_floors)
    walls = LABEL_MATERIALS["wall"]
    main_wall = _choice(rng, tuple(m for m in walls if m != "wood_panel"))
    wet_wall = _choice(rng, tuple(m for m in ("painted_block", "plaster", "gypsum", "concrete")
                                  if m in walls))
    floor_of, wall_of = [], []
    for p in plans:
        floor_of.append(wet_floor if p.kind in wet else main_floor)
        if p.kind in wet:
            wall_of.append(wet_wall)
        elif p.kind in ("living", "bedroom", "office", "meeting", "dining") and rng.random() < 0.2:
            wall_of.append(_choice(rng, walls))  # an accent wall finish in this room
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


def _draw_room_acoustics(seed: int, plans: list[_Plan]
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
        floor_of.append(_choice(rng, floors))
        wall_of.append(_choice(rng, walls))
        ceiling_of.append(_choice(rng, ceilings))
    return character, floor_of, wall_of, ceiling_of


@dataclass(frozen=True)
class _Item:
    """A furniture item: box label, size ranges (along its wall, across, up), placement."""

    label: str
    along: tuple[float, float]
    depth: tuple[float, float]
    height: tuple[float, float]
    mode: str = "wall"  # wall (back to a wall), center, rug
    prob: float = 1.0
    extra: str = ""  # companion: nightstands, coffee_table, upper_cabinets


_FURNITURE: dict[str, tuple[_Item, ...]] = {
    "living": (
        _Item("sofa", (1.8, 2.4), (0.85, 0.95), (0.8, 0.9), extra="coffee_table"),
        _Item("cabinet", (1.2, 1.8), (0.4, 0.5), (0.45, 0.6)),
        _Item("shelf", (0.8, 1.6), (0.3, 0.4), (1.6, 2.0), prob=0.6),
        _Item("sofa", (0.8, 1.0), (0.8, 0.9), (0.8, 0.9), prob=0.4),
        _Item("rug", (0.4, 0.6), (0.4, 0.6), (0.01, 0.02), mode="rug", prob=0.5),
    ),
    "kitchen": (
        _Item("counter", (1.8, 3.6), (0.6, 0.65), (0.88, 0.92), extra="upper_cabinets"),
        _Item("cabinet", (0.6, 0.75), (0.65, 0.7), (1.75, 1.95)),
        _Item("counter", (1.2, 2.4), (0.6, 0.65), (0.88, 0.92), prob=0.5),
        _Item("table", (1.0, 1.6), (0.7, 0.9), (0.72, 0.76), mode="center", prob=0.6),
    ),
    "dining": (
        _Item("table", (1.4, 2.2), (0.8, 1.0), (0.72, 0.76), mode="center"),
        _Item("cabinet", (1.2, 2.0), (0.4, 0.5), (0.8, 1.0), prob=0.7),
        _Item("rug", (0.5, 0.7), (0.5, 0.7), (0.01, 0.02), mode="rug", prob=0.5),
    ),
    "bedroom": (
        _Item("bed", (0.9, 1.8), (1.95, 2.1), (0.45, 0.6), extra="nightstands"),
        _Item("cabinet", (1.0, 2.0), (0.55, 0.65), (1.9, 2.2)),
        _Item("table", (1.0, 1.4), (0.5, 0.7), (0.72, 0.76), prob=0.3),
        _Item("shelf", (0.6, 1.2), (0.3, 0.4), (1.2, 2.0), prob=0.3),
        _Item("rug", (0.3, 0.5), (0.3, 0.5), (0.01, 0.02), mode="rug", prob=0.5),
    ),
    "bathroom": (
        _Item("bathtub", (1.5, 1.75), (0.7, 0.8), (0.5, 0.6), prob=0.8),
        _Item("counter", (0.6, 1.2), (0.45, 0.55), (0.8, 0.9)),
        _Item("bathtub", (0.38, 0.42), (0.6, 0.7), (0.4, 0.45), prob=0.8),  # a toilet
        _Item("cabinet", (0.4, 0.6), (0.25, 0.3), (1.6, 1.9), prob=0.3),
    ),
    "office": (
        _Item("table", (1.2, 1.8), (0.6, 0.8), (0.72, 0.76)),
        _Item("shelf", (0.8, 1.6), (0.3, 0.4), (1.6, 2.0), prob=0.7),
        _Item("cabinet", (0.5, 1.0), (0.5, 0.6), (0.7, 1.3), prob=0.5),
        _Item("table", (1.2, 1.8), (0.6, 0.8), (0.72, 0.76), prob=0.5),
        _Item("table", (1.6, 3.2), (1.2, 1.6), (0.72, 0.76), mode="center", prob=0.5),
        _Item("table", (1.6, 3.2), (1.2, 1.6), (0.72, 0.76), mode="center", prob=0.4),
    ),
    "meeting": (
        _Item("table", (1.8, 3.6), (0.9, 1.4), (0.72, 0.76), mode="center"),
        _Item("cabinet", (1.0, 2.0), (0.4, 0.5), (0.8, 1.0), prob=0.6),
        _Item("shelf", (0.8, 1.6), (0.3, 0.4), (1.6, 2.0), prob=0.3),
    ),
    "lobby": (
        _Item("counter", (1.6, 3.0), (0.6, 0.8), (1.0, 1.1)),
        _Item("sofa", (1.8, 2.4), (0.8, 0.9), (0.8, 0.9), prob=0.8),
        _Item("table", (0.6, 1.0), (0.6, 1.0), (0.4, 0.5), mode="center", prob=0.6),
        _Item("shelf", (0.8, 1.6), (0.3, 0.4), (1.6, 2.0), prob=0.4),
        _Item("rug", (0.4, 0.6), (0.4, 0.6), (0.01, 0.02), mode="rug", prob=0.4),
    ),
    "hallway": (
        _Item("cabinet", (0.8, 1.4), (0.3, 0.4), (0.8, 1.0), prob=0.5),
        _Item("rug", (0.5, 0.8), (0.8, 0.9), (0.01, 0.02), mode="rug", prob=0.5),
    ),
}


def _overlaps(r: Rect, others: list[Rect], gap: float = 0.03) -> bool:
    return any(r[0] < o[2] + gap and o[0] < r[2] + gap and r[1] < o[3] + gap and o[1] < r[3] + gap
               for o in others)


def _inside(r: Rect, box: Rect) -> bool:
    return r[0] >= box[0] - 1e-9 and r[1] >= box[1] - 1e-9 and r[2] <= box[2] + 1e-9 and \
        r[3] <= box[3] + 1e-9


def _r3(x: float) -> float:
    return round(float(x), 3)


class _Furnisher:
    """Places furniture boxes in rooms: inside the room, off doorways and other furniture,
    tall things off windows, and only where the lattice stays connected."""

    def __init__(self, rng: np.random.Generator, plans: list[_Plan], lattice: _Lattice, h: float,
                 grid: np.ndarray) -> None:
        self.rng, self.plans, self.lattice, self.h, self.grid = rng, plans, lattice, h, grid
        self.occupied: list[list[Rect]] = [[] for _ in plans]  # obstacles per room
        self.reserved: list[list[Rect]] = [[] for _ in plans]  # keep clear (doorway fronts)
        self.windows: list[list[tuple[Rect, float]]] = [[] for _ in plans]  # (zone, sill)
        self.rugs: list[list[Rect]] = [[] for _ in plans]
        self.boxes: list[Box] = []

    @staticmethod
    def inner(rect: Rect) -> Rect:
        return rect[0] + _HALF, rect[1] + _HALF, rect[2] - _HALF, rect[3] - _HALF

    def room_of(self, r: Rect) -> int:
        cx, cy = (r[0] + r[2]) / 2, (r[1] + r[3]) / 2
        for i, p in enumerate(self.plans):
            for x0, y0, x1, y1 in p.rects:
                if x0 <= cx <= x1 and y0 <= cy <= y1:
                    return i
        return -1

    def add(self, room: int, label: str, lo: tuple, hi: tuple, check: bool = True) -> bool:
        lo = tuple(_r3(v) for v in lo)
        hi = tuple(_r3(v) for v in hi)
        rect = (lo[0], lo[1], hi[0], hi[1])
        if label != "rug" and _is_obstacle(lo, hi):
            if check and not self.lattice.try_add(np.array([rect])):
                return False
            self.occupied[room].append(rect)
        self.boxes.append(Box(label, lo, hi))  # type: ignore[arg-type]
        return True

    def fits(self, room: int, rect: Rect, top: float, inner: Rect) -> bool:
        if not _inside(rect, inner) or _overlaps(rect, self.occupied[room]):
            return False
        if _overlaps(rect, self.reserved[room], gap=0.0):
            return False
        return not any(top > sill - 0.05 and _overlaps(rect, [zone], gap=0.0)
                       for zone, sill in self.windows[room])

    def wall_rect(self, inner: Rect, side: int, length: float, depth: float, corner: bool
                  ) -> Rect | None:
        """A rect of ``length`` x ``depth`` with its back to side 0 (-y), 1 (+y), 2 (-x), 3 (+x)."""
        x0, y0, x1, y1 = inner
        g = 0.02
        a, b = (x0, x1) if side < 2 else (y0, y1)
        if b - a - 2 * g < length:
            return None
        if corner:
            p = a + g if self.rng.random() < 0.5 else b - g - length
        else:
            p = self.rng.uniform(a + g, b - g - length)
        if side == 0:
            return p, y0 + g, p + length, y0 + g + depth
        if side == 1:
            return p, y1 - g - depth, p + length, y1 - g
        if side == 2:
            return x0 + g, p, x0 + g + depth, p + length
        return x1 - g - depth, p, x1 - g, p + length

    def backed(self, room: int, rect: Rect, side: int) -> bool:
        """Whether a wall of ``room`` stands behind the whole back of ``rect`` (a hallway's
        rectangles have open sides where they join)."""
        ny, nx = self.grid.shape
        if side < 2:
            y = rect[1] - _HALF - GRID / 2 if side == 0 else rect[3] + _HALF + GRID / 2
            rows = [math.floor(y / GRID)]
            cols = range(math.floor(rect[0] / GRID), math.ceil(rect[2] / GRID))
        else:
            x = rect[0] - _HALF - GRID / 2 if side == 2 else rect[2] + _HALF + GRID / 2
            cols = [math.floor(x / GRID)]
            rows = range(math.floor(rect[1] / GRID), math.ceil(rect[3] / GRID))
        for r in rows:
            for c in cols:
                if 0 <= r < ny and 0 <= c < nx and self.grid[r, c] == room:
                    return False
        return True

    def place(self, room: int, item: _Item) -> Rect | None:
        rng = self.rng
        rect0 = max(self.plans[room].rects, key=_area)
        inner = self.inner(rect0)
        iw, idp = inner[2] - inner[0], inner[3] - inner[1]
        height = rng.uniform(*item.height)
        if item.mode == "rug":
            if self.plans[room].kind == "hallway":
                long_x = iw >= idp
                ln = (iw if long_x else idp) * rng.uniform(*item.depth)
                wd = rng.uniform(*item.along)
                sx, sy = (ln, wd) if long_x else (wd, ln)
            else:
                sx, sy = iw * rng.uniform(*item.along), idp * rng.uniform(*item.depth)
            cx = (inner[0] + inner[2]) / 2 + rng.uniform(-0.1, 0.1) * iw
            cy = (inner[1] + inner[3]) / 2 + rng.uniform(-0.1, 0.1) * idp
            r = (cx - sx / 2, cy - sy / 2, cx + sx / 2, cy + sy / 2)
            if not _inside(r, inner) or _overlaps(r, self.rugs[room], 0.0):
                return None
            self.rugs[room].append(r)
            self.add(room, "rug", (r[0], r[1], 0.0), (r[2], r[3], height))
            return r
        for _ in range(16 if item.extra else 8):
            length, depth = rng.uniform(*item.along), rng.uniform(*item.depth)
            if item.mode == "center":
                if rng.random() < 0.5:
                    length, depth = depth, length
                m = 0.75
                if iw - 2 * m < length or idp - 2 * m < depth:
                    continue
                x = rng.uniform(inner[0] + m, inner[2] - m - length)
                y = rng.uniform(inner[1] + m, inner[3] - m - depth)
                r = (x, y, x + length, y + depth)
                side = -1
            else:
                side = int(rng.integers(4))
                if side < 2 and idp < depth + 0.6 or side >= 2 and iw < depth + 0.6:
                    continue
                r = self.wall_rect(inner, side, length, depth, corner=rng.random() < 0.5)
                if r is None or not self.backed(room, r, side):
                    continue
            r = tuple(_r3(v) for v in r)
            if not self.fits(room, r, height, inner):
                continue
            if not self.add(room, item.label, (r[0], r[1], 0.0), (r[2], r[3], height)):
                continue
            self.companion(room, item, r, side, inner)
            return r
        return None

    def companion(self, room: int, item: _Item, r: Rect, side: int, inner: Rect) -> None:
        rng = self.rng
        if item.extra == "upper_cabinets" and rng.random() < 0.7:
            top = min(2.2, self.h - 0.1)
            shrink = [r[0], r[1], r[2], r[3]]
            # only the part against the wall: 0.35 m deep
            if side == 0:
                shrink[3] = r[1] + 0.35
            elif side == 1:
                shrink[1] = r[3] - 0.35
            elif side == 2:
                shrink[2] = r[0] + 0.35
            else:
                shrink[0] = r[2] - 0.35
            self.add(room, "cabinet", (shrink[0], shrink[1], 1.45), (shrink[2], shrink[3], top),
                     check=False)  # within the counter's footprint
        elif item.extra == "nightstands" and side >= 0:
            for end in (0, 1):
                if rng.random() > 0.7:
                    continue
                s, dp = 0.45, 0.4
                if side < 2:
                    x = r[0] - 0.03 - s if end == 0 else r[2] + 0.03
                    y = r[1] if side == 0 else r[3] - dp
                    cand = (x, y, x + s, y + dp)
                else:
                    y = r[1] - 0.03 - s if end == 0 else r[3] + 0.03
                    x = r[0] if side == 2 else r[2] - dp
                    cand = (x, y, x + dp, y + s)
                cand = tuple(_r3(v) for v in cand)
                if self.fits(room, cand, 0.55, inner):
                    self.add(room, "cabinet", (cand[0], cand[1], 0.0), (cand[2], cand[3], 0.55))
        elif item.extra == "coffee_table" and side >= 0 and rng.random() < 0.8:
            gap, dp = 0.45, rng.uniform(0.5, 0.7)
            ln = min(rng.uniform(0.9, 1.3), (r[2] - r[0]) if side < 2 else (r[3] - r[1]))
            cx, cy = (r[0] + r[2]) / 2, (r[1] + r[3]) / 2
            if side == 0:
                cand = (cx - ln / 2, r[3] + gap, cx + ln / 2, r[3] + gap + dp)
            elif side == 1:
                cand = (cx - ln / 2, r[1] - gap - dp, cx + ln / 2, r[1] - gap)
            elif side == 2:
                cand = (r[2] + gap, cy - ln / 2, r[2] + gap + dp, cy + ln / 2)
            else:
                cand = (r[0] - gap - dp, cy - ln / 2, r[0] - gap, cy + ln / 2)
            cand = tuple(_r3(v) for v in cand)
            if self.fits(room, cand, 0.45, inner) and self.add(
                    room, "table", (cand[0], cand[1], 0.0), (cand[2], cand[3], 0.45)):
                if not self.rugs[room] and rng.random() < 0.7:
                    pad = 0.5
                    rug = (cand[0] - pad, cand[1] - pad, cand[2] + pad, cand[3] + pad)
                    rug = (max(rug[0], inner[0]), max(rug[1], inner[1]), min(rug[2], inner[2]),
                           min(rug[3], inner[3]))
                    self.rugs[room].append(rug)
                    self.add(room, "rug", (rug[0], rug[1], 0.0), (rug[2], rug[3], 0.015))

    def furnish(self) -> None:
        kitchen = any(p.kind == "kitchen" for p in self.plans)
        for i, p in enumerate(self.plans):
            items = _FURNITURE.get(p.kind, ())
            if p.kind == "living" and not kitchen:  # a small flat: the kitchen is a counter
                items = (_FURNITURE["kitchen"][0], *items)
            for item in items:
                if self.rng.random() < item.prob:
                    self.place(i, item)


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

    for _ in range(_ATTEMPTS):
        try:
            plans, template, w, d = _layout(rng, kind, lo, hi)
            w, d = _transform(plans, w, d, *(bool(b) for b in rng.random(3) < 0.5))
            grid = _label_grid(plans, w, d)
            runs = _runs(grid)
            gaps = _connect(rng, plans, runs, h, kind)
            pieces = _wall_pieces(runs, gaps, h)
            lattice = _Lattice(grid, len(plans))
            walls = np.array([(lo3[0], lo3[1], hi3[0], hi3[1]) for _, lo3, hi3, solid in pieces
                              if solid])
            pm, em = lattice.blocked(walls)
            lattice.free &= ~pm
            lattice.efree &= ~em
            if not lattice.ok(lattice.free, lattice.efree):
                raise _Infeasible
            break
        except _Infeasible:
            continue
    else:
        raise RuntimeError(f"seed {seed}: no valid {kind} layout with floor area in [{lo}, {hi}] "
                           f"m^2 after {_ATTEMPTS} draws; try another seed or a wider range")

    per_label, floor_of, wall_of = _draw_materials(rng, plans, kind)  # also keeps rng's stream
    ceiling_of = [per_label["ceiling"]] * len(plans)
    character = ["scene"] * len(plans)
    if room_acoustics:
        character, floor_of, wall_of, ceiling_of = _draw_room_acoustics(seed, plans)
    b = _Builder()
    for i, p in enumerate(plans):
        for r in p.rects:
            b.quad(r, 0.0, "floor", floor_of[i], up=True)
            b.quad(r, h, "ceiling", ceiling_of[i], up=False)
    for k, lo3, hi3, _solid in pieces:
        run = runs[k]
        low = wall_of[run.low] if run.low >= 0 else wall_of[run.high]
        high = wall_of[run.high] if run.high >= 0 else wall_of[run.low]
        sides = {5: low, 3: high} if run.axis == 0 else {2: low, 4: high}
        b.box(lo3, hi3, "wall", low, sides)

    furn = _Furnisher(rng, plans, lattice, h, grid)
    lattice.need = (np.bincount(lattice.room[lattice.free], minlength=len(plans)) * 0.3
                    ).astype(np.int64)
    meta_doors, meta_windows = [], []
    for g in gaps:
        run = runs[g.run]
        mid = (g.a + g.b) / 2
        rooms = (run.low, run.high)
        centre = (run.q, mid) if run.axis == 0 else (mid, run.q)
        meta_doors.append({"rooms": list(rooms), "kind": g.kind, "normal": "xy"[run.axis],
                           "center": [centre[0], centre[1]], "width": round(g.b - g.a, 3),
                           "height": round(g.top, 3)})
        for side, room in ((-1, run.low), (1, run.high)):
            zone = _run_box(run, g.a - 0.1, g.b + 0.1, 0, 0, *sorted((0.0, side * 1.0)))
            furn.reserved[room].append((zone[0][0], zone[0][1], zone[1][0], zone[1][1]))
    _openings(rng, plans, runs, gaps, furn, h, kind, meta_windows)
    furn.furnish()
    for box in furn.boxes:
        b.box(box.lo, box.hi, box.label, per_label[box.label])

    total = float(sum(p.area for p in plans))
    meta = {
        "generator_version": GENERATOR_VERSION, "layout": template, "num_rooms": len(plans),
        "floor_area": total, "footprint": [w, d], "area_range": [lo, hi],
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


def _openings(rng: np.random.Generator, plans: list[_Plan], runs: list[_Run], gaps: list[_Gap],
              furn: _Furnisher, h: float, scene_kind: str, meta: list[dict]) -> None:
    """The entrance door, windows with curtains on outer walls, and open interior door leaves."""
    # the entrance: a closed door leaf flush on an outer wall of the hub or the public block
    hub = next(i for i, p in enumerate(plans) if p.role == "hub")
    outer = [k for k, r in enumerate(runs) if (r.low < 0) != (r.high < 0)]
    entry_rooms = [hub] + [i for i, p in enumerate(plans) if p.role == "public"]
    entry = None
    for room in entry_rooms:
        cands = [k for k in outer if room in (runs[k].low, runs[k].high) and runs[k].length >= 1.6]
        if cands:
            entry = cands[int(rng.integers(len(cands)))]
            break
    used: dict[int, list[tuple[float, float]]] = {}
    if entry is not None:
        run = runs[entry]
        room = run.high if run.low < 0 else run.low
        s = 1.0 if run.high == room else -1.0
        width = round(rng.uniform(0.9, 1.0), 2)
        c = rng.uniform(run.t0 + 0.3 + width / 2, run.t1 - 0.3 - width / 2)
        lo3, hi3 = _run_box(run, c - width / 2, c + width / 2, 0.0, DOOR_HEIGHT,
                            *sorted((s * (_HALF - 0.01), s * (_HALF + 0.04))))
        furn.add(room, "door", lo3, hi3, check=False)  # flush: no obstacle to the lattice
        used[entry] = [(c - width / 2 - 0.2, c + width / 2 + 0.2)]
        zone = _run_box(run, c - width / 2 - 0.1, c + width / 2 + 0.1, 0, 0,
                        *sorted((0.0, s * 1.0)))
        furn.reserved[room].append((zone[0][0], zone[0][1], zone[1][0], zone[1][1]))

    office = scene_kind == "office"
    for k in outer:
        run = runs[k]
        room = run.high if run.low < 0 else run.low
        kind = plans[room].kind
        s = 1.0 if run.high == room else -1.0
        if run.length < 1.5:
            continue
        p_win = {"bathroom": 0.5, "hallway": 0.3}.get(kind, 0.9)
        if rng.random() > p_win:
            continue
        if kind == "bathroom":
            ww, sill = (0.5, 0.8), rng.uniform(1.3, 1.5)
        elif office:
            ww, sill = (1.2, 3.0), rng.uniform(0.7, 0.9)
        else:
            ww, sill = (0.8, 2.0), rng.uniform(0.8, 1.0)
        head = min(2.2, h - 0.25)
        usable = (run.t0 + 0.35, run.t1 - 0.35)
        count = 1 if usable[1] - usable[0] < 4.5 else int(rng.integers(1, 3 + office))
        seg = (usable[1] - usable[0]) / count
        for n in range(count):
            a0 = usable[0] + n * seg
            width = min(rng.uniform(*ww), seg - 0.4)
            if width < 0.5:
                continue
            c = a0 + 0.2 + width / 2 + rng.uniform(0.0, max(0.0, seg - 0.4 - width))
            a, bb = c - width / 2, c + width / 2
            if any(a < u1 and u0 < bb for u0, u1 in used.get(k, [])):
                continue
            used.setdefault(k, []).append((a, bb))
            lo3, hi3 = _run_box(run, a, bb, sill, head, *sorted((s * (_HALF - 0.01),
                                                                s * (_HALF + 0.02))))
            furn.add(room, "window", lo3, hi3, check=False)
            zone = _run_box(run, a - 0.05, bb + 0.05, 0, 0, *sorted((0.0, s * 1.0)))
            furn.windows[room].append(((zone[0][0], zone[0][1], zone[1][0], zone[1][1]), sill))
            centre = (run.q, c) if run.axis == 0 else (c, run.q)
            meta.append({"room": room, "center": [_r3(centre[0]), _r3(centre[1])],
                         "width": _r3(width), "sill": _r3(sill), "head": _r3(head),
                         "normal": "xy"[run.axis]})
            p_curtain = 0.25 if office else {"bathroom": 0.0, "kitchen": 0.3}.get(kind, 0.7)
            if rng.random() < p_curtain:
                pw = rng.uniform(0.3, 0.5)
                top = min(head + 0.15, h - 0.03)
                for a1, b1 in ((a - pw + 0.1, a + 0.1), (bb - 0.1, bb + pw - 0.1)):
                    a1, b1 = max(a1, run.t0 + _HALF + 0.01), min(b1, run.t1 - _HALF - 0.01)
                    if b1 - a1 < 0.15:
                        continue
                    lo3, hi3 = _run_box(run, a1, b1, 0.03, top,
                                        *sorted((s * (_HALF + 0.03), s * (_HALF + 0.07))))
                    rect = (lo3[0], lo3[1], hi3[0], hi3[1])
                    if not _overlaps(rect, furn.occupied[room] + furn.reserved[room], 0.0):
                        furn.add(room, "curtain", lo3, hi3)

    # interior doors stand open, flat against the wall beside the doorway
    for g in gaps:
        if g.kind != "door" or rng.random() > 0.65:
            continue
        run = runs[g.run]
        side = 1.0 if rng.random() < 0.5 else -1.0
        room = run.high if side > 0 else run.low
        leaf = g.b - g.a
        a1, b1 = (g.b + 0.02, g.b + 0.02 + leaf) if rng.random() < 0.5 else \
            (g.a - 0.02 - leaf, g.a - 0.02)
        if a1 < run.t0 + _HALF + 0.01 or b1 > run.t1 - _HALF - 0.01:
            continue
        lo3, hi3 = _run_box(run, a1, b1, 0.01, DOOR_HEIGHT - 0.03,
                            *sorted((side * (_HALF + 0.005), side * (_HALF + 0.045))))
        rect = (lo3[0], lo3[1], hi3[0], hi3[1])
        if not _overlaps(rect, furn.occupied[room], 0.0):
            furn.add(room, "door", lo3, hi3)
