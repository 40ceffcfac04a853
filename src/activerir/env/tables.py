"""Per-scene lookup tables precomputed at load, so an environment step is array indexing.

For every (node, heading) of every scene: the map cells its view marks (through
:func:`activerir.vision.projection.project_cells`), its RGB-D frame at the observation size,
and its echo's log-magnitude spectrogram. Per scene: the fixed queries of the acoustic reward
(drawn from the scene's training pool, never its evaluation queries) with their target
spectrograms. All scenes are then concatenated into one :class:`EnvTables`, indexed by a
global node id ``g`` and a global view id ``4 * g + heading``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from activerir.acoustics.spectrogram import LOG_EPS, get_profile, log_mag, stft_mag
from activerir.data.scene_data import SceneData
from activerir.env.config import EnvConfig
from activerir.env.mapping import CellTable, GridLayout, crop_offsets, grid_extent
from activerir.env.rewards import empty_context_errors
from activerir.vision.camera import CameraConfig
from activerir.vision.projection import MapConfig, project_cells


def camera_config(scene: SceneData) -> CameraConfig:
    """The camera that rendered a scene's frames (from its build config, else the default)."""
    cam = dict(scene.meta.get("config", {}).get("camera", {}))
    cam["size"] = scene.image_size
    return CameraConfig(**cam)


def resize_frames(rgb: np.ndarray, depth: np.ndarray, size: int
                  ) -> tuple[np.ndarray, np.ndarray]:
    """Frames (V, S, S, 3) uint8 and (V, S, S) at ``size``: area-averaged RGB when the factor
    is an integer, otherwise nearest pixels; depth always by nearest pixel (averaging would
    blend hits with misses, which read 0)."""
    s = rgb.shape[1]
    if s == size:
        return rgb, depth
    idx = ((np.arange(size) + 0.5) * s / size).astype(np.int64)
    depth = depth[:, idx][:, :, idx]
    if s % size == 0:
        f = s // size
        blocks = rgb.reshape(len(rgb), size, f, size, f, 3).astype(np.float32)
        rgb = (blocks.mean(axis=(2, 4)) + 0.5).astype(np.uint8)
    else:
        rgb = rgb[:, idx][:, :, idx]
    return rgb, depth


@dataclass(frozen=True)
class SceneTables:
    """One scene's precomputed tables (views in the order ``node * 4 + heading``); its frames
    live in :class:`EnvTables` only, concatenated with the other scenes'."""

    scene: SceneData
    layout: GridLayout
    explored: CellTable  # per view, the cells it marks explored (occupied or free), unique
    occupied: CellTable  # per view, the cells it marks occupied
    node_cell: np.ndarray  # (Nn,) flat map cell of each node
    node_coarse: np.ndarray  # (Nn,) flat visit-count cell of each node
    coarse_shape: tuple[int, int]  # (rows, cols) of the visit-count grid
    map_shape: tuple[int, int]  # (rows, cols) of the grid this scene needs (top left corner)
    query_src: np.ndarray  # (K, 2) source xy of the reward's fixed queries
    query_rcv: np.ndarray  # (K, 3) receiver x, y, theta of them
    query_mag: np.ndarray  # (K, 2, F, T) float32 low-noise target spectrograms
    query_err0: np.ndarray  # (K,) L_0: error of an empty context (predicting zeros)


