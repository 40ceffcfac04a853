"""The agent's egocentric RGB-D camera: a pinhole camera ray-cast against the scene mesh.

Rays are cast with Embree (trimesh's ``ray_pyembree.RayMeshIntersector`` over ``embreex``).
Depth is the z-depth along the optical axis in metres (what a depth camera reports), 0 where
nothing is hit within ``max_depth``. Colour comes from the hit face's material: its base colour
modulated by a procedural texture (wood grain, tiles, bricks, weave, speckle, glass streaks)
evaluated at the world hit point, so the image tells what each surface is made of, then shaded
with Lambert's cosine against the view ray plus ambient light and a mild distance falloff.

Frames: Z up; heading ``theta`` 0 faces +x, counter-clockwise positive; image row 0 is the top
and column 0 the left. The camera sits at world height ``CameraConfig.height`` (every scene the
project makes has its floor at z = 0).

A front object (:class:`RGBDCamera`) holds the per-face lookup tables; the pixel geometry
(:func:`pixel_directions`) is a pure function that the depth projection shares.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from embreex import rtcore_scene
from embreex.mesh_construction import TriangleMesh

from activerir.scenes.materials import TEXTURES, get_material
from activerir.scenes.scene import Scene


@dataclass(frozen=True)
class CameraConfig:
    """A square pinhole RGB-D camera."""

    size: int = 128
    """Image width and height in pixels."""
    fov_deg: float = 90.0
    """Horizontal (and, the image being square, vertical) field of view in degrees."""
    height: float = 1.5
    """Height of the optical centre above the floor (z = 0), metres."""
    max_depth: float = 10.0
    """Depth range in metres; farther hits read 0 like a miss."""
    ambient: float = 0.35
    """Fraction of the light that does not depend on the surface's angle to the view ray."""
    falloff_m: float = 15.0
    """Brightness scales by 1 / (1 + distance / falloff_m): a mild atmospheric falloff."""

    def __post_init__(self) -> None:
        if not isinstance(self.size, int | np.integer) or self.size < 1:
            raise ValueError(f"CameraConfig.size must be a positive int, got {self.size!r}")
        if not 0.0 < self.fov_deg < 180.0:
            raise ValueError(f"CameraConfig.fov_deg must lie in (0, 180), got {self.fov_deg}")
        if not (math.isfinite(self.max_depth) and self.max_depth > 0.0):
            raise ValueError(f"CameraConfig.max_depth must be positive, got {self.max_depth}")
        if not math.isfinite(self.height):
            raise ValueError(f"CameraConfig.height must be finite, got {self.height}")
        if not 0.0 <= self.ambient <= 1.0:
            raise ValueError(f"CameraConfig.ambient must lie in [0, 1], got {self.ambient}")
        if not self.falloff_m > 0.0:
            raise ValueError(f"CameraConfig.falloff_m must be positive, got {self.falloff_m}")


def pixel_directions(config: CameraConfig) -> tuple[np.ndarray, np.ndarray]:
    """Per-pixel ray slopes of the camera: (right, up), each (H, W) float64.

    The unnormalised ray through pixel (row, col) is ``forward + right * r + up * u`` in the
    camera frame, so a point at z-depth ``d`` on it lies ``d * r`` to the right of and ``d * u``
    above the optical axis. Rays pass through pixel centres; row 0 is the top, column 0 the left.
    """
    n = config.size
    half = math.tan(math.radians(config.fov_deg) / 2.0)
    centres = (np.arange(n, dtype=np.float64) + 0.5) / n * 2.0 - 1.0  # -1..1, left/top first
    right = np.broadcast_to(centres[None, :] * half, (n, n)).copy()
    up = np.broadcast_to(-centres[:, None] * half, (n, n)).copy()
    return right, up


def check_pose(pose: np.ndarray | tuple[float, float, float], bounds: np.ndarray) -> None:
    """ValueError unless ``pose`` (x, y, theta) is finite with (x, y) inside ``bounds`` (2, 3)."""
    x, y, theta = (float(v) for v in pose)
    if not (math.isfinite(x) and math.isfinite(y) and math.isfinite(theta)):
        raise ValueError(f"camera pose (x={x}, y={y}, theta={theta}) is not finite; "
                         "pass finite metres and radians")
    (x0, y0, _), (x1, y1, _) = bounds
    if not (x0 < x < x1 and y0 < y < y1):
        raise ValueError(f"camera pose (x={x:.3f}, y={y:.3f}, theta={theta:.3f}) lies outside "
                         f"the scene's extent x in ({x0:.3f}, {x1:.3f}), y in ({y0:.3f}, "
                         f"{y1:.3f}); place the agent inside the scene")


