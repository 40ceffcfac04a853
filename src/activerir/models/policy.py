"""The ActiveRIR sampling policy network (Somayazulu et al., Sec. IV-A.1).

Each step's observation ``O_t = (A_{t-1}, V_t, P_t)`` goes through separate encoders: a ResNet
on the RGB view, a ResNet on the egocentric occupancy map built from the depth frames so far, a
ResNet on the echo sampled at the previous step (its 2-channel log-magnitude spectrogram; a
learned "no echo" vector when the previous step skipped), and sinusoids of the pose relative to
the episode's start. Their concatenation, with the remaining-time and remaining-sample
fractions, is fused by a linear layer, a GRU carries the history, and an actor (6 logits, the
``motion x {Sample, Skip}`` actions) and a critic read the GRU's output.

Presets of one config: ``paper`` (the public code's sizes: 512-wide encoders, GRU 512, all
encoders trained end to end), ``cpu`` (default: small encoders and GRU 128) and ``fast`` (beyond
the paper, for throughput on two cores: ``features="frozen"`` and a pooled map encoder, below).
``tiny`` and ``tiny-fast`` are for tests.

``features="frozen"``: the views and echoes an agent can observe are a fixed table (one RGB-D
frame and one echo per node and heading), so instead of a CNN trained end to end the policy
reads features of them computed once by a frozen encoder: the reward renderer's own FS-RIR
visual (RGB-D) and echo encoders, copied into the policy (:meth:`ActiveRIRPolicy.
load_frozen_encoders`) and cached per distinct frame (:class:`FrozenFeatures`). The rollout
buffer stores these features, so a PPO update never runs an image or echo CNN.
"""

from __future__ import annotations

import dataclasses
import hashlib
from pathlib import Path
from typing import Any

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from activerir.env.config import MOTIONS, NUM_ACTIONS
from activerir.models.encoding import sinusoids

# The config, the observation keys and the sampling schedules live in their own modules; every
# name stays importable from here, where callers take them.
from activerir.models.policy_config import (  # noqa: F401 - re-exported
    FROZEN_INPUT_KEYS,
    FROZEN_OBS_KEYS,
    GUIDES,
    HINT_KEY,
    MASKED_LOGIT,
    OBS_KEYS,
    SAMPLED_CHANNEL,
    SAMPLINGS,
    SPREAD_PACE,
    UNIFORM_PRIOR_LOGIT,
    PolicyConfig,
    policy_config_from_dict,
)
from activerir.models.resnet import ResNet, norm2d
from activerir.models.schedules import (  # noqa: F401 - re-exported
    apply_schedule,
    spread_sampling_due,
    uniform_sampling_due,
    uniform_sampling_mask,
    uniform_sampling_prior,
)


