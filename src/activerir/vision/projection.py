"""Depth frames to a top-down occupancy map: the agent's map of what it has seen.

Follows the depth projection of Ramakrishnan et al. ("An Exploration of Embodied Visual
Exploration"): every depth pixel within ``max_range`` becomes a 3-D point in the world, and the
point's height decides what its 0.1 m floor cell means:

- below ``obstacle_min`` (0.2 m): floor, the cell is **free**;
- between ``obstacle_min`` and ``obstacle_max`` (1.5 m): an obstacle, the cell is **occupied**;
- above ``obstacle_max``: ceiling or wall tops the agent walks under; ignored.

A cell holding both floor and obstacle points is occupied, so free and occupied cells are
disjoint and the **explored** cells are their union. Cells are only ever marked where a point
lands: the free space the rays cross before they hit something is not carved out (that would
add free cells under tables the camera cannot see the floor of), so an area counts as seen
only once its floor is in view, as in the paper's coverage reward.

Cells are integer indices ``floor((xy - origin) / cell)`` in a world-fixed grid, so frames from
different poses land in the same map. Everything is a pure function of its arguments.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from activerir.vision.camera import CameraConfig, pixel_directions


@dataclass(frozen=True)
class MapConfig:
    """The top-down map grid and what counts as floor and obstacle."""

    cell: float = 0.1
    """Cell side in metres."""
    max_range: float = 3.0
    """Depth readings farther than this (z-depth, metres) are not projected."""
    obstacle_min: float = 0.2
    """Points at least this high (metres above the floor at z = 0) are obstacles."""
    obstacle_max: float = 1.5
    """Points higher than this are above the agent's reach and ignored."""
    origin: tuple[float, float] = (0.0, 0.0)
    """World (x, y) of the corner of cell (0, 0)."""

    def __post_init__(self) -> None:
        if not (math.isfinite(self.cell) and self.cell > 0.0):
            raise ValueError(f"MapConfig.cell must be a positive length, got {self.cell}")
        if not self.max_range > 0.0:
            raise ValueError(f"MapConfig.max_range must be positive, got {self.max_range}")
        if not 0.0 < self.obstacle_min < self.obstacle_max:
            raise ValueError(f"MapConfig needs 0 < obstacle_min < obstacle_max, got "
                             f"{self.obstacle_min} and {self.obstacle_max}")
        if len(self.origin) != 2 or not all(math.isfinite(v) for v in self.origin):
            raise ValueError(f"MapConfig.origin must be a finite (x, y), got {self.origin}")


def depth_to_points(
    depth: np.ndarray,
    pose: np.ndarray | tuple[float, float, float],
    config: CameraConfig,
    max_range: float | None = None,
) -> np.ndarray:
    """World points (M, 3) float64 seen in a depth frame (H, W) taken at ``pose`` (x, y, theta).

    Pixels reading 0 (nothing hit) or beyond ``config.max_depth`` (or ``max_range`` if given,
    both z-depths) are skipped. Points come in row-major pixel order.
    """
    depth = np.asarray(depth)
    shape = (config.size, config.size)
    if depth.shape != shape:
        raise ValueError(f"depth frame has shape {depth.shape}, expected {shape} from the "
                         f"camera config; pass the frame that config rendered")
    if not np.isfinite(depth).all() or (depth < 0).any():
        raise ValueError("depth frame holds negative or non-finite values; expected metres >= 0 "
                         "with 0 for no hit")
    x, y, theta = (float(v) for v in pose)
    if not (math.isfinite(x) and math.isfinite(y) and math.isfinite(theta)):
        raise ValueError(f"pose (x={x}, y={y}, theta={theta}) is not finite")
    limit = config.max_depth if max_range is None else min(config.max_depth, max_range)
    right, up = pixel_directions(config)
    keep = (depth > 0) & (depth <= limit)
    d = depth[keep].astype(np.float64)
    fwd, lateral, vertical = d, d * right[keep], d * up[keep]
    c, s = math.cos(theta), math.sin(theta)
    # forward = (c, s), right = (s, -c) in the world plane.
    return np.column_stack([x + fwd * c + lateral * s,
                            y + fwd * s - lateral * c,
                            config.height + vertical])


def world_to_cells(xy: np.ndarray, map_config: MapConfig) -> np.ndarray:
    """Integer cell indices (M, 2) int64 of world points (M, 2+)."""
    origin = np.asarray(map_config.origin, dtype=np.float64)
    return np.floor((np.asarray(xy)[:, :2] - origin) / map_config.cell).astype(np.int64)


def cell_centres(cells: np.ndarray, map_config: MapConfig) -> np.ndarray:
    """World (x, y) (M, 2) of the centres of integer cells (M, 2)."""
    origin = np.asarray(map_config.origin, dtype=np.float64)
    return origin + (np.asarray(cells, dtype=np.float64) + 0.5) * map_config.cell


def project_cells(
    depth: np.ndarray,
    pose: np.ndarray | tuple[float, float, float],
    config: CameraConfig,
    map_config: MapConfig = MapConfig(),
) -> tuple[np.ndarray, np.ndarray]:
    """The map cells one depth frame marks: (occupied (A, 2), free (B, 2)), int64, disjoint.

    Each array lists unique cells sorted by (i, j). See the module docstring for the rule.
    """
    points = depth_to_points(depth, pose, config, max_range=map_config.max_range)
    z = points[:, 2]
    obstacle = (z >= map_config.obstacle_min) & (z <= map_config.obstacle_max)
    floor = z < map_config.obstacle_min
    occupied = _unique_cells(world_to_cells(points[obstacle], map_config))
    free = _unique_cells(world_to_cells(points[floor], map_config))
    return occupied, _set_difference(free, occupied)


def _unique_cells(cells: np.ndarray) -> np.ndarray:
    if len(cells) == 0:
        return np.zeros((0, 2), dtype=np.int64)
    return np.unique(cells, axis=0)


def _set_difference(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Rows of ``a`` (unique, sorted) not in ``b``."""
    if len(a) == 0 or len(b) == 0:
        return a
    lo = np.minimum(a.min(0), b.min(0))
    span = np.maximum(a.max(0), b.max(0)) - lo + 1
    key_a = (a[:, 0] - lo[0]) * span[1] + (a[:, 1] - lo[1])
    key_b = (b[:, 0] - lo[0]) * span[1] + (b[:, 1] - lo[1])
    return a[~np.isin(key_a, key_b)]


__all__ = ["MapConfig", "cell_centres", "depth_to_points", "project_cells", "world_to_cells"]
