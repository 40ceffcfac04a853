"""Small residual CNN encoders (torchvision does not import in this environment).

:class:`ResNet` is the classic basic-block ResNet (He et al. 2016): a strided stem and max-pool,
then stages of basic blocks whose first block halves the resolution, then global average
pooling to one feature vector. ``widths=(64, 128, 256, 512), blocks=(2, 2, 2, 2), stem=7`` is
ResNet-18 (the encoder FS-RIR and ActiveRIR use); the CPU preset uses a narrow one-block-per-stage
version. The normalisation is a choice: BatchNorm as in the paper, or GroupNorm, which does not
couple the items of a batch (DD-PPO uses it, and it keeps a distributed step equal to a
single-process step on the whole batch).
"""

from __future__ import annotations

import torch
from torch import nn

NORMS = ("batch", "group", "none")


def norm2d(kind: str, channels: int) -> nn.Module:
    """A 2-D normalisation layer of the given kind over ``channels`` feature maps."""
    if kind == "batch":
        return nn.BatchNorm2d(channels)
    if kind == "group":
        # about 4 channels a group (at most 32 groups), so narrow layers still normalise
        groups = max(1, min(32, channels // 4))
        while channels % groups:
            groups -= 1
        return nn.GroupNorm(groups, channels)
    if kind == "none":
        return nn.Identity()
    raise ValueError(f"unknown norm {kind!r}; expected one of {NORMS}")


class BasicBlock(nn.Module):
    """Two 3x3 convolutions with a residual connection (a 1x1 projection when shapes change)."""

    def __init__(self, c_in: int, c_out: int, stride: int, norm: str) -> None:
        super().__init__()
        self.conv1 = nn.Conv2d(c_in, c_out, 3, stride=stride, padding=1, bias=False)
        self.norm1 = norm2d(norm, c_out)
        self.conv2 = nn.Conv2d(c_out, c_out, 3, padding=1, bias=False)
        self.norm2 = norm2d(norm, c_out)
        self.relu = nn.ReLU(inplace=True)
        self.shortcut: nn.Module = nn.Identity()
        if stride != 1 or c_in != c_out:
            self.shortcut = nn.Sequential(nn.Conv2d(c_in, c_out, 1, stride=stride, bias=False),
                                          norm2d(norm, c_out))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        h = self.relu(self.norm1(self.conv1(x)))
        h = self.norm2(self.conv2(h))
        return self.relu(h + self.shortcut(x))


class ResNet(nn.Module):
    """(N, in_channels, H, W) -> (N, widths[-1]) feature vectors.

    Stage i > 0 starts with a stride-2 block; a stage may have 0 blocks (the first one then
    only sets the stem's width)."""

    def __init__(self, in_channels: int, widths: tuple[int, ...], blocks: tuple[int, ...],
                 stem_kernel: int = 7, norm: str = "batch") -> None:
        super().__init__()
        if len(widths) != len(blocks) or not widths or min(blocks) < 0:
            raise ValueError(f"ResNet needs one block count per stage width, got widths {widths}"
                             f" and blocks {blocks}")
        self.out_dim = widths[-1]
        self.stem = nn.Sequential(
            nn.Conv2d(in_channels, widths[0], stem_kernel, stride=2, padding=stem_kernel // 2,
                      bias=False),
            norm2d(norm, widths[0]),
            nn.ReLU(inplace=True),
            nn.MaxPool2d(3, stride=2, padding=1),
        )
        layers: list[nn.Module] = []
        c_in = widths[0]
        for i, (w, n) in enumerate(zip(widths, blocks, strict=True)):
            for j in range(n):
                stride = 2 if (j == 0 and i > 0) else 1
                layers.append(BasicBlock(c_in, w, stride, norm))
                c_in = w
        self.stages = nn.Sequential(*layers)
        for m in self.modules():
            if isinstance(m, nn.Conv2d):
                nn.init.kaiming_normal_(m.weight, mode="fan_out", nonlinearity="relu")

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        h = self.stages(self.stem(x))  # (N, widths[-1], H / 2^(1 + stages), W / ...)
        return h.mean(dim=(-2, -1))  # (N, widths[-1])
