"""Pictures of an episode: the map built so far, the trajectory, the samples, the current view.

:func:`map_image` paints the episode's map (north up) and returns the pixel transform with it,
so :func:`render_frame` (the environment's ``rgb_array``) and the rollout PNGs draw on the same
picture. Pure numpy, so rendering costs no plotting library.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from activerir.env.core import EpisodeBatch
from activerir.env.mapping import EXPLORED, OCCUPIED

UNKNOWN = np.array([35, 35, 40], np.uint8)
FREE = np.array([215, 215, 205], np.uint8)
WALL = np.array([60, 75, 150], np.uint8)
PATH = np.array([245, 150, 30], np.uint8)
SAMPLE = np.array([220, 30, 40], np.uint8)
AGENT = np.array([30, 190, 60], np.uint8)
NODE = np.array([120, 120, 120], np.uint8)


@dataclass(frozen=True)
class MapPicture:
    """An RGB map image (north up) and how scene xy maps to its pixels."""

    image: np.ndarray  # (H, W, 3) uint8
    origin: tuple[float, float]  # scene xy of the map's lower left corner
    metres_per_pixel: float

    def to_pixel(self, xy: np.ndarray) -> np.ndarray:
        """(..., 2) float (col, row) pixel coordinates of scene points (..., 2)."""
        xy = np.asarray(xy, np.float64)
        col = (xy[..., 0] - self.origin[0]) / self.metres_per_pixel
        row = self.image.shape[0] - (xy[..., 1] - self.origin[1]) / self.metres_per_pixel
        return np.stack([col, row], axis=-1)


def map_image(core: EpisodeBatch, row: int, scale: int = 3, margin: float | None = 1.5
              ) -> MapPicture:
    """Episode ``row``'s built map, ``scale`` pixels per cell, over the scene's navigation
    nodes plus ``margin`` metres (None: the whole grid the scene needs)."""
    st = core.tables.scenes[core.scene[row]]
    lay = st.layout
    rows, cols = st.map_shape
    r0 = c0 = 0
    if margin is not None:
        lo = lay.cell_ij(st.scene.nodes.min(axis=0) - margin)
        hi = lay.cell_ij(st.scene.nodes.max(axis=0) + margin)
        r0, c0 = max(int(lo[0]), 0), max(int(lo[1]), 0)
        rows, cols = min(int(hi[0]) + 1, rows), min(int(hi[1]) + 1, cols)
    grid = core.grid[row].reshape(lay.rows, lay.cols)[r0:rows, c0:cols]
    rows, cols = grid.shape
    img = np.empty((rows, cols, 3), np.uint8)
    img[:] = UNKNOWN
    img[(grid & EXPLORED) != 0] = FREE
    img[(grid & OCCUPIED) != 0] = WALL
    img = np.repeat(np.repeat(img[::-1], scale, axis=0), scale, axis=1)
    origin = (lay.origin[0] + c0 * lay.cell, lay.origin[1] + r0 * lay.cell)
    return MapPicture(img, origin, lay.cell / scale)


def _dot(img: np.ndarray, cr: np.ndarray, radius: int, color: np.ndarray) -> None:
    c, r = int(round(cr[0])), int(round(cr[1]))
    img[max(r - radius, 0): r + radius + 1, max(c - radius, 0): c + radius + 1] = color


def _line(img: np.ndarray, a: np.ndarray, b: np.ndarray, color: np.ndarray) -> None:
    n = int(np.ceil(np.abs(b - a).max())) + 1
    pts = np.round(a[None] + (b - a)[None] * np.linspace(0, 1, n)[:, None]).astype(int)
    ok = ((pts[:, 0] >= 0) & (pts[:, 0] < img.shape[1]) & (pts[:, 1] >= 0)
          & (pts[:, 1] < img.shape[0]))
    img[pts[ok, 1], pts[ok, 0]] = color
    img[np.clip(pts[ok, 1] + 1, 0, img.shape[0] - 1), pts[ok, 0]] = color


def episode_path(core: EpisodeBatch, row: int) -> tuple[np.ndarray, np.ndarray]:
    """(t + 1, 2) scene xy and (t + 1,) heading indices of episode ``row``'s trajectory."""
    t = int(core.t[row])
    views = core.path[row, : t + 1]
    return core.tables.view_xy[views], views % 4


def render_frame(core: EpisodeBatch, row: int) -> np.ndarray:
    """(H, W, 3) uint8: the map with graph nodes, trajectory, samples and agent; the view."""
    pic = map_image(core, row)
    img = pic.image.copy()
    st = core.tables.scenes[core.scene[row]]
    for p in pic.to_pixel(st.scene.nodes):
        _dot(img, p, 0, NODE)
    xy, heading = episode_path(core, row)
    px = pic.to_pixel(xy)
    for a, b in zip(px[:-1], px[1:], strict=True):
        _line(img, a, b, PATH)
    views = core.context[row, : core.taken[row]]
    for p in pic.to_pixel(core.tables.view_xy[views]):
        _dot(img, p, 3, SAMPLE)
    here = px[-1]
    k = heading[-1]
    tip = here + np.array([[1, 0], [0, -1], [-1, 0], [0, 1]])[k] * (0.6 / pic.metres_per_pixel)
    _line(img, here, tip, AGENT)
    _dot(img, here, 2, AGENT)
    view = core.tables.rgb[core.view[row]]
    h = img.shape[0]
    f = max(1, h // view.shape[0])
    view = np.repeat(np.repeat(view, f, axis=0), f, axis=1)
    out = np.zeros((max(h, view.shape[0]), img.shape[1] + 4 + view.shape[1], 3), np.uint8)
    out[: img.shape[0], : img.shape[1]] = img
    out[: view.shape[0], img.shape[1] + 4:] = view
    return out
