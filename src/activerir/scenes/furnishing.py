"""Furniture for the rooms of a procedural scene: boxes placed against walls or in the middle,
off doorways, windows and each other, and only where the agent's lattice stays connected.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from activerir.scenes.layout import (
    GRID,
    HALF_WALL,
    Lattice,
    Plan,
    Rect,
    RectLike,
    area_of,
    inside,
    overlaps,
    r3,
)
from activerir.scenes.scene import Box

_BODY = (0.1, 1.85)  # a box counts as an obstacle if it overlaps this height band


def is_obstacle(lo: tuple, hi: tuple) -> bool:
    return lo[2] < _BODY[1] and hi[2] > _BODY[0]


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


class Furnisher:
    """Places furniture boxes in rooms: inside the room, off doorways and other furniture,
    tall things off windows, and only where the lattice stays connected."""

    def __init__(self, rng: np.random.Generator, plans: list[Plan], lattice: Lattice, h: float,
                 grid: np.ndarray) -> None:
        self.rng, self.plans, self.lattice, self.h, self.grid = rng, plans, lattice, h, grid
        self.occupied: list[list[RectLike]] = [[] for _ in plans]  # obstacles per room
        self.reserved: list[list[RectLike]] = [[] for _ in plans]  # keep clear (doorway fronts)
        self.windows: list[list[tuple[RectLike, float]]] = [[] for _ in plans]  # (zone, sill)
        self.rugs: list[list[RectLike]] = [[] for _ in plans]
        self.boxes: list[Box] = []

    @staticmethod
    def inner(rect: RectLike) -> RectLike:
        return rect[0] + HALF_WALL, rect[1] + HALF_WALL, rect[2] - HALF_WALL, rect[3] - HALF_WALL

    def room_of(self, r: RectLike) -> int:
        cx, cy = (r[0] + r[2]) / 2, (r[1] + r[3]) / 2
        for i, p in enumerate(self.plans):
            for x0, y0, x1, y1 in p.rects:
                if x0 <= cx <= x1 and y0 <= cy <= y1:
                    return i
        return -1

    def add(self, room: int, label: str, lo: tuple, hi: tuple, check: bool = True) -> bool:
        lo = tuple(r3(v) for v in lo)
        hi = tuple(r3(v) for v in hi)
        rect = Rect.of_box(lo, hi)
        if label != "rug" and is_obstacle(lo, hi):
            if check and not self.lattice.try_add(np.array([rect])):
                return False
            self.occupied[room].append(rect)
        self.boxes.append(Box(label, lo, hi))  # type: ignore[arg-type]
        return True

    def fits(self, room: int, rect: RectLike, top: float, inner: RectLike) -> bool:
        if not inside(rect, inner) or overlaps(rect, self.occupied[room]):
            return False
        if overlaps(rect, self.reserved[room], gap=0.0):
            return False
        return not any(top > sill - 0.05 and overlaps(rect, [zone], gap=0.0)
                       for zone, sill in self.windows[room])

    def wall_rect(self, inner: RectLike, side: int, length: float, depth: float, corner: bool
                  ) -> RectLike | None:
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

    def backed(self, room: int, rect: RectLike, side: int) -> bool:
        """Whether a wall of ``room`` stands behind the whole back of ``rect`` (a hallway's
        rectangles have open sides where they join)."""
        ny, nx = self.grid.shape
        if side < 2:
            y = rect[1] - HALF_WALL - GRID / 2 if side == 0 else rect[3] + HALF_WALL + GRID / 2
            rows = [math.floor(y / GRID)]
            cols = range(math.floor(rect[0] / GRID), math.ceil(rect[2] / GRID))
        else:
            x = rect[0] - HALF_WALL - GRID / 2 if side == 2 else rect[2] + HALF_WALL + GRID / 2
            cols = [math.floor(x / GRID)]
            rows = range(math.floor(rect[1] / GRID), math.ceil(rect[3] / GRID))
        for r in rows:
            for c in cols:
                if 0 <= r < ny and 0 <= c < nx and self.grid[r, c] == room:
                    return False
        return True

    def place(self, room: int, item: _Item) -> RectLike | None:
        rng = self.rng
        rect0 = max(self.plans[room].rects, key=area_of)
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
            if not inside(r, inner) or overlaps(r, self.rugs[room], 0.0):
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
            r = tuple(r3(v) for v in r)
            if not self.fits(room, r, height, inner):
                continue
            if not self.add(room, item.label, (r[0], r[1], 0.0), (r[2], r[3], height)):
                continue
            self.companion(room, item, r, side, inner)
            return r
        return None

    def companion(self, room: int, item: _Item, r: RectLike, side: int, inner: RectLike
                  ) -> None:
        """What goes with ``item``, placed at ``r`` against wall ``side`` (-1: in the middle)."""
        if item.extra == "upper_cabinets":
            if self.rng.random() < 0.7:
                self._upper_cabinets(room, r, side)
        elif item.extra == "nightstands" and side >= 0:
            self._nightstands(room, r, side, inner)
        elif item.extra == "coffee_table" and side >= 0 and self.rng.random() < 0.8:
            self._coffee_table(room, r, side, inner)

    def _upper_cabinets(self, room: int, r: RectLike, side: int) -> None:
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

    def _nightstands(self, room: int, r: RectLike, side: int, inner: RectLike) -> None:
        for end in (0, 1):
            if self.rng.random() > 0.7:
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
            cand = tuple(r3(v) for v in cand)
            if self.fits(room, cand, 0.55, inner):
                self.add(room, "cabinet", (cand[0], cand[1], 0.0), (cand[2], cand[3], 0.55))

    def _coffee_table(self, room: int, r: RectLike, side: int, inner: RectLike) -> None:
        """A table in front of a sofa, and a rug under it if the room has none."""
        rng = self.rng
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
        cand = tuple(r3(v) for v in cand)
        if not (self.fits(room, cand, 0.45, inner) and self.add(
                room, "table", (cand[0], cand[1], 0.0), (cand[2], cand[3], 0.45))):
            return
        if not self.rugs[room] and rng.random() < 0.7:
            pad = 0.5
            rug = (max(cand[0] - pad, inner[0]), max(cand[1] - pad, inner[1]),
                   min(cand[2] + pad, inner[2]), min(cand[3] + pad, inner[3]))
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
