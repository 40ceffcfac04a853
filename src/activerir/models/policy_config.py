"""The ActiveRIR policy's config (its presets), the observation keys it reads, and the
sampling schedules' constants.

Split from :mod:`activerir.models.policy`, which re-exports every name here; a policy file
stores the config as a dict, read back by :func:`policy_config_from_dict`.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

#: observation keys the network reads (the environment's ``Dict`` space)
OBS_KEYS = ("rgb", "map", "echo", "pose", "time_left", "samples_left")
#: ... and those of a ``features="frozen"`` policy, which also reads ``depth`` (for RGB-D)
FROZEN_OBS_KEYS = ("rgb", "depth", "map", "echo", "pose", "time_left", "samples_left")
#: what a frozen-features policy's network reads (and its rollout buffer stores) instead of
#: rgb, depth and echo: the frozen view feature, and the echo feature plus a "heard" flag
FROZEN_INPUT_KEYS = ("view_feat", "map", "echo_feat", "pose", "time_left", "samples_left")
#: the guide's observation (:mod:`activerir.agents.guide`), and the guides a policy can read
HINT_KEY, GUIDES = "hint", ("none", "frontier")
SAMPLINGS = ("policy", "uniform", "uniform-prior", "spread", "spread-prior")
#: ``sampling="uniform-prior"`` (and ``"spread-prior"``): added to the sample actions' logits
#: when the schedule is due, taken from them when it is not (a soft schedule; the policy may
#: still deviate)
UNIFORM_PRIOR_LOGIT = 3.0
#: the spread schedule's pacing (``sampling="spread"``), in fractions of the sample budget:
#: it samples on reaching a place with no sample near unless it is this far ahead of the
#: uniform schedule, and falls back to sampling wherever it stands once it is twice this far
#: behind (2 and 4 samples of N = 20)
SPREAD_PACE = 0.1
#: the map observation's channel that marks where samples were taken (env.mapping)
SAMPLED_CHANNEL = 3
#: logit of an action the uniform sampling schedule rules out (finite: no NaN in the entropy)
MASKED_LOGIT = -1e9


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
    features: str = "learned"
    """RGB and echo encoders: ``learned`` (ResNets trained end to end, the paper's) or
    ``frozen`` (the FS-RIR encoders of preset ``frozen_preset``, frozen, features cached per
    frame; beyond the paper)"""
    frozen_preset: str = "cpu"
    """FS-RIR preset whose visual and echo encoders give the frozen features"""
    map_encoder: str = "resnet"
    """``resnet`` (the ResNet of ``widths`` on the full map crop) or ``pooled`` (the crop
    average-pooled to ``map_grid`` x ``map_grid``, then two strided 3x3 convolutions; beyond
    the paper)"""
    map_grid: int = 16
    """side of the grid the ``pooled`` map encoder pools the crop to (64 cells of 0.1 m: 0.4 m
    per pooled cell)"""
    map_widths: tuple[int, int] = (16, 32)
    """channels of the ``pooled`` map encoder's two convolutions"""
    guide: str = "none"
    """``none`` (the paper's observations) or ``frontier``: the policy also reads ``hint``, the
    one-hot motion a frontier planner on the agent's own map would take
    (:mod:`activerir.agents.guide`), fed to the fused layer and, through a linear layer,
    straight to the action logits; beyond the paper"""
    guide_prior: float = 2.0
    """initial logit added to both actions (sample, skip) of the hinted motion: an untrained
    guided policy follows the hint with probability e^p / (e^p + 2) (0.79 at 2); 0: no prior"""
    sampling: str = "policy"
    """``policy`` (the policy decides when to sample) or ``uniform``: the sample bit of every
    action is fixed by the schedule of the uniform baseline (a sample every T / N steps, from
    the first: due when ``samples_left >= time_left``), the other actions are masked out, and
    the policy chooses only the motions (Table II's "Uniform" row: a passive sampler trained
    with the audio-visual reward), or ``uniform-prior``: that schedule as a soft prior, the
    sample actions' logits raised by :data:`UNIFORM_PRIOR_LOGIT` where it is due and lowered
    where it is not (beyond the paper); ``spread`` and ``spread-prior``: the same with the
    spread schedule (:func:`spread_sampling_due`: a sample on reaching a place with no earlier
    sample within ``spread_cells`` map cells, paced against the uniform schedule; beyond the
    paper)"""
    spread_cells: int = 20
    """the spread schedule's radius in map cells (20 cells of 0.1 m: 2 m): a place with an
    earlier sample this close is not sampled again while the schedule is on pace"""

    def __post_init__(self) -> None:
        if len(self.widths) != len(self.blocks):
            raise ValueError(f"widths {self.widths} and blocks {self.blocks} need one entry per "
                             "stage")
        if self.features not in ("learned", "frozen"):
            raise ValueError(f"features {self.features!r}: expected 'learned' or 'frozen'")
        if self.map_encoder not in ("resnet", "pooled"):
            raise ValueError(f"map_encoder {self.map_encoder!r}: expected 'resnet' or 'pooled'")
        if self.map_grid < 4:
            raise ValueError(f"map_grid {self.map_grid}: expected >= 4 cells")
        if self.guide not in GUIDES:
            raise ValueError(f"guide {self.guide!r}: expected one of {', '.join(GUIDES)}")
        if self.sampling not in SAMPLINGS:
            raise ValueError(f"sampling {self.sampling!r}: expected one of "
                             f"{', '.join(SAMPLINGS)}")
        if self.spread_cells < 2:
            raise ValueError(f"spread_cells {self.spread_cells}: expected >= 2 map cells")

    @property
    def guided(self) -> bool:
        return self.guide != "none"

    @property
    def obs_keys(self) -> tuple[str, ...]:
        """The observation keys this policy reads (``hint``: added by the guide, not the
        environment)."""
        keys = FROZEN_OBS_KEYS if self.features == "frozen" else OBS_KEYS
        return (*keys, HINT_KEY) if self.guided else keys

    @property
    def pools_map_input(self) -> bool:
        """True when the network reads the map only through the ``pooled`` encoder's pooling:
        :meth:`ActiveRIRPolicy.inputs` then pools it once per step (``map_pooled``), so the
        rollout buffer and the PPO update hold the (4, map_grid, map_grid) floats, not the
        (S, S, 4) crop. (The ``spread`` schedules read the crop itself.)"""
        return self.map_encoder == "pooled" and not self.sampling.startswith("spread")

    @property
    def input_keys(self) -> tuple[str, ...]:
        """The keys of :meth:`ActiveRIRPolicy.inputs` (what the network and the buffer hold)."""
        keys = FROZEN_INPUT_KEYS if self.features == "frozen" else OBS_KEYS
        if self.pools_map_input:
            keys = tuple("map_pooled" if k == "map" else k for k in keys)
        return (*keys, HINT_KEY) if self.guided else keys

    @classmethod
    def preset_config(cls, name: str, **overrides: object) -> PolicyConfig:
        """The named preset (``paper``, ``cpu`` or ``tiny``), with field overrides."""
        presets = {
            "cpu": {},
            "paper": dict(widths=(64, 128, 256, 512), blocks=(2, 2, 2, 2), stem_kernel=7,
                          fuse_dim=512, hidden=512),
            "fast": dict(features="frozen", map_encoder="pooled", fuse_dim=64, hidden=64),
            "tiny": dict(widths=(8, 16), blocks=(1, 1), stem_kernel=3, fuse_dim=32, hidden=32),
            "tiny-fast": dict(widths=(8, 16), blocks=(1, 1), stem_kernel=3, fuse_dim=32,
                              hidden=32, features="frozen", map_encoder="pooled",
                              map_widths=(8, 16)),
        }
        presets["fast-guided"] = {**presets["fast"], "guide": "frontier"}
        presets["tiny-guided"] = {**presets["tiny-fast"], "guide": "frontier"}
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

