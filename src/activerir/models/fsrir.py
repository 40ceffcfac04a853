"""FS-RIR, the few-shot transformer renderer (Majumder et al., NeurIPS 2022) ActiveRIR uses.

Each context sample gives two tokens: a visual one (a ResNet on RGB/255 + depth) and an echo
one (a ResNet on the echo's 2-channel log-magnitude spectrogram); each token is the
concatenation [feature | pose encoding | learned modality tag] projected to ``d_model``. Poses
are relative to the first context pose (see :mod:`activerir.models.encoding`). A transformer
encoder builds the acoustic context; each query pose becomes a token that a transformer
decoder lets attend to the context and to itself only (a diagonal self-attention mask), so
queries are independent and any number of them can be predicted in one pass with the encoder
run once. A transposed-convolution decoder turns each query token into a 2 x F x T
spectrogram read as log magnitude.

Two presets of one config: ``paper`` (ResNet-18 encoders, d_model 1024, 6 + 6 layers, the
paper's 256 x 259 spectrograms, 128 x 128 images) and ``cpu`` (default; small enough to be the
inner loop of the RL reward and to train on 2 cores). ``tiny`` is for tests. ``cpu-lite``
(beyond the paper) is the cpu renderer at a fraction of its prediction cost: a basis decoder
(:class:`BasisDecoder`) in place of the convolutions, and encoders that read pooled echoes and
views; it is distilled from a trained cpu renderer (:mod:`activerir.training.distill`).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from activerir.acoustics.spectrogram import get_profile, log_mag
from activerir.data.acoustic_model import Context, Queries
from activerir.models.encoding import PoseEncoding, QueryGeometryEncoding, relative_pose5
from activerir.models.resnet import NORMS, ResNet, norm2d
from activerir.models.sight import SIGHT_DIM, horizon_scan, segment_sight

VISUAL, ECHO = 0, 1  # modality tag indices


@dataclass(frozen=True)
class FSRIRConfig:
    """Architecture of an FS-RIR renderer (defaults: the ``cpu`` preset)."""

    preset: str = "cpu"
    """name of the preset this config came from (recorded in checkpoints)"""
    spec_profile: str = "cpu"
    """spectrogram profile of the echoes it reads and the spectrograms it predicts"""
    image_size: int = 64
    """square side the RGB-D views are resized to (area interpolation)"""
    max_depth: float = 10.0
    """depth is divided by this (m), putting typical indoor depth in [0, 1]"""
    use_visual: bool = True
    """False drops the visual tokens (an echo-only renderer)"""
    enc_widths: tuple[int, ...] = (16, 32, 64, 128)
    """ResNet stage widths of the visual and echo encoders"""
    enc_blocks: tuple[int, ...] = (0, 1, 1, 1)
    """basic blocks per ResNet stage (0 in the first: the stem's output goes straight to the
    strided second stage; the full-resolution stage was half the CPU encoder time)"""
    enc_stem_kernel: int = 5
    """ResNet stem kernel (7 in ResNet-18)"""
    norm: str = "group"
    """normalisation in the CNNs: batch, group (batch-independent; for DDP) or none"""
    d_model: int = 128
    """transformer width"""
    n_heads: int = 4
    """attention heads"""
    enc_layers: int = 2
    """transformer encoder layers"""
    dec_layers: int = 2
    """transformer decoder layers"""
    ffn: int = 256
    """transformer feed-forward width"""
    dropout: float = 0.0
    """transformer dropout"""
    pose_freqs: tuple[float, ...] = (4.0, 2.0, 1.0, 0.5, 0.25)
    """sin/cos frequencies (rad per metre) of the four relative position numbers"""
    heading_harmonics: int = 4
    """sin(k dθ), cos(k dθ) for k = 1..this encode the heading difference"""
    tag_dim: int = 8
    """size of the learned modality tag"""
    query_geometry: bool = True
    """also encode each query's source distance and bearing from the receiver
    (:class:`~activerir.models.encoding.QueryGeometryEncoding`); not in FS-RIR, which gives
    the decoder the five relative pose numbers only. Checkpoints from before this field load
    with False"""
    context_sight: bool = True
    """also give each query what the context's depth views saw along its source-receiver
    segment: fractions seen free, hidden and unseen, and whether the line of sight was seen
    clear (:func:`~activerir.models.sight.segment_sight`); not in FS-RIR. Needs the visual
    input. Checkpoints from before this field load with False"""
    sight_points: int = 16
    """points sampled along each query's segment for ``context_sight``"""
    query_locality: bool = True
    """bias each query's cross-attention by its distances to each context sample: per head,
    minus a learned weight times the source's and the receiver's distance (m) to the sample's
    position (:class:`LocalityBias`), so a query can learn to listen to the samples taken near
    it. Zero at initialisation, so a checkpoint without it warm-starts unchanged. Not in
    FS-RIR. Checkpoints from before this field load with False"""
    dec_start: tuple[int, int] = (8, 5)
    """(freq, time) grid the spectrogram decoder starts from"""
    dec_channels: tuple[int, ...] = (32, 16, 8)
    """decoder channels at the start grid and after each x2 transposed convolution (the
    decoder runs once per query: it is most of the prediction time)"""
    dec_norm: str | None = None
    """normalisation in the spectrogram decoder (None: as ``norm``); none is the fastest on CPUs"""
    dec_out_kernel: int = 3
    """kernel of the last convolution (to 2 channels, or 2 r^2 before the sub-pixel shuffle)"""
    dec_out_upsample: int = 4
    """r: the last convolution is a sub-pixel one (Shi et al. 2016) upsampling x r; 1 = plain.
    On CPUs a x4 sub-pixel convolution costs a fraction of two more transposed convolutions"""
    early_frames: int = 8
    """a linear head adds a correction to the first this many frames of the log magnitude
    (0: none). The transposed convolutions start from a grid a few cells wide, too coarse in
    time for the sharp onset of the direct sound that DRR measures; the head is zero at
    initialisation, so a checkpoint without it warm-starts unchanged. Not in FS-RIR"""
    out_bias_init: float = -6.0
    """initial output log magnitude (about a typical RIR bin's), so training starts near data"""
    dec_basis: int = 0
    """0: the convolutional spectrogram decoder above. R > 0: a basis decoder
    (:class:`BasisDecoder`): each query's log magnitude is a learned mean plus R learned basis
    spectrograms weighted by a small MLP of its token, a fraction of the convolutions' cost
    (the cpu renderer's outputs are 64-dimensional: BENCHMARKS.md, fsrir-cpu v1). Not in FS-RIR"""
    dec_basis_hidden: int = 256
    """hidden width of the basis decoder's MLP"""
    echo_pool: int = 1
    """the echo encoder reads the log-magnitude spectrogram average-pooled by this factor in
    frequency and time (1: as is); the encoder's cost falls with the square. Not in FS-RIR"""
    visual_pool: int = 1
    """the visual encoder reads the views at ``image_size // visual_pool`` (area resize);
    context sight still reads depth at ``image_size``. Not in FS-RIR"""

    def __post_init__(self) -> None:
        get_profile(self.spec_profile)  # raises with the known names
        if self.d_model % self.n_heads:
            raise ValueError(f"d_model {self.d_model} must be divisible by n_heads {self.n_heads}")
        if self.norm not in NORMS or self.dec_norm not in (None, *NORMS):
            raise ValueError(f"norm {self.norm!r} and dec_norm {self.dec_norm!r} must be one of "
                             f"{NORMS} (dec_norm may also be None: as norm)")
        if len(self.enc_widths) != len(self.enc_blocks):
            raise ValueError(f"enc_widths {self.enc_widths} and enc_blocks {self.enc_blocks} "
                             "need one entry per stage")
        if self.context_sight and not self.use_visual:
            raise ValueError("context_sight reads the context's depth views: it needs "
                             "use_visual=True")
        if self.dec_basis < 0 or self.dec_basis_hidden < 1 or self.echo_pool < 1 \
                or self.visual_pool < 1 or self.image_size % self.visual_pool:
            raise ValueError(f"dec_basis {self.dec_basis} must be >= 0, dec_basis_hidden "
                             f"{self.dec_basis_hidden}, echo_pool {self.echo_pool} and "
                             f"visual_pool {self.visual_pool} >= 1, and visual_pool must divide "
                             f"image_size {self.image_size}")
        if len(self.dec_channels) < 1 or self.dec_out_upsample < 1:
            raise ValueError(f"dec_channels {self.dec_channels} needs the start channels and "
                             f"dec_out_upsample {self.dec_out_upsample} must be >= 1")

    @property
    def spec_shape(self) -> tuple[int, int, int]:
        return get_profile(self.spec_profile).shape

    @classmethod
    def preset_config(cls, name: str, **overrides: object) -> FSRIRConfig:
        """The named preset (``paper``, ``cpu``, ``cpu-lite``, ``tiny`` or ``tiny-lite``),
        with field overrides."""
        presets = {
            "cpu": {},
            "paper": dict(spec_profile="paper", image_size=128, enc_widths=(64, 128, 256, 512),
                          enc_blocks=(2, 2, 2, 2), enc_stem_kernel=7, norm="batch", d_model=1024,
                          n_heads=8, enc_layers=6, dec_layers=6, ffn=2048, dropout=0.1,
                          pose_freqs=(1.0, 0.1, 0.01, 0.001), heading_harmonics=4,
                          dec_start=(4, 4), dec_channels=(64, 64, 64, 32, 32, 16, 16),
                          dec_out_kernel=3, dec_out_upsample=1, query_geometry=False,
                          early_frames=0, context_sight=False, query_locality=False),
            # beyond the paper: the cpu renderer at a fraction of its prediction cost
            # (issue 8's 20 ms target), distilled from it (activerir distill-renderer)
            "cpu-lite": dict(dec_basis=64, echo_pool=2, visual_pool=2, early_frames=0),
            "tiny": dict(image_size=32, enc_widths=(8, 16), enc_blocks=(1, 1), enc_stem_kernel=3,
                         d_model=32, n_heads=2, enc_layers=1, dec_layers=1, ffn=64,
                         dec_channels=(16, 8, 8)),
        }
        presets["tiny-lite"] = {**presets["tiny"], **presets["cpu-lite"], "dec_basis": 8,
                                "dec_basis_hidden": 32}
        if name not in presets:
            raise ValueError(f"unknown FS-RIR preset {name!r}; known: {', '.join(presets)}")
        return cls(preset=name, **{**presets[name], **overrides})  # type: ignore[arg-type]


