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

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from activerir.acoustics.spectrogram import log_mag
from activerir.data.acoustic_model import Context, Queries

# The config, its checks and the decoders live in their own modules; every name stays
# importable from here, where callers take them.
from activerir.models.decoders import (  # noqa: F401 - re-exported
    _PHASE_TAPS,
    BasisDecoder,
    LocalityBias,
    SpecDecoder,
    subpixel_weight,
)
from activerir.models.encoding import PoseEncoding, QueryGeometryEncoding, relative_pose5
from activerir.models.fsrir_config import (  # noqa: F401 - re-exported
    _LEGACY_DEFAULTS,
    FSRIRConfig,
    check_context,
    check_profile,
    config_from_dict,
)
from activerir.models.resnet import ResNet
from activerir.models.sight import SIGHT_DIM, horizon_scan, segment_sight

VISUAL, ECHO = 0, 1  # modality tag indices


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