class RGBDCamera:
    """Renders RGB-D frames of one scene.

    Args:
        scene: the scene to look at.
        config: camera geometry and shading.
    """

    #: Rays per Embree call in :meth:`render_batch`; bounds scratch memory for long pose lists
    #: (about 150 bytes per ray) while keeping the calls large.
    max_rays_per_call: int = 1 << 20

    def __init__(self, scene: Scene, config: CameraConfig = CameraConfig()) -> None:
        self.scene = scene
        self.config = config
        self.bounds = scene.bounds
        z0, z1 = self.bounds[0, 2], self.bounds[1, 2]
        if not z0 < config.height < z1:
            raise ValueError(f"camera height {config.height} m lies outside the scene's vertical "
                             f"extent ({z0:.3f}, {z1:.3f}); lower CameraConfig.height")
        # Embree works in float32: shift the mesh so coordinates stay small (imported scans can
        # sit far from the origin) and keep the shift to apply to the ray origins.
        self._shift = self.bounds[0].astype(np.float64)
        self._embree = rtcore_scene.EmbreeScene()
        TriangleMesh(scene=self._embree,
                     vertices=(scene.vertices - self._shift).astype(np.float32),
                     indices=scene.faces.astype(np.int32))

        right, up = pixel_directions(config)
        norm = np.sqrt(1.0 + right**2 + up**2)
        # Unit ray components in the camera frame; z-depth = distance along the ray / norm.
        self._fwd = (1.0 / norm).ravel().astype(np.float32)
        self._right = (right / norm).ravel().astype(np.float32)
        self._up = (up / norm).ravel().astype(np.float32)
        self._inv_norm = (1.0 / norm).ravel().astype(np.float32)
        # Embree stops a ray at this distance, so anything beyond max_depth reads as a miss.
        self._max_dist = (config.max_depth * norm).ravel().astype(np.float32)

        # One row per face, gathered once per ray: unit normal, base colour, texture, plane axes.
        tri = scene.vertices[scene.faces]  # (F, 3, 3)
        normal = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
        normal /= np.maximum(np.linalg.norm(normal, axis=1, keepdims=True), 1e-12)
        mats = [get_material(m) for m in scene.materials]
        mat_color = np.array([m.color for m in mats], dtype=np.float64).reshape(-1, 3)
        mat_texture = np.array([TEXTURES.index(m.texture) for m in mats], dtype=np.float64)
        # Texture plane of each face: the two world axes least aligned with its normal, the
        # vertical one second, so bricks lie in rows and wood grain runs level on walls.
        dominant = np.argmax(np.abs(normal), axis=1).astype(np.float64)
        self._face_table = np.column_stack([
            normal, mat_color[scene.face_material], mat_texture[scene.face_material], dominant,
        ]).astype(np.float32)  # (F, 8): nx ny nz r g b texture dominant-axis
        self._face_texture = mat_texture[scene.face_material].astype(np.int64)

    # ------------------------------------------------------------------ rendering
    def render(self, x: float, y: float, theta: float) -> tuple[np.ndarray, np.ndarray]:
        """One frame at pose (x, y, theta): rgb (H, W, 3) uint8 and depth (H, W) float32."""
        rgb, depth = self.render_batch(np.array([[x, y, theta]], dtype=np.float64))
        return rgb[0], depth[0]

    def render_batch(self, poses: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Frames at many poses (N, 3), their rays cast together in few, large Embree calls.

        Returns:
            rgb (N, H, W, 3) uint8 and depth (N, H, W) float32; frame i equals ``render(*pose_i)``.
        """
        poses = np.asarray(poses, dtype=np.float64)
        if poses.ndim != 2 or poses.shape[1] != 3:
            raise ValueError(f"poses must be an (N, 3) array of (x, y, theta), got shape "
                             f"{poses.shape}")
        for pose in poses:
            check_pose(pose, self.bounds)
        n_pix = self.config.size**2
        rgb = np.empty((len(poses), n_pix, 3), dtype=np.uint8)
        depth = np.empty((len(poses), n_pix), dtype=np.float32)
        step = max(1, self.max_rays_per_call // n_pix)
        for start in range(0, len(poses), step):
            chunk = slice(start, start + step)
            rgb[chunk], depth[chunk] = self._render_chunk(poses[chunk])
        size = self.config.size
        return rgb.reshape(len(poses), size, size, 3), depth.reshape(len(poses), size, size)

    def _render_chunk(self, poses: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """rgb (N, P, 3) uint8 and depth (N, P) float32 of P pixels for validated poses (N, 3)."""
        cfg = self.config
        n, n_pix = len(poses), self.config.size**2
        c = np.cos(poses[:, 2]).astype(np.float32)[:, None]
        s = np.sin(poses[:, 2]).astype(np.float32)[:, None]
        # Camera frame (forward, right, up) -> world: forward = (c, s, 0), right = (s, -c, 0).
        dirs = np.empty((n, n_pix, 3), dtype=np.float32)
        dirs[..., 0] = self._fwd * c + self._right * s
        dirs[..., 1] = self._fwd * s - self._right * c
        dirs[..., 2] = self._up
        eye = np.column_stack([poses[:, :2], np.full(n, cfg.height)]) - self._shift
        origins = np.repeat(eye.astype(np.float32), n_pix, axis=0)  # (N*P, 3)
        dirs = dirs.reshape(-1, 3)
        hit = self._embree.run(origins, dirs, dists=np.tile(self._max_dist, n), output=1)

        tri = hit["primID"]  # -1 for a miss within max range
        dist = hit["tfar"]
        missed = tri < 0
        # Misses index the last face here and are blanked at the end; cheaper than compacting.
        face = self._face_table[tri]  # (N*P, 8)
        depth = (dist.reshape(n, n_pix) * self._inv_norm).ravel()

        # Hit points in world coordinates (undo the shift).
        point = origins + dirs * dist[:, None]
        point += self._shift.astype(np.float32)
        color = face[:, 3:6].copy()
        self._paint(point, face[:, 7].astype(np.int8), tri, missed, color)
        cos_view = np.abs(np.einsum("ij,ij->i", face[:, :3], dirs))
        shade = (cfg.ambient + (1.0 - cfg.ambient) * cos_view) / (1.0 + dist / cfg.falloff_m)
        color *= shade[:, None]
        color += 0.5  # round to nearest below
        np.clip(color, 0.0, 255.0, out=color)
        rgb = color.astype(np.uint8)
        rgb[missed] = 0
        depth[missed] = 0.0
        return rgb.reshape(n, n_pix, 3), depth.reshape(n, n_pix)

    def _paint(self, point: np.ndarray, dominant: np.ndarray, tri: np.ndarray,
               missed: np.ndarray, color: np.ndarray) -> None:
        """Apply each face's texture to the base colours (M, 3) at world hit points (M, 3)."""
        x, y, z = point[:, 0], point[:, 1], point[:, 2]
        u = np.where(dominant == 0, y, x)  # in-plane horizontal coordinate
        v = np.where(dominant == 2, y, z)  # in-plane vertical coordinate (y on floors)
        kind = self._face_texture[tri]
        kind[missed] = TEXTURES.index("plain")
        counts = np.bincount(kind, minlength=len(TEXTURES))
        for k in np.flatnonzero(counts):
            name = TEXTURES[k]
            if name == "plain":
                continue
            sel = np.flatnonzero(kind == k) if counts[k] < len(kind) else slice(None)
            color[sel] = _TEXTURE_FUNCS[name](u[sel], v[sel], color[sel])


# ---------------------------------------------------------------------- procedural textures
# Each takes in-plane world coordinates u, v (M,) in metres (v vertical on walls) and the base
# colours (M, 3) and returns the textured colours (M, 3), float32. Periods are a few cm or more
# so the pattern survives at 128 x 128 pixels a few metres away.


def _hash01(i: np.ndarray, j: np.ndarray, salt: int) -> np.ndarray:
    """A deterministic pseudo-random value in [0, 1) per integer lattice cell (i, j)."""
    h = i.astype(np.int64).astype(np.uint32) * np.uint32(0x9E3779B1)
    h ^= j.astype(np.int64).astype(np.uint32) * np.uint32(0x85EBCA77)
    h ^= np.uint32(salt)
    h ^= h >> np.uint32(16)
    h *= np.uint32(0x45D9F3B)
    h ^= h >> np.uint32(16)
    h *= np.uint32(0x45D9F3B)
    h ^= h >> np.uint32(16)
    return h.astype(np.float32) * np.float32(1.0 / 4294967296.0)


def _grain(u: np.ndarray, v: np.ndarray, base: np.ndarray) -> np.ndarray:
    """Wood: planks 18 cm wide with dark seams, each a shade of its own, and wavy grain."""
    row = np.floor(v / 0.18)
    seam = (v / 0.18 - row) < 0.05
    plank = 0.88 + 0.22 * _hash01(row, np.zeros_like(row), 11)
    wave = np.sin(2.0 * np.pi * (v / 0.035 + 0.7 * np.sin(2.0 * np.pi * u / 0.9)))
    factor = plank * (0.9 + 0.1 * wave)
    factor = np.where(seam, 0.6, factor).astype(np.float32)
    return base * factor[:, None]


def _tiles(u: np.ndarray, v: np.ndarray, base: np.ndarray) -> np.ndarray:
    """Square 30 cm tiles with dark grout lines."""
    fu, fv = u / 0.3, v / 0.3
    iu, iv = np.floor(fu), np.floor(fv)
    grout = ((fu - iu) < 0.05) | ((fv - iv) < 0.05)
    factor = 0.95 + 0.08 * _hash01(iu, iv, 23)
    factor = np.where(grout, 0.55, factor).astype(np.float32)
    return base * factor[:, None]


_MORTAR = np.array([205.0, 200.0, 190.0], dtype=np.float32)


def _bricks(u: np.ndarray, v: np.ndarray, base: np.ndarray) -> np.ndarray:
    """Running-bond bricks 21.5 x 6.5 cm with 1 cm light mortar joints."""
    fv = v / 0.075
    row = np.floor(fv)
    fu = (u + 0.1125 * (row % 2)) / 0.225
    col = np.floor(fu)
    mortar = ((fv - row) < 0.133) | ((fu - col) < 0.044)
    factor = (0.8 + 0.3 * _hash01(col, row, 37)).astype(np.float32)
    out = base * factor[:, None]
    out[mortar] = _MORTAR
    return out


def _weave(u: np.ndarray, v: np.ndarray, base: np.ndarray) -> np.ndarray:
    """Fabric: a checker of 2 cm thread bundles, alternately running along u and along v."""
    iu, iv = np.floor(u / 0.02), np.floor(v / 0.02)
    along_u = ((iu + iv) % 2) == 0
    thread = np.where(along_u, np.cos(2.0 * np.pi * v / 0.02), np.cos(2.0 * np.pi * u / 0.02))
    factor = (0.82 + 0.14 * (0.5 + 0.5 * thread)).astype(np.float32)
    return base * factor[:, None]


def _speckle(u: np.ndarray, v: np.ndarray, base: np.ndarray) -> np.ndarray:
    """Stone, plaster, concrete: fine 3 cm grain on coarse 25 cm blotches."""
    fine = _hash01(np.floor(u / 0.03), np.floor(v / 0.03), 53)
    coarse = _hash01(np.floor(u / 0.25), np.floor(v / 0.25), 59)
    factor = (0.78 + 0.3 * fine) * (0.92 + 0.12 * coarse)
    return base * factor.astype(np.float32)[:, None]


def _glass(u: np.ndarray, v: np.ndarray, base: np.ndarray) -> np.ndarray:
    """Glass: its tint with bright diagonal reflection streaks."""
    s = (u + v) / 0.6
    streak = (s - np.floor(s)) < 0.15
    factor = np.where(streak, 1.35, 0.95).astype(np.float32)
    return base * factor[:, None]


_TEXTURE_FUNCS = {
    "grain": _grain,
    "tiles": _tiles,
    "bricks": _bricks,
    "weave": _weave,
    "speckle": _speckle,
    "glass": _glass,
}
if set(_TEXTURE_FUNCS) | {"plain"} != set(TEXTURES):
    raise RuntimeError(f"camera textures {sorted(_TEXTURE_FUNCS)} + plain do not cover the "
                       f"material textures {TEXTURES}; add a painter for each new texture")