def prepare_images(rgb: np.ndarray | torch.Tensor, depth: np.ndarray | torch.Tensor, size: int,
                   max_depth: float = 10.0) -> torch.Tensor:
    """Views as network input: uint8 rgb (..., H, W, 3) and depth (..., H, W) metres ->
    (..., 4, size, size) float32, channels r, g, b in [0, 1] and depth / max_depth."""
    rgb_t = torch.as_tensor(rgb)
    depth_t = torch.as_tensor(depth, dtype=torch.float32)
    if rgb_t.shape[-1] != 3 or rgb_t.shape[:-1] != depth_t.shape:
        raise ValueError(f"rgb must be (..., H, W, 3) and depth (..., H, W) with the same H, W; "
                         f"got {tuple(rgb_t.shape)} and {tuple(depth_t.shape)}")
    lead, (h, w) = rgb_t.shape[:-3], rgb_t.shape[-3:-1]
    x = torch.cat([rgb_t.to(torch.float32).movedim(-1, -3) / 255.0,
                   (depth_t / max_depth)[..., None, :, :]], dim=-3)  # (..., 4, H, W)
    if (h, w) != (size, size):
        x = F.interpolate(x.reshape(-1, 4, h, w), size=(size, size), mode="area")
        x = x.reshape(*lead, 4, size, size)
    return x


