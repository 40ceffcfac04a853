"""Pose geometry and sinusoidal encodings shared by the renderers.

FS-RIR (Majumder et al. 2022) describes every sample and query by five numbers relative to the
first context pose: receiver dx, dy, source dx, dy and the heading difference. Positions are
rotated into the reference pose's frame (x ahead, y to its left), so the encoding does not
depend on where the scene's origin is or which way it faces. Each position number is encoded by
sin/cos at a list of frequencies (FS-RIR: 1, 0.1, 0.01, 0.001 per metre). The heading
difference is encoded with integer harmonics sin(k dθ), cos(k dθ) instead, which is periodic:
a linear frequency like 0.1 would make θ = π and θ = -π (the same heading; rounding decides
which one a difference of two grid headings lands on) encode differently.
"""

from __future__ import annotations

import math

import torch


def wrap_angle(theta: torch.Tensor) -> torch.Tensor:
    """Angles to [-π, π)."""
    return torch.remainder(theta + math.pi, 2 * math.pi) - math.pi


def to_frame(xy: torch.Tensor, ref: torch.Tensor) -> torch.Tensor:
    """Points (B, N, 2) in the frame of reference poses (B, 3): x ahead, y to the left."""
    c = torch.cos(ref[:, 2])[:, None]  # (B, 1)
    s = torch.sin(ref[:, 2])[:, None]
    d = xy - ref[:, None, :2]  # (B, N, 2)
    # rotate by -theta_ref
    return torch.stack([c * d[..., 0] + s * d[..., 1], -s * d[..., 0] + c * d[..., 1]], dim=-1)


def relative_pose5(src_xy: torch.Tensor, rcv: torch.Tensor, ref: torch.Tensor) -> torch.Tensor:
    """FS-RIR's five pose numbers (B, N, 5): receiver dx, dy, source dx, dy, dθ.

    Args:
        src_xy: (B, N, 2) source positions.
        rcv: (B, N, 3) receiver x, y, theta.
        ref: (B, 3) the reference pose (the first context sample's).
    """
    r = to_frame(rcv[..., :2], ref)  # (B, N, 2)
    s = to_frame(src_xy, ref)  # (B, N, 2)
    dtheta = wrap_angle(rcv[..., 2] - ref[:, None, 2])  # (B, N)
    return torch.cat([r, s, dtheta[..., None]], dim=-1)  # (B, N, 5)


def sinusoids(x: torch.Tensor, freqs: torch.Tensor) -> torch.Tensor:
    """(..., D) -> (..., D * 2 * len(freqs)): [sin(f0 x), cos(f0 x), sin(f1 x), ...] per number."""
    arg = x[..., None] * freqs  # (..., D, nf)
    enc = torch.stack([torch.sin(arg), torch.cos(arg)], dim=-1)  # (..., D, nf, 2)
    return enc.flatten(-3)  # (..., D * nf * 2)


def source_in_receiver_frame(src_xy: torch.Tensor, rcv: torch.Tensor) -> torch.Tensor:
    """(B, N, 2) distance (m) and bearing (rad, 0 = straight ahead, positive to the left) of
    each source as the receiver (x, y, theta) hears it."""
    d = src_xy - rcv[..., :2]
    dist = torch.linalg.vector_norm(d, dim=-1)
    bearing = wrap_angle(torch.atan2(d[..., 1], d[..., 0]) - rcv[..., 2])
    return torch.stack([dist, bearing], dim=-1)


class QueryGeometryEncoding(torch.nn.Module):
    """What a query's direct sound depends on, spelled out: the source-receiver distance (sin/cos
    at ``freqs``, log(d + 0.1) and 1 / (d + 0.5): the arrival time and the 1/r level) and the
    source's bearing in the receiver frame (harmonics: which ear faces it). The five pose numbers
    hold the same information, but a small network learns these nonlinear functions of them
    slowly, and the direct sound is what DRR measures."""

    def __init__(self, freqs: tuple[float, ...], harmonics: int) -> None:
        super().__init__()
        self.register_buffer("freqs", torch.tensor(freqs, dtype=torch.float32), persistent=False)
        self.register_buffer("harmonics", torch.arange(1, harmonics + 1, dtype=torch.float32),
                             persistent=False)
        self.out_dim = 2 * len(freqs) + 2 + 2 * harmonics

    def forward(self, src_xy: torch.Tensor, rcv: torch.Tensor) -> torch.Tensor:
        geo = source_in_receiver_frame(src_xy, rcv)  # (..., 2)
        dist, bearing = geo[..., :1], geo[..., 1:]
        return torch.cat([sinusoids(dist, self.freqs), torch.log(dist + 0.1),
                          1.0 / (dist + 0.5), sinusoids(bearing, self.harmonics)], dim=-1)


class PoseEncoding(torch.nn.Module):
    """Encodes the five relative pose numbers; ``out_dim`` = 4 * 2 * len(freqs) + 2 * harmonics."""

    def __init__(self, freqs: tuple[float, ...], heading_harmonics: int) -> None:
        super().__init__()
        self.register_buffer("freqs", torch.tensor(freqs, dtype=torch.float32), persistent=False)
        self.register_buffer("harmonics",
                             torch.arange(1, heading_harmonics + 1, dtype=torch.float32),
                             persistent=False)
        self.out_dim = 4 * 2 * len(freqs) + 2 * heading_harmonics

    def forward(self, pose5: torch.Tensor) -> torch.Tensor:
        pos = sinusoids(pose5[..., :4], self.freqs)  # (..., 4 * 2 * nf)
        head = sinusoids(pose5[..., 4:], self.harmonics)  # (..., 2 * nh)
        return torch.cat([pos, head], dim=-1)  # (..., out_dim)
