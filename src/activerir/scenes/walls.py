"""Walls between the rooms of a layout, the doorways and openings cut into them, and what stands in
the openings: the entrance door, windows with curtains, and open interior door leaves.

A wall run is a maximal straight line between two labels of the layout grid (``wall_runs``);
doorways connect every room to the hub (``connect_rooms``) and are cut out of the runs'
0.1 m boxes (``wall_pieces``), leaving lintels over doors.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from activerir.scenes.layout import (
    GRID,
    HALF_WALL,
    NAV_OFFSET,
    Infeasible,
    Plan,
    Rect,
    overlaps,
    r3,
)

if TYPE_CHECKING:
    from activerir.scenes.furnishing import Furnisher

DOOR_WIDTH: tuple[float, float] = (0.9, 1.4)
DOOR_HEIGHT = 2.1

Corner = tuple[float, float, float]
WallPiece = tuple[int, Corner, Corner, bool]  # run id, lo, hi, solid (False: a lintel)


@dataclass(frozen=True)
class Run:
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
class Gap:
    """A doorway or opening cut into a run, from ``a`` to ``b`` along it, up to ``top``."""

    run: int
    a: float
    b: float
    top: float
    kind: str  # "door" or "opening"
    full: bool = False  # the whole run is removed


def wall_runs(grid: np.ndarray) -> list[Run]:
    """Maximal wall runs between differing labels (outside is -1)."""
    pad = np.pad(grid, 1, constant_values=-1)
    out: list[Run] = []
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
                out.append(Run(axis, i * GRID, s * GRID, k * GRID, int(a[s]), int(b[s])))
    return out


def _door_centres(run: Run, width: float) -> list[float]:
    """Lattice lines along ``run`` on which a doorway of ``width`` fits between the walls."""
    out = []
    c = math.floor(run.t0 - NAV_OFFSET) + NAV_OFFSET
    while c <= run.t1:
        if c - width / 2 >= run.t0 + HALF_WALL - 1e-6 and \
                c + width / 2 <= run.t1 - HALF_WALL + 1e-6:
            out.append(c)
        c += 1.0
    return out


_OPEN_PAIRS = {
    frozenset(("living", "kitchen")): 0.6, frozenset(("living", "dining")): 0.7,
    frozenset(("kitchen", "dining")): 0.6, frozenset(("living", "hallway")): 0.5,
    frozenset(("lobby", "hallway")): 0.7, frozenset(("office", "hallway")): 0.2,
}


def _make_gap(rng: np.random.Generator, run_id: int, run: Run, kinds: tuple[str, str], h: float
              ) -> Gap:
    p_open = _OPEN_PAIRS.get(frozenset(kinds), 0.0)
    if run.length >= 1.5 and rng.random() < p_open:
        top = h if rng.random() < 0.5 else round(rng.uniform(DOOR_HEIGHT, max(DOOR_HEIGHT,
                                                                             h - 0.2)), 2)
        if run.length <= 3.0 or rng.random() < 0.4:
            return Gap(run_id, run.t0 + HALF_WALL, run.t1 - HALF_WALL, top, "opening", full=True)
        width = round(rng.uniform(1.5, min(3.5, run.length - 0.4)), 2)
        centres = _door_centres(run, width)
        if centres:
            c = centres[int(rng.integers(len(centres)))]
            return Gap(run_id, c - width / 2, c + width / 2, top, "opening")
    width = 0.9 + 0.05 * int(rng.integers(0, 11))
    centres = _door_centres(run, width)
    while not centres:  # the run is short: the widest door that fits
        width = round(width - 0.05, 2)
        centres = _door_centres(run, width)
    c = centres[int(rng.integers(len(centres)))]
    return Gap(run_id, c - width / 2, c + width / 2, DOOR_HEIGHT, "door")


def connect_rooms(rng: np.random.Generator, plans: list[Plan], runs: list[Run], h: float,
             scene_kind: str) -> list[Gap]:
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
        raise Infeasible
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


def run_box(run: Run, a: float, b: float, z0: float, z1: float, off0: float = -HALF_WALL,
            off1: float = HALF_WALL) -> tuple[Corner, Corner]:
    """The box from ``a`` to ``b`` along ``run``, ``off0..off1`` across it, ``z0..z1`` high."""
    if run.axis == 0:
        return (run.q + off0, a, z0), (run.q + off1, b, z1)
    return (a, run.q + off0, z0), (b, run.q + off1, z1)


def wall_pieces(runs: list[Run], gaps: list[Gap], h: float
                 ) -> list[WallPiece]:
    """(run id, lo, hi, is_solid) wall boxes: runs minus gaps, lintels above doors."""
    by_run: dict[int, list[Gap]] = {}
    for g in gaps:
        by_run.setdefault(g.run, []).append(g)
    out = []
    z0, z1 = -HALF_WALL, h + HALF_WALL
    for k, run in enumerate(runs):
        s = run.t0 - HALF_WALL
        for g in sorted(by_run.get(k, []), key=lambda g: g.a):
            a, b = (run.t0 - HALF_WALL, run.t1 + HALF_WALL) if g.full else (g.a, g.b)
            if a > s + 1e-9:
                out.append((k, *run_box(run, s, a, z0, z1), True))
            if g.top < h - 1e-6:
                out.append((k, *run_box(run, a, b, g.top, z1), False))
            s = b
        if run.t1 + HALF_WALL > s + 1e-9:
            out.append((k, *run_box(run, s, run.t1 + HALF_WALL, z0, z1), True))
    return out


def place_openings(rng: np.random.Generator, plans: list[Plan], runs: list[Run], gaps: list[Gap],
              furn: Furnisher, h: float, scene_kind: str, meta: list[dict]) -> None:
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
        lo3, hi3 = run_box(run, c - width / 2, c + width / 2, 0.0, DOOR_HEIGHT,
                            *sorted((s * (HALF_WALL - 0.01), s * (HALF_WALL + 0.04))))
        furn.add(room, "door", lo3, hi3, check=False)  # flush: no obstacle to the lattice
        used[entry] = [(c - width / 2 - 0.2, c + width / 2 + 0.2)]
        zone = run_box(run, c - width / 2 - 0.1, c + width / 2 + 0.1, 0, 0,
                        *sorted((0.0, s * 1.0)))
        furn.reserved[room].append(Rect.of_box(*zone))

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
            lo3, hi3 = run_box(run, a, bb, sill, head, *sorted((s * (HALF_WALL - 0.01),
                                                                s * (HALF_WALL + 0.02))))
            furn.add(room, "window", lo3, hi3, check=False)
            zone = run_box(run, a - 0.05, bb + 0.05, 0, 0, *sorted((0.0, s * 1.0)))
            furn.windows[room].append((Rect.of_box(*zone), sill))
            centre = (run.q, c) if run.axis == 0 else (c, run.q)
            meta.append({"room": room, "center": [r3(centre[0]), r3(centre[1])],
                         "width": r3(width), "sill": r3(sill), "head": r3(head),
                         "normal": "xy"[run.axis]})
            p_curtain = 0.25 if office else {"bathroom": 0.0, "kitchen": 0.3}.get(kind, 0.7)
            if rng.random() < p_curtain:
                pw = rng.uniform(0.3, 0.5)
                top = min(head + 0.15, h - 0.03)
                for a1, b1 in ((a - pw + 0.1, a + 0.1), (bb - 0.1, bb + pw - 0.1)):
                    a1, b1 = max(a1, run.t0 + HALF_WALL + 0.01), min(b1, run.t1 - HALF_WALL - 0.01)
                    if b1 - a1 < 0.15:
                        continue
                    lo3, hi3 = run_box(run, a1, b1, 0.03, top,
                                        *sorted((s * (HALF_WALL + 0.03), s * (HALF_WALL + 0.07))))
                    rect = Rect.of_box(lo3, hi3)
                    if not overlaps(rect, furn.occupied[room] + furn.reserved[room], 0.0):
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
        if a1 < run.t0 + HALF_WALL + 0.01 or b1 > run.t1 - HALF_WALL - 0.01:
            continue
        lo3, hi3 = run_box(run, a1, b1, 0.01, DOOR_HEIGHT - 0.03,
                            *sorted((side * (HALF_WALL + 0.005), side * (HALF_WALL + 0.045))))
        rect = Rect.of_box(lo3, hi3)
        if not overlaps(rect, furn.occupied[room], 0.0):
            furn.add(room, "door", lo3, hi3)