#: for output phase a (row or column 2m + a) of a kernel-4 stride-2 padding-1 transposed
#: convolution, the kernel tap read at input offset e = -1, 0, +1 from m (None: no tap)
_PHASE_TAPS = ((3, 1, None), (None, 2, 0))


def subpixel_weight(w: torch.Tensor) -> torch.Tensor:
    """A ConvTranspose2d weight (C_in, C_out, 4, 4) (stride 2, padding 1) as the weight
    (4 C_out, C_in, 3, 3) of a padding-1 convolution whose output, pixel-shuffled by 2, is the
    transposed convolution's: output row 2m + a sums input rows m + e with tap
    ``_PHASE_TAPS[a][e + 1]`` (and likewise for columns)."""
    c_in, c_out = w.shape[:2]
    out = w.new_zeros(c_out, 2, 2, c_in, 3, 3)  # (o, a, b, c, ey, ex): pixel_shuffle order
    for a in range(2):
        for b in range(2):
            for ey, ky in enumerate(_PHASE_TAPS[a]):
                for ex, kx in enumerate(_PHASE_TAPS[b]):
                    if ky is not None and kx is not None:
                        out[:, a, b, :, ey, ex] = w[:, :, ky, kx].T  # (C_out, C_in)
    return out.reshape(4 * c_out, c_in, 3, 3).contiguous(memory_format=torch.channels_last)


