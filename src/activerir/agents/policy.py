"""A trained ActiveRIR policy behind the agents' ``act(observation, info=None)`` interface."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import torch

from activerir.env.config import EnvConfig
from activerir.env.core import episode_starts
from activerir.models.policy import HINT_KEY, ActiveRIRPolicy, load_policy

_LOADED: dict[tuple[str, int, int], ActiveRIRPolicy] = {}


def _loaded(path: str | Path) -> ActiveRIRPolicy:
    """The policy of checkpoint ``path``, loaded once per version of the file: agents of one
    evaluation share it (it is only read), and a frozen-features policy its feature cache."""
    p = Path(path).resolve()
    st = p.stat()
    key = (str(p), st.st_mtime_ns, st.st_size)
    if key not in _LOADED:
        for old in [k for k in _LOADED if k[0] == key[0]]:
            del _LOADED[old]  # the file changed
        _LOADED[key] = load_policy(p)[0]
    return _LOADED[key]


class PolicyAgent:
    """Acts with a policy checkpoint from ``activerir train-policy``; single or batched.

    It keeps the GRU state of each episode and notices a new one by ``time_left == 1`` (as the
    baselines do), so it runs across the vector env's autoresets. Actions are sampled from the
    policy (seeded by ``seed``) unless ``deterministic``. A guided policy
    (``PolicyConfig.guide``) gets its ``hint`` from a :class:`~activerir.agents.guide.
    FrontierGuide` of its own, fed with the observations and ``info``'s collisions.
    """

    def __init__(self, policy: ActiveRIRPolicy, seed: int | None = None,
                 deterministic: bool = False, name: str = "policy",
                 config: EnvConfig | None = None) -> None:
        self.policy = policy.eval()
        self.deterministic = deterministic
        self.name = name
        self.generator = torch.Generator()
        self.generator.manual_seed(0 if seed is None else int(seed))
        self._state: torch.Tensor | None = None
        self._guide: Any = None
        self._seed, self._config = seed, config or EnvConfig()

    @classmethod
    def load(cls, path: str | Path, seed: int | None = None, deterministic: bool = False,
             config: EnvConfig | None = None) -> PolicyAgent:
        """The policy of checkpoint ``path``, for an environment of ``config`` (its map
        geometry, for a guided policy's planner; default: ``EnvConfig()``)."""
        from activerir.agents.rollout import agent_label

        return cls(_loaded(path), seed, deterministic, name=agent_label(str(path)),
                   config=config)

    def act(self, obs: dict[str, np.ndarray], info: dict[str, Any] | None = None
            ) -> int | np.ndarray:
        batched = np.ndim(obs["time_left"]) == 2
        keys = [k for k in self.policy.config.obs_keys if k != HINT_KEY]
        raw = {k: np.asarray(obs[k]) if batched else np.asarray(obs[k])[None] for k in keys}
        if self.policy.config.guided:  # the policy sees observations only; info: collisions
            raw[HINT_KEY] = self._hints(raw, info)
        o = self.policy.inputs(raw)
        b = len(o["time_left"])
        if self._state is None or len(self._state) != b:
            self._state = self.policy.initial_state(b)
        starts = episode_starts(o)
        action, _, _, self._state = self.policy.act(o, self._state, starts, self.deterministic,
                                                    self.generator)
        a = action.numpy()
        if self._guide is not None:
            self._guide.taken(a)
        return int(a[0]) if not batched else a

    def _hints(self, obs: dict[str, np.ndarray], info: dict[str, Any] | None) -> np.ndarray:
        from activerir.agents.guide import FrontierGuide

        if self._guide is None:
            self._guide = FrontierGuide.for_env(self._config, self._seed)
        return self._guide.hints(obs, info)  # obs batched: a single env's collision reshapes
