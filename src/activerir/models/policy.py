"""The ActiveRIR sampling policy network (Somayazulu et al., Sec. IV-A.1).

Each step's observation ``O_t = (A_{t-1}, V_t, P_t)`` goes through separate encoders: a ResNet
on the RGB view, a ResNet on the egocentric occupancy map built from the depth frames so far, a
ResNet on the echo sampled at the previous step (its 2-channel log-magnitude spectrogram; a
learned "no echo" vector when the previous step skipped), and sinusoids of the pose relative to
the episode's start. Their concatenation, with the remaining-time and remaining-sample
fractions, is fused by a linear layer, a GRU carries the history, and an actor (6 logits, the
``motion x {Sample, Skip}`` actions) and a critic read the GRU's output.

Two presets of one config: ``paper`` (the public code's sizes: 512-wide encoders, GRU 512) and
``cpu`` (default: small encoders and GRU 128, so that PPO runs on two cores). ``tiny`` is for
tests.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import torch
from torch import nn

from activerir.env.config import NUM_ACTIONS
from activerir.models.encoding import sinusoids
from activerir.models.resnet import ResNet

#: observation keys the network reads (the environment's ``Dict`` space)
OBS_KEYS = ("rgb", "map", "echo", "pose", "time_left", "samples_left")


@dataclass(frozen=True)
class PolicyConfig:
    """Architecture of the sampling policy (defaults: the ``cpu`` preset)."""

    preset: str = "cpu"
    """name of the preset this config came from (recorded in checkpoints)"""
    widths: tuple[int, ...] = (16, 32, 64)
    """ResNet stage widths of the RGB, map and echo encoders"""
    blocks: tuple[int, ...] = (1, 1, 1)
    """basic blocks per stage"""
    stem_kernel: int = 5
    """ResNet stem kernel"""
    norm: str = "group"
    """CNN normalisation (GroupNorm: batch-independent, as habitat-lab's DD-PPO)"""
    pose_freqs: tuple[float, ...] = (2.0, 1.0, 0.5, 0.25, 0.125)
    """sin/cos frequencies (rad per metre) of the pose's x and y"""
    fuse_dim: int = 128
    """width of the fused observation fed to the GRU"""
    hidden: int = 128
    """GRU hidden size"""

    def __post_init__(self) -> None:
        if len(self.widths) != len(self.blocks):
            raise ValueError(f"widths {self.widths} and blocks {self.blocks} need one entry per "
                             "stage")

    @classmethod
    def preset_config(cls, name: str, **overrides: object) -> PolicyConfig:
        """The named preset (``paper``, ``cpu`` or ``tiny``), with field overrides."""
        presets = {
            "cpu": {},
            "paper": dict(widths=(64, 128, 256, 512), blocks=(2, 2, 2, 2), stem_kernel=7,
                          fuse_dim=512, hidden=512),
            "tiny": dict(widths=(8, 16), blocks=(1, 1), stem_kernel=3, fuse_dim=32, hidden=32),
        }
        if name not in presets:
            raise ValueError(f"unknown policy preset {name!r}; known: {', '.join(presets)}")
        return cls(preset=name, **{**presets[name], **overrides})  # type: ignore[arg-type]


def policy_config_from_dict(d: dict) -> PolicyConfig:
    """Rebuild a config saved with dataclasses.asdict (lists back to tuples)."""
    names = {f.name for f in dataclasses.fields(PolicyConfig)}
    if set(d) - names:
        raise ValueError(f"unknown policy config fields {sorted(set(d) - names)}: the "
                         "checkpoint was written by another version of activerir")
    return PolicyConfig(**{k: tuple(v) if isinstance(v, list) else v for k, v in d.items()})


class ActiveRIRPolicy(nn.Module):
    """Actor-critic over the environment's observations, recurrent through a GRU."""

    def __init__(self, config: PolicyConfig | None = None) -> None:
        super().__init__()
        cfg = config or PolicyConfig()
        self.config = cfg
        self.rgb_enc = ResNet(3, cfg.widths, cfg.blocks, cfg.stem_kernel, cfg.norm)
        self.map_enc = ResNet(4, cfg.widths, cfg.blocks, cfg.stem_kernel, cfg.norm)
        self.echo_enc = ResNet(2, cfg.widths, cfg.blocks, cfg.stem_kernel, cfg.norm)
        self.no_echo = nn.Parameter(torch.zeros(cfg.widths[-1]))
        self.register_buffer("freqs", torch.tensor(cfg.pose_freqs, dtype=torch.float32),
                             persistent=False)
        pose_dim = 2 * 2 * len(cfg.pose_freqs) + 2
        feat = 3 * cfg.widths[-1] + pose_dim + 2
        self.fuse = nn.Sequential(nn.Linear(feat, cfg.fuse_dim), nn.ReLU(inplace=True))
        self.gru = nn.GRU(cfg.fuse_dim, cfg.hidden)
        self.actor = nn.Linear(cfg.hidden, NUM_ACTIONS)
        self.critic = nn.Linear(cfg.hidden, 1)
        nn.init.orthogonal_(self.actor.weight, gain=0.01)  # near-uniform first policy
        nn.init.zeros_(self.actor.bias)

    def initial_state(self, batch: int) -> torch.Tensor:
        """(B, hidden) zeros: the GRU state at an episode's start."""
        return torch.zeros(batch, self.config.hidden, device=self.actor.weight.device)

    def encode(self, obs: dict[str, torch.Tensor]) -> torch.Tensor:
        """(N, fuse_dim) fused features of N observations (batched environment arrays)."""
        rgb = obs["rgb"].to(torch.float32).permute(0, 3, 1, 2) / 255.0  # (N, 3, H, W)
        occ = obs["map"].to(torch.float32).permute(0, 3, 1, 2) / 255.0  # (N, 4, S, S)
        echo = obs["echo"].to(torch.float32)  # (N, 2, F, T) log magnitude, zeros if skipped
        heard = echo.flatten(1).abs().amax(dim=1) > 0  # (N,) an echo came with this step
        a = self.no_echo.expand(len(echo), -1).clone()  # (N, feat)
        if heard.any():
            a[heard] = self.echo_enc(echo[heard])
        pose = obs["pose"].to(torch.float32)  # (N, 4) x, y, sin, cos
        p = torch.cat([sinusoids(pose[:, :2], self.freqs), pose[:, 2:]], dim=-1)
        extra = torch.cat([obs["time_left"], obs["samples_left"]], dim=-1).to(torch.float32)
        return self.fuse(torch.cat([self.rgb_enc(rgb), self.map_enc(occ), a, p, extra], -1))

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
        flat = {k: v.reshape(steps * b, *v.shape[2:]) for k, v in obs.items() if k in OBS_KEYS}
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
        return self.actor(y), self.critic(y)[..., 0], h[0]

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
                optimizer: torch.optim.Optimizer | None = None) -> Path:
    """Write a policy checkpoint atomically: kind, format version, config and its hash,
    weights, optimizer state (optional) and JSON-able ``extra`` (training state, env config)."""
    from activerir.io import atomic_path, config_hash

    cfg = dataclasses.asdict(policy.config)
    raw = {"kind": POLICY_KIND, "format_version": POLICY_FORMAT_VERSION, "config": cfg,
           "config_hash": config_hash(cfg), "state_dict": policy.state_dict(),
           "optimizer": None if optimizer is None else optimizer.state_dict(), "extra": extra}
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with atomic_path(path, suffix=".pt") as tmp:
        torch.save(raw, tmp)
    return path


def load_policy(path: str | Path) -> tuple[ActiveRIRPolicy, dict[str, Any]]:
    """(policy in eval mode, the raw checkpoint dict); StaleFileError for a corrupt file, one
    of another kind or format version."""
    from activerir.models.checkpoint import read_versioned

    raw = read_versioned(path, POLICY_KIND, POLICY_FORMAT_VERSION, "policy checkpoint")
    policy = ActiveRIRPolicy(policy_config_from_dict(raw["config"]))
    policy.load_state_dict(raw["state_dict"])
    return policy.eval(), raw


__all__ = ["OBS_KEYS", "ActiveRIRPolicy", "PolicyConfig", "load_policy",
           "policy_config_from_dict", "save_policy"]
