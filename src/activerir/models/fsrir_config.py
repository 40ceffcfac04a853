"""The FS-RIR renderer's config (its presets) and the checks of what a renderer can read.

Split from :mod:`activerir.models.fsrir`, which re-exports every name here; the config is
what checkpoints store (as a dict, read back by :func:`config_from_dict`).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from activerir.acoustics.spectrogram import get_profile
from activerir.data.acoustic_model import Context
from activerir.models.resnet import NORMS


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

