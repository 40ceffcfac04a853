"""A trained ActiveRIR policy behind the agents' ``act(observation, info=None)`` interface."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import torch

from activerir.env.core import episode_starts
from activerir.models.policy import ActiveRIRPolicy, load_policy


class PolicyAgent:
    """Acts with a policy checkpoint from ``activerir train-policy``; single or batched.

    It keeps the GRU state of each episode and notices a new one by ``time_left == 1`` (as the
    baselines do), so it runs across the vector env's autoresets. Actions are sampled from the
    policy (seeded by ``seed``) unless ``deterministic``.
    """

    def __init__(self, policy: ActiveRIRPolicy, seed: int | None = None,
                 deterministic: bool = False, name: str = "policy") -> None:
        self.policy = policy.eval()
        self.deterministic = deterministic
        self.name = name
        self.generator = torch.Generator()
        self.generator.manual_seed(0 if seed is None else int(seed))
        self._state: torch.Tensor | None = None

    @classmethod
    def load(cls, path: str | Path, seed: int | None = None, deterministic: bool = False
             ) -> PolicyAgent:
        from activerir.agents.rollout import agent_label

        policy, _ = load_policy(path)
        return cls(policy, seed, deterministic, name=agent_label(str(path)))

    def act(self, obs: dict[str, np.ndarray], info: dict[str, Any] | None = None
            ) -> int | np.ndarray:
        del info  # the policy sees observations only
        batched = np.ndim(obs["time_left"]) == 2
        o = self.policy.inputs({k: np.asarray(obs[k]) if batched else np.asarray(obs[k])[None]
                                for k in self.policy.config.obs_keys})
        b = len(o["time_left"])
        if self._state is None or len(self._state) != b:
            self._state = self.policy.initial_state(b)
        starts = episode_starts(o)
        action, _, _, self._state = self.policy.act(o, self._state, starts, self.deterministic,
                                                    self.generator)
        a = action.numpy()
        return int(a[0]) if not batched else a