class PooledMapEncoder(nn.Module):
    """(N, 4, S, S) map -> (N, out_dim): average pooling to a ``grid`` x ``grid`` map, two
    stride-2 3x3 convolutions with normalisation and ReLU, a linear layer on the flat grid."""

    def __init__(self, grid: int, widths: tuple[int, int], out_dim: int, norm: str) -> None:
        super().__init__()
        self.pool = nn.AdaptiveAvgPool2d(grid)
        self.grid = grid
        self.convs = nn.Sequential(
            nn.Conv2d(4, widths[0], 3, stride=2, padding=1, bias=False), norm2d(norm, widths[0]),
            nn.ReLU(inplace=True),
            nn.Conv2d(widths[0], widths[1], 3, stride=2, padding=1, bias=False),
            norm2d(norm, widths[1]), nn.ReLU(inplace=True))
        side = ((grid + 1) // 2 + 1) // 2  # after two stride-2 convolutions with padding 1
        self.out = nn.Linear(widths[1] * side * side, out_dim)
        self.out_dim = out_dim

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        if x.shape[-2:] != (self.grid, self.grid):  # else pooled already (pooled_map)
            x = self.pool(x)
        h = self.convs(x)  # (N, w1, grid / 4, grid / 4)
        return torch.relu(self.out(h.flatten(1)))  # (N, out_dim)


class FrozenFeatures(nn.Module):
    """FS-RIR's visual and echo encoders, frozen, with their outputs cached per distinct frame.

    The weights are buffers (saved with the policy, never trained); the cache maps a frame's
    bytes to its feature, so each (node, heading) view or echo goes through a CNN once.
    """

    def __init__(self, preset: str) -> None:
        super().__init__()
        from activerir.models.fsrir import FSRIRConfig

        cfg = FSRIRConfig.preset_config(preset)
        self.fsrir_config = cfg
        self.visual = ResNet(4, cfg.enc_widths, cfg.enc_blocks, cfg.enc_stem_kernel, cfg.norm)
        self.echo = ResNet(2, cfg.enc_widths, cfg.enc_blocks, cfg.enc_stem_kernel, cfg.norm)
        for p in self.parameters():
            p.requires_grad_(False)
        self.dim = cfg.enc_widths[-1]
        self._cache: dict[str, dict[bytes, torch.Tensor]] = {"visual": {}, "echo": {}}

    def load_from(self, fsrir: Any) -> None:
        """Copy the encoders of a trained FS-RIR (its config must be of this preset's
        architecture); clears the cache."""
        cfg = fsrir.config
        mine = self.fsrir_config
        if (cfg.enc_widths, cfg.enc_blocks, cfg.enc_stem_kernel, cfg.norm) != (
                mine.enc_widths, mine.enc_blocks, mine.enc_stem_kernel, mine.norm) \
                or fsrir.visual_enc is None:
            raise ValueError(f"the frozen features need FS-RIR preset {mine.preset!r}'s "
                             f"encoders; this renderer is preset {cfg.preset!r} with encoders "
                             f"{cfg.enc_widths} (visual input: {cfg.use_visual})")
        if (cfg.echo_pool, cfg.visual_pool) != (mine.echo_pool, mine.visual_pool):
            raise ValueError(f"the frozen features of preset {mine.preset!r} read echoes pooled "
                             f"x{mine.echo_pool} and views x{mine.visual_pool}; this renderer "
                             f"(preset {cfg.preset!r}) was trained on x{cfg.echo_pool} and "
                             f"x{cfg.visual_pool}: set the policy's frozen_preset to "
                             f"{cfg.preset!r}")
        self.visual.load_state_dict(fsrir.visual_enc.state_dict())
        self.echo.load_state_dict(fsrir.echo_enc.state_dict())
        self.clear_cache()

    def clear_cache(self) -> None:
        self._cache = {"visual": {}, "echo": {}}

    def _cached(self, kind: str, frames: list[np.ndarray], encode: Any) -> torch.Tensor:
        cache = self._cache[kind]
        keys = [hashlib.blake2b(f.tobytes(), digest_size=16).digest() for f in frames]
        todo = sorted({k: i for i, k in enumerate(keys) if k not in cache}.items(),
                      key=lambda kv: kv[1])
        if todo:
            with torch.no_grad():
                feats = encode([frames[i] for _, i in todo])  # (M, dim)
            for (k, _), f in zip(todo, feats, strict=True):
                cache[k] = f
        return torch.stack([cache[k] for k in keys]) if keys else torch.zeros(0, self.dim)

    def views(self, rgb: np.ndarray, depth: np.ndarray) -> torch.Tensor:
        """(N, dim) features of N views: rgb (N, H, W, 3) uint8, depth (N, H, W, 1) metres."""
        from activerir.models.fsrir import prepare_images, visual_input

        cfg = self.fsrir_config
        frames = [np.concatenate([r.reshape(-1).view(np.uint8),
                                  np.ascontiguousarray(d, np.float32).reshape(-1).view(np.uint8)])
                  for r, d in zip(rgb, depth, strict=True)]
        shape = rgb.shape[1:]

        def encode(fs: list[np.ndarray]) -> torch.Tensor:
            n = int(np.prod(shape))
            r = np.stack([f[:n].reshape(shape) for f in fs])
            d = np.stack([f[n:].view(np.float32).reshape(shape[:2]) for f in fs])
            x = prepare_images(r, d, cfg.image_size, cfg.max_depth)  # (M, 4, S, S)
            if cfg.visual_pool > 1:  # a lite renderer's encoder reads smaller views
                x = visual_input(cfg, x)
            return self.visual(x)

        return self._cached("visual", frames, encode)

    def echoes(self, echo: np.ndarray) -> torch.Tensor:
        """(N, dim) features of N echo log magnitudes (N, 2, F, T)."""
        frames = [np.ascontiguousarray(e, np.float32) for e in echo]
        from activerir.models.fsrir import echo_input

        cfg = self.fsrir_config

        def encode(fs: list[np.ndarray]) -> torch.Tensor:
            x = torch.as_tensor(np.stack(fs))
            return self.echo(echo_input(cfg, x) if cfg.echo_pool > 1 else x)

        return self._cached("echo", frames, encode)


class ActiveRIRPolicy(nn.Module):
    """Actor-critic over the environment's observations, recurrent through a GRU."""

    def __init__(self, config: PolicyConfig | None = None) -> None:
        super().__init__()
        cfg = config or PolicyConfig()
        self.config = cfg
        self.frozen: FrozenFeatures | None = None
        map_enc: nn.Module
        if cfg.map_encoder == "pooled":
            map_enc = PooledMapEncoder(cfg.map_grid, cfg.map_widths, cfg.widths[-1], cfg.norm)
        else:
            map_enc = ResNet(4, cfg.widths, cfg.blocks, cfg.stem_kernel, cfg.norm)
        self.map_enc = map_enc
        if cfg.features == "frozen":
            self.frozen = FrozenFeatures(cfg.frozen_preset)
            d = self.frozen.dim
            # a trained projection of each frozen feature, so the fused layer sees features
            # of the policy's own scale; the "no echo" input is a learned vector as below
            self.view_proj = nn.Sequential(nn.Linear(d, cfg.widths[-1]), nn.ReLU(inplace=True))
            self.echo_proj = nn.Sequential(nn.Linear(d, cfg.widths[-1]), nn.ReLU(inplace=True))
        else:
            self.rgb_enc = ResNet(3, cfg.widths, cfg.blocks, cfg.stem_kernel, cfg.norm)
            self.echo_enc = ResNet(2, cfg.widths, cfg.blocks, cfg.stem_kernel, cfg.norm)
        self.no_echo = nn.Parameter(torch.zeros(cfg.widths[-1]))
        self.register_buffer("freqs", torch.tensor(cfg.pose_freqs, dtype=torch.float32),
                             persistent=False)
        pose_dim = 2 * 2 * len(cfg.pose_freqs) + 2
        hint_dim = len(MOTIONS) if cfg.guided else 0
        feat = 3 * cfg.widths[-1] + pose_dim + 2 + hint_dim
        self.fuse = nn.Sequential(nn.Linear(feat, cfg.fuse_dim), nn.ReLU(inplace=True))
        self.gru = nn.GRU(cfg.fuse_dim, cfg.hidden)
        self.actor = nn.Linear(cfg.hidden, NUM_ACTIONS)
        self.critic = nn.Linear(cfg.hidden, 1)
        nn.init.orthogonal_(self.actor.weight, gain=0.01)  # near-uniform first policy
        nn.init.zeros_(self.actor.bias)
        self.hint_actor: nn.Linear | None = None
        if cfg.guided:  # the hint straight to the logits (action 2 m + s: motion m)
            self.hint_actor = nn.Linear(hint_dim, NUM_ACTIONS, bias=False)
            with torch.no_grad():
                self.hint_actor.weight.copy_(cfg.guide_prior * torch.repeat_interleave(
                    torch.eye(hint_dim), NUM_ACTIONS // hint_dim, dim=0))

    def trainable_parameters(self) -> list[nn.Parameter]:
        """The parameters an optimizer updates (not the frozen encoders')."""
        return [p for p in self.parameters() if p.requires_grad]

    def initial_state(self, batch: int) -> torch.Tensor:
        """(B, hidden) zeros: the GRU state at an episode's start."""
        return torch.zeros(batch, self.config.hidden, device=self.actor.weight.device)

    def load_frozen_encoders(self, fsrir: nn.Module) -> None:
        """Copy a trained FS-RIR's visual and echo encoders into the frozen features (a
        ``features="frozen"`` policy only; the reward renderer's, so they match its data)."""
        if self.frozen is None:
            raise ValueError(f"policy preset {self.config.preset!r} learns its encoders "
                             "(features='learned'); there are no frozen encoders to load")
        self.frozen.load_from(fsrir)

    def inputs(self, obs: dict[str, Any]) -> dict[str, torch.Tensor]:
        """The network's inputs (``config.input_keys``) from batched environment observations
        (arrays with a leading (N,) axis): the observations themselves, or for frozen
        features the cached view and echo features in place of rgb, depth and echo."""
        hint = {}
        if self.config.guided:
            if HINT_KEY not in obs:
                raise ValueError(f"policy guided by {self.config.guide!r} reads observation "
                                 f"{HINT_KEY!r}, which these observations lack: wrap the env in "
                                 "activerir.agents.guide.GuidedVectorEnv, or act through "
                                 "PolicyAgent")
            hint = {HINT_KEY: torch.as_tensor(np.asarray(obs[HINT_KEY], np.float32))}
        if self.frozen is None:
            out = {k: torch.as_tensor(np.asarray(obs[k])) for k in OBS_KEYS}
            if self.config.pools_map_input:
                out["map_pooled"] = self.pooled_map(out.pop("map"))
            return {**out, **hint}
        echo = np.asarray(obs["echo"], np.float32)  # (N, 2, F, T) zeros if none was heard
        heard = np.abs(echo.reshape(len(echo), -1)).max(axis=1) > 0  # (N,)
        e = torch.zeros(len(echo), self.frozen.dim + 1)  # (N, dim + 1): feature, heard flag
        if heard.any():
            e[torch.as_tensor(heard), :-1] = self.frozen.echoes(echo[heard])
            e[torch.as_tensor(heard), -1] = 1.0
        out = {"view_feat": self.frozen.views(np.asarray(obs["rgb"]), np.asarray(obs["depth"])),
               "echo_feat": e}
        for k in ("map", "pose", "time_left", "samples_left"):
            out[k] = torch.as_tensor(np.asarray(obs[k]))
        if self.config.pools_map_input:
            out["map_pooled"] = self.pooled_map(out.pop("map"))
        return {**out, **hint}

    def pooled_map(self, crop: torch.Tensor) -> torch.Tensor:
        """(N, 4, G, G) float32: the ``pooled`` map encoder's pooling of (N, S, S, 4) uint8
        crops, the same operations as on the crop in :meth:`encode` (the encoder's own pooling
        of a G x G input is then the identity)."""
        occ = crop.to(torch.float32).permute(0, 3, 1, 2) / 255.0  # (N, 4, S, S)
        return F.adaptive_avg_pool2d(occ, self.config.map_grid)

    def input_space(self, obs_space: Any) -> dict[str, tuple[tuple, np.dtype]]:
        """Shapes and dtypes of :meth:`inputs` for one environment's ``Dict`` space."""
        space = {}
        for k in self.config.input_keys:
            if k == "view_feat":
                space[k] = ((self.frozen.dim,), np.dtype(np.float32))  # type: ignore[union-attr]
            elif k == "echo_feat":
                space[k] = ((self.frozen.dim + 1,), np.dtype(np.float32))  # type: ignore[union-attr]
            elif k == HINT_KEY:
                space[k] = ((len(MOTIONS),), np.dtype(np.float32))
            elif k == "map_pooled":
                grid = self.config.map_grid
                space[k] = ((obs_space["map"].shape[-1], grid, grid), np.dtype(np.float32))
            else:
                space[k] = (obs_space[k].shape, obs_space[k].dtype)
        return space

    def encode(self, obs: dict[str, torch.Tensor]) -> torch.Tensor:
        """(N, fuse_dim) fused features of N inputs (:meth:`inputs`, batched)."""
        if "map_pooled" in obs:
            occ = obs["map_pooled"]  # (N, 4, G, G), pooled by inputs()
        else:
            occ = obs["map"].to(torch.float32).permute(0, 3, 1, 2) / 255.0  # (N, 4, S, S)
        if self.frozen is not None:
            v = self.view_proj(obs["view_feat"])  # (N, feat)
            ef = obs["echo_feat"]  # (N, dim + 1): frozen echo feature, heard flag
            heard = ef[:, -1:]  # (N, 1)
            a = heard * self.echo_proj(ef[:, :-1]) + (1 - heard) * self.no_echo
        else:
            rgb = obs["rgb"].to(torch.float32).permute(0, 3, 1, 2) / 255.0  # (N, 3, H, W)
            echo = obs["echo"].to(torch.float32)  # (N, 2, F, T) log magnitude, zeros if skipped
            heard_b = echo.flatten(1).abs().amax(dim=1) > 0  # (N,) an echo came with this step
            a = self.no_echo.expand(len(echo), -1).clone()  # (N, feat)
            if heard_b.any():
                a[heard_b] = self.echo_enc(echo[heard_b])
            v = self.rgb_enc(rgb)
        pose = obs["pose"].to(torch.float32)  # (N, 4) x, y, sin, cos
        p = torch.cat([sinusoids(pose[:, :2], self.freqs), pose[:, 2:]], dim=-1)
        extra = [obs["time_left"].to(torch.float32), obs["samples_left"].to(torch.float32)]
        if self.config.guided:
            extra.append(obs[HINT_KEY].to(torch.float32))
        return self.fuse(torch.cat([v, self.map_enc(occ), a, p, *extra], -1))

    def forward(self, obs: dict[str, torch.Tensor], state: torch.Tensor, starts: torch.Tensor
                ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """Logits, values and the new state for a (L, B) block of steps.

        Args:
            obs: arrays with leading (L, B) axes (L steps of B environments).
            state: (B, hidden) GRU state before the first of the L steps.
            starts: (L, B) bool, True where an episode begins (the state is reset to 0 there).

        Returns:
            (L, B, 6) action logits, (L, B) values, (B, hidden) state after the last step.
        """
        steps, b = starts.shape
        keys = self.config.input_keys
        flat = {k: v.reshape(steps * b, *v.shape[2:]) for k, v in obs.items() if k in keys}
        x = self.encode(flat).view(steps, b, -1)  # (L, B, fuse)
        keep = (~starts).to(x.dtype)[..., None]  # (L, B, 1)
        h = state[None]  # (1, B, hidden)
        outs = []
        # step by step only where an episode restarts inside the block; runs between restarts
        # go through the GRU in one call
        t = 0
        while t < steps:
            h = h * keep[t][None]
            end = t + 1
            while end < steps and not bool(starts[end].any()):
                end += 1
            out, h = self.gru(x[t:end], h)  # (end - t, B, hidden)
            outs.append(out)
            t = end
        y = torch.cat(outs)  # (L, B, hidden)
        logits = self.actor(y)
        if self.hint_actor is not None:
            logits = logits + self.hint_actor(obs[HINT_KEY].to(torch.float32))
        if self.config.sampling != "policy":
            logits = self.schedule_logits(logits, obs)
        return logits, self.critic(y)[..., 0], h[0]

    def schedule_logits(self, logits: torch.Tensor, obs: dict[str, torch.Tensor]
                        ) -> torch.Tensor:
        """``logits`` (..., 6) under the config's sampling schedule: masked to it (``uniform``,
        ``spread``) or with it as a soft prior (``uniform-prior``, ``spread-prior``)."""
        mode = self.config.sampling
        if mode.startswith("spread"):
            due = spread_sampling_due(obs["map"], obs["time_left"], obs["samples_left"],
                                      self.config.spread_cells)
        else:
            due = uniform_sampling_due(obs["time_left"].to(logits.dtype),
                                       obs["samples_left"].to(logits.dtype))
        return apply_schedule(logits, due, soft=mode.endswith("-prior"))

    @torch.no_grad()
    def act(self, obs: dict[str, torch.Tensor], state: torch.Tensor, starts: torch.Tensor,
            deterministic: bool = False, generator: torch.Generator | None = None
            ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
        """One step of B environments: actions (B,), their log-probabilities (B,), values (B,)
        and the new state (B, hidden). ``obs`` arrays have a leading (B,) axis."""
        logits, value, state = self({k: v[None] for k, v in obs.items()}, state, starts[None])
        logits, value = logits[0], value[0]
        if deterministic:
            action = logits.argmax(-1)
        else:
            probs = torch.softmax(logits, -1)
            action = torch.multinomial(probs, 1, generator=generator)[:, 0]
        logp = torch.log_softmax(logits, -1).gather(-1, action[:, None])[:, 0]
        return action, logp, value, state


POLICY_KIND = "activerir-policy-checkpoint"
POLICY_FORMAT_VERSION = 1


def save_policy(path: str | Path, policy: ActiveRIRPolicy, extra: dict[str, Any],
                optimizer: torch.optim.Optimizer | None = None,
                state_dict: dict[str, torch.Tensor] | None = None) -> Path:
    """Write a policy checkpoint atomically: kind, format version, config and its hash,
    weights (``state_dict``, default all of the policy's), optimizer state (optional) and
    JSON-able ``extra`` (training state, env config)."""
    from activerir.io import atomic_path, config_hash

    cfg = dataclasses.asdict(policy.config)
    raw = {"kind": POLICY_KIND, "format_version": POLICY_FORMAT_VERSION, "config": cfg,
           "config_hash": config_hash(cfg),
           "state_dict": policy.state_dict() if state_dict is None else state_dict,
           "optimizer": None if optimizer is None else optimizer.state_dict(), "extra": extra}
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with atomic_path(path, suffix=".pt") as tmp:
        torch.save(raw, tmp)
    return path


FROZEN_PREFIX = "frozen."


def frozen_digest(policy: ActiveRIRPolicy) -> str:
    """Digest of a frozen-features policy's encoder weights (which renderer they came from)."""
    h = hashlib.sha256()
    for k, v in sorted(policy.state_dict().items()):
        if k.startswith(FROZEN_PREFIX):
            h.update(k.encode())
            h.update(v.detach().cpu().contiguous().numpy().tobytes())
    return h.hexdigest()[:16]


def slim_state(policy: ActiveRIRPolicy) -> tuple[dict[str, torch.Tensor], dict[str, str]]:
    """The policy's weights without a frozen-features policy's encoders (a copy of a
    committed renderer's, most of its bytes), and how :func:`load_policy` finds them again:
    ``{"frozen_from": NAME, "frozen_digest": ...}`` (NAME a key of
    :data:`~activerir.models.pretrained.FROZEN_SOURCES`). Other policies, and frozen encoders
    that are no committed renderer's: all weights, {}."""
    sd = policy.state_dict()
    if policy.frozen is None:
        return sd, {}
    from activerir.models.acoustic import FSRIRModel
    from activerir.models.pretrained import FROZEN_SOURCES, frozen_source

    digest = frozen_digest(policy)
    for name in FROZEN_SOURCES:
        weights = frozen_source(name)
        if weights is None:
            continue
        probe = ActiveRIRPolicy(policy.config)
        try:
            probe.load_frozen_encoders(FSRIRModel.load(weights).model)
        except ValueError:  # another encoder architecture than this committed renderer's
            continue
        if frozen_digest(probe) == digest:
            return ({k: v for k, v in sd.items() if not k.startswith(FROZEN_PREFIX)},
                    {"frozen_from": name, "frozen_digest": digest})
    return sd, {}  # encoders of no committed renderer: kept in the file


def load_policy(path: str | Path) -> tuple[ActiveRIRPolicy, dict[str, Any]]:
    """(policy in eval mode, the raw checkpoint dict); StaleFileError for a corrupt file, one
    of another kind or format version. A policy published without its frozen encoders
    (:func:`slim_state`) takes them from the committed FS-RIR, which must be the renderer they
    came from (ValueError naming both digests otherwise)."""
    from activerir.models.checkpoint import read_versioned

    raw = read_versioned(path, POLICY_KIND, POLICY_FORMAT_VERSION, "policy checkpoint")
    policy = ActiveRIRPolicy(policy_config_from_dict(raw["config"]))
    slim = raw["extra"].get("frozen_from") if isinstance(raw.get("extra"), dict) else None
    if slim is None:
        policy.load_state_dict(raw["state_dict"])
        return policy.eval(), raw
    from activerir.models.acoustic import FSRIRModel
    from activerir.models.pretrained import frozen_source

    weights = frozen_source(slim)
    if weights is None:
        raise ValueError(f"{path}: its frozen encoders are the committed FS-RIR {slim!r}'s, "
                         "and this checkout does not have it")
    policy.load_frozen_encoders(FSRIRModel.load(weights).model)
    missing, unexpected = policy.load_state_dict(raw["state_dict"], strict=False)
    if unexpected or any(not k.startswith(FROZEN_PREFIX) for k in missing):
        raise ValueError(f"{path}: weights do not fit the policy config (missing "
                         f"{[k for k in missing if not k.startswith(FROZEN_PREFIX)]}, "
                         f"unexpected {unexpected})")
    want, got = raw["extra"]["frozen_digest"], frozen_digest(policy)
    if want != got:
        raise ValueError(f"{path}: its frozen features came from an FS-RIR whose encoders have "
                         f"digest {want}, the committed one ({weights}) has {got}; publish the "
                         "policy again against this renderer, or train one for it")
    return policy.eval(), raw


__all__ = ["OBS_KEYS", "ActiveRIRPolicy", "PolicyConfig", "frozen_digest", "load_policy",
           "policy_config_from_dict", "save_policy", "slim_state"]

