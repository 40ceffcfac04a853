"""What the context's views saw between a query's source and receiver.

A renderer that knows only poses behaves like a distance-only model: FS-RIR's error on our
scenes is 2 to 4 times larger where the straight path from source to receiver is free than where
it is blocked, and a per-scene lookup over distance plus that one bit beats it. Whether the path
is free is what the context's depth views can tell, and which views the agent collects is what
its policy controls. :func:`segment_sight` reads it off the views: it samples points along each
query's source-receiver segment at ear height (the camera's height) and asks each context view,
through the horizon row of its depth image, whether the point lies in front of the surface it
saw (seen free) or outside every field of view (unseen), and counts the surfaces the views saw
that cross the segment. Not in FS-RIR.
"""

from __future__ import annotations

import math

import torch

#: Sight features per query (see :func:`segment_sight`).
SIGHT_DIM = 4


def horizon_scan(depth: torch.Tensor, max_depth: float) -> torch.Tensor:
    """(..., H, W) z-depth images (m, 0 = nothing within range) -> (..., W): the depth along the
    horizon (the nearer of the two middle rows), misses read as ``max_depth``."""
    h = depth.shape[-2]
    rows = depth[..., (h - 1) // 2: h // 2 + 1, :]  # (..., 1 or 2, W)
    rows = torch.where(rows > 0, rows, torch.full_like(rows, max_depth))
    return rows.amin(dim=-2)


def segment_sight(ctx_pose: torch.Tensor, ctx_scan: torch.Tensor, ctx_mask: torch.Tensor,
                  q_src: torch.Tensor, q_rcv: torch.Tensor, *, points: int = 16,
                  margin: float = 0.3, width: float = 0.12, fov_deg: float = 90.0,
                  max_depth: float = 10.0) -> torch.Tensor:
    """(B, K, 4) per query: the fractions of its segment's points seen free and unseen by the
    context's views, whether a surface the views saw crosses the segment (1.0 or 0.0), and
    log(1 + the number of such surface points) / 4.

    A thin wall between source and receiver hides no sampled point (the points on both sides of
    it are seen free from one room or the other), so blockage is read from the surfaces
    themselves: every horizon pixel that hit something is a seen surface point, and one within
    ``width`` of the segment's interior crosses it.

    Args:
        ctx_pose: (B, C, 3) x, y, theta of each view (theta 0 faces +x).
        ctx_scan: (B, C, W) horizon depth of each view (:func:`horizon_scan`), column 0 left.
        ctx_mask: (B, C) True for real samples.
        q_src: (B, K, 2) query source xy; q_rcv: (B, K, 3) receiver x, y, theta.
        points: points sampled along each segment (at its interior, evenly spaced).
        margin: metres in front of a seen surface that still count as the surface.
        width: metres from the segment within which a seen surface point crosses it.
    """
    return combine_sight(*sight_parts(ctx_pose, ctx_scan, ctx_mask, q_src, q_rcv, points=points,
                                      margin=margin, width=width, fov_deg=fov_deg,
                                      max_depth=max_depth))


def sight_parts(ctx_pose: torch.Tensor, ctx_scan: torch.Tensor, ctx_mask: torch.Tensor,
                q_src: torch.Tensor, q_rcv: torch.Tensor, *, points: int = 16,
                margin: float = 0.3, width: float = 0.12, fov_deg: float = 90.0,
                max_depth: float = 10.0) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """What each view alone saw of each query's segment (arguments as :func:`segment_sight`):
    ``seen`` and ``free`` (B, K, S, C), whether view c sees segment point s and sees it in front
    of a surface, and ``crossings`` (B, K, C), its surface points that cross the segment.
    :func:`combine_sight` of them is :func:`segment_sight`; a view's parts depend on nothing
    but that view and the query, so a caller may keep them while a context grows."""
    b, c, w = ctx_scan.shape
    half = math.tan(math.radians(fov_deg) / 2.0)
    cos = torch.cos(ctx_pose[..., 2])  # (B, C)
    sin = torch.sin(ctx_pose[..., 2])
    a, e = q_src, q_rcv[..., :2]  # (B, K, 2)

    # seen free / unseen points along the segment
    t = (torch.arange(points, dtype=q_src.dtype, device=q_src.device) + 0.5) / points  # (S,)
    p = a[:, :, None, :] + t[None, None, :, None] * (e - a)[:, :, None, :]  # (B, K, S, 2)
    d = p[:, :, :, None, :] - ctx_pose[:, None, None, :, :2]  # (B, K, S, C, 2)
    cs, sn = cos[:, None, None, :], sin[:, None, None, :]  # (B, 1, 1, C)
    z = d[..., 0] * cs + d[..., 1] * sn  # along the optical axis
    right = d[..., 0] * sn - d[..., 1] * cs  # to the camera's right
    slope = right / z.clamp_min(1e-6)
    seen = (z > 0.05) & (z < max_depth) & (slope.abs() < half) & ctx_mask[:, None, None, :]
    col = ((slope / half + 1.0) * (w / 2.0)).floor().clamp(0, w - 1).long()  # (B, K, S, C)
    k, s = p.shape[1], p.shape[2]
    scan = ctx_scan[:, None, None, :, :].expand(b, k, s, c, w)
    surface = torch.gather(scan, -1, col[..., None])[..., 0]  # (B, K, S, C)
    free = seen & (z < surface - margin)  # (B, K, S, C)

    # surface points the views saw, and those that cross each segment
    slopes = ((torch.arange(w, dtype=ctx_scan.dtype, device=ctx_scan.device) + 0.5) / w * 2.0
              - 1.0) * half  # (W,) column 0 is the left
    lateral = ctx_scan * slopes  # (B, C, W) metres to the right
    hx = ctx_pose[..., :1] + ctx_scan * cos[..., None] + lateral * sin[..., None]
    hy = ctx_pose[..., 1:2] + ctx_scan * sin[..., None] - lateral * cos[..., None]
    hit = ((ctx_scan < max_depth - 1e-3) & ctx_mask[..., None]).reshape(b, 1, c * w)
    # x and y apart: a sum over a last axis of two is several times slower than the two terms
    ux, uy = (e - a)[..., 0:1], (e - a)[..., 1:2]  # (B, K, 1)
    rx = hx.reshape(b, 1, c * w) - a[..., 0:1]  # (B, K, C*W)
    ry = hy.reshape(b, 1, c * w) - a[..., 1:2]
    length2 = (ux * ux + uy * uy).clamp_min(1e-9)  # (B, K, 1)
    along = (rx * ux + ry * uy) / length2  # (B, K, C*W) position along the segment, 0..1
    ox, oy = rx - along * ux, ry - along * uy
    near = hit & (along > 0.0) & (along < 1.0) & (ox * ox + oy * oy < width * width)
    return seen, free, near.reshape(b, k, c, w).float().sum(-1)  # (B, K, C) crossings per view


def combine_sight(seen: torch.Tensor, free: torch.Tensor, crossings: torch.Tensor
                  ) -> torch.Tensor:
    """(B, K, 4) :func:`segment_sight` features from the per-view parts of :func:`sight_parts`
    (views on the last axis)."""
    count = crossings.sum(-1)  # (B, K)
    return torch.stack([free.any(dim=-1).float().mean(-1), (~seen.any(dim=-1)).float().mean(-1),
                        (count > 0).float(), torch.log1p(count) / 4.0], dim=-1)