class SpecDecoder(nn.Module):
    """(N, d_model) tokens -> (N, 2, F, T) log magnitude: a linear map to a small grid, then
    x2 transposed convolutions (kernel 4) with norm + ReLU, then a convolution to 2 channels
    (optionally sub-pixel, upsampling x r), cropped (or edge-padded) to F x T."""

    def __init__(self, cfg: FSRIRConfig) -> None:
        super().__init__()
        _, self.n_freq, self.n_frames = cfg.spec_shape
        self.start = cfg.dec_start
        c0 = cfg.dec_channels[0]
        self.fc = nn.Linear(cfg.d_model, c0 * cfg.dec_start[0] * cfg.dec_start[1])
        ups: list[nn.Module] = []
        for c_in, c_out in zip(cfg.dec_channels[:-1], cfg.dec_channels[1:], strict=True):
            ups += [nn.ConvTranspose2d(c_in, c_out, 4, stride=2, padding=1, bias=False),
                    norm2d(cfg.dec_norm or cfg.norm, c_out), nn.ReLU(inplace=True)]
        self.ups = nn.Sequential(*ups)
        k, r = cfg.dec_out_kernel, cfg.dec_out_upsample
        self.r = r
        self.out = nn.Conv2d(cfg.dec_channels[-1], 2 * r * r, k, padding=k // 2)
        nn.init.constant_(self.out.bias, cfg.out_bias_init)
        scale = 2 ** (len(cfg.dec_channels) - 1) * r
        self.grid = (cfg.dec_start[0] * scale, cfg.dec_start[1] * scale)
        if self.grid[0] < self.n_freq:
            raise ValueError(f"decoder grid {self.grid} has fewer than {self.n_freq} frequency "
                             "rows: enlarge dec_start or add a dec_channels entry")
        self.n_early = min(cfg.early_frames, self.n_frames)
        self.early = None
        if self.n_early:
            self.early = nn.Linear(cfg.d_model, 2 * self.n_freq * self.n_early)
            nn.init.zeros_(self.early.weight)
            nn.init.zeros_(self.early.bias)

    def _subpixel_weights(self) -> list[torch.Tensor]:
        """Each x2 transposed convolution's weight as a 3x3 convolution to 4 C_out channels
        (cached until the weights change), for :meth:`_ups_subpixel`."""
        deconvs = [m for m in self.ups if isinstance(m, nn.ConvTranspose2d)]
        key = tuple((m.weight.data_ptr(), m.weight._version) for m in deconvs)
        if getattr(self, "_subpixel_key", None) != key:
            self._subpixel = [subpixel_weight(m.weight.detach()) for m in deconvs]
            self._subpixel_key = key
        return self._subpixel

    def _ups_subpixel(self, h: torch.Tensor) -> torch.Tensor:
        """``self.ups(h)`` computed with each transposed convolution (kernel 4, stride 2,
        padding 1) as a 3x3 convolution to 4 C_out channels and a x2 pixel shuffle: the same
        sums (up to rounding); on CPUs oneDNN's transposed convolutions are slow at these
        sizes (1.2 to 1.5x on the upsampling alone at one thread; no visible gain on a whole
        prediction on a loaded machine: BENCHMARKS.md, issue 9)."""
        weights = iter(self._subpixel_weights())
        for m in self.ups:
            if isinstance(m, nn.ConvTranspose2d):
                h = F.pixel_shuffle(F.conv2d(h, next(weights), padding=1), 2)  # (N, C, 2f, 2t)
                h = h.contiguous(memory_format=torch.channels_last)
            else:
                h = m(h)
        return h

    def forward(self, tokens: torch.Tensor) -> torch.Tensor:
        n, r = tokens.shape[0], self.r
        h = F.relu(self.fc(tokens)).view(n, -1, *self.start)  # (N, c0, f0, t0)
        h = h.contiguous(memory_format=torch.channels_last)  # oneDNN's fast layout on CPU
        # without autograd (prediction: the reward, evaluation) the faster equivalent
        ups = self._ups_subpixel if not torch.is_grad_enabled() else self.ups
        h = self.out(ups(h))  # (N, 2 r^2, f, t), f = f0 2^n
        # sub-pixel shuffle (as nn.PixelShuffle: channel c r^2 + i r + j -> pixel
        # (r f + i, r t + j))
        # done by hand so only the columns that survive the crop are copied
        f, t = h.shape[-2:]
        keep_t = min(t, -(-self.n_frames // r))
        h = h.permute(0, 2, 3, 1)[:, :, :keep_t]  # (N, f, t', 2 r^2): a view when channels_last
        h = h.reshape(n, f, keep_t, 2, r, r).permute(0, 3, 1, 4, 2, 5)  # (N, 2, f, r, t', r)
        h = h.reshape(n, 2, f * r, keep_t * r)[:, :, : self.n_freq, : self.n_frames]
        if h.shape[-1] < self.n_frames:  # the paper's 256-wide grid is 3 frames short of 259
            h = F.pad(h, (0, self.n_frames - h.shape[-1], 0, 0), mode="replicate")
        h = h.contiguous()  # (N, 2, F, T)
        if self.early is not None:
            e = self.n_early
            h[..., :e] += self.early(tokens).view(n, 2, self.n_freq, e)
        return h


class BasisDecoder(nn.Module):
    """(N, d_model) tokens -> (N, 2, F, T) log magnitude: a learned mean spectrogram plus R
    learned basis spectrograms, weighted by a two-hidden-layer MLP of the token (not in FS-RIR).

    One matrix product per batch of queries in place of a stack of convolutions per query.
    :meth:`init_from_outputs` sets the mean and basis to the principal components of example
    outputs (a teacher's), so distillation starts from the right subspace.
    """

    def __init__(self, cfg: FSRIRConfig) -> None:
        super().__init__()
        self.shape = cfg.spec_shape
        n, r, h = int(np.prod(self.shape)), cfg.dec_basis, cfg.dec_basis_hidden
        self.coef = nn.Sequential(nn.Linear(cfg.d_model, h), nn.ReLU(inplace=True),
                                  nn.Linear(h, h), nn.ReLU(inplace=True), nn.Linear(h, r))
        self.mean = nn.Parameter(torch.full((n,), float(cfg.out_bias_init)))
        self.basis = nn.Parameter(torch.randn(r, n) / np.sqrt(n))

    def forward(self, tokens: torch.Tensor) -> torch.Tensor:
        out = torch.addmm(self.mean, self.coef(tokens), self.basis)  # (N, F * T * 2)
        return out.view(tokens.shape[0], *self.shape)

    def exp_l1(self, tokens: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
        """(N,) float64 mean |exp(forward(tokens)) - target| of each token's output against
        linear magnitudes ``target`` (N, 2, F, T): the STFT L1 straight from the tokens, in
        place in one buffer (equal to scoring :meth:`forward` up to float32 summation)."""
        out = torch.mm(self.coef(tokens), self.basis).add_(self.mean)  # (N, F * T * 2)
        out.exp_().sub_(target.reshape(out.shape)).abs_()
        return out.sum(-1).double() / out.shape[1]

    @torch.no_grad()
    def init_from_outputs(self, log_mag: torch.Tensor) -> torch.Tensor:
        """Mean and basis from example outputs (M, 2, F, T) (M >= R): the mean and the top R
        principal directions, each scaled by its component's standard deviation, so unit
        coefficients are typical. Returns the (M, R) coefficients of the examples."""
        y = log_mag.reshape(log_mag.shape[0], -1).float()
        r = self.basis.shape[0]
        if y.shape[0] < r:
            raise ValueError(f"{y.shape[0]} example outputs for a basis of {r}: give at least R")
        mu = y.mean(0)
        # randomized SVD (Halko et al. 2011): a full one of tens of thousands of examples
        # by 16,640 bins takes minutes and gigabytes; the top R are all that is needed
        q = min(r + 16, *y.shape)
        _, s, v = torch.svd_lowrank(y - mu, q=q, niter=4)  # v: (n, q)
        v = v[:, :r].T  # (R, n)
        scale = (s[:r] / np.sqrt(max(y.shape[0] - 1, 1))).clamp_min(1e-6)  # (R,)
        self.mean.copy_(mu)
        self.basis.copy_(v * scale[:, None])
        return (y - mu) @ v.T / scale


class LocalityBias(nn.Module):
    """Additive cross-attention logits from query-to-sample distances (not in FS-RIR).

    For head h, query k and context sample c: ``-(w_h0 d(src_k, x_c) + w_h1 d(rcv_k, x_c))``
    with ``x_c`` the sample's position; the same for every modality token of the sample. The
    weights start at zero (no bias), and training may make them either sign. They are stored
    divided by ``SCALE``: Adam moves a parameter by about the learning rate per step whatever
    its gradient, and at the renderer's 1e-4 a weight of order 1 per metre would take 10,000
    steps (measured: 0.01 after 119 steps unscaled).
    """

    SCALE = 50.0

    def __init__(self, n_heads: int) -> None:
        super().__init__()
        self.n_heads = n_heads
        self.weight = nn.Parameter(torch.zeros(n_heads, 2))

    def forward(self, ctx_pose: torch.Tensor, q_src: torch.Tensor, q_rcv: torch.Tensor,
                modalities: int) -> torch.Tensor:
        """(B, C, 3) / (B, K, 2) / (B, K, 3) -> (B, H, K, M*C) logits to add."""
        xy = ctx_pose[..., :2]
        d_src = torch.cdist(q_src, xy)  # (B, K, C)
        d_rcv = torch.cdist(q_rcv[..., :2], xy)  # (B, K, C)
        w = self.SCALE * self.weight[None, :, :, None, None]  # (1, H, 2, 1, 1) per metre
        bias = -(w[:, :, 0] * d_src[:, None] + w[:, :, 1] * d_rcv[:, None])  # (B, H, K, C)
        return bias.repeat(1, 1, 1, modalities)  # (B, H, K, M*C), modality-major like memory


class FSRIR(nn.Module):
    """The FS-RIR renderer; :meth:`predict` implements the AcousticModel protocol."""

    def __init__(self, config: FSRIRConfig | None = None) -> None:
        super().__init__()
        cfg = config or FSRIRConfig()
        self.config = cfg
        self.spec_profile = cfg.spec_profile
        self.pose_enc = PoseEncoding(cfg.pose_freqs, cfg.heading_harmonics)
        feat = cfg.enc_widths[-1]
        self.visual_enc = (ResNet(4, cfg.enc_widths, cfg.enc_blocks, cfg.enc_stem_kernel, cfg.norm)
                           if cfg.use_visual else None)
        self.echo_enc = ResNet(2, cfg.enc_widths, cfg.enc_blocks, cfg.enc_stem_kernel, cfg.norm)
        self.tags = nn.Embedding(2, cfg.tag_dim)
        self.ctx_proj = nn.Linear(feat + self.pose_enc.out_dim + cfg.tag_dim, cfg.d_model)
        self.query_geo = (QueryGeometryEncoding(cfg.pose_freqs, cfg.heading_harmonics)
                          if cfg.query_geometry else None)
        q_dim = self.pose_enc.out_dim + (self.query_geo.out_dim if self.query_geo else 0)
        q_dim += SIGHT_DIM if cfg.context_sight else 0
        self.query_proj = nn.Linear(q_dim, cfg.d_model)
        enc_layer = nn.TransformerEncoderLayer(cfg.d_model, cfg.n_heads, cfg.ffn, cfg.dropout,
                                               batch_first=True)
        self.encoder = nn.TransformerEncoder(enc_layer, cfg.enc_layers,
                                             norm=nn.LayerNorm(cfg.d_model),
                                             enable_nested_tensor=False)
        dec_layer = nn.TransformerDecoderLayer(cfg.d_model, cfg.n_heads, cfg.ffn, cfg.dropout,
                                               batch_first=True)
        self.decoder = nn.TransformerDecoder(dec_layer, cfg.dec_layers,
                                             norm=nn.LayerNorm(cfg.d_model))
        self.spec_decoder: nn.Module = BasisDecoder(cfg) if cfg.dec_basis else SpecDecoder(cfg)
        self.locality = LocalityBias(cfg.n_heads) if cfg.query_locality else None
        self.to(memory_format=torch.channels_last)  # conv weights; CPU convs are 2-4x faster

    def warm_start_additions(self) -> set[str]:
        """Parameters that are no-ops at initialisation (zero-initialised additive heads): a
        checkpoint that lacks them can warm-start this model unchanged."""
        added = set()
        if getattr(self.spec_decoder, "early", None) is not None:
            added |= {"spec_decoder.early.weight", "spec_decoder.early.bias"}
        if self.locality is not None:
            added.add("locality.weight")
        return added

    # ----------------------------------------------------------------------------- training API
    def forward(self, ctx_rgbd: torch.Tensor | None, ctx_echo: torch.Tensor,
                ctx_pose: torch.Tensor, ctx_mask: torch.Tensor, q_src: torch.Tensor,
                q_rcv: torch.Tensor) -> torch.Tensor:
        """Batched prediction of log-magnitude spectrograms.

        Args:
            ctx_rgbd: (B, C, 4, H, W) views from :func:`prepare_images` (resized here if H, W
                differ from the preset's); may be None when ``use_visual`` is False.
            ctx_echo: (B, C, 2, F, T) echo log magnitudes (:func:`log_mag`).
            ctx_pose: (B, C, 3) x, y, theta of each sample (scene frame).
            ctx_mask: (B, C) bool, True for real samples; padding must come after them, so
                sample 0 (the pose reference) is always real.
            q_src: (B, K, 2) query source xy.
            q_rcv: (B, K, 3) query receiver x, y, theta.

        Returns:
            (B, K, 2, F, T) predicted log magnitude.
        """
        cfg = self.config
        b, c = ctx_mask.shape
        k = q_src.shape[1]
        spec = cfg.spec_shape
        if tuple(ctx_echo.shape) != (b, c, *spec):
            raise ValueError(f"ctx_echo must be (B, C, {spec}) for spectrogram profile "
                             f"{cfg.spec_profile!r}, got {tuple(ctx_echo.shape)}")
        if tuple(ctx_pose.shape) != (b, c, 3) or tuple(q_rcv.shape) != (b, k, 3) \
                or tuple(q_src.shape) != (b, k, 2):
            raise ValueError(f"poses must be ctx (B, C, 3), q_src (B, K, 2), q_rcv (B, K, 3); got "
                             f"{tuple(ctx_pose.shape)}, {tuple(q_src.shape)}, "
                             f"{tuple(q_rcv.shape)}")
        if not bool(ctx_mask[:, 0].all()):
            raise ValueError("every batch item needs at least one context sample, at index 0 "
                             f"(ctx_mask[:, 0] = {ctx_mask[:, 0].tolist()})")
        memory, pad = self.encode_context(ctx_rgbd, ctx_echo, ctx_pose, ctx_mask)
        sight = None
        if cfg.context_sight:
            if ctx_rgbd is None:
                raise ValueError("this renderer reads what its context saw: pass ctx_rgbd")
            depth = ctx_rgbd[:, :, 3].float() * cfg.max_depth  # (B, C, H, W) metres
            sight = self.context_sight(ctx_pose, depth, ctx_mask, q_src, q_rcv)
        return self.decode_queries(memory, pad, ctx_pose[:, 0], q_src, q_rcv, sight, ctx_pose)

    def context_sight(self, ctx_pose: torch.Tensor, ctx_depth: torch.Tensor,
                      ctx_mask: torch.Tensor, q_src: torch.Tensor, q_rcv: torch.Tensor
                      ) -> torch.Tensor:
        """(B, K, SIGHT_DIM) :meth:`query_sight` from the context's depth views (B, C, H, W)
        in metres, area-resized to the preset's image size first (as :func:`prepare_images`
        resizes what the visual encoder sees)."""
        b, c, h, w = ctx_depth.shape
        scan = self.view_scans(ctx_depth.reshape(b * c, h, w)).view(b, c, -1)  # (B, C, W)
        return self.query_sight(ctx_pose, scan, ctx_mask, q_src, q_rcv)

    def view_scans(self, depth: torch.Tensor) -> torch.Tensor:
        """(V, W) horizon scans of depth views (V, H, W) in metres, area-resized to the
        preset's image size first (as :func:`prepare_images` resizes what the visual encoder
        sees)."""
        cfg = self.config
        v, h, w = depth.shape
        size = cfg.image_size
        if (h, w) != (size, size):
            depth = F.interpolate(depth.reshape(v, 1, h, w), size=(size, size),
                                  mode="area").view(v, size, size)
        return horizon_scan(depth, cfg.max_depth)

    def query_sight(self, ctx_pose: torch.Tensor, ctx_scan: torch.Tensor, ctx_mask: torch.Tensor,
                    q_src: torch.Tensor, q_rcv: torch.Tensor) -> torch.Tensor:
        """(B, K, SIGHT_DIM) what the context saw along each query's segment (``ctx_scan``
        (B, C, W) from :func:`~activerir.models.sight.horizon_scan`)."""
        cfg = self.config
        return segment_sight(ctx_pose, ctx_scan, ctx_mask, q_src, q_rcv,
                             points=cfg.sight_points, max_depth=cfg.max_depth)

    def encode_features(self, ctx_rgbd: torch.Tensor | None, ctx_echo: torch.Tensor
                        ) -> dict[str, torch.Tensor]:
        """Per-sample CNN features of real samples only: (V, ...) inputs -> {"echo": (V, feat),
        "visual": (V, feat)}. They depend on nothing but their own sample (GroupNorm, or
        BatchNorm in eval mode), so a caller may cache them while a context grows."""
        cfg = self.config
        out = {"echo": self.echo_enc(echo_input(cfg, ctx_echo))}
        if self.visual_enc is not None:
            if ctx_rgbd is None:
                raise ValueError("this renderer uses visual tokens: pass ctx_rgbd")
            out["visual"] = self.visual_enc(visual_input(cfg, ctx_rgbd))
        return out

    def encode_context(self, ctx_rgbd: torch.Tensor | None, ctx_echo: torch.Tensor | None,
                       ctx_pose: torch.Tensor, ctx_mask: torch.Tensor,
                       features: dict[str, torch.Tensor] | None = None,
                       ) -> tuple[torch.Tensor, torch.Tensor]:
        """The transformer encoder's memory (B, M*C, d) and its padding mask (B, M*C), True =
        padding. ``features`` (from :meth:`encode_features` on the real samples, in mask order)
        skips the CNNs; ctx_rgbd and ctx_echo may then be None."""
        b, c = ctx_mask.shape
        valid = ctx_mask.reshape(b * c)  # (B*C,)
        if features is None:
            spec = self.config.spec_shape
            rgbd = None
            if self.visual_enc is not None:
                if ctx_rgbd is None:
                    raise ValueError("this renderer uses visual tokens: pass ctx_rgbd")
                if ctx_rgbd.shape[:3] != (b, c, 4):
                    raise ValueError(f"ctx_rgbd must be (B, C, 4, H, W), got "
                                     f"{tuple(ctx_rgbd.shape)}")
                rgbd = ctx_rgbd.reshape(b * c, 4, *ctx_rgbd.shape[-2:])[valid]  # (V, 4, H, W)
            # only real samples go through the CNNs (padding would cost time and, with
            # BatchNorm, shift the batch statistics)
            if ctx_echo is None:
                raise ValueError("pass ctx_echo or the precomputed features")
            features = self.encode_features(rgbd, ctx_echo.reshape(b * c, *spec)[valid])
        ref = ctx_pose[:, 0]  # (B, 3)
        pose_enc = self.pose_enc(relative_pose5(ctx_pose[..., :2], ctx_pose, ref))  # (B, C, P)
        tokens = [self._tokens(features["echo"], valid, pose_enc, ECHO)]  # (B, C, d)
        if self.visual_enc is not None:
            tokens.insert(0, self._tokens(features["visual"], valid, pose_enc, VISUAL))
        ctx = torch.cat(tokens, dim=1)  # (B, M*C, d), M modalities
        pad = ~ctx_mask.repeat(1, len(tokens))  # (B, M*C) True = ignore
        return self.encoder(ctx, src_key_padding_mask=pad), pad  # (B, M*C, d)

    def decode_queries(self, memory: torch.Tensor, pad: torch.Tensor, ref: torch.Tensor,
                       q_src: torch.Tensor, q_rcv: torch.Tensor,
                       sight: torch.Tensor | None = None,
                       ctx_pose: torch.Tensor | None = None) -> torch.Tensor:
        """(B, K, 2, F, T) log magnitude for queries (B, K, 2) / (B, K, 3) against an encoded
        context; ``ref`` (B, 3) is the first context pose; ``sight`` (B, K, SIGHT_DIM) from
        :meth:`query_sight` when the config has ``context_sight``; ``ctx_pose`` (B, C, 3) the
        context's poses when it has ``query_locality``."""
        h = self.query_tokens(memory, pad, ref, q_src, q_rcv, sight, ctx_pose)
        b, k = q_src.shape[:2]
        out = self.spec_decoder(h.reshape(b * k, -1))  # (B*K, 2, F, T)
        return out.view(b, k, *self.config.spec_shape)

    def query_tokens(self, memory: torch.Tensor, pad: torch.Tensor, ref: torch.Tensor,
                     q_src: torch.Tensor, q_rcv: torch.Tensor,
                     sight: torch.Tensor | None = None,
                     ctx_pose: torch.Tensor | None = None) -> torch.Tensor:
        """(B, K, d) the transformer decoder's output per query, before the spectrogram
        decoder (arguments as :meth:`decode_queries`)."""
        b, k = q_src.shape[:2]
        q_in = self.pose_enc(relative_pose5(q_src, q_rcv, ref))  # (B, K, P)
        if self.query_geo is not None:
            q_in = torch.cat([q_in, self.query_geo(q_src, q_rcv)], dim=-1)  # (B, K, P + G)
        if self.config.context_sight:
            if sight is None or tuple(sight.shape) != (b, k, SIGHT_DIM):
                raise ValueError(f"this renderer reads what its context saw: pass sight "
                                 f"(B, K, {SIGHT_DIM}) = {(b, k, SIGHT_DIM)} from query_sight, "
                                 f"got {None if sight is None else tuple(sight.shape)}")
            q_in = torch.cat([q_in, sight.to(q_in.dtype)], dim=-1)  # (B, K, P + G + 4)
        q = self.query_proj(q_in)  # (B, K, d)
        # each query may attend to itself only: no query-query interaction
        if self.locality is None:
            mask = ~pad[:, None, None, :]  # (B, 1, 1, M*C) True = attend
        else:
            if ctx_pose is None or ctx_pose.shape[0] != b or \
                    pad.shape[1] % max(ctx_pose.shape[1], 1):
                raise ValueError("this renderer biases attention by distance: pass ctx_pose "
                                 "(B, C, 3) of the encoded context")
            modalities = pad.shape[1] // ctx_pose.shape[1]
            bias = self.locality(ctx_pose, q_src, q_rcv, modalities)  # (B, H, K, M*C)
            mask = bias.masked_fill(pad[:, None, None, :], float("-inf"))
        if not self.training and _plain_post_norm(self.decoder):
            return _decode_own_queries(self.decoder, q, memory, mask)
        only_self = ~torch.eye(k, dtype=torch.bool, device=q.device)  # (K, K) True = blocked
        if self.locality is None:
            h = self.decoder(q, memory, tgt_mask=only_self, memory_key_padding_mask=pad)
        else:
            h = self.decoder(q, memory, tgt_mask=only_self,
                             memory_mask=mask.reshape(b * self.config.n_heads, k, -1))
        return h  # (B, K, d)

    def _tokens(self, feats: torch.Tensor, valid: torch.Tensor, pose_enc: torch.Tensor,
                tag: int) -> torch.Tensor:
        """Context tokens of one modality: (V, feat) features of the real samples ->
        (B, C, d_model), zeros in the feature slot of padding."""
        b, c, _ = pose_enc.shape
        if feats.shape[0] != int(valid.sum()):
            raise ValueError(f"{feats.shape[0]} sample features for {int(valid.sum())} real "
                             "context samples")
        full = feats.new_zeros(b * c, feats.shape[1])
        full[valid] = feats
        full = full.view(b, c, -1)  # (B, C, feat)
        tag_emb = self.tags.weight[tag].expand(b, c, -1)  # (B, C, tag_dim)
        return self.ctx_proj(torch.cat([full, pose_enc, tag_emb], dim=-1))  # (B, C, d)

    # --------------------------------------------------------------------- AcousticModel API
    def context_tensors(self, context: Context) -> dict[str, torch.Tensor]:
        """A checked Context as a batch of one: the ctx_* arguments of :meth:`forward`."""
        cfg = self.config
        check_context(context, cfg.spec_profile)
        n = len(context)
        echo, rgb, depth = (np.asarray(a) for a in (context.echo_mag, context.rgb, context.depth))
        dev = next(self.parameters()).device
        rgbd = (prepare_images(rgb, depth, cfg.image_size, cfg.max_depth)[None].to(dev)
                if cfg.use_visual else None)
        return {"ctx_echo": log_mag(torch.as_tensor(echo, dtype=torch.float32))[None].to(dev),
                "ctx_pose": torch.as_tensor(context.poses, dtype=torch.float32)[None].to(dev),
                "ctx_mask": torch.ones(1, n, dtype=torch.bool, device=dev), "ctx_rgbd": rgbd}

    def predict(self, context: Context, queries: Queries) -> np.ndarray:
        """(K, 2, F, T) float32 linear-magnitude spectrograms, one per query (eval, no grad)."""
        ctx = self.context_tensors(context)
        dev = ctx["ctx_echo"].device
        q_src = torch.as_tensor(queries.src, dtype=torch.float32, device=dev)[None]  # (1, K, 2)
        q_rcv = torch.as_tensor(queries.rcv, dtype=torch.float32, device=dev)[None]  # (1, K, 3)
        if len(queries) == 0:
            return np.zeros((0, *self.config.spec_shape), dtype=np.float32)
        was_training = self.training
        self.eval()
        try:
            with torch.inference_mode():
                pred = self(q_src=q_src, q_rcv=q_rcv, **ctx)  # (1, K, 2, F, T)
        finally:
            self.train(was_training)
        return torch.exp(pred[0]).cpu().numpy()  # float32 already

    def check_compatible(self, spec_profile: str) -> None:
        """Raise unless this renderer reads and predicts spectrogram profile ``spec_profile``."""
        check_profile(self.config, spec_profile)


def _plain_post_norm(decoder: nn.TransformerDecoder) -> bool:
    """True if every layer is a post-norm ReLU layer (PyTorch's default, FS-RIR's)."""
    return all(not layer.norm_first and layer.activation is F.relu
               for layer in decoder.layers)


def _decode_own_queries(decoder: nn.TransformerDecoder, x: torch.Tensor, memory: torch.Tensor,
                        mask: torch.Tensor) -> torch.Tensor:
    """``decoder`` (eval mode) on queries x (B, K, d) that each attend only to themselves,
    against ``memory`` (B, M, d) under a cross-attention ``mask`` (B, 1 or H, K or 1, M; bool,
    True = attend, or float logits to add). Self-attention over one allowed key is that key's
    value, so it is computed as such: the module's output (the same operations, less the K x K
    attention and the mask conversions), at about half its time on the CPU."""
    for layer in decoder.layers:
        sa, ca = layer.self_attn, layer.multihead_attn
        d, heads = x.shape[-1], ca.num_heads
        v = F.linear(x, sa.in_proj_weight[2 * d:], sa.in_proj_bias[2 * d:])
        x = layer.norm1(x + sa.out_proj(v))
        b, k, _ = x.shape
        m = memory.shape[1]
        q = F.linear(x, ca.in_proj_weight[:d], ca.in_proj_bias[:d])
        kv = F.linear(memory, ca.in_proj_weight[d:], ca.in_proj_bias[d:])  # (B, M, 2d)
        q = q.view(b, k, heads, d // heads).transpose(1, 2)  # (B, H, K, dh)
        kk = kv[..., :d].view(b, m, heads, d // heads).transpose(1, 2)
        vv = kv[..., d:].view(b, m, heads, d // heads).transpose(1, 2)
        a = F.scaled_dot_product_attention(q, kk, vv, attn_mask=mask)  # (B, H, K, dh)
        x = layer.norm2(x + ca.out_proj(a.transpose(1, 2).reshape(b, k, d)))
        x = layer.norm3(x + layer.linear2(F.relu(layer.linear1(x))))
    return decoder.norm(x) if decoder.norm is not None else x


def echo_input(cfg: FSRIRConfig, echo_log: torch.Tensor) -> torch.Tensor:
    """What the echo encoder reads: (N, 2, F, T) log magnitudes, average-pooled by
    ``echo_pool`` (the last row and column may average fewer cells)."""
    if cfg.echo_pool > 1:
        echo_log = F.avg_pool2d(echo_log, cfg.echo_pool, ceil_mode=True)
    return echo_log.contiguous(memory_format=torch.channels_last)


def visual_input(cfg: FSRIRConfig, rgbd: torch.Tensor) -> torch.Tensor:
    """What the visual encoder reads: (N, 4, H, W) views from :func:`prepare_images`,
    area-resized to ``image_size // visual_pool``."""
    size = cfg.image_size // cfg.visual_pool
    if rgbd.shape[-2:] == (cfg.image_size, cfg.image_size) and cfg.visual_pool > 1:
        rgbd = F.avg_pool2d(rgbd, cfg.visual_pool)  # the area resize, at a third of its cost
    elif rgbd.shape[-2:] != (size, size):
        rgbd = F.interpolate(rgbd, size=(size, size), mode="area")
    return rgbd.contiguous(memory_format=torch.channels_last)


def check_context(context: Context, spec_profile: str, views: bool = True) -> None:
    """ValueError naming what a renderer of spectrogram profile ``spec_profile`` cannot read in
    ``context``: echoes of another shape or with NaN, inf or negative magnitudes; with
    ``views``, rgb that is not (C, H, W, 3) uint8 or depth with NaN or inf. Every FS-RIR
    prediction path (and the NAF fitted on a context, ``views=False``) checks here."""
    shape = get_profile(spec_profile).shape
    echo = np.asarray(context.echo_mag)
    if tuple(echo.shape[1:]) != shape:
        raise ValueError(f"context echoes are {tuple(echo.shape[1:])} per sample; spectrogram "
                         f"profile {spec_profile!r} expects {shape}: give the renderer echoes "
                         "of the data it was trained on")
    if not np.isfinite(echo).all() or (echo < 0).any():
        raise ValueError("context echo magnitudes must be finite and >= 0 (got NaN, inf or "
                         "negative values)")
    if not views:
        return
    rgb = np.asarray(context.rgb)
    if rgb.dtype != np.uint8 or rgb.ndim != 4 or rgb.shape[-1] != 3:
        raise ValueError(f"context rgb must be (C, H, W, 3) uint8, got {rgb.shape} {rgb.dtype}")
    if not np.isfinite(context.depth).all():
        raise ValueError("context depth contains NaN or inf")


def check_profile(config: FSRIRConfig, spec_profile: str) -> None:
    """ValueError naming both profiles when a renderer config does not match the data's."""
    if get_profile(spec_profile).name != config.spec_profile:
        raise ValueError(
            f"renderer preset {config.preset!r} uses spectrogram profile "
            f"{config.spec_profile!r}, but the data uses {spec_profile!r}: use a checkpoint "
            "trained on this data's profile or rebuild the data with the renderer's profile")


#: Fields added after checkpoints were written, with the value that reproduces those checkpoints.
_LEGACY_DEFAULTS = {"query_geometry": False, "early_frames": 0, "context_sight": False,
                    "query_locality": False}


def config_from_dict(d: dict) -> FSRIRConfig:
    """Rebuild a config saved with dataclasses.asdict (lists back to tuples); fields a
    checkpoint predates take the value the checkpoint was trained with."""
    d = {**_LEGACY_DEFAULTS, **d}
    names = {f.name for f in dataclasses.fields(FSRIRConfig)}
    unknown = set(d) - names
    if unknown:
        raise ValueError(f"unknown FS-RIR config fields {sorted(unknown)}: the checkpoint was "
                         "written by another version of activerir")
    return FSRIRConfig(**{k: tuple(v) if isinstance(v, list) else v for k, v in d.items()})
