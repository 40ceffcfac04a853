"""B episodes of the task stepped at once with array operations, as a Gymnasium ``VectorEnv``.

Each sub-environment i owns a random generator seeded like a single environment reset with
``seed + i`` (or ``seed[i]`` for a list), and draws its episode starts from it exactly as
:class:`~activerir.env.environment.ActiveAcousticSamplingEnv` does, so B single environments
with those seeds and the same actions give the same transitions. Autoreset is Gymnasium's
default next-step mode: the step after an episode is truncated resets that sub-environment
(its action is ignored, its reward is 0) and returns the new episode's first observation.

``infos`` is a dict of arrays with a leading (B,) axis, each key with its ``_key`` mask
(always all True: every sub-environment reports every key); contexts are padded to N entries
(``context_count`` real ones, indices -1 and poses NaN beyond). The keys are the single
environment's, with ``context_*`` flattened from its ``context`` dict.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from gymnasium import spaces
from gymnasium.utils import seeding
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from activerir.data.acoustic_model import AcousticModel
from activerir.data.scene_data import SceneData
from activerir.env.config import NUM_ACTIONS, EnvConfig, PoseNoise, RewardConfig
from activerir.env.core import draw_start
from activerir.env.environment import (
    build_core,
    observation_space,
    resolve_config,
)
from activerir.env.tables import EnvTables


class ActiveAcousticSamplingVectorEnv(VectorEnv):
    """``num_envs`` episodes of the task; the other arguments are the single environment's
    (see :class:`~activerir.env.environment.ActiveAcousticSamplingEnv`), plus ``tables`` to
    share precomputed tables between environments of the same config."""

    metadata = {"render_modes": ["rgb_array"], "render_fps": 4,
                "autoreset_mode": AutoresetMode.NEXT_STEP}

    def __init__(self, num_envs: int = 8, split: str = "train", profile: str | None = None, *,
                 data_root: str | Path | None = None, build_missing: bool | None = None,
                 scenes: Sequence[SceneData] | None = None,
                 time_budget: int | None = None, sample_budget: int | None = None,
                 reward: RewardConfig | Mapping[str, Any] | None = None,
                 image_size: int | None = None, map_size: int | None = None,
                 pose_noise: PoseNoise | Mapping[str, Any] | None = None,
                 acoustic_model: AcousticModel | None = None, config: EnvConfig | None = None,
                 render_mode: str | None = None, tables: EnvTables | None = None) -> None:
        if num_envs < 1:
            raise ValueError(f"num_envs={num_envs}: expected at least 1")
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode {render_mode!r}: expected None or 'rgb_array'")
        self.render_mode = render_mode
        self.config = resolve_config(config, time_budget=time_budget,
                                     sample_budget=sample_budget, reward=reward,
                                     image_size=image_size, map_size=map_size,
                                     pose_noise=pose_noise)
        self.tables, self.acoustic_model, self.core = build_core(
            self.config, num_envs, split, profile, data_root, scenes, tables, acoustic_model,
            build_missing)
        self.num_envs = num_envs
        self.single_observation_space = observation_space(self.tables, self.config)
        self.observation_space = batch_space(self.single_observation_space, num_envs)
        self.single_action_space = spaces.Discrete(NUM_ACTIONS)
        self.action_space = spaces.MultiDiscrete(np.full(num_envs, NUM_ACTIONS))
        self._rngs: list[np.random.Generator | None] = [None] * num_envs
        self._rows = np.arange(num_envs)
        self._needs_reset = np.zeros(num_envs, bool)
        self._started = False

    def reset(self, *, seed: int | Sequence[int] | None = None,
              options: dict[str, Any] | None = None) -> tuple[dict[str, np.ndarray],
                                                              dict[str, Any]]:
        """Start every sub-environment; ``options`` (scene_id, node, heading) apply to all."""
        seeds: list[int | None]
        if isinstance(seed, Sequence):
            seeds = list(seed)
            if len(seeds) != self.num_envs:
                raise ValueError(f"{len(seeds)} seeds for {self.num_envs} environments")
            super().reset(seed=None)
        else:
            super().reset(seed=seed)
            seeds = [None if seed is None else seed + i for i in range(self.num_envs)]
        for i, s in enumerate(seeds):
            if s is not None or self._rngs[i] is None:
                self._rngs[i], _ = seeding.np_random(s)
        rngs = self._generators()
        starts = [draw_start(rng, self.tables, self.config, options) for rng in rngs]
        self.core.reset(self._rows, starts)
        self._needs_reset[:] = False
        self._started = True
        return self.core.observe(self._rows), self._infos()

    def step(self, actions: Any) -> tuple[dict[str, np.ndarray], np.ndarray, np.ndarray,
                                          np.ndarray, dict[str, Any]]:
        a = np.asarray(actions)
        if (a.shape != (self.num_envs,) or not np.issubdtype(a.dtype, np.integer)
                or (a < 0).any() or (a >= NUM_ACTIONS).any()):
            raise ValueError(f"actions {actions!r} are outside the action space: expected "
                             f"{self.num_envs} integers in 0..5")
        if not self._started:
            raise RuntimeError("step() called before reset(); call reset() first")
        cfg = self.config
        resets = np.flatnonzero(self._needs_reset)
        steps = np.flatnonzero(~self._needs_reset)
        rewards = np.zeros(self.num_envs)
        if len(steps):
            rewards[steps] = self.core.step(steps, a[steps].astype(np.int64))
        if len(resets):
            rngs = self._generators()
            self.core.reset(resets, [draw_start(rngs[i], self.tables, cfg, None)
                                     for i in resets])
        truncated = np.zeros(self.num_envs, bool)
        truncated[steps] = self.core.t[steps] >= cfg.time_budget
        self._needs_reset = truncated.copy()
        terminated = np.zeros(self.num_envs, bool)
        return self.core.observe(self._rows), rewards, terminated, truncated, self._infos()

    def get_state(self) -> dict[str, Any]:
        """The episodes' state and every sub-environment's generator (plain arrays, dicts
        and ints), so that :meth:`set_state` continues them step for step."""
        return {"core": self.core.state_dict(),
                "rngs": [None if r is None else r.bit_generator.state for r in self._rngs],
                "needs_reset": self._needs_reset.copy(), "started": self._started}

    def set_state(self, state: dict[str, Any]) -> dict[str, np.ndarray]:
        """Restore :meth:`get_state`; returns the current observation."""
        rngs = state["rngs"]
        if len(rngs) != self.num_envs:
            raise ValueError(f"the state holds {len(rngs)} environments, this vector env "
                             f"{self.num_envs}")
        self.core.load_state_dict(state["core"])
        for i, st in enumerate(rngs):
            if st is not None:
                self._rngs[i], _ = seeding.np_random(0)
                self._rngs[i].bit_generator.state = st  # type: ignore[union-attr]
        self._needs_reset = np.asarray(state["needs_reset"], bool).copy()
        self._started = bool(state["started"])
        return self.core.observe(self._rows)

    def render(self) -> tuple[np.ndarray, ...] | None:
        if self.render_mode != "rgb_array":
            return None
        from activerir.env.render import render_frame

        return tuple(render_frame(self.core, i) for i in range(self.num_envs))

    def _generators(self) -> list[np.random.Generator]:
        """The sub-environments' generators (all created by the first reset)."""
        rngs = [r for r in self._rngs if r is not None]
        assert len(rngs) == self.num_envs, "reset() creates every generator"
        return rngs

    def close_extras(self, **kwargs: Any) -> None:
        pass  # nothing to release

    def _infos(self) -> dict[str, Any]:
        info = self.core.info(self._rows)
        mask = np.ones(self.num_envs, bool)
        for k in list(info):
            info[f"_{k}"] = mask.copy()
        return info
