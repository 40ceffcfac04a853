"""The floor plan of a procedural scene: rooms as rectangles on a 0.5 m grid, and the lattice.

A footprint is drawn for the floor area asked for, then a template (open plan, straight,
L-shaped or winding hallway) places the hub and the public block, and the strips left along the
hub are sliced into rooms, deep ones split front and back, and named. ``Lattice`` is the 1 m
navigation lattice the whole scene is checked on (see ``activerir.scenes.generator``).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components

MAX_ROOMS = 12
WALL_THICKNESS = 0.1
GRID = 0.5  # layout resolution (m)
NAV_CLEARANCE = 0.25  # agent radius 0.2 m plus a margin for the mesh-based navigation grid
NAV_OFFSET = 0.5  # lattice points are (i + NAV_OFFSET, j + NAV_OFFSET) metres
HALF_WALL = WALL_THICKNESS / 2

_MIN_ROOM = 2.0  # narrowest room side (m)
_MIN_DEPTH = 2.5  # shallowest strip of rooms (m)


class Rect(NamedTuple):
    """An axis-aligned rectangle on the floor (metres); a tuple, so it indexes as before."""

    xmin: float
    ymin: float
    xmax: float
    ymax: float

    @classmethod
    def of_box(cls, lo: Sequence[float], hi: Sequence[float]) -> Rect:
        """The footprint of the box ``lo..hi`` (x, y, z corners)."""
        return cls(lo[0], lo[1], hi[0], hi[1])


RectLike = tuple[float, float, float, float]  # xmin, ymin, xmax, ymax, a Rect or a plain tuple


class Infeasible(Exception):
    """This draw of the layout does not work out; the caller draws again."""


def pick(rng: np.random.Generator, lo: float, hi: float) -> float:
    """A multiple of GRID drawn uniformly from [lo, hi]."""
    a, b = math.ceil(lo / GRID - 1e-9), math.floor(hi / GRID + 1e-9)
    if b < a:
        raise Infeasible
    return float(rng.integers(a, b + 1)) * GRID


def choice(rng: np.random.Generator, options: tuple[str, ...] | list[str]) -> str:
    """One of ``options``, drawn uniformly."""
    return options[int(rng.integers(len(options)))]


def r3(x: float) -> float:
    """``x`` rounded to the millimetre, as every coordinate of a placed box is."""
    return round(float(x), 3)


def area_of(r: RectLike) -> float:
    return (r[2] - r[0]) * (r[3] - r[1])


def overlaps(r: RectLike, others: Sequence[RectLike], gap: float = 0.03) -> bool:
    """Whether ``r`` comes closer than ``gap`` to any of ``others``."""
    return any(r[0] < o[2] + gap and o[0] < r[2] + gap and r[1] < o[3] + gap and o[1] < r[3] + gap
               for o in others)


def inside(r: RectLike, box: RectLike) -> bool:
    """Whether ``r`` lies within ``box``."""
    return r[0] >= box[0] - 1e-9 and r[1] >= box[1] - 1e-9 and r[2] <= box[2] + 1e-9 and \
        r[3] <= box[3] + 1e-9


# ----------------------------------------------------------------------------- layout
@dataclass
class Plan:
    """A room of the layout being drawn."""

    kind: str
    rects: list[RectLike]
    role: str  # "hub", "public" or "strip"

    @property
    def area(self) -> float:
        return sum(area_of(r) for r in self.rects)


@dataclass(frozen=True)
class _Region:
    """A strip of rooms along the hub, sliced side by side along axis ``along``."""

    rect: RectLike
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
                  y0: float, y1: float) -> tuple[list[Plan], list[_Region]]:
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
        raise Infeasible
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
        k = pick(rng, lo, min(hi, room))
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
    return [Plan(kind, [(0.0, a, xl, b)], "public") for kind, a, b in stack], regions


def _template(rng: np.random.Generator, name: str, w: float, d: float, n: int,
              scene_kind: str, notch: float) -> tuple[list[Plan], list[_Region]]:
    """Hub and public rooms of one layout template, and the regions left for strip rooms."""
    if name == "open":
        hub_kind = "office" if scene_kind == "office" else "living"
        if d >= 8.0 and n >= 5 and rng.random() < 0.5:
            yb = pick(rng, _MIN_DEPTH, d - 5.5)
            yt = pick(rng, yb + 3.0, min(d - _MIN_DEPTH, yb + 6.0))
            hub = Plan(hub_kind, [(0.0, yb, w, yt)], "hub")
            return [hub], [_Region((0.0, 0.0, w, yb), 0, False), _Region((0.0, yt, w, d), 0, True)]
        yl = pick(rng, max(_MIN_DEPTH, min(0.45 * d, d - _MIN_DEPTH)), min(d - _MIN_DEPTH, 6.5))
        if d - yl > 7.0:
            raise Infeasible
        return [Plan(hub_kind, [(0.0, 0.0, w, yl)], "hub")], [_Region((0.0, yl, w, d), 0, True)]

    c = 2.0 if scene_kind == "office" and rng.random() < 0.4 else 1.5
    lo_xl, hi_xl = (3.0, 5.0) if scene_kind == "office" else (3.5, 6.0)
    xl = pick(rng, lo_xl, min(hi_xl, max(lo_xl, 0.4 * w)))
    deep = 8.0 if scene_kind == "office" else 6.5  # deeper strips are split front/back later
    if name == "straight":
        if d < c + _MIN_DEPTH or w - xl < 2 * _MIN_ROOM:
            raise Infeasible
        if d - c >= 2 * _MIN_DEPTH and rng.random() < 0.8:
            yc = pick(rng, max(_MIN_DEPTH, d - c - 2 * deep), min(d - c - _MIN_DEPTH, 2 * deep))
        else:
            yc = 0.0
        # an L-shaped footprint: the top strip stops short of the far end
        top_end = w
        if notch > 0:
            cut = min(round(notch / (d - yc - c) / GRID) * GRID, w - xl - 2 * _MIN_ROOM)
            if cut >= _MIN_ROOM:
                top_end = w - cut
        hub = Plan("hallway", [(xl, yc, w, yc + c)], "hub")
        public, regions = _public_block(rng, xl, d, scene_kind, n, yc, yc + c)
        regions.append(_Region((xl, yc + c, top_end, d), 0, True))
        if yc > 0:
            regions.append(_Region((xl, 0.0, w, yc), 0, False))
        return [hub, *public], regions
    if name == "l_shaped":
        if w - xl < _MIN_ROOM + c + _MIN_DEPTH or d < 2 * _MIN_DEPTH + c:
            raise Infeasible
        # the leg goes down from the hallway's far end; the rooms right of it run up past the
        # corner, so the top strip is kept shallow and the right strip narrow
        xv = pick(rng, max(xl + _MIN_ROOM, w - c - 5.5), w - c - _MIN_DEPTH)
        yc = pick(rng, max(_MIN_DEPTH, d - c - 4.5), d - c - _MIN_DEPTH)
        hub = Plan("hallway", [(xl, yc, xv + c, yc + c), (xv, 0.0, xv + c, yc)], "hub")
        public, regions = _public_block(rng, xl, d, scene_kind, n, yc, yc + c)
        inside = (xl, 0.0, xv, yc)
        regions += [_Region((xl, yc + c, xv + c, d), 0, True),
                    _Region(inside, 0, False) if xv - xl >= yc else _Region(inside, 1, False),
                    _Region((xv + c, 0.0, w, d), 1, True, slice_end=yc + c)]
        return [hub, *public], regions
    if name == "winding":
        if w - xl < _MIN_ROOM + c + _MIN_DEPTH or d < 2 * _MIN_DEPTH + c + 1.0:
            raise Infeasible
        y2 = 0.0
        if d >= 2 * _MIN_DEPTH + 2 * c + 1.0 + _MIN_DEPTH and rng.random() < 0.5:
            y2 = pick(rng, _MIN_DEPTH, d - 2 * c - 1.0 - 2 * _MIN_DEPTH)
        y1 = pick(rng, max(_MIN_DEPTH, y2 + c + 1.0), d - c - _MIN_DEPTH)
        xv = pick(rng, xl + _MIN_ROOM, w - c - _MIN_DEPTH)
        hub = Plan("hallway", [(xl, y1, xv + c, y1 + c), (xv, y2 + c, xv + c, y1),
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


def _slice(rng: np.random.Generator, region: _Region, k: int) -> list[RectLike]:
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


def _split_deep(rng: np.random.Generator, rect: RectLike, region: _Region, max_depth: float
                ) -> list[RectLike]:
    """A room deeper than ``max_depth`` becomes a front room (on the hub) and a back room."""
    ax = 1 - region.along
    lo, hi = rect[ax], rect[ax + 2]
    if hi - lo <= max_depth or rect[region.along + 2] - rect[region.along] < _MIN_ROOM:
        return [rect]
    front = pick(rng, _MIN_DEPTH + 0.5, hi - lo - _MIN_DEPTH)
    cut = lo + front if region.hub_low else hi - front
    a, b = list(rect), list(rect)
    a[ax + 2], b[ax] = cut, cut
    near, far = (tuple(a), tuple(b)) if region.hub_low else (tuple(b), tuple(a))
    return [near, far]  # type: ignore[list-item]


def _assign_kinds(plans: list[Plan], scene_kind: str) -> None:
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


def draw_layout(rng: np.random.Generator, scene_kind: str, lo: float, hi: float
            ) -> tuple[list[Plan], str, float, float]:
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
        plans += [Plan("room", [p], "strip") for p in parts]
    if len(plans) > MAX_ROOMS or len(plans) < 3:
        raise Infeasible
    total = sum(p.area for p in plans)
    if not lo - 1e-6 <= total <= hi + 1e-6:
        raise Infeasible
    _assign_kinds(plans, scene_kind)
    return plans, name, w, d


def transform(plans: list[Plan], w: float, d: float, swap: bool, flip_x: bool, flip_y: bool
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


def label_grid(plans: list[Plan], w: float, d: float) -> np.ndarray:
    grid = np.full((round(d / GRID), round(w / GRID)), -1, dtype=np.int64)
    for i, p in enumerate(plans):
        for x0, y0, x1, y1 in p.rects:
            grid[round(y0 / GRID):round(y1 / GRID), round(x0 / GRID):round(x1 / GRID)] = i
    return grid



# ----------------------------------------------------------------------------- navigation check
class Lattice:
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
