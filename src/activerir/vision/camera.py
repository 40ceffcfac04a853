"""The agent's egocentric RGB-D camera: a pinhole camera ray-cast against the scene mesh.

Rays are cast with Embree through ``embreex`` (the binding under trimesh's ``ray_pyembree``),
called directly: trimesh's wrapper copies every ray to float64 and back and reports only the
face hit, not its distance, which made frames about twice as slow.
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

_PLAIN = TEXTURES.index("plain")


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

    #: Rays per Embree call in :meth:`render_batch` (4 frames of 128 x 128): measured fastest;
    #: calls of a million rays run ~20 % slower as their scratch arrays fall out of the caches.
    max_rays_per_call: int = 1 << 16

    def __init__(self, scene: Scene, config: CameraConfig = CameraConfig()) -> None:
        self.scene = scene
        self.config = config
        self.bounds = scene.bounds
        z0, z1 = self.bounds[0, 2], self.bounds[1, 2]
        if not z0 < config.height < z1:
            raise ValueError(f"camera height {config.height} m lies outside the scene's vertical "
                             f"extent ({z0:.3f}, {z1:.3f}); lower CameraConfig.height")
        # Embree works in float32: shift the mesh so coordinates stay small (imported scans can
        # sit far from the origin) and shift the ray origins alike.
        self._shift = self.bounds[0].copy()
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

        # Per-face lookup tables, with one extra last row for the rays that hit nothing: Embree
        # reports those as face -1, which indexes that row (black, plain, unlit).
        tri = (scene.vertices - self._shift)[scene.faces]  # (F, 3, 3)
        cross = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
        # Embree reports the unnormalised geometric normal; this scales it to unit length.
        inv_len = 1.0 / np.maximum(np.linalg.norm(cross, axis=1), 1e-12)
        self._inv_normal_len = np.append(inv_len, 0.0).astype(np.float32)
        mats = [get_material(m) for m in scene.materials]
        mat_color = np.array([m.color for m in mats], dtype=np.float32).reshape(-1, 3)
        mat_texture = np.array([TEXTURES.index(m.texture) for m in mats], dtype=np.int8)
        self._face_color = np.vstack([mat_color[scene.face_material], np.zeros((1, 3))]
                                     ).astype(np.float32)
        self._face_texture = np.append(mat_texture[scene.face_material], _PLAIN).astype(np.int8)
        # Texture plane of each face: the two world axes least aligned with its normal, the
        # vertical one second, so bricks lie in rows and wood grain runs level on walls.
        self._face_dominant = np.append(np.argmax(np.abs(cross), axis=1), 2).astype(np.int8)

    # ------------------------------------------------------------------ rendering
    def render(self, x: float, y: float, theta: float) -> tuple[np.ndarray, np.ndarray]:
        """One frame at pose (x, y, theta): rgb (H, W, 3) uint8 and depth (H, W) float32."""
        rgb, depth = self.render_batch(np.array([[x, y, theta]], dtype=np.float64))
        return rgb[0], depth[0]

    def render_batch(self, poses: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Frames at many poses (N, 3), the rays of several frames cast in each Embree call.

        Returns:
            rgb (N, H, W, 3) uint8 and depth (N, H, W) float32; frame i equals ``render(*pose_i)``.
        """
        poses = self._check_poses(poses)
        n_pix = self.config.size**2
        rgb = np.empty((len(poses), n_pix, 3), dtype=np.uint8)
        depth = np.empty((len(poses), n_pix), dtype=np.float32)
        for chunk in self._chunks(len(poses)):
            rgb[chunk], depth[chunk] = self._shade(*self._cast(poses[chunk]))
        size = self.config.size
        return rgb.reshape(len(poses), size, size, 3), depth.reshape(len(poses), size, size)

    def depth_batch(self, poses: np.ndarray) -> np.ndarray:
        """Depth only (N, H, W) float32 at poses (N, 3), equal to ``render_batch``'s depth,
        without the cost of colour (for map building)."""
        poses = self._check_poses(poses)
        n_pix = self.config.size**2
        depth = np.empty((len(poses), n_pix), dtype=np.float32)
        for chunk in self._chunks(len(poses)):
            _, _, hit, d = self._cast(poses[chunk])
            d.ravel()[hit["primID"] < 0] = 0.0
            depth[chunk] = d
        size = self.config.size
        return depth.reshape(len(poses), size, size)

    def _check_poses(self, poses: np.ndarray) -> np.ndarray:
        poses = np.asarray(poses, dtype=np.float64)
        if poses.ndim != 2 or poses.shape[1] != 3:
            raise ValueError(f"poses must be an (N, 3) array of (x, y, theta), got shape "
                             f"{poses.shape}")
        for pose in poses:
            check_pose(pose, self.bounds)
        return poses

    def _chunks(self, n: int) -> list[slice]:
        step = max(1, self.max_rays_per_call // self.config.size**2)
        return [slice(start, start + step) for start in range(0, n, step)]

    def _cast(self, poses: np.ndarray) -> tuple[np.ndarray, np.ndarray, dict, np.ndarray]:
        """Cast every pixel's ray for validated poses (N, 3) in one Embree call.

        Returns the eyes (N, 3) and unit ray directions (N, P, 3) in world coordinates, Embree's
        hit record over the N*P rays and the z-depth (N, P), not yet zeroed at misses.
        """
        cfg = self.config
        n, n_pix = len(poses), self.config.size**2
        c = np.cos(poses[:, 2]).astype(np.float32)[:, None]
        s = np.sin(poses[:, 2]).astype(np.float32)[:, None]
        # Camera frame (forward, right, up) -> world: forward = (c, s, 0), right = (s, -c, 0).
        dirs = np.empty((n, n_pix, 3), dtype=np.float32)
        dirs[..., 0] = self._fwd * c + self._right * s
        dirs[..., 1] = self._fwd * s - self._right * c
        dirs[..., 2] = self._up
        eye = np.column_stack([poses[:, :2], np.full(n, cfg.height)]).astype(np.float32)
        origins = np.repeat((eye - self._shift).astype(np.float32), n_pix, axis=0)  # (N*P, 3)
        # Embree writes the hit distances into the array it is given as the range.
        hit = self._embree.run(origins, dirs.reshape(-1, 3), dists=np.tile(self._max_dist, n),
                               output=1)
        depth = hit["tfar"].reshape(n, n_pix) * self._inv_norm
        return eye, dirs, hit, depth

    def _shade(self, eye: np.ndarray, dirs: np.ndarray, hit: dict, depth: np.ndarray
               ) -> tuple[np.ndarray, np.ndarray]:
        """rgb (N, P, 3) uint8 and depth (N, P) float32 from :meth:`_cast`'s results."""
        cfg = self.config
        n, n_pix = depth.shape
        tri = hit["primID"]  # (N*P,), -1 where nothing is hit within range
        dist = hit["tfar"].reshape(n, n_pix)
        # Surface pattern: a brightness factor per ray, and mortar-like overrides of the colour.
        factor = np.ones(n * n_pix, dtype=np.float32)
        overrides = self._paint(eye, dirs, dist, tri, factor)

        # Lambert against the view ray (two-sided: a face seen from behind is lit alike).
        shade = np.abs(np.einsum("ij,ij->i", hit["Ng"], dirs.reshape(-1, 3)))
        shade *= self._inv_normal_len[tri] * np.float32(1.0 - cfg.ambient)
        shade += np.float32(cfg.ambient)
        shade /= 1.0 + dist.ravel() / np.float32(cfg.falloff_m)
        shade *= factor
        missed = tri < 0
        np.putmask(shade, missed, np.float32(0.0))  # Embree leaves Ng unset on a miss
        color = self._face_color[tri]  # black where nothing was hit
        for idx, rgb_override in overrides:
            color[idx] = rgb_override
        color *= shade[:, None]
        color += 0.5  # round to nearest in the cast below
        np.minimum(color, 255.0, out=color)
        depth.ravel()[missed] = 0.0
        return color.astype(np.uint8).reshape(n, n_pix, 3), depth

    def _paint(self, eye: np.ndarray, dirs: np.ndarray, dist: np.ndarray, tri: np.ndarray,
               factor: np.ndarray) -> list[tuple[np.ndarray, np.ndarray]]:
        """Write each hit's texture brightness into ``factor`` (N*P,); return colour overrides.

        Textures are evaluated at the world hit points ``eye + dirs * dist`` ((N, 3), (N, P, 3),
        (N, P)) on the faces ``tri`` (N*P,). Returns (ray indices, RGB) pairs whose base colour
        the texture replaces (brick mortar).
        """
        kind = self._face_texture[tri]
        counts = np.bincount(kind, minlength=len(TEXTURES))
        counts[_PLAIN] = 0
        if not counts.any():
            return []
        # Two in-plane coordinates per hit, v vertical on walls (y on floors and ceilings).
        dominant = self._face_dominant[tri].reshape(dist.shape)
        hx = eye[:, None, 0] + dirs[..., 0] * dist
        hy = eye[:, None, 1] + dirs[..., 1] * dist
        hz = eye[:, None, 2] + dirs[..., 2] * dist
        u = np.where(dominant == 0, hy, hx).ravel()
        v = np.where(dominant == 2, hy, hz).ravel()
        overrides = []
        for k in np.flatnonzero(counts):
            sel = np.flatnonzero(kind == k) if counts[k] < len(kind) else np.arange(len(kind))
            painter, override = _PAINTERS[TEXTURES[k]]
            f, replaced = painter(u[sel], v[sel])
            factor[sel] = f
            if replaced is not None:
                overrides.append((sel[replaced], override))
        return overrides


# ---------------------------------------------------------------------- procedural textures
# A painter takes in-plane world coordinates u, v (M,) in metres (v vertical on walls) and
# returns a brightness factor (M,) float32 for the base colour and a mask of the points whose
# colour it replaces (or None). Periods are a few cm or more so the pattern survives at
# 128 x 128 pixels a few metres away. Everything is integer hashing and elementwise numpy, so
# the same point always gets the same colour.

def _hash01(i: np.ndarray, j: np.ndarray, salt: int) -> np.ndarray:
    """A deterministic pseudo-random value in [0, 1) per integer lattice cell (i, j)."""
    h = i.astype(np.int32).view(np.uint32) * np.uint32(0x9E3779B1)
    h ^= j.astype(np.int32).view(np.uint32) * np.uint32(0x85EBCA77)
    h ^= np.uint32(salt)
    h ^= h >> np.uint32(16)
    h *= np.uint32(0x45D9F3B)
    h ^= h >> np.uint32(16)
    return (h >> np.uint32(8)).astype(np.float32) * np.float32(1.0 / (1 << 24))


def _grain(u: np.ndarray, v: np.ndarray) -> tuple[np.ndarray, None]:
    """Wood: planks 18 cm wide with dark seams, each a shade of its own, and wavy grain."""
    fv = v / np.float32(0.18)
    row = np.floor(fv)
    plank = 0.88 + 0.22 * _hash01(row, row, 11)
    wave = np.sin(np.float32(2 * np.pi) * (v / np.float32(0.035)
                                           + 0.7 * np.sin(u * np.float32(2 * np.pi / 0.9))))
    factor = plank * (0.9 + 0.1 * wave)
    factor[(fv - row) < 0.05] = 0.6  # seam
    return factor, None


def _tiles(u: np.ndarray, v: np.ndarray) -> tuple[np.ndarray, None]:
    """Square 30 cm tiles, each a shade of its own, with dark grout lines."""
    fu, fv = u / np.float32(0.3), v / np.float32(0.3)
    iu, iv = np.floor(fu), np.floor(fv)
    factor = 0.95 + 0.08 * _hash01(iu, iv, 23)
    factor[((fu - iu) < 0.05) | ((fv - iv) < 0.05)] = 0.55
    return factor, None


def _bricks(u: np.ndarray, v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Running-bond bricks 21.5 x 6.5 cm, each a shade of its own, with 1 cm light mortar."""
    fv = v / np.float32(0.075)
    row = np.floor(fv)
    shift = (row.astype(np.int32) & 1).astype(np.float32) * np.float32(0.5)
    fu = u / np.float32(0.225) + shift
    col = np.floor(fu)
    factor = 0.8 + 0.3 * _hash01(col, row, 37)
    mortar = ((fv - row) < 0.133) | ((fu - col) < 0.044)
    np.putmask(factor, mortar, np.float32(1.0))
    return factor, mortar


def _weave(u: np.ndarray, v: np.ndarray) -> tuple[np.ndarray, None]:
    """Fabric: a checker of 2 cm thread bundles, alternately running along u and along v."""
    fu, fv = u / np.float32(0.02), v / np.float32(0.02)
    iu, iv = np.floor(fu), np.floor(fv)
    along_u = ((iu + iv).astype(np.int32) & 1) == 0
    phase = np.where(along_u, fv, fu)
    thread = np.abs(phase - np.floor(phase) - np.float32(0.5))  # a triangle wave, 0..0.5
    return 0.82 + 0.28 * thread, None


def _speckle(u: np.ndarray, v: np.ndarray) -> tuple[np.ndarray, None]:
    """Stone, plaster, concrete: fine 3 cm grain on coarse 25 cm blotches."""
    fine = _hash01(np.floor(u / np.float32(0.03)), np.floor(v / np.float32(0.03)), 53)
    coarse = _hash01(np.floor(u / np.float32(0.25)), np.floor(v / np.float32(0.25)), 59)
    return (0.78 + 0.3 * fine) * (0.92 + 0.12 * coarse), None


def _glass(u: np.ndarray, v: np.ndarray) -> tuple[np.ndarray, None]:
    """Glass: its tint with bright diagonal reflection streaks."""
    s = (u + v) / np.float32(0.6)
    factor = np.full(len(u), 0.95, dtype=np.float32)
    factor[(s - np.floor(s)) < 0.15] = 1.35
    return factor, None


_MORTAR = np.array([205.0, 200.0, 190.0], dtype=np.float32)

#: texture name -> (painter, the colour of the points it replaces)
_PAINTERS = {
    "grain": (_grain, None),
    "tiles": (_tiles, None),
    "bricks": (_bricks, _MORTAR),
    "weave": (_weave, None),
    "speckle": (_speckle, None),
    "glass": (_glass, None),
}
if set(_PAINTERS) | {"plain"} != set(TEXTURES):
    raise RuntimeError(f"camera textures {sorted(_PAINTERS)} + plain do not cover the "
                       f"material textures {TEXTURES}; add a painter for each new texture")
