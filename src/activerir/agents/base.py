"""The agents' interface: ``act(observation, info=None) -> action``, single or batched.

One call serves both environments: given a single environment's observation (``time_left`` of
shape (1,)) it returns an ``int``; given a batched one (``(B, 1)``) it returns a (B,) array.
An agent keeps per-episode state and notices a new episode by itself (``time_left == 1`` only
on an episode's first observation), so it works across the vector env's autoresets without
being told.

``info`` is optional. Agents that react to collisions read ``info["collision"]`` when it is
given and otherwise infer a collision from a MoveForward that left the pose reading unchanged
(exact without pose noise).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from activerir.env.config import MOVE_FORWARD, TURN_LEFT, TURN_RIGHT, EnvConfig
from activerir.env.core import episode_starts


class Agent:
    """Base class: subclasses implement :meth:`motions` (and may override :meth:`samples`).

    Args:
        time_budget: T of the environment (for sampling schedules).
        sample_budget: N of the environment.
        seed: seed of the agent's own random generator.
    """

    name = "agent"

    def __init__(self, time_budget: int = EnvConfig.time_budget,
                 sample_budget: int = EnvConfig.sample_budget,
                 seed: int | None = None) -> None:
        self.time_budget, self.sample_budget = time_budget, sample_budget
        self.rng = np.random.default_rng(seed)
        # per-episode state, sized by the first act: steps since each episode's start, and
        # the previous pose reading and motion (for collision inference)
        self._t = np.zeros(0, np.int64)
        self._last_pose = np.zeros((0, 4), np.float32)
        self._last_motion = np.zeros(0, np.int64)

    # ------------------------------------------------------------------ interface
    def act(self, obs: dict[str, np.ndarray], info: dict[str, Any] | None = None
            ) -> int | np.ndarray:
        """The action for a single observation (an int) or a batch of them ((B,) ints)."""
        batched = np.ndim(obs["time_left"]) == 2
        if not batched:
            obs = {k: np.asarray(v)[None] for k, v in obs.items()}
        b = len(obs["time_left"])
        if len(self._t) != b:
            self._t = np.zeros(b, np.int64)
            self._last_pose = np.zeros((b, 4), np.float32)
            self._last_motion = np.full(b, -1, np.int64)
            self.start_batch(b)
        new = episode_starts(obs)
        self._t[new] = 0
        self._last_motion[new] = -1
        if new.any():
            self.start_episodes(np.flatnonzero(new), obs)
        collided = self._collisions(obs, info, batched)
        motion = np.asarray(self.motions(obs, collided), np.int64)
        sample = np.asarray(self.samples(obs), bool)
        self._last_pose = obs["pose"].copy()
        self._last_motion = motion.copy()
        self._t += 1
        actions = 2 * motion + sample
        return int(actions[0]) if not batched else actions

    def state_dict(self) -> dict[str, Any]:
        """The agent's state between actions (plain arrays, dicts and ints): its generator
        and per-episode bookkeeping, so that :meth:`load_state_dict` continues it exactly."""
        return {"rng": self.rng.bit_generator.state, "t": self._t.copy(),
                "last_pose": self._last_pose.copy(), "last_motion": self._last_motion.copy()}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Restore :meth:`state_dict`."""
        self.rng.bit_generator.state = state["rng"]
        self._t = np.asarray(state["t"], np.int64).copy()
        self._last_pose = np.asarray(state["last_pose"], np.float32).copy()
        self._last_motion = np.asarray(state["last_motion"], np.int64).copy()

    def start_batch(self, num_envs: int) -> None:
        """Allocate per-episode state for ``num_envs`` episodes (called on the first act)."""

    def start_episodes(self, rows: np.ndarray, obs: dict[str, np.ndarray]) -> None:
        """Episodes ``rows`` have just begun (their first observation is in ``obs``)."""

    def motions(self, obs: dict[str, np.ndarray], collided: np.ndarray) -> np.ndarray:
        """(B,) motions in {MOVE_FORWARD, TURN_LEFT, TURN_RIGHT}."""
        raise NotImplementedError

    def samples(self, obs: dict[str, np.ndarray]) -> np.ndarray:
        """(B,) whether to sample; default: every T / N steps, from the first."""
        return np.asarray(self._t % max(1, self.time_budget // self.sample_budget) == 0)

    # ------------------------------------------------------------------ helpers
    @property
    def steps(self) -> np.ndarray:
        """(B,) steps taken in each current episode before this action."""
        return self._t

    def _collisions(self, obs: dict[str, np.ndarray], info: dict[str, Any] | None,
                    batched: bool) -> np.ndarray:
        """(B,) whether the previous action's move was blocked."""
        if info is not None and "collision" in info:
            c = np.asarray(info["collision"], bool)
            c = c.reshape(-1) if batched else c.reshape(1)
            return c & (self._t > 0)
        same = np.all(np.abs(obs["pose"] - self._last_pose) < 1e-6, axis=1)
        return same & (self._last_motion == MOVE_FORWARD) & (self._t > 0)

    def random_turns(self, n: int) -> np.ndarray:
        return np.where(self.rng.random(n) < 0.5, TURN_LEFT, TURN_RIGHT)