def build_scene_tables(scene: SceneData, cfg: EnvConfig, rows: int, cols: int,
                       ) -> tuple[SceneTables, tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """Tables of one scene on a grid of ``rows x cols`` cells (shared by all scenes, so one
    crop table serves every episode), and its frames per view: rgb (V, H, W, 3) uint8, depth
    (V, H, W, 1) float32 metres, echo (V, 2, F, T) float32 log(|STFT| + 1e-8)."""
    origin, need_r, need_c = grid_extent(scene.nodes, cfg.map_cell, grid_margin(cfg))
    if need_r > rows or need_c > cols:
        raise ValueError(f"{scene.scene_id}: its map needs {need_r} x {need_c} cells, the "
                         f"shared grid has {rows} x {cols}")
    layout = GridLayout(origin=origin, cell=cfg.map_cell, rows=rows, cols=cols)
    mcfg = MapConfig(cell=cfg.map_cell, max_range=cfg.max_depth,
                     obstacle_min=cfg.obstacle_heights[0], obstacle_max=cfg.obstacle_heights[1],
                     origin=origin)
    cam = camera_config(scene)
    explored, occupied = [], []
    for n in range(scene.num_nodes):
        for k in range(4):
            pose = (scene.nodes[n, 0], scene.nodes[n, 1], k * math.pi / 2)
            occ, free = project_cells(scene.depth[n, k].astype(np.float32), pose, cam, mcfg)
            # projection cells are (x index, y index); our flat index is row (y) major
            occ_flat = occ[:, 1] * cols + occ[:, 0]
            free_flat = free[:, 1] * cols + free[:, 0]
            explored.append(np.sort(np.concatenate([occ_flat, free_flat])))
            occupied.append(occ_flat)
    cells = np.concatenate(explored) if explored else np.zeros(0, np.int64)
    if len(cells) and (cells.min() < 0 or cells.max() >= rows * cols):
        raise RuntimeError(f"{scene.scene_id}: a view marks cells outside the map grid; the "
                           "grid margin must exceed the depth range")

    node_cell = layout.flat(scene.nodes)
    c_origin = scene.nodes.min(axis=0) - cfg.novelty_cell / 2
    c_ij = np.floor((scene.nodes - c_origin) / cfg.novelty_cell).astype(np.int64)
    c_shape = (int(c_ij[:, 1].max()) + 1, int(c_ij[:, 0].max()) + 1)
    node_coarse = c_ij[:, 1] * c_shape[1] + c_ij[:, 0]

    size = cfg.image_size or scene.image_size
    nv = scene.num_nodes * 4
    s = scene.image_size
    rgb, depth = resize_frames(scene.rgb.reshape(nv, s, s, 3), scene.depth.reshape(nv, s, s),
                               size)
    depth = np.clip(depth.astype(np.float32), 0.0, cam.max_depth)[..., None]
    prof = get_profile(scene.spec_profile)
    echo = log_mag(stft_mag(scene.echo.reshape(nv, 2, -1), prof)).numpy()

    k = min(cfg.reward.num_queries, len(scene.eval_src))
    # The scene's fixed evaluation queries, drawn uniformly over (source node, receiver node,
    # heading), with their low-noise ground truth (the mean of many independent renders): a
    # single render's Monte-Carlo noise would be most of the reward's signal.
    qmag = scene.eval_clean.mean[:k]
    tables = SceneTables(scene=scene, layout=layout, explored=CellTable.from_lists(explored),
                         occupied=CellTable.from_lists(occupied), node_cell=node_cell,
                         node_coarse=node_coarse, coarse_shape=c_shape,
                         map_shape=(need_r, need_c), query_src=scene.eval_src[:k],
                         query_rcv=scene.eval_rcv[:k],
                         query_mag=qmag, query_err0=empty_context_errors(qmag))
    return tables, (np.ascontiguousarray(rgb), depth, echo)


def grid_margin(cfg: EnvConfig) -> float:
    """Metres of map around the outermost nodes: the depth range plus half a crop."""
    return cfg.max_depth + (cfg.map_size / 2 + 1) * cfg.map_cell


def echo_magnitude(logmag: np.ndarray) -> np.ndarray:
    """Linear magnitudes back from cached log magnitudes (inverse of ``log_mag``)."""
    return np.maximum(np.exp(logmag) - LOG_EPS, 0.0).astype(np.float32)


@dataclass(frozen=True)
class EnvTables:
    """All scenes' tables, concatenated; ``g`` is a global node id, ``4 * g + k`` a view id."""

    scenes: tuple[SceneTables, ...]
    node_offset: np.ndarray  # (S + 1,) first global node id of each scene
    node_scene: np.ndarray  # (Ng,) scene index of each global node
    node_xy: np.ndarray  # (Ng, 2) scene coordinates
    neighbors: np.ndarray  # (Ng, 4) global node ahead at heading k, or -1
    node_cell: np.ndarray  # (Ng,) flat map cell
    node_coarse: np.ndarray  # (Ng,) flat visit-count cell
    explored: CellTable  # per global view
    occupied: CellTable
    rgb: np.ndarray  # (4 Ng, H, W, 3)
    depth: np.ndarray  # (4 Ng, H, W, 1)
    echo_logmag: np.ndarray  # (4 Ng, 2, F, T)
    view_next: np.ndarray  # (4 Ng, 3) the view after each motion (forward, left, right)
    view_collide: np.ndarray  # (4 Ng, 3) True where the motion is a blocked MoveForward
    view_xy: np.ndarray  # (4 Ng, 2) scene xy of each view's node
    view_cell: np.ndarray  # (4 Ng,) flat map cell of each view's node
    view_coarse: np.ndarray  # (4 Ng,) flat visit-count cell of each view's node
    crop: np.ndarray  # (4, S, S) flat offsets of the map crop
    grid_size: int  # cells per episode grid
    coarse_size: int  # visit-count cells per episode (the largest scene's)
    key: tuple  # table_key of the config they were built for

    def check_config(self, cfg: EnvConfig) -> None:
        """ValueError unless these tables were built for ``cfg``'s geometry."""
        if table_key(cfg) != self.key:
            names = ("image_size", "map_size", "map_cell", "max_depth", "obstacle_heights",
                     "novelty_cell", "num_queries")
            diff = [f"{n}: tables {a!r}, config {b!r}" for n, a, b in
                    zip(names, self.key, table_key(cfg), strict=True) if a != b]
            raise ValueError(f"the tables were built for another config ({'; '.join(diff)}); "
                             "build them with build_env_tables(scenes, config) or pass none")

    @property
    def scene_ids(self) -> list[str]:
        return [t.scene.scene_id for t in self.scenes]

    @property
    def echo_shape(self) -> tuple[int, ...]:
        return tuple(self.echo_logmag.shape[1:])

    @property
    def image_size(self) -> int:
        return int(self.rgb.shape[1])

    def scene_index(self, scene_id: str) -> int:
        ids = self.scene_ids
        if scene_id not in ids:
            raise ValueError(f"unknown scene id {scene_id!r}; available: {', '.join(ids)}")
        return ids.index(scene_id)


def table_key(cfg: EnvConfig) -> tuple:
    """The config fields the tables depend on (budgets and reward weights do not matter)."""
    return (cfg.image_size, cfg.map_size, cfg.map_cell, cfg.max_depth,
            tuple(cfg.obstacle_heights), cfg.novelty_cell, cfg.reward.num_queries)


def build_env_tables(scenes: list[SceneData], cfg: EnvConfig) -> EnvTables:
    """Precompute and concatenate the tables of ``scenes`` (checked for a common format)."""
    if not scenes:
        raise ValueError("no scenes: pass at least one SceneData (or a split that has some)")
    specs = {s.spec_profile for s in scenes}
    sizes = {s.image_size for s in scenes}
    if len(specs) > 1 or (cfg.image_size is None and len(sizes) > 1):
        raise ValueError(f"scenes mix spectrogram profiles {sorted(specs)} or image sizes "
                         f"{sorted(sizes)}; load one dataset profile (or set image_size)")
    margin = grid_margin(cfg)
    shapes = [grid_extent(s.nodes, cfg.map_cell, margin)[1:] for s in scenes]
    rows, cols = max(r for r, _ in shapes), max(c for _, c in shapes)
    built = [build_scene_tables(s, cfg, rows, cols) for s in scenes]
    tabs = tuple(t for t, _ in built)
    frames = [f for _, f in built]
    counts = np.array([s.num_nodes for s in scenes])
    offset = np.concatenate([[0], np.cumsum(counts)]).astype(np.int64)
    nb = []
    for s, o in zip(scenes, offset[:-1], strict=True):
        n = np.asarray(s.neighbors, dtype=np.int64)
        nb.append(np.where(n >= 0, n + o, -1))
    neighbors = np.concatenate(nb)
    g = np.repeat(np.arange(len(neighbors)), 4)
    k = np.tile(np.arange(4), len(neighbors))
    ahead = neighbors[g, k]
    view_next = np.stack([np.where(ahead >= 0, 4 * ahead + k, 4 * g + k),
                          4 * g + (k + 1) % 4, 4 * g + (k + 3) % 4], axis=1)
    collide = np.zeros((len(g), 3), bool)
    collide[:, 0] = ahead < 0
    node_xy = np.concatenate([s.nodes for s in scenes]).astype(np.float64)
    node_cell = np.concatenate([t.node_cell for t in tabs])
    node_coarse = np.concatenate([t.node_coarse for t in tabs])
    return EnvTables(
        scenes=tabs, node_offset=offset,
        node_scene=np.repeat(np.arange(len(scenes)), counts),
        node_xy=node_xy, neighbors=neighbors, node_cell=node_cell, node_coarse=node_coarse,
        view_next=view_next, view_collide=collide, view_xy=node_xy[g], view_cell=node_cell[g],
        view_coarse=node_coarse[g],
        explored=CellTable.concat([t.explored for t in tabs]),
        occupied=CellTable.concat([t.occupied for t in tabs]),
        rgb=np.concatenate([f[0] for f in frames]), depth=np.concatenate([f[1] for f in frames]),
        echo_logmag=np.concatenate([f[2] for f in frames]),
        crop=crop_offsets(cfg.map_size, cols), grid_size=rows * cols,
        coarse_size=max(t.coarse_shape[0] * t.coarse_shape[1] for t in tabs),
        key=table_key(cfg))
